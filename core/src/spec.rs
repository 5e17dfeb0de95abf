//! The scenario file's format (TOML) as plain data: every table and key with its unit and
//! default, and nothing else. This module imports no domain module (curve, obstacle, vehicle,
//! plant): those take these specs, and [`crate::scenario`] turns a [`ScenarioSpec`] into a
//! checked `Scenario` that holds what it built.
//!
//! Units sit in the key names where they are not SI base units (`max_tilt_deg`). Unknown keys are
//! rejected by the types (`deny_unknown_fields`).

use serde::Deserialize;

/// A 3-vector in a scenario file, `[x, y, z]`.
pub type Vec3Spec = [f64; 3];

/// A scenario file as written: every table and key, before any value is checked or any curve
/// or obstacle built ([`crate::scenario::Scenario::from_spec`] does both).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// Free text shown in reports.
    #[serde(default)]
    pub description: String,
    /// Simulated time to run, s.
    pub duration: f64,
    /// `[vehicle]`: the airframe.
    pub vehicle: VehicleSpec,
    /// `[plant]`: the simulated vehicle where it differs from `[vehicle]` (model mismatch), and
    /// its drag. Absent: the plant flies `[vehicle]`, without drag.
    #[serde(default)]
    pub plant: PlantSpec,
    /// `[wind]`: mean wind and Dryden turbulence. Absent: still air.
    #[serde(default)]
    pub wind: Option<WindSpec>,
    /// `[sensors]`: the plant's sensors; present, the loops fly the estimator's estimate.
    #[serde(default)]
    pub sensors: Option<SensorsSpec>,
    /// `[flight]`: the flight as a sequence (`crate::flight`): on the ground, armed, take-off,
    /// the mission, landing. Absent: the paper's air start, following from t = 0.
    #[serde(default)]
    pub flight: Option<FlightSpec>,
    /// `[curve]`: the curve to follow.
    pub curve: CurveSpec,
    /// `[field]`: the vector field's obstacle parameters and limits.
    #[serde(default)]
    pub field: FieldSpec,
    /// `[gains]`: the field's and the controller's gains.
    pub gains: GainsSpec,
    /// `[control]`: input mode, heading and the outer loop's limits.
    #[serde(default)]
    pub control: ControlSpec,
    /// `[rates]`: the loop rates and the log's decimation.
    #[serde(default)]
    pub rates: RatesSpec,
    /// The MAVLink bridge (`igc-hil`) and its link.
    #[serde(default)]
    pub hil: HilSpec,
    /// Where the local frame's origin is on the earth (ground stations' maps, `igc-gcs`).
    #[serde(default)]
    pub home: Home,
    /// The ground station allowed to change the vehicle through `igc-gcs`.
    #[serde(default)]
    pub gcs: GcsSpec,
    /// `[[obstacle]]` tables, in file order.
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<ObstacleSpec>,
    /// `[[disturbance]]` tables: external force and torque over time.
    #[serde(default, rename = "disturbance")]
    pub disturbances: Vec<DisturbanceSpec>,
    /// `[initial]`: the plant's state at t = 0.
    pub initial: InitialSpec,
    /// `[deadlines]`: the real-time loops' deadline budgets.
    #[serde(default)]
    pub deadlines: DeadlineSpec,
    /// `[failsafe]`: watchdog budgets, hold and descent, process supervision.
    #[serde(default)]
    pub failsafe: FailsafeSpec,
    /// Scripted faults, honoured alike by `igc sim` and the process set.
    #[serde(default, rename = "fault")]
    pub faults: Vec<crate::fault::FaultSpec>,
    /// Scripted parameter changes (`[[param]]`), honoured alike by `igc sim` and the process set.
    #[serde(default, rename = "param")]
    pub params: Vec<ParamChangeSpec>,
}

/// `[[param]]`: a scripted change of a live parameter (`crate::tuning`), in force from the first
/// state at or after `at`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParamChangeSpec {
    /// Plant time, s.
    pub at: f64,
    /// The parameter's name (`k_v`, `lambda`, ...: the names ground stations see).
    pub name: String,
    /// The value it takes (in the parameter's own unit).
    pub value: f64,
}

/// Watchdog budgets and what the launcher does when a process dies. Ages are in plant time
/// (the consumer knows it from the state it computes with), except where a name says wall.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeSpec {
    /// Inner loop: a setpoint older than this holds a level attitude at hover thrust, ms.
    pub setpoint_budget_ms: f64,
    /// Inner loop: how long the level hold lasts before the controlled descent, s.
    pub hold_s: f64,
    /// Inner loop: sink rate of the controlled descent, m/s.
    pub descent_speed: f64,
    /// Inner loop: no state for this long (wall) publishes the safe command, ms.
    pub state_budget_ms: f64,
    /// Outer loop: a field older than this hovers at the last position, ms.
    pub field_budget_ms: f64,
    /// Plant (and bridge): a command older than this sets the motors to idle, ms.
    pub command_budget_ms: f64,
    /// Lockstep: how long (wall) a process waits for an input it is owed before it declares
    /// the producer lost and goes on without it, ms.
    pub lockstep_wait_ms: f64,
    /// What the launcher does when a process dies: `stop` the set, or `restart` it (the plant
    /// and the bridge are never restarted: a new simulator would start a new flight).
    pub on_process_exit: ExitPolicy,
    /// Restarts allowed per process before the launcher stops the set.
    pub restart_limit: u32,
    /// Wait before a restart, ms (a back-off, as a supervisor would; tests use it to make an
    /// outage outlast the watchdog budgets in lockstep).
    pub restart_delay_ms: f64,
    /// A process whose heartbeat stops for this long (wall) is hung: the launcher names it and
    /// applies `on_process_exit` to it, ms.
    pub hang_ms: f64,
    /// Lost flight (outer loop): `|D|` beyond this for longer than `geofence_s` is `geofence`, m.
    pub geofence_m: f64,
    /// Lost flight: how long `|D|` must stay beyond `geofence_m`, s.
    pub geofence_s: f64,
    /// Lost flight: below this height (world z, up) is `below-floor`, m.
    pub floor_m: f64,
    /// Lost flight: tilt (body z from world z) beyond this for longer than `limit_s` is
    /// `tilt-limit`, degrees.
    pub tilt_limit_deg: f64,
    /// Lost flight: speed beyond this for longer than `limit_s` is `speed-limit`, m/s.
    pub speed_limit: f64,
    /// Lost flight: how long the tilt or speed limit must be exceeded, s.
    pub limit_s: f64,
    /// What a lost flight does: `land` (descend where it is at `descent_speed`) or `terminate`
    /// (motors off).
    pub on_lost_flight: LostFlightReaction,
}

