//! The estimator between the plant and the loops, in two halves as the process set runs them:
//! - [`SensorNode`]: the plant's sensors, sampled from its truth (`crate::sensors`), in the
//!   plant's slot, which sends what they read to the estimator's process;
//! - [`FilterNode`]: the error-state Kalman filter fed by those readings (`crate::estimator`),
//!   and the state the loops fly on made of its estimate (the inner loop's body rates are the
//!   gyro's, bias removed). An unhealthy estimate sets [`ESTIMATOR_UNHEALTHY`] in that state.
//!
//! [`EstimatorNode`] chains the two on every plant step, before the loops, for `crate::sim`;
//! the process set runs the same halves in `igc-plant` and `igc-estimator`, in the same order.

use crate::estimator::{Estimate, Estimator, EstimatorParams, InitialSigma, NominalState, Source};
use crate::failsafe::ESTIMATOR_UNHEALTHY;
use crate::msg::{EstimatorMsg, Header, StateMsg};
use crate::scenario::Scenario;
use crate::sensors::{Readings, SensorParams, Sensors, Truth};
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use std::collections::BTreeMap;

/// The sensors of the plant: what they read of its truth.
#[derive(Debug, Clone)]
pub struct SensorNode {
    sensors: Sensors,
    /// The plant's gravity, m/s^2 (what the accelerometer's truth is taken against).
    g_plant: f64,
}

impl SensorNode {
    /// The sensors of `sc` (`None` without `[sensors]`).
    pub fn from_scenario(sc: &Scenario) -> Option<SensorNode> {
        let params = SensorParams::from_spec(sc.sensors.as_ref()?);
        Some(SensorNode {
            sensors: Sensors::new(&params, sc.rates.plant_dt()),
            g_plant: sc.plant.built().g,
        })
    }

    /// The sensors.
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// What the sensors read of plant state `truth` (its acceleration `acceleration_world`,
    /// m/s^2).
    pub fn read(&mut self, truth: &StateMsg, acceleration_world: &Vector3<f64>) -> Readings {
        let x = truth.state();
        let gravity = Vector3::new(0.0, 0.0, self.g_plant);
        let sensed = Truth {
            t: x.t,
            p: x.p,
            v: x.v,
            o: x.o,
            omega_body: x.o.inverse_transform_vector(&x.omega_world),
            specific_force_body: x
                .o
                .inverse_transform_vector(&(acceleration_world + gravity)),
        };
        self.sensors.step(truth.header.seq, &sensed)
    }
}

/// The filter as a node: the readings of one plant step in, the state the loops fly on out.
#[derive(Debug, Clone)]
pub struct FilterNode {
    filter: Estimator,
    /// Steps, with an IMU sample, and whose state was flagged unhealthy.
    steps: u64,
    imu_steps: u64,
    unhealthy_steps: u64,
}

/// What the filter did over a run (`estimator.json` of the process set).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FilterReport {
    /// Steps (states published), with an IMU sample, and flagged unhealthy.
    pub steps: u64,
    pub imu_steps: u64,
    pub unhealthy_steps: u64,
    /// Per source (`gnss_position`, ...): fused, rejected by the gate, resets.
    pub sources: BTreeMap<&'static str, SourceReport>,
    /// The 1-sigma of position (m), velocity (m/s) and attitude (deg) at the end, per axis.
    pub final_sigma_position_m: [f64; 3],
    pub final_sigma_velocity_m_s: [f64; 3],
    pub final_sigma_attitude_deg: [f64; 3],
    /// The gyro and accelerometer biases estimated at the end (rad/s, m/s^2, FLU).
    pub final_gyro_bias: [f64; 3],
    pub final_accel_bias: [f64; 3],
}

/// One source's counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SourceReport {
    pub fused: u64,
    pub rejected: u64,
    pub resets: u64,
}

impl FilterNode {
    /// The filter of `sc` (`None` without `[sensors]`), started at `[initial]` (where the
    /// vehicle is placed) with its sensors' uncertainty.
    pub fn from_scenario(sc: &Scenario) -> Option<FilterNode> {
        let params = SensorParams::from_spec(sc.sensors.as_ref()?);
        let filter = filter_of(sc, params.imu_period(sc.rates.plant_dt()))?;
        Some(FilterNode {
            filter,
            steps: 0,
            imu_steps: 0,
            unhealthy_steps: 0,
        })
    }

    /// What it did so far.
    pub fn report(&self) -> FilterReport {
        let f = &self.filter;
        let [p, v, a] = f.sigmas();
        let x = f.nominal();
        let sources = Source::ALL
            .iter()
            .map(|&s| {
                let c = f.count(s);
                let counts = SourceReport {
                    fused: c.fused,
                    rejected: c.rejected,
                    resets: c.resets,
                };
                (s.name(), counts)
            })
            .collect();
        FilterReport {
            steps: self.steps,
            imu_steps: self.imu_steps,
            unhealthy_steps: self.unhealthy_steps,
            sources,
            final_sigma_position_m: p.into(),
            final_sigma_velocity_m_s: v.into(),
            final_sigma_attitude_deg: a.map(f64::to_degrees).into(),
            final_gyro_bias: x.gyro_bias.into(),
            final_accel_bias: x.accel_bias.into(),
        }
    }

    /// The filter.
    pub fn estimator(&self) -> &Estimator {
        &self.filter
    }

