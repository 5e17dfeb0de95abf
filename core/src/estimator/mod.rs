//! The estimator: an error-state Kalman filter (15 error states: position, velocity, attitude,
//! accelerometer and gyro biases) predicted with the IMU and corrected by GNSS position and
//! velocity, motion capture, a barometer, a magnetometer and external pose or odometry
//! observations (a peer's `ODOMETRY` / `HIL_STATE_QUATERNION`), each with its own noise.
//!
//! A late measurement (GNSS, mocap) is fused at its measurement time: the filter keeps the state
//! and covariance before each IMU step over `history_s`, goes back to the one at the
//! measurement's time, fuses, and propagates again through the IMU samples since (the
//! re-propagation EKF2's delayed-state buffer approximates). Every measurement passes a
//! chi-square innovation gate; fused and rejected measurements are counted per source, and a
//! source rejected for longer than `unhealthy_after_s`, or a covariance that is not finite or
//! has grown past `max_position_sigma`, makes the estimate unhealthy (the loops' failsafe bit
//! [`crate::failsafe::ESTIMATOR_UNHEALTHY`]). A position source rejected for `reset_after_s`
//! resets the position to it (a receiver that jumped and stayed). Docs: docs/src/estimator.md.

pub mod eskf;

use crate::sensors::{
    BaroSample, GnssParams, GnssSample, ImuParams, ImuSample, MagSample, MocapParams, PoseSample,
    SensorParams,
};
use crate::spec::EstimatorTuningSpec;
use eskf::{isotropic, picks, skew, Covariance, Filter, Nominal, ProcessNoise, Verdict};
use nalgebra::{Matrix3, SMatrix, SVector, UnitQuaternion, Vector1, Vector3};
use std::collections::VecDeque;

pub use eskf::Nominal as NominalState;

/// The measurement sources, each counted on its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// GNSS position.
    GnssPosition,
    /// GNSS velocity.
    GnssVelocity,
    /// Motion capture pose.
    Mocap,
    /// Barometric altitude.
    Baro,
    /// Magnetometer.
    Mag,
    /// An external pose (a peer's odometry or state message).
    ExternalPose,
    /// An external velocity (a peer's odometry).
    ExternalVelocity,
}

impl Source {
    /// Every source, in counter order.
    pub const ALL: [Source; 7] = [
        Source::GnssPosition,
        Source::GnssVelocity,
        Source::Mocap,
        Source::Baro,
        Source::Mag,
        Source::ExternalPose,
        Source::ExternalVelocity,
    ];

    /// The name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Source::GnssPosition => "gnss-position",
            Source::GnssVelocity => "gnss-velocity",
            Source::Mocap => "mocap",
            Source::Baro => "baro",
            Source::Mag => "mag",
            Source::ExternalPose => "external-pose",
            Source::ExternalVelocity => "external-velocity",
        }
    }

    /// Its place in [`Source::ALL`] (and in the counters).
    pub fn index(self) -> usize {
        Source::ALL.iter().position(|s| *s == self).unwrap_or(0)
    }

    /// How many values one measurement has (its gate's degrees of freedom).
    pub fn dimension(self) -> usize {
        match self {
            Source::Baro => 1,
            Source::Mocap | Source::ExternalPose => 6,
            Source::GnssPosition
            | Source::GnssVelocity
            | Source::Mag
            | Source::ExternalVelocity => 3,
        }
    }
}

/// What happened to one source's measurements.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SourceCount {
    /// Fused.
    pub fused: u64,
    /// Rejected by the gate.
    pub rejected: u64,
    /// Resets of the state to this source.
    pub resets: u64,
    /// Measurement time of the first of the current run of rejections, s.
    pub rejecting_since: Option<f64>,
    /// The last measurement's test ratio: its normalised innovation squared over the gate
    /// (below 1 passes, as EKF2's test ratios); `None` before the first.
    pub test_ratio: Option<f64>,
}

