//! `pipesnake launch` where systemd is not running (CI, containers, laptops): the same unit files
//! as `deploy/systemd/`, supervised the same way — start in `After=` order, each `Type=notify`
//! unit waited for until it reports `READY=1`, `Restart=on-failure` with `RestartSec=` doubling
//! per consecutive failure (capped at 5 s), `WatchdogSec=` enforced with SIGABRT, `CPUAffinity=`
//! applied before exec, and everything stopped in reverse order (SIGTERM, then SIGKILL after
//! `TimeoutStopSec=`). Children get their own process groups so that a Ctrl-C reaches only the
//! supervisor, which then stops them in order.
//!
//! Understood directives: Description, After, Conflicts ([Unit]); Type, ExecStart, Environment,
//! StartLimitBurst, StartLimitIntervalSec ([Unit]; systemd's defaults, 5 starts in 10 s);
//! Restart (`no`, `on-failure`, `always`), RestartSec, RestartPreventExitStatus, WatchdogSec,
//! TimeoutStartSec, TimeoutStopSec, CPUAffinity ([Service]); drop-ins are read as systemd
//! reads them (`<unit>.d/*.conf` and the prefix drop-in `pipesnake-.service.d/*.conf`, in file
//! name order, after the unit). Sandboxing and `EnvironmentFile=` are systemd's business (the
//! supervisor is no service manager: it runs what it is given as its own user); here the
//! supervisor provides the variables.
//!
//! What cannot be lost: children get `PR_SET_PDEATHSIG` (SIGTERM), so a supervisor killed
//! outright takes its stack down through each process's own stop path (the servo backend's
//! ends in the safe state); the runtime directory is created owner-only and refused if it is
//! anyone else's or open to others; a second supervisor of the same stack is refused by a lock
//! in it; a unit is aborted by its watchdog only when it has been silent for `WatchdogSec=` of
//! the supervisor's own running time (a supervisor that was itself stopped does not count its
//! pause against its children), and the reason is logged.
//!
//! `ExecStart=` names its program by an absolute path, as systemd requires (the installed
//! location, `/usr/local/bin/…`). Run from a build tree, the supervisor is given the directory
//! the binaries really are in ([`Supervisor::start`]'s `bin_dir`) and runs the program of that
//! name from there; everything after the program is expanded the same way systemd does.

#![warn(missing_docs)]

use std::collections::HashMap;
use std::fmt;
use std::os::unix::net::UnixDatagram;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// What kind of thing went wrong, for callers that map errors to exit codes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A unit file is malformed or uses a variable nobody set: bad input, nothing started.
    Unit,
    /// Reading unit files or setting up the runtime directory failed.
    Io,
    /// A unit's program could not be started, exited while starting or never became ready.
    Start,
}

/// A supervisor error: what, and where (the unit file and line, or the path).
#[derive(Debug)]
pub enum Error {
    /// A unit file is malformed (`line` is 1-based, when the fault is on one line).
    Unit {
        /// The unit file's name.
        unit: String,
        /// The line, if the fault is on one.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// An I/O operation on `path` failed.
    Io {
        /// What was being done, e.g. `binding /run/x.notify`.
        what: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A unit could not be brought up.
    Start {
        /// The unit.
        unit: String,
        /// Why.
        message: String,
    },
}

impl Error {
    /// The error's kind.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::Unit { .. } => ErrorKind::Unit,
            Error::Io { .. } => ErrorKind::Io,
            Error::Start { .. } => ErrorKind::Start,
        }
    }

    fn unit(unit: &str, line: Option<usize>, message: impl Into<String>) -> Error {
        Error::Unit {
            unit: unit.to_string(),
            line,
            message: message.into(),
        }
    }

    fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> Error {
        let what = what.into();
        move |source| Error::Io { what, source }
    }

