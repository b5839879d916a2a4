//! Achieved bus cycle time against the theoretical bus time: the driver's full cycle (one
//! SYNC_WRITE / BULK_WRITE of 31 goals, one BULK_READ / SYNC_READ of 31 servos) against the
//! emulator on a pty with wire timing on, at 1 and 3 Mbps, both protocols. The theoretical time
//! is the bytes on the wire at 10 bits a byte, with return delay 0 and no turnaround gap.
//! Goal: achieved rate ≥ 95 % of the bus-limited rate.

use pipesnake_dynamixel::bus::Bus;
use pipesnake_dynamixel::emulator::Emulator;
use pipesnake_dynamixel::table::Protocol;
use pipesnake_servo::{Command, ServoBackend};
use pipesnake_servo_driver::driver::Driver;
use pipesnake_types::config::DriverConfig;
use pipesnake_types::messages::JointTargets;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn main() {
    let servos = DriverConfig::default().resolved("driver", 11).unwrap();
    let ids: Vec<u8> = servos.iter().map(|s| s.id).collect();
    println!(
        "{:<10} {:>9} {:>6} {:>14} {:>14} {:>10}",
        "protocol", "baud", "wait", "theory (µs)", "achieved (µs)", "rate (%)"
    );
    for protocol in [Protocol::V1, Protocol::V2] {
        for (baud, spin) in [
            (1_000_000u32, false),
            (3_000_000, false),
            (1_000_000, true),
            (3_000_000, true),
        ] {
            let emu = Arc::new(Mutex::new(Emulator::new(protocol, &ids)));
            emu.lock().unwrap().wire_baud = Some(baud);
            let path = pipesnake_dynamixel::pty::serve(emu, None).unwrap();
            let port = serialport::new(path.to_string_lossy(), baud)
                .timeout(Duration::from_millis(5))
                .open()
                .unwrap();
            let mut bus = Bus::new(port, protocol, baud);
            bus.margin_us = 2_000;
            let mut d = Driver::new(bus, &servos, 11, Duration::from_millis(100));
            d.startup().unwrap();
            d.set_spin(spin);
            let mut t = JointTargets {
                units: 11,
                ..Default::default()
            };
            t.wheel_rad_s[1..11].fill(1.0);
            for _ in 0..50 {
                d.cycle(Command::Track(&t), pipesnake_types::monotonic_ns(), 0.01);
            }
            let n = 1000;
            let t0 = Instant::now();
            for _ in 0..n {
                d.cycle(Command::Track(&t), pipesnake_types::monotonic_ns(), 0.01);
            }
            let achieved_us = t0.elapsed().as_secs_f64() * 1e6 / n as f64;
            // Bytes on the wire per cycle.
            let (write, read_req, reply) = match protocol {
                // SYNC_WRITE: 8 header/addr/len/checksum + 31 × (1 + 4); BULK_READ: 7 + 31 × 3;
                // replies: 31 × (6 + 6).
                Protocol::V1 => (8 + 31 * 5, 7 + 31 * 3, 31 * (6 + 6)),
                // BULK_WRITE: 10 + 31 × (5 + 4); SYNC_READ: 14 + 31; replies: 31 × (11 + 10).
                Protocol::V2 => (10 + 31 * 9, 14 + 31, 31 * (11 + 10)),
            };
            let theory_us = (write + read_req + reply) as f64 * 10.0 / baud as f64 * 1e6;
            println!(
                "{:<10} {:>9} {:>6} {:>14.0} {:>14.0} {:>10.1}",
                format!("{protocol:?}"),
                baud,
                if spin { "spin" } else { "block" },
                theory_us,
                achieved_us,
                100.0 * theory_us / achieved_us
            );
        }
    }
}
