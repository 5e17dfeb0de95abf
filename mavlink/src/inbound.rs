//! What comes in from ground stations, in the order `igc-gcs` takes it, with budgets so that no
//! sender can make the vehicle (or `igc-gcs`) do more than a ground station would:
//!
//! 1. [`Admission`] (the link's reader thread, before anything is parsed): datagrams and bytes
//!    per source address, and for all addresses but the ground station's together; the rest is
//!    dropped and counted.
//! 2. [`FrameReader`]: frames per datagram on UDP, one buffer on a stream ([`crate::frame`]).
//! 3. Per sender (source address and system id), token buckets on what changes the vehicle
//!    (what [`crate::gate::change_of`] names), on parameter lists, and on the other requests
//!    that are answered; a message over its budget is dropped unanswered and counted, as a
//!    lossy link would lose it (ground stations retry).
//! 4. [`crate::gate`], then [`Endpoint::handle`].
//! 5. The answers, per sender and for all senders but the ground station together, in bytes:
//!    what a sender's requests bring back is bounded whatever it asks. A parameter list is
//!    streamed paced ([`Limits::list_values_per_s`], as PX4 streams it), each value read when
//!    it is sent; a list asked for again before it is done starts over (as PX4's does).
//!
//! Senders beyond [`Limits::max_senders`] share one budget, so spoofing many addresses buys
//! no more than one. All of it is pure (time is passed in) and counted ([`LimitCounters`],
//! [`AdmissionCounters`]; `gcs.json` `limits`).

use crate::endpoint::{Answer, Endpoint, Now, Sent};
use crate::frame::Incoming;
use crate::frame::SIGNATURE_LEN;
use crate::frame::{Frame, FrameReader, Framing};
use crate::gate::{change_of, Gate, GcsConfig, Verdict};
use crate::signing::Signing;
use mavlink::dialects::common::MavMessage;
use serde::Serialize;
use std::collections::HashMap;
use std::hash::Hash;
use std::net::SocketAddr;

/// A token bucket's rate: `per_s` tokens a second, at most `burst` saved up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rate {
    /// Tokens a second.
    pub per_s: f64,
    /// Tokens saved up at most (and at first).
    pub burst: f64,
}

/// A token bucket, full when made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bucket {
    tokens: f64,
    at_ns: i64,
}

impl Bucket {
    /// A bucket holding `rate.burst` tokens at `now_ns`.
    pub fn full(rate: Rate, now_ns: i64) -> Bucket {
        Bucket {
            tokens: rate.burst,
            at_ns: now_ns,
        }
    }

    fn refill(&mut self, rate: Rate, now_ns: i64) {
        if now_ns > self.at_ns {
            let dt_s = (now_ns - self.at_ns) as f64 * 1e-9;
            self.tokens = (self.tokens + dt_s * rate.per_s).min(rate.burst);
            self.at_ns = now_ns;
        }
    }

    /// Whether `cost` tokens are there now.
    pub fn has(&mut self, rate: Rate, cost: f64, now_ns: i64) -> bool {
        self.refill(rate, now_ns);
        self.tokens >= cost
    }

    /// Takes `cost` tokens if they are there; false (nothing taken): over the rate.
    pub fn take(&mut self, rate: Rate, cost: f64, now_ns: i64) -> bool {
        let ok = self.has(rate, cost, now_ns);
        if ok {
            self.tokens -= cost;
        }
        ok
    }
}

