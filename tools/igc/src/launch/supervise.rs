//! The set while it runs: a process that dies, or a control process that hangs, is named and
//! the scenario's `failsafe.on_process_exit` applied (stop the set, or restart it with
//! `--join`); an observer or a link that hangs is named, counted and left running; the end of
//! the run; Ctrl-C and SIGTERM.

use super::child::{self, Ending};
use super::hang::{Budgets, Episode, Response};
use super::interrupt::{Interrupt, Signal};
use super::ports::{self, Ports};
use super::report::StatusLine;
use super::set::{Role, Set};
use super::spawn::Spawner;
use super::GCS;
use igc::scenario::{ExitPolicy, Scenario};
use igc_runtime::ipc::{self, process, wake, Res};
use igc_runtime::part::{Part, GATEWAY};
use std::ops::ControlFlow;
use std::path::Path;
use std::time::{Duration, Instant};

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// Every process exited by itself.
    Finished,
    /// A death, a hang or a failed restart stopped the set (in `failures`).
    Failed,
    Interrupted(Signal),
}

/// A dead child is seen within one poll.
const POLL: Duration = Duration::from_millis(10);
/// How long the others have to exit once the plant has ended the run.
const EXIT_AFTER_THE_END: Duration = Duration::from_secs(10);
/// How often the end-of-run STOP is raised again for restarted processes.
const STOP_AGAIN_EVERY: Duration = Duration::from_millis(100);
/// A process that exits cleanly while the plant still runs (a SIGTERM to it alone) has left the
/// set as surely as one that crashed, unless the plant's own end follows: at the end of a run
/// the others exit on the plant's STOP, moments before the plant itself.
const CLEAN_EXIT_BEFORE_THE_END: Duration = Duration::from_secs(2);

pub struct Supervisor<'a> {
    pub set: Set,
    spawner: &'a Spawner<'a>,
    ports: &'a Ports,
    sc: &'a Scenario,
    out: &'a Path,
    interrupt: &'a Interrupt,
    budgets: Budgets,
    pub failures: Vec<String>,
    /// Every hang named, in order (a control process's and an observer's).
    pub hangs: Vec<Episode>,
    /// When the plant ended the run (it exited cleanly, having sent STOP).
    run_over: Option<Instant>,
    /// The process whose clean exit ends the run: the plant, or on the ground part of a split
    /// set its gateway (which exits when the vehicle part ends the run).
    ender: &'static str,
    last_stop: Instant,
    started: Instant,
    status: StatusLine,
}

