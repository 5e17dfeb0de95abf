//! `igc-estimator`: the error-state Kalman filter between the plant's sensors and the loops, as
//! PX4's EKF2 (started with `[sensors]` on the set's own plant). On every `sensors` sample it
//! fuses what arrived, steps with the IMU, and publishes `state` (the estimate, the gyro's rates
//! less its bias), waking the loops; its status goes on `estimator`. The node is
//! `igc::node::FilterNode`; the executor runs it.

use igc::node::FilterNode;
use igc_runtime::executor;

fn main() -> std::process::ExitCode {
    executor::main("estimator", |cx| {
        let filter = FilterNode::from_scenario(&cx.sc)
            .ok_or("the scenario has no [sensors]: the set does not fly on an estimator")?;
        executor::run_estimator(cx, filter)
    })
}
