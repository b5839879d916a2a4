//! The physics plant in-process: the generated model as MuJoCo loads it, the robot braced in
//! its pipes, determinism.

use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Route};
use pipesnake_control::scheduler::{self, SchedulerParams};
use pipesnake_physics::plant::{start_model, Physics, Plant};
use pipesnake_servo::{Command, HoldCause, ServoBackend};
use pipesnake_types::config::PhysicsConfig;

/// The robot of the paper with its wheels' rims where the plant has them (beside the links).
fn robot() -> RobotParams {
    RobotParams {
        wheel_rim_offset_m: 0.03,
        ..Default::default()
    }
}

fn case1() -> (RobotParams, DesignedRoute, scheduler::Plan) {
    let robot = robot();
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

/// The wheels grip with `friction` whatever the links do: their contacts take the wheel's μ
/// (priority over the wall's), a link's the link's (`link_friction`).
#[test]
fn the_wheels_grip_with_their_friction_and_the_links_with_theirs() {
    let (robot, d, start) = case1();
    let physics = PhysicsConfig {
        friction: 0.9,
        link_friction: 0.3,
        ..PhysicsConfig::default()
    };
    let model = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap();
    let mut plant = Plant::new(&model, &physics).unwrap();
    plant.hold_here();
    plant.step(200).unwrap();
    let contacts = plant.contact_frictions();
    let wheels: Vec<f64> = contacts.iter().filter(|c| c.0).map(|c| c.1).collect();
    assert!(wheels.len() >= 10, "{contacts:?}");
    assert!(wheels.iter().all(|m| *m == 0.9), "{wheels:?}");
    // The compiled model: every link's geom and every wall box at 0.3, every wheel at 0.9 with
    // the priority that makes a wheel's contact its own (a link's contact mixes by the larger).
    let m = mujoco_rs::prelude::MjModel::from_xml_string(&model.xml).unwrap();
    let body = |name: &str| {
        m.name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, name)
            .unwrap() as i32
    };
    let links: Vec<i32> = (1..=robot.units() * 2)
        .map(|k| body(&pipesnake_physics::model::names::link(k)))
        .collect();
    let (mut n_link, mut n_wheel, mut n_wall) = (0, 0, 0);
    for g in 0..m.geom_bodyid().len() {
        let (b, mu, prio) = (
            m.geom_bodyid()[g],
            m.geom_friction()[g][0],
            m.geom_priority()[g],
        );
        if b == 0 {
            n_wall += 1;
            assert_eq!((mu, prio), (0.3, 0), "wall geom {g}");
        } else if links.contains(&b) {
            n_link += 1;
            assert_eq!((mu, prio), (0.3, 0), "link geom {g}");
        } else if m.geom_type()[g] == mujoco_rs::prelude::MjtGeomBase::mjGEOM_CYLINDER {
            n_wheel += 1;
            assert_eq!((mu, prio), (0.9, 1), "wheel geom {g}");
        }
    }
    assert_eq!(n_wheel, 2 * robot.units());
    assert!(
        n_link >= robot.units() * 2 && n_wall == model.wall_boxes,
        "{n_link} {n_wall}"
    );
}

