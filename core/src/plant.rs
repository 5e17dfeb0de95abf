//! The quadcopter model of eqs. 3-6, integrated with fixed-step RK4.
//!
//! Eq. 6 is used with the world-frame inertia `J_w(o) = R J_B R^T`, which makes it Euler's
//! equation exactly for any `J_B` (see `docs/src/equations.md`): `J_w omega_dot = tau - omega x J_w omega + A_omega`.
//!
//! Actuation, in order: the command (thrust + world torque, or thrust + body-rate command) is
//! turned into a body wrench, mixed into rotor forces and saturated when the vehicle has a rotor
//! model, lagged by the motors, and held constant in the body over the step (the rotors are
//! fixed to the body). Rate mode models the vehicle's own body-rate loop as first order with
//! time constant `rate_time_constant`: it asks for the torque that makes
//! `omega_dot = (omega_cmd - omega) / tau` without disturbance (feedback-linearised, like eq. 45).

use crate::quat::{omega_world_from_body, quaternion_rate};
use crate::rotors::{RotorForces, MAX_ROTORS};
use crate::spec::DisturbanceSpec;
use crate::vehicle::Vehicle;
use crate::wind::Wind;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// The vehicle's state. Vectors are world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// s
    pub t: f64,
    /// m
    pub p: Vector3<f64>,
    /// m/s
    pub v: Vector3<f64>,
    /// Body to world.
    pub o: UnitQuaternion<f64>,
    /// rad/s
    pub omega_world: Vector3<f64>,
    /// Actual rotor forces (after lag), N, in the rotor model's order; zeros without one and
    /// past its rotor count.
    pub rotor_forces: RotorForces,
}

/// What the inner loop asks of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Actuation {
    /// Steps 1-4: total thrust (N) and torque `u_tau` (world frame, N m).
    Torque {
        /// N
        thrust: f64,
        /// N m, world
        torque_world: Vector3<f64>,
    },
    /// Steps 1-3: total thrust (N) and body-rate command (rad/s, body frame).
    Rate {
        /// N
        thrust: f64,
        /// rad/s, body
        omega_body: Vector3<f64>,
    },
}

impl Actuation {
    /// The collective thrust, N.
    pub fn thrust(&self) -> f64 {
        match self {
            Actuation::Torque { thrust, .. } | Actuation::Rate { thrust, .. } => *thrust,
        }
    }
}

/// The wrench the plant applied over the last step (for logs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AppliedWrench {
    /// N
    pub thrust: f64,
    /// World frame at the start of the step, N m.
    pub torque_world: Vector3<f64>,
    /// Rotor forces commanded after mixing and saturation, N.
    pub rotor_commands: RotorForces,
    /// What the allocator gave up to the rotor limits ([`crate::rotors::saturation_bits`]).
    pub saturation: u8,
}

/// Sum of the disturbances active at `t`: `(A_v, A_omega)`, each a step (constant over its
/// window) or a sinusoid.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Disturbances {
    windows: Vec<(f64, f64, Vector3<f64>, Vector3<f64>)>,
    /// Per window: `Some((angular frequency rad/s, phase rad))` for a sinusoid.
    sines: Vec<Option<(f64, f64)>>,
}

impl Disturbances {
    /// The disturbances of a scenario's `[[disturbance]]` tables.
    pub fn from_specs(specs: &[DisturbanceSpec]) -> Self {
        Disturbances {
            windows: specs
                .iter()
                .map(|d| (d.t_start, d.t_end, d.force.into(), d.torque.into()))
                .collect(),
            sines: specs
                .iter()
                .map(|d| {
                    d.sine
                        .map(|s| (2.0 * std::f64::consts::PI * s.frequency_hz, s.phase))
                })
                .collect(),
        }
    }

