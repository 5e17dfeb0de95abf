//! The estimator's own tests on analytic flights (docs/src/estimator.md, "Tests"): the sensors of
//! `igc::sensors` sample a known trajectory, the filter of `igc::estimator` estimates it, and
//! its errors against the truth are measured (and printed: `cargo test --release -p igc-core
//! --test estimator -- --nocapture`).

use igc::estimator::{Estimator, EstimatorParams, InitialSigma, NominalState, Source};
use igc::sensors::{
    BaroParams, GnssParams, GnssSample, ImuParams, MagParams, SensorParams, Sensors, Truth,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

const G: f64 = 9.81;
const DT: f64 = 1e-3;

/// A flight known in closed form: at rest until `t_start`, then a circle of radius `radius` m
/// at `omega` rad/s about (0, 0, 5) entered smoothly (the angular rate ramps up over 5 s), yaw
/// held at `yaw` rad, the thrust axis along the specific force.
#[derive(Clone, Copy)]
struct Flight {
    t_start: f64,
    radius: f64,
    omega: f64,
    yaw: f64,
}

impl Flight {
    const HOVER: Flight = Flight {
        t_start: f64::INFINITY,
        radius: 5.0,
        omega: 0.4,
        yaw: 0.3,
    };

    fn circling_from(t_start: f64) -> Flight {
        Flight {
            t_start,
            ..Flight::HOVER
        }
    }

    /// The angle along the circle and its first two derivatives (a quintic-free ramp: the rate
    /// grows as `omega (1 - cos(pi tau / 5)) / 2` over the first 5 s).
    fn phase(&self, t: f64) -> (f64, f64, f64) {
        let tau = (t - self.t_start).max(0.0);
        let ramp = 5.0;
        let w = self.omega;
        if tau < ramp {
            let k = std::f64::consts::PI / ramp;
            let rate = w * (1.0 - (k * tau).cos()) / 2.0;
            let angle = w * (tau - (k * tau).sin() / k) / 2.0;
            (angle, rate, w * k * (k * tau).sin() / 2.0)
        } else {
            (w * (tau - ramp / 2.0), w, 0.0)
        }
    }

    fn pva(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (th, th_dot, th_ddot) = self.phase(t);
        let r = self.radius;
        let (s, c) = th.sin_cos();
        // Starts at (r, 0) at rest: the circle's centre is the origin of x, y.
        let p = Vector3::new(r * c, r * s, 5.0);
        let v = Vector3::new(-r * s * th_dot, r * c * th_dot, 0.0);
        let a = Vector3::new(
            -r * c * th_dot * th_dot - r * s * th_ddot,
            -r * s * th_dot * th_dot + r * c * th_ddot,
            0.0,
        );
        (p, v, a)
    }

    fn attitude(&self, t: f64) -> UnitQuaternion<f64> {
        let (_, _, a) = self.pva(t);
        let z_b = (a + Vector3::new(0.0, 0.0, G)).normalize();
        let heading = Vector3::new(self.yaw.cos(), self.yaw.sin(), 0.0);
        let y_b = z_b.cross(&heading).normalize();
        let x_b = y_b.cross(&z_b);
        let m = Matrix3::from_columns(&[x_b, y_b, z_b]);
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m))
    }

    fn truth(&self, t: f64) -> Truth {
        let (p, v, a) = self.pva(t);
        let o = self.attitude(t);
        let h = 1e-5;
        let omega_body =
            (self.attitude(t - h).inverse() * self.attitude(t + h)).scaled_axis() / (2.0 * h);
        Truth {
            t,
            p,
            v,
            o,
            omega_body,
            specific_force_body: o.inverse_transform_vector(&(a + Vector3::new(0.0, 0.0, G))),
        }
    }
}

/// Errors of one run against the truth.
#[derive(Debug, Default)]
struct Errors {
    /// (t, |position error| m, attitude error rad, yaw error rad)
    rows: Vec<(f64, f64, f64, f64)>,
}

