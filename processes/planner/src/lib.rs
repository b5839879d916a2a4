//! The planner's logic: turns the operator's latest command into the next plan (Section 5.2) at
//! the fixed control rate, with the safety rules the scheduler itself does not know about — a
//! stale operator, a released dead-man button, a latched emergency stop or a robot in its safe
//! state all count as a zero command — and the state file from which a restarted planner resumes
//! exactly where it was. With the position loop on (`[planner.position_loop] enabled`, or the
//! operator's switch in the command, which overrides it) it also runs the loop
//! (`pipesnake_control::position`): the newest servo state's joint angles and wheel odometry,
//! against the plan their targets came from, give the body's lag behind the plan, and the loop's
//! ω_add goes on top of the operator's (or s_h waits for the body). Switched off, the loop
//! forgets its estimate and integral: switched on again it starts over from a posture fix.

#![warn(missing_docs)]

pub mod live;
pub mod process;

use pipesnake_control::fit::{scheduler_step, Fit, FitOn};
use pipesnake_control::position::{
    Estimate, Estimator, LoopParams, LoopState, Measured, PositionLoop, Source,
};
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{DesignedRoute, Fitting, Route};
use pipesnake_control::scheduler::{self, Mode, Operator, SchedulerParams};
use pipesnake_control::shift::ShiftMethod;
use pipesnake_control::{MAX_SEGMENTS, MAX_UNITS};
use pipesnake_runtime::Error;
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::{
    LoopLost, LoopSwitch, OperatorCommand, Plan, PositionReport, RouteChoice, RouteStatus,
    RouteVerdict, ServoState, TargetCurve,
};
use pipesnake_types::scenario::LoadedScenario;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use pipesnake_types::codes::HoldReason as Hold;

/// The planner: scheduler state plus the rules around it.
pub struct Planner {
    robot: RobotParams,
    /// The route as the planner knows it (with a live route, the fittings chosen so far).
    route: Route,
    /// The scenario's whole route: the pipe. A run finishes only once the known route is it.
    pipe: Vec<Fitting>,
    /// The route status: what is known, and the verdict on the operator's last choice.
    status: RouteStatus,
    designed: DesignedRoute,
    params: SchedulerParams,
    /// The fit kinematics computes by (its walk decides when a module has left a bend).
    fit: Fit,
    plan: scheduler::Plan,
    curve_version: u32,
    estop_latched: bool,
    max_head_speed_m_s: f64,
    /// Why the last tick held, for status lines.
    pub last_hold: Hold,
    /// The position loop's state (kept warm only while it is on).
    position: Position,
    /// `[planner.position_loop] enabled`: whether the loop is on while the operator's switch
    /// says "as configured".
    loop_configured: bool,
    /// The operator's switch in force (the last fresh command's).
    switch: LoopSwitch,
    /// Whether the loop is on this tick.
    loop_on: bool,
    /// An operator command with an unknown switch code was seen (said once).
    bad_switch_seen: bool,
    /// How the body is moved (`[planner] shift`).
    shift: ShiftMethod,
    /// Link-wise: the slide d along the backbone, m, and its rate over the last tick, m/s.
    shift_m: f64,
    shift_rate_m_s: f64,
}

/// Plans kept for the position loop, by tick: the servo state names the tick of the targets it
/// applied, one or two ticks back (and up to [`MAX_LEAD_TICKS`] on a slow backend).
const PLAN_HISTORY: usize = 16;

/// The position loop's state in the planner.
struct Position {
    params: LoopParams,
    resolution_rad: f64,
    estimator: Estimator,
    control: PositionLoop,
    /// The newest estimate and the servo state's tick and stamp it came from.
    estimate: Option<(Estimate, u64, u64)>,
    history: [Option<scheduler::Plan>; PLAN_HISTORY],
    /// The stuck odometry wheels last reported.
    stuck_wheels: u32,
}

/// The servo state the position loop sees this tick.
#[derive(Debug, Clone, Copy)]
pub enum Servos<'a> {
    /// None has arrived.
    Absent,
    /// The newest is late or the servos are blind.
    Late,
    /// The newest, within its deadline.
    Fresh(&'a ServoState),
}

/// What a record of the state slot holds.
#[derive(Debug, Deserialize)]
struct SavedState {
    route_end_s_m: f64,
    segments: usize,
    plan: Plan,
    /// The fittings known (a live route's choices); absent in a file of a whole-route run
    /// written before live routes: the scenario's initially known ones.
    #[serde(default)]
    fittings: Vec<Fitting>,
}

/// Where a restarted planner resumes: the plan, and the route it knew (a live route's choices).
#[derive(Debug, Clone)]
pub struct Resume {
    /// The last plan.
    pub plan: scheduler::Plan,
    /// The fittings known then, entrance first.
    pub fittings: Vec<Fitting>,
    /// The curve version they were published as.
    pub curve_version: u32,
    /// The link-wise shift's slide then, m (0 module-wise).
    pub shift_m: f64,
}

/// How many ticks the plan may run ahead of the targets the servos last applied (planner →
/// kinematics → servos takes one or two): beyond, the plan waits for the body. A backend that
/// died then leaves the plan at most this far ahead of the body, not a whole deadline's travel.
pub const MAX_LEAD_TICKS: u64 = 5;

