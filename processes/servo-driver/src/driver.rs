//! The Dynamixel backend of the servo contract (`pipesnake-servo`): start-up of the bus and one
//! bus cycle per control tick.
//!
//! * Start-up pings every configured id and names the missing ones, checks model numbers, then,
//!   before anything else is written, reads each servo's torque state and present position and
//!   sets its goal to where it is (a wheel's to 0): a driver restarted under a braced robot
//!   changes nothing the servos are doing. Then it sets the return delay to 0, configures joint
//!   or wheel mode (1.0: angle limits 0/4095 or 0/0; 2.0: operating mode 3 or 1) and, on 2.0,
//!   the bus watchdog so servos stop if the driver dies or the cable is cut. Torque is never
//!   switched off on 1.0 (its EEPROM takes writes with torque on); on 2.0 only for a servo whose
//!   mode or return delay must change, for those writes, and back on at once if it was on.
//! * The first cycle sets every goal to the present position and switches torque on: the robot
//!   is never limp, and nothing jumps.
//! * Every cycle the error bits of every status packet are checked, and one servo's torque
//!   enable is read back (round robin, and at once for any servo reporting an error; 2.0 also
//!   reads the hardware error status of a servo raising its alert bit): a servo that shut
//!   itself down reports torque off, which the planner holds on as a named fault.
//! * A servo that answers again after being stale gets its 2.0 bus watchdog re-armed (a fired
//!   watchdog refuses goals until written).
//! * A cycle is one SYNC_WRITE (1.0: goal position and moving speed, addresses 30–33, in one
//!   packet; 2.0: one BULK_WRITE of goal position or goal velocity) and one BULK_READ (1.0) or
//!   SYNC_READ (2.0) of present position, speed and load, sent in one write.
//! * Safe state (a hold): joints held at their last goal, torque on, wheels 0. Limits and rate
//!   limits are the decorator's (`pipesnake_servo::Limited`), not this code's.
//! * Readings follow the contract: wheel angles accumulate across turns (unwrapped from the
//!   encoder's ticks), load is a fraction of the stall torque, a reading's age is the time since
//!   that servo last answered. Every fault — timeout, corrupt reply, error bits — is counted per
//!   servo, and a servo that stops answering is marked stale with its age while the others keep
//!   working.

use pipesnake_dynamixel::bus::{Bus, Fault, Port};
use pipesnake_dynamixel::table::{self, Calibration, Protocol};
use pipesnake_servo::{BackendError, Command, ErrorKind, ServoBackend};
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{Role, ServoSpec, YawIntegralJoints};
use pipesnake_types::messages::{ServoReading, ServoState};
use std::time::Duration;

/// One configured servo.
#[derive(Debug, Clone)]
pub struct Servo {
    /// Bus id.
    pub id: u8,
    /// Role on the robot.
    pub role: Role,
    /// Calibration.
    pub cal: Calibration,
    /// Name for logs, e.g. `pitch 3 (id 14)`.
    pub name: String,
    reading: ServoReading,
    present_rad: Option<f64>,
    /// A wheel's last raw position, ticks (to unwrap its accumulated angle).
    last_ticks: Option<i64>,
    /// A wheel's angle accumulated since start, rad.
    wheel_angle_rad: f64,
    goal_rad: f64,
    last_answer_ns: u64,
    /// Torque enable as last read back since the driver last wrote it (None: not read since).
    torque_read: Option<bool>,
    /// Shutdown already reported (logged once per shutdown).
    shutdown_logged: bool,
}

/// Why start-up failed.
#[derive(Debug, Clone, PartialEq)]
pub enum StartupError {
    /// These servos did not answer a ping.
    Missing(Vec<String>),
    /// A servo reported another model.
    WrongModel {
        /// The servo.
        servo: String,
        /// Its model number.
        model: u16,
    },
    /// A configuration write failed.
    Configure {
        /// The servo.
        servo: String,
        /// The fault.
        fault: String,
    },
}

impl std::fmt::Display for StartupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StartupError::Missing(s) => write!(f, "no answer from {}", s.join(", ")),
            StartupError::WrongModel { servo, model } => {
                write!(f, "{servo} is model {model}, not an MX-64")
            }
            StartupError::Configure { servo, fault } => write!(f, "configuring {servo}: {fault}"),
        }
    }
}

impl std::error::Error for StartupError {}

