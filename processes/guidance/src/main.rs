//! `igc-guidance`: the vector field (eqs. 7-21), the only process that knows the curve and the
//! obstacles. Reads `state`, publishes `field` (with `dF/dp`, `dF/dt`) from every outer tick's
//! state. The node is `igc::node::GuidanceNode`; the executor runs it.

use igc::node::GuidanceNode;
use igc_runtime::executor;

fn main() -> std::process::ExitCode {
    executor::main("guidance", |cx| {
        let guidance = GuidanceNode::from_scenario(&cx.sc);
        executor::run_node(cx, guidance)
    })
}