/// The budgets. [`Limits::default`] lets a ground station do what QGroundControl, MAVProxy and
/// MAVSDK do (the whole parameter list at start, a handful of changes a second, a parameter
/// file's worth at once) with room to spare.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Datagrams and bytes per source address (the reader drops the rest before parsing).
    pub datagrams: Rate,
    /// Bytes per source address.
    pub bytes: Rate,
    /// Datagrams and bytes of all addresses but the ground station's, together.
    pub others_datagrams: Rate,
    /// Bytes of all addresses but the ground station's, together.
    pub others_bytes: Rate,
    /// Per sender (address, system id): messages that would change the vehicle.
    pub changes: Rate,
    /// Per sender: parameter lists (`PARAM_REQUEST_LIST`, `PARAM_EXT_REQUEST_LIST`).
    pub lists: Rate,
    /// Per sender: the other requests that are answered.
    pub reads: Rate,
    /// Bytes of answers per sender, and to all senders but the ground station together.
    pub answer_bytes: Rate,
    /// Bytes of answers to all senders but the ground station, together.
    pub others_answer_bytes: Rate,
    /// `PARAM_VALUE`s of a parameter list sent per second.
    pub list_values_per_s: f64,
    /// Senders with budgets of their own; those beyond share one.
    pub max_senders: usize,
}

impl Default for Limits {
    fn default() -> Limits {
        let rate = |per_s: f64, burst: f64| Rate { per_s, burst };
        Limits {
            datagrams: rate(500.0, 500.0),
            bytes: rate(128.0 * 1024.0, 128.0 * 1024.0),
            others_datagrams: rate(2000.0, 2000.0),
            others_bytes: rate(512.0 * 1024.0, 512.0 * 1024.0),
            // Each change costs the plant's slot a step (a scenario checked, every loop retuned).
            changes: rate(5.0, 20.0),
            lists: rate(1.0, 3.0),
            reads: rate(50.0, 100.0),
            answer_bytes: rate(64.0 * 1024.0, 64.0 * 1024.0),
            others_answer_bytes: rate(128.0 * 1024.0, 128.0 * 1024.0),
            list_values_per_s: 500.0,
            max_senders: 256,
        }
    }
}

/// Entries of a [`Senders`] table remember when they were last used.
trait Seen {
    fn seen_ns(&self) -> i64;
}

/// Per-sender state for at most `max` senders; the others share one entry. Entries unused for
/// [`IDLE_NS`] make room for new senders.
#[derive(Debug, Clone)]
struct Senders<K, V> {
    map: HashMap<K, V>,
    shared: V,
    max: usize,
    swept_ns: i64,
}

/// How long an unused sender keeps its own budget (its buckets are full again by then).
const IDLE_NS: i64 = 60_000_000_000;

impl<K: Hash + Eq, V: Seen> Senders<K, V> {
    fn new(max: usize, shared: V) -> Senders<K, V> {
        Senders {
            map: HashMap::new(),
            shared,
            max,
            swept_ns: i64::MIN,
        }
    }

    /// The entry of `key` (made by `make` when new); `(entry, shared)`.
    fn get(&mut self, key: K, now_ns: i64, make: impl FnOnce() -> V) -> (&mut V, bool) {
        if !self.map.contains_key(&key) && self.map.len() >= self.max && now_ns > self.swept_ns {
            // At most once per 1 s: a flood of new addresses costs no sweep each.
            self.swept_ns = now_ns.saturating_add(1_000_000_000);
            self.map
                .retain(|_, v| now_ns.saturating_sub(v.seen_ns()) < IDLE_NS);
        }
        if self.map.contains_key(&key) || self.map.len() < self.max {
            (self.map.entry(key).or_insert_with(make), false)
        } else {
            (&mut self.shared, true)
        }
    }
}

/// What the reader dropped before parsing (`gcs.json` `limits.admission`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct AdmissionCounters {
    /// Datagrams the reader took from the link.
    pub datagrams: u64,
    /// Over their address's budget.
    pub dropped_sender_budget: u64,
    /// Over the budget of all addresses but the ground station's.
    pub dropped_others_budget: u64,
    /// The queue to the main loop was full.
    pub dropped_queue_full: u64,
    /// The bytes of the dropped datagrams.
    pub dropped_bytes: u64,
}

#[derive(Debug, Clone, Copy)]
struct AddressBudget {
    datagrams: Bucket,
    bytes: Bucket,
    seen_ns: i64,
}

impl Seen for AddressBudget {
    fn seen_ns(&self) -> i64 {
        self.seen_ns
    }
}