impl<'a> Supervisor<'a> {
    pub fn new(
        set: Set,
        spawner: &'a Spawner<'a>,
        ports: &'a Ports,
        sc: &'a Scenario,
        out: &'a Path,
        interrupt: &'a Interrupt,
    ) -> Supervisor<'a> {
        Supervisor {
            set,
            spawner,
            ports,
            sc,
            out,
            interrupt,
            budgets: Budgets::new(sc.failsafe.hang()),
            failures: Vec::new(),
            hangs: Vec::new(),
            run_over: None,
            ender: match ports.part() {
                Some(Part::Ground) => GATEWAY,
                _ => process::PLANT,
            },
            last_stop: Instant::now(),
            started: Instant::now(),
            status: StatusLine::new(),
        }
    }

    /// Supervises the set from START until it has exited, failed, or was interrupted.
    pub fn supervise(&mut self) -> End {
        self.started = Instant::now();
        loop {
            self.set.reap();
            // Asked after the reap: a child ended by the launcher's own Ctrl-C is not a death.
            if let Some(signal) = self.interrupt.received() {
                self.say(&format!(
                    "launch: interrupted by {}, stopping the set",
                    signal.name()
                ));
                return End::Interrupted(signal);
            }
            if self.deaths().is_break() || self.hangs().is_break() || self.restarts().is_break() {
                return End::Failed;
            }
            self.end_of_run();
            if self.all_ended() {
                return End::Finished;
            }
            if self.late_after_the_end() {
                return End::Failed;
            }
            // The status line reads the recorder's progress: on the ground part only.
            if self.ports.part() != Some(Part::Vehicle) {
                let wall = self.started.elapsed().as_secs_f64();
                self.status.tick(self.out, self.sc, wall);
            }
            std::thread::sleep(self.next_poll());
        }
    }

    /// Stops what still runs, closes the heartbeat watches, and judges every exit; the
    /// failures and the hangs.
    pub fn finish(mut self, end: End) -> (Set, Vec<String>, Vec<Episode>) {
        self.status.end();
        // An observer still silent when hangs were last watched: it beat again since (after
        // the end of the run) or never did.
        let (now_ns, plant_t) = (ipc::monotonic_ns(), self.set.plant_time());
        for slot in &mut self.set.slots {
            let Some(e) = slot.silent.take() else {
                continue;
            };
            let episode = &mut self.hangs[e];
            let beat_ns = slot.beats.as_mut().and_then(|b| {
                b.verdict(now_ns, self.budgets).ok()?;
                Some(b.silent_from_ns()).filter(|&t| t > episode.silent_from_ns)
            });
            episode.close(now_ns, beat_ns, plant_t);
        }
        self.set.stop(&self.ports.waker);
        // The watches hold the launcher's node and the heartbeat services open.
        self.set.slots.iter_mut().for_each(|s| s.beats = None);
        for p in self.set.slots.iter().map(|s| &s.proc) {
            let Some(status) = p.status else { continue };
            // Interrupted: exits caused by the same signal are not failures.
            let failed = match end {
                End::Interrupted(_) => child::ending_of(&status) == Ending::Failed,
                _ => !status.success(),
            };
            if failed && !self.failures.iter().any(|f| f.starts_with(p.name)) {
                let why = format!("{} failed ({})", p.name, child::describe(&status));
                self.failures.push(why);
            }
        }
        (self.set, self.failures, self.hangs)
    }

    /// A line of its own, after the status line.
    fn say(&mut self, line: &str) {
        self.status.end();
        igc::say!("{line}");
    }

    /// Names each child that died (or exited cleanly before the end of the run), removes its
    /// iceoryx2 resources, applies the policy.
    fn deaths(&mut self) -> ControlFlow<()> {
        let ender = self.ender;
        for i in 0..self.set.slots.len() {
            let run_over = self.run_over.is_some();
            let slot = &mut self.set.slots[i];
            let Some(status) = slot.proc.status else {
                continue;
            };
            if slot.handled {
                continue;
            }
            let how = if status.success() {
                let since = slot.proc.reaped_at.map_or(Duration::ZERO, |t| t.elapsed());
                if run_over || slot.proc.name == ender || since < CLEAN_EXIT_BEFORE_THE_END {
                    continue;
                }
                "exited with code 0 before the end of the run".to_string()
            } else {
                child::describe(&status)
            };
            slot.handled = true;
            if let Some(e) = slot.silent.take() {
                let plant_t = self.set.plant_time();
                self.hangs[e].close(ipc::monotonic_ns(), None, plant_t);
            }
            let slot = &mut self.set.slots[i];
            // Publishers stop waiting on its queues, and a restart opens clean services.
            ports::remove_dead_nodes();
            let (name, pid) = (slot.proc.name, slot.proc.pid());
            self.say(&format!("launch: {name} (pid {pid}) died: {how}"));
            self.apply_policy(i, format!("{name} (pid {pid}) failed: {how}"))?;
        }
        ControlFlow::Continue(())
    }

    /// Names each child whose heartbeats stopped. A control process is killed (by pid), its
    /// iceoryx2 resources removed as for a death, and the policy applied; an observer or a link
    /// is left running: named once per silence, and named again when it beats again. Once the
    /// run is over no new hang is named (the processes then close their files and exit, and
    /// `EXIT_AFTER_THE_END` bounds that), but an observer's silence still ends at its next beat.
    fn hangs(&mut self) -> ControlFlow<()> {
        let run_over = self.run_over.is_some();
        let now_ns = ipc::monotonic_ns();
        for i in 0..self.set.slots.len() {
            // Read before this slot's beats: the plant's own slot comes first.
            let plant_t = self.set.plant_time();
            let slot = &mut self.set.slots[i];
            if !slot.proc.running() || slot.handled || (run_over && slot.silent.is_none()) {
                continue;
            }
            let Some(beats) = slot.beats.as_mut() else {
                continue;
            };
            let (name, pid) = (slot.proc.name, slot.proc.pid());
            let silent_from_ns = beats.silent_from_ns();
            let what = match beats.verdict(now_ns, self.budgets) {
                Ok(verdict) => verdict.hang_description(),
                Err(e) => {
                    slot.beats = None;
                    self.say(&format!(
                        "launch: {name}'s heartbeat unreadable ({e}): not watched for hangs"
                    ));
                    continue;
                }
            };
            let beat_ns = slot.beats.as_ref().map(|b| b.silent_from_ns());
            match (what, slot.silent) {
                (None, None) | (Some(_), Some(_)) => continue,
                (None, Some(e)) => {
                    slot.silent = None;
                    let episode = &mut self.hangs[e];
                    episode.close(now_ns, beat_ns, plant_t);
                    let ms = episode.silent_ms(now_ns);
                    self.say(&format!(
                        "launch: {name} (pid {pid}) beats again after {ms} ms of silence"
                    ));
                    continue;
                }
                (Some(what), None) => {
                    let role = Role::of(name);
                    let response = if role.kill_when_hung() {
                        Response::Killed
                    } else {
                        Response::LeftRunning
                    };
                    self.hangs.push(Episode {
                        process: name,
                        pid,
                        response,
                        silent_from_ns,
                        beat_again_ns: None,
                        closed_ns: None,
                        plant_t_named: plant_t,
                        plant_t_closed: None,
                    });
                    if response == Response::LeftRunning {
                        slot.silent = Some(self.hangs.len() - 1);
                        let role = role.name();
                        self.say(&format!(
                            "launch: {name} (pid {pid}) hung: {what}; {role}: left running, the flight goes on"
                        ));
                        continue;
                    }
                    slot.handled = true;
                    self.say(&format!("launch: {name} (pid {pid}) hung: {what}"));
                    // A stuck process holds its ports and serves nobody: it goes, stopped or not.
                    self.set.slots[i].proc.kill();
                    let plant_t = self.set.plant_time();
                    if let Some(e) = self.hangs.last_mut() {
                        e.close(ipc::monotonic_ns(), None, plant_t);
                    }
                    ports::remove_dead_nodes();
                    self.apply_policy(i, format!("{name} (pid {pid}) hung: {what}"))?;
                }
            }
        }
        ControlFlow::Continue(())
    }

    /// `failsafe.on_process_exit` for slot `i`, whose process died or hung (`why`).
    fn apply_policy(&mut self, i: usize, why: String) -> ControlFlow<()> {
        let fs = &self.sc.failsafe;
        let slot = &mut self.set.slots[i];
        match decide(
            fs.on_process_exit,
            slot.proc.name,
            slot.restarts,
            fs.restart_limit,
            self.run_over.is_some(),
        ) {
            Action::Nothing => ControlFlow::Continue(()),
            Action::Restart => {
                let delay = Duration::from_secs_f64(fs.restart_delay_ms * 1e-3);
                slot.restart_at = Some(Instant::now() + delay);
                ControlFlow::Continue(())
            }
            Action::Stop => {
                self.failures.push(why);
                ControlFlow::Break(())
            }
            Action::StopAtTheLimit => {
                let limit = fs.restart_limit;
                self.failures
                    .push(format!("{why}; restart limit {limit} reached"));
                ControlFlow::Break(())
            }
        }
    }

    /// Starts again every process whose restart is due.
    fn restarts(&mut self) -> ControlFlow<()> {
        let now = Instant::now();
        for i in 0..self.set.slots.len() {
            let slot = &mut self.set.slots[i];
            if slot.restart_at.is_none_or(|at| now < at) {
                continue;
            }
            slot.restart_at = None;
            if let Err(e) = self.restart(i) {
                let name = self.set.slots[i].proc.name;
                self.failures.push(format!("{name} restart failed: {e}"));
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    }

    fn restart(&mut self, i: usize) -> Res<()> {
        ports::remove_dead_nodes();
        let slot = &mut self.set.slots[i];
        let name = slot.proc.name;
        // A fresh watch, opened before the new incarnation starts. (The old one would do too:
        // the new beats reach it once the dead publisher's resources are gone.)
        slot.beats = None;
        let watch = self.ports.watch(name)?;
        let child = self.spawner.spawn(name, true)?;
        let pid = child.id();
        let old = slot.replace(child, watch);
        let (n, limit) = (slot.restarts, self.sc.failsafe.restart_limit);
        self.set.gone.push(old);
        self.say(&format!(
            "launch: restarted {name} as pid {pid} (restart {n} of {limit})"
        ));
        Ok(())
    }

    /// The plant ended the run (its STOP went out then): nothing is restarted any more, and a
    /// process restarted since has not seen that STOP, so it is raised again every 100 ms (a
    /// process just started may not be listening yet) until the set has exited.
    fn end_of_run(&mut self) {
        let ender = self.ender;
        let done = self
            .set
            .slots
            .iter()
            .any(|s| s.proc.name == ender && s.proc.status.is_some_and(|st| st.success()));
        if !done {
            return;
        }
        if self.run_over.is_none() {
            self.run_over = Some(Instant::now());
            // A part's gateway carries the end to the other part; on the ground, the gateway
            // ended the run and the others hear it from here.
            if self.ports.part().is_some() {
                let _ = self.ports.waker.wake_all(wake::STOP);
            }
        }
        self.set.slots.iter_mut().for_each(|s| s.restart_at = None);
        if !self.set.gone.is_empty() && self.last_stop.elapsed() >= STOP_AGAIN_EVERY {
            let _ = self.ports.waker.wake_all(wake::STOP);
            self.last_stop = Instant::now();
        }
    }

    fn all_ended(&self) -> bool {
        self.set
            .slots
            .iter()
            .all(|s| !s.proc.running() && s.restart_at.is_none())
    }

    /// A process still running long after the plant ended the run is a failure.
    fn late_after_the_end(&mut self) -> bool {
        if self
            .run_over
            .is_none_or(|t| t.elapsed() <= EXIT_AFTER_THE_END)
        {
            return false;
        }
        for p in self
            .set
            .slots
            .iter()
            .map(|s| &s.proc)
            .filter(|p| p.running())
        {
            let why = format!(
                "{} (pid {}) still running {EXIT_AFTER_THE_END:?} after the end of the run",
                p.name,
                p.pid()
            );
            self.failures.push(why);
        }
        true
    }

    /// The next poll, or a due restart if sooner.
    fn next_poll(&self) -> Duration {
        let now = Instant::now();
        self.set
            .slots
            .iter()
            .filter_map(|s| s.restart_at)
            .map(|at| at.saturating_duration_since(now))
            .fold(POLL, Duration::min)
    }
}

/// What to do about a process that died or hung.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Action {
    Nothing,
    Restart,
    /// Stop the set: a failure.
    Stop,
    /// Stop the set: restarted `restart_limit` times already.
    StopAtTheLimit,
}

