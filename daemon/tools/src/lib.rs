//! hatn tools: what the `hatn` command does beside serving — synthetic scenes (`sim`),
//! pictures (`render`) and the subcommands (`cli`: inspect, simulate, render, eval, replay,
//! demo). The predictor itself lives in `hatn-core`, the service in `hatnd`.

pub mod cli;
pub mod heap;
pub mod render;
pub mod sim;
