//! The fixed-layout payloads of every topic: `#[repr(C)]`, [`ZeroCopySend`], fixed arrays sized
//! for the largest supported robot with a count, no pointers, a versioned `type_name` and a
//! compile-time size check (a layout change must bump the version in the type name).
//!
//! Every message starts with a [`Header`]: a per-publisher sequence number (gaps mean lost
//! messages), the control tick it belongs to, its own stamp and the stamp of the operator input
//! it descends from, so latency can be traced end to end.

pub use crate::codes::{
    Backend, FittingKind, HoldReason, InvalidCode, ProcessKind, ProcessState, RouteVerdict, Source,
};
use iceoryx2::prelude::ZeroCopySend;
use pipesnake_control::curve::{Curve, Pose, Segment};
use pipesnake_control::geometry::Contact;
use pipesnake_control::joints;
use pipesnake_control::route::{Fitting, TeeOutlet};
use pipesnake_control::route::{Region, Regions};
use pipesnake_control::scheduler::{self, Anchor, Mode};
use pipesnake_control::{Error, MAX_MODULES, MAX_REGIONS, MAX_SEGMENTS, MAX_UNITS};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Common header of every message.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
pub struct Header {
    /// Sequence number per publisher, from 1; a gap means lost messages.
    pub seq: u64,
    /// Control tick the message belongs to.
    pub tick: u64,
    /// When the message was published, CLOCK_MONOTONIC ns.
    pub stamp_ns: u64,
    /// Stamp of the operator input this message descends from, CLOCK_MONOTONIC ns.
    pub origin_stamp_ns: u64,
}

/// The operator's command, published by the input process at a fixed rate (a heartbeat).
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/OperatorCommand/v4")]
pub struct OperatorCommand {
    /// Header. Made on this machine, `origin_stamp_ns` equals `stamp_ns`; carried from the
    /// operator's station by the link, `origin_stamp_ns` is the robot link's lower bound on
    /// when the station sent it, in this machine's clock (its ping's stamp plus the time the
    /// station held the ping: never later than the truth), and the planner judges the
    /// command's freshness by it.
    pub header: Header,
    /// Carried from the operator's station: the station's own stamp of the command, in the
    /// station's clock (CLOCK_MONOTONIC there, ns); 0 when made on this machine.
    pub station_stamp_ns: u64,
    /// Requested head speed ṡ_h,add along the curve, m/s (0 unless `enable`).
    pub head_speed_m_s: f64,
    /// Additional wheel speed ω_add, rad/s (0 unless `enable`).
    pub omega_add_rad_s: f64,
    /// 1 while the enable (dead-man) button is held.
    pub enable: u8,
    /// 1 while the emergency stop is pressed (latched by the planner until released).
    pub estop: u8,
    /// Where the command came from ([`Source`]: 0 gamepad, 1 scripted operator).
    pub source: u8,
    /// 1 when the gamepad is connected (always 1 for the script).
    pub connected: u8,
    /// The operator's switch of the position loop ([`LoopSwitch`]: 0 as the stack config says,
    /// 1 on, 2 off); sent with every command, whether the robot moves or not.
    pub position_loop: u8,
    /// Padding.
    pub reserved: [u8; 3],
}

impl OperatorCommand {
    /// Where the command came from.
    pub fn source(&self) -> Result<Source, InvalidCode> {
        Source::try_from(self.source)
    }
}

/// The planner's output for one control tick (Section 5.2).
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/Plan/v6")]
pub struct Plan {
    /// Header; `tick` is the control tick.
    pub header: Header,
    /// Control period the rates refer to, s.
    pub dt_s: f64,
    /// Head position s_h, m.
    pub head_s_m: f64,
    /// ṡ_h over the last tick, m/s.
    pub head_rate_m_s: f64,
    /// ω_add, rad/s.
    pub omega_add_rad_s: f64,
    /// L_j, m.
    pub length_m: [f64; MAX_MODULES],
    /// L̇_j over the last tick, m/s.
    pub length_rate_m_s: [f64; MAX_MODULES],
    /// s_h − s_h of the tick before, m, exactly (the kinematics rebuild the last tick's body
    /// from it bit for bit; `head_rate_m_s` is it over dt, rounded). Valid when `step_known`.
    #[serde(default)]
    pub head_step_m: f64,
    /// L_j − L_j of the tick before, m. Valid when `step_known`.
    #[serde(default)]
    pub length_step_m: [f64; MAX_MODULES],
    /// Mode of each module (`Mode as u8`: 0 anti-slip, 1 extending, 2 normal, 3 contracting).
    pub mode: [u8; MAX_MODULES],
    /// Region each module is passing, 255 for none.
    pub region: [u8; MAX_MODULES],
    /// Mode of each module at the tick before. Valid when `step_known`.
    #[serde(default)]
    pub mode_before: [u8; MAX_MODULES],
    /// Number of modules m.
    pub modules: u32,
    /// Transitions started so far.
    pub transitions: u32,
    /// Version of the target curve this plan refers to.
    pub curve_version: u32,
    /// Regions the whole body has passed.
    pub regions_passed: u32,
    /// Regions on the route.
    pub regions_total: u32,
    /// Which end of the transitioning module stays put (`Anchor as u8`: 0 front, 1 rear).
    pub anchor: u8,
    /// 1 while the emergency stop is latched.
    pub estop: u8,
    /// 1 once the head is at the route's end with every region passed.
    pub finished: u8,
    /// 1 while the operator input is fresh (a heartbeat within the deadline).
    pub operator_fresh: u8,
    /// Why this tick held the robot still ([`HoldReason`]: 0 moving, 1 no fresh operator
    /// command, 2 dead-man released, 3 emergency stop latched, 4 servos in their safe state or
    /// not yet reporting, 5 servos blind (state late or most servos stale: a fault), 6 a servo
    /// shut itself down (a fault), 7 the servos behind the plan by more than 5 ticks).
    pub hold: u8,
    /// 1 when the servos allowed moving at this tick: fresh state, most servos answering, none
    /// with torque off, out of the safe state, keeping up with the plan (the planner's input).
    pub robot_ready: u8,
    /// 1: `head_step_m`, `length_step_m` and `mode_before` hold the tick before; 0 in a plan
    /// logged before v5 (absent there), whose steps are the rates times dt.
    #[serde(default)]
    pub step_known: u8,
    /// How the body is moved (`ShiftMethod as u8`: 0 the paper's module-wise control, 1 the
    /// link-wise shift of its refs. [22, 29], `pipesnake_control::shift`). Link-wise, every
    /// plan is the starting one carried on unmoved and the body slides `shift_m` along it.
    /// Absent before v6: module-wise.
    #[serde(default)]
    pub method: u8,
    /// Padding.
    pub reserved: [u8; 4],
    /// `header.seq` of the operator command this tick used (0: none was fresh), so a replay can
    /// re-run the planner from the logged commands.
    pub operator_seq: u64,
    /// The tick's scheduled wake-up, CLOCK_MONOTONIC ns (`header.stamp_ns − deadline_ns` is the
    /// planner's wake-up jitter plus its compute time).
    pub deadline_ns: u64,
    /// The position loop this tick: its estimate, its ω_add and the operator's.
    pub position: PositionReport,
    /// Link-wise shift: how far the body has slid along its backbone since the start, d, m
    /// (0 module-wise; absent before v6).
    #[serde(default)]
    pub shift_m: f64,
    /// ḋ over the last tick, m/s (0 module-wise; absent before v6).
    #[serde(default)]
    pub shift_rate_m_s: f64,
}

