//! One conformance suite for every servo backend (iceoryx2's conformance tests are the model):
//! the same assertions on start-up, torque on without a jump, the safe state on stale targets,
//! limits, fault reporting, and the meaning and units of every field, run against the
//! kinematic simulator, the Dynamixel driver over an in-memory port and over a pty, and — when it
//! lands — the physics plant. A backend's test file names a [`Rig`] and invokes
//! [`conformance_tests!`](crate::conformance_tests).
//!
//! Time is the suite's: cycles are `DT_S` apart on a synthetic clock, and the rig lets the same
//! time pass in its plant ([`Rig::advance`]), so the assertions are counts and tolerances, never
//! wall-clock bounds. A plant that moves by the wall clock (a real bus, the emulator's pty in real
//! time) may let more than `DT_S` pass between two readings when the machine is loaded; a bound on
//! motion is then taken over the plant's own clock ([`Rig::plant_time_s`]) between the readings.

use crate::{Command, HoldCause, Limiter, ServoBackend, ServoLimits};
use pipesnake_types::codes::Backend;
use pipesnake_types::config::Role;
use pipesnake_types::messages::{JointTargets, ServoReading, ServoState};

/// Control period of the suite's cycles, s.
pub const DT_S: f64 = 0.01;

/// A backend under test with the means to let time pass in its plant and to inject a fault.
pub trait Rig {
    /// The backend.
    type Backend: ServoBackend;
    /// The backend (not yet started).
    fn backend(&mut self) -> &mut Self::Backend;
    /// Units of the robot it drives.
    fn units(&self) -> usize;
    /// What the backend reports in `ServoState::backend`.
    fn expected_backend(&self) -> Backend;
    /// The limits the process would wrap it in.
    fn limits(&self) -> ServoLimits;
    /// Resolution of a position reading, rad.
    fn resolution_rad(&self) -> f64;
    /// Resolution of a speed reading, rad/s (0 for a backend that reports speeds exactly).
    fn speed_resolution_rad_s(&self) -> f64;
    /// After this long without an answer a servo is stale, s.
    fn stale_after_s(&self) -> f64;
    /// Lets `dt_s` of plant time pass between two cycles.
    fn advance(&mut self, dt_s: f64);
    /// The plant's clock, s: the time its servos have moved by, synthetic (the sum of
    /// [`Rig::advance`]) or the wall clock's for a plant that runs in real time.
    fn plant_time_s(&self) -> f64;
    /// Makes the servo in `role` stop answering.
    fn silence(&mut self, role: Role);
}

/// The suite's clock and the limits around the rig's backend, cycle by cycle.
struct Run<'r, R: Rig> {
    rig: &'r mut R,
    limiter: Limiter,
    now_ns: u64,
    /// Plant time when the last cycle began and when it ended, s.
    last_cycle_s: (f64, f64),
    /// Plant time from the start of the cycle before the last to the end of the last, s: the
    /// most the plant can have moved between their two readings.
    reading_window_s: f64,
}

impl<'r, R: Rig> Run<'r, R> {
    fn start(rig: &'r mut R) -> Self {
        let units = rig.units();
        let limits = rig.limits();
        rig.backend().start().expect("the backend starts");
        let t = rig.plant_time_s();
        Run {
            rig,
            limiter: Limiter::new(units, limits),
            now_ns: 1_000_000_000,
            last_cycle_s: (t, t),
            reading_window_s: 0.0,
        }
    }

    fn cycle(&mut self, command: Command<'_>) -> ServoState {
        self.now_ns += (DT_S * 1e9) as u64;
        let (rig, now_ns) = (&mut *self.rig, self.now_ns);
        let begin_s = rig.plant_time_s();
        let st = self
            .limiter
            .cycle(command, DT_S, |c| rig.backend().cycle(c, now_ns, DT_S));
        let end_s = self.rig.plant_time_s();
        self.reading_window_s = end_s - self.last_cycle_s.0;
        self.last_cycle_s = (begin_s, end_s);
        self.rig.advance(DT_S);
        st
    }

    fn hold(&mut self) -> ServoState {
        self.cycle(Command::Hold(HoldCause::Stale))
    }
}

fn units_of(st: &ServoState) -> usize {
    st.units as usize
}

