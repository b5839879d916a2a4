//! Bringing up a robot's servos: what `pipesnake dxl check`, `wiggle` and `calibrate` do, as
//! library calls over any [`Port`] so the real bus and the emulator are driven alike.
//!
//! * [`inspect`] reads what a servo says of itself (model, firmware, baud rate, return delay,
//!   mode, limits, voltage, temperature, errors, position) and [`findings`] compares it with its
//!   configured role, each difference with the command that fixes it. A servo that does not
//!   answer is looked for at the other common rates and the other protocol ([`find_elsewhere`]).
//! * [`time_bus`] measures the round trip of one transaction and of one whole control cycle
//!   (the driver's SYNC_WRITE + read of every servo) against the wire-limited figure.
//! * [`nudge`] turns one joint a few degrees and back, or one wheel a quarter turn, at low speed
//!   and output, and measures that it moved (the direction is the operator's to judge: nothing on
//!   the bus knows which way the link went).
//! * [`zero_offset`] is the calibration of a joint laid straight: the angle its present ticks
//!   read as must be 0.

use crate::bus::{Bus, Fault, Port};
use crate::table::{self, baud_of_register, Calibration, Protocol, RAD_PER_TICK};
use pipesnake_types::config::{Limits, ServoSpec};
use std::time::{Duration, Instant};

/// What a servo says of itself.
#[derive(Debug, Clone, PartialEq)]
pub struct Inspection {
    /// Model number.
    pub model: u16,
    /// Firmware version.
    pub firmware: u8,
    /// Baud-rate register.
    pub baud_register: u8,
    /// Return delay register (2 µs units).
    pub return_delay: u8,
    /// 2.0: operating mode (1 velocity, 3 position, 4 extended); 1.0: 1 when both angle limits
    /// are 0 (wheel mode), else 3.
    pub mode: u8,
    /// Its own position limits, ticks (1.0: the CW/CCW angle limits).
    pub position_limits: (i32, i32),
    /// Input voltage, V.
    pub voltage_v: f64,
    /// Temperature, °C.
    pub temperature_c: u8,
    /// Torque enable.
    pub torque_on: bool,
    /// Error bits of its status packets.
    pub error_bits: u8,
    /// 2.0: its hardware error status.
    pub hardware_error: u8,
    /// Present position, ticks.
    pub position_ticks: i32,
}

/// One register read (with the retries a lost reply deserves). After a retry the reply to the
/// attempt that timed out may still be on its way (or the one to the retry, when the late one
/// was taken for it): it is let in and dropped before the next request, which would read it as
/// its own.
fn read<P: Port>(bus: &mut Bus<P>, id: u8, addr: u16, len: u16) -> Result<Vec<u8>, Fault> {
    let mut last = Err(Fault::Timeout);
    let mut attempts = 0;
    for _ in 0..3 {
        attempts += 1;
        last = bus.read(id, addr, len);
        if last.is_ok() {
            break;
        }
    }
    if attempts > 1 {
        bus.discard_input(Duration::from_micros(bus.margin_us));
    }
    let s = last?;
    if s.params.len() != len as usize {
        return Err(Fault::Timeout);
    }
    Ok(s.params)
}

fn le_i32(b: &[u8]) -> i32 {
    let mut x = [0u8; 4];
    x[..b.len().min(4)].copy_from_slice(&b[..b.len().min(4)]);
    i32::from_le_bytes(x)
}

