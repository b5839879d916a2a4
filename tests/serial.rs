//! The stack through the servo-driver against the bus emulator (`pipesnake dxl emulate`, a
//! real pty): case 1 end to end, and the serial bus cut mid-run and restored. The robot must
//! not drive blind: the planner holds (no head advance), the servo loop holds the safe state,
//! the driver counts every timeout, and `run` reports the run as failed even though it reaches
//! the end once the bus is back. A binary of its own, so that no other stacks share the two
//! cores with these (the emulator answers in real time; a starved driver is late, and late
//! servo state is a fault by the rules under test). Time scale 2: the servo-state deadline is
//! then 125 ms of wall time.

use pipesnake_e2e::*;
use pipesnake_log::messages;
use pipesnake_types::codes::HoldReason;
use pipesnake_types::messages::{Plan, ServoState};
use std::io::Write;
use std::time::{Duration, Instant};

fn assert_finished(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn a_bus_cut_mid_run_holds_the_robot_and_fails_the_run() {
    let dir = temp_dir("bus-cut");
    let (mut emu, link) = start_emulator(1, &dir);
    let logs = dir.join("logs");
    let child = std::process::Command::new(bin_dir().join("pipesnake"))
        .args([
            "run",
            "--driver",
            "serial",
            "--protocol",
            "1",
            "--time-scale",
            "2",
            "--scenario",
        ])
        .arg(scenario("case1"))
        .arg("--port")
        .arg(&link)
        .arg("--log-dir")
        .arg(&logs)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let prefix = prefix(&logs);
    wait_for_head(&prefix, 2.05, Duration::from_secs(120));
    let control = emu.stdin.as_mut().unwrap();
    writeln!(control, "cut").unwrap();
    // 2 s of wall time without a bus: 8 s of robot time at this scale.
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(2) {
        std::thread::sleep(Duration::from_millis(50));
    }
    writeln!(control, "restore").unwrap();
    let out = finish(child);
    kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
    assert_eq!(out.status.code(), Some(1), "the run must fail");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("NOT finished") && stdout.contains("servos blind"),
        "{stdout}"
    );
    let s = summary(&logs);
    assert!(s["fault_hold_ticks"].as_u64().unwrap() > 50, "{s}");

    let records = log(&logs);
    let plans: Vec<Plan> = messages(&records, "plan");
    let blind: Vec<&Plan> = plans
        .iter()
        .filter(|p| p.hold == HoldReason::ServosBlind as u8)
        .collect();
    assert!(blind.len() > 50, "{} blind plans", blind.len());
    // Held: the head did not advance while blind.
    for w in plans.windows(2) {
        if w[1].hold == HoldReason::ServosBlind as u8 {
            assert_eq!(
                w[1].head_s_m, w[0].head_s_m,
                "the head advanced at tick {}",
                w[1].header.tick
            );
        }
    }
    // The servo loop held the safe state while blind, wheels commanded 0 and torque on.
    let servos: Vec<ServoState> = messages(&records, "servo_state");
    let blind_states: Vec<&ServoState> = servos.iter().filter(|st| st.blind()).collect();
    assert!(blind_states.len() > 50, "{}", blind_states.len());
    let held_after_blind = servos
        .windows(2)
        .filter(|w| w[0].blind())
        .all(|w| w[1].safe_state == 1);
    assert!(
        held_after_blind,
        "a cycle after a blind one tracked targets"
    );
    // Every timeout counted against its servo.
    let last = servos.last().unwrap();
    assert!(last.servos().all(|(_, r)| r.faults >= 50), "{last:?}");
    assert!(!last.blind() && last.safe_state == 0 || plans.last().unwrap().finished == 1);
}

#[test]
fn case1_through_the_servo_driver_against_the_bus_emulator() {
    let dir = temp_dir("serial");
    let (mut emu, link) = start_emulator(1, &dir);
    let logs = dir.join("logs");
    let child = std::process::Command::new(bin_dir().join("pipesnake"))
        .args([
            "run",
            "--driver",
            "serial",
            "--protocol",
            "1",
            "--time-scale",
            "2",
            "--scenario",
        ])
        .arg(scenario("case1"))
        .arg("--port")
        .arg(&link)
        .arg("--log-dir")
        .arg(&logs)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = finish(child);
    kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
    assert_finished(&out);
    let servos: Vec<ServoState> = messages(&log(&logs), "servo_state");
    let last = servos.last().unwrap();
    assert_eq!(
        last.backend, 1,
        "the servo state came from the Dynamixel driver"
    );
    // The emulated servos followed the targets: the last read-back is the final braced shape.
    assert!(last.pitch[1].position_rad < -1.5, "{:?}", last.pitch[1]);
    assert!((0..11).all(|u| last.yaw[u].torque_on == 1 && last.yaw[u].stale == 0));
}
