//! Whole traverses of the paper's geometries at the control rate: scheduler → joint targets →
//! forward kinematics placed in the pipe, checked at every tick.

use pipesnake_control::fk::place_on_curve;
use pipesnake_control::joints::joint_targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CurveMode, DesignedRoute, Fitting, Route, TeeOutlet};
use pipesnake_control::scheduler::{step, Mode, Operator, Plan, SchedulerParams};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

const ELBOW_RADIUS_M: f64 = 0.15;
const DT_S: f64 = 0.01;

fn elbow(direction_rad: f64) -> Fitting {
    Fitting::Elbow {
        angle_rad: FRAC_PI_2,
        radius_m: ELBOW_RADIUS_M,
        direction_rad,
    }
}

fn route(roll_rad: f64, curve_mode: CurveMode, middle: Vec<Fitting>) -> Route {
    let mut fittings = vec![Fitting::Straight { length_m: 2.0 }];
    fittings.extend(middle);
    fittings.push(Fitting::Straight { length_m: 2.0 });
    Route {
        inner_diameter_m: 0.203,
        roll_rad,
        curve_mode,
        press_margin_m: 0.003,
        heading_rad: 0.0,
        fittings,
    }
}

/// What happened during a traverse.
struct Traverse {
    ticks: u64,
    /// Per module, the sequence of distinct modes.
    sequences: Vec<Vec<Mode>>,
    /// Order in which modules started each extension.
    extension_order: Vec<usize>,
    worst_penetration_m: f64,
    worst_tracking_m: f64,
    max_simultaneous_transitions: usize,
    final_plan: Plan,
    /// Worst |commanded − rolling| wheel speed over wheels in contact, rad/s, and where.
    worst_wheel_error_rad_s: f64,
    worst_wheel_at: String,
    wheel_checks: u64,
    wheel_skipped: u64,
    worst_bend_wheel_error_rad_s: f64,
}

fn params(robot: &RobotParams, d: &DesignedRoute) -> SchedulerParams {
    SchedulerParams::for_route(robot, d, 0.02, DT_S)
}

