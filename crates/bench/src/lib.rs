//! `pipesnake bench latency`: what each hop of the control tick costs on this machine, and what
//! the same pipeline costs without shared memory. One run measures, one after the other and for
//! the same duration and rate, these variants of planner → kinematics → servo-driver (the driver
//! talks to the Dynamixel emulator on a real pty):
//!
//! - `inproc`: planner, kinematics and driver called in one thread — the floor, no IPC at all;
//! - `uds`: kinematics in a child process, plans and targets as length-prefixed JSON over Unix
//!   domain sockets (what one would otherwise write), the driver in the bench's receiving thread;
//! - `iox-event`, `iox-spin`: the real stack processes (input, planner, kinematics, servo-driver)
//!   launched from the shipped unit files, woken by iceoryx2 events or with kinematics and the
//!   driver polling;
//! - `link`: the same processes with the operator's input on a station of its own (its own
//!   iceoryx2 prefix, so shared memory cannot be the path), the commands crossing the Zenoh
//!   link (`pipesnake-link` on each side) through a proxy that adds 0 or 20 ms each way; its
//!   "operator input -> joint targets" counts from when the station's input made the command
//!   (one machine, one clock), and beside it the same hop from the robot link's bound on that
//!   moment (what the planner judges freshness by: never later, so never shorter);
//!
//! each unpinned (the kernel places every process, default scheduler) and pinned (the shipped
//! placement: kinematics alone on CPU 1 under SCHED_FIFO, the rest on CPU 0; spinning, the
//! driver polls on CPU 0 yielding between polls, so the planner and input still get it). Latencies come from the stamps the messages carry (CLOCK_MONOTONIC,
//! shared by all processes) into HDR histograms; losses from sequence numbers and ticks.

#![warn(missing_docs)]

use hdrhistogram::Histogram;
use pipesnake_dynamixel::{bus::Bus, emulator::Emulator, pty, table::Protocol};
use pipesnake_input::{to_command, OperatorSource, Script};
use pipesnake_kinematics::Kinematics;
use pipesnake_planner::{Planner, Servos};
use pipesnake_runtime::Error;
use pipesnake_runtime::{clock::Ticker, realtime, signals, Ipc};
use pipesnake_servo::{Command, Limited, ServoBackend, ServoLimits};
use pipesnake_servo_driver::driver::Driver;
use pipesnake_supervisor::{load_units, sibling_bin_dir, Supervisor};
use pipesnake_types::config::{InputSource, StackConfig, WaitMode};
use pipesnake_types::messages::{
    Health, JointTargets, OperatorCommand, Plan, ServoState, TargetCurve,
};
use pipesnake_types::monotonic_ns;
use pipesnake_types::scenario::{LoadedScenario, Scenario};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The bench's servos are ready once they report out of the safe state; until then it waits.
fn ready_or_waiting(ready: bool) -> Result<(), pipesnake_types::codes::HoldReason> {
    if ready {
        Ok(())
    } else {
        Err(pipesnake_types::codes::HoldReason::RobotSafe)
    }
}

/// Errors name what failed; bad options and inputs are [`Error::Config`] (exit code 2).
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// A failure with what was being done in front of its cause.
trait Ctx<T> {
    fn ctx(self, what: impl std::fmt::Display) -> Result<T>;
}

impl<T, E: std::fmt::Display> Ctx<T> for std::result::Result<T, E> {
    fn ctx(self, what: impl std::fmt::Display) -> Result<T> {
        self.map_err(|e| Error::failed(format!("{what}: {e}")))
    }
}

/// Hop names, in table order.
pub const HOPS: [&str; 8] = [
    "planner tick lateness (wake-up + compute)",
    "plan -> kinematics has it (IPC hop)",
    "kinematics: plan in -> targets out",
    "joint targets -> driver has them (IPC hop)",
    "driver: targets in -> command bytes",
    "plan -> command bytes on the port",
    "operator input -> joint targets",
    "operator input -> joint targets (robot's bound)",
];

/// Added delays each way of the link variants, ms.
pub const LINK_DELAYS_MS: [u64; 2] = [0, 20];

pub mod proxy;

/// What to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Seconds measured per variant (after a one-second warm-up).
    pub duration_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Wait modes of the iceoryx2 variants (empty: both).
    pub waits: Vec<WaitMode>,
    /// Pinnings (false: unpinned, true: pinned; empty: both).
    pub pinnings: Vec<bool>,
    /// Variants by transport: `inproc`, `uds`, `iox`, `link` (empty: all).
    pub transports: Vec<String>,
    /// The scenario whose route and operator script drive the planner.
    pub scenario: PathBuf,
    /// Working directory (configs, sockets, process output).
    pub work_dir: PathBuf,
    /// A real Dynamixel bus instead of the emulator (the servos move as the scenario commands).
    pub port: Option<PathBuf>,
    /// Baud rate of `port`.
    pub baud: Option<u32>,
    /// Dynamixel protocol of `port`, 1 or 2.
    pub protocol: Option<u8>,
    /// CPU hogs run beside the stack the whole time (busy threads, unpinned, normal priority):
    /// what a loaded robot computer does to latency and to losses.
    pub hogs: usize,
    /// Also run each iceoryx2 variant with the live Foxglove server (`pipesnake-foxglove`) and
    /// a client subscribed to every channel it offers, side by side with the same variant
    /// without it.
    pub foxglove: bool,
}

