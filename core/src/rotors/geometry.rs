//! Rotor geometry as data: where each rotor sits, which way it pushes and which way it spins.
//!
//! PX4's convention at the boundary (body FRD, the parameters `CA_ROTORn_PX/PY/PZ`,
//! `CA_ROTORn_AX/AY/AZ`, `CA_ROTORn_KM`), converted once here to the stack's FLU body: FRD to
//! FLU is the half turn about `x`, `(x, y, z) -> (x, -y, -z)`.

use crate::spec::{RotorGeometrySpec, RotorPreset, RotorSpec};
use nalgebra::Vector3;

/// Most rotors a vehicle may have (the width of the rotor arrays in samples and logs).
pub const MAX_ROTORS: usize = 8;

/// One rotor, FLU body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Rotor centre relative to the centre of mass, FLU body, m.
    pub position_body: Vector3<f64>,
    /// Unit thrust direction, FLU body.
    pub axis_body: Vector3<f64>,
    /// PX4's `KM`: reaction moment per newton of thrust, m; positive for a rotor spinning
    /// counter-clockwise seen from above (its reaction turns the body clockwise).
    pub km: f64,
}

/// The FRD -> FLU sign flip as `0.0 - v`, which gives `+0.0` for a zero: no matrix entry is
/// ever `-0.0`, so the paper's layout builds bit for bit the matrix of its eq. 2.
fn flip(v: f64) -> f64 {
    0.0 - v
}

impl Rotor {
    /// A rotor from PX4's parameters (FRD body); the axis is normalised, as PX4 does.
    pub fn from_px4(position_frd: [f64; 3], axis_frd: [f64; 3], km: f64) -> Rotor {
        let [px, py, pz] = position_frd;
        let [ax, ay, az] = axis_frd;
        let axis = Vector3::new(ax, flip(ay), flip(az));
        Rotor {
            position_body: Vector3::new(px, flip(py), flip(pz)),
            axis_body: axis / axis.norm(),
            km,
        }
    }

    /// Body force (N) and moment about the centre of mass (N m), FLU, per newton of this rotor's
    /// thrust: PX4's `ct (p x a) - ct km a` (`ActuatorEffectivenessRotors::
    /// computeEffectivenessMatrix`) with `ct = 1`, since the stack's actuator is the force itself.
    /// The half turn FRD -> FLU is a proper rotation, so the formula holds in FLU unchanged.
    pub fn unit_wrench(&self) -> (Vector3<f64>, Vector3<f64>) {
        let a = self.axis_body;
        (a, self.position_body.cross(&a) - a * self.km)
    }
}

/// Spin seen from above.
#[derive(Clone, Copy)]
enum Spin {
    Ccw,
    Cw,
}

/// Each preset's rotors in output order: `([px, py] per metre of arm, FRD), spin`, PX4's own
/// numbers (its geometry files `quad_x.toml` and `hex_x.toml`) for the X layouts.
fn preset_layout(preset: RotorPreset) -> &'static [([f64; 2], Spin)] {
    use Spin::{Ccw, Cw};
    const S: f64 = std::f64::consts::FRAC_1_SQRT_2;
    // cos 30 degrees.
    const C: f64 = 0.866_025_403_784_438_6;
    match preset {
        RotorPreset::QuadX => &[
            ([S, S], Ccw),   // 1 front right
            ([-S, -S], Ccw), // 2 rear left
            ([S, -S], Cw),   // 3 front left
            ([-S, S], Cw),   // 4 rear right
        ],
        // Eq. 2: roll `l (f2 - f4)`, pitch `l (f3 - f1)`, yaw `k (f1 - f2 + f3 - f4)`.
        RotorPreset::QuadPlus => &[
            ([1.0, 0.0], Cw),   // 1 front
            ([0.0, -1.0], Ccw), // 2 left
            ([-1.0, 0.0], Cw),  // 3 rear
            ([0.0, 1.0], Ccw),  // 4 right
        ],
        RotorPreset::HexX => &[
            ([0.0, 1.0], Cw),   // 1 right
            ([0.0, -1.0], Ccw), // 2 left
            ([C, -0.5], Cw),    // 3 front left
            ([-C, 0.5], Ccw),   // 4 rear right
            ([C, 0.5], Ccw),    // 5 front right
            ([-C, -0.5], Cw),   // 6 rear left
        ],
    }
}

/// The rotors of a vehicle, in output order (`f1` is the first).
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    /// The rotors, in output order.
    pub rotors: Vec<Rotor>,
}

impl Geometry {
    /// A preset with every arm `arm_length` (m) long and `|KM| = km` (m).
    pub fn preset(preset: RotorPreset, arm_length: f64, km: f64) -> Geometry {
        let rotors = preset_layout(preset)
            .iter()
            .map(|&([x, y], spin)| {
                let km = match spin {
                    Spin::Ccw => km,
                    Spin::Cw => -km,
                };
                Rotor::from_px4([arm_length * x, arm_length * y, 0.0], [0.0, 0.0, -1.0], km)
            })
            .collect();
        Geometry { rotors }
    }

    /// Explicit rotors in PX4's convention (at most [`MAX_ROTORS`] are kept).
    pub fn from_px4(specs: &[RotorGeometrySpec]) -> Geometry {
        let rotors = specs
            .iter()
            .take(MAX_ROTORS)
            .map(|r| Rotor::from_px4(r.position_frd, r.axis_frd, r.km))
            .collect();
        Geometry { rotors }
    }

    /// The geometry `[vehicle.rotors]` describes: its `rotor` tables, else its preset (the
    /// paper's + when none is named). Values are the checked ones (`scenario::rules`); an
    /// unchecked spec still builds, into whatever its numbers say.
    pub fn from_spec(spec: &RotorSpec) -> Geometry {
        if spec.rotors.is_empty() {
            Geometry::preset(
                spec.preset.unwrap_or(RotorPreset::QuadPlus),
                spec.arm_length.unwrap_or(0.0),
                spec.yaw_moment_per_force.unwrap_or(0.0),
            )
        } else {
            Geometry::from_px4(&spec.rotors)
        }
    }

    /// Number of rotors.
    pub fn count(&self) -> usize {
        self.rotors.len()
    }
}

/// PX4's motor order of the airframe `spec` describes: entry `j` is the stack's rotor (0-based
/// output index, `f{i+1}`) that PX4 drives as motor `j + 1` (`CA_ROTOR{j}`). The identity for
/// `quad_x`, `hex_x` (the presets are PX4's own order) and `rotor` tables (written in
/// `CA_ROTORn` order); for the paper's `quad_plus` (1 front, 2 left, 3 rear, 4 right) PX4's
/// Quadrotor + order, motor 1 right, 2 left, 3 front, 4 rear, whose spins are the same
/// (right and left counter-clockwise, front and rear clockwise).
pub fn px4_motor_order(spec: &RotorSpec) -> Vec<usize> {
    let n = Geometry::from_spec(spec).count().min(MAX_ROTORS);
    let plus = spec.rotors.is_empty() && matches!(spec.preset, None | Some(RotorPreset::QuadPlus));
    if plus {
        vec![3, 1, 0, 2]
    } else {
        (0..n).collect()
    }
}
