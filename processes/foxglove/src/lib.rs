//! The live Foxglove server: a process of its own that subscribes to the stack's topics like the
//! logger does and serves them over Foxglove's WebSocket protocol (the official `foxglove`
//! crate's server), with the scene of `pipesnake_scene` beside them, so that a Foxglove (or
//! Lichtblick) on the operator's or an engineer's machine shows the robot live with the same
//! layout as a log.
//!
//! Why a process: the server runs a tokio runtime and serialises JSON for every client; in the
//! kinematics or planner process that would share their core and their allocator. Here it only
//! reads shared memory (iceoryx2 subscribers never block a publisher: a slow server drops its own
//! oldest samples), so the control loop cannot tell whether it runs (`pipesnake bench` measures
//! it).
//!
//! Read-only: the server advertises no capability (no client publishing, parameters, services),
//! so a client's `advertise` is answered with an error status and nothing it sends reaches the
//! stack — and the process holds no publisher but its own health. It listens on loopback unless
//! told otherwise (`--listen`).

#![warn(missing_docs)]

use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{Channel, PartialMetadata, RawChannel, Schema, WebSocketServerHandle};
use iceoryx2::service::Service;
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{Context, Error, Ipc, Process, Sub, Vitals};
use pipesnake_scene::{Out, Scene};
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::messages::*;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

/// The default address: loopback only.
pub const DEFAULT_LISTEN: &str = "127.0.0.1:8765";

/// Flags of the Foxglove server.
#[derive(Debug, Clone, clap::Args)]
pub struct FoxgloveArgs {
    /// Where to listen (host:port); loopback by default. Port 0 picks a free one (the ready
    /// line says which).
    #[arg(long, default_value = DEFAULT_LISTEN)]
    pub listen: SocketAddr,
}

/// One stack topic passed on as JSON, on a channel named like the log's.
struct Relay<T: Message + serde::Serialize, S: Service> {
    sub: Sub<T, S>,
    channel: Arc<RawChannel>,
    json: Vec<u8>,
}

impl<T, S> Relay<T, S>
where
    T: Message + serde::Serialize + pipesnake_types::docs::JsonSchema,
    S: Service,
{
    fn new(ipc: &Ipc<S>, ctx: &Arc<foxglove::Context>) -> Result<Self, Error> {
        let schema = serde_json::to_vec(&pipesnake_types::docs::inline_schema::<T>())
            .map_err(|e| Error::Failed(format!("the schema of {}: {e}", T::TOPIC.leaf())))?;
        let channel = ctx
            .channel_builder(T::TOPIC.leaf())
            .message_encoding("json")
            .schema(Schema::new(
                <T as Message>::type_name(),
                "jsonschema",
                schema,
            ))
            .build_raw()
            .map_err(|e| Error::Failed(format!("channel {}: {e}", T::TOPIC.leaf())))?;
        Ok(Relay {
            sub: ipc.subscriber::<T>(256)?,
            channel,
            json: Vec::with_capacity(4096),
        })
    }

    /// Passes every waiting message on; `seen` sees each.
    fn drain(&mut self, mut seen: impl FnMut(&T)) -> Result<(), Error> {
        let (json, channel) = (&mut self.json, &self.channel);
        self.sub.drain(|m| {
            seen(m);
            json.clear();
            // A fixed-layout message always serialises; one that would not is skipped, not
            // passed on half-written.
            if serde_json::to_writer(&mut *json, m).is_ok() {
                channel.log_with_meta(
                    json,
                    PartialMetadata {
                        log_time: Some(m.header().stamp_ns),
                    },
                );
            }
        })?;
        Ok(())
    }
}

/// The Foxglove server process.
pub struct FoxgloveServer<S: Service> {
    server: Option<WebSocketServerHandle>,
    /// The binding of channels to the server: dropped, every channel would be disconnected.
    _context: Arc<foxglove::Context>,
    addr: SocketAddr,
    scene: Scene,
    out: Vec<Out>,
    tf: Channel<FrameTransforms>,
    robot: Channel<SceneUpdate>,
    pipe: Channel<SceneUpdate>,
    truth: Channel<SceneUpdate>,
    operator: Relay<OperatorCommand, S>,
    plan: Relay<Plan, S>,
    curve: Relay<TargetCurve, S>,
    targets: Relay<JointTargets, S>,
    servo: Relay<ServoState, S>,
    ground_truth: Relay<GroundTruth, S>,
    health: Relay<Health, S>,
}

