//! The vehicle side of a ground station's link (`igc-gcs`): what the stack tells a ground station
//! and how it answers the microservices a ground station uses (heartbeat and mode, commands,
//! parameters, missions, FTP, time sync), as PX4 answers them. Pure: messages in, messages out;
//! the process does the I/O and never waits for a ground station.
//!
//! # Mode (HEARTBEAT)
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
//! The guidance (follow, blend, avoid: the log's `mode` column) runs on board, which PX4 calls
//! OFFBOARD. What the PX4 modes cannot say goes in `NAMED_VALUE_INT` `igc_mode` (the log's
//! `mode`, -1 before the first field sample) and `igc_failsafe` (the log's `failsafe` bit mask)
//! with each heartbeat, and a `STATUSTEXT` on every change ([`describe`]).
//!
//! # What is answered
//!
//! Messages for another system, or for a component other than 1 (the autopilot) or 0 (all), are
//! not for this vehicle and get no answer (PX4 does the same). What would change the vehicle
//! reaches [`Endpoint::handle`] only from the configured ground station: `igc-gcs` puts
//! [`crate::gate`] in front of it.
//!
//! - `COMMAND_LONG` / `COMMAND_INT`: a `COMMAND_ACK` for every one, also for command ids the
//!   dialect does not know ([`command_ack_frame`]). Accepted: `REQUEST_MESSAGE` (512) of the
//!   messages in [`SERVED`], `REQUEST_AUTOPILOT_CAPABILITIES` (520) and `GET_HOME_POSITION`
//!   (410), both superseded by `REQUEST_MESSAGE` but still sent by ground stations: the ACK,
//!   then the message. `REQUEST_MESSAGE` of a
//!   state-based message before the first state: `TEMPORARILY_REJECTED`. Everything else:
//!   `UNSUPPORTED` (the stack takes no commands: no arming, no mode changes, no message rates).
//! - Parameters: `PARAM_REQUEST_LIST` and `PARAM_REQUEST_READ` (by name or index) answer
//!   `PARAM_VALUE` ([`Params`]). `PARAM_SET` changes the running set (`igc::tuning`): a value
//!   the scenario's rules refuse is answered at once with the unchanged value and a `STATUSTEXT`
//!   naming the rule; an accepted one goes to the plant's slot ([`Endpoint::outbox`]), and the
//!   `PARAM_VALUE` with the new value follows when the change is in force
//!   ([`Endpoint::on_params`]), with a `STATUSTEXT` giving the plant time it is in force from.
//!   Any change (a scenario's script too) is announced with a `PARAM_VALUE`, as PX4 does. At
//!   most [`MAX_PENDING_SETS`] sets are on their way; one beyond is refused at once (`busy`). A
//!   set not back within [`PARAM_SET_TIMEOUT_NS`] (the flight is over) is answered with the
//!   value in force; one whose change went unseen (a gap in `igc/params`) likewise, once a
//!   later one comes back. A `param_type` other than REAL32 (every parameter here is one) is
//!   refused as PX4 refuses a type mismatch, also a type the dialect does not define
//!   ([`Incoming::UnknownParamType`]). `PARAM_EXT_REQUEST_LIST` / `_READ` answer
//!   `PARAM_EXT_VALUE`; `PARAM_EXT_SET` is refused with `PARAM_EXT_ACK` `VALUE_UNSUPPORTED`.
//!   Unknown names and indices: a `STATUSTEXT`, no `PARAM_VALUE`. Every `STATUSTEXT` fits its
//!   50 bytes in ASCII, numbers in `%g` notation ([`crate::text`]).
//! - Missions (any `mission_type`): `MISSION_REQUEST_LIST` answers `MISSION_COUNT` 0;
//!   `MISSION_COUNT` (an upload) `MISSION_ACK` `DENIED`; `MISSION_CLEAR_ALL` `MISSION_ACK`
//!   `ACCEPTED` (there is nothing to clear); `MISSION_REQUEST(_INT)` `MISSION_ACK`
//!   `INVALID_SEQUENCE` (there are no items).
//! - FTP (`FILE_TRANSFER_PROTOCOL`): there is no file system. `TerminateSession` and
//!   `ResetSessions` are ACKed (no session is open); every other opcode is NAKed
//!   ([`ftp_answer`]), so a client gives up at once instead of retrying.
//! - `TIMESYNC` requests (`tc1 = 0`): answered with this process's clock (ns since it started).

use crate::hil::{self, geodetic, ned_from_enu, q_ned_frd, rates_frd, Home};
use crate::text;
use igc::failsafe;
use igc::msg::{ParamRequestMsg, ParamsMsg};
use igc::plant::PlantState;
use igc::scenario::Scenario;
use igc::tuning::{self, Param, ParamSet};
use mavlink::dialects::common as mav;
use mavlink::{MavHeader, Message};
use serde::Serialize;

pub use mav::MavMessage;

/// The autopilot's component id (`MAV_COMP_ID_AUTOPILOT1`).
pub const COMPONENT: u8 = 1;

/// PX4's main modes (`px4_custom_mode.h`).
pub mod px4 {
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    pub const MAIN_TERMINATION: u8 = 10;
    /// PX4's AUTO sub-modes.
    pub const AUTO_READY: u8 = 1;
    pub const AUTO_LOITER: u8 = 3;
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
    pub failsafe: u8,
}

