//! `igc-inner`: backstepping steps 3-4 (eqs. 40-47; step 3 only in rate mode). Triggered by
//! each new `state`, as a rate loop is by its gyro; publishes `actuator`.
//!
//! Lockstep: on every `divider`-th state it waits for the setpoint computed from that state;
//! otherwise, and always in real time, it uses the newest setpoint.
//!
//! Watchdogs: a setpoint older than `failsafe.setpoint_budget_ms` (plant time) holds a level
//! attitude at hover thrust, then descends ([`SetpointGuard`]); no state for
//! `failsafe.state_budget_ms` (wall) sends the safe command: the last command, held open loop
//! (it carries the integral action's disturbance compensation), or hover thrust, no torque and
//! zero rates before the first;
//! invalid samples are rejected, counted, and treated as missing. The code rides in `actuator`.

use clap::Parser;
use igc::control::{InnerLoop, InnerOutput, Setpoint};
use igc::failsafe::{
    actuation_is_valid, as_output, command_without_state, safe_command, FaultLog, SetpointGuard,
    INVALID_INPUT, STATE_STALE,
};
use igc::msg::{
    check, service, ActuatorMsg, Corruptible, Corruption, Header, SetpointMsg, StateMsg,
};
use igc::vehicle::Vehicle;
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc_runtime::timing::{self, metric, Monitor};
use std::process::ExitCode;
use std::time::Duration;