impl From<StartupError> for BackendError {
    fn from(e: StartupError) -> Self {
        let kind = match e {
            StartupError::Missing(_) => ErrorKind::Missing,
            StartupError::WrongModel { .. } => ErrorKind::Mismatch,
            StartupError::Configure { .. } => ErrorKind::Link,
        };
        BackendError::new(kind, e.to_string())
    }
}

/// The 2.0 bus watchdog, in its 20 ms units: 5, so a servo that hears nothing for 100 ms (ten
/// control ticks at 100 Hz) stops.
const WATCHDOG_20MS: u8 = 5;

/// After this long without a cycle the 2.0 bus watchdogs are re-armed before the goals, ns. A
/// host that stalled past the watchdog's 100 ms (a loaded machine, a long start-up, a cycle that
/// waited on a lost reply) finds every servo's watchdog fired: each has stopped where it was and
/// refuses goals until its watchdog is written, so the robot would hold there, torque on, deaf
/// to every target after. 80 ms leaves the goal packet's own time within the 100.
const WATCHDOG_REARM_AFTER_NS: u64 = 80_000_000;

/// The 2.0 control table from torque enable (64) to the bus watchdog (98), read back in one
/// request by the round-robin check.
const V2_CHECK_BYTES: u16 = table::v2::BUS_WATCHDOG - table::v2::TORQUE_ENABLE + 1;

/// Cycles after which the braced yaw servos' I gains are written again whether or not the set
/// changed: a sync write has no replies, so a packet lost on the bus would otherwise leave a
/// servo with the wrong gain until the next change (at 100 Hz, once a second: one packet of a
/// few bytes per eleven servos).
pub const I_GAIN_REFRESH_CYCLES: u32 = 100;

/// The value a 2.0 servo's bus watchdog reads once it has fired (−1).
const WATCHDOG_FIRED: u8 = 0xFF;

/// The driver.
pub struct Driver<P: Port> {
    bus: Bus<P>,
    servos: Vec<Servo>,
    units: usize,
    torque_on: bool,
    stale_after_ns: u64,
    /// The servo whose torque enable is read back next.
    readback_next: usize,
    /// Wall time (monotonic) of the last cycle's packets, which every servo hears and which
    /// feed its bus watchdog; 0 before the watchdogs are armed.
    watchdog_fed_ns: u64,
    /// The I gain written into the yaw servos (None: their own kept) and which of them get it.
    yaw_i_gain: Option<u16>,
    yaw_i_gain_joints: YawIntegralJoints,
    /// With `YawIntegralJoints::Braced`: the yaw servos (bit i: yaw joint i+1) the gain was
    /// last written into, the rest having 0 (None: not known, every one written next).
    yaw_i_written: Option<u32>,
    /// Cycles since the set was last written whole ([`I_GAIN_REFRESH_CYCLES`]).
    yaw_i_age: u32,
}

/// A start-up request (a ping, a configuration read or write), tried three times, each try
/// waiting four times as long for its reply as the one before (the bus's margin ×1, ×4, ×16:
/// 3, 12, 48 ms by default): a reply lost or late once (a busy machine, a noisy bus, a USB
/// adapter's 16 ms latency timer) is counted by the bus, not a failed start-up. A late reply is
/// dropped before the next request goes out (on 1.0 it cannot be told from the next one's), so
/// a try after a late reply must itself wait longer, not count on the late one. Register writes
/// are idempotent.
fn retry<P: Port, T>(
    bus: &mut Bus<P>,
    mut f: impl FnMut(&mut Bus<P>) -> Result<T, Fault>,
) -> Result<T, Fault> {
    let margin_us = bus.margin_us;
    let mut last = f(bus);
    for k in 1..3 {
        if last.is_ok() {
            break;
        }
        bus.margin_us = margin_us.saturating_mul(1 << (2 * k));
        last = f(bus);
    }
    bus.margin_us = margin_us;
    last
}

impl<P: Port> Driver<P> {
    /// The bus, for a raw transaction between cycles (a hardware test silencing a servo by its
    /// status return level). The driver's cycles assume nothing else changed a goal.
    pub fn bus_mut(&mut self) -> &mut Bus<P> {
        &mut self.bus
    }

