//! Scenario files (TOML): vehicle, curve, obstacles, gains, rates, disturbances, initial state.
//!
//! Units sit in the key names where they are not SI base units (`max_tilt_deg`). Unknown keys are
//! rejected; impossible values are rejected by [`Scenario::validate`] with the key path, and
//! [`Scenario::from_file`] turns both into an error naming the file, line and key.

use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// A 3-vector in a scenario file, `[x, y, z]`.
pub type Vec3Spec = [f64; 3];

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Free text shown in reports.
    #[serde(default)]
    pub description: String,
    /// Simulated time to run, s.
    pub duration: f64,
    pub vehicle: VehicleSpec,
    pub curve: CurveSpec,
    #[serde(default)]
    pub field: FieldSpec,
    pub gains: GainsSpec,
    #[serde(default)]
    pub control: ControlSpec,
    #[serde(default)]
    pub rates: RatesSpec,
    /// The MAVLink bridge (`igc-hil`) and its link.
    #[serde(default)]
    pub hil: HilSpec,
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<ObstacleSpec>,
    #[serde(default, rename = "disturbance")]
    pub disturbances: Vec<DisturbanceSpec>,
    pub initial: InitialSpec,
    #[serde(default)]
    pub deadlines: DeadlineSpec,
    #[serde(default)]
    pub failsafe: FailsafeSpec,
    /// Scripted faults, honoured alike by `igc sim` and the process set.
    #[serde(default, rename = "fault")]
    pub faults: Vec<crate::fault::FaultSpec>,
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
}

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ExitPolicy {
    Stop,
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
        }
    }
}

impl FailsafeSpec {
    pub fn setpoint_budget(&self) -> f64 {
        self.setpoint_budget_ms * 1e-3
    }
    pub fn field_budget(&self) -> f64 {
        self.field_budget_ms * 1e-3
    }
    pub fn command_budget(&self) -> f64 {
        self.command_budget_ms * 1e-3
    }
    pub fn state_budget(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.state_budget_ms * 1e-3)
    }
    /// How long a process `stage` links down the chain waits (outer 1, inner 2, plant and
    /// bridge 3): a producer further up is declared lost first, so its consumer's failsafe
    /// output reaches the next process before that one's own wait ends, and only the process
    /// that is really gone is declared lost.
    pub fn hang(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.hang_ms * 1e-3)
    }
    pub fn lockstep_wait(&self, stage: u32) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.lockstep_wait_ms * 1e-3 * stage as f64)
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
    pub fn inner_ns(&self) -> u64 {
        (self.inner_us * 1e3) as u64
    }
    pub fn outer_ns(&self) -> u64 {
        (self.outer_ms * 1e6) as u64
    }
}

/// The MAVLink bridge, `igc-hil` (README, "Hardware in the loop (MAVLink)").
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct HilSpec {
    /// The bridge's MAVLink system id (component 1).
    pub system_id: u8,
    /// The simulator's or vehicle's system id: messages from any other are ignored and counted.
    pub peer_system_id: u8,
    /// `"odometry"` or `"hil_state_quaternion"`: the state message the bridge uses.
    pub state_source: StateSource,
    /// No state from the peer for this long (wall time) is a lost link, ms.
    pub link_timeout_ms: f64,
    /// After a lost link, how long (wall) the bridge keeps publishing the last state flagged
    /// `LINK_LOST` before it exits with an error, ms.
    pub give_up_ms: f64,
    /// How long the bridge tries to connect to the peer, s.
    pub connect_timeout_s: f64,
    /// Home of `HIL_STATE_QUATERNION`'s lat/lon/alt: `[lat deg, lon deg, alt m]`.
    pub home: [f64; 3],
}

