//! `pipesnake`: the user's command. A thin dispatcher (ripgrep's way): `flags.rs` holds every
//! subcommand and flag, the libraries (`pipesnake-supervisor`, `pipesnake-bench`,
//! `pipesnake-view`, `pipesnake-log`, `pipesnake-control`) do the work, the modules here are the
//! glue of one subcommand each, and `failure.rs` maps every error to the one exit-code policy
//! (0 success, 1 failure while working, 2 bad input — nothing started).

mod analyze;
mod bringup;
mod dxl;
mod failure;
mod flags;
mod launch;
mod loginfo;
mod plot;
mod replay;
mod run;
mod sim;
mod station;
mod urdf;

use anyhow::Context;
use clap::Parser;
use failure::{Failure, Result};
use flags::{Bench, BusFlags, Cli, Command, Dxl, Log};
use pipesnake_log::{latency, torques};
use pipesnake_runtime::signals;
use pipesnake_types::config::WaitMode;
use std::path::Path;

fn main() {
    let cli = Cli::parse();
    pipesnake_runtime::init_tracing("pipesnake");
    signals::install();
    let code = match dispatch(cli.command) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {e}");
            e.exit_code()
        }
    };
    std::process::exit(code.into());
}

fn dispatch(command: Command) -> Result {
    match command {
        Command::Run {
            scenario,
            log_dir,
            config,
            time_scale,
            units,
            driver,
            foxglove,
            station,
            link_listen,
            station_connect,
            bus:
                BusFlags {
                    port,
                    baud,
                    protocol,
                },
        } => {
            let opts = run::RunOptions {
                scenario,
                log_dir,
                config,
                time_scale,
                units,
                driver,
                foxglove,
                progress: true,
                port,
                baud,
                protocol,
                station: station.then_some(run::StationOptions {
                    listen: link_listen,
                    connect: station_connect,
                }),
            };
            let summary = run::run(&opts)?;
            run::print_summary(&summary);
            match summary.finished {
                true => Ok(()),
                false => Err(Failure::Failed(anyhow::anyhow!("the run did not finish"))),
            }
        }
        Command::Station {
            connect,
            config,
            password_file,
            user,
            units,
        } => station::station(&station::StationArgs {
            connect,
            config,
            password_file,
            user,
            units,
        }),
        Command::Launch {
            config,
            units,
            driver,
            foxglove,
        } => launch::launch(&config, units.as_deref(), driver, foxglove),
        Command::Analyze(a) => analyze::run(&a).map_err(Failure::Input),
        Command::Sim(flags::Sim::Export {
            scenario,
            config,
            out,
        }) => {
            let m = sim::export(&scenario, config.as_deref(), &out)?;
            println!(
                "{}: {} units, {} wall boxes, wheel rims {:.1} mm from the mid-plane",
                out.display(),
                m.units,
                m.wall_boxes,
                m.rim_offset_m * 1e3
            );
            Ok(())
        }
        Command::Sim(flags::Sim::Bench {
            scenario,
            config,
            seconds,
            csv,
            motor_gain,
        }) => {
            let r = sim::bench(
                &scenario,
                config.as_deref(),
                seconds,
                csv.as_deref(),
                motor_gain,
            )?;
            println!(
                "{}: {:.1} s simulated ({} ticks, plan {}) in {:.1} s wall on one core: {:.2}x real time; MuJoCo's steps alone {:.2}x",
                scenario.display(),
                r.simulated_s,
                r.ticks,
                if r.reached_end { "at the route's end" } else { "not at the end" },
                r.wall_s,
                r.simulated_s / r.wall_s,
                r.plant_real_time_factor
            );
            println!("{}", sim::figures(&r));
            if let Some(why) = r.failure {
                return Err(Failure::Failed(anyhow::anyhow!("the plant failed: {why}")));
            }
            Ok(())
        }
        Command::Sim(flags::Sim::OmegaAdd {
            scenario,
            config,
            belt_slip,
            resolution,
        }) => {
            let r = sim::omega_add(&scenario, config.as_deref(), belt_slip, resolution, |r| {
                println!(
                    "  ω_add {:.3} rad/s: {}",
                    r.omega_add_rad_s.unwrap_or(0.0),
                    sim::figures(r)
                )
            })?;
            println!(
                "{}: belt slip {}; the belt model predicts ω_add {:.3} rad/s while the head moves, {:.3} rad/s over the whole run; {}",
                scenario.display(),
                r.belt_slip,
                r.predicted_rad_s,
                r.averaged_rad_s,
                match r.needed_rad_s {
                    Some(0.0) => "it finishes without ω_add".to_string(),
                    Some(w) => format!("it needs ω_add {w:.3} rad/s"),
                    None => "no ω_add tried made it finish".to_string(),
                }
            );
            if let Some(why) = r.runs.iter().find_map(|r| r.failure.clone()) {
                return Err(Failure::Failed(anyhow::anyhow!("the plant failed: {why}")));
            }
            Ok(())
        }
        Command::Replay { log, verify: _ } => {
            let v = replay::verify(&log)?;
            if v.files.len() > 1 {
                println!(
                    "{} files, {} hole(s) between them re-seeded across ({} plans after them not verified: their operator command came during a hole)",
                    v.files.len(),
                    v.holes,
                    v.input_in_hole
                );
            }
            println!("{} joint-target messages recomputed bit for bit by the {} fit ({} without their plan in the log)", v.identical, v.fit.name(), v.without_plan);
            println!("{} plans re-planned from the logged operator commands bit for bit ({} planner restarts followed)", v.plans_identical, v.planner_restarts);
            println!(
                "{} route choices judged again with the logged verdicts",
                v.choices_identical
            );
            Ok(())
        }
        Command::Plot {
            input,
            out,
            bench,
            font,
        } => {
            let files = match bench {
                true => plot::bench_figures(&input, &out, font.as_deref())?,
                false => plot::run_figures(&input, &out, font.as_deref())?,
            };
            files.iter().for_each(|f| println!("{}", f.display()));
            Ok(())
        }
        Command::View {
            config,
            log,
            speed,
            port,
        } => {
            let source = pipesnake_view::source(config.as_deref(), log.as_deref(), speed)?;
            Ok(pipesnake_view::serve(&source, port, |url| {
                println!("pipesnake view on {url}");
                let _ = std::io::Write::flush(&mut std::io::stdout());
            })?)
        }
        Command::Bench(Bench::Latency {
            duration,
            rate,
            wait,
            pinning,
            transport,
            scenario,
            json,
            work_dir,
            bus:
                BusFlags {
                    port,
                    baud,
                    protocol,
                },
            live_servos,
            hogs,
            foxglove,
        }) => {
            if port.is_some() && !live_servos {
                return Err(Failure::input("--port drives real servos through the scenario: put the robot on a stand and add --live-servos"));
            }
            let opts = pipesnake_bench::Options {
                duration_s: duration,
                rate_hz: rate,
                waits: wait
                    .map(|w| {
                        vec![if w == "spin" {
                            WaitMode::Spin
                        } else {
                            WaitMode::Event
                        }]
                    })
                    .unwrap_or_default(),
                pinnings: pinning.map(|p| vec![p == "pinned"]).unwrap_or_default(),
                transports: transport,
                scenario,
                work_dir,
                port,
                baud,
                protocol,
                hogs,
                foxglove,
            };
            let report = pipesnake_bench::latency(&opts)?;
            pipesnake_bench::print(&report);
            write_json(json.as_deref(), &report)
        }
        Command::Bench(Bench::UdsStage {
            socket,
            config,
            pin,
        }) => Ok(pipesnake_bench::uds_stage(&socket, &config, pin)?),
        Command::Log(Log::Info { log, json: true }) => {
            write_json(Some(Path::new("-")), &loginfo::info(&log)?)
        }
        Command::Log(Log::Info { log, json: false }) => {
            Ok(loginfo::print_info(&log, &loginfo::info(&log)?))
        }
        Command::Log(Log::Echo { log, topic, limit }) => Ok(loginfo::echo(&log, &topic, limit)?),
        Command::Log(Log::ExportUrdf { log, config, out }) => {
            let text = urdf::export(log.as_deref(), config.as_deref())?;
            std::fs::write(&out, text)
                .map_err(|e| Failure::input(format!("{}: cannot write: {e}", out.display())))?;
            println!("{}: the robot as URDF", out.display());
            Ok(())
        }
        Command::Log(Log::Latency { log, json }) => {
            let rows = latency::analyse(&log).map_err(Failure::input)?;
            latency::print(&rows);
            write_json(json.as_deref(), &rows)
        }
        Command::Log(Log::Torques { log, json }) => {
            let b = torques::analyse(&log).map_err(Failure::input)?;
            torques::print(&b);
            write_json(json.as_deref(), &b)
        }
        Command::Dxl(Dxl::Scan {
            port,
            baud,
            protocol,
            max_id,
        }) => Ok(dxl::scan(&port, &baud, &protocol, max_id)?),
        Command::Dxl(Dxl::Set {
            port,
            baud,
            protocol,
            id,
            new_id,
            baud_register,
            return_delay,
            mode,
        }) => Ok(dxl::set(
            &port,
            baud,
            protocol,
            id,
            dxl::NewValues {
                id: new_id,
                baud_register,
                return_delay,
                mode,
            },
        )?),
        Command::Dxl(Dxl::Emulate {
            link,
            protocol,
            modules,
            wire_baud,
            fault,
            missing,
            servo_baud,
            mode,
            position,
            reversed,
        }) => dxl::emulate(
            &link,
            protocol,
            modules,
            wire_baud,
            &dxl::Misconfig {
                faults: fault,
                missing,
                servo_baud,
                mode,
                position,
                reversed,
            },
        ),
        Command::Dxl(Dxl::Check {
            config,
            bus,
            rounds,
        }) => bringup::check(&config, &bus, rounds),
        Command::Dxl(Dxl::Wiggle {
            config,
            bus,
            joint,
            write,
        }) => bringup::wiggle(&config, &bus, joint.as_deref(), write),
        Command::Dxl(Dxl::Calibrate { config, bus }) => bringup::calibrate(&config, &bus),
    }
}

/// Writes `value` as pretty JSON to `path` (`-`: standard output), if a path is given.
fn write_json(path: Option<&Path>, value: &impl serde::Serialize) -> Result {
    let Some(path) = path else { return Ok(()) };
    let text = serde_json::to_string_pretty(value).context("encoding JSON")?;
    match path == Path::new("-") {
        true => println!("{text}"),
        false => {
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?
        }
    }
    Ok(())
}
