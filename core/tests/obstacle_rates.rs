//! `dD_lambda/dt` of eq. 20 for moving and turning obstacles of every shape, against central
//! differences in time of `D_lambda` at fixed points around each shape.

use igc::obstacle::{NearestObstacle, Obstacle, ObstacleSet};
use igc::spec::{ObstacleSpec, ShapeSpec};
use nalgebra::Vector3;

const LAMBDA: f64 = 0.6;
/// Time step of the differences, s.
const H: f64 = 1e-5;
/// Time of the checks, s: far enough from 0 that the pose has moved and turned.
const T: f64 = 1.3;

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

/// The motions each shape is checked under: translation, rotation about the shape's origin, both.
fn motions() -> [([f64; 3], [f64; 3]); 3] {
    [
        ([0.4, -0.3, 0.2], [0.0; 3]),
        ([0.0; 3], [0.3, -0.6, 0.5]),
        ([-0.2, 0.5, 0.3], [-0.4, 0.2, 0.7]),
    ]
}

fn build(shape: &ShapeSpec, velocity: [f64; 3], angular_velocity: [f64; 3]) -> Obstacle {
    Obstacle::from_spec(&ObstacleSpec {
        shape: shape.clone(),
        position: [0.5, -0.2, 1.0],
        rotation: [0.3, -0.2, 0.4],
        velocity,
        angular_velocity,
    })
    .unwrap()
}

fn cube_corners(h: [f64; 3]) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                out.push([sx * h[0], sy * h[1], sz * h[2]]);
            }
        }
    }
    out
}

/// The 12 outward-wound triangles of `cube_corners` (index = 4 ix + 2 iy + iz).
fn cube_triangles() -> Vec<[u32; 3]> {
    vec![
        [0, 1, 3],
        [0, 3, 2],
        [4, 6, 7],
        [4, 7, 5],
        [0, 4, 5],
        [0, 5, 1],
        [2, 3, 7],
        [2, 7, 6],
        [0, 2, 6],
        [0, 6, 4],
        [1, 5, 7],
        [1, 7, 3],
    ]
}

fn shapes() -> Vec<(&'static str, ShapeSpec)> {
    let h = [0.4, 0.6, 0.3];
    vec![
        ("ball", ShapeSpec::Ball { radius: 0.5 }),
        ("cuboid", ShapeSpec::Cuboid { half_extents: h }),
        (
            "capsule",
            ShapeSpec::Capsule {
                half_height: 0.7,
                radius: 0.3,
            },
        ),
        (
            "cylinder",
            ShapeSpec::Cylinder {
                half_height: 0.5,
                radius: 0.4,
            },
        ),
        (
            "convex hull",
            ShapeSpec::ConvexHull {
                points: vec![
                    [0.0, 0.0, 0.8],
                    [0.7, 0.0, -0.2],
                    [-0.4, 0.6, -0.3],
                    [-0.3, -0.6, -0.2],
                    [0.1, 0.1, -0.6],
                ],
            },
        ),
        (
            "closed mesh",
            ShapeSpec::TriMesh {
                vertices: cube_corners(h),
                triangles: cube_triangles(),
            },
        ),
        (
            "open mesh",
            ShapeSpec::TriMesh {
                vertices: vec![
                    [-0.5, -0.5, 0.0],
                    [0.5, -0.5, 0.0],
                    [0.5, 0.5, 0.1],
                    [-0.5, 0.5, 0.0],
                ],
                triangles: vec![[0, 1, 2], [0, 2, 3]],
            },
        ),
    ]
}

/// What one point's check found.
enum Outcome {
    /// Analytic and central difference agree within this error, m/s.
    Agrees(f64),
    /// The nearest feature changes within `H` (the forward and backward differences disagree):
    /// `D_lambda` has a kink in time there, so no derivative to compare.
    Kink,
}

fn d_lambda(o: &Obstacle, p: &Vector3<f64>, t: f64) -> Vector3<f64> {
    o.nearest(p, t).d_lambda(LAMBDA)
}

