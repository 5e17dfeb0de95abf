//! The messages a ground station reads about the vehicle: its state (attitude, position,
//! targets) in NED/FRD ([`crate::hil`] converts), its health (`SYS_STATUS`), its home and
//! origin, its version; and the ones a `REQUEST_MESSAGE` may ask for ([`SERVED`],
//! [`Endpoint::message`]). `time_boot_ms` is the plant time of the sample ([`time_ms`]).

use super::modes::{heartbeat, Observed};
use super::{Endpoint, Now};
use crate::hil::{cm_per_s, f32s, geodetic, ned_from_enu, q_ned_frd, rates_frd, wxyz_f32, Home};
use igc::estimator::Source;
use igc::failsafe;
use igc::msg::EstimatorMsg;
use igc::plant::PlantState;
use mav::MavMessage;
use mavlink::dialects::common as mav;
use nalgebra::{UnitQuaternion, Vector3};

/// `time_boot_ms` of a plant time `t`, s.
pub fn time_ms(t: f64) -> u32 {
    (t * 1e3).round().clamp(0.0, u32::MAX as f64) as u32
}

/// `time_usec` of a plant time `t`, s.
pub fn time_us(t: f64) -> u64 {
    (t * 1e6).round().max(0.0) as u64
}

/// Messages that `REQUEST_MESSAGE` serves (ids): HEARTBEAT, SYS_STATUS, ATTITUDE,
/// ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, GPS_GLOBAL_ORIGIN,
/// AUTOPILOT_VERSION, HOME_POSITION, EXTENDED_SYS_STATE.
pub const SERVED: [u32; 10] = [0, 1, 30, 31, 32, 33, 49, 148, 242, 245];

/// The four ids of [`SERVED`] that need a state (ATTITUDE, ATTITUDE_QUATERNION,
/// LOCAL_POSITION_NED, GLOBAL_POSITION_INT).
pub(super) const NEEDS_STATE: [u32; 4] = [30, 31, 32, 33];

impl Endpoint {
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
                .map(|x| MavMessage::ATTITUDE_QUATERNION(attitude_quaternion(at(x), x)))?,
            32 => now
                .state
                .map(|x| MavMessage::LOCAL_POSITION_NED(local_position_ned(at(x), x)))?,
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
}

/// `ATTITUDE_QUATERNION` of a state.
pub fn attitude_quaternion(time_boot_ms: u32, x: &PlantState) -> mav::ATTITUDE_QUATERNION_DATA {
    let q = wxyz_f32(&q_ned_frd(&x.o));
    let [rollspeed, pitchspeed, yawspeed] = f32s(&rates_frd(&x.o, &x.omega_world));
    mav::ATTITUDE_QUATERNION_DATA {
        time_boot_ms,
        q1: q[0],
        q2: q[1],
        q3: q[2],
        q4: q[3],
        rollspeed,
        pitchspeed,
        yawspeed,
        ..Default::default()
    }
}

/// `LOCAL_POSITION_NED` of a state.
pub fn local_position_ned(time_boot_ms: u32, state: &PlantState) -> mav::LOCAL_POSITION_NED_DATA {
    let [x, y, z] = f32s(&ned_from_enu(&state.p));
    let [vx, vy, vz] = f32s(&ned_from_enu(&state.v));
    mav::LOCAL_POSITION_NED_DATA {
        time_boot_ms,
        x,
        y,
        z,
        vx,
        vy,
        vz,
    }
}

/// The largest finite test ratio of `sources` in `e` (0 when none has measured yet).
fn ratio_of(e: &EstimatorMsg, sources: &[Source]) -> f32 {
    sources
        .iter()
        .map(|s| e.test_ratio[s.index()])
        .filter(|r| r.is_finite())
        .fold(0.0, f64::max) as f32
}

/// `ESTIMATOR_STATUS` of the estimator's status `e` (`time_usec`: its state's plant time):
/// a solution in every axis unless it diverged, a GNSS glitch while GNSS is rejected, each
/// kind of measurement's largest test ratio (below 1 passes), and the position's 1-sigma.
/// The filter gates each measurement whole (a GNSS fix in 3-D, a pose in 6-D), not per axis as
/// EKF2 does: a fix's or a pose's one ratio stands for its horizontal and vertical position
/// alike (and a pose's includes its attitude).
pub fn estimator_status(time_usec: u64, e: &EstimatorMsg) -> mav::ESTIMATOR_STATUS_DATA {
    use mav::EstimatorStatusFlags as F;
    let mut flags = F::empty();
    if e.diverged == 0 {
        flags = F::ESTIMATOR_ATTITUDE
            | F::ESTIMATOR_VELOCITY_HORIZ
            | F::ESTIMATOR_VELOCITY_VERT
            | F::ESTIMATOR_POS_HORIZ_REL
            | F::ESTIMATOR_POS_HORIZ_ABS
            | F::ESTIMATOR_POS_VERT_ABS
            | F::ESTIMATOR_PRED_POS_HORIZ_REL
            | F::ESTIMATOR_PRED_POS_HORIZ_ABS;
    }
    let gnss = [Source::GnssPosition, Source::GnssVelocity];
    let bit = |s: &Source| 1u8 << s.index();
    if gnss.iter().any(|s| e.rejecting & bit(s) != 0) {
        flags |= F::ESTIMATOR_GPS_GLITCH;
    }
    let [sx, sy, sz] = e.sigma_position;
    let position = [Source::GnssPosition, Source::Mocap, Source::ExternalPose];
    mav::ESTIMATOR_STATUS_DATA {
        time_usec,
        vel_ratio: ratio_of(e, &[Source::GnssVelocity, Source::ExternalVelocity]),
        pos_horiz_ratio: ratio_of(e, &position),
        pos_vert_ratio: ratio_of(e, &[position.as_slice(), &[Source::Baro]].concat()),
        mag_ratio: ratio_of(e, &[Source::Mag]),
        hagl_ratio: 0.0,
        tas_ratio: 0.0,
        pos_horiz_accuracy: sx.hypot(sy) as f32,
        pos_vert_accuracy: sz as f32,
        flags,
    }
}

