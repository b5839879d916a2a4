//! `pipesnake dxl check | wiggle | calibrate`: the first hour with a real robot on its stand, as
//! three commands over the bus of a stack config (`pipesnake_dynamixel::bringup` does the bus
//! work). `check` compares every configured servo with its role and times the bus; `wiggle`
//! moves each one a little and asks the person watching which way it went; `calibrate` records
//! each joint's zero with the robot laid straight. `wiggle --write` and `calibrate` edit the
//! config's `[[driver.servos]]` in place (comments kept, the old file saved as `.bak`).

use crate::failure::{Failure, Result};
use crate::flags::BusFlags;
use anyhow::anyhow;
use pipesnake_dynamixel::bringup;
use pipesnake_dynamixel::bus::{Bus, Fault, Port};
use pipesnake_dynamixel::table::{self, Calibration, Protocol};
use pipesnake_types::config::{Limits, Role, ServoSpec, StackConfig};
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The config, its servos, and the bus they are on.
struct Setup {
    config: StackConfig,
    specs: Vec<ServoSpec>,
    port: PathBuf,
    baud: u32,
    protocol: Protocol,
}

fn setup(config: &Path, bus: &BusFlags) -> Result<Setup> {
    let mut c = StackConfig::load(config).map_err(Failure::input)?;
    if let Some(p) = &bus.port {
        c.driver.port = p.clone();
    }
    if let Some(b) = bus.baud {
        c.driver.baud = b;
    }
    if let Some(p) = bus.protocol {
        c.driver.protocol = p;
    }
    c.validate()
        .map_err(|e| Failure::input(format!("--port/--baud/--protocol: {e}")))?;
    let specs = c
        .driver
        .resolved("driver", c.robot.units())
        .map_err(Failure::input)?;
    let protocol = match c.driver.protocol {
        1 => Protocol::V1,
        _ => Protocol::V2,
    };
    Ok(Setup {
        port: c.driver.port.clone(),
        baud: c.driver.baud,
        protocol,
        specs,
        config: c,
    })
}

fn open(
    port: &Path,
    baud: u32,
    protocol: Protocol,
) -> Result<Bus<Box<dyn serialport::SerialPort>>> {
    let sp = serialport::new(port.to_string_lossy(), baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| Failure::Failed(anyhow!("opening {}: {e}", port.display())))?;
    let mut bus = Bus::new(sp, protocol, baud);
    bus.margin_us = 1_500;
    Ok(bus)
}

fn protocol_number(p: Protocol) -> u8 {
    match p {
        Protocol::V1 => 1,
        Protocol::V2 => 2,
    }
}

fn calibration(s: &ServoSpec) -> Calibration {
    Calibration {
        sign: s.sign,
        zero_offset_rad: s.zero_offset_rad,
    }
}

/// A servo is asked this many times before `check` or `calibrate` calls it silent: one lost
/// reply (noise on a real bus; an emulator late on a loaded machine, seen in CI) is not a
/// missing servo.
const INSPECT_ATTEMPTS: usize = 3;

/// The pause before a servo is inspected again. Each inspection already asks each register up
/// to three times back to back (1.5 ms apart); what that cannot ride out is a stall of tens of
/// milliseconds (a USB adapter's latency timer, a loaded machine: CI saw yaw 1 and yaw 2 both
/// silent through every back-to-back retry, yaw 3 onward answering), so the next attempt waits.
const INSPECT_PAUSE: Duration = Duration::from_millis(50);

/// [`bringup::inspect`] up to [`INSPECT_ATTEMPTS`] times, [`INSPECT_PAUSE`] apart; with how
/// many times the servo was asked again.
fn inspect_patiently<P: Port>(
    bus: &mut Bus<P>,
    id: u8,
) -> (std::result::Result<bringup::Inspection, Fault>, usize) {
    let mut inspected = bringup::inspect(bus, id);
    let mut again = 0;
    while inspected.is_err() && again + 1 < INSPECT_ATTEMPTS {
        std::thread::sleep(INSPECT_PAUSE);
        again += 1;
        inspected = bringup::inspect(bus, id);
    }
    (inspected, again)
}