/// What the planner's position loop (`pipesnake_control::position`) estimated and did in one
/// tick. With the loop off only the operator's ω_add is set.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
pub struct PositionReport {
    /// `header.tick` of the servo state the estimate came from (0: none).
    pub servo_tick: u64,
    /// `header.stamp_ns` of that servo state (a replay finds it in the log by this; 0: none).
    pub servo_stamp_ns: u64,
    /// The plan's head arc at `servo_tick`, m.
    pub plan_head_s_m: f64,
    /// The estimated lag of the body behind that plan, m (positive: behind).
    pub lag_m: f64,
    /// σ of the lag, m.
    pub sigma_m: f64,
    /// RMS residual of the posture fit, rad.
    pub residual_rad: f64,
    /// The learned belt-slip ratio.
    pub slip_ratio: f64,
    /// The loop's ω_add, rad/s.
    pub omega_add_auto_rad_s: f64,
    /// The operator's ω_add, rad/s (the plan's `omega_add_rad_s` is their sum).
    pub omega_add_operator_rad_s: f64,
    /// Where the estimate came from (`pipesnake_control::position::Source`: 0 none, 1 odometry,
    /// 2 posture).
    pub source: u8,
    /// The loop's state (`LoopState`: 0 off, or not acting this tick because the robot held for
    /// another reason, the estimate still updated; 1 tracking, 2 holding s_h, 3 lost).
    pub state: u8,
    /// Why it is lost (`LoopLost`: 0 not lost, 1 no servo state, 2 servo state late or blind,
    /// 3 no plan for the servo state's tick, 4 no estimate: no posture fix yet or odometry's σ too
    /// large, 5 an odometry wheel stuck: `stuck_wheels`).
    pub lost: u8,
    /// The operator's switch in force this tick ([`LoopSwitch`]: 0 the stack config's
    /// `enabled`, 1 on, 2 off).
    pub switch: u8,
    /// Bit a set: the motor of wheel axle a + 1, an odometry wheel, does not roll what it was
    /// commanded (stuck); the estimate is lost while any is.
    pub stuck_wheels: u32,
}

/// The operator's switch of the position loop (`OperatorCommand::position_loop`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum LoopSwitch {
    /// As `[planner.position_loop] enabled` says.
    #[default]
    Config = 0,
    /// On, whatever the config says.
    On = 1,
    /// Off, whatever the config says.
    Off = 2,
}

impl LoopSwitch {
    /// Decodes the `repr(u8)` value.
    pub fn from_u8(v: u8) -> Option<LoopSwitch> {
        match v {
            0 => Some(LoopSwitch::Config),
            1 => Some(LoopSwitch::On),
            2 => Some(LoopSwitch::Off),
            _ => None,
        }
    }

    /// Whether the loop runs under this switch when the config says `enabled`.
    pub fn on(self, enabled: bool) -> bool {
        match self {
            LoopSwitch::Config => enabled,
            LoopSwitch::On => true,
            LoopSwitch::Off => false,
        }
    }
}

/// Why the position loop has no estimate (`PositionReport::lost`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum LoopLost {
    /// Not lost.
    No = 0,
    /// No servo state has arrived.
    NoServoState = 1,
    /// The servo state is late or the servos are blind.
    ServosBlind = 2,
    /// The servo state names a tick whose plan the planner no longer has.
    NoPlan = 3,
    /// No posture fix yet, or odometry's σ grew too large.
    NoEstimate = 4,
    /// An odometry wheel's motor does not roll what it was commanded.
    WheelStuck = 5,
}

impl Plan {
    /// Why this tick held the robot still.
    pub fn hold(&self) -> Result<HoldReason, InvalidCode> {
        HoldReason::try_from(self.hold)
    }

