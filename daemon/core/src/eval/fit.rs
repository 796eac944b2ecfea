//! Offline route assignment of recordings, and fitting the linear baselines on them.

use crate::baselines::ridge::validation_split;
use crate::baselines::{RidgeModels, RidgePath, RidgePlain};
use crate::data::assign::{AssignOptions, assign};
use crate::data::{Recording, windows};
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
    let mut plain = RidgePlain::trainer();
    let mut path = RidgePath::trainer();
    for (rec, (all_val, from_frame)) in recordings.iter().zip(split) {
        let routes: Vec<Option<TrackPath>> = assign_recording(map, rec)
            .into_iter()
            .map(|a| {
                a.map(|(path, frenet)| TrackPath {
                    path,
                    frenet: frenet.into(),
                })
            })
            .collect();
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
            if let Some(route) = &routes[w.track]
                && let (Some(x), Some(y)) = (
                    RidgePath::features(map, track, route, w.current),
                    RidgePath::targets(map, route, w.current),
                )
            {
                path.add(&x, &y, val);
            }
        }
    }
    let plain = plain
        .finish()
        .map_err(|e| anyhow::anyhow!("fitting ridge: {e}"))?;
    let path = path
        .finish()
        .map_err(|e| anyhow::anyhow!("fitting ridge_path: {e}"))?;
    Ok(RidgeModels { plain, path })
}
