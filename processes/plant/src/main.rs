//! `igc-plant`: the simulated vehicle (eqs. 3-6). Publishes `state` at the plant rate and steps
//! with the newest valid `actuator` command, behind the command watchdog (motors to idle when
//! commands stop). The node is `igc::node::PlantNode`; the executor runs it in lockstep (state
//! `k` published, then the command computed from it awaited) or on absolute deadlines. With
//! `[sensors]` the set flies on the estimator's state (`executor::SensedPlant`), as `igc sim`
//! does, and the truth goes to the recorder on `truth`.

use igc::node::{EstimatorNode, PlantNode};
use igc_runtime::executor::{self, SensedPlant};

fn main() -> std::process::ExitCode {
    executor::main("plant", |cx| {
        let plant = PlantNode::from_scenario(&cx.sc);
        match EstimatorNode::from_scenario(&cx.sc) {
            Some(estimator) => {
                let sensed = SensedPlant::new(cx, plant, estimator)?;
                executor::run_plant(cx, sensed)
            }
            None => executor::run_plant(cx, plant),
        }
    })
}
