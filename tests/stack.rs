//! The stack end to end: `pipesnake run` starts the real processes through the supervisor from
//! the shipped unit files, over real iceoryx2 shared memory, each test under its own prefix (so
//! they run in parallel), and drives the paper's scenarios to completion on the simulator.

use pipesnake_e2e::*;
use pipesnake_log::{messages, Record};
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoState};
use std::time::Duration;

const SCALE: f64 = 8.0;

fn assert_finished(out: &std::process::Output, log_dir: &std::path::Path) -> serde_json::Value {
    assert!(out.status.success(), "exit {:?}", out.status.code());
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("finished: the head reached the route's end"),
        "{stdout}"
    );
    let s = summary(log_dir);
    assert_eq!(s["finished"], true);
    assert_eq!(s["regions_passed"], s["regions_total"]);
    s
}

fn every_topic_without_gaps(records: &[Record]) {
    let Some(Record::Summary { topics }) = records.last() else {
        panic!("the log has no summary record")
    };
    for t in topics {
        // Route choices come only with a live route.
        if t.topic != "route_choice" {
            assert!(t.messages > 0, "no {} messages logged", t.topic);
        }
        assert_eq!(t.gaps, 0, "{}: {} messages lost", t.topic, t.gaps);
    }
    assert_eq!(topics.len(), 9);
}

/// Case 1 run once at [`SCALE`] for the tests that read a whole case-1 run (its log checked in
/// every reader, and one of the determinism test's two runs): the first test to ask starts it,
/// another waits for it. Its log directory and `run`'s output.
fn case1_run() -> &'static (std::path::PathBuf, std::process::Output) {
    static RUN: std::sync::OnceLock<(std::path::PathBuf, std::process::Output)> =
        std::sync::OnceLock::new();
    RUN.get_or_init(|| {
        let dir = temp_dir("case1");
        let out = finish(start_run(&scenario("case1"), &dir, SCALE));
        (dir, out)
    })
}