/// Every configured reading of a state, with its role.
fn readings(st: &ServoState) -> Vec<(Role, ServoReading)> {
    let n = units_of(st);
    let mut v = vec![];
    for u in 0..n {
        v.push((Role::Yaw(u), st.yaw[u]));
        if u + 1 < n {
            v.push((Role::Pitch(u), st.pitch[u]));
        }
        if u > 0 {
            v.push((Role::Wheel(u), st.wheel[u]));
        }
    }
    v
}

fn targets_at(st: &ServoState, tick: u64) -> JointTargets {
    let mut t = JointTargets {
        units: st.units,
        ..Default::default()
    };
    t.header.tick = tick;
    for u in 0..units_of(st) {
        t.yaw_rad[u] = st.yaw[u].position_rad;
        t.pitch_rad[u] = st.pitch[u].position_rad;
    }
    t
}

/// Start-up: every servo answers, torque is on from the first cycle (never limp), the safe state
/// holds still, the backend and robot are the rig's.
pub fn starts_and_holds_with_torque_on(mut rig: impl Rig) {
    let n = rig.units();
    let (res, backend) = (rig.resolution_rad(), rig.expected_backend());
    let mut run = Run::start(&mut rig);
    let first = run.hold();
    assert_eq!(units_of(&first), n, "units");
    assert_eq!(first.backend(), Ok(backend), "backend code");
    assert_eq!(first.safe_state, 1, "holding is the safe state");
    for _ in 0..20 {
        let st = run.hold();
        for ((role, r), (_, r0)) in readings(&st).into_iter().zip(readings(&first)) {
            assert_eq!(r.present, 1, "{role} present");
            assert_eq!(
                r.torque_on, 1,
                "{role}: torque on while holding (never limp)"
            );
            assert_eq!(r.stale, 0, "{role} answers");
            assert_eq!(r.faults, 0, "{role} has no faults");
            if role.is_wheel() {
                assert!(
                    r.speed_rad_s.abs() <= 1e-9,
                    "{role} stopped: {}",
                    r.speed_rad_s
                );
            } else {
                assert!(
                    (r.position_rad - r0.position_rad).abs() <= res,
                    "{role} holds still: {} then {}",
                    r0.position_rad,
                    r.position_rad
                );
            }
        }
    }
}

/// Tracking: from the present posture to targets 0.4 rad away, no joint moves faster than the
/// speed limit between two readings (over the plant time between them: one `DT_S` on a
/// synthetic clock), every joint moves toward its target and reaches it.
pub fn tracks_without_a_jump(mut rig: impl Rig) {
    let n = rig.units();
    let res = rig.resolution_rad();
    let speed_rad_s = rig.limits().joint_speed_rad_s;
    let mut run = Run::start(&mut rig);
    let start = run.hold();
    let mut t = targets_at(&start, 1);
    for u in 0..n {
        t.yaw_rad[u] += if u % 2 == 0 { 0.4 } else { -0.4 };
        if u + 1 < n {
            t.pitch_rad[u] += 0.4;
        }
    }
    let mut last = start;
    for k in 0..100 {
        t.header.tick = 2 + k;
        let st = run.cycle(Command::Track(&t));
        assert_eq!(st.safe_state, 0, "tracking is not the safe state");
        assert_eq!(
            st.header.tick, t.header.tick,
            "state names the targets' tick"
        );
        let window_s = run.reading_window_s;
        let step = speed_rad_s * window_s;
        for ((role, r), (_, r0)) in readings(&st).into_iter().zip(readings(&last)) {
            if role.is_wheel() {
                continue;
            }
            let moved = r.position_rad - r0.position_rad;
            assert!(
                moved.abs() <= step + 2.0 * res + 1e-9,
                "{role} jumped {moved} rad in one cycle (limit {step} over {window_s} s)"
            );
            assert_eq!(r.torque_on, 1, "{role} torque on");
        }
        last = st;
    }
    for u in 0..n {
        assert!(
            (last.yaw[u].position_rad - t.yaw_rad[u]).abs() <= 2.0 * res,
            "yaw {} reached {} of {}",
            u + 1,
            last.yaw[u].position_rad,
            t.yaw_rad[u]
        );
        if u + 1 < n {
            assert!(
                (last.pitch[u].position_rad - t.pitch_rad[u]).abs() <= 2.0 * res,
                "pitch {} reached {} of {}",
                u + 1,
                last.pitch[u].position_rad,
                t.pitch_rad[u]
            );
        }
    }
}