impl Default for HilSpec {
    fn default() -> Self {
        let h = Home::default();
        Self {
            system_id: 1,
            peer_system_id: 1,
            state_source: StateSource::Odometry,
            link_timeout_ms: 500.0,
            give_up_ms: 2000.0,
            connect_timeout_s: 10.0,
            home: [h.lat_deg, h.lon_deg, h.alt_m],
        }
    }
}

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

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RotorSpec {
    /// `l` of eq. 2: rotor axis to centre of mass, m.
    pub arm_length: f64,
    /// `k_r / b` of eq. 2: yaw torque per newton of rotor force, m.
    pub yaw_moment_per_force: f64,
    /// Per-rotor force limits, N.
    #[serde(default)]
    pub force_min: f64,
    pub force_max: f64,
    /// First-order motor lag, s (0: none).
    #[serde(default)]
    pub time_constant: f64,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CurveSpec {
    /// Components of `r(s, t)` as expressions in `s` and `t`, m.
    pub x: String,
    pub y: String,
    pub z: String,
    /// Parameter range `[s_min, s_max]`.
    pub s_min: f64,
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

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    #[default]
    Increasing,
    Decreasing,
}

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
    /// Finite-difference steps of the field's Jacobian, m and s.
    #[serde(default = "default_fd_step")]
    pub jacobian_step_p: f64,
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

#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum InputMode {
    /// Steps 1-4: total thrust and torques.
    #[default]
    Torque,
    /// Steps 1-3: total thrust and body-rate command (acro mode).
    Rate,
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, tag = "mode", rename_all = "snake_case")]
pub enum YawSpec {
    /// Constant heading `psi_d`, rad.
    Fixed {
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

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ControlSpec {
    #[serde(default)]
    pub mode: InputMode,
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
    #[serde(default = "default_plant_hz")]
    pub plant_hz: f64,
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
    /// Plant steps per outer step.
    pub fn outer_divider(&self) -> u64 {
        (self.plant_hz / self.outer_hz).round() as u64
    }
}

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
}

/// Obstacle shapes (parry). Axes of capsule and cylinder: the shape's local z.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    Ball {
        radius: f64,
    },
    Cuboid {
        half_extents: Vec3Spec,
    },
    Capsule {
        half_height: f64,
        radius: f64,
    },
    Cylinder {
        half_height: f64,
        radius: f64,
    },
    ConvexHull {
        points: Vec<Vec3Spec>,
    },
    TriMesh {
        vertices: Vec<Vec3Spec>,
        triangles: Vec<[u32; 3]>,
    },
}

#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// Active over `[t_start, t_end)`, s.
    pub t_start: f64,
    #[serde(default = "default_inf")]
    pub t_end: f64,
    /// Force `A_v`, world frame, N.
    #[serde(default)]
    pub force: Vec3Spec,
    /// Torque `A_omega`, world frame, N m.
    #[serde(default)]
    pub torque: Vec3Spec,
}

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

/// Most samples of the global closest-point search: every guidance step may sample them all, so
/// beyond this a step takes milliseconds (and an absurd count, found by fuzzing, hung the
/// curve's construction).
pub const MAX_CURVE_SAMPLES: usize = 100_000;
/// Most RK4 sub-steps per plant step (each plant step runs them all, 1000 times a second).
pub const MAX_PLANT_SUBSTEPS: u32 = 1000;

/// Largest wall-clock budget or delay in `[failsafe]`, ms (one hour).
pub const MAX_WALL_BUDGET_MS: f64 = 3.6e6;

/// What is wrong with a scenario, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    pub file: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// Dotted key path, e.g. `vehicle.mass` or `obstacle[2].radius`.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

/// A value that breaks a rule, before the file and line are attached.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub key: String,
    pub message: String,
}

