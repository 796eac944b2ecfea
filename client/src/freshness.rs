//! Whether a frame may be used: judged from the newest heartbeat, the frame's own stamps and
//! how long its input waited, by one pure function.

use std::time::Duration;

use hatn_types::clock::monotonic_ns;
use hatn_types::{Heartbeat, PredictionFrame};

use crate::ClientConfig;

/// Why a frame is not fresh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StaleReason {
    /// No heartbeat for this long: the daemon is dead, hung or restarting.
    DaemonSilent { silent_for: Duration },
    /// The frame was written by another daemon instance than the one beating now.
    OtherInstance {
        frame_instance: u64,
        daemon_instance: u64,
    },
    /// The frame's input is older than [`ClientConfig::max_frame_age`]: the time since the
    /// daemon published it plus how long its snapshot may have waited in the daemon's queue.
    TooOld { age: Duration },
    /// The daemon has ticked this many times since the frame.
    Lagging { ticks: u64 },
    /// The frame's positions are in another map's frame than [`ClientConfig::expect_map`]
    /// (`frame_map` 0: a daemon without a map).
    OtherMap { frame_map: u64, expected: u64 },
}

/// Whether a frame may be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Freshness {
    Fresh,
    Stale(StaleReason),
}

/// What of a frame its freshness depends on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameStamps {
    pub instance: u64,
    pub seq: u64,
    pub published_ns: u64,
    pub compute_ns: u64,
    pub input_wait_ns: u64,
    /// [`PredictionFrame::map_id`].
    pub map_id: u64,
}

impl FrameStamps {
    pub fn of(frame: &PredictionFrame) -> Self {
        Self {
            instance: frame.instance,
            seq: frame.seq,
            published_ns: frame.published_ns,
            compute_ns: frame.compute_ns,
            input_wait_ns: frame.input_wait_ns,
            map_id: frame.map_id,
        }
    }
}

/// How long ago `beat` was sent, by the machine's monotonic clock.
pub fn silent_for(beat: &Heartbeat) -> Duration {
    Duration::from_nanos(monotonic_ns().saturating_sub(beat.stamp_ns))
}

