//! The paper's two experiments, run in-process, judged by the figures of the core issue.

use igc::log::LogRow;
use igc::metrics::{default_windows, summarize, Summary};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use nalgebra::Matrix3;
use std::path::Path;

fn run(name: &str) -> (Scenario, Vec<LogRow>, Summary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    let sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulation::from_scenario(&sc);
    let mut rows = Vec::new();
    sim.run(|r| rows.push(*r));
    let summary = summarize(name, &sc, &rows, &default_windows(&sc));
    (sc, rows, summary)
}

#[test]
fn paper_simulink_tracks_within_a_millimetre_and_rejects_the_disturbance() {
    let (sc, rows, s) = run("paper-simulink");
    let windows: Vec<(f64, f64)> = s.windows.iter().map(|w| (w.t_start, w.t_end)).collect();
    assert_eq!(windows, vec![(40.0, 50.0), (90.0, 100.0)]);
    for w in &s.windows {
        assert!(
            w.max_dist <= 1e-3,
            "|D| {} m in {:?}",
            w.max_dist,
            (w.t_start, w.t_end)
        );
        assert!(
            w.max_speed_error <= 0.01,
            "speed error {} in {:?}",
            w.max_speed_error,
            (w.t_start, w.t_end)
        );
        // Theorem 1: z_vI settles at A_v / (m k_vI) (here, 5 % of the largest equilibrium).
        assert!(w.z_vi_settled_error <= 0.05, "{w:?}");
        // Theorem 2: z_wI settles at J^-1 A_omega / k_wI.
        assert!(w.z_wi_settled_error <= 0.05, "{w:?}");
    }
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
