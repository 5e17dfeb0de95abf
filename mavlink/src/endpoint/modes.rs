//! The vehicle's mode as a ground station reads it (`HEARTBEAT`), and the lines that tell what
//! the stack does (`STATUSTEXT`, `NAMED_VALUE_INT`).
//!
//! `autopilot = MAV_AUTOPILOT_PX4`, so ground stations decode `custom_mode` with PX4's layout:
//! `custom_mode = main_mode << 16 | sub_mode << 24` (the low 16 bits are PX4's reserved ones and
//! stay 0, so a ground station that matches the whole value still finds the mode). The stack's
//! state, most severe first ([`flight_mode`]):
//!
//! | stack | failsafe bits (`core/src/failsafe.rs`) | PX4 mode | `system_status` |
//! |---|---|---|---|
//! | no state yet | | AUTO.READY | STANDBY, disarmed |
//! | motors idle (commands stale) | `COMMAND_STALE` (16) | TERMINATION | FLIGHT_TERMINATION |
//! | link to the vehicle lost | `LINK_LOST` (64) | TERMINATION | EMERGENCY |
//! | last command held open loop (no state) | `STATE_STALE` (4) | ACRO | CRITICAL |
//! | controlled descent | `DESCENT` (2) | AUTO.LAND | CRITICAL |
//! | level attitude at hover thrust | `SETPOINT_STALE` (1) | STABILIZED | CRITICAL |
//! | hover at the last position | `FIELD_STALE` (8) | AUTO.LOITER (Hold) | CRITICAL |
//! | following / blending / avoiding | none (`INVALID_INPUT` (32) alone: CRITICAL) | OFFBOARD | ACTIVE |
//!
//! With `[flight]`, and no failsafe engaged, the flight's phase (on the setpoints) decides
//! instead: on the ground (disarmed, armed, landed) AUTO.READY and STANDBY, the take-off
//! AUTO.TAKEOFF, the landing AUTO.LAND, a return AUTO.RTL, all ACTIVE; the mission as above.
//! `SAFETY_ARMED` is set once a state has come, unless the phase is disarmed or landed.
//!
//! The guidance (follow, blend, avoid: the log's `mode` column) runs on board, which PX4 calls
//! OFFBOARD. What the PX4 modes cannot say goes in `NAMED_VALUE_INT` `igc_mode` (the log's
//! `mode`, -1 before the first field sample) and `igc_failsafe` (the log's `failsafe` bit mask)
//! with each heartbeat, and a `STATUSTEXT` on every change ([`describe`]).

use igc::failsafe;
use mav::MavMessage;
use mavlink::dialects::common as mav;

/// PX4's main modes (`px4_custom_mode.h`).
pub mod px4 {
    /// Main mode ACRO.
    pub const MAIN_ACRO: u8 = 5;
    /// Main mode AUTO (sub modes below).
    pub const MAIN_AUTO: u8 = 4;
    /// Main mode OFFBOARD.
    pub const MAIN_OFFBOARD: u8 = 6;
    /// Main mode STABILIZED.
    pub const MAIN_STABILIZED: u8 = 7;
    /// Main mode TERMINATION.
    pub const MAIN_TERMINATION: u8 = 10;
    /// PX4's AUTO sub-modes.
    pub const AUTO_READY: u8 = 1;
    /// AUTO sub mode TAKEOFF.
    pub const AUTO_TAKEOFF: u8 = 2;
    /// AUTO sub mode LOITER (Hold).
    pub const AUTO_LOITER: u8 = 3;
    /// AUTO sub mode RTL.
    pub const AUTO_RTL: u8 = 5;
    /// AUTO sub mode LAND.
    pub const AUTO_LAND: u8 = 6;

    /// `custom_mode` of a main and sub mode (PX4's union: reserved u16, main u8, sub u8).
    pub fn custom_mode(main: u8, sub: u8) -> u32 {
        (main as u32) << 16 | (sub as u32) << 24
    }
}

/// What the stack is doing, as the telemetry sees it (the latest samples).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Observed {
    /// A state has arrived (the vehicle flies).
    pub have_state: bool,
    /// The guidance mode of the latest field sample (0 follow, 1 blend, 2 avoid).
    pub field_mode: Option<u8>,
    /// OR of the failsafe codes of the latest state, setpoint and actuator samples (the log's
    /// `failsafe`).
    pub failsafe: failsafe::Code,
    /// The flight's phase on the latest setpoint (`igc::flight::Phase` code; 0 without
    /// `[flight]` or before the first setpoint).
    pub phase: u8,
}

