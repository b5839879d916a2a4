//! The link process: one side of the link, by `[link] role`. Each step waits at most a couple of
//! milliseconds for its main input (the robot: a command from the station; the station: a
//! command from its own input), then carries whatever is pending both ways, and the robot sends
//! its ping when it is due.

use crate::wire::{self, Carried, NewestPing, Ping, PingsSent, Refusal};
use crate::{zenoh_config, LinkError};
use iceoryx2::service::Service;
use pipesnake_runtime::ipc::Message;
use pipesnake_runtime::{Context, Error, Ipc, Process, Pub, Sub, Vitals};
use pipesnake_types::codes::{ProcessKind, ProcessState};
use pipesnake_types::config::{LinkConfig, LinkRole};
use pipesnake_types::messages::*;
use pipesnake_types::monotonic_ns;
use serde::{de::DeserializeOwned, Serialize};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::handlers::{FifoChannel, FifoChannelHandler};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

/// Longest wait of a step for its main input.
const STEP_WAIT: Duration = Duration::from_millis(2);
/// Samples a receiving side queues per topic before Zenoh drops the oldest.
const QUEUE: usize = 256;
/// The robot resends the newest curve this often, ns, so a station that connects later gets it.
const CURVE_RESEND_NS: u64 = 1_000_000_000;
/// A station that has had no ping for this long counts the robot as gone, ns.
const PING_LOST_NS: u64 = 1_000_000_000;

fn zerr(what: &str) -> impl Fn(zenoh::Error) -> Error + '_ {
    move |e| Error::Failed(format!("zenoh: {what}: {e}"))
}

/// A message of the stack as it may cross: serialisable, range-checked on arrival.
pub trait Crossing: Message + Serialize + DeserializeOwned + Checked + PartialEq {}
impl<T: Message + Serialize + DeserializeOwned + Checked + PartialEq> Crossing for T {}

/// Carries one topic one way; `pump` moves what is pending.
trait Relay {
    /// Moves what is pending; (carried, refused).
    fn pump(&mut self, now_ns: u64) -> Result<(u64, u64), Error>;
}

/// A rare topic local → Zenoh (the curve): the newest, resent every `resend_ns`.
struct Outward<T: Crossing, S: Service> {
    sub: Sub<T, S>,
    publisher: Publisher<'static>,
    /// Resend the newest this often (the curve), ns.
    resend_ns: Option<u64>,
    last: Option<(T, u64)>,
}

impl<T: Crossing, S: Service> Outward<T, S> {
    fn new(ipc: &Ipc<S>, session: &zenoh::Session, ns: &str) -> Result<Self, Error> {
        let key = format!("{ns}/{}", T::TOPIC.leaf());
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::Data)
            .wait()
            .map_err(zerr(&key))?;
        Ok(Outward {
            sub: ipc.subscriber::<T>(64)?,
            publisher,
            resend_ns: (T::TOPIC == pipesnake_types::names::Topic::Curve)
                .then_some(CURVE_RESEND_NS),
            last: None,
        })
    }

    fn put(&self, v: &T) -> Result<(), Error> {
        self.publisher
            .put(wire::encode(v))
            .attachment(<T as Message>::type_name())
            .wait()
            .map_err(zerr(T::TOPIC.leaf()))
    }
}

impl<T: Crossing, S: Service> Relay for Outward<T, S> {
    fn pump(&mut self, now_ns: u64) -> Result<(u64, u64), Error> {
        // The newest of a burst crosses (a curve replaces the one before it).
        let mut pending = None::<T>;
        self.sub.drain(|m| pending = Some(*m))?;
        if let Some(m) = pending {
            self.put(&m)?;
            self.last = Some((m, now_ns));
            return Ok((1, 0));
        }
        if let (Some(every), Some((m, at))) = (self.resend_ns, self.last) {
            if now_ns.saturating_sub(at) >= every {
                self.put(&m)?;
                self.last = Some((m, now_ns));
            }
        }
        Ok((0, 0))
    }
}

/// A stream topic local → Zenoh, every message.
struct Stream<T: Crossing, S: Service> {
    sub: Sub<T, S>,
    publisher: Publisher<'static>,
    buffer: Vec<T>,
}

