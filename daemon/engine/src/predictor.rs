//! The pluggable prediction step, and the constant-velocity predictor: what hatnd serves
//! without a map, and [`super::PathCv`]'s answer for agents it has no path for.
//!
//! A predictor sees all of one tick ([`TickView`]): every valid agent with its history
//! and the map, so interaction-aware models (semantic graphs over conflicting paths, SGN, EDN)
//! and online route inference fit behind the same trait. Per-vehicle adaptation state (MEKF)
//! lives in [`Predictor::TrackState`], one per track slot, owned by the engine, reset when a
//! slot is reassigned and handed out mutably, one agent at a time.

use glam::DVec2;
use hatn_types::{AgentPrediction, Mode, NO_ROUTE, T_H, status};

use super::tracks::TrackedAgent;
use crate::kinematics::cv_trajectory;
use crate::map::Map;

/// One valid agent of this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickAgent {
    /// Its slot in [`TickView::tracks`].
    pub slot: u32,
    /// Its index in the snapshot and in the output frame.
    pub index: u32,
}

/// What a predictor sees of one tick.
pub struct TickView<'a> {
    /// Stamp of the snapshot, perception clock, nanoseconds.
    pub stamp_ns: u64,
    /// The map, when the daemon was given one (route inference needs it).
    pub map: Option<&'a Map>,
    /// All track slots; only those named by `agents` (and other `active` ones) are meaningful.
    pub tracks: &'a [TrackedAgent],
    /// The valid agents of this snapshot, in snapshot order.
    pub agents: &'a [TickAgent],
}

impl TickView<'_> {
    pub fn track(&self, agent: usize) -> &TrackedAgent {
        &self.tracks[self.agents[agent].slot as usize]
    }
}

/// The prediction step of a tick.
pub trait Predictor: Send + Sync {
    /// Per-track state (e.g. MEKF-adapted parameters); one per slot.
    type TrackState: Default + Send;

    fn name(&self) -> &'static str;

    /// Fewest agents for which splitting [`Predictor::predict`] over two threads pays: waking
    /// the second thread costs tens of microseconds on a loaded machine, so cheap predictors
    /// say never. The engine also respects `EngineConfig::parallel_min_agents`.
    fn parallel_min_agents(&self) -> usize {
        16
    }

    /// Puts a slot's state back to what a vehicle seen for the first time gets (a new track in
    /// the slot, or a restarted one). Override to keep buffers instead of reallocating them.
    fn reset_state(&self, state: &mut Self::TrackState) {
        *state = Self::TrackState::default();
    }

