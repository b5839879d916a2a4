//! Where the body really is on the curve, and the loop that makes it keep up with the plan: the
//! closed loop the paper left as future work (its Section 8: "a method in which the operator
//! does not need to adjust the input velocity"). The paper's control is feed-forward: the wheels
//! turn at ṡ/r + ω_add and slip (its timing belts) leaves the body behind s_h, which its operator
//! made up with ω_add by hand (Fig. 18). Here the robot measures its own lag and supplies ω_add.
//!
//! # The estimate
//! The *lag* is Δ = s_h,plan − s_h,body, m: positive when the body is behind its plan. Two
//! sources, in order of trust:
//!
//! * **Posture** ([`posture_lag`]). Inside a bend the shape of the body is a signature of where
//!   it is: the joints the pipe bends follow the curve at the body's own arcs, not the plan's.
//!   The present angles of the joints of normal-mode modules ([`signature_joints`]: a braced
//!   module's angles are the pipe's, pressed) are fitted against the angles the fit gives with
//!   the plan's head shifted back by Δ (the plan those angles were commanded from: same modes
//!   and lengths):
//!
//!   ```text
//!     Δ̂ = argmin_Δ Σ_joints (q_measured − q(s_h − Δ))²,   Δ ∈ [−LAG_RANGE_M, LAG_RANGE_M]
//!   ```
//!
//!   by a grid of `GRID_POINTS` then a golden-section search on the best cell (bounded work,
//!   bit-identical for identical inputs). Its standard deviation is the least-squares one,
//!   σ_Δ = σ_r / √(Σ (∂q/∂Δ)²), σ_r the RMS residual (never under the quantisation's σ_q =
//!   resolution / √12): where the curve is straight under every joint ∂q/∂Δ = 0, σ_Δ = ∞ and the
//!   posture says nothing (honestly: no signature). A fit is not used either when the grid has
//!   other lags more than a cell away whose cost is within [`AMBIGUITY_STEPS2`] σ_r² of the best
//!   (a flat stretch), nor when its residual exceeds [`MAX_RESIDUAL_RAD`] (the body is stuck or
//!   the model does not describe it). On the kinematic plant the joints take the pipe's posture
//!   exactly (σ_r = σ_q, σ_Δ ~0.2 mm). Real joints are stiff servos: the body keeps most of its
//!   commanded shape and the pipe presses it part of the way to its own, so on the physics plant
//!   the fit finds Δ with ~7–12 mm scatter (σ_r 0.04–0.15 rad); a fit with the joints' share of
//!   the pipe's posture free as well was worse (28 mm: for small Δ that share and Δ are one
//!   product), so the model stays the conforming one and the scatter is σ_Δ's.
//! * **Odometry and the filter** ([`Estimator`]). Between fixes the lag is carried on by the
//!   plan's head motion minus what the braced modules' rear-end wheels rolled (r Δθ plus the
//!   length changes of the modules ahead). Encoders before a slipping belt count the motor, not
//!   the wheel, so odometry alone cannot see belt slip: a Kalman filter on (Δ, ŝ) carries the lag
//!   by the plan's motion minus (1 − ŝ) of the odometry and corrects both with each posture fix
//!   (its variance inflated by [`FIX_CORRELATION`]: successive fixes share their errors), so the
//!   slip ratio is learned in the bends and carried through the straights. The lag's σ grows
//!   there with the slip ratio's own σ times the distance (and [`ODOMETRY_NOISE_M_PER_SQRT_M`]);
//!   past [`MAX_SIGMA_M`] the estimate is lost.
//!
//! # The loop ([`PositionLoop`])
//! The learned slip ratio feeds forward what the belts will lose at the head speed ṡ_h the plan
//! moves at, and a PI controller on the lag takes the rest, in speed:
//! v = ŝ/(1 − ŝ) ṡ_h + k_p Δ + k_i ∫Δ dt, ω_auto = v / r, clamped to
//! ±`max_omega_add_rad_s` (integration stops while clamped: no wind-up). Both terms act on a
//! posture fix and on the lag odometry carries (the integral holds the belts' slip rate; the
//! carried lag is corrected by the slip ratio learned in the bends); with no estimate the loop is
//! off (ω_auto = 0, the reason reported) and its integral waits. A lag beyond `hold_lag_m` holds s_h
//! (the plan waits, the wheels still roll ω_add) until it is back under `resume_lag_m`. The
//! operator's own ω_add is added on top by the caller.
//!
//! Everything here is a pure function of its inputs (the loop's state is explicit): the planner
//! runs it, replay re-runs it from the logged servo state, and the kinematics hot path never sees
//! it.

