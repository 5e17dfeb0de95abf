//! `igc.Scenario`: a checked scenario, its keys changed from Python, flown in-process, and the
//! field, the closest curve point and the obstacles evaluated at arrays of points.

use crate::errors::{diverged, scenario_error};
use crate::field::{self, Points};
use crate::keys;
use crate::laws::{Controller, Guidance, InnerLoop, OuterLoop, State};
use igc::log::{Layout, LogRow};
use igc::scenario::{Scenario, ScenarioError, ScenarioSpec};
use igc::sim::Simulation;
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// A flight's column names, its arrays (one per column) and its wall time, s.
type FlightColumns<'py> = (Vec<&'static str>, Vec<Bound<'py, PyAny>>, f64);

/// The log columns that hold integers (`mode`, `failsafe`, `sat`): `uint8` arrays.
pub const INTEGER_COLUMNS: [&str; 3] = ["mode", "failsafe", "sat"];

/// A checked scenario file (`scenarios/*.toml`): the curve, obstacles and vehicle built, every
/// rule of the file format checked.
///
/// `Scenario(path)` reads and checks a file; `Scenario.from_str(text)` checks text. A file
/// that cannot be read or breaks a rule raises `ScenarioError` with its `file`, `line` and
/// `key`. `set(key, value)` changes one key (`"vehicle.mass"`, `"obstacle[0].radius"`) and
/// checks the scenario again.
#[pyclass(module = "igc._igc", name = "Scenario", frozen)]
pub struct PyScenario {
    pub sc: Scenario,
    /// The file's TOML document, with every key set since: what `set` changes.
    doc: toml::Table,
    path: PathBuf,
    /// The bits of the last time `field_at` found the curve defined at (a loop over points at
    /// one time checks it once, as `field` does).
    defined_at: AtomicU64,
}

impl PyScenario {
    fn from_text(py: Python<'_>, text: &str, path: &Path) -> PyResult<PyScenario> {
        let sc = Scenario::from_str_at(text, path).map_err(|e| scenario_error(py, &e))?;
        // The text parsed as a scenario, so it is a TOML table.
        let doc = text
            .parse::<toml::Table>()
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(PyScenario {
            sc,
            doc,
            path: path.to_path_buf(),
            defined_at: AtomicU64::new(f64::NAN.to_bits()),
        })
    }

    /// The scenario of `doc` (keys changed from Python): errors name the file and the key (no
    /// line: the value is not in the file).
    fn from_doc(py: Python<'_>, doc: toml::Table, path: &Path, key: &str) -> PyResult<Self> {
        let error = |key: String, message: String| {
            scenario_error(
                py,
                &ScenarioError {
                    file: path.to_path_buf(),
                    line: None,
                    key: Some(key),
                    message,
                },
            )
        };
        let spec: ScenarioSpec = toml::Value::Table(doc.clone())
            .try_into()
            .map_err(|e: toml::de::Error| error(key.to_string(), e.message().trim().into()))?;
        let sc = Scenario::from_spec(spec).map_err(|inv| error(inv.key, inv.message))?;
        Ok(PyScenario {
            sc,
            doc,
            path: path.to_path_buf(),
            defined_at: AtomicU64::new(f64::NAN.to_bits()),
        })
    }
}

