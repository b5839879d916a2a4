//! `pipesnake view`: the operator's interface system (Section 6 of the paper) as a page served on
//! loopback only. It follows the live stack (its topics, by the config's prefix) or a recorded
//! log (paced by the log's own clock) and shows, in side (x–z) and top (x–y) views, the pipe, the
//! target curve, the target posture (forward kinematics of the joint targets) and the present
//! posture (forward kinematics of the servos' reported angles), both placed on the curve by the
//! paper's fit; each module's mode; the head's position; ω_add and its time integral; and the
//! servos in fault, by name. The page polls `/state` (JSON) ten times a second.

use pipesnake_control::fk::place_on_curve;
use pipesnake_control::scheduler::Mode;
use pipesnake_log::{decode, read, Record};
use pipesnake_runtime::Error;
use pipesnake_runtime::{signals, Ipc};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{
    Checked, GroundTruth, JointTargets, Plan, ServoReading, ServoState,
};
use pipesnake_types::scenario::{LoadedScenario, Scenario};
use serde::Serialize;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Errors name what failed; bad options and inputs are [`Error::Config`] (exit code 2).
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Where the view's data comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// The running stack of this config.
    Live(PathBuf),
    /// A recorded log, replayed at `speed` × its own pace.
    Log {
        /// The log (.mcap).
        path: PathBuf,
        /// Playback speed.
        speed: f64,
    },
}

/// The newest of every topic the page shows.
#[derive(Default)]
struct Latest {
    plan: Option<Plan>,
    targets: Option<JointTargets>,
    servo: Option<ServoState>,
    truth: Option<GroundTruth>,
    omega_integral_rad: f64,
    last_tick: Option<u64>,
    ended: bool,
}

impl Latest {
    fn take_plan(&mut self, p: &Plan) {
        if self.last_tick.is_none_or(|t| p.header.tick > t) {
            self.omega_integral_rad += p.omega_add_rad_s * p.dt_s;
            self.last_tick = Some(p.header.tick);
        }
        self.plan = Some(*p);
    }
}

/// A posture: the head and the axles, m, in the world.
#[derive(Serialize)]
struct Posture {
    head_m: [f64; 3],
    axles_m: Vec<[f64; 3]>,
}

#[derive(Serialize)]
struct Fault {
    servo: String,
    stale: bool,
    error_bits: u8,
    faults: u32,
    age_ms: f64,
}

/// What `/state` returns.
#[derive(Serialize)]
struct State {
    source: String,
    ended: bool,
    tick: u64,
    time_s: f64,
    head_s_m: f64,
    head_m: Option<[f64; 3]>,
    modes: Vec<&'static str>,
    hold: u8,
    safe_state: bool,
    omega_add_rad_s: f64,
    omega_add_integral_rad: f64,
    target: Option<Posture>,
    present: Option<Posture>,
    faults: Vec<Fault>,
}

fn mode_name(m: u8) -> &'static str {
    match Mode::from_u8(m) {
        Some(Mode::AntiSlip) => "anti-slip",
        Some(Mode::Extending) => "extending",
        Some(Mode::Normal) => "normal",
        Some(Mode::Contracting) => "contracting",
        None => "?",
    }
}

fn posture(yaw: &[f64], pitch: &[f64], plan: &Plan, s: &LoadedScenario) -> Option<Posture> {
    let plan = plan.to_control().ok()?;
    let body = place_on_curve(yaw, pitch, &plan, &s.designed.curve, 0.0, &s.robot);
    Some(Posture {
        head_m: body.head_m.into(),
        axles_m: body.axle_m[..body.units]
            .iter()
            .map(|a| (*a).into())
            .collect(),
    })
}

