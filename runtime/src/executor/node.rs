//! The driver of a node triggered by states (guidance, outer, inner).

use super::context::Context;
use super::producer::Producer;
use super::spin::Awaited;
use crate::ipc::{self, process, wake, Pub, Res, Sub, WaitEnd, Waker};
use crate::timing::{self, metric, MetricId, Monitor};
use igc::fault::{NodeKind, Topic};
use igc::msg::{ParamsMsg, Stamped, StateMsg, Wire};
use igc::node::{Inlet, Node};
use igc::schedule::LockstepStage;
use igc::tuning::Retuner;
use std::time::Duration;

/// Who is woken when a topic is published (the state's consumers are woken by the plant).
fn consumer_of(topic: Topic) -> (&'static str, iceoryx2::prelude::EventId) {
    match topic {
        Topic::Field => (process::OUTER, wake::FIELD),
        Topic::Setpoint => (process::INNER, wake::SETPOINT),
        Topic::Actuator | Topic::State => (process::PLANT, wake::ACTUATOR),
    }
}

/// The lockstep stage of a consumer (guidance is owed nothing).
fn stage(kind: NodeKind) -> LockstepStage {
    match kind {
        NodeKind::Guidance | NodeKind::Outer => LockstepStage::Outer,
        NodeKind::Inner => LockstepStage::Inner,
    }
}

/// What a lockstep node waits for between its steps (`super::spin`).
fn awaited_state(kind: NodeKind) -> Awaited {
    match kind {
        NodeKind::Inner => Awaited::NextState,
        NodeKind::Guidance | NodeKind::Outer => Awaited::TickState,
    }
}

/// What a lockstep node is owed before it steps (guidance: nothing).
fn awaited_input(kind: NodeKind) -> Option<Awaited> {
    match kind {
        NodeKind::Inner => Some(Awaited::Setpoint),
        NodeKind::Outer => Some(Awaited::Field),
        NodeKind::Guidance => None,
    }
}

/// The input side of a node: its subscriber and what the fault script lets through.
struct Input<T: Wire + igc::msg::Corruptible> {
    sub: Sub<T>,
    inlet: Inlet<T>,
    topic: Topic,
    /// The newest state a sample taken so far was computed from.
    newest_source: Option<u64>,
}

impl<T: Wire + igc::msg::Corruptible> Input<T> {
    /// Takes what has come; true once a sample computed from state `k` or later was among it.
    fn drain_up_to(&mut self, k: u64) -> Res<bool> {
        // A sample for state `k` may already be in the inlet: taken early, while the node
        // handled an earlier state (it ran behind its producer: one not waiting for a frozen
        // node's output), and held there until its time.
        if self.newest_source.is_some_and(|s| s >= k) {
            return Ok(true);
        }
        while let Some(sample) = ipc::next(&self.sub)? {
            let source = sample.header().source_seq;
            self.newest_source = Some(self.newest_source.map_or(source, |s| s.max(source)));
            self.inlet.push(sample);
            if source >= k {
                return Ok(true);
            }
        }
        Ok(false)
    }
}

/// Runs `node` until the end of the run, STOP or a signal; writes its failsafe report and, in
/// real time, its latency histograms.
pub fn run_node<N: Node>(cx: &mut Context, mut node: N) -> Res<()> {
    let mut driver = NodeDriver::open(cx, &node)?;
    if !cx.start()? {
        return finish(cx, &node, None);
    }
    driver.run(cx, &mut node)?;
    finish(cx, &node, (!driver.lockstep).then_some(&driver.monitor))
}

/// The real-time histograms of a node.
struct Metrics {
    wake: MetricId,
    compute: MetricId,
    /// The age of the input used: the newest one taken, or for guidance its state.
    input_age: MetricId,
    response: MetricId,
}

/// A node's ports and its view of its producer.
struct NodeDriver<N: Node> {
    params: Sub<ParamsMsg>,
    retuner: Retuner,
    states: Sub<StateMsg>,
    input: Option<Input<N::Input>>,
    output: Pub<N::Output>,
    consumer: &'static str,
    event: iceoryx2::prelude::EventId,
    waker: Waker,
    state_inlet: Inlet<StateMsg>,
    producer: Producer,
    monitor: Monitor,
    metrics: Metrics,
    lockstep: bool,
    /// Real time: how long without a triggering state before the node is starved.
    starved_after: Duration,
    period_ns: f64,
    /// `stamp_ns` of the newest input taken.
    input_stamp: u64,
    /// Real time: the end of the freeze already slept through.
    slept_through: Option<f64>,
}

