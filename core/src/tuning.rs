//! Live tuning: the controller and field parameters a running set may change, and the one rule
//! that makes a change deterministic.
//!
//! The rule: a change is in force from a state. The plant's slot owns the [`Tuning`]: before it
//! publishes state `k` it takes the changes due (a scenario's `[[param]]` script at its plant
//! time, a ground station's [`Request`] at once), publishes each [`Change`] (as a
//! `crate::msg::ParamsMsg`, carrying the whole set in force), then publishes state `k` with
//! `param_rev` = the newest revision. Every
//! node retunes ([`Retuner`]) when it takes a state whose `param_rev` is newer than its own, from
//! the newest set it received; so every node, and `igc sim`, changes at the same state, and a
//! lockstep run with changes is bit-identical to `igc sim`.
//!
//! A value is checked by the scenario's own rules ([`Scenario::with_param`]): what a file may not
//! say, a change may not set. A flight command (`command`) is also checked by PX4's rules
//! ([`crate::flight::check`]) against the flight's phase the slot last heard of (the phase of the
//! setpoint the newest command followed, [`Tuning::heard_phase`]): one the flight sequence would
//! refuse is refused here, so it is logged `refused` and never reaches the sequence.
//!
//! Tuning speaks its own plain types ([`Change`], [`Request`]); `crate::msg` converts them to and
//! from the wire samples, so this module knows nothing of iceoryx2's layouts.

pub use crate::param::{source, status, Param, ParamSet, COUNT};
pub use crate::scenario::Refused;
use crate::scenario::Scenario;
pub use crate::spec::ParamChangeSpec;

/// Requests the plant's slot takes per state. The bound that makes every change accountable:
/// a state announces at most this many requests' changes (plus the scenario's own script, a
/// fixed list), so the changes published between two states are bounded, and every queue of
/// `igc/params` (`crate::msg::ParamsMsg`; the recorder's, `igc-gcs`'s) outlasts a stall as
/// long as its queue of states does. A ground station's burst waits in the request queue
/// (`igc-gcs` keeps at most `MAX_PENDING_SETS` in it), one change per state at 1 kHz.
pub const REQUESTS_PER_STATE: usize = 1;

/// One change the plant's slot made, or refused, and the set in force after it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Change {
    /// Plant time of the state it is in force from, s.
    pub t: f64,
    /// Its number among the changes this slot made (applied or refused): 0, 1, 2, ...
    pub seq: u64,
    /// The revision in force (the states from `t` on carry it as `param_rev`).
    pub rev: u32,
    /// The ground station's request this answers (0 for a scripted change).
    pub request_id: u32,
    /// [`Param`] index of the parameter changed (or asked for; [`COUNT`] for a restart).
    pub param: u8,
    /// [`source`]: the script, a ground station, or a restart.
    pub source: u8,
    /// [`status`]: applied, or refused (the set is unchanged).
    pub status: u8,
    /// The parameter's value before the change.
    pub previous: f64,
    /// The value asked for (applied: the value now in force).
    pub requested: f64,
    /// Every parameter's value in force.
    pub set: ParamSet,
}

/// What a ground station asks the plant's slot: one parameter to a value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// Chosen by the asker; the answering [`Change`] carries it as `request_id`.
    pub id: u32,
    /// [`Param`] index (an unknown index is refused).
    pub param: u8,
    /// The value asked for, in the parameter's own unit.
    pub value: f64,
}

/// The plant slot's side: the set in force and the changes still to come.
#[derive(Debug, Clone)]
pub struct Tuning {
    sc: Scenario,
    set: ParamSet,
    rev: u32,
    /// Scripted changes by time (stable: file order among equal times).
    script: Vec<(f64, Param, f64)>,
    next_scripted: usize,
    /// Requests not yet taken (at most [`REQUESTS_PER_STATE`] are taken per state).
    requests: std::collections::VecDeque<Request>,
    /// Changes made so far (each one's `seq`).
    made: u64,
    /// The flight's phase a command is checked against (`None`: without `[flight]`, or not
    /// known, as after a restart: the flight sequence's own check is the only one then).
    phase: Option<crate::flight::Phase>,
}

impl Tuning {
    /// The scenario's script was checked with it (`[[param]]`), so it applies in order.
    pub fn from_scenario(sc: &Scenario) -> Tuning {
        let mut script: Vec<(f64, Param, f64)> = sc
            .params
            .iter()
            .filter_map(|c| Param::from_name(&c.name).map(|p| (c.at, p, c.value)))
            .collect();
        script.sort_by(|a, b| a.0.total_cmp(&b.0));
        Tuning {
            sc: sc.clone(),
            set: ParamSet::from_scenario(sc),
            rev: 0,
            script,
            next_scripted: 0,
            requests: std::collections::VecDeque::new(),
            made: 0,
            phase: crate::flight::FlightParams::from_scenario(sc)
                .map(|p| crate::flight::FlightSequence::new(p).phase()),
        }
    }