    /// A driver for `servos` (id, role, sign, zero offset) of a robot of `units` units; a servo
    /// silent for `stale_after` is stale.
    pub fn new(bus: Bus<P>, servos: &[ServoSpec], units: usize, stale_after: Duration) -> Self {
        let servos = servos
            .iter()
            .map(|spec| Servo {
                id: spec.id,
                role: spec.role,
                cal: Calibration {
                    sign: spec.sign,
                    zero_offset_rad: spec.zero_offset_rad,
                },
                name: format!("{} (id {})", spec.role, spec.id),
                reading: ServoReading {
                    present: 1,
                    ..Default::default()
                },
                present_rad: None,
                last_ticks: None,
                wheel_angle_rad: 0.0,
                goal_rad: 0.0,
                last_answer_ns: 0,
                torque_read: None,
                shutdown_logged: false,
            })
            .collect();
        Driver {
            bus,
            servos,
            units,
            torque_on: false,
            stale_after_ns: stale_after.as_nanos() as u64,
            readback_next: 0,
            watchdog_fed_ns: 0,
            yaw_i_gain: None,
            yaw_i_gain_joints: YawIntegralJoints::Braced,
            yaw_i_written: None,
            yaw_i_age: 0,
        }
    }

    /// The yaw servos' I gain (`[driver] yaw_i_gain`; None, a new driver's: each keeps its
    /// own) and which of them get it (`[driver] yaw_i_gain_joints`): `All`, written into every
    /// yaw servo at start-up; `Braced` (a new driver's), 0 into every one at start-up and then
    /// the gain into those the joint targets' `braced_yaw` bits name, 0 into the others, by one
    /// sync write in each cycle where the set changes.
    pub fn set_yaw_i_gain(&mut self, gain: Option<u16>, joints: YawIntegralJoints) {
        self.yaw_i_gain = gain;
        self.yaw_i_gain_joints = joints;
        self.yaw_i_written = None;
    }

    /// The register and width of a yaw servo's I gain, and `gain`'s bytes in it.
    fn i_gain_bytes(&self, gain: u16) -> (u16, Vec<u8>) {
        match self.bus.protocol {
            Protocol::V1 => (table::v1::I_GAIN as u16, vec![gain.min(254) as u8]),
            Protocol::V2 => (table::v2::POSITION_I_GAIN, gain.to_le_bytes().to_vec()),
        }
    }

    /// With the gain going to braced yaw servos only: writes it into the yaw servos `braced`
    /// names and 0 into the others where that differs from what was last written (one sync
    /// write, no replies; a bus error leaves the set unknown, so the next cycle writes all), and
    /// the whole set every [`I_GAIN_REFRESH_CYCLES`] cycles.
    fn write_braced_i_gains(&mut self, braced: u32) {
        let (Some(gain), YawIntegralJoints::Braced) = (self.yaw_i_gain, self.yaw_i_gain_joints)
        else {
            return;
        };
        let yaw_bits = self
            .servos
            .iter()
            .filter_map(|s| match s.role {
                Role::Yaw(i) => Some(1u32 << i),
                _ => None,
            })
            .fold(0, |a, b| a | b);
        let want = braced & yaw_bits;
        self.yaw_i_age += 1;
        if self.yaw_i_age >= I_GAIN_REFRESH_CYCLES {
            self.yaw_i_written = None;
        }
        let changed = match self.yaw_i_written {
            Some(had) if had == want => return,
            Some(had) => had ^ want,
            None => yaw_bits,
        };
        let items: Vec<(u8, Vec<u8>)> = self
            .servos
            .iter()
            .filter_map(|s| match s.role {
                Role::Yaw(i) if changed & (1 << i) != 0 => {
                    let g = if want & (1 << i) != 0 { gain } else { 0 };
                    Some((s.id, self.i_gain_bytes(g).1))
                }
                _ => None,
            })
            .collect();
        let (addr, bytes) = self.i_gain_bytes(0);
        let refs: Vec<(u8, &[u8])> = items.iter().map(|(i, d)| (*i, d.as_slice())).collect();
        if changed == yaw_bits {
            self.yaw_i_age = 0;
        }
        self.yaw_i_written = self
            .bus
            .sync_write(addr, bytes.len() as u16, &refs)
            .is_ok()
            .then_some(want);
    }

    /// Busy-poll the bus for replies (see [`Bus::spin`]).
    pub fn set_spin(&mut self, spin: bool) {
        self.bus.spin = spin;
    }

    /// The bus's counters.
    pub fn stats(&self) -> &pipesnake_dynamixel::bus::Stats {
        &self.bus.stats
    }