use crate::curve::Curve;
use crate::fit::Fit;
use crate::geometry::Contact;
use crate::joints::targets;
use crate::robot::RobotParams;
use crate::scheduler::{Mode, Plan};
use crate::{MAX_MODULES, MAX_UNITS};

/// The lags the posture search considers, ±m.
pub const LAG_RANGE_M: f64 = 0.2;
/// Points of the posture search's grid over ±[`LAG_RANGE_M`] (5 mm apart).
pub const GRID_POINTS: usize = 81;
/// Golden-section steps on the best grid cell (its 10 mm shrink to 10 mm × 0.618²⁸ ≈ 1.4 nm).
pub const GOLDEN_ITERATIONS: usize = 28;
/// A posture fix with σ above this, m, is not used (the curve under the joints is too straight
/// to say where the body is).
pub const MAX_POSTURE_SIGMA_M: f64 = 0.02;
/// A posture fix whose RMS residual exceeds this, rad, is not used: the joints are not where any
/// shift of the plan puts them (a body stuck, or forces the fit does not describe). On the
/// physics plant residuals of a good fix are 0.04–0.15 rad (joints pressed off their goals by
/// the pipe; its 95th percentile 0.19 rad in case 1), on the kinematic plant the quantisation's.
pub const MAX_RESIDUAL_RAD: f64 = 0.2;
/// Grid lags whose cost is within this many σ_r² of the best are indistinguishable from it (a
/// shift that moves one joint by 3σ_r is seen).
pub const AMBIGUITY_STEPS2: f64 = 9.0;
/// Consecutive posture fixes are not independent (the same joints, a few millimetres further
/// along the same bend, with the same forces on them): each is weighted as this many fixes'
/// worth of one, its variance multiplied by it (about the fixes of 5 mm of travel at 0.05 m/s).
pub const FIX_CORRELATION: f64 = 10.0;

/// Random walk of odometry against the body, m per √m rolled (wheel radius, the wall's
/// unevenness): the carried lag's variance grows by this² per metre beyond what the slip ratio's
/// own uncertainty adds.
pub const ODOMETRY_NOISE_M_PER_SQRT_M: f64 = 0.005;
/// Random walk of the belts' slip ratio, per √m rolled: how fast what was learned goes stale.
pub const SLIP_WANDER_PER_SQRT_M: f64 = 0.02;
/// σ of the slip ratio before anything was learned.
pub const SLIP_PRIOR_SIGMA: f64 = 0.3;
/// An estimate with σ above this, m, is lost.
pub const MAX_SIGMA_M: f64 = 0.05;

/// Weight of the past in a wheel's tracking sums, per reading (at 100 Hz, about the last 0.5 s).
pub const WHEEL_WATCH_MEMORY: f64 = 0.98;
/// A wheel whose motor rolled, over that memory, this fraction of its commanded roll less or
/// more than commanded …
pub const STUCK_FRACTION: f64 = 0.8;
/// … and at least this much, m, is stuck (a jammed motor, a wheel caught at a fitting).
pub const STUCK_MIN_M: f64 = 0.003;

/// The motors of the odometry wheels (each braced module's rear-end wheel) against what the plan
/// commanded them to roll between two readings:
///
/// ```text
///   e_a ← λ e_a + (|c| − sgn(c) r Δθ_a),   C_a ← λ C_a + |c|,   c = δs_h − ΔL_ahead + r ω_add δt
/// ```
///
/// (λ = [`WHEEL_WATCH_MEMORY`]; e_a is the shortfall, what it rolled less than commanded the way
/// it was commanded; the motors count before the belts, so belt slip does not show here, but a
/// motor that cannot turn does). Wheel a is stuck while e_a > [`STUCK_FRACTION`] C_a and
/// e_a > [`STUCK_MIN_M`]. A wheel that rolls *more* than commanded is not stuck: on the physics
/// plant a braced module's wheels are dragged by the body while the modules behind it contract
/// (seen: 0.85 rad/s against a slow commanded roll back, for 3 s of case 1), which a signed
/// error called a jam. A wheel not on a braced module is not judged (its sums wait, unchanged,
/// for its module to brace again).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WheelWatch {
    error_m: [f64; MAX_UNITS],
    commanded_m: [f64; MAX_UNITS],
}

