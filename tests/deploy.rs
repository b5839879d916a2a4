//! The deployment as systemd sees it: `deploy/install.sh` into a scratch root, then systemd's
//! own checks on the installed units — `systemd-analyze verify` (syntax, programs that exist
//! and run) and `systemd-analyze security` (the sandbox each unit gets, scored by systemd:
//! at most 4, "OK" or better). `setup.sh --test` installs systemd where it is missing.

use pipesnake_e2e::{root, temp_dir};
use std::path::Path;
use std::process::Command;

const UNITS: [&str; 8] = [
    "pipesnake-logger.service",
    "pipesnake-input.service",
    "pipesnake-planner.service",
    "pipesnake-kinematics.service",
    "pipesnake-simulator.service",
    "pipesnake-servo-driver.service",
    "pipesnake-foxglove.service",
    "pipesnake-link.service",
];

/// Installs into `dir` with DESTDIR (the units' programs really installed under `dir/usr`).
fn install(dir: &Path) -> std::path::PathBuf {
    let out = Command::new(root().join("deploy/install.sh"))
        .env("DESTDIR", dir.join("root"))
        .env("PREFIX", dir.join("usr"))
        .output()
        .expect("running deploy/install.sh");
    assert!(
        out.status.success(),
        "install.sh: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("root/etc/systemd/system")
}

#[test]
fn systemd_accepts_the_installed_units() {
    let dir = temp_dir("deploy-verify");
    let units = install(&dir);
    let mut args: Vec<String> = UNITS
        .iter()
        .map(|u| units.join(u).display().to_string())
        .collect();
    args.push(units.join("pipesnake.target").display().to_string());
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&args)
        .output()
        .expect("systemd-analyze (deploy/setup.sh --test installs systemd)");
    let said =
        String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    // verify exits 0 on many complaints (an unknown key is "ignoring"): any output is a defect.
    assert!(
        out.status.success() && said.trim().is_empty(),
        "systemd-analyze verify:\n{said}"
    );
    // The installed units run the installed programs, and the drop-in came along.
    let k = std::fs::read_to_string(units.join("pipesnake-kinematics.service")).unwrap();
    assert!(
        k.contains(&format!(
            "ExecStart={}/usr/bin/pipesnake-kinematics",
            dir.display()
        )),
        "{k}"
    );
    assert!(units
        .join("pipesnake-.service.d/10-hardening.conf")
        .is_file());
}

/// One unit's `systemd-analyze security` lines, with its overall exposure.
fn security(root_dir: &Path, unit: &str) -> (f64, String) {
    let out = Command::new("systemd-analyze")
        .args(["security", "--offline=yes", "--no-pager"])
        .arg(format!("--root={}", root_dir.display()))
        .arg(unit)
        .output()
        .expect("systemd-analyze security");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| {
            panic!(
                "{unit}: no overall exposure in\n{text}\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let score: f64 = line
        .split(':')
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{unit}: cannot read the score in {line:?}"));
    (score, text)
}

#[test]
fn every_unit_is_sandboxed_and_only_kinematics_holds_privileges() {
    let dir = temp_dir("deploy-security");
    install(&dir);
    let root_dir = dir.join("root");
    for unit in UNITS {
        let (score, text) = security(&root_dir, unit);
        assert!(score <= 4.0, "{unit}: exposure {score} > 4\n{text}");
        for must in [
            "User=/DynamicUser=",
            "NoNewPrivileges=",
            "ProtectSystem=",
            "PrivateTmp=",
        ] {
            let line = text.lines().find(|l| l.contains(must)).unwrap_or_default();
            assert!(line.starts_with('✓'), "{unit}: {must} not set:\n{line}");
        }
        // CAP_SYS_NICE and CAP_IPC_LOCK: held by kinematics (SCHED_FIFO, mlockall), nobody else.
        let caps = text
            .lines()
            .find(|l| l.contains("CapabilityBoundingSet=~CAP_IPC_LOCK"))
            .unwrap_or_default();
        assert_eq!(
            caps.starts_with('✓'),
            unit != "pipesnake-kinematics.service",
            "{unit}: {caps}"
        );
    }
}

/// The installed binaries find MuJoCo where install.sh put it, through their own rpath
/// (`$ORIGIN/../lib/pipesnake`), with no variable set and the build tree's copy out of reach.
#[test]
fn the_installed_plant_loads_mujoco_from_the_install() {
    let dir = temp_dir("deploy-mujoco");
    install(&dir);
    let bin = dir.join("usr/bin/pipesnake-simulator");
    let out = Command::new("ldd")
        .arg(&bin)
        .env_remove("LD_LIBRARY_PATH")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("libmujoco"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        line.contains(&format!(
            "{}",
            dir.join("usr/bin/../lib/pipesnake").display()
        )),
        "{line}"
    );
    // And it runs: the installed CLI exports a model (MuJoCo loads it).
    let xml = dir.join("case1.xml");
    let out = Command::new(dir.join("usr/bin/pipesnake"))
        .args(["sim", "export", "--scenario"])
        .arg(root().join("deploy/scenarios/case1.toml"))
        .arg("--out")
        .arg(&xml)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(xml.exists());
}