/// The heartbeat's view of [`Observed`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightMode {
    pub base_mode: mav::MavModeFlag,
    pub custom_mode: u32,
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
    let mut base_mode = flags | F::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | F::MAV_MODE_FLAG_HIL_ENABLED;
    if o.have_state {
        base_mode |= F::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    FlightMode {
        base_mode,
        custom_mode: px4::custom_mode(main, sub),
        system_status: status,
        name,
    }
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

/// `SYS_STATUS`: the stack's parts as PX4's sensor bits, present and enabled always, healthy
/// unless a failsafe code says otherwise:
///
/// - the state (`3D_GYRO`, `3D_ACCEL`, `3D_MAG`: attitude and rates; `GPS`: position): the
///   plant's or bridge's state, unhealthy with `STATE_STALE`, `LINK_LOST`, `INVALID_INPUT`
///   and before the first state;
/// - the inner loop (`ANGULAR_RATE_CONTROL`, `ATTITUDE_STABILIZATION`, `YAW_POSITION`):
///   unhealthy with `STATE_STALE`;
/// - the outer loop and guidance (`Z_ALTITUDE_CONTROL`, `XY_POSITION_CONTROL`): unhealthy with
///   `SETPOINT_STALE`, `DESCENT`, `FIELD_STALE`;
/// - `MOTOR_OUTPUTS`: unhealthy with `COMMAND_STALE` and `LINK_LOST`;
/// - `PREARM_CHECK`: healthy with no failsafe at all.
///
/// No battery is modelled: voltage `UINT16_MAX`, current -1, remaining -1 (the protocol's
/// "unknown").
pub fn sys_status(o: &Observed) -> mav::SYS_STATUS_DATA {
    use mav::MavSysStatusSensor as B;
    let state = B::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | B::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | B::MAV_SYS_STATUS_SENSOR_3D_MAG
        | B::MAV_SYS_STATUS_SENSOR_GPS;
    let inner = B::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | B::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | B::MAV_SYS_STATUS_SENSOR_YAW_POSITION;
    let outer =
        B::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | B::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL;
    let motors = B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
    let prearm = B::MAV_SYS_STATUS_PREARM_CHECK;
    let present = state | inner | outer | motors | prearm;
    let c = o.failsafe;
    // No geofence: reported healthy (not breached) though absent, as ArduPilot does, so that
    // ground stations do not announce a breach.
    let mut health = present | B::MAV_SYS_STATUS_GEOFENCE;
    if !o.have_state
        || c & (failsafe::STATE_STALE | failsafe::LINK_LOST | failsafe::INVALID_INPUT) != 0
    {
        health.remove(state);
    }
    if c & failsafe::STATE_STALE != 0 {
        health.remove(inner);
    }
    if c & (failsafe::SETPOINT_STALE | failsafe::DESCENT | failsafe::FIELD_STALE) != 0 {
        health.remove(outer);
    }
    if c & (failsafe::COMMAND_STALE | failsafe::LINK_LOST) != 0 {
        health.remove(motors);
    }
    if c != 0 || !o.have_state {
        health.remove(prearm);
    }
    mav::SYS_STATUS_DATA {
        onboard_control_sensors_present: present,
        onboard_control_sensors_enabled: present,
        onboard_control_sensors_health: health,
        voltage_battery: u16::MAX,
        current_battery: -1,
        battery_remaining: -1,
        ..Default::default()
    }
}

/// `EXTENDED_SYS_STATE`: in the air once states arrive (the plant has no ground: the scenario
/// starts airborne and the vehicle flies until the run ends), undefined before.
pub fn extended_sys_state(o: &Observed) -> mav::EXTENDED_SYS_STATE_DATA {
    mav::EXTENDED_SYS_STATE_DATA {
        vtol_state: mav::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state: if o.have_state {
            mav::MavLandedState::MAV_LANDED_STATE_IN_AIR
        } else {
            mav::MavLandedState::MAV_LANDED_STATE_UNDEFINED
        },
    }
}

/// `ATTITUDE`: roll, pitch, yaw (rad, FRD body to NED, Z-Y-X) and FRD body rates.
pub fn attitude(time_boot_ms: u32, x: &PlantState) -> mav::ATTITUDE_DATA {
    let (roll, pitch, yaw) = q_ned_frd(&x.o).euler_angles();
    let w = rates_frd(&x.o, &x.omega_world);
    mav::ATTITUDE_DATA {
        time_boot_ms,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
    }
}

fn cm_per_s(v: f64) -> i16 {
    (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// `GLOBAL_POSITION_INT` about `home` (flat earth, as `HIL_STATE_QUATERNION`): altitude above
/// mean sea level and above home (mm), NED velocity (cm/s), heading (cdeg, 0..35999, NED yaw).
pub fn global_position_int(
    time_boot_ms: u32,
    x: &PlantState,
    home: &Home,
) -> mav::GLOBAL_POSITION_INT_DATA {
    let (lat, lon, alt) = geodetic(home, &x.p);
    let v = ned_from_enu(&x.v);
    let (_, _, yaw) = q_ned_frd(&x.o).euler_angles();
    let hdg = (yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u32 % 36000;
    mav::GLOBAL_POSITION_INT_DATA {
        time_boot_ms,
        lat,
        lon,
        alt,
        relative_alt: (x.p.z * 1e3)
            .round()
            .clamp(i32::MIN as f64, i32::MAX as f64) as i32,
        vx: cm_per_s(v.x),
        vy: cm_per_s(v.y),
        vz: cm_per_s(v.z),
        hdg: hdg as u16,
    }
}

fn home_e7(home: &Home) -> (i32, i32, i32) {
    geodetic(home, &nalgebra::Vector3::zeros())
}

/// `HOME_POSITION`: the scenario's home, which is the local frame's origin (x = y = z = 0).
pub fn home_position(home: &Home) -> mav::HOME_POSITION_DATA {
    let (latitude, longitude, altitude) = home_e7(home);
    mav::HOME_POSITION_DATA {
        latitude,
        longitude,
        altitude,
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    }
}

/// `GPS_GLOBAL_ORIGIN`: the local frame's origin (the scenario's home).
pub fn gps_global_origin(home: &Home) -> mav::GPS_GLOBAL_ORIGIN_DATA {
    let (latitude, longitude, altitude) = home_e7(home);
    mav::GPS_GLOBAL_ORIGIN_DATA {
        latitude,
        longitude,
        altitude,
        ..Default::default()
    }
}

/// `flight_sw_version` of a `major.minor.patch` version: PX4's layout, bytes major, minor, patch,
/// type (`FIRMWARE_VERSION_TYPE_DEV`, 0).
pub fn sw_version(version: &str) -> u32 {
    let mut parts = version
        .split(['.', '-', '+'])
        .map(|p| p.parse::<u8>().unwrap_or(0));
    let (a, b, c) = (
        parts.next().unwrap_or(0),
        parts.next().unwrap_or(0),
        parts.next().unwrap_or(0),
    );
    (a as u32) << 24 | (b as u32) << 16 | (c as u32) << 8
}

/// `AUTOPILOT_VERSION`: this crate's version as the flight software's, MAVLink 2, float
/// parameters, `COMMAND_INT`; `uid` = the system id (non-zero), no vendor or product.
pub fn autopilot_version(system_id: u8) -> mav::AUTOPILOT_VERSION_DATA {
    #[allow(deprecated)] // PARAM_FLOAT: PX4 sets it, and MAVSDK reads it
    let capabilities = mav::MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
        | mav::MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mav::MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT;
    let mut custom = [0u8; 8];
    custom[..3].copy_from_slice(b"igc");
    mav::AUTOPILOT_VERSION_DATA {
        capabilities,
        uid: system_id as u64,
        flight_sw_version: sw_version(env!("CARGO_PKG_VERSION")),
        flight_custom_version: custom,
        ..Default::default()
    }
}

/// The parameters a ground station reads: the live parameters of `igc::tuning` the scenario
/// has, float32, named as the scenario's keys (all at most 16 characters), in this order:
///
/// `v_r k_g k_p k_vi k_v k_o k_wi k_w` (`[gains]`), `lambda d_in d_in0 k_g_obstacle
/// max_field_rate jacobian_step_p jacobian_step_t` (`[field]`; `k_g_obstacle` is the value in
/// use, `k_g` unless set), `max_tilt_deg min_accel` (`[control]`), `max_thrust` (only when
/// finite), `psi_d` (only with `yaw.mode = "fixed"`).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    entries: Vec<(Param, f32)>,
}

impl Params {
    pub fn from_scenario(sc: &Scenario) -> Params {
        Params::from_set(&ParamSet::from_scenario(sc))
    }

    pub fn from_set(set: &ParamSet) -> Params {
        Params {
            entries: set.iter().map(|(p, v)| (p, v as f32)).collect(),
        }
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// `(name, value)` in index order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f32)> + '_ {
        self.entries.iter().map(|(p, v)| (p.name(), *v))
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.entries.iter().position(|(p, _)| p.name() == name)
    }

    fn index_of_param(&self, param: Param) -> Option<usize> {
        self.entries.iter().position(|(p, _)| *p == param)
    }

    /// `PARAM_VALUE` of the parameter at `index`.
    pub fn value(&self, index: usize) -> Option<mav::PARAM_VALUE_DATA> {
        let (param, value) = *self.entries.get(index)?;
        Some(mav::PARAM_VALUE_DATA {
            param_value: value,
            param_count: self.entries.len() as u16,
            param_index: index as u16,
            param_id: param.name().into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }
}

/// How long a `PARAM_SET` waits for the plant's slot to put it in force, ns (wall). The slot
/// takes one request per state (`tuning::REQUESTS_PER_STATE`), so with at most
/// [`MAX_PENDING_SETS`] on their way a set is in force within 64 ms of a 1 kHz flight: a set
/// still waiting after this long waits for a plant that stalled or ended.
pub const PARAM_SET_TIMEOUT_NS: i64 = 2_000_000_000;

/// `PARAM_SET`s on their way to the plant's slot at once. A set beyond them is refused at once
/// (the unchanged value and `busy`), so the request queue (`ipc::QUEUE_DEPTH`) never
/// overflows and every set the plant takes comes back while this endpoint waits for it.
pub const MAX_PENDING_SETS: usize = 64;

/// A `PARAM_SET` sent on to the plant's slot, not yet in force.
#[derive(Debug, Clone, Copy)]
struct PendingSet {
    id: u32,
    param: Param,
    value: f32,
    asked_ns: i64,
    /// The same set asked again while it was on its way (answered with it).
    retries: u64,
}

/// A refusal as a ground station shows it: `{name} refused: {rule}` in at most 50 ASCII bytes
/// with every number in `%g` notation, in fewer words when the rule is long; the value asked
/// for is never cut ([`crate::text::fit`]).
fn refusal_text(name: &str, value: f64, r: &tuning::Refused) -> String {
    let rule = match r {
        tuning::Refused::Invalid(inv) => text::numbers_g(&inv.message),
        other => other.to_string(),
    };
    text::fit(
        &[format!("{name} refused: {rule}")],
        &format!("{name} {} refused", text::g(value)),
    )
}

/// `PARAM_VALUE`'s type names (`MAV_PARAM_TYPE`), `type N` for a number it does not define.
fn param_type_name(t: u8) -> String {
    match t {
        1 => "UINT8".into(),
        2 => "INT8".into(),
        3 => "UINT16".into(),
        4 => "INT16".into(),
        5 => "UINT32".into(),
        6 => "INT32".into(),
        7 => "UINT64".into(),
        8 => "INT64".into(),
        9 => "REAL32".into(),
        10 => "REAL64".into(),
        n => format!("type {n}"),
    }
}

/// A set whose type is not the parameter's (PX4 refuses it: every parameter here is REAL32).
fn type_mismatch_text(name: &str, param_type: u8) -> String {
    let t = param_type_name(param_type);
    text::fit(
        &[
            format!("{name} refused: {t} sent, it is REAL32"),
            format!("{name}: {t} refused, it is REAL32"),
        ],
        &format!("{name}: {t} refused"),
    )
}

/// The announcement of a change in force: old and new value, the plant time from which, who
/// asked; fewer words when the name is long.
fn change_text(name: &str, m: &ParamsMsg) -> String {
    let (old, new, t) = (text::g(m.previous), text::g(m.requested), m.header.t);
    let who = tuning::source::name(m.source);
    text::fit(
        &[
            format!("param {name}: {old} -> {new} in force from t = {t:.3} s ({who})"),
            format!("{name}: {old} -> {new} from t = {t:.3} s ({who})"),
            format!("{name}: {old} -> {new} from t={t:.3}s"),
            format!("{name}: {old} -> {new}"),
        ],
        &format!("{name} = {new}"),
    )
}

/// A float as `PARAM_EXT_VALUE` carries it: its bytes (little endian) first.
fn ext_bytes(v: f32) -> [u8; 128] {
    let mut b = [0u8; 128];
    b[..4].copy_from_slice(&v.to_le_bytes());
    b
}

/// The name in a `param_id` (NUL-terminated unless 16 characters long).
pub(crate) fn param_name(id: &[u8; 16]) -> String {
    let end = id.iter().position(|&b| b == 0).unwrap_or(16);
    String::from_utf8_lossy(&id[..end]).into_owned()
}

/// Messages that `REQUEST_MESSAGE` serves (ids): HEARTBEAT, SYS_STATUS, ATTITUDE,
/// ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_GLOBAL_ORIGIN,
/// AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE.
pub const SERVED: [u32; 10] = [0, 1, 30, 31, 32, 33, 49, 148, 242, 245];

/// The four ids of [`SERVED`] that need a state (ATTITUDE, ATTITUDE_QUATERNION,
/// LOCAL_POSITION_NED, GLOBAL_POSITION_INT).
const NEEDS_STATE: [u32; 4] = [30, 31, 32, 33];

/// FTP opcodes and NAK error codes (the FTP microservice).
pub mod ftp {
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
    pub const ERR_FAIL: u8 = 1;
    pub const ERR_INVALID_SESSION: u8 = 4;
    pub const ERR_UNKNOWN_COMMAND: u8 = 7;
    pub const ERR_FILE_NOT_FOUND: u8 = 10;
}

/// The answer to an FTP request payload (`seq` u16, `session`, `opcode`, `size`, `req_opcode`,
/// `burst_complete`, padding, `offset` u32, data): `seq + 1`, the request's session and opcode
/// as `req_opcode`. No files: `ListDirectory` (3), `OpenFileRO` (4), `RemoveFile` (8),
/// `RemoveDirectory` (10), `TruncateFile` (12), `Rename` (13), `CalcFileCRC32` (14) NAK
/// `FileNotFound`; `ReadFile` (5), `WriteFile` (7), `BurstReadFile` (15) `InvalidSession`;
/// `CreateFile` (6), `CreateDirectory` (9), `OpenFileWO` (11) `Fail` (read only); anything
/// else `UnknownCommand`. `TerminateSession` and `ResetSessions` are ACKed.
pub fn ftp_answer(request: &[u8; 251]) -> [u8; 251] {
    let seq = u16::from_le_bytes([request[0], request[1]]).wrapping_add(1);
    let opcode = request[3];
    let mut out = [0u8; 251];
    out[..2].copy_from_slice(&seq.to_le_bytes());
    out[2] = request[2];
    out[5] = opcode;
    match opcode {
        ftp::TERMINATE_SESSION | ftp::RESET_SESSIONS => {
            out[3] = ftp::ACK;
        }
        _ => {
            out[3] = ftp::NAK;
            out[4] = 1;
            out[12] = match opcode {
                3 | 4 | 8 | 10 | 12 | 13 | 14 => ftp::ERR_FILE_NOT_FOUND,
                5 | 7 | 15 => ftp::ERR_INVALID_SESSION,
                6 | 9 | 11 => ftp::ERR_FAIL,
                _ => ftp::ERR_UNKNOWN_COMMAND,
            };
        }
    }
    out
}

/// Messages the endpoint sent, by kind (what a budget of `igc-gcs` then withheld is counted in
/// `inbound::LimitCounters::withheld`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Sent {
    pub total: u64,
    pub param_value: u64,
    pub param_ext_value: u64,
    pub param_ext_ack: u64,
    pub statustext: u64,
    pub command_ack: u64,
    pub mission: u64,
    pub ftp: u64,
    pub timesync: u64,
    /// Messages a command asked for (`REQUEST_MESSAGE` and the like).
    pub requested_message: u64,
}

impl Sent {
    /// Counts `answers` by kind.
    pub fn count(&mut self, answers: &[Answer]) {
        for a in answers {
            self.total += 1;
            let kind = match a {
                Answer::UnsupportedCommand { .. } => &mut self.command_ack,
                Answer::Message(m) => match m {
                    MavMessage::PARAM_VALUE(_) => &mut self.param_value,
                    MavMessage::PARAM_EXT_VALUE(_) => &mut self.param_ext_value,
                    MavMessage::PARAM_EXT_ACK(_) => &mut self.param_ext_ack,
                    MavMessage::STATUSTEXT(_) => &mut self.statustext,
                    MavMessage::COMMAND_ACK(_) => &mut self.command_ack,
                    MavMessage::MISSION_ACK(_) | MavMessage::MISSION_COUNT(_) => &mut self.mission,
                    MavMessage::FILE_TRANSFER_PROTOCOL(_) => &mut self.ftp,
                    MavMessage::TIMESYNC(_) => &mut self.timesync,
                    _ => &mut self.requested_message,
                },
            };
            *kind += 1;
        }
    }
}

/// What the endpoint saw and did, for the exit report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Requests for this vehicle, and the requests among them that got an answer (at once,
    /// or a `PARAM_SET`'s when its change came back, its answer was found lost, or its wait
    /// ran out); a set still on its way at the end is neither.
    pub requests: u64,
    pub answered: u64,
    /// What was sent in answer to requests, by kind.
    pub answers: Sent,
    /// What was sent for changes no request here asked for (a script's: PX4 announces every
    /// change), by kind.
    pub announcements: Sent,
    /// Addressed to another system or component.
    pub not_for_us: u64,
    pub commands: u64,
    pub commands_accepted: u64,
    pub param_reads: u64,
    /// `PARAM_SET`s in force (also one asking for the value in force), and refused (a rule,
    /// the type, the plant's slot).
    pub param_sets: u64,
    pub param_sets_refused: u64,
    /// Refused at once: [`MAX_PENDING_SETS`] sets were on their way.
    pub param_sets_busy: u64,
    /// Not back within [`PARAM_SET_TIMEOUT_NS`]: answered with the value in force then (a
    /// later change is announced when it comes).
    pub param_sets_timed_out: u64,
    /// Their change came and went unseen (a gap in `igc/params`): answered with the value in
    /// force once a later set of ours came back.
    pub param_sets_answer_lost: u64,
    /// `PARAM_EXT_REQUEST_LIST`, `PARAM_EXT_REQUEST_READ`, `PARAM_EXT_SET` (each answered:
    /// values, or `PARAM_EXT_ACK` `VALUE_UNSUPPORTED` for a set).
    pub param_ext_requests: u64,
    /// Changes received from `igc/params`, and those never received (gaps in their numbers).
    pub param_changes_seen: u64,
    pub param_changes_lost: u64,
    pub mission_requests: u64,
    pub ftp_requests: u64,
    pub timesyncs: u64,
    /// Heartbeats of ground stations (and other messages that ask nothing).
    pub other: u64,
}

/// One frame that arrived: its header and message, or (a command the dialect cannot decode)
/// its id and the raw payload.
// Almost every value is the large variant: boxing it would only add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    Message(MavHeader, MavMessage),
    /// `PARAM_SET` (23) or `PARAM_EXT_SET` (323) whose `param_type` the dialect does not
    /// define (0, or past the last): refused, never silence.
    UnknownParamType {
        header: MavHeader,
        ext: bool,
        target_system: u8,
        target_component: u8,
        param_id: [u8; 16],
        param_type: u8,
    },
    /// `COMMAND_LONG` (76) or `COMMAND_INT` (75) whose command or frame is not in the dialect.
    UnknownCommand {
        header: MavHeader,
        command: u16,
        target_system: u8,
        target_component: u8,
    },
}

/// A MAVLink 2 `COMMAND_ACK` frame for a command id the dialect does not know (the typed
/// message cannot carry it): `result` UNSUPPORTED, addressed to the sender.
pub fn command_ack_frame(system_id: u8, sequence: u8, command: u16, to: &MavHeader) -> Vec<u8> {
    let c = command.to_le_bytes();
    // command u16, result u8, progress u8, result_param2 i32, target_system, target_component.
    let mut payload = vec![
        c[0],
        c[1],
        mav::MavResult::MAV_RESULT_UNSUPPORTED as u8,
        0,
        0,
        0,
        0,
        0,
        to.system_id as u8,
        to.component_id,
    ];
    while payload.len() > 1 && payload.last() == Some(&0) {
        payload.pop();
    }
    let mut f = vec![
        crate::frame::STX_V2,
        payload.len() as u8,
        0,
        0,
        sequence,
        system_id,
        COMPONENT,
        77,
        0,
        0,
    ];
    f.extend(&payload);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(77));
    f.extend(crc.to_le_bytes());
    f
}

/// What the endpoint answers with: typed messages, or a raw frame
/// ([`command_ack_frame`]).
#[allow(clippy::large_enum_variant)] // as `Incoming`
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    Message(MavMessage),
    UnsupportedCommand { command: u16, to: MavHeader },
}

