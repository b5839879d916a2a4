//! Property tests over random valid routes: the scheduler always finishes, nothing is NaN,
//! L_j stays in [L_min, 4l], at most one transition runs at a time, and joint limits are never
//! exceeded silently (a clamped target is flagged and sits exactly at its limit; an unflagged one
//! is the unclamped value).

use pipesnake_control::joints::joint_targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CurveMode, Fitting, Route};
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use proptest::prelude::*;

fn bend() -> impl Strategy<Value = Fitting> {
    (
        0.3f64..std::f64::consts::PI,
        0.11f64..0.5,
        -std::f64::consts::PI..std::f64::consts::PI,
    )
        .prop_map(|(angle_rad, radius_m, direction_rad)| Fitting::Elbow {
            angle_rad,
            radius_m,
            direction_rad,
        })
}

/// A route of 2 m straights around `bends`, each followed by its gap (the last by 2 m).
fn route_of(
    bends: Vec<(Fitting, f64)>,
    roll_rad: f64,
    curve_mode: CurveMode,
    press_margin_m: f64,
) -> Route {
    let mut fittings = vec![Fitting::Straight { length_m: 2.0 }];
    let last = bends.len() - 1;
    for (k, (b, gap)) in bends.into_iter().enumerate() {
        fittings.push(b);
        fittings.push(Fitting::Straight {
            length_m: if k == last { 2.0 } else { gap },
        });
    }
    Route {
        inner_diameter_m: 0.203,
        roll_rad,
        curve_mode,
        press_margin_m,
        heading_rad: 0.3,
        fittings,
    }
}

