//! Who may change the vehicle: the authorisation gate `igc-gcs` puts in front of
//! [`crate::endpoint::Endpoint::handle`] (docs/src/ground-stations.md, "Who may change the vehicle").
//!
//! Reads stay open to every sender: parameter lists and reads, `REQUEST_MESSAGE` and the other
//! request commands, mission lists, FTP (there are no files; every write is refused by the
//! endpoint), time sync. Their answers say what the telemetry already tells anyone on the link.
//! A message that would change the vehicle ([`change_of`]) is authorised only when
//!
//! 1. it comes from the configured ground station: system id [`GcsConfig::system_id`] and, when
//!    set, component id [`GcsConfig::component_id`];
//! 2. with signing on, it is signed with the key, and its timestamp is fresh for its stream
//!    ([`crate::signing::Signing::check`]);
//! 3. it comes from the address the ground station was first heard from: the first frame of any
//!    kind with the ground station's ids (with signing on: a validly signed one) binds the
//!    address; a TCP or serial link has one peer and no address.
//!
//! Everything else is refused: not applied, answered with the protocol's refusal
//! ([`Gate::refusal`]), and counted per reason ([`GateCounters`]). A command id the dialect does not
//! know cannot be applied by the endpoint; it passes, and is answered `UNSUPPORTED` as before.

use crate::endpoint::params::{param_name, Params};
use crate::endpoint::{Answer, COMPONENT};
use crate::frame::Frame;
use crate::frame::Incoming;
use crate::signing::{Check, Signing};
use mavlink::dialects::common as mav;
use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
use serde::Serialize;
use std::net::SocketAddr;

/// The ground station allowed to change the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GcsConfig {
    /// Its system id.
    pub system_id: u8,
    /// `None`: any component of that system.
    pub component_id: Option<u8>,
}

/// Why a change was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// From another system id than the ground station's.
    System,
    /// From the ground station's system, another component.
    Component,
    /// Signing on: not signed.
    Unsigned,
    /// Signing on: signed, not with the key.
    BadSignature,
    /// Signing on: a timestamp its stream has already passed.
    Replayed,
    /// Signing on: a new stream more than a minute behind the vehicle's timestamp.
    TooOld,
    /// From another address than the one the ground station was first heard from.
    Address,
}

impl Refusal {
    /// A few words for a `STATUSTEXT` (which holds 50 characters).
    pub fn text(&self, cfg: &GcsConfig) -> String {
        match self {
            Refusal::System => format!("not GCS sysid {}", cfg.system_id),
            Refusal::Component => format!("not GCS compid {}", cfg.component_id.unwrap_or(0)),
            Refusal::Unsigned => "unsigned".into(),
            Refusal::BadSignature => "bad signature".into(),
            Refusal::Replayed => "replayed".into(),
            Refusal::TooOld => "stale signature".into(),
            Refusal::Address => "not the GCS address".into(),
        }
    }
}

/// The gate's verdict on one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Asks nothing that changes the vehicle (or is not for it): handled as always.
    Open,
    /// A change from the ground station: goes on to the endpoint.
    Authorised,
    /// A change refused: answered with [`Gate::refusal`], never given to the endpoint.
    Refused(Refusal),
}

/// What the gate saw, for the exit report (`gcs.json`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct GateCounters {
    /// Messages for this vehicle that would change it.
    pub changes: u64,
    /// Changes authorised (from the ground station, signed when signing is on).
    pub authorised: u64,
    /// Changes refused: from another system id.
    pub refused_system: u64,
    /// Refused: from another component id.
    pub refused_component: u64,
    /// Refused: not signed while signing is on.
    pub refused_unsigned: u64,
    /// Refused: signed with another key, or altered.
    pub refused_bad_signature: u64,
    /// Refused: a signature timestamp not above its stream's last.
    pub refused_replayed: u64,
    /// Refused: a new stream more than a minute behind the vehicle's timestamp.
    pub refused_too_old: u64,
    /// Refused: from another address than the one the ground station is bound to.
    pub refused_address: u64,
    /// With signing on, frames of any kind by their signature.
    pub signed_valid: u64,
    /// With signing on: frames whose signature is not valid.
    pub signed_invalid: u64,
    /// With signing on: frames not signed.
    pub unsigned_frames: u64,
}