/// `n` threads that keep a CPU busy until dropped.
struct Hogs {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Hogs {
    fn start(n: usize) -> Hogs {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let threads = (0..n)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            })
            .collect();
        Hogs { stop, threads }
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// One hop's distribution, µs.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct HopStats {
    /// What was measured.
    pub hop: String,
    /// Samples.
    pub count: u64,
    /// Percentiles and extremes, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// (latency µs, fraction of samples at or below) for plotting the distribution.
    pub cdf: Vec<(f64, f64)>,
}

/// Lost messages, counted from sequence numbers and tick numbers.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Loss {
    /// Plans published during the measurement.
    pub plans: u64,
    /// Planned ticks for which no joint targets were published.
    pub targets_missing: u64,
    /// Ticks with joint targets that no command on the port was built from.
    pub commands_missing: u64,
    /// Gaps the kinematics process counted on its plan input (iceoryx2 variants).
    pub kinematics_input_gaps: u64,
    /// Gaps the driver counted on its joint-targets input (iceoryx2 variants).
    pub driver_input_gaps: u64,
    /// Gaps in what the bench itself received (must be 0 for the counts above to be complete).
    pub bench_gaps: u64,
}

/// One variant's result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Variant {
    /// `inproc`, `uds-unpinned`, `iox-event-pinned`, …
    pub name: String,
    /// Seconds measured.
    pub duration_s: f64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Hops.
    pub hops: Vec<HopStats>,
    /// Losses.
    pub loss: Loss,
    /// What the Foxglove client got, when the live server ran beside the stack.
    #[serde(default)]
    pub foxglove: Option<FoxgloveLoad>,
}

/// The load the live Foxglove server carried during a variant: what its client received.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct FoxgloveLoad {
    /// Channels the client subscribed to.
    pub channels: u64,
    /// Messages it received.
    pub messages: u64,
    /// Bytes it received.
    pub bytes: u64,
}

/// The whole report (`--json`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    /// `uname -srm` and CPU model.
    pub machine: String,
    /// CPU hogs that ran beside the stack.
    pub hogs: usize,
    /// The variants in the order they ran.
    pub variants: Vec<Variant>,
}

/// Latency samples of one variant, by hop.
struct Recorder {
    hist: BTreeMap<&'static str, Histogram<u64>>,
}

impl Recorder {
    fn new() -> Self {
        Recorder {
            hist: BTreeMap::new(),
        }
    }
    fn record(&mut self, hop: &'static str, from_ns: u64, to_ns: u64) {
        if from_ns == 0 || to_ns == 0 {
            return;
        }
        let h = self
            .hist
            .entry(hop)
            .or_insert_with(|| Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("bounds"));
        // Same clock in every process, so a negative difference is impossible; saturate anyway.
        h.saturating_record(to_ns.saturating_sub(from_ns).max(1));
    }
    fn stats(&self) -> Vec<HopStats> {
        HOPS.iter()
            .filter_map(|hop| self.hist.get(hop).map(|h| (hop, h)))
            .map(|(hop, h)| {
                let us = |ns: u64| ns as f64 / 1e3;
                let mut cdf = vec![];
                for q in 0..=200 {
                    let f = 1.0 - 10f64.powf(-(q as f64) * 4.0 / 200.0);
                    cdf.push((us(h.value_at_quantile(f)), f));
                }
                cdf.push((us(h.max()), 1.0));
                HopStats {
                    hop: hop.to_string(),
                    count: h.len(),
                    p50_us: us(h.value_at_quantile(0.5)),
                    p90_us: us(h.value_at_quantile(0.9)),
                    p99_us: us(h.value_at_quantile(0.99)),
                    p999_us: us(h.value_at_quantile(0.999)),
                    max_us: us(h.max()),
                    cdf,
                }
            })
            .collect()
    }
}

