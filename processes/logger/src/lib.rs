//! The logger process: subscribes to every topic with deep buffers (publishers never block: safe
//! overflow) and writes each message to one MCAP file per run (`pipesnake_log`), chunks closed
//! and synced at intervals. A restarted logger never overwrites its predecessor's file: it writes
//! `<prefix>.1.mcap`, `.2`, … beside it.

#![warn(missing_docs)]

use iceoryx2::service::Service;
use pipesnake_log::{TopicStats, Writer};
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{Context, Error, Ipc, Process, Sub, Vitals};
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::messages::*;
use pipesnake_types::monotonic_ns;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

type Out = std::io::BufWriter<std::fs::File>;

fn log_err(e: impl std::fmt::Display) -> Error {
    Error::Failed(format!("writing the log: {e}"))
}

/// One topic's subscription and channel.
struct Channel<T: Message + serde::Serialize, S: Service> {
    sub: Sub<T, S>,
    channel: u16,
    json: Vec<u8>,
}

impl<T, S> Channel<T, S>
where
    T: Message + serde::Serialize + pipesnake_types::docs::JsonSchema,
    S: Service,
{
    fn new(ipc: &Ipc<S>, w: &mut Writer<Out>) -> Result<Self, Error> {
        let schema = pipesnake_types::docs::schema::<T>();
        Ok(Channel {
            sub: ipc.subscriber::<T>(1024)?,
            channel: w
                .channel(T::TOPIC.leaf(), <T as Message>::type_name(), &schema)
                .map_err(log_err)?,
            json: Vec::with_capacity(4096),
        })
    }

    fn drain(&mut self, w: &mut Writer<Out>) -> Result<usize, Error> {
        let mut err = None;
        let (json, channel) = (&mut self.json, self.channel);
        let n = self.sub.drain(|m| {
            json.clear();
            let r = serde_json::to_writer(&mut *json, m)
                .map_err(log_err)
                .and_then(|()| {
                    w.message(channel, monotonic_ns(), m.header().stamp_ns, json)
                        .map_err(log_err)
                });
            if let Err(e) = r {
                err.get_or_insert(e);
            }
        })?;
        match err {
            Some(e) => Err(e),
            None => Ok(n),
        }
    }

    fn stats(&self) -> TopicStats {
        TopicStats {
            topic: T::TOPIC.leaf().to_string(),
            messages: self.sub.received,
            gaps: self.sub.gaps,
            restarts: self.sub.restarts,
        }
    }
}

/// Flags of the logger.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LoggerArgs {
    /// The log file (default: <logger.dir>/<prefix>.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The logger process.
pub struct Logger<S: Service> {
    w: Option<Writer<Out>>,
    sync: std::fs::File,
    path: PathBuf,
    sync_ns: u64,
    last_sync: u64,
    operator: Channel<OperatorCommand, S>,
    plan: Channel<Plan, S>,
    curve: Channel<TargetCurve, S>,
    targets: Channel<JointTargets, S>,
    servo: Channel<ServoState, S>,
    truth: Channel<GroundTruth, S>,
    health: Channel<Health, S>,
}

impl<S: Service> Logger<S> {
    fn writer(&mut self) -> &mut Writer<Out> {
        self.w.as_mut().expect("the writer lives until stop")
    }

    fn stats(&self) -> Vec<TopicStats> {
        vec![
            self.operator.stats(),
            self.plan.stats(),
            self.curve.stats(),
            self.targets.stats(),
            self.servo.stats(),
            self.truth.stats(),
            self.health.stats(),
        ]
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl<S: Service> Process<S> for Logger<S> {
    const KIND: ProcessKind = ProcessKind::Logger;
    type Args = LoggerArgs;

    fn new(ctx: &Context<S>, args: LoggerArgs) -> Result<Self, Error> {
        let c = &ctx.config;
        let path = args
            .out
            .unwrap_or_else(|| c.logger.dir.join(format!("{}.mcap", c.prefix)));
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)
                .map_err(|e| Error::Failed(format!("creating {}: {e}", dir.display())))?;
        }
        let (file, path) = create_new(&path)?;
        let sync = file.try_clone().map_err(log_err)?;
        let config_text = pipesnake_types::config::read_text(&ctx.config_path)?;
        let scenario_text = match &c.scenario {
            Some(p) => pipesnake_types::config::read_text(p)?,
            None => String::new(),
        };
        let mut w = Writer::new(
            std::io::BufWriter::with_capacity(1 << 16, file),
            &c.prefix,
            &config_text,
            &scenario_text,
        )
        .map_err(log_err)?;
        let ipc = &ctx.ipc;
        let mut logger = Logger {
            operator: Channel::new(ipc, &mut w)?,
            plan: Channel::new(ipc, &mut w)?,
            curve: Channel::new(ipc, &mut w)?,
            targets: Channel::new(ipc, &mut w)?,
            servo: Channel::new(ipc, &mut w)?,
            truth: Channel::new(ipc, &mut w)?,
            health: Channel::new(ipc, &mut w)?,
            w: Some(w),
            sync,
            path,
            sync_ns: (c.logger.sync_interval_s * 1e9) as u64,
            last_sync: monotonic_ns(),
        };
        logger.writer().flush().map_err(log_err)?;
        logger.sync.sync_data().map_err(log_err)?;
        tracing::info!(path = %logger.path.display(), "logging every topic");
        Ok(logger)
    }

    fn ready(&self) -> String {
        format!("logging to {}", self.path.display())
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        std::thread::sleep(Duration::from_millis(2));
        let w = self.w.as_mut().expect("the writer lives until stop");
        self.operator.drain(w)?;
        self.plan.drain(w)?;
        self.curve.drain(w)?;
        self.targets.drain(w)?;
        self.servo.drain(w)?;
        self.truth.drain(w)?;
        self.health.drain(w)?;
        let now = monotonic_ns();
        if now.saturating_sub(self.last_sync) >= self.sync_ns {
            // Close the chunk so that everything so far is readable even if we are killed.
            self.writer().flush().map_err(log_err)?;
            self.sync.sync_data().map_err(log_err)?;
            self.last_sync = now;
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        let stats = self.stats();
        Vitals {
            state: ProcessState::Running,
            input_gaps: stats.iter().map(|t| t.gaps).sum(),
            input_received: stats.iter().map(|t| t.messages).sum(),
            ..Default::default()
        }
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        let topics = self.stats();
        for t in &topics {
            if t.gaps > 0 {
                tracing::warn!(topic = %t.topic, messages = t.messages, gaps = t.gaps, restarts = t.restarts, "messages lost");
            }
        }
        let w = self.w.take().expect("stopped once");
        let mut out = w.finish(&topics).map_err(log_err)?;
        out.flush().map_err(log_err)?;
        self.sync.sync_data().map_err(log_err)?;
        Ok(())
    }
}

fn create_new(path: &Path) -> Result<(std::fs::File, PathBuf), Error> {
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
            Err(e) => return Err(Error::Failed(format!("creating {}: {e}", p.display()))),
        }
    }
    Err(Error::Failed(format!(
        "{}: 1000 logs of this run already exist",
        path.display()
    )))
}
