//! Lockstep: whether the producer of an owed input is answering (the state machine each consumer
//! runs for its one owed input).

use std::time::{Duration, Instant};

/// Shortest time between two reports of one producer: a producer that flaps, lost and back on
/// every state, would otherwise print two lines a state (found trying the stack:
/// `lockstep_wait_ms = 1e-300` printed 566 000 lines in 2 s).
pub const REPORT_INTERVAL: Duration = Duration::from_secs(1);

pub struct Producer {
    /// `process: no <what> for state k ...`
    process: &'static str,
    what: &'static str,
    /// How long (wall) an owed sample is waited for.
    pub wait: Duration,
    pub alive: bool,
    reports: Reports,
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
            reports: Reports::new(REPORT_INTERVAL),
        }
    }

    /// The owed sample for state `k` did not come within the wait.
    pub fn lost(&mut self, k: u64) {
        self.alive = false;
        if let Some(held) = self.reports.due(Instant::now()) {
            igc::say!(
                "{}: no {} for state {k} within {} ms: going on without waiting{}",
                self.process,
                self.what,
                self.wait.as_millis(),
                held_note(held)
            );
        }
    }

    /// A sample computed from state `k` came while the producer was lost.
    pub fn back(&mut self, k: u64) {
        if !self.alive {
            self.alive = true;
            if let Some(held) = self.reports.due(Instant::now()) {
                igc::say!(
                    "{}: {}s are back at state {k}: lockstep again{}",
                    self.process,
                    self.what,
                    held_note(held)
                );
            }
        }
    }
}

/// What the report says of the ones it stands for.
fn held_note(held: u64) -> String {
    match held {
        0 => String::new(),
        n => format!(" ({n} more losses and returns in the last second, not shown)"),
    }
}

/// At most one report an interval; counts the ones held back.
#[derive(Debug)]
struct Reports {
    interval: Duration,
    last: Option<Instant>,
    held: u64,
}

impl Reports {
    fn new(interval: Duration) -> Reports {
        Reports {
            interval,
            last: None,
            held: 0,
        }
    }

    /// `Some(held back since the last report)` when a report may be printed at `now` (then it
    /// counts as printed); `None`, counted, when it must be held back.
    fn due(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(last) if now.duration_since(last) < self.interval => {
                self.held += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.held))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flapping_producer_is_reported_once_an_interval_with_a_count() {
        let mut r = Reports::new(Duration::from_secs(1));
        let t0 = Instant::now();
        assert_eq!(r.due(t0), Some(0));
        // A lost-and-back on every state of a lockstep run: 2000 events in 100 ms.
        let shown = (1..2000u64)
            .filter_map(|i| r.due(t0 + Duration::from_micros(50 * i)))
            .count();
        assert_eq!(shown, 0);
        assert_eq!(r.due(t0 + Duration::from_millis(1000)), Some(1999));
        assert_eq!(r.due(t0 + Duration::from_millis(1500)), None);
        assert_eq!(r.due(t0 + Duration::from_millis(2100)), Some(1));
        assert_eq!(held_note(0), "");
        assert!(held_note(5).contains("5 more"));
    }

    #[test]
    fn lost_and_back_keep_the_state_when_not_reported() {
        let mut p = Producer::new("outer", "field", Duration::from_millis(1), true);
        for k in 0..100 {
            p.lost(k);
            assert!(!p.alive);
            p.back(k);
            assert!(p.alive);
        }
        // The first loss is shown, the 199 events after it within the second are counted.
        assert_eq!(p.reports.held, 199);
    }
}
