//! Parametric target curves `r(s, t)` (eqs. 9-13): text expressions, their derivatives, and the
//! global closest point `s*(p, t) = argmin_s |p - r(s, t)|` of eq. 9.
//!
//! # Units
//!
//! `r` is in metres and `t` in seconds. The parameter `s` carries no unit (an angle in radians for
//! the paper's curves), so `dr/ds` and `d2r/ds2` are in metres per unit of `s`, written m, and
//! `dr/dt`, `d2r/dsdt` in m/s. The field uses `dr/ds` only through `T/|T|` (eq. 13), so the speed
//! of the parameterisation never reaches the field; `dr/dt` enters `Phi_T` as a velocity.
//!
//! # Expressions
//!
//! Each component is an [exmex](https://docs.rs/exmex) expression in `s` and `t`, for example
//! `2*sin(0.5*t) + 0.05*(10*cos(s))^2`. Operators: `+ - * / ^`; functions `sin cos tan asin acos
//! atan sinh cosh tanh asinh acosh atanh exp ln log log2 log10 sqrt cbrt abs signum floor ceil
//! round trunc fract`, and `atan2(y, x)`, `min(a, b)`, `max(a, b)`; constants `PI`/`π`, `TAU`/`τ`,
//! `E`/`e`. Any whitespace counts as a space. No other names are allowed ([`check_expression`]).
//! Precedence is exmex's: a prefix operator (`-`, a function) binds to the operand right after it,
//! so `-s^2` is `(-s)^2` and `sin s^2` is `(sin s)^2`; write `-(s^2)`.
//!
//! # Files
//!
//! - this file: the curve, `r(s, t)` and its derivatives at a point;
//! - `expr.rs`: the expression compiler (exmex text to checked tapes and their derivatives);
//! - `closest.rs`: the closest-point searches and [`ClosestPointTracker`].
//!
//! # Closest point
//!
//! [`Curve::closest_global`] samples the range and refines the best sampled local minima with
//! bracketed, safeguarded Newton: global up to the sampling resolution (`samples` points over the
//! range). [`Curve::refine`] is the local search; [`ClosestPointTracker`] certifies a warm-started
//! local search against cached samples and falls back to the global one.

use nalgebra::Vector3;

use crate::spec::{CurveSpec, Direction};

mod closest;
mod expr;

pub use closest::{ClosestPointTracker, CurveAt};
pub use expr::check_expression;
use expr::{Component, Plan, SampleCache, DS, DSS, DST, DT, DTT, R};

/// The curve and its derivatives at one (s, t).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    /// The curve parameter `s`.
    pub s: f64,
    /// m
    pub r: Vector3<f64>,
    /// m (per unit of `s`)
    pub dr_ds: Vector3<f64>,
    /// m (per unit of `s` squared)
    pub d2r_ds2: Vector3<f64>,
    /// m/s
    pub dr_dt: Vector3<f64>,
    /// m/s (per unit of `s`): the derivative of `dr_dt` in `s`, for feed-forward Jacobians.
    pub d2r_dsdt: Vector3<f64>,
}

/// A target curve `r(s, t)` over `s` in `[s_min, s_max]`, built from a [`CurveSpec`].
#[derive(Clone, Debug)]
pub struct Curve {
    comps: [Component; 3],
    /// `r`.
    pos: Plan,
    /// `pos`'s nodes that depend on `s` only, at each sample of the global search.
    pos_at_samples: SampleCache,
    /// `r`, `dr/ds`, `d2r/ds2`.
    local: Plan,
    /// `dr/dt`, `d2r/dsdt`.
    feed_forward: Plan,
    /// `d2r/dt2`.
    accel: Plan,
    /// `r`, `dr/ds`, `d2r/ds2`, `dr/dt`, `d2r/dsdt`.
    full: Plan,
    s_min: f64,
    s_max: f64,
    closed: bool,
    sign: f64,
    /// Samples of the global search: closed, `s_min + i L / n` for `i < n`; open, `n` points
    /// from `s_min` to `s_max` inclusive.
    samples: usize,
    /// Distance in `s` between samples.
    spacing: f64,
    /// Whether `r` depends on `t` at all.
    moving: bool,
    /// Whether `dr/dt` or `d2r/dsdt` depend on `s` (if not, one sample describes the motion).
    motion_varies_along: bool,
}

