//! systemd's notification protocol (`sd_notify(3)`): `READY=1` once the ports are open,
//! `WATCHDOG=1` from the service loop itself, `STOPPING=1` on the way out.
//!
//! Started by anything but systemd with `Type=notify` (no `NOTIFY_SOCKET`), all of it does
//! nothing. The watchdog runs when systemd asks for it (`WatchdogSec=`, passed as
//! `WATCHDOG_USEC` and `WATCHDOG_PID`), at half the interval it passes, as `sd_watchdog_enabled(3)`
//! recommends. Since the pings come from the loop, a loop that hangs (a deadlock, a tick that
//! never ends) stops them and systemd restarts hatnd.
//!
//! The one-off messages go through the `sd-notify` crate. The pings do not: the crate builds
//! a `String` and opens a new socket for every message, and the loop allocates nothing after
//! warm-up. A ping is one non-blocking `send` of a constant on a socket connected once.

use std::ffi::OsString;
use std::io::ErrorKind;
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

/// The message a watchdog ping sends.
const PING: &[u8] = b"WATCHDOG=1\n";

/// How soon a ping that could not be sent is tried again.
const RETRY: Duration = Duration::from_millis(10);

/// The service manager hatnd reports to, if any.
pub struct Systemd {
    watchdog: Option<Watchdog>,
}

struct Watchdog {
    /// `NOTIFY_SOCKET`, to reconnect when systemd re-created it (daemon-reexec).
    path: OsString,
    socket: Option<UnixDatagram>,
    every: Duration,
    next: Instant,
    failures: u64,
}

impl Systemd {
    /// What the environment asks for; without `NOTIFY_SOCKET`, nothing.
    pub fn from_env() -> Self {
        let Some(path) = std::env::var_os("NOTIFY_SOCKET").filter(|p| !p.is_empty()) else {
            return Self { watchdog: None };
        };
        let watchdog = sd_notify::watchdog_enabled()
            .filter(|timeout| !timeout.is_zero())
            .map(|timeout| {
                let every = timeout / 2;
                tracing::info!(
                    timeout_ms = timeout.as_secs_f64() * 1e3,
                    ping_every_ms = every.as_secs_f64() * 1e3,
                    "systemd watchdog enabled"
                );
                Watchdog::new(path, every)
            });
        Self { watchdog }
    }

    /// Tells systemd the service is up (`READY=1`) and what it serves.
    pub fn ready(&mut self, status: &str) {
        notify(&[NotifyState::Ready, NotifyState::Status(status)]);
        // The watchdog counts from here.
        self.ping(Instant::now());
    }

    /// Tells systemd the service is shutting down (`STOPPING=1`).
    pub fn stopping(&self) {
        notify(&[NotifyState::Stopping, NotifyState::Status("stopping")]);
    }

    /// When the loop must next come by to ping, if the watchdog is on.
    #[inline]
    pub fn next_ping(&self) -> Option<Instant> {
        self.watchdog.as_ref().map(|w| w.next)
    }

    /// Pings the watchdog when it is due; allocation-free, and never blocks.
    #[inline]
    pub fn ping(&mut self, now: Instant) {
        if let Some(w) = &mut self.watchdog
            && now >= w.next
        {
            w.ping(now);
        }
    }
}

impl Watchdog {
    /// Pings every `every` on the socket at `path`, the first one due now.
    fn new(path: OsString, every: Duration) -> Self {
        Self {
            socket: connect(&path),
            path,
            every,
            next: Instant::now(),
            failures: 0,
        }
    }

    fn ping(&mut self, now: Instant) {
        let sent = self.send().or_else(|e| {
            if e.kind() == ErrorKind::WouldBlock {
                return Err(e);
            }
            // systemd re-created its socket, or the first connect failed: connect again.
            self.socket = connect(&self.path);
            self.send()
        });
        match sent {
            Ok(()) => {
                self.failures = 0;
                self.next = now + self.every;
            }
            Err(e) => {
                self.failures += 1;
                if crate::should_warn(self.failures) {
                    tracing::warn!(
                        failures = self.failures,
                        "cannot ping the systemd watchdog: {e}"
                    );
                }
                self.next = now + RETRY.min(self.every);
            }
        }
    }

    fn send(&self) -> std::io::Result<()> {
        let socket = self
            .socket
            .as_ref()
            .ok_or_else(|| std::io::Error::from(ErrorKind::NotConnected))?;
        let n = socket.send(PING)?;
        if n == PING.len() {
            Ok(())
        } else {
            Err(ErrorKind::WriteZero.into())
        }
    }
}

