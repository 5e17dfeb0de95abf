//! Scripted faults (`[[fault]]` in a scenario): what a consumer receives, or whether a node
//! runs, over an interval of plant time. The in-process simulation and the process set apply the
//! same script at the same place (the receiving side of a topic, the stepping of a node), so a
//! lockstep run and `igc sim` see the same faults at the same plant times and engage the same
//! failsafes. Where two faults on one topic apply to a sample, the first listed decides.
//!
//! ```toml
//! [[fault]]
//! kind = "drop"          # the consumers of `topic` receive none of its samples
//! topic = "field"        # state | field | setpoint | actuator
//! t_start = 20.0         # s, plant time of the samples (the state they were computed from)
//! t_end = 20.5           # s, exclusive
//!
//! [[fault]]
//! kind = "delay"         # the consumers receive each sample `delay` s of plant time late
//! topic = "setpoint"
//! t_start = 30.0
//! t_end = 31.0
//! delay = 0.03
//!
//! [[fault]]
//! kind = "corrupt"       # the first sample at or after `t_start`: every value becomes `value`
//! topic = "actuator"
//! t_start = 40.0
//! value = nan            # nan, inf, -inf or a number
//!
//! [[fault]]
//! kind = "freeze"        # the node computes and publishes nothing (a hang)
//! node = "guidance"      # guidance | outer | inner
//! t_start = 50.0
//! t_end = 50.2
//! ```

use serde::Deserialize;

/// The four topics of the control chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Topic {
    /// `igc/state`.
    State,
    /// `igc/field`.
    Field,
    /// `igc/setpoint`.
    Setpoint,
    /// `igc/actuator`.
    Actuator,
}

impl Topic {
    /// The topic's name in scenario files and reports.
    pub fn name(self) -> &'static str {
        match self {
            Topic::State => "state",
            Topic::Field => "field",
            Topic::Setpoint => "setpoint",
            Topic::Actuator => "actuator",
        }
    }
}

/// The nodes a fault can freeze (the plant is the clock: freezing it stops the run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NodeKind {
    /// The guidance process.
    Guidance,
    /// The outer loop.
    Outer,
    /// The inner loop.
    Inner,
}

impl NodeKind {
    /// The node's name in scenario files and reports.
    pub fn name(self) -> &'static str {
        match self {
            NodeKind::Guidance => "guidance",
            NodeKind::Outer => "outer",
            NodeKind::Inner => "inner",
        }
    }
}

/// What a `[[fault]]` does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// Consumers of `topic` lose its samples.
    Drop,
    /// Consumers of `topic` get its samples late.
    Delay,
    /// Consumers of `topic` get spoiled samples (`value`).
    Corrupt,
    /// The node `node` stops (no beat, no output).
    Freeze,
}

/// One `[[fault]]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// What the fault does.
    pub kind: FaultKind,
    /// drop, delay, corrupt: the topic whose consumers are affected.
    #[serde(default)]
    pub topic: Option<Topic>,
    /// freeze: the node that stops.
    #[serde(default)]
    pub node: Option<NodeKind>,
    /// Start, s of plant time.
    pub t_start: f64,
    /// End (exclusive), s of plant time; drop, delay and freeze.
    #[serde(default)]
    pub t_end: Option<f64>,
    /// delay: how late each sample arrives, s of plant time.
    #[serde(default)]
    pub delay: Option<f64>,
    /// corrupt: the value every field of the sample becomes.
    #[serde(default)]
    pub value: Option<f64>,
}