    /// The scheduler's state carried by this message.
    pub fn to_control(&self) -> Result<scheduler::Plan, String> {
        let modules = self.modules as usize;
        if modules == 0 || modules > MAX_MODULES {
            return Err(format!(
                "plan.modules = {modules}: expected 1..={MAX_MODULES}"
            ));
        }
        let mut mode = [Mode::AntiSlip; MAX_MODULES];
        for j in 0..modules {
            mode[j] = Mode::from_u8(self.mode[j])
                .ok_or_else(|| format!("plan.mode[{j}] = {}: not a mode", self.mode[j]))?;
        }
        let step = match self.step_known {
            0 => scheduler::Step::from_rates(self.head_rate_m_s, &self.length_rate_m_s, self.dt_s),
            1 => {
                let mut before = [Mode::AntiSlip; MAX_MODULES];
                for j in 0..modules {
                    before[j] = Mode::from_u8(self.mode_before[j]).ok_or_else(|| {
                        format!(
                            "plan.mode_before[{j}] = {}: not a mode",
                            self.mode_before[j]
                        )
                    })?;
                }
                scheduler::Step {
                    head_m: self.head_step_m,
                    length_m: self.length_step_m,
                    mode_before: Some(before),
                }
            }
            k => return Err(format!("plan.step_known = {k}: expected 0 or 1")),
        };
        Ok(scheduler::Plan {
            tick: self.header.tick,
            dt_s: self.dt_s,
            modules,
            head_s_m: self.head_s_m,
            head_rate_m_s: self.head_rate_m_s,
            mode,
            length_m: self.length_m,
            length_rate_m_s: self.length_rate_m_s,
            region: self.region,
            anchor: match self.anchor {
                0 => Anchor::Front,
                1 => Anchor::Rear,
                a => return Err(format!("plan.anchor = {a}: expected 0 (front) or 1 (rear)")),
            },
            omega_add_rad_s: self.omega_add_rad_s,
            transitions: self.transitions,
            step,
        })
    }

    /// Fills the scheduler fields from `p` (header and status fields are left to the caller).
    pub fn set_from_control(&mut self, p: &scheduler::Plan) {
        self.header.tick = p.tick;
        self.dt_s = p.dt_s;
        self.modules = p.modules as u32;
        self.head_s_m = p.head_s_m;
        self.head_rate_m_s = p.head_rate_m_s;
        self.length_m = p.length_m;
        self.length_rate_m_s = p.length_rate_m_s;
        for j in 0..MAX_MODULES {
            self.mode[j] = p.mode[j] as u8;
        }
        self.region = p.region;
        self.anchor = p.anchor as u8;
        self.omega_add_rad_s = p.omega_add_rad_s;
        self.transitions = p.transitions;
        self.head_step_m = p.step.head_m;
        self.length_step_m = p.step.length_m;
        match p.step.mode_before {
            Some(before) => {
                for j in 0..MAX_MODULES {
                    self.mode_before[j] = before[j] as u8;
                }
                self.step_known = 1;
            }
            None => {
                self.mode_before = [0; MAX_MODULES];
                self.step_known = 0;
            }
        }
    }
}

/// The target curve (eq. 1) with its regions; published rarely, with history so that a late or
/// restarted subscriber gets it at once.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/TargetCurve/v3")]
pub struct TargetCurve {
    /// Header.
    pub header: Header,
    /// Version, incremented whenever the curve changes.
    pub version: u32,
    /// Number of segments.
    pub segment_count: u32,
    /// Number of regions.
    pub region_count: u32,
    /// Padding.
    pub reserved: u32,
    /// c(0), world, m.
    pub origin_position_m: [f64; 3],
    /// Frame at s = 0, row-major 3×3 (columns e_r, e_p, e_y in world coordinates).
    pub origin_rotation: [f64; 9],
    /// Segments: [length_m, κ_p rad/m, κ_y rad/m].
    pub segments: [[f64; 3]; MAX_SEGMENTS],
    /// Curved regions: [start_s_m, end_s_m].
    pub regions: [[f64; 2]; MAX_REGIONS],
    /// Arc of the route's end, m.
    pub end_s_m: f64,
    /// The wheels' contact line lies this far from the curve along −e_y, m (0 when the curve is
    /// the contact line, wall mode).
    pub contact_offset_m: f64,
    /// And this far from the pipe's centre axis, m (D_eff/2 − r: where an axle beside the line
    /// meets the round wall, the on-curve fit's F7; new in v3, [`AXLE_RADIUS_NOT_LOGGED`] in a
    /// log from before).
    #[serde(default)]
    pub axle_radius_m: f64,
}

/// What a `TargetCurve` read from a log written before `pipesnake/TargetCurve/v3` has for
/// `axle_radius_m` (which it did not record; no pipe has an axle line on its axis).
pub const AXLE_RADIUS_NOT_LOGGED: f64 = 0.0;

impl TargetCurve {
    /// Encodes a curve and its regions.
    pub fn from_control(
        version: u32,
        curve: &Curve,
        regions: &Regions,
        end_s_m: f64,
        contact: Contact,
    ) -> Self {
        let mut m = TargetCurve {
            version,
            end_s_m,
            contact_offset_m: contact.offset_m,
            axle_radius_m: contact.axle_radius_m,
            ..Default::default()
        };
        let o = curve.origin();
        m.origin_position_m = [o.position_m.x, o.position_m.y, o.position_m.z];
        let r = o.rotation.matrix();
        for i in 0..3 {
            for j in 0..3 {
                m.origin_rotation[3 * i + j] = r[(i, j)];
            }
        }
        m.segment_count = curve.segments().len() as u32;
        for (k, s) in curve.segments().iter().enumerate() {
            m.segments[k] = [s.length_m, s.kappa_p_per_m, s.kappa_y_per_m];
        }
        m.region_count = regions.as_slice().len() as u32;
        for (k, r) in regions.as_slice().iter().enumerate() {
            m.regions[k] = [r.start_s_m, r.end_s_m];
        }
        m
    }

