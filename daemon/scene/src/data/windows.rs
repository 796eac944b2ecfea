//! Sample windows (T_H past steps including the current one, T_F future steps) and splits of
//! recordings into train and test sets.
//!
//! Windows are aligned on the recording's frame numbers: a track contributes a window at
//! current frame `f` exactly when `f % stride == 0` and it is observed for the T_H - 1 frames
//! before and the T_F frames after `f`. All tracks of a recording are therefore sampled at the
//! same instants, so the windows of one instant form a consistent scene (every vehicle present
//! around the ego at that time has its own window at that time, if long enough).

use std::ops::Range;
use std::path::PathBuf;

use hatn_types::{T_F, T_H};

use super::{Recording, Track, TrackPoint};

/// Stride (frames) of the project's measurement protocol.
pub const DEFAULT_STRIDE: usize = 10;

/// One sample: `track` of the recording, observation index `current` is time t; history is
/// `current + 1 - T_H ..= current`, future `current + 1 ..= current + T_F`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    pub track: usize,
    pub current: usize,
}

impl Window {
    pub fn track<'a>(&self, rec: &'a Recording) -> &'a Track {
        &rec.tracks[self.track]
    }

    /// The frame of time t.
    pub fn frame(&self, rec: &Recording) -> i64 {
        self.track(rec).points[self.current].frame
    }

    /// The T_H observations up to and including time t, oldest first.
    pub fn history<'a>(&self, rec: &'a Recording) -> &'a [TrackPoint] {
        &self.track(rec).points[self.current + 1 - T_H..=self.current]
    }

    /// The T_F observations after time t.
    pub fn future<'a>(&self, rec: &'a Recording) -> &'a [TrackPoint] {
        &self.track(rec).points[self.current + 1..=self.current + T_F]
    }
}

/// Every track's windows (T_H + T_F frames), at current frames divisible by `stride`
/// (a stride of 0 is taken as 1), ordered by track then time.
pub fn windows(rec: &Recording, stride: usize) -> Vec<Window> {
    let stride = stride.max(1) as i64;
    let mut out = Vec::new();
    for (ti, track) in rec.tracks.iter().enumerate() {
        let n = track.points.len();
        if n < T_H + T_F {
            continue;
        }
        let first = track.first_frame();
        // Current indices T_H - 1 ..= n - 1 - T_F; the first aligned frame at or after it.
        let lo = first + (T_H as i64 - 1);
        let hi = first + (n - 1 - T_F) as i64;
        let mut f = lo + (stride - lo.rem_euclid(stride)) % stride;
        while f <= hi {
            out.push(Window {
                track: ti,
                current: (f - first) as usize,
            });
            f += stride;
        }
    }
    out
}

/// Recordings divided into two sets, whole files on each side.
#[derive(Debug, Clone, Default)]
pub struct Split {
    pub train: Vec<Recording>,
    pub test: Vec<Recording>,
}

/// The distinct source files of `recs`, in first-seen order.
fn files_in_order(recs: &[Recording]) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = Vec::new();
    for r in recs {
        if !files.contains(&r.path) {
            files.push(r.path.clone());
        }
    }
    files
}

/// Puts every recording whose source file's stem (e.g. `vehicle_tracks_012`) is in
/// `test_stems` into the test set, the rest into the training set. All recordings of one file
/// (the cases of a `case_id` file) go to the same side, so no clip leaks across the split.
pub fn split_by_file_names(recs: Vec<Recording>, test_stems: &[&str]) -> Split {
    split_by(recs, |path| {
        path.file_stem()
            .is_some_and(|s| test_stems.iter().any(|t| s.to_string_lossy() == *t))
    })
}

/// Puts the recordings of the source files with indices `test` (counting distinct files in
/// the order read, e.g. `12..16` for `vehicle_tracks_012` .. `_015` of a directory) into the
/// test set.
pub fn split_by_file_index(recs: Vec<Recording>, test: Range<usize>) -> Split {
    let files = files_in_order(&recs);
    split_by(recs, |path| {
        files
            .iter()
            .position(|f| f == path)
            .is_some_and(|i| test.contains(&i))
    })
}

