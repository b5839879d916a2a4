//! `pipesnake view`: the operator's interface system (Section 6 of the paper) as a page served on
//! loopback only. It follows the live stack (its topics, by the config's prefix) or a recorded
//! log (paced by the log's own clock) and shows, in side (x–z) and top (x–y) views, the pipe, the
//! target curve, the target posture (forward kinematics of the joint targets) and the present
//! posture (forward kinematics of the servos' reported angles), both placed on the curve by the
//! paper's fit; each module's mode; the head's position; ω_add and its time integral; and the
//! servos in fault, by name. The page polls `/state` (JSON) ten times a second.
//!
//! With a live route (issue 15) the page also shows the planner's route status (the fittings
//! it knows, where the known route ends, its verdict on the last choice and why) and, following
//! the live stack, one button per pre-designed fitting of `[input] route_menu`: a press
//! (`POST /choose?item=K`) publishes the route choice for the fitting after those the route
//! knows, sent again until the route status knows it, as the gamepad's menu does. The curve
//! drawn is the planner's newest (`GET /curve`, fetched again when its version changes).

use pipesnake_control::curve::Curve;
use pipesnake_control::fk::place_on_curve;
use pipesnake_control::route::Fitting;
use pipesnake_control::scheduler::Mode;
use pipesnake_input::route::Pending;
use pipesnake_log::{decode, read, Record};
use pipesnake_runtime::Error;
use pipesnake_runtime::{signals, Ipc};
use pipesnake_types::codes::{HoldReason, RouteVerdict};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{
    Checked, GroundTruth, JointTargets, Plan, RouteChoice, RouteStatus, ServoReading, ServoState,
    TargetCurve,
};
use pipesnake_types::scenario::{LoadedScenario, Scenario};
use serde::Serialize;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender};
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
    /// The planner's newest curve (version, curve, end of its route), once one is received.
    curve: Option<(u32, Curve, f64)>,
    route: Option<RouteStatus>,
    /// The fitting a button's choice is waiting for the route to know.
    waiting: Option<u32>,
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

    fn take_curve(&mut self, c: &TargetCurve) {
        if self.curve.as_ref().is_some_and(|(v, ..)| *v == c.version) {
            return;
        }
        // A curve that does not decode is not drawn; the last good one stays.
        if let Ok((curve, _)) = c.to_control() {
            self.curve = Some((c.version, curve, c.end_s_m));
        }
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
    hold_name: &'static str,
    safe_state: bool,
    omega_add_rad_s: f64,
    omega_add_integral_rad: f64,
    target: Option<Posture>,
    present: Option<Posture>,
    faults: Vec<Fault>,
    /// The drawn curve's version (0: the scenario's own, before the planner's arrives).
    curve_version: u32,
    route: Option<RouteJsonStatus>,
    /// The buttons choose (following the live stack, once the route is live).
    can_choose: bool,
}

