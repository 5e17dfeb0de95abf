//! Heartbeats: every process shows that it makes progress, so that the launcher can name one
//! that hangs without dying, and the plant can pace a lockstep run to its recorder.
//!
//! Each process publishes on `igc/<run>/heartbeat/<process>` (the newest beat only: a reader
//! never holds up the writer). A beat carries the plant step the process last handled, so a
//! beat also tells how far behind an observer is.

use crate::error::Context;
use crate::ipc::{self, Res, Svc};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use igc::msg::{self, Header, Stamped};

/// One beat. `header.seq`: beats so far; `header.stamp_ns`: when it was sent;
/// `header.source_seq` and `header.t`: the plant step (state sequence number) and plant time
/// the process last handled (`u64::MAX` before the first).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Beat {
    /// See [`Beat`]: what each field of the header carries.
    pub header: Header,
    /// The process id of the sender.
    pub pid: u32,
    /// Explicit, zero: every byte of a beat is defined (it may cross a split set's link).
    pub _pad: [u8; 4],
}

impl Stamped for Beat {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

impl msg::Wire for Beat {
    const TYPE_NAME: &'static str = "igc::Beat.v1";
}

/// How often a process beats at most, ns (the launcher's hang budget is 500 ms by default).
pub const BEAT_EVERY_NS: u64 = 10_000_000;

/// Plant step value of a beat before the process handled any state.
pub const NO_PROGRESS: u64 = u64::MAX;

/// The heartbeat service of `process` (a split set's gateway publishes a remote recorder's).
pub fn topic<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run: &str,
    process: &str,
) -> Res<ipc::TopicOf<S, Beat>> {
    let name = ipc::service_name(run, &format!("heartbeat/{process}"))?;
    node.service_builder(&name)
        .publish_subscribe::<ipc::Wire<Beat>>()
        // The newest beat is all a reader wants: overwrite, never wait.
        .enable_safe_overflow(true)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .max_publishers(1)
        .max_subscribers(4)
        .max_nodes(6)
        .open_or_create()
        .context(format!("opening the service {name}"))
}

/// The sending side, one per process.
pub struct Heartbeat {
    publisher: Publisher<Svc, ipc::Wire<Beat>, ()>,
    count: u64,
    last_ns: u64,
    progress: (u64, f64),
    pid: u32,
}

impl Heartbeat {
    /// The heartbeat publisher of `process` in run `run`.
    pub fn new(node: &Node<Svc>, run: &str, process: &str) -> Res<Heartbeat> {
        let publisher = topic(node, run, process)?
            .publisher_builder()
            .create()
            .context(format!("creating the heartbeat publisher of {process}"))?;
        Ok(Heartbeat {
            publisher,
            count: 0,
            last_ns: 0,
            progress: (NO_PROGRESS, f64::NAN),
            pid: std::process::id(),
        })
    }

    /// Records that plant step `seq` (plant time `t`) was handled, and beats if one is due.
    pub fn progress(&mut self, seq: u64, t: f64) -> Res<()> {
        self.progress = (seq, t);
        self.beat()
    }

    /// Beats if the last beat is older than [`BEAT_EVERY_NS`] (alive, maybe waiting).
    pub fn beat(&mut self) -> Res<()> {
        let now = ipc::monotonic_ns();
        if now.saturating_sub(self.last_ns) < BEAT_EVERY_NS {
            return Ok(());
        }
        self.beat_now(now)
    }

    /// Beats now, whenever the last beat was (the end of a run: the final progress).
    pub fn beat_now(&mut self, now: u64) -> Res<()> {
        self.last_ns = now;
        self.count += 1;
        let beat = Beat {
            header: Header {
                t: self.progress.1,
                seq: self.count,
                stamp_ns: now,
                source_seq: self.progress.0,
                source_stamp_ns: 0,
            },
            pid: self.pid,
            _pad: [0; 4],
        };
        ipc::send(&self.publisher, beat)
    }
}

/// The reading side: the newest beat of one process.
pub struct Watch {
    subscriber: Subscriber<Svc, ipc::Wire<Beat>, ()>,
    newest: Option<Beat>,
}

impl Watch {
    /// Watches the heartbeats of `process` in run `run`.
    pub fn new(node: &Node<Svc>, run: &str, process: &str) -> Res<Watch> {
        let subscriber = topic(node, run, process)?
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .context(format!("watching the heartbeats of {process}"))?;
        Ok(Watch {
            subscriber,
            newest: None,
        })
    }

    /// The newest beat received so far (none before the first).
    pub fn newest(&mut self) -> Res<Option<Beat>> {
        if let Some(beat) = ipc::latest(&self.subscriber)? {
            self.newest = Some(beat);
        }
        Ok(self.newest)
    }
}