impl Invalid {
    fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message: format!("cannot read: {e}"),
        })?;
        Self::from_str_at(&text, path)
    }

    /// Parses and validates scenario text; `path` is only used in errors.
    pub fn from_str_at(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of(text, s.start));
            ScenarioError {
                file: path.to_path_buf(),
                line,
                key: line.and_then(|l| key_on_line(text, l)),
                message: e.message().trim().to_string(),
            }
        })?;
        scenario.validate().map_err(|inv| ScenarioError {
            file: path.to_path_buf(),
            line: locate_key(text, &inv.key),
            key: Some(inv.key.clone()),
            message: inv.message,
        })?;
        Ok(scenario)
    }

    /// Checks the values the types cannot: signs, orderings, definiteness, expressions.
    pub fn validate(&self) -> Result<(), Invalid> {
        let positive = |key: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Invalid::new(
                    key,
                    format!("must be positive and finite, got {v}"),
                ))
            }
        };
        let non_negative = |key: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Invalid::new(
                    key,
                    format!("must be non-negative and finite, got {v}"),
                ))
            }
        };
        let finite3 = |key: &str, v: &Vec3Spec| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(Invalid::new(key, format!("must be finite, got {v:?}")))
            }
        };
        positive("duration", self.duration)?;
        let veh = &self.vehicle;
        positive("vehicle.mass", veh.mass)?;
        positive("vehicle.g", veh.g)?;
        positive("vehicle.rate_time_constant", veh.rate_time_constant)?;
        finite3("vehicle.inertia", &veh.inertia)?;
        finite3("vehicle.inertia_products", &veh.inertia_products)?;
        if crate::vehicle::inertia_matrix(veh.inertia, veh.inertia_products)
            .cholesky()
            .is_none()
        {
            return Err(Invalid::new(
                "vehicle.inertia",
                "inertia is not positive definite",
            ));
        }
        if let Some(r) = &veh.rotors {
            positive("vehicle.rotors.arm_length", r.arm_length)?;
            positive(
                "vehicle.rotors.yaw_moment_per_force",
                r.yaw_moment_per_force,
            )?;
            non_negative("vehicle.rotors.time_constant", r.time_constant)?;
            if r.force_min.is_nan() || r.force_max.is_nan() || r.force_min >= r.force_max {
                return Err(Invalid::new(
                    "vehicle.rotors.force_max",
                    format!(
                        "force_min < force_max violated: {} >= {}",
                        r.force_min, r.force_max
                    ),
                ));
            }
        }
        let c = &self.curve;
        if !(c.s_min.is_finite() && c.s_max.is_finite() && c.s_min < c.s_max) {
            return Err(Invalid::new(
                "curve.s_max",
                format!("s_min < s_max violated: {} >= {}", c.s_min, c.s_max),
            ));
        }
        if !(8..=MAX_CURVE_SAMPLES).contains(&c.samples) {
            return Err(Invalid::new(
                "curve.samples",
                format!("must be in 8..={MAX_CURVE_SAMPLES}, got {}", c.samples),
            ));
        }
        for (key, text) in [("curve.x", &c.x), ("curve.y", &c.y), ("curve.z", &c.z)] {
            crate::curve::check_expression(text).map_err(|m| Invalid::new(key, m))?;
        }
        // Expressions that parse can still fail to make a curve (a value or derivative that is
        // not finite on the range, a point, a closed curve that does not close): build it here
        // so that the error names the file and line, not only the expression.
        crate::curve::Curve::from_spec(c).map_err(|m| {
            let key = ["x", "y", "z"]
                .into_iter()
                .find(|n| m.starts_with(&format!("curve {n} ")))
                .map_or("curve".to_string(), |n| format!("curve.{n}"));
            Invalid::new(key, m)
        })?;
        let f = &self.field;
        positive("field.lambda", f.lambda)?;
        if !(f.lambda < f.d_in && f.d_in < f.d_in0 && f.d_in0.is_finite()) {
            return Err(Invalid::new(
                "field.d_in",
                format!(
                    "lambda < d_in < d_in0 violated: {} < {} < {}",
                    f.lambda, f.d_in, f.d_in0
                ),
            ));
        }
        if let Some(k) = f.k_g_obstacle {
            positive("field.k_g_obstacle", k)?;
        }
        positive("field.jacobian_step_p", f.jacobian_step_p)?;
        positive("field.jacobian_step_t", f.jacobian_step_t)?;
        positive("field.max_field_rate", f.max_field_rate)?;
        let g = &self.gains;
        positive("gains.v_r", g.v_r)?;
        positive("gains.k_g", g.k_g)?;
        non_negative("gains.k_p", g.k_p)?;
        non_negative("gains.k_vi", g.k_vi)?;
        positive("gains.k_v", g.k_v)?;
        positive("gains.k_o", g.k_o)?;
        non_negative("gains.k_wi", g.k_wi)?;
        if self.control.mode == InputMode::Torque {
            positive("gains.k_w", g.k_w)?;
        } else {
            non_negative("gains.k_w", g.k_w)?;
        }
        let ctl = &self.control;
        if !(ctl.max_tilt_deg > 0.0 && ctl.max_tilt_deg < 90.0) {
            return Err(Invalid::new(
                "control.max_tilt_deg",
                format!("must be in (0, 90), got {}", ctl.max_tilt_deg),
            ));
        }
        positive("control.min_accel", ctl.min_accel)?;
        if ctl.max_thrust.is_nan() || ctl.max_thrust <= 0.0 {
            return Err(Invalid::new("control.max_thrust", "must be positive"));
        }
        if let YawSpec::Fixed { psi_d } = ctl.yaw {
            if !psi_d.is_finite() {
                return Err(Invalid::new("control.yaw.psi_d", "must be finite"));
            }
        }
        let r = &self.rates;
        positive("rates.plant_hz", r.plant_hz)?;
        positive("rates.outer_hz", r.outer_hz)?;
        let div = r.plant_hz / r.outer_hz;
        if (div - div.round()).abs() > 1e-9 || div < 1.0 {
            return Err(Invalid::new(
                "rates.outer_hz",
                format!(
                    "plant_hz / outer_hz must be a whole number, got {}",
                    r.plant_hz / r.outer_hz
                ),
            ));
        }
        if !(1..=MAX_PLANT_SUBSTEPS).contains(&r.plant_substeps) {
            return Err(Invalid::new(
                "rates.plant_substeps",
                format!(
                    "must be in 1..={MAX_PLANT_SUBSTEPS}, got {}",
                    r.plant_substeps
                ),
            ));
        }
        if r.log_every == 0 {
            return Err(Invalid::new("rates.log_every", "must be at least 1"));
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let k = |name: &str| format!("obstacle[{i}].{name}");
            finite3(&k("position"), &o.position)?;
            finite3(&k("rotation"), &o.rotation)?;
            finite3(&k("velocity"), &o.velocity)?;
            match &o.shape {
                ShapeSpec::Ball { radius } => positive(&k("shape.radius"), *radius)?,
                ShapeSpec::Cuboid { half_extents } => {
                    for v in half_extents {
                        positive(&k("shape.half_extents"), *v)?;
                    }
                }
                ShapeSpec::Capsule {
                    half_height,
                    radius,
                }
                | ShapeSpec::Cylinder {
                    half_height,
                    radius,
                } => {
                    positive(&k("shape.half_height"), *half_height)?;
                    positive(&k("shape.radius"), *radius)?;
                }
                ShapeSpec::ConvexHull { points } => {
                    if points.len() < 4 {
                        return Err(Invalid::new(
                            k("shape.points"),
                            "a convex hull needs 4 points",
                        ));
                    }
                }
                ShapeSpec::TriMesh {
                    vertices,
                    triangles,
                } => {
                    if triangles.is_empty() {
                        return Err(Invalid::new(k("shape.triangles"), "no triangles"));
                    }
                    if let Some(bad) = triangles
                        .iter()
                        .flatten()
                        .find(|&&i| i as usize >= vertices.len())
                    {
                        return Err(Invalid::new(
                            k("shape.triangles"),
                            format!("vertex index {bad} out of range ({})", vertices.len()),
                        ));
                    }
                }
            }
            crate::obstacle::Obstacle::from_spec(o).map_err(|m| Invalid::new(k("shape"), m))?;
        }
        for (i, f) in self.faults.iter().enumerate() {
            f.check()
                .map_err(|(key, message)| Invalid::new(format!("fault[{i}].{key}"), message))?;
        }
        for (i, d) in self.disturbances.iter().enumerate() {
            let k = |name: &str| format!("disturbance[{i}].{name}");
            if !d.t_start.is_finite() || d.t_end.is_nan() || d.t_end <= d.t_start {
                return Err(Invalid::new(k("t_end"), "t_start < t_end violated"));
            }
            finite3(&k("force"), &d.force)?;
            finite3(&k("torque"), &d.torque)?;
        }
        positive("deadlines.inner_us", self.deadlines.inner_us)?;
        positive("deadlines.outer_ms", self.deadlines.outer_ms)?;
        let hil = &self.hil;
        for (key, id) in [
            ("hil.system_id", hil.system_id),
            ("hil.peer_system_id", hil.peer_system_id),
        ] {
            if id == 0 {
                return Err(Invalid::new(key, "must be 1..=255 (0 is broadcast)"));
            }
        }
        positive("hil.link_timeout_ms", hil.link_timeout_ms)?;
        non_negative("hil.give_up_ms", hil.give_up_ms)?;
        positive("hil.connect_timeout_s", hil.connect_timeout_s)?;
        let [lat, lon, alt] = hil.home;
        if !(lat.abs() < 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
            return Err(Invalid::new(
                "hil.home",
                format!(
                    "must be [lat deg in (-90, 90), lon deg in [-180, 180], alt m], got {:?}",
                    hil.home
                ),
            ));
        }
        let fs = &self.failsafe;
        positive("failsafe.setpoint_budget_ms", fs.setpoint_budget_ms)?;
        non_negative("failsafe.hold_s", fs.hold_s)?;
        positive("failsafe.descent_speed", fs.descent_speed)?;
        // Wall-clock budgets become `Duration`s and deadlines (`Instant + Duration`), which
        // panic on overflow: bounded (fuzzing found 1e300 ms passing `positive`).
        let wall_ms = |key: &str, v: f64, min_ok: bool| {
            if v.is_finite() && (v > 0.0 || min_ok && v == 0.0) && v <= MAX_WALL_BUDGET_MS {
                Ok(())
            } else {
                Err(Invalid::new(
                    key,
                    format!(
                        "must be {} and at most {MAX_WALL_BUDGET_MS} (one hour), got {v}",
                        if min_ok { "non-negative" } else { "positive" }
                    ),
                ))
            }
        };
        wall_ms("failsafe.state_budget_ms", fs.state_budget_ms, false)?;
        positive("failsafe.field_budget_ms", fs.field_budget_ms)?;
        positive("failsafe.command_budget_ms", fs.command_budget_ms)?;
        wall_ms("failsafe.lockstep_wait_ms", fs.lockstep_wait_ms, false)?;
        wall_ms("failsafe.restart_delay_ms", fs.restart_delay_ms, true)?;
        wall_ms("failsafe.hang_ms", fs.hang_ms, false)?;
        let init = &self.initial;
        finite3("initial.position", &init.position)?;
        finite3("initial.velocity", &init.velocity)?;
        finite3("initial.omega_world", &init.omega_world)?;
        let qn = init.orientation.iter().map(|x| x * x).sum::<f64>().sqrt();
        if qn.is_nan() || (qn - 1.0).abs() >= 1e-6 {
            return Err(Invalid::new(
                "initial.orientation",
                format!("must be a unit quaternion [w, x, y, z], norm is {qn}"),
            ));
        }
        Ok(())
    }
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The key set on a line (`key = value`), for parse errors that only carry a span.
fn key_on_line(text: &str, line: usize) -> Option<String> {
    let l = text.lines().nth(line - 1)?;
    let (key, _) = l.split_once('=')?;
    let key = key.trim();
    (!key.is_empty() && !key.starts_with('#') && !key.contains('{')).then(|| key.to_string())
}

