//! What every pipesnake process needs and none should write twice: the process life cycle
//! ([`process`]: config, readiness, watchdog, health, signal-driven stop, exit code), the stack's
//! topics over iceoryx2 (each a publish-subscribe service paired with an event service for
//! wake-ups), systemd's readiness and watchdog protocol, clean exit on SIGINT/SIGTERM, a
//! drift-free fixed-rate clock, the real-time set-up of the hot core, state stored at every tick
//! through a memory-mapped file ([`slot`]), and tracing to stderr.

#![warn(missing_docs)]

pub mod clock;
pub mod ipc;
pub mod notify;
pub mod process;
pub mod realtime;
pub mod signals;
pub mod slot;
pub mod station;

pub use ipc::{Ipc, Pub, Sub};
pub use process::{Context, Process, Vitals};

/// Exit code for a bad config, scenario or command line (nothing was started); systemd units
/// carry `RestartPreventExitStatus=2`, as restarting cannot fix the input.
pub const EXIT_CONFIG: u8 = 2;
/// Exit code for a failure while running.
pub const EXIT_FAILURE: u8 = 1;

/// Why a process cannot start or go on.
#[derive(Debug)]
#[non_exhaustive]
pub enum Error {
    /// Bad input: a config, a scenario, a flag (exit code 2, nothing was started).
    Config(String),
    /// iceoryx2 refused a service, port or send.
    Ipc(String),
    /// Anything else that stops the process (exit code 1).
    Failed(String),
}

impl Error {
    /// The exit code the process ends with.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Config(_) => EXIT_CONFIG,
            _ => EXIT_FAILURE,
        }
    }

    /// A bad-input error from anything that says what is wrong (a `ConfigError` names the file
    /// and field).
    pub fn config(e: impl std::fmt::Display) -> Self {
        Error::Config(e.to_string())
    }

    /// A failure from anything that says what happened.
    pub fn failed(e: impl std::fmt::Display) -> Self {
        Error::Failed(e.to_string())
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Error::Config(m) | Error::Failed(m) => f.write_str(m),
            Error::Ipc(m) => write!(f, "iceoryx2: {m}"),
        }
    }
}

impl std::error::Error for Error {}

impl From<pipesnake_types::config::ConfigError> for Error {
    fn from(e: pipesnake_types::config::ConfigError) -> Self {
        Error::config(e)
    }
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
