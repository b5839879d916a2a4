//! The MuJoCo plant behind the servo contract.
//!
//! * [`Plant`] owns the MuJoCo model and data: it loads a generated [`Model`], finds its
//!   joints, actuators, bodies and geoms by name once, and steps it. Not on the stack's per-tick
//!   hot path (that is kinematics); it allocates nothing per step either.
//! * [`Physics`] is the backend: a cycle applies the command (joint targets to the position
//!   servos, wheel speeds through the belts to the active wheels; the safe state keeps every
//!   joint's last goal with torque on — a braced zigzag keeps pressing — and stops the wheels),
//!   steps the plant, and reads the servos back the way a Dynamixel reports them (positions
//!   quantised to the resolution, speeds in its whole units of 0.229 rpm, load as a fraction of
//!   stall torque; a wheel servo reports its motor's side of the belt). A servo can be silenced
//!   ([`Physics::silence`]): its reading freezes, ages and goes stale.
//! * Lockstep with the stack: the plant's time advances with the plan ticks the targets carry
//!   (a tick skipped by a starved process is still simulated; a tick applied twice is not
//!   simulated twice); held cycles advance one period each, gravity acting all the while.
//! * An unstable step (a NaN, MuJoCo's bad-acceleration warning) ends the run: the cycle that
//!   found it reports every servo stale and [`Physics::failure`] says why; the servo loop then
//!   ends the process (the safe state was the last command).

use crate::model::{self, names, Model, ModelError, Start};
use mujoco_rs::prelude::*;
use nalgebra::{Rotation3, Vector3};
use pipesnake_control::fit::{fit_on_curve, Fit};
use pipesnake_control::fk::{place_on_curve_at, tracking_error_m, Body};
use pipesnake_control::joints::targets;
use pipesnake_control::robot::RobotParams;
use pipesnake_control::route::{Bore, DesignedRoute};
use pipesnake_control::scheduler;
use pipesnake_control::MAX_UNITS;
use pipesnake_servo::silence::Silencer;
use pipesnake_servo::{BackendError, Command, PlanRing, ServoBackend};
use pipesnake_types::codes::Backend;
use pipesnake_types::config::{PhysicsConfig, Role, YawIntegralJoints};
use pipesnake_types::messages::{GroundTruth, Plan, ServoReading, ServoState};

/// Most control periods one cycle simulates to catch up with targets that skipped ticks: a
/// plant slower than the stack then falls behind (and says so: the servo state's tick is the
/// plant's, and the planner waits for it) instead of spending ever longer cycles catching up.
pub const MAX_CATCH_UP_PERIODS: u64 = 2;

/// The MX-64's speed unit (protocol 2.0: 0.229 rpm), rad/s: a reported speed is a whole number
/// of them.
pub const SPEED_UNIT_RAD_S: f64 = 0.229 * std::f64::consts::TAU / 60.0;

/// How long a silenced servo answers nothing before it is stale, ns, unless the stack's
/// `driver.stale_after_s` is given ([`Physics::with_stale_after_ns`]).
pub const DEFAULT_STALE_AFTER_NS: u64 = 50_000_000;

/// Why the plant could not be built.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantError {
    /// The model could not be generated (the robot does not fit the pipe, …).
    Model(ModelError),
    /// MuJoCo rejected the model: its message.
    Rejected(String),
    /// A part the plant needs is missing from the model.
    Missing(String),
}

impl std::fmt::Display for PlantError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlantError::Model(e) => write!(f, "the physics model: {e}"),
            PlantError::Rejected(m) => write!(f, "MuJoCo rejected the model: {m}"),
            PlantError::Missing(m) => write!(f, "the physics model has no {m}"),
        }
    }
}

impl std::error::Error for PlantError {}

/// Indices of the model's parts.
#[derive(Debug, Clone, Default)]
struct Ids {
    /// qpos and dof address of yaw joint u, pitch joint u, the active wheel of axle u.
    yaw_q: [usize; MAX_UNITS],
    yaw_v: [usize; MAX_UNITS],
    pitch_q: [usize; MAX_UNITS],
    pitch_v: [usize; MAX_UNITS],
    wheel_q: [usize; MAX_UNITS],
    wheel_v: [usize; MAX_UNITS],
    /// Actuators: yaw u, pitch u, wheel u (u ≥ 1).
    yaw_a: [usize; MAX_UNITS],
    yaw_i: [usize; MAX_UNITS],
    pitch_a: [usize; MAX_UNITS],
    wheel_a: [usize; MAX_UNITS],
    /// The integral-term motor of wheel u's servo (u ≥ 1).
    wheel_i: [usize; MAX_UNITS],
    /// Bodies: link k (0-based), the two wheels of axle u.
    link_b: Vec<usize>,
    wheel_b: [[usize; 2]; MAX_UNITS],
    /// Geoms of the two wheels of axle u.
    wheel_g: [[usize; 2]; MAX_UNITS],
}

/// What of MuJoCo's state a snapshot holds: everything its integration depends on.
const STATE_SPEC: u32 = MjtState::mjSTATE_INTEGRATION as u32;

/// First value of a [`Physics::snapshot_into`] (the bits of b"psphys03": since 2026-12-22 a
/// snapshot holds the yaw servos' integral terms too, since 2026-12-24 which of them run).
const SNAPSHOT_MAGIC: u64 = u64::from_le_bytes(*b"psphys03");

/// Values of a snapshot's header: magic, model fingerprint, plant tick (`u64::MAX`: none),
/// holding, the head's arc guess, ticks in the safe state.
const SNAPSHOT_HEADER: usize = 6;