impl WheelWatch {
    /// One reading: `rolled_m[a]` what odometry wheel a's motor rolled (r Δθ), `commanded_m[a]`
    /// what the plan made it roll, for the wheels of `braced` (bit a). Returns the stuck wheels.
    pub fn update(&mut self, braced: u32, rolled_m: &[f64], commanded_m: &[f64]) -> u32 {
        let mut stuck = 0;
        for a in 0..MAX_UNITS.min(rolled_m.len()) {
            if braced & (1 << a) == 0 {
                // Not judged now; what it showed when it was is kept (a stuck wheel stays named
                // when its module braces again, until it rolls as commanded).
                continue;
            }
            // The shortfall: how much less than commanded it rolled, the way it was commanded.
            let c = commanded_m[a];
            let shortfall = c.abs() - rolled_m[a] * c.signum();
            self.error_m[a] = WHEEL_WATCH_MEMORY * self.error_m[a] + shortfall;
            self.commanded_m[a] = WHEEL_WATCH_MEMORY * self.commanded_m[a] + c.abs();
            let e = self.error_m[a];
            if e > STUCK_FRACTION * self.commanded_m[a] && e > STUCK_MIN_M {
                stuck |= 1 << a;
            }
        }
        stuck
    }
}

/// Where an estimate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Source {
    /// None: no servo state yet, or the estimate was lost.
    #[default]
    None = 0,
    /// The last posture fix carried on by wheel odometry.
    Odometry = 1,
    /// A posture fix this tick.
    Posture = 2,
}

/// A posture fit ([`posture_lag`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostureFit {
    /// Δ̂, m (positive: the body behind its plan).
    pub lag_m: f64,
    /// σ of Δ̂ from the readings' quantisation, m (∞: no signature).
    pub sigma_m: f64,
    /// RMS of the joint residuals at Δ̂, rad.
    pub residual_rad: f64,
    /// Width of the span of grid lags indistinguishable from the best, m (0: the best alone; ∞:
    /// the best at the edge of the range).
    pub ambiguity_m: f64,
}

impl PostureFit {
    /// Whether the fix is good enough to use.
    pub fn usable(&self) -> bool {
        self.sigma_m <= MAX_POSTURE_SIGMA_M
            && self.ambiguity_m <= 2.0 * 2.0 * LAG_RANGE_M / (GRID_POINTS - 1) as f64
            && self.residual_rad <= MAX_RESIDUAL_RAD
    }
}

/// The joints that carry a posture signature in `plan`: those of the modules in normal mode
/// (module j, 1-based, holds yaw joints 2j and 2j + 1 and pitch joints 2j − 1, 2j, 2j + 1, its
/// end pitch joints shared with its neighbours). Left out: the joints inside braced modules,
/// whose angles are the pipe's across the zigzag wherever the body is on the curve (the press:
/// on the physics plant they sit ~40 mrad off their goals by design); those inside transitioning
/// modules, set by the transition; and the head unit's (yaw 1, pitch 1 on its own side), which
/// on the kinematic plant would give the first fix earlier (35 against 45 mm of lag in case 1)
/// but on the physics plant hold their commanded angles, one joint alone, and taught the
/// estimator a slip ratio of 0.58 for 0.2 in the first 20 cm of case 1. Bit u of the first mask
/// is yaw joint u + 1, of the second pitch joint u + 1.
pub fn signature_joints(plan: &Plan, units: usize) -> (u32, u32) {
    let normal = |j: usize| j >= 1 && j <= plan.modules && plan.mode[j - 1] == Mode::Normal;
    let (mut yaw, mut pitch) = (0u32, 0u32);
    for u in 1..=units {
        if u >= 2 && normal(u / 2) {
            yaw |= 1 << (u - 1);
        }
        if u < units {
            let ok = if u % 2 == 0 {
                normal(u / 2)
            } else {
                let (before, after) = ((u - 1) / 2, (u + 1) / 2);
                normal(before) || normal(after)
            };
            if ok {
                pitch |= 1 << (u - 1);
            }
        }
    }
    (yaw, pitch)
}