fn main() -> ExitCode {
    igc_runtime::args::run_process("inner", run)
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
    let vehicle = Vehicle::from_spec(&sc.vehicle);
    let mut guard = SetpointGuard::new(&sc);
    let mut faults = FaultLog::new(INNER);
    let corruption = Corruption::from_env(service::ACTUATOR);
    // The newest valid setpoint; none before the first (real time: no command until then).
    let mut setpoint: Option<Setpoint> = None;
    let mut setpoint_stamp = 0u64;
    // Lockstep: false once the outer loop owed a setpoint and did not send it within
    // `lockstep_wait`; setpoints are then taken as they come until one is on time again.
    // A restarted inner loop joins a running set: it takes setpoints as they come until one is
    // on time, instead of waiting for the first tick's (sent before it subscribed, maybe).
    let mut outer_alive = !args.join;
    let state_wait = if realtime {
        sc.failsafe.state_budget()
    } else {
        // Longer than anyone else waits: the plant only stops publishing when it is gone.
        sc.failsafe.lockstep_wait(4)
    };
    let mut last_state: Option<StateMsg> = None;
    // The last command computed from a valid state; held (open loop) while there is no state.
    let mut last_out: Option<InnerOutput> = None;
    let without_state =
        |last: Option<InnerOutput>| command_without_state(last.as_ref(), sc.control.mode, &vehicle);
    let mut starved_since = std::time::Instant::now();
    let mut seq = 0u64;
    let publish = |header: Header, out: &InnerOutput, code: u8| -> Res<()> {
        let mut msg = ActuatorMsg::new(header, out, code);
        msg.corrupt_if(corruption);
        ipc::send(&actuator_pub, msg)?;
        waker.wake(PLANT, wake::ACTUATOR)
    };
    loop {
        // Every state in order, as a rate loop takes every gyro sample: after a stall (this VM
        // stalls for tens of ms at times) the backlog is worked off and the plant applies the
        // newest command.
        let got = inbox.wait_for(&node, state_wait, || ipc::next(&state_sub))?;
        let state = match got {
            Ok(s) => s,
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
            Err(WaitEnd::TimedOut) => {
                // No state within budget: the safe command, flagged, once per budget.
                if starved_since.elapsed() > args.input_timeout() {
                    return Err("no state within the input timeout".into());
                }
                if let Some(last) = last_state {
                    faults.update(last.header.t, STATE_STALE);
                    let header = Header {
                        t: last.header.t,
                        seq,
                        stamp_ns: ipc::monotonic_ns(),
                        source_seq: last.header.seq,
                        source_stamp_ns: last.header.stamp_ns,
                    };
                    publish(header, &without_state(last_out), STATE_STALE)?;
                    seq += 1;
                }
                continue;
            }
        };
        starved_since = std::time::Instant::now();
        let woke = ipc::monotonic_ns();
        let k = state.header.seq;
        if k >= schedule.steps {
            // The final state: nothing is computed from it.
            break;
        }
        let header = |stamp_ns| Header {
            t: state.header.t,
            seq,
            stamp_ns,
            source_seq: k,
            source_stamp_ns: state.header.stamp_ns,
        };
        if !check::state(&state) {
            // Nothing can be computed from it; the plant is owed an answer (lockstep).
            faults.reject("state", state.header.t);
            let code = STATE_STALE | INVALID_INPUT;
            faults.update(state.header.t, code);
            let safe = without_state(last_out);
            publish(header(ipc::monotonic_ns()), &safe, code)?;
            seq += 1;
            continue;
        }
        last_state = Some(state);
        let mut code = 0;
        let mut take = |sp: &SetpointMsg, code: &mut u8| {
            if check::setpoint(sp) {
                setpoint = Some(sp.setpoint());
                setpoint_stamp = sp.header.stamp_ns;
            } else {
                faults.reject("setpoint", sp.header.t);
                *code |= INVALID_INPUT;
            }
        };
        match args.clock {
            Clock::Lockstep if outer_alive && k % schedule.divider == 0 => {
                let got = inbox.wait_for(&node, sc.failsafe.lockstep_wait(2), || {
                    ipc::next_computed_from(&setpoint_sub, k)
                })?;
                match got {
                    Ok(sp) => take(&sp, &mut code),
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                    Err(WaitEnd::TimedOut) => {
                        outer_alive = false;
                        igc::say!(
                            "inner: no setpoint for state {k} within {} ms: going on without waiting",
                            sc.failsafe.lockstep_wait(2).as_millis()
                        );
                    }
                }
            }
            Clock::Lockstep if outer_alive => {}
            Clock::Lockstep => {
                while let Some(sp) = ipc::next(&setpoint_sub)? {
                    take(&sp, &mut code);
                    if sp.header.source_seq == k {
                        outer_alive = true;
                        igc::say!("inner: setpoints are back at state {k}: lockstep again");
                    }
                }
            }
            Clock::Realtime => {
                while let Some(sp) = ipc::next(&setpoint_sub)? {
                    take(&sp, &mut code);
                }
            }
        }
        if setpoint.is_none() && realtime {
            continue;
        }
        let x = state.state();
        let (sp, guard_code) = guard.setpoint(&x, setpoint.as_ref());
        code |= guard_code;
        let mut out = inner.step(&x, &sp, schedule.dt);
        if slow_step == Some(k) {
            std::thread::sleep(Duration::from_millis(2));
        }
        if !actuation_is_valid(&out.actuation) {
            // Never hand a non-finite command on, whatever produced it.
            out = as_output(safe_command(sc.control.mode, &vehicle));
            code |= INVALID_INPUT;
        }
        faults.update(x.t, code);
        last_out = Some(out);
        publish(header(ipc::monotonic_ns()), &out, code)?;
        if !realtime && !outer_alive && !state_sub.has_samples()? {
            // Lockstep without the outer loop: real-time pace once caught up, so the failsafe
            // lasts in plant time about as long as the outage does on the wall clock.
            timing::sleep_until(ipc::monotonic_ns() + (schedule.dt * 1e9) as u64);
        }
        if realtime {
            let sent = ipc::monotonic_ns();
            monitor.record(0, woke.saturating_sub(state.header.stamp_ns));
            monitor.record(1, sent.saturating_sub(woke));
            monitor.record(2, woke.saturating_sub(setpoint_stamp));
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
