//! `pipesnake run`: the stack on the simulator through a scenario, end to end. It writes the
//! run's own config (a unique prefix, the scripted operator, the log directory) next to the log,
//! launches the processes through the supervisor from the shipped unit files, follows the plan
//! and the ground truth, and ends when the head has reached the route's end with every fitting
//! passed — or with the reason it did not.

use crate::failure::Failure;
use anyhow::anyhow;
use pipesnake_control::scheduler::Mode;
use pipesnake_runtime::{signals, Ipc};
use pipesnake_supervisor::{load_units, sibling_bin_dir, Event, Supervisor};
use pipesnake_types::codes::HoldReason;
use pipesnake_types::codes::ProcessKind;
use pipesnake_types::config::{InputSource, PlantModel, StackConfig};
use pipesnake_types::messages::{GroundTruth, Health, Plan, ServoState};
use pipesnake_types::scenario::Scenario;
use serde::Serialize;
use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long `run` records the hold on a servo that shut itself down before it ends the run, s
/// of robot time.
const SHUTDOWN_RECORD_S: f64 = 1.0;

/// Which process talks to the servos.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Driver {
    /// The kinematic simulator.
    Sim,
    /// The physics plant (MuJoCo): the simulator process with `[simulator] model = "physics"`.
    Physics,
    /// The Dynamixel servo-driver on a serial port.
    Serial,
}

/// What `run` needs.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Where the log and the run's config go.
    pub log_dir: Option<PathBuf>,
    /// A base stack config (defaults otherwise).
    pub config: Option<PathBuf>,
    /// Simulated seconds per wall second.
    pub time_scale: Option<f64>,
    /// Unit files to use instead of the shipped ones.
    pub units: Option<PathBuf>,
    /// Simulator or servo-driver.
    pub driver: Driver,
    /// Print progress lines.
    pub progress: bool,
    /// Serial port for `--driver serial`.
    pub port: Option<PathBuf>,
    /// Baud rate for `--driver serial`.
    pub baud: Option<u32>,
    /// Dynamixel protocol for `--driver serial`.
    pub protocol: Option<u8>,
    /// Serve the run live to Foxglove at this address.
    pub foxglove: Option<std::net::SocketAddr>,
    /// Run the operator's side as a station of its own (its own prefix: input and the station's
    /// link), driving the robot's side over the link.
    pub station: Option<StationOptions>,
}

/// Where the two sides of a `--station` run meet.
#[derive(Debug, Clone, Copy, Default)]
pub struct StationOptions {
    /// Where the robot's link listens (default: a free port on 127.0.0.1).
    pub listen: Option<std::net::SocketAddr>,
    /// Where the station's link connects (default: `listen`; a proxy's address in a test).
    pub connect: Option<std::net::SocketAddr>,
}

/// The station's side of a `--station` run: its config and where it was written.
#[derive(Debug, Clone)]
pub struct StationSide {
    /// The station's stack config (its own prefix, role station).
    pub config: StackConfig,
    /// Its file.
    pub config_path: PathBuf,
}

/// Makes `config` the robot's side of a `--station` run and writes the station's config
/// (`station.toml` in the log directory, the key files beside it), the robot listening on
/// loopback.
fn split_for_station(
    config: &mut StackConfig,
    log_dir: &std::path::Path,
    so: &StationOptions,
) -> Result<StationSide, Failure> {
    let listen = match so.listen {
        Some(a) => a,
        None => std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map_err(|e| Failure::Failed(anyhow!("a free port for the link: {e}")))?,
    };
    let station = pipesnake_runtime::station::split_for_station(
        config,
        log_dir,
        listen,
        so.connect.unwrap_or(listen),
    )?;
    let config_path = log_dir.join("station.toml");
    let text = toml::to_string(&station)
        .map_err(|e| Failure::Failed(anyhow!("serialising the station's config: {e}")))?;
    std::fs::write(&config_path, text)
        .map_err(|e| Failure::input(format!("{}: {e}", config_path.display())))?;
    Ok(StationSide {
        config: station,
        config_path,
    })
}

