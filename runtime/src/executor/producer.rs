//! Lockstep: whether the producer of an owed input is answering (the state machine each consumer
//! runs for its one owed input).

use std::time::Duration;

pub struct Producer {
    /// `process: no <what> for state k ...`
    process: &'static str,
    what: &'static str,
    /// How long (wall) an owed sample is waited for.
    pub wait: Duration,
    pub alive: bool,
}

impl Producer {
    /// `alive` false for a process restarted into a running set: it takes samples as they come
    /// until one is on time (the first one owed may have been sent before it subscribed).
    pub fn new(process: &'static str, what: &'static str, wait: Duration, alive: bool) -> Self {
        Producer {
            process,
            what,
            wait,
            alive,
        }
    }

    /// The owed sample for state `k` did not come within the wait.
    pub fn lost(&mut self, k: u64) {
        self.alive = false;
        igc::say!(
            "{}: no {} for state {k} within {} ms: going on without waiting",
            self.process,
            self.what,
            self.wait.as_millis()
        );
    }

    /// A sample computed from state `k` came while the producer was lost.
    pub fn back(&mut self, k: u64) {
        if !self.alive {
            self.alive = true;
            igc::say!(
                "{}: {}s are back at state {k}: lockstep again",
                self.process,
                self.what
            );
        }
    }
}