/// Σ (q_measured − q(s_h − Δ))² over the joints of the masks ([`signature_joints`]).
#[allow(clippy::too_many_arguments)]
fn cost(
    fit: Fit,
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    yaw_rad: &[f64],
    pitch_rad: &[f64],
    mask: (u32, u32),
    lag_m: f64,
) -> f64 {
    let q = model(fit, curve, contact, plan, robot, lag_m);
    let n = robot.units();
    let mut sum = 0.0;
    for u in 0..n {
        if mask.0 & (1 << u) != 0 {
            sum += (yaw_rad[u] - q.0[u]).powi(2);
        }
        if u + 1 < n && mask.1 & (1 << u) != 0 {
            sum += (pitch_rad[u] - q.1[u]).powi(2);
        }
    }
    sum
}

/// The joint angles the fit gives `plan` with its head `lag_m` further back.
fn model(
    fit: Fit,
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    lag_m: f64,
) -> ([f64; MAX_UNITS], [f64; MAX_UNITS]) {
    let mut at = *plan;
    at.head_s_m = plan.head_s_m - lag_m;
    let t = targets(fit, curve, contact, &at, robot);
    (t.yaw_rad, t.pitch_rad)
}

/// The posture fit of the present joint angles `yaw_rad` (n) and `pitch_rad` (n − 1), read with
/// resolution `resolution_rad`, against the joint angles `fit` gives `plan` (the plan those
/// readings' targets were computed from) shifted back by Δ (module docs). Bounded: GRID_POINTS +
/// GOLDEN_ITERATIONS + 3 evaluations of the fit; allocates nothing.
#[allow(clippy::too_many_arguments)]
pub fn posture_lag(
    fit: Fit,
    curve: &Curve,
    contact: Contact,
    plan: &Plan,
    robot: &RobotParams,
    yaw_rad: &[f64],
    pitch_rad: &[f64],
    resolution_rad: f64,
) -> PostureFit {
    let n = robot.units();
    let mask = signature_joints(plan, n);
    let used = (mask.0.count_ones() + mask.1.count_ones()) as usize;
    let j = |lag_m: f64| {
        cost(
            fit, curve, contact, plan, robot, yaw_rad, pitch_rad, mask, lag_m,
        )
    };
    let step = 2.0 * LAG_RANGE_M / (GRID_POINTS - 1) as f64;
    let mut grid = [0.0f64; GRID_POINTS];
    let (mut best, mut best_cost) = (0, f64::INFINITY);
    for (k, g) in grid.iter_mut().enumerate() {
        *g = j(-LAG_RANGE_M + k as f64 * step);
        // Strictly better only: ties keep the first (deterministic).
        if *g < best_cost {
            (best, best_cost) = (k, *g);
        }
    }
    // The readings' scatter about the fit: the residual, but never under the quantisation's.
    let sigma_q = resolution_rad / 12f64.sqrt();
    let sigma_r = (best_cost / used.max(1) as f64).sqrt().max(sigma_q);
    let level = best_cost + AMBIGUITY_STEPS2 * sigma_r * sigma_r;
    let (mut lo, mut hi) = (best, best);
    for (k, g) in grid.iter().enumerate() {
        if *g <= level {
            lo = lo.min(k);
            hi = hi.max(k);
        }
    }
    let centre = -LAG_RANGE_M + best as f64 * step;
    // Golden section on [centre − step, centre + step].
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let (mut a, mut b) = (centre - step, centre + step);
    let mut x1 = b - g * (b - a);
    let mut x2 = a + g * (b - a);
    let (mut f1, mut f2) = (j(x1), j(x2));
    for _ in 0..GOLDEN_ITERATIONS {
        if f1 <= f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = j(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = j(x2);
        }
    }
    let (lag_m, c) = if f1 <= f2 { (x1, f1) } else { (x2, f2) };
    let (lag_m, c) = if best_cost < c {
        (centre, best_cost)
    } else {
        (lag_m, c)
    };
    // Sensitivity Σ (∂q/∂Δ)² by a central difference of 1 mm.
    let h = 1e-3;
    let (up, down) = (
        model(fit, curve, contact, plan, robot, lag_m + h),
        model(fit, curve, contact, plan, robot, lag_m - h),
    );
    let mut s = 0.0;
    for u in 0..n {
        if mask.0 & (1 << u) != 0 {
            s += ((up.0[u] - down.0[u]) / (2.0 * h)).powi(2);
        }
        if u + 1 < n && mask.1 & (1 << u) != 0 {
            s += ((up.1[u] - down.1[u]) / (2.0 * h)).powi(2);
        }
    }
    let residual_rad = (c / used.max(1) as f64).sqrt();
    PostureFit {
        // A best at the grid's edge is no minimum: the lag may lie beyond the range.
        ambiguity_m: if best == 0 || best == GRID_POINTS - 1 {
            f64::INFINITY
        } else {
            (hi - lo) as f64 * step
        },
        lag_m,
        sigma_m: if s > 0.0 {
            residual_rad.max(sigma_q) / s.sqrt()
        } else {
            f64::INFINITY
        },
        residual_rad,
    }
}

