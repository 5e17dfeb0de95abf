//! The backstepping controller with integral action, split as the stack runs it:
//! [`OuterLoop`] (steps 1-2, eqs. 22-39, 100 Hz) and [`InnerLoop`] (steps 3-4, eqs. 40-47, 1 kHz).
//!
//! Choices the paper leaves open (see `docs/src/equations.md`), made here:
//! - Eq. 28 uses `F_dot = (dF/dp) v + dF/dt` (the printed `+F` lost its dot), bounded in norm by
//!   `max_field_rate` because the switch of eq. 8 is discontinuous.
//! - Thrust direction: `a_hat = a/|a|`, tilted back to `max_tilt_deg` from vertical when `a`
//!   points lower (strong downward demand); when `|a| < min_accel` the last direction is kept.
//!   `u_T = m a . k_B` (eq. 35) with the measured `k_B`, clamped to `[0, max_thrust]`. Each case
//!   raises a flag in the setpoint.
//! - Yaw: `o_d = o_psi o_z` with `o_psi` a rotation about `a_hat` (eqs. 38-39). The angle is chosen
//!   so that the body x axis, projected on the horizontal plane, points at `psi_d` exactly (for a
//!   level vehicle this is the paper's angle).
//! - `omega_d` (world frame) is the backward difference of successive `o_d`,
//!   `2 ln(o_d[k] o_d[k-1]*) / dt`, and `omega_d_dot` that of successive `omega_d`. Between outer
//!   updates the inner loop follows `o_ref(tau) = exp(omega_d tau / 2) o_d`, so its reference moves
//!   smoothly at 1 kHz instead of jumping every 10 ms.
//! - `phi_dot` in eq. 47 is analytic: `omega_ref_dot - k_o z_o_dot`, with
//!   `z_o_dot = J_l^-1(z_o) (omega - R(e) omega_ref)` the exact derivative of the log map.

use crate::field::FieldSample;
use crate::plant::{Actuation, PlantState};
use crate::quat::{advance, left_jacobian_inv, omega_body_from_world, rotation_error, shortest};
use crate::spec::{ControlSpec, FieldSpec, GainsSpec, InputMode, VehicleSpec, YawSpec};
use crate::vehicle::Vehicle;
use nalgebra::{UnitQuaternion, Vector3};

/// Setpoint flags (bits).
pub mod flags {
    /// `|a| < min_accel`: thrust direction held.
    pub const DIRECTION_HELD: u8 = 1;
    /// Thrust axis limited to `max_tilt_deg`.
    pub const TILT_LIMITED: u8 = 2;
    /// `u_T` clamped at 0 or `max_thrust`.
    pub const THRUST_CLAMPED: u8 = 4;
    /// `|F_dot|` bounded.
    pub const FIELD_RATE_BOUNDED: u8 = 8;
}

/// Gains of steps 1-2 (`[gains]`).
#[derive(Debug, Clone, PartialEq)]
pub struct OuterGains {
    k_p: f64,
    k_vi: f64,
    k_v: f64,
}

impl OuterGains {
    /// `k_p`: position error gain, 1/s^2 (with `V_p`).
    pub fn k_p(&self) -> f64 {
        self.k_p
    }
    /// `k_vI`: velocity integral gain, 1/s^2.
    pub fn k_vi(&self) -> f64 {
        self.k_vi
    }
    /// `k_v`: velocity error gain, 1/s.
    pub fn k_v(&self) -> f64 {
        self.k_v
    }
}

/// What steps 1-2 are built and retuned from: the gains, the airframe's mass and gravity, and
/// the limits of `[control]` and `[field]`.
#[derive(Debug, Clone, PartialEq)]
pub struct OuterParams {
    gains: OuterGains,
    mass: f64,
    g: f64,
    yaw: YawSpec,
    max_tilt: f64,
    min_accel: f64,
    max_thrust: f64,
    max_field_rate: f64,
}