    /// Where the wheels meet the pipe, as logged (not checked: the kinematics checks it).
    pub fn contact(&self) -> Contact {
        Contact {
            offset_m: self.contact_offset_m,
            axle_radius_m: self.axle_radius_m,
        }
    }

    /// Decodes the curve and its regions.
    pub fn to_control(&self) -> Result<(Curve, Regions), Error> {
        let n = (self.segment_count as usize).min(MAX_SEGMENTS + 1);
        let nr = (self.region_count as usize).min(MAX_REGIONS + 1);
        if n > MAX_SEGMENTS || nr > MAX_REGIONS {
            return Err(Error::Capacity {
                what: "curve message entries",
                needed: n.max(nr),
                capacity: MAX_SEGMENTS,
            });
        }
        let segs: Vec<Segment> = self.segments[..n]
            .iter()
            .map(|s| Segment {
                length_m: s[0],
                kappa_p_per_m: s[1],
                kappa_y_per_m: s[2],
            })
            .collect();
        let p = self.origin_position_m;
        let m = nalgebra_matrix(&self.origin_rotation);
        let pose = Pose {
            position_m: p.into(),
            rotation: m,
        };
        let curve = Curve::new(pose, &segs)?;
        let regs: Vec<Region> = self.regions[..nr]
            .iter()
            .map(|r| Region {
                start_s_m: r[0],
                end_s_m: r[1],
            })
            .collect();
        Ok((curve, Regions::new(&regs)?))
    }
}

fn nalgebra_matrix(r: &[f64; 9]) -> pipesnake_control::curve::Rotation {
    pipesnake_control::curve::Rotation::from_matrix_unchecked(
        pipesnake_control::curve::Matrix3::from_row_slice(r),
    )
}

/// What a `JointTargets` read from a log written before `pipesnake/JointTargets/v3` has for
/// `braced_yaw` (which it did not record; no robot has 32 yaw joints).
pub const BRACED_YAW_NOT_LOGGED: u32 = u32::MAX;

fn braced_yaw_not_logged() -> u32 {
    BRACED_YAW_NOT_LOGGED
}

/// Joint and wheel targets for one tick (eqs. 3–8), kinematics → servo-driver | simulator.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/JointTargets/v3")]
pub struct JointTargets {
    /// Header; `tick` is the plan's tick.
    pub header: Header,
    /// φ_i,d, rad (index i−1).
    pub yaw_rad: [f64; MAX_UNITS],
    /// ψ_i,d, rad (index i−1; n − 1 of them).
    pub pitch_rad: [f64; MAX_UNITS],
    /// ω of wheel axle i, rad/s (index i−1; axle 1 is not driven).
    pub wheel_rad_s: [f64; MAX_UNITS],
    /// Number of units n.
    pub units: u32,
    /// Bit i: yaw joint i+1 clamped to its limit.
    pub yaw_clamped: u32,
    /// Bit i: pitch joint i+1 clamped.
    pub pitch_clamped: u32,
    /// Bit i: wheel i+1 clamped.
    pub wheel_clamped: u32,
    /// Version of the curve used.
    pub curve_version: u32,
    /// Bit i: yaw joint i+1 belongs to a module braced in anti-slip mode (the head unit's yaw
    /// joint goes with module 1; `pipesnake_control::joints::braced_yaw_joints`). A backend
    /// whose yaw servos have an integral term runs it on these (`[physics]
    /// yaw_integral_joints`, `[driver] yaw_i_gain_joints`): braced, a yaw servo that gives
    /// under the wheels' sideways forces lets the body twist round the pipe. Logs from before
    /// `JointTargets/v3` read [`BRACED_YAW_NOT_LOGGED`].
    #[serde(default = "braced_yaw_not_logged")]
    pub braced_yaw: u32,
    /// 1: hold the joints where they are and stop the wheels (estop, stale operator).
    pub hold: u8,
    /// Padding.
    pub reserved: [u8; 7],
    /// When the kinematics process took the plan of `header.tick` in, CLOCK_MONOTONIC ns
    /// (`header.stamp_ns` minus this is the computation, eqs. 3–8).
    pub plan_received_ns: u64,
}

impl JointTargets {
    /// Copies the computed targets in.
    pub fn set_from_control(&mut self, t: &joints::JointTargets) {
        self.units = t.units as u32;
        self.yaw_rad = t.yaw_rad;
        self.pitch_rad = t.pitch_rad;
        self.wheel_rad_s = t.wheel_rad_s;
        self.yaw_clamped = t.yaw_clamped;
        self.pitch_clamped = t.pitch_clamped;
        self.wheel_clamped = t.wheel_clamped;
    }
}

