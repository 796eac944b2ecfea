//! The daemon's iceoryx2 services and ports, and their quality-of-service sizes.

use std::time::{Duration, Instant};

use hatn_types::{Heartbeat, PerceptionSnapshot, PredictionFrame, ServiceNames, service};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

pub type Ipc = ipc::Service;

/// Clients (planners, tools) one deployment serves at once.
pub const MAX_CLIENTS: usize = 32;
/// Perception writers at once (the perception stack, replay tools).
pub const MAX_PERCEPTION_WRITERS: usize = 8;
/// iceoryx2 nodes (processes) per service, counting dead ones not yet cleaned up; not the
/// semantic graph's nodes (`hatn_scene::scene::MAX_NODES`).
const MAX_IPC_NODES: usize = 4 * MAX_CLIENTS;

pub struct Ports {
    pub perception: Subscriber<Ipc, PerceptionSnapshot, ()>,
    pub perception_events: Listener<Ipc>,
    pub predictions: Publisher<Ipc, PredictionFrame, ()>,
    pub frame_events: Notifier<Ipc>,
    pub heartbeat: Publisher<Ipc, Heartbeat, ()>,
}

/// The iceoryx2 name of the service `leaf` under `prefix`.
pub fn name(prefix: &str, leaf: &str) -> anyhow::Result<ServiceName> {
    let full = ServiceNames::new(prefix).full(leaf);
    ServiceName::new(&full)
        .map_err(|e| anyhow::anyhow!("invalid service name '{full}': {}", words(&e)))
}

pub use hatn_types::words;

/// Why a service cannot be opened or created, in one line that says what to do.
fn explain(prefix: &str, leaf: &str, e: PublishSubscribeOpenOrCreateError) -> anyhow::Error {
    use PublishSubscribeOpenError as Open;
    use PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError as OpenFailed;
    let line = match e {
        OpenFailed(Open::IncompatibleTypes) => format!(
            "service '{prefix}/{leaf}' is held by a client or daemon of another wire layout \
             (this hatnd speaks layout v{}); stop it or use another --prefix",
            hatn_types::LAYOUT_VERSION
        ),
        OpenFailed(Open::HangsInCreation | Open::ServiceInCorruptedState) => format!(
            "service '{prefix}/{leaf}' is half-created or corrupted (a process died while \
             creating it): remove its files under iceoryx2's root (/tmp/iceoryx2 by default) \
             or use another --prefix"
        ),
        OpenFailed(Open::InsufficientPermissions)
        | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
            PublishSubscribeCreateError::InsufficientPermissions,
        ) => format!(
            "no permission to open or create service '{prefix}/{leaf}': it belongs to another \
             user (iceoryx2 makes its files readable by their owner only); run hatnd as that \
             user or use another --prefix"
        ),
        OpenFailed(Open::VersionMismatch) => format!(
            "service '{prefix}/{leaf}' was created by another iceoryx2 version: stop its users \
             or use another --prefix"
        ),
        OpenFailed(
            Open::IncompatibleAttributes
            | Open::IncompatibleOverflowBehavior
            | Open::DoesNotSupportRequestedMinBufferSize
            | Open::DoesNotSupportRequestedMinHistorySize
            | Open::DoesNotSupportRequestedMinSubscriberBorrowedSamples
            | Open::DoesNotSupportRequestedAmountOfPublishers
            | Open::DoesNotSupportRequestedAmountOfSubscribers
            | Open::DoesNotSupportRequestedAmountOfNodes,
        ) => format!(
            "service '{prefix}/{leaf}' exists with other limits than this hatnd's (created by \
             another version of hatnd or a client: {}); stop its users or use another --prefix",
            words(&e)
        ),
        e => format!(
            "cannot open or create service '{prefix}/{leaf}': {}",
            words(&e)
        ),
    };
    crate::unavailable(line)
}

