//! Failsafe codes and input checks shared by every process.
//!
//! A code ([`Code`]) is a bit mask, so causes that are active together are all visible: the
//! `failsafe` field of each sample, and the `failsafe` column of `log.csv` (the OR of the latest sample of
//! every topic), carry it. 0 means nominal.

use crate::control::{InnerOutput, OuterLoop, Setpoint};
use crate::field::{FieldSample, Mode};
use crate::plant::{Actuation, PlantState};
use crate::spec::{ControlSpec, FailsafeSpec, InputMode, LostFlightReaction, VehicleSpec};
use crate::vehicle::Vehicle;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// A failsafe code: one bit per cause (16 bits: the first seven kept their values when it was
/// widened from a byte, so logs read the same).
pub type Code = u16;

/// Inner loop: setpoint older than its budget; holds a level attitude at hover thrust.
pub const SETPOINT_STALE: Code = 1 << 0;
/// Inner loop: the hold lasted `hold_s`; a controlled descent at `descent_speed`.
pub const DESCENT: Code = 1 << 1;
/// Inner loop: state older than its budget; publishes the safe command
/// ([`command_without_state`]).
pub const STATE_STALE: Code = 1 << 2;
/// Outer loop: field older than its budget; hovers at the last position.
pub const FIELD_STALE: Code = 1 << 3;
/// Plant or bridge: command older than its budget; motors to idle.
pub const COMMAND_STALE: Code = 1 << 4;
/// An input sample was rejected (non-finite or out of range) and treated as missing.
pub const INVALID_INPUT: Code = 1 << 5;
/// Bridge: the MAVLink link was silent for longer than its budget.
pub const LINK_LOST: Code = 1 << 6;
/// Outer loop, a lost flight: `|D|` beyond `geofence_m` for longer than `geofence_s`.
pub const GEOFENCE: Code = 1 << 7;
/// Outer loop, a lost flight: below `floor_m` (world z, up).
pub const BELOW_FLOOR: Code = 1 << 8;
/// Outer loop, a lost flight: tilt beyond `tilt_limit_deg` for longer than `limit_s`.
pub const TILT_LIMIT: Code = 1 << 9;
/// Outer loop, a lost flight: speed beyond `speed_limit` for longer than `limit_s`.
pub const SPEED_LIMIT: Code = 1 << 10;
/// Every lost-flight bit ([`LostFlightDetector`]): a run with any of them exits non-zero.
pub const LOST_FLIGHT: Code = GEOFENCE | BELOW_FLOOR | TILT_LIMIT | SPEED_LIMIT;
/// Estimator: a source rejected too long, or the estimate diverged (`crate::estimator`); the
/// loops fly on the estimate as it is (nothing better is known), and the run reports it.
pub const ESTIMATOR_UNHEALTHY: Code = 1 << 11;

/// Names of the bits, in bit order, for reports and the status line.
pub const NAMES: [&str; 12] = [
    "setpoint-stale",
    "descent",
    "state-stale",
    "field-stale",
    "command-stale",
    "invalid-input",
    "link-lost",
    "geofence",
    "below-floor",
    "tilt-limit",
    "speed-limit",
    "estimator-unhealthy",
];

