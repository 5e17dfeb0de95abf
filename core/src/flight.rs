//! The flight as a sequence, as an autopilot's commander owns it (`[flight]`): disarmed on the
//! ground, armed (the motors spool up at idle), take-off (a vertical climb over the start while
//! turning to the mission's heading at a bounded yaw rate), the mission (the paper's guidance
//! field), landing (a descent over the current horizontal position), and landed, disarmed, once
//! a land detector as PX4's says so (on the ground, no vertical speed, low thrust, for a
//! moment). A return to launch flies back over the start at its altitude, then lands.
//!
//! A pure state machine stepped by the outer loop on each outer tick: it chooses which field the
//! law follows (or none: the motors idle) and the heading it flies. Commands (arm, take-off,
//! land, return, disarm) come as codes of the live parameter `command` (`crate::tuning`), so they
//! are ordered, scripted and identical in lockstep; PX4's rules apply (no disarm in the air
//! unless forced, no take-off disarmed).

use crate::field::FieldSample;
use crate::plant::PlantState;
use crate::spec::{FailsafeSpec, FlightSpec, FlightStart, PlantSpec, VehicleSpec};
use nalgebra::{Matrix3, Vector3};

/// A phase of the flight. Its code travels on each setpoint (`SetpointMsg::phase`; 0 there is
/// [`NO_SEQUENCE`]) and stands in the `phase` column of `log.csv`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    /// On the ground, motors off (idle command).
    Disarmed = 1,
    /// On the ground, armed: the motors spool up at idle before the climb.
    Armed = 2,
    /// Climbing over the start to the take-off altitude, turning to the mission's heading.
    Takeoff = 3,
    /// Following the paper's guidance field.
    Mission = 4,
    /// Descending over the position where the landing began.
    Land = 5,
    /// Touched down and disarmed.
    Landed = 6,
    /// Flying back over the start at its altitude (then [`Phase::Land`]).
    Return = 7,
}

/// The setpoint's phase code without a flight sequence (no `[flight]`): always flying.
pub const NO_SEQUENCE: u8 = 0;

impl Phase {
    /// Every phase, by code order.
    pub const ALL: [Phase; 7] = [
        Phase::Disarmed,
        Phase::Armed,
        Phase::Takeoff,
        Phase::Mission,
        Phase::Land,
        Phase::Landed,
        Phase::Return,
    ];

    /// Its code (`SetpointMsg::phase`, the `phase` column).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The phase of a code; `None` for [`NO_SEQUENCE`] or an unknown code.
    pub fn from_code(code: u8) -> Option<Phase> {
        Phase::ALL.into_iter().find(|p| p.code() == code)
    }

    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Disarmed => "disarmed",
            Phase::Armed => "armed",
            Phase::Takeoff => "takeoff",
            Phase::Mission => "mission",
            Phase::Land => "land",
            Phase::Landed => "landed",
            Phase::Return => "return",
        }
    }

    /// Whether the law flies the vehicle (else the inner loop commands idle).
    pub fn flying(self) -> bool {
        matches!(
            self,
            Phase::Takeoff | Phase::Mission | Phase::Land | Phase::Return
        )
    }
}

/// Whether a setpoint's phase code lets the law fly: [`NO_SEQUENCE`] always does.
pub fn motors_on(phase_code: u8) -> bool {
    Phase::from_code(phase_code).is_none_or(Phase::flying)
}

/// A command to the sequence: the codes of the live parameter `command`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// 0: nothing asked.
    None,
    /// 1: arm (on the ground).
    Arm,
    /// 2: take off (armed).
    Takeoff,
    /// 3: land where it is.
    Land,
    /// 4: return over the start, then land.
    ReturnToLaunch,
    /// 5: disarm (on the ground).
    Disarm,
    /// 6: disarm even in the air (PX4's forced disarm: the vehicle falls).
    ForceDisarm,
}

impl Command {
    /// Every command, by code.
    const ALL: [Command; 7] = [
        Command::None,
        Command::Arm,
        Command::Takeoff,
        Command::Land,
        Command::ReturnToLaunch,
        Command::Disarm,
        Command::ForceDisarm,
    ];

    /// The command of a code (a whole number 0 to 6).
    pub fn from_code(code: f64) -> Result<Command, String> {
        Command::ALL
            .into_iter()
            .find(|c| c.code() == code)
            .ok_or_else(|| {
                format!(
                    "must be a command code: 0 none, 1 arm, 2 takeoff, 3 land, 4 rtl, 5 disarm, \
                     6 disarm in the air (forced); got {code:?}"
                )
            })
    }