/// What the servos allow this tick, from the newest servo state (`None`: none has arrived yet)
/// and whether it is within its deadline: moving needs fresh state, most servos answering,
/// none shut down and the backend out of its safe state. Blind and shut-down servos are
/// faults (the run fails); a backend in its safe state, or not yet reporting, is waited for.
pub fn robot_status(servo: Option<&ServoState>, fresh: bool, plan_tick: u64) -> Result<(), Hold> {
    match servo {
        None => Err(Hold::RobotSafe),
        Some(_) if !fresh => Err(Hold::ServosBlind),
        Some(s) if s.blind() => Err(Hold::ServosBlind),
        Some(s) if s.shut_down().is_some() => Err(Hold::ServoShutdown),
        Some(s) if s.safe_state != 0 => Err(Hold::RobotSafe),
        Some(s) if s.header.tick > 0 && plan_tick > s.header.tick + MAX_LEAD_TICKS => {
            Err(Hold::RobotBehind)
        }
        Some(_) => Ok(()),
    }
}

impl Planner {
    /// A planner for `scenario` under `config`, resuming from `resume` when given. With a live
    /// route it knows the fittings in sight at the start (or those it knew when it stopped).
    pub fn new(
        config: &StackConfig,
        scenario: &LoadedScenario,
        resume: Option<Resume>,
    ) -> Result<Planner, Error> {
        let robot = scenario.robot;
        let pipe = scenario.scenario.route.fittings.clone();
        let mut route = scenario.scenario.route.clone();
        match &resume {
            Some(r) => route.fittings = r.fittings.clone(),
            None => route.fittings.truncate(scenario.initially_known()),
        }
        let designed = if route.fittings == pipe {
            scenario.designed.clone()
        } else {
            route.design(&robot).map_err(|e| {
                Error::Config(format!(
                    "the known route ({} fittings): {e}",
                    route.fittings.len()
                ))
            })?
        };
        let curve_version = resume.as_ref().map_or(1, |r| r.curve_version);
        let shift_m = match config.planner.shift {
            ShiftMethod::LinkWise => resume.as_ref().map_or(0.0, |r| r.shift_m),
            ShiftMethod::ModuleWise => 0.0,
        };
        let resume = resume.map(|r| r.plan);
        let params = config.planner.scheduler(&robot, &designed, config.dt_s());
        let plan = match resume {
            Some(p) => {
                if p.modules != robot.modules {
                    return Err(Error::Failed(format!(
                        "the saved plan has {} modules, the robot {}",
                        p.modules, robot.modules
                    )));
                }
                p
            }
            None => scheduler::Plan::initial(
                &params,
                &designed.regions,
                scenario.scenario.start.head_s_m,
            )
            .map_err(Error::config)?,
        };
        let mut status = RouteStatus {
            known_fittings: route.fittings.len() as u32,
            curve_version,
            known_end_s_m: designed.end_s_m,
            live: scenario.scenario.live_route.is_some() as u8,
            ..Default::default()
        };
        status.header.tick = plan.tick;
        Ok(Planner {
            robot,
            route,
            pipe,
            status,
            designed,
            params,
            plan,
            curve_version,
            estop_latched: false,
            max_head_speed_m_s: config.planner.max_head_speed_m_s,
            fit: config.kinematics.fit,
            last_hold: Hold::None,
            loop_configured: config.planner.position_loop.enabled,
            switch: LoopSwitch::Config,
            loop_on: config.planner.position_loop.enabled,
            bad_switch_seen: false,
            shift: config.planner.shift,
            shift_m,
            shift_rate_m_s: 0.0,
            position: {
                let c = &config.planner.position_loop;
                Position {
                    params: LoopParams {
                        proportional_per_s: c.proportional_per_s,
                        integral_per_s2: c.integral_per_s2,
                        max_omega_add_rad_s: c.max_omega_add_rad_s,
                        hold_lag_m: c.hold_lag_m,
                        resume_lag_m: c.resume_lag_m,
                        wheel_radius_m: robot.wheel_radius_m,
                    },
                    // The servos' resolution (the MX-64's 4096 ticks a turn, as the simulator's).
                    resolution_rad: std::f64::consts::TAU / config.simulator.ticks_per_turn as f64,
                    estimator: Estimator::default(),
                    control: PositionLoop::default(),
                    estimate: None,
                    history: [None; PLAN_HISTORY],
                    stuck_wheels: 0,
                }
            },
        })
    }

    /// Takes the operator's switch from `op` (a stale operator leaves the last one in force) and
    /// turns the loop on or off; off, it forgets its estimate and integral.
    fn switch_loop(&mut self, op: Option<&OperatorCommand>) {
        if let Some(c) = op {
            self.switch = match LoopSwitch::from_u8(c.position_loop) {
                Some(s) => s,
                None => {
                    if !self.bad_switch_seen {
                        self.bad_switch_seen = true;
                        tracing::error!(
                            code = c.position_loop,
                            seq = c.header.seq,
                            "operator command: position_loop is not a switch (0 config, 1 on, 2 off); the loop is off"
                        );
                    }
                    LoopSwitch::Off
                }
            };
        }
        // The link-wise shift has no module-wise plan for the loop to estimate against.
        let on = self.switch.on(self.loop_configured) && self.shift == ShiftMethod::ModuleWise;
        if on != self.loop_on {
            tracing::info!(on, switch = ?self.switch, "position loop switched");
            if !on {
                let pos = &mut self.position;
                pos.estimator = Estimator::default();
                pos.control = PositionLoop::default();
                pos.estimate = None;
            }
            self.loop_on = on;
        }
    }

