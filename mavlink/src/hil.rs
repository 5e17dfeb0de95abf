//! MAVLink at the hardware-in-the-loop boundary: frame conversions, the state and command
//! messages, and the input filter. Pure functions and one byte-stream decoder; no I/O (the
//! transports are in [`crate::link`], the processes in `processes/hil` and `processes/gcs`).
//!
//! # Frames (converted here, once)
//!
//! | | the stack | MAVLink |
//! |---|---|---|
//! | world | ENU: x east, y north, z up | NED: x north, y east, z down |
//! | body | FLU: x forward, y left, z up | FRD: x forward, y right, z down |
//!
//! Vectors: `ned = (enu.y, enu.x, -enu.z)` and `frd = (flu.x, -flu.y, -flu.z)`; each map is its
//! own inverse and both are proper rotations (by pi about `(1, 1, 0)/sqrt 2` and about x). So
//! the attitude converts as `q_ned_frd = q_ne * o * q_fb` with `q_ne`, `q_fb` those rotations
//! (Hamilton `[w, x, y, z]`, body to world on both sides; MAVLink's `q` fields are the same
//! convention: FRD body to NED). The stack's `omega_world` is the world-frame angular velocity;
//! MAVLink carries body rates: `rates_frd = frd(o^-1 omega_world)`.
//!
//! # Precision of the state messages
//!
//! - `ODOMETRY`: float32 position, velocity, quaternion and rates: about 6e-8 relative (1.2 um at
//!   20 m), the same resolution everywhere.
//! - `HIL_STATE_QUATERNION`: float32 attitude and rates; position as lat/lon in 1e-7 degrees and
//!   altitude in mm (integers), velocity in cm/s (`i16`, so at most 327 m/s). Converted with a
//!   flat earth about [`Home`] (sphere of radius [`EARTH_RADIUS_M`], equirectangular): one lat
//!   step is 1.113 cm, one lon step 1.113 cm * cos(lat0) (0.75 cm at PX4's home), altitude 1 mm,
//!   velocity 1 cm/s; rounding halves these. The flat-earth error itself is below 1 mm within
//!   1 km of home (it grows with the square of the distance).
//!
//! # Commands (see docs/src/hil.md)
//!
//! - Torque mode: `HIL_ACTUATOR_CONTROLS`, by default `controls[i] = f_i / force_max` for rotors
//!   `1..n` in the scenario's output order (forces from [`RotorModel::mix_saturated`]), linear
//!   in force; with `hil.actuator_output = "px4_normalized"` PX4's normalised motor commands in
//!   PX4's motor order through the thrust curve ([`crate::px4`]).
//! - Rate mode: `SET_ATTITUDE_TARGET` with FRD body rates and `thrust = u_T / thrust_scale`,
//!   [`thrust_scale`] = `n force_max` with `n` rotors, else `2 m g`.
//!
//! # The input filter: [`LinkDecoder`]
//!
//! ```text
//! pub fn LinkDecoder::new(config: FilterConfig) -> LinkDecoder
//! pub fn LinkDecoder::with_framing(config: FilterConfig, framing: Framing) -> LinkDecoder
//! pub fn LinkDecoder::push(&mut self, bytes: &[u8]) -> Vec<Accepted>
//! pub fn LinkDecoder::counters(&self) -> &Counters
//! ```
//!
//! `push` takes raw link bytes: on a stream in chunks of any size (a TCP read, one byte), on
//! UDP one datagram at a time, each parsed on its own ([`crate::frame`], the crate's one
//! frame scanner); it frames MAVLink 2, and returns the states (and heartbeats) that pass the filter; everything
//! else is counted in [`Counters`], never an error and never a panic, whatever the bytes.
//! A fuzz target is one line: `LinkDecoder::new(FilterConfig::default()).push(data);`.

use crate::frame::{self, Framing, Incoming, Piece, Scanner, STX_V2};
use igc::plant::PlantState;
use igc::rotors::{Allocated, RotorForces};
pub use igc::scenario::{Home, PeerIds, StateSource};
use igc::vehicle::{RotorModel, Vehicle};
use mavlink::dialects::common as mav;
use mavlink::Message as _;
use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector3};
use serde::Serialize;
use std::collections::BTreeMap;

pub use mav::MavMessage;

/// Earth radius of the flat-earth conversion, m (WGS84's semi-major axis; the test peer's).
pub const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// Component id of the bridge (an autopilot).
pub const BRIDGE_COMPONENT: u8 = 1;
/// Component id of the simulator peer (the protocol's).
pub const PEER_COMPONENT: u8 = 51;

/// `ned` of an ENU vector (and `enu` of a NED one: the map is its own inverse).
pub fn ned_from_enu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.y, v.x, -v.z)
}

/// `enu` of a NED vector.
pub fn enu_from_ned(v: &Vector3<f64>) -> Vector3<f64> {
    ned_from_enu(v)
}

/// `frd` of an FLU vector (its own inverse).
pub fn frd_from_flu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

/// `flu` of an FRD vector.
pub fn flu_from_frd(v: &Vector3<f64>) -> Vector3<f64> {
    frd_from_flu(v)
}

/// The rotation that maps ENU coordinates to NED ones (pi about `(1, 1, 0)/sqrt 2`).
pub fn q_ned_from_enu() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(
        &Unit::new_normalize(Vector3::new(1.0, 1.0, 0.0)),
        std::f64::consts::PI,
    )
}

/// The rotation that maps FRD coordinates to FLU ones (pi about x).
pub fn q_flu_from_frd() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

/// MAVLink attitude (FRD body to NED) of the stack's `o` (FLU body to ENU).
pub fn q_ned_frd(o: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    q_ned_from_enu() * o * q_flu_from_frd()
}

/// The stack's `o` (FLU body to ENU) of a MAVLink attitude (FRD body to NED).
pub fn q_enu_flu(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    q_ned_from_enu().inverse() * q * q_flu_from_frd().inverse()
}

/// `[w, x, y, z]` as float32, `w >= 0` (the same rotation).
pub fn wxyz_f32(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [q.w, q.i, q.j, q.k].map(|c| (s * c) as f32)
}

/// A unit quaternion from float32 `[w, x, y, z]`; `None` unless finite with a norm within 10 %
/// of 1 (float32 quaternions are not exactly unit: renormalised here).
pub fn unit_from_wxyz_f32(q: &[f32; 4]) -> Option<UnitQuaternion<f64>> {
    let q = Quaternion::new(q[0] as f64, q[1] as f64, q[2] as f64, q[3] as f64);
    let n = q.norm();
    (n.is_finite() && (n - 1.0).abs() < 0.1).then(|| UnitQuaternion::new_normalize(q))
}

/// `q` or `-q` (the same rotation), whichever is nearer `reference`: keeps a stream of
/// attitudes continuous when the sender picks `w >= 0`, as the stack's own plant does.
pub fn nearest_sign(
    q: &UnitQuaternion<f64>,
    reference: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    if q.coords.dot(&reference.coords) < 0.0 {
        UnitQuaternion::new_unchecked(-q.into_inner())
    } else {
        *q
    }
}

/// Body rates FRD (MAVLink's `rollspeed, pitchspeed, yawspeed`) of the stack's `omega_world`.
pub fn rates_frd(o: &UnitQuaternion<f64>, omega_world: &Vector3<f64>) -> Vector3<f64> {
    frd_from_flu(&o.inverse_transform_vector(omega_world))
}

/// The stack's `omega_world` of FRD body rates, with `o` the stack's attitude.
pub fn omega_world_from_rates_frd(o: &UnitQuaternion<f64>, rates: &Vector3<f64>) -> Vector3<f64> {
    o.transform_vector(&flu_from_frd(rates))
}

/// Local ENU position, m, of lat/lon (1e-7 deg) and altitude (mm), about `home`.
pub fn local_enu(home: &Home, lat_e7: i32, lon_e7: i32, alt_mm: i32) -> Vector3<f64> {
    let dlat = (lat_e7 as f64 * 1e-7 - home.lat_deg).to_radians();
    let dlon = (lon_e7 as f64 * 1e-7 - home.lon_deg).to_radians();
    Vector3::new(
        dlon * EARTH_RADIUS_M * home.lat_deg.to_radians().cos(),
        dlat * EARTH_RADIUS_M,
        alt_mm as f64 * 1e-3 - home.alt_m,
    )
}

