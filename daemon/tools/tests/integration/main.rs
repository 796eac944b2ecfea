//! The tools' integration tests, in one test binary: each file here is a module (add new ones
//! below), so burn and the core are linked once instead of once per file. Building this
//! target also makes Cargo build the `hatn` binary, which `sim_cli` and the end-to-end tests
//! in `tests/` run.

mod model;
mod serve_parity;
mod sim_cli;
mod sim_scenes;
mod weights;
