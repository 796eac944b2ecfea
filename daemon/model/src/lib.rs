//! HATN's learned half: the Semantic Graph Network (SGN, which gap the ego merges into and its
//! 3 s goal) and the Encoder-Decoder Network (EDN, the 3 s trajectory given that goal) in burn
//! 0.22, the feature function shared by training and serving, the offline dataset, training,
//! and model directories.
//!
//! Backend: see [`model::CpuBackend`]; training runs on burn-flex by default, which is faster
//! than burn-ndarray per training step (`examples/step_timing.rs` times both; the figures are
//! in `docs/performance.md`).

pub mod dataset;
pub mod model;
pub mod net;
pub mod train;

pub use dataset::{Dataset, Sample};
pub use hatn_core::learned::config::HatnConfig;
pub use hatn_core::learned::{config, features};
pub use model::{CpuBackend, Hatn, Prediction};

/// The burn this crate is built on, so users name the same one.
pub use burn;
