//! Guidance: the vector field (eqs. 7-21) from each outer tick's state.

use super::Node;
use crate::failsafe::FaultLog;
use crate::fault::{NodeKind, Topic};
use crate::field::{Guidance, VectorField};
use crate::msg::{check, FieldMsg, Header, StateMsg};
use crate::scenario::Scenario;
use crate::schedule::Schedule;

/// Guidance as a node: the field's step on each outer tick's state.
pub struct GuidanceNode {
    law: Guidance,
    schedule: Schedule,
    faults: FaultLog,
    seq: u64,
    /// An undefined curve was named (once: its field is then not published at each tick).
    undefined_curve_named: bool,
}

impl GuidanceNode {
    /// The law it steps.
    pub fn law(&self) -> &Guidance {
        &self.law
    }

    /// The guidance node of `sc`.
    pub fn from_scenario(sc: &Scenario) -> GuidanceNode {
        GuidanceNode {
            law: Guidance::new(VectorField::from_scenario(sc)),
            schedule: Schedule::from_scenario(sc),
            faults: FaultLog::new("guidance"),
            seq: 0,
            undefined_curve_named: false,
        }
    }

    /// Names the first time the scenario's curve is undefined (the file is checked at t = 0
    /// only), so that a field not published reads as the curve's, not as a fault of the node.
    fn name_an_undefined_curve(&mut self, t: f64) {
        if self.undefined_curve_named {
            return;
        }
        if let Some(why) = self.law.field().curve().undefined_at(t) {
            self.undefined_curve_named = true;
            crate::say!(
                "guidance: no field at t = {t:.3} s: the scenario's curve is undefined there ({why})"
            );
        }
    }

    /// Whether an undefined curve was named.
    pub fn named_an_undefined_curve(&self) -> bool {
        self.undefined_curve_named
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
            self.name_an_undefined_curve(x.t);
            return None;
        }
        self.seq += 1;
        Some(msg)
    }

    fn retune(&mut self, sc: &Scenario) {
        self.law
            .retune(crate::field::FieldParams::from_scenario(sc));
    }

    fn fault_log(&self) -> &FaultLog {
        &self.faults
    }

    fn fault_log_mut(&mut self) -> &mut FaultLog {
        &mut self.faults
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::PlantNode;

    /// A curve that the file's check at t = 0 lets through and that is undefined at t = 5 s:
    /// no field is published there, the rejection is counted, and the curve is named.
    #[test]
    fn a_curve_undefined_mid_flight_is_named_and_no_field_is_published() {
        let path = std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/paper-simulink.toml"
        ));
        let text = std::fs::read_to_string(path).unwrap().replacen(
            "x = \"2*sin(0.5*t) + 0.05*(10*cos(s))^2\"",
            "x = \"2*sin(0.5*t)/(t-5)\"",
            1,
        );
        let sc = Scenario::from_str_at(&text, path).unwrap();
        let mut guidance = GuidanceNode::from_scenario(&sc);
        let mut state = PlantNode::from_scenario(&sc).state();
        assert!(guidance.step(&state).is_some(), "defined at t = 0");
        state.header.t = 5.0;
        assert!(
            guidance.step(&state).is_none(),
            "nothing to follow at t = 5"
        );
        assert_eq!(
            guidance.fault_log().rejected.get("field (own output)"),
            Some(&1)
        );
        assert!(guidance.named_an_undefined_curve());
    }
}