/// How a run went (also written as `summary.json` in the log directory).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// True when the head reached the route's end with every fitting passed.
    pub finished: bool,
    /// Why not, when it did not.
    pub reason: Option<String>,
    /// Simulated duration, s.
    pub sim_duration_s: f64,
    /// Wall-clock duration, s.
    pub wall_duration_s: f64,
    /// Mode transitions.
    pub transitions: u32,
    /// Regions (fittings) passed / on the route.
    pub regions_passed: u32,
    /// Regions on the route.
    pub regions_total: u32,
    /// Worst tracking error of normal-mode joints, m.
    pub worst_tracking_m: f64,
    /// Worst wheel penetration into the wall, m.
    pub worst_penetration_m: f64,
    /// Worst |slip| of a driven wheel, m/s.
    pub worst_slip_m_s: f64,
    /// Ticks in which the servos held the safe state.
    pub safe_state_ticks: u64,
    /// Ticks the planner held because the robot was blind (servo state late, most servos
    /// stale) or a servo had shut itself down: any fails the run.
    pub fault_hold_ticks: u64,
    /// Ticks the planner held the robot still, by reason (`HoldReason` names; the faults among
    /// them are `fault_hold_ticks` too): where a run's simulated time went besides the route.
    pub held_ticks: std::collections::BTreeMap<&'static str, u64>,
    /// Faults each process counted (its newest `Health`), by process name.
    pub faults: HashMap<String, u64>,
    /// Process restarts by unit.
    pub restarts: HashMap<String, u32>,
    /// The log file.
    pub log: PathBuf,
    /// The run's stack config.
    pub config: PathBuf,
    /// The fit kinematics computed joint angles by (`[kinematics] fit`).
    pub fit: &'static str,
    /// The plant (`kinematic`, `physics`), or `none` on hardware.
    pub plant: String,
    /// How far the robot's head was behind the plan's at the end, m (the plant's ground
    /// truth against the plan of the same tick; negative: ahead).
    pub final_head_lag_m: f64,
    /// The worst of that over the run, either way (its magnitude), m.
    pub worst_head_lag_m: f64,
    /// Ticks in which some joint's torque was at its limit (physics).
    pub saturated_ticks: u64,
    /// The wall's largest normal force on one axle's wheels, N (physics).
    pub worst_contact_force_n: f64,
    /// Simulated seconds per wall second of the run.
    pub real_time_factor: f64,
    /// Ticks of wall time the plant did not step in (it fell behind the stack's clock, or was
    /// down): robot time never simulated. A physics run that lost more than `[simulator]
    /// max_lost_fraction` of its ticks has failed.
    pub plant_lost_ticks: u64,
    /// The ticks of wall time the plant should have stepped in, from its first that applied
    /// joint targets.
    pub plant_ticks: u64,
}

/// Each module's mode as a letter: A anti-slip, e extending, N normal, c contracting.
pub(crate) fn modes_string(p: &Plan) -> String {
    p.mode[..p.modules as usize]
        .iter()
        .map(|m| match Mode::from_u8(*m) {
            Some(Mode::AntiSlip) => 'A',
            Some(Mode::Extending) => 'e',
            Some(Mode::Normal) => 'N',
            Some(Mode::Contracting) => 'c',
            None => '?',
        })
        .collect()
}

/// Prepares the run's config; errors here are the user's inputs (exit 2).
pub fn prepare(
    opts: &RunOptions,
) -> Result<
    (
        StackConfig,
        PathBuf,
        PathBuf,
        pipesnake_types::scenario::LoadedScenario,
        Option<StationSide>,
    ),
    Failure,
