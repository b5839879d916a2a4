//! pipesnake-servo-driver: the Dynamixel bus as the stack's servo process. Same contract as the
//! simulator: subscribes to joint targets, publishes servo state, one bus cycle per joint-targets message, as it arrives.

use clap::Parser;
use pipesnake_runtime::{notify::Notifier, signals, Ipc};
use pipesnake_servo_driver::bus::Bus;
use pipesnake_servo_driver::driver::Driver;
use pipesnake_servo_driver::table::Protocol;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{Health, JointTargets, ServoState};
use pipesnake_types::monotonic_ns;
use std::path::PathBuf;
use std::time::Duration;

/// The servo-driver process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file (its `[driver]` section names port, baud, protocol, servos).
    #[arg(long)]
    config: PathBuf,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("servo-driver");
    signals::install();
    let config =
        StackConfig::load(&args.config).unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    let servos = config
        .driver
        .resolved(&args.config, config.robot.units())
        .unwrap_or_else(|e| pipesnake_runtime::exit_config(&e));
    if let Err(e) = run(&config, &servos) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

fn run(config: &StackConfig, servos: &[pipesnake_types::config::ServoSpec]) -> anyhow::Result<()> {
    let d = &config.driver;
    let port = serialport::new(d.port.to_string_lossy(), d.baud)
        .timeout(Duration::from_millis(5))
        .open()
        .map_err(|e| anyhow::anyhow!("opening {}: {e}", d.port.display()))?;
    let protocol = if d.protocol == 1 {
        Protocol::V1
    } else {
        Protocol::V2
    };
    let bus = Bus::new(port, protocol, d.baud);
    let mut driver = Driver::new(
        bus,
        servos,
        config.robot.units(),
        config.simulator.joint_speed_limit_rad_s,
        Duration::from_secs_f64(d.stale_after_s / config.time_scale),
    );
    driver.startup()?;
    driver.set_spin(d.spin_wait);
    tracing::info!(servos = servos.len(), port = %d.port.display(), "bus configured; torque comes on with the first command");
    let ipc = Ipc::new(&config.prefix, "servo-driver")?;
    // Only the newest targets are sent; the depth only lets the gap count see every message.
    let mut targets = ipc.subscriber::<JointTargets>(16)?;
    let mut states = ipc.publisher::<ServoState>()?;
    let mut health = ipc.publisher::<Health>()?;
    let deadline_ns = (config.simulator.targets_deadline_s / config.time_scale * 1e9) as u64;
    let mut notifier = Notifier::from_env();
    notifier.ready("driving the bus");
    // One bus cycle per joint-targets message, the moment it arrives (woken by its event, or
    // spinning with `spin_wait`); without targets for 1.5 periods, a cycle anyway, so the servos
    // keep being read and the safe state comes in at the deadline.
    let period = Duration::from_nanos(config.wall_period_ns());
    let (mut last, mut last_ns) = (None::<JointTargets>, 0u64);
    let mut loops = 0u64;
    while !signals::terminating() {
        if d.spin_wait {
            let give_up = monotonic_ns() + period.as_nanos() as u64 * 3 / 2;
            // Poll, yielding between polls, so that it can share the hot core with kinematics.
            while !targets.has_samples()? && monotonic_ns() < give_up && !signals::terminating() {
                std::thread::yield_now();
            }
        } else {
            targets.wait(period * 3 / 2)?;
        }
        let now = monotonic_ns();
        if let Some(t) = targets.latest()? {
            (last, last_ns) = (Some(t), now);
        }
        let fresh = last
            .as_ref()
            .filter(|_| now.saturating_sub(last_ns) <= deadline_ns);
        let mut st = driver.cycle(fresh, now, config.dt_s());
        if fresh.is_some() {
            st.targets_received_ns = last_ns;
        }
        states.send(&st)?;
        if d.spin_wait {
            // The notifications nobody waits for, consumed off the hot path (a system call).
            targets.clear_events()?;
        }
        notifier.watchdog(now);
        loops += 1;
        if loops % (config.rate_hz as u64).max(1) == 0 {
            let s = driver.stats();
            health.send(&Health {
                loops,
                faults: s.timeouts + s.corrupt,
                pid: std::process::id(),
                process: 3,
                state: 1,
                input_gaps: targets.gaps,
                input_received: targets.received,
                ..Default::default()
            })?;
        }
    }
    notifier.stopping();
    tracing::info!(stats = ?driver.stats(), "servo-driver stopping");
    Ok(())
}
