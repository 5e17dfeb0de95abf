//! The gateway's counters of one topic, shared by its threads and written to `zenoh.json`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// Counters of one topic, shared with Zenoh's threads.
#[derive(Debug, Default)]
pub struct Counts {
    /// Export: taken from iceoryx2.
    pub taken: AtomicU64,
    /// Export: published locally but never taken, lost from the gateway's iceoryx2 queue while
    /// Zenoh held the export thread (gaps in the sequence numbers of a topic whose producer
    /// numbers each sample: state, field, setpoint, actuator).
    pub export_lost: AtomicU64,
    /// Export: put on Zenoh.
    pub sent: AtomicU64,
    /// Export: Zenoh refused the put.
    pub send_errors: AtomicU64,
    /// Import: received from Zenoh.
    pub received: AtomicU64,
    /// Import: dropped, more than `--queue` having come before the start.
    pub import_dropped: AtomicU64,
    /// Import: published into the run.
    pub published: AtomicU64,
    /// Import: not a sample of the topic's type (wire version, tag or length).
    pub refused: AtomicU64,
}

/// Counts one.
pub fn add(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// The count so far.
pub fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

/// The newest state that crossed (taken for export, or published from an import), for the
/// gateway's heartbeat and report.
#[derive(Debug, Default)]
pub struct Newest(Mutex<Option<(u64, f64)>>);

impl Newest {
    /// The newest state: (seq, plant time).
    pub fn set(&self, seq_t: (u64, f64)) {
        if let Ok(mut n) = self.0.lock() {
            *n = Some(seq_t);
        }
    }

    /// (seq, t).
    pub fn get(&self) -> Option<(u64, f64)> {
        self.0.lock().ok().and_then(|n| *n)
    }
}
