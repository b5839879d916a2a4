//! Joint angles and wheel speeds for one control tick: the simplified model's fit to the target
//! curve (eqs. 3a–3d), its conversion to the realistic model (eqs. 4–6) and the wheel speeds
//! (eqs. 7–8). This is the hot path: [`joint_targets`] allocates nothing, takes no locks, does no
//! I/O and is a pure function of its inputs.
//!
//! # The fit (eqs. 3a–3d), by the general rule of `paper/NOTES.md`
//! A kept joint's angle is minus the curvature integrated from the middle of the simplified link
//! behind it to the middle of the simplified link ahead of it, where "link" means the span to the
//! next joint of the same axis: yaw joints are 2l apart and integrate ±l; a pitch joint
//! integrates l on a side that is the head unit or a normal-mode module and L/2 on a side that is
//! a module not in normal mode (the printed upper limit "J/2" of eq. 3b is L_j/2).
//!
//! # Realistic model (eqs. 4–6)
//! Ψ_j = acos(L_j / 4l) (eq. 5). A pitch joint at an end of a module not in normal mode gets +Ψ
//! of that module added (eqs. 4b–4d); inside such a module φ_2j = 0, ψ_2j = −2Ψ_j, φ_2j+1 = 0
//! (eq. 6). With the crate's sign convention this puts the middle wheel on the +e_y side, so the
//! end wheels press the contact wall on the −e_y side.
//!
//! # Wheel speeds (eqs. 7–8): the reading chosen
//! The paper's eq. (7), with its lost dot restored, is ω_i = ṡ_i,p / r + Ψ̇_j + ω_add and eq. (8)
//! for the middle wheel of a folded module ω_2j = −(ṡ_2j+1,p / r + ω_add). Both are special cases
//! of the rolling condition this crate implements for every driven wheel:
//!
//! ```text
//!   ω_i = σ_i (v_i / r + ω_add) − Ω_link,i
//! ```
//!
//! where σ_i = +1 for a wheel on the contact wall and −1 for the middle wheel of a module not in
//! normal mode (it rolls on the opposite wall: eq. 8's minus sign), v_i is the wheel centre's
//! speed along the curve, and Ω_link,i is the rotation rate, about the axle, of the link that
//! carries the wheel (the wheel's motor turns it relative to that link). For the rear-end wheel of
//! a folded module the carrying link is the second half of the zigzag, at −Ψ_j to the module's
//! chord, so −Ω_link = +Ψ̇_j: exactly eq. (7). For the middle wheel of a folded module that is not
//! changing length, v = ṡ_2j+1,p and Ω_link = 0: exactly eq. (8). The general form differs from
//! the printed equations in two places, both where the printed ones would make a wheel slip:
//! the middle wheel during a transition (its centre moves at the mean of the two ends' speeds and
//! its link turns at +Ψ̇_j), and wheels of normal-mode links inside a bend, whose links turn at
//! κ_p v (with r = 37.5 mm against a 214 mm bend that is a 17 % correction). Rates are those of
//! the last control tick (the plan's backward differences), so that the wheels turn by what the
//! body moved between the previous targets and these ones; Ψ̇ is the exact difference
//! (Ψ(L) − Ψ(L − L̇ dt)) / dt, finite even where dΨ/dL is not (L → 4l).

use crate::curve::{Curve, Pose, Segment, Vector3};
use crate::fit::{fit_on_curve, fit_on_curve_into, Fit, FittedBody};
use crate::geometry::Contact;
use crate::robot::RobotParams;
use crate::scheduler::{Mode, Plan};
use crate::{MAX_MODULES, MAX_SEGMENTS, MAX_UNITS};

/// Joint and wheel targets for one tick. Zero-based indices as in the crate docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTargets {
    /// Number of units n.
    pub units: usize,
    /// Yaw joint angles φ_i,d, rad (n of them).
    pub yaw_rad: [f64; MAX_UNITS],
    /// Pitch joint angles ψ_i,d, rad (n − 1 of them).
    pub pitch_rad: [f64; MAX_UNITS],
    /// Wheel speed of axle i, rad/s (n of them; axle 1, the head unit's, is not driven: 0).
    pub wheel_rad_s: [f64; MAX_UNITS],
    /// Bit i set: yaw joint i+1 was clamped to its limit.
    pub yaw_clamped: u32,
    /// Bit i set: pitch joint i+1 was clamped to its limit.
    pub pitch_clamped: u32,
    /// Bit i set: wheel i+1 was clamped to its speed limit.
    pub wheel_clamped: u32,
}