    /// The phase code (`crate::flight::Phase`) of the newest valid command taken: the phase the
    /// flight sequence is in when it takes the next command (`NO_SEQUENCE`: not known).
    pub fn heard_phase(&mut self, code: u8) {
        self.phase = crate::flight::Phase::from_code(code);
    }

    /// A restarted plant's slot starts again from the scenario's values (revision 0; a changed
    /// set lived in the process that died): the change that tells every node so, to publish
    /// before the first state. A node takes a lower revision than its own as this new start.
    pub fn restart(&mut self, t: f64) -> Change {
        // The flight may be anywhere: its phase is known again with the first command.
        self.phase = None;
        let mut c = self.change(t, COUNT as u8, f64::NAN, source::RESTART, 0);
        c.status = status::APPLIED;
        c
    }

    /// The revision in force (0: the scenario's own values).
    pub fn rev(&self) -> u32 {
        self.rev
    }

    /// The set in force.
    pub fn set(&self) -> &ParamSet {
        &self.set
    }

    /// A ground station's request, to apply before a coming state: the next one unless
    /// [`REQUESTS_PER_STATE`] requests came before it.
    pub fn request(&mut self, r: Request) {
        self.requests.push_back(r);
    }

    /// Requests waiting for a state (the plant's slot takes more from its queue only below
    /// [`REQUESTS_PER_STATE`], so that the rest wait in the request service's queue).
    pub fn waiting(&self) -> usize {
        self.requests.len()
    }

    /// Before the state at plant time `t`: every scripted change due, then at most
    /// [`REQUESTS_PER_STATE`] requests in their order, each as the change to publish (a refused
    /// request too: `status::REFUSED`, the set unchanged).
    pub fn due(&mut self, t: f64) -> Vec<Change> {
        let mut out = Vec::new();
        while let Some(&(at, p, v)) = self.script.get(self.next_scripted) {
            if at > t {
                break;
            }
            self.next_scripted += 1;
            out.push(self.apply(t, p, v, source::SCRIPT, 0));
        }
        for _ in 0..REQUESTS_PER_STATE {
            let Some(r) = self.requests.pop_front() else {
                break;
            };
            match Param::from_index(r.param) {
                Some(p) => out.push(self.apply(t, p, r.value, source::GROUND_STATION, r.id)),
                None => out.push(self.change(t, r.param, f64::NAN, source::GROUND_STATION, r.id)),
            }
        }
        out
    }

    fn apply(&mut self, t: f64, p: Param, value: f64, source: u8, id: u32) -> Change {
        let previous = self.set.get(p).unwrap_or(f64::NAN);
        let flight_allows =
            |_: &Scenario| p != Param::FlightCommand || self.flight_allows(t, value);
        match self.sc.with_param(p, value).ok().filter(flight_allows) {
            Some(sc) => {
                self.sc = sc;
                self.set = ParamSet::from_scenario(&self.sc);
                self.rev += 1;
                self.change(t, p as u8, previous, source, id)
            }
            None => {
                let mut c = self.change(t, p as u8, previous, source, id);
                c.status = status::REFUSED;
                c.requested = value;
                c
            }
        }
    }

    /// Whether the flight sequence, in the phase last heard of, takes the command `value` (said
    /// on stderr when it does not, as the sequence says it).
    fn flight_allows(&self, t: f64, value: f64) -> bool {
        let (Some(phase), Ok(order)) = (self.phase, crate::flight::Order::from_value(value)) else {
            return true;
        };
        let cmd = order.command;
        match crate::flight::check(phase, cmd) {
            Ok(()) => true,
            Err(why) => {
                crate::say!("flight: {} refused at t = {t:.3} s: {why}", cmd.name());
                false
            }
        }
    }

    fn change(&mut self, t: f64, param: u8, previous: f64, source: u8, id: u32) -> Change {
        self.made += 1;
        Change {
            t,
            seq: self.made - 1,
            rev: self.rev,
            request_id: id,
            param,
            source,
            status: if param as usize >= COUNT {
                status::REFUSED
            } else {
                status::APPLIED
            },
            previous,
            requested: param_value(&self.set, param),
            set: self.set,
        }
    }
}

fn param_value(set: &ParamSet, param: u8) -> f64 {
    Param::from_index(param)
        .and_then(|p| set.get(p))
        .unwrap_or(f64::NAN)
}

