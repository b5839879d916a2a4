//! The `pipesnake analyze` commands against the paper's numbers (Section 7.1, Table 2).

use pipesnake_e2e::bin_dir;
use std::process::Command;

fn analyze(args: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("pipesnake"))
        .arg("analyze")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn force_reproduces_the_papers_figures() {
    let out = analyze(&["force", "--modules", "5", "--anti-slip", "2", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        (v["wheel_force_n"].as_f64().unwrap() - 973.33).abs() < 0.05,
        "{v}"
    );
    assert!(
        (v["weight_n"].as_f64().unwrap() - 88.17).abs() < 0.05,
        "{v}"
    );
    assert_eq!(v["can_lift"], true);
    assert!(v["friction_force_n"].as_f64().unwrap() > 0.0);
    assert!(v["no_slip"].is_boolean());
    // The virtual-work bound is twice eq. (13)'s friction.
    let (f, vw) = (
        v["friction_force_n"].as_f64().unwrap(),
        v["virtual_work_friction_force_n"].as_f64().unwrap(),
    );
    assert!((vw - 2.0 * f).abs() < 1e-9 * f, "{v}");
    // A slippery wall with one braced module does not hold the robot: eq. (13) fails.
    let out = analyze(&["force", "--anti-slip", "1", "--mu", "0.1", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["no_slip"], false);
    let text = String::from_utf8_lossy(&analyze(&["force"]).stdout).to_string();
    assert!(text.contains("973.33") && text.contains("88.16"), "{text}");
}

#[test]
fn geometry_gives_l_min_and_refuses_a_pipe_it_cannot_brace_in() {
    let out = analyze(&["geometry", "--press-margin-m", "0", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        (v["l_min_m"].as_f64().unwrap() - 0.2416).abs() < 0.0005,
        "{v}"
    );
    let out = analyze(&["geometry", "--diameter-m", "0.4"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("too wide"));
    let out = analyze(&["force", "--anti-slip", "9"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("anti_slip"));
}

#[test]
fn dxl_scan_and_set_against_the_emulator() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    let dir = pipesnake_e2e::temp_dir("dxl");
    let (mut emu, link) = pipesnake_e2e::start_emulator(2, &dir);
    let scan = || {
        let out = Command::new(bin_dir().join("pipesnake"))
            .args([
                "dxl",
                "scan",
                "--baud",
                "1000000",
                "--protocol",
                "2",
                "--max-id",
                "40",
                "--port",
            ])
            .arg(&link)
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let before = scan();
    assert!(before.contains("31 servo(s) found"), "{before}");
    assert!(
        before.contains("id   7  model  311 (MX-64)  protocol 2"),
        "{before}"
    );
    let out = Command::new(bin_dir().join("pipesnake"))
        .args([
            "dxl",
            "set",
            "--baud",
            "1000000",
            "--protocol",
            "2",
            "--id",
            "7",
            "--new-id",
            "35",
            "--return-delay",
            "0",
            "--port",
        ])
        .arg(&link)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let after = scan();
    assert!(
        !after.contains("id   7 ") && after.contains("id  35 "),
        "{after}"
    );
    // A servo that is not there is an error that names it.
    let out = Command::new(bin_dir().join("pipesnake"))
        .args([
            "dxl",
            "set",
            "--baud",
            "1000000",
            "--protocol",
            "2",
            "--id",
            "7",
            "--new-id",
            "9",
            "--port",
        ])
        .arg(&link)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("servo 7 does not answer"));
    pipesnake_e2e::kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
}

#[test]
fn dxl_scan_asks_again_when_a_reply_is_lost() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    // Servo 7 drops every second reply: a scan that asked once would miss it or its model.
    let dir = pipesnake_e2e::temp_dir("dxl-lossy");
    let (mut emu, link) = pipesnake_e2e::start_emulator_with(2, &dir, &["--fault", "7:drop=2"]);
    let out = Command::new(bin_dir().join("pipesnake"))
        .args([
            "dxl",
            "scan",
            "--baud",
            "1000000",
            "--protocol",
            "2",
            "--max-id",
            "12",
        ])
        .arg("--port")
        .arg(&link)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{text}");
    assert!(text.contains("12 servo(s) found"), "{text}");
    assert!(
        text.contains("id   7  model  311 (MX-64)  protocol 2"),
        "{text}"
    );
    pipesnake_e2e::kill(emu.id() as i32, libc::SIGTERM);
    let _ = emu.wait();
}

/// A stack config for the emulator at `link` on `protocol`, in `dir`.
fn bus_config(dir: &std::path::Path, link: &std::path::Path, protocol: u8) -> std::path::PathBuf {
    let path = dir.join("stack.toml");
    std::fs::write(
        &path,
        format!(
            "# the robot on its stand\n[driver]\nport = \"{}\"\nprotocol = {protocol}\n",
            link.display()
        ),
    )
    .unwrap();
    path
}

fn dxl(args: &[&str], config: &std::path::Path, stdin: &str) -> (Option<i32>, String) {
    use std::io::Write;
    let mut child = Command::new(bin_dir().join("pipesnake"))
        .arg("dxl")
        .args(args)
        .arg("--config")
        .arg(config)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!text.contains("panicked"), "{text}");
    (out.status.code(), text)
}

#[test]
fn dxl_check_finds_and_names_each_misconfiguration_and_how_to_fix_it() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    let dir = pipesnake_e2e::temp_dir("dxl-check");
    // Yaw 9 missing, yaw 5 left at 57600 bps, pitch 3 (id 14) in velocity mode.
    let (_emu, link) = pipesnake_e2e::start_emulator_with(
        2,
        &dir,
        &[
            "--missing",
            "9",
            "--servo-baud",
            "5=57600",
            "--mode",
            "14=1",
        ],
    );
    let config = bus_config(&dir, &link, 2);
    let (code, text) = dxl(&["check"], &config, "");
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("3 difference(s)"), "{text}");
    assert!(
        text.contains("yaw 9 (id 9): no answer at any common rate on either protocol"),
        "{text}"
    );
    let fix_baud = "pipesnake dxl set --port";
    assert!(
        text.contains("yaw 5 (id 5): no answer at 1000000 bps on protocol 2, but it answers at 57600 bps on protocol 2")
            && text.contains("--baud 57600 --protocol 2 --id 5 --baud-register 3"),
        "{text}"
    );
    assert!(
        text.contains("pitch 3 (id 14): operating mode 1 (velocity), a joint needs 3 (position)")
            && text.contains("--id 14 --mode 3"),
        "{text}"
    );
    assert!(text.contains("Hz wire-limited"), "{text}");
    // The fixes it names, run as it names them, leave only the missing servo.
    let port = link.to_str().unwrap();
    for args in [
        vec!["--baud", "57600", "--id", "5", "--baud-register", "3"],
        vec!["--baud", "1000000", "--id", "14", "--mode", "3"],
    ] {
        let out = Command::new(bin_dir().join("pipesnake"))
            .args(["dxl", "set", "--port", port, "--protocol", "2"])
            .args(&args)
            .output()
            .unwrap();
        assert!(out.status.success(), "{fix_baud} {args:?}: {out:?}");
    }
    let (code, text) = dxl(&["check"], &config, "");
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("1 difference(s)") && text.contains("yaw 9"),
        "{text}"
    );
}