/// 64-bit FNV-1a of a model's MJCF: a snapshot resumes only into the model it was taken of.
fn fingerprint(xml: &str) -> u64 {
    xml.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// How near its goal a yaw servo's integral term accumulates, rad (conditional integration):
/// the term is for the steady sideways loads a braced body puts on its yaw joints (0.01–0.08 rad
/// of give at 60 N·m/rad), not for the travel to a new goal.
pub const YAW_INTEGRAL_BAND_RAD: f64 = 0.1;

/// The MuJoCo model and its state.
pub struct Plant {
    data: MjData<Box<MjModel>>,
    ids: Ids,
    units: usize,
    gravity_m_s2: f64,
    gravity_ramp_s: f64,
    /// The wheel servos' integral terms: gain (N·m/rad), limit (N·m) and each one's torque.
    wheel_ki: f64,
    wheel_i_limit_nm: f64,
    wheel_i_nm: [f64; MAX_UNITS],
    /// The yaw servos' integral terms: gain (N·m/(rad·s)), limit (N·m) and each one's torque.
    yaw_ki: f64,
    yaw_i_limit_nm: f64,
    yaw_i_nm: [f64; MAX_UNITS],
    /// In the safe state the yaw servos' integral terms hold what they have
    /// ([`Plant::hold_yaw_integrals`]).
    yaw_i_held: bool,
    /// Which yaw servos have their integral term ([`Plant::set_braced_yaw`]): bit u for yaw
    /// joint u; a servo without it has a term of 0.
    yaw_i_joints: YawIntegralJoints,
    yaw_i_on: u32,
    /// A yaw servo's stall torque, N·m (its P and I terms together stay within it).
    yaw_torque_nm: f64,
}

fn id(model: &MjModel, kind: MjtObjBase, name: &str) -> Result<usize, PlantError> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| PlantError::Missing(format!("{kind:?} {name}")))
}

impl Plant {
    /// Loads `model` and puts it in its start state.
    pub fn new(model: &Model, physics: &PhysicsConfig) -> Result<Plant, PlantError> {
        let mj = MjModel::from_xml_string(&model.xml)
            .map_err(|e| PlantError::Rejected(format!("{e}")))?;
        let n = model.units;
        let mut ids = Ids::default();
        {
            let m = &mj;
            let qadr = m.jnt_qposadr();
            let vadr = m.jnt_dofadr();
            let joint = |name: &str| -> Result<(usize, usize), PlantError> {
                let j = id(m, MjtObjBase::mjOBJ_JOINT, name)?;
                Ok((qadr[j] as usize, vadr[j] as usize))
            };
            for u in 0..n {
                (ids.yaw_q[u], ids.yaw_v[u]) = joint(&names::yaw(u + 1))?;
                ids.yaw_a[u] = id(m, MjtObjBase::mjOBJ_ACTUATOR, &names::yaw(u + 1))?;
                if physics.yaw_integral_gain_nm_per_rad_s > 0.0 {
                    ids.yaw_i[u] = id(m, MjtObjBase::mjOBJ_ACTUATOR, &names::yaw_integral(u + 1))?;
                }
                if u + 1 < n {
                    (ids.pitch_q[u], ids.pitch_v[u]) = joint(&names::pitch(u + 1))?;
                    ids.pitch_a[u] = id(m, MjtObjBase::mjOBJ_ACTUATOR, &names::pitch(u + 1))?;
                }
                let active = names::wheel(u + 1, 'a');
                (ids.wheel_q[u], ids.wheel_v[u]) = joint(&active)?;
                if u > 0 {
                    ids.wheel_a[u] = id(m, MjtObjBase::mjOBJ_ACTUATOR, &active)?;
                    if physics.wheel_integral_gain_nm_per_rad > 0.0 {
                        ids.wheel_i[u] =
                            id(m, MjtObjBase::mjOBJ_ACTUATOR, &names::wheel_integral(u + 1))?;
                    }
                }
                for (k, kind) in ['a', 'p'].into_iter().enumerate() {
                    let w = names::wheel(u + 1, kind);
                    ids.wheel_b[u][k] = id(m, MjtObjBase::mjOBJ_BODY, &w)?;
                    ids.wheel_g[u][k] = id(m, MjtObjBase::mjOBJ_GEOM, &w)?;
                }
            }
            for k in 0..2 * n {
                ids.link_b
                    .push(id(m, MjtObjBase::mjOBJ_BODY, &names::link(k + 1))?);
            }
        }
        let gravity_m_s2 = -mj.opt().gravity[2];
        let yaw_torque_nm = mj.actuator_forcerange()[ids.yaw_a[0]][1];
        let mut data = MjData::new(Box::new(mj));
        data.reset_keyframe(0)
            .map_err(|e| PlantError::Rejected(format!("keyframe start: {e}")))?;
        let mut plant = Plant {
            data,
            ids,
            units: n,
            gravity_m_s2,
            gravity_ramp_s: physics.gravity_ramp_s,
            wheel_ki: physics.wheel_integral_gain_nm_per_rad,
            wheel_i_limit_nm: physics.wheel_integral_limit_nm,
            wheel_i_nm: [0.0; MAX_UNITS],
            yaw_ki: physics.yaw_integral_gain_nm_per_rad_s,
            yaw_i_limit_nm: physics.yaw_integral_limit_nm,
            yaw_i_nm: [0.0; MAX_UNITS],
            yaw_i_held: false,
            yaw_i_joints: physics.yaw_integral_joints,
            yaw_i_on: match physics.yaw_integral_joints {
                YawIntegralJoints::All => u32::MAX,
                YawIntegralJoints::Braced => 0,
            },
            yaw_torque_nm,
        };
        plant.hold_here();
        plant.set_gravity();
        plant.data.forward();
        Ok(plant)
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.data.time()
    }

