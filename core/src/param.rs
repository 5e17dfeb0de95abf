//! The live parameters by name: which controller and field parameters a running set may
//! change, the scenario key each sets, their values as a set, and the codes of a change's source
//! and outcome. Plain data: what a parameter means for a scenario is [`crate::scenario`]'s, how
//! a change is made and handed on is [`crate::tuning`]'s.

/// A parameter that can be changed while the set flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Param {
    /// `gains.v_r`, the field's speed, m/s.
    VR,
    /// `gains.k_g`, the curve field's convergence gain, 1/m.
    KG,
    /// `gains.k_p`, position gain.
    KP,
    /// `gains.k_vi`, velocity integral gain.
    KVi,
    /// `gains.k_v`, velocity gain.
    KV,
    /// `gains.k_o`, attitude gain.
    KO,
    /// `gains.k_wi`, angular rate integral gain.
    KWi,
    /// `gains.k_w`, angular rate gain.
    KW,
    /// `field.lambda`, the distance kept from obstacles, m.
    Lambda,
    /// `field.d_in`, the inner switching distance, m.
    DIn,
    /// `field.d_in0`, the outer switching distance, m.
    DIn0,
    /// `field.k_g_obstacle`, the obstacle field's gain, 1/m.
    KGObstacle,
    /// `field.max_field_rate`, the bound on `|F_dot|`, m/s^2.
    MaxFieldRate,
    /// `field.jacobian_step_p`, the finite-difference step in position, m.
    JacobianStepP,
    /// `field.jacobian_step_t`, the finite-difference step in time, s.
    JacobianStepT,
    /// `control.max_tilt_deg`, the largest tilt commanded, deg.
    MaxTiltDeg,
    /// `control.min_accel`, below which the thrust direction is held, m/s^2.
    MinAccel,
    /// `control.max_thrust`, the largest thrust, N.
    MaxThrust,
    /// `control.yaw.psi_d`, the fixed heading, rad.
    PsiD,
    /// `flight.command`, a command to the flight sequence (`crate::flight::Command`'s code).
    FlightCommand,
}

/// How many [`Param`]s there are.
pub const COUNT: usize = 20;

impl Param {
    /// Every parameter, in index order (the order of `PARAM_VALUE.param_index` when present).
    pub const ALL: [Param; COUNT] = [
        Param::VR,
        Param::KG,
        Param::KP,
        Param::KVi,
        Param::KV,
        Param::KO,
        Param::KWi,
        Param::KW,
        Param::Lambda,
        Param::DIn,
        Param::DIn0,
        Param::KGObstacle,
        Param::MaxFieldRate,
        Param::JacobianStepP,
        Param::JacobianStepT,
        Param::MaxTiltDeg,
        Param::MinAccel,
        Param::MaxThrust,
        Param::PsiD,
        Param::FlightCommand,
    ];

    /// The name a ground station shows (at most 16 characters, MAVLink's `param_id`).
    pub fn name(self) -> &'static str {
        self.key().rsplit('.').next().unwrap_or("")
    }

    /// The scenario key it sets (`gains.k_v`).
    pub fn key(self) -> &'static str {
        match self {
            Param::VR => "gains.v_r",
            Param::KG => "gains.k_g",
            Param::KP => "gains.k_p",
            Param::KVi => "gains.k_vi",
            Param::KV => "gains.k_v",
            Param::KO => "gains.k_o",
            Param::KWi => "gains.k_wi",
            Param::KW => "gains.k_w",
            Param::Lambda => "field.lambda",
            Param::DIn => "field.d_in",
            Param::DIn0 => "field.d_in0",
            Param::KGObstacle => "field.k_g_obstacle",
            Param::MaxFieldRate => "field.max_field_rate",
            Param::JacobianStepP => "field.jacobian_step_p",
            Param::JacobianStepT => "field.jacobian_step_t",
            Param::MaxTiltDeg => "control.max_tilt_deg",
            Param::MinAccel => "control.min_accel",
            Param::MaxThrust => "control.max_thrust",
            Param::PsiD => "control.yaw.psi_d",
            Param::FlightCommand => "flight.command",
        }
    }

    /// The parameter a ground station names `name`.
    pub fn from_name(name: &str) -> Option<Param> {
        Param::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The parameter of index `i` (`PARAM_VALUE.param_index`, `ParamsMsg::param`).
    pub fn from_index(i: u8) -> Option<Param> {
        Param::ALL.get(i as usize).copied()
    }
}

/// The values in force, one per parameter the scenario has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSet {
    /// Indexed by `Param as usize`; meaningful where `present` has the bit.
    pub values: [f64; COUNT],
    /// Bit `i`: the scenario has `Param::ALL[i]`.
    pub present: u32,
}

impl ParamSet {
    /// No parameter present.
    pub const EMPTY: ParamSet = ParamSet {
        values: [0.0; COUNT],
        present: 0,
    };

    /// Sets `p` to `value`, present from now on.
    pub fn insert(&mut self, p: Param, value: f64) {
        self.values[p as usize] = value;
        self.present |= 1 << p as u32;
    }

    /// The value of `p`, if present.
    pub fn get(&self, p: Param) -> Option<f64> {
        (self.present & (1 << p as u32) != 0).then(|| self.values[p as usize])
    }

    /// The present parameters and their values, in index order.
    pub fn iter(&self) -> impl Iterator<Item = (Param, f64)> + '_ {
        Param::ALL
            .into_iter()
            .filter_map(|p| self.get(p).map(|v| (p, v)))
    }
}

/// Where a change came from (`ParamsMsg::source`, the `source` column of `params.csv`).
pub mod source {
    /// The scenario's `[[param]]` script.
    pub const SCRIPT: u8 = 0;
    /// A ground station's `PARAM_SET`.
    pub const GROUND_STATION: u8 = 1;
    /// A restarted plant's slot: the scenario's own values again, revision 0 ([`crate::tuning::Tuning::restart`]).
    pub const RESTART: u8 = 2;

    /// The name of a source code (`params.csv`'s `source` column).
    pub fn name(source: u8) -> &'static str {
        match source {
            SCRIPT => "script",
            RESTART => "restart",
            _ => "ground-station",
        }
    }
}

/// `ParamsMsg::status`: the request was applied, or refused (the set is unchanged).
pub mod status {
    /// The change is in force.
    pub const APPLIED: u8 = 0;
    /// The change was refused; the set is unchanged.
    pub const REFUSED: u8 = 1;
}
