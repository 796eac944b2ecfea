//! Frames held by their shared-memory sample, and snapshot loans, as Python objects.

use std::ffi::{c_int, c_void};
use std::sync::Mutex;

use hatn_client::{Freshness, SharedFrame, SnapshotLoan, StaleReason};
use hatn_types::{AgentState, PredictionFrame};
use iceoryx2::service::ipc_threadsafe;
use pyo3::exceptions::{PyBufferError, PyTypeError, PyValueError};
use pyo3::ffi;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{ClientError, to_py};

type Service = ipc_threadsafe::Service;

/// One frame, held in shared memory by its iceoryx2 sample until this object and every view
/// of it are gone. Its buffer (read-only) is the sample's payload itself: `numpy.frombuffer`
/// of it copies nothing, and the array keeps this object, so the sample, alive.
#[pyclass(module = "hatn_client._native", frozen)]
pub struct Frame {
    inner: SharedFrame<Service>,
}

impl Frame {
    pub(crate) fn new(inner: SharedFrame<Service>) -> Self {
        Self { inner }
    }

    fn payload(&self) -> &PredictionFrame {
        self.inner.frame()
    }
}

#[pymethods]
impl Frame {
    /// `(reason, detail)`: reason None when fresh, else the stale reason's name; detail the
    /// number behind it (seconds silent, the frame's instance, its age in seconds, the ticks
    /// it lags, or its map id).
    #[getter]
    fn freshness(&self) -> (Option<&'static str>, f64) {
        match self.inner.freshness() {
            Freshness::Fresh => (None, 0.0),
            Freshness::Stale(r) => match r {
                StaleReason::DaemonSilent { silent_for } => {
                    (Some("daemon_silent"), silent_for.as_secs_f64())
                }
                StaleReason::OtherInstance { frame_instance, .. } => {
                    (Some("other_instance"), frame_instance as f64)
                }
                StaleReason::TooOld { age } => (Some("too_old"), age.as_secs_f64()),
                StaleReason::Lagging { ticks } => (Some("lagging"), ticks as f64),
                StaleReason::OtherMap { frame_map, .. } => (Some("other_map"), frame_map as f64),
            },
        }
    }

    #[getter]
    fn is_fresh(&self) -> bool {
        self.inner.is_fresh()
    }

    /// Seconds since the daemon published the frame, when the daemon that wrote it beats.
    #[getter]
    fn age_s(&self) -> Option<f64> {
        self.inner.age().map(|a| a.as_secs_f64())
    }

    /// Where the frame lies in this process's mapping of the shared memory.
    #[getter]
    fn address(&self) -> usize {
        std::ptr::from_ref(self.payload()) as usize
    }

    #[getter]
    fn layout_version(&self) -> u32 {
        self.payload().layout_version
    }
    #[getter]
    fn len(&self) -> u32 {
        self.payload().len
    }
    #[getter]
    fn seq(&self) -> u64 {
        self.payload().seq
    }
    #[getter]
    fn source_seq(&self) -> u64 {
        self.payload().source_seq
    }
    #[getter]
    fn stamp_ns(&self) -> u64 {
        self.payload().stamp_ns
    }
    #[getter]
    fn compute_ns(&self) -> u64 {
        self.payload().compute_ns
    }
    #[getter]
    fn flags(&self) -> u32 {
        self.payload().flags
    }
    #[getter]
    fn rejected_agents(&self) -> u32 {
        self.payload().rejected_agents
    }
    #[getter]
    fn instance(&self) -> u64 {
        self.payload().instance
    }
    #[getter]
    fn published_ns(&self) -> u64 {
        self.payload().published_ns
    }
    #[getter]
    fn input_wait_ns(&self) -> u64 {
        self.payload().input_wait_ns
    }
    #[getter]
    fn map_id(&self) -> u64 {
        self.payload().map_id
    }