/// Runs every selected variant.
pub fn latency(opts: &Options) -> Result<Report> {
    if !(opts.rate_hz.is_finite() && opts.rate_hz >= 1.0 && opts.rate_hz <= 5000.0) {
        return Err(Error::config(format!(
            "--rate {}: expected 1 to 5000 Hz",
            opts.rate_hz
        )));
    }
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(Error::config(format!(
            "--duration {}: expected a positive number of seconds",
            opts.duration_s
        )));
    }
    std::fs::create_dir_all(&opts.work_dir)
        .map_err(|e| Error::failed(format!("creating {}: {e}", opts.work_dir.display())))?;
    if opts.hogs > 64 {
        return Err(Error::config(format!("--hogs {}: at most 64", opts.hogs)));
    }
    let _hogs = Hogs::start(opts.hogs);
    let mut config = StackConfig::default();
    config.rate_hz = opts.rate_hz;
    config.time_scale = 1.0;
    let scenario_path = std::fs::canonicalize(&opts.scenario).map_err(|e| {
        Error::config(format!(
            "{}: cannot read the scenario: {e}",
            opts.scenario.display()
        ))
    })?;
    let loaded = Scenario::load(&scenario_path, &config.robot).map_err(|e| Error::config(e))?;
    config.scenario = Some(scenario_path);
    config.input.source = InputSource::Script;
    if let Some(b) = opts.baud {
        config.driver.baud = b;
    }
    if let Some(p) = opts.protocol {
        config.driver.protocol = p;
    }
    if let Some(p) = &opts.port {
        config.driver.port = p.clone();
    }
    config
        .validate()
        .map_err(|e| Error::config(format!("--port/--baud/--protocol: {e}")))?;
    let all = |v: &[String], t: &str| v.is_empty() || v.iter().any(|x| x == t);
    let waits = if opts.waits.is_empty() {
        vec![WaitMode::Event, WaitMode::Spin]
    } else {
        opts.waits.clone()
    };
    let pinnings = if opts.pinnings.is_empty() {
        vec![false, true]
    } else {
        opts.pinnings.clone()
    };
    let mut out = vec![];
    let pin_name = |p: bool| if p { "pinned" } else { "unpinned" };
    if all(&opts.transports, "inproc") {
        eprintln!("bench: inproc");
        out.push(inproc(opts, &config, &loaded)?);
    }
    if all(&opts.transports, "uds") {
        for &p in &pinnings {
            eprintln!("bench: uds-{}", pin_name(p));
            out.push(uds(opts, &config, &loaded, p)?);
        }
    }
    if all(&opts.transports, "iox") {
        let foxglove: &[bool] = if opts.foxglove {
            &[false, true]
        } else {
            &[false]
        };
        for &w in &waits {
            for &p in &pinnings {
                for &fx in foxglove {
                    let name = format!(
                        "iox-{}-{}{}",
                        if w == WaitMode::Spin { "spin" } else { "event" },
                        pin_name(p),
                        if fx { "+foxglove" } else { "" }
                    );
                    eprintln!("bench: {name}");
                    out.push(iox(opts, &config, &name, w, p, fx, None)?);
                }
            }
            if signals::terminating() {
                return Err(Error::failed(format!("interrupted")));
            }
        }
    }
    if all(&opts.transports, "link") {
        for &p in &pinnings {
            for d in LINK_DELAYS_MS {
                let name = format!("link-event-{}+{d}ms", pin_name(p));
                eprintln!("bench: {name}");
                out.push(iox(
                    opts,
                    &config,
                    &name,
                    WaitMode::Event,
                    p,
                    false,
                    Some(d),
                )?);
                if signals::terminating() {
                    return Err(Error::failed(format!("interrupted")));
                }
            }
        }
    }
    Ok(Report {
        machine: machine(),
        hogs: opts.hogs,
        variants: out,
    })
}

/// The machine, for the record.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    // SAFETY: sysconf takes a constant.
    let cpus = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    format!("{cpus} x {cpu}, Linux {kernel}")
}

/// An emulated robot's worth of MX-64s on a pty in this process, and a started driver on it.
/// A started driver: on the configured port with `real_bus`, else on an emulator's pty served
/// by this process.
fn local_driver(
    config: &StackConfig,
    real_bus: bool,
) -> Result<Limited<Driver<Box<dyn serialport::SerialPort>>>> {
    let servos = config.servo_map().map_err(|e| Error::failed(e))?;
    let protocol = if config.driver.protocol == 1 {
        Protocol::V1
    } else {
        Protocol::V2
    };
    let dev = if real_bus {
        config.driver.port.clone()
    } else {
        let ids: Vec<u8> = servos.iter().map(|s| s.id).collect();
        let emu = Arc::new(Mutex::new(Emulator::new(protocol, &ids)));
        pty::serve(emu, None)
            .map_err(|e| Error::failed(format!("starting the emulator's pty: {e}")))?
    };
    let port = serialport::new(dev.to_string_lossy(), config.driver.baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| Error::failed(format!("opening {}: {e}", dev.display())))?;
    let driver = Driver::new(
        Bus::new(port, protocol, config.driver.baud),
        &servos,
        config.robot.units(),
        Duration::from_secs_f64(config.driver.stale_after_s),
    );
    // The same limits the servo-driver process wraps its driver in.
    let limits = ServoLimits::for_robot(&config.robot, config.servo.joint_speed_limit_rad_s)
        .with_servos(&servos);
    let mut driver = Limited::new(driver, config.robot.units(), limits);
    driver
        .start()
        .map_err(|e| Error::failed(format!("driver start-up: {e}")))?;
    Ok(driver)
}

/// The operator command of the scenario's script at `tick`, stamped now.
fn operator_at(
    script: &mut Script,
    tick: u64,
    dt_s: f64,
    seq: u64,
) -> pipesnake_types::messages::OperatorCommand {
    let mut c = to_command(&script.sample(tick as f64 * dt_s), script.kind());
    let now = monotonic_ns();
    c.header.seq = seq;
    c.header.stamp_ns = now;
    c.header.origin_stamp_ns = now;
    c
}

/// Records the targets' hops; `station_ns`: when the station made the command they follow
/// (a link variant), else it was made on this bus at their `origin_stamp_ns`.
fn record_targets(rec: &mut Recorder, plan_ns: u64, t: &JointTargets, station_ns: Option<u64>) {
    rec.record(HOPS[1], plan_ns, t.plan_received_ns);
    rec.record(HOPS[2], t.plan_received_ns, t.header.stamp_ns);
    match station_ns {
        None => rec.record(HOPS[6], t.header.origin_stamp_ns, t.header.stamp_ns),
        Some(made) => {
            rec.record(HOPS[6], made, t.header.stamp_ns);
            rec.record(HOPS[7], t.header.origin_stamp_ns, t.header.stamp_ns);
        }
    }
}

