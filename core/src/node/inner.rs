//! The inner loop: backstepping steps 3-4 (eqs. 40-47; step 3 only in rate mode) on every
//! state, as a rate loop runs on its gyro, behind the setpoint watchdog ([`SetpointGuard`]).
//! Without a usable state it sends the safe command (the last command, held open loop).

use super::Node;
use crate::control::{InnerLoop, InnerOutput, InnerParams, Setpoint};
use crate::failsafe::{
    actuation_is_valid, as_output, command_without_state, idle_command, safe_command, Code,
    FailsafeParams, FaultLog, SetpointGuard, INVALID_INPUT, LOST_FLIGHT, STATE_STALE,
};
use crate::fault::{NodeKind, Topic};
use crate::msg::{check, ActuatorMsg, Header, SetpointMsg, StateMsg};
use crate::scenario::{InputMode, LostFlightReaction, Scenario};
use crate::schedule::Schedule;
use crate::vehicle::Vehicle;

/// The inner loop as a node: steps 3-4 on every state and the latest setpoint.
pub struct InnerNode {
    law: InnerLoop,
    guard: SetpointGuard,
    schedule: Schedule,
    vehicle: Vehicle,
    mode: InputMode,
    faults: FaultLog,
    /// The newest valid setpoint; none before the first (no command until then).
    setpoint: Option<Setpoint>,
    /// The header of the last valid state (the safe command is stamped with it).
    last_state: Option<Header>,
    /// The last command computed from a valid state; held open loop while there is no state.
    last_out: Option<InnerOutput>,
    pending: Code,
    /// The outer loop declared the flight lost (its setpoints' lost-flight bits, latched).
    lost: Code,
    /// The flight's phase on the newest setpoint (`crate::flight`): the motors idle unless it
    /// flies.
    phase: u8,
    /// The reaction is `terminate`: once lost, motors off.
    terminate: bool,
    seq: u64,
    /// No state for this long (wall, s) sends the safe command.
    state_budget: f64,
}

impl InnerNode {
    /// The law it steps.
    pub fn law(&self) -> &InnerLoop {
        &self.law
    }

    /// The inner loop node of `sc`.
    pub fn from_scenario(sc: &Scenario) -> InnerNode {
        InnerNode {
            law: InnerLoop::from_scenario(sc),
            guard: SetpointGuard::new(&FailsafeParams::from_scenario(sc)),
            schedule: Schedule::from_scenario(sc),
            vehicle: Vehicle::from_spec(&sc.vehicle),
            mode: sc.control.mode,
            faults: FaultLog::new("inner"),
            setpoint: None,
            last_state: None,
            last_out: None,
            pending: 0,
            lost: 0,
            phase: crate::flight::NO_SEQUENCE,
            terminate: sc.failsafe.on_lost_flight == LostFlightReaction::Terminate,
            seq: 0,
            state_budget: sc.failsafe.state_budget().as_secs_f64(),
        }
    }

    /// The command for the state of header `of`.
    fn publish(&mut self, of: &Header, out: &InnerOutput, code: Code) -> ActuatorMsg {
        let header = Header {
            t: of.t,
            seq: self.seq,
            stamp_ns: 0,
            source_seq: of.seq,
            source_stamp_ns: of.stamp_ns,
        };
        self.seq += 1;
        let mut msg = ActuatorMsg::new(header, out, code);
        msg.phase = self.phase;
        msg
    }

    fn without_state(&self) -> InnerOutput {
        command_without_state(self.last_out.as_ref(), self.mode, &self.vehicle)
    }
}

impl Node for InnerNode {
    type Input = SetpointMsg;
    type Output = ActuatorMsg;
    const KIND: NodeKind = NodeKind::Inner;
    const INPUT: Option<Topic> = Some(Topic::Setpoint);
    const OUTPUT: Topic = Topic::Actuator;

    fn triggered_by(&self, seq: u64) -> bool {
        // The final state: nothing is computed from it.
        seq < self.schedule.steps
    }

    /// On outer ticks the setpoint computed from the same state (an invalid state is answered
    /// at once with the safe command).
    fn owed_input(&self, state: &StateMsg) -> bool {
        self.schedule.is_tick(state.header.seq) && check::state(state)
    }

    fn take(&mut self, sp: &SetpointMsg) {
        if check::setpoint(sp) {
            self.setpoint = Some(sp.setpoint());
            self.lost |= sp.failsafe & LOST_FLIGHT;
            self.phase = sp.phase;
        } else {
            self.faults.reject("setpoint", sp.header.t);
            self.pending |= INVALID_INPUT;
        }
    }

    fn step(&mut self, state: &StateMsg) -> Option<ActuatorMsg> {
        if !check::state(state) {
            // Nothing can be computed from it; the plant is owed an answer (lockstep).
            self.faults.reject("state", state.header.t);
            let code = STATE_STALE | INVALID_INPUT | std::mem::take(&mut self.pending);
            self.faults.update(state.header.t, code);
            let safe = self.without_state();
            return Some(self.publish(&state.header, &safe, code));
        }
        self.last_state = Some(state.header);
        let mut code = std::mem::take(&mut self.pending);
        let setpoint = self.setpoint?;
        let x = state.state();
        let (sp, guard_code) = self.guard.setpoint(&x, Some(&setpoint));
        code |= guard_code;
        let mut out = if crate::flight::motors_on(self.phase) {
            self.law.step(&x, &sp, self.schedule.dt)
        } else {
            // Disarmed or spooling up: idle, and the law at rest for the take-off.
            self.law.reset();
            as_output(idle_command(self.mode))
        };
        if !actuation_is_valid(&out.actuation) {
            // Never hand a non-finite command on, whatever produced it.
            out = as_output(safe_command(self.mode, &self.vehicle));
            code |= INVALID_INPUT;
        }
        if self.terminate && self.lost != 0 {
            // Flight termination: the motors off, whatever the law asks.
            out = as_output(idle_command(self.mode));
            code |= self.lost;
        }
        self.faults.update(x.t, code);
        self.last_out = Some(out);
        Some(self.publish(&state.header, &out, code))
    }

    fn starved_after(&self) -> Option<f64> {
        Some(self.state_budget)
    }

    /// No state within budget: the safe command, flagged, stamped with the last state.
    fn starved(&mut self) -> Option<ActuatorMsg> {
        let last = self.last_state?;
        self.faults.update(last.t, STATE_STALE);
        let safe = self.without_state();
        Some(self.publish(&last, &safe, STATE_STALE))
    }

    fn retune(&mut self, sc: &Scenario) {
        self.law.retune(InnerParams::from_scenario(sc));
    }

    fn fault_log(&self) -> &FaultLog {
        &self.faults
    }

    fn fault_log_mut(&mut self) -> &mut FaultLog {
        &mut self.faults
    }
}
