//! The simulator's kinematic model, the drop-in for the servo-driver: the same subscriptions
//! (joint targets) and publications (servo state), plus the ground truth only a simulator has.
//!
//! * Servos are MX-64-like: positions move toward their targets no faster than the speed limit
//!   and read back quantised to the resolution (4096 ticks a turn); wheels turn at the commanded
//!   speed (limited); torque is always on.
//! * Joint targets older than the deadline, or a hold request, put the servos in the **safe
//!   state**: joints held where they are with torque on, wheels stopped. A robot braced in a
//!   vertical pipe therefore stays where it is.
//! * The body is placed in the pipe from the present joint angles and the wheel odometry: the
//!   head's arc advances with the rolling of the braced modules' end wheels (ω r, which includes
//!   ω_add — with no slip in this model ω_add makes the body run ahead of the plan), and the body
//!   is fitted to the curve by its braced modules (see `pipesnake_control::fk`).
//! * Ground truth: each wheel's penetration into the wall, each driven wheel's slip (commanded
//!   rim speed minus the no-slip rim speed), the worst tracking error of normal-mode joints.

#![warn(missing_docs)]

use pipesnake_control::fk::place_on_curve;
use pipesnake_control::joints::joint_targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::DesignedRoute;
use pipesnake_control::scheduler::{self, Mode};
use pipesnake_control::MAX_UNITS;
use pipesnake_types::config::SimulatorConfig;
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoReading, ServoState};

/// The simulated robot.
pub struct Sim {
    robot: RobotParams,
    designed: DesignedRoute,
    config: SimulatorConfig,
    yaw_rad: [f64; MAX_UNITS],
    pitch_rad: [f64; MAX_UNITS],
    wheel_angle_rad: [f64; MAX_UNITS],
    wheel_speed_rad_s: [f64; MAX_UNITS],
    head_s_m: Option<f64>,
    /// Worst penetration so far, m.
    pub worst_penetration_m: f64,
    /// Worst tracking error so far, m.
    pub worst_tracking_m: f64,
    /// Worst |slip| so far, m/s.
    pub worst_slip_m_s: f64,
    /// Ticks spent in the safe state.
    pub safe_ticks: u64,
    /// The plan the body was last placed with; held while the servos hold.
    placed_with: Option<Plan>,
}

impl Sim {
    /// A robot standing braced at the start of `designed` in the shape of `start`.
    pub fn new(
        robot: RobotParams,
        designed: DesignedRoute,
        config: SimulatorConfig,
        start: &scheduler::Plan,
    ) -> Self {
        let jt = joint_targets(&designed.curve, start, &robot);
        Sim {
            robot,
            designed,
            config,
            yaw_rad: jt.yaw_rad,
            pitch_rad: jt.pitch_rad,
            wheel_angle_rad: [0.0; MAX_UNITS],
            wheel_speed_rad_s: [0.0; MAX_UNITS],
            head_s_m: None,
            worst_penetration_m: f64::NEG_INFINITY,
            worst_tracking_m: 0.0,
            worst_slip_m_s: 0.0,
            safe_ticks: 0,
            placed_with: None,
        }
    }

    fn quantise(&self, angle_rad: f64) -> f64 {
        let step = std::f64::consts::TAU / self.config.ticks_per_turn as f64;
        (angle_rad / step).round() * step
    }

    /// Advances the model by `dt_s`. `targets` is the newest joint targets if still fresh (within
    /// the deadline), `plan` the newest plan (for the arcs of the simplified model).
    pub fn step(
        &mut self,
        dt_s: f64,
        targets: Option<&JointTargets>,
        plan: Option<&Plan>,
    ) -> (ServoState, GroundTruth) {
        let n = self.robot.units();
        let safe = targets.is_none_or(|t| t.hold != 0 || t.units as usize != n);
        let max_step = self.config.joint_speed_limit_rad_s * dt_s;
        if safe {
            self.safe_ticks += 1;
            self.wheel_speed_rad_s = [0.0; MAX_UNITS];
        } else if let Some(t) = targets {
            for u in 0..n {
                self.yaw_rad[u] += (t.yaw_rad[u] - self.yaw_rad[u]).clamp(-max_step, max_step);
                if u + 1 < n {
                    self.pitch_rad[u] +=
                        (t.pitch_rad[u] - self.pitch_rad[u]).clamp(-max_step, max_step);
                }
                let limit = self.robot.wheel_speed_limit_rad_s;
                self.wheel_speed_rad_s[u] = if u == 0 {
                    0.0
                } else {
                    t.wheel_rad_s[u].clamp(-limit, limit)
                };
            }
        }
        for u in 0..n {
            self.wheel_angle_rad[u] += self.wheel_speed_rad_s[u] * dt_s;
        }

        let mut servo = ServoState {
            units: n as u32,
            safe_state: safe as u8,
            backend: 0,
            ..Default::default()
        };
        if let Some(t) = targets {
            servo.header.tick = t.header.tick;
            servo.header.origin_stamp_ns = t.header.origin_stamp_ns;
        }
        for u in 0..n {
            let reading = |position_rad: f64, speed_rad_s: f64| ServoReading {
                position_rad,
                speed_rad_s,
                torque_on: 1,
                present: 1,
                ..Default::default()
            };
            servo.yaw[u] = reading(self.quantise(self.yaw_rad[u]), 0.0);
            if u + 1 < n {
                servo.pitch[u] = reading(self.quantise(self.pitch_rad[u]), 0.0);
            }
            if u > 0 {
                servo.wheel[u] = reading(
                    self.quantise(self.wheel_angle_rad[u]),
                    self.wheel_speed_rad_s[u],
                );
            }
        }

        let mut truth = GroundTruth {
            units: n as u32,
            safe_state: safe as u8,
            ..Default::default()
        };
        truth.header = servo.header;
        // While the servos hold, the body stays where the last applied plan put it, whatever the
        // planner publishes meanwhile.
        let placing = if safe {
            self.placed_with.or(plan.copied())
        } else {
            plan.copied()
        };
        if let Some(plan_msg) = placing {
            if let Ok(p) = plan_msg.to_control() {
                self.ground_truth(&p, safe, dt_s, &mut truth);
                self.placed_with = Some(plan_msg);
            }
        }
        (servo, truth)
    }