/// The reaction to a lost flight ([`crate::failsafe::LostFlightDetector`]).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LostFlightReaction {
    /// Descend where it is at `descent_speed` (PX4's Land).
    Land,
    /// Motors off (PX4's flight termination).
    Terminate,
}

/// What the launcher does when a process of the set exits early.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ExitPolicy {
    /// Stop the whole set.
    Stop,
    /// Start the process again (at most `restart_limit` times).
    Restart,
}

impl Default for FailsafeSpec {
    fn default() -> Self {
        Self {
            setpoint_budget_ms: 50.0,
            hold_s: 2.0,
            descent_speed: 0.5,
            state_budget_ms: 20.0,
            field_budget_ms: 50.0,
            command_budget_ms: 20.0,
            lockstep_wait_ms: 250.0,
            on_process_exit: ExitPolicy::Stop,
            restart_limit: 3,
            restart_delay_ms: 0.0,
            hang_ms: 500.0,
            // On by default, as a geofence is in mature autopilots; far beyond what any shipped
            // scenario flies (|D| 15.5 m at most, z down to -10 m, tilt 115 deg for 20 ms,
            // 6.4 m/s), so none of them fires.
            geofence_m: 50.0,
            geofence_s: 1.0,
            floor_m: -50.0,
            tilt_limit_deg: 120.0,
            speed_limit: 20.0,
            limit_s: 0.3,
            on_lost_flight: LostFlightReaction::Land,
        }
    }
}

impl FailsafeSpec {
    /// `setpoint_budget_ms` in s.
    pub fn setpoint_budget(&self) -> f64 {
        self.setpoint_budget_ms * 1e-3
    }
    /// `field_budget_ms` in s.
    pub fn field_budget(&self) -> f64 {
        self.field_budget_ms * 1e-3
    }
    /// `command_budget_ms` in s.
    pub fn command_budget(&self) -> f64 {
        self.command_budget_ms * 1e-3
    }
    /// `state_budget_ms` as a duration.
    pub fn state_budget(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.state_budget_ms * 1e-3)
    }
    /// How long a process may go without a heartbeat before the launcher names it hung.
    pub fn hang(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.hang_ms * 1e-3)
    }
}

/// `[flight]`: where the flight starts and how it takes off and lands (`crate::flight`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct FlightSpec {
    /// `ground`: disarmed at rest on `plant.ground_m`, then armed, take-off, the mission;
    /// `air`: the mission from t = 0 (the paper's start), landing at `land_at` or on command.
    pub start: FlightStart,
    /// A ground start arms and takes off at t = 0 by itself; `false`: it waits disarmed for
    /// the commands (`command`: a `[[param]]` script or a ground station).
    pub auto_takeoff: bool,
    /// Take-off: height climbed above the start before the mission takes over, m.
    pub takeoff_altitude_m: f64,
    /// Take-off: vertical speed of the climb, m/s.
    pub climb_speed: f64,
    /// Take-off: the largest yaw rate while turning to the mission's heading, deg/s.
    pub yaw_rate_deg_s: f64,
    /// Spool-up: how long the armed motors idle before the climb, s.
    pub spool_s: f64,
    /// Plant time the landing begins, s; absent: the mission flies to the end of the run (it
    /// lands on command only).
    pub land_at: Option<f64>,
    /// Landing: sink rate, m/s; absent: `failsafe.descent_speed`.
    pub descent_speed: Option<f64>,
    /// Return to launch: the height above the launch point it climbs to (straight up) before
    /// it flies back, m (PX4's `RTL_RETURN_ALT`); already higher, it keeps its height. Absent:
    /// `takeoff_altitude_m`.
    pub return_altitude_m: Option<f64>,
    /// The live command (`command`, `crate::flight::Command`'s code): 0 none, 1 arm,
    /// 2 take-off (to `takeoff_altitude_m`), 3 land, 4 return to launch, 5 disarm, 6 disarm
    /// even in the air; negative, a take-off to `-command` m above the ground (at least
    /// `crate::flight::MIN_TAKEOFF_HEIGHT_M`). A command acts when the value changes.
    pub command: f64,
}

/// `flight.start`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum FlightStart {
    /// Disarmed on the ground.
    #[default]
    Ground,
    /// In the air, following (the paper's start).
    Air,
}

impl Default for FlightSpec {
    /// PX4's multicopter defaults where it has one: take-off to 2.5 m (`MIS_TAKEOFF_ALT`) at
    /// 1.5 m/s (`MPC_TKO_SPEED`), yaw at 45 deg/s at most (`MPC_YAWRAUTO_MAX`).
    fn default() -> Self {
        FlightSpec {
            start: FlightStart::Ground,
            auto_takeoff: true,
            takeoff_altitude_m: 2.5,
            climb_speed: 1.5,
            yaw_rate_deg_s: 45.0,
            spool_s: 0.5,
            land_at: None,
            descent_speed: None,
            return_altitude_m: None,
            command: 0.0,
        }
    }
}

/// Deadline budgets of the real-time loops (misses are counted against them).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DeadlineSpec {
    /// The inner loop's command is due within this long of its state, us.
    #[serde(default = "default_inner_us")]
    pub inner_us: f64,
    /// The outer loop's setpoint is due within this long of its state, ms.
    #[serde(default = "default_outer_ms")]
    pub outer_ms: f64,
}

