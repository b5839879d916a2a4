//! Limits as a decorator (openrr's `JointVelocityLimiter` is the model): [`Limited`] wraps any
//! [`ServoBackend`] and implements it again, so clamping and rate limiting are written once and
//! no backend sprinkles them through its own code.

use crate::{Command, HoldCause, ServoBackend};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::MAX_UNITS;
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{Limits, Role, ServoSpec};
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoState};

/// Every servo's goal limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoLimits {
    /// Yaw joint i's angle range (lo, hi), rad.
    pub yaw_rad: [(f64, f64); MAX_UNITS],
    /// Pitch joint i's angle range (lo, hi), rad.
    pub pitch_rad: [(f64, f64); MAX_UNITS],
    /// Wheel i's speed limit |ω|, rad/s.
    pub wheel_rad_s: [f64; MAX_UNITS],
    /// Joint goals move no faster than this, rad/s.
    pub joint_speed_rad_s: f64,
}

impl ServoLimits {
    /// The robot's own limits (symmetric joint ranges, one wheel speed limit) and the servo
    /// contract's joint speed limit.
    pub fn for_robot(robot: &RobotParams, joint_speed_rad_s: f64) -> Self {
        ServoLimits {
            yaw_rad: [(-robot.yaw_limit_rad, robot.yaw_limit_rad); MAX_UNITS],
            pitch_rad: [(-robot.pitch_limit_rad, robot.pitch_limit_rad); MAX_UNITS],
            wheel_rad_s: [robot.wheel_speed_limit_rad_s; MAX_UNITS],
            joint_speed_rad_s,
        }
    }

    /// Narrowed further by each servo's own configured limits (the tighter of the two wins).
    pub fn with_servos(mut self, servos: &[ServoSpec]) -> Self {
        for s in servos {
            match (s.role, s.limits) {
                (Role::Yaw(i), Some(Limits::Angle { min_rad, max_rad })) => {
                    let r = &mut self.yaw_rad[i];
                    *r = (r.0.max(min_rad), r.1.min(max_rad));
                }
                (Role::Pitch(i), Some(Limits::Angle { min_rad, max_rad })) => {
                    let r = &mut self.pitch_rad[i];
                    *r = (r.0.max(min_rad), r.1.min(max_rad));
                }
                (Role::Wheel(i), Some(Limits::Speed { max_speed_rad_s })) => {
                    self.wheel_rad_s[i] = self.wheel_rad_s[i].min(max_speed_rad_s);
                }
                _ => {}
            }
        }
        self
    }
}

/// A backend whose goals are clamped to [`ServoLimits`] and whose joint goals are rate-limited
/// from the present positions. Clamps are counted per servo (`ServoReading::clamped`) and the
/// first one of each servo is logged by name.
pub struct Limited<B> {
    inner: B,
    limiter: Limiter,
}

/// The logic of [`Limited`], around a cycle of any backend.
pub struct Limiter {
    limits: ServoLimits,
    units: usize,
    /// Present joint angles of the last cycle: where a resumed track starts from.
    present_yaw: [f64; MAX_UNITS],
    present_pitch: [f64; MAX_UNITS],
    /// The goals sent in the last tracking cycle; None while holding.
    goals: Option<JointTargets>,
    cycled: bool,
    clamped_yaw: [u32; MAX_UNITS],
    clamped_pitch: [u32; MAX_UNITS],
    clamped_wheel: [u32; MAX_UNITS],
}

impl<B: ServoBackend> Limited<B> {
    /// `inner` for a robot of `units` units under `limits`.
    pub fn new(inner: B, units: usize, limits: ServoLimits) -> Self {
        Limited {
            inner,
            limiter: Limiter::new(units, limits),
        }
    }

    /// The wrapped backend.
    pub fn inner(&self) -> &B {
        &self.inner
    }

    /// The wrapped backend, mutably.
    pub fn inner_mut(&mut self) -> &mut B {
        &mut self.inner
    }
}

impl Limiter {
    /// Limits for a robot of `units` units.
    pub fn new(units: usize, limits: ServoLimits) -> Self {
        Limiter {
            limits,
            units,
            present_yaw: [0.0; MAX_UNITS],
            present_pitch: [0.0; MAX_UNITS],
            goals: None,
            cycled: false,
            clamped_yaw: [0; MAX_UNITS],
            clamped_pitch: [0; MAX_UNITS],
            clamped_wheel: [0; MAX_UNITS],
        }
    }