/// Reads a servo's [`Inspection`].
pub fn inspect<P: Port>(bus: &mut Bus<P>, id: u8) -> Result<Inspection, Fault> {
    let mut ping = Err(Fault::Timeout);
    for _ in 0..3 {
        ping = bus.ping(id);
        if ping.is_ok() {
            break;
        }
    }
    let status = ping?;
    match bus.protocol {
        Protocol::V1 => {
            use table::v1::*;
            let head = read(bus, id, 0, 10)?;
            let state = read(bus, id, TORQUE_ENABLE as u16, 1)?;
            let present = read(bus, id, PRESENT_POSITION as u16, 2)?;
            let power = read(bus, id, PRESENT_VOLTAGE as u16, 2)?;
            let cw = u16::from_le_bytes([head[6], head[7]]) as i32;
            let ccw = u16::from_le_bytes([head[8], head[9]]) as i32;
            Ok(Inspection {
                model: u16::from_le_bytes([head[0], head[1]]),
                firmware: head[FIRMWARE as usize],
                baud_register: head[BAUD_RATE as usize],
                return_delay: head[RETURN_DELAY as usize],
                mode: if cw == 0 && ccw == 0 { 1 } else { 3 },
                position_limits: (cw, ccw),
                voltage_v: power[0] as f64 * 0.1,
                temperature_c: power[1],
                torque_on: state[0] != 0,
                error_bits: status.error,
                hardware_error: 0,
                position_ticks: le_i32(&present),
            })
        }
        Protocol::V2 => {
            use table::v2::*;
            let model = read(bus, id, 0, 2)?;
            let eeprom = read(bus, id, FIRMWARE, 6)?;
            let limits = read(bus, id, MAX_POSITION_LIMIT, 8)?;
            let state = read(bus, id, TORQUE_ENABLE, 7)?;
            let present = read(bus, id, PRESENT_POSITION, 4)?;
            let power = read(bus, id, PRESENT_VOLTAGE, 3)?;
            Ok(Inspection {
                model: u16::from_le_bytes([model[0], model[1]]),
                firmware: eeprom[0],
                baud_register: eeprom[(BAUD_RATE - FIRMWARE) as usize],
                return_delay: eeprom[(RETURN_DELAY - FIRMWARE) as usize],
                mode: eeprom[(OPERATING_MODE - FIRMWARE) as usize],
                position_limits: (le_i32(&limits[4..8]), le_i32(&limits[0..4])),
                voltage_v: u16::from_le_bytes([power[0], power[1]]) as f64 * 0.1,
                temperature_c: power[2],
                torque_on: state[0] != 0,
                error_bits: status.error,
                hardware_error: state[(HARDWARE_ERROR - TORQUE_ENABLE) as usize],
                position_ticks: le_i32(&present),
            })
        }
    }
}

/// Input voltage a 14.8 V MX-64 robot runs on (the e-manual's range is 10–14.8 V nominal,
/// 11.1–14.8 recommended; above 16 V it is over-voltage), V.
pub const VOLTAGE_RANGE_V: (f64, f64) = (11.1, 16.0);

/// A servo this hot is near its 80 °C alarm, °C.
pub const HOT_C: u8 = 70;

/// Where the config's joint limits must lie inside the servo's own, rad: a goal the servo's
/// limits refuse is a joint that stops short without an error the driver sees.
fn joint_range(spec: &ServoSpec) -> Option<(f64, f64)> {
    match spec.limits {
        Some(Limits::Angle { min_rad, max_rad }) => Some((min_rad, max_rad)),
        _ => None,
    }
}