    fn is_wheel(s: &Servo) -> bool {
        s.role.is_wheel()
    }

    /// Pings, checks and configures every servo, then reads where each is.
    pub fn startup(&mut self) -> Result<(), StartupError> {
        let mut missing = vec![];
        for s in &self.servos {
            // Three tries: a single lost reply is a fault to count, not a missing servo.
            if retry(&mut self.bus, |b| b.ping(s.id)).is_err() {
                missing.push(s.name.clone());
            }
        }
        if !missing.is_empty() {
            return Err(StartupError::Missing(missing));
        }
        let protocol = self.bus.protocol;
        for i in 0..self.servos.len() {
            let (id, wheel, sname) = (
                self.servos[i].id,
                Self::is_wheel(&self.servos[i]),
                self.servos[i].name.clone(),
            );
            let cfg = |f: Fault| StartupError::Configure {
                servo: sname.clone(),
                fault: format!("{f:?}"),
            };
            let m = retry(&mut self.bus, |b| b.read(id, 0, 2)).map_err(cfg)?;
            let model = u16::from_le_bytes([m.params[0], m.params[1]]);
            let want = if protocol == Protocol::V1 {
                table::MODEL_MX64_V1
            } else {
                table::MODEL_MX64_V2
            };
            if model != want {
                return Err(StartupError::WrongModel {
                    servo: sname,
                    model,
                });
            }
            // Before any other write: hold where it is. A servo with torque on under a braced
            // robot keeps exactly what it is doing; one with torque off is told its own place.
            let (torque_addr, present_addr, present_len, goal_addr) = match (protocol, wheel) {
                (Protocol::V1, false) => (
                    table::v1::TORQUE_ENABLE as u16,
                    table::v1::PRESENT_POSITION as u16,
                    2,
                    table::v1::GOAL_POSITION as u16,
                ),
                (Protocol::V1, true) => (
                    table::v1::TORQUE_ENABLE as u16,
                    table::v1::PRESENT_POSITION as u16,
                    2,
                    table::v1::MOVING_SPEED as u16,
                ),
                (Protocol::V2, false) => (
                    table::v2::TORQUE_ENABLE,
                    table::v2::PRESENT_POSITION,
                    4,
                    table::v2::GOAL_POSITION,
                ),
                (Protocol::V2, true) => (
                    table::v2::TORQUE_ENABLE,
                    table::v2::PRESENT_POSITION,
                    4,
                    table::v2::GOAL_VELOCITY,
                ),
            };
            let torque_was_on = retry(&mut self.bus, |b| b.read(id, torque_addr, 1))
                .map_err(cfg)?
                .params
                .first()
                .is_some_and(|t| *t != 0);
            let present = retry(&mut self.bus, |b| b.read(id, present_addr, present_len))
                .map_err(cfg)?
                .params;
            let hold_here: Vec<u8> = match (protocol, wheel) {
                (_, true) => vec![0; present_len as usize],
                (_, false) => present.clone(),
            };
            if hold_here.len() == present_len as usize {
                retry(&mut self.bus, |b| b.write(id, goal_addr, &hold_here)).map_err(cfg)?;
            }
            tracing::debug!(servo = %sname, torque_was_on, "goal set to the present position");
            match protocol {
                Protocol::V1 => {
                    retry(&mut self.bus, |b| {
                        b.write(id, table::v1::RETURN_DELAY as u16, &[0])
                    })
                    .map_err(cfg)?;
                    // Full torque: the robot braces with it (eq. 13 assumes the stall torque).
                    retry(&mut self.bus, |b| {
                        b.write(id, table::v1::TORQUE_LIMIT as u16, &1023u16.to_le_bytes())
                    })
                    .map_err(cfg)?;
                    let ccw: u16 = if wheel { 0 } else { 4095 };
                    let limits = [0u16.to_le_bytes(), ccw.to_le_bytes()].concat();
                    retry(&mut self.bus, |b| {
                        b.write(id, table::v1::CW_ANGLE_LIMIT as u16, &limits)
                    })
                    .map_err(cfg)?;
                }
                Protocol::V2 => {
                    // Return delay and operating mode are EEPROM, locked while torque is on:
                    // torque goes off only for a servo where one of them must change.
                    let mode = if wheel { 1 } else { 3 };
                    let delay = retry(&mut self.bus, |b| b.read(id, table::v2::RETURN_DELAY, 1))
                        .map_err(cfg)?;
                    let op = retry(&mut self.bus, |b| b.read(id, table::v2::OPERATING_MODE, 1))
                        .map_err(cfg)?;
                    if delay.params.first() != Some(&0) || op.params.first() != Some(&mode) {
                        tracing::warn!(servo = %sname, torque_was_on, "torque off for a moment: the protocol locks return delay and operating mode while it is on");
                        retry(&mut self.bus, |b| {
                            b.write(id, table::v2::TORQUE_ENABLE, &[0])
                        })
                        .map_err(cfg)?;
                        retry(&mut self.bus, |b| {
                            b.write(id, table::v2::RETURN_DELAY, &[0])
                        })
                        .map_err(cfg)?;
                        retry(&mut self.bus, |b| {
                            b.write(id, table::v2::OPERATING_MODE, &[mode])
                        })
                        .map_err(cfg)?;
                        // A mode change resets the goals: hold here again, then torque back.
                        if hold_here.len() == present_len as usize {
                            retry(&mut self.bus, |b| b.write(id, goal_addr, &hold_here))
                                .map_err(cfg)?;
                        }
                        if torque_was_on {
                            retry(&mut self.bus, |b| {
                                b.write(id, table::v2::TORQUE_ENABLE, &[1])
                            })
                            .map_err(cfg)?;
                        }
                    }
                    // Full output: the robot braces with it (eq. 13 assumes the stall torque).
                    retry(&mut self.bus, |b| {
                        b.write(id, table::v2::GOAL_PWM, &table::v2::PWM_FULL.to_le_bytes())
                    })
                    .map_err(cfg)?;
                    // The servos stop if no packet reaches them for 100 ms. (The first
                    // servo's clock runs from here: a long start-up re-arms them all at the
                    // first cycle.)
                    if self.watchdog_fed_ns == 0 {
                        self.watchdog_fed_ns = pipesnake_types::monotonic_ns();
                    }
                    retry(&mut self.bus, |b| {
                        b.write(id, table::v2::BUS_WATCHDOG, &[WATCHDOG_20MS])
                    })
                    .map_err(cfg)?;
                }
            }
            // The yaw servos' integral term: without it a braced body's yaw joints give under
            // the wheels' sideways forces and the body twists round the pipe as it climbs.
            // Braced only: 0 into every one here, the gain into the braced ones by the cycles.
            if let (Some(gain), Role::Yaw(_)) = (self.yaw_i_gain, self.servos[i].role) {
                let gain = match self.yaw_i_gain_joints {
                    YawIntegralJoints::All => gain,
                    YawIntegralJoints::Braced => 0,
                };
                let (addr, bytes) = self.i_gain_bytes(gain);
                retry(&mut self.bus, |b| b.write(id, addr, &bytes)).map_err(cfg)?;
            }
        }

        // Where every servo is: the first cycle's goals. Three tries, as for the pings: a reply
        // lost on a busy bus is no missing servo.
        for _ in 0..3 {
            self.read_back(&[], pipesnake_types::monotonic_ns());
            if self.servos.iter().all(|s| s.last_answer_ns != 0) {
                break;
            }
        }
        let unread: Vec<String> = self
            .servos
            .iter()
            .filter(|s| s.last_answer_ns == 0)
            .map(|s| s.name.clone())
            .collect();
        if !unread.is_empty() {
            return Err(StartupError::Missing(unread));
        }
        Ok(())
    }

