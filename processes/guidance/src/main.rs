//! `igc-guidance`: the vector field (eqs. 7-21). The only process that knows the curve and the
//! obstacles. Reads `state`, publishes `field` (with `dF/dp`, `dF/dt`) at the outer rate.
//!
//! Lockstep: computes from every `divider`-th state, woken by the plant's outer tick.
//! Real time: every outer period from the newest state.

use clap::Parser;
use igc::failsafe::FaultLog;
use igc::field::{Guidance, VectorField};
use igc::msg::{check, service, Corruptible, Corruption, FieldMsg, Header, StateMsg};
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc_runtime::timing::{self, metric, Monitor};
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    igc_runtime::args::run_process("guidance", run)
}

fn run() -> Res<()> {
    let args = ProcessArgs::parse();
    let (sc, schedule) = args.load()?;
    let node = ipc::node(&args.run, GUIDANCE)?;
    let state_sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &args.run, service::STATE)?)?;
    let field_pub = ipc::publisher(&ipc::topic::<FieldMsg>(&node, &args.run, service::FIELD)?)?;
    let inbox = Inbox::new(&node, &args.run, GUIDANCE)?;
    let waker = Waker::new(&node, &args.run, &[OUTER])?;
    let mut guidance = Guidance::new(VectorField::from_scenario(&sc)?);
    if !args.wait_start(&inbox, &node)? {
        return Ok(());
    }
    args.enter_realtime(GUIDANCE);
    // wake (lateness against the outer period's deadline), compute, input_age (state).
    let mut monitor = Monitor::new(
        GUIDANCE,
        &[
            (metric::WAKE, None),
            (metric::COMPUTE, None),
            (metric::INPUT_AGE, None),
        ],
    );
    let mut faults = FaultLog::new(GUIDANCE);
    let corruption = Corruption::from_env(service::FIELD);
    let mut seq = 0u64;
    // Outer periods since the start (real time): the deadlines, whether or not a state came.
    let mut tick = 0u64;
    let mut last_state: Option<StateMsg> = None;
    let started_ns = ipc::monotonic_ns();
    let period_ns = (schedule.dt_outer() * 1e9).round() as u64;
    let mut woke = started_ns;
    loop {
        let state = match args.clock {
            Clock::Lockstep => {
                let got = inbox.wait_for(&node, args.input_timeout(), || {
                    while let Some(s) = ipc::next(&state_sub)? {
                        if s.header.seq % schedule.divider == 0 && s.header.seq < schedule.steps {
                            return Ok(Some(s));
                        }
                    }
                    Ok(None)
                })?;
                match got {
                    Ok(s) => s,
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                    Err(WaitEnd::TimedOut) => {
                        return Err("no state within the input timeout".into())
                    }
                }
            }
            Clock::Realtime => {
                let deadline = started_ns + tick * period_ns;
                tick += 1;
                timing::sleep_until(deadline);
                woke = ipc::monotonic_ns();
                monitor.record(0, woke.saturating_sub(deadline));
                if inbox.terminated(&node) || inbox.wait(Duration::ZERO)?.has(wake::STOP) {
                    break;
                }
                // The newest state, or the last one again when none came this period.
                match ipc::latest(&state_sub)?.or(last_state) {
                    Some(s) => s,
                    None => continue,
                }
            }
        };
        if !check::state(&state) {
            // Nothing to compute from: no field this period (outer's watchdog sees the age).
            faults.reject("state", state.header.t);
            continue;
        }
        last_state = Some(state);
        let x = state.state();
        let sample = guidance.step(&x.p, x.t);
        let header = Header {
            t: x.t,
            seq,
            stamp_ns: ipc::monotonic_ns(),
            source_seq: state.header.seq,
            source_stamp_ns: state.header.stamp_ns,
        };
        let mut msg = FieldMsg::new(header, &sample);
        if !check::field(&msg) {
            // The field itself is not finite here: publish nothing rather than a NaN.
            faults.reject("field (own output)", x.t);
            continue;
        }
        msg.corrupt_if(corruption);
        ipc::send(&field_pub, msg)?;
        waker.wake(OUTER, wake::FIELD)?;
        if args.clock == Clock::Realtime {
            monitor.record(1, ipc::monotonic_ns().saturating_sub(woke));
            monitor.record(2, woke.saturating_sub(state.header.stamp_ns));
        }
        seq += 1;
    }
    faults.write(&args.out)?;
    if args.clock == Clock::Realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}
