//! The kinematics process: wakes on each plan and publishes its joint targets in the same tick,
//! pinned to its own core (SCHED_FIFO and mlockall when permitted). Every plan gets its targets,
//! in order, from a backlog deep enough to ride out a stalled vCPU; the driver sends the newest.

use crate::{Kinematics, Skip};
use iceoryx2::service::Service;
use pipesnake_runtime::{realtime, Context, Error, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::config::WaitMode;
use pipesnake_types::messages::{JointTargets, Plan, TargetCurve};
use pipesnake_types::monotonic_ns;
use std::time::Duration;

/// Plans taken in one wake-up at most.
const BACKLOG: usize = 16;

/// Flags of the kinematics process.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct KinematicsArgs {
    /// Override the config's wait mode.
    #[arg(long, value_enum)]
    pub wait: Option<Wait>,
}

/// `--wait`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Wait {
    /// Block on the plan's event service.
    Event,
    /// Busy-poll the subscriber on the hot core.
    Spin,
}

/// The kinematics process.
pub struct KinematicsProcess<S: Service> {
    kin: Kinematics,
    wait: WaitMode,
    plans: Sub<Plan, S>,
    curves: Sub<TargetCurve, S>,
    targets: Pub<JointTargets, S>,
    pending: [Plan; BACKLOG],
    warned: Option<Skip>,
    faults: u64,
    tick: u64,
    /// Spin-then-wait's spin, wall-clock (three quarters of a period).
    spin: Duration,
}

impl<S: Service> Process<S> for KinematicsProcess<S> {
    const KIND: ProcessKind = ProcessKind::Kinematics;
    type Args = KinematicsArgs;

    fn new(ctx: &Context<S>, args: KinematicsArgs) -> Result<Self, Error> {
        let k = &ctx.config.kinematics;
        let wait = match args.wait {
            None => k.wait,
            Some(Wait::Event) => WaitMode::Event,
            Some(Wait::Spin) => WaitMode::Spin,
        };
        let applied = realtime::apply(k.pin.then_some(k.cpu), k.realtime_priority, k.lock_memory);
        tracing::info!(?applied, ?wait, "kinematics set up");
        Ok(KinematicsProcess {
            kin: Kinematics::new(ctx.config.robot, k.fit),
            wait,
            plans: ctx.ipc.subscriber::<Plan>(BACKLOG)?,
            curves: ctx.ipc.subscriber::<TargetCurve>(2)?,
            targets: ctx.ipc.publisher::<JointTargets>()?,
            pending: [Plan::default(); BACKLOG],
            warned: None,
            faults: 0,
            tick: 0,
            spin: Duration::from_nanos(ctx.config.wall_period_ns() * 3 / 4),
        })
    }

    fn ready(&self) -> String {
        "waiting for plans".into()
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        match self.wait {
            WaitMode::Event => {
                self.plans.wait(Duration::from_millis(50))?;
            }
            WaitMode::Spin => {
                // Spin for most of a period (this process has its core), then block: a plan
                // that comes late is still taken when it comes.
                self.plans
                    .spin_then_wait(self.spin, Duration::from_millis(50))?;
            }
        }
        // Woken with a plan pending (or by the timeout): the end of the IPC hop.
        let received = monotonic_ns();
        if let Some(c) = self.curves.latest()? {
            if self.kin.curve_version() != Some(c.version) {
                match self.kin.set_curve(&c) {
                    Ok(()) => tracing::info!(version = c.version, "curve received"),
                    Err(e) => {
                        self.faults += 1;
                        tracing::error!("curve version {} rejected: {e}", c.version);
                    }
                }
            }
        }
        let mut count = 0;
        let pending = &mut self.pending;
        self.plans.drain(|p| {
            pending[count.min(BACKLOG - 1)] = *p;
            count = (count + 1).min(BACKLOG);
        })?;
        for plan in &self.pending[..count] {
            match self.kin.targets(plan) {
                Ok(mut t) => {
                    t.plan_received_ns = received;
                    self.targets.send(&t)?;
                    self.tick = plan.header.tick;
                    self.warned = None;
                }
                Err(skip) => {
                    self.faults += 1;
                    if self.warned.as_ref() != Some(&skip) {
                        tracing::warn!(tick = plan.header.tick, "no targets: {skip:?}");
                        self.warned = Some(skip);
                    }
                }
            }
        }
        if self.wait == WaitMode::Spin {
            // The notifications nobody waits for, consumed off the hot path (a system call).
            self.plans.clear_events()?;
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        Vitals {
            state: ProcessState::Running,
            faults: self.faults,
            input_gaps: self.plans.gaps,
            input_received: self.plans.received,
            tick: self.tick,
        }
    }
}
