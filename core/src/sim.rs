//! The in-process closed loop: the one place that chains the plant, guidance, outer and inner
//! nodes without IPC, on the schedule the process set uses (plant and inner loop every plant
//! step, guidance and outer loop on every `divider`-th state, the inner loop always on the
//! latest setpoint).
//!
//! Each plant step `k` runs, in this order: (guidance, outer) on state `k` when `k % divider == 0`,
//! inner on state `k`, a log row of state `k` with what was computed from it, plant step
//! `k -> k + 1`. The process set reproduces exactly this order in lockstep.

use crate::control::{InnerOutput, Setpoint};
use crate::failsafe::FaultLog;
use crate::fault::{FaultScript, Topic};
use crate::field::FieldSample;
use crate::log::LogRow;
use crate::msg::{ActuatorMsg, FieldMsg, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg};
use crate::node::{EstimatorNode, GuidanceNode, Inlet, InnerNode, Node, OuterNode, PlantNode};
use crate::plant::{AppliedWrench, PlantState};
use crate::scenario::Scenario;
use crate::schedule::Schedule;
use crate::tuning::{Retuner, Tuning};
use crate::vehicle::Vehicle;
use nalgebra::{UnitQuaternion, Vector3};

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
        saturation: applied.saturation,
        ..LogRow::default()
    }
}

/// The closed loop of one scenario: the same guarded nodes the processes run, chained
/// in-process in the lockstep order, with the scenario's scripted faults applied where the
/// process set applies them (each consumer's inlet, each node's step).
pub struct Simulation {
    /// The plant node.
    pub plant: PlantNode,
    /// The guidance node.
    pub guidance: GuidanceNode,
    /// The outer loop node.
    pub outer: OuterNode,
    /// The inner loop node.
    pub inner: InnerNode,
    /// The sensors and the estimator between the plant and the loops (`[sensors]`); none: the
    /// loops fly the truth.
    pub estimator: Option<EstimatorNode>,
    /// Rates and length of the run.
    pub schedule: Schedule,
    /// Plant period, s.
    pub dt: f64,
    /// Plant steps per outer step.
    pub divider: u64,
    /// A log row every this many plant steps.
    pub log_every: u64,
    /// Plant steps in the run.
    pub steps: u64,
    script: FaultScript,
    inlets: Inlets,
    /// The live parameters (`crate::tuning`): the plant slot's side and each node's.
    tuning: Tuning,
    retuners: [Retuner; 3],
    /// Every change made so far, in order (`params.csv`).
    pub param_changes: Vec<ParamsMsg>,
    /// The state published last (state `k`).
    state: StateMsg,
    /// The newest sample published on each derived topic (what the recorder joins).
    field: Option<FieldMsg>,
    setpoint: Option<SetpointMsg>,
    actuator: Option<ActuatorMsg>,
}

/// What each consumer receives.
struct Inlets {
    guidance_state: Inlet<StateMsg>,
    outer_state: Inlet<StateMsg>,
    inner_state: Inlet<StateMsg>,
    field: Inlet<FieldMsg>,
    setpoint: Inlet<SetpointMsg>,
    actuator: Inlet<ActuatorMsg>,
}

impl Inlets {
    fn new(script: &FaultScript) -> Inlets {
        Inlets {
            guidance_state: Inlet::new(Topic::State, script),
            outer_state: Inlet::new(Topic::State, script),
            inner_state: Inlet::new(Topic::State, script),
            field: Inlet::new(Topic::Field, script),
            setpoint: Inlet::new(Topic::Setpoint, script),
            actuator: Inlet::new(Topic::Actuator, script),
        }
    }
}

/// One step of a node on `state` as its process runs it: nothing while frozen, else the inputs
/// due, then the step.
fn run_node<N: Node>(
    node: &mut N,
    script: &FaultScript,
    retuner: &mut Retuner,
    state: Option<&StateMsg>,
    input: Option<&mut Inlet<N::Input>>,
) -> Option<N::Output> {
    let state = state.filter(|s| node.triggered_by(s.header.seq))?;
    if script.frozen(N::KIND, state.header.t) {
        return None;
    }
    if let Some(sc) = retuner.due(state.param_rev) {
        node.retune(&sc);
    }
    if let Some(inlet) = input {
        while let Some(sample) = inlet.pop(state.header.t) {
            node.take(&sample);
        }
    }
    node.step(state)
}

