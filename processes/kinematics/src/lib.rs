//! The kinematics process's logic: a pure map from (curve, plan) to joint targets. It keeps the
//! decoded curve between plans (decoding happens once per curve version, off the per-tick path;
//! the one before it is kept too, so a plan of the old version still in flight when a live
//! route's extension arrives is computed on the curve it names)
//! and the fit chosen in the config (`[kinematics] fit`), and nothing else, so the same inputs give bit-identical outputs whoever runs it — the process,
//! `pipesnake replay` or a test.

#![warn(missing_docs)]

pub mod process;

use pipesnake_control::curve::Curve;
use pipesnake_control::fit::Fit;
use pipesnake_control::geometry::Contact;
use pipesnake_control::joints::{braced_yaw_joints, targets_reusing, LastFit};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::shift::{link_shift_targets, Backbone, ShiftMethod};
use pipesnake_types::messages::{JointTargets, Plan, TargetCurve};

/// Why no targets could be computed for a plan.
#[derive(Debug, Clone, PartialEq)]
pub enum Skip {
    /// No curve has arrived yet.
    NoCurve,
    /// The plan refers to a curve version we do not have.
    CurveVersion {
        /// What the plan wants.
        wanted: u32,
        /// What we have.
        have: u32,
    },
    /// The plan message is malformed.
    BadPlan(String),
}

/// Curve state and the per-tick computation.
pub struct Kinematics {
    robot: RobotParams,
    fit: Fit,
    /// Version, curve, and where the wheels meet the pipe.
    curve: Option<(u32, Curve, Contact)>,
    /// The curve before it.
    previous: Option<(u32, Curve, Contact)>,
    /// The on-curve fit's body of the last plan, the next plan's body before
    /// ([`pipesnake_control::joints::on_curve_targets_reusing`]: it halves the tick's work and
    /// changes no bit of its output).
    last_fit: LastFit,
}

impl Kinematics {
    /// For `robot`, computing by `fit`, with no curve yet.
    pub fn new(robot: RobotParams, fit: Fit) -> Self {
        Kinematics {
            robot,
            fit,
            curve: None,
            previous: None,
            last_fit: LastFit::default(),
        }
    }

    /// Takes a new curve message (decoded once).
    pub fn set_curve(&mut self, msg: &TargetCurve) -> Result<(), pipesnake_control::Error> {
        let (curve, _) = msg.to_control()?;
        let contact = msg.contact();
        if !(contact.offset_m.is_finite() && (0.0..1.0).contains(&contact.offset_m)) {
            return Err(pipesnake_control::Error::param(
                "curve.contact_offset_m",
                contact.offset_m,
                "a finite offset in [0, 1) m",
            ));
        }
        let radius = contact.axle_radius_m;
        if !(radius.is_finite() && radius > 0.0 && radius < 1.0) {
            return Err(pipesnake_control::Error::param(
                "curve.axle_radius_m",
                radius,
                "a finite distance in (0, 1) m from the pipe's axis to the wheels' contact line \
                 (0 in a curve logged before pipesnake/TargetCurve/v3)",
            ));
        }
        self.previous = self.curve.take();
        self.curve = Some((msg.version, curve, contact));
        Ok(())
    }

    /// Ticks whose last body was taken from the fit of the plan before, not fitted again.
    pub fn reused_fits(&self) -> u64 {
        self.last_fit.reused
    }

    /// The version of the curve in use.
    pub fn curve_version(&self) -> Option<u32> {
        self.curve.as_ref().map(|c| c.0)
    }