impl<N: Node> NodeDriver<N> {
    fn open(cx: &Context, node: &N) -> Res<Self> {
        // Before the states: a state's parameters have always come by the time it is seen.
        let params: Sub<ParamsMsg> = ipc::subscriber(&ipc::params_topic(&cx.node, &cx.args.run)?)?;
        let states: Sub<StateMsg> = cx.subscribe(Topic::State)?;
        let input = match N::INPUT {
            Some(topic) => Some(Input {
                sub: cx.subscribe::<N::Input>(topic)?,
                inlet: Inlet::new(topic, &cx.script),
                topic,
                newest_source: None,
            }),
            None => None,
        };
        let output: Pub<N::Output> = cx.publish(N::OUTPUT)?;
        let (consumer, event) = consumer_of(N::OUTPUT);
        let response_budget = match N::KIND {
            NodeKind::Inner => Some(cx.sc.deadlines.inner_ns()),
            NodeKind::Outer => Some(cx.sc.deadlines.outer_ns()),
            NodeKind::Guidance => None,
        };
        let mut monitor = Monitor::new(cx.name);
        let metrics = Metrics {
            wake: monitor.metric(metric::WAKE, None),
            compute: monitor.metric(metric::COMPUTE, None),
            input_age: monitor.metric(metric::INPUT_AGE, None),
            response: monitor.metric(metric::RESPONSE, response_budget),
        };
        let lockstep = cx.lockstep();
        Ok(NodeDriver {
            params,
            retuner: Retuner::from_scenario(&cx.sc),
            states,
            input,
            output,
            consumer,
            event,
            waker: Waker::new(&cx.node, &cx.args.run, &[consumer])?,
            state_inlet: Inlet::new(Topic::State, &cx.script),
            producer: Producer::new(
                cx.name,
                N::INPUT.map_or("input", Topic::name),
                stage(N::KIND).wait(&cx.sc.failsafe),
                !cx.args.join,
            ),
            monitor,
            metrics,
            lockstep,
            starved_after: match (lockstep, node.starved_after()) {
                (false, Some(s)) => Duration::from_secs_f64(s),
                _ => Duration::MAX,
            },
            period_ns: match N::KIND {
                NodeKind::Inner => cx.schedule.dt,
                _ => cx.schedule.dt_outer(),
            } * 1e9,
            input_stamp: 0,
            slept_through: None,
        })
    }

    /// Until the final state, STOP or a signal.
    fn run(&mut self, cx: &mut Context, node: &mut N) -> Res<()> {
        let (lockstep, steps) = (self.lockstep, cx.schedule.steps);
        while let Some(state) = self.next_state(cx, node)? {
            let (k, t) = (state.header.seq, state.header.t);
            if k >= steps {
                break; // the final state: nothing is computed from it
            }
            let woke = ipc::monotonic_ns();
            if let Some(until) = cx.script.frozen_until(N::KIND, t) {
                if !lockstep && self.slept_through != Some(until) {
                    // A real hang: no beat, no output, for as long as the freeze lasts (once:
                    // the states queued meanwhile fall in the same freeze).
                    timing::sleep_until(woke + ((until - t) * 1e9) as u64);
                    self.slept_through = Some(until);
                }
                continue;
            }
            while let Some(m) = ipc::next(&self.params)? {
                self.retuner.take(&m.change());
            }
            if let Some(tuned) = self.retuner.due(state.param_rev) {
                node.retune(&tuned);
            }
            if !self.take_input(cx, node, &state)? {
                break;
            }
            let ready = ipc::monotonic_ns();
            let published = match node.step(&state) {
                Some(out) => self.publish(out).map(|()| true)?,
                None => false,
            };
            cx.heartbeat.progress(k, t)?;
            let owed_waited = self.input.is_some() && node.owed_input(&state);
            if lockstep && !self.producer.alive && !owed_waited && !self.states.has_samples()? {
                // Without the producer: real-time pace once caught up, so a failsafe lasts in
                // plant time about as long as the outage does on the wall clock.
                timing::sleep_until(ipc::monotonic_ns() + self.period_ns as u64);
            }
            if !lockstep && published {
                self.record(&state, woke, ready);
            }
        }
        Ok(())
    }