/// What the robot measured at one servo cycle, with the plan its targets came from.
#[derive(Debug, Clone, Copy)]
pub struct Measured<'a> {
    /// The plan of the targets the servos applied (the servo state's tick).
    pub plan: &'a Plan,
    /// Present yaw angles, rad (n).
    pub yaw_rad: &'a [f64],
    /// Present pitch angles, rad (n − 1).
    pub pitch_rad: &'a [f64],
    /// Present wheel angles, rad (n; the motors' angles).
    pub wheel_rad: &'a [f64],
    /// Resolution of a joint reading, rad.
    pub resolution_rad: f64,
}

/// One estimate of where the body is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    /// The plan's head arc at the measured tick, m.
    pub plan_head_s_m: f64,
    /// Δ, m (positive: the body behind its plan).
    pub lag_m: f64,
    /// σ of Δ, m.
    pub sigma_m: f64,
    /// RMS residual of this tick's posture fit, rad (0 when none was made).
    pub residual_rad: f64,
    /// Where it came from.
    pub source: Source,
    /// The learned belt-slip ratio ŝ odometry is corrected by, 0..0.9.
    pub slip_ratio: f64,
    /// Bit a set: the motor of wheel axle a + 1, an odometry wheel, does not roll what it was
    /// commanded ([`WheelWatch`]); the estimate is then lost.
    pub stuck_wheels: u32,
}

impl Estimate {
    /// The body's head arc, m.
    pub fn head_s_m(&self) -> f64 {
        self.plan_head_s_m - self.lag_m
    }
}

/// What the estimator keeps of the previous reading's plan.
#[derive(Debug, Clone, Copy, Default)]
struct LastReading {
    tick: u64,
    plan_head_s_m: f64,
}

/// The estimator's state between servo cycles: a Kalman filter on x = (Δ, ŝ), the lag and the
/// belts' slip ratio, and the readings odometry differences against (module docs).
#[derive(Debug, Clone, Copy, Default)]
pub struct Estimator {
    /// The previous reading's plan (tick and head), wheel angles and module lengths.
    last: Option<(LastReading, [f64; MAX_UNITS], [f64; MAX_MODULES])>,
    /// x̂ = (Δ, ŝ) and its covariance P; `None` until the first posture fix (and after a reset,
    /// which keeps what was learned of ŝ in `slip`).
    filter: Option<([f64; 2], [[f64; 2]; 2])>,
    /// ŝ and its variance, kept across resets.
    slip: Option<(f64, f64)>,
    /// The odometry wheels' motors against their commands.
    watch: WheelWatch,
}

