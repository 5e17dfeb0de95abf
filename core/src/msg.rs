//! The samples the processes exchange over iceoryx2, one `#[repr(C)]` type per topic, with the
//! service names beside them and lossless conversions to the library's types at this boundary
//! (every `f64` is copied, never recomputed, so a lockstep run is bit-identical to `sim`).
//!
//! Each type has an explicit, versioned `type_name`: iceoryx2 refuses to connect ports whose
//! payload names differ, which catches two binaries built from different message layouts.

use crate::control::{InnerOutput, Setpoint};
use crate::field::{FieldSample, Mode};
use crate::param::ParamSet;
use crate::plant::{Actuation, AppliedWrench, PlantState};
use crate::rotors::RotorForces;
use crate::sensors::{BaroSample, GnssSample, ImuSample, MagSample, PoseSample, Readings};
use crate::tuning::{Change, Request};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

/// Service names (under the run's own iceoryx2 prefix, so runs do not see each other).
pub mod service {
    /// The plant's state ([`StateMsg`](super::StateMsg)), every plant step.
    pub const STATE: &str = "igc/state";
    /// The plant's own state ([`StateMsg`](super::StateMsg)) beside `igc/state` when the set
    /// flies on the estimator (`[sensors]` on the set's own plant): what the recorder logs as
    /// the vehicle's, the estimate the loops got in its `est_*` columns.
    pub const TRUTH: &str = "igc/truth";
    /// The estimator's status ([`EstimatorMsg`](super::EstimatorMsg)) on each state of a log
    /// row, when the set flies on it: for the ground station (`ESTIMATOR_STATUS`, `ODOMETRY`).
    pub const ESTIMATOR: &str = "igc/estimator";
    /// What the sensors read ([`SensorMsg`](super::SensorMsg)), every plant step, from the
    /// plant's slot to the estimator's process, when the set flies on its estimator.
    pub const SENSORS: &str = "igc/sensors";
    /// Guidance's field sample ([`FieldMsg`](super::FieldMsg)), every outer tick.
    pub const FIELD: &str = "igc/field";
    /// The outer loop's setpoint ([`SetpointMsg`](super::SetpointMsg)), every outer tick.
    pub const SETPOINT: &str = "igc/setpoint";
    /// The inner loop's command ([`ActuatorMsg`](super::ActuatorMsg)), every plant step.
    pub const ACTUATOR: &str = "igc/actuator";
    /// The parameter set in force, published by the plant's slot before the state it applies
    /// from (`crate::tuning`); kept for late joiners.
    pub const PARAMS: &str = "igc/params";
    /// A ground station's parameter change, to the plant's slot.
    pub const PARAM_REQUEST: &str = "igc/params/request";
    /// Event services that wake the consumers of each topic.
    pub const STATE_EVENT: &str = "igc/state/event";
    /// Raised with the state that guidance and outer compute from (every `divider`-th).
    pub const OUTER_TICK_EVENT: &str = "igc/state/outer-tick";
    /// Raised with each field sample.
    pub const FIELD_EVENT: &str = "igc/field/event";
    /// Raised with each setpoint.
    pub const SETPOINT_EVENT: &str = "igc/setpoint/event";
    /// Raised with each actuator command.
    pub const ACTUATOR_EVENT: &str = "igc/actuator/event";
    /// Raised by the launcher when every port is connected: the clock may start.
    pub const START_EVENT: &str = "igc/start";
    /// Raised by the plant at the end of a lockstep run; everyone stops.
    pub const STOP_EVENT: &str = "igc/stop";
}

/// What every sample carries.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Header {
    /// Plant time the sample is valid for, s.
    pub t: f64,
    /// Sequence number of this sample on its topic (0, 1, 2, ...).
    pub seq: u64,
    /// `CLOCK_MONOTONIC` when it was published, ns.
    pub stamp_ns: u64,
    /// Sequence number of the state it was computed from (a state's own `seq` for states).
    pub source_seq: u64,
    /// Monotonic stamp of that state, ns (sensor-to-actuator latency is `stamp_ns - source_stamp_ns`).
    pub source_stamp_ns: u64,
}