    fn torque(&mut self, on: bool) {
        let addr = match self.bus.protocol {
            Protocol::V1 => table::v1::TORQUE_ENABLE as u16,
            Protocol::V2 => table::v2::TORQUE_ENABLE,
        };
        let items: Vec<(u8, Vec<u8>)> =
            self.servos.iter().map(|s| (s.id, vec![on as u8])).collect();
        let refs: Vec<(u8, &[u8])> = items.iter().map(|(i, d)| (*i, d.as_slice())).collect();
        if self.bus.sync_write(addr, 1, &refs).is_ok() {
            self.torque_on = on;
            for s in &mut self.servos {
                s.torque_read = None;
            }
        }
    }

    /// One bus cycle at `now_ns` (the contract's [`ServoBackend::cycle`]).
    fn bus_cycle(&mut self, command: Command<'_>, now_ns: u64) -> ServoState {
        if !self.torque_on
            && self
                .servos
                .iter()
                .all(|s| s.present_rad.is_some() || Self::is_wheel(s))
        {
            // Torque on from the present positions, whatever the command: never limp.
            for s in &mut self.servos {
                s.goal_rad = s.present_rad.unwrap_or(0.0);
            }
            let goals = self.goals_packet();
            let _ = self.bus.send(&goals);
            self.torque(true);
        }
        if self.torque_on {
            for s in &mut self.servos {
                s.goal_rad = match (s.role, command) {
                    (Role::Yaw(i), Command::Track(t)) => t.yaw_rad[i],
                    (Role::Pitch(i), Command::Track(t)) => t.pitch_rad[i],
                    (Role::Wheel(i), Command::Track(t)) => t.wheel_rad_s[i],
                    // Safe state: hold where the joint is (its last goal), stop the wheel.
                    (Role::Wheel(_), Command::Hold(_)) => 0.0,
                    (_, Command::Hold(_)) => s.goal_rad,
                };
            }
        }
        let goals = if self.torque_on {
            self.goals_packet()
        } else {
            Vec::new()
        };
        self.feed_watchdogs();
        if let (true, Command::Track(t)) = (self.torque_on, command) {
            self.write_braced_i_gains(t.braced_yaw);
        }
        self.read_back(&goals, now_ns);
        if self.torque_on {
            self.check_torque(now_ns);
        }
        let mut st = ServoState {
            units: self.units as u32,
            safe_state: matches!(command, Command::Hold(_)) as u8,
            backend: Backend::Dynamixel as u8,
            ..Default::default()
        };
        if let Command::Track(t) = command {
            st.header.tick = t.header.tick;
            st.header.origin_stamp_ns = t.header.origin_stamp_ns;
        }
        if !goals.is_empty() {
            st.command_written_ns = self.bus.last_sent_ns;
        }
        for s in &mut self.servos {
            let mut r = s.reading;
            r.torque_on = s.torque_read.unwrap_or(self.torque_on) as u8;
            r.age_ns = now_ns.saturating_sub(s.last_answer_ns);
            r.stale = (s.last_answer_ns == 0 || r.age_ns > self.stale_after_ns) as u8;
            if r.stale == 1 && s.reading.stale == 0 && s.last_answer_ns != 0 {
                tracing::warn!(servo = %s.name, age_ms = r.age_ns / 1_000_000, faults = r.faults, "servo stopped answering: stale");
            }
            s.reading.stale = r.stale;
            match s.role {
                Role::Yaw(i) => st.yaw[i] = r,
                Role::Pitch(i) => st.pitch[i] = r,
                Role::Wheel(i) => st.wheel[i] = r,
            }
        }
        st
    }

