//! One exit-code policy for every subcommand, the same as the stack's processes
//! (`pipesnake_runtime`): 0 success, 2 bad input (nothing was started), 1 a failure while working.

use pipesnake_runtime::{EXIT_CONFIG, EXIT_FAILURE};

/// Why a command did not succeed.
#[derive(Debug)]
pub enum Failure {
    /// Its input: a flag, a config, a scenario, a log it cannot read (exit 2).
    Input(anyhow::Error),
    /// Its work: a process, a device, a run that did not finish (exit 1).
    Failed(anyhow::Error),
}

impl Failure {
    /// Bad input, from anything that says what is wrong.
    pub fn input(e: impl std::fmt::Display) -> Self {
        Failure::Input(anyhow::anyhow!("{e}"))
    }

    /// The process's exit code for this failure.
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::Input(_) => EXIT_CONFIG,
            Failure::Failed(_) => EXIT_FAILURE,
        }
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Input(e) | Failure::Failed(e) => write!(f, "{e:#}"),
        }
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Failed(e)
    }
}

impl From<pipesnake_runtime::Error> for Failure {
    fn from(e: pipesnake_runtime::Error) -> Self {
        match e.exit_code() {
            EXIT_CONFIG => Failure::input(e),
            _ => Failure::Failed(anyhow::anyhow!("{e}")),
        }
    }
}

impl From<pipesnake_supervisor::Error> for Failure {
    fn from(e: pipesnake_supervisor::Error) -> Self {
        pipesnake_runtime::Error::from(e).into()
    }
}

impl From<std::io::Error> for Failure {
    fn from(e: std::io::Error) -> Self {
        Failure::Failed(e.into())
    }
}

/// What a command returns.
pub type Result<T = (), E = Failure> = std::result::Result<T, E>;