    /// The MuJoCo model's timestep, s.
    pub fn timestep_s(&self) -> f64 {
        self.data.model().opt().timestep
    }

    /// Sets every joint servo's goal to where its joint is and every wheel's speed to 0.
    pub fn hold_here(&mut self) {
        let n = self.units;
        for u in 0..n {
            let q = self.data.qpos()[self.ids.yaw_q[u]];
            self.data.ctrl_mut()[self.ids.yaw_a[u]] = q;
            if u + 1 < n {
                let q = self.data.qpos()[self.ids.pitch_q[u]];
                self.data.ctrl_mut()[self.ids.pitch_a[u]] = q;
            }
            if u > 0 {
                self.data.ctrl_mut()[self.ids.wheel_a[u]] = 0.0;
            }
        }
    }

    /// Holds (`true`) or frees the yaw servos' integral terms. In the safe state the plant
    /// holds them: each yaw joint keeps the torque it bears, so nothing moves while the robot
    /// waits (a real MX-64 keeps integrating, and its yaw joints settle on their goals there by
    /// what the term had still to take up: at most [`YAW_INTEGRAL_BAND_RAD`]).
    pub fn hold_yaw_integrals(&mut self, held: bool) {
        self.yaw_i_held = held;
    }

    /// The yaw joints of braced modules (the joint targets' `braced_yaw` bits): with
    /// `[physics] yaw_integral_joints = "braced"` their servos run the integral term and the
    /// others have none (an I gain of 0: their terms drop to 0 and start from it again); with
    /// `"all"` every one runs it and this changes nothing.
    pub fn set_braced_yaw(&mut self, bits: u32) {
        if self.yaw_i_joints == YawIntegralJoints::Braced {
            self.yaw_i_on = bits;
        }
    }

    /// Sets every wheel's speed to 0; the joints keep their goals.
    pub fn stop_wheels(&mut self) {
        for u in 1..self.units {
            self.data.ctrl_mut()[self.ids.wheel_a[u]] = 0.0;
        }
    }

    /// Sets the goals: joint angles (rad) and active-wheel speeds (rad/s, u ≥ 1).
    pub fn set_goals(&mut self, yaw_rad: &[f64], pitch_rad: &[f64], wheel_rad_s: &[f64]) {
        let n = self.units;
        for u in 0..n {
            self.data.ctrl_mut()[self.ids.yaw_a[u]] = yaw_rad[u];
            if u + 1 < n {
                self.data.ctrl_mut()[self.ids.pitch_a[u]] = pitch_rad[u];
            }
            if u > 0 {
                self.data.ctrl_mut()[self.ids.wheel_a[u]] = wheel_rad_s[u];
            }
        }
    }

    /// The wheel servos' integral terms, one step on: each accumulates ki·(ω_goal − ω)·dt
    /// and stops at its limit (anti-windup), and drives its motor.
    fn integrate_wheels(&mut self) {
        if self.wheel_ki == 0.0 {
            return;
        }
        let dt = self.data.model().opt().timestep;
        for u in 1..self.units {
            let goal = self.data.ctrl()[self.ids.wheel_a[u]];
            let speed = self.data.qvel()[self.ids.wheel_v[u]];
            let i = &mut self.wheel_i_nm[u];
            *i = (*i + self.wheel_ki * (goal - speed) * dt)
                .clamp(-self.wheel_i_limit_nm, self.wheel_i_limit_nm);
            let torque = *i;
            self.data.ctrl_mut()[self.ids.wheel_i[u]] = torque;
        }
    }

    /// The yaw servos' integral terms, one step on: each accumulates ki·(θ_goal − θ)·dt while
    /// the joint is within [`YAW_INTEGRAL_BAND_RAD`] of its goal and not held (the safe state),
    /// stops at its limit (anti-windup), and drives its motor within what the P term leaves of
    /// the stall torque. Outside the band the term keeps what it has (a servo travelling to a
    /// new goal winds nothing up to overshoot with); with the goal at either end of the joint's
    /// range it is 0.
    fn integrate_yaws(&mut self) {
        if self.yaw_ki == 0.0 {
            return;
        }
        let dt = self.data.model().opt().timestep;
        for u in 0..self.units {
            let a = self.ids.yaw_a[u];
            let [lo, hi] = self.data.model().actuator_ctrlrange()[a];
            let goal = self.data.ctrl()[a];
            let error = goal - self.data.qpos()[self.ids.yaw_q[u]];
            let i = &mut self.yaw_i_nm[u];
            if self.yaw_i_on & (1 << u) == 0 {
                // Not this servo's: an MX-64 whose I gain is 0 adds nothing.
                *i = 0.0;
            } else if goal <= lo || goal >= hi {
                // A goal at either end of the joint's range or beyond: the P term holds the
                // joint at its end, an I term would press it past.
                *i = 0.0;
            } else if !self.yaw_i_held && error.abs() < YAW_INTEGRAL_BAND_RAD {
                *i = (*i + self.yaw_ki * error * dt)
                    .clamp(-self.yaw_i_limit_nm, self.yaw_i_limit_nm);
            }
            // The servo's whole torque within its stall torque: the P term (as it was a step
            // ago) keeps its own, the I term gets what is left.
            let p_term = self.data.actuator_force()[a];
            let room = self.yaw_torque_nm;
            let torque = i.clamp(-room - p_term, room - p_term);
            self.data.ctrl_mut()[self.ids.yaw_i[u]] = torque;
        }
    }

