//! `pipesnake`: the user's command. Flags to library calls, errors to exit codes
//! (0 success, 1 failure while running, 2 bad input — nothing started).

use anyhow::Context;
use clap::{Parser, Subcommand};
use pipesnake::run::{print_summary, Driver, RunError, RunOptions};
use pipesnake::supervisor::{load_units, Event, Supervisor};
use pipesnake_runtime::signals;

/// The exit-code policy of every pipesnake binary (`pipesnake_runtime`): 2 bad input, 1 failure.
const EXIT_CONFIG: i32 = pipesnake_runtime::EXIT_CONFIG as i32;
const EXIT_FAILURE: i32 = pipesnake_runtime::EXIT_FAILURE as i32;
use pipesnake_types::config::{StackConfig, WaitMode};
use std::collections::HashMap;
use std::path::PathBuf;

/// Control stack for an articulated wheeled robot in pipes (Sawabe et al. 2019).
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Log {
    /// Topics, message counts, rates, duration and gaps of a log.
    Info {
        /// The log (.mcap).
        log: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Print one topic's messages as JSON lines.
    Echo {
        /// The log (.mcap).
        log: PathBuf,
        /// Topic (operator, plan, curve, joint_targets, servo_state, ground_truth, health).
        topic: String,
        /// At most this many messages.
        #[arg(long)]
        limit: Option<usize>,
    },
    /// Per-hop and end-to-end latency from the stamps in a log.
    Latency {
        /// The log (.mcap).
        log: PathBuf,
        /// Also write the figures as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum Bench {
    /// Latency per hop and end to end: in one process, over Unix sockets, over iceoryx2.
    Latency {
        /// Seconds measured per variant (after a 1 s warm-up).
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Control rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        /// Only this wait mode for the iceoryx2 variants (default: both).
        #[arg(long, value_parser = ["event", "spin"])]
        wait: Option<String>,
        /// Only pinned or only unpinned (default: both).
        #[arg(long, value_parser = ["pinned", "unpinned"])]
        pinning: Option<String>,
        /// Only these transports: inproc, uds, iox (repeatable; default: all).
        #[arg(long, value_parser = ["inproc", "uds", "iox"])]
        transport: Vec<String>,
        /// The scenario whose route and operator script drive the planner.
        #[arg(long, default_value = "deploy/scenarios/case1.toml")]
        scenario: PathBuf,
        /// Write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Working directory for configs, sockets and process output.
        #[arg(long, default_value = "target/bench-latency")]
        work_dir: PathBuf,
        /// A real Dynamixel bus instead of the emulator (needs --live-servos).
        #[arg(long)]
        port: Option<PathBuf>,
        /// Baud rate of the bus.
        #[arg(long)]
        baud: Option<u32>,
        /// Dynamixel protocol, 1 or 2.
        #[arg(long)]
        protocol: Option<u8>,
        /// With --port: the servos will move as the scenario commands (robot on a stand!).
        #[arg(long)]
        live_servos: bool,
    },
    /// The kinematics stage of the Unix-socket variant (started by `bench latency`).
    #[command(hide = true)]
    UdsStage {
        #[arg(long)]
        socket: PathBuf,
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        pin: bool,
    },
}

#[derive(Subcommand)]
enum Dxl {
    /// Find the servos on a bus: every id at every baud rate and protocol asked for.
    Scan {
        /// Serial port.
        #[arg(long)]
        port: PathBuf,
        /// Baud rates to try.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "57600,1000000,2000000,3000000"
        )]
        baud: Vec<u32>,
        /// Protocols to try.
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        protocol: Vec<u8>,
        /// Highest id to ping.
        #[arg(long, default_value_t = 252)]
        max_id: u8,
    },
    /// Change one servo's id, baud rate or return delay (torque must be off).
    Set {
        /// Serial port.
        #[arg(long)]
        port: PathBuf,
        /// Current baud rate.
        #[arg(long, default_value_t = 57600)]
        baud: u32,
        /// Protocol.
        #[arg(long, default_value_t = 1)]
        protocol: u8,
        /// The servo's current id.
        #[arg(long)]
        id: u8,
        /// New id.
        #[arg(long)]
        new_id: Option<u8>,
        /// New baud rate register value (1.0: bps = 2 000 000 / (value + 1); 1 = 1 Mbps).
        #[arg(long)]
        baud_register: Option<u8>,
        /// New return delay register value (2 µs units on 1.0; 0 for the bus-limited rate).
        #[arg(long)]
        return_delay: Option<u8>,
    },
    /// Emulate a robot's worth of MX-64s on a pty linked at PATH.
    Emulate {
        /// Where to put the symlink to the pty (the driver's --port).
        #[arg(long)]
        link: PathBuf,
        /// Protocol, 1 or 2.
        #[arg(long, default_value_t = 1)]
        protocol: u8,
        /// Modules of the robot (ids follow the driver's default map).
        #[arg(long, default_value_t = 5)]
        modules: usize,
        /// Emulate the wire at this baud rate (replies take their real time).
        #[arg(long)]
        wire_baud: Option<u32>,
        /// Inject faults: ID:drop=N,corrupt=N,error=BITS,delay_us=N (repeatable).
        #[arg(long)]
        fault: Vec<String>,
    },
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario on the simulator, end to end.
    Run {
        /// Scenario file (deploy/scenarios/*.toml).
        #[arg(long)]
        scenario: PathBuf,
        /// Directory for the log and the run's config (default logs/<scenario>-<time>).
        #[arg(long)]
        log_dir: Option<PathBuf>,
        /// Base stack config (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Simulated seconds per wall-clock second.
        #[arg(long)]
        time_scale: Option<f64>,
        /// Unit files to launch from (default: the shipped deploy/systemd units).
        #[arg(long)]
        units: Option<PathBuf>,
        /// Simulator or the Dynamixel driver.
        #[arg(long, value_enum, default_value = "sim")]
        driver: Driver,
        /// Serial port of the Dynamixel bus (with --driver serial).
        #[arg(long)]
        port: Option<PathBuf>,
        /// Baud rate (with --driver serial).
        #[arg(long)]
        baud: Option<u32>,
        /// Dynamixel protocol, 1 or 2 (with --driver serial).
        #[arg(long)]
        protocol: Option<u8>,
    },
    /// Dynamixel tools.
    #[command(subcommand)]
    Dxl(Dxl),
    /// Recorded runs.
    #[command(subcommand)]
    Log(Log),
    /// Figures (SVG and PNG) of a run's log, or of a `bench latency --json` report.
    Plot {
        /// The log (.mcap), or with --bench the report (.json).
        input: PathBuf,
        /// Where the figures go.
        #[arg(long, default_value = "figures")]
        out: PathBuf,
        /// The input is a `bench latency` report: draw the latency distributions.
        #[arg(long)]
        bench: bool,
        /// TrueType font for the text (default: DejaVu Sans from fonts-dejavu-core).
        #[arg(long)]
        font: Option<PathBuf>,
    },
    /// The operator's interface: a page on 127.0.0.1 following the live stack or a log.
    View {
        /// Follow the running stack of this config.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Replay this log (.mcap) instead.
        #[arg(long)]
        log: Option<PathBuf>,
        /// Playback speed of a log.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Port on 127.0.0.1 (0: any free port; the address is printed).
        #[arg(long, default_value_t = 8080)]
        port: u16,
    },
    /// Benchmarks of the running stack.
    #[command(subcommand)]
    Bench(Bench),
    /// Recompute a run's joint targets from its log and compare them bit for bit.
    Replay {
        /// The log (.mcap).
        log: PathBuf,
        /// Re-plan and re-compute every plan and joint target and compare them bit for bit
        /// (required: verifying is what `replay` does; there is no playback mode).
        #[arg(long, required = true)]
        verify: bool,
    },
    /// Supervise the stack from its unit files where systemd is not running.
    Launch {
        /// Stack config.
        #[arg(long)]
        config: PathBuf,
        /// Unit files (default: the shipped deploy/systemd units).
        #[arg(long)]
        units: Option<PathBuf>,
        /// Simulator or the Dynamixel driver.
        #[arg(long, value_enum, default_value = "sim")]
        driver: Driver,
    },
    /// Static forces (eqs. 9–14) and anti-slip geometry.
    #[command(subcommand)]
    Analyze(pipesnake::analyze::Analyze),
}