fn default_inner_us() -> f64 {
    500.0
}
fn default_outer_ms() -> f64 {
    5.0
}

impl Default for DeadlineSpec {
    fn default() -> Self {
        Self {
            inner_us: default_inner_us(),
            outer_ms: default_outer_ms(),
        }
    }
}

impl DeadlineSpec {
    /// `inner_us` in ns.
    pub fn inner_ns(&self) -> u64 {
        (self.inner_us * 1e3) as u64
    }
    /// `outer_ms` in ns.
    pub fn outer_ns(&self) -> u64 {
        (self.outer_ms * 1e6) as u64
    }
}

/// Who may change the vehicle through `igc-gcs` (docs/src/ground-stations.md, "Who may change the vehicle"): the
/// ground station's ids, and the key when MAVLink 2 signing is on. The defaults admit
/// QGroundControl (255/190) and MAVProxy (255/230); MAVSDK's default ground station is
/// 245/190.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GcsSpec {
    /// The ground station's system id.
    pub system_id: u8,
    /// Its component id; absent: any component of that system.
    pub component_id: Option<u8>,
    /// The signing key file (relative to the scenario file's folder); absent: no signing.
    pub signing_key: Option<std::path::PathBuf>,
    /// Changes (PARAM_SET, commands that act) a sender may make per second, and at once: the
    /// rest are dropped and counted. Each change costs the plant's slot work in its step.
    pub changes_per_s: f64,
    /// The burst of changes a sender may make at once (the bucket of `changes_per_s`).
    pub changes_burst: f64,
    /// Datagrams per second (and at once) `igc-gcs` takes from one address; the rest are
    /// dropped before they are parsed, and counted.
    pub datagrams_per_s: f64,
}

impl Default for GcsSpec {
    fn default() -> Self {
        Self {
            system_id: 255,
            component_id: None,
            signing_key: None,
            changes_per_s: 5.0,
            changes_burst: 20.0,
            datagrams_per_s: 500.0,
        }
    }
}

/// The MAVLink bridge, `igc-hil` (docs/src/hil.md).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HilSpec {
    /// The bridge's MAVLink system id (component 1).
    pub system_id: u8,
    /// The simulator's or vehicle's system id: messages from any other are ignored and counted.
    pub peer_system_id: u8,
    /// Which peer the bridge listens to: `"configured"` (`peer_system_id`, the default) or
    /// `"first_heard"` (the system and component of the first valid frame, as PX4 takes its
    /// simulator's), named in `hil.json` either way.
    pub peer_ids: PeerIds,
    /// `"odometry"` or `"hil_state_quaternion"`: the state message the bridge uses.
    pub state_source: StateSource,
    /// No state from the peer for this long (wall time) is a lost link, ms.
    pub link_timeout_ms: f64,
    /// After a lost link, how long (wall) the bridge keeps publishing the last state flagged
    /// `LINK_LOST` before it exits with an error, ms.
    pub give_up_ms: f64,
    /// How long the bridge tries to connect to the peer, s.
    pub connect_timeout_s: f64,
    /// Home of `HIL_STATE_QUATERNION`'s lat/lon/alt: `[lat deg, lon deg, alt m]` (default: the
    /// scenario's `[home]`).
    pub home: Option<[f64; 3]>,
    /// Torque mode: what `HIL_ACTUATOR_CONTROLS.controls` carry (docs/src/hil.md).
    pub actuator_output: ActuatorOutput,
    /// `px4_normalized`: PX4's `THR_MDL_FAC`, the thrust curve's quadratic share in [0, 1]:
    /// `f / force_max = (1 - fac) u + fac u^2` for the command `u` in [0, 1].
    pub thrust_model_factor: f64,
    /// What the bridge does to the peer's state, as flown: `state_filter` as written, else
    /// `"estimator"` with `[sensors]` (PX4 flies a simulator from its sensors), else `"none"`
    /// (the peer's state message, its ground truth, flown as it comes). Set by
    /// [`HilSpec::resolve`].
    #[serde(skip)]
    pub state_filter: StateFilterKind,
    /// `state_filter` as the file writes it (`None`: not written).
    #[serde(rename = "state_filter")]
    pub state_filter_given: Option<StateFilterKind>,
    /// With `state_filter = "estimator"`: the peer's state message is its ground truth (a
    /// simulator's), logged as the truth beside the estimate the set flies on (`p` the
    /// truth, `est_*` the estimate), as the set's own plant logs its own.
    pub state_is_truth: bool,
    /// `kalman`: white-jerk power spectral density of the constant-acceleration model,
    /// (m/s^3)^2 / Hz, the same on every axis.
    pub filter_jerk_psd: f64,
    /// `kalman`: standard deviation of the position measurement per world axis (ENU: east,
    /// north, up), m. Default: the quantisation of `HIL_STATE_QUATERNION` at `hil.home`, one
    /// step over sqrt(12) (0.75 cm / 1.11 cm / 1 mm steps at PX4's home).
    pub filter_position_std_m: Option<[f64; 3]>,
    /// `kalman`: standard deviation of the velocity measurement, m/s (default 1 cm/s over
    /// sqrt(12), the quantisation of `HIL_STATE_QUATERNION`).
    pub filter_velocity_std_m_s: f64,
    /// `kalman`: also measure the acceleration, from `HIL_STATE_QUATERNION`'s accelerometer
    /// (`xacc..zacc`, specific force, rotated to the world with the attitude, plus gravity).
    /// Only for a peer that fills those fields.
    pub filter_accelerometer: bool,
    /// `kalman` with the accelerometer: standard deviation of the acceleration measurement,
    /// m/s^2 (default 1 mG over sqrt 12, the message's quantisation).
    pub filter_accel_std_m_s2: f64,
}