    /// Its code.
    pub fn code(self) -> f64 {
        f64::from(self as u8)
    }

    /// Its name in messages.
    pub fn name(self) -> &'static str {
        match self {
            Command::None => "none",
            Command::Arm => "arm",
            Command::Takeoff => "takeoff",
            Command::Land => "land",
            Command::ReturnToLaunch => "rtl",
            Command::Disarm => "disarm",
            Command::ForceDisarm => "force-disarm",
        }
    }
}

/// The lowest take-off a command may ask for, m above the ground.
pub const MIN_TAKEOFF_HEIGHT_M: f64 = 1.0;

/// What a value of the live parameter `command` asks: a command's code (0 to 6), or, negative,
/// a take-off to `-value` m above the ground (`MAV_CMD_NAV_TAKEOFF` with an altitude; code 2
/// climbs to `takeoff_altitude_m`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Order {
    /// The command.
    pub command: Command,
    /// A take-off's height above the ground, m (`None`: `takeoff_altitude_m`).
    pub takeoff_height: Option<f64>,
}

impl Order {
    /// The order of a `command` value (the scenario's rules allow no other).
    pub fn from_value(value: f64) -> Result<Order, String> {
        if value < 0.0 {
            let height = -value;
            if !(height.is_finite() && height >= MIN_TAKEOFF_HEIGHT_M) {
                return Err(format!(
                    "a negative command is a take-off to that height above the ground, at least \
                     {MIN_TAKEOFF_HEIGHT_M} m; got {value:?}"
                ));
            }
            return Ok(Order {
                command: Command::Takeoff,
                takeoff_height: Some(height),
            });
        }
        Command::from_code(value).map(Order::from)
    }

    /// The `command` value of a take-off to `height` m above the ground.
    pub fn takeoff_to(height: f64) -> f64 {
        -height
    }
}

impl From<Command> for Order {
    fn from(command: Command) -> Order {
        Order {
            command,
            takeoff_height: None,
        }
    }
}

/// Whether `cmd` may act in `phase`, by PX4's rules (no take-off disarmed, no disarm in the air
/// unless forced, no landing on the ground): `Err` says why not. The sequence and a ground
/// station's endpoint (`igc-gcs`, which answers `DENIED` with it) apply the same rules.
pub fn check(phase: Phase, cmd: Command) -> Result<(), &'static str> {
    use Phase::*;
    let on_ground = matches!(phase, Disarmed | Armed | Landed);
    match cmd {
        Command::None | Command::ForceDisarm => Ok(()),
        Command::Arm if on_ground => Ok(()),
        Command::Arm => Err("already armed and flying"),
        Command::Takeoff if phase == Armed => Ok(()),
        Command::Takeoff if on_ground => Err("disarmed: arm first"),
        Command::Takeoff => Err("already flying"),
        Command::Land | Command::ReturnToLaunch if on_ground => Err("on the ground: not flying"),
        Command::Land | Command::ReturnToLaunch => Ok(()),
        Command::Disarm if on_ground => Ok(()),
        Command::Disarm => Err("in the air: only a forced disarm"),
    }
}

/// What the sequence's parameters are, from `[flight]`, `[plant] ground_m`, `[failsafe]` and
/// the airframe (SI units: m, m/s, rad/s, s, N).
#[derive(Debug, Clone, PartialEq)]
pub struct FlightParams {
    /// Starts disarmed on the ground (else in the mission).
    pub ground_start: bool,
    /// A ground start arms and takes off by itself at t = 0.
    pub auto_takeoff: bool,
    /// Height climbed above the start, m.
    pub takeoff_altitude: f64,
    /// Climb speed, m/s.
    pub climb_speed: f64,
    /// Largest yaw rate of the take-off's turn, rad/s.
    pub yaw_rate: f64,
    /// Armed idle before the climb, s.
    pub spool_s: f64,
    /// Plant time the landing begins, s.
    pub land_at: Option<f64>,
    /// Sink rate of the landing, m/s.
    pub descent_speed: f64,
    /// The return's height above the launch point, m (at least: a higher vehicle keeps its).
    pub return_altitude: f64,
    /// Height of the ground (world z, up), m.
    pub ground: f64,
    /// Hover thrust `m g` of the controller's airframe, N (the land detector's reference).
    pub hover_thrust: f64,
}

