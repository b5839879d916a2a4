//! The operator's station on a bus of its own, driving the robot over the link: two iceoryx2
//! prefixes on one machine (shared memory cannot be the path), Zenoh over loopback only, and a
//! proxy in between (`Proxy`) that delays, holds chunks back and cuts the link.
//!
//! On one machine the station's clock is the robot's, so each command's `station_stamp_ns`
//! (when the station's input made it) can be compared with the robot link's bound
//! (`origin_stamp_ns`): the bound must never be later.

use pipesnake_e2e::*;
use pipesnake_types::codes::{HoldReason, RouteVerdict};
use pipesnake_types::messages::{Health, OperatorCommand, Plan, RouteChoice, RouteStatus};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const TIME_SCALE: f64 = 4.0;
/// The planner's operator deadline in wall time at that scale (0.25 s of robot time).
const DEADLINE_MS: f64 = 250.0 / TIME_SCALE;

fn free_addr() -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], free_port()))
}

/// `pipesnake run --station` of `scenario`, the robot's link at a free port, the station
/// connecting through a proxy to it.
fn start_linked(scenario: &std::path::Path, dir: &std::path::Path) -> (Child, Proxy, SocketAddr) {
    let listen = free_addr();
    let proxy = Proxy::start(listen).unwrap();
    let child = start_run_args(
        scenario,
        dir,
        TIME_SCALE,
        None,
        &[
            "--station",
            "--link-listen",
            &listen.to_string(),
            "--station-connect",
            &proxy.addr.to_string(),
        ],
    );
    (child, proxy, listen)
}