/// The heartbeat's view of [`Observed`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightMode {
    /// `HEARTBEAT.base_mode`.
    pub base_mode: mav::MavModeFlag,
    /// `HEARTBEAT.custom_mode` (PX4's layout: [`px4::custom_mode`]).
    pub custom_mode: u32,
    /// `HEARTBEAT.system_status`.
    pub system_status: mav::MavState,
    /// The mode as MAVProxy names it.
    pub name: &'static str,
}

/// The PX4 mode and state of what the stack does (the table in the module docs).
pub fn flight_mode(o: &Observed) -> FlightMode {
    use mav::MavModeFlag as F;
    use mav::MavState as S;
    let auto = F::MAV_MODE_FLAG_AUTO_ENABLED
        | F::MAV_MODE_FLAG_GUIDED_ENABLED
        | F::MAV_MODE_FLAG_STABILIZE_ENABLED;
    let c = o.failsafe;
    let (main, sub, flags, status, name) = if !o.have_state {
        (
            px4::MAIN_AUTO,
            px4::AUTO_READY,
            auto,
            S::MAV_STATE_STANDBY,
            "READY",
        )
    } else if c & failsafe::COMMAND_STALE != 0 {
        (
            px4::MAIN_TERMINATION,
            0,
            F::empty(),
            S::MAV_STATE_FLIGHT_TERMINATION,
            "TERMINATION",
        )
    } else if c & failsafe::LINK_LOST != 0 {
        (
            px4::MAIN_TERMINATION,
            0,
            F::empty(),
            S::MAV_STATE_EMERGENCY,
            "TERMINATION",
        )
    } else if c & failsafe::STATE_STALE != 0 {
        (px4::MAIN_ACRO, 0, F::empty(), S::MAV_STATE_CRITICAL, "ACRO")
    } else if c & failsafe::DESCENT != 0 {
        (
            px4::MAIN_AUTO,
            px4::AUTO_LAND,
            auto,
            S::MAV_STATE_CRITICAL,
            "LAND",
        )
    } else if c & failsafe::SETPOINT_STALE != 0 {
        (
            px4::MAIN_STABILIZED,
            0,
            F::MAV_MODE_FLAG_STABILIZE_ENABLED,
            S::MAV_STATE_CRITICAL,
            "STABILIZED",
        )
    } else if c & failsafe::FIELD_STALE != 0 {
        (
            px4::MAIN_AUTO,
            px4::AUTO_LOITER,
            auto,
            S::MAV_STATE_CRITICAL,
            "LOITER",
        )
    } else {
        let status = if c == 0 {
            S::MAV_STATE_ACTIVE
        } else {
            S::MAV_STATE_CRITICAL
        };
        (px4::MAIN_OFFBOARD, 0, auto, status, "OFFBOARD")
    };
    let (main, sub, status, name) = match flight_phase(o) {
        Some((main, sub, status, name)) => (main, sub, status, name),
        None => (main, sub, status, name),
    };
    let mut base_mode = flags | F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | F::MAV_MODE_FLAG_HIL_ENABLED;
    let disarmed = matches!(
        igc::flight::Phase::from_code(o.phase),
        Some(igc::flight::Phase::Disarmed | igc::flight::Phase::Landed)
    );
    if o.have_state && !disarmed {
        base_mode |= F::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    FlightMode {
        base_mode,
        custom_mode: px4::custom_mode(main, sub),
        system_status: status,
        name,
    }
}

/// The PX4 mode of a flight phase other than the mission (`[flight]`), when no failsafe is
/// engaged: READY (STANDBY) on the ground, AUTO.TAKEOFF, AUTO.LAND, AUTO.RTL; `None`: the
/// mode of what the loops do (the table in the module docs).
fn flight_phase(o: &Observed) -> Option<(u8, u8, mav::MavState, &'static str)> {
    use igc::flight::Phase;
    use mav::MavState as S;
    if !o.have_state || o.failsafe != 0 {
        return None;
    }
    Some(match Phase::from_code(o.phase)? {
        Phase::Disarmed | Phase::Armed | Phase::Landed => (
            px4::MAIN_AUTO,
            px4::AUTO_READY,
            S::MAV_STATE_STANDBY,
            "READY",
        ),
        Phase::Takeoff => (
            px4::MAIN_AUTO,
            px4::AUTO_TAKEOFF,
            S::MAV_STATE_ACTIVE,
            "TAKEOFF",
        ),
        Phase::Land => (px4::MAIN_AUTO, px4::AUTO_LAND, S::MAV_STATE_ACTIVE, "LAND"),
        Phase::Return => (px4::MAIN_AUTO, px4::AUTO_RTL, S::MAV_STATE_ACTIVE, "RTL"),
        Phase::Mission => return None,
    })
}

/// One line for a `STATUSTEXT` (at most 50 characters).
pub fn describe(o: &Observed) -> String {
    let guidance = match o.field_mode {
        None => "no field yet",
        Some(0) => "following",
        Some(1) => "blending",
        Some(2) => "avoiding",
        Some(_) => "unknown field mode",
    };
    let text = if o.failsafe == 0 {
        format!("igc: {guidance}")
    } else {
        format!(
            "igc: {guidance}, failsafe {}",
            failsafe::describe(o.failsafe)
        )
    };
    text.chars().take(50).collect()
}

/// The `STATUSTEXT` of [`describe`]: `INFO`, `CRITICAL` while a failsafe is engaged.
pub fn status_text(o: &Observed) -> MavMessage {
    MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity: if o.failsafe == 0 {
            mav::MavSeverity::MAV_SEVERITY_INFO
        } else {
            mav::MavSeverity::MAV_SEVERITY_CRITICAL
        },
        text: describe(o).as_str().into(),
        ..Default::default()
    })
}