/// `"setpoint-stale+descent"`, or `"none"`.
pub fn describe(code: Code) -> String {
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

/// Magnitude above which a value in a sample is absurd rather than merely large (m, m/s, rad/s,
/// N, N m: nothing this vehicle does comes near).
pub const ABSURD: f64 = 1e6;

/// Vertical-speed gain of the controlled descent, 1/s.
const DESCENT_GAIN: f64 = 2.0;

/// The command the inner loop sends when it has no usable state: hover thrust, no torque, zero
/// body rates. Without a state nothing better is known; level flight at hover thrust is what the
/// vehicle was most likely doing.
pub fn safe_command(mode: InputMode, vehicle: &Vehicle) -> Actuation {
    let thrust = vehicle.mass * vehicle.g;
    match mode {
        InputMode::Torque => Actuation::Torque {
            thrust,
            torque_world: Vector3::zeros(),
        },
        InputMode::Rate => Actuation::Rate {
            thrust,
            omega_body: Vector3::zeros(),
        },
    }
}

/// What the inner loop sends without a usable state: the last command computed from a valid
/// state, held open loop (it carries the integral action's disturbance compensation, which a
/// level-hover command would drop: with the paper's 35 N disturbance that is metres within a
/// 100 ms stall), or, before the first, [`safe_command`]. The errors are zeroed: there is no
/// state to compare with.
pub fn command_without_state(
    last: Option<&InnerOutput>,
    mode: InputMode,
    vehicle: &Vehicle,
) -> InnerOutput {
    as_output(last.map_or_else(|| safe_command(mode, vehicle), |o| o.actuation))
}

/// Motors to idle: what the plant (or the bridge) applies when commands stop.
pub fn idle_command(mode: InputMode) -> Actuation {
    match mode {
        InputMode::Torque => Actuation::Torque {
            thrust: 0.0,
            torque_world: Vector3::zeros(),
        },
        InputMode::Rate => Actuation::Rate {
            thrust: 0.0,
            omega_body: Vector3::zeros(),
        },
    }
}

/// The wrapped command as an inner-loop output (errors zero: there is no reference).
pub fn as_output(actuation: Actuation) -> InnerOutput {
    let torque_world = match actuation {
        Actuation::Torque { torque_world, .. } => torque_world,
        Actuation::Rate { .. } => Vector3::zeros(),
    };
    InnerOutput {
        actuation,
        torque_world,
        z_o: Vector3::zeros(),
        z_w: Vector3::zeros(),
        z_wi: Vector3::zeros(),
        phi: Vector3::zeros(),
        v_ow: 0.0,
    }
}

/// What the watchdogs are built from: the budgets of `[failsafe]` (s), the hold and descent,
/// the airframe's hover thrust and the input mode.
#[derive(Debug, Clone, PartialEq)]
pub struct FailsafeParams {
    setpoint_budget: f64,
    field_budget: f64,
    command_budget: f64,
    hold: f64,
    descent_speed: f64,
    mass: f64,
    g: f64,
    mode: InputMode,
    lost: LostFlightLimits,
}

/// The lost-flight limits of `[failsafe]` ([`LostFlightDetector`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostFlightLimits {
    /// `|D|` bound, m.
    pub geofence_m: f64,
    /// How long beyond it, s.
    pub geofence_s: f64,
    /// Lowest height, world z (up), m.
    pub floor_m: f64,
    /// Largest tilt, rad.
    pub tilt_limit: f64,
    /// Largest speed, m/s.
    pub speed_limit: f64,
    /// How long beyond the tilt or speed limit, s.
    pub limit_s: f64,
    /// What a lost flight does.
    pub reaction: LostFlightReaction,
}

impl FailsafeParams {
    /// The watchdogs' parameters from the file's tables (checked: `crate::scenario`).
    pub fn from_specs(
        failsafe: &FailsafeSpec,
        vehicle: &VehicleSpec,
        control: &ControlSpec,
    ) -> FailsafeParams {
        FailsafeParams {
            setpoint_budget: failsafe.setpoint_budget(),
            field_budget: failsafe.field_budget(),
            command_budget: failsafe.command_budget(),
            hold: failsafe.hold_s,
            descent_speed: failsafe.descent_speed,
            mass: vehicle.mass,
            g: vehicle.g,
            mode: control.mode,
            lost: LostFlightLimits {
                geofence_m: failsafe.geofence_m,
                geofence_s: failsafe.geofence_s,
                floor_m: failsafe.floor_m,
                tilt_limit: failsafe.tilt_limit_deg.to_radians(),
                speed_limit: failsafe.speed_limit,
                limit_s: failsafe.limit_s,
                reaction: failsafe.on_lost_flight,
            },
        }
    }

    /// The lost-flight limits and reaction.
    pub fn lost_flight(&self) -> &LostFlightLimits {
        &self.lost
    }

