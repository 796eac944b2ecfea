//! Reading a recording back: its perception snapshots in order, each with the frame that
//! answered it when the recording holds one.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, bail};
use hatn_types::{AgentPrediction, LAYOUT_VERSION, PerceptionSnapshot, PredictionFrame};

use super::wire::{Wire, layout_of, unversioned};

/// A recorded frame, its agents only (a whole frame is mostly empty slots).
#[derive(Debug, Clone)]
pub struct RecordedFrame {
    pub seq: u64,
    pub source_seq: u64,
    pub agents: Vec<AgentPrediction>,
}

impl RecordedFrame {
    pub fn of(f: &PredictionFrame) -> Self {
        Self {
            seq: f.seq,
            source_seq: f.source_seq,
            agents: f.agents().to_vec(),
        }
    }
}

/// What a recording holds, in the order it was recorded.
#[derive(Debug, Default)]
pub struct Recorded {
    pub snapshots: Vec<Box<PerceptionSnapshot>>,
    /// `answers[i]`: the recorded frame answering `snapshots[i]`, if any.
    pub answers: Vec<Option<RecordedFrame>>,
    pub frames: usize,
    pub heartbeats: usize,
}

/// Reads the wire channels of the MCAP file at `path`.
pub fn read(path: &Path) -> anyhow::Result<Recorded> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let what = || format!("{} is not a readable MCAP file", path.display());
    let stream = mcap::MessageStream::new(&bytes).with_context(what)?;
    let snap_topic = PerceptionSnapshot::wire_name();
    let frame_topic = PredictionFrame::wire_name();
    let mut out = Recorded::default();
    // The snapshot each seq last named, until a frame answers it.
    let mut pending: HashMap<u64, usize> = HashMap::new();
    for msg in stream {
        let msg = msg.with_context(what)?;
        let topic = msg.channel.topic.as_str();
        let wire = [snap_topic, frame_topic]
            .iter()
            .any(|t| unversioned(t) == unversioned(topic));
        if wire && topic != snap_topic && topic != frame_topic {
            bail!(
                "{} was recorded in wire layout v{} ({topic}); this hatn speaks v{LAYOUT_VERSION}",
                path.display(),
                layout_of(topic).map_or("?".to_owned(), |v| v.to_string()),
            );
        }
        if topic == snap_topic {
            let s = PerceptionSnapshot::from_bytes(&msg.data)
                .with_context(|| format!("in {}", path.display()))?;
            pending.insert(s.seq, out.snapshots.len());
            out.snapshots.push(s);
            out.answers.push(None);
        } else if topic == frame_topic {
            let f = PredictionFrame::from_bytes(&msg.data)
                .with_context(|| format!("in {}", path.display()))?;
            out.frames += 1;
            if let Some(i) = pending.remove(&f.source_seq) {
                out.answers[i] = Some(RecordedFrame::of(&f));
            }
        } else if unversioned(topic) == "hatn.Heartbeat" {
            out.heartbeats += 1;
        }
    }
    if out.snapshots.is_empty() {
        bail!(
            "{} holds no perception snapshots ({snap_topic})",
            path.display()
        );
    }
    Ok(out)
}
