//! The on-curve fit: joint angles that put every wheel axle of the modules that follow the curve
//! *on* the wheels' contact line, beside the paper's eqs. (3a–3d) (kept in [`crate::joints`] for
//! reproducing its figures).
//!
//! # Why a second fit
//! Eq. (3) sets each joint from the curvature integrated over the links beside it, so each link
//! is parallel to the curve where its middle is; its ends are not on the curve. Where the
//! curvature steps (a bend's start) a pitch joint exactly l before the bend gets angle 0 and the
//! link pair ahead runs straight for l into the bend: its wheel overhangs the contact line by
//! √(R′² + l²) − R′ (17.4 mm for R′ = 214 mm, l = 88 mm) — on a robot, a joint pressing a wheel
//! into the pipe at its stall torque. This fit instead places the wheel axles on the line and
//! reads the angles off the resulting chords.
//!
//! # The construction (all in the world frame of the curve; conventions of the crate docs)
//! The *contact line* is P(s) = c(s) − d·e_y(s): the target curve moved by the contact offset d
//! along −e_y (d = 0 when the target curve is the contact line, wall mode). The body is walked
//! from its tail end forward, one wheel axle at a time:
//!
//! * The tail end axle sits at the plan's tail arc, P(s_tail); the tail's frame is the curve frame
//!   there (the tail is braced in a straight, or follows the curve).
//! * **A step of a module that follows the curve** (normal mode), from axle A_u with the frame G
//!   of the link behind it, uses its two joints, pitch ψ_u at A_u and yaw φ_u at the yaw joint
//!   ahead: in G's coordinates the next axle is at
//!
//!   ```text
//!     v = A_{u−1} − A_u = 2l·cos(φ/2)·(cos(φ/2)·cos ψ, −sin(φ/2), cos(φ/2)·sin ψ)       (F1)
//!   ```
//!
//!   so a point P(s) is reachable exactly when (|v|/2l)² + (v_p/|v|)² = 1 (F2): one equation in s,
//!   solved by Newton's method inside a bracket (at most [`MAX_ITERATIONS`] evaluations;
//!   three or four from a chord's guess; one where the guess is the root in closed form, every
//!   step of a pitch-plane route: [`reach_arc`]). Then
//!   φ = −2·asin(v_p/|v|) and ψ = atan2(v_z, v_x) (F3). In a pitch bend this is the chord of 2l
//!   (φ = 0); in a yaw bend the link pair through each axle is tangent to the line there; at any
//!   roll both joints share the turn.
//! * **A step across a module that does not follow the curve** (anti-slip or changing length)
//!   keeps its zigzag's fold (eq. 6: ψ_middle = −2Ψ) and uses the pitch joint at its rear end
//!   and its rear inner yaw joint to put its far end axle on the line (F4: the same solve as a
//!   normal step, with the rest of the zigzag as the rigid part, see [`reach_step`]), and its
//!   front inner yaw joint to keep its middle axle across the pipe's diameter from the line,
//!   not beside it (F6, [`fold_step`]). Where the chain behind arrives straight (every
//!   pitch-plane route) both yaw joints stay 0, as eq. 6 has them, and the end joint gets
//!   ψ_c + Ψ_j, eq. 4's +Ψ on the chord's elevation. As Ψ → 0, F6 is "the middle axle on the
//!   line": the fit is continuous across the switch between the two models.
//! * **Off the pitch plane, a normal module's middle axle beside the line** (F7,
//!   [`normal_module`]). In a bend about the yaw axes a step's one joint for its axle's two
//!   conditions leaves the chain's heading unsteered: with every axle on the line the heading
//!   error the chain brings in is turned over at every axle and kept (e_k+1 = −e_k, the
//!   README's case 4: wheels turned up to 0.3 rad off the tangent, sliding sideways at 2.5× the
//!   body's speed). The wall is round, so an axle moved x along e_p (and lifted Δ toward the
//!   pipe's axis, so that its wheel's rim edge still touches: (R_e − Δ)² = R_e² − x² − 2b|x|,
//!   R_e = D_eff/2, b the rim offset) still presses it; the module's ends stay on the line and
//!   its middle axle takes the x for which the link leaving the front axle runs along the
//!   tangent. On a pitch-plane route the heading error is 0 and F7 is not evaluated.
//! * The head unit is walked like a normal step with the head tip as its "axle".
//!
//! Everything is explicit and bounded: no allocation, at most [`MAX_ITERATIONS`] evaluations per step,
//! the same inputs give bit-identical outputs.

use crate::curve::{Curve, Matrix3, Rotation, Vector3};
use crate::geometry::Contact;
use crate::robot::RobotParams;
use crate::scheduler::{Mode, Plan};
use crate::MAX_UNITS;

/// Evaluations per axle at most (Newton's method converges to 1e-12 m in three or four from a
/// chord's guess, at once from [`reach_arc`]'s exact ones on pitch-plane routes; the
/// bisection that guards it needs under 40 over its bracket).
pub const MAX_ITERATIONS: usize = 40;

/// Which fit turns the plan into joint angles. The default is the paper's until the on-curve fit
/// meets its goals on every route (with F7 its wheels stay on the wall in any bend; off the
/// pitch plane its tick budget, and its wheel speeds on straights where a module starts to
/// contract, are not met yet, and on the physics plant it is no better than the paper's in the
/// rolled cases: see the README).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Fit {
    /// The paper's eqs. (3a–3d): curvature integrated over the links (for reproducing its
    /// figures; wheels overhang the contact line in bends).
    #[default]
    Paper,
    /// Wheel axles on the contact line, angles from the chords (this module).
    OnCurve,
}

