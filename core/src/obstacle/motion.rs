//! How `D_o` and its direction change in time at a fixed query point (eq. 20 needs
//! `dD_lambda/dt = dD_o/dt - lambda dn/dt`).
//!
//! The obstacle moves rigidly: a body point `x` moves at `u(x) = v + omega x (x - c)`, with `c`
//! the shape's origin. Seen from the body, the query point `p` moves at `-u(p)` and the whole
//! picture turns at `-omega`, so
//!
//! ```text
//! dD_o/dt = omega x D_o - (I - J_P) u(p)
//! ```
//!
//! where `J_P` is the Jacobian of the nearest surface point `p_o*` with respect to the query
//! point: how `p_o*` slides over the surface when the query moves. It depends on which feature
//! of the surface is nearest (`Geometry::slide` works it out per shape):
//!
//! - a flat face: `p_o*` follows the query's motion along the face (`J_P = I - n n^T`), so only
//!   the normal part of the motion changes `D_o`;
//! - a straight edge: `p_o*` follows the motion along the edge (`J_P = e e^T`);
//! - a vertex: `p_o*` stays (`J_P = 0`), so `D_o` changes with the whole motion;
//! - around a point at radius `R` (ball, capsule cap): `J_P = (R / |q|) Pi_q`, with `q` the
//!   query from the centre;
//! - around an axis at radius `R` (capsule and cylinder side, cylinder rim): along the axis as the
//!   query goes (side) or not at all (rim), around it at `R / rho` of the query's speed.
//!
//! Then `n = D_o / |D_o|` turns at `dn/dt = Pi_n (dD_o/dt) / |D_o|` (with the sign of `n` inside).
//! For a translating ball this gives `dD_lambda/dt = -v + (R + lambda) Pi_n v / |p - c|`; the
//! printed `dD_o/dt = -v` is a point obstacle's.

use parry3d_f64::math::{Rotation, Vector};
use parry3d_f64::shape::TrianglePointLocation;

use super::{face_planes, nearest_face, to_glam, Geometry, LocalProjection, Obstacle, ON_SURFACE};

/// The rates of one nearest-point query, parry-local axes.
pub(super) struct LocalRates {
    /// `d(p - p_o*)/dt` at the fixed query, m/s.
    pub offset: Vector,
    /// `d outward/dt` at the fixed query, 1/s.
    pub outward: Vector,
}

impl Obstacle {
    /// The rates at the query `q` (parry-local, m) of projection `proj`, whose outward unit
    /// vector is `outward` (local) and `sign * (q - p_o*) / |q - p_o*|` off the surface;
    /// `rotation` is the parry-local to world rotation at the time of the query.
    pub(super) fn rates_local(
        &self,
        rotation: Rotation,
        q: Vector,
        proj: &LocalProjection,
        outward: Vector,
        sign: f64,
    ) -> LocalRates {
        let to_local = rotation.inverse();
        let omega = to_local * to_glam(&self.angular_velocity);
        // The velocity of the body point at the query, local axes.
        let u = to_local * to_glam(&self.velocity) + omega.cross(q);
        let offset = q - proj.point;
        let offset_rate = omega.cross(offset) - (u - self.geometry.slide(q, proj, u));
        let gap = offset.length();
        let outward_rate = if gap > ON_SURFACE {
            (offset_rate - outward * outward.dot(offset_rate)) * (sign / gap)
        } else {
            // On the surface the outward vector is the surface normal, which turns with the body.
            omega.cross(outward)
        };
        LocalRates {
            offset: offset_rate,
            outward: outward_rate,
        }
    }
}

