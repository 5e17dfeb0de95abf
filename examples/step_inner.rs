//! One node stepped by hand: the inner loop (the paper's steps 3-4, attitude and angular
//! velocity with integral action) fed the plant's state at 1 kHz, from a hover tilted by 20
//! degrees back to level. No process, no clock: a step is a function call.
//!
//! `cargo run --release -p igc-examples --example step_inner`

use igc::control::{InnerLoop, Setpoint};
use igc::plant::{Disturbances, Plant, PlantState};
use igc::scenario::Scenario;
use igc::vehicle::Vehicle;
use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let path = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper-simulink.toml"
    ));
    let scenario = match Scenario::from_file(path) {
        Ok(scenario) => scenario,
        Err(e) => {
            eprintln!("step_inner: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut inner = InnerLoop::from_scenario(&scenario);
    // At rest, rolled 20 degrees about the world x axis, with the scenario's airframe and
    // disturbances.
    let mut initial = PlantState::from_scenario(&scenario);
    initial.o = UnitQuaternion::from_euler_angles(20f64.to_radians(), 0.0, 0.0);
    initial.v = Vector3::zeros();
    initial.omega_world = Vector3::zeros();
    let mut plant = Plant::new(
        Vehicle::from_spec(&scenario.vehicle),
        Disturbances::from_specs(&scenario.disturbances),
        initial,
        scenario.rates.plant_substeps,
    );
    let hover_n = plant.vehicle().mass * plant.vehicle().g;
    // What the outer loop would hand over: level attitude, hover thrust, no rotation asked.
    let mut level = Setpoint {
        t: 0.0,
        thrust: hover_n,
        o_d: UnitQuaternion::identity(),
        omega_d: Vector3::zeros(),
        omega_d_dot: Vector3::zeros(),
        a: Vector3::new(0.0, 0.0, plant.vehicle().g),
        z_p: Vector3::zeros(),
        z_v: Vector3::zeros(),
        z_vi: Vector3::zeros(),
        v_pv: 0.0,
        flags: 0,
    };
    let dt_s = 1.0 / scenario.rates.plant_hz;
    let mut tilt_deg = f64::NAN;
    for k in 0..=1000 {
        let state = *plant.state();
        tilt_deg = state.o.angle().to_degrees();
        level.t = state.t; // a fresh setpoint: nothing to extrapolate
        let out = inner.step(&state, &level, dt_s);
        if k % 100 == 0 {
            println!(
                "t = {:.2} s: tilt {:7.4} deg, |omega| {:.4} rad/s, torque x {:8.3} N m, V_ow {:.2e}",
                state.t,
                tilt_deg,
                state.omega_world.norm(),
                out.torque_world.x,
                out.v_ow
            );
        }
        plant.step(&out.actuation, dt_s);
    }
    // The paper's inner gains bring the attitude back within a second.
    if tilt_deg < 0.01 {
        ExitCode::SUCCESS
    } else {
        eprintln!("step_inner: still tilted {tilt_deg} deg after 1 s");
        ExitCode::FAILURE
    }
}