/// One servo's reading. Every backend of the servo contract (`pipesnake-servo`) fills these
/// fields with the same meaning, and its conformance suite checks it.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
pub struct ServoReading {
    /// Present position, rad. Joints: the joint angle in the crate convention. Wheels: the
    /// wheel's angle accumulated since the backend started (unwrapped across turns), positive
    /// in the direction a positive `JointTargets::wheel_rad_s` turns it.
    pub position_rad: f64,
    /// Present speed, rad/s, measured (joints and wheels), same sign as `position_rad`.
    pub speed_rad_s: f64,
    /// Present load as a signed fraction of the servo's stall torque (MX-64: 7.3 N·m at
    /// 14.8 V), −1..1, positive when the servo pushes toward positive angles. The kinematic
    /// backend has no forces and reports 0.
    pub load: f64,
    /// Age of this reading, ns: time since the servo last gave a valid reading (0 when it was
    /// read in this cycle).
    pub age_ns: u64,
    /// Faults counted since start (timeouts, corrupt replies, error bits).
    pub faults: u32,
    /// Goals clamped to this servo's limits since start (angle range; wheel speed).
    pub clamped: u32,
    /// Dynamixel error bits of the last status packet.
    pub error_bits: u8,
    /// 1 when the servo has not answered within the staleness limit.
    pub stale: u8,
    /// 1 when torque is enabled.
    pub torque_on: u8,
    /// 1 when the servo is configured on this robot.
    pub present: u8,
    /// Padding.
    pub reserved: [u8; 4],
}

/// Servo state: every joint and wheel servo, servo-driver | simulator → planner, logger.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/ServoState/v3")]
pub struct ServoState {
    /// Header; `tick` is the tick of the joint targets last applied, also while the servos hold
    /// (a restarted planner or plant checks its saved state against it).
    pub header: Header,
    /// Yaw joint servos (index i−1).
    pub yaw: [ServoReading; MAX_UNITS],
    /// Pitch joint servos (index i−1).
    pub pitch: [ServoReading; MAX_UNITS],
    /// Wheel servos of axle i (index i−1; axle 1 has none).
    pub wheel: [ServoReading; MAX_UNITS],
    /// Number of units n.
    pub units: u32,
    /// 1 while the safe state is held (joints held with torque on, wheels stopped).
    pub safe_state: u8,
    /// Which backend of the servo contract ([`Backend`]: 0 kinematic simulator, 1 Dynamixel
    /// bus, 2 physics plant).
    pub backend: u8,
    /// Padding.
    pub reserved: [u8; 2],
    /// When the joint targets of `header.tick` were taken in, CLOCK_MONOTONIC ns (0: none).
    pub targets_received_ns: u64,
    /// When the command built from them was handed to the serial port (the driver) or applied
    /// (the simulator), CLOCK_MONOTONIC ns (0: no command this cycle).
    pub command_written_ns: u64,
}

impl ServoState {
    /// Which backend produced it.
    pub fn backend(&self) -> Result<Backend, InvalidCode> {
        Backend::try_from(self.backend)
    }

    /// Every servo of the robot with its name: yaw 1..n, pitch 1..n−1, wheel 2..n (axle 1 has
    /// none), at most 3·[`MAX_UNITS`].
    pub fn servos(&self) -> impl Iterator<Item = (ServoName, &ServoReading)> {
        let n = (self.units as usize).min(MAX_UNITS);
        let yaw = (0..n).map(move |u| (ServoName::Yaw(u + 1), &self.yaw[u]));
        let pitch =
            (0..n.saturating_sub(1)).map(move |u| (ServoName::Pitch(u + 1), &self.pitch[u]));
        let wheel = (1..n).map(move |u| (ServoName::Wheel(u + 1), &self.wheel[u]));
        yaw.chain(pitch).chain(wheel)
    }

    /// Blind: most configured servos stale (more than half), so nobody knows where the body is.
    pub fn blind(&self) -> bool {
        let (mut all, mut stale) = (0, 0);
        for (_, r) in self.servos().filter(|(_, r)| r.present != 0) {
            all += 1;
            stale += (r.stale != 0) as usize;
        }
        all > 0 && 2 * stale > all
    }

    /// The first servo that answers with its torque off: one that shut itself down (the safe
    /// state keeps torque on everywhere, so a backend never reports this of its own accord).
    pub fn shut_down(&self) -> Option<ServoName> {
        self.servos()
            .find(|(_, r)| r.present != 0 && r.stale == 0 && r.torque_on == 0)
            .map(|(n, _)| n)
    }
}

/// A servo by its role, 1-based as the paper numbers joints and axles (`yaw 3`, `wheel 7`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServoName {
    /// Yaw joint i.
    Yaw(usize),
    /// Pitch joint i.
    Pitch(usize),
    /// Wheel of axle i.
    Wheel(usize),
}

impl std::fmt::Display for ServoName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ServoName::Yaw(i) => write!(f, "yaw {i}"),
            ServoName::Pitch(i) => write!(f, "pitch {i}"),
            ServoName::Wheel(i) => write!(f, "wheel {i}"),
        }
    }
}

/// What the simulator knows and a real robot does not: where the body is in the pipe.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/GroundTruth/v2")]
pub struct GroundTruth {
    /// Header.
    pub header: Header,
    /// Head tip in the world, m.
    pub head_m: [f64; 3],
    /// Wheel axle i in the world, m.
    pub axle_m: [[f64; 3]; MAX_UNITS],
    /// How far each wheel reaches beyond the bore's wall, m (negative: clearance).
    pub penetration_m: [f64; MAX_UNITS],
    /// Slip of each driven wheel in contact: commanded rim speed minus the contact point's
    /// speed along the wall, m/s.
    pub slip_m_s: [f64; MAX_UNITS],
    /// Arc of the head on the curve from the body's odometry, m.
    pub head_s_m: f64,
    /// Worst distance of a normal-mode joint from the target curve, m.
    pub tracking_error_m: f64,
    /// Normal force the wall exerts on the wheels of axle i (both wheels), N; 0 in the
    /// kinematic plant, which has no forces.
    pub contact_force_n: [f64; MAX_UNITS],
    /// Joints whose actuator torque is at its limit (the servo's stall torque) this tick.
    pub saturated_joints: u32,
    /// Number of units n.
    pub units: u32,
    /// 1 while the simulated servos hold the safe state.
    pub safe_state: u8,
    /// Which plant computed this ([`crate::codes::Backend`]).
    pub plant: u8,
    /// Padding.
    pub reserved: [u8; 6],
}

