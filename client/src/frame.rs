//! Frames and agents borrowed in place from shared memory.

use std::fmt;
use std::ops::Deref;
use std::time::Duration;

use hatn_types::{AgentPrediction, PredictionFrame};

use crate::Freshness;
use crate::client::FrameSample;

/// A frame borrowed in place from shared memory, with its freshness judged at borrow time.
pub struct FrameRef<'a> {
    pub(crate) sample: &'a FrameSample,
    pub(crate) freshness: Freshness,
    pub(crate) age: Option<Duration>,
}

impl FrameRef<'_> {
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

impl Deref for FrameRef<'_> {
    type Target = PredictionFrame;
    fn deref(&self) -> &PredictionFrame {
        self.sample.payload()
    }
}

impl fmt::Debug for FrameRef<'_> {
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
