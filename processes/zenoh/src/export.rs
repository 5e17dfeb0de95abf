//! The export side of the gateway, on a thread of its own: it sleeps until a local producer
//! wakes a process that runs on the other part (the gateway listens on that process's wake-up
//! service in its stead, `topics::stand_ins`), or at most one poll; then it takes what every
//! exported topic has and puts it, encoded, on Zenoh. So the samples the other part computes
//! from (the state of an outer tick, a setpoint) leave as soon as they are published, and the
//! others (states between ticks, commands, parameters, for the recorder) at the next poll.
//!
//! A congested link holds this thread in its put (Zenoh's transmit queue is full) and nothing
//! else: the producers never wait for a subscriber, what they publish meanwhile waits in this
//! thread's iceoryx2 queue (`ipc::QUEUE_DEPTH`, seconds of states), and what that queue loses
//! is counted from the sequence numbers. Zenoh closes a link whose queue stays full for a
//! lease (`session`), which ends the hold; puts while there is no link reach no one (they are
//! counted `sent`: Zenoh does not tell).

use crate::counts::{add, Counts, Newest};
use crate::topics::Topic;
use crate::wire::{self, Encoded};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::{CallbackProgression, Node, SignalHandlingMode, WaitSetBuilder};
use igc::msg::{ActuatorMsg, FieldMsg, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg};
use igc_runtime::heartbeat::{self, Beat};
use igc_runtime::ipc::{self, process, Res, Sub, Svc};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;
use zenoh::Wait;

/// The Zenoh publishers of the exported topics, in their order, then the stop key's.
pub type Publishers = Vec<zenoh::pubsub::Publisher<'static>>;

/// One exported topic: its local subscriber, and what was taken from it and not yet sent.
trait Export {
    /// Takes everything queued since the last time (encoded, kept in order); the last
    /// sample's (seq, t).
    fn take(&mut self) -> Res<Option<(u64, f64)>>;
    /// Puts what was taken on the topic's Zenoh publisher.
    fn send(&mut self, publisher: &zenoh::pubsub::Publisher<'static>, counts: &Counts);
}

struct ExportPort<T: Encoded> {
    sub: Sub<T>,
    taken: Vec<Vec<u8>>,
    /// The producer numbers each sample (`header.seq`): a gap is a sample lost before it was
    /// taken. The newest seq taken.
    numbered: bool,
    last_seq: Option<u64>,
    /// Lost since the last `send`.
    lost: u64,
}

impl<T: Encoded> ExportPort<T> {
    fn boxed(sub: Sub<T>, numbered: bool) -> Box<dyn Export> {
        Box::new(ExportPort {
            sub,
            taken: Vec::new(),
            numbered,
            last_seq: None,
            lost: 0,
        })
    }
}

impl<T: Encoded> Export for ExportPort<T> {
    fn take(&mut self) -> Res<Option<(u64, f64)>> {
        let mut last = None;
        while let Some(m) = ipc::next(&self.sub)? {
            let seq = m.header().seq;
            if self.numbered {
                // A restarted producer numbers from 0 again, and a jump beyond any queue's
                // worth of a run is another stream (a probe): no loss.
                if let Some(prev) = self.last_seq.filter(|&p| seq > p && seq - p < 1 << 32) {
                    self.lost = self.lost.saturating_add(seq - prev - 1);
                }
                self.last_seq = Some(seq);
            }
            last = Some((seq, m.header().t));
            self.taken.push(wire::encode(&m));
        }
        Ok(last)
    }