/// `pipesnake dxl check`.
pub fn check(config: &Path, flags: &BusFlags, rounds: usize) -> Result {
    let s = setup(config, flags)?;
    let port_name = s.port.display().to_string();
    let mut bus = open(&s.port, s.baud, s.protocol)?;
    println!(
        "{} servos of {} on {} at {} bps, protocol {}",
        s.specs.len(),
        config.display(),
        port_name,
        s.baud,
        protocol_number(s.protocol)
    );
    println!(
        "{:<9} {:>3} {:>5} {:>3} {:>7} {:>5} {:<9} {:>6} {:>5} {:>6} {:>8}  verdict",
        "servo", "id", "model", "fw", "baud", "delay", "mode", "volt", "°C", "torque", "angle"
    );
    let mut problems: Vec<String> = vec![];
    let mut answering: Vec<(u8, bool)> = vec![];
    let mut silent: Vec<ServoSpec> = vec![];
    let mut asked_again = 0;
    for spec in &s.specs {
        let (inspected, again) = inspect_patiently(&mut bus, spec.id);
        asked_again += again;
        match inspected {
            Ok(i) => {
                let f = bringup::findings(spec, &i, s.protocol, s.baud, &port_name);
                let baud = table::baud_of_register(s.protocol, i.baud_register)
                    .map_or("?".to_string(), |b| b.to_string());
                println!(
                    "{:<9} {:>3} {:>5} {:>3} {:>7} {:>5} {:<9} {:>6.1} {:>5} {:>6} {:>8.3}  {}",
                    spec.role.to_string(),
                    spec.id,
                    i.model,
                    i.firmware,
                    baud,
                    i.return_delay,
                    bringup::mode_name(i.mode),
                    i.voltage_v,
                    i.temperature_c,
                    if i.torque_on { "on" } else { "off" },
                    calibration(spec).angle_rad(i.position_ticks as i64),
                    if f.is_empty() { "ok" } else { "DIFFERS" }
                );
                problems.extend(
                    f.into_iter()
                        .map(|p| format!("{} (id {}): {p}", spec.role, spec.id)),
                );
                answering.push((spec.id, spec.role.is_wheel()));
            }
            Err(fault) => {
                println!(
                    "{:<9} {:>3} {:>5}  no answer ({fault:?})",
                    spec.role.to_string(),
                    spec.id,
                    "-"
                );
                silent.push(*spec);
            }
        }
    }
    if asked_again > 0 {
        println!(
            "bus: {asked_again} inspection(s) lost a reply and were asked again (the timed cycle below judges how often replies are lost)"
        );
    }
    // Ids that answer but no role has: a servo with a wrong id (often a new one, id 1).
    let configured: Vec<u8> = s.specs.iter().map(|x| x.id).collect();
    for id in (0..=252u8).filter(|id| !configured.contains(id)) {
        if bus.ping(id).is_ok() {
            problems.push(format!(
                "id {id} answers but no role in the config has it: give it its id with pipesnake dxl set --port {port_name} --baud {} --protocol {} --id {id} --new-id N",
                s.baud,
                protocol_number(s.protocol)
            ));
        }
    }
    if !answering.is_empty() && rounds > 0 {
        match bringup::time_bus(&mut bus, &answering, rounds) {
            Ok(t) => {
                println!(
                    "bus: ping round trip {:.0} µs; a control cycle ({} servos: goals, then a read of each) {:.0} µs against {:.0} µs on the wire alone: {:.0} Hz achievable, {:.0} Hz wire-limited; the stack runs at {} Hz",
                    t.ping_us,
                    answering.len(),
                    t.cycle_us,
                    t.wire_cycle_us,
                    t.achievable_hz,
                    t.wire_limited_hz,
                    s.config.rate_hz
                );
                if t.lost > 0 {
                    println!(
                        "bus: {} of {} timed transactions lost a reply",
                        t.lost, t.transactions
                    );
                }
                // One in ten is no bus a robot can run on (the driver marks a servo stale after
                // `stale_after_s` of lost replies); a rare loss is counted by the driver anyway.
                if t.lost * 10 > t.transactions {
                    problems.push(format!(
                        "the bus: {} of {} transactions lost a reply: check the cable, its termination and the adapter (a noisy bus), and that every servo has its own id",
                        t.lost, t.transactions
                    ));
                }
                if t.achievable_hz < s.config.rate_hz {
                    problems.push(format!(
                        "the bus: a cycle takes {:.0} µs, too slow for rate_hz = {}: raise the baud rate, set every return delay to 0, or set the adapter's latency timer to 1 ms (FTDI: /sys/bus/usb-serial/devices/*/latency_timer)",
                        t.cycle_us, s.config.rate_hz
                    ));
                }
            }
            Err(e) => problems.push(format!("the bus: {e}")),
        }
    }
    // A silent servo may be at another rate or protocol: the port is opened at each in turn,
    // so the bus above is closed first.
    drop(bus);
    for spec in &silent {
        let elsewhere = bringup::find_elsewhere(spec.id, (s.baud, s.protocol), |b, p| {
            open(&s.port, b, p).ok()
        });
        problems.push(match elsewhere {
            Some((b, p)) => {
                let reg = table::register_of_baud(p, s.baud)
                    .map_or("?".to_string(), |r| r.to_string());
                format!(
                    "{} (id {}): no answer at {} bps on protocol {}, but it answers at {b} bps on protocol {}: set its rate with pipesnake dxl set --port {port_name} --baud {b} --protocol {} --id {} --baud-register {reg}{}",
                    spec.role,
                    spec.id,
                    s.baud,
                    protocol_number(s.protocol),
                    protocol_number(p),
                    protocol_number(p),
                    spec.id,
                    if p == s.protocol { "" } else { " (and flash the protocol's firmware with Dynamixel Wizard)" }
                )
            }
            None => format!(
                "{} (id {}): no answer at any common rate on either protocol: check its cable and power, and which id it has (pipesnake dxl scan --port {port_name})",
                spec.role, spec.id
            ),
        });
    }
    if problems.is_empty() {
        println!("every servo matches the config");
        return Ok(());
    }
    println!("{} difference(s):", problems.len());
    for p in &problems {
        println!("- {p}");
    }
    Err(Failure::Failed(anyhow!(
        "{} difference(s) between the robot and {}",
        problems.len(),
        config.display()
    )))
}