    /// The position loop's step for this tick on `servos`, the head moving at `head_speed_m_s`
    /// (the last tick's rate: what the scheduler let it do, transitions included): its ω_add,
    /// whether s_h waits, and the report (the operator's ω_add `operator_rad_s` recorded beside).
    /// A robot held for another reason (`moving` false) still updates the estimate (and starts
    /// it over when the servos went late), but the loop does not act or integrate.
    fn position_step(
        &mut self,
        servos: Servos<'_>,
        head_speed_m_s: f64,
        operator_rad_s: f64,
        moving: bool,
    ) -> (f64, bool, PositionReport) {
        let mut report = PositionReport {
            omega_add_operator_rad_s: operator_rad_s,
            switch: self.switch as u8,
            ..Default::default()
        };
        if !self.loop_on {
            report.state = LoopState::Off as u8;
            return (0.0, false, report);
        }
        let pos = &mut self.position;
        let lost = |why: LoopLost, report: &mut PositionReport| {
            report.state = LoopState::Lost as u8;
            report.lost = why as u8;
        };
        let s = match servos {
            Servos::Absent => {
                lost(LoopLost::NoServoState, &mut report);
                return (0.0, false, report);
            }
            Servos::Late => {
                // Not continuous with what comes next: start the estimate over.
                pos.estimator.reset();
                pos.estimate = None;
                lost(LoopLost::ServosBlind, &mut report);
                return (0.0, false, report);
            }
            Servos::Fresh(s) => s,
        };
        let (tick, stamp) = (s.header.tick, s.header.stamp_ns);
        report.servo_tick = tick;
        report.servo_stamp_ns = stamp;
        // One estimate per servo state (the servo loop may run slower than the plan).
        if pos
            .estimate
            .is_none_or(|(_, t, st)| (t, st) != (tick, stamp))
        {
            let Some(plan) =
                pos.history[(tick % PLAN_HISTORY as u64) as usize].filter(|p| p.tick == tick)
            else {
                lost(LoopLost::NoPlan, &mut report);
                return (0.0, false, report);
            };
            let n = self.robot.units();
            let (mut yaw, mut pitch, mut wheel) =
                ([0.0; MAX_UNITS], [0.0; MAX_UNITS], [0.0; MAX_UNITS]);
            for u in 0..n {
                yaw[u] = s.yaw[u].position_rad;
                pitch[u] = s.pitch[u].position_rad;
                wheel[u] = s.wheel[u].position_rad;
            }
            let e = pos.estimator.update(
                self.fit,
                &self.designed.curve,
                self.designed.contact(),
                &self.robot,
                &Measured {
                    plan: &plan,
                    yaw_rad: &yaw[..n],
                    pitch_rad: &pitch[..n - 1],
                    wheel_rad: &wheel[..n],
                    resolution_rad: pos.resolution_rad,
                },
            );
            pos.estimate = Some((e, tick, stamp));
        }
        let (e, _, _) = pos.estimate.expect("set above");
        report.plan_head_s_m = e.plan_head_s_m;
        report.lag_m = e.lag_m;
        report.sigma_m = e.sigma_m;
        report.residual_rad = e.residual_rad;
        report.slip_ratio = e.slip_ratio;
        report.source = e.source as u8;
        report.stuck_wheels = e.stuck_wheels;
        if e.stuck_wheels != pos.stuck_wheels {
            // Said when it starts and when it clears (a fault the run counts in its plans).
            let axles: Vec<u32> = (0..32)
                .filter(|a| e.stuck_wheels & (1 << a) != 0)
                .map(|a| a + 1)
                .collect();
            if e.stuck_wheels != 0 {
                tracing::error!(
                    ?axles,
                    "position loop lost: odometry wheel(s) do not roll as commanded (stuck)"
                );
            } else {
                tracing::warn!("position loop: the odometry wheels roll as commanded again");
            }
            pos.stuck_wheels = e.stuck_wheels;
        }
        if e.stuck_wheels != 0 {
            report.lost = LoopLost::WheelStuck as u8;
        } else if e.source == Source::None {
            report.lost = LoopLost::NoEstimate as u8;
        }
        if !moving {
            report.state = if e.source == Source::None {
                LoopState::Lost
            } else {
                LoopState::Off
            } as u8;
            return (0.0, false, report);
        }
        let out = pos
            .control
            .step(&pos.params, &e, head_speed_m_s, self.params.dt_s);
        report.state = out.state as u8;
        report.omega_add_auto_rad_s = out.omega_add_rad_s;
        (out.omega_add_rad_s, out.hold_head, report)
    }

    /// The curve message to publish.
    pub fn curve_message(&self) -> TargetCurve {
        TargetCurve::from_control(
            self.curve_version,
            &self.designed.curve,
            &self.designed.regions,
            self.designed.end_s_m,
            self.designed.contact(),
        )
    }

    /// The scheduler state.
    pub fn plan(&self) -> &scheduler::Plan {
        &self.plan
    }

    /// The designed route.
    pub fn designed(&self) -> &DesignedRoute {
        &self.designed
    }