/// `state`: the plant's state, plus what it applied over the step that led to it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct StateMsg {
    /// Time, sequence and source of this sample.
    pub header: Header,
    /// m, world
    pub p: [f64; 3],
    /// m/s, world
    pub v: [f64; 3],
    /// `[w, x, y, z]`, body to world
    pub q: [f64; 4],
    /// rad/s, world
    pub omega_world: [f64; 3],
    /// N, actual (after motor lag), in the rotor model's order
    pub rotor_forces: RotorForces,
    /// Over the previous step: thrust (N), world torque (N m), rotor commands (N).
    pub applied_thrust: f64,
    /// World torque applied over the previous step, N m.
    pub applied_torque_world: [f64; 3],
    /// Rotor force commands over the previous step, N, in the rotor model's order.
    pub applied_rotor_commands: RotorForces,
    /// Failsafe code of the plant or bridge ([`crate::failsafe`]; 0 none).
    pub failsafe: crate::failsafe::Code,
    /// Over the previous step: what the allocator gave up to the rotor limits
    /// ([`crate::rotors::saturation_bits`]; 0 none).
    pub applied_saturation: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 1],
    /// The revision of the live parameters in force from this state (`crate::tuning`; 0 the
    /// scenario's own).
    pub param_rev: u32,
}

/// `estimator`: how sure the estimator is of the state with the same `header.seq`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EstimatorMsg {
    /// Time and sequence of the state it is about.
    pub header: Header,
    /// 1-sigma of the position, m, world.
    pub sigma_position: [f64; 3],
    /// 1-sigma of the velocity, m/s, world.
    pub sigma_velocity: [f64; 3],
    /// 1-sigma of the attitude, rad, body.
    pub sigma_attitude: [f64; 3],
    /// The gyro bias estimated, rad/s, body.
    pub gyro_bias: [f64; 3],
    /// The accelerometer bias estimated, m/s^2, body.
    pub accel_bias: [f64; 3],
    /// Each source's last test ratio (normalised innovation squared over its gate: below 1
    /// passes; NaN before its first measurement), in `crate::estimator::Source::ALL`'s order.
    pub test_ratio: [f64; 7],
    /// Resets of the state to a source, all sources.
    pub resets: u32,
    /// Bit `i`: `Source::ALL[i]` has been rejected for its whole unhealthy limit.
    pub rejecting: u8,
    /// The state or covariance is not finite, or the position is unknown past its limit.
    pub diverged: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 2],
}

/// `sensors`: what the plant's sensors (or a peer's, through the bridge) read on one plant step,
/// for the estimator's process, with the vehicle's own report beside them.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorMsg {
    /// Time and sequence of the plant state they were read on (the state the estimator
    /// publishes for them has the same).
    pub header: Header,
    /// The vehicle's own report besides its motion: the applied wrench, the rotor forces, its
    /// failsafe code and the parameter revision in force. Its `p`, `v`, `q` and `omega_world`
    /// are NaN: the estimator's state puts its estimate there.
    pub vehicle: StateMsg,
    /// IMU sample time, s.
    pub imu_t: f64,
    /// Body rates, rad/s (FLU).
    pub gyro_body: [f64; 3],
    /// Specific force, m/s^2 (FLU).
    pub accel_body: [f64; 3],
    /// When the GNSS fix was measured, s (it arrives later by its delay).
    pub gnss_t: f64,
    /// GNSS position, m, world.
    pub gnss_p: [f64; 3],
    /// GNSS velocity, m/s, world.
    pub gnss_v: [f64; 3],
    /// When the motion-capture frame was measured, s.
    pub mocap_t: f64,
    /// Motion-capture position, m, world.
    pub mocap_p: [f64; 3],
    /// Motion-capture attitude `[w, x, y, z]`, body to world.
    pub mocap_q: [f64; 4],
    /// Barometer sample time, s.
    pub baro_t: f64,
    /// Barometric world `z`, m.
    pub baro_altitude: f64,
    /// Magnetometer sample time, s.
    pub mag_t: f64,
    /// The magnetic field in the body frame (FLU), gauss.
    pub mag_field_body: [f64; 3],
    /// Which readings arrived on this step ([`sensor_bits`]).
    pub present: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    pub _pad: [u8; 7],
}