/// The vehicle endpoint: answers requests from ground stations.
#[derive(Debug, Clone)]
pub struct Endpoint {
    pub system_id: u8,
    pub params: Params,
    pub home: Home,
    pub counters: Counters,
    /// Parameter changes for the plant's slot (`igc/params/request`): the process publishes
    /// and clears them.
    pub outbox: Vec<ParamRequestMsg>,
    /// The scenario as flown, and with the parameters in force (what a change is checked on).
    base: Scenario,
    tuned: Scenario,
    /// Sent on, in the order sent (the plant's slot takes them in that order).
    pending: Vec<PendingSet>,
    /// Timed out, already answered: a change that still comes is announced, not answered.
    late: Vec<PendingSet>,
    /// Answers to sets whose changes went unseen, made while taking a later change.
    lost_answers: Vec<Answer>,
    next_id: u32,
    /// The number (`header.seq`) the next change on `igc/params` should have (the service
    /// keeps its history for a late subscriber: the first is 0).
    next_change_seq: u64,
}

/// What the answers to state-based requests are made of.
#[derive(Debug, Clone, Copy, Default)]
pub struct Now<'a> {
    pub observed: Observed,
    /// The latest logged state (the one the telemetry sends).
    pub state: Option<&'a PlantState>,
    /// This process's clock, ns since it started (`TIMESYNC`).
    pub clock_ns: i64,
}

/// `time_boot_ms` of a plant time `t`, s.
pub fn time_ms(t: f64) -> u32 {
    (t * 1e3).round().clamp(0.0, u32::MAX as f64) as u32
}

impl Endpoint {
    pub fn new(sc: &Scenario) -> Endpoint {
        Endpoint {
            system_id: sc.hil.system_id,
            params: Params::from_scenario(sc),
            home: sc.home,
            counters: Counters::default(),
            outbox: Vec::new(),
            base: sc.clone(),
            tuned: sc.clone(),
            pending: Vec::new(),
            late: Vec::new(),
            lost_answers: Vec::new(),
            next_id: 1,
            next_change_seq: 0,
        }
    }

    fn param_value(&self, param: Param) -> Option<Answer> {
        let i = self.params.index_of_param(param)?;
        self.params
            .value(i)
            .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
    }

    /// `PARAM_SET`: refused at once (a type other than REAL32, as PX4 refuses a type that is
    /// not the parameter's; the scenario's rules; [`MAX_PENDING_SETS`] on their way), or sent
    /// on to the plant's slot (answered by [`Endpoint::on_params`]).
    fn param_set(&mut self, m: &mav::PARAM_SET_DATA, now: &Now) -> Vec<Answer> {
        use mav::MavSeverity as S;
        let name = param_name(&m.param_id);
        let Some(param) = self.known_param(&name) else {
            return vec![Self::statustext(
                S::MAV_SEVERITY_WARNING,
                &format!("unknown param {name}"),
            )];
        };
        if m.param_type != mav::MavParamType::MAV_PARAM_TYPE_REAL32 {
            // An INT32 travels byte-wise in the float (6 reads as 8.4e-45): never applied.
            return self.refuse_set(param, &type_mismatch_text(&name, m.param_type as u8));
        }
        let current = self
            .params
            .value(self.params.index_of_param(param).unwrap_or(0));
        if current.is_some_and(|v| v.param_value == m.param_value) {
            // Nothing to change (also a retry of a set already in force).
            self.counters.param_sets += 1;
            return self.param_value(param).into_iter().collect();
        }
        if let Some(p) = self
            .pending
            .iter_mut()
            .find(|p| p.param == param && p.value == m.param_value)
        {
            // A retry while the change is on its way: answered with it.
            p.retries += 1;
            return Vec::new();
        }
        let value = m.param_value as f64;
        if let Err(reason) = self.tuned.with_param(param, value) {
            return self.refuse_set(param, &refusal_text(&name, value, &reason));
        }
        if self.pending.len() >= MAX_PENDING_SETS {
            self.counters.param_sets_busy += 1;
            let busy = text::fit(
                &[format!(
                    "{name} refused: busy, {MAX_PENDING_SETS} sets pending"
                )],
                &format!("{name}: busy"),
            );
            return self.refuse_set(param, &busy);
        }
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        self.outbox.push(ParamRequestMsg {
            id,
            param: param as u8,
            value,
            ..ParamRequestMsg::default()
        });
        self.pending.push(PendingSet {
            id,
            param,
            value: m.param_value,
            asked_ns: now.clock_ns,
            retries: 0,
        });
        Vec::new()
    }

