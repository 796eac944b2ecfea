//! hatn-core: the top layer of HATN's predictor without IPC, plotting or training: the CSV
//! reader of INTERACTION recordings, the paper's comparison methods (`baselines`) and its
//! evaluation protocol (`eval`), and every layer below under one name, so the tools and tests
//! see one crate. The layers are crates of their own, which Cargo keeps in order:
//! `hatn-geometry` (`map`, `frenet`, `numeric`, `ring`) <- `hatn-scene` (`data`, `scene`,
//! `kinematics`) <- `hatn-learned` (`learned`) <- `hatn-engine` (`engine`); `baselines` and `eval`
//! are this crate's. `hatnd` links the engine and what is below it only. See
//! docs/ARCHITECTURE.md.

pub mod baselines;
pub mod eval;
mod reader;

pub use hatn_engine as engine;
pub use hatn_geometry::{Trajectory, frenet, map, numeric, ring};
pub use hatn_learned as learned;
pub use hatn_scene::{kinematics, scene};

/// INTERACTION recordings: tracks, sample windows, splits, offline path assignment
/// (`hatn-scene`'s `data`), and reading them from CSV files.
pub mod data {
    pub use hatn_scene::data::*;

    pub use crate::reader::{
        DataError, ReadOptions, case_track_id, expand_paths, parse_csv, read_file, read_recording,
        read_recordings,
    };
}
