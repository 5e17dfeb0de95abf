//! Commands to MAVLink: the guarded actuation at a received state, as the message the peer
//! steps on (`HIL_ACTUATOR_CONTROLS` in torque mode, `SET_ATTITUDE_TARGET` in rate mode), and
//! what it asks of the vehicle.

use igc::plant::{Actuation, AppliedWrench};
use igc::scenario::{InputMode, Scenario};
use igc::vehicle::Vehicle;
use igc_mavlink::hil::{self, LinkState, MavMessage};
use igc_runtime::ipc::Res;
use nalgebra::Vector3;
use std::path::Path;

pub struct Commander {
    vehicle: Vehicle,
    mode: InputMode,
    thrust_scale: f64,
    peer_system_id: u8,
    lockstep: bool,
}

impl Commander {
    /// Torque mode sends rotor commands, so it needs the scenario's rotor model (an error names
    /// the key in `scenario`, the file, otherwise).
    pub fn new(sc: &Scenario, scenario: &Path, lockstep: bool) -> Res<Commander> {
        let vehicle = Vehicle::from_spec(&sc.vehicle);
        if sc.control.mode == InputMode::Torque && vehicle.rotors.is_none() {
            return Err(format!(
                "{}: `vehicle.rotors`: torque mode over MAVLink sends rotor commands \
                 (HIL_ACTUATOR_CONTROLS, u_i = f_i / force_max) and needs the scenario's rotor \
                 model; add [vehicle.rotors] or use control.mode = \"rate\"",
                scenario.display()
            )
            .into());
        }
        Ok(Commander {
            thrust_scale: hil::thrust_scale(&vehicle),
            vehicle,
            mode: sc.control.mode,
            peer_system_id: sc.hil.peer_system_id,
            lockstep,
        })
    }

    /// The actuator sample's mode byte (`msg::ActuatorMsg::mode`) this commander can send.
    pub fn mode_byte(&self) -> u8 {
        match self.mode {
            InputMode::Torque => 0,
            InputMode::Rate => 1,
        }
    }

    /// The message for `actuation` at state `st` (its time is the lockstep key), and what it
    /// asks of the vehicle.
    pub fn command(
        &self,
        actuation: &Actuation,
        st: &LinkState,
    ) -> Res<(MavMessage, AppliedWrench)> {
        match (self.mode, *actuation) {
            (
                InputMode::Torque,
                Actuation::Torque {
                    thrust,
                    torque_world,
                },
            ) => {
                let rotors = self.vehicle.rotors.as_ref().ok_or("no rotor model")?;
                let forces = hil::rotor_forces(rotors, &st.o, thrust, &torque_world);
                let (t, tau_body) = rotors.wrench(&forces);
                let msg = hil::hil_actuator_controls(
                    st.time_usec,
                    &forces,
                    rotors.force_max,
                    self.lockstep,
                );
                let asked = AppliedWrench {
                    thrust: t,
                    torque_world: st.o.transform_vector(&tau_body),
                    rotor_commands: forces,
                };
                Ok((MavMessage::HIL_ACTUATOR_CONTROLS(msg), asked))
            }
            (InputMode::Rate, Actuation::Rate { thrust, omega_body }) => {
                let msg = hil::set_attitude_target(
                    (st.time_usec / 1000) as u32,
                    &omega_body,
                    thrust,
                    self.thrust_scale,
                    self.peer_system_id,
                );
                // The vehicle's own rate loop decides the torque: not known here.
                let asked = AppliedWrench {
                    thrust,
                    torque_world: Vector3::zeros(),
                    rotor_commands: [0.0; 4],
                };
                Ok((MavMessage::SET_ATTITUDE_TARGET(msg), asked))
            }
            _ => Err("actuator mode differs from the scenario's control.mode".into()),
        }
    }
}
