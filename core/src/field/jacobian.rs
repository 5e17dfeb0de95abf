//! `dF/dp` and `dF/dt` of the curve field (`Mode::Follow`) in closed form.
//!
//! The chain rule through the closest point `s*(p, t)`, whose derivatives come from its
//! condition `g(s*, p, t) = (r - p).r_s = 0` (implicit function theorem):
//! `ds*/dp = r_s / g_s` and `ds*/dt = -g_t / g_s`, with `g_s = |r_s|^2 - D.r_ss` and
//! `g_t = r_t.r_s - D.r_st`. Everything else in eqs. 11-15 is a smooth function of `D`, `r_s`
//! and `r_t` at `s*`, each differentiated here as the field computes it (`unit_or_zero`, the
//! normalisation of `Phi_S`, `eta`, the too-fast branch). Derivatives are carried as 3x4
//! matrices: columns x, y, z, t.
//!
//! Against central differences of the same branch (`VectorField::derivatives_by_differences`)
//! this has no truncation error (theirs is about `h^2` times the field's third derivative) and
//! costs one tape evaluation (`d2r/dt2`) instead of eight closest-point searches.

use super::{CurveFieldEval, FieldParams};
use crate::curve::Curve;
use nalgebra::{Matrix3, Matrix3x4, RowVector4, Vector3};
use std::f64::consts::FRAC_2_PI;

/// Below this a norm is zero for the field (`unit_or_zero`'s threshold).
const TINY: f64 = 1e-12;

/// `d(x/|x|) = (I - x^ x^T)/|x| dx` for `|x| > TINY`.
fn d_unit(x: &Vector3<f64>, dx: &Matrix3x4<f64>) -> Matrix3x4<f64> {
    let n = x.norm();
    let u = x / n;
    (Matrix3::identity() - u * u.transpose()) * dx / n
}

/// A 3x4 derivative whose only non-zero column is the time column.
fn in_time(v: &Vector3<f64>) -> Matrix3x4<f64> {
    let mut m = Matrix3x4::zeros();
    m.set_column(3, v);
    m
}

/// `(dPhi/dp, dPhi/dt)` at the sample `center` (evaluated at `p`, time `t`), or `None` where
/// the closed form does not hold and the caller differences instead: at or past a focal point
/// of the curve (`g_s <= 0`, where `s*` jumps), where `dr/ds`, `Phi_S` or `|Phi_T|` vanish, where
/// `G` reaches 1, or where `eta`'s discriminant is zero.
pub(super) fn curve_field_derivatives(
    curve: &Curve,
    params: &FieldParams,
    p: &Vector3<f64>,
    t: f64,
    center: &CurveFieldEval,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let c = &center.closest;
    let d = p - c.r;
    let (r_s, r_ss, r_t, r_st) = (c.dr_ds, c.d2r_ds2, c.dr_dt, c.d2r_dsdt);
    let r_tt = curve.d2r_dt2(c.s, t);

    // s*(p, t); pinned at an end of an open curve, where the search clamps it.
    let g_s = r_s.norm_squared() - d.dot(&r_ss);
    if !(g_s > 0.0 && g_s.is_finite()) {
        return None;
    }
    let (s_min, s_max) = curve.s_range();
    let pinned = !curve.is_closed() && (c.s <= s_min || c.s >= s_max);
    let ds = if pinned {
        RowVector4::zeros()
    } else {
        let g_t = r_t.dot(&r_s) - d.dot(&r_st);
        RowVector4::new(r_s.x, r_s.y, r_s.z, -g_t) / g_s
    };
    let mut d_d = -(r_s * ds) - in_time(&r_t);
    for i in 0..3 {
        d_d[(i, i)] += 1.0;
    }
    let d_rs = r_ss * ds + in_time(&r_st);
    let d_rt = r_st * ds + in_time(&r_tt);

    // w = G D/|D|, G = 2/pi atan(k_g |D|): dw/dD = a I + (G' - a) u u^T, a = G/|D| (-> G' at 0).
    let k = params.k_g;
    let rho = d.norm();
    let g = FRAC_2_PI * (k * rho).atan();
    let g_rho = FRAC_2_PI * k / (1.0 + (k * rho) * (k * rho));
    let (u, a) = if rho > TINY {
        (d / rho, g / rho)
    } else {
        (Vector3::zeros(), g_rho)
    };
    let d_w = (Matrix3::identity() * a + u * u.transpose() * (g_rho - a)) * d_d;
    let d_g = u.transpose() * d_d * g_rho;

    // H = sign sqrt(1 - G^2).
    let one_minus = 1.0 - g * g;
    if one_minus.is_nan() || one_minus <= 0.0 {
        return None;
    }
    let h = curve.direction_sign() * one_minus.sqrt();
    let d_h = d_g * (-curve.direction_sign() * g / one_minus.sqrt());

    if r_s.norm() <= TINY {
        return None;
    }
    let t_hat = r_s.normalize();
    let d_t_hat = d_unit(&r_s, &d_rs);

    // Phi_S = unit(-w + H t^).
    let w = u * g;
    let x = -w + t_hat * h;
    if x.norm() <= TINY {
        return None;
    }
    let phi_s = x.normalize();
    let d_phi_s = d_unit(&x, &(-d_w + t_hat * d_h + d_t_hat * h));

    // Phi_T = r_t - t^ (t^.r_t).
    let along = t_hat.dot(&r_t);
    let phi_t = r_t - t_hat * along;
    let d_along = r_t.transpose() * d_t_hat + t_hat.transpose() * d_rt;
    let d_phi_t = d_rt - d_t_hat * along - t_hat * d_along;

    let v_r = params.v_r;
    let d_phi = if center.too_fast {
        if phi_t.norm() <= TINY {
            return None;
        }
        d_unit(&phi_t, &d_phi_t) * v_r
    } else {
        // eta = -st + sqrt(st^2 + v_r^2 - |Phi_T|^2), st = Phi_S.Phi_T.
        let st = phi_s.dot(&phi_t);
        let disc = st * st + v_r * v_r - phi_t.norm_squared();
        if disc.is_nan() || disc <= 0.0 {
            return None;
        }
        let root = disc.sqrt();
        let eta = -st + root;
        let d_st = phi_t.transpose() * d_phi_s + phi_s.transpose() * d_phi_t;
        let d_disc = d_st * (2.0 * st) - phi_t.transpose() * d_phi_t * 2.0;
        let d_eta = -d_st + d_disc / (2.0 * root);
        phi_s * d_eta + d_phi_s * eta + d_phi_t
    };
    let jac = d_phi.fixed_columns::<3>(0).into_owned();
    let df_dt = d_phi.column(3).into_owned();
    (jac.iter().chain(df_dt.iter()).all(|v| v.is_finite())).then_some((jac, df_dt))
}