    /// `(A_v [N], A_omega [N m])`, world frame, at time `t`.
    pub fn at(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.windows
            .iter()
            .zip(&self.sines)
            .filter(|((a, b, _, _), _)| t >= *a && t < *b)
            .fold(
                (Vector3::zeros(), Vector3::zeros()),
                |(f, m), ((a, _, df, dm), sine)| match sine {
                    None => (f + df, m + dm),
                    Some((w, phase)) => {
                        let s = (w * (t - a) + phase).sin();
                        (f + df * s, m + dm * s)
                    }
                },
            )
    }
}

/// The air the vehicle flies through: its drag and the wind, when the plant has either.
#[derive(Debug, Clone)]
pub struct Air {
    /// Linear drag per body axis (FLU), N/(m/s).
    drag_body: Vector3<f64>,
    wind: Option<Wind>,
    /// The wind over the current step, world, m/s (held through the RK4 stages).
    wind_now: Vector3<f64>,
}

impl Air {
    /// Drag `drag_body` (N/(m/s) per body axis) in `wind` (still air without one).
    pub fn new(drag_body: Vector3<f64>, wind: Option<Wind>) -> Air {
        let wind_now = wind.as_ref().map_or(Vector3::zeros(), Wind::velocity);
        Air {
            drag_body,
            wind,
            wind_now,
        }
    }

    /// The wind over the current step, world frame, m/s.
    pub fn wind_velocity(&self) -> Vector3<f64> {
        self.wind_now
    }

    /// The drag at attitude `o` and world velocity `v`: `-R diag(d) R^T (v - wind)`, N, world.
    fn force(&self, o: &UnitQuaternion<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        let air_body = o.inverse_transform_vector(&(v - self.wind_now));
        o.transform_vector(&(-self.drag_body.component_mul(&air_body)))
    }

    /// The gusts one step on (outside the RK4 stages: they see a held wind).
    fn advance(&mut self) {
        if let Some(w) = &mut self.wind {
            w.advance();
            self.wind_now = w.velocity();
        }
    }
}

/// The plant: vehicle, disturbances, state; `step` advances by `dt`.
#[derive(Debug, Clone)]
pub struct Plant {
    vehicle: Vehicle,
    disturbances: Disturbances,
    /// Drag and wind; none: the paper's model, in a vacuum as it were.
    air: Option<Air>,
    state: PlantState,
    /// RK4 sub-steps per `step`.
    substeps: u32,
    /// Height of a flat ground (world z), m; none: the paper's model, with no ground.
    ground: Option<f64>,
    /// The body wrench of the last step (what [`Plant::acceleration`] evaluates under).
    held: HeldWrench,
}

/// A body wrench held over a step.
#[derive(Debug, Clone, Copy, Default)]
struct HeldWrench {
    thrust: f64,
    lateral_body: Option<Vector3<f64>>,
    torque_body: Vector3<f64>,
}

/// Time derivative of `(p, v, o, omega)`.
#[derive(Clone, Copy)]
struct Deriv {
    p: Vector3<f64>,
    v: Vector3<f64>,
    o: Quaternion<f64>,
    w: Vector3<f64>,
}

#[derive(Clone, Copy)]
struct Rigid {
    p: Vector3<f64>,
    v: Vector3<f64>,
    o: Quaternion<f64>,
    w: Vector3<f64>,
}

impl Rigid {
    fn add(&self, d: &Deriv, h: f64) -> Rigid {
        Rigid {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            o: self.o + d.o * h,
            w: self.w + d.w * h,
        }
    }
}

impl Plant {
    /// The state now.
    pub fn state(&self) -> &PlantState {
        &self.state
    }

    /// The airframe simulated.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// The external forces and torques applied.
    pub fn disturbances(&self) -> &Disturbances {
        &self.disturbances
    }