/// A process's health, every process → supervisor, logger.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/Health/v3")]
pub struct Health {
    /// Header.
    pub header: Header,
    /// Iterations of the process's loop.
    pub loops: u64,
    /// Faults counted.
    pub faults: u64,
    /// Process id.
    pub pid: u32,
    /// Which process ([`ProcessKind`]).
    pub process: u8,
    /// Its state ([`ProcessState`]: 0 starting, 1 running, 2 degraded, 3 stopping).
    pub state: u8,
    /// Padding.
    pub reserved: [u8; 2],
    /// Messages this process missed on its inputs, from sequence numbers.
    pub input_gaps: u64,
    /// Messages this process received on its main input.
    pub input_received: u64,
}

impl Health {
    /// Which process sent it.
    pub fn process(&self) -> Result<ProcessKind, InvalidCode> {
        ProcessKind::try_from(self.process)
    }

    /// The process's state.
    pub fn state(&self) -> Result<ProcessState, InvalidCode> {
        ProcessState::try_from(self.state)
    }
}

/// A fitting the operator chose for a live route (input → planner): the next piece of pipe,
/// seen in the head camera as the robot gets there. Sent while the operator cycles through the
/// pre-designed fittings (`confirmed` 0: what the station shows as selected) and, confirmed,
/// again until the planner's [`RouteStatus`] answers it (a choice is idempotent: `index` names
/// the place in the route, so a resent choice is never appended twice).
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/RouteChoice/v1")]
pub struct RouteChoice {
    /// Header.
    pub header: Header,
    /// Which fitting of the route this is, from 0 at the entrance: the planner takes a choice
    /// only for the first fitting it does not know yet.
    pub index: u32,
    /// The fitting's shape ([`FittingKind`]).
    pub kind: u8,
    /// 1 once the operator confirmed it; 0 while it is only selected.
    pub confirmed: u8,
    /// Padding.
    pub reserved: [u8; 2],
    /// Straight: its length; tee run: the run's length, m.
    pub length_m: f64,
    /// Elbow: its bend angle; tee: the branch angle, rad.
    pub angle_rad: f64,
    /// Elbow: its centreline radius; tee: the branch sweep's, m.
    pub radius_m: f64,
    /// Elbow, tee: the direction of the bend or branch about the pipe axis (the control
    /// crate's conventions), rad.
    pub direction_rad: f64,
}

impl RouteChoice {
    /// The choice of `fitting` as fitting `index` of the route (confirmed).
    pub fn of(index: u32, fitting: &Fitting) -> RouteChoice {
        let mut c = RouteChoice {
            index,
            confirmed: 1,
            ..Default::default()
        };
        match *fitting {
            Fitting::Straight { length_m } => {
                c.kind = FittingKind::Straight as u8;
                c.length_m = length_m;
            }
            Fitting::Elbow {
                angle_rad,
                radius_m,
                direction_rad,
            } => {
                c.kind = FittingKind::Elbow as u8;
                (c.angle_rad, c.radius_m, c.direction_rad) = (angle_rad, radius_m, direction_rad);
            }
            Fitting::Tee {
                outlet,
                sweep_radius_m,
                branch_angle_rad,
                direction_rad,
                run_length_m,
            } => {
                c.kind = match outlet {
                    TeeOutlet::Run => FittingKind::TeeRun,
                    TeeOutlet::Branch => FittingKind::TeeBranch,
                } as u8;
                (c.length_m, c.angle_rad, c.radius_m, c.direction_rad) = (
                    run_length_m,
                    branch_angle_rad,
                    sweep_radius_m,
                    direction_rad,
                );
            }
        }
        c
    }

    /// The fitting chosen (its sizes are checked where the route is designed).
    pub fn fitting(&self) -> Result<Fitting, InvalidCode> {
        let tee = |outlet| Fitting::Tee {
            outlet,
            sweep_radius_m: self.radius_m,
            branch_angle_rad: self.angle_rad,
            direction_rad: self.direction_rad,
            run_length_m: self.length_m,
        };
        Ok(match FittingKind::try_from(self.kind)? {
            FittingKind::Straight => Fitting::Straight {
                length_m: self.length_m,
            },
            FittingKind::Elbow => Fitting::Elbow {
                angle_rad: self.angle_rad,
                radius_m: self.radius_m,
                direction_rad: self.direction_rad,
            },
            FittingKind::TeeRun => tee(TeeOutlet::Run),
            FittingKind::TeeBranch => tee(TeeOutlet::Branch),
        })
    }
}

/// Longest reason a [`RouteStatus`] carries, bytes of UTF-8.
pub const ROUTE_REASON_BYTES: usize = 128;

/// The route the planner knows and its verdict on the operator's last choice (planner → input,
/// view, station), published when either changes and every second.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[repr(C)]
#[type_name("pipesnake/RouteStatus/v1")]
pub struct RouteStatus {
    /// Header; `tick` is the first plan's that follows the verdict (replay applies the choice
    /// before that tick).
    pub header: Header,
    /// Stamp (`header.stamp_ns`) of the choice the verdict is for; 0 before any.
    pub choice_stamp_ns: u64,
    /// Fittings known, from the entrance.
    pub known_fittings: u32,
    /// The curve version that holds them.
    pub curve_version: u32,
    /// Arc where the known route ends (the head waits there), m.
    pub known_end_s_m: f64,
    /// 1 when the route is chosen live (the scenario's `[live_route]`).
    pub live: u8,
    /// The verdict on the last choice ([`RouteVerdict`]).
    pub verdict: u8,
    /// Padding.
    pub reserved: [u8; 6],
    /// Why a choice was refused: UTF-8, NUL-padded (see [`RouteStatus::reason`]).
    pub reason: [[u8; 32]; ROUTE_REASON_BYTES / 32],
}

