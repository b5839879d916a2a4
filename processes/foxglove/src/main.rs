//! pipesnake-foxglove: serves a running stack to Foxglove. Its life: bind the WebSocket server
//! (loopback unless `--listen` says otherwise; no client may publish), subscribe to every topic,
//! then pass each message on as JSON and the scene built from them as Foxglove's schemas, until
//! stopped. The step is `pipesnake_foxglove`, the life cycle `pipesnake_runtime::process`.

use pipesnake_foxglove::FoxgloveServer;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<FoxgloveServer<iceoryx2::prelude::ipc::Service>>()
}