impl JointTargets {
    /// Every angle and wheel speed 0 for `units` units, nothing clamped: what a fit fills in.
    pub const fn zero(units: usize) -> Self {
        JointTargets {
            units,
            yaw_rad: [0.0; MAX_UNITS],
            pitch_rad: [0.0; MAX_UNITS],
            wheel_rad_s: [0.0; MAX_UNITS],
            yaw_clamped: 0,
            pitch_clamped: 0,
            wheel_clamped: 0,
        }
    }

    /// True if any target was clamped.
    pub fn any_clamped(&self) -> bool {
        self.yaw_clamped | self.pitch_clamped | self.wheel_clamped != 0
    }
}

/// Ψ of eq. (5) for a module of length `length_m`.
#[inline]
pub fn fold_angle_rad(length_m: f64, link_length_m: f64) -> f64 {
    (length_m / (4.0 * link_length_m)).clamp(-1.0, 1.0).acos()
}

/// The yaw joints of the modules braced in anti-slip mode, as bits (bit i: yaw joint i+1,
/// zero-based index i as in the crate docs): module j's two inner yaw joints 2j+1 and 2j+2
/// (between its rear and middle axles and between its middle and front ones) and, with
/// module 0, the head unit's yaw joint 0. A backend whose yaw servos have an integral term runs
/// it on these: braced, a yaw servo that gives under the wheels' sideways forces steers them,
/// and the body twists round the pipe as it climbs (README, "The braced body twists round the
/// pipe"); a module that follows the curve or changes length keeps its servos' give.
pub fn braced_yaw_joints(plan: &Plan) -> u32 {
    let mut bits = 0u32;
    for j in 0..plan.modules {
        if plan.mode[j] == Mode::AntiSlip {
            bits |= 0b11 << (2 * j + 1);
            if j == 0 {
                bits |= 1;
            }
        }
    }
    bits
}

#[inline]
fn clamp(v: f64, limit: f64, mask: &mut u32, bit: usize) -> f64 {
    if v > limit {
        *mask |= 1 << bit;
        limit
    } else if v < -limit {
        *mask |= 1 << bit;
        -limit
    } else {
        v
    }
}

