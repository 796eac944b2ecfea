//! hatn-engine: one tick: snapshot -> validation -> histories -> prediction -> frame,
//! independent of IPC (the `hatnd` crate serves it). Above `hatn-learned`; knows nothing of the
//! baselines, evaluation or the CSV reader.
//!
//! [`Engine::tick`] reads a [`PerceptionSnapshot`] and writes a [`PredictionFrame`] in place
//! (the service hands it the loaned shared-memory frame). Everything the hot path touches is
//! preallocated in [`Engine::new`], so after warm-up a tick allocates nothing. Prediction is a
//! [`Predictor`]: [`ConstantVelocity`] without a map (status `KINEMATIC_FALLBACK`), [`PathCv`]
//! with one (online route inference, one constant-speed mode per plausible path, status
//! `ROUTE_INFERRED`); SGN/EDN/MEKF plug in behind the same trait, using [`TickView::map`].

mod clock;
mod learned_predictor;
mod path_cv;
mod predictor;
mod tracks;
mod validate;
mod worker;

use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use glam::DVec2;
use hatn_types::{
    AgentPrediction, LAYOUT_VERSION, MAX_AGENTS, PerceptionSnapshot, PredictionFrame, frame_flags,
    status,
};

use crate::map::Map;
use clock::{ClockVerdict, PerceptionClock};
pub use hatn_geometry::{Trajectory, frenet, map, ring};
pub use hatn_learned as learned;
pub use hatn_scene::{data, kinematics, scene};
pub use learned_predictor::{HatnPredictor, PrepareWork, SlotScratch};
pub use path_cv::PathCv;
pub use predictor::{ConstantVelocity, CvVelocity, Predictor, TickAgent, TickView};
pub use tracks::{AgentTable, HISTORY_CAP, History, HistoryPoint, TrackedAgent};
pub use validate::{
    Limits, SnapshotRejection, check_agent, check_header, is_plausible_motion, mark_duplicates,
};
use worker::Worker;

/// Engine settings (the `[engine]` table of `hatnd.toml`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineConfig {
    /// Track slots (at least `MAX_AGENTS`).
    pub max_tracks: usize,
    /// A track unseen for this long is forgotten, seconds.
    pub forget_after_s: f64,
    /// Compute threads, 1 or 2 (the caller's thread counts as one).
    pub threads: usize,
    /// Below this many agents a tick stays on one thread (waking the second costs more).
    pub parallel_min_agents: usize,
    /// A snapshot stamped more than this after the last accepted one is not believed at once
    /// (the engine's `clock` module explains how it is followed), seconds.
    pub max_forward_jump_s: f64,
    /// After this many snapshots in a row that continue another clock than the current one
    /// (stamps going backwards, or jumping past `max_forward_jump_s`), the perception clock is
    /// taken to have been reset: histories are cleared and the new clock is followed.
    pub clock_reset_after: u32,
    pub limits: Limits,
}

impl Default for EngineConfig {
    fn default() -> Self {
        Self {
            max_tracks: 2 * MAX_AGENTS,
            forget_after_s: 2.0,
            threads: 2,
            parallel_min_agents: 32,
            max_forward_jump_s: 5.0,
            clock_reset_after: 3,
            limits: Limits::default(),
        }
    }
}

/// Running totals, reported in heartbeats.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EngineStats {
    pub ticks: u64,
    pub rejected_snapshots: u64,
    pub rejected_agents: u64,
    pub clock_resets: u64,
    /// Snapshots repeating the last accepted stamp, skipped.
    pub duplicate_snapshots: u64,
    /// Snapshots taken into the histories without a tick ([`Engine::observe`]).
    pub observed_only: u64,
    /// Tracks restarted because their motion was impossible.
    pub track_restarts: u64,
}

/// What one accepted tick did, with per-stage timings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TickReport {
    pub agents: u32,
    pub rejected: u32,
    pub predicted: u32,
    pub tracked: u32,
    pub forgotten: u32,
    pub truncated: bool,
    pub validate_ns: u64,
    pub history_ns: u64,
    /// The whole prediction stage: the predictor's `prepare`, then every agent's `predict`.
    pub predict_ns: u64,
    /// The predictor's tick-level part of `predict_ns` (`prepare`, its parts on both
    /// threads, `finish_prepare`).
    pub prepare_ns: u64,
}