impl Errors {
    fn over(&self, t0: f64, t1: f64) -> impl Iterator<Item = &(f64, f64, f64, f64)> {
        self.rows.iter().filter(move |r| r.0 >= t0 && r.0 < t1)
    }
    fn position_rms(&self, t0: f64, t1: f64) -> f64 {
        rms(self.over(t0, t1).map(|r| r.1))
    }
    fn position_max(&self, t0: f64, t1: f64) -> f64 {
        self.over(t0, t1).map(|r| r.1).fold(0.0, f64::max)
    }
    fn attitude_rms_deg(&self, t0: f64, t1: f64) -> f64 {
        rms(self.over(t0, t1).map(|r| r.2)).to_degrees()
    }
    fn yaw_max_deg(&self, t0: f64, t1: f64) -> f64 {
        self.over(t0, t1)
            .map(|r| r.3.abs())
            .fold(0.0, f64::max)
            .to_degrees()
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    (sum / n.max(1) as f64).sqrt()
}

/// What a run changes: the sensors, the filter, the initial yaw error, and what happens to the
/// GNSS fixes on their way.
struct Run {
    flight: Flight,
    sensors: SensorParams,
    duration: f64,
    yaw_error: f64,
    delay_compensation: bool,
    /// A fix measured at `t` is dropped (`None`) or changed.
    gnss_path: fn(GnssSample) -> Option<GnssSample>,
}

fn sensors(gnss: GnssParams, mag: bool) -> SensorParams {
    SensorParams {
        seed: 11,
        imu: ImuParams::ICM_42688_P,
        gnss: Some(gnss),
        mocap: None,
        baro: Some(BaroParams::MS5611),
        mag: mag.then_some(MagParams::IST8310),
    }
}

impl Run {
    fn new(flight: Flight, sensors: SensorParams, duration: f64) -> Run {
        Run {
            flight,
            sensors,
            duration,
            yaw_error: 0.0,
            delay_compensation: true,
            gnss_path: Some,
        }
    }