/// What differs between a servo and its configured role, each with how to fix it (empty: it
/// matches). `port`, `baud`, `protocol` are those of the bus, for the commands suggested.
pub fn findings(
    spec: &ServoSpec,
    i: &Inspection,
    protocol: Protocol,
    baud: u32,
    port: &str,
) -> Vec<String> {
    let mut out = vec![];
    let id = spec.id;
    let set = format!(
        "pipesnake dxl set --port {port} --baud {baud} --protocol {} --id {id}",
        protocol_number(protocol)
    );
    let want_model = match protocol {
        Protocol::V1 => table::MODEL_MX64_V1,
        Protocol::V2 => table::MODEL_MX64_V2,
    };
    if i.model != want_model {
        out.push(format!(
            "model {} is not an MX-64 on protocol {} ({want_model}): the driver refuses it; fit an MX-64 or flash its firmware (ROBOTIS Dynamixel Wizard)",
            i.model,
            protocol_number(protocol)
        ));
    }
    match baud_of_register(protocol, i.baud_register) {
        Some(b) if table::same_rate(b, baud) => {}
        other => out.push(format!(
            "baud-rate register {} selects {} while it answered at {baud} bps",
            i.baud_register,
            other.map_or("no rate".into(), |b| format!("{b} bps"))
        )),
    }
    let wheel = spec.role.is_wheel();
    let want_mode = if wheel { 1 } else { 3 };
    if protocol == Protocol::V2 && i.mode != want_mode {
        out.push(format!(
            "operating mode {} ({}), a {} needs {want_mode} ({}): the driver would switch its torque off at start-up to change it; fix it now, robot on its stand: {set} --mode {want_mode}",
            i.mode,
            mode_name(i.mode),
            if wheel { "wheel" } else { "joint" },
            mode_name(want_mode)
        ));
    }
    if let (Some((lo, hi)), Protocol::V2) = (joint_range(spec), protocol) {
        let cal = Calibration {
            sign: spec.sign,
            zero_offset_rad: spec.zero_offset_rad,
        };
        let (a, b) = (cal.ticks(lo) as i32, cal.ticks(hi) as i32);
        let (need_lo, need_hi) = (a.min(b), a.max(b));
        let (have_lo, have_hi) = i.position_limits;
        if need_lo < have_lo || need_hi > have_hi {
            out.push(format!(
                "its position limits {have_lo}..{have_hi} ticks refuse part of the config's {lo:.3}..{hi:.3} rad ({need_lo}..{need_hi} ticks): widen them (Dynamixel Wizard, addresses 48/52) or narrow min_rad/max_rad"
            ));
        }
    }
    if !(VOLTAGE_RANGE_V.0..=VOLTAGE_RANGE_V.1).contains(&i.voltage_v) {
        out.push(format!(
            "input voltage {:.1} V outside {:.1}–{:.1} V: check the supply and its cable (the braced robot's torque scales with it)",
            i.voltage_v, VOLTAGE_RANGE_V.0, VOLTAGE_RANGE_V.1
        ));
    }
    if i.temperature_c >= HOT_C {
        out.push(format!(
            "{} °C: near its 80 °C shutdown; let it cool, and check it is not fighting a load",
            i.temperature_c
        ));
    }
    if i.error_bits != 0 || i.hardware_error != 0 {
        out.push(format!(
            "in error (status bits {:#04x}, hardware error {:#04x}){}: reboot it (power cycle) and find the cause",
            i.error_bits,
            i.hardware_error,
            if i.torque_on { "" } else { ", torque off" }
        ));
    }
    out
}

fn protocol_number(p: Protocol) -> u8 {
    match p {
        Protocol::V1 => 1,
        Protocol::V2 => 2,
    }
}

/// A mode's name.
pub fn mode_name(mode: u8) -> &'static str {
    match mode {
        0 => "current",
        1 => "velocity",
        3 => "position",
        4 => "extended position",
        5 => "current-based position",
        16 => "PWM",
        _ => "unknown",
    }
}

/// Looks for servo `id` at the other common rates and the other protocol, with `open` giving a
/// bus at a rate and protocol: where it answers, if anywhere.
pub fn find_elsewhere<P: Port>(
    id: u8,
    skip: (u32, Protocol),
    mut open: impl FnMut(u32, Protocol) -> Option<Bus<P>>,
) -> Option<(u32, Protocol)> {
    for protocol in [skip.1, other(skip.1)] {
        for &baud in &table::COMMON_BAUDS {
            if (baud, protocol) == skip {
                continue;
            }
            let Some(mut bus) = open(baud, protocol) else {
                continue;
            };
            if (0..2).any(|_| bus.ping(id).is_ok()) {
                return Some((baud, protocol));
            }
        }
    }
    None
}

fn other(p: Protocol) -> Protocol {
    match p {
        Protocol::V1 => Protocol::V2,
        Protocol::V2 => Protocol::V1,
    }
}

