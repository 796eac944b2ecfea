//! One recording of a running hatnd: a reader thread wakes with `hatn-client` (which judges
//! freshness), takes every snapshot, frame and heartbeat in order from its taps, copies them
//! and hands them on; a writer thread, at lower priority, turns frames into scenes and writes
//! the MCAP file. The reader only copies, so it keeps up with hatnd even while the writer
//! compresses a chunk.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, anyhow};
use hatn_client::{FrameStamps, judge};
use hatn_core::map::Map;
use hatn_types::clock::monotonic_ns;
use hatn_types::{Heartbeat, PerceptionSnapshot, PredictionFrame, service};
use serde::Serialize;

use super::tap::Tap;
use super::wire::Wire;
use super::writer::{Counts, McapRecorder};
use crate::foxglove_scene::{FrameScene, FrameTimings, Judged, map_update, unix_now_ns};
use crate::observe::{connect_waiting, lower_priority};

/// What to record.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub prefix: String,
    pub out: PathBuf,
    /// Drawn once into the scene, when given.
    pub map: Option<Arc<Map>>,
    /// Stop after this long (from when hatnd answered).
    pub duration: Option<Duration>,
}

/// What a recording wrote.
#[derive(Debug, Clone, Serialize)]
pub struct RecordSummary {
    pub path: PathBuf,
    #[serde(flatten)]
    pub counts: Counts,
    /// Frames hatnd published that the reader never saw (gaps in their seq: it fell more than
    /// two frames behind).
    pub frames_missed: u64,
    /// Messages the writer could not take in time (dropped from the file).
    pub dropped: u64,
    pub wall_s: f64,
}

enum Item {
    Snapshot(Box<PerceptionSnapshot>, u64),
    Frame(Box<PredictionFrame>, Judged, u64),
    Heartbeat(Heartbeat, u64),
}

/// A recording in progress.
pub struct Recording {
    stop: Arc<AtomicBool>,
    ready: Receiver<()>,
    reader: JoinHandle<anyhow::Result<(u64, u64)>>,
    writer: JoinHandle<anyhow::Result<Counts>>,
    path: PathBuf,
    started: Instant,
}

/// Messages the writer may lag behind by.
const QUEUE: usize = 256;
/// How long one wait for a frame lasts, so a stop is noticed.
const SLICE: Duration = Duration::from_millis(50);

/// Creates the file (failing at once on a bad path) and starts recording.
pub fn start(opts: RecordOptions) -> anyhow::Result<Recording> {
    let mut info = BTreeMap::from([("prefix".to_owned(), opts.prefix.clone())]);
    if let Some(m) = &opts.map {
        info.insert("map".to_owned(), m.name.clone());
    }
    let recorder = McapRecorder::create(&opts.out, &info)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = sync_channel::<Item>(QUEUE);
    let (ready_tx, ready) = sync_channel::<()>(1);
    let map = opts.map.clone();
    let path = opts.out.clone();
    let writer = std::thread::Builder::new()
        .name("hatn-record-writer".into())
        .spawn(move || write_all(recorder, map.as_deref(), rx))
        .context("starting the recording's writer thread")?;
    let reader_stop = stop.clone();
    let reader = std::thread::Builder::new()
        .name("hatn-record-reader".into())
        .spawn(move || read_all(&opts, &reader_stop, tx, ready_tx))
        .context("starting the recording's reader thread")?;
    Ok(Recording {
        stop,
        ready,
        reader,
        writer,
        path,
        started: Instant::now(),
    })
}

impl Recording {
    /// Waits up to `timeout` for hatnd to answer the reader; `false` if it has not (yet).
    pub fn wait_ready(&self, timeout: Duration) -> bool {
        self.ready.recv_timeout(timeout).is_ok()
    }

    /// Whether the reader has ended by itself (its duration is over, or it failed).
    pub fn ended(&self) -> bool {
        self.reader.is_finished()
    }

    /// Stops reading, writes what was read and finishes the file.
    pub fn finish(self) -> anyhow::Result<RecordSummary> {
        self.stop.store(true, Ordering::Relaxed);
        let read = self
            .reader
            .join()
            .map_err(|_| anyhow!("the recording's reader thread panicked"))?;
        let counts = self
            .writer
            .join()
            .map_err(|_| anyhow!("the recording's writer thread panicked"))??;
        let (frames_missed, dropped) = read?;
        Ok(RecordSummary {
            path: self.path,
            counts,
            frames_missed,
            dropped,
            wall_s: self.started.elapsed().as_secs_f64(),
        })
    }
}