    fn start(unit: &str, message: impl Into<String>) -> Error {
        Error::Start {
            unit: unit.to_string(),
            message: message.into(),
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Unit {
                unit,
                line: Some(l),
                message,
            } => write!(f, "{unit}: line {l}: {message}"),
            Error::Unit {
                unit,
                line: None,
                message,
            } => write!(f, "{unit}: {message}"),
            Error::Io { what, source } => write!(f, "{what}: {source}"),
            Error::Start { unit, message } => write!(f, "{unit}: {message}"),
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The supervisor's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The directory of the running executable: where `cargo build` (or `install.sh`) put the
/// stack's binaries beside `pipesnake`.
pub fn sibling_bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().map_err(Error::io("locating the running executable"))?;
    Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
}

/// A parsed unit file.
#[derive(Debug, Clone, PartialEq)]
pub struct Unit {
    /// File name, e.g. `pipesnake-planner.service`.
    pub name: String,
    /// Description.
    pub description: String,
    /// Units this one starts after.
    pub after: Vec<String>,
    /// Units this one cannot run beside.
    pub conflicts: Vec<String>,
    /// `ExecStart=` before variable expansion.
    pub exec_start: String,
    /// `Environment=` assignments.
    pub environment: Vec<(String, String)>,
    /// `Type=notify`.
    pub notify: bool,
    /// `Restart=on-failure` or `always` (a clean exit 0 is never restarted here: the stack's
    /// processes only exit 0 when asked to stop).
    pub restart_on_failure: bool,
    /// `RestartPreventExitStatus=`: exit codes that are not restarted (a config error, 2).
    pub restart_prevent: Vec<i32>,
    /// `StartLimitBurst=` within `StartLimitIntervalSec=` ([Unit]): more starts than this in
    /// the interval and the unit has failed for good (systemd's defaults: 5 in 10 s).
    pub start_limit: (u32, Duration),
    /// `RestartSec=`.
    pub restart_sec: Duration,
    /// `WatchdogSec=`.
    pub watchdog: Option<Duration>,
    /// `TimeoutStartSec=`.
    pub start_timeout: Duration,
    /// `TimeoutStopSec=`.
    pub stop_timeout: Duration,
    /// `CPUAffinity=`.
    pub cpu_affinity: Vec<usize>,
}

/// Parses a systemd time span: `200ms`, `2s`, `1min`, `1.5s`, `5` (seconds), `infinity`.
pub fn parse_timespan(v: &str) -> Option<Duration> {
    let v = v.trim();
    if v == "infinity" {
        return Some(Duration::from_secs(u32::MAX as u64));
    }
    let split = v
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(v.len());
    let (num, unit) = v.split_at(split);
    let n: f64 = num.parse().ok()?;
    let scale = match unit.trim() {
        "" | "s" | "sec" => 1.0,
        "ms" | "msec" => 1e-3,
        "us" | "usec" => 1e-6,
        "min" | "m" => 60.0,
        _ => return None,
    };
    Some(Duration::from_secs_f64(n * scale))
}

impl Unit {
    /// Parses `text` (the contents of the unit file `name`), then its `drop_ins` (name of the
    /// file, text) in order.
    pub fn parse_with(name: &str, text: &str, drop_ins: &[(String, String)]) -> Result<Unit> {
        let mut u = Unit {
            name: name.to_string(),
            description: String::new(),
            after: vec![],
            conflicts: vec![],
            exec_start: String::new(),
            environment: vec![],
            notify: false,
            restart_on_failure: false,
            restart_sec: Duration::from_millis(100),
            restart_prevent: vec![],
            start_limit: (5, Duration::from_secs(10)),
            watchdog: None,
            start_timeout: Duration::from_secs(90),
            stop_timeout: Duration::from_secs(90),
            cpu_affinity: vec![],
        };
        u.apply(name, text)?;
        for (origin, text) in drop_ins {
            u.apply(&format!("{name} (drop-in {origin})"), text)?;
        }
        u.check()?;
        Ok(u)
    }

    /// Parses `text` (the contents of the unit file `name`).
    pub fn parse(name: &str, text: &str) -> Result<Unit> {
        Unit::parse_with(name, text, &[])
    }

    fn apply(&mut self, name: &str, text: &str) -> Result<()> {
        let u = self;
        let mut section = String::new();
        for (k, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
                continue;
            }
            if line.starts_with('[') && line.ends_with(']') {
                section = line[1..line.len() - 1].to_string();
                continue;
            }
            let Some((key, value)) = line.split_once('=') else {
                return Err(Error::unit(
                    name,
                    Some(k + 1),
                    format!("expected key=value, found {line:?}"),
                ));
            };
            let (key, value) = (key.trim(), value.trim());
            let bad = |what: &str| Error::unit(name, Some(k + 1), format!("{key}={value}: {what}"));
            match (section.as_str(), key) {
                ("Unit", "Description") => u.description = value.to_string(),
                ("Unit", "After") => u.after.extend(value.split_whitespace().map(String::from)),
                ("Unit", "StartLimitBurst") => {
                    u.start_limit.0 = value.parse().map_err(|_| bad("expected a count"))?
                }
                ("Unit", "StartLimitIntervalSec") => {
                    u.start_limit.1 = parse_timespan(value).ok_or_else(|| bad("not a time span"))?
                }
                ("Unit", "Conflicts") => u
                    .conflicts
                    .extend(value.split_whitespace().map(String::from)),
                ("Service", "Type") => u.notify = value == "notify",
                ("Service", "ExecStart") => u.exec_start = value.to_string(),
                ("Service", "Environment") => {
                    for pair in value.split_whitespace() {
                        let (k, v) = pair
                            .split_once('=')
                            .ok_or_else(|| bad("expected VAR=value"))?;
                        u.environment.push((k.to_string(), v.to_string()));
                    }
                }
                ("Service", "Restart") => {
                    u.restart_on_failure = match value {
                        "on-failure" | "always" => true,
                        "no" => false,
                        _ => return Err(bad("pipesnake launch knows no, on-failure and always")),
                    }
                }
                ("Service", "RestartPreventExitStatus") if value.is_empty() => {
                    u.restart_prevent.clear()
                }
                ("Service", "RestartPreventExitStatus") => {
                    for c in value.split_whitespace() {
                        u.restart_prevent.push(c.parse().map_err(|_| {
                            bad("expected exit codes (signal names are not supported)")
                        })?);
                    }
                }
                ("Service", "RestartSec") => {
                    u.restart_sec = parse_timespan(value).ok_or_else(|| bad("not a time span"))?
                }
                ("Service", "WatchdogSec") => {
                    u.watchdog = Some(parse_timespan(value).ok_or_else(|| bad("not a time span"))?)
                }
                ("Service", "TimeoutStartSec") => {
                    u.start_timeout = parse_timespan(value).ok_or_else(|| bad("not a time span"))?
                }
                ("Service", "TimeoutStopSec") => {
                    u.stop_timeout = parse_timespan(value).ok_or_else(|| bad("not a time span"))?
                }
                ("Service", "CPUAffinity") => {
                    for c in value.split_whitespace() {
                        u.cpu_affinity
                            .push(c.parse().map_err(|_| bad("expected CPU numbers"))?);
                    }
                }
                _ => {} // systemd-only directives (Limit*, StateDirectory, EnvironmentFile, ...)
            }
        }
        Ok(())
    }

    fn check(&self) -> Result<()> {
        let (u, name) = (self, self.name.as_str());
        if u.exec_start.is_empty() {
            return Err(Error::unit(name, None, "no ExecStart="));
        }
        if !u.exec_start.starts_with('/') {
            return Err(Error::unit(
                name,
                None,
                format!(
                    "ExecStart={}: the program must be an absolute path (systemd does not expand variables there)",
                    u.exec_start
                ),
            ));
        }
        Ok(())
    }

    /// The command line with `${VAR}` / `$VAR` expanded from `env` (then the unit's own
    /// `Environment=`), split on whitespace.
    pub fn argv(&self, env: &HashMap<String, String>) -> Result<Vec<String>> {
        let lookup = |var: &str| -> Result<String> {
            env.get(var)
                .cloned()
                .or_else(|| {
                    self.environment
                        .iter()
                        .find(|(k, _)| k == var)
                        .map(|(_, v)| v.clone())
                })
                .ok_or_else(|| {
                    Error::unit(
                        &self.name,
                        None,
                        format!("ExecStart uses ${var}, which is not set"),
                    )
                })
        };
        let mut out = String::new();
        let mut rest = self.exec_start.as_str();
        while let Some(i) = rest.find('$') {
            out.push_str(&rest[..i]);
            rest = &rest[i + 1..];
            let (var, after) = if let Some(r) = rest.strip_prefix('{') {
                let end = r
                    .find('}')
                    .ok_or_else(|| Error::unit(&self.name, None, "unterminated ${ in ExecStart"))?;
                (&r[..end], &r[end + 1..])
            } else {
                let end = rest
                    .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                    .unwrap_or(rest.len());
                (&rest[..end], &rest[end..])
            };
            out.push_str(&lookup(var)?);
            rest = after;
        }
        out.push_str(rest);
        Ok(out.split_whitespace().map(String::from).collect())
    }
}

/// The unit files shipped in `deploy/systemd/`, compiled in so that `pipesnake` works from any
/// directory; `--units DIR` reads another set.
pub const SHIPPED_UNITS: [(&str, &str); 8] = [
    (
        "pipesnake-logger.service",
        include_str!("../../../deploy/systemd/pipesnake-logger.service"),
    ),
    (
        "pipesnake-input.service",
        include_str!("../../../deploy/systemd/pipesnake-input.service"),
    ),
    (
        "pipesnake-planner.service",
        include_str!("../../../deploy/systemd/pipesnake-planner.service"),
    ),
    (
        "pipesnake-kinematics.service",
        include_str!("../../../deploy/systemd/pipesnake-kinematics.service"),
    ),
    (
        "pipesnake-simulator.service",
        include_str!("../../../deploy/systemd/pipesnake-simulator.service"),
    ),
    (
        "pipesnake-servo-driver.service",
        include_str!("../../../deploy/systemd/pipesnake-servo-driver.service"),
    ),
    (
        "pipesnake-foxglove.service",
        include_str!("../../../deploy/systemd/pipesnake-foxglove.service"),
    ),
    (
        "pipesnake-link.service",
        include_str!("../../../deploy/systemd/pipesnake-link.service"),
    ),
];

/// The shipped prefix drop-in (`pipesnake-.service.d/`), applied to every shipped unit.
pub const SHIPPED_DROP_INS: [(&str, &str); 1] = [(
    "pipesnake-.service.d/10-hardening.conf",
    include_str!("../../../deploy/systemd/pipesnake-.service.d/10-hardening.conf"),
)];

/// The drop-ins systemd applies to unit `name` from `dir`: `<name>.d/*.conf` and, for a name
/// with dashes, each prefix's `<prefix>-.service.d/*.conf`, together in file-name order.
fn drop_ins(dir: &Path, name: &str) -> Result<Vec<(String, String)>> {
    let Some(stem) = name.strip_suffix(".service") else {
        return Ok(vec![]);
    };
    let mut dirs = vec![format!("{name}.d")];
    for (i, _) in stem.match_indices('-') {
        dirs.push(format!("{}-.service.d", &stem[..i]));
    }
    let mut found: Vec<(String, PathBuf)> = vec![];
    for d in dirs {
        let Ok(entries) = std::fs::read_dir(dir.join(&d)) else {
            continue;
        };
        for entry in entries {
            let p = entry
                .map_err(Error::io(format!("reading {}", dir.join(&d).display())))?
                .path();
            if p.extension().is_some_and(|e| e == "conf") {
                let file = p
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned();
                found.push((file, p));
            }
        }
    }
    // systemd orders drop-ins by file name, whichever directory holds them.
    found.sort_by(|a, b| a.0.cmp(&b.0));
    found
        .into_iter()
        .map(|(_, p)| {
            let text = std::fs::read_to_string(&p)
                .map_err(Error::io(format!("reading {}", p.display())))?;
            Ok((p.display().to_string(), text))
        })
        .collect()
}

/// Loads units (with their drop-ins) from `dir`, or the shipped ones.
pub fn load_units(dir: Option<&Path>) -> Result<Vec<Unit>> {
    match dir {
        None => {
            let shipped: Vec<(String, String)> = SHIPPED_DROP_INS
                .iter()
                .map(|(n, t)| (n.to_string(), t.to_string()))
                .collect();
            SHIPPED_UNITS
                .iter()
                .map(|(n, t)| Unit::parse_with(n, t, &shipped))
                .collect()
        }
        Some(d) => {
            let mut units = vec![];
            let reading = || format!("reading {}", d.display());
            for entry in std::fs::read_dir(d).map_err(Error::io(reading()))? {
                let p = entry.map_err(Error::io(reading()))?.path();
                let Some(name) = p.file_name().map(|n| n.to_string_lossy().into_owned()) else {
                    continue;
                };
                if name.ends_with(".service") {
                    let text = std::fs::read_to_string(&p)
                        .map_err(Error::io(format!("reading {}", p.display())))?;
                    units.push(Unit::parse_with(&name, &text, &drop_ins(d, &name)?)?);
                }
            }
            units.sort_by(|a, b| a.name.cmp(&b.name));
            Ok(units)
        }
    }
}

/// Orders `units` so that each comes after the units in its `After=` (that are present).
pub fn start_order(units: &[Unit]) -> Result<Vec<Unit>> {
    let mut out: Vec<Unit> = vec![];
    let mut left: Vec<Unit> = units.to_vec();
    left.sort_by(|a, b| a.name.cmp(&b.name));
    while !left.is_empty() {
        let names: Vec<String> = left.iter().map(|u| u.name.clone()).collect();
        let Some(i) = left
            .iter()
            .position(|u| u.after.iter().all(|a| !names.contains(a)))
        else {
            return Err(Error::unit(
                &names.join(" "),
                None,
                "the units' After= form a cycle",
            ));
        };
        out.push(left.remove(i));
    }
    Ok(out)
}

/// Something the supervisor saw.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A unit reported ready.
    Ready(String),
    /// A unit's process ended (`code` None: killed by `signal`).
    Exited {
        /// The unit.
        unit: String,
        /// Exit code.
        code: Option<i32>,
        /// Signal.
        signal: Option<i32>,
    },
    /// A unit missed its watchdog and was aborted.
    WatchdogTimeout(String),
    /// A unit was started again after a failure.
    Restarted {
        /// The unit.
        unit: String,
        /// Its new pid.
        pid: u32,
    },
    /// A unit failed in a way that is not restarted (exit 0 or a config error, exit 2).
    Failed {
        /// The unit.
        unit: String,
        /// Why.
        reason: String,
    },
}