    /// Age past which a setpoint is stale, s.
    pub fn setpoint_budget(&self) -> f64 {
        self.setpoint_budget
    }
    /// Age past which a field sample is stale, s.
    pub fn field_budget(&self) -> f64 {
        self.field_budget
    }
    /// Age past which an actuator command is stale, s.
    pub fn command_budget(&self) -> f64 {
        self.command_budget
    }
    /// How long the level hold lasts before the descent, s.
    pub fn hold(&self) -> f64 {
        self.hold
    }
    /// Speed of the controlled descent, m/s (down).
    pub fn descent_speed(&self) -> f64 {
        self.descent_speed
    }
    /// Torque or body-rate commands.
    pub fn mode(&self) -> InputMode {
        self.mode
    }
}

/// Inner-loop watchdog on the setpoint: within budget the latest setpoint is used; past it a
/// level attitude (current heading) at hover thrust for `hold_s`, then a controlled descent at
/// `descent_speed`. Ages are plant time, so lockstep and real time behave alike.
#[derive(Debug, Clone)]
pub struct SetpointGuard {
    budget: f64,
    hold: f64,
    descent_speed: f64,
    mass: f64,
    g: f64,
    /// Plant time the failsafe engaged.
    engaged_at: Option<f64>,
}

impl SetpointGuard {
    /// The watchdog, not engaged.
    pub fn new(params: &FailsafeParams) -> Self {
        Self {
            budget: params.setpoint_budget,
            hold: params.hold,
            descent_speed: params.descent_speed,
            mass: params.mass,
            g: params.g,
            engaged_at: None,
        }
    }

    /// The setpoint to track at state `x`, and the failsafe code (0 when `latest` is fresh).
    pub fn setpoint(&mut self, x: &PlantState, latest: Option<&Setpoint>) -> (Setpoint, Code) {
        if let Some(sp) = latest {
            if x.t - sp.t <= self.budget {
                self.engaged_at = None;
                return (*sp, 0);
            }
        }
        let engaged_at = *self.engaged_at.get_or_insert(x.t);
        let body_x = x.o * Vector3::x();
        let heading = body_x.y.atan2(body_x.x);
        let hover = self.mass * self.g;
        let (thrust, code) = if x.t - engaged_at < self.hold {
            (hover, SETPOINT_STALE)
        } else {
            let accel = DESCENT_GAIN * (-self.descent_speed - x.v.z);
            (
                (hover + self.mass * accel).clamp(0.5 * hover, 1.5 * hover),
                SETPOINT_STALE | DESCENT,
            )
        };
        let level = Setpoint {
            t: x.t,
            thrust,
            o_d: OuterLoop::attitude(&Vector3::z(), heading),
            omega_d: Vector3::zeros(),
            omega_d_dot: Vector3::zeros(),
            a: Vector3::new(0.0, 0.0, thrust / self.mass),
            z_p: Vector3::zeros(),
            z_v: Vector3::zeros(),
            z_vi: Vector3::zeros(),
            v_pv: 0.0,
            flags: 0,
        };
        (level, code)
    }
}

/// Outer-loop watchdog on the field: within budget the latest field sample is used; past it a
/// point attractor at the position where the vehicle was when the field went stale (hover in
/// place), which the backstepping law tracks like any other field.
#[derive(Debug, Clone)]
pub struct FieldGuard {
    budget: f64,
    hold_at: Option<Vector3<f64>>,
}

/// Gain of the hover field `F = -k (p - p_hold)`, 1/s.
const HOVER_GAIN: f64 = 1.0;

impl FieldGuard {
    /// The watchdog, not engaged.
    pub fn new(params: &FailsafeParams) -> Self {
        Self {
            budget: params.field_budget,
            hold_at: None,
        }
    }

