//! The driver of the source of the chain (the plant's slot, a [`Source`]): it publishes each
//! state, steps on the commands it is owed (lockstep) or on absolute deadlines or the peer's
//! states (real time), and paces a lockstep run to its recorder.

use super::context::Context;
use super::pace::RecorderPace;
use super::producer::Producer;
use super::source::{Pace, Source};
use super::spin::Awaited;
use crate::error::Context as _;
use crate::ipc::{self, process::*, wake, Pub, Res, Sub, WaitEnd, Waker};
use crate::timing::{self, metric, MetricId, Monitor};
use iceoryx2::port::update_connections::UpdateConnections;
use igc::fault::Topic;
use igc::msg::{service, ActuatorMsg, ParamRequestMsg, ParamsMsg, SensorMsg, StateMsg};
use igc::node::Inlet;
use igc::schedule::LockstepStage;
use igc::tuning::Tuning;
use std::time::Duration;

/// The commands' side of the slot.
struct Commands {
    sub: Sub<ActuatorMsg>,
    inlet: Inlet<ActuatorMsg>,
    /// `stamp_ns` of the newest command received.
    newest_stamp_ns: Option<u64>,
}

impl Commands {
    /// Takes what has come, each seen by `seen`; true once the command computed from state `k`
    /// was among it (`u64::MAX`: takes everything).
    fn drain_up_to(&mut self, k: u64, mut seen: impl FnMut(&ActuatorMsg)) -> Res<bool> {
        let mut reached = false;
        while let Some(a) = ipc::next(&self.sub)? {
            reached |= a.header.source_seq >= k;
            seen(&a);
            self.newest_stamp_ns = Some(a.header.stamp_ns);
            self.inlet.push(a);
            if reached {
                break;
            }
        }
        Ok(reached)
    }
}

/// The live parameters (`igc::tuning`): requests in, each change published before the state it
/// is in force from.
struct Params {
    publisher: Pub<ParamsMsg>,
    requests: Sub<ParamRequestMsg>,
    tuning: Tuning,
}

impl Params {
    fn open(cx: &Context) -> Res<Params> {
        let publisher = ipc::publisher(&ipc::params_topic(&cx.node, &cx.args.run)?)?;
        let requests = ipc::subscriber(&ipc::param_request_topic(&cx.node, &cx.args.run)?)?;
        let mut tuning = Tuning::from_scenario(&cx.sc);
        if cx.args.join {
            // Restarted: the set changed before lived in the process that died. Every node
            // goes back to the scenario's values with the first state (and counts from 0).
            ipc::send(&publisher, ParamsMsg::from(&tuning.restart(0.0)))?;
        }
        Ok(Params {
            publisher,
            requests,
            tuning,
        })
    }

    /// Before `state` is published: the changes due published, and `state` stamped with the
    /// revision in force.
    fn stamp(&mut self, state: &mut StateMsg) -> Res<()> {
        // At most REQUESTS_PER_STATE per state: the rest wait in the request queue (its
        // publisher, `igc-gcs`, keeps fewer in it than it holds), so a burst costs the loop one
        // change per state and the changes published per state are bounded.
        while self.tuning.waiting() < igc::tuning::REQUESTS_PER_STATE {
            let Some(r) = ipc::next(&self.requests)? else {
                break;
            };
            self.tuning.request(r.request());
        }
        for change in self.tuning.due(state.header.t) {
            let mut m = ParamsMsg::from(&change);
            m.header.stamp_ns = ipc::monotonic_ns();
            m.header.source_seq = state.header.seq;
            ipc::send(&self.publisher, m)?;
            igc::say!(
                "plant: parameter {}: {} (rev {}, t = {} s)",
                igc::tuning::Param::from_index(m.param).map_or("?", |p| p.name()),
                if m.status == igc::tuning::status::APPLIED {
                    format!("{} -> {}", m.previous, m.requested)
                } else {
                    format!("{} refused", m.requested)
                },
                m.rev,
                state.header.t
            );
        }
        // A subscriber that joined since (a restarted node) gets the set in force now.
        self.publisher
            .update_connections()
            .context("delivering the parameters to a new subscriber")?;
        state.param_rev = self.tuning.rev();
        Ok(())
    }
}

