//! Commands to MAVLink: the guarded actuation at a received state, as the message the peer
//! steps on (`HIL_ACTUATOR_CONTROLS` in torque mode, `SET_ATTITUDE_TARGET` in rate mode), and
//! what it asks of the vehicle.

use igc::plant::{Actuation, AppliedWrench};
use igc::scenario::{InputMode, Scenario};
use igc::vehicle::Vehicle;
use igc_mavlink::hil::{self, LinkState, MavMessage};
use igc_mavlink::px4::ActuatorMap;
use igc_runtime::ipc::Res;
use nalgebra::Vector3;
use std::path::Path;

pub struct Commander {
    vehicle: Vehicle,
    /// Torque mode: rotor forces to controls (`hil.actuator_output`).
    map: Option<ActuatorMap>,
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
        let map = match &sc.vehicle.rotors {
            Some(rotors) => Some(
                ActuatorMap::new(sc.hil.actuator_output, sc.hil.thrust_model_factor, rotors)
                    .map_err(|e| {
                        format!("{}: `hil.thrust_model_factor`: {e}", scenario.display())
                    })?,
            ),
            None => None,
        };
        Ok(Commander {
            map,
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
                let allocated = hil::rotor_forces(rotors, &st.o, thrust, &torque_world);
                let (t, tau_body) = rotors.wrench(&allocated.forces);
                let map = self.map.as_ref().ok_or("no actuator map")?;
                let controls = map.controls(&allocated.forces[..rotors.count()]);
                let msg = hil::hil_actuator_controls_of(st.peer_time_usec, controls, self.lockstep);
                let asked = AppliedWrench {
                    thrust: t,
                    torque_world: st.o.transform_vector(&tau_body),
                    rotor_commands: allocated.forces,
                    saturation: allocated.saturation,
                };
                Ok((MavMessage::HIL_ACTUATOR_CONTROLS(msg), asked))
            }
            (InputMode::Rate, Actuation::Rate { thrust, omega_body }) => {
                let msg = hil::set_attitude_target(
                    (st.peer_time_usec / 1000) as u32,
                    &omega_body,
                    thrust,
                    self.thrust_scale,
                    self.peer_system_id,
                );
                // The vehicle's own rate loop decides the torque: not known here.
                let asked = AppliedWrench {
                    thrust,
                    torque_world: Vector3::zeros(),
                    rotor_commands: [0.0; igc::rotors::MAX_ROTORS],
                    saturation: 0,
                };
                Ok((MavMessage::SET_ATTITUDE_TARGET(msg), asked))
            }
            _ => Err("actuator mode differs from the scenario's control.mode".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use std::path::PathBuf;

    fn scenario(name: &str) -> (Scenario, PathBuf) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../scenarios")
            .join(format!("{name}.toml"));
        (Scenario::from_file(&path).unwrap(), path)
    }

    fn state(time_usec: u64) -> LinkState {
        LinkState {
            time_usec,
            peer_time_usec: time_usec,
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            o: UnitQuaternion::identity(),
            omega_world: Vector3::zeros(),
            specific_force_body: None,
        }
    }

    #[test]
    fn torque_mode_without_rotors_names_the_key_and_the_file() {
        let (sc, path) = scenario("paper-simulink");
        let e = Commander::new(&sc, &path, true).err().unwrap().to_string();
        assert!(e.contains("`vehicle.rotors`"), "{e}");
        assert!(e.contains("paper-simulink.toml"), "{e}");
    }

    #[test]
    fn a_torque_command_is_rotor_controls_keyed_by_the_states_time() {
        let (sc, path) = scenario("paper-simulink-hil");
        let commander = Commander::new(&sc, &path, true).unwrap();
        let hover = sc.vehicle.mass * 9.81;
        let actuation = Actuation::Torque {
            thrust: hover,
            torque_world: Vector3::new(0.0, 0.0, 0.5),
        };
        let (msg, asked) = commander.command(&actuation, &state(1_234_000)).unwrap();
        let MavMessage::HIL_ACTUATOR_CONTROLS(m) = msg else {
            panic!("{msg:?}");
        };
        assert_eq!(m.time_usec, 1_234_000);
        assert!(!m.flags.is_empty(), "the lockstep flag");
        let force_max = commander.vehicle.rotors.as_ref().unwrap().force_max;
        for (u, f) in m.controls[..4].iter().zip(asked.rotor_commands) {
            assert!(
                (*u as f64 * force_max - f).abs() <= 1e-6 * force_max,
                "{u} {f}"
            );
        }
        assert!((asked.thrust - hover).abs() < 1e-6 * hover, "{asked:?}");
        assert!((asked.torque_world.z - 0.5).abs() < 1e-6, "{asked:?}");
    }

    #[test]
    fn px4_normalized_sends_the_inverse_thrust_curve_in_px4s_order() {
        let (mut sc, path) = scenario("paper-simulink-quad-x");
        sc.hil.actuator_output = igc::scenario::ActuatorOutput::Px4Normalized;
        sc.hil.thrust_model_factor = 1.0;
        let commander = Commander::new(&sc, &path, true).unwrap();
        let actuation = Actuation::Torque {
            thrust: sc.vehicle.mass * 9.81,
            torque_world: Vector3::new(0.03, -0.02, 0.01),
        };
        let (msg, asked) = commander.command(&actuation, &state(1000)).unwrap();
        let MavMessage::HIL_ACTUATOR_CONTROLS(m) = msg else {
            panic!("{msg:?}");
        };
        let force_max = commander.vehicle.rotors.as_ref().unwrap().force_max;
        // quad_x is in PX4's order already; thrust quadratic in the command.
        for j in 0..4 {
            let u = m.controls[j] as f64;
            let f = asked.rotor_commands[j];
            assert!(f > 0.5 && f < force_max, "{asked:?}");
            assert!(
                (u * u * force_max - f).abs() <= 1e-6 * f,
                "motor {j}: {u} against {f}"
            );
        }
    }

    #[test]
    fn a_command_in_another_mode_than_the_scenarios_is_an_error() {
        let (sc, path) = scenario("paper-simulink-hil");
        let commander = Commander::new(&sc, &path, false).unwrap();
        assert_eq!(commander.mode_byte(), 0);
        let rate = Actuation::Rate {
            thrust: 1.0,
            omega_body: Vector3::zeros(),
        };
        let e = commander.command(&rate, &state(0)).err().unwrap();
        assert!(e.to_string().contains("control.mode"), "{e}");
    }
}