/// How the filter is tuned: what it believes of its sensors, and its health limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// Gravity, m/s^2.
    pub g: f64,
    /// The IMU's noise.
    pub process: ProcessNoise,
    /// The IMU's period, s.
    pub imu_period: f64,
    /// State history kept for late measurements, s.
    pub history_s: f64,
    /// Fuse late measurements at their time (false: as if measured now, the ablation).
    pub delay_compensation: bool,
    /// A source rejected this long makes the estimate unhealthy, s.
    pub unhealthy_after_s: f64,
    /// A position source rejected this long resets the position to it, s.
    pub reset_after_s: f64,
    /// A position 1-sigma beyond this is a diverged estimate, m.
    pub max_position_sigma: f64,
    /// Smallest measurement 1-sigma used, in the measurement's unit (m, rad, m/s, gauss): a
    /// noise-free sensor still disagrees with the IMU's held samples by about a millimetre (or
    /// milliradian) between its frames, and a filter that trusted it more would reject it.
    pub min_sigma: f64,
    /// GNSS noise believed, when fitted.
    pub gnss: Option<GnssParams>,
    /// Mocap noise believed, when fitted.
    pub mocap: Option<MocapParams>,
    /// Barometer 1-sigma, m, when fitted.
    pub baro_sigma: Option<f64>,
    /// Magnetometer (1-sigma gauss, world field gauss), when fitted.
    pub mag: Option<(f64, Vector3<f64>)>,
    /// Height of the ground (world z, m), when known: the estimate is never below it, and
    /// there, not rising, it is stopped and level at its heading (a simulator's ground stops
    /// the vehicle and stands it up without the impact in its IMU; a real IMU sees the impact,
    /// and the constraint then does nothing).
    pub ground: Option<f64>,
}

impl EstimatorParams {
    /// A filter that believes the datasheets of `sensors` (its own sensors' noise), on gravity
    /// `g` and IMU period `imu_period`.
    pub fn for_sensors(sensors: &SensorParams, g: f64, imu_period: f64) -> EstimatorParams {
        EstimatorParams {
            g,
            process: process_noise(&sensors.imu),
            imu_period,
            history_s: 0.5,
            delay_compensation: true,
            unhealthy_after_s: 1.0,
            reset_after_s: 5.0,
            max_position_sigma: 100.0,
            min_sigma: 1e-3,
            gnss: sensors.gnss,
            mocap: sensors.mocap,
            baro_sigma: sensors.baro.map(|b| b.sigma),
            mag: sensors.mag.map(|m| (m.sigma, m.field_world)),
            ground: None,
        }
    }

    /// The noise of `tuning` believed instead of the datasheets', where it gives one (with the
    /// same floors).
    pub fn believe(&mut self, tuning: &EstimatorTuningSpec) {
        if let (Some(m), Some(sigma)) = (&mut self.mocap, tuning.mocap_position_sigma) {
            m.position_sigma = sigma;
        }
        if let Some(a) = tuning.accel_noise_density {
            self.process.accel_noise_density = a.max(MIN_ACCEL_NOISE_DENSITY);
        }
        if let Some(w) = tuning.gyro_noise_density {
            self.process.gyro_noise_density = w.max(MIN_GYRO_NOISE_DENSITY);
        }
    }
}

/// The smallest accelerometer noise density the filter assumes, m/s^2/sqrt(Hz) (a noise-free
/// part's samples are still held over their period while the thrust changes).
pub const MIN_ACCEL_NOISE_DENSITY: f64 = 1e-4;
/// The smallest gyro noise density the filter assumes, rad/s/sqrt(Hz) (the same hold).
pub const MIN_GYRO_NOISE_DENSITY: f64 = 1e-5;

/// The filter's process noise for an IMU: its densities, with a floor so a noise-free IMU still
/// lets measurements in.
pub fn process_noise(imu: &ImuParams) -> ProcessNoise {
    ProcessNoise {
        accel_noise_density: imu.accel_noise_density.max(MIN_ACCEL_NOISE_DENSITY),
        gyro_noise_density: imu.gyro_noise_density.max(MIN_GYRO_NOISE_DENSITY),
        accel_bias_random_walk: imu.accel_bias_random_walk.max(1e-6),
        gyro_bias_random_walk: imu.gyro_bias_random_walk.max(1e-7),
    }
}

/// The initial uncertainty, 1-sigma per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialSigma {
    /// m
    pub position: f64,
    /// m/s
    pub velocity: f64,
    /// rad (roll, pitch)
    pub tilt: f64,
    /// rad
    pub yaw: f64,
    /// m/s^2
    pub accel_bias: f64,
    /// rad/s
    pub gyro_bias: f64,
}