impl AddressBudget {
    fn new(datagrams: Rate, bytes: Rate, now_ns: i64) -> AddressBudget {
        AddressBudget {
            datagrams: Bucket::full(datagrams, now_ns),
            bytes: Bucket::full(bytes, now_ns),
            seen_ns: now_ns,
        }
    }

    /// One datagram of `len` bytes, if both budgets allow it.
    fn take(&mut self, datagrams: Rate, bytes: Rate, len: usize, now_ns: i64) -> bool {
        self.seen_ns = now_ns;
        let ok =
            self.datagrams.has(datagrams, 1.0, now_ns) && self.bytes.has(bytes, len as f64, now_ns);
        if ok {
            self.datagrams.take(datagrams, 1.0, now_ns);
            self.bytes.take(bytes, len as f64, now_ns);
        }
        ok
    }
}

/// The reader thread's budget on UDP datagrams, before anything is parsed.
#[derive(Debug, Clone)]
pub struct Admission {
    limits: Limits,
    per_address: Senders<SocketAddr, AddressBudget>,
    others: AddressBudget,
    /// What it dropped.
    pub counters: AdmissionCounters,
}

impl Admission {
    /// The admission of `limits` at `now_ns`, every bucket full.
    pub fn new(limits: Limits, now_ns: i64) -> Admission {
        let shared = AddressBudget::new(limits.datagrams, limits.bytes, now_ns);
        Admission {
            limits,
            per_address: Senders::new(limits.max_senders, shared),
            others: AddressBudget::new(limits.others_datagrams, limits.others_bytes, now_ns),
            counters: AdmissionCounters::default(),
        }
    }

    /// Whether a datagram of `len` bytes from `from` goes on to be parsed; `ground_station` is
    /// the address the gate has bound (not held to the budget of the others).
    pub fn admit(
        &mut self,
        from: SocketAddr,
        len: usize,
        ground_station: Option<SocketAddr>,
        now_ns: i64,
    ) -> bool {
        let l = self.limits;
        self.counters.datagrams += 1;
        let (own, _) = self.per_address.get(from, now_ns, || {
            AddressBudget::new(l.datagrams, l.bytes, now_ns)
        });
        let ok = if !own.take(l.datagrams, l.bytes, len, now_ns) {
            self.counters.dropped_sender_budget += 1;
            false
        } else if ground_station != Some(from)
            && !self
                .others
                .take(l.others_datagrams, l.others_bytes, len, now_ns)
        {
            self.counters.dropped_others_budget += 1;
            false
        } else {
            true
        };
        if !ok {
            self.counters.dropped_bytes += len as u64;
        }
        ok
    }
}

/// What the budgets dropped after parsing (`gcs.json` `limits`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LimitCounters {
    /// Messages dropped unanswered, over their sender's budget: changes, parameter lists, other
    /// requests.
    pub dropped_changes: u64,
    /// Parameter lists dropped unanswered.
    pub dropped_lists: u64,
    /// Other requests dropped unanswered.
    pub dropped_reads: u64,
    /// A parameter list asked for again before it was all sent: started over.
    pub lists_restarted: u64,
    /// `PARAM_VALUE`s of parameter lists sent.
    pub list_values_sent: u64,
    /// Answers not sent, over the answer budget of their sender or of all but the ground
    /// station, and their bytes.
    pub dropped_answers: u64,
    /// The bytes of those answers.
    pub dropped_answer_bytes: u64,
    /// Those answers by kind: the endpoint's `answers` less these is what went on the link.
    pub withheld: Sent,
    /// Frames of senders beyond [`Limits::max_senders`] (on the shared budget).
    pub shared_budget_frames: u64,
}

/// What a message costs, by the budget it is held to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cost {
    /// Would change the vehicle ([`change_of`]).
    Change,
    /// A parameter list.
    List,
    /// Another request that is answered.
    Read,
    /// Asks nothing (heartbeats, telemetry of others).
    Free,
}

