//! Seeded sensor models sampled from the plant's truth: an IMU (gyro body rates and accelerometer
//! specific force, body frame FLU, with white noise, a turn-on bias and a bias random walk), GNSS
//! position and velocity (late by its delay), motion capture (pose, late by its latency), a
//! barometer and a magnetometer. Each samples on the plant step that starts its period; the
//! noise comes from one ChaCha8 stream per sensor, seeded from `[sensors].seed`, so a run is the
//! same run every time and adding a sensor changes no other sensor's noise.
//! Docs: docs/src/estimator.md.

mod presets;

pub use presets::{
    BaroParams, GnssParams, ImuParams, MagParams, MocapParams, SensorParams, FIELD_WORLD_DEFAULT,
};

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;

/// What the sensors sense: the plant's state at one instant, with its acceleration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// s
    pub t: f64,
    /// World, m.
    pub p: Vector3<f64>,
    /// World, m/s.
    pub v: Vector3<f64>,
    /// Body to world.
    pub o: UnitQuaternion<f64>,
    /// Body rates, rad/s (FLU).
    pub omega_body: Vector3<f64>,
    /// Specific force `R^T (a + g k)`, body (FLU), m/s^2: what an accelerometer reads.
    pub specific_force_body: Vector3<f64>,
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Sample time, s.
    pub t: f64,
    /// Body rates, rad/s (FLU).
    pub gyro_body: Vector3<f64>,
    /// Specific force, m/s^2 (FLU).
    pub accel_body: Vector3<f64>,
}

/// One GNSS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssSample {
    /// When it was measured, s (it arrives `delay_s` later).
    pub t: f64,
    /// World, m.
    pub p: Vector3<f64>,
    /// World, m/s.
    pub v: Vector3<f64>,
}

/// One motion-capture frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// When it was measured, s.
    pub t: f64,
    /// World, m.
    pub p: Vector3<f64>,
    /// Body to world.
    pub o: UnitQuaternion<f64>,
}

/// One barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// s
    pub t: f64,
    /// World `z`, m.
    pub altitude: f64,
}

/// One magnetometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    /// s
    pub t: f64,
    /// The field in the body frame (FLU), gauss.
    pub field_body: Vector3<f64>,
}

/// What arrived on one plant step (each `None` when nothing did).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Readings {
    /// The IMU sample taken on this step.
    pub imu: Option<ImuSample>,
    /// A GNSS fix that arrives on this step (measured `delay_s` before).
    pub gnss: Option<GnssSample>,
    /// A mocap frame that arrives on this step.
    pub mocap: Option<PoseSample>,
    /// A barometer reading.
    pub baro: Option<BaroSample>,
    /// A magnetometer reading.
    pub mag: Option<MagSample>,
}

/// Plant steps per sensor period (at least one: a sensor faster than the plant samples every
/// step).
fn period_steps(rate_hz: f64, dt: f64) -> u64 {
    ((1.0 / (rate_hz * dt)).round() as u64).max(1)
}

impl SensorParams {
    /// The IMU's period on a plant of step `dt`, s (whole plant steps, as [`Sensors`] samples).
    pub fn imu_period(&self, dt: f64) -> f64 {
        period_steps(self.imu.rate_hz, dt) as f64 * dt
    }
}

/// Plant steps of a delay.
fn delay_steps(delay_s: f64, dt: f64) -> u64 {
    (delay_s / dt).round() as u64
}

/// A seeded normal stream.
#[derive(Debug, Clone)]
struct Noise(ChaCha8Rng);

impl Noise {
    /// The stream of sensor `index` under `seed` (one stream per sensor).
    fn new(seed: u64, index: u64) -> Noise {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index);
        Noise(rng)
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.0)
    }

    /// `sigma` times a standard normal 3-vector.
    fn vector(&mut self, sigma: f64) -> Vector3<f64> {
        let n = Vector3::new(self.normal(), self.normal(), self.normal());
        n * sigma
    }
}

/// The IMU: its biases walk at its rate.
#[derive(Debug, Clone)]
struct Imu {
    params: ImuParams,
    period: u64,
    noise: Noise,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
}

impl Imu {
    fn new(params: ImuParams, seed: u64, dt: f64) -> Imu {
        let mut noise = Noise::new(seed, 0);
        let gyro_bias = noise.vector(params.gyro_bias_sigma);
        let accel_bias = noise.vector(params.accel_bias_sigma);
        Imu {
            params,
            period: period_steps(params.rate_hz, dt),
            noise,
            gyro_bias,
            accel_bias,
        }
    }

    fn sample(&mut self, x: &Truth, dt: f64) -> ImuSample {
        let p = &self.params;
        let dt_imu = self.period as f64 * dt;
        let root_rate = (1.0 / dt_imu).sqrt();
        let gyro_body =
            x.omega_body + self.gyro_bias + self.noise.vector(p.gyro_noise_density * root_rate);
        let accel_body = x.specific_force_body
            + self.accel_bias
            + self.noise.vector(p.accel_noise_density * root_rate);
        let root_dt = dt_imu.sqrt();
        self.gyro_bias += self.noise.vector(p.gyro_bias_random_walk * root_dt);
        self.accel_bias += self.noise.vector(p.accel_bias_random_walk * root_dt);
        ImuSample {
            t: x.t,
            gyro_body,
            accel_body,
        }
    }
}