/// `hil.actuator_output`: the rotor commands of `HIL_ACTUATOR_CONTROLS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ActuatorOutput {
    /// `controls[i] = f_i / force_max`, linear in force, in the scenario's rotor order.
    #[default]
    ForceLinear,
    /// PX4's normalised motor commands in [0, 1], in PX4's motor order of the airframe, through
    /// the inverse of the thrust curve `hil.thrust_model_factor` (PX4's `THR_MDL_FAC`).
    Px4Normalized,
}

/// `hil.peer_ids`: whose messages the bridge takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PeerIds {
    /// System `hil.peer_system_id`, any component.
    #[default]
    Configured,
    /// The system and component of the first valid MAVLink 2 frame (pymavlink's peers speak
    /// as system 255, component 0).
    FirstHeard,
}

/// `hil.state_filter`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StateFilterKind {
    /// The peer's states as they come.
    #[default]
    None,
    /// A constant-acceleration Kalman filter per world axis on position and velocity; attitude
    /// and rates passed through.
    Kalman,
    /// The stack's estimator (`igc::estimator`, as in `igc sim` with `[sensors]`), on the
    /// peer's sensors as PX4's EKF2 flies a simulator: predicted with every `HIL_SENSOR`'s
    /// gyro and accelerometer (each one a state, the rates the gyro's less its bias), corrected
    /// with the peer's state message as a motion-capture pose (`[sensors.mocap]`) and with
    /// `HIL_GPS` (`[sensors.gnss]`). `[sensors]` describes the peer's sensors.
    Estimator,
}

/// sqrt(12): a uniform quantisation error of step `q` has the standard deviation `q / sqrt 12`.
pub const SQRT_12: f64 = 3.464_101_615_137_754_6;

/// Default `hil.filter_jerk_psd`, (m/s^3)^2 / Hz.
pub const DEFAULT_FILTER_JERK_PSD: f64 = 0.01;

impl Default for HilSpec {
    fn default() -> Self {
        Self {
            system_id: 1,
            peer_system_id: 1,
            peer_ids: PeerIds::Configured,
            state_source: StateSource::Odometry,
            link_timeout_ms: 500.0,
            give_up_ms: 2000.0,
            connect_timeout_s: 10.0,
            home: None,
            actuator_output: ActuatorOutput::ForceLinear,
            thrust_model_factor: 0.0,
            state_filter: StateFilterKind::None,
            state_filter_given: None,
            state_is_truth: false,
            filter_jerk_psd: DEFAULT_FILTER_JERK_PSD,
            filter_position_std_m: None,
            filter_velocity_std_m_s: 0.01 / SQRT_12,
            filter_accelerometer: false,
            filter_accel_std_m_s2: 9.80665e-3 / SQRT_12,
        }
    }
}

impl HilSpec {
    /// [`HilSpec::state_filter`] from what the file wrote and whether it has `[sensors]`; a
    /// filter set in code without the file (`state_filter_given` `None`, `state_filter` not
    /// `"none"`) stays.
    pub fn resolve(&mut self, has_sensors: bool) {
        self.state_filter = match self.state_filter_given {
            Some(kind) => kind,
            None if has_sensors && self.state_filter == StateFilterKind::None => {
                StateFilterKind::Estimator
            }
            None => self.state_filter,
        };
    }
}

/// `[vehicle]`: mass, inertia, gravity and the rotor model.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// kg
    pub mass: f64,
    /// Body-frame inertia diagonal `[Jxx, Jyy, Jzz]`, kg m^2.
    pub inertia: Vec3Spec,
    /// Body-frame products of inertia `[Jxy, Jxz, Jyz]`, kg m^2.
    #[serde(default)]
    pub inertia_products: Vec3Spec,
    /// m/s^2
    #[serde(default = "default_g")]
    pub g: f64,
    /// Rotor model (eq. 2). Absent: the plant takes thrust and torques as given (the paper's
    /// Simulink experiment, an ideal actuator).
    #[serde(default)]
    pub rotors: Option<RotorSpec>,
    /// Rate mode only: time constant of the vehicle's own body-rate loop, s.
    #[serde(default = "default_rate_time_constant")]
    pub rate_time_constant: f64,
}

fn default_g() -> f64 {
    9.81
}
fn default_rate_time_constant() -> f64 {
    0.02
}

/// `[vehicle.rotors]`: the rotor geometry (a preset, or one `[[vehicle.rotors.rotor]]` table per
/// rotor in PX4's `CA_ROTORn_*` convention), the per-rotor force limits and the motor lag.
/// Without `preset` and `rotor` tables, `arm_length` and `yaw_moment_per_force` describe the
/// paper's + layout (`quad_plus`), as files written before the presets do.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RotorSpec {
    /// A preset layout (rotor order and spin directions as documented on [`RotorPreset`]).
    #[serde(default)]
    pub preset: Option<RotorPreset>,
    /// Presets: distance from the centre of mass to each rotor axis, m (`l` of eq. 2).
    #[serde(default)]
    pub arm_length: Option<f64>,
    /// Presets: `|KM|`, yaw moment per newton of rotor force, m (`k_r / b` of eq. 2).
    #[serde(default)]
    pub yaw_moment_per_force: Option<f64>,
    /// Explicit rotors, in output order, instead of a preset.
    #[serde(default, rename = "rotor")]
    pub rotors: Vec<RotorGeometrySpec>,
    /// Per-rotor force limits, N.
    #[serde(default)]
    pub force_min: f64,
    /// Per-rotor force limit, N (upper).
    pub force_max: f64,
    /// First-order motor lag, s (0: none).
    #[serde(default)]
    pub time_constant: f64,
}

