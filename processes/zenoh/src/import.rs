//! The import side of the gateway: each sample Zenoh delivers is published into the run, and
//! its local consumers woken as its producer would have woken them on this host, by Zenoh's own
//! thread in its callback (the ports are iceoryx2's thread-safe kind, `ipc::SharedSvc`, on the
//! same shared memory as the processes' own). So an imported sample is in the run as soon as
//! Zenoh has it, with no thread to wake on the way, and in the order Zenoh delivered it.
//!
//! Until the run starts (`start`: launched, the imports are held until START), what comes is
//! held, at most `--queue` samples (then dropped and counted), and published at the start in
//! order.

use crate::counts::{add, Counts, Newest};
use crate::topics::{self, Topic};
use crate::wire::{self, Encoded};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::Node;
use igc::msg::{ActuatorMsg, FieldMsg, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg};
use igc_runtime::heartbeat::{self, Beat};
use igc_runtime::ipc::{self, process, Res, SharedSvc, Waker, Wire};
use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

/// One imported topic: its local publisher.
trait Import: Send {
    /// Publishes the sample in `bytes`; `Ok(Err)` when they are not one (counted by the
    /// caller); the sample's (seq, t) otherwise.
    fn deliver(&mut self, bytes: &[u8]) -> Res<Result<(u64, f64), wire::WireError>>;
}

struct ImportPort<T: Encoded> {
    publisher: Publisher<SharedSvc, Wire<T>, ()>,
}

impl<T: Encoded> Import for ImportPort<T> {
    fn deliver(&mut self, bytes: &[u8]) -> Res<Result<(u64, f64), wire::WireError>> {
        let m: T = match wire::decode(bytes) {
            Ok(m) => m,
            Err(e) => return Ok(Err(e)),
        };
        // As it was: the sample is forwarded bit for bit (its stamps are the sender's clock).
        ipc::send(&self.publisher, m)?;
        let h = m.header();
        Ok(Ok((h.seq, h.t)))
    }
}

fn import_port(node: &Node<SharedSvc>, run: &str, topic: Topic) -> Res<Box<dyn Import>> {
    fn port<T: Encoded>(t: &ipc::TopicOf<SharedSvc, T>) -> Res<Box<dyn Import>> {
        Ok(Box::new(ImportPort {
            publisher: ipc::publisher(t)?,
        }))
    }
    let s = topic.service();
    match topic {
        Topic::State => port(&ipc::topic_of::<_, StateMsg>(node, run, s)?),
        Topic::Field => port(&ipc::topic_of::<_, FieldMsg>(node, run, s)?),
        Topic::Setpoint => port(&ipc::topic_of::<_, SetpointMsg>(node, run, s)?),
        Topic::Actuator => port(&ipc::topic_of::<_, ActuatorMsg>(node, run, s)?),
        Topic::Params => port::<ParamsMsg>(&ipc::params_topic(node, run)?),
        Topic::ParamRequest => port::<ParamRequestMsg>(&ipc::param_request_topic(node, run)?),
        Topic::RecorderBeat => port::<Beat>(&heartbeat::topic(node, run, process::RECORDER)?),
    }
}

/// What the importer is given.
pub struct Plan {
    /// The run the imports are published into.
    pub run: String,
    /// The imported topics; topic `j` is counted in `counts[first_count + j]`.
    pub topics: Vec<Topic>,
    /// Their Zenoh keys, for messages.
    pub keys: Vec<String>,
    /// The index in `counts` of the first imported topic (the exports come first).
    pub first_count: usize,
    /// One outer tick every `divider` states (the wake-ups of an imported state).
    pub divider: u64,
    /// The processes of this part (`None`: any): only those are woken.
    pub here: Option<&'static [&'static str]>,
    /// Samples held before the start, at most.
    pub hold_max: usize,
}

/// The ports and what is held, behind one lock: a sample is published whole before the next.
struct Inner {
    /// Kept for the ports' sake.
    _node: Node<SharedSvc>,
    ports: Vec<Box<dyn Import>>,
    waker: Waker<SharedSvc>,
    started: bool,
    held: VecDeque<(usize, Vec<u8>)>,
}