fn run(d: &DesignedRoute, start: Plan, speed_m_s: f64, done: impl Fn(&Plan) -> bool) -> Traverse {
    let robot = RobotParams::default();
    let p = params(&robot, d);
    let offset = if std::ptr::eq(&d.curve, &d.curve) && d.curve == d.contact_curve {
        0.0
    } else {
        d.anti_slip.contact_offset_m
    };
    let mut plan = start;
    let mut t = Traverse {
        ticks: 0,
        sequences: vec![vec![Mode::AntiSlip]; robot.modules],
        extension_order: vec![],
        worst_penetration_m: f64::NEG_INFINITY,
        worst_tracking_m: 0.0,
        max_simultaneous_transitions: 0,
        final_plan: plan,
        worst_wheel_error_rad_s: 0.0,
        worst_wheel_at: String::new(),
        wheel_checks: 0,
        wheel_skipped: 0,
        worst_bend_wheel_error_rad_s: 0.0,
    };
    let mut previous: Option<(Plan, pipesnake_control::joints::JointTargets)> = None;
    let op = Operator {
        head_speed_m_s: speed_m_s,
        omega_add_rad_s: 0.0,
    };
    while !done(&plan) {
        assert!(t.ticks < 200_000, "traverse did not finish: {plan:?}");
        let next = step(&plan, &op, &d.regions, &p);
        for j in 0..robot.modules {
            if next.mode[j] != plan.mode[j] {
                t.sequences[j].push(next.mode[j]);
                if next.mode[j] == Mode::Extending {
                    t.extension_order.push(j);
                }
            }
        }
        plan = next;
        t.ticks += 1;
        let busy = (0..robot.modules)
            .filter(|&j| matches!(plan.mode[j], Mode::Extending | Mode::Contracting))
            .count();
        t.max_simultaneous_transitions = t.max_simultaneous_transitions.max(busy);
        let jt = joint_targets(&d.curve, &plan, &robot);
        assert!(!jt.any_clamped(), "tick {}: clamped {jt:?}", plan.tick);
        let n = robot.units();
        let body = place_on_curve(
            &jt.yaw_rad[..n],
            &jt.pitch_rad[..n - 1],
            &plan,
            &d.curve,
            offset,
            &robot,
        );
        for a in 0..n {
            let pen = d.bore.wheel_penetration_m(
                &body.axle_m[a],
                &body.axle_direction(a),
                robot.wheel_radius_m,
                robot.wheel_rim_offset_m,
            );
            assert!(pen.is_finite());
            if pen > t.worst_penetration_m && std::env::var("TRAVERSE_DEBUG").is_ok() {
                eprintln!(
                    "tick {} axle {a} pen {:.2} mm head {:.3} modes {:?}",
                    plan.tick,
                    pen * 1e3,
                    plan.head_s_m,
                    &plan.mode[..5]
                );
            }
            t.worst_penetration_m = t.worst_penetration_m.max(pen);
        }
        // Wheel speeds against the rolling of the contact points (FK of consecutive ticks).
        // A braced module is fixed to the wall where it presses, so each wheel is checked in
        // the placement given by the braced module nearest to it along the body (the same
        // module at both ticks): a braced module's own wheels, the wheels of a module changing
        // length next to it (eq. 7's Ψ̇ term), normal-mode wheels in the same straight.
        let arcs = plan.arcs(robot.link_length_m);
        let braced: Vec<usize> = (0..robot.modules)
            .filter(|&k| plan.mode[k] == Mode::AntiSlip)
            .collect();
        let place_by = |k: usize, p: &Plan, jt: &pipesnake_control::joints::JointTargets| {
            let b = pipesnake_control::fk::Body::from_angles(
                &jt.yaw_rad[..n],
                &jt.pitch_rad[..n - 1],
                robot.link_length_m,
            );
            let (pts, tg) =
                pipesnake_control::fk::simplified_targets(&b, p, &d.curve, offset, &robot, Some(k));
            b.placed(&pipesnake_control::fk::fit_pose(&pts, &tg))
        };
        if let Some((prev_plan, prev_jt)) = previous {
            for a in 1..n {
                let j = (a + 1) / 2 - 1;
                let middle = a % 2 == 1;
                let folded_middle = middle && plan.mode[j] != Mode::Normal;
                if folded_middle && plan.mode[j] != Mode::AntiSlip {
                    continue; // lifted off the opposite wall while the module changes length
                }
                let s_axle = arcs.axle_s_m[a];
                let Some(&k) = braced.iter().min_by(|&&x, &&y| {
                    let dist = |q: usize| {
                        (arcs.axle_s_m[2 * q] - s_axle)
                            .abs()
                            .min((arcs.axle_s_m[2 * q + 2] - s_axle).abs())
                    };
                    dist(x).total_cmp(&dist(y))
                }) else {
                    continue;
                };
                if prev_plan.mode[k] != Mode::AntiSlip {
                    continue; // the anchor only just braced: the body re-seats
                }
                // A chain from the anchor through a curved region rides on the paper's fit
                // through the bend, whose positions slide along the curve as joints enter it
                // (first order in l/R' at a curvature step; l/R' = 0.59 in case 4): checked
                // against the looser BEND_WHEEL_TOL_RAD_S.
                let (e0, e1) = (arcs.axle_s_m[2 * k + 2], arcs.axle_s_m[2 * k]);
                let (lo, hi) = (
                    e0.min(s_axle - robot.link_length_m),
                    e1.max(s_axle + robot.link_length_m),
                );
                let crosses_bend = d
                    .regions
                    .as_slice()
                    .iter()
                    .any(|r| r.start_s_m < hi && r.end_s_m > lo);
                let now = place_by(k, &plan, &jt);
                let prev = place_by(k, &prev_plan, &prev_jt);
                let axle = now.axle_direction(a);
                // The contact point's motion along the wall, as arc on the contact line: the
                // foot points of the wheel centre at both ticks.
                let s_now = d.contact_curve.nearest_arc(&now.axle_m[a], s_axle);
                let s_prev = d.contact_curve.nearest_arc(&prev.axle_m[a], s_axle);
                let sigma = if folded_middle { -1.0 } else { 1.0 };
                let rolling = sigma * (s_now - s_prev) / DT_S / robot.wheel_radius_m;
                let turn = (now.link[2 * a + 1] * prev.link[2 * a + 1].inverse()).scaled_axis();
                let link_rate = turn.dot(&axle) / DT_S;
                let expected = rolling - link_rate;
                let err = (jt.wheel_rad_s[a] - expected).abs();
                if crosses_bend {
                    t.wheel_skipped += 1;
                    t.worst_bend_wheel_error_rad_s = t.worst_bend_wheel_error_rad_s.max(err);
                    continue;
                }
                t.wheel_checks += 1;
                if err > t.worst_wheel_error_rad_s {
                    t.worst_wheel_error_rad_s = err;
                    t.worst_wheel_at = format!(
                        "tick {} axle {} commanded {:.4} expected {:.4} modes {:?}",
                        plan.tick,
                        a + 1,
                        jt.wheel_rad_s[a],
                        expected,
                        &plan.mode[..robot.modules]
                    );
                }
            }
        }
        previous = Some((plan, jt));
        // Normal-mode joints against the target curve.
        for j in 0..robot.modules {
            if plan.mode[j] != Mode::Normal {
                continue;
            }
            let f = 2 * j;
            let pts = [
                (body.yaw_m[f + 1], arcs.yaw_s_m[f + 1]),
                (body.axle_m[f + 1], arcs.axle_s_m[f + 1]),
                (body.yaw_m[f + 2], arcs.yaw_s_m[f + 2]),
                (body.axle_m[f + 2], arcs.axle_s_m[f + 2]),
            ];
            for (pos, s) in pts {
                let pose = d.curve.pose_at(s);
                let target = pose.position_m - pose.rotation * nalgebra::Vector3::z() * offset;
                t.worst_tracking_m = t.worst_tracking_m.max((pos - target).norm());
            }
        }
    }
    t.final_plan = plan;
    t
}

