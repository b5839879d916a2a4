//! The typed values behind the bytes of the messages. A message crosses shared memory, so its
//! fields stay plain `u8`s (an out-of-range byte in an enum field would be undefined behaviour);
//! every reader goes through the checked conversions here (`TryFrom<u8>`), and every writer
//! through `as u8` of these enums, so the numbering is written once.

use std::fmt;

/// A byte that is not one of the values its field allows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InvalidCode {
    /// The field's type (`"HoldReason"`).
    pub what: &'static str,
    /// The byte found.
    pub value: u8,
}

impl fmt::Display for InvalidCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} is not a valid {}", self.value, self.what)
    }
}

impl std::error::Error for InvalidCode {}

/// Declares a `#[repr(u8)]` enum with its checked conversion from the byte and a short name.
macro_rules! code {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:literal => $s:literal,)+ }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
        #[serde(rename_all = "snake_case")]
        #[repr(u8)]
        pub enum $name {
            $($(#[$vm])* $v = $n,)+
        }

        impl TryFrom<u8> for $name {
            type Error = InvalidCode;
            fn try_from(v: u8) -> Result<Self, InvalidCode> {
                match v {
                    $($n => Ok($name::$v),)+
                    _ => Err(InvalidCode { what: stringify!($name), value: v }),
                }
            }
        }

        impl $name {
            /// Every value, in numbering order.
            pub const ALL: &'static [$name] = &[$($name::$v,)+];
            /// A short lower-case name (logs, status lines, the view).
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$v => $s,)+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

code! {
    /// Why the planner holds the robot still this tick (`Plan::hold`).
    HoldReason {
        /// Moving (or at least allowed to).
        #[default]
        None = 0 => "none",
        /// No fresh operator command.
        OperatorStale = 1 => "operator stale",
        /// The dead-man button is released.
        NotEnabled = 2 => "not enabled",
        /// The emergency stop is latched.
        EStop = 3 => "emergency stop",
        /// The servos hold their safe state (or have not reported yet): advancing would make
        /// targets jump.
        RobotSafe = 4 => "servos in safe state",
        /// Blind: the servo state is older than its deadline, or most servos are stale (a bus
        /// cut, a dead backend). A fault: the run that meets it fails.
        ServosBlind = 5 => "servos blind",
        /// A servo reports its torque off (it shut itself down: overload, overheating). A fault.
        ServoShutdown = 6 => "servo shut down",
        /// The servos have not applied the targets of the last few plans (a slow or stalled
        /// backend): the plan waits for the body instead of running ahead of it. Not a fault.
        RobotBehind = 7 => "servos behind the plan",
        /// The head stands at the end of the route chosen so far (a live route): the robot
        /// waits there for the operator's next fitting instead of running off what it knows.
        RouteEnd = 8 => "end of the known route",
    }
}

code! {
    /// What the planner made of the operator's last choice of a fitting (`RouteStatus::verdict`).
    RouteVerdict {
        /// No choice yet.
        #[default]
        None = 0 => "none",
        /// Appended: the curve grew (a new version).
        Accepted = 1 => "accepted",
        /// Too late: a module has already reached where the fitting's bend would start.
        TooLate = 2 => "too late",
        /// The route with it cannot be designed or braced (the reason says why).
        Unbraceable = 3 => "cannot be braced",
        /// Not the next fitting of the route (a choice made before the one in between landed).
        NotNext = 4 => "not the next fitting",
    }
}

code! {
    /// The shape of a chosen fitting (`RouteChoice::kind`).
    FittingKind {
        /// A straight of `length_m`.
        #[default]
        Straight = 0 => "straight",
        /// An elbow of `angle_rad`, `radius_m`, `direction_rad`.
        Elbow = 1 => "elbow",
        /// A tee, through its run (`length_m`).
        TeeRun = 2 => "tee run",
        /// A tee, into its branch (`angle_rad`, sweep `radius_m`, `direction_rad`).
        TeeBranch = 3 => "tee branch",
    }
}

code! {
    /// Where an operator command came from (`OperatorCommand::source`).
    Source {
        /// A gamepad through gilrs.
        #[default]
        Gamepad = 0 => "gamepad",
        /// The scenario's scripted operator.
        Script = 1 => "script",
    }
}

code! {
    /// Which implementation of the servo contract produced a servo state (`ServoState::backend`).
    Backend {
        /// The kinematic simulator (no forces: `load` is 0).
        #[default]
        Kinematic = 0 => "kinematic",
        /// Dynamixel servos on a bus (or the bus emulator).
        Dynamixel = 1 => "dynamixel",
        /// The physics plant.
        Physics = 2 => "physics",
    }
}

code! {
    /// The processes of the stack (`Health::process`; sequence numbers count per process).
    ProcessKind {
        /// Operator input.
        #[default]
        Input = 0 => "input",
        /// Planner.
        Planner = 1 => "planner",
        /// Kinematics.
        Kinematics = 2 => "kinematics",
        /// Servo driver.
        ServoDriver = 3 => "servo-driver",
        /// Simulator.
        Simulator = 4 => "simulator",
        /// Logger.
        Logger = 5 => "logger",
        /// The live Foxglove server (optional; outside the control loop).
        Foxglove = 6 => "foxglove",
        /// The link between the robot and the operator's station (either side).
        Link = 7 => "link",
    }
}

code! {
    /// A process's state (`Health::state`).
    ProcessState {
        /// Setting up.
        #[default]
        Starting = 0 => "starting",
        /// Doing its job.
        Running = 1 => "running",
        /// Running without one of its inputs (a gamepad missing, a servo stale).
        Degraded = 2 => "degraded",
        /// Leaving.
        Stopping = 3 => "stopping",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_round_trips_and_the_next_byte_is_refused() {
        fn check<T: Copy + Into<u8> + TryFrom<u8, Error = InvalidCode> + PartialEq + fmt::Debug>(
            all: &[T],
        ) {
            for (k, v) in all.iter().enumerate() {
                assert_eq!((*v).into(), k as u8, "numbered in order");
                assert_eq!(T::try_from(k as u8), Ok(*v));
            }
            let e = T::try_from(all.len() as u8).unwrap_err();
            assert_eq!(e.value, all.len() as u8);
            assert!(e.to_string().contains("is not a valid"));
        }
        check(HoldReason::ALL);
        check(Source::ALL);
        check(Backend::ALL);
        check(ProcessKind::ALL);
        check(ProcessState::ALL);
        check(RouteVerdict::ALL);
        check(FittingKind::ALL);
    }
}

macro_rules! into_u8 {
    ($($t:ty),*) => {$(
        impl From<$t> for u8 {
            fn from(v: $t) -> u8 {
                v as u8
            }
        }
    )*};
}
into_u8!(
    HoldReason,
    Source,
    Backend,
    ProcessKind,
    ProcessState,
    RouteVerdict,
    FittingKind
);
