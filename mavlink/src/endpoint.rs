//! The ground-station endpoint (`igc-gcs`): what the stack tells a ground station and how it
//! answers the microservices a ground station uses (heartbeat and mode, commands, parameters,
//! missions, FTP, time sync), as PX4 answers them. Pure: messages in, messages out; the process
//! does the I/O and never waits for a ground station. By concern:
//!
//! - [`modes`]: the PX4 mode of what the stack does (`HEARTBEAT`), `STATUSTEXT` and
//!   `NAMED_VALUE_INT`;
//! - [`telemetry`]: state, health, home and version messages, and those a `REQUEST_MESSAGE`
//!   serves;
//! - [`params`]: the parameter service;
//! - [`ftp`]: the FTP answers;
//! - here: [`Endpoint`], which takes each request apart and answers commands, missions and time
//!   sync. The frames themselves are read and written by [`crate::frame`].
//!
//! # What is answered
//!
//! Messages for another system, or for a component other than 1 (the autopilot) or 0 (all), are
//! not for this vehicle and get no answer (PX4 does the same). What would change the vehicle
//! reaches [`Endpoint::handle`] only from the configured ground station: `igc-gcs` puts
//! [`crate::gate`] in front of it.
//!
//! - `COMMAND_LONG` / `COMMAND_INT`: a `COMMAND_ACK` for every one, also for command ids the
//!   dialect does not know ([`crate::frame::command_ack_frame`]). Accepted: `REQUEST_MESSAGE`
//!   (512) of the messages in [`telemetry::SERVED`], `REQUEST_AUTOPILOT_CAPABILITIES` (520) and
//!   `GET_HOME_POSITION` (410), both superseded by `REQUEST_MESSAGE` but still sent by ground
//!   stations: the ACK, then the message. `REQUEST_MESSAGE` of a state-based message before the
//!   first state: `TEMPORARILY_REJECTED`. With `[flight]` (`igc::flight`), the flight's
//!   commands: `COMPONENT_ARM_DISARM` (400; param1 1 arm, 0 disarm, param2 21196 forces it in
//!   the air), `NAV_TAKEOFF` (22; param7 the altitude above mean sea level, as PX4 takes it,
//!   `COMMAND_INT`'s z also above home in a `GLOBAL_RELATIVE_ALT` frame: the climb to that
//!   altitude, `home.alt_m` being the local frame's origin as `HOME_POSITION` reports it; NaN, as
//!   MAVSDK sends, to `flight.takeoff_altitude_m`; below [`igc::flight::MIN_TAKEOFF_HEIGHT_M`]
//!   above the ground, or infinite: `DENIED`),
//!   `NAV_LAND` (21, where it is) and `NAV_RETURN_TO_LAUNCH` (20): checked by PX4's rules
//!   against the phase the latest setpoint carries (`DENIED` and a `STATUSTEXT` why;
//!   `TEMPORARILY_REJECTED` before the first setpoint), then `ACCEPTED` and sent to the plant's
//!   slot as the live parameter `command`, as a `PARAM_SET` is. Everything else: `UNSUPPORTED`
//!   (no mode changes, no message rates; no flight commands without `[flight]`).
//! - Parameters: [`params`].
//! - Missions (any `mission_type`): `MISSION_REQUEST_LIST` answers `MISSION_COUNT` 0;
//!   `MISSION_COUNT` (an upload) `MISSION_ACK` `DENIED`; `MISSION_CLEAR_ALL` `MISSION_ACK`
//!   `ACCEPTED` (there is nothing to clear); `MISSION_REQUEST(_INT)` `MISSION_ACK`
//!   `INVALID_SEQUENCE` (there are no items).
//! - FTP: [`ftp`].
//! - `TIMESYNC` requests (`tc1 = 0`): answered with this process's clock (ns since it started).

pub mod ftp;
pub mod modes;
pub mod params;
pub mod telemetry;

use crate::frame::{self, Incoming};
use crate::hil::Home;
use igc::msg::ParamRequestMsg;
use igc::plant::PlantState;
use igc::scenario::Scenario;
use mav::MavMessage;
use mavlink::dialects::common as mav;
use mavlink::MavHeader;
use modes::Observed;
use params::{Params, PendingSet};
use serde::Serialize;
use telemetry::{NEEDS_STATE, SERVED};