impl Estimator {
    /// The estimate from `m`, the robot's geometry `robot`, on `curve` under `fit`.
    ///
    /// Each reading first carries x̂ on by odometry (the predict step):
    ///
    /// ```text
    ///   Δ⁻ = Δ + δs_h − (1 − ŝ) δo,   F = [[1, δo], [0, 1]],
    ///   P⁻ = F P Fᵀ + diag(ODOMETRY_NOISE² |δo|, SLIP_WANDER² |δo|)
    /// ```
    ///
    /// with δs_h the plan's head motion and δo the odometry since the last reading; then a usable
    /// posture fix z = Δ̂ with variance R = FIX_CORRELATION σ_fix² corrects it (the update step:
    /// K = P⁻Hᵀ/(H P⁻ Hᵀ + R), H = [1, 0]). The first fix starts the filter at Δ = z. With σ_Δ =
    /// √P₀₀ above [`MAX_SIGMA_M`] the estimate is lost (the filter runs on; a fix revives it).
    pub fn update(
        &mut self,
        fit: Fit,
        curve: &Curve,
        contact: Contact,
        robot: &RobotParams,
        m: &Measured<'_>,
    ) -> Estimate {
        let fix = posture_lag(
            fit,
            curve,
            contact,
            m.plan,
            robot,
            m.yaw_rad,
            m.pitch_rad,
            m.resolution_rad,
        );
        let n = robot.units();
        let mut wheels = [0.0; MAX_UNITS];
        wheels[..n].copy_from_slice(&m.wheel_rad[..n]);
        let mut stuck = 0;
        let (rolled_m, plan_motion_m) = match &self.last {
            Some((prev, prev_wheels, prev_lengths)) => {
                let plan_motion_m = m.plan.head_s_m - prev.plan_head_s_m;
                let (mut braced, mut rolled, mut commanded) =
                    (0u32, [0.0; MAX_UNITS], [0.0; MAX_UNITS]);
                let dt_s = m.plan.tick.saturating_sub(prev.tick) as f64 * m.plan.dt_s;
                for j in 0..m.plan.modules {
                    let a = 2 * j + 2;
                    if m.plan.mode[j] != Mode::AntiSlip || a >= n {
                        continue;
                    }
                    let ahead: f64 = (0..=j).map(|k| m.plan.length_m[k] - prev_lengths[k]).sum();
                    braced |= 1 << a;
                    rolled[a] = robot.wheel_radius_m * (wheels[a] - prev_wheels[a]);
                    commanded[a] = plan_motion_m - ahead
                        + robot.wheel_radius_m * m.plan.omega_add_rad_s * dt_s;
                }
                stuck = self.watch.update(braced, &rolled, &commanded);
                (
                    odometry_m(m.plan, robot, &wheels, prev_wheels, prev_lengths, stuck),
                    plan_motion_m,
                )
            }
            None => (0.0, 0.0),
        };
        // Predict.
        if let Some((x, p)) = &mut self.filter {
            let d = rolled_m;
            x[0] += plan_motion_m - (1.0 - x[1]) * d;
            let p00 = p[0][0] + 2.0 * d * p[0][1] + d * d * p[1][1];
            let p01 = p[0][1] + d * p[1][1];
            *p = [
                [p00 + ODOMETRY_NOISE_M_PER_SQRT_M.powi(2) * d.abs(), p01],
                [p01, p[1][1] + SLIP_WANDER_PER_SQRT_M.powi(2) * d.abs()],
            ];
        }
        // Correct.
        let used = fix.usable();
        if used {
            let r = FIX_CORRELATION * fix.sigma_m * fix.sigma_m;
            match &mut self.filter {
                None => {
                    let (slip, var) = self.slip.unwrap_or((0.0, SLIP_PRIOR_SIGMA.powi(2)));
                    self.filter = Some(([fix.lag_m, slip], [[r, 0.0], [0.0, var]]));
                }
                Some((x, p)) => {
                    let s = p[0][0] + r;
                    let k = [p[0][0] / s, p[1][0] / s];
                    let y = fix.lag_m - x[0];
                    x[0] += k[0] * y;
                    x[1] = (x[1] + k[1] * y).clamp(0.0, 0.9);
                    let row = p[0];
                    *p = [
                        [p[0][0] - k[0] * row[0], p[0][1] - k[0] * row[1]],
                        [p[1][0] - k[1] * row[0], p[1][1] - k[1] * row[1]],
                    ];
                }
            }
        }
        if let Some((x, p)) = &self.filter {
            self.slip = Some((x[1], p[1][1]));
        }
        let est = match &self.filter {
            // A stuck odometry wheel: the carried lag is no longer to be trusted.
            Some((x, p)) if p[0][0] <= MAX_SIGMA_M * MAX_SIGMA_M && stuck == 0 => Estimate {
                plan_head_s_m: m.plan.head_s_m,
                lag_m: x[0],
                sigma_m: p[0][0].sqrt(),
                residual_rad: fix.residual_rad,
                source: if used {
                    Source::Posture
                } else {
                    Source::Odometry
                },
                slip_ratio: x[1],
                stuck_wheels: 0,
            },
            _ => Estimate {
                plan_head_s_m: m.plan.head_s_m,
                residual_rad: fix.residual_rad,
                slip_ratio: self.slip.map_or(0.0, |(s, _)| s),
                stuck_wheels: stuck,
                ..Default::default()
            },
        };
        self.last = Some((
            LastReading {
                tick: m.plan.tick,
                plan_head_s_m: m.plan.head_s_m,
            },
            wheels,
            m.plan.length_m,
        ));
        est
    }