struct Running {
    unit: Unit,
    child: Option<Child>,
    socket: UnixDatagram,
    socket_path: PathBuf,
    ready: bool,
    last_ping: Instant,
    started: Instant,
    failures: u32,
    /// When it was last started, for the start limit.
    starts: Vec<Instant>,
    restart_at: Option<Instant>,
    status: String,
}

/// Supervises a set of units.
pub struct Supervisor {
    running: Vec<Running>,
    env: HashMap<String, String>,
    bin_dir: Option<PathBuf>,
    runtime_dir: PathBuf,
    /// The stack's lock, held while this supervisor lives (see [`claim_runtime_dir`]).
    _lock: std::fs::File,
    /// When `poll` last ran: a supervisor that was itself stopped does not hold that pause
    /// against its children's watchdogs.
    last_poll: Instant,
    stopping: bool,
    /// Restarts performed, per unit.
    pub restarts: HashMap<String, u32>,
}

/// Where a unit's program really is: `bin_dir/<its file name>` when the stack runs from a
/// build tree, else the unit's own absolute path.
fn program_of(unit: &Unit, argv0: &str, bin_dir: Option<&Path>) -> Result<PathBuf> {
    let installed = PathBuf::from(argv0);
    let program = match bin_dir {
        None => installed,
        Some(dir) => dir.join(installed.file_name().ok_or_else(|| {
            Error::unit(
                &unit.name,
                None,
                format!("ExecStart={argv0}: no program name"),
            )
        })?),
    };
    if !program.exists() {
        return Err(Error::start(
            &unit.name,
            format!(
                "{} does not exist (build it with `cargo build --release --workspace`)",
                program.display()
            ),
        ));
    }
    Ok(program)
}