/// Rotor layouts by name. Rotor numbers are output order (`f1` is the first rotor); CW and CCW
/// are seen from above.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RotorPreset {
    /// PX4's Quadrotor X (`CA_AIRFRAME` multirotor, quad x): 1 front right CCW, 2 rear left
    /// CCW, 3 front left CW, 4 rear right CW.
    QuadX,
    /// The paper's + layout (Fig. 1, eq. 2): 1 front (`+x`) CW, 2 left (`+y`) CCW, 3 rear CW,
    /// 4 right CCW. (PX4's Quadrotor + numbers them 1 right, 2 left, 3 front, 4 rear: write
    /// `rotor` tables for that order.)
    QuadPlus,
    /// PX4's Hexarotor X: 1 right CW, 2 left CCW, 3 front left CW, 4 rear right CCW,
    /// 5 front right CCW, 6 rear left CW (arms 60 degrees apart, none on the nose).
    HexX,
}

/// `[[vehicle.rotors.rotor]]`: one rotor in PX4's convention (body FRD, as the parameters
/// `CA_ROTORn_PX/PY/PZ`, `CA_ROTORn_AX/AY/AZ`, `CA_ROTORn_KM`); converted once to the stack's
/// FLU body when the vehicle is built.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RotorGeometrySpec {
    /// Rotor centre relative to the centre of mass, FRD body, m (`CA_ROTORn_PX/PY/PZ`).
    pub position_frd: Vec3Spec,
    /// Thrust direction, FRD body (`CA_ROTORn_AX/AY/AZ`; normalised); default up, `[0, 0, -1]`.
    #[serde(default = "default_axis_frd")]
    pub axis_frd: Vec3Spec,
    /// Moment coefficient `CA_ROTORn_KM`: reaction moment per newton of thrust, m; positive for
    /// a rotor spinning counter-clockwise seen from above, negative for clockwise.
    pub km: f64,
}

fn default_axis_frd() -> Vec3Spec {
    [0.0, 0.0, -1.0]
}

/// `[curve]`: `r(s, t)` as expressions, its parameter range and direction of travel.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CurveSpec {
    /// Components of `r(s, t)` as expressions in `s` and `t`, m.
    pub x: String,
    /// `y` component of `r(s, t)`, m.
    pub y: String,
    /// `z` component of `r(s, t)`, m.
    pub z: String,
    /// Parameter range `[s_min, s_max]`.
    pub s_min: f64,
    /// Upper end of the parameter range.
    pub s_max: f64,
    /// Closed curves wrap `s` around the range; open ones end at its ends.
    #[serde(default = "default_true")]
    pub closed: bool,
    /// Direction of travel (the sign of `H`).
    #[serde(default)]
    pub direction: Direction,
    /// Samples of the global closest-point search over the range.
    #[serde(default = "default_samples")]
    pub samples: usize,
}

fn default_true() -> bool {
    true
}
fn default_samples() -> usize {
    128
}

/// The direction of travel along the curve: increasing or decreasing `s`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Along increasing `s` (`H` positive).
    #[default]
    Increasing,
    /// Along decreasing `s` (`H` negative).
    Decreasing,
}

/// `[field]`: the obstacle field's distances and gain, the finite-difference steps, the bound on `|F_dot|`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FieldSpec {
    /// Circumnavigation distance, m.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    /// Inner switching threshold `D_in`, m.
    #[serde(default = "default_d_in")]
    pub d_in: f64,
    /// Outer switching threshold `D_in0`, m.
    #[serde(default = "default_d_in0")]
    pub d_in0: f64,
    /// Gain of `G_o` in the obstacle field, 1/m (default: the curve's `k_G`).
    #[serde(default)]
    pub k_g_obstacle: Option<f64>,
    /// Position step of the field's Jacobian by finite differences, m (near an obstacle and
    /// past a focal point of the curve; following the curve it is in closed form).
    #[serde(default = "default_fd_step")]
    pub jacobian_step_p: f64,
    /// Time step of the field's finite difference in t, s (where `jacobian_step_p` is used).
    #[serde(default = "default_fd_step")]
    pub jacobian_step_t: f64,
    /// Bound on `|F_dot|`, m/s^2: the switch is discontinuous, its derivative is not a number.
    #[serde(default = "default_max_field_rate")]
    pub max_field_rate: f64,
}

fn default_lambda() -> f64 {
    0.6
}
fn default_d_in() -> f64 {
    0.8
}
fn default_d_in0() -> f64 {
    1.2
}
fn default_fd_step() -> f64 {
    1e-5
}
fn default_max_field_rate() -> f64 {
    20.0
}

impl Default for FieldSpec {
    fn default() -> Self {
        Self {
            lambda: default_lambda(),
            d_in: default_d_in(),
            d_in0: default_d_in0(),
            k_g_obstacle: None,
            jacobian_step_p: default_fd_step(),
            jacobian_step_t: default_fd_step(),
            max_field_rate: default_max_field_rate(),
        }
    }
}

/// The paper's gains (Section V), same names.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GainsSpec {
    /// Speed along the field, m/s.
    pub v_r: f64,
    /// 1/m
    pub k_g: f64,
    /// 1/s^2
    pub k_p: f64,
    /// 1/s^2
    pub k_vi: f64,
    /// 1/s
    pub k_v: f64,
    /// 1/s (eq. 41)
    pub k_o: f64,
    /// 1/s^2 (torque mode only)
    #[serde(default)]
    pub k_wi: f64,
    /// 1/s (torque mode only)
    #[serde(default)]
    pub k_w: f64,
}

/// What the inner loop commands.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum InputMode {
    /// Steps 1-4: total thrust and torques.
    #[default]
    Torque,
    /// Steps 1-3: total thrust and body-rate command (acro mode).
    Rate,
}

/// `[control.yaw]`: where the desired heading comes from.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, tag = "mode", rename_all = "snake_case")]
pub enum YawSpec {
    /// Constant heading `psi_d`, rad.
    Fixed {
        /// rad
        #[serde(default)]
        psi_d: f64,
    },
    /// `psi_d = atan2(F_y, F_x)`.
    Field,
}

impl Default for YawSpec {
    fn default() -> Self {
        YawSpec::Fixed { psi_d: 0.0 }
    }
}

