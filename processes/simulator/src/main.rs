//! pipesnake-simulator: the servo-driver's drop-in. Subscribes to joint targets (and the plan,
//! for the body's arcs), publishes servo state and ground truth at the control rate.

use clap::Parser;
use pipesnake_control::scheduler::{Plan as SchedPlan, SchedulerParams};
use pipesnake_runtime::{clock::Ticker, notify::Notifier, signals, Ipc};
use pipesnake_simulator::Sim;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{GroundTruth, Health, JointTargets, Plan, ServoState};
use pipesnake_types::scenario::Scenario;
use std::path::PathBuf;

/// The simulator process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file (its `scenario` gives the pipe).
    #[arg(long)]
    config: PathBuf,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("simulator");
    signals::install();
    let config =
        StackConfig::load(&args.config).unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    let Some(path) = config.scenario.clone() else {
        pipesnake_runtime::exit_config(&format!(
            "{}: field `scenario`: the simulator needs a pipe; set it",
            args.config.display()
        ))
    };
    let scenario =
        Scenario::load(&path, &config.robot).unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    if let Err(e) = run(&config, scenario) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

fn run(
    config: &StackConfig,
    scenario: pipesnake_types::scenario::LoadedScenario,
) -> anyhow::Result<()> {
    let ipc = Ipc::new(&config.prefix, "simulator")?;
    let mut targets = ipc.subscriber::<JointTargets>(4)?;
    let mut plans = ipc.subscriber::<Plan>(4)?;
    let mut servo_pub = ipc.publisher::<ServoState>()?;
    let mut truth_pub = ipc.publisher::<GroundTruth>()?;
    let mut health = ipc.publisher::<Health>()?;
    let robot = scenario.robot;
    let d = &scenario.designed;
    let params =
        SchedulerParams::for_route(&robot, d, config.planner.transition_rate_m_s, config.dt_s());
    let start = SchedPlan::initial(&params, &d.regions, scenario.scenario.start.head_s_m)?;
    let mut sim = Sim::new(robot, d.clone(), config.simulator.clone(), &start);
    let deadline_ns = (config.simulator.targets_deadline_s / config.time_scale * 1e9) as u64;
    let mut notifier = Notifier::from_env();
    notifier.ready("simulating");
    let mut ticker = Ticker::new(config.wall_period_ns());
    let (mut last_t, mut last_t_ns) = (None::<JointTargets>, 0u64);
    let mut last_plan = None::<Plan>;
    let mut loops = 0u64;
    while !signals::terminating() {
        let now = ticker.wait();
        if let Some(t) = targets.latest()? {
            (last_t, last_t_ns) = (Some(t), now);
        }
        if let Some(p) = plans.latest()? {
            last_plan = Some(p);
        }
        let fresh = last_t
            .as_ref()
            .filter(|_| now.saturating_sub(last_t_ns) <= deadline_ns);
        let (mut servo, truth) = sim.step(config.dt_s(), fresh, last_plan.as_ref());
        if fresh.is_some() {
            servo.targets_received_ns = last_t_ns;
            servo.command_written_ns = pipesnake_types::monotonic_ns();
        }
        for r in servo
            .yaw
            .iter_mut()
            .chain(servo.pitch.iter_mut())
            .chain(servo.wheel.iter_mut())
        {
            r.age_ns = now.saturating_sub(last_t_ns);
        }
        servo_pub.send(&servo)?;
        truth_pub.send(&truth)?;
        notifier.watchdog(now);
        loops += 1;
        if loops % (config.rate_hz as u64).max(1) == 0 {
            health.send(&Health {
                loops,
                pid: std::process::id(),
                process: 4,
                state: 1,
                input_gaps: targets.gaps,
                input_received: targets.received,
                ..Default::default()
            })?;
        }
    }
    notifier.stopping();
    tracing::info!(
        safe_ticks = sim.safe_ticks,
        worst_penetration_mm = sim.worst_penetration_m * 1e3,
        worst_tracking_mm = sim.worst_tracking_m * 1e3,
        "simulator stopping"
    );
    Ok(())
}
