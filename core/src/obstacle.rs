//! Obstacles: parry shapes with a pose, a constant velocity and a constant rotation rate, and the
//! nearest-point query the obstacle field needs (eqs. 16-17: `p_o* = argmin |p - p_o|`,
//! `D_o = p - p_o*`), with the partial time derivatives of `D_o` and of its direction at the
//! query point (eq. 20 needs `dD_lambda/dt`; see `obstacle/motion.rs`).
//!
//! # Frames and conventions
//!
//! - An obstacle's pose at time `t` is `x_world = R(t) x_shape + position + velocity t`, with
//!   `R(t) = exp(angular_velocity t) R_0` and `R_0` the rotation vector `rotation` (axis times
//!   angle, rad; `[0, 0, pi/2]` maps x to y): the body turns about its own origin at a constant
//!   world-frame rate.
//! - Capsule and cylinder axes are the shape's **local z** axis (scenario convention). Parry builds
//!   them along its local y, so those two shapes carry a fixed extra rotation `R_x(+90 deg)`
//!   (y to z) between the parry frame and the shape frame; nothing outside this file sees it.
//! - Obstacles are solids: a query inside one gets `inside = true`, `distance = 0`, and
//!   `point` = the nearest point of the *surface* (so `D_o` still points somewhere useful).
//! - A triangle mesh is a solid when it is closed (every edge shared by exactly two consistently
//!   wound triangles, non-zero volume); it is then re-oriented outward if needed and parry's
//!   pseudo-normal test decides `inside`. An open mesh is a surface: `inside` is always false and
//!   `outward` on the surface is the triangle normal, whose sign follows the winding.
//!
//! # Types
//!
//! The crate uses nalgebra; parry 0.31 uses glam (`DVec3`, `DQuat`, its own `Pose`). The two meet
//! only in the private helpers `to_glam`, `from_glam`, `rotation_from_vector`, `y_to_z`,
//! `Obstacle::rotation_at` and `Obstacle::pose_at`.

mod motion;

use std::f64::consts::FRAC_PI_2;
use std::fmt;
use std::sync::Arc;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::query::{PointQuery, PointQueryWithLocation, Ray};
use parry3d_f64::shape::{
    Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, Shape, TriMesh, TriMeshFlags,
    TrianglePointLocation,
};

use crate::spec::{ObstacleSpec, ShapeSpec};

/// Below this distance from the surface, m, `p - p_o*` is too short to give a direction and the
/// surface normal is used instead.
const ON_SURFACE: f64 = 1e-9;

/// The nearest point of the obstacle set to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestObstacle {
    /// Which obstacle (index in the set; 0 from [`Obstacle::nearest`]).
    pub index: usize,
    /// `p_o*`: the nearest point of the obstacle's surface, world frame, m.
    pub point: Vector3<f64>,
    /// Distance from the query to the (solid) obstacle, m: `|p - p_o*|` outside, 0 inside or on
    /// the surface. Inside, the depth is `|p - point|`.
    pub distance: f64,
    /// The query point is inside the solid obstacle.
    pub inside: bool,
    /// Unit vector out of the obstacle at `point`: `(p - p_o*) / |p - p_o*|` outside, the reverse
    /// of that inside, and the surface normal at `p_o*` when the query is on the surface.
    pub outward: Vector3<f64>,
    /// `dD_o/dt` at the fixed query point, world frame, m/s, with `D_o = distance * outward`
    /// (zero inside, where `distance` is held at 0): how the obstacle's motion and the sliding of
    /// `p_o*` over its surface change `D_o`.
    pub d_o_rate: Vector3<f64>,
    /// `d outward/dt` at the fixed query point, world frame, 1/s.
    pub outward_rate: Vector3<f64>,
}

impl NearestObstacle {
    /// `D_lambda = D_o - lambda D_o / |D_o|` (eq. 18), written `(|D_o| - lambda) n` so that it is
    /// defined inside too (`-lambda n`), m.
    pub fn d_lambda(&self, lambda: f64) -> Vector3<f64> {
        (self.distance - lambda) * self.outward
    }

    /// `dD_lambda/dt` at the fixed query point (eq. 20), world frame, m/s.
    pub fn d_lambda_rate(&self, lambda: f64) -> Vector3<f64> {
        self.d_o_rate - lambda * self.outward_rate
    }
}

/// An obstacle's shape in its own frame, m (see [`Obstacle::outline`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Outline {
    /// A sphere about the origin.
    Ball {
        /// m
        radius: f64,
    },
    /// A box centred on the origin.
    Cuboid {
        /// Half side lengths along the local axes, m.
        half_extents: Vector3<f64>,
    },
    /// Axis along local z: a cylinder of `2 half_height` between two half-balls.
    Capsule {
        /// Half length of the axis segment, m.
        half_height: f64,
        /// m
        radius: f64,
    },
    /// Axis along local z, `2 half_height` long.
    Cylinder {
        /// Half height, m.
        half_height: f64,
        /// m
        radius: f64,
    },
    /// Triangles, each three corners.
    Triangles(Vec<[Vector3<f64>; 3]>),
}

/// One obstacle: a shape, its orientation and its (constantly moving) position.
#[derive(Clone)]
pub struct Obstacle {
    geometry: Geometry,
    /// World position of the shape origin at t = 0, m.
    position: Vector3<f64>,
    /// World velocity, m/s.
    velocity: Vector3<f64>,
    /// World-frame angular velocity about `position(t)`, rad/s.
    angular_velocity: Vector3<f64>,
    /// Parry-local to world rotation at t = 0 (includes the y-to-z fix of capsule and cylinder).
    rotation: Rotation,
    /// Parry-local to shape frame: the y-to-z fix of capsule and cylinder, identity otherwise.
    parry_to_shape: Rotation,
    /// Bounding-sphere centre, parry-local, m.
    sphere_centre: Vector,
    /// Bounding-sphere radius, m.
    sphere_radius: f64,
}

impl fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Obstacle")
            .field("geometry", &self.geometry)
            .field("position", &self.position)
            .field("velocity", &self.velocity)
            .field("angular_velocity", &self.angular_velocity)
            .field("rotation", &self.rotation)
            .field("sphere_radius", &self.sphere_radius)
            .finish()
    }
}

/// The shape in its parry-local frame. Concrete types rather than `SharedShape`: the query then
/// needs no dynamic dispatch, and each arm knows its own surface normal.
#[derive(Debug, Clone)]
enum Geometry {
    Ball(Ball),
    Cuboid(Cuboid),
    /// Axis along parry-local y.
    Capsule(Capsule),
    /// Axis along parry-local y.
    Cylinder(Cylinder),
    Convex(Arc<ConvexPolyhedron>),
    Mesh {
        mesh: Arc<TriMesh>,
        closed: bool,
    },
}