fn record_command(rec: &mut Recorder, plan_ns: u64, t: &JointTargets, st: &ServoState) {
    rec.record(HOPS[3], t.header.stamp_ns, st.targets_received_ns);
    rec.record(HOPS[4], st.targets_received_ns, st.command_written_ns);
    rec.record(HOPS[5], plan_ns, st.command_written_ns);
}

/// The floor: one thread, no IPC.
fn inproc(opts: &Options, config: &StackConfig, loaded: &LoadedScenario) -> Result<Variant> {
    let mut planner = Planner::new(config, loaded, None)?;
    let mut kin = Kinematics::new(config.robot, config.kinematics.fit);
    kin.set_curve(&planner.curve_message())
        .map_err(|e| Error::failed(format!("curve: {e}")))?;
    let mut driver = local_driver(config, opts.port.is_some())?;
    let mut script = Script(loaded.scenario.operator.clone());
    let mut rec = Recorder::new();
    let mut loss = Loss::default();
    let mut ticker = Ticker::new(config.wall_period_ns());
    let (warm_up, end) = deadlines(opts, 1.0);
    let mut ready = false;
    let mut seq = 0;
    while monotonic_ns() < end && !signals::terminating() {
        let deadline = ticker.wait();
        seq += 1;
        let op = operator_at(&mut script, planner.plan().tick, config.dt_s(), seq);
        let mut plan = planner.tick(Some(&op), ready_or_waiting(ready), Servos::Absent);
        plan.header.stamp_ns = monotonic_ns();
        let measuring = deadline >= warm_up;
        loss.plans += measuring as u64;
        let received = monotonic_ns();
        let Ok(mut t) = kin.targets(&plan) else {
            loss.targets_missing += measuring as u64;
            continue;
        };
        t.plan_received_ns = received;
        t.header.origin_stamp_ns = op.header.stamp_ns;
        t.header.stamp_ns = monotonic_ns();
        let st = driver.cycle(Command::Track(&t), t.header.stamp_ns, config.dt_s());
        ready = st.safe_state == 0;
        if measuring {
            rec.record(HOPS[0], deadline, plan.header.stamp_ns);
            record_targets(&mut rec, plan.header.stamp_ns, &t, None);
            let mut st = st;
            st.targets_received_ns = t.header.stamp_ns;
            if st.command_written_ns == 0 {
                loss.commands_missing += 1;
            } else {
                record_command(&mut rec, plan.header.stamp_ns, &t, &st);
            }
        }
    }
    Ok(Variant {
        name: "inproc".into(),
        duration_s: opts.duration_s,
        rate_hz: opts.rate_hz,
        hops: rec.stats(),
        loss,
        foxglove: None,
    })
}

/// When measuring starts (after `warm_up_s`) and ends.
fn deadlines(opts: &Options, warm_up_s: f64) -> (u64, u64) {
    let now = monotonic_ns();
    let warm_up = now + (warm_up_s * 1e9) as u64;
    (warm_up, warm_up + (opts.duration_s * 1e9) as u64)
}

/// A frame on the Unix-socket pipeline: 4-byte little-endian length, then JSON.
#[derive(Serialize, Deserialize)]
enum Frame {
    Curve(Box<TargetCurve>),
    Plan(Box<Plan>),
    Targets(Box<JointTargets>),
    Stop,
}

fn write_frame(s: &mut UnixStream, f: &Frame) -> Result<()> {
    let body = serde_json::to_vec(f).ctx("encoding a bench frame")?;
    let mut buf = Vec::with_capacity(body.len() + 4);
    buf.extend_from_slice(&(body.len() as u32).to_le_bytes());
    buf.extend_from_slice(&body);
    s.write_all(&buf).ctx("writing a bench frame")?;
    Ok(())
}

fn read_frame(s: &mut UnixStream, buf: &mut Vec<u8>) -> Result<Frame> {
    let mut len = [0u8; 4];
    s.read_exact(&mut len).ctx("reading a bench frame")?;
    let n = u32::from_le_bytes(len) as usize;
    if n > 1 << 20 {
        return Err(Error::failed(format!(
            "frame of {n} bytes: not a pipesnake bench peer"
        )));
    }
    buf.resize(n, 0);
    s.read_exact(buf).ctx("reading a bench frame")?;
    serde_json::from_slice(buf).ctx("decoding a bench frame")
}

/// The kinematics stage of the Unix-socket pipeline (`pipesnake bench uds-stage`): reads plans,
/// writes targets stamped after computing them, as the kinematics process does.
pub fn uds_stage(socket: &Path, config: &Path, pin: bool) -> Result<()> {
    let config = StackConfig::load(config).map_err(|e| Error::config(e))?;
    if pin {
        realtime::apply(
            Some(config.kinematics.cpu),
            config.kinematics.realtime_priority,
            true,
        );
    }
    let mut s = UnixStream::connect(socket)
        .map_err(|e| Error::failed(format!("connecting {}: {e}", socket.display())))?;
    let mut kin = Kinematics::new(config.robot, config.kinematics.fit);
    let mut buf = vec![];
    loop {
        match read_frame(&mut s, &mut buf)? {
            Frame::Curve(c) => kin
                .set_curve(&c)
                .map_err(|e| Error::failed(format!("curve: {e}")))?,
            Frame::Plan(p) => {
                let received = monotonic_ns();
                if let Ok(mut t) = kin.targets(&p) {
                    t.plan_received_ns = received;
                    t.header.origin_stamp_ns = p.header.origin_stamp_ns;
                    t.header.seq = p.header.seq;
                    t.header.stamp_ns = monotonic_ns();
                    write_frame(&mut s, &Frame::Targets(Box::new(t)))?;
                }
            }
            Frame::Stop | Frame::Targets(_) => {
                write_frame(&mut s, &Frame::Stop)?;
                return Ok(());
            }
        }
    }
}