#[test]
fn case1_runs_to_completion() {
    let (dir, out) = case1_run();
    let s = assert_finished(out, dir);
    assert_eq!(s["transitions"], 10, "5 modules × (extend + contract)");
    let records = log(&dir);
    every_topic_without_gaps(&records);
    let plans: Vec<Plan> = messages(&records, "plan");
    assert!(plans.last().unwrap().finished == 1);
    // The body ends in the vertical pipe: the head is above the elbow.
    let truth: Vec<GroundTruth> = messages(&records, "ground_truth");
    assert!(
        truth.last().unwrap().head_m[2] > 1.0,
        "{:?}",
        truth.last().unwrap().head_m
    );
    let log_path = std::path::PathBuf::from(s["log"].as_str().unwrap());
    // The official MCAP reader: every topic with its JSON schema, the counts of the logger's own
    // summary, config and scenario attached.
    let c = mcap_check(&log_path);
    assert_eq!(c["torn"], serde_json::Value::Null, "{c}");
    let Some(Record::Summary { topics }) = records.last() else {
        panic!()
    };
    for t in topics {
        let (topic, n) = (&t.topic, &t.messages);
        // The reader lists the topics it read messages of (none of an unused one).
        assert_eq!(c["topics"][topic].as_u64().unwrap_or(0), *n, "{topic}: {c}");
        assert_eq!(
            c["summary_counts"][topic].as_u64(),
            Some(*n),
            "{topic}: {c}"
        );
        assert_eq!(c["schemas"][topic][1], "jsonschema", "{c}");
        assert_eq!(c["schemas"][topic][2], "json", "{c}");
    }
    assert_eq!(
        c["attachments"],
        serde_json::json!(["stack.toml", "scenario.toml"])
    );
    // Foxglove's view of the same log: its channels decoded by the schemas in the file.
    let f = foxglove_check(&log_path);
    assert_eq!(f["problems"], serde_json::json!([]), "{f}");
    let targets = c["topics"]["joint_targets"].as_u64().unwrap();
    assert_eq!(
        f["tf"].as_u64(),
        Some(targets),
        "a /tf message every tick: {f}"
    );
    assert!(
        f["present_ticks"].as_u64().unwrap() as f64 > 0.95 * targets as f64,
        "the present tree from the first servo states on (the script checks every tick): {f}"
    );
    assert_eq!(
        f["pipe_entities"],
        serde_json::json!(["curve", "pipe/fitting1", "pipe/fitting2", "pipe/fitting3"]),
        "{f}"
    );
    for (topic, schema) in pipesnake_scene::TOPICS {
        assert_eq!(c["schemas"][topic][0], schema, "{c}");
        assert_eq!(c["schemas"][topic][1], "protobuf", "{c}");
    }
    figures_show_what_they_claim(&log_path, &plans, &dir.join("figures"));
    // log info agrees, and log echo prints the topic.
    let out = pipesnake(&["log", "info", "--json", log_path.to_str().unwrap()]);
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["clean_stop"], true);
    for t in info["topics"].as_array().unwrap() {
        assert_eq!(t["gaps"], 0, "{t}");
        let n = topics
            .iter()
            .find(|x| x.topic == t["topic"].as_str().unwrap())
            .unwrap()
            .messages;
        assert_eq!(t["messages"].as_u64(), Some(n), "{t}");
    }
    let plan_rate = info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "plan")
        .unwrap()["rate_hz"]
        .as_f64()
        .unwrap();
    // 100 Hz of simulated time at the pace the run achieved (8× asked; a loaded machine gives
    // less: CI once ran this at 6.3×, and the check is of log info's rate, not of the machine).
    let pace = s["sim_duration_s"].as_f64().unwrap() / s["wall_duration_s"].as_f64().unwrap();
    assert!(
        (plan_rate - 100.0 * pace).abs() < 0.1 * 100.0 * pace,
        "100 Hz at {pace:.2}x real time: {plan_rate}"
    );
    let out = pipesnake(&[
        "log",
        "echo",
        log_path.to_str().unwrap(),
        "plan",
        "--limit",
        "3",
    ]);
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[2]["header"]["seq"], 3);
    let out = pipesnake(&["log", "echo", log_path.to_str().unwrap(), "nonsense"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no topic `nonsense`; the log has: "));
    // Every hop has a latency from the stamps (figures are reported, not asserted as goals).
    let json = dir.join("latency.json");
    let out = pipesnake(&[
        "log",
        "latency",
        log_path.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rows.as_array().unwrap().len(), 5);
    for row in rows.as_array().unwrap() {
        assert!(row["count"].as_u64().unwrap() > 1000, "{row}");
        assert!(row["p50_us"].as_f64().unwrap() >= 0.0, "{row}");
    }
    // Replay recomputes every joint target bit for bit.
    let out = pipesnake(&["replay", "--verify", log_path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let n: usize = text.split_whitespace().next().unwrap().parse().unwrap();
    assert!(n > 10_000, "{text}");
    assert!(text.contains(" plans re-planned from the logged operator commands bit for bit (0 planner restarts followed)"), "{text}");
    // A tampered log is caught at its tick and field.
    let tampered = dir.join("tampered.mcap");
    let mut changed = None;
    let (mut records, _) = pipesnake_log::read(&log_path).unwrap();
    for r in &mut records {
        if let pipesnake_log::Record::Message { topic, msg, .. } = r {
            let mut v: serde_json::Value = serde_json::from_str(msg.get()).unwrap();
            let tick = v["header"]["tick"].as_u64().unwrap_or(0);
            if changed.is_none() && topic == "joint_targets" && tick >= 5000 {
                changed = Some(tick);
                let x = v["pitch_rad"][3].as_f64().unwrap();
                v["pitch_rad"][3] = serde_json::json!(x + 1e-12);
                *msg = serde_json::value::RawValue::from_string(v.to_string()).unwrap();
            }
        }
    }
    let tick = changed.expect("no joint targets beyond tick 5000");
    pipesnake_log::write(&tampered, &records).unwrap();
    let out = pipesnake(&["replay", "--verify", tampered.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("tick {tick}:")) && err.contains("pitch_rad[3]"),
        "{err}"
    );
    // A log from before pipesnake/TargetCurve/v3, its curves without `axle_radius_m`, verifies
    // (the kinematics refuses a curve without it; the replay takes it from the logged scenario).
    let (mut records, _) = pipesnake_log::read(&log_path).unwrap();
    let mut stripped = 0;
    for r in &mut records {
        if let pipesnake_log::Record::Message { topic, msg, .. } = r {
            if topic == "curve" {
                let mut v: serde_json::Value = serde_json::from_str(msg.get()).unwrap();
                let radius = v.as_object_mut().unwrap().remove("axle_radius_m");
                assert!(radius.is_some_and(|r| r.as_f64() > Some(0.05)), "{v}");
                *msg = serde_json::value::RawValue::from_string(v.to_string()).unwrap();
                stripped += 1;
            }
        }
    }
    assert!(stripped > 0);
    let old = dir.join("before-curve-v3.mcap");
    pipesnake_log::write(&old, &records).unwrap();
    let out = pipesnake(&["replay", "--verify", old.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A well-formed log with a field out of range: every reader names it and none panics.
    let (mut records, _) = pipesnake_log::read(&log_path).unwrap();
    let mut bad_tick = None;
    for r in &mut records {
        if let pipesnake_log::Record::Message { topic, msg, .. } = r {
            if topic == "plan" && bad_tick.is_none() {
                let mut v: serde_json::Value = serde_json::from_str(msg.get()).unwrap();
                bad_tick = v["header"]["tick"].as_u64();
                v["modules"] = serde_json::json!(200);
                *msg = serde_json::value::RawValue::from_string(v.to_string()).unwrap();
            }
        }
    }
    let out_of_range = dir.join("out-of-range.mcap");
    pipesnake_log::write(&out_of_range, &records).unwrap();
    let bad = out_of_range.to_str().unwrap();
    let figures = dir.join("bad-figures");
    for args in [
        vec!["replay", "--verify", bad],
        vec!["plot", bad, "--out", figures.to_str().unwrap()],
        vec!["view", "--log", bad, "--port", "0"],
        vec!["log", "info", bad],
        vec!["log", "echo", bad, "plan"],
        vec!["log", "latency", bad],
        vec!["log", "torques", bad],
    ] {
        let out = pipesnake(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            matches!(out.status.code(), Some(1 | 2)) && !err.contains("panicked"),
            "{args:?}: {:?} {err}",
            out.status
        );
        assert!(
            err.contains(&format!("plan message 1 (tick {})", bad_tick.unwrap()))
                && err.contains("modules = 200: at most 8"),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn case2_runs_to_completion() {
    let dir = temp_dir("case2");
    let out = finish(start_run(&scenario("case2"), &dir, SCALE));
    assert_finished(&out, &dir);
    every_topic_without_gaps(&log(&dir));
}

/// Case 1 with `[kinematics] fit = "on-curve"`: every logged joint-target message, placed in the
/// pipe by forward kinematics and its braced modules where the fit puts them, keeps every wheel
/// within 0.5 mm of the press margin (the commands, not the simulated servos: their lag behind
/// late targets depends on how loaded the machine is — 4 to 9 mm seen), and `replay --verify`
/// recomputes the run with the fit its config names.
#[test]
fn case1_with_the_on_curve_fit() {
    on_curve_run("case1", 0.0);
}

/// Case 4 the same way: a yaw bend for the body, where the kinematics process runs F7 with the
/// axle line's distance from the pipe's axis that the curve message carries
/// (`pipesnake/TargetCurve/v3`): the commanded wheels on the wall within 0.5 mm of the margin,
/// some middle axle beside the line, the run replayed bit for bit.
#[test]
fn case4_with_the_on_curve_fit() {
    on_curve_run("case4", 0.005);
}

/// `case` through the stack with the on-curve fit; `beside_m`: how far beside the line some
/// logged body's middle axle must be (F7 at work; 0: not asked).
fn on_curve_run(case: &str, beside_m: f64) {
    use pipesnake_control::fit::fit_on_curve;
    use pipesnake_control::fk::place_on_curve_at;
    let dir = temp_dir(&format!("{case}-on-curve"));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("base.toml");
    std::fs::write(&config, "[kinematics]\nfit = \"on-curve\"\n").unwrap();
    let out = finish(start_run_with(&scenario(case), &dir, SCALE, Some(&config)));
    let s = assert_finished(&out, &dir);
    let robot = pipesnake_control::robot::RobotParams::default();
    let loaded = pipesnake_types::scenario::Scenario::load(&scenario(case), &robot).unwrap();
    let d = &loaded.designed;
    let records = log(&dir);
    let plans: std::collections::HashMap<u64, Plan> = messages::<Plan>(&records, "plan")
        .into_iter()
        .map(|p| (p.header.tick, p))
        .collect();
    let (mut worst, mut checked, mut beside) = (f64::NEG_INFINITY, 0, 0.0f64);
    for t in messages::<JointTargets>(&records, "joint_targets") {
        let Some(plan) = plans.get(&t.header.tick) else {
            continue;
        };
        let plan = plan.to_control().unwrap();
        let n = t.units as usize;
        let fitted = fit_on_curve(&d.curve, d.contact(), &plan, &robot);
        let arcs = fitted.axle_s_m;
        beside = fitted
            .axle_lateral_m
            .iter()
            .fold(beside, |b, x| b.max(x.abs()));
        let body = place_on_curve_at(
            &t.yaw_rad[..n],
            &t.pitch_rad[..n - 1],
            &plan,
            &arcs,
            &d.curve,
            d.curve_contact_offset_m,
            &robot,
        );
        for a in 0..n {
            worst = worst.max(d.bore.wheel_penetration_m(
                &body.axle_m[a],
                &body.axle_direction(a),
                robot.wheel_radius_m,
                robot.wheel_rim_offset_m,
            ));
        }
        checked += 1;
    }
    assert!(checked > 10_000, "{checked} targets checked");
    assert!(
        beside >= beside_m,
        "middle axles at most {beside} m beside the line"
    );
    let margin = d.anti_slip.press_margin_m;
    assert!(
        worst - margin <= 0.0005,
        "worst commanded penetration {worst} m"
    );
    let out = pipesnake(&["replay", "--verify", s["log"].as_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("bit for bit by the on-curve fit"),
        "{stdout}"
    );
}

/// Kills `binary` once the head is in the vertical pipe and checks the run still completes.
fn kill_mid_run(binary: &str, name: &str) -> (std::path::PathBuf, serde_json::Value, Vec<Record>) {
    kill_mid_run_after(binary, name, |_| {})
}

/// [`kill_mid_run`], doing `before_kill` with the run's directory first.
fn kill_mid_run_after(
    binary: &str,
    name: &str,
    before_kill: impl FnOnce(&std::path::Path),
) -> (std::path::PathBuf, serde_json::Value, Vec<Record>) {
    let dir = temp_dir(name);
    let child = start_run(&scenario("case1"), &dir, SCALE);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.7, Duration::from_secs(120));
    before_kill(&dir);
    let pid = pid_of(binary, &dir).unwrap_or_else(|| panic!("{binary} is not running"));
    kill(pid, libc::SIGKILL);
    let out = finish(child);
    let s = assert_finished(&out, &dir);
    let unit = format!("{binary}.service");
    assert!(s["restarts"][&unit].as_u64().unwrap_or(0) >= 1, "{s}");
    let records = log(&dir);
    (dir, s, records)
}

#[test]
fn killed_kinematics_is_restarted_and_the_robot_holds_meanwhile() {
    let (_dir, s, records) = kill_mid_run("pipesnake-kinematics", "kill-kinematics");
    assert!(
        s["safe_state_ticks"].as_u64().unwrap() > 0,
        "the simulator never held the safe state"
    );
    let servos: Vec<ServoState> = messages(&records, "servo_state");
    let truth: Vec<GroundTruth> = messages(&records, "ground_truth");
    // Every stretch of consecutive safe-state ticks (the one after the kill, and any a loaded
    // machine adds): within it the head and the body stay exactly where they were.
    let mut stretches: Vec<Vec<&GroundTruth>> = vec![];
    let mut in_safe = false;
    for t in &truth {
        if t.safe_state == 1 {
            if !in_safe {
                stretches.push(vec![]);
            }
            stretches.last_mut().unwrap().push(t);
        }
        in_safe = t.safe_state == 1;
    }
    let longest_in_vertical = stretches
        .iter()
        .filter(|s| s[0].head_s_m > 2.6)
        .map(|s| s.len())
        .max()
        .unwrap_or(0);
    assert!(
        longest_in_vertical > 5,
        "{longest_in_vertical} safe-state ticks in the vertical pipe"
    );
    for stretch in &stretches {
        for t in stretch {
            assert_eq!(t.head_s_m, stretch[0].head_s_m, "the robot slid while held");
            assert_eq!(t.axle_m, stretch[0].axle_m, "the body moved while held");
        }
    }
    for st in servos.iter().filter(|st| st.safe_state == 1) {
        for u in 0..st.units as usize {
            assert_eq!(st.yaw[u].torque_on, 1, "joints go limp");
            if u > 0 {
                assert_eq!(st.wheel[u].speed_rad_s, 0.0, "wheels still turning");
            }
        }
    }
}

#[test]
fn killed_planner_resumes_where_it_was() {
    // Its state slot's file removed first (a cleaner, an operator): within its check period
    // the planner makes it again and keeps its state there, so the restart still resumes.
    let (_dir, _s, records) = kill_mid_run_after("pipesnake-planner", "kill-planner", |dir| {
        let state = dir.join("planner.state");
        std::fs::remove_file(&state).unwrap();
        let t0 = std::time::Instant::now();
        let stored = loop {
            if let Ok(Some((tick, _))) = pipesnake_runtime::slot::load(&state) {
                break tick;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "the state slot was not made again"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        // And it goes on storing there.
        std::thread::sleep(Duration::from_millis(200));
        let (later, _) = pipesnake_runtime::slot::load(&state).unwrap().unwrap();
        assert!(later > stored, "stored at tick {stored}, then nothing more");
    });
    let plans: Vec<Plan> = messages(&records, "plan");
    let max_step = 0.1 * 0.01 + 1e-9; // max head speed × dt
    let mut restarts = 0;
    for w in plans.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if b.header.seq <= a.header.seq {
            restarts += 1;
        }
        let dt = b.header.tick as i64 - a.header.tick as i64;
        assert!(
            dt == 0 || dt == 1,
            "plan ticks jump from {} to {}",
            a.header.tick,
            b.header.tick
        );
        assert!(
            (b.head_s_m - a.head_s_m).abs() <= max_step + 0.02 * 0.01,
            "s_h jumps {} -> {}",
            a.head_s_m,
            b.head_s_m
        );
    }
    assert_eq!(restarts, 1, "the log shows one planner restart");
    // The replay re-plans across the restart from the logged commands, bit for bit.
    let out = pipesnake(&["replay", "--verify", _s["log"].as_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("(1 planner restarts followed)"), "{text}");
}

/// `pipesnake plot` draws every figure as SVG and PNG, and the mode figure has one band per
/// module whose colours change where the logged plans change mode.
fn figures_show_what_they_claim(log: &std::path::Path, plans: &[Plan], out: &std::path::Path) {
    let o = pipesnake(&[
        "plot",
        log.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in ["modes", "omega_add", "joints", "tracking", "shape"] {
        let png = out.join(format!("{name}.png"));
        let decoder = png::Decoder::new(std::fs::File::open(&png).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert!(
            info.width >= 1000 && info.height >= 300,
            "{name}: {}x{}",
            info.width,
            info.height
        );
        let colours: std::collections::HashSet<&[u8]> =
            buf[..info.buffer_size()].chunks(3).collect();
        assert!(colours.len() > 10, "{name}.png is (nearly) blank");
        assert!(std::fs::read_to_string(out.join(format!("{name}.svg")))
            .unwrap()
            .contains("<svg"));
    }
    // The plant's figure is for physics runs only.
    assert!(
        !out.join("plant.png").exists(),
        "a plant figure of a kinematic run"
    );
    // The band rectangles of modes.svg: (y, x, width, colour), legend swatches excluded.
    let svg = std::fs::read_to_string(out.join("modes.svg")).unwrap();
    let colour_of = |mode: u8| ["#D62728", "#FF9D00", "#1F77B4", "#2CA02C"][mode as usize];
    let attr = |r: &str, k: &str| -> String {
        let at = r.find(&format!(" {k}=\"")).unwrap() + k.len() + 3;
        r[at..].split('"').next().unwrap().to_string()
    };
    let mut rows: std::collections::BTreeMap<i64, Vec<(f64, f64, String)>> = Default::default();
    for r in svg.split("<rect").skip(1) {
        let fill = attr(r, "fill");
        if !(0..4).any(|m| colour_of(m) == fill) || attr(r, "height").parse::<f64>().unwrap() < 20.0
        {
            continue;
        }
        let (y, x, w) = (attr(r, "y"), attr(r, "x"), attr(r, "width"));
        rows.entry(y.parse().unwrap()).or_default().push((
            x.parse().unwrap(),
            w.parse().unwrap(),
            fill,
        ));
    }
    let m = plans[0].modules as usize;
    assert_eq!(rows.len(), m, "one band per module: {rows:?}");
    let t_end = plans.last().unwrap().header.tick as f64 * plans[0].dt_s;
    for (k, bands) in rows.values_mut().enumerate() {
        bands.sort_by(|a, b| a.0.total_cmp(&b.0));
        let x0 = bands[0].0;
        let x1 = bands.last().map(|b| b.0 + b.1).unwrap();
        // The logged mode changes of module k (top band: module 1).
        let mut changes = vec![];
        for w in plans.windows(2) {
            if w[0].mode[k] != w[1].mode[k] {
                changes.push((w[1].header.tick as f64 * w[1].dt_s, w[1].mode[k]));
            }
        }
        let sequence: Vec<&str> = bands.iter().map(|b| b.2.as_str()).collect();
        let mut expected = vec![colour_of(plans[0].mode[k])];
        expected.extend(changes.iter().map(|c| colour_of(c.1)));
        assert_eq!(sequence, expected, "module {}: band colours", k + 1);
        for (band, (t, _)) in bands.iter().skip(1).zip(&changes) {
            let t_drawn = (band.0 - x0) / (x1 - x0) * t_end;
            let px = (x1 - x0) / t_end;
            assert!(
                (t_drawn - t).abs() * px <= 1.5,
                "module {}: change at {t} s drawn at {t_drawn} s",
                k + 1
            );
        }
    }
}

/// The official MCAP reader's view of a log (tests/mcap_check.py, PyPI `mcap`).
fn mcap_check(path: &std::path::Path) -> serde_json::Value {
    let out = std::process::Command::new("python3")
        .arg(root().join("tests/mcap_check.py"))
        .arg(path)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "tests/mcap_check.py needs Python's mcap package (pip install mcap; .ci/run installs it): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `run --foxglove`: a Foxglove WebSocket client (tests/foxglove_client.py) connects to the
/// live run, subscribes, and receives the scene and the stack's topics; its attempt to publish
/// an operator command is refused, and the run goes on to the end unaffected.
#[test]
fn a_live_foxglove_client_sees_the_robot_and_cannot_command_it() {
    let dir = temp_dir("foxglove-live");
    let addr = format!("127.0.0.1:{}", free_port());
    let child = start_run_args(&scenario("case1"), &dir, 4.0, None, &["--foxglove", &addr]);
    wait_for_head(&prefix(&dir), 0.3, Duration::from_secs(60));
    let out = std::process::Command::new("python3")
        .arg(root().join("tests/foxglove_client.py"))
        .arg(format!("ws://{addr}"))
        .arg("30")
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "tests/foxglove_client.py needs Python's websockets and protobuf (deploy/setup.sh --test): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(c["subprotocol"], "foxglove.sdk.v1", "{c}");
    assert_eq!(
        c["server_info"]["capabilities"],
        serde_json::json!([]),
        "{c}"
    );
    for (topic, schema) in pipesnake_scene::TOPICS {
        assert_eq!(c["channels"][topic][0], schema, "{c}");
    }
    assert_eq!(c["channels"]["plan"][0], "pipesnake/Plan/v6", "{c}");
    for topic in [
        "/tf",
        "/scene/pipe",
        "/scene/robot",
        "plan",
        "joint_targets",
    ] {
        assert!(
            c["received"][topic].as_u64().unwrap_or(0) > 0,
            "{topic}: {c}"
        );
    }
    assert_eq!(c["tf_frames"], 44, "both trees of 22 links: {c}");
    assert_eq!(
        c["pipe_entities"],
        serde_json::json!(["curve", "pipe/fitting1", "pipe/fitting2", "pipe/fitting3"])
    );
    // Live: the plans it got are the robot's current ones, moving.
    let ticks = c["plan_ticks"].as_array().unwrap();
    assert!(ticks[1].as_u64() > ticks[0].as_u64(), "{c}");
    // Publishing is refused, and nothing reached the stack: the robot finishes as scripted.
    let statuses: Vec<&str> = c["statuses"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["message"].as_str().unwrap())
        .collect();
    assert!(
        statuses.contains(&"Server does not support clientPublish capability"),
        "{c}"
    );
    let out = finish(child);
    let s = assert_finished(&out, &dir);
    assert_eq!(s["restarts"], serde_json::json!({}), "{s}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(&format!("ws://{addr}")), "{stdout}");
    let ops: Vec<pipesnake_types::messages::OperatorCommand> = messages(&log(&dir), "operator");
    assert!(
        ops.iter().all(|o| o.source == 1),
        "every operator command is the scripted operator's"
    );
}

/// The Foxglove channels of a log, decoded by their own schemas and checked against the stack's
/// channels (tests/foxglove_check.py, PyPI `mcap` and `protobuf`).
fn foxglove_check(path: &std::path::Path) -> serde_json::Value {
    let out = std::process::Command::new("python3")
        .arg(root().join("tests/foxglove_check.py"))
        .arg(path)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "tests/foxglove_check.py needs Python's mcap and protobuf packages (deploy/setup.sh --test installs them): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn killed_logger_leaves_a_readable_file_and_its_successor_a_new_one() {
    let dir = temp_dir("kill-logger");
    let child = start_run(&scenario("case1"), &dir, SCALE);
    let prefix = prefix(&dir);
    wait_for_head(&prefix, 2.7, Duration::from_secs(120));
    // Past at least one sync interval (1 s), so that a chunk has been closed and synced.
    std::thread::sleep(Duration::from_millis(1500));
    let pid = pid_of("pipesnake-logger", &dir).expect("the logger is not running");
    kill(pid, libc::SIGKILL);
    let out = finish(child);
    // The robot got to the end, but what came while no logger ran is in no file: the run is not
    // on record, and says so.
    assert_eq!(out.status.code(), Some(1));
    let s = summary(&dir);
    assert_eq!(s["finished"], false, "{s}");
    assert_eq!(s["regions_passed"], s["regions_total"], "{s}");
    assert!(
        s["reason"]
            .as_str()
            .unwrap()
            .contains("the logger restarted 1 time"),
        "{s}"
    );
    let first = std::path::PathBuf::from(s["log"].as_str().unwrap());
    // Our reader: everything up to the last synced chunk, the tear named.
    let (records, torn) = pipesnake_log::read(&first).unwrap();
    assert!(torn.is_some(), "the killed logger's file has no end");
    let plans: Vec<Plan> = messages(&records, "plan");
    assert!(plans.len() > 100, "{} plans survived", plans.len());
    assert!(plans
        .windows(2)
        .all(|w| w[1].header.seq == w[0].header.seq + 1));
    // The official reader reads the same file as far.
    let c = mcap_check(&first);
    assert_eq!(
        c["topics"]["plan"].as_u64().unwrap() as usize,
        plans.len(),
        "{c}"
    );
    // The restarted logger wrote <prefix>.1.mcap, complete, and left the first file alone.
    let second = first.with_extension("1.mcap");
    let (records, torn) = pipesnake_log::read(&second).unwrap();
    assert_eq!(torn, None);
    assert!(matches!(records.last(), Some(Record::Summary { .. })));
    let later: Vec<Plan> = messages(&records, "plan");
    assert!(later.first().unwrap().header.tick > plans.last().unwrap().header.tick);
    // The two files verify as one log, across the hole between them.
    let out = pipesnake_e2e::pipesnake(&["replay", "--verify", first.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("2 files, 1 hole(s) between them"), "{text}");
    let number = |line: &str, word: usize| -> usize {
        text.lines()
            .find(|l| l.contains(line))
            .and_then(|l| l.split_whitespace().nth(word))
            .and_then(|n| n.trim_start_matches('(').parse().ok())
            .unwrap_or_else(|| panic!("{text}"))
    };
    let verified = number("plans re-planned", 0);
    // Every plan verified but the seed after the hole and those whose operator command came
    // while no logger ran (a few ticks: the next command replaces it).
    let unverified = number("hole(s) between them", 8);
    assert!(unverified < 20, "{text}");
    assert_eq!(
        verified + 1 + unverified,
        plans.len() + later.len(),
        "{text}"
    );
}

/// A file system of `size`, mounted at `at` for as long as it lives (tmpfs: needs root, which the
/// CI machine and this one give the tests). A real full disk, not a mock of one.
struct Tmpfs(std::path::PathBuf);

impl Tmpfs {
    fn mount(at: &std::path::Path, size: &str) -> Tmpfs {
        std::fs::create_dir_all(at).unwrap();
        let out = std::process::Command::new("mount")
            .args([
                "-t",
                "tmpfs",
                "-o",
                &format!("size={size}"),
                "pipesnake-e2e",
            ])
            .arg(at)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "mounting a tmpfs at {} (the test needs root): {}",
            at.display(),
            String::from_utf8_lossy(&out.stderr)
        );
        Tmpfs(at.to_path_buf())
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

/// The logger's newest `Health` that satisfies `pred`, waited for.
fn wait_for_logger(
    prefix: &str,
    timeout: Duration,
    pred: impl Fn(&pipesnake_types::messages::Health) -> bool,
) -> pipesnake_types::messages::Health {
    use pipesnake_types::codes::ProcessKind;
    let ipc = pipesnake_runtime::Ipc::new(prefix, "e2e-health").unwrap();
    let mut health = ipc
        .subscriber::<pipesnake_types::messages::Health>(64)
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let mut found = None;
        health
            .drain(|h| {
                if h.process() == Ok(ProcessKind::Logger) && pred(h) {
                    found = Some(*h);
                }
            })
            .unwrap();
        if let Some(h) = found {
            return h;
        }
        assert!(t0.elapsed() < timeout, "the logger never reported that");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_full_disk_degrades_the_logger_never_the_robot_and_fails_the_run() {
    use pipesnake_types::codes::ProcessState;
    let dir = temp_dir("disk-full");
    let logs = dir.join("disk");
    // A whole case-1 log (with its Foxglove channels) is about 15 MB.
    let _disk = Tmpfs::mount(&logs, "32m");
    // 31 MiB of ballast leaves about 1 MiB for the log: full a few seconds into case 1.
    let ballast = logs.join("ballast");
    std::fs::write(&ballast, vec![0u8; 31 << 20]).unwrap();
    let base = dir.join("base.toml");
    std::fs::write(&base, "[logger]\nresume_free_bytes = 2097152\n").unwrap();
    let child = start_run_with(&scenario("case1"), &logs, SCALE, Some(&base));
    let prefix = prefix(&logs);
    // The disk fills: the logger says it is degraded, counting what it cannot write.
    let down = wait_for_logger(&prefix, Duration::from_secs(60), |h| {
        h.state() == Ok(ProcessState::Degraded) && h.faults > 0
    });
    // Room again: it goes on in a new file, and stops counting.
    std::fs::remove_file(&ballast).unwrap();
    let up = wait_for_logger(&prefix, Duration::from_secs(10), |h| {
        h.state() == Ok(ProcessState::Running) && h.faults > down.faults
    });
    let out = finish(child);
    let s = summary(&logs);
    // The robot was never held for it: it reached the end, every fitting passed, within bounds.
    assert_eq!(s["regions_passed"], s["regions_total"], "{s}");
    assert_eq!(s["fault_hold_ticks"], 0, "{s}");
    // Case 1 takes 117.9 s unheld; a busy machine adds holds of its own (the servos a few
    // ticks behind, an operator command late), none for the disk.
    let held: u64 = s["held_ticks"]
        .as_object()
        .unwrap()
        .values()
        .map(|n| n.as_u64().unwrap())
        .sum();
    let moving_s = s["sim_duration_s"].as_f64().unwrap() - held as f64 * 0.01;
    assert!(moving_s < 120.0, "{moving_s} s moving: {s}");
    assert!(s["worst_penetration_m"].as_f64().unwrap() < 0.05, "{s}");
    // No crash loop, and a run whose log has a hole is not reported as finished.
    assert!(
        s["restarts"].get("pipesnake-logger.service").is_none(),
        "{s}"
    );
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(s["finished"], false, "{s}");
    // The cause named: the logger's hole. The planner's state slot is on the same disk, but
    // its blocks were reserved when it was opened: the robot's state was kept all along.
    let reason = s["reason"].as_str().unwrap();
    assert!(reason.contains("the logger could not write"), "{s}");
    assert!(!reason.contains("the planner counted"), "{s}");
    assert_eq!(s["faults"]["planner"], 0, "{s}");
    // The first file reads to its last whole chunk; the second is complete, and its summary
    // counts what was not written.
    let first = std::path::PathBuf::from(s["log"].as_str().unwrap());
    let (records, _torn) = pipesnake_log::read(&first).unwrap();
    let plans: Vec<Plan> = messages(&records, "plan");
    assert!(plans.len() > 50, "{} plans in the first file", plans.len());
    let second = first.with_extension("1.mcap");
    let (records, torn) = pipesnake_log::read(&second).unwrap();
    assert_eq!(torn, None);
    let Some(Record::Summary { topics }) = records.last() else {
        panic!("the second file has no summary");
    };
    let unrecorded: u64 = topics.iter().map(|t| t.unrecorded).sum();
    assert!(unrecorded >= up.faults, "{topics:?}");
    let plan = topics.iter().find(|t| t.topic == "plan").unwrap();
    assert!(plan.unrecorded > 0, "{topics:?}");
    // Each plan was written or counted: none vanished unaccounted.
    let later: Vec<Plan> = messages(&records, "plan");
    let out = pipesnake_e2e::pipesnake(&["replay", "--verify", first.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("2 files, 1 hole(s) between them"), "{text}");
    assert_eq!(
        plans.len() as u64 + later.len() as u64 + plan.unrecorded,
        plan.messages,
        "{topics:?}"
    );
}

#[test]
fn killed_input_is_restarted() {
    kill_mid_run("pipesnake-input", "kill-input");
}

#[test]
fn bad_scenario_is_exit_2_naming_file_and_field_and_starts_nothing() {
    let dir = temp_dir("bad");
    let bad = dir.join("bad.toml");
    let text = std::fs::read_to_string(scenario("case1"))
        .unwrap()
        .replace("radius_m = 0.15", "radius_m = 0.02");
    std::fs::write(&bad, text).unwrap();
    let out = std::process::Command::new(bin_dir().join("pipesnake"))
        .args(["run", "--scenario"])
        .arg(&bad)
        .arg("--log-dir")
        .arg(dir.join("logs"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("route.fittings[1].radius_m"),
        "{err}"
    );
    assert!(
        !dir.join("logs/stack.toml").exists(),
        "something was started"
    );
    // A malformed file: the line is named.
    std::fs::write(&bad, "name = \"x\"\n[route\n").unwrap();
    let out = std::process::Command::new(bin_dir().join("pipesnake"))
        .args(["run", "--scenario"])
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 2"));
    // A bad stack config for a process: exit 2.
    let cfg = dir.join("stack.toml");
    std::fs::write(&cfg, "rate_hz = 0\n").unwrap();
    let out = std::process::Command::new(bin_dir().join("pipesnake-planner"))
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("rate_hz"));
}

#[test]
fn a_missing_gamepad_is_waited_for() {
    let dir = temp_dir("gamepad");
    let cfg = dir.join("stack.toml");
    std::fs::write(
        &cfg,
        format!(
            "prefix = \"gp{}\"\n[input]\nsource = \"gamepad\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let child = std::process::Command::new(bin_dir().join("pipesnake-input"))
        .arg("--config")
        .arg(&cfg)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let prefix = format!("gp{}", std::process::id());
    let ipc = pipesnake_runtime::Ipc::new(&prefix, "e2e").unwrap();
    let mut cmds = ipc
        .subscriber::<pipesnake_types::messages::OperatorCommand>(64)
        .unwrap();
    let mut seen = 0;
    for _ in 0..100 {
        std::thread::sleep(Duration::from_millis(20));
        cmds.drain(|c| {
            assert_eq!(
                (c.connected, c.head_speed_m_s, c.omega_add_rad_s),
                (0, 0.0, 0.0)
            );
            seen += 1;
        })
        .unwrap();
    }
    assert!(
        seen > 20,
        "the heartbeat goes on without a gamepad ({seen})"
    );
    kill(child.id() as i32, libc::SIGTERM);
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("waiting for a gamepad"));
}

#[test]
fn case1_twice_gives_bit_identical_joint_targets() {
    type Row = ([u64; 17], [u64; 17], [u64; 17]);
    // Per run: the moving plans in order (head and lengths, bit for bit) and the targets computed
    // for them, keyed by the plan's ordinal among moving plans. Ticks at which the planner held
    // (waiting for the simulator at the start, a heartbeat late on a loaded machine) are other
    // inputs, and a plan the kinematics skipped because a newer one was already waiting has no
    // targets; neither is a different output for the same input.
    // A run of its own, beside (or after) the shared one the other case-1 test reads.
    let dir = temp_dir("determinism");
    let own = (
        dir.clone(),
        finish(start_run(&scenario("case1"), &dir, SCALE)),
    );
    let runs: Vec<(Vec<(u64, [u64; 8])>, std::collections::HashMap<usize, Row>)> =
        [&own, case1_run()]
            .into_iter()
            .map(|(dir, out)| {
                assert_finished(out, dir);
                let records = log(dir);
                let plans: Vec<Plan> = messages(&records, "plan");
                let moving: Vec<&Plan> = plans
                    .iter()
                    .filter(|p| {
                        p.head_rate_m_s != 0.0 || p.length_rate_m_s.iter().any(|r| *r != 0.0)
                    })
                    .collect();
                let ordinal: std::collections::HashMap<u64, usize> = moving
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (p.header.tick, i))
                    .collect();
                let targets: Vec<JointTargets> = messages(&records, "joint_targets");
                let by_ordinal = targets
                    .iter()
                    .filter_map(|t| {
                        ordinal.get(&t.header.tick).map(|&i| {
                            (
                                i,
                                (
                                    t.yaw_rad.map(f64::to_bits),
                                    t.pitch_rad.map(f64::to_bits),
                                    t.wheel_rad_s.map(f64::to_bits),
                                ),
                            )
                        })
                    })
                    .collect();
                (
                    moving
                        .iter()
                        .map(|p| (p.head_s_m.to_bits(), p.length_m.map(f64::to_bits)))
                        .collect(),
                    by_ordinal,
                )
            })
            .collect();
    let (plans_a, targets_a) = &runs[0];
    let (plans_b, targets_b) = &runs[1];
    assert!(plans_a.len() > 5000, "{}", plans_a.len());
    assert_eq!(plans_a, plans_b, "the plans differ");
    let common: Vec<usize> = targets_a
        .keys()
        .filter(|k| targets_b.contains_key(k))
        .copied()
        .collect();
    assert!(
        common.len() * 100 >= plans_a.len() * 95,
        "only {} of {} ticks have targets in both runs",
        common.len(),
        plans_a.len()
    );
    for k in common {
        assert_eq!(
            targets_a[&k], targets_b[&k],
            "joint targets differ for moving tick {k}"
        );
    }
}

#[test]
fn a_run_with_a_wheel_beyond_the_configured_bound_fails() {
    let dir = temp_dir("penetration-bound");
    let cfg = dir.join("base.toml");
    std::fs::write(&cfg, "[simulator]\nmax_penetration_m = 0.001\n").unwrap();
    let logs = dir.join("logs");
    let out = std::process::Command::new(bin_dir().join("pipesnake"))
        .args(["run", "--time-scale", "8", "--scenario"])
        .arg(scenario("case2"))
        .arg("--config")
        .arg(&cfg)
        .arg("--log-dir")
        .arg(&logs)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("beyond the wall, more than [simulator] max_penetration_m = 1.0 mm"),
        "{stdout}"
    );
    let s = summary(&logs);
    assert!(s["worst_penetration_m"].as_f64().unwrap() > 0.001, "{s}");
    assert_eq!(s["finished"], false);
}
