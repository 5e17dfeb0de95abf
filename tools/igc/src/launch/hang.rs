//! Hang supervision: a process that stops beating (`igc_runtime::heartbeat`) is named like one
//! that dies. Every process beats at least every 10 ms while it runs, also while it only waits
//! for an input, so silence means it is stuck (a deadlock, an endless loop, SIGSTOP).

use igc_runtime::heartbeat::Watch;
use igc_runtime::ipc::Res;
use std::time::Duration;

/// How long a process may be silent.
#[derive(Debug, Clone, Copy)]
pub struct Budgets {
    /// After its first beat (`failsafe.hang_ms`), ns.
    pub silence_ns: u64,
    /// From its start (START, or its restart) to its first beat, ns.
    pub first_beat_ns: u64,
}

/// Time a process has to beat for the first time: loading the scenario and opening its ports
/// takes well under a second, so 10 s means it will not (or the hang budget, if longer).
pub const FIRST_BEAT_WITHIN: Duration = Duration::from_secs(10);

impl Budgets {
    pub fn new(hang: Duration) -> Budgets {
        Budgets {
            silence_ns: hang.as_nanos() as u64,
            first_beat_ns: hang.max(FIRST_BEAT_WITHIN).as_nanos() as u64,
        }
    }
}

/// What the beats of one process say.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// No beat yet, within the first-beat budget.
    Starting,
    /// Beat within the budget.
    Alive,
    /// It beat, then went silent for longer than the budget, ms.
    Silent { for_ms: u64 },
    /// Never beat within the first-beat budget; ms since its start.
    NeverBeat { for_ms: u64 },
}

impl Verdict {
    /// What `launch: NAME (pid PID) hung: ...` says, for a hang.
    pub fn hang_description(self) -> Option<String> {
        match self {
            Verdict::Silent { for_ms } => Some(format!("no progress for {for_ms} ms")),
            Verdict::NeverBeat { for_ms } => {
                Some(format!("no heartbeat in the {for_ms} ms since its start"))
            }
            Verdict::Starting | Verdict::Alive => None,
        }
    }
}

/// The verdict at `now_ns` on a process started at `started_ns` whose newest beat was sent at
/// `last_beat_ns` (all `CLOCK_MONOTONIC`, which every process shares).
pub fn verdict(now_ns: u64, started_ns: u64, last_beat_ns: Option<u64>, b: Budgets) -> Verdict {
    let ms = |ns: u64| ns / 1_000_000;
    match last_beat_ns {
        None => {
            let since_start = now_ns.saturating_sub(started_ns);
            if since_start > b.first_beat_ns {
                Verdict::NeverBeat {
                    for_ms: ms(since_start),
                }
            } else {
                Verdict::Starting
            }
        }
        Some(beat) => {
            // A beat stamped after `now` was read (sent in between) is simply fresh.
            let silent = now_ns.saturating_sub(beat);
            if silent > b.silence_ns {
                Verdict::Silent { for_ms: ms(silent) }
            } else {
                Verdict::Alive
            }
        }
    }
}

/// The heartbeats of one incarnation of a process.
pub struct Beats {
    watch: Watch,
    /// Beats of another pid (an earlier incarnation's last beat) are not this one's.
    pid: u32,
    started_ns: u64,
    last_beat_ns: Option<u64>,
}

impl Beats {
    /// `watch` opened before the process started, so that no beat is missed.
    pub fn new(watch: Watch, pid: u32, started_ns: u64) -> Beats {
        Beats {
            watch,
            pid,
            started_ns,
            last_beat_ns: None,
        }
    }

    /// The first-beat budget runs from here (START for the first incarnations).
    pub fn restart_clock(&mut self, started_ns: u64) {
        self.started_ns = started_ns;
    }

    pub fn verdict(&mut self, now_ns: u64, budgets: Budgets) -> Res<Verdict> {
        if let Some(beat) = self.watch.newest()? {
            if beat.pid == self.pid {
                let stamp = beat.header.stamp_ns;
                self.last_beat_ns = Some(self.last_beat_ns.map_or(stamp, |t| t.max(stamp)));
            }
        }
        Ok(verdict(now_ns, self.started_ns, self.last_beat_ns, budgets))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn budgets() -> Budgets {
        Budgets::new(Duration::from_millis(500))
    }

    #[test]
    fn silence_after_a_beat_is_a_hang_only_past_the_budget() {
        let start = 1_000 * MS;
        let beat = Some(start + 100 * MS);
        assert_eq!(
            verdict(start + 100 * MS, start, beat, budgets()),
            Verdict::Alive
        );
        // Exactly the budget: not yet.
        assert_eq!(
            verdict(start + 600 * MS, start, beat, budgets()),
            Verdict::Alive
        );
        assert_eq!(
            verdict(start + 601 * MS, start, beat, budgets()),
            Verdict::Silent { for_ms: 501 }
        );
    }

    #[test]
    fn a_stop_shorter_than_the_budget_is_not_a_hang() {
        // Beats every 10 ms, then SIGSTOP for 400 ms, then beats again.
        let start = 0;
        let mut last = None;
        for t_ms in (0..=1000).step_by(10) {
            if !(300..700).contains(&t_ms) {
                last = Some(t_ms * MS);
            }
            assert_eq!(
                verdict(t_ms * MS, start, last, budgets()),
                Verdict::Alive,
                "at {t_ms} ms"
            );
        }
    }

    #[test]
    fn before_the_first_beat_only_the_first_beat_budget_counts() {
        let start = 5_000 * MS;
        // Long past the hang budget but within 10 s of the start: still starting.
        assert_eq!(
            verdict(start + 9_000 * MS, start, None, budgets()),
            Verdict::Starting
        );
        assert_eq!(
            verdict(start + 10_001 * MS, start, None, budgets()),
            Verdict::NeverBeat { for_ms: 10_001 }
        );
        // A hang budget longer than 10 s also gives the start that long.
        let long = Budgets::new(Duration::from_secs(30));
        assert_eq!(
            verdict(start + 20_000 * MS, start, None, long),
            Verdict::Starting
        );
    }

    #[test]
    fn a_beat_sent_after_now_was_read_is_fresh() {
        assert_eq!(
            verdict(100 * MS, 0, Some(101 * MS), budgets()),
            Verdict::Alive
        );
    }

    #[test]
    fn a_hang_reads_as_the_launcher_prints_it() {
        assert_eq!(
            Verdict::Silent { for_ms: 512 }
                .hang_description()
                .as_deref(),
            Some("no progress for 512 ms")
        );
        assert!(Verdict::NeverBeat { for_ms: 10_005 }
            .hang_description()
            .unwrap()
            .contains("no heartbeat"));
        assert_eq!(Verdict::Alive.hang_description(), None);
        assert_eq!(Verdict::Starting.hang_description(), None);
    }
}
