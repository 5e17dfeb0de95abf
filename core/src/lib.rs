//! The paper's integrated guidance and control (vector field + backstepping with integral
//! action) as pure step functions: plant, curve, obstacles, field, outer and inner loops.
//!
//! # Conventions (stated once)
//!
//! - World frame: z up, gravity `-g k`. Body frame: FLU, `k_B` is the thrust axis.
//! - Quaternions are Hamilton, `o` maps body to world: `v_world = o v_body o*`
//!   (nalgebra's `UnitQuaternion` acting on a vector does exactly this).
//! - `omega_world` is the angular velocity in the world frame (`o_dot = 1/2 omega_world o`, the
//!   paper's convention); `omega_body = o* omega_world o` is what gyros and MAVLink use.
//! - SI units throughout unless a name says otherwise (`_deg`, `_us`).

#![warn(missing_docs)]

pub mod control;
pub mod curve;
pub mod estimator;
pub mod failsafe;
pub mod fault;
pub mod field;
pub mod flight;
pub mod log;
pub mod metrics;
pub mod msg;
pub mod node;
pub mod obstacle;
pub mod param;
pub mod plant;
pub mod quat;
pub mod rotors;
pub mod scenario;
pub mod scene;
pub mod schedule;
pub mod sensors;
pub mod sim;
pub mod spec;
pub mod tuning;
pub mod vehicle;
pub mod wind;

pub use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// `eprintln!` as a single `write(2)`: the processes of a set share the launcher's stderr, and
/// `eprintln!` writes a line in pieces, so two processes warning at once would interleave
/// mid-line. One write of less than `PIPE_BUF` bytes is atomic on a pipe.
#[macro_export]
macro_rules! say {
    () => { $crate::write_stderr("\n") };
    ($($arg:tt)*) => { $crate::write_stderr(&format!("{}\n", format_args!($($arg)*))) };
}

/// `eprint!` as a single `write(2)` (see [`say!`]).
#[macro_export]
macro_rules! say_part {
    ($($arg:tt)*) => { $crate::write_stderr(&format!($($arg)*)) };
}

/// Writes `text` to stderr in one call; errors (a closed stderr) are ignored (`eprintln!` would panic).
pub fn write_stderr(text: &str) {
    use std::io::Write;
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// Helpers shared by the unit tests of this crate and the layers above it.
#[doc(hidden)]
pub mod testing {
    /// A scenario the project ships (`scenarios/NAME.toml`, beside the workspace's crates).
    pub fn shipped(name: &str) -> crate::scenario::Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../scenarios/{name}.toml"));
        crate::scenario::Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Deterministic pseudo-random numbers in `[-1, 1)` (xorshift; no dependency for tests).
    pub fn uniform() -> impl FnMut() -> f64 {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }
}
