//! Guarded nodes: each process's whole per-sample behaviour as a pure, clock-free value. A node
//! checks its inputs (a rejected sample is counted and treated as missing), runs its watchdogs,
//! steps the law, checks its own output and falls back to a safe one. It knows nothing of
//! processes, clocks or IPC: `sim` chains the nodes in-process, and the runtime's executor runs
//! the same nodes one per process, in lockstep or in real time.
//!
//! Every node but the plant is triggered by a state ([`Node::step`]) and reads at most one other
//! topic ([`Node::take`]). The plant ([`PlantNode`]) is the source: it publishes a state, takes
//! commands, and steps.

mod guidance;
mod inlet;
mod inner;
mod outer;
mod plant;

pub use guidance::GuidanceNode;
pub use inlet::Inlet;
pub use inner::InnerNode;
pub use outer::OuterNode;
pub use plant::PlantNode;

use crate::failsafe::FaultLog;
use crate::fault::{NodeKind, Topic};
use crate::msg::{Corruptible, StateMsg, Wire};

/// A node triggered by states.
pub trait Node {
    /// The topic it reads besides `state` (guidance reads none: its `Input` is never used).
    type Input: Wire + Corruptible;
    /// The topic it publishes.
    type Output: Wire + Corruptible;
    const KIND: NodeKind;
    /// `Some(topic of Input)`, or `None` when the node reads nothing but states.
    const INPUT: Option<Topic>;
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

    /// The failsafe episodes and rejections so far.
    fn fault_log(&self) -> &FaultLog;
}

/// Which topic a node kind publishes (who is owed what in lockstep).
pub fn output_of(kind: NodeKind) -> Topic {
    match kind {
        NodeKind::Guidance => Topic::Field,
        NodeKind::Outer => Topic::Setpoint,
        NodeKind::Inner => Topic::Actuator,
    }
}