    /// The read-only buffer of the whole `PredictionFrame`, bytes as `B`.
    unsafe fn __getbuffer__(
        slf: Bound<'_, Self>,
        view: *mut ffi::Py_buffer,
        flags: c_int,
    ) -> PyResult<()> {
        if view.is_null() {
            return Err(PyBufferError::new_err("no buffer view to fill"));
        }
        if flags & ffi::PyBUF_WRITABLE == ffi::PyBUF_WRITABLE {
            return Err(PyBufferError::new_err(
                "a frame is read-only: it is hatnd's shared memory",
            ));
        }
        let ptr = std::ptr::from_ref(slf.get().payload());
        // SAFETY: `view` is the non-null Py_buffer Python passes in to be filled. The data
        // stays valid while the view exists: the view holds `obj`, a reference to this
        // object, which holds the sample. `shape`/`strides` point into the view itself, as
        // the buffer protocol allows, and the format is a static string never freed.
        unsafe {
            (*view).buf = ptr.cast_mut().cast::<c_void>();
            (*view).len = size_of::<PredictionFrame>() as isize;
            (*view).readonly = 1;
            (*view).itemsize = 1;
            (*view).format = if flags & ffi::PyBUF_FORMAT == ffi::PyBUF_FORMAT {
                c"B".as_ptr().cast_mut()
            } else {
                std::ptr::null_mut()
            };
            (*view).ndim = 1;
            (*view).shape = if flags & ffi::PyBUF_ND == ffi::PyBUF_ND {
                &raw mut (*view).len
            } else {
                std::ptr::null_mut()
            };
            (*view).strides = if flags & ffi::PyBUF_STRIDES == ffi::PyBUF_STRIDES {
                &raw mut (*view).itemsize
            } else {
                std::ptr::null_mut()
            };
            (*view).suboffsets = std::ptr::null_mut();
            (*view).internal = std::ptr::null_mut();
            (*view).obj = slf.into_any().into_ptr();
        }
        Ok(())
    }

    unsafe fn __releasebuffer__(&self, _view: *mut ffi::Py_buffer) {
        // Nothing to free: the format is static and `obj` is released by Python.
    }
}

/// A perception snapshot loaned in shared memory (see the package's `SnapshotLoan`).
#[pyclass(module = "hatn_client._native", frozen)]
pub struct Loan {
    /// `None` once sent.
    inner: Mutex<Option<SnapshotLoan<Service>>>,
}

impl Loan {
    pub(crate) fn new(loan: SnapshotLoan<Service>) -> Self {
        Self {
            inner: Mutex::new(Some(loan)),
        }
    }
}

/// An AgentState from keyword fields (the others zero).
fn agent_from(fields: Option<&Bound<'_, PyDict>>) -> PyResult<AgentState> {
    let mut a = AgentState::default();
    let Some(fields) = fields else {
        return Ok(a);
    };
    for (k, v) in fields.iter() {
        let name: String = k.extract()?;
        match name.as_str() {
            "track_id" => a.track_id = v.extract()?,
            "kind" => a.kind = v.extract()?,
            "x" => a.x = v.extract()?,
            "y" => a.y = v.extract()?,
            "vx" => a.vx = v.extract()?,
            "vy" => a.vy = v.extract()?,
            "yaw" => a.yaw = v.extract()?,
            "length" => a.length = v.extract()?,
            "width" => a.width = v.extract()?,
            other => {
                return Err(PyTypeError::new_err(format!(
                    "AgentState has no field '{other}' (track_id, kind, x, y, vx, vy, yaw, length, width)"
                )));
            }
        }
    }
    Ok(a)
}

/// An AgentState from its bytes (the wire layout).
fn agent_from_bytes(bytes: &[u8]) -> PyResult<AgentState> {
    let size = size_of::<AgentState>();
    if bytes.len() != size {
        return Err(PyValueError::new_err(format!(
            "an AgentState has {size} bytes, not {}",
            bytes.len()
        )));
    }
    let mut a = AgentState::default();
    // SAFETY: exactly an AgentState's size, into a valid AgentState in another allocation;
    // every bit pattern of its fields (integers, floats, reserved bytes) is valid.
    unsafe {
        std::ptr::copy_nonoverlapping(
            bytes.as_ptr(),
            std::ptr::from_mut(&mut a).cast::<u8>(),
            size,
        );
    }
    Ok(a)
}

#[pymethods]
impl Loan {
    /// Appends one agent, given as its bytes or as keyword fields; False when full.
    #[pyo3(signature = (agent=None, **fields))]
    fn push(&self, agent: Option<&[u8]>, fields: Option<&Bound<'_, PyDict>>) -> PyResult<bool> {
        let a = match agent {
            Some(bytes) => agent_from_bytes(bytes)?,
            None => agent_from(fields)?,
        };
        let mut guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        match guard.as_mut() {
            Some(loan) => Ok(loan.push(a)),
            None => Err(ClientError::new_err("snapshot already sent")),
        }
    }

    /// How many agents the snapshot holds.
    #[getter]
    fn len(&self) -> usize {
        let guard = self.inner.lock().unwrap_or_else(|p| p.into_inner());
        guard.as_ref().map_or(0, |l| l.agents().len())
    }

    /// Publishes the snapshot and wakes the daemon; returns how many daemons received it.
    fn send(&self, py: Python<'_>) -> PyResult<usize> {
        let loan = self.inner.lock().unwrap_or_else(|p| p.into_inner()).take();
        let Some(loan) = loan else {
            return Err(ClientError::new_err("snapshot already sent"));
        };
        // Without the GIL: sending may yield the CPU to the daemon.
        py.detach(|| loan.send()).map_err(to_py)
    }
}
