//! Guarded nodes: each process's whole per-sample behaviour as a pure, clock-free value. A node
//! checks its inputs (a rejected sample is counted and treated as missing), runs its watchdogs,
//! steps the law, checks its own output and falls back to a safe one. It knows nothing of
//! processes, clocks or IPC: `sim` chains the nodes in-process, and the runtime's executor runs
//! the same nodes one per process, in lockstep or in real time.
//!
//! Every node but the plant is triggered by a state ([`Node::step`]) and reads at most one other
//! topic ([`Node::take`]). The plant ([`PlantNode`]) is the source: it publishes a state, takes
//! commands, and steps.

mod estimator;
mod guidance;
mod inlet;
mod inner;
mod outer;
mod plant;

pub use estimator::{
    filter_of as estimator_of, status_of as estimator_status, EstimatorNode, FilterNode, SensorNode,
};
pub use guidance::GuidanceNode;
pub use inlet::Inlet;
pub use inner::InnerNode;
pub use outer::OuterNode;
pub use plant::{CommandInput, PlantNode};

use crate::failsafe::FaultLog;
use crate::fault::{NodeKind, Topic};
use crate::msg::{Corruptible, StateMsg, Wire};

/// A node triggered by states.
pub trait Node {
    /// The topic it reads besides `state` (guidance reads none: its `Input` is never used).
    type Input: Wire + Corruptible;
    /// The topic it publishes.
    type Output: Wire + Corruptible;
    /// Which node it is (what a `freeze` fault names).
    const KIND: NodeKind;
    /// `Some(topic of Input)`, or `None` when the node reads nothing but states.
    const INPUT: Option<Topic>;
    /// The topic of `Output`.
    const OUTPUT: Topic;

    /// Does state `seq` trigger a step? (guidance and outer: outer ticks only.)
    fn triggered_by(&self, seq: u64) -> bool;

    /// Lockstep: is this node owed, before it steps on `state`, the input computed from it?
    fn owed_input(&self, state: &StateMsg) -> bool;

    /// Takes one input sample as it arrives; an invalid one is counted and flagged.
    fn take(&mut self, input: &Self::Input);

    /// One step on `state`; `None` publishes nothing.
    fn step(&mut self, state: &StateMsg) -> Option<Self::Output>;

    /// Real time: how long without a state (wall) before [`Node::starved`], s; `None`: never.
    fn starved_after(&self) -> Option<f64> {
        None
    }

    /// No state within [`Node::starved_after`] (the inner loop's safe command); `None`: nothing.
    fn starved(&mut self) -> Option<Self::Output> {
        None
    }

    /// Real time: how long (wall) the input computed from a triggering state is worth waiting
    /// for before stepping without it, s (0: use what has come).
    fn realtime_input_wait(&self) -> f64 {
        0.0
    }

    /// Takes the live parameters of a new revision (`crate::tuning`), before stepping on the
    /// first state that carries it; the law's own state (integrators) is kept.
    fn retune(&mut self, sc: &crate::scenario::Scenario);

    /// The failsafe episodes and rejections so far.
    fn fault_log(&self) -> &FaultLog;

    /// The same, to make it quiet ([`FaultLog::set_quiet`]).
    fn fault_log_mut(&mut self) -> &mut FaultLog;
}