/// Computes every joint angle and wheel speed for `plan` on `curve` (eqs. 3–8).
pub fn joint_targets(curve: &Curve, plan: &Plan, robot: &RobotParams) -> JointTargets {
    let l = robot.link_length_m;
    let r = robot.wheel_radius_m;
    let m = plan.modules;
    let n = 2 * m + 1;
    let arcs = plan.arcs(l);
    let normal = |j: usize| plan.mode[j] == Mode::Normal;
    let mut psi = [0.0f64; crate::MAX_MODULES];
    let mut psi_rate = [0.0f64; crate::MAX_MODULES];
    for j in 0..m {
        // Ψ̇ also on the tick an extension completes (the module is already normal, Ψ = 0).
        psi[j] = if normal(j) {
            0.0
        } else {
            fold_angle_rad(plan.length_m[j], l)
        };
        let before = fold_angle_rad(plan.length_m[j] - plan.length_rate_m_s[j] * plan.dt_s, l);
        psi_rate[j] = (psi[j] - before) / plan.dt_s;
    }
    let mut out = JointTargets::zero(n);
    let yaw_fit = |s: f64| -curve.integral(s - l, s + l).1;
    let pitch_fit = |s: f64, behind: f64, ahead: f64| -curve.integral(s - behind, s + ahead).0;

    // Yaw joint 1 (head unit) — eq. 3a.
    out.yaw_rad[0] = yaw_fit(arcs.yaw_s_m[0]);
    for j in 0..m {
        let front = 2 * j; // pitch joint 2j−1 (1-based j) = axle index 2j
                           // Pitch joint at the front end of module j: eqs. 3a–3d and 4a–4d.
        let ahead = if j == 0 || normal(j - 1) {
            l
        } else {
            plan.length_m[j - 1] / 2.0
        };
        let behind = if normal(j) { l } else { plan.length_m[j] / 2.0 };
        let mut angle = pitch_fit(arcs.axle_s_m[front], behind, ahead);
        if j > 0 && !normal(j - 1) {
            angle += psi[j - 1];
        }
        if !normal(j) {
            angle += psi[j];
        }
        out.pitch_rad[front] = angle;
        // Inner joints: eq. 3a in normal mode, eq. 6 otherwise.
        if normal(j) {
            out.yaw_rad[front + 1] = yaw_fit(arcs.yaw_s_m[front + 1]);
            out.pitch_rad[front + 1] = pitch_fit(arcs.axle_s_m[front + 1], l, l);
            out.yaw_rad[front + 2] = yaw_fit(arcs.yaw_s_m[front + 2]);
        } else {
            out.yaw_rad[front + 1] = 0.0;
            out.pitch_rad[front + 1] = -2.0 * psi[j];
            out.yaw_rad[front + 2] = 0.0;
        }
    }

    // Wheels: axle a+1 is carried by link 2(a+1), in unit a+1 (module (a+1)/2, 1-based).
    for a in 1..n {
        let j = (a + 1) / 2 - 1;
        let middle = a % 2 == 1;
        let v = arcs.axle_rate_m_s[a];
        // The carrying link is the first half of the module's zigzag (+Ψ) for the middle axle
        // and the second half (−Ψ) for the rear-end axle.
        let fold_rate = if middle { psi_rate[j] } else { -psi_rate[j] };
        let (sigma, link_rate) = if normal(j) {
            // The link spans [s_a, s_a + l]; its chord turns with the curve frame at its middle.
            let mid = arcs.axle_s_m[a] + l / 2.0;
            let turned = curve.integral(mid - v * plan.dt_s, mid).0;
            (1.0, turned / plan.dt_s + fold_rate)
        } else if middle {
            (-1.0, fold_rate)
        } else {
            (1.0, fold_rate)
        };
        out.wheel_rad_s[a] = sigma * (v / r + plan.omega_add_rad_s) - link_rate;
    }

    clamp_to_limits(&mut out, robot);
    out
}

/// Clamps every target to the robot's limits and records which were clamped.
pub(crate) fn clamp_to_limits(out: &mut JointTargets, robot: &RobotParams) {
    let n = out.units;
    for u in 0..n {
        out.yaw_rad[u] = clamp(out.yaw_rad[u], robot.yaw_limit_rad, &mut out.yaw_clamped, u);
        out.wheel_rad_s[u] = clamp(
            out.wheel_rad_s[u],
            robot.wheel_speed_limit_rad_s,
            &mut out.wheel_clamped,
            u,
        );
    }
    for p in 0..n - 1 {
        out.pitch_rad[p] = clamp(
            out.pitch_rad[p],
            robot.pitch_limit_rad,
            &mut out.pitch_clamped,
            p,
        );
    }
}

/// The joint targets of `plan` by the chosen `fit`; `contact` places the wheels' contact line
/// from `curve` and the pipe's axis (the paper's fit does not use it).
pub fn targets(
    fit: Fit,
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
) -> JointTargets {
    match fit {
        Fit::Paper => joint_targets(curve, plan, robot),
        Fit::OnCurve => on_curve_targets(curve, contact, plan, robot),
    }
}

/// [`targets`], keeping the on-curve fit's last body in `last` for the next tick
/// ([`on_curve_targets_reusing`]; the paper's fit keeps nothing). The same bits as [`targets`].
pub fn targets_reusing(
    fit: Fit,
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    last: &mut LastFit,
) -> JointTargets {
    match fit {
        Fit::Paper => joint_targets(curve, plan, robot),
        Fit::OnCurve => on_curve_targets_reusing(curve, contact, plan, robot, last),
    }
}

/// Joint angles by the on-curve fit ([`crate::fit`]) and wheel speeds by the rolling condition
/// of the module docs with v and Ω_link from the fitted bodies of this tick and the last one
/// ([`Plan::before`]): v is the rate of the wheel's foot along the contact line (arc of the
/// line, which is (1 − d·κ_p) times the curve's arc), Ω_link the rotation rate, about the axle,
/// of the link that carries the wheel.
pub fn on_curve_targets(
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
) -> JointTargets {
    let now = fit_on_curve(curve, contact, plan, robot);
    let before = fit_on_curve(curve, contact, &plan.before(robot.link_length_m), robot);
    rolling_targets(curve, contact, plan, robot, &now, &before)
}