fn spawn(
    unit: &Unit,
    env: &HashMap<String, String>,
    bin_dir: Option<&Path>,
    socket_path: &Path,
) -> Result<Child> {
    let argv = unit.argv(env)?;
    let program = program_of(unit, &argv[0], bin_dir)?;
    let mut cmd = Command::new(&program);
    cmd.args(&argv[1..]);
    for (k, v) in &unit.environment {
        if !env.contains_key(k) {
            cmd.env(k, v);
        }
    }
    cmd.env("NOTIFY_SOCKET", socket_path);
    if let Some(w) = unit.watchdog {
        cmd.env("WATCHDOG_USEC", w.as_micros().to_string());
    }
    let cpus = unit.cpu_affinity.clone();
    let supervisor = std::process::id();
    // SAFETY: sysconf takes a constant.
    let ncpu = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
    // SAFETY: pre_exec runs in the child between fork and exec and only makes async-signal-safe
    // system calls (setpgid, sched_setaffinity) on plain data.
    unsafe {
        cmd.pre_exec(move || {
            libc::setpgid(0, 0);
            // Die with the supervisor (its forking thread): SIGTERM, each process's own stop.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            if libc::getppid() as u32 != supervisor {
                // It died between fork and prctl: nobody would supervise this one.
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            if !cpus.is_empty() {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                let mut any = false;
                for &c in &cpus {
                    if c < ncpu {
                        libc::CPU_SET(c, &mut set);
                        any = true;
                    }
                }
                if any {
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                }
            }
            Ok(())
        });
    }
    cmd.spawn()
        .map_err(Error::io(format!("starting {}", program.display())))
}