/// A projection in the parry-local frame.
struct LocalProjection {
    /// Nearest surface point, local, m.
    point: Vector,
    inside: bool,
    /// Triangle-mesh only: which triangle and where on it (for the on-surface normal).
    location: Option<(u32, TrianglePointLocation)>,
}

impl Obstacle {
    /// Builds an obstacle from its scenario entry.
    ///
    /// Capsule and cylinder lie along the shape's local z axis (parry's y axis, rotated). The
    /// rotation vector is axis times angle, rad; the position at time `t` is
    /// `position + velocity t`, m.
    ///
    /// Errors (never panics): non-finite numbers, non-positive sizes, a convex hull with fewer
    /// than 4 points or no volume (parry returns `None` for colinear or coincident points but a
    /// flat hull for coplanar ones, which the volume check rejects), a mesh with no triangles, an
    /// out-of-range vertex index, or only degenerate triangles.
    pub fn from_spec(spec: &ObstacleSpec) -> Result<Obstacle, String> {
        for (name, v) in [
            ("position", &spec.position),
            ("rotation", &spec.rotation),
            ("velocity", &spec.velocity),
            ("angular_velocity", &spec.angular_velocity),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(format!("{name} {v:?} is not finite"));
            }
        }
        let rotation_vector = Vector3::from(spec.rotation);
        let mut rotation = rotation_from_vector(&rotation_vector);
        let mut parry_to_shape = Rotation::IDENTITY;

        let geometry = match &spec.shape {
            ShapeSpec::Ball { radius } => {
                positive("radius", *radius)?;
                Geometry::Ball(Ball::new(*radius))
            }
            ShapeSpec::Cuboid { half_extents } => {
                for h in half_extents {
                    positive("half_extents", *h)?;
                }
                Geometry::Cuboid(Cuboid::new(to_glam(&Vector3::from(*half_extents))))
            }
            ShapeSpec::Capsule {
                half_height,
                radius,
            } => {
                positive("half_height", *half_height)?;
                positive("radius", *radius)?;
                rotation *= y_to_z();
                parry_to_shape = y_to_z();
                Geometry::Capsule(Capsule::new_y(*half_height, *radius))
            }
            ShapeSpec::Cylinder {
                half_height,
                radius,
            } => {
                positive("half_height", *half_height)?;
                positive("radius", *radius)?;
                rotation *= y_to_z();
                parry_to_shape = y_to_z();
                Geometry::Cylinder(Cylinder::new(*half_height, *radius))
            }
            ShapeSpec::ConvexHull { points } => convex_hull(points)?,
            ShapeSpec::TriMesh {
                vertices,
                triangles,
            } => tri_mesh(vertices, triangles)?,
        };

        let sphere = geometry.shape().compute_local_bounding_sphere();
        Ok(Obstacle {
            geometry,
            position: Vector3::from(spec.position),
            velocity: Vector3::from(spec.velocity),
            angular_velocity: Vector3::from(spec.angular_velocity),
            rotation,
            parry_to_shape,
            sphere_centre: sphere.center,
            sphere_radius: sphere.radius,
        })
    }

    /// The nearest surface point to `p` (world, m) at time `t` (s); `index` is 0.
    ///
    /// A non-finite `p` or `t` gives NaN point, distance and outward (parry is not asked).
    pub fn nearest(&self, p: &Vector3<f64>, t: f64) -> NearestObstacle {
        if !(t.is_finite() && p.iter().all(|x| x.is_finite())) {
            let nan = Vector3::repeat(f64::NAN);
            return NearestObstacle {
                index: 0,
                point: nan,
                distance: f64::NAN,
                inside: false,
                outward: nan,
                d_o_rate: nan,
                outward_rate: nan,
            };
        }
        let pose = self.pose_at(t);
        let local = pose.inverse_transform_point(to_glam(p));
        let proj = self.geometry.project(local);
        let offset = local - proj.point;
        let gap = offset.length();
        // Inside, the nearest surface point lies outward of the query.
        let sign = if proj.inside { -1.0 } else { 1.0 };
        let outward_local = if gap > ON_SURFACE {
            if proj.inside {
                -offset / gap
            } else {
                offset / gap
            }
        } else {
            self.geometry.normal_at(&proj)
        };
        let rates = self.rates_local(pose.rotation, local, &proj, outward_local, sign);
        NearestObstacle {
            index: 0,
            point: from_glam(pose.transform_point(proj.point)),
            distance: if proj.inside { 0.0 } else { gap },
            inside: proj.inside,
            outward: from_glam(pose.rotation * outward_local),
            d_o_rate: if proj.inside {
                Vector3::zeros()
            } else {
                from_glam(pose.rotation * rates.offset)
            },
            outward_rate: from_glam(pose.rotation * rates.outward),
        }
    }

    /// World velocity, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        self.velocity
    }

    /// World-frame angular velocity about [`Self::position`], rad/s.
    pub fn angular_velocity(&self) -> Vector3<f64> {
        self.angular_velocity
    }

    /// World position of the shape origin at time `t` (s), m.
    pub fn position(&self, t: f64) -> Vector3<f64> {
        self.position + self.velocity * t
    }

    /// Shape frame (capsule and cylinder along local z) to world at time `t` (s).
    pub fn orientation(&self, t: f64) -> UnitQuaternion<f64> {
        let q = self.rotation_at(t) * self.parry_to_shape.inverse();
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z))
    }

    /// Whether the obstacle moves or turns (a viewer re-sends only moving ones often).
    pub fn is_moving(&self) -> bool {
        self.velocity != Vector3::zeros() || self.angular_velocity != Vector3::zeros()
    }

    /// The shape in its own frame (the frame [`Self::orientation`] maps to world, at
    /// [`Self::position`]): capsule and cylinder along local z, convex hulls and meshes as
    /// their triangles (a hull's faces fanned, a mesh after the clean-up `from_spec` did).
    pub fn outline(&self) -> Outline {
        let triangles = |vertices: &[Vector], indices: &[[u32; 3]]| {
            indices
                .iter()
                .map(|t| t.map(|i| from_glam(vertices[i as usize])))
                .collect()
        };
        match &self.geometry {
            Geometry::Ball(b) => Outline::Ball { radius: b.radius },
            Geometry::Cuboid(c) => Outline::Cuboid {
                half_extents: from_glam(c.half_extents),
            },
            Geometry::Capsule(c) => Outline::Capsule {
                half_height: c.half_height(),
                radius: c.radius,
            },
            Geometry::Cylinder(c) => Outline::Cylinder {
                half_height: c.half_height,
                radius: c.radius,
            },
            Geometry::Convex(hull) => {
                let (vertices, indices) = hull.to_trimesh();
                Outline::Triangles(triangles(&vertices, &indices))
            }
            Geometry::Mesh { mesh, .. } => {
                Outline::Triangles(triangles(mesh.vertices(), mesh.indices()))
            }
        }
    }

    /// World-frame axis-aligned bounds `(min, max)` at time `t` (s), m (for plots).
    pub fn aabb(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let aabb = self.geometry.shape().compute_aabb(&self.pose_at(t));
        (from_glam(aabb.mins), from_glam(aabb.maxs))
    }

    /// About `n` points on the surface at time `t` (s), world, m (for plots).
    ///
    /// Points of a Fibonacci sphere enclosing the shape are cast toward its centre (which spreads
    /// them by angle); a ray that misses falls back to the nearest-point projection.
    pub fn surface_points(&self, t: f64, n: usize) -> Vec<Vector3<f64>> {
        let pose = self.pose_at(t);
        let sphere = self.geometry.shape().compute_local_bounding_sphere();
        let shell = 1.1 * sphere.radius + 1e-6;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        (0..n)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let phi = golden * i as f64;
                let dir = Vector::new(r * phi.cos(), r * phi.sin(), z);
                let origin = sphere.center + dir * shell;
                let ray = Ray::new(origin, -dir);
                let local = match self
                    .geometry
                    .shape()
                    .cast_local_ray(&ray, 2.0 * shell, true)
                {
                    Some(toi) => ray.point_at(toi),
                    None => self.geometry.project(origin).point,
                };
                from_glam(pose.transform_point(local))
            })
            .collect()
    }

    /// Parry-local to world rotation at time `t`, s.
    fn rotation_at(&self, t: f64) -> Rotation {
        if self.angular_velocity == Vector3::zeros() {
            // A fixed orientation stays bit for bit the one the scenario gave.
            self.rotation
        } else {
            rotation_from_vector(&(self.angular_velocity * t)) * self.rotation
        }
    }

    /// Parry pose (parry-local to world) at time `t`, s.
    fn pose_at(&self, t: f64) -> Pose {
        Pose::from_parts(to_glam(&self.position(t)), self.rotation_at(t))
    }

    /// Lower bound of the distance from `p` to this obstacle at time `t` (bounding sphere), m.
    fn distance_lower_bound(&self, p: &Vector3<f64>, t: f64) -> f64 {
        let centre = self.position(t) + from_glam(self.rotation_at(t) * self.sphere_centre);
        ((p - centre).norm() - self.sphere_radius).max(0.0)
    }
}