/// `[control]`: the inner loop's input mode, the heading and the outer loop's limits.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlSpec {
    /// Torque (steps 1-4) or body-rate (steps 1-3) commands.
    #[serde(default)]
    pub mode: InputMode,
    /// The desired heading.
    #[serde(default)]
    pub yaw: YawSpec,
    /// Largest tilt of the thrust axis from vertical the outer loop commands, deg.
    #[serde(default = "default_max_tilt")]
    pub max_tilt_deg: f64,
    /// Below this `|a|`, m/s^2, the thrust direction is undefined: keep the last one.
    #[serde(default = "default_min_accel")]
    pub min_accel: f64,
    /// Largest total thrust the outer loop commands, N (default: unlimited).
    #[serde(default = "default_inf")]
    pub max_thrust: f64,
}

fn default_max_tilt() -> f64 {
    80.0
}
fn default_min_accel() -> f64 {
    0.5
}
fn default_inf() -> f64 {
    f64::INFINITY
}

impl Default for ControlSpec {
    fn default() -> Self {
        Self {
            mode: InputMode::default(),
            yaw: YawSpec::default(),
            max_tilt_deg: default_max_tilt(),
            min_accel: default_min_accel(),
            max_thrust: default_inf(),
        }
    }
}

/// Loop rates, Hz. The plant and the inner loop share a rate; guidance and the outer loop run on
/// every `plant_hz / outer_hz`-th state.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RatesSpec {
    /// Plant (and inner loop) rate, Hz.
    #[serde(default = "default_plant_hz")]
    pub plant_hz: f64,
    /// Outer loop and guidance rate, Hz (divides `plant_hz`).
    #[serde(default = "default_outer_hz")]
    pub outer_hz: f64,
    /// RK4 sub-steps per plant step.
    #[serde(default = "default_substeps")]
    pub plant_substeps: u32,
    /// Log one row every this many plant steps.
    #[serde(default = "default_log_every")]
    pub log_every: u32,
}

fn default_plant_hz() -> f64 {
    1000.0
}
fn default_outer_hz() -> f64 {
    100.0
}
fn default_substeps() -> u32 {
    1
}
fn default_log_every() -> u32 {
    10
}

impl Default for RatesSpec {
    fn default() -> Self {
        Self {
            plant_hz: default_plant_hz(),
            outer_hz: default_outer_hz(),
            plant_substeps: default_substeps(),
            log_every: default_log_every(),
        }
    }
}

impl RatesSpec {
    /// Plant period, s.
    pub fn plant_dt(&self) -> f64 {
        1.0 / self.plant_hz
    }

    /// Plant steps per outer step.
    pub fn outer_divider(&self) -> u64 {
        (self.plant_hz / self.outer_hz).round() as u64
    }
}

/// `[[obstacle]]`: a shape, its pose at t = 0 and its constant motion.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// `shape = { type = "ball", radius = 0.5 }` and so on.
    pub shape: ShapeSpec,
    /// World position of the shape's origin at t = 0, m.
    pub position: Vec3Spec,
    /// Orientation as a rotation vector (axis times angle), rad.
    #[serde(default)]
    pub rotation: Vec3Spec,
    /// Constant world velocity, m/s.
    #[serde(default)]
    pub velocity: Vec3Spec,
    /// Constant world-frame angular velocity about the shape's origin, rad/s.
    #[serde(default)]
    pub angular_velocity: Vec3Spec,
}

/// Obstacle shapes (parry). Axes of capsule and cylinder: the shape's local z.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A sphere about the origin.
    Ball {
        /// m
        radius: f64,
    },
    /// A box centred on the origin.
    Cuboid {
        /// Half side lengths along the local axes, m.
        half_extents: Vec3Spec,
    },
    /// A capsule along the local z axis.
    Capsule {
        /// Half length of the axis segment, m.
        half_height: f64,
        /// m
        radius: f64,
    },
    /// A cylinder along the local z axis.
    Cylinder {
        /// Half height, m.
        half_height: f64,
        /// m
        radius: f64,
    },
    /// The convex hull of points.
    ConvexHull {
        /// Local positions, m.
        points: Vec<Vec3Spec>,
    },
    /// A triangle mesh.
    TriMesh {
        /// Local positions, m.
        vertices: Vec<Vec3Spec>,
        /// Vertex indices of each triangle.
        triangles: Vec<[u32; 3]>,
    },
}

/// `[[disturbance]]`: a world force and torque over a time interval: a step (constant from
/// `t_start` to `t_end`), or with `sine`, a sinusoid whose amplitudes are `force` and `torque`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// Active over `[t_start, t_end)`, s.
    pub t_start: f64,
    /// End of the interval, s (default: never).
    #[serde(default = "default_inf")]
    pub t_end: f64,
    /// Force `A_v`, world frame, N.
    #[serde(default)]
    pub force: Vec3Spec,
    /// Torque `A_omega`, world frame, N m.
    #[serde(default)]
    pub torque: Vec3Spec,
    /// `sine = { frequency_hz, phase }`: `force` and `torque` times
    /// `sin(2 pi frequency_hz (t - t_start) + phase)`. Absent: a step (constant over the window).
    #[serde(default)]
    pub sine: Option<SineSpec>,
}

/// `disturbance.sine`: the shape of a sinusoidal disturbance.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SineSpec {
    /// Hz
    pub frequency_hz: f64,
    /// Phase at `t_start`, rad.
    #[serde(default)]
    pub phase: f64,
}