impl FlightParams {
    /// The parameters of a checked scenario's tables (the scenario's rules require a ground).
    pub fn from_specs(
        flight: &FlightSpec,
        plant: &PlantSpec,
        failsafe: &FailsafeSpec,
        vehicle: &VehicleSpec,
    ) -> FlightParams {
        FlightParams {
            ground_start: flight.start == FlightStart::Ground,
            auto_takeoff: flight.auto_takeoff,
            takeoff_altitude: flight.takeoff_altitude_m,
            climb_speed: flight.climb_speed,
            yaw_rate: flight.yaw_rate_deg_s.to_radians(),
            spool_s: flight.spool_s,
            land_at: flight.land_at,
            descent_speed: flight.descent_speed.unwrap_or(failsafe.descent_speed),
            return_altitude: flight
                .return_altitude_m
                .unwrap_or(flight.takeoff_altitude_m),
            ground: plant.ground_m.unwrap_or(f64::NEG_INFINITY),
            hover_thrust: vehicle.mass * vehicle.g,
        }
    }
}

/// Horizontal and vertical gain of the take-off, return and landing fields, 1/s (the failsafe's
/// hover gain).
const HOLD_GAIN: f64 = 1.0;
/// The take-off is done within this of its altitude, m (PX4's acceptance radius is metres).
const ALTITUDE_TOLERANCE_M: f64 = 0.2;
/// Above the start by this (or half the take-off altitude) the vehicle is airborne and turns;
/// on its legs it cannot.
const AIRBORNE_M: f64 = 0.5;
/// The return's horizontal speed, m/s.
const RETURN_SPEED: f64 = 2.0;
/// The return is over the start within this, m; then it lands.
const RETURN_RADIUS_M: f64 = 0.3;
/// Land detector (PX4's `LNDMC_*` in spirit): within this of the ground, m ...
const LANDED_HEIGHT_M: f64 = 0.05;
/// ... slower than this vertically, m/s ...
const LANDED_VERTICAL_SPEED: f64 = 0.1;
/// ... at a thrust below this fraction of hover ...
const LANDED_THRUST_FRACTION: f64 = 0.7;
/// ... for this long, s.
const LANDED_FOR_S: f64 = 0.5;

/// What the law follows on this outer step (one a tick, on the stack: no box for the field).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Guide {
    /// Nothing: the motors idle and the law rests.
    Idle,
    /// `field`, at `heading` (rad; `None`: the law's own heading).
    Follow {
        /// The field to follow.
        field: FieldSample,
        /// The heading to fly, rad.
        heading: Option<f64>,
    },
}

/// The sequence's state.
#[derive(Debug, Clone)]
pub struct FlightSequence {
    params: FlightParams,
    phase: Phase,
    /// Plant time the phase began, s (`None` before the first step).
    since: Option<f64>,
    /// Where the take-off began (or the air start): the return's target.
    launch: Option<Vector3<f64>>,
    /// The take-off's commanded heading, rad.
    heading: f64,
    /// Where the landing holds its horizontal position.
    land_over: Vector3<f64>,
    /// The return's altitude, m.
    return_z: f64,
    /// Where the return began: it climbs over it to `return_z` before it flies back.
    return_from: Vector3<f64>,
    /// The return has reached `return_z` and flies back.
    return_climbed: bool,
    /// When the land detector's conditions began to hold.
    touchdown_since: Option<f64>,
    /// A take-off was asked while spooling up (or the start is automatic).
    takeoff_asked: bool,
    /// The height above the ground the take-off asked for (`None`: `takeoff_altitude`).
    takeoff_height: Option<f64>,
    /// The climb of this take-off above its launch point, m.
    climb: f64,
    /// `land_at` has begun its landing (once per run).
    land_at_done: bool,
    /// Every phase entered, with its plant time (the run's report and the tests).
    history: Vec<(f64, Phase)>,
}

/// The heading of attitude-free yaw: the body x axis's azimuth, rad.
fn heading_of(x: &PlantState) -> f64 {
    let body_x = x.o * Vector3::x();
    body_x.y.atan2(body_x.x)
}

/// `a` in (-pi, pi].
fn wrap(a: f64) -> f64 {
    a.sin().atan2(a.cos())
}