fn state(l: &Latest, s: &LoadedScenario, source: &str) -> State {
    let n = s.robot.units();
    let plan = l.plan.as_ref();
    let target = match (plan, &l.targets) {
        (Some(p), Some(t)) if t.units as usize == n => {
            posture(&t.yaw_rad[..n], &t.pitch_rad[..n - 1], p, s)
        }
        _ => None,
    };
    let present = match (plan, &l.servo) {
        (Some(p), Some(st)) if st.units as usize == n => {
            let yaw: Vec<f64> = st.yaw[..n].iter().map(|r| r.position_rad).collect();
            let pitch: Vec<f64> = st.pitch[..n - 1].iter().map(|r| r.position_rad).collect();
            posture(&yaw, &pitch, p, s)
        }
        _ => None,
    };
    let mut faults = vec![];
    if let Some(st) = &l.servo {
        let mut add = |name: String, r: &ServoReading| {
            if r.present == 1 && (r.stale == 1 || r.error_bits != 0 || r.faults != 0) {
                faults.push(Fault {
                    servo: name,
                    stale: r.stale == 1,
                    error_bits: r.error_bits,
                    faults: r.faults,
                    age_ms: r.age_ns as f64 / 1e6,
                });
            }
        };
        for i in 0..n {
            add(format!("yaw {}", i + 1), &st.yaw[i]);
            if i + 1 < n {
                add(format!("pitch {}", i + 1), &st.pitch[i]);
            }
            add(format!("wheel {}", i + 1), &st.wheel[i]);
        }
    }
    State {
        source: source.into(),
        ended: l.ended,
        tick: plan.map(|p| p.header.tick).unwrap_or(0),
        time_s: plan.map(|p| p.header.tick as f64 * p.dt_s).unwrap_or(0.0),
        head_s_m: plan.map(|p| p.head_s_m).unwrap_or(0.0),
        head_m: l
            .truth
            .map(|t| t.head_m)
            .or_else(|| target.as_ref().map(|t| t.head_m)),
        modes: plan
            .map(|p| {
                p.mode[..p.modules as usize]
                    .iter()
                    .map(|m| mode_name(*m))
                    .collect()
            })
            .unwrap_or_default(),
        hold: plan.map(|p| p.hold).unwrap_or(0),
        safe_state: l.servo.is_some_and(|s| s.safe_state == 1),
        omega_add_rad_s: plan.map(|p| p.omega_add_rad_s).unwrap_or(0.0),
        omega_add_integral_rad: l.omega_integral_rad,
        target,
        present,
        faults,
    }
}

/// The route the page draws: the target curve and the pipe's centre line, sampled.
#[derive(Serialize)]
struct RouteJson {
    scenario: String,
    bore_radius_m: f64,
    curve_m: Vec<[f64; 3]>,
    centre_m: Vec<[f64; 3]>,
}

fn route_json(s: &LoadedScenario) -> RouteJson {
    let sample = |c: &pipesnake_control::curve::Curve, end: f64| {
        let k = (end / 0.01).ceil().max(1.0) as usize;
        (0..=k)
            .map(|i| c.pose_at(end * i as f64 / k as f64).position_m.into())
            .collect()
    };
    RouteJson {
        scenario: s.scenario.name.clone(),
        bore_radius_m: s.designed.bore.radius_m,
        curve_m: sample(&s.designed.curve, s.designed.end_s_m),
        centre_m: sample(&s.designed.centre_curve, s.designed.centre_curve.length_m()),
    }
}

fn follow_live(config: StackConfig, latest: Arc<Mutex<Latest>>) -> Result<()> {
    let ipc = Ipc::of(&config, "view")?;
    let mut plans = ipc.subscriber::<Plan>(64)?;
    let mut targets = ipc.subscriber::<JointTargets>(64)?;
    let mut servos = ipc.subscriber::<ServoState>(64)?;
    let mut truths = ipc.subscriber::<GroundTruth>(64)?;
    while !signals::terminating() {
        std::thread::sleep(Duration::from_millis(20));
        let mut l = latest
            .lock()
            .map_err(|_| Error::failed("view state poisoned"))?;
        // A message out of range (another build on the same prefix) is not shown.
        plans.drain(|p| {
            if p.check().is_ok() {
                l.take_plan(p)
            }
        })?;
        targets.drain(|t| l.targets = t.check().is_ok().then_some(*t).or(l.targets))?;
        servos.drain(|s| l.servo = s.check().is_ok().then_some(*s).or(l.servo))?;
        truths.drain(|t| l.truth = t.check().is_ok().then_some(*t).or(l.truth))?;
    }
    Ok(())
}

