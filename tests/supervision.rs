//! Supervision that cannot be lost: a supervisor killed outright takes its stack down (each
//! process through its own stop path, the servo backend's ending in the safe state); a second
//! supervisor of the same stack is refused and leaves the first alone; a stack can keep
//! iceoryx2's files wherever its config's `ipc_dir` says.

use pipesnake_e2e::*;
use pipesnake_types::messages::ServoState;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const STACK: [&str; 5] = [
    "pipesnake-logger",
    "pipesnake-input",
    "pipesnake-planner",
    "pipesnake-kinematics",
    "pipesnake-simulator",
];

#[test]
fn a_killed_supervisor_takes_its_stack_down_into_the_safe_state() {
    let dir = temp_dir("sup-kill");
    let child = start_run(&scenario("case1"), &dir, 4.0);
    let prefix = prefix(&dir);
    let ipc = pipesnake_runtime::Ipc::new(&prefix, "e2e").unwrap();
    let mut servo = ipc.subscriber::<ServoState>(1024).unwrap();
    let t0 = Instant::now();
    while STACK.iter().any(|b| pid_of(b, &dir).is_none()) {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "the stack did not come up"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let head0 = servo_head(&prefix);
    wait_for_head(&prefix, head0 + 0.05, Duration::from_secs(60));
    let mut before = 0;
    servo.drain(|_| before += 1).unwrap();
    assert!(before > 0, "no servo state before the kill");
    kill(child.id() as i32, libc::SIGKILL);
    let _ = child.wait_with_output();
    let t0 = Instant::now();
    let mut last: Option<ServoState> = None;
    loop {
        servo.drain(|s| last = Some(*s)).unwrap();
        let alive: Vec<&str> = STACK
            .into_iter()
            .filter(|b| pid_of(b, &dir).is_some())
            .collect();
        if alive.is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "still running 10 s after their supervisor died: {alive:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    servo.drain(|s| last = Some(*s)).unwrap();
    // The simulator's last word: the safe state, joints with torque on, wheels stopped.
    let last = last.expect("servo state during the run");
    assert_eq!(last.safe_state, 1, "{last:?}");
    for u in 0..last.units as usize {
        assert_eq!(last.yaw[u].torque_on, 1);
        if u > 0 {
            assert_eq!(last.wheel[u].speed_rad_s, 0.0);
        }
    }
}

/// The plan's head now.
fn servo_head(prefix: &str) -> f64 {
    let ipc = pipesnake_runtime::Ipc::new(prefix, "e2e-head").unwrap();
    let mut plans = ipc
        .subscriber::<pipesnake_types::messages::Plan>(4)
        .unwrap();
    let t0 = Instant::now();
    loop {
        if let Some(p) = plans.latest().unwrap() {
            return p.head_s_m;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no plan");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `pipesnake launch` of `config` with its runtime directory under `runtime`.
fn launch(config: &std::path::Path, runtime: &std::path::Path) -> std::process::Child {
    Command::new(bin_dir().join("pipesnake"))
        .arg("launch")
        .arg("--config")
        .arg(config)
        .env("XDG_RUNTIME_DIR", runtime)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn a_second_launch_of_a_stack_is_refused_and_the_first_goes_on() {
    let dir = temp_dir("sup-twice");
    let prefix = format!("twice{}", std::process::id());
    let ipc_dir = dir.join("ipc");
    let cfg = dir.join("stack.toml");
    std::fs::write(
        &cfg,
        format!(
            "prefix = \"{prefix}\"\nipc_dir = \"{}\"\nscenario = \"{}\"\n[input]\nsource = \"script\"\n[logger]\ndir = \"{}\"\n",
            ipc_dir.display(),
            scenario("case1").display(),
            dir.join("logs").display()
        ),
    )
    .unwrap();
    let runtime = dir.join("run");
    std::fs::create_dir(&runtime).unwrap();
    let mut first = launch(&cfg, &runtime);
    let mut lines = BufReader::new(first.stdout.take().unwrap()).lines();
    let up = lines
        .next()
        .expect("the first launch says it is up")
        .unwrap();
    assert!(up.contains("stack up"), "{up}");
    let stack_dir = runtime.join(format!("pipesnake-launch-{prefix}"));
    let sockets = |d: &std::path::Path| -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".notify"))
            .collect();
        v.sort();
        v
    };
    let before = sockets(&stack_dir);
    assert_eq!(before.len(), 5, "{before:?}");

    let second = launch(&cfg, &runtime).wait_with_output().unwrap();
    assert_eq!(second.status.code(), Some(1));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(
        err.contains("another pipesnake launch of this stack is running")
            && err.contains(&format!("pid {}", first.id())),
        "{err}"
    );
    // The first stack's sockets are untouched and it still runs.
    assert_eq!(sockets(&stack_dir), before);
    assert!(first.try_wait().unwrap().is_none(), "the first launch died");
    // Its processes keep iceoryx2's files where the config says, not in /tmp/iceoryx2.
    let in_ipc_dir = walk(&ipc_dir);
    assert!(
        in_ipc_dir.iter().any(|p| p.contains(&prefix)),
        "nothing of the stack in {}: {in_ipc_dir:?}",
        ipc_dir.display()
    );
    let in_default = walk(std::path::Path::new("/tmp/iceoryx2"));
    assert!(
        !in_default.iter().any(|p| p.contains(&prefix)),
        "{in_default:?}"
    );
    kill(first.id() as i32, libc::SIGINT);
    assert!(first.wait().unwrap().success());
}

fn walk(dir: &std::path::Path) -> Vec<String> {
    let mut out = vec![];
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in entries.flatten() {
        let p = e.path();
        out.push(p.display().to_string());
        if p.is_dir() {
            out.extend(walk(&p));
        }
    }
    out
}

#[test]
fn a_planner_whose_state_is_not_kept_refuses_to_resume_and_the_robot_holds() {
    let dir = temp_dir("state-lost");
    let child = start_run(&scenario("case1"), &dir, 8.0);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.2, Duration::from_secs(60));
    // The state slot's file is removed under the running planner (a cleaner, an operator) and
    // a directory takes its place, so it cannot be made again: what the planner stores reaches
    // no file (it notices within a second and says so).
    let state = dir.join("planner.state");
    std::fs::remove_file(&state).unwrap();
    std::fs::create_dir(&state).unwrap();
    // Let the robot go on well past the last state kept, then kill the planner.
    std::thread::sleep(Duration::from_millis(1500));
    let pid = pid_of("pipesnake-planner", &dir).expect("the planner runs");
    kill(pid, libc::SIGKILL);
    let out = finish(child);
    assert_eq!(out.status.code(), Some(1), "the run must fail");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("pipesnake-planner.service failed") && stdout.contains("StartLimitBurst"),
        "{stdout}"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("the planner state is no longer kept: the state slot")
            && stderr.contains("planner.state was replaced by another file"),
        "{stderr}"
    );
    assert!(
        stderr.contains("no usable saved planner state") && stderr.contains("refusing"),
        "{stderr}"
    );
    assert!(state.is_dir(), "nothing replaced what was there");
    // Every restarted planner refused to start without the state, and the servos held meanwhile:
    // the body never moved back.
    let records = log(&dir);
    let truth: Vec<pipesnake_types::messages::GroundTruth> =
        pipesnake_log::messages(&records, "ground_truth");
    let last = truth.last().unwrap();
    assert_eq!(last.safe_state, 1, "{last:?}");
    let furthest = truth.iter().map(|t| t.head_s_m).fold(f64::MIN, f64::max);
    assert!(
        (last.head_s_m - furthest).abs() < 1e-9,
        "the head went back from {furthest} to {}",
        last.head_s_m
    );
    let s = summary(&dir);
    assert!(
        s["restarts"]["pipesnake-planner.service"].as_u64().unwrap() >= 3,
        "{s}"
    );
}

#[test]
fn a_restarted_simulator_resumes_where_the_body_was() {
    let dir = temp_dir("sim-restart");
    let child = start_run(&scenario("case1"), &dir, 8.0);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.5, Duration::from_secs(60));
    let pid = pid_of("pipesnake-simulator", &dir).expect("the simulator runs");
    kill(pid, libc::SIGKILL);
    let out = finish(child);
    // The plant was gone: servo state late, the planner held blind, the run fails for it.
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("servos blind"), "{stdout}");
    let s = summary(&dir);
    assert!(
        s["restarts"]["pipesnake-simulator.service"]
            .as_u64()
            .unwrap()
            >= 1,
        "{s}"
    );
    // And the body did not jump: consecutive ground truths stay within a tick's travel, and the
    // robot still reached the end once the plant was back.
    let records = log(&dir);
    let truth: Vec<pipesnake_types::messages::GroundTruth> =
        pipesnake_log::messages(&records, "ground_truth");
    let worst = truth
        .windows(2)
        .map(|w| (w[1].head_s_m - w[0].head_s_m).abs())
        .fold(0.0, f64::max);
    assert!(worst < 0.005, "the head jumped {worst} m");
    let plans: Vec<pipesnake_types::messages::Plan> = pipesnake_log::messages(&records, "plan");
    assert_eq!(plans.last().unwrap().finished, 1);
}