impl FaultSpec {
    /// Checks what the types cannot; the error is `(key under the table, message)`.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(self.t_start.is_finite() && self.t_start >= 0.0) {
            return Err((
                "t_start",
                format!("must be non-negative and finite, got {}", self.t_start),
            ));
        }
        let needs_interval = matches!(
            self.kind,
            FaultKind::Drop | FaultKind::Delay | FaultKind::Freeze
        );
        match (self.kind, self.topic, self.node) {
            (FaultKind::Freeze, _, None) => {
                return Err((
                    "node",
                    "a freeze needs `node` (guidance, outer or inner)".into(),
                ))
            }
            (FaultKind::Freeze, Some(_), _) => {
                return Err(("topic", "a freeze names a `node`, not a `topic`".into()))
            }
            (FaultKind::Freeze, None, Some(_)) => {}
            (_, None, _) => {
                return Err((
                    "topic",
                    "this fault needs `topic` (state, field, setpoint or actuator)".into(),
                ))
            }
            (_, Some(_), Some(_)) => {
                return Err(("node", "only a freeze names a `node`".into()));
            }
            (_, Some(_), None) => {}
        }
        match (needs_interval, self.t_end) {
            (true, None) => return Err(("t_end", "this fault needs `t_end`".into())),
            (true, Some(end)) if !(end.is_finite() && end > self.t_start) => {
                return Err((
                    "t_end",
                    format!(
                        "must be finite and after t_start = {}, got {end}",
                        self.t_start
                    ),
                ))
            }
            (false, Some(_)) => {
                return Err((
                    "t_end",
                    "a corrupt fault hits one sample: no `t_end`".into(),
                ))
            }
            _ => {}
        }
        if self.kind == FaultKind::Delay && self.topic == Some(Topic::State) {
            return Err((
                "topic",
                "states trigger every node and cannot be delayed: drop or corrupt them".into(),
            ));
        }
        match (self.kind, self.delay) {
            (FaultKind::Delay, None) => return Err(("delay", "a delay needs `delay`, s".into())),
            (FaultKind::Delay, Some(d)) if !(d.is_finite() && d > 0.0 && d <= 10.0) => {
                return Err(("delay", format!("must be in (0, 10] s, got {d}")))
            }
            (FaultKind::Delay, Some(_)) => {}
            (_, Some(_)) => return Err(("delay", "only a delay has `delay`".into())),
            (_, None) => {}
        }
        match (self.kind, self.value) {
            (FaultKind::Corrupt, None) => {
                return Err((
                    "value",
                    "a corrupt fault needs `value` (nan, inf, -inf or a number)".into(),
                ))
            }
            (FaultKind::Corrupt, Some(_)) | (_, None) => {}
            (_, Some(_)) => return Err(("value", "only a corrupt fault has `value`".into())),
        }
        Ok(())
    }

    fn covers(&self, t: f64) -> bool {
        t >= self.t_start && self.t_end.is_some_and(|end| t < end)
    }
}

/// What a consumer does with one received sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delivery {
    /// Hand it on as it is.
    Deliver,
    /// Never hand it on.
    Drop,
    /// Hand it on once the consumer's plant time reaches this, s.
    HoldUntil(f64),
    /// Hand it on with every value replaced by this.
    Corrupt(f64),
}

/// The faults of a scenario, asked by whoever delivers samples and steps nodes.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultScript {
    faults: Vec<FaultSpec>,
}

/// Plant time within this of a boundary counts as on it (sample times are multiples of the
/// plant period, computed as `k * dt`).
const TIME_EPS: f64 = 1e-9;

impl FaultScript {
    /// The script of a scenario's `[[fault]]` tables.
    pub fn new(faults: &[FaultSpec]) -> FaultScript {
        FaultScript {
            faults: faults.to_vec(),
        }
    }

    /// No fault scripted.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Whether any fault acts on the samples of `topic` (if not, every one is delivered as it is).
    pub fn touches(&self, topic: Topic) -> bool {
        self.faults.iter().any(|f| f.topic == Some(topic))
    }

    /// What happens to the sample of `topic` valid at plant time `t`. `previous_t` is the time
    /// of the topic's sample before it (none for the first): a corrupt fault hits the first
    /// sample at or after its start.
    pub fn delivery(&self, topic: Topic, t: f64, previous_t: Option<f64>) -> Delivery {
        let t_in = t + TIME_EPS;
        for f in self.faults.iter().filter(|f| f.topic == Some(topic)) {
            match f.kind {
                FaultKind::Drop if f.covers(t_in) => return Delivery::Drop,
                FaultKind::Delay if f.covers(t_in) => {
                    return Delivery::HoldUntil(t + f.delay.unwrap_or(0.0))
                }
                FaultKind::Corrupt
                    if t_in >= f.t_start && previous_t.is_none_or(|p| p + TIME_EPS < f.t_start) =>
                {
                    return Delivery::Corrupt(f.value.unwrap_or(f64::NAN))
                }
                _ => {}
            }
        }
        Delivery::Deliver
    }

    /// Is `node` frozen at plant time `t` (it neither computes nor publishes)?
    pub fn frozen(&self, node: NodeKind, t: f64) -> bool {
        self.faults
            .iter()
            .any(|f| f.kind == FaultKind::Freeze && f.node == Some(node) && f.covers(t + TIME_EPS))
    }

