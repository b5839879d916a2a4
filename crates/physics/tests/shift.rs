//! The paper's Fig. 4 on the physics plant: with the link-based shift control of its refs.
//! [22, 29] the robot cannot keep its modules' zigzag in a vertical pipe and slips down; with the
//! paper's module-wise control (the braced modules' zigzag shifted module by module) the same
//! robot on the same wheels climbs.

use pipesnake_control::fit::Fit;
use pipesnake_control::joints;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{self, SchedulerParams};
use pipesnake_control::shift::{link_shift_targets, Backbone};
use pipesnake_physics::plant::Physics;
use pipesnake_servo::{Command, ServoBackend};
use pipesnake_types::config::PhysicsConfig;
use pipesnake_types::messages::JointTargets;

/// The head's climbing speed, m/s (the paper's experiments ran at a few cm/s).
const SPEED_M_S: f64 = 0.05;
/// Control period, s.
const DT_S: f64 = 0.01;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Method {
    /// The paper's: braced modules keep their zigzag, shifted module by module.
    ModuleWise,
    /// Refs. [22, 29]: the whole shape shifted link by link along a world-fixed backbone.
    LinkWise,
}

/// What a climb did: the head's rise, m (negative: it slid down), and the least total normal
/// force of the wall on the wheels over the climb, N.
struct Climb {
    rise_m: f64,
    least_wall_force_n: f64,
}

/// The whole body in the vertical part of a pipe (2 m on the ground, the elbow up, 3 m up),
/// braced in the zigzag, then driven up for `seconds` by `method`.
fn climb(method: Method, seconds: f64) -> Climb {
    let robot = RobotParams {
        // The plant's wheels: rims beside the 30 mm links.
        wheel_rim_offset_m: 0.03,
        ..Default::default()
    };
    let mut route = Route::paper_case1();
    route.fittings = vec![
        Fitting::Straight { length_m: 2.0 },
        Fitting::Elbow {
            angle_rad: std::f64::consts::FRAC_PI_2,
            radius_m: 0.15,
            direction_rad: 0.0,
        },
        Fitting::Straight { length_m: 3.0 },
    ];
    let d: DesignedRoute = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, DT_S);
    let start = scheduler::Plan::initial(&p, &d.regions, 4.4).unwrap();
    let mut sim = Physics::new(
        robot,
        d.clone(),
        PhysicsConfig::default(),
        4096,
        Fit::Paper,
        &start,
    )
    .unwrap();
    let start_targets = joints::joint_targets(&d.curve, &start, &robot);
    let backbone = Backbone {
        start: start_targets,
        start_head_s_m: start.head_s_m,
    };
    let mut tick = 0u64;
    let mut cycle = |sim: &mut Physics, targets: &joints::JointTargets| {
        tick += 1;
        let mut t = JointTargets::default();
        t.set_from_control(targets);
        t.header.tick = tick;
        sim.cycle(Command::Track(&t), tick * 10_000_000, DT_S);
        let g = sim.ground_truth().unwrap();
        (
            g.head_m[2],
            g.contact_force_n[..robot.units()].iter().sum::<f64>(),
        )
    };
    // Gravity ramps up over the first second; the zigzag settles for two, wheels at rest.
    let mut still = start_targets;
    still.wheel_rad_s = [0.0; pipesnake_control::MAX_UNITS];
    for _ in 0..200 {
        cycle(&mut sim, &still);
    }
    let (z0, _) = cycle(&mut sim, &still);
    let op = scheduler::Operator {
        head_speed_m_s: SPEED_M_S,
        omega_add_rad_s: 0.0,
    };
    let mut plan = start;
    let (mut z, mut least) = (z0, f64::INFINITY);
    for k in 1..=(seconds / DT_S) as usize {
        let targets = match method {
            Method::ModuleWise => {
                plan = scheduler::step(&plan, &op, &d.regions, &p);
                joints::joint_targets(&d.curve, &plan, &robot)
            }
            Method::LinkWise => link_shift_targets(
                &backbone,
                &d.curve,
                SPEED_M_S * DT_S * k as f64,
                SPEED_M_S,
                0.0,
                &robot,
            ),
        };
        let (zk, force) = cycle(&mut sim, &targets);
        z = zk;
        least = least.min(force);
    }
    Climb {
        rise_m: z - z0,
        least_wall_force_n: least,
    }
}

#[test]
fn link_wise_shift_slips_down_a_vertical_pipe_where_the_module_wise_control_climbs() {
    let seconds = 6.0;
    let module = climb(Method::ModuleWise, seconds);
    let link = climb(Method::LinkWise, seconds);
    eprintln!(
        "{seconds} s at {SPEED_M_S} m/s up a vertical pipe: module-wise rose {:.1} mm (least wall force {:.0} N), link-wise {:.1} mm (least {:.1} N)",
        module.rise_m * 1e3,
        module.least_wall_force_n,
        link.rise_m * 1e3,
        link.least_wall_force_n
    );
    let commanded = SPEED_M_S * seconds;
    assert!(
        module.rise_m > 0.8 * commanded,
        "module-wise rose {} m of {commanded}",
        module.rise_m
    );
    assert!(link.rise_m < 0.0, "link-wise rose {} m", link.rise_m);
    // The cause: shifted by a link, the zigzag averages to a straight body and its wheels leave
    // the wall (measured 0 N at worst, the module-wise climb never under 441 N).
    assert!(
        link.least_wall_force_n < 0.05 * module.least_wall_force_n,
        "link-wise: {} N on the wall at worst, module-wise {} N",
        link.least_wall_force_n,
        module.least_wall_force_n
    );
}
