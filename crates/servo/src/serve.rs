//! The servo process's loop, the same for every backend: the simulator and the servo-driver
//! processes are this loop around their backend, so the contract's process side — subscribe
//! joint targets (and the plan, for a plant), apply the safe-state rule, cycle, publish servo
//! state (and ground truth) — is written once and no other process can tell them apart.

use crate::{Command, Deadline, HoldCause, Limited, ServoBackend, ServoLimits};
use iceoryx2::service::Service;
use pipesnake_runtime::clock::Ticker;
use pipesnake_runtime::{Context, Error, Pub, Sub, Vitals};
use pipesnake_types::codes::ProcessState;
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoState};
use pipesnake_types::monotonic_ns;
use std::time::Duration;

/// When a cycle runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pacing {
    /// On its own fixed-rate clock (a plant integrates at a steady step).
    Ticker,
    /// The moment joint targets arrive (woken by their event, or with `spin` polling for three
    /// quarters of a period before blocking on it); without targets for 1.5 periods a cycle
    /// anyway, so the servos keep being read and the safe state comes in at the deadline.
    OnTargets {
        /// Poll (yielding) instead of blocking on the event.
        spin: bool,
    },
}

/// How far behind its schedule a plant's loop may fall and still run its late periods (back to
/// back) rather than skip them: 25 periods, 0.25 s at 100 Hz. The physics plant steps 2.5–3× as
/// fast as real time on average on the 2-vCPU VM, but single steps (contact-heavy ones, or the
/// host busy) take longer than a period; when a tick more than one period late restarted the
/// schedule, case 1 lost 3–13 % of its ticks in real time on a slow day (2026-12-21: 284 and
/// 1 432 of 10 665 and 10 999), each a period of robot motion never simulated.
pub const PLANT_CATCH_UP_PERIODS: u64 = 25;

/// The loop around a backend `B`.
pub struct ServoLoop<B: ServoBackend, S: Service> {
    backend: Limited<B>,
    pacing: Pacing,
    deadline: Deadline,
    ticker: Ticker,
    period: Duration,
    dt_s: f64,
    targets: Sub<JointTargets, S>,
    plans: Sub<Plan, S>,
    states: Pub<ServoState, S>,
    truth: Pub<GroundTruth, S>,
    last: Option<(JointTargets, u64)>,
    last_state: ServoState,
    applied_tick: u64,
}

impl<B: ServoBackend, S: Service> ServoLoop<B, S> {
    /// Starts `backend` (its errors are the process's failure) within the robot's and the
    /// servos' `limits`, and opens the contract's topics.
    pub fn new(
        ctx: &Context<S>,
        mut backend: B,
        limits: ServoLimits,
        pacing: Pacing,
    ) -> Result<Self, Error> {
        let c = &ctx.config;
        backend.start().map_err(Error::failed)?;
        let units = c.robot.units();
        Ok(ServoLoop {
            backend: Limited::new(backend, units, limits),
            pacing,
            deadline: Deadline {
                deadline_ns: c.wall_ns(c.servo.targets_deadline_s),
                units,
            },
            // Paced by its own ticker, the loop is a plant's: its late periods are caught up.
            ticker: Ticker::with_catch_up(c.wall_period_ns(), PLANT_CATCH_UP_PERIODS),
            period: Duration::from_nanos(c.wall_period_ns()),
            dt_s: c.dt_s(),
            // Only the newest targets are applied; the depth lets the gap count see every one.
            targets: ctx.ipc.subscriber::<JointTargets>(16)?,
            // Every plan is passed on: a plant places the body with the plan the applied
            // targets were computed from, a few ticks behind the newest.
            plans: ctx.ipc.subscriber::<Plan>(16)?,
            states: ctx.ipc.publisher::<ServoState>()?,
            truth: ctx.ipc.publisher::<GroundTruth>()?,
            last: None,
            last_state: ServoState::default(),
            applied_tick: 0,
        })
    }

    /// The backend (inside its limits).
    pub fn backend(&self) -> &B {
        self.backend.inner()
    }

    /// The newest servo state published.
    pub fn last_state(&self) -> &ServoState {
        &self.last_state
    }

    /// Waits as the pacing says, then runs one cycle and publishes its state.
    pub fn step(&mut self) -> Result<(), Error> {
        match self.pacing {
            Pacing::Ticker => {
                self.ticker.wait();
            }
            Pacing::OnTargets { spin: false } => {
                self.targets.wait(self.period * 3 / 2)?;
            }
            Pacing::OnTargets { spin: true } => {
                // Spin-then-wait: poll (yielding) for most of a period, then block on the
                // event for the rest of 1.5 periods.
                self.targets
                    .spin_then_wait(self.period * 3 / 4, self.period * 3 / 2)?;
            }
        }
        let now = monotonic_ns();
        if let Some(t) = self.targets.latest()? {
            self.last = Some((t, now));
        }
        let backend = &mut self.backend;
        self.plans.drain(|p| backend.observe_plan(p))?;
        let (targets, received) = match &self.last {
            Some((t, at)) => (Some(t), *at),
            None => (None, 0),
        };
        let command = if self.last_state.blind() {
            Command::Hold(HoldCause::Blind)
        } else {
            self.deadline.command(targets, received, now)
        };
        let mut st = self.backend.cycle(command, now, self.dt_s);
        if let Command::Track(t) = command {
            st.targets_received_ns = received;
            self.applied_tick = self.backend.plant_tick().unwrap_or(t.header.tick);
        }
        // The tick of the targets last applied, held or not: a restarted planner learns from it
        // how far the robot has already gone (and refuses an older saved state).
        st.header.tick = self.applied_tick;
        self.states.send(&st)?;
        if let Some(truth) = self.backend.ground_truth() {
            self.truth.send(&truth)?;
        }
        self.last_state = st;
        match self.backend.failure() {
            Some(why) => Err(Error::failed(why)),
            None => Ok(()),
        }
    }

    /// Its vitals: degraded while any servo is stale.
    pub fn vitals(&self) -> Vitals {
        let st = &self.last_state;
        let n = st.units as usize;
        let stale = (0..n).any(|u| {
            st.yaw[u].stale != 0
                || (u + 1 < n && st.pitch[u].stale != 0)
                || (u > 0 && st.wheel[u].stale != 0)
        });
        Vitals {
            state: if stale {
                ProcessState::Degraded
            } else {
                ProcessState::Running
            },
            faults: self.backend.faults(),
            input_gaps: self.targets.gaps,
            input_received: self.targets.received,
            tick: st.header.tick,
        }
    }

    /// Leaves the safe state and publishes it.
    pub fn stop(&mut self) -> Result<(), Error> {
        let now = monotonic_ns();
        self.backend.stop(now, self.dt_s).map_err(Error::failed)?;
        let mut st = self
            .backend
            .cycle(Command::Hold(HoldCause::Stopping), now, self.dt_s);
        st.header.tick = self.applied_tick;
        self.states.send(&st)?;
        self.last_state = st;
        Ok(())
    }
}
