//! The clock every stamp of the daemon's own is on: the machine's `CLOCK_MONOTONIC`.
//!
//! iceoryx2 connects processes of one machine, and they all read the same monotonic clock, so
//! a client judges a heartbeat's or a frame's age by subtracting its stamp from its own
//! reading (Python's `time.monotonic_ns()` and C++'s `std::chrono::steady_clock` read the same
//! clock on Linux). Judging by when a heartbeat was *received* would take one that sat in a
//! queue while the daemon was stopped for a live one.

/// Nanoseconds of `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC exists on every Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        return 0;
    }
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_moves_forward_with_std_instant() {
        let a = monotonic_ns();
        let t = std::time::Instant::now();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let b = monotonic_ns();
        let d = t.elapsed().as_nanos() as u64;
        assert!(b > a);
        assert!((b - a).abs_diff(d) < 10_000_000);
    }
}
