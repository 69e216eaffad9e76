//! The iceoryx2 link between the controller and the sidecar: payload types
//! ([`messages`]), typed topics with the quality of service both sides must agree on, and a
//! [`Link`] that opens them under `osil/<instance>/<topic>`, and the wake-up [`Signal`]s a
//! virtual-time session blocks on instead of polling.
//!
//! Every topic keeps only the newest samples when a reader falls behind (safe overflow), so
//! no writer ever blocks on a slow or dead reader; a signal's notifications coalesce, so no
//! notifier blocks either.

pub mod messages;
pub mod remote;

use std::marker::PhantomData;

use std::time::Duration;

use iceoryx2::port::listener::Listener as IoxListener;
use iceoryx2::port::notifier::Notifier as IoxNotifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;
pub use messages::*;

/// The iceoryx2 service flavour both processes use (inter-process, single-threaded ports).
pub type IpcService = ipc::Service;

/// A publisher of `T` on the link.
pub type Publisher<T> = IoxPublisher<IpcService, T, ()>;

/// A subscriber to `T` on the link.
pub type Subscriber<T> = IoxSubscriber<IpcService, T, ()>;

/// The sending end of a [`Signal`].
pub type Notifier = IoxNotifier<IpcService>;

/// The waiting end of a [`Signal`].
pub type Listener = IoxListener<IpcService>;

/// One topic: its name under the instance, its payload type and its queue sizes.
#[derive(Debug)]
pub struct Topic<T> {
    /// Name below `osil/<instance>/`.
    pub name: &'static str,
    /// Samples a subscriber buffers before the oldest is overwritten.
    pub buffer: usize,
    /// Samples a late subscriber receives from before it connected.
    pub history: usize,
    payload: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    const fn new(name: &'static str, buffer: usize, history: usize) -> Self {
        Self {
            name,
            buffer,
            history,
            payload: PhantomData,
        }
    }
}

/// Controller → all, every cycle. Readers want the newest; a short buffer is enough.
pub const ROBOT_STATE: Topic<RobotState> = Topic::new("robot_state", 16, 1);
/// Sidecar → controller.
pub const CORRECTION: Topic<Correction> = Topic::new("correction", 8, 0);
/// Sidecar → controller; deep enough for the longest replay's chunks.
pub const COMMAND: Topic<Command> = Topic::new("command", 160, 0);
/// Controller → sidecar, on every change; the newest is kept for late readers.
pub const STATUS: Topic<Status> = Topic::new("status", 64, 1);
/// Controller → sidecar liveness.
pub const CONTROLLER_HEARTBEAT: Topic<Heartbeat> = Topic::new("heartbeat/controller", 4, 1);
/// Sidecar → controller liveness.
pub const SIDECAR_HEARTBEAT: Topic<Heartbeat> = Topic::new("heartbeat/sidecar", 4, 0);
/// Sidecar → controller on the virtual clock: how far the arm may run. The newest counts.
pub const CLOCK_GRANT: Topic<ClockGrant> = Topic::new("sim/clock", 8, 0);
/// Controller → sidecar in the MuJoCo world: the physics' state after every cycle. The
/// sidecar reads the newest; a buffer of a few cycles covers a slow reader's gap.
pub const WORLD_STATE: Topic<WorldSnapshot> = Topic::new("sim/world", 16, 1);
/// A wake-up call without payload (an iceoryx2 event service): whoever waits for what a
/// topic brings blocks on its signal instead of polling, and wakes as soon as it is sent.
/// Notifications sent while nobody waits are kept (coalesced) until the next wait.
#[derive(Debug)]
pub struct Signal {
    /// Name below `osil/<instance>/`.
    pub name: &'static str,
}

/// Sidecar → controller on the virtual clock: a [`CLOCK_GRANT`] was published.
pub const GRANTED: Signal = Signal {
    name: "sim/clock/granted",
};
/// Controller → sidecar on the virtual clock: the arm ran every granted cycle and their
/// robot states are published.
pub const GRANT_REACHED: Signal = Signal {
    name: "sim/clock/reached",
};

/// Transport benchmark: probes out to the controller's echo port.
pub const ECHO_PING: Topic<Probe> = Topic::new("echo/ping", 4, 0);
/// Transport benchmark: probes back from the echo port.
pub const ECHO_PONG: Topic<Probe> = Topic::new("echo/pong", 4, 0);

/// Ports per topic; room for a restarted process while its dead predecessor is cleaned up,
/// and for monitoring tools.
const MAX_PORTS: usize = 8;

/// Why the link could not be opened.
#[derive(Debug, thiserror::Error)]
#[error("iceoryx2 link {what}: {detail}")]
pub struct LinkError {
    what: String,
    detail: String,
}

impl LinkError {
    fn new(what: impl Into<String>, detail: impl std::fmt::Debug) -> Self {
        Self {
            what: what.into(),
            detail: format!("{detail:?}"),
        }
    }
}

/// A process's node on the link, for one instance.
pub struct Link {
    node: Node<IpcService>,
    instance: String,
}