/// `ODOMETRY` of the estimate `x` and its status `e`, as PX4 sends its estimator's: pose in
/// `LOCAL_NED`, velocity and rates in `BODY_FRD`, the variances on the covariances'
/// diagonals (the rates' unknown: NaN), the resets counted.
pub fn odometry(time_usec: u64, x: &PlantState, e: &EstimatorMsg) -> mav::ODOMETRY_DATA {
    let mut m = crate::hil::odometry(x, time_usec);
    let var = |s: [f64; 3]| Vector3::from(s).component_mul(&Vector3::from(s));
    let sigma_position_ned = ned_from_enu(&Vector3::from(e.sigma_position));
    let position_ned = var(sigma_position_ned.into());
    // Body, per axis: FLU and FRD alike.
    let attitude = var(e.sigma_attitude);
    // The world velocity's variances seen in the body frame (the diagonal of R^T S R).
    let r = x.o.to_rotation_matrix().into_inner();
    let s_world = nalgebra::Matrix3::from_diagonal(&var(e.sigma_velocity));
    let velocity_body = (r.transpose() * s_world * r).diagonal();
    // The diagonal of a 6x6 upper triangle, row by row: 0, 6, 11, 15, 18, 20.
    let diagonal = [0, 6, 11, 15, 18, 20];
    m.pose_covariance = [0.0; 21];
    m.velocity_covariance = [0.0; 21];
    for (i, v) in position_ned.iter().chain(attitude.iter()).enumerate() {
        m.pose_covariance[diagonal[i]] = *v as f32;
    }
    for (i, v) in velocity_body.iter().enumerate() {
        m.velocity_covariance[diagonal[i]] = *v as f32;
    }
    for &i in &diagonal[3..] {
        m.velocity_covariance[i] = f32::NAN;
    }
    // A counter the clients watch for changes: it wraps, as PX4's does.
    m.reset_counter = e.resets as u8;
    m.estimator_type = mav::MavEstimatorType::MAV_ESTIMATOR_TYPE_AUTOPILOT;
    m
}

/// `POSITION_TARGET_LOCAL_NED` with the field's closest point `r*` as the position
/// target and the field `F` as the velocity target (accelerations and yaw ignored).
pub fn position_target_local_ned(
    time_boot_ms: u32,
    r_star: &Vector3<f64>,
    field: &Vector3<f64>,
) -> mav::POSITION_TARGET_LOCAL_NED_DATA {
    use mav::PositionTargetTypemask as M;
    let [x, y, z] = f32s(&ned_from_enu(r_star));
    let [vx, vy, vz] = f32s(&ned_from_enu(field));
    mav::POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        x,
        y,
        z,
        vx,
        vy,
        vz,
        type_mask: M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE,
        coordinate_frame: mav::MavFrame::MAV_FRAME_LOCAL_NED,
        ..Default::default()
    }
}

/// `ATTITUDE_TARGET` with the desired attitude `o_d` (body rates ignored) and the
/// normalised thrust (see [`crate::hil::thrust_scale`]).
pub fn attitude_target(
    time_boot_ms: u32,
    o_d: &UnitQuaternion<f64>,
    thrust_normalised: f64,
) -> mav::ATTITUDE_TARGET_DATA {
    use mav::AttitudeTargetTypemask as M;
    mav::ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q: wxyz_f32(&q_ned_frd(o_d)),
        thrust: thrust_normalised as f32,
        type_mask: M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        ..Default::default()
    }
}

