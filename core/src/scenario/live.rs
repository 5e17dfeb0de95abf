//! What a live parameter ([`Param`]) is in a scenario: the value it reads there, and the
//! scenario with a value changed, checked by the file's own rules.

use super::{Invalid, Scenario, YawSpec};
use crate::param::{Param, ParamSet};

/// The live parameters that are plain numbers of the file, each with its place in a
/// [`Scenario`]: one table, read by [`number`] and written by [`number_mut`].
macro_rules! numbers {
    ($($param:ident => $part:ident . $key:ident),* $(,)?) => {
        /// The plain number `param` is in `sc`; `None` for a parameter that is not one.
        fn number(param: Param, sc: &Scenario) -> Option<f64> {
            match param {
                $(Param::$param => Some(sc.$part.$key),)*
                _ => None,
            }
        }

        /// Where the plain number `param` is in `sc`; `None` for a parameter that is not one.
        fn number_mut(param: Param, sc: &mut Scenario) -> Option<&mut f64> {
            match param {
                $(Param::$param => Some(&mut sc.$part.$key),)*
                _ => None,
            }
        }
    };
}

numbers! {
    VR => gains.v_r,
    KG => gains.k_g,
    KP => gains.k_p,
    KVi => gains.k_vi,
    KV => gains.k_v,
    KO => gains.k_o,
    KWi => gains.k_wi,
    KW => gains.k_w,
    Lambda => field.lambda,
    DIn => field.d_in,
    DIn0 => field.d_in0,
    MaxFieldRate => field.max_field_rate,
    JacobianStepP => field.jacobian_step_p,
    JacobianStepT => field.jacobian_step_t,
    MaxTiltDeg => control.max_tilt_deg,
    MinAccel => control.min_accel,
    MaxThrust => control.max_thrust,
}

/// The value of `param` in `sc`; `None` when the scenario does not have it (`max_thrust`
/// unlimited, `psi_d` with the yaw from the field).
fn value_of(param: Param, sc: &Scenario) -> Option<f64> {
    let c = &sc.control;
    match param {
        // The value in use: `k_g` unless set.
        Param::KGObstacle => Some(sc.field.k_g_obstacle.unwrap_or(sc.gains.k_g)),
        Param::MaxThrust => c.max_thrust.is_finite().then_some(c.max_thrust),
        Param::PsiD => match c.yaw {
            YawSpec::Fixed { psi_d } => Some(psi_d),
            YawSpec::Field => None,
        },
        Param::FlightCommand => sc.flight.as_ref().map(|f| f.command),
        _ => number(param, sc),
    }
}

/// Writes `value` into `sc` (unchecked: [`Scenario::with_param`] checks).
fn write(param: Param, sc: &mut Scenario, value: f64) {
    match param {
        Param::KGObstacle => sc.field.k_g_obstacle = Some(value),
        Param::PsiD => sc.control.yaw = YawSpec::Fixed { psi_d: value },
        Param::FlightCommand => sc.flight.get_or_insert_with(Default::default).command = value,
        _ => {
            if let Some(number) = number_mut(param, sc) {
                *number = value;
            }
        }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_reads_back_what_is_written() {
        // A parameter missing from both the table and the special cases would read `None`.
        let mut sc = crate::testing::shipped("paper-simulink");
        for (i, p) in Param::ALL.into_iter().enumerate() {
            let value = 0.5 + i as f64;
            write(p, &mut sc, value);
            assert_eq!(value_of(p, &sc), Some(value), "{}", p.name());
        }
        let set = ParamSet::from_scenario(&sc);
        assert_eq!(set.iter().count(), Param::ALL.len());
    }
}