impl Fit {
    /// The name used in configs and logs (`paper`, `on-curve`).
    pub fn name(self) -> &'static str {
        match self {
            Fit::Paper => "paper",
            Fit::OnCurve => "on-curve",
        }
    }
}

/// The fitted body: joint angles and where the walk put each wheel axle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedBody {
    /// Number of units n.
    pub units: usize,
    /// Yaw joint angles φ, rad (n).
    pub yaw_rad: [f64; MAX_UNITS],
    /// Pitch joint angles ψ, rad (n − 1).
    pub pitch_rad: [f64; MAX_UNITS],
    /// Arc s on the target curve of each wheel axle's foot on the contact line, m (index n − 1:
    /// the tail end). The middle axle of a folded module: its foot on the line off the pitch
    /// plane (one Newton step from the mean of its ends' arcs, as F6 takes it), and the mean of
    /// its ends' arcs on a pitch-plane route (there the fit keeps its bits as before).
    pub axle_s_m: [f64; MAX_UNITS],
    /// Where each wheel axle sits beside its foot on the line, along the curve's e_p there, m
    /// (F7: 0 except in the normal-mode steps of a route off the pitch plane).
    pub axle_lateral_m: [f64; MAX_UNITS],
    /// How far each axle is lifted off the wall's line toward the pipe's axis there, m (F7: the
    /// round wall beside the line; 0 with the lateral offset).
    pub axle_lift_m: [f64; MAX_UNITS],
    /// Frame of the link that carries each wheel (link 2a+1, the one ahead of axle a), world.
    pub wheel_link: [Rotation; MAX_UNITS],
    /// Arc of the head tip's foot on the contact line, m.
    pub head_s_m: f64,
}

impl FittedBody {
    /// No body: no units, every angle and arc 0.
    pub const EMPTY: FittedBody = FittedBody {
        units: 0,
        yaw_rad: [0.0; MAX_UNITS],
        pitch_rad: [0.0; MAX_UNITS],
        axle_s_m: [0.0; MAX_UNITS],
        axle_lateral_m: [0.0; MAX_UNITS],
        axle_lift_m: [0.0; MAX_UNITS],
        wheel_link: [Rotation::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0,
        )); MAX_UNITS],
        head_s_m: 0.0,
    };

    /// (front, rear) arc of each of `modules` modules, for [`crate::scheduler::step_with`].
    pub fn module_ends(&self, modules: usize) -> crate::scheduler::ModuleEnds {
        let mut ends = [(0.0, 0.0); crate::MAX_MODULES];
        for (j, e) in ends.iter_mut().enumerate().take(modules) {
            *e = (self.axle_s_m[2 * j], self.axle_s_m[2 * j + 2]);
        }
        ends
    }
}

/// The contact line P(s) = c(s) − d·e_y(s) and its derivative dP/ds = (1 − d·κ_p)·e_r; moved
/// sideways along the wall by x (F7), P(s) + x·e_p(s) and (1 − d·κ_p − x·κ_y)·e_r
/// (de_p/ds = −κ_y e_r).
#[derive(Clone, Copy)]
struct ContactLine<'a> {
    curve: &'a Curve,
    offset_m: f64,
    lateral_m: f64,
    lift_m: f64,
    /// The wall as an axle beside the line meets it: the line's distance from the pipe's axis
    /// plus the wheel radius, R_e = D_eff/2, and the wheel's rim offset b, m.
    wall_m: f64,
    rim_offset_m: f64,
}

impl ContactLine<'_> {
    /// The line moved x beside itself along e_p and lifted off the wall (toward the pipe's axis,
    /// +e_y) so that the wheel's rim edge, at |x| + b from the line's plane, touches the round
    /// wall again: (R_e − Δ)² = R_e² − x² − 2b|x| (at x = 0 the rim edge is where D_eff puts it).
    fn beside(self, lateral_m: f64) -> Self {
        let (re, b) = (self.wall_m, self.rim_offset_m);
        let depth2 = (re * re - lateral_m * lateral_m - 2.0 * b * lateral_m.abs()).max(0.0);
        ContactLine {
            lateral_m,
            lift_m: re - depth2.sqrt(),
            ..self
        }
    }
}

/// A point of the contact line: P(s), dP/ds, and the curve's e_r and e_y there.
#[derive(Clone, Copy)]
struct LinePoint {
    p: Vector3<f64>,
    dp: Vector3<f64>,
    e_r: Vector3<f64>,
    e_y: Vector3<f64>,
}

impl ContactLine<'_> {
    /// P(s) and dP/ds without the whole frame (the solver's evaluation).
    fn at(&self, s: f64) -> LinePoint {
        let c = self.curve.point_at(s);
        let mut p = c.position_m - c.e_y * self.offset_m;
        let mut dp = c.e_r * (1.0 - self.offset_m * c.kappa_p_per_m);
        // (On the line itself the sideways terms are skipped: the bits as without them.)
        if self.lateral_m != 0.0 {
            p += c.e_y.cross(&c.e_r) * self.lateral_m + c.e_y * self.lift_m;
            dp -= c.e_r * (self.lateral_m * c.kappa_y_per_m - self.lift_m * c.kappa_p_per_m);
        }
        LinePoint {
            p,
            dp,
            e_r: c.e_r,
            e_y: c.e_y,
        }
    }

    /// P(s), dP/ds and the curve's frame at s.
    fn point(&self, s: f64) -> (Vector3<f64>, Vector3<f64>, Rotation) {
        let (pose, kp) = self.curve.pose_and_kappa_p_at(s);
        let r = pose.rotation;
        let p = pose.position_m - r * Vector3::z() * self.offset_m;
        (p, r * Vector3::x() * (1.0 - self.offset_m * kp), r)
    }
}