fn main() {
    let cli = Cli::parse();
    pipesnake_runtime::init_tracing("pipesnake");
    signals::install();
    let code = match cli.command {
        Command::Analyze(a) => match pipesnake::analyze::run(&a) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: {e:#}");
                EXIT_CONFIG
            }
        },
        Command::Dxl(Dxl::Emulate {
            link,
            protocol,
            modules,
            wire_baud,
            fault,
        }) => emulate(&link, protocol, modules, wire_baud, &fault),
        Command::Replay { log, verify: _ } => match pipesnake::replay::verify(&log) {
            Ok(v) => {
                println!("{} joint-target messages recomputed bit for bit ({} without their plan in the log)", v.identical, v.without_plan);
                println!(
                    "{} plans re-planned from the logged operator commands bit for bit ({} planner restarts followed)",
                    v.plans_identical, v.planner_restarts
                );
                0
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                EXIT_FAILURE
            }
        },
        Command::Bench(Bench::Latency {
            duration,
            rate,
            wait,
            pinning,
            transport,
            scenario,
            json,
            work_dir,
            port,
            baud,
            protocol,
            live_servos,
        }) => {
            if port.is_some() && !live_servos {
                eprintln!("error: --port drives real servos through the scenario: put the robot on a stand and add --live-servos");
                std::process::exit(EXIT_CONFIG);
            }
            let opts = pipesnake::bench::Options {
                duration_s: duration,
                rate_hz: rate,
                waits: match wait.as_deref() {
                    Some("spin") => vec![WaitMode::Spin],
                    Some(_) => vec![WaitMode::Event],
                    None => vec![],
                },
                pinnings: pinning.map(|p| vec![p == "pinned"]).unwrap_or_default(),
                transports: transport,
                scenario,
                work_dir,
                port,
                baud,
                protocol,
            };
            report(pipesnake::bench::latency(&opts).and_then(|r| {
                pipesnake::bench::print(&r);
                if let Some(j) = json {
                    std::fs::write(&j, serde_json::to_string_pretty(&r)?)
                        .with_context(|| format!("writing {}", j.display()))?;
                }
                Ok(())
            }))
        }
        Command::Bench(Bench::UdsStage {
            socket,
            config,
            pin,
        }) => report(pipesnake::bench::uds_stage(&socket, &config, pin)),
        Command::View {
            config,
            log,
            speed,
            port,
        } => report(
            pipesnake::view::source(config.as_deref(), log.as_deref(), speed).and_then(|src| {
                pipesnake::view::serve(&src, port, |url| {
                    println!("pipesnake view on {url}");
                    let _ = std::io::Write::flush(&mut std::io::stdout());
                })
            }),
        ),
        Command::Plot {
            input,
            out,
            bench,
            font,
        } => {
            let r = if bench {
                pipesnake::plot::bench_figures(&input, &out, font.as_deref())
            } else {
                pipesnake::plot::run_figures(&input, &out, font.as_deref())
            };
            report(r.map(|files| {
                for f in files {
                    println!("{}", f.display());
                }
            }))
        }
        Command::Log(Log::Info { log, json }) => {
            report(pipesnake::loginfo::info(&log).and_then(|i| {
                if json {
                    println!("{}", serde_json::to_string_pretty(&i)?);
                } else {
                    pipesnake::loginfo::print_info(&log, &i);
                }
                Ok(())
            }))
        }
        Command::Log(Log::Echo { log, topic, limit }) => {
            report(pipesnake::loginfo::echo(&log, &topic, limit))
        }
        Command::Log(Log::Latency { log, json }) => {
            report(pipesnake::latency::analyse(&log).and_then(|rows| {
                pipesnake::latency::print(&rows);
                if let Some(j) = json {
                    std::fs::write(&j, serde_json::to_string_pretty(&rows)?)?;
                }
                Ok(())
            }))
        }
        Command::Dxl(Dxl::Scan {
            port,
            baud,
            protocol,
            max_id,
        }) => report(pipesnake::dxl::scan(&port, &baud, &protocol, max_id)),
        Command::Dxl(Dxl::Set {
            port,
            baud,
            protocol,
            id,
            new_id,
            baud_register,
            return_delay,
        }) => report(pipesnake::dxl::set(
            &port,
            baud,
            protocol,
            id,
            new_id,
            baud_register,
            return_delay,
        )),
        Command::Run {
            scenario,
            log_dir,
            config,
            time_scale,
            units,
            driver,
            port,
            baud,
            protocol,
        } => {
            let opts = RunOptions {
                scenario,
                log_dir,
                config,
                time_scale,
                units,
                driver,
                progress: true,
                port,
                baud,
                protocol,
            };
            match pipesnake::run::run(&opts) {
                Ok(s) => {
                    print_summary(&s);
                    if s.finished {
                        0
                    } else {
                        EXIT_FAILURE
                    }
                }
                Err(RunError::Config(e)) => {
                    eprintln!("error: {e}");
                    EXIT_CONFIG
                }
                Err(RunError::Failed(e)) => {
                    eprintln!("error: {e:#}");
                    EXIT_FAILURE
                }
            }
        }
        Command::Launch {
            config,
            units,
            driver,
        } => launch(config, units, driver),
    };
    std::process::exit(code);
}

