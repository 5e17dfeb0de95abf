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
    if !inbox.wait_start(&node, Duration::from_secs(60))? {
        return Ok(());
    }
    let mut setpoint: Option<SetpointMsg> = None;
    let mut seq = 0u64;
    loop {
        // Every state in order, as a rate loop takes every gyro sample: after a stall (this VM
        // stalls for tens of ms at times) the backlog is worked off and the plant applies the
        // newest command.
        let got = inbox.wait_for(&node, args.input_timeout(), || ipc::next(&state_sub))?;
        let state = match got {
            Ok(s) => s,
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(()),
            Err(WaitEnd::TimedOut) => return Err("no state within the input timeout".into()),
        };
        let k = state.header.seq;
        if k >= schedule.steps {
            // The final state: nothing is computed from it.
            return Ok(());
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
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(()),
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
        let header = Header {
            t: state.header.t,
            seq,
            stamp_ns: ipc::monotonic_ns(),
            source_seq: k,
            source_stamp_ns: state.header.stamp_ns,
        };
        ipc::send(&actuator_pub, ActuatorMsg::new(header, &out))?;
        waker.wake(PLANT, wake::ACTUATOR)?;
        seq += 1;
    }
}