fn follow_log(records: Vec<Record>, speed: f64, latest: Arc<Mutex<Latest>>) -> Result<()> {
    let first = records.iter().find_map(|r| match r {
        Record::Message { log_ns, .. } => Some(*log_ns),
        _ => None,
    });
    let Some(first) = first else {
        return Err(Error::failed(format!("the log has no messages")));
    };
    let start = Instant::now();
    for r in &records {
        if signals::terminating() {
            return Ok(());
        }
        let Record::Message { topic, log_ns, msg } = r else {
            continue;
        };
        let due = Duration::from_secs_f64((log_ns - first) as f64 / 1e9 / speed);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        let mut l = latest
            .lock()
            .map_err(|_| Error::failed("view state poisoned"))?;
        let value = msg.get();
        match topic.as_str() {
            "plan" => {
                if let Ok(p) = serde_json::from_str::<Plan>(value) {
                    l.take_plan(&p)
                }
            }
            "joint_targets" => l.targets = serde_json::from_str(value).ok().or(l.targets),
            "servo_state" => l.servo = serde_json::from_str(value).ok().or(l.servo),
            "ground_truth" => l.truth = serde_json::from_str(value).ok().or(l.truth),
            _ => {}
        }
    }
    latest
        .lock()
        .map_err(|_| Error::failed("view state poisoned"))?
        .ended = true;
    Ok(())
}

const PAGE: &str = include_str!("view.html");

fn respond(mut stream: TcpStream, status: &str, kind: &str, body: &[u8]) -> std::io::Result<()> {
    write!(
        stream,
        "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
        body.len()
    )?;
    stream.write_all(body)
}

/// Serves the view on 127.0.0.1:`port` (0: any free port) until SIGINT/SIGTERM; `ready` gets
/// the address once listening.
pub fn serve(source: &Source, port: u16, ready: impl FnOnce(&str)) -> Result<()> {
    let (scenario, label, records) = match source {
        Source::Live(config) => {
            let cfg = StackConfig::load(config).map_err(|e| Error::config(e))?;
            let Some(path) = cfg.scenario.clone() else {
                return Err(Error::config(format!(
                    "{}: field `scenario`: the view needs the route the stack follows",
                    config.display()
                )));
            };
            let s = Scenario::load(&path, &cfg.robot).map_err(|e| Error::config(e))?;
            (s, format!("live: stack {}", cfg.prefix), Err(cfg))
        }
        Source::Log { path, speed } => {
            if !(speed.is_finite() && *speed > 0.0) {
                return Err(Error::config(format!(
                    "--speed {speed}: expected a positive factor"
                )));
            }
            let (records, torn) =
                read(path).map_err(|e| Error::config(format!("{}: {e}", path.display())))?;
            if let Some(t) = torn {
                eprintln!("warning: {t}");
            }
            let Some(Record::Meta {
                config, scenario, ..
            }) = records.iter().find(|r| matches!(r, Record::Meta { .. }))
            else {
                return Err(Error::config(format!(
                    "{}: no run metadata (config and scenario) in the log",
                    path.display()
                )));
            };
            let origin = path.join("stack.toml");
            let cfg = StackConfig::parse(config, &origin, Path::new(".")).map_err(|e| {
                Error::config(format!("{}: the logged config: {e}", path.display()))
            })?;
            let s = Scenario::parse(scenario, &path.join("scenario.toml"), &cfg.robot).map_err(
                |e| Error::config(format!("{}: the logged scenario: {e}", path.display())),
            )?;
            // Every message the page will show, checked before it is served: a bad one is named
            // here (topic, tick, field), not met by the page's thread.
            let bad = |e: String| Error::config(format!("{}: {e}", path.display()));
            decode::<Plan>(&records, "plan").map_err(bad)?;
            decode::<JointTargets>(&records, "joint_targets").map_err(bad)?;
            decode::<ServoState>(&records, "servo_state").map_err(bad)?;
            decode::<GroundTruth>(&records, "ground_truth").map_err(bad)?;
            (s, format!("log: {}", path.display()), Ok((records, *speed)))
        }
    };
    let listener = TcpListener::bind(("127.0.0.1", port))
        .map_err(|e| Error::failed(format!("binding 127.0.0.1:{port}: {e}")))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| Error::failed(format!("binding 127.0.0.1:{port}: {e}")))?;
    let latest = Arc::new(Mutex::new(Latest::default()));
    let feeder = {
        let latest = latest.clone();
        std::thread::spawn(move || match records {
            Err(cfg) => follow_live(cfg, latest),
            Ok((records, speed)) => follow_log(records, speed, latest),
        })
    };
    let route = serde_json::to_vec(&route_json(&scenario))
        .map_err(|e| Error::failed(format!("encoding the route: {e}")))?;
    let addr = listener
        .local_addr()
        .map_err(|e| Error::failed(format!("binding 127.0.0.1:{port}: {e}")))?;
    ready(&format!("http://{addr}/"));
    let shared = Arc::new(Shared {
        latest,
        scenario,
        label,
        route,
        active: std::sync::atomic::AtomicUsize::new(0),
    });
    let mut feeder = Some(feeder);
    while !signals::terminating() {
        if feeder.as_ref().is_some_and(|f| f.is_finished()) {
            match feeder.take().map(|f| f.join()) {
                Some(Ok(Err(e))) => return Err(e),
                Some(Err(_)) => return Err(Error::failed(format!("the view's feeder panicked"))),
                // A log played to its end: keep serving its last state.
                _ => {}
            }
        }
        serve_one(&listener, &shared)?;
    }
    Ok(())
}

