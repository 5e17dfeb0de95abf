//! `igc-outer`: backstepping steps 1-2 (eqs. 22-39). From each outer tick's state and the field
//! computed from it, publishes `setpoint` (thrust, desired attitude and its rates), behind the
//! field watchdog (hover at the last position when the field goes stale). The node is
//! `igc::node::OuterNode`; the executor runs it.

use igc::node::OuterNode;
use igc_runtime::executor;

fn main() -> std::process::ExitCode {
    executor::main("outer", |cx| {
        let outer = OuterNode::from_scenario(&cx.sc);
        executor::run_node(cx, outer)
    })
}