impl FlightSequence {
    /// The sequence at its start: disarmed (a ground start) or in the mission.
    pub fn new(params: FlightParams) -> FlightSequence {
        let phase = if params.ground_start {
            Phase::Disarmed
        } else {
            Phase::Mission
        };
        FlightSequence {
            takeoff_asked: params.auto_takeoff,
            takeoff_height: None,
            climb: params.takeoff_altitude,
            params,
            phase,
            since: None,
            launch: None,
            heading: 0.0,
            land_over: Vector3::zeros(),
            return_z: 0.0,
            return_from: Vector3::zeros(),
            return_climbed: false,
            touchdown_since: None,
            land_at_done: false,
            history: Vec::new(),
        }
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Every phase entered, with the plant time it began, s.
    pub fn history(&self) -> &[(f64, Phase)] {
        &self.history
    }

    fn enter(&mut self, phase: Phase, t: f64) {
        self.phase = phase;
        self.since = Some(t);
        self.touchdown_since = None;
        self.history.push((t, phase));
    }

    fn begin_takeoff(&mut self, x: &PlantState) {
        self.launch = Some(x.p);
        self.heading = heading_of(x);
        self.takeoff_asked = false;
        self.climb = match self.takeoff_height.take() {
            Some(h) if self.params.ground.is_finite() => self.params.ground + h - x.p.z,
            Some(h) => h,
            None => self.params.takeoff_altitude,
        };
        self.enter(Phase::Takeoff, x.t);
    }

    /// PX4's return: straight up to the return altitude (clear of what stands between), then
    /// back over the launch point at that altitude, then the landing.
    fn begin_return(&mut self, x: &PlantState) {
        let launch = *self.launch.get_or_insert(x.p);
        self.return_z = x.p.z.max(launch.z + self.params.return_altitude);
        self.return_from = x.p;
        self.return_climbed = false;
        self.enter(Phase::Return, x.t);
    }

    fn begin_land(&mut self, x: &PlantState, over: Vector3<f64>) {
        self.land_over = over;
        self.enter(Phase::Land, x.t);
    }

    /// Takes `cmd` at state `x`: `Err` says why it is refused ([`check`]), and nothing
    /// changes then.
    pub fn command(&mut self, cmd: Command, x: &PlantState) -> Result<(), &'static str> {
        self.order(Order::from(cmd), x)
    }

