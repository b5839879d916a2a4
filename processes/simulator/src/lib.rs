//! The kinematic simulator: the fast backend of the servo contract (`pipesnake-servo`), the
//! drop-in for the servo-driver, plus the ground truth only a simulator has.
//!
//! * Servos are ideal position servos: each joint is where its (already rate-limited, see
//!   `pipesnake_servo::Limited`) goal says, read back quantised to the resolution (4096 ticks a
//!   turn); wheels turn at the commanded speed; torque is always on; there are no forces, so
//!   `load` is 0.
//! * The safe state (a hold): joints held where they are with torque on, wheels stopped. A robot
//!   braced in a vertical pipe therefore stays where it is.
//! * A servo can be silenced ([`Sim::silence`]): its reading freezes, ages and goes stale, and
//!   the silence is counted as a fault each cycle — what a dead servo looks like on a bus.
//! * The body is placed in the pipe from the present joint angles and the wheel odometry, in
//!   lockstep with the stack: the head's arc advances by the plan ticks applied (targets of a
//!   tick skipped on a loaded machine still move it, targets applied twice do not move it
//!   twice), with the rolling of the braced modules' end wheels (ω r, which includes ω_add —
//!   with no slip in this model ω_add makes the body run ahead of the plan); the body is placed
//!   with the plan those targets came from and fitted to the curve by its braced modules (see
//!   `pipesnake_control::fk`).
//! * Belt slip (`[simulator] belt_slip`, 0 by default): each active wheel turns at (1 − slip) of
//!   its motor's speed, so the body advances by (1 − slip) of what the wheels are commanded to
//!   roll and falls behind the plan; the wheel servos read their motors (the commanded speed),
//!   as a real robot's encoders sit before the belt: odometry does not see the slip.
//! * A body off its plan (slipped behind it, or ahead by ω_add) meets the pipe where it is: the
//!   wall bends its joints to the posture of the fit at the body's own head arc. The joints read
//!   that posture back (present ≠ goal) and their load is the servo's stiffness
//!   ([`JOINT_STIFFNESS_NM_PER_RAD`]) times the difference, as a fraction of the stall torque.
//!   On its plan the posture is the goal and the load 0, as before.
//! * Ground truth: each wheel's penetration into the wall, each driven wheel's slip (commanded
//!   rim speed minus the no-slip rim speed), the worst tracking error of normal-mode joints.

#![warn(missing_docs)]

pub mod process;

use pipesnake_control::fit::{fit_on_curve, Fit};
use pipesnake_control::fk::{place_on_curve_at, tracking_error_m};
use pipesnake_control::joints::targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::DesignedRoute;
use pipesnake_control::scheduler::{self, Mode};
use pipesnake_control::MAX_UNITS;
use pipesnake_servo::silence::Silencer;
use pipesnake_servo::{BackendError, Command, PlanRing, ServoBackend};
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{Role, SimulatorConfig};
use pipesnake_types::messages::{GroundTruth, Plan, ServoReading, ServoState};

/// The joint servos' position stiffness, N·m/rad: the MX-64's P gain as the physics plant
/// models it (`PhysicsConfig::joint_stiffness_nm_per_rad`'s default), for the load a joint
/// reads when the pipe holds it off its goal.
pub const JOINT_STIFFNESS_NM_PER_RAD: f64 = 60.0;

/// A body closer to its plan than this, m, is on it (the plant's head arc accumulates the plan's
/// motion in floating point and differs from the plan's by rounding): its joints are at their
/// goals (rate-limited and clamped as applied), not re-fitted.
pub const OFF_PLAN_M: f64 = 1e-6;

