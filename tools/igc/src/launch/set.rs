//! The process set: one slot per process (its current incarnation, its heartbeats, its
//! restarts), the incarnations that ended before, the start and the stop of the whole set.

use super::child::Proc;
use super::hang::Beats;
use super::interrupt::{Interrupt, Signal};
use super::ports::Ports;
use super::spawn::Spawner;
use super::{Split, GCS};
use igc_runtime::heartbeat::Watch;
use igc_runtime::ipc::{self, process, wake, Res, Waker};
use igc_runtime::part::GATEWAY;
use std::process::Child;
use std::time::{Duration, Instant};

/// What a process is to the flight, for hang supervision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The control path: the plant (or the bridge), guidance, the outer and the inner loop. A
    /// hang is a failure of the flight: killed, and `on_process_exit` applied.
    Control,
    /// Watches the flight and holds no loop up: the recorder (with its live view) and igc-gcs.
    /// Its hang is named and counted, never acted on: it is left running, the flight goes on.
    Observer,
    /// A part's Zenoh gateway: the link to the other part. The other part's silence is the
    /// control processes' failsafe (their input watchdogs), not the launcher's: a hung gateway
    /// is left running like an observer, so that the vehicle part flies on its failsafes.
    Link,
}

impl Role {
    pub fn of(name: &str) -> Role {
        match name {
            process::RECORDER | GCS => Role::Observer,
            GATEWAY => Role::Link,
            _ => Role::Control,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Role::Control => "control",
            Role::Observer => "observer",
            Role::Link => "link",
        }
    }

    /// A hang of this role is killed (and the policy applied), or left running.
    pub fn kill_when_hung(self) -> bool {
        self == Role::Control
    }
}

/// One process of the set.
pub struct Slot {
    pub proc: Proc,
    /// Its heartbeats (none when they cannot be read: it is then not watched for hangs).
    pub beats: Option<Beats>,
    /// This incarnation's end (a death, a hang) has been acted on.
    pub handled: bool,
    pub restarts: u32,
    /// When it is due to be started again.
    pub restart_at: Option<Instant>,
    /// The supervisor's episode of this incarnation's ongoing silence (an observer's, left
    /// running), by index.
    pub silent: Option<usize>,
}

impl Slot {
    fn new(name: &'static str, child: Child, watch: Watch) -> Slot {
        let beats = Beats::new(watch, child.id(), ipc::monotonic_ns());
        Slot {
            proc: Proc::new(name, child),
            beats: Some(beats),
            handled: false,
            restarts: 0,
            restart_at: None,
            silent: None,
        }
    }

    /// A restart: `child` is the new incarnation, watched by `watch`; the one before.
    pub fn replace(&mut self, child: Child, watch: Watch) -> Proc {
        let new = Slot::new(self.proc.name, child, watch);
        let restarts = self.restarts + 1;
        let old = std::mem::replace(self, new);
        self.restarts = restarts;
        old.proc
    }
}

pub struct Set {
    pub slots: Vec<Slot>,
    /// Incarnations replaced by a restart, for the report.
    pub gone: Vec<Proc>,
}

/// Why the set did not get to START.
pub enum Early {
    Interrupted(Signal),
    Failed(igc_runtime::error::Error),
}

/// How long the set has to connect every port.
const CONNECT_WITHIN: Duration = Duration::from_secs(30);

