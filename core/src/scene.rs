//! What a 3D viewer shows of a flight at plant time `t`, as plain geometry in the world frame
//! (z up, m): the curve as a polyline, each obstacle as solid pieces at their poses, and arrows
//! for vectors drawn from a point (`r*` and `F`). Pure: the recorder writes it as Foxglove
//! scene messages (`processes/recorder/src/foxglove.rs`), and nothing here knows that format.
//!
//! An arrow's orientation maps the local `+x` axis onto the vector (Foxglove's arrow and a
//! common viewer convention). A capsule is a cylinder and two balls on its local z axis;
//! cylinders lie along local z, as in the scenario.

use nalgebra::{UnitQuaternion, Vector3};

use crate::curve::Curve;
use crate::obstacle::{ObstacleSet, Outline};
use crate::scenario::Scenario;

/// Points of the curve's polyline: fine enough that a paper curve (a few metres, one loop)
/// looks smooth, small enough to be sent 10 times a second.
pub const CURVE_POINTS: usize = 256;

/// Re-send period of what moves, s: a moving curve or obstacle is re-sampled this often.
pub const MOVING_EVERY: f64 = 0.1;

/// Re-send period of what does not move, s: a viewer that seeks into the recording finds the
/// scene again within this much plant time even if it only looks back a little.
pub const STILL_EVERY: f64 = 1.0;

/// A rigid pose: local frame to world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// World position of the local origin, m.
    pub position: Vector3<f64>,
    /// Local to world rotation.
    pub orientation: UnitQuaternion<f64>,
}

/// One solid piece of an obstacle at a time, placed in the world.
#[derive(Debug, Clone, PartialEq)]
pub enum Piece<'a> {
    /// A sphere.
    Sphere {
        /// Where it is.
        pose: Pose,
        /// m
        radius: f64,
    },
    /// A box.
    Cuboid {
        /// Where it is.
        pose: Pose,
        /// Half side lengths along the local axes, m.
        half_extents: Vector3<f64>,
    },
    /// Axis along the pose's local z.
    Cylinder {
        /// Where it is.
        pose: Pose,
        /// m
        half_height: f64,
        /// m
        radius: f64,
    },
    /// Triangles (three corners each) in the frame of `pose`.
    Triangles {
        /// The frame of the corners.
        pose: Pose,
        /// Corners in the frame of `pose`, m.
        triangles: &'a [[Vector3<f64>; 3]],
    },
}

/// An arrow from `tail`: `orientation` maps local `+x` onto the vector, `length` is its norm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrow {
    /// Start, m, world.
    pub tail: Vector3<f64>,
    /// Maps local `+x` onto the vector.
    pub orientation: UnitQuaternion<f64>,
    /// The vector's norm (its unit: the vector's).
    pub length: f64,
}

/// The arrow of `vector` drawn from `tail`; `None` for a zero or non-finite one (nothing to
/// draw: a row whose field is unknown has NaN columns).
pub fn arrow(tail: Vector3<f64>, vector: Vector3<f64>) -> Option<Arrow> {
    let length = vector.norm();
    if !(length > 0.0 && length.is_finite() && tail.iter().all(|x| x.is_finite())) {
        return None;
    }
    // `rotation_between` has no answer for exactly opposite vectors: turn half about z then.
    let orientation =
        UnitQuaternion::rotation_between(&Vector3::x(), &vector).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
        });
    Some(Arrow {
        tail,
        orientation,
        length,
    })
}

/// Whether something last sent at plant time `last` (s) is due again at `t`: at once if never
/// sent or if time went back (a plant restarted), then every [`MOVING_EVERY`] or
/// [`STILL_EVERY`]. The slack absorbs the rounding of `k dt`.
pub fn due(last: Option<f64>, t: f64, moving: bool) -> bool {
    let every = if moving { MOVING_EVERY } else { STILL_EVERY };
    match last {
        None => true,
        Some(last) => t < last || t - last >= every - 1e-9,
    }
}

/// The scene of one scenario: its curve and obstacles, with the obstacles' outlines computed
/// once.
pub struct Scene {
    curve: Curve,
    obstacles: ObstacleSet,
    outlines: Vec<Outline>,
}

impl Scene {
    /// The scene of a curve and obstacles.
    pub fn new(curve: Curve, obstacles: ObstacleSet) -> Scene {
        let outlines = (0..obstacles.len())
            .map(|i| obstacles.get(i).outline())
            .collect();
        Scene {
            curve,
            obstacles,
            outlines,
        }
    }

    /// The scene of a checked scenario (its built curve and obstacles).
    pub fn from_scenario(sc: &Scenario) -> Scene {
        Scene::new(sc.curve.built().clone(), sc.obstacles.built().clone())
    }