/// `(lat 1e-7 deg, lon 1e-7 deg, alt mm)` of a local ENU position about `home` (rounded,
/// saturated).
pub fn geodetic(home: &Home, p: &Vector3<f64>) -> (i32, i32, i32) {
    let lat = home.lat_deg + (p.y / EARTH_RADIUS_M).to_degrees();
    let lon =
        home.lon_deg + (p.x / (EARTH_RADIUS_M * home.lat_deg.to_radians().cos())).to_degrees();
    (
        (lat * 1e7).round() as i32,
        (lon * 1e7).round() as i32,
        ((home.alt_m + p.z) * 1e3).round() as i32,
    )
}

/// A state received from the peer, in the stack's frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkState {
    /// Plant time, integer microseconds: the peer's stamp less its first state's
    /// ([`LinkDecoder`]; jMAVSim stamps with the epoch, the project's peers from 0).
    pub time_usec: u64,
    /// The stamp as the peer sent it: the lockstep key its commands carry back.
    pub peer_time_usec: u64,
    /// m, ENU
    pub p: Vector3<f64>,
    /// m/s, ENU
    pub v: Vector3<f64>,
    /// FLU body to ENU
    pub o: UnitQuaternion<f64>,
    /// rad/s, world
    pub omega_world: Vector3<f64>,
    /// What an accelerometer measures (thrust and every other non-gravitational force over
    /// the mass), FLU body, m/s^2: `HIL_STATE_QUATERNION`'s `xacc..zacc` (1 mG steps); `None`
    /// from `ODOMETRY`, which carries none.
    pub specific_force_body: Option<Vector3<f64>>,
}

/// m/s^2 per G: the unit of `HIL_STATE_QUATERNION`'s `xacc..zacc` (mG).
pub const G0: f64 = 9.80665;

impl LinkState {
    /// Plant time, s.
    pub fn t(&self) -> f64 {
        self.time_usec as f64 * 1e-6
    }

    /// As the plant's state; the link carries no rotor forces, so they are given.
    pub fn plant_state(&self, rotor_forces: RotorForces) -> PlantState {
        PlantState {
            t: self.t(),
            p: self.p,
            v: self.v,
            o: self.o,
            omega_world: self.omega_world,
            rotor_forces,
        }
    }
}

/// Why a state message was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// Non-finite or absurd values (or a quaternion that is not near unit).
    Invalid,
    /// `frame_id` / `child_frame_id` the bridge does not handle.
    UnsupportedFrame,
}

/// Largest magnitude accepted for a position (m), velocity (m/s) or rate (rad/s).
pub const VALUE_LIMIT: f64 = 1e6;

fn finite_within(values: &[f32]) -> bool {
    values
        .iter()
        .all(|v| v.is_finite() && (*v as f64).abs() <= VALUE_LIMIT)
}

fn v3(x: f32, y: f32, z: f32) -> Vector3<f64> {
    Vector3::new(x as f64, y as f64, z as f64)
}

/// `ODOMETRY` (frame `MAV_FRAME_LOCAL_NED`; velocity in `MAV_FRAME_BODY_FRD` or
/// `MAV_FRAME_LOCAL_NED` per `child_frame_id`) in the stack's frames.
pub fn state_from_odometry(m: &mav::ODOMETRY_DATA) -> Result<LinkState, Reject> {
    let values = [
        m.x,
        m.y,
        m.z,
        m.vx,
        m.vy,
        m.vz,
        m.rollspeed,
        m.pitchspeed,
        m.yawspeed,
    ];
    if !finite_within(&values) {
        return Err(Reject::Invalid);
    }
    let q = unit_from_wxyz_f32(&m.q).ok_or(Reject::Invalid)?;
    if m.frame_id != mav::MavFrame::MAV_FRAME_LOCAL_NED {
        return Err(Reject::UnsupportedFrame);
    }
    let o = q_enu_flu(&q);
    let vel = v3(m.vx, m.vy, m.vz);
    let v = match m.child_frame_id {
        mav::MavFrame::MAV_FRAME_BODY_FRD => o.transform_vector(&flu_from_frd(&vel)),
        mav::MavFrame::MAV_FRAME_LOCAL_NED => enu_from_ned(&vel),
        _ => return Err(Reject::UnsupportedFrame),
    };
    Ok(LinkState {
        time_usec: m.time_usec,
        peer_time_usec: m.time_usec,
        p: enu_from_ned(&v3(m.x, m.y, m.z)),
        v,
        o,
        omega_world: omega_world_from_rates_frd(&o, &v3(m.rollspeed, m.pitchspeed, m.yawspeed)),
        specific_force_body: None,
    })
}

/// `HIL_STATE_QUATERNION` in the stack's frames, positions about `home`.
pub fn state_from_hil_state_quaternion(
    m: &mav::HIL_STATE_QUATERNION_DATA,
    home: &Home,
) -> Result<LinkState, Reject> {
    if !finite_within(&[m.rollspeed, m.pitchspeed, m.yawspeed]) {
        return Err(Reject::Invalid);
    }
    let q = unit_from_wxyz_f32(&m.attitude_quaternion).ok_or(Reject::Invalid)?;
    let o = q_enu_flu(&q);
    let v_ned = Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64) * 1e-2;
    Ok(LinkState {
        time_usec: m.time_usec,
        peer_time_usec: m.time_usec,
        p: local_enu(home, m.lat, m.lon, m.alt),
        v: enu_from_ned(&v_ned),
        o,
        omega_world: omega_world_from_rates_frd(&o, &v3(m.rollspeed, m.pitchspeed, m.yawspeed)),
        specific_force_body: Some(flu_from_frd(
            &(Vector3::new(m.xacc as f64, m.yacc as f64, m.zacc as f64) * (G0 * 1e-3)),
        )),
    })
}

/// One `HIL_SENSOR` in the stack's frames and SI units. A sensor is `Some` only when
/// `fields_updated` flags all of its fields (the message repeats stale values otherwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// Plant time, s: the stamp less the first state's, as [`LinkState::time_usec`].
    pub t: f64,
    /// The stamp as the peer sent it (a lockstep peer stepping on its sensors takes it back
    /// on the command).
    pub peer_time_usec: u64,
    /// Angular rate, FLU body, rad/s (the message's FRD `xgyro..zgyro`).
    pub gyro_body: Option<Vector3<f64>>,
    /// Specific force (what an accelerometer measures: at rest level, 9.8 m/s^2 up), FLU
    /// body, m/s^2 (the message's FRD `xacc..zacc`).
    pub accel_body: Option<Vector3<f64>>,
    /// Magnetic field, FLU body, gauss.
    pub mag_body_gauss: Option<Vector3<f64>>,
    /// Absolute pressure, Pa (the message's hPa x 100).
    pub baro_pressure_pa: Option<f64>,
    /// Altitude from the pressure, m, as the simulator computes it (above sea level).
    pub baro_altitude_m: Option<f64>,
}

/// One `HIL_GPS` in the stack's frames and SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssSample {
    /// Plant time, s (as [`SensorSample::t`]).
    pub t: f64,
    /// `GPS_FIX_TYPE`: 0-1 no fix, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed.
    pub fix_type: u8,
    /// Position, m, ENU about the home (lat/lon in 1e-7 deg, altitude in mm above sea level).
    pub position_world: Vector3<f64>,
    /// Velocity, m/s, ENU (the message's NED `vn, ve, vd` in cm/s).
    pub velocity_world: Vector3<f64>,
    /// Horizontal and vertical dilution of precision (`eph`, `epv` over 100); `None` when
    /// the message says unknown (`UINT16_MAX`).
    pub hdop: Option<f64>,
    /// Vertical dilution of precision, as `hdop`.
    pub vdop: Option<f64>,
    /// Satellites in view (255 unknown).
    pub satellites_visible: u8,
}

/// `HIL_SENSOR`'s `fields_updated` bits of each sensor (MAVLink's `HIL_SENSOR_UPDATED_FLAGS`).
pub mod sensor_fields {
    /// `xacc, yacc, zacc`.
    pub const ACCEL: u32 = 0b111;
    /// `xgyro, ygyro, zgyro`.
    pub const GYRO: u32 = 0b111 << 3;
    /// `xmag, ymag, zmag`.
    pub const MAG: u32 = 0b111 << 6;
    /// `abs_pressure`.
    pub const ABS_PRESSURE: u32 = 1 << 9;
    /// `pressure_alt`.
    pub const PRESSURE_ALT: u32 = 1 << 11;
}

