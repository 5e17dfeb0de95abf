use super::*;
use crate::sensors::{GnssParams, ImuParams, MagParams, SensorParams};

fn params(gnss: GnssParams) -> EstimatorParams {
    let sensors = SensorParams {
        seed: 0,
        imu: ImuParams::ICM_42688_P,
        gnss: Some(gnss),
        mocap: None,
        baro: None,
        mag: Some(MagParams::IST8310),
    };
    EstimatorParams::for_sensors(&sensors, 9.81, 1e-3)
}

fn at_rest() -> Nominal {
    Nominal {
        t: 0.0,
        p: Vector3::zeros(),
        v: Vector3::zeros(),
        o: UnitQuaternion::identity(),
        accel_bias: Vector3::zeros(),
        gyro_bias: Vector3::zeros(),
    }
}

const SIGMA: InitialSigma = InitialSigma {
    position: 1.0,
    velocity: 0.5,
    tilt: 0.05,
    yaw: 0.3,
    accel_bias: 0.1,
    gyro_bias: 0.01,
};

fn rest_imu(t: f64) -> ImuSample {
    ImuSample {
        t,
        gyro_body: Vector3::zeros(),
        accel_body: Vector3::new(0.0, 0.0, 9.81),
    }
}

/// A level vehicle at rest with exact sensors: prediction keeps it there, and the covariance
/// grows by the process noise only.
#[test]
fn prediction_at_rest_stays_at_rest() {
    let mut e = Estimator::new(params(GnssParams::IDEAL), at_rest(), &SIGMA);
    let before = e.sigmas()[0];
    for k in 0..1000 {
        e.predict(&rest_imu(k as f64 * 1e-3));
    }
    let x = e.nominal();
    assert!(x.p.norm() < 1e-12 && x.v.norm() < 1e-12, "{x:?}");
    assert!((x.t - 1.0).abs() < 1e-9);
    assert!(
        e.sigmas()[0].x > before.x,
        "uncertainty grows without measurements"
    );
}

/// A measurement beyond the gate is rejected and counted; one within is fused and moves the
/// estimate towards it.
#[test]
fn the_gate_rejects_a_jump_and_fuses_a_fix() {
    let mut e = Estimator::new(params(GnssParams::NEO_M9N), at_rest(), &SIGMA);
    let jump = GnssSample {
        t: 0.0,
        p: Vector3::new(50.0, 0.0, 0.0),
        v: Vector3::zeros(),
    };
    let (pos, vel) = e.fuse_gnss(&jump);
    assert!(!pos.fused() && vel.fused(), "{pos:?} {vel:?}");
    assert_eq!(e.count(Source::GnssPosition).rejected, 1);
    let fix = GnssSample {
        p: Vector3::new(1.0, 0.0, 0.0),
        ..jump
    };
    assert!(e.fuse_gnss(&fix).0.fused());
    assert!(e.nominal().p.x > 0.1 && e.nominal().p.x < 1.0);
    assert_eq!(e.count(Source::GnssPosition).fused, 1);
    assert!(e.health().healthy());
}

/// A fix measured in the past is fused against the state of its time: a vehicle moving at
/// 1 m/s along x, told it was at x = 0 at t = 0.1 s (where it was) when the filter is at 0.2 s,
/// ends near x = 0.2, not pulled back to 0.
#[test]
fn a_late_fix_is_fused_at_its_time() {
    let run = |delay_compensation: bool| {
        let mut p = params(GnssParams::ZED_F9P_RTK);
        p.delay_compensation = delay_compensation;
        let mut start = at_rest();
        start.p.x = -0.1;
        start.v.x = 1.0;
        let mut e = Estimator::new(p, start, &SIGMA);
        for k in 0..200 {
            e.predict(&rest_imu(k as f64 * 1e-3));
        }
        let fix = GnssSample {
            t: 0.1,
            p: Vector3::zeros(),
            v: Vector3::new(1.0, 0.0, 0.0),
        };
        e.fuse_gnss(&fix);
        e.nominal().p.x
    };
    let compensated = run(true);
    let naive = run(false);
    assert!((compensated - 0.1).abs() < 1e-3, "{compensated}");
    assert!(naive < 0.01, "{naive}");
}