impl Geometry {
    fn shape(&self) -> &dyn Shape {
        match self {
            Geometry::Ball(s) => s,
            Geometry::Cuboid(s) => s,
            Geometry::Capsule(s) => s,
            Geometry::Cylinder(s) => s,
            Geometry::Convex(s) => s.as_ref(),
            Geometry::Mesh { mesh, .. } => mesh.as_ref(),
        }
    }

    /// Nearest surface point of `q` (parry-local, m). `solid = false` throughout: parry then
    /// projects interior points onto the boundary too and still reports `is_inside`.
    fn project(&self, q: Vector) -> LocalProjection {
        let plain = |proj: parry3d_f64::query::PointProjection| LocalProjection {
            point: proj.point,
            inside: proj.is_inside,
            location: None,
        };
        match self {
            Geometry::Ball(ball) => {
                // Parry divides by |q|: at the centre any direction is nearest.
                if q.length_squared() < ON_SURFACE * ON_SURFACE {
                    LocalProjection {
                        point: Vector::Z * ball.radius,
                        inside: true,
                        location: None,
                    }
                } else {
                    plain(ball.project_local_point(q, false))
                }
            }
            Geometry::Cuboid(s) => plain(s.project_local_point(q, false)),
            Geometry::Capsule(s) => plain(s.project_local_point(q, false)),
            Geometry::Cylinder(s) => plain(s.project_local_point(q, false)),
            Geometry::Convex(hull) => {
                let proj = hull.project_local_point(q, false);
                if proj.is_inside && (proj.point - q).length() <= ON_SURFACE {
                    // EPA gave up (it returns the query itself): the nearest boundary point of
                    // a convex polytope from inside is on the plane of the nearest face.
                    let (normal, plane_distance) = nearest_face(hull, q);
                    LocalProjection {
                        point: q - normal * plane_distance,
                        inside: true,
                        location: None,
                    }
                } else {
                    plain(proj)
                }
            }
            Geometry::Mesh { mesh, closed } => {
                let (proj, location) = mesh.project_local_point_and_get_location(q, false);
                LocalProjection {
                    point: proj.point,
                    // Only a closed, oriented mesh has pseudo-normals and an inside.
                    inside: *closed && proj.is_inside,
                    location: Some(location),
                }
            }
        }
    }

    /// Outward unit normal at a surface point (parry-local). Edges and corners get the mean of
    /// the adjacent faces' normals, which is the limit of `(p - p_o*)` directions there.
    fn normal_at(&self, proj: &LocalProjection) -> Vector {
        let q = proj.point;
        let n = match self {
            Geometry::Ball(_) => q,
            Geometry::Cuboid(cuboid) => {
                let h = cuboid.half_extents;
                let tol = ON_SURFACE * (1.0 + h.max_element());
                let on = |x: f64, hx: f64| {
                    if x >= hx - tol {
                        1.0
                    } else if x <= -hx + tol {
                        -1.0
                    } else {
                        0.0
                    }
                };
                Vector::new(on(q.x, h.x), on(q.y, h.y), on(q.z, h.z))
            }
            Geometry::Capsule(capsule) => {
                let a = capsule.segment.a;
                let b = capsule.segment.b;
                let ab = b - a;
                let s = ((q - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                q - (a + ab * s)
            }
            Geometry::Cylinder(cyl) => {
                let tol = ON_SURFACE * (1.0 + cyl.radius.max(cyl.half_height));
                let radial = Vector::new(q.x, 0.0, q.z);
                let r = radial.length();
                let mut n = Vector::ZERO;
                if r >= cyl.radius - tol && r > 0.0 {
                    n += radial / r;
                }
                if q.y >= cyl.half_height - tol {
                    n += Vector::Y;
                } else if q.y <= -cyl.half_height + tol {
                    n -= Vector::Y;
                }
                n
            }
            Geometry::Convex(hull) => {
                let tol = ON_SURFACE * (1.0 + hull.local_bounding_sphere().radius);
                let (_, best) = nearest_face(hull, q);
                let mut n = Vector::ZERO;
                for (face, d) in face_planes(hull, q) {
                    if d >= best - tol {
                        n += face;
                    }
                }
                n
            }
            Geometry::Mesh { mesh, closed } => match proj.location {
                Some((tri, location)) => {
                    let pseudo = if *closed { mesh.pseudo_normals() } else { None };
                    let from_pseudo = pseudo.and_then(|pn| match location {
                        TrianglePointLocation::OnEdge(i, _) => pn
                            .edges_pseudo_normal
                            .get(tri as usize)
                            .map(|e| e[i as usize % 3]),
                        TrianglePointLocation::OnVertex(i) => mesh
                            .indices()
                            .get(tri as usize)
                            .and_then(|idx| {
                                pn.vertices_pseudo_normal.get(idx[i as usize % 3] as usize)
                            })
                            .copied(),
                        _ => None,
                    });
                    from_pseudo
                        .or_else(|| mesh.triangle_normal(tri))
                        .unwrap_or(Vector::Z)
                }
                None => Vector::Z,
            },
        };
        n.try_normalize().unwrap_or(Vector::Z)
    }
}

/// Outward normal and signed plane distance (positive outside) of every face of `hull` at `q`.
fn face_planes(hull: &ConvexPolyhedron, q: Vector) -> impl Iterator<Item = (Vector, f64)> + '_ {
    let points = hull.points();
    let adjacent = hull.vertices_adj_to_face();
    hull.faces().iter().filter_map(move |face| {
        let vertex = *adjacent.get(face.first_vertex_or_edge as usize)?;
        let on_plane = *points.get(vertex as usize)?;
        Some((face.normal, face.normal.dot(q - on_plane)))
    })
}

/// The face plane of `hull` nearest to an interior or surface point `q`: the one with the
/// largest signed distance. Returns its normal and that distance.
fn nearest_face(hull: &ConvexPolyhedron, q: Vector) -> (Vector, f64) {
    face_planes(hull, q).fold((Vector::Z, f64::NEG_INFINITY), |best, face| {
        if face.1 > best.1 {
            face
        } else {
            best
        }
    })
}

fn positive(name: &str, value: f64) -> Result<(), String> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(format!("{name} must be positive and finite, got {value}"))
    }
}