/// `SensorMsg::present`: one bit per reading.
pub mod sensor_bits {
    /// An IMU sample.
    pub const IMU: u8 = 1;
    /// A GNSS fix.
    pub const GNSS: u8 = 2;
    /// A motion-capture frame.
    pub const MOCAP: u8 = 4;
    /// A barometer reading.
    pub const BARO: u8 = 8;
    /// A magnetometer reading.
    pub const MAG: u8 = 16;
}

/// `field`: what guidance computed.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FieldMsg {
    /// Time, sequence and source of this sample.
    pub header: Header,
    /// m/s
    pub f: [f64; 3],
    /// `dF/dp`, column-major, 1/s
    pub df_dp: [f64; 9],
    /// m/s^2
    pub df_dt: [f64; 3],
    /// `D = p - r*`, m
    pub d: [f64; 3],
    /// `r*`, the closest curve point, m, world
    pub r_star: [f64; 3],
    /// `s*`, the curve parameter of `r*`
    pub s_star: f64,
    /// Distance to the nearest obstacle surface, m (`inf` without obstacles)
    pub obs_dist: f64,
    /// `psi_d = atan2(F_y, F_x)`, rad (held when `F` is vertical)
    pub psi_field: f64,
    /// `eta G` of eq. 23
    pub eta_g: f64,
    /// 0 follow, 1 blend, 2 avoid
    pub mode: u8,
    /// 1 when the curve outruns `v_r` (the field is then `v_r` along `Phi_T`)
    pub curve_too_fast: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 6],
}

/// `setpoint`: steps 1-2 for the inner loop.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SetpointMsg {
    /// Time, sequence and source of this sample.
    pub header: Header,
    /// N
    pub thrust: f64,
    /// `[w, x, y, z]`
    pub o_d: [f64; 4],
    /// rad/s, world
    pub omega_d: [f64; 3],
    /// rad/s^2, world
    pub omega_d_dot: [f64; 3],
    /// m/s^2
    pub a: [f64; 3],
    /// `z_p = D`, position error, m, world
    pub z_p: [f64; 3],
    /// `z_v = v - F`, velocity error, m/s, world
    pub z_v: [f64; 3],
    /// `z_vI`, the velocity integral, m, world
    pub z_vi: [f64; 3],
    /// `V_{p,v}`, the outer Lyapunov function
    pub v_pv: f64,
    /// [`crate::control::flags`] raised by this step
    pub flags: u8,
    /// The flight's phase (`crate::flight::Phase` code; 0 without `[flight]`: always flying).
    pub phase: u8,
    /// Failsafe code of the outer loop ([`crate::failsafe`]; 0 none).
    pub failsafe: crate::failsafe::Code,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 4],
}

/// `actuator`: the inner loop's command.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ActuatorMsg {
    /// Time, sequence and source of this sample.
    pub header: Header,
    /// 0 torque (thrust + `u_tau`), 1 rate (thrust + body rates)
    pub mode: u8,
    /// The flight's phase of the setpoint it follows (`SetpointMsg::phase`): the plant's slot
    /// checks a flight command against it (`crate::tuning`).
    pub phase: u8,
    /// Failsafe code of the inner loop ([`crate::failsafe`]; 0 none).
    pub failsafe: crate::failsafe::Code,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 4],
    /// N
    pub thrust: f64,
    /// `u_tau`, world, N m (torque mode)
    pub torque_world: [f64; 3],
    /// Body-rate command, rad/s (rate mode)
    pub omega_body: [f64; 3],
    /// `z_o`, attitude error (rotation vector), rad, world
    pub z_o: [f64; 3],
    /// `z_w = omega - phi`, angular rate error, rad/s, world (torque mode)
    pub z_w: [f64; 3],
    /// `z_wI`, the angular rate integral, rad, world (torque mode)
    pub z_wi: [f64; 3],
    /// `phi` of eq. 41, rad/s, world
    pub phi: [f64; 3],
    /// `V_{o,w}`, the inner Lyapunov function
    pub v_ow: f64,
}