fn split_by(recs: Vec<Recording>, is_test: impl Fn(&std::path::Path) -> bool) -> Split {
    let mut split = Split::default();
    for r in recs {
        if is_test(&r.path) {
            split.test.push(r);
        } else {
            split.train.push(r);
        }
    }
    split
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec2;
    use hatn_types::AgentKind;

    fn track(id: u32, first: i64, len: usize) -> Track {
        Track {
            id,
            kind: AgentKind::Car,
            length: 4.0,
            width: 2.0,
            points: (0..len as i64)
                .map(|i| TrackPoint {
                    frame: first + i,
                    timestamp_ms: (first + i) * 100,
                    pos: DVec2::new(i as f64, 0.0),
                    vel: DVec2::new(10.0, 0.0),
                    yaw: 0.0,
                })
                .collect(),
        }
    }

    fn rec(name: &str, tracks: Vec<Track>) -> Recording {
        Recording {
            name: name.into(),
            path: PathBuf::from(format!("/d/{name}.csv")),
            tracks,
        }
    }

    #[test]
    fn windows_are_aligned_on_frames_and_complete() {
        // Track 0: frames 1..=60, track 1: frames 7..=46 (exactly T_H + T_F), track 2 too short.
        let r = rec(
            "r",
            vec![track(1, 1, 60), track(2, 7, T_H + T_F), track(3, 0, 39)],
        );
        let w = windows(&r, 10);
        let frames: Vec<(usize, i64)> = w.iter().map(|w| (w.track, w.frame(&r))).collect();
        // Track 0: current frames 10..=30 are valid (history from frame 1, future up to 60).
        // Track 1: current must be frame 16 exactly, not a multiple of 10: no window.
        assert_eq!(frames, [(0, 10), (0, 20), (0, 30)]);
        for w in &w {
            let h = w.history(&r);
            let f = w.future(&r);
            assert_eq!(h.len(), T_H);
            assert_eq!(f.len(), T_F);
            assert_eq!(h.last().unwrap().frame, w.frame(&r));
            assert_eq!(f[0].frame, w.frame(&r) + 1);
        }
        // Stride 1 gives every valid current index; stride 0 is treated as 1.
        assert_eq!(windows(&r, 1).len(), (60 - T_H - T_F + 1) + 1);
        assert_eq!(windows(&r, 0), windows(&r, 1));
    }

    #[test]
    fn tracks_are_sampled_at_the_same_instants() {
        let r = rec("r", vec![track(1, 3, 80), track(2, 11, 75)]);
        let w = windows(&r, 5);
        for x in &w {
            assert_eq!(x.frame(&r) % 5, 0);
        }
        let a: Vec<i64> = w
            .iter()
            .filter(|x| x.track == 0)
            .map(|x| x.frame(&r))
            .collect();
        let b: Vec<i64> = w
            .iter()
            .filter(|x| x.track == 1)
            .map(|x| x.frame(&r))
            .collect();
        assert!(b.iter().all(|f| a.contains(f) || *f > 52));
        assert!(!b.is_empty());
    }

    #[test]
    fn splits_keep_files_whole() {
        let recs = vec![
            rec("a", vec![]),
            rec("b", vec![]),
            // Two cases of one file.
            Recording {
                name: "c_case1".into(),
                ..rec("c", vec![])
            },
            Recording {
                name: "c_case2".into(),
                ..rec("c", vec![])
            },
        ];
        let s = split_by_file_index(recs.clone(), 1..3);
        let names = |v: &[Recording]| v.iter().map(|r| r.name.clone()).collect::<Vec<_>>();
        assert_eq!(names(&s.train), ["a"]);
        assert_eq!(names(&s.test), ["b", "c_case1", "c_case2"]);
        let s = split_by_file_names(recs, &["a", "c"]);
        assert_eq!(names(&s.train), ["b"]);
        assert_eq!(names(&s.test), ["a", "c_case1", "c_case2"]);
    }
}