impl Curve {
    /// Parses and checks a curve. Errors name the component, the expression and what is wrong.
    ///
    /// Besides parsing, the curve is checked at `t = 0` on the sample points: `r` and all
    /// derivatives finite, `dr/ds` not zero everywhere (a point is not a curve), and for closed
    /// curves `r(s_min) = r(s_max)` within `1e-4` of the curve's extent (the range must be one
    /// period, or the closest point jumps where `s` wraps).
    pub fn from_spec(spec: &CurveSpec) -> Result<Curve, String> {
        if !(spec.s_min.is_finite() && spec.s_max.is_finite() && spec.s_min < spec.s_max) {
            return Err(format!(
                "curve: s_min < s_max (both finite) violated: {} >= {}",
                spec.s_min, spec.s_max
            ));
        }
        if spec.samples < 3 {
            return Err(format!(
                "curve: samples must be at least 3, got {}",
                spec.samples
            ));
        }
        let len = spec.s_max - spec.s_min;
        let probe_s: Vec<f64> = (0..8)
            .map(|k| spec.s_min + len * (k as f64 + 0.37) / 8.0)
            .collect();
        let comps = [
            Component::parse("x", &spec.x, &probe_s)?,
            Component::parse("y", &spec.y, &probe_s)?,
            Component::parse("z", &spec.z, &probe_s)?,
        ];
        let segments = if spec.closed {
            spec.samples
        } else {
            spec.samples - 1
        };
        let each = |ks: &[usize]| -> Vec<(usize, usize)> {
            ks.iter()
                .flat_map(|&k| (0..3).map(move |c| (c, k)))
                .collect()
        };
        let moving = comps.iter().any(Component::moves);
        let motion_varies_along = comps.iter().any(Component::motion_varies_along_s);
        let mut curve = Curve {
            motion_varies_along,
            pos: Plan::new(&comps, &each(&[R])),
            pos_at_samples: SampleCache::default(),
            local: Plan::new(&comps, &each(&[R, DS, DSS])),
            feed_forward: Plan::new(&comps, &each(&[DT, DST])),
            accel: Plan::new(&comps, &each(&[DTT])),
            full: Plan::new(&comps, &each(&[R, DS, DSS, DT, DST])),
            comps,
            s_min: spec.s_min,
            s_max: spec.s_max,
            closed: spec.closed,
            sign: match spec.direction {
                Direction::Increasing => 1.0,
                Direction::Decreasing => -1.0,
            },
            samples: spec.samples,
            spacing: len / segments as f64,
            moving,
        };
        curve.pos_at_samples = curve
            .pos
            .sample_cache((0..curve.samples).map(|i| curve.sample_s(i)));
        curve.check_at_start()?;
        Ok(curve)
    }