/// `params`: the whole live parameter set in force from the state at `header.t` of revision
/// `rev` (`crate::tuning`), and the change that made it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ParamsMsg {
    /// Time and sequence of this change (`seq` counts every change, applied or refused).
    pub header: Header,
    /// The revision in force (the states from `header.t` on carry it as `param_rev`).
    pub rev: u32,
    /// The ground station's request this answers (0 for a scripted change).
    pub request_id: u32,
    /// `crate::tuning::Param` index of the parameter changed (or asked for).
    pub param: u8,
    /// `crate::tuning::source`.
    pub source: u8,
    /// `crate::tuning::status`: applied, or refused (the set is unchanged).
    pub status: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 5],
    /// Bit `i`: the scenario has parameter `i`.
    pub present: u32,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad2: [u8; 4],
    /// The parameter's value before the change.
    pub previous: f64,
    /// The value asked for (applied: the value now in force).
    pub requested: f64,
    /// Every parameter's value in force, by index.
    pub values: [f64; crate::param::COUNT],
}

impl Default for ParamsMsg {
    fn default() -> Self {
        ParamsMsg {
            header: Header::default(),
            rev: 0,
            request_id: 0,
            param: 0,
            source: 0,
            status: 0,
            _pad: [0; 5],
            present: 0,
            _pad2: [0; 4],
            previous: 0.0,
            requested: 0.0,
            values: [0.0; crate::param::COUNT],
        }
    }
}

/// `params/request`: a ground station asks the plant's slot to change one parameter.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ParamRequestMsg {
    /// Time and sequence of the request.
    pub header: Header,
    /// Chosen by the sender; the answering [`ParamsMsg`] carries it.
    pub id: u32,
    /// `crate::tuning::Param` index.
    pub param: u8,
    /// Padding (zero) to the `#[repr(C)]` layout.
    #[serde(skip)]
    pub _pad: [u8; 3],
    /// The value asked for (in the parameter's own unit).
    pub value: f64,
}

/// Every sample type: its header.
pub trait Stamped {
    /// The sample's header.
    fn header(&self) -> &Header;
    /// The sample's header, to stamp.
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    )*};
}
stamped!(
    StateMsg,
    SensorMsg,
    EstimatorMsg,
    FieldMsg,
    SetpointMsg,
    ActuatorMsg,
    ParamsMsg,
    ParamRequestMsg
);

impl Stamped for Header {
    fn header(&self) -> &Header {
        self
    }
    fn header_mut(&mut self) -> &mut Header {
        self
    }
}

fn quat_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

fn unit_from_wxyz(q: &[f64; 4]) -> UnitQuaternion<f64> {
    // The sender published a unit quaternion: keep its bits.
    UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]))
}

impl StateMsg {
    /// The state `x` with what the plant applied over the step to it, and the plant's failsafe code.
    pub fn new(
        header: Header,
        x: &PlantState,
        applied: &AppliedWrench,
        failsafe: crate::failsafe::Code,
    ) -> Self {
        StateMsg {
            header,
            p: x.p.into(),
            v: x.v.into(),
            q: quat_wxyz(&x.o),
            omega_world: x.omega_world.into(),
            rotor_forces: x.rotor_forces,
            applied_thrust: applied.thrust,
            applied_torque_world: applied.torque_world.into(),
            applied_rotor_commands: applied.rotor_commands,
            failsafe,
            applied_saturation: applied.saturation,
            _pad: [0; 1],
            param_rev: 0,
        }
    }

    /// The plant state it carries.
    pub fn state(&self) -> PlantState {
        PlantState {
            t: self.header.t,
            p: self.p.into(),
            v: self.v.into(),
            o: unit_from_wxyz(&self.q),
            omega_world: self.omega_world.into(),
            rotor_forces: self.rotor_forces,
        }
    }

    /// What the plant applied over the step that led to this state.
    pub fn applied(&self) -> AppliedWrench {
        AppliedWrench {
            thrust: self.applied_thrust,
            torque_world: self.applied_torque_world.into(),
            rotor_commands: self.applied_rotor_commands,
            saturation: self.applied_saturation,
        }
    }
}