fn route() -> impl Strategy<Value = Route> {
    (
        prop::collection::vec((bend(), 0.1f64..2.5), 1..4),
        -3.2f64..3.2,
        prop_oneof![Just(CurveMode::Wall), Just(CurveMode::Centre)],
        0.0f64..0.006,
    )
        .prop_map(|(bends, roll_rad, curve_mode, press_margin_m)| {
            route_of(bends, roll_rad, curve_mode, press_margin_m)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn random_routes_behave(r in route(), pitch_limit in 0.6f64..2.5, yaw_limit in 0.3f64..2.0) {
        let free = RobotParams { pitch_limit_rad: std::f64::consts::PI, yaw_limit_rad: std::f64::consts::PI,
            wheel_speed_limit_rad_s: 1e9, ..RobotParams::default() };
        let limited = RobotParams { pitch_limit_rad: pitch_limit, yaw_limit_rad: yaw_limit,
            wheel_speed_limit_rad_s: 2.0, ..RobotParams::default() };
        let d = r.design(&free).unwrap();
        let p = SchedulerParams::for_route(&free, &d, 0.05, 0.02);
        let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
        let op = Operator { head_speed_m_s: 0.1, omega_add_rad_s: 0.3 };
        let mut ticks = 0;
        let mut transitions_seen = 0;
        loop {
            let done = plan.head_s_m >= d.end_s_m - 1e-12 && plan.mode[..5].iter().all(|m| *m == Mode::AntiSlip);
            if done { break; }
            prop_assert!(ticks < 60_000, "scheduler stuck: {:?}", plan);
            plan = step(&plan, &op, &d.regions, &p);
            ticks += 1;
            let busy = plan.mode[..5].iter().filter(|m| matches!(m, Mode::Extending | Mode::Contracting)).count();
            prop_assert!(busy <= 1);
            transitions_seen = transitions_seen.max(plan.transitions);
            for j in 0..5 {
                let len = plan.length_m[j];
                prop_assert!(len >= d.anti_slip.l_min_m - 1e-12 && len <= 0.352 + 1e-12, "L_{} = {}", j + 1, len);
                match plan.mode[j] {
                    Mode::Normal => prop_assert_eq!(len, 0.352),
                    Mode::AntiSlip => prop_assert_eq!(len, d.anti_slip.l_min_m),
                    _ => {}
                }
                // An anti-slip module never sits in a curved region.
                if plan.mode[j] == Mode::AntiSlip {
                    let (front, rear) = plan.module_ends(j, 0.088);
                    for reg in d.regions.as_slice() {
                        prop_assert!(!(front > reg.start_s_m + 1e-9 && rear < reg.end_s_m - 1e-9),
                            "module {} braced inside a bend", j + 1);
                    }
                }
            }
            let raw = joint_targets(&d.curve, &plan, &free);
            let out = joint_targets(&d.curve, &plan, &limited);
            for u in 0..11 {
                prop_assert!(raw.yaw_rad[u].is_finite() && raw.wheel_rad_s[u].is_finite());
                let flagged = out.yaw_clamped & (1 << u) != 0;
                prop_assert_eq!(flagged, raw.yaw_rad[u].abs() > yaw_limit);
                prop_assert_eq!(out.yaw_rad[u], if flagged { yaw_limit.copysign(raw.yaw_rad[u]) } else { raw.yaw_rad[u] });
                let wflag = out.wheel_clamped & (1 << u) != 0;
                prop_assert_eq!(wflag, raw.wheel_rad_s[u].abs() > 2.0);
                prop_assert!(out.wheel_rad_s[u].abs() <= 2.0);
            }
            for q in 0..10 {
                prop_assert!(raw.pitch_rad[q].is_finite());
                let flagged = out.pitch_clamped & (1 << q) != 0;
                prop_assert_eq!(flagged, raw.pitch_rad[q].abs() > pitch_limit);
                prop_assert!(out.pitch_rad[q].abs() <= pitch_limit);
                prop_assert_eq!(out.pitch_rad[q], if flagged { pitch_limit.copysign(raw.pitch_rad[q]) } else { raw.pitch_rad[q] });
            }
        }
        // Every module went through every region (after merging) once.
        prop_assert_eq!(transitions_seen as usize, 2 * 5 * d.regions.as_slice().len());
    }
}

/// Random routes whose bends all lie in the robot's pitch plane (each elbow turns toward the
/// robot's +e_y or −e_y for its roll), where the on-curve fit holds its goals.
fn pitch_plane_route() -> impl Strategy<Value = Route> {
    elbow_route(0.11..0.5, |roll, u| {
        roll + if u < 0.0 { std::f64::consts::PI } else { 0.0 }
    })
}

/// Random routes of elbows turning any way (direction and roll each over a whole turn).
fn rolled_route() -> impl Strategy<Value = Route> {
    elbow_route(0.15..0.5, |_, u| u)
}

/// One or two elbows of `radius_m` (0.3 rad to π/2, 1.2–2.5 m apart) at a random roll, both
/// curve modes and press margins of 0–6 mm, each elbow turning `direction(roll, u)` for a
/// uniform u in [−3.2, 3.2).
fn elbow_route(
    radius_m: std::ops::Range<f64>,
    direction: fn(f64, f64) -> f64,
) -> impl Strategy<Value = Route> {
    (
        prop::collection::vec(
            (
                0.3f64..std::f64::consts::FRAC_PI_2,
                radius_m,
                -3.2f64..3.2,
                1.2f64..2.5,
            ),
            1..3,
        ),
        -3.2f64..3.2,
        prop_oneof![Just(CurveMode::Wall), Just(CurveMode::Centre)],
        0.0f64..0.006,
    )
        .prop_map(move |(bends, roll_rad, curve_mode, press_margin_m)| {
            let bends = bends
                .into_iter()
                .map(|(angle_rad, radius_m, u, gap)| {
                    (
                        Fitting::Elbow {
                            angle_rad,
                            radius_m,
                            direction_rad: direction(roll_rad, u),
                        },
                        gap,
                    )
                })
                .collect();
            route_of(bends, roll_rad, curve_mode, press_margin_m)
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 8, ..ProptestConfig::default() })]

    /// The on-curve fit on random pitch-plane routes ([`keeps_the_wheels_on_the_wall`]).
    #[test]
    fn the_on_curve_fit_keeps_the_wheels_on_the_wall(r in pitch_plane_route()) {
        keeps_the_wheels_on_the_wall(&r)?;
    }

    /// And on random routes whose bends turn any way for the robot's roll (yaw bends and mixed
    /// ones for the body: F6 and F7 at work).
    #[test]
    fn the_on_curve_fit_keeps_the_wheels_on_the_wall_in_any_bend(r in rolled_route()) {
        keeps_the_wheels_on_the_wall(&r)?;
    }
}

/// The on-curve fit over a whole traverse of `r`: on every tick nothing NaN and no joint moving
/// further than an MX-64 can in a tick (78 rpm); on every fifth tick (placing the body costs four
/// least-squares fits) no wheel beyond the press margin by more than 0.5 mm, the body placed by
/// its braced modules where the fit puts them.
fn keeps_the_wheels_on_the_wall(r: &Route) -> Result<(), TestCaseError> {
    use pipesnake_control::fit::fit_on_curve;
    use pipesnake_control::fk::place_on_curve_at;
    use pipesnake_control::joints::on_curve_targets;
    let robot = RobotParams {
        pitch_limit_rad: std::f64::consts::PI,
        yaw_limit_rad: std::f64::consts::PI,
        wheel_speed_limit_rad_s: 1e9,
        ..RobotParams::default()
    };
    let d = r.design(&robot).unwrap();
    let dt = 0.01;
    let p = SchedulerParams::for_route(&robot, &d, 0.02, dt);
    let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
    let op = Operator {
        head_speed_m_s: 0.1,
        omega_add_rad_s: 0.0,
    };
    let (contact, offset) = (d.contact(), d.curve_contact_offset_m);
    let step_limit = 78.0 * std::f64::consts::TAU / 60.0 * dt;
    let mut last: Option<pipesnake_control::joints::JointTargets> = None;
    let mut worst = f64::NEG_INFINITY;
    while !(plan.head_s_m >= d.end_s_m - 1e-12
        && plan.mode[..5].iter().all(|m| *m == Mode::AntiSlip))
    {
        prop_assert!(plan.tick < 60_000, "scheduler stuck");
        let on = pipesnake_control::fit::FitOn {
            fit: pipesnake_control::fit::Fit::OnCurve,
            curve: &d.curve,
            contact,
        };
        plan = pipesnake_control::fit::scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
        let t = on_curve_targets(&d.curve, contact, &plan, &robot);
        prop_assert!(t
            .yaw_rad
            .iter()
            .chain(&t.pitch_rad)
            .chain(&t.wheel_rad_s)
            .all(|v| v.is_finite()));
        if let Some(prev) = &last {
            let joints = [
                ("yaw", &t.yaw_rad[..11], &prev.yaw_rad[..11]),
                ("pitch", &t.pitch_rad[..10], &prev.pitch_rad[..10]),
            ];
            for (kind, now, before) in joints {
                for (u, (a, b)) in now.iter().zip(before).enumerate() {
                    prop_assert!(
                        (a - b).abs() <= step_limit,
                        "tick {} {kind} {}",
                        plan.tick,
                        u + 1
                    );
                }
            }
        }
        last = Some(t);
        if plan.tick % 5 != 0 {
            continue;
        }
        let arcs = fit_on_curve(&d.curve, contact, &plan, &robot).axle_s_m;
        let body = place_on_curve_at(
            &t.yaw_rad[..11],
            &t.pitch_rad[..10],
            &plan,
            &arcs,
            &d.curve,
            offset,
            &robot,
        );
        for a in 0..11 {
            worst = worst.max(d.bore.wheel_penetration_m(
                &body.axle_m[a],
                &body.axle_direction(a),
                robot.wheel_radius_m,
                robot.wheel_rim_offset_m,
            ));
        }
    }
    prop_assert!(
        worst - d.anti_slip.press_margin_m <= 0.0005,
        "worst penetration {} beyond the margin",
        worst - d.anti_slip.press_margin_m
    );
    Ok(())
}