fn launch(config: PathBuf, units: Option<PathBuf>, driver: Driver) -> i32 {
    let cfg = match StackConfig::load(&config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return EXIT_CONFIG;
        }
    };
    if let Some(s) = &cfg.scenario {
        if let Err(e) = pipesnake_types::scenario::Scenario::load(s, &cfg.robot) {
            eprintln!("error: {e}");
            return EXIT_CONFIG;
        }
    }
    let skip = match driver {
        Driver::Sim => "pipesnake-servo-driver.service",
        Driver::Serial => "pipesnake-simulator.service",
    };
    let units: Vec<_> = match load_units(units.as_deref()) {
        Ok(u) => u.into_iter().filter(|u| u.name != skip).collect(),
        Err(e) => {
            eprintln!("error: {e:#}");
            return EXIT_CONFIG;
        }
    };
    let config_abs = std::fs::canonicalize(&config).unwrap_or(config);
    let bin = match pipesnake::run::bin_dir() {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e:#}");
            return EXIT_FAILURE;
        }
    };
    let env: HashMap<String, String> = [
        ("PIPESNAKE_BIN".to_string(), bin.display().to_string()),
        (
            "PIPESNAKE_CONFIG".to_string(),
            config_abs.display().to_string(),
        ),
    ]
    .into();
    let runtime = std::env::temp_dir().join(format!("pipesnake-launch-{}", cfg.prefix));
    let mut sup = match Supervisor::start(&units, env, &runtime) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            return EXIT_FAILURE;
        }
    };
    println!(
        "pipesnake stack up (prefix {}); Ctrl-C stops it",
        cfg.prefix
    );
    let mut code = 0;
    while !signals::terminating() {
        std::thread::sleep(std::time::Duration::from_millis(20));
        for ev in sup.poll() {
            match ev {
                Event::Failed { unit, reason } => {
                    eprintln!("{unit} failed: {reason}");
                    code = EXIT_FAILURE;
                }
                other => tracing::info!("{other:?}"),
            }
        }
        if code != 0 {
            break;
        }
    }
    sup.stop_all();
    code
}