/// The simulated robot.
pub struct Sim {
    robot: RobotParams,
    designed: DesignedRoute,
    config: SimulatorConfig,
    /// Joint goals, rad (the targets applied).
    yaw_rad: [f64; MAX_UNITS],
    pitch_rad: [f64; MAX_UNITS],
    /// Joint angles the pipe lets the joints reach, rad: the goals on the plan, the posture at
    /// the body's own head arc off it.
    present_yaw_rad: [f64; MAX_UNITS],
    present_pitch_rad: [f64; MAX_UNITS],
    wheel_angle_rad: [f64; MAX_UNITS],
    /// The tick of the targets the wheels last turned by.
    wheel_tick: Option<u64>,
    wheel_speed_rad_s: [f64; MAX_UNITS],
    /// Silenced servos and the faults counted.
    silencer: Silencer,
    head_s_m: Option<f64>,
    /// The tick and the plan's head arc of the targets last applied (the plant's lockstep).
    last_applied: Option<(u64, f64)>,
    /// Worst penetration so far, m.
    pub worst_penetration_m: f64,
    /// Worst tracking error so far, m.
    pub worst_tracking_m: f64,
    /// Worst |slip| so far, m/s.
    pub worst_slip_m_s: f64,
    /// Ticks spent in the safe state.
    pub safe_ticks: u64,
    /// The fit kinematics uses: where it puts the braced modules along the wall, and the wheel
    /// speeds that roll without slip.
    fit: Fit,
    /// The plans observed lately: the body is placed with the plan the applied targets were
    /// computed from (the joint angles are that plan's shape).
    plans: PlanRing,
    /// The plan the body was last placed with; held while the servos hold.
    placed_with: Option<Plan>,
    truth: Option<GroundTruth>,
}

impl Sim {
    /// A robot standing braced at the start of `designed` in the shape `fit` gives `start`; a
    /// silenced servo goes stale after `stale_after_ns`.
    pub fn new(
        robot: RobotParams,
        designed: DesignedRoute,
        config: SimulatorConfig,
        fit: Fit,
        start: &scheduler::Plan,
        stale_after_ns: u64,
    ) -> Self {
        let jt = targets(fit, &designed.curve, designed.contact(), start, &robot);
        Sim {
            fit,
            robot,
            designed,
            config,
            yaw_rad: jt.yaw_rad,
            pitch_rad: jt.pitch_rad,
            present_yaw_rad: jt.yaw_rad,
            present_pitch_rad: jt.pitch_rad,
            wheel_angle_rad: [0.0; MAX_UNITS],
            wheel_tick: None,
            wheel_speed_rad_s: [0.0; MAX_UNITS],
            silencer: Silencer::new(stale_after_ns),
            head_s_m: None,
            last_applied: None,
            worst_penetration_m: f64::NEG_INFINITY,
            worst_tracking_m: 0.0,
            worst_slip_m_s: 0.0,
            safe_ticks: 0,
            plans: PlanRing::default(),
            // Held before any targets come, the body stays where it starts.
            placed_with: Some({
                let mut m = Plan::default();
                m.set_from_control(start);
                m
            }),
            truth: None,
        }
    }

    /// The plan the body was last placed with (what a restarted plant resumes from).
    pub fn placed_with(&self) -> Option<&Plan> {
        self.placed_with.as_ref()
    }

    /// Resolution of a position reading, rad.
    pub fn resolution_rad(&self) -> f64 {
        std::f64::consts::TAU / self.config.ticks_per_turn as f64
    }

    fn quantise(&self, angle_rad: f64) -> f64 {
        let step = self.resolution_rad();
        (angle_rad / step).round() * step
    }

    /// Makes the servo in `role` stop answering from the next cycle on (None: answering again).
    pub fn silence(&mut self, role: Role, silent: bool, now_ns: u64) {
        self.silencer.silence(role, silent, now_ns);
    }