impl<S: Service> FoxgloveServer<S> {
    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    fn received(&self) -> (u64, u64) {
        let subs = [
            (self.operator.sub.received, self.operator.sub.gaps),
            (self.plan.sub.received, self.plan.sub.gaps),
            (self.curve.sub.received, self.curve.sub.gaps),
            (self.targets.sub.received, self.targets.sub.gaps),
            (self.servo.sub.received, self.servo.sub.gaps),
            (self.ground_truth.sub.received, self.ground_truth.sub.gaps),
            (self.health.sub.received, self.health.sub.gaps),
        ];
        subs.iter().fold((0, 0), |(r, g), (a, b)| (r + a, g + b))
    }
}

impl<S: Service> Process<S> for FoxgloveServer<S> {
    const KIND: ProcessKind = ProcessKind::Foxglove;
    type Args = FoxgloveArgs;

    fn new(ctx: &Context<S>, args: FoxgloveArgs) -> Result<Self, Error> {
        let scene = Scene::of(&ctx.config).map_err(|e| Error::Config(e.to_string()))?;
        let fx = foxglove::Context::new();
        let ipc = &ctx.ipc;
        // Channels first: a client that connects at once sees them all.
        let server = FoxgloveServer {
            server: None,
            _context: fx.clone(),
            addr: args.listen,
            scene,
            out: Vec::new(),
            tf: fx.channel_builder(pipesnake_scene::TF_TOPIC).build(),
            robot: fx.channel_builder(pipesnake_scene::ROBOT_TOPIC).build(),
            pipe: fx.channel_builder(pipesnake_scene::PIPE_TOPIC).build(),
            truth: fx.channel_builder(pipesnake_scene::TRUTH_TOPIC).build(),
            operator: Relay::new(ipc, &fx)?,
            plan: Relay::new(ipc, &fx)?,
            curve: Relay::new(ipc, &fx)?,
            targets: Relay::new(ipc, &fx)?,
            servo: Relay::new(ipc, &fx)?,
            ground_truth: Relay::new(ipc, &fx)?,
            health: Relay::new(ipc, &fx)?,
        };
        let handle = fx
            .websocket_server()
            .name(format!("pipesnake {}", ctx.config.prefix))
            .bind(args.listen.ip().to_string(), args.listen.port())
            // No capabilities: read-only.
            .capabilities([])
            .start_blocking()
            .map_err(|e| Error::Config(format!("--listen {}: {e}", args.listen)))?;
        let addr = SocketAddr::new(args.listen.ip(), handle.port());
        if !addr.ip().is_loopback() {
            tracing::warn!(%addr, "serving Foxglove beyond loopback: anyone who reaches this address sees the robot (read-only)");
        }
        Ok(FoxgloveServer {
            server: Some(handle),
            addr,
            ..server
        })
    }

    fn ready(&self) -> String {
        format!("serving Foxglove on ws://{}", self.addr)
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        std::thread::sleep(Duration::from_millis(5));
        let (scene, out) = (&mut self.scene, &mut self.out);
        self.operator.drain(|_| {})?;
        self.plan.drain(|p| scene.take_plan(p))?;
        self.curve.drain(|c| scene.take_curve(c))?;
        self.targets.drain(|t| scene.take_targets(t, out))?;
        self.servo.drain(|s| scene.take_servo(s))?;
        self.ground_truth.drain(|t| scene.take_truth(t, out))?;
        self.health.drain(|_| {})?;
        for o in self.out.drain(..) {
            let meta = PartialMetadata {
                log_time: Some(o.stamp_ns()),
            };
            match &o {
                Out::Frames(f) => self.tf.log_with_meta(f, meta),
                Out::Robot(u) => self.robot.log_with_meta(u, meta),
                Out::Pipe(u) => self.pipe.log_with_meta(u, meta),
                Out::Truth(u) => self.truth.log_with_meta(u, meta),
            }
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        let (received, gaps) = self.received();
        Vitals {
            state: ProcessState::Running,
            input_received: received,
            input_gaps: gaps,
            ..Default::default()
        }
    }

    fn status(&self) -> Option<String> {
        let clients = self.server.as_ref().map_or(0, |s| s.client_count());
        Some(format!("ws://{}: {clients} client(s)", self.addr))
    }

    fn stop(&mut self, _: &Context<S>) -> Result<(), Error> {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
        Ok(())
    }
}