/// A raw pointer that may cross to the worker thread; users guarantee disjoint access.
struct SharedMut<T>(*mut T);
impl<T> Clone for SharedMut<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for SharedMut<T> {}
// SAFETY: used only to hand disjoint elements to two threads (see `Engine::predict_range`).
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

pub struct Engine<P: Predictor = ConstantVelocity> {
    config: EngineConfig,
    predictor: P,
    map: Option<Arc<Map>>,
    tracks: AgentTable,
    /// One predictor state per track slot.
    states: Vec<P::TrackState>,
    /// This tick's valid agents (capacity `MAX_AGENTS`, never grows).
    tick_agents: Vec<TickAgent>,
    flags: [u32; MAX_AGENTS],
    clock: PerceptionClock,
    stats: EngineStats,
    worker: Option<Worker>,
}

impl<P: Predictor> Engine<P> {
    /// Preallocates everything. Fails only if the second thread cannot be started.
    pub fn new(config: EngineConfig, predictor: P, map: Option<Arc<Map>>) -> std::io::Result<Self> {
        let max_tracks = config.max_tracks.max(MAX_AGENTS);
        let worker = if config.threads >= 2 {
            Some(Worker::spawn()?)
        } else {
            None
        };
        Ok(Self {
            config: EngineConfig {
                max_tracks,
                ..config
            },
            predictor,
            map,
            tracks: AgentTable::new(max_tracks),
            states: (0..max_tracks).map(|_| P::TrackState::default()).collect(),
            tick_agents: Vec::with_capacity(MAX_AGENTS),
            flags: [0; MAX_AGENTS],
            clock: PerceptionClock::new(
                (config.max_forward_jump_s.max(0.0) * 1e9) as u64,
                config.clock_reset_after,
            ),
            stats: EngineStats::default(),
            worker,
        })
    }

    pub fn config(&self) -> &EngineConfig {
        &self.config
    }

    pub fn stats(&self) -> EngineStats {
        self.stats
    }

    pub fn predictor(&self) -> &P {
        &self.predictor
    }

    pub fn map(&self) -> Option<&Arc<Map>> {
        self.map.as_ref()
    }

    pub fn tracks(&self) -> &AgentTable {
        &self.tracks
    }

    /// The predictor's state of every track slot.
    pub fn track_states(&self) -> &[P::TrackState] {
        &self.states
    }

    /// Runs one tick: reads `snap`, writes `out` (every field but `instance`, `published_ns`,
    /// `compute_ns` and `input_wait_ns`, which belong to the service). A rejected snapshot
    /// leaves `out` untouched and is counted.
    pub fn tick(
        &mut self,
        snap: &PerceptionSnapshot,
        out: &mut PredictionFrame,
    ) -> Result<TickReport, SnapshotRejection> {
        self.tick_announcing(snap, out, &|| {})
    }

