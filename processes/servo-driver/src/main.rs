//! pipesnake-servo-driver: the Dynamixel bus as the stack's servo process. Its life: start the
//! bus (ping, check, configure, read where every servo is; torque on from there), then one bus
//! cycle each time joint targets arrive — the safe state when they are stale — publishing servo
//! state; on a stop signal, the safe state. Same contract as the simulator
//! (`pipesnake_servo::serve`); the life cycle around it is `pipesnake_runtime::process`.

use pipesnake_servo_driver::ServoDriver;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<ServoDriver<iceoryx2::prelude::ipc::Service>>()
}