/// Compares `d_lambda_rate` with the central difference of `d_lambda` in time at the fixed `p`.
fn check(o: &Obstacle, p: &Vector3<f64>, what: &str) -> Outcome {
    let at = o.nearest(p, T);
    let ahead = d_lambda(o, p, T + H);
    let here = d_lambda(o, p, T);
    let behind = d_lambda(o, p, T - H);
    let forward = (ahead - here) / H;
    let backward = (here - behind) / H;
    let central = (ahead - behind) / (2.0 * H);
    // A smooth D_lambda has one-sided differences within O(H) of each other.
    if (forward - backward).norm() > 1e-3 * (1.0 + central.norm()) {
        return Outcome::Kink;
    }
    let analytic = at.d_lambda_rate(LAMBDA);
    let error = (analytic - central).norm();
    assert!(
        error <= 1e-5 * (1.0 + central.norm()),
        "{what} at {p:?} (distance {}, inside {}): analytic {analytic:?}, differences {central:?}",
        at.distance,
        at.inside
    );
    Outcome::Agrees(error)
}

/// Deterministic pseudo-random points (xorshift), in a box of half-size `half` about `centre`.
fn points(n: usize, half: f64, centre: Vector3<f64>) -> Vec<Vector3<f64>> {
    let mut next = igc::testing::uniform();
    (0..n)
        .map(|_| centre + v(next(), next(), next()) * half)
        .collect()
}

#[test]
fn d_lambda_rate_matches_central_differences_around_every_shape() {
    for (name, shape) in shapes() {
        for (velocity, omega) in motions() {
            let o = build(&shape, velocity, omega);
            let centre = o.position(T);
            let (mut agreed, mut kinks, mut inside, mut worst) = (0, 0, 0, 0.0f64);
            for p in points(1500, 2.0, centre) {
                let at = o.nearest(&p, T);
                // Points on the surface have no direction to differentiate.
                if at.distance < 0.02 && !at.inside {
                    continue;
                }
                match check(&o, &p, &format!("{name}, v {velocity:?}, omega {omega:?}")) {
                    Outcome::Agrees(e) => {
                        agreed += 1;
                        inside += usize::from(at.inside);
                        worst = worst.max(e);
                    }
                    Outcome::Kink => kinks += 1,
                }
            }
            assert!(
                agreed > 1300 && kinks < 5,
                "{name}: {agreed} points agreed, {kinks} kinks"
            );
            if name != "open mesh" {
                assert!(inside > 0, "{name}: no inside point checked");
            }
            println!(
                "{name:<12} v {velocity:?} omega {omega:?}: {agreed} points, {kinks} kinks, \
                 {inside} inside, worst {worst:.1e} m/s"
            );
        }
    }
}

/// Where the nearest point of a cuboid, capsule or cylinder lies, from its coordinates in the
/// shape's own frame (half extents `h` for the cuboid; half height `h[2]` and radius `h[0]` for
/// the capsule and the cylinder).
fn region(shape: &str, h: [f64; 3], inside: bool, near: &Vector3<f64>) -> &'static str {
    let on = |x: f64, limit: f64| (x.abs() - limit).abs() < 1e-9;
    match shape {
        _ if inside && shape != "cylinder" => "inside",
        "cuboid" => match (0..3).filter(|&i| on(near[i], h[i])).count() {
            1 => "face",
            2 => "edge",
            _ => "vertex",
        },
        "capsule" if near.z.abs() > h[2] => "cap",
        "capsule" => "side",
        // The cylinder's inside points are told apart by the surface they go to.
        _ => match (on(near.z, h[2]), on(near.xy().norm(), h[0]), inside) {
            (true, true, _) => "rim",
            (true, false, false) => "cap",
            (true, false, true) => "inside, cap",
            (false, _, false) => "side",
            (false, _, true) => "inside, side",
        },
    }
}