/// What the stack counts as the positive direction of `role`, in words for the person watching.
fn positive_direction(role: Role) -> &'static str {
    match role {
        Role::Yaw(_) => "with the robot lying flat (yaw axes vertical) and its tail held, the links ahead of this joint (toward the head) swing to the RIGHT, seen from above",
        Role::Pitch(_) => "with the robot lying flat and its tail held, the links ahead of this joint (toward the head) tip UP",
        Role::Wheel(_) => "the wheel turns the way that rolls the robot toward its head on the floor",
    }
}

/// `pipesnake dxl wiggle`.
pub fn wiggle(config: &Path, flags: &BusFlags, joint: Option<&str>, write: bool) -> Result {
    let s = setup(config, flags)?;
    let specs: Vec<ServoSpec> = match joint {
        Some(name) => {
            let found: Vec<ServoSpec> = s
                .specs
                .iter()
                .filter(|x| x.role.to_string() == name)
                .copied()
                .collect();
            if found.is_empty() {
                return Err(Failure::input(format!(
                    "--joint {name:?}: no such servo in {} (names: yaw 1, pitch 1, wheel 2, …)",
                    config.display()
                )));
            }
            found
        }
        None => s.specs.clone(),
    };
    let mut bus = open(&s.port, s.baud, s.protocol)?;
    let stdin = std::io::stdin();
    let mut answers = stdin.lock().lines();
    let mut reversed: Vec<ServoSpec> = vec![];
    let mut stuck: Vec<String> = vec![];
    for spec in &specs {
        println!(
            "{} (id {}): {} — positive: {}",
            spec.role,
            spec.id,
            if spec.role.is_wheel() {
                "a quarter turn forward"
            } else {
                "+5° and back, slowly, at 30 % output"
            },
            positive_direction(spec.role)
        );
        let n = bringup::nudge(&mut bus, spec, std::thread::sleep)
            .map_err(|e| Failure::Failed(anyhow!(e)))?;
        println!(
            "  asked {:+} ticks, measured {:+} ticks{}",
            n.asked_ticks,
            n.moved_ticks,
            if spec.role.is_wheel() {
                String::new()
            } else {
                format!(", back within {} ticks", n.end_offset_ticks.abs())
            }
        );
        if n.moved_ticks.abs() * 3 < n.asked_ticks.abs() {
            stuck.push(format!(
                "{} (id {}): asked {:+} ticks, moved {:+}: blocked, too weak at 30 % output, or not the servo on this joint",
                spec.role, spec.id, n.asked_ticks, n.moved_ticks
            ));
            continue;
        }
        println!("  did it turn the positive way? [y/n]");
        let answer = answers
            .next()
            .transpose()
            .map_err(|e| Failure::Failed(anyhow!("reading the answer: {e}")))?
            .ok_or_else(|| {
                Failure::Failed(anyhow!(
                    "no answer for {} on stdin: answer y or n for each servo",
                    spec.role
                ))
            })?;
        match answer.trim() {
            "y" | "Y" | "yes" => {}
            "n" | "N" | "no" => reversed.push(*spec),
            other => {
                return Err(Failure::input(format!(
                    "answer {other:?} for {}: expected y or n",
                    spec.role
                )))
            }
        }
    }
    for r in &reversed {
        println!(
            "{} (id {}): reversed: its sign must be {}",
            r.role, r.id, -r.sign
        );
    }
    if !reversed.is_empty() && write {
        let changes: Vec<(Role, &str, f64)> =
            reversed.iter().map(|r| (r.role, "sign", -r.sign)).collect();
        let bak = edit_servos(config, &s.specs, &changes)?;
        println!(
            "wrote {} sign(s) into {} (the old file is {})",
            changes.len(),
            config.display(),
            bak.display()
        );
    }
    for p in &stuck {
        println!("- {p}");
    }
    if !stuck.is_empty() || (!reversed.is_empty() && !write) {
        return Err(Failure::Failed(anyhow!(
            "{} servo(s) reversed{}, {} did not move",
            reversed.len(),
            if write {
                " (corrected)"
            } else {
                " (run again with --write to correct the config)"
            },
            stuck.len()
        )));
    }
    println!("every servo turned the way the config says");
    Ok(())
}