impl Simulation {
    /// The closed loop of `sc` at its initial state.
    pub fn from_scenario(sc: &Scenario) -> Simulation {
        let schedule = Schedule::from_scenario(sc);
        let script = FaultScript::new(&sc.faults);
        let mut plant = PlantNode::from_scenario(sc);
        let state = plant.state();
        let mut sim = Simulation {
            plant,
            guidance: GuidanceNode::from_scenario(sc),
            outer: OuterNode::from_scenario(sc),
            inner: InnerNode::from_scenario(sc),
            estimator: EstimatorNode::from_scenario(sc),
            schedule,
            dt: schedule.dt,
            divider: schedule.divider,
            log_every: schedule.log_every,
            steps: schedule.steps,
            inlets: Inlets::new(&script),
            script,
            tuning: Tuning::from_scenario(sc),
            retuners: [
                Retuner::from_scenario(sc),
                Retuner::from_scenario(sc),
                Retuner::from_scenario(sc),
            ],
            param_changes: Vec::new(),
            state,
            field: None,
            setpoint: None,
            actuator: None,
        };
        sim.stamp_state();
        sim
    }

    /// Keeps the failsafe transitions off stderr (they are still recorded in each node's
    /// [`FaultLog`]): a sweep flies thousands of flights and counts them in its rows.
    pub fn quiet(mut self) -> Simulation {
        self.plant.fault_log_mut().set_quiet();
        self.guidance.fault_log_mut().set_quiet();
        self.outer.fault_log_mut().set_quiet();
        self.inner.fault_log_mut().set_quiet();
        self
    }

    /// A state as the plant's slot publishes it: the parameter changes due before it handed to
    /// every node, then the state with the revision in force.
    fn stamp_state(&mut self) {
        for change in self.tuning.due(self.state.header.t) {
            for r in &mut self.retuners {
                r.take(&change);
            }
            self.param_changes.push(ParamsMsg::from(&change));
        }
        self.state.param_rev = self.tuning.rev();
    }

    /// A ground station's request (as `igc-gcs` sends it to the plant's slot): applied before
    /// the next state.
    pub fn request_param(&mut self, r: ParamRequestMsg) {
        self.tuning.request(r.request());
    }

    /// Plant steps done so far.
    pub fn step_index(&self) -> u64 {
        self.plant.next_seq()
    }

    /// Whether every plant step of the run was taken.
    pub fn done(&self) -> bool {
        self.plant.done()
    }

    /// The plant state now.
    pub fn plant_state(&self) -> PlantState {
        *self.plant.model().state()
    }

    /// The failsafe episodes and rejections of each node (as the processes write them).
    pub fn fault_logs(&self) -> [&FaultLog; 4] {
        [
            self.plant.fault_log(),
            self.guidance.fault_log(),
            self.outer.fault_log(),
            self.inner.fault_log(),
        ]
    }

