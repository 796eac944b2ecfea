//! hatn tools: what the `hatn` command does beside serving — synthetic scenes (`sim`),
//! pictures (`render`), Foxglove scenes (`foxglove_scene`) and MCAP recordings (`recording`)
//! of a running hatnd, and the subcommands (`cli`: inspect, simulate, render, eval, replay,
//! demo, view, record). The predictor itself lives in `hatn-core`, the service in `hatnd`.

pub mod cli;
pub mod foxglove_scene;
pub mod heap;
pub mod observe;
pub mod recording;
pub mod render;
pub mod sim;