    /// The parameter `name` when this vehicle has it.
    fn known_param(&self, name: &str) -> Option<Param> {
        self.params
            .index_of(name)
            .and_then(|_| Param::from_name(name))
    }

    /// A set refused at once: the unchanged value and why.
    fn refuse_set(&mut self, param: Param, why: &str) -> Vec<Answer> {
        self.counters.param_sets_refused += 1;
        let mut out: Vec<Answer> = self.param_value(param).into_iter().collect();
        out.push(Self::statustext(
            mav::MavSeverity::MAV_SEVERITY_WARNING,
            why,
        ));
        out
    }

    /// Counts a deferred answer to `p` (and to its retries) and what it sends.
    fn answered_later(&mut self, p: &PendingSet, answers: &[Answer]) {
        self.counters.answered += 1 + p.retries;
        self.counters.answers.count(answers);
    }

    /// A change published by the plant's slot (any source): the parameters now in force, and
    /// the answers: the new `PARAM_VALUE` (to every ground station, as PX4 announces a change),
    /// or for a refused request of ours the unchanged value and the reason. Sets of ours sent
    /// before it whose changes never came (a gap in `igc/params`: the slot takes them in
    /// order) are answered with the value in force now.
    pub fn on_params(&mut self, m: &ParamsMsg) -> Vec<Answer> {
        use mav::MavSeverity as S;
        let seq = m.header.seq;
        if seq > self.next_change_seq && m.source != tuning::source::RESTART {
            self.counters.param_changes_lost += seq - self.next_change_seq;
        }
        self.next_change_seq = seq + 1;
        self.counters.param_changes_seen += 1;
        let set = ParamSet {
            values: m.values,
            present: m.present,
        };
        if let Ok(tuned) = self.base.tuned(&set) {
            self.tuned = tuned;
            self.params = Params::from_set(&set);
        }
        let ours = self
            .pending
            .iter()
            .position(|p| p.id == m.request_id && m.request_id != 0);
        let pending = ours.map(|i| {
            for lost in self.pending.drain(..i).collect::<Vec<_>>() {
                self.counters.param_sets_answer_lost += 1;
                let name = lost.param.name();
                let mut out: Vec<Answer> = self.param_value(lost.param).into_iter().collect();
                out.push(Self::statustext(
                    S::MAV_SEVERITY_WARNING,
                    &text::fit(
                        &[format!("{name}: answer lost; this is the value in force")],
                        &format!("{name}: answer lost"),
                    ),
                ));
                self.answered_later(&lost, &out);
                self.lost_answers.extend(out);
            }
            self.pending.remove(0)
        });
        let late = match pending {
            None if m.request_id != 0 => self
                .late
                .iter()
                .position(|p| p.id == m.request_id)
                .map(|i| self.late.remove(i)),
            _ => None,
        };
        let mut out = std::mem::take(&mut self.lost_answers);
        let Some(param) = Param::from_index(m.param) else {
            return out;
        };
        let mut answer: Vec<Answer> = self.param_value(param).into_iter().collect();
        let applied = m.status == tuning::status::APPLIED;
        if applied {
            answer.push(Self::statustext(
                S::MAV_SEVERITY_INFO,
                &change_text(param.name(), m),
            ));
        } else if pending.is_some() || late.is_some() {
            let why = match self.tuned.with_param(param, m.requested) {
                Err(reason) => refusal_text(param.name(), m.requested, &reason),
                Ok(_) => format!("{} refused by the plant's slot", param.name()),
            };
            answer.push(Self::statustext(S::MAV_SEVERITY_WARNING, &why));
        }
        match pending {
            Some(p) => {
                if applied {
                    self.counters.param_sets += 1;
                } else {
                    self.counters.param_sets_refused += 1;
                }
                self.answered_later(&p, &answer);
            }
            // Not asked here, or answered (timed out) before it came: news for every station.
            None => self.counters.announcements.count(&answer),
        }
        out.extend(answer);
        out
    }

    /// Sets the plant's slot has not put in force within [`PARAM_SET_TIMEOUT_NS`]: answered
    /// with the value in force (unchanged so far) and why; a change that still comes is
    /// announced as any change is.
    pub fn expire(&mut self, now: &Now) -> Vec<Answer> {
        let (late, waiting): (Vec<PendingSet>, Vec<PendingSet>) = self
            .pending
            .iter()
            .partition(|p| now.clock_ns - p.asked_ns > PARAM_SET_TIMEOUT_NS);
        self.pending = waiting;
        let mut out = Vec::new();
        for p in late {
            self.counters.param_sets_timed_out += 1;
            let name = p.param.name();
            let secs = PARAM_SET_TIMEOUT_NS / 1_000_000_000;
            let mut answer: Vec<Answer> = self.param_value(p.param).into_iter().collect();
            answer.push(Self::statustext(
                mav::MavSeverity::MAV_SEVERITY_WARNING,
                &text::fit(
                    &[
                        format!(
                            "{name} {}: not in force after {secs} s",
                            text::g(p.value as f64)
                        ),
                        format!("{name}: not in force after {secs} s"),
                    ],
                    &format!("{name}: timed out"),
                ),
            ));
            self.answered_later(&p, &answer);
            out.extend(answer);
            if self.late.len() >= MAX_PENDING_SETS {
                self.late.remove(0);
            }
            self.late.push(p);
        }
        out
    }

    /// `PARAM_EXT_VALUE` of the parameter at `index` (REAL32: the float's bytes, little
    /// endian, at the start of `param_value`, as the extended protocol carries numbers).
    fn param_ext_value(&self, index: usize) -> Option<Answer> {
        let v = self.params.value(index)?;
        Some(Answer::Message(MavMessage::PARAM_EXT_VALUE(
            mav::PARAM_EXT_VALUE_DATA {
                param_count: v.param_count,
                param_index: v.param_index,
                param_id: v.param_id,
                param_value: ext_bytes(v.param_value).into(),
                param_type: mav::MavParamExtType::MAV_PARAM_EXT_TYPE_REAL32,
            },
        )))
    }

    /// `PARAM_EXT_SET` is refused (`PARAM_EXT_ACK` `VALUE_UNSUPPORTED`, the value in force):
    /// changes go through `PARAM_SET`, whose answers follow the plant's slot. An unknown
    /// name: `FAILED`.
    fn param_ext_refused(&mut self, param_id: &[u8; 16], why: &str) -> Vec<Answer> {
        use mav::ParamAck as A;
        self.counters.param_sets_refused += 1;
        let name = param_name(param_id);
        let known = self.known_param(&name).and_then(|p| {
            let i = self.params.index_of_param(p)?;
            self.params.value(i)
        });
        let (value, result) = match &known {
            Some(v) => (ext_bytes(v.param_value), A::PARAM_ACK_VALUE_UNSUPPORTED),
            None => ([0u8; 128], A::PARAM_ACK_FAILED),
        };
        let text = match &known {
            Some(_) => text::fit(
                &[format!("{name} refused: {why}, use PARAM_SET")],
                &format!("{name}: use PARAM_SET"),
            ),
            None => format!("unknown param {name}"),
        };
        vec![
            Answer::Message(MavMessage::PARAM_EXT_ACK(mav::PARAM_EXT_ACK_DATA {
                param_id: (*param_id).into(),
                param_value: value.into(),
                param_type: mav::MavParamExtType::MAV_PARAM_EXT_TYPE_REAL32,
                param_result: result,
            })),
            Self::statustext(mav::MavSeverity::MAV_SEVERITY_WARNING, &text),
        ]
    }

    /// A set of a `param_type` the dialect does not define: refused, with an answer.
    fn unknown_param_type(&mut self, ext: bool, param_id: &[u8; 16], t: u8) -> Vec<Answer> {
        let name = param_name(param_id);
        if ext {
            return self.param_ext_refused(param_id, &param_type_name(t));
        }
        match self.known_param(&name) {
            Some(param) => self.refuse_set(param, &type_mismatch_text(&name, t)),
            None => {
                self.counters.param_sets_refused += 1;
                vec![Self::statustext(
                    mav::MavSeverity::MAV_SEVERITY_WARNING,
                    &format!("unknown param {name}"),
                )]
            }
        }
    }