/// Bus timing measured against the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct BusTiming {
    /// Median round trip of a PING, µs.
    pub ping_us: f64,
    /// Median round trip of one control cycle (goals to every servo, a read of every one), µs.
    pub cycle_us: f64,
    /// What the wire alone takes for that cycle at this baud, µs.
    pub wire_cycle_us: f64,
    /// Control rate the measured cycle allows, Hz.
    pub achievable_hz: f64,
    /// Control rate the wire alone allows, Hz.
    pub wire_limited_hz: f64,
    /// Transactions timed (pings and cycles).
    pub transactions: usize,
    /// Of those, how many lost a reply (left out of the medians).
    pub lost: usize,
}

/// Times `rounds` PINGs of `ids[0]` and `rounds` cycles of the driver's shape: a SYNC_WRITE of
/// goals that changes nothing (the goals are the present positions just read, wheels 0) and a
/// read of every servo's present position. A transaction that loses a reply is counted in
/// [`BusTiming::lost`] and left out of the medians; an error only when none got through.
pub fn time_bus<P: Port>(
    bus: &mut Bus<P>,
    ids: &[(u8, bool)],
    rounds: usize,
) -> Result<BusTiming, String> {
    let Some(&(first, _)) = ids.first() else {
        return Err("no servos to time".into());
    };
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut pings = vec![];
    let mut lost = 0;
    for _ in 0..rounds {
        let t = Instant::now();
        match bus.ping(first) {
            Ok(_) => pings.push(t.elapsed().as_secs_f64() * 1e6),
            Err(_) => lost += 1,
        }
    }
    if pings.is_empty() {
        return Err(format!(
            "timing: servo {first} answered none of {rounds} pings"
        ));
    }
    let (addr, len) = match bus.protocol {
        Protocol::V1 => (table::v1::PRESENT_POSITION as u16, 2u16),
        Protocol::V2 => (table::v2::PRESENT_POSITION, 4u16),
    };
    let only: Vec<u8> = ids.iter().map(|(id, _)| *id).collect();
    let mut cycles = vec![];
    let mut wire_bytes = 0;
    for _ in 0..rounds {
        let t = Instant::now();
        let replies = bus.read_many(addr, len, &only);
        if replies.iter().any(|r| r.is_err()) {
            lost += 1;
            continue;
        }
        let mut goals = vec![];
        for ((id, wheel), r) in ids.iter().zip(&replies) {
            let Ok(s) = r else {
                return Err(format!(
                    "timing: servo {id} did not answer the read ({r:?})"
                ));
            };
            let data = match (bus.protocol, wheel) {
                (_, true) => vec![0u8; len as usize],
                (_, false) => s.params.clone(),
            };
            goals.push((*id, data));
        }
        let sync = sync_write_of(bus.protocol, &goals, ids);
        bus.send(&sync).map_err(|f| format!("timing: {f:?}"))?;
        cycles.push(t.elapsed().as_secs_f64() * 1e6);
        let request = read_request(bus.protocol, addr, len, &only).len();
        wire_bytes = sync.len() + request + only.len() * status_bytes(bus.protocol, len as usize);
    }
    if cycles.is_empty() {
        return Err(format!(
            "timing: none of {rounds} control cycles got every reply"
        ));
    }
    let wire_cycle_us = bus.wire_us(wire_bytes) as f64;
    let cycle_us = median(cycles);
    Ok(BusTiming {
        ping_us: median(pings),
        cycle_us,
        wire_cycle_us,
        achievable_hz: 1e6 / cycle_us,
        wire_limited_hz: 1e6 / wire_cycle_us,
        transactions: 2 * rounds,
        lost,
    })
}

