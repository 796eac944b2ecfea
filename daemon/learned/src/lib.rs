//! hatn-learned: HATN's learned networks where they are served: the model's config, the one
//! feature function of training and serving ([`features`]), the serving weight file
//! ([`weights`]) and the SGN and EDN forward passes in plain f32 ([`net`], [`model`]), without
//! burn; the served modes, online adaptation, the served uncertainty and the fallback's weight
//! learned online. Above `hatn-scene`; training, and the burn networks these are held to, live in
//! `hatn-model`.

pub mod adapt;
pub mod calibration;
pub mod config;
pub mod fallback;
pub mod features;
pub mod model;
pub mod modes;
pub mod net;
pub mod weights;

pub use hatn_geometry::{Trajectory, frenet, map, numeric};
pub use hatn_scene::{data, kinematics, scene};

pub use config::HatnConfig;
pub use model::LearnedModel;