impl SensorMsg {
    /// Readings `r` of the plant state `vehicle` (its header is theirs; its motion is left out).
    pub fn new(vehicle: &StateMsg, r: &Readings) -> SensorMsg {
        use sensor_bits::*;
        let nan3 = [f64::NAN; 3];
        let mut m = SensorMsg {
            header: vehicle.header,
            vehicle: StateMsg {
                p: nan3,
                v: nan3,
                q: [f64::NAN; 4],
                omega_world: nan3,
                ..*vehicle
            },
            ..Default::default()
        };
        if let Some(s) = &r.imu {
            m.present |= IMU;
            (m.imu_t, m.gyro_body, m.accel_body) = (s.t, s.gyro_body.into(), s.accel_body.into());
        }
        if let Some(s) = &r.gnss {
            m.present |= GNSS;
            (m.gnss_t, m.gnss_p, m.gnss_v) = (s.t, s.p.into(), s.v.into());
        }
        if let Some(s) = &r.mocap {
            m.present |= MOCAP;
            (m.mocap_t, m.mocap_p, m.mocap_q) = (s.t, s.p.into(), quat_wxyz(&s.o));
        }
        if let Some(s) = &r.baro {
            m.present |= BARO;
            (m.baro_t, m.baro_altitude) = (s.t, s.altitude);
        }
        if let Some(s) = &r.mag {
            m.present |= MAG;
            (m.mag_t, m.mag_field_body) = (s.t, s.field_body.into());
        }
        m
    }

    /// The readings it carries, as read (every `f64` copied).
    pub fn readings(&self) -> Readings {
        use sensor_bits::*;
        let has = |bit: u8| self.present & bit != 0;
        Readings {
            imu: has(IMU).then(|| ImuSample {
                t: self.imu_t,
                gyro_body: self.gyro_body.into(),
                accel_body: self.accel_body.into(),
            }),
            gnss: has(GNSS).then(|| GnssSample {
                t: self.gnss_t,
                p: self.gnss_p.into(),
                v: self.gnss_v.into(),
            }),
            mocap: has(MOCAP).then(|| PoseSample {
                t: self.mocap_t,
                p: self.mocap_p.into(),
                o: unit_from_wxyz(&self.mocap_q),
            }),
            baro: has(BARO).then_some(BaroSample {
                t: self.baro_t,
                altitude: self.baro_altitude,
            }),
            mag: has(MAG).then(|| MagSample {
                t: self.mag_t,
                field_body: self.mag_field_body.into(),
            }),
        }
    }
}

impl FieldMsg {
    /// The sample `s` as sent.
    pub fn new(header: Header, s: &FieldSample) -> Self {
        let mut df_dp = [0.0; 9];
        df_dp.copy_from_slice(s.df_dp.as_slice());
        FieldMsg {
            header,
            f: s.f.into(),
            df_dp,
            df_dt: s.df_dt.into(),
            d: s.d.into(),
            r_star: s.r_star.into(),
            s_star: s.s_star,
            obs_dist: s.obs_dist,
            psi_field: s.psi_field,
            eta_g: s.eta_g,
            mode: s.mode as u8,
            curve_too_fast: s.curve_too_fast as u8,
            _pad: [0; 6],
        }
    }

    /// `None` when the mode byte is not a mode.
    pub fn sample(&self) -> Option<FieldSample> {
        Some(FieldSample {
            t: self.header.t,
            f: self.f.into(),
            df_dp: Matrix3::from_column_slice(&self.df_dp),
            df_dt: self.df_dt.into(),
            d: self.d.into(),
            r_star: self.r_star.into(),
            s_star: self.s_star,
            mode: Mode::from_u8(self.mode)?,
            obs_dist: self.obs_dist,
            psi_field: self.psi_field,
            eta_g: self.eta_g,
            curve_too_fast: self.curve_too_fast != 0,
        })
    }
}

impl SetpointMsg {
    /// The setpoint `s` as sent, with the outer loop's failsafe code.
    pub fn new(header: Header, s: &Setpoint, failsafe: crate::failsafe::Code) -> Self {
        SetpointMsg {
            header,
            thrust: s.thrust,
            o_d: quat_wxyz(&s.o_d),
            omega_d: s.omega_d.into(),
            omega_d_dot: s.omega_d_dot.into(),
            a: s.a.into(),
            z_p: s.z_p.into(),
            z_v: s.z_v.into(),
            z_vi: s.z_vi.into(),
            v_pv: s.v_pv,
            flags: s.flags,
            phase: crate::flight::NO_SEQUENCE,
            failsafe,
            _pad: [0; 4],
        }
    }

