//! When the next snapshot is due. Perception publishes at a steady rate (10 Hz on the car), so
//! hatnd knows roughly when the next snapshot lands; staying runnable around that moment takes
//! it without waiting for the kernel to wake a sleeping CPU, which on a virtual machine costs
//! more than the whole transport.

use std::time::{Duration, Instant};

/// Periods the estimate is the median of: robust to a pause, a backlog or a repeat.
const PERIODS: usize = 8;
/// Periods seen before the estimate is trusted.
const MIN_PERIODS: usize = 3;
/// The window's half-width is at most this fraction of the period, so a fast writer cannot
/// turn the wait into a busy loop.
const MAX_SHARE: u32 = 8;

/// The arrivals of the last snapshots and the window around the next one.
#[derive(Debug, Clone)]
pub struct Pacing {
    spin: Duration,
    last: Option<Instant>,
    periods: [Duration; PERIODS],
    seen: usize,
    /// The median of the last periods, once [`MIN_PERIODS`] were seen.
    period: Option<Duration>,
}

impl Pacing {
    /// Polls from `spin` before the next snapshot is due to `spin` after; zero never polls.
    pub fn new(spin: Duration) -> Self {
        Self {
            spin,
            last: None,
            periods: [Duration::ZERO; PERIODS],
            seen: 0,
            period: None,
        }
    }

    /// A snapshot was taken at `at`.
    pub fn arrived(&mut self, at: Instant) {
        if let Some(last) = self.last {
            self.periods[self.seen % PERIODS] = at.saturating_duration_since(last);
            self.seen += 1;
            if self.seen >= MIN_PERIODS {
                let n = self.seen.min(PERIODS);
                let mut sorted = self.periods;
                sorted[..n].sort_unstable();
                self.period = Some(sorted[n / 2]);
            }
        }
        self.last = Some(at);
    }

    /// Where to poll instead of sleeping: from the window's start to its end, around the time
    /// the next snapshot is due. None while polling is off or the period is not known yet.
    pub fn window(&self) -> Option<(Instant, Instant)> {
        if self.spin.is_zero() {
            return None;
        }
        let (last, period) = (self.last?, self.period?);
        let half = self.spin.min(period / MAX_SHARE);
        let due = last + period;
        Some((due.checked_sub(half).unwrap_or(due), due + half))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn the_window_opens_around_the_next_snapshot_of_a_steady_writer() {
        let t0 = Instant::now();
        let mut p = Pacing::new(ms(1));
        for k in 0..3 {
            p.arrived(t0 + ms(100 * k));
            assert_eq!(p.window(), None, "too few periods yet");
        }
        p.arrived(t0 + ms(300));
        assert_eq!(p.period, Some(ms(100)));
        assert_eq!(p.window(), Some((t0 + ms(399), t0 + ms(401))));
    }

    #[test]
    fn a_pause_or_a_backlog_does_not_move_the_estimate() {
        let t0 = Instant::now();
        let mut p = Pacing::new(ms(1));
        let mut t = t0;
        for _ in 0..6 {
            t += ms(100);
            p.arrived(t);
        }
        // Perception paused for 3 s, then two snapshots at once (a backlog taken together).
        t += ms(3000);
        p.arrived(t);
        p.arrived(t);
        assert_eq!(p.period, Some(ms(100)));
        assert_eq!(p.window(), Some((t + ms(99), t + ms(101))));
    }

    #[test]
    fn a_fast_writer_is_polled_for_an_eighth_of_its_period_on_each_side() {
        let t0 = Instant::now();
        let mut p = Pacing::new(ms(1));
        for k in 0..5 {
            p.arrived(t0 + Duration::from_micros(800 * k));
        }
        let last = t0 + Duration::from_micros(3200);
        assert_eq!(
            p.window(),
            Some((
                last + Duration::from_micros(700),
                last + Duration::from_micros(900)
            ))
        );
    }

    #[test]
    fn zero_never_polls() {
        let t0 = Instant::now();
        let mut p = Pacing::new(Duration::ZERO);
        for k in 0..10 {
            p.arrived(t0 + ms(100 * k));
        }
        assert_eq!(p.window(), None);
    }
}