/// The estimate the loops fly on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The estimate's time, s.
    pub t: f64,
    /// World, m.
    pub p: Vector3<f64>,
    /// World, m/s.
    pub v: Vector3<f64>,
    /// Body to world.
    pub o: UnitQuaternion<f64>,
    /// The gyro with its bias removed, body, rad/s.
    pub omega_body: Vector3<f64>,
}

/// The filter's health.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Health {
    /// The state or covariance is not finite, or the position is unknown past its limit.
    pub diverged: bool,
    /// A source has been rejected for longer than `unhealthy_after_s`.
    pub rejecting: bool,
}

impl Health {
    /// Neither diverged nor rejecting.
    pub fn healthy(&self) -> bool {
        !self.diverged && !self.rejecting
    }
}

/// A measurement as the filter fuses it (kept in the history, to fuse again when the filter
/// goes back for a late one).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Obs {
    /// World position, m, and its noise.
    Position(Vector3<f64>, Matrix3<f64>),
    /// World velocity, m/s, and its noise.
    Velocity(Vector3<f64>, Matrix3<f64>),
    /// Position and attitude, with 1-sigmas (m, rad) per axis.
    Pose(Vector3<f64>, UnitQuaternion<f64>, f64, f64),
    /// Altitude, m, and its 1-sigma.
    Altitude(f64, f64),
    /// The field in the body frame, its 1-sigma and the world field, gauss.
    Field(Vector3<f64>, f64, Vector3<f64>),
    /// Not below the ground at this height (world z, m), and there, not rising, stopped and
    /// level at its heading: a constraint, never gated.
    Ground(f64),
}

impl Obs {
    /// Fuses it into `f` (gated).
    fn fuse(&self, f: &mut Filter) -> Verdict {
        match *self {
            Obs::Position(p, r) => f.update(&(p - f.x.p), &picks(eskf::P), &r),
            Obs::Velocity(v, r) => f.update(&(v - f.x.v), &picks(eskf::V), &r),
            Obs::Pose(p, o, sp, sa) => {
                let mut r = SMatrix::<f64, 6, 6>::zeros();
                r.fixed_view_mut::<3, 3>(0, 0).copy_from(&isotropic(sp));
                r.fixed_view_mut::<3, 3>(3, 3).copy_from(&isotropic(sa));
                let mut h = SMatrix::<f64, 6, { eskf::N }>::zeros();
                h.fixed_view_mut::<3, 3>(0, eskf::P)
                    .copy_from(&Matrix3::identity());
                h.fixed_view_mut::<3, 3>(3, eskf::THETA)
                    .copy_from(&Matrix3::identity());
                let mut y = SVector::<f64, 6>::zeros();
                y.fixed_rows_mut::<3>(0).copy_from(&(p - f.x.p));
                y.fixed_rows_mut::<3>(3)
                    .copy_from(&(f.x.o.inverse() * o).scaled_axis());
                f.update(&y, &h, &r)
            }
            Obs::Altitude(z, sigma) => {
                let mut h = SMatrix::<f64, 1, { eskf::N }>::zeros();
                h[(0, eskf::P + 2)] = 1.0;
                let r = SMatrix::<f64, 1, 1>::new(sigma * sigma);
                f.update(&Vector1::new(z - f.x.p.z), &h, &r)
            }
            // A reset, not an update: a Kalman update would put the stop the accelerometer
            // missed into its bias. Not rising, it is what the simulators' ground does to the
            // vehicle (this plant's, RotorPy's), which no IMU sample shows: stopped, and stood
            // level at its heading on its legs.
            Obs::Ground(z) => {
                f.x.p.z = f.x.p.z.max(z);
                if f.x.v.z <= 0.0 {
                    f.x.v = Vector3::zeros();
                    f.x.o = level_at_heading(&f.x.o);
                }
                Verdict::Fused(0.0)
            }
            Obs::Field(field_body, sigma, field_world) => {
                let predicted = f.x.o.inverse_transform_vector(&field_world);
                let mut h = SMatrix::<f64, 3, { eskf::N }>::zeros();
                h.fixed_view_mut::<3, 3>(0, eskf::THETA)
                    .copy_from(&skew(&predicted));
                f.update(&(field_body - predicted), &h, &isotropic(sigma))
            }
        }
    }
}

