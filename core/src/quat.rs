//! Quaternion helpers in the paper's convention (Hamilton, body to world, world-frame `omega`).
//!
//! nalgebra already gives products, conjugates and `ln`; what lives here are the few operations
//! the paper names and that are easy to get wrong: the shortest-rotation error `z_o`, frame
//! changes of angular velocity, and the derivative of the log map.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// `z_o = 2 ln(o o_d*) = theta n` (eq. 41): the world-frame rotation vector taking `o_d` to `o`,
/// by the shortest way (`q` and `-q` are one attitude, so the error has `theta <= pi`).
///
/// nalgebra's `scaled_axis` already returns `theta n`, so there is no factor 2 to apply.
pub fn rotation_error(o: &UnitQuaternion<f64>, o_d: &UnitQuaternion<f64>) -> Vector3<f64> {
    shortest(&(o * o_d.inverse())).scaled_axis()
}

/// The representative with a non-negative real part (rotation angle in `[0, pi]`).
pub fn shortest(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    if q.w < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        *q
    }
}

/// `omega_body = o* omega_world o`.
pub fn omega_body_from_world(o: &UnitQuaternion<f64>, omega_world: &Vector3<f64>) -> Vector3<f64> {
    o.inverse_transform_vector(omega_world)
}

/// `omega_world = o omega_body o*`.
pub fn omega_world_from_body(o: &UnitQuaternion<f64>, omega_body: &Vector3<f64>) -> Vector3<f64> {
    o.transform_vector(omega_body)
}

/// `o_dot = 1/2 omega_world o` (eq. 5) as a raw quaternion.
pub fn quaternion_rate(o: &Quaternion<f64>, omega_world: &Vector3<f64>) -> Quaternion<f64> {
    Quaternion::from_imag(*omega_world) * o * 0.5
}

/// The attitude reached from `o` after turning at a constant world rate for `dt` seconds.
pub fn advance(
    o: &UnitQuaternion<f64>,
    omega_world: &Vector3<f64>,
    dt: f64,
) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(omega_world * dt) * o
}

/// Skew-symmetric matrix of `v`: `skew(v) w = v x w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Inverse of the left Jacobian of SO(3) at the rotation vector `phi`: for
/// `e = exp(phi)` turning at world rate `omega_e` (`e_dot = 1/2 omega_e e`),
/// `phi_dot = left_jacobian_inv(phi) omega_e`.
pub fn left_jacobian_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let k = skew(phi);
    // Series below a small angle, where the closed form loses digits.
    let c = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() - 0.5 * k + c * k * k
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::PI;

    #[test]
    fn rotation_error_of_half_radian_is_half_radian() {
        let o_d = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let o = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5) * o_d;
        assert_relative_eq!(
            rotation_error(&o, &o_d),
            Vector3::new(0.0, 0.0, 0.5),
            epsilon = 1e-12
        );
    }

    #[test]
    fn rotation_error_takes_the_short_way_for_either_sign() {
        let o_d = UnitQuaternion::identity();
        // 350 degrees about x is -10 degrees the short way.
        let o = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 350f64.to_radians());
        let neg = UnitQuaternion::new_unchecked(-o.into_inner());
        for q in [o, neg] {
            let z = rotation_error(&q, &o_d);
            assert_relative_eq!(
                z,
                Vector3::new(-10f64.to_radians(), 0.0, 0.0),
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn rotation_error_is_world_frame() {
        // o = exp(z) o_d with z expressed in the world frame.
        let o_d = UnitQuaternion::from_euler_angles(0.7, 0.2, -1.1);
        let z = Vector3::new(0.3, -0.4, 0.2);
        let o = UnitQuaternion::from_scaled_axis(z) * o_d;
        assert_relative_eq!(rotation_error(&o, &o_d), z, epsilon = 1e-12);
    }

    #[test]
    fn omega_frames_match_nalgebra_rotation() {
        let o = UnitQuaternion::from_euler_angles(0.4, -0.3, 2.0);
        let w_body = Vector3::new(0.1, 0.2, -0.3);
        let w_world = omega_world_from_body(&o, &w_body);
        assert_relative_eq!(w_world, o.to_rotation_matrix() * w_body, epsilon = 1e-14);
        assert_relative_eq!(omega_body_from_world(&o, &w_world), w_body, epsilon = 1e-14);
    }

    #[test]
    fn quaternion_rate_matches_finite_difference_of_advance() {
        let o = UnitQuaternion::from_euler_angles(0.4, -0.3, 2.0);
        let w = Vector3::new(0.5, -1.0, 0.25);
        let h = 1e-6;
        let fd = (advance(&o, &w, h).into_inner() - advance(&o, &w, -h).into_inner()) / (2.0 * h);
        assert_relative_eq!(quaternion_rate(o.quaternion(), &w), fd, epsilon = 1e-8);
    }

    #[test]
    fn left_jacobian_inverse_matches_finite_differences() {
        for phi in [
            Vector3::new(0.3, -0.2, 0.9),
            Vector3::new(1e-6, 2e-6, 0.0),
            Vector3::new(0.0, 3.0, 0.0),
        ] {
            let omega_e = Vector3::new(0.7, 0.1, -0.4);
            let e = UnitQuaternion::from_scaled_axis(phi);
            let h = 1e-6;
            let phi_next = shortest(&advance(&e, &omega_e, h)).scaled_axis();
            let phi_prev = shortest(&advance(&e, &omega_e, -h)).scaled_axis();
            let fd = (phi_next - phi_prev) / (2.0 * h);
            assert_relative_eq!(left_jacobian_inv(&phi) * omega_e, fd, epsilon = 1e-6);
        }
    }

    #[test]
    fn skew_is_the_cross_product() {
        let a = Vector3::new(1.0, -2.0, 0.5);
        let b = Vector3::new(0.3, 0.4, -PI);
        assert_relative_eq!(skew(&a) * b, a.cross(&b), epsilon = 1e-15);
    }
}
