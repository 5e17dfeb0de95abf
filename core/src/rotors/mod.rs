//! Rotors: the geometry as data (`geometry`), its allocation matrix and mixer built once
//! (`allocation`), and the rotor limits met as PX4's allocator meets them (`saturation`).
//!
//! Frames: the stack's body is FLU; PX4's rotor parameters are FRD and are converted once, in
//! [`Rotor::from_px4`]. Rotor forces are the actuator (N), so PX4's thrust coefficient
//! `CA_ROTORn_CT` has no counterpart: `KM` is moment per newton of thrust.

mod allocation;
mod geometry;
mod saturation;

pub use allocation::{RotorForces, RotorModel};
pub use geometry::{px4_motor_order, Geometry, Rotor, MAX_ROTORS};
pub use saturation::{bits as saturation_bits, Allocated};

#[cfg(test)]
mod tests;