#[test]
fn held_in_the_horizontal_pipe_the_robot_stays_braced() {
    let (robot, d, start) = case1();
    let physics = PhysicsConfig::default();
    let mut braced = pipesnake_types::messages::JointTargets::default();
    braced.set_from_control(&pipesnake_control::joints::joint_targets(
        &d.curve, &start, &robot,
    ));
    let mut sim = Physics::new(robot, d, physics, 4096, Fit::Paper, &start).unwrap();
    let t0 = std::time::Instant::now();
    // Inserted at bare contact, the robot is braced by its start plan's targets (the joints
    // press the middle wheels the 3 mm margin into the wall) for half a second, then held in
    // the safe state: from then on it must not move.
    for k in 0..50 {
        braced.header.tick = k + 1;
        sim.cycle(Command::Track(&braced), k * 10_000_000, 0.01);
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
    let robot = robot();
    let mut route = Route::paper_case1();
    route.fittings = vec![pipesnake_control::route::Fitting::Straight { length_m }];
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
    let start = scheduler::Plan::initial(&p, &d.regions, 2.0).unwrap();
    (robot, d, p, start)
}

/// The braced robot driven along a straight pipe at 0.05 m/s for 3.5 s (after 0.5 s from rest)
/// with belts losing `belt_slip` of the motors' turn and the operator adding `omega_add_rad_s`:
/// how far its head moved, m.
fn drive_straight(belt_slip: f64, omega_add_rad_s: f64) -> f64 {
    let (robot, d, p, mut plan) = straight(4.0);
    let physics = PhysicsConfig {
        belt_slip,
        ..PhysicsConfig::default()
    };
    let mut sim = Physics::new(robot, d.clone(), physics, 4096, Fit::Paper, &plan).unwrap();
    for k in 0..50 {
        sim.cycle(Command::Hold(HoldCause::Stale), k * 10_000_000, 0.01);
    }
    let op = scheduler::Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s,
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
    sim.ground_truth().unwrap().head_m[0] - x0
}

#[test]
fn the_wheels_drive_the_braced_robot_along_a_straight_pipe() {
    let moved = drive_straight(0.0, 0.0);
    assert!(
        (moved - 0.175).abs() < 0.005,
        "moved {moved} m in 3.5 s at 0.05 m/s"
    );
}

/// Fig. 18's cause and its remedy on a straight: belts that lose σ = 0.2 of the motors' turn
/// carry the braced robot (1 − σ) as far, and the ω_add of the belt model, σ/(1 − σ)·v/r, makes
/// up for it (what `pipesnake sim omega-add` predicts before it searches a whole case).
#[test]
fn slipping_belts_lose_their_share_of_the_travel_and_the_predicted_omega_add_wins_it_back() {
    let sigma = 0.2;
    let slipping = drive_straight(sigma, 0.0);
    assert!(
        (slipping - (1.0 - sigma) * 0.175).abs() < 0.005,
        "moved {slipping} m in 3.5 s at 0.05 m/s with belt slip {sigma}"
    );
    let omega_add = sigma / (1.0 - sigma) * 0.05 / robot().wheel_radius_m;
    let made_up = drive_straight(sigma, omega_add);
    assert!(
        (made_up - 0.175).abs() < 0.005,
        "moved {made_up} m with belt slip {sigma} and ω_add {omega_add} rad/s"
    );
}

/// Case 1's script: the scheduler one tick on at 0.05 m/s, its paper-fit targets stamped with
/// the tick (k + 1 for call k).
fn case1_script(
    robot: RobotParams,
    d: &DesignedRoute,
    start: scheduler::Plan,
) -> impl FnMut(u64) -> pipesnake_types::messages::JointTargets + '_ {
    let p = SchedulerParams::for_route(&robot, d, 0.02, 0.01);
    let op = scheduler::Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let mut plan = start;
    move |k| {
        plan = scheduler::step(&plan, &op, &d.regions, &p);
        let mut t = pipesnake_types::messages::JointTargets::default();
        t.set_from_control(&pipesnake_control::joints::joint_targets(
            &d.curve, &plan, &robot,
        ));
        t.header.tick = k + 1;
        t
    }
}

fn bit_identical(x: &[f64], y: &[f64]) -> bool {
    x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
}

/// Cycles both plants with `t` at call k: the same servo state, ground truth and (bit for bit)
/// physics state, or the tick named.
fn cycle_both(
    a: &mut Physics,
    b: &mut Physics,
    t: &pipesnake_types::messages::JointTargets,
    k: u64,
) {
    let sa = a.cycle(Command::Track(t), k * 10_000_000, 0.01);
    let sb = b.cycle(Command::Track(t), k * 10_000_000, 0.01);
    assert_eq!(sa, sb, "servo state at tick {}", k + 1);
    assert_eq!(
        a.ground_truth(),
        b.ground_truth(),
        "ground truth at tick {}",
        k + 1
    );
    assert!(
        bit_identical(&a.plant().state(), &b.plant().state()),
        "state at tick {}",
        k + 1
    );
}

