//! The planner process: the fixed-rate control tick. Each tick it takes the operator's route
//! choices (a live route: a new curve version, published before the plan that uses it), the
//! newest operator command and servo state, advances the scheduler, publishes the plan (and
//! the curve and the route status to late subscribers), and saves its state for a restart.

use crate::{load_state, robot_status, Planner, Servos};
use iceoryx2::service::Service;
use pipesnake_runtime::clock::Ticker;
use pipesnake_runtime::saver::StateSaver;
use pipesnake_runtime::{Context, Error, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{HoldReason, ProcessKind, ProcessState, RouteVerdict};
use pipesnake_types::messages::{
    OperatorCommand, Plan, RouteChoice, RouteStatus, ServoState, TargetCurve,
};
use std::path::Path;

/// Saved state this far behind what the robot already did, in wall time, is still resumed from:
/// the planner saves after it publishes, off the tick (its [`StateSaver`]), so a kill leaves the
/// file a little behind — a tick or two, more while the writer thread waits for a CPU on a
/// loaded machine (seen: 4 ticks, 10 ms, a simulator at 4x beside other runs on 2 cores). Wall
/// time, because that lag is the writer's scheduling: on the robot (100 Hz, time scale 1) it is
/// 3 ticks, 3 mm of head travel at 0.1 m/s. A file further behind (a disk that stalled or fails)
/// is refused.
pub const RESUME_TOLERANCE_NS: u64 = 30_000_000;

/// [`RESUME_TOLERANCE_NS`] in ticks of `wall_period_ns`, at least 2.
pub fn resume_tolerance_ticks(wall_period_ns: u64) -> u64 {
    RESUME_TOLERANCE_NS.div_ceil(wall_period_ns.max(1)).max(2)
}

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
/// (within `tolerance_ticks`: [`resume_tolerance_ticks`]). An older file (its writes failed: a full disk) or none at
/// all would replan from an earlier body and jump it: refused, so the servos keep holding their
/// safe state and the failure is named, instead of driving on a stale plan.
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
             (more than {tolerance_ticks} ticks later): resuming from it would move the body back; \
             refusing (the servos hold their safe state)"
        ))),
        None => Err(Error::Failed(format!(
            "no usable saved planner state ({file}), but the servos already applied tick {acted}: \
             starting the route over would move the body; refusing (the servos hold their safe state)"
        ))),
    }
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
    saver: Option<StateSaver>,
    last_op: Option<(OperatorCommand, u64)>,
    last_servo: Option<(ServoState, u64)>,
    last_plan: Plan,
    faults: u64,
    /// The tick since which saving the state fails (as the saver last reported it).
    state_failing: Option<u64>,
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
            resume_tolerance_ticks(c.wall_period_ns()),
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
            saver: StateSaver::configured(c.planner.state_file.as_deref())?,
            last_op: None,
            last_servo: None,
            last_plan: Plan::default(),
            faults: 0,
            state_failing: None,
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
        if let Some(saver) = &self.saver {
            match self.planner.state_bytes(&msg) {
                Ok(bytes) => saver.offer(msg.header.tick, bytes),
                Err(e) => {
                    self.faults += 1;
                    tracing::error!(
                        tick = msg.header.tick,
                        "the planner state cannot be encoded: {e}"
                    );
                }
            }
            match saver.status().failing {
                Some((since, e)) => {
                    // Counted every tick (the run fails on it), said once per stretch.
                    self.faults += 1;
                    if self.state_failing.is_none() {
                        tracing::error!(since, "the planner state is no longer saved: {e}");
                    }
                    self.state_failing = Some(since);
                }
                None => {
                    if let Some(since) = self.state_failing.take() {
                        tracing::warn!(
                            since,
                            tick = msg.header.tick,
                            "the planner state is saved again"
                        );
                    }
                }
            }
        }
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
    fn a_restart_resumes_from_a_file_a_few_ticks_behind_and_refuses_one_further() {
        // 100 Hz on the robot: 3 ticks; a simulator at 4x: 12; a slow rate: never under 2.
        assert_eq!(resume_tolerance_ticks(10_000_000), 3);
        assert_eq!(resume_tolerance_ticks(2_500_000), 12);
        assert_eq!(resume_tolerance_ticks(1_000_000_000), 2);
        let f = Some(Path::new("/var/lib/pipesnake/planner.state"));
        assert!(check_resume(Some(100), None, 3, f).is_ok(), "a fresh start");
        assert!(check_resume(Some(100), Some(103), 3, f).is_ok());
        let e = check_resume(Some(100), Some(104), 3, f)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("tick 100") && e.contains("tick 104") && e.contains("more than 3 ticks"),
            "{e}"
        );
        let e = check_resume(None, Some(5), 3, f).unwrap_err().to_string();
        assert!(e.contains("no usable saved planner state"), "{e}");
    }
}
