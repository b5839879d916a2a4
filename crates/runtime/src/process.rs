//! The life cycle every pipesnake process shares, written once (copper-rs's task life cycle is
//! the model): a process is a [`Process`] — built from the stack config, then stepped until a
//! signal says stop, then stopped — and [`main`] does everything around it: the command line,
//! tracing, signals, loading the config (a bad one is exit code 2 and nothing starts), the
//! iceoryx2 node, systemd readiness, the watchdog after every step, a `Health` message and a
//! status line once a second, the `stopping` notification and the exit code (0 clean stop, 1
//! failure, 2 bad input).
//!
//! A process's logic is generic over the iceoryx2 service type, so a test can build it with a
//! [`Context`] over `local::Service` and drive it step by step in one test process.

use crate::notify::Notifier;
use crate::{signals, Error, Ipc, Pub};
use iceoryx2::prelude::ipc;
use iceoryx2::service::Service;
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::Health;
use pipesnake_types::monotonic_ns;
use std::path::PathBuf;
use std::process::ExitCode;

/// What a process is given: the stack config, where it came from, and its iceoryx2 node.
pub struct Context<S: Service = ipc::Service> {
    /// The stack config, validated.
    pub config: StackConfig,
    /// The file it was read from (the logger attaches it to the log).
    pub config_path: PathBuf,
    /// The process's node under the stack's prefix.
    pub ipc: Ipc<S>,
}

impl<S: Service> Context<S> {
    /// A context for process `name` under `config` (read from `config_path`).
    pub fn new(config: StackConfig, config_path: PathBuf, name: &str) -> Result<Self, Error> {
        let ipc = Ipc::create(&config.prefix, &config.ipc_dir, name)?;
        Ok(Context {
            config,
            config_path,
            ipc,
        })
    }
}

/// What a process reports in its `Health` message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Vitals {
    /// Its state.
    pub state: ProcessState,
    /// Faults counted so far.
    pub faults: u64,
    /// Messages missed on its inputs, from sequence numbers.
    pub input_gaps: u64,
    /// Messages received on its main input.
    pub input_received: u64,
    /// The control tick it is at (0 when it has none).
    pub tick: u64,
}

/// One process of the stack: its own logic, and nothing of the life cycle around it.
pub trait Process<S: Service = ipc::Service>: Sized {
    /// Which process (its `Health::process`, its node name).
    const KIND: ProcessKind;
    /// Its command-line flags beyond `--config` (`clap::Args`; `NoArgs` for none).
    type Args: clap::Args;

    /// Builds the process: reads what else it needs (a scenario), opens its services, sets up.
    /// [`Error::Config`] for bad input.
    fn new(ctx: &Context<S>, args: Self::Args) -> Result<Self, Error>;

    /// The readiness status line (`READY=1` is sent with it).
    fn ready(&self) -> String;

    /// One iteration: waits a bounded time (at most a few control periods) for its input, then
    /// does its work. An error ends the process with exit code 1.
    fn step(&mut self, ctx: &Context<S>) -> Result<(), Error>;

    /// Its vitals, for the `Health` message.
    fn vitals(&self) -> Vitals;

    /// A status line for systemd, once a second (none by default).
    fn status(&self) -> Option<String> {
        None
    }

    /// On the way out after a stop signal: leave things safe, write what must be written.
    fn stop(&mut self, _ctx: &Context<S>) -> Result<(), Error> {
        Ok(())
    }
}

/// No flags beyond `--config`.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct NoArgs {}

#[derive(clap::Parser)]
#[command(version)]
struct Cli<A: clap::Args> {
    /// The stack's config file.
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    args: A,
}

/// Publishes a process's `Health` once a second of wall-clock time.
pub struct HealthBeat<S: Service = ipc::Service> {
    publisher: Pub<Health, S>,
    kind: ProcessKind,
    loops: u64,
    last_ns: u64,
}

impl<S: Service> HealthBeat<S> {
    /// The beat of process `kind` on `ipc`.
    pub fn new(ipc: &Ipc<S>, kind: ProcessKind) -> Result<Self, Error> {
        Ok(HealthBeat {
            publisher: ipc.publisher::<Health>()?,
            kind,
            loops: 0,
            last_ns: 0,
        })
    }

    /// Counts a loop; publishes `vitals` when a second has passed (or `force`). True when it
    /// published.
    pub fn beat(&mut self, now_ns: u64, vitals: Vitals, force: bool) -> Result<bool, Error> {
        self.loops += 1;
        if !force && now_ns.saturating_sub(self.last_ns) < 1_000_000_000 {
            return Ok(false);
        }
        self.last_ns = now_ns;
        let mut h = Health {
            loops: self.loops,
            faults: vitals.faults,
            pid: std::process::id(),
            process: self.kind as u8,
            state: vitals.state as u8,
            input_gaps: vitals.input_gaps,
            input_received: vitals.input_received,
            ..Default::default()
        };
        h.header.tick = vitals.tick;
        self.publisher.send(&h)?;
        Ok(true)
    }
}

/// The whole life of process `P` between processes (`ipc::Service`): a process's `main` is
/// `fn main() -> ExitCode { pipesnake_runtime::process::main::<MyProcess>() }`.
pub fn main<P: Process<ipc::Service>>() -> ExitCode {
    use clap::Parser;
    let cli = Cli::<P::Args>::parse();
    let name = P::KIND.name();
    crate::init_tracing(name);
    signals::install();
    match run::<P>(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}

fn run<P: Process<ipc::Service>>(cli: Cli<P::Args>) -> Result<(), Error> {
    let config = StackConfig::load(&cli.config)?;
    let ctx = Context::<ipc::Service>::new(config, cli.config, P::KIND.name())?;
    let mut process = P::new(&ctx, cli.args)?;
    let mut health = HealthBeat::new(&ctx.ipc, P::KIND)?;
    let mut notifier = Notifier::from_env();
    notifier.ready(&process.ready());
    while !signals::terminating() {
        process.step(&ctx)?;
        let now = monotonic_ns();
        notifier.watchdog(now);
        if health.beat(now, process.vitals(), false)? {
            if let Some(s) = process.status() {
                notifier.status(&s);
            }
        }
    }
    notifier.stopping();
    tracing::info!(signal = ?signals::signal(), "{} stopping", P::KIND.name());
    let stopped = process.stop(&ctx);
    let mut last = process.vitals();
    last.state = ProcessState::Stopping;
    health.beat(monotonic_ns(), last, true)?;
    stopped
}
