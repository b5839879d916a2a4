//! Where the driver's "targets in → command bytes" time goes: the whole cycle up to the write
//! returning, against the write(2) of the same bytes on a pty alone. Runs the emulator on a pty
//! in this process. `cargo run --release -p pipesnake-servo-driver --example cycle_cost`

use pipesnake_dynamixel::{bus::Bus, emulator::Emulator, pty, table::Protocol};
use pipesnake_servo::{Command, ServoBackend};
use pipesnake_servo_driver::driver::Driver;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::JointTargets;
use pipesnake_types::monotonic_ns;
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Duration;

fn pct(mut v: Vec<u64>, name: &str) {
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p) as usize] as f64 / 1e3;
    println!(
        "{name:<52} p50 {:7.2} µs  p90 {:7.2}  p99 {:7.2}",
        q(0.5),
        q(0.9),
        q(0.99)
    );
}

fn main() -> anyhow::Result<()> {
    let config = StackConfig::default();
    let servos = config.driver.resolved("driver", config.robot.units())?;
    let ids: Vec<u8> = servos.iter().map(|s| s.id).collect();
    let dev = pty::serve(
        Arc::new(Mutex::new(Emulator::new(Protocol::V1, &ids))),
        None,
    )?;
    let open = || {
        serialport::new(dev.to_string_lossy(), 1_000_000)
            .timeout(Duration::from_millis(5))
            .open()
    };
    let mut driver = Driver::new(
        Bus::new(open()?, Protocol::V1, 1_000_000),
        &servos,
        config.robot.units(),
        Duration::from_millis(100),
    );
    driver.startup().map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut t = JointTargets {
        units: config.robot.units() as u32,
        ..Default::default()
    };
    let (mut cycle, mut to_write) = (vec![], vec![]);
    for k in 0..3000u64 {
        t.header.tick = k;
        t.yaw_rad[0] = (k as f64 * 1e-3).sin() * 0.1;
        let t0 = monotonic_ns();
        let st = driver.cycle(Command::Track(&t), t0, 0.001);
        cycle.push(monotonic_ns() - t0);
        if st.command_written_ns != 0 {
            to_write.push(st.command_written_ns - t0);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    pct(to_write, "cycle start -> command bytes written (the stage)");
    pct(cycle, "whole cycle incl. reading 31 replies");
    // The same size of write (SYNC_WRITE of 31 servos + BULK_READ ≈ 8 + 31·5 + 7 + 31·3 bytes)
    // on a second pty with the emulator answering nothing useful: the system call alone.
    let dev2 = pty::serve(Arc::new(Mutex::new(Emulator::new(Protocol::V1, &[]))), None)?;
    let mut port = serialport::new(dev2.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_millis(5))
        .open()?;
    let bytes = vec![0u8; 263];
    let mut w = vec![];
    for _ in 0..3000 {
        let t0 = monotonic_ns();
        port.write_all(&bytes)?;
        w.push(monotonic_ns() - t0);
        std::thread::sleep(Duration::from_millis(1));
    }
    pct(w, "write(2) of 263 bytes to a pty alone");
    Ok(())
}