    /// One control tick. `op` is the newest operator command if it is fresh; `robot` is what
    /// the servos allow ([`robot_status`]): `Err(reason)` holds the head wherever the operator
    /// would move it.
    /// `servos` is what the position loop sees (ignored when it is off).
    pub fn tick(
        &mut self,
        op: Option<&OperatorCommand>,
        robot: Result<(), Hold>,
        servos: Servos<'_>,
    ) -> Plan {
        let robot_ready = robot.is_ok();
        self.switch_loop(op);
        let mut report = PositionReport::default();
        let (command, hold) = match op {
            None => (Operator::default(), Hold::OperatorStale),
            Some(c) => {
                if c.estop != 0 {
                    self.estop_latched = true;
                } else if self.estop_latched && c.enable == 0 {
                    // Released only once both the stop and the dead-man button are let go.
                    self.estop_latched = false;
                }
                if self.estop_latched {
                    (Operator::default(), Hold::EStop)
                } else if c.enable == 0 {
                    (Operator::default(), Hold::NotEnabled)
                } else if let Err(why) = robot {
                    (Operator::default(), why)
                } else {
                    let v = c
                        .head_speed_m_s
                        .clamp(-self.max_head_speed_m_s, self.max_head_speed_m_s);
                    // Only a robot that moves has a loop to close.
                    let (auto_rad_s, wait, r) = self.position_step(
                        servos,
                        self.plan.head_rate_m_s,
                        c.omega_add_rad_s,
                        true,
                    );
                    report = r;
                    (
                        Operator {
                            head_speed_m_s: if wait { 0.0 } else { v },
                            omega_add_rad_s: c.omega_add_rad_s + auto_rad_s,
                        },
                        Hold::None,
                    )
                }
            }
        };
        // At the end of the route known so far, the head waits for the next choice (the
        // scheduler clamps it there): said, so the operator knows why the robot stands.
        let hold = if hold == Hold::None
            && command.head_speed_m_s > 0.0
            && self.route.fittings != self.pipe
            && self.plan.head_s_m >= self.designed.end_s_m - 1e-9
        {
            Hold::RouteEnd
        } else {
            hold
        };
        self.last_hold = hold;
        if hold != Hold::None && hold != Hold::RouteEnd {
            report = self.position_step(servos, 0.0, 0.0, false).2;
        }
        let on = FitOn {
            fit: self.fit,
            curve: &self.designed.curve,
            contact: self.designed.contact(),
        };
        self.plan = match self.shift {
            ShiftMethod::ModuleWise => scheduler_step(
                on,
                &self.robot,
                &self.plan,
                &command,
                &self.designed.regions,
                &self.params,
            ),
            ShiftMethod::LinkWise => {
                // The starting plan carried on unmoved; the body slides along it, never back
                // past where it started (behind the starting tail the backbone is straight).
                let step = (command.head_speed_m_s * self.plan.dt_s).max(-self.shift_m);
                self.shift_m += step;
                self.shift_rate_m_s = step / self.plan.dt_s;
                pipesnake_control::shift::still(&self.plan, command.omega_add_rad_s)
            }
        };
        self.position.history[(self.plan.tick % PLAN_HISTORY as u64) as usize] = Some(self.plan);
        let mut msg = Plan::default();
        msg.set_from_control(&self.plan);
        msg.position = report;
        msg.header.origin_stamp_ns = op.map(|c| c.header.origin_stamp_ns).unwrap_or(0);
        msg.curve_version = self.curve_version;
        msg.regions_total = self.designed.regions.as_slice().len() as u32;
        msg.regions_passed = self
            .plan
            .regions_passed(&self.designed.regions, self.robot.link_length_m)
            as u32;
        msg.estop = self.estop_latched as u8;
        msg.operator_fresh = op.is_some() as u8;
        msg.operator_seq = op.map(|c| c.header.seq).unwrap_or(0);
        msg.hold = hold as u8;
        msg.robot_ready = robot_ready as u8;
        msg.method = self.shift as u8;
        msg.shift_m = self.shift_m;
        msg.shift_rate_m_s = self.shift_rate_m_s;
        msg.finished = (self.plan.head_s_m >= self.designed.end_s_m - 1e-9
            && self.plan.mode[..self.plan.modules]
                .iter()
                .all(|m| *m == Mode::AntiSlip)
            && msg.regions_passed == msg.regions_total
            && self.route.fittings == self.pipe) as u8;
        msg
    }

    /// The fittings the planner knows, entrance first.
    pub fn known_fittings(&self) -> &[Fitting] {
        &self.route.fittings
    }

    /// The route status: what is known, and the verdict on the last choice.
    pub fn route_status(&self) -> RouteStatus {
        self.status
    }

    /// Takes the operator's choice of a fitting, before the next tick: the new route status
    /// when it was judged (accepted: a new curve version, [`Planner::curve_message`]), `None`
    /// when there was nothing to judge (only a selection, a resend of a fitting already known,
    /// or of a refusal that stands).
    pub fn choose(&mut self, c: &RouteChoice) -> Option<RouteStatus> {
        if c.confirmed == 0 {
            return None;
        }
        let index = c.index as usize;
        let fitting = c.fitting();
        if let Ok(f) = &fitting {
            if self.route.fittings.get(index) == Some(f) {
                return None;
            }
        }
        let verdict = match fitting {
            Err(e) => Err((RouteVerdict::Unbraceable, format!("fitting {index}: {e}"))),
            Ok(f) => live::judge(
                &self.route,
                &self.designed,
                &self.robot,
                &self.plan,
                index,
                f,
            ),
        };
        let mut status = self.status;
        status.choice_stamp_ns = c.header.stamp_ns;
        status.header.tick = self.plan.tick + 1;
        match verdict {
            Ok((route, designed)) => {
                self.params.head_max_s_m = designed.end_s_m;
                self.route = route;
                self.designed = designed;
                self.curve_version += 1;
                status.verdict = RouteVerdict::Accepted as u8;
                status.set_reason("");
                status.known_fittings = self.route.fittings.len() as u32;
                status.curve_version = self.curve_version;
                status.known_end_s_m = self.designed.end_s_m;
            }
            Err((v, why)) => {
                if self.status.verdict == v as u8 && self.status.reason() == why {
                    return None;
                }
                status.verdict = v as u8;
                status.set_reason(&why);
            }
        }
        self.status = status;
        Some(status)
    }