#[test]
fn dxl_check_passes_a_robot_that_matches_its_config() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    let dir = pipesnake_e2e::temp_dir("dxl-check-ok");
    let (_emu, link) = pipesnake_e2e::start_emulator(1, &dir);
    let config = bus_config(&dir, &link, 1);
    let (code, text) = dxl(&["check"], &config, "");
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("every servo matches the config"), "{text}");
    assert_eq!(text.matches("  ok").count(), 31, "{text}");
}

/// `dxl wiggle` with the person watching played by the emulator: at each question, it is asked
/// (`watch ID`) which way the joint went, and the answer given is what it saw.
fn wiggle_watched(
    config: &std::path::Path,
    args: &[&str],
    emu: &mut pipesnake_e2e::Emulator,
    emu_out: &mut impl std::io::BufRead,
) -> (Option<i32>, String) {
    use std::io::{BufRead, Write};
    let mut child = Command::new(bin_dir().join("pipesnake"))
        .args(["dxl", "wiggle"])
        .args(args)
        .arg("--config")
        .arg(config)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut answers = child.stdin.take().unwrap();
    let mut text = String::new();
    let mut id = None;
    for line in std::io::BufReader::new(child.stdout.take().unwrap()).lines() {
        let line = line.unwrap();
        text.push_str(&line);
        text.push('\n');
        if let Some(rest) = line.split("(id ").nth(1) {
            id = rest.split(')').next().map(str::to_string);
        }
        if line.contains("did it turn the positive way?") {
            let id = id.clone().expect("a servo was named before the question");
            writeln!(emu.stdin.as_mut().unwrap(), "watch {id}").unwrap();
            let mut seen = String::new();
            emu_out.read_line(&mut seen).unwrap();
            text.push_str(&format!("[watching: {seen}]"));
            let answer = if seen.contains("turned positive") {
                "y"
            } else {
                "n"
            };
            writeln!(answers, "{answer}").unwrap();
        }
    }
    drop(answers);
    let out = child.wait_with_output().unwrap();
    text.push_str(&String::from_utf8_lossy(&out.stderr));
    assert!(!text.contains("panicked"), "{text}");
    (out.status.code(), text)
}