/// The budget `incoming` is held to.
#[allow(deprecated)] // MISSION_REQUEST: old ground stations still send it
pub fn cost_of(incoming: &Incoming) -> Cost {
    if change_of(incoming).is_some() {
        return Cost::Change;
    }
    let Incoming::Message(_, m) = incoming else {
        return Cost::Read; // a command or parameter type the dialect does not know: refused
    };
    match m {
        MavMessage::PARAM_REQUEST_LIST(_) | MavMessage::PARAM_EXT_REQUEST_LIST(_) => Cost::List,
        MavMessage::COMMAND_LONG(_)
        | MavMessage::COMMAND_INT(_)
        | MavMessage::PARAM_REQUEST_READ(_)
        | MavMessage::PARAM_EXT_REQUEST_READ(_)
        | MavMessage::MISSION_REQUEST_LIST(_)
        | MavMessage::MISSION_REQUEST_INT(_)
        | MavMessage::MISSION_REQUEST(_)
        | MavMessage::FILE_TRANSFER_PROTOCOL(_)
        | MavMessage::TIMESYNC(_) => Cost::Read,
        _ => Cost::Free,
    }
}

/// A sender: the address it sends from (`None` on a link without addresses) and its system id.
pub type SenderKey = (Option<SocketAddr>, u8);

#[derive(Debug, Clone, Copy)]
struct SenderBudget {
    changes: Bucket,
    lists: Bucket,
    reads: Bucket,
    answer_bytes: Bucket,
    seen_ns: i64,
}

impl Seen for SenderBudget {
    fn seen_ns(&self) -> i64 {
        self.seen_ns
    }
}

impl SenderBudget {
    fn new(l: &Limits, now_ns: i64) -> SenderBudget {
        SenderBudget {
            changes: Bucket::full(l.changes, now_ns),
            lists: Bucket::full(l.lists, now_ns),
            reads: Bucket::full(l.reads, now_ns),
            answer_bytes: Bucket::full(l.answer_bytes, now_ns),
            seen_ns: now_ns,
        }
    }
}

/// A parameter list on its way to a sender.
#[derive(Debug, Clone)]
struct ListStream {
    to: SenderKey,
    values: Vec<Answer>,
    next: usize,
    due_ns: i64,
}

/// The ground station's side of `igc-gcs` between the link's bytes and the answers: frames,
/// budgets, gate, endpoint (the module docs).
#[derive(Debug, Clone)]
pub struct Inbound {
    /// The link's frames.
    pub reader: FrameReader,
    /// Who may change the vehicle.
    pub gate: Gate,
    /// The budgets.
    pub limits: Limits,
    /// What the budgets dropped.
    pub counters: LimitCounters,
    senders: Senders<SenderKey, SenderBudget>,
    others_answer_bytes: Bucket,
    lists: Vec<ListStream>,
    /// Signing on: answers carry a signature too (counted in their bytes).
    signed: bool,
}

fn sender_of(incoming: &Incoming) -> u8 {
    match incoming {
        Incoming::Message(h, _) => h.system_id as u8,
        Incoming::UnknownCommand { header, .. } | Incoming::UnknownParamType { header, .. } => {
            header.system_id as u8
        }
    }
}

/// The bytes an answer takes on the link (header, payload, checksum; signature when signed).
pub fn answer_len(answer: &Answer, signed: bool) -> usize {
    let frame = match answer {
        Answer::Message(m) => crate::frame::encode(0, 0, 0, m).len(),
        // COMMAND_ACK: header 10, payload at most 10, checksum 2.
        Answer::UnsupportedCommand { .. } => 22,
    };
    frame + if signed { SIGNATURE_LEN } else { 0 }
}

impl Inbound {
    /// The inbound side of a link of `framing` for the vehicle `vehicle_system_id`, `gcs` its ground station; `signed`: signing is on (answers are longer).
    pub fn new(
        gcs: GcsConfig,
        vehicle_system_id: u8,
        framing: Framing,
        limits: Limits,
        signed: bool,
    ) -> Inbound {
        Inbound {
            reader: FrameReader::new(framing),
            gate: Gate::new(gcs, vehicle_system_id),
            limits,
            counters: LimitCounters::default(),
            senders: Senders::new(limits.max_senders, SenderBudget::new(&limits, 0)),
            others_answer_bytes: Bucket::full(limits.others_answer_bytes, 0),
            lists: Vec::new(),
            signed,
        }
    }