/// Real-time histograms.
struct Metrics {
    /// Lateness past the deadline (only a source on deadlines has one).
    wake: Option<MetricId>,
    compute: MetricId,
    input_age: MetricId,
    sensor_to_actuator: MetricId,
}

/// Where the slot's states go.
enum Outlet {
    /// To the loops, on `state`.
    States(Pub<StateMsg>),
    /// The set flies on the estimator's process: what the sensors read of each state goes to
    /// it on `sensors`, and the states themselves, when they are the truth, on `truth` (for the
    /// recorder).
    Sensed {
        truths: Option<Pub<StateMsg>>,
        sensors: Pub<SensorMsg>,
        /// The estimator's states: the newest to the source before each step, and the final
        /// one awaited before STOP.
        estimates: Sub<StateMsg>,
    },
}

/// The slot's ports and its view of the others.
struct Driver {
    params: Params,
    outlet: Outlet,
    commands: Commands,
    waker: Waker,
    recorder: RecorderPace,
    commander: Producer,
    monitor: Monitor,
    metrics: Metrics,
    lockstep: bool,
    dt_ns: u64,
}

/// Runs `source` in the plant's slot until the final state, its own end, STOP or a signal;
/// then STOP to every other process, its failsafe report and, in real time, its latency
/// histograms.
pub fn run_plant<S: Source>(cx: &mut Context, mut source: S) -> Res<()> {
    let sensed = source.sensed().then(|| source.publishes_truth());
    let mut driver = Driver::open(cx, source.pace(), sensed)?;
    if cx.start()? {
        driver.run(cx, &mut source)?;
    }
    cx.write_fault_log(source.fault_log())?;
    driver.waker.wake_all(wake::STOP)?;
    if !driver.lockstep {
        cx.write_latency(&driver.monitor)?;
    }
    source.finish(cx)
}

impl Driver {
    /// `sensed`: the set flies on the estimator's process (`Some`), with the truth (`true`).
    fn open(cx: &Context, pace: Pace, sensed: Option<bool>) -> Res<Driver> {
        let mut monitor = Monitor::new(cx.name);
        let metrics = Metrics {
            wake: (pace == Pace::Deadlines).then(|| monitor.metric(metric::WAKE, None)),
            compute: monitor.metric(metric::COMPUTE, None),
            input_age: monitor.metric(metric::INPUT_AGE, None),
            sensor_to_actuator: monitor
                .metric(metric::SENSOR_TO_ACTUATOR, Some(cx.sc.deadlines.inner_ns())),
        };
        Ok(Driver {
            // Before the states: whoever sees a state can see the parameters it carries.
            params: Params::open(cx)?,
            outlet: match sensed {
                Some(truth) => {
                    let (run, node) = (&cx.args.run, &cx.node);
                    let truths = truth
                        .then(|| ipc::publisher(&ipc::topic(node, run, service::TRUTH)?))
                        .transpose()?;
                    Outlet::Sensed {
                        truths,
                        sensors: ipc::publisher(&ipc::topic(node, run, service::SENSORS)?)?,
                        estimates: cx.subscribe(Topic::State)?,
                    }
                }
                None => Outlet::States(cx.publish(Topic::State)?),
            },
            commands: Commands {
                sub: cx.subscribe(Topic::Actuator)?,
                inlet: Inlet::new(Topic::Actuator, &cx.script),
                newest_stamp_ns: None,
            },
            waker: Waker::new(
                &cx.node,
                &cx.args.run,
                &[ESTIMATOR, GUIDANCE, OUTER, INNER, RECORDER, GCS],
            )?,
            recorder: RecorderPace::new(cx)?,
            commander: Producer::new(
                cx.name,
                "command",
                LockstepStage::Plant.wait(&cx.sc.failsafe),
                true,
            ),
            monitor,
            metrics,
            lockstep: cx.lockstep(),
            dt_ns: (cx.schedule.dt * 1e9).round() as u64,
        })
    }

