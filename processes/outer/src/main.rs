//! `igc-outer`: backstepping steps 1-2 (eqs. 22-39). On each `field` sample, takes the state it
//! was computed from and publishes `setpoint` (thrust, desired attitude and its rates).

use clap::Parser;
use igc::control::OuterLoop;
use igc::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc::msg::{service, FieldMsg, Header, SetpointMsg, StateMsg};
use igc::runtime::Clock;
use igc::runtime::ProcessArgs;
use igc::timing::{metric, Monitor};
use std::collections::VecDeque;
use std::process::ExitCode;

fn main() -> ExitCode {
    igc::runtime::run_process("outer", run)
}

/// States kept to find the one a field sample was computed from.
const RECENT_STATES: usize = 64;

fn run() -> Res<()> {
    let args = ProcessArgs::parse();
    let (sc, schedule) = args.load()?;
    let node = ipc::node(&args.run, OUTER)?;
    let state_sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &args.run, service::STATE)?)?;
    let field_sub = ipc::subscriber(&ipc::topic::<FieldMsg>(&node, &args.run, service::FIELD)?)?;
    let setpoint_pub = ipc::publisher(&ipc::topic::<SetpointMsg>(
        &node,
        &args.run,
        service::SETPOINT,
    )?)?;
    let inbox = Inbox::new(&node, &args.run, OUTER)?;
    let waker = Waker::new(&node, &args.run, &[INNER])?;
    let mut outer = OuterLoop::from_scenario(&sc);
    if !args.wait_start(&inbox, &node)? {
        return Ok(());
    }
    args.enter_realtime(OUTER);
    let realtime = args.clock == Clock::Realtime;
    // wake (field published -> loop runs), compute, input_age (state), response (state ->
    // setpoint published; budget `deadlines.outer_ms`).
    let mut monitor = Monitor::new(
        OUTER,
        &[
            (metric::WAKE, None),
            (metric::COMPUTE, None),
            (metric::INPUT_AGE, None),
            ("response", Some(sc.deadlines.outer_ns())),
        ],
    );
    let mut recent: VecDeque<StateMsg> = VecDeque::with_capacity(RECENT_STATES + 1);
    let mut seq = 0u64;
    loop {
        let got = inbox.wait_for(&node, args.input_timeout(), || ipc::next(&field_sub))?;
        let field_msg = match got {
            Ok(f) => f,
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
            Err(WaitEnd::TimedOut) => return Err("no field sample within the input timeout".into()),
        };
        let woke = ipc::monotonic_ns();
        let field = field_msg
            .sample()
            .ok_or("field sample with an unknown mode")?;
        // The state the field was computed from was published before the field: it is queued.
        let wanted = field_msg.header.source_seq;
        while let Some(s) = ipc::next(&state_sub)? {
            if recent.len() == RECENT_STATES {
                recent.pop_front();
            }
            recent.push_back(s);
            if s.header.seq >= wanted {
                break;
            }
        }
        let Some(state) = recent
            .iter()
            .rev()
            .find(|s| s.header.seq == wanted)
            .copied()
        else {
            return Err(format!(
                "state {wanted} of field sample {} not received",
                field_msg.header.seq
            )
            .into());
        };
        let setpoint = outer.step(&state.state(), &field, schedule.dt_outer());
        let header = Header {
            t: state.header.t,
            seq,
            stamp_ns: ipc::monotonic_ns(),
            source_seq: wanted,
            source_stamp_ns: state.header.stamp_ns,
        };
        ipc::send(&setpoint_pub, SetpointMsg::new(header, &setpoint, 0))?;
        waker.wake(INNER, wake::SETPOINT)?;
        if realtime {
            let sent = ipc::monotonic_ns();
            monitor.record(0, woke.saturating_sub(field_msg.header.stamp_ns));
            monitor.record(1, sent.saturating_sub(woke));
            monitor.record(2, woke.saturating_sub(state.header.stamp_ns));
            monitor.record(3, sent.saturating_sub(state.header.stamp_ns));
        }
        seq += 1;
    }
    if realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}