    /// The setpoint it carries.
    pub fn setpoint(&self) -> Setpoint {
        Setpoint {
            t: self.header.t,
            thrust: self.thrust,
            o_d: unit_from_wxyz(&self.o_d),
            omega_d: self.omega_d.into(),
            omega_d_dot: self.omega_d_dot.into(),
            a: self.a.into(),
            z_p: self.z_p.into(),
            z_v: self.z_v.into(),
            z_vi: self.z_vi.into(),
            v_pv: self.v_pv,
            flags: self.flags,
        }
    }
}

impl ActuatorMsg {
    /// The command `out` as sent, with the inner loop's failsafe code.
    pub fn new(header: Header, out: &InnerOutput, failsafe: crate::failsafe::Code) -> Self {
        let (mode, thrust, omega_body) = match out.actuation {
            Actuation::Torque { thrust, .. } => (0, thrust, Vector3::zeros()),
            Actuation::Rate { thrust, omega_body } => (1, thrust, omega_body),
        };
        ActuatorMsg {
            header,
            mode,
            phase: crate::flight::NO_SEQUENCE,
            failsafe,
            _pad: [0; 4],
            thrust,
            torque_world: out.torque_world.into(),
            omega_body: omega_body.into(),
            z_o: out.z_o.into(),
            z_w: out.z_w.into(),
            z_wi: out.z_wi.into(),
            phi: out.phi.into(),
            v_ow: out.v_ow,
        }
    }

    /// `None` when the mode byte is not a mode.
    pub fn output(&self) -> Option<InnerOutput> {
        let actuation = match self.mode {
            0 => Actuation::Torque {
                thrust: self.thrust,
                torque_world: self.torque_world.into(),
            },
            1 => Actuation::Rate {
                thrust: self.thrust,
                omega_body: self.omega_body.into(),
            },
            _ => return None,
        };
        Some(InnerOutput {
            actuation,
            torque_world: self.torque_world.into(),
            z_o: self.z_o.into(),
            z_w: self.z_w.into(),
            z_wi: self.z_wi.into(),
            phi: self.phi.into(),
            v_ow: self.v_ow,
        })
    }
}

impl From<&Change> for ParamsMsg {
    /// The change as the plant's slot publishes it (`header.seq` its number; the slot stamps
    /// the rest of the header).
    fn from(c: &Change) -> Self {
        ParamsMsg {
            header: Header {
                t: c.t,
                seq: c.seq,
                ..Header::default()
            },
            rev: c.rev,
            request_id: c.request_id,
            param: c.param,
            source: c.source,
            status: c.status,
            _pad: [0; 5],
            present: c.set.present,
            _pad2: [0; 4],
            previous: c.previous,
            requested: c.requested,
            values: c.set.values,
        }
    }
}

impl ParamsMsg {
    /// The change it carries.
    pub fn change(&self) -> Change {
        Change {
            t: self.header.t,
            seq: self.header.seq,
            rev: self.rev,
            request_id: self.request_id,
            param: self.param,
            source: self.source,
            status: self.status,
            previous: self.previous,
            requested: self.requested,
            set: ParamSet {
                values: self.values,
                present: self.present,
            },
        }
    }
}

impl ParamRequestMsg {
    /// The request `r` as sent.
    pub fn new(header: Header, r: &Request) -> Self {
        ParamRequestMsg {
            header,
            id: r.id,
            param: r.param,
            _pad: [0; 3],
            value: r.value,
        }
    }

    /// The request it carries.
    pub fn request(&self) -> Request {
        Request {
            id: self.id,
            param: self.param,
            value: self.value,
        }
    }
}

/// Input checks: a sample with a non-finite or absurd value (see [`crate::failsafe::ABSURD`]), or a
/// quaternion that is not unit, is rejected by its consumer and treated as missing.
pub mod check {
    use super::*;
    use crate::failsafe::{self, all_finite_within, ABSURD};

    fn unit(q: &[f64; 4]) -> bool {
        all_finite_within(q, 2.0)
            && (q.iter().map(|c| c * c).sum::<f64>().sqrt() - 1.0).abs() < 1e-6
    }

    /// A state with finite, sane values and a unit quaternion.
    pub fn state(m: &StateMsg) -> bool {
        m.header.t.is_finite()
            && all_finite_within(&m.p, ABSURD)
            && all_finite_within(&m.v, ABSURD)
            && all_finite_within(&m.omega_world, ABSURD)
            && unit(&m.q)
    }