    /// Until the final state, the source's end, STOP or a signal.
    fn run<S: Source>(&mut self, cx: &mut Context, source: &mut S) -> Res<()> {
        let started_ns = ipc::monotonic_ns();
        while let Some(mut state) = source.next_state(cx)? {
            self.params.stamp(&mut state)?;
            let (k, t) = (state.header.seq, state.header.t);
            // Every 64 states is often enough against a lag of 2048 (and keeps a receive off
            // most lockstep steps).
            let pace = self.lockstep && k.is_multiple_of(64);
            if pace && !self.recorder.wait(cx, k)? {
                break;
            }
            self.publish(cx, state, source)?;
            if k >= cx.schedule.steps {
                // The final state: nothing is computed from it (but the estimate of it).
                self.await_final_estimate(cx, k)?;
                break;
            }
            self.wake_consumers(cx, k)?;
            let go_on = if self.lockstep {
                self.await_owed_command(cx, k, t)?
            } else {
                let deadline = started_ns + (k + 1) * self.dt_ns;
                self.await_realtime(cx, source.pace(), k, deadline)?
            };
            if !go_on {
                break;
            }
            while let Some(a) = self.commands.inlet.pop(t) {
                if igc::msg::check::actuator(&a) {
                    self.params.tuning.heard_phase(a.phase);
                }
                source.take(&a);
            }
            self.hand_estimate(source)?;
            let before_step = ipc::monotonic_ns();
            source.step()?;
            if !self.lockstep {
                let compute = ipc::monotonic_ns().saturating_sub(before_step);
                self.monitor.record(self.metrics.compute, compute);
            }
        }
        Ok(())
    }

    /// State `state`, stamped: to the loops, or (sensed) what the sensors read of it to the
    /// estimator, which wakes the loops with its state, and `state` as the truth.
    fn publish<S: Source>(&mut self, cx: &mut Context, mut state: StateMsg, source: &S) -> Res<()> {
        let stamp = ipc::monotonic_ns();
        state.header.stamp_ns = stamp;
        state.header.source_stamp_ns = stamp;
        match &self.outlet {
            Outlet::States(states) => ipc::send(states, state)?,
            Outlet::Sensed {
                truths, sensors, ..
            } => {
                // The truth first: whoever has state `k` can find truth `k` queued.
                if let Some(truths) = truths {
                    ipc::send(truths, state)?;
                }
                if let Some(m) = source.sensors(&state) {
                    ipc::send(sensors, m)?;
                }
            }
        }
        cx.heartbeat.progress(state.header.seq, state.header.t)?;
        Ok(())
    }

    /// Sensed: the estimator's newest state to the source, before it steps.
    fn hand_estimate<S: Source>(&mut self, source: &mut S) -> Res<()> {
        let Outlet::Sensed { estimates, .. } = &self.outlet else {
            return Ok(());
        };
        let mut newest = None;
        while let Some(s) = ipc::next(estimates)? {
            newest = Some(s);
        }
        if let Some(s) = newest {
            source.estimated(&s);
        }
        Ok(())
    }

    /// Sensed, at the final state `k`: wakes the estimator and waits (as long as for a
    /// command) until it has published its state `k`, so that STOP, which follows, finds it
    /// queued for every subscriber.
    fn await_final_estimate(&mut self, cx: &mut Context, k: u64) -> Res<()> {
        let Outlet::Sensed { estimates, .. } = &self.outlet else {
            return Ok(());
        };
        self.waker.wake(ESTIMATOR, wake::SENSORS)?;
        let seen = || {
            let mut newest = None;
            while let Some(s) = ipc::next(estimates)? {
                newest = Some(s.header.seq);
            }
            Ok(newest.filter(|&seq| seq >= k).map(|_| ()))
        };
        if let Err(WaitEnd::TimedOut) = cx.wait_for(self.commander.wait, seen)? {
            igc::say!(
                "{}: the estimator did not publish the final state {k}",
                cx.name
            );
        }
        Ok(())
    }