/// The autopilot's component id (`MAV_COMP_ID_AUTOPILOT1`): the endpoint's.
pub const COMPONENT: u8 = 1;

/// `COMPONENT_ARM_DISARM` param2 that forces a disarm in the air (PX4's magic number).
pub const FORCE_DISARM: f32 = 21196.0;

/// A `STATUSTEXT` `WARNING` (at most 50 characters).
fn status_line(text: &str) -> MavMessage {
    let text: String = text.chars().take(50).collect();
    MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity: mav::MavSeverity::MAV_SEVERITY_WARNING,
        text: text.as_str().into(),
        ..Default::default()
    })
}

/// Messages the endpoint sent, by kind (what a budget of `igc-gcs` then withheld is counted in
/// [`crate::inbound::LimitCounters::withheld`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Sent {
    /// Every message.
    pub total: u64,
    /// `PARAM_VALUE`s.
    pub param_value: u64,
    /// `PARAM_EXT_VALUE`s.
    pub param_ext_value: u64,
    /// `PARAM_EXT_ACK`s.
    pub param_ext_ack: u64,
    /// `STATUSTEXT`s.
    pub statustext: u64,
    /// `COMMAND_ACK`s (also the raw ones of [`Answer::UnsupportedCommand`]).
    pub command_ack: u64,
    /// `MISSION_ACK`s and `MISSION_COUNT`s.
    pub mission: u64,
    /// `FILE_TRANSFER_PROTOCOL` answers.
    pub ftp: u64,
    /// `TIMESYNC` answers.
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
pub struct EndpointCounters {
    /// Requests for this vehicle, and the requests among them that got an answer (at once,
    /// or a `PARAM_SET`'s when its change came back, its answer was found lost, or its wait
    /// ran out); a set still on its way at the end is neither.
    pub requests: u64,
    /// See `requests`.
    pub answered: u64,
    /// What was sent in answer to requests, by kind.
    pub answers: Sent,
    /// What was sent for changes no request here asked for (a script's: PX4 announces every
    /// change), by kind.
    pub announcements: Sent,
    /// Addressed to another system or component.
    pub not_for_us: u64,
    /// `COMMAND_LONG`s and `COMMAND_INT`s (also of command ids the dialect does not know).
    pub commands: u64,
    /// Commands answered `ACCEPTED` (a message they asked for followed).
    pub commands_accepted: u64,
    /// `PARAM_REQUEST_LIST`s and `PARAM_REQUEST_READ`s.
    pub param_reads: u64,
    /// `PARAM_SET`s in force (also one asking for the value in force), and refused (a rule,
    /// the type, the plant's slot).
    pub param_sets: u64,
    /// See `param_sets`.
    pub param_sets_refused: u64,
    /// Refused at once: [`params::MAX_PENDING_SETS`] sets were on their way.
    pub param_sets_busy: u64,
    /// Not back within [`params::PARAM_SET_TIMEOUT_NS`]: answered with the value in force then (a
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
    /// See `param_changes_seen`.
    pub param_changes_lost: u64,
    /// Mission protocol requests (any `mission_type`).
    pub mission_requests: u64,
    /// `FILE_TRANSFER_PROTOCOL` requests.
    pub ftp_requests: u64,
    /// `TIMESYNC` requests (`tc1 = 0`).
    pub timesyncs: u64,
    /// Heartbeats of ground stations (and other messages that ask nothing).
    pub other: u64,
}

/// What the endpoint answers with: a typed message, or a `COMMAND_ACK` the typed message
/// cannot carry.
#[allow(clippy::large_enum_variant)] // as `Incoming`
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// A message of the dialect.
    Message(MavMessage),
    /// `COMMAND_ACK` `UNSUPPORTED` of a command id the dialect does not know, to `to`
    /// ([`frame::command_ack_frame`]).
    UnsupportedCommand {
        /// The command id as it came.
        command: u16,
        /// The sender of the command.
        to: MavHeader,
    },
}

impl Answer {
    /// The MAVLink 2 frame of this answer from `system_id` (component [`COMPONENT`]) with
    /// sequence `sequence`, unsigned ([`crate::signing::Signing::sign`] signs it).
    pub fn frame(&self, system_id: u8, sequence: u8) -> Vec<u8> {
        match self {
            Answer::Message(msg) => frame::encode(system_id, COMPONENT, sequence, msg),
            Answer::UnsupportedCommand { command, to } => {
                frame::command_ack_frame(system_id, COMPONENT, sequence, *command, to)
            }
        }
    }
}

