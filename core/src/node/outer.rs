//! The outer loop: backstepping steps 1-2 (eqs. 22-39) on each outer tick's state and the
//! field computed from it, behind the field watchdog ([`FieldGuard`]) and the lost-flight
//! detector ([`LostFlightDetector`]: it has the field's `|D|`).

use super::Node;
use crate::control::{OuterLoop, OuterParams, Setpoint};
use crate::failsafe::{
    Code, FailsafeParams, FaultLog, FieldGuard, LostFlightDetector, INVALID_INPUT,
};
use crate::fault::{NodeKind, Topic};
use crate::field::FieldSample;
use crate::msg::{check, FieldMsg, Header, SetpointMsg, StateMsg};
use crate::scenario::Scenario;
use crate::schedule::Schedule;

/// The outer loop as a node: steps 1-2 on each outer tick's state and the latest field.
pub struct OuterNode {
    law: OuterLoop,
    guard: FieldGuard,
    lost: LostFlightDetector,
    schedule: Schedule,
    faults: FaultLog,
    /// The newest valid field sample.
    field: Option<FieldSample>,
    /// The last setpoint computed from a valid state (sent again, flagged, when nothing better).
    last: Option<Setpoint>,
    /// Failsafe bits raised by inputs since the last step.
    pending: Code,
    seq: u64,
}

impl OuterNode {
    /// The law it steps.
    pub fn law(&self) -> &OuterLoop {
        &self.law
    }

    /// The outer loop node of `sc`.
    pub fn from_scenario(sc: &Scenario) -> OuterNode {
        OuterNode {
            law: OuterLoop::from_scenario(sc),
            guard: FieldGuard::new(&FailsafeParams::from_scenario(sc)),
            lost: LostFlightDetector::new(&FailsafeParams::from_scenario(sc)),
            schedule: Schedule::from_scenario(sc),
            faults: FaultLog::new("outer"),
            field: None,
            last: None,
            pending: 0,
            seq: 0,
        }
    }

    /// The setpoint for a valid state, and the failsafe bits of computing it.
    fn compute(&mut self, state: &StateMsg) -> (Option<Setpoint>, Code) {
        let x = state.state();
        let (field, stale) = self.guard.field(&x, self.field.as_ref());
        let code = stale | self.lost.check(&x, field.d.norm());
        let field = self.lost.react(&x, field);
        let sp = self.law.step(&x, &field, self.schedule.dt_outer());
        let header = Header {
            t: x.t,
            ..Header::default()
        };
        if check::setpoint(&SetpointMsg::new(header, &sp, 0)) {
            self.last = Some(sp);
            (Some(sp), code)
        } else {
            // Never hand a non-finite setpoint on: the last good one, flagged.
            (self.last, code | INVALID_INPUT)
        }
    }
}

impl Node for OuterNode {
    type Input = FieldMsg;
    type Output = SetpointMsg;
    const KIND: NodeKind = NodeKind::Outer;
    const INPUT: Option<Topic> = Some(Topic::Field);
    const OUTPUT: Topic = Topic::Setpoint;

    fn triggered_by(&self, seq: u64) -> bool {
        self.schedule.is_tick(seq) && seq < self.schedule.steps
    }

    /// An invalid state gets no field (guidance skips it): nothing to wait for.
    fn owed_input(&self, state: &StateMsg) -> bool {
        check::state(state)
    }

    fn take(&mut self, f: &FieldMsg) {
        match f.sample().filter(|_| check::field(f)) {
            Some(sample) => self.field = Some(sample),
            None => {
                self.faults.reject("field", f.header.t);
                self.pending |= INVALID_INPUT;
            }
        }
    }

    fn step(&mut self, state: &StateMsg) -> Option<SetpointMsg> {
        let mut code = std::mem::take(&mut self.pending);
        let setpoint = if check::state(state) {
            let (sp, c) = self.compute(state);
            code |= c;
            sp
        } else {
            // Nothing can be computed from it: the last setpoint again, flagged (the inner
            // loop is owed a setpoint in lockstep).
            self.faults.reject("state", state.header.t);
            code |= INVALID_INPUT;
            self.last
        };
        self.faults.update(state.header.t, code);
        let setpoint = setpoint?;
        let header = Header {
            // A setpoint sent again keeps its own time: its age stays honest.
            t: setpoint.t,
            seq: self.seq,
            stamp_ns: 0,
            source_seq: state.header.seq,
            source_stamp_ns: state.header.stamp_ns,
        };
        self.seq += 1;
        Some(SetpointMsg::new(header, &setpoint, code))
    }

    /// Its own tick's field, computed within microseconds, is worth half a period.
    fn realtime_input_wait(&self) -> f64 {
        0.5 * self.schedule.dt_outer()
    }

    fn retune(&mut self, sc: &Scenario) {
        self.law.retune(OuterParams::from_scenario(sc));
    }

    fn fault_log(&self) -> &FaultLog {
        &self.faults
    }

    fn fault_log_mut(&mut self) -> &mut FaultLog {
        &mut self.faults
    }
}