    fn send(&mut self, publisher: &zenoh::pubsub::Publisher<'static>, counts: &Counts) {
        counts
            .export_lost
            .fetch_add(std::mem::take(&mut self.lost), Ordering::Relaxed);
        for bytes in self.taken.drain(..) {
            add(&counts.taken);
            match publisher.put(bytes).wait() {
                Ok(()) => add(&counts.sent),
                Err(_) => add(&counts.send_errors),
            }
        }
    }
}

fn export_port(node: &Node<Svc>, run: &str, topic: Topic) -> Res<Box<dyn Export>> {
    fn port<T: Encoded>(t: &ipc::Topic<T>, topic: Topic) -> Res<Box<dyn Export>> {
        let numbered = matches!(
            topic,
            Topic::State | Topic::Field | Topic::Setpoint | Topic::Actuator
        );
        Ok(ExportPort::boxed(ipc::subscriber(t)?, numbered))
    }
    let s = topic.service();
    match topic {
        Topic::State => port(&ipc::topic::<StateMsg>(node, run, s)?, topic),
        Topic::Field => port(&ipc::topic::<FieldMsg>(node, run, s)?, topic),
        Topic::Setpoint => port(&ipc::topic::<SetpointMsg>(node, run, s)?, topic),
        Topic::Actuator => port(&ipc::topic::<ActuatorMsg>(node, run, s)?, topic),
        Topic::Params => port::<ParamsMsg>(&ipc::params_topic(node, run)?, topic),
        Topic::ParamRequest => {
            port::<ParamRequestMsg>(&ipc::param_request_topic(node, run)?, topic)
        }
        Topic::RecorderBeat => {
            // The newest beat is all there is to forward (the service keeps one per reader).
            let t = heartbeat::topic(node, run, process::RECORDER)?;
            let sub = t
                .subscriber_builder()
                .buffer_size(1)
                .create()
                .map_err(|e| format!("watching the recorder's heartbeats: {e:?}"))?;
            Ok(ExportPort::<Beat>::boxed(sub, false))
        }
    }
}

/// The exported topics' ports, in the order of `topics`.
struct Ports {
    ports: Vec<Box<dyn Export>>,
    topics: Vec<Topic>,
    publishers: Publishers,
    counts: Arc<Vec<Counts>>,
}

impl Ports {
    /// Takes and sends what every exported topic has, the parameters between the taking and
    /// the sending of the others: the plant publishes a new set before the first state that
    /// carries its revision, so a set published before any state taken here is sent before
    /// that state (Zenoh keeps the order), and on the other part a node has it by the state it
    /// applies from. The newest state taken: (seq, t).
    fn export_all(&mut self) -> Res<Option<(u64, f64)>> {
        let mut newest = None;
        for (port, &topic) in self.ports.iter_mut().zip(&self.topics) {
            if topic != Topic::Params {
                let last = port.take()?;
                if topic == Topic::State {
                    newest = last;
                }
            }
        }
        for pass in [true, false] {
            for (i, (port, &topic)) in self.ports.iter_mut().zip(&self.topics).enumerate() {
                if (topic == Topic::Params) == pass {
                    if pass {
                        port.take()?;
                    }
                    port.send(&self.publishers[i], &self.counts[i]);
                }
            }
        }
        Ok(newest)
    }

    /// The last samples, then the stop key.
    fn flush_and_stop(&mut self) -> Res<Option<(u64, f64)>> {
        let newest = self.export_all()?;
        let stop = self
            .publishers
            .last()
            .ok_or("no publisher of the stop key")?;
        stop.put(Vec::<u8>::new())
            .wait()
            .map_err(|e| format!("putting the end of the run: {}", crate::in_words(&e)))?;
        Ok(newest)
    }
}

/// What the exporter is to do next (`Exporter::finish` sets it).
const RUNNING: u8 = 0;
const END_WITH_STOP: u8 = 1;
const END: u8 = 2;

/// What the exporter thread is given.
pub struct Plan {
    /// The run whose services are exported.
    pub run: String,
    /// The exported topics; topic `i` goes to publisher `i`.
    pub topics: Vec<Topic>,
    /// The processes whose wake-up services it listens on (`topics::stand_ins`).
    pub stand_ins: Vec<&'static str>,
    /// The longest wait between two takes.
    pub poll: Duration,
}

/// The export thread, running.
pub struct Exporter {
    thread: Option<JoinHandle<Result<(), String>>>,
    finish: Arc<AtomicU8>,
    newest: Arc<Newest>,
}

impl Exporter {
    /// Starts the thread and waits until its ports are open (their errors are this call's).
    pub fn start(plan: Plan, publishers: Publishers, counts: Arc<Vec<Counts>>) -> Res<Exporter> {
        if publishers.len() != plan.topics.len() + 1 {
            return Err(
                "the export thread needs one publisher per topic and the stop key's".into(),
            );
        }
        let finish = Arc::new(AtomicU8::new(RUNNING));
        let newest = Arc::new(Newest::default());
        let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<()>(1);
        let thread = {
            let (finish, newest) = (finish.clone(), newest.clone());
            std::thread::Builder::new()
                .name("zenoh-export".into())
                .spawn(move || {
                    export_loop(plan, publishers, counts, &finish, &newest, &ready_tx)
                        .map_err(|e| e.to_string())
                })?
        };
        match ready_rx.recv() {
            Ok(()) => Ok(Exporter {
                thread: Some(thread),
                finish,
                newest,
            }),
            // The thread ended before it said: its error is its result.
            Err(_) => Err(match thread.join() {
                Ok(Err(e)) => e,
                _ => "the gateway's export thread ended at its start".into(),
            }
            .into()),
        }
    }