/// Parses `ID:drop=N,corrupt=N,error=BITS,delay_us=N`.
fn parse_fault(spec: &str) -> Result<(u8, pipesnake_dynamixel::emulator::Faults), String> {
    let bad = || format!("--fault {spec:?}: expected ID:drop=N,corrupt=N,error=BITS,delay_us=N");
    let (id, rest) = spec.split_once(':').ok_or_else(bad)?;
    let id: u8 = id.parse().map_err(|_| bad())?;
    let mut f = pipesnake_dynamixel::emulator::Faults::default();
    for kv in rest.split(',') {
        let (k, v) = kv.split_once('=').ok_or_else(bad)?;
        let num = |v: &str| -> Result<u32, String> {
            match v.strip_prefix("0x") {
                Some(h) => u32::from_str_radix(h, 16).map_err(|_| bad()),
                None => v.parse().map_err(|_| bad()),
            }
        };
        match k {
            "drop" => f.drop_every = num(v)?,
            "corrupt" => f.corrupt_every = num(v)?,
            "error" => f.error_bits = num(v)? as u8,
            "delay_us" => f.delay_us = num(v)?,
            _ => return Err(bad()),
        }
    }
    Ok((id, f))
}

fn emulate(
    link: &std::path::Path,
    protocol: u8,
    modules: usize,
    wire_baud: Option<u32>,
    faults: &[String],
) -> i32 {
    use pipesnake_dynamixel::{emulator::Emulator, table::Protocol};
    let mut parsed = vec![];
    for f in faults {
        match parse_fault(f) {
            Ok(p) => parsed.push(p),
            Err(e) => {
                eprintln!("error: {e}");
                return EXIT_CONFIG;
            }
        }
    }
    let protocol = match protocol {
        1 => Protocol::V1,
        2 => Protocol::V2,
        p => {
            eprintln!("error: --protocol {p}: expected 1 or 2");
            return EXIT_CONFIG;
        }
    };
    let mut cfg = StackConfig::default();
    cfg.robot.modules = modules;
    if let Err(e) = cfg.robot.validate("--modules") {
        eprintln!("error: {e}");
        return EXIT_CONFIG;
    }
    let ids: Vec<u8> = match cfg.driver.resolved("driver", cfg.robot.units()) {
        Ok(s) => s.iter().map(|s| s.id).collect(),
        Err(e) => {
            eprintln!("error: {e}");
            return EXIT_CONFIG;
        }
    };
    let mut emulator = Emulator::new(protocol, &ids);
    emulator.wire_baud = wire_baud;
    for (id, f) in parsed {
        match emulator.servos.get_mut(&id) {
            Some(s) => s.faults = f,
            None => {
                eprintln!("error: --fault: no servo {id} on this robot");
                return EXIT_CONFIG;
            }
        }
    }
    let emu = std::sync::Arc::new(std::sync::Mutex::new(emulator));
    match pipesnake_dynamixel::pty::serve(emu, Some(link)) {
        Ok(dev) => println!(
            "{} MX-64s (protocol {:?}) on {} -> {}",
            ids.len(),
            protocol,
            link.display(),
            dev.display()
        ),
        Err(e) => {
            eprintln!("error: {}: {e}", link.display());
            return EXIT_FAILURE;
        }
    }
    while !signals::terminating() {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = std::fs::remove_file(link);
    0
}

fn report(r: anyhow::Result<()>) -> i32 {
    match r {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e:#}");
            EXIT_FAILURE
        }
    }
}