impl OuterParams {
    /// The outer loop's parameters from the file's tables (checked: `crate::scenario`).
    pub fn from_specs(
        gains: &GainsSpec,
        vehicle: &VehicleSpec,
        control: &ControlSpec,
        field: &FieldSpec,
    ) -> OuterParams {
        OuterParams {
            gains: OuterGains {
                k_p: gains.k_p,
                k_vi: gains.k_vi,
                k_v: gains.k_v,
            },
            mass: vehicle.mass,
            g: vehicle.g,
            yaw: control.yaw.clone(),
            max_tilt: control.max_tilt_deg.to_radians(),
            min_accel: control.min_accel,
            max_thrust: control.max_thrust,
            max_field_rate: field.max_field_rate,
        }
    }

    /// The gains `k_p`, `k_vI`, `k_v`.
    pub fn gains(&self) -> &OuterGains {
        &self.gains
    }
    /// Vehicle mass, kg.
    pub fn mass(&self) -> f64 {
        self.mass
    }
    /// Gravity, m/s^2 (world `-z`).
    pub fn g(&self) -> f64 {
        self.g
    }
    /// Where the heading comes from.
    pub fn yaw(&self) -> &YawSpec {
        &self.yaw
    }
    /// Largest tilt of the thrust axis from vertical, rad.
    pub fn max_tilt(&self) -> f64 {
        self.max_tilt
    }
    /// Below this `|a|` (m/s^2) the thrust direction is held.
    pub fn min_accel(&self) -> f64 {
        self.min_accel
    }
    /// Largest collective thrust, N (`inf`: unlimited).
    pub fn max_thrust(&self) -> f64 {
        self.max_thrust
    }
    /// Bound on `|F_dot|`, m/s^2.
    pub fn max_field_rate(&self) -> f64 {
        self.max_field_rate
    }
}

/// Steps 1-2: from the state and the field to thrust and desired attitude.
#[derive(Debug, Clone)]
pub struct OuterLoop {
    params: OuterParams,
    /// `z_vI`, m.
    z_vi: Vector3<f64>,
    last_dir: Vector3<f64>,
    last: Option<(UnitQuaternion<f64>, Vector3<f64>)>,
}

/// What the outer loop hands to the inner loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Plant time of the state it was computed from, s.
    pub t: f64,
    /// N
    pub thrust: f64,
    /// Desired attitude `o_d` (eqs. 36-39), body to world.
    pub o_d: UnitQuaternion<f64>,
    /// World frame, rad/s.
    pub omega_d: Vector3<f64>,
    /// rad/s^2
    pub omega_d_dot: Vector3<f64>,
    /// `a` of eq. 28, m/s^2.
    pub a: Vector3<f64>,
    /// `z_p = D`, position error, m, world.
    pub z_p: Vector3<f64>,
    /// `z_v = v - F`, velocity error, m/s, world.
    pub z_v: Vector3<f64>,
    /// `z_vI` before this step's update, m, world.
    pub z_vi: Vector3<f64>,
    /// `V_{p,v}`.
    pub v_pv: f64,
    /// [`flags`] raised by this step.
    pub flags: u8,
}

impl OuterLoop {
    /// The outer loop at rest (no integral, vertical thrust axis, no previous attitude).
    pub fn new(params: OuterParams) -> OuterLoop {
        OuterLoop {
            params,
            z_vi: Vector3::zeros(),
            last_dir: Vector3::z(),
            last: None,
        }
    }

    /// Takes retuned gains and limits (`crate::tuning`), keeping `z_vI` and the last thrust
    /// direction.
    pub fn retune(&mut self, params: OuterParams) {
        // Mass and gravity are the airframe's, not tunable.
        let (mass, g) = (self.params.mass, self.params.g);
        self.params = OuterParams { mass, g, ..params };
    }

    /// The gains in force.
    pub fn gains(&self) -> &OuterGains {
        &self.params.gains
    }

    /// The velocity integral `z_vI`, m.
    pub fn z_vi(&self) -> Vector3<f64> {
        self.z_vi
    }