    /// The address the gate has bound the ground station to, if any.
    pub fn ground_station_address(&self) -> Option<SocketAddr> {
        self.gate.bound().flatten()
    }

    /// Parameter lists still being sent.
    pub fn lists_in_progress(&self) -> usize {
        self.lists.len()
    }

    /// One datagram (or the next bytes of a stream) from `from`; the answers to send now.
    /// `signing` when it is on, at signing time `signing_now` (the gate's clock); budgets on
    /// `now.clock_ns`.
    pub fn on_bytes(
        &mut self,
        bytes: &[u8],
        from: Option<SocketAddr>,
        endpoint: &mut Endpoint,
        mut signing: Option<&mut Signing>,
        signing_now: u64,
        now: &Now,
    ) -> Vec<Answer> {
        let now_ns = now.clock_ns;
        let mut out = Vec::new();
        for frame in self.reader.push_frames(bytes) {
            let key = (from, sender_of(&frame.incoming));
            let cost = cost_of(&frame.incoming);
            if !self.within_budget(key, cost, now_ns) {
                continue;
            }
            let answers = self.answer(
                &frame,
                from,
                endpoint,
                signing.as_deref_mut(),
                signing_now,
                now,
            );
            let answers = match cost {
                Cost::List if !answers.is_empty() => {
                    self.start_list(key, answers, now_ns);
                    Vec::new()
                }
                _ => answers,
            };
            for a in answers {
                if self.charge(key, &a, now_ns) {
                    out.push(a);
                }
            }
        }
        out
    }

    fn answer(
        &mut self,
        frame: &Frame,
        from: Option<SocketAddr>,
        endpoint: &mut Endpoint,
        signing: Option<&mut Signing>,
        signing_now: u64,
        now: &Now,
    ) -> Vec<Answer> {
        match self.gate.check(frame, from, signing, signing_now) {
            // Refused: the endpoint never sees it, so nothing changes.
            Verdict::Refused(why) => self.gate.refusal(&frame.incoming, why, &endpoint.params),
            Verdict::Open | Verdict::Authorised => endpoint.handle(&frame.incoming, now),
        }
    }

    /// Takes one message's worth of `key`'s budget for `cost`; false: dropped (counted).
    fn within_budget(&mut self, key: SenderKey, cost: Cost, now_ns: i64) -> bool {
        let l = self.limits;
        let (b, shared) = self
            .senders
            .get(key, now_ns, || SenderBudget::new(&l, now_ns));
        b.seen_ns = now_ns;
        let (ok, dropped) = match cost {
            Cost::Free => (true, None),
            Cost::Change => (
                b.changes.take(l.changes, 1.0, now_ns),
                Some(&mut self.counters.dropped_changes),
            ),
            Cost::List => (
                b.lists.take(l.lists, 1.0, now_ns),
                Some(&mut self.counters.dropped_lists),
            ),
            Cost::Read => (
                b.reads.take(l.reads, 1.0, now_ns),
                Some(&mut self.counters.dropped_reads),
            ),
        };
        if shared {
            self.counters.shared_budget_frames += 1;
        }
        if !ok {
            if let Some(d) = dropped {
                *d += 1;
            }
        }
        ok
    }

    fn is_ground_station(&self, key: SenderKey) -> bool {
        self.gate.bound() == Some(key.0) && key.1 == self.gate.config.system_id
    }

