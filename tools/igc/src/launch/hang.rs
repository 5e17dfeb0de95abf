//! Hang supervision: a process that stops beating (`igc_runtime::heartbeat`) is named like one
//! that dies. Every process beats at least every 10 ms while it runs, also while it only waits
//! for an input, so silence means it is stuck (a deadlock, an endless loop, SIGSTOP, a write
//! blocked on a slow disk). What is done about it depends on the process's role
//! ([`super::set::Role`]): a control process is killed and the policy applied; an observer or a
//! link is left running, and each stretch of its silence is an [`Episode`] of the report.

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
    /// The plant time of the newest beat (what the process last handled), s; NaN before any.
    last_plant_t: f64,
}

impl Beats {
    /// `watch` opened before the process started, so that no beat is missed.
    pub fn new(watch: Watch, pid: u32, started_ns: u64) -> Beats {
        Beats {
            watch,
            pid,
            started_ns,
            last_beat_ns: None,
            last_plant_t: f64::NAN,
        }
    }

    /// Where its current silence began: its newest beat, or its start before the first.
    pub fn silent_from_ns(&self) -> u64 {
        self.last_beat_ns.unwrap_or(self.started_ns)
    }

    /// The plant time it last reported handled, s (none before it handled a state).
    pub fn plant_time(&self) -> Option<f64> {
        self.last_plant_t.is_finite().then_some(self.last_plant_t)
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
                self.last_plant_t = beat.header.t;
            }
        }
        Ok(verdict(now_ns, self.started_ns, self.last_beat_ns, budgets))
    }
}

/// What the launcher did about a hang.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    /// Killed, and `on_process_exit` applied (a control process).
    Killed,
    /// Left running: an observer's or a link's silence stops nothing.
    LeftRunning,
}

impl Response {
    pub fn name(self) -> &'static str {
        match self {
            Response::Killed => "killed",
            Response::LeftRunning => "left running",
        }
    }
}

/// One stretch of a process's silence past its budget.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub process: &'static str,
    pub pid: u32,
    pub response: Response,
    /// Its last beat before the silence (or its start), `CLOCK_MONOTONIC` ns.
    pub silent_from_ns: u64,
    /// Its first beat after the silence; `None` while it lasts, and when it never beat again
    /// (killed, or still silent when the run ended).
    pub beat_again_ns: Option<u64>,
    /// When the launcher stopped watching it silent (its beat again, its kill, the end), ns.
    pub closed_ns: Option<u64>,
    /// The plant time the plant had reached when the silence was named and when it ended, s
    /// (what the flight did meanwhile: for the recorder, the stretch it may have lost).
    pub plant_t_named: Option<f64>,
    pub plant_t_closed: Option<f64>,
}

impl Episode {
    /// The silence is over at `now_ns`: it beat again at `beat_ns`, or never (`None`).
    pub fn close(&mut self, now_ns: u64, beat_ns: Option<u64>, plant_t: Option<f64>) {
        if self.closed_ns.is_none() {
            self.closed_ns = Some(now_ns);
            self.beat_again_ns = beat_ns;
            self.plant_t_closed = plant_t;
        }
    }

    /// How long it was silent, ms: to its next beat, else to when it was closed (or `now_ns`).
    pub fn silent_ms(&self, now_ns: u64) -> u64 {
        let end = self.beat_again_ns.or(self.closed_ns).unwrap_or(now_ns);
        end.saturating_sub(self.silent_from_ns) / 1_000_000
    }

    pub fn recovered(&self) -> bool {
        self.beat_again_ns.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_episode_lasts_from_the_last_beat_to_the_next_or_to_its_close() {
        let mut e = Episode {
            process: "recorder",
            pid: 7,
            response: Response::LeftRunning,
            silent_from_ns: 1_000 * MS,
            beat_again_ns: None,
            closed_ns: None,
            plant_t_named: Some(6.0),
            plant_t_closed: None,
        };
        assert_eq!(e.silent_ms(1_600 * MS), 600);
        assert!(!e.recovered());
        e.close(11_020 * MS, Some(11_000 * MS), Some(16.0));
        assert_eq!(e.silent_ms(99_999 * MS), 10_000);
        assert!(e.recovered());
        // Closed once: a later close changes nothing.
        e.close(12_000 * MS, None, Some(17.0));
        assert_eq!(e.plant_t_closed, Some(16.0));
        // Never beat again: silent until it was closed (the end of the run, or its kill).
        let mut never = Episode {
            beat_again_ns: None,
            closed_ns: None,
            ..e.clone()
        };
        never.close(5_000 * MS, None, None);
        assert_eq!(never.silent_ms(99_999 * MS), 4_000);
        assert!(!never.recovered());
    }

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