    /// The plant time a freeze of `node` covering `t` ends.
    pub fn frozen_until(&self, node: NodeKind, t: f64) -> Option<f64> {
        self.faults
            .iter()
            .filter(|f| {
                f.kind == FaultKind::Freeze && f.node == Some(node) && f.covers(t + TIME_EPS)
            })
            .filter_map(|f| f.t_end)
            .reduce(f64::max)
    }

    /// Will the producer of `topic` publish nothing computed from the state at plant time `t`?
    /// It is frozen, or that state never reached it (dropped; `dt`, the plant period, gives the
    /// time of the state before it, for a corrupt fault on states). In lockstep a consumer does
    /// not wait for such a sample: the script is known to both sides. It does wait for every
    /// other one, also one that its own inlet then drops, corrupts or holds: the inlet decides
    /// on a sample that came, so the consumer takes it at the same state as `sim` does, and no
    /// process runs ahead of the ones still computing from its states.
    pub fn unpublished(&self, topic: Topic, t: f64, dt: f64) -> bool {
        let producer = match topic {
            Topic::State => return false, // the plant publishes every state
            Topic::Field => NodeKind::Guidance,
            Topic::Setpoint => NodeKind::Outer,
            Topic::Actuator => NodeKind::Inner,
        };
        let previous_state_t = (t > TIME_EPS).then_some(t - dt);
        let state_lost = self.delivery(Topic::State, t, previous_state_t) == Delivery::Drop;
        state_lost || self.frozen(producer, t)
    }