/// Creates `dir` owner-only (0700) if it is missing, refuses it unless it is a real directory
/// of this user that nobody else can write to (a planted directory or symlink in /tmp is not
/// used), makes it owner-only, and takes the stack's lock in it: a second supervisor of the same stack is refused, naming
/// the first's pid. The lock is released when the returned file closes (also when this
/// process is killed).
pub fn claim_runtime_dir(dir: &Path) -> Result<std::fs::File> {
    use std::io::{Read, Seek, Write};
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt};
    let shown = dir.display().to_string();
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(Error::io(format!("creating {shown}"))(e)),
    }
    let meta = std::fs::symlink_metadata(dir).map_err(Error::io(format!("checking {shown}")))?;
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if !meta.file_type().is_dir() || meta.uid() != me || meta.mode() & 0o022 != 0 {
        return Err(Error::start(
            "runtime directory",
            format!(
                "{shown} is not a directory of this user closed to others (symlink {}, owner uid \
                 {}, mode {:o}; expected a directory of uid {me} that only it can write to): \
                 remove it or choose another prefix",
                meta.file_type().is_symlink(),
                meta.uid(),
                meta.mode() & 0o7777
            ),
        ));
    }
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))
        .map_err(Error::io(format!("making {shown} owner-only")))?;
    let path = dir.join("lock");
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
        .open(&path)
        .map_err(Error::io(format!("opening {}", path.display())))?;
    use std::os::fd::AsRawFd;
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut holder = String::new();
        let _ = file.read_to_string(&mut holder);
        return Err(Error::start(
            "runtime directory",
            format!(
                "another pipesnake launch of this stack is running (pid {}, lock {}): stop it first",
                holder.trim(),
                path.display()
            ),
        ));
    }
    let io = || Error::io(format!("writing {}", path.display()));
    file.set_len(0).map_err(io())?;
    file.rewind().map_err(io())?;
    write!(file, "{}", std::process::id()).map_err(io())?;
    Ok(file)
}

