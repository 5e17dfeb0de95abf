//! `igc-inner`: backstepping steps 3-4 (eqs. 40-47; step 3 only in rate mode). On every
//! `state`, as a rate loop on its gyro, publishes `actuator` from the newest setpoint, behind
//! the setpoint watchdog (level hold, then descent) and the state watchdog (the last command,
//! held open loop). The node is `igc::node::InnerNode`; the executor runs it.

use igc::node::InnerNode;
use igc_runtime::executor;

fn main() -> std::process::ExitCode {
    executor::main("inner", |cx| {
        let inner = InnerNode::from_scenario(&cx.sc);
        executor::run_node(cx, inner)
    })
}