/// Plans out over a Unix socket to a kinematics child, targets back, the driver in this process.
fn uds(
    opts: &Options,
    config: &StackConfig,
    loaded: &LoadedScenario,
    pin: bool,
) -> Result<Variant> {
    let name = format!("uds-{}", if pin { "pinned" } else { "unpinned" });
    let real_bus = opts.port.is_some();
    let sock = opts.work_dir.join(format!("{name}.sock"));
    let _ = std::fs::remove_file(&sock);
    let cfg_path = opts.work_dir.join(format!("{name}.toml"));
    let text = toml::to_string(config).ctx("encoding the bench config")?;
    std::fs::write(&cfg_path, text).ctx(cfg_path.display())?;
    let listener = UnixListener::bind(&sock)
        .map_err(|e| Error::failed(format!("binding {}: {e}", sock.display())))?;
    let mut child = std::process::Command::new(std::env::current_exe().ctx("locating pipesnake")?)
        .args(["bench", "uds-stage", "--socket"])
        .arg(&sock)
        .arg("--config")
        .arg(&cfg_path)
        .args(if pin { vec!["--pin"] } else { vec![] })
        .spawn()
        .map_err(|e| Error::failed(format!("starting the uds kinematics stage: {e}")))?;
    let (mut tx, _) = listener.accept().ctx("accepting the uds stage")?;
    let mut rx = tx.try_clone().ctx("the uds stage socket")?;
    set_affinity(if pin { Some(0) } else { None });
    let mut planner = Planner::new(config, loaded, None)?;
    write_frame(&mut tx, &Frame::Curve(Box::new(planner.curve_message())))?;
    // tick → (plan stamp, operator stamp), written by the planner thread, read by the receiver.
    const RING: usize = 1 << 14;
    let ring: Arc<Vec<(AtomicU64, AtomicU64)>> = Arc::new(
        (0..RING)
            .map(|_| (AtomicU64::new(0), AtomicU64::new(0)))
            .collect(),
    );
    let ready = Arc::new(AtomicBool::new(false));
    let (warm_up, end) = deadlines(opts, 1.0);
    let receiver = {
        let (ring, ready, config) = (ring.clone(), ready.clone(), config.clone());
        std::thread::spawn(move || -> Result<(Recorder, Loss, BTreeSet<u64>)> {
            let mut driver = local_driver(&config, real_bus)?;
            let (mut rec, mut loss, mut ticks) =
                (Recorder::new(), Loss::default(), BTreeSet::new());
            let mut buf = vec![];
            while let Frame::Targets(t) = read_frame(&mut rx, &mut buf)? {
                let received = monotonic_ns();
                let mut st = driver.cycle(Command::Track(&t), received, config.dt_s());
                st.targets_received_ns = received;
                ready.store(st.safe_state == 0, Ordering::Relaxed);
                let slot = &ring[t.header.tick as usize % RING];
                let plan_ns = slot.0.load(Ordering::Acquire);
                if plan_ns >= warm_up {
                    ticks.insert(t.header.tick);
                    record_targets(&mut rec, plan_ns, &t, None);
                    if st.command_written_ns == 0 {
                        loss.commands_missing += 1;
                    } else {
                        record_command(&mut rec, plan_ns, &t, &st);
                    }
                }
            }
            Ok((rec, loss, ticks))
        })
    };
    let mut script = Script(loaded.scenario.operator.clone());
    let mut ticker = Ticker::new(config.wall_period_ns());
    let mut planned = vec![];
    let mut lateness = Recorder::new();
    let mut seq = 0;
    // A receiver that ended early (its driver failed) no longer reads the stage's targets: the
    // stage would block writing them and this loop writing plans, so it is watched each tick.
    while monotonic_ns() < end && !signals::terminating() && !receiver.is_finished() {
        let deadline = ticker.wait();
        seq += 1;
        let op = operator_at(&mut script, planner.plan().tick, config.dt_s(), seq);
        let mut plan = planner.tick(
            Some(&op),
            ready_or_waiting(ready.load(Ordering::Relaxed)),
            Servos::Absent,
        );
        plan.header.seq = seq;
        plan.header.origin_stamp_ns = op.header.stamp_ns;
        plan.header.stamp_ns = monotonic_ns();
        let slot = &ring[plan.header.tick as usize % RING];
        slot.1.store(op.header.stamp_ns, Ordering::Relaxed);
        slot.0.store(plan.header.stamp_ns, Ordering::Release);
        if deadline >= warm_up {
            planned.push(plan.header.tick);
            lateness.record(HOPS[0], deadline, plan.header.stamp_ns);
        }
        write_frame(&mut tx, &Frame::Plan(Box::new(plan)))?;
    }
    if receiver.is_finished() {
        let _ = child.kill();
    } else {
        std::thread::sleep(Duration::from_millis(50));
        write_frame(&mut tx, &Frame::Stop)?;
    }
    let _ = child.wait();
    // The stage closes its end after Stop; the receiver's read then fails: that is its end.
    let (mut rec, mut loss, ticks) = match receiver.join() {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => return Err(Error::failed(format!("uds receiver: {e:#}"))),
        Err(_) => return Err(Error::failed(format!("uds receiver panicked"))),
    };
    let _ = std::fs::remove_file(&sock);
    set_affinity(None);
    rec.hist.extend(lateness.hist);
    loss.plans = planned.len() as u64;
    loss.targets_missing = planned.iter().filter(|t| !ticks.contains(t)).count() as u64;
    Ok(Variant {
        name,
        duration_s: opts.duration_s,
        rate_hz: opts.rate_hz,
        hops: rec.stats(),
        loss,
        foxglove: None,
    })
}

