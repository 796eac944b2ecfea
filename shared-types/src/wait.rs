//! Waiting on an iceoryx2 listener with a real bound.
//!
//! In iceoryx2 0.10, `Listener::timed_wait` ends in a socket receive whose `SO_RCVTIMEO` is the
//! timeout truncated to whole microseconds; under 1 µs that is zero, which the kernel reads as
//! "wait forever". A remaining time computed as `deadline - now` can be that small, so every
//! wait in hatn goes through [`wait_events`], which turns such a wait into a non-blocking try.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::EventActivation;
use iceoryx2::service::Service;

/// Shortest timeout handed to `timed_wait`; anything shorter becomes a `try_wait`.
pub const MIN_TIMED_WAIT: Duration = Duration::from_micros(1);

/// Waits at most `timeout` for notifications on `listener` (returns at once when there are
/// some), draining them; returns how many arrived. Never blocks longer than `timeout` plus
/// the kernel's timer slack.
pub fn wait_events<S: Service>(
    listener: &Listener<S>,
    timeout: Duration,
) -> Result<u64, ListenerWaitError> {
    wait_events_with(listener, timeout, |_| {})
}

/// [`wait_events`], calling `seen` with the id of every notification it drains.
pub fn wait_events_with<S: Service>(
    listener: &Listener<S>,
    timeout: Duration,
    mut seen: impl FnMut(usize),
) -> Result<u64, ListenerWaitError> {
    let on = |a: EventActivation| seen(a.id.as_value());
    if timeout < MIN_TIMED_WAIT {
        listener.try_wait(on)
    } else {
        listener.timed_wait(on, timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::*;

    /// With iceoryx2's own `timed_wait`, a sub-microsecond timeout never returns; here every
    /// short one must come back at once.
    #[test]
    fn a_wait_shorter_than_a_microsecond_returns() {
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let node = NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .unwrap();
            let name = format!("hatn-types-wait-{}", std::process::id());
            let event = node
                .service_builder(&ServiceName::new(&name).unwrap())
                .event()
                .open_or_create()
                .unwrap();
            let listener = event.listener_builder().create().unwrap();
            for ns in [0, 1, 500, 999, 1_000, 20_000] {
                wait_events(&listener, Duration::from_nanos(ns)).unwrap();
            }
            let _ = done.send(());
        });
        assert!(
            finished.recv_timeout(Duration::from_secs(20)).is_ok(),
            "a short wait blocked"
        );
    }
}