/// `HEARTBEAT` of the vehicle.
pub fn heartbeat(o: &Observed) -> mav::HEARTBEAT_DATA {
    let m = flight_mode(o);
    mav::HEARTBEAT_DATA {
        custom_mode: m.custom_mode,
        mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: m.base_mode,
        system_status: m.system_status,
        mavlink_version: 3,
    }
}

/// `NAMED_VALUE_INT`s `igc_mode` and `igc_failsafe`.
pub fn named_values(time_boot_ms: u32, o: &Observed) -> [mav::NAMED_VALUE_INT_DATA; 2] {
    [
        mav::NAMED_VALUE_INT_DATA {
            time_boot_ms,
            value: o.field_mode.map_or(-1, |m| m as i32),
            name: "igc_mode".into(),
        },
        mav::NAMED_VALUE_INT_DATA {
            time_boot_ms,
            value: o.failsafe as i32,
            name: "igc_failsafe".into(),
        },
    ]
}

#[cfg(test)]
impl Observed {
    /// A flight in guidance's follow mode with the failsafe `failsafe` (the tests' view).
    pub(crate) fn flying(failsafe: failsafe::Code) -> Observed {
        Observed {
            have_state: true,
            field_mode: Some(0),
            failsafe,
            phase: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_failsafe_bit_has_its_px4_mode_and_the_most_severe_wins() {
        use failsafe::*;
        let name = |c: failsafe::Code| flight_mode(&Observed::flying(c)).name;
        assert_eq!(flight_mode(&Observed::default()).name, "READY");
        assert_eq!(name(0), "OFFBOARD");
        assert_eq!(name(INVALID_INPUT), "OFFBOARD");
        assert_eq!(name(FIELD_STALE), "LOITER");
        assert_eq!(name(SETPOINT_STALE), "STABILIZED");
        assert_eq!(name(SETPOINT_STALE | DESCENT), "LAND");
        assert_eq!(name(STATE_STALE | SETPOINT_STALE), "ACRO");
        assert_eq!(name(COMMAND_STALE | STATE_STALE), "TERMINATION");
        assert_eq!(name(LINK_LOST), "TERMINATION");
        let m = flight_mode(&Observed::flying(FIELD_STALE));
        // PX4's layout: main mode in byte 2, sub mode in byte 3, the low 16 bits zero.
        assert_eq!(m.custom_mode, 4 << 16 | 3 << 24);
        assert_eq!(m.system_status, mav::MavState::MAV_STATE_CRITICAL);
        assert_eq!(flight_mode(&Observed::flying(0)).custom_mode, 6 << 16);
        assert_eq!(
            flight_mode(&Observed::flying(0)).system_status,
            mav::MavState::MAV_STATE_ACTIVE
        );
        assert_eq!(
            flight_mode(&Observed::flying(INVALID_INPUT)).system_status,
            mav::MavState::MAV_STATE_CRITICAL
        );
        for c in 0..=2047u16 {
            let m = flight_mode(&Observed::flying(c));
            assert_eq!(m.custom_mode & 0xFFFF, 0);
            assert!(m
                .base_mode
                .contains(mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
            assert!(m
                .base_mode
                .contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        }
        let hb = heartbeat(&Observed::flying(0));
        assert_eq!(hb.autopilot, mav::MavAutopilot::MAV_AUTOPILOT_PX4);
        assert!(!flight_mode(&Observed::default())
            .base_mode
            .contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    }

    #[test]
    fn the_status_line_names_guidance_and_failsafes() {
        let mut o = Observed::flying(0);
        assert_eq!(describe(&o), "igc: following");
        o.field_mode = Some(2);
        o.failsafe = failsafe::FIELD_STALE | failsafe::INVALID_INPUT;
        assert_eq!(
            describe(&o),
            "igc: avoiding, failsafe field-stale+invalid-input"
        );
        o.failsafe = 127;
        assert!(describe(&o).chars().count() <= 50);
    }
}
