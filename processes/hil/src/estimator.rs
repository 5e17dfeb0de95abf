//! The estimator on the peer's sensors (`hil.state_filter = "estimator"`), as PX4's EKF2 flies a
//! simulator: every `HIL_SENSOR` with the gyro and the accelerometer is a step, the state the
//! set flies on is the estimate then (the rates the gyro's less its bias), and the IMU sample
//! then propagates the estimate to the next step. The peer's state message corrects it as a
//! motion-capture pose (`[sensors.mocap]`, at its stamp), `HIL_GPS` as a GNSS fix
//! (`[sensors.gnss]`, measured `delay_s` before its stamp). The filter and its tuning are the
//! in-process estimator's (`igc::node::estimator_of`), so `[sensors]` says what it believes of
//! the peer's sensors.

use igc::estimator::{Estimator, Source};
use igc::scenario::Scenario;
use igc::sensors::{GnssSample, ImuSample, PoseSample, SensorParams};
use igc_mavlink::hil::{self, LinkState, SensorSample};
use nalgebra::Vector3;
use serde::Serialize;

/// The filter and what it was given.
pub struct HilEstimator {
    filter: Estimator,
    /// Measurement delay of `HIL_GPS`, s.
    gnss_delay_s: f64,
    fuse_pose: bool,
    fuse_gnss: bool,
    report: EstimatorReport,
}

/// What the estimator did (`hil.json`'s `estimator`).
#[derive(Debug, Default, Clone, Serialize)]
pub struct EstimatorReport {
    /// `HIL_SENSOR`s stepped on.
    pub imu_samples: u64,
    /// `HIL_SENSOR`s whose stamp was not one step after the last (the filter still steps
    /// one period: a peer's IMU comes once per plant step).
    pub imu_off_period: u64,
    /// State messages fused as a pose, and rejected by the gate (the filter's counts).
    pub pose_fused: u64,
    pub pose_rejected: u64,
    /// `HIL_GPS` positions fused and rejected (the filter's counts), and fixes without 3D.
    pub gnss_fused: u64,
    pub gnss_rejected: u64,
    pub gnss_no_fix: u64,
    /// Steps published while the estimate was unhealthy (`ESTIMATOR_UNHEALTHY`).
    pub unhealthy_steps: u64,
    /// The 1-sigma of position (m), velocity (m/s) and attitude (deg) at the end, per axis.
    pub final_sigma_position_m: [f64; 3],
    pub final_sigma_velocity_m_s: [f64; 3],
    pub final_sigma_attitude_deg: [f64; 3],
    /// The gyro and accelerometer biases estimated at the end (rad/s, m/s^2, FLU).
    pub final_gyro_bias: [f64; 3],
    pub final_accel_bias: [f64; 3],
}

impl HilEstimator {
    /// The estimator of `sc` when `hil.state_filter = "estimator"` (the scenario's rules
    /// require `[sensors]` with a position source then).
    pub fn from_scenario(sc: &Scenario) -> Option<HilEstimator> {
        if sc.hil.state_filter != igc::scenario::StateFilterKind::Estimator {
            return None;
        }
        let params = SensorParams::from_spec(sc.sensors.as_ref()?);
        let filter = igc::node::estimator_of(sc, sc.rates.plant_dt())?;
        Some(HilEstimator {
            filter,
            gnss_delay_s: params.gnss.map_or(0.0, |g| g.delay_s),
            fuse_pose: params.mocap.is_some(),
            fuse_gnss: params.gnss.is_some(),
            report: EstimatorReport::default(),
        })
    }

    /// The filter.
    pub fn filter(&self) -> &Estimator {
        &self.filter
    }

    /// The peer's state message `st`: a pose at its stamp (position and attitude; its rates
    /// and velocity are not used).
    pub fn observe(&mut self, st: &LinkState) {
        if !self.fuse_pose {
            return;
        }
        let pose = PoseSample {
            t: st.t(),
            p: st.p,
            o: st.o,
        };
        self.filter.fuse_mocap(&pose);
    }

    /// A `HIL_GPS` fix (a 3D fix or better), measured `delay_s` before its stamp.
    pub fn gnss(&mut self, g: &hil::GnssSample) {
        if !self.fuse_gnss {
            return;
        }
        if g.fix_type < 3 {
            self.report.gnss_no_fix += 1;
            return;
        }
        let fix = GnssSample {
            t: g.t - self.gnss_delay_s,
            p: g.position_world,
            v: g.velocity_world,
        };
        self.filter.fuse_gnss(&fix);
    }

    /// The step of `HIL_SENSOR` `s` (gyro and accelerometer present): the state to publish
    /// (the estimate at its time, the rates its gyro's less the bias) and whether the
    /// estimate is healthy; then the sample propagates the estimate one period.
    pub fn step(&mut self, s: &SensorSample, time_usec: u64) -> (LinkState, bool) {
        let (Some(gyro), Some(accel)) = (s.gyro_body, s.accel_body) else {
            unreachable!("the link passes IMU samples only");
        };
        let period = self.filter.params().imu_period;
        if self.report.imu_samples > 0 && (s.t - self.filter.nominal().t).abs() > 0.5 * period {
            self.report.imu_off_period += 1;
        }
        let healthy = self.filter.health().healthy();
        let e = self.filter.step(Some(&ImuSample {
            t: s.t,
            gyro_body: gyro,
            accel_body: accel,
        }));
        let state = LinkState {
            time_usec,
            peer_time_usec: s.peer_time_usec,
            p: e.p,
            v: e.v,
            o: e.o,
            omega_world: e.o.transform_vector(&e.omega_body),
            specific_force_body: Some(accel),
        };
        if !healthy {
            self.report.unhealthy_steps += 1;
        }
        self.report.imu_samples += 1;
        (state, healthy)
    }

    /// The report, with the filter's uncertainty and biases now.
    pub fn report(&self) -> EstimatorReport {
        let [p, v, a] = self.filter.sigmas();
        let x = self.filter.nominal();
        let arr = |v: Vector3<f64>| [v.x, v.y, v.z];
        let (pose, gnss) = (
            self.filter.count(Source::Mocap),
            self.filter.count(Source::GnssPosition),
        );
        EstimatorReport {
            pose_fused: pose.fused,
            pose_rejected: pose.rejected,
            gnss_fused: gnss.fused,
            gnss_rejected: gnss.rejected,
            final_sigma_position_m: arr(p),
            final_sigma_velocity_m_s: arr(v),
            final_sigma_attitude_deg: arr(a.map(f64::to_degrees)),
            final_gyro_bias: arr(x.gyro_bias),
            final_accel_bias: arr(x.accel_bias),
            ..self.report.clone()
        }
    }
}