    /// The field to follow at state `x`, and the failsafe code.
    pub fn field(&mut self, x: &PlantState, latest: Option<&FieldSample>) -> (FieldSample, Code) {
        if let Some(f) = latest {
            if x.t - f.t <= self.budget {
                self.hold_at = None;
                return (*f, 0);
            }
        }
        let hold = *self.hold_at.get_or_insert(x.p);
        let d = x.p - hold;
        let f = -HOVER_GAIN * d;
        let sample = FieldSample {
            t: x.t,
            f,
            df_dp: -HOVER_GAIN * Matrix3::identity(),
            df_dt: Vector3::zeros(),
            d,
            r_star: hold,
            s_star: latest.map_or(f64::NAN, |l| l.s_star),
            mode: Mode::Follow,
            obs_dist: f64::INFINITY,
            psi_field: latest.map_or(0.0, |l| l.psi_field),
            eta_g: 0.0,
            curve_too_fast: false,
        };
        (sample, FIELD_STALE)
    }
}

/// Tilt of attitude `o`: the angle between the body z axis and the world z axis, rad.
pub fn tilt(o: &UnitQuaternion<f64>) -> f64 {
    (o * Vector3::z()).z.clamp(-1.0, 1.0).acos()
}

/// Whether a condition has held for at least `persist` s at plant time `t`: `since` is when it
/// last became true (cleared when it is false).
pub fn held_for(since: &mut Option<f64>, holds: bool, t: f64, persist: f64) -> bool {
    if !holds {
        *since = None;
        return false;
    }
    t - *since.get_or_insert(t) >= persist
}

/// The lost-flight bits a state raises against the limits now, given the `since` timers of the
/// geofence, the tilt and the speed (`|D|` is the field's distance to the curve, m).
fn lost_flight_bits(
    lim: &LostFlightLimits,
    since: &mut [Option<f64>; 3],
    x: &PlantState,
    dist: f64,
) -> Code {
    let [geofence, tilted, fast] = since;
    let mut code = 0;
    if held_for(geofence, dist > lim.geofence_m, x.t, lim.geofence_s) {
        code |= GEOFENCE;
    }
    if x.p.z < lim.floor_m {
        code |= BELOW_FLOOR;
    }
    if held_for(tilted, tilt(&x.o) > lim.tilt_limit, x.t, lim.limit_s) {
        code |= TILT_LIMIT;
    }
    if held_for(fast, x.v.norm() > lim.speed_limit, x.t, lim.limit_s) {
        code |= SPEED_LIMIT;
    }
    code
}

/// Outer-loop detector of a lost flight, as PX4's failure detector and geofence: `|D|` beyond
/// the geofence for longer than `geofence_s`, below the floor, tilt or speed beyond their limits
/// for longer than `limit_s`. A lost flight is not regained by itself: the bits latch, and the
/// reaction (`on_lost_flight`) holds to the end of the run.
#[derive(Debug, Clone)]
pub struct LostFlightDetector {
    limits: LostFlightLimits,
    descent_speed: f64,
    /// When the geofence, tilt and speed conditions began to hold (plant time, s).
    since: [Option<f64>; 3],
    latched: Code,
    /// Where the flight was declared lost (the landing holds its horizontal position).
    lost_at: Option<Vector3<f64>>,
}

impl LostFlightDetector {
    /// The detector, nothing detected.
    pub fn new(params: &FailsafeParams) -> Self {
        Self {
            limits: params.lost,
            descent_speed: params.descent_speed,
            since: [None; 3],
            latched: 0,
            lost_at: None,
        }
    }

    /// The lost-flight code (latched) after state `x`, whose distance to the curve is `dist`, m.
    pub fn check(&mut self, x: &PlantState, dist: f64) -> Code {
        let code = lost_flight_bits(&self.limits, &mut self.since, x, dist);
        if code != 0 {
            self.lost_at.get_or_insert(x.p);
        }
        self.latched |= code;
        self.latched
    }

    /// The field to follow at `x`: `field` while the flight is not lost or the reaction is
    /// `terminate` (the inner loop cuts the motors), else the landing field.
    pub fn react(&self, x: &PlantState, field: FieldSample) -> FieldSample {
        match (self.lost_at, self.limits.reaction) {
            (Some(at), LostFlightReaction::Land) => {
                landing_field(x, &at, self.descent_speed, &field)
            }
            _ => field,
        }
    }
}