impl Set {
    /// Starts `names` in order; on an error, stops those already started.
    pub fn spawn(spawner: &Spawner, ports: &Ports, names: &[&'static str]) -> Res<Set> {
        let mut set = Set {
            slots: Vec::new(),
            gone: Vec::new(),
        };
        for &name in names {
            if let Err(e) = set.spawn_one(spawner, ports, name) {
                set.stop(&ports.waker);
                return Err(e);
            }
        }
        Ok(set)
    }

    fn spawn_one(&mut self, spawner: &Spawner, ports: &Ports, name: &'static str) -> Res<()> {
        let watch = ports.watch(name)?;
        let child = spawner.spawn(name, false)?;
        self.slots.push(Slot::new(name, child, watch));
        Ok(())
    }

    /// `plant=123 guidance=124 ...`
    pub fn pids(&self) -> String {
        let pids: Vec<String> = self
            .slots
            .iter()
            .map(|s| format!("{}={}", s.proc.name, s.proc.pid()))
            .collect();
        pids.join(" ")
    }

    /// The plant time the plant last reported handled, s (none before its first state, and on
    /// a part without the plant).
    pub fn plant_time(&self) -> Option<f64> {
        self.slots
            .iter()
            .find(|s| s.proc.name == process::PLANT)
            .and_then(|s| s.beats.as_ref())
            .and_then(Beats::plant_time)
    }

    /// Every incarnation, in the order they started.
    pub fn all_procs(&self) -> impl Iterator<Item = &Proc> {
        self.gone.iter().chain(self.slots.iter().map(|s| &s.proc))
    }

    fn running(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.slots
            .iter_mut()
            .map(|s| &mut s.proc)
            .filter(|p| p.running())
    }

    pub fn reap(&mut self) {
        self.running().for_each(Proc::poll);
    }

    /// Waits until every port is connected; the time that took.
    pub fn await_ports(&mut self, ports: &Ports, interrupt: &Interrupt) -> Result<Duration, Early> {
        let t = Instant::now();
        while !ports.connected() {
            self.reap();
            if let Some(signal) = interrupt.received() {
                return Err(Early::Interrupted(signal));
            }
            // Each process waits for START: one that ended already failed.
            if let Some(p) = self.slots.iter().map(|s| &s.proc).find(|p| !p.running()) {
                let why = format!(
                    "{} (pid {}) failed before the start: {}",
                    p.name,
                    p.pid(),
                    p.describe_status()
                );
                return Err(Early::Failed(why.into()));
            }
            if t.elapsed() > CONNECT_WITHIN {
                let why = format!("processes did not connect within {CONNECT_WITHIN:?}");
                return Err(Early::Failed(why.into()));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(t.elapsed())
    }

    /// Split set: tells the gateway that this part is connected, and waits until it says that
    /// the other part is too; the time that took.
    pub fn await_other_part(
        &mut self,
        ports: &Ports,
        interrupt: &Interrupt,
        split: &Split,
        run: &str,
    ) -> Result<Duration, Early> {
        let failed = |why: String| Early::Failed(why.into());
        let inbox = ports
            .inbox
            .as_ref()
            .ok_or_else(|| failed("no inbox".into()))?;
        ports
            .waker
            .wake(GATEWAY, wake::READY)
            .map_err(Early::Failed)?;
        let t = Instant::now();
        loop {
            let woken = inbox
                .wait(Duration::from_millis(5))
                .map_err(Early::Failed)?;
            if woken.has(wake::LINK_UP) {
                return Ok(t.elapsed());
            }
            self.reap();
            if let Some(signal) = interrupt.received() {
                return Err(Early::Interrupted(signal));
            }
            if let Some(p) = self.slots.iter().map(|s| &s.proc).find(|p| !p.running()) {
                return Err(failed(format!(
                    "{} (pid {}) failed before the start: {}",
                    p.name,
                    p.pid(),
                    p.describe_status()
                )));
            }
            if t.elapsed() > split.wait {
                let other = split.part.other();
                return Err(failed(format!(
                    "the {other} part of run {run} did not appear at {} within {:.0} s: start it \
                     with `igc launch SCENARIO --part {other} --zenoh {} --run-id {run}` (or \
                     give --part-wait more time)",
                    split.endpoint,
                    split.wait.as_secs_f64(),
                    split.endpoint
                )));
            }
        }
    }

    /// The first-beat budget of every process runs from START.
    pub fn started(&mut self, at_ns: u64) {
        for beats in self.slots.iter_mut().filter_map(|s| s.beats.as_mut()) {
            beats.restart_clock(at_ns);
        }
    }

    /// STOP wake-up, then SIGTERM after 500 ms, then SIGKILL after 3 s; every child reaped, by
    /// pid.
    pub fn stop(&mut self, waker: &Waker) {
        let _ = waker.wake_all(wake::STOP);
        let t = Instant::now();
        let mut termed = false;
        loop {
            self.reap();
            if self.running().next().is_none() {
                return;
            }
            if !termed && t.elapsed() > Duration::from_millis(500) {
                self.running().for_each(|p| p.signal(libc::SIGTERM));
                termed = true;
            }
            if t.elapsed() > Duration::from_secs(3) {
                self.running().for_each(Proc::kill);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_control_path_is_killed_when_it_hangs() {
        for name in [
            process::PLANT,
            process::GUIDANCE,
            process::OUTER,
            process::INNER,
        ] {
            assert_eq!(Role::of(name), Role::Control, "{name}");
            assert!(Role::of(name).kill_when_hung(), "{name}");
        }
        assert_eq!(Role::of(process::RECORDER), Role::Observer);
        assert_eq!(Role::of(GCS), Role::Observer);
        assert_eq!(Role::of(GATEWAY), Role::Link);
        for name in [process::RECORDER, GCS, GATEWAY] {
            assert!(!Role::of(name).kill_when_hung(), "{name}");
        }
    }
}
