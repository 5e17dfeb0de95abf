//! The vector field of eqs. 7-21: curve field `Phi`, obstacle field `Psi`, and the switch `F`.
//!
//! [`VectorField`] is the pure part (curve, obstacles, parameters). [`Guidance`] is the
//! stateful step the guidance process runs at 100 Hz: it tracks the closest curve point, keeps
//! the way around the current obstacle (see [`Circulation`]) and returns a [`FieldSample`]
//! with `F`, `dF/dp` and `dF/dt`.
//!
//! Departures from the printed equations (the reasons: `docs/src/equations.md`):
//! - `Phi_T = Pi_T dr/dt(s*, t)` (eq. 13 with `dD/dt` written out).
//! - When `|Phi_T| > v_r` the curve outruns the vehicle: `eta` would be complex; the field is
//!   then `v_r Phi_T / |Phi_T|` and the sample is flagged `curve_too_fast`.
//! - Eq. 19 (`T_lambda = Pi_{D_lambda} Phi`) vanishes head-on. When an avoidance episode starts
//!   the guidance commits to a circulation axis `c` (from `T_lambda` when it is large enough, else
//!   a deterministic horizontal choice) and, for the rest of the episode, adds to `T_lambda` the
//!   least multiple of `c x n` that keeps its component along `c x n` at least
//!   `MIN_TANGENT * v_r`. Where the printed `T_lambda` already goes that way nothing changes.
//! - Eq. 20's `dD_lambda/dt` is the partial time derivative at `p` of the obstacle's own motion
//!   (translation and rotation) and of the sliding of its nearest point over the surface
//!   ([`NearestObstacle::d_lambda_rate`]), not a point obstacle's `-v`.
//! - `dF/dp` and `dF/dt` are those of the branch of eq. 8 active at the sample (same mode, same
//!   obstacle, same circulation), so they stay bounded across the switch: in closed form while
//!   following the curve (`field/jacobian.rs`), central finite differences of the branch near
//!   an obstacle.

use crate::curve::{ClosestPointTracker, Curve, CurveAt, CurvePoint};
use crate::obstacle::{NearestObstacle, ObstacleSet};
use crate::spec::{FieldSpec, GainsSpec};
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::FRAC_2_PI;

mod jacobian;

/// Which case of eq. 8 gave `F`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Mode {
    /// `F = Phi`.
    #[default]
    Follow = 0,
    /// `F` = normalised blend of `Phi` and `Psi`.
    Blend = 1,
    /// `F = Psi`.
    Avoid = 2,
}

impl Mode {
    /// The mode of a wire byte (`FieldMsg::mode`); `None` past `Avoid`.
    pub fn from_u8(x: u8) -> Option<Mode> {
        match x {
            0 => Some(Mode::Follow),
            1 => Some(Mode::Blend),
            2 => Some(Mode::Avoid),
            _ => None,
        }
    }
}

/// Smallest tangential speed fraction kept along the committed way around an obstacle.
pub const MIN_TANGENT: f64 = 0.2;

/// Field parameters (the paper's names): what the field is built and retuned from.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldParams {
    /// m/s
    v_r: f64,
    /// 1/m
    k_g: f64,
    /// 1/m
    k_g_obstacle: f64,
    /// m
    lambda: f64,
    d_in: f64,
    d_in0: f64,
    /// Finite-difference steps, m and s.
    step_p: f64,
    step_t: f64,
}

impl FieldParams {
    /// The field's parameters from the file's `[gains]` and `[field]` (checked:
    /// `crate::scenario`; also a retuned pair: `crate::tuning`).
    pub fn from_specs(gains: &GainsSpec, field: &FieldSpec) -> FieldParams {
        FieldParams {
            v_r: gains.v_r,
            k_g: gains.k_g,
            k_g_obstacle: field.k_g_obstacle.unwrap_or(gains.k_g),
            lambda: field.lambda,
            d_in: field.d_in,
            d_in0: field.d_in0,
            step_p: field.jacobian_step_p,
            step_t: field.jacobian_step_t,
        }
    }