/// The land reaction's field: back to the vertical through `at` (the hover gain) and down
/// at `descent_speed`; `latest` gives what the field keeps (curve point, heading).
pub fn landing_field(
    x: &PlantState,
    at: &Vector3<f64>,
    descent_speed: f64,
    latest: &FieldSample,
) -> FieldSample {
    let d = Vector3::new(x.p.x - at.x, x.p.y - at.y, 0.0);
    imposed_field(
        x.t,
        -HOVER_GAIN * d - descent_speed * Vector3::z(),
        Matrix3::from_diagonal(&Vector3::new(-HOVER_GAIN, -HOVER_GAIN, 0.0)),
        d,
        latest,
    )
}

/// A field the autopilot imposes at plant time `t` (s) in place of the guidance's (a landing,
/// a take-off, a hold): `f` (m/s) with its Jacobian `df_dp` (1/s), steady, `d` the offset it
/// closes (m), no obstacle in play; `latest` gives what it keeps (curve point, heading).
pub fn imposed_field(
    t: f64,
    f: Vector3<f64>,
    df_dp: Matrix3<f64>,
    d: Vector3<f64>,
    latest: &FieldSample,
) -> FieldSample {
    FieldSample {
        t,
        f,
        df_dp,
        df_dt: Vector3::zeros(),
        d,
        mode: Mode::Follow,
        obs_dist: f64::INFINITY,
        eta_g: 0.0,
        curve_too_fast: false,
        ..*latest
    }
}

/// Plant (and bridge) watchdog on the actuator command: the latest command within budget,
/// motors to idle past it.
#[derive(Debug, Clone, Copy)]
pub struct CommandGuard {
    budget: f64,
    mode: InputMode,
}

impl CommandGuard {
    /// The watchdog.
    pub fn new(params: &FailsafeParams) -> Self {
        Self {
            budget: params.command_budget,
            mode: params.mode,
        }
    }

    /// `latest`: the newest valid command and the plant time of the state it answers. Before
    /// the first command (a real-time start) the motors idle without a failsafe: nothing was lost.
    pub fn command(&self, t: f64, latest: Option<(f64, Actuation)>) -> (Actuation, Code) {
        match latest {
            Some((t_cmd, a)) if t - t_cmd <= self.budget => (a, 0),
            Some(_) => (idle_command(self.mode), COMMAND_STALE),
            None => (idle_command(self.mode), 0),
        }
    }
}

/// True when an actuation is finite and not absurd.
pub fn actuation_is_valid(a: &Actuation) -> bool {
    match a {
        Actuation::Torque {
            thrust,
            torque_world,
        } => {
            all_finite_within(&[*thrust], ABSURD)
                && all_finite_within(torque_world.as_slice(), ABSURD)
        }
        Actuation::Rate { thrust, omega_body } => {
            all_finite_within(&[*thrust], ABSURD)
                && all_finite_within(omega_body.as_slice(), ABSURD)
        }
    }
}

/// One engagement of a failsafe: which code, from when to when (plant time, s).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Episode {
    /// The failsafe code (bits) in force.
    pub code: Code,
    /// Its bits' names (`setpoint-stale+descent`).
    pub cause: String,
    /// Plant time it engaged, s.
    pub t_start: f64,
    /// `None` while still active.
    pub t_end: Option<f64>,
}

/// The first episode of `episodes` with a lost-flight bit: which bits, and when (plant time, s).
pub fn first_lost_flight<'a>(
    episodes: impl IntoIterator<Item = &'a Episode>,
) -> Option<(Code, f64)> {
    episodes
        .into_iter()
        .filter(|e| e.code & LOST_FLIGHT != 0)
        .map(|e| (e.code & LOST_FLIGHT, e.t_start))
        .min_by(|a, b| a.1.total_cmp(&b.1))
}

/// What a run says of a lost flight: `lost flight at t = 12.340 s: geofence (reaction: land)`.
pub fn lost_flight_message(code: Code, t: f64, reaction: LostFlightReaction) -> String {
    let reaction = match reaction {
        LostFlightReaction::Land => "land",
        LostFlightReaction::Terminate => "terminate",
    };
    format!(
        "lost flight at t = {t:.3} s: {} (reaction: {reaction})",
        describe(code)
    )
}

