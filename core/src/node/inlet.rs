//! What a consumer receives of one topic once the scenario's scripted faults are applied: the
//! same code in `sim` and in every process, so both see the same faults at the same plant times.

use crate::fault::{Delivery, FaultScript, Topic};
use crate::msg::{Corruptible, Stamped};
use std::borrow::Cow;
use std::collections::VecDeque;

/// The receiving end of one topic for one consumer.
#[derive(Debug, Clone)]
pub struct Inlet<T> {
    topic: Topic,
    script: FaultScript,
    /// Plant time of the previous sample received (a corrupt fault hits the first sample at or
    /// after its start).
    previous_t: Option<f64>,
    /// Samples received, in order, with the plant time from which the consumer may use them.
    queue: VecDeque<(f64, T)>,
    /// No fault of the script acts on `topic`: every sample is delivered as it is.
    untouched: bool,
}

impl<T: Stamped + Corruptible + Copy> Inlet<T> {
    /// The inlet of one consumer of `topic` under the scripted faults.
    pub fn new(topic: Topic, script: &FaultScript) -> Inlet<T> {
        Inlet {
            topic,
            script: script.clone(),
            previous_t: None,
            queue: VecDeque::new(),
            untouched: !script.touches(topic),
        }
    }

    /// A sample as it arrives. Delivered samples keep their order: one released later holds
    /// back the ones behind it (a delayed link delays everything after it).
    pub fn push(&mut self, mut sample: T) {
        let t = sample.header().t;
        let delivery = self.script.delivery(self.topic, t, self.previous_t);
        self.previous_t = Some(t);
        let from = match delivery {
            Delivery::Drop => return,
            Delivery::Deliver => t,
            Delivery::HoldUntil(until) => until,
            Delivery::Corrupt(value) => {
                sample.corrupt(value);
                t
            }
        };
        let from = self.queue.back().map_or(from, |(last, _)| from.max(*last));
        self.queue.push_back((from, sample));
    }

    /// The next sample the consumer may use at plant time `now_t`.
    pub fn pop(&mut self, now_t: f64) -> Option<T> {
        if self
            .queue
            .front()
            .is_some_and(|(from, _)| *from <= now_t + 1e-9)
        {
            self.queue.pop_front().map(|(_, s)| s)
        } else {
            None
        }
    }

    /// The sample itself, at once (a trigger: states are never held).
    pub fn pass(&mut self, sample: T) -> Option<T> {
        let t = sample.header().t;
        self.push(sample);
        self.pop(t)
    }

    /// [`Inlet::pass`] without a copy where it would hand the sample on untouched: no fault
    /// acts on the topic and nothing is held (then `pass` queues it and pops it at once).
    pub fn pass_ref<'a>(&mut self, sample: &'a T) -> Option<Cow<'a, T>> {
        let t = sample.header().t;
        if self.untouched && self.queue.is_empty() && t <= t + 1e-9 {
            self.previous_t = Some(t);
            return Some(Cow::Borrowed(sample));
        }
        self.pass(*sample).map(Cow::Owned)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::{FaultKind, FaultSpec};
    use crate::msg::StateMsg;

    /// `pass_ref` hands on what `pass` hands on, with and without faults on the topic.
    #[test]
    fn pass_ref_gives_what_pass_gives() {
        let corrupt = FaultSpec {
            kind: FaultKind::Corrupt,
            topic: Some(Topic::State),
            node: None,
            t_start: 0.005,
            t_end: None,
            delay: None,
            value: Some(f64::NAN),
        };
        let drop_field = FaultSpec {
            kind: FaultKind::Drop,
            topic: Some(Topic::Field),
            t_start: 0.0,
            t_end: Some(1.0),
            value: None,
            ..corrupt.clone()
        };
        for faults in [vec![], vec![corrupt], vec![drop_field]] {
            let script = FaultScript::new(&faults);
            let (mut a, mut b) = (
                Inlet::new(Topic::State, &script),
                Inlet::new(Topic::State, &script),
            );
            for k in 0..10u64 {
                let mut s = StateMsg::default();
                s.header.seq = k;
                s.header.t = k as f64 * 1e-3;
                s.p = [k as f64, 1.0, 2.0];
                let by_value = a.pass(s).map(|x| format!("{x:?}"));
                let by_ref = b.pass_ref(&s).map(|x| format!("{:?}", *x));
                assert_eq!(by_value, by_ref, "state {k} with {faults:?}");
            }
        }
    }
}