/// A frame turned at a joint, from the cosine and sine of its angle θ: g·Ry(−θ) about e_p and
/// g·Rz(−θ) about e_y (the forward walk turns by minus each joint's angle). Each column of the
/// product is a combination of two of g's (12 products, not a whole matrix product's 27):
/// Ry(−θ) = [[c, 0, −s], [0, 1, 0], [s, 0, c]], Rz(−θ) = [[c, s, 0], [−s, c, 0], [0, 0, 1]].
fn turn_pitch(g: &Rotation, c: f64, s: f64) -> Rotation {
    let m = g.matrix();
    let (x, y, z) = (m.column(0), m.column(1), m.column(2));
    Rotation::from_matrix_unchecked(Matrix3::from_columns(&[
        x * c + z * s,
        y.into_owned(),
        z * c - x * s,
    ]))
}
fn turn_yaw(g: &Rotation, c: f64, s: f64) -> Rotation {
    let m = g.matrix();
    let (x, y, z) = (m.column(0), m.column(1), m.column(2));
    Rotation::from_matrix_unchecked(Matrix3::from_columns(&[
        x * c - y * s,
        x * s + y * c,
        z.into_owned(),
    ]))
}

/// atan2(sin, cos), without the call where the turn is exactly none (sin = ±0, cos > 0: every
/// yaw joint of a curve in one plane whose e_p is a world axis, where the walk's lateral
/// components are exact zeros) — the same bits, ±0 as atan2 gives them.
fn angle(sin: f64, cos: f64) -> f64 {
    if sin == 0.0 && cos > 0.0 {
        sin
    } else {
        sin.atan2(cos)
    }
}

/// An angle's cosine and sine, with the angle.
#[derive(Clone, Copy)]
struct Turn {
    rad: f64,
    cos: f64,
    sin: f64,
}

/// Solves h(s) = 0 for s in [lo, hi], where h(lo) < 0 < h(hi), from `guess`, by Newton's
/// method kept inside the bracket (a step that would leave it bisects instead; an exact root
/// ends it at once); `eval` gives
/// (h, h', what else it computed at s). At most [`MAX_ITERATIONS`] evaluations; ends when the
/// step or the bracket is below 1e-12 m, returning the last point evaluated and its extras.
fn solve<T: Copy>(
    guess: f64,
    mut lo: f64,
    mut hi: f64,
    mut eval: impl FnMut(f64) -> (f64, f64, T),
) -> (f64, T) {
    let mut s = guess;
    let (mut h, mut dh, mut at) = eval(s);
    for _ in 1..MAX_ITERATIONS {
        if h == 0.0 {
            break;
        }
        if h < 0.0 {
            lo = s;
        } else {
            hi = s;
        }
        let newton = s - h / dh;
        let next = if newton >= lo && newton <= hi && newton.is_finite() {
            newton
        } else {
            0.5 * (lo + hi)
        };
        if (next - s).abs() < 1e-12 || hi - lo < 1e-12 {
            break;
        }
        s = next;
        (h, dh, at) = eval(s);
    }
    (s, at)
}

/// One step of the walk: the arc of the far axle's foot, the pitch turn ψ at the near axle and
/// the yaw turn φ at the yaw joint ahead of it.
struct Step {
    s: f64,
    psi: Turn,
    phi: Turn,
}