    /// The filter fuses what arrived in `r` and steps with its IMU sample; returns the state
    /// the loops fly on: `vehicle` (the plant's report of this step) with the estimate's
    /// position, velocity, attitude and rates, and [`ESTIMATOR_UNHEALTHY`] when unhealthy.
    pub fn step(&mut self, vehicle: &StateMsg, r: &Readings) -> StateMsg {
        let f = &mut self.filter;
        if let Some(s) = &r.gnss {
            f.fuse_gnss(s);
        }
        if let Some(s) = &r.mocap {
            f.fuse_mocap(s);
        }
        if let Some(s) = &r.baro {
            f.fuse_baro(s);
        }
        if let Some(s) = &r.mag {
            f.fuse_mag(s);
        }
        let out = fed_state(vehicle, &f.step(r.imu.as_ref()));
        let code = if f.health().healthy() {
            0
        } else {
            ESTIMATOR_UNHEALTHY
        };
        self.steps += 1;
        self.imu_steps += u64::from(r.imu.is_some());
        self.unhealthy_steps += u64::from(code != 0);
        StateMsg {
            failsafe: out.failsafe | code,
            ..out
        }
    }
}

/// The sensors and the filter of one vehicle, chained (the in-process run).
#[derive(Debug, Clone)]
pub struct EstimatorNode {
    sensors: SensorNode,
    filter: FilterNode,
}

impl EstimatorNode {
    /// The estimator of `sc` (`None` without `[sensors]`).
    pub fn from_scenario(sc: &Scenario) -> Option<EstimatorNode> {
        Some(EstimatorNode {
            sensors: SensorNode::from_scenario(sc)?,
            filter: FilterNode::from_scenario(sc)?,
        })
    }

    /// The filter.
    pub fn estimator(&self) -> &Estimator {
        self.filter.estimator()
    }

    /// The sensors.
    pub fn sensors(&self) -> &Sensors {
        self.sensors.sensors()
    }

    /// The sensors read plant state `truth` (its acceleration `acceleration_world`, m/s^2),
    /// and the filter steps on what they read: the state the loops fly on.
    pub fn step(&mut self, truth: &StateMsg, acceleration_world: &Vector3<f64>) -> StateMsg {
        let r = self.sensors.read(truth, acceleration_world);
        self.filter.step(truth, &r)
    }
}

/// The status of `filter` for the state of header `header` (the ground station's
/// `ESTIMATOR_STATUS` and `ODOMETRY` covariances).
pub fn status_of(filter: &Estimator, header: Header) -> EstimatorMsg {
    let [p, v, a] = filter.sigmas();
    let x = filter.nominal();
    let limit = filter.params().unhealthy_after_s;
    let counts = Source::ALL.map(|s| filter.count(s));
    let rejecting = counts.iter().enumerate().fold(0u8, |bits, (i, c)| {
        let long = c.rejecting_since.is_some_and(|t0| x.t - t0 >= limit);
        bits | (u8::from(long) << i)
    });
    EstimatorMsg {
        header,
        sigma_position: p.into(),
        sigma_velocity: v.into(),
        sigma_attitude: a.into(),
        gyro_bias: x.gyro_bias.into(),
        accel_bias: x.accel_bias.into(),
        test_ratio: counts.map(|c| c.test_ratio.unwrap_or(f64::NAN)),
        resets: counts.iter().map(|c| c.resets as u32).sum(),
        rejecting,
        diverged: u8::from(filter.health().diverged),
        _pad: [0; 2],
    }
}

/// The filter of `sc`'s `[sensors]` (`None` without), its IMU sampled every `imu_period` s,
/// started at `[initial]` (where the vehicle is placed) with its sensors' uncertainty: the
/// in-process estimator's, and the bridge's on a peer's sensors.
pub fn filter_of(sc: &Scenario, imu_period: f64) -> Option<Estimator> {
    let spec = sc.sensors.as_ref()?;
    let params = SensorParams::from_spec(spec);
    let g = sc.vehicle.g;
    let mut filter_params = EstimatorParams {
        ground: sc.plant.ground_m,
        ..EstimatorParams::for_sensors(&params, g, imu_period)
    };
    if let Some(tuning) = &spec.estimator {
        filter_params.believe(tuning);
    }
    let i = &sc.initial;
    let [w, x, y, z] = i.orientation;
    let o = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let initial = NominalState {
        t: 0.0,
        p: i.position.into(),
        v: i.velocity.into(),
        o,
        accel_bias: Vector3::zeros(),
        gyro_bias: Vector3::zeros(),
    };
    let position = filter_params
        .gnss
        .map(|g| g.horizontal_sigma)
        .or(filter_params.mocap.map(|m| m.position_sigma))
        .unwrap_or(1.0);
    let sigma = InitialSigma {
        position: position.max(1e-3),
        velocity: 0.1,
        tilt: 0.02,
        yaw: 0.05,
        accel_bias: params.imu.accel_bias_sigma.max(1e-3),
        gyro_bias: params.imu.gyro_bias_sigma.max(1e-4),
    };
    Some(Estimator::new(filter_params, initial, &sigma))
}

/// `vehicle` with the estimate's position, velocity, attitude and rates.
fn fed_state(vehicle: &StateMsg, e: &Estimate) -> StateMsg {
    let q = e.o.quaternion();
    StateMsg {
        p: e.p.into(),
        v: e.v.into(),
        q: [q.w, q.i, q.j, q.k],
        omega_world: e.o.transform_vector(&e.omega_body).into(),
        ..*vehicle
    }
}