/// `HIL_SENSOR` at plant time `t` (s) in the stack's frames; `Err(Invalid)` when a flagged
/// field is not finite or absurd.
pub fn sensor_from_hil_sensor(m: &mav::HIL_SENSOR_DATA, t: f64) -> Result<SensorSample, Reject> {
    let flags = m.fields_updated.bits();
    let has = |bits: u32| flags & bits == bits;
    let body = |bits: u32, x: f32, y: f32, z: f32| -> Result<Option<Vector3<f64>>, Reject> {
        if !has(bits) {
            return Ok(None);
        }
        if !finite_within(&[x, y, z]) {
            return Err(Reject::Invalid);
        }
        Ok(Some(flu_from_frd(&v3(x, y, z))))
    };
    let scalar = |bits: u32, v: f32, scale: f64| -> Result<Option<f64>, Reject> {
        match (has(bits), finite_within(&[v])) {
            (false, _) => Ok(None),
            (true, true) => Ok(Some(v as f64 * scale)),
            (true, false) => Err(Reject::Invalid),
        }
    };
    Ok(SensorSample {
        t,
        peer_time_usec: m.time_usec,
        gyro_body: body(sensor_fields::GYRO, m.xgyro, m.ygyro, m.zgyro)?,
        accel_body: body(sensor_fields::ACCEL, m.xacc, m.yacc, m.zacc)?,
        mag_body_gauss: body(sensor_fields::MAG, m.xmag, m.ymag, m.zmag)?,
        baro_pressure_pa: scalar(sensor_fields::ABS_PRESSURE, m.abs_pressure, 100.0)?,
        baro_altitude_m: scalar(sensor_fields::PRESSURE_ALT, m.pressure_alt, 1.0)?,
    })
}

/// `HIL_GPS` at plant time `t` (s), positions about `home`.
pub fn gnss_from_hil_gps(m: &mav::HIL_GPS_DATA, t: f64, home: &Home) -> GnssSample {
    let dop = |d: u16| (d != u16::MAX).then_some(d as f64 * 1e-2);
    let v_ned = Vector3::new(m.vn as f64, m.ve as f64, m.vd as f64) * 1e-2;
    GnssSample {
        t,
        fix_type: m.fix_type,
        position_world: local_enu(home, m.lat, m.lon, m.alt),
        velocity_world: enu_from_ned(&v_ned),
        hdop: dop(m.eph),
        vdop: dop(m.epv),
        satellites_visible: m.satellites_visible,
    }
}

/// The id of the state message `source` reads (what the bridge asks the peer for).
pub fn state_message_id(source: StateSource) -> u32 {
    match source {
        StateSource::Odometry => 331,
        StateSource::HilStateQuaternion => 115,
    }
}

/// The name of that message, as [`LinkDecoder::messages`] counts it.
pub fn state_message_name(source: StateSource) -> &'static str {
    match source {
        StateSource::Odometry => "ODOMETRY",
        StateSource::HilStateQuaternion => "HIL_STATE_QUATERNION",
    }
}

/// `COMMAND_LONG` `MAV_CMD_SET_MESSAGE_INTERVAL`: message `message_id` every `interval_us`
/// (PX4's simulator module asks its simulator for `HIL_STATE_QUATERNION` so; jMAVSim sends
/// none until asked). Target 0 (broadcast) reaches a peer not yet heard.
pub fn set_message_interval(
    message_id: u32,
    interval_us: f64,
    target_system: u8,
    target_component: u8,
) -> mav::COMMAND_LONG_DATA {
    mav::COMMAND_LONG_DATA {
        command: mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        param1: message_id as f32,
        param2: interval_us as f32,
        target_system,
        target_component,
        ..Default::default()
    }
}

/// `ODOMETRY` of a state, as the protocol's peer sends it (velocity in the FRD body frame).
pub fn odometry(state: &PlantState, time_usec: u64) -> mav::ODOMETRY_DATA {
    let [x, y, z] = f32s(&ned_from_enu(&state.p));
    let [vx, vy, vz] = f32s(&frd_from_flu(&state.o.inverse_transform_vector(&state.v)));
    let [rollspeed, pitchspeed, yawspeed] = f32s(&rates_frd(&state.o, &state.omega_world));
    mav::ODOMETRY_DATA {
        time_usec,
        x,
        y,
        z,
        q: wxyz_f32(&q_ned_frd(&state.o)),
        vx,
        vy,
        vz,
        rollspeed,
        pitchspeed,
        yawspeed,
        pose_covariance: [f32::NAN; 21],
        velocity_covariance: [f32::NAN; 21],
        frame_id: mav::MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: mav::MavFrame::MAV_FRAME_BODY_FRD,
        ..Default::default()
    }
}

/// A vector as MAVLink's `f32` fields carry it.
pub(crate) fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// A speed, m/s, in cm/s as MAVLink's `i16` fields carry it (rounded, clamped).
pub(crate) fn cm_per_s(v: f64) -> i16 {
    (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// `HIL_STATE_QUATERNION` of a state about `home`.
pub fn hil_state_quaternion(
    x: &PlantState,
    time_usec: u64,
    home: &Home,
) -> mav::HIL_STATE_QUATERNION_DATA {
    let (lat, lon, alt) = geodetic(home, &x.p);
    let v = ned_from_enu(&x.v);
    let w = rates_frd(&x.o, &x.omega_world);
    mav::HIL_STATE_QUATERNION_DATA {
        time_usec,
        attitude_quaternion: wxyz_f32(&q_ned_frd(&x.o)),
        rollspeed: w.x as f32,
        pitchspeed: w.y as f32,
        yawspeed: w.z as f32,
        lat,
        lon,
        alt,
        vx: cm_per_s(v.x),
        vy: cm_per_s(v.y),
        vz: cm_per_s(v.z),
        ..Default::default()
    }
}

/// Torque mode: rotor forces (N) that carry out `thrust` (N) and `torque_world` (N m) at
/// attitude `o`: the plant's own mixer and limits, on the body torque, with what the limits
/// cost ([`Allocated::saturation`]).
pub fn rotor_forces(
    rotors: &RotorModel,
    o: &UnitQuaternion<f64>,
    thrust: f64,
    torque_world: &Vector3<f64>,
) -> Allocated {
    rotors.mix_saturated(thrust, &o.inverse_transform_vector(torque_world))
}

/// Normalised rotor commands `u_i = f_i / force_max` (linear in force), one per force given.
pub fn rotor_controls(forces: &[f64], force_max: f64) -> Vec<f32> {
    forces.iter().map(|f| (f / force_max) as f32).collect()
}

/// Rotor forces (N) of normalised commands: the peer's inverse, `f_i = u_i force_max`.
pub fn forces_from_controls(u: &[f32], force_max: f64) -> Vec<f64> {
    u.iter().map(|&u| u as f64 * force_max).collect()
}

/// `HIL_ACTUATOR_CONTROLS` for the forces of rotors `1..n` (`n = forces.len()`, at most
/// [`igc::rotors::MAX_ROTORS`]; controls past `n` zero), armed, HIL.
pub fn hil_actuator_controls(
    time_usec: u64,
    forces: &[f64],
    force_max: f64,
    lockstep: bool,
) -> mav::HIL_ACTUATOR_CONTROLS_DATA {
    let mut controls = [0.0f32; 16];
    let n = forces.len().min(igc::rotors::MAX_ROTORS);
    controls[..n].copy_from_slice(&rotor_controls(&forces[..n], force_max));
    hil_actuator_controls_of(time_usec, controls, lockstep)
}

/// `HIL_ACTUATOR_CONTROLS` carrying `controls` as given (see [`crate::px4::ActuatorMap`]),
/// armed, HIL.
pub fn hil_actuator_controls_of(
    time_usec: u64,
    controls: [f32; 16],
    lockstep: bool,
) -> mav::HIL_ACTUATOR_CONTROLS_DATA {
    mav::HIL_ACTUATOR_CONTROLS_DATA {
        time_usec,
        flags: if lockstep {
            mav::HilActuatorControlsFlags::HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
        } else {
            mav::HilActuatorControlsFlags::empty()
        },
        controls,
        mode: mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            | mav::MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED,
    }
}

/// Rate mode: the collective thrust (N) that `SET_ATTITUDE_TARGET.thrust = 1` stands for:
/// `n force_max` with a rotor model of `n` rotors, else `2 m g`.
pub fn thrust_scale(vehicle: &Vehicle) -> f64 {
    match &vehicle.rotors {
        Some(r) => r.count() as f64 * r.force_max,
        None => 2.0 * vehicle.mass * vehicle.g,
    }
}

/// `SET_ATTITUDE_TARGET` with body rates (FLU command in, FRD on the link), attitude ignored.
pub fn set_attitude_target(
    time_boot_ms: u32,
    omega_body_flu: &Vector3<f64>,
    thrust: f64,
    thrust_scale: f64,
    target_system: u8,
) -> mav::SET_ATTITUDE_TARGET_DATA {
    let w = frd_from_flu(omega_body_flu);
    mav::SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: w.x as f32,
        body_pitch_rate: w.y as f32,
        body_yaw_rate: w.z as f32,
        thrust: (thrust / thrust_scale) as f32,
        target_system,
        target_component: PEER_COMPONENT,
        type_mask: mav::AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        ..Default::default()
    }
}

/// `HEARTBEAT` of the bridge (a HIL quadrotor).
pub fn heartbeat(armed: bool) -> mav::HEARTBEAT_DATA {
    let mut mode = mav::MavModeFlag::MAV_MODE_FLAG_HIL_ENABLED;
    if armed {
        mode |= mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode: mode,
        system_status: mav::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    }
}

/// What the filter accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterConfig {
    /// With [`PeerIds::Configured`], messages from any other system id are ignored (and
    /// counted).
    pub peer_system_id: u8,
    /// Whose messages are taken: the configured system, or the first heard.
    pub peer_ids: PeerIds,
    /// The state message in use (`hil.state`).
    pub source: StateSource,
    /// The home that `HIL_STATE_QUATERNION` positions are about.
    pub home: Home,
    /// The peer's clock starts with whichever comes first, a state or a sensor sample (the
    /// estimator steps on `HIL_SENSOR`); else with the first state, and samples before it are
    /// dropped.
    pub sensor_clock: bool,
}