    /// Lockstep: is the plant held at the state at plant time `t` (an outer `tick` or not) until
    /// the sample of `topic` computed from it is published? The plant waits for the command,
    /// the inner loop on a tick for the setpoint, the outer loop for the field: a chain of
    /// waits that the script breaks where a node is frozen or a state is dropped or corrupted
    /// (an invalid state is answered at once). Where it is broken the producer may fall behind
    /// the plant, so an observer cannot take "later states came" as "this sample is lost".
    /// False where unsure.
    pub fn paces(&self, topic: Topic, t: f64, dt: f64, tick: bool) -> bool {
        let previous_state_t = (t > TIME_EPS).then_some(t - dt);
        let state_ok = self.delivery(Topic::State, t, previous_state_t) == Delivery::Deliver;
        let steps = |node| state_ok && !self.frozen(node, t);
        let actuator = steps(NodeKind::Inner);
        let setpoint = tick && actuator && steps(NodeKind::Outer);
        match topic {
            Topic::State => true,
            Topic::Actuator => actuator,
            Topic::Setpoint => setpoint,
            Topic::Field => setpoint && steps(NodeKind::Guidance),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(kind: FaultKind) -> FaultSpec {
        FaultSpec {
            kind,
            topic: Some(Topic::Field),
            node: None,
            t_start: 1.0,
            t_end: Some(2.0),
            delay: None,
            value: None,
        }
    }

    #[test]
    fn drop_covers_its_interval_only() {
        let s = FaultScript::new(&[spec(FaultKind::Drop)]);
        assert_eq!(s.delivery(Topic::Field, 0.99, None), Delivery::Deliver);
        assert_eq!(s.delivery(Topic::Field, 1.0, None), Delivery::Drop);
        assert_eq!(s.delivery(Topic::Field, 1.99, None), Delivery::Drop);
        assert_eq!(s.delivery(Topic::Field, 2.0, None), Delivery::Deliver);
        assert_eq!(s.delivery(Topic::Setpoint, 1.5, None), Delivery::Deliver);
        // A dropped sample is still published: its consumer waits for it, then drops it.
        assert!(!s.unpublished(Topic::Field, 1.5, 0.001));
    }

    #[test]
    fn corrupt_hits_the_first_sample_at_or_after_its_start_once() {
        let mut f = spec(FaultKind::Corrupt);
        f.t_end = None;
        f.value = Some(f64::INFINITY);
        let s = FaultScript::new(&[f]);
        assert_eq!(
            s.delivery(Topic::Field, 0.99, Some(0.98)),
            Delivery::Deliver
        );
        assert_eq!(
            s.delivery(Topic::Field, 1.01, Some(0.99)),
            Delivery::Corrupt(f64::INFINITY)
        );
        assert_eq!(
            s.delivery(Topic::Field, 1.02, Some(1.01)),
            Delivery::Deliver
        );
    }

    #[test]
    fn delay_holds_by_its_amount_and_freeze_names_the_node() {
        let mut d = spec(FaultKind::Delay);
        d.delay = Some(0.25);
        let mut z = spec(FaultKind::Freeze);
        z.topic = None;
        z.node = Some(NodeKind::Outer);
        let s = FaultScript::new(&[d, z]);
        assert_eq!(
            s.delivery(Topic::Field, 1.5, None),
            Delivery::HoldUntil(1.75)
        );
        assert!(s.frozen(NodeKind::Outer, 1.0));
        assert!(!s.frozen(NodeKind::Inner, 1.0));
        assert!(!s.frozen(NodeKind::Outer, 2.0));
        assert!(
            s.unpublished(Topic::Setpoint, 1.2, 0.001),
            "its producer is frozen"
        );
        assert!(
            !s.unpublished(Topic::Field, 1.5, 0.001),
            "a delayed sample comes"
        );
        assert_eq!(s.frozen_until(NodeKind::Outer, 1.2), Some(2.0));
    }

    #[test]
    fn a_corrupt_sample_inside_a_drop_is_delivered_and_waited_for() {
        // As the script of issue 20 item 9 orders it: the corrupt fault first.
        let corrupt = FaultSpec {
            kind: FaultKind::Corrupt,
            topic: Some(Topic::Actuator),
            node: None,
            t_start: 5.0,
            t_end: None,
            delay: None,
            value: Some(f64::INFINITY),
        };
        let mut drop = spec(FaultKind::Drop);
        (drop.topic, drop.t_start, drop.t_end) = (Some(Topic::Actuator), 4.0, Some(9.0));
        let s = FaultScript::new(&[corrupt, drop]);
        assert_eq!(
            s.delivery(Topic::Actuator, 6.0, Some(2.999)),
            Delivery::Corrupt(f64::INFINITY)
        );
        assert!(!s.unpublished(Topic::Actuator, 6.0, 0.001));
        assert!(s.paces(Topic::Actuator, 6.0, 0.001, false));
    }

    #[test]
    fn a_corrupted_or_dropped_state_or_a_frozen_node_unpaces_what_follows_it() {
        let mut corrupt = spec(FaultKind::Corrupt);
        (corrupt.topic, corrupt.t_start, corrupt.t_end) = (Some(Topic::State), 1.2, None);
        corrupt.value = Some(f64::NAN);
        let mut drop = spec(FaultKind::Drop);
        drop.topic = Some(Topic::State);
        let mut freeze = spec(FaultKind::Freeze);
        (freeze.topic, freeze.node, freeze.t_start, freeze.t_end) =
            (None, Some(NodeKind::Outer), 3.0, Some(4.0));
        let s = FaultScript::new(&[corrupt, drop, freeze]);
        let dt = 0.001;
        // The corrupted state (listed first) reaches the nodes: the inner loop answers it.
        assert!(!s.unpublished(Topic::Actuator, 1.2, dt));
        assert!(s.unpublished(Topic::Actuator, 1.201, dt), "dropped");
        for topic in [Topic::Field, Topic::Setpoint, Topic::Actuator] {
            assert!(!s.paces(topic, 1.2, dt, true), "{topic:?}");
            assert!(!s.paces(topic, 1.5, dt, true), "{topic:?}");
            assert!(s.paces(topic, 2.5, dt, true), "{topic:?}");
        }
        assert!(!s.paces(Topic::Setpoint, 2.501, dt, false), "not a tick");
        assert!(s.paces(Topic::Actuator, 3.5, dt, true));
        assert!(!s.paces(Topic::Setpoint, 3.5, dt, true), "outer frozen");
        assert!(!s.paces(Topic::Field, 3.5, dt, true), "no one waits for it");
    }

    #[test]
    fn checks_name_the_key_that_is_wrong() {
        let mut f = spec(FaultKind::Freeze);
        assert_eq!(f.check().unwrap_err().0, "node");
        f.node = Some(NodeKind::Inner);
        assert_eq!(f.check().unwrap_err().0, "topic");
        f.topic = None;
        assert!(f.check().is_ok());
        f.t_end = Some(0.5);
        assert_eq!(f.check().unwrap_err().0, "t_end");
        let mut c = spec(FaultKind::Corrupt);
        assert_eq!(c.check().unwrap_err().0, "t_end");
        c.t_end = None;
        assert_eq!(c.check().unwrap_err().0, "value");
        c.value = Some(f64::NAN);
        assert!(c.check().is_ok());
        let mut d = spec(FaultKind::Delay);
        assert_eq!(d.check().unwrap_err().0, "delay");
        d.delay = Some(-1.0);
        assert_eq!(d.check().unwrap_err().0, "delay");
    }
}