/// The reader: returns (frames missed, messages dropped).
fn read_all(
    opts: &RecordOptions,
    stop: &AtomicBool,
    tx: SyncSender<Item>,
    ready: SyncSender<()>,
) -> anyhow::Result<(u64, u64)> {
    let Some(mut client) = connect_waiting(&opts.prefix, stop, "hatn record")? else {
        return Ok((0, 0));
    };
    // Open before saying so, or the first samples would go unseen.
    let mut snapshots = Tap::<PerceptionSnapshot>::new(&opts.prefix, service::PERCEPTION)?;
    let mut frames = Tap::<PredictionFrame>::new(&opts.prefix, service::PREDICTIONS)?;
    let mut beats = Tap::<Heartbeat>::new(&opts.prefix, service::HEARTBEAT)?;
    let _ = ready.try_send(());
    let began = Instant::now();
    let mut missed = 0u64;
    let mut dropped = 0u64;
    let mut last_frame: Option<(u64, u64)> = None;
    let send = |item: Item, dropped: &mut u64| match tx.try_send(item) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            *dropped += 1;
            true
        }
        Err(TrySendError::Disconnected(_)) => false,
    };
    loop {
        let last_turn =
            stop.load(Ordering::Relaxed) || opts.duration.is_some_and(|d| began.elapsed() >= d);
        // The client wakes on hatnd's frames and keeps the newest heartbeat for judging.
        client
            .wait_next(if last_turn { Duration::ZERO } else { SLICE })
            .context("reading frames from hatnd")?;
        let heartbeat = client.last_heartbeat().copied();
        let now = unix_now_ns();
        let mut open = true;
        // A frame's snapshot is published before it: take snapshots first.
        snapshots.drain(|s| open &= send(Item::Snapshot(s.boxed_copy(), now), &mut dropped))?;
        frames.drain(|f| {
            if let Some((instance, seq)) = last_frame
                && instance == f.instance
                && f.seq > seq + 1
            {
                missed += f.seq - seq - 1;
            }
            last_frame = Some((f.instance, f.seq));
            let (freshness, age) = judge(
                client.config(),
                heartbeat.as_ref(),
                FrameStamps::of(f),
                monotonic_ns(),
            );
            let judged = Judged { freshness, age };
            open &= send(Item::Frame(f.boxed_copy(), judged, now), &mut dropped);
        })?;
        beats.drain(|hb| open &= send(Item::Heartbeat(*hb, now), &mut dropped))?;
        if !open {
            return Err(anyhow!("the recording's writer stopped"));
        }
        if last_turn {
            break;
        }
    }
    Ok((missed, dropped))
}

/// Recent snapshots kept to find the one a frame answers.
const RECENT_SNAPSHOTS: usize = 16;

fn write_all(
    mut rec: McapRecorder,
    map: Option<&Map>,
    rx: Receiver<Item>,
) -> anyhow::Result<Counts> {
    lower_priority();
    // Daemon stamps are CLOCK_MONOTONIC; the file's times are Unix time.
    let mono_to_unix = unix_now_ns() as i128 - monotonic_ns() as i128;
    let to_unix = |mono: u64| u64::try_from(mono as i128 + mono_to_unix).unwrap_or(0);
    if let Some(m) = map {
        let now = unix_now_ns();
        rec.map(&map_update(m, now), now)?;
    }
    let scene = FrameScene::new(map);
    let mut recent: VecDeque<Box<PerceptionSnapshot>> = VecDeque::with_capacity(RECENT_SNAPSHOTS);
    let mut newest: Option<FrameTimings> = None;
    while let Ok(item) = rx.recv() {
        match item {
            Item::Snapshot(s, t) => {
                rec.snapshot(&s, t)?;
                if recent.len() == RECENT_SNAPSHOTS {
                    recent.pop_front();
                }
                recent.push_back(s);
            }
            Item::Frame(f, judged, t) => {
                rec.frame(&f, t, to_unix(f.published_ns))?;
                let source = recent.iter().rev().find(|s| s.seq == f.source_seq);
                rec.scene(&scene.update(&f, source.map(|b| &**b), judged, t), t)?;
                newest = Some(FrameTimings::of(&f));
            }
            Item::Heartbeat(hb, t) => {
                rec.heartbeat(&hb, newest, t, to_unix(hb.stamp_ns))?;
            }
        }
    }
    rec.finish()
}