/// The ground-station endpoint: answers requests from ground stations (the module docs).
#[derive(Debug, Clone)]
pub struct Endpoint {
    /// The vehicle's system id (`hil.system_id`).
    pub system_id: u8,
    /// The parameters in force.
    pub params: Params,
    /// The scenario's home: the local frame's origin.
    pub home: Home,
    /// What it saw and did (`gcs.json` `endpoint`).
    pub counters: EndpointCounters,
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
    /// The id of the next request to the plant's slot (never 0: 0 is no request).
    next_id: u32,
    /// The number (`header.seq`) the next change on `igc/params` should have (the service
    /// keeps its history for a late subscriber: the first is 0).
    next_change_seq: u64,
}

/// What the answers to state-based requests are made of.
#[derive(Debug, Clone, Copy, Default)]
pub struct Now<'a> {
    /// What the stack is doing.
    pub observed: Observed,
    /// The latest logged state (the one the telemetry sends).
    pub state: Option<&'a PlantState>,
    /// This process's clock, ns since it started (`TIMESYNC`).
    pub clock_ns: i64,
}

impl Endpoint {
    /// The endpoint of the vehicle `sc` flies, its parameters the scenario's.
    pub fn new(sc: &Scenario) -> Endpoint {
        Endpoint {
            system_id: sc.hil.system_id,
            params: Params::from_scenario(sc),
            home: sc.home,
            counters: EndpointCounters::default(),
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

    /// Addressed to this vehicle (or to all systems) and to its autopilot (or to all
    /// components).
    fn for_us(&self, system: u8, component: u8) -> bool {
        (system == 0 || system == self.system_id) && (component == 0 || component == COMPONENT)
    }

    /// A `STATUSTEXT` of `severity`.
    fn statustext(severity: mav::MavSeverity, text: &str) -> Answer {
        Answer::Message(MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
            severity,
            text: text.into(),
            ..Default::default()
        }))
    }

