//! Airframe: mass, inertia, and the rotor model of eq. 2 with its inverse (the mixer).
//!
//! Rotor layout of the paper's Fig. 1 (FLU body): rotor 1 on `-j_B`... read from eq. 2:
//! roll torque `l (f2 - f4)` puts rotor 2 on `+j_B` and 4 on `-j_B`; pitch torque `l (f3 - f1)`
//! puts rotor 3 on `-i_B` and 1 on `+i_B`; rotors 1 and 3 spin about `-k_B`, so their drag
//! torque is `+k_r/b f` about `k_B`.

use crate::spec::{RotorSpec, VehicleSpec};
use nalgebra::{Matrix3, Matrix4, UnitQuaternion, Vector3, Vector4};

/// Body inertia from its diagonal and products `[Jxy, Jxz, Jyz]`, kg m^2.
pub fn inertia_matrix(diag: [f64; 3], products: [f64; 3]) -> Matrix3<f64> {
    let [xx, yy, zz] = diag;
    let [xy, xz, yz] = products;
    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
}

/// Rotor model (eq. 2) and mixer, computed once from the airframe.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorModel {
    /// `[u_T, tau_x, tau_y, tau_z]_body = allocation * [f1, f2, f3, f4]`.
    pub allocation: Matrix4<f64>,
    pub allocation_inv: Matrix4<f64>,
    /// Per-rotor force limits, N.
    pub force_min: f64,
    pub force_max: f64,
    /// Motor lag, s (0: none).
    pub time_constant: f64,
}

impl RotorModel {
    pub fn from_spec(spec: &RotorSpec) -> RotorModel {
        let l = spec.arm_length;
        let k = spec.yaw_moment_per_force;
        #[rustfmt::skip]
        let allocation = Matrix4::new(
            1.0, 1.0, 1.0, 1.0,
            0.0, l, 0.0, -l,
            -l, 0.0, l, 0.0,
            k, -k, k, -k,
        );
        // Invertible for l, k > 0 (checked by validation), so the unwrap is a proof, not a hope.
        let allocation_inv = allocation.try_inverse().unwrap_or_else(Matrix4::zeros);
        RotorModel {
            allocation,
            allocation_inv,
            force_min: spec.force_min,
            force_max: spec.force_max,
            time_constant: spec.time_constant,
        }
    }

    /// Eq. 2: total thrust (N) and body torque (N m) from rotor forces.
    pub fn wrench(&self, forces: &[f64; 4]) -> (f64, Vector3<f64>) {
        let w = self.allocation * Vector4::from(*forces);
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// The mixer: rotor forces that produce `thrust` and `torque_body` exactly (inverse of eq. 2),
    /// before limits.
    pub fn mix(&self, thrust: f64, torque_body: &Vector3<f64>) -> [f64; 4] {
        let f =
            self.allocation_inv * Vector4::new(thrust, torque_body.x, torque_body.y, torque_body.z);
        [f[0], f[1], f[2], f[3]]
    }

    /// Mixer followed by the per-rotor force limits.
    pub fn mix_saturated(&self, thrust: f64, torque_body: &Vector3<f64>) -> [f64; 4] {
        self.mix(thrust, torque_body)
            .map(|f| f.clamp(self.force_min, self.force_max))
    }
}

/// The vehicle's constants, with derived quantities computed once.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    /// kg
    pub mass: f64,
    /// m/s^2
    pub g: f64,
    /// Body-frame inertia `J_B`, kg m^2.
    pub inertia_body: Matrix3<f64>,
    pub inertia_body_inv: Matrix3<f64>,
    pub rotors: Option<RotorModel>,
    /// Rate mode: time constant of the vehicle's own body-rate loop, s.
    pub rate_time_constant: f64,
}

impl Vehicle {
    pub fn from_spec(spec: &VehicleSpec) -> Vehicle {
        let inertia_body = inertia_matrix(spec.inertia, spec.inertia_products);
        Vehicle {
            mass: spec.mass,
            g: spec.g,
            inertia_body,
            inertia_body_inv: inertia_body.try_inverse().unwrap_or_else(Matrix3::zeros),
            rotors: spec.rotors.as_ref().map(RotorModel::from_spec),
            rate_time_constant: spec.rate_time_constant,
        }
    }

    /// World-frame inertia `J_w(o) = R J_B R^T`: with it, eq. 6 is Euler's equation exactly.
    pub fn inertia_world(&self, o: &UnitQuaternion<f64>) -> Matrix3<f64> {
        let r = o.to_rotation_matrix();
        r.matrix() * self.inertia_body * r.matrix().transpose()
    }

    /// `J_w(o)^-1 = R J_B^-1 R^T`.
    pub fn inertia_world_inv(&self, o: &UnitQuaternion<f64>) -> Matrix3<f64> {
        let r = o.to_rotation_matrix();
        r.matrix() * self.inertia_body_inv * r.matrix().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn rotors() -> RotorModel {
        RotorModel::from_spec(&RotorSpec {
            arm_length: 0.25,
            yaw_moment_per_force: 0.016,
            force_min: 0.0,
            force_max: 6.0,
            time_constant: 0.0,
        })
    }

    #[test]
    fn mixer_is_the_inverse_of_eq_2() {
        let m = rotors();
        let thrust = 7.0;
        let torque = Vector3::new(0.1, -0.2, 0.03);
        let (t2, tau2) = m.wrench(&m.mix(thrust, &torque));
        assert_relative_eq!(t2, thrust, epsilon = 1e-12);
        assert_relative_eq!(tau2, torque, epsilon = 1e-12);
        let forces = [1.0, 2.0, 3.0, 4.0];
        let (t, tau) = m.wrench(&forces);
        let back = m.mix(t, &tau);
        for i in 0..4 {
            assert_relative_eq!(back[i], forces[i], epsilon = 1e-12);
        }
    }

    #[test]
    fn eq_2_written_out_term_by_term() {
        let m = rotors();
        let f = [1.0, 2.0, 3.5, 0.5];
        let (t, tau) = m.wrench(&f);
        assert_relative_eq!(t, 7.0);
        assert_relative_eq!(tau.x, 0.25 * (f[1] - f[3]));
        assert_relative_eq!(tau.y, 0.25 * (f[2] - f[0]));
        assert_relative_eq!(tau.z, 0.016 * (f[0] - f[1] + f[2] - f[3]));
    }

    #[test]
    fn saturation_clamps_each_rotor() {
        let m = rotors();
        let f = m.mix_saturated(30.0, &Vector3::new(5.0, 0.0, 0.0));
        assert!(f.iter().all(|&x| (0.0..=6.0).contains(&x)));
        assert_eq!(f[1], 6.0);
    }

    #[test]
    fn world_inertia_rotates_with_the_body() {
        let v = Vehicle::from_spec(&VehicleSpec {
            mass: 1.0,
            inertia: [0.01, 0.02, 0.03],
            inertia_products: [0.0; 3],
            g: 9.81,
            rotors: None,
            rate_time_constant: 0.02,
        });
        let o = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let jw = v.inertia_world(&o);
        // Body x now points along world y: the world yy moment is the body xx one.
        assert_relative_eq!(jw[(1, 1)], 0.01, epsilon = 1e-15);
        assert_relative_eq!(jw[(0, 0)], 0.02, epsilon = 1e-15);
        assert_relative_eq!(
            jw * v.inertia_world_inv(&o),
            Matrix3::identity(),
            epsilon = 1e-12
        );
    }
}
