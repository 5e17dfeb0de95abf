//! `igc._igc`: igc-core from Python. The scenario (module `scenario`), the flight and the field
//! at arrays of points, the laws stepped by hand (`laws`) and the whole controller chain
//! (`laws::Controller`, what `igc.rotorpy` drives), and sweeps (`sweep`). Every call that runs
//! Rust over many points or steps releases the GIL; arrays come in and go out as numpy arrays.

use pyo3::prelude::*;

mod errors;
mod field;
mod keys;
mod laws;
mod scenario;
mod sweep;

#[pymodule]
fn _igc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ScenarioError", py.get_type::<errors::ScenarioError>())?;
    m.add("FlightDiverged", py.get_type::<errors::FlightDiverged>())?;
    m.add_class::<scenario::PyScenario>()?;
    m.add_class::<laws::State>()?;
    m.add_class::<laws::FieldSample>()?;
    m.add_class::<laws::Setpoint>()?;
    m.add_class::<laws::Guidance>()?;
    m.add_class::<laws::OuterLoop>()?;
    m.add_class::<laws::InnerLoop>()?;
    m.add_class::<laws::Controller>()?;
    m.add_function(wrap_pyfunction!(sweep::sweep_table, m)?)?;
    m.add("LOG_INTEGER_COLUMNS", scenario::INTEGER_COLUMNS.to_vec())?;
    Ok(())
}