> {
    let mut config = match &opts.config {
        Some(p) => StackConfig::load(p).map_err(|e| Failure::input(e.to_string()))?,
        None => StackConfig::default(),
    };
    let scenario_path = std::fs::canonicalize(&opts.scenario).map_err(|e| {
        Failure::input(format!(
            "{}: cannot read the scenario: {e}",
            opts.scenario.display()
        ))
    })?;
    let loaded =
        Scenario::load(&scenario_path, &config.robot).map_err(|e| Failure::input(e.to_string()))?;
    if opts.driver == Driver::Serial {
        let Some(port) = &opts.port else {
            return Err(Failure::input("--driver serial needs --port PATH (a serial device or `pipesnake dxl emulate`'s link)"));
        };
        config.driver.port = port.clone();
        if let Some(b) = opts.baud {
            config.driver.baud = b;
        }
        if let Some(p) = opts.protocol {
            config.driver.protocol = p;
        }
        config
            .validate()
            .map_err(|e| Failure::input(format!("--driver options: {e}")))?;
    }
    if opts.driver == Driver::Physics {
        config.simulator.model = PlantModel::Physics;
    }
    if opts.driver == Driver::Sim {
        refuse_link_wise_on_the_kinematic_plant(&config).map_err(Failure::input)?;
    }
    if config.simulator.model == PlantModel::Physics && opts.driver != Driver::Serial {
        if let Some(why) = pipesnake_physics::model::rim_mismatch(&loaded.robot, &config.physics) {
            return Err(Failure::input(why));
        }
    }
    if let Some(ts) = opts.time_scale {
        if !(ts.is_finite() && ts > 0.0 && ts <= 50.0) {
            return Err(Failure::input(format!(
                "--time-scale {ts}: expected a factor in (0, 50]"
            )));
        }
        config.time_scale = ts;
    }
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let log_dir = opts
        .log_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("logs").join(format!("{}-{stamp}", loaded.scenario.name)));
    std::fs::create_dir_all(&log_dir).map_err(|e| {
        Failure::input(format!(
            "{}: cannot create the log directory: {e}",
            log_dir.display()
        ))
    })?;
    let log_dir = std::fs::canonicalize(&log_dir).map_err(|e| Failure::input(e.to_string()))?;
    config.prefix = format!("run{}x{}", std::process::id(), stamp % 100_000);
    config.scenario = Some(scenario_path);
    config.input.source = InputSource::Script;
    config.logger.dir = log_dir.clone();
    config.planner.state_file = Some(log_dir.join("planner.state"));
    let _ = std::fs::remove_file(log_dir.join("planner.state"));
    config.simulator.state_file = Some(log_dir.join("simulator.state"));
    let _ = std::fs::remove_file(log_dir.join("simulator.state"));
    let station = match &opts.station {
        Some(so) => Some(split_for_station(&mut config, &log_dir, so)?),
        None => None,
    };
    let config_path = log_dir.join("stack.toml");
    let text = toml::to_string(&config)
        .map_err(|e| Failure::Failed(anyhow!("serialising the run's config: {e}")))?;
    std::fs::write(&config_path, text)
        .map_err(|e| Failure::input(format!("{}: {e}", config_path.display())))?;
    Ok((config, config_path, log_dir, loaded, station))
}