/// (F2) generalised: the arc s ahead of `from_s` whose contact point T = P(s) the chain reaches
/// from axle `a` (frame `g` of the link behind it) through the pitch joint at `a` (ψ), one link
/// l, the yaw joint (φ), and then the rigid rest `w` (in the frame after the yaw joint): in g's
/// coordinates T − a = Ry(−ψ)·q(φ) with q(φ) = l·x̂ + Rz(−φ)·w. Rotating about e_p keeps the
/// e_p component and the length, so with u = gᵀ(T − a):
///
/// ```text
///   cos φ = (|u|² − l² − |w|²) / (2 l w_x),   sin φ = −u_p / w_x                       (F5)
/// ```
///
/// and T is reachable when cos² φ + sin² φ = 1, solved in the division-free form
/// H(s) = (|u|² − l² − |w|²)² + (2 l u_p)² − (2 l w_x)² = 0, bracketed between half and twice
/// `chord` (the reach at φ = 0) of arc ahead, guessed at `chord` (the root on a straight; the
/// chain folded back on itself is a second root below it, which the guess keeps away from). Then
/// ψ is the angle from q to u about e_p. For a module that follows the curve w = l·x̂ (this is
/// F1–F3); for a folded one w is the rest of its zigzag, so its rear yaw joint takes up a
/// sideways error of the chain behind it and its far end lands on the line too (F4).
///
/// `guess`: where to start the solve instead (the root of a neighbouring chain a refinement
/// of F6 has just solved: its Newton steps then start next to their root); `angles`: whether
/// to compute ψ and φ themselves (an F6 search needs only their cosines and sines until it has
/// its root, [`Step::with_angles`]).
#[allow(clippy::too_many_arguments)]
fn reach_step(
    line: ContactLine,
    a: &Vector3<f64>,
    g: &Rotation,
    from_s: f64,
    l: f64,
    w: &Vector3<f64>,
    chord: f64,
    guess: Option<f64>,
    angles: bool,
) -> Step {
    let gt = g.inverse();
    let (c0, w_xy2) = (l * l + w.norm_squared(), w.x * w.x + w.y * w.y);
    let four_l2 = 4.0 * l * l;
    let eval = |s: f64| {
        let LinePoint { p, dp, .. } = line.at(s);
        let u = gt * (p - a);
        let du = gt * dp;
        let e = u.norm_squared() - c0;
        let h = e * e + four_l2 * (u.y * u.y - w_xy2);
        let dh = 4.0 * e * u.dot(&du) + 2.0 * four_l2 * u.y * du.y;
        (h, dh, u)
    };
    let (lo, hi) = (from_s + 0.5 * chord, from_s + 2.0 * chord);
    let cold = || from_s + reach_arc(line, from_s, chord);
    let (mut s, mut u) = solve(guess.unwrap_or_else(cold), lo, hi, eval);
    // A refinement's start is the root of a chain within a fraction of a radian of this one:
    // its root is millimetres away. One further than a tenth of the chord is another branch
    // (the chain folded back on itself, F2's other root), and the solve is done again from the
    // chord's guess, as without a start.
    if guess.is_some_and(|g| (s - g).abs() > 0.1 * chord) {
        (s, u) = solve(cold(), lo, hi, eval);
    }
    // Rz(−φ) turns (w_x, w_y) onto (A, u_p), A = (|u|² − l² − |w|²)/2l: φ is the angle from
    // (A, u_p) back to (w_x, w_y) (with w_y = 0: cos φ = A/w_x, sin φ = −u_p/w_x, F5).
    let a_x = (u.norm_squared() - c0) / (2.0 * l);
    let (cos, sin) = (a_x * w.x + u.y * w.y, a_x * w.y - u.y * w.x);
    let r = (cos * cos + sin * sin).sqrt();
    let phi = Turn {
        rad: if angles { angle(sin, cos) } else { f64::NAN },
        cos: cos / r,
        sin: sin / r,
    };
    // ψ: the angle from q to u about e_p, from the two directions' dot and cross products in
    // the x–z plane (one atan2).
    let (qx, qz) = (l + w.x * phi.cos + w.y * phi.sin, w.z);
    let (cos, sin) = (u.x * qx + u.z * qz, u.z * qx - u.x * qz);
    let r = (cos * cos + sin * sin).sqrt();
    let psi = Turn {
        rad: if angles { sin.atan2(cos) } else { f64::NAN },
        cos: cos / r,
        sin: sin / r,
    };
    Step { s, psi, phi }
}

impl Step {
    /// The step with ψ and φ from their cosines and sines (one of [`reach_step`] without its
    /// angles).
    fn with_angles(mut self) -> Step {
        self.psi.rad = self.psi.sin.atan2(self.psi.cos);
        self.phi.rad = angle(self.phi.sin, self.phi.cos);
        self
    }
}

/// Secant steps at most for a normal module's middle axle beside the line (F7; three or four
/// bring the heading error under [`LATERAL_TOLERANCE_RAD`]).
pub const MAX_LATERAL_ITERATIONS: usize = 6;

/// How far off the tangent F7 may hand the chain on, rad: the next axle then lands l·1e-6 = 88
/// nm from where the exact root puts it (1e-9 took a tenth to a sixth more reach solves over
/// cases 3 and 4, and no traverse figure moved).
pub const LATERAL_TOLERANCE_RAD: f64 = 1e-6;

/// The farthest a middle axle moves beside the line (F7), m: a third of a link (the wheel
/// then still presses the wall within (l/3)²/2R of its depth).
fn max_lateral_m(l: f64) -> f64 {
    l / 3.0
}

/// The heading error at a foot: the angle about e_y from the line's tangent e_r(s) to the
/// direction `h` of the link that leaves the axle there (positive toward e_p = e_y × e_r).
fn heading_error(line: ContactLine, h: &Vector3<f64>, s: f64) -> f64 {
    let foot = line.at(s);
    h.dot(&foot.e_y.cross(&foot.e_r)).atan2(h.dot(&foot.e_r))
}

/// Axle and link frame after a step from axle `a` with the link behind it `g` (the two links
/// of the step, turned by its ψ and φ), and the frame of the link ahead of `a`.
fn advance(
    a: &Vector3<f64>,
    g: &Rotation,
    step: &Step,
    l: f64,
) -> (Vector3<f64>, Rotation, Rotation) {
    let ahead = turn_pitch(g, step.psi.cos, step.psi.sin);
    let next = turn_yaw(&ahead, step.phi.cos, step.phi.sin);
    (
        a + (ahead * Vector3::x() + next * Vector3::x()) * l,
        next,
        ahead,
    )
}