/// A non-blocking datagram socket connected to `path`; `None` (logged) when it cannot be.
fn connect(path: &OsString) -> Option<UnixDatagram> {
    let connected = UnixDatagram::unbound().and_then(|s| {
        s.connect(path)?;
        s.set_nonblocking(true)?;
        Ok(s)
    });
    match connected {
        Ok(s) => Some(s),
        Err(e) => {
            tracing::warn!(
                socket = %path.to_string_lossy(),
                "cannot connect to systemd's notification socket: {e}"
            );
            None
        }
    }
}

fn notify(state: &[NotifyState<'_>]) {
    if let Err(e) = sd_notify::notify(state) {
        tracing::warn!("cannot notify systemd: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn watchdog(path: &std::path::Path, every: Duration) -> Watchdog {
        Watchdog::new(OsString::from(path), every)
    }

    /// A non-blocking notification socket of systemd's kind in a fresh folder named by `tag`:
    /// the folder, the socket's path and its receiving end.
    fn notify_socket(tag: &str) -> (std::path::PathBuf, std::path::PathBuf, UnixDatagram) {
        let dir = std::env::temp_dir().join(format!("hatnd-sd-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify");
        let _ = std::fs::remove_file(&path);
        let server = UnixDatagram::bind(&path).unwrap();
        server.set_nonblocking(true).unwrap();
        (dir, path, server)
    }

    #[test]
    fn pings_when_due_and_reconnects_to_a_new_socket() {
        let (dir, path, server) = notify_socket("reconnect");
        let mut sd = Systemd {
            watchdog: Some(watchdog(&path, Duration::from_secs(3600))),
        };
        let t0 = Instant::now();
        sd.ping(t0);
        let mut buf = [0u8; 64];
        let n = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], PING);
        // Not due again for an hour.
        sd.ping(t0 + Duration::from_secs(1));
        assert!(server.recv(&mut buf).is_err());
        assert_eq!(sd.next_ping(), Some(t0 + Duration::from_secs(3600)));

        // systemd re-executed: a new socket at the same path.
        drop(server);
        std::fs::remove_file(&path).unwrap();
        let server = UnixDatagram::bind(&path).unwrap();
        server.set_nonblocking(true).unwrap();
        sd.ping(t0 + Duration::from_secs(3600));
        let n = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..n], PING);

        // Nobody listening: retried soon, not an hour later.
        drop(server);
        std::fs::remove_file(&path).unwrap();
        let t1 = t0 + Duration::from_secs(7200);
        sd.ping(t1);
        assert_eq!(sd.next_ping(), Some(t1 + RETRY));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Counts the allocations of the calling thread (tests run on threads of their own).
    struct Counting;

    thread_local! {
        static ALLOCATIONS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
    }

    // SAFETY: forwards to the system allocator unchanged; the count is a thread-local Cell
    // without destructor, so counting allocates nothing.
    unsafe impl std::alloc::GlobalAlloc for Counting {
        unsafe fn alloc(&self, l: std::alloc::Layout) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
            // SAFETY: the caller's contract, passed on.
            unsafe { std::alloc::System.alloc(l) }
        }
        unsafe fn dealloc(&self, p: *mut u8, l: std::alloc::Layout) {
            // SAFETY: the caller's contract, passed on.
            unsafe { std::alloc::System.dealloc(p, l) }
        }
        unsafe fn realloc(&self, p: *mut u8, l: std::alloc::Layout, n: usize) -> *mut u8 {
            let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
            // SAFETY: the caller's contract, passed on.
            unsafe { std::alloc::System.realloc(p, l, n) }
        }
    }

    #[global_allocator]
    static COUNTING: Counting = Counting;

    #[test]
    fn a_ping_allocates_nothing() {
        let (dir, path, server) = notify_socket("alloc");
        // Due on every call.
        let mut sd = Systemd {
            watchdog: Some(watchdog(&path, Duration::ZERO)),
        };
        sd.ping(Instant::now());
        let mut buf = [0u8; 64];
        let before = ALLOCATIONS.with(|n| n.get());
        for _ in 0..100 {
            sd.ping(Instant::now());
            assert_eq!(server.recv(&mut buf).unwrap(), PING.len());
        }
        let after = ALLOCATIONS.with(|n| n.get());
        assert_eq!(after - before, 0, "allocations in 100 pings");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn nothing_without_a_notify_socket() {
        let mut sd = Systemd { watchdog: None };
        assert_eq!(sd.next_ping(), None);
        sd.ping(Instant::now());
    }
}
