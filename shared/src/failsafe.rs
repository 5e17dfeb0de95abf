//! Failsafe codes and input checks shared by every process.
//!
//! A code is a bit mask, so causes that are active together are all visible: the `failsafe`
//! byte of each sample, and the `failsafe` column of `log.csv` (the OR of the latest sample of
//! every topic), carry it. 0 means nominal.

/// Inner loop: setpoint older than its budget; holds a level attitude at hover thrust.
pub const SETPOINT_STALE: u8 = 1 << 0;
/// Inner loop: the hold lasted `hold_s`; a controlled descent at `descent_speed`.
pub const DESCENT: u8 = 1 << 1;
/// Inner loop: state older than its budget; publishes the safe command (hover thrust, no
/// torque, zero body rates).
pub const STATE_STALE: u8 = 1 << 2;
/// Outer loop: field older than its budget; hovers at the last position.
pub const FIELD_STALE: u8 = 1 << 3;
/// Plant or bridge: command older than its budget; motors to idle.
pub const COMMAND_STALE: u8 = 1 << 4;
/// An input sample was rejected (non-finite or out of range) and treated as missing.
pub const INVALID_INPUT: u8 = 1 << 5;
/// Bridge: the MAVLink link was silent for longer than its budget.
pub const LINK_LOST: u8 = 1 << 6;

/// Names of the bits, in bit order, for reports and the status line.
pub const NAMES: [&str; 7] = [
    "setpoint-stale",
    "descent",
    "state-stale",
    "field-stale",
    "command-stale",
    "invalid-input",
    "link-lost",
];

/// `"setpoint-stale+descent"`, or `"none"`.
pub fn describe(code: u8) -> String {
    let names: Vec<&str> = NAMES
        .iter()
        .enumerate()
        .filter(|(bit, _)| code & (1 << bit) != 0)
        .map(|(_, name)| *name)
        .collect();
    if names.is_empty() {
        "none".to_string()
    } else {
        names.join("+")
    }
}

/// True when every value is finite and no magnitude exceeds `limit` (an absurd value is as
/// unusable as a NaN: 1e300 m is not a position).
pub fn all_finite_within(values: &[f64], limit: f64) -> bool {
    values.iter().all(|v| v.is_finite() && v.abs() <= limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describe_names_every_bit_and_none() {
        assert_eq!(describe(0), "none");
        assert_eq!(describe(SETPOINT_STALE | DESCENT), "setpoint-stale+descent");
        assert_eq!(describe(LINK_LOST), "link-lost");
        assert_eq!(describe(0xff).matches('+').count(), NAMES.len() - 1);
    }

    #[test]
    fn non_finite_and_absurd_values_are_rejected() {
        assert!(all_finite_within(&[0.0, -3.0, 1e3], 1e6));
        assert!(!all_finite_within(&[0.0, f64::NAN], 1e6));
        assert!(!all_finite_within(&[f64::INFINITY], 1e6));
        assert!(!all_finite_within(&[1e300], 1e6));
    }
}