    /// One plant step; returns the log row of the state it started from when one is due.
    pub fn step(&mut self) -> Option<LogRow> {
        let s = self.state;
        let k = s.header.seq;
        // Without an estimator the loops get `s` itself (no copy of it).
        let estimate = self.estimate(&s);
        let fed = estimate.as_ref().unwrap_or(&s);
        let inl = &mut self.inlets;
        let for_guidance = inl.guidance_state.pass_ref(fed);
        let for_outer = inl.outer_state.pass_ref(fed);
        let for_inner = inl.inner_state.pass_ref(fed);
        let [r_guidance, r_outer, r_inner] = &mut self.retuners;
        if let Some(f) = run_node(
            &mut self.guidance,
            &self.script,
            r_guidance,
            for_guidance.as_deref(),
            None,
        ) {
            self.field = Some(f);
            inl.field.push(f);
        }
        if let Some(sp) = run_node(
            &mut self.outer,
            &self.script,
            r_outer,
            for_outer.as_deref(),
            Some(&mut inl.field),
        ) {
            self.setpoint = Some(sp);
            inl.setpoint.push(sp);
        }
        let inner = run_node(
            &mut self.inner,
            &self.script,
            r_inner,
            for_inner.as_deref(),
            Some(&mut inl.setpoint),
        );
        if let Some(a) = inner {
            self.actuator = Some(a);
            inl.actuator.push(a);
        }
        while let Some(a) = inl.actuator.pop(s.header.t) {
            if crate::msg::check::actuator(&a) {
                self.tuning.heard_phase(a.phase);
            }
            self.plant.take(&a);
        }
        self.plant.step();
        self.state = self.plant.state();
        self.stamp_state();
        k.is_multiple_of(self.log_every)
            .then(|| self.row(&s, fed))
            .flatten()
    }

    /// The estimator's state for plant state `s` (`[sensors]`): what the loops get instead.
    fn estimate(&mut self, s: &StateMsg) -> Option<StateMsg> {
        let e = self.estimator.as_mut()?;
        Some(e.step(s, &self.plant.model().acceleration()))
    }

    /// The log row of state `s` (the next state is published): the newest field, setpoint and
    /// command published for it, as the recorder joins them; the truth, and the estimate the
    /// loops got (`fed`) in its own columns.
    fn row(&self, s: &StateMsg, fed: &StateMsg) -> Option<LogRow> {
        let (f, sp, a) = (self.field?, self.setpoint?, self.actuator?);
        let next = &self.state;
        let mut row = log_row(
            &s.state(),
            &f.sample()?,
            &sp.setpoint(),
            &a.output()?,
            &next.applied(),
        );
        row.failsafe = s.failsafe | fed.failsafe | next.failsafe | sp.failsafe | a.failsafe;
        if self.estimator.is_some() {
            (row.est_p, row.est_v, row.est_q) = (fed.p, fed.v, fed.q);
        }
        row.phase = sp.phase;
        Some(row)
    }

    /// Runs to the end, handing each log row to `sink`.
    pub fn run(&mut self, mut sink: impl FnMut(&LogRow)) {
        while !self.done() {
            if let Some(row) = self.step() {
                sink(&row);
            }
        }
    }

    /// Runs to the end like [`Simulation::run`], but stops where the flight diverges.
    pub fn run_checked(&mut self, mut sink: impl FnMut(&LogRow)) -> Result<(), Diverged> {
        while !self.done() {
            if let Some(row) = self.step() {
                sink(&row);
            }
            if let Some(d) = self.diverged() {
                return Err(d);
            }
        }
        Ok(())
    }

    /// Whether the plant state is no longer finite (gains or a vehicle the law cannot fly: the
    /// state grows to infinity, then NaN, and every row after it is NaN).
    pub fn diverged(&self) -> Option<Diverged> {
        let x = &self.plant.model().state();
        let finite = x.p.iter().all(|v| v.is_finite())
            && x.v.iter().all(|v| v.is_finite())
            && x.o.coords.iter().all(|v| v.is_finite())
            && x.omega_world.iter().all(|v| v.is_finite())
            && x.rotor_forces.iter().all(|v| v.is_finite());
        (!finite).then_some(Diverged {
            t: x.t,
            p: x.p.into(),
            v: x.v.into(),
        })
    }
}

/// The flight diverged: the plant state at plant time `t` is not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diverged {
    /// Plant time of the first state that is not finite, s.
    pub t: f64,
    /// Its position, m, and velocity, m/s.
    pub p: [f64; 3],
    /// m/s
    pub v: [f64; 3],
}

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the flight diverged: the plant state is not finite at t = {} s (position {:?} m, \
             velocity {:?} m/s): the law cannot fly this scenario's gains, rates and vehicle",
            self.t, self.p, self.v
        )
    }
}

impl std::error::Error for Diverged {}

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