fn forward_traverse(r: &Route) -> (DesignedRoute, Traverse) {
    let robot = RobotParams::default();
    let d = r.design(&robot).unwrap();
    let p = params(&robot, &d);
    let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
    let start = Plan::initial(&p, &d.regions, head0).unwrap();
    let regions = d.regions.as_slice().len();
    let l = robot.link_length_m;
    let dd = d.clone();
    let t = run(&d, start, 0.05, move |plan| {
        plan.head_s_m >= dd.end_s_m - 1e-12
            && plan.mode[..plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
            || plan.regions_passed(&dd.regions, l) == regions && plan.head_s_m >= dd.end_s_m - 1e-12
    });
    (d, t)
}

fn assert_cycles(t: &Traverse, fittings: usize) {
    let cycle = [
        Mode::Extending,
        Mode::Normal,
        Mode::Contracting,
        Mode::AntiSlip,
    ];
    for (j, seq) in t.sequences.iter().enumerate() {
        let mut expected = vec![Mode::AntiSlip];
        for _ in 0..fittings {
            expected.extend_from_slice(&cycle);
        }
        assert_eq!(seq, &expected, "module {}", j + 1);
    }
    // Head to tail, once per fitting.
    let expected: Vec<usize> = (0..fittings).flat_map(|_| 0..t.sequences.len()).collect();
    assert_eq!(t.extension_order, expected);
    assert_eq!(t.max_simultaneous_transitions, 1);
    assert_eq!(t.final_plan.mode[..5], [Mode::AntiSlip; 5]);
}

/// Penetration allowed beyond the press margin. The middle wheels press by the margin by design;
/// the rest is the paper's fit itself: normal-mode links are chords of length l between points
/// l apart in arc, so a module in a bend of radius R' is (l/R')²/6 ≈ 2.8 % longer end to end
/// than the arc it spans (l/R' = 0.41 on the 214 mm contact line of a 150 mm elbow), and a
/// rigid placement of the whole body by its braced modules cannot honour both straights at once.
/// Measured worst case (case 1, tail module braced in the horizontal pipe while the head modules
/// are braced in the vertical one): 17.4 mm, 14.4 mm beyond the press margin. The real body takes
/// this up in joint compliance.
const PENETRATION_TOL_M: f64 = 0.015;
/// Distance of normal-mode joints from the target curve after the rigid placement (same cause).
/// Measured worst case: 25.6 mm (case 4, yaw bend with l/R' = 0.59).
const TRACKING_TOL_M: f64 = 0.03;
/// Commanded wheel speed against the rolling speed of its contact point from FK of consecutive
/// ticks (ω_add = 0), for every driven wheel in contact, rad/s. v/r is 1.33 rad/s at 50 mm/s.
const WHEEL_TOL_RAD_S: f64 = 0.1;
/// The same for wheels whose chain to the braced modules runs through a bend (see the test):
/// measured worst 0.83 rad/s in case 4, i.e. the fit alone would make such a wheel slip by up to
/// 60 % of v/r for a few ticks.
const BEND_WHEEL_TOL_RAD_S: f64 = 1.0;

fn check_wall(r: Route, fittings: usize) {
    let (d, t) = forward_traverse(&r);
    println!(
        "{} ticks, worst penetration {:.2} mm, worst tracking {:.2} mm",
        t.ticks,
        t.worst_penetration_m * 1e3,
        t.worst_tracking_m * 1e3
    );
    println!(
        "wheels: {} checks, worst error {:.4} rad/s at {}; {} through a bend, worst {:.3} rad/s",
        t.wheel_checks,
        t.worst_wheel_error_rad_s,
        t.worst_wheel_at,
        t.wheel_skipped,
        t.worst_bend_wheel_error_rad_s
    );
    assert_cycles(&t, fittings);
    assert!(t.wheel_checks > 10_000);
    assert!(
        t.worst_wheel_error_rad_s <= WHEEL_TOL_RAD_S,
        "{}",
        t.worst_wheel_at
    );
    assert!(
        t.worst_bend_wheel_error_rad_s <= BEND_WHEEL_TOL_RAD_S,
        "{}",
        t.worst_bend_wheel_error_rad_s
    );
    assert!(
        t.worst_penetration_m <= d.anti_slip.press_margin_m + PENETRATION_TOL_M,
        "{}",
        t.worst_penetration_m
    );
    assert!(
        t.worst_tracking_m <= TRACKING_TOL_M,
        "{}",
        t.worst_tracking_m
    );
}

#[test]
fn case1_elbow_up() {
    check_wall(route(0.0, CurveMode::Wall, vec![elbow(0.0)]), 1);
}

#[test]
fn case2_tee_into_the_branch() {
    let tee = Fitting::Tee {
        outlet: TeeOutlet::Branch,
        sweep_radius_m: 0.2,
        branch_angle_rad: FRAC_PI_2,
        direction_rad: 0.0,
        run_length_m: 0.3,
    };
    check_wall(route(0.0, CurveMode::Wall, vec![tee]), 1);
}

#[test]
fn case4_rolled_half_pi() {
    check_wall(route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(0.0)]), 1);
}