    /// Takes the answer's bytes from `key`'s answer budget (and the others' one, unless `key`
    /// is the ground station); false: not to be sent (counted).
    fn charge(&mut self, key: SenderKey, answer: &Answer, now_ns: i64) -> bool {
        let l = self.limits;
        let len = answer_len(answer, self.signed) as f64;
        let ground_station = self.is_ground_station(key);
        let (b, _) = self
            .senders
            .get(key, now_ns, || SenderBudget::new(&l, now_ns));
        let ok = b.answer_bytes.has(l.answer_bytes, len, now_ns)
            && (ground_station
                || self
                    .others_answer_bytes
                    .has(l.others_answer_bytes, len, now_ns));
        if ok {
            b.answer_bytes.take(l.answer_bytes, len, now_ns);
            if !ground_station {
                self.others_answer_bytes
                    .take(l.others_answer_bytes, len, now_ns);
            }
        } else {
            self.counters.dropped_answers += 1;
            self.counters.dropped_answer_bytes += len as u64;
            self.counters.withheld.count(std::slice::from_ref(answer));
        }
        ok
    }

    /// A parameter list for `to`: sent paced from now ([`Inbound::paced`]); one already on its
    /// way to `to` starts over.
    fn start_list(&mut self, to: SenderKey, values: Vec<Answer>, now_ns: i64) {
        if let Some(s) = self.lists.iter_mut().find(|s| s.to == to) {
            self.counters.lists_restarted += 1;
            s.values = values;
            s.next = 0;
            return;
        }
        if self.lists.len() >= self.limits.max_senders {
            self.counters.dropped_lists += 1;
            return;
        }
        self.lists.push(ListStream {
            to,
            values,
            next: 0,
            due_ns: now_ns,
        });
    }

    /// The parameter-list values due by `now_ns`, each with the value in force now.
    pub fn paced(&mut self, endpoint: &Endpoint, now_ns: i64) -> Vec<Answer> {
        let period_ns = (1e9 / self.limits.list_values_per_s.max(1e-3)) as i64;
        let mut lists = std::mem::take(&mut self.lists);
        let mut out = Vec::new();
        for s in &mut lists {
            // After a stall of this process: no burst of more than 10 ms' worth.
            s.due_ns = s.due_ns.max(now_ns - 10_000_000);
            while s.next < s.values.len() && s.due_ns <= now_ns {
                let a = match &s.values[s.next] {
                    Answer::Message(MavMessage::PARAM_VALUE(v)) => endpoint
                        .params
                        .value(v.param_index as usize)
                        .map(|v| Answer::Message(MavMessage::PARAM_VALUE(v)))
                        .unwrap_or_else(|| s.values[s.next].clone()),
                    other => other.clone(),
                };
                s.next += 1;
                s.due_ns += period_ns;
                if self.charge(s.to, &a, now_ns) {
                    self.counters.list_values_sent += 1;
                    out.push(a);
                }
            }
        }
        lists.retain(|s| s.next < s.values.len());
        self.lists = lists;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common as mav;

    fn addr(port: u16) -> Option<SocketAddr> {
        Some(SocketAddr::from(([127, 0, 0, 1], port)))
    }

    fn setup() -> (Inbound, Endpoint) {
        let sc = igc::testing::shipped("paper-simulink");
        let gcs = GcsConfig {
            system_id: 255,
            component_id: None,
        };
        let inbound = Inbound::new(gcs, 1, Framing::Datagrams, Limits::default(), false);
        (inbound, Endpoint::new(&sc))
    }

    fn at(ns: i64) -> Now<'static> {
        Now {
            clock_ns: ns,
            ..Now::default()
        }
    }

    fn push(
        i: &mut Inbound,
        e: &mut Endpoint,
        from: u16,
        sys: u8,
        m: &MavMessage,
        ns: i64,
    ) -> Vec<Answer> {
        i.on_bytes(
            &crate::frame::encode(sys, 190, 0, m),
            addr(from),
            e,
            None,
            0,
            &at(ns),
        )
    }

