//! The iceoryx2 plumbing every process shares: nodes and services named for the run, lossless
//! publishers, and the wake-up events that replace polling.
//!
//! Isolation: every service and node name carries the run id (`igc/<run>/state`), so two runs
//! on one machine never see each other's samples, and both stay visible to the stock `iox2`
//! command-line tools, which use the default configuration.
//!
//! Wake-ups: each process owns one event service, `igc/<run>/wake/<process>`. Whoever produces
//! something a process waits for notifies that service with an [`wake`] id after publishing. A
//! process therefore blocks in one place (its listener) and never polls.

use crate::error::Context;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use igc::msg;
use std::time::{Duration, Instant};

/// The iceoryx2 service type of every process's ports (inter-process, single-threaded ports).
pub type Svc = ipc::Service;
/// The same services with ports that may be shared between threads (the gateway publishes
/// from Zenoh's threads); the shared memory is the same as [`Svc`]'s, so its ports and
/// [`Svc`]'s talk to each other.
pub type SharedSvc = ipc_threadsafe::Service;
pub use crate::error::Res;
/// A publish-subscribe service of samples `T` ([`Svc`]).
pub type Topic<T> = publish_subscribe::PortFactory<Svc, Wire<T>, ()>;
/// [`Topic`] for any service type.
pub type TopicOf<S, T> = publish_subscribe::PortFactory<S, Wire<T>, ()>;
/// A publisher of samples `T`.
pub type Pub<T> = Publisher<Svc, Wire<T>, ()>;
/// A subscriber of samples `T`.
pub type Sub<T> = Subscriber<Svc, Wire<T>, ()>;

/// A sample as it lies in shared memory: the core's plain `#[repr(C)]` type under its versioned
/// name (the core knows nothing of iceoryx2).
#[repr(transparent)]
#[derive(Debug, Clone, Copy)]
pub struct Wire<T>(pub T);

// SAFETY: every `msg::Wire` type is `#[repr(C)]`, `Copy`, and holds only numbers (no pointers),
// and `repr(transparent)` keeps its layout.
unsafe impl<T: msg::Wire> ZeroCopySend for Wire<T> {
    unsafe fn type_name() -> &'static str {
        T::TYPE_NAME
    }
}

/// Event ids on the wake services.
pub mod wake {
    use iceoryx2::prelude::EventId;
    /// A new state (plant to the inner loop).
    pub const STATE: EventId = EventId::new(1);
    /// A state that starts an outer tick (plant to guidance and the outer loop).
    pub const OUTER_TICK: EventId = EventId::new(2);
    /// A new field sample (guidance to the outer loop).
    pub const FIELD: EventId = EventId::new(3);
    /// A new setpoint (outer loop to the inner loop).
    pub const SETPOINT: EventId = EventId::new(4);
    /// A new command (inner loop to the plant's slot).
    pub const ACTUATOR: EventId = EventId::new(5);
    /// A new sensor sample (the plant's slot to the estimator).
    pub const SENSORS: EventId = EventId::new(6);
    /// The launcher starts the run (every process is connected).
    pub const START: EventId = EventId::new(8);
    /// The run is over (the plant's slot after the final state, or the launcher).
    pub const STOP: EventId = EventId::new(9);
    /// Split set, launcher to its gateway: every local port is connected.
    pub const READY: EventId = EventId::new(10);
    /// Split set, gateway to its launcher: the other part is ready too; START may go.
    pub const LINK_UP: EventId = EventId::new(11);
    /// An observer's own outside source (a socket's reader thread): something came.
    pub const OUTSIDE: EventId = EventId::new(12);
}

/// The processes of the set, by their node and wake-service names.
pub mod process {
    /// The plant's slot (the simulated plant or the MAVLink bridge).
    pub const PLANT: &str = "plant";
    /// The estimator, between the plant's sensors and the loops (a set with `[sensors]` on
    /// its own plant).
    pub const ESTIMATOR: &str = "estimator";
    /// The vector-field guidance.
    pub const GUIDANCE: &str = "guidance";
    /// The outer (position) loop.
    pub const OUTER: &str = "outer";
    /// The inner (attitude) loop.
    pub const INNER: &str = "inner";
    /// The recorder (an observer).
    pub const RECORDER: &str = "recorder";
    /// The ground-station endpoint (`igc-gcs`): an observer, woken only by the plant's STOP.
    pub const GCS: &str = "gcs";
    /// Every process a single-host set may start (telemetry aside).
    pub const ALL: [&str; 6] = [PLANT, ESTIMATOR, GUIDANCE, OUTER, INNER, RECORDER];
    /// The processes a single-host set starts, in order (telemetry aside): the estimator only
    /// when the set flies on it.
    pub fn of_set(estimator: bool) -> Vec<&'static str> {
        ALL.into_iter()
            .filter(|&p| estimator || p != ESTIMATOR)
            .collect()
    }
}

