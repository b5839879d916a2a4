//! pipesnake-logger: records every topic. Its life: create a new MCAP file (never overwriting a
//! predecessor's), subscribe to every topic, then drain them into the file, closing and syncing a
//! chunk at intervals (a failed write: count what comes as unrecorded, then a new file once the
//! disk has room); on a stop signal, the summary and the footer. The step is
//! `pipesnake_logger`, the file format `pipesnake_log`, the life cycle `pipesnake_runtime::process`.

use pipesnake_logger::Logger;

fn main() -> std::process::ExitCode {
    pipesnake_runtime::process::main::<Logger<iceoryx2::prelude::ipc::Service>>()
}
