//! The paper's laws stepped by hand from numpy state: the guidance (field and derivatives),
//! the outer loop (steps 1-2) and the inner loop (steps 3-4), and [`Controller`], the three
//! chained at a scenario's rates with the rotor mix (what `igc.rotorpy` flies).

use igc::control;
use igc::field;
use igc::plant::{Actuation, PlantState};
use igc::rotors::RotorModel;
use igc::scenario::Scenario;
use igc::schedule::Schedule;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn vec3<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

fn quat_wxyz<'py>(py: Python<'py>, o: &UnitQuaternion<f64>) -> Bound<'py, PyArray1<f64>> {
    let q = o.quaternion();
    PyArray1::from_slice(py, &[q.w, q.i, q.j, q.k])
}

/// A unit quaternion from `[w, x, y, z]`; a zero or non-finite one is refused.
fn unit_quaternion(q: [f64; 4]) -> PyResult<UnitQuaternion<f64>> {
    let [w, x, y, z] = q;
    let raw = Quaternion::new(w, x, y, z);
    let norm = raw.norm();
    if !(norm.is_finite() && norm > 0.0) {
        return Err(PyValueError::new_err(format!(
            "q = {q:?}: not a rotation (its norm is {norm})"
        )));
    }
    Ok(UnitQuaternion::from_quaternion(raw))
}

/// The vehicle's state: time `t` (s), position `p` (m), velocity `v` (m/s), orientation `q`
/// (`[w, x, y, z]`, body FLU to world, z up) and angular velocity `omega_world` (rad/s, world
/// frame). `State.from_body_rates` takes the body-frame rates gyros (and RotorPy) give.
#[pyclass(module = "igc._igc", frozen)]
#[derive(Clone, Copy)]
pub struct State {
    pub x: PlantState,
}

impl From<PlantState> for State {
    fn from(x: PlantState) -> State {
        State { x }
    }
}

#[pymethods]
impl State {
    #[new]
    #[pyo3(signature = (t, p, v, q, omega_world))]
    fn new(t: f64, p: [f64; 3], v: [f64; 3], q: [f64; 4], omega_world: [f64; 3]) -> PyResult<Self> {
        Ok(State {
            x: PlantState {
                t,
                p: p.into(),
                v: v.into(),
                o: unit_quaternion(q)?,
                omega_world: omega_world.into(),
                rotor_forces: Default::default(),
            },
        })
    }

    /// A state from body-frame angular velocity `omega_body` (rad/s, FLU).
    #[staticmethod]
    fn from_body_rates(
        t: f64,
        p: [f64; 3],
        v: [f64; 3],
        q: [f64; 4],
        omega_body: [f64; 3],
    ) -> PyResult<Self> {
        let o = unit_quaternion(q)?;
        let omega_world = o.transform_vector(&Vector3::from(omega_body));
        Self::new(t, p, v, q, omega_world.into())
    }

    /// s
    #[getter]
    fn t(&self) -> f64 {
        self.x.t
    }
    /// Position, m (3,).
    #[getter]
    fn p<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.x.p)
    }
    /// Velocity, m/s (3,).
    #[getter]
    fn v<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.x.v)
    }
    /// Orientation `[w, x, y, z]`, body to world (4,).
    #[getter]
    fn q<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        quat_wxyz(py, &self.x.o)
    }
    /// Angular velocity, world frame, rad/s (3,).
    #[getter]
    fn omega_world<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.x.omega_world)
    }
    fn __repr__(&self) -> String {
        format!(
            "State(t={}, p={:?}, v={:?})",
            self.x.t,
            <[f64; 3]>::from(self.x.p),
            <[f64; 3]>::from(self.x.v)
        )
    }
}

/// One guidance step's output: the field `F` (m/s) at the state, its derivatives, the closest
/// curve point and the mode. What the outer loop takes.
#[pyclass(module = "igc._igc", frozen)]
#[derive(Clone, Copy)]
pub struct FieldSample {
    pub s: field::FieldSample,
}

#[pymethods]
impl FieldSample {
    /// s
    #[getter]
    fn t(&self) -> f64 {
        self.s.t
    }
    /// The field, m/s (3,).
    #[getter(F)]
    fn f<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.s.f)
    }
    /// `dF/dp`, 1/s (3, 3).
    #[getter]
    fn df_dp<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let m = self.s.df_dp;
        let rows: Vec<f64> = (0..3)
            .flat_map(|i| (0..3).map(move |j| m[(i, j)]))
            .collect();
        PyArray1::from_vec(py, rows).reshape([3, 3])
    }
    /// `dF/dt`, m/s^2 (3,).
    #[getter]
    fn df_dt<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.s.df_dt)
    }
    /// `D = p - r*`, m (3,).
    #[getter]
    fn d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.s.d)
    }
    /// The closest curve point `r*`, m (3,).
    #[getter]
    fn r_star<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.s.r_star)
    }
    /// Its curve parameter `s*`.
    #[getter]
    fn s_star(&self) -> f64 {
        self.s.s_star
    }
    /// 0 follow, 1 blend, 2 avoid.
    #[getter]
    fn mode(&self) -> u8 {
        self.s.mode as u8
    }
    /// Distance to the nearest obstacle surface, m (inf without obstacles).
    #[getter]
    fn obs_dist(&self) -> f64 {
        self.s.obs_dist
    }
}

