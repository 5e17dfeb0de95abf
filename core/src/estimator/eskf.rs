//! The error-state Kalman filter's algebra (Sola, "Quaternion kinematics for the error-state
//! Kalman filter", 2017, sections 5-7, with the attitude error in the body frame): the nominal
//! state is propagated with the IMU, the 15 error states `[dp, dv, dtheta, db_a, db_w]` carry the
//! covariance, and a correction is injected into the nominal state and reset to zero.

use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector3};

/// Error states.
pub const N: usize = 15;
/// Offsets of the error blocks.
pub const P: usize = 0;
/// Velocity block.
pub const V: usize = 3;
/// Attitude block (body frame, rad).
pub const THETA: usize = 6;
/// Accelerometer bias block.
pub const BA: usize = 9;
/// Gyro bias block.
pub const BG: usize = 12;

/// The error covariance.
pub type Covariance = SMatrix<f64, N, N>;

/// The nominal state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    /// s
    pub t: f64,
    /// World, m.
    pub p: Vector3<f64>,
    /// World, m/s.
    pub v: Vector3<f64>,
    /// Body to world.
    pub o: UnitQuaternion<f64>,
    /// Accelerometer bias, body, m/s^2.
    pub accel_bias: Vector3<f64>,
    /// Gyro bias, body, rad/s.
    pub gyro_bias: Vector3<f64>,
}

/// The IMU's noise as the filter models it (continuous densities).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// m/s^2/sqrt(Hz)
    pub accel_noise_density: f64,
    /// rad/s/sqrt(Hz)
    pub gyro_noise_density: f64,
    /// m/s^3/sqrt(Hz)
    pub accel_bias_random_walk: f64,
    /// rad/s^2/sqrt(Hz)
    pub gyro_bias_random_walk: f64,
}

/// The nominal state and the error covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Filter {
    /// The nominal state.
    pub x: Nominal,
    /// The error covariance.
    pub cov: Covariance,
}

/// `[v]x`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Chi-square quantiles at 1 - 1e-4 for 1 to 6 degrees of freedom: an innovation this far out
/// is a faulty measurement (one in ten thousand good ones is lost).
pub const CHI2_GATE: [f64; 6] = [15.137, 18.421, 21.108, 23.513, 25.745, 27.856];

/// A measurement's fate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Fused; its normalised innovation squared.
    Fused(f64),
    /// Outside the gate; its normalised innovation squared.
    Rejected(f64),
}

impl Verdict {
    /// Whether it was fused.
    pub fn fused(&self) -> bool {
        matches!(self, Verdict::Fused(_))
    }
}

impl Filter {
    /// Propagates by `dt` seconds with a gyro and accelerometer sample (body frame).
    pub fn predict(
        &mut self,
        gyro: &Vector3<f64>,
        accel: &Vector3<f64>,
        dt: f64,
        g: f64,
        q: &ProcessNoise,
    ) {
        let x = &mut self.x;
        let rot = x.o.to_rotation_matrix().into_inner();
        let a_body = accel - x.accel_bias;
        let w_body = gyro - x.gyro_bias;
        let a_world = rot * a_body - Vector3::new(0.0, 0.0, g);
        x.p += x.v * dt + a_world * (0.5 * dt * dt);
        x.v += a_world * dt;
        let turn = UnitQuaternion::from_scaled_axis(w_body * dt);
        x.o *= turn;
        x.t += dt;

        let mut f = Covariance::identity();
        let eye = Matrix3::identity();
        f.fixed_view_mut::<3, 3>(P, V).copy_from(&(eye * dt));
        f.fixed_view_mut::<3, 3>(V, THETA)
            .copy_from(&(-rot * skew(&a_body) * dt));
        f.fixed_view_mut::<3, 3>(V, BA).copy_from(&(-rot * dt));
        f.fixed_view_mut::<3, 3>(THETA, THETA)
            .copy_from(&turn.to_rotation_matrix().into_inner().transpose());
        f.fixed_view_mut::<3, 3>(THETA, BG).copy_from(&(-eye * dt));
        let mut cov = f * self.cov * f.transpose();
        for (block, density) in [
            (V, q.accel_noise_density),
            (THETA, q.gyro_noise_density),
            (BA, q.accel_bias_random_walk),
            (BG, q.gyro_bias_random_walk),
        ] {
            for i in block..block + 3 {
                cov[(i, i)] += density * density * dt;
            }
        }
        self.cov = cov;
    }