/// `[plant]`: the simulated vehicle's own values where they differ from the controller's
/// belief, `[vehicle]` (model mismatch). Every key defaults to `[vehicle]`'s (`g` is shared);
/// `drag` is the plant's alone.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// kg (default `vehicle.mass`).
    #[serde(default)]
    pub mass: Option<f64>,
    /// Body-frame inertia diagonal, kg m^2 (default `vehicle.inertia`).
    #[serde(default)]
    pub inertia: Option<Vec3Spec>,
    /// Body-frame products of inertia `[Jxy, Jxz, Jyz]`, kg m^2 (default
    /// `vehicle.inertia_products`).
    #[serde(default)]
    pub inertia_products: Option<Vec3Spec>,
    /// Rate mode: the vehicle's own body-rate loop's time constant, s (default
    /// `vehicle.rate_time_constant`).
    #[serde(default)]
    pub rate_time_constant: Option<f64>,
    /// `[plant.rotors]`: every `[vehicle.rotors]` key, each defaulting to `[vehicle.rotors]`'s.
    #[serde(default)]
    pub rotors: Option<PlantRotorSpec>,
    /// Linear aerodynamic drag per body axis (FLU), N/(m/s), on the air-relative velocity.
    /// Default none: the paper's model (eqs. 3-6) has no drag.
    #[serde(default)]
    pub drag: Vec3Spec,
    /// Height of a flat ground (world z, up), m: the vehicle rests on it (no penetration,
    /// friction so it does not slide, as jMAVSim and RotorPy have it). Default none: the paper's
    /// model flies with no ground.
    #[serde(default)]
    pub ground_m: Option<f64>,
}

/// `[plant.rotors]`: [`RotorSpec`]'s keys, each optional (default: `[vehicle.rotors]`'s). The
/// geometry comes whole from one side: `[[plant.rotors.rotor]]` tables replace the vehicle's
/// geometry, and a preset's keys (`preset`, `arm_length`, `yaw_moment_per_force`) replace the
/// vehicle's rotor tables.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantRotorSpec {
    /// A preset layout.
    #[serde(default)]
    pub preset: Option<RotorPreset>,
    /// Presets: arm length, m.
    #[serde(default)]
    pub arm_length: Option<f64>,
    /// Presets: `|KM|`, m.
    #[serde(default)]
    pub yaw_moment_per_force: Option<f64>,
    /// Explicit rotors, in output order.
    #[serde(default, rename = "rotor")]
    pub rotors: Vec<RotorGeometrySpec>,
    /// Per-rotor force limit, N (lower).
    #[serde(default)]
    pub force_min: Option<f64>,
    /// Per-rotor force limit, N (upper).
    #[serde(default)]
    pub force_max: Option<f64>,
    /// First-order motor lag, s.
    #[serde(default)]
    pub time_constant: Option<f64>,
}

/// `[wind]`: a mean wind plus Dryden turbulence (MIL-F-8785C, low altitude), seeded. The wind
/// acts on the vehicle through `plant.drag`.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// Mean wind, world frame (ENU), m/s.
    #[serde(default)]
    pub mean: Vec3Spec,
    /// Turbulence intensity by the standard's preset (from the wind at 20 ft: light 15 kt,
    /// moderate 30 kt, severe 45 kt); `none` by default.
    #[serde(default)]
    pub turbulence: TurbulenceLevel,
    /// Explicit intensities `[sigma_u, sigma_v, sigma_w]` (longitudinal, lateral, vertical),
    /// m/s, instead of `turbulence`.
    #[serde(default)]
    pub sigma: Option<Vec3Spec>,
    /// Scale lengths `[L_u, L_v, L_w]`, m (default: the standard's, from `altitude`).
    #[serde(default)]
    pub scale_length: Option<Vec3Spec>,
    /// Height above ground of the scale lengths and preset intensities, m (default: the
    /// initial position's `z`, kept within the standard's 10 to 1000 ft).
    #[serde(default)]
    pub altitude: Option<f64>,
    /// Speed at which the frozen turbulence passes the vehicle, m/s (default: the mean wind's
    /// speed, at least 1 m/s).
    #[serde(default)]
    pub speed: Option<f64>,
    /// Seed of the gusts' white noise.
    #[serde(default)]
    pub seed: u64,
}

/// `wind.turbulence`: the standard's intensity presets.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum TurbulenceLevel {
    /// No turbulence (or `sigma` gives it).
    #[default]
    None,
    /// Wind at 20 ft of 15 kt.
    Light,
    /// Wind at 20 ft of 30 kt.
    Moderate,
    /// Wind at 20 ft of 45 kt.
    Severe,
}

/// `[initial]`: the plant's state at t = 0.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct InitialSpec {
    /// m
    pub position: Vec3Spec,
    /// m/s
    #[serde(default)]
    pub velocity: Vec3Spec,
    /// Unit quaternion `[w, x, y, z]`, body to world.
    #[serde(default = "default_identity")]
    pub orientation: [f64; 4],
    /// World-frame angular velocity, rad/s.
    #[serde(default)]
    pub omega_world: Vec3Spec,
}

fn default_identity() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// The origin of the local frame (ENU, z up) on the earth: the scenario's `[home]` table, the
/// home and global origin `igc-gcs` reports, and the default of `hil.home`. Each key defaults to
/// PX4's simulator home (Zurich).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Home {
    /// deg, WGS84 latitude, in (-90, 90)
    pub lat_deg: f64,
    /// deg, WGS84 longitude
    pub lon_deg: f64,
    /// m above mean sea level
    pub alt_m: f64,
}

impl Default for Home {
    /// PX4's default simulator home (Zurich).
    fn default() -> Self {
        Home {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        }
    }
}

/// Which state message the bridge uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StateSource {
    /// `ODOMETRY` (the default).
    #[default]
    Odometry,
    /// `HIL_STATE_QUATERNION`.
    HilStateQuaternion,
}