    /// On 2.0, before this cycle's packets: if the last cycle's were longer ago than
    /// [`WATCHDOG_REARM_AFTER_NS`], every servo's bus watchdog is cleared and armed again (two
    /// sync writes, no replies), so that this cycle's goals are taken.
    fn feed_watchdogs(&mut self) {
        if self.bus.protocol != Protocol::V2 || self.watchdog_fed_ns == 0 {
            return;
        }
        let now = pipesnake_types::monotonic_ns();
        let gap_ns = now.saturating_sub(self.watchdog_fed_ns);
        if gap_ns >= WATCHDOG_REARM_AFTER_NS {
            let ids: Vec<u8> = self.servos.iter().map(|s| s.id).collect();
            let rearmed = [0, WATCHDOG_20MS].into_iter().all(|v| {
                let items: Vec<(u8, &[u8])> = ids
                    .iter()
                    .map(|&id| (id, std::slice::from_ref(&v)))
                    .collect();
                self.bus
                    .sync_write(table::v2::BUS_WATCHDOG, 1, &items)
                    .is_ok()
            });
            tracing::warn!(
                gap_ms = gap_ns / 1_000_000,
                rearmed,
                "no packet to the servos for longer than their bus watchdog allows: watchdogs cleared and armed again before the goals"
            );
        }
        self.watchdog_fed_ns = now;
    }

    /// Clears and arms again one 2.0 servo's fired bus watchdog.
    fn rearm_watchdog(&mut self, id: u8) -> bool {
        let cleared = self.bus.write(id, table::v2::BUS_WATCHDOG, &[0]).is_ok();
        cleared
            && self
                .bus
                .write(id, table::v2::BUS_WATCHDOG, &[WATCHDOG_20MS])
                .is_ok()
    }