    fn fly(&self) -> (Errors, Estimator, Sensors) {
        let mut s = Sensors::new(&self.sensors, DT);
        let mut params = EstimatorParams::for_sensors(&self.sensors, G, s.imu_period());
        params.delay_compensation = self.delay_compensation;
        let x0 = self.flight.truth(0.0);
        let initial = NominalState {
            t: 0.0,
            p: x0.p,
            v: x0.v,
            o: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_error) * x0.o,
            accel_bias: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
        };
        let sigma = InitialSigma {
            position: 1.0,
            velocity: 0.5,
            tilt: 0.05,
            yaw: self.yaw_error.abs().max(0.1) * 1.5,
            accel_bias: 0.1,
            gyro_bias: 0.01,
        };
        let mut e = Estimator::new(params, initial, &sigma);
        let mut errors = Errors::default();
        let steps = (self.duration / DT).round() as u64;
        for k in 0..steps {
            let t = k as f64 * DT;
            let truth = self.flight.truth(t);
            let r = s.step(k, &truth);
            if let Some(g) = r.gnss.and_then(self.gnss_path) {
                e.fuse_gnss(&g);
            }
            if let Some(b) = r.baro {
                e.fuse_baro(&b);
            }
            if let Some(m) = r.mag {
                e.fuse_mag(&m);
            }
            let x = e.nominal();
            let att = (x.o.inverse() * truth.o).angle();
            let yaw = yaw_of(&x.o) - yaw_of(&truth.o);
            let yaw = (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            errors.rows.push((t, (x.p - truth.p).norm(), att, yaw));
            if let Some(imu) = r.imu {
                e.predict(&imu);
            }
        }
        (errors, e, s)
    }
}

fn yaw_of(o: &UnitQuaternion<f64>) -> f64 {
    let x = o.transform_vector(&Vector3::x());
    x.y.atan2(x.x)
}

/// At rest for 60 s with a standard GNSS, a barometer and a magnetometer: the filter converges
/// and holds the gyro biases (all three axes: tilt through gravity, yaw through the field) and
/// the vertical accelerometer bias. (A level vehicle cannot tell a horizontal accelerometer bias
/// from a tilt: those two are not asserted.)
#[test]
fn a_stationary_vehicle_converges_and_holds_its_biases() {
    let (errors, e, s) = Run::new(Flight::HOVER, sensors(GnssParams::NEO_M9N, true), 60.0).fly();
    let (gyro_bias, accel_bias) = s.imu_biases();
    let x = e.nominal();
    let gyro_error = (x.gyro_bias - gyro_bias).abs();
    let accel_z_error = (x.accel_bias.z - accel_bias.z).abs();
    println!(
        "stationary 60 s: gyro bias truth {:?} deg/s, error {:?} deg/s; accel z bias truth {:.4}, \
         error {:.4} m/s^2; attitude RMS 30-60 s {:.3} deg; position RMS {:.3} m",
        gyro_bias.map(f64::to_degrees).as_slice(),
        gyro_error.map(f64::to_degrees).as_slice(),
        accel_bias.z,
        accel_z_error,
        errors.attitude_rms_deg(30.0, 60.0),
        errors.position_rms(30.0, 60.0),
    );
    assert!(gyro_bias.norm().to_degrees() > 0.05, "a bias worth finding");
    assert!(gyro_error.max().to_degrees() < 0.02, "{gyro_error:?}");
    assert!(accel_z_error < 0.02, "{accel_z_error}");
    assert!(errors.attitude_rms_deg(30.0, 60.0) < 0.5);
    assert!(e.health().healthy());
}

/// Circling on RTK, the fixes stop for 10 s (20-30 s): the position drifts on the IMU and the
/// barometer within 1 m (documented bound), and within 2 s of the fixes' return it is back
/// within 5 cm.
#[test]
fn gnss_lost_for_ten_seconds_drifts_within_its_bound_and_recovers() {
    let mut run = Run::new(
        Flight::circling_from(2.0),
        sensors(GnssParams::ZED_F9P_RTK, true),
        40.0,
    );
    run.gnss_path = |g| (g.t < 20.0 || g.t >= 30.0).then_some(g);
    let (errors, e, _) = run.fly();
    let before = errors.position_max(15.0, 20.0);
    let drift = errors.position_max(20.0, 30.2);
    let after = errors.position_max(32.0, 40.0);
    println!(
        "GNSS lost 20-30 s (RTK): max error before {before:.4} m, while lost {drift:.3} m, \
         2-10 s after {after:.4} m"
    );
    assert!(drift > before, "it does drift without fixes");
    assert!(drift < 1.0, "{drift}");
    assert!(after < 0.05, "{after}");
    assert!(e.health().healthy());
}

/// A fix 50 m off for 2 s (a multipath jump) is rejected, every one of them counted, and the
/// estimate does not follow it.
#[test]
fn a_fifty_metre_gnss_jump_is_rejected_and_counted() {
    let mut run = Run::new(
        Flight::circling_from(2.0),
        sensors(GnssParams::NEO_M9N, true),
        30.0,
    );
    run.gnss_path = |mut g| {
        if (20.0..22.0).contains(&g.t) {
            g.p.x += 50.0;
        }
        Some(g)
    };
    let (errors, e, _) = run.fly();
    let c = e.count(Source::GnssPosition);
    let worst = errors.position_max(20.0, 30.0);
    println!("50 m jump for 2 s: {c:?}, max position error {worst:.3} m");
    assert_eq!(c.rejected, 20, "10 Hz for 2 s: {c:?}");
    assert_eq!(c.resets, 0);
    assert!(worst < 3.0, "{worst}");
    assert!(c.rejecting_since.is_none(), "fused again after the jump");
    // The ground station's view (ESTIMATOR_STATUS): the last fix's test ratio passes again,
    // and a source never measured has none.
    let status = igc::node::estimator_status(&e, igc::msg::Header::default());
    let ratio = c.test_ratio.expect("measured");
    assert!(ratio < 1.0, "{c:?}");
    assert_eq!(status.test_ratio[0], ratio);
    assert!(
        status.test_ratio[2].is_nan(),
        "no motion capture: {status:?}"
    );
    assert_eq!((status.rejecting, status.diverged), (0, 0));
}

/// GNSS 200 ms late (jMAVSim's) on RTK, circling at 2 m/s: fused at its measurement time the
/// position error stays at RTK's level; fused as if it were new (the ablation) it lags by about
/// speed times delay. Both measured and printed.
#[test]
fn a_late_gnss_is_fused_at_its_time_and_the_ablation_is_worse() {
    let late = GnssParams {
        delay_s: 0.2,
        ..GnssParams::ZED_F9P_RTK
    };
    let mut run = Run::new(Flight::circling_from(2.0), sensors(late, true), 30.0);
    let (with_delay, ..) = run.fly();
    run.delay_compensation = false;
    let (without, ..) = run.fly();
    let (rms_with, rms_without) = (
        with_delay.position_rms(10.0, 30.0),
        without.position_rms(10.0, 30.0),
    );
    println!(
        "GNSS 200 ms late, RTK, 2 m/s: position RMS 10-30 s fused at its time {rms_with:.4} m, \
         fused as new {rms_without:.4} m; attitude RMS {:.3} vs {:.3} deg",
        with_delay.attitude_rms_deg(10.0, 30.0),
        without.attitude_rms_deg(10.0, 30.0)
    );
    assert!(rms_with < 0.05, "{rms_with}");
    assert!(rms_without > 4.0 * rms_with, "{rms_without} vs {rms_with}");
}

/// Without a magnetometer, started 20 degrees off in yaw: at rest the heading cannot be known
/// (and is not asserted); once circling, the GNSS velocity against the accelerometer brings it
/// within 2 degrees.
#[test]
fn without_a_magnetometer_gnss_velocity_gives_the_heading_once_moving() {
    let mut run = Run::new(
        Flight::circling_from(5.0),
        sensors(GnssParams::NEO_M9N, false),
        60.0,
    );
    run.yaw_error = 20f64.to_radians();
    let (errors, e, _) = run.fly();
    let at_rest = errors.yaw_max_deg(4.0, 5.0);
    let settled = errors.yaw_max_deg(40.0, 60.0);
    println!(
        "no magnetometer, 20 deg off: yaw error at rest {at_rest:.2} deg, 40-60 s {settled:.3} deg"
    );
    assert!(at_rest > 10.0, "not observable at rest: {at_rest}");
    assert!(settled < 2.0, "{settled}");
    assert!(e.health().healthy());
}

// ---------------------------------------------------------------------------------------------
// `igc sim` flown from sensors: the shipped scenarios paper-simulink-quad-x-{mocap,rtk,gnss}
// ---------------------------------------------------------------------------------------------

#[allow(dead_code)]
mod common;

use igc::log::LogRow;
use igc::scenario::Scenario;
use igc::sim::Simulation;

/// A flight's figures against the truth: the true distance to the curve (the log's `dist` is
/// what guidance computed, from the estimate) and the estimate's errors.
struct Flown {
    rows: Vec<LogRow>,
    sc: Scenario,
}

impl Flown {
    fn of(sc: Scenario) -> Flown {
        let mut sim = Simulation::from_scenario(&sc);
        let mut rows = Vec::new();
        sim.run(|r| rows.push(*r));
        Flown { rows, sc }
    }

