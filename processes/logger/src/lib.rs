//! The logger process: subscribes to every topic with deep buffers (publishers never block: safe
//! overflow) and writes each message to one MCAP file per run (`pipesnake_log`), chunks closed
//! and synced at intervals. A restarted logger never overwrites its predecessor's file: it writes
//! `<prefix>.1.mcap`, `.2`, … beside it. A full disk does not end it (a logger that exits on a
//! full disk only crash-loops): it counts what it cannot write, reports itself degraded with those
//! messages as its faults, and goes on in the next file once there is room.

#![warn(missing_docs)]

use iceoryx2::service::Service;
use pipesnake_log::{TopicStats, Writer};
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{Context, Error, Ipc, Process, Sub, Vitals};
use pipesnake_scene::Scene;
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

/// How often a logger that could not write checks whether it can again.
const RETRY_NS: u64 = 1_000_000_000;

/// One topic's subscription and channel.
struct Channel<T: Message + serde::Serialize, S: Service> {
    sub: Sub<T, S>,
    channel: u16,
    json: Vec<u8>,
    /// Messages received while the log could not be written.
    unrecorded: u64,
}

impl<T, S> Channel<T, S>
where
    T: Message + serde::Serialize + pipesnake_types::docs::JsonSchema,
    S: Service,
{
    fn new(ipc: &Ipc<S>) -> Result<Self, Error> {
        Ok(Channel {
            sub: ipc.subscriber::<T>(1024)?,
            channel: 0,
            json: Vec::with_capacity(4096),
            unrecorded: 0,
        })
    }

    /// Declares the topic's channel in a new file.
    fn declare(&mut self, w: &mut Writer<Out>) -> Result<(), String> {
        let schema = pipesnake_types::docs::inline_schema::<T>();
        self.channel = w
            .channel(T::TOPIC.leaf(), <T as Message>::type_name(), &schema)
            .map_err(|e| e.to_string())?;
        Ok(())
    }

    /// Writes every message waiting into `w`; with no file, counts them as unrecorded. The
    /// first write error leaves the rest of this drain unrecorded too (the message it failed on
    /// is in the writer's open chunk, for [`Logger::fail`] to settle). `seen` sees every
    /// message, written or not.
    fn drain(
        &mut self,
        file: &mut Option<File>,
        mut seen: impl FnMut(&T),
    ) -> Result<Option<String>, Error> {
        let mut err = None;
        let (json, channel, unrecorded) = (&mut self.json, self.channel, &mut self.unrecorded);
        self.sub.drain(|m| {
            seen(m);
            let Some(out) = file.as_mut().map(|f| &mut f.w).filter(|_| err.is_none()) else {
                *unrecorded += 1;
                return;
            };
            json.clear();
            if let Err(e) = serde_json::to_writer(&mut *json, m) {
                *unrecorded += 1;
                err = Some(e.to_string());
            } else if let Err(e) = out.message(channel, monotonic_ns(), m.header().stamp_ns, json) {
                err = Some(e.to_string());
            }
        })?;
        Ok(err)
    }

    fn stats(&self) -> TopicStats {
        TopicStats {
            topic: T::TOPIC.leaf().to_string(),
            messages: self.sub.received,
            gaps: self.sub.gaps,
            restarts: self.sub.restarts,
            unrecorded: self.unrecorded,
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

/// The file being written.
struct File {
    w: Writer<Out>,
    sync: std::fs::File,
}

/// Why the logger is not writing, and since when.
struct Down {
    reason: String,
    since_ns: u64,
    last_try_ns: u64,
}

/// The logger process. A write that fails (a full disk, an I/O error) does not end it: the file
/// is left as far as it got (readable to its last closed chunk), every message from then on is
/// counted as unrecorded (its `faults`, state degraded, so `run` fails), and once the file
/// system has `[logger] resume_free_bytes` free again it goes on in the next file
/// (`<prefix>.k.mcap`) — never crash-looping against a full disk.
pub struct Logger<S: Service> {
    /// None while the log cannot be written.
    file: Option<File>,
    /// The file written last (or tried).
    path: PathBuf,
    first: PathBuf,
    prefix: String,
    config_text: String,
    scenario_text: String,
    resume_free_bytes: u64,
    down: Option<Down>,
    sync_ns: u64,
    last_sync: u64,
    operator: Channel<OperatorCommand, S>,
    plan: Channel<Plan, S>,
    curve: Channel<TargetCurve, S>,
    targets: Channel<JointTargets, S>,
    servo: Channel<ServoState, S>,
    truth: Channel<GroundTruth, S>,
    health: Channel<Health, S>,
    choice: Channel<RouteChoice, S>,
    route: Channel<RouteStatus, S>,
    /// The Foxglove scene computed from what is recorded, written on its own channels
    /// (`pipesnake_scene::TOPICS`). It is derived data: what a full disk keeps from the file is
    /// not counted as unrecorded (the stack's topics it comes from are).
    scene: Scene,
    scene_channels: [u16; pipesnake_scene::TOPICS.len()],
    scene_out: Vec<pipesnake_scene::Out>,
    scene_buf: Vec<u8>,
}

impl<S: Service> Logger<S> {
    fn stats(&self) -> Vec<TopicStats> {
        vec![
            self.operator.stats(),
            self.plan.stats(),
            self.curve.stats(),
            self.targets.stats(),
            self.servo.stats(),
            self.truth.stats(),
            self.health.stats(),
            self.choice.stats(),
            self.route.stats(),
        ]
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn unrecorded(&self) -> u64 {
        self.stats().iter().map(|t| t.unrecorded).sum()
    }

    /// Starts the next file: header, attachments, every channel, synced.
    fn open(&mut self, path: &Path) -> Result<(), String> {
        let (file, path) = create_new(path)?;
        self.path = path;
        let sync = file.try_clone().map_err(|e| e.to_string())?;
        let mut w = Writer::new(
            std::io::BufWriter::with_capacity(1 << 16, file),
            &self.prefix,
            &self.config_text,
            &self.scenario_text,
        )
        .map_err(|e| e.to_string())?;
        self.operator.declare(&mut w)?;
        self.plan.declare(&mut w)?;
        self.curve.declare(&mut w)?;
        self.targets.declare(&mut w)?;
        self.servo.declare(&mut w)?;
        self.truth.declare(&mut w)?;
        self.health.declare(&mut w)?;
        self.choice.declare(&mut w)?;
        self.route.declare(&mut w)?;
        for (k, (topic, _)) in pipesnake_scene::TOPICS.iter().enumerate() {
            let schema = pipesnake_scene::schema_of(topic)
                .ok_or_else(|| format!("no schema for {topic}"))?;
            self.scene_channels[k] = w
                .raw_channel(
                    topic,
                    &schema.name,
                    &schema.encoding,
                    &schema.data,
                    &schema.encoding,
                )
                .map_err(|e| e.to_string())?;
        }
        w.flush().map_err(|e| e.to_string())?;
        sync.sync_data().map_err(|e| e.to_string())?;
        self.file = Some(File { w, sync });
        Ok(())
    }

    /// Writes the scene's messages of this step (dropped while the log cannot be written).
    fn write_scene(&mut self) -> Result<(), String> {
        let Some(f) = self.file.as_mut() else {
            self.scene_out.clear();
            return Ok(());
        };
        for o in self.scene_out.drain(..) {
            let k = pipesnake_scene::TOPICS
                .iter()
                .position(|(t, _)| *t == o.topic())
                .ok_or_else(|| format!("no channel for {}", o.topic()))?;
            self.scene_buf.clear();
            o.encode(&mut self.scene_buf)?;
            f.w.message(
                self.scene_channels[k],
                monotonic_ns(),
                o.stamp_ns(),
                &self.scene_buf,
            )
            .map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// Stops writing after a failed write; the file keeps what reached it. The messages of
    /// the open chunk that did not reach it count as unrecorded.
    fn fail(&mut self, reason: String) {
        if let Some(File { w, sync }) = self.file.take() {
            drop(sync);
            let ended = w.abandon(&self.path);
            if let Some(e) = &ended.read_error {
                tracing::error!(path = %self.path.display(), error = %e, "cannot read back what reached the file: its open chunk counted unrecorded");
            }
            for (channel, unrecorded) in [
                (self.operator.channel, &mut self.operator.unrecorded),
                (self.plan.channel, &mut self.plan.unrecorded),
                (self.curve.channel, &mut self.curve.unrecorded),
                (self.targets.channel, &mut self.targets.unrecorded),
                (self.servo.channel, &mut self.servo.unrecorded),
                (self.truth.channel, &mut self.truth.unrecorded),
                (self.health.channel, &mut self.health.unrecorded),
                (self.choice.channel, &mut self.choice.unrecorded),
                (self.route.channel, &mut self.route.unrecorded),
            ] {
                *unrecorded += ended.lost.get(&channel).copied().unwrap_or(0);
            }
        }
        let now = monotonic_ns();
        tracing::error!(path = %self.path.display(), %reason, "the log cannot be written: counting messages as unrecorded until the disk has room");
        self.down = Some(Down {
            reason,
            since_ns: now,
            last_try_ns: now,
        });
    }

    /// While down: once a second, if the disk has room again, the next file.
    fn retry(&mut self) {
        let now = monotonic_ns();
        let Some(down) = self.down.as_mut() else {
            return;
        };
        if now.saturating_sub(down.last_try_ns) < RETRY_NS {
            return;
        }
        down.last_try_ns = now;
        let dir = self.first.parent().unwrap_or(Path::new("."));
        match free_bytes(dir) {
            Ok(free) if free >= self.resume_free_bytes => {}
            Ok(_) | Err(_) => return,
        }
        let first = self.first.clone();
        match self.open(&first) {
            Ok(()) => {
                let down = self.down.take().expect("down");
                tracing::warn!(
                    path = %self.path.display(),
                    unrecorded = self.unrecorded(),
                    down_s = now.saturating_sub(down.since_ns) as f64 * 1e-9,
                    reason = %down.reason,
                    "logging again, in a new file"
                );
            }
            Err(e) => {
                // Still no room (or no file): stay down, try again in a second.
                if let Some(d) = self.down.as_mut() {
                    d.reason = e;
                }
            }
        }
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
        let config_text = pipesnake_types::config::read_text(&ctx.config_path)?;
        let scenario_text = match &c.scenario {
            Some(p) => pipesnake_types::config::read_text(p)?,
            None => String::new(),
        };
        let ipc = &ctx.ipc;
        let mut logger = Logger {
            file: None,
            path: path.clone(),
            first: path.clone(),
            prefix: c.prefix.clone(),
            config_text,
            scenario_text,
            resume_free_bytes: c.logger.resume_free_bytes,
            down: None,
            operator: Channel::new(ipc)?,
            plan: Channel::new(ipc)?,
            curve: Channel::new(ipc)?,
            targets: Channel::new(ipc)?,
            servo: Channel::new(ipc)?,
            truth: Channel::new(ipc)?,
            health: Channel::new(ipc)?,
            choice: Channel::new(ipc)?,
            route: Channel::new(ipc)?,
            scene: match Scene::of(c) {
                Ok(scene) => scene,
                Err(e) => {
                    // The planner refuses such a scenario; the log must still be written.
                    tracing::warn!(error = %e, "the Foxglove scene has no pipe: its scenario does not load");
                    Scene::new(c.robot.clone(), &c.physics, None, Vec::new())
                }
            },
            scene_channels: [0; pipesnake_scene::TOPICS.len()],
            scene_out: Vec::new(),
            scene_buf: Vec::with_capacity(1 << 14),
            sync_ns: (c.logger.sync_interval_s * 1e9) as u64,
            last_sync: monotonic_ns(),
        };
        // A disk already full at start is the same fault as one that fills: not a restart loop.
        match logger.open(&path) {
            Ok(()) => tracing::info!(path = %logger.path.display(), "logging every topic"),
            Err(e) => logger.fail(e),
        }
        Ok(logger)
    }

    fn ready(&self) -> String {
        match &self.down {
            None => format!("logging to {}", self.path.display()),
            Some(d) => format!("NOT logging ({}): waiting for room", d.reason),
        }
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        std::thread::sleep(Duration::from_millis(2));
        self.retry();
        let w = &mut self.file;
        let (scene, out) = (&mut self.scene, &mut self.scene_out);
        let errors = [
            self.operator.drain(w, |_| {})?,
            self.plan.drain(w, |p| scene.take_plan(p))?,
            self.curve.drain(w, |c| scene.take_curve(c))?,
            self.targets.drain(w, |t| scene.take_targets(t, out))?,
            self.servo.drain(w, |s| scene.take_servo(s))?,
            self.truth.drain(w, |t| scene.take_truth(t, out))?,
            self.health.drain(w, |_| {})?,
            self.choice.drain(w, |_| {})?,
            self.route.drain(w, |_| {})?,
        ];
        if let Some(e) = errors.into_iter().flatten().next() {
            self.scene_out.clear();
            self.fail(e);
            return Ok(());
        }
        if let Err(e) = self.write_scene() {
            self.fail(e);
            return Ok(());
        }
        let now = monotonic_ns();
        if let Some(f) = self
            .file
            .as_mut()
            .filter(|_| now.saturating_sub(self.last_sync) >= self.sync_ns)
        {
            // Close the chunk so that everything so far is readable even if we are killed.
            let synced =
                f.w.flush()
                    .map_err(|e| e.to_string())
                    .and_then(|()| f.sync.sync_data().map_err(|e| e.to_string()));
            self.last_sync = now;
            if let Err(e) = synced {
                self.fail(e);
            }
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        let stats = self.stats();
        Vitals {
            state: match self.down {
                None => ProcessState::Running,
                Some(_) => ProcessState::Degraded,
            },
            // Every message it could not write is a fault: `run` fails a run with any.
            faults: stats.iter().map(|t| t.unrecorded).sum(),
            input_gaps: stats.iter().map(|t| t.gaps).sum(),
            input_received: stats.iter().map(|t| t.messages).sum(),
            ..Default::default()
        }
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        let topics = self.stats();
        for t in &topics {
            if t.gaps > 0 || t.unrecorded > 0 {
                tracing::warn!(topic = %t.topic, messages = t.messages, gaps = t.gaps, restarts = t.restarts, unrecorded = t.unrecorded, "messages lost");
            }
        }
        let Some(File { w, sync }) = self.file.take() else {
            return Err(Error::Failed(format!(
                "stopped without a log file: {} messages not recorded ({})",
                self.unrecorded(),
                self.down.as_ref().map_or("", |d| d.reason.as_str())
            )));
        };
        let mut out = w.finish(&topics).map_err(log_err)?;
        out.flush().map_err(log_err)?;
        sync.sync_data().map_err(log_err)?;
        Ok(())
    }
}

/// Bytes free to an unprivileged writer on the file system holding `dir`.
fn free_bytes(dir: &Path) -> Result<u64, String> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).map_err(|e| e.to_string())?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a NUL-terminated path and `st` a properly sized out-parameter.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(format!(
            "statvfs {}: {}",
            dir.display(),
            std::io::Error::last_os_error()
        ));
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

fn create_new(path: &Path) -> Result<(std::fs::File, PathBuf), String> {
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
            Err(e) => return Err(format!("creating {}: {e}", p.display())),
        }
    }
    Err(format!(
        "{}: 1000 logs of this run already exist",
        path.display()
    ))
}