    /// Reads back torque enable: from the servo whose turn it is, and from every servo whose
    /// last status carried error bits (an alarm shutdown switches torque off). A servo found
    /// with torque off is a named fault; on 2.0 its hardware error status says why. On 2.0 the
    /// same request reads its bus watchdog: one found fired (it refuses goals) is re-armed and
    /// said.
    fn check_torque(&mut self, now_ns: u64) {
        let n = self.servos.len();
        if n == 0 {
            return;
        }
        let turn = self.readback_next % n;
        self.readback_next = (turn + 1) % n;
        let (addr, protocol) = match self.bus.protocol {
            Protocol::V1 => (table::v1::TORQUE_ENABLE as u16, Protocol::V1),
            Protocol::V2 => (table::v2::TORQUE_ENABLE, Protocol::V2),
        };
        for i in 0..n {
            let s = &self.servos[i];
            let fresh = s.last_answer_ns == now_ns;
            if !(fresh && (i == turn || s.reading.error_bits != 0)) {
                continue;
            }
            let id = s.id;
            let len = match protocol {
                Protocol::V1 => 1,
                Protocol::V2 => V2_CHECK_BYTES,
            };
            let Ok(status) = self.bus.read(id, addr, len) else {
                self.servos[i].reading.faults += 1;
                continue;
            };
            if status.params.len() != len as usize {
                self.servos[i].reading.faults += 1;
                continue;
            }
            let torque = status.params[0];
            if protocol == Protocol::V2 && status.params[len as usize - 1] == WATCHDOG_FIRED {
                let rearmed = self.rearm_watchdog(id);
                self.servos[i].reading.faults += 1;
                tracing::warn!(servo = %self.servos[i].name, rearmed, "its bus watchdog had fired (it refused goals): cleared and armed again");
            }
            let on = torque != 0;
            let cause =
                if !on && protocol == Protocol::V2 && status.error & table::v2::ERR_ALERT != 0 {
                    self.bus
                        .read(id, table::v2::HARDWARE_ERROR, 1)
                        .ok()
                        .and_then(|h| h.params.first().copied())
                } else {
                    None
                };
            let s = &mut self.servos[i];
            s.torque_read = Some(on);
            if !on && !s.shutdown_logged {
                s.shutdown_logged = true;
                s.reading.faults += 1;
                tracing::error!(
                    servo = %s.name,
                    error_bits = status.error,
                    hardware_error = cause,
                    "the servo shut itself down: torque off (overload, overheating or voltage); it needs a reboot"
                );
            } else if on {
                s.shutdown_logged = false;
            }
        }
    }

    fn goals_packet(&self) -> Vec<u8> {
        match self.bus.protocol {
            Protocol::V1 => {
                let data: Vec<(u8, [u8; 4])> = self
                    .servos
                    .iter()
                    .map(|s| {
                        let (pos, speed) = if Self::is_wheel(s) {
                            (0u16, s.cal.v1_wheel_speed(s.goal_rad))
                        } else {
                            (s.cal.ticks(s.goal_rad), 0u16)
                        };
                        let mut b = [0u8; 4];
                        b[..2].copy_from_slice(&pos.to_le_bytes());
                        b[2..].copy_from_slice(&speed.to_le_bytes());
                        (s.id, b)
                    })
                    .collect();
                let items: Vec<(u8, &[u8])> =
                    data.iter().map(|(i, b)| (*i, b.as_slice())).collect();
                pipesnake_dynamixel::protocol::v1::sync_write(table::v1::GOAL_POSITION, 4, &items)
            }
            Protocol::V2 => {
                let data: Vec<(u8, u16, [u8; 4])> = self
                    .servos
                    .iter()
                    .map(|s| {
                        if Self::is_wheel(s) {
                            (
                                s.id,
                                table::v2::GOAL_VELOCITY,
                                s.cal.v2_velocity(s.goal_rad).to_le_bytes(),
                            )
                        } else {
                            (
                                s.id,
                                table::v2::GOAL_POSITION,
                                (s.cal.ticks(s.goal_rad) as i32).to_le_bytes(),
                            )
                        }
                    })
                    .collect();
                let items: Vec<(u8, u16, &[u8])> = data
                    .iter()
                    .map(|(i, a, b)| (*i, *a, b.as_slice()))
                    .collect();
                pipesnake_dynamixel::protocol::v2::bulk_write(&items)
            }
        }
    }