/// `[sensors]`: the sensors the stack's own plant carries (docs/src/estimator.md). Present, the
/// loops fly the estimator's estimate instead of the truth; absent, they fly the truth as before.
/// Each sensor is a table with a `preset` (a real part's datasheet figures) and per-field
/// overrides; a sensor without a table is not fitted (the IMU always is).
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorsSpec {
    /// Seed of every sensor's noise and biases.
    #[serde(default)]
    pub seed: u64,
    /// `[sensors.imu]`: gyro and accelerometer (default: the ICM-42688-P preset).
    #[serde(default)]
    pub imu: ImuSpec,
    /// `[sensors.gnss]`: GNSS position and velocity.
    #[serde(default)]
    pub gnss: Option<GnssSpec>,
    /// `[sensors.mocap]`: motion capture (position and attitude), the indoor alternative.
    #[serde(default)]
    pub mocap: Option<MocapSpec>,
    /// `[sensors.baro]`: barometric altitude.
    #[serde(default)]
    pub baro: Option<BaroSpec>,
    /// `[sensors.mag]`: magnetometer.
    #[serde(default)]
    pub mag: Option<MagSpec>,
    /// `[sensors.estimator]`: what the estimator believes where it is tuned apart from the
    /// datasheets (PX4's `EKF2_ACC_NOISE`, `EKF2_GYR_NOISE`, `EKF2_EVP_NOISE`). Absent: it believes
    /// them.
    #[serde(default)]
    pub estimator: Option<EstimatorTuningSpec>,
}

/// `[sensors.estimator]`: the filter's own noise figures, which the simulated sensors do not
/// take. A filter flown on a simulator's IMU sampled at its step (RotorPy's 200 Hz,
/// held between samples) must believe more noise than the part's datasheet, as PX4's EKF2 does
/// by default (0.35 m/s^2 and 0.015 rad/s per sample).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct EstimatorTuningSpec {
    /// Accelerometer white noise density believed, m/s^2/sqrt(Hz).
    pub accel_noise_density: Option<f64>,
    /// Gyro white noise density believed, rad/s/sqrt(Hz).
    pub gyro_noise_density: Option<f64>,
    /// Motion-capture position 1-sigma believed per axis, m (PX4's `EKF2_EVP_NOISE`).
    pub mocap_position_sigma: Option<f64>,
}

/// `sensors.imu.preset`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ImuPreset {
    /// TDK InvenSense ICM-42688-P (Pixhawk 6C/6X class).
    #[default]
    #[serde(rename = "icm-42688-p")]
    Icm42688p,
    /// Bosch BMI088 (Pixhawk 4/6X class).
    Bmi088,
    /// No noise, no bias.
    Ideal,
}

/// `[sensors.imu]`: a preset and overrides.
#[derive(Debug, Clone, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct ImuSpec {
    /// The part whose figures are the defaults.
    #[serde(default)]
    pub preset: ImuPreset,
    /// Sample rate, Hz (at most the plant's).
    pub rate_hz: Option<f64>,
    /// Gyro white noise density, rad/s/sqrt(Hz).
    pub gyro_noise_density: Option<f64>,
    /// Gyro turn-on bias, 1-sigma per axis, rad/s.
    pub gyro_bias_sigma: Option<f64>,
    /// Gyro bias random walk, rad/s^2/sqrt(Hz).
    pub gyro_bias_random_walk: Option<f64>,
    /// Accelerometer white noise density, m/s^2/sqrt(Hz).
    pub accel_noise_density: Option<f64>,
    /// Accelerometer turn-on bias, 1-sigma per axis, m/s^2.
    pub accel_bias_sigma: Option<f64>,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accel_bias_random_walk: Option<f64>,
}

/// `sensors.gnss.preset`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum GnssPreset {
    /// u-blox NEO-M9N, standard (metre-level) GNSS.
    #[serde(rename = "neo-m9n")]
    NeoM9n,
    /// u-blox ZED-F9P with RTK corrections (centimetre-level).
    #[serde(rename = "zed-f9p-rtk")]
    ZedF9pRtk,
    /// No noise, no delay, at 10 Hz.
    Ideal,
}

/// `[sensors.gnss]`: a preset and overrides.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GnssSpec {
    /// The part whose figures are the defaults.
    pub preset: GnssPreset,
    /// Fix rate, Hz.
    pub rate_hz: Option<f64>,
    /// Time from the measurement to its arrival, s.
    pub delay_s: Option<f64>,
    /// Horizontal position noise, 1-sigma per axis, m.
    pub horizontal_sigma: Option<f64>,
    /// Vertical position noise, 1-sigma, m.
    pub vertical_sigma: Option<f64>,
    /// Velocity noise, 1-sigma per axis, m/s.
    pub velocity_sigma: Option<f64>,
}

/// `sensors.mocap.preset`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MocapPreset {
    /// A Vicon / OptiTrack class lab system (millimetre-level).
    Vicon,
    /// No noise, no delay, at 100 Hz.
    Ideal,
}

/// `[sensors.mocap]`: a preset and overrides.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MocapSpec {
    /// The system whose figures are the defaults.
    pub preset: MocapPreset,
    /// Frame rate, Hz.
    pub rate_hz: Option<f64>,
    /// Latency, s.
    pub delay_s: Option<f64>,
    /// Position noise, 1-sigma per axis, m.
    pub position_sigma: Option<f64>,
    /// Attitude noise, 1-sigma per axis, rad.
    pub attitude_sigma: Option<f64>,
}

/// `sensors.baro.preset`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum BaroPreset {
    /// TE MS5611 (Pixhawk's barometer).
    Ms5611,
    /// No noise.
    Ideal,
}

/// `[sensors.baro]`: a preset and overrides.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BaroSpec {
    /// The part whose figures are the defaults.
    pub preset: BaroPreset,
    /// Sample rate, Hz.
    pub rate_hz: Option<f64>,
    /// Altitude noise, 1-sigma, m.
    pub sigma: Option<f64>,
}

/// `sensors.mag.preset`.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MagPreset {
    /// iSentek IST8310 (Pixhawk's and most GNSS masts' compass).
    Ist8310,
    /// No noise.
    Ideal,
}

/// `[sensors.mag]`: a preset and overrides.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MagSpec {
    /// The part whose figures are the defaults.
    pub preset: MagPreset,
    /// Sample rate, Hz.
    pub rate_hz: Option<f64>,
    /// Noise, 1-sigma per axis, gauss.
    pub sigma: Option<f64>,
    /// The earth's field in the world frame (ENU), gauss (default: 0.5 G, 60 degrees down,
    /// pointing north).
    pub field_world: Option<Vec3Spec>,
}
