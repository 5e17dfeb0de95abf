//! The plant's slot: what [`super::run_plant`] drives. The simulated plant ([`PlantNode`])
//! computes each state from the command it took; a bridge (`igc-hil`) receives each state from
//! an external simulator or vehicle and sends the command there. Everything else (the ports,
//! the scripted faults, the owed-command waits, losing and regaining the commander, real-time
//! deadlines, monitoring, heartbeats, pacing to the recorder, STOP and signals) is the driver's,
//! the same for both. With `[sensors]`, the simulated plant is read by its sensors
//! ([`SensedPlant`]): its states are the truth, for the recorder, and what the sensors read goes
//! to the estimator's process (`super::run_estimator`), whose states the loops fly on.

use super::context::Context;
use crate::ipc::Res;
use igc::failsafe::FaultLog;
use igc::msg::{ActuatorMsg, SensorMsg, StateMsg};
use igc::node::{PlantNode, SensorNode};
use igc::sensors::Readings;

/// Real time: who keeps the clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// The source has no clock of its own: the driver steps it on absolute deadlines, one plant
    /// period apart (the simulated plant).
    Deadlines,
    /// The states come on an external clock (a free-running peer): the driver waits up to one
    /// plant period for the command computed from each state, then steps at once.
    Peer,
}

/// What sits in the plant's slot.
pub trait Source {
    /// State `k`, the next to publish (its stamps are the driver's to set), waited for through
    /// `cx` as long as it must be. `None` ends the run: a STOP, a signal, or an end of the
    /// source's own, which [`Source::finish`] reports.
    fn next_state(&mut self, cx: &mut Context) -> Res<Option<StateMsg>>;

    /// One command, as the scenario's fault script delivers it.
    fn take(&mut self, command: &ActuatorMsg);

    /// Acts on the commands taken since the last state: the step to the next state, or the
    /// guarded command sent on.
    fn step(&mut self) -> Res<()>;

    /// Real time: who keeps the clock.
    fn pace(&self) -> Pace {
        Pace::Deadlines
    }

    /// The failsafe episodes and rejections so far.
    fn fault_log(&self) -> &FaultLog;

    /// Does the set fly on the estimator's process? Then the driver publishes
    /// [`Source::sensors`] of each state on `sensors`, for the estimator, which publishes the
    /// states the loops fly on. Asked once, before the run.
    fn sensed(&self) -> bool {
        false
    }

    /// Sensed: are the states this source returns the vehicle's truth (the driver publishes
    /// them on `truth`, for the recorder)? A bridge's peer may have none to give.
    fn publishes_truth(&self) -> bool {
        self.sensed()
    }

    /// What the sensors read of the state [`Source::next_state`] returned last, `stamped` as
    /// the driver published it (a sensed source only).
    fn sensors(&self, _stamped: &StateMsg) -> Option<SensorMsg> {
        None
    }

    /// Sensed, before each step: the estimator's newest state (in lockstep the one the
    /// commands taken were computed from).
    fn estimated(&mut self, _state: &StateMsg) {}

    /// After the run, once STOP is sent: the source's own report; an error fails the process.
    fn finish(&mut self, _cx: &Context) -> Res<()> {
        Ok(())
    }
}

impl Source for PlantNode {
    fn next_state(&mut self, _cx: &mut Context) -> Res<Option<StateMsg>> {
        Ok(Some(self.state()))
    }

    fn take(&mut self, command: &ActuatorMsg) {
        PlantNode::take(self, command);
    }

    fn step(&mut self) -> Res<()> {
        PlantNode::step(self);
        Ok(())
    }

    fn fault_log(&self) -> &FaultLog {
        PlantNode::fault_log(self)
    }
}

/// The simulated plant read by its sensors (`igc::node::SensorNode`), as `igc::sim` reads it:
/// its states go out as the truth, and what the sensors read of each to the estimator.
pub struct SensedPlant {
    plant: PlantNode,
    sensors: SensorNode,
    /// What the sensors read of the last state returned.
    readings: Readings,
}

impl SensedPlant {
    /// `plant` read by `sensors`.
    pub fn new(plant: PlantNode, sensors: SensorNode) -> SensedPlant {
        SensedPlant {
            plant,
            sensors,
            readings: Readings::default(),
        }
    }
}

impl Source for SensedPlant {
    /// The plant's state now, read by the sensors (what `igc::sim` does before its loops).
    fn next_state(&mut self, _cx: &mut Context) -> Res<Option<StateMsg>> {
        let truth = self.plant.state();
        let acceleration_world = self.plant.model().acceleration();
        self.readings = self.sensors.read(&truth, &acceleration_world);
        Ok(Some(truth))
    }

    fn take(&mut self, command: &ActuatorMsg) {
        self.plant.take(command);
    }

    fn step(&mut self) -> Res<()> {
        self.plant.step();
        Ok(())
    }

    fn fault_log(&self) -> &FaultLog {
        self.plant.fault_log()
    }

    fn sensed(&self) -> bool {
        true
    }

    fn sensors(&self, stamped: &StateMsg) -> Option<SensorMsg> {
        Some(SensorMsg::new(stamped, &self.readings))
    }
}