    /// `V_{p,v} = k_p V_p + 1/2 k_vI |z_vI|^2 + 1/2 |z_v|^2`.
    pub fn lyapunov(&self, z_p: &Vector3<f64>, z_v: &Vector3<f64>, z_vi: &Vector3<f64>) -> f64 {
        0.5 * (self.params.gains.k_p * z_p.norm_squared()
            + self.params.gains.k_vi * z_vi.norm_squared()
            + z_v.norm_squared())
    }

    /// Thrust axis from `a` with the tilt limit and the hold below `min_accel`.
    fn thrust_direction(&mut self, a: &Vector3<f64>, flags: &mut u8) -> Vector3<f64> {
        let n = a.norm();
        if n.is_nan() || n < self.params.min_accel {
            *flags |= flags::DIRECTION_HELD;
            return self.last_dir;
        }
        let mut dir = a / n;
        let tilt = dir.z.clamp(-1.0, 1.0).acos();
        if tilt > self.params.max_tilt {
            *flags |= flags::TILT_LIMITED;
            let horizontal = dir.xy();
            let h = if horizontal.norm() > 1e-9 {
                horizontal.normalize()
            } else {
                // Straight down: tilt toward the last direction's azimuth.
                let l = self.last_dir.xy();
                if l.norm() > 1e-9 {
                    l.normalize()
                } else {
                    nalgebra::Vector2::x()
                }
            };
            let (s, c) = self.params.max_tilt.sin_cos();
            dir = Vector3::new(h.x * s, h.y * s, c);
        }
        self.last_dir = dir;
        dir
    }

    /// `o_d = o_psi o_z` (eqs. 36-39) with the heading realised exactly (see module docs).
    pub fn attitude(dir: &Vector3<f64>, psi_d: f64) -> UnitQuaternion<f64> {
        let o_z = UnitQuaternion::rotation_between(&Vector3::z(), dir)
            .unwrap_or_else(UnitQuaternion::identity);
        let x0 = o_z.transform_vector(&Vector3::x());
        // x_B normal to the horizontal y_c = (-sin psi, cos psi, 0) has its horizontal
        // projection along (cos psi, sin psi): the heading is exact for any tilt.
        let y_c = Vector3::new(-psi_d.sin(), psi_d.cos(), 0.0);
        let target = y_c.cross(dir);
        if target.norm() < 1e-6 {
            return o_z;
        }
        let target = target.normalize();
        let angle = x0.cross(&target).dot(dir).atan2(x0.dot(&target));
        let o_psi = UnitQuaternion::from_scaled_axis(dir * angle);
        o_psi * o_z
    }

    /// The heading the law flies with `field`: `[control.yaw]`'s, rad.
    pub fn heading(&self, field: &FieldSample) -> f64 {
        match self.params.yaw {
            YawSpec::Fixed { psi_d } => psi_d,
            YawSpec::Field => field.psi_field,
        }
    }

    /// Back at rest (no integral, vertical thrust axis, no previous attitude): what a law whose
    /// motors are off holds (`crate::flight`), so that a take-off starts from nothing.
    pub fn reset(&mut self) {
        *self = OuterLoop::new(self.params.clone());
    }

    /// One outer step at the state `x`, with the field sample computed from it; `dt` is the
    /// outer period, s.
    pub fn step(&mut self, x: &PlantState, field: &FieldSample, dt: f64) -> Setpoint {
        let psi_d = self.heading(field);
        self.step_at_heading(x, field, dt, psi_d)
    }

