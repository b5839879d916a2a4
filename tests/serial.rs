//! The stack through the servo-driver against the bus emulator (`pipesnake dxl emulate`, a
//! real pty): case 1 (shortened) end to end; the serial bus cut mid-run and restored; the driver killed and
//! restarted mid-climb. The robot must not drive blind: the planner holds (no head advance), the
//! servo loop holds the safe state, the driver counts every timeout, and `run` reports the run as
//! failed even though it reaches the end once the bus is back; and it must not go limp: no
//! torque-off write reaches a servo, no joint moves across a driver restart. A binary of its
//! own, one stack at a time: the emulator answers in real time, and a starved driver is late,
//! which is a fault by the rules under test. Time scale 4 (the driver keeps its 400 Hz: a bus
//! cycle on the pty takes well under its 2.5 ms).

use pipesnake_e2e::*;
use pipesnake_log::messages;
use pipesnake_types::codes::HoldReason;
use pipesnake_types::messages::{Plan, ServoState};
use std::io::Write;
use std::time::{Duration, Instant};

/// `pipesnake run` of case 1 (shortened: its vertical pipe only as long as the body needs to clear
/// the elbow, the head at 0.1 m/s; `tests/scenarios/case1-short.toml`) through the servo-driver on
/// protocol 1.0 at `link`, started.
fn start_serial_run(link: &std::path::Path, logs: &std::path::Path) -> std::process::Child {
    start_serial_run_on(1, link, logs)
}