    /// The next state that triggers a step (every one is seen: the fault script counts them);
    /// a starved node's output meanwhile. `None` on STOP or a signal.
    fn next_state(&mut self, cx: &mut Context, node: &mut N) -> Res<Option<StateMsg>> {
        let steps = cx.schedule.steps;
        loop {
            let (states, inlet) = (&self.states, &mut self.state_inlet);
            let got = cx.wait_spinning(awaited_state(N::KIND), self.starved_after, || {
                while let Some(s) = ipc::next(states)? {
                    if let Some(s) = inlet.pass(s) {
                        if s.header.seq >= steps || node.triggered_by(s.header.seq) {
                            return Ok(Some(s));
                        }
                    }
                }
                Ok(None)
            })?;
            match got {
                Ok(s) => return Ok(Some(s)),
                Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(None),
                Err(WaitEnd::TimedOut) => {
                    if let Some(out) = node.starved() {
                        self.publish(out)?;
                    }
                }
            }
        }
    }

    /// Takes the node's input for `state`: waits for the sample owed (lockstep: while its
    /// producer answers; real time: the node's own wait), then hands the node what is due.
    /// False on STOP or a signal.
    fn take_input(&mut self, cx: &mut Context, node: &mut N, state: &StateMsg) -> Res<bool> {
        let Some(input) = self.input.as_mut() else {
            return Ok(true);
        };
        let (k, t) = (state.header.seq, state.header.t);
        let (lockstep, producer) = (self.lockstep, &mut self.producer);
        let owed = node.owed_input(state) && !cx.script.unpublished(input.topic, t, cx.schedule.dt);
        let wait = if lockstep && owed && producer.alive {
            producer.wait
        } else if lockstep && owed {
            // Without the producer, one period for each owed sample: real-time pace, and
            // lockstep again as soon as a sample is on time.
            Duration::from_nanos(self.period_ns as u64)
        } else if !lockstep && owed {
            Duration::from_secs_f64(node.realtime_input_wait())
        } else {
            Duration::ZERO
        };
        let reached = if wait.is_zero() {
            input.drain_up_to(k)?
        } else {
            let ready = || Ok(input.drain_up_to(k)?.then_some(()));
            let got = match awaited_input(N::KIND) {
                Some(what) if lockstep && owed && producer.alive => {
                    cx.wait_spinning(what, wait, ready)?
                }
                _ => cx.wait_for(wait, ready)?,
            };
            match got {
                Ok(()) => true,
                Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(false),
                Err(WaitEnd::TimedOut) => {
                    if lockstep && producer.alive {
                        producer.lost(k);
                    }
                    false
                }
            }
        };
        if lockstep && reached && owed {
            producer.back(k);
        }
        while let Some(sample) = input.inlet.pop(t) {
            self.input_stamp = sample.header().stamp_ns;
            node.take(&sample);
        }
        Ok(true)
    }

    /// Real time: the latencies of a step that published.
    fn record(&mut self, state: &StateMsg, woke: u64, ready: u64) {
        let (monitor, m) = (&mut self.monitor, &self.metrics);
        let sent = ipc::monotonic_ns();
        monitor.record(m.wake, woke.saturating_sub(state.header.stamp_ns));
        monitor.record(m.compute, sent.saturating_sub(ready));
        let used = if N::INPUT.is_some() {
            self.input_stamp
        } else {
            state.header.stamp_ns
        };
        if used > 0 {
            monitor.record(m.input_age, ready.saturating_sub(used));
        }
        monitor.record(m.response, sent.saturating_sub(state.header.stamp_ns));
    }

    fn publish(&self, out: N::Output) -> Res<()> {
        publish(&self.output, &self.waker, self.consumer, self.event, out)
    }
}

fn publish<T: Wire>(
    output: &Pub<T>,
    waker: &Waker,
    consumer: &str,
    event: iceoryx2::prelude::EventId,
    mut sample: T,
) -> Res<()> {
    sample.header_mut().stamp_ns = ipc::monotonic_ns();
    ipc::send(output, sample)?;
    waker.wake(consumer, event)
}

fn finish<N: Node>(cx: &Context, node: &N, monitor: Option<&Monitor>) -> Res<()> {
    cx.write_fault_log(node.fault_log())?;
    if let Some(m) = monitor {
        cx.write_latency(m)?;
    }
    Ok(())
}