    fn read_back(&mut self, goals: &[u8], now_ns: u64) {
        let ids: Vec<u8> = self.servos.iter().map(|s| s.id).collect();
        let protocol = self.bus.protocol;
        let replies = match protocol {
            Protocol::V1 => {
                self.bus
                    .read_many_after(goals, table::v1::PRESENT_POSITION as u16, 6, &ids)
            }
            Protocol::V2 => self
                .bus
                .read_many_after(goals, table::v2::PRESENT_CURRENT, 10, &ids),
        };
        let mut rearm = vec![];
        for (s, r) in self.servos.iter_mut().zip(replies) {
            match r {
                Ok(status) => {
                    let p = &status.params;
                    let (ticks, speed, load) = match protocol {
                        Protocol::V1 if p.len() >= 6 => {
                            let pos = u16::from_le_bytes([p[0], p[1]]) as i64;
                            let spd = s.cal.v1_speed_rad_s(u16::from_le_bytes([p[2], p[3]]));
                            let raw = u16::from_le_bytes([p[4], p[5]]);
                            // Bit 10 set: load in the clockwise (negative raw) direction.
                            let load = s.cal.sign * (raw & 0x3FF) as f64 / table::V1_LOAD_FULL
                                * if raw & 0x400 != 0 { -1.0 } else { 1.0 };
                            (pos, spd, load)
                        }
                        Protocol::V2 if p.len() >= 10 => {
                            let cur = s.cal.sign
                                * i16::from_le_bytes([p[0], p[1]]) as f64
                                * table::V2_CURRENT_A
                                / table::STALL_CURRENT_A;
                            let vel = s
                                .cal
                                .v2_speed_rad_s(i32::from_le_bytes([p[2], p[3], p[4], p[5]]));
                            let pos = i32::from_le_bytes([p[6], p[7], p[8], p[9]]) as i64;
                            (pos, vel, cur)
                        }
                        _ => {
                            s.reading.faults += 1;
                            continue;
                        }
                    };
                    s.reading.position_rad = if Self::is_wheel(s) {
                        // Accumulate across turns: between two readings a wheel turns far less
                        // than half a turn (8.2 rad/s at most: 0.08 rad in 10 ms).
                        let step = match s.last_ticks {
                            Some(last) => (ticks - last + 2048).rem_euclid(4096) - 2048,
                            None => 0,
                        };
                        s.last_ticks = Some(ticks);
                        s.wheel_angle_rad += s.cal.sign * step as f64 * table::RAD_PER_TICK;
                        s.wheel_angle_rad
                    } else {
                        s.cal.angle_rad(ticks)
                    };
                    s.reading.speed_rad_s = speed;
                    s.reading.load = load.clamp(-1.0, 1.0);
                    s.reading.error_bits = status.error;
                    if status.error != 0 {
                        s.reading.faults += 1;
                        tracing::warn!(servo = %s.name, error_bits = status.error, "servo reports an error");
                    }
                    if !Self::is_wheel(s) {
                        s.present_rad = Some(s.reading.position_rad);
                    }
                    if s.reading.stale != 0 && s.last_answer_ns != 0 {
                        tracing::warn!(servo = %s.name, "answers again");
                        if protocol == Protocol::V2 {
                            rearm.push(s.id);
                        }
                    }
                    s.last_answer_ns = now_ns;
                }
                Err(f) => {
                    s.reading.faults += 1;
                    tracing::debug!(servo = %s.name, ?f, "no reading");
                }
            }
        }
        // A fired bus watchdog refuses goals until it is written: clear it, arm it again.
        for id in rearm {
            if !self.rearm_watchdog(id) {
                tracing::warn!(id, "could not re-arm the bus watchdog");
            }
        }
    }
}

impl<P: Port> ServoBackend for Driver<P> {
    fn backend(&self) -> Backend {
        Backend::Dynamixel
    }

    fn start(&mut self) -> Result<(), BackendError> {
        self.startup().map_err(BackendError::from)
    }

    fn cycle(&mut self, command: Command<'_>, now_ns: u64, _dt_s: f64) -> ServoState {
        self.bus_cycle(command, now_ns)
    }

    fn faults(&self) -> u64 {
        self.bus.stats.timeouts + self.bus.stats.corrupt
    }
}
