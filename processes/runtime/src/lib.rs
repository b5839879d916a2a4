//! What every pipesnake process needs and none should write twice: opening the stack's topics
//! over iceoryx2 (each a publish-subscribe service paired with an event service for wake-ups),
//! systemd's readiness and watchdog protocol, clean exit on SIGINT/SIGTERM, a drift-free
//! fixed-rate clock, the real-time set-up of the hot core, and tracing to stderr.

#![warn(missing_docs)]

pub mod clock;
pub mod ipc;
pub mod notify;
pub mod realtime;
pub mod signals;

pub use ipc::{Ipc, Pub, Sub};

/// Exit code for a bad config, scenario or command line (nothing was started).
pub const EXIT_CONFIG: i32 = 2;
/// Exit code for a failure while running.
pub const EXIT_FAILURE: i32 = 1;

/// Logs a config or scenario error and exits with [`EXIT_CONFIG`] (nothing was started).
pub fn exit_config(e: &dyn std::fmt::Display) -> ! {
    tracing::error!("{e}");
    std::process::exit(EXIT_CONFIG)
}

/// Sends tracing output to stderr (`RUST_LOG` filters, default `info`) and forwards iceoryx2's
/// own log at warning level and above.
pub fn init_tracing(process: &str) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
    tracing::debug!(process, "tracing initialised");
}