/// A sensor that samples every `period` steps and delivers `delay` steps later.
#[derive(Debug, Clone)]
struct Delayed<S> {
    period: u64,
    delay: u64,
    noise: Noise,
    /// (arrival step, sample), oldest first.
    queue: VecDeque<(u64, S)>,
}

impl<S: Copy> Delayed<S> {
    fn new(rate_hz: f64, delay_s: f64, dt: f64, seed: u64, index: u64) -> Self {
        Delayed {
            period: period_steps(rate_hz, dt),
            delay: delay_steps(delay_s, dt),
            noise: Noise::new(seed, index),
            queue: VecDeque::new(),
        }
    }

    /// Measures on the steps that start a period and hands out what arrives on step `k`.
    fn step(&mut self, k: u64, measure: impl FnOnce(&mut Noise) -> S) -> Option<S> {
        if k.is_multiple_of(self.period) {
            let s = measure(&mut self.noise);
            self.queue.push_back((k + self.delay, s));
        }
        match self.queue.front() {
            Some((due, _)) if *due <= k => self.queue.pop_front().map(|(_, s)| s),
            _ => None,
        }
    }
}

/// Every sensor of one plant, sampled once per plant step.
#[derive(Debug, Clone)]
pub struct Sensors {
    params: SensorParams,
    dt: f64,
    imu: Imu,
    gnss: Option<Delayed<GnssSample>>,
    mocap: Option<Delayed<PoseSample>>,
    baro: Option<Delayed<BaroSample>>,
    mag: Option<Delayed<MagSample>>,
}

impl Sensors {
    /// The sensors of `params` on a plant of step `dt`, s.
    pub fn new(params: &SensorParams, dt: f64) -> Sensors {
        let seed = params.seed;
        Sensors {
            params: *params,
            dt,
            imu: Imu::new(params.imu, seed, dt),
            gnss: params
                .gnss
                .map(|g| Delayed::new(g.rate_hz, g.delay_s, dt, seed, 1)),
            mocap: params
                .mocap
                .map(|m| Delayed::new(m.rate_hz, m.delay_s, dt, seed, 2)),
            baro: params
                .baro
                .map(|b| Delayed::new(b.rate_hz, 0.0, dt, seed, 3)),
            mag: params
                .mag
                .map(|m| Delayed::new(m.rate_hz, 0.0, dt, seed, 4)),
        }
    }

    /// The parameters they were made with.
    pub fn params(&self) -> &SensorParams {
        &self.params
    }

    /// The IMU's period, s (whole plant steps).
    pub fn imu_period(&self) -> f64 {
        self.imu.period as f64 * self.dt
    }

    /// The IMU's biases now: (gyro rad/s, accelerometer m/s^2), body (the truth an estimator's
    /// biases are judged against).
    pub fn imu_biases(&self) -> (Vector3<f64>, Vector3<f64>) {
        (self.imu.gyro_bias, self.imu.accel_bias)
    }

    /// What the sensors read on plant step `k` (state `x`).
    pub fn step(&mut self, k: u64, x: &Truth) -> Readings {
        let imu = k
            .is_multiple_of(self.imu.period)
            .then(|| self.imu.sample(x, self.dt));
        let p = &self.params;
        let gnss = match (&mut self.gnss, p.gnss) {
            (Some(s), Some(g)) => s.step(k, |n| GnssSample {
                t: x.t,
                p: x.p + horizontal_vertical(n, g.horizontal_sigma, g.vertical_sigma),
                v: x.v + n.vector(g.velocity_sigma),
            }),
            _ => None,
        };
        let mocap = match (&mut self.mocap, p.mocap) {
            (Some(s), Some(m)) => s.step(k, |n| PoseSample {
                t: x.t,
                p: x.p + n.vector(m.position_sigma),
                o: x.o * UnitQuaternion::from_scaled_axis(n.vector(m.attitude_sigma)),
            }),
            _ => None,
        };
        let baro = match (&mut self.baro, p.baro) {
            (Some(s), Some(b)) => s.step(k, |n| BaroSample {
                t: x.t,
                altitude: x.p.z + b.sigma * n.normal(),
            }),
            _ => None,
        };
        let mag = match (&mut self.mag, p.mag) {
            (Some(s), Some(m)) => s.step(k, |n| MagSample {
                t: x.t,
                field_body: x.o.inverse_transform_vector(&m.field_world) + n.vector(m.sigma),
            }),
            _ => None,
        };
        Readings {
            imu,
            gnss,
            mocap,
            baro,
            mag,
        }
    }
}

/// A position error with its own horizontal and vertical sigmas.
fn horizontal_vertical(n: &mut Noise, horizontal: f64, vertical: f64) -> Vector3<f64> {
    Vector3::new(
        horizontal * n.normal(),
        horizontal * n.normal(),
        vertical * n.normal(),
    )
}

#[cfg(test)]
mod tests;