/// `o` turned level, its heading kept (the body x axis's azimuth).
fn level_at_heading(o: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let body_x = o * Vector3::x();
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), body_x.y.atan2(body_x.x))
}

/// The filter before one IMU step (with the measurements fused since the step before), that
/// step's sample, and those measurements.
#[derive(Debug, Clone)]
struct Snapshot {
    before: Filter,
    imu: ImuSample,
    fused: Vec<Obs>,
}

/// The estimator.
#[derive(Debug, Clone)]
pub struct Estimator {
    params: EstimatorParams,
    filter: Filter,
    history: VecDeque<Snapshot>,
    /// Measurements fused since the last IMU step.
    fused_now: Vec<Obs>,
    last_gyro: Vector3<f64>,
    counts: [SourceCount; 7],
    /// Steps the estimate was below the ground and held on it.
    ground_holds: u64,
}

impl Estimator {
    /// A filter at `initial` with uncertainty `sigma`.
    pub fn new(params: EstimatorParams, initial: Nominal, sigma: &InitialSigma) -> Estimator {
        let mut cov = Covariance::zeros();
        let diag = [
            (eskf::P, [sigma.position; 3]),
            (eskf::V, [sigma.velocity; 3]),
            (eskf::THETA, [sigma.tilt, sigma.tilt, sigma.yaw]),
            (eskf::BA, [sigma.accel_bias; 3]),
            (eskf::BG, [sigma.gyro_bias; 3]),
        ];
        for (block, s) in diag {
            for (i, s) in s.iter().enumerate() {
                cov[(block + i, block + i)] = s * s;
            }
        }
        Estimator {
            params,
            filter: Filter { x: initial, cov },
            history: VecDeque::new(),
            fused_now: Vec::new(),
            last_gyro: Vector3::zeros(),
            counts: [SourceCount::default(); 7],
            ground_holds: 0,
        }
    }

    /// Its tuning.
    pub fn params(&self) -> &EstimatorParams {
        &self.params
    }

    /// The nominal state (with the biases).
    pub fn nominal(&self) -> &Nominal {
        &self.filter.x
    }

    /// The 1-sigma of position (m), velocity (m/s) and attitude (rad), per axis.
    pub fn sigmas(&self) -> [Vector3<f64>; 3] {
        [
            self.filter.sigma(eskf::P),
            self.filter.sigma(eskf::V),
            self.filter.sigma(eskf::THETA),
        ]
    }

    /// The estimate now.
    pub fn estimate(&self) -> Estimate {
        let x = &self.filter.x;
        Estimate {
            t: x.t,
            p: x.p,
            v: x.v,
            o: x.o,
            omega_body: self.last_gyro - x.gyro_bias,
        }
    }

    /// The counters of `source`.
    pub fn count(&self, source: Source) -> SourceCount {
        self.counts[source.index()]
    }

    /// The health now.
    pub fn health(&self) -> Health {
        let f = &self.filter;
        let diverged = !f.finite() || f.sigma(eskf::P).max() > self.params.max_position_sigma;
        let now = f.x.t;
        let limit = self.params.unhealthy_after_s;
        let rejecting = self
            .counts
            .iter()
            .any(|c| c.rejecting_since.is_some_and(|t0| now - t0 >= limit));
        Health {
            diverged,
            rejecting,
        }
    }

    /// One step of the loops: the estimate now, with the rates of `imu`'s gyro less the bias
    /// when a sample came (else the last one's), then the sample propagates the estimate one
    /// period.
    pub fn step(&mut self, imu: Option<&ImuSample>) -> Estimate {
        let mut e = self.estimate();
        if let Some(s) = imu {
            e.omega_body = s.gyro_body - self.filter.x.gyro_bias;
            self.predict(s);
        }
        e
    }

    /// Propagates the estimate over one IMU period with `imu`.
    pub fn predict(&mut self, imu: &ImuSample) {
        let fused = std::mem::take(&mut self.fused_now);
        self.record_and_propagate(imu, fused);
        let keep = (self.params.history_s / self.params.imu_period).ceil() as usize + 1;
        while self.history.len() > keep {
            self.history.pop_front();
        }
        self.hold_above_ground();
    }