/// What a process's watchdogs did: failsafe episodes and rejected inputs per topic. Printed as
/// it happens (transitions only) and written to `OUT/failsafe/<process>.json` at exit.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct FaultLog {
    #[serde(skip)]
    process: &'static str,
    /// Each engagement, in order.
    pub episodes: Vec<Episode>,
    /// Rejected input samples, by topic.
    pub rejected: std::collections::BTreeMap<&'static str, u64>,
    #[serde(skip)]
    code: Code,
    /// Record without printing (a sweep flies thousands of flights; its rows count them).
    #[serde(skip)]
    quiet: bool,
}

impl FaultLog {
    /// An empty log of the process `process` (its name in messages and files).
    pub fn new(process: &'static str) -> Self {
        Self {
            process,
            ..Default::default()
        }
    }

    /// Records without printing from now on: the episodes and counts are kept as before.
    pub fn set_quiet(&mut self) {
        self.quiet = true;
    }

    /// The code now in force.
    pub fn code(&self) -> Code {
        self.code
    }

    /// Records the code in force at plant time `t`; prints and logs each change.
    pub fn update(&mut self, t: f64, code: Code) {
        if code == self.code {
            return;
        }
        if let Some(open) = self.episodes.last_mut().filter(|e| e.t_end.is_none()) {
            open.t_end = Some(t);
        }
        if self.quiet {
        } else if code == 0 {
            crate::say!("{}: failsafe cleared at t = {t:.3} s", self.process);
        } else {
            crate::say!(
                "{}: failsafe {} engaged at t = {t:.3} s",
                self.process,
                describe(code)
            );
            self.episodes.push(Episode {
                code,
                cause: describe(code),
                t_start: t,
                t_end: None,
            });
        }
        self.code = code;
    }

    /// Counts a rejected sample of `topic`; the first of each topic is reported.
    pub fn reject(&mut self, topic: &'static str, t: f64) {
        let n = self.rejected.entry(topic).or_insert(0);
        *n += 1;
        if *n == 1 && !self.quiet {
            crate::say!(
                "{}: rejected an invalid {topic} sample at t = {t:.3} s (non-finite or out of range)",
                self.process
            );
        }
    }

    /// Writes `out/failsafe/<process>.json`.
    pub fn write(&self, out: &std::path::Path) -> std::io::Result<()> {
        let dir = out.join("failsafe");
        std::fs::create_dir_all(&dir)?;
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(dir.join(format!("{}.json", self.process)), text + "\n")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::InnerLoop;
    use crate::scenario::Scenario;

    fn scenario(name: &str) -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../scenarios")
            .join(format!("{name}.toml"));
        Scenario::from_file(&path).unwrap()
    }