/// Who subscribes to which topic (the launcher waits for exactly these before the start).
pub mod topology {
    use super::process::*;
    use igc::msg::service::*;
    /// The subscribers of each topic.
    pub const SUBSCRIBERS: [(&str, &[&str]); 4] = [
        (STATE, &[GUIDANCE, OUTER, INNER, RECORDER]),
        (FIELD, &[OUTER, RECORDER]),
        (SETPOINT, &[INNER, RECORDER]),
        (ACTUATOR, &[PLANT, RECORDER]),
    ];
    /// The one process that publishes each topic (`state` is the estimator's in a set that
    /// flies on it, which is never split).
    pub const PUBLISHER: [(&str, &str); 4] = [
        (STATE, PLANT),
        (FIELD, GUIDANCE),
        (SETPOINT, OUTER),
        (ACTUATOR, INNER),
    ];
}

/// Depth of every subscriber's queue: 4 s of states, so that the recorder, which drains every
/// few milliseconds, loses nothing to a stall of the machine.
pub const QUEUE_DEPTH: usize = 4096;

/// Longest single block in [`crate::executor::Context::wait_for`] before the input is re-checked.
pub const WAIT_SLICE: Duration = Duration::from_millis(1);

/// iceoryx2's own log: errors only, unless `IOX2_LOG_LEVEL` says otherwise.
pub fn init_logging() {
    set_log_level_from_env_or(LogLevel::Error);
    // Sleeps end within a microsecond of their deadline instead of the default 50 us slack.
    // SAFETY: PR_SET_TIMERSLACK only changes this thread's timer slack.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0);
    }
}

/// The service `igc/<run>/<topic>`.
pub fn service_name(run: &str, topic: &str) -> Res<ServiceName> {
    let full = format!("igc/{run}/{}", topic.trim_start_matches("igc/"));
    ServiceName::new(&full).context(format!("service name {full}"))
}

/// This process's node. Creating a node also removes the resources of dead nodes (iceoryx2's
/// own dead-node cleanup), so a process restarted after `kill -9` needs no manual cleanup.
/// iceoryx2 leaves SIGINT/SIGTERM alone: each process handles them itself ([`crate::signals`]).
pub fn node(run: &str, process: &str) -> Res<Node<Svc>> {
    node_of::<Svc>(run, process)
}

/// [`node`] for any service type.
pub fn node_of<S: iceoryx2::service::Service>(run: &str, process: &str) -> Res<Node<S>> {
    let name = node_name(run, process);
    let valid = NodeName::new(&name).map_err(|_| {
        format!(
            "run id {run:?}: not usable in an iceoryx2 node name ({})",
            crate::run_id::check_run_id(run)
                .err()
                .unwrap_or_else(|| "too long".into())
        )
    })?;
    NodeBuilder::new()
        .name(&valid)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<S>()
        .context(format!("creating the iceoryx2 node {name}"))
        .map_err(with_access_hint)
}

/// The node name of `process` in run `run`: `igc-<run>-<process>`.
pub fn node_name(run: &str, process: &str) -> String {
    format!("igc-{run}-{process}")
}

/// `e`, and what to do when this user cannot use iceoryx2's directory: the usual cause of a
/// node or service that cannot be created (another user ran a set first: iceoryx2 makes its
/// directory mode 0750).
fn with_access_hint(e: crate::error::Error) -> crate::error::Error {
    match access_problem() {
        Some(hint) => format!("{e}: {hint}").into(),
        None => e,
    }
}

/// Why this user cannot write iceoryx2's directory, if it cannot.
fn access_problem() -> Option<String> {
    use std::os::unix::fs::MetadataExt;
    let root = iceoryx2::config::Config::global_config()
        .global
        .root_path()
        .as_str()
        .to_string();
    let meta = std::fs::metadata(&root).ok()?;
    let c_root = std::ffi::CString::new(root.as_str()).ok()?;
    // SAFETY: access(2) on a NUL-terminated path we own.
    let ok = unsafe { libc::access(c_root.as_ptr(), libc::R_OK | libc::W_OK | libc::X_OK) } == 0;
    if ok {
        return None;
    }
    Some(format!(
        "this user (uid {}) cannot write iceoryx2's directory {root} (owner uid {}, mode {:o}): \
         runs of different users cannot share it; run as uid {}, or have that user remove {root} \
         while no run is going",
        // SAFETY: getuid(2) cannot fail.
        unsafe { libc::getuid() },
        meta.uid(),
        meta.mode() & 0o7777,
        meta.uid()
    ))
}