    /// The resumable state after the plan `msg`, as a record of the planner's state slot holds
    /// it (JSON), into `out` (cleared first; no allocation once it has the room).
    pub fn encode_state(&self, msg: &Plan, out: &mut Vec<u8>) -> Result<(), Error> {
        out.clear();
        let state = SavedStateRef {
            route_end_s_m: self.designed.end_s_m,
            segments: self.designed.curve.segments().len(),
            plan: msg,
            fittings: &self.route.fittings,
        };
        serde_json::to_writer(&mut *out, &state).map_err(Error::failed)
    }
}

/// Room for the planner's state in a record of its slot, bytes: the plan as JSON (a number is
/// at most 24 characters per 8-byte field: four times the message's size) and as many fittings
/// as the curve has room for segments, each at most [`FITTING_STATE_BYTES`] (a test encodes
/// the largest such state).
pub const STATE_CAPACITY_BYTES: usize =
    4 * std::mem::size_of::<Plan>() + MAX_SEGMENTS * FITTING_STATE_BYTES + 1024;

/// Room for one fitting in [`STATE_CAPACITY_BYTES`]: its variant's name, at most 8 numbers of
/// 24 characters and their field names.
pub const FITTING_STATE_BYTES: usize = 512;

/// [`SavedState`] as it is written, borrowing what it holds.
#[derive(Serialize)]
struct SavedStateRef<'a> {
    route_end_s_m: f64,
    segments: usize,
    plan: &'a Plan,
    fittings: &'a [Fitting],
}

/// Reads the planner's state slot ([`Planner::encode_state`] records) for this scenario; `None`
/// if there is none or it belongs to another route (said in the log). A live route's record
/// holds the fittings chosen so far: they must begin with the scenario's initially known ones
/// and design to the curve the record names.
pub fn load_state(path: &Path, scenario: &LoadedScenario) -> Option<Resume> {
    let ignore = |why: String| {
        tracing::warn!("ignoring the planner state {}: {why}", path.display());
        None
    };
    let bytes = match pipesnake_runtime::slot::load(path) {
        Ok(Some((_, bytes))) => bytes,
        Ok(None) => return None,
        Err(e) => return ignore(e),
    };
    let state: SavedState = match serde_json::from_slice(&bytes) {
        Ok(s) => s,
        Err(e) => return ignore(e.to_string()),
    };
    let known = scenario.initially_known();
    let fittings = if state.fittings.is_empty() {
        scenario.scenario.route.fittings[..known].to_vec()
    } else {
        state.fittings
    };
    if fittings.len() < known || fittings[..known] != scenario.scenario.route.fittings[..known] {
        return ignore("it is for another route".into());
    }
    let mut route = scenario.scenario.route.clone();
    route.fittings = fittings;
    let designed = match route.design(&scenario.robot) {
        Ok(d) => d,
        Err(e) => return ignore(format!("its route: {e}")),
    };
    if state.route_end_s_m != designed.end_s_m || state.segments != designed.curve.segments().len()
    {
        return ignore("it is for another route".into());
    }
    match state.plan.to_control() {
        Ok(plan) => Some(Resume {
            plan,
            fittings: route.fittings,
            curve_version: state.plan.curve_version.max(1),
            shift_m: state.plan.shift_m,
        }),
        Err(e) => ignore(e),
    }
}

#[cfg(test)]
mod robot_status_tests {
    use super::*;
    use pipesnake_types::messages::ServoReading;

    /// Every servo of an 11-unit robot present, torque on, answering; applied `tick`.
    pub(super) fn state(tick: u64) -> ServoState {
        let r = ServoReading {
            present: 1,
            torque_on: 1,
            ..Default::default()
        };
        let mut s = ServoState {
            units: 11,
            yaw: [r; pipesnake_control::MAX_UNITS],
            pitch: [r; pipesnake_control::MAX_UNITS],
            wheel: [r; pipesnake_control::MAX_UNITS],
            ..Default::default()
        };
        s.header.tick = tick;
        s
    }

    #[test]
    fn the_robot_allows_moving_only_fresh_answering_and_keeping_up() {
        let ok = state(100);
        assert_eq!(
            robot_status(None, false, 0),
            Err(Hold::RobotSafe),
            "waiting for a backend"
        );
        assert_eq!(robot_status(Some(&ok), true, 101), Ok(()));
        assert_eq!(
            robot_status(Some(&ok), false, 101),
            Err(Hold::ServosBlind),
            "late state"
        );
        assert_eq!(robot_status(Some(&ok), true, 100 + MAX_LEAD_TICKS), Ok(()));
        assert_eq!(
            robot_status(Some(&ok), true, 101 + MAX_LEAD_TICKS),
            Err(Hold::RobotBehind)
        );
        let mut stale = ok;
        for u in 0..6 {
            stale.yaw[u].stale = 1;
            stale.pitch[u].stale = 1;
            stale.wheel[u + 1].stale = 1;
        }
        assert!(stale.blind(), "18 of 31 stale");
        assert_eq!(
            robot_status(Some(&stale), true, 101),
            Err(Hold::ServosBlind)
        );
        let mut one = ok;
        one.yaw[3].stale = 1;
        assert_eq!(
            robot_status(Some(&one), true, 101),
            Ok(()),
            "one stale servo is degraded, not blind"
        );
        let mut down = ok;
        down.pitch[2].torque_on = 0;
        assert_eq!(
            robot_status(Some(&down), true, 101),
            Err(Hold::ServoShutdown)
        );
        assert_eq!(
            down.shut_down().map(|n| n.to_string()).as_deref(),
            Some("pitch 3")
        );
        let mut safe = ok;
        safe.safe_state = 1;
        assert_eq!(robot_status(Some(&safe), true, 101), Err(Hold::RobotSafe));
    }
}