#[test]
fn a_stopped_process_is_restarted_at_its_watchdog_deadline_not_on_sigcont() {
    let dir = temp_dir("sigstop");
    let child = start_run(&scenario("case1"), &dir, 8.0);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.1, Duration::from_secs(60));
    let pid = pid_of("pipesnake-kinematics", &dir).expect("kinematics runs");
    kill(pid, libc::SIGSTOP);
    // WatchdogSec=2s: within 2 s of its last ping the stopped process is aborted and replaced,
    // while still stopped (nobody sent SIGCONT).
    let t0 = Instant::now();
    let replaced = loop {
        match pid_of("pipesnake-kinematics", &dir) {
            Some(p) if p != pid => break p,
            _ => {}
        }
        assert!(
            t0.elapsed() < Duration::from_secs(6),
            "not replaced within 6 s of SIGSTOP"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    // It pings every half WatchdogSec: its last ping came up to 1 s before the stop.
    let after = t0.elapsed();
    assert!(
        after >= Duration::from_millis(950),
        "replaced before its deadline: {after:?}"
    );
    assert!(replaced > 0);
    // SAFETY: a signal to a pid of this test's stack (long gone); ESRCH is the point.
    assert_ne!(
        unsafe { libc::kill(pid, 0) },
        0,
        "the stopped process still exists"
    );
    let out = finish(child);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let s = summary(&dir);
    assert!(
        s["restarts"]["pipesnake-kinematics.service"]
            .as_u64()
            .unwrap()
            >= 1,
        "{s}"
    );
    assert!(
        s["safe_state_ticks"].as_u64().unwrap() > 0,
        "the robot held meanwhile: {s}"
    );
}