/// A topic with the QoS every process must agree on.
///
/// Safe overflow is on: a publisher never waits for a subscriber. A full queue loses its oldest
/// sample, so an observer that stalls (the recorder, telemetry, a stock `iox2` subscriber, a
/// paused debugger) loses samples instead of stalling the control chain, and counts them from
/// the sequence numbers. In lockstep the chain's own queues never fill (each sample is answered
/// before the next), and the plant paces the run to the recorder's heartbeat so that the
/// recorder loses nothing (see `executor`).
pub fn topic<T: msg::Wire>(node: &Node<Svc>, run: &str, topic: &str) -> Res<Topic<T>> {
    topic_keeping(node, run, topic, 0)
}

/// [`topic`] for any service type.
pub fn topic_of<S: iceoryx2::service::Service, T: msg::Wire>(
    node: &Node<S>,
    run: &str,
    topic: &str,
) -> Res<TopicOf<S, T>> {
    topic_keeping(node, run, topic, 0)
}

/// [`topic`] that keeps its newest `history` samples for a subscriber that joins later.
fn topic_keeping<S: iceoryx2::service::Service, T: msg::Wire>(
    node: &Node<S>,
    run: &str,
    topic: &str,
    history: usize,
) -> Res<TopicOf<S, T>> {
    let name = service_name(run, topic)?;
    node.service_builder(&name)
        .publish_subscribe::<Wire<T>>()
        .enable_safe_overflow(true)
        .history_size(history)
        .subscriber_max_buffer_size(QUEUE_DEPTH)
        .subscriber_max_borrowed_samples(4)
        .max_publishers(2)
        .max_subscribers(8)
        .max_nodes(12)
        .open_or_create()
        .context(format!("opening the service {name}"))
        .map_err(with_access_hint)
}

/// Changes `igc/params` keeps for a subscriber that joins later: as many as a queue holds.
/// The plant's slot publishes at most `igc::tuning::REQUESTS_PER_STATE` requested changes per
/// state (plus the scenario's script), so a recorder restarted within [`QUEUE_DEPTH`] states
/// (4 s at 1 kHz) is handed every change it missed; it drops those its `params.csv` already
/// has (by the message number) and counts any gap in `recorder.json`.
pub const PARAMS_HISTORY: usize = QUEUE_DEPTH;

/// The live parameters (`igc/params`): [`topic`]'s QoS, but the newest [`PARAMS_HISTORY`]
/// samples are kept for a subscriber that joins later (a restarted node takes the newest set
/// from them, a restarted recorder the changes it missed), and any process may publish (only
/// the plant's slot does).
pub fn params_topic<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
) -> Res<TopicOf<S, msg::ParamsMsg>> {
    topic_keeping(node, run, msg::service::PARAMS, PARAMS_HISTORY)
}

/// A ground station's parameter requests (`igc/params/request`), to the plant's slot (none
/// kept: a restarted plant must not apply an old request again).
pub fn param_request_topic<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
) -> Res<TopicOf<S, msg::ParamRequestMsg>> {
    topic_keeping(node, run, msg::service::PARAM_REQUEST, 0)
}

/// A publisher: it never blocks (see [`topic`]).
pub fn publisher<S: iceoryx2::service::Service, T: msg::Wire>(
    topic: &TopicOf<S, T>,
) -> Res<Publisher<S, Wire<T>, ()>> {
    topic
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .context(format!("creating a publisher on {}", topic.name()))
}

/// A subscriber with a queue of [`QUEUE_DEPTH`] samples (it overwrites its oldest when full:
/// see [`topic`]).
pub fn subscriber<T: msg::Wire>(topic: &Topic<T>) -> Res<Sub<T>> {
    topic
        .subscriber_builder()
        .buffer_size(QUEUE_DEPTH)
        .create()
        .context(format!("creating a subscriber on {}", topic.name()))
}

/// Publishes one sample (written in place in shared memory).
pub fn send<S: iceoryx2::service::Service, T: msg::Wire>(
    publisher: &Publisher<S, Wire<T>, ()>,
    value: T,
) -> Res<()> {
    let sample = publisher
        .loan_uninit()
        .context("publishing a sample: no shared memory to write it in")?;
    sample
        .write_payload(Wire(value))
        .send()
        .map_err(send_failed)?;
    Ok(())
}

/// A sample that could not be delivered, in words, with what usually causes it.
fn send_failed(e: iceoryx2::port::SendError) -> crate::error::Error {
    use iceoryx2::port::SendError::*;
    let what = match e {
        ConnectionBrokenSinceSenderNoLongerExists => "the publisher no longer exists",
        LoanError(_) => "no shared memory to write it in",
        ConnectionError(_) => "a subscriber could not be connected",
        ConnectionCorrupted | UnableToDeliver | InternalError => "not every subscriber got it",
    };
    format!(
        "publishing a sample: {what}: a process of the run died or its shared memory was \
         removed, or another launch uses the same run id"
    )
    .into()
}

