//! The kinematics' tick fits the body once, not twice: the body of the tick before is the one it
//! fitted then, taken back when the plan's step says it is that body exactly. These tests hold
//! that shortcut to its promise: every tick's targets bit for bit those of the two-fit
//! function, along whole traverses (a pitch-plane route and a rolled one with the curve on the
//! centre axis: every fit path, the contact offset, F6), across skipped plans and a changed curve;
//! and `Plan::before` rebuilding the last tick's s_h, L_j and modes bit for bit.

use pipesnake_control::geometry::Contact;
use pipesnake_control::joints::{
    on_curve_targets, on_curve_targets_reusing, JointTargets, LastFit,
};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CurveMode, DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

fn designed(roll_rad: f64, curve_mode: CurveMode) -> (RobotParams, DesignedRoute) {
    let robot = RobotParams::default();
    let route = Route {
        inner_diameter_m: 0.203,
        roll_rad,
        curve_mode,
        press_margin_m: 0.003,
        heading_rad: 0.0,
        fittings: vec![
            Fitting::Straight { length_m: 2.0 },
            Fitting::Elbow {
                angle_rad: FRAC_PI_2,
                radius_m: 0.15,
                direction_rad: 0.0,
            },
            Fitting::Straight { length_m: 2.0 },
        ],
    };
    let d = route.design(&robot).unwrap();
    (robot, d)
}

/// Every plan of a traverse at 0.1 m/s with some ω_add.
fn traverse(robot: &RobotParams, d: &DesignedRoute) -> Vec<Plan> {
    let p = SchedulerParams::for_route(robot, d, 0.02, 0.01);
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.1,
        omega_add_rad_s: 0.2,
    };
    let mut plans = vec![plan];
    while plan.head_s_m < d.end_s_m - 1e-9 {
        plan = step(&plan, &op, &d.regions, &p);
        plans.push(plan);
        assert!(plans.len() < 100_000, "the traverse never ended");
    }
    plans
}

fn bits(t: &JointTargets) -> Vec<u64> {
    let n = t.units;
    t.yaw_rad[..n]
        .iter()
        .chain(&t.pitch_rad[..n])
        .chain(&t.wheel_rad_s[..n])
        .map(|v| v.to_bits())
        .chain([
            t.yaw_clamped as u64,
            t.pitch_clamped as u64,
            t.wheel_clamped as u64,
        ])
        .collect()
}

#[test]
fn the_tick_before_is_rebuilt_bit_for_bit() {
    let (robot, d) = designed(0.0, CurveMode::Wall);
    let plans = traverse(&robot, &d);
    let mut switches = 0;
    for w in plans.windows(2) {
        let (was, now) = (&w[0], &w[1]);
        let before = now.before(robot.link_length_m);
        assert_eq!(
            before.head_s_m.to_bits(),
            was.head_s_m.to_bits(),
            "tick {}",
            now.tick
        );
        for j in 0..now.modules {
            assert_eq!(before.length_m[j].to_bits(), was.length_m[j].to_bits());
        }
        assert_eq!(before.mode, was.mode, "tick {}", now.tick);
        switches += (was.mode != now.mode) as usize;
    }
    // Every module extends and contracts once: four mode changes each.
    assert_eq!(switches, 4 * 5, "mode switches crossed");
}

fn check_reuse(roll_rad: f64, curve_mode: CurveMode) {
    let (robot, d) = designed(roll_rad, curve_mode);
    let offset = d.contact();
    let plans = traverse(&robot, &d);
    let mut last = LastFit::default();
    let mut normal = false;
    for plan in &plans[1..] {
        let fresh = on_curve_targets(&d.curve, offset, plan, &robot);
        let reused = on_curve_targets_reusing(&d.curve, offset, plan, &robot, &mut last);
        assert_eq!(bits(&reused), bits(&fresh), "tick {}", plan.tick);
        normal |= plan.mode[..plan.modules].contains(&Mode::Normal);
    }
    assert!(normal, "no module followed the curve");
    // Every tick but the first took the body before from the last.
    assert_eq!(last.reused, plans.len() as u64 - 2);

    // Every other plan (the kinematics missed one): no body to take, the same bits.
    let mut last = LastFit::default();
    for plan in plans[1..].iter().step_by(2) {
        let fresh = on_curve_targets(&d.curve, offset, plan, &robot);
        let got = on_curve_targets_reusing(&d.curve, offset, plan, &robot, &mut last);
        assert_eq!(bits(&got), bits(&fresh), "tick {}", plan.tick);
    }
    assert_eq!(last.reused, 0, "a body of another tick taken");
}

#[test]
fn reusing_the_last_body_changes_no_bit_on_a_pitch_plane_route() {
    check_reuse(0.0, CurveMode::Wall);
}

#[test]
fn reusing_the_last_body_changes_no_bit_rolled_with_the_curve_on_the_centre_axis() {
    check_reuse(-FRAC_PI_4, CurveMode::Centre);
}

#[test]
fn another_curve_or_offset_is_fitted_afresh() {
    let (robot, d) = designed(0.0, CurveMode::Wall);
    let (_, other) = designed(-FRAC_PI_2, CurveMode::Wall);
    let plans = traverse(&robot, &d);
    // A tick in the bend, its predecessor's body kept.
    let k = plans
        .iter()
        .position(|p| p.mode[0] == Mode::Normal)
        .expect("module 1 follows the curve");
    let (was, now) = (&plans[k - 1], &plans[k]);
    let c = d.contact();
    let (offset_moved, axis_moved) = (
        Contact {
            offset_m: c.offset_m + 0.001,
            ..c
        },
        Contact {
            axle_radius_m: c.axle_radius_m + 0.001,
            ..c
        },
    );
    for (curve, offset) in [
        (&other.curve, c),
        (&d.curve, offset_moved),
        (&d.curve, axis_moved),
    ] {
        let mut last = LastFit::default();
        on_curve_targets_reusing(&d.curve, c, was, &robot, &mut last);
        let got = on_curve_targets_reusing(curve, offset, now, &robot, &mut last);
        assert_eq!(last.reused, 0, "a body of another curve or offset taken");
        assert_eq!(
            bits(&got),
            bits(&on_curve_targets(curve, offset, now, &robot))
        );
    }
}
