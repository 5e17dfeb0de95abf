//! `igc-outer`: backstepping steps 1-2 (eqs. 22-39). On each `field` sample, takes the state it
//! was computed from and publishes `setpoint` (thrust, desired attitude and its rates).

use clap::Parser;
use igc::control::OuterLoop;
use igc::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc::msg::{service, FieldMsg, Header, SetpointMsg, StateMsg};
use igc::runtime::ProcessArgs;
use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::Duration;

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
    if !inbox.wait_start(&node, Duration::from_secs(60))? {
        return Ok(());
    }
    let mut recent: VecDeque<StateMsg> = VecDeque::with_capacity(RECENT_STATES + 1);
    let mut seq = 0u64;
    loop {
        let got = inbox.wait_for(&node, args.input_timeout(), || ipc::next(&field_sub))?;
        let field_msg = match got {
            Ok(f) => f,
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(()),
            Err(WaitEnd::TimedOut) => return Err("no field sample within the input timeout".into()),
        };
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
        ipc::send(&setpoint_pub, SetpointMsg::new(header, &setpoint))?;
        waker.wake(INNER, wake::SETPOINT)?;
        seq += 1;
    }
}
