//! pipesnake-kinematics: wakes on each plan and publishes its joint targets in the same tick.
//! Pinned to its own core, SCHED_FIFO and mlockall when permitted.

use clap::Parser;
use pipesnake_kinematics::{Kinematics, Skip};
use pipesnake_runtime::{notify::Notifier, realtime, signals, Ipc, EXIT_CONFIG};
use pipesnake_types::config::{StackConfig, WaitMode};
use pipesnake_types::messages::{Health, JointTargets, Plan, TargetCurve};
use pipesnake_types::monotonic_ns;
use std::path::PathBuf;
use std::time::Duration;

/// The kinematics process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file.
    #[arg(long)]
    config: PathBuf,
    /// Override the config's wait mode (event or spin).
    #[arg(long)]
    wait: Option<String>,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("kinematics");
    signals::install();
    let mut config = StackConfig::load(&args.config).unwrap_or_else(|e| {
        tracing::error!("{e}");
        std::process::exit(EXIT_CONFIG)
    });
    match args.wait.as_deref() {
        None => {}
        Some("event") => config.kinematics.wait = WaitMode::Event,
        Some("spin") => config.kinematics.wait = WaitMode::Spin,
        Some(other) => {
            tracing::error!("--wait {other}: expected event or spin");
            std::process::exit(EXIT_CONFIG)
        }
    }
    if let Err(e) = run(&config) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

fn run(config: &StackConfig) -> anyhow::Result<()> {
    let k = &config.kinematics;
    let applied = realtime::apply(k.pin.then_some(k.cpu), k.realtime_priority, k.lock_memory);
    tracing::info!(?applied, wait = ?k.wait, "kinematics set up");
    let ipc = Ipc::new(&config.prefix, "kinematics")?;
    // Deep enough to ride out a stall of the process (a VM's vCPU preempted for milliseconds):
    // every plan gets its targets, in order, and the driver sends the newest.
    const BACKLOG: usize = 16;
    let mut plans = ipc.subscriber::<Plan>(BACKLOG)?;
    let mut curves = ipc.subscriber::<TargetCurve>(2)?;
    let mut targets = ipc.publisher::<JointTargets>()?;
    let mut health = ipc.publisher::<Health>()?;
    let mut kin = Kinematics::new(config.robot);
    let mut notifier = Notifier::from_env();
    notifier.ready("waiting for plans");
    let (mut loops, mut faults, mut last_health) = (0u64, 0u64, 0u64);
    let mut warned = None::<Skip>;
    let mut pending = [Plan::default(); BACKLOG];
    while !signals::terminating() {
        match k.wait {
            WaitMode::Event => {
                plans.wait(Duration::from_millis(50))?;
            }
            WaitMode::Spin => {
                // Poll without sleeping: this process has its core to itself.
                while !plans.has_samples()? && !signals::terminating() {
                    std::hint::spin_loop();
                }
            }
        }
        // Woken with a plan pending (or by the timeout): the end of the IPC hop.
        let received = monotonic_ns();
        if let Some(c) = curves.latest()? {
            if kin.curve_version() != Some(c.version) {
                match kin.set_curve(&c) {
                    Ok(()) => tracing::info!(version = c.version, "curve received"),
                    Err(e) => {
                        faults += 1;
                        tracing::error!("curve version {} rejected: {e}", c.version);
                    }
                }
            }
        }
        let mut count = 0;
        plans.drain(|p| {
            pending[count.min(BACKLOG - 1)] = *p;
            count = (count + 1).min(BACKLOG);
        })?;
        for plan in &pending[..count] {
            match kin.targets(plan) {
                Ok(mut t) => {
                    t.plan_received_ns = received;
                    targets.send(&t)?;
                    warned = None;
                }
                Err(skip) => {
                    faults += 1;
                    if warned.as_ref() != Some(&skip) {
                        tracing::warn!(tick = plan.header.tick, "no targets: {skip:?}");
                        warned = Some(skip);
                    }
                }
            }
        }
        if k.wait == WaitMode::Spin {
            // The notifications nobody waits for, consumed off the hot path (a system call).
            plans.clear_events()?;
        }
        let now = monotonic_ns();
        notifier.watchdog(now);
        loops += 1;
        if now.saturating_sub(last_health) > 1_000_000_000 {
            last_health = now;
            health.send(&Health {
                loops,
                faults,
                pid: std::process::id(),
                process: 2,
                state: 1,
                input_gaps: plans.gaps,
                input_received: plans.received,
                ..Default::default()
            })?;
        }
    }
    notifier.stopping();
    Ok(())
}
