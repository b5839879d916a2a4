//! The planner process: the fixed-rate control tick. Each tick it takes the newest operator
//! command and servo state, advances the scheduler, publishes the plan (and the curve to late
//! subscribers), and saves its state for a restart.

use crate::{load_state, robot_status, Planner};
use iceoryx2::service::Service;
use pipesnake_runtime::clock::Ticker;
use pipesnake_runtime::{Context, Error, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{HoldReason, ProcessKind, ProcessState};
use pipesnake_types::messages::{OperatorCommand, Plan, ServoState, TargetCurve};
use std::path::PathBuf;

/// The planner process.
pub struct PlannerProcess<S: Service> {
    planner: Planner,
    operator: Sub<OperatorCommand, S>,
    servos: Sub<ServoState, S>,
    plans: Pub<Plan, S>,
    curves: Pub<TargetCurve, S>,
    ticker: Ticker,
    deadline_ns: u64,
    state_file: Option<PathBuf>,
    last_op: Option<(OperatorCommand, u64)>,
    last_servo: Option<(ServoState, u64)>,
    last_plan: Plan,
    faults: u64,
    rate_hz: f64,
    scenario: String,
}

impl<S: Service> PlannerProcess<S> {
    /// The newest plan published.
    pub fn last_plan(&self) -> &Plan {
        &self.last_plan
    }
}

impl<S: Service> Process<S> for PlannerProcess<S> {
    const KIND: ProcessKind = ProcessKind::Planner;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let Some(path) = &c.scenario else {
            return Err(Error::Config(format!(
                "{}: field `scenario`: the planner needs a route; set it",
                ctx.config_path.display()
            )));
        };
        let scenario = pipesnake_types::scenario::Scenario::load(path, &c.robot)?;
        let resume = c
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
        let planner = Planner::new(c, &scenario, resume)?;
        let mut curves = ctx.ipc.publisher::<TargetCurve>()?;
        curves.send(&planner.curve_message())?;
        Ok(PlannerProcess {
            planner,
            operator: ctx.ipc.subscriber::<OperatorCommand>(4)?,
            servos: ctx.ipc.subscriber::<ServoState>(4)?,
            plans: ctx.ipc.publisher::<Plan>()?,
            curves,
            ticker: Ticker::new(c.wall_period_ns()),
            deadline_ns: c.wall_ns(c.planner.operator_deadline_s),
            state_file: c.planner.state_file.clone(),
            last_op: None,
            last_servo: None,
            last_plan: Plan::default(),
            faults: 0,
            rate_hz: c.rate_hz,
            scenario: scenario.scenario.name,
        })
    }

    fn ready(&self) -> String {
        format!("planning {} at {} Hz", self.scenario, self.rate_hz)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        let now = self.ticker.wait();
        if let Some(c) = self.operator.latest()? {
            self.last_op = Some((c, now));
        }
        if let Some(s) = self.servos.latest()? {
            self.last_servo = Some((s, now));
        }
        let fresh = |at: u64| now.saturating_sub(at) <= self.deadline_ns;
        let op = self
            .last_op
            .as_ref()
            .filter(|(_, at)| fresh(*at))
            .map(|(c, _)| c);
        let robot = match &self.last_servo {
            None => robot_status(None, false),
            Some((s, at)) => robot_status(Some(s), fresh(*at)),
        };
        if let Err(why @ (HoldReason::ServosBlind | HoldReason::ServoShutdown)) = robot {
            // A fault, counted and named once per stretch.
            if self.last_plan.hold != why as u8 {
                self.faults += 1;
                let servo = self.last_servo.as_ref().and_then(|(s, _)| s.shut_down());
                tracing::error!(%why, servo = servo.map(|n| n.to_string()), "holding: the robot would drive blind");
            }
        }
        let mut msg = self.planner.tick(op, robot);
        msg.deadline_ns = now;
        self.plans.send(&msg)?;
        self.curves.update_connections()?;
        if let Some(path) = &self.state_file {
            if let Err(e) = self.planner.save(path, &msg) {
                self.faults += 1;
                tracing::warn!("{e}");
            }
        }
        self.last_plan = msg;
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        Vitals {
            state: ProcessState::Running,
            faults: self.faults,
            input_gaps: self.operator.gaps,
            input_received: self.operator.received,
            tick: self.last_plan.header.tick,
        }
    }

    fn status(&self) -> Option<String> {
        let hold = HoldReason::try_from(self.last_plan.hold).unwrap_or_default();
        Some(format!(
            "tick {} s_h {:.3} m hold: {hold}",
            self.last_plan.header.tick, self.last_plan.head_s_m
        ))
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        tracing::info!(overruns = self.ticker.overruns, "planner stopping");
        Ok(())
    }
}
