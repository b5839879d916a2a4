//! The planner process: the fixed-rate control tick. Each tick it takes the operator's route
//! choices (a live route: a new curve version, published before the plan that uses it), the
//! newest operator command and servo state, advances the scheduler, publishes the plan (and
//! the curve and the route status to late subscribers), and stores its state for a restart.

use crate::{load_state, robot_status, Planner, Servos, STATE_CAPACITY_BYTES};
use iceoryx2::service::Service;
use pipesnake_runtime::clock::Ticker;
use pipesnake_runtime::slot::StateSlot;
use pipesnake_runtime::{Context, Error, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{HoldReason, ProcessKind, ProcessState, RouteVerdict};
use pipesnake_types::messages::{
    OperatorCommand, Plan, RouteChoice, RouteStatus, ServoState, TargetCurve,
};
use std::path::Path;

/// How many ticks the saved state may be behind what the servos already applied: one. The
/// planner stores its state into its slot ([`StateSlot`]) right after it publishes the plan, on
/// the tick; a kill between the two leaves the state of the tick before, and the restarted
/// planner sends that tick's plan again. Anything older was not kept (a slot that could not be
/// opened, a file removed under it) and is refused.
pub const RESUME_TOLERANCE_TICKS: u64 = 1;

/// How often the slot's file is checked to still be the one stored into, and a slot that could
/// not be kept is opened again, ns of wall time.
pub const SLOT_CHECK_PERIOD_NS: u64 = 1_000_000_000;

/// The tick of the joint targets the servos last applied, from the newest servo state on the
/// bus (its history; the servo loop publishes every 1.5 periods even while it holds): `None`
/// when no servo backend is running or none has applied targets yet (a fresh start).
fn acted_tick<S: Service>(
    servos: &mut Sub<ServoState, S>,
    period_ns: u64,
) -> Result<Option<u64>, Error> {
    let give_up = pipesnake_types::monotonic_ns() + 4 * period_ns.max(10_000_000);
    loop {
        if let Some(st) = servos.latest()? {
            return Ok((st.header.tick > 0).then_some(st.header.tick));
        }
        if pipesnake_types::monotonic_ns() > give_up {
            return Ok(None);
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// A restarted planner resumes only from a state at least as new as what the robot already did
/// (within `tolerance_ticks`: [`RESUME_TOLERANCE_TICKS`]). An older state (not kept: its slot
/// could not be opened, its file was removed) or none at all would replan from an earlier body
/// and jump it: refused, so the servos keep holding their safe state and the failure is named,
/// instead of driving on a stale plan.
pub fn check_resume(
    saved: Option<u64>,
    acted: Option<u64>,
    tolerance_ticks: u64,
    file: Option<&Path>,
) -> Result<(), Error> {
    let Some(acted) = acted else {
        return Ok(());
    };
    let file = file.map_or("no state_file configured".to_string(), |p| {
        p.display().to_string()
    });
    match saved {
        Some(t) if t + tolerance_ticks >= acted => Ok(()),
        Some(t) => Err(Error::Failed(format!(
            "the saved planner state ({file}) is at tick {t}, but the servos already applied tick {acted} \
             (more than {tolerance_ticks} tick(s) later): resuming from it would move the body back; \
             refusing (the servos hold their safe state)"
        ))),
        None => Err(Error::Failed(format!(
            "no usable saved planner state ({file}), but the servos already applied tick {acted}: \
             starting the route over would move the body; refusing (the servos hold their safe state)"
        ))),
    }
}

/// The planner's state slot at `path` (none configured: `None`); the error names the file.
fn open_slot(path: Option<&Path>) -> Result<Option<StateSlot>, String> {
    path.map(|p| StateSlot::open(p, STATE_CAPACITY_BYTES))
        .transpose()
}

/// The least wall-clock time servo state may be late before the robot counts as blind, ns.
/// On hardware (time scale 1) the deadline is 250 ms anyway; a simulator run 8× faster would
/// shrink it to 31 ms, which a busy 2-core machine's scheduling alone exceeds (seen with a
/// browser running beside a case-2 run). Running ahead of a slow backend is bounded separately,
/// by [`crate::MAX_LEAD_TICKS`].
pub const MIN_SERVO_DEADLINE_NS: u64 = 150_000_000;

/// The planner process.
pub struct PlannerProcess<S: Service> {
    planner: Planner,
    operator: Sub<OperatorCommand, S>,
    servos: Sub<ServoState, S>,
    plans: Pub<Plan, S>,
    curves: Pub<TargetCurve, S>,
    choices: Sub<RouteChoice, S>,
    route: Pub<RouteStatus, S>,
    /// When the route status was last published, ns (it is resent every second).
    route_sent_ns: u64,
    ticker: Ticker,
    deadline_ns: u64,
    /// Servo state older than this is blind: the operator's deadline, but never under
    /// [`MIN_SERVO_DEADLINE_NS`] of wall time.
    servo_deadline_ns: u64,
    /// The state slot, `None` while it cannot be kept (or none is configured).
    slot: Option<StateSlot>,
    state_file: Option<std::path::PathBuf>,
    /// The newest state's bytes (kept for their room).
    state: Vec<u8>,
    /// When the slot was last checked, ns.
    slot_checked_ns: u64,
    last_op: Option<(OperatorCommand, u64)>,
    last_servo: Option<(ServoState, u64)>,
    last_plan: Plan,
    faults: u64,
    /// The tick since which the state is not kept, and why.
    state_failing: Option<(u64, String)>,
    rate_hz: f64,
    scenario: String,
}

impl<S: Service> PlannerProcess<S> {
    /// The newest plan published.
    pub fn last_plan(&self) -> &Plan {
        &self.last_plan
    }

    /// Stores the state after the plan `msg` into the slot. Once a second the slot's file is
    /// checked to be still the one stored into, and a slot not kept is opened again. While the
    /// state is not kept every tick is a fault (the run fails on it), said once per stretch.
    fn keep_state(&mut self, msg: &Plan, now: u64) {
        if self.state_file.is_none() {
            return;
        }
        if now.saturating_sub(self.slot_checked_ns) >= SLOT_CHECK_PERIOD_NS {
            self.slot_checked_ns = now;
            if let Some(Err(e)) = self.slot.as_ref().map(StateSlot::check) {
                self.slot = None;
                self.not_kept(msg.header.tick, e);
            }
            if self.slot.is_none() {
                match open_slot(self.state_file.as_deref()) {
                    Ok(slot) => self.slot = slot,
                    Err(e) => self.not_kept(msg.header.tick, e),
                }
            }
        }
        let stored = match &mut self.slot {
            None => Err(None),
            Some(slot) => self
                .planner
                .encode_state(msg, &mut self.state)
                .map_err(|e| e.to_string())
                .and_then(|()| slot.store(msg.header.tick, &self.state))
                .map_err(Some),
        };
        match stored {
            Ok(()) => {
                if let Some((since, _)) = self.state_failing.take() {
                    tracing::warn!(
                        since,
                        tick = msg.header.tick,
                        "the planner state is kept again"
                    );
                }
            }
            Err(e) => {
                self.faults += 1;
                if let Some(e) = e {
                    self.not_kept(msg.header.tick, e);
                }
            }
        }
    }

    /// The state is not kept since `tick`, for `why`: said when that starts or changes.
    fn not_kept(&mut self, tick: u64, why: String) {
        match &mut self.state_failing {
            Some((_, e)) if *e == why => {}
            Some((_, e)) => {
                tracing::error!(tick, "the planner state is not kept: {why}");
                *e = why;
            }
            None => {
                tracing::error!(tick, "the planner state is no longer kept: {why}");
                self.state_failing = Some((tick, why));
            }
        }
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
        let mut servos = ctx.ipc.subscriber::<ServoState>(4)?;
        let acted = acted_tick(&mut servos, c.wall_period_ns())?;
        let resume = c
            .planner
            .state_file
            .as_ref()
            .and_then(|p| load_state(p, &scenario));
        check_resume(
            resume.as_ref().map(|r| r.plan.tick),
            acted,
            RESUME_TOLERANCE_TICKS,
            c.planner.state_file.as_deref(),
        )?;
        if let Some(r) = &resume {
            tracing::info!(
                tick = r.plan.tick,
                head_s_m = r.plan.head_s_m,
                fittings = r.fittings.len(),
                "resuming from the saved plan"
            );
        }
        let planner = Planner::new(c, &scenario, resume)?;
        // Opened once the state was judged: a refused one stays as it was, for the operator.
        let (slot, state_failing) = match open_slot(c.planner.state_file.as_deref()) {
            Ok(slot) => (slot, None),
            Err(e) => {
                tracing::error!("the planner state will not be kept: {e}");
                (None, Some((0, e)))
            }
        };
        let mut curves = ctx.ipc.publisher::<TargetCurve>()?;
        curves.send(&planner.curve_message())?;
        let mut route = ctx.ipc.publisher::<RouteStatus>()?;
        route.send(&planner.route_status())?;
        Ok(PlannerProcess {
            planner,
            operator: ctx.ipc.subscriber::<OperatorCommand>(4)?,
            servos,
            plans: ctx.ipc.publisher::<Plan>()?,
            curves,
            choices: ctx.ipc.subscriber::<RouteChoice>(16)?,
            route,
            route_sent_ns: pipesnake_types::monotonic_ns(),
            ticker: Ticker::new(c.wall_period_ns()),
            deadline_ns: c.wall_ns(c.planner.operator_deadline_s),
            servo_deadline_ns: c
                .wall_ns(c.planner.operator_deadline_s)
                .max(MIN_SERVO_DEADLINE_NS),
            slot,
            state_file: c.planner.state_file.clone(),
            state: Vec::with_capacity(STATE_CAPACITY_BYTES),
            slot_checked_ns: pipesnake_types::monotonic_ns(),
            last_op: None,
            last_servo: None,
            last_plan: Plan::default(),
            faults: 0,
            state_failing,
            rate_hz: c.rate_hz,
            scenario: scenario.scenario.name,
        })
    }

    fn ready(&self) -> String {
        format!("planning {} at {} Hz", self.scenario, self.rate_hz)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        let now = self.ticker.wait();
        // The operator's choices first: an accepted one is a new curve, sent before the plan
        // that names it (kinematics switches at that plan's tick).
        let mut judged = vec![];
        let planner = &mut self.planner;
        self.choices.drain(|c| judged.extend(planner.choose(c)))?;
        for status in &judged {
            match status.verdict() {
                Ok(RouteVerdict::Accepted) => {
                    tracing::info!(
                        fittings = status.known_fittings,
                        end_s_m = status.known_end_s_m,
                        curve_version = status.curve_version,
                        "route extended"
                    );
                    self.curves.send(&self.planner.curve_message())?;
                }
                v => tracing::warn!(verdict = ?v, "route choice refused: {}", status.reason()),
            }
        }
        if !judged.is_empty() || now.saturating_sub(self.route_sent_ns) >= 1_000_000_000 {
            self.route.send(&self.planner.route_status())?;
            self.route_sent_ns = now;
        }
        if let Some(c) = self.operator.latest()? {
            // Its age counts from when it was made (`origin_stamp_ns`): on this machine that is
            // when the input published it; carried from the station, the link's lower bound on
            // when the station sent it, so a command the link delivers late is never fresh.
            self.last_op = Some((c, c.header.origin_stamp_ns.min(now)));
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
        let tick = self.last_plan.header.tick;
        let robot = match &self.last_servo {
            None => robot_status(None, false, tick),
            Some((s, at)) => robot_status(
                Some(s),
                now.saturating_sub(*at) <= self.servo_deadline_ns,
                tick,
            ),
        };
        if let Err(why @ (HoldReason::ServosBlind | HoldReason::ServoShutdown)) = robot {
            // A fault, counted and named once per stretch.
            if self.last_plan.hold != why as u8 {
                self.faults += 1;
                let servo = self.last_servo.as_ref().and_then(|(s, _)| s.shut_down());
                tracing::error!(%why, servo = servo.map(|n| n.to_string()), "holding: the robot would drive blind");
            }
        }
        let servos = match &self.last_servo {
            None => Servos::Absent,
            Some((s, at)) if now.saturating_sub(*at) <= self.servo_deadline_ns && !s.blind() => {
                Servos::Fresh(s)
            }
            Some(_) => Servos::Late,
        };
        let mut msg = self.planner.tick(op, robot, servos);
        msg.deadline_ns = now;
        self.plans.send(&msg)?;
        self.curves.update_connections()?;
        self.keep_state(&msg, now);
        self.last_plan = msg;
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        Vitals {
            state: if self.state_failing.is_some() {
                ProcessState::Degraded
            } else {
                ProcessState::Running
            },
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restart_resumes_from_the_tick_before_and_refuses_one_further() {
        let f = Some(Path::new("/var/lib/pipesnake/planner.state"));
        assert!(check_resume(Some(100), None, 1, f).is_ok(), "a fresh start");
        assert!(check_resume(Some(100), Some(100), 1, f).is_ok());
        assert!(
            check_resume(Some(100), Some(101), 1, f).is_ok(),
            "killed before the store"
        );
        let e = check_resume(Some(100), Some(102), 1, f)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("tick 100") && e.contains("tick 102") && e.contains("more than 1 tick(s)"),
            "{e}"
        );
        let e = check_resume(None, Some(5), 1, f).unwrap_err().to_string();
        assert!(e.contains("no usable saved planner state"), "{e}");
    }
}
