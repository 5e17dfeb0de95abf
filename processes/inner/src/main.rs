//! `igc-inner`: backstepping steps 3-4 (eqs. 40-47; step 3 only in rate mode). Triggered by
//! each new `state`, as a rate loop is by its gyro; publishes `actuator`.
//!
//! Lockstep: on every `divider`-th state it waits for the setpoint computed from that state;
//! otherwise, and always in real time, it uses the newest setpoint.

use clap::Parser;
use igc::control::InnerLoop;
use igc::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc::msg::{service, ActuatorMsg, Header, SetpointMsg, StateMsg};
use igc::runtime::{Clock, ProcessArgs};
use igc::timing::{metric, Monitor};
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    igc::runtime::run_process("inner", run)
}

fn run() -> Res<()> {
    let args = ProcessArgs::parse();
    let (sc, schedule) = args.load()?;
    let node = ipc::node(&args.run, INNER)?;
    let state_sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &args.run, service::STATE)?)?;
    let setpoint_sub = ipc::subscriber(&ipc::topic::<SetpointMsg>(
        &node,
        &args.run,
        service::SETPOINT,
    )?)?;
    let actuator_pub = ipc::publisher(&ipc::topic::<ActuatorMsg>(
        &node,
        &args.run,
        service::ACTUATOR,
    )?)?;
    let inbox = Inbox::new(&node, &args.run, INNER)?;
    let waker = Waker::new(&node, &args.run, &[PLANT])?;
    let mut inner = InnerLoop::from_scenario(&sc);
    if !args.wait_start(&inbox, &node)? {
        return Ok(());
    }
    args.enter_realtime(INNER);
    let realtime = args.clock == Clock::Realtime;
    // wake (state published -> loop runs), compute, input_age (setpoint), response (state ->
    // command published; budget `deadlines.inner_us`).
    let mut monitor = Monitor::new(
        INNER,
        &[
            (metric::WAKE, None),
            (metric::COMPUTE, None),
            (metric::INPUT_AGE, None),
            ("response", Some(sc.deadlines.inner_ns())),
        ],
    );
    // Test hook: a step that takes 2 ms (`IGC_TEST_SLOW_INNER_STEP=<state seq>`).
    let slow_step: Option<u64> = std::env::var("IGC_TEST_SLOW_INNER_STEP")
        .ok()
        .and_then(|v| v.parse().ok());
    let mut setpoint: Option<SetpointMsg> = None;
    let mut seq = 0u64;
    loop {
        // Every state in order, as a rate loop takes every gyro sample: after a stall (this VM
        // stalls for tens of ms at times) the backlog is worked off and the plant applies the
        // newest command.
        let got = inbox.wait_for(&node, args.input_timeout(), || ipc::next(&state_sub))?;
        let state = match got {
            Ok(s) => s,
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
            Err(WaitEnd::TimedOut) => return Err("no state within the input timeout".into()),
        };
        let woke = ipc::monotonic_ns();
        let k = state.header.seq;
        if k >= schedule.steps {
            // The final state: nothing is computed from it.
            break;
        }
        match args.clock {
            Clock::Lockstep if k % schedule.divider == 0 => {
                let got = inbox.wait_for(&node, args.input_timeout(), || {
                    while let Some(sp) = ipc::next(&setpoint_sub)? {
                        if sp.header.source_seq == k {
                            return Ok(Some(sp));
                        }
                    }
                    Ok(None)
                })?;
                match got {
                    Ok(sp) => setpoint = Some(sp),
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                    Err(WaitEnd::TimedOut) => {
                        return Err(format!("no setpoint for state {k}").into())
                    }
                }
            }
            Clock::Lockstep => {}
            Clock::Realtime => {
                if let Some(sp) = ipc::latest(&setpoint_sub)? {
                    setpoint = Some(sp);
                }
            }
        }
        let Some(sp) = setpoint else {
            continue;
        };
        let out = inner.step(&state.state(), &sp.setpoint(), schedule.dt);
        if slow_step == Some(k) {
            std::thread::sleep(Duration::from_millis(2));
        }
        let header = Header {
            t: state.header.t,
            seq,
            stamp_ns: ipc::monotonic_ns(),
            source_seq: k,
            source_stamp_ns: state.header.stamp_ns,
        };
        ipc::send(&actuator_pub, ActuatorMsg::new(header, &out, 0))?;
        waker.wake(PLANT, wake::ACTUATOR)?;
        if realtime {
            let sent = ipc::monotonic_ns();
            monitor.record(0, woke.saturating_sub(state.header.stamp_ns));
            monitor.record(1, sent.saturating_sub(woke));
            monitor.record(2, woke.saturating_sub(sp.header.stamp_ns));
            monitor.record(3, sent.saturating_sub(state.header.stamp_ns));
        }
        seq += 1;
    }
    if realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}