impl Geometry {
    /// `J_P w`: the velocity of the nearest surface point `proj.point` when the query `q` moves at
    /// `w` (parry-local, m and m/s) over a fixed shape.
    ///
    /// The feature is read off the projection itself wherever parry copies the query's
    /// coordinates into it (cuboid, cylinder), so the region is the one parry chose.
    pub(super) fn slide(&self, q: Vector, proj: &LocalProjection, w: Vector) -> Vector {
        let p = proj.point;
        match self {
            Geometry::Ball(ball) => around_point(Vector::ZERO, ball.radius, q, w),
            Geometry::Cuboid(_) => {
                // Parry clamps each coordinate (outside) or moves one onto a face (inside): the
                // coordinates it left as they were follow the query.
                let follow = |pi: f64, qi: f64, wi: f64| if pi == qi { wi } else { 0.0 };
                Vector::new(
                    follow(p.x, q.x, w.x),
                    follow(p.y, q.y, w.y),
                    follow(p.z, q.z, w.z),
                )
            }
            Geometry::Capsule(capsule) => {
                let a = capsule.segment.a;
                let b = capsule.segment.b;
                let ab = b - a;
                let along = (q - a).dot(ab);
                if along <= 0.0 {
                    around_point(a, capsule.radius, q, w)
                } else if along >= ab.length_squared() {
                    around_point(b, capsule.radius, q, w)
                } else {
                    let axis = ab.normalize();
                    axis * axis.dot(w) + around_axis(a, axis, capsule.radius, q, w)
                }
            }
            Geometry::Cylinder(cylinder) => {
                // Side: the height follows the query; caps: it is held at +-half_height.
                let axial = if p.y == q.y {
                    Vector::Y * w.y
                } else {
                    Vector::ZERO
                };
                // Caps: the radial position follows the query; side and rim: it is held at the
                // radius and only turns about the axis.
                let w_radial = Vector::new(w.x, 0.0, w.z);
                let radial = if p.x == q.x && p.z == q.z {
                    w_radial
                } else {
                    around_axis(Vector::ZERO, Vector::Y, cylinder.radius, q, w)
                };
                axial + radial
            }
            Geometry::Convex(hull) => {
                let tol = ON_SURFACE * (1.0 + hull.local_bounding_sphere().radius);
                if proj.inside {
                    // From inside, the nearest boundary point is on the nearest face's plane.
                    let (normal, _) = nearest_face(hull, q);
                    w - normal * normal.dot(w)
                } else {
                    // The faces through p_o*: one (a face), two (an edge), three or more (a
                    // vertex).
                    let active = face_planes(hull, p)
                        .filter(|(_, d)| d.abs() <= tol)
                        .map(|(n, _)| n);
                    along_all(active, w)
                }
            }
            Geometry::Mesh { mesh, .. } => slide_on_mesh(mesh, proj, w),
        }
    }
}

/// [`Geometry::slide`] on a triangle mesh: along the face, the edge or not at all (a vertex),
/// as parry located the nearest point.
fn slide_on_mesh(mesh: &parry3d_f64::shape::TriMesh, proj: &LocalProjection, w: Vector) -> Vector {
    match proj.location {
        Some((tri, location)) => {
            let triangle = mesh.triangle(tri);
            let corners = [triangle.a, triangle.b, triangle.c];
            match location {
                TrianglePointLocation::OnFace(..) => match triangle.normal() {
                    Some(n) => w - n * n.dot(w),
                    None => Vector::ZERO,
                },
                TrianglePointLocation::OnEdge(i, _) => {
                    // Parry's edge numbering: 0 = ab, 1 = bc, 2 = ac.
                    let (from, to) = match i {
                        0 => (0, 1),
                        1 => (1, 2),
                        _ => (0, 2),
                    };
                    match (corners[to] - corners[from]).try_normalize() {
                        Some(e) => e * e.dot(w),
                        None => Vector::ZERO,
                    }
                }
                TrianglePointLocation::OnVertex(_) | TrianglePointLocation::OnSolid => Vector::ZERO,
            }
        }
        None => Vector::ZERO,
    }
}

/// The slide of the point at radius `r` from `centre` nearest to `q`: it turns with the query
/// about the centre, at `r / |q - centre|` of the query's speed across the radius.
fn around_point(centre: Vector, r: f64, q: Vector, w: Vector) -> Vector {
    let d = q - centre;
    let len = d.length();
    if len <= ON_SURFACE {
        // At the centre the nearest point is a fixed choice.
        return Vector::ZERO;
    }
    let n = d / len;
    (w - n * n.dot(w)) * (r / len)
}

/// The part about the axis (through `origin`, unit `axis`) of the slide of the point at radius
/// `r` from the axis nearest to `q`: it turns with the query about the axis, at `r / rho` of the
/// query's speed around it (`rho` the query's distance from the axis).
fn around_axis(origin: Vector, axis: Vector, r: f64, q: Vector, w: Vector) -> Vector {
    let d = q - origin;
    let radial = d - axis * axis.dot(d);
    let rho = radial.length();
    if rho <= ON_SURFACE {
        return Vector::ZERO;
    }
    let n = radial / rho;
    let w_across = w - axis * axis.dot(w);
    (w_across - n * n.dot(w_across)) * (r / rho)
}

/// `w` without its components along the span of `normals` (the motion that stays in every
/// plane through the feature).
fn along_all(normals: impl Iterator<Item = Vector>, w: Vector) -> Vector {
    let mut basis = [Vector::ZERO; 3];
    let mut count = 0;
    for n in normals {
        let mut rest = n;
        for b in &basis[..count] {
            rest -= *b * b.dot(rest);
        }
        // A normal (nearly) in the span already adds no constraint (coplanar faces).
        if rest.length() > 1e-6 {
            basis[count] = rest.normalize();
            count += 1;
            if count == 3 {
                return Vector::ZERO;
            }
        }
    }
    basis[..count].iter().fold(w, |acc, b| acc - *b * b.dot(w))
}