/// The safe state on stale targets: joints stay where they were, wheels stop, torque stays on.
pub fn stale_targets_hold_joints_and_stop_wheels(mut rig: impl Rig) {
    let n = rig.units();
    let res = rig.resolution_rad();
    let mut run = Run::start(&mut rig);
    let start = run.hold();
    let mut t = targets_at(&start, 1);
    for u in 1..n {
        t.wheel_rad_s[u] = 2.0;
    }
    for u in 0..n {
        t.yaw_rad[u] += 0.2;
    }
    for k in 0..30 {
        t.header.tick = 2 + k;
        run.cycle(Command::Track(&t));
    }
    // One cycle for the stop to reach the servos, then nothing moves (a wheel's speed reading
    // settles as [`WheelsStopping`] allows).
    let first = run.hold();
    assert_eq!(first.safe_state, 1);
    let mut stopping = WheelsStopping::new(run.rig);
    // A wheel may turn as far as its settling speed reading allows (one unit for at most
    // STOP_SETTLE_S): with the MX-64's units, 4.8 mrad, 0.2 mm of rim.
    let wheel_settle_rad = res + stopping.unit_rad_s * STOP_SETTLE_S;
    let settled = run.hold();
    stopping.observe(&settled);
    for _ in 0..30 {
        let st = run.hold();
        assert_eq!(st.safe_state, 1);
        for ((role, r), (_, r0)) in readings(&st).into_iter().zip(readings(&settled)) {
            assert_eq!(r.torque_on, 1, "{role}: torque stays on in the safe state");
            let allowed = if role.is_wheel() {
                wheel_settle_rad
            } else {
                res
            };
            assert!(
                (r.position_rad - r0.position_rad).abs() <= allowed,
                "{role} moved in the safe state: {} then {}",
                r0.position_rad,
                r.position_rad
            );
        }
        stopping.observe(&st);
    }
    stopping.all_stopped();
}

/// Wheels told to stop, watched cycle by cycle: each reads within one unit of its speed
/// reading from the first cycle on, reads 0 within [`STOP_SETTLE_S`], and stays at 0.
struct WheelsStopping {
    unit_rad_s: f64,
    cycle: usize,
    stopped_at: Vec<Option<usize>>,
    /// What the cycles said, for the failure message.
    seen: Vec<f64>,
}

impl WheelsStopping {
    fn new(rig: &impl Rig) -> Self {
        WheelsStopping {
            unit_rad_s: rig.speed_resolution_rad_s(),
            cycle: 0,
            stopped_at: vec![None; rig.units()],
            seen: vec![],
        }
    }

    fn observe(&mut self, st: &ServoState) {
        let k = self.cycle;
        let mut worst = 0.0f64;
        for (role, r) in readings(st) {
            let Role::Wheel(u) = role else { continue };
            let speed = r.speed_rad_s.abs();
            worst = worst.max(speed);
            assert!(
                speed <= self.unit_rad_s + 1e-9,
                "{role}, cycle {k} of the stop: {} rad/s, more than one speed unit ({})",
                r.speed_rad_s,
                self.unit_rad_s
            );
            match self.stopped_at[u] {
                None if speed <= 1e-9 => self.stopped_at[u] = Some(k),
                Some(at) => assert!(
                    speed <= 1e-9,
                    "{role} read 0 at cycle {at} of the stop and {} rad/s at {k}",
                    r.speed_rad_s
                ),
                None => {}
            }
        }
        self.seen.push(worst);
        self.cycle += 1;
    }

    /// Every wheel read 0 within [`STOP_SETTLE_S`] (call after at least that long).
    fn all_stopped(&self) {
        let settle_cycles = (STOP_SETTLE_S / DT_S).round() as usize;
        assert!(self.cycle >= settle_cycles, "watched too briefly");
        for (u, at) in self.stopped_at.iter().enumerate().skip(1) {
            assert!(
                at.is_some_and(|k| k < settle_cycles),
                "{}: read 0 at cycle {at:?} of the stop, {STOP_SETTLE_S} s allowed (worst speed each cycle: {:?})",
                Role::Wheel(u),
                self.seen
            );
        }
    }
}