    /// A field sample with finite, sane values and a known mode.
    pub fn field(m: &FieldMsg) -> bool {
        m.header.t.is_finite()
            && Mode::from_u8(m.mode).is_some()
            && [
                &m.f[..],
                &m.df_dp,
                &m.df_dt,
                &m.d,
                &m.r_star,
                &[m.psi_field],
            ]
            .iter()
            .all(|v| all_finite_within(v, ABSURD))
    }

    /// A setpoint with finite, sane values and a unit attitude.
    pub fn setpoint(m: &SetpointMsg) -> bool {
        m.header.t.is_finite()
            && all_finite_within(&[m.thrust], ABSURD)
            && all_finite_within(&m.omega_d, ABSURD)
            && all_finite_within(&m.omega_d_dot, ABSURD)
            && unit(&m.o_d)
    }

    /// A command with finite, sane values and a known mode.
    pub fn actuator(m: &ActuatorMsg) -> bool {
        m.header.t.is_finite()
            && m.output()
                .is_some_and(|o| failsafe::actuation_is_valid(&o.actuation))
    }
}

/// Samples a scripted `corrupt` fault can spoil ([`crate::fault`]): the fields a consumer acts
/// on.
pub trait Corruptible {
    /// The sample's sequence number on its topic.
    fn seq(&self) -> u64;
    /// Spoils the fields a consumer acts on with `value` (NaN, an absurd number).
    fn corrupt(&mut self, value: f64);
}

impl Corruptible for StateMsg {
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn corrupt(&mut self, value: f64) {
        self.p[0] = value;
        self.omega_world[2] = value;
    }
}

impl Corruptible for FieldMsg {
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn corrupt(&mut self, value: f64) {
        self.f[0] = value;
        self.df_dp[4] = value;
    }
}

impl Corruptible for SetpointMsg {
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn corrupt(&mut self, value: f64) {
        self.thrust = value;
        self.omega_d[1] = value;
    }
}

impl Corruptible for ActuatorMsg {
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn corrupt(&mut self, value: f64) {
        self.thrust = value;
        self.torque_world[0] = value;
        self.omega_body[0] = value;
    }
}

/// A sample that crosses a process boundary as it is in memory (`#[repr(C)]`, `Copy`, no
/// pointers). The name is versioned: ports whose types differ must not connect, so a change of
/// layout bumps it.
pub trait Wire: Copy + Stamped + std::fmt::Debug + 'static {
    /// The payload's versioned name (iceoryx2 connects only equal names).
    const TYPE_NAME: &'static str;
}

impl Wire for Header {
    const TYPE_NAME: &'static str = "igc::Header.v1";
}
impl Wire for StateMsg {
    const TYPE_NAME: &'static str = "igc::StateMsg.v4";
}
impl Wire for SensorMsg {
    const TYPE_NAME: &'static str = "igc::SensorMsg.v1";
}
impl Wire for EstimatorMsg {
    const TYPE_NAME: &'static str = "igc::EstimatorMsg.v1";
}
impl Wire for ParamsMsg {
    const TYPE_NAME: &'static str = "igc::ParamsMsg.v2";
}
impl Wire for ParamRequestMsg {
    const TYPE_NAME: &'static str = "igc::ParamRequestMsg.v1";
}
impl Wire for FieldMsg {
    const TYPE_NAME: &'static str = "igc::FieldMsg.v1";
}
impl Wire for SetpointMsg {
    const TYPE_NAME: &'static str = "igc::SetpointMsg.v4";
}
impl Wire for ActuatorMsg {
    const TYPE_NAME: &'static str = "igc::ActuatorMsg.v4";
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every reading of a sensed step, and none, crosses bit for bit; the vehicle's motion never
    /// does (the estimator supplies it).
    #[test]
    fn sensor_samples_carry_every_reading_as_read_and_no_motion() {
        use sensor_bits::*;
        for (name, every) in [
            ("paper-simulink-quad-x-rtk", IMU | GNSS | BARO | MAG),
            ("paper-simulink-quad-x-mocap", IMU | MOCAP),
        ] {
            let sc = crate::testing::shipped(name);
            let mut plant = crate::node::PlantNode::from_scenario(&sc);
            let mut sensors = crate::node::SensorNode::from_scenario(&sc).unwrap();
            let (mut seen, mut steps) = (0u8, 0);
            while seen != every && steps < 2000 {
                let truth = plant.state();
                let r = sensors.read(&truth, &plant.model().acceleration());
                let m = SensorMsg::new(&truth, &r);
                assert_eq!(m.readings(), r, "{name}, step {steps}");
                assert_eq!(m.header, truth.header);
                assert!(m.vehicle.p.iter().chain(&m.vehicle.q).all(|x| x.is_nan()));
                assert_eq!(
                    (m.vehicle.applied_thrust, m.vehicle.param_rev),
                    (truth.applied_thrust, truth.param_rev)
                );
                seen |= m.present;
                plant.step();
                steps += 1;
            }
            assert_eq!(seen, every, "{name}: {seen:#b} in {steps} steps");
        }
        let sc = crate::testing::shipped("paper-simulink");
        let mut plant = crate::node::PlantNode::from_scenario(&sc);
        let none = SensorMsg::new(&plant.state(), &Readings::default());
        assert_eq!((none.present, none.readings()), (0, Readings::default()));
    }