    /// Takes `order` at state `x` ([`FlightSequence::command`]; a take-off to its height).
    pub fn order(&mut self, order: Order, x: &PlantState) -> Result<(), &'static str> {
        use Phase::*;
        let cmd = order.command;
        check(self.phase, cmd)?;
        match cmd {
            Command::None => {}
            Command::Arm if self.phase != Armed => self.enter(Armed, x.t),
            Command::Takeoff => {
                self.takeoff_asked = true;
                self.takeoff_height = order.takeoff_height;
            }
            Command::Land if self.phase != Land => self.begin_land(x, x.p),
            Command::ReturnToLaunch if self.phase != Return => self.begin_return(x),
            Command::Disarm | Command::ForceDisarm if !matches!(self.phase, Disarmed | Landed) => {
                self.enter(Disarmed, x.t)
            }
            _ => {}
        }
        Ok(())
    }

    /// One outer step at state `x` (`dt` the outer period, s): `mission` is the guidance field
    /// there and `mission_heading` the law's heading with it (rad), `lost` whether a lost
    /// flight is declared (it lands), `thrust` the last thrust commanded (N, the land
    /// detector's). The phase moves on, and says what the law follows.
    pub fn step(
        &mut self,
        x: &PlantState,
        mission: &FieldSample,
        mission_heading: f64,
        lost: bool,
        thrust: f64,
        dt: f64,
    ) -> Guide {
        if self.since.is_none() {
            self.enter(self.phase, x.t);
            if self.phase == Phase::Mission {
                self.launch = Some(x.p);
            }
        }
        self.advance(x, mission_heading, lost, thrust, dt);
        let p = &self.params;
        match self.phase {
            Phase::Disarmed | Phase::Armed | Phase::Landed => Guide::Idle,
            Phase::Takeoff => {
                let launch = self.launch.unwrap_or(x.p);
                let target_z = launch.z + self.climb;
                Guide::Follow {
                    field: hold_field(x, &launch, target_z, p.climb_speed, f64::INFINITY, mission),
                    heading: Some(self.heading),
                }
            }
            Phase::Mission => Guide::Follow {
                field: *mission,
                heading: None,
            },
            Phase::Return => {
                let over = match self.return_climbed {
                    true => self.launch.unwrap_or(x.p),
                    false => self.return_from,
                };
                Guide::Follow {
                    field: hold_field(
                        x,
                        &over,
                        self.return_z,
                        p.climb_speed,
                        RETURN_SPEED,
                        mission,
                    ),
                    heading: None,
                }
            }
            Phase::Land => Guide::Follow {
                field: crate::failsafe::landing_field(x, &self.land_over, p.descent_speed, mission),
                heading: None,
            },
        }
    }

    /// The phase's own transitions at `x`.
    fn advance(&mut self, x: &PlantState, mission_heading: f64, lost: bool, thrust: f64, dt: f64) {
        let since = self.since.unwrap_or(x.t);
        if lost && matches!(self.phase, Phase::Takeoff | Phase::Mission | Phase::Return) {
            self.begin_land(x, x.p);
            return;
        }
        if let Some(at) = self.params.land_at {
            let flying = matches!(self.phase, Phase::Takeoff | Phase::Mission | Phase::Return);
            if x.t >= at && flying && !self.land_at_done {
                self.land_at_done = true;
                self.begin_land(x, x.p);
                return;
            }
        }
        if self.phase == Phase::Land && self.touched_down(x, thrust) {
            self.enter(Phase::Landed, x.t);
            return;
        }
        match self.phase {
            Phase::Disarmed if self.takeoff_asked && self.history.len() == 1 => {
                // The automatic start: armed at once, the climb after the spool-up.
                self.enter(Phase::Armed, x.t);
            }
            Phase::Armed if self.takeoff_asked && x.t - since >= self.params.spool_s => {
                self.begin_takeoff(x);
            }
            Phase::Takeoff => self.climb(x, mission_heading, dt),
            Phase::Return if !self.return_climbed => {
                self.return_climbed = x.p.z >= self.return_z - ALTITUDE_TOLERANCE_M;
            }
            Phase::Return => {
                let launch = self.launch.unwrap_or(x.p);
                if (x.p - launch).xy().norm() <= RETURN_RADIUS_M {
                    self.begin_land(x, launch);
                }
            }
            _ => {}
        }
    }

    /// The take-off's turn (once airborne, at the bounded yaw rate) and its hand-over to the
    /// mission at its altitude and heading.
    fn climb(&mut self, x: &PlantState, mission_heading: f64, dt: f64) {
        let p = &self.params;
        let launch = self.launch.unwrap_or(x.p);
        let height = x.p.z - launch.z;
        if height >= AIRBORNE_M.min(0.5 * self.climb) {
            let step = p.yaw_rate * dt;
            self.heading =
                wrap(self.heading + wrap(mission_heading - self.heading).clamp(-step, step));
        }
        let turned = wrap(mission_heading - self.heading).abs() <= 1e-9;
        if turned && height >= self.climb - ALTITUDE_TOLERANCE_M {
            self.enter(Phase::Mission, x.t);
        }
    }

    /// The land detector: on the ground, no vertical speed, low thrust, for [`LANDED_FOR_S`].
    fn touched_down(&mut self, x: &PlantState, thrust: f64) -> bool {
        let p = &self.params;
        let holds = x.p.z <= p.ground + LANDED_HEIGHT_M
            && x.v.z.abs() <= LANDED_VERTICAL_SPEED
            && thrust <= LANDED_THRUST_FRACTION * p.hover_thrust;
        crate::failsafe::held_for(&mut self.touchdown_since, holds, x.t, LANDED_FOR_S)
    }
}