    /// [`OuterLoop::step`] with the heading `psi_d` (rad) given instead of `[control.yaw]`'s
    /// (a take-off turns to it at a bounded rate: `crate::flight`).
    pub fn step_at_heading(
        &mut self,
        x: &PlantState,
        field: &FieldSample,
        dt: f64,
        psi_d: f64,
    ) -> Setpoint {
        let mut fl = 0u8;
        let z_p = field.d;
        let z_v = x.v - field.f;
        let mut f_dot = field.df_dp * x.v + field.df_dt;
        let rate = f_dot.norm();
        if rate > self.params.max_field_rate {
            f_dot *= self.params.max_field_rate / rate;
            fl |= flags::FIELD_RATE_BOUNDED;
        }
        let z_vi = self.z_vi;
        let g = &self.params.gains;
        let a = Vector3::new(0.0, 0.0, self.params.g) + f_dot
            - g.k_v * z_v
            - g.k_vi * z_vi
            - g.k_p * z_p;
        let v_pv = self.lyapunov(&z_p, &z_v, &z_vi);
        // Integral state z_vI = int z_v dt (forward Euler, at the outer rate).
        self.z_vi += z_v * dt;
        let k_b = x.o.transform_vector(&Vector3::z());
        let mut thrust = self.params.mass * a.dot(&k_b);
        if thrust.is_nan() || thrust < 0.0 || thrust > self.params.max_thrust {
            thrust = thrust.clamp(0.0, self.params.max_thrust);
            if thrust.is_nan() {
                thrust = 0.0;
            }
            fl |= flags::THRUST_CLAMPED;
        }
        let dir = self.thrust_direction(&a, &mut fl);
        let o_d = Self::attitude(&dir, psi_d);
        let (omega_d, omega_d_dot) = match self.last {
            Some((o_prev, w_prev)) => {
                let w = rotation_error(&o_d, &o_prev) / dt;
                (w, (w - w_prev) / dt)
            }
            None => (Vector3::zeros(), Vector3::zeros()),
        };
        self.last = Some((o_d, omega_d));
        Setpoint {
            t: x.t,
            thrust,
            o_d,
            omega_d,
            omega_d_dot,
            a,
            z_p,
            z_v,
            z_vi,
            v_pv,
            flags: fl,
        }
    }
}

/// Gains of steps 3-4 (`[gains]`).
#[derive(Debug, Clone, PartialEq)]
pub struct InnerGains {
    k_o: f64,
    k_wi: f64,
    k_w: f64,
}

impl InnerGains {
    /// `k_o`: attitude error gain, 1/s.
    pub fn k_o(&self) -> f64 {
        self.k_o
    }
    /// `k_wI`: angular rate integral gain, 1/s^2.
    pub fn k_wi(&self) -> f64 {
        self.k_wi
    }
    /// `k_w`: angular rate error gain, 1/s.
    pub fn k_w(&self) -> f64 {
        self.k_w
    }
}

/// What steps 3-4 are built and retuned from: the gains, the input mode and the airframe.
#[derive(Debug, Clone)]
pub struct InnerParams {
    gains: InnerGains,
    mode: InputMode,
    vehicle: Vehicle,
}

impl InnerParams {
    /// The inner loop's parameters from the file's tables (checked: `crate::scenario`).
    pub fn from_specs(
        gains: &GainsSpec,
        control: &ControlSpec,
        vehicle: &VehicleSpec,
    ) -> InnerParams {
        InnerParams {
            gains: InnerGains {
                k_o: gains.k_o,
                k_wi: gains.k_wi,
                k_w: gains.k_w,
            },
            mode: control.mode,
            vehicle: Vehicle::from_spec(vehicle),
        }
    }

    /// The gains `k_o`, `k_wI`, `k_w`.
    pub fn gains(&self) -> &InnerGains {
        &self.gains
    }
    /// Torque or body-rate commands.
    pub fn mode(&self) -> InputMode {
        self.mode
    }
    /// The airframe (mass, inertia, rotors).
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }
}

/// Steps 3-4 (torque mode) or step 3 (rate mode).
#[derive(Debug, Clone)]
pub struct InnerLoop {
    params: InnerParams,
    /// `z_wI`, rad.
    z_wi: Vector3<f64>,
}