impl<T: Crossing, S: Service> Relay for Stream<T, S> {
    fn pump(&mut self, _now_ns: u64) -> Result<(u64, u64), Error> {
        let buffer = &mut self.buffer;
        self.sub.drain(|m| buffer.push(*m))?;
        let n = self.buffer.len() as u64;
        for m in self.buffer.drain(..) {
            self.publisher
                .put(wire::encode(&m))
                .attachment(<T as Message>::type_name())
                .wait()
                .map_err(zerr(T::TOPIC.leaf()))?;
        }
        Ok((n, 0))
    }
}

/// Zenoh → local topic, each sample decoded and checked.
struct Inward<T: Crossing, S: Service> {
    sub: Subscriber<FifoChannelHandler<Sample>>,
    publisher: Pub<T, S>,
    /// Publish only what differs from the last (the curve, which the robot resends).
    changes_only: bool,
    last: Option<T>,
    refused: u64,
}

impl<T: Crossing, S: Service> Inward<T, S> {
    fn new(ipc: &Ipc<S>, session: &zenoh::Session, ns: &str) -> Result<Self, Error> {
        let key = format!("{ns}/{}", T::TOPIC.leaf());
        Ok(Inward {
            sub: session
                .declare_subscriber(key.clone())
                .with(FifoChannel::new(QUEUE))
                .wait()
                .map_err(zerr(&key))?,
            publisher: ipc.publisher::<T>()?,
            changes_only: T::TOPIC == pipesnake_types::names::Topic::Curve,
            last: None,
            refused: 0,
        })
    }
}

impl<T: Crossing, S: Service> Relay for Inward<T, S> {
    fn pump(&mut self, _now_ns: u64) -> Result<(u64, u64), Error> {
        let (mut carried, mut refused) = (0, 0);
        while let Ok(Some(sample)) = self.sub.try_recv() {
            let attachment = sample.attachment().map(|a| a.to_bytes());
            match wire::decode_checked::<T>(
                <T as Message>::type_name(),
                attachment.as_deref(),
                &sample.payload().to_bytes(),
            ) {
                Ok(m) => {
                    if self.changes_only && self.last.as_ref() == Some(&m) {
                        continue;
                    }
                    self.publisher.send(&m)?;
                    self.last = Some(m);
                    carried += 1;
                }
                Err(e) => {
                    if self.refused.is_power_of_two() || self.refused == 0 {
                        tracing::warn!(
                            topic = T::TOPIC.leaf(),
                            refused = self.refused + 1,
                            "refused a sample from the other side: {e}"
                        );
                    }
                    self.refused += 1;
                    refused += 1;
                }
            }
        }
        if self.changes_only {
            self.publisher.update_connections()?;
        }
        Ok((carried, refused))
    }
}

/// The relays of `topics` one way: `outward` from the local bus to Zenoh, else back.
fn relays<S: Service>(
    topics: &[String],
    outward: bool,
    ipc: &Ipc<S>,
    session: &zenoh::Session,
    ns: &str,
) -> Result<Vec<Box<dyn Relay>>, Error>
where
    S: 'static,
{
    fn one<T: Crossing, S: Service + 'static>(
        outward: bool,
        ipc: &Ipc<S>,
        session: &zenoh::Session,
        ns: &str,
    ) -> Result<Box<dyn Relay>, Error> {
        Ok(match (outward, T::TOPIC) {
            (true, pipesnake_types::names::Topic::Curve) => {
                Box::new(Outward::<T, S>::new(ipc, session, ns)?)
            }
            (true, _) => {
                let key = format!("{ns}/{}", T::TOPIC.leaf());
                Box::new(Stream::<T, S> {
                    sub: ipc.subscriber::<T>(64)?,
                    publisher: session
                        .declare_publisher(key.clone())
                        .congestion_control(CongestionControl::Drop)
                        .priority(Priority::Data)
                        .wait()
                        .map_err(zerr(&key))?,
                    buffer: Vec::with_capacity(64),
                })
            }
            (false, _) => Box::new(Inward::<T, S>::new(ipc, session, ns)?),
        })
    }
    let mut out = vec![];
    for t in topics {
        out.push(match t.as_str() {
            "plan" => one::<Plan, S>(outward, ipc, session, ns)?,
            "curve" => one::<TargetCurve, S>(outward, ipc, session, ns)?,
            "joint_targets" => one::<JointTargets, S>(outward, ipc, session, ns)?,
            "servo_state" => one::<ServoState, S>(outward, ipc, session, ns)?,
            "ground_truth" => one::<GroundTruth, S>(outward, ipc, session, ns)?,
            "health" => one::<Health, S>(outward, ipc, session, ns)?,
            "route_status" => one::<RouteStatus, S>(outward, ipc, session, ns)?,
            "route_choice" => one::<RouteChoice, S>(outward, ipc, session, ns)?,
            // The config's validation allows nothing else this way.
            other => return Err(Error::Config(format!("link: topic {other:?} cannot cross"))),
        });
    }
    Ok(out)
}

