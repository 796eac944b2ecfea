//! What `hatn view` and `hatn record` share as readers of a running hatnd: a client that
//! waits for hatnd however long it takes, a lower CPU priority, and a stop on SIGINT/SIGTERM.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use hatn_client::{Client, ClientConfig, ClientError};

/// Client settings for a reader beside the planners: it never spins for a frame (a planner
/// does, to take it a little sooner; a viewer has no use for that and would take a CPU).
pub fn reader_config(prefix: &str, timeout: Duration) -> ClientConfig {
    ClientConfig {
        timeout,
        spin_for_frame: Duration::ZERO,
        ..ClientConfig::new(prefix)
    }
}

/// Connects to hatnd on `prefix`, trying again each second until it answers or `stop` is
/// set (`Ok(None)`). Says once on stderr that it is waiting. Errors only on what waiting
/// cannot mend (another wire layout, a bad prefix).
pub fn connect_waiting(
    prefix: &str,
    stop: &AtomicBool,
    who: &str,
) -> anyhow::Result<Option<Client>> {
    let mut said = false;
    while !stop.load(Ordering::Relaxed) {
        match Client::connect(&reader_config(prefix, Duration::from_secs(1))) {
            Ok(c) => {
                if said {
                    eprintln!("{who}: hatnd on prefix '{prefix}' answered");
                }
                return Ok(Some(c));
            }
            Err(e) if e.is_lasting() => return Err(e.into()),
            Err(ClientError::Timeout { .. }) => {
                if !said {
                    eprintln!(
                        "{who}: no hatnd on prefix '{prefix}' yet; waiting for one (start hatnd --prefix {prefix})"
                    );
                    said = true;
                }
            }
            Err(e) => {
                if !said {
                    eprintln!("{who}: hatnd on prefix '{prefix}' not reachable yet ({e}); waiting");
                    said = true;
                }
                std::thread::sleep(Duration::from_millis(200));
            }
        }
    }
    Ok(None)
}

/// Lowers the calling thread's CPU priority (nice +10; threads it starts inherit it), so that
/// on a busy computer hatnd and the planners get the CPUs first. Best effort.
pub fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: gettid, getpriority and setpriority have no memory preconditions; on Linux
        // PRIO_PROCESS with a thread id sets that thread's nice value only.
        unsafe {
            let tid = libc::gettid() as libc::id_t;
            let now = libc::getpriority(libc::PRIO_PROCESS, tid);
            if libc::setpriority(libc::PRIO_PROCESS, tid, (now + 10).min(19)) != 0 {
                tracing::debug!("could not lower the reader's priority");
            }
        }
    }
}

static SIGNALLED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    SIGNALLED.store(true, Ordering::Relaxed);
}

/// Makes SIGINT and SIGTERM set [`signalled`] instead of ending the process, once: a second
/// signal ends it as usual (the handler resets itself).
pub fn stop_on_signals() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe; the
    // sigaction struct is fully initialised before use.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        sa.sa_flags = libc::SA_RESETHAND;
        libc::sigemptyset(&mut sa.sa_mask);
        libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
    }
}

/// Whether SIGINT or SIGTERM arrived since [`stop_on_signals`].
pub fn signalled() -> bool {
    SIGNALLED.load(Ordering::Relaxed)
}