    fn set_gravity(&mut self) {
        let ramp = if self.gravity_ramp_s > 0.0 {
            (self.data.time() / self.gravity_ramp_s).min(1.0)
        } else {
            1.0
        };
        let g = -self.gravity_m_s2 * ramp;
        // SAFETY: gravity is one of the option fields MuJoCo allows changing between steps; no
        // size, index or address table of the model changes.
        let opt = unsafe { self.data.model_mut() }.opt_mut();
        if opt.gravity[2] != g {
            opt.gravity[2] = g;
        }
    }

    /// Steps `steps` timesteps; an error says what went unstable.
    pub fn step(&mut self, steps: usize) -> Result<(), String> {
        for _ in 0..steps {
            self.set_gravity();
            self.integrate_wheels();
            self.integrate_yaws();
            self.data.step();
        }
        let warnings = self.data.warning();
        for (kind, what) in [
            (MjtWarning::mjWARN_BADQACC, "acceleration"),
            (MjtWarning::mjWARN_BADQVEL, "velocity"),
            (MjtWarning::mjWARN_BADQPOS, "position"),
            (MjtWarning::mjWARN_BADCTRL, "control"),
        ] {
            let bad = warnings[kind as usize].number;
            if bad > 0 {
                return Err(format!(
                    "the physics step went unstable at t = {:.3} s (MuJoCo: NaN, Inf or huge {what}, {bad} times)",
                    self.data.time()
                ));
            }
        }
        if let Some(k) = self.data.qpos().iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "the physics step went unstable at t = {:.3} s (qpos[{k}] is not finite)",
                self.data.time()
            ));
        }
        Ok(())
    }

    /// Angle (rad), speed (rad/s) and actuator torque (N·m) of yaw joint `u`.
    pub fn yaw(&self, u: usize) -> (f64, f64, f64) {
        let (q, v, p_term) = self.joint(self.ids.yaw_q[u], self.ids.yaw_v[u], self.ids.yaw_a[u]);
        let i_term = if self.yaw_ki > 0.0 {
            self.data.actuator_force()[self.ids.yaw_i[u]]
        } else {
            0.0
        };
        (q, v, p_term + i_term)
    }

    /// Angle, speed and torque of pitch joint `u`.
    pub fn pitch(&self, u: usize) -> (f64, f64, f64) {
        self.joint(
            self.ids.pitch_q[u],
            self.ids.pitch_v[u],
            self.ids.pitch_a[u],
        )
    }

    /// Angle, speed and torque of the active wheel of axle `u` (u ≥ 1), on the wheel's side of
    /// the belt.
    pub fn wheel(&self, u: usize) -> (f64, f64, f64) {
        let (q, v, p_term) = self.joint(
            self.ids.wheel_q[u],
            self.ids.wheel_v[u],
            self.ids.wheel_a[u],
        );
        let i_term = if u > 0 && self.wheel_ki > 0.0 {
            self.data.actuator_force()[self.ids.wheel_i[u]]
        } else {
            0.0
        };
        (q, v, p_term + i_term)
    }

    fn joint(&self, q: usize, v: usize, a: usize) -> (f64, f64, f64) {
        (
            self.data.qpos()[q],
            self.data.qvel()[v],
            self.data.actuator_force()[a],
        )
    }

    /// The body as MuJoCo has it: head tip, yaw joints, axles (the middle of each wheel pair)
    /// and link frames, in the world.
    pub fn body(&self) -> Body {
        let n = self.units;
        let xpos = self.data.xpos();
        let xmat = self.data.xmat();
        let v = |b: usize| Vector3::new(xpos[b][0], xpos[b][1], xpos[b][2]);
        let mut body = Body {
            units: n,
            head_m: v(self.ids.link_b[0]),
            yaw_m: [Vector3::zeros(); MAX_UNITS],
            axle_m: [Vector3::zeros(); MAX_UNITS],
            link: [Rotation3::identity(); 2 * MAX_UNITS],
        };
        for k in 0..2 * n {
            let m = xmat[self.ids.link_b[k]];
            // MuJoCo's xmat is row-major.
            body.link[k] = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
                m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8],
            ));
        }
        for u in 0..n {
            // Yaw joint u+1 is the origin of link 2u+2 (index 2u+1).
            body.yaw_m[u] = v(self.ids.link_b[2 * u + 1]);
            let [a, p] = self.ids.wheel_b[u];
            body.axle_m[u] = (v(a) + v(p)) * 0.5;
        }
        body
    }

    /// How many contacts of the last step are between a link (not a wheel) and the wall: a
    /// body whose zigzag gave way jams on its links.
    pub fn link_contacts(&self) -> usize {
        let geom_body = self.data.model().geom_bodyid();
        self.data
            .contact()
            .iter()
            .filter(|c| {
                [c.geom1, c.geom2].iter().any(|g| {
                    let b = geom_body[*g as usize] as usize;
                    self.ids.link_b.contains(&b)
                })
            })
            .count()
    }

    /// The sliding friction MuJoCo gave each contact of the last step, with whether a wheel
    /// (rather than a link) made it: what `[physics] friction` and `link_friction` became.
    pub fn contact_frictions(&self) -> Vec<(bool, f64)> {
        let geom_body = self.data.model().geom_bodyid();
        let wheel = |g: i32| self.ids.wheel_g.iter().flatten().any(|w| *w as i32 == g);
        self.data
            .contact()
            .iter()
            .filter(|c| {
                [c.geom1, c.geom2].iter().any(|g| {
                    wheel(*g) || self.ids.link_b.contains(&(geom_body[*g as usize] as usize))
                })
            })
            .map(|c| (wheel(c.geom1) || wheel(c.geom2), c.friction[0]))
            .collect()
    }

    /// Which of axle `u`'s two wheels (active, passive) touch the wall in the last step.
    pub fn wheels_touching(&self, u: usize) -> [bool; 2] {
        let mut touching = [false; 2];
        for con in self.data.contact() {
            for (side, g) in self.ids.wheel_g[u].iter().enumerate() {
                if con.geom1 == *g as i32 || con.geom2 == *g as i32 {
                    touching[side] = true;
                }
            }
        }
        touching
    }

    /// The centres of axle `u`'s two wheels (active, passive), m.
    pub fn wheel_centres(&self, u: usize) -> [Vector3<f64>; 2] {
        let xpos = self.data.xpos();
        self.ids.wheel_b[u].map(|b| Vector3::new(xpos[b][0], xpos[b][1], xpos[b][2]))
    }

    /// Per axle: the wall's normal force on its wheels (N) and, for the active wheel in contact,
    /// the speed of its rim relative to the wall along the link's e_r (m/s; 0 when it rolls).
    pub fn contacts(&self, force_n: &mut [f64; MAX_UNITS], slip_m_s: &mut [f64; MAX_UNITS]) {
        *force_n = [0.0; MAX_UNITS];
        *slip_m_s = [0.0; MAX_UNITS];
        let n = self.units;
        let contacts = self.data.contact();
        let xpos = self.data.xpos();
        for (c, con) in contacts.iter().enumerate() {
            for u in 0..n {
                for side in 0..2 {
                    let g = self.ids.wheel_g[u][side] as i32;
                    if con.geom1 != g && con.geom2 != g {
                        continue;
                    }
                    let f = self.data.contact_force(c);
                    force_n[u] += f[0].abs();
                    if side == 0 && u > 0 {
                        let b = self.ids.wheel_b[u][0];
                        let vel = self.data.object_velocity(MjtObjBase::mjOBJ_BODY, b, false);
                        let w = Vector3::new(vel[0], vel[1], vel[2]);
                        let lin = Vector3::new(vel[3], vel[4], vel[5]);
                        let r = Vector3::new(
                            con.pos[0] - xpos[b][0],
                            con.pos[1] - xpos[b][1],
                            con.pos[2] - xpos[b][2],
                        );
                        let e_r = self.body_axis_x(2 * u + 1);
                        slip_m_s[u] = (lin + w.cross(&r)).dot(&e_r);
                    }
                }
            }
        }
    }

    fn body_axis_x(&self, link: usize) -> Vector3<f64> {
        let m = self.data.xmat()[self.ids.link_b[link]];
        Vector3::new(m[0], m[3], m[6])
    }

    /// Contacts MuJoCo found in the last step.
    pub fn contact_count(&self) -> usize {
        self.data.ncon() as usize
    }

    /// The mass of every body, kg (the world's, 0, first).
    pub fn body_masses_kg(&self) -> &[f64] {
        self.data.model().body_mass()
    }

    /// Values in a [`Plant::snapshot_into`]: MuJoCo's integration state, one integral term
    /// per wheel servo and per yaw servo, and which yaw servos run theirs.
    pub fn snapshot_len(&self) -> usize {
        self.data.model().state_size(STATE_SPEC) + 2 * self.units + 1
    }

    /// Appends the plant's whole state to `out` ([`Plant::snapshot_len`] values): MuJoCo's
    /// integration state (`mjSTATE_INTEGRATION`: time, positions, velocities, actuator states,
    /// the solver's warm start, the controls, applied forces), the wheel servos' integral
    /// terms and the yaw servos', and the bits of the yaw servos that run theirs
    /// ([`Plant::set_braced_yaw`]). No allocation once `out` has the room.
    pub fn snapshot_into(&self, out: &mut Vec<f64>) {
        let at = out.len();
        let mj = self.data.model().state_size(STATE_SPEC);
        out.resize(at + mj, 0.0);
        self.data.read_state_into(STATE_SPEC, &mut out[at..]);
        out.extend_from_slice(&self.wheel_i_nm[..self.units]);
        out.extend_from_slice(&self.yaw_i_nm[..self.units]);
        out.push(f64::from_bits(u64::from(self.yaw_i_on)));
    }

    /// Puts the plant in the state `values` (a [`Plant::snapshot_into`] of a plant of the same
    /// model) and recomputes what follows from it (poses, contacts, actuator forces), so that
    /// it steps on exactly as the plant the snapshot was taken of. Values that do not fit are
    /// refused before anything is written.
    pub fn restore(&mut self, values: &[f64]) -> Result<(), String> {
        let mj = self.data.model().state_size(STATE_SPEC);
        let n = self.units;
        if values.len() != mj + 2 * n + 1 {
            return Err(format!(
                "{} state values, this model has {} ({mj} MuJoCo's, {n} wheel servos', {n} yaw \
                 servos', the yaw servos' integral bits)",
                values.len(),
                mj + 2 * n + 1
            ));
        }
        let bits = values[mj + 2 * n].to_bits();
        let Ok(yaw_i_on) = u32::try_from(bits) else {
            return Err(format!(
                "the yaw servos' integral bits {bits:#x} are beyond 32 servos"
            ));
        };
        if let Some(k) = values[..mj + 2 * n].iter().position(|v| !v.is_finite()) {
            return Err(format!("state value {k} is not finite"));
        }
        self.data
            .set_state(&values[..mj], STATE_SPEC)
            .map_err(|e| format!("MuJoCo refused the state: {e}"))?;
        self.wheel_i_nm[..n].copy_from_slice(&values[mj..mj + n]);
        self.yaw_i_nm[..n].copy_from_slice(&values[mj + n..mj + 2 * n]);
        // (A plant configured for every yaw servo keeps them all, whatever the snapshot's.)
        if self.yaw_i_joints == YawIntegralJoints::Braced {
            self.yaw_i_on = yaw_i_on;
        }
        self.set_gravity();
        self.data.forward();
        Ok(())
    }

    /// The full physics state (time, qpos, qvel, act), for determinism checks.
    pub fn state(&self) -> Vec<f64> {
        let mut s = vec![self.data.time()];
        s.extend_from_slice(self.data.qpos());
        s.extend_from_slice(self.data.qvel());
        s.extend_from_slice(self.data.act());
        s
    }
}