/// The SYNC_WRITE of goal positions (joints) and goal speeds (wheels, 0) for `goals`.
fn sync_write_of(protocol: Protocol, goals: &[(u8, Vec<u8>)], ids: &[(u8, bool)]) -> Vec<u8> {
    use crate::protocol::{v1 as p1, v2 as p2};
    match protocol {
        Protocol::V1 => {
            // Goal position and moving speed, 4 bytes: wheels in wheel mode take the speed.
            let data: Vec<(u8, [u8; 4])> = goals
                .iter()
                .zip(ids)
                .map(|((id, d), (_, wheel))| {
                    let mut b = [0u8; 4];
                    if !wheel {
                        b[..2].copy_from_slice(&d[..2]);
                    }
                    (*id, b)
                })
                .collect();
            let items: Vec<(u8, &[u8])> = data.iter().map(|(id, b)| (*id, &b[..])).collect();
            p1::sync_write(table::v1::GOAL_POSITION, 4, &items)
        }
        Protocol::V2 => {
            let items: Vec<(u8, &[u8])> = goals
                .iter()
                .zip(ids)
                .filter(|(_, (_, wheel))| !wheel)
                .map(|((id, d), _)| (*id, &d[..]))
                .collect();
            p2::sync_write(table::v2::GOAL_POSITION, 4, &items)
        }
    }
}

/// The packet [`Bus::read_many`] sends.
fn read_request(protocol: Protocol, addr: u16, len: u16, ids: &[u8]) -> Vec<u8> {
    use crate::protocol::{v1 as p1, v2 as p2};
    match protocol {
        Protocol::V1 => {
            let items: Vec<(u8, u8, u8)> =
                ids.iter().map(|&id| (id, addr as u8, len as u8)).collect();
            p1::bulk_read(&items)
        }
        Protocol::V2 => p2::sync_read(addr, len, ids),
    }
}

fn status_bytes(protocol: Protocol, params: usize) -> usize {
    match protocol {
        Protocol::V1 => 6 + params,
        Protocol::V2 => 11 + params,
    }
}

/// How far [`nudge`] turns a joint, rad (5°).
pub const NUDGE_RAD: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// Joint speed while nudging, rad/s (about 5 rpm).
pub const NUDGE_SPEED_RAD_S: f64 = 0.5;

/// Output while nudging: 30 % of full.
pub const NUDGE_OUTPUT: f64 = 0.3;

/// What a nudge measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nudge {
    /// Present position before, ticks.
    pub start_ticks: i32,
    /// The farthest it got toward the nudge, ticks, signed in the servo's own ticks.
    pub moved_ticks: i32,
    /// The goal it was given, ticks from the start.
    pub asked_ticks: i32,
    /// Where it ended, ticks from the start (a joint comes back: about 0).
    pub end_offset_ticks: i32,
}