    fn limit(&mut self, t: &JointTargets, dt_s: f64) -> JointTargets {
        let n = self.units;
        let max_step = self.limits.joint_speed_rad_s * dt_s;
        let from = self.goals.unwrap_or_else(|| {
            let mut g = JointTargets::default();
            g.yaw_rad = self.present_yaw;
            g.pitch_rad = self.present_pitch;
            g
        });
        let mut out = *t;
        let clamp = |v: f64, (lo, hi): (f64, f64), count: &mut u32, name: &dyn Fn() -> String| {
            if v < lo || v > hi || v.is_nan() {
                if *count == 0 {
                    tracing::warn!(servo = %name(), goal = v, lo, hi, "goal beyond the servo's limits: clamped");
                }
                *count += 1;
                if v.is_nan() {
                    // A NaN goal holds where the joint was going (never a jump to a bound).
                    return f64::NAN;
                }
            }
            v.clamp(lo, hi)
        };
        for u in 0..n {
            let y = clamp(
                t.yaw_rad[u],
                self.limits.yaw_rad[u],
                &mut self.clamped_yaw[u],
                &|| Role::Yaw(u).to_string(),
            );
            let y = if y.is_nan() { from.yaw_rad[u] } else { y };
            out.yaw_rad[u] = from.yaw_rad[u] + (y - from.yaw_rad[u]).clamp(-max_step, max_step);
            if u + 1 < n {
                let p = clamp(
                    t.pitch_rad[u],
                    self.limits.pitch_rad[u],
                    &mut self.clamped_pitch[u],
                    &|| Role::Pitch(u).to_string(),
                );
                let p = if p.is_nan() { from.pitch_rad[u] } else { p };
                out.pitch_rad[u] =
                    from.pitch_rad[u] + (p - from.pitch_rad[u]).clamp(-max_step, max_step);
            }
            if u > 0 {
                let w = self.limits.wheel_rad_s[u];
                let v = clamp(
                    t.wheel_rad_s[u],
                    (-w, w),
                    &mut self.clamped_wheel[u],
                    &|| Role::Wheel(u).to_string(),
                );
                out.wheel_rad_s[u] = if v.is_nan() { 0.0 } else { v };
            } else {
                // Axle 1 has no motor.
                out.wheel_rad_s[u] = 0.0;
            }
        }
        out
    }
}

impl Limiter {
    /// One cycle of `inner` with `command` limited; the state it returns carries the clamp
    /// counts.
    pub fn cycle(
        &mut self,
        command: Command<'_>,
        dt_s: f64,
        inner: impl FnOnce(Command<'_>) -> ServoState,
    ) -> ServoState {
        let mut st = match command {
            // The first cycle holds: the present positions it reads are where tracking starts.
            Command::Track(t) if self.cycled => {
                let goals = self.limit(t, dt_s);
                self.goals = Some(goals);
                inner(Command::Track(&goals))
            }
            Command::Track(_) => {
                self.goals = None;
                inner(Command::Hold(HoldCause::NoTargets))
            }
            Command::Hold(c) => {
                self.goals = None;
                inner(Command::Hold(c))
            }
        };
        self.cycled = true;
        for u in 0..self.units {
            self.present_yaw[u] = st.yaw[u].position_rad;
            st.yaw[u].clamped = self.clamped_yaw[u];
            if u + 1 < self.units {
                self.present_pitch[u] = st.pitch[u].position_rad;
                st.pitch[u].clamped = self.clamped_pitch[u];
            }
            if u > 0 {
                st.wheel[u].clamped = self.clamped_wheel[u];
            }
        }
        st
    }

    /// Forgets the goals: the next tracking cycle starts from the present positions.
    pub fn reset(&mut self) {
        self.goals = None;
    }
}

impl<B: ServoBackend> ServoBackend for Limited<B> {
    fn backend(&self) -> Backend {
        self.inner.backend()
    }

    fn start(&mut self) -> Result<(), crate::BackendError> {
        self.inner.start()
    }

    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        let inner = &mut self.inner;
        self.limiter
            .cycle(command, dt_s, |c| inner.cycle(c, now_ns, dt_s))
    }

    fn observe_plan(&mut self, plan: &Plan) {
        self.inner.observe_plan(plan)
    }

    fn failure(&self) -> Option<String> {
        self.inner.failure()
    }

    fn plant_tick(&self) -> Option<u64> {
        self.inner.plant_tick()
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        self.inner.ground_truth()
    }

    fn faults(&self) -> u64 {
        self.inner.faults()
    }

    fn stop(&mut self, now_ns: u64, dt_s: f64) -> Result<(), crate::BackendError> {
        self.limiter.reset();
        self.inner.stop(now_ns, dt_s)
    }
}
