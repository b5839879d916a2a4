//! Set-up tools for a person with 31 new servos: `pipesnake dxl scan` finds every servo (id,
//! model, baud rate, protocol) and `pipesnake dxl set` gives one servo its id, baud rate and
//! return delay. New MX-64s all answer as id 1 at 57600 bps: connect them one at a time.

use anyhow::{anyhow, bail, Result};
use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::table::{self, Protocol};
use pipesnake_runtime::signals;
use pipesnake_types::config::StackConfig;
use std::path::Path;
use std::time::Duration;

/// The protocol of a `--protocol` flag.
fn protocol_of(protocol: u8) -> Result<Protocol, String> {
    match protocol {
        1 => Ok(Protocol::V1),
        2 => Ok(Protocol::V2),
        other => Err(format!("--protocol {other}: expected 1 or 2")),
    }
}

fn open(port: &Path, baud: u32, protocol: u8) -> Result<Bus<Box<dyn serialport::SerialPort>>> {
    let p = protocol_of(protocol).map_err(|e| anyhow!(e))?;
    let sp = serialport::new(port.to_string_lossy(), baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| anyhow!("opening {}: {e}", port.display()))?;
    Ok(Bus::new(sp, p, baud))
}

/// Times a scan asks an id before it counts it absent: one reply lost to noise or a late
/// reply on a busy host must not hide a servo (a late reply is discarded by id, never misread).
const SCAN_TRIES: usize = 3;

/// The first success of up to `tries` calls of `f`, or the last failure.
fn retried<T, E>(tries: usize, mut f: impl FnMut() -> Result<T, E>) -> Result<T, E> {
    let mut last = f();
    for _ in 1..tries {
        if last.is_ok() {
            break;
        }
        last = f();
    }
    last
}

/// Pings ids 0..=max_id at each baud and protocol; prints what answers.
pub fn scan(port: &Path, bauds: &[u32], protocols: &[u8], max_id: u8) -> Result<()> {
    let mut found = 0;
    for &protocol in protocols {
        for &baud in bauds {
            let mut bus = open(port, baud, protocol)?;
            bus.margin_us = 1_500;
            for id in 0..=max_id.min(252) {
                if retried(SCAN_TRIES, || bus.ping(id)).is_ok() {
                    let model = match retried(SCAN_TRIES, || bus.read(id, 0, 2)) {
                        Ok(s) if s.params.len() == 2 => {
                            let m = u16::from_le_bytes([s.params[0], s.params[1]]);
                            let name = match m {
                                table::MODEL_MX64_V1 | table::MODEL_MX64_V2 => "MX-64",
                                _ => "unknown model",
                            };
                            format!("model {m:4} ({name})")
                        }
                        Ok(s) => format!("model unreadable ({} bytes)", s.params.len()),
                        Err(f) => format!("model unreadable ({f:?})"),
                    };
                    println!("id {id:3}  {model}  protocol {protocol}  {baud} bps");
                    found += 1;
                }
            }
        }
    }
    println!("{found} servo(s) found");
    Ok(())
}

/// What `dxl set` writes (None: left as it is).
#[derive(Debug, Clone, Copy, Default)]
pub struct NewValues {
    /// Id.
    pub id: Option<u8>,
    /// Baud-rate register.
    pub baud_register: Option<u8>,
    /// Return delay register.
    pub return_delay: Option<u8>,
    /// Operating mode (2.0).
    pub mode: Option<u8>,
}

/// Writes a servo's operating mode, return delay, baud-rate register and id (in that order: the
/// id and the rate last, as the servo answers by them).
pub fn set(port: &Path, baud: u32, protocol: u8, id: u8, new: NewValues) -> Result<()> {
    let NewValues {
        id: new_id,
        baud_register,
        return_delay,
        mode,
    } = new;
    let mut bus = open(port, baud, protocol)?;
    // Each step is asked again on a lost reply, as a scan is (a write of the same value is
    // harmless twice); the rate and the id change what the servo answers to, so those two are
    // checked differently below.
    retried(SCAN_TRIES, || bus.ping(id)).map_err(|f| {
        anyhow!("servo {id} does not answer at {baud} bps, protocol {protocol}: {f:?}")
    })?;
    let (a_id, a_baud, a_delay) = match bus.protocol {
        Protocol::V1 => (
            table::v1::ID as u16,
            table::v1::BAUD_RATE as u16,
            table::v1::RETURN_DELAY as u16,
        ),
        Protocol::V2 => (table::v2::ID, table::v2::BAUD_RATE, table::v2::RETURN_DELAY),
    };
    if let Some(m) = mode {
        if bus.protocol != Protocol::V2 {
            bail!("--mode: protocol 1.0 has no operating mode (the angle limits make a wheel; the driver sets them)");
        }
        if ![1, 3, 4].contains(&m) {
            bail!("--mode {m}: expected 1 (velocity, wheels), 3 (position, joints) or 4 (extended position)");
        }
        // EEPROM: the servo takes it only with torque off.
        retried(SCAN_TRIES, || bus.write(id, table::v2::TORQUE_ENABLE, &[0]))
            .map_err(|f| anyhow!("torque off: {f:?}"))?;
        retried(SCAN_TRIES, || {
            bus.write(id, table::v2::OPERATING_MODE, &[m])
        })
        .map_err(|f| anyhow!("operating mode: {f:?}"))?;
        println!("id {id}: operating mode = {m} (torque off)");
    }
    if let Some(d) = return_delay {
        retried(SCAN_TRIES, || bus.write(id, a_delay, &[d]))
            .map_err(|f| anyhow!("return delay: {f:?}"))?;
        println!("id {id}: return delay register = {d}");
    }
    if let Some(b) = baud_register {
        // Not asked again: once the servo took the register it no longer hears this rate.
        bus.write(id, a_baud, &[b]).map_err(|f| {
            anyhow!("baud rate: {f:?} (the servo may have taken it: scan at the new rate)")
        })?;
        println!("id {id}: baud rate register = {b} (reconnect at the new rate)");
    }
    if let Some(n) = new_id {
        if n >= 253 {
            bail!("--new-id {n}: ids are 0..=252");
        }
        // A lost reply to the id write: the servo may answer by its new id already.
        retried(SCAN_TRIES, || {
            bus.write(id, a_id, &[n])
                .or_else(|f| bus.ping(n).map_err(|_| f))
        })
        .map_err(|f| anyhow!("id: {f:?} (neither id {id} nor id {n} answers)"))?;
        println!("id {id} -> {n}");
    }
    Ok(())
}