/// As [`start_serial_run`], on Dynamixel protocol `protocol`.
fn start_serial_run_on(
    protocol: u8,
    link: &std::path::Path,
    logs: &std::path::Path,
) -> std::process::Child {
    std::process::Command::new(bin_dir().join("pipesnake"))
        .args([
            "run",
            "--driver",
            "serial",
            "--protocol",
            &protocol.to_string(),
            "--time-scale",
            "4",
            "--scenario",
        ])
        .arg(root().join("tests/scenarios/case1-short.toml"))
        .arg("--port")
        .arg(link)
        .arg("--log-dir")
        .arg(logs)
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn assert_finished(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn a_bus_cut_mid_run_holds_the_robot_and_fails_the_run() {
    bus_cut(1);
}

#[test]
fn a_bus_cut_on_protocol_2_holds_the_robot_and_fails_the_run() {
    bus_cut(2);
}

/// The bus cut for 2 s of wall time mid-climb, then restored, on `protocol`.
fn bus_cut(protocol: u8) {
    let _one = one_at_a_time();
    let dir = temp_dir(&format!("bus-cut-{protocol}"));
    let (mut emu, link) = start_emulator(protocol, &dir);
    let logs = dir.join("logs");
    let child = start_serial_run_on(protocol, &link, &logs);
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
fn a_servo_that_shuts_itself_down_is_named_held_on_and_ends_the_run() {
    let _one = one_at_a_time();
    let dir = temp_dir("shutdown");
    let (mut emu, link) = start_emulator(2, &dir);
    let logs = dir.join("logs");
    let child = start_serial_run_on(2, &link, &logs);
    let prefix = prefix(&logs);
    wait_for_head(&prefix, 2.05, Duration::from_secs(120));
    // Servo id 15 is pitch 4 (default ids: yaw i -> i, pitch i -> 11 + i, wheel i -> 20 + i),
    // bending the body into the climb: its overload alarm switches its torque off.
    writeln!(emu.stdin.as_mut().unwrap(), "shutdown 15").unwrap();
    let out = finish(child);
    assert_eq!(out.status.code(), Some(1), "the run must fail");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let s = summary(&logs);
    let reason = s["reason"].as_str().unwrap();
    assert!(
        stdout.contains("NOT finished") && reason.contains("shut itself down"),
        "{stdout}"
    );
    let records = log(&logs);
    let servos: Vec<ServoState> = messages(&records, "servo_state");
    let first_down = servos
        .iter()
        .position(|st| st.shut_down().is_some())
        .expect("no servo state reports the shutdown");
    let name = servos[first_down].shut_down().unwrap().to_string();
    assert_eq!(name, "pitch 4");
    assert!(
        reason.contains(&format!("servo {name}")),
        "{reason} vs {name}"
    );
    // Only that servo is off: every other joint keeps its torque (never limp).
    for st in &servos[first_down..] {
        let off: Vec<String> = st
            .servos()
            .filter(|(_, r)| r.present != 0 && r.torque_on == 0)
            .map(|(n, _)| n.to_string())
            .collect();
        assert_eq!(off, vec![name.clone()], "tick {}", st.header.tick);
    }
    // The planner held from the shutdown on, the head still, for the record's second.
    let plans: Vec<Plan> = messages(&records, "plan");
    let held: Vec<&Plan> = plans
        .iter()
        .skip_while(|p| p.hold != HoldReason::ServoShutdown as u8)
        .collect();
    assert!(held.len() >= 100, "{} plans held", held.len());
    assert!(held
        .iter()
        .all(|p| p.hold == HoldReason::ServoShutdown as u8 && p.head_s_m == held[0].head_s_m));
    assert!(plans.last().unwrap().finished == 0);
    kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
}

#[test]
fn case1_through_the_servo_driver_against_the_bus_emulator() {
    let _one = one_at_a_time();
    let dir = temp_dir("serial");
    let (mut emu, link) = start_emulator(1, &dir);
    let logs = dir.join("logs");
    let child = start_serial_run(&link, &logs);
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

#[test]
fn a_restarted_servo_driver_leaves_the_body_where_it_was() {
    let _one = one_at_a_time();
    use std::io::BufRead;
    let dir = temp_dir("driver-restart");
    let (mut emu, link) = start_emulator(1, &dir);
    let logs = dir.join("logs");
    let child = start_serial_run(&link, &logs);
    let prefix = prefix(&logs);
    // In the elbow, climbing: the joints hold the body against gravity.
    wait_for_head(&prefix, 2.3, Duration::from_secs(120));
    let pid = pid_of("pipesnake-servo-driver", &logs).expect("the driver runs");
    kill(pid, libc::SIGKILL);
    let t0 = Instant::now();
    while pid_of("pipesnake-servo-driver", &logs).is_none_or(|p| p == pid) {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the driver was not restarted"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(500));
    // What the emulated servos were sent: never torque off, by either driver.
    let mut out = std::io::BufReader::new(emu.stdout.take().unwrap()).lines();
    let _banner = out.next();
    writeln!(emu.stdin.as_mut().unwrap(), "stats").unwrap();
    let stats = out.next().expect("the emulator answers").unwrap();
    assert_eq!(stats, "torque_off_writes 0");
    let run = finish(child);
    kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
    // The robot was blind while no driver ran: a fault, so the run fails, having held.
    assert_eq!(run.status.code(), Some(1));
    // The joints did not move across the restart: the first state of the new driver reads
    // them where the last state of the old one had them (within a tick of travel).
    let servos: Vec<ServoState> = messages(&log(&logs), "servo_state");
    let (gap, longest) = servos
        .windows(2)
        .map(|w| w[1].header.stamp_ns.saturating_sub(w[0].header.stamp_ns))
        .enumerate()
        .max_by_key(|(_, d)| *d)
        .unwrap();
    assert!(
        longest > 150_000_000,
        "no restart gap in the servo state ({longest} ns)"
    );
    let (before, after) = (&servos[gap], &servos[gap + 1]);
    for u in 0..11 {
        let moved = (after.yaw[u].position_rad - before.yaw[u].position_rad).abs();
        assert!(
            moved < 0.05,
            "yaw {} moved {moved} rad across the restart",
            u + 1
        );
        if u < 10 {
            let moved = (after.pitch[u].position_rad - before.pitch[u].position_rad).abs();
            assert!(
                moved < 0.05,
                "pitch {} moved {moved} rad across the restart",
                u + 1
            );
        }
        assert_eq!(after.yaw[u].torque_on, 1);
    }
}