/// Limits: a joint target beyond its range and a wheel speed beyond its limit are clamped and
/// counted for exactly those servos.
pub fn limits_clamp_and_are_counted(mut rig: impl Rig) {
    let n = rig.units();
    let limits = rig.limits();
    let res = rig.resolution_rad();
    let mut run = Run::start(&mut rig);
    let start = run.hold();
    let mut t = targets_at(&start, 1);
    let hi = limits.yaw_rad[2].1;
    t.yaw_rad[2] = hi + 0.5;
    let w = limits.wheel_rad_s[4];
    t.wheel_rad_s[4] = -(w + 3.0);
    let mut st = start;
    for k in 0..400 {
        t.header.tick = 2 + k;
        st = run.cycle(Command::Track(&t));
        assert!(
            st.yaw[2].position_rad <= hi + res,
            "yaw 3 beyond its limit {hi} at cycle {k}: {}",
            st.yaw[2].position_rad
        );
    }
    assert!(
        (st.yaw[2].position_rad - hi).abs() <= 2.0 * res,
        "yaw 3 at its limit"
    );
    assert!(
        (st.wheel[4].speed_rad_s + w).abs() <= 0.02 * w,
        "wheel 5 at −{w} rad/s: {}",
        st.wheel[4].speed_rad_s
    );
    for (role, r) in readings(&st) {
        let expect = matches!(role, Role::Yaw(2) | Role::Wheel(4));
        assert_eq!(r.clamped > 0, expect, "{role}: clamped {}", r.clamped);
    }
    let _ = n;
}

/// Meanings and units: a wheel's angle accumulates across turns at its speed in rad/s, a joint
/// ramp reports its speed, fresh readings are of age 0, load is a fraction.
pub fn fields_mean_what_the_contract_says(mut rig: impl Rig) {
    let n = rig.units();
    let res = rig.resolution_rad();
    let mut run = Run::start(&mut rig);
    let start = run.hold();
    let mut t = targets_at(&start, 1);
    let omega = 3.0;
    for u in 1..n {
        t.wheel_rad_s[u] = if u % 2 == 0 { omega } else { -omega };
    }
    // One joint ramps at 1 rad/s.
    let rate = 1.0;
    let cycles = 300;
    // The speeds reported mid-ramp: their median is judged, since one reading of a real bus is
    // one sample of the servo's own speed measurement (CI saw a single 0 from the emulator when a
    // late cycle put two of its updates between a goal and the read).
    let mut mid = Vec::new();
    let mut st = start;
    for k in 0..cycles {
        t.header.tick = 2 + k as u64;
        t.pitch_rad[1] = start.pitch[1].position_rad + rate * DT_S * (k as f64 + 1.0).min(80.0);
        st = run.cycle(Command::Track(&t));
        if (30..=50).contains(&k) {
            mid.push(st.pitch[1].speed_rad_s);
        }
        for (role, r) in readings(&st) {
            assert_eq!(r.age_ns, 0, "{role}: a reading taken this cycle has age 0");
            assert!(
                r.load.is_finite() && r.load.abs() <= 1.0,
                "{role} load {}",
                r.load
            );
            assert!(
                r.position_rad.is_finite() && r.speed_rad_s.is_finite(),
                "{role}"
            );
        }
    }
    mid.sort_by(f64::total_cmp);
    let median = mid[mid.len() / 2];
    assert!(
        (median - rate).abs() <= 0.15 * rate,
        "pitch 2 ramping at {rate} rad/s reports {median} (median of cycles 30–50: {mid:?})"
    );
    for u in 1..n {
        let w = if u % 2 == 0 { omega } else { -omega };
        let turned = st.wheel[u].position_rad - start.wheel[u].position_rad;
        // The wheels turn from the first tracking cycle on, one cycle later on a bus.
        let expect = w * DT_S * cycles as f64;
        assert!(
            (turned - expect).abs() <= 0.03 * expect.abs() + res,
            "wheel {} turned {turned} rad in {} s at {w} rad/s (expected {expect}: accumulated, not wrapped)",
            u + 1,
            DT_S * cycles as f64
        );
        assert!(
            (st.wheel[u].speed_rad_s - w).abs() <= 0.02 * omega,
            "wheel {} speed {} of {w}",
            u + 1,
            st.wheel[u].speed_rad_s
        );
    }
}