#[pymethods]
impl PyScenario {
    /// Reads and checks the scenario file at `path`.
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path).map_err(|e| {
            scenario_error(
                py,
                &ScenarioError {
                    file: path.clone(),
                    line: None,
                    key: None,
                    message: format!("cannot read: {e}"),
                },
            )
        })?;
        Self::from_text(py, &text, &path)
    }

    /// Checks scenario text; `path` names it in errors.
    #[staticmethod]
    #[pyo3(signature = (text, path = "<string>".into()))]
    fn from_str(py: Python<'_>, text: &str, path: PathBuf) -> PyResult<Self> {
        Self::from_text(py, text, &path)
    }

    /// A copy with the scenario keys of `changes` set (`{"vehicle.mass": 0.8, "gains.k_p":
    /// 0.2}`), checked again: a value that breaks a rule raises `ScenarioError` naming the key.
    fn with_keys(&self, py: Python<'_>, changes: &Bound<'_, PyDict>) -> PyResult<Self> {
        let mut doc = self.doc.clone();
        let mut last = String::new();
        for (k, v) in changes.iter() {
            let key: String = k.extract()?;
            keys::set(&mut doc, &key, keys::to_toml(&v)?)?;
            last = key;
        }
        Self::from_doc(py, doc, &self.path, &last)
    }

    /// A copy with one scenario key set (see `with_keys`).
    fn with_key(&self, py: Python<'_>, key: &str, value: &Bound<'_, PyAny>) -> PyResult<Self> {
        let mut doc = self.doc.clone();
        keys::set(&mut doc, key, keys::to_toml(value)?)?;
        Self::from_doc(py, doc, &self.path, key)
    }

    /// The scenario as TOML text (the file's keys with every change made since).
    fn to_toml(&self) -> String {
        toml::to_string(&self.doc).unwrap_or_default()
    }

    /// The file the scenario came from (`<string>` for text).
    #[getter]
    fn path(&self) -> String {
        self.path.display().to_string()
    }

    /// The file's `description`.
    #[getter]
    fn description(&self) -> &str {
        &self.sc.description
    }

    /// Simulated time of a flight, s.
    #[getter]
    fn duration(&self) -> f64 {
        self.sc.duration
    }

    /// Plant (and inner loop) rate, Hz.
    #[getter]
    fn plant_hz(&self) -> f64 {
        self.sc.rates.plant_hz
    }

    /// Guidance and outer loop rate, Hz.
    #[getter]
    fn outer_hz(&self) -> f64 {
        self.sc.rates.plant_hz / self.sc.rates.outer_divider() as f64
    }

    /// The controller's vehicle mass, kg.
    #[getter]
    fn mass(&self) -> f64 {
        self.sc.vehicle.built().mass
    }

    /// Gravity, m/s^2.
    #[getter]
    fn g(&self) -> f64 {
        self.sc.vehicle.built().g
    }

    /// `"torque"` or `"rate"` (`control.mode`).
    #[getter]
    fn control_mode(&self) -> &'static str {
        match self.sc.control.mode {
            igc::scenario::InputMode::Torque => "torque",
            igc::scenario::InputMode::Rate => "rate",
        }
    }

    /// Number of rotors of the controller's vehicle (None without a rotor model).
    #[getter]
    fn rotor_count(&self) -> Option<usize> {
        self.sc.vehicle.built().rotors.as_ref().map(|r| r.count())
    }

    /// The start `[initial]`: a `State` at t = 0.
    fn initial_state(&self) -> State {
        State::from(igc::plant::PlantState::from_scenario(&self.sc))
    }

    /// The columns of this scenario's `log.csv`, in order.
    #[getter]
    fn log_columns(&self) -> Vec<&'static str> {
        Layout::from_scenario(&self.sc).header()
    }

    /// Flies the scenario in-process (`igc sim`'s closed loop, without its files), the GIL
    /// released. Returns `(columns, arrays, wall_s)`: every `log.csv` column as a numpy array
    /// (float64; `uint8` for mode, failsafe, sat), the same numbers `igc sim` writes. Raises
    /// `FlightDiverged` when the state stops being finite. `igc.fly` wraps it in a `Flight`.
    #[pyo3(signature = (duration = None))]
    fn fly_columns<'py>(
        &self,
        py: Python<'py>,
        duration: Option<f64>,
    ) -> PyResult<FlightColumns<'py>> {
        let mut sc = self.sc.clone();
        if let Some(d) = duration {
            sc.set_duration(d)
                .map_err(|e| PyValueError::new_err(format!("duration {d}: {}", e.message)))?;
        }
        let layout = Layout::from_scenario(&sc);
        let names = layout.header();
        let (columns, wall_s) = py
            .detach(|| fly(&sc, &layout))
            .map_err(|d| diverged(py, &d))?;
        let arrays = names
            .iter()
            .zip(columns)
            .map(|(name, col)| {
                if INTEGER_COLUMNS.contains(name) {
                    let ints: Vec<u8> = col.iter().map(|&x| x as u8).collect();
                    PyArray1::from_vec(py, ints).into_any()
                } else {
                    PyArray1::from_vec(py, col).into_any()
                }
            })
            .collect();
        Ok((names, arrays, wall_s))
    }

    /// The field at `points` (shape (N, 3), m) and times `t` (s: one number, or shape (N,)),
    /// the GIL released: a dict of `F` (N, 3) m/s, `dist` (N,) m (`|D|`), `r_star` (N, 3) m,
    /// `s_star` (N,), `mode` (N,) uint8 (0 follow, 1 blend, 2 avoid), `obs_dist` (N,) m (inf
    /// without obstacles). Each point gets the stateless evaluation `field_at` makes (global
    /// closest point, fresh circulation choice), the same bits; the curve's samples are
    /// evaluated once per run of equal times.
    fn field<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        t: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let pts = Points::new(&self.sc, &points, t)?;
        let out = py.detach(|| field::field(&self.sc, &pts));
        out.into_dict(py)
    }

    /// The field at one point `p` (3 numbers, m) and time `t` (s): the scalar path of `field`,
    /// a dict of the same keys with plain floats and lists.
    fn field_at<'py>(&self, py: Python<'py>, p: [f64; 3], t: f64) -> PyResult<Bound<'py, PyDict>> {
        if self.defined_at.load(Ordering::Relaxed) != t.to_bits() {
            field::check_time(&self.sc, t, 0)?;
            self.defined_at.store(t.to_bits(), Ordering::Relaxed);
        }
        field::check_coordinates(p, t, 0)?;
        field::field_at(&self.sc, p, t).into_point_dict(py)
    }

    /// The closest curve point to each of `points` (N, 3) at times `t`: a dict of `s` (N,),
    /// `r` (N, 3) m and `dist` (N,) m. The global search of the field (eq. 9).
    fn closest<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        t: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let pts = Points::new(&self.sc, &points, t)?;
        let out = py.detach(|| field::closest(&self.sc, &pts));
        out.into_dict(py)
    }

    /// The nearest obstacle surface to each of `points` (N, 3) at times `t`: a dict of
    /// `distance` (N,) m (0 inside a solid; inf without obstacles), `index` (N,) int64 (-1
    /// without obstacles), `point` (N, 3) m (the nearest surface point), `inside` (N,) bool.
    fn obstacles<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        t: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let pts = Points::new(&self.sc, &points, t)?;
        let out = py.detach(|| field::obstacles(&self.sc, &pts));
        out.into_dict(py)
    }

    /// The guidance law (the field with its closest-point tracker and derivatives) of this
    /// scenario, to step by hand.
    fn guidance(&self) -> Guidance {
        Guidance::from_scenario(&self.sc)
    }

    /// The outer loop (steps 1-2) of this scenario, to step by hand.
    fn outer_loop(&self) -> OuterLoop {
        OuterLoop::from_scenario(&self.sc)
    }

    /// The inner loop (steps 3-4) of this scenario, to step by hand.
    fn inner_loop(&self) -> InnerLoop {
        InnerLoop::from_scenario(&self.sc)
    }

    /// Guidance, outer and inner loop chained at this scenario's rates (see `Controller`).
    fn controller(&self) -> Controller {
        Controller::from_scenario(&self.sc)
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario({:?}: {:?}, {} s)",
            self.path.display().to_string(),
            self.sc.description,
            self.sc.duration
        )
    }
}

/// Flies `sc`, every log row's values by column; the wall time of the flight, s.
fn fly(sc: &Scenario, layout: &Layout) -> Result<(Vec<Vec<f64>>, f64), igc::sim::Diverged> {
    let schedule = igc::schedule::Schedule::from_scenario(sc);
    let rows_due = (schedule.steps / schedule.log_every + 1) as usize;
    let mut columns: Vec<Vec<f64>> = (0..layout.len())
        .map(|_| Vec::with_capacity(rows_due))
        .collect();
    let started = Instant::now();
    let mut sim = Simulation::from_scenario(sc);
    let push = |row: &LogRow, columns: &mut Vec<Vec<f64>>| {
        let mut k = 0;
        row.for_each_value(layout, |x| {
            columns[k].push(x);
            k += 1;
        });
    };
    while !sim.done() {
        if let Some(row) = sim.step() {
            push(&row, &mut columns);
        }
        if let Some(d) = sim.diverged() {
            return Err(d);
        }
    }
    Ok((columns, started.elapsed().as_secs_f64()))
}
