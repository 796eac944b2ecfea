//! hatn-core's integration tests, in one test binary: each file here is a module (add new
//! ones below), so the core is linked once instead of once per file.

mod common;
mod data_reader;
mod eval_baselines;
mod eval_scene;
mod real_maps;
mod real_tracks_engine;