    /// Advances the model by `dt_s` with `command`.
    pub fn step(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        let n = self.robot.units();
        let before_yaw = self.present_yaw_rad;
        let before_pitch = self.present_pitch_rad;
        let safe = match command {
            Command::Track(t) => {
                for u in 0..n {
                    self.yaw_rad[u] = t.yaw_rad[u];
                    if u + 1 < n {
                        self.pitch_rad[u] = t.pitch_rad[u];
                    }
                    self.wheel_speed_rad_s[u] = if u == 0 { 0.0 } else { t.wheel_rad_s[u] };
                }
                false
            }
            Command::Hold(_) => {
                self.safe_ticks += 1;
                self.wheel_speed_rad_s = [0.0; MAX_UNITS];
                true
            }
        };
        // The wheels turn for the plan ticks applied, as the body moves (lockstep, below): a
        // cycle that skipped a tick turns them for both, one that saw its tick twice not twice.
        let ticks = match command {
            Command::Track(t) => match self.wheel_tick.replace(t.header.tick) {
                Some(prev) if t.header.tick >= prev => (t.header.tick - prev) as f64,
                _ => 1.0,
            },
            Command::Hold(_) => 1.0,
        };
        for u in 0..n {
            self.wheel_angle_rad[u] += self.wheel_speed_rad_s[u] * dt_s * ticks;
        }
        // At their goals, unless the body is placed off its plan below.
        self.present_yaw_rad = self.yaw_rad;
        self.present_pitch_rad = self.pitch_rad;

        let mut servo = ServoState {
            units: n as u32,
            safe_state: safe as u8,
            backend: Backend::Kinematic as u8,
            command_written_ns: now_ns,
            ..Default::default()
        };
        if let Command::Track(t) = command {
            servo.header.tick = t.header.tick;
            servo.header.origin_stamp_ns = t.header.origin_stamp_ns;
        }
        let mut truth = GroundTruth {
            units: n as u32,
            safe_state: safe as u8,
            ..Default::default()
        };
        truth.header = servo.header;
        // While the servos hold, the body stays where the last applied plan put it, whatever the
        // planner publishes meanwhile.
        let (placing, tick) = match command {
            Command::Hold(_) => (self.placed_with.or(self.plans.newest()), None),
            Command::Track(t) => (self.plans.of(t.header.tick), Some(t.header.tick)),
        };
        if let Some(plan_msg) = placing {
            if let Ok(p) = plan_msg.to_control() {
                self.ground_truth(&p, tick, safe, dt_s, &mut truth);
                self.placed_with = Some(plan_msg);
                self.truth = Some(truth);
            }
        }
        let stall_nm = self.robot.joint_torque_nm;
        let load = |goal_rad: f64, present_rad: f64| {
            (JOINT_STIFFNESS_NM_PER_RAD * (goal_rad - present_rad) / stall_nm).clamp(-1.0, 1.0)
        };
        let reading = |position_rad: f64, speed_rad_s: f64, load: f64| ServoReading {
            position_rad,
            speed_rad_s,
            load,
            torque_on: 1,
            present: 1,
            ..Default::default()
        };
        for u in 0..n {
            let fresh = reading(
                self.quantise(self.present_yaw_rad[u]),
                (self.present_yaw_rad[u] - before_yaw[u]) / dt_s,
                load(self.yaw_rad[u], self.present_yaw_rad[u]),
            );
            servo.yaw[u] = self.silencer.read(Role::Yaw(u), fresh, now_ns);
            if u + 1 < n {
                let fresh = reading(
                    self.quantise(self.present_pitch_rad[u]),
                    (self.present_pitch_rad[u] - before_pitch[u]) / dt_s,
                    load(self.pitch_rad[u], self.present_pitch_rad[u]),
                );
                servo.pitch[u] = self.silencer.read(Role::Pitch(u), fresh, now_ns);
            }
            if u > 0 {
                let fresh = reading(
                    self.quantise(self.wheel_angle_rad[u]),
                    self.wheel_speed_rad_s[u],
                    0.0,
                );
                servo.wheel[u] = self.silencer.read(Role::Wheel(u), fresh, now_ns);
            }
        }

        servo
    }

