//! pipesnake-simulator: the servo-driver's drop-in. Its life: place the robot braced at the
//! scenario's start, then on its own clock at the control rate take the newest joint targets
//! (the safe state when they are stale), move the simulated servos, publish servo state and the
//! ground truth; on a stop signal, the safe state. The loop is `pipesnake_servo::serve`, the life
//! cycle around it `pipesnake_runtime::process`.

use pipesnake_simulator::process::Simulator;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<Simulator<iceoryx2::prelude::ipc::Service>>()
}
