//! The stack's topics over iceoryx2. One publish-subscribe service per topic plus an event
//! service of the same name: a publisher sends, then notifies; a subscriber waits on its
//! listener, then drains. Every process opens services with the same quality-of-service
//! settings (from [`qos`]), so they can start in any order: services are opened or created,
//! never assumed.

use crate::Error;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use pipesnake_types::config::{StackConfig, DEFAULT_IPC_DIR};
use pipesnake_types::messages::Header;
use pipesnake_types::monotonic_ns;
use pipesnake_types::names::Topic;
use std::fmt::Debug;
use std::path::Path;
use std::time::Duration;

type Result<T> = std::result::Result<T, Error>;

fn ipc_err(what: String) -> Error {
    Error::Ipc(what)
}

macro_rules! anyhow {
    ($($t:tt)*) => {
        ipc_err(format!($($t)*))
    };
}

/// What [`Ipc::cleanup_dead_nodes`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cleanup {
    /// Dead nodes whose resources were removed.
    pub removed: u64,
    /// Dead nodes that could not be removed (another user's, or being removed by another).
    pub failed: u64,
}

/// A payload that travels on one topic.
pub trait Message: Copy + Default + Debug + ZeroCopySend + 'static {
    /// Its topic.
    const TOPIC: Topic;
    /// Its header.
    fn header(&self) -> &Header;
    /// Its header, mutably.
    fn header_mut(&mut self) -> &mut Header;
    /// Which of several publishers sent it (sequence numbers count per source); 0 by default.
    fn publisher_index(&self) -> usize {
        0
    }
    /// Its versioned type name (`pipesnake/Plan/v3`), as iceoryx2 matches services by it.
    fn type_name() -> &'static str {
        // SAFETY: only reads the name the derive macro generated; nothing relies on it for layout.
        unsafe { <Self as ZeroCopySend>::type_name() }
    }
}

macro_rules! message {
    ($t:ty, $topic:expr) => {
        impl Message for $t {
            const TOPIC: Topic = $topic;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    };
}

use pipesnake_types::messages as m;
message!(m::OperatorCommand, Topic::Operator);
message!(m::Plan, Topic::Plan);
message!(m::TargetCurve, Topic::Curve);
message!(m::JointTargets, Topic::JointTargets);
message!(m::ServoState, Topic::ServoState);
message!(m::GroundTruth, Topic::GroundTruth);
message!(m::RouteChoice, Topic::RouteChoice);
message!(m::RouteStatus, Topic::RouteStatus);
impl Message for m::Health {
    const TOPIC: Topic = Topic::Health;
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
    fn publisher_index(&self) -> usize {
        self.process as usize
    }
}

/// Quality of service of a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Messages kept for a late or restarted subscriber.
    pub history: usize,
    /// Largest receive buffer a subscriber may ask for.
    pub max_buffer: usize,
}

/// The quality of service of `topic`.
pub fn qos(topic: Topic) -> Qos {
    match topic {
        // The last command, plan, curve, targets and servo state are delivered to a late or
        // restarted subscriber at once: a restarted planner resumes from its last plan.
        // So are the newest route choice and status (a restarted planner meets the last choice
        // again and drops it by its index; a station that connects late sees the verdict).
        Topic::Operator
        | Topic::Plan
        | Topic::Curve
        | Topic::JointTargets
        | Topic::ServoState
        | Topic::RouteChoice
        | Topic::RouteStatus => Qos {
            history: 1,
            max_buffer: 1024,
        },
        Topic::GroundTruth | Topic::Health => Qos {
            history: 0,
            max_buffer: 1024,
        },
    }
}

/// A process's connection to the stack: one iceoryx2 node under the stack's prefix. `S` is the
/// iceoryx2 service type: `ipc::Service` between processes (the default), `local::Service` for
/// a process's logic tested inside one test process.
pub struct Ipc<S: Service = ipc::Service> {
    node: Node<S>,
    prefix: String,
}

impl Ipc<ipc::Service> {
    /// The inter-process node `name` of the stack of `config` (its prefix and `ipc_dir`).
    pub fn of(config: &StackConfig, name: &str) -> Result<Ipc> {
        Ipc::create(&config.prefix, &config.ipc_dir, name)
    }

    /// The inter-process node `name` under `prefix` in the default `ipc_dir` (tests, examples).
    pub fn new(prefix: &str, name: &str) -> Result<Ipc> {
        Ipc::create(prefix, Path::new(DEFAULT_IPC_DIR), name)
    }
}

