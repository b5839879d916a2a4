//! pipesnake-planner: the fixed-rate control tick. Reads the operator's commands and the servos'
//! state, advances the scheduler, publishes plan and curve, saves its state for a restart.

use clap::Parser;
use pipesnake_planner::{load_state, Planner};
use pipesnake_runtime::{clock::Ticker, notify::Notifier, signals, Ipc};
use pipesnake_types::messages::{Health, OperatorCommand, Plan, ServoState, TargetCurve};
use pipesnake_types::{config::StackConfig, scenario::Scenario};
use std::path::PathBuf;

/// The planner process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file (its `scenario` gives the route).
    #[arg(long)]
    config: PathBuf,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("planner");
    signals::install();
    let config =
        StackConfig::load(&args.config).unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    let Some(scenario_path) = config.scenario.clone() else {
        pipesnake_runtime::exit_config(&format!(
            "{}: field `scenario`: the planner needs a route; set it",
            args.config.display()
        ))
    };
    let scenario = Scenario::load(&scenario_path, &config.robot)
        .unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    if let Err(e) = run(&config, &scenario) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

fn run(
    config: &StackConfig,
    scenario: &pipesnake_types::scenario::LoadedScenario,
) -> anyhow::Result<()> {
    let ipc = Ipc::new(&config.prefix, "planner")?;
    let mut operator = ipc.subscriber::<OperatorCommand>(4)?;
    let mut servos = ipc.subscriber::<ServoState>(4)?;
    let mut plans = ipc.publisher::<Plan>()?;
    let mut curves = ipc.publisher::<TargetCurve>()?;
    let mut health = ipc.publisher::<Health>()?;
    let resume = config
        .planner
        .state_file
        .as_ref()
        .and_then(|p| load_state(p, &scenario.designed));
    if let Some(p) = &resume {
        tracing::info!(
            tick = p.tick,
            head_s_m = p.head_s_m,
            "resuming from the saved plan"
        );
    }
    let mut planner = Planner::new(config, scenario, resume)?;
    curves.send(&planner.curve_message())?;

    let wall_deadline_ns = (config.planner.operator_deadline_s / config.time_scale * 1e9) as u64;
    let mut notifier = Notifier::from_env();
    notifier.ready(&format!(
        "planning {} at {} Hz",
        scenario.scenario.name, config.rate_hz
    ));
    let mut ticker = Ticker::new(config.wall_period_ns());
    let (mut last_op, mut last_op_ns) = (None::<OperatorCommand>, 0u64);
    let (mut last_servo, mut last_servo_ns) = (None::<ServoState>, 0u64);
    let mut loops = 0u64;
    let mut faults = 0u64;
    while !signals::terminating() {
        let now = ticker.wait();
        if let Some(c) = operator.latest()? {
            (last_op, last_op_ns) = (Some(c), now);
        }
        if let Some(s) = servos.latest()? {
            (last_servo, last_servo_ns) = (Some(s), now);
        }
        let op = last_op
            .as_ref()
            .filter(|_| now.saturating_sub(last_op_ns) <= wall_deadline_ns);
        let robot_ready = last_servo.as_ref().is_some_and(|s| {
            s.safe_state == 0 && now.saturating_sub(last_servo_ns) <= wall_deadline_ns
        });
        let mut msg = planner.tick(op, robot_ready);
        msg.deadline_ns = now;
        plans.send(&msg)?;
        curves.update_connections()?;
        if let Some(path) = &config.planner.state_file {
            if let Err(e) = planner.save(path, &msg) {
                faults += 1;
                tracing::warn!("{e:#}");
            }
        }
        notifier.watchdog(now);
        loops += 1;
        if loops % (config.rate_hz as u64).max(1) == 0 {
            let mut h = Health {
                loops,
                faults,
                pid: std::process::id(),
                process: 1,
                state: 1,
                input_gaps: operator.gaps,
                input_received: operator.received,
                ..Default::default()
            };
            h.header.tick = msg.header.tick;
            health.send(&h)?;
            notifier.status(&format!(
                "tick {} s_h {:.3} m hold {:?}",
                msg.header.tick, msg.head_s_m, planner.last_hold
            ));
        }
    }
    notifier.stopping();
    tracing::info!(signal = ?signals::signal(), overruns = ticker.overruns, "planner stopping");
    Ok(())
}
