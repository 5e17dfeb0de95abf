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

pub type Svc = ipc::Service;
pub type Res<T> = Result<T, crate::error::Error>;
pub type Topic<T> = publish_subscribe::PortFactory<Svc, Wire<T>, ()>;
pub type Pub<T> = Publisher<Svc, Wire<T>, ()>;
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
    pub const STATE: EventId = EventId::new(1);
    pub const OUTER_TICK: EventId = EventId::new(2);
    pub const FIELD: EventId = EventId::new(3);
    pub const SETPOINT: EventId = EventId::new(4);
    pub const ACTUATOR: EventId = EventId::new(5);
    pub const START: EventId = EventId::new(8);
    pub const STOP: EventId = EventId::new(9);
}

/// The processes of the set, by their node and wake-service names.
pub mod process {
    pub const PLANT: &str = "plant";
    pub const GUIDANCE: &str = "guidance";
    pub const OUTER: &str = "outer";
    pub const INNER: &str = "inner";
    pub const RECORDER: &str = "recorder";
    pub const ALL: [&str; 5] = [PLANT, GUIDANCE, OUTER, INNER, RECORDER];
}

/// Who subscribes to which topic (the launcher waits for exactly these before the start).
pub mod topology {
    use super::process::*;
    use igc::msg::service::*;
    pub const SUBSCRIBERS: [(&str, &[&str]); 4] = [
        (STATE, &[GUIDANCE, OUTER, INNER, RECORDER]),
        (FIELD, &[OUTER, RECORDER]),
        (SETPOINT, &[INNER, RECORDER]),
        (ACTUATOR, &[PLANT, RECORDER]),
    ];
}

/// Depth of every subscriber's queue: 4 s of states, so that the recorder, which drains every
/// few milliseconds, loses nothing to a stall of the machine.
pub const QUEUE_DEPTH: usize = 4096;

/// Longest single block in [`Inbox::wait_for`] before the input is re-checked.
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
    let name = format!("igc-{run}-{process}");
    NodeBuilder::new()
        .name(&NodeName::new(&name).context(format!("node name {name}"))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .context(format!("creating the iceoryx2 node {name}"))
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
    let name = service_name(run, topic)?;
    node.service_builder(&name)
        .publish_subscribe::<Wire<T>>()
        .enable_safe_overflow(true)
        .history_size(0)
        .subscriber_max_buffer_size(QUEUE_DEPTH)
        .subscriber_max_borrowed_samples(4)
        .max_publishers(2)
        .max_subscribers(8)
        .max_nodes(12)
        .open_or_create()
        .context(format!("opening the service {name}"))
}

/// A publisher: it never blocks (see [`topic`]).
pub fn publisher<T: msg::Wire>(topic: &Topic<T>) -> Res<Pub<T>> {
    Ok(topic.publisher_builder().max_loaned_samples(2).create()?)
}

pub fn subscriber<T: msg::Wire>(topic: &Topic<T>) -> Res<Sub<T>> {
    Ok(topic
        .subscriber_builder()
        .buffer_size(QUEUE_DEPTH)
        .create()?)
}

/// Publishes one sample (written in place in shared memory).
pub fn send<T: msg::Wire>(publisher: &Pub<T>, value: T) -> Res<()> {
    publisher.loan_uninit()?.write_payload(Wire(value)).send()?;
    Ok(())
}

/// Newest sample in the queue, dropping older ones.
pub fn latest<T: msg::Wire>(sub: &Sub<T>) -> Res<Option<T>> {
    let mut last = None;
    while let Some(s) = sub.receive()? {
        last = Some(s.payload().0);
    }
    Ok(last)
}

/// Next sample in the queue.
pub fn next<T: msg::Wire>(sub: &Sub<T>) -> Res<Option<T>> {
    Ok(sub.receive()?.map(|s| s.payload().0))
}

/// The wake service of a process.
pub fn wake_service(node: &Node<Svc>, run: &str, process: &str) -> Res<event::PortFactory<Svc>> {
    Ok(node
        .service_builder(&service_name(run, &format!("wake/{process}"))?)
        .event()
        .max_notifiers(8)
        .max_listeners(2)
        .event_id_max_value(15)
        .open_or_create()?)
}

/// Notifiers on other processes' wake services.
pub struct Waker {
    targets: Vec<(&'static str, Notifier<Svc>)>,
}

impl Waker {
    pub fn new(node: &Node<Svc>, run: &str, targets: &[&'static str]) -> Res<Waker> {
        let mut v = Vec::new();
        for &t in targets {
            v.push((t, wake_service(node, run, t)?.notifier_builder().create()?));
        }
        Ok(Waker { targets: v })
    }

    /// Wakes `process` with `id`.
    pub fn wake(&self, process: &str, id: EventId) -> Res<()> {
        for (t, n) in &self.targets {
            if *t == process {
                n.notify_with_custom_event_id(id)?;
            }
        }
        Ok(())
    }

    /// Wakes every target with `id`.
    pub fn wake_all(&self, id: EventId) -> Res<()> {
        for (_, n) in &self.targets {
            n.notify_with_custom_event_id(id)?;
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
    pub fn new(node: &Node<Svc>, run: &str, process: &str) -> Res<Inbox> {
        Ok(Inbox {
            listener: wake_service(node, run, process)?
                .listener_builder()
                .create()?,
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
            Err(e) => Err(format!("waiting for a wake-up: {e:?}").into()),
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