/// An intruder on the robot's link: its own input and a station link with `user` and a wrong
/// password, connecting straight to the robot's endpoint.
fn start_intruder(dir: &std::path::Path, tag: &str, robot: SocketAddr, user: &str) -> Vec<Child> {
    let pw = dir.join(format!("{tag}-password"));
    std::fs::write(&pw, "not-the-password\n").unwrap();
    let config = dir.join(format!("{tag}.toml"));
    std::fs::write(
        &config,
        format!(
            "prefix = \"{tag}{}\"\nscenario = \"{}\"\n[input]\nsource = \"script\"\n[link]\nrole = \"station\"\nconnect = [\"tcp/{robot}\"]\nuser = \"{user}\"\npassword_file = \"{}\"\n",
            std::process::id(),
            root().join("tests/scenarios/intruder.toml").display(),
            pw.display()
        ),
    )
    .unwrap();
    ["pipesnake-input", "pipesnake-link"]
        .iter()
        .map(|b| {
            Command::new(bin_dir().join(b))
                .arg("--config")
                .arg(&config)
                .env("RUST_LOG", "warn")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect()
}

/// Case 1 with an emergency stop, driven from the station through a proxy that delays every
/// chunk 10 ms each way and holds every 300th back 150 ms, with two intruders (a wrong password,
/// an unknown user) and a sender of garbage on the robot's endpoint all the while.
#[test]
fn case1_driven_from_the_station_through_a_lossy_link_with_intruders_refused() {
    let _one = one_at_a_time();
    let dir = temp_dir("link-case1");
    let (child, proxy, robot) =
        start_linked(&root().join("tests/scenarios/case1-estop.toml"), &dir);
    proxy.set_delay_ms(10);
    proxy.hold_now_and_then(300, 150);
    let mut intruders = start_intruder(&dir, "wrongpw", robot, "station");
    intruders.extend(start_intruder(&dir, "nouser", robot, "mallory"));
    // Garbage at the robot's endpoint: refused by Zenoh, the link goes on.
    let garbage = std::thread::spawn(move || {
        for _ in 0..20 {
            if let Ok(mut s) = std::net::TcpStream::connect(robot) {
                use std::io::Write;
                let _ = s.write_all(&[0x5a; 4096]);
            }
            std::thread::sleep(Duration::from_millis(250));
        }
    });
    let out = finish(child);
    for mut i in intruders {
        let _ = i.kill();
        let _ = i.wait();
    }
    garbage.join().unwrap();
    let s = summary(&dir);
    assert!(
        s["finished"].as_bool().unwrap(),
        "{s}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        s["restarts"]
            .as_object()
            .unwrap()
            .values()
            .all(|n| n.as_u64() == Some(0)),
        "{s}"
    );
    let log = log(&dir);
    let commands: Vec<OperatorCommand> = pipesnake_log::messages(&log, "operator");
    assert!(commands.len() > 1000, "{} commands", commands.len());
    for c in &commands {
        // Every command on the robot came across the link (the input runs on the station)...
        assert!(c.station_stamp_ns > 0, "{c:?}");
        // ...none from an intruder...
        assert!(
            c.omega_add_rad_s != 0.777,
            "an intruder's command crossed: {c:?}"
        );
        // ...and the age bound is never later than when the station's input made it (one
        // machine, one clock). Emergency stops are stamped on arrival.
        if c.estop == 0 {
            assert!(
                c.header.origin_stamp_ns <= c.station_stamp_ns,
                "bound {} later than the making {}",
                c.header.origin_stamp_ns,
                c.station_stamp_ns
            );
        }
    }
    // The bound's pessimism: about the ping's trip (10 ms through the proxy).
    let mut slack: Vec<f64> = commands
        .iter()
        .filter(|c| c.estop == 0)
        .map(|c| (c.station_stamp_ns - c.header.origin_stamp_ns) as f64 * 1e-6)
        .collect();
    slack.sort_by(f64::total_cmp);
    let median = slack[slack.len() / 2];
    eprintln!(
        "age bound earlier than the making by {median:.1} ms (median), {:.1} ms (max)",
        slack[slack.len() - 1]
    );
    assert!((10.0..40.0).contains(&median), "median slack {median} ms");
    // The robot link refused the commands the held chunks made late, and said so in its health.
    let healths: Vec<Health> = pipesnake_log::messages(&log, "health");
    let link = healths
        .iter()
        .filter(|h| h.process == pipesnake_types::codes::ProcessKind::Link as u8)
        .last()
        .expect("the robot link's health is logged");
    assert!(link.input_received > 1000, "{link:?}");
    assert!(link.input_gaps > 0, "no late command refused: {link:?}");
    // The emergency stop crossed and latched; latched through the stretch where the stop was
    // let go with the dead-man held; released after the dead-man was.
    let plans: Vec<Plan> = pipesnake_log::messages(&log, "plan");
    let pressed = commands
        .iter()
        .find(|c| c.estop != 0)
        .expect("the stop crossed");
    let latched = plans
        .iter()
        .find(|p| p.estop != 0)
        .expect("a plan with the stop latched");
    let since_press_ms =
        |p: &Plan| (p.header.stamp_ns as f64 - pressed.station_stamp_ns as f64) * 1e-6;
    // The robot stopped within the operator's deadline of the press whatever the link did:
    // the stop latched, or, when the proxy held back the chunk carrying it (150 ms, longer
    // than the deadline: one CI run met it), the operator went stale first (the last command
    // before the press is older than the press), and the stop latched when it came. Bound:
    // the deadline and a planner tick (10 ms of the robot's time).
    let stopped = plans
        .iter()
        .find(|p| {
            p.header.stamp_ns >= pressed.station_stamp_ns
                && (p.estop != 0 || p.hold == HoldReason::OperatorStale as u8)
        })
        .expect("a plan stopped after the press");
    let dt = latched.dt_s;
    let (stop_ms, latch_ms) = (since_press_ms(stopped), since_press_ms(latched));
    eprintln!(
        "emergency stop: station's press -> robot stopped {stop_ms:.1} ms ({}), latched {latch_ms:.1} ms",
        if stopped.estop != 0 { "latched" } else { "operator stale" }
    );
    assert!(
        stop_ms < DEADLINE_MS + dt * 1e3 / TIME_SCALE,
        "stopped {stop_ms} ms after the press: {stopped:?}"
    );
    // Latched within the deadline unless the link held it back, by at most the proxy's hold.
    assert!(
        latch_ms < DEADLINE_MS + 150.0,
        "latched {latch_ms} ms after the press"
    );
    let at = |p: &Plan| p.header.tick as f64 * dt;
    let latched_ticks: Vec<f64> = plans.iter().filter(|p| p.estop != 0).map(at).collect();
    let (first, last) = (latched_ticks[0], *latched_ticks.last().unwrap());
    // The station's script runs on the plans' clock as they reach it: a chunk the proxy held
    // back (150 ms of wall time, 0.6 s of the robot's at this scale) can make it late by that.
    let slack_s = 0.15 * TIME_SCALE + 0.2;
    assert!(
        (12.0..12.0 + slack_s).contains(&first),
        "latched at {first} s"
    );
    assert!(
        (17.0..17.0 + slack_s).contains(&last),
        "released at {last} s"
    );
    // Latched all the while; a chunk the proxy held back makes the operator stale for a
    // moment (that hold is reported instead), and the latch outlives it.
    for p in plans.iter().filter(|p| (first..=last).contains(&at(p))) {
        assert!(
            p.estop != 0
                && (p.hold == HoldReason::EStop as u8 || p.hold == HoldReason::OperatorStale as u8),
            "at {} s: {p:?}",
            at(p)
        );
    }
    assert!(plans
        .iter()
        .filter(|p| (first..=last).contains(&at(p)))
        .any(|p| p.hold == HoldReason::EStop as u8));
    let head = |t: f64| {
        plans
            .iter()
            .find(|p| at(p) >= t)
            .map(|p| p.head_s_m)
            .unwrap()
    };
    assert_eq!(
        head(first),
        head(last),
        "the head moved while the stop was latched"
    );
}

/// A cut link holds the robot within the operator's deadline ("no fresh operator command"),
/// whatever Zenoh notices; a restored link resumes, and the run finishes.
#[test]
fn a_cut_link_holds_the_robot_within_the_deadline_and_a_restored_one_resumes() {
    let _one = one_at_a_time();
    let dir = temp_dir("link-cut");
    let (child, proxy, _) = start_linked(&root().join("tests/scenarios/case1-short.toml"), &dir);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.05, Duration::from_secs(60));
    let ipc = pipesnake_runtime::Ipc::new(&prefix, "e2e").unwrap();
    let mut plans = ipc.subscriber::<Plan>(64).unwrap();
    plans.drain(|_| {}).unwrap();
    let cut = Instant::now();
    proxy.cut();
    let cut_ns = pipesnake_types::monotonic_ns();
    let mut held: Option<Plan> = None;
    let mut last = Plan::default();
    while cut.elapsed() < Duration::from_millis(1500) {
        plans
            .drain(|p| {
                last = *p;
                if held.is_none() && p.hold == HoldReason::OperatorStale as u8 {
                    held = Some(*p);
                }
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    let held = held.expect("the robot never held after the cut");
    let after_ms = (held.header.stamp_ns - cut_ns) as f64 * 1e-6;
    eprintln!("cut -> held (no fresh operator command) in {after_ms:.1} ms");
    // The deadline, plus a tick and the last command's own age at the cut.
    assert!(after_ms <= DEADLINE_MS + 15.0, "{after_ms} ms");
    assert_eq!(last.hold, HoldReason::OperatorStale as u8, "{last:?}");
    assert_eq!(
        last.head_s_m, held.head_s_m,
        "the head moved after the hold"
    );
    proxy.restore();
    let restored = Instant::now();
    wait_for_head(&prefix, held.head_s_m + 0.01, Duration::from_secs(20));
    eprintln!(
        "restored -> moving again in {:.0} ms",
        restored.elapsed().as_secs_f64() * 1e3
    );
    let out = finish(child);
    let s = summary(&dir);
    assert!(
        s["finished"].as_bool().unwrap(),
        "{s}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// Case 1 with the route unknown in advance, the scripted operator on the station choosing the
/// elbow and the vertical straight as they come into view: the choices cross the link (10 ms
/// each way), the robot's planner accepts both, its route statuses cross back to the station's
/// bus, and the run finishes.
#[test]
fn a_live_route_chosen_on_the_station_crosses_the_link() {
    let _one = one_at_a_time();
    let dir = temp_dir("link-live");
    let (child, proxy, _) = start_linked(&root().join("tests/scenarios/case1-live.toml"), &dir);
    proxy.set_delay_ms(10);
    let out = finish(child);
    let s = summary(&dir);
    assert!(
        s["finished"].as_bool().unwrap(),
        "{s}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let log = log(&dir);
    // The robot's logger records what reached the robot's bus: choices only the station made.
    let choices: Vec<RouteChoice> = pipesnake_log::messages(&log, "route_choice");
    let indices: std::collections::BTreeSet<u32> = choices.iter().map(|c| c.index).collect();
    assert_eq!(indices, [1, 2].into(), "{choices:?}");
    let statuses: Vec<RouteStatus> = pipesnake_log::messages(&log, "route_status");
    let accepted: std::collections::BTreeSet<u64> = statuses
        .iter()
        .filter(|r| r.verdict == RouteVerdict::Accepted as u8)
        .map(|r| r.choice_stamp_ns)
        .collect();
    assert_eq!(accepted.len(), 2, "{statuses:?}");
    assert_eq!(statuses.last().unwrap().known_fittings, 3);
}