/// [`on_curve_targets`], taking the last tick's body from `last` when `last` fitted exactly that
/// body (the tick before, on the same curve: the kinematics' every tick but the first and one
/// after a skipped plan), and keeping this tick's there for the next. Half the work; the same
/// bits as [`on_curve_targets`] whether the body is taken or fitted (a fit is a pure function of
/// what [`LastFit`] compares, bit for bit).
pub fn on_curve_targets_reusing(
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    last: &mut LastFit,
) -> JointTargets {
    let prev = plan.before(robot.link_length_m);
    let (same_curve, same_body) = last.compare(curve, contact, &prev, robot);
    // The two bodies: the last one (taken, or fitted here for `prev`) and this tick's, written
    // into the other slot.
    let k = last.newest;
    let [b0, b1] = &mut last.bodies;
    let (before, now) = if k == 0 { (b0, b1) } else { (b1, b0) };
    if same_curve && same_body {
        last.reused += 1;
    } else {
        fit_on_curve_into(curve, contact, &prev, robot, before);
    }
    fit_on_curve_into(curve, contact, plan, robot, now);
    let out = rolling_targets(curve, contact, plan, robot, now, before);
    last.newest = 1 - k;
    last.keep(curve, contact, plan, robot, same_curve);
    out
}

/// The body the on-curve fit last put out and everything it was a function of (the curve's
/// origin and pieces, the contact offset, the link length, the plan's modules, s_h, L_j and
/// modes), compared bit for bit ([`on_curve_targets_reusing`]).
#[derive(Debug, Clone)]
pub struct LastFit {
    input: Option<FitInput>,
    /// The last body (`bodies[newest]`) and room for the next.
    bodies: [FittedBody; 2],
    newest: usize,
    /// Ticks whose last body was taken from here, not fitted again.
    pub reused: u64,
}

