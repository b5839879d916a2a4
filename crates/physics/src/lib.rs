//! The physics plant: the third implementation of the servo contract (beside the kinematic
//! simulator and the Dynamixel driver), where the robot meets gravity, contact, friction and
//! its servos' torque limits. The kinematic plant places the body where the commanded angles
//! say, so every command succeeds by construction; this one pushes back, so that the paper's
//! claims (the anti-slip zigzag holds in a vertical pipe; the normal mode carries the body
//! through a bend) and its failures (belt slip, a front drooping under gravity) can be seen and
//! every later change to the control judged.
//!
//! * [`model`] generates the MuJoCo model (MJCF) from the stack's robot, route and `[physics]`
//!   parameters, in the frames and joint convention of `pipesnake_control` (stated there once).
//! * [`plant`] steps it behind [`pipesnake_servo::ServoBackend`]: joint targets in, servo state
//!   (present position, speed, load) and ground truth (body pose, each wheel's contact force,
//!   slip and penetration, joint torques at their limits) out, the same safe-state rules.
//!
//! Engine: MuJoCo 3.17.0 through `mujoco-rs`, linked dynamically (`deploy/setup.sh` fetches the
//! library). MuJoCo is deterministic on one thread: the same model driven with the same
//! commands at the same steps gives bit-identical states (`tests/plant.rs`).

#![warn(missing_docs)]

pub mod model;
pub mod plant;

pub use model::{generate, Model, ModelError, Start};
pub use plant::{Physics, Plant, PlantError};