    /// Below the ground (`params.ground`): back onto it and, not rising, stopped and level
    /// ([`Obs::Ground`]; kept with the step's measurements, so a late one fused in the past
    /// meets it again).
    fn hold_above_ground(&mut self) {
        let Some(ground) = self.params.ground else {
            return;
        };
        if self.filter.x.p.z < ground {
            let obs = Obs::Ground(ground);
            obs.fuse(&mut self.filter);
            self.fused_now.push(obs);
            self.ground_holds += 1;
        }
    }

    /// How many times the estimate was held on the ground ([`EstimatorParams::ground`]).
    pub fn ground_holds(&self) -> u64 {
        self.ground_holds
    }

    fn record_and_propagate(&mut self, imu: &ImuSample, fused: Vec<Obs>) {
        if self.params.delay_compensation {
            self.history.push_back(Snapshot {
                before: self.filter.clone(),
                imu: *imu,
                fused,
            });
        }
        let p = &self.params;
        self.filter.predict(
            &imu.gyro_body,
            &imu.accel_body,
            p.imu_period,
            p.g,
            &p.process,
        );
        self.last_gyro = imu.gyro_body;
    }

    /// Fuses `obs` of measurement time `t` into the filter as it was then and propagates the
    /// result to now, fusing again what was fused since; into the filter now when `t` is now,
    /// older than the history, or without delay compensation.
    fn at_time(&mut self, t: f64, obs: Obs) -> Verdict {
        let tolerance = 1e-9;
        let past = self.params.delay_compensation && t < self.filter.x.t - tolerance;
        let index = past
            .then(|| {
                self.history
                    .iter()
                    .rposition(|s| s.before.x.t <= t + tolerance)
            })
            .flatten();
        let Some(i) = index else {
            let verdict = obs.fuse(&mut self.filter);
            if verdict.fused() {
                self.fused_now.push(obs);
            }
            return verdict;
        };
        let mut then = self.history[i].before.clone();
        let verdict = obs.fuse(&mut then);
        if verdict.fused() {
            let mut replay: Vec<Snapshot> = self.history.drain(i..).collect();
            replay[0].fused.push(obs);
            self.filter = then;
            for (j, step) in replay.into_iter().enumerate() {
                if j > 0 {
                    for o in &step.fused {
                        o.fuse(&mut self.filter);
                    }
                }
                self.record_and_propagate(&step.imu, step.fused);
            }
            for o in &self.fused_now {
                o.fuse(&mut self.filter);
            }
        }
        verdict
    }

    /// Counts a verdict of `source` on a measurement of time `t`.
    fn tally(&mut self, source: Source, t: f64, verdict: Verdict) -> Verdict {
        let c = &mut self.counts[source.index()];
        let (Verdict::Fused(nis) | Verdict::Rejected(nis)) = verdict;
        c.test_ratio = Some(nis / eskf::CHI2_GATE[source.dimension() - 1]);
        match verdict {
            Verdict::Fused(_) => {
                c.fused += 1;
                c.rejecting_since = None;
            }
            Verdict::Rejected(_) => {
                c.rejected += 1;
                c.rejecting_since.get_or_insert(t);
            }
        }
        verdict
    }

    /// Whether `source` has been rejected for `reset_after_s` by measurement time `t`.
    fn due_reset(&self, source: Source, t: f64) -> bool {
        self.count(source)
            .rejecting_since
            .is_some_and(|t0| t - t0 >= self.params.reset_after_s)
    }

    fn floor(&self, sigma: f64) -> f64 {
        sigma.max(self.params.min_sigma)
    }

    /// A position measurement of time `t` with noise `r`.
    fn position(&mut self, source: Source, t: f64, p: &Vector3<f64>, r: Matrix3<f64>) -> Verdict {
        if self.due_reset(source, t) {
            self.reset_position(source, p, r);
            return Verdict::Fused(0.0);
        }
        let v = self.at_time(t, Obs::Position(*p, r));
        self.tally(source, t, v)
    }

