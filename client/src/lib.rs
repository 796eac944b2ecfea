//! hatn-client: what a planner (or the perception side) links to talk to `hatnd`.
//!
//! Everything goes through iceoryx2 shared memory: [`Client::latest`] borrows the newest
//! [`PredictionFrame`](hatn_types::PredictionFrame) in place (no copy, no serialization), [`Client::get`] looks one track up in
//! it, [`Client::wait_next`] blocks until the daemon publishes the next frame, and
//! [`Client::publish`] / [`Client::loan_snapshot`] feed perception snapshots in.
//!
//! Every frame comes with a [`Freshness`]: a frame from a daemon that stopped sending heartbeats,
//! from another daemon instance (a restart), older than [`ClientConfig::max_frame_age`] or more
//! than [`ClientConfig::max_lag_ticks`] behind the daemon is reported stale, never fresh.
//! A client survives a daemon restart: its ports stay attached to the services, the restarted
//! daemon re-attaches to them, and frames resume; ports that break are rebuilt.
//!
//! The client never links the models: it depends on iceoryx2, `hatn-types`, thiserror and tracing.
//!
//! # Example
//!
//! A planner loop (needs a running `hatnd`, see `client/examples/planner.rs`):
//!
//! ```no_run
//! use std::time::Duration;
//! use hatn_client::{Client, ClientConfig};
//!
//! # fn main() -> Result<(), hatn_client::ClientError> {
//! let mut client = Client::connect(&ClientConfig::new("hatn"))?;
//! loop {
//!     let Some(frame) = client.wait_next(Duration::from_millis(200))? else {
//!         eprintln!("no prediction for 200 ms");
//!         continue;
//!     };
//!     if !frame.is_fresh() {
//!         eprintln!("stale predictions: {:?}", frame.freshness());
//!         continue;
//!     }
//!     for agent in frame.agents().iter().filter(|a| a.is_predicted()) {
//!         let best = &agent.modes()[0];
//!         println!("track {} in 3 s: {:?}", agent.track_id, best.points[29]);
//!     }
//! }
//! # }
//! ```
//!
//! The perception side fills a snapshot directly in shared memory:
//!
//! ```no_run
//! use hatn_client::{Client, ClientConfig};
//! use hatn_client::hatn_types::AgentState;
//!
//! # fn main() -> Result<(), hatn_client::ClientError> {
//! let mut client = Client::connect(&ClientConfig::new("hatn"))?;
//! let mut snapshot = client.loan_snapshot(1, 100_000_000)?;
//! snapshot.push(AgentState { track_id: 7, kind: 1, x: 1.0, y: 2.0, vx: 5.0, ..Default::default() });
//! snapshot.send()?;
//! # Ok(())
//! # }
//! ```

mod client;
mod config;
mod error;
mod frame;
mod freshness;
mod ports;
mod snapshot;

pub use client::{Client, ClientStats, ThreadSafeClient};
pub use config::ClientConfig;
pub use error::ClientError;
pub use frame::{AgentRef, FrameRef, SharedFrame};
pub use freshness::{FrameStamps, Freshness, StaleReason, judge};
pub use hatn_types;
#[doc(hidden)]
pub use ports::probe_predictions_as;
pub use snapshot::SnapshotLoan;

type Ipc = iceoryx2::prelude::ipc::Service;
