//! The Python `Client`: one [`ThreadSafeClient`] behind a lock. Every call that takes the lock
//! releases the GIL first, so a thread blocked in `wait_next` stalls no other Python thread,
//! and the lock is never held by a thread that waits for the GIL (no deadlock).

use std::sync::Mutex;
use std::time::{Duration, Instant};

use hatn_client::{ClientConfig, ThreadSafeClient};
use hatn_types::PerceptionSnapshot;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::frame::{Frame, Loan};
use crate::{ClientError, to_py};

/// The longest stretch a wait spends without the GIL: Python runs signal handlers (a Ctrl-C's
/// KeyboardInterrupt) only while a thread holds it, so a wait checks for them this often.
const SIGNAL_SLICE: Duration = Duration::from_millis(50);

fn seconds(name: &str, s: f64) -> PyResult<Duration> {
    // Negative waits are no waits, as time.sleep-style callers expect; NaN and inf are errors.
    Duration::try_from_secs_f64(s.max(0.0)).map_err(|_| {
        PyValueError::new_err(format!(
            "{name} must be a finite number of seconds, not {s}"
        ))
    })
}

/// Connects to hatnd (the Rust `Client::connect`), waiting with the GIL released.
#[pyfunction]
#[pyo3(signature = (prefix, timeout_s, heartbeat_timeout_s, max_frame_age_s, max_lag_ticks,
    spin_for_frame_s, yield_after_send, expect_map))]
#[allow(clippy::too_many_arguments)] // one per ClientConfig field, passed by keyword
pub fn connect(
    py: Python<'_>,
    prefix: String,
    timeout_s: f64,
    heartbeat_timeout_s: f64,
    max_frame_age_s: f64,
    max_lag_ticks: u64,
    spin_for_frame_s: f64,
    yield_after_send: bool,
    expect_map: Option<u64>,
) -> PyResult<Client> {
    let config = ClientConfig {
        prefix,
        timeout: seconds("timeout_s", timeout_s)?,
        heartbeat_timeout: seconds("heartbeat_timeout_s", heartbeat_timeout_s)?,
        max_frame_age: seconds("max_frame_age_s", max_frame_age_s)?,
        max_lag_ticks,
        spin_for_frame: seconds("spin_for_frame_s", spin_for_frame_s)?,
        yield_after_publish: yield_after_send,
        expect_map,
    };
    let client = py
        .detach(|| ThreadSafeClient::connect_on(&config))
        .map_err(to_py)?;
    Ok(Client {
        inner: Mutex::new(Some(client)),
    })
}

/// A connection to hatnd (see the package's `Client`).
#[pyclass(module = "hatn_client._native", frozen)]
pub struct Client {
    /// `None` once closed.
    inner: Mutex<Option<ThreadSafeClient>>,
}

impl Client {
    /// Runs `f` on the client with the GIL released.
    fn with<T: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&mut ThreadSafeClient) -> Result<T, hatn_client::ClientError> + Send,
    ) -> PyResult<T> {
        let out = py.detach(|| {
            // A panic in another thread's call leaves a client whose state is still whole
            // (each call finishes its updates before it can fail), so it goes on being used.
            let mut guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
            guard.as_mut().map(f)
        });
        match out {
            Some(r) => r.map_err(to_py),
            None => Err(ClientError::new_err("the client is closed")),
        }
    }
}

#[pymethods]
impl Client {
    /// Waits up to `timeout_s` for a frame newer than the last one this call returned.
    fn wait_next(&self, py: Python<'_>, timeout_s: f64) -> PyResult<Option<Frame>> {
        let deadline = Instant::now() + seconds("timeout_s", timeout_s)?;
        loop {
            let slice = deadline
                .saturating_duration_since(Instant::now())
                .min(SIGNAL_SLICE);
            let got = self.with(py, |c| {
                let got = c.wait_next(slice)?.is_some();
                Ok(if got { c.share_held() } else { None })
            })?;
            if let Some(f) = got {
                return Ok(Some(Frame::new(f)));
            }
            // A handler that raises (KeyboardInterrupt) ends the wait; one that returns not.
            py.check_signals()?;
            if Instant::now() >= deadline {
                return Ok(None);
            }
        }
    }

