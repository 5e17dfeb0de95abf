//! The peer's sensors for the estimator's process (`hil.state_filter = "estimator"`), as PX4
//! flies a simulator through EKF2: every `HIL_SENSOR` with the gyro and the accelerometer is a
//! step, and what arrived since the last one goes with it to `igc-estimator` as one sample
//! (`igc::msg::SensorMsg`): the peer's state message as a motion-capture pose at its stamp
//! (`[sensors.mocap]`), `HIL_GPS` as a GNSS fix measured `delay_s` before its stamp
//! (`[sensors.gnss]`). The filter is `igc sim`'s, in its own process; `[sensors]` says what it
//! believes of the peer's sensors.

use igc::scenario::Scenario;
use igc::sensors::{GnssSample, ImuSample, PoseSample, Readings, SensorParams};
use igc_mavlink::hil::{self, LinkState, SensorSample};
use serde::Serialize;

/// The readings of the step being gathered, and what was done with the peer's messages.
pub struct PeerSensors {
    /// Measurement delay of `HIL_GPS`, s.
    gnss_delay_s: f64,
    fuse_pose: bool,
    fuse_gnss: bool,
    /// The IMU period the filter steps on (the plant's: one `HIL_SENSOR` a step), s.
    period: f64,
    /// The previous `HIL_SENSOR`'s time, s.
    last_imu_t: Option<f64>,
    pending: Readings,
    report: SensorsReport,
}

/// What the bridge gave the estimator (`hil.json`'s `sensors`; the filter's own counts are in
/// `estimator.json`).
#[derive(Debug, Default, Clone, Serialize)]
pub struct SensorsReport {
    /// `HIL_SENSOR`s stepped on.
    pub imu_samples: u64,
    /// `HIL_SENSOR`s whose stamp was not one step after the last (the filter still steps
    /// one period: a peer's IMU comes once per plant step).
    pub imu_off_period: u64,
    /// State messages passed on as a pose, and those a newer one replaced before the step.
    pub poses: u64,
    pub poses_replaced: u64,
    /// `HIL_GPS` fixes passed on, replaced before the step, and without a 3D fix.
    pub gnss_fixes: u64,
    pub gnss_replaced: u64,
    pub gnss_no_fix: u64,
}

impl PeerSensors {
    /// The peer's sensors of `sc` when `hil.state_filter = "estimator"` (the scenario's rules
    /// require `[sensors]` with a position source then).
    pub fn from_scenario(sc: &Scenario) -> Option<PeerSensors> {
        if sc.hil.state_filter != igc::scenario::StateFilterKind::Estimator {
            return None;
        }
        let params = SensorParams::from_spec(sc.sensors.as_ref()?);
        Some(PeerSensors {
            gnss_delay_s: params.gnss.map_or(0.0, |g| g.delay_s),
            fuse_pose: params.mocap.is_some(),
            fuse_gnss: params.gnss.is_some(),
            period: sc.rates.plant_dt(),
            last_imu_t: None,
            pending: Readings::default(),
            report: SensorsReport::default(),
        })
    }

    /// The peer's state message `st`: a pose at its stamp (position and attitude; its rates
    /// and velocity are not used).
    pub fn observe(&mut self, st: &LinkState) {
        if !self.fuse_pose {
            return;
        }
        self.report.poses_replaced += u64::from(self.pending.mocap.is_some());
        self.report.poses += 1;
        self.pending.mocap = Some(PoseSample {
            t: st.t(),
            p: st.p,
            o: st.o,
        });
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
        self.report.gnss_replaced += u64::from(self.pending.gnss.is_some());
        self.report.gnss_fixes += 1;
        self.pending.gnss = Some(GnssSample {
            t: g.t - self.gnss_delay_s,
            p: g.position_world,
            v: g.velocity_world,
        });
    }

    /// The step of `HIL_SENSOR` `s` (gyro and accelerometer present): the readings gathered
    /// since the last step, with its IMU sample.
    pub fn step(&mut self, s: &SensorSample) -> Readings {
        let (Some(gyro), Some(accel)) = (s.gyro_body, s.accel_body) else {
            unreachable!("the link passes IMU samples only");
        };
        if let Some(last) = self.last_imu_t {
            self.report.imu_off_period +=
                u64::from((s.t - last - self.period).abs() > 0.5 * self.period);
        }
        self.last_imu_t = Some(s.t);
        self.report.imu_samples += 1;
        Readings {
            imu: Some(ImuSample {
                t: s.t,
                gyro_body: gyro,
                accel_body: accel,
            }),
            ..std::mem::take(&mut self.pending)
        }
    }

    /// The report so far.
    pub fn report(&self) -> SensorsReport {
        self.report.clone()
    }
}