/// Two plants driven with the same targets at the same steps: bit-identical states and ground
/// truth, tick by tick.
#[test]
fn the_same_targets_give_bit_identical_ground_truth() {
    let (robot, d, start) = case1();
    let new = || {
        Physics::new(
            robot,
            d.clone(),
            PhysicsConfig::default(),
            4096,
            Fit::Paper,
            &start,
        )
        .unwrap()
    };
    let (mut a, mut b) = (new(), new());
    let mut targets = case1_script(robot, &d, start);
    for k in 0..600u64 {
        cycle_both(&mut a, &mut b, &targets(k), k);
    }
    assert!(a.ground_truth().unwrap().head_m[0] > 1.97, "it moved");
}

/// A plant resumed from a snapshot steps on as the one it was taken of: snapshot a plant
/// moving at tick 300, resume it into a plant built fresh at the same start, drive both with
/// the same targets: bit-identical states, servo states and ground truth, velocities included.
/// A snapshot of another model, a cut one and one that is not a snapshot are refused by name,
/// and leave the plant as it was built.
#[test]
fn a_plant_resumed_from_a_snapshot_steps_on_bit_identically() {
    let (robot, d, start) = case1();
    let build = |config: PhysicsConfig| {
        Physics::new(robot, d.clone(), config, 4096, Fit::Paper, &start).unwrap()
    };
    let mut targets = case1_script(robot, &d, start);
    let mut a = build(PhysicsConfig::default());
    for k in 0..300u64 {
        a.cycle(Command::Track(&targets(k)), k * 10_000_000, 0.01);
    }
    let mut snapshot = Vec::new();
    a.snapshot_into(&mut snapshot);
    assert_eq!(snapshot.len(), a.snapshot_len());
    let moving = a.plant().state();
    assert!(
        moving.iter().skip(1).any(|v| v.abs() > 1e-3),
        "the snapshot is of a moving plant"
    );

    let mut b = build(PhysicsConfig::default());
    let fresh = b.plant().state();
    // Refusals first: each leaves b as built.
    let mut other = build(PhysicsConfig {
        friction: 0.6,
        ..Default::default()
    });
    let err = other.resume(&snapshot).unwrap_err();
    assert!(err.contains("another model"), "{err}");
    let err = b.resume(&snapshot[..snapshot.len() - 1]).unwrap_err();
    assert!(err.contains("state values"), "{err}");
    let err = b.resume(&[0.0; 8]).unwrap_err();
    assert!(err.contains("not a physics plant snapshot"), "{err}");
    let mut poisoned = snapshot.clone();
    let last = poisoned.len() - 1;
    poisoned[last - 1] = f64::NAN; // the tail's yaw servo's integral term
    let err = b.resume(&poisoned).unwrap_err();
    assert!(err.contains("not finite"), "{err}");
    let mut poisoned = snapshot.clone();
    poisoned[last] = f64::from_bits(1 << 40); // which yaw servos run it: 32 bits at most
    let err = b.resume(&poisoned).unwrap_err();
    assert!(err.contains("integral bits"), "{err}");
    assert_eq!(
        b.plant().state(),
        fresh,
        "a refused snapshot leaves the plant as built"
    );
    assert_eq!(b.plant_tick(), None);

    b.resume(&snapshot).unwrap();
    assert_eq!(b.plant_tick(), Some(300));
    assert!(bit_identical(&b.plant().state(), &moving), "resumed state");
    for k in 300..600u64 {
        cycle_both(&mut a, &mut b, &targets(k), k);
    }
}

/// The load a wheel-sized ball is pressed on the wall with in the containment test, N.
const PUSH_N: f64 = 100.0;