    fn ground_truth(
        &mut self,
        plan: &scheduler::Plan,
        safe: bool,
        dt_s: f64,
        truth: &mut GroundTruth,
    ) {
        let n = self.robot.units();
        let r = self.robot.wheel_radius_m;
        let head = *self
            .head_s_m
            .get_or_insert(plan.head_s_m - plan.head_rate_m_s * dt_s);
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
        let head_rate = if safe {
            0.0
        } else if count > 0 {
            sum / count as f64
        } else {
            plan.head_rate_m_s
        };
        let head = head + head_rate * dt_s;
        self.head_s_m = Some(head);
        truth.head_s_m = head;

        let mut at = *plan;
        at.head_s_m = head;
        let body = place_on_curve(
            &self.yaw_rad[..n],
            &self.pitch_rad[..n - 1],
            &at,
            &self.designed.curve,
            0.0,
            &self.robot,
        );
        truth.head_m = body.head_m.into();
        let mut no_slip_plan = at;
        no_slip_plan.omega_add_rad_s = 0.0;
        let no_slip = joint_targets(&self.designed.curve, &no_slip_plan, &self.robot);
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
        let arcs = at.arcs(self.robot.link_length_m);
        let mut tracking: f64 = 0.0;
        for j in 0..at.modules {
            if at.mode[j] != Mode::Normal {
                continue;
            }
            let f = 2 * j;
            for (pos, s) in [
                (body.yaw_m[f + 1], arcs.yaw_s_m[f + 1]),
                (body.axle_m[f + 1], arcs.axle_s_m[f + 1]),
                (body.yaw_m[f + 2], arcs.yaw_s_m[f + 2]),
            ] {
                tracking = tracking.max((pos - self.designed.curve.pose_at(s).position_m).norm());
            }
        }
        truth.tracking_error_m = tracking;
        self.worst_tracking_m = self.worst_tracking_m.max(tracking);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipesnake_control::route::Route;
    use pipesnake_control::scheduler::{Operator, SchedulerParams};

    fn setup() -> (RobotParams, DesignedRoute, SchedulerParams, scheduler::Plan) {
        let robot = RobotParams::default();
        let route = Route::paper_case1();
        let d = route.design(&robot).unwrap();
        let p = SchedulerParams::for_route(&robot, &d, 0.02, 0.01);
        let start = scheduler::Plan::initial(&p, &d.regions, 1.95).unwrap();
        (robot, d, p, start)
    }

    fn msgs(
        d: &DesignedRoute,
        robot: &RobotParams,
        plan: &scheduler::Plan,
    ) -> (JointTargets, Plan) {
        let mut t = JointTargets::default();
        t.set_from_control(&joint_targets(&d.curve, plan, robot));
        let mut p = Plan::default();
        p.set_from_control(plan);
        (t, p)
    }

    #[test]
    fn follows_targets_and_its_odometry_tracks_the_plan() {
        let (robot, d, p, mut plan) = setup();
        let mut sim = Sim::new(robot, d.clone(), SimulatorConfig::default(), &plan);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        for _ in 0..3000 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan);
            let (servo, truth) = sim.step(0.01, Some(&t), Some(&pm));
            assert_eq!(servo.safe_state, 0);
            assert!(
                (truth.head_s_m - plan.head_s_m).abs() < 1e-6,
                "{} vs {}",
                truth.head_s_m,
                plan.head_s_m
            );
        }
        assert!(
            sim.worst_penetration_m < 0.02,
            "{}",
            sim.worst_penetration_m
        );
        assert!(sim.worst_slip_m_s < 1e-9, "{}", sim.worst_slip_m_s);
    }

    #[test]
    fn stale_targets_hold_the_safe_state_and_the_robot_stays_put() {
        let (robot, d, p, mut plan) = setup();
        let mut sim = Sim::new(robot, d.clone(), SimulatorConfig::default(), &plan);
        let op = Operator {
            head_speed_m_s: 0.05,
            omega_add_rad_s: 0.0,
        };
        for _ in 0..200 {
            plan = scheduler::step(&plan, &op, &d.regions, &p);
            let (t, pm) = msgs(&d, &robot, &plan);
            sim.step(0.01, Some(&t), Some(&pm));
        }
        let (_, pm) = msgs(&d, &robot, &plan);
        let (held, truth0) = sim.step(0.01, None, Some(&pm));
        for _ in 0..500 {
            let (servo, truth) = sim.step(0.01, None, Some(&pm));
            assert_eq!(servo.safe_state, 1);
            for u in 0..11 {
                assert_eq!(servo.yaw[u].position_rad, held.yaw[u].position_rad);
                assert_eq!(servo.yaw[u].torque_on, 1, "torque stays on");
                assert_eq!(servo.wheel[u].speed_rad_s, 0.0, "wheels stopped");
            }
            assert_eq!(truth.head_s_m, truth0.head_s_m, "does not slide");
        }
    }
}