impl Default for LastFit {
    fn default() -> Self {
        LastFit {
            input: None,
            bodies: [FittedBody::EMPTY; 2],
            newest: 0,
            reused: 0,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct FitInput {
    origin: Pose,
    count: usize,
    segments: [Segment; MAX_SEGMENTS],
    contact: Contact,
    link_length_m: f64,
    wheel_radius_m: f64,
    wheel_rim_offset_m: f64,
    modules: usize,
    head_s_m: f64,
    length_m: [f64; MAX_MODULES],
    mode: [Mode; MAX_MODULES],
}

/// Bit for bit: 0.0 and −0.0 differ, as they may in what a fit computes from them.
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits()
}

impl LastFit {
    /// The body fitted for the last plan given, if any.
    pub fn body(&self) -> Option<&FittedBody> {
        self.input.as_ref().map(|_| &self.bodies[self.newest])
    }

    /// Whether the last body was fitted on this curve, offset and link length, and whether for
    /// this plan's body.
    fn compare(
        &self,
        curve: &Curve,
        contact: Contact,
        plan: &Plan,
        robot: &RobotParams,
    ) -> (bool, bool) {
        let Some(i) = &self.input else {
            return (false, false);
        };
        let origin = curve.origin();
        let segs = curve.segments();
        let same_curve = same(i.contact.offset_m, contact.offset_m)
            && same(i.contact.axle_radius_m, contact.axle_radius_m)
            && same(i.link_length_m, robot.link_length_m)
            && same(i.wheel_radius_m, robot.wheel_radius_m)
            && same(i.wheel_rim_offset_m, robot.wheel_rim_offset_m)
            && i.count == segs.len()
            && i.segments[..i.count].iter().zip(segs).all(|(a, b)| {
                same(a.length_m, b.length_m)
                    && same(a.kappa_p_per_m, b.kappa_p_per_m)
                    && same(a.kappa_y_per_m, b.kappa_y_per_m)
            })
            && i.origin
                .position_m
                .iter()
                .zip(origin.position_m.iter())
                .chain(
                    i.origin
                        .rotation
                        .matrix()
                        .iter()
                        .zip(origin.rotation.matrix().iter()),
                )
                .all(|(a, b)| same(*a, *b));
        let m = plan.modules;
        let same_body = i.modules == m
            && same(i.head_s_m, plan.head_s_m)
            && i.mode[..m] == plan.mode[..m]
            && i.length_m[..m]
                .iter()
                .zip(&plan.length_m[..m])
                .all(|(a, b)| same(*a, *b));
        (same_curve, same_body)
    }

    /// Notes what the newest body was fitted from (the curve's part only when it changed).
    fn keep(
        &mut self,
        curve: &Curve,
        contact: Contact,
        plan: &Plan,
        robot: &RobotParams,
        same_curve: bool,
    ) {
        let i = match (&mut self.input, same_curve) {
            (Some(i), true) => i,
            (input, _) => {
                let segs = curve.segments();
                let mut segments = [Segment::default(); MAX_SEGMENTS];
                segments[..segs.len()].copy_from_slice(segs);
                input.insert(FitInput {
                    origin: curve.origin(),
                    count: segs.len(),
                    segments,
                    contact,
                    link_length_m: robot.link_length_m,
                    wheel_radius_m: robot.wheel_radius_m,
                    wheel_rim_offset_m: robot.wheel_rim_offset_m,
                    modules: 0,
                    head_s_m: 0.0,
                    length_m: [0.0; MAX_MODULES],
                    mode: [Mode::AntiSlip; MAX_MODULES],
                })
            }
        };
        i.modules = plan.modules;
        i.head_s_m = plan.head_s_m;
        i.length_m = plan.length_m;
        i.mode = plan.mode;
    }
}

/// Wheel speeds by the rolling condition from the bodies `now` and `before`, the joint angles
/// `now`'s (see [`on_curve_targets`]).
fn rolling_targets(
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    now: &FittedBody,
    before: &FittedBody,
) -> JointTargets {
    let n = now.units;
    let mut out = JointTargets {
        units: n,
        yaw_rad: now.yaw_rad,
        pitch_rad: now.pitch_rad,
        wheel_rad_s: [0.0; MAX_UNITS],
        yaw_clamped: 0,
        pitch_clamped: 0,
        wheel_clamped: 0,
    };
    let dt = plan.dt_s;
    for a in 1..n {
        let j = (a + 1) / 2 - 1;
        let folded_middle = a % 2 == 1 && plan.mode[j] != Mode::Normal;
        let (s0, s1) = (before.axle_s_m[a], now.axle_s_m[a]);
        // (With no offset the term is 0: the look-ups are skipped, the bits the same.)
        let offset = contact.offset_m;
        let along_line = if offset == 0.0 {
            s1 - s0
        } else {
            (s1 - s0) - offset * curve.integral(s0, s1).0
        };
        // An axle beside its foot (F7) at either tick moves along neither line alone, and its
        // wheel, turned off the tangent by the heading the fit takes out over the module, rolls
        // what of that motion lies in its plane: the axle's displacement, from where the fit put
        // it at each tick (P(s) + x·e_p + Δ·e_y), along the line's tangent made perpendicular to
        // the axle. (The rest, along the axle, is a slide no wheel speed makes up.)
        let beside = before.axle_lateral_m[a] != 0.0 || now.axle_lateral_m[a] != 0.0;
        let along_line = if beside {
            let at = |body: &FittedBody, s: f64| {
                let c = curve.point_at(s);
                let lift = body.axle_lift_m[a] - contact.offset_m;
                (
                    c.position_m + c.e_y.cross(&c.e_r) * body.axle_lateral_m[a] + c.e_y * lift,
                    c.e_r,
                )
            };
            let ((q0, _), (q1, tangent)) = (at(before, s0), at(now, s1));
            let axle = now.wheel_link[a] * Vector3::y();
            let rolls = (tangent - axle * axle.dot(&tangent)).normalize();
            (q1 - q0).dot(&rolls)
        } else {
            along_line
        };
        let v = along_line / dt;
        // The link's turn about the axle: the signed angle between its directions at the two
        // ticks, about the axle (exact for a turn about the axle, its projection otherwise).
        let (x0, x1) = (
            before.wheel_link[a] * Vector3::x(),
            now.wheel_link[a] * Vector3::x(),
        );
        let axle = now.wheel_link[a] * Vector3::y();
        let link_rate = x0.cross(&x1).dot(&axle).atan2(x0.dot(&x1)) / dt;
        let sigma = if folded_middle { -1.0 } else { 1.0 };
        out.wheel_rad_s[a] = sigma * (v / robot.wheel_radius_m + plan.omega_add_rad_s) - link_rate;
    }
    clamp_to_limits(&mut out, robot);
    out
}