/// What the robot side keeps.
struct RobotSide<S: Service> {
    commands: Subscriber<FifoChannelHandler<Sample>>,
    operator: Pub<OperatorCommand, S>,
    ping: Publisher<'static>,
    pings: PingsSent,
    ping_seq: u64,
    ping_period_ns: u64,
    next_ping_ns: u64,
    deadline_ns: u64,
    admitted: u64,
    late: u64,
    worst_late_ns: u64,
    bad: u64,
    last_admitted_ns: Option<u64>,
    refusing: bool,
}

/// What the station side keeps.
struct StationSide<S: Service> {
    operator: Sub<OperatorCommand, S>,
    commands: Publisher<'static>,
    estops: Publisher<'static>,
    newest: Arc<Mutex<NewestPing>>,
    _pings: Subscriber<()>,
    pending: Vec<OperatorCommand>,
    forwarded: u64,
    estops_sent: u64,
    without_ping: u64,
}

enum Side<S: Service> {
    Robot(RobotSide<S>),
    Station(StationSide<S>),
}

/// The link process.
pub struct LinkProcess<S: Service> {
    // Dropped before the session (fields drop in order).
    side: Side<S>,
    relays: Vec<Box<dyn Relay>>,
    carried: u64,
    refused: u64,
    peer: Option<bool>,
    session: zenoh::Session,
    role: LinkRole,
    endpoints: Vec<String>,
}

