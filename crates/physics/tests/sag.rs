//! Why case 6 runs ahead of its plan on the plant (README, "Why case 6 runs ahead"): rolled
//! −π/2 in a horizontal pipe, the pitch plane is horizontal and a module's weight hangs on its
//! yaw joints and on the axial friction of its wheels. Braced, every module stays on the pipe's
//! axis; the head module, once it follows the curve into the elbow (pressed only by the 3 mm
//! margin), sinks below the axis, and the braced modules behind it do not.

mod common;

use pipesnake_control::fit::Fit;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{Fitting, Route};
use pipesnake_control::scheduler::{self, Mode, SchedulerParams};
use pipesnake_physics::plant::Physics;
use pipesnake_types::config::PhysicsConfig;

const DT_S: f64 = 0.01;

#[test]
fn rolled_a_quarter_turn_a_module_that_follows_the_curve_sinks_below_the_axis_and_the_braced_ones_do_not(
) {
    let robot = RobotParams {
        wheel_rim_offset_m: 0.03,
        ..Default::default()
    };
    // Case 6: 2 m straight, a 90° elbow of 150 mm turning left in the ground plane, 2 m.
    let mut route = Route::paper_case1();
    route.roll_rad = -std::f64::consts::FRAC_PI_2;
    route.fittings = vec![
        Fitting::Straight { length_m: 2.0 },
        Fitting::Elbow {
            angle_rad: std::f64::consts::FRAC_PI_2,
            radius_m: 0.15,
            direction_rad: -std::f64::consts::FRAC_PI_2,
        },
        Fitting::Straight { length_m: 2.0 },
    ];
    let d = route.design(&robot).unwrap();
    let p = SchedulerParams::for_route(&robot, &d, 0.02, DT_S);
    let mut plan = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
    let mut sim = Physics::new(
        robot,
        d.clone(),
        PhysicsConfig::default(),
        4096,
        Fit::Paper,
        &plan,
    )
    .unwrap();
    let op = scheduler::Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    // The pipe's axis is at z = 0 all along this route (it stays on the ground).
    let (mut braced_worst_z_m, mut head_lowest_z_m, mut rear_worst_z_m) = (0.0f64, 0.0f64, 0.0f64);
    let mut normal_ticks = 0;
    for tick in 1..=1500u64 {
        plan = scheduler::step(&plan, &op, &d.regions, &p);
        let braced = pipesnake_control::joints::braced_yaw_joints(&plan);
        let g = common::track(&mut sim, &d, &plan, &robot, (tick, DT_S), braced);
        let z = |a: usize| g.axle_m[a][2];
        if plan.mode[..5].iter().all(|m| *m == Mode::AntiSlip) {
            // All braced, still in the first straight.
            for a in 0..11 {
                braced_worst_z_m = braced_worst_z_m.max(z(a).abs());
            }
        }
        if plan.mode[0] == Mode::Normal {
            normal_ticks += 1;
            head_lowest_z_m = head_lowest_z_m.min(z(0));
        }
        // Modules 4 and 5 stay braced in the first straight for these 15 s.
        assert_eq!(plan.mode[3], Mode::AntiSlip);
        for a in 6..11 {
            rear_worst_z_m = rear_worst_z_m.max(z(a).abs());
        }
    }
    assert!(
        normal_ticks > 300,
        "module 1 followed the curve {normal_ticks} ticks"
    );
    println!(
        "braced: worst {:.1} mm off the axis; module 1 in normal mode sank to {:.1} mm; modules 4-5 worst {:.1} mm",
        braced_worst_z_m * 1e3,
        head_lowest_z_m * 1e3,
        rear_worst_z_m * 1e3
    );
    assert!(
        braced_worst_z_m < 0.003,
        "braced {braced_worst_z_m} m off the axis"
    );
    assert!(
        head_lowest_z_m < -0.02,
        "module 1 sank only to {head_lowest_z_m} m"
    );
    assert!(
        rear_worst_z_m < 0.005,
        "the braced rear moved {rear_worst_z_m} m off the axis"
    );
}