/// Which topic a node kind publishes (who is owed what in lockstep).
pub fn output_of(kind: NodeKind) -> Topic {
    match kind {
        NodeKind::Guidance => Topic::Field,
        NodeKind::Outer => Topic::Setpoint,
        NodeKind::Inner => Topic::Actuator,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::failsafe::{COMMAND_STALE, INVALID_INPUT, STATE_STALE};
    use crate::fault::{FaultKind, FaultScript, FaultSpec};
    use crate::msg::ActuatorMsg;
    use crate::scenario::Scenario;

    fn scenario() -> Scenario {
        crate::testing::shipped("paper-simulink")
    }

    #[test]
    fn the_chain_of_nodes_answers_one_state_and_the_plant_steps_with_it() {
        let sc = scenario();
        let (mut plant, mut guidance) = (
            PlantNode::from_scenario(&sc),
            GuidanceNode::from_scenario(&sc),
        );
        let (mut outer, mut inner) = (OuterNode::from_scenario(&sc), InnerNode::from_scenario(&sc));
        let s0 = plant.state();
        assert_eq!((s0.header.seq, s0.failsafe), (0, 0));
        assert!(
            inner.step(&s0).is_none(),
            "no command before the first setpoint"
        );
        let field = guidance.step(&s0).unwrap();
        outer.take(&field);
        let sp = outer.step(&s0).unwrap();
        assert_eq!((sp.header.source_seq, sp.failsafe), (0, 0));
        inner.take(&sp);
        let a = inner.step(&s0).unwrap();
        assert_eq!((a.header.source_seq, a.failsafe), (0, 0));
        plant.take(&a);
        plant.step();
        let s1 = plant.state();
        assert_eq!(s1.header.seq, 1);
        assert_eq!(s1.applied_thrust, a.thrust);
    }

    #[test]
    fn an_invalid_input_is_rejected_counted_and_flagged_once() {
        let sc = scenario();
        let mut plant = PlantNode::from_scenario(&sc);
        let s0 = plant.state();
        let mut bad = ActuatorMsg {
            thrust: f64::NAN,
            ..Default::default()
        };
        bad.header.t = s0.header.t;
        plant.take(&bad);
        plant.step();
        let s1 = plant.state();
        assert_eq!(s1.failsafe & INVALID_INPUT, INVALID_INPUT);
        assert_eq!(plant.fault_log().rejected.get("actuator"), Some(&1));
        assert_eq!(plant.state().failsafe & INVALID_INPUT, 0, "flagged once");
    }

    #[test]
    fn commands_that_stop_idle_the_motors_and_a_missing_state_holds_the_last_command() {
        let sc = scenario();
        let (mut plant, mut guidance) = (
            PlantNode::from_scenario(&sc),
            GuidanceNode::from_scenario(&sc),
        );
        let (mut outer, mut inner) = (OuterNode::from_scenario(&sc), InnerNode::from_scenario(&sc));
        let s0 = plant.state();
        outer.take(&guidance.step(&s0).unwrap());
        inner.take(&outer.step(&s0).unwrap());
        let a0 = inner.step(&s0).unwrap();
        plant.take(&a0);
        // 30 ms without another command: past the 20 ms budget.
        for _ in 0..30 {
            plant.step();
        }
        assert_eq!(plant.fault_log().code(), COMMAND_STALE);
        let held = inner.starved().unwrap();
        assert_eq!(held.failsafe, STATE_STALE);
        assert_eq!(held.thrust, a0.thrust, "the last command, held open loop");
    }

    #[test]
    fn a_delayed_inlet_keeps_order_and_a_dropped_sample_never_comes() {
        let spec = |kind, t_start, t_end, delay| FaultSpec {
            kind,
            topic: Some(Topic::Setpoint),
            node: None,
            t_start,
            t_end: Some(t_end),
            delay,
            value: None,
        };
        let script = FaultScript::new(&[
            spec(FaultKind::Delay, 1.0, 1.1, Some(0.05)),
            spec(FaultKind::Drop, 2.0, 2.1, None),
        ]);
        let mut inlet = Inlet::new(Topic::Setpoint, &script);
        let sample = |t: f64| {
            let mut s = crate::msg::SetpointMsg::default();
            s.header.t = t;
            s
        };
        inlet.push(sample(1.0));
        inlet.push(sample(1.2));
        assert!(inlet.pop(1.02).is_none(), "held for 50 ms");
        assert_eq!(inlet.pop(1.2).unwrap().header.t, 1.0);
        assert_eq!(inlet.pop(1.2).unwrap().header.t, 1.2, "behind it, in order");
        inlet.push(sample(2.05));
        assert!(inlet.pop(3.0).is_none(), "dropped");
    }
}