/// One outer step's output: the thrust and attitude the inner loop tracks.
#[pyclass(module = "igc._igc", frozen)]
#[derive(Clone, Copy)]
pub struct Setpoint {
    pub sp: control::Setpoint,
}

#[pymethods]
impl Setpoint {
    /// The state's time, s.
    #[getter]
    fn t(&self) -> f64 {
        self.sp.t
    }
    /// Collective thrust, N.
    #[getter]
    fn thrust(&self) -> f64 {
        self.sp.thrust
    }
    /// Desired orientation `[w, x, y, z]` (4,).
    #[getter]
    fn q_d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        quat_wxyz(py, &self.sp.o_d)
    }
    /// Desired angular velocity, world frame, rad/s (3,).
    #[getter]
    fn omega_d<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.omega_d)
    }
    /// Its derivative, rad/s^2 (3,).
    #[getter]
    fn omega_d_dot<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.omega_d_dot)
    }
    /// The acceleration asked for (gravity compensated), m/s^2 (3,).
    #[getter]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.a)
    }
    /// `z_p = D`, m (3,).
    #[getter]
    fn z_p<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.z_p)
    }
    /// `z_v = v - F`, m/s (3,).
    #[getter]
    fn z_v<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.z_v)
    }
    /// The velocity error's integral `z_vI`, m (3,).
    #[getter]
    fn z_vi<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.sp.z_vi)
    }
    /// `V_{p,v}`.
    #[getter]
    fn v_pv(&self) -> f64 {
        self.sp.v_pv
    }
}

/// The guidance law: the scenario's field with its closest-point tracker (warm-started from
/// the previous step), obstacle circulation, and the derivatives (in closed form following the
/// curve, by central differences near an obstacle).
#[pyclass(module = "igc._igc")]
pub struct Guidance {
    law: field::Guidance,
}

impl Guidance {
    pub fn from_scenario(sc: &Scenario) -> Guidance {
        Guidance {
            law: field::Guidance::new(field::VectorField::from_scenario(sc)),
        }
    }
}

#[pymethods]
impl Guidance {
    /// One guidance step at `state`'s position and time.
    fn step(&mut self, state: &State) -> FieldSample {
        FieldSample {
            s: self.law.step(&state.x.p, state.x.t),
        }
    }
}

/// The outer loop (the paper's steps 1-2, velocity with integral action): thrust and attitude
/// from the state and the field.
#[pyclass(module = "igc._igc")]
pub struct OuterLoop {
    law: control::OuterLoop,
}

impl OuterLoop {
    pub fn from_scenario(sc: &Scenario) -> OuterLoop {
        OuterLoop {
            law: control::OuterLoop::from_scenario(sc),
        }
    }
}

#[pymethods]
impl OuterLoop {
    /// One outer step at `state` with the guidance's `sample`; `dt` is the outer period, s
    /// (the step's integral advances by it).
    fn step(&mut self, state: &State, sample: &FieldSample, dt: f64) -> Setpoint {
        Setpoint {
            sp: self.law.step(&state.x, &sample.s, dt),
        }
    }

    /// The velocity error's integral `z_vI`, m (3,).
    #[getter]
    fn z_vi<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3(py, &self.law.z_vi())
    }
}

/// The inner loop (the paper's steps 3-4, attitude and angular velocity with integral action):
/// torque (torque mode) or body rates (rate mode) from the state and the latest setpoint.
#[pyclass(module = "igc._igc")]
pub struct InnerLoop {
    law: control::InnerLoop,
}

impl InnerLoop {
    pub fn from_scenario(sc: &Scenario) -> InnerLoop {
        InnerLoop {
            law: control::InnerLoop::from_scenario(sc),
        }
    }
}

#[pymethods]
impl InnerLoop {
    /// One inner step at `state` with `setpoint`; `dt` is the inner period, s. A dict of
    /// `thrust` (N), `torque_world` (3,) N m (zeros in rate mode), `omega_body` (3,) rad/s
    /// (the body-rate command; None in torque mode), `z_o`, `z_w`, `z_wi` (3,) and `v_ow`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        state: &State,
        setpoint: &Setpoint,
        dt: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let out = self.law.step(&state.x, &setpoint.sp, dt);
        let d = PyDict::new(py);
        d.set_item("thrust", out.actuation.thrust())?;
        d.set_item("torque_world", vec3(py, &out.torque_world))?;
        match out.actuation {
            Actuation::Rate { omega_body, .. } => {
                d.set_item("omega_body", vec3(py, &omega_body))?
            }
            Actuation::Torque { .. } => d.set_item("omega_body", py.None())?,
        }
        d.set_item("z_o", vec3(py, &out.z_o))?;
        d.set_item("z_w", vec3(py, &out.z_w))?;
        d.set_item("z_wi", vec3(py, &out.z_wi))?;
        d.set_item("v_ow", out.v_ow)?;
        Ok(d)
    }
}