/// Wheel-sized balls sent at the wall in every direction, along the straights and through the
/// elbow, and pressed on it with 100 N — more than any axle of the
/// braced robot bears (its joints' stall torque over a link: 7.3 N·m / 0.088 m ≈ 83 N per joint,
/// a few hundred newtons at the most loaded axle): none leaves the pipe.
#[test]
fn a_wheel_cannot_leave_the_pipe_through_its_wall() {
    let (robot, d, _) = case1();
    let physics = PhysicsConfig::default();
    let (walls, _) = pipesnake_physics::model::pipe_geoms(&d, &physics).unwrap();
    let tc = physics.contact_time_constant_s;
    let r = robot.wheel_radius_m;
    let mut balls = String::new();
    let mut at = vec![];
    for (k, s) in [0.5, 1.9, 2.05, 2.12, 2.2, 2.3, 3.0].iter().enumerate() {
        let pose = d.centre_curve.pose_at(*s);
        for q in 0..12 {
            let th = q as f64 * std::f64::consts::TAU / 12.0 + 0.1 * k as f64;
            let m = pose.rotation.matrix();
            let dir = m.column(1) * th.cos() + m.column(2) * th.sin();
            // Starting 5 mm from the wall, moving at it at 0.1 m/s (twice the robot's speed).
            let v = dir * 0.1;
            let p = pose.position_m + dir * (d.bore.radius_m - r - 0.005);
            balls.push_str(&format!(
                "<body name=\"b{k}_{q}\" pos=\"{} {} {}\"><freejoint/><geom type=\"sphere\" size=\"{r}\" mass=\"0.8\" contype=\"1\" conaffinity=\"2\"/></body>\n",
                p.x, p.y, p.z
            ));
            at.push(v);
        }
    }
    let xml = format!(
        "<mujoco><option timestep=\"0.001\" gravity=\"0 0 -9.81\" cone=\"elliptic\"/><default><geom solimp=\"0.99 0.999 0.001\" solref=\"{tc} 1\"/><default class=\"wall\"><geom type=\"box\" contype=\"2\" conaffinity=\"1\"/></default></default><worldbody>{walls}{balls}</worldbody></mujoco>"
    );
    let model = mujoco_rs::prelude::MjModel::from_xml_string(&xml).unwrap();
    let mut data = mujoco_rs::prelude::MjData::new(&model);
    for (b, v) in at.iter().enumerate() {
        let qv = &mut data.qvel_mut()[b * 6..b * 6 + 3];
        qv.copy_from_slice(v.as_slice());
    }
    let mut worst: f64 = f64::NEG_INFINITY;
    let top_z = d
        .centre_curve
        .pose_at(d.centre_curve.length_m())
        .position_m
        .z;
    for _ in 0..1000 {
        // Each ball pressed outward from the centre line, where it now is.
        for b in 0..at.len() {
            let q = &data.qpos()[b * 7..b * 7 + 3];
            let (_, dir) = d.bore.radial(&nalgebra::Vector3::new(q[0], q[1], q[2]));
            let f = dir * PUSH_N;
            data.xfrc_applied_mut()[b + 1][..3].copy_from_slice(f.as_slice());
        }
        data.step();
        for b in 0..at.len() {
            let q = &data.qpos()[b * 7..b * 7 + 3];
            let c = nalgebra::Vector3::new(q[0], q[1], q[2]);
            let out = d.bore.radial(&c).0 + r - d.bore.radius_m;
            // A ball the push drove along the pipe and out of one of its open ends (before the
            // entrance, x < 0, or above the vertical pipe's top) has not gone through a wall.
            if c.x < 0.0 || c.z > top_z {
                continue;
            }
            worst = worst.max(out);
        }
    }
    // The contacts are soft (MuJoCo's default time constant, 0.02 s): under this load a ball
    // sinks a few millimetres into the wall, never through it.
    assert!(
        worst < physics.wall_thickness_m / 2.0,
        "a ball reached {:.2} mm beyond the wall",
        worst * 1e3
    );
    eprintln!(
        "worst reach beyond the wall {:.2} mm under {PUSH_N} N",
        worst * 1e3
    );
}