/// The restart policy for process `name`, restarted `restarts` times so far; `run_over`: the
/// plant has ended the run.
fn decide(
    policy: ExitPolicy,
    name: &str,
    restarts: u32,
    restart_limit: u32,
    run_over: bool,
) -> Action {
    // Telemetry is not part of the flight: its loss is reported, not acted on. Once the plant
    // has ended the run there is nothing to restart for.
    if name == GCS || run_over {
        return Action::Nothing;
    }
    // The plant is the flight: a new one would start another. A part's gateway is the link:
    // a new one would have to be announced to the other part anew.
    if policy != ExitPolicy::Restart || name == process::PLANT || name == GATEWAY {
        return Action::Stop;
    }
    if restarts >= restart_limit {
        return Action::StopAtTheLimit;
    }
    Action::Restart
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_policy_restarts_up_to_the_limit_and_never_the_plant() {
        let restart = ExitPolicy::Restart;
        assert_eq!(
            decide(restart, process::INNER, 0, 3, false),
            Action::Restart
        );
        assert_eq!(
            decide(restart, process::INNER, 2, 3, false),
            Action::Restart
        );
        assert_eq!(
            decide(restart, process::INNER, 3, 3, false),
            Action::StopAtTheLimit
        );
        assert_eq!(decide(restart, process::PLANT, 0, 3, false), Action::Stop);
        assert_eq!(
            decide(ExitPolicy::Stop, process::RECORDER, 0, 3, false),
            Action::Stop
        );
    }

    #[test]
    fn nothing_is_done_for_telemetry_or_after_the_end_of_the_run() {
        for policy in [ExitPolicy::Stop, ExitPolicy::Restart] {
            assert_eq!(decide(policy, GCS, 0, 3, false), Action::Nothing);
            assert_eq!(decide(policy, process::OUTER, 0, 3, true), Action::Nothing);
            assert_eq!(decide(policy, process::PLANT, 0, 3, true), Action::Nothing);
        }
    }
}
