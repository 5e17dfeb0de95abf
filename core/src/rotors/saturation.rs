//! Rotor limits as PX4's multicopter allocator meets them: when the exact mix asks a rotor for
//! more than it has (or less than its minimum), the axes are given up in a fixed order, roll and
//! pitch kept longest and yaw given up first, and what was given up is reported.
//!
//! This is PX4-Autopilot's `ControlAllocationSequentialDesaturation` with airmode disabled
//! (`MC_AIRMODE = 0`, its default): `mixAirmodeDisabled` followed by `mixYaw`, with
//! `desaturateActuators` and `computeDesaturationGain` as written there, in
//! `src/modules/control_allocator/ControlAllocation/ControlAllocationSequentialDesaturation.cpp`.
//! It works on PX4's normalised mix in FRD, where the thrust column is negative; here the mixer
//! is in physical units (N per N and per N m) and FLU, where the thrust column is positive,
//! so PX4's "only reduce thrust" (`increase_only`, skip a negative gain) skips a positive one.

use super::allocation::{RotorForces, RotorModel};
use super::geometry::MAX_ROTORS;
use nalgebra::{SVector, Vector3, Vector4};

/// Bits of [`Allocated::saturation`] (the `sat` column of `log.csv`): what the allocator gave
/// up to keep the rotors within their limits. 0: the exact mix.
pub mod bits {
    /// Collective thrust reduced, to make room for roll and pitch, or for yaw at full thrust.
    pub const THRUST: u8 = 1 << 0;
    /// Roll or pitch torque reduced.
    pub const ROLL_PITCH: u8 = 1 << 1;
    /// Yaw torque reduced.
    pub const YAW: u8 = 1 << 2;
    /// A rotor still past a limit after that, clipped to it (thrust below what the minimum
    /// forces make is never raised to it).
    pub const CLIPPED: u8 = 1 << 3;
}

/// PX4's `MINIMUM_YAW_MARGIN`: yaw may push the rotors this fraction of their range past the
/// maximum before thrust is reduced, so that some yaw is kept at full thrust.
const MINIMUM_YAW_MARGIN: f64 = 0.15;

/// Rotor forces after the limits, and what was given up for them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocated {
    /// N, within `[force_min, force_max]`.
    pub forces: RotorForces,
    /// [`bits`]; 0 when the exact mix was within the limits.
    pub saturation: u8,
}

/// The thrust column may only reduce thrust; the others move either way.
#[derive(Clone, Copy, PartialEq)]
enum Direction {
    Either,
    ReduceOnly,
}

/// A column of the mixer, or rotor forces, as a vector.
type Column = SVector<f64, MAX_ROTORS>;

impl RotorModel {
    /// Rotor forces for `thrust` (N) and `torque_body` (N m, FLU) within the rotors' limits:
    /// the exact mix when it fits, else PX4's sequential desaturation.
    pub fn mix_saturated(&self, thrust: f64, torque_body: &Vector3<f64>) -> Allocated {
        let exact = self.mix(thrust, torque_body);
        if self.within_limits(&exact) {
            return Allocated {
                forces: exact,
                saturation: 0,
            };
        }
        self.desaturate(thrust, torque_body)
    }

    /// `mixAirmodeDisabled` then `mixYaw`, then the clip.
    fn desaturate(&self, thrust: f64, torque_body: &Vector3<f64>) -> Allocated {
        let column = |j: usize| -> Column { self.mixer.column(j).into_owned() };
        let (thrust_col, roll_col, pitch_col, yaw_col) =
            (column(0), column(1), column(2), column(3));
        let (min, max) = (self.force_min, self.force_max);
        let mut f = self.mixer * Vector4::new(thrust, torque_body.x, torque_body.y, 0.0);
        let mut saturation = 0;
        // Without yaw: thrust may only come down; then roll and pitch are cut if they must.
        if self.desaturate_along(&mut f, &thrust_col, min, max, Direction::ReduceOnly) {
            saturation |= bits::THRUST;
        }
        for col in [&roll_col, &pitch_col] {
            if self.desaturate_along(&mut f, col, min, max, Direction::Either) {
                saturation |= bits::ROLL_PITCH;
            }
        }
        // Yaw on top, cut first, with some room past the maximum; then thrust down for that room.
        f += yaw_col * torque_body.z;
        let yaw_max = max + (max - min) * MINIMUM_YAW_MARGIN;
        if self.desaturate_along(&mut f, &yaw_col, min, yaw_max, Direction::Either) {
            saturation |= bits::YAW;
        }
        if self.desaturate_along(&mut f, &thrust_col, min, max, Direction::ReduceOnly) {
            saturation |= bits::THRUST;
        }
        let mut forces: RotorForces = f.into();
        for x in &mut forces[..self.count()] {
            if !(min..=max).contains(x) {
                *x = x.clamp(min, max);
                saturation |= bits::CLIPPED;
            }
        }
        Allocated { forces, saturation }
    }

    /// PX4's `desaturateActuators`: moves `f` along `v` by the gain that best brings every
    /// rotor within `[min, max]`, then by half the gain still wanted (which splits a rotor past
    /// the top against one past the bottom). True when it moved.
    fn desaturate_along(
        &self,
        f: &mut Column,
        v: &Column,
        min: f64,
        max: f64,
        direction: Direction,
    ) -> bool {
        let gain = self.desaturation_gain(f, v, min, max);
        if direction == Direction::ReduceOnly && gain > 0.0 {
            return false;
        }
        let half = {
            if gain != 0.0 {
                *f += v * gain;
            }
            0.5 * self.desaturation_gain(f, v, min, max)
        };
        if half != 0.0 {
            *f += v * half;
        }
        gain != 0.0 || half != 0.0
    }

    /// PX4's `computeDesaturationGain`: `k_min + k_max` over the gains that bring each rotor
    /// past a limit back onto it (entries of `v` that are zero, relative to its largest, cannot
    /// help and are skipped, as PX4 skips those below `FLT_EPSILON` of its normalised mix).
    fn desaturation_gain(&self, f: &Column, v: &Column, min: f64, max: f64) -> f64 {
        let n = self.count();
        let tiny = 1e-9 * v.rows(0, n).amax();
        let (mut k_min, mut k_max) = (0.0f64, 0.0f64);
        for i in 0..n {
            if v[i].abs() <= tiny {
                continue;
            }
            let k = if f[i] < min {
                (min - f[i]) / v[i]
            } else if f[i] > max {
                (max - f[i]) / v[i]
            } else {
                continue;
            };
            k_min = k_min.min(k);
            k_max = k_max.max(k);
        }
        k_min + k_max
    }
}
