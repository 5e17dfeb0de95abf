//! The one executor under every control process. A process is a core node handed to
//! [`run_node`] (guidance, outer, inner), [`run_plant`] (the plant) or [`run_estimator`] (the
//! estimator, with `[sensors]`); the executor owns what no node should know: the ports, waiting
//! for the sample computed from state `k` in lockstep, losing and regaining a producer,
//! absolute periods in real time, the scripted faults' delivery, monitoring, heartbeats, STOP
//! and signals.
//!
//! - Lockstep: every node steps on exactly the states and inputs `igc::sim` gives it, so the set
//!   is bit-identical to the in-process run. A node owed an input (the outer loop a tick's field,
//!   the inner loop a tick's setpoint, the plant every command) waits for it; a producer that
//!   does not answer within its stage's wait is declared lost and the consumer goes on at
//!   real-time pace without it, until its samples are on time again.
//! - Real time: the plant steps on absolute deadlines; every other node is woken by each state
//!   that triggers it and uses the newest inputs (the outer loop waits up to half a period for
//!   the field of its own tick).
//!
//! A stop/continue or a signal that interrupts a wait is not an error; SIGINT and SIGTERM end
//! the run cleanly (exit 0: the launcher tells an interrupt from a failure).

mod context;
mod estimator;
mod node;
mod observer;
mod pace;
mod plant;
mod producer;
mod source;
mod spin;

pub use context::{main, main_with, Context};
pub use estimator::run_estimator;
pub use node::run_node;
pub use observer::{observe, run_observer, End, Flow, Observer, Opening, Outside, Turn};
pub use pace::RECORDER_LAG;
pub use plant::run_plant;
pub use source::{Pace, SensedPlant, Source};
pub use spin::{cores_now, Awaited, SpinPolicy};

use igc::fault::Topic;
use igc::msg::service;

/// The service of a topic.
pub fn service_of(topic: Topic) -> &'static str {
    match topic {
        Topic::State => service::STATE,
        Topic::Field => service::FIELD,
        Topic::Setpoint => service::SETPOINT,
        Topic::Actuator => service::ACTUATOR,
    }
}
