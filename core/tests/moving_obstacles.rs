//! Closed loop (in-process) around bodies of extent that move across the path: the vehicle keeps
//! `lambda` from a translating capsule and from a translating, turning cuboid, and rejoins the
//! curve after each.

mod common;

use common::run;
use igc::log::LogRow;
use igc::scenario::Scenario;
use nalgebra::Vector3;

/// The obstacle sweeps over the curve point it is aimed at (so the path is really blocked).
fn blocks_the_path(sc: &Scenario, rows: &[LogRow], curve_point: Vector3<f64>) -> bool {
    let obstacle = sc.obstacles.built().get(0);
    rows.iter()
        .any(|r| obstacle.nearest(&curve_point, r.t).inside)
}

fn passes_at_lambda_and_rejoins(name: &str) {
    let (sc, rows, s) = run(name);
    let lambda = sc.field.lambda;
    // Both scenarios aim their obstacle at r(pi/2) = (0, 2, 3).
    assert!(
        blocks_the_path(&sc, &rows, Vector3::new(0.0, 2.0, 3.0)),
        "{name}: the obstacle never crosses the path"
    );
    let min = s.min_obs_dist.expect("an obstacle");
    assert!(
        min >= lambda / 2.0,
        "{name}: came within {min} m of the surface"
    );
    assert!(!s.episodes.is_empty(), "{name}: no avoidance episode");
    for e in &s.episodes {
        // Circles at lambda (the point obstacle's dD/dt let the vehicle in to 0.53 m from the
        // turning cuboid), and back on the curve after.
        assert!(
            e.min_obs_dist > 0.95 * lambda,
            "{name}: episode {e:?} does not keep lambda"
        );
        assert!(e.duration <= 10.0, "{name}: episode {e:?}");
        assert!(e.dist_after < 0.01, "{name}: did not rejoin after {e:?}");
    }
    assert!(s.final_dist < 0.01, "{name}: final |D| {}", s.final_dist);
}

#[test]
fn a_capsule_crossing_the_path_is_passed_at_lambda() {
    passes_at_lambda_and_rejoins("moving-capsule");
}

#[test]
fn a_turning_cuboid_crossing_the_path_is_passed_at_lambda() {
    passes_at_lambda_and_rejoins("moving-cuboid");
}