/// Runs a scenario to its end.
pub fn run(opts: &RunOptions) -> Result<Summary, Failure> {
    let (config, config_path, log_dir, loaded, station) = prepare(opts)?;
    let bin_dir = sibling_bin_dir()?;
    let mut env: HashMap<String, String> = [(
        "PIPESNAKE_CONFIG".to_string(),
        config_path.display().to_string(),
    )]
    .into();
    let all_units = load_units(opts.units.as_deref())?;
    let mut units = crate::launch::stack_units(
        all_units.clone(),
        opts.driver,
        opts.foxglove,
        station.is_some(),
        &mut env,
    );
    // With a station of its own the operator's input runs there, not on the robot.
    let station_units = station
        .as_ref()
        .map(|_| crate::launch::station_units(&all_units));
    if station.is_some() {
        units.retain(|u| u.name != crate::launch::INPUT_UNIT);
    }
    let ipc = Ipc::of(&config, "run")?;
    let mut plans = ipc.subscriber::<Plan>(64)?;
    let mut truths = ipc.subscriber::<GroundTruth>(256)?;
    let mut health = ipc.subscriber::<Health>(256)?;
    let mut servos = ipc.subscriber::<ServoState>(16)?;
    let log = log_dir.join(format!("{}.mcap", config.prefix));
    let wall0 = Instant::now();
    if opts.progress {
        println!(
            "run {} (prefix {}), log {}",
            loaded.scenario.name,
            config.prefix,
            log.display()
        );
        if let Some(addr) = opts.foxglove {
            println!("Foxglove: open a connection to ws://{addr} (read-only)");
        }
    }
    let mut sup = Supervisor::start(&units, env, Some(&bin_dir), &log_dir.join("run"))?;
    let mut station_sup = match (&station, &station_units) {
        (Some(st), Some(su)) => {
            if opts.progress {
                println!(
                    "  station (prefix {}) drives the robot over the link: {} -> {}",
                    st.config.prefix,
                    st.config.link.connect.join(", "),
                    config.link.listen.join(", ")
                );
            }
            let env: HashMap<String, String> = [(
                "PIPESNAKE_CONFIG".to_string(),
                st.config_path.display().to_string(),
            )]
            .into();
            Some(Supervisor::start(
                su,
                env,
                Some(&bin_dir),
                &log_dir.join("station"),
            )?)
        }
        _ => None,
    };
    let mut last = None::<Plan>;
    let mut s = Summary {
        scenario: loaded.scenario.name.clone(),
        finished: false,
        reason: None,
        sim_duration_s: 0.0,
        wall_duration_s: 0.0,
        transitions: 0,
        regions_passed: 0,
        regions_total: loaded.designed.regions.as_slice().len() as u32,
        worst_tracking_m: 0.0,
        worst_penetration_m: f64::NEG_INFINITY,
        worst_slip_m_s: 0.0,
        safe_state_ticks: 0,
        fault_hold_ticks: 0,
        held_ticks: Default::default(),
        faults: HashMap::new(),
        restarts: HashMap::new(),
        log: log.clone(),
        config: config_path.clone(),
        fit: config.kinematics.fit.name(),
        plant: match opts.driver {
            Driver::Serial => "none".into(),
            _ => match config.simulator.model {
                PlantModel::Kinematic => "kinematic".into(),
                PlantModel::Physics => "physics".into(),
            },
        },
        final_head_lag_m: 0.0,
        worst_head_lag_m: 0.0,
        saturated_ticks: 0,
        worst_contact_force_n: 0.0,
        real_time_factor: 0.0,
        plant_lost_ticks: 0,
        plant_ticks: 0,
    };
    let mut pace = pipesnake_servo::Pace::new(config.wall_period_ns());
    // The recent plans, to judge each ground truth against the plan of its own tick.
    let mut recent = pipesnake_servo::PlanRing::default();
    let wall_limit =
        Duration::from_secs_f64(loaded.scenario.time_limit_s / config.time_scale * 2.0 + 60.0);
    let mut last_progress = Instant::now();
    let mut start_tick = None;
    let mut fault_since: Option<(u64, HoldReason)> = None;
    let mut shutdown_since: Option<u64> = None;
    loop {
        if signals::terminating() {
            s.reason = Some("interrupted".into());
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
        let station_events = station_sup.as_mut().map(|s| s.poll()).unwrap_or_default();
        for ev in sup.poll().into_iter().chain(station_events) {
            match ev {
                Event::Failed { unit, reason } => {
                    s.reason = Some(format!("{unit} failed: {reason}"))
                }
                Event::Restarted { unit, pid } if opts.progress => {
                    println!("  {unit} restarted (pid {pid})")
                }
                Event::WatchdogTimeout(unit) if opts.progress => {
                    println!("  {unit} missed its watchdog")
                }
                _ => {}
            }
        }
        if s.reason.is_some() {
            break;
        }
        let mut first_fault = None;
        plans.drain(|p| {
            match HoldReason::try_from(p.hold) {
                Ok(HoldReason::None) => {}
                Ok(h) => *s.held_ticks.entry(h.name()).or_default() += 1,
                Err(_) => *s.held_ticks.entry("unknown").or_default() += 1,
            }
            if let Ok(h @ (HoldReason::ServosBlind | HoldReason::ServoShutdown)) =
                HoldReason::try_from(p.hold)
            {
                s.fault_hold_ticks += 1;
                first_fault.get_or_insert((p.header.tick, h));
                if h == HoldReason::ServoShutdown {
                    shutdown_since.get_or_insert(p.header.tick);
                }
            }
            recent.observe(p);
            last = Some(*p)
        })?;
        if let (Some((tick, h)), true) = (first_fault, fault_since.is_none()) {
            fault_since = Some((tick, h));
            if opts.progress {
                println!("  tick {tick}: the planner holds: {h}");
            }
        }
        // A servo that shut itself down stays off until it is rebooted: the run cannot go on.
        // It ends once the hold has been on record for a while (the log shows the safe state).
        if let (Some(p), Some(since)) = (&last, shutdown_since) {
            let held_s = p.header.tick.saturating_sub(since) as f64 * p.dt_s;
            if held_s >= SHUTDOWN_RECORD_S {
                let who = servos
                    .latest()?
                    .and_then(|st| st.shut_down())
                    .map_or("a servo".to_string(), |n| format!("servo {n}"));
                s.reason = Some(format!(
                    "{who} shut itself down at tick {since} (torque off: overload, heat or voltage; it needs a reboot)"
                ));
                break;
            }
        }
        health.drain(|h| {
            if let Ok(kind) = h.process() {
                // A restarted process counts from 0 again: keep the worst seen.
                let f = s.faults.entry(kind.to_string()).or_default();
                *f = (*f).max(h.faults);
            }
        })?;
        truths.drain(|t| {
            pace.truth(t.header.seq, t.header.tick, t.header.stamp_ns);
            s.worst_tracking_m = s.worst_tracking_m.max(t.tracking_error_m);
            for a in 0..t.units as usize {
                s.worst_penetration_m = s.worst_penetration_m.max(t.penetration_m[a]);
                s.worst_slip_m_s = s.worst_slip_m_s.max(t.slip_m_s[a].abs());
            }
            s.safe_state_ticks += t.safe_state as u64;
            s.saturated_ticks += (t.saturated_joints > 0) as u64;
            for f in &t.contact_force_n[..t.units as usize] {
                s.worst_contact_force_n = s.worst_contact_force_n.max(*f);
            }
            if let Some(p) = recent
                .of(t.header.tick)
                .filter(|p| p.header.tick == t.header.tick)
            {
                // The plan's head: s_h, and under the link-wise shift the slide along the
                // backbone too (its plans keep the starting s_h).
                s.final_head_lag_m = p.head_s_m + p.shift_m - t.head_s_m;
                s.worst_head_lag_m = s.worst_head_lag_m.max(s.final_head_lag_m.abs());
            }
        })?;
        if let Some(p) = &last {
            let t0 = *start_tick.get_or_insert(p.header.tick);
            s.sim_duration_s = (p.header.tick - t0.min(p.header.tick)) as f64 * p.dt_s;
            s.transitions = p.transitions;
            s.regions_passed = p.regions_passed;
            if opts.progress && last_progress.elapsed() > Duration::from_secs(2) {
                last_progress = Instant::now();
                println!(
                    "  t {:7.1} s  s_h {:6.3} m  modes {}  fittings {}/{}  transitions {}",
                    s.sim_duration_s,
                    p.head_s_m,
                    modes_string(p),
                    p.regions_passed,
                    p.regions_total,
                    p.transitions
                );
            }
            if p.finished == 1 {
                s.finished = true;
                break;
            }
            if s.sim_duration_s > loaded.scenario.time_limit_s {
                s.reason = Some(format!(
                    "time limit of {} s reached at s_h = {:.3} m with {}/{} fittings passed (modes {}, holding: {})",
                    loaded.scenario.time_limit_s,
                    p.head_s_m,
                    p.regions_passed,
                    p.regions_total,
                    modes_string(p),
                    HoldReason::try_from(p.hold).map_or("?", |h| h.name())
                ));
                break;
            }
        }
        if wall0.elapsed() > wall_limit {
            s.reason = Some(format!(
                "no progress: the stack ran {:?} of wall time without finishing",
                wall0.elapsed()
            ));
            break;
        }
    }
    if let Some((tick, h)) = fault_since {
        // Reaching the end does not make up for having been blind on the way.
        s.finished = false;
        also(
            &mut s.reason,
            format!(
                "the planner held {} ticks on servo faults, the first at tick {tick}: {h}",
                s.fault_hold_ticks
            ),
        );
    }
    let lag_bound = config.simulator.max_head_lag_m;
    if s.final_head_lag_m > lag_bound {
        s.finished = false;
        also(&mut s.reason, format!(
            "the robot's head ended {:.3} m behind the plan's, more than [simulator] max_head_lag_m = {:.3} m: the plan reached the end, the robot did not (it slipped or stalled)",
            s.final_head_lag_m, lag_bound
        ));
    } else if -s.final_head_lag_m > lag_bound {
        // Ahead is no better: the body is not where the plan, and the curve, think it is.
        s.finished = false;
        also(&mut s.reason, format!(
            "the robot's head ended {:.3} m ahead of the plan's, more than [simulator] max_head_lag_m = {:.3} m: the body is not where the plan thinks it is",
            -s.final_head_lag_m, lag_bound
        ));
    }
    (s.plant_lost_ticks, s.plant_ticks) = (pace.lost_ticks(), pace.ticks());
    let lost = s.plant_lost_ticks as f64 / s.plant_ticks.max(1) as f64;
    if s.plant == "physics" && lost > config.simulator.max_lost_fraction {
        // Its motion is not the robot's: the verdicts above judged a plant that skipped time.
        s.finished = false;
        also(&mut s.reason, format!(
            "the physics plant did not step {} of its {} ticks ({:.1} %, more than [simulator] max_lost_fraction = {} %): it fell behind the stack's clock at --time-scale {} (or was down), so its motion is not the robot's",
            s.plant_lost_ticks, s.plant_ticks, lost * 100.0, config.simulator.max_lost_fraction * 100.0, config.time_scale
        ));
    }
    let bound = config.simulator.max_penetration_m;
    if s.worst_penetration_m > bound {
        s.finished = false;
        also(&mut s.reason, format!(
            "a wheel went {:.1} mm beyond the wall, more than [simulator] max_penetration_m = {:.1} mm",
            s.worst_penetration_m * 1e3,
            bound * 1e3
        ));
    }
    if let Some(&n) = s
        .faults
        .get(&ProcessKind::Planner.to_string())
        .filter(|n| **n > 0)
    {
        // Its faults: state that was not saved (a full disk), servo faults it held on.
        s.finished = false;
        also(&mut s.reason, format!(
            "the planner counted {n} faults (state not kept, or servo faults it held on): see its log"
        ));
    }
    if let Some(&n) = s
        .faults
        .get(&ProcessKind::Logger.to_string())
        .filter(|n| **n > 0)
    {
        s.finished = false;
        also(&mut s.reason, format!(
            "the logger could not write {n} messages (a full disk, or a failed write): the log has a hole; see its log"
        ));
    }
    // Let the logger catch the last messages, then stop everything.
    std::thread::sleep(Duration::from_millis(100));
    s.restarts = sup.restarts.clone();
    if let Some(mut st) = station_sup {
        for (unit, n) in &st.restarts {
            s.restarts.insert(format!("station/{unit}"), *n);
        }
        st.stop_all();
    }
    sup.stop_all();
    if let Some(&n) = s
        .restarts
        .get("pipesnake-logger.service")
        .filter(|n| **n > 0)
    {
        // What came while it was down is in no file: the run is not on record.
        s.finished = false;
        also(
            &mut s.reason,
            format!(
                "the logger restarted {n} time(s): what came between its files is not in the log"
            ),
        );
    }
    s.wall_duration_s = wall0.elapsed().as_secs_f64();
    if s.wall_duration_s > 0.0 {
        s.real_time_factor = s.sim_duration_s / s.wall_duration_s;
    }
    let at = log_dir.join("summary.json");
    let text = serde_json::to_string_pretty(&s).map_err(|e| anyhow!("the summary: {e}"))?;
    if let Err(e) = std::fs::write(&at, text) {
        // The verdict is printed either way; a run without its summary on disk is not on record.
        s.finished = false;
        also(&mut s.reason, format!("writing {}: {e}", at.display()));
    }
    Ok(s)
}

/// Adds a reason the run failed to those found before it (every cause is named, the first
/// first).
fn also(reason: &mut Option<String>, why: String) {
    match reason {
        Some(r) => {
            r.push_str("; ");
            r.push_str(&why);
        }
        None => *reason = Some(why),
    }
}

/// Prints the summary.
pub fn print_summary(s: &Summary) {
    println!("scenario        {}", s.scenario);
    println!("fit             {} (joint angles; [kinematics] fit)", s.fit);
    println!(
        "result          {}",
        if s.finished {
            "finished: the head reached the route's end with every fitting passed".to_string()
        } else {
            format!("NOT finished: {}", s.reason.clone().unwrap_or_default())
        }
    );
    println!(
        "duration        {:.1} s simulated, {:.1} s wall",
        s.sim_duration_s, s.wall_duration_s
    );
    println!(
        "fittings        {}/{} passed, {} mode transitions",
        s.regions_passed, s.regions_total, s.transitions
    );
    println!(
        "tracking error  {:.1} mm worst (normal-mode joints from the target curve)",
        s.worst_tracking_m * 1e3
    );
    if s.worst_penetration_m.is_finite() {
        println!(
            "penetration     {:.1} mm worst (wheel beyond the wall; the press margin is by design)",
            s.worst_penetration_m * 1e3
        );
    } else {
        println!("penetration     n/a (no simulator ground truth with the servo-driver)");
    }
    println!("slip            {:.4} m/s worst", s.worst_slip_m_s);
    if s.plant != "none" {
        println!(
            "head lag        {:.1} mm at the end, {:.1} mm worst either way (the {} plant's head behind the plan's; negative: ahead)",
            s.final_head_lag_m * 1e3,
            s.worst_head_lag_m * 1e3,
            s.plant
        );
    }
    if s.plant == "physics" {
        println!(
            "forces          {:.0} N worst on one axle's wheels; a joint at its torque limit in {} ticks",
            s.worst_contact_force_n, s.saturated_ticks
        );
    }
    println!(
        "real time       {:.2}x (simulated seconds per wall second)",
        s.real_time_factor
    );
    if s.plant != "none" {
        println!(
            "plant pace      {} of {} ticks not stepped (the plant behind the stack's clock, or down)",
            s.plant_lost_ticks, s.plant_ticks
        );
    }
    println!("safe state      {} ticks", s.safe_state_ticks);
    println!(
        "fault holds     {} ticks (blind or a servo shut down)",
        s.fault_hold_ticks
    );
    if !s.held_ticks.is_empty() {
        println!("holds           {:?} ticks", s.held_ticks);
    }
    let mut faults: Vec<_> = s.faults.iter().filter(|(_, n)| **n > 0).collect();
    faults.sort();
    if !faults.is_empty() {
        println!("faults          {faults:?}");
    }
    if !s.restarts.is_empty() {
        println!("restarts        {:?}", s.restarts);
    }
    println!("log             {}", s.log.display());
}

/// The kinematic simulator places the body on the module-wise plan (a link-wise plan is the
/// starting one, unmoved): it cannot show the link-wise shift, and would show a robot standing
/// still as if that were what it did. `Err` names the field and what to use instead.
pub fn refuse_link_wise_on_the_kinematic_plant(config: &StackConfig) -> Result<(), String> {
    if config.planner.shift == pipesnake_types::config::ShiftMethod::LinkWise
        && config.simulator.model == PlantModel::Kinematic
    {
        return Err(
            "planner.shift = \"link-wise\" on the kinematic simulator: it places the body by the \
             module-wise plan; run it on the physics plant (--driver physics) or the servos"
                .into(),
        );
    }
    Ok(())
}