    /// Whether the curve moves with time.
    pub fn curve_moves(&self) -> bool {
        self.curve.is_moving()
    }

    /// The curve at `t` as [`CURVE_POINTS`] points from `s_min` to `s_max` (a closed curve's
    /// strip closes), m.
    pub fn curve_strip(&self, t: f64) -> Vec<Vector3<f64>> {
        self.curve.polyline(t, CURVE_POINTS)
    }

    /// How many obstacles.
    pub fn obstacle_count(&self) -> usize {
        self.outlines.len()
    }

    /// Whether any obstacle moves or turns.
    pub fn obstacles_move(&self) -> bool {
        (0..self.obstacles.len()).any(|i| self.obstacles.get(i).is_moving())
    }

    /// The pose of obstacle `i` at `t`: its shape frame to world.
    pub fn obstacle_pose(&self, i: usize, t: f64) -> Pose {
        let o = self.obstacles.get(i);
        Pose {
            position: o.position(t),
            orientation: o.orientation(t),
        }
    }

    /// Obstacle `i` at `t` as solid pieces in the world.
    pub fn obstacle_pieces(&self, i: usize, t: f64) -> Vec<Piece<'_>> {
        let pose = self.obstacle_pose(i, t);
        // A piece offset along the shape's local z.
        let along_z = |dz: f64| Pose {
            position: pose.position + pose.orientation * Vector3::new(0.0, 0.0, dz),
            orientation: pose.orientation,
        };
        match &self.outlines[i] {
            Outline::Ball { radius } => vec![Piece::Sphere {
                pose,
                radius: *radius,
            }],
            Outline::Cuboid { half_extents } => vec![Piece::Cuboid {
                pose,
                half_extents: *half_extents,
            }],
            Outline::Cylinder {
                half_height,
                radius,
            } => vec![Piece::Cylinder {
                pose,
                half_height: *half_height,
                radius: *radius,
            }],
            Outline::Capsule {
                half_height,
                radius,
            } => vec![
                Piece::Cylinder {
                    pose,
                    half_height: *half_height,
                    radius: *radius,
                },
                Piece::Sphere {
                    pose: along_z(*half_height),
                    radius: *radius,
                },
                Piece::Sphere {
                    pose: along_z(-*half_height),
                    radius: *radius,
                },
            ],
            Outline::Triangles(triangles) => vec![Piece::Triangles { pose, triangles }],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{ObstacleSpec, ShapeSpec};
    use approx::assert_relative_eq;

    fn obstacle(shape: ShapeSpec, velocity: [f64; 3], angular: [f64; 3]) -> ObstacleSpec {
        ObstacleSpec {
            shape,
            position: [1.0, 2.0, 3.0],
            rotation: [0.3, -0.2, 0.5],
            velocity,
            angular_velocity: angular,
        }
    }

    fn paper() -> Scenario {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        Scenario::from_file(&dir.join("../scenarios/paper-simulink.toml")).unwrap()
    }

    fn scene(obstacles: Vec<ObstacleSpec>) -> Scene {
        let sc = paper();
        Scene::new(
            sc.curve.built().clone(),
            ObstacleSet::from_specs(&obstacles).unwrap(),
        )
    }

    #[test]
    fn an_arrow_points_its_x_axis_along_the_vector_with_its_length() {
        let mut u = crate::testing::uniform();
        for _ in 0..200 {
            let v = Vector3::new(u(), u(), u()) * 3.0;
            let a = arrow(Vector3::new(1.0, -2.0, 0.5), v).unwrap();
            assert_relative_eq!(a.orientation * Vector3::x() * a.length, v, epsilon = 1e-12);
        }
        for v in [-Vector3::x(), Vector3::x() * 2.0, -Vector3::z() * 1e-3] {
            let a = arrow(Vector3::zeros(), v).unwrap();
            assert_relative_eq!(a.orientation * Vector3::x() * a.length, v, epsilon = 1e-12);
        }
        assert_eq!(arrow(Vector3::zeros(), Vector3::zeros()), None);
        assert_eq!(
            arrow(Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 1.0)),
            None
        );
        assert_eq!(arrow(Vector3::repeat(f64::NAN), Vector3::x()), None);
    }

    #[test]
    fn due_again_after_its_period_or_when_time_goes_back() {
        assert!(due(None, 0.0, false));
        assert!(!due(Some(0.0), 0.09, true));
        // 10 steps of 0.01 s do not sum to exactly 0.1.
        let t = (0..10).fold(0.0, |t, _| t + 0.01);
        assert!(due(Some(0.0), t, true));
        assert!(!due(Some(0.0), 0.5, false));
        assert!(due(Some(0.0), 1.0, false));
        assert!(due(Some(5.0), 0.0, false), "a restarted plant starts again");
    }

