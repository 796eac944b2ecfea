//! How a client finds and judges its daemon.

use std::time::Duration;

use hatn_types::service;

/// How a [`Client`](crate::Client) finds and judges its daemon.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// Service prefix of the deployment (`hatnd --prefix`).
    pub prefix: String,
    /// How long [`Client::connect`](crate::Client::connect) waits for the daemon to appear.
    pub timeout: Duration,
    /// The daemon counts as gone after this long without a heartbeat (it beats every 100 ms
    /// by default, and after every frame).
    pub heartbeat_timeout: Duration,
    /// Frames older than this (daemon clock, publish to now) are stale.
    pub max_frame_age: Duration,
    /// Frames more than this many daemon ticks behind the newest heartbeat are stale.
    pub max_lag_ticks: u64,
}

impl ClientConfig {
    pub fn new(prefix: impl Into<String>) -> Self {
        Self {
            prefix: prefix.into(),
            ..Self::default()
        }
    }
}

impl Default for ClientConfig {
    fn default() -> Self {
        Self {
            prefix: service::DEFAULT_PREFIX.to_owned(),
            timeout: Duration::from_secs(5),
            heartbeat_timeout: Duration::from_millis(500),
            max_frame_age: Duration::from_millis(300),
            max_lag_ticks: 3,
        }
    }
}