/// Parses `ID:drop=N,corrupt=N,error=BITS,delay_us=N`.
fn parse_fault(spec: &str) -> Result<(u8, pipesnake_dynamixel::emulator::Faults), String> {
    let bad = || format!("--fault {spec:?}: expected ID:drop=N,corrupt=N,error=BITS,delay_us=N");
    let (id, rest) = spec.split_once(':').ok_or_else(bad)?;
    let id: u8 = id.parse().map_err(|_| bad())?;
    let mut f = pipesnake_dynamixel::emulator::Faults::default();
    for kv in rest.split(',') {
        let (k, v) = kv.split_once('=').ok_or_else(bad)?;
        let num = |v: &str| -> Result<u32, String> {
            match v.strip_prefix("0x") {
                Some(h) => u32::from_str_radix(h, 16).map_err(|_| bad()),
                None => v.parse().map_err(|_| bad()),
            }
        };
        match k {
            "drop" => f.drop_every = num(v)?,
            "corrupt" => f.corrupt_every = num(v)?,
            "error" => f.error_bits = num(v)? as u8,
            "delay_us" => f.delay_us = num(v)?,
            _ => return Err(bad()),
        }
    }
    Ok((id, f))
}

/// `pipesnake dxl emulate`: a robot's worth of MX-64s on a pty linked at `link`, with `faults`
/// (`ID:drop=N,...`) injected, until interrupted; lines on stdin cut and restore the bus
/// (`cut`, `restore`) or shut a servo down (`shutdown ID`).
/// What is wrong with an emulated robot, as `dxl emulate` flags give it.
#[derive(Debug, Clone, Default)]
pub struct Misconfig {
    /// `ID:drop=N,...` faults.
    pub faults: Vec<String>,
    /// Servos it lacks.
    pub missing: Vec<u8>,
    /// `ID=BPS`: servos set to another rate.
    pub servo_baud: Vec<String>,
    /// `ID=MODE`: servos in another operating mode.
    pub mode: Vec<String>,
    /// `ID=TICKS`: servos not at their centre.
    pub position: Vec<String>,
    /// Servos mounted the other way round.
    pub reversed: Vec<u8>,
}

/// Parses `ID=VALUE` of flag `flag`.
fn id_value<T: std::str::FromStr>(flag: &str, spec: &str) -> Result<(u8, T), String> {
    let bad = || format!("--{flag} {spec:?}: expected ID=VALUE");
    let (id, v) = spec.split_once('=').ok_or_else(bad)?;
    Ok((
        id.parse().map_err(|_| bad())?,
        v.parse().map_err(|_| bad())?,
    ))
}

