//! The physics plant in-process: the generated model as MuJoCo loads it, the robot braced in
//! its pipes, determinism.

use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Route};
use pipesnake_control::scheduler::{self, SchedulerParams};
use pipesnake_physics::plant::{start_model, Physics, Plant};
use pipesnake_servo::{Command, HoldCause, ServoBackend};
use pipesnake_types::config::PhysicsConfig;

fn case1() -> (RobotParams, DesignedRoute, scheduler::Plan) {
    let robot = RobotParams::default();
    let d = Route::paper_case1().design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let start = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
    (robot, d, start)
}

#[test]
fn the_model_has_the_robots_mass_and_mujoco_accepts_it() {
    let (robot, d, start) = case1();
    let physics = PhysicsConfig::default();
    let model = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap();
    let plant = Plant::new(&model, &physics).unwrap();
    let total: f64 = plant.body_masses_kg().iter().sum();
    assert!((total - robot.mass_kg).abs() < 1e-9, "{total} kg");
    assert!(model.wall_boxes > 24 * 3, "{}", model.wall_boxes);
}

#[test]
fn held_in_the_horizontal_pipe_the_robot_stays_braced() {
    let (robot, d, start) = case1();
    let physics = PhysicsConfig::default();
    let mut sim = Physics::new(robot, d, physics, 4096, Fit::Paper, &start).unwrap();
    let t0 = std::time::Instant::now();
    // The press margin settles in the first few tenths of a second (the wheels start 3 mm
    // into the wall by design); from then on the braced robot must not move.
    for k in 0..50 {
        sim.cycle(Command::Hold(HoldCause::Stale), k * 10_000_000, 0.01);
    }
    let first = sim.ground_truth().unwrap();
    for k in 50..300 {
        sim.cycle(Command::Hold(HoldCause::Stale), k * 10_000_000, 0.01);
    }
    let wall = t0.elapsed().as_secs_f64();
    let truth = sim.ground_truth().unwrap();
    let moved = (0..3)
        .map(|i| truth.head_m[i] - first.head_m[i])
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt();
    eprintln!(
        "3 s held: head moved {:.2} mm, worst penetration {:.2} mm, {:.1}x real time, forces {:?}",
        moved * 1e3,
        sim.worst_penetration_m * 1e3,
        3.0 / wall,
        &truth.contact_force_n[..11]
    );
    assert!(moved < 0.002, "the head moved {moved} m");
    assert!(
        sim.worst_penetration_m < 0.005,
        "{}",
        sim.worst_penetration_m
    );
    // Every wheel in contact but the head's own pair bears on the wall.
    for (a, f) in truth.contact_force_n[..11].iter().enumerate() {
        assert!(*f > 10.0, "axle {a}: {f} N");
    }
}

fn straight(length_m: f64) -> (RobotParams, DesignedRoute, SchedulerParams, scheduler::Plan) {
    let robot = RobotParams::default();
    let mut route = Route::paper_case1();
    route.fittings = vec![pipesnake_control::route::Fitting::Straight { length_m }];
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let start = scheduler::Plan::initial(&p, &d.regions, 2.0).unwrap();
    (robot, d, p, start)
}

#[test]
fn the_wheels_drive_the_braced_robot_along_a_straight_pipe() {
    let (robot, d, p, mut plan) = straight(4.0);
    let mut sim = Physics::new(
        robot,
        d.clone(),
        PhysicsConfig::default(),
        4096,
        Fit::Paper,
        &plan,
    )
    .unwrap();
    for k in 0..50 {
        sim.cycle(Command::Hold(HoldCause::Stale), k * 10_000_000, 0.01);
    }
    let op = scheduler::Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let mut x0 = 0.0;
    for k in 0..400u64 {
        if k == 50 {
            // Past the start from rest.
            x0 = sim.ground_truth().unwrap().head_m[0];
        }
        plan = scheduler::step(&plan, &op, &d.regions, &p);
        let mut t = pipesnake_types::messages::JointTargets::default();
        t.set_from_control(&pipesnake_control::joints::joint_targets(
            &d.curve, &plan, &robot,
        ));
        t.header.tick = k + 1;
        sim.cycle(Command::Track(&t), k * 10_000_000, 0.01);
    }
    let x1 = sim.ground_truth().unwrap().head_m[0];
    assert!(
        ((x1 - x0) - 0.175).abs() < 0.005,
        "moved {} m in 3.5 s at 0.05 m/s",
        x1 - x0
    );
}