/// Newest sample in the queue, dropping older ones.
pub fn latest<T: msg::Wire>(sub: &Sub<T>) -> Res<Option<T>> {
    let mut last = None;
    while let Some(s) = sub.receive().context("receiving a sample")? {
        last = Some(s.payload().0);
    }
    Ok(last)
}

/// Next sample in the queue.
pub fn next<T: msg::Wire>(sub: &Sub<T>) -> Res<Option<T>> {
    Ok(sub
        .receive()
        .context("receiving a sample")?
        .map(|s| s.payload().0))
}

/// The wake service of a process.
pub fn wake_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    process: &str,
) -> Res<event::PortFactory<S>> {
    let name = service_name(run, &format!("wake/{process}"))?;
    node.service_builder(&name)
        .event()
        .max_notifiers(8)
        .max_listeners(2)
        .event_id_max_value(15)
        .open_or_create()
        .context(format!("opening the service {name}"))
        .map_err(with_access_hint)
}

/// Notifiers on other processes' wake services.
pub struct Waker<S: iceoryx2::service::Service = Svc> {
    targets: Vec<(&'static str, Notifier<S>)>,
}

impl<S: iceoryx2::service::Service> Waker<S> {
    /// Notifiers on the wake services of `targets`.
    pub fn new(node: &Node<S>, run: &str, targets: &[&'static str]) -> Res<Waker<S>> {
        let mut v = Vec::new();
        for &t in targets {
            let notifier = wake_service(node, run, t)?
                .notifier_builder()
                .create()
                .context(format!("creating a notifier on the wake service of {t}"))?;
            v.push((t, notifier));
        }
        Ok(Waker { targets: v })
    }

    /// Wakes `process` with `id`.
    pub fn wake(&self, process: &str, id: EventId) -> Res<()> {
        for (t, n) in &self.targets {
            if *t == process {
                n.notify_with_custom_event_id(id)
                    .context("waking a process of the run")?;
            }
        }
        Ok(())
    }

    /// Wakes every target with `id`.
    pub fn wake_all(&self, id: EventId) -> Res<()> {
        for (_, n) in &self.targets {
            n.notify_with_custom_event_id(id)
                .context("waking the processes of the run")?;
        }
        Ok(())
    }
}

/// What woke a process.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Woken {
    /// Bit `id` set for each event id received.
    pub ids: u32,
}

impl Woken {
    /// Whether `id` was among the wake-ups.
    pub fn has(&self, id: EventId) -> bool {
        self.ids & (1 << id.as_value()) != 0
    }
}

/// This process's listener.
pub struct Inbox {
    listener: Listener<Svc>,
}

/// Why a wait ended without the awaited input.
#[derive(Debug)]
pub enum WaitEnd {
    /// SIGTERM / SIGINT: stop cleanly.
    Terminated,
    /// Another process said the run is over.
    Stopped,
    /// Nothing came within the budget.
    TimedOut,
}

impl Inbox {
    /// The listener on `process`'s own wake service.
    pub fn new(node: &Node<Svc>, run: &str, process: &str) -> Res<Inbox> {
        Ok(Inbox {
            listener: wake_service(node, run, process)?
                .listener_builder()
                .create()
                .context(format!("creating the wake-up listener of {process}"))?,
        })
    }

    /// Blocks up to `timeout` for any wake-up (returns at once when one is pending).
    pub fn wait(&self, timeout: Duration) -> Res<Woken> {
        let mut w = Woken::default();
        let mark = |a: iceoryx2::prelude::EventActivation| {
            w.ids |= 1u32.checked_shl(a.id.as_value() as u32).unwrap_or(0)
        };
        // A zero timeout must not block; nor one under a microsecond, which iceoryx2 rounds to
        // a zero `SO_RCVTIMEO`: no timeout at all.
        let waited = if timeout < Duration::from_micros(1) {
            self.listener.try_wait(mark)
        } else {
            self.listener.timed_wait(mark, timeout)
        };
        match waited {
            // A signal interrupted the wait (SIGCONT, SIGINT): not an error; the caller looks
            // at the termination flag.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(w),
            Err(e) => Err(e).context("waiting for a wake-up"),
        }
    }

    /// SIGTERM or SIGINT received?
    pub fn terminated(&self) -> bool {
        crate::signals::received().is_some()
    }
}

/// `CLOCK_MONOTONIC` now, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Blocks (sleeping in slices) until `cond` holds or `timeout` passes.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> Res<bool> {
    let start = Instant::now();
    while !cond() {
        if start.elapsed() > timeout {
            return Ok(false);
        }
        if crate::signals::received().is_some() {
            return Err("terminated while waiting for peers".into());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(true)
}