    /// `v_r`: the speed the field asks for, m/s.
    pub fn v_r(&self) -> f64 {
        self.v_r
    }
    /// `k_g`: the curve field's convergence gain, 1/m.
    pub fn k_g(&self) -> f64 {
        self.k_g
    }
    /// The obstacle field's convergence gain, 1/m (`k_g` unless set).
    pub fn k_g_obstacle(&self) -> f64 {
        self.k_g_obstacle
    }
    /// `lambda`: the distance kept from an obstacle's surface, m.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// `d_in`: inside this distance to an obstacle (m) an approach is avoided.
    pub fn d_in(&self) -> f64 {
        self.d_in
    }
    /// `d_in0`: beyond this distance to an obstacle (m) the curve field alone applies.
    pub fn d_in0(&self) -> f64 {
        self.d_in0
    }
    /// Position step of the finite differences of `dF/dp`, m.
    pub fn step_p(&self) -> f64 {
        self.step_p
    }
    /// Time step of the finite difference of `dF/dt`, s.
    pub fn step_t(&self) -> f64 {
        self.step_t
    }
}

/// The way around the current obstacle, fixed for one avoidance episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circulation {
    /// Index of the obstacle in the set.
    pub obstacle: usize,
    /// Unit axis `c`: the vehicle goes around along `c x n`.
    pub axis: Vector3<f64>,
}

/// The curve part of a field evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveFieldEval {
    /// `Phi`, the curve field, m/s.
    pub phi: Vector3<f64>,
    /// The closest curve point used.
    pub closest: CurvePoint,
    /// `D = p - r*`.
    pub d: Vector3<f64>,
    /// `eta` of eq. 14 (0 when the curve is too fast).
    pub eta: f64,
    /// `G = 2/pi atan(k_g |D|)` of eq. 12.
    pub g: f64,
    /// `|Phi_T| > v_r`: the curve outruns the vehicle.
    pub too_fast: bool,
}

/// One full evaluation of eq. 8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldEval {
    /// `F`, m/s.
    pub f: Vector3<f64>,
    /// The case of eq. 8 that gave it.
    pub mode: Mode,
    /// The curve part.
    pub curve: CurveFieldEval,
    /// The nearest obstacle, if any.
    pub obstacle: Option<NearestObstacle>,
    /// The way around used (committed, or chosen fresh by [`VectorField::eval`]).
    pub circulation: Option<Circulation>,
}

/// What guidance publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSample {
    /// Plant time the sample is valid for, s.
    pub t: f64,
    /// `F`, m/s.
    pub f: Vector3<f64>,
    /// `dF/dp`, 1/s.
    pub df_dp: Matrix3<f64>,
    /// `dF/dt`, m/s^2.
    pub df_dt: Vector3<f64>,
    /// `D = p - r*`, m.
    pub d: Vector3<f64>,
    /// `r*`, m.
    pub r_star: Vector3<f64>,
    /// `s*`, the curve parameter of `r*`.
    pub s_star: f64,
    /// The case of eq. 8 that gave `F`.
    pub mode: Mode,
    /// Distance to the nearest obstacle surface, m (`inf` without obstacles).
    pub obs_dist: f64,
    /// `psi_d = atan2(F_y, F_x)`, rad (held when `F` is vertical).
    pub psi_field: f64,
    /// `eta G` of eq. 23 (so `V_p_dot = -eta G |z_p|` can be checked).
    pub eta_g: f64,
    /// `|Phi_T| > v_r`: the curve outruns the vehicle.
    pub curve_too_fast: bool,
}

/// Curve, obstacles and parameters: the pure part of the field.
#[derive(Debug, Clone)]
pub struct VectorField {
    curve: Curve,
    obstacles: ObstacleSet,
    params: FieldParams,
}

fn unit_or_zero(v: &Vector3<f64>) -> Vector3<f64> {
    let n = v.norm();
    if n > 1e-12 {
        v / n
    } else {
        Vector3::zeros()
    }
}

/// `Pi_x w`: `w` without its component along `x` (null-space projector of `x/|x|`).
fn reject(x: &Vector3<f64>, w: &Vector3<f64>) -> Vector3<f64> {
    let u = unit_or_zero(x);
    w - u * u.dot(w)
}

/// `eta` of eq. 14 (and of eq. 21 for `Psi`): the gain that gives `|eta S + T| = v_r`.
/// `None` when `|T| > v_r`.
fn eta(s: &Vector3<f64>, t: &Vector3<f64>, v_r: f64) -> Option<f64> {
    let st = s.dot(t);
    let disc = st * st + v_r * v_r - t.norm_squared();
    (disc >= 0.0).then(|| -st + disc.sqrt())
}

impl VectorField {
    /// The field of a curve and obstacles with its parameters.
    pub fn new(curve: Curve, obstacles: ObstacleSet, params: FieldParams) -> VectorField {
        VectorField {
            curve,
            obstacles,
            params,
        }
    }