#[test]
fn dxl_wiggle_finds_a_reversed_servo_and_writes_its_sign() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    use std::io::BufRead;
    let dir = pipesnake_e2e::temp_dir("dxl-wiggle");
    // Pitch 3 (id 14) is mounted the other way round.
    let (mut emu, link) = pipesnake_e2e::start_emulator_with(1, &dir, &["--reversed", "14"]);
    let mut emu_out = std::io::BufReader::new(emu.stdout.take().unwrap());
    let mut banner = String::new();
    emu_out.read_line(&mut banner).unwrap();
    let config = bus_config(&dir, &link, 1);
    let before = std::fs::read_to_string(&config).unwrap();
    let pitch3 = ["--joint", "pitch 3"];
    let (code, text) = wiggle_watched(&config, &pitch3, &mut emu, &mut emu_out);
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("asked +57 ticks, measured +5"), "{text}");
    assert!(text.contains("servo 14 turned negative"), "{text}");
    assert!(
        text.contains("pitch 3 (id 14): reversed: its sign must be -1"),
        "{text}"
    );
    assert!(text.contains("run again with --write"), "{text}");
    assert_eq!(std::fs::read_to_string(&config).unwrap(), before);
    let (code, text) = wiggle_watched(
        &config,
        &["--joint", "pitch 3", "--write"],
        &mut emu,
        &mut emu_out,
    );
    assert_eq!(code, Some(0), "{text}");
    let after = std::fs::read_to_string(&config).unwrap();
    assert!(
        after.starts_with("# the robot on its stand"),
        "comments kept: {after}"
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("stack.toml.bak")).unwrap(),
        before
    );
    let c = pipesnake_types::config::StackConfig::load(&config).unwrap();
    for s in &c.driver.resolved("driver", 11).unwrap() {
        let want = if s.role.to_string() == "pitch 3" {
            -1.0
        } else {
            1.0
        };
        assert_eq!(s.sign, want, "{}", s.role);
    }
    // With its sign corrected it turns the positive way, seen from outside.
    let (code, text) = wiggle_watched(&config, &pitch3, &mut emu, &mut emu_out);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("asked -57 ticks") && text.contains("servo 14 turned positive"),
        "{text}"
    );
    // A wheel turns a quarter turn forward; no answer on stdin is an error naming the servo.
    let (code, text) = dxl(&["wiggle", "--joint", "wheel 7"], &config, "");
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("no answer for wheel 7 on stdin"), "{text}");
    let (code, text) = wiggle_watched(&config, &["--joint", "wheel 7"], &mut emu, &mut emu_out);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("asked +1024 ticks") && text.contains("turned positive"),
        "{text}"
    );
    let (code, text) = dxl(&["wiggle", "--joint", "elbow 1"], &config, "");
    assert_eq!(code, Some(2), "{text}");
    // A servo that does not move (here its overload alarm holds its torque off) is named.
    {
        use std::io::Write;
        writeln!(emu.stdin.as_mut().unwrap(), "shutdown 12").unwrap();
        let mut said = String::new();
        emu_out.read_line(&mut said).unwrap();
        assert!(said.contains("servo 12 shut down"), "{said}");
    }
    let (code, text) = dxl(&["wiggle", "--joint", "pitch 1"], &config, "y\n");
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("pitch 1 (id 12): asked +57 ticks, moved +0")
            && text.contains("1 did not move"),
        "{text}"
    );
}

