//! Perception snapshots loaned in shared memory.

use std::ops::{Deref, DerefMut};

use hatn_types::PerceptionSnapshot;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::sample_mut::SampleMut;

use crate::{ClientError, Ipc};

/// A perception snapshot loaned in shared memory: fill it, then [`SnapshotLoan::send`].
/// Dropping it unsent returns the memory.
pub struct SnapshotLoan<'a> {
    pub(crate) sample: SampleMut<Ipc, PerceptionSnapshot, ()>,
    pub(crate) notifier: &'a Notifier<Ipc>,
    /// [`crate::ClientConfig::yield_after_publish`].
    pub(crate) yield_after: bool,
}

impl SnapshotLoan<'_> {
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

impl Deref for SnapshotLoan<'_> {
    type Target = PerceptionSnapshot;
    fn deref(&self) -> &PerceptionSnapshot {
        self.sample.payload()
    }
}

impl DerefMut for SnapshotLoan<'_> {
    fn deref_mut(&mut self) -> &mut PerceptionSnapshot {
        self.sample.payload_mut()
    }
}