/// The wheels are measured in the pipe the walls make, which goes on for
/// `ENTRY_EXTENSION_M` past both ends of the route: a point near the wall in that extension is
/// inside it, where the route's own bore (its centre line clamped at the last point) puts it
/// beyond the wall; past the extension both agree.
#[test]
fn the_ground_truth_measures_the_wheels_in_the_pipe_the_walls_make() {
    use pipesnake_physics::model::{built_bore, ENTRY_EXTENSION_M};
    let (_, d, _) = case1();
    let built = built_bore(&d);
    let r = d.bore.radius_m;
    let (entry, end) = (d.centre_curve.pose_at(0.0), d.centre_curve.length_m());
    let exit = d.centre_curve.pose_at(end);
    for (pose, along) in [(exit, 1.0), (entry, -1.0)] {
        let m = pose.rotation.matrix();
        let (t, side) = (m.column(0).into_owned(), m.column(1).into_owned());
        let near_wall =
            |beyond_m: f64| pose.position_m + t * (along * beyond_m) + side * (r - 0.01);
        let inside = near_wall(0.2);
        assert!((built.radial(&inside).0 - (r - 0.01)).abs() < 1e-9);
        assert!(
            d.bore.radial(&inside).0 > r + 0.1,
            "{}",
            d.bore.radial(&inside).0
        );
        let out = near_wall(ENTRY_EXTENSION_M + 0.1);
        assert!((built.radial(&out).0 - (0.1f64.hypot(r - 0.01))).abs() < 1e-9);
    }
}

#[test]
fn a_fitting_has_its_bore_step_and_a_gap_at_each_joint() {
    // Case 1's elbow (centre line 2.0–2.236 m) 3 mm narrower than the pipe, a 20 mm gap 6.5 mm
    // deep at both of its joints. Small balls (5 mm, 50 g) pushed outward gently settle on the
    // wall model where they are; where they rest, against the pipe's bore, shows the bore there.
    // (The contacts are soft in proportion to the acceleration: pushed with 5 N, 100 m/s², such
    // a ball sinks about as deep as a wheel pressed with 100 N, and slips through the seams of
    // the bend's rings; with 0.2 N it sinks under a millimetre.)
    const PROBE_PUSH_N: f64 = 0.2;
    let (_, d, _) = case1();
    let physics = PhysicsConfig {
        fitting_bore_step_m: 0.003,
        fitting_gap_m: 0.02,
        fitting_gap_depth_m: 0.0065,
        ..Default::default()
    };
    let (walls, boxes) = pipesnake_physics::model::pipe_geoms(&d, &physics).unwrap();
    let (_, plain) = pipesnake_physics::model::pipe_geoms(&d, &PhysicsConfig::default()).unwrap();
    // Two more rings (one gap at each joint), 24 boxes each.
    assert_eq!(boxes, plain + 2 * physics.wall_boxes as usize);
    let tc = physics.contact_time_constant_s;
    let probe_r = 0.005;
    let places = [
        ("pipe before", 1.0),
        ("gap before", 1.99),
        ("elbow", 2.12),
        ("gap after", 2.2456),
        ("pipe after", 3.0),
    ];
    let mut balls = String::new();
    let mut count = 0;
    for (k, (_, s)) in places.iter().enumerate() {
        let pose = d.centre_curve.pose_at(*s);
        for q in 0..4 {
            let th = q as f64 * std::f64::consts::FRAC_PI_2 + 0.3;
            let m = pose.rotation.matrix();
            let dir = m.column(1) * th.cos() + m.column(2) * th.sin();
            let p = pose.position_m + dir * (d.bore.radius_m - 0.02);
            balls.push_str(&format!(
                "<body name=\"b{k}_{q}\" pos=\"{} {} {}\"><freejoint/><geom type=\"sphere\" size=\"{probe_r}\" mass=\"0.05\" contype=\"1\" conaffinity=\"2\"/></body>\n",
                p.x, p.y, p.z
            ));
            count += 1;
        }
    }
    let xml = format!(
        "<mujoco><option timestep=\"0.001\" gravity=\"0 0 0\" cone=\"elliptic\"/><default><geom solimp=\"0.99 0.999 0.001\" solref=\"{tc} 1\"/><default class=\"wall\"><geom type=\"box\" contype=\"2\" conaffinity=\"1\"/></default></default><worldbody>{walls}{balls}</worldbody></mujoco>"
    );
    let model = mujoco_rs::prelude::MjModel::from_xml_string(&xml).unwrap();
    let mut data = mujoco_rs::prelude::MjData::new(&model);
    for _ in 0..1500 {
        for b in 0..count {
            let q = &data.qpos()[b * 7..b * 7 + 3];
            let (_, dir) = d.bore.radial(&nalgebra::Vector3::new(q[0], q[1], q[2]));
            let f = dir * PROBE_PUSH_N;
            data.xfrc_applied_mut()[b + 1][..3].copy_from_slice(f.as_slice());
        }
        data.step();
    }
    // Where each place's balls rest: the wall's radius there, less the ball's sinking.
    let rest: Vec<f64> = (0..places.len())
        .map(|k| {
            (0..4)
                .map(|q| {
                    let b = k * 4 + q;
                    let c = &data.qpos()[b * 7..b * 7 + 3];
                    d.bore.radial(&nalgebra::Vector3::new(c[0], c[1], c[2])).0 + probe_r
                })
                .sum::<f64>()
                / 4.0
        })
        .collect();
    for ((name, s), r) in places.iter().zip(&rest) {
        eprintln!("{name} (s = {s} m): wall at {:.2} mm", r * 1e3);
    }
    let pipe = 0.5 * (rest[0] + rest[4]);
    // The same push sinks the balls equally everywhere: the differences are the geometry's.
    assert!(
        (pipe - d.bore.radius_m).abs() < 0.002,
        "pipe wall at {pipe}"
    );
    for (k, expected) in [(1, 0.0065), (2, -0.003), (3, 0.0065)] {
        assert!(
            (rest[k] - pipe - expected).abs() < 0.001,
            "{}: {:.2} mm from the pipe's wall, expected {:.1}",
            places[k].0,
            (rest[k] - pipe) * 1e3,
            expected * 1e3
        );
    }
}