/// `ATTITUDE`: roll, pitch, yaw (rad, FRD body to NED, Z-Y-X) and FRD body rates.
pub fn attitude(time_boot_ms: u32, x: &PlantState) -> mav::ATTITUDE_DATA {
    let (roll, pitch, yaw) = q_ned_frd(&x.o).euler_angles();
    let [rollspeed, pitchspeed, yawspeed] = f32s(&rates_frd(&x.o, &x.omega_world));
    mav::ATTITUDE_DATA {
        time_boot_ms,
        roll: roll as f32,
        pitch: pitch as f32,
        yaw: yaw as f32,
        rollspeed,
        pitchspeed,
        yawspeed,
    }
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
    // The geofence (the lost-flight detector's bound around the curve): healthy until breached.
    let mut health = present | B::MAV_SYS_STATUS_GEOFENCE;
    if c & failsafe::GEOFENCE != 0 {
        health.remove(B::MAV_SYS_STATUS_GEOFENCE);
    }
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
    use igc::flight::Phase;
    use mav::MavLandedState as L;
    // With `[flight]` the phase says it; without, the vehicle flies from its first state.
    let landed_state = match (o.have_state, Phase::from_code(o.phase)) {
        (false, _) => L::MAV_LANDED_STATE_UNDEFINED,
        (true, Some(Phase::Disarmed | Phase::Armed | Phase::Landed)) => {
            L::MAV_LANDED_STATE_ON_GROUND
        }
        (true, Some(Phase::Takeoff)) => L::MAV_LANDED_STATE_TAKEOFF,
        (true, Some(Phase::Land)) => L::MAV_LANDED_STATE_LANDING,
        (true, _) => L::MAV_LANDED_STATE_IN_AIR,
    };
    mav::EXTENDED_SYS_STATE_DATA {
        vtol_state: mav::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
        landed_state,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hil;

    #[test]
    fn sys_status_health_follows_the_failsafe_bits() {
        use mav::MavSysStatusSensor as B;
        let s = sys_status(&Observed::flying(0));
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
        let s = sys_status(&Observed::flying(failsafe::STATE_STALE));
        let h = s.onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS));
        assert!(!h.contains(B::MAV_SYS_STATUS_PREARM_CHECK));
        let h =
            sys_status(&Observed::flying(failsafe::COMMAND_STALE)).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
        let h = sys_status(&Observed::flying(failsafe::FIELD_STALE)).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL));
        assert!(h.contains(B::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL));
        let h = sys_status(&Observed::default()).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_SENSOR_GPS));
        // A lost flight's geofence breach is the geofence unhealthy.
        let h = sys_status(&Observed::flying(failsafe::GEOFENCE)).onboard_control_sensors_health;
        assert!(!h.contains(B::MAV_SYS_STATUS_GEOFENCE));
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
    fn version_bytes_are_px4s_layout() {
        assert_eq!(sw_version("1.14.3"), 0x010E_0300);
        assert_eq!(sw_version("0.1.0"), 0x0001_0000);
    }

    /// The estimator's status and odometry, against hand-worked values: a vehicle yawed 90
    /// degrees (body x along world y, ENU) whose world velocity is sure along world x
    /// (east) and unsure along world y (north): in its body that is sure across (right) and
    /// unsure ahead (forward); NED swaps the position's east and north.
    #[test]
    fn the_estimators_status_and_odometry_say_what_it_knows_in_px4s_frames() {
        let e = EstimatorMsg {
            sigma_position: [0.01, 0.02, 0.03],
            sigma_velocity: [0.1, 0.5, 0.2],
            sigma_attitude: [0.001, 0.002, 0.003],
            test_ratio: [0.5, 0.2, f64::NAN, 0.7, 0.1, f64::NAN, f64::NAN],
            resets: 2,
            ..EstimatorMsg::default()
        };
        let s = estimator_status(5_000_000, &e);
        assert_eq!(s.flags.bits(), 1 | 2 | 4 | 8 | 16 | 32 | 256 | 512);
        assert_eq!(
            (
                s.vel_ratio,
                s.pos_horiz_ratio,
                s.pos_vert_ratio,
                s.mag_ratio
            ),
            (0.2, 0.5, 0.7, 0.1)
        );
        assert!((s.pos_horiz_accuracy - 0.05f64.sqrt() as f32 * 0.1).abs() < 1e-7);
        assert_eq!(s.pos_vert_accuracy, 0.03);
        let glitch = EstimatorMsg {
            rejecting: 1, // GNSS position
            diverged: 1,
            ..e
        };
        assert_eq!(estimator_status(0, &glitch).flags.bits(), 1024);
        let x = PlantState {
            t: 5.0,
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            o: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; igc::rotors::MAX_ROTORS],
        };
        let o = odometry(5_000_000, &x, &e);
        let close = |a: f32, b: f64| (a as f64 - b).abs() < 1e-9;
        let pose: Vec<f32> = [0, 6, 11, 15, 18, 20]
            .map(|i| o.pose_covariance[i])
            .to_vec();
        for (got, want) in pose.iter().zip([4e-4, 1e-4, 9e-4, 1e-6, 4e-6, 9e-6]) {
            assert!(close(*got, want), "{pose:?}");
        }
        let vel = [0, 6, 11, 15].map(|i| o.velocity_covariance[i]);
        assert!(
            close(vel[0], 0.25) && close(vel[1], 0.01) && close(vel[2], 0.04),
            "{vel:?}"
        );
        assert!(vel[3].is_nan(), "the rates' variance is unknown");
        assert_eq!(o.pose_covariance[1], 0.0);
        assert_eq!((o.reset_counter, o.time_usec), (2, 5_000_000));
    }
}
