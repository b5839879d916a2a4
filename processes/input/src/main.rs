//! pipesnake-input: the operator. Its life: open the gamepad (or the scenario's script), then at
//! a fixed rate sample it and publish the command as a heartbeat — a zero command while the
//! dead-man button is released or the gamepad is gone. The step is `pipesnake_input::process`,
//! the life cycle around it `pipesnake_runtime::process`.

use pipesnake_input::process::InputProcess;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<InputProcess<iceoryx2::prelude::ipc::Service>>()
}
