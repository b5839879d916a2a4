//! Link-based shift control, the earlier method of the paper's refs. [22, 29] that its section 4
//! sets the module-wise control against (its Fig. 4): the body's shape is a backbone curve fixed
//! in the world, and the robot slides along it, so every joint takes, link by link, the bend the
//! joint ahead of it had. Here for the comparison on the physics plant, not for driving a robot:
//! in a vertical pipe it cannot keep a module's zigzag, and the robot slips down.
//!
//! # The backbone and the fit
//! The backbone is the body's starting shape behind the head and the target curve ahead of it,
//! parametrised by the body arc c measured backward from the head tip at the start (c = k l at
//! joint k, the joints counted from the head: odd k yaw, even k pitch; c < 0 lies ahead of the
//! starting head, on the target curve at world arc s = s_h,0 − c). The start's angles are spread
//! as a curvature density over the cells of eq. (3)'s windows (a yaw or pitch joint's cell is the
//! 2l centred on it, the same-axis joints being 2l apart), so that the fit reproduces the
//! starting angles exactly. After the robot has slid d along the backbone, joint k's angle is
//! the density integrated over its window moved forward by d, [k l − d − l, k l − d + l]: the
//! linear interpolation between the starting angles of the joints 2l apart, plus the target
//! curve's own eq. (3) integral for the part of the window ahead of the start (minus sign of
//! eqs. 3). Behind the starting tail the backbone is straight.
//!
//! The zigzag of braced modules alternates in sign from pitch joint to pitch joint
//! (Ψ, −2Ψ, 2Ψ, −2Ψ, … by eqs. 4–6), so shifted by l it averages to a straight body and by 2l it
//! is its own mirror image: the wheels leave the wall twice per 2l of travel.
//!
//! # Wheel speeds
//! Every wheel slides along the backbone at ṡ; it rolls on the wall its axle's pitch joint bends
//! it toward: σ = −1 (the opposite wall, eq. 8's sign) where that joint's angle is negative, +1
//! otherwise, the tail-end wheel opposite to the wheel ahead of it, so ω_i = σ_i (ṡ / r + ω_add).
//! The links' own turning (Ω_link of [`crate::joints`]) is left out: in a straight pipe the links
//! turn only while the zigzag shifts through them, and the method of [22, 29] is not the subject.
//!
//! [`link_shift_targets`] is a pure function of its inputs and allocates nothing.
//!
//! # As a planner option
//! `[planner] shift = "link-wise"` ([`ShiftMethod`]) drives the stack by it: the planner keeps
//! the starting plan as it was ([`still`]: modes, lengths and s_h,0 frozen, the backbone's start)
//! and advances the slide d by the operator's speed; each plan carries d and its rate
//! (`shift_m`, `shift_rate_m_s`), so the kinematics computes the targets from the plan alone, as
//! for the module-wise control: the frozen plan's own targets are the backbone's start.

use crate::curve::Curve;
use crate::joints::JointTargets;
use crate::robot::RobotParams;
use crate::scheduler::Plan;
use crate::MAX_UNITS;

/// How the planner moves the body: the paper's module-wise control, or the link-wise shift of
/// its refs. [22, 29] for the comparison of its Fig. 4 (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum ShiftMethod {
    /// The paper's: braced modules keep their zigzag, shifted module by module (eqs. 2–8).
    #[default]
    ModuleWise = 0,
    /// Refs. [22, 29]: the starting shape slid link by link along a world-fixed backbone
    /// ([`link_shift_targets`]); in a vertical pipe the robot slips down.
    LinkWise = 1,
}

impl ShiftMethod {
    /// The name used in configs and logs (`module-wise`, `link-wise`).
    pub fn name(self) -> &'static str {
        match self {
            ShiftMethod::ModuleWise => "module-wise",
            ShiftMethod::LinkWise => "link-wise",
        }
    }

    /// Decodes the `repr(u8)` value.
    pub fn from_u8(v: u8) -> Option<ShiftMethod> {
        match v {
            0 => Some(ShiftMethod::ModuleWise),
            1 => Some(ShiftMethod::LinkWise),
            _ => None,
        }
    }
}

