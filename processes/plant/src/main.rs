//! `igc-plant`: the simulated vehicle. Publishes `state` at the plant rate and steps the model
//! of eqs. 3-6 with the latest `actuator` command.
//!
//! Lockstep: state `k` is published, then the plant waits for the actuator computed from state
//! `k` before it steps to `k + 1`. Real time: it steps every `dt` with the newest command.
//!
//! Watchdog: an invalid command is rejected and counted; a command older than
//! `failsafe.command_budget_ms` (plant time) sets the motors to idle ([`CommandGuard`]), flagged in
//! the state. In lockstep, a command not sent within `failsafe.lockstep_wait_ms` (wall) means the
//! inner loop is gone: the plant steps at real-time pace, so a restarted inner loop can rejoin.

use clap::Parser;
use igc::failsafe::{CommandGuard, FaultLog, INVALID_INPUT};
use igc::msg::{check, service, ActuatorMsg, Corruptible, Corruption, Header, StateMsg};
use igc::plant::{Actuation, AppliedWrench};
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use igc_runtime::timing::{self, metric, Monitor};
use std::process::ExitCode;

fn main() -> ExitCode {
    igc_runtime::args::run_process("plant", run)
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
    // The newest valid command and the plant time of the state it answers. Until the first one
    // arrives (real time only) the guard idles the motors.
    let mut latest: Option<(f64, Actuation)> = None;
    let guard = CommandGuard::new(&sc);
    let mut faults = FaultLog::new(PLANT);
    let mut rejected = false;
    // Lockstep: false once the inner loop owed a command and did not send it within
    // `lockstep_wait`; the plant then steps at real-time pace until commands come back.
    let mut commander_alive = true;
    let corruption = Corruption::from_env(service::STATE);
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
        let code = faults.code() | if rejected { INVALID_INPUT } else { 0 };
        rejected = false;
        let mut msg = StateMsg::new(header, &x, &applied, code);
        msg.corrupt_if(corruption);
        ipc::send(&state_pub, msg)?;
        if k == schedule.steps {
            break;
        }
        waker.wake(INNER, wake::STATE)?;
        match args.clock {
            Clock::Lockstep => {
                if k % schedule.divider == 0 {
                    waker.wake(GUIDANCE, wake::OUTER_TICK)?;
                    waker.wake(OUTER, wake::OUTER_TICK)?;
                }
                if commander_alive {
                    let got = inbox.wait_for(&node, sc.failsafe.lockstep_wait(3), || {
                        ipc::next_computed_from(&actuator_sub, k)
                    })?;
                    match got {
                        Ok(a) => accept(&a, &mut latest, &mut faults, &mut rejected),
                        Err(WaitEnd::Terminated) => break,
                        Err(_) => {
                            commander_alive = false;
                            igc::say!(
                                "plant: no command for state {k} within {} ms: stepping at real-time pace without it",
                                sc.failsafe.lockstep_wait(3).as_millis()
                            );
                        }
                    }
                } else {
                    timing::sleep_until(ipc::monotonic_ns() + dt_ns);
                    if inbox.terminated(&node) {
                        break;
                    }
                    while let Some(a) = ipc::next(&actuator_sub)? {
                        accept(&a, &mut latest, &mut faults, &mut rejected);
                        if a.header.source_seq == k {
                            commander_alive = true;
                            igc::say!("plant: commands are back at state {k}: lockstep again");
                        }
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
                    accept(&a, &mut latest, &mut faults, &mut rejected);
                    command_stamp = Some(a.header.stamp_ns);
                }
                if let Some(stamp) = command_stamp {
                    monitor.record(2, woke.saturating_sub(stamp));
                }
                let (command, code) = guard.command(x.t, latest);
                faults.update(x.t, code);
                applied = plant.step(&command, schedule.dt);
                monitor.record(1, ipc::monotonic_ns().saturating_sub(woke));
                continue;
            }
        }
        let (command, code) = guard.command(x.t, latest);
        faults.update(x.t, code);
        applied = plant.step(&command, schedule.dt);
    }
    faults.write(&args.out)?;
    waker.wake_all(wake::STOP)?;
    if args.clock == Clock::Realtime {
        monitor.write(&args.out)?;
    }
    Ok(())
}

/// Takes a command when it passes the input checks; counts and flags it otherwise.
fn accept(
    a: &ActuatorMsg,
    latest: &mut Option<(f64, Actuation)>,
    faults: &mut FaultLog,
    rejected: &mut bool,
) {
    match a.output().filter(|_| check::actuator(a)) {
        Some(out) => *latest = Some((a.header.t, out.actuation)),
        None => {
            faults.reject("actuator", a.header.t);
            *rejected = true;
        }
    }
}