/// Turns servo `spec` a little in the joint's positive direction and back (a joint: by
/// [`NUDGE_RAD`] at [`NUDGE_SPEED_RAD_S`]; a wheel: a quarter turn forward at that speed), at
/// [`NUDGE_OUTPUT`] of full output, torque on; restores full output and the speed limit after.
/// `sleep` lets time pass (the wall clock on a real bus).
pub fn nudge<P: Port>(
    bus: &mut Bus<P>,
    spec: &ServoSpec,
    mut sleep: impl FnMut(Duration),
) -> Result<Nudge, String> {
    let id = spec.id;
    let err = |what: &str, f: Fault| format!("{}: {what}: {f:?}", spec.role);
    let cal = Calibration {
        sign: spec.sign,
        zero_offset_rad: spec.zero_offset_rad,
    };
    let wheel = spec.role.is_wheel();
    let protocol = bus.protocol;
    let present = |bus: &mut Bus<P>| -> Result<i32, String> {
        let (addr, len) = match protocol {
            Protocol::V1 => (table::v1::PRESENT_POSITION as u16, 2),
            Protocol::V2 => (table::v2::PRESENT_POSITION, 4),
        };
        again(|| read(bus, id, addr, len))
            .map(|b| le_i32(&b))
            .map_err(|f| err("present position", f))
    };
    let start = present(bus)?;
    // Low output and a slow profile first, then torque on holding where it is.
    match protocol {
        Protocol::V1 => {
            use table::v1::*;
            let limit = ((NUDGE_OUTPUT * 1023.0) as u16).to_le_bytes();
            again(|| bus.write(id, TORQUE_LIMIT as u16, &limit))
                .map_err(|f| err("torque limit", f))?;
            if !wheel {
                let speed = ((NUDGE_SPEED_RAD_S / table::V1_SPEED_RAD_S).round() as u16).max(1);
                again(|| bus.write(id, MOVING_SPEED as u16, &speed.to_le_bytes()))
                    .map_err(|f| err("moving speed", f))?;
                again(|| bus.write(id, GOAL_POSITION as u16, &(start as u16).to_le_bytes()))
                    .map_err(|f| err("goal", f))?;
            } else {
                again(|| bus.write(id, MOVING_SPEED as u16, &[0, 0]))
                    .map_err(|f| err("moving speed", f))?;
            }
            again(|| bus.write(id, TORQUE_ENABLE as u16, &[1])).map_err(|f| err("torque on", f))?;
        }
        Protocol::V2 => {
            use table::v2::*;
            let pwm = ((NUDGE_OUTPUT * PWM_FULL as f64) as u16).to_le_bytes();
            again(|| bus.write(id, GOAL_PWM, &pwm)).map_err(|f| err("goal PWM", f))?;
            if !wheel {
                let v = ((NUDGE_SPEED_RAD_S / table::V2_VELOCITY_RAD_S).round() as i32).max(1);
                again(|| bus.write(id, PROFILE_VELOCITY, &v.to_le_bytes()))
                    .map_err(|f| err("profile velocity", f))?;
                again(|| bus.write(id, GOAL_POSITION, &start.to_le_bytes()))
                    .map_err(|f| err("goal", f))?;
            } else {
                again(|| bus.write(id, GOAL_VELOCITY, &0i32.to_le_bytes()))
                    .map_err(|f| err("goal velocity", f))?;
            }
            again(|| bus.write(id, TORQUE_ENABLE, &[1])).map_err(|f| err("torque on", f))?;
        }
    }
    let step = Duration::from_millis(20);
    let mut farthest = 0i32;
    let asked;
    let mut track = |bus: &mut Bus<P>, toward: i32| -> Result<(), String> {
        let now = present(bus)? - start;
        if now.signum() == toward.signum() && now.abs() > farthest.abs() {
            farthest = now;
        }
        Ok(())
    };
    if wheel {
        // A quarter turn forward: ω > 0 for the time it takes.
        let t = Duration::from_secs_f64(std::f64::consts::FRAC_PI_2 / NUDGE_SPEED_RAD_S);
        asked = (spec.sign * 1024.0) as i32;
        write_wheel(bus, id, &cal, NUDGE_SPEED_RAD_S).map_err(|f| err("wheel speed", f))?;
        let t0 = Instant::now();
        while t0.elapsed() < t {
            sleep(step);
            track(bus, asked)?;
        }
        write_wheel(bus, id, &cal, 0.0).map_err(|f| err("wheel stop", f))?;
    } else {
        let here = cal.angle_rad(start as i64);
        let goal = cal.ticks(here + NUDGE_RAD) as i32;
        asked = goal - start;
        let t = Duration::from_secs_f64(NUDGE_RAD / NUDGE_SPEED_RAD_S * 1.5 + 0.2);
        write_goal(bus, id, goal).map_err(|f| err("goal", f))?;
        let t0 = Instant::now();
        while t0.elapsed() < t {
            sleep(step);
            track(bus, asked)?;
        }
        write_goal(bus, id, start).map_err(|f| err("goal back", f))?;
        let t0 = Instant::now();
        while t0.elapsed() < t {
            sleep(step);
        }
    }
    let end = present(bus)? - start;
    // Full output and no speed limit again: what the driver runs with.
    match protocol {
        Protocol::V1 => {
            use table::v1::*;
            again(|| bus.write(id, TORQUE_LIMIT as u16, &1023u16.to_le_bytes()))
                .map_err(|f| err("torque limit", f))?;
            if !wheel {
                again(|| bus.write(id, MOVING_SPEED as u16, &[0, 0]))
                    .map_err(|f| err("moving speed", f))?;
            }
        }
        Protocol::V2 => {
            use table::v2::*;
            again(|| bus.write(id, GOAL_PWM, &PWM_FULL.to_le_bytes()))
                .map_err(|f| err("goal PWM", f))?;
            if !wheel {
                again(|| bus.write(id, PROFILE_VELOCITY, &0i32.to_le_bytes()))
                    .map_err(|f| err("profile velocity", f))?;
            }
        }
    }
    Ok(Nudge {
        start_ticks: start,
        moved_ticks: farthest,
        asked_ticks: asked,
        end_offset_ticks: end,
    })
}