    fn ground_truth(
        &mut self,
        plan: &scheduler::Plan,
        tick: Option<u64>,
        safe: bool,
        dt_s: f64,
        truth: &mut GroundTruth,
    ) {
        let n = self.robot.units();
        let r = self.robot.wheel_radius_m;
        // Lockstep with the stack: the plant moves by the plan ticks it applied (the plan's own
        // head motion between them, plus what the wheels roll beyond it — ω_add), not by its
        // own cycles. A plant process starved on a loaded machine then neither loses the motion
        // of the ticks it skipped nor repeats a tick it saw twice; a held cycle moves nothing.
        let steps = match (safe, tick, self.last_applied) {
            (true, _, _) | (false, None, _) => 0,
            (false, Some(t), Some((prev, _))) => t.saturating_sub(prev),
            (false, Some(_), None) => 1,
        };
        let head = *self
            .head_s_m
            .get_or_insert(plan.head_s_m - plan.head_rate_m_s * dt_s);
        let plan_motion_m = match self.last_applied {
            Some((prev, prev_head_s_m)) if steps > 0 && tick.is_some_and(|t| t > prev) => {
                plan.head_s_m - prev_head_s_m
            }
            _ => plan.head_rate_m_s * dt_s * steps as f64,
        };
        if let (false, Some(t)) = (safe, tick) {
            self.last_applied = Some((t, plan.head_s_m));
        }
        // Odometry from the braced modules' end wheels.
        let mut sum = 0.0;
        let mut count = 0;
        if !safe {
            for j in 0..plan.modules {
                if plan.mode[j] != Mode::AntiSlip {
                    continue;
                }
                // The rear-end wheel rides on the module's own (still) link: ω r is its speed.
                let a = 2 * j + 2;
                let ahead: f64 = plan.length_rate_m_s[..=j].iter().sum();
                sum += r * self.wheel_speed_rad_s[a] + ahead;
                count += 1;
            }
        }
        let rolled_beyond_m_s = if count > 0 {
            sum / count as f64 - plan.head_rate_m_s
        } else {
            0.0
        };
        // The belts pass on (1 − slip) of what the motors turn.
        let rolled_m = plan_motion_m + rolled_beyond_m_s * dt_s * steps as f64;
        let head = head + (1.0 - self.config.belt_slip) * rolled_m;
        self.head_s_m = Some(head);
        truth.head_s_m = head;

        let mut at = *plan;
        at.head_s_m = head;
        // The braced modules sit on the wall where the fit puts them (the on-curve fit's walk
        // puts those ahead of a bend further along than the plan's arcs).
        let (curve, offset) = (&self.designed.curve, self.designed.curve_contact_offset_m);
        let contact = self.designed.contact();
        let braced_arcs = match self.fit {
            Fit::Paper => at.arcs(self.robot.link_length_m).axle_s_m,
            Fit::OnCurve => fit_on_curve(curve, contact, &at, &self.robot).axle_s_m,
        };
        // Off its plan, the pipe bends the joints to the posture of where the body is.
        if (at.head_s_m - plan.head_s_m).abs() > OFF_PLAN_M {
            let conformed = targets(self.fit, curve, contact, &at, &self.robot);
            self.present_yaw_rad = conformed.yaw_rad;
            self.present_pitch_rad = conformed.pitch_rad;
        }
        let body = place_on_curve_at(
            &self.present_yaw_rad[..n],
            &self.present_pitch_rad[..n - 1],
            &at,
            &braced_arcs,
            curve,
            offset,
            &self.robot,
        );
        truth.head_m = body.head_m.into();
        let mut no_slip_plan = at;
        no_slip_plan.omega_add_rad_s = 0.0;
        let no_slip = targets(self.fit, curve, contact, &no_slip_plan, &self.robot);
        for a in 0..n {
            truth.axle_m[a] = body.axle_m[a].into();
            let pen = self.designed.bore.wheel_penetration_m(
                &body.axle_m[a],
                &body.axle_direction(a),
                r,
                self.robot.wheel_rim_offset_m,
            );
            truth.penetration_m[a] = pen;
            self.worst_penetration_m = self.worst_penetration_m.max(pen);
            if a > 0 {
                let slip = r
                    * (self.wheel_speed_rad_s[a] - if safe { 0.0 } else { no_slip.wheel_rad_s[a] });
                truth.slip_m_s[a] = slip;
                self.worst_slip_m_s = self.worst_slip_m_s.max(slip.abs());
            }
        }
        let tracking = tracking_error_m(&body, &at, &self.designed.curve, self.robot.link_length_m);
        truth.tracking_error_m = tracking;
        self.worst_tracking_m = self.worst_tracking_m.max(tracking);
    }
}

impl ServoBackend for Sim {
    fn backend(&self) -> Backend {
        Backend::Kinematic
    }

    fn start(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        self.step(command, now_ns, dt_s)
    }

    fn observe_plan(&mut self, plan: &Plan) {
        self.plans.observe(plan);
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        self.truth
    }