fn finite_points(name: &str, points: &[[f64; 3]]) -> Result<Vec<Vector>, String> {
    points
        .iter()
        .enumerate()
        .map(|(i, v)| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(to_glam(&Vector3::from(*v)))
            } else {
                Err(format!("{name}[{i}] {v:?} is not finite"))
            }
        })
        .collect()
}

fn convex_hull(points: &[[f64; 3]]) -> Result<Geometry, String> {
    if points.len() < 4 {
        return Err(format!(
            "a convex hull needs at least 4 points, got {}",
            points.len()
        ));
    }
    let pts = finite_points("points", points)?;
    let hull = ConvexPolyhedron::from_convex_hull(&pts).ok_or_else(|| {
        "degenerate convex hull (points coplanar, colinear or coincident)".to_string()
    })?;
    // Parry may accept a flat hull; a solid needs volume.
    let scale = hull.local_bounding_sphere().radius;
    let volume = hull.mass_properties(1.0).mass();
    if !(volume.is_finite() && volume > 1e-9 * scale.powi(3)) {
        return Err(format!(
            "degenerate convex hull: volume {volume:e} m^3 (points nearly coplanar)"
        ));
    }
    Ok(Geometry::Convex(Arc::new(hull)))
}

fn tri_mesh(vertices: &[[f64; 3]], triangles: &[[u32; 3]]) -> Result<Geometry, String> {
    if triangles.is_empty() {
        return Err("a triangle mesh needs triangles".to_string());
    }
    if let Some(bad) = triangles
        .iter()
        .flatten()
        .find(|&&i| i as usize >= vertices.len())
    {
        return Err(format!(
            "vertex index {bad} out of range ({} vertices)",
            vertices.len()
        ));
    }
    let verts = finite_points("vertices", vertices)?;
    let mut mesh = TriMesh::new(verts, triangles.to_vec()).map_err(|e| e.to_string())?;
    // Clean-up first so that a cube given with repeated corner vertices still reads as closed.
    let cleanup = TriMeshFlags::MERGE_DUPLICATE_VERTICES
        | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES
        | TriMeshFlags::DELETE_DUPLICATE_TRIANGLES;
    // The clean-up flags compute no topology, so they cannot fail.
    let _ = mesh.set_flags(cleanup);
    if mesh.indices().is_empty() {
        return Err("all triangles are degenerate".to_string());
    }

    // Closed: the half-edge topology exists (manifold, consistent winding) and every half-edge
    // has a twin. Such a mesh bounds a solid; give it outward winding (positive volume).
    let closed = mesh
        .set_flags(cleanup | TriMeshFlags::HALF_EDGE_TOPOLOGY)
        .is_ok()
        && mesh
            .topology()
            .is_some_and(|topo| topo.half_edges.iter().all(|he| he.twin != u32::MAX));
    let mut solid = false;
    if closed {
        let volume: f64 = mesh
            .triangles()
            .map(|tri| tri.a.dot(tri.b.cross(tri.c)) / 6.0)
            .sum();
        let scale = mesh.local_bounding_sphere().radius;
        if volume.abs() > 1e-9 * scale.powi(3) {
            if volume < 0.0 {
                mesh.reverse();
            }
            solid = true;
        }
    }
    if solid {
        // Pseudo-normals for parry's inside test; computed after the re-orientation.
        let _ = mesh.set_flags(cleanup | TriMeshFlags::ORIENTED);
    }
    Ok(Geometry::Mesh {
        mesh: Arc::new(mesh),
        closed: solid,
    })
}

// ---- The nalgebra / glam boundary. -------------------------------------------------------------

fn to_glam(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x, v.y, v.z)
}

fn from_glam(v: Vector) -> Vector3<f64> {
    Vector3::new(v.x, v.y, v.z)
}

/// Rotation vector (axis times angle, rad) to parry's rotation.
fn rotation_from_vector(v: &Vector3<f64>) -> Rotation {
    Rotation::from_scaled_axis(to_glam(v))
}

/// Parry's capsule/cylinder axis (local y) onto the shape's local z: `R_x(+90 deg)`.
fn y_to_z() -> Rotation {
    Rotation::from_rotation_x(FRAC_PI_2)
}

/// All obstacles of a scenario.
#[derive(Debug, Clone, Default)]
pub struct ObstacleSet {
    obstacles: Vec<Obstacle>,
}

impl ObstacleSet {
    /// The set of built obstacles, indexed in the given order.
    pub fn new(obstacles: Vec<Obstacle>) -> ObstacleSet {
        ObstacleSet { obstacles }
    }

    /// Builds every obstacle; the error names the first bad one (`obstacle[i]: ...`).
    pub fn from_specs(specs: &[ObstacleSpec]) -> Result<ObstacleSet, String> {
        let obstacles = specs
            .iter()
            .enumerate()
            .map(|(i, spec)| Obstacle::from_spec(spec).map_err(|e| format!("obstacle[{i}]: {e}")))
            .collect::<Result<_, _>>()?;
        Ok(ObstacleSet::new(obstacles))
    }

    /// No obstacle.
    pub fn is_empty(&self) -> bool {
        self.obstacles.is_empty()
    }

    /// How many obstacles.
    pub fn len(&self) -> usize {
        self.obstacles.len()
    }

    /// Obstacle `i`.
    ///
    /// # Panics
    /// If `i >= len()`, like slice indexing.
    pub fn get(&self, i: usize) -> &Obstacle {
        &self.obstacles[i]
    }

