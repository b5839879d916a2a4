//! Whole traverses of the paper's geometries at the control rate: scheduler → joint targets →
//! forward kinematics placed in the pipe, checked at every tick.

use pipesnake_control::fit::{scheduler_step, Fit, FitOn};
use pipesnake_control::fk::place_on_curve_at;
use pipesnake_control::joints::{targets_reusing, JointTargets, LastFit};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{CurveMode, DesignedRoute, Fitting, Route, TeeOutlet};
use pipesnake_control::scheduler::{Mode, Operator, Plan, SchedulerParams};
use pipesnake_control::MAX_UNITS;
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
    /// Worst distance of a normal-mode module's wheel axle from the contact line, m.
    worst_off_line_m: f64,
    /// Of that, the worst part beside the line along the wall (e_p of the line's frame), m: the
    /// on-curve fit's F7 off the pitch plane.
    worst_beside_m: f64,
    /// Worst distance of a normal-mode module's wheel from the wall, into it or off it, m (its
    /// rim against the bore; such a wheel is commanded to touch, not to press).
    worst_off_wall_m: f64,
    /// Worst speed of a checked wheel along its own axle, m/s: a slide sideways, which no wheel
    /// speed makes up.
    worst_side_slip_m_s: f64,
    /// Furthest a normal-mode module's wheel axle is off the contact line towards the pipe's
    /// axis (+e_y of the line's frame: off the wall), m.
    worst_inward_m: f64,
    /// Furthest the fitted head's foot is behind the plan's head arc, m (the on-curve fit's
    /// walk; 0 for the paper's, which puts the head at the plan's arc).
    worst_head_short_m: f64,
    /// Largest change of any joint angle between consecutive ticks, rad.
    worst_joint_step_rad: f64,
    /// Deepest a braced module's end axle (where the fit puts it) reached into a curved region,
    /// m: a zigzag braced inside a bend.
    worst_braced_in_bend_m: f64,
}

fn params(robot: &RobotParams, d: &DesignedRoute) -> SchedulerParams {
    SchedulerParams::for_route(robot, d, 0.02, DT_S)
}

fn run(
    fit: Fit,
    d: &DesignedRoute,
    start: Plan,
    speed_m_s: f64,
    done: impl Fn(&Plan) -> bool,
) -> Traverse {
    let p = params(&RobotParams::default(), d);
    run_with(fit, d, start, speed_m_s, &p, done)
}

