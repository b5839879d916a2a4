//! pipesnake-logger: subscribes to every topic with deep buffers (publishers never block: safe
//! overflow) and appends each message to one JSON-lines file per run, flushed at intervals.

use clap::Parser;
use pipesnake_logger::{Record, Writer};
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{notify::Notifier, signals, Ipc, Sub, EXIT_CONFIG};
use pipesnake_types::config::StackConfig;
use pipesnake_types::messages::*;
use pipesnake_types::monotonic_ns;
use std::path::PathBuf;
use std::time::Duration;

/// The logger process of the pipesnake stack.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The stack's config file.
    #[arg(long)]
    config: PathBuf,
    /// The log file (default: <logger.dir>/<prefix>.jsonl).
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
}

impl<T: Message + serde::Serialize> Topic<T> {
    fn drain(&mut self, w: &mut Writer<std::fs::File>) -> anyhow::Result<usize> {
        let mut err = None;
        let n = self.sub.drain(|m| {
            let rec = Record::Message {
                topic: T::TOPIC.leaf().to_string(),
                log_ns: monotonic_ns(),
                msg: serde_json::to_value(m).unwrap_or_default(),
            };
            if let Err(e) = w.write(&rec) {
                err = Some(e);
            }
        })?;
        if let Some(e) = err {
            return Err(e.into());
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

fn run(args: &Args, config: &StackConfig) -> anyhow::Result<()> {
    let ipc = Ipc::new(&config.prefix, "logger")?;
    let buf = 1024;
    let mut operator = Topic {
        sub: ipc.subscriber::<OperatorCommand>(buf)?,
    };
    let mut plan = Topic {
        sub: ipc.subscriber::<Plan>(buf)?,
    };
    let mut curve = Topic {
        sub: ipc.subscriber::<TargetCurve>(buf)?,
    };
    let mut targets = Topic {
        sub: ipc.subscriber::<JointTargets>(buf)?,
    };
    let mut servo = Topic {
        sub: ipc.subscriber::<ServoState>(buf)?,
    };
    let mut truth = Topic {
        sub: ipc.subscriber::<GroundTruth>(buf)?,
    };
    let mut health = Topic {
        sub: ipc.subscriber::<Health>(buf)?,
    };
    let path = args
        .out
        .clone()
        .unwrap_or_else(|| config.logger.dir.join(format!("{}.jsonl", config.prefix)));
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)?;
    let mut w = Writer::new(file);
    let config_text = std::fs::read_to_string(&args.config).unwrap_or_default();
    let scenario_text = config
        .scenario
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .unwrap_or_default();
    w.write(&Record::Meta {
        prefix: config.prefix.clone(),
        config: config_text,
        scenario: scenario_text,
    })?;
    w.flush()?;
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
            w.flush()?;
            w.get_mut().sync_data()?;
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
    w.write(&Record::Summary { topics })?;
    w.flush()?;
    w.get_mut().sync_data()?;
    notifier.stopping();
    Ok(())
}
