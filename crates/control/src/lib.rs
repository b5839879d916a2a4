//! The paper's in-pipe control method (Sawabe et al., "Control of an articulated wheeled mobile
//! robot in pipes", Advanced Robotics 2019) as pure, allocation-free library code.
//!
//! Everything else in pipesnake moves the numbers computed here between processes; this crate
//! does no I/O and holds no global state. The per-tick functions ([`scheduler::step`] and
//! [`joints::joint_targets`]) allocate nothing and are pure: the same inputs give bit-identical
//! outputs.
//!
//! # Conventions (stated once, followed everywhere in pipesnake)
//!
//! * **Units** are SI and appear in names: `_m`, `_rad`, `_m_s`, `_rad_s`, `_per_m` (curvature),
//!   `_n` (newtons), `_nm` (newton metres), `_kg`, `_ns`.
//! * **World frame** (x, y, z): right-handed, z up, x along the first straight pipe (the paper's
//!   Fig. 13: the x-y plane is the ground, x along the pipe on the ground). A route starts at the
//!   world origin on the pipe's centre axis.
//! * **Pipe frame** (t, a, b) at the route's start: t = x (along the pipe), a = y (left),
//!   b = z (up). It is carried along the pipe without twist.
//! * **Bend direction** of a fitting, `direction_rad`: the bend turns the pipe toward
//!   `Rot(t, direction_rad) · b`, right-handed about the pipe axis t: 0 is up, +π/2 is right
//!   (−a), −π/2 is left, π is down.
//! * **Robot roll** `roll_rad` about the pipe axis: the body frame is the pipe frame turned by
//!   `Rot(t, roll_rad)`; the paper's cases 3 and 4 roll −π/4 and −π/2.
//! * **Body / curve frame** (e_r, e_p, e_y) of eq. (1): e_r forward along the curve (toward the
//!   head), e_p the pitch-joint axis, e_y the yaw-joint axis, right-handed (e_r × e_p = e_y).
//!   Unrolled on level ground e_r = x, e_p = y, e_y = z. In body coordinates e_r, e_p, e_y are the
//!   unit x, y, z axes.
//! * **Curvature** (κ_p, κ_y) of eq. (1): the curve frame turns at κ_p about e_p and κ_y about
//!   e_y per metre of arc: de_r/ds = κ_y e_p − κ_p e_y. κ_p < 0 turns the head toward +e_y.
//! * **Arc length** s increases toward where the head goes; the head is at s_h and the body lies
//!   at s < s_h. s = 0 is the start of the route.
//! * **Joint angle**: the rotation of the link behind the joint relative to the link ahead of it,
//!   about the joint's axis (e_p for pitch ψ, e_y for yaw φ), right-handed. Walking from head to
//!   tail and rotating by each angle reproduces the curve, hence the minus sign of eqs. (3).
//! * **Indices** follow the paper but are stored zero-based: unit i = 1..n is index i−1; yaw
//!   joint i is `yaw_rad[i-1]` (n of them), pitch joint i is `pitch_rad[i-1]` (n−1 of them),
//!   module j = 1..m is index j−1. Wheel axle i sits on pitch joint i (i = n: the tail end).
//! * **Wheel speed** ω: the wheel's rotation relative to the link that carries it (link 2i, the
//!   link ahead of axle i), right-handed about e_p. A wheel touching the *contact wall* (the wall
//!   on the −e_y side, which the end wheels of an anti-slip zigzag press) rolls the robot forward
//!   with ω > 0; one on the opposite wall with ω < 0 (eq. 8's minus sign).

#![warn(missing_docs)]

pub mod curve;
pub mod error;
pub mod fit;
pub mod fk;
pub mod forces;
pub mod geometry;
pub mod joints;
pub mod position;
pub mod robot;
pub mod route;
pub mod scheduler;
pub mod shift;

pub use error::{Error, ErrorKind};

/// Largest number of modules m any fixed-size array in pipesnake is sized for.
pub const MAX_MODULES: usize = 8;
/// Largest number of units n = 2m + 1.
pub const MAX_UNITS: usize = 2 * MAX_MODULES + 1;
/// Largest number of constant-curvature segments in a target curve.
pub const MAX_SEGMENTS: usize = 32;
/// Largest number of curved regions (fittings after merging) in a route.
pub const MAX_REGIONS: usize = 24;
/// Standard gravity, m/s².
pub const STANDARD_GRAVITY_M_S2: f64 = 9.806_65;