impl Default for FilterConfig {
    fn default() -> Self {
        FilterConfig {
            peer_system_id: 1,
            peer_ids: PeerIds::Configured,
            source: StateSource::Odometry,
            home: Home::default(),
            sensor_clock: false,
        }
    }
}

/// What the filter saw, by kind. Everything but `states`, `heartbeats` and `other_messages`
/// is an ignored input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Bytes pushed.
    pub bytes: u64,
    /// Valid MAVLink 2 frames (checksum correct), from anyone.
    pub frames: u64,
    /// Bytes outside any valid frame (noise, the remains of broken frames).
    pub garbage_bytes: u64,
    /// Frame candidates rejected: bad checksum (corrupt or truncated), unknown message id,
    /// unsupported incompatibility flags.
    pub bad_frames: u64,
    /// Valid MAVLink 1 frames (the protocol is MAVLink 2 only).
    pub mavlink1: u64,
    /// Checksum right but the payload does not decode (an enum out of range).
    pub unparseable: u64,
    /// From a system id other than the peer's.
    pub wrong_system: u64,
    /// States with non-finite or absurd values.
    pub invalid_values: u64,
    /// States whose `time_usec` is not after the last accepted one (duplicates, reordering).
    pub out_of_order: u64,
    /// `ODOMETRY` in frames the bridge does not handle.
    pub unsupported_frame: u64,
    /// Valid states of the source not in use (`--state both` sends both).
    pub other_source: u64,
    /// Other messages from the peer (not needed, not an error; by name in
    /// [`LinkDecoder::messages`]).
    pub other_messages: u64,
    /// `HIL_SENSOR` and `HIL_GPS` parsed into samples.
    pub sensor_samples: u64,
    /// `HIL_GPS` parsed into samples.
    pub gnss_samples: u64,
    /// `HIL_SENSOR` with a flagged field not finite or absurd.
    pub invalid_samples: u64,
    /// Samples before the first state (no plant time yet): not passed on.
    pub samples_before_first_state: u64,
    /// Heartbeats of the peer.
    pub heartbeats: u64,
    /// States accepted.
    pub states: u64,
}

impl Counters {
    /// Inputs ignored as bad (frames, system ids, values, order).
    pub fn ignored(&self) -> u64 {
        self.bad_frames
            + self.mavlink1
            + self.unparseable
            + self.wrong_system
            + self.invalid_values
            + self.out_of_order
            + self.unsupported_frame
            + self.invalid_samples
    }
}

/// What the filter lets through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Accepted {
    /// A state that passed the filter.
    State(LinkState),
    /// A heartbeat of the peer.
    Heartbeat,
    /// A `HIL_SENSOR`'s sensors.
    Sensor(SensorSample),
    /// A `HIL_GPS`.
    Gnss(GnssSample),
}

/// The peer's ids: configured or first heard, with the component first heard from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct PeerHeard {
    /// The peer's system id.
    pub system_id: u8,
    /// The component first heard from it.
    pub component_id: u8,
    /// Configured or first heard.
    pub ids: PeerIds,
}

/// The input filter: MAVLink 2 framing, system id, values, time order (see the module docs).
#[derive(Debug, Clone)]
pub struct LinkDecoder {
    config: FilterConfig,
    scanner: Scanner,
    last_time_usec: Option<u64>,
    /// The first state's stamp: plant time is the stamps less it.
    time_base_usec: Option<u64>,
    peer: Option<PeerHeard>,
    /// Every message taken from the peer, by name.
    messages: BTreeMap<&'static str, u64>,
    counters: Counters,
}

impl LinkDecoder {
    /// The filter of a byte stream (TCP, serial).
    pub fn new(config: FilterConfig) -> LinkDecoder {
        LinkDecoder::with_framing(config, Framing::Stream)
    }

    /// The filter of a link of this framing: a UDP link's datagrams are parsed each on its own.
    pub fn with_framing(config: FilterConfig, framing: Framing) -> LinkDecoder {
        LinkDecoder {
            config,
            scanner: Scanner::new(framing),
            last_time_usec: None,
            time_base_usec: None,
            peer: None,
            messages: BTreeMap::new(),
            counters: Counters::default(),
        }
    }

