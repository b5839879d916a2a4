//! The kinematics process's logic: a pure map from (curve, plan) to joint targets. It keeps the
//! decoded curve between plans (decoding happens once per curve version, off the per-tick path)
//! and nothing else, so the same inputs give bit-identical outputs whoever runs it — the process,
//! `pipesnake replay` or a test.

#![warn(missing_docs)]

pub mod process;

use pipesnake_control::curve::Curve;
use pipesnake_control::joints::joint_targets;
use pipesnake_control::robot::RobotParams;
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
    curve: Option<(u32, Curve)>,
}

impl Kinematics {
    /// For `robot`, with no curve yet.
    pub fn new(robot: RobotParams) -> Self {
        Kinematics { robot, curve: None }
    }

    /// Takes a new curve message (decoded once).
    pub fn set_curve(&mut self, msg: &TargetCurve) -> Result<(), pipesnake_control::Error> {
        let (curve, _) = msg.to_control()?;
        self.curve = Some((msg.version, curve));
        Ok(())
    }

    /// The version of the curve in use.
    pub fn curve_version(&self) -> Option<u32> {
        self.curve.as_ref().map(|c| c.0)
    }

    /// Joint targets for `plan` (eqs. 3–8): the hot path, no allocation.
    pub fn targets(&self, plan: &Plan) -> Result<JointTargets, Skip> {
        let Some((version, curve)) = &self.curve else {
            return Err(Skip::NoCurve);
        };
        if *version != plan.curve_version {
            return Err(Skip::CurveVersion {
                wanted: plan.curve_version,
                have: *version,
            });
        }
        let p = plan.to_control().map_err(Skip::BadPlan)?;
        let jt = joint_targets(curve, &p, &self.robot);
        let mut out = JointTargets::default();
        out.set_from_control(&jt);
        out.header.tick = plan.header.tick;
        out.header.origin_stamp_ns = plan.header.origin_stamp_ns;
        out.curve_version = *version;
        out.hold = plan.estop;
        Ok(out)
    }
}