/// The two steps of a module that follows the curve (F1–F3), and off the pitch plane its
/// middle axle moved sideways along the wall so that the module hands the chain on along the
/// tangent (F7). Returns the steps and the middle axle's offset x along e_p.
///
/// In a bend about the yaw axes a step has one joint for its axle's two conditions on the
/// line, so the heading error the chain brings in is turned over at every axle and kept (the
/// README's case 4: `in_a_yaw_bend_the_on_curve_fit_turns_its_heading_error_over_at_every_axle`
/// on the paper-plane walk). The wall is round: an axle beside its foot, along e_p, still
/// presses it (its wheel lifts by at most x²/2R, R the bore's radius). So the module's front
/// axle stays on the line (the next module, braced or not, starts there) and its middle axle is
/// put x beside it, x the root of e_front(x) = 0, the heading error of the link leaving the
/// front axle ([`heading_error`]). Linearised (e the error entering at the rear axle, each step
/// x′ = x + l·e + l·u, e′ = u for the heading u it gives the next pair) e_front = e − 2x/l, so
/// Newton's method starts at x = l·e_front(0)/2 and takes [`MAX_LATERAL_ITERATIONS`] steps at
/// most, each two reach solves started at the last ones' roots; |x| ≤ l/3. On a pitch-plane
/// route the heading error is 0 and nothing of this is evaluated.
fn normal_module(
    line: ContactLine,
    a: &Vector3<f64>,
    g: &Rotation,
    from_s: f64,
    l: f64,
    planar: bool,
) -> ([Step; 2], f64) {
    let w = Vector3::x() * l;
    let pair = |line_mid: ContactLine, guess: Option<(f64, f64)>| {
        let first = reach_step(
            line_mid,
            a,
            g,
            from_s,
            l,
            &w,
            2.0 * l,
            guess.map(|g| g.0),
            true,
        );
        let (a1, g1, _) = advance(a, g, &first, l);
        let second = reach_step(
            line,
            &a1,
            &g1,
            first.s,
            l,
            &w,
            2.0 * l,
            guess.map(|g| g.1),
            true,
        );
        let (_, g2, _) = advance(&a1, &g1, &second, l);
        let e = heading_error(line, &(g2 * Vector3::x()), second.s);
        ([first, second], e)
    };
    let (mut steps, mut e) = pair(line, None);
    if planar || e.abs() < 1e-12 {
        return (steps, 0.0);
    }
    // The secant method from (0, e_front(0)), its first step the linearised one (slope −2/l);
    // the best point kept.
    let limit = max_lateral_m(l);
    let (mut x_prev, mut e_prev) = (0.0, e);
    let mut x = (0.5 * l * e).clamp(-limit, limit);
    let mut lateral = 0.0;
    for _ in 0..MAX_LATERAL_ITERATIONS {
        let (next, e_next) = pair(line.beside(x), Some((steps[0].s, steps[1].s)));
        if e_next.abs() < e.abs() {
            (steps, e, lateral) = (next, e_next, x);
        }
        if e.abs() < LATERAL_TOLERANCE_RAD || e_next == e_prev {
            break;
        }
        let secant = x - e_next * (x - x_prev) / (e_next - e_prev);
        (x_prev, e_prev) = (x, e_next);
        x = secant.clamp(-limit, limit);
        if x == x_prev {
            break; // at the clamp
        }
    }
    (steps, lateral)
}

/// The solve's guess for a reach of `chord` = c from `from_s` (the arc ahead, m), on pieces of
/// pitch curvature alone (κ_y = 0; elsewhere the guess is c and Newton's method does the rest).
/// The contact line on a piece of κ is a circle of curvature κ' = κ / (1 − d·κ) whose arc is
/// (1 − d·κ) times the curve's:
///
/// * within one piece, a chord c spans the line's arc 2·asin(κ'c/2)/κ', the curve's
///   2·asin(κ'c/2)/κ — the root itself when the axle is on that piece and the chain arrives
///   in the bend's plane (c at κ = 0: a straight's root);
/// * from a straight into a bend δ ahead (on the line), the far axle lands at the angle θ = κ't
///   round the bend with δ² + 2δ·sin θ/κ' + 2(1 − cos θ)/κ'² = c², i.e. A sin θ − cos θ = B − 1
///   (A = δκ', B = κ'²(c² − δ²)/2): θ = atan2(1, A) + asin((B − 1)/√(A² + 1));
/// * out of a bend δ before its end, t along the straight with t² + 2t·S + C = c²
///   (S = sin(κ'δ)/κ', C = 2(1 − cos κ'δ)/κ'²): t = √(S² − C + c²) − S.
///
/// These are the roots where the chain arrives in the bend's plane (F2 is then |T − A| = c, the
/// frame behind the axle does not enter it), so the solve ends at its first evaluation there.
/// A step across more pieces, or from one bend into another, is guessed at c.
fn reach_arc(line: ContactLine, from_s: f64, chord: f64) -> f64 {
    let curve = line.curve;
    let d = line.offset_m;
    let (Some(k0), Some(k1)) = (curve.locate(from_s), curve.locate(from_s + chord)) else {
        return chord;
    };
    let segs = curve.segments();
    let (p0, p1) = (&segs[k0], &segs[k1]);
    if p0.kappa_y_per_m != 0.0 || p1.kappa_y_per_m != 0.0 {
        return chord;
    }
    let (c0, c1) = (p0.kappa_p_per_m, p1.kappa_p_per_m);
    if k0 == k1 {
        let x = 0.5 * chord * c0 / (1.0 - d * c0);
        return if c0 == 0.0 || x.abs() >= 1.0 {
            chord
        } else {
            2.0 * x.asin() / c0
        };
    }
    if k1 != k0 + 1 || (c0 != 0.0 && c1 != 0.0) {
        return chord;
    }
    let boundary = curve.segment_start_m(k1);
    if c0 == 0.0 {
        // Straight into the bend: δ on the straight, θ round the bend's line.
        let delta = boundary - from_s;
        let k = (c1 / (1.0 - d * c1)).abs();
        let (a, b) = (delta * k, 0.5 * k * k * (chord * chord - delta * delta));
        let x = (b - 1.0) / (a * a + 1.0).sqrt();
        if x.abs() >= 1.0 {
            return chord;
        }
        let theta = 1f64.atan2(a) + x.asin();
        delta + theta / k / (1.0 - d * c1)
    } else {
        // Out of the bend: δ on the bend's line, t on the straight.
        let k = (c0 / (1.0 - d * c0)).abs();
        let delta = (boundary - from_s) * (1.0 - d * c0);
        let (sin, cos) = (k * delta).sin_cos();
        let (s_, c_) = (sin / k, 2.0 * (1.0 - cos) / (k * k));
        let root = s_ * s_ - c_ + chord * chord;
        if root < 0.0 {
            return chord;
        }
        (boundary - from_s) + root.sqrt() - s_
    }
}

