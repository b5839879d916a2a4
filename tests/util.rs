//! Helpers for the end-to-end tests (ripgrep's `tests/util.rs` in spirit): locate the built
//! binaries, run `pipesnake` in a fresh temporary directory, find a stack's processes, read its
//! log. The binaries must be built first (`cargo build --release --workspace`), which the README's
//! test command does.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

/// Whole stacks and benches in one test binary run one at a time: the test harness runs tests on
/// as many threads as there are cores, and two stacks on a 2-core machine starve each other's
/// real-time processes (a late driver is a fault by the rules under test; a bench's driver
/// starved by another bench left half its ticks off the port). Hold the guard for the test.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The directory holding the workspace's binaries (next to the test executable's `deps/`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
    assert!(
        dir.join("pipesnake").exists(),
        "{} has no pipesnake binary: run `cargo build --release --workspace` first",
        dir.display()
    );
    dir
}

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A scenario shipped in deploy/scenarios.
pub fn scenario(name: &str) -> PathBuf {
    root().join("deploy/scenarios").join(format!("{name}.toml"))
}

/// The `RestartSec=` of the shipped unit `name` (deploy/systemd), read by the supervisor's own
/// parser, in ns: how long the supervisor waits before it starts a failed unit again.
pub fn restart_sec_ns(name: &str) -> u64 {
    let path = root().join("deploy/systemd").join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let unit = pipesnake_supervisor::Unit::parse(name, &text)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    unit.restart_sec.as_nanos() as u64
}

/// A fresh directory for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pipesnake-e2e-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `pipesnake ARGS`, waited for.
pub fn pipesnake(args: &[&str]) -> Output {
    Command::new(bin_dir().join("pipesnake"))
        .args(args)
        .output()
        .unwrap()
}

/// `pipesnake run` for `scenario` into `log_dir`, started (not waited for).
pub fn start_run(scenario: &Path, log_dir: &Path, time_scale: f64) -> Child {
    start_run_with(scenario, log_dir, time_scale, None)
}

/// As [`start_run`], on the base stack config `config` if given (`--config`).
pub fn start_run_with(
    scenario: &Path,
    log_dir: &Path,
    time_scale: f64,
    config: Option<&Path>,
) -> Child {
    start_run_args(scenario, log_dir, time_scale, config, &[])
}

/// As [`start_run_with`], with more flags of `pipesnake run` (`--foxglove ADDR`).
pub fn start_run_args(
    scenario: &Path,
    log_dir: &Path,
    time_scale: f64,
    config: Option<&Path>,
    extra: &[&str],
) -> Child {
    Command::new(bin_dir().join("pipesnake"))
        .args(["run", "--scenario"])
        .arg(scenario)
        .arg("--log-dir")
        .arg(log_dir)
        .args(
            config
                .map(|c| vec![std::ffi::OsStr::new("--config"), c.as_os_str()])
                .unwrap_or_default(),
        )
        .args(["--time-scale", &time_scale.to_string()])
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for a run and returns its output.
pub fn finish(child: Child) -> Output {
    let out = child.wait_with_output().unwrap();
    if !out.status.success() {
        eprintln!(
            "stdout:\n{}\nstderr:\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

/// The run's summary.json.
pub fn summary(log_dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(log_dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).unwrap()
}

/// The run's log records.
pub fn log(log_dir: &Path) -> Vec<pipesnake_log::Record> {
    let s = summary(log_dir);
    let path = PathBuf::from(s["log"].as_str().unwrap());
    let (records, torn) = pipesnake_log::read(&path).unwrap();
    assert!(torn.is_none(), "{torn:?}");
    records
}

/// The stack's prefix, once the run has written its config.
pub fn prefix(log_dir: &Path) -> String {
    for _ in 0..500 {
        if let Ok(text) = std::fs::read_to_string(log_dir.join("stack.toml")) {
            if let Some(line) = text.lines().find(|l| l.starts_with("prefix")) {
                return line.split('"').nth(1).unwrap().to_string();
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    panic!("no stack.toml in {}", log_dir.display());
}

/// Pid of the stack process `binary` (e.g. `pipesnake-kinematics`) whose config is in `log_dir`.
pub fn pid_of(binary: &str, log_dir: &Path) -> Option<i32> {
    let config = log_dir.join("stack.toml").display().to_string();
    for entry in std::fs::read_dir("/proc").ok()? {
        let entry = entry.ok()?;
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args.first().is_some_and(|a| a.ends_with(binary)) && args.iter().any(|a| *a == config) {
            return Some(pid);
        }
    }
    None
}

/// Blocks until the stack's plan reports the head beyond `head_s_m` (or panics after `timeout`).
pub fn wait_for_head(prefix: &str, head_s_m: f64, timeout: std::time::Duration) {
    let ipc = pipesnake_runtime::Ipc::new(prefix, "e2e").unwrap();
    let mut plans = ipc
        .subscriber::<pipesnake_types::messages::Plan>(16)
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        if let Some(p) = plans.latest().unwrap() {
            if p.head_s_m > head_s_m {
                return;
            }
        }
        assert!(t0.elapsed() < timeout, "the head never passed {head_s_m} m");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Sends `signal` to `pid`.
pub fn kill(pid: i32, signal: i32) {
    // SAFETY: sending a signal to a process of this test.
    assert_eq!(unsafe { libc::kill(pid, signal) }, 0);
}

/// Starts `pipesnake dxl emulate` for `protocol` with its pty linked at `<dir>/ttyDXL`; returns
/// it once the link exists (or panics after 2 s). Its stdin takes fault commands (`cut`, ...).
pub fn start_emulator(protocol: u8, dir: &Path) -> (Emulator, PathBuf) {
    start_emulator_with(protocol, dir, &[])
}

/// As [`start_emulator`], with more `dxl emulate` flags (e.g. `--fault 7:drop=2`).
pub fn start_emulator_with(protocol: u8, dir: &Path, extra: &[&str]) -> (Emulator, PathBuf) {
    let link = dir.join("ttyDXL");
    let emu = std::process::Command::new(bin_dir().join("pipesnake"))
        .args([
            "dxl",
            "emulate",
            "--protocol",
            &protocol.to_string(),
            "--link",
        ])
        .arg(&link)
        .args(extra)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let emu = Emulator(emu);
    for _ in 0..200 {
        if link.exists() {
            return (emu, link);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!("the emulator did not create {} within 2 s", link.display());
}

/// A running `pipesnake dxl emulate`, stopped when dropped: a failing test must not leave an
/// emulator behind holding the test harness's output pipe open.
pub struct Emulator(pub Child);

impl std::ops::Deref for Emulator {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for Emulator {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// A TCP port on loopback that was free a moment ago (for a server a test starts).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

pub use pipesnake_bench::proxy::Proxy;