/// The planner's route status, for the page.
#[derive(Serialize)]
struct RouteJsonStatus {
    live: bool,
    known_fittings: u32,
    known_end_s_m: f64,
    verdict: &'static str,
    reason: String,
    /// The fitting a button's choice waits for the route to know.
    waiting_for: Option<u32>,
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

fn posture(
    yaw: &[f64],
    pitch: &[f64],
    plan: &Plan,
    l: &Latest,
    s: &LoadedScenario,
) -> Option<Posture> {
    let plan = plan.to_control().ok()?;
    let curve = l.curve.as_ref().map_or(&s.designed.curve, |(_, c, _)| c);
    let body = place_on_curve(yaw, pitch, &plan, curve, 0.0, &s.robot);
    Some(Posture {
        head_m: body.head_m.into(),
        axles_m: body.axle_m[..body.units]
            .iter()
            .map(|a| (*a).into())
            .collect(),
    })
}

fn state(l: &Latest, s: &LoadedScenario, source: &str, buttons: bool) -> State {
    let n = s.robot.units();
    let plan = l.plan.as_ref();
    let target = match (plan, &l.targets) {
        (Some(p), Some(t)) if t.units as usize == n => {
            posture(&t.yaw_rad[..n], &t.pitch_rad[..n - 1], p, l, s)
        }
        _ => None,
    };
    let present = match (plan, &l.servo) {
        (Some(p), Some(st)) if st.units as usize == n => {
            let yaw: Vec<f64> = st.yaw[..n].iter().map(|r| r.position_rad).collect();
            let pitch: Vec<f64> = st.pitch[..n - 1].iter().map(|r| r.position_rad).collect();
            posture(&yaw, &pitch, p, l, s)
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
        hold_name: HoldReason::try_from(plan.map(|p| p.hold).unwrap_or(0))
            .map_or("?", |h| h.name()),
        safe_state: l.servo.is_some_and(|s| s.safe_state == 1),
        omega_add_rad_s: plan.map(|p| p.omega_add_rad_s).unwrap_or(0.0),
        omega_add_integral_rad: l.omega_integral_rad,
        target,
        present,
        faults,
        curve_version: l.curve.as_ref().map_or(0, |(v, ..)| *v),
        route: l.route.map(|r| RouteJsonStatus {
            live: r.live == 1,
            known_fittings: r.known_fittings,
            known_end_s_m: r.known_end_s_m,
            verdict: RouteVerdict::try_from(r.verdict).map_or("?", |v| v.name()),
            reason: r.reason(),
            waiting_for: l.waiting,
        }),
        can_choose: buttons && l.route.is_some_and(|r| r.live == 1) && !l.ended,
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

/// `c` from 0 to `end_s_m`, every centimetre or so, m.
fn sample(c: &Curve, end_s_m: f64) -> Vec<[f64; 3]> {
    let k = (end_s_m / 0.01).ceil().max(1.0) as usize;
    (0..=k)
        .map(|i| c.pose_at(end_s_m * i as f64 / k as f64).position_m.into())
        .collect()
}

fn route_json(s: &LoadedScenario) -> RouteJson {
    RouteJson {
        scenario: s.scenario.name.clone(),
        bore_radius_m: s.designed.bore.radius_m,
        curve_m: sample(&s.designed.curve, s.designed.end_s_m),
        centre_m: sample(&s.designed.centre_curve, s.designed.centre_curve.length_m()),
    }
}

/// What `/curve` returns: the drawn target curve, sampled.
#[derive(Serialize)]
struct CurveJson {
    version: u32,
    curve_m: Vec<[f64; 3]>,
}

fn curve_json(l: &Latest, s: &LoadedScenario) -> CurveJson {
    match &l.curve {
        Some((version, c, end)) => CurveJson {
            version: *version,
            curve_m: sample(c, *end),
        },
        None => CurveJson {
            version: 0,
            curve_m: sample(&s.designed.curve, s.designed.end_s_m),
        },
    }
}

fn follow_live(
    config: StackConfig,
    latest: Arc<Mutex<Latest>>,
    presses: Receiver<usize>,
) -> Result<()> {
    let ipc = Ipc::of(&config, "view")?;
    let mut plans = ipc.subscriber::<Plan>(64)?;
    let mut targets = ipc.subscriber::<JointTargets>(64)?;
    let mut servos = ipc.subscriber::<ServoState>(64)?;
    let mut truths = ipc.subscriber::<GroundTruth>(64)?;
    let mut curves = ipc.subscriber::<TargetCurve>(4)?;
    let mut statuses = ipc.subscriber::<RouteStatus>(4)?;
    let mut choices = ipc.publisher::<RouteChoice>()?;
    let menu = config.input.route_menu.clone();
    let mut pending = Pending::default();
    let started = Instant::now();
    while !signals::terminating() {
        std::thread::sleep(Duration::from_millis(20));
        let mut l = latest
            .lock()
            .map_err(|_| Error::failed("view state poisoned"))?;
        curves.drain(|c| {
            if c.check().is_ok() {
                l.take_curve(c)
            }
        })?;
        statuses.drain(|r| l.route = r.check().is_ok().then_some(*r).or(l.route))?;
        if let Some(status) = l.route {
            // A press names a menu item; the choice is for the fitting after those known.
            while let Ok(item) = presses.try_recv() {
                let c = RouteChoice::of(status.known_fittings, &menu[item]);
                tracing::info!(fitting = c.index, choice = ?menu[item], "route choice from the view");
                pending.confirm(c);
            }
            if let Some(c) = pending.due(&status, started.elapsed().as_secs_f64()) {
                choices.send(&c)?;
            }
            l.waiting = pending.waiting();
        }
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
            "curve" => {
                if let Ok(c) = serde_json::from_str::<TargetCurve>(value) {
                    l.take_curve(&c)
                }
            }
            "route_status" => l.route = serde_json::from_str(value).ok().or(l.route),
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
            decode::<TargetCurve>(&records, "curve").map_err(bad)?;
            decode::<RouteStatus>(&records, "route_status").map_err(bad)?;
            (s, format!("log: {}", path.display()), Ok((records, *speed)))
        }
    };
    let listener = TcpListener::bind(("127.0.0.1", port))
        .map_err(|e| Error::failed(format!("binding 127.0.0.1:{port}: {e}")))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| Error::failed(format!("binding 127.0.0.1:{port}: {e}")))?;
    let latest = Arc::new(Mutex::new(Latest::default()));
    // Following the live stack, the buttons choose from the config's menu; a log has none.
    let (press, pressed) = std::sync::mpsc::channel();
    let (menu, press) = match &records {
        Err(cfg) => (cfg.input.route_menu.clone(), Some(Mutex::new(press))),
        Ok(_) => (vec![], None),
    };
    let feeder = {
        let latest = latest.clone();
        std::thread::spawn(move || match records {
            Err(cfg) => follow_live(cfg, latest, pressed),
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
        menu,
        press,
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
    /// `[input] route_menu`, following the live stack (empty for a log).
    menu: Vec<Fitting>,
    /// A button's press, to the feeder that publishes the choice (none for a log).
    press: Option<Mutex<Sender<usize>>>,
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
    // The headers are read (and ignored) so that closing does not reset the connection.
    let mut header = String::new();
    while reader.read_line(&mut header).is_ok_and(|n| n > 0) && header.trim_end() != "" {
        header.clear();
    }
    let mut words = line.split_whitespace();
    let (method, target) = (words.next().unwrap_or("GET"), words.next().unwrap_or("/"));
    let json = |stream, body: serde_json::Result<Vec<u8>>| match body {
        Ok(b) => respond(stream, "200 OK", "application/json", &b),
        Err(e) => respond(
            stream,
            "500 Internal Server Error",
            "text/plain",
            e.to_string().as_bytes(),
        ),
    };
    let _ = match (method, target.split_once('?').map_or(target, |(p, _)| p)) {
        ("GET", "/" | "/index.html") => respond(
            stream,
            "200 OK",
            "text/html; charset=utf-8",
            PAGE.as_bytes(),
        ),
        ("GET", "/route") => respond(stream, "200 OK", "application/json", &shared.route),
        ("GET", "/menu") => json(stream, serde_json::to_vec(&shared.menu)),
        ("GET", "/state") => {
            let body = match shared.latest.lock() {
                Ok(l) => serde_json::to_vec(&state(
                    &l,
                    &shared.scenario,
                    &shared.label,
                    shared.press.is_some(),
                )),
                Err(_) => return,
            };
            json(stream, body)
        }
        ("GET", "/curve") => {
            let body = match shared.latest.lock() {
                Ok(l) => serde_json::to_vec(&curve_json(&l, &shared.scenario)),
                Err(_) => return,
            };
            json(stream, body)
        }
        ("POST", "/choose") => {
            let (status, text) = choose(shared, target);
            respond(stream, status, "text/plain", text.as_bytes())
        }
        (_, "/choose") => respond(
            stream,
            "405 Method Not Allowed",
            "text/plain",
            b"POST /choose?item=K",
        ),
        _ => respond(stream, "404 Not Found", "text/plain", b"not found"),
    };
}

/// `POST /choose?item=K`: menu item K chosen for the fitting after those the route knows.
fn choose(shared: &Shared, target: &str) -> (&'static str, String) {
    let Some(press) = &shared.press else {
        return (
            "409 Conflict",
            "replaying a log: there is no stack to choose for".into(),
        );
    };
    let item = target
        .split_once('?')
        .and_then(|(_, q)| q.split('&').find_map(|kv| kv.strip_prefix("item=")));
    let n = shared.menu.len();
    let Some(k) = item
        .and_then(|k| k.parse::<usize>().ok())
        .filter(|k| *k < n)
    else {
        return (
            "400 Bad Request",
            format!(
                "{target}: expected ?item=K with K a menu item, 0 to {}",
                n.saturating_sub(1)
            ),
        );
    };
    let live = shared
        .latest
        .lock()
        .is_ok_and(|l| l.route.is_some_and(|r| r.live == 1));
    if !live {
        return (
            "409 Conflict",
            "the stack's route is not live (no route status, or the scenario gives the whole route)"
                .into(),
        );
    }
    match press.lock().map(|p| p.send(k)) {
        Ok(Ok(())) => (
            "202 Accepted",
            format!("sent item {k}: {:?}", shared.menu[k]),
        ),
        _ => (
            "503 Service Unavailable",
            "the view no longer follows the stack".into(),
        ),
    }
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