    fn tilt_deg(x: &PlantState) -> f64 {
        (x.o * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    #[test]
    fn setpoint_guard_passes_fresh_setpoints_then_holds_level_then_descends() {
        let sc = scenario("paper-simulink");
        let mut plant = crate::plant::Plant::from_scenario(&sc);
        let mut inner = InnerLoop::from_scenario(&sc);
        let mut guard = SetpointGuard::new(&FailsafeParams::from_scenario(&sc));
        let dt = 1.0 / sc.rates.plant_hz;
        // A fresh setpoint passes unchanged.
        let x0 = *plant.state();
        let (tilted, _) = guard.setpoint(&x0, None);
        let fresh = Setpoint {
            t: x0.t,
            o_d: OuterLoop::attitude(&Vector3::new(0.3, 0.0, 1.0).normalize(), 0.0),
            ..tilted
        };
        assert_eq!(guard.setpoint(&x0, Some(&fresh)), (fresh, 0));
        // Stale from t = 0 on: level hold for hold_s, then the descent.
        let mut codes = Vec::new();
        let mut vz_level = None;
        while plant.state().t < sc.failsafe.hold_s + 8.0 {
            let x = *plant.state();
            let (sp, code) = guard.setpoint(&x, Some(&fresh));
            codes.push((x.t, code));
            let out = inner.step(&x, &sp, dt);
            plant.step(&out.actuation, dt);
            // After the 50 ms of the tilted setpoint: level, and hover thrust stops the climb
            // rate from changing.
            if x.t > 0.5 && x.t < sc.failsafe.hold_s {
                assert!(
                    tilt_deg(&x) < 0.5,
                    "level during the hold: {} deg",
                    tilt_deg(&x)
                );
                let vz0 = *vz_level.get_or_insert(x.v.z);
                assert!(
                    (x.v.z - vz0).abs() < 1e-4,
                    "hover thrust: vz {} from {vz0}",
                    x.v.z
                );
            }
        }
        let budget = sc.failsafe.setpoint_budget();
        for (t, code) in codes {
            let want = if t <= budget {
                0
            } else if t - (budget + dt) < sc.failsafe.hold_s - 1e-9 {
                SETPOINT_STALE
            } else {
                SETPOINT_STALE | DESCENT
            };
            assert_eq!(code, want, "at t = {t}");
        }
        let x = *plant.state();
        assert!(
            (x.v.z + sc.failsafe.descent_speed).abs() < 0.01,
            "descends at the set speed: vz {}",
            x.v.z
        );
        assert!(tilt_deg(&x) < 0.5);
    }

    #[test]
    fn field_guard_hovers_at_the_last_position_against_a_constant_disturbance() {
        let mut sc = scenario("paper-simulink");
        sc.disturbances[0].t_start = 0.0;
        let mut plant = crate::plant::Plant::from_scenario(&sc);
        let mut outer = OuterLoop::from_scenario(&sc);
        let mut inner = InnerLoop::from_scenario(&sc);
        let mut guard = FieldGuard::new(&FailsafeParams::from_scenario(&sc));
        let dt = 1.0 / sc.rates.plant_hz;
        let divider = sc.rates.outer_divider();
        let p_hold = plant.state().p;
        let mut sp = None;
        for k in 0..(40.0 / dt) as u64 {
            let x = *plant.state();
            if k % divider == 0 {
                let (field, code) = guard.field(&x, None);
                assert_eq!(code, FIELD_STALE);
                assert_eq!(field.r_star, p_hold, "holds where it went stale");
                sp = Some(outer.step(&x, &field, dt * divider as f64));
            }
            let out = inner.step(&x, sp.as_ref().unwrap(), dt);
            plant.step(&out.actuation, dt);
        }
        let x = *plant.state();
        assert!((x.p - p_hold).norm() < 0.01, "{:?}", x.p - p_hold);
        assert!(x.v.norm() < 0.01, "{:?}", x.v);
    }

    #[test]
    fn without_a_state_the_last_command_is_held_or_hover_before_the_first() {
        let sc = scenario("paper-simulink");
        let vehicle = Vehicle::from_spec(&sc.vehicle);
        let first = command_without_state(None, sc.control.mode, &vehicle);
        assert_eq!(first.actuation, safe_command(sc.control.mode, &vehicle));
        assert_eq!(first.actuation.thrust(), sc.vehicle.mass * sc.vehicle.g);
        let last = InnerOutput {
            actuation: Actuation::Torque {
                thrust: 12.0,
                torque_world: Vector3::new(0.0, 0.0, 5.0),
            },
            z_o: Vector3::new(0.1, 0.0, 0.0),
            ..first
        };
        let held = command_without_state(Some(&last), sc.control.mode, &vehicle);
        assert_eq!(held.actuation, last.actuation);
        assert_eq!(held.torque_world, Vector3::new(0.0, 0.0, 5.0));
        assert_eq!(held.z_o, Vector3::zeros(), "no state, no error");
    }

    #[test]
    fn command_guard_idles_the_motors_past_its_budget() {
        let sc = scenario("paper-obstacles");
        let guard = CommandGuard::new(&FailsafeParams::from_scenario(&sc));
        let cmd = safe_command(sc.control.mode, &Vehicle::from_spec(&sc.vehicle));
        let b = sc.failsafe.command_budget();
        assert_eq!(guard.command(1.0 + 0.5 * b, Some((1.0, cmd))), (cmd, 0));
        let (idle, code) = guard.command(1.0 + b + 1e-3, Some((1.0, cmd)));
        assert_eq!(code, COMMAND_STALE);
        assert_eq!(idle.thrust(), 0.0);
        assert_eq!(guard.command(0.0, None), (idle, 0), "not started");
    }

    #[test]
    fn each_lost_flight_limit_raises_its_bit_after_its_time_and_the_bits_latch() {
        let sc = scenario("paper-simulink-quad-x");
        let mut lost = LostFlightDetector::new(&FailsafeParams::from_scenario(&sc));
        let fs = &sc.failsafe;
        let at = |t: f64, z: f64, speed: f64, tilt_deg: f64| PlantState {
            t,
            p: Vector3::new(0.0, 0.0, z),
            v: Vector3::new(speed, 0.0, 0.0),
            o: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians()),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; crate::rotors::MAX_ROTORS],
        };
        // Within every limit: nothing.
        assert_eq!(lost.check(&at(0.0, 0.0, 6.0, 100.0), 15.0), 0);
        // Beyond the geofence: only after geofence_s.
        let far = fs.geofence_m + 1.0;
        assert_eq!(lost.check(&at(1.0, 0.0, 0.0, 0.0), far), 0);
        assert_eq!(
            lost.check(&at(1.0 + 0.5 * fs.geofence_s, 0.0, 0.0, 0.0), far),
            0
        );
        assert_eq!(
            lost.check(&at(1.0 + fs.geofence_s, 0.0, 0.0, 0.0), far),
            GEOFENCE
        );
        // Latched: back inside, still lost.
        assert_eq!(lost.check(&at(3.0, 0.0, 0.0, 0.0), 0.0), GEOFENCE);
        let mut lost = LostFlightDetector::new(&FailsafeParams::from_scenario(&sc));
        assert_eq!(
            lost.check(&at(0.0, fs.floor_m - 0.1, 0.0, 0.0), 0.0),
            BELOW_FLOOR
        );
        let mut lost = LostFlightDetector::new(&FailsafeParams::from_scenario(&sc));
        let tilted = fs.tilt_limit_deg + 1.0;
        assert_eq!(lost.check(&at(0.0, 0.0, 0.0, tilted), 0.0), 0);
        // A tilt that ends before limit_s is forgiven (the paper's 115 deg for 20 ms).
        assert_eq!(lost.check(&at(0.1, 0.0, 0.0, 0.0), 0.0), 0);
        assert_eq!(lost.check(&at(0.2, 0.0, 0.0, tilted), 0.0), 0);
        assert_eq!(
            lost.check(&at(0.2 + fs.limit_s, 0.0, 0.0, tilted), 0.0),
            TILT_LIMIT
        );
        let mut lost = LostFlightDetector::new(&FailsafeParams::from_scenario(&sc));
        let fast = fs.speed_limit + 1.0;
        assert_eq!(lost.check(&at(0.0, 0.0, fast, 0.0), 0.0), 0);
        assert_eq!(
            lost.check(&at(fs.limit_s, 0.0, fast, 0.0), 0.0),
            SPEED_LIMIT
        );
        assert_eq!(
            describe(LOST_FLIGHT),
            "geofence+below-floor+tilt-limit+speed-limit"
        );
    }

    #[test]
    fn describe_names_every_bit_and_none() {
        assert_eq!(describe(0), "none");
        assert_eq!(describe(SETPOINT_STALE | DESCENT), "setpoint-stale+descent");
        assert_eq!(describe(LINK_LOST), "link-lost");
        assert_eq!(
            describe((1 << NAMES.len()) - 1).matches('+').count(),
            NAMES.len() - 1
        );
    }

    #[test]
    fn non_finite_and_absurd_values_are_rejected() {
        assert!(all_finite_within(&[0.0, -3.0, 1e3], 1e6));
        assert!(!all_finite_within(&[0.0, f64::NAN], 1e6));
        assert!(!all_finite_within(&[f64::INFINITY], 1e6));
        assert!(!all_finite_within(&[1e300], 1e6));
    }
}
