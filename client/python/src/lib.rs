//! `hatn_client._native`: the Python binding of the Rust crate `hatn-client`.
//!
//! Everything a Python planner or perception writer does goes through one
//! [`hatn_client::ThreadSafeClient`]: connecting, freshness, reconnecting and waiting are the
//! Rust client's, not a second implementation. The package `hatn_client` (the Python files
//! beside this crate) adds the numpy views and the names of the Python API.
//!
//! Frames are handed to Python as [`frame::Frame`] objects that own the received iceoryx2
//! sample and export its memory through the buffer protocol (read-only), so a numpy view of a
//! frame is the shared memory itself and keeps the sample alive for as long as it exists.

mod client;
mod frame;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::PyList;

use hatn_types::abi::{self, Value};
use iceoryx2::prelude::ZeroCopySend;

create_exception!(
    hatn_client,
    ClientError,
    PyException,
    "Why a call failed; str() is one line a user can act on."
);
create_exception!(
    hatn_client,
    Timeout,
    ClientError,
    "No hatnd answered on the prefix in time."
);
create_exception!(
    hatn_client,
    IncompatibleLayout,
    ClientError,
    "hatnd speaks another wire layout than this client."
);
create_exception!(
    hatn_client,
    InvalidPrefix,
    ClientError,
    "The service prefix has characters iceoryx2 service names cannot hold."
);
create_exception!(
    hatn_client,
    OtherUser,
    ClientError,
    "iceoryx2's shared memory belongs to another user (iceoryx2 0.10 lets only its owner use it)."
);
create_exception!(
    hatn_client,
    BrokenService,
    ClientError,
    "A service of the prefix exists but is half-created or corrupted."
);
create_exception!(
    hatn_client,
    TooManyFrames,
    ClientError,
    "More frames are held than hatnd lets a client borrow (2)."
);

/// The Python exception of a client error: its class by cause, its message the Rust error's
/// one line.
pub(crate) fn to_py(e: hatn_client::ClientError) -> PyErr {
    use hatn_client::ClientError as E;
    let line = e.to_string();
    match e {
        E::Timeout { .. } => Timeout::new_err(line),
        E::IncompatibleLayout { .. } => IncompatibleLayout::new_err(line),
        E::InvalidPrefix(_) => InvalidPrefix::new_err(line),
        E::OtherUser(_) => OtherUser::new_err(line),
        E::BrokenService { .. } => BrokenService::new_err(line),
        E::TooManyFrames => TooManyFrames::new_err(line),
        E::Ipc { .. } => ClientError::new_err(line),
    }
}

/// The wire types as rustc laid them out: `[(name, size, [(field, c_type, dims, offset)])]`,
/// each type after the types it contains (`c_type` names another one as `hatn_<name>`). The
/// package builds its numpy dtypes from it, so they cannot drift from the Rust layout.
#[pyfunction]
fn layout(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let out = PyList::empty(py);
    for s in abi::structs() {
        let fields = PyList::empty(py);
        for f in &s.fields {
            let mut dims = Vec::with_capacity(f.dims.len());
            for d in f.dims {
                let Some(n) = abi::dim_value(d) else {
                    return Err(ClientError::new_err(format!(
                        "hatn-types: dimension '{d}' of {}.{} is no count",
                        s.name, f.name
                    )));
                };
                dims.push(n);
            }
            fields.append((f.name, f.c_type, dims, f.offset))?;
        }
        out.append((s.name, s.size, fields))?;
    }
    Ok(out)
}

/// A frame type of the same shape as [`PredictionFrame`] and another iceoryx2 type name: what
/// a client built against another layout would open.
#[derive(Debug, ZeroCopySend)]
#[type_name("hatn.PredictionFrame.v999")]
#[repr(C)]
struct OtherLayoutFrame(hatn_types::PredictionFrame);

/// Opens `prefix`'s predictions as a client of another wire layout would (for the tests: it
/// raises `IncompatibleLayout`).
#[pyfunction]
fn _probe_other_layout(py: Python<'_>, prefix: String, timeout_s: f64) -> PyResult<()> {
    let config = hatn_client::ClientConfig {
        timeout: std::time::Duration::try_from_secs_f64(timeout_s.max(0.0))
            .map_err(|_| pyo3::exceptions::PyValueError::new_err("timeout_s must be finite"))?,
        ..hatn_client::ClientConfig::new(prefix)
    };
    py.detach(|| hatn_client::probe_predictions_as::<OtherLayoutFrame>(&config))
        .map_err(to_py)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // iceoryx2 warns on stderr of every process without a config file; a library keeps quiet
    // unless asked (IOX2_LOG_LEVEL), as the tools and the old Python client did.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    for c in abi::constants() {
        match c.value {
            Value::Count(n) => m.add(c.name, n)?,
            Value::U32(n) | Value::Bit(n) => m.add(c.name, n)?,
            // Through its shortest decimal form, so 0.1f32 reads 0.1 in Python, not 0.100000001.
            Value::F32(x) => m.add(c.name, x.to_string().parse::<f64>().unwrap_or(f64::from(x)))?,
            Value::Str(s) => m.add(c.name, s)?,
        }
    }
    m.add("ClientError", py.get_type::<ClientError>())?;
    m.add("Timeout", py.get_type::<Timeout>())?;
    m.add("IncompatibleLayout", py.get_type::<IncompatibleLayout>())?;
    m.add("InvalidPrefix", py.get_type::<InvalidPrefix>())?;
    m.add("OtherUser", py.get_type::<OtherUser>())?;
    m.add("BrokenService", py.get_type::<BrokenService>())?;
    m.add("TooManyFrames", py.get_type::<TooManyFrames>())?;
    m.add_function(wrap_pyfunction!(layout, m)?)?;
    m.add_function(wrap_pyfunction!(_probe_other_layout, m)?)?;
    m.add_function(wrap_pyfunction!(client::connect, m)?)?;
    m.add_class::<client::Client>()?;
    m.add_class::<frame::Frame>()?;
    m.add_class::<frame::Loan>()?;
    Ok(())
}
