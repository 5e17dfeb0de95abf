//! The paper's two experiments, run in-process, judged by the figures of the core issue.

mod common;

use common::run;
use igc::log::LogRow;
use igc::metrics::Summary;
use igc::scenario::Scenario;
use nalgebra::Matrix3;

#[test]
fn paper_simulink_tracks_within_a_millimetre_and_rejects_the_disturbance() {
    let (sc, rows, s) = run("paper-simulink");
    let windows: Vec<(f64, f64)> = s.windows.iter().map(|w| (w.t_start, w.t_end)).collect();
    assert_eq!(windows, vec![(40.0, 50.0), (90.0, 100.0)]);
    core_tracking_figures(&s);
    // After the disturbance the value itself is within 5 % for z_vI...
    let after = &s.windows[1];
    assert!(after.z_vi_error <= 0.05, "{after:?}");
    assert!((after.z_vi_predicted[1] - 25.0).abs() < 1e-9);
    // ... while z_wI is still approaching along the slow mode of eqs. 48-50: the measured
    // decay over 5 s matches the slowest eigenvalue of the linear closed loop.
    let g = &sc.gains;
    #[rustfmt::skip]
    let a = Matrix3::new(
        -g.k_o, 0.0, 1.0,
        0.0, 0.0, 1.0,
        -g.k_o, -g.k_wi, -g.k_w,
    );
    let slow = a
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max);
    let predicted_ratio = (5.0 * slow).exp();
    assert!(
        (after.z_wi_decay_ratio - predicted_ratio).abs() < 0.03,
        "decay ratio {} against exp(5 * {slow}) = {predicted_ratio}",
        after.z_wi_decay_ratio
    );
    // The disturbance did disturb: |D| grew after 50 s before it was rejected.
    let peak = rows
        .iter()
        .filter(|r| r.t > 50.0 && r.t < 60.0)
        .map(|r| r.dist)
        .fold(0.0, f64::max);
    assert!(peak > 0.1, "peak {peak}");
}

/// The core figures of paper-simulink in every window: `|D|` within a millimetre, the speed
/// within 1 % of `v_r`, and the integral states heading for Theorems 1-2 within 5 % (of the
/// largest equilibrium): `z_vI` for `A_v / (m k_vI)`, `z_wI` for `J^-1 A_omega / k_wI`.
fn core_tracking_figures(s: &Summary) {
    for w in &s.windows {
        let when = (w.t_start, w.t_end);
        assert!(w.max_dist <= 1e-3, "|D| {} m in {when:?}", w.max_dist);
        assert!(
            w.max_speed_error <= 0.01,
            "speed error {} in {when:?}",
            w.max_speed_error
        );
        assert!(w.z_vi_settled_error <= 0.05, "{w:?}");
        assert!(w.z_wi_settled_error <= 0.05, "{w:?}");
    }
}

/// Rotor forces of a row, as many as the vehicle has.
fn rotor_forces(sc: &Scenario, row: &LogRow) -> Vec<f64> {
    let n = sc.vehicle.built().rotors.as_ref().expect("rotors").count();
    row.rotor_forces[..n].to_vec()
}