/// A source rejected for longer than `unhealthy_after_s` makes the estimate unhealthy; a
/// position rejected for `reset_after_s` resets to it.
#[test]
fn a_source_rejected_too_long_is_unhealthy_then_reset() {
    let mut e = Estimator::new(params(GnssParams::NEO_M9N), at_rest(), &SIGMA);
    for k in 0..6000u64 {
        let t = k as f64 * 1e-3;
        e.predict(&rest_imu(t));
        if k % 100 == 0 {
            let t = e.nominal().t;
            e.fuse_gnss(&GnssSample {
                t,
                p: Vector3::new(80.0, 0.0, 0.0),
                v: Vector3::zeros(),
            });
        }
        if k == 2000 {
            assert!(e.health().rejecting && !e.health().healthy());
        }
    }
    let c = e.count(Source::GnssPosition);
    assert_eq!(c.resets, 1, "{c:?}");
    assert!((e.nominal().p.x - 80.0).abs() < 1.0);
    assert!(e.health().healthy());
}

/// Sinking at 0.5 m/s onto a known ground that stops the vehicle without the impact in its
/// accelerometer (as a simulator's clamped ground does): the estimate stops there instead of
/// sinking through it, and the fixes that say so are fused, not rejected. Without the ground
/// known, it sinks and the fixes are rejected.
#[test]
fn a_vehicle_stopped_by_the_ground_rests_on_it_in_the_estimate() {
    let fly = |ground: Option<f64>| {
        let p = EstimatorParams {
            ground,
            ..params(GnssParams::ZED_F9P_RTK)
        };
        let sinking = Nominal {
            p: Vector3::new(0.0, 0.0, 0.05),
            v: Vector3::new(0.0, 0.0, -0.5),
            ..at_rest()
        };
        let confident = InitialSigma {
            position: 0.01,
            velocity: 0.01,
            ..SIGMA
        };
        let mut e = Estimator::new(p, sinking, &confident);
        // Confident in its sinking, which the fixes agree with until the ground stops it at
        // 0.1 s.
        let mut rejected = 0;
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let z = if t < 0.1 { 0.05 - 0.5 * t } else { 0.0 };
            if k % 100 == 0 {
                let v = if t < 0.1 { -0.5 } else { 0.0 };
                let fix = GnssSample {
                    t,
                    p: Vector3::new(0.0, 0.0, z),
                    v: Vector3::new(0.0, 0.0, v),
                };
                let (pos, _) = e.fuse_gnss(&fix);
                rejected += usize::from(!pos.fused());
            }
            e.predict(&rest_imu(t));
        }
        (e.nominal().p.z, e.nominal().v.z, rejected, e.ground_holds())
    };
    let (z, vz, rejected, holds) = fly(Some(0.0));
    assert!(z.abs() < 0.01 && vz.abs() < 0.01, "z {z}, vz {vz}");
    assert_eq!(rejected, 0);
    assert!(holds > 0);
    let (z_free, _, rejected_free, holds_free) = fly(None);
    eprintln!("held: z {z} m, vz {vz} m/s; free: z {z_free} m, {rejected_free} fixes rejected");
    assert!(z_free < -0.1, "without the ground it sinks: {z_free}");
    assert!(rejected_free > 0 && holds_free == 0);
}

/// Held on the ground and not rising, the estimate is what the simulators' ground makes of the
/// vehicle, which no IMU sample shows: stopped (no sliding) and level at its heading. Rising, it
/// keeps its climb and its attitude (a take-off is not held down).
#[test]
fn the_ground_stops_the_estimate_and_stands_it_level_at_its_heading() {
    let heading = 0.7;
    let tilted = UnitQuaternion::from_euler_angles(0.02, -0.03, heading);
    let start = |p: Vector3<f64>, v: Vector3<f64>| {
        let x = Nominal {
            p,
            v,
            o: tilted,
            ..at_rest()
        };
        Estimator::new(params(GnssParams::ZED_F9P_RTK), x, &SIGMA).filter
    };
    let mut landing = start(Vector3::new(1.0, 2.0, -0.01), Vector3::new(0.3, -0.2, -0.4));
    Obs::Ground(0.0).fuse(&mut landing);
    let x = &landing.x;
    assert_eq!((x.p, x.v), (Vector3::new(1.0, 2.0, 0.0), Vector3::zeros()));
    let (roll, pitch, yaw) = x.o.euler_angles();
    assert!(roll.abs() < 1e-12 && pitch.abs() < 1e-12, "{roll} {pitch}");
    assert!((yaw - heading).abs() < 1e-3, "heading {yaw}, was {heading}");
    let mut rising = start(Vector3::new(0.0, 0.0, -0.01), Vector3::new(0.3, 0.0, 0.5));
    Obs::Ground(0.0).fuse(&mut rising);
    assert_eq!(rising.x.v, Vector3::new(0.3, 0.0, 0.5));
    assert_eq!(rising.x.o, tilted);
    assert_eq!(rising.x.p.z, 0.0);
}