/// Connections served at once; one more is answered 503 and closed.
pub const MAX_CONNECTIONS: usize = 16;
/// Longest request line read, bytes (`GET /state HTTP/1.1` is 20): a longer one is refused.
pub const MAX_REQUEST_LINE: u64 = 4096;
/// A connection that sends no request line within this is closed.
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(2);

/// What every connection's thread reads.
struct Shared {
    latest: Arc<Mutex<Latest>>,
    scenario: LoadedScenario,
    label: String,
    route: Vec<u8>,
    active: std::sync::atomic::AtomicUsize,
}

/// Accepts one connection, if one is waiting, and answers it on a thread of its own: an idle
/// or slow client holds only its own thread (for at most [`IDLE_TIMEOUT`]), never `/state`.
fn serve_one(listener: &TcpListener, shared: &Arc<Shared>) -> Result<()> {
    use std::sync::atomic::Ordering;
    let stream = match listener.accept() {
        Ok((s, _)) => s,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
            std::thread::sleep(Duration::from_millis(10));
            return Ok(());
        }
        Err(e) => {
            // A connection that failed before it was accepted is that client's problem.
            tracing::debug!("view: accept: {e}");
            return Ok(());
        }
    };
    if stream.set_nonblocking(false).is_err()
        || stream.set_read_timeout(Some(IDLE_TIMEOUT)).is_err()
        || stream.set_write_timeout(Some(IDLE_TIMEOUT)).is_err()
    {
        return Ok(());
    }
    if shared.active.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
        shared.active.fetch_sub(1, Ordering::SeqCst);
        let _ = respond(
            stream,
            "503 Service Unavailable",
            "text/plain",
            b"too many connections",
        );
        return Ok(());
    }
    let shared = shared.clone();
    std::thread::spawn(move || {
        answer(stream, &shared);
        shared.active.fetch_sub(1, Ordering::SeqCst);
    });
    Ok(())
}

/// Reads one request line (at most [`MAX_REQUEST_LINE`] bytes) and answers it.
fn answer(stream: TcpStream, shared: &Shared) {
    use std::io::Read;
    let mut line = String::new();
    let mut reader = BufReader::new((&stream).take(MAX_REQUEST_LINE));
    if reader.read_line(&mut line).is_err() {
        return;
    }
    if !line.ends_with('\n') {
        let _ = respond(
            stream,
            "414 URI Too Long",
            "text/plain",
            b"request line too long or incomplete",
        );
        return;
    }
    let _ = match line.split_whitespace().nth(1).unwrap_or("/") {
        "/" | "/index.html" => respond(
            stream,
            "200 OK",
            "text/html; charset=utf-8",
            PAGE.as_bytes(),
        ),
        "/route" => respond(stream, "200 OK", "application/json", &shared.route),
        "/state" => {
            let body = match shared.latest.lock() {
                Ok(l) => serde_json::to_vec(&state(&l, &shared.scenario, &shared.label)),
                Err(_) => return,
            };
            match body {
                Ok(b) => respond(stream, "200 OK", "application/json", &b),
                Err(e) => respond(
                    stream,
                    "500 Internal Server Error",
                    "text/plain",
                    e.to_string().as_bytes(),
                ),
            }
        }
        _ => respond(stream, "404 Not Found", "text/plain", b"not found"),
    };
}

/// For `main`: the source from the flags.
pub fn source(config: Option<&Path>, log: Option<&Path>, speed: f64) -> Result<Source> {
    match (config, log) {
        (Some(c), None) => Ok(Source::Live(c.to_path_buf())),
        (None, Some(l)) => Ok(Source::Log {
            path: l.to_path_buf(),
            speed,
        }),
        _ => {
            return Err(Error::config(format!(
            "give either --config STACK.toml (follow the live stack) or --log LOG (replay a run)"
        )))
        }
    }
}