    fn set(value: f32) -> MavMessage {
        MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: "k_v".into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    #[test]
    fn a_sender_gets_its_budget_of_changes_and_no_more() {
        let (mut i, mut e) = setup();
        let hb = MavMessage::HEARTBEAT(Default::default());
        push(&mut i, &mut e, 5, 255, &hb, 0);
        for k in 0..1000 {
            push(&mut i, &mut e, 5, 255, &set(5.0 + k as f32 * 0.01), 0);
            push(&mut i, &mut e, 6, 250, &set(9.0), 0);
        }
        // 20 at once for each sender: the ground station's authorised, the other's refused.
        assert_eq!(i.gate.counters.authorised, 20);
        assert_eq!(i.gate.counters.refused_system, 20);
        assert_eq!(i.counters.dropped_changes, 2 * 980);
        assert_eq!(e.outbox.len(), 20);
        // Then 5 a second.
        for k in 0..100 {
            push(
                &mut i,
                &mut e,
                5,
                255,
                &set(7.0 + k as f32 * 0.01),
                1_000_000_000,
            );
        }
        assert_eq!(i.gate.counters.authorised, 25);
    }

    #[test]
    fn a_parameter_list_is_paced_with_the_values_in_force_and_starts_over_when_asked_again() {
        let (mut i, mut e) = setup();
        let list = MavMessage::PARAM_REQUEST_LIST(mav::PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        assert!(push(&mut i, &mut e, 9, 250, &list, 0).is_empty());
        let n = e.params.len();
        assert_eq!(i.paced(&e, 0).len(), 1, "one value at once");
        // 2 ms later (500 a second): one more; asked again: from the start.
        assert_eq!(i.paced(&e, 2_000_000).len(), 1);
        push(&mut i, &mut e, 9, 250, &list, 2_000_000);
        assert_eq!(i.counters.lists_restarted, 1);
        let mut got = Vec::new();
        for ms in 3..100 {
            got.extend(i.paced(&e, ms * 1_000_000));
        }
        assert_eq!(got.len(), n);
        let Answer::Message(MavMessage::PARAM_VALUE(first)) = &got[0] else {
            panic!("{got:?}")
        };
        assert_eq!(first.param_index, 0);
        assert_eq!(i.lists_in_progress(), 0);
        // A flood of lists: 3 at once, then 1 a second, the rest dropped.
        for _ in 0..100 {
            push(&mut i, &mut e, 9, 250, &list, 100_000_000);
        }
        assert_eq!(i.counters.dropped_lists, 99);
    }

    #[test]
    fn answers_stay_within_the_answer_budgets_however_many_senders_ask() {
        let (mut i, mut e) = setup();
        let read = MavMessage::PARAM_REQUEST_READ(mav::PARAM_REQUEST_READ_DATA {
            param_index: 0,
            target_system: 1,
            target_component: 1,
            param_id: "".into(),
        });
        let mut bytes = 0;
        for port in 0..300u16 {
            for sys in [1u8, 2, 3] {
                for _ in 0..100 {
                    for a in push(&mut i, &mut e, 1000 + port, sys, &read, 0) {
                        bytes += answer_len(&a, false);
                    }
                }
            }
        }
        let budget = Limits::default().others_answer_bytes.burst;
        assert!(bytes as f64 <= budget, "{bytes} bytes");
        assert!(i.counters.dropped_answers > 0 && i.counters.shared_budget_frames > 0);
    }

    #[test]
    fn the_reader_admits_an_address_its_budget_and_the_ground_station_beyond_the_others() {
        let l = Limits::default();
        let mut a = Admission::new(l, 0);
        let gs = addr(5);
        let n = |a: &mut Admission, from: Option<SocketAddr>| {
            (0..10_000)
                .filter(|_| a.admit(from.unwrap(), 35, gs, 0))
                .count()
        };
        assert_eq!(n(&mut a, addr(6)), 500);
        for port in 7..20 {
            n(&mut a, addr(port));
        }
        // The others' 2000 are spent; the ground station still has its own 500.
        assert_eq!(n(&mut a, addr(30)), 0);
        assert_eq!(n(&mut a, gs), 500);
        // Ports 10..20 and 30 passed their own budget, not the others'.
        assert_eq!(a.counters.dropped_others_budget, 11 * 500);
    }
}
