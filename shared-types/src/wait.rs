//! Waiting on an iceoryx2 listener with a real bound, ended on time.
//!
//! In iceoryx2 0.10, `Listener::timed_wait` ends in a socket receive whose `SO_RCVTIMEO` is the
//! timeout truncated to whole microseconds; under 1 µs that is zero, which the kernel reads as
//! "wait forever". And above it, the kernel rounds a socket time-out up to its tick and beyond,
//! so a planner's `wait_next(timeout)` would come back milliseconds after its time-out. Every wait in hatn goes through [`wait_events`]
//! instead: it polls the listener's descriptor with a high-resolution time-out (`ppoll`, late by
//! the timer slack and the wake-up only) and never blocks on a time-out
//! under a microsecond.

use std::time::Duration;

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::{EventActivation, FileDescriptorBased};
use iceoryx2::service::Service;

/// Waits at most `timeout` for notifications on `listener` (returns at once when there are
/// some), draining them; returns how many arrived. Never blocks longer than `timeout` plus
/// the kernel's timer slack.
pub fn wait_events<S: Service>(
    listener: &Listener<S>,
    timeout: Duration,
) -> Result<u64, ListenerWaitError>
where
    Listener<S>: FileDescriptorBased,
{
    wait_events_with(listener, timeout, |_| {})
}

/// [`wait_events`], calling `seen` with the id of every notification it drains.
pub fn wait_events_with<S: Service>(
    listener: &Listener<S>,
    timeout: Duration,
    mut seen: impl FnMut(usize),
) -> Result<u64, ListenerWaitError>
where
    Listener<S>: FileDescriptorBased,
{
    let mut on = |a: EventActivation| seen(a.id.as_value());
    let drained = listener.try_wait(&mut on)?;
    if drained > 0 || timeout.is_zero() {
        return Ok(drained);
    }
    // SAFETY: the listener's own descriptor, open while the listener lives; it is only polled
    // here, never read or closed.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let limit = libc::timespec {
        tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: one valid pollfd and a valid timespec, both outliving the call; no signal mask.
    // Its result is not needed: readable, timed out and interrupted all end in the try below.
    let _ = unsafe { libc::ppoll(&mut poll, 1, &limit, std::ptr::null()) };
    listener.try_wait(on)
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::port::notifier::Notifier;
    use iceoryx2::prelude::*;
    use iceoryx2::service::ipc;

    /// Runs `body` on a thread of its own with a listener and a notifier of a fresh event
    /// service; its result, or None when it has not returned within 20 s (a wait blocked).
    fn with_event<T: Send + 'static>(
        leaf: &str,
        body: impl FnOnce(&Listener<ipc::Service>, &Notifier<ipc::Service>) -> T + Send + 'static,
    ) -> Option<T> {
        let name = format!("hatn-types-{leaf}-{}", std::process::id());
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let node = NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .unwrap();
            let event = node
                .service_builder(&ServiceName::new(&name).unwrap())
                .event()
                .open_or_create()
                .unwrap();
            let listener = event.listener_builder().create().unwrap();
            let notifier = event.notifier_builder().create().unwrap();
            let _ = done.send(body(&listener, &notifier));
        });
        finished.recv_timeout(Duration::from_secs(20)).ok()
    }

    /// With iceoryx2's own `timed_wait`, a sub-microsecond timeout never returns; here every
    /// short one must come back at once.
    #[test]
    fn a_wait_shorter_than_a_microsecond_returns() {
        let returned = with_event("wait", |listener, _| {
            for ns in [0, 1, 500, 999, 1_000, 20_000] {
                wait_events(listener, Duration::from_nanos(ns)).unwrap();
            }
        });
        assert!(returned.is_some(), "a short wait blocked");
    }

    /// A notification ends a long wait at once, with its id; a wait with nothing to wake it
    /// ends after its time-out.
    #[test]
    fn a_wait_returns_on_a_notification_or_its_time_out() {
        let woken = with_event("wait-woken", |listener, notifier| {
            let mut ids = Vec::new();
            let timed_out = wait_events_with(listener, Duration::from_millis(5), |id| ids.push(id));
            notifier
                .notify_with_custom_event_id(EventId::new(1))
                .unwrap();
            let woken = wait_events_with(listener, Duration::from_secs(60), |id| ids.push(id));
            (timed_out.unwrap(), woken.unwrap(), ids)
        });
        assert_eq!(
            woken,
            Some((0, 1, vec![1])),
            "a notified wait did not return"
        );
    }
}