    fn faults(&self) -> u64 {
        self.silencer.faults()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_control::route::Route;
    use pipesnake_control::scheduler::{Operator, SchedulerParams};
    use pipesnake_servo::HoldCause;
    use pipesnake_types::messages::JointTargets;

    fn setup() -> (RobotParams, DesignedRoute, SchedulerParams, scheduler::Plan) {
        let robot = RobotParams::default();
        let route = Route::paper_case1();
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let start = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
        (robot, d, p, start)
    }

    /// The plan and its joint targets as the planner and kinematics publish them at `tick`.
    fn msgs(
        d: &DesignedRoute,
        robot: &RobotParams,
        plan: &scheduler::Plan,
        tick: u64,
    ) -> (JointTargets, Plan) {
        let mut t = JointTargets::default();
        t.set_from_control(&pipesnake_control::joints::joint_targets(
            &d.curve, plan, robot,
        ));
        t.header.tick = tick;
        let mut p = Plan::default();
        p.set_from_control(plan);
        p.header.tick = tick;
        (t, p)
    }

    /// A simulator standing in `plan`'s shape, by the paper's fit, never going stale.
    fn sim_at(robot: RobotParams, d: &DesignedRoute, plan: &scheduler::Plan) -> Sim {
        Sim::new(
            robot,
            d.clone(),
            SimulatorConfig::default(),
            Fit::Paper,
            plan,
            1 << 40,
        )
    }

    #[test]
    fn its_odometry_tracks_the_plan_through_the_elbow() {
        let (robot, d, p, mut plan) = setup();
        let mut sim = sim_at(robot, &d, &plan);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        for k in 0..3000 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan, k + 1);
            sim.observe_plan(&pm);
            let servo = sim.cycle(Command::Track(&t), k * 10_000_000, 0.01);
            assert_eq!(servo.safe_state, 0);
            let truth = sim.ground_truth().unwrap();
            assert!(
                (truth.head_s_m - plan.head_s_m).abs() < 1e-6,
                "{} vs {}",
                truth.head_s_m,
                plan.head_s_m
            );
        }
        assert!(
            plan.transitions >= 3,
            "modules went through the elbow: {} transitions",
            plan.transitions
        );
        assert!(
            sim.worst_penetration_m < 0.02,
            "{}",
            sim.worst_penetration_m
        );
    }

    #[test]
    fn held_servos_keep_the_body_where_it_was() {
        let (robot, d, p, mut plan) = setup();
        let mut sim = sim_at(robot, &d, &plan);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        for k in 0..200 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan, k + 1);
            sim.observe_plan(&pm);
            sim.cycle(Command::Track(&t), k * 10_000_000, 0.01);
        }
        sim.cycle(Command::Hold(HoldCause::Stale), 2_000_000_000, 0.01);
        let held = sim.ground_truth().unwrap();
        // The planner goes on publishing; the held body must not follow it.
        for k in 0..300 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (_, pm) = msgs(&d, &robot, &plan, 201 + k);
            sim.observe_plan(&pm);
            sim.cycle(
                Command::Hold(HoldCause::Stale),
                2_000_000_000 + k * 10_000_000,
                0.01,
            );
            let truth = sim.ground_truth().unwrap();
            assert_eq!(truth.head_s_m, held.head_s_m, "does not slide");
            assert_eq!(truth.head_m, held.head_m, "does not move");
        }
    }

    /// A plant process starved on a loaded machine sees only some of the targets, some twice:
    /// in lockstep it stays on the plan, placed with the plan each applied target came from.
    #[test]
    fn skipped_and_repeated_targets_keep_the_body_on_the_plan() {
        let (robot, d, p, mut plan) = setup();
        let mut sim = sim_at(robot, &d, &plan);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        let mut applied = 0;
        for k in 0..3000u64 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan, k + 1);
            sim.observe_plan(&pm);
            // Every third tick skipped; every fifth applied twice.
            if k % 3 == 1 {
                continue;
            }
            let cycles = if k % 5 == 0 { 2 } else { 1 };
            for _ in 0..cycles {
                sim.cycle(Command::Track(&t), k * 10_000_000, 0.01);
                applied += 1;
                let truth = sim.ground_truth().unwrap();
                assert!(
                    (truth.head_s_m - plan.head_s_m).abs() < 1e-6,
                    "tick {}: {} vs {}",
                    k + 1,
                    truth.head_s_m,
                    plan.head_s_m
                );
            }
        }
        assert!(applied > 2000 && plan.transitions >= 3);
        assert!(
            sim.worst_penetration_m < 0.02,
            "{}",
            sim.worst_penetration_m
        );

        // Targets applied a few ticks after newer plans came: placed with their own plan.
        let (robot, d, p, mut plan) = setup();
        let mut sim = sim_at(robot, &d, &plan);
        let mut pending = std::collections::VecDeque::new();
        for k in 0..3000u64 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan, k + 1);
            sim.observe_plan(&pm);
            pending.push_back((t, plan.head_s_m));
            if pending.len() > 4 {
                let (t, head_s_m) = pending.pop_front().unwrap();
                sim.cycle(Command::Track(&t), k * 10_000_000, 0.01);
                let truth = sim.ground_truth().unwrap();
                assert!((truth.head_s_m - head_s_m).abs() < 1e-6);
            }
        }
        assert!(
            sim.worst_penetration_m < 0.02,
            "{}",
            sim.worst_penetration_m
        );
    }
}
