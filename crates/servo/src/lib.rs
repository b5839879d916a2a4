//! The servo contract: what every servo backend does, so that the kinematic simulator, the
//! Dynamixel driver and the physics plant are interchangeable (embedded-hal's way: a small trait,
//! fallible where hardware is, no register numbers in it) and pass one conformance suite
//! ([`conformance`]).
//!
//! # The contract
//!
//! * A backend is started once ([`ServoBackend::start`]): it finds its servos, configures them
//!   and reads where they are. It never goes limp: from its first cycle on, every joint holds a
//!   position with torque on.
//! * Then it runs cycles ([`ServoBackend::cycle`]), one per control tick, each with a
//!   [`Command`]: track these joint targets, or hold (**the safe state**: joints held where they
//!   are with torque on, wheels stopped). Each cycle returns the [`ServoState`] read back, every
//!   field with the meaning documented on [`ServoReading`](pipesnake_types::messages::ServoReading):
//!   joint angles in the crate convention, wheel angles accumulated since start, measured
//!   speeds, load as a fraction of stall torque, the age of each reading.
//! * Limits are not the backend's business: [`Limited`] wraps any backend and clamps goals to
//!   each servo's limits (counted per servo) and rate-limits joint goals from the present
//!   positions, so nothing jumps when torque comes on or targets resume.
//! * Which command a cycle gets is not the backend's business either: [`Deadline`] turns the
//!   newest joint targets and their age into a command (stale, a hold request or the wrong robot
//!   is the safe state), the same for every backend; and the loop ([`serve`]) holds while the
//!   last cycle read most servos stale (blind).
//! * On the way out ([`ServoBackend::stop`]) a backend leaves its servos in the safe state.

#![warn(missing_docs)]

pub mod conformance;
mod limits;
mod pace;
mod plans;
pub mod serve;
pub mod silence;

pub use limits::{Limited, Limiter, ServoLimits};
pub use pace::Pace;
pub use plans::{PlanRing, PLAN_RING};

use pipesnake_types::codes::Backend;
use pipesnake_types::messages::{GroundTruth, JointTargets, Plan, ServoState};
use std::fmt;

/// What one cycle is asked to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command<'a> {
    /// Move joints toward these targets and turn the wheels at these speeds.
    Track(&'a JointTargets),
    /// The safe state: hold every joint where it is with torque on, stop every wheel.
    Hold(HoldCause),
}

/// Why a cycle holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldCause {
    /// No joint targets yet.
    NoTargets,
    /// The newest joint targets are older than the deadline.
    Stale,
    /// The targets ask for a hold (emergency stop, stale operator).
    Requested,
    /// The targets are for a robot with another number of units.
    WrongRobot,
    /// The process is stopping.
    Stopping,
    /// The last cycle read most servos stale (a cut bus): nothing moves on until they answer
    /// (on 1.0, whose servos have no watchdog, the wheels' 0 arrives with the first packet
    /// that gets through).
    Blind,
}

/// The kind of a backend error, for generic code (embedded-hal's `ErrorKind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// Configured servos did not answer.
    Missing,
    /// A servo is not what the config says (model, mode).
    Mismatch,
    /// The link to the servos failed (a serial port, a simulator step).
    Link,
    /// The backend's own model or settings are unusable.
    Model,
}

/// A backend that cannot start or go on.
#[derive(Debug, Clone, PartialEq)]
pub struct BackendError {
    /// What kind of failure.
    pub kind: ErrorKind,
    /// What happened, naming servos by their role (`pitch 3 (id 14)`).
    pub message: String,
}

impl BackendError {
    /// A `kind` error saying `message`.
    pub fn new(kind: ErrorKind, message: impl Into<String>) -> Self {
        BackendError {
            kind,
            message: message.into(),
        }
    }

    /// Its kind.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }
}

impl fmt::Display for BackendError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for BackendError {}

/// A set of servos that follows joint targets: the kinematic simulator, the Dynamixel driver,
/// the physics plant.
pub trait ServoBackend {
    /// Which backend this is (`ServoState::backend`).
    fn backend(&self) -> Backend;

    /// Finds, checks and configures the servos and reads where they are.
    fn start(&mut self) -> Result<(), BackendError>;

