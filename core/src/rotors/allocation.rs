//! The rotor model: the allocation matrix of a geometry (eq. 2 for the paper's layout) and its
//! pseudo-inverse, the mixer, both built once.

use super::geometry::{Geometry, MAX_ROTORS};
use crate::spec::RotorSpec;
use nalgebra::{Matrix4, SMatrix, SVector, Vector3, Vector4};

/// Rotor forces in output order, N; entries past the rotor count are zero.
pub type RotorForces = [f64; MAX_ROTORS];

/// Rotor geometry, allocation and mixer, force limits and motor lag of one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct RotorModel {
    /// Where the rotors are and which way they spin.
    pub geometry: Geometry,
    /// `[u_T, tau_x, tau_y, tau_z]_body = allocation * f` (FLU body; `u_T` along `k_B`).
    /// Columns past the rotor count are zero.
    pub allocation: SMatrix<f64, 4, MAX_ROTORS>,
    /// The mixer: the allocation's pseudo-inverse `B^T (B B^T)^-1`, its inverse for four
    /// rotors. Rows past the rotor count are zero.
    pub mixer: SMatrix<f64, MAX_ROTORS, 4>,
    /// Body force in the rotor plane (`x`, `y` rows) per newton of each rotor's thrust: `None`
    /// when every axis is along `k_B`.
    lateral: Option<SMatrix<f64, 2, MAX_ROTORS>>,
    /// Per-rotor force limits, N.
    pub force_min: f64,
    /// Per-rotor force limit, N (upper).
    pub force_max: f64,
    /// Motor lag, s (0: none).
    pub time_constant: f64,
}

/// The mixer of an allocation matrix with `n` rotors: the inverse when it is square (computed
/// as such, so the paper's layout keeps the bits it had as a 4x4 inverse), else the right
/// pseudo-inverse, the least-squares rotor forces. Zeros when the rotors cannot make the four
/// axes independently (validation rejects such geometries first).
fn mixer_of(allocation: &SMatrix<f64, 4, MAX_ROTORS>, n: usize) -> SMatrix<f64, MAX_ROTORS, 4> {
    let mut mixer = SMatrix::<f64, MAX_ROTORS, 4>::zeros();
    if n == 4 {
        let square: Matrix4<f64> = allocation.fixed_view::<4, 4>(0, 0).into_owned();
        if let Some(inv) = square.try_inverse() {
            mixer.fixed_view_mut::<4, 4>(0, 0).copy_from(&inv);
        }
    } else if let Some(inv) = (allocation * allocation.transpose()).try_inverse() {
        mixer = allocation.transpose() * inv;
    }
    mixer
}

impl RotorModel {
    /// The model `[vehicle.rotors]` describes.
    pub fn from_spec(spec: &RotorSpec) -> RotorModel {
        RotorModel::from_geometry(
            Geometry::from_spec(spec),
            spec.force_min,
            spec.force_max,
            spec.time_constant,
        )
    }

    /// Allocation and mixer of `geometry` (at most [`MAX_ROTORS`] rotors are used).
    pub fn from_geometry(
        geometry: Geometry,
        force_min: f64,
        force_max: f64,
        time_constant: f64,
    ) -> RotorModel {
        let mut allocation = SMatrix::<f64, 4, MAX_ROTORS>::zeros();
        let mut lateral = SMatrix::<f64, 2, MAX_ROTORS>::zeros();
        for (i, rotor) in geometry.rotors.iter().take(MAX_ROTORS).enumerate() {
            let (force, moment) = rotor.unit_wrench();
            // `+ 0.0`: a zero entry is +0.0 whatever sign the products gave it.
            allocation[(0, i)] = force.z + 0.0;
            for k in 0..3 {
                allocation[(k + 1, i)] = moment[k] + 0.0;
            }
            lateral[(0, i)] = force.x;
            lateral[(1, i)] = force.y;
        }
        let n = geometry.count().min(MAX_ROTORS);
        RotorModel {
            mixer: mixer_of(&allocation, n),
            allocation,
            lateral: (lateral.iter().any(|&x| x != 0.0)).then_some(lateral),
            geometry,
            force_min,
            force_max,
            time_constant,
        }
    }

    /// Number of rotors.
    pub fn count(&self) -> usize {
        self.geometry.count().min(MAX_ROTORS)
    }

    /// Axes (of thrust, roll, pitch, yaw) the rotors can command independently: 4 for a
    /// usable geometry. Singular values below `1e-9` of the largest count as zero.
    pub fn independent_axes(&self) -> usize {
        let sv = self.allocation.svd(false, false).singular_values;
        let largest = sv.max();
        if !largest.is_finite() || largest <= 0.0 {
            return 0;
        }
        sv.iter().filter(|&&s| s > 1e-9 * largest).count()
    }

    /// Total thrust along `k_B` (N) and body torque (N m) of rotor forces (eq. 2 for the
    /// paper's layout).
    pub fn wrench(&self, forces: &RotorForces) -> (f64, Vector3<f64>) {
        let w = self.allocation * SVector::<f64, MAX_ROTORS>::from(*forces);
        (w[0], Vector3::new(w[1], w[2], w[3]))
    }

    /// Body force across `k_B` (N, FLU, `z = 0`) of rotor forces: `None` when every axis is
    /// along `k_B` (then there is none).
    pub fn lateral_force(&self, forces: &RotorForces) -> Option<Vector3<f64>> {
        let lateral = self.lateral.as_ref()?;
        let f = lateral * SVector::<f64, MAX_ROTORS>::from(*forces);
        Some(Vector3::new(f[0], f[1], 0.0))
    }

    /// The mixer: rotor forces that produce `thrust` (N) and `torque_body` (N m) exactly, before
    /// limits (least squares across rotors beyond four).
    pub fn mix(&self, thrust: f64, torque_body: &Vector3<f64>) -> RotorForces {
        let f = self.mixer * Vector4::new(thrust, torque_body.x, torque_body.y, torque_body.z);
        f.into()
    }

    /// True when every rotor force is within `[force_min, force_max]`.
    pub fn within_limits(&self, forces: &RotorForces) -> bool {
        forces[..self.count()]
            .iter()
            .all(|f| (self.force_min..=self.force_max).contains(f))
    }
}
