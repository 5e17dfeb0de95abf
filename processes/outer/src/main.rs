//! `igc-outer`: backstepping steps 1-2 (eqs. 22-39). Publishes `setpoint` (thrust, desired
//! attitude and its rates) from a state and the field computed from it.
//!
//! Lockstep: on every `divider`-th state it waits for that state's field. Real time: on each
//! field sample, with the state it was computed from.
//!
//! Watchdog: a field older than `failsafe.field_budget_ms` (plant time) is replaced by a hover
//! field at the last position ([`FieldGuard`]); in real time the loop then runs on its own clock
//! (1.5 periods without a field). Invalid samples are rejected, counted and treated as missing.

use clap::Parser;
use igc::control::{OuterLoop, Setpoint};
use igc::failsafe::{FaultLog, FieldGuard, INVALID_INPUT};
use igc::field::FieldSample;
use igc::msg::{check, service, Corruptible, Corruption, FieldMsg, Header, SetpointMsg, StateMsg};
use igc_runtime::args::Clock;
use igc_runtime::args::ProcessArgs;
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc_runtime::timing::{self, metric, Monitor};
use std::collections::VecDeque;
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    igc_runtime::args::run_process("outer", run)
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
    let mut guard = FieldGuard::new(&sc);
    let mut faults = FaultLog::new(OUTER);
    let corruption = Corruption::from_env(service::SETPOINT);
    // The newest valid field sample.
    let mut field: Option<FieldSample> = None;
    // Lockstep: false once guidance owed a field and did not send it within `lockstep_wait`.
    // A restarted outer loop takes fields as they come until one is on time (see inner).
    let mut guidance_alive = !args.join;
    let mut last_setpoint: Option<Setpoint> = None;
    let mut seq = 0u64;
    // Real time: without a field for 1.5 periods, the loop runs on its own clock.
    let field_wait = Duration::from_secs_f64(1.5 * schedule.dt_outer());
    loop {
        let mut code = 0;
        let (state, woke, field_stamp) = match args.clock {
            Clock::Lockstep => {
                // Every `divider`-th state is a tick; its field is owed by guidance.
                let got = inbox.wait_for(&node, args.input_timeout(), || {
                    while let Some(s) = ipc::next(&state_sub)? {
                        if s.header.seq % schedule.divider == 0 {
                            return Ok(Some(s));
                        }
                    }
                    Ok(None)
                })?;
                let state = match got {
                    Ok(s) => s,
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                    Err(WaitEnd::TimedOut) => {
                        return Err("no state within the input timeout".into())
                    }
                };
                let k = state.header.seq;
                if k >= schedule.steps {
                    break;
                }
                // An invalid state gets no field (guidance skips it): nothing to wait for.
                if guidance_alive && check::state(&state) {
                    let got = inbox.wait_for(&node, sc.failsafe.lockstep_wait(1), || {
                        ipc::next_computed_from(&field_sub, k)
                    })?;
                    match got {
                        Ok(f) => take(&f, &mut field, &mut faults, &mut code),
                        Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                        Err(WaitEnd::TimedOut) => {
                            guidance_alive = false;
                            igc::say!(
                                "outer: no field for state {k} within {} ms: going on without waiting",
                                sc.failsafe.lockstep_wait(1).as_millis()
                            );
                        }
                    }
                } else {
                    while let Some(f) = ipc::next(&field_sub)? {
                        take(&f, &mut field, &mut faults, &mut code);
                        if f.header.source_seq == k {
                            guidance_alive = true;
                            igc::say!("outer: fields are back at state {k}: lockstep again");
                        }
                    }
                }
                (state, ipc::monotonic_ns(), None)
            }
            Clock::Realtime => {
                let got = inbox.wait_for(&node, field_wait, || ipc::next(&field_sub))?;
                let field_msg = match got {
                    Ok(f) => Some(f),
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                    Err(WaitEnd::TimedOut) => None,
                };
                let woke = ipc::monotonic_ns();
                // The state the field was computed from was published before it: it is
                // queued. Without a field, the newest state.
                let wanted = field_msg.map_or(u64::MAX, |f| f.header.source_seq);
                while let Some(s) = ipc::next(&state_sub)? {
                    if recent.len() == RECENT_STATES {
                        recent.pop_front();
                    }
                    recent.push_back(s);
                    if s.header.seq >= wanted {
                        break;
                    }
                }
                let state = match field_msg {
                    Some(f) => {
                        take(&f, &mut field, &mut faults, &mut code);
                        recent
                            .iter()
                            .rev()
                            .find(|s| s.header.seq == wanted)
                            .copied()
                    }
                    None => recent.back().copied(),
                };
                let Some(state) = state else {
                    continue;
                };
                if state.header.seq >= schedule.steps {
                    break;
                }
                (state, woke, field_msg.map(|f| f.header.stamp_ns))
            }
        };
        let header = Header {
            t: state.header.t,
            seq,
            stamp_ns: 0,
            source_seq: state.header.seq,
            source_stamp_ns: state.header.stamp_ns,
        };
        let setpoint = if check::state(&state) {
            let x = state.state();
            if field_stamp.is_none()
                && realtime
                && field
                    .as_ref()
                    .is_some_and(|f| x.t - f.t <= sc.failsafe.field_budget())
            {
                // Real time, a field merely late (within budget): wait for it rather than
                // compute twice in one period; the loop runs on its own clock only once the
                // field is stale (hover).
                continue;
            }
            let (f, guard_code) = guard.field(&x, field.as_ref());
            code |= guard_code;
            let sp = outer.step(&x, &f, schedule.dt_outer());
            if check::setpoint(&SetpointMsg::new(header, &sp, 0)) {
                last_setpoint = Some(sp);
                sp
            } else {
                // Never hand a non-finite setpoint on: the last good one, flagged.
                code |= INVALID_INPUT;
                match last_setpoint {
                    Some(sp) => sp,
                    None => continue,
                }
            }
        } else {
            // Nothing can be computed from it: the last setpoint again, flagged (the inner
            // loop is owed a setpoint in lockstep).
            faults.reject("state", state.header.t);
            code |= INVALID_INPUT;
            match last_setpoint {
                Some(sp) => sp,
                None => continue,
            }
        };
        faults.update(state.header.t, code);
        let mut msg = SetpointMsg::new(
            Header {
                // A setpoint sent again keeps its own time: its age stays honest.
                t: setpoint.t,
                stamp_ns: ipc::monotonic_ns(),
                ..header
            },
            &setpoint,
            code,
        );
        msg.corrupt_if(corruption);
        ipc::send(&setpoint_pub, msg)?;
        waker.wake(INNER, wake::SETPOINT)?;
        if !realtime && !guidance_alive && !state_sub.has_samples()? {
            // Lockstep without guidance: real-time pace once caught up (see the inner loop).
            timing::sleep_until(ipc::monotonic_ns() + (schedule.dt_outer() * 1e9) as u64);
        }
        if realtime {
            let sent = ipc::monotonic_ns();
            if let Some(stamp) = field_stamp {
                monitor.record(0, woke.saturating_sub(stamp));
            }
            monitor.record(1, sent.saturating_sub(woke));
            monitor.record(2, woke.saturating_sub(state.header.stamp_ns));
            monitor.record(3, sent.saturating_sub(state.header.stamp_ns));
        }
        seq += 1;
    }
    faults.write(&args.out)?;
    if realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}

/// Takes a field sample when it passes the input checks; counts and flags it otherwise.
fn take(f: &FieldMsg, field: &mut Option<FieldSample>, faults: &mut FaultLog, code: &mut u8) {
    match f.sample().filter(|_| check::field(f)) {
        Some(sample) => *field = Some(sample),
        None => {
            faults.reject("field", f.header.t);
            *code |= INVALID_INPUT;
        }
    }
}
