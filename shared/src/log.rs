//! One row of `log.csv` (the column contract of `docs/architecture.md`, plus extra columns for
//! the figures). Written by the in-process `sim` and by the recorder, so both logs compare
//! byte for byte.

/// One logged instant. Vectors are world frame unless named `_body`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogRow {
    /// Plant time, s.
    pub t: f64,
    /// Position, m.
    pub p: [f64; 3],
    /// Velocity, m/s.
    pub v: [f64; 3],
    /// Orientation `[w, x, y, z]`, body to world.
    pub q: [f64; 4],
    /// World-frame angular velocity, rad/s.
    pub omega_world: [f64; 3],
    /// `|D|`, distance to the curve, m.
    pub dist: f64,
    /// Distance to the nearest obstacle surface, m (`inf` without obstacles).
    pub obs_dist: f64,
    /// Total thrust applied, N.
    pub u_t: f64,
    /// Torque command, world frame, N m (rate mode: the torque the vehicle's rate loop made).
    pub tau: [f64; 3],
    /// 0 follow, 1 blend, 2 avoid.
    pub mode: u8,
    /// 0 none; failsafe codes are documented with the watchdogs.
    pub failsafe: u8,
    /// Speed `|v|`, m/s.
    pub speed: f64,
    /// Closest curve point `r*`, m.
    pub r_star: [f64; 3],
    /// Its curve parameter `s*`.
    pub s_star: f64,
    /// Field `F`, m/s.
    pub field: [f64; 3],
    /// Errors of the four steps (`z_p = D`).
    pub z_p: [f64; 3],
    pub z_v: [f64; 3],
    pub z_vi: [f64; 3],
    pub z_o: [f64; 3],
    pub z_w: [f64; 3],
    pub z_wi: [f64; 3],
    /// Desired orientation `[w, x, y, z]`.
    pub q_d: [f64; 4],
    /// Lyapunov functions `V_{p,v}` and `V_{o,w}`.
    pub v_pv: f64,
    pub v_ow: f64,
    /// Rotor forces after mixing and saturation, N (zeros without a rotor model).
    pub rotor_forces: [f64; 4],
}
