//! What a live parameter ([`Param`]) is in a scenario: the value it reads there, and the
//! scenario with a value changed, checked by the file's own rules.

use super::{Invalid, Scenario, YawSpec};
use crate::param::{Param, ParamSet};

/// The value of `param` in `sc`; `None` when the scenario does not have it (`max_thrust`
/// unlimited, `psi_d` with the yaw from the field).
fn value_of(param: Param, sc: &Scenario) -> Option<f64> {
    let (g, f, c) = (&sc.gains, &sc.field, &sc.control);
    Some(match param {
        Param::VR => g.v_r,
        Param::KG => g.k_g,
        Param::KP => g.k_p,
        Param::KVi => g.k_vi,
        Param::KV => g.k_v,
        Param::KO => g.k_o,
        Param::KWi => g.k_wi,
        Param::KW => g.k_w,
        Param::Lambda => f.lambda,
        Param::DIn => f.d_in,
        Param::DIn0 => f.d_in0,
        // The value in use: `k_g` unless set.
        Param::KGObstacle => f.k_g_obstacle.unwrap_or(g.k_g),
        Param::MaxFieldRate => f.max_field_rate,
        Param::JacobianStepP => f.jacobian_step_p,
        Param::JacobianStepT => f.jacobian_step_t,
        Param::MaxTiltDeg => c.max_tilt_deg,
        Param::MinAccel => c.min_accel,
        Param::MaxThrust if c.max_thrust.is_finite() => c.max_thrust,
        Param::MaxThrust => return None,
        Param::PsiD => match c.yaw {
            YawSpec::Fixed { psi_d } => psi_d,
            YawSpec::Field => return None,
        },
    })
}

/// Writes `value` into `sc` (unchecked: [`Scenario::with_param`] checks).
fn write(param: Param, sc: &mut Scenario, value: f64) {
    let (g, f, c) = (&mut sc.gains, &mut sc.field, &mut sc.control);
    match param {
        Param::VR => g.v_r = value,
        Param::KG => g.k_g = value,
        Param::KP => g.k_p = value,
        Param::KVi => g.k_vi = value,
        Param::KV => g.k_v = value,
        Param::KO => g.k_o = value,
        Param::KWi => g.k_wi = value,
        Param::KW => g.k_w = value,
        Param::Lambda => f.lambda = value,
        Param::DIn => f.d_in = value,
        Param::DIn0 => f.d_in0 = value,
        Param::KGObstacle => f.k_g_obstacle = Some(value),
        Param::MaxFieldRate => f.max_field_rate = value,
        Param::JacobianStepP => f.jacobian_step_p = value,
        Param::JacobianStepT => f.jacobian_step_t = value,
        Param::MaxTiltDeg => c.max_tilt_deg = value,
        Param::MinAccel => c.min_accel = value,
        Param::MaxThrust => c.max_thrust = value,
        Param::PsiD => c.yaw = YawSpec::Fixed { psi_d: value },
    }
}

/// Why a change was not made.
#[derive(Debug, Clone, PartialEq)]
pub enum Refused {
    /// No such parameter (or the scenario does not have it).
    Unknown(String),
    /// The value breaks a rule of the scenario: the key and the rule.
    Invalid(Invalid),
}

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refused::Unknown(name) => write!(f, "`{name}`: no such parameter in this scenario"),
            Refused::Invalid(inv) => write!(f, "{inv}"),
        }
    }
}

impl Scenario {
    /// The scenario with `set`'s values, checked by the rules of the file's `[gains]`, `[field]`
    /// and `[control]`.
    pub fn tuned(&self, set: &ParamSet) -> Result<Scenario, Invalid> {
        let mut sc = self.clone();
        for (p, v) in set.iter() {
            if value_of(p, self).is_some() {
                write(p, &mut sc, v);
            }
        }
        sc.check_tunable()?;
        Ok(sc)
    }

    /// The scenario with `param` set to `value`, checked by the same rules as a file.
    pub fn with_param(&self, param: Param, value: f64) -> Result<Scenario, Refused> {
        if value_of(param, self).is_none() {
            return Err(Refused::Unknown(param.name().to_string()));
        }
        let mut sc = self.clone();
        write(param, &mut sc, value);
        sc.check_tunable().map_err(Refused::Invalid)?;
        Ok(sc)
    }
}

impl Scenario {
    /// The value of `param` in this scenario; `None` when it does not have it.
    pub fn param(&self, param: Param) -> Option<f64> {
        value_of(param, self)
    }
}

impl ParamSet {
    /// The values of every parameter `sc` has.
    pub fn from_scenario(sc: &Scenario) -> ParamSet {
        let mut set = ParamSet::EMPTY;
        for p in Param::ALL {
            if let Some(v) = value_of(p, sc) {
                set.insert(p, v);
            }
        }
        set
    }
}