#[cfg(test)]
mod position_loop_tests {
    use super::*;
    use pipesnake_control::joints::targets;
    use pipesnake_types::scenario::Scenario;

    /// A servo state at `plan`'s tick whose joints read the posture of a body `lag_m` behind it.
    fn state(planner: &Planner, lag_m: f64, stamp_ns: u64) -> ServoState {
        let d = planner.designed();
        let mut at = *planner.plan();
        at.head_s_m -= lag_m;
        let t = targets(
            Fit::Paper,
            &d.curve,
            d.contact(),
            &at,
            &RobotParams::default(),
        );
        let mut s = super::robot_status_tests::state(planner.plan().tick);
        for u in 0..11 {
            s.yaw[u].position_rad = t.yaw_rad[u];
            s.pitch[u].position_rad = t.pitch_rad[u];
        }
        s.header.stamp_ns = stamp_ns;
        s
    }

    /// A planner for case 1 with the position loop configured `enabled`.
    fn case1_planner(enabled: bool) -> Planner {
        let mut config = StackConfig::default();
        config.planner.position_loop.enabled = enabled;
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/scenarios/case1.toml");
        let scenario = Scenario::load(&path, &config.robot).unwrap();
        Planner::new(&config, &scenario, None).unwrap()
    }

    #[test]
    fn the_loop_acts_on_a_fresh_posture_and_backs_off_when_the_servos_go_blind() {
        let mut planner = case1_planner(true);
        let op = OperatorCommand {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.1,
            enable: 1,
            ..Default::default()
        };
        // No servo state yet: lost, and it says why; only the operator's ω_add.
        let plan = planner.tick(Some(&op), Ok(()), Servos::Absent);
        assert_eq!(plan.position.state, LoopState::Lost as u8);
        assert_eq!(plan.position.lost, LoopLost::NoServoState as u8);
        assert_eq!(plan.omega_add_rad_s, 0.1);
        // Into the elbow (s_h 2.3 m: module 1 in normal mode in the bend), then a body 20 mm
        // behind: a posture fix, ω_add added.
        while planner.plan().head_s_m < 2.3 {
            planner.tick(Some(&op), Ok(()), Servos::Absent);
        }
        let behind = state(&planner, 0.02, 7);
        let plan = planner.tick(Some(&op), Ok(()), Servos::Fresh(&behind));
        let r = plan.position;
        assert_eq!(r.source, Source::Posture as u8, "{r:?}");
        assert_eq!(r.state, LoopState::Tracking as u8, "{r:?}");
        assert!((r.lag_m - 0.02).abs() < 0.001, "{r:?}");
        assert_eq!((r.servo_tick, r.servo_stamp_ns), (behind.header.tick, 7));
        // k_p 0.5/s × 20 mm / r 37.5 mm (no slip learned yet, nothing integrated before).
        assert!(
            (r.omega_add_auto_rad_s - 0.5 * r.lag_m / 0.0375).abs() < 1e-9,
            "{r:?}"
        );
        assert_eq!(plan.omega_add_rad_s, 0.1 + r.omega_add_auto_rad_s);
        // The servos go blind: the loop backs off at once (no ω_add of its own) and says why.
        let plan = planner.tick(Some(&op), Err(Hold::ServosBlind), Servos::Late);
        assert_eq!(plan.position.state, LoopState::Lost as u8);
        assert_eq!(plan.position.lost, LoopLost::ServosBlind as u8);
        assert_eq!(plan.position.omega_add_auto_rad_s, 0.0);
        // Beyond the hold bound (40 mm > 30 mm): s_h waits for the body.
        let far = state(&planner, 0.04, 9);
        let head = planner.plan().head_s_m;
        let plan = planner.tick(Some(&op), Ok(()), Servos::Fresh(&far));
        assert_eq!(plan.position.state, LoopState::Holding as u8);
        assert_eq!(plan.head_s_m, head, "s_h held");
        assert!(plan.position.omega_add_auto_rad_s > 0.0);
    }

    #[test]
    fn the_operator_switches_the_loop_off_and_on_whatever_the_config_says() {
        let mut planner = case1_planner(false);
        let op = |switch: u8| OperatorCommand {
            head_speed_m_s: 0.05,
            enable: 1,
            position_loop: switch,
            ..Default::default()
        };
        while planner.plan().head_s_m < 2.3 {
            planner.tick(Some(&op(0)), Ok(()), Servos::Absent);
        }
        // Off by config: a body 20 mm behind changes nothing.
        let behind = state(&planner, 0.02, 7);
        let plan = planner.tick(Some(&op(0)), Ok(()), Servos::Fresh(&behind));
        assert_eq!(plan.position.state, LoopState::Off as u8);
        assert_eq!((plan.position.switch, plan.omega_add_rad_s), (0, 0.0));
        // The operator switches it on: a posture fix and ω_add this very tick.
        let behind = state(&planner, 0.02, 8);
        let plan = planner.tick(Some(&op(1)), Ok(()), Servos::Fresh(&behind));
        let r = plan.position;
        assert_eq!((r.state, r.switch), (LoopState::Tracking as u8, 1), "{r:?}");
        assert!(r.omega_add_auto_rad_s > 0.0 && plan.omega_add_rad_s == r.omega_add_auto_rad_s);
        // A stale operator leaves the switch where it was (and the robot holds).
        let plan = planner.tick(None, Ok(()), Servos::Fresh(&behind));
        assert_eq!(plan.position.switch, 1);
        // Off again: no ω_add of its own, and the estimate is forgotten.
        let behind = state(&planner, 0.02, 9);
        let plan = planner.tick(Some(&op(2)), Ok(()), Servos::Fresh(&behind));
        assert_eq!(
            (plan.position.state, plan.position.switch),
            (LoopState::Off as u8, 2)
        );
        assert_eq!((plan.omega_add_rad_s, plan.position.source), (0.0, 0));
        // An unknown switch code is no switch: the loop goes off (and the planner says so).
        let behind = state(&planner, 0.02, 10);
        planner.tick(Some(&op(1)), Ok(()), Servos::Fresh(&behind));
        let behind = state(&planner, 0.02, 11);
        let plan = planner.tick(Some(&op(7)), Ok(()), Servos::Fresh(&behind));
        assert_eq!(
            (plan.position.state, plan.position.switch),
            (LoopState::Off as u8, 2)
        );
    }
}