/// What the inner loop commands, with its errors for logs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InnerOutput {
    /// The command for the plant.
    pub actuation: Actuation,
    /// `u_tau` (torque mode; zeros in rate mode), world, N m.
    pub torque_world: Vector3<f64>,
    /// `z_o`, attitude error (rotation vector), rad, world.
    pub z_o: Vector3<f64>,
    /// `z_w = omega - phi`, angular rate error, rad/s, world (zeros in rate mode).
    pub z_w: Vector3<f64>,
    /// `z_wI` before this step's update, rad, world (zeros in rate mode).
    pub z_wi: Vector3<f64>,
    /// `phi` of eq. 41, world, rad/s.
    pub phi: Vector3<f64>,
    /// `V_{o,w}`.
    pub v_ow: f64,
}

impl InnerLoop {
    /// The inner loop at rest (no integral).
    pub fn new(params: InnerParams) -> InnerLoop {
        InnerLoop {
            params,
            z_wi: Vector3::zeros(),
        }
    }

    /// Takes retuned gains (`crate::tuning`), keeping `z_wI`.
    pub fn retune(&mut self, params: InnerParams) {
        self.params.gains = params.gains;
    }

    /// The gains in force.
    pub fn gains(&self) -> &InnerGains {
        &self.params.gains
    }

    /// Torque or body-rate commands.
    pub fn mode(&self) -> InputMode {
        self.params.mode
    }

    /// The airframe it controls.
    pub fn vehicle(&self) -> &Vehicle {
        &self.params.vehicle
    }

    /// The angular rate integral `z_wI`, rad.
    pub fn z_wi(&self) -> Vector3<f64> {
        self.z_wi
    }

    /// `V_{o,w} = k_o V_o + 1/2 k_wI |z_wI|^2 + 1/2 |z_w|^2`.
    pub fn lyapunov(&self, z_o: &Vector3<f64>, z_w: &Vector3<f64>, z_wi: &Vector3<f64>) -> f64 {
        0.5 * (self.params.gains.k_o * z_o.norm_squared()
            + self.params.gains.k_wi * z_wi.norm_squared()
            + z_w.norm_squared())
    }

    /// Back at rest (no integral): what a law whose motors are off holds (`crate::flight`).
    pub fn reset(&mut self) {
        self.z_wi = Vector3::zeros();
    }