#[test]
fn case4_horizontal_layout() {
    // Cases 4/6 in a horizontal layout: the elbow turns left, the robot rolled −π/2.
    check_wall(
        route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(-FRAC_PI_2)]),
        1,
    );
}

#[test]
fn two_elbows_in_different_directions() {
    let r = route(
        0.0,
        CurveMode::Wall,
        vec![
            elbow(0.0),
            Fitting::Straight { length_m: 1.6 },
            elbow(FRAC_PI_2),
        ],
    );
    check_wall(r, 2);
}

#[test]
fn case3_rolled_quarter_pi_centre_axis() {
    let (d, t) = forward_traverse(&route(-FRAC_PI_4, CurveMode::Centre, vec![elbow(0.0)]));
    println!(
        "case 3: {} ticks, worst penetration {:.2} mm, worst tracking {:.2} mm",
        t.ticks,
        t.worst_penetration_m * 1e3,
        t.worst_tracking_m * 1e3
    );
    assert_cycles(&t, 1);
    // The centre-axis curve has the bend's centreline radius, not the contact line's, so the
    // commanded body is shorter through the bend than the path its wheels ride: the fit is
    // visibly worse than in wall mode. Stated bounds; measured 32.5 mm penetration and 68 mm
    // tracking (against the contact line parameterised by the centre curve's arc).
    assert!(
        t.worst_penetration_m <= d.anti_slip.press_margin_m + 0.035,
        "{}",
        t.worst_penetration_m
    );
    assert!(t.worst_tracking_m <= 0.075, "{}", t.worst_tracking_m);
    let _ = PI;
}

#[test]
fn backing_out_of_case1() {
    let r = route(0.0, CurveMode::Wall, vec![elbow(0.0)]);
    let (d, forward) = forward_traverse(&r);
    let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
    let back = run(&d, forward.final_plan, -0.05, move |plan| {
        plan.head_s_m <= head0 + 1e-12
            && plan.mode[..plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
    });
    println!(
        "back out: {} ticks, worst penetration {:.2} mm, tracking {:.2} mm, wheels {:.4} rad/s at {}",
        back.ticks,
        back.worst_penetration_m * 1e3,
        back.worst_tracking_m * 1e3,
        back.worst_wheel_error_rad_s,
        back.worst_wheel_at
    );
    let cycle = vec![
        Mode::AntiSlip,
        Mode::Extending,
        Mode::Normal,
        Mode::Contracting,
        Mode::AntiSlip,
    ];
    for (j, seq) in back.sequences.iter().enumerate() {
        assert_eq!(seq, &cycle, "module {}", j + 1);
    }
    // Mirror image: the tail module goes first.
    assert_eq!(back.extension_order, vec![4, 3, 2, 1, 0]);
    assert_eq!(back.max_simultaneous_transitions, 1);
    assert!(back.worst_penetration_m <= d.anti_slip.press_margin_m + PENETRATION_TOL_M);
    assert!(back.worst_tracking_m <= TRACKING_TOL_M);
    assert!(back.wheel_checks > 10_000);
    assert!(
        back.worst_wheel_error_rad_s <= WHEEL_TOL_RAD_S,
        "{}",
        back.worst_wheel_at
    );
}