impl<S: Service + 'static> Process<S> for LinkProcess<S> {
    const KIND: ProcessKind = ProcessKind::Link;
    type Args = pipesnake_runtime::process::NoArgs;

    fn new(ctx: &Context<S>, _: Self::Args) -> Result<Self, Error> {
        let c = &ctx.config;
        let link: &LinkConfig = &c.link;
        link.for_role("link")
            .map_err(|e| Error::config(e.in_file(&ctx.config_path)))?;
        let zc = zenoh_config(link).map_err(|e| match e {
            LinkError::KeyFile(m) => Error::Config(format!("{}: {m}", ctx.config_path.display())),
            LinkError::Zenoh(m) => Error::Config(format!(
                "{}: [link]: zenoh refuses it: {m}",
                ctx.config_path.display()
            )),
        })?;
        let session = zenoh::open(zc)
            .wait()
            .map_err(|e| Error::Failed(format!("zenoh: cannot open the link: {e}")))?;
        let ns = &link.namespace;
        let operator_key = format!("{ns}/{}", pipesnake_types::names::Topic::Operator.leaf());
        let ping_key = format!("{ns}/ping");
        // What crosses to the robot beside the commands (which cross with their age bound):
        // the route choices, judged by the planner against where the body is.
        let beside_commands: Vec<String> = link
            .to_robot
            .iter()
            .filter(|t| t.as_str() != pipesnake_types::names::Topic::Operator.leaf())
            .cloned()
            .collect();
        let (side, relays, endpoints) = match link.role {
            LinkRole::Robot => {
                let side = RobotSide {
                    commands: session
                        .declare_subscriber(operator_key.clone())
                        .with(FifoChannel::new(QUEUE))
                        .wait()
                        .map_err(zerr(&operator_key))?,
                    operator: ctx.ipc.publisher::<OperatorCommand>()?,
                    ping: session
                        .declare_publisher(ping_key.clone())
                        .congestion_control(CongestionControl::Drop)
                        .priority(Priority::InteractiveHigh)
                        .express(true)
                        .wait()
                        .map_err(zerr(&ping_key))?,
                    pings: PingsSent::default(),
                    ping_seq: 0,
                    ping_period_ns: (1e9 / link.ping_hz) as u64,
                    next_ping_ns: 0,
                    deadline_ns: c.wall_ns(c.planner.operator_deadline_s),
                    admitted: 0,
                    late: 0,
                    worst_late_ns: 0,
                    bad: 0,
                    last_admitted_ns: None,
                    refusing: false,
                };
                let mut relays = relays(&link.to_station, true, &ctx.ipc, &session, ns)?;
                relays.extend(self::relays(
                    &beside_commands,
                    false,
                    &ctx.ipc,
                    &session,
                    ns,
                )?);
                (Side::Robot(side), relays, link.listen.clone())
            }
            LinkRole::Station => {
                let newest = Arc::new(Mutex::new(NewestPing::default()));
                let record = newest.clone();
                let pings = session
                    .declare_subscriber(ping_key.clone())
                    .callback(move |sample: Sample| {
                        let read_ns = monotonic_ns();
                        let attachment = sample.attachment().map(|a| a.to_bytes());
                        if let Ok(ping) = wire::decode::<Ping>(
                            wire::PING_TYPE,
                            attachment.as_deref(),
                            &sample.payload().to_bytes(),
                        ) {
                            if let Ok(mut n) = record.lock() {
                                n.record(ping, read_ns);
                            }
                        }
                    })
                    .wait()
                    .map_err(zerr(&ping_key))?;
                let side = StationSide {
                    operator: ctx.ipc.subscriber::<OperatorCommand>(16)?,
                    commands: session
                        .declare_publisher(operator_key.clone())
                        .congestion_control(CongestionControl::Drop)
                        .priority(Priority::InteractiveHigh)
                        .wait()
                        .map_err(zerr(&operator_key))?,
                    estops: session
                        .declare_publisher(operator_key.clone())
                        .congestion_control(CongestionControl::Block)
                        .priority(Priority::RealTime)
                        .express(true)
                        .wait()
                        .map_err(zerr(&operator_key))?,
                    newest,
                    _pings: pings,
                    pending: Vec::with_capacity(16),
                    forwarded: 0,
                    estops_sent: 0,
                    without_ping: 0,
                };
                let mut relays = relays(&link.to_station, false, &ctx.ipc, &session, ns)?;
                relays.extend(self::relays(
                    &beside_commands,
                    true,
                    &ctx.ipc,
                    &session,
                    ns,
                )?);
                (Side::Station(side), relays, link.connect.clone())
            }
        };
        Ok(LinkProcess {
            side,
            relays,
            carried: 0,
            refused: 0,
            peer: None,
            session,
            role: link.role,
            endpoints,
        })
    }

    fn ready(&self) -> String {
        match self.role {
            LinkRole::Robot => format!(
                "link (robot side) listening on {}",
                self.endpoints.join(", ")
            ),
            LinkRole::Station => format!(
                "link (station side) connecting to {}",
                self.endpoints.join(", ")
            ),
        }
    }

    fn step(&mut self, _: &Context<S>) -> Result<(), Error> {
        let peer = match &mut self.side {
            Side::Robot(r) => r.step()?,
            Side::Station(s) => s.step()?,
        };
        let now = monotonic_ns();
        for r in &mut self.relays {
            let (c, x) = r.pump(now)?;
            self.carried += c;
            self.refused += x;
        }
        if self.peer != Some(peer) {
            let who = match self.role {
                LinkRole::Robot => "the station",
                LinkRole::Station => "the robot",
            };
            match (self.peer, peer) {
                (_, true) => tracing::info!("{who} is connected"),
                (None, false) => tracing::info!("waiting for {who}"),
                (Some(true), false) => tracing::warn!("{who} is gone (nothing fresh from it)"),
                _ => {}
            }
            self.peer = Some(peer);
        }
        Ok(())
    }

    fn vitals(&self) -> Vitals {
        let (received, faults, gaps) = match &self.side {
            Side::Robot(r) => (r.admitted, r.bad + self.refused, r.late),
            Side::Station(s) => (s.forwarded, self.refused, s.operator.gaps),
        };
        Vitals {
            state: if self.peer == Some(true) {
                ProcessState::Running
            } else {
                ProcessState::Degraded
            },
            faults,
            input_gaps: gaps,
            input_received: received,
            tick: 0,
        }
    }

    fn status(&self) -> Option<String> {
        let peers = self.session.info().peers_zid().wait().count();
        Some(match &self.side {
            Side::Robot(r) => format!(
                "{peers} station(s) connected; commands admitted {}, refused late {} (worst {:.0} ms), unreadable {}; {} messages out",
                r.admitted,
                r.late,
                r.worst_late_ns as f64 * 1e-6,
                r.bad,
                self.carried
            ),
            Side::Station(s) => format!(
                "{} robot; commands sent {} (emergency stops {}), held back for want of a ping {}; {} messages in, {} refused",
                if peers > 0 { "connected to the" } else { "no" },
                s.forwarded,
                s.estops_sent,
                s.without_ping,
                self.carried,
                self.refused
            ),
        })
    }
}