    /// RK4 sub-steps per [`Plant::step`].
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// The plant of `vehicle` under `disturbances` at `state`, integrating each step in `substeps` RK4 sub-steps.
    pub fn new(
        vehicle: Vehicle,
        disturbances: Disturbances,
        initial: PlantState,
        substeps: u32,
    ) -> Self {
        Plant {
            vehicle,
            disturbances,
            air: None,
            state: initial,
            substeps: substeps.max(1),
            ground: None,
            held: HeldWrench::default(),
        }
    }

    /// The plant over a flat ground at `height` (world z, m): it rests there (`ground_reaction`,
    /// `ground_contact`).
    pub fn with_ground(mut self, height: f64) -> Self {
        self.ground = Some(height);
        self
    }

    /// The plant flying through `air` (drag and wind).
    pub fn with_air(mut self, air: Air) -> Self {
        self.air = Some(air);
        self
    }

    /// Its drag and wind, when it has them.
    pub fn air(&self) -> Option<&Air> {
        self.air.as_ref()
    }

    /// `force` plus the drag in the air the plant flies through (`force` itself without).
    fn with_drag(
        &self,
        force: Vector3<f64>,
        o: &UnitQuaternion<f64>,
        v: &Vector3<f64>,
    ) -> Vector3<f64> {
        match &self.air {
            None => force,
            Some(air) => force + air.force(o, v),
        }
    }

    /// Body wrench `(thrust, torque_body)` the actuation asks for in the current state.
    fn requested_wrench(&self, cmd: &Actuation) -> (f64, Vector3<f64>) {
        let s = &self.state;
        match *cmd {
            Actuation::Torque {
                thrust,
                torque_world,
            } => (thrust, s.o.inverse_transform_vector(&torque_world)),
            Actuation::Rate { thrust, omega_body } => {
                let omega_cmd = omega_world_from_body(&s.o, &omega_body);
                let jw = self.vehicle.inertia_world(&s.o);
                let accel = (omega_cmd - s.omega_world) / self.vehicle.rate_time_constant;
                let torque_world = jw * accel + s.omega_world.cross(&(jw * s.omega_world));
                (thrust, s.o.inverse_transform_vector(&torque_world))
            }
        }
    }

    /// Advances the state by `dt` seconds under `cmd`; returns what was applied.
    pub fn step(&mut self, cmd: &Actuation, dt: f64) -> AppliedWrench {
        let (thrust_req, torque_req) = self.requested_wrench(cmd);
        let mut lateral_body = None;
        let (thrust, torque_body, rotor_commands, saturation) = match &self.vehicle.rotors {
            None => (thrust_req, torque_req, [0.0; MAX_ROTORS], 0),
            Some(rotors) => {
                let commanded = rotors.mix_saturated(thrust_req, &torque_req);
                // Exact first-order lag over the step for a held command.
                let alpha = if rotors.time_constant > 0.0 {
                    1.0 - (-dt / rotors.time_constant).exp()
                } else {
                    1.0
                };
                let f = &mut self.state.rotor_forces;
                let n = rotors.count();
                for (f, c) in f[..n].iter_mut().zip(&commanded.forces[..n]) {
                    *f += alpha * (c - *f);
                }
                let (t, tau) = rotors.wrench(f);
                lateral_body = rotors.lateral_force(f);
                (t, tau, commanded.forces, commanded.saturation)
            }
        };
        let applied = AppliedWrench {
            thrust,
            torque_world: self.state.o.transform_vector(&torque_body),
            rotor_commands,
            saturation,
        };
        self.held = HeldWrench {
            thrust,
            lateral_body,
            torque_body,
        };
        let (a_v, a_omega) = self.disturbances.at(self.state.t);
        let h = dt / self.substeps as f64;
        let mut x = Rigid {
            p: self.state.p,
            v: self.state.v,
            o: *self.state.o.quaternion(),
            w: self.state.omega_world,
        };
        for _ in 0..self.substeps {
            let f = |x: &Rigid| {
                self.derivative(
                    x,
                    thrust,
                    lateral_body.as_ref(),
                    &torque_body,
                    &a_v,
                    &a_omega,
                )
            };
            let k1 = f(&x);
            let k2 = f(&x.add(&k1, h / 2.0));
            let k3 = f(&x.add(&k2, h / 2.0));
            let k4 = f(&x.add(&k3, h));
            x = Rigid {
                p: x.p + (k1.p + 2.0 * k2.p + 2.0 * k3.p + k4.p) * (h / 6.0),
                v: x.v + (k1.v + 2.0 * k2.v + 2.0 * k3.v + k4.v) * (h / 6.0),
                o: x.o + (k1.o + k2.o * 2.0 + k3.o * 2.0 + k4.o) * (h / 6.0),
                w: x.w + (k1.w + 2.0 * k2.w + 2.0 * k3.w + k4.w) * (h / 6.0),
            };
            // Keep the quaternion unit: RK4 drifts off the sphere by O(h^5) a step.
            x.o = UnitQuaternion::new_normalize(x.o).into_inner();
            if let Some(height) = self.ground {
                ground_contact(&mut x, height);
            }
        }
        self.state.p = x.p;
        self.state.v = x.v;
        self.state.o = UnitQuaternion::new_unchecked(x.o);
        self.state.omega_world = x.w;
        self.state.t += dt;
        if let Some(air) = &mut self.air {
            air.advance();
        }
        applied
    }