impl GateCounters {
    /// Changes refused, for any reason.
    pub fn refused(&self) -> u64 {
        self.refused_system
            + self.refused_component
            + self.refused_unsigned
            + self.refused_bad_signature
            + self.refused_replayed
            + self.refused_too_old
            + self.refused_address
    }
}

/// The gate: the configured ground station, the address it is bound to, the counters.
#[derive(Debug, Clone)]
pub struct Gate {
    /// The ground station allowed to change the vehicle.
    pub config: GcsConfig,
    /// This vehicle's system id (what a change must be addressed to, or 0).
    pub vehicle_system_id: u8,
    /// `Some(address)` once the ground station has been heard (`Some(None)` on a link
    /// without addresses).
    bound: Option<Option<SocketAddr>>,
    /// What it saw.
    pub counters: GateCounters,
}

/// The command ids that only ask for something (answered to anyone): the requests ground
/// stations send on connecting.
#[allow(deprecated)] // superseded requests ground stations still send
fn is_request(cmd: mav::MavCmd) -> bool {
    use mav::MavCmd as C;
    matches!(
        cmd,
        C::MAV_CMD_REQUEST_MESSAGE
            | C::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
            | C::MAV_CMD_GET_HOME_POSITION
            | C::MAV_CMD_GET_MESSAGE_INTERVAL
            | C::MAV_CMD_REQUEST_PROTOCOL_VERSION
            | C::MAV_CMD_REQUEST_FLIGHT_INFORMATION
            | C::MAV_CMD_REQUEST_CAMERA_INFORMATION
            | C::MAV_CMD_REQUEST_CAMERA_SETTINGS
            | C::MAV_CMD_REQUEST_STORAGE_INFORMATION
            | C::MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS
    )
}

/// When `incoming` would change the vehicle: its target `(system, component)`. Changes are
/// `PARAM_SET` and `PARAM_EXT_SET`, every `COMMAND_LONG` / `COMMAND_INT` but the requests
/// (`is_request`), `SET_MODE`, mission uploads and edits (`MISSION_COUNT`,
/// `MISSION_WRITE_PARTIAL_LIST`, `MISSION_ITEM(_INT)`, `MISSION_CLEAR_ALL`,
/// `MISSION_SET_CURRENT`), setpoints and overrides (`SET_POSITION_TARGET_*`,
/// `SET_ATTITUDE_TARGET`, `SET_ACTUATOR_CONTROL_TARGET`, `MANUAL_CONTROL`,
/// `RC_CHANNELS_OVERRIDE`), origin and home (`SET_GPS_GLOBAL_ORIGIN`, `SET_HOME_POSITION`) and
/// `SETUP_SIGNING` (the key comes from a file, never over the link).
#[allow(deprecated)] // superseded messages that ground stations may still send
pub fn change_of(incoming: &Incoming) -> Option<(u8, u8)> {
    let Incoming::Message(_, m) = incoming else {
        return None; // a command the dialect does not know: UNSUPPORTED, nothing to apply
    };
    let change = match m {
        MavMessage::COMMAND_LONG(c) => !is_request(c.command),
        MavMessage::COMMAND_INT(c) => !is_request(c.command),
        MavMessage::PARAM_SET(_)
        | MavMessage::PARAM_EXT_SET(_)
        | MavMessage::SET_MODE(_)
        | MavMessage::MISSION_COUNT(_)
        | MavMessage::MISSION_WRITE_PARTIAL_LIST(_)
        | MavMessage::MISSION_ITEM(_)
        | MavMessage::MISSION_ITEM_INT(_)
        | MavMessage::MISSION_CLEAR_ALL(_)
        | MavMessage::MISSION_SET_CURRENT(_)
        | MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)
        | MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_)
        | MavMessage::SET_ATTITUDE_TARGET(_)
        | MavMessage::SET_ACTUATOR_CONTROL_TARGET(_)
        | MavMessage::MANUAL_CONTROL(_)
        | MavMessage::RC_CHANNELS_OVERRIDE(_)
        | MavMessage::SET_GPS_GLOBAL_ORIGIN(_)
        | MavMessage::SET_HOME_POSITION(_)
        | MavMessage::SETUP_SIGNING(_) => true,
        _ => false,
    };
    if !change {
        return None;
    }
    // Messages with a system target only (SET_MODE, MANUAL_CONTROL, ...) are for any component.
    Some((
        m.target_system_id().unwrap_or(0),
        m.target_component_id().unwrap_or(0),
    ))
}