    #[test]
    fn checks_reject_every_corruption_and_accept_clean_samples() {
        let mut state = StateMsg {
            q: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        let mut sp = SetpointMsg {
            o_d: [1.0, 0.0, 0.0, 0.0],
            thrust: 7.0,
            ..Default::default()
        };
        let mut field = FieldMsg::default();
        let mut act = ActuatorMsg {
            thrust: 7.0,
            ..Default::default()
        };
        assert!(check::state(&state) && check::setpoint(&sp));
        assert!(check::field(&field) && check::actuator(&act));
        for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300] {
            let (mut s2, mut sp2, mut f2, mut a2) = (state, sp, field, act);
            s2.corrupt(v);
            sp2.corrupt(v);
            f2.corrupt(v);
            a2.corrupt(v);
            assert!(!check::state(&s2), "{v}");
            assert!(!check::setpoint(&sp2), "{v}");
            assert!(!check::field(&f2), "{v}");
            assert!(!check::actuator(&a2), "{v}");
        }
        state.q = [0.9, 0.0, 0.0, 0.0];
        assert!(!check::state(&state), "a quaternion that is not unit");
        sp.o_d = [f64::NAN; 4];
        assert!(!check::setpoint(&sp));
        field.mode = 7;
        assert!(!check::field(&field), "an unknown mode");
        act.mode = 9;
        assert!(!check::actuator(&act), "an unknown mode");
    }

    #[test]
    fn a_change_and_a_request_cross_the_wire_unchanged() {
        use crate::param::Param;
        use crate::tuning::Tuning;
        let mut tuning = Tuning::from_scenario(&crate::testing::shipped("paper-simulink"));
        tuning.request(Request {
            id: 7,
            param: Param::KV as u8,
            value: 2.5,
        });
        tuning.request(Request {
            id: 8,
            param: Param::VR as u8,
            value: -1.0,
        });
        let sent = ParamRequestMsg::new(
            Header::default(),
            &Request {
                id: 9,
                param: 200,
                value: 1.0,
            },
        );
        assert_eq!(
            sent.request(),
            Request {
                id: 9,
                param: 200,
                value: 1.0
            }
        );
        tuning.request(sent.request());
        let mut changes = vec![tuning.restart(0.0)];
        for k in 0..3 {
            changes.extend(tuning.due(k as f64 * 1e-3));
        }
        assert_eq!(changes.len(), 4, "the restart and one change per state");
        for (i, c) in changes.iter().enumerate() {
            let m = ParamsMsg::from(c);
            // NaN fields (a restart's `previous`) compare by bits.
            assert_eq!(format!("{:?}", m.change()), format!("{c:?}"));
            assert_eq!((m.header.t, m.header.seq), (c.t, i as u64));
            assert_eq!((m.values, m.present), (c.set.values, c.set.present));
            // params.csv numbers the rows by the change's own count.
            assert!(crate::log::params_csv_line(&m).ends_with(&format!(",{i}\n")));
        }
        assert_eq!(changes[1].set.get(Param::KV), Some(2.5));
        assert_eq!(changes[2].status, crate::param::status::REFUSED);
        assert_eq!(changes[3].param, 200);
    }
}