/// Asks again, up to [`WRITE_ATTEMPTS`] times in all, when a reply is lost or garbled: every
/// request of a nudge is idempotent (a write of the same value, a read), and one lost reply on
/// a busy bus is no reason to stop half way — least of all before the write that stops a wheel
/// or brings a joint back. A port that failed is not asked again. The attempts are
/// [`AGAIN_PAUSE`] apart: what loses a reply is often a stall of tens of milliseconds (a USB
/// adapter, a loaded host; CI saw a freshly started emulator miss three back-to-back writes).
fn again<T>(mut request: impl FnMut() -> Result<T, Fault>) -> Result<T, Fault> {
    let mut last = Fault::Timeout;
    for attempt in 0..WRITE_ATTEMPTS {
        if attempt > 0 {
            std::thread::sleep(AGAIN_PAUSE);
        }
        match request() {
            Ok(v) => return Ok(v),
            Err(f @ (Fault::Timeout | Fault::Corrupt(_))) => last = f,
            Err(f) => return Err(f),
        }
    }
    Err(last)
}

/// Requests of a nudge asked at most this many times (see [`again`]).
pub const WRITE_ATTEMPTS: usize = 3;

/// The pause before a nudge's request is asked again (see [`again`]).
pub const AGAIN_PAUSE: Duration = Duration::from_millis(25);

fn write_goal<P: Port>(bus: &mut Bus<P>, id: u8, ticks: i32) -> Result<(), Fault> {
    again(|| match bus.protocol {
        Protocol::V1 => bus
            .write(
                id,
                table::v1::GOAL_POSITION as u16,
                &(ticks.clamp(0, 4095) as u16).to_le_bytes(),
            )
            .map(|_| ()),
        Protocol::V2 => bus
            .write(id, table::v2::GOAL_POSITION, &ticks.to_le_bytes())
            .map(|_| ()),
    })
}

fn write_wheel<P: Port>(
    bus: &mut Bus<P>,
    id: u8,
    cal: &Calibration,
    speed_rad_s: f64,
) -> Result<(), Fault> {
    again(|| match bus.protocol {
        Protocol::V1 => bus
            .write(
                id,
                table::v1::MOVING_SPEED as u16,
                &cal.v1_wheel_speed(speed_rad_s).to_le_bytes(),
            )
            .map(|_| ()),
        Protocol::V2 => bus
            .write(
                id,
                table::v2::GOAL_VELOCITY,
                &cal.v2_velocity(speed_rad_s).to_le_bytes(),
            )
            .map(|_| ()),
    })
}