impl Gate {
    /// The gate of `config`'s ground station for the vehicle `vehicle_system_id`, bound to no address yet.
    pub fn new(config: GcsConfig, vehicle_system_id: u8) -> Gate {
        Gate {
            config,
            vehicle_system_id,
            bound: None,
            counters: GateCounters::default(),
        }
    }

    /// The address the ground station is bound to (`Some(None)`: heard on a link without
    /// addresses; `None`: not heard yet).
    pub fn bound(&self) -> Option<Option<SocketAddr>> {
        self.bound
    }

    fn ids_of(incoming: &Incoming) -> (u8, u8) {
        let h: &MavHeader = match incoming {
            Incoming::Message(h, _) => h,
            Incoming::UnknownCommand { header, .. } | Incoming::UnknownParamType { header, .. } => {
                header
            }
        };
        (h.system_id as u8, h.component_id)
    }

    /// The verdict on one frame that arrived from `from` (`None`: a link without addresses),
    /// with `signing` when it is on, at signing clock time `now` (10 us units since 2015). Every
    /// frame goes through here (reads too): they bind the address, and signed ones move their
    /// stream's timestamp.
    pub fn check(
        &mut self,
        frame: &Frame,
        from: Option<SocketAddr>,
        signing: Option<&mut Signing>,
        now: u64,
    ) -> Verdict {
        let signed = signing.map(|s| s.check(&frame.bytes, now));
        match signed {
            Some(Check::Valid) => self.counters.signed_valid += 1,
            Some(Check::Unsigned) => self.counters.unsigned_frames += 1,
            Some(_) => self.counters.signed_invalid += 1,
            None => {}
        }
        let (sys, comp) = Self::ids_of(&frame.incoming);
        let system_ok = sys == self.config.system_id;
        let component_ok = self.config.component_id.is_none_or(|c| c == comp);
        if self.bound.is_none()
            && system_ok
            && component_ok
            && signed.is_none_or(|c| c == Check::Valid)
        {
            self.bound = Some(from);
        }
        let Some((to_sys, to_comp)) = change_of(&frame.incoming) else {
            return Verdict::Open;
        };
        let for_us = (to_sys == 0 || to_sys == self.vehicle_system_id)
            && (to_comp == 0 || to_comp == COMPONENT);
        if !for_us {
            return Verdict::Open; // the endpoint counts it as not for this vehicle
        }
        self.counters.changes += 1;
        let refusal = if !system_ok {
            Some(Refusal::System)
        } else if !component_ok {
            Some(Refusal::Component)
        } else {
            match signed {
                Some(Check::Unsigned) => Some(Refusal::Unsigned),
                Some(Check::BadSignature) => Some(Refusal::BadSignature),
                Some(Check::Replayed) => Some(Refusal::Replayed),
                Some(Check::TooOld) => Some(Refusal::TooOld),
                Some(Check::Valid) | None if self.bound != Some(from) => Some(Refusal::Address),
                Some(Check::Valid) | None => None,
            }
        };
        let c = &mut self.counters;
        match refusal {
            None => {
                c.authorised += 1;
                Verdict::Authorised
            }
            Some(r) => {
                *match r {
                    Refusal::System => &mut c.refused_system,
                    Refusal::Component => &mut c.refused_component,
                    Refusal::Unsigned => &mut c.refused_unsigned,
                    Refusal::BadSignature => &mut c.refused_bad_signature,
                    Refusal::Replayed => &mut c.refused_replayed,
                    Refusal::TooOld => &mut c.refused_too_old,
                    Refusal::Address => &mut c.refused_address,
                } += 1;
                Verdict::Refused(r)
            }
        }
    }

