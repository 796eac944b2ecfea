//! Offline route assignment of recordings, and fitting the linear baselines on them.

use crate::baselines::ridge::validation_split;
use crate::baselines::{RidgeFit, RidgeModels, RidgePath, RidgePlain};
use crate::data::assign::{AssignOptions, assign};
use crate::data::{Recording, Track, windows};
use crate::frenet::Frenet;
use crate::map::{Map, PathId};
use crate::scene::TrackPath;

/// Every track's offline assignment (path and per-point Frenet), `None` where no path fits.
pub fn assign_recording(map: &Map, rec: &Recording) -> Vec<Option<(PathId, Vec<Frenet>)>> {
    let opts = AssignOptions::default();
    rec.tracks
        .iter()
        .map(|t| assign(map, t, &opts).map(|a| (a.path, a.frenet)))
        .collect()
}

/// Fits `ridge` and `ridge_path` on every window (stride `stride`) of `recordings` on `map`.
/// `ridge` uses every window; `ridge_path` the windows of assigned tracks, on their assigned
/// path (the truth is known offline). λ is chosen on [`validation_split`].
pub fn fit_ridge(
    map: &Map,
    recordings: &[Recording],
    stride: usize,
) -> anyhow::Result<RidgeModels> {
    let frames: Vec<(i64, i64)> = recordings
        .iter()
        .map(|r| (r.first_frame(), r.last_frame()))
        .collect();
    let split = validation_split(recordings.len(), &frames);
    let routes: Vec<Vec<Option<TrackPath>>> = recordings
        .iter()
        .map(|rec| {
            assign_recording(map, rec)
                .into_iter()
                .map(|a| {
                    a.map(|(path, frenet)| TrackPath {
                        path,
                        frenet: frenet.into(),
                    })
                })
                .collect()
        })
        .collect();
    let mut plain = RidgePlain::trainer();
    let mut path_rows = Vec::new();
    for ((rec, &(all_val, from_frame)), routes) in recordings.iter().zip(&split).zip(&routes) {
        for w in windows(rec, stride) {
            let track = &rec.tracks[w.track];
            let frame = track.points[w.current].frame;
            let val = all_val || from_frame.is_some_and(|f| frame >= f);
            if let (Some(x), Some(y)) = (
                RidgePlain::features(track, w.current),
                RidgePlain::targets(track, w.current),
            ) {
                plain.add(&x, &y, val);
            }
            if let Some(route) = &routes[w.track] {
                path_rows.push(PathRow {
                    track,
                    route,
                    current: w.current,
                    validation: val,
                });
            }
        }
    }
    let plain = plain
        .finish()
        .map_err(|e| anyhow::anyhow!("fitting ridge: {e}"))?;
    let (path, path_stop) = fit_ridge_path(map, &path_rows)?;
    Ok(RidgeModels {
        plain,
        path,
        path_stop,
    })
}

/// One window for ridge_path: a track on its route at frame index `current`.
pub struct PathRow<'a> {
    pub track: &'a Track,
    pub route: &'a TrackPath,
    pub current: usize,
    pub validation: bool,
}

/// Fits ridge_path's motion model on `rows`, then its stop-line correction on what the motion
/// model leaves at rows on paths with full stops (`None` without any such row).
pub fn fit_ridge_path(
    map: &Map,
    rows: &[PathRow<'_>],
) -> anyhow::Result<(RidgeFit, Option<RidgeFit>)> {
    let mut motion = RidgePath::trainer();
    for r in rows {
        if let (Some(x), Some(y)) = (
            RidgePath::features(map, r.track, r.route, r.current),
            RidgePath::targets(map, r.route, r.current),
        ) {
            motion.add(&x, &y, r.validation);
        }
    }
    let motion = motion
        .finish()
        .map_err(|e| anyhow::anyhow!("fitting ridge_path: {e}"))?;
    let mut stop = RidgePath::stop_trainer();
    for r in rows {
        // Rows on paths without full stops first: their features are not needed here.
        if let Some(z) = RidgePath::stop_features(map, r.track, r.route, r.current)
            && let (Some(x), Some(mut y)) = (
                RidgePath::features(map, r.track, r.route, r.current),
                RidgePath::targets(map, r.route, r.current),
            )
        {
            for (t, p) in y.iter_mut().zip(motion.model.predict(&x)) {
                *t -= p;
            }
            stop.add(&z, &y, r.validation);
        }
    }
    if stop.is_empty() {
        return Ok((motion, None));
    }
    let stop = stop
        .finish()
        .map_err(|e| anyhow::anyhow!("fitting ridge_path's stop lines: {e}"))?;
    Ok((motion, Some(stop)))
}
