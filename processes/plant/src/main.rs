//! `igc-plant`: the simulated vehicle. Publishes `state` at the plant rate and steps the model
//! of eqs. 3-6 with the latest `actuator` command.
//!
//! Lockstep: state `k` is published, then the plant waits for the actuator computed from state
//! `k` before it steps to `k + 1`. Real time: it steps every `dt` with the newest command.

use clap::Parser;
use igc::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc::msg::{service, ActuatorMsg, Header, StateMsg};
use igc::plant::{Actuation, AppliedWrench};
use igc::runtime::{Clock, ProcessArgs};
use igc::timing::{self, metric, Monitor};
use nalgebra::Vector3;
use std::process::ExitCode;

fn main() -> ExitCode {
    igc::runtime::run_process("plant", run)
}

fn run() -> Res<()> {
    let args = ProcessArgs::parse();
    let (sc, schedule) = args.load()?;
    let node = ipc::node(&args.run, PLANT)?;
    let state_pub = ipc::publisher(&ipc::topic::<StateMsg>(&node, &args.run, service::STATE)?)?;
    let actuator_sub = ipc::subscriber(&ipc::topic::<ActuatorMsg>(
        &node,
        &args.run,
        service::ACTUATOR,
    )?)?;
    let inbox = Inbox::new(&node, &args.run, PLANT)?;
    let waker = Waker::new(&node, &args.run, &[GUIDANCE, OUTER, INNER, RECORDER])?;
    if !args.wait_start(&inbox, &node)? {
        return Ok(());
    }

    args.enter_realtime(PLANT);
    // wake, compute, input_age, sensor_to_actuator (budget: the inner loop's).
    let mut monitor = Monitor::new(
        PLANT,
        &[
            (metric::WAKE, None),
            (metric::COMPUTE, None),
            (metric::INPUT_AGE, None),
            (metric::SENSOR_TO_ACTUATOR, Some(sc.deadlines.inner_ns())),
        ],
    );
    let mut command_stamp: Option<u64> = None;
    let mut plant = igc::sim::plant(&sc);
    let mut applied = AppliedWrench::default();
    // Before the first command arrives (real time only): no thrust, no torque.
    let mut command = Actuation::Torque {
        thrust: 0.0,
        torque_world: Vector3::zeros(),
    };
    let started_ns = ipc::monotonic_ns();
    let dt_ns = (schedule.dt * 1e9).round() as u64;
    for k in 0..=schedule.steps {
        let x = plant.state;
        let stamp = ipc::monotonic_ns();
        let header = Header {
            t: x.t,
            seq: k,
            stamp_ns: stamp,
            source_seq: k,
            source_stamp_ns: stamp,
        };
        ipc::send(&state_pub, StateMsg::new(header, &x, &applied, 0))?;
        if k == schedule.steps {
            break;
        }
        waker.wake(INNER, wake::STATE)?;
        match args.clock {
            Clock::Lockstep => {
                if k % schedule.divider == 0 {
                    waker.wake(GUIDANCE, wake::OUTER_TICK)?;
                }
                let got = inbox.wait_for(&node, args.input_timeout(), || {
                    while let Some(a) = ipc::next(&actuator_sub)? {
                        if a.header.source_seq == k {
                            return Ok(Some(a));
                        }
                    }
                    Ok(None)
                })?;
                match got {
                    Ok(a) => {
                        command = a
                            .output()
                            .ok_or("actuator sample with an unknown mode")?
                            .actuation
                    }
                    Err(WaitEnd::Terminated) => break,
                    Err(end) => {
                        return Err(format!("no actuator command for state {k}: {end:?}").into())
                    }
                }
            }
            Clock::Realtime => {
                let deadline = started_ns + (k + 1) * dt_ns;
                timing::sleep_until(deadline);
                let woke = ipc::monotonic_ns();
                monitor.record(0, woke.saturating_sub(deadline));
                if inbox.terminated(&node) {
                    break;
                }
                while let Some(a) = ipc::next(&actuator_sub)? {
                    monitor.record(
                        3,
                        a.header.stamp_ns.saturating_sub(a.header.source_stamp_ns),
                    );
                    if let Some(out) = a.output() {
                        command = out.actuation;
                        command_stamp = Some(a.header.stamp_ns);
                    }
                }
                if let Some(stamp) = command_stamp {
                    monitor.record(2, woke.saturating_sub(stamp));
                }
                applied = plant.step(&command, schedule.dt);
                monitor.record(1, ipc::monotonic_ns().saturating_sub(woke));
                continue;
            }
        }
        applied = plant.step(&command, schedule.dt);
    }
    waker.wake_all(wake::STOP)?;
    if args.clock == Clock::Realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}