/// Evaluations of the front yaw joint's search at most ([`fold_step`]): the one at 0, the scan,
/// and the refinement of at most every bracket of the scan; it ends at its first where the chain
/// arrives without a sideways turn (every pitch-plane route).
pub const MAX_FRONT_YAW_ITERATIONS: usize =
    1 + FRONT_YAW_GRID + (FRONT_YAW_GRID - 1) * FRONT_YAW_REFINE;

/// The folded module a [`fold_step`] crosses.
#[derive(Clone, Copy)]
struct Fold {
    /// cos 2Ψ and sin 2Ψ of its fold (eq. 5).
    cos2: f64,
    sin2: f64,
    /// Its length L_j, the reach at φ = 0 (the solve's guess), m.
    chord_m: f64,
    /// The curve lies in one plane (F6 holds at φ_f = 0).
    planar: bool,
}

/// A step across a folded module (F4, F6): its parts' frames and where its far end lands.
struct FoldStep {
    step: Step,
    front_yaw: Turn,
    /// The links ahead of the rear axle, ahead of the middle axle and ahead of the far axle's
    /// yaw joint (the one ending at the far axle), world.
    second_half: Rotation,
    middle_link: Rotation,
    front_link: Rotation,
    far_axle: Vector3<f64>,
    /// Arc of the middle axle's foot on the line (off the pitch plane: where F6 measures its
    /// sideways offset; in it, the mean of the ends' arcs).
    middle_s: f64,
}

