//! Read-only subscribers on hatnd's services that hand on every sample in order. `hatn-client`
//! keeps only the newest frame and heartbeat, as a planner wants; a recording wants each one,
//! and the perception snapshots a planner never sees (they give the view its boxes). A tap
//! only subscribes: hatnd and the perception writers are not slowed beyond one more queue to
//! push an offset into.

use std::fmt::Debug;

use anyhow::anyhow;
use hatn_types::ServiceNames;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;

use super::wire::Wire;

type Ipc = ipc::Service;

/// A subscriber on the service `leaf` of a prefix, opened once hatnd has created it.
pub struct Tap<T: Wire + Debug + 'static> {
    prefix: String,
    leaf: &'static str,
    node: Node<Ipc>,
    subscriber: Option<Subscriber<Ipc, T, ()>>,
}

impl<T: Wire + Debug + 'static> Tap<T> {
    /// A tap on `prefix/leaf`, opened at once when the service exists.
    pub fn new(prefix: &str, leaf: &'static str) -> anyhow::Result<Self> {
        let node = NodeBuilder::new()
            // The command decides what its signals do.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| anyhow!("creating an iceoryx2 node: {e:?}"))?;
        let mut tap = Self {
            prefix: prefix.to_owned(),
            leaf,
            node,
            subscriber: None,
        };
        tap.ensure_open()?;
        Ok(tap)
    }

    /// Opens the service when hatnd has created it; `Ok(false)` while it has not.
    fn ensure_open(&mut self) -> anyhow::Result<bool> {
        if self.subscriber.is_some() {
            return Ok(true);
        }
        let full = ServiceNames::new(&self.prefix).full(self.leaf);
        let name = ServiceName::new(&full).map_err(|e| anyhow!("service name '{full}': {e:?}"))?;
        let factory = match self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .open()
        {
            Ok(f) => f,
            Err(PublishSubscribeOpenError::IncompatibleTypes) => {
                return Err(anyhow!(
                    "service '{full}' speaks another wire layout than this hatn (v{})",
                    hatn_types::LAYOUT_VERSION
                ));
            }
            Err(_) => return Ok(false),
        };
        self.node.try_cleanup_dead_nodes();
        match factory.subscriber_builder().create() {
            Ok(s) => {
                self.subscriber = Some(s);
                Ok(true)
            }
            // Slots held by dead nodes are freed above; try again next time.
            Err(e) => {
                tracing::debug!(error = ?e, "creating a {} subscriber failed", self.leaf);
                Ok(false)
            }
        }
    }

    /// Hands every sample received since the last call to `each`, oldest first.
    pub fn drain(&mut self, mut each: impl FnMut(&T)) -> anyhow::Result<usize> {
        if !self.ensure_open()? {
            return Ok(0);
        }
        let mut n = 0;
        let mut broke = false;
        if let Some(sub) = &self.subscriber {
            loop {
                match sub.receive() {
                    Ok(Some(s)) => {
                        each(s.payload());
                        n += 1;
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::debug!(error = ?e, "receiving from {} failed", self.leaf);
                        broke = true;
                        break;
                    }
                }
            }
        }
        if broke {
            self.subscriber = None;
        }
        Ok(n)
    }
}
