//! The driver of the source of the chain: the plant steps on the commands it is owed
//! (lockstep) or on absolute deadlines (real time), and paces a lockstep run to its recorder.

use super::context::Context;
use super::producer::Producer;
use crate::heartbeat::{Watch, NO_PROGRESS};
use crate::ipc::{self, process::*, wake, Pub, Res, Sub, WaitEnd, Waker};
use crate::timing::{self, metric, Monitor};
use igc::fault::Topic;
use igc::msg::{ActuatorMsg, StateMsg};
use igc::node::{Inlet, PlantNode};
use igc::schedule::LockstepStage;
use std::time::{Duration, Instant};

/// Lockstep: the plant does not publish a state more than this many states ahead of the
/// newest one the recorder has taken (its queues hold 4096): the recorder loses nothing, and a
/// stalled recorder slows the run instead of stopping it.
pub const RECORDER_LAG: u64 = 2048;

/// The commands' side of the plant.
struct Commands {
    sub: Sub<ActuatorMsg>,
    inlet: Inlet<ActuatorMsg>,
}

impl Commands {
    /// Takes what has come; true once the command computed from state `k` was among it.
    fn drain_up_to(&mut self, k: u64) -> Res<bool> {
        let mut reached = false;
        while let Some(a) = ipc::next(&self.sub)? {
            reached |= a.header.source_seq >= k;
            self.inlet.push(a);
            if reached {
                break;
            }
        }
        Ok(reached)
    }
}

pub fn run_plant(cx: &mut Context, mut plant: PlantNode) -> Res<()> {
    let states: Pub<StateMsg> = cx.publish(Topic::State)?;
    let mut commands = Commands {
        sub: cx.subscribe(Topic::Actuator)?,
        inlet: Inlet::new(Topic::Actuator, &cx.script),
    };
    let waker = Waker::new(&cx.node, &cx.args.run, &[GUIDANCE, OUTER, INNER, RECORDER])?;
    let mut recorder = Watch::new(&cx.node, &cx.args.run, RECORDER)?;
    let mut commander = Producer::new(
        cx.name,
        "command",
        LockstepStage::Plant.wait(&cx.sc.failsafe),
        true,
    );
    let mut monitor = Monitor::new(cx.name);
    let m_wake = monitor.metric(metric::WAKE, None);
    let m_compute = monitor.metric(metric::COMPUTE, None);
    let m_input_age = monitor.metric(metric::INPUT_AGE, None);
    let m_s2a = monitor.metric(metric::SENSOR_TO_ACTUATOR, Some(cx.sc.deadlines.inner_ns()));
    let lockstep = cx.lockstep();
    if cx.start()? {
        let started_ns = ipc::monotonic_ns();
        let dt_ns = (cx.schedule.dt * 1e9).round() as u64;
        let mut command_stamp: Option<u64> = None;
        loop {
            let mut state = plant.state();
            let (k, t) = (state.header.seq, state.header.t);
            if lockstep && !pace_to_recorder(cx, &mut recorder, k)? {
                break;
            }
            let stamp = ipc::monotonic_ns();
            state.header.stamp_ns = stamp;
            state.header.source_stamp_ns = stamp;
            ipc::send(&states, state)?;
            cx.heartbeat.progress(k, t)?;
            if plant.done() {
                break;
            }
            waker.wake(INNER, wake::STATE)?;
            if cx.schedule.is_tick(k) {
                waker.wake(GUIDANCE, wake::OUTER_TICK)?;
                waker.wake(OUTER, wake::OUTER_TICK)?;
            }
            if lockstep {
                let owed = !cx.script.withheld(Topic::Actuator, t);
                // Without the inner loop, one period for each command: real-time pace, and
                // lockstep again as soon as a command is on time.
                let wait = match (owed, commander.alive) {
                    (true, true) => commander.wait,
                    (_, false) => Duration::from_nanos(dt_ns),
                    (false, true) => Duration::ZERO,
                };
                match cx.wait_for(wait, || Ok(commands.drain_up_to(k)?.then_some(())))? {
                    Ok(()) if owed => commander.back(k),
                    Ok(()) => {}
                    Err(WaitEnd::TimedOut) if owed && commander.alive => commander.lost(k),
                    Err(WaitEnd::TimedOut) => {}
                    Err(WaitEnd::Stopped | WaitEnd::Terminated) => break,
                }
            } else {
                let deadline = started_ns + (k + 1) * dt_ns;
                timing::sleep_until(deadline);
                let woke = ipc::monotonic_ns();
                monitor.record(m_wake, woke.saturating_sub(deadline));
                if cx.stopped_now()? {
                    break;
                }
                while let Some(a) = ipc::next(&commands.sub)? {
                    monitor.record(
                        m_s2a,
                        a.header.stamp_ns.saturating_sub(a.header.source_stamp_ns),
                    );
                    command_stamp = Some(a.header.stamp_ns);
                    commands.inlet.push(a);
                }
                if let Some(stamp) = command_stamp {
                    monitor.record(m_input_age, woke.saturating_sub(stamp));
                }
            }
            while let Some(a) = commands.inlet.pop(t) {
                plant.take(&a);
            }
            let before_step = ipc::monotonic_ns();
            plant.step();
            if !lockstep {
                monitor.record(m_compute, ipc::monotonic_ns().saturating_sub(before_step));
            }
        }
    }
    plant.fault_log().write(&cx.args.out)?;
    waker.wake_all(wake::STOP)?;
    if !lockstep {
        monitor.write(&cx.args.out)?;
    }
    Ok(())
}

/// Lockstep: waits (beating) until the recorder has taken a state no more than
/// [`RECORDER_LAG`] before `k`; names a recorder that holds the run up. Without a recorder (it
/// never beat) nothing is waited for. False when the run was stopped meanwhile.
fn pace_to_recorder(cx: &mut Context, recorder: &mut Watch, k: u64) -> Res<bool> {
    // A recorder that has taken no state yet (one just restarted, or at the start) takes
    // whatever comes next: nothing to wait for.
    let caught_up = |progress: u64| progress == NO_PROGRESS || k <= progress + RECORDER_LAG;
    let Some(beat) = recorder.newest()? else {
        return Ok(true);
    };
    if caught_up(beat.header.source_seq) {
        return Ok(true);
    }
    let since = Instant::now();
    let mut named = false;
    loop {
        if !named && since.elapsed() > Duration::from_millis(500) {
            named = true;
            igc::say!(
                "plant: the recorder is {} states behind at state {k}: the run waits for it",
                k - recorder.newest()?.map_or(0, |b| b.header.source_seq.min(k))
            );
        }
        match cx.wait_for(Duration::from_millis(50), || {
            Ok(recorder
                .newest()?
                .filter(|b| caught_up(b.header.source_seq))
                .map(|_| ()))
        })? {
            Ok(()) => {
                if named {
                    igc::say!("plant: the recorder caught up; the run goes on");
                }
                return Ok(true);
            }
            Err(WaitEnd::TimedOut) => {}
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(false),
        }
    }
}