#[cfg(test)]
mod state_tests {
    use super::*;
    use pipesnake_control::route::TeeOutlet;

    /// Every number in `v` replaced by the longest JSON an f64 (24 characters) or a u64 (20)
    /// can have.
    fn longest(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Number(n) if n.is_f64() => {
                *v = serde_json::json!(-1.234_567_890_123_456_7e-300)
            }
            serde_json::Value::Number(_) => *v = serde_json::json!(u64::MAX),
            serde_json::Value::Array(a) => a.iter_mut().for_each(longest),
            serde_json::Value::Object(o) => o.values_mut().for_each(longest),
            _ => {}
        }
    }

    #[test]
    fn the_largest_state_fits_a_record_of_the_slot() {
        assert_eq!(
            serde_json::to_string(&-1.234_567_890_123_456_7e-300)
                .unwrap()
                .len(),
            24
        );
        // The largest fitting: a tee, every number at its longest.
        let tee = Fitting::Tee {
            outlet: TeeOutlet::Branch,
            sweep_radius_m: 0.0,
            branch_angle_rad: 0.0,
            direction_rad: 0.0,
            run_length_m: 0.0,
        };
        let mut fitting = serde_json::to_value(tee).unwrap();
        longest(&mut fitting);
        let fitting_bytes = serde_json::to_vec(&fitting).unwrap().len();
        assert!(fitting_bytes <= FITTING_STATE_BYTES, "{fitting_bytes}");
        let plan = Plan::default();
        let mut state = serde_json::to_value(SavedStateRef {
            route_end_s_m: 0.0,
            segments: 0,
            plan: &plan,
            fittings: &[tee; MAX_SEGMENTS],
        })
        .unwrap();
        longest(&mut state);
        let bytes = serde_json::to_vec(&state).unwrap().len();
        assert!(
            bytes <= STATE_CAPACITY_BYTES,
            "{bytes} > {STATE_CAPACITY_BYTES}"
        );
    }
}

#[cfg(test)]
mod link_wise_tests {
    use super::*;
    use pipesnake_types::scenario::Scenario;

    /// Link-wise, the plan stays the starting one (its tick goes on) and the slide advances by
    /// the operator's speed, stops with a hold, never goes back past the start; the plan says
    /// so, and a planner resumed from its saved state goes on from the slide it had.
    #[test]
    fn link_wise_the_plan_stays_the_start_and_the_body_slides_by_the_operators_speed() {
        let mut config = StackConfig::default();
        config.planner.shift = ShiftMethod::LinkWise;
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy/scenarios/case1.toml");
        let scenario = Scenario::load(&path, &config.robot).unwrap();
        let mut planner = Planner::new(&config, &scenario, None).unwrap();
        let start = *planner.plan();
        let command = |speed: f64, enable: u8, k: u64| {
            let mut c = OperatorCommand {
                enable,
                head_speed_m_s: speed,
                omega_add_rad_s: 0.25,
                // The operator asks for the loop: link-wise has none.
                position_loop: LoopSwitch::On as u8,
                ..Default::default()
            };
            c.header.origin_stamp_ns = 1 + k;
            c
        };
        let mut last = Plan::default();
        for k in 0..100 {
            last = planner.tick(Some(&command(0.05, 1, k)), Ok(()), Servos::Absent);
        }
        assert_eq!(last.method, ShiftMethod::LinkWise as u8);
        assert_eq!(last.header.tick, start.tick + 100);
        assert_eq!(last.head_s_m, start.head_s_m);
        assert_eq!(last.head_rate_m_s, 0.0);
        assert_eq!(last.transitions, 0);
        assert!(
            (last.shift_m - 100.0 * 0.05 * 0.01).abs() < 1e-12,
            "{}",
            last.shift_m
        );
        assert_eq!(last.shift_rate_m_s, 0.05);
        assert_eq!(last.omega_add_rad_s, 0.25);
        assert_eq!(last.position.state, LoopState::Off as u8);
        // Held (the dead-man let go): no slide.
        let held = planner.tick(Some(&command(0.05, 0, 100)), Ok(()), Servos::Absent);
        assert_eq!((held.shift_m, held.shift_rate_m_s), (last.shift_m, 0.0));
        // Backing: down to the start, not past it.
        let mut back = held;
        for k in 0..200 {
            back = planner.tick(Some(&command(-0.05, 1, 101 + k)), Ok(()), Servos::Absent);
        }
        assert_eq!(back.shift_m, 0.0);
        // Resumed from the saved state: the slide goes on from where it was.
        for k in 0..10 {
            last = planner.tick(Some(&command(0.05, 1, 301 + k)), Ok(()), Servos::Absent);
        }
        let mut bytes = Vec::new();
        planner.encode_state(&last, &mut bytes).unwrap();
        let dir = std::env::temp_dir().join(format!("pipesnake-link-wise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let slot = dir.join("state");
        let mut w = pipesnake_runtime::slot::StateSlot::open(&slot, STATE_CAPACITY_BYTES).unwrap();
        w.store(last.header.tick, &bytes).unwrap();
        let resume = load_state(&slot, &scenario).expect("the saved state");
        assert_eq!(resume.shift_m, last.shift_m);
        let mut again = Planner::new(&config, &scenario, Some(resume)).unwrap();
        let next = again.tick(Some(&command(0.05, 1, 400)), Ok(()), Servos::Absent);
        assert_eq!(next.shift_m, last.shift_m + 0.05 * 0.01);
        assert_eq!(next.head_s_m, start.head_s_m);
    }
}

#[cfg(test)]
mod live_route_tests {
    use super::*;
    use pipesnake_types::scenario::Scenario;

    /// `tests/scenarios/case1-live.toml`: the first straight known, the elbow and the last
    /// straight to be chosen.
    fn case1_live() -> LoadedScenario {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/scenarios/case1-live.toml"
        ));
        Scenario::load(path, &RobotParams::default()).unwrap()
    }

