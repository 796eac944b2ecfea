//! Which route each vehicle of a recording follows as of a frame: its true path (oracle) or
//! the one inferred from its past, with its projection, cached per track (and frame).

use std::collections::HashMap;
use std::sync::Arc;

use super::{
    RankedRoutes, RouteCandidate, RouteMode, RouteTrail, TrackPath, index_at, infer_path_at,
    project_window_onto,
};
use crate::data::Recording;
use crate::frenet::Frenet;
use crate::map::{Map, PathId};

/// Routes of the vehicles of one recording, cached per track (oracle) or per track and frame
/// (inferred).
pub struct Routing<'a> {
    pub map: &'a Map,
    pub rec: &'a Recording,
    mode: RouteMode,
    oracle: Vec<Option<TrackPath>>,
    inferred: HashMap<(usize, i64), Option<PathId>>,
    /// Inferred mode: each track's last [`super::PROJECTION_HISTORY`] points up to a frame, projected
    /// onto a path (see [`project_window_onto`]).
    projected: HashMap<(usize, i64, PathId), Arc<Vec<Frenet>>>,
    /// Routes already inferred at `seed_frame`, one per track (see [`Routing::inferred_seeded`]),
    /// read in place rather than copied into the caches...
    seed: &'a [Option<TrackPath>],
    /// ...each track's trail then...
    seed_trails: &'a [RouteTrail],
    /// ...and, where given ([`Routing::with_seeded_rankings`]), each track's ranked candidates.
    seed_rankings: Option<&'a RankedRoutes>,
    seed_frame: i64,
}

impl<'a> Routing<'a> {
    /// Oracle routes: `assigned[i]` is track `i`'s path and per-point Frenet coordinates (one
    /// per point; an assignment of another length is ignored).
    pub fn oracle(
        map: &'a Map,
        rec: &'a Recording,
        assigned: Vec<Option<(PathId, Vec<Frenet>)>>,
    ) -> Self {
        // An assignment must cover every point of its track (indexing relies on it).
        let oracle = assigned
            .into_iter()
            .zip(&rec.tracks)
            .map(|(a, t)| {
                a.filter(|(_, f)| f.len() == t.points.len())
                    .map(|(path, frenet)| TrackPath {
                        path,
                        frenet: frenet.into(),
                    })
            })
            .collect();
        Self {
            oracle,
            mode: RouteMode::Oracle,
            ..Self::inferred(map, rec)
        }
    }

    /// Routes inferred from each vehicle's past at the frame asked for.
    pub fn inferred(map: &'a Map, rec: &'a Recording) -> Self {
        Self {
            map,
            rec,
            mode: RouteMode::Inferred,
            oracle: Vec::new(),
            inferred: HashMap::new(),
            projected: HashMap::new(),
            seed: &[],
            seed_trails: &[],
            seed_rankings: None,
            seed_frame: i64::MIN,
        }
    }

    pub fn mode(&self) -> RouteMode {
        self.mode
    }

    /// Inferred routes, with those of `seed` (`seed[t]`: track t's inferred route at `frame`,
    /// `None` where it has none) and the trails of `trails` (`trails[t]`: track t's at `frame`)
    /// already known, so routings built per vehicle on several threads share that work. Both
    /// are read in place: building one costs nothing.
    pub fn inferred_seeded(
        map: &'a Map,
        rec: &'a Recording,
        frame: i64,
        seed: &'a [Option<TrackPath>],
        trails: &'a [RouteTrail],
    ) -> Self {
        Self {
            seed,
            seed_trails: trails,
            seed_frame: frame,
            ..Self::inferred(map, rec)
        }
    }

    /// [`Routing::inferred_seeded`] with each track's ranked route candidates at the seed frame
    /// known too (what [`RouteInference::infer`] gives from the track's trail then).
    pub fn with_seeded_rankings(mut self, rankings: &'a RankedRoutes) -> Self {
        self.seed_rankings = Some(rankings);
        self
    }

    /// `track`'s ranked route candidates at `frame`, where they were seeded.
    pub fn seeded_ranking(&self, track: usize, frame: i64) -> Option<&'a [RouteCandidate]> {
        if frame != self.seed_frame {
            return None;
        }
        self.seed_rankings?.get(track)
    }

    /// Where `track` has driven up to `frame` (empty outside the track).
    pub fn trail(&self, track: usize, frame: i64) -> RouteTrail {
        if frame == self.seed_frame
            && let Some(t) = self.seed_trails.get(track)
        {
            return *t;
        }
        self.rec
            .tracks
            .get(track)
            .and_then(|t| Some((t, index_at(t, frame)?)))
            .map(|(t, i)| RouteTrail::of_track(t, i))
            .unwrap_or_default()
    }

    /// The path of `track` as known at `frame` (the frame is ignored by the oracle).
    pub fn route(&mut self, track: usize, frame: i64) -> Option<TrackPath> {
        match self.mode {
            RouteMode::Oracle => self.oracle.get(track).cloned().flatten(),
            RouteMode::Inferred => {
                if frame == self.seed_frame
                    && let Some(seeded) = self.seed.get(track)
                {
                    return seeded.clone();
                }
                let path = match self.inferred.get(&(track, frame)) {
                    Some(p) => *p,
                    None => {
                        let p = infer_path_at(self.map, self.rec.tracks.get(track)?, frame);
                        self.inferred.insert((track, frame), p);
                        p
                    }
                }?;
                Some(TrackPath {
                    path,
                    frenet: self.on_path(track, frame, path),
                })
            }
        }
    }

    /// `track` projected onto `path` as known at `frame`: its last [`super::PROJECTION_HISTORY`]
    /// points up to `frame` projected, the rest continued from them (cached).
    pub fn on_path(&mut self, track: usize, frame: i64, path: PathId) -> Arc<Vec<Frenet>> {
        if frame == self.seed_frame
            && let Some(Some(seeded)) = self.seed.get(track)
            && seeded.path == path
        {
            return seeded.frenet.clone();
        }
        if let Some(f) = self.projected.get(&(track, frame, path)) {
            return f.clone();
        }
        let points = &self.rec.tracks[track].points;
        let current =
            index_at(&self.rec.tracks[track], frame).unwrap_or(points.len().saturating_sub(1));
        let mut f = Vec::new();
        project_window_onto(self.map, path, points, current, &mut f);
        let f = Arc::new(f);
        self.projected.insert((track, frame, path), f.clone());
        f
    }
}