    /// The acceleration now, world, m/s^2: the model's own derivative (eqs. 3-6) at the state,
    /// under the wrench of the last step and the disturbances now (an accelerometer's truth:
    /// its specific force is `R^T (a + g k)`). Zero wrench before the first step.
    pub fn acceleration(&self) -> Vector3<f64> {
        let s = &self.state;
        let x = Rigid {
            p: s.p,
            v: s.v,
            o: *s.o.quaternion(),
            w: s.omega_world,
        };
        let (a_v, a_omega) = self.disturbances.at(s.t);
        let held = &self.held;
        self.derivative(
            &x,
            held.thrust,
            held.lateral_body.as_ref(),
            &held.torque_body,
            &a_v,
            &a_omega,
        )
        .v
    }

    /// Eqs. 3-6 with the body wrench held fixed in the body; `lateral_body` is the force across
    /// `k_B` of tilted rotors (none for rotors along `k_B`).
    fn derivative(
        &self,
        x: &Rigid,
        thrust: f64,
        lateral_body: Option<&Vector3<f64>>,
        torque_body: &Vector3<f64>,
        a_v: &Vector3<f64>,
        a_omega: &Vector3<f64>,
    ) -> Deriv {
        let veh = &self.vehicle;
        let o = UnitQuaternion::new_unchecked(x.o);
        // One rotation matrix for every body vector of the step.
        let r = *o.to_rotation_matrix().matrix();
        let k_b = r.column(2).into_owned();
        let force = match lateral_body {
            None => thrust * k_b + a_v,
            Some(lateral) => thrust * k_b + r * lateral + a_v,
        };
        let force = self.with_drag(force, &o, &x.v);
        let v_dot = Vector3::new(0.0, 0.0, -veh.g) + force / veh.mass;
        let momentum_world = veh.inertia_world_times(&r, &x.w);
        let net_world = r * torque_body - x.w.cross(&momentum_world) + a_omega;
        let w_dot = veh.inertia_world_inv_times(&r, &net_world);
        let d = Deriv {
            p: x.v,
            v: v_dot,
            o: quaternion_rate(&x.o, &x.w),
            w: w_dot,
        };
        match self.ground {
            Some(height) => ground_reaction(x, d, height),
            None => d,
        }
    }
}