/// Line where a dotted key (`vehicle.mass`, `obstacle[2].radius`) is set, found through the
/// spans of toml's document model. Falls back to the table's line, then to none.
fn locate_key(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut best: Option<usize> = None;
    let parts: Vec<&str> = key.split('.').collect();
    for (depth, part) in parts.iter().enumerate() {
        let (name, index) = match part.find('[') {
            Some(b) => (
                &part[..b],
                part[b + 1..part.len() - 1].parse::<usize>().ok(),
            ),
            None => (*part, None),
        };
        let (k, v) = table.get_key_value(name)?;
        best = Some(line_of(text, k.span().start));
        let mut value = v;
        if let Some(i) = index {
            match value.get_ref() {
                toml::de::DeValue::Array(items) => {
                    value = items.get(i)?;
                    best = Some(line_of(text, value.span().start));
                }
                _ => return best,
            }
        }
        if depth + 1 == parts.len() {
            return best;
        }
        match value.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => return best,
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
duration = 10.0

[vehicle]
mass = 0.7
inertia = [1.2416, 1.2416, 1.2416]

[curve]
x = "10*cos(s)"
y = "10*sin(s)"
z = "2"
s_min = 0.0
s_max = 6.283185307179586

[gains]
v_r = 2.0
k_g = 15.0
k_p = 0.1
k_vi = 2.0
k_v = 10.0
k_o = 100.0
k_wi = 10.0
k_w = 200.0

[[obstacle]]
shape = { type = "ball", radius = 0.5 }
position = [10.0, 0.0, 2.0]

[initial]
position = [20.0, -10.0, 5.0]
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_str_at(text, Path::new("test.toml"))
    }

    /// Replaces the first occurrence of `from` and expects an error at `line` naming `key`.
    fn expect_error(from: &str, to: &str, line: usize, needle: &str) -> ScenarioError {
        assert!(GOOD.contains(from), "{from} not in the base scenario");
        let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.line, Some(line), "{shown}");
        assert!(shown.contains(needle), "{shown} should mention {needle}");
        assert!(shown.starts_with("test.toml:"), "{shown}");
        e
    }

    #[test]
    fn the_base_scenario_parses() {
        let sc = parse(GOOD).unwrap();
        assert_eq!(sc.obstacles.len(), 1);
        assert_eq!(sc.rates.outer_divider(), 10);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_line() {
        expect_error("mass = 0.7", "mass = 0.7\nmas = 1.0", 6, "mas");
    }

    #[test]
    fn non_positive_mass_is_rejected_with_line_and_key() {
        let e = expect_error("mass = 0.7", "mass = -0.7", 5, "vehicle.mass");
        assert_eq!(e.key.as_deref(), Some("vehicle.mass"));
    }

    #[test]
    fn inertia_not_positive_definite_is_rejected() {
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, 1.0, -1.0]",
            6,
            "positive definite",
        );
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, 1.0, 1.0]\ninertia_products = [2.0, 0.0, 0.0]",
            6,
            "positive definite",
        );
    }

    #[test]
    fn switching_thresholds_out_of_order_are_rejected() {
        let e = expect_error(
            "[gains]",
            "[field]\nlambda = 0.9\nd_in = 0.8\nd_in0 = 1.2\n\n[gains]",
            17,
            "lambda < d_in < d_in0",
        );
        assert_eq!(e.key.as_deref(), Some("field.d_in"));
    }

    #[test]
    fn non_positive_speed_is_rejected() {
        expect_error("v_r = 2.0", "v_r = 0.0", 16, "gains.v_r");
    }

    #[test]
    fn expression_that_does_not_parse_is_rejected_with_where() {
        expect_error(r#"y = "10*sin(s)""#, r#"y = "10*sin(s""#, 10, "curve.y");
    }

    #[test]
    fn obstacle_value_errors_name_the_obstacle() {
        expect_error(
            "radius = 0.5",
            "radius = -0.5",
            26,
            "obstacle[0].shape.radius",
        );
    }

    #[test]
    fn wrong_type_is_rejected_with_its_line() {
        expect_error("duration = 10.0", "duration = \"long\"", 2, "duration");
    }

    #[test]
    fn unknown_shape_is_rejected() {
        expect_error(r#"type = "ball""#, r#"type = "blob""#, 26, "blob");
    }

    #[test]
    fn unknown_key_in_a_nested_table_is_rejected_with_its_line() {
        expect_error(
            "position = [10.0, 0.0, 2.0]",
            "position = [10.0, 0.0, 2.0]\nradius = 1.0",
            28,
            "radius",
        );
        expect_error(
            r#"type = "ball", "#,
            r#"type = "ball", radus = 1.0, "#,
            26,
            "radus",
        );
    }

    #[test]
    fn zero_and_nan_mass_are_rejected() {
        expect_error("mass = 0.7", "mass = 0.0", 5, "vehicle.mass");
        expect_error("mass = 0.7", "mass = nan", 5, "got NaN");
        expect_error("mass = 0.7", "mass = inf", 5, "got inf");
    }

    #[test]
    fn inertia_with_nan_is_rejected() {
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, nan, 1.0]",
            6,
            "vehicle.inertia",
        );
    }

    #[test]
    fn each_switching_threshold_ordering_is_checked() {
        let field = |lambda: &str, d_in: &str, d_in0: &str| {
            format!("[field]\nlambda = {lambda}\nd_in = {d_in}\nd_in0 = {d_in0}\n\n[gains]")
        };
        // d_in >= d_in0, lambda == d_in, d_in0 infinite, lambda zero (not positive).
        for (l, d, d0, line, needle) in [
            ("0.6", "1.2", "1.0", 17, "lambda < d_in < d_in0"),
            ("0.6", "0.6", "1.0", 17, "lambda < d_in < d_in0"),
            ("0.6", "0.8", "inf", 17, "lambda < d_in < d_in0"),
            ("0.0", "0.8", "1.2", 16, "field.lambda"),
            ("nan", "0.8", "1.2", 16, "field.lambda"),
        ] {
            expect_error("[gains]", &field(l, d, d0), line, needle);
        }
    }

    #[test]
    fn negative_and_nan_speed_are_rejected() {
        expect_error("v_r = 2.0", "v_r = -2.0", 16, "gains.v_r");
        expect_error("v_r = 2.0", "v_r = nan", 16, "gains.v_r");
    }

    #[test]
    fn expression_errors_say_where_in_the_expression() {
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "10*cos(q)""#, 9, "curve.x");
        assert!(e.message.contains("character 8"), "{e}");
        expect_error(r#"z = "2""#, r#"z = """#, 11, "empty expression");
    }

    #[test]
    fn empty_and_garbled_files_are_clear_errors() {
        let e = parse("").unwrap_err();
        assert!(e.to_string().starts_with("test.toml"), "{e}");
        assert!(e.message.contains("missing field"), "{e}");
        let e = parse("duration == 3\n").unwrap_err();
        assert_eq!(e.line, Some(1), "{e}");
    }

    #[test]
    fn absurd_sample_and_substep_counts_are_rejected() {
        // Found by fuzzing: 2^64 - 1 samples hung the curve's construction.
        expect_error(
            "s_max = 6.283185307179586",
            "s_max = 6.283185307179586\nsamples = 18446744073709551615",
            14,
            "curve.samples",
        );
        expect_error(
            "[initial]",
            "[rates]\nplant_substeps = 4294967295\n\n[initial]",
            30,
            "rates.plant_substeps",
        );
    }

    #[test]
    fn absurd_wall_clock_budgets_are_rejected() {
        // Found by fuzzing: `Duration::from_secs_f64` panicked on 1e300 ms.
        for key in [
            "state_budget_ms",
            "lockstep_wait_ms",
            "restart_delay_ms",
            "hang_ms",
        ] {
            let e = expect_error(
                "[initial]",
                &format!("[failsafe]\n{key} = 1e300\n\n[initial]"),
                30,
                key,
            );
            assert!(e.message.contains("one hour"), "{e}");
        }
        let mut ok = parse(GOOD).unwrap().failsafe;
        ok.state_budget_ms = MAX_WALL_BUDGET_MS;
        assert_eq!(ok.state_budget().as_secs(), 3600);
    }

    #[test]
    fn curves_that_cannot_be_built_are_rejected_with_line_and_key() {
        // Found by fuzzing: these passed validation and failed later in `Simulation` with a
        // message naming neither the file nor the line.
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "1/s""#, 9, "curve.x");
        assert!(e.message.contains("inf"), "{e}");
        let e = expect_error(r#"y = "10*sin(s)""#, r#"y = "ln(s - 1)""#, 10, "curve.y");
        assert!(e.message.contains("NaN"), "{e}");
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "s""#, 8, "`curve`");
        assert!(e.message.contains("closed"), "{e}");
    }

    #[test]
    fn missing_file_is_a_clear_error() {
        let e = Scenario::from_file(Path::new("/nonexistent/x.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.toml"));
    }

    #[test]
    fn the_shipped_scenarios_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2);
    }
}

/// The origin of the local frame on the earth, for `HIL_STATE_QUATERNION`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub lat_deg: f64,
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
    #[default]
    Odometry,
    HilStateQuaternion,
}
