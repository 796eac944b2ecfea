//! hatn-scene: what the predictors see, above the map: recordings and their sample windows
//! (`data`), each ego's route, interacting vehicles and semantic graph (`scene`), and the
//! kinematic predictors along those routes (`kinematics`). The CSV reader is `hatn-core`'s.
//! See docs/ARCHITECTURE.md.

pub mod data;
pub mod kinematics;
pub mod scene;

pub use hatn_geometry::{Trajectory, frenet, map, numeric, ring};