    /// A `COMMAND_ACK` of `command` to `to`.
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
        [param1, param2]: [f32; 2],
        altitude: f64,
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
            C::MAV_CMD_COMPONENT_ARM_DISARM
            | C::MAV_CMD_NAV_TAKEOFF
            | C::MAV_CMD_NAV_LAND
            | C::MAV_CMD_NAV_RETURN_TO_LAUNCH
                if self.base.flight.is_some() =>
            {
                self.flight_command(cmd, [param1, param2], altitude, now)
            }
            _ => (None, R::MAV_RESULT_UNSUPPORTED),
        };
        if result == R::MAV_RESULT_ACCEPTED {
            self.counters.commands_accepted += 1;
        }
        let mut out = vec![Self::ack(cmd, result, from)];
        out.extend(msg.map(Answer::Message));
        out
    }

    /// A flight command (`[flight]`): PX4's rules on the phase the latest setpoint carried, then
    /// the live parameter `command` to the plant's slot. The `STATUSTEXT` says why one is denied.
    /// `altitude`: a take-off's, m above mean sea level (NaN: `takeoff_altitude_m`).
    fn flight_command(
        &mut self,
        cmd: mav::MavCmd,
        [param1, param2]: [f32; 2],
        altitude: f64,
        now: &Now,
    ) -> (Option<MavMessage>, mav::MavResult) {
        use igc::flight::{Command, Order, Phase};
        use mav::MavCmd as C;
        use mav::MavResult as R;
        let mut value = None;
        let command = match cmd {
            C::MAV_CMD_COMPONENT_ARM_DISARM if param1 == 1.0 => Command::Arm,
            C::MAV_CMD_COMPONENT_ARM_DISARM if param1 == 0.0 && param2 == FORCE_DISARM => {
                Command::ForceDisarm
            }
            C::MAV_CMD_COMPONENT_ARM_DISARM if param1 == 0.0 => Command::Disarm,
            C::MAV_CMD_COMPONENT_ARM_DISARM => {
                let why = "arm/disarm: param1 must be 1 (arm) or 0 (disarm)";
                return (Some(status_line(why)), R::MAV_RESULT_DENIED);
            }
            C::MAV_CMD_NAV_TAKEOFF if altitude.is_nan() => Command::Takeoff,
            C::MAV_CMD_NAV_TAKEOFF => {
                // The ground's height in the local frame, whose origin is home.
                let ground = self.base.plant.ground_m.unwrap_or(0.0);
                let height = altitude - self.home.alt_m - ground;
                let v = Order::takeoff_to(height);
                if Order::from_value(v).is_err() {
                    let why = if height.is_finite() {
                        format!(
                            "takeoff refused: {height:.1} m up, below {}",
                            igc::flight::MIN_TAKEOFF_HEIGHT_M
                        )
                    } else {
                        "takeoff refused: altitude not finite".to_string()
                    };
                    return (Some(status_line(&why)), R::MAV_RESULT_DENIED);
                }
                value = Some(v);
                Command::Takeoff
            }
            C::MAV_CMD_NAV_LAND => Command::Land,
            _ => Command::ReturnToLaunch,
        };
        let Some(phase) = Phase::from_code(now.observed.phase) else {
            return (None, R::MAV_RESULT_TEMPORARILY_REJECTED);
        };
        if let Err(why) = igc::flight::check(phase, command) {
            let text = format!("{} refused: {why}", command.name());
            return (Some(status_line(&text)), R::MAV_RESULT_DENIED);
        }
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        self.outbox.push(ParamRequestMsg {
            id,
            param: igc::param::Param::FlightCommand as u8,
            value: value.unwrap_or(command.code()),
            ..ParamRequestMsg::default()
        });
        (None, R::MAV_RESULT_ACCEPTED)
    }

    /// The answers to one incoming frame (empty: nothing asked of this vehicle).
    pub fn handle(&mut self, incoming: &Incoming, now: &Now) -> Vec<Answer> {
        let (from, msg) = match incoming {
            Incoming::UnknownCommand {
                header,
                command,
                target_system,
                target_component,
            } => return self.unknown_command(header, *command, *target_system, *target_component),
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
        let Some((sys, comp)) = request_target(msg) else {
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

    /// A command the dialect does not know: acked `UNSUPPORTED` when it is for this vehicle.
    fn unknown_command(
        &mut self,
        from: &MavHeader,
        command: u16,
        target_system: u8,
        target_component: u8,
    ) -> Vec<Answer> {
        if !self.for_us(target_system, target_component) {
            self.counters.not_for_us += 1;
            return Vec::new();
        }
        self.counters.requests += 1;
        self.counters.commands += 1;
        let out = vec![Answer::UnsupportedCommand { command, to: *from }];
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

    /// The answers to a request for this vehicle.
    fn answer(&mut self, from: &MavHeader, msg: &MavMessage, now: &Now) -> Vec<Answer> {
        if let Some(out) = self.param_request(msg, now) {
            return out;
        }
        match msg {
            MavMessage::COMMAND_LONG(m) => {
                let altitude = f64::from(m.param7);
                self.command(m.command, [m.param1, m.param2], altitude, from, now)
            }
            MavMessage::COMMAND_INT(m) => {
                use mav::MavFrame as F;
                #[allow(deprecated)] // the superseded frame, which ground stations still send
                let above_home = matches!(
                    m.frame,
                    F::MAV_FRAME_GLOBAL_RELATIVE_ALT | F::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                );
                let altitude = f64::from(m.z) + if above_home { self.home.alt_m } else { 0.0 };
                self.command(m.command, [m.param1, m.param2], altitude, from, now)
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(m) => vec![self.ftp(from, m)],
            MavMessage::TIMESYNC(m) => {
                self.counters.timesyncs += 1;
                vec![Answer::Message(MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
                    tc1: now.clock_ns,
                    ts1: m.ts1,
                    target_system: from.system_id as u8,
                    target_component: from.component_id,
                }))]
            }
            _ => match mission_answer(from, msg) {
                Some(a) => {
                    self.counters.mission_requests += 1;
                    vec![a]
                }
                None => Vec::new(),
            },
        }
    }
}

/// The `(system, component)` a request is addressed to; `None`: the message asks nothing
/// (a heartbeat, telemetry, a `TIMESYNC` answer).
#[allow(deprecated)] // MISSION_REQUEST: old ground stations still send it
fn request_target(msg: &MavMessage) -> Option<(u8, u8)> {
    match msg {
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
    }
}

/// The answer to a mission request, addressed to its sender: there are no missions (the module
/// docs); `None`: not a mission request.
#[allow(deprecated)] // MISSION_REQUEST
fn mission_answer(from: &MavHeader, msg: &MavMessage) -> Option<Answer> {
    use mav::MavMissionResult as R;
    let ack = |mission_type, result| {
        Answer::Message(MavMessage::MISSION_ACK(mav::MISSION_ACK_DATA {
            target_system: from.system_id as u8,
            target_component: from.component_id,
            mavtype: result,
            mission_type,
            ..Default::default()
        }))
    };
    Some(match msg {
        MavMessage::MISSION_REQUEST_LIST(m) => {
            Answer::Message(MavMessage::MISSION_COUNT(mav::MISSION_COUNT_DATA {
                count: 0,
                target_system: from.system_id as u8,
                target_component: from.component_id,
                mission_type: m.mission_type,
                ..Default::default()
            }))
        }
        MavMessage::MISSION_COUNT(m) => ack(m.mission_type, R::MAV_MISSION_DENIED),
        MavMessage::MISSION_CLEAR_ALL(m) => ack(m.mission_type, R::MAV_MISSION_ACCEPTED),
        MavMessage::MISSION_REQUEST_INT(m) => ack(m.mission_type, R::MAV_MISSION_INVALID_SEQUENCE),
        MavMessage::MISSION_REQUEST(m) => ack(m.mission_type, R::MAV_MISSION_INVALID_SEQUENCE),
        _ => return None,
    })
}

/// Helpers of this module's tests and its children's.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;

    pub fn scenario() -> Scenario {
        igc::testing::shipped("paper-simulink")
    }

    pub fn header(sys: u8, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys.into(),
            component_id: comp,
            sequence: 0,
        }
    }

    pub fn endpoint() -> Endpoint {
        Endpoint::new(&scenario())
    }

    pub fn msgs(a: &[Answer]) -> Vec<&MavMessage> {
        a.iter()
            .filter_map(|a| match a {
                Answer::Message(m) => Some(m),
                _ => None,
            })
            .collect()
    }

    pub fn texts(a: &[Answer]) -> Vec<String> {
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
    pub fn frame(id: u32, payload: &[u8]) -> Vec<u8> {
        let mut p = payload.to_vec();
        while p.len() > 1 && p.last() == Some(&0) {
            p.pop();
        }
        let i = id.to_le_bytes();
        let mut f = vec![
            frame::STX_V2,
            p.len() as u8,
            0,
            0,
            9,
            255,
            190,
            i[0],
            i[1],
            i[2],
        ];
        f.extend(&p);
        f.extend([0, 0]);
        frame::write_checksum(&mut f);
        f
    }
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;
    use crate::frame::{FrameReader, Framing};
    use nalgebra::{UnitQuaternion, Vector3};
    use telemetry::sw_version;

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

    /// `NAV_TAKEOFF` to `param7` (m above mean sea level; NaN: the default).
    fn takeoff_at(param7: f32) -> Incoming {
        let mut m = long(mav::MavCmd::MAV_CMD_NAV_TAKEOFF, 0.0);
        if let Incoming::Message(_, MavMessage::COMMAND_LONG(c)) = &mut m {
            c.param7 = param7;
        }
        m
    }

    /// `NAV_TAKEOFF`'s param7 is the altitude above mean sea level (PX4's): home's altitude (the
    /// origin, as `HOME_POSITION` says) plus 5 m climbs to z = 5 m, 17 m above this ground; NaN
    /// (MAVSDK's) to `takeoff_altitude_m` (code 2); too low, or infinite, is denied and why.
    #[test]
    fn a_takeoffs_param7_is_its_altitude_above_mean_sea_level_and_nan_the_default() {
        use igc::flight::{Order, Phase};
        use mav::MavResult as R;
        let sc = igc::testing::shipped("paper-simulink-quad-x-ground");
        assert_eq!(sc.plant.ground_m, Some(-12.0));
        let mut e = Endpoint::new(&sc);
        let armed = Now {
            observed: Observed {
                have_state: true,
                phase: Phase::Armed.code(),
                ..Observed::default()
            },
            ..Now::default()
        };
        let home_mm = telemetry::home_position(&e.home).altitude;
        let home = home_mm as f32 / 1000.0;
        let ask = |e: &mut Endpoint, m: &Incoming| {
            let a = e.handle(m, &armed);
            let values: Vec<f64> = e.outbox.drain(..).map(|r| r.value).collect();
            (result_of(&a), values, texts(&a))
        };
        let (r, values, _) = ask(&mut e, &takeoff_at(home + 5.0));
        assert_eq!((r, values.clone()), (R::MAV_RESULT_ACCEPTED, vec![-17.0]));
        let order = Order::from_value(values[0]).unwrap();
        assert_eq!(order.takeoff_height, Some(17.0));
        let (r, values, _) = ask(&mut e, &takeoff_at(f32::NAN));
        assert_eq!((r, values), (R::MAV_RESULT_ACCEPTED, vec![2.0]));
        // COMMAND_INT: z above home in a relative frame.
        let int = Incoming::Message(
            header(255, 190),
            MavMessage::COMMAND_INT(mav::COMMAND_INT_DATA {
                command: mav::MavCmd::MAV_CMD_NAV_TAKEOFF,
                frame: mav::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                z: 5.0,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }),
        );
        let (r, values, _) = ask(&mut e, &int);
        assert_eq!((r, values), (R::MAV_RESULT_ACCEPTED, vec![-17.0]));
        // 0.5 m above the ground (home 12 m above it), and infinity: denied, and why.
        for (p7, why) in [
            (home - 11.5, "takeoff refused: 0.5 m up, below 1"),
            (f32::INFINITY, "takeoff refused: altitude not finite"),
            (f32::NEG_INFINITY, "takeoff refused: altitude not finite"),
        ] {
            let (r, values, texts) = ask(&mut e, &takeoff_at(p7));
            assert_eq!(
                (r, values, texts),
                (R::MAV_RESULT_DENIED, vec![], vec![why.to_string()])
            );
        }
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

    /// What `igc-gcs` writes: a message's frame is the `mavlink` crate's own MAVLink 2
    /// encoding; the raw ACK's frame reads back as one valid frame; both, signed, keep their
    /// header and payload and check with the key.
    #[test]
    fn an_answers_frame_is_the_dialects_encoding_and_signs_to_a_valid_frame() {
        use crate::signing::{Check, Key, Signing};
        let msg = MavMessage::HEARTBEAT(modes::heartbeat(&Observed::default()));
        let mut want = Vec::new();
        let h = MavHeader {
            system_id: 7,
            component_id: COMPONENT,
            sequence: 9,
        };
        mavlink::write_v2_msg(&mut want, h, &msg).unwrap();
        let answers = [
            Answer::Message(msg),
            Answer::UnsupportedCommand {
                command: 45000,
                to: header(255, 190),
            },
        ];
        assert_eq!(answers[0].frame(7, 9), want);
        let key = Key::from_passphrase("igc");
        for a in &answers {
            let plain = a.frame(7, 9);
            let mut reader = FrameReader::new(Framing::Datagrams);
            reader.push(&plain);
            assert_eq!(
                (reader.counters.frames, reader.counters.garbage_bytes),
                (1, 0)
            );
            let mut signed = plain.clone();
            Signing::new(key.clone(), 0).sign(&mut signed, 1_000);
            let n = frame::HEADER_LEN_V2 + plain[1] as usize;
            assert_eq!((&signed[3..n], signed.len()), (&plain[3..n], n + 2 + 13));
            let mut reader = FrameReader::new(Framing::Datagrams);
            reader.push(&signed);
            assert_eq!(reader.counters.frames, 1, "{a:?}");
            let check = Signing::new(key.clone(), 1).check(&signed, 1_000);
            assert_eq!(check, Check::Valid, "{a:?}");
        }
    }

    /// With `[flight]`: ARM, TAKEOFF, LAND, RTL and DISARM are checked by PX4's rules against
    /// the phase the setpoints carry, and an accepted one goes to the plant's slot as the live
    /// parameter `command`.
    #[test]
    fn flight_commands_follow_px4s_rules_and_go_out_as_the_command_parameter() {
        use igc::flight::{Command, Phase};
        use mav::MavCmd as C;
        use mav::MavResult as R;
        let sc = igc::testing::shipped("paper-simulink-quad-x-ground");
        let mut e = Endpoint::new(&sc);
        let at = |phase: Phase| Now {
            observed: Observed {
                have_state: true,
                phase: phase.code(),
                ..Observed::default()
            },
            ..Now::default()
        };
        let before = e.handle(&long(C::MAV_CMD_COMPONENT_ARM_DISARM, 1.0), &Now::default());
        assert_eq!(result_of(&before), R::MAV_RESULT_TEMPORARILY_REJECTED);
        let denied = e.handle(&takeoff_at(f32::NAN), &at(Phase::Disarmed));
        assert_eq!(result_of(&denied), R::MAV_RESULT_DENIED);
        assert!(
            matches!(msgs(&denied)[1], MavMessage::STATUSTEXT(t) if t.text.to_str().unwrap().contains("arm first"))
        );
        assert!(e.outbox.is_empty(), "nothing sent for a refused command");
        let sent = |e: &mut Endpoint, cmd, p1, p2, phase| {
            let mut m = long(cmd, p1);
            if let Incoming::Message(_, MavMessage::COMMAND_LONG(c)) = &mut m {
                c.param2 = p2;
                c.param7 = f32::NAN;
            }
            let a = e.handle(&m, &at(phase));
            (
                result_of(&a),
                e.outbox.drain(..).map(|r| r.value).collect::<Vec<_>>(),
            )
        };
        let accepted = |codes: Vec<f64>| (R::MAV_RESULT_ACCEPTED, codes);
        let arm = C::MAV_CMD_COMPONENT_ARM_DISARM;
        assert_eq!(
            sent(&mut e, arm, 1.0, 0.0, Phase::Disarmed),
            accepted(vec![1.0])
        );
        let takeoff = C::MAV_CMD_NAV_TAKEOFF;
        assert_eq!(
            sent(&mut e, takeoff, 0.0, 0.0, Phase::Armed),
            accepted(vec![2.0])
        );
        let disarm_in_air = sent(&mut e, arm, 0.0, 0.0, Phase::Takeoff);
        assert_eq!(disarm_in_air, (R::MAV_RESULT_DENIED, vec![]));
        let forced = sent(&mut e, arm, 0.0, FORCE_DISARM, Phase::Mission);
        assert_eq!(forced, accepted(vec![Command::ForceDisarm.code()]));
        let land = C::MAV_CMD_NAV_LAND;
        assert_eq!(
            sent(&mut e, land, 0.0, 0.0, Phase::Mission),
            accepted(vec![3.0])
        );
        let rtl = C::MAV_CMD_NAV_RETURN_TO_LAUNCH;
        assert_eq!(
            sent(&mut e, rtl, 0.0, 0.0, Phase::Landed).0,
            R::MAV_RESULT_DENIED
        );
        assert_eq!(
            sent(&mut e, arm, 0.5, 0.0, Phase::Landed).0,
            R::MAV_RESULT_DENIED
        );
        let m = modes::flight_mode(&at(Phase::Takeoff).observed);
        assert_eq!((m.name, m.custom_mode), ("TAKEOFF", 4 << 16 | 2 << 24));
        let armed = mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        assert!(m.base_mode.contains(armed));
        let landed = modes::flight_mode(&at(Phase::Landed).observed);
        assert_eq!(landed.name, "READY");
        assert!(!landed.base_mode.contains(armed));
        use mav::MavLandedState as L;
        let landed_state = |p| telemetry::extended_sys_state(&at(p).observed).landed_state;
        assert_eq!(landed_state(Phase::Disarmed), L::MAV_LANDED_STATE_ON_GROUND);
        assert_eq!(landed_state(Phase::Takeoff), L::MAV_LANDED_STATE_TAKEOFF);
        assert_eq!(landed_state(Phase::Mission), L::MAV_LANDED_STATE_IN_AIR);
        assert_eq!(landed_state(Phase::Land), L::MAV_LANDED_STATE_LANDING);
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
        let f = testing::frame(76, &payload);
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
        let frame = Answer::UnsupportedCommand {
            command: 45000,
            to: *to,
        }
        .frame(1, 3);
        let mut reader = FrameReader::new(Framing::Datagrams);
        let back = reader.push(&frame);
        let c = reader.counters;
        assert_eq!((c.frames, c.garbage_bytes), (1, 0), "{back:?}");
        assert_eq!(u16::from_le_bytes([frame[10], frame[11]]), 45000);
        assert_eq!(frame[12], mav::MavResult::MAV_RESULT_UNSUPPORTED as u8);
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
        assert_eq!(ftp::answer(&req)[3], ftp::ACK);
        req[3] = 200;
        assert_eq!(ftp::answer(&req)[12], ftp::ERR_UNKNOWN_COMMAND);
        assert_eq!(e.counters.requests, e.counters.answered);
    }
}