/// Fault reporting: a servo that stops answering is stale once its staleness limit has passed,
/// with a growing age and counted faults; every other servo keeps working.
pub fn a_silent_servo_is_stale_with_its_age(mut rig: impl Rig) {
    let stale_cycles = (rig.stale_after_s() / DT_S).ceil() as usize + 2;
    let mut run = Run::start(&mut rig);
    run.hold();
    run.rig.silence(Role::Pitch(2));
    let mut last_age = 0;
    let mut st = run.hold();
    for _ in 0..stale_cycles {
        st = run.hold();
        assert!(st.pitch[2].age_ns >= last_age, "age grows");
        last_age = st.pitch[2].age_ns;
    }
    let silent = st.pitch[2];
    assert_eq!(
        silent.stale, 1,
        "pitch 3 stale after {stale_cycles} silent cycles"
    );
    assert!(
        silent.age_ns as f64 >= run.rig.stale_after_s() * 1e9,
        "age {} ns",
        silent.age_ns
    );
    assert!(silent.faults > 0, "the silence is counted");
    for (role, r) in readings(&st) {
        if role != Role::Pitch(2) {
            assert_eq!(
                (r.stale, r.faults, r.age_ns),
                (0, 0, 0),
                "{role} unaffected"
            );
        }
    }
}

/// How long a wheel servo may take to read 0 after a stop, s. A servo's velocity loop settles:
/// a PI loop (the MX-64's) that braked a wheel from speed has gathered a little integral on the
/// way down and unwinds it at its slow pole (the physics plant's wheel, with an MX-64's rotor
/// through its gear, reads one speed unit for 70 ms after a stop from 2 rad/s, then 0).
pub const STOP_SETTLE_S: f64 = 0.2;

/// Stopping leaves the safe state: joints held with torque on, and the wheels stopped — within
/// one unit of the servo's speed reading a cycle after the stop, at 0 within [`STOP_SETTLE_S`],
/// and staying there.
pub fn stop_leaves_the_safe_state(mut rig: impl Rig) {
    let n = rig.units();
    let mut run = Run::start(&mut rig);
    let start = run.hold();
    let mut t = targets_at(&start, 1);
    for u in 1..n {
        t.wheel_rad_s[u] = 2.0;
    }
    for k in 0..20 {
        t.header.tick = 2 + k;
        run.cycle(Command::Track(&t));
    }
    let now = run.now_ns;
    run.rig.backend().stop(now, DT_S).expect("stop");
    run.rig.advance(DT_S);
    let mut stopping = WheelsStopping::new(run.rig);
    for k in 0..2 * (STOP_SETTLE_S / DT_S).round() as usize {
        let st = run.hold();
        for (role, r) in readings(&st) {
            assert_eq!(
                r.torque_on, 1,
                "{role}: torque on, cycle {k} after the stop"
            );
        }
        stopping.observe(&st);
    }
    stopping.all_stopped();
}

/// Instantiates every assertion of the suite as a `#[test]` for the rig `$make` builds.
#[macro_export]
macro_rules! conformance_tests {
    (ignore = $reason:literal, $make:expr) => {
        $crate::conformance_tests!(@with [#[ignore = $reason]] $make);
    };
    ($make:expr) => {
        $crate::conformance_tests!(@with [] $make);
    };
    (@with [$($attr:tt)*] $make:expr) => {
        #[test]
        $($attr)*
        fn starts_and_holds_with_torque_on() {
            $crate::conformance::starts_and_holds_with_torque_on($make)
        }
        #[test]
        $($attr)*
        fn tracks_without_a_jump() {
            $crate::conformance::tracks_without_a_jump($make)
        }
        #[test]
        $($attr)*
        fn stale_targets_hold_joints_and_stop_wheels() {
            $crate::conformance::stale_targets_hold_joints_and_stop_wheels($make)
        }
        #[test]
        $($attr)*
        fn limits_clamp_and_are_counted() {
            $crate::conformance::limits_clamp_and_are_counted($make)
        }
        #[test]
        $($attr)*
        fn fields_mean_what_the_contract_says() {
            $crate::conformance::fields_mean_what_the_contract_says($make)
        }
        #[test]
        $($attr)*
        fn a_silent_servo_is_stale_with_its_age() {
            $crate::conformance::a_silent_servo_is_stale_with_its_age($make)
        }
        #[test]
        $($attr)*
        fn stop_leaves_the_safe_state() {
            $crate::conformance::stop_leaves_the_safe_state($make)
        }
    };
}
