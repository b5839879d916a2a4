//! pipesnake-logger: subscribes to every topic with deep buffers (publishers never block: safe
//! overflow) and writes each message to one MCAP file per run, chunks closed and synced at
//! intervals (the format: `pipesnake_logger`'s crate docs).

use clap::Parser;
use pipesnake_logger::Writer;
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{notify::Notifier, signals, Ipc, Sub, EXIT_CONFIG};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::*;
use pipesnake_types::monotonic_ns;
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

/// The logger process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file.
    #[arg(long)]
    config: PathBuf,
    /// The log file (default: <logger.dir>/<prefix>.mcap).
    #[arg(long)]
    out: Option<PathBuf>,
}

fn main() {
    let args = Args::parse();
    pipesnake_runtime::init_tracing("logger");
    signals::install();
    let config = StackConfig::load(&args.config).unwrap_or_else(|e| {
        tracing::error!("{e}");
        std::process::exit(EXIT_CONFIG)
    });
    if let Err(e) = run(&args, &config) {
        tracing::error!("{e:#}");
        std::process::exit(pipesnake_runtime::EXIT_FAILURE);
    }
}

struct Topic<T: Message + serde::Serialize> {
    sub: Sub<T>,
    channel: u16,
}

impl<T: Message + serde::Serialize + pipesnake_types::docs::JsonSchema> Topic<T> {
    fn new(ipc: &Ipc, w: &mut Writer<Out>) -> anyhow::Result<Self> {
        let schema = pipesnake_types::docs::schema::<T>();
        Ok(Topic {
            sub: ipc.subscriber::<T>(1024)?,
            channel: w.channel(T::TOPIC.leaf(), <T as Message>::type_name(), &schema)?,
        })
    }

    fn drain(&mut self, w: &mut Writer<Out>) -> anyhow::Result<usize> {
        let mut err = None;
        let mut json = Vec::with_capacity(4096);
        let n = self.sub.drain(|m| {
            json.clear();
            let r = serde_json::to_writer(&mut json, m)
                .map_err(anyhow::Error::from)
                .and_then(|()| {
                    w.message(self.channel, monotonic_ns(), m.header().stamp_ns, &json)
                        .map_err(anyhow::Error::from)
                });
            if let Err(e) = r {
                err.get_or_insert(e);
            }
        })?;
        if let Some(e) = err {
            return Err(e);
        }
        Ok(n)
    }

    fn stats(&self) -> (String, u64, u64, u64) {
        (
            T::TOPIC.leaf().to_string(),
            self.sub.received,
            self.sub.gaps,
            self.sub.restarts,
        )
    }
}

type Out = std::io::BufWriter<std::fs::File>;

fn run(args: &Args, config: &StackConfig) -> anyhow::Result<()> {
    let ipc = Ipc::new(&config.prefix, "logger")?;
    let path = args
        .out
        .clone()
        .unwrap_or_else(|| config.logger.dir.join(format!("{}.mcap", config.prefix)));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // Never overwrite: a restarted logger (after a crash) writes <prefix>.1.mcap, .2, … beside
    // the torn file of its predecessor.
    let (file, path) = create_new(&path)?;
    let sync = file.try_clone()?;
    let config_text = std::fs::read_to_string(&args.config).unwrap_or_default();
    let scenario_text = config
        .scenario
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .unwrap_or_default();
    let mut w = Writer::new(
        std::io::BufWriter::with_capacity(1 << 16, file),
        &config.prefix,
        &config_text,
        &scenario_text,
    )?;
    let mut operator = Topic::<OperatorCommand>::new(&ipc, &mut w)?;
    let mut plan = Topic::<Plan>::new(&ipc, &mut w)?;
    let mut curve = Topic::<TargetCurve>::new(&ipc, &mut w)?;
    let mut targets = Topic::<JointTargets>::new(&ipc, &mut w)?;
    let mut servo = Topic::<ServoState>::new(&ipc, &mut w)?;
    let mut truth = Topic::<GroundTruth>::new(&ipc, &mut w)?;
    let mut health = Topic::<Health>::new(&ipc, &mut w)?;
    w.flush()?;
    sync.sync_data()?;
    tracing::info!(path = %path.display(), "logging every topic");
    let mut notifier = Notifier::from_env();
    notifier.ready(&format!("logging to {}", path.display()));
    let sync_ns = (config.logger.sync_interval_s * 1e9) as u64;
    let mut last_sync = monotonic_ns();
    while !signals::terminating() {
        std::thread::sleep(Duration::from_millis(2));
        operator.drain(&mut w)?;
        plan.drain(&mut w)?;
        curve.drain(&mut w)?;
        targets.drain(&mut w)?;
        servo.drain(&mut w)?;
        truth.drain(&mut w)?;
        health.drain(&mut w)?;
        let now = monotonic_ns();
        notifier.watchdog(now);
        if now.saturating_sub(last_sync) >= sync_ns {
            // Close the chunk so that everything so far is readable even if we are killed.
            w.flush()?;
            sync.sync_data()?;
            last_sync = now;
        }
    }
    let topics = vec![
        operator.stats(),
        plan.stats(),
        curve.stats(),
        targets.stats(),
        servo.stats(),
        truth.stats(),
        health.stats(),
    ];
    for (t, n, gaps, restarts) in &topics {
        if *gaps > 0 {
            tracing::warn!(topic = %t, messages = n, gaps, restarts, "messages lost");
        }
    }
    let mut out = w.finish(&topics)?;
    out.flush()?;
    sync.sync_data()?;
    notifier.stopping();
    Ok(())
}

fn create_new(path: &std::path::Path) -> anyhow::Result<(std::fs::File, PathBuf)> {
    let stem = path.with_extension("");
    for k in 0..1000 {
        let p = if k == 0 {
            path.to_path_buf()
        } else {
            PathBuf::from(format!("{}.{k}.mcap", stem.display()))
        };
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&p)
        {
            Ok(f) => return Ok((f, p)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(anyhow::Error::from(e).context(format!("creating {}", p.display())))
            }
        }
    }
    anyhow::bail!("{}: 1000 logs of this run already exist", path.display())
}
