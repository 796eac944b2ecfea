//! Baselines scored beside the learned model on the same samples: constant velocity (CV),
//! IDM along the reference path, FSM-D and FSM-T (the paper's Table 2 rule-based methods), and
//! two linear models fitted by ridge regression, `ridge` (map-free) and `ridge_path` (Frenet),
//! and `path_cv`, constant speed along each path inferred from the past (what hatnd serves with
//! a map).
//!
//! Every predictor returns [`Trajectory`]: the T_F future positions (map frame, metres) at
//! t + 0.1 s, ..., t + 3 s.

pub mod cv;
pub mod idm;
pub mod linalg;
pub mod path_cv;
pub mod ridge;

use glam::DVec2;
use hatn_types::T_F;

pub use cv::{constant_velocity, constant_velocity_observed};
pub use idm::{FsmRule, IdmParams, fsm, idm};
pub use path_cv::{Lateral, Motion, PathPlan, follow_path};
pub use ridge::{RidgeFit, RidgeModels, RidgePath, RidgePlain};

/// T_F predicted positions, one per future step.
pub type Trajectory = [DVec2; T_F];