pub fn emulate(
    link: &Path,
    protocol: u8,
    modules: usize,
    wire_baud: Option<u32>,
    mis: &Misconfig,
) -> crate::failure::Result {
    use crate::failure::Failure;
    use pipesnake_dynamixel::emulator::Emulator;
    let parsed = mis
        .faults
        .iter()
        .map(|f| parse_fault(f))
        .collect::<Result<Vec<_>, String>>()
        .map_err(Failure::input)?;
    let bauds = mis
        .servo_baud
        .iter()
        .map(|s| id_value::<u32>("servo-baud", s))
        .collect::<Result<Vec<_>, String>>()
        .map_err(Failure::input)?;
    let modes = mis
        .mode
        .iter()
        .map(|s| id_value::<u8>("mode", s))
        .collect::<Result<Vec<_>, String>>()
        .map_err(Failure::input)?;
    let positions = mis
        .position
        .iter()
        .map(|s| id_value::<i32>("position", s))
        .collect::<Result<Vec<_>, String>>()
        .map_err(Failure::input)?;
    let protocol = protocol_of(protocol).map_err(Failure::input)?;
    let mut cfg = StackConfig::default();
    cfg.robot.modules = modules;
    cfg.robot.validate("--modules").map_err(Failure::input)?;
    let specs = cfg
        .driver
        .resolved("driver", cfg.robot.units())
        .map_err(Failure::input)?;
    let ids: Vec<u8> = specs
        .iter()
        .map(|s| s.id)
        .filter(|id| !mis.missing.contains(id))
        .collect();
    let mut emulator = Emulator::new(protocol, &ids);
    // A robot set up before: wheels in velocity (wheel) mode, as the driver leaves them.
    for s in specs.iter().filter(|s| s.role.is_wheel()) {
        if let Some(servo) = emulator.servos.get_mut(&s.id) {
            match protocol {
                Protocol::V1 => {
                    servo.table[table::v1::CCW_ANGLE_LIMIT as usize..][..2].copy_from_slice(&[0, 0])
                }
                Protocol::V2 => servo.table[table::v2::OPERATING_MODE as usize] = 1,
            }
        }
    }
    emulator.wire_baud = wire_baud;
    // A servo hears the line only at its own rate; 1 Mbps until the driver's side sets one.
    emulator.line_baud = Some(1_000_000);
    let no_servo =
        |flag: &str, id: u8| Failure::input(format!("--{flag}: no servo {id} on this robot"));
    for (id, f) in parsed {
        let servo = emulator
            .servos
            .get_mut(&id)
            .ok_or_else(|| no_servo("fault", id))?;
        servo.faults = f;
    }
    for (id, bps) in bauds {
        let reg = table::register_of_baud(protocol, bps).ok_or_else(|| {
            Failure::input(format!(
                "--servo-baud {id}={bps}: not a rate an MX-64 can be set to"
            ))
        })?;
        let addr = match protocol {
            Protocol::V1 => table::v1::BAUD_RATE as usize,
            Protocol::V2 => table::v2::BAUD_RATE as usize,
        };
        emulator
            .servos
            .get_mut(&id)
            .ok_or_else(|| no_servo("servo-baud", id))?
            .table[addr] = reg;
    }
    for (id, m) in modes {
        if protocol != Protocol::V2 {
            return Err(Failure::input("--mode: protocol 2.0 only"));
        }
        emulator
            .servos
            .get_mut(&id)
            .ok_or_else(|| no_servo("mode", id))?
            .table[table::v2::OPERATING_MODE as usize] = m;
    }
    for &id in &mis.reversed {
        emulator
            .servos
            .get_mut(&id)
            .ok_or_else(|| no_servo("reversed", id))?
            .reversed = true;
    }
    for (id, ticks) in positions {
        if !(0..4096).contains(&ticks) || !emulator.place(id, ticks, false) {
            return Err(Failure::input(format!(
                "--position {id}={ticks}: no such servo, or not 0..4095 ticks"
            )));
        }
    }
    let emu = std::sync::Arc::new(std::sync::Mutex::new(emulator));
    let dev = pipesnake_dynamixel::pty::serve(emu.clone(), Some(link))
        .map_err(|e| Failure::input(format!("--link {}: {e}", link.display())))?;
    println!(
        "{} MX-64s (protocol {:?}) on {} -> {}",
        ids.len(),
        protocol,
        link.display(),
        dev.display()
    );
    // Faults on command, one per line on stdin: what a test (or a person) does to the bus.
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::stdin().lock().lines() {
            let Ok(line) = line else { break };
            let mut e = match emu.lock() {
                Ok(e) => e,
                Err(_) => break,
            };
            let said = match line.split_whitespace().collect::<Vec<_>>().as_slice() {
                ["cut"] => {
                    e.cut = true;
                    "bus cut".to_string()
                }
                ["restore"] => {
                    e.cut = false;
                    "bus restored".to_string()
                }
                ["stats"] => format!(
                    "torque_off_writes {}",
                    e.servos.values().map(|s| s.torque_off_writes).sum::<u32>()
                ),
                ["watch", id] => match id.parse::<u8>().ok().and_then(|i| e.servos.get_mut(&i)) {
                    Some(s) => format!(
                        "servo {id} turned {}",
                        match s.watched() {
                            1 => "positive",
                            -1 => "negative",
                            _ => "not at all",
                        }
                    ),
                    None => format!("watch {id}: no such servo"),
                },
                ["shutdown", id] => match id.parse::<u8>() {
                    Ok(id) if e.shut_down(id) => format!("servo {id} shut down"),
                    _ => format!("shutdown {id}: no such servo"),
                },
                _ => format!("{line:?}: expected cut, restore, shutdown ID, watch ID or stats"),
            };
            println!("{said}");
        }
    });
    while !signals::terminating() {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Only our own link is removed (someone may have replaced it meanwhile).
    if std::fs::read_link(link).is_ok_and(|t| t == dev) {
        let _ = std::fs::remove_file(link);
    }
    Ok(())
}
