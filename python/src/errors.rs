//! The package's exceptions, made from the core's structured errors (never from their text).

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

create_exception!(
    _igc,
    ScenarioError,
    PyValueError,
    "A scenario that cannot be read or breaks a rule. Attributes: `file` (str), `line` (int or \
     None), `key` (dotted key such as `vehicle.mass`, or None) and `message` (what is wrong)."
);

create_exception!(
    _igc,
    FlightDiverged,
    PyRuntimeError,
    "A flight whose state stopped being finite. Attributes: `t` (s), `p` (m) and `v` (m/s), \
     the last finite state's."
);

/// A `ScenarioError` carrying the core's file, line and key.
pub fn scenario_error(py: Python<'_>, e: &igc::scenario::ScenarioError) -> PyErr {
    let err = ScenarioError::new_err(e.to_string());
    let value = err.value(py);
    // Setting attributes on a fresh exception instance cannot fail short of memory exhaustion;
    // the error itself is still raised then, without them.
    let _ = value.setattr("file", e.file.display().to_string());
    let _ = value.setattr("line", e.line);
    let _ = value.setattr("key", e.key.clone());
    let _ = value.setattr("message", e.message.clone());
    err
}

/// A `FlightDiverged` from the simulation's report.
pub fn diverged(py: Python<'_>, d: &igc::sim::Diverged) -> PyErr {
    let err = FlightDiverged::new_err(d.to_string());
    let value = err.value(py);
    let _ = value.setattr("t", d.t);
    let _ = value.setattr("p", d.p.to_vec());
    let _ = value.setattr("v", d.v.to_vec());
    err
}
