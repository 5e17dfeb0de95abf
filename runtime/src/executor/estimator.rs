//! The driver of the estimator's process (`igc-estimator`), where PX4 has EKF2: woken by each
//! sample of the plant's sensors, it steps the filter ([`FilterNode`]) and publishes the state
//! the loops fly on, waking them as the plant's slot does in a set without an estimator. Its
//! status goes to the ground station on the states of the log rows, and its report, at the end,
//! to `OUT/estimator.json`.
//!
//! Lockstep needs nothing of its own here: the plant waits for the command computed from
//! state `k`, which the inner loop computes from this process's state `k`.

use super::context::Context;
use crate::ipc::{self, process::*, wake, Pub, Res, Sub, WaitEnd, Waker};
use crate::timing::{metric, Monitor};
use igc::estimator::Estimator;
use igc::fault::Topic;
use igc::msg::{service, EstimatorMsg, Header, SensorMsg};
use igc::node::FilterNode;
use std::time::Duration;

/// Runs `filter` on the sensor samples until the final state, STOP or a signal; then, in real
/// time, writes its latency histograms.
pub fn run_estimator(cx: &mut Context, mut filter: FilterNode) -> Res<()> {
    let topic = ipc::topic(&cx.node, &cx.args.run, service::SENSORS)?;
    let sensors: Sub<SensorMsg> = ipc::subscriber(&topic)?;
    let states = cx.publish(Topic::State)?;
    let status = EstimatorStatus::open(cx)?;
    let waker = Waker::new(&cx.node, &cx.args.run, &[GUIDANCE, OUTER, INNER])?;
    let mut monitor = Monitor::new(cx.name);
    let (wake_metric, compute) = (
        monitor.metric(metric::WAKE, None),
        monitor.metric(metric::COMPUTE, None),
    );
    if !cx.start()? {
        return Ok(());
    }
    let (lockstep, steps) = (cx.lockstep(), cx.schedule.steps);
    loop {
        // Blocks: the next sample comes a whole loop later (the plant waits for its command).
        let got = cx.wait_for(Duration::MAX, || ipc::next(&sensors))?;
        let m = match got {
            Ok(m) => m,
            Err(WaitEnd::Stopped | WaitEnd::Terminated | WaitEnd::TimedOut) => break,
        };
        let woke = ipc::monotonic_ns();
        let (k, t) = (m.header.seq, m.header.t);
        let mut state = filter.step(&m.vehicle, &m.readings());
        let stamp = ipc::monotonic_ns();
        // The loops' sensor-to-actuator latency runs from the sensors' sample.
        state.header = Header {
            stamp_ns: stamp,
            source_stamp_ns: m.header.stamp_ns,
            ..m.header
        };
        ipc::send(&states, state)?;
        waker.wake(INNER, wake::STATE)?;
        if cx.schedule.is_tick(k) {
            waker.wake(GUIDANCE, wake::OUTER_TICK)?;
            waker.wake(OUTER, wake::OUTER_TICK)?;
        }
        status.send(filter.estimator(), state.header)?;
        cx.heartbeat.progress(k, t)?;
        if !lockstep {
            monitor.record(wake_metric, woke.saturating_sub(m.header.stamp_ns));
            monitor.record(compute, stamp.saturating_sub(woke));
        }
        if k >= steps {
            break; // the final state: the loops see it and end
        }
    }
    write_report(cx, &filter)?;
    if !lockstep {
        cx.write_latency(&monitor)?;
    }
    Ok(())
}

/// `OUT/estimator.json`: what the filter did; an error names the file.
fn write_report(cx: &Context, filter: &FilterNode) -> Res<()> {
    let path = cx.args.out.join("estimator.json");
    let text = serde_json::to_string_pretty(&filter.report())?;
    std::fs::write(&path, text + "\n")
        .map_err(|e| format!("cannot write its report {}: {e}", path.display()).into())
}

/// The estimator's status (`igc/estimator`) on the states of the log rows: what the ground
/// station reads (`ESTIMATOR_STATUS`, `ODOMETRY`'s covariances), as often as it sends states.
struct EstimatorStatus {
    publisher: Pub<EstimatorMsg>,
    log_every: u64,
}

impl EstimatorStatus {
    /// The publisher of the process of `cx`.
    fn open(cx: &Context) -> Res<EstimatorStatus> {
        let topic = ipc::topic::<EstimatorMsg>(&cx.node, &cx.args.run, service::ESTIMATOR)?;
        Ok(EstimatorStatus {
            publisher: ipc::publisher(&topic)?,
            log_every: cx.schedule.log_every.max(1),
        })
    }

    /// `filter`'s status for the state of `header` (as published), when that state is on a
    /// log row.
    fn send(&self, filter: &Estimator, header: Header) -> Res<()> {
        if !header.seq.is_multiple_of(self.log_every) {
            return Ok(());
        }
        let mut m = igc::node::estimator_status(filter, header);
        m.header.stamp_ns = ipc::monotonic_ns();
        ipc::send(&self.publisher, m)
    }
}
