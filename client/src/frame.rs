//! Frames and agents borrowed in place from shared memory.

use std::fmt;
use std::ops::Deref;
use std::sync::Arc;
use std::time::Duration;

use hatn_types::{AgentPrediction, PredictionFrame};
use iceoryx2::service::{Service, ipc};

use crate::Freshness;
use crate::client::FrameSample;

/// A frame borrowed in place from shared memory, with its freshness judged at borrow time.
pub struct FrameRef<'a, S: Service = ipc::Service> {
    pub(crate) sample: &'a FrameSample<S>,
    pub(crate) freshness: Freshness,
    pub(crate) age: Option<Duration>,
}

impl<S: Service> FrameRef<'_, S> {
    pub fn freshness(&self) -> Freshness {
        self.freshness
    }

    pub fn is_fresh(&self) -> bool {
        self.freshness == Freshness::Fresh
    }

    /// Time since the daemon published the frame, when the daemon that wrote it still beats.
    pub fn age(&self) -> Option<Duration> {
        self.age
    }

    pub fn frame(&self) -> &PredictionFrame {
        self.sample.payload()
    }
}

impl<S: Service> Deref for FrameRef<'_, S> {
    type Target = PredictionFrame;
    fn deref(&self) -> &PredictionFrame {
        self.sample.payload()
    }
}

impl<S: Service> fmt::Debug for FrameRef<'_, S> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let fr = self.frame();
        f.debug_struct("FrameRef")
            .field("seq", &fr.seq)
            .field("source_seq", &fr.source_seq)
            .field("instance", &fr.instance)
            .field("len", &fr.len)
            .field("freshness", &self.freshness)
            .finish()
    }
}

/// The newest frame as an owned handle that keeps its shared-memory sample (still no copy)
/// through later calls of the client ([`Client::share_held`](crate::Client::share_held)), for
/// callers that cannot hold a borrow (the Python binding), with the freshness judged when it
/// was shared. The daemon lets a client hold two samples: keep no frame older than the
/// client's newest, or receiving fails with
/// [`ClientError::TooManyFrames`](crate::ClientError::TooManyFrames).
pub struct SharedFrame<S: Service = ipc::Service> {
    pub(crate) sample: Arc<SharedSample<S>>,
    pub(crate) freshness: Freshness,
    pub(crate) age: Option<Duration>,
}

impl<S: Service> SharedFrame<S> {
    pub fn freshness(&self) -> Freshness {
        self.freshness
    }

    pub fn is_fresh(&self) -> bool {
        self.freshness == Freshness::Fresh
    }

    pub fn age(&self) -> Option<Duration> {
        self.age
    }

    pub fn frame(&self) -> &PredictionFrame {
        self.sample.payload()
    }
}

impl<S: Service> Deref for SharedFrame<S> {
    type Target = PredictionFrame;
    fn deref(&self) -> &PredictionFrame {
        self.sample.payload()
    }
}

/// A received sample shared by [`SharedFrame`]s: nothing but its payload is reachable
/// through it.
pub(crate) struct SharedSample<S: Service>(pub(crate) FrameSample<S>);

impl<S: Service> SharedSample<S> {
    pub(crate) fn payload(&self) -> &PredictionFrame {
        self.0.payload()
    }
}

// SAFETY: iceoryx2 declares a sample `Send` (for `ipc_threadsafe`) but not `Sync`, for its raw
// chunk pointers. Through a shared `SharedSample` only the payload is read, and a published
// payload is never written again (hatnd loans a new chunk for every frame), so reads from
// several threads at once are sound; the sample is dropped once, by the last `Arc`.
unsafe impl<S: Service> Sync for SharedSample<S> where FrameSample<S>: Send {}

/// One agent's prediction borrowed in place from the newest frame.
#[derive(Debug)]
pub struct AgentRef<'a> {
    pub prediction: &'a AgentPrediction,
    pub freshness: Freshness,
}

impl AgentRef<'_> {
    pub fn is_fresh(&self) -> bool {
        self.freshness == Freshness::Fresh
    }
}

impl Deref for AgentRef<'_> {
    type Target = AgentPrediction;
    fn deref(&self) -> &AgentPrediction {
        self.prediction
    }
}