/// The step across a folded module from axle `a` (frame `g` behind it): the zigzag of eq. 6 in
/// its pitch plane (middle joint −2Ψ, [`Fold`]), its far end on the line by
/// the rear pitch and yaw joints ([`reach_step`]), and its *front* yaw joint φ_f turning the
/// zigzag about its chord until the middle axle M has no sideways (e_p) offset from the line:
///
/// ```text
///   (Rᵀ(s_M) · (M − P(s_M))) · e_p = 0,   s_M the foot of M on the line                  (F6)
/// ```
///
/// so the middle wheel presses the opposite wall across the pipe's diameter. Eq. 6 keeps
/// φ_f = 0; that is where the chain behind arrives without a sideways turn (every pitch-plane
/// route), and this search ends at its first evaluation. Where a yaw bend behind has turned the
/// chain, φ_f = 0 would put the middle wheel beside the diameter; and as Ψ → 0 (a module
/// starting to contract, or ending its extension) F6 becomes "the middle axle on the line",
/// which is what a module that follows the curve does: the fit is continuous across the mode
/// switch. φ_f's roots are bracketed on a grid over ±1.6 rad, scanned outward from 0 until no
/// root further out could turn less, and refined by regula falsi, and the one whose yaw joints
/// turn least is taken, at most [`MAX_FRONT_YAW_ITERATIONS`] evaluations; the foot s_M is one
/// Newton step from the mean of the ends' arcs.
fn fold_step(
    line: ContactLine,
    a: &Vector3<f64>,
    g: &Rotation,
    from_s: f64,
    l: f64,
    fold: Fold,
) -> FoldStep {
    let Fold {
        cos2,
        sin2,
        chord_m: chord,
        planar,
    } = fold;
    let eval = |phi_f: f64, guess: Option<f64>, angles: bool| {
        let (cf, sf) = (phi_f.cos(), phi_f.sin());
        // After the rear yaw joint: one link, the middle pitch joint (−2Ψ), one link, the front
        // yaw joint, one link: w = l·x̂ + l·Ry(2Ψ)·(x̂ + Rz(−φ_f)·x̂).
        let (bx, by) = (1.0 + cf, -sf);
        let w = Vector3::new(l + l * bx * cos2, l * by, -l * bx * sin2);
        let step = reach_step(line, a, g, from_s, l, &w, chord, guess, angles);
        let second_half = turn_pitch(g, step.psi.cos, step.psi.sin);
        let after_yaw = turn_yaw(&second_half, step.phi.cos, step.phi.sin);
        let middle_link = turn_pitch(&after_yaw, cos2, -sin2);
        let front_link = turn_yaw(&middle_link, cf, sf);
        let middle = a + (second_half * Vector3::x() + after_yaw * Vector3::x()) * l;
        let far_axle = middle + (middle_link * Vector3::x() + front_link * Vector3::x()) * l;
        let s_mean = 0.5 * (from_s + step.s);
        let (sideways, middle_s) = if planar {
            (0.0, s_mean)
        } else {
            let LinePoint { p, dp, .. } = line.at(s_mean);
            let s_foot = s_mean + (middle - p).dot(&dp) / dp.norm_squared();
            // The e_p component of M − P(s_foot) (e_p = e_y × e_r).
            let foot = line.at(s_foot);
            ((middle - foot.p).dot(&foot.e_y.cross(&foot.e_r)), s_foot)
        };
        let fs = FoldStep {
            step,
            front_yaw: Turn {
                rad: phi_f,
                cos: cf,
                sin: sf,
            },
            second_half,
            middle_link,
            front_link,
            far_axle,
            middle_s,
        };
        (sideways, fs)
    };
    let done = |mut fs: FoldStep| {
        if fs.step.phi.rad.is_nan() {
            fs.step = fs.step.with_angles();
        }
        fs
    };
    // (In the pitch plane this is the step, its angles as every other step's.)
    let (f0, at_zero) = eval(0.0, None, planar);
    if f0.abs() < 1e-12 {
        return done(at_zero);
    }
    // Where the chain behind arrives turned (a yaw bend) F6 can have several roots, and the one
    // nearest φ_f = 0 is not always the body's: in case 4 a pair of roots born near 0 turned the
    // rear yaw joint from −0.44 to −2.6 rad in one tick. So every sign change on a grid of
    // FRONT_YAW_GRID points over ±FRONT_YAW_SCAN_RAD is refined (regula falsi, Illinois rule)
    // and the root whose two yaw joints turn least (the larger of |φ_f|, |φ_rear|) is taken; with
    // no sign change, the least |F6| seen.
    let deflection = |fs: &FoldStep| {
        let phi = &fs.step.phi;
        fs.front_yaw.rad.abs().max(angle(phi.sin, phi.cos).abs())
    };
    let (mut best, mut best_err) = (at_zero, f0.abs());
    let mut root: Option<(f64, FoldStep)> = None;
    let mut evaluations = 1;
    let step = 2.0 * FRONT_YAW_SCAN_RAD / (FRONT_YAW_GRID - 1) as f64;
    // The grid is scanned outward from φ_f = 0, both ways in turn, and a side stops once its
    // inner point lies further out than the best root's deflection: a root beyond has a larger
    // |φ_f|, so it cannot be the one taken (the same root as a whole scan's, in fewer
    // evaluations). (Starting each point's reach solve at its neighbour's root was tried and
    // is not done: from there Newton's method can take F2's other root, the chain folded back,
    // and case 4's traverse then clamped its wheels at the tick the scan was made for. Inside
    // a bracket, where the points are a fraction of the grid's step apart, each refinement's
    // solve starts at the root of the point before it: case 4's p99 35 → 22 µs, the same roots
    // over every traverse.)
    let half = (FRONT_YAW_GRID - 1) / 2;
    // Per side: the last point (φ_f, F6) and whether the side is done.
    let mut sides: [(f64, f64, bool); 2] = [(0.0, f0, false); 2];
    for k in 1..=half {
        for (side, sign) in [1.0, -1.0].into_iter().enumerate() {
            let (x_prev, f_prev, done) = sides[side];
            if done || root.as_ref().is_some_and(|(d, _)| x_prev.abs() > *d) {
                sides[side].2 = true;
                continue;
            }
            let x = sign * step * k as f64;
            let (f, fs) = eval(x, None, false);
            let mut near_s = fs.step.s;
            evaluations += 1;
            if f.abs() < best_err {
                (best, best_err) = (fs, f.abs());
            }
            sides[side] = (x, f, false);
            if !(f.is_finite() && f_prev.is_finite() && f.signum() != f_prev.signum()) {
                continue;
            }
            // Refine the bracket between the two points.
            let (mut lo, mut f_lo, mut hi, mut f_hi) = (x_prev, f_prev, x, f);
            let mut found: Option<(f64, FoldStep)> = None;
            let mut last = 0;
            for _ in 0..FRONT_YAW_REFINE {
                let xm = (lo * f_hi - hi * f_lo) / (f_hi - f_lo);
                if !xm.is_finite() {
                    break;
                }
                // The reach solve starts at the root of the point before it in this bracket
                // (within 0.2 rad of φ_f: its Newton steps start next to their root, on its
                // branch).
                let (fm, fsm) = eval(xm, Some(near_s), false);
                near_s = fsm.step.s;
                evaluations += 1;
                let err = fm.abs();
                if found.as_ref().is_none_or(|(e, _)| err < *e) {
                    found = Some((err, fsm));
                }
                if err < 1e-12 {
                    break;
                }
                // Illinois rule: the end kept twice in a row has its value halved.
                if fm.signum() == f_lo.signum() {
                    (lo, f_lo) = (xm, fm);
                    if last == -1 {
                        f_hi *= 0.5;
                    }
                    last = -1;
                } else {
                    (hi, f_hi) = (xm, fm);
                    if last == 1 {
                        f_lo *= 0.5;
                    }
                    last = 1;
                }
            }
            if let Some((_, fs)) = found {
                if root.as_ref().is_none_or(|(d, _)| deflection(&fs) < *d) {
                    root = Some((deflection(&fs), fs));
                }
            }
        }
    }
    debug_assert!(evaluations <= MAX_FRONT_YAW_ITERATIONS);
    done(match root {
        Some((_, fs)) => fs,
        None => best,
    })
}

/// Half-width of the front yaw joint's scan for F6's roots, rad (the MX-64's ±150° travel is
/// wider, but a folded module's front yaw beyond ±1.6 rad folds the zigzag back on itself).
const FRONT_YAW_SCAN_RAD: f64 = 1.6;

/// Points of the scan (a step of 0.2 rad: F6's roots of one branch lie further apart).
const FRONT_YAW_GRID: usize = 17;

/// Regula falsi steps per bracket at most (to 1e-12 in 5–8).
const FRONT_YAW_REFINE: usize = 12;

/// The on-curve fit of `plan` on `curve`, the wheels meeting the pipe as `contact` says (see the
/// module docs).
pub fn fit_on_curve(
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
) -> FittedBody {
    let mut out = FittedBody::EMPTY;
    fit_on_curve_into(curve, contact, plan, robot, &mut out);
    out
}