    /// The curve followed.
    pub fn curve(&self) -> &Curve {
        &self.curve
    }

    /// The obstacles avoided.
    pub fn obstacles(&self) -> &ObstacleSet {
        &self.obstacles
    }

    /// The parameters in force.
    pub fn params(&self) -> &FieldParams {
        &self.params
    }

    /// Takes retuned parameters (`crate::tuning`); curve and obstacles stay.
    pub fn retune(&mut self, params: FieldParams) {
        self.params = params;
    }

    /// The curve field `Phi` (eqs. 11-15) at `p`, given the closest point.
    pub fn curve_field(&self, p: &Vector3<f64>, closest: CurvePoint) -> CurveFieldEval {
        let v_r = self.params.v_r;
        let d = p - closest.r;
        let dist = d.norm();
        let g = FRAC_2_PI * (self.params.k_g * dist).atan();
        let h = self.curve.direction_sign() * (1.0 - g * g).max(0.0).sqrt();
        let t_hat = unit_or_zero(&closest.dr_ds);
        // Unit by construction where D is normal to T; normalised for the ends of open curves.
        let phi_s = unit_or_zero(&(-g * unit_or_zero(&d) + h * t_hat));
        let phi_t = closest.dr_dt - t_hat * t_hat.dot(&closest.dr_dt);
        let (phi, eta_v, too_fast) = match eta(&phi_s, &phi_t, v_r) {
            Some(e) => (e * phi_s + phi_t, e, false),
            None => (v_r * unit_or_zero(&phi_t), 0.0, true),
        };
        CurveFieldEval {
            phi,
            closest,
            d,
            eta: eta_v,
            g,
            too_fast,
        }
    }

    /// The committed tangent of one avoidance episode, or a fresh deterministic choice.
    pub fn choose_circulation(&self, phi: &Vector3<f64>, obs: &NearestObstacle) -> Circulation {
        let n = obs.outward;
        let t_lambda = reject(&n, phi);
        let tangent = if t_lambda.norm() > MIN_TANGENT * self.params.v_r {
            t_lambda.normalize()
        } else {
            // Head-on: go around horizontally, counter-clockwise seen from above; straight
            // above or below an obstacle, along world x.
            let side = Vector3::z().cross(&n);
            if side.norm() > 0.1 {
                side.normalize()
            } else {
                reject(&n, &Vector3::x()).normalize()
            }
        };
        Circulation {
            obstacle: obs.index,
            axis: n.cross(&tangent).normalize(),
        }
    }

    /// The obstacle field `Psi` (eqs. 17-21) at `p` given `Phi` there.
    pub fn obstacle_field(
        &self,
        phi: &Vector3<f64>,
        obs: &NearestObstacle,
        circulation: Option<&Circulation>,
    ) -> Vector3<f64> {
        let v_r = self.params.v_r;
        let lambda = self.params.lambda;
        let n = obs.outward;
        let d_lambda = obs.d_lambda(lambda);
        let mut t_lambda = reject(&n, phi);
        if let Some(c) = circulation.filter(|c| c.obstacle == obs.index) {
            let along = c.axis.cross(&n);
            if along.norm() > 1e-3 {
                let along = along.normalize();
                let deficit = MIN_TANGENT * v_r - t_lambda.dot(&along);
                if deficit > 0.0 {
                    t_lambda += deficit * along;
                }
            }
        }
        let t_hat = unit_or_zero(&t_lambda);
        let g = FRAC_2_PI * (self.params.k_g_obstacle * d_lambda.norm()).atan();
        let h = (1.0 - g * g).max(0.0).sqrt();
        let psi_s = unit_or_zero(&(-g * unit_or_zero(&d_lambda) + h * t_hat));
        // Eq. 20 with the partial time derivative of D_lambda at p: the obstacle's motion and
        // the sliding of its nearest point (`obstacle/motion.rs`).
        let psi_t = -reject(&t_hat, &obs.d_lambda_rate(lambda));
        match eta(&psi_s, &psi_t, v_r) {
            Some(e) => e * psi_s + psi_t,
            None => v_r * unit_or_zero(&psi_t),
        }
    }