/// A field that holds the vertical through `over` (at most `max_horizontal_speed`, m/s) and
/// climbs or sinks to `target_z` at most at `vertical_speed` (m/s); `latest` gives what the
/// field keeps (curve point, heading). `D` is the horizontal offset.
fn hold_field(
    x: &PlantState,
    over: &Vector3<f64>,
    target_z: f64,
    vertical_speed: f64,
    max_horizontal_speed: f64,
    latest: &FieldSample,
) -> FieldSample {
    let d = Vector3::new(x.p.x - over.x, x.p.y - over.y, 0.0);
    let mut f = -HOLD_GAIN * d;
    let mut df_dp = Matrix3::from_diagonal(&Vector3::new(-HOLD_GAIN, -HOLD_GAIN, 0.0));
    let horizontal = f.norm();
    if horizontal > max_horizontal_speed {
        // F = -s d/|d|: its Jacobian is -s/|d| (I - d d^T/|d|^2) in the plane.
        let n = d / d.norm();
        let s = max_horizontal_speed / d.norm();
        f *= max_horizontal_speed / horizontal;
        df_dp = -s * (Matrix3::identity() - n * n.transpose());
        df_dp[(2, 2)] = 0.0;
    }
    let climb = HOLD_GAIN * (target_z - x.p.z);
    if climb.abs() < vertical_speed {
        f.z = climb;
        df_dp[(2, 2)] = -HOLD_GAIN;
    } else {
        f.z = vertical_speed.copysign(climb);
    }
    crate::failsafe::imposed_field(x.t, f, df_dp, d, latest)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Mode;
    use nalgebra::UnitQuaternion;

    fn params() -> FlightParams {
        FlightParams {
            ground_start: true,
            auto_takeoff: true,
            takeoff_altitude: 2.0,
            climb_speed: 1.0,
            yaw_rate: 45f64.to_radians(),
            spool_s: 0.5,
            land_at: None,
            descent_speed: 0.5,
            return_altitude: 2.0,
            ground: 0.0,
            hover_thrust: 7.0,
        }
    }

    fn at(t: f64, z: f64, yaw: f64) -> PlantState {
        PlantState {
            t,
            p: Vector3::new(1.0, 2.0, z),
            v: Vector3::zeros(),
            o: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            omega_world: Vector3::zeros(),
            rotor_forces: [0.0; crate::rotors::MAX_ROTORS],
        }
    }

    fn curve() -> FieldSample {
        FieldSample {
            t: 0.0,
            f: Vector3::new(2.0, 0.0, 0.0),
            df_dp: Matrix3::zeros(),
            df_dt: Vector3::zeros(),
            d: Vector3::new(0.0, 5.0, 0.0),
            r_star: Vector3::zeros(),
            s_star: 0.0,
            mode: Mode::Follow,
            obs_dist: f64::INFINITY,
            psi_field: 0.0,
            eta_g: 0.0,
            curve_too_fast: false,
        }
    }

    #[test]
    fn an_automatic_start_arms_spools_climbs_and_turns_before_the_mission() {
        let mut s = FlightSequence::new(params());
        let f = curve();
        assert_eq!(
            s.step(&at(0.0, 0.0, 3.0), &f, 0.0, false, 0.0, 0.01),
            Guide::Idle
        );
        assert_eq!(s.phase(), Phase::Armed);
        assert_eq!(
            s.step(&at(0.4, 0.0, 3.0), &f, 0.0, false, 0.0, 0.01),
            Guide::Idle
        );
        let Guide::Follow { field, heading } =
            s.step(&at(0.5, 0.0, 3.0), &f, 0.0, false, 0.0, 0.01)
        else {
            panic!("the climb follows a field");
        };
        assert_eq!(s.phase(), Phase::Takeoff);
        assert_eq!(
            field.f,
            Vector3::new(0.0, 0.0, 1.0),
            "straight up at the climb speed"
        );
        assert_eq!(heading, Some(3.0), "on its legs it keeps its heading");
        // At the altitude but still turning: no hand-over yet; the turn is rate bounded.
        let Guide::Follow { heading, .. } = s.step(&at(1.0, 1.9, 3.0), &f, 0.0, false, 0.0, 0.01)
        else {
            panic!()
        };
        assert!((heading.unwrap() - (3.0 - 0.45f64.to_radians())).abs() < 1e-12);
        assert_eq!(s.phase(), Phase::Takeoff);
        let mut t = 1.0;
        while s.phase() == Phase::Takeoff {
            t += 0.01;
            s.step(&at(t, 1.9, 3.0), &f, 0.0, false, 0.0, 0.01);
        }
        assert_eq!(s.phase(), Phase::Mission);
        let turn_s = t - 1.0;
        assert!(
            (turn_s - 3.0 / 45f64.to_radians()).abs() < 0.02,
            "{turn_s} s"
        );
        assert_eq!(
            s.step(&at(t + 0.01, 1.9, 0.0), &f, 0.0, false, 0.0, 0.01),
            Guide::Follow {
                field: f,
                heading: None
            }
        );
    }

    #[test]
    fn a_landing_ends_disarmed_once_the_detector_holds_and_a_disarm_in_the_air_is_refused() {
        let mut s = FlightSequence::new(FlightParams {
            ground_start: false,
            ..params()
        });
        let f = curve();
        s.step(&at(0.0, 5.0, 0.0), &f, 0.0, false, 7.0, 0.01);
        assert_eq!(s.phase(), Phase::Mission);
        assert!(s.command(Command::Disarm, &at(1.0, 5.0, 0.0)).is_err());
        assert!(s.command(Command::Arm, &at(1.0, 5.0, 0.0)).is_err());
        s.command(Command::Land, &at(1.0, 5.0, 0.0)).unwrap();
        let Guide::Follow { field, .. } = s.step(&at(1.0, 5.0, 0.0), &f, 0.0, false, 7.0, 0.01)
        else {
            panic!()
        };
        assert_eq!(field.f, Vector3::new(0.0, 0.0, -0.5));
        // On the ground at hover thrust: not landed (it may be taking off again).
        for k in 0..100 {
            s.step(
                &at(2.0 + k as f64 * 0.01, 0.0, 0.0),
                &f,
                0.0,
                false,
                7.0,
                0.01,
            );
        }
        assert_eq!(s.phase(), Phase::Land);
        for k in 0..49 {
            s.step(
                &at(3.0 + k as f64 * 0.01, 0.0, 0.0),
                &f,
                0.0,
                false,
                3.0,
                0.01,
            );
        }
        assert_eq!(s.phase(), Phase::Land, "not yet for 0.5 s");
        s.step(&at(3.5, 0.0, 0.0), &f, 0.0, false, 3.0, 0.01);
        assert_eq!(s.phase(), Phase::Landed);
        let phases: Vec<Phase> = s.history().iter().map(|h| h.1).collect();
        assert_eq!(phases, [Phase::Mission, Phase::Land, Phase::Landed]);
    }

    #[test]
    fn commands_follow_px4s_rules() {
        let mut s = FlightSequence::new(FlightParams {
            auto_takeoff: false,
            ..params()
        });
        let f = curve();
        let x = at(0.0, 0.0, 0.0);
        for _ in 0..3 {
            s.step(&x, &f, 0.0, false, 0.0, 0.01);
        }
        assert_eq!(s.phase(), Phase::Disarmed, "waits for commands");
        assert_eq!(s.command(Command::Takeoff, &x), Err("disarmed: arm first"));
        assert!(s.command(Command::Land, &x).is_err());
        s.command(Command::Arm, &x).unwrap();
        s.command(Command::Takeoff, &x).unwrap();
        s.step(&at(0.6, 0.0, 0.0), &f, 0.0, false, 0.0, 0.01);
        assert_eq!(s.phase(), Phase::Takeoff);
        s.command(Command::ReturnToLaunch, &at(1.0, 1.0, 0.0))
            .unwrap();
        assert_eq!(s.phase(), Phase::Return);
        s.command(Command::ForceDisarm, &at(1.0, 1.0, 0.0)).unwrap();
        assert_eq!(
            s.phase(),
            Phase::Disarmed,
            "a forced disarm is obeyed in the air"
        );
        assert!(Command::from_code(2.5).is_err() && Command::from_code(7.0).is_err());
        assert_eq!(Command::from_code(4.0), Ok(Command::ReturnToLaunch));
    }

    #[test]
    fn a_take_off_to_a_commanded_height_climbs_there_and_the_next_to_the_default() {
        let ground = FlightParams {
            auto_takeoff: false,
            ..params()
        };
        let mut s = FlightSequence::new(ground);
        let f = curve();
        let x = at(0.0, 0.0, 0.0);
        s.step(&x, &f, 0.0, false, 0.0, 0.01);
        s.command(Command::Arm, &x).unwrap();
        let order = Order::from_value(Order::takeoff_to(5.0)).unwrap();
        assert_eq!(
            (order.command, order.takeoff_height),
            (Command::Takeoff, Some(5.0))
        );
        s.order(order, &x).unwrap();
        s.step(&at(0.6, 0.0, 0.0), &f, 0.0, false, 0.0, 0.01);
        assert_eq!(s.phase(), Phase::Takeoff);
        // 4.5 m up, below the commanded 5 m (the default is 2 m): still climbing, at 0.5 m/s.
        let Guide::Follow { field, .. } = s.step(&at(1.0, 4.5, 0.0), &f, 0.0, false, 0.0, 0.01)
        else {
            panic!()
        };
        assert!((field.f.z - 0.5).abs() < 1e-12, "{}", field.f.z);
        assert_eq!(s.phase(), Phase::Takeoff);
        s.step(&at(1.1, 4.9, 0.0), &f, 0.0, false, 0.0, 0.01);
        assert_eq!(s.phase(), Phase::Mission, "within the tolerance of 5 m");
        // Landed and armed again, a plain take-off climbs to the default 2 m.
        s.command(Command::Land, &at(2.0, 4.9, 0.0)).unwrap();
        for k in 0..60 {
            s.step(
                &at(3.0 + k as f64 * 0.01, 0.0, 0.0),
                &f,
                0.0,
                false,
                0.0,
                0.01,
            );
        }
        assert_eq!(s.phase(), Phase::Landed);
        let x = at(4.0, 0.0, 0.0);
        s.command(Command::Arm, &x).unwrap();
        s.command(Command::Takeoff, &x).unwrap();
        s.step(&at(4.6, 0.0, 0.0), &f, 0.0, false, 0.0, 0.01);
        s.step(&at(5.0, 1.9, 0.0), &f, 0.0, false, 0.0, 0.01);
        assert_eq!(s.phase(), Phase::Mission, "the default 2 m");
        // Too low, or not a number: not an order.
        for v in [-0.5, f64::NEG_INFINITY, f64::NAN, 2.5] {
            assert!(Order::from_value(v).is_err(), "{v}");
        }
    }

    #[test]
    fn a_lost_flight_lands_and_a_return_flies_back_at_a_bounded_speed_then_lands() {
        let mut s = FlightSequence::new(FlightParams {
            ground_start: false,
            ..params()
        });
        let f = curve();
        s.step(&at(0.0, 5.0, 0.0), &f, 0.0, false, 7.0, 0.01);
        let mut away = at(1.0, 5.0, 0.0);
        away.p.x += 10.0;
        s.command(Command::ReturnToLaunch, &away).unwrap();
        // 2 m above the launch point (z = 5) first, straight up over where it is.
        let Guide::Follow { field, .. } = s.step(&away, &f, 0.0, false, 7.0, 0.01) else {
            panic!()
        };
        assert_eq!(
            field.f,
            Vector3::new(0.0, 0.0, 1.0),
            "climbs at climb_speed"
        );
        let mut up = away;
        up.p.z = 6.9;
        up.p.x += 0.01;
        let Guide::Follow { field, .. } = s.step(&up, &f, 0.0, false, 7.0, 0.01) else {
            panic!()
        };
        assert!((field.f.xy().norm() - RETURN_SPEED).abs() < 1e-12 && field.f.x < 0.0);
        assert!((field.f.z - 0.1).abs() < 1e-12, "the last 0.1 m on the way");
        s.step(&at(2.0, 7.0, 0.0), &f, 0.0, false, 7.0, 0.01);
        assert_eq!(s.phase(), Phase::Land, "over the start: it lands");
        // Higher than that already: it keeps its height and flies back at once.
        let mut high = FlightSequence::new(FlightParams {
            ground_start: false,
            ..params()
        });
        high.step(&at(0.0, 5.0, 0.0), &f, 0.0, false, 7.0, 0.01);
        let mut above = at(1.0, 9.0, 0.0);
        above.p.x += 10.0;
        high.command(Command::ReturnToLaunch, &above).unwrap();
        let Guide::Follow { field, .. } = high.step(&above, &f, 0.0, false, 7.0, 0.01) else {
            panic!()
        };
        assert!((field.f.norm() - RETURN_SPEED).abs() < 1e-12 && field.f.z == 0.0);
        let mut t = FlightSequence::new(FlightParams {
            ground_start: false,
            ..params()
        });
        t.step(&at(0.0, 5.0, 0.0), &f, 0.0, true, 7.0, 0.01);
        assert_eq!(t.phase(), Phase::Land);
    }

    #[test]
    fn phase_codes_read_back_and_no_sequence_flies() {
        for p in Phase::ALL {
            assert_eq!(Phase::from_code(p.code()), Some(p));
        }
        assert!(motors_on(NO_SEQUENCE));
        assert!(!motors_on(Phase::Armed.code()) && motors_on(Phase::Land.code()));
    }
}