#[test]
fn dxl_calibrate_records_zeros_and_refuses_a_bent_joint_or_a_servo_in_error() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    use pipesnake_types::config::StackConfig;
    let dir = pipesnake_e2e::temp_dir("dxl-calibrate");
    {
        // Yaw 3's horn sits 52 ticks off centre with the robot laid straight.
        let (_emu, link) = pipesnake_e2e::start_emulator_with(2, &dir, &["--position", "3=2100"]);
        let config = bus_config(&dir, &link, 2);
        let (code, text) = dxl(&["calibrate"], &config, "");
        assert_eq!(code, Some(0), "{text}");
        let specs = StackConfig::load(&config)
            .unwrap()
            .driver
            .resolved("driver", 11)
            .unwrap();
        let yaw3 = specs
            .iter()
            .find(|s| s.role.to_string() == "yaw 3")
            .unwrap();
        let want = -52.0 * std::f64::consts::TAU / 4096.0;
        assert!((yaw3.zero_offset_rad - want).abs() < 1e-12, "{text}");
        // Read with its new zero, the straight joint is at 0.
        let (code, text) = dxl(&["check"], &config, "");
        assert_eq!(code, Some(0), "{text}");
        assert!(!text.contains("0.080"), "{text}");
    }
    for (flag, value, named) in [
        (
            "--position",
            "15=2600",
            "pitch 4 (id 15): 48.5° from straight",
        ),
        ("--fault", "12:error=0x04", "pitch 1 (id 12): in error"),
    ] {
        let sub = dir.join(flag.trim_start_matches('-'));
        std::fs::create_dir_all(&sub).unwrap();
        let (_emu, link) = pipesnake_e2e::start_emulator_with(2, &sub, &[flag, value]);
        let config = bus_config(&sub, &link, 2);
        let before = std::fs::read_to_string(&config).unwrap();
        let (code, text) = dxl(&["calibrate"], &config, "");
        assert_eq!(code, Some(1), "{text}");
        assert!(text.contains(named) && text.contains("unchanged"), "{text}");
        assert_eq!(std::fs::read_to_string(&config).unwrap(), before);
    }
}

#[test]
fn dxl_check_names_a_bus_that_loses_replies() {
    // The emulator answers in real time: one bus at a time on 2 cores.
    let _one = pipesnake_e2e::one_at_a_time();
    // Servo 1 loses every second reply: each register is still read (asked again), but the
    // bus timing sees the losses, and a bus losing more than one in ten is a difference.
    let dir = pipesnake_e2e::temp_dir("dxl-check-lossy");
    let (_emu, link) = pipesnake_e2e::start_emulator_with(1, &dir, &["--fault", "1:drop=2"]);
    let config = bus_config(&dir, &link, 1);
    let (code, text) = dxl(&["check"], &config, "");
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("yaw 1       1   310"), "{text}");
    assert!(
        text.contains("1 difference(s)")
            && text.contains("transactions lost a reply: check the cable"),
        "{text}"
    );
}

/// `log export-urdf`: the robot of a stack config as URDF that a real XML parser reads, with the
/// physics model's link and joint names and the config's limits; a log and --config together
/// are refused.
#[test]
fn export_urdf_writes_the_configs_robot() {
    let dir = pipesnake_e2e::temp_dir("urdf");
    let out = dir.join("robot.urdf");
    let config = pipesnake_e2e::root().join("deploy/stack.toml");
    let o = pipesnake_e2e::pipesnake(&[
        "log",
        "export-urdf",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let py = Command::new("python3")
        .arg("-c")
        .arg(
            "import sys, json, xml.etree.ElementTree as E\n\
             r = E.parse(sys.argv[1]).getroot()\n\
             j = {x.get('name'): [x.get('type'), x.find('parent').get('link'), x.find('child').get('link'),\n\
                  (x.find('limit').get('upper') if x.find('limit') is not None else None)] for x in r.findall('joint')}\n\
             m = sum(float(x.get('value')) for x in r.iter('mass'))\n\
             print(json.dumps({'links': len(r.findall('link')), 'joints': j, 'mass': m}))",
        )
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let u: serde_json::Value = serde_json::from_slice(&py.stdout).unwrap();
    let cfg = pipesnake_types::config::StackConfig::load(&config).unwrap();
    let n = cfg.robot.units();
    assert_eq!(u["links"], 4 * n, "{u}");
    assert_eq!(u["joints"]["yaw1"][0], "revolute");
    assert_eq!(
        u["joints"]["yaw1"],
        serde_json::json!([
            "revolute",
            "link1",
            "link2",
            cfg.robot.yaw_limit_rad.to_string()
        ])
    );
    assert_eq!(u["joints"]["pitch1"][1], "link2");
    assert_eq!(u["joints"][format!("wheel{n}a")][0], "continuous");
    assert_eq!(
        u["joints"][format!("wheel{n}a")][1],
        format!("link{}", 2 * n)
    );
    let mass = u["mass"].as_f64().unwrap();
    assert!((mass - cfg.robot.mass_kg).abs() < 1e-3, "{mass}");
    let o = pipesnake_e2e::pipesnake(&[
        "log",
        "export-urdf",
        "some.mcap",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not both"));
}