/// [`run`] with the scheduler's parameters given.
fn run_with(
    fit: Fit,
    d: &DesignedRoute,
    start: Plan,
    speed_m_s: f64,
    p: &SchedulerParams,
    done: impl Fn(&Plan) -> bool,
) -> Traverse {
    let robot = RobotParams::default();
    let p = *p;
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
        worst_off_line_m: 0.0,
        worst_beside_m: 0.0,
        worst_off_wall_m: 0.0,
        worst_side_slip_m_s: 0.0,
        worst_inward_m: 0.0,
        worst_head_short_m: 0.0,
        worst_joint_step_rad: 0.0,
        worst_braced_in_bend_m: 0.0,
    };
    // The braced modules' arcs along the wall: the plan's for the paper's fit, the walk's for
    // the on-curve fit (it puts the modules ahead of a bend where the chords take them).
    // (The kinematics' path: the last tick's body kept, its targets bit for bit those of
    // fitting both, `tests/reuse.rs`; this tick's body is the walk's.)
    let mut last = LastFit::default();
    let mut previous: Option<(Plan, JointTargets, [f64; MAX_UNITS])> = None;
    let op = Operator {
        head_speed_m_s: speed_m_s,
        omega_add_rad_s: 0.0,
    };
    while !done(&plan) {
        assert!(t.ticks < 200_000, "traverse did not finish: {plan:?}");
        let on = FitOn {
            fit,
            curve: &d.curve,
            contact: d.contact(),
        };
        let next = scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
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
        let jt = targets_reusing(fit, &d.curve, d.contact(), &plan, &robot, &mut last);
        assert!(
            !jt.any_clamped(),
            "tick {}: clamped {jt:?} modes {:?} lengths {:?} head {} regions {:?}",
            plan.tick,
            &plan.mode[..plan.modules],
            &plan.length_m[..plan.modules],
            plan.head_s_m,
            d.regions.as_slice()
        );
        assert!(
            jt.yaw_rad
                .iter()
                .chain(&jt.pitch_rad)
                .chain(&jt.wheel_rad_s)
                .all(|v| v.is_finite()),
            "tick {}: {jt:?}",
            plan.tick
        );
        let n = robot.units();
        if std::env::var("TRAVERSE_TICKS")
            .is_ok_and(|v| v.split(',').any(|x| x.parse() == Ok(plan.tick)))
        {
            let b = last.body().unwrap();
            eprintln!(
                "tick {} modes {:?} lateral {:?} yaw {:?}",
                plan.tick,
                &plan.mode[..5],
                b.axle_lateral_m[..n]
                    .iter()
                    .map(|v| (v * 1e4).round() / 10.0)
                    .collect::<Vec<_>>(),
                jt.yaw_rad[..n]
                    .iter()
                    .map(|v| (v * 1e3).round() / 1e3)
                    .collect::<Vec<_>>()
            );
        }
        let fitted_arcs = match fit {
            Fit::Paper => plan.arcs(robot.link_length_m).axle_s_m,
            Fit::OnCurve => last.body().expect("fitted above").axle_s_m,
        };
        if fit == Fit::OnCurve {
            let short = plan.head_s_m - last.body().expect("fitted above").head_s_m;
            t.worst_head_short_m = t.worst_head_short_m.max(short);
        }
        for j in 0..robot.modules {
            if plan.mode[j] != Mode::AntiSlip {
                continue;
            }
            for s in [fitted_arcs[2 * j], fitted_arcs[2 * j + 2]] {
                for r in d.regions.as_slice() {
                    let depth = (s - r.start_s_m).min(r.end_s_m - s);
                    t.worst_braced_in_bend_m = t.worst_braced_in_bend_m.max(depth);
                }
            }
        }
        let body = place_on_curve_at(
            &jt.yaw_rad[..n],
            &jt.pitch_rad[..n - 1],
            &plan,
            &fitted_arcs,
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
        // (The braced arcs of each tick fitted once: `fitted_arcs`, and the last tick's.)
        let place_by = |k: usize, p: &Plan, jt: &JointTargets, p_arcs: &[f64; MAX_UNITS]| {
            let b = pipesnake_control::fk::Body::from_angles(
                &jt.yaw_rad[..n],
                &jt.pitch_rad[..n - 1],
                robot.link_length_m,
            );
            let (pts, tg) = pipesnake_control::fk::simplified_targets_at(
                &b,
                p,
                p_arcs,
                &d.curve,
                offset,
                &robot,
                Some(k),
            );
            b.placed(&pipesnake_control::fk::fit_pose(&pts, &tg))
        };
        if let Some((_, prev_jt, _)) = &previous {
            for u in 0..n {
                t.worst_joint_step_rad = t
                    .worst_joint_step_rad
                    .max((jt.yaw_rad[u] - prev_jt.yaw_rad[u]).abs());
            }
            for u in 0..n - 1 {
                t.worst_joint_step_rad = t
                    .worst_joint_step_rad
                    .max((jt.pitch_rad[u] - prev_jt.pitch_rad[u]).abs());
            }
        }
        if let Some((prev_plan, prev_jt, prev_arcs)) = previous {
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
                let now = place_by(k, &plan, &jt, &fitted_arcs);
                let prev = place_by(k, &prev_plan, &prev_jt, &prev_arcs);
                let axle = now.axle_direction(a);
                // The wheel centre's motion along the wall in the wheel's plane: its
                // displacement between the ticks along the contact line's tangent made
                // perpendicular to the axle (the line's direction as the wheel can roll it; on
                // the line, the arc between the feet to O(δ³)), and along the axle a slide.
                let s_now = d.contact_curve.nearest_arc(&now.axle_m[a], s_axle);
                let moved = now.axle_m[a] - prev.axle_m[a];
                let tangent = d.contact_curve.point_at(s_now).e_r;
                let rolls = (tangent - axle * axle.dot(&tangent)).normalize();
                let side = moved.dot(&axle).abs() / DT_S;
                if side > t.worst_side_slip_m_s && std::env::var("TRAVERSE_DEBUG").is_ok() {
                    eprintln!(
                        "tick {} axle {} side slip {:.1} mm/s modes {:?} prev {:?} anchor {k} lateral {:?}",
                        plan.tick,
                        a,
                        side * 1e3,
                        &plan.mode[..5],
                        &prev_plan.mode[..5],
                        last.body().map(|b| b.axle_lateral_m[a] * 1e3)
                    );
                }
                t.worst_side_slip_m_s = t.worst_side_slip_m_s.max(side);
                let sigma = if folded_middle { -1.0 } else { 1.0 };
                let rolling = sigma * moved.dot(&rolls) / DT_S / robot.wheel_radius_m;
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
                if err > 0.1 && std::env::var("TRAVERSE_DEBUG").is_ok() {
                    eprintln!(
                        "tick {} axle {} err {err:.3} modes {:?} prev {:?} anchor {k}",
                        plan.tick,
                        a + 1,
                        &plan.mode[..5],
                        &prev_plan.mode[..5]
                    );
                }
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
        previous = Some((plan, jt, fitted_arcs));
        // Normal-mode joints against the target curve, and their wheel axles against the
        // contact line.
        for j in 0..robot.modules {
            if plan.mode[j] != Mode::Normal {
                continue;
            }
            let f = 2 * j;
            for a in f..=f + 2 {
                let p = body.axle_m[a];
                let s = d
                    .contact_curve
                    .nearest_arc(&p, d.contact_curve.length_m().min(arcs.axle_s_m[a]));
                let pose = d.contact_curve.pose_at(s);
                let off = (p - pose.position_m).norm();
                t.worst_off_line_m = t.worst_off_line_m.max(off);
                let local = pose.rotation.inverse() * (p - pose.position_m);
                t.worst_inward_m = t.worst_inward_m.max(local.z);
                t.worst_beside_m = t.worst_beside_m.max(local.y.abs());
                let wall = d.bore.wheel_penetration_m(
                    &p,
                    &body.axle_direction(a),
                    robot.wheel_radius_m,
                    robot.wheel_rim_offset_m,
                );
                t.worst_off_wall_m = t.worst_off_wall_m.max(wall.abs());
            }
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

fn forward_traverse(fit: Fit, r: &Route) -> (DesignedRoute, Traverse) {
    let robot = RobotParams::default();
    let d = r.design(&robot).unwrap_or_else(|e| panic!("{e}"));
    let p = params(&robot, &d);
    let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
    let start = Plan::initial(&p, &d.regions, head0).unwrap();
    let regions = d.regions.as_slice().len();
    let l = robot.link_length_m;
    let dd = d.clone();
    let t = run(fit, &d, start, 0.05, move |plan| {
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

/// What a traverse must meet, per fit. Every figure is stated from a measured run (the table in
/// the README lists them side by side); the reasons are in the comments of each.
struct Tolerances {
    /// Penetration beyond the press margin, m.
    penetration_m: f64,
    /// A normal-mode module's wheel axle from the contact line, m.
    off_line_m: f64,
    /// Commanded wheel speed against the rolling of its contact point from FK of consecutive
    /// ticks (ω_add = 0), wheels whose chain to the braced modules stays in a straight, rad/s.
    wheel_rad_s: f64,
    /// The same for wheels whose chain to the braced modules runs through a bend, rad/s.
    bend_wheel_rad_s: f64,
}

/// The paper's fit. Normal-mode links are parallel to the curve at their middles, so their ends
/// leave it where the curvature steps: at a bend's start the link pair ahead of a pitch joint
/// at angle 0 runs straight for l into the bend, √(R′² + l²) − R′ beyond the line (checked by
/// `the_paper_fit_overhangs_by_the_chord_formula`); the wheels of such chains slide by up to
/// 60 % of v/r for a few ticks.
const PAPER: Tolerances = Tolerances {
    penetration_m: 0.035,
    off_line_m: 0.05,
    wheel_rad_s: 1e-5,
    bend_wheel_rad_s: 1.0,
};

/// The on-curve fit: axles on the line by construction (to the solver's tolerance), wheel
/// speeds from the fitted arcs. Measured: 0.00 mm and 0.00 mm, 0.000 rad/s through bends. On
/// straights both fits measure 5–6e-6 rad/s: that is this check's own resolution (the feet of
/// the placed axles found by Newton's method, 2 nm per tick), not either fit.
const ON_CURVE: Tolerances = Tolerances {
    penetration_m: 0.0005,
    off_line_m: 0.0005,
    wheel_rad_s: 1e-5,
    bend_wheel_rad_s: 0.15,
};

/// How far a braced module's end may reach into a bend, where the fit puts it, m. The head's
/// clamp moves the plan's arcs by the gap left to the bend; a fitted end moves at its own rate
/// (measured up to 0.8 % faster backing out in centre mode), so the last clamped step, at most
/// one head step of 0.5 mm, can overshoot by that fraction of it (measured 4.2 µm).
const BRACED_IN_BEND_TOL_M: f64 = 1e-5;

/// What an MX-64 travels in one tick at its no-load speed (78 rpm at 14.8 V, the servo
/// contract's default joint speed limit), rad.
const JOINT_STEP_LIMIT_RAD: f64 = 78.0 * 2.0 * PI / 60.0 * DT_S;

fn tolerances(fit: Fit) -> Tolerances {
    match fit {
        Fit::Paper => PAPER,
        Fit::OnCurve => ON_CURVE,
    }
}

fn report(name: &str, fit: Fit, d: &DesignedRoute, t: &Traverse) {
    println!(
        "| {name} | {} | {:.2} | {:.2} (beside {:.2}, off the wall {:.2}) | {:.1e} | {:.3} | side slip {:.1} mm/s | head short {:.1} mm | {:.4} | {} ticks | braced in a bend {:.2} mm |",
        fit.name(),
        (t.worst_penetration_m - d.anti_slip.press_margin_m) * 1e3,
        t.worst_off_line_m * 1e3,
        t.worst_beside_m * 1e3,
        t.worst_off_wall_m * 1e3,
        t.worst_wheel_error_rad_s,
        t.worst_bend_wheel_error_rad_s,
        t.worst_side_slip_m_s * 1e3,
        t.worst_head_short_m * 1e3,
        t.worst_joint_step_rad,
        t.ticks,
        t.worst_braced_in_bend_m * 1e3
    );
}

fn check(name: &str, fit: Fit, r: &Route, fittings: usize) -> Traverse {
    let (d, t) = forward_traverse(fit, r);
    report(name, fit, &d, &t);
    let tol = tolerances(fit);
    assert_cycles(&t, fittings);
    assert!(t.wheel_checks > 10_000);
    let over = t.worst_penetration_m - d.anti_slip.press_margin_m;
    assert!(
        over <= tol.penetration_m,
        "{name} {}: penetration {over}",
        fit.name()
    );
    assert!(
        t.worst_off_line_m <= tol.off_line_m,
        "{name} {}: off the line {}",
        fit.name(),
        t.worst_off_line_m
    );
    assert!(
        t.worst_wheel_error_rad_s <= tol.wheel_rad_s,
        "{name} {}: {}",
        fit.name(),
        t.worst_wheel_at
    );
    assert!(
        t.worst_bend_wheel_error_rad_s <= tol.bend_wheel_rad_s,
        "{name} {}: bend wheels {}",
        fit.name(),
        t.worst_bend_wheel_error_rad_s
    );
    // No joint jumps further in one tick than a servo travels in it.
    assert!(
        t.worst_joint_step_rad <= JOINT_STEP_LIMIT_RAD,
        "{name} {}: joint step {}",
        fit.name(),
        t.worst_joint_step_rad
    );
    t
}

fn both(name: &str, r: Route, fittings: usize) {
    for fit in [Fit::Paper, Fit::OnCurve] {
        check(name, fit, &r, fittings);
    }
}

/// Routes with a bend about the yaw axes (the robot rolled against the bend): only the paper's
/// fit meets its bounds there. In a yaw bend the pitch joints at the axles cannot turn the chain
/// sideways, so each step of a module that follows the curve spends both its joints on putting
/// its axle on the line and has no freedom left for the chain's heading: a heading error made
/// where the curvature steps alternates in sign from axle to axle and is carried through the
/// bend (case 4: yaw joints 1.48 and 0.39 rad where the bend needs about 0.93 each). The folded
/// modules' front yaw joint (F6) keeps their middle wheels across the diameter, which carries
/// case 3 through (`case3_on_curve_keeps_the_wheels_on_the_wall`), but its wheel speeds are not
/// yet the rolling ones; case 4 completes (`case4_on_curve_traverses_without_a_clamp`) but its
/// wheels are beyond the margin and its wheel speeds off. Issue 13 stays open on this.
fn paper_only(name: &str, r: Route, fittings: usize) {
    check(name, Fit::Paper, &r, fittings);
}

fn elbow_of(radius_m: f64) -> Fitting {
    Fitting::Elbow {
        angle_rad: FRAC_PI_2,
        radius_m,
        direction_rad: 0.0,
    }
}

#[test]
fn case1_elbow_up() {
    both("case 1", route(0.0, CurveMode::Wall, vec![elbow(0.0)]), 1);
}

#[test]
fn elbows_of_110_and_300_mm() {
    // 110 mm: the tightest elbow the design takes in this pipe (it needs R > D/2 = 101.5 mm).
    both(
        "elbow 110 mm",
        route(0.0, CurveMode::Wall, vec![elbow_of(0.11)]),
        1,
    );
    both(
        "elbow 300 mm",
        route(0.0, CurveMode::Wall, vec![elbow_of(0.3)]),
        1,
    );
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
    both("case 2 (tee)", route(0.0, CurveMode::Wall, vec![tee]), 1);
}

#[test]
fn case4_rolled_half_pi() {
    paper_only(
        "case 4 (roll -pi/2)",
        route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(0.0)]),
        1,
    );
}

#[test]
fn case4_horizontal_layout() {
    // Cases 4/6 in a horizontal layout: the elbow turns left, the robot rolled −π/2.
    both(
        "case 4/6 horizontal",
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
    paper_only("two elbows", r.clone(), 2);
    // The on-curve fit through the second, a yaw bend for the body as case 4's: measured
    // 2026-12-24 the same figures as case 4 (its yaw elbow is the same).
    check_rolled(
        "two elbows",
        &r,
        2,
        Rolled {
            beside_m: 0.027,
            straight_wheel_rad_s: 0.005,
            side_slip_m_s: 0.052,
        },
    );
}

#[test]
fn two_elbows_in_the_pitch_plane() {
    // Up, then down again after a straight just long enough to keep the regions apart: the
    // module that reaches the second elbow has modules behind it still in the first, so the
    // on-curve walk puts it further along than the plan's arcs (the scheduler extends it, and
    // clamps the head, by where the walk puts it).
    let r = route(
        0.0,
        CurveMode::Wall,
        vec![elbow(0.0), Fitting::Straight { length_m: 1.35 }, elbow(PI)],
    );
    // The paper's fit overhangs more here (an S-bend: 35.9 mm beyond the margin), beyond the
    // bounds stated for single fittings; its figures are printed, not checked.
    let (d, paper) = forward_traverse(Fit::Paper, &r);
    report("two elbows, up and down", Fit::Paper, &d, &paper);
    let t = check("two elbows, up and down", Fit::OnCurve, &r, 2);
    assert!(
        t.worst_braced_in_bend_m <= BRACED_IN_BEND_TOL_M,
        "a braced module {} m inside a bend",
        t.worst_braced_in_bend_m
    );
}

#[test]
fn backing_out_of_an_elbow_with_the_curve_on_the_centre_axis() {
    // The contact line at the outer wall is longer than the centre axis, so the on-curve walk
    // through the bend leaves the modules beyond it *behind* the plan's arcs: backing out, the
    // braced module that next reaches the bend's end would, by the plan's arcs alone, brace
    // inside the bend before it extends.
    let r = route(0.0, CurveMode::Centre, vec![elbow(0.0)]);
    let (d, forward) = forward_traverse(Fit::OnCurve, &r);
    let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
    let back = run(Fit::OnCurve, &d, forward.final_plan, -0.05, move |plan| {
        plan.head_s_m <= head0 + 1e-12
            && plan.mode[..plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
    });
    report("centre axis, backing out", Fit::OnCurve, &d, &back);
    assert!(
        forward.worst_braced_in_bend_m <= BRACED_IN_BEND_TOL_M
            && back.worst_braced_in_bend_m <= BRACED_IN_BEND_TOL_M,
        "a braced module inside the bend: {} m forward, {} m backing",
        forward.worst_braced_in_bend_m,
        back.worst_braced_in_bend_m
    );
    let tol = tolerances(Fit::OnCurve);
    assert!(back.worst_penetration_m - d.anti_slip.press_margin_m <= tol.penetration_m);
    assert_eq!(back.extension_order, vec![4, 3, 2, 1, 0]);
}

#[test]
fn case3_rolled_quarter_pi_centre_axis() {
    paper_only(
        "case 3 (roll -pi/4, centre)",
        route(-FRAC_PI_4, CurveMode::Centre, vec![elbow(0.0)]),
        1,
    );
}

/// Why case 3 lags on the physics plant (README, "The cases on the plant"): its curve runs
/// through the pipe's centre axis (the paper's choice). Eq. 3 then bends the links by the centre
/// line's curvature, and placed on the wall that chain cuts inside it in the elbow: module 1's
/// axles are sent tens of mm off the wall towards the axis. The on-curve fit keeps them on the
/// wall, but its walk of chords along the contact line (the outside of this bend) spans less of
/// the centre line than the plan gives the modules, so the head it commands is tens of mm short
/// of the plan's. With the same case's curve along the wall both are several times smaller.
#[test]
fn case3s_centre_axis_curve_sends_module_1_off_the_wall_or_short_of_its_plan() {
    let centre = route(-FRAC_PI_4, CurveMode::Centre, vec![elbow(0.0)]);
    let wall = route(-FRAC_PI_4, CurveMode::Wall, vec![elbow(0.0)]);
    let (_, paper_centre) = forward_traverse(Fit::Paper, &centre);
    let (_, paper_wall) = forward_traverse(Fit::Paper, &wall);
    let (_, on_centre) = forward_traverse(Fit::OnCurve, &centre);
    let (_, on_wall) = forward_traverse(Fit::OnCurve, &wall);
    println!(
        "case 3, paper fit: a normal-mode axle at most {:.1} mm off the wall (centre-axis curve) / {:.1} mm (curve along the wall); on-curve fit: the head at most {:.1} / {:.1} mm short of the plan's",
        paper_centre.worst_inward_m * 1e3,
        paper_wall.worst_inward_m * 1e3,
        on_centre.worst_head_short_m * 1e3,
        on_wall.worst_head_short_m * 1e3
    );
    // Measured 2026-12-24: 44.9 against 6.0 mm; 77.2 against 6.2 mm with F7 (85.3 against
    // 16.8 mm before it).
    assert!(
        paper_centre.worst_inward_m > 0.03,
        "{}",
        paper_centre.worst_inward_m
    );
    assert!(
        paper_wall.worst_inward_m < 0.01,
        "{}",
        paper_wall.worst_inward_m
    );
    assert!(
        on_centre.worst_head_short_m > 0.06,
        "{}",
        on_centre.worst_head_short_m
    );
    assert!(
        on_wall.worst_head_short_m < 0.025,
        "{}",
        on_wall.worst_head_short_m
    );
}

/// What the on-curve fit reaches on a rolled route, and must keep: the goals of issue 13 for
/// penetration and for wheel speeds through a bend, the wheels of normal-mode modules on the
/// wall (touching, within 0.5 mm), and bounds at what is measured for what is not yet the
/// goal — how far F7 puts a middle axle beside the line, how fast a wheel slides sideways, and
/// the wheel speeds on straights.
struct Rolled {
    beside_m: f64,
    straight_wheel_rad_s: f64,
    side_slip_m_s: f64,
}

fn check_rolled(name: &str, r: &Route, fittings: usize, bounds: Rolled) {
    let (d, t) = forward_traverse(Fit::OnCurve, r);
    report(name, Fit::OnCurve, &d, &t);
    assert_cycles(&t, fittings);
    let over = t.worst_penetration_m - d.anti_slip.press_margin_m;
    assert!(over <= ON_CURVE.penetration_m, "penetration {over}");
    assert!(
        t.worst_off_wall_m <= 0.0005,
        "off the wall {}",
        t.worst_off_wall_m
    );
    assert!(
        t.worst_bend_wheel_error_rad_s <= ON_CURVE.bend_wheel_rad_s,
        "through the bend: {} rad/s",
        t.worst_bend_wheel_error_rad_s
    );
    assert!(
        t.worst_beside_m <= bounds.beside_m,
        "beside {}",
        t.worst_beside_m
    );
    assert!(
        t.worst_wheel_error_rad_s <= bounds.straight_wheel_rad_s,
        "wheel speed {} rad/s off the rolling ({})",
        t.worst_wheel_error_rad_s,
        t.worst_wheel_at
    );
    assert!(
        t.worst_side_slip_m_s <= bounds.side_slip_m_s,
        "side slip {}",
        t.worst_side_slip_m_s
    );
    assert!(t.worst_joint_step_rad <= JOINT_STEP_LIMIT_RAD);
    assert!(t.worst_braced_in_bend_m <= BRACED_IN_BEND_TOL_M);
}

#[test]
fn case3_on_curve_keeps_the_wheels_on_the_wall() {
    // Measured 2026-12-24 with F7: 0.01 mm beyond the margin, normal-mode wheels within 0.13 mm
    // of the wall and their axles up to 7.69 mm beside the line, 0.053 rad/s through the bend,
    // 0.020 rad/s on the straights (the braced module ahead re-seating in the tick the module
    // behind it starts contracting: eq. 5's √ onset, README), a sideways slide of 10.7 mm/s at
    // worst. Before F7 (every axle on the line, the heading turned over at each): 1.15 mm,
    // 2.22 mm off the wall, 7.5 rad/s through the bend, 2.36 rad/s on the straights, 112 mm/s.
    let r = route(-FRAC_PI_4, CurveMode::Centre, vec![elbow(0.0)]);
    check_rolled(
        "case 3 (roll -pi/4, centre)",
        &r,
        1,
        Rolled {
            beside_m: 0.008,
            straight_wheel_rad_s: 0.025,
            side_slip_m_s: 0.012,
        },
    );
}

#[test]
fn case4_on_curve_keeps_the_wheels_on_the_wall() {
    // Measured 2026-12-24 with F7: 0.01 mm beyond the margin, normal-mode wheels within 0.18 mm
    // of the wall and their axles up to 25.9 mm beside the line (a middle axle as its module
    // enters the bend, whose 150 mm radius is 1.7 links), 0.007 rad/s through the bend, 0.003
    // rad/s on the straights, a sideways slide of 51.4 mm/s at worst (such a middle wheel while
    // its offset grows about as fast as the head moves). Before F7: 5.80 mm, 8.80 mm off the
    // wall, 1.26 rad/s, 6.2 rad/s, 126 mm/s. (Its folded modules' front yaw (F6) takes the
    // root whose yaw joints turn least since 2026-12-20: the one nearest 0 clamped module 1's
    // rear yaw joint at tick 3482.)
    let r = route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(0.0)]);
    check_rolled(
        "case 4 (roll -pi/2)",
        &r,
        1,
        Rolled {
            beside_m: 0.027,
            straight_wheel_rad_s: 0.005,
            side_slip_m_s: 0.052,
        },
    );
}

#[test]
fn the_paper_fit_overhangs_by_the_chord_formula() {
    // The cause of the paper fit's worst figure in case 1, computed: the contact line's radius
    // R' and the overhang of a link pair run straight for l into the bend.
    let robot = RobotParams::default();
    let r = route(0.0, CurveMode::Wall, vec![elbow(0.0)]);
    let d = r.design(&robot).unwrap();
    let kappa = d.curve.segments()[1].kappa_p_per_m.abs();
    let r_contact = 1.0 / kappa;
    let l = robot.link_length_m;
    let overhang = (r_contact * r_contact + l * l).sqrt() - r_contact;
    let (_, t) = forward_traverse(Fit::Paper, &r);
    let over = t.worst_penetration_m - d.anti_slip.press_margin_m;
    println!(
        "R' {:.1} mm: overhang {:.2} mm; worst penetration beyond the margin {:.2} mm",
        r_contact * 1e3,
        overhang * 1e3,
        over * 1e3
    );
    // The worst penetration is that overhang, less what the wheel's width and the rigid
    // placement take off it: within a fifth.
    assert!(
        (over - overhang).abs() <= 0.2 * overhang,
        "{over} vs {overhang}"
    );
}

#[test]
fn backing_out_of_case1() {
    let r = route(0.0, CurveMode::Wall, vec![elbow(0.0)]);
    for fit in [Fit::Paper, Fit::OnCurve] {
        let tol = tolerances(fit);
        // Backing out, the paper's fit lets a wheel on a straight slide for a tick where the
        // chain to its braced module turns (measured 0.070 rad/s); the on-curve fit does not.
        let backing_wheel_tol = match fit {
            Fit::Paper => 0.1,
            Fit::OnCurve => tol.wheel_rad_s,
        };
        let (d, forward) = forward_traverse(fit, &r);
        let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
        let back = run(fit, &d, forward.final_plan, -0.05, move |plan| {
            plan.head_s_m <= head0 + 1e-12
                && plan.mode[..plan.modules]
                    .iter()
                    .all(|m| *m == Mode::AntiSlip)
        });
        report("case 1 backing out", fit, &d, &back);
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
        assert!(back.worst_penetration_m - d.anti_slip.press_margin_m <= tol.penetration_m);
        assert!(back.worst_off_line_m <= tol.off_line_m);
        assert!(back.wheel_checks > 10_000);
        assert!(
            back.worst_wheel_error_rad_s <= backing_wheel_tol,
            "{}",
            back.worst_wheel_at
        );
        assert!(back.worst_bend_wheel_error_rad_s <= tol.bend_wheel_rad_s);
    }
}

#[test]
fn in_a_yaw_bend_the_on_curve_fit_hands_the_chain_on_along_the_tangent() {
    // Why the fit has F7, and what it does. In a bend about the yaw axes the pitch joints at the
    // axles turn the chain out of the bend's plane, so each step of a module that follows the
    // curve has one joint, the yaw joint between its axles: its two links leave axle A_k at
    // heading h_k = t_k + e_k (t_k the line's tangent there) and meet at φ_k. With both axles
    // on the circle of radius R' the chord A_k A_k+1 (direction h_k + φ_k/2, length
    // 2l cos(φ_k/2)) subtends α_k with h_k + φ_k/2 = t_k + α_k/2, so the heading leaving A_k+1
    // is off the tangent by e_k+1 = e_k + φ_k − α_k = −e_k: with every axle on the line the
    // chain keeps whatever heading error it brings in, turned over at every axle (until
    // 2026-12-24 the fit did that: measured to 1.7e-11 rad over 1 952 steps inside case 4's
    // bend, errors up to 0.298 rad, wheels 5.8 mm beyond the margin and 6.2 rad/s off).
    // F7 moves each normal module's middle axle beside the line, round the wall, so that the
    // module hands the chain on along the tangent: checked at every normal module with an axle
    // in case 4's bend (its 90° of 150 mm are shorter than a module), over the whole traverse,
    // with the middle axle's offset and the two headings the module starts and ends with.
    let robot = RobotParams::default();
    let r = route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(0.0)]);
    let d = r.design(&robot).unwrap();
    let p = params(&robot, &d);
    let segs = d.curve.segments();
    let k = (0..segs.len())
        .find(|&k| segs[k].kappa_y_per_m != 0.0)
        .expect("a yaw bend");
    assert!(
        segs[k].kappa_p_per_m.abs() < 1e-9 * segs[k].kappa_y_per_m.abs(),
        "a bend about the yaw axes alone: {:?}",
        segs[k]
    );
    let (s0, s1) = (
        d.curve.segment_start_m(k),
        d.curve.segment_start_m(k) + segs[k].length_m,
    );
    let on = FitOn {
        fit: Fit::OnCurve,
        curve: &d.curve,
        contact: d.contact(),
    };
    let op = Operator {
        head_speed_m_s: 0.05,
        omega_add_rad_s: 0.0,
    };
    let mut plan = Plan::initial(&p, &d.regions, d.regions.as_slice()[0].start_s_m - 0.05).unwrap();
    let heading_error = |fit: &pipesnake_control::fit::FittedBody, a: usize| {
        let c = d.curve.point_at(fit.axle_s_m[a]);
        let h = fit.wheel_link[a] * nalgebra::Vector3::x();
        c.e_r.cross(&h).dot(&c.e_y).atan2(c.e_r.dot(&h))
    };
    let (mut modules, mut worst_front, mut worst_rear, mut worst_beside) =
        (0, 0.0f64, 0.0f64, 0.0f64);
    let mut worst_wheel = 0.0f64;
    while plan.head_s_m < d.end_s_m - 1e-9 {
        plan = scheduler_step(on, &robot, &plan, &op, &d.regions, &p);
        let fit = pipesnake_control::fit::fit_on_curve(&d.curve, d.contact(), &plan, &robot);
        let inside = |a: usize| fit.axle_s_m[a] > s0 + 1e-9 && fit.axle_s_m[a] < s1 - 1e-9;
        for j in 0..plan.modules {
            // Module j: rear axle 2j+2, middle 2j+1, front 2j; the link leaving the front axle
            // is the wheel link of axle 2j (the pitch joint there turns about e_p alone).
            if plan.mode[j] != Mode::Normal || !(2 * j..=2 * j + 2).any(inside) {
                continue;
            }
            modules += 1;
            // The link arriving at the front axle (the wheel link there turned back by the
            // pitch joint at that axle, which belongs to the next step) and the wheel link.
            let arriving = fit.wheel_link[2 * j]
                * nalgebra::Rotation3::from_axis_angle(
                    &nalgebra::Vector3::y_axis(),
                    fit.pitch_rad[2 * j],
                );
            let c = d.curve.point_at(fit.axle_s_m[2 * j]);
            let h = arriving * nalgebra::Vector3::x();
            worst_front = worst_front.max(c.e_r.cross(&h).dot(&c.e_y).atan2(c.e_r.dot(&h)).abs());
            worst_wheel = worst_wheel.max(heading_error(&fit, 2 * j).abs());
            worst_rear = worst_rear.max(heading_error(&fit, 2 * j + 2).abs());
            worst_beside = worst_beside.max(fit.axle_lateral_m[2 * j + 1].abs());
            assert_eq!(
                fit.axle_lateral_m[2 * j],
                0.0,
                "a module's front axle is on the line"
            );
        }
    }
    println!(
        "{modules} normal modules in the yaw bend: heading errors up to {worst_rear:.1e} rad \
         coming in, {worst_front:.1e} rad going out ({worst_wheel:.1e} rad at the wheel link \
         ahead, after the next step's pitch joint); middle axles up to {:.1} mm beside the line",
        worst_beside * 1e3
    );
    // The wheel link ahead of the front axle turns by the next step's pitch joint (a braced
    // zigzag's end: 0.85 rad) about the arriving link's e_p, which F7's lift (the axle raised
    // Δ off the wall beside the line) leaves rolled by about 0.01 rad: measured 8.6e-3 rad.
    assert!(
        worst_wheel < 0.01,
        "wheel link {worst_wheel} rad off the tangent"
    );
    assert!(modules > 300, "{modules} modules");
    assert!(
        worst_front <= pipesnake_control::fit::LATERAL_TOLERANCE_RAD,
        "handed on {worst_front} rad off the tangent"
    );
    assert!(worst_beside > 0.001, "F7 did not act: {worst_beside} m");
    assert!(
        worst_beside < robot.link_length_m / 3.0,
        "clamped: {worst_beside} m"
    );
}

#[test]
fn a_fold_rate_limit_bounds_the_joints_steps_where_a_fold_starts_or_ends() {
    // Eq. 5's Ψ = acos(L/4l) is √-steep at L = 4l: under eq. 2's rate alone the first tick of a
    // contraction (and the last of an extension) turns the middle pitch joint, −2Ψ, by 0.0674
    // rad — 6.7 rad/s, 82 % of an MX-64's no-load speed — on every route (the traverses' joint
    // step column). With the fold limited to ω_f the worst joint step is 2·ω_f·dt; the
    // traverse is otherwise as without (every mode cycling once, the wheels on the wall), a
    // few ticks longer. Measured 2026-12-24 with 1 rad/s: 0.0200 rad, 30 ticks longer (0.3 s),
    // case 3 on-curve on straights 0.014 rad/s off the rolling (0.020 without: the re-seat
    // where a contraction starts is smaller, not gone).
    let robot = RobotParams::default();
    for (name, r) in [
        ("case 1", route(0.0, CurveMode::Wall, vec![elbow(0.0)])),
        (
            "case 3",
            route(-FRAC_PI_4, CurveMode::Centre, vec![elbow(0.0)]),
        ),
    ] {
        let d = r.design(&robot).unwrap();
        let mut p = params(&robot, &d);
        let head0 = d.regions.as_slice()[0].start_s_m - 0.05;
        let start = Plan::initial(&p, &d.regions, head0).unwrap();
        let done = |plan: &Plan| {
            plan.head_s_m >= d.end_s_m - 1e-12
                && plan.mode[..plan.modules]
                    .iter()
                    .all(|m| *m == Mode::AntiSlip)
        };
        let free = run(Fit::OnCurve, &d, start, 0.05, done);
        p.fold_rate_limit_rad_s = 1.0;
        let limited = run_with(Fit::OnCurve, &d, start, 0.05, &p, done);
        report(
            &format!("{name}, fold ≤ 1 rad/s"),
            Fit::OnCurve,
            &d,
            &limited,
        );
        assert_cycles(&limited, 1);
        assert!(
            free.worst_joint_step_rad > 0.06,
            "{}",
            free.worst_joint_step_rad
        );
        assert!(
            limited.worst_joint_step_rad <= 2.0 * 1.0 * DT_S + 1e-9,
            "{name}: {} rad in a tick",
            limited.worst_joint_step_rad
        );
        assert!(limited.ticks > free.ticks && limited.ticks < free.ticks + 100);
        let over = limited.worst_penetration_m - d.anti_slip.press_margin_m;
        assert!(over <= ON_CURVE.penetration_m, "{name}: {over}");
        assert!(limited.worst_wheel_error_rad_s <= free.worst_wheel_error_rad_s.max(1e-5));
    }
}