/// A joint this far from straight by its present calibration is not laid straight: calibrating
/// it would write a wrong zero, rad (15°).
pub const STRAIGHT_TOLERANCE_RAD: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// The zero offset that makes `present_ticks` read as angle 0 for a joint with `sign` (the body
/// laid straight), rad: ticks = 2048 + sign · (0 − offset) / rad_per_tick.
pub fn zero_offset(sign: f64, present_ticks: i32) -> f64 {
    let offset = (2048.0 - present_ticks as f64) * RAD_PER_TICK * sign;
    // No −0 in a config a person reads.
    if offset == 0.0 {
        0.0
    } else {
        offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nudge_asks_again_when_replies_are_lost_and_still_brings_the_joint_back() {
        use crate::emulator::Emulator;
        use crate::mem::EmulatorPort;
        use pipesnake_types::config::Role;
        let mut emu = Emulator::new(Protocol::V1, &[1]);
        // Every third reply lost: without asking again the nudge stops at its third request,
        // the joint turned out and never brought back.
        emu.servos.get_mut(&1).unwrap().faults.drop_every = 3;
        let (port, handle) = EmulatorPort::new(emu);
        let mut bus = Bus::new(port, Protocol::V1, 1_000_000);
        let spec = ServoSpec {
            id: 1,
            role: Role::Yaw(0),
            sign: 1.0,
            zero_offset_rad: 0.0,
            limits: None,
        };
        let n = nudge(&mut bus, &spec, |d| {
            handle.advance(d.as_secs_f64());
            std::thread::sleep(d);
        })
        .unwrap();
        assert!(bus.stats.timeouts > 0, "no reply was lost: {:?}", bus.stats);
        assert!(n.moved_ticks > 0, "{n:?}");
        let emu = handle.lock();
        let table = &emu.servos[&1].table;
        let word = |a: u8| u16::from_le_bytes([table[a as usize], table[a as usize + 1]]);
        assert_eq!(
            word(table::v1::GOAL_POSITION) as i32,
            n.start_ticks,
            "brought back"
        );
        assert_eq!(word(table::v1::TORQUE_LIMIT), 1023, "full output again");
    }

    /// An emulator port whose reply to its `late`-th request arrives only as the next request
    /// goes out: after the bus's timeout, as a slow adapter or a loaded machine delivers it.
    struct LatePort {
        inner: crate::mem::EmulatorPort,
        late: usize,
        sent: usize,
        held: Vec<u8>,
        ready: Vec<u8>,
    }

    impl Port for LatePort {
        fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
            self.ready.append(&mut self.held);
            self.sent += 1;
            self.inner.send(bytes)?;
            if self.sent == self.late {
                let mut buf = [0u8; 1024];
                let n = self.inner.recv(&mut buf, Duration::ZERO)?;
                self.held.extend_from_slice(&buf[..n]);
            }
            Ok(())
        }

        fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
            if !self.ready.is_empty() {
                let n = buf.len().min(self.ready.len());
                buf[..n].copy_from_slice(&self.ready[..n]);
                self.ready.drain(..n);
                return Ok(n);
            }
            self.inner.recv(buf, timeout)
        }
    }

    #[test]
    fn a_late_reply_is_never_read_as_the_next_registers() {
        use crate::emulator::Emulator;
        // Protocol 1.0's inspection: ping, EEPROM head, torque, present position (2 bytes),
        // voltage and temperature (2 bytes). The position read's first reply comes late: the
        // retry takes it, and the retry's own reply is there when the voltage is asked for.
        let emu = Emulator::new(Protocol::V1, &[29]);
        let (inner, handle) = crate::mem::EmulatorPort::new(emu);
        let port = LatePort {
            inner,
            late: 4,
            sent: 0,
            held: vec![],
            ready: vec![],
        };
        let mut bus = Bus::new(port, Protocol::V1, 1_000_000);
        bus.margin_us = 200;
        let i = inspect(&mut bus, 29).unwrap();
        assert!(
            bus.stats.timeouts > 0,
            "no reply came late: {:?}",
            bus.stats
        );
        let table = handle.lock().servos[&29].table;
        assert_eq!(
            i.voltage_v,
            table[table::v1::PRESENT_VOLTAGE as usize] as f64 * 0.1
        );
        assert_eq!(
            i.temperature_c,
            table[table::v1::PRESENT_VOLTAGE as usize + 1]
        );
        assert!(i.voltage_v > 10.0, "{i:?}");
        assert!(bus.stats.discarded > 0, "the retry's reply was not dropped");
    }

    #[test]
    fn the_zero_offset_reads_the_straight_pose_as_zero() {
        for sign in [1.0, -1.0] {
            for ticks in [2048, 2100, 1990] {
                let cal = Calibration {
                    sign,
                    zero_offset_rad: zero_offset(sign, ticks),
                };
                assert!(cal.angle_rad(ticks as i64).abs() < 1e-12);
                assert_eq!(cal.ticks(0.0) as i32, ticks);
            }
        }
    }
}