/// `pipesnake dxl calibrate`.
pub fn calibrate(config: &Path, flags: &BusFlags) -> Result {
    let s = setup(config, flags)?;
    let mut bus = open(&s.port, s.baud, s.protocol)?;
    let mut refusals = vec![];
    let mut changes: Vec<(Role, &str, f64)> = vec![];
    for spec in s.specs.iter().filter(|x| !x.role.is_wheel()) {
        let i = match inspect_patiently(&mut bus, spec.id).0 {
            Ok(i) => i,
            Err(f) => {
                refusals.push(format!("{} (id {}): no answer ({f:?})", spec.role, spec.id));
                continue;
            }
        };
        if i.error_bits != 0 || i.hardware_error != 0 {
            refusals.push(format!(
                "{} (id {}): in error (status bits {:#04x}, hardware error {:#04x}): a servo in error reads no trustworthy zero; reboot it first",
                spec.role, spec.id, i.error_bits, i.hardware_error
            ));
            continue;
        }
        let angle = calibration(spec).angle_rad(i.position_ticks as i64);
        if angle.abs() > bringup::STRAIGHT_TOLERANCE_RAD {
            refusals.push(format!(
                "{} (id {}): {:.1}° from straight by its present calibration (more than {:.0}°): lay the robot straight, or its horn is mounted off",
                spec.role,
                spec.id,
                angle.to_degrees(),
                bringup::STRAIGHT_TOLERANCE_RAD.to_degrees()
            ));
            continue;
        }
        let offset = bringup::zero_offset(spec.sign, i.position_ticks);
        println!(
            "{:<9} id {:>3}: {:>5} ticks straight: zero_offset_rad {:+.5} -> {:+.5}",
            spec.role.to_string(),
            spec.id,
            i.position_ticks,
            spec.zero_offset_rad,
            offset
        );
        changes.push((spec.role, "zero_offset_rad", offset));
    }
    if !refusals.is_empty() {
        for r in &refusals {
            println!("- {r}");
        }
        return Err(Failure::Failed(anyhow!(
            "calibration refused ({} joint(s)); {} is unchanged",
            refusals.len(),
            config.display()
        )));
    }
    let bak = edit_servos(config, &s.specs, &changes)?;
    println!(
        "wrote {} zero offsets into {} (the old file is {})",
        changes.len(),
        config.display(),
        bak.display()
    );
    Ok(())
}

