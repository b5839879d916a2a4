//! The live route: the operator chooses the next fitting as the robot gets there (the paper's
//! closing section: "the operator selects a target curve from various pre-designed curves"),
//! and the planner judges each choice against where the body is before it extends the curve.
//!
//! A route is designed fitting by fitting, entrance first, so the route with one more fitting
//! has the same curve up to the old end, bit for bit (checked here all the same). What can
//! change is the regions: a bend closer to the one before than the merge gap (4l + (m − 1)·L_min)
//! joins it into one region. A choice is refused as *too late* when a region it adds or changes
//! has already been reached: a module is passing it, or module 1's front end (pitch joint 1,
//! the first the scheduler extends at a region's start) is past its start — that module would
//! already have to be extending. A choice whose route cannot be designed (a radius the pipe
//! cannot take, a curve past its segment capacity) is refused as *unbraceable* with the
//! designer's reason. Until a choice lands the scheduler clamps the head at the end of the
//! known route (its `head_max_s_m`), so the robot waits there and never runs off what it knows.

use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{self, ARC_EPS_M, NO_REGION};
use pipesnake_types::codes::RouteVerdict;

/// A choice refused: the verdict and the reason the operator is shown.
pub type Refusal = (RouteVerdict, String);

/// Judges `fitting` as fitting `index` of `known` (designed as `current`) for the body at
/// `plan`: the extended route and its design, or why not.
pub fn judge(
    known: &Route,
    current: &DesignedRoute,
    robot: &RobotParams,
    plan: &scheduler::Plan,
    index: usize,
    fitting: Fitting,
) -> Result<(Route, DesignedRoute), Refusal> {
    let n = known.fittings.len();
    if index != n {
        return Err((
            RouteVerdict::NotNext,
            format!("a choice for fitting {index}, but the route knows {n}: the next is {n}"),
        ));
    }
    let mut route = known.clone();
    route.fittings.push(fitting);
    let designed = route.design(robot).map_err(|e| {
        (
            RouteVerdict::Unbraceable,
            format!("fitting {index} cannot be designed: {e}"),
        )
    })?;
    let (old, new) = (current.curve.segments(), designed.curve.segments());
    if new.len() < old.len() || new[..old.len()] != old[..] {
        // Cannot happen with a sequential design; refused rather than jump the curve.
        return Err((
            RouteVerdict::Unbraceable,
            format!("fitting {index} would change the curve the body is on"),
        ));
    }
    let l = robot.link_length_m;
    let front = plan.module_ends(0, l).0;
    let old_regions = current.regions.as_slice();
    for (q, r) in designed.regions.as_slice().iter().enumerate() {
        if old_regions.get(q) == Some(r) {
            continue;
        }
        let passing = (0..plan.modules)
            .find(|&j| plan.region[j] != NO_REGION && plan.region[j] as usize >= q);
        if let Some(j) = passing {
            return Err((
                RouteVerdict::TooLate,
                format!(
                    "too late: module {} is already passing the bend at {:.3}-{:.3} m this {} would change",
                    j + 1,
                    r.start_s_m,
                    r.end_s_m,
                    name(&fitting)
                ),
            ));
        }
        if front > r.start_s_m + ARC_EPS_M {
            return Err((
                RouteVerdict::TooLate,
                format!(
                    "too late: module 1's front is at {front:.3} m, past {:.3} m where the {}'s bend would start",
                    r.start_s_m,
                    name(&fitting)
                ),
            ));
        }
    }
    Ok((route, designed))
}

