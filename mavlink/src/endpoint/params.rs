//! The parameter service, as PX4 answers it: the live parameters of `igc::tuning` by name and
//! index ([`Params`]), their sets checked against the scenario's rules and answered when the
//! plant's slot has put them in force.
//!
//! `PARAM_REQUEST_LIST` and `PARAM_REQUEST_READ` (by name or index) answer `PARAM_VALUE`.
//! `PARAM_SET` changes the running set (`igc::tuning`): a value the scenario's rules refuse is
//! answered at once with the unchanged value and a `STATUSTEXT` naming the rule; an accepted one
//! goes to the plant's slot ([`Endpoint::outbox`]), and the `PARAM_VALUE` with the new value
//! follows when the change is in force ([`Endpoint::on_params`]), with a `STATUSTEXT` giving the
//! plant time it is in force from. Any change (a scenario's script too) is announced with a
//! `PARAM_VALUE`, as PX4 does. At most [`MAX_PENDING_SETS`] sets are on their way; one beyond is
//! refused at once (`busy`). A set not back within [`PARAM_SET_TIMEOUT_NS`] (the flight is over)
//! is answered with the value in force; one whose change went unseen (a gap in `igc/params`)
//! likewise, once a later one comes back. A `param_type` other than REAL32 (every parameter here
//! is one) is refused as PX4 refuses a type mismatch, also a type the dialect does not define
//! ([`Incoming::UnknownParamType`]). `PARAM_EXT_REQUEST_LIST` / `_READ` answer
//! `PARAM_EXT_VALUE`; `PARAM_EXT_SET` is refused with `PARAM_EXT_ACK` `VALUE_UNSUPPORTED`.
//! Unknown names and indices: a `STATUSTEXT`, no `PARAM_VALUE`. Every `STATUSTEXT` fits its
//! 50 bytes in ASCII, numbers in `%g` notation ([`crate::text`]).

use super::{Answer, Endpoint, Now};
#[cfg(doc)]
use crate::frame::Incoming;
use crate::text;
use igc::msg::{ParamRequestMsg, ParamsMsg};
use igc::scenario::Scenario;
use igc::tuning::{self, Param, ParamSet};
use mav::MavMessage;
use mavlink::dialects::common as mav;

impl Endpoint {
    /// The answers to a parameter request (`PARAM_*`, `PARAM_EXT_*`); `None`: not one.
    pub(super) fn param_request(&mut self, msg: &MavMessage, now: &Now) -> Option<Vec<Answer>> {
        Some(match msg {
            MavMessage::PARAM_REQUEST_LIST(_) => {
                self.counters.param_reads += 1;
                (0..self.params.len())
                    .filter_map(|i| self.params.value(i))
                    .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
                    .collect()
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                self.counters.param_reads += 1;
                self.param_read(&m.param_id, m.param_index, |e, i| {
                    e.params
                        .value(i)
                        .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
                })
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
                self.param_read(&m.param_id, m.param_index, |e, i| e.param_ext_value(i))
            }
            MavMessage::PARAM_EXT_SET(m) => {
                self.counters.param_ext_requests += 1;
                let id: [u8; 16] = m.param_id.into();
                self.param_ext_refused(&id, "PARAM_EXT_SET")
            }
            _ => return None,
        })
    }

    /// A read by index (`param_index >= 0`) or else by name: `value` of the parameter, or a
    /// `STATUSTEXT` naming the index or name that is not there.
    fn param_read(
        &self,
        param_id: &[u8; 16],
        param_index: i16,
        value: impl Fn(&Self, usize) -> Option<Answer>,
    ) -> Vec<Answer> {
        use mav::MavSeverity as S;
        let name = param_name(param_id);
        let index = if param_index >= 0 {
            Some(param_index as usize).filter(|&i| i < self.params.len())
        } else {
            self.params.index_of(&name)
        };
        match index.and_then(|i| value(self, i)) {
            Some(v) => vec![v],
            None if param_index >= 0 => vec![Self::statustext(
                S::MAV_SEVERITY_WARNING,
                &format!("param index {param_index} out of range"),
            )],
            None => vec![Self::statustext(
                S::MAV_SEVERITY_WARNING,
                &format!("unknown param {name}"),
            )],
        }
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
    /// The parameters of the scenario as flown.
    pub fn from_scenario(sc: &Scenario) -> Params {
        Params::from_set(&ParamSet::from_scenario(sc))
    }

    /// The parameters of a running set.
    pub fn from_set(set: &ParamSet) -> Params {
        Params {
            entries: set.iter().map(|(p, v)| (p, v as f32)).collect(),
        }
    }

    /// How many there are (`param_count`).
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// No parameters at all.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// `(name, value)` in index order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, f32)> + '_ {
        self.entries.iter().map(|(p, v)| (p.name(), *v))
    }

    /// The index of the parameter `name`.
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
pub(super) struct PendingSet {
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

impl Endpoint {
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
            self.answer_lost(i);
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

    /// The first `n` sets on their way, sent before the one whose change just came: their
    /// changes went unseen (the slot takes sets in order), so they are answered with the
    /// value in force (kept in `lost_answers` for the change's answers).
    fn answer_lost(&mut self, n: usize) {
        for lost in self.pending.drain(..n).collect::<Vec<_>>() {
            self.counters.param_sets_answer_lost += 1;
            let name = lost.param.name();
            let mut out: Vec<Answer> = self.param_value(lost.param).into_iter().collect();
            out.push(Self::statustext(
                mav::MavSeverity::MAV_SEVERITY_WARNING,
                &text::fit(
                    &[format!("{name}: answer lost; this is the value in force")],
                    &format!("{name}: answer lost"),
                ),
            ));
            self.answered_later(&lost, &out);
            self.lost_answers.extend(out);
        }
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
    pub(super) fn unknown_param_type(
        &mut self,
        ext: bool,
        param_id: &[u8; 16],
        t: u8,
    ) -> Vec<Answer> {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::endpoint::testing::*;
    use crate::frame::{FrameReader, Framing, Incoming};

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
        tuning.request(r.request());
        let m = tuning.due(3.25);
        let a = e.on_params(&ParamsMsg::from(&m[0]));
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
            tuning.request(r.request());
        }
        for m in tuning.due(1.0) {
            count(&e.on_params(&ParamsMsg::from(&m)));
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
        let mut changed = ParamsMsg::from(&m[0]);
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
            tuning.request(r.request());
        }
        let changes: Vec<ParamsMsg> = (0..MAX_PENDING_SETS)
            .flat_map(|k| tuning.due(k as f64 * 1e-3))
            .map(|c| ParamsMsg::from(&c))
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
}