impl Supervisor {
    /// Starts `units` in order, each notify unit waited for until ready. `env` provides the
    /// variables of `ExecStart=`; `bin_dir`, when given, is where the programs are (see the
    /// module's comment); `runtime_dir` holds the notification sockets.
    pub fn start(
        units: &[Unit],
        env: HashMap<String, String>,
        bin_dir: Option<&Path>,
        runtime_dir: &Path,
    ) -> Result<Supervisor> {
        for u in units {
            if let Some(c) = u
                .conflicts
                .iter()
                .find(|c| units.iter().any(|o| &o.name == *c))
            {
                return Err(Error::unit(
                    &u.name,
                    None,
                    format!("Conflicts={c}, and both are to be started"),
                ));
            }
        }
        let lock = claim_runtime_dir(runtime_dir)?;
        let mut s = Supervisor {
            running: vec![],
            env,
            bin_dir: bin_dir.map(Path::to_path_buf),
            runtime_dir: runtime_dir.to_path_buf(),
            _lock: lock,
            last_poll: Instant::now(),
            stopping: false,
            restarts: HashMap::new(),
        };
        for unit in start_order(units)? {
            let socket_path = s.runtime_dir.join(format!("{}.notify", unit.name));
            let _ = std::fs::remove_file(&socket_path);
            let socket = UnixDatagram::bind(&socket_path)
                .map_err(Error::io(format!("binding {}", socket_path.display())))?;
            socket
                .set_nonblocking(true)
                .map_err(Error::io(format!("binding {}", socket_path.display())))?;
            let child = match spawn(&unit, &s.env, s.bin_dir.as_deref(), &socket_path) {
                Ok(c) => c,
                Err(e) => {
                    s.stop_all();
                    return Err(e);
                }
            };
            tracing::info!(unit = %unit.name, pid = child.id(), "started");
            let now = Instant::now();
            s.running.push(Running {
                unit,
                child: Some(child),
                socket,
                socket_path,
                ready: false,
                last_ping: now,
                started: now,
                failures: 0,
                starts: vec![now],
                restart_at: None,
                status: String::new(),
            });
            let idx = s.running.len() - 1;
            if s.running[idx].unit.notify {
                let deadline = Instant::now() + s.running[idx].unit.start_timeout;
                while !s.running[idx].ready {
                    let name = s.running[idx].unit.name.clone();
                    for ev in s.poll() {
                        if let Event::Exited { unit, .. } | Event::Failed { unit, .. } = &ev {
                            if *unit == name {
                                s.stop_all();
                                return Err(Error::start(
                                    &name,
                                    format!("exited while starting: {ev:?}"),
                                ));
                            }
                        }
                    }
                    if Instant::now() > deadline {
                        let name = s.running[idx].unit.name.clone();
                        s.stop_all();
                        return Err(Error::start(
                            &name,
                            "did not report READY=1 within its TimeoutStartSec",
                        ));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        }
        Ok(s)
    }

    /// The pid of a unit's running process.
    pub fn pid(&self, unit: &str) -> Option<u32> {
        self.running
            .iter()
            .find(|r| r.unit.name == unit)
            .and_then(|r| r.child.as_ref().map(|c| c.id()))
    }

    /// The last `STATUS=` of a unit.
    pub fn status(&self, unit: &str) -> Option<&str> {
        self.running
            .iter()
            .find(|r| r.unit.name == unit)
            .map(|r| r.status.as_str())
    }

    /// Reads notifications, reaps exits, enforces watchdogs, performs due restarts.
    pub fn poll(&mut self) -> Vec<Event> {
        let mut events = vec![];
        let now = Instant::now();
        let paused = now.duration_since(self.last_poll);
        self.last_poll = now;
        if paused > Duration::from_millis(500) {
            // This supervisor did not run for a while (stopped, or starved): its children's
            // silence in that time is not theirs to answer for. Each gets a full WatchdogSec.
            tracing::warn!(
                paused_ms = paused.as_millis() as u64,
                "the supervisor itself was not running; watchdogs restart from now"
            );
            for r in &mut self.running {
                r.last_ping = now;
            }
        }
        let mut buf = [0u8; 4096];
        for r in &mut self.running {
            while let Ok(n) = r.socket.recv(&mut buf) {
                for line in String::from_utf8_lossy(&buf[..n]).lines() {
                    if line == "READY=1" && !r.ready {
                        r.ready = true;
                        r.last_ping = now;
                        events.push(Event::Ready(r.unit.name.clone()));
                    } else if line == "WATCHDOG=1" {
                        r.last_ping = now;
                    } else if let Some(s) = line.strip_prefix("STATUS=") {
                        r.status = s.to_string();
                    }
                }
            }
            if let Some(child) = r.child.as_mut() {
                if let Ok(Some(status)) = child.try_wait() {
                    use std::os::unix::process::ExitStatusExt;
                    let (code, signal) = (status.code(), status.signal());
                    r.child = None;
                    r.ready = false;
                    events.push(Event::Exited {
                        unit: r.unit.name.clone(),
                        code,
                        signal,
                    });
                    if self.stopping {
                        continue;
                    }
                    let failed = code != Some(0);
                    if code.is_some_and(|c| r.unit.restart_prevent.contains(&c)) {
                        let why = if code == Some(pipesnake_runtime::EXIT_CONFIG as i32) {
                            "a configuration error"
                        } else {
                            "its RestartPreventExitStatus="
                        };
                        events.push(Event::Failed {
                            unit: r.unit.name.clone(),
                            reason: format!("exit {} ({why}): not restarted", code.unwrap_or(0)),
                        });
                    } else if failed && r.unit.restart_on_failure && {
                        let (burst, interval) = r.unit.start_limit;
                        r.starts.retain(|t| now.duration_since(*t) < interval);
                        r.starts.len() as u32 >= burst
                    } {
                        let (burst, interval) = r.unit.start_limit;
                        events.push(Event::Failed {
                            unit: r.unit.name.clone(),
                            reason: format!(
                                "exited with {code:?} / signal {signal:?}, started {burst} times within {interval:?} (StartLimitBurst): not restarted again"
                            ),
                        });
                    } else if failed && r.unit.restart_on_failure {
                        if now.duration_since(r.started) > Duration::from_secs(10) {
                            r.failures = 0;
                        }
                        let backoff = r
                            .unit
                            .restart_sec
                            .mul_f64(2f64.powi(r.failures as i32))
                            .min(Duration::from_secs(5));
                        r.failures += 1;
                        r.restart_at = Some(now + backoff);
                        tracing::warn!(unit = %r.unit.name, ?code, ?signal, ?backoff, "failed; restarting");
                    } else if failed {
                        events.push(Event::Failed {
                            unit: r.unit.name.clone(),
                            reason: format!("exited with {code:?} / signal {signal:?}"),
                        });
                    }
                } else if let (true, Some(w)) = (r.ready, r.unit.watchdog) {
                    let silent = now.duration_since(r.last_ping);
                    if silent > w {
                        tracing::error!(
                            unit = %r.unit.name,
                            silent_ms = silent.as_millis() as u64,
                            watchdog_ms = w.as_millis() as u64,
                            "no WATCHDOG=1 within WatchdogSec: aborting (SIGABRT, then SIGCONT so that a stopped process ends now)"
                        );
                        // SAFETY: kill sends signals to our own child. A stopped process keeps
                        // a SIGABRT pending until continued: SIGCONT delivers it at the
                        // deadline, as systemd does after its kill signal.
                        unsafe {
                            libc::kill(child.id() as i32, libc::SIGABRT);
                            libc::kill(child.id() as i32, libc::SIGCONT);
                        }
                        r.last_ping = now;
                        events.push(Event::WatchdogTimeout(r.unit.name.clone()));
                    }
                }
            }
            if let Some(at) = r.restart_at {
                if now >= at && !self.stopping {
                    r.restart_at = None;
                    match spawn(&r.unit, &self.env, self.bin_dir.as_deref(), &r.socket_path) {
                        Ok(child) => {
                            let pid = child.id();
                            r.child = Some(child);
                            r.started = now;
                            r.starts.push(now);
                            r.last_ping = now;
                            *self.restarts.entry(r.unit.name.clone()).or_default() += 1;
                            tracing::info!(unit = %r.unit.name, pid, "restarted");
                            events.push(Event::Restarted {
                                unit: r.unit.name.clone(),
                                pid,
                            });
                        }
                        Err(e) => events.push(Event::Failed {
                            unit: r.unit.name.clone(),
                            reason: e.to_string(),
                        }),
                    }
                }
            }
        }
        events
    }

    /// Stops every unit in reverse start order: SIGTERM, then SIGKILL after its TimeoutStopSec.
    pub fn stop_all(&mut self) {
        self.stopping = true;
        for r in self.running.iter_mut().rev() {
            if let Some(mut child) = r.child.take() {
                // SAFETY: signalling our own child (SIGCONT: a stopped one handles it now).
                unsafe {
                    libc::kill(child.id() as i32, libc::SIGTERM);
                    libc::kill(child.id() as i32, libc::SIGCONT);
                }
                let deadline = Instant::now() + r.unit.stop_timeout;
                loop {
                    match child.try_wait() {
                        Ok(Some(_)) => break,
                        _ if Instant::now() > deadline => {
                            tracing::warn!(unit = %r.unit.name, "did not stop in time: SIGKILL");
                            let _ = child.kill();
                            let _ = child.wait();
                            break;
                        }
                        _ => std::thread::sleep(Duration::from_millis(5)),
                    }
                }
                tracing::info!(unit = %r.unit.name, "stopped");
            }
            let _ = std::fs::remove_file(&r.socket_path);
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        self.stop_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_units_parse_and_order() {
        let units = load_units(None).unwrap();
        let order: Vec<String> = start_order(&units)
            .unwrap()
            .into_iter()
            .map(|u| u.name)
            .collect();
        let pos = |n: &str| order.iter().position(|x| x == n).unwrap();
        assert!(pos("pipesnake-logger.service") < pos("pipesnake-input.service"));
        assert!(pos("pipesnake-planner.service") < pos("pipesnake-kinematics.service"));
        assert!(pos("pipesnake-kinematics.service") < pos("pipesnake-simulator.service"));
        let k = units
            .iter()
            .find(|u| u.name == "pipesnake-kinematics.service")
            .unwrap();
        assert_eq!(k.cpu_affinity, vec![1]);
        assert!(k.notify && k.restart_on_failure);
        assert_eq!(k.watchdog, Some(Duration::from_secs(2)));
        assert_eq!(k.restart_sec, Duration::from_millis(200));
        let env: HashMap<String, String> =
            [("PIPESNAKE_CONFIG".to_string(), "/c.toml".to_string())].into();
        assert_eq!(
            k.argv(&env).unwrap(),
            vec!["/usr/local/bin/pipesnake-kinematics", "--config", "/c.toml"]
        );
        let unset = k.argv(&HashMap::new()).unwrap();
        assert_eq!(
            unset[2], "/etc/pipesnake/stack.toml",
            "the unit's own Environment="
        );
        let sim = units
            .iter()
            .find(|u| u.name == "pipesnake-simulator.service")
            .unwrap();
        assert_eq!(sim.conflicts, vec!["pipesnake-servo-driver.service"]);
    }

    #[test]
    fn timespans_and_bad_lines() {
        assert_eq!(parse_timespan("200ms"), Some(Duration::from_millis(200)));
        assert_eq!(parse_timespan("1.5s"), Some(Duration::from_millis(1500)));
        assert_eq!(parse_timespan("2min"), Some(Duration::from_secs(120)));
        assert_eq!(parse_timespan("7"), Some(Duration::from_secs(7)));
        assert_eq!(parse_timespan("fast"), None);
        let e = Unit::parse(
            "x.service",
            "[Service]\nExecStart=/bin/true\nRestartSec=soon\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("x.service: line 3"), "{e}");
        assert_eq!(e.kind(), ErrorKind::Unit);
        assert!(Unit::parse("y.service", "[Service]\nType=notify\n")
            .unwrap_err()
            .to_string()
            .contains("no ExecStart"));
        let rel = Unit::parse("z.service", "[Service]\nExecStart=${BIN}/x\n").unwrap_err();
        assert!(rel.to_string().contains("absolute path"), "{rel}");
        let unset = Unit::parse("w.service", "[Service]\nExecStart=/bin/x --c ${NOPE}\n")
            .unwrap()
            .argv(&HashMap::new())
            .unwrap_err();
        assert_eq!(
            unset.to_string(),
            "w.service: ExecStart uses $NOPE, which is not set"
        );
    }

    #[test]
    fn drop_ins_apply_in_file_name_order_and_the_shipped_one_everywhere() {
        let units = load_units(None).unwrap();
        assert!(
            units.iter().all(|u| u.restart_prevent == vec![2]),
            "{units:?}"
        );
        let dir = std::env::temp_dir().join(format!("pipesnake-dropins-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("pipesnake-.service.d")).unwrap();
        std::fs::create_dir_all(dir.join("pipesnake-a.service.d")).unwrap();
        std::fs::write(
            dir.join("pipesnake-a.service"),
            "[Service]\nExecStart=/bin/true\nRestart=on-failure\nRestartSec=1s\n",
        )
        .unwrap();
        // The prefix drop-in's 10- comes before the unit's own 20-, whatever the directory.
        std::fs::write(
            dir.join("pipesnake-.service.d/10-all.conf"),
            "[Service]\nRestartSec=3s\nRestartPreventExitStatus=2 7\n",
        )
        .unwrap();
        std::fs::write(
            dir.join("pipesnake-a.service.d/20-own.conf"),
            "[Service]\nRestartSec=5s\nRestartPreventExitStatus=\nRestartPreventExitStatus=9\n",
        )
        .unwrap();
        let a = &load_units(Some(&dir)).unwrap()[0];
        assert_eq!(a.restart_sec, Duration::from_secs(5));
        assert_eq!(
            a.restart_prevent,
            vec![9],
            "an empty assignment resets the list"
        );
        std::fs::write(
            dir.join("pipesnake-a.service.d/30-bad.conf"),
            "[Service]\nRestart=sometimes\n",
        )
        .unwrap();
        let e = load_units(Some(&dir)).unwrap_err();
        assert!(
            e.to_string().contains("30-bad.conf") && e.to_string().contains("Restart=sometimes"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn conflicting_units_are_not_started_together() {
        let units = load_units(None).unwrap();
        let e = Supervisor::start(&units, HashMap::new(), None, Path::new("/nonexistent"))
            .err()
            .expect("the simulator and the servo-driver conflict");
        assert_eq!(e.kind(), ErrorKind::Unit);
        assert!(e.to_string().contains("Conflicts="), "{e}");
    }

    #[test]
    fn the_runtime_directory_is_private_and_locked() {
        use std::os::unix::fs::PermissionsExt;
        let base = std::env::temp_dir().join(format!("pipesnake-rtdir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        std::fs::create_dir_all(&base).unwrap();
        let dir = base.join("stack");
        let lock = claim_runtime_dir(&dir).unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700);
        // A second claim of the same stack names the first's pid.
        let e = claim_runtime_dir(&dir).unwrap_err();
        assert!(
            e.to_string()
                .contains(&format!("pid {}", std::process::id())),
            "{e}"
        );
        drop(lock);
        claim_runtime_dir(&dir).expect("free again once the first is gone");
        // Open to others: refused, not used.
        let open = base.join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = claim_runtime_dir(&open).unwrap_err();
        assert!(e.to_string().contains("closed to others"), "{e}");
        // A planted symlink to a directory: refused.
        let link = base.join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        assert!(claim_runtime_dir(&link).is_err());
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn programs_run_from_the_given_bin_dir() {
        let u = Unit::parse(
            "p.service",
            "[Service]\nExecStart=/usr/local/bin/sh -c true\n",
        )
        .unwrap();
        assert_eq!(
            program_of(&u, "/usr/local/bin/sh", Some(Path::new("/bin"))).unwrap(),
            PathBuf::from("/bin/sh")
        );
        let missing =
            program_of(&u, "/usr/local/bin/sh", Some(Path::new("/nonexistent"))).unwrap_err();
        assert_eq!(missing.kind(), ErrorKind::Start);
        assert!(
            missing
                .to_string()
                .contains("/nonexistent/sh does not exist"),
            "{missing}"
        );
    }
}

/// A unit file that is wrong is bad input (exit code 2); anything else is a failure.
impl From<Error> for pipesnake_runtime::Error {
    fn from(e: Error) -> Self {
        match e.kind() {
            ErrorKind::Unit => pipesnake_runtime::Error::config(e),
            ErrorKind::Io | ErrorKind::Start => pipesnake_runtime::Error::failed(e),
        }
    }
}