    /// Which case of eq. 8 applies (in the printed order).
    pub fn mode_at(&self, phi: &Vector3<f64>, obs: Option<&NearestObstacle>) -> Mode {
        let Some(obs) = obs else {
            return Mode::Follow;
        };
        let along = obs.outward.dot(phi);
        if along < 0.0 && obs.distance < self.params.d_in {
            Mode::Avoid
        } else if along >= 0.0 || obs.distance > self.params.d_in0 {
            Mode::Follow
        } else {
            Mode::Blend
        }
    }

    /// `F` of eq. 8 for a given mode (the switch itself is [`Self::mode_at`]).
    pub fn combine(
        &self,
        mode: Mode,
        phi: &Vector3<f64>,
        obs: Option<&NearestObstacle>,
        circulation: Option<&Circulation>,
    ) -> Vector3<f64> {
        let Some(obs) = obs else {
            return *phi;
        };
        match mode {
            Mode::Follow => *phi,
            Mode::Avoid => self.obstacle_field(phi, obs, circulation),
            Mode::Blend => {
                let psi = self.obstacle_field(phi, obs, circulation);
                let theta = ((obs.distance - self.params.d_in)
                    / (self.params.d_in0 - self.params.d_in))
                    .clamp(0.0, 1.0);
                let mix = theta * phi + (1.0 - theta) * psi;
                let n = mix.norm();
                if n > 1e-9 {
                    self.params.v_r * mix / n
                } else {
                    psi
                }
            }
        }
    }

    /// Full evaluation at `(p, t)` with a known closest curve point; `forced` fixes the mode
    /// and `obstacle` the obstacle (for derivatives of one branch).
    pub fn eval_with(
        &self,
        p: &Vector3<f64>,
        t: f64,
        closest: CurvePoint,
        circulation: Option<&Circulation>,
        forced: Option<(Mode, Option<usize>)>,
    ) -> FieldEval {
        let curve = self.curve_field(p, closest);
        let obstacle = match forced {
            Some((_, Some(i))) => {
                let mut o = self.obstacles.get(i).nearest(p, t);
                o.index = i;
                Some(o)
            }
            Some((_, None)) => None,
            None => self.obstacles.nearest(p, t),
        };
        let mode = match forced {
            Some((m, _)) => m,
            None => self.mode_at(&curve.phi, obstacle.as_ref()),
        };
        let f = self.combine(mode, &curve.phi, obstacle.as_ref(), circulation);
        FieldEval {
            f,
            mode,
            curve,
            obstacle,
            circulation: circulation.copied(),
        }
    }

    /// Stateless evaluation at `(p, t)`: global closest point, fresh circulation choice.
    pub fn eval(&self, p: &Vector3<f64>, t: f64) -> FieldEval {
        self.eval_from(p, t, self.curve.closest_global(p, t))
    }

    /// [`VectorField::eval`] with the global closest curve point already found (by
    /// [`Curve::closest_global_each`] for many points at one time).
    pub fn eval_from(&self, p: &Vector3<f64>, t: f64, closest: CurvePoint) -> FieldEval {
        let first = self.eval_with(p, t, closest, None, None);
        match (first.mode, first.obstacle) {
            (Mode::Follow, _) | (_, None) => first,
            (_, Some(obs)) => {
                let c = self.choose_circulation(&first.curve.phi, &obs);
                self.eval_with(p, t, closest, Some(&c), Some((first.mode, Some(obs.index))))
            }
        }
    }

    /// `dF/dp` and `dF/dt` of the branch active in `center`: in closed form when following the
    /// curve, else (and where the closed form does not hold) by
    /// [`Self::derivatives_by_differences`].
    pub fn derivatives(
        &self,
        p: &Vector3<f64>,
        t: f64,
        center: &FieldEval,
        circulation: Option<&Circulation>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        if center.mode == Mode::Follow {
            if let Some(d) =
                jacobian::curve_field_derivatives(&self.curve, &self.params, p, t, &center.curve)
            {
                return d;
            }
        }
        self.derivatives_by_differences(p, t, center, circulation)
    }