/// The physics plant as a servo backend.
pub struct Physics {
    plant: Plant,
    robot: RobotParams,
    designed: DesignedRoute,
    /// The pipe the model's walls are ([`model::built_bore`]): what the wheels are measured in.
    bore: Bore,
    physics: PhysicsConfig,
    model: Model,
    resolution_rad: f64,
    plans: PlanRing,
    /// The tick the plant's time stands at (lockstep).
    plant_tick: Option<u64>,
    /// Holding: the joint goals were set to where the joints were.
    holding: bool,
    failure: Option<String>,
    truth: Option<GroundTruth>,
    head_guess_s_m: f64,
    /// Worst penetration so far, m.
    pub worst_penetration_m: f64,
    /// Worst |slip| of a driven wheel in contact so far, m/s.
    pub worst_slip_m_s: f64,
    /// Worst joint torque so far as a fraction of the stall torque.
    pub worst_joint_load: f64,
    /// Ticks spent in the safe state.
    pub safe_ticks: u64,
    /// Wall time spent stepping MuJoCo.
    stepping: std::time::Duration,
    /// Servos made to stop answering (fault injection), and the faults counted.
    silencer: Silencer,
    /// The model's [`fingerprint`].
    fingerprint: u64,
}

impl Physics {
    /// The robot standing at `start` (the shape `fit` gives it, placed on the wall as the
    /// kinematic plant places it) in a model generated from the arguments.
    pub fn new(
        robot: RobotParams,
        designed: DesignedRoute,
        physics: PhysicsConfig,
        ticks_per_turn: u32,
        fit: Fit,
        start: &scheduler::Plan,
    ) -> Result<Physics, PlantError> {
        let model = start_model(&robot, &designed, &physics, fit, start)?;
        let mut plant = Plant::new(&model, &physics)?;
        // Until the first targets the plant holds (its safe state), the yaw integral terms too.
        plant.hold_yaw_integrals(true);
        let fingerprint = fingerprint(&model.xml);
        tracing::info!(
            wall_boxes = model.wall_boxes,
            rim_offset_mm = model.rim_offset_m * 1e3,
            link_mass_kg = model.link_mass_kg,
            timestep_s = physics.timestep_s,
            friction = physics.friction,
            belt_slip = physics.belt_slip,
            "physics plant built"
        );
        Ok(Physics {
            plant,
            robot,
            bore: model::built_bore(&designed),
            designed,
            physics,
            model,
            resolution_rad: std::f64::consts::TAU / ticks_per_turn as f64,
            plans: PlanRing::default(),
            plant_tick: None,
            holding: true,
            failure: None,
            truth: None,
            head_guess_s_m: start.head_s_m,
            worst_penetration_m: f64::NEG_INFINITY,
            worst_slip_m_s: 0.0,
            worst_joint_load: 0.0,
            safe_ticks: 0,
            stepping: std::time::Duration::ZERO,
            silencer: Silencer::new(DEFAULT_STALE_AFTER_NS),
            fingerprint,
        })
    }

