//! The perception clock: which snapshot stamps to believe.
//!
//! A snapshot continues the current clock when its stamp is after the last accepted one by at
//! most `max_forward_ns`. An equal stamp is a duplicate (a stalled perception republishing),
//! skipped without effect. Anything else (time going backwards, or a jump far ahead) is
//! rejected, but remembered: when `confirm_after` snapshots in a row continue that other clock
//! (each after the previous by at most `max_forward_ns`, with no snapshot of the current clock
//! between them), the perception clock is taken to have been reset and the new one is followed.
//! So one corrupt stamp, in either direction, costs one snapshot and nothing else, while a real
//! clock restart (or a long perception pause) is followed after `confirm_after` snapshots.

use super::validate::SnapshotRejection;

/// What to do with a snapshot, judged by its stamp alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockVerdict {
    /// The next snapshot of the current clock.
    Next,
    /// The perception clock was reset; this snapshot starts the new one (histories are on the
    /// old time base and must be dropped).
    NewClock,
    /// Same stamp as the last accepted snapshot: skip it.
    Duplicate,
    Reject(SnapshotRejection),
}

#[derive(Debug, Clone, Copy)]
struct Candidate {
    last_ns: u64,
    streak: u32,
}

#[derive(Debug, Clone)]
pub struct PerceptionClock {
    last_ns: Option<u64>,
    candidate: Option<Candidate>,
    max_forward_ns: u64,
    confirm_after: u32,
}

impl PerceptionClock {
    pub fn new(max_forward_ns: u64, confirm_after: u32) -> Self {
        Self {
            last_ns: None,
            candidate: None,
            max_forward_ns: max_forward_ns.max(1),
            confirm_after: confirm_after.max(1),
        }
    }

    /// Stamp of the last accepted snapshot.
    #[cfg(test)]
    pub fn last_ns(&self) -> Option<u64> {
        self.last_ns
    }

    fn continues(&self, from_ns: u64, stamp_ns: u64) -> bool {
        stamp_ns > from_ns && stamp_ns - from_ns <= self.max_forward_ns
    }

    /// Judges `stamp_ns` and updates the clock accordingly.
    pub fn judge(&mut self, stamp_ns: u64) -> ClockVerdict {
        let Some(last_ns) = self.last_ns else {
            self.last_ns = Some(stamp_ns);
            return ClockVerdict::Next;
        };
        if stamp_ns == last_ns {
            return ClockVerdict::Duplicate;
        }
        if self.continues(last_ns, stamp_ns) {
            self.last_ns = Some(stamp_ns);
            self.candidate = None;
            return ClockVerdict::Next;
        }
        let streak = match self.candidate {
            Some(c) if c.last_ns == stamp_ns => return ClockVerdict::Duplicate,
            Some(c) if self.continues(c.last_ns, stamp_ns) => c.streak + 1,
            _ => 1,
        };
        if streak >= self.confirm_after {
            self.last_ns = Some(stamp_ns);
            self.candidate = None;
            return ClockVerdict::NewClock;
        }
        self.candidate = Some(Candidate {
            last_ns: stamp_ns,
            streak,
        });
        ClockVerdict::Reject(if stamp_ns < last_ns {
            SnapshotRejection::TimeBackwards {
                stamp_ns,
                previous_ns: last_ns,
            }
        } else {
            SnapshotRejection::TimeJump {
                stamp_ns,
                previous_ns: last_ns,
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const TICK: u64 = S / 10;

    fn clock() -> PerceptionClock {
        PerceptionClock::new(5 * S, 3)
    }

    fn rejected(v: ClockVerdict) -> bool {
        matches!(v, ClockVerdict::Reject(_))
    }

    #[test]
    fn steady_stamps_continue_and_equal_ones_are_duplicates() {
        let mut c = clock();
        assert_eq!(c.judge(TICK), ClockVerdict::Next);
        for _ in 0..50 {
            assert_eq!(c.judge(TICK), ClockVerdict::Duplicate);
        }
        assert_eq!(c.judge(2 * TICK), ClockVerdict::Next);
        assert_eq!(c.last_ns(), Some(2 * TICK));
    }

    #[test]
    fn one_stamp_far_ahead_costs_one_snapshot() {
        let mut c = clock();
        c.judge(10 * TICK);
        assert!(matches!(
            c.judge(3600 * S),
            ClockVerdict::Reject(SnapshotRejection::TimeJump { .. })
        ));
        for k in 11..30 {
            assert_eq!(c.judge(k * TICK), ClockVerdict::Next, "step {k}");
        }
    }

    #[test]
    fn one_stamp_in_the_past_costs_one_snapshot() {
        let mut c = clock();
        c.judge(100 * TICK);
        assert!(matches!(
            c.judge(TICK),
            ClockVerdict::Reject(SnapshotRejection::TimeBackwards { .. })
        ));
        assert_eq!(c.judge(101 * TICK), ClockVerdict::Next);
    }

    #[test]
    fn a_clock_that_persists_is_followed() {
        let mut c = clock();
        c.judge(1000 * TICK);
        // Restarted perception: backwards, then on from there.
        assert!(rejected(c.judge(TICK)));
        assert!(rejected(c.judge(2 * TICK)));
        assert_eq!(c.judge(3 * TICK), ClockVerdict::NewClock);
        assert_eq!(c.judge(4 * TICK), ClockVerdict::Next);
        // A long pause ahead is followed the same way.
        assert!(rejected(c.judge(4 * TICK + 60 * S)));
        assert_eq!(c.judge(4 * TICK + 60 * S), ClockVerdict::Duplicate);
        assert!(rejected(c.judge(5 * TICK + 60 * S)));
        assert_eq!(c.judge(6 * TICK + 60 * S), ClockVerdict::NewClock);
    }

    #[test]
    fn another_clock_interleaved_with_the_current_one_never_wins() {
        let mut c = clock();
        c.judge(TICK);
        for k in 2..100 {
            assert_eq!(c.judge(k * TICK), ClockVerdict::Next);
            assert!(rejected(c.judge(k * TICK + 3600 * S)));
        }
    }
}