impl Link {
    /// Opens the link for `instance` as `node_name` (e.g. "osil-controller"). Creating the
    /// node removes what dead processes left behind (SIGKILL leaves shared memory), so a
    /// restart needs no manual cleanup.
    pub fn open(instance: &str, node_name: &str) -> Result<Self, LinkError> {
        check_instance(instance)
            .map_err(|e| LinkError::new(format!("instance {instance:?}"), e))?;
        // iceoryx2 logs to stderr; keep it to errors unless IOX2_LOG_LEVEL asks for more.
        set_log_level_from_env_or(LogLevel::Error);
        let name = NodeName::new(node_name)
            .map_err(|e| LinkError::new(format!("node name {node_name:?}"), e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<IpcService>()
            .map_err(|e| LinkError::new("node", e))?;
        // Clean dead nodes explicitly too (creation already tries; this reports nothing on success).
        let _ = node.try_cleanup_dead_nodes();
        Ok(Self {
            node,
            instance: instance.to_string(),
        })
    }

    /// The instance name.
    pub fn instance(&self) -> &str {
        &self.instance
    }

    /// The full service name of a topic: `osil/<instance>/<topic>`.
    pub fn service_name<T>(&self, topic: &Topic<T>) -> String {
        format!("osil/{}/{}", self.instance, topic.name)
    }

    fn service<T: ZeroCopySend + std::fmt::Debug + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<IpcService, T, ()>,
        LinkError,
    > {
        let full = self.service_name(topic);
        let name = ServiceName::new(&full).map_err(|e| LinkError::new(&full, e))?;
        self.node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(topic.buffer)
            .history_size(topic.history)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .max_nodes(2 * MAX_PORTS)
            .open_or_create()
            .map_err(|e| LinkError::new(&full, e))
    }

    /// A publisher on `topic`.
    pub fn publisher<T: ZeroCopySend + std::fmt::Debug + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Publisher<T>, LinkError> {
        self.service(topic)?
            .publisher_builder()
            .create()
            .map_err(|e| LinkError::new(format!("publisher {}", self.service_name(topic)), e))
    }

    /// A subscriber to `topic`.
    pub fn subscriber<T: ZeroCopySend + std::fmt::Debug + 'static>(
        &self,
        topic: &Topic<T>,
    ) -> Result<Subscriber<T>, LinkError> {
        self.service(topic)?
            .subscriber_builder()
            .create()
            .map_err(|e| LinkError::new(format!("subscriber {}", self.service_name(topic)), e))
    }

    fn event_service(
        &self,
        signal: &Signal,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<IpcService>, LinkError> {
        let full = format!("osil/{}/{}", self.instance, signal.name);
        let name = ServiceName::new(&full).map_err(|e| LinkError::new(&full, e))?;
        self.node
            .service_builder(&name)
            .event()
            .max_notifiers(MAX_PORTS)
            .max_listeners(MAX_PORTS)
            .max_nodes(2 * MAX_PORTS)
            .open_or_create()
            .map_err(|e| LinkError::new(&full, e))
    }

    /// The sending end of `signal`.
    pub fn notifier(&self, signal: &Signal) -> Result<Notifier, LinkError> {
        self.event_service(signal)?
            .notifier_builder()
            .create()
            .map_err(|e| LinkError::new(format!("notifier {}", signal.name), e))
    }

    /// The waiting end of `signal`.
    pub fn listener(&self, signal: &Signal) -> Result<Listener, LinkError> {
        self.event_service(signal)?
            .listener_builder()
            .create()
            .map_err(|e| LinkError::new(format!("listener {}", signal.name), e))
    }
}

/// Wakes every waiter on the notifier's signal. A signal is only a hint to look now (the
/// samples carry the facts, and every waiter also looks on its own timeout), so a failed
/// notification is not an error.
pub fn notify(notifier: &Notifier) {
    let _ = notifier.notify();
}

/// Blocks until the signal comes or `timeout` passes, whichever is first; consumes every
/// notification waiting. Returns whether one came. A failed wait sleeps the timeout instead,
/// so a waiter never spins.
pub fn wait(listener: &Listener, timeout: Duration) -> bool {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(count) => count > 0,
        Err(_) => {
            std::thread::sleep(timeout);
            false
        }
    }
}

/// An instance name must be one path segment of letters, digits, `-` and `_`.
pub fn check_instance(instance: &str) -> Result<(), String> {
    if instance.is_empty() || instance.len() > 64 {
        return Err("must be 1–64 characters".into());
    }
    if !instance
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err("may hold only letters, digits, '-' and '_'".into());
    }
    Ok(())
}

/// Publishes `value` (copied into a loaned sample); returns how many subscribers got it.
pub fn publish<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    publisher: &Publisher<T>,
    value: T,
) -> Result<usize, String> {
    let sample = publisher.loan_uninit().map_err(|e| format!("{e:?}"))?;
    sample
        .write_payload(value)
        .send()
        .map_err(|e| format!("{e:?}"))
}

/// Connects subscribers that joined since the last sample and hands them the topic's
/// history: a reader that subscribes while nothing is being published (a controller waiting
/// for its first time grant) still gets the newest sample.
pub fn deliver_history<T: ZeroCopySend + std::fmt::Debug + 'static>(
    publisher: &Publisher<T>,
) -> Result<(), String> {
    use iceoryx2::port::update_connections::UpdateConnections;
    publisher.update_connections().map_err(|e| format!("{e:?}"))
}

/// Takes the waiting samples, oldest first, at most `max` of them (a bound: the topic's
/// buffer, so a fast publisher cannot keep the reader looping), handing each to `each`;
/// returns how many it took.
pub fn drain<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    subscriber: &Subscriber<T>,
    max: usize,
    mut each: impl FnMut(T),
) -> usize {
    for taken in 0..max {
        match subscriber.receive() {
            Ok(Some(sample)) => each(*sample),
            _ => return taken,
        }
    }
    max
}

/// Takes every waiting sample and returns the newest (bounded by `max`, see [`drain`]).
pub fn newest<T: ZeroCopySend + std::fmt::Debug + Copy + 'static>(
    subscriber: &Subscriber<T>,
    max: usize,
) -> Option<T> {
    let mut newest = None;
    drain(subscriber, max, |sample| newest = Some(sample));
    newest
}