/// Guidance, outer and inner loop chained as the process set runs them: the inner loop at
/// every `update`, guidance and outer loop at the scenario's outer rate (every `update` at or
/// past the next outer tick), the inner loop always on the latest setpoint. In torque mode the
/// command is also mixed to rotor forces through the scenario's rotor geometry (PX4's
/// desaturation at the rotors' limits).
#[pyclass(module = "igc._igc")]
pub struct Controller {
    guidance: field::Guidance,
    outer: control::OuterLoop,
    inner: control::InnerLoop,
    rotors: Option<RotorModel>,
    dt_outer: f64,
    dt_plant: f64,
    next_outer_t: f64,
    last_t: Option<f64>,
    setpoint: Option<control::Setpoint>,
    sample: Option<field::FieldSample>,
}

impl Controller {
    pub fn from_scenario(sc: &Scenario) -> Controller {
        Controller {
            guidance: field::Guidance::new(field::VectorField::from_scenario(sc)),
            outer: control::OuterLoop::from_scenario(sc),
            inner: control::InnerLoop::from_scenario(sc),
            rotors: sc.vehicle.built().rotors.clone(),
            dt_outer: Schedule::from_scenario(sc).dt_outer(),
            dt_plant: Schedule::from_scenario(sc).dt,
            next_outer_t: f64::NEG_INFINITY,
            last_t: None,
            setpoint: None,
            sample: None,
        }
    }

    /// The outer tick due at `t` (a tenth of a period early counts: times come in as sums).
    fn outer_due(&self, t: f64) -> bool {
        t >= self.next_outer_t - 0.1 * self.dt_outer
    }
}

#[pymethods]
impl Controller {
    /// One control step at `state`. A dict of `thrust` (N), `torque_body` and `torque_world`
    /// (3,) N m (zeros in rate mode), `omega_body` (3,) rad/s (the rate command; None in torque
    /// mode), `rotor_forces` (rotors,) N (None without a rotor model or in rate mode), `sat`
    /// (what the mix gave up, the `sat` bits of `log.csv`), `dist` (`|D|`, m, the last
    /// guidance step's), `mode`, `F` (3,) and `r_star` (3,). Time must not go back.
    fn update<'py>(&mut self, py: Python<'py>, state: &State) -> PyResult<Bound<'py, PyDict>> {
        let x = state.x;
        // The inner integral advances by the time since the previous update (the plant period
        // before the first).
        let dt = match self.last_t {
            Some(last) if x.t >= last => x.t - last,
            Some(last) => {
                return Err(PyValueError::new_err(format!(
                    "state.t = {} s: before the previous update's {last} s",
                    x.t
                )))
            }
            None => self.dt_plant,
        };
        self.last_t = Some(x.t);
        if self.outer_due(x.t) || self.setpoint.is_none() {
            let sample = self.guidance.step(&x.p, x.t);
            self.setpoint = Some(self.outer.step(&x, &sample, self.dt_outer));
            self.sample = Some(sample);
            self.next_outer_t = if self.next_outer_t.is_finite() {
                self.next_outer_t + self.dt_outer
            } else {
                x.t + self.dt_outer
            };
        }
        let (sp, sample) = match (self.setpoint, self.sample) {
            (Some(sp), Some(sample)) => (sp, sample),
            _ => unreachable!("set above on the first update"),
        };
        let out = self.inner.step(&x, &sp, dt);
        let d = PyDict::new(py);
        d.set_item("thrust", out.actuation.thrust())?;
        let torque_body = x.o.inverse_transform_vector(&out.torque_world);
        d.set_item("torque_world", vec3(py, &out.torque_world))?;
        d.set_item("torque_body", vec3(py, &torque_body))?;
        match (out.actuation, &self.rotors) {
            (Actuation::Rate { omega_body, .. }, _) => {
                d.set_item("omega_body", vec3(py, &omega_body))?;
                d.set_item("rotor_forces", py.None())?;
                d.set_item("sat", 0u8)?;
            }
            (Actuation::Torque { thrust, .. }, Some(rotors)) => {
                let mixed = rotors.mix_saturated(thrust, &torque_body);
                let forces = &mixed.forces[..rotors.count()];
                d.set_item("omega_body", py.None())?;
                d.set_item("rotor_forces", PyArray1::from_slice(py, forces))?;
                d.set_item("sat", mixed.saturation)?;
            }
            (Actuation::Torque { .. }, None) => {
                d.set_item("omega_body", py.None())?;
                d.set_item("rotor_forces", py.None())?;
                d.set_item("sat", 0u8)?;
            }
        }
        d.set_item("dist", sample.d.norm())?;
        d.set_item("mode", sample.mode as u8)?;
        d.set_item("F", vec3(py, &sample.f))?;
        d.set_item("r_star", vec3(py, &sample.r_star))?;
        Ok(d)
    }
}