#[test]
fn a_robot_that_cannot_be_built_is_named_and_mujocos_own_refusal_passed_on() {
    let (robot, d, start) = case1();
    let physics = PhysicsConfig {
        link_height_m: 0.08,
        ..Default::default()
    };
    let e = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap_err();
    assert!(e.to_string().contains("physics.link_height_m"), "{e}");
    let physics = PhysicsConfig {
        wheel_mass_kg: 0.5,
        ..Default::default()
    };
    let e = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap_err();
    assert!(e.to_string().contains("physics.wheel_mass_kg"), "{e}");
    let physics = PhysicsConfig {
        wheel_integral_limit_nm: robot.wheel_torque_nm,
        ..Default::default()
    };
    let e = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap_err();
    assert!(
        e.to_string().contains("physics.wheel_integral_limit_nm"),
        "{e}"
    );
    let physics = PhysicsConfig::default();
    let mut model = start_model(&robot, &d, &physics, Fit::Paper, &start).unwrap();
    model.xml = model.xml.replace("joint=\"yaw3\"", "joint=\"yaw99\"");
    let e = Plant::new(&model, &physics)
        .err()
        .expect("MuJoCo must refuse it");
    let msg = e.to_string();
    assert!(
        msg.contains("MuJoCo rejected the model") && msg.contains("yaw99"),
        "{msg}"
    );
}

/// A step that goes unstable (here: a NaN target) is the backend's failure, with the servos
/// reported stale, never a hang or a robot silently reset.
#[test]
fn an_unstable_step_fails_the_plant_with_the_reason() {
    let (robot, d, start) = case1();
    let mut sim =
        Physics::new(robot, d, PhysicsConfig::default(), 4096, Fit::Paper, &start).unwrap();
    sim.cycle(Command::Hold(HoldCause::Stale), 0, 0.01);
    assert_eq!(sim.failure(), None);
    let mut t = pipesnake_types::messages::JointTargets::default();
    t.units = 11;
    t.yaw_rad[3] = f64::NAN;
    t.header.tick = 2;
    let st = sim.cycle(Command::Track(&t), 10_000_000, 0.01);
    let why = sim.failure().expect("unstable");
    assert!(why.contains("unstable"), "{why}");
    assert!(st.blind(), "servos reported stale");
}
