//! The vector field of eqs. 7-21: curve field `Phi`, obstacle field `Psi`, and the switch `F`.
//!
//! [`VectorField`] is the pure part (curve, obstacles, parameters). [`Guidance`] is the
//! stateful step the guidance process runs at 100 Hz: it tracks the closest curve point, keeps
//! the way around the current obstacle (see [`Circulation`]) and returns a [`FieldSample`]
//! with `F`, `dF/dp` and `dF/dt`.
//!
//! Deviations from the printed equations, each for a reason given in `paper-notes.md`:
//! - `Phi_T = Pi_T dr/dt(s*, t)` (eq. 13 with `dD/dt` written out).
//! - When `|Phi_T| > v_r` the curve outruns the vehicle: `eta` would be complex; the field is
//!   then `v_r Phi_T / |Phi_T|` and the sample is flagged `curve_too_fast`.
//! - Eq. 19 (`T_lambda = Pi_{D_lambda} Phi`) vanishes head-on. When an avoidance episode starts
//!   the guidance commits to a circulation axis `c` (from `T_lambda` when it is large enough, else
//!   a deterministic horizontal choice) and, for the rest of the episode, adds to `T_lambda` the
//!   least multiple of `c x n` that keeps its component along `c x n` at least
//!   `MIN_TANGENT * v_r`. Where the printed `T_lambda` already goes that way nothing changes.
//! - `dF/dp` and `dF/dt` are central finite differences of the branch of eq. 8 active at the
//!   sample (same mode, same obstacle, same circulation), so they stay bounded across the switch.

use crate::curve::{ClosestPointTracker, Curve, CurvePoint};
use crate::obstacle::{NearestObstacle, ObstacleSet};
use crate::scenario::Scenario;
use nalgebra::{Matrix3, Vector3};
use std::f64::consts::FRAC_2_PI;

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

/// Field parameters (the paper's names).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldParams {
    /// m/s
    pub v_r: f64,
    /// 1/m
    pub k_g: f64,
    /// 1/m
    pub k_g_obstacle: f64,
    /// m
    pub lambda: f64,
    pub d_in: f64,
    pub d_in0: f64,
    /// Finite-difference steps, m and s.
    pub step_p: f64,
    pub step_t: f64,
}

/// The way around the current obstacle, fixed for one avoidance episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circulation {
    pub obstacle: usize,
    /// Unit axis `c`: the vehicle goes around along `c x n`.
    pub axis: Vector3<f64>,
}

/// The curve part of a field evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveFieldEval {
    pub phi: Vector3<f64>,
    pub closest: CurvePoint,
    /// `D = p - r*`.
    pub d: Vector3<f64>,
    pub eta: f64,
    pub g: f64,
    pub too_fast: bool,
}

/// One full evaluation of eq. 8.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldEval {
    pub f: Vector3<f64>,
    pub mode: Mode,
    pub curve: CurveFieldEval,
    pub obstacle: Option<NearestObstacle>,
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
    pub s_star: f64,
    pub mode: Mode,
    /// Distance to the nearest obstacle surface, m (`inf` without obstacles).
    pub obs_dist: f64,
    /// `psi_d = atan2(F_y, F_x)`, rad (held when `F` is vertical).
    pub psi_field: f64,
    /// `eta G` of eq. 23 (so `V_p_dot = -eta G |z_p|` can be checked).
    pub eta_g: f64,
    pub curve_too_fast: bool,
}

/// Curve, obstacles and parameters: the pure part of the field.
#[derive(Debug, Clone)]
pub struct VectorField {
    pub curve: Curve,
    pub obstacles: ObstacleSet,
    pub params: FieldParams,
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
    pub fn from_scenario(sc: &Scenario) -> Result<VectorField, String> {
        Ok(VectorField {
            curve: Curve::from_spec(&sc.curve)?,
            obstacles: ObstacleSet::from_specs(&sc.obstacles)?,
            params: FieldParams {
                v_r: sc.gains.v_r,
                k_g: sc.gains.k_g,
                k_g_obstacle: sc.field.k_g_obstacle.unwrap_or(sc.gains.k_g),
                lambda: sc.field.lambda,
                d_in: sc.field.d_in,
                d_in0: sc.field.d_in0,
                step_p: sc.field.jacobian_step_p,
                step_t: sc.field.jacobian_step_t,
            },
        })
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
        // D_lambda = D_o - lambda n = (|D_o| - lambda) n (eq. 18).
        let d_lambda = (obs.distance - lambda) * n;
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
        // dD_o/dt = -v_obs for a translating obstacle; dD_lambda/dt through n (eq. 18).
        let dd_o = -obs.velocity;
        let dd_lambda = if obs.distance > 1e-9 {
            dd_o - (lambda / obs.distance) * reject(&n, &dd_o)
        } else {
            dd_o
        };
        let psi_t = -reject(&t_hat, &dd_lambda);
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
                let theta = ((obs.distance - self.params.d_in) / (self.params.d_in0 - self.params.d_in))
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
        }
    }

    /// Stateless evaluation at `(p, t)`: global closest point, fresh circulation choice.
    pub fn eval(&self, p: &Vector3<f64>, t: f64) -> FieldEval {
        let closest = self.curve.closest_global(p, t);
        let first = self.eval_with(p, t, closest, None, None);
        match (first.mode, first.obstacle) {
            (Mode::Follow, _) | (_, None) => first,
            (_, Some(obs)) => {
                let c = self.choose_circulation(&first.curve.phi, &obs);
                self.eval_with(p, t, closest, Some(&c), Some((first.mode, Some(obs.index))))
            }
        }
    }

    /// `dF/dp` and `dF/dt` of the branch active in `center` by central differences.
    pub fn derivatives(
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
        let at = |q: &Vector3<f64>, tq: f64| {
            let closest = self.curve.refine(q, tq, s0);
            self.eval_with(q, tq, closest, circulation, forced).f
        };
        let mut jac = Matrix3::zeros();
        for i in 0..3 {
            let mut dp = Vector3::zeros();
            dp[i] = hp;
            let col = (at(&(p + dp), t) - at(&(p - dp), t)) / (2.0 * hp);
            jac.set_column(i, &col);
        }
        let df_dt = (at(p, t + ht) - at(p, t - ht)) / (2.0 * ht);
        (jac, df_dt)
    }
}

/// The guidance step: field, derivatives and the state that makes them cheap and decisive.
#[derive(Debug, Clone)]
pub struct Guidance {
    pub field: VectorField,
    tracker: ClosestPointTracker,
    circulation: Option<Circulation>,
    psi_field: f64,
}

impl Guidance {
    pub fn new(field: VectorField) -> Guidance {
        Guidance {
            field,
            tracker: ClosestPointTracker::new(),
            circulation: None,
            psi_field: 0.0,
        }
    }

    pub fn circulation(&self) -> Option<&Circulation> {
        self.circulation.as_ref()
    }

    /// One guidance step at the vehicle position `p` and plant time `t`.
    pub fn step(&mut self, p: &Vector3<f64>, t: f64) -> FieldSample {
        let closest = self.tracker.closest(&self.field.curve, p, t);
        let mut eval = self.field.eval_with(p, t, closest, self.circulation.as_ref(), None);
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
        let (df_dp, df_dt) = self.field.derivatives(p, t, &eval, self.circulation.as_ref());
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