/// On the ground (at or below `height`, not rising) and pressed onto it, the ground's reaction
/// and static friction hold the vehicle: no acceleration, no rotation (it rests on its legs).
/// Once the forces lift it, it flies.
fn ground_reaction(x: &Rigid, d: Deriv, height: f64) -> Deriv {
    let resting = x.p.z <= height && x.v.z <= 0.0 && d.v.z <= 0.0;
    if !resting {
        return d;
    }
    Deriv {
        p: Vector3::new(0.0, 0.0, x.v.z.max(0.0)),
        v: Vector3::zeros(),
        o: Quaternion::new(0.0, 0.0, 0.0, 0.0),
        w: Vector3::zeros(),
    }
}

/// No penetration: a state below the ground is put back on it, its downward velocity, its
/// sliding (friction) and its rotation stopped, level at its heading (the legs stand it up).
fn ground_contact(x: &mut Rigid, height: f64) {
    if x.p.z > height || x.v.z > 0.0 {
        return;
    }
    x.p.z = height;
    x.v = Vector3::zeros();
    x.w = Vector3::zeros();
    let o = UnitQuaternion::new_unchecked(x.o);
    let body_x = o * Vector3::x();
    let heading = body_x.y.atan2(body_x.x);
    x.o = *UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading).quaternion();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::VehicleSpec;
    use approx::assert_relative_eq;

    fn vehicle(inertia: [f64; 3]) -> Vehicle {
        Vehicle::from_spec(&VehicleSpec {
            mass: 0.7,
            inertia,
            inertia_products: [0.0; 3],
            g: 9.81,
            rotors: None,
            rate_time_constant: 0.02,
        })
    }

    fn at_rest() -> PlantState {
        PlantState {
            t: 0.0,
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            o: UnitQuaternion::identity(),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; MAX_ROTORS],
        }
    }

    fn torque(thrust: f64, torque_world: Vector3<f64>) -> Actuation {
        Actuation::Torque {
            thrust,
            torque_world,
        }
    }

    #[test]
    fn on_the_ground_it_rests_does_not_slide_or_sink_and_takes_off_above_its_weight() {
        let push = Disturbances::from_specs(&[]);
        let mut plant = Plant::new(vehicle([0.01; 3]), push, at_rest(), 4).with_ground(0.0);
        // Half its weight and a torque: it stays where it is, level, at rest.
        for _ in 0..500 {
            plant.step(
                &torque(0.5 * 0.7 * 9.81, Vector3::new(0.01, 0.0, 0.0)),
                0.002,
            );
        }
        let x = *plant.state();
        assert_eq!(x.p, Vector3::zeros());
        assert_eq!(x.v, Vector3::zeros());
        assert_eq!(x.o, UnitQuaternion::identity());
        // Twice its weight: it climbs at g (a = 2g - g), as without a ground.
        for _ in 0..500 {
            plant.step(&torque(2.0 * 0.7 * 9.81, Vector3::zeros()), 0.002);
        }
        let x = *plant.state();
        assert_relative_eq!(x.v.z, 9.81, epsilon = 1e-9);
        assert_relative_eq!(x.p.z, 0.5 * 9.81, epsilon = 1e-9);
        // Motors off: it falls back, lands, and rests on the ground, not below it.
        for _ in 0..2000 {
            plant.step(&torque(0.0, Vector3::zeros()), 0.002);
        }
        let x = *plant.state();
        assert_eq!((x.p.z, x.v), (0.0, Vector3::zeros()));
    }

    #[test]
    fn a_ground_that_is_never_touched_changes_nothing() {
        let start = PlantState {
            p: Vector3::new(0.0, 0.0, 5.0),
            ..at_rest()
        };
        let fly = |ground: bool| {
            let plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), start, 4);
            let mut plant = if ground {
                plant.with_ground(0.0)
            } else {
                plant
            };
            for _ in 0..1000 {
                plant.step(
                    &torque(0.7 * 9.81 * 1.01, Vector3::new(0.0, 0.001, 0.0)),
                    0.002,
                );
            }
            *plant.state()
        };
        assert_eq!(fly(true), fly(false));
    }

    #[test]
    fn hover_thrust_holds_position() {
        let mut plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), at_rest(), 1);
        let cmd = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: Vector3::zeros(),
        };
        for _ in 0..1000 {
            plant.step(&cmd, 1e-3);
        }
        assert_relative_eq!(plant.state.p, Vector3::zeros(), epsilon = 1e-12);
        assert_relative_eq!(plant.state.t, 1.0, epsilon = 1e-12);
    }

    /// The acceleration the sensors read is the model's own: none at hover thrust, `-g` in free
    /// fall, and the step's velocity change over the step under a constant push.
    #[test]
    fn the_acceleration_is_the_model_derivative_under_the_last_wrench() {
        let mut plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), at_rest(), 1);
        assert_eq!(
            plant.acceleration(),
            Vector3::new(0.0, 0.0, -9.81),
            "no wrench yet"
        );
        let hover = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: Vector3::zeros(),
        };
        plant.step(&hover, 1e-3);
        assert_relative_eq!(plant.acceleration(), Vector3::zeros(), epsilon = 1e-12);
        let climb = Actuation::Torque {
            thrust: 0.7 * 11.81,
            torque_world: Vector3::zeros(),
        };
        let v0 = plant.state.v;
        plant.step(&climb, 1e-3);
        assert_relative_eq!(plant.acceleration().z, 2.0, epsilon = 1e-9);
        assert_relative_eq!((plant.state.v - v0).z / 1e-3, 2.0, epsilon = 1e-9);
    }

    #[test]
    fn free_fall_matches_the_closed_form() {
        let mut plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), at_rest(), 1);
        let cmd = Actuation::Torque {
            thrust: 0.0,
            torque_world: Vector3::zeros(),
        };
        for _ in 0..2000 {
            plant.step(&cmd, 1e-3);
        }
        assert_relative_eq!(plant.state.p.z, -0.5 * 9.81 * 4.0, epsilon = 1e-9);
    }

    /// Torque-free asymmetric body: energy and world angular momentum are conserved and the
    /// quaternion stays unit (checks eq. 6 with `J_w(o)`).
    #[test]
    fn torque_free_tumbling_conserves_momentum_and_energy() {
        let veh = vehicle([0.01, 0.02, 0.03]);
        let mut s = at_rest();
        s.omega_world = Vector3::new(1.0, 0.1, 2.0);
        let mut plant = Plant::new(veh.clone(), Disturbances::default(), s, 2);
        let l0 = veh.inertia_world(&s.o) * s.omega_world;
        let e0 = 0.5 * s.omega_world.dot(&l0);
        let cmd = Actuation::Torque {
            thrust: 0.0,
            torque_world: Vector3::zeros(),
        };
        for _ in 0..5000 {
            plant.step(&cmd, 1e-3);
        }
        let st = plant.state;
        let l = veh.inertia_world(&st.o) * st.omega_world;
        assert_relative_eq!(l, l0, epsilon = 1e-9);
        assert_relative_eq!(0.5 * st.omega_world.dot(&l), e0, epsilon = 1e-9);
        assert_relative_eq!(st.o.quaternion().norm(), 1.0, epsilon = 1e-15);
    }

    #[test]
    fn constant_disturbance_force_accelerates_by_a_over_m() {
        let d = Disturbances::from_specs(&[DisturbanceSpec {
            t_start: 0.5,
            t_end: f64::INFINITY,
            force: [7.0, 0.0, 0.0],
            torque: [0.0; 3],
            sine: None,
        }]);
        let mut plant = Plant::new(vehicle([0.01; 3]), d, at_rest(), 1);
        let cmd = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: Vector3::zeros(),
        };
        for _ in 0..1500 {
            plant.step(&cmd, 1e-3);
        }
        assert_relative_eq!(plant.state.v.x, 10.0 * 1.0, epsilon = 1e-9);
    }

    #[test]
    fn a_sine_disturbance_is_its_amplitude_times_the_sine_over_its_window() {
        let d = Disturbances::from_specs(&[
            DisturbanceSpec {
                t_start: 1.0,
                t_end: 3.0,
                force: [2.0, 0.0, -4.0],
                torque: [0.0, 1.0, 0.0],
                sine: Some(crate::spec::SineSpec {
                    frequency_hz: 0.5,
                    phase: 0.25,
                }),
            },
            DisturbanceSpec {
                t_start: 0.0,
                t_end: f64::INFINITY,
                force: [1.0, 0.0, 0.0],
                torque: [0.0; 3],
                sine: None,
            },
        ]);
        assert_eq!(d.at(0.5), (Vector3::new(1.0, 0.0, 0.0), Vector3::zeros()));
        let s = (std::f64::consts::PI * 0.7 + 0.25).sin();
        let (f, m) = d.at(1.7);
        assert_relative_eq!(
            f,
            Vector3::new(1.0 + 2.0 * s, 0.0, -4.0 * s),
            epsilon = 1e-15
        );
        assert_relative_eq!(m, Vector3::new(0.0, s, 0.0), epsilon = 1e-15);
        assert_eq!(d.at(3.0).0, Vector3::new(1.0, 0.0, 0.0), "ended");
    }

    /// A hovering body with linear drag `d` in a steady wind `w` is carried along at
    /// `w (1 - e^(-d t / m))` on the drag's axes (the closed form, within RK4's error), and
    /// the drag is taken on the body's axes: a yawed body with drag only on its own `x` axis
    /// drifts along that axis's world direction.
    #[test]
    fn drag_in_a_steady_wind_carries_the_body_along_on_its_own_axes() {
        let params = crate::wind::WindParams {
            mean: Vector3::new(3.0, -1.0, 0.0),
            sigma: [0.0; 3],
            scale_length: [1.0; 3],
            speed: 1.0,
            seed: 0,
        };
        let dt = 1e-3;
        let wind = || Some(crate::wind::Wind::new(&params, dt));
        let hover = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: Vector3::zeros(),
        };
        let mut plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), at_rest(), 1)
            .with_air(Air::new(Vector3::new(0.35, 0.35, 0.35), wind()));
        for _ in 0..2000 {
            plant.step(&hover, dt);
        }
        let expected = params.mean * (1.0 - (-0.35 * 2.0 / 0.7f64).exp());
        assert_relative_eq!(plant.state.v, expected, epsilon = 1e-9);
        assert_eq!(plant.air().unwrap().wind_velocity(), params.mean);
        // Yawed 90 degrees: body x is world y. Drag only along body x: the wind's world y part
        // carries it, its x part does not.
        let mut s = at_rest();
        s.o = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let mut plant = Plant::new(vehicle([0.01; 3]), Disturbances::default(), s, 1)
            .with_air(Air::new(Vector3::new(0.35, 0.0, 0.0), wind()));
        for _ in 0..2000 {
            plant.step(&hover, dt);
        }
        assert_relative_eq!(plant.state.v.x, 0.0, epsilon = 1e-12);
        assert_relative_eq!(plant.state.v.y, expected.y, epsilon = 1e-9);
    }

    fn with_rotors(rotors: crate::spec::RotorSpec) -> Vehicle {
        Vehicle::from_spec(&VehicleSpec {
            mass: 0.7,
            inertia: [0.004, 0.004, 0.007],
            inertia_products: [0.0; 3],
            g: 9.81,
            rotors: Some(rotors),
            rate_time_constant: 0.02,
        })
    }

    /// The plant flies the rotors the controller mixes for: a quad X asked for hover thrust
    /// and a roll torque gets exactly that wrench from its four rotors (no lag), reports no
    /// saturation, and rolls the way the torque says.
    #[test]
    fn the_plant_applies_the_wrench_of_its_rotor_geometry() {
        let veh = with_rotors(crate::spec::RotorSpec {
            preset: Some(crate::spec::RotorPreset::QuadX),
            arm_length: Some(0.17),
            yaw_moment_per_force: Some(0.016),
            force_min: 0.0,
            force_max: 5.0,
            ..Default::default()
        });
        let mut plant = Plant::new(veh.clone(), Disturbances::default(), at_rest(), 1);
        let torque = Vector3::new(0.01, 0.0, 0.0);
        let cmd = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: torque,
        };
        let applied = plant.step(&cmd, 1e-3);
        assert_eq!(applied.saturation, 0);
        assert_relative_eq!(applied.thrust, 0.7 * 9.81, epsilon = 1e-12);
        assert_relative_eq!(applied.torque_world, torque, epsilon = 1e-12);
        // Rotors 2 and 3 (the left ones in PX4's quad X) push harder to roll right side down.
        let f = applied.rotor_commands;
        assert!(f[1] > f[0] && f[2] > f[3], "{f:?}");
        assert_eq!(plant.state.rotor_forces, f);
        assert!(plant.state.omega_world.x > 0.0);
        // Asked for more than the rotors have: the allocator's forces, within the limits.
        let applied = plant.step(
            &Actuation::Torque {
                thrust: 30.0,
                torque_world: Vector3::zeros(),
            },
            1e-3,
        );
        assert_ne!(applied.saturation, 0);
        for f in &applied.rotor_commands[..4] {
            assert_relative_eq!(*f, 5.0, epsilon = 1e-12);
        }
        assert_relative_eq!(applied.thrust, 20.0, epsilon = 1e-12);
    }

    /// Rotors tilted towards the body's y axis push it sideways: the plant integrates the
    /// lateral force the geometry gives, which rotors along `k_B` never make.
    #[test]
    fn tilted_rotors_push_the_body_sideways() {
        let tilt = 10f64.to_radians();
        let l = 0.2;
        let rotors = [[l, 0.0], [0.0, -l], [-l, 0.0], [0.0, l]]
            .iter()
            .enumerate()
            .map(|(i, &[px, py])| crate::spec::RotorGeometrySpec {
                position_frd: [px, py, 0.0],
                // Every rotor leans to the right (FRD +y): the body is pushed to FLU -y.
                axis_frd: [0.0, tilt.sin(), -tilt.cos()],
                km: if i % 2 == 0 { -0.016 } else { 0.016 },
            })
            .collect();
        let veh = with_rotors(crate::spec::RotorSpec {
            rotors,
            force_min: -10.0,
            force_max: 10.0,
            ..Default::default()
        });
        let mut plant = Plant::new(veh, Disturbances::default(), at_rest(), 1);
        let cmd = Actuation::Torque {
            thrust: 0.7 * 9.81,
            torque_world: Vector3::zeros(),
        };
        let dt = 1e-3;
        plant.step(&cmd, dt);
        // Each rotor gives thrust / 4 / cos(tilt) along its axis: thrust along k_B, and
        // thrust tan(tilt) to the side.
        let side = -0.7 * 9.81 * tilt.tan() / 0.7;
        assert_relative_eq!(plant.state.v.y, side * dt, epsilon = 1e-9);
        assert_relative_eq!(plant.state.v.z, 0.0, epsilon = 1e-9);
    }

    #[test]
    fn rate_mode_tracks_the_commanded_body_rate_first_order() {
        let mut plant = Plant::new(
            vehicle([0.01, 0.02, 0.03]),
            Disturbances::default(),
            at_rest(),
            1,
        );
        let cmd = Actuation::Rate {
            thrust: 0.0,
            omega_body: Vector3::new(0.0, 0.0, 1.0),
        };
        for _ in 0..20 {
            plant.step(&cmd, 1e-3);
        }
        // One time constant (20 ms): 1 - 1/e of the command, within the ZOH error.
        let w = plant.state.omega_world.z;
        assert!((w - (1.0 - (-1.0f64).exp())).abs() < 0.02, "w = {w}");
    }
}
