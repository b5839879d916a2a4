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