/// The import side, shared by Zenoh's callbacks and the gateway's main thread.
pub struct Importer {
    plan: Plan,
    counts: Arc<Vec<Counts>>,
    inner: Mutex<Inner>,
    newest: Newest,
    /// The first error of a publish (the callbacks cannot return it): the gateway ends on it.
    failure: Mutex<Option<String>>,
}

impl Importer {
    /// The local ports of `plan`'s topics and the notifiers of their consumers.
    pub fn new(plan: Plan, counts: Arc<Vec<Counts>>) -> Res<Arc<Importer>> {
        let node = ipc::node_of::<SharedSvc>(&plan.run, igc_runtime::part::GATEWAY)?;
        let ports = plan
            .topics
            .iter()
            .map(|&t| import_port(&node, &plan.run, t))
            .collect::<Res<Vec<_>>>()?;
        let mut targets: Vec<&'static str> = Vec::new();
        for &t in &plan.topics {
            for (p, _) in topics::wakes(t, 0, 1) {
                let here = plan.here.is_none_or(|h| h.contains(&p));
                if here && !targets.contains(&p) {
                    targets.push(p);
                }
            }
        }
        let waker = Waker::new(&node, &plan.run, &targets)?;
        Ok(Arc::new(Importer {
            plan,
            counts,
            inner: Mutex::new(Inner {
                _node: node,
                ports,
                waker,
                started: false,
                held: VecDeque::new(),
            }),
            newest: Newest::default(),
            failure: Mutex::new(None),
        }))
    }

    /// Zenoh's callback: sample `bytes` of imported topic `j`.
    pub fn offer(&self, j: usize, bytes: &[u8]) {
        let c = &self.counts[self.plan.first_count + j];
        add(&c.received);
        let Ok(mut inner) = self.inner.lock() else {
            self.fail(format!(
                "an imported {}: the import side failed before",
                self.plan.topics[j]
            ));
            return;
        };
        if !inner.started {
            if inner.held.len() < self.plan.hold_max {
                inner.held.push_back((j, bytes.to_vec()));
            } else {
                add(&c.import_dropped);
            }
            return;
        }
        self.deliver(&mut inner, j, bytes);
    }

    /// The run has started: what was held goes out, in order, then each sample as it comes.
    pub fn start(&self) {
        let Ok(mut inner) = self.inner.lock() else {
            return;
        };
        inner.started = true;
        while let Some((j, bytes)) = inner.held.pop_front() {
            self.deliver(&mut inner, j, &bytes);
        }
    }

    /// What is still held when the run ends without a start: dropped, and counted.
    pub fn discard_held(&self) {
        if let Ok(mut inner) = self.inner.lock() {
            for (j, _) in inner.held.drain(..) {
                add(&self.counts[self.plan.first_count + j].import_dropped);
            }
        }
    }

    fn fail(&self, why: String) {
        if let Ok(mut f) = self.failure.lock() {
            f.get_or_insert(why);
        }
    }

    /// The newest state published: (seq, t).
    pub fn newest(&self) -> Option<(u64, f64)> {
        self.newest.get()
    }

    /// Why a sample could not be published, once one could not.
    pub fn failure(&self) -> Option<String> {
        self.failure.lock().ok().and_then(|f| f.clone())
    }

    fn deliver(&self, inner: &mut Inner, j: usize, bytes: &[u8]) {
        let i = self.plan.first_count + j;
        let topic = self.plan.topics[j];
        let result = inner.ports[j].deliver(bytes).and_then(|d| match d {
            Ok((seq, t)) => {
                add(&self.counts[i].published);
                if topic == Topic::State {
                    self.newest.set((seq, t));
                }
                // The waker has only this part's processes: a wake-up of another is no one's.
                for (p, e) in topics::wakes(topic, seq, self.plan.divider) {
                    inner.waker.wake(p, e)?;
                }
                Ok(())
            }
            Err(e) => {
                if self.counts[i].refused.fetch_add(1, Ordering::Relaxed) == 0 {
                    igc::say!("zenoh: {}: refused: {e}", self.plan.keys[j]);
                }
                Ok(())
            }
        });
        if let Err(e) = result {
            self.fail(format!("publishing an imported {topic}: {e}"));
        }
    }
}