#[test]
fn paper_simulink_on_a_quad_x_with_realistic_rotors_meets_the_core_figures() {
    let (sc, rows, s) = run("paper-simulink-quad-x");
    let rotors = sc.vehicle.built().rotors.clone().expect("a rotor model");
    assert_eq!(rotors.count(), 4);
    // PX4's quad X, rotor 1 front right (CA_ROTOR0 at +PX, +PY in FRD): it lifts the right
    // side (-x torque in FLU) and the nose (-y torque).
    let (_, tau) = rotors.wrench(&[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(tau.x < 0.0 && tau.y < 0.0, "{tau}");
    // Realistic: all four rotors together lift 2-4 times the weight, with a motor lag.
    let weight = sc.vehicle.mass * sc.vehicle.g;
    let lift = 4.0 * rotors.force_max / weight;
    assert!((2.0..=4.0).contains(&lift), "thrust to weight {lift}");
    assert!(rotors.force_min > 0.0 && rotors.time_constant > 0.0);
    let windows: Vec<(f64, f64)> = s.windows.iter().map(|w| (w.t_start, w.t_end)).collect();
    assert_eq!(windows, vec![(40.0, 50.0), (90.0, 100.0)]);
    core_tracking_figures(&s);
    // These gains settle z_wI within the run (slowest mode 4 s), so after the disturbance the
    // values themselves are Theorems 1-2's within 5 %.
    let after = &s.windows[1];
    assert!(after.z_vi_error <= 0.05, "{after:?}");
    assert!(after.z_wi_error <= 0.05, "{after:?}");
    let predicted = [1.0, 5.0, -1.0]; // A_v / (m k_vI)
    for (p, q) in after.z_vi_predicted.iter().zip(predicted) {
        assert!((p - q).abs() < 1e-9, "{:?}", after.z_vi_predicted);
    }
    // The limits bind (in the approach and when the disturbance comes), the log says so, and
    // no rotor is ever asked for more than it has; in the windows the exact mix fits.
    assert!(
        rows.iter().any(|r| r.saturation != 0),
        "the rotor limits never bound"
    );
    for r in &rows {
        for f in rotor_forces(&sc, r) {
            assert!(
                (rotors.force_min..=rotors.force_max).contains(&f),
                "{f} N at {}",
                r.t
            );
        }
    }
    for w in &s.windows {
        let inside = rows.iter().filter(|r| r.t >= w.t_start && r.t < w.t_end);
        assert!(inside.clone().count() > 900);
        for r in inside {
            assert_eq!(r.saturation, 0, "saturated at {}", r.t);
        }
    }
}

#[test]
fn a_hexacopter_x_flies_the_curve_through_its_six_rotors() {
    let (sc, rows, s) = run("hex-x");
    let rotors = sc.vehicle.built().rotors.clone().expect("a rotor model");
    assert_eq!(rotors.count(), 6);
    assert_eq!(
        igc::log::Layout::from_scenario(&sc).header().last(),
        Some(&"sat")
    );
    assert!(igc::log::Layout::from_scenario(&sc)
        .header()
        .contains(&"f6"));
    // It stays on the curve it starts on, and tracks it in every window.
    let worst = rows.iter().map(|r| r.dist).fold(0.0, f64::max);
    assert!(worst < 0.05, "|D| reached {worst} m");
    for w in &s.windows {
        let when = (w.t_start, w.t_end);
        assert!(w.max_dist <= 1e-3, "|D| {} m in {when:?}", w.max_dist);
        assert!(w.max_speed_error <= 0.01, "{w:?}");
    }
    assert!(s.laps > 2.0, "laps {}", s.laps);
    // Theorem 1 after the push at 30 s.
    let after = s.windows.last().unwrap();
    assert_eq!((after.t_start, after.t_end), (50.0, 60.0));
    assert!(after.z_vi_error <= 0.05, "{after:?}");
    // Every rotor carries its share: away from the limits the six forces of a row produce the
    // logged thrust, and none is idle.
    let late: Vec<&LogRow> = rows.iter().filter(|r| r.t >= 50.0).collect();
    for r in &late {
        let f = rotor_forces(&sc, r);
        assert!(f.iter().all(|&x| x > 1.0 && x < rotors.force_max), "{f:?}");
    }
    let share = sc.vehicle.mass * sc.vehicle.g / 6.0;
    let mean = late
        .iter()
        .map(|r| rotor_forces(&sc, r).iter().sum::<f64>())
        .sum::<f64>()
        / (6.0 * late.len() as f64);
    assert!(
        (mean - share).abs() < 0.3 * share,
        "mean rotor force {mean} N, hover share {share} N"
    );
    // The push at 30 s saturates yaw first: rows that gave up yaw while keeping roll and pitch.
    use igc::rotors::saturation_bits as bits;
    assert!(
        rows.iter().any(|r| r.t > 30.0
            && r.saturation & bits::YAW != 0
            && r.saturation & bits::ROLL_PITCH == 0),
        "no yaw-only saturation after the push"
    );
}

#[test]
fn paper_obstacles_passes_every_obstacle_at_lambda_and_completes_a_lap() {
    let (sc, rows, s) = run("paper-obstacles");
    let lambda = sc.field.lambda;
    // Reaches the curve from about 4 m away.
    assert!(
        rows[0].dist > 3.0 && rows[0].dist < 5.0,
        "start {}",
        rows[0].dist
    );
    assert!(rows.iter().any(|r| r.t < 25.0 && r.dist < 0.01));
    let min = s.min_obs_dist.expect("obstacles");
    assert!(min >= lambda / 2.0, "came within {min} m of a surface");
    // Every obstacle (the centred one included) triggered an episode, each ended within 15 s
    // and the vehicle rejoined the curve after it.
    assert!(s.episodes.len() >= sc.obstacles.len(), "{:?}", s.episodes);
    for e in &s.episodes {
        assert!(e.duration <= 15.0, "episode {e:?}");
        assert!(e.dist_after < 0.01, "did not rejoin after {e:?}");
        assert!(
            e.min_obs_dist > 0.9 * lambda,
            "episode {e:?} circles at lambda"
        );
    }
    assert!(s.laps >= 1.0, "laps {}", s.laps);
}

#[test]
fn the_same_scenario_gives_the_same_bits() {
    let (_, a, _) = run("paper-obstacles");
    let (_, b, _) = run("paper-obstacles");
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(format!("{x:?}"), format!("{y:?}"));
    }
}