    /// One inner step at the state `x` with the latest setpoint; `dt` is the inner period, s.
    pub fn step(&mut self, x: &PlantState, sp: &Setpoint, dt: f64) -> InnerOutput {
        let tau = x.t - sp.t;
        let o_ref = advance(&sp.o_d, &sp.omega_d, tau);
        let omega_ref = sp.omega_d + sp.omega_d_dot * tau;
        // `rotation_error(o, o_ref)`, with its quaternion kept for `z_o_dot`.
        let e = shortest(&(x.o * o_ref.inverse()));
        let z_o = e.scaled_axis();
        let k_o = self.params.gains.k_o;
        let phi = omega_ref - k_o * z_o;
        match self.params.mode {
            InputMode::Rate => InnerOutput {
                actuation: Actuation::Rate {
                    thrust: sp.thrust,
                    omega_body: omega_body_from_world(&x.o, &phi),
                },
                torque_world: Vector3::zeros(),
                z_o,
                z_w: Vector3::zeros(),
                z_wi: Vector3::zeros(),
                phi,
                v_ow: 0.5 * k_o * z_o.norm_squared(),
            },
            InputMode::Torque => {
                let w = x.omega_world;
                let z_w = w - phi;
                let z_o_dot = left_jacobian_inv(&z_o) * (w - e.transform_vector(&omega_ref));
                let phi_dot = sp.omega_d_dot - k_o * z_o_dot;
                let z_wi = self.z_wi;
                let g = &self.params.gains;
                let u_aux = phi_dot - g.k_w * z_w - g.k_wi * z_wi - k_o * z_o;
                let r = *x.o.to_rotation_matrix().matrix();
                let veh = &self.params.vehicle;
                let torque =
                    veh.inertia_world_times(&r, &u_aux) + w.cross(&veh.inertia_world_times(&r, &w));
                let v_ow = self.lyapunov(&z_o, &z_w, &z_wi);
                self.z_wi += z_w * dt;
                InnerOutput {
                    actuation: Actuation::Torque {
                        thrust: sp.thrust,
                        torque_world: torque,
                    },
                    torque_world: torque,
                    z_o,
                    z_w,
                    z_wi,
                    phi,
                    v_ow,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mode;
    use crate::plant::{Disturbances, Plant};
    use crate::scenario::VehicleSpec;
    use approx::assert_relative_eq;
    use nalgebra::Matrix3;

    fn outer() -> OuterLoop {
        OuterLoop::new(OuterParams {
            gains: OuterGains {
                k_p: 0.1,
                k_vi: 2.0,
                k_v: 10.0,
            },
            mass: 0.7,
            g: 9.81,
            yaw: YawSpec::Fixed { psi_d: 0.0 },
            max_tilt: 80f64.to_radians(),
            min_accel: 0.5,
            max_thrust: f64::INFINITY,
            max_field_rate: 1e9,
        })
    }

    fn level(v: Vector3<f64>) -> PlantState {
        PlantState {
            t: 0.0,
            p: Vector3::zeros(),
            v,
            o: UnitQuaternion::identity(),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; crate::rotors::MAX_ROTORS],
        }
    }

    fn field(
        f: Vector3<f64>,
        df_dp: Matrix3<f64>,
        df_dt: Vector3<f64>,
        d: Vector3<f64>,
    ) -> FieldSample {
        FieldSample {
            t: 0.0,
            f,
            df_dp,
            df_dt,
            d,
            r_star: Vector3::zeros(),
            s_star: 0.0,
            mode: Mode::Follow,
            obs_dist: f64::INFINITY,
            psi_field: 0.0,
            eta_g: 0.0,
            curve_too_fast: false,
        }
    }

    /// Eq. 28 with the dot restored: `a = g k + (dF/dp v + dF/dt) - k_v z_v - k_vI z_vI - k_p z_p`.
    /// With the printed `+F` instead, `a` would differ by `F - F_dot`, which this case makes large.
    #[test]
    fn outer_law_uses_the_time_derivative_of_the_field_not_the_field() {
        let mut o = outer();
        let v = Vector3::new(1.0, 0.5, 0.0);
        let f = Vector3::new(2.0, 0.0, 0.0);
        let jac = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -0.5);
        let df_dt = Vector3::new(0.1, 0.2, 0.3);
        let d = Vector3::new(0.0, 0.3, 0.0);
        let sp = o.step(&level(v), &field(f, jac, df_dt, d), 0.01);
        let f_dot = jac * v + df_dt;
        let expected = Vector3::new(0.0, 0.0, 9.81) + f_dot - 10.0 * (v - f) - 0.1 * d;
        assert_relative_eq!(sp.a, expected, epsilon = 1e-12);
        let with_f = Vector3::new(0.0, 0.0, 9.81) + f - 10.0 * (v - f) - 0.1 * d;
        assert!((sp.a - with_f).norm() > 1.0);
        // Level vehicle: u_T = m a . k.
        assert_relative_eq!(sp.thrust, 0.7 * expected.z, epsilon = 1e-12);
        // The integral state integrates z_v.
        assert_relative_eq!(o.z_vi, (v - f) * 0.01, epsilon = 1e-15);
    }

    #[test]
    fn desired_attitude_points_the_thrust_axis_along_a_with_the_heading_exact() {
        for (dir, psi) in [
            (Vector3::new(0.3, -0.2, 1.0).normalize(), 0.0),
            (Vector3::new(-0.5, 0.4, 0.8).normalize(), 2.0),
            (Vector3::z(), -1.0),
        ] {
            let o_d = OuterLoop::attitude(&dir, psi);
            assert_relative_eq!(o_d.transform_vector(&Vector3::z()), dir, epsilon = 1e-12);
            let x_b = o_d.transform_vector(&Vector3::x());
            assert_relative_eq!(x_b.y.atan2(x_b.x), psi, epsilon = 1e-12);
        }
    }

    #[test]
    fn downward_or_vanishing_demand_is_limited_held_and_flagged() {
        let mut o = outer();
        // Strong downward demand: a points below the horizon.
        let f = field(
            Vector3::zeros(),
            Matrix3::zeros(),
            Vector3::new(1.0, 0.0, -30.0),
            Vector3::zeros(),
        );
        let sp = o.step(&level(Vector3::zeros()), &f, 0.01);
        assert!(sp.flags & flags::TILT_LIMITED != 0);
        assert!(sp.flags & flags::THRUST_CLAMPED != 0);
        assert_eq!(sp.thrust, 0.0);
        let k_d = sp.o_d.transform_vector(&Vector3::z());
        assert_relative_eq!(k_d.z.acos(), 80f64.to_radians(), epsilon = 1e-9);
        // |a| ~ 0 (free fall demanded): the thrust direction of the last step is kept.
        let mut o = outer();
        let f = field(
            Vector3::zeros(),
            Matrix3::zeros(),
            Vector3::new(0.0, 0.0, -9.81),
            Vector3::zeros(),
        );
        let sp = o.step(&level(Vector3::zeros()), &f, 0.01);
        assert!(sp.flags & flags::DIRECTION_HELD != 0);
        assert_relative_eq!(
            sp.o_d.transform_vector(&Vector3::z()),
            Vector3::z(),
            epsilon = 1e-12
        );
        assert!(sp.a.iter().all(|x| x.is_finite()));
    }

    /// Steps 3-4 against the plant with a fixed setpoint and no disturbance: `V_{o,w}` decreases
    /// at every 1 ms step from a 40 degree error on a non-isotropic body.
    #[test]
    fn inner_lyapunov_function_decreases_in_closed_loop() {
        let spec = VehicleSpec {
            mass: 1.0,
            inertia: [0.01, 0.015, 0.025],
            inertia_products: [0.001, 0.0, 0.0],
            g: 9.81,
            rotors: None,
            rate_time_constant: 0.02,
        };
        let vehicle = Vehicle::from_spec(&spec);
        let mut inner = InnerLoop::new(InnerParams {
            gains: InnerGains {
                k_o: 10.0,
                k_wi: 1.0,
                k_w: 20.0,
            },
            mode: InputMode::Torque,
            vehicle: vehicle.clone(),
        });
        let mut x0 = level(Vector3::zeros());
        x0.o = UnitQuaternion::from_euler_angles(0.5, -0.3, 0.4);
        let mut plant = Plant::new(vehicle, Disturbances::default(), x0, 1);
        let sp = Setpoint {
            t: 0.0,
            thrust: 9.81,
            o_d: UnitQuaternion::identity(),
            omega_d: Vector3::zeros(),
            omega_d_dot: Vector3::zeros(),
            a: Vector3::zeros(),
            z_p: Vector3::zeros(),
            z_v: Vector3::zeros(),
            z_vi: Vector3::zeros(),
            v_pv: 0.0,
            flags: 0,
        };
        let mut last = f64::INFINITY;
        let mut first = None;
        for _ in 0..3000 {
            let out = inner.step(plant.state(), &sp, 1e-3);
            assert!(
                out.v_ow <= last * (1.0 + 1e-9),
                "V_ow rose from {last} to {}",
                out.v_ow
            );
            last = out.v_ow;
            first.get_or_insert(out.v_ow);
            plant.step(&out.actuation, 1e-3);
        }
        // What remains after 3 s is mostly the slow integral mode (~0.05 1/s with these gains).
        let first = first.unwrap_or(f64::NAN);
        assert!(last < 0.02 * first, "V_ow from {first} to {last}");
    }
}