    /// The answer to a refused change, as the protocol refuses it: `PARAM_SET` the unchanged
    /// `PARAM_VALUE` (from `params`, what a read would answer) and a `STATUSTEXT` with the
    /// reason; `COMMAND_LONG` / `COMMAND_INT` a `COMMAND_ACK` `DENIED` and the `STATUSTEXT`;
    /// mission edits a `MISSION_ACK` `DENIED` and the `STATUSTEXT`; the other changes (which
    /// have no answer in their protocol) nothing.
    pub fn refusal(&self, incoming: &Incoming, why: Refusal, params: &Params) -> Vec<Answer> {
        let Incoming::Message(from, m) = incoming else {
            return Vec::new();
        };
        let reason = why.text(&self.config);
        let text = |what: &str| refused_text(what, &reason);
        let ack = |command| denied_ack(command, from);
        let mission = |mission_type| mission_denied(mission_type, from);
        match m {
            MavMessage::PARAM_SET(p) => {
                let name = param_name(&p.param_id);
                let mut out: Vec<Answer> = params
                    .index_of(&name)
                    .and_then(|i| params.value(i))
                    .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
                    .into_iter()
                    .collect();
                out.push(text(&format!("set {name}")));
                out
            }
            MavMessage::PARAM_EXT_SET(p) => {
                let id: [u8; 16] = p.param_id.into();
                vec![
                    Answer::Message(MavMessage::PARAM_EXT_ACK(mav::PARAM_EXT_ACK_DATA {
                        param_id: p.param_id,
                        param_type: p.param_type,
                        param_result: mav::ParamAck::PARAM_ACK_FAILED,
                        ..Default::default()
                    })),
                    text(&format!("set {}", param_name(&id))),
                ]
            }
            MavMessage::COMMAND_LONG(c) => {
                vec![
                    ack(c.command),
                    text(&format!("command {}", c.command as u32)),
                ]
            }
            MavMessage::COMMAND_INT(c) => {
                vec![
                    ack(c.command),
                    text(&format!("command {}", c.command as u32)),
                ]
            }
            MavMessage::MISSION_COUNT(x) => vec![mission(x.mission_type), text("mission upload")],
            MavMessage::MISSION_WRITE_PARTIAL_LIST(x) => {
                vec![mission(x.mission_type), text("mission edit")]
            }
            MavMessage::MISSION_ITEM_INT(x) => vec![mission(x.mission_type), text("mission item")],
            #[allow(deprecated)]
            MavMessage::MISSION_ITEM(x) => vec![mission(x.mission_type), text("mission item")],
            MavMessage::MISSION_CLEAR_ALL(x) => {
                vec![mission(x.mission_type), text("mission clear")]
            }
            _ => Vec::new(),
        }
    }
}

/// The `STATUSTEXT` of a refused change: `{what} refused: {reason}`, cut to its 50 bytes.
fn refused_text(what: &str, reason: &str) -> Answer {
    let t: String = format!("{what} refused: {reason}")
        .chars()
        .take(50)
        .collect();
    Answer::Message(MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity: mav::MavSeverity::MAV_SEVERITY_WARNING,
        text: t.as_str().into(),
        ..Default::default()
    }))
}

/// `COMMAND_ACK` `DENIED` of `command`, to its sender.
fn denied_ack(command: mav::MavCmd, from: &MavHeader) -> Answer {
    Answer::Message(MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
        command,
        result: mav::MavResult::MAV_RESULT_DENIED,
        target_system: from.system_id as u8,
        target_component: from.component_id,
        ..Default::default()
    }))
}