/// Judges a frame against the newest heartbeat (`None` before the first one) at `now_ns`
/// (the machine's monotonic clock, [`hatn_types::clock`], which the daemon stamps with too).
/// Returns the frame's age too (how long ago its snapshot reached the
/// daemon: publish to now, plus the compute time, plus at most the snapshot's wait in the
/// daemon's queue) when the daemon that wrote it is the one beating now.
pub fn judge(
    config: &ClientConfig,
    heartbeat: Option<&Heartbeat>,
    frame: FrameStamps,
    now_ns: u64,
) -> (Freshness, Option<Duration>) {
    let Some(beat) = heartbeat else {
        return (
            Freshness::Stale(StaleReason::DaemonSilent {
                silent_for: Duration::MAX,
            }),
            None,
        );
    };
    let silent_for = Duration::from_nanos(now_ns.saturating_sub(beat.stamp_ns));
    if silent_for > config.heartbeat_timeout {
        return (
            Freshness::Stale(StaleReason::DaemonSilent { silent_for }),
            None,
        );
    }
    if frame.instance != beat.instance {
        return (
            Freshness::Stale(StaleReason::OtherInstance {
                frame_instance: frame.instance,
                daemon_instance: beat.instance,
            }),
            None,
        );
    }
    if let Some(expected) = config.expect_map
        && frame.map_id != expected
    {
        return (
            Freshness::Stale(StaleReason::OtherMap {
                frame_map: frame.map_id,
                expected,
            }),
            None,
        );
    }
    let age = Duration::from_nanos(
        now_ns
            .saturating_sub(frame.published_ns)
            .saturating_add(frame.compute_ns)
            .saturating_add(frame.input_wait_ns),
    );
    if age > config.max_frame_age {
        return (Freshness::Stale(StaleReason::TooOld { age }), Some(age));
    }
    let lag = beat.ticks.saturating_sub(frame.seq);
    if lag > config.max_lag_ticks {
        return (
            Freshness::Stale(StaleReason::Lagging { ticks: lag }),
            Some(age),
        );
    }
    (Freshness::Fresh, Some(age))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn beat(instance: u64, stamp_ms: u64, ticks: u64) -> Heartbeat {
        Heartbeat {
            instance,
            stamp_ns: stamp_ms * MS,
            ticks,
            ..Heartbeat::default()
        }
    }

    fn frame(instance: u64, seq: u64, published_ms: u64, input_wait_ms: u64) -> FrameStamps {
        FrameStamps {
            instance,
            seq,
            published_ns: published_ms * MS,
            compute_ns: MS,
            input_wait_ns: input_wait_ms * MS,
            map_id: 0xabc,
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// The monotonic clock at `v` ms.
    fn at(v: u64) -> u64 {
        v * MS
    }

    #[test]
    fn a_new_frame_of_the_beating_daemon_is_fresh() {
        let c = ClientConfig::default();
        let b = beat(7, 1000, 10);
        let (f, age) = judge(&c, Some(&b), frame(7, 10, 990, 2), at(1005));
        assert_eq!(f, Freshness::Fresh);
        assert_eq!(age, Some(ms(18)));
    }

    #[test]
    fn each_reason_for_staleness() {
        let c = ClientConfig::default();
        let b = beat(7, 1000, 10);
        assert_eq!(
            judge(&c, None, frame(7, 10, 990, 0), at(1000)).0,
            Freshness::Stale(StaleReason::DaemonSilent {
                silent_for: Duration::MAX
            })
        );
        assert_eq!(
            judge(&c, Some(&b), frame(7, 10, 990, 0), at(1600)).0,
            Freshness::Stale(StaleReason::DaemonSilent {
                silent_for: ms(600)
            })
        );
        assert_eq!(
            judge(&c, Some(&b), frame(8, 10, 990, 0), at(1001)).0,
            Freshness::Stale(StaleReason::OtherInstance {
                frame_instance: 8,
                daemon_instance: 7
            })
        );
        assert_eq!(
            judge(&c, Some(&b), frame(7, 10, 500, 0), at(1000)).0,
            Freshness::Stale(StaleReason::TooOld { age: ms(501) })
        );
        assert_eq!(
            judge(&c, Some(&b), frame(7, 5, 990, 0), at(1000)).0,
            Freshness::Stale(StaleReason::Lagging { ticks: 5 })
        );
    }

    #[test]
    fn a_frame_of_another_map_is_stale_when_a_map_is_expected() {
        let b = beat(7, 1000, 10);
        let any = ClientConfig::default();
        assert_eq!(
            judge(&any, Some(&b), frame(7, 10, 990, 0), at(1000)).0,
            Freshness::Fresh
        );
        let this = ClientConfig {
            expect_map: Some(0xabc),
            ..ClientConfig::default()
        };
        assert_eq!(
            judge(&this, Some(&b), frame(7, 10, 990, 0), at(1000)).0,
            Freshness::Fresh
        );
        let other = ClientConfig {
            expect_map: Some(0xdef),
            ..ClientConfig::default()
        };
        assert_eq!(
            judge(&other, Some(&b), frame(7, 10, 990, 0), at(1000)).0,
            Freshness::Stale(StaleReason::OtherMap {
                frame_map: 0xabc,
                expected: 0xdef
            })
        );
    }

    #[test]
    fn a_heartbeat_read_late_does_not_make_a_stopped_daemon_look_alive() {
        // The beat was sent at 1000 ms and read from the queue only now, at 1700 ms.
        let c = ClientConfig::default();
        let b = beat(7, 1000, 10);
        assert!(matches!(
            judge(&c, Some(&b), frame(7, 10, 990, 0), at(1700)).0,
            Freshness::Stale(StaleReason::DaemonSilent { .. })
        ));
    }

    #[test]
    fn a_frame_answering_input_that_waited_long_is_too_old() {
        // Just published, but its snapshot sat in the queue while the daemon was stalled.
        let c = ClientConfig::default();
        let b = beat(7, 1000, 10);
        assert_eq!(
            judge(&c, Some(&b), frame(7, 10, 1000, 2000), at(1000)).0,
            Freshness::Stale(StaleReason::TooOld { age: ms(2001) })
        );
    }
}