    /// Resets the position to a source rejected too long (at the filter's time: the
    /// measurement's age is within its noise for a source this far off).
    fn reset_position(&mut self, source: Source, p: &Vector3<f64>, r: Matrix3<f64>) {
        self.filter.x.p = *p;
        self.filter.reset_block(eskf::P, r.diagonal().max());
        self.history.clear();
        self.fused_now.clear();
        let c = &mut self.counts[source.index()];
        c.resets += 1;
        c.rejecting_since = None;
        // The state now agrees with the source: its last (rejected) ratio no longer holds.
        c.test_ratio = Some(0.0);
    }

    /// A velocity measurement of time `t` with noise `r`.
    fn velocity(&mut self, source: Source, t: f64, v: &Vector3<f64>, r: Matrix3<f64>) -> Verdict {
        let verdict = self.at_time(t, Obs::Velocity(*v, r));
        self.tally(source, t, verdict)
    }

    /// Fuses a GNSS fix (position, then velocity) at its measurement time.
    pub fn fuse_gnss(&mut self, s: &GnssSample) -> (Verdict, Verdict) {
        let Some(g) = self.params.gnss else {
            return (Verdict::Rejected(f64::NAN), Verdict::Rejected(f64::NAN));
        };
        let (h, v) = (self.floor(g.horizontal_sigma), self.floor(g.vertical_sigma));
        let r = Matrix3::from_diagonal(&Vector3::new(h * h, h * h, v * v));
        let pos = self.position(Source::GnssPosition, s.t, &s.p, r);
        let sv = self.floor(g.velocity_sigma);
        let vel = self.velocity(Source::GnssVelocity, s.t, &s.v, isotropic(sv));
        (pos, vel)
    }

    /// Fuses a motion-capture frame (position, then attitude) at its measurement time.
    pub fn fuse_mocap(&mut self, s: &PoseSample) -> Verdict {
        let Some(m) = self.params.mocap else {
            return Verdict::Rejected(f64::NAN);
        };
        let (sp, sa) = (self.floor(m.position_sigma), self.floor(m.attitude_sigma));
        self.pose(Source::Mocap, s, sp, sa)
    }

    /// Fuses an external pose observation (a peer's odometry) with its own noise: position
    /// 1-sigma `position_sigma` m, attitude `attitude_sigma` rad, per axis.
    pub fn fuse_external_pose(
        &mut self,
        s: &PoseSample,
        position_sigma: f64,
        attitude_sigma: f64,
    ) -> Verdict {
        let (sp, sa) = (self.floor(position_sigma), self.floor(attitude_sigma));
        self.pose(Source::ExternalPose, s, sp, sa)
    }

    /// Fuses an external velocity observation (world, m/s) of time `t` with 1-sigma `sigma`.
    pub fn fuse_external_velocity(&mut self, t: f64, v: &Vector3<f64>, sigma: f64) -> Verdict {
        let s = self.floor(sigma);
        self.velocity(Source::ExternalVelocity, t, v, isotropic(s))
    }

    /// Position and attitude as one 6-dof measurement (one gate, one verdict).
    fn pose(&mut self, source: Source, s: &PoseSample, sp: f64, sa: f64) -> Verdict {
        if self.due_reset(source, s.t) {
            self.filter.x.o = s.o;
            self.filter.reset_block(eskf::THETA, sa * sa);
            self.reset_position(source, &s.p, isotropic(sp));
            return Verdict::Fused(0.0);
        }
        let verdict = self.at_time(s.t, Obs::Pose(s.p, s.o, sp, sa));
        self.tally(source, s.t, verdict)
    }

    /// Fuses a barometer reading.
    pub fn fuse_baro(&mut self, s: &BaroSample) -> Verdict {
        let Some(sigma) = self.params.baro_sigma else {
            return Verdict::Rejected(f64::NAN);
        };
        let sigma = self.floor(sigma);
        let verdict = self.at_time(s.t, Obs::Altitude(s.altitude, sigma));
        self.tally(Source::Baro, s.t, verdict)
    }

    /// Fuses a magnetometer reading (the field in the body frame).
    pub fn fuse_mag(&mut self, s: &MagSample) -> Verdict {
        let Some((sigma, field_world)) = self.params.mag else {
            return Verdict::Rejected(f64::NAN);
        };
        let sigma = self.floor(sigma);
        let verdict = self.at_time(s.t, Obs::Field(s.field_body, sigma, field_world));
        self.tally(Source::Mag, s.t, verdict)
    }
}

#[cfg(test)]
mod tests;
