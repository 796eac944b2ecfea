//! Perception snapshots loaned in shared memory.

use std::ops::{Deref, DerefMut};
use std::sync::Arc;

use hatn_types::PerceptionSnapshot;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::sample_mut::SampleMut;
use iceoryx2::service::{Service, ipc};

use crate::ClientError;

/// A perception snapshot loaned in shared memory: fill it, then [`SnapshotLoan::send`].
/// Dropping it unsent returns the memory. It borrows nothing from its
/// [`Client`](crate::Client): it may be kept, and sent, after other calls of the client.
pub struct SnapshotLoan<S: Service = ipc::Service> {
    pub(crate) sample: SampleMut<S, PerceptionSnapshot, ()>,
    pub(crate) notifier: Arc<Notifier<S>>,
    /// [`crate::ClientConfig::yield_after_publish`].
    pub(crate) yield_after: bool,
}

impl<S: Service> SnapshotLoan<S> {
    /// Publishes the snapshot; returns how many daemons received it.
    pub fn send(self) -> Result<usize, ClientError> {
        let n = self
            .sample
            .send()
            .map_err(|e| ClientError::ipc("sending a snapshot", e))?;
        // Wake the daemon; a lost wake-up only delays the tick to its next poll.
        let _ = self.notifier.notify();
        if self.yield_after {
            std::thread::yield_now();
        }
        Ok(n)
    }
}

impl<S: Service> Deref for SnapshotLoan<S> {
    type Target = PerceptionSnapshot;
    fn deref(&self) -> &PerceptionSnapshot {
        self.sample.payload()
    }
}

impl<S: Service> DerefMut for SnapshotLoan<S> {
    fn deref_mut(&mut self) -> &mut PerceptionSnapshot {
        self.sample.payload_mut()
    }
}
