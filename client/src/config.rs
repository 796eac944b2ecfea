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
    /// When the daemon announces a frame (it is predicting the tick's last vehicles),
    /// [`Client::wait_next`](crate::Client::wait_next) stays runnable for up to this long,
    /// polling and yielding its CPU, instead of sleeping until the frame's own notification:
    /// a sleeping CPU's wake-up is then off the frame's path. Zero sleeps throughout.
    pub spin_for_frame: Duration,
    /// After publishing a snapshot, yield the CPU (`sched_yield`): a daemon expecting the
    /// snapshot polls for it, runnable, and on two cores often on this CPU, so it takes the
    /// snapshot at once instead of when this thread next blocks. Off, the thread carries on;
    /// a writer sharing its CPUs with busy processes may prefer that, since a yield can give
    /// one of them the CPU for the rest of its time slice.
    pub yield_after_publish: bool,
    /// The map (its [`Heartbeat::map_id`](hatn_types::Heartbeat::map_id), as `hatn inspect`
    /// and `hatnd --check` print it) whose frame this client's positions are in: a frame of
    /// another map, or of a daemon without one, is stale
    /// ([`StaleReason::OtherMap`](crate::StaleReason::OtherMap)). `None` takes any map.
    pub expect_map: Option<u64>,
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
            // A vehicle's prediction takes well under a millisecond; this bounds the CPU a
            // late frame costs to 2 % of a core at 10 Hz.
            spin_for_frame: Duration::from_millis(2),
            yield_after_publish: true,
            expect_map: None,
        }
    }
}