    /// Tick-level work, once per tick, on one thread, before any [`Predictor::predict`]
    /// (route inference, semantic graphs, batching). Must not allocate after warm-up.
    fn prepare(&mut self, _view: &TickView<'_>) {}

    /// Tick-level work that splits: after [`Predictor::prepare`], part `part` of `parts` (1 or
    /// 2, one per thread of the tick, run at the same time). Each part writes only what it owns.
    fn prepare_part(&self, _view: &TickView<'_>, _part: usize, _parts: usize) {}

    /// After every part, on one thread, before any [`Predictor::predict`]: gathers what the
    /// parts computed.
    fn finish_prepare(&mut self, _view: &TickView<'_>) {}

    /// Predicts `view.agents[agent]` into `out`, which arrives reset
    /// ([`AgentPrediction::default`] with `track_id` and `source_stamp_ns` set). May run on two
    /// threads at once, each with its own agents.
    fn predict(
        &self,
        view: &TickView<'_>,
        agent: usize,
        state: &mut Self::TrackState,
        out: &mut AgentPrediction,
    );

    /// After every [`Predictor::predict`] of a tick, on one thread: gathers what the tracks'
    /// states learned this tick (every slot, in slot order). Must not allocate.
    fn finish_tick(&mut self, _states: &mut [Self::TrackState]) {}
}

/// Where the constant-velocity predictor takes its velocity from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CvVelocity {
    /// The backward difference of the last two positions (what `hatn eval` scores: recorded
    /// INTERACTION velocities lean on the next position, see `scene::motion`); the reported
    /// velocity when there is only one position, or the two are more than 0.5 s apart.
    FromPositions,
    /// The velocity the perception reports.
    Reported,
}

/// Constant velocity: the paper's CV baseline, served when hatnd has no map (with one,
/// [`super::PathCv`] is served and falls back to this for agents no path fits).
#[derive(Debug, Clone, Copy)]
pub struct ConstantVelocity {
    pub velocity: CvVelocity,
    /// One-sigma position uncertainty at t = 0, metres.
    pub sigma0_m: f32,
    /// Growth of that sigma per second of horizon, metres.
    pub sigma_per_s: f32,
}

impl Default for ConstantVelocity {
    fn default() -> Self {
        // A rough, uncalibrated band: CV errors on INTERACTION grow to ~1-2 m at 3 s.
        Self {
            velocity: CvVelocity::FromPositions,
            sigma0_m: 0.1,
            sigma_per_s: 0.5,
        }
    }
}

/// Largest gap between two history points a velocity is differenced over.
const MAX_DIFFERENCE_GAP_NS: u64 = 500_000_000;

impl ConstantVelocity {
    /// Writes one constant-velocity mode from `pos`, `vel` into `mode`.
    pub fn fill_mode(&self, pos: DVec2, vel: DVec2, mode: &mut Mode) {
        mode.probability = 1.0;
        mode.route_id = NO_ROUTE;
        let dt = hatn_types::DT_S_F64;
        for (k, p) in cv_trajectory(pos, vel).into_iter().enumerate() {
            let t = (k + 1) as f64 * dt;
            mode.points[k] = [p.x as f32, p.y as f32];
            mode.sigma[k] = self.sigma0_m + self.sigma_per_s * t as f32;
        }
    }
}

impl ConstantVelocity {
    /// The newest position and the velocity this predictor extrapolates (see [`CvVelocity`]).
    pub fn motion(&self, track: &TrackedAgent) -> Option<(DVec2, DVec2)> {
        let now = track.history.latest()?;
        let vel = match (self.velocity, track.history.back(1)) {
            (CvVelocity::FromPositions, Some(prev))
                if now.stamp_ns > prev.stamp_ns
                    && now.stamp_ns - prev.stamp_ns <= MAX_DIFFERENCE_GAP_NS =>
            {
                (now.pos - prev.pos) / ((now.stamp_ns - prev.stamp_ns) as f64 * 1e-9)
            }
            _ => now.vel,
        };
        Some((now.pos, vel))
    }

    /// The constant-velocity prediction of `track` with its status bits (the fallback every
    /// predictor serves when it has nothing better).
    pub fn predict_track(&self, track: &TrackedAgent, out: &mut AgentPrediction) {
        let Some((pos, vel)) = self.motion(track) else {
            return;
        };
        self.fill_mode(pos, vel, &mut out.modes[0]);
        out.num_modes = 1;
        out.num_insertion = 0;
        out.goal_distance_m = f32::NAN;
        out.status |= status::KINEMATIC_FALLBACK;
        if !track.agent_kind().is_vehicle() {
            out.status |= status::NOT_VEHICLE;
        }
        // A full model input is T_H steps including the current one (data::windows).
        if track.history.len() < T_H {
            out.status |= status::SHORT_HISTORY;
        }
    }
}

impl Predictor for ConstantVelocity {
    type TrackState = ();

    fn name(&self) -> &'static str {
        "constant-velocity"
    }

    /// ~100 ns per agent: even 128 agents are cheaper than a thread wake-up.
    fn parallel_min_agents(&self) -> usize {
        usize::MAX
    }

    fn predict(&self, view: &TickView<'_>, agent: usize, _: &mut (), out: &mut AgentPrediction) {
        self.predict_track(view.track(agent), out);
    }
}