/// The real processes over iceoryx2; with `link_delay_ms`, the input on a station of its own
/// across the link, that many ms added each way.
fn iox(
    opts: &Options,
    base: &StackConfig,
    name: &str,
    wait: WaitMode,
    pin: bool,
    foxglove: bool,
    link_delay_ms: Option<u64>,
) -> Result<Variant> {
    let dir = opts.work_dir.join(name);
    std::fs::create_dir_all(&dir).ctx(dir.display())?;
    let link = dir.join("ttyDXL");
    let _ = std::fs::remove_file(&link);
    // Pinned: this process and the emulator it starts (a stand-in for the servos) stay off the
    // hot core too, as every other process of the stack does.
    set_affinity(if pin { Some(0) } else { None });
    let mut emulator = match &opts.port {
        Some(_) => None,
        None => Some(
            std::process::Command::new(std::env::current_exe().ctx("locating pipesnake")?)
                .args(["dxl", "emulate", "--protocol"])
                .arg(base.driver.protocol.to_string())
                .arg("--link")
                .arg(&link)
                .stdout(std::process::Stdio::null())
                .spawn()
                .map_err(|e| Error::failed(format!("starting the emulator: {e}")))?,
        ),
    };
    let guard = emulator.as_mut().map(KillOnDrop);
    let t0 = Instant::now();
    while guard.is_some() && !link.exists() {
        if t0.elapsed() > Duration::from_secs(10) {
            return Err(Error::failed(format!(
                "the emulator did not create {} within 10 s",
                link.display()
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut config = base.clone();
    // Prefixes have at most 32 characters (a station's adds "st"): the name abbreviated.
    let tag = name
        .replace("unpinned", "u")
        .replace("pinned", "p")
        .replace("event", "e")
        .replace("spin", "s")
        .replace("foxglove", "f")
        .replace(['-', '+'], "");
    config.prefix = format!("bench{}{tag}", std::process::id());
    if opts.port.is_none() {
        config.driver.port = link.clone();
    }
    config.kinematics.wait = wait;
    config.driver.spin_wait = wait == WaitMode::Spin;
    config.kinematics.pin = pin;
    // SCHED_FIFO only when pinned and sleeping: a FIFO task that spins is throttled by the
    // kernel (sched_rt_runtime_us: 50 ms off the CPU every second — measured here as 5 % of the
    // ticks lost), so the spinning core runs under the default scheduler, alone on its CPU.
    config.kinematics.realtime_priority = if pin && wait == WaitMode::Event {
        50
    } else {
        0
    };
    // The operator's commands at the control rate, so that "operator input -> joint targets"
    // measures the pipeline rather than the age of a 50 Hz gamepad sample.
    config.input.rate_hz = config.rate_hz;
    // Across the link: the robot's link listening on loopback, the station's connecting to it
    // through a proxy that adds the delay each way.
    let station = match link_delay_ms {
        None => None,
        Some(d) => {
            let listen = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .ctx("finding a free port for the link")?;
            let proxy = proxy::Proxy::start(listen).ctx("starting the link's proxy")?;
            proxy.set_delay_ms(d);
            let st = pipesnake_runtime::station::split_for_station(
                &mut config,
                &dir,
                listen,
                proxy.addr,
            )?;
            let path = dir.join("station.toml");
            let text = toml::to_string(&st).ctx("encoding the station's config")?;
            std::fs::write(&path, text).ctx(path.display())?;
            Some((path, proxy))
        }
    };
    let cfg_path = dir.join("stack.toml");
    let text = toml::to_string(&config).ctx("encoding the bench config")?;
    std::fs::write(&cfg_path, text).ctx(cfg_path.display())?;
    const INPUT: &str = "pipesnake-input.service";
    const LINK: &str = "pipesnake-link.service";
    let mut all = load_units(None)?;
    if !pin {
        for u in &mut all {
            u.cpu_affinity.clear();
        }
    }
    let linked = station.is_some();
    let units: Vec<_> = all
        .iter()
        .filter(|u| {
            !matches!(
                u.name.as_str(),
                "pipesnake-simulator.service" | "pipesnake-logger.service"
            ) && (foxglove || u.name != "pipesnake-foxglove.service")
                && (if linked {
                    u.name != INPUT
                } else {
                    u.name != LINK
                })
        })
        .cloned()
        .collect();
    let station_units: Vec<_> = all
        .iter()
        .filter(|u| u.name == INPUT || u.name == LINK)
        .cloned()
        .collect();
    let foxglove_addr = if foxglove {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .ctx("finding a free port for the Foxglove server")?
            .port();
        Some(std::net::SocketAddr::from(([127, 0, 0, 1], port)))
    } else {
        None
    };
    let mut env: HashMap<String, String> = [
        (
            "PIPESNAKE_CONFIG".to_string(),
            cfg_path.display().to_string(),
        ),
        ("RUST_LOG".to_string(), "warn".to_string()),
    ]
    .into();
    if let Some(a) = foxglove_addr {
        env.insert("PIPESNAKE_FOXGLOVE_LISTEN".into(), a.to_string());
    }
    let bin_dir = sibling_bin_dir()?;
    let ipc = Ipc::of(&config, "bench")?;
    let mut plans = ipc.subscriber::<Plan>(1024)?;
    let mut targets = ipc.subscriber::<JointTargets>(1024)?;
    let mut servos = ipc.subscriber::<ServoState>(1024)?;
    let mut health = ipc.subscriber::<Health>(64)?;
    let mut commands = ipc.subscriber::<OperatorCommand>(1024)?;
    // Short: the units' notify sockets live here, and a socket path has at most 107 bytes.
    let mut sup = Supervisor::start(&units, env.clone(), Some(&bin_dir), &dir.join("p"))?;
    let mut station_sup = match &station {
        None => None,
        Some((path, _)) => {
            let mut env = env;
            env.insert("PIPESNAKE_CONFIG".into(), path.display().to_string());
            env.remove("PIPESNAKE_FOXGLOVE_LISTEN");
            Some(Supervisor::start(
                &station_units,
                env,
                Some(&bin_dir),
                &dir.join("s"),
            )?)
        }
    };
    let client_stop = Arc::new(AtomicBool::new(false));
    let client = foxglove_addr.map(|a| {
        let stop = client_stop.clone();
        std::thread::spawn(move || foxglove_client(a, &stop))
    });
    // Zenoh's session takes a moment to open and authenticate: the link variants warm up longer.
    let (warm_up, end) = deadlines(opts, if linked { 3.0 } else { 1.0 });
    let mut rec = Recorder::new();
    let mut loss = Loss::default();
    // Across the link: when the station made each command, by the bound the robot gave it.
    let mut made_at: HashMap<u64, u64> = HashMap::new();
    let mut plan_at: HashMap<u64, u64> = HashMap::new();
    let mut target_at: HashMap<u64, JointTargets> = HashMap::new();
    let (mut planned, mut targeted, mut commanded) =
        (BTreeSet::new(), BTreeSet::new(), BTreeSet::new());
    let mut last_health: HashMap<u8, Health> = HashMap::new();
    let mut failure = None;
    while monotonic_ns() < end + 100_000_000 && !signals::terminating() {
        std::thread::sleep(Duration::from_millis(5));
        let station_events = station_sup.as_mut().map(|s| s.poll()).unwrap_or_default();
        for ev in sup.poll().into_iter().chain(station_events) {
            if let pipesnake_supervisor::Event::Failed { unit, reason } = ev {
                failure = Some(format!("{unit} failed: {reason}"));
            }
        }
        if failure.is_some() {
            break;
        }
        // Newest stage first: whatever servo state is taken here has its targets and plan
        // published before, so they are taken below (now or earlier) — no tick falls between.
        let (mut new_servos, mut new_targets, mut new_plans) = (vec![], vec![], vec![]);
        servos.drain(|s| new_servos.push(*s))?;
        targets.drain(|t| new_targets.push(*t))?;
        plans.drain(|p| new_plans.push(*p))?;
        commands.drain(|c| {
            if linked {
                made_at.insert(c.header.origin_stamp_ns, c.station_stamp_ns);
            }
        })?;
        for p in &new_plans {
            if p.deadline_ns >= warm_up && p.deadline_ns < end {
                plan_at.insert(p.header.tick, p.header.stamp_ns);
                planned.insert(p.header.tick);
                rec.record(HOPS[0], p.deadline_ns, p.header.stamp_ns);
            }
        }
        for t in &new_targets {
            if let Some(&p) = plan_at.get(&t.header.tick) {
                targeted.insert(t.header.tick);
                // Targets of a command the bench did not see (0: not recorded) count only
                // from the robot's bound.
                let made = made_at.get(&t.header.origin_stamp_ns).copied();
                record_targets(&mut rec, p, t, linked.then(|| made.unwrap_or(0)));
                target_at.insert(t.header.tick, *t);
            }
        }
        for s in &new_servos {
            if let (Some(t), Some(&p)) =
                (target_at.get(&s.header.tick), plan_at.get(&s.header.tick))
            {
                if s.command_written_ns != 0 && commanded.insert(s.header.tick) {
                    record_command(&mut rec, p, t, s);
                }
            }
        }
        health.drain(|h| {
            last_health.insert(h.process, *h);
        })?;
    }
    loss.bench_gaps = plans.gaps + targets.gaps + servos.gaps;
    client_stop.store(true, Ordering::Relaxed);
    let foxglove = match client.map(|c| c.join()) {
        None => None,
        Some(Ok(Ok(load))) if load.messages > 0 => Some(load),
        Some(Ok(Ok(_))) => {
            failure.get_or_insert(format!(
                "the Foxglove client received nothing from ws://{}",
                foxglove_addr.map(|a| a.to_string()).unwrap_or_default()
            ));
            None
        }
        Some(Ok(Err(e))) => {
            failure.get_or_insert(format!("the Foxglove client: {e}"));
            None
        }
        Some(Err(_)) => {
            failure.get_or_insert("the Foxglove client panicked".into());
            None
        }
    };
    if let Some(mut st) = station_sup {
        st.stop_all();
    }
    sup.stop_all();
    drop(guard);
    set_affinity(None);
    if let Some(f) = failure {
        return Err(Error::failed(format!(
            "{name}: {f} (process output in {})",
            dir.join("p").display()
        )));
    }
    loss.plans = planned.len() as u64;
    loss.targets_missing = planned.iter().filter(|t| !targeted.contains(t)).count() as u64;
    loss.commands_missing = targeted.iter().filter(|t| !commanded.contains(t)).count() as u64;
    loss.kinematics_input_gaps = last_health.get(&2).map(|h| h.input_gaps).unwrap_or(0);
    loss.driver_input_gaps = last_health.get(&3).map(|h| h.input_gaps).unwrap_or(0);
    if loss.plans == 0 {
        return Err(Error::failed(format!(
            "{name}: no plans were published (process output in {})",
            dir.join("p").display()
        )));
    }
    Ok(Variant {
        name: name.into(),
        duration_s: opts.duration_s,
        rate_hz: opts.rate_hz,
        hops: rec.stats(),
        loss,
        foxglove,
    })
}

/// A Foxglove client (protocol `foxglove.sdk.v1`) on `addr`: connects (the server may still be
/// starting: 10 s of tries), subscribes to every channel advertised, and counts what it gets
/// until `stop`.
fn foxglove_client(addr: std::net::SocketAddr, stop: &AtomicBool) -> Result<FoxgloveLoad> {
    use tungstenite::client::IntoClientRequest;
    let t0 = Instant::now();
    let stream = loop {
        match std::net::TcpStream::connect(addr) {
            Ok(s) => break s,
            Err(e) if t0.elapsed() > Duration::from_secs(10) => {
                return Err(Error::failed(format!("connecting to ws://{addr}: {e}")))
            }
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    };
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .ctx("setting the client's read timeout")?;
    let mut req = format!("ws://{addr}")
        .into_client_request()
        .ctx("the client's request")?;
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static("foxglove.sdk.v1"),
    );
    let (mut ws, _) = tungstenite::client::client(req, stream)
        .map_err(|e| Error::failed(format!("the WebSocket handshake with ws://{addr}: {e}")))?;
    let mut load = FoxgloveLoad::default();
    while !stop.load(Ordering::Relaxed) {
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) => {
                let v: serde_json::Value =
                    serde_json::from_str(t.as_str()).ctx("a text message from the server")?;
                if v["op"] == "advertise" {
                    let subs: Vec<serde_json::Value> = v["channels"]
                        .as_array()
                        .into_iter()
                        .flatten()
                        .map(|c| {
                            load.channels += 1;
                            serde_json::json!({"id": load.channels, "channelId": c["id"]})
                        })
                        .collect();
                    ws.send(tungstenite::Message::text(
                        serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
                    ))
                    .ctx("subscribing")?;
                }
            }
            Ok(tungstenite::Message::Binary(b)) => {
                load.messages += 1;
                load.bytes += b.len() as u64;
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => return Err(Error::failed(format!("reading from ws://{addr}: {e}"))),
        }
    }
    let _ = ws.close(None);
    Ok(load)
}

/// Pins the calling thread (and what it spawns from now on) to `cpu`, or lets it run anywhere.
fn set_affinity(cpu: Option<usize>) {
    // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let cpus = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
        for c in 0..cpus {
            if cpu.is_none_or(|p| p == c) {
                libc::CPU_SET(c, &mut set);
            }
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

struct KillOnDrop<'a>(&'a mut std::process::Child);

impl Drop for KillOnDrop<'_> {
    fn drop(&mut self) {
        // SAFETY: kill takes a pid and a signal number.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

/// Prints the report as one table per variant.
pub fn print(r: &Report) {
    println!("machine: {}", r.machine);
    if r.hogs > 0 {
        println!("under {} CPU hogs (busy threads beside the stack)", r.hogs);
    }
    for v in &r.variants {
        println!("\n{} ({} s at {} Hz)", v.name, v.duration_s, v.rate_hz);
        println!(
            "  {:<48} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9}",
            "hop (µs)", "count", "p50", "p90", "p99", "p99.9", "max"
        );
        for h in &v.hops {
            println!(
                "  {:<48} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                h.hop, h.count, h.p50_us, h.p90_us, h.p99_us, h.p999_us, h.max_us
            );
        }
        if let Some(f) = &v.foxglove {
            println!(
                "  Foxglove server on: its client got {} messages ({:.1} MB) on {} channels",
                f.messages,
                f.bytes as f64 / 1e6,
                f.channels
            );
        }
        let l = &v.loss;
        println!(
            "  lost: {} plans -> {} without targets, {} targets without a command; gaps: kinematics {}, driver {}, bench {}",
            l.plans, l.targets_missing, l.commands_missing, l.kinematics_input_gaps, l.driver_input_gaps, l.bench_gaps
        );
    }
}