impl<S: Service> Ipc<S> {
    /// Creates the node `name` under `prefix` (also iceoryx2's file prefix, so stacks with
    /// different prefixes share nothing) with iceoryx2's files in `ipc_dir`, for the service
    /// type `S`.
    pub fn create(prefix: &str, ipc_dir: &Path, name: &str) -> Result<Ipc<S>> {
        let mut config = Config::default();
        config.global.prefix = FileName::new(format!("ps_{prefix}_").as_bytes())
            .map_err(|e| anyhow!("prefix {prefix:?} is not a valid file name prefix: {e:?}"))?;
        // iceoryx2 joins entries onto its root path: it must end in a separator.
        let root = format!("{}/", ipc_dir.display().to_string().trim_end_matches('/'));
        config.global.set_root_path(
            &iceoryx2::prelude::Path::new(root.as_bytes())
                .map_err(|e| anyhow!("ipc_dir {root:?} is not a usable path: {e:?}"))?,
        );
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(|e| anyhow!("node name {name:?}: {e:?}"))?)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<S>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node {name:?}: {e:?}"))?;
        Ok(Ipc {
            node,
            prefix: prefix.to_string(),
        })
    }

    /// Removes what dead nodes of this stack left (shared memory, node and service files):
    /// processes killed outright do not clean up after themselves.
    pub fn cleanup_dead_nodes(&self) -> Cleanup {
        let c = self.node.try_cleanup_dead_nodes();
        Cleanup {
            removed: c.cleanups,
            failed: c.failed_cleanups,
        }
    }

    fn service_name(&self, topic: Topic) -> Result<ServiceName> {
        let name = topic.service_name(&self.prefix);
        ServiceName::new(&name).map_err(|e| anyhow!("service name {name:?}: {e:?}"))
    }

    fn pubsub<T: Message>(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>> {
        let Qos {
            history,
            max_buffer: buffer,
        } = qos(T::TOPIC);
        self.node
            .service_builder(&self.service_name(T::TOPIC)?)
            .publish_subscribe::<T>()
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            // Every process publishes its health: the stack has six, a tool or a test may add one.
            .max_publishers(8)
            .max_subscribers(16)
            .max_nodes(32)
            .open_or_create()
            .map_err(|e| anyhow!("cannot open the {} service: {e:?}", T::TOPIC.leaf()))
    }

    fn event(
        &self,
        topic: Topic,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<S>> {
        self.node
            .service_builder(&self.service_name(topic)?)
            .event()
            .max_notifiers(8)
            .max_listeners(16)
            .max_nodes(32)
            .open_or_create()
            .map_err(|e| anyhow!("cannot open the {} event service: {e:?}", topic.leaf()))
    }

    /// A publisher of `T`.
    pub fn publisher<T: Message>(&self) -> Result<Pub<T, S>> {
        let publisher = self
            .pubsub::<T>()?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a {} publisher: {e:?}", T::TOPIC.leaf()))?;
        let notifier = self
            .event(T::TOPIC)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a {} notifier: {e:?}", T::TOPIC.leaf()))?;
        Ok(Pub {
            publisher,
            notifier,
            seq: 0,
        })
    }

    /// A subscriber of `T` with a receive buffer of `buffer` samples.
    pub fn subscriber<T: Message>(&self, buffer: usize) -> Result<Sub<T, S>> {
        let subscriber = self
            .pubsub::<T>()?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| anyhow!("cannot create a {} subscriber: {e:?}", T::TOPIC.leaf()))?;
        let listener = self
            .event(T::TOPIC)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a {} listener: {e:?}", T::TOPIC.leaf()))?;
        Ok(Sub {
            subscriber,
            listener,
            last_seq: [0; SOURCES],
            gaps: 0,
            restarts: 0,
            received: 0,
        })
    }

    /// The stack's prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }
}

const SOURCES: usize = 8;

/// Publishes `T` and wakes its subscribers.
pub struct Pub<T: Message, S: Service = ipc::Service> {
    publisher: Publisher<S, T, ()>,
    notifier: Notifier<S>,
    seq: u64,
}