impl RouteStatus {
    /// The verdict on the last choice.
    pub fn verdict(&self) -> Result<RouteVerdict, InvalidCode> {
        RouteVerdict::try_from(self.verdict)
    }

    /// The refusal's reason (empty when accepted).
    pub fn reason(&self) -> String {
        let bytes: Vec<u8> = self.reason.iter().flatten().copied().collect();
        let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
        String::from_utf8_lossy(&bytes[..end]).into_owned()
    }

    /// Sets the reason, cut at a character boundary to fit.
    pub fn set_reason(&mut self, text: &str) {
        let mut end = text.len().min(ROUTE_REASON_BYTES);
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.reason = Default::default();
        for (k, b) in text.as_bytes()[..end].iter().enumerate() {
            self.reason[k / 32][k % 32] = *b;
        }
    }
}

// Layout contract: a change here must bump the version in the type name.
const _: () = assert!(core::mem::size_of::<Header>() == 32);
const _: () = assert!(core::mem::size_of::<OperatorCommand>() == 64);
const _: () = assert!(core::mem::size_of::<Plan>() == 432);
const _: () = assert!(core::mem::size_of::<PositionReport>() == 80);
const _: () = assert!(core::mem::size_of::<TargetCurve>() == 1320);
const _: () = assert!(core::mem::size_of::<JointTargets>() == 480);
const _: () = assert!(core::mem::size_of::<ServoReading>() == 48);
const _: () = assert!(core::mem::size_of::<ServoState>() == 2504);
const _: () = assert!(core::mem::size_of::<GroundTruth>() == 904);
const _: () = assert!(core::mem::size_of::<Health>() == 72);
const _: () = assert!(core::mem::size_of::<RouteChoice>() == 72);
const _: () = assert!(core::mem::size_of::<RouteStatus>() == 192);
const _: () = assert!(core::mem::align_of::<ServoState>() == 8);

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ZeroCopySend;

    #[test]
    fn type_names_are_versioned() {
        // SAFETY: type_name only returns the static string.
        let names = unsafe {
            [
                <OperatorCommand as ZeroCopySend>::type_name(),
                <Plan as ZeroCopySend>::type_name(),
                <TargetCurve as ZeroCopySend>::type_name(),
                <JointTargets as ZeroCopySend>::type_name(),
                <ServoState as ZeroCopySend>::type_name(),
                <GroundTruth as ZeroCopySend>::type_name(),
                <Health as ZeroCopySend>::type_name(),
            ]
        };
        for n in names {
            let version = n.rsplit('/').next().unwrap();
            assert!(
                n.starts_with("pipesnake/")
                    && version.starts_with('v')
                    && version[1..].parse::<u32>().is_ok(),
                "{n}"
            );
        }
    }

    #[test]
    fn curve_round_trips_bit_for_bit() {
        use pipesnake_control::robot::RobotParams;
        use pipesnake_control::route::{Fitting, Route};
        let r = Route {
            inner_diameter_m: 0.203,
            roll_rad: -0.7,
            curve_mode: Default::default(),
            press_margin_m: 0.003,
            heading_rad: 0.2,
            fittings: vec![
                Fitting::Straight { length_m: 2.0 },
                Fitting::Elbow {
                    angle_rad: 1.2,
                    radius_m: 0.15,
                    direction_rad: 0.4,
                },
                Fitting::Straight { length_m: 1.0 },
            ],
        };
        let d = r.design(&RobotParams::default()).unwrap();
        let contact = Contact {
            offset_m: 0.064,
            axle_radius_m: 0.0645,
        };
        let msg = TargetCurve::from_control(3, &d.curve, &d.regions, d.end_s_m, contact);
        assert_eq!(msg.contact(), contact);
        let (c, regs) = msg.to_control().unwrap();
        assert_eq!(c.segments(), d.curve.segments());
        assert_eq!(regs, d.regions);
        for s in [0.5, 2.1, 2.2, 3.0] {
            assert_eq!(c.integral(0.0, s), d.curve.integral(0.0, s));
            let (a, b) = (c.pose_at(s).position_m, d.curve.pose_at(s).position_m);
            assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn plan_round_trips() {
        let mut p = scheduler::Plan {
            tick: 7,
            dt_s: 0.01,
            modules: 5,
            head_s_m: 2.5,
            head_rate_m_s: 0.05,
            mode: [Mode::AntiSlip; MAX_MODULES],
            length_m: [0.24; MAX_MODULES],
            length_rate_m_s: [0.0; MAX_MODULES],
            region: [scheduler::NO_REGION; MAX_MODULES],
            anchor: Anchor::Rear,
            omega_add_rad_s: 0.3,
            transitions: 4,
            step: scheduler::Step {
                head_m: 0.0005,
                length_m: [0.0; MAX_MODULES],
                mode_before: Some([Mode::AntiSlip; MAX_MODULES]),
            },
        };
        p.mode[1] = Mode::Contracting;
        p.step.length_m[1] = -0.0002;
        p.step.mode_before = Some(p.mode);
        p.step.mode_before.as_mut().unwrap()[1] = Mode::Normal;
        let mut m = Plan::default();
        m.set_from_control(&p);
        assert_eq!(m.to_control().unwrap(), p);
        m.mode[0] = 9;
        assert!(m.to_control().unwrap_err().contains("plan.mode[0]"));
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(serde_json::from_str::<Plan>(&json).unwrap(), m);
        m.mode[0] = 0;
        m.mode_before[2] = 7;
        assert!(m.to_control().unwrap_err().contains("plan.mode_before[2]"));
        m.step_known = 2;
        assert!(m.to_control().unwrap_err().contains("plan.step_known = 2"));
    }

    #[test]
    fn a_plan_logged_before_v5_has_its_steps_from_the_rates() {
        // What a v4 plan's JSON lacks: the steps and the modes before.
        let mut m = Plan {
            modules: 5,
            dt_s: 0.01,
            head_s_m: 2.5,
            head_rate_m_s: 0.05,
            ..Default::default()
        };
        m.length_m = [0.24; MAX_MODULES];
        m.length_rate_m_s[1] = -0.02;
        let mut json: serde_json::Value = serde_json::to_value(m).unwrap();
        for field in ["head_step_m", "length_step_m", "mode_before", "step_known"] {
            json.as_object_mut().unwrap().remove(field).unwrap();
        }
        let v4: Plan = serde_json::from_value(json).unwrap();
        assert_eq!(v4.step_known, 0);
        let c = v4.to_control().unwrap();
        assert_eq!(c.step.head_m, 0.05 * 0.01);
        assert_eq!(c.step.length_m[1], -0.02 * 0.01);
        assert_eq!(c.step.mode_before, None, "inferred by Plan::before");
    }
}

/// A message read from outside the stack (a log file, a tool's input) is checked before use:
/// counts within the arrays they index, codes that name something. A message that fails says
/// which field and why; nothing downstream indexes past an array or trusts a bad code.
pub trait Checked {
    /// `Err("field: why")` for the first field out of its range.
    fn check(&self) -> Result<(), String>;
}

fn count(field: &str, v: u32, max: usize) -> Result<(), String> {
    if (v as usize) <= max {
        Ok(())
    } else {
        Err(format!("{field} = {v}: at most {max}"))
    }
}

fn code<T: TryFrom<u8, Error = InvalidCode>>(field: &str, v: u8) -> Result<(), String> {
    T::try_from(v)
        .map(|_| ())
        .map_err(|e| format!("{field}: {e}"))
}

impl Checked for OperatorCommand {
    fn check(&self) -> Result<(), String> {
        code::<Source>("source", self.source)?;
        for (name, v) in [
            ("head_speed_m_s", self.head_speed_m_s),
            ("omega_add_rad_s", self.omega_add_rad_s),
        ] {
            if !v.is_finite() {
                return Err(format!("{name}: {v} is not a finite number"));
            }
        }
        for (name, v) in [
            ("enable", self.enable),
            ("estop", self.estop),
            ("connected", self.connected),
        ] {
            if v > 1 {
                return Err(format!("{name}: {v} is neither 0 nor 1"));
            }
        }
        Ok(())
    }
}

impl Checked for Plan {
    fn check(&self) -> Result<(), String> {
        count("modules", self.modules, MAX_MODULES)?;
        count("regions_total", self.regions_total, MAX_REGIONS)?;
        count(
            "regions_passed",
            self.regions_passed,
            self.regions_total as usize,
        )?;
        code::<HoldReason>("hold", self.hold)?;
        for (j, m) in self.mode[..self.modules as usize].iter().enumerate() {
            if Mode::from_u8(*m).is_none() {
                return Err(format!("mode[{j}] = {m}: not a mode (0..=3)"));
            }
        }
        Ok(())
    }
}

impl Checked for RouteChoice {
    fn check(&self) -> Result<(), String> {
        code::<FittingKind>("kind", self.kind)?;
        if self.confirmed > 1 {
            return Err(format!("confirmed = {}: 0 or 1", self.confirmed));
        }
        for (name, v) in [
            ("length_m", self.length_m),
            ("angle_rad", self.angle_rad),
            ("radius_m", self.radius_m),
            ("direction_rad", self.direction_rad),
        ] {
            if !v.is_finite() {
                return Err(format!("{name}: {v} is not a finite number"));
            }
        }
        Ok(())
    }
}

impl Checked for RouteStatus {
    fn check(&self) -> Result<(), String> {
        code::<RouteVerdict>("verdict", self.verdict)?;
        if self.live > 1 {
            return Err(format!("live = {}: 0 or 1", self.live));
        }
        if !self.known_end_s_m.is_finite() {
            return Err(format!(
                "known_end_s_m: {} is not finite",
                self.known_end_s_m
            ));
        }
        Ok(())
    }
}

impl Checked for TargetCurve {
    fn check(&self) -> Result<(), String> {
        count("segment_count", self.segment_count, MAX_SEGMENTS)?;
        count("region_count", self.region_count, MAX_REGIONS)
    }
}

impl Checked for JointTargets {
    fn check(&self) -> Result<(), String> {
        count("units", self.units, MAX_UNITS)
    }
}

impl Checked for ServoState {
    fn check(&self) -> Result<(), String> {
        count("units", self.units, MAX_UNITS)?;
        code::<Backend>("backend", self.backend)
    }
}

impl Checked for GroundTruth {
    fn check(&self) -> Result<(), String> {
        count("units", self.units, MAX_UNITS)?;
        code::<Backend>("plant", self.plant)
    }
}

impl Checked for Health {
    fn check(&self) -> Result<(), String> {
        code::<ProcessKind>("process", self.process)?;
        code::<ProcessState>("state", self.state)
    }
}