/// [`fit_on_curve`] into `out` (all of it is written: what it held before makes no difference).
pub fn fit_on_curve_into(
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    out: &mut FittedBody,
) {
    let l = robot.link_length_m;
    let m = plan.modules;
    let n = 2 * m + 1;
    let line = ContactLine {
        curve,
        offset_m: contact.offset_m,
        lateral_m: 0.0,
        lift_m: 0.0,
        wall_m: contact.axle_radius_m + robot.wheel_radius_m,
        rim_offset_m: robot.wheel_rim_offset_m,
    };
    // The walk writes every entry below n; those beyond keep EMPTY's values (not a whole
    // EMPTY written first: a copy of 1.6 kB a fit).
    out.units = n;
    out.yaw_rad[n..].fill(0.0);
    out.pitch_rad[n - 1..].fill(0.0);
    out.axle_s_m[n..].fill(0.0);
    out.axle_lateral_m.fill(0.0);
    out.axle_lift_m.fill(0.0);
    out.wheel_link[n..].fill(FittedBody::EMPTY.wheel_link[0]);
    // On a curve in one plane the walk stays in it (every turn is about the one e_p): the middle
    // axles of folded modules are across the diameter with φ_f = 0, F6 needs no evaluating.
    let planar = curve.is_pitch_planar();
    // The tail end: at the plan's tail arc, in the curve frame there.
    let mut s = plan.tail_s_m(l);
    let (mut a, _, mut g) = line.point(s);
    out.axle_s_m[n - 1] = s;
    // Modules from the tail forward: module j spans axles 2j+2 (rear) → 2j (front).
    for j in (0..m).rev() {
        let rear = 2 * j + 2;
        let has_joint = rear < n - 1; // the tail end axle has no pitch joint
        if plan.mode[j] == Mode::Normal {
            let (steps, lateral) = normal_module(line, &a, &g, s, l, planar);
            out.axle_lateral_m[rear - 1] = lateral;
            out.axle_lift_m[rear - 1] = line.beside(lateral).lift_m;
            for (u, step) in [rear, rear - 1].into_iter().zip(steps) {
                if u < n - 1 {
                    out.pitch_rad[u] = step.psi.rad;
                }
                out.yaw_rad[u] = step.phi.rad;
                let ahead_of_axle = turn_pitch(&g, step.psi.cos, step.psi.sin);
                out.wheel_link[u] = ahead_of_axle;
                g = turn_yaw(&ahead_of_axle, step.phi.cos, step.phi.sin);
                // The chain's own position (on the line to the solver's tolerance).
                a += (ahead_of_axle * Vector3::x() + g * Vector3::x()) * l;
                s = step.s;
                out.axle_s_m[u - 1] = s;
            }
        } else {
            // Ψ of eq. 5: cos Ψ = L/4l.
            let fold_cos = (plan.length_m[j] / (4.0 * l)).clamp(-1.0, 1.0);
            let fold = Turn {
                rad: fold_cos.acos(),
                cos: fold_cos,
                sin: (1.0 - fold_cos * fold_cos).sqrt(),
            };
            let (cos2, sin2) = (
                fold.cos * fold.cos - fold.sin * fold.sin,
                2.0 * fold.sin * fold.cos,
            );
            let folded = Fold {
                cos2,
                sin2,
                chord_m: plan.length_m[j],
                planar,
            };
            let fs = fold_step(line, &a, &g, s, l, folded);
            if has_joint {
                out.pitch_rad[rear] = fs.step.psi.rad;
            }
            out.yaw_rad[rear] = fs.step.phi.rad;
            out.pitch_rad[rear - 1] = -2.0 * fold.rad;
            out.yaw_rad[rear - 1] = fs.front_yaw.rad;
            out.wheel_link[rear] = fs.second_half;
            out.wheel_link[rear - 1] = fs.middle_link;
            out.axle_s_m[rear - 1] = fs.middle_s;
            a = fs.far_axle;
            g = fs.front_link;
            s = fs.step.s;
            out.axle_s_m[rear - 2] = s;
        }
    }
    // The head unit: the tip on the line through pitch joint 1 and yaw joint 1.
    let step = reach_step(line, &a, &g, s, l, &(Vector3::x() * l), 2.0 * l, None, true);
    out.pitch_rad[0] = step.psi.rad;
    out.yaw_rad[0] = step.phi.rad;
    out.wheel_link[0] = turn_pitch(&g, step.psi.cos, step.psi.sin);
    out.head_s_m = step.s;
}

/// What the scheduler needs to know of the fit: the curve it walks and where the wheels meet the
/// pipe.
#[derive(Debug, Clone, Copy)]
pub struct FitOn<'a> {
    /// The fit.
    pub fit: Fit,
    /// The target curve.
    pub curve: &'a Curve,
    /// Where the wheels meet the pipe.
    pub contact: Contact,
}

/// One scheduler tick ([`crate::scheduler::step_with`]) for a stack that computes by `on.fit`:
/// with the on-curve fit, the modules' ends where its walk puts them decide contractions.
pub fn scheduler_step(
    on: FitOn,
    robot: &RobotParams,
    plan: &Plan,
    op: &crate::scheduler::Operator,
    regions: &crate::route::Regions,
    params: &crate::scheduler::SchedulerParams,
) -> Plan {
    let ends = match on.fit {
        Fit::Paper => None,
        Fit::OnCurve => {
            Some(fit_on_curve(on.curve, on.contact, plan, robot).module_ends(plan.modules))
        }
    };
    crate::scheduler::step_with(plan, op, regions, params, ends.as_ref())
}