    /// [`Engine::tick`], calling `nearly_done` once, on this thread, when at most one vehicle
    /// per thread is left to predict (before the last vehicle this thread predicts, or when
    /// it finds none left), so the service can tell readers that the frame is near. Not called
    /// for a rejected snapshot.
    pub fn tick_announcing(
        &mut self,
        snap: &PerceptionSnapshot,
        out: &mut PredictionFrame,
        nearly_done: &dyn Fn(),
    ) -> Result<TickReport, SnapshotRejection> {
        let t0 = Instant::now();
        self.admit(snap)?;
        let now = snap.stamp_ns;
        let agents = snap.agents();
        let n = agents.len();
        let truncated = validate::is_truncated(snap);
        self.validate_agents(agents);

        out.layout_version = LAYOUT_VERSION;
        out.len = n as u32;
        out.seq = self.stats.ticks + 1;
        out.source_seq = snap.seq;
        out.stamp_ns = now;
        out.compute_ns = 0;
        out.input_wait_ns = 0;
        out.flags = if truncated { frame_flags::TRUNCATED } else { 0 };
        let t1 = Instant::now();

        let (rejected, forgotten) = self.update_histories(agents, now);
        for (i, a) in agents.iter().enumerate() {
            out.agents[i] = AgentPrediction {
                track_id: a.track_id,
                status: self.flags[i],
                source_stamp_ns: now,
                goal_distance_m: f32::NAN,
                ..AgentPrediction::default()
            };
        }
        let extra = (snap.len as usize).saturating_sub(n) as u32;
        out.rejected_agents = rejected + extra;
        let t2 = Instant::now();

        // Prediction.
        let view = TickView {
            stamp_ns: now,
            map: self.map.as_deref(),
            tracks: self.tracks.slots(),
            agents: &self.tick_agents,
        };
        self.predictor.prepare(&view);
        let m = self.tick_agents.len();
        let split = m
            >= self
                .config
                .parallel_min_agents
                .max(self.predictor.parallel_min_agents())
                .max(2);
        match &self.worker {
            Some(w) if split => {
                let predictor = &self.predictor;
                w.run_pair(&|| predictor.prepare_part(&view, 0, 2), &|| {
                    predictor.prepare_part(&view, 1, 2)
                });
            }
            _ => self.predictor.prepare_part(&view, 0, 1),
        }
        self.predictor.finish_prepare(&view);
        let t_prepared = Instant::now();
        let states = SharedMut(self.states.as_mut_ptr());
        let outs = SharedMut(out.agents.as_mut_ptr());
        let predictor = &self.predictor;
        match &self.worker {
            Some(w) if split => {
                // Both threads take the next agent not yet taken: vehicles cost from
                // microseconds (fallbacks) to milliseconds (the model with many modes), so
                // halves fixed in advance leave one thread idle while the other works.
                let next = AtomicUsize::new(0);
                let take = |announce: &dyn Fn()| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        // Taken in order: once this thread holds one of the last two, the
                        // other holds at most the other one.
                        if i + 2 >= m {
                            announce();
                        }
                        if i >= m {
                            break;
                        }
                        predict_range(predictor, &view, i..i + 1, states, outs);
                    }
                };
                let announced = Cell::new(false);
                let announce_once = || {
                    if !announced.replace(true) {
                        nearly_done();
                    }
                };
                w.run_pair(&|| take(&announce_once), &|| take(&|| {}));
            }
            _ => {
                predict_range(predictor, &view, 0..m.saturating_sub(1), states, outs);
                nearly_done();
                predict_range(predictor, &view, m.saturating_sub(1)..m, states, outs);
            }
        }
        self.predictor.finish_tick(&mut self.states);
        let t3 = Instant::now();

        self.stats.ticks += 1;
        self.stats.rejected_agents += out.rejected_agents as u64;
        Ok(TickReport {
            agents: n as u32,
            rejected: out.rejected_agents,
            predicted: m as u32,
            tracked: self.tracks.active() as u32,
            forgotten,
            truncated,
            validate_ns: (t1 - t0).as_nanos() as u64,
            history_ns: (t2 - t1).as_nanos() as u64,
            predict_ns: (t3 - t2).as_nanos() as u64,
            prepare_ns: (t_prepared - t2).as_nanos() as u64,
        })
    }

    /// Takes `snap` into the histories without predicting (a snapshot of a backlog the
    /// service does not answer, so the histories still see every step). Validated, judged and
    /// counted like [`Engine::tick`], except that it is not a tick.
    pub fn observe(&mut self, snap: &PerceptionSnapshot) -> Result<(), SnapshotRejection> {
        self.admit(snap)?;
        self.validate_agents(snap.agents());
        let (rejected, _) = self.update_histories(snap.agents(), snap.stamp_ns);
        let extra = (snap.len as usize).saturating_sub(snap.agents().len()) as u64;
        self.stats.rejected_agents += rejected as u64 + extra;
        self.stats.observed_only += 1;
        Ok(())
    }

    /// Header and clock checks: whether the snapshot is taken at all.
    fn admit(&mut self, snap: &PerceptionSnapshot) -> Result<(), SnapshotRejection> {
        if let Err(e) = check_header(snap) {
            self.stats.rejected_snapshots += 1;
            return Err(e);
        }
        match self.clock.judge(snap.stamp_ns) {
            ClockVerdict::Next => Ok(()),
            ClockVerdict::NewClock => {
                // The perception clock restarted: the old histories are on another time base.
                self.tracks.clear();
                self.stats.clock_resets += 1;
                Ok(())
            }
            ClockVerdict::Duplicate => {
                self.stats.duplicate_snapshots += 1;
                Err(SnapshotRejection::Duplicate {
                    stamp_ns: snap.stamp_ns,
                })
            }
            ClockVerdict::Reject(e) => {
                self.stats.rejected_snapshots += 1;
                Err(e)
            }
        }
    }

    /// Per-agent checks into `self.flags`.
    fn validate_agents(&mut self, agents: &[hatn_types::AgentState]) {
        let flags = &mut self.flags[..agents.len()];
        for (f, a) in flags.iter_mut().zip(agents) {
            *f = check_agent(a, &self.config.limits);
        }
        mark_duplicates(agents, flags);
    }

    /// Appends every valid agent to its track's history (restarting tracks whose motion is
    /// impossible, and forgetting those unseen too long), and lists them in `tick_agents`.
    /// Adds [`status::TRACK_RESTARTED`] to `self.flags` where a track restarted. Returns the
    /// agents rejected and the tracks forgotten.
    fn update_histories(&mut self, agents: &[hatn_types::AgentState], now: u64) -> (u32, u32) {
        let forget_ns = (self.config.forget_after_s.max(0.0) * 1e9) as u64;
        let limits = self.config.limits;
        self.tick_agents.clear();
        let mut rejected = 0u32;
        for (i, a) in agents.iter().enumerate() {
            if self.flags[i] & status::REJECTED_ANY != 0 {
                rejected += 1;
                continue;
            }
            let pos = DVec2::new(a.x as f64, a.y as f64);
            let (slot, is_new) = self.tracks.slot_for(a.track_id, now);
            let t = self.tracks.slot_mut(slot);
            let mut restart = false;
            if !is_new {
                let gap_ns = now.saturating_sub(t.last_seen_ns);
                if gap_ns > forget_ns {
                    // Back after a long gap: a fresh history, not an impossible motion.
                    t.history.clear();
                } else if let Some((last, vel)) = ConstantVelocity::default().motion(t) {
                    let dt_s = gap_ns as f64 * 1e-9;
                    restart = t.kind != a.kind
                        || !validate::is_plausible_motion(last, vel, pos, dt_s, &limits);
                }
            }
            if restart {
                t.history.clear();
                self.flags[i] |= status::TRACK_RESTARTED;
                self.stats.track_restarts += 1;
            }
            t.kind = a.kind;
            t.length = a.length as f64;
            t.width = a.width as f64;
            t.last_seen_ns = now;
            t.history.push(HistoryPoint {
                stamp_ns: now,
                pos,
                vel: DVec2::new(a.vx as f64, a.vy as f64),
                yaw: a.yaw as f64,
            });
            if is_new || restart {
                self.predictor.reset_state(&mut self.states[slot]);
            }
            self.tick_agents.push(TickAgent {
                slot: slot as u32,
                index: i as u32,
            });
        }
        let forgotten = self
            .tracks
            .forget_unseen_before(now.saturating_sub(forget_ns)) as u32;
        (rejected, forgotten)
    }
}

/// Predicts `view.agents[range]`.
fn predict_range<P: Predictor>(
    predictor: &P,
    view: &TickView<'_>,
    range: std::ops::Range<usize>,
    states: SharedMut<P::TrackState>,
    outs: SharedMut<AgentPrediction>,
) {
    for i in range {
        let a = view.agents[i];
        // SAFETY: each valid agent has its own track slot (duplicates were rejected, and a slot
        // maps to one id) and its own output index, so the two threads, which take disjoint
        // agents of `view.agents` (each index once), never touch the same state or output
        // entry. Slots are < states.len() and indices < MAX_AGENTS by construction.
        let (state, out) = unsafe {
            (
                &mut *states.0.add(a.slot as usize),
                &mut *outs.0.add(a.index as usize),
            )
        };
        predictor.predict(view, i, state, out);
    }
}

#[cfg(test)]
mod tests;