    /// The global search's sample points, and `s_max`.
    fn probe_points(&self) -> impl Iterator<Item = f64> + '_ {
        (0..=self.samples).map(|i| {
            if i == self.samples {
                self.s_max
            } else {
                self.sample_s(i)
            }
        })
    }

    /// Where the curve is undefined at time `t` (s): the first component, sample point and
    /// derivative that is not finite, as `curve x = `...`: its value is NaN at s = .., t = ..`;
    /// `None` when `r` and every derivative are finite on every sample point. The file is
    /// checked at `t = 0` only (an expression's later times are the run's): a caller evaluating
    /// at another time checks it there.
    pub fn undefined_at(&self, t: f64) -> Option<String> {
        for s in self.probe_points() {
            for (name, c) in ["x", "y", "z"].iter().zip(&self.comps) {
                let what = ["its value", "d/ds", "d2/ds2", "d/dt", "d2/dsdt", "d2/dt2"];
                for (what, v) in what.iter().zip(c.eval_each(s, t)) {
                    if !v.is_finite() {
                        return Some(format!(
                            "curve {name} = `{}`: {what} is {v} at s = {s}, t = {t}",
                            c.text
                        ));
                    }
                }
            }
        }
        None
    }

    fn check_at_start(&self) -> Result<(), String> {
        let t = 0.0;
        if let Some(why) = self.undefined_at(t) {
            return Err(why);
        }
        let mut max_tangent = 0.0_f64;
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for s in self.probe_points() {
            let p = self.eval(s, t);
            max_tangent = max_tangent.max(p.dr_ds.norm());
            lo = lo.inf(&p.r);
            hi = hi.sup(&p.r);
        }
        if max_tangent == 0.0 {
            return Err("curve: dr/ds is zero at every sample: the curve is a single point".into());
        }
        if self.closed {
            let gap = (self.position(self.s_max, t) - self.position(self.s_min, t)).norm();
            let extent = (hi - lo).norm().max(1.0);
            if gap > 1e-4 * extent {
                return Err(format!(
                    "curve: closed, but r(s_min) and r(s_max) are {gap:.3e} m apart at t = 0: \
                     make [s_min, s_max] one period or set closed = false"
                ));
            }
        }
        Ok(())
    }

    /// The curve and its derivatives at `(s, t)`, with `s` used as given (not wrapped).
    #[inline]
    pub fn eval(&self, s: f64, t: f64) -> CurvePoint {
        let v: [f64; 15] = self.run(&self.full, s, t);
        let vec = |k: usize| Vector3::new(v[3 * k], v[3 * k + 1], v[3 * k + 2]);
        CurvePoint {
            s,
            r: vec(0),
            dr_ds: vec(1),
            d2r_ds2: vec(2),
            dr_dt: vec(3),
            d2r_dsdt: vec(4),
        }
    }

    /// `d2r/dt2` at `(s, t)`, m/s^2: the curve's acceleration at fixed `s`, for the field's
    /// time derivative in closed form.
    #[inline]
    pub fn d2r_dt2(&self, s: f64, t: f64) -> Vector3<f64> {
        Vector3::from(self.run::<3>(&self.accel, s, t))
    }

    /// `r(s, t)` only, m: the cheapest evaluation.
    #[inline]
    pub fn position(&self, s: f64, t: f64) -> Vector3<f64> {
        Vector3::from(self.run::<3>(&self.pos, s, t))
    }

    /// `+1.0` for [`Direction::Increasing`], `-1.0` for [`Direction::Decreasing`]: the sign of `H`.
    pub fn direction_sign(&self) -> f64 {
        self.sign
    }

    /// Whether `s` wraps around its range.
    pub fn is_closed(&self) -> bool {
        self.closed
    }

    /// Whether `r` depends on `t` (a viewer re-samples only a moving curve).
    pub fn is_moving(&self) -> bool {
        self.moving
    }

    /// `(s_min, s_max)`.
    pub fn s_range(&self) -> (f64, f64) {
        (self.s_min, self.s_max)
    }

    /// `n` points of the curve at time `t`, for plots, from `s_min` to `s_max` inclusive (so a
    /// closed curve's polyline closes).
    pub fn polyline(&self, t: f64, n: usize) -> Vec<Vector3<f64>> {
        match n {
            0 => Vec::new(),
            1 => vec![self.position(self.s_min, t)],
            _ => (0..n)
                .map(|i| {
                    let s = if i == n - 1 {
                        self.s_max
                    } else {
                        self.s_min + (self.s_max - self.s_min) * i as f64 / (n - 1) as f64
                    };
                    self.position(s, t)
                })
                .collect(),
        }
    }

    // ---- internals -----------------------------------------------------------------------------

    /// Runs one of the curve's plans at `(s, t)`.
    #[inline]
    fn run<const K: usize>(&self, plan: &Plan, s: f64, t: f64) -> [f64; K] {
        plan.run(&self.comps, s, t)
    }

    /// `s` of sample `i` of the global search.
    fn sample_s(&self, i: usize) -> f64 {
        if !self.closed && i + 1 == self.samples {
            self.s_max
        } else {
            self.s_min + i as f64 * self.spacing
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::f64::consts::TAU;

    /// A curve spec with 128 samples, increasing.
    pub(super) fn spec(
        x: &str,
        y: &str,
        z: &str,
        s_min: f64,
        s_max: f64,
        closed: bool,
    ) -> CurveSpec {
        CurveSpec {
            x: x.into(),
            y: y.into(),
            z: z.into(),
            s_min,
            s_max,
            closed,
            direction: Direction::Increasing,
            samples: 128,
        }
    }

    pub(super) fn paper() -> Curve {
        Curve::from_spec(&spec(
            "2*sin(0.5*t) + 0.05*(10*cos(s))^2",
            "10*cos(s)",
            "10*sin(s)",
            0.0,
            TAU,
            true,
        ))
        .unwrap()
    }

    /// A plan fixed at one time gives the bits of the plan run at `(s, t)`.
    #[test]
    fn a_plan_fixed_at_one_time_gives_the_bits_of_the_plan_run_alone() {
        for c in [paper(), ros(), circle()] {
            for t in [0.0, 0.137, 3.3, 71.0] {
                let along: Vec<f64> = (0..50).map(|k| -1.0 + 0.17 * k as f64).collect();
                for plan in [&c.pos, &c.local, &c.feed_forward, &c.full] {
                    plan.at_time(&c.comps, t, |mut at| {
                        for &s in &along {
                            let fixed: [f64; 15] = at.run(s);
                            let alone: [f64; 15] = plan.run(&c.comps, s, t);
                            assert_eq!(fixed.map(f64::to_bits), alone.map(f64::to_bits));
                        }
                    });
                }
            }
        }
    }

    #[test]
    fn a_curve_undefined_later_is_named_at_that_time_only() {
        let c = Curve::from_spec(&spec(
            "2*sin(0.5*t)/(t-5)",
            "10*cos(s)",
            "10*sin(s)",
            0.0,
            TAU,
            true,
        ))
        .unwrap();
        assert_eq!(c.undefined_at(0.0), None);
        assert_eq!(c.undefined_at(4.9), None);
        let why = c.undefined_at(5.0).expect("0/0 at t = 5");
        assert!(why.starts_with("curve x = `2*sin(0.5*t)/(t-5)`: "), "{why}");
        assert!(why.contains("t = 5"), "{why}");
        assert_eq!(paper().undefined_at(5.0), None);
    }

    pub(super) fn ros() -> Curve {
        Curve::from_spec(&spec(
            "5*cos(s)",
            "2*sin(s)",
            "cos(4*s) + 2",
            0.0,
            TAU,
            true,
        ))
        .unwrap()
    }

    pub(super) fn circle() -> Curve {
        Curve::from_spec(&spec("10*cos(s)", "10*sin(s)", "0", 0.0, TAU, true)).unwrap()
    }

    /// Central differences of `position` (and of `eval`'s `dr_dt`) at (s, t).
    fn numeric(c: &Curve, s: f64, t: f64) -> [Vector3<f64>; 4] {
        let h = 1e-5;
        let ds = (c.position(s + h, t) - c.position(s - h, t)) / (2.0 * h);
        let h2 = 1e-4;
        let dss =
            (c.position(s + h2, t) - 2.0 * c.position(s, t) + c.position(s - h2, t)) / (h2 * h2);
        let dt = (c.position(s, t + h) - c.position(s, t - h)) / (2.0 * h);
        let dst = (c.eval(s + h, t).dr_dt - c.eval(s - h, t).dr_dt) / (2.0 * h);
        [ds, dss, dt, dst]
    }

    fn assert_derivatives_match(c: &Curve) {
        for i in 0..40 {
            let s = -3.0 + 0.37 * i as f64;
            let t = 0.5 * i as f64 - 4.0;
            let p = c.eval(s, t);
            assert_eq!(p.r, c.position(s, t));
            let [ds, dss, dt, dst] = numeric(c, s, t);
            assert!(
                (p.dr_ds - ds).norm() < 1e-7,
                "dr/ds at s={s}: {} vs {ds}",
                p.dr_ds
            );
            assert!((p.d2r_ds2 - dss).norm() < 1e-4, "d2r/ds2 at s={s}");
            assert!((p.dr_dt - dt).norm() < 1e-7, "dr/dt at s={s}, t={t}");
            assert!((p.d2r_dsdt - dst).norm() < 1e-7, "d2r/dsdt at s={s}, t={t}");
        }
    }

    #[test]
    fn derivatives_match_central_differences() {
        assert_derivatives_match(&paper());
        assert_derivatives_match(&ros());
        // And the paper curve's closed form.
        let c = paper();
        let (s, t) = (0.7, 3.0);
        let p = c.eval(s, t);
        let expect_r = Vector3::new(
            2.0 * (0.5 * t).sin() + 5.0 * s.cos().powi(2),
            10.0 * s.cos(),
            10.0 * s.sin(),
        );
        assert_relative_eq!(p.r, expect_r, epsilon = 1e-12);
        let expect_ds = Vector3::new(-10.0 * s.cos() * s.sin(), -10.0 * s.sin(), 10.0 * s.cos());
        assert_relative_eq!(p.dr_ds, expect_ds, epsilon = 1e-12);
        let expect_dss = Vector3::new(-10.0 * (2.0 * s).cos(), -10.0 * s.cos(), -10.0 * s.sin());
        assert_relative_eq!(p.d2r_ds2, expect_dss, epsilon = 1e-12);
        assert_relative_eq!(
            p.dr_dt,
            Vector3::new((0.5 * t).cos(), 0.0, 0.0),
            epsilon = 1e-12
        );
        assert_eq!(p.d2r_dsdt, Vector3::zeros());
    }

    #[test]
    fn variables_are_mapped_for_s_only_t_only_and_constant_expressions() {
        // exmex orders variables alphabetically; each component takes its own subset.
        let c = Curve::from_spec(&spec("t", "3 + s", "s*t^2", -1.0, 2.0, false)).unwrap();
        let p = c.eval(0.5, 4.0);
        assert_eq!(p.r, Vector3::new(4.0, 3.5, 8.0));
        assert_eq!(p.dr_ds, Vector3::new(0.0, 1.0, 16.0));
        assert_eq!(p.dr_dt, Vector3::new(1.0, 0.0, 4.0));
        assert_eq!(p.d2r_dsdt, Vector3::new(0.0, 0.0, 8.0));
        let c = Curve::from_spec(&spec("t*0 + s", "{s}*{t}", "2", 0.0, 1.0, false)).unwrap();
        let p = c.eval(0.25, -2.0);
        assert_eq!(p.r, Vector3::new(0.25, -0.5, 2.0));
        assert_eq!(p.dr_ds, Vector3::new(1.0, -2.0, 0.0));
    }

    #[test]
    fn direction_sign_follows_the_direction() {
        let mut sp = spec("10*cos(s)", "10*sin(s)", "0", 0.0, TAU, true);
        assert_eq!(Curve::from_spec(&sp).unwrap().direction_sign(), 1.0);
        sp.direction = Direction::Decreasing;
        let c = Curve::from_spec(&sp).unwrap();
        assert_eq!(c.direction_sign(), -1.0);
        assert!(c.is_closed());
        assert_eq!(c.s_range(), (0.0, TAU));
    }

    #[test]
    fn from_spec_errors_name_the_component_the_expression_and_the_problem() {
        let e = Curve::from_spec(&spec("s", "10*cos(q)", "0", 0.0, 1.0, false)).unwrap_err();
        assert!(
            e.contains("curve y") && e.contains("10*cos(q)") && e.contains("`q`"),
            "{e}"
        );
        let e = Curve::from_spec(&spec("s", "0", "10*sin(s", 0.0, 1.0, false)).unwrap_err();
        assert!(
            e.contains("curve z") && e.contains("10*sin(s") && e.contains("unclosed"),
            "{e}"
        );
        let e = Curve::from_spec(&spec("sqrt(s)", "0", "0", -1.0, 1.0, false)).unwrap_err();
        assert!(e.contains("curve x") && e.contains("NaN"), "{e}");
        let e = Curve::from_spec(&spec("s", "1/s", "0", 0.0, 1.0, false)).unwrap_err();
        assert!(e.contains("curve y") && e.contains("inf"), "{e}");
    }

    #[test]
    fn from_spec_rejects_bad_ranges_points_and_closed_curves_that_do_not_close() {
        assert!(Curve::from_spec(&spec("s", "0", "0", 1.0, 1.0, false)).is_err());
        assert!(Curve::from_spec(&spec("s", "0", "0", 0.0, f64::NAN, false)).is_err());
        let mut sp = spec("s", "0", "0", 0.0, 1.0, false);
        sp.samples = 2;
        assert!(Curve::from_spec(&sp).is_err());
        let e = Curve::from_spec(&spec("1", "2", "3", 0.0, 1.0, false)).unwrap_err();
        assert!(e.contains("point"), "{e}");
        let e = Curve::from_spec(&spec("10*cos(s)", "10*sin(s)", "0", 0.0, 6.2, true)).unwrap_err();
        assert!(e.contains("closed"), "{e}");
    }

    #[test]
    fn polyline_spans_the_range() {
        let c = circle();
        let pts = c.polyline(0.0, 5);
        assert_eq!(pts.len(), 5);
        assert_relative_eq!(pts[0], Vector3::new(10.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(pts[2], Vector3::new(-10.0, 0.0, 0.0), epsilon = 1e-12);
        assert_relative_eq!(pts[4], pts[0], epsilon = 1e-12);
        assert!(c.polyline(0.0, 0).is_empty());
        assert_eq!(c.polyline(0.0, 1).len(), 1);
    }
}