    /// What it saw, by kind.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Every message taken from the peer (valid, from its ids), by name.
    pub fn messages(&self) -> &BTreeMap<&'static str, u64> {
        &self.messages
    }

    /// The peer's ids, once heard.
    pub fn peer(&self) -> Option<PeerHeard> {
        self.peer
    }

    /// The peer's stamp of its first state (plant time 0), once one has come.
    pub fn time_base_usec(&self) -> Option<u64> {
        self.time_base_usec
    }

    /// Whether a frame from `system`/`component` is the peer's; the first heard becomes it
    /// with [`PeerIds::FirstHeard`], and the configured system's first component is noted.
    fn is_peer(&mut self, system: u8, component: u8) -> bool {
        let ids = self.config.peer_ids;
        match (self.peer, ids) {
            (Some(p), PeerIds::FirstHeard) => (p.system_id, p.component_id) == (system, component),
            (Some(p), PeerIds::Configured) => p.system_id == system,
            (None, PeerIds::Configured) if system != self.config.peer_system_id => false,
            (None, _) => {
                self.peer = Some(PeerHeard {
                    system_id: system,
                    component_id: component,
                    ids,
                });
                true
            }
        }
    }

    /// Plant time, s, of a sample stamped `time_usec`; `None` before the first state.
    fn sample_time(&mut self, time_usec: u64) -> Option<f64> {
        if self.config.sensor_clock {
            self.time_base_usec.get_or_insert(time_usec);
        }
        let t = self
            .time_base_usec
            .map(|base| (time_usec as f64 - base as f64) * 1e-6);
        if t.is_none() {
            self.counters.samples_before_first_state += 1;
        }
        t
    }

    /// Reads the link as `framing` from now on (the link is known once open); a stream's
    /// unfinished frame is dropped.
    pub fn set_framing(&mut self, framing: Framing) {
        self.scanner = Scanner::new(framing);
    }

    /// Feeds link bytes (a datagram, with [`Framing::Datagrams`]); returns what passed the
    /// filter, in order. On a stream an incomplete frame at the end waits for the next call,
    /// unless a complete valid frame after it shows that it will never complete (a truncated
    /// frame): then it is rejected at once, so a lockstep peer waiting for an answer to that
    /// next frame is not kept waiting. A datagram's unfinished frame is rejected at its end.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Accepted> {
        let mut out = Vec::new();
        self.counters.bytes += bytes.len() as u64;
        let mut frames = Vec::new();
        let c = &mut self.counters;
        self.scanner.push(bytes, &mut |piece| match piece {
            Piece::Noise(n) => c.garbage_bytes += n as u64,
            Piece::Broken(n) | Piece::Unfinished(n) => {
                c.bad_frames += 1;
                c.garbage_bytes += n as u64;
            }
            Piece::Frame(f) if f[0] == STX_V2 => frames.push(f.to_vec()),
            Piece::Frame(_) => c.mavlink1 += 1,
        });
        for f in frames {
            self.frame(&f, &mut out);
        }
        out
    }

    /// One valid MAVLink 2 frame.
    fn frame(&mut self, f: &[u8], out: &mut Vec<Accepted>) {
        self.counters.frames += 1;
        if !self.is_peer(frame::system_id(f), frame::component_id(f)) {
            self.counters.wrong_system += 1;
            return;
        }
        let decoded = frame::decode(f);
        if let Some(Incoming::Message(_, m)) = &decoded {
            *self.messages.entry(m.message_name()).or_default() += 1;
        }
        let c = &mut self.counters;
        let state = match decoded {
            Some(Incoming::Message(_, MavMessage::HEARTBEAT(_))) => {
                c.heartbeats += 1;
                out.push(Accepted::Heartbeat);
                return;
            }
            Some(Incoming::Message(_, MavMessage::ODOMETRY(m))) => {
                if self.config.source != StateSource::Odometry {
                    c.other_source += 1;
                    return;
                }
                state_from_odometry(&m)
            }
            Some(Incoming::Message(_, MavMessage::HIL_STATE_QUATERNION(m))) => {
                if self.config.source != StateSource::HilStateQuaternion {
                    c.other_source += 1;
                    return;
                }
                state_from_hil_state_quaternion(&m, &self.config.home)
            }
            Some(Incoming::Message(_, MavMessage::HIL_SENSOR(m))) => {
                if let Some(t) = self.sample_time(m.time_usec) {
                    match sensor_from_hil_sensor(&m, t) {
                        Ok(sample) => {
                            self.counters.sensor_samples += 1;
                            out.push(Accepted::Sensor(sample));
                        }
                        Err(_) => self.counters.invalid_samples += 1,
                    }
                }
                return;
            }
            Some(Incoming::Message(_, MavMessage::HIL_GPS(m))) => {
                if let Some(t) = self.sample_time(m.time_usec) {
                    self.counters.gnss_samples += 1;
                    out.push(Accepted::Gnss(gnss_from_hil_gps(&m, t, &self.config.home)));
                }
                return;
            }
            Some(Incoming::Message(..)) => {
                c.other_messages += 1;
                return;
            }
            // Not decodable as the dialect's message (what the ground-station endpoint reads
            // of such a command or set the bridge has no use for).
            Some(_) | None => {
                c.unparseable += 1;
                return;
            }
        };
        match state {
            Err(Reject::Invalid) => c.invalid_values += 1,
            Err(Reject::UnsupportedFrame) => c.unsupported_frame += 1,
            Ok(s) if self.last_time_usec.is_some_and(|t| s.peer_time_usec <= t) => {
                c.out_of_order += 1
            }
            // Before the clock's start (a sensor sample set it): out of order too.
            Ok(s)
                if self
                    .time_base_usec
                    .is_some_and(|base| s.peer_time_usec < base) =>
            {
                c.out_of_order += 1
            }
            Ok(mut s) => {
                self.last_time_usec = Some(s.peer_time_usec);
                let base = *self.time_base_usec.get_or_insert(s.peer_time_usec);
                s.time_usec = s.peer_time_usec - base;
                c.states += 1;
                out.push(Accepted::State(s));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use mavlink::MavHeader;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn random_unit(r: &mut impl FnMut() -> f64) -> UnitQuaternion<f64> {
        UnitQuaternion::new_normalize(Quaternion::new(r(), r(), r(), r()))
    }

    fn random_vec(r: &mut impl FnMut() -> f64, scale: f64) -> Vector3<f64> {
        Vector3::new(r(), r(), r()) * scale
    }

    fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
        a.angle_to(b)
    }

    #[test]
    fn vector_maps_swap_axes_and_are_their_own_inverse() {
        let v = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(ned_from_enu(&v), Vector3::new(2.0, 1.0, -3.0));
        assert_eq!(frd_from_flu(&v), Vector3::new(1.0, -2.0, -3.0));
        assert_eq!(enu_from_ned(&ned_from_enu(&v)), v);
        assert_eq!(flu_from_frd(&frd_from_flu(&v)), v);
        // The quaternions are the same maps.
        assert_relative_eq!(q_ned_from_enu() * v, ned_from_enu(&v), epsilon = 1e-15);
        assert_relative_eq!(q_flu_from_frd() * v, flu_from_frd(&v), epsilon = 1e-15);
    }

    #[test]
    fn level_nose_east_is_yaw_90_in_ned() {
        // The stack's identity: FLU x (the nose) along ENU x = east.
        let q = q_ned_frd(&UnitQuaternion::identity());
        let (roll, pitch, yaw) = q.euler_angles();
        assert_relative_eq!(roll, 0.0, epsilon = 1e-12);
        assert_relative_eq!(pitch, 0.0, epsilon = 1e-12);
        assert_relative_eq!(yaw, FRAC_PI_2, epsilon = 1e-12);
    }

    #[test]
    fn level_nose_north_is_the_ned_identity() {
        // Yaw +90 deg about ENU z (counter-clockwise from above) turns the nose to north.
        let o = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let q = q_ned_frd(&o);
        assert_relative_eq!(
            angle_between(&q, &UnitQuaternion::identity()),
            0.0,
            epsilon = 1e-12
        );
    }

    #[test]
    fn roll_pitch_yaw_map_to_ned_euler_angles_with_their_signs() {
        // From nose north: FLU roll +a about x (left side up = right wing down) is FRD roll +a;
        // FLU +a about y (left) puts the nose down: FRD pitch -a; FLU +a about z (up,
        // counter-clockwise) is NED yaw -a (clockwise positive).
        let north = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let a = 0.3;
        for (axis, expect) in [
            (Vector3::x_axis(), (a, 0.0, 0.0)),
            (Vector3::y_axis(), (0.0, -a, 0.0)),
            (Vector3::z_axis(), (0.0, 0.0, -a)),
        ] {
            let o = north * UnitQuaternion::from_axis_angle(&axis, a);
            let (r, p, y) = q_ned_frd(&o).euler_angles();
            assert_relative_eq!(r, expect.0, epsilon = 1e-12);
            assert_relative_eq!(p, expect.1, epsilon = 1e-12);
            assert_relative_eq!(y, expect.2, epsilon = 1e-12);
        }
    }

    #[test]
    fn attitude_conversion_agrees_with_the_rotation_matrices() {
        // Independent of the quaternion algebra: R_ned_frd = T_ne R_enu_flu T_fb.
        let t_ne = nalgebra::Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);
        let t_fb = nalgebra::Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let mut r = igc::testing::uniform();
        for _ in 0..200 {
            let o = random_unit(&mut r);
            let expect = t_ne * o.to_rotation_matrix().matrix() * t_fb;
            let got = q_ned_frd(&o).to_rotation_matrix();
            assert_relative_eq!(*got.matrix(), expect, epsilon = 1e-12);
        }
    }

    #[test]
    fn attitude_round_trips_and_vectors_convert_consistently() {
        let mut r = igc::testing::uniform();
        for _ in 0..200 {
            let o = random_unit(&mut r);
            let back = q_enu_flu(&q_ned_frd(&o));
            assert!(angle_between(&back, &o) < 1e-12);
            // A body vector mapped to the world either way.
            let b = random_vec(&mut r, 5.0);
            let via_stack = ned_from_enu(&(o * b));
            let via_mavlink = q_ned_frd(&o) * frd_from_flu(&b);
            assert_relative_eq!(via_stack, via_mavlink, epsilon = 1e-12);
        }
    }

    #[test]
    fn body_rates_round_trip_and_match_the_world_rate() {
        let mut r = igc::testing::uniform();
        for _ in 0..200 {
            let o = random_unit(&mut r);
            let w = random_vec(&mut r, 3.0);
            let rates = rates_frd(&o, &w);
            assert_relative_eq!(omega_world_from_rates_frd(&o, &rates), w, epsilon = 1e-12);
            // Angular velocity is a vector: FRD body rates mapped by the MAVLink attitude give
            // the NED world rate.
            assert_relative_eq!(q_ned_frd(&o) * rates, ned_from_enu(&w), epsilon = 1e-12);
        }
        // Yawing left (counter-clockwise from above, +z ENU) is a negative NED yaw rate.
        let rates = rates_frd(&UnitQuaternion::identity(), &Vector3::new(0.0, 0.0, 1.0));
        assert_relative_eq!(rates, Vector3::new(0.0, 0.0, -1.0));
    }

    #[test]
    fn geodetic_steps_have_the_stated_precision() {
        let home = Home::default();
        let (lat, lon, alt) = geodetic(&home, &Vector3::zeros());
        assert_eq!((lat, lon, alt), (473977420, 85455940, 488000));
        let north = local_enu(&home, lat + 1, lon, alt);
        let east = local_enu(&home, lat, lon + 1, alt);
        assert_relative_eq!(north.y, 0.011132, epsilon = 1e-6);
        assert_relative_eq!(
            east.x,
            0.011132 * 47.397742f64.to_radians().cos(),
            epsilon = 1e-6
        );
        assert_relative_eq!(local_enu(&home, lat, lon, alt + 1).z, 1e-3, epsilon = 1e-12);
        let mut r = igc::testing::uniform();
        for _ in 0..200 {
            let p = random_vec(&mut r, 500.0);
            let (a, b, c) = geodetic(&home, &p);
            let back = local_enu(&home, a, b, c);
            assert!((back.y - p.y).abs() <= 0.00557, "{back} {p}");
            assert!((back.x - p.x).abs() <= 0.0038, "{back} {p}");
            assert!((back.z - p.z).abs() <= 0.0005 + 1e-9, "{back} {p}");
        }
    }

    fn state(r: &mut impl FnMut() -> f64) -> PlantState {
        PlantState {
            t: 1.234,
            p: random_vec(r, 20.0),
            v: random_vec(r, 3.0),
            o: random_unit(r),
            omega_world: random_vec(r, 2.0),
            rotor_forces: [0.0; igc::rotors::MAX_ROTORS],
        }
    }

    #[test]
    fn odometry_carries_the_state_to_float32_precision() {
        let mut r = igc::testing::uniform();
        for _ in 0..100 {
            let x = state(&mut r);
            let s = state_from_odometry(&odometry(&x, 1_234_000)).unwrap();
            assert_eq!(s.time_usec, 1_234_000);
            assert_relative_eq!(s.p, x.p, epsilon = 20.0 * 1.2e-7);
            assert_relative_eq!(s.v, x.v, epsilon = 1e-6);
            assert!(angle_between(&s.o, &x.o) < 1e-6);
            assert_relative_eq!(s.omega_world, x.omega_world, epsilon = 1e-6);
        }
    }

    #[test]
    fn odometry_velocity_in_the_local_ned_frame_is_used_as_such() {
        let mut r = igc::testing::uniform();
        let x = state(&mut r);
        let mut m = odometry(&x, 5);
        let v = ned_from_enu(&x.v);
        (m.vx, m.vy, m.vz) = (v.x as f32, v.y as f32, v.z as f32);
        m.child_frame_id = mav::MavFrame::MAV_FRAME_LOCAL_NED;
        assert_relative_eq!(state_from_odometry(&m).unwrap().v, x.v, epsilon = 1e-6);
        m.child_frame_id = mav::MavFrame::MAV_FRAME_LOCAL_ENU;
        assert_eq!(state_from_odometry(&m), Err(Reject::UnsupportedFrame));
        m.child_frame_id = mav::MavFrame::MAV_FRAME_BODY_FRD;
        m.frame_id = mav::MavFrame::MAV_FRAME_LOCAL_FRD;
        assert_eq!(state_from_odometry(&m), Err(Reject::UnsupportedFrame));
    }

    #[test]
    fn hil_state_quaternion_carries_centimetres_and_cm_per_s() {
        let home = Home::default();
        let mut r = igc::testing::uniform();
        for _ in 0..100 {
            let x = state(&mut r);
            let s = state_from_hil_state_quaternion(&hil_state_quaternion(&x, 7, &home), &home)
                .unwrap();
            assert!((s.p - x.p).abs().max() <= 0.00557, "{} {}", s.p, x.p);
            assert!((s.v - x.v).abs().max() <= 0.005 + 1e-9);
            assert!(angle_between(&s.o, &x.o) < 1e-6);
            assert_relative_eq!(s.omega_world, x.omega_world, epsilon = 1e-6);
        }
    }

    #[test]
    fn non_finite_and_non_unit_states_are_invalid() {
        let mut r = igc::testing::uniform();
        let x = state(&mut r);
        let good = odometry(&x, 1);
        for bad in [
            mav::ODOMETRY_DATA {
                x: f32::NAN,
                ..good.clone()
            },
            mav::ODOMETRY_DATA {
                vz: f32::INFINITY,
                ..good.clone()
            },
            mav::ODOMETRY_DATA {
                yawspeed: 1e30,
                ..good.clone()
            },
            mav::ODOMETRY_DATA {
                q: [0.0; 4],
                ..good.clone()
            },
            mav::ODOMETRY_DATA {
                q: [2.0, 0.0, 0.0, 0.0],
                ..good.clone()
            },
        ] {
            assert_eq!(state_from_odometry(&bad), Err(Reject::Invalid));
        }
    }

    fn rotors() -> RotorModel {
        RotorModel::from_spec(&igc::scenario::RotorSpec {
            arm_length: Some(0.25),
            yaw_moment_per_force: Some(0.016),
            force_min: 0.0,
            force_max: 6.0,
            time_constant: 0.0,
            ..Default::default()
        })
    }

    #[test]
    fn rotor_commands_are_force_over_force_max_and_invert() {
        let m = rotors();
        let o = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let torque_world = Vector3::new(0.05, -0.03, 0.01);
        let a = rotor_forces(&m, &o, 7.0, &torque_world);
        assert_eq!(a.saturation, 0);
        let f = a.forces;
        // The forces carry out the command in the body (no limit binds here).
        let (t, tau) = m.wrench(&f);
        assert_relative_eq!(t, 7.0, epsilon = 1e-12);
        assert_relative_eq!(o * tau, torque_world, epsilon = 1e-12);
        let msg = hil_actuator_controls(42, &f[..4], 6.0, true);
        for (u, f) in msg.controls.iter().zip(&f) {
            assert_relative_eq!(*u as f64, f / 6.0, epsilon = 1e-7);
        }
        assert!(msg.controls[4..].iter().all(|&c| c == 0.0));
        assert_eq!(msg.flags.bits(), 1);
        assert_eq!(msg.mode.bits(), 128 | 32);
        assert_eq!(
            hil_actuator_controls(42, &f[..4], 6.0, false).flags.bits(),
            0
        );
        let back = forces_from_controls(&msg.controls[..4], 6.0);
        for (b, f) in back.iter().zip(&f) {
            assert_relative_eq!(b, f, epsilon = 6.0 * 1e-7);
        }
        // Saturated: the limits of the scenario's rotors, 0..1 on the link.
        let a = rotor_forces(&m, &o, 100.0, &Vector3::zeros());
        assert_ne!(a.saturation, 0);
        assert!(rotor_controls(&a.forces[..4], 6.0)
            .iter()
            .all(|&u| u == 1.0));
    }

    #[test]
    fn rate_command_goes_out_in_frd_with_normalised_thrust() {
        let m = set_attitude_target(12, &Vector3::new(0.1, 0.2, 0.3), 6.0, 12.0, 1);
        assert_eq!(
            (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate),
            (0.1, -0.2, -0.3)
        );
        assert_eq!(m.thrust, 0.5);
        assert_eq!(m.type_mask.bits(), 128);
        assert_eq!(m.time_boot_ms, 12);
    }

    // ---- the input filter ----

    fn frame(sys: u8, seq: u8, m: MavMessage) -> Vec<u8> {
        frame::encode(sys, PEER_COMPONENT, seq, &m)
    }

    fn odo(time_usec: u64) -> MavMessage {
        let mut r = igc::testing::uniform();
        MavMessage::ODOMETRY(odometry(&state(&mut r), time_usec))
    }

    fn stream(n: u64) -> Vec<u8> {
        let mut b = Vec::new();
        for k in 0..n {
            b.extend(frame(1, k as u8, odo(k * 1000)));
            if k % 3 == 0 {
                b.extend(frame(1, k as u8, MavMessage::HEARTBEAT(heartbeat(true))));
            }
        }
        b
    }

    fn times(acc: &[Accepted]) -> Vec<u64> {
        acc.iter()
            .filter_map(|a| match a {
                Accepted::State(s) => Some(s.peer_time_usec),
                _ => None,
            })
            .collect()
    }

    fn hqs(time_usec: u64) -> MavMessage {
        let mut r = igc::testing::uniform();
        let home = Home::default();
        MavMessage::HIL_STATE_QUATERNION(hil_state_quaternion(&state(&mut r), time_usec, &home))
    }

    fn from(system: u8, component: u8, seq: u8, m: MavMessage) -> Vec<u8> {
        frame::encode(system, component, seq, &m)
    }

    #[test]
    fn plant_time_is_the_stamps_less_the_first_states() {
        // jMAVSim stamps with the epoch: 2026-12-24 in microseconds.
        let epoch = 1_798_070_400_000_000u64;
        let mut bytes = frame(1, 0, odo(epoch));
        bytes.extend(frame(1, 1, odo(epoch + 4000)));
        let mut d = LinkDecoder::new(FilterConfig::default());
        let got: Vec<(u64, u64)> = d
            .push(&bytes)
            .iter()
            .filter_map(|a| match a {
                Accepted::State(s) => Some((s.time_usec, s.peer_time_usec)),
                _ => None,
            })
            .collect();
        assert_eq!(got, vec![(0, epoch), (4000, epoch + 4000)]);
        assert_eq!(d.time_base_usec(), Some(epoch));
    }

    #[test]
    fn the_first_heard_ids_are_the_peers_and_others_are_ignored() {
        let config = FilterConfig {
            peer_ids: PeerIds::FirstHeard,
            source: StateSource::HilStateQuaternion,
            ..FilterConfig::default()
        };
        // pymavlink's default ids: system 255, component 0.
        let mut bytes = from(255, 0, 0, hqs(0));
        bytes.extend(from(1, 51, 1, hqs(1000)));
        bytes.extend(from(255, 1, 2, hqs(2000)));
        bytes.extend(from(255, 0, 3, hqs(3000)));
        let mut d = LinkDecoder::new(config);
        assert_eq!(times(&d.push(&bytes)), vec![0, 3000]);
        assert_eq!(d.counters().wrong_system, 2);
        let peer = d.peer().unwrap();
        assert_eq!((peer.system_id, peer.component_id), (255, 0));
        assert_eq!(peer.ids, PeerIds::FirstHeard);
        // Configured: the system is the configured one; its first component is noted.
        let mut d = LinkDecoder::new(FilterConfig::default());
        let mut bytes = from(255, 0, 0, odo(0));
        bytes.extend(from(1, 51, 1, odo(1000)));
        assert_eq!(times(&d.push(&bytes)), vec![1000]);
        let peer = d.peer().unwrap();
        assert_eq!((peer.system_id, peer.component_id), (1, 51));
    }

    #[test]
    fn what_the_stack_does_not_use_is_counted_by_name_not_as_an_error() {
        let mut bytes = frame(1, 0, odo(0));
        let time = mav::SYSTEM_TIME_DATA {
            time_unix_usec: 1,
            time_boot_ms: 2,
        };
        bytes.extend(frame(1, 1, MavMessage::SYSTEM_TIME(time.clone())));
        bytes.extend(frame(1, 2, MavMessage::SYSTEM_TIME(time)));
        bytes.extend(frame(
            1,
            3,
            MavMessage::HIL_GPS(mav::HIL_GPS_DATA::default()),
        ));
        let mut d = LinkDecoder::new(FilterConfig::default());
        d.push(&bytes);
        let m = d.messages();
        assert_eq!(m.get("SYSTEM_TIME"), Some(&2));
        assert_eq!(m.get("HIL_GPS"), Some(&1));
        assert_eq!(m.get("ODOMETRY"), Some(&1));
        let c = d.counters();
        assert_eq!((c.other_messages, c.gnss_samples, c.ignored()), (2, 1, 0));
    }

    fn hil_sensor(flags: u32) -> mav::HIL_SENSOR_DATA {
        mav::HIL_SENSOR_DATA {
            time_usec: 2_500_000,
            xacc: 0.5,
            yacc: -1.0,
            zacc: -9.81,
            xgyro: 0.1,
            ygyro: 0.2,
            zgyro: -0.3,
            xmag: 0.21,
            ymag: 0.01,
            zmag: 0.42,
            abs_pressure: 1013.25,
            pressure_alt: 488.5,
            fields_updated: mav::HilSensorUpdatedFlags::from_bits_truncate(flags),
            ..Default::default()
        }
    }

    #[test]
    fn hil_sensor_is_flu_si_and_only_the_flagged_sensors() {
        // Hand-computed: FRD (x, y, z) is FLU (x, -y, -z); a level vehicle at rest feels
        // -9.81 m/s^2 along FRD z, i.e. +9.81 up along FLU z; 1013.25 hPa is 101325 Pa.
        let all = sensor_fields::ACCEL
            | sensor_fields::GYRO
            | sensor_fields::MAG
            | sensor_fields::ABS_PRESSURE
            | sensor_fields::PRESSURE_ALT;
        let s = sensor_from_hil_sensor(&hil_sensor(all), 1.5).unwrap();
        assert_eq!(s.t, 1.5);
        let close = |a: Vector3<f64>, b: [f64; 3]| {
            assert_relative_eq!(a, Vector3::from(b), epsilon = 1e-6);
        };
        close(s.accel_body.unwrap(), [0.5, 1.0, 9.81]);
        close(s.gyro_body.unwrap(), [0.1, -0.2, 0.3]);
        close(s.mag_body_gauss.unwrap(), [0.21, -0.01, -0.42]);
        assert_relative_eq!(s.baro_pressure_pa.unwrap(), 101325.0, epsilon = 1e-2);
        assert_relative_eq!(s.baro_altitude_m.unwrap(), 488.5, epsilon = 1e-4);
        // RotorPy's bridge flags accelerometer and gyro only (7 | 56): mag and baro are none.
        let s = sensor_from_hil_sensor(&hil_sensor(63), 0.0).unwrap();
        assert!(s.accel_body.is_some() && s.gyro_body.is_some());
        assert_eq!((s.mag_body_gauss, s.baro_pressure_pa), (None, None));
        // One axis of three flagged is not a gyro sample.
        let s = sensor_from_hil_sensor(&hil_sensor(0b01000), 0.0).unwrap();
        assert_eq!(s.gyro_body, None);
        // A flagged NaN is invalid; an unflagged one is not read.
        let mut m = hil_sensor(sensor_fields::GYRO);
        m.xacc = f32::NAN;
        assert!(sensor_from_hil_sensor(&m, 0.0).is_ok());
        m.xgyro = f32::NAN;
        assert_eq!(sensor_from_hil_sensor(&m, 0.0), Err(Reject::Invalid));
    }

    #[test]
    fn hil_gps_is_metres_from_the_home_and_enu_velocity() {
        let home = Home {
            lat_deg: 40.0,
            lon_deg: -74.3,
            alt_m: 0.0,
        };
        // 1e-5 deg north is 1.1132 m (R pi / 180 1e-5); 1e-5 deg east at 40 deg is
        // 1.1132 cos(40 deg) = 0.85276 m; 2500 mm above sea level is 2.5 m up.
        let m = mav::HIL_GPS_DATA {
            time_usec: 0,
            lat: 400_000_100,
            lon: -742_999_900,
            alt: 2500,
            eph: 120,
            epv: u16::MAX,
            vn: 150,
            ve: -20,
            vd: 30,
            fix_type: 3,
            satellites_visible: 10,
            ..Default::default()
        };
        let g = gnss_from_hil_gps(&m, 0.25, &home);
        assert_relative_eq!(g.position_world.x, 0.852_76, epsilon = 1e-5);
        assert_relative_eq!(g.position_world.y, 1.113_19, epsilon = 1e-5);
        assert_relative_eq!(g.position_world.z, 2.5, epsilon = 1e-12);
        assert_relative_eq!(
            g.velocity_world,
            Vector3::new(-0.2, 1.5, -0.3),
            epsilon = 1e-12
        );
        assert_eq!((g.hdop, g.vdop), (Some(1.2), None));
        assert_eq!((g.t, g.fix_type, g.satellites_visible), (0.25, 3, 10));
    }

    #[test]
    fn samples_get_the_states_time_base_and_wait_for_the_first_state() {
        let mut early = hil_sensor(sensor_fields::GYRO);
        early.time_usec = 900;
        let mut late = hil_sensor(sensor_fields::GYRO);
        late.time_usec = 1000 + 2500;
        let mut bytes = frame(1, 0, MavMessage::HIL_SENSOR(early));
        bytes.extend(frame(1, 1, odo(1000)));
        bytes.extend(frame(1, 2, MavMessage::HIL_SENSOR(late)));
        let mut d = LinkDecoder::new(FilterConfig::default());
        let got = d.push(&bytes);
        let t: Vec<f64> = got
            .iter()
            .filter_map(|a| match a {
                Accepted::Sensor(s) => Some(s.t),
                _ => None,
            })
            .collect();
        assert_eq!(t.len(), 1);
        assert_relative_eq!(t[0], 0.0025, epsilon = 1e-12);
        let c = d.counters();
        assert_eq!((c.sensor_samples, c.samples_before_first_state), (1, 1));
    }

    #[test]
    fn the_interval_request_is_px4s() {
        let m = set_message_interval(
            state_message_id(StateSource::HilStateQuaternion),
            1000.0,
            0,
            0,
        );
        assert_eq!(m.command, mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
        assert_eq!((m.param1, m.param2), (115.0, 1000.0));
        assert_eq!(state_message_id(StateSource::Odometry), 331);
        assert_eq!(
            state_message_name(StateSource::HilStateQuaternion),
            MavMessage::HIL_STATE_QUATERNION(Default::default()).message_name()
        );
    }

    #[test]
    fn a_clean_stream_in_any_chunking_gives_every_state_once() {
        let bytes = stream(20);
        for chunk in [1, 2, 7, 64, 1000] {
            let mut d = LinkDecoder::new(FilterConfig::default());
            let mut got = Vec::new();
            for c in bytes.chunks(chunk) {
                got.extend(d.push(c));
            }
            assert_eq!(times(&got), (0..20).map(|k| k * 1000).collect::<Vec<_>>());
            let c = d.counters();
            assert_eq!((c.states, c.heartbeats, c.ignored()), (20, 7, 0), "{c:?}");
            assert_eq!(c.garbage_bytes, 0);
        }
    }

    #[test]
    fn corrupt_truncated_and_noise_bytes_are_counted_and_skipped() {
        let mut bytes = vec![0x00, 0xFD, 0x13, 0xFE, 0x55];
        let mut corrupt = frame(1, 0, odo(1000));
        corrupt[20] ^= 0x40;
        bytes.extend(corrupt);
        let truncated = frame(1, 1, odo(2000));
        bytes.extend(&truncated[..truncated.len() / 2]);
        bytes.extend(frame(1, 2, odo(3000)));
        let mut d = LinkDecoder::new(FilterConfig::default());
        // The truncated frame does not hold back the valid one after it.
        let got = d.push(&bytes);
        assert_eq!(times(&got), vec![3000]);
        let c = d.counters();
        assert!(c.bad_frames >= 3, "{c:?}");
        assert!(c.garbage_bytes > 0);
        assert_eq!(c.states, 1);
    }

    #[test]
    fn wrong_system_non_finite_out_of_order_and_duplicates_are_ignored() {
        let mut r = igc::testing::uniform();
        let mut nan = odometry(&state(&mut r), 4000);
        nan.y = f32::NAN;
        let mut bytes = frame(1, 0, odo(3000));
        bytes.extend(frame(7, 1, odo(4000)));
        bytes.extend(frame(7, 1, MavMessage::HEARTBEAT(heartbeat(true))));
        bytes.extend(frame(1, 2, MavMessage::ODOMETRY(nan)));
        bytes.extend(frame(1, 3, odo(3000)));
        bytes.extend(frame(1, 4, odo(2000)));
        bytes.extend(frame(1, 5, odo(5000)));
        let mut d = LinkDecoder::new(FilterConfig::default());
        assert_eq!(times(&d.push(&bytes)), vec![3000, 5000]);
        let c = d.counters();
        assert_eq!(c.wrong_system, 2);
        assert_eq!(c.invalid_values, 1);
        assert_eq!(c.out_of_order, 2);
        assert_eq!(c.ignored(), 5);
    }

    #[test]
    fn mavlink1_and_undecodable_payloads_are_counted() {
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(
            &mut v1,
            MavHeader {
                system_id: 1,
                component_id: 51,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(heartbeat(true)),
        )
        .unwrap();
        // A heartbeat whose `type` byte is not a MAV_TYPE, with a correct checksum.
        let mut bad_enum = frame(1, 0, MavMessage::HEARTBEAT(heartbeat(true)));
        bad_enum[10 + 4] = 250;
        frame::write_checksum(&mut bad_enum);
        let mut d = LinkDecoder::new(FilterConfig::default());
        let mut bytes = v1;
        bytes.extend(bad_enum);
        bytes.extend(frame(1, 1, odo(1)));
        assert_eq!(times(&d.push(&bytes)), vec![1]);
        assert_eq!(d.counters().mavlink1, 1);
        assert_eq!(d.counters().unparseable, 1);
    }

    #[test]
    fn the_state_source_not_in_use_is_skipped_and_the_other_is_used() {
        let mut r = igc::testing::uniform();
        let x = state(&mut r);
        let home = Home::default();
        let mut bytes = frame(1, 0, MavMessage::ODOMETRY(odometry(&x, 10)));
        bytes.extend(frame(
            1,
            1,
            MavMessage::HIL_STATE_QUATERNION(hil_state_quaternion(&x, 10, &home)),
        ));
        let mut d = LinkDecoder::new(FilterConfig {
            source: StateSource::HilStateQuaternion,
            ..Default::default()
        });
        let got = d.push(&bytes);
        assert_eq!(times(&got), vec![10]);
        assert_eq!(d.counters().other_source, 1);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_the_buffer_stays_bounded() {
        let mut r = igc::testing::uniform();
        let good = stream(50);
        let mut d = LinkDecoder::new(FilterConfig::default());
        let mut total = 0;
        for round in 0..2000 {
            let n = ((r() + 1.0) * 300.0) as usize;
            let mut chunk: Vec<u8> = (0..n).map(|_| ((r() + 1.0) * 128.0) as u8).collect();
            if round % 3 == 0 {
                // Markers and plausible headers, to reach the deeper branches.
                for i in (0..chunk.len()).step_by(17) {
                    chunk[i] = if i % 2 == 0 { 0xFD } else { 0xFE };
                }
            }
            if round % 5 == 0 {
                let a = ((r() + 1.0) * 0.5 * good.len() as f64) as usize;
                chunk.extend(&good[a.min(good.len())..]);
            }
            total += times(&d.push(&chunk)).len();
            assert!(d.scanner.buffered() <= 600, "{}", d.scanner.buffered());
        }
        assert_eq!(d.counters().states as usize, total);
        assert!(d.counters().bad_frames > 0);
    }

    #[test]
    fn pi_rotations_are_exact_enough() {
        // The two fixed rotations are half turns: applying each twice is the identity.
        let q = q_ned_from_enu() * q_ned_from_enu();
        assert!(q.angle() < 1e-15 || (q.angle() - 2.0 * PI).abs() < 1e-15);
    }
}
