use super::*;

fn hover(t: f64) -> Truth {
    Truth {
        t,
        p: Vector3::new(1.0, 2.0, 3.0),
        v: Vector3::zeros(),
        o: UnitQuaternion::identity(),
        omega_body: Vector3::zeros(),
        specific_force_body: Vector3::new(0.0, 0.0, 9.81),
    }
}

fn with(imu: ImuParams, gnss: Option<GnssParams>) -> SensorParams {
    SensorParams {
        seed: 3,
        imu,
        gnss,
        mocap: None,
        baro: Some(BaroParams::MS5611),
        mag: Some(MagParams::IST8310),
    }
}

/// The gyro's and accelerometer's sample noise is the datasheet's density times
/// `sqrt(rate)` about the turn-on bias (within 5 % over 20000 samples).
#[test]
fn imu_noise_is_its_density_times_the_root_of_its_rate() {
    let imu = ImuParams {
        gyro_bias_random_walk: 0.0,
        accel_bias_random_walk: 0.0,
        ..ImuParams::ICM_42688_P
    };
    let dt = 1e-3;
    let mut s = Sensors::new(&with(imu, None), dt);
    let (bg, ba) = s.imu_biases();
    let n = 20000;
    let (mut gyro_sq, mut accel_sq) = (0.0, 0.0);
    for k in 0..n {
        let r = s.step(k, &hover(k as f64 * dt)).imu.unwrap();
        gyro_sq += (r.gyro_body - bg).norm_squared() / 3.0;
        accel_sq += (r.accel_body - Vector3::new(0.0, 0.0, 9.81) - ba).norm_squared() / 3.0;
    }
    let gyro_sigma = (gyro_sq / n as f64).sqrt();
    let accel_sigma = (accel_sq / n as f64).sqrt();
    let root_rate = 1000f64.sqrt();
    assert!((gyro_sigma / (imu.gyro_noise_density * root_rate) - 1.0).abs() < 0.05);
    assert!((accel_sigma / (imu.accel_noise_density * root_rate) - 1.0).abs() < 0.05);
    assert!(bg.norm() > 0.0 && ba.norm() > 0.0, "turn-on biases drawn");
}

/// A GNSS fix arrives `delay_s` after it was measured, stamped with its measurement time, at
/// its rate; the same seed gives the same readings, another seed others.
#[test]
fn gnss_arrives_late_with_its_measurement_time_and_runs_repeat() {
    let dt = 1e-3;
    let gnss = GnssParams::NEO_M9N;
    let run = |seed: u64| {
        let mut s = Sensors::new(
            &SensorParams {
                seed,
                ..with(ImuParams::IDEAL, Some(gnss))
            },
            dt,
        );
        (0..1000u64)
            .filter_map(|k| s.step(k, &hover(k as f64 * dt)).gnss.map(|g| (k, g)))
            .collect::<Vec<_>>()
    };
    let fixes = run(3);
    assert_eq!(
        fixes.len(),
        9,
        "10 Hz over 1 s, the first 110 ms late: {fixes:?}"
    );
    for (k, g) in &fixes {
        assert_eq!(*k % 100, 10, "arrives 110 steps after a period starts");
        assert!((*k as f64 * dt - g.t - 0.11).abs() < 1e-9);
    }
    assert_eq!(fixes, run(3));
    assert_ne!(fixes, run(4));
}

/// Ideal sensors read the truth: the gyro the body rates, the accelerometer the specific force,
/// the magnetometer the world field turned into the body.
#[test]
fn ideal_sensors_read_the_truth() {
    let p = SensorParams {
        mag: Some(MagParams::IDEAL),
        baro: Some(BaroParams::IDEAL),
        ..with(ImuParams::IDEAL, Some(GnssParams::IDEAL))
    };
    let mut s = Sensors::new(&p, 1e-3);
    let mut x = hover(0.0);
    x.o = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
    x.omega_body = Vector3::new(0.3, 0.2, 0.1);
    let r = s.step(0, &x);
    let imu = r.imu.unwrap();
    assert_eq!(imu.gyro_body, x.omega_body);
    assert_eq!(imu.accel_body, x.specific_force_body);
    assert_eq!(r.gnss.unwrap().p, x.p);
    assert_eq!(r.baro.unwrap().altitude, 3.0);
    let field = r.mag.unwrap().field_body;
    assert!((x.o * field - MagParams::IDEAL.field_world).norm() < 1e-12);
}
