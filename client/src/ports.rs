//! The services of one deployment and the client's ports on them.

use std::time::{Duration, Instant};

use hatn_types::{
    Heartbeat, LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame, ServiceNames, service,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

use crate::client::WAIT_SLICE;
use crate::{ClientConfig, ClientError, Ipc};
use iceoryx2::service::Service;
use std::sync::Arc;

/// The ports of one connection; rebuilt when one of them breaks.
pub(crate) struct Ports<S: Service> {
    pub predictions: Subscriber<S, PredictionFrame, ()>,
    pub frame_events: Listener<S>,
    pub heartbeat: Subscriber<S, Heartbeat, ()>,
    pub perception: Option<PerceptionPorts<S>>,
}

pub(crate) struct PerceptionPorts<S: Service> {
    pub publisher: Publisher<S, PerceptionSnapshot, ()>,
    /// Shared with the loans, so a loan borrows nothing from the client (the Python binding
    /// keeps loans as objects of their own).
    pub notifier: Arc<Notifier<S>>,
}

pub(crate) fn check_prefix(prefix: &str) -> Result<(), ClientError> {
    let ok = !prefix.is_empty()
        && prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '/' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ClientError::InvalidPrefix(prefix.to_owned()))
    }
}

fn service_name(prefix: &str, leaf: &str) -> Result<ServiceName, ClientError> {
    let full = ServiceNames::new(prefix).full(leaf);
    ServiceName::new(&full).map_err(|_| ClientError::InvalidPrefix(prefix.to_owned()))
}

/// What opening one service (or all of a connection's) gave.
pub(crate) enum Opened<T> {
    Yes(T),
    /// The daemon has not created it (yet).
    NotYet,
    /// It exists but cannot be opened: half-created or corrupted (normal for a moment while a
    /// daemon creates it; lasting when a process died doing so).
    Broken {
        service: String,
        state: &'static str,
    },
}

impl<T> Opened<T> {
    /// The same outcome for another type, when it is not `Yes`.
    fn not_open<U>(self) -> Opened<U> {
        match self {
            Opened::Yes(_) | Opened::NotYet => Opened::NotYet,
            Opened::Broken { service, state } => Opened::Broken { service, state },
        }
    }

    /// The error a caller that waited `waited` for it reports.
    pub(crate) fn error(&self, prefix: &str, waited: Duration) -> ClientError {
        match self {
            Opened::Broken { service, state } => ClientError::BrokenService {
                prefix: prefix.to_owned(),
                service: service.clone(),
                state,
            },
            Opened::Yes(_) | Opened::NotYet => ClientError::Timeout {
                prefix: prefix.to_owned(),
                waited,
            },
        }
    }
}

fn open_pubsub<S: Service, T: ZeroCopySend + std::fmt::Debug + 'static>(
    node: &Node<S>,
    prefix: &str,
    leaf: &str,
) -> Result<
    Opened<iceoryx2::service::port_factory::publish_subscribe::PortFactory<S, T, ()>>,
    ClientError,
> {
    let name = service_name(prefix, leaf)?;
    match node.service_builder(&name).publish_subscribe::<T>().open() {
        Ok(f) => Ok(Opened::Yes(f)),
        Err(PublishSubscribeOpenError::IncompatibleTypes) => Err(ClientError::IncompatibleLayout {
            prefix: prefix.to_owned(),
            service: ServiceNames::new(prefix).full(leaf),
            ours: LAYOUT_VERSION,
        }),
        Err(
            PublishSubscribeOpenError::DoesNotExist
            | PublishSubscribeOpenError::IsMarkedForDestruction,
        ) => Ok(Opened::NotYet),
        Err(PublishSubscribeOpenError::HangsInCreation) => Ok(Opened::Broken {
            service: ServiceNames::new(prefix).full(leaf),
            state: "half-created",
        }),
        Err(
            PublishSubscribeOpenError::ServiceInCorruptedState
            | PublishSubscribeOpenError::InternalFailure,
        ) => Ok(Opened::Broken {
            service: ServiceNames::new(prefix).full(leaf),
            state: "corrupted",
        }),
        Err(e) => Err(ClientError::ipc(format!("opening '{prefix}/{leaf}'"), e)),
    }
}

pub(crate) fn open_ports<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<Opened<Ports<S>>, ClientError> {
    let hb = match open_pubsub::<S, Heartbeat>(node, prefix, service::HEARTBEAT)? {
        Opened::Yes(f) => f,
        other => return Ok(other.not_open()),
    };
    let pred = match open_pubsub::<S, PredictionFrame>(node, prefix, service::PREDICTIONS)? {
        Opened::Yes(f) => f,
        other => return Ok(other.not_open()),
    };
    let events = match node
        .service_builder(&service_name(prefix, service::PREDICTIONS)?)
        .event()
        .open()
    {
        Ok(e) => e,
        Err(_) => return Ok(Opened::NotYet),
    };
    let heartbeat = hb
        .subscriber_builder()
        .create()
        .map_err(|e| ClientError::ipc("creating the heartbeat subscriber", e))?;
    let predictions = pred
        .subscriber_builder()
        .create()
        .map_err(|e| ClientError::ipc("creating the predictions subscriber", e))?;
    let frame_events = events
        .listener_builder()
        .create()
        .map_err(|e| ClientError::ipc("creating the frame listener", e))?;
    Ok(Opened::Yes(Ports {
        predictions,
        frame_events,
        heartbeat,
        perception: None,
    }))
}

pub(crate) fn open_perception<S: Service>(
    node: &Node<S>,
    prefix: &str,
) -> Result<PerceptionPorts<S>, ClientError> {
    let f = match open_pubsub::<S, PerceptionSnapshot>(node, prefix, service::PERCEPTION)? {
        Opened::Yes(f) => f,
        other => return Err(other.error(prefix, Duration::ZERO)),
    };
    let publisher = f
        .publisher_builder()
        .create()
        .map_err(|e| ClientError::ipc("creating the perception publisher", e))?;
    let notifier = node
        .service_builder(&service_name(prefix, service::PERCEPTION)?)
        .event()
        .open()
        .map_err(|e| ClientError::ipc("opening the perception event", e))?
        .notifier_builder()
        .create()
        .map_err(|e| ClientError::ipc("creating the perception notifier", e))?;
    Ok(PerceptionPorts {
        publisher,
        notifier: Arc::new(notifier),
    })
}

/// Opens `prefix/predictions` as payload type `T`, as a client built against `T` would.
/// Exists so tests can prove that a client of another layout (same shape, another type name)
/// is refused with [`ClientError::IncompatibleLayout`].
#[doc(hidden)]
pub fn probe_predictions_as<T: ZeroCopySend + std::fmt::Debug + 'static>(
    config: &ClientConfig,
) -> Result<(), ClientError> {
    check_prefix(&config.prefix)?;
    hatn_types::access::check()?;
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| ClientError::ipc("creating a node", e))?;
    let start = Instant::now();
    loop {
        match open_pubsub::<Ipc, T>(&node, &config.prefix, service::PREDICTIONS)? {
            Opened::Yes(_) => return Ok(()),
            other if start.elapsed() >= config.timeout => {
                return Err(other.error(&config.prefix, config.timeout));
            }
            _ => std::thread::sleep(WAIT_SLICE),
        }
    }
}
