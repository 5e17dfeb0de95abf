//! Guidance: the vector field (eqs. 7-21) from each outer tick's state.

use super::Node;
use crate::failsafe::FaultLog;
use crate::fault::{NodeKind, Topic};
use crate::field::{Guidance, VectorField};
use crate::msg::{check, FieldMsg, Header, StateMsg};
use crate::scenario::Scenario;
use crate::schedule::Schedule;

pub struct GuidanceNode {
    pub law: Guidance,
    schedule: Schedule,
    faults: FaultLog,
    seq: u64,
}

impl GuidanceNode {
    pub fn new(sc: &Scenario) -> GuidanceNode {
        GuidanceNode {
            law: Guidance::new(VectorField::from_scenario(sc)),
            schedule: Schedule::of(sc),
            faults: FaultLog::new("guidance"),
            seq: 0,
        }
    }
}

impl Node for GuidanceNode {
    /// Guidance reads nothing but states.
    type Input = StateMsg;
    type Output = FieldMsg;
    const KIND: NodeKind = NodeKind::Guidance;
    const INPUT: Option<Topic> = None;
    const OUTPUT: Topic = Topic::Field;

    fn triggered_by(&self, seq: u64) -> bool {
        self.schedule.is_tick(seq) && seq < self.schedule.steps
    }

    fn owed_input(&self, _state: &StateMsg) -> bool {
        false
    }

    fn take(&mut self, _input: &StateMsg) {}

    fn step(&mut self, state: &StateMsg) -> Option<FieldMsg> {
        if !check::state(state) {
            // Nothing to compute from: no field (the outer loop's watchdog sees the age).
            self.faults.reject("state", state.header.t);
            return None;
        }
        let x = state.state();
        let sample = self.law.step(&x.p, x.t);
        let header = Header {
            t: x.t,
            seq: self.seq,
            stamp_ns: 0,
            source_seq: state.header.seq,
            source_stamp_ns: state.header.stamp_ns,
        };
        let msg = FieldMsg::new(header, &sample);
        if !check::field(&msg) {
            // The field itself is not finite here: publish nothing rather than a NaN.
            self.faults.reject("field (own output)", x.t);
            return None;
        }
        self.seq += 1;
        Some(msg)
    }

    fn retune(&mut self, sc: &Scenario) {
        self.law.field.params = crate::field::FieldParams::of(sc);
    }

    fn fault_log(&self) -> &FaultLog {
        &self.faults
    }
}
