//! The in-process closed loop: the one place that chains plant, guidance, outer and inner loop
//! without IPC, on the schedule the process set uses (plant and inner loop every plant step,
//! guidance and outer loop on every `divider`-th state, the inner loop always on the latest
//! setpoint).
//!
//! Each plant step `k` runs, in this order: (guidance, outer) on state `k` when `k % divider == 0`,
//! inner on state `k`, a log row of state `k` with what was computed from it, plant step
//! `k -> k + 1`. The process set reproduces exactly this order in lockstep.

use crate::control::{InnerLoop, InnerOutput, OuterLoop, Setpoint};
use crate::field::{FieldSample, Guidance, VectorField};
use crate::log::LogRow;
use crate::plant::{AppliedWrench, Disturbances, Plant, PlantState};
use crate::scenario::Scenario;
use crate::vehicle::Vehicle;
use nalgebra::{UnitQuaternion, Vector3, Vector4};

/// Initial plant state of a scenario.
pub fn initial_state(sc: &Scenario) -> PlantState {
    let i = &sc.initial;
    let [w, x, y, z] = i.orientation;
    PlantState {
        t: 0.0,
        p: i.position.into(),
        v: i.velocity.into(),
        o: UnitQuaternion::from_quaternion(Vector4::new(x, y, z, w).into()),
        omega_world: i.omega_world.into(),
        rotor_forces: [0.0; 4],
    }
}

/// The plant of a scenario.
pub fn plant(sc: &Scenario) -> Plant {
    Plant::new(
        Vehicle::from_spec(&sc.vehicle),
        Disturbances::from_specs(&sc.disturbances),
        initial_state(sc),
        sc.rates.plant_substeps,
    )
}

/// The log row of one state with what was computed from it.
pub fn log_row(
    x: &PlantState,
    field: &FieldSample,
    sp: &Setpoint,
    inner: &InnerOutput,
    applied: &AppliedWrench,
) -> LogRow {
    let q = x.o.quaternion();
    let qd = sp.o_d.quaternion();
    LogRow {
        t: x.t,
        p: x.p.into(),
        v: x.v.into(),
        q: [q.w, q.i, q.j, q.k],
        omega_world: x.omega_world.into(),
        dist: field.d.norm(),
        obs_dist: field.obs_dist,
        u_t: applied.thrust,
        tau: applied.torque_world.into(),
        mode: field.mode as u8,
        failsafe: 0,
        speed: x.v.norm(),
        r_star: field.r_star.into(),
        s_star: field.s_star,
        field: field.f.into(),
        z_p: sp.z_p.into(),
        z_v: sp.z_v.into(),
        z_vi: sp.z_vi.into(),
        z_o: inner.z_o.into(),
        z_w: inner.z_w.into(),
        z_wi: inner.z_wi.into(),
        q_d: [qd.w, qd.i, qd.j, qd.k],
        v_pv: sp.v_pv,
        v_ow: inner.v_ow,
        rotor_forces: applied.rotor_commands,
    }
}

/// The closed loop of one scenario.
pub struct Simulation {
    pub plant: Plant,
    pub guidance: Guidance,
    pub outer: OuterLoop,
    pub inner: InnerLoop,
    /// Plant period, s.
    pub dt: f64,
    /// Plant steps per outer step.
    pub divider: u64,
    pub log_every: u64,
    /// Plant steps in the run.
    pub steps: u64,
    k: u64,
    field: Option<FieldSample>,
    setpoint: Option<Setpoint>,
}

impl Simulation {
    pub fn from_scenario(sc: &Scenario) -> Result<Simulation, String> {
        let dt = 1.0 / sc.rates.plant_hz;
        Ok(Simulation {
            plant: plant(sc),
            guidance: Guidance::new(VectorField::from_scenario(sc)?),
            outer: OuterLoop::from_scenario(sc),
            inner: InnerLoop::from_scenario(sc),
            dt,
            divider: sc.rates.outer_divider(),
            log_every: sc.rates.log_every as u64,
            steps: (sc.duration * sc.rates.plant_hz).round() as u64,
            k: 0,
            field: None,
            setpoint: None,
        })
    }

    /// Plant steps done so far.
    pub fn step_index(&self) -> u64 {
        self.k
    }

    /// For callers that drive the step functions by hand (benchmarks): count one plant step.
    pub fn advance_counter(&mut self) {
        self.k += 1;
    }

    pub fn done(&self) -> bool {
        self.k >= self.steps
    }

    /// One plant step; returns the log row of the state it started from when one is due.
    pub fn step(&mut self) -> Option<LogRow> {
        let x = self.plant.state;
        if self.k.is_multiple_of(self.divider) || self.setpoint.is_none() {
            let field = self.guidance.step(&x.p, x.t);
            let dt_outer = self.dt * self.divider as f64;
            self.setpoint = Some(self.outer.step(&x, &field, dt_outer));
            self.field = Some(field);
        }
        let (Some(field), Some(sp)) = (self.field, self.setpoint) else {
            unreachable!("guidance and outer ran above")
        };
        let out = self.inner.step(&x, &sp, self.dt);
        let applied = self.plant.step(&out.actuation, self.dt);
        let row = self
            .k
            .is_multiple_of(self.log_every)
            .then(|| log_row(&x, &field, &sp, &out, &applied));
        self.k += 1;
        row
    }

    /// Runs to the end, handing each log row to `sink`.
    pub fn run(&mut self, mut sink: impl FnMut(&LogRow)) {
        while !self.done() {
            if let Some(row) = self.step() {
                sink(&row);
            }
        }
    }
}

/// Equilibria of the integral states predicted by Theorems 1-2 for constant disturbances:
/// `z_vI = A_v / (m k_vI)`, `z_wI = J^-1 A_omega / k_wI` (world inertia at attitude `o`).
pub fn predicted_integral_equilibria(
    sc: &Scenario,
    a_v: &Vector3<f64>,
    a_omega: &Vector3<f64>,
    o: &UnitQuaternion<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let veh = Vehicle::from_spec(&sc.vehicle);
    let z_vi = a_v / (sc.vehicle.mass * sc.gains.k_vi);
    let z_wi = veh.inertia_world_inv(o) * a_omega / sc.gains.k_wi;
    (z_vi, z_wi)
}