    /// The nearest obstacle surface point over the whole set (eq. 16) to `p` (world, m) at time
    /// `t` (s); `None` when the set is empty.
    ///
    /// Equal distances (e.g. a query inside two overlapping obstacles, both at 0) go to the lower
    /// index. Obstacles whose bounding sphere is farther than the best answer so far are skipped,
    /// starting from the one whose sphere is nearest, so the cost grows little with distant
    /// obstacles.
    pub fn nearest(&self, p: &Vector3<f64>, t: f64) -> Option<NearestObstacle> {
        let (first, _) = self
            .obstacles
            .iter()
            .map(|o| o.distance_lower_bound(p, t))
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))?;
        let mut best = NearestObstacle {
            index: first,
            ..self.obstacles[first].nearest(p, t)
        };
        for (i, obstacle) in self.obstacles.iter().enumerate() {
            // A NaN query (NaN best) needs nothing more: its answer is NaN anyway.
            let bound = obstacle.distance_lower_bound(p, t);
            if i == first || best.distance.is_nan() || bound > best.distance {
                continue;
            }
            let candidate = obstacle.nearest(p, t);
            if candidate.distance < best.distance
                || (candidate.distance == best.distance && i < best.index)
            {
                best = NearestObstacle {
                    index: i,
                    ..candidate
                };
            }
        }
        Some(best)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::PI;

    fn spec(shape: ShapeSpec, position: [f64; 3], rotation: [f64; 3]) -> ObstacleSpec {
        ObstacleSpec {
            shape,
            position,
            rotation,
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
        }
    }

    fn obstacle(shape: ShapeSpec, position: [f64; 3], rotation: [f64; 3]) -> Obstacle {
        Obstacle::from_spec(&spec(shape, position, rotation)).unwrap()
    }

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    /// Checks point, distance, inside and outward against the expected values.
    fn check(
        o: &Obstacle,
        p: Vector3<f64>,
        point: Vector3<f64>,
        distance: f64,
        inside: bool,
        outward: Vector3<f64>,
    ) {
        let n = o.nearest(&p, 0.0);
        assert_relative_eq!(n.point, point, epsilon = 1e-9);
        assert_relative_eq!(n.distance, distance, epsilon = 1e-9);
        assert_eq!(n.inside, inside, "inside at {p:?}");
        assert_relative_eq!(n.outward, outward.normalize(), epsilon = 1e-9);
        assert_relative_eq!(n.outward.norm(), 1.0, epsilon = 1e-12);
    }

    /// Deterministic pseudo-random points in a box (no rand dependency).
    fn points(n: usize, half: f64, centre: Vector3<f64>) -> Vec<Vector3<f64>> {
        let mut next = crate::testing::uniform();
        (0..n)
            .map(|_| centre + v(next(), next(), next()) * half)
            .collect()
    }

    fn cube_corners(h: [f64; 3], c: [f64; 3]) -> Vec<[f64; 3]> {
        let mut out = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    out.push([c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]]);
                }
            }
        }
        out
    }

    /// The 12 triangles of `cube_corners` (index = 4 ix + 2 iy + iz), wound outward.
    fn cube_triangles() -> Vec<[u32; 3]> {
        vec![
            // x = -1: 0,1,2,3 ; x = +1: 4,5,6,7
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            // y = -1: 0,1,4,5 ; y = +1: 2,3,6,7
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            // z = -1: 0,2,4,6 ; z = +1: 1,3,5,7
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    }

    #[test]
    fn ball_distance_point_and_inside() {
        let o = obstacle(
            ShapeSpec::Ball { radius: 2.0 },
            [1.0, 2.0, 3.0],
            [0.3, 0.2, 0.1],
        );
        // Outside: p_o* = c + r (p - c)/|p - c|, distance |p - c| - r.
        let p = v(1.0 + 3.0, 2.0 + 4.0, 3.0);
        check(
            &o,
            p,
            v(1.0 + 1.2, 2.0 + 1.6, 3.0),
            3.0,
            false,
            v(0.6, 0.8, 0.0),
        );
        // Inside: surface point along the same ray, distance 0.
        check(
            &o,
            v(1.5, 2.0, 3.0),
            v(3.0, 2.0, 3.0),
            0.0,
            true,
            v(1.0, 0.0, 0.0),
        );
        // On the surface: the normal.
        check(
            &o,
            v(1.0, 2.0, 1.0),
            v(1.0, 2.0, 1.0),
            0.0,
            true,
            v(0.0, 0.0, -1.0),
        );
        // Centre: finite, on the surface, unit outward.
        let n = o.nearest(&v(1.0, 2.0, 3.0), 0.0);
        assert!(n.inside && n.distance == 0.0);
        assert_relative_eq!((n.point - v(1.0, 2.0, 3.0)).norm(), 2.0, epsilon = 1e-12);
        assert_relative_eq!(
            n.outward,
            (n.point - v(1.0, 2.0, 3.0)) / 2.0,
            epsilon = 1e-12
        );
    }

    fn cuboid_cases(o: &Obstacle) {
        // Box centred at (10, 0, 0), half extents (1, 2, 3).
        // Face: straight out of x = 11.
        check(
            o,
            v(15.0, 0.5, 0.5),
            v(11.0, 0.5, 0.5),
            4.0,
            false,
            v(1.0, 0.0, 0.0),
        );
        // Edge x = 11, y = 2: offset (3, 4, 0).
        check(
            o,
            v(14.0, 6.0, 0.0),
            v(11.0, 2.0, 0.0),
            5.0,
            false,
            v(3.0, 4.0, 0.0),
        );
        // Corner (11, -2, 3): offset (1, -2, 2).
        check(
            o,
            v(12.0, -4.0, 5.0),
            v(11.0, -2.0, 3.0),
            3.0,
            false,
            v(1.0, -2.0, 2.0),
        );
        // Inside, nearest face x = 11 (0.2 away; y face 2, z face 3).
        check(
            o,
            v(10.8, 0.0, 0.0),
            v(11.0, 0.0, 0.0),
            0.0,
            true,
            v(1.0, 0.0, 0.0),
        );
        // Inside, nearest face y = -2 (0.1 away).
        check(
            o,
            v(10.0, -1.9, 0.5),
            v(10.0, -2.0, 0.5),
            0.0,
            true,
            v(0.0, -1.0, 0.0),
        );
        // Inside, nearest face z = 3.
        check(
            o,
            v(10.1, 0.3, 2.95),
            v(10.1, 0.3, 3.0),
            0.0,
            true,
            v(0.0, 0.0, 1.0),
        );
    }

    #[test]
    fn cuboid_face_edge_corner_inside() {
        let o = obstacle(
            ShapeSpec::Cuboid {
                half_extents: [1.0, 2.0, 3.0],
            },
            [10.0, 0.0, 0.0],
            [0.0; 3],
        );
        cuboid_cases(&o);
        // On a face, an edge and a corner: the (mean) face normal.
        check(
            &o,
            v(11.0, 0.3, 0.3),
            v(11.0, 0.3, 0.3),
            0.0,
            true,
            v(1.0, 0.0, 0.0),
        );
        check(
            &o,
            v(11.0, 2.0, 0.0),
            v(11.0, 2.0, 0.0),
            0.0,
            true,
            v(1.0, 1.0, 0.0),
        );
        check(
            &o,
            v(9.0, 2.0, -3.0),
            v(9.0, 2.0, -3.0),
            0.0,
            true,
            v(-1.0, 1.0, -1.0),
        );
    }

    #[test]
    fn rotation_vector_maps_x_to_y() {
        // 90 deg about z: the long local x axis (half extent 2) lies along world y.
        let o = obstacle(
            ShapeSpec::Cuboid {
                half_extents: [2.0, 0.5, 0.5],
            },
            [0.0; 3],
            [0.0, 0.0, PI / 2.0],
        );
        check(
            &o,
            v(0.0, 5.0, 0.0),
            v(0.0, 2.0, 0.0),
            3.0,
            false,
            v(0.0, 1.0, 0.0),
        );
        check(
            &o,
            v(5.0, 0.0, 0.0),
            v(0.5, 0.0, 0.0),
            4.5,
            false,
            v(1.0, 0.0, 0.0),
        );
        let (lo, hi) = o.aabb(0.0);
        assert_relative_eq!(lo, v(-0.5, -2.0, -0.5), epsilon = 1e-12);
        assert_relative_eq!(hi, v(0.5, 2.0, 0.5), epsilon = 1e-12);
        // Same convention as nalgebra's scaled axis.
        let r = nalgebra::Rotation3::from_scaled_axis(v(0.0, 0.0, PI / 2.0));
        assert_relative_eq!(r * v(1.0, 0.0, 0.0), v(0.0, 1.0, 0.0), epsilon = 1e-12);
    }

    #[test]
    fn capsule_along_local_z() {
        let shape = ShapeSpec::Capsule {
            half_height: 1.0,
            radius: 0.5,
        };
        // Unrotated: axis is world z.
        let o = obstacle(shape.clone(), [0.0; 3], [0.0; 3]);
        check(
            &o,
            v(0.0, 0.0, 5.0),
            v(0.0, 0.0, 1.5),
            3.5,
            false,
            v(0.0, 0.0, 1.0),
        );
        check(
            &o,
            v(3.0, 0.0, 0.7),
            v(0.5, 0.0, 0.7),
            2.5,
            false,
            v(1.0, 0.0, 0.0),
        );
        // Inside near the axis: out sideways through the nearer wall.
        check(
            &o,
            v(0.0, 0.3, -0.5),
            v(0.0, 0.5, -0.5),
            0.0,
            true,
            v(0.0, 1.0, 0.0),
        );
        // 90 deg about x maps local z to world -y.
        let o = obstacle(shape, [1.0, 0.0, 0.0], [PI / 2.0, 0.0, 0.0]);
        check(
            &o,
            v(1.0, -5.0, 0.0),
            v(1.0, -1.5, 0.0),
            3.5,
            false,
            v(0.0, -1.0, 0.0),
        );
        check(
            &o,
            v(1.0, 0.8, 3.0),
            v(1.0, 0.8, 0.5),
            2.5,
            false,
            v(0.0, 0.0, 1.0),
        );
        // Hemispherical cap: offset from the cap centre (1, -1, 0).
        let p = v(1.0 + 3.0, -1.0 - 4.0, 0.0);
        check(&o, p, v(1.3, -1.4, 0.0), 4.5, false, v(0.6, -0.8, 0.0));
    }

    #[test]
    fn cylinder_along_local_z() {
        let shape = ShapeSpec::Cylinder {
            half_height: 1.0,
            radius: 0.5,
        };
        let o = obstacle(shape.clone(), [0.0; 3], [0.0; 3]);
        check(
            &o,
            v(0.0, 0.0, 5.0),
            v(0.0, 0.0, 1.0),
            4.0,
            false,
            v(0.0, 0.0, 1.0),
        );
        check(
            &o,
            v(0.2, 0.1, -3.0),
            v(0.2, 0.1, -1.0),
            2.0,
            false,
            v(0.0, 0.0, -1.0),
        );
        check(
            &o,
            v(0.0, 3.0, 0.9),
            v(0.0, 0.5, 0.9),
            2.5,
            false,
            v(0.0, 1.0, 0.0),
        );
        // Inside: the cap is nearer (0.1) than the wall (0.4).
        check(
            &o,
            v(0.1, 0.0, 0.9),
            v(0.1, 0.0, 1.0),
            0.0,
            true,
            v(0.0, 0.0, 1.0),
        );
        // On the rim: mean of wall and cap normals.
        check(
            &o,
            v(0.5, 0.0, 1.0),
            v(0.5, 0.0, 1.0),
            0.0,
            true,
            v(1.0, 0.0, 1.0),
        );
        // 90 deg about y maps local z to world x.
        let o = obstacle(shape, [0.0; 3], [0.0, PI / 2.0, 0.0]);
        check(
            &o,
            v(5.0, 0.0, 0.0),
            v(1.0, 0.0, 0.0),
            4.0,
            false,
            v(1.0, 0.0, 0.0),
        );
        check(
            &o,
            v(0.3, 0.0, 3.0),
            v(0.3, 0.0, 0.5),
            2.5,
            false,
            v(0.0, 0.0, 1.0),
        );
        // Rim: offset (2, 0, 2.5) from the rim point (1, 0, 0.5).
        let d = (4.0f64 + 6.25).sqrt();
        check(
            &o,
            v(3.0, 0.0, 3.0),
            v(1.0, 0.0, 0.5),
            d,
            false,
            v(2.0, 0.0, 2.5),
        );
    }

    #[test]
    fn convex_hull_of_cube_corners_equals_cuboid() {
        let h = [1.0, 2.0, 3.0];
        let c = [10.0, 0.0, 0.0];
        let cuboid = obstacle(ShapeSpec::Cuboid { half_extents: h }, c, [0.0; 3]);
        let hull = obstacle(
            ShapeSpec::ConvexHull {
                points: cube_corners(h, c),
            },
            [0.0; 3],
            [0.0; 3],
        );
        cuboid_cases(&hull);
        for p in points(2000, 5.0, Vector3::from(c)) {
            let a = cuboid.nearest(&p, 0.0);
            let b = hull.nearest(&p, 0.0);
            assert_eq!(a.inside, b.inside, "{p:?}");
            assert_relative_eq!(a.point, b.point, epsilon = 1e-9);
            assert_relative_eq!(a.distance, b.distance, epsilon = 1e-9);
            assert_relative_eq!(a.outward, b.outward, epsilon = 1e-7);
        }
        // On an edge: mean face normal, like the cuboid.
        check(
            &hull,
            v(11.0, 2.0, 0.0),
            v(11.0, 2.0, 0.0),
            0.0,
            true,
            v(1.0, 1.0, 0.0),
        );
    }

    #[test]
    fn trimesh_cube_is_solid() {
        let h = [1.0, 2.0, 3.0];
        let c = [10.0, 0.0, 0.0];
        let cuboid = obstacle(ShapeSpec::Cuboid { half_extents: h }, c, [0.0; 3]);
        let outward = obstacle(
            ShapeSpec::TriMesh {
                vertices: cube_corners(h, c),
                triangles: cube_triangles(),
            },
            [0.0; 3],
            [0.0; 3],
        );
        // Inward winding is re-oriented.
        let inward_triangles = cube_triangles()
            .into_iter()
            .map(|[a, b, c]| [a, c, b])
            .collect();
        let inward = obstacle(
            ShapeSpec::TriMesh {
                vertices: cube_corners(h, c),
                triangles: inward_triangles,
            },
            [0.0; 3],
            [0.0; 3],
        );
        for mesh in [&outward, &inward] {
            cuboid_cases(mesh);
            for p in points(2000, 5.0, Vector3::from(c)) {
                let a = cuboid.nearest(&p, 0.0);
                let b = mesh.nearest(&p, 0.0);
                assert_eq!(a.inside, b.inside, "{p:?}");
                assert_relative_eq!(a.point, b.point, epsilon = 1e-9);
                assert_relative_eq!(a.distance, b.distance, epsilon = 1e-9);
            }
            // On a face: the outward face normal.
            check(
                mesh,
                v(11.0, 0.3, 0.3),
                v(11.0, 0.3, 0.3),
                0.0,
                true,
                v(1.0, 0.0, 0.0),
            );
        }
    }

    #[test]
    fn open_trimesh_is_a_surface() {
        // A 2 m x 2 m square in the plane z = 0, wound with normal +z.
        let o = obstacle(
            ShapeSpec::TriMesh {
                vertices: vec![
                    [-1.0, -1.0, 0.0],
                    [1.0, -1.0, 0.0],
                    [1.0, 1.0, 0.0],
                    [-1.0, 1.0, 0.0],
                ],
                triangles: vec![[0, 1, 2], [0, 2, 3]],
            },
            [0.0; 3],
            [0.0; 3],
        );
        check(
            &o,
            v(0.2, 0.3, 2.0),
            v(0.2, 0.3, 0.0),
            2.0,
            false,
            v(0.0, 0.0, 1.0),
        );
        check(
            &o,
            v(0.2, 0.3, -2.0),
            v(0.2, 0.3, 0.0),
            2.0,
            false,
            v(0.0, 0.0, -1.0),
        );
        check(
            &o,
            v(4.0, 0.0, 4.0),
            v(1.0, 0.0, 0.0),
            5.0,
            false,
            v(3.0, 0.0, 4.0),
        );
        check(
            &o,
            v(0.2, 0.3, 0.0),
            v(0.2, 0.3, 0.0),
            0.0,
            false,
            v(0.0, 0.0, 1.0),
        );
    }

    #[test]
    fn moving_obstacle() {
        let mut s = spec(ShapeSpec::Ball { radius: 1.0 }, [1.0, 0.0, 0.0], [0.0; 3]);
        s.velocity = [1.0, 2.0, 0.0];
        let o = Obstacle::from_spec(&s).unwrap();
        assert_relative_eq!(o.position(2.0), v(3.0, 4.0, 0.0));
        assert_eq!(o.velocity(), v(1.0, 2.0, 0.0));
        let n = o.nearest(&v(3.0, 4.0, 5.0), 2.0);
        assert_relative_eq!(n.point, v(3.0, 4.0, 1.0), epsilon = 1e-12);
        assert_relative_eq!(n.distance, 4.0, epsilon = 1e-12);
        // A ball moving sideways under the query: p_o* follows the centre at R / |p - c| = 1/5
        // of its speed, so D_o = (0, 0, 4) tilts at -(1 - 1/5) v and n at -v / |p - c|.
        assert_relative_eq!(n.d_o_rate, -0.8 * v(1.0, 2.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(n.outward_rate, -v(1.0, 2.0, 0.0) / 5.0, epsilon = 1e-12);
        let (lo, hi) = o.aabb(2.0);
        assert_relative_eq!(lo, v(2.0, 3.0, -1.0), epsilon = 1e-12);
        assert_relative_eq!(hi, v(4.0, 5.0, 1.0), epsilon = 1e-12);
    }

    fn five() -> ObstacleSet {
        ObstacleSet::from_specs(&[
            spec(ShapeSpec::Ball { radius: 0.5 }, [3.0, 0.0, 1.0], [0.0; 3]),
            spec(
                ShapeSpec::Cuboid {
                    half_extents: [0.4, 0.6, 1.5],
                },
                [-3.0, 1.0, 1.5],
                [0.0, 0.0, 0.4],
            ),
            spec(
                ShapeSpec::Cylinder {
                    half_height: 1.5,
                    radius: 0.3,
                },
                [0.0, 2.0, 1.5],
                [0.0; 3],
            ),
            spec(
                ShapeSpec::Capsule {
                    half_height: 1.0,
                    radius: 0.4,
                },
                [0.0, -2.0, 1.5],
                [0.3, 0.0, 0.0],
            ),
            spec(
                ShapeSpec::ConvexHull {
                    points: cube_corners([0.5, 0.5, 0.5], [4.0, 3.0, 2.0]),
                },
                [0.0; 3],
                [0.0, 0.0, 0.7],
            ),
        ])
        .unwrap()
    }

    #[test]
    fn set_picks_closer_obstacle_and_matches_brute_force() {
        let set = ObstacleSet::from_specs(&[
            spec(ShapeSpec::Ball { radius: 1.0 }, [0.0; 3], [0.0; 3]),
            spec(ShapeSpec::Ball { radius: 1.0 }, [5.0, 0.0, 0.0], [0.0; 3]),
        ])
        .unwrap();
        assert_eq!(set.len(), 2);
        let n = set.nearest(&v(3.5, 0.0, 0.0), 0.0).unwrap();
        assert_eq!(n.index, 1);
        assert_relative_eq!(n.point, v(4.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(n.distance, 0.5, epsilon = 1e-12);
        assert_eq!(set.nearest(&v(1.5, 0.0, 0.0), 0.0).unwrap().index, 0);

        let set = five();
        for p in points(3000, 5.0, v(0.0, 0.0, 1.5)) {
            let got = set.nearest(&p, 0.0).unwrap();
            let mut want = set.get(0).nearest(&p, 0.0);
            for i in 1..set.len() {
                let c = set.get(i).nearest(&p, 0.0);
                if c.distance < want.distance {
                    want = NearestObstacle { index: i, ..c };
                }
            }
            assert_eq!(got, want, "{p:?}");
        }
    }

    #[test]
    fn empty_set_gives_none() {
        let set = ObstacleSet::from_specs(&[]).unwrap();
        assert!(set.is_empty());
        assert_eq!(set.nearest(&v(0.0, 0.0, 0.0), 0.0), None);
        assert!(ObstacleSet::default()
            .nearest(&v(1.0, 2.0, 3.0), 4.0)
            .is_none());
    }

    #[test]
    fn degenerate_hulls_and_bad_input_are_errors() {
        let hull = |points: Vec<[f64; 3]>| {
            Obstacle::from_spec(&spec(ShapeSpec::ConvexHull { points }, [0.0; 3], [0.0; 3]))
        };
        let coplanar = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.5, 0.5, 0.0],
        ];
        let colinear = vec![[0.0; 3], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0]];
        let coincident = vec![[1.0, 2.0, 3.0]; 5];
        for (name, points) in [
            ("coplanar", coplanar),
            ("colinear", colinear),
            ("coincident", coincident),
        ] {
            let err = hull(points).unwrap_err();
            assert!(err.contains("degenerate"), "{name}: {err}");
        }
        assert!(hull(vec![[0.0; 3]; 3]).is_err());
        assert!(hull(vec![
            [f64::NAN, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0]
        ])
        .is_err());

        let mesh = |vertices: Vec<[f64; 3]>, triangles: Vec<[u32; 3]>| {
            Obstacle::from_spec(&spec(
                ShapeSpec::TriMesh {
                    vertices,
                    triangles,
                },
                [0.0; 3],
                [0.0; 3],
            ))
        };
        let tri = vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
        assert!(mesh(tri.clone(), vec![]).is_err());
        assert!(mesh(tri.clone(), vec![[0, 1, 3]])
            .unwrap_err()
            .contains("out of range"));
        assert!(mesh(tri.clone(), vec![[0, 0, 1]]).is_err());
        assert!(mesh(tri, vec![[0, 1, 2]]).is_ok());

        assert!(
            Obstacle::from_spec(&spec(ShapeSpec::Ball { radius: 0.0 }, [0.0; 3], [0.0; 3]))
                .is_err()
        );
        assert!(Obstacle::from_spec(&spec(
            ShapeSpec::Ball { radius: 1.0 },
            [f64::INFINITY, 0.0, 0.0],
            [0.0; 3]
        ))
        .is_err());
        assert!(Obstacle::from_spec(&spec(
            ShapeSpec::Cylinder {
                half_height: -1.0,
                radius: 1.0
            },
            [0.0; 3],
            [0.0; 3]
        ))
        .is_err());

        let err = ObstacleSet::from_specs(&[
            spec(ShapeSpec::Ball { radius: 1.0 }, [0.0; 3], [0.0; 3]),
            spec(ShapeSpec::Ball { radius: -1.0 }, [0.0; 3], [0.0; 3]),
        ])
        .unwrap_err();
        assert!(err.starts_with("obstacle[1]"), "{err}");
    }

    #[test]
    fn non_finite_query_gives_nan_not_panic() {
        let set = five();
        for p in [v(f64::NAN, 0.0, 0.0), v(f64::INFINITY, 0.0, 0.0)] {
            let n = set.nearest(&p, 0.0).unwrap();
            assert!(n.distance.is_nan());
        }
        assert!(set
            .nearest(&v(0.0, 0.0, 0.0), f64::NAN)
            .unwrap()
            .distance
            .is_nan());
    }

    #[test]
    fn surface_points_lie_on_the_surface() {
        let set = five();
        for i in 0..set.len() {
            let o = set.get(i);
            let pts = o.surface_points(1.0, 200);
            assert_eq!(pts.len(), 200);
            for p in &pts {
                let n = o.nearest(p, 1.0);
                assert!(
                    (n.point - p).norm() < 1e-7,
                    "obstacle {i}: {p:?} is {} from the surface",
                    (n.point - p).norm()
                );
            }
        }
        let ball = obstacle(ShapeSpec::Ball { radius: 2.0 }, [1.0, 0.0, 0.0], [0.0; 3]);
        for p in ball.surface_points(0.0, 50) {
            assert_relative_eq!((p - v(1.0, 0.0, 0.0)).norm(), 2.0, epsilon = 1e-9);
        }
        assert!(ball.surface_points(0.0, 0).is_empty());
    }

    /// `cargo test --release -- --ignored --nocapture timing`
    #[test]
    #[ignore]
    fn timing() {
        use std::hint::black_box;
        use std::time::Instant;
        let queries = points(1024, 4.0, v(0.0, 0.0, 1.5));
        // The machine may be shared: report the fastest of several trials (least disturbed)
        // and the median.
        let time = |name: &str, f: &dyn Fn(&Vector3<f64>) -> f64| {
            let mut trials: Vec<f64> = (0..25)
                .map(|_| {
                    let reps = 20;
                    let start = Instant::now();
                    let mut acc = 0.0;
                    for _ in 0..reps {
                        for q in &queries {
                            acc += f(black_box(q));
                        }
                    }
                    black_box(acc);
                    start.elapsed().as_nanos() as f64 / (reps * queries.len()) as f64
                })
                .collect();
            trials.sort_by(f64::total_cmp);
            println!(
                "{name:<28} min {:7.1} ns, median {:7.1} ns / nearest",
                trials[0],
                trials[trials.len() / 2]
            );
        };
        let ball = obstacle(
            ShapeSpec::Ball { radius: 1.0 },
            [0.5, 0.0, 1.0],
            [0.1, 0.2, 0.3],
        );
        let cuboid = obstacle(
            ShapeSpec::Cuboid {
                half_extents: [1.0, 0.5, 1.5],
            },
            [0.5, 0.0, 1.0],
            [0.1, 0.2, 0.3],
        );
        let hull = obstacle(
            ShapeSpec::ConvexHull {
                points: cube_corners([1.0, 0.5, 1.5], [0.5, 0.0, 1.0]),
            },
            [0.0; 3],
            [0.1, 0.2, 0.3],
        );
        let mesh = obstacle(
            ShapeSpec::TriMesh {
                vertices: cube_corners([1.0, 0.5, 1.5], [0.5, 0.0, 1.0]),
                triangles: cube_triangles(),
            },
            [0.0; 3],
            [0.1, 0.2, 0.3],
        );
        let set = five();
        time("ball", &|q| ball.nearest(q, 0.3).distance);
        time("cuboid", &|q| cuboid.nearest(q, 0.3).distance);
        time("convex hull (8 points)", &|q| hull.nearest(q, 0.3).distance);
        time("trimesh cube (12 tris)", &|q| mesh.nearest(q, 0.3).distance);
        time("set of 5 (pruned)", &|q| {
            set.nearest(q, 0.3).unwrap().distance
        });
        time("set of 5 (brute force)", &|q| {
            (0..set.len())
                .map(|i| set.get(i).nearest(q, 0.3).distance)
                .fold(f64::INFINITY, f64::min)
        });
    }
}