    fn wake_consumers(&self, cx: &Context, k: u64) -> Res<()> {
        if let Outlet::Sensed { .. } = self.outlet {
            return self.waker.wake(ESTIMATOR, wake::SENSORS);
        }
        self.waker.wake(INNER, wake::STATE)?;
        if cx.schedule.is_tick(k) {
            self.waker.wake(GUIDANCE, wake::OUTER_TICK)?;
            self.waker.wake(OUTER, wake::OUTER_TICK)?;
        }
        Ok(())
    }

    /// Lockstep: waits for the command computed from state `k` while the commander answers;
    /// without it, goes on at real-time pace so that it can rejoin. False when the run was
    /// stopped meanwhile.
    fn await_owed_command(&mut self, cx: &mut Context, k: u64, t: f64) -> Res<bool> {
        let owed = !cx.script.unpublished(Topic::Actuator, t, cx.schedule.dt);
        // Without the inner loop, one period for each command: real-time pace, and lockstep
        // again as soon as a command is on time.
        let wait = match (owed, self.commander.alive) {
            (true, true) => self.commander.wait,
            (_, false) => Duration::from_nanos(self.dt_ns),
            (false, true) => Duration::ZERO,
        };
        let commands = &mut self.commands;
        let ready = || Ok(commands.drain_up_to(k, |_| {})?.then_some(()));
        let got = if owed && self.commander.alive {
            let tick = cx.schedule.is_tick(k);
            cx.wait_spinning(Awaited::Command { tick }, wait, ready)?
        } else {
            cx.wait_for(wait, ready)?
        };
        match got {
            Ok(()) if owed => self.commander.back(k),
            Ok(()) => {}
            Err(WaitEnd::TimedOut) if owed && self.commander.alive => self.commander.lost(k),
            Err(WaitEnd::TimedOut) => {}
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(false),
        }
        Ok(true)
    }

    /// Real time: waits as `pace` says (until `deadline`, ns, or for the command computed from
    /// state `k`), then takes every command that has come. False when the run was stopped.
    fn await_realtime(&mut self, cx: &mut Context, pace: Pace, k: u64, deadline: u64) -> Res<bool> {
        match pace {
            Pace::Deadlines => {
                timing::sleep_until(deadline);
                if let Some(wake) = self.metrics.wake {
                    let late = ipc::monotonic_ns().saturating_sub(deadline);
                    self.monitor.record(wake, late);
                }
                // STOP comes with SIGINT/SIGTERM or at the end: a look every 10 ms (a syscall)
                // is enough, not every period.
                if k.is_multiple_of(10) && cx.stopped_now()? {
                    return Ok(false);
                }
            }
            Pace::Peer => {
                let period = Duration::from_nanos(self.dt_ns);
                let got = cx.wait_for(period, || Ok(self.take_timed(k)?.then_some(())))?;
                if let Err(WaitEnd::Stopped | WaitEnd::Terminated) = got {
                    return Ok(false);
                }
            }
        }
        self.take_timed(u64::MAX)?;
        if let Some(stamp) = self.commands.newest_stamp_ns {
            let age = ipc::monotonic_ns().saturating_sub(stamp);
            self.monitor.record(self.metrics.input_age, age);
        }
        Ok(true)
    }

    /// Real time: [`Commands::drain_up_to`], each command's sensor-to-actuator latency recorded.
    fn take_timed(&mut self, k: u64) -> Res<bool> {
        let (monitor, metric) = (&mut self.monitor, self.metrics.sensor_to_actuator);
        self.commands.drain_up_to(k, |a| {
            monitor.record(
                metric,
                a.header.stamp_ns.saturating_sub(a.header.source_stamp_ns),
            )
        })
    }
}