    #[test]
    fn a_moving_obstacle_is_placed_where_the_obstacle_model_has_it() {
        let spec = obstacle(
            ShapeSpec::Cuboid {
                half_extents: [0.5, 0.25, 0.125],
            },
            [0.1, 0.0, -0.2],
            [0.0, 0.0, 0.7],
        );
        let s = scene(vec![spec.clone()]);
        assert!(s.obstacles_move());
        let o = crate::obstacle::Obstacle::from_spec(&spec).unwrap();
        for t in [0.0, 1.5, 4.0] {
            let pieces = s.obstacle_pieces(0, t);
            let [Piece::Cuboid { pose, half_extents }] = pieces.as_slice() else {
                panic!("{pieces:?}")
            };
            assert_eq!(*half_extents, Vector3::new(0.5, 0.25, 0.125));
            // A corner of the box, placed by the piece's pose, is on the obstacle's surface.
            let corner = pose.position + pose.orientation * half_extents;
            assert!(o.nearest(&corner, t).distance < 1e-9, "t = {t}");
            assert_relative_eq!(pose.position, o.position(t));
            // And the box has moved.
            if t > 0.0 {
                assert!((pose.position - o.position(0.0)).norm() > 0.1);
            }
        }
    }

    #[test]
    fn a_capsule_is_a_cylinder_and_two_balls_on_its_axis() {
        let spec = obstacle(
            ShapeSpec::Capsule {
                half_height: 1.0,
                radius: 0.25,
            },
            [0.0; 3],
            [0.0; 3],
        );
        let s = scene(vec![spec.clone()]);
        assert!(!s.obstacles_move());
        let o = crate::obstacle::Obstacle::from_spec(&spec).unwrap();
        let pieces = s.obstacle_pieces(0, 2.0);
        assert_eq!(pieces.len(), 3);
        for p in &pieces[1..] {
            let Piece::Sphere { pose, radius } = p else {
                panic!("{p:?}")
            };
            // The far pole of each ball, along the capsule's axis, is on the capsule's surface.
            let axis = pose.position - o.position(2.0);
            let pole = pose.position + axis.normalize() * *radius;
            assert!(o.nearest(&pole, 2.0).distance < 1e-9);
            assert_relative_eq!(axis.norm(), 1.0, epsilon = 1e-12);
        }
        let Piece::Cylinder {
            pose,
            half_height,
            radius,
        } = &pieces[0]
        else {
            panic!("{:?}", pieces[0])
        };
        assert_eq!((*half_height, *radius), (1.0, 0.25));
        // A point on the cylinder's rim, from the piece's pose, is on the surface.
        let rim = pose.position + pose.orientation * Vector3::new(0.25, 0.0, 0.5);
        assert!(o.nearest(&rim, 2.0).distance < 1e-9);
    }

    #[test]
    fn a_convex_hull_is_its_triangles_each_on_its_surface() {
        let points = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.2, 0.2, 0.2],
        ];
        let spec = obstacle(ShapeSpec::ConvexHull { points }, [0.0; 3], [0.0; 3]);
        let s = scene(vec![spec.clone()]);
        let o = crate::obstacle::Obstacle::from_spec(&spec).unwrap();
        let pieces = s.obstacle_pieces(0, 0.0);
        let [Piece::Triangles { pose, triangles }] = pieces.as_slice() else {
            panic!("{pieces:?}")
        };
        // A tetrahedron (the inner point is not on the hull): four faces.
        assert_eq!(triangles.len(), 4);
        for tri in triangles.iter() {
            let centroid = (tri[0] + tri[1] + tri[2]) / 3.0;
            let world = pose.position + pose.orientation * centroid;
            assert!(o.nearest(&world, 0.0).distance < 1e-9);
        }
    }

    #[test]
    fn the_curve_strip_lies_on_the_curve_and_moves_with_it() {
        let sc = paper();
        let s = Scene::from_scenario(&sc);
        let curve = sc.curve.built();
        let (s_min, _) = curve.s_range();
        for t in [0.0, 3.0] {
            let strip = s.curve_strip(t);
            assert_eq!(strip.len(), CURVE_POINTS);
            assert_eq!(strip[0], curve.position(s_min, t));
            let p = curve.closest_global(&strip[100], t);
            assert!((curve.position(p.s, t) - strip[100]).norm() < 1e-6);
        }
        assert_eq!(s.curve_moves(), s.curve_strip(0.0) != s.curve_strip(3.0));
    }
}