    fn forward(stamp_ns: u64) -> OperatorCommand {
        let mut c = OperatorCommand {
            enable: 1,
            head_speed_m_s: 0.1,
            ..Default::default()
        };
        c.header.stamp_ns = stamp_ns;
        c.header.origin_stamp_ns = stamp_ns;
        c
    }

    /// Ticks forward until the planner holds at the end of the known route or finishes (or
    /// `max` ticks): the last plan.
    fn drive(p: &mut Planner, max: u64) -> Plan {
        let mut last = Plan::default();
        for k in 0..max {
            last = p.tick(Some(&forward(2 + k)), Ok(()), Servos::Absent);
            if last.hold == Hold::RouteEnd as u8 || last.finished == 1 {
                break;
            }
        }
        last
    }

    /// Waits at the end of the known route; a confirmed choice extends it (a new curve
    /// version, the head moving on); a repeat is not judged again; the state file keeps the
    /// chosen fittings and a restarted planner resumes knowing them; the run finishes only
    /// once the route is the whole pipe.
    #[test]
    fn the_planner_holds_at_the_known_end_extends_on_a_choice_and_resumes_knowing_it() {
        let sc = case1_live();
        let config = StackConfig::default();
        let mut p = Planner::new(&config, &sc, None).unwrap();
        assert_eq!(p.known_fittings().len(), 1);
        assert_eq!(p.route_status().live, 1);
        let held = drive(&mut p, 20_000);
        assert_eq!(held.hold, Hold::RouteEnd as u8, "{held:?}");
        assert_eq!(held.head_s_m, sc.fitting_start_s_m(1));
        assert_eq!(held.finished, 0);

        let unconfirmed = RouteChoice {
            confirmed: 0,
            ..RouteChoice::of(1, &sc.scenario.route.fittings[1])
        };
        assert!(
            p.choose(&unconfirmed).is_none(),
            "a selection is not a choice"
        );
        let elbow = RouteChoice::of(1, &sc.scenario.route.fittings[1]);
        let st = p.choose(&elbow).expect("judged");
        assert_eq!(st.verdict, RouteVerdict::Accepted as u8, "{}", st.reason());
        assert_eq!((st.known_fittings, st.curve_version), (2, 2));
        assert_eq!(st.header.tick, held.header.tick + 1);
        assert!(p.choose(&elbow).is_none(), "a resend of a known fitting");
        let wrong = RouteChoice::of(3, &sc.scenario.route.fittings[2]);
        let st = p.choose(&wrong).expect("judged");
        assert_eq!(st.verdict, RouteVerdict::NotNext as u8);
        assert!(
            p.choose(&wrong).is_none(),
            "the same refusal is not judged twice"
        );
        let moved = p.tick(Some(&forward(1 << 40)), Ok(()), Servos::Absent);
        assert_eq!(moved.hold, Hold::None as u8);
        assert!(moved.head_s_m > held.head_s_m);
        assert_eq!(moved.curve_version, 2);

        // The state file of that plan, and a planner resumed from it.
        let dir = std::env::temp_dir().join(format!("pipesnake-live-state-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("planner.state");
        let mut slot =
            pipesnake_runtime::slot::StateSlot::open(&file, STATE_CAPACITY_BYTES).unwrap();
        let mut bytes = vec![];
        p.encode_state(&moved, &mut bytes).unwrap();
        slot.store(moved.header.tick, &bytes).unwrap();
        let resume = load_state(&file, &sc).expect("the state is for this route");
        assert_eq!(resume.fittings, sc.scenario.route.fittings[..2].to_vec());
        assert_eq!(resume.curve_version, 2);
        let mut q = Planner::new(&config, &sc, Some(resume)).unwrap();
        assert_eq!(q.known_fittings().len(), 2);
        assert_eq!(q.plan().head_s_m, moved.head_s_m);
        // Held again at the new known end, not finished: the pipe goes on.
        let held = drive(&mut q, 100_000);
        assert_eq!(held.hold, Hold::RouteEnd as u8, "{held:?}");
        assert_eq!(held.head_s_m, sc.fitting_start_s_m(2));
        let last = RouteChoice::of(2, &sc.scenario.route.fittings[2]);
        assert_eq!(
            q.choose(&last).unwrap().verdict,
            RouteVerdict::Accepted as u8
        );
        let end = drive(&mut q, 200_000);
        assert_eq!(end.finished, 1, "{end:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