    /// One cycle at `now_ns` (CLOCK_MONOTONIC) for `dt_s` of control period: applies `command`
    /// and returns the servos' state as read back.
    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState;

    /// Each plan as it is published, in order, for a plant that places the body on the curve
    /// (the kinematic simulator); hardware ignores it.
    fn observe_plan(&mut self, _plan: &Plan) {}

    /// What only a simulator knows: where the body is (None for hardware).
    fn ground_truth(&self) -> Option<GroundTruth> {
        None
    }

    /// Faults counted so far (timeouts, corrupt replies, error bits), for the process's health.
    fn faults(&self) -> u64 {
        0
    }

    /// The plan tick a lockstep plant has simulated up to, when it is behind the targets it was
    /// given (the physics plant, on a machine too slow for the time scale): the servo state then
    /// reports that tick as applied, so that the planner waits for the plant. None: the targets'
    /// tick is applied as it comes (hardware, the kinematic plant).
    fn plant_tick(&self) -> Option<u64> {
        None
    }

    /// Why the backend cannot go on, if it cannot (a physics step that went unstable): the
    /// loop ends the process with it after the cycle that found it, which held the safe state.
    fn failure(&self) -> Option<String> {
        None
    }

    /// Leaves the servos in the safe state on the way out.
    fn stop(&mut self, now_ns: u64, dt_s: f64) -> Result<(), BackendError> {
        self.cycle(Command::Hold(HoldCause::Stopping), now_ns, dt_s);
        Ok(())
    }
}

impl<B: ServoBackend + ?Sized> ServoBackend for Box<B> {
    fn backend(&self) -> Backend {
        (**self).backend()
    }
    fn start(&mut self) -> Result<(), BackendError> {
        (**self).start()
    }
    fn cycle(&mut self, command: Command<'_>, now_ns: u64, dt_s: f64) -> ServoState {
        (**self).cycle(command, now_ns, dt_s)
    }
    fn observe_plan(&mut self, plan: &Plan) {
        (**self).observe_plan(plan)
    }
    fn failure(&self) -> Option<String> {
        (**self).failure()
    }
    fn plant_tick(&self) -> Option<u64> {
        (**self).plant_tick()
    }
    fn ground_truth(&self) -> Option<GroundTruth> {
        (**self).ground_truth()
    }
    fn faults(&self) -> u64 {
        (**self).faults()
    }
    fn stop(&mut self, now_ns: u64, dt_s: f64) -> Result<(), BackendError> {
        (**self).stop(now_ns, dt_s)
    }
}

/// The safe-state rule, the same for every backend: which command the newest joint targets
/// give at a moment.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    /// Targets older than this (wall-clock ns since they arrived) are stale.
    pub deadline_ns: u64,
    /// Units of the robot the backend drives.
    pub units: usize,
}

impl Deadline {
    /// The command for `targets` received at `received_ns`, at `now_ns`.
    pub fn command<'a>(
        &self,
        targets: Option<&'a JointTargets>,
        received_ns: u64,
        now_ns: u64,
    ) -> Command<'a> {
        match targets {
            None => Command::Hold(HoldCause::NoTargets),
            Some(_) if now_ns.saturating_sub(received_ns) > self.deadline_ns => {
                Command::Hold(HoldCause::Stale)
            }
            Some(t) if t.units as usize != self.units => Command::Hold(HoldCause::WrongRobot),
            Some(t) if t.hold != 0 => Command::Hold(HoldCause::Requested),
            Some(t) => Command::Track(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deadline_rule_names_why_it_holds() {
        let d = Deadline {
            deadline_ns: 1000,
            units: 11,
        };
        let mut t = JointTargets {
            units: 11,
            ..Default::default()
        };
        assert_eq!(d.command(None, 0, 0), Command::Hold(HoldCause::NoTargets));
        assert_eq!(d.command(Some(&t), 5, 1005), Command::Track(&t));
        assert_eq!(
            d.command(Some(&t), 5, 1006),
            Command::Hold(HoldCause::Stale)
        );
        t.hold = 1;
        assert_eq!(
            d.command(Some(&t), 5, 6),
            Command::Hold(HoldCause::Requested)
        );
        t.units = 9;
        assert_eq!(
            d.command(Some(&t), 5, 6),
            Command::Hold(HoldCause::WrongRobot)
        );
    }
}
