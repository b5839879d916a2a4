//! pipesnake-link: one side of the link between the robot's computer and the operator's
//! station (`[link] role`). Its life: open Zenoh on the configured endpoints with the
//! configured keys, then carry the allow-listed topics both ways until stopped — the robot side
//! pinging and judging each command's age, the station side answering with its input's commands.
//! The step is `pipesnake_link::process`, the life cycle around it `pipesnake_runtime::process`.

use pipesnake_link::process::LinkProcess;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<LinkProcess<iceoryx2::prelude::ipc::Service>>()
}
