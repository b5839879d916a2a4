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
    Fitting::Elbow { angle_rad: FRAC_PI_2, radius_m: ELBOW_RADIUS_M, direction_rad }
}

fn route(roll_rad: f64, curve_mode: CurveMode, middle: Vec<Fitting>) -> Route {
    let mut fittings = vec![Fitting::Straight { length_m: 2.0 }];
    fittings.extend(middle);
    fittings.push(Fitting::Straight { length_m: 2.0 });
    Route { inner_diameter_m: 0.203, roll_rad, curve_mode, press_margin_m: 0.003, heading_rad: 0.0, fittings }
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
}

fn params(robot: &RobotParams, d: &DesignedRoute) -> SchedulerParams {
    SchedulerParams {
        modules: robot.modules,
        link_length_m: robot.link_length_m,
        l_min_m: d.anti_slip.l_min_m,
        transition_rate_m_s: 0.02,
        dt_s: DT_S,
        head_min_s_m: 2.0 * robot.link_length_m + robot.modules as f64 * d.anti_slip.l_min_m,
        head_max_s_m: d.end_s_m,
    }
}

fn run(d: &DesignedRoute, start: Plan, speed_m_s: f64, done: impl Fn(&Plan) -> bool) -> Traverse {
    let robot = RobotParams::default();
    let p = params(&robot, d);
    let offset = if std::ptr::eq(&d.curve, &d.curve) && d.curve == d.contact_curve { 0.0 } else { d.anti_slip.contact_offset_m };
    let mut plan = start;
    let mut t = Traverse {
        ticks: 0,
        sequences: vec![vec![Mode::AntiSlip]; robot.modules],
        extension_order: vec![],
        worst_penetration_m: f64::NEG_INFINITY,
        worst_tracking_m: 0.0,
        max_simultaneous_transitions: 0,
        final_plan: plan,
    };
    let op = Operator { head_speed_m_s: speed_m_s, omega_add_rad_s: 0.0 };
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
        let busy = (0..robot.modules).filter(|&j| matches!(plan.mode[j], Mode::Extending | Mode::Contracting)).count();
        t.max_simultaneous_transitions = t.max_simultaneous_transitions.max(busy);
        let jt = joint_targets(&d.curve, &plan, &robot);
        assert!(!jt.any_clamped(), "tick {}: clamped {jt:?}", plan.tick);
        let n = robot.units();
        let body = place_on_curve(&jt.yaw_rad[..n], &jt.pitch_rad[..n - 1], &plan, &d.curve, offset, &robot);
        for a in 0..n {
            let pen = d.bore.wheel_penetration_m(&body.axle_m[a], &body.axle_direction(a), robot.wheel_radius_m, robot.wheel_rim_offset_m);
            assert!(pen.is_finite());
            if pen > t.worst_penetration_m && std::env::var("TRAVERSE_DEBUG").is_ok() {
                eprintln!("tick {} axle {a} pen {:.2} mm head {:.3} modes {:?}", plan.tick, pen * 1e3, plan.head_s_m, &plan.mode[..5]);
            }
            t.worst_penetration_m = t.worst_penetration_m.max(pen);
        }
        // Normal-mode joints against the target curve.
        let arcs = plan.arcs(robot.link_length_m);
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
            && plan.mode[..plan.modules].iter().all(|m| *m == Mode::AntiSlip)
            || plan.regions_passed(&dd.regions, l) == regions && plan.head_s_m >= dd.end_s_m - 1e-12
    });
    (d, t)
}

fn assert_cycles(t: &Traverse, fittings: usize) {
    let cycle = [Mode::Extending, Mode::Normal, Mode::Contracting, Mode::AntiSlip];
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
/// rigid placement of the whole body cannot honour both straights at once. Measured worst case
/// (case 1, tail module braced in the horizontal pipe while the head is braced in the vertical
/// one): 13.5 mm. The real body takes this up in joint compliance.
const PENETRATION_TOL_M: f64 = 0.015;
/// Distance of normal-mode joints from the target curve after the rigid placement (same cause).
/// Measured worst case: 21 mm (case 4, yaw bend).
const TRACKING_TOL_M: f64 = 0.025;

fn check_wall(r: Route, fittings: usize) {
    let (d, t) = forward_traverse(&r);
    println!(
        "{} ticks, worst penetration {:.2} mm, worst tracking {:.2} mm",
        t.ticks,
        t.worst_penetration_m * 1e3,
        t.worst_tracking_m * 1e3
    );
    assert_cycles(&t, fittings);
    assert!(t.worst_penetration_m <= d.anti_slip.press_margin_m + PENETRATION_TOL_M, "{}", t.worst_penetration_m);
    assert!(t.worst_tracking_m <= TRACKING_TOL_M, "{}", t.worst_tracking_m);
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
    check_wall(route(-FRAC_PI_2, CurveMode::Wall, vec![elbow(-FRAC_PI_2)]), 1);
}

#[test]
fn two_elbows_in_different_directions() {
    let r = route(
        0.0,
        CurveMode::Wall,
        vec![elbow(0.0), Fitting::Straight { length_m: 1.6 }, elbow(FRAC_PI_2)],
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
    // visibly worse than in wall mode. Stated bound, measured 23.5 mm penetration.
    assert!(t.worst_penetration_m <= d.anti_slip.press_margin_m + 0.03, "{}", t.worst_penetration_m);
    assert!(t.worst_tracking_m <= 0.06, "{}", t.worst_tracking_m);
    let _ = PI;
}