/// The plan of the tick after `plan` with nothing of it moving: the same s_h, lengths, modes and
/// regions, no rates, `omega_add_rad_s` passed through. Under the link-wise shift every plan is
/// the starting one carried on this way (the backbone's start), the slide carried beside it.
pub fn still(plan: &Plan, omega_add_rad_s: f64) -> Plan {
    Plan {
        tick: plan.tick + 1,
        head_rate_m_s: 0.0,
        length_rate_m_s: [0.0; crate::MAX_MODULES],
        omega_add_rad_s,
        step: crate::scheduler::Step::none(plan.mode),
        ..*plan
    }
}

/// Where the robot started and the backbone it slides along.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backbone {
    /// The joint targets of the starting shape (the module-wise targets of the starting plan).
    pub start: JointTargets,
    /// The head's arc on the target curve at the start, s_h,0, m.
    pub start_head_s_m: f64,
}

/// The joint and wheel targets of link-based shift control after the robot has slid
/// `shift_m` forward along `backbone` (whose part ahead of the start is `curve`), moving at
/// `shift_rate_m_s` with the operator's `omega_add_rad_s`; clamped to the robot's limits as the
/// module-wise targets are.
pub fn link_shift_targets(
    backbone: &Backbone,
    curve: &Curve,
    shift_m: f64,
    shift_rate_m_s: f64,
    omega_add_rad_s: f64,
    robot: &RobotParams,
) -> JointTargets {
    let l = robot.link_length_m;
    let n = backbone.start.units;
    let start = &backbone.start;
    // Integral of the backbone's density of one axis over initial body arcs [lo, hi]: the cells
    // of joints `first_arc_m + 2l·i` (i < count), angles `angles`, and the curve ahead of c = 0
    // (`curve_axis`: 0 pitch, 1 yaw), where no cell lies.
    let window = |angles: &[f64; MAX_UNITS],
                  count: usize,
                  first_arc_m: f64,
                  axis: usize,
                  lo: f64,
                  hi: f64| {
        let mut sum = 0.0;
        for (i, angle) in angles.iter().enumerate().take(count) {
            let centre = first_arc_m + 2.0 * l * i as f64;
            let overlap = (hi.min(centre + l) - lo.max(centre - l)).max(0.0);
            sum += angle * overlap / (2.0 * l);
        }
        // Ahead of the first cell: the target curve, at world arcs s = s_h,0 − c.
        let front = first_arc_m - l;
        if lo < front {
            let (s0, s1) = (
                backbone.start_head_s_m - hi.min(front),
                backbone.start_head_s_m - lo,
            );
            let k = curve.integral(s0, s1);
            sum -= if axis == 0 { k.0 } else { k.1 };
        }
        sum
    };
    let mut out = JointTargets::zero(n);
    for u in 0..n {
        // Yaw joint u+1 is joint 2u+1 from the head.
        let c = (2 * u + 1) as f64 * l - shift_m;
        out.yaw_rad[u] = window(&start.yaw_rad, n, l, 1, c - l, c + l);
    }
    for p in 0..n - 1 {
        // Pitch joint p+1 is joint 2p+2 from the head.
        let c = (2 * p + 2) as f64 * l - shift_m;
        out.pitch_rad[p] = window(&start.pitch_rad, n - 1, 2.0 * l, 0, c - l, c + l);
    }
    let r = robot.wheel_radius_m;
    let mut sigma = 1.0;
    for a in 1..n {
        sigma = if a < n - 1 {
            if out.pitch_rad[a] < 0.0 {
                -1.0
            } else {
                1.0
            }
        } else {
            -sigma
        };
        out.wheel_rad_s[a] = sigma * (shift_rate_m_s / r + omega_add_rad_s);
    }
    crate::joints::clamp_to_limits(&mut out, robot);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::route::{Fitting, Route};
    use crate::scheduler::{Plan, SchedulerParams};

    /// The robot braced in a straight pipe: every module in the zigzag.
    fn braced() -> (RobotParams, Curve, Backbone) {
        let robot = RobotParams::default();
        let mut route = Route::paper_case1();
        route.fittings = vec![Fitting::Straight { length_m: 5.0 }];
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let start = Plan::initial(&p, &d.regions, 3.0).unwrap();
        let targets = crate::joints::joint_targets(&d.curve, &start, &robot);
        let backbone = Backbone {
            start: targets,
            start_head_s_m: start.head_s_m,
        };
        (robot, d.curve, backbone)
    }

    #[test]
    fn unshifted_it_is_the_start_shifted_by_2l_each_bend_moves_one_pitch_joint_back() {
        let (robot, curve, bb) = braced();
        let l = robot.link_length_m;
        let n = bb.start.units;
        let at0 = link_shift_targets(&bb, &curve, 0.0, 0.0, 0.0, &robot);
        for u in 0..n {
            assert!(
                (at0.yaw_rad[u] - bb.start.yaw_rad[u]).abs() < 1e-12,
                "yaw {}",
                u + 1
            );
            if u + 1 < n {
                let d = at0.pitch_rad[u] - bb.start.pitch_rad[u];
                assert!(d.abs() < 1e-12, "pitch {}: {d}", u + 1);
            }
        }
        let psi = bb.start.pitch_rad[0];
        assert!(psi > 0.1, "the zigzag's fold Ψ = {psi}");
        // Shifted by 2l: the pattern moves one pitch joint toward the tail, the straight pipe
        // ahead comes in at the front; the zigzag is its own mirror image.
        let at2 = link_shift_targets(&bb, &curve, 2.0 * l, 0.05, 0.0, &robot);
        assert!(at2.pitch_rad[0].abs() < 1e-12);
        for p in 1..n - 1 {
            let want = bb.start.pitch_rad[p - 1];
            assert!((at2.pitch_rad[p] - want).abs() < 1e-12, "pitch {}", p + 1);
            assert!(
                at2.pitch_rad[p] * bb.start.pitch_rad[p] <= 0.0,
                "pitch {} mirrored",
                p + 1
            );
        }
        // Shifted by l: halfway, where ±2Ψ meet the body is straight.
        let at1 = link_shift_targets(&bb, &curve, l, 0.05, 0.0, &robot);
        for p in 2..n - 1 {
            assert!(
                at1.pitch_rad[p].abs() < 1e-12,
                "pitch {}: {}",
                p + 1,
                at1.pitch_rad[p]
            );
        }
        // Every wheel rolls the body forward on the wall its joint bends it toward.
        let r = robot.wheel_radius_m;
        for a in 1..n {
            let sigma = if a < n - 1 && at0.pitch_rad[a] < 0.0 {
                -1.0
            } else {
                1.0
            };
            let want = if a == n - 1 { 1.0 } else { sigma };
            assert_eq!(at0.wheel_rad_s[a], 0.0);
            let moving = link_shift_targets(&bb, &curve, 0.0, 0.05, 0.0, &robot);
            assert!(
                (moving.wheel_rad_s[a] - want * 0.05 / r).abs() < 1e-12,
                "wheel {}",
                a + 1
            );
        }
    }

    #[test]
    fn the_same_inputs_give_bit_identical_targets() {
        let (robot, curve, bb) = braced();
        let a = link_shift_targets(&bb, &curve, 0.1234, 0.05, 0.2, &robot);
        let b = link_shift_targets(&bb, &curve, 0.1234, 0.05, 0.2, &robot);
        assert_eq!(a, b);
    }

    /// Carried on unmoved, the plan keeps its shape to the bit: the same targets, one tick on.
    #[test]
    fn a_still_plan_is_the_same_shape_one_tick_on() {
        let robot = RobotParams::default();
        let route = Route::paper_case1();
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let mut plan = Plan::initial(&p, &d.regions, 1.95).unwrap();
        let op = crate::scheduler::Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        // Moving, so that the rates and step it carries are not already zero.
        for _ in 0..50 {
            plan = crate::scheduler::step(&plan, &op, &d.regions, &p);
        }
        let next = still(&plan, 0.3);
        assert_eq!(next.tick, plan.tick + 1);
        assert_eq!(next.head_s_m, plan.head_s_m);
        assert_eq!((next.length_m, next.mode), (plan.length_m, plan.mode));
        assert_eq!(next.head_rate_m_s, 0.0);
        assert_eq!(next.length_rate_m_s, [0.0; crate::MAX_MODULES]);
        assert_eq!(next.step, crate::scheduler::Step::none(plan.mode));
        assert_eq!(next.omega_add_rad_s, 0.3);
        let (a, b) = (
            crate::joints::joint_targets(&d.curve, &plan, &robot),
            crate::joints::joint_targets(&d.curve, &next, &robot),
        );
        assert_eq!((a.yaw_rad, a.pitch_rad), (b.yaw_rad, b.pitch_rad));
    }
}