    /// The newest frame, or None before the first one.
    fn latest(&self, py: Python<'_>) -> PyResult<Option<Frame>> {
        let got = self.with(py, |c| {
            let got = c.latest()?.is_some();
            Ok(if got { c.share_held() } else { None })
        })?;
        Ok(got.map(Frame::new))
    }

    /// The newest frame and the index of `track_id`'s entry in it, or None.
    fn get(&self, py: Python<'_>, track_id: u32) -> PyResult<Option<(Frame, usize)>> {
        let got = self.with(py, |c| {
            let got = c.latest()?.is_some();
            Ok(if got { c.share_held() } else { None })
        })?;
        Ok(got.and_then(|f| {
            let i = f.agents().iter().position(|a| a.track_id == track_id)?;
            Some((Frame::new(f), i))
        }))
    }

    fn daemon_alive(&self, py: Python<'_>) -> PyResult<bool> {
        self.with(py, |c| Ok(c.daemon_alive()))
    }

    /// `(map_id, projection)` of the daemon beating now, or None before its first heartbeat.
    fn map(&self, py: Python<'_>) -> PyResult<Option<(u64, u32)>> {
        self.with(py, |c| Ok(c.map()))
    }

    /// The newest heartbeat's fields (a copy), or None.
    fn last_heartbeat<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(h) = self.with(py, |c| Ok(c.last_heartbeat().copied()))? else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("layout_version", h.layout_version)?;
        d.set_item("pid", h.pid)?;
        d.set_item("instance", h.instance)?;
        d.set_item("seq", h.seq)?;
        d.set_item("stamp_ns", h.stamp_ns)?;
        d.set_item("ticks", h.ticks)?;
        d.set_item("rejected_snapshots", h.rejected_snapshots)?;
        d.set_item("rejected_agents", h.rejected_agents)?;
        d.set_item("last_source_seq", h.last_source_seq)?;
        d.set_item("skipped_snapshots", h.skipped_snapshots)?;
        d.set_item("duplicate_snapshots", h.duplicate_snapshots)?;
        d.set_item("tracked_agents", h.tracked_agents)?;
        d.set_item("projection", h.projection)?;
        d.set_item("map_id", h.map_id)?;
        Ok(Some(d))
    }

    /// `(frames_received, heartbeats_received, daemon_restarts, reconnects, frames_met_awake)`.
    fn stats(&self, py: Python<'_>) -> PyResult<(u64, u64, u64, u64, u64)> {
        let s = self.with(py, |c| Ok(c.stats()))?;
        Ok((
            s.frames_received,
            s.heartbeats_received,
            s.daemon_restarts,
            s.reconnects,
            s.frames_met_awake,
        ))
    }

    /// Loans an empty snapshot in shared memory.
    fn loan_snapshot(&self, py: Python<'_>, seq: u64, stamp_ns: u64) -> PyResult<Loan> {
        let loan = self.with(py, |c| c.loan_snapshot(seq, stamp_ns))?;
        Ok(Loan::new(loan))
    }

    /// Publishes a whole snapshot given as its bytes (`PerceptionSnapshot`'s layout), copied
    /// into a loaned sample; returns how many daemons received it.
    fn publish(&self, py: Python<'_>, snapshot: &[u8]) -> PyResult<usize> {
        let size = size_of::<PerceptionSnapshot>();
        if snapshot.len() != size {
            return Err(PyValueError::new_err(format!(
                "a PerceptionSnapshot has {size} bytes, not {}",
                snapshot.len()
            )));
        }
        self.with(py, |c| {
            let mut loan = c.loan_snapshot(0, 0)?;
            let dst: *mut PerceptionSnapshot = &mut *loan;
            // SAFETY: `snapshot` has exactly a PerceptionSnapshot's size, the loaned chunk is
            // a valid PerceptionSnapshot in another allocation, and every bit pattern of its
            // fields (integers and floats) is valid.
            unsafe {
                std::ptr::copy_nonoverlapping(snapshot.as_ptr(), dst.cast::<u8>(), size);
            }
            loan.send()
        })
    }

    /// Releases the held frame and every port.
    fn close(&self, py: Python<'_>) {
        py.detach(|| {
            let client = self.inner.lock().unwrap_or_else(|p| p.into_inner()).take();
            drop(client);
        });
    }
}