    /// `dF/dp` and `dF/dt` of the branch active in `center` by central differences (steps
    /// `field.jacobian_step_p` and `field.jacobian_step_t`).
    pub fn derivatives_by_differences(
        &self,
        p: &Vector3<f64>,
        t: f64,
        center: &FieldEval,
        circulation: Option<&Circulation>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let hp = self.params.step_p;
        let ht = self.params.step_t;
        let forced = Some((center.mode, center.obstacle.map(|o| o.index)));
        let s0 = center.curve.closest.s;
        // The six searches at `t` share the curve fixed at `t` (`Curve::at_time`) and start
        // where the centre's search ended (`center` was evaluated at `t`): the same bits as six
        // `Curve::refine` calls, for less than half the tape evaluations.
        let at = |c: &mut CurveAt<'_>, q: &Vector3<f64>, tq: f64| {
            let closest = c.refine(q, s0);
            self.eval_with(q, tq, closest, circulation, forced).f
        };
        let mut jac = Matrix3::zeros();
        self.curve.at_time(t, |c| {
            c.start_from(&center.curve.closest);
            for i in 0..3 {
                let mut dp = Vector3::zeros();
                dp[i] = hp;
                let col = (at(c, &(p + dp), t) - at(c, &(p - dp), t)) / (2.0 * hp);
                jac.set_column(i, &col);
            }
        });
        let (t_plus, t_minus) = (t + ht, t - ht);
        let f_plus = self.curve.at_time(t_plus, |c| at(c, p, t_plus));
        let f_minus = self.curve.at_time(t_minus, |c| at(c, p, t_minus));
        let df_dt = (f_plus - f_minus) / (2.0 * ht);
        (jac, df_dt)
    }
}

/// The guidance step: field, derivatives and the state that makes them cheap and decisive.
#[derive(Debug, Clone)]
pub struct Guidance {
    field: VectorField,
    tracker: ClosestPointTracker,
    circulation: Option<Circulation>,
    psi_field: f64,
}

impl Guidance {
    /// The guidance step of `field`, with no point tracked and no circulation.
    pub fn new(field: VectorField) -> Guidance {
        Guidance {
            field,
            tracker: ClosestPointTracker::new(),
            circulation: None,
            psi_field: 0.0,
        }
    }

    /// The way around the current obstacle, if avoiding one.
    pub fn circulation(&self) -> Option<&Circulation> {
        self.circulation.as_ref()
    }

    /// The field it steps.
    pub fn field(&self) -> &VectorField {
        &self.field
    }

    /// Takes retuned field parameters (`crate::tuning`), keeping the tracker and the
    /// circulation.
    pub fn retune(&mut self, params: FieldParams) {
        self.field.retune(params);
    }