/// Points placed in each region of the cuboid (faces, edges, vertices) and of the capsule and the
/// cylinder (caps, side, rim), in the shape's own frame, each checked to be in its region.
#[test]
fn d_lambda_rate_matches_in_every_region_of_cuboid_capsule_and_cylinder() {
    let cuboid = ShapeSpec::Cuboid {
        half_extents: [0.4, 0.6, 0.3],
    };
    let capsule = ShapeSpec::Capsule {
        half_height: 0.7,
        radius: 0.3,
    };
    let cylinder = ShapeSpec::Cylinder {
        half_height: 0.5,
        radius: 0.4,
    };
    type Placed = Vec<(&'static str, [f64; 3])>;
    let cases: [(&str, &ShapeSpec, [f64; 3], Placed); 3] = [
        (
            "cuboid",
            &cuboid,
            [0.4, 0.6, 0.3],
            vec![
                ("face", [1.1, 0.1, -0.1]),
                ("face", [-0.1, -1.3, 0.05]),
                ("face", [0.2, 0.3, 0.9]),
                ("edge", [0.9, 1.0, 0.1]),
                ("edge", [-0.1, -0.9, -0.8]),
                ("edge", [-0.8, 0.2, 0.7]),
                ("vertex", [0.9, 1.1, 0.8]),
                ("vertex", [-0.7, -1.0, -0.9]),
                ("inside", [0.3, 0.1, 0.0]),
            ],
        ),
        (
            "capsule",
            &capsule,
            [0.3, 0.3, 0.7],
            vec![
                ("side", [0.8, 0.1, 0.2]),
                ("side", [-0.3, -0.7, -0.5]),
                ("cap", [0.2, -0.1, 1.5]),
                ("cap", [0.6, 0.5, 1.0]),
                ("cap", [-0.1, 0.3, -1.6]),
                ("cap", [0.5, -0.5, -0.9]),
                ("inside", [0.1, 0.0, 0.3]),
            ],
        ),
        (
            "cylinder",
            &cylinder,
            [0.4, 0.4, 0.5],
            vec![
                ("side", [0.9, 0.2, 0.1]),
                ("side", [-0.2, -1.0, -0.3]),
                ("cap", [0.1, 0.2, 1.1]),
                ("cap", [-0.2, 0.1, -1.0]),
                ("rim", [0.8, 0.5, 0.9]),
                ("rim", [-0.9, 0.1, -0.8]),
                ("inside, side", [0.3, 0.1, 0.0]),
                ("inside, cap", [0.0, 0.1, 0.4]),
            ],
        ),
    ];
    for (name, shape, h, placed) in cases {
        for (velocity, omega) in motions() {
            let moving = build(shape, velocity, omega);
            for (expected, q) in &placed {
                let p = shape_to_world(&moving, q);
                let at = moving.nearest(&p, T);
                let near = moving.orientation(T).inverse() * (at.point - moving.position(T));
                assert_eq!(
                    region(name, h, at.inside, &near),
                    *expected,
                    "{name}: local {q:?}, nearest {near:?}"
                );
                match check(&moving, &p, &format!("{name} at local {q:?}")) {
                    Outcome::Agrees(_) => {}
                    Outcome::Kink => panic!("{name}: local {q:?} is on a region boundary"),
                }
            }
        }
    }
}

/// The world position at time `T` of the point `q` of the shape's own frame (origin at the
/// shape's origin, capsule and cylinder along local z).
fn shape_to_world(o: &Obstacle, q: &[f64; 3]) -> Vector3<f64> {
    o.position(T) + o.orientation(T) * Vector3::from(*q)
}

/// For a translating ball the closed form of the issue: `-v + (R + lambda) Pi_n v / |p - c|`.
#[test]
fn translating_ball_has_the_closed_form() {
    let radius = 0.5;
    let velocity = [0.4, -0.3, 0.2];
    let o = build(&ShapeSpec::Ball { radius }, velocity, [0.0; 3]);
    let vel = Vector3::from(velocity);
    for p in points(300, 3.0, o.position(T)) {
        let at = o.nearest(&p, T);
        if at.inside {
            continue;
        }
        let q = p - o.position(T);
        let n = q.normalize();
        let expected = -vel + (radius + LAMBDA) * (vel - n * n.dot(&vel)) / q.norm();
        assert!(
            (at.d_lambda_rate(LAMBDA) - expected).norm() < 1e-12,
            "at {p:?}"
        );
    }
}

/// What the field used before: the point obstacle's `dD_o/dt = -v`, carried through eq. 18.
fn point_obstacle_rate(at: &NearestObstacle, velocity: &Vector3<f64>) -> Vector3<f64> {
    let n = at.outward;
    -velocity + (LAMBDA / at.distance) * (velocity - n * n.dot(velocity))
}

/// For a translating body of any shape the point obstacle's value is right on the `lambda`
/// shell and only there: off it the sliding of `p_o*` over the surface matters.
#[test]
fn point_obstacle_rate_holds_on_the_lambda_shell_only() {
    let velocity = v(0.4, -0.3, 0.2);
    for (name, shape) in shapes() {
        let o = build(&shape, velocity.into(), [0.0; 3]);
        let (mut on_shell, mut off_shell, mut off_shell_differs) = (0, 0, 0);
        for p in points(1000, 2.0, o.position(T)) {
            let at = o.nearest(&p, T);
            if at.inside || at.distance < 0.05 {
                continue;
            }
            let new = at.d_lambda_rate(LAMBDA);
            let old = point_obstacle_rate(&at, &velocity);
            off_shell += 1;
            if (new - old).norm() > 0.05 * velocity.norm() {
                off_shell_differs += 1;
            }
            // The point of the shell on the same normal: the same nearest point, at lambda.
            let shell = o.nearest(&(at.point + LAMBDA * at.outward), T);
            if (shell.distance - LAMBDA).abs() > 1e-9 {
                continue; // a concave spot of the mesh, where the normal meets another part
            }
            let new = shell.d_lambda_rate(LAMBDA);
            let old = point_obstacle_rate(&shell, &velocity);
            assert!(
                (new - old).norm() < 1e-8,
                "{name} on the shell over {:?}: {new:?} vs {old:?}",
                at.point
            );
            on_shell += 1;
        }
        assert!(on_shell > 500, "{name}: {on_shell} points on the shell");
        println!(
            "{name:<12} off the shell, the point obstacle's value is more than 5 % of |v| off \
             at {off_shell_differs} of {off_shell} points"
        );
        assert!(
            off_shell_differs > off_shell / 4,
            "{name}: only {off_shell_differs} of {off_shell} points off the shell differ"
        );
    }
}

/// A ball turning about its own centre does not move: `D_lambda` is constant at every point.
#[test]
fn a_ball_turning_about_its_centre_changes_nothing() {
    let o = build(&ShapeSpec::Ball { radius: 0.5 }, [0.0; 3], [1.0, -2.0, 0.5]);
    for p in points(200, 2.0, o.position(T)) {
        let at = o.nearest(&p, T);
        assert!(at.d_lambda_rate(LAMBDA).norm() < 1e-12, "at {p:?}");
    }
}

/// The set's pruning by bounding spheres still finds the nearest obstacle when they turn.
#[test]
fn the_set_finds_the_nearest_of_turning_obstacles() {
    let specs: Vec<ObstacleSpec> = shapes()
        .into_iter()
        .enumerate()
        .map(|(i, (_, shape))| ObstacleSpec {
            shape,
            position: [2.0 * (i as f64 - 3.0), 0.5 * i as f64, 1.0],
            // Off-centre shapes (the hull) show a bounding sphere that has to turn too.
            rotation: [0.1 * i as f64, 0.2, -0.3],
            velocity: [0.1, 0.0, -0.05 * i as f64],
            angular_velocity: [0.0, 0.0, 1.5 + i as f64],
        })
        .collect();
    let set = ObstacleSet::from_specs(&specs).unwrap();
    for t in [0.0, 0.7, 3.1] {
        for p in points(2000, 7.0, v(0.0, 1.5, 1.0)) {
            let got = set.nearest(&p, t).unwrap();
            let best = (0..set.len())
                .map(|i| set.get(i).nearest(&p, t).distance)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(got.distance, best, "at {p:?}, t = {t}");
        }
    }
}