    /// The same plant with a silenced servo going stale after `stale_after_ns` (the servo
    /// contract's `driver.stale_after_s`; [`DEFAULT_STALE_AFTER_NS`] otherwise).
    pub fn with_stale_after_ns(mut self, stale_after_ns: u64) -> Self {
        self.silencer = Silencer::new(stale_after_ns);
        self
    }

    /// Makes the servo in `role` stop answering from the next cycle on (`silent = false`:
    /// answering again): its reading freezes, ages and goes stale, as a dead servo on a bus.
    pub fn silence(&mut self, role: Role, silent: bool, now_ns: u64) {
        self.silencer.silence(role, silent, now_ns);
    }

    /// Values in a [`Physics::snapshot_into`].
    pub fn snapshot_len(&self) -> usize {
        SNAPSHOT_HEADER + self.plant.snapshot_len()
    }

    /// Writes the backend's whole state into `out` (cleared first; no allocation once it has
    /// the room): a header (the model's fingerprint, the plant's tick, whether it holds, the
    /// head's arc guess, safe-state ticks) and the plant's [`Plant::snapshot_into`]. A plant
    /// built the same way and given it by [`Physics::resume`] steps on bit-identically: a
    /// restarted simulator process goes on with the body's velocities, contacts and servo
    /// integrators, as the world would, instead of a body rebuilt standing still.
    pub fn snapshot_into(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&[
            f64::from_bits(SNAPSHOT_MAGIC),
            f64::from_bits(self.fingerprint),
            f64::from_bits(self.plant_tick.unwrap_or(u64::MAX)),
            if self.holding { 1.0 } else { 0.0 },
            self.head_guess_s_m,
            f64::from_bits(self.safe_ticks),
        ]);
        self.plant.snapshot_into(out);
    }

    /// Takes up the state of `snapshot` (a [`Physics::snapshot_into`] of a plant built from the
    /// same model). Refused, with the reason, when it is not one, was taken of another model
    /// (the config or the scenario changed), or does not fit this one; the plant is then as it
    /// was built.
    pub fn resume(&mut self, snapshot: &[f64]) -> Result<(), String> {
        if snapshot.len() < SNAPSHOT_HEADER || snapshot[0].to_bits() != SNAPSHOT_MAGIC {
            return Err("not a physics plant snapshot".into());
        }
        let theirs = snapshot[1].to_bits();
        if theirs != self.fingerprint {
            return Err(format!(
                "the snapshot is of another model (fingerprint {theirs:016x}, this model's \
                 {:016x}: the stack config or the scenario changed)",
                self.fingerprint
            ));
        }
        // A refused state leaves the plant untouched (checked before anything is written).
        self.plant.restore(&snapshot[SNAPSHOT_HEADER..])?;
        let tick = snapshot[2].to_bits();
        self.plant_tick = (tick != u64::MAX).then_some(tick);
        self.holding = snapshot[3] != 0.0;
        self.plant.hold_yaw_integrals(self.holding);
        self.head_guess_s_m = snapshot[4];
        self.safe_ticks = snapshot[5].to_bits();
        Ok(())
    }

    /// The plan of the targets last applied (what a restarted plant is rebuilt at).
    pub fn applied_plan(&self) -> Option<Plan> {
        self.plant_tick.and_then(|t| self.plans.of(t))
    }

    /// Simulated time per second of wall time spent stepping so far.
    pub fn real_time_factor(&self) -> f64 {
        let wall = self.stepping.as_secs_f64();
        if wall > 0.0 {
            self.plant.time_s() / wall
        } else {
            0.0
        }
    }

    /// The generated model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    fn quantise(&self, angle_rad: f64) -> f64 {
        (angle_rad / self.resolution_rad).round() * self.resolution_rad
    }

    /// A reading as an MX-64 reports it: its position in whole ticks of the resolution, its
    /// speed in whole units of [`SPEED_UNIT_RAD_S`] (so a servo that stands reads 0).
    fn quantised(&self, mut r: ServoReading) -> ServoReading {
        r.position_rad = self.quantise(r.position_rad);
        r.speed_rad_s = (r.speed_rad_s / SPEED_UNIT_RAD_S).round() * SPEED_UNIT_RAD_S;
        r
    }

    fn ground_truth(&mut self, safe: bool, tick: u64) -> GroundTruth {
        let n = self.robot.units();
        let body = self.plant.body();
        let mut truth = GroundTruth {
            units: n as u32,
            safe_state: safe as u8,
            plant: Backend::Physics as u8,
            ..Default::default()
        };
        truth.header.tick = tick;
        truth.head_m = body.head_m.into();
        let r = self.robot.wheel_radius_m;
        for a in 0..n {
            truth.axle_m[a] = body.axle_m[a].into();
            // The pair's outer rim edges, as the kinematic plant measures them.
            let pen = self.bore.wheel_penetration_m(
                &body.axle_m[a],
                &body.axle_direction(a),
                r,
                self.model.rim_offset_m,
            );
            truth.penetration_m[a] = pen;
            self.worst_penetration_m = self.worst_penetration_m.max(pen);
        }
        self.plant
            .contacts(&mut truth.contact_force_n, &mut truth.slip_m_s);
        for s in &truth.slip_m_s[..n] {
            self.worst_slip_m_s = self.worst_slip_m_s.max(s.abs());
        }
        let mut saturated = 0;
        for u in 0..n {
            let mut torques = [self.plant.yaw(u).2, 0.0];
            if u + 1 < n {
                torques[1] = self.plant.pitch(u).2;
            }
            for t in torques {
                let load = t.abs() / self.robot.joint_torque_nm;
                self.worst_joint_load = self.worst_joint_load.max(load);
                if load >= 0.999 {
                    saturated += 1;
                }
            }
        }
        truth.saturated_joints = saturated;
        let s = self
            .designed
            .curve
            .nearest_arc(&body.head_m, self.head_guess_s_m);
        if s.is_finite() {
            self.head_guess_s_m = s;
        }
        truth.head_s_m = self.head_guess_s_m;
        if let Some(plan) = self.plans.of(tick).and_then(|p| p.to_control().ok()) {
            truth.tracking_error_m =
                tracking_error_m(&body, &plan, &self.designed.curve, self.robot.link_length_m);
        }
        truth
    }
}

