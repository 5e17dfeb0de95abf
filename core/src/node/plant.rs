//! The plant: the simulated vehicle (eqs. 3-6), behind the command watchdog
//! ([`CommandGuard`]). The source of the chain: it publishes state `k`, takes the commands that
//! come, and steps to `k + 1` with the newest valid one.

use crate::failsafe::{Code, CommandGuard, FailsafeParams, FaultLog, INVALID_INPUT};
use crate::msg::{check, ActuatorMsg, Header, StateMsg};
use crate::plant::{Actuation, AppliedWrench, Plant};
use crate::scenario::Scenario;
use crate::schedule::Schedule;

/// The commands' side of whatever sits in the plant's slot (the simulated plant, or a bridge to
/// an external one): the input checks, the newest valid command, the command watchdog, and the
/// failsafe log they write.
#[derive(Debug, Clone)]
pub struct CommandInput {
    guard: CommandGuard,
    faults: FaultLog,
    /// The newest valid command and the plant time of the state it answers; until the first,
    /// the guard idles the motors.
    latest: Option<(f64, Actuation)>,
    /// A command was rejected since the last state.
    rejected: bool,
}

impl CommandInput {
    /// The command input of `sc`'s plant: no command yet.
    pub fn from_scenario(sc: &Scenario) -> CommandInput {
        CommandInput {
            guard: CommandGuard::new(&FailsafeParams::from_scenario(sc)),
            faults: FaultLog::new("plant"),
            latest: None,
            rejected: false,
        }
    }

    /// Takes a command when it passes the input checks (true); counts and flags it otherwise.
    pub fn take(&mut self, a: &ActuatorMsg) -> bool {
        match a.output().filter(|_| check::actuator(a)) {
            Some(out) => {
                self.latest = Some((a.header.t, out.actuation));
                true
            }
            None => {
                self.reject(a.header.t);
                false
            }
        }
    }

    /// Counts and flags a command its consumer cannot use (plant time `t` of its state).
    pub fn reject(&mut self, t: f64) {
        self.faults.reject("actuator", t);
        self.rejected = true;
    }

    /// What to apply at plant time `t`: the newest valid command the guard lets through, or
    /// idle motors; with the guard's failsafe code, logged.
    pub fn command(&mut self, t: f64) -> (Actuation, Code) {
        let (command, code) = self.guard.command(t, self.latest);
        self.faults.update(t, code);
        (command, code)
    }

    /// The failsafe code the next state carries: the code in force, and [`INVALID_INPUT`] when
    /// a command was rejected since the previous state.
    pub fn state_code(&mut self) -> Code {
        let code = self.faults.code() | if self.rejected { INVALID_INPUT } else { 0 };
        self.rejected = false;
        code
    }

    /// The failsafe episodes and rejections so far.
    pub fn fault_log(&self) -> &FaultLog {
        &self.faults
    }

    /// For a failsafe of the slot's own (the bridge's lost link).
    pub fn fault_log_mut(&mut self) -> &mut FaultLog {
        &mut self.faults
    }
}

/// The plant as a node: the source of states.
pub struct PlantNode {
    model: Plant,
    commands: CommandInput,
    schedule: Schedule,
    /// What the last step applied (it rides in the next state).
    applied: AppliedWrench,
    /// The state to publish next.
    k: u64,
}

impl PlantNode {
    /// The simulated vehicle it steps.
    pub fn model(&self) -> &Plant {
        &self.model
    }

    /// The plant node of `sc`, at its initial state.
    pub fn from_scenario(sc: &Scenario) -> PlantNode {
        PlantNode {
            model: Plant::from_scenario(sc),
            commands: CommandInput::from_scenario(sc),
            schedule: Schedule::from_scenario(sc),
            applied: AppliedWrench::default(),
            k: 0,
        }
    }

    /// State `k`, to publish (`stamp_ns` is the publisher's to set).
    pub fn state(&mut self) -> StateMsg {
        let x = self.model.state();
        let header = Header {
            t: x.t,
            seq: self.k,
            stamp_ns: 0,
            source_seq: self.k,
            source_stamp_ns: 0,
        };
        StateMsg::new(header, x, &self.applied, self.commands.state_code())
    }

    /// Takes a command when it passes the input checks; counts and flags it otherwise.
    pub fn take(&mut self, a: &ActuatorMsg) {
        self.commands.take(a);
    }

    /// Steps `k -> k + 1` with the newest command the guard lets through.
    pub fn step(&mut self) {
        let (command, _) = self.commands.command(self.model.state().t);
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

    /// The failsafe episodes and rejections so far.
    pub fn fault_log(&self) -> &FaultLog {
        self.commands.fault_log()
    }

    /// The same, to make it quiet ([`FaultLog::set_quiet`]).
    pub fn fault_log_mut(&mut self) -> &mut FaultLog {
        self.commands.fault_log_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::failsafe::COMMAND_STALE;

    fn command(t: f64, thrust: f64) -> ActuatorMsg {
        let mut a = ActuatorMsg {
            thrust,
            ..Default::default()
        };
        a.header.t = t;
        a
    }

    #[test]
    fn a_command_its_consumer_cannot_use_is_flagged_once_and_the_last_valid_one_holds() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let sc = Scenario::from_file(&dir.join("../scenarios/paper-simulink.toml")).unwrap();
        let mut commands = CommandInput::from_scenario(&sc);
        assert!(commands.take(&command(0.0, 7.0)));
        commands.reject(0.001);
        assert!(!commands.take(&command(0.001, f64::NAN)));
        let (held, code) = commands.command(0.001);
        assert_eq!((held.thrust(), code), (7.0, 0));
        assert_eq!(commands.state_code(), INVALID_INPUT);
        assert_eq!(commands.state_code(), 0, "flagged once");
        assert_eq!(commands.fault_log().rejected.get("actuator"), Some(&2));
        let (idle, code) = commands.command(1.0);
        assert_eq!(
            (idle.thrust(), code),
            (0.0, COMMAND_STALE),
            "past the budget"
        );
        assert_eq!(commands.state_code(), COMMAND_STALE);
    }
}