impl<S: Service> RobotSide<S> {
    /// Waits for commands, admits or refuses each, sends the ping when due. True while the
    /// station's commands are fresh.
    fn step(&mut self) -> Result<bool, Error> {
        let now = monotonic_ns();
        let wait = Duration::from_nanos(self.next_ping_ns.saturating_sub(now)).min(STEP_WAIT);
        let mut next = self.commands.recv_timeout(wait).ok().flatten();
        while let Some(sample) = next {
            self.take(&sample)?;
            next = self.commands.try_recv().ok().flatten();
        }
        let now = monotonic_ns();
        if now >= self.next_ping_ns {
            self.ping_seq += 1;
            let stamp_ns = monotonic_ns();
            // Recorded before it leaves: an answer cannot arrive before the robot knows it.
            self.pings.sent(stamp_ns);
            let ping = Ping {
                seq: self.ping_seq,
                stamp_ns,
            };
            self.ping
                .put(wire::encode(&ping))
                .attachment(wire::PING_TYPE)
                .wait()
                .map_err(zerr("ping"))?;
            self.next_ping_ns =
                if self.next_ping_ns == 0 || now > self.next_ping_ns + self.ping_period_ns {
                    now + self.ping_period_ns
                } else {
                    self.next_ping_ns + self.ping_period_ns
                };
        }
        Ok(self
            .last_admitted_ns
            .is_some_and(|at| monotonic_ns().saturating_sub(at) <= self.deadline_ns))
    }

    fn take(&mut self, sample: &Sample) -> Result<(), Error> {
        let now = monotonic_ns();
        let attachment = sample.attachment().map(|a| a.to_bytes());
        let verdict = wire::decode::<Carried>(
            wire::CARRIED_TYPE,
            attachment.as_deref(),
            &sample.payload().to_bytes(),
        )
        .map_err(Refusal::Unreadable)
        .and_then(|c| wire::admit(&c, now, self.pings, self.deadline_ns));
        match verdict {
            Ok(cmd) => {
                self.operator.send(&cmd)?;
                self.admitted += 1;
                self.last_admitted_ns = Some(cmd.header.origin_stamp_ns);
                if cmd.estop != 0 {
                    tracing::warn!("emergency stop from the station");
                }
                if self.refusing {
                    tracing::info!(admitted = self.admitted, "commands on time again");
                    self.refusing = false;
                }
            }
            Err(why) => {
                match why {
                    Refusal::Late { age_ns } => {
                        self.late += 1;
                        self.worst_late_ns = self.worst_late_ns.max(age_ns);
                    }
                    _ => self.bad += 1,
                }
                if !self.refusing {
                    tracing::warn!("refused a command from the station: {why}");
                    self.refusing = true;
                }
            }
        }
        Ok(())
    }
}

impl<S: Service> StationSide<S> {
    /// Waits for the local input's commands and sends each across. True while the robot's
    /// pings arrive.
    fn step(&mut self) -> Result<bool, Error> {
        self.operator.wait(STEP_WAIT)?;
        let mut pending = std::mem::take(&mut self.pending);
        self.operator.drain(|c| pending.push(*c))?;
        for cmd in pending.drain(..) {
            let newest = self.newest.lock().map(|n| *n).unwrap_or_default();
            let carried = match newest.carry(&cmd) {
                Some(c) => c,
                // An emergency stop crosses even before the first ping (the robot passes it
                // on whatever its age); anything else waits for one.
                None if cmd.estop != 0 => Carried {
                    ping_stamp_ns: 0,
                    held_ns: 0,
                    station_stamp_ns: cmd.header.stamp_ns,
                    command: cmd,
                },
                None => {
                    self.without_ping += 1;
                    continue;
                }
            };
            let publisher = if cmd.estop != 0 {
                self.estops_sent += 1;
                &self.estops
            } else {
                &self.commands
            };
            publisher
                .put(wire::encode(&carried))
                .attachment(wire::CARRIED_TYPE)
                .wait()
                .map_err(zerr("operator"))?;
            self.forwarded += 1;
        }
        self.pending = pending;
        let now = monotonic_ns();
        let newest = self.newest.lock().map(|n| *n).unwrap_or_default();
        Ok(newest.since_ns(now).is_some_and(|d| d <= PING_LOST_NS))
    }
}