    /// Fuses innovation `y = z - h(x)` of Jacobian `h` (w.r.t. the error state) and noise `r`,
    /// unless its normalised innovation squared is beyond the chi-square gate.
    pub fn update<const M: usize>(
        &mut self,
        y: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
    ) -> Verdict {
        let ph_t = self.cov * h.transpose();
        let s = h * ph_t + r;
        let Some(s_inv) = s.try_inverse() else {
            return Verdict::Rejected(f64::INFINITY);
        };
        let nis = (y.transpose() * s_inv * y)[(0, 0)];
        if !nis.is_finite() || nis > CHI2_GATE[M - 1] {
            return Verdict::Rejected(nis);
        }
        self.correct(y, h, r, &ph_t, &s_inv);
        Verdict::Fused(nis)
    }

    /// The Kalman correction of innovation `y` (gain `P H^T S^-1`).
    fn correct<const M: usize>(
        &mut self,
        y: &SVector<f64, M>,
        h: &SMatrix<f64, M, N>,
        r: &SMatrix<f64, M, M>,
        ph_t: &SMatrix<f64, N, M>,
        s_inv: &SMatrix<f64, M, M>,
    ) {
        let k = ph_t * s_inv;
        let dx = k * y;
        // Joseph form: stays symmetric positive definite in floating point.
        let ikh = Covariance::identity() - k * h;
        let cov = ikh * self.cov * ikh.transpose() + k * r * k.transpose();
        self.cov = (cov + cov.transpose()) * 0.5;
        self.inject(&dx);
    }

    /// Adds an error estimate to the nominal state (the error resets to zero; the covariance
    /// reset's Jacobian `I - [dtheta/2]x` is left out, as EKF2 does, for the small corrections).
    fn inject(&mut self, dx: &SVector<f64, N>) {
        let x = &mut self.x;
        x.p += dx.fixed_rows::<3>(P);
        x.v += dx.fixed_rows::<3>(V);
        x.o *= UnitQuaternion::from_scaled_axis(dx.fixed_rows::<3>(THETA).into_owned());
        x.accel_bias += dx.fixed_rows::<3>(BA);
        x.gyro_bias += dx.fixed_rows::<3>(BG);
    }

    /// The 1-sigma of the three error states from `block`.
    pub fn sigma(&self, block: usize) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.cov[(block + i, block + i)].max(0.0).sqrt())
    }

    /// Sets the three states from `block` to `value`'s sigma, uncorrelated with the rest (a
    /// reset to a measurement).
    pub fn reset_block(&mut self, block: usize, variance: f64) {
        for i in block..block + 3 {
            for j in 0..N {
                self.cov[(i, j)] = 0.0;
                self.cov[(j, i)] = 0.0;
            }
            self.cov[(i, i)] = variance;
        }
    }

    /// Whether the state and covariance are finite.
    pub fn finite(&self) -> bool {
        let x = &self.x;
        self.cov.iter().all(|v| v.is_finite())
            && x.p.iter().chain(x.v.iter()).all(|v| v.is_finite())
            && x.o.coords.iter().all(|v| v.is_finite())
            && x.accel_bias
                .iter()
                .chain(x.gyro_bias.iter())
                .all(|v| v.is_finite())
    }
}

/// The Jacobian of a measurement of the three states from `block` (position, velocity or
/// attitude).
pub fn picks(block: usize) -> SMatrix<f64, 3, N> {
    let mut h = SMatrix::<f64, 3, N>::zeros();
    h.fixed_view_mut::<3, 3>(0, block)
        .copy_from(&Matrix3::identity());
    h
}

/// An isotropic 3x3 noise of 1-sigma `sigma` per axis.
pub fn isotropic(sigma: f64) -> Matrix3<f64> {
    Matrix3::identity() * (sigma * sigma)
}