/// The model of `robot` standing at `start`: its angles from `fit`, placed on the wall, its
/// braced modules at bare contact ([`inserted_at_bare_contact`]).
pub fn start_model(
    robot: &RobotParams,
    designed: &DesignedRoute,
    physics: &PhysicsConfig,
    fit: Fit,
    start: &scheduler::Plan,
) -> Result<Model, PlantError> {
    let n = robot.units();
    let (curve, offset) = (&designed.curve, designed.curve_contact_offset_m);
    let start = &inserted_at_bare_contact(designed, start);
    let jt = targets(fit, curve, designed.contact(), start, robot);
    let braced = match fit {
        Fit::Paper => start.arcs(robot.link_length_m).axle_s_m,
        Fit::OnCurve => fit_on_curve(curve, designed.contact(), start, robot).axle_s_m,
    };
    let body = place_on_curve_at(
        &jt.yaw_rad[..n],
        &jt.pitch_rad[..n - 1],
        start,
        &braced,
        curve,
        offset,
        robot,
    );
    model::generate(
        robot,
        designed,
        physics,
        &Start {
            yaw_rad: &jt.yaw_rad[..n],
            pitch_rad: &jt.pitch_rad[..n - 1],
            head: model::head_pose(&body),
        },
    )
    .map_err(PlantError::Model)
}

