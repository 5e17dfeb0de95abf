//! `igc-plant`: the simulated vehicle (eqs. 3-6). Publishes `state` at the plant rate and steps
//! with the newest valid `actuator` command, behind the command watchdog (motors to idle when
//! commands stop). The node is `igc::node::PlantNode`; the executor runs it in lockstep (state
//! `k` published, then the command computed from it awaited) or on absolute deadlines. With
//! `[sensors]` its states are the truth (`truth`, for the recorder) and its sensors' readings of
//! each (`executor::SensedPlant`) go to `igc-estimator`, whose states the loops fly on.

use igc::node::{PlantNode, SensorNode};
use igc_runtime::executor::{self, SensedPlant};

fn main() -> std::process::ExitCode {
    executor::main("plant", |cx| {
        let plant = PlantNode::from_scenario(&cx.sc);
        match SensorNode::from_scenario(&cx.sc) {
            Some(sensors) => executor::run_plant(cx, SensedPlant::new(plant, sensors)),
            None => executor::run_plant(cx, plant),
        }
    })
}