    /// Forgets the estimate (the servo state went stale: what follows is not continuous with
    /// it); keeps the learned slip ratio and its variance.
    pub fn reset(&mut self) {
        self.last = None;
        self.filter = None;
    }
}

/// How far the braced body's head moved between two readings by odometry, m: the mean over the
/// modules in anti-slip mode (their rear-end wheel not `stuck`, bit a) of that wheel's r Δθ (it rides on the module's own still
/// link) plus what the modules up to it changed in length since (`lengths_before`, the plan of
/// the earlier reading). 0 with no module braced.
fn odometry_m(
    plan: &Plan,
    robot: &RobotParams,
    now: &[f64],
    before: &[f64],
    lengths_before: &[f64; MAX_MODULES],
    stuck: u32,
) -> f64 {
    let (mut sum, mut count) = (0.0, 0);
    for j in 0..plan.modules {
        let a = 2 * j + 2;
        if plan.mode[j] != Mode::AntiSlip || stuck & (1 << a) != 0 {
            continue;
        }
        let ahead: f64 = (0..=j).map(|k| plan.length_m[k] - lengths_before[k]).sum();
        sum += robot.wheel_radius_m * (now[a] - before[a]) + ahead;
        count += 1;
    }
    if count == 0 {
        0.0
    } else {
        sum / count as f64
    }
}

/// The loop's gains and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopParams {
    /// k_p, 1/s: the speed added per metre of lag.
    pub proportional_per_s: f64,
    /// k_i, 1/s²: the speed added per metre-second of lag.
    pub integral_per_s2: f64,
    /// |ω_auto| at most, rad/s.
    pub max_omega_add_rad_s: f64,
    /// A lag beyond this holds s_h, m.
    pub hold_lag_m: f64,
    /// A held s_h moves again once the lag is back under this, m.
    pub resume_lag_m: f64,
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
}

/// What the loop is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum LoopState {
    /// Switched off (by config or the operator).
    #[default]
    Off = 0,
    /// Supplying ω_add from a posture fix or odometry.
    Tracking = 1,
    /// The lag is too large to roll out while the plan moves: s_h waits for the body.
    Holding = 2,
    /// On, but with no estimate: ω_auto = 0.
    Lost = 3,
}

/// The loop's output for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopOutput {
    /// ω_auto, rad/s (the operator's ω_add goes on top).
    pub omega_add_rad_s: f64,
    /// Whether s_h must wait for the body this tick.
    pub hold_head: bool,
    /// What the loop did.
    pub state: LoopState,
}

/// The PI loop's state (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PositionLoop {
    /// ∫Δ dt, m·s.
    pub integral_m_s: f64,
    /// Whether s_h is held.
    pub holding: bool,
}

impl PositionLoop {
    /// One control tick of length `dt_s` on `estimate`, the plan about to move its head at
    /// `head_speed_m_s`.
    pub fn step(
        &mut self,
        p: &LoopParams,
        estimate: &Estimate,
        head_speed_m_s: f64,
        dt_s: f64,
    ) -> LoopOutput {
        if estimate.source == Source::None {
            self.holding = false;
            return LoopOutput {
                state: LoopState::Lost,
                ..Default::default()
            };
        }
        let e = estimate.lag_m;
        let slip = estimate.slip_ratio;
        let feed_forward_m_s = slip / (1.0 - slip) * head_speed_m_s;
        let v = feed_forward_m_s + p.proportional_per_s * e + p.integral_per_s2 * self.integral_m_s;
        let limit = p.max_omega_add_rad_s;
        let raw = v / p.wheel_radius_m;
        let omega = raw.clamp(-limit, limit);
        // Integrate, but not further into a clamp.
        if omega == raw || raw.signum() != e.signum() {
            self.integral_m_s += e * dt_s;
        }
        if e > p.hold_lag_m {
            self.holding = true;
        } else if e < p.resume_lag_m {
            self.holding = false;
        }
        LoopOutput {
            omega_add_rad_s: omega,
            hold_head: self.holding,
            state: if self.holding {
                LoopState::Holding
            } else {
                LoopState::Tracking
            },
        }
    }
}
