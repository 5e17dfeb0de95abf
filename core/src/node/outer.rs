//! The outer loop: backstepping steps 1-2 (eqs. 22-39) on each outer tick's state and the
//! field computed from it, behind the field watchdog ([`FieldGuard`]) and the lost-flight
//! detector ([`LostFlightDetector`]: it has the field's `|D|`). With `[flight]` it owns the
//! flight sequence ([`FlightSequence`]), which chooses the field the law follows, and its phase
//! goes out on each setpoint (the inner loop idles the motors when the phase says so).

use super::Node;
use crate::control::{OuterLoop, OuterParams, Setpoint};
use crate::failsafe::{
    Code, FailsafeParams, FaultLog, FieldGuard, LostFlightDetector, INVALID_INPUT, LOST_FLIGHT,
};
use crate::fault::{NodeKind, Topic};
use crate::field::FieldSample;
use crate::flight::{FlightParams, FlightSequence, Guide, Order, NO_SEQUENCE};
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
    /// The flight sequence (`[flight]`); none: following from the start.
    flight: Option<FlightSequence>,
    /// The phase code the setpoints carry.
    phase: u8,
    /// The live `flight.command` value last seen (a command acts when it changes).
    command_code: f64,
    /// A command taken with a new parameter revision, for the next state.
    command: Option<Order>,
}

impl OuterNode {
    /// The law it steps.
    pub fn law(&self) -> &OuterLoop {
        &self.law
    }

    /// The flight sequence, with `[flight]`.
    pub fn flight(&self) -> Option<&FlightSequence> {
        self.flight.as_ref()
    }

    /// The outer loop node of `sc`.
    pub fn from_scenario(sc: &Scenario) -> OuterNode {
        let flight = FlightParams::from_scenario(sc).map(FlightSequence::new);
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
            phase: flight.as_ref().map_or(NO_SEQUENCE, |f| f.phase().code()),
            flight,
            command_code: sc.flight.as_ref().map_or(0.0, |f| f.command),
            command: None,
        }
    }

    /// The setpoint for a valid state, and the failsafe bits of computing it.
    fn compute(&mut self, state: &StateMsg) -> (Option<Setpoint>, Code) {
        let x = state.state();
        let (field, stale) = self.guard.field(&x, self.field.as_ref());
        let code = stale | self.lost.check(&x, field.d.norm());
        let field = self.lost.react(&x, field);
        let sp = self.fly(&x, &field, code & LOST_FLIGHT != 0);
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

impl OuterNode {
    /// The law's step at `x` on the field the flight sequence chooses (`mission` the guidance
    /// field; without `[flight]` always it), or, while the motors idle, a resting setpoint.
    fn fly(&mut self, x: &crate::plant::PlantState, mission: &FieldSample, lost: bool) -> Setpoint {
        let dt = self.schedule.dt_outer();
        let Some(seq) = &mut self.flight else {
            return self.law.step(x, mission, dt);
        };
        if let Some(order) = self.command.take() {
            let cmd = order.command;
            match seq.order(order, x) {
                Ok(()) => crate::say!("flight: {} at t = {:.3} s", cmd.name(), x.t),
                Err(why) => {
                    crate::say!("flight: {} refused at t = {:.3} s: {why}", cmd.name(), x.t)
                }
            }
        }
        let last_thrust = self.last.map_or(0.0, |sp| sp.thrust);
        let heading = self.law.heading(mission);
        let guide = seq.step(x, mission, heading, lost, last_thrust, dt);
        self.phase = seq.phase().code();
        match guide {
            Guide::Idle => {
                self.law.reset();
                resting_setpoint(x)
            }
            Guide::Follow { field, heading: h } => self.law.step_at_heading(
                x,
                &field,
                dt,
                h.unwrap_or_else(|| self.law.heading(&field)),
            ),
        }
    }
}

/// What the outer loop sends while the motors idle: no thrust, the attitude the vehicle has.
fn resting_setpoint(x: &crate::plant::PlantState) -> Setpoint {
    use nalgebra::Vector3;
    Setpoint {
        t: x.t,
        thrust: 0.0,
        o_d: x.o,
        omega_d: Vector3::zeros(),
        omega_d_dot: Vector3::zeros(),
        a: Vector3::zeros(),
        z_p: Vector3::zeros(),
        z_v: Vector3::zeros(),
        z_vi: Vector3::zeros(),
        v_pv: 0.0,
        flags: 0,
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
        let mut msg = SetpointMsg::new(header, &setpoint, code);
        msg.phase = self.phase;
        Some(msg)
    }

    /// Its own tick's field, computed within microseconds, is worth half a period.
    fn realtime_input_wait(&self) -> f64 {
        0.5 * self.schedule.dt_outer()
    }

    fn retune(&mut self, sc: &Scenario) {
        self.law.retune(OuterParams::from_scenario(sc));
        let code = sc.flight.as_ref().map_or(0.0, |f| f.command);
        if code != self.command_code {
            self.command_code = code;
            // The scenario's rules made it a command's code.
            self.command = Order::from_value(code).ok();
        }
    }

    fn fault_log(&self) -> &FaultLog {
        &self.faults
    }

    fn fault_log_mut(&mut self) -> &mut FaultLog {
        &mut self.faults
    }
}