    /// The newest state taken so far: (seq, t).
    pub fn newest(&self) -> Option<(u64, f64)> {
        self.newest.get()
    }

    /// The thread has ended (only an error ends it before `finish`).
    pub fn has_ended(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Ends the thread: with `stop`, after the last samples and the stop key are put. The
    /// newest state taken then, (seq, t): the last ones may have come after the gateway last
    /// looked.
    pub fn finish(mut self, stop: bool) -> Res<Option<(u64, f64)>> {
        self.finish
            .store(if stop { END_WITH_STOP } else { END }, Ordering::Release);
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => Err(e.into()),
            Some(Err(_)) => Err("the gateway's export thread panicked".into()),
            _ => Ok(self.newest.get()),
        }
    }
}

impl Drop for Exporter {
    fn drop(&mut self) {
        self.finish.store(END, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn export_loop(
    plan: Plan,
    publishers: Publishers,
    counts: Arc<Vec<Counts>>,
    finish: &AtomicU8,
    newest: &Newest,
    ready: &std::sync::mpsc::SyncSender<()>,
) -> Res<()> {
    // The ports are this thread's (iceoryx2's are not sent between threads).
    let node = ipc::node(&plan.run, igc_runtime::part::GATEWAY)?;
    let mut ports = Ports {
        ports: plan
            .topics
            .iter()
            .map(|&t| export_port(&node, &plan.run, t))
            .collect::<Res<_>>()?,
        topics: plan.topics.clone(),
        publishers,
        counts,
    };
    let listeners: Vec<Listener<Svc>> = plan
        .stand_ins
        .iter()
        .map(|&p| {
            ipc::wake_service(&node, &plan.run, p)?
                .listener_builder()
                .create()
                .map_err(|e| format!("listening on the wake-up service of {p}: {e:?}").into())
        })
        .collect::<Res<_>>()?;
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| format!("creating the export thread's wait set: {e:?}"))?;
    let _guards = listeners
        .iter()
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("waiting on the wake-up services: {e:?}"))?;
    let _ = ready.send(());
    loop {
        match finish.load(Ordering::Acquire) {
            RUNNING => {}
            END_WITH_STOP => {
                if let Some(s) = ports.flush_and_stop()? {
                    newest.set(s);
                }
                return Ok(());
            }
            _ => return Ok(()),
        }
        if listeners.is_empty() {
            std::thread::sleep(plan.poll);
        } else {
            waitset
                .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, plan.poll)
                .map_err(|e| format!("waiting for the exported topics: {e:?}"))?;
            // The wake-ups are consumed: the wait set would report them again.
            for l in &listeners {
                l.try_wait(|_| {})
                    .map_err(|e| format!("taking the wake-ups: {e:?}"))?;
            }
        }
        if let Some(s) = ports.export_all()? {
            newest.set(s);
        }
    }
}
