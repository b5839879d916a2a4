//! pipesnake-input: samples the operator (gamepad or script) at a fixed rate and publishes the
//! command as a heartbeat. The script's clock is the planner's: scenario time = plan tick × dt.

use clap::Parser;
use pipesnake_input::{to_command, Gamepad, Mapping, OperatorSource, Script};
use pipesnake_runtime::{clock::Ticker, notify::Notifier, signals, Ipc};
use pipesnake_types::config::{InputSource, StackConfig};
use pipesnake_types::messages::{Health, OperatorCommand, Plan};
use pipesnake_types::scenario::Scenario;
use std::path::PathBuf;

/// The input process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file.
    #[arg(long)]
    config: PathBuf,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("input");
    signals::install();
    let config =
        StackConfig::load(&args.config).unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    let source: Box<dyn OperatorSource> = match config.input.source {
        InputSource::Script => {
            let Some(path) = config.scenario.clone() else {
                pipesnake_runtime::exit_config(&format!(
                    "{}: field `scenario`: input.source = \"script\" needs a scenario",
                    args.config.display()
                ))
            };
            let s = Scenario::load(&path, &config.robot)
                .unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
            Box::new(Script(s.scenario.operator))
        }
        InputSource::Gamepad => {
            let mapping = Mapping::new(&config.input.gamepad).unwrap_or_else(|(field, p)| {
                pipesnake_runtime::exit_config(&format!(
                    "{}: field `{field}`: {p}",
                    args.config.display()
                ))
            });
            Box::new(Gamepad::new(mapping))
        }
    };
    if let Err(e) = run(&config, source) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

fn run(config: &StackConfig, mut source: Box<dyn OperatorSource>) -> anyhow::Result<()> {
    let ipc = Ipc::new(&config.prefix, "input")?;
    let mut commands = ipc.publisher::<OperatorCommand>()?;
    let mut plans = ipc.subscriber::<Plan>(2)?;
    let mut health = ipc.publisher::<Health>()?;
    let mut notifier = Notifier::from_env();
    notifier.ready("publishing operator commands");
    let period_ns = (1e9 / (config.input.rate_hz * config.time_scale)) as u64;
    let mut ticker = Ticker::new(period_ns);
    let mut scenario_time_s = 0.0;
    let (mut loops, mut was_connected) = (0u64, None::<bool>);
    while !signals::terminating() {
        let now = ticker.wait();
        if let Some(p) = plans.latest()? {
            scenario_time_s = p.header.tick as f64 * p.dt_s;
        }
        let sample = source.sample(scenario_time_s);
        if was_connected != Some(sample.connected) {
            if sample.connected {
                tracing::info!("operator input connected");
            } else {
                tracing::warn!("waiting for a gamepad; publishing zero commands");
                notifier.status("waiting for a gamepad");
            }
            was_connected = Some(sample.connected);
        }
        let mut cmd = to_command(&sample, source.kind());
        cmd.header.tick = loops;
        commands.send(&cmd)?;
        notifier.watchdog(now);
        loops += 1;
        if loops % (config.input.rate_hz as u64).max(1) == 0 {
            health.send(&Health {
                loops,
                pid: std::process::id(),
                process: 0,
                state: if sample.connected { 1 } else { 2 },
                ..Default::default()
            })?;
        }
    }
    notifier.stopping();
    Ok(())
}
