//! Airframe: mass and inertia, and the rotor model ([`crate::rotors`]) when it has one.

use crate::spec::VehicleSpec;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

pub use crate::rotors::RotorModel;

/// Body inertia from its diagonal and products `[Jxy, Jxz, Jyz]`, kg m^2.
pub fn inertia_matrix(diag: [f64; 3], products: [f64; 3]) -> Matrix3<f64> {
    let [xx, yy, zz] = diag;
    let [xy, xz, yz] = products;
    Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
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
    /// Its inverse, 1/(kg m^2).
    pub inertia_body_inv: Matrix3<f64>,
    /// The rotors, when the vehicle has them (else thrust and torque act directly).
    pub rotors: Option<RotorModel>,
    /// Rate mode: time constant of the vehicle's own body-rate loop, s.
    pub rate_time_constant: f64,
}

impl Vehicle {
    /// The airframe of `[vehicle]` (checked: `crate::scenario`).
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

    /// `J_w v = R (J_B (R^T v))` for the rotation matrix `r` of the attitude: the world inertia
    /// applied without forming it (three products with vectors, a third of the arithmetic).
    pub fn inertia_world_times(&self, r: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        r * (self.inertia_body * (r.transpose() * v))
    }

    /// `J_w^-1 v = R (J_B^-1 (R^T v))`, as [`Vehicle::inertia_world_times`].
    pub fn inertia_world_inv_times(&self, r: &Matrix3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
        r * (self.inertia_body_inv * (r.transpose() * v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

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

    /// The world inertia applied by products with vectors is the formed one's product.
    #[test]
    fn world_inertia_applied_equals_the_formed_matrix_times_the_vector() {
        let v = Vehicle::from_spec(&VehicleSpec {
            mass: 1.0,
            inertia: [0.01, 0.02, 0.03],
            inertia_products: [0.001, -0.002, 0.0005],
            g: 9.81,
            rotors: None,
            rate_time_constant: 0.02,
        });
        let o = UnitQuaternion::from_euler_angles(0.3, -1.1, 2.4);
        let r = *o.to_rotation_matrix().matrix();
        let w = Vector3::new(0.7, -2.0, 5.5);
        assert_relative_eq!(
            v.inertia_world_times(&r, &w),
            v.inertia_world(&o) * w,
            epsilon = 1e-15
        );
        assert_relative_eq!(
            v.inertia_world_inv_times(&r, &w),
            v.inertia_world_inv(&o) * w,
            epsilon = 1e-11
        );
    }
}