/// Sets `key = value` on the `[[driver.servos]]` entry of each role in `changes`, writing the
/// whole resolved list first if the config has none (the default map made explicit); keeps the
/// old file as `<config>.bak` (`.bak.1`, … if taken) and checks the result loads.
fn edit_servos(
    config: &Path,
    specs: &[ServoSpec],
    changes: &[(Role, &str, f64)],
) -> Result<PathBuf> {
    let text = std::fs::read_to_string(config)
        .map_err(|e| Failure::input(format!("{}: {e}", config.display())))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e| Failure::input(format!("{}: {e}", config.display())))?;
    let driver = doc
        .entry("driver")
        .or_insert(toml_edit::table())
        .as_table_mut()
        .ok_or_else(|| Failure::input(format!("{}: [driver] is not a table", config.display())))?;
    if driver.get("servos").is_none() {
        let mut list = toml_edit::ArrayOfTables::new();
        for s in specs {
            let mut t = toml_edit::Table::new();
            t["id"] = toml_edit::value(s.id as i64);
            t["role"] = toml_edit::value(s.role.to_string());
            t["sign"] = toml_edit::value(s.sign);
            t["zero_offset_rad"] = toml_edit::value(s.zero_offset_rad);
            match s.limits {
                Some(Limits::Angle { min_rad, max_rad }) => {
                    t["min_rad"] = toml_edit::value(min_rad);
                    t["max_rad"] = toml_edit::value(max_rad);
                }
                Some(Limits::Speed { max_speed_rad_s }) => {
                    t["max_speed_rad_s"] = toml_edit::value(max_speed_rad_s);
                }
                None => {}
            }
            list.push(t);
        }
        driver.insert("servos", toml_edit::Item::ArrayOfTables(list));
    }
    let list = driver
        .get_mut("servos")
        .and_then(|i| i.as_array_of_tables_mut())
        .ok_or_else(|| {
            Failure::input(format!(
                "{}: driver.servos is not a list of [[driver.servos]] tables",
                config.display()
            ))
        })?;
    for (role, key, value) in changes {
        let name = role.to_string();
        let entry = list
            .iter_mut()
            .find(|t| t.get("role").and_then(|r| r.as_str()) == Some(name.as_str()))
            .ok_or_else(|| {
                Failure::input(format!(
                    "{}: no [[driver.servos]] with role = {name:?}",
                    config.display()
                ))
            })?;
        entry[*key] = toml_edit::value(*value);
    }
    let mut bak = PathBuf::from(format!("{}.bak", config.display()));
    let mut k = 1;
    while bak.exists() {
        bak = PathBuf::from(format!("{}.bak.{k}", config.display()));
        k += 1;
    }
    std::fs::copy(config, &bak).map_err(|e| Failure::Failed(anyhow!("{}: {e}", bak.display())))?;
    std::fs::write(config, doc.to_string())
        .map_err(|e| Failure::Failed(anyhow!("writing {}: {e}", config.display())))?;
    if let Err(e) = StackConfig::load(config) {
        std::fs::copy(&bak, config)
            .map_err(|e| Failure::Failed(anyhow!("restoring {}: {e}", config.display())))?;
        return Err(Failure::Failed(anyhow!(
            "the edited config did not load ({e}); {} restored",
            config.display()
        )));
    }
    Ok(bak)
}