    fn for_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.system_id) && (component == 0 || component == COMPONENT)
    }

    fn statustext(severity: mav::MavSeverity, text: &str) -> Answer {
        Answer::Message(MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
            severity,
            text: text.into(),
            ..Default::default()
        }))
    }

    /// The message `id` of [`SERVED`], from what is known now (`None`: not served, or a
    /// state-based one before the first state).
    pub fn message(&self, id: u32, now: &Now) -> Option<MavMessage> {
        let o = &now.observed;
        let at = |x: &PlantState| time_ms(x.t);
        Some(match id {
            0 => MavMessage::HEARTBEAT(heartbeat(o)),
            1 => MavMessage::SYS_STATUS(sys_status(o)),
            30 => now
                .state
                .map(|x| MavMessage::ATTITUDE(attitude(at(x), x)))?,
            31 => now
                .state
                .map(|x| MavMessage::ATTITUDE_QUATERNION(hil::attitude_quaternion(at(x), x)))?,
            32 => now
                .state
                .map(|x| MavMessage::LOCAL_POSITION_NED(hil::local_position_ned(at(x), x)))?,
            33 => now.state.map(|x| {
                MavMessage::GLOBAL_POSITION_INT(global_position_int(at(x), x, &self.home))
            })?,
            49 => MavMessage::GPS_GLOBAL_ORIGIN(gps_global_origin(&self.home)),
            148 => MavMessage::AUTOPILOT_VERSION(autopilot_version(self.system_id)),
            242 => MavMessage::HOME_POSITION(home_position(&self.home)),
            245 => MavMessage::EXTENDED_SYS_STATE(extended_sys_state(o)),
            _ => return None,
        })
    }

    fn ack(command: mav::MavCmd, result: mav::MavResult, to: &MavHeader) -> Answer {
        Answer::Message(MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
            command,
            result,
            target_system: to.system_id as u8,
            target_component: to.component_id,
            ..Default::default()
        }))
    }

    /// A command (`COMMAND_LONG` or `COMMAND_INT`): the ACK, then what it asked for.
    #[allow(deprecated)] // the superseded requests that ground stations still send
    fn command(
        &mut self,
        cmd: mav::MavCmd,
        param1: f32,
        from: &MavHeader,
        now: &Now,
    ) -> Vec<Answer> {
        use mav::MavCmd as C;
        use mav::MavResult as R;
        self.counters.commands += 1;
        let served = |s: &Self, id: u32| (s.message(id, now), R::MAV_RESULT_ACCEPTED);
        let (msg, result) = match cmd {
            C::MAV_CMD_REQUEST_MESSAGE => {
                let id = param1;
                let whole = id >= 0.0 && id.fract() == 0.0 && id < 16_777_216.0;
                if !(whole && SERVED.contains(&(id as u32))) {
                    (None, R::MAV_RESULT_UNSUPPORTED)
                } else if NEEDS_STATE.contains(&(id as u32)) && now.state.is_none() {
                    (None, R::MAV_RESULT_TEMPORARILY_REJECTED)
                } else {
                    served(self, id as u32)
                }
            }
            C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => served(self, 148),
            C::MAV_CMD_GET_HOME_POSITION => served(self, 242),
            _ => (None, R::MAV_RESULT_UNSUPPORTED),
        };
        if result == R::MAV_RESULT_ACCEPTED {
            self.counters.commands_accepted += 1;
        }
        let mut out = vec![Self::ack(cmd, result, from)];
        out.extend(msg.map(Answer::Message));
        out
    }

    /// The answers to one incoming frame (empty: nothing asked of this vehicle).
    #[allow(deprecated)] // MISSION_REQUEST: old ground stations still send it
    pub fn handle(&mut self, incoming: &Incoming, now: &Now) -> Vec<Answer> {
        let (from, msg) = match incoming {
            Incoming::UnknownCommand {
                header,
                command,
                target_system,
                target_component,
            } => {
                if !self.for_us(*target_system, *target_component) {
                    self.counters.not_for_us += 1;
                    return Vec::new();
                }
                self.counters.requests += 1;
                self.counters.commands += 1;
                let out = vec![Answer::UnsupportedCommand {
                    command: *command,
                    to: *header,
                }];
                self.count_answered(&out);
                return out;
            }
            Incoming::UnknownParamType {
                ext,
                target_system,
                target_component,
                param_id,
                param_type,
                ..
            } => {
                if !self.for_us(*target_system, *target_component) {
                    self.counters.not_for_us += 1;
                    return Vec::new();
                }
                self.counters.requests += 1;
                if *ext {
                    self.counters.param_ext_requests += 1;
                }
                let out = self.unknown_param_type(*ext, param_id, *param_type);
                self.count_answered(&out);
                return out;
            }
            Incoming::Message(h, m) => (h, m),
        };
        let target = match msg {
            MavMessage::COMMAND_LONG(m) => Some((m.target_system, m.target_component)),
            MavMessage::COMMAND_INT(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_REQUEST_LIST(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_REQUEST_READ(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_SET(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_EXT_REQUEST_LIST(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_EXT_REQUEST_READ(m) => Some((m.target_system, m.target_component)),
            MavMessage::PARAM_EXT_SET(m) => Some((m.target_system, m.target_component)),
            MavMessage::MISSION_REQUEST_LIST(m) => Some((m.target_system, m.target_component)),
            MavMessage::MISSION_COUNT(m) => Some((m.target_system, m.target_component)),
            MavMessage::MISSION_CLEAR_ALL(m) => Some((m.target_system, m.target_component)),
            MavMessage::MISSION_REQUEST_INT(m) => Some((m.target_system, m.target_component)),
            MavMessage::MISSION_REQUEST(m) => Some((m.target_system, m.target_component)),
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => Some((m.target_system, m.target_component)),
            MavMessage::TIMESYNC(m) if m.tc1 == 0 => Some((m.target_system, m.target_component)),
            _ => None,
        };
        let Some((sys, comp)) = target else {
            self.counters.other += 1;
            return Vec::new();
        };
        if !self.for_us(sys, comp) {
            self.counters.not_for_us += 1;
            return Vec::new();
        }
        self.counters.requests += 1;
        let out = self.answer(from, msg, now);
        self.count_answered(&out);
        out
    }

    /// A request answered at once (nothing yet for a set on its way: [`Endpoint::on_params`]).
    fn count_answered(&mut self, out: &[Answer]) {
        if !out.is_empty() {
            self.counters.answered += 1;
            self.counters.answers.count(out);
        }
    }

    #[allow(deprecated)] // MISSION_REQUEST
    fn answer(&mut self, from: &MavHeader, msg: &MavMessage, now: &Now) -> Vec<Answer> {
        use mav::MavSeverity as S;
        let mission_ack = |mission_type, result| {
            Answer::Message(MavMessage::MISSION_ACK(mav::MISSION_ACK_DATA {
                target_system: from.system_id as u8,
                target_component: from.component_id,
                mavtype: result,
                mission_type,
                ..Default::default()
            }))
        };
        match msg {
            MavMessage::COMMAND_LONG(m) => self.command(m.command, m.param1, from, now),
            MavMessage::COMMAND_INT(m) => self.command(m.command, m.param1, from, now),
            MavMessage::PARAM_REQUEST_LIST(_) => {
                self.counters.param_reads += 1;
                (0..self.params.len())
                    .filter_map(|i| self.params.value(i))
                    .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
                    .collect()
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                self.counters.param_reads += 1;
                let name = param_name(&m.param_id);
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < self.params.len())
                } else {
                    self.params.index_of(&name)
                };
                match index.and_then(|i| self.params.value(i)) {
                    Some(v) => vec![Answer::Message(MavMessage::PARAM_VALUE(v))],
                    None if m.param_index >= 0 => vec![Self::statustext(
                        S::MAV_SEVERITY_WARNING,
                        &format!("param index {} out of range", m.param_index),
                    )],
                    None => vec![Self::statustext(
                        S::MAV_SEVERITY_WARNING,
                        &format!("unknown param {name}"),
                    )],
                }
            }
            MavMessage::PARAM_SET(m) => self.param_set(m, now),
            MavMessage::PARAM_EXT_REQUEST_LIST(_) => {
                self.counters.param_ext_requests += 1;
                (0..self.params.len())
                    .filter_map(|i| self.param_ext_value(i))
                    .collect()
            }
            MavMessage::PARAM_EXT_REQUEST_READ(m) => {
                self.counters.param_ext_requests += 1;
                let name = param_name(&m.param_id);
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < self.params.len())
                } else {
                    self.params.index_of(&name)
                };
                match index.and_then(|i| self.param_ext_value(i)) {
                    Some(v) => vec![v],
                    None if m.param_index >= 0 => vec![Self::statustext(
                        S::MAV_SEVERITY_WARNING,
                        &format!("param index {} out of range", m.param_index),
                    )],
                    None => vec![Self::statustext(
                        S::MAV_SEVERITY_WARNING,
                        &format!("unknown param {name}"),
                    )],
                }
            }
            MavMessage::PARAM_EXT_SET(m) => {
                self.counters.param_ext_requests += 1;
                let id: [u8; 16] = m.param_id.into();
                self.param_ext_refused(&id, "PARAM_EXT_SET")
            }
            MavMessage::MISSION_REQUEST_LIST(m) => {
                self.counters.mission_requests += 1;
                vec![Answer::Message(MavMessage::MISSION_COUNT(
                    mav::MISSION_COUNT_DATA {
                        count: 0,
                        target_system: from.system_id as u8,
                        target_component: from.component_id,
                        mission_type: m.mission_type,
                        ..Default::default()
                    },
                ))]
            }
            MavMessage::MISSION_COUNT(m) => {
                self.counters.mission_requests += 1;
                vec![mission_ack(
                    m.mission_type,
                    mav::MavMissionResult::MAV_MISSION_DENIED,
                )]
            }
            MavMessage::MISSION_CLEAR_ALL(m) => {
                self.counters.mission_requests += 1;
                vec![mission_ack(
                    m.mission_type,
                    mav::MavMissionResult::MAV_MISSION_ACCEPTED,
                )]
            }
            MavMessage::MISSION_REQUEST_INT(m) => {
                self.counters.mission_requests += 1;
                vec![mission_ack(
                    m.mission_type,
                    mav::MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                )]
            }
            MavMessage::MISSION_REQUEST(m) => {
                self.counters.mission_requests += 1;
                vec![mission_ack(
                    m.mission_type,
                    mav::MavMissionResult::MAV_MISSION_INVALID_SEQUENCE,
                )]
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => {
                self.counters.ftp_requests += 1;
                vec![Answer::Message(MavMessage::FILE_TRANSFER_PROTOCOL(
                    mav::FILE_TRANSFER_PROTOCOL_DATA {
                        target_network: 0,
                        target_system: from.system_id as u8,
                        target_component: from.component_id,
                        payload: ftp_answer(&m.payload),
                    },
                ))]
            }
            MavMessage::TIMESYNC(m) => {
                self.counters.timesyncs += 1;
                vec![Answer::Message(MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
                    tc1: now.clock_ns,
                    ts1: m.ts1,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                }))]
            }
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{FrameReader, Framing};
    use nalgebra::{UnitQuaternion, Vector3};

    fn scenario() -> Scenario {
        igc::testing::shipped("paper-simulink")
    }

    fn header(sys: u8, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys.into(),
            component_id: comp,
            sequence: 0,
        }
    }

    fn flying(failsafe: u8) -> Observed {
        Observed {
            have_state: true,
            field_mode: Some(0),
            failsafe,
        }
    }

    #[test]
    fn each_failsafe_bit_has_its_px4_mode_and_the_most_severe_wins() {
        use failsafe::*;
        let name = |c: u8| flight_mode(&flying(c)).name;
        assert_eq!(flight_mode(&Observed::default()).name, "READY");
        assert_eq!(name(0), "OFFBOARD");
        assert_eq!(name(INVALID_INPUT), "OFFBOARD");
        assert_eq!(name(FIELD_STALE), "LOITER");
        assert_eq!(name(SETPOINT_STALE), "STABILIZED");
        assert_eq!(name(SETPOINT_STALE | DESCENT), "LAND");
        assert_eq!(name(STATE_STALE | SETPOINT_STALE), "ACRO");
        assert_eq!(name(COMMAND_STALE | STATE_STALE), "TERMINATION");
        assert_eq!(name(LINK_LOST), "TERMINATION");
        let m = flight_mode(&flying(FIELD_STALE));
        // PX4's layout: main mode in byte 2, sub mode in byte 3, the low 16 bits zero.
        assert_eq!(m.custom_mode, 4 << 16 | 3 << 24);
        assert_eq!(m.system_status, mav::MavState::MAV_STATE_CRITICAL);
        assert_eq!(flight_mode(&flying(0)).custom_mode, 6 << 16);
        assert_eq!(
            flight_mode(&flying(0)).system_status,
            mav::MavState::MAV_STATE_ACTIVE
        );
        assert_eq!(
            flight_mode(&flying(INVALID_INPUT)).system_status,
            mav::MavState::MAV_STATE_CRITICAL
        );
        for c in 0..=127u8 {
            let m = flight_mode(&flying(c));
            assert_eq!(m.custom_mode & 0xFFFF, 0);
            assert!(m
                .base_mode
                .contains(mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED));
            assert!(m
                .base_mode
                .contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        }
        let hb = heartbeat(&flying(0));
        assert_eq!(hb.autopilot, mav::MavAutopilot::MAV_AUTOPILOT_PX4);
        assert!(!flight_mode(&Observed::default())
            .base_mode
            .contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
    }

    #[test]
    fn the_status_line_names_guidance_and_failsafes() {
        let mut o = flying(0);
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

    #[test]
    fn sys_status_health_follows_the_failsafe_bits() {
        use mav::MavSysStatusSensor as B;
        let s = sys_status(&flying(0));
        // Everything present healthy, and the absent geofence too (not breached).
        assert_eq!(
            s.onboard_control_sensors_health,
            s.onboard_control_sensors_present | B::MAV_SYS_STATUS_GEOFENCE
        );
        assert!(!s
            .onboard_control_sensors_present
            .contains(B::MAV_SYS_STATUS_GEOFENCE));
        assert_eq!(
            s.onboard_control_sensors_enabled,
            s.onboard_control_sensors_present
        );
        let s = sys_status(&flying(failsafe::STATE_STALE));
        let h = s.onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS));
        assert!(!h.contains(B::MAV_SYS_STATUS_PREARM_CHECK));
        let h = sys_status(&flying(failsafe::COMMAND_STALE)).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
        let h = sys_status(&flying(failsafe::FIELD_STALE)).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL));
        let h = sys_status(&Observed::default()).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
    }

    #[test]
    fn global_position_and_attitude_agree_with_the_local_state() {
        let home = Home::default();
        let x = PlantState {
            t: 1.5,
            p: Vector3::new(3.0, 4.0, 5.0),
            v: Vector3::new(1.0, 2.0, -0.5),
            // Nose north (yaw 0 in NED), then 0.2 rad right wing down.
            o: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; igc::rotors::MAX_ROTORS],
        };
        let g = global_position_int(1500, &x, &home);
        assert_eq!(g.relative_alt, 5000);
        assert_eq!(g.alt, 488_000 + 5000);
        let back = hil::local_enu(&home, g.lat, g.lon, g.alt);
        assert!((back - x.p).abs().max() < 0.006, "{back}");
        assert_eq!((g.vx, g.vy, g.vz), (200, 100, 50));
        assert_eq!(g.hdg, 0);
        let a = attitude(1500, &x);
        assert!((a.roll - 0.2).abs() < 1e-6 && a.pitch.abs() < 1e-6 && a.yaw.abs() < 1e-6);
        let h = home_position(&home);
        assert_eq!(
            (h.latitude, h.longitude, h.altitude),
            (473977420, 85455940, 488000)
        );
        let o = gps_global_origin(&home);
        assert_eq!(
            (o.latitude, o.longitude, o.altitude),
            (h.latitude, h.longitude, h.altitude)
        );
    }

    #[test]
    fn parameters_are_the_scenarios_values_under_16_characters() {
        let sc = scenario();
        let p = Params::from_scenario(&sc);
        assert!(p.len() >= 17);
        for (i, (name, _)) in p.iter().enumerate() {
            assert!(name.len() <= 16, "{name}");
            let v = p.value(i).unwrap();
            assert_eq!(v.param_index as usize, i);
            assert_eq!(v.param_count as usize, p.len());
            assert_eq!(param_name(&v.param_id), name);
        }
        let k_v = p.value(p.index_of("k_v").unwrap()).unwrap();
        assert_eq!(k_v.param_value, sc.gains.k_v as f32);
        let d = p.value(p.index_of("d_in0").unwrap()).unwrap();
        assert_eq!(d.param_value, sc.field.d_in0 as f32);
        assert!(p.index_of("nope").is_none() && p.value(p.len()).is_none());
    }

    fn endpoint() -> Endpoint {
        Endpoint::new(&scenario())
    }

    fn msgs(a: &[Answer]) -> Vec<&MavMessage> {
        a.iter()
            .filter_map(|a| match a {
                Answer::Message(m) => Some(m),
                _ => None,
            })
            .collect()
    }

    fn long(cmd: mav::MavCmd, param1: f32) -> Incoming {
        Incoming::Message(
            header(255, 190),
            MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
                command: cmd,
                param1,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }),
        )
    }

    fn result_of(a: &[Answer]) -> mav::MavResult {
        match msgs(a)[0] {
            MavMessage::COMMAND_ACK(ack) => {
                assert_eq!((ack.target_system, ack.target_component), (255, 190));
                ack.result
            }
            m => panic!("not an ACK: {m:?}"),
        }
    }

    #[test]
    #[allow(deprecated)] // the superseded requests ground stations still send
    fn every_command_is_acked_and_requested_messages_follow_the_ack() {
        use mav::MavCmd as C;
        use mav::MavResult as R;
        let mut e = endpoint();
        let now = Now::default();
        let a = e.handle(&long(C::MAV_CMD_REQUEST_MESSAGE, 148.0), &now);
        assert_eq!(result_of(&a), R::MAV_RESULT_ACCEPTED);
        match msgs(&a)[1] {
            MavMessage::AUTOPILOT_VERSION(v) => {
                assert_eq!(v.flight_sw_version, sw_version(env!("CARGO_PKG_VERSION")));
                assert_eq!(v.uid, 1);
            }
            m => panic!("{m:?}"),
        }
        let a = e.handle(&long(C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0), &now);
        assert_eq!((result_of(&a), a.len()), (R::MAV_RESULT_ACCEPTED, 2));
        let a = e.handle(&long(C::MAV_CMD_GET_HOME_POSITION, 0.0), &now);
        assert!(matches!(msgs(&a)[1], MavMessage::HOME_POSITION(_)));
        // A state-based message before the first state, one not served, an unsupported command.
        let a = e.handle(&long(C::MAV_CMD_REQUEST_MESSAGE, 33.0), &now);
        assert_eq!(
            (result_of(&a), a.len()),
            (R::MAV_RESULT_TEMPORARILY_REJECTED, 1)
        );
        let x = PlantState {
            t: 0.0,
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            o: UnitQuaternion::identity(),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; igc::rotors::MAX_ROTORS],
        };
        let with_state = Now {
            state: Some(&x),
            ..now
        };
        let a = e.handle(&long(C::MAV_CMD_REQUEST_MESSAGE, 33.0), &with_state);
        assert!(matches!(msgs(&a)[1], MavMessage::GLOBAL_POSITION_INT(_)));
        let a = e.handle(&long(C::MAV_CMD_REQUEST_MESSAGE, 264.0), &now);
        assert_eq!((result_of(&a), a.len()), (R::MAV_RESULT_UNSUPPORTED, 1));
        let a = e.handle(&long(C::MAV_CMD_REQUEST_MESSAGE, f32::NAN), &now);
        assert_eq!(result_of(&a), R::MAV_RESULT_UNSUPPORTED);
        let a = e.handle(&long(C::MAV_CMD_COMPONENT_ARM_DISARM, 1.0), &now);
        assert_eq!(result_of(&a), R::MAV_RESULT_UNSUPPORTED);
        // Another system's command: no answer.
        let mut other = long(C::MAV_CMD_COMPONENT_ARM_DISARM, 1.0);
        if let Incoming::Message(_, MavMessage::COMMAND_LONG(m)) = &mut other {
            m.target_system = 2;
        }
        assert!(e.handle(&other, &now).is_empty());
        assert_eq!(e.counters.not_for_us, 1);
        assert_eq!(e.counters.requests, e.counters.answered);
    }

    #[test]
    fn a_command_the_dialect_does_not_know_is_acked_unsupported_in_a_valid_frame() {
        // COMMAND_LONG with command 45000 (not in `common`), framed by hand.
        let mut payload = vec![0u8; 33];
        payload[28..30].copy_from_slice(&45000u16.to_le_bytes());
        payload[30] = 1;
        payload[31] = 1;
        let mut f = vec![0xFD, 33, 0, 0, 7, 255, 190, 76, 0, 0];
        f.extend(&payload);
        let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(76));
        f.extend(crc.to_le_bytes());
        let got = FrameReader::new(Framing::Datagrams).push(&f);
        assert_eq!(got.len(), 1, "{got:?}");
        let mut e = endpoint();
        let a = e.handle(&got[0], &Now::default());
        let Answer::UnsupportedCommand { command, to } = &a[0] else {
            panic!("{a:?}")
        };
        assert_eq!((*command, to.system_id, to.component_id), (45000, 255, 190));
        // The raw ACK is a valid COMMAND_ACK frame: the reader takes it apart again. Its
        // command id is unknown too, so check the bytes.
        let frame = command_ack_frame(1, 3, 45000, to);
        let mut reader = FrameReader::new(Framing::Datagrams);
        let back = reader.push(&frame);
        let c = reader.counters;
        assert_eq!((c.frames, c.garbage_bytes), (1, 0), "{back:?}");
        assert_eq!(u16::from_le_bytes([frame[10], frame[11]]), 45000);
        assert_eq!(frame[12], mav::MavResult::MAV_RESULT_UNSUPPORTED as u8);
    }

    #[test]
    fn parameters_are_listed_read_and_a_set_is_checked_then_answered_when_in_force() {
        let mut e = endpoint();
        let now = Now::default();
        let from = header(255, 190);
        let list = Incoming::Message(
            from,
            MavMessage::PARAM_REQUEST_LIST(mav::PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
        );
        let a = e.handle(&list, &now);
        assert_eq!(a.len(), e.params.len());
        let read = |name: &str, index: i16| {
            Incoming::Message(
                from,
                MavMessage::PARAM_REQUEST_READ(mav::PARAM_REQUEST_READ_DATA {
                    param_index: index,
                    target_system: 1,
                    target_component: 0,
                    param_id: name.into(),
                }),
            )
        };
        let value = |a: &[Answer]| match msgs(a)[0] {
            MavMessage::PARAM_VALUE(v) => (param_name(&v.param_id), v.param_value),
            m => panic!("{m:?}"),
        };
        let k_v = e.params.index_of("k_v").unwrap();
        let expect = ("k_v".to_string(), scenario().gains.k_v as f32);
        assert_eq!(value(&e.handle(&read("k_v", -1), &now)), expect);
        assert_eq!(value(&e.handle(&read("", k_v as i16), &now)), expect);
        assert!(matches!(
            msgs(&e.handle(&read("nope", -1), &now))[0],
            MavMessage::STATUSTEXT(_)
        ));
        let set = |name: &str, value: f32| {
            Incoming::Message(
                from,
                MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
                    param_value: value,
                    target_system: 1,
                    target_component: 1,
                    param_id: name.into(),
                    param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
                }),
            )
        };
        // Against the scenario's rules: refused at once, the value unchanged, the rule named.
        let a = e.handle(&set("v_r", -1.0), &now);
        assert_eq!(value(&a), ("v_r".to_string(), scenario().gains.v_r as f32));
        let text = match msgs(&a)[1] {
            MavMessage::STATUSTEXT(t) => String::from_utf8_lossy(&t.text.to_vec()).into_owned(),
            m => panic!("{m:?}"),
        };
        assert!(text.starts_with("v_r refused: must be positive"), "{text}");
        assert_eq!(e.counters.param_sets_refused, 1);
        assert!(e.outbox.is_empty());
        // Accepted: on to the plant's slot, answered when in force.
        assert!(e.handle(&set("k_v", 4.5), &now).is_empty());
        assert_eq!(e.outbox.len(), 1);
        let r = e.outbox[0];
        assert_eq!((r.param, r.value), (Param::KV as u8, 4.5));
        assert!(e.handle(&set("k_v", 4.5), &now).is_empty(), "a retry waits");
        assert_eq!(e.outbox.len(), 1, "and is not sent twice");
        assert_eq!(value(&e.handle(&read("k_v", -1), &now)), expect, "not yet");
        let mut tuning = igc::tuning::Tuning::from_scenario(&scenario());
        tuning.request(r);
        let m = tuning.due(3.25);
        let a = e.on_params(&m[0]);
        assert_eq!(value(&a), ("k_v".to_string(), 4.5));
        assert_eq!(
            value(&e.handle(&read("k_v", -1), &now)),
            ("k_v".to_string(), 4.5)
        );
        assert_eq!(e.counters.param_sets, 1);
        // A set never taken (the flight is over): after the timeout, the value in force.
        e.outbox.clear();
        assert!(e.handle(&set("k_o", 50.0), &now).is_empty());
        let later = Now {
            clock_ns: PARAM_SET_TIMEOUT_NS + 1,
            ..Now::default()
        };
        let a = e.expire(&later);
        assert_eq!(value(&a), ("k_o".to_string(), scenario().gains.k_o as f32));
        assert_eq!(
            (
                e.counters.param_sets_refused,
                e.counters.param_sets_timed_out
            ),
            (1, 1)
        );
        // Every request was answered, and each answer counted as sent.
        assert_eq!(e.counters.requests, e.counters.answered, "{:?}", e.counters);
    }

    fn set_typed(name: &str, value: f32, t: mav::MavParamType) -> Incoming {
        Incoming::Message(
            header(255, 190),
            MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
                param_value: value,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
                param_type: t,
            }),
        )
    }

    fn texts(a: &[Answer]) -> Vec<String> {
        msgs(a)
            .into_iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => {
                    let b = t.text.to_vec();
                    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
                    Some(String::from_utf8(b[..end].to_vec()).expect("ASCII"))
                }
                _ => None,
            })
            .collect()
    }

    /// A MAVLink 2 frame of message `id` with `payload`, from 255/190.
    fn frame(id: u32, payload: &[u8]) -> Vec<u8> {
        let mut p = payload.to_vec();
        while p.len() > 1 && p.last() == Some(&0) {
            p.pop();
        }
        let i = id.to_le_bytes();
        let mut f = vec![0xFD, p.len() as u8, 0, 0, 9, 255, 190, i[0], i[1], i[2]];
        f.extend(&p);
        let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(id));
        f.extend(crc.to_le_bytes());
        f
    }

    #[test]
    fn a_set_of_another_type_is_refused_as_px4_refuses_it_and_never_silently() {
        use mav::MavParamType as T;
        let mut e = endpoint();
        let now = Now::default();
        let k_v = scenario().gains.k_v as f32;
        // How ground stations send an integer: 6 byte-wise in the float (8.4e-45 as a float).
        let six = f32::from_bits(6);
        let a = e.handle(&set_typed("k_v", six, T::MAV_PARAM_TYPE_INT32), &now);
        match msgs(&a)[0] {
            MavMessage::PARAM_VALUE(v) => {
                assert_eq!(v.param_value, k_v, "unchanged");
                assert_eq!(v.param_type, T::MAV_PARAM_TYPE_REAL32);
            }
            m => panic!("{m:?}"),
        }
        assert_eq!(
            texts(&a),
            vec!["k_v refused: INT32 sent, it is REAL32".to_string()]
        );
        assert!(e.outbox.is_empty(), "never sent to the plant");
        // Type 0 (not in the dialect): the frame reader hands it over, refused by name.
        let mut payload = [0u8; 23];
        payload[..4].copy_from_slice(&6f32.to_le_bytes());
        payload[4] = 1;
        payload[5] = 1;
        payload[6..9].copy_from_slice(b"k_v");
        payload[22] = 0;
        let mut reader = FrameReader::new(Framing::Datagrams);
        let got = reader.push(&frame(23, &payload));
        assert_eq!((got.len(), reader.counters.unparseable), (1, 0), "{got:?}");
        let a = e.handle(&got[0], &now);
        assert!(matches!(msgs(&a)[0], MavMessage::PARAM_VALUE(v) if v.param_value == k_v));
        assert_eq!(
            texts(&a),
            vec!["k_v refused: type 0 sent, it is REAL32".to_string()]
        );
        // A long name and the longest type name still fit, whole.
        let t = type_mismatch_text("jacobian_step_t", 10);
        assert!(t.len() <= 50 && t.contains("REAL64"), "{t}");
        assert_eq!(e.counters.param_sets_refused, 2);
        assert_eq!(
            (e.counters.requests, e.counters.answered),
            (2, 2),
            "{:?}",
            e.counters
        );
        assert!(e.outbox.is_empty());
    }

    #[test]
    fn extended_parameter_requests_are_answered_and_sets_refused_with_an_ack() {
        let mut e = endpoint();
        let now = Now::default();
        let from = header(255, 190);
        let list = Incoming::Message(
            from,
            MavMessage::PARAM_EXT_REQUEST_LIST(mav::PARAM_EXT_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
        );
        let a = e.handle(&list, &now);
        assert_eq!(a.len(), e.params.len());
        let read = Incoming::Message(
            from,
            MavMessage::PARAM_EXT_REQUEST_READ(mav::PARAM_EXT_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "k_v".into(),
            }),
        );
        let a = e.handle(&read, &now);
        match msgs(&a)[0] {
            MavMessage::PARAM_EXT_VALUE(v) => {
                let b = v.param_value.to_vec();
                let value = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                assert_eq!(value, scenario().gains.k_v as f32);
                assert_eq!(
                    v.param_type,
                    mav::MavParamExtType::MAV_PARAM_EXT_TYPE_REAL32
                );
            }
            m => panic!("{m:?}"),
        }
        let mut value = [0u8; 128];
        value[..4].copy_from_slice(&3.0f32.to_le_bytes());
        let set = Incoming::Message(
            from,
            MavMessage::PARAM_EXT_SET(mav::PARAM_EXT_SET_DATA {
                target_system: 1,
                target_component: 1,
                param_id: "k_v".into(),
                param_value: value.into(),
                param_type: mav::MavParamExtType::MAV_PARAM_EXT_TYPE_REAL32,
            }),
        );
        let a = e.handle(&set, &now);
        match msgs(&a)[0] {
            MavMessage::PARAM_EXT_ACK(ack) => {
                assert_eq!(ack.param_result, mav::ParamAck::PARAM_ACK_VALUE_UNSUPPORTED);
                let b = ack.param_value.to_vec();
                let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                assert_eq!(v, scenario().gains.k_v as f32, "the value in force");
            }
            m => panic!("{m:?}"),
        }
        assert!(e.outbox.is_empty());
        // PARAM_EXT_SET of a type not in the dialect, and of an unknown name: acked too.
        let mut payload = [0u8; 147];
        payload[0] = 1;
        payload[1] = 1;
        payload[2..5].copy_from_slice(b"k_v");
        let mut reader = FrameReader::new(Framing::Datagrams);
        let got = reader.push(&frame(323, &payload));
        assert_eq!(got.len(), 1, "{:?}", reader.counters);
        let a = e.handle(&got[0], &now);
        assert!(matches!(msgs(&a)[0], MavMessage::PARAM_EXT_ACK(k)
            if k.param_result == mav::ParamAck::PARAM_ACK_VALUE_UNSUPPORTED));
        payload[2..5].copy_from_slice(b"nop");
        let got = reader.push(&frame(323, &payload));
        let a = e.handle(&got[0], &now);
        assert!(matches!(msgs(&a)[0], MavMessage::PARAM_EXT_ACK(k)
            if k.param_result == mav::ParamAck::PARAM_ACK_FAILED));
        assert_eq!(e.counters.param_ext_requests, 5);
        assert_eq!((e.counters.requests, e.counters.answered), (5, 5));
        assert_eq!(e.counters.answers.param_ext_ack, 3);
    }

    /// Values a ground station might send that the rules refuse (and a few they take).
    const PROBES: [f64; 16] = [
        -1.0,
        0.0,
        -0.0,
        1e-30,
        -1e-30,
        1e30,
        -1e30,
        95.0,
        90.0,
        1e7,
        2e6,
        1.5,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f32::MAX as f64,
    ];

    #[test]
    fn every_refusal_of_the_rules_fits_a_statustext_in_ascii_with_its_value_whole() {
        let mut scenarios = vec![scenario()];
        // The two optional parameters: a finite max_thrust and a fixed yaw.
        let mut sc = scenario();
        sc.control.max_thrust = 30.0;
        sc.control.yaw = igc::scenario::YawSpec::Fixed { psi_d: 0.5 };
        scenarios.push(sc);
        let mut seen = 0;
        for sc in &scenarios {
            for p in Param::ALL {
                for v in PROBES {
                    let v = v as f32 as f64; // what a PARAM_SET carries
                    let Err(reason) = sc.with_param(p, v) else {
                        continue;
                    };
                    seen += 1;
                    let t = refusal_text(p.name(), v, &reason);
                    assert!(t.len() <= 50, "{} bytes: {t}", t.len());
                    assert!(t.is_ascii(), "{t}");
                    assert!(t.starts_with(p.name()), "{t}");
                    if let tuning::Refused::Invalid(inv) = &reason {
                        // The value is in the rule's message: it is in the text, whole.
                        if inv.message.contains(&format!("{v:?}")) || inv.message.contains("got") {
                            assert!(t.contains(&text::g(v)), "{} not in {t}", text::g(v));
                        }
                    }
                    assert!(!t.contains("0.0000"), "fixed notation: {t}");
                }
            }
        }
        assert!(seen > 100, "{seen} refusals");
        // The announcement of a change, a long name with extreme values.
        let mut m = ParamsMsg {
            param: Param::JacobianStepT as u8,
            previous: 0.00001,
            requested: 1e-30,
            ..Default::default()
        };
        m.header.t = 12345.678;
        let t = change_text("jacobian_step_t", &m);
        assert!(t.len() <= 50 && t.is_ascii(), "{t}");
        assert!(t.contains("1e-05 -> 1e-30"), "{t}");
    }

    #[test]
    fn counters_count_requests_answers_and_messages_sent() {
        let sc = scenario();
        let mut e = endpoint();
        let now = Now::default();
        let mut sent = 0u64;
        let mut count = |a: &[Answer]| sent += a.len() as u64;
        // A set, its retry while on its way, a set refused at once.
        count(&e.handle(
            &set_typed("k_v", 4.0, mav::MavParamType::MAV_PARAM_TYPE_REAL32),
            &now,
        ));
        count(&e.handle(
            &set_typed("k_v", 4.0, mav::MavParamType::MAV_PARAM_TYPE_REAL32),
            &now,
        ));
        count(&e.handle(
            &set_typed("v_r", -1.0, mav::MavParamType::MAV_PARAM_TYPE_REAL32),
            &now,
        ));
        assert_eq!(
            (e.counters.requests, e.counters.answered),
            (3, 1),
            "two wait"
        );
        let mut tuning = igc::tuning::Tuning::from_scenario(&sc);
        for r in e.outbox.drain(..) {
            tuning.request(r);
        }
        for m in tuning.due(1.0) {
            count(&e.on_params(&m));
        }
        // The set and its retry are answered by the one change.
        assert_eq!((e.counters.requests, e.counters.answered), (3, 3));
        assert_eq!(e.counters.answers.total, sent);
        assert_eq!(e.counters.answers.param_value, 2);
        assert_eq!(e.counters.answers.statustext, 2);
        // A scripted change is announced, not an answer.
        let mut script = sc.clone();
        script.params = vec![igc::tuning::ParamChangeSpec {
            at: 0.0,
            name: "k_o".into(),
            value: 40.0,
        }];
        let mut scripted = igc::tuning::Tuning::from_scenario(&script);
        let m = scripted.due(0.0);
        let mut changed = m[0];
        changed.header.seq = 1; // after the one change above
        let a = e.on_params(&changed);
        assert_eq!((e.counters.announcements.total, a.len() as u64), (2, 2));
        assert_eq!(e.counters.answers.total, sent);
        assert_eq!(e.counters.param_changes_lost, 0);
    }

    #[test]
    fn sets_beyond_the_bound_are_refused_busy_and_a_lost_answer_is_answered_with_the_value_in_force(
    ) {
        let sc = scenario();
        let mut e = endpoint();
        let now = Now::default();
        let real = mav::MavParamType::MAV_PARAM_TYPE_REAL32;
        for i in 0..MAX_PENDING_SETS {
            assert!(e
                .handle(&set_typed("k_v", 20.0 + i as f32, real), &now)
                .is_empty());
        }
        let a = e.handle(&set_typed("k_v", 1000.0, real), &now);
        assert!(texts(&a)[0].contains("busy"), "{:?}", texts(&a));
        assert_eq!(e.counters.param_sets_busy, 1);
        let mut tuning = igc::tuning::Tuning::from_scenario(&sc);
        for r in e.outbox.drain(..) {
            tuning.request(r);
        }
        let changes: Vec<ParamsMsg> = (0..MAX_PENDING_SETS)
            .flat_map(|k| tuning.due(k as f64 * 1e-3))
            .collect();
        assert_eq!(changes.len(), MAX_PENDING_SETS);
        // The first two never reach this endpoint: answered when the third comes.
        let a = e.on_params(&changes[2]);
        assert_eq!(e.counters.param_changes_lost, 2);
        assert_eq!(e.counters.param_sets_answer_lost, 2);
        let values: Vec<f32> = msgs(&a)
            .into_iter()
            .filter_map(|m| match m {
                MavMessage::PARAM_VALUE(v) => Some(v.param_value),
                _ => None,
            })
            .collect();
        // Every PARAM_VALUE is the value in force: the third set's.
        assert_eq!(values, vec![22.0, 22.0, 22.0]);
        for m in &changes[3..] {
            e.on_params(m);
        }
        assert_eq!(e.counters.requests, MAX_PENDING_SETS as u64 + 1);
        assert_eq!(e.counters.answered, e.counters.requests);
        assert_eq!(e.counters.param_sets, MAX_PENDING_SETS as u64 - 2);
    }

    #[test]
    fn missions_are_empty_and_ftp_is_refused_so_clients_stop() {
        let mut e = endpoint();
        let now = Now::default();
        let from = header(255, 190);
        let a = e.handle(
            &Incoming::Message(
                from,
                MavMessage::MISSION_REQUEST_LIST(mav::MISSION_REQUEST_LIST_DATA {
                    target_system: 1,
                    target_component: 1,
                    mission_type: mav::MavMissionType::MAV_MISSION_TYPE_FENCE,
                }),
            ),
            &now,
        );
        match msgs(&a)[0] {
            MavMessage::MISSION_COUNT(c) => {
                assert_eq!(c.count, 0);
                assert_eq!(c.mission_type, mav::MavMissionType::MAV_MISSION_TYPE_FENCE);
            }
            m => panic!("{m:?}"),
        }
        let a = e.handle(
            &Incoming::Message(
                from,
                MavMessage::MISSION_COUNT(mav::MISSION_COUNT_DATA {
                    count: 3,
                    target_system: 1,
                    target_component: 1,
                    ..Default::default()
                }),
            ),
            &now,
        );
        assert!(matches!(msgs(&a)[0], MavMessage::MISSION_ACK(m)
            if m.mavtype == mav::MavMissionResult::MAV_MISSION_DENIED));
        // FTP OpenFileRO "@PARAM/param.pck" with seq 41: NAK FileNotFound, seq 42.
        let mut req = [0u8; 251];
        req[..2].copy_from_slice(&41u16.to_le_bytes());
        req[3] = 4;
        let a = e.handle(
            &Incoming::Message(
                from,
                MavMessage::FILE_TRANSFER_PROTOCOL(mav::FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: 1,
                    target_component: 1,
                    payload: req,
                }),
            ),
            &now,
        );
        let MavMessage::FILE_TRANSFER_PROTOCOL(f) = msgs(&a)[0] else {
            panic!("{a:?}")
        };
        assert_eq!(u16::from_le_bytes([f.payload[0], f.payload[1]]), 42);
        assert_eq!((f.payload[3], f.payload[4], f.payload[5]), (ftp::NAK, 1, 4));
        assert_eq!(f.payload[12], ftp::ERR_FILE_NOT_FOUND);
        req[3] = ftp::RESET_SESSIONS;
        assert_eq!(ftp_answer(&req)[3], ftp::ACK);
        req[3] = 200;
        assert_eq!(ftp_answer(&req)[12], ftp::ERR_UNKNOWN_COMMAND);
        assert_eq!(e.counters.requests, e.counters.answered);
    }

    #[test]
    fn version_bytes_are_px4s_layout() {
        assert_eq!(sw_version("1.14.3"), 0x010E_0300);
        assert_eq!(sw_version("0.1.0"), 0x0001_0000);
    }
}