    /// One guidance step at the vehicle position `p` and plant time `t`.
    pub fn step(&mut self, p: &Vector3<f64>, t: f64) -> FieldSample {
        let closest = self.tracker.closest(&self.field.curve, p, t);
        let mut eval = self
            .field
            .eval_with(p, t, closest, self.circulation.as_ref(), None);
        match (eval.mode, eval.obstacle) {
            (Mode::Follow, _) | (_, None) => self.circulation = None,
            (_, Some(obs)) => {
                if self.circulation.map(|c| c.obstacle) != Some(obs.index) {
                    self.circulation = Some(self.field.choose_circulation(&eval.curve.phi, &obs));
                    eval = self.field.eval_with(
                        p,
                        t,
                        closest,
                        self.circulation.as_ref(),
                        Some((eval.mode, Some(obs.index))),
                    );
                }
            }
        }
        let (df_dp, df_dt) = self
            .field
            .derivatives(p, t, &eval, self.circulation.as_ref());
        let horizontal = eval.f.xy().norm();
        if horizontal > 1e-3 * self.field.params.v_r {
            self.psi_field = eval.f.y.atan2(eval.f.x);
        }
        FieldSample {
            t,
            f: eval.f,
            df_dp,
            df_dt,
            d: eval.curve.d,
            r_star: eval.curve.closest.r,
            s_star: eval.curve.closest.s,
            mode: eval.mode,
            obs_dist: eval.obstacle.map_or(f64::INFINITY, |o| o.distance),
            psi_field: self.psi_field,
            eta_g: eval.curve.eta * eval.curve.g,
            curve_too_fast: eval.curve.too_fast,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{CurveSpec, Direction, ObstacleSpec, ShapeSpec};
    use approx::assert_relative_eq;
    use std::f64::consts::TAU;

    fn params(v_r: f64, k_g: f64) -> FieldParams {
        FieldParams {
            v_r,
            k_g,
            k_g_obstacle: k_g,
            lambda: 0.6,
            d_in: 0.8,
            d_in0: 1.2,
            step_p: 1e-5,
            step_t: 1e-5,
        }
    }

    fn curve(x: &str, y: &str, z: &str, range: (f64, f64), closed: bool) -> Curve {
        Curve::from_spec(&CurveSpec {
            x: x.into(),
            y: y.into(),
            z: z.into(),
            s_min: range.0,
            s_max: range.1,
            closed,
            direction: Direction::Increasing,
            samples: 128,
        })
        .unwrap()
    }

    fn paper_field() -> VectorField {
        VectorField {
            curve: curve(
                "2*sin(0.5*t) + 0.05*(10*cos(s))^2",
                "10*cos(s)",
                "10*sin(s)",
                (0.0, std::f64::consts::TAU),
                true,
            ),
            obstacles: ObstacleSet::default(),
            params: params(2.0, 15.0),
        }
    }

    fn ball(at: [f64; 3], radius: f64) -> ObstacleSpec {
        ObstacleSpec {
            shape: ShapeSpec::Ball { radius },
            position: at,
            rotation: [0.0; 3],
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
        }
    }

    /// Deterministic pseudo-random points (no dependency for a handful of samples).
    fn points(n: usize, scale: f64) -> Vec<(Vector3<f64>, f64)> {
        let mut next = crate::testing::uniform();
        (0..n)
            .map(|_| {
                (
                    Vector3::new(next(), next(), next()) * scale,
                    (next() + 1.0) * 50.0,
                )
            })
            .collect()
    }

    #[test]
    fn curve_field_has_norm_v_r_everywhere_it_is_defined() {
        let vf = paper_field();
        for (p, t) in points(500, 25.0) {
            let e = vf.eval(&p, t);
            assert!(!e.curve.too_fast);
            assert_relative_eq!(e.curve.phi.norm(), 2.0, epsilon = 1e-9);
            assert_eq!(e.mode, Mode::Follow);
        }
    }

    #[test]
    fn composite_field_has_norm_v_r_in_every_mode() {
        let mut vf = paper_field();
        // Obstacles on the curve at s = 0 and s = pi/2 (t = 0).
        vf.obstacles =
            ObstacleSet::from_specs(&[ball([5.0, 10.0, 0.0], 0.5), ball([0.0, 0.0, 10.0], 0.3)])
                .unwrap();
        let mut seen = [0usize; 3];
        for (dp, _) in points(4000, 2.0) {
            for centre in [Vector3::new(5.0, 10.0, 0.0), Vector3::new(0.0, 0.0, 10.0)] {
                let e = vf.eval(&(centre + dp), 0.0);
                seen[e.mode as usize] += 1;
                assert_relative_eq!(e.f.norm(), 2.0, epsilon = 1e-9);
            }
        }
        assert!(
            seen.iter().all(|&n| n > 50),
            "every mode exercised: {seen:?}"
        );
    }

    #[test]
    fn curve_too_fast_is_flagged_not_complex() {
        let vf = VectorField {
            curve: curve("s", "5*t", "0", (-100.0, 100.0), false),
            obstacles: ObstacleSet::default(),
            params: params(2.0, 1.0),
        };
        let e = vf.eval(&Vector3::new(0.0, 1.0, 0.0), 0.0);
        assert!(e.curve.too_fast);
        assert!(e.f.iter().all(|x| x.is_finite()));
        assert_relative_eq!(e.f, Vector3::new(0.0, 2.0, 0.0), epsilon = 1e-9);
    }

    /// Eq. 23 on a static curve: along `p_dot = F`, `V_p = |D|^2/2` decreases at `-eta G |D|`.
    #[test]
    fn v_p_decreases_along_the_static_field_at_the_rate_of_eq_23() {
        let vf = VectorField {
            curve: curve(
                "5*cos(s)",
                "2*sin(s)",
                "cos(4*s) + 2",
                (0.0, std::f64::consts::TAU),
                true,
            ),
            obstacles: ObstacleSet::default(),
            params: params(0.5, 8.0),
        };
        let mut p = Vector3::new(8.0, -2.5, 3.0);
        let dt = 1e-3;
        let v_p = |p: &Vector3<f64>| 0.5 * vf.eval(p, 0.0).curve.d.norm_squared();
        for _ in 0..2000 {
            let e = vf.eval(&p, 0.0);
            let predicted = -e.curve.eta * e.curve.g * e.curve.d.norm();
            // Midpoint step so the finite difference is second-order accurate.
            let mid = p + 0.5 * dt * e.f;
            let next = p + dt * vf.eval(&mid, 0.0).f;
            let rate = (v_p(&next) - v_p(&p)) / dt;
            assert!(rate < 0.0, "V_p must decrease, rate = {rate}");
            assert_relative_eq!(rate, predicted, epsilon = 2e-3 * predicted.abs().max(1e-3));
            p = next;
        }
    }

    /// Closed form for a straight line r(s, t) = (s, sin t, 0): with rho the distance to the
    /// line and u = D / rho, Phi = v_r (-G u + H e_x) + (0, cos t, 0) feed-forward via eta.
    #[test]
    fn jacobian_matches_the_closed_form_on_a_moving_line() {
        let v_r = 2.0;
        let k_g = 1.5;
        let vf = VectorField {
            curve: curve("s", "sin(t)", "0", (-100.0, 100.0), false),
            obstacles: ObstacleSet::default(),
            params: params(v_r, k_g),
        };
        let phi = |p: &Vector3<f64>, t: f64| -> Vector3<f64> {
            let d = Vector3::new(0.0, p.y - t.sin(), p.z);
            let rho = d.norm();
            let g = FRAC_2_PI * (k_g * rho).atan();
            let h = (1.0 - g * g).sqrt();
            let s = -g * d / rho + h * Vector3::x();
            let ft = Vector3::new(0.0, t.cos(), 0.0);
            let st = s.dot(&ft);
            let eta = -st + (st * st + v_r * v_r - ft.norm_squared()).sqrt();
            eta * s + ft
        };
        for (p, t) in [
            (Vector3::new(1.0, 0.7, -0.4), 0.3),
            (Vector3::new(-3.0, -2.0, 1.5), 2.0),
        ] {
            let e = vf.eval(&p, t);
            assert_relative_eq!(e.f, phi(&p, t), epsilon = 1e-9);
            let (jac, df_dt) = vf.derivatives(&p, t, &e, None);
            // Independent reference: five-point differences of the closed form (error about
            // 1e-12 at this step; the field's own closed form has no truncation error).
            let h = 1e-4;
            for i in 0..3 {
                let mut dp = Vector3::zeros();
                dp[i] = h;
                let col = (-phi(&(p + 2.0 * dp), t) + 8.0 * phi(&(p + dp), t)
                    - 8.0 * phi(&(p - dp), t)
                    + phi(&(p - 2.0 * dp), t))
                    / (12.0 * h);
                assert_relative_eq!(jac.column(i).into_owned(), col, epsilon = 1e-9);
            }
            let dt_ref = (-phi(&p, t + 2.0 * h) + 8.0 * phi(&p, t + h) - 8.0 * phi(&p, t - h)
                + phi(&p, t - 2.0 * h))
                / (12.0 * h);
            assert_relative_eq!(df_dt, dt_ref, epsilon = 1e-9);
        }
    }

    /// The closed form (`field/jacobian.rs`) against central differences of the same branch,
    /// on a moving closed curve, a decreasing one, an open one (with points beyond its ends,
    /// where `s*` is pinned) and a curve that outruns the vehicle (`Phi = v_r Phi_T/|Phi_T|`).
    #[test]
    fn closed_form_jacobian_matches_central_differences_of_the_branch() {
        let mut fast = paper_field();
        fast.curve = curve("10*cos(s)", "10*sin(s)", "3*t", (0.0, TAU), true);
        let mut decreasing = paper_field();
        decreasing.curve = Curve::from_spec(&CurveSpec {
            x: "10*cos(s)".into(),
            y: "4*sin(s) + sin(0.3*t)".into(),
            z: "0.5*t".into(),
            s_min: 0.0,
            s_max: TAU,
            closed: true,
            direction: Direction::Decreasing,
            samples: 128,
        })
        .unwrap();
        let mut open = paper_field();
        open.curve = curve("s", "0.1*s^2 + sin(t)", "cos(0.2*t)*s", (-5.0, 5.0), false);
        let (mut checked, mut too_fast) = ([0usize; 4], 0);
        for (n, vf) in [&paper_field(), &decreasing, &open, &fast]
            .into_iter()
            .enumerate()
        {
            for (p, t) in points(300, 12.0) {
                // Near the fast curve (a circle rising at 3 m/s), where it outruns the vehicle.
                let p = if n == 3 {
                    let rim = 10.0 + 1e-3 * p.y;
                    Vector3::new(rim * p.x.cos(), rim * p.x.sin(), 3.0 * t + 1e-3 * p.z)
                } else {
                    p
                };
                let e = vf.eval(&p, t);
                let Some((jac, df_dt)) =
                    jacobian::curve_field_derivatives(&vf.curve, &vf.params, &p, t, &e.curve)
                else {
                    continue;
                };
                assert_eq!(vf.derivatives(&p, t, &e, None), (jac, df_dt));
                let (jac_fd, df_dt_fd) = vf.derivatives_by_differences(&p, t, &e, None);
                let scale = 1.0 + jac_fd.norm();
                assert!(
                    (jac - jac_fd).norm() <= 1e-7 * scale,
                    "curve {n}, p = {p}, t = {t}: {jac} against {jac_fd}"
                );
                assert!(
                    (df_dt - df_dt_fd).norm() <= 1e-7 * (1.0 + df_dt_fd.norm()),
                    "curve {n}, p = {p}, t = {t}: {df_dt} against {df_dt_fd}"
                );
                checked[n] += 1;
                too_fast += usize::from(e.curve.too_fast);
            }
        }
        // Almost every point has the closed form (the rest: at or past a focal point).
        assert!(checked.iter().all(|&c| c >= 250), "{checked:?}");
        assert!(
            too_fast >= 50,
            "{too_fast} points where the curve outruns the vehicle"
        );
    }

    #[test]
    fn switch_follows_eq_8_in_the_printed_order() {
        let vf = paper_field();
        let obs = |distance: f64| NearestObstacle {
            index: 0,
            point: Vector3::zeros(),
            distance,
            inside: false,
            outward: Vector3::x(),
            d_o_rate: Vector3::zeros(),
            outward_rate: Vector3::zeros(),
        };
        let toward = Vector3::new(-1.0, 0.0, 0.0);
        let away = Vector3::new(1.0, 0.0, 0.0);
        assert_eq!(vf.mode_at(&toward, Some(&obs(0.7))), Mode::Avoid);
        assert_eq!(vf.mode_at(&toward, Some(&obs(1.0))), Mode::Blend);
        assert_eq!(vf.mode_at(&toward, Some(&obs(1.3))), Mode::Follow);
        assert_eq!(vf.mode_at(&away, Some(&obs(0.7))), Mode::Follow);
        // Boundaries: |D_o| = D_in is not < D_in, so the blend (Theta = 0, F = Psi) applies.
        assert_eq!(vf.mode_at(&toward, Some(&obs(0.8))), Mode::Blend);
        assert_eq!(vf.mode_at(&toward, None), Mode::Follow);
    }

    /// The head-on case of eq. 19 (`docs/src/equations.md`): an obstacle centred on a straight path.
    /// The kinematic vehicle `p_dot = F` must go around and carry on, not stall.
    #[test]
    fn head_on_obstacle_is_passed_without_stalling() {
        let field = VectorField {
            curve: curve("s", "0", "2", (-50.0, 50.0), false),
            obstacles: ObstacleSet::from_specs(&[ball([5.0, 0.0, 2.0], 0.3)]).unwrap(),
            params: params(0.5, 8.0),
        };
        let mut guidance = Guidance::new(field);
        let mut p = Vector3::new(0.0, 0.0, 2.0);
        let dt = 0.01;
        let mut min_clearance = f64::INFINITY;
        let mut t = 0.0;
        while p.x < 8.0 {
            let s = guidance.step(&p, t);
            assert_relative_eq!(s.f.norm(), 0.5, epsilon = 1e-9);
            min_clearance = min_clearance.min(s.obs_dist);
            p += dt * s.f;
            t += dt;
            assert!(t < 40.0, "stalled at {p:?} after {t} s");
        }
        assert!(min_clearance > 0.3, "clearance {min_clearance}");
        // Back on the path after the obstacle.
        for _ in 0..3000 {
            let s = guidance.step(&p, t);
            p += dt * s.f;
            t += dt;
        }
        assert!(guidance.field.eval(&p, t).curve.d.norm() < 0.01);
    }

    #[test]
    fn jacobian_stays_bounded_across_the_switch() {
        let mut vf = paper_field();
        vf.obstacles = ObstacleSet::from_specs(&[ball([5.0, 10.0, 0.0], 0.5)]).unwrap();
        // Walk through the switching surfaces; every derivative is of one smooth branch.
        for i in 0..400 {
            let p = Vector3::new(5.0 - 1.8 + i as f64 * 0.009, 10.0 + 0.05, 0.02);
            let e = vf.eval(&p, 0.0);
            let (jac, df_dt) = vf.derivatives(&p, 0.0, &e, e.circulation.as_ref());
            assert!(
                jac.norm() < 1e3 && df_dt.norm() < 1e3,
                "at {p:?}: {jac} {df_dt}"
            );
        }
    }
}