/// A short name of a fitting's kind, for reasons.
pub fn name(f: &Fitting) -> &'static str {
    match f {
        Fitting::Straight { .. } => "straight",
        Fitting::Elbow { .. } => "elbow",
        Fitting::Tee { .. } => "tee",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_control::route::TeeOutlet;
    use pipesnake_control::scheduler::{step, Mode, Operator, SchedulerParams};
    use std::f64::consts::FRAC_PI_2;

    fn elbow(radius_m: f64) -> Fitting {
        Fitting::Elbow {
            angle_rad: FRAC_PI_2,
            radius_m,
            direction_rad: 0.0,
        }
    }

    /// Case 1's route up to the end of `fittings` of it, and the body at `head_s_m` moved there
    /// at 0.1 m/s from 1.95 m.
    fn at(fittings: usize, head_s_m: f64) -> (Route, DesignedRoute, scheduler::Plan) {
        let robot = RobotParams::default();
        let mut route = Route::paper_case1();
        route.fittings.truncate(fittings);
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let mut plan = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
        let op = Operator {
            head_speed_m_s: 0.1,
            omega_add_rad_s: 0.0,
        };
        let mut ticks = 0;
        while plan.head_s_m < head_s_m - 1e-9 && ticks < 100_000 {
            plan = step(&plan, &op, &d.regions, &p);
            ticks += 1;
        }
        (route, d, plan)
    }

    #[test]
    fn a_choice_extends_the_curve_keeping_what_the_body_is_on() {
        let robot = RobotParams::default();
        let (route, d, plan) = at(1, 1.99);
        let (r2, d2) = judge(&route, &d, &robot, &plan, 1, elbow(0.15)).unwrap();
        assert_eq!(r2.fittings.len(), 2);
        assert_eq!(d2.curve.segments()[0], d.curve.segments()[0]);
        assert!(d2.end_s_m > d.end_s_m);
        assert_eq!(d2.regions.as_slice().len(), 1, "the elbow's region");
        // The whole of case 1, chosen piece by piece, is case 1's design.
        let (r3, d3) = judge(
            &r2,
            &d2,
            &robot,
            &plan,
            2,
            Fitting::Straight { length_m: 2.0 },
        )
        .unwrap();
        let whole = Route::paper_case1().design(&robot).unwrap();
        assert_eq!(r3, Route::paper_case1());
        assert_eq!(d3.curve.segments(), whole.curve.segments());
        assert_eq!(d3.regions, whole.regions);
        assert_eq!(d3.end_s_m.to_bits(), whole.end_s_m.to_bits());
    }

    #[test]
    fn a_choice_out_of_turn_or_that_cannot_be_designed_is_refused_with_its_reason() {
        let robot = RobotParams::default();
        let (route, d, plan) = at(1, 1.99);
        let (v, why) = judge(&route, &d, &robot, &plan, 2, elbow(0.15)).unwrap_err();
        assert_eq!(v, RouteVerdict::NotNext);
        assert!(why.contains("the next is 1"), "{why}");
        let (v, why) = judge(&route, &d, &robot, &plan, 1, elbow(0.05)).unwrap_err();
        assert_eq!(v, RouteVerdict::Unbraceable);
        assert!(why.contains("route.fittings[1].radius_m"), "{why}");
        let tee = Fitting::Tee {
            outlet: TeeOutlet::Branch,
            sweep_radius_m: 0.2,
            branch_angle_rad: 4.0,
            direction_rad: 0.0,
            run_length_m: 0.3,
        };
        let (v, why) = judge(&route, &d, &robot, &plan, 1, tee).unwrap_err();
        assert_eq!(v, RouteVerdict::Unbraceable);
        assert!(why.contains("branch_angle_rad"), "{why}");
    }

    #[test]
    fn a_bend_that_joins_the_one_a_module_is_passing_is_too_late() {
        let robot = RobotParams::default();
        // Case 1 up to a short straight after the elbow; the body with module 1 in the bend.
        let mut route = Route::paper_case1();
        route.fittings[2] = Fitting::Straight { length_m: 0.2 };
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let mut plan = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
        let op = Operator {
            head_speed_m_s: 0.1,
            omega_add_rad_s: 0.0,
        };
        while plan.mode[0] != Mode::Normal {
            plan = step(&plan, &op, &d.regions, &p);
        }
        // A second elbow 0.2 m on: closer than the merge gap, so it joins the first's region.
        let (v, why) = judge(&route, &d, &robot, &plan, 3, elbow(0.15)).unwrap_err();
        assert_eq!(v, RouteVerdict::TooLate, "{why}");
        assert!(why.contains("module 1 is already passing"), "{why}");
        // The same elbow chosen while the robot was still in the first straight is taken.
        let p0 = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let early = scheduler::Plan::initial(&p0, &d.regions, 1.95).unwrap();
        let (r, d0) = (route.clone(), d.clone());
        let (_, merged) = judge(&r, &d0, &robot, &early, 3, elbow(0.15)).unwrap();
        assert_eq!(merged.regions.as_slice().len(), 1, "merged with the first");
        // A bend whose start module 1 has passed (a straight end, the head clamped there, then
        // the body pushed on by hand in the plan) is too late as well.
        let (route, d, mut plan) = at(1, 2.0);
        plan.head_s_m = d.end_s_m + 2.0 * robot.link_length_m + 0.01;
        let (v, why) = judge(&route, &d, &robot, &plan, 1, elbow(0.15)).unwrap_err();
        assert_eq!(v, RouteVerdict::TooLate);
        assert!(why.contains("module 1's front"), "{why}");
    }
}