    /// Joint targets for `plan` (eqs. 3–8, or the link-wise shift of a plan that says so): the
    /// hot path, no allocation. A pure function of the plan and the curve it names (what it
    /// keeps of the last plan only saves work).
    pub fn targets(&mut self, plan: &Plan) -> Result<JointTargets, Skip> {
        let Some((newest, ..)) = &self.curve else {
            return Err(Skip::NoCurve);
        };
        let Some((version, curve, offset)) = [&self.curve, &self.previous]
            .into_iter()
            .flatten()
            .find(|c| c.0 == plan.curve_version)
        else {
            return Err(Skip::CurveVersion {
                wanted: plan.curve_version,
                have: *newest,
            });
        };
        let p = plan.to_control().map_err(Skip::BadPlan)?;
        let method = ShiftMethod::from_u8(plan.method).ok_or_else(|| {
            Skip::BadPlan(format!(
                "plan.method = {}: expected 0 (module-wise) or 1 (link-wise)",
                plan.method
            ))
        })?;
        let mut jt = targets_reusing(
            self.fit,
            curve,
            *offset,
            &p,
            &self.robot,
            &mut self.last_fit,
        );
        if method == ShiftMethod::LinkWise {
            if !(plan.shift_m.is_finite() && plan.shift_rate_m_s.is_finite()) {
                return Err(Skip::BadPlan(format!(
                    "plan.shift_m = {}, shift_rate_m_s = {}: expected finite numbers",
                    plan.shift_m, plan.shift_rate_m_s
                )));
            }
            // The plan is the starting one: its targets are the backbone's start.
            let backbone = Backbone {
                start: jt,
                start_head_s_m: p.head_s_m,
            };
            jt = link_shift_targets(
                &backbone,
                curve,
                plan.shift_m,
                plan.shift_rate_m_s,
                p.omega_add_rad_s,
                &self.robot,
            );
        }
        let mut out = JointTargets::default();
        out.set_from_control(&jt);
        out.header.tick = plan.header.tick;
        out.header.origin_stamp_ns = plan.header.origin_stamp_ns;
        out.curve_version = *version;
        out.braced_yaw = braced_yaw_joints(&p);
        out.hold = plan.estop;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_control::joints::{joint_targets, on_curve_targets};
    use pipesnake_control::route::Route;
    use pipesnake_control::scheduler::{step, Mode, Operator, SchedulerParams};
    use pipesnake_types::messages::AXLE_RADIUS_NOT_LOGGED;

    /// A case-1 plan with module 1 in the bend, its curve message and the route.
    fn in_the_bend() -> (Plan, TargetCurve, pipesnake_control::route::DesignedRoute) {
        let robot = RobotParams::default();
        let d = Route::paper_case1().design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let mut plan = pipesnake_control::scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        while plan.mode[0] != Mode::Normal || plan.head_s_m < 2.3 {
            plan = step(&plan, &op, &d.regions, &p);
        }
        let mut msg = Plan::default();
        msg.set_from_control(&plan);
        msg.curve_version = 1;
        let curve = TargetCurve::from_control(1, &d.curve, &d.regions, d.end_s_m, d.contact());
        (msg, curve, d)
    }

    /// The targets name the yaw joints of the braced modules (bit i: yaw joint i+1): module j's
    /// 2j+2 and 2j+3, and the head unit's yaw joint 1 with module 1.
    #[test]
    fn the_targets_name_the_braced_modules_yaw_joints() {
        let robot = RobotParams::default();
        let (mut plan, curve, _) = in_the_bend();
        let mut kin = Kinematics::new(robot, Fit::Paper);
        kin.set_curve(&curve).unwrap();
        // Module 1 follows the curve, modules 2–5 are braced: yaw joints 4–11.
        assert_eq!(&plan.mode[..5], &[2, 0, 0, 0, 0]);
        assert_eq!(kin.targets(&plan).unwrap().braced_yaw, 0b111_1111_1000);
        // Module 1 braced, module 3 contracting, the tail module extending: yaw 1–5 and 8–9.
        plan.mode[..5].copy_from_slice(&[0, 0, 3, 0, 1]);
        assert_eq!(kin.targets(&plan).unwrap().braced_yaw, 0b001_1001_1111);
    }

    #[test]
    fn the_configured_fit_computes_the_targets() {
        let robot = RobotParams::default();
        let (plan, curve, d) = in_the_bend();
        let p = plan.to_control().unwrap();
        for (fit, expected) in [
            (Fit::Paper, joint_targets(&d.curve, &p, &robot)),
            (
                Fit::OnCurve,
                on_curve_targets(&d.curve, d.contact(), &p, &robot),
            ),
        ] {
            let mut kin = Kinematics::new(robot, fit);
            kin.set_curve(&curve).unwrap();
            let got = kin.targets(&plan).unwrap();
            let mut want = JointTargets::default();
            want.set_from_control(&expected);
            assert_eq!(got.yaw_rad, want.yaw_rad, "{fit:?}");
            assert_eq!(got.pitch_rad, want.pitch_rad, "{fit:?}");
            assert_eq!(got.wheel_rad_s, want.wheel_rad_s, "{fit:?}");
        }
        // In the bend the two fits differ: they are not the same computation under two names.
        let (a, b) = (
            joint_targets(&d.curve, &p, &robot),
            on_curve_targets(&d.curve, d.contact(), &p, &robot),
        );
        assert!((0..10).any(|u| (a.pitch_rad[u] - b.pitch_rad[u]).abs() > 1e-3));
    }

    #[test]
    fn consecutive_plans_fit_the_body_once_and_give_the_same_bits() {
        let robot = RobotParams::default();
        let (plan, curve, d) = in_the_bend();
        let p0 = plan.to_control().unwrap();
        let params = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        let p1 = step(&p0, &op, &d.regions, &params);
        let mut next = plan;
        next.set_from_control(&p1);
        let mut kin = Kinematics::new(robot, Fit::OnCurve);
        kin.set_curve(&curve).unwrap();
        kin.targets(&plan).unwrap();
        assert_eq!(kin.reused_fits(), 0);
        let got = kin.targets(&next).unwrap();
        assert_eq!(
            kin.reused_fits(),
            1,
            "the body of the plan before was fitted again"
        );
        let mut want = JointTargets::default();
        want.set_from_control(&on_curve_targets(&d.curve, d.contact(), &p1, &robot));
        assert_eq!(
            got.wheel_rad_s.map(f64::to_bits),
            want.wheel_rad_s.map(f64::to_bits)
        );
        assert_eq!(
            got.pitch_rad.map(f64::to_bits),
            want.pitch_rad.map(f64::to_bits)
        );
    }

    /// A link-wise plan's targets are the shift's of the backbone its own targets start; a
    /// plan with another method code or a slide that is not a number is refused by name.
    #[test]
    fn a_link_wise_plan_is_the_shift_of_its_own_targets_and_a_bad_one_is_refused() {
        let robot = RobotParams::default();
        let (mut plan, curve, d) = in_the_bend();
        plan.method = ShiftMethod::LinkWise as u8;
        plan.shift_m = 0.123;
        plan.shift_rate_m_s = 0.05;
        let p = plan.to_control().unwrap();
        let mut kin = Kinematics::new(robot, Fit::Paper);
        kin.set_curve(&curve).unwrap();
        let got = kin.targets(&plan).unwrap();
        let backbone = Backbone {
            start: joint_targets(&d.curve, &p, &robot),
            start_head_s_m: p.head_s_m,
        };
        let mut want = JointTargets::default();
        want.set_from_control(&link_shift_targets(
            &backbone,
            &d.curve,
            0.123,
            0.05,
            p.omega_add_rad_s,
            &robot,
        ));
        assert_eq!(
            got.pitch_rad.map(f64::to_bits),
            want.pitch_rad.map(f64::to_bits)
        );
        assert_eq!(
            got.yaw_rad.map(f64::to_bits),
            want.yaw_rad.map(f64::to_bits)
        );
        assert_eq!(
            got.wheel_rad_s.map(f64::to_bits),
            want.wheel_rad_s.map(f64::to_bits)
        );
        // Not the module-wise targets of the same plan.
        plan.method = 0;
        let module = kin.targets(&plan).unwrap();
        assert!((0..10).any(|u| (module.pitch_rad[u] - got.pitch_rad[u]).abs() > 1e-3));
        plan.method = 2;
        assert_eq!(
            kin.targets(&plan),
            Err(Skip::BadPlan(
                "plan.method = 2: expected 0 (module-wise) or 1 (link-wise)".into()
            ))
        );
        plan.method = 1;
        plan.shift_m = f64::NAN;
        assert!(
            matches!(kin.targets(&plan), Err(Skip::BadPlan(m)) if m.contains("plan.shift_m = NaN"))
        );
    }

    #[test]
    fn a_curve_with_a_bad_contact_offset_is_refused_by_name() {
        let (_, mut curve, _) = in_the_bend();
        curve.contact_offset_m = f64::NAN;
        let mut kin = Kinematics::new(RobotParams::default(), Fit::OnCurve);
        let e = kin.set_curve(&curve).unwrap_err();
        assert!(e.to_string().contains("curve.contact_offset_m"), "{e}");
        assert_eq!(kin.curve_version(), None);
    }

    #[test]
    fn a_curve_without_its_axle_radius_is_refused_by_name() {
        // A curve logged before pipesnake/TargetCurve/v3 reads 0 (serde's default).
        for radius in [AXLE_RADIUS_NOT_LOGGED, f64::NAN, -0.06, 1.5] {
            let (_, mut curve, _) = in_the_bend();
            curve.axle_radius_m = radius;
            let mut kin = Kinematics::new(RobotParams::default(), Fit::OnCurve);
            let e = kin.set_curve(&curve).unwrap_err();
            assert!(e.to_string().contains("curve.axle_radius_m"), "{e}");
            assert_eq!(kin.curve_version(), None);
        }
    }
}
