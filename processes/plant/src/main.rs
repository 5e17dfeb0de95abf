//! `igc-plant`: the simulated vehicle (eqs. 3-6). Publishes `state` at the plant rate and steps
//! with the newest valid `actuator` command, behind the command watchdog (motors to idle when
//! commands stop). The node is `igc::node::PlantNode`; the executor runs it in lockstep (state
//! `k` published, then the command computed from it awaited) or on absolute deadlines.

use igc::node::PlantNode;
use igc_runtime::executor;

fn main() -> std::process::ExitCode {
    executor::main("plant", |cx| {
        let plant = PlantNode::from_scenario(&cx.sc);
        executor::run_plant(cx, plant)
    })
}