/// `start` as the robot is put into the pipe: every braced module folded only as far as bare
/// contact (L = 4l cos Ψ_c: end wheels on the wall, the middle wheel touching the opposite
/// one), not to the commanded fold, whose press margin δ would start the middle wheels δ inside
/// the wall. The first targets then press them through the joints' torque, as a robot is
/// braced. (Started at the commanded fold, every run began with the wall throwing the wheels
/// out: 1.6–1.8 kN on one axle in the first 30 ms, the largest force of most runs.)
pub fn inserted_at_bare_contact(
    designed: &DesignedRoute,
    start: &scheduler::Plan,
) -> scheduler::Plan {
    let mut bare = *start;
    for j in 0..bare.modules {
        if bare.mode[j] == scheduler::Mode::AntiSlip {
            bare.length_m[j] = designed.anti_slip.l_contact_m;
        }
    }
    bare
}

impl ServoBackend for Physics {
    fn backend(&self) -> Backend {
        Backend::Physics
    }

    fn start(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        let n = self.robot.units();
        let steps_per_period = (dt_s / self.plant.timestep_s()).round().max(1.0) as usize;
        let (periods, tick, safe) = match command {
            Command::Track(t) => {
                let tick = t.header.tick;
                let periods = match self.plant_tick {
                    Some(at) => tick.saturating_sub(at).min(MAX_CATCH_UP_PERIODS),
                    None => 1,
                };
                self.plant_tick = Some(match self.plant_tick {
                    Some(at) => at + periods,
                    None => tick,
                });
                let slip = 1.0 - self.physics.belt_slip;
                let mut wheel = [0.0; MAX_UNITS];
                for u in 1..n {
                    wheel[u] = t.wheel_rad_s[u] * slip;
                }
                self.plant
                    .set_goals(&t.yaw_rad[..n], &t.pitch_rad[..n - 1], &wheel[..n]);
                self.plant.set_braced_yaw(t.braced_yaw);
                self.holding = false;
                self.plant.hold_yaw_integrals(false);
                (periods, tick, false)
            }
            Command::Hold(_) => {
                self.safe_ticks += 1;
                // The joints keep their last goals (a braced zigzag keeps pressing, as the
                // Dynamixel driver's hold does); the wheels stop.
                if !self.holding {
                    self.plant.stop_wheels();
                    self.plant.hold_yaw_integrals(true);
                    self.holding = true;
                }
                if let Some(at) = &mut self.plant_tick {
                    *at += 1;
                }
                (1, self.plant_tick.unwrap_or(0), true)
            }
        };
        if self.failure.is_none() {
            let t0 = std::time::Instant::now();
            if let Err(why) = self.plant.step(periods as usize * steps_per_period) {
                tracing::error!("{why}");
                self.failure = Some(why);
            }
            self.stepping += t0.elapsed();
        }
        let mut servo = ServoState {
            units: n as u32,
            safe_state: safe as u8,
            backend: Backend::Physics as u8,
            ..Default::default()
        };
        if let Command::Track(t) = command {
            servo.header.tick = t.header.tick;
            servo.header.origin_stamp_ns = t.header.origin_stamp_ns;
        }
        let tick = self.plant_tick.unwrap_or(tick);
        let failed = self.failure.is_some() as u8;
        let reading = |(q, v, torque): (f64, f64, f64), limit: f64, q_scale: f64| ServoReading {
            position_rad: q * q_scale,
            speed_rad_s: v * q_scale,
            load: (torque / limit).clamp(-1.0, 1.0),
            torque_on: 1,
            present: 1,
            stale: failed,
            ..Default::default()
        };
        let motor = 1.0 / (1.0 - self.physics.belt_slip);
        for u in 0..n {
            let y = self.quantised(reading(self.plant.yaw(u), self.robot.joint_torque_nm, 1.0));
            servo.yaw[u] = self.silencer.read(Role::Yaw(u), y, now_ns);
            if u + 1 < n {
                let p = reading(self.plant.pitch(u), self.robot.joint_torque_nm, 1.0);
                let p = self.quantised(p);
                servo.pitch[u] = self.silencer.read(Role::Pitch(u), p, now_ns);
            }
            if u > 0 {
                let w = reading(self.plant.wheel(u), self.robot.wheel_torque_nm, motor);
                let w = self.quantised(w);
                servo.wheel[u] = self.silencer.read(Role::Wheel(u), w, now_ns);
            }
        }
        let mut truth = self.ground_truth(safe, tick);
        truth.header.origin_stamp_ns = servo.header.origin_stamp_ns;
        self.truth = Some(truth);
        servo
    }

    fn observe_plan(&mut self, plan: &Plan) {
        self.plans.observe(plan);
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        self.truth
    }

    fn failure(&self) -> Option<String> {
        self.failure.clone()
    }

    fn plant_tick(&self) -> Option<u64> {
        self.plant_tick
    }

    fn faults(&self) -> u64 {
        self.silencer.faults()
    }
}