/// A node's side: the newest set received, applied when a state says it is in force.
#[derive(Debug, Clone)]
pub struct Retuner {
    base: Scenario,
    applied: u32,
    newest: Option<Change>,
}

impl Retuner {
    /// A node's side for `sc`: the scenario's own values in force.
    pub fn from_scenario(sc: &Scenario) -> Retuner {
        Retuner {
            base: sc.clone(),
            applied: 0,
            newest: None,
        }
    }

    /// A set as it arrives (the newest revision wins; a restart message starts the count again).
    pub fn take(&mut self, m: &Change) {
        if m.source == source::RESTART {
            self.newest = Some(*m);
            // Applied again at the next state, though its revision may equal ours.
            self.applied = u32::MAX;
        } else if self.newest.is_none_or(|n| m.rev >= n.rev) {
            self.newest = Some(*m);
        }
    }

    /// The scenario to retune to before stepping on a state of revision `state_rev`, once.
    pub fn due(&mut self, state_rev: u32) -> Option<Scenario> {
        let m = self.newest?;
        if m.rev == self.applied || (self.applied != u32::MAX && m.rev > state_rev) {
            return None;
        }
        self.applied = m.rev;
        // The plant's slot checked it; a set that fails here changes nothing.
        self.base.tuned(&m.set).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::YawSpec;

    fn scenario() -> Scenario {
        crate::testing::shipped("paper-simulink")
    }

    fn request(p: Param, value: f64, id: u32) -> Request {
        Request {
            id,
            param: p as u8,
            value,
        }
    }

    #[test]
    fn names_fit_mavlink_and_round_trip() {
        for p in Param::ALL {
            assert!(p.name().len() <= 16, "{}", p.name());
            assert_eq!(Param::from_name(p.name()), Some(p));
            assert_eq!(Param::from_index(p as u8), Some(p));
        }
        assert_eq!(Param::KV.name(), "k_v");
        assert_eq!(Param::PsiD.name(), "psi_d");
        assert_eq!(Param::from_name("nope"), None);
    }

    #[test]
    fn a_change_is_checked_by_the_files_rules() {
        let sc = scenario();
        let e = sc.with_param(Param::VR, -1.0).unwrap_err();
        assert!(
            matches!(&e, Refused::Invalid(i) if i.key == "gains.v_r"),
            "{e}"
        );
        // d_in must stay between lambda and d_in0.
        let e = sc.with_param(Param::DIn, sc.field.d_in0 + 1.0).unwrap_err();
        assert!(e.to_string().contains("lambda < d_in < d_in0"), "{e}");
        let ok = sc.with_param(Param::KV, 3.5).unwrap();
        assert_eq!(ok.gains.k_v, 3.5);
        assert_eq!(ParamSet::from_scenario(&ok).get(Param::KV), Some(3.5));
    }

    #[test]
    fn scripted_changes_apply_at_their_time_and_requests_at_the_next_state() {
        let mut sc = scenario();
        sc.params = vec![ParamChangeSpec {
            at: 0.5,
            name: "k_v".into(),
            value: 2.0,
        }];
        let mut tuning = Tuning::from_scenario(&sc);
        assert!(tuning.due(0.499).is_empty());
        let m = tuning.due(0.5);
        assert_eq!(m.len(), 1);
        assert_eq!(
            (m[0].rev, m[0].status, m[0].source),
            (1, status::APPLIED, 0)
        );
        assert_eq!(m[0].set.get(Param::KV), Some(2.0));
        assert_eq!(m[0].previous, sc.gains.k_v);
        assert!(tuning.due(0.6).is_empty(), "once");
        tuning.request(request(Param::VR, -1.0, 7));
        tuning.request(request(Param::KO, 9.0, 8));
        // One request per state: the second waits for the next.
        let m = tuning.due(0.7);
        assert_eq!(m.len(), REQUESTS_PER_STATE);
        assert_eq!(
            (m[0].status, m[0].rev, m[0].request_id),
            (status::REFUSED, 1, 7)
        );
        assert_eq!(m[0].requested, -1.0);
        assert_eq!(tuning.waiting(), 1);
        let m = tuning.due(0.701);
        assert_eq!(
            (m[0].status, m[0].rev, m[0].request_id),
            (status::APPLIED, 2, 8)
        );
        assert_eq!(tuning.set().get(Param::KO), Some(9.0));
        assert!(tuning.due(0.702).is_empty());
    }

    #[test]
    fn a_burst_of_requests_is_taken_one_per_state_in_order_and_numbered_without_gaps() {
        let sc = scenario();
        let mut tuning = Tuning::from_scenario(&sc);
        for id in 1..=50 {
            tuning.request(request(Param::KV, 1.0 + id as f64, id));
        }
        let mut made = Vec::new();
        for k in 0..60 {
            let m = tuning.due(k as f64 * 1e-3);
            assert!(m.len() <= REQUESTS_PER_STATE, "state {k}: {}", m.len());
            made.extend(m);
        }
        assert_eq!(made.len(), 50);
        for (i, m) in made.iter().enumerate() {
            assert_eq!(
                (m.seq, m.rev, m.request_id),
                (i as u64, i as u32 + 1, i as u32 + 1)
            );
        }
    }

    #[test]
    fn a_node_retunes_at_the_state_that_carries_the_revision() {
        let sc = scenario();
        let mut tuning = Tuning::from_scenario(&sc);
        tuning.request(request(Param::KV, 2.5, 1));
        let m = tuning.due(1.0);
        let mut node = Retuner::from_scenario(&sc);
        node.take(&m[0]);
        assert!(node.due(0).is_none(), "a state of the old revision");
        let tuned = node.due(1).unwrap();
        assert_eq!(tuned.gains.k_v, 2.5);
        assert_eq!(tuned.gains.k_p, sc.gains.k_p);
        assert!(node.due(1).is_none(), "once");
    }

    #[test]
    fn a_restarted_plant_brings_every_node_back_to_the_scenarios_values() {
        let sc = scenario();
        let mut tuning = Tuning::from_scenario(&sc);
        tuning.request(request(Param::KV, 2.5, 1));
        let mut node = Retuner::from_scenario(&sc);
        for m in tuning.due(1.0) {
            node.take(&m);
        }
        assert_eq!(node.due(1).unwrap().gains.k_v, 2.5);
        // The plant's slot restarts: revision 0 again, announced before its first state.
        let mut again = Tuning::from_scenario(&sc);
        node.take(&again.restart(0.0));
        assert_eq!(node.due(0).unwrap().gains.k_v, sc.gains.k_v);
        // And its next change (revision 1, lower than the node's old 1? equal) is taken.
        again.request(request(Param::KO, 50.0, 2));
        for m in again.due(0.5) {
            node.take(&m);
        }
        let tuned = node.due(1).unwrap();
        assert_eq!((tuned.gains.k_o, tuned.gains.k_v), (50.0, sc.gains.k_v));
    }

    #[test]
    fn a_flight_command_the_sequence_would_refuse_is_refused_and_changes_nothing() {
        use crate::flight::{Command, Phase, NO_SEQUENCE};
        let sc = crate::testing::shipped("paper-simulink-quad-x-ground");
        let mut tuning = Tuning::from_scenario(&sc);
        let ask = |tuning: &mut Tuning, cmd: Command, id: u32| {
            tuning.request(request(Param::FlightCommand, cmd.code(), id));
            let m = tuning.due(id as f64);
            (m[0].status, m[0].rev, m[0].set.get(Param::FlightCommand))
        };
        // Disarmed on the ground at the start: no take-off.
        let refused = ask(&mut tuning, Command::Takeoff, 1);
        assert_eq!(refused, (status::REFUSED, 0, Some(0.0)));
        assert_eq!(
            ask(&mut tuning, Command::Arm, 2),
            (status::APPLIED, 1, Some(1.0))
        );
        // In the air (the phase the commands carry): a disarm only forced.
        tuning.heard_phase(Phase::Mission.code());
        let refused = ask(&mut tuning, Command::Disarm, 3);
        assert_eq!(refused, (status::REFUSED, 1, Some(1.0)));
        let forced = ask(&mut tuning, Command::ForceDisarm, 4);
        assert_eq!(forced, (status::APPLIED, 2, Some(6.0)));
        // Not known (no phase on the commands, or restarted): the sequence's own check only.
        tuning.heard_phase(NO_SEQUENCE);
        assert_eq!(ask(&mut tuning, Command::Land, 5).0, status::APPLIED);
        tuning.heard_phase(Phase::Landed.code());
        tuning.restart(6.0);
        assert_eq!(ask(&mut tuning, Command::Land, 7).0, status::APPLIED);
    }

    #[test]
    fn parameters_the_scenario_lacks_are_absent() {
        let mut sc = scenario();
        sc.control.yaw = YawSpec::Field;
        sc.control.max_thrust = f64::INFINITY;
        let set = ParamSet::from_scenario(&sc);
        assert_eq!(set.get(Param::PsiD), None);
        assert_eq!(set.get(Param::MaxThrust), None);
        assert!(matches!(
            sc.with_param(Param::PsiD, 1.0),
            Err(Refused::Unknown(_))
        ));
    }
}