    fn shipped(name: &str) -> Flown {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../scenarios/{name}.toml"));
        Flown::of(Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}")))
    }

    fn window(&self, t0: f64, t1: f64) -> impl Iterator<Item = &LogRow> {
        self.rows.iter().filter(move |r| r.t >= t0 && r.t < t1)
    }

    /// The true max `|D|` over `[t0, t1)`, m.
    fn true_max_dist(&self, t0: f64, t1: f64) -> f64 {
        let curve = self.sc.curve.built();
        self.window(t0, t1)
            .map(|r| {
                let p = Vector3::from(r.p);
                (curve.closest_global(&p, r.t).r - p).norm()
            })
            .fold(0.0, f64::max)
    }

    /// The estimate's position RMS (m) and attitude RMS (deg) over `[t0, t1)`.
    fn estimate_rms(&self, t0: f64, t1: f64) -> (f64, f64) {
        let q = |q: [f64; 4]| {
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
        };
        let position = rms(self
            .window(t0, t1)
            .map(|r| (Vector3::from(r.est_p) - Vector3::from(r.p)).norm()));
        let attitude = rms(self
            .window(t0, t1)
            .map(|r| (q(r.est_q).inverse() * q(r.q)).angle()));
        (position, attitude.to_degrees())
    }

    fn report(&self, name: &str) -> f64 {
        let d = self.true_max_dist(40.0, 50.0);
        let (p, a) = self.estimate_rms(5.0, self.sc.duration);
        let codes: u16 = self.rows.iter().fold(0, |c, r| c | r.failsafe);

        println!(
            "{name}: true max |D| 40-50 s {d:.4} m; estimate vs truth 5 s-end: position RMS \
             {p:.4} m, attitude RMS {a:.3} deg; failsafe codes {codes:#x}"
        );
        assert_eq!(
            codes, 0,
            "{name}: no failsafe, the estimator healthy throughout"
        );
        d
    }
}

/// With motion capture, and with RTK, the vehicle flies the paper's curve from its sensors within
/// 5 cm over 40-50 s (the truth's distance, not the estimate's).
#[test]
fn mocap_and_rtk_fly_the_curve_within_five_centimetres() {
    for name in ["paper-simulink-quad-x-mocap", "paper-simulink-quad-x-rtk"] {
        let d = Flown::shipped(name).report(name);
        assert!(d <= 0.05, "{name}: {d}");
    }
}

/// With a standard GNSS (2.0 m CEP), the flight stays on the curve within three times the
/// receiver's stated error once captured (20 s to the end).
#[test]
fn standard_gnss_flies_the_curve_within_three_times_its_error() {
    let name = "paper-simulink-quad-x-gnss";
    let f = Flown::shipped(name);
    f.report(name);
    let stated = 2.0;
    let d = f.true_max_dist(20.0, f.sc.duration);
    println!(
        "{name}: true max |D| 20 s-end {d:.3} m (bound {} m)",
        3.0 * stated
    );
    assert!(d <= 3.0 * stated, "{d}");
}

/// Noise-free sensors (ideal IMU and mocap, no delay) fly today's flight within 1 mm once it is
/// on the curve: over 20-50 s (captured, before the disturbance) the true distance to the curve
/// is today's within 1 mm (every tenth row). Along the curve the two flights drift apart by
/// centimetres (progress along the curve is an integral no law corrects: a flight a hair faster
/// stays ahead), so the disturbance at 50 s meets them at different points of the curve: both
/// figures are printed, not asserted.
#[test]
fn noise_free_sensors_fly_todays_flight_within_a_millimetre() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let path = root.join("paper-simulink-quad-x.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let ideal =
        format!("{text}\n[sensors.imu]\npreset = \"ideal\"\n[sensors.mocap]\npreset = \"ideal\"\n");
    let today = Flown::of(Scenario::from_file(&path).unwrap());
    let sensed = Flown::of(Scenario::from_str_at(&ideal, &path).unwrap());
    sensed.report("ideal sensors");
    assert_eq!(today.rows.len(), sensed.rows.len());
    let curve = today.sc.curve.built();
    let true_dist = |r: &LogRow| {
        let p = Vector3::from(r.p);
        (curve.closest_global(&p, r.t).r - p).norm()
    };
    let pairs = || today.rows.iter().zip(&sensed.rows).step_by(10);
    let captured_pairs = || pairs().filter(|(a, _)| (20.0..50.0).contains(&a.t));
    let dist_gap = captured_pairs()
        .map(|(a, b)| (true_dist(a) - true_dist(b)).abs())
        .fold(0.0, f64::max);
    let along = pairs()
        .map(|(a, b)| (Vector3::from(a.p) - Vector3::from(b.p)).norm())
        .fold(0.0, f64::max);
    let whole_gap = pairs()
        .map(|(a, b)| (true_dist(a) - true_dist(b)).abs())
        .fold(0.0, f64::max);
    println!(
        "ideal sensors vs today's flight: max |D| difference 20-50 s {dist_gap:.2e} m (whole run \
         {whole_gap:.2e} m), max position difference (along the curve) {along:.3} m"
    );
    assert!(dist_gap <= 1e-3, "{dist_gap}");
}
