//! The plant: the simulated vehicle (eqs. 3-6), behind the command watchdog
//! ([`CommandGuard`]). The source of the chain: it publishes state `k`, takes the commands that
//! come, and steps to `k + 1` with the newest valid one.

use crate::failsafe::{CommandGuard, FaultLog, INVALID_INPUT};
use crate::msg::{check, ActuatorMsg, Header, StateMsg};
use crate::plant::{Actuation, AppliedWrench, Plant};
use crate::scenario::Scenario;
use crate::schedule::Schedule;

pub struct PlantNode {
    pub model: Plant,
    guard: CommandGuard,
    schedule: Schedule,
    faults: FaultLog,
    /// The newest valid command and the plant time of the state it answers; until the first,
    /// the guard idles the motors.
    latest: Option<(f64, Actuation)>,
    /// What the last step applied (it rides in the next state).
    applied: AppliedWrench,
    /// A command was rejected since the last state.
    rejected: bool,
    /// The state to publish next.
    k: u64,
}

impl PlantNode {
    pub fn new(sc: &Scenario) -> PlantNode {
        PlantNode {
            model: crate::sim::plant(sc),
            guard: CommandGuard::new(sc),
            schedule: Schedule::of(sc),
            faults: FaultLog::new("plant"),
            latest: None,
            applied: AppliedWrench::default(),
            rejected: false,
            k: 0,
        }
    }

    /// State `k`, to publish (`stamp_ns` is the publisher's to set).
    pub fn state(&mut self) -> StateMsg {
        let x = self.model.state;
        let header = Header {
            t: x.t,
            seq: self.k,
            stamp_ns: 0,
            source_seq: self.k,
            source_stamp_ns: 0,
        };
        let code = self.faults.code() | if self.rejected { INVALID_INPUT } else { 0 };
        self.rejected = false;
        StateMsg::new(header, &x, &self.applied, code)
    }

    /// Takes a command when it passes the input checks; counts and flags it otherwise.
    pub fn take(&mut self, a: &ActuatorMsg) {
        match a.output().filter(|_| check::actuator(a)) {
            Some(out) => self.latest = Some((a.header.t, out.actuation)),
            None => {
                self.faults.reject("actuator", a.header.t);
                self.rejected = true;
            }
        }
    }

    /// Steps `k -> k + 1` with the newest command the guard lets through.
    pub fn step(&mut self) {
        let t = self.model.state.t;
        let (command, code) = self.guard.command(t, self.latest);
        self.faults.update(t, code);
        self.applied = self.model.step(&command, self.schedule.dt);
        self.k += 1;
    }

    /// The state published next.
    pub fn next_seq(&self) -> u64 {
        self.k
    }

    /// Has the last state (`steps`) been reached? It is published, nothing is computed from it.
    pub fn done(&self) -> bool {
        self.k >= self.schedule.steps
    }

    pub fn fault_log(&self) -> &FaultLog {
        &self.faults
    }
}
