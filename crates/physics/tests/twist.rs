//! Why the yaw servos have an integral term on the plant (README, "The braced body twists
//! round the pipe"): driven up a vertical pipe with every module braced, a body whose yaw servos
//! are P only (60 N·m/rad: they give by load / stiffness under the wheels' sideways forces)
//! does not stay across the pipe. Its front module's axles walk round the wall, each turn of
//! the give steering its wheels further (≈ ×3 every 5 s), the zigzag then spans a chord instead
//! of the diameter and the module grows, and the modules behind follow. With the MX-64's I term
//! on the yaw servos (`[physics] yaw_integral_gain_nm_per_rad_s` = 300, not the default: the
//! servos ship without it, and it has a failure of its own, README) they hold their goals under
//! that load and the zigzags stay across the diameter. The term runs on the yaw servos the
//! targets name braced (`braced_yaw`, `[physics] yaw_integral_joints = "braced"`, the default):
//! with no module named, the same plant twists as P-only servos do.

use pipesnake_control::curve::Vector3;
mod common;

use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{Fitting, Route};
use pipesnake_control::scheduler::{self, Mode, SchedulerParams};
use pipesnake_physics::plant::Physics;
use pipesnake_types::config::PhysicsConfig;

const DT_S: f64 = 0.01;

/// What a climb did: the worst sideways offset of any axle from the pipe's axis (along e_p of
/// the axis frame: across the zigzag's plane), the front module's longest axle-to-axle chord,
/// and the head's lag behind the plan at the end, m.
struct Climb {
    worst_sideways_m: f64,
    front_chord_m: f64,
    final_lag_m: f64,
}

/// 28 s up the vertical pipe of case 1's route, every module braced from the start (the head
/// 1.56 m above the elbow's end), the head at 0.05 m/s; the targets name the braced modules'
/// yaw joints (`name_braced`, as the kinematics does) or none.
fn climb(physics: PhysicsConfig, name_braced: bool) -> Climb {
    let robot = RobotParams {
        wheel_rim_offset_m: 0.03,
        ..Default::default()
    };
    // Case 1's straight and elbow, 3 m of vertical pipe after it.
    let mut route = Route::paper_case1();
    route.fittings[2] = Fitting::Straight { length_m: 3.0 };
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, DT_S);
    let mut plan = scheduler::Plan::initial(&p, &d.regions, 3.8).unwrap();
    let mut sim = Physics::new(robot, d.clone(), physics, 4096, Fit::Paper, &plan).unwrap();
    let op = scheduler::Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let mut out = Climb {
        worst_sideways_m: 0.0,
        front_chord_m: 0.0,
        final_lag_m: 0.0,
    };
    for tick in 1..=2800u64 {
        plan = scheduler::step(&plan, &op, &d.regions, &p);
        assert!(plan.mode[..5].iter().all(|m| *m == Mode::AntiSlip));
        let bits = if name_braced {
            pipesnake_control::joints::braced_yaw_joints(&plan)
        } else {
            0
        };
        let g = common::track(&mut sim, &d, &plan, &robot, (tick, DT_S), bits);
        let axle = |a: usize| Vector3::new(g.axle_m[a][0], g.axle_m[a][1], g.axle_m[a][2]);
        for a in 0..11 {
            let c = &d.centre_curve;
            let pose = c.pose_at(c.nearest_arc(&axle(a), plan.head_s_m));
            let o = pose.rotation.inverse() * (axle(a) - pose.position_m);
            out.worst_sideways_m = out.worst_sideways_m.max(o.y.abs());
        }
        out.front_chord_m = out.front_chord_m.max((axle(0) - axle(2)).norm());
        out.final_lag_m = plan.head_s_m - g.head_s_m;
    }
    out
}

#[test]
fn braced_in_a_climb_the_body_twists_round_the_pipe_unless_its_yaw_servos_integrate() {
    let with = || PhysicsConfig {
        yaw_integral_gain_nm_per_rad_s: 300.0,
        yaw_integral_limit_nm: 5.0,
        ..Default::default()
    };
    let (with_i, p_only, unnamed) = std::thread::scope(|s| {
        let a = s.spawn(|| climb(with(), true));
        let b = s.spawn(|| climb(PhysicsConfig::default(), true));
        // The term on braced yaw servos only (the default), but no module named braced: none
        // runs it, and the body twists as with P-only servos.
        let c = s.spawn(|| climb(with(), false));
        (a.join().unwrap(), b.join().unwrap(), c.join().unwrap())
    });
    let braced_chord_m = with_i.front_chord_m;
    println!(
        "yaw servos with their I term: axles at most {:.1} mm sideways, the front module's chord {:.1} mm, the head {:.1} mm behind; P only: {:.1} mm, {:.1} mm, {:.1} mm",
        with_i.worst_sideways_m * 1e3,
        with_i.front_chord_m * 1e3,
        with_i.final_lag_m * 1e3,
        p_only.worst_sideways_m * 1e3,
        p_only.front_chord_m * 1e3,
        p_only.final_lag_m * 1e3
    );
    // Measured 2026-12-22: with the I term 2.4 mm at most, the front module's chord 260.5 mm
    // (the plan's 259); without it 34.9 mm, 285.1 mm (the drive of `sim bench` over the same
    // climb, at the stack config's transition rate: 50 mm, 311 mm).
    assert!(
        with_i.worst_sideways_m < 0.004,
        "{} m",
        with_i.worst_sideways_m
    );
    assert!(
        p_only.worst_sideways_m > 0.025,
        "{} m",
        p_only.worst_sideways_m
    );
    assert!(
        p_only.front_chord_m > braced_chord_m + 0.015,
        "{} m against {braced_chord_m} m",
        p_only.front_chord_m
    );
    println!(
        "the I term on braced yaw servos, none named: {:.1} mm sideways, chord {:.1} mm",
        unnamed.worst_sideways_m * 1e3,
        unnamed.front_chord_m * 1e3
    );
    assert!(
        unnamed.worst_sideways_m > 0.025,
        "{} m",
        unnamed.worst_sideways_m
    );
}