impl<T: Message, S: Service> Pub<T, S> {
    /// Stamps (`seq`, `stamp_ns`; `tick` and `origin_stamp_ns` are the caller's), sends, notifies.
    /// Returns the stamp.
    pub fn send(&mut self, msg: &T) -> Result<u64> {
        // Loan first, stamp last: the stamp is the moment the message goes into shared memory.
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loan on {}: {e:?}", T::TOPIC.leaf()))?;
        let mut msg = *msg;
        self.seq += 1;
        let stamp = monotonic_ns();
        let h = msg.header_mut();
        h.seq = self.seq;
        h.stamp_ns = stamp;
        if h.origin_stamp_ns == 0 {
            // A message that descends from no operator input is its own origin.
            h.origin_stamp_ns = stamp;
        }
        sample
            .write_payload(msg)
            .send()
            .map_err(|e| anyhow!("send on {}: {e:?}", T::TOPIC.leaf()))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("notify on {}: {e:?}", T::TOPIC.leaf()))?;
        Ok(stamp)
    }

    /// Delivers history to subscribers that connected since the last send (for rare topics).
    pub fn update_connections(&self) -> Result<()> {
        self.publisher
            .update_connections()
            .map_err(|e| anyhow!("update connections on {}: {e:?}", T::TOPIC.leaf()))
    }

    /// Messages sent.
    pub fn sent(&self) -> u64 {
        self.seq
    }
}

/// Receives `T`, counting sequence gaps (lost messages) and publisher restarts.
pub struct Sub<T: Message, S: Service = ipc::Service> {
    subscriber: Subscriber<S, T, ()>,
    listener: Listener<S>,
    last_seq: [u64; SOURCES],
    /// Messages missed, from sequence numbers.
    pub gaps: u64,
    /// Times the publisher's sequence started again (a restarted publisher).
    pub restarts: u64,
    /// Messages received.
    pub received: u64,
}

impl<T: Message, S: Service> Sub<T, S> {
    fn account(&mut self, msg: &T) {
        let h = msg.header();
        let last = &mut self.last_seq[msg.publisher_index() % SOURCES];
        self.received += 1;
        if h.seq <= *last {
            self.restarts += 1;
        } else if *last != 0 && h.seq > *last + 1 {
            self.gaps += h.seq - *last - 1;
        }
        *last = h.seq;
    }

    /// Receives everything pending, calling `f` on each message in order.
    pub fn drain(&mut self, mut f: impl FnMut(&T)) -> Result<usize> {
        let mut n = 0;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let msg: T = *sample;
                    drop(sample);
                    self.account(&msg);
                    f(&msg);
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(anyhow!("receive on {}: {e:?}", T::TOPIC.leaf())),
            }
        }
    }

    /// Receives everything pending and returns the newest message.
    pub fn latest(&mut self) -> Result<Option<T>> {
        let mut last = None;
        self.drain(|m| last = Some(*m))?;
        Ok(last)
    }

    /// Blocks until the publisher notifies or `timeout` passes; returns true on a notification.
    /// A signal interrupting the wait is not an error (the loop sees `signals::terminating`).
    pub fn wait(&self, timeout: Duration) -> Result<bool> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(e) => Err(anyhow!("wait on {}: {e:?}", T::TOPIC.leaf())),
        }
    }

    /// Spin-then-wait: polls for a sample for at most `spin` (yielding between polls, so that
    /// it can share a core), then blocks on the event for the rest of `timeout`. A busy machine
    /// then costs latency, never samples: the wait always ends on the publisher's notification
    /// or the timeout. True when a sample is pending.
    pub fn spin_then_wait(&self, spin: Duration, timeout: Duration) -> Result<bool> {
        let t0 = std::time::Instant::now();
        while t0.elapsed() < spin {
            if self.has_samples()? {
                // Its notification is consumed here, so that the next block does not wake at once.
                self.clear_events()?;
                return Ok(true);
            }
            if crate::signals::terminating() {
                return Ok(false);
            }
            std::thread::yield_now();
        }
        if let Some(rest) = timeout.checked_sub(t0.elapsed()) {
            self.wait(rest)?;
        }
        self.has_samples()
    }

    /// Consumes pending notifications without blocking.
    pub fn clear_events(&self) -> Result<()> {
        self.listener
            .try_wait(|_| {})
            .map(|_| ())
            .map_err(|e| anyhow!("try_wait on {}: {e:?}", T::TOPIC.leaf()))
    }

    /// True if a message is pending.
    pub fn has_samples(&self) -> Result<bool> {
        self.subscriber
            .has_samples()
            .map_err(|e| anyhow!("has_samples on {}: {e:?}", T::TOPIC.leaf()))
    }
}