/// `MISSION_ACK` `DENIED` of a mission edit, to its sender.
fn mission_denied(mission_type: mav::MavMissionType, from: &MavHeader) -> Answer {
    Answer::Message(MavMessage::MISSION_ACK(mav::MISSION_ACK_DATA {
        target_system: from.system_id as u8,
        target_component: from.component_id,
        mavtype: mav::MavMissionResult::MAV_MISSION_DENIED,
        mission_type,
        ..Default::default()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoint::{Endpoint, Now};
    use crate::frame::{FrameReader, Framing};
    use crate::signing::Key;
    use igc::scenario::Scenario;

    fn scenario() -> Scenario {
        igc::testing::shipped("paper-simulink")
    }

    fn addr(port: u16) -> Option<SocketAddr> {
        Some(SocketAddr::from(([127, 0, 0, 1], port)))
    }

    fn param_set(value: f32) -> MavMessage {
        MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: "k_v".into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    fn command(cmd: mav::MavCmd) -> MavMessage {
        MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
            command: cmd,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    /// The frame `sys/comp` sends, signed with `signing` at `ts` when given.
    fn frame(sys: u8, comp: u8, m: &MavMessage, signing: Option<(&mut Signing, u64)>) -> Frame {
        let mut bytes = crate::frame::encode(sys, comp, 0, m);
        if let Some((s, ts)) = signing {
            s.sign(&mut bytes, ts);
        }
        let mut r = FrameReader::new(Framing::Datagrams);
        let mut f = r.push_frames(&bytes);
        assert_eq!(f.len(), 1, "{:?}", r.counters);
        f.remove(0)
    }

    const QGC: GcsConfig = GcsConfig {
        system_id: 255,
        component_id: Some(190),
    };

    #[test]
    fn only_the_ground_stations_ids_from_its_first_address_may_change_the_vehicle() {
        let mut g = Gate::new(QGC, 1);
        let set = param_set(2.0);
        // Reads are open to anyone, from anywhere; they bind nothing for other ids.
        let read = MavMessage::PARAM_REQUEST_LIST(mav::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        assert_eq!(
            g.check(&frame(250, 190, &read, None), addr(9), None, 0),
            Verdict::Open
        );
        assert_eq!(g.bound(), None);
        let req = command(mav::MavCmd::MAV_CMD_REQUEST_MESSAGE);
        assert_eq!(
            g.check(&frame(7, 7, &req, None), addr(9), None, 0),
            Verdict::Open
        );
        // Changes from other ids.
        assert_eq!(
            g.check(&frame(250, 190, &set, None), addr(5), None, 0),
            Verdict::Refused(Refusal::System)
        );
        assert_eq!(
            g.check(&frame(255, 230, &set, None), addr(5), None, 0),
            Verdict::Refused(Refusal::Component)
        );
        // The ground station's heartbeat binds its address; its changes pass from there only.
        let hb = MavMessage::HEARTBEAT(Default::default());
        assert_eq!(
            g.check(&frame(255, 190, &hb, None), addr(5), None, 0),
            Verdict::Open
        );
        assert_eq!(g.bound(), Some(addr(5)));
        assert_eq!(
            g.check(&frame(255, 190, &set, None), addr(5), None, 0),
            Verdict::Authorised
        );
        let arm = command(mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
        assert_eq!(
            g.check(&frame(255, 190, &arm, None), addr(6), None, 0),
            Verdict::Refused(Refusal::Address)
        );
        assert_eq!(
            g.check(&frame(255, 190, &arm, None), addr(5), None, 0),
            Verdict::Authorised
        );
        // A change for another vehicle is not the gate's (the endpoint ignores it).
        let mut other = param_set(2.0);
        if let MavMessage::PARAM_SET(p) = &mut other {
            p.target_system = 2;
        }
        assert_eq!(
            g.check(&frame(250, 190, &other, None), addr(7), None, 0),
            Verdict::Open
        );
        let c = g.counters;
        assert_eq!((c.changes, c.authorised, c.refused()), (5, 2, 3));
        assert_eq!(
            (c.refused_system, c.refused_component, c.refused_address),
            (1, 1, 1)
        );
        // Any component of the system, when none is configured.
        let mut any = Gate::new(
            GcsConfig {
                system_id: 255,
                component_id: None,
            },
            1,
        );
        assert_eq!(
            any.check(&frame(255, 230, &set, None), None, None, 0),
            Verdict::Authorised
        );
        assert_eq!(
            any.check(&frame(255, 190, &set, None), None, None, 0),
            Verdict::Authorised
        );
    }

    #[test]
    fn with_signing_only_fresh_frames_signed_with_the_key_change_the_vehicle() {
        let key = Key::from_passphrase("correct horse");
        let mut vehicle = Signing::new(key.clone(), 0);
        let mut gcs = Signing::new(key, 1);
        let mut intruder = Signing::new(Key::from_passphrase("guess"), 1);
        let now = 500_000_000_000;
        let mut g = Gate::new(QGC, 1);
        let set = param_set(2.0);
        // Unsigned from the right ids and address: neither binds nor passes.
        let f = frame(255, 190, &set, None);
        assert_eq!(
            g.check(&f, addr(5), Some(&mut vehicle), now),
            Verdict::Refused(Refusal::Unsigned)
        );
        assert_eq!(g.bound(), None);
        let f = frame(255, 190, &set, Some((&mut intruder, now)));
        assert_eq!(
            g.check(&f, addr(5), Some(&mut vehicle), now),
            Verdict::Refused(Refusal::BadSignature)
        );
        let good = frame(255, 190, &set, Some((&mut gcs, now)));
        assert_eq!(
            g.check(&good, addr(5), Some(&mut vehicle), now),
            Verdict::Authorised
        );
        assert_eq!(g.bound(), Some(addr(5)));
        // The same frame again (a replay), and an old new stream.
        assert_eq!(
            g.check(&good, addr(5), Some(&mut vehicle), now + 1),
            Verdict::Refused(Refusal::Replayed)
        );
        let mut old_link = Signing::new(Key::from_passphrase("correct horse"), 2);
        let stale = frame(
            255,
            190,
            &set,
            Some((&mut old_link, now - crate::signing::ONE_MINUTE - 1)),
        );
        assert_eq!(
            g.check(&stale, addr(5), Some(&mut vehicle), now),
            Verdict::Refused(Refusal::TooOld)
        );
        // Signed right, from another address.
        let moved = frame(255, 190, &set, Some((&mut gcs, now + 2)));
        assert_eq!(
            g.check(&moved, addr(6), Some(&mut vehicle), now + 2),
            Verdict::Refused(Refusal::Address)
        );
        // A reader without the key still reads.
        let read = MavMessage::PARAM_REQUEST_LIST(mav::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        assert_eq!(
            g.check(
                &frame(250, 190, &read, None),
                addr(9),
                Some(&mut vehicle),
                now
            ),
            Verdict::Open
        );
        let c = g.counters;
        assert_eq!(
            (
                c.refused_unsigned,
                c.refused_bad_signature,
                c.refused_replayed,
                c.refused_too_old,
                c.refused_address,
                c.authorised
            ),
            (1, 1, 1, 1, 1, 1)
        );
        assert_eq!(
            (c.signed_valid, c.signed_invalid, c.unsigned_frames),
            (2, 3, 2)
        );
    }

    #[test]
    fn a_refused_change_is_answered_as_the_protocol_refuses_and_changes_nothing() {
        let mut e = Endpoint::new(&scenario());
        let g = Gate::new(QGC, 1);
        let from = MavHeader {
            system_id: 250u8.into(),
            component_id: 190,
            sequence: 0,
        };
        let k_v = e.params.value(e.params.index_of("k_v").unwrap()).unwrap();
        let a = g.refusal(
            &Incoming::Message(from, param_set(99.0)),
            Refusal::System,
            &e.params,
        );
        match (&a[0], &a[1]) {
            (
                Answer::Message(MavMessage::PARAM_VALUE(v)),
                Answer::Message(MavMessage::STATUSTEXT(t)),
            ) => {
                assert_eq!(v, &k_v);
                let text = String::from_utf8_lossy(&t.text.to_vec()).into_owned();
                assert!(
                    text.starts_with("set k_v refused: not GCS sysid 255"),
                    "{text}"
                );
            }
            _ => panic!("{a:?}"),
        }
        let a = g.refusal(
            &Incoming::Message(from, command(mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)),
            Refusal::Unsigned,
            &e.params,
        );
        let Answer::Message(MavMessage::COMMAND_ACK(ack)) = &a[0] else {
            panic!("{a:?}")
        };
        assert_eq!(ack.result, mav::MavResult::MAV_RESULT_DENIED);
        assert_eq!((ack.target_system, ack.target_component), (250, 190));
        let upload = MavMessage::MISSION_COUNT(mav::MISSION_COUNT_DATA {
            count: 2,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let a = g.refusal(
            &Incoming::Message(from, upload),
            Refusal::Address,
            &e.params,
        );
        assert!(matches!(&a[0], Answer::Message(MavMessage::MISSION_ACK(m))
            if m.mavtype == mav::MavMissionResult::MAV_MISSION_DENIED));
        // The endpoint never saw the refused set: a read answers the scenario's value.
        let read = Incoming::Message(
            from,
            MavMessage::PARAM_REQUEST_READ(mav::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: 1,
                target_component: 1,
                param_id: "k_v".into(),
            }),
        );
        let a = e.handle(&read, &Now::default());
        assert_eq!(a[0], Answer::Message(MavMessage::PARAM_VALUE(k_v)));
    }
}