/// Retries a port creation once after cleaning dead nodes: a crashed process's ports count
/// against the service's limits until removed (`ExceedsMaxSupported*`).
fn with_cleanup<T, E: std::fmt::Debug>(
    node: &Node<Ipc>,
    what: &str,
    mut create: impl FnMut() -> Result<T, E>,
) -> anyhow::Result<T> {
    let mut last = None;
    for attempt in 0..5 {
        match create() {
            Ok(p) => return Ok(p),
            Err(e) => {
                tracing::debug!(attempt, error = ?e, "{what} failed; cleaning dead nodes");
                last = Some(e);
                node.try_cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
    Err(crate::unavailable(format!(
        "cannot create {what}: {}",
        last.as_ref()
            .map_or_else(|| "no attempt".to_owned(), |e| words(e))
    )))
}

/// Runs `open_or_create` until it succeeds, for up to [`RACE_WINDOW`]: two processes opening
/// the same service at the same moment see it half-created (`SystemInFlux`, in creation,
/// already exists) for a short while. `fatal` errors are returned at once. (One attempt on a
/// service left half-created by a dead process takes iceoryx2 about a second by itself.)
fn racing<T, E: std::fmt::Debug>(
    mut open_or_create: impl FnMut() -> Result<T, E>,
    fatal: impl Fn(&E) -> bool,
) -> Result<T, E> {
    let start = Instant::now();
    let mut attempt = 0;
    loop {
        match open_or_create() {
            Ok(v) => return Ok(v),
            Err(e) if fatal(&e) || start.elapsed() >= RACE_WINDOW => return Err(e),
            Err(e) => {
                tracing::debug!(attempt, error = ?e, "service in flux; retrying");
                attempt += 1;
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// How long a service may look half-created before it is taken to be broken.
const RACE_WINDOW: Duration = Duration::from_secs(2);

/// How a publish-subscribe service is sized. Every one keeps the newest samples when a
/// subscriber falls behind (safe overflow) and lets a subscriber hold two at once.
struct PubSubSize {
    publishers: usize,
    subscribers: usize,
    /// Samples a late subscriber receives on connecting.
    history: usize,
    buffer: usize,
}

fn pubsub<T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<Ipc>,
    prefix: &str,
    leaf: &str,
    size: PubSubSize,
) -> anyhow::Result<PubSubFactory<Ipc, T, ()>> {
    let n = name(prefix, leaf)?;
    racing(
        || {
            node.service_builder(&n)
                .publish_subscribe::<T>()
                .max_nodes(MAX_IPC_NODES)
                .max_publishers(size.publishers)
                .max_subscribers(size.subscribers)
                .history_size(size.history)
                .subscriber_max_buffer_size(size.buffer)
                .subscriber_max_borrowed_samples(2)
                .enable_safe_overflow(true)
                .open_or_create()
        },
        |e| {
            matches!(
                e,
                PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                    PublishSubscribeOpenError::IncompatibleTypes
                )
            )
        },
    )
    .map_err(|e| explain(prefix, leaf, e))
}

fn event(
    node: &Node<Ipc>,
    prefix: &str,
    leaf: &str,
    notifiers: usize,
    listeners: usize,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>> {
    let n = name(prefix, leaf)?;
    racing(
        || {
            node.service_builder(&n)
                .event()
                .max_nodes(MAX_IPC_NODES)
                .max_notifiers(notifiers)
                .max_listeners(listeners)
                .open_or_create()
        },
        |_| false,
    )
    .map_err(|e| {
        crate::unavailable(format!(
            "cannot open or create event service '{prefix}/{leaf}': {}",
            words(&e)
        ))
    })
}

/// Creates (or, when clients kept them alive across a restart, opens) the services and the
/// daemon's ports. The heartbeat service admits one publisher, and the daemon creates it before
/// anything else: it is the lock that makes one hatnd serve a prefix. A second hatnd, even one
/// started at the same moment, finds the slot taken by a live node and is refused.
pub fn open(node: &Node<Ipc>, prefix: &str) -> anyhow::Result<Ports> {
    let heartbeat = pubsub::<Heartbeat>(
        node,
        prefix,
        service::HEARTBEAT,
        PubSubSize {
            publishers: 1,
            subscribers: MAX_CLIENTS,
            history: 1,
            buffer: 2,
        },
    )?;
    let heartbeat_publisher = lock_heartbeat(node, prefix, &heartbeat)?;
    let perception = pubsub::<PerceptionSnapshot>(
        node,
        prefix,
        service::PERCEPTION,
        PubSubSize {
            publishers: MAX_PERCEPTION_WRITERS,
            subscribers: 4,
            history: 0,
            buffer: 8,
        },
    )?;
    let predictions = pubsub::<PredictionFrame>(
        node,
        prefix,
        service::PREDICTIONS,
        PubSubSize {
            publishers: 2,
            subscribers: MAX_CLIENTS,
            history: 1,
            buffer: 2,
        },
    )?;
    let perception_ev = event(node, prefix, service::PERCEPTION, MAX_PERCEPTION_WRITERS, 4)?;
    let frame_ev = event(node, prefix, service::PREDICTIONS, 2, MAX_CLIENTS)?;

    let ports = Ports {
        perception: with_cleanup(node, "the perception subscriber", || {
            perception.subscriber_builder().create()
        })?,
        perception_events: with_cleanup(node, "the perception listener", || {
            perception_ev.listener_builder().create()
        })?,
        predictions: with_cleanup(node, "the predictions publisher", || {
            predictions
                .publisher_builder()
                .max_loaned_samples(2)
                .create()
        })?,
        frame_events: with_cleanup(node, "the frame notifier", || {
            frame_ev.notifier_builder().create()
        })?,
        heartbeat: heartbeat_publisher,
    };
    Ok(ports)
}

/// Takes the heartbeat service's one publisher slot. A slot held by a dead node (a killed
/// hatnd) is freed by the dead-node cleanup and retried; one held by a live node is another
/// hatnd serving this prefix.
fn lock_heartbeat(
    node: &Node<Ipc>,
    prefix: &str,
    heartbeat: &PubSubFactory<Ipc, Heartbeat, ()>,
) -> anyhow::Result<Publisher<Ipc, Heartbeat, ()>> {
    for _ in 0..5 {
        match heartbeat.publisher_builder().create() {
            Ok(p) => return Ok(p),
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                node.try_cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => {
                return Err(crate::unavailable(format!(
                    "cannot create the heartbeat publisher of '{prefix}': {}",
                    words(&e)
                )));
            }
        }
    }
    Err(crate::unavailable(format!(
        "another hatnd is already serving prefix '{prefix}' (stop it or use another --prefix)"
    )))
}
