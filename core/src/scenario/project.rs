//! The scenario projected onto each law: every law (`control`, `field`, `failsafe`, `plant`) is
//! built from and retuned with its own parameters, and these are the one place that reads them
//! out of a checked [`Scenario`] (also a retuned one: `crate::tuning`).

use super::Scenario;
use crate::control::{InnerLoop, InnerParams, OuterLoop, OuterParams};
use crate::failsafe::FailsafeParams;
use crate::field::{FieldParams, VectorField};
use crate::plant::{Air, Disturbances, Plant, PlantState};
use crate::wind::{Wind, WindParams};
use nalgebra::{UnitQuaternion, Vector4};

impl OuterParams {
    /// The outer loop's gains and limits in `sc`.
    pub fn from_scenario(sc: &Scenario) -> OuterParams {
        OuterParams::from_specs(&sc.gains, &sc.vehicle, &sc.control, &sc.field)
    }
}

impl OuterLoop {
    /// The outer loop of `sc`, at rest.
    pub fn from_scenario(sc: &Scenario) -> OuterLoop {
        OuterLoop::new(OuterParams::from_scenario(sc))
    }
}

impl InnerParams {
    /// The inner loop's gains, input mode and airframe in `sc`.
    pub fn from_scenario(sc: &Scenario) -> InnerParams {
        InnerParams::from_specs(&sc.gains, &sc.control, &sc.vehicle)
    }
}

impl InnerLoop {
    /// The inner loop of `sc`, at rest.
    pub fn from_scenario(sc: &Scenario) -> InnerLoop {
        InnerLoop::new(InnerParams::from_scenario(sc))
    }
}

impl FieldParams {
    /// The field's parameters in `sc`.
    pub fn from_scenario(sc: &Scenario) -> FieldParams {
        FieldParams::from_specs(&sc.gains, &sc.field)
    }
}

impl VectorField {
    /// The field of `sc`, from the curve and obstacles it built (the scenario reported their
    /// errors, so this cannot fail).
    pub fn from_scenario(sc: &Scenario) -> VectorField {
        VectorField::new(
            sc.curve.built().clone(),
            sc.obstacles.built().clone(),
            FieldParams::from_scenario(sc),
        )
    }
}

impl FailsafeParams {
    /// The watchdogs' budgets, hold and descent in `sc`.
    pub fn from_scenario(sc: &Scenario) -> FailsafeParams {
        FailsafeParams::from_specs(&sc.failsafe, &sc.vehicle, &sc.control)
    }
}

impl crate::flight::FlightParams {
    /// The flight sequence's parameters in `sc`; `None` without `[flight]`.
    pub fn from_scenario(sc: &Scenario) -> Option<crate::flight::FlightParams> {
        let flight = sc.flight.as_ref()?;
        Some(crate::flight::FlightParams::from_specs(
            flight,
            &sc.plant,
            &sc.failsafe,
            &sc.vehicle,
        ))
    }
}

impl PlantState {
    /// The state `sc` starts from (`[initial]`, at t = 0).
    pub fn from_scenario(sc: &Scenario) -> PlantState {
        let i = &sc.initial;
        let [w, x, y, z] = i.orientation;
        PlantState {
            t: 0.0,
            p: i.position.into(),
            v: i.velocity.into(),
            o: UnitQuaternion::from_quaternion(Vector4::new(x, y, z, w).into()),
            omega_world: i.omega_world.into(),
            rotor_forces: [0.0; crate::rotors::MAX_ROTORS],
        }
    }
}

impl Plant {
    /// The simulated vehicle of `sc`: its airframe (`[plant]` over `[vehicle]`), disturbances,
    /// drag and wind, and initial state.
    pub fn from_scenario(sc: &Scenario) -> Plant {
        let plant = Plant::new(
            sc.plant.built().clone(),
            Disturbances::from_specs(&sc.disturbances),
            PlantState::from_scenario(sc),
            sc.rates.plant_substeps,
        );
        let plant = match Air::from_scenario(sc) {
            Some(air) => plant.with_air(air),
            None => plant,
        };
        match sc.plant.ground_m {
            Some(height) => plant.with_ground(height),
            None => plant,
        }
    }
}

impl WindParams {
    /// The wind of `sc`'s `[wind]`, with its defaults taken (the altitude from `[initial]`).
    pub fn from_scenario(sc: &Scenario) -> Option<WindParams> {
        let w = sc.wind.as_ref()?;
        Some(WindParams::from_spec(w, sc.initial.position[2]))
    }
}

impl Air {
    /// The drag and wind of `sc`; none without drag (the wind acts only through it: the
    /// scenario's rules refuse a wind without drag), so the paper's model stays as it is.
    pub fn from_scenario(sc: &Scenario) -> Option<Air> {
        let drag = nalgebra::Vector3::from(sc.plant.drag);
        if drag == nalgebra::Vector3::zeros() {
            return None;
        }
        let dt = sc.rates.plant_dt();
        let wind = WindParams::from_scenario(sc).map(|p| Wind::new(&p, dt));
        Some(Air::new(drag, wind))
    }
}
