//! The closest point `s*(p, t) = argmin_s |p - r(s, t)|` of eq. 9.
//!
//! [`Curve::closest_global`] samples the range and refines the best sampled local minima with
//! bracketed, safeguarded Newton: global up to the sampling resolution (`samples` points over the
//! range). [`Curve::refine`] is the local search; [`ClosestPointTracker`] certifies a warm-started
//! local search against cached samples and falls back to the global one.

use nalgebra::Vector3;

use super::expr::PlanAt;
use super::{Curve, CurvePoint};

/// Sampled local minima that `closest_global` refines.
const GLOBAL_CANDIDATES: usize = 3;
/// Iteration caps of the two Newton searches (both converge in a handful when started close).
const BRACKETED_MAX_ITER: usize = 80;
const REFINE_MAX_ITER: usize = 100;
/// Step halvings `refine` tries before it declares a point converged.
const REFINE_MAX_HALVINGS: usize = 60;
/// Largest single `refine` step, as a fraction of the range.
const REFINE_MAX_STEP: f64 = 1.0 / 16.0;

/// Tracker: the tracked zone may span at most this many samples ...
const TRACK_MAX_ZONE: usize = 24;
/// ... the anchor is renewed at least every this many calls ...
const TRACK_REFRESH_CALLS: u32 = 100;
/// ... and at least every this many seconds of curve time (the cost of a local call grows with
/// the age of the anchor: 0.25 s was fastest on the paper's run at 100 Hz).
const TRACK_MAX_AGE: f64 = 0.25;
/// Tracker: arc length of a segment is taken as at most this times its chord.
const TRACK_ARC_FACTOR: f64 = 1.25;
/// Tracker: `|dr/dt|` and `|d2r/dsdt|` are taken as at most this times their largest values
/// sampled over the samples at `TRACK_MOTION_TIMES + 1` times spanning `2 TRACK_MAX_AGE`.
const TRACK_SPEED_FACTOR: f64 = 1.5;
const TRACK_MOTION_TIMES: usize = 8;

/// `r`, `dr/ds` and `d2r/ds2` at one point: what the closest-point searches need.
#[derive(Debug, Clone, Copy)]
struct Local {
    r: Vector3<f64>,
    r1: Vector3<f64>,
    r2: Vector3<f64>,
}

impl Local {
    /// The curve point at `s` from this and the feed-forward tape's values there
    /// (`dr/dt`, then `d2r/dsdt`).
    #[inline]
    fn point(&self, s: f64, feed_forward: [f64; 6]) -> CurvePoint {
        let v = feed_forward;
        CurvePoint {
            s,
            r: self.r,
            dr_ds: self.r1,
            d2r_ds2: self.r2,
            dr_dt: Vector3::new(v[0], v[1], v[2]),
            d2r_dsdt: Vector3::new(v[3], v[4], v[5]),
        }
    }

    /// `f = |r - p|^2 / 2`, `g = df/ds = (r - p).r'` and `h = dg/ds = |r'|^2 + (r - p).r''`.
    #[inline]
    fn fgh(&self, p: &Vector3<f64>) -> (f64, f64, f64) {
        let d = self.r - p;
        (
            0.5 * d.norm_squared(),
            d.dot(&self.r1),
            self.r1.norm_squared() + d.dot(&self.r2),
        )
    }
}

/// The rounding noise of `g = (r - p).r'` at `l` (a few ulps of its terms): `|g|` below it is a
/// root as far as `g` can tell.
#[inline]
fn g_noise(l: &Local, p: &Vector3<f64>) -> f64 {
    let d = l.r - p;
    8.0 * f64::EPSILON * (l.r.norm() + p.norm() + d.norm()) * l.r1.norm()
}

/// A sample of the global search.
#[derive(Debug, Clone, Copy)]
struct Sample {
    s: f64,
    r: Vector3<f64>,
    /// `|r - p|^2`, m^2
    d2: f64,
}

impl Curve {
    /// Global argmin of `|p - r(s, t)|` over the range (eq. 9).
    ///
    /// Samples `r` at the `samples` points of the range, takes the best three sampled local
    /// minima (on open curves the ends count, compared with their one neighbour), refines each
    /// with Newton on `g(s) = (r - p).r'` inside the bracket of its two neighbouring samples (the
    /// bracket shrinks with the sign of `g`; bisection whenever the Newton step leaves the bracket,
    /// `g' <= 0`, or the steps stop shrinking; done where `|g|` is within its rounding), and
    /// keeps the closest (the earlier sample on exact ties). Never farther than the best sample.
    /// Open curves clamp at their ends; closed curves return `s` in `[s_min, s_max)`.
    ///
    /// Global up to the sampling resolution: two minima within one sample spacing are not told
    /// apart. Where the argmin is not unique (focal points, self-intersections) the result is the
    /// first tied branch, and it jumps between branches as `p` crosses such points, which is the
    /// correct global behaviour. Allocates one buffer of `samples` points.
    pub fn closest_global(&self, p: &Vector3<f64>, t: f64) -> CurvePoint {
        let mut buf = Vec::with_capacity(self.samples);
        self.scan(p, t, &mut buf);
        self.best_of_scan(p, t, &buf)
    }

    /// [`Curve::closest_global`] of each of `points` at one time `t`, the same bits: the
    /// samples `r(s_i, t)` do not depend on the point, so they are evaluated once for all.
    pub fn closest_global_each(&self, points: &[Vector3<f64>], t: f64) -> Vec<CurvePoint> {
        let mut samples = Vec::with_capacity(self.samples);
        self.scan(&Vector3::zeros(), t, &mut samples);
        let mut buf = samples.clone();
        points
            .iter()
            .map(|p| {
                for (b, x) in buf.iter_mut().zip(&samples) {
                    b.d2 = (x.r - p).norm_squared();
                }
                self.best_of_scan(p, t, &buf)
            })
            .collect()
    }

    /// Local Newton refinement of the closest point, starting at `s0`.
    ///
    /// Newton on `g(s) = (r - p).r'` with `g' = |r'|^2 + (r - p).r''`; a downhill step of 1/16 of
    /// the range where `g' <= 0`; every step at most that long and halved until `|p - r|`
    /// decreases (or, once the decrease is below rounding, until `|g|` does). `s` wraps on closed
    /// curves and is clamped at the ends of open ones (an end is returned when the distance still
    /// decreases past it). Returns a local minimum no farther than `r(s0)`; from a close `s0` it
    /// converges to machine precision in two to four evaluations. Non-finite `s0` starts at
    /// `s_min`.
    pub fn refine(&self, p: &Vector3<f64>, t: f64, s0: f64) -> CurvePoint {
        self.at_time(t, |c| c.refine(p, s0))
    }

    /// Runs `f` with the curve fixed at time `t` ([`CurveAt`]): the parts of its tapes that
    /// depend on `t` only are evaluated once for every search `f` makes at `t`.
    #[inline]
    pub fn at_time<R>(&self, t: f64, f: impl FnOnce(&mut CurveAt<'_>) -> R) -> R {
        self.local.at_time(&self.comps, t, |local| {
            self.feed_forward.at_time(&self.comps, t, |feed_forward| {
                f(&mut CurveAt {
                    curve: self,
                    local,
                    feed_forward,
                    start: None,
                })
            })
        })
    }

    #[inline]
    fn local(&self, s: f64, t: f64) -> Local {
        #[cfg(test)]
        tests::LOCAL_EVALS.with(|n| n.set(n.get() + 1));
        let v: [f64; 9] = self.run(&self.local, s, t);
        Local {
            r: Vector3::new(v[0], v[1], v[2]),
            r1: Vector3::new(v[3], v[4], v[5]),
            r2: Vector3::new(v[6], v[7], v[8]),
        }
    }

    /// A `CurvePoint` from a `Local` already evaluated at `(s, t)`.
    #[inline]
    fn complete(&self, s: f64, t: f64, l: &Local) -> CurvePoint {
        l.point(s, self.run(&self.feed_forward, s, t))
    }

    /// Closed: into `[s_min, s_max)`. Open: clamped to `[s_min, s_max]`. NaN stays NaN.
    #[inline]
    fn wrap(&self, s: f64) -> f64 {
        if s >= self.s_min && s < self.s_max {
            return s;
        }
        if !self.closed {
            return s.clamp(self.s_min, self.s_max);
        }
        let w = self.s_min + (s - self.s_min).rem_euclid(self.s_max - self.s_min);
        if w >= self.s_max {
            self.s_min
        } else {
            w
        }
    }

    /// Convergence tolerance in `s`: a few ulps of the range.
    #[inline]
    fn s_tol(&self, s: f64) -> f64 {
        4.0 * f64::EPSILON * (s.abs() + (self.s_max - self.s_min))
    }

    /// The sample nearest to `s` (in `s`).
    fn nearest_sample(&self, s: f64) -> usize {
        // `as` saturates: NaN and negatives give 0.
        let i = ((s - self.s_min) / self.spacing).round() as usize;
        if self.closed {
            i % self.samples
        } else {
            i.min(self.samples - 1)
        }
    }

    /// Neighbouring sample indices (wrapping on closed curves).
    fn prev(&self, i: usize) -> Option<usize> {
        match (i, self.closed) {
            (0, true) => Some(self.samples - 1),
            (0, false) => None,
            _ => Some(i - 1),
        }
    }

    fn next(&self, i: usize) -> Option<usize> {
        match (i + 1 == self.samples, self.closed) {
            (true, true) => Some(0),
            (true, false) => None,
            _ => Some(i + 1),
        }
    }

    /// `r` at every sample: the parts of the position tape that do not depend on `s` are
    /// evaluated once, and those that depend on `s` only are the samples' cached values.
    fn scan(&self, p: &Vector3<f64>, t: f64, buf: &mut Vec<Sample>) {
        buf.clear();
        self.pos.at_time(&self.comps, t, |mut pos| {
            for i in 0..self.samples {
                let s = self.sample_s(i);
                let r = Vector3::from(pos.run_cached::<3>(&self.pos_at_samples, i, s));
                buf.push(Sample {
                    s,
                    r,
                    d2: (r - p).norm_squared(),
                });
            }
        });
    }

    /// The best [`GLOBAL_CANDIDATES`] sampled local minima of `buf` (a sample no farther than
    /// its neighbours; on open curves the ends have one), sorted by distance, ties keeping the
    /// earlier sample; and how many there are.
    fn sampled_minima(&self, buf: &[Sample]) -> ([usize; GLOBAL_CANDIDATES], usize) {
        let mut cand = [0usize; GLOBAL_CANDIDATES];
        let mut count = 0;
        let mut take = |i: usize, cand: &mut [usize; GLOBAL_CANDIDATES]| {
            let d = buf[i].d2;
            // Full: only a sample closer than the last candidate gets in.
            if !d.is_finite() || (count == GLOBAL_CANDIDATES && d >= buf[cand[count - 1]].d2) {
                return;
            }
            let pos = cand[..count]
                .iter()
                .position(|&j| buf[j].d2 > d)
                .unwrap_or(count);
            cand.copy_within(pos..GLOBAL_CANDIDATES - 1, pos + 1);
            cand[pos] = i;
            count = (count + 1).min(GLOBAL_CANDIDATES);
        };
        let n = buf.len();
        let d2 = |i: usize| buf[i].d2;
        // In sample order, for the ties: the first end, the interior, the last end.
        if self.prev(0).is_none_or(|j| d2(0) <= d2(j)) && d2(0) <= d2(1) {
            take(0, &mut cand);
        }
        for i in 1..n - 1 {
            let d = buf[i].d2;
            if d <= buf[i - 1].d2 && d <= buf[i + 1].d2 {
                take(i, &mut cand);
            }
        }
        if self.next(n - 1).is_none_or(|j| d2(n - 1) <= d2(j)) && d2(n - 1) <= d2(n - 2) {
            take(n - 1, &mut cand);
        }
        (cand, count)
    }

    fn best_of_scan(&self, p: &Vector3<f64>, t: f64, buf: &[Sample]) -> CurvePoint {
        let (cand, count) = self.sampled_minima(buf);
        let mut best: Option<(f64, f64, Local)> = None;
        for &i in &cand[..count] {
            let si = buf[i].s;
            let (mut lo, mut hi) = (si - self.spacing, si + self.spacing);
            if !self.closed {
                lo = lo.max(self.s_min);
                hi = hi.min(self.s_max);
            }
            let (mut s, mut l) = self.newton_bracketed(p, t, lo, hi, si);
            let mut d2 = (l.r - p).norm_squared();
            if d2.is_nan() || d2 > buf[i].d2 {
                s = si;
                l = self.local(s, t);
                d2 = buf[i].d2;
            }
            if best.is_none_or(|(b, _, _)| d2 < b) {
                best = Some((d2, s, l));
            }
        }
        match best {
            Some((_, s, l)) => self.complete(s, t, &l),
            // Every distance is NaN (p or the curve is not finite): nothing to minimise.
            None => self.eval(self.s_min, t),
        }
    }

    /// Newton on `g = (r - p).r'` inside `[lo, hi]` (unwrapped `s`, evaluated at the wrapped one),
    /// starting at `s0`. Returns the final `s`, wrapped, and the evaluation there.
    fn newton_bracketed(
        &self,
        p: &Vector3<f64>,
        t: f64,
        mut lo: f64,
        mut hi: f64,
        s0: f64,
    ) -> (f64, Local) {
        let mut s = s0;
        let mut l = self.local(self.wrap(s), t);
        let mut dx_old = hi - lo;
        let mut dx = dx_old;
        for _ in 0..BRACKETED_MAX_ITER {
            let (_, g, h) = l.fgh(p);
            // At the root within rounding: a further step would follow the noise of `g`, and the
            // safeguard would bisect the bracket down to `tol` (a step per halving).
            if g.abs() <= g_noise(&l, p) {
                break;
            }
            // The distance decreases towards the minimum: shrink the bracket on that side.
            if g > 0.0 {
                hi = s;
            } else if g < 0.0 {
                lo = s;
            } else {
                break; // stationary, or NaN
            }
            let newton = s - g / h;
            let use_newton =
                h > 0.0 && newton > lo && newton < hi && (2.0 * g).abs() <= (dx_old * h).abs();
            let s_new = if use_newton { newton } else { 0.5 * (lo + hi) };
            dx_old = dx;
            dx = s_new - s;
            let tol = self.s_tol(s);
            if dx.abs() <= tol {
                break;
            }
            s = s_new;
            l = self.local(self.wrap(s), t);
            if hi - lo <= tol {
                break;
            }
        }
        (self.wrap(s), l)
    }
}

/// A curve fixed at one time ([`Curve::at_time`]): the local search at that time, with the
/// parts of the tapes that depend on `t` only evaluated once, and the evaluation at the start
/// of the last search kept (the Jacobian's six searches all start from the same `s`). The same bits as
/// [`Curve::refine`] at `(p, t, s0)`.
pub struct CurveAt<'a> {
    curve: &'a Curve,
    local: PlanAt<'a>,
    feed_forward: PlanAt<'a>,
    /// The start of the last search: `(s, local there)`.
    start: Option<(f64, Local)>,
}

impl CurveAt<'_> {
    /// [`Curve::refine`] at this time.
    pub fn refine(&mut self, p: &Vector3<f64>, s0: f64) -> CurvePoint {
        let curve = self.curve;
        let s0 = if s0.is_finite() { s0 } else { curve.s_min };
        let mut s = curve.wrap(s0);
        let mut l = self.start_at(s);
        let (mut f, mut g, mut h) = l.fgh(p);
        let max_step = REFINE_MAX_STEP * (curve.s_max - curve.s_min);
        for _ in 0..REFINE_MAX_ITER {
            if g == 0.0 || !g.is_finite() {
                break;
            }
            let mut step = if h > 0.0 {
                -g / h
            } else {
                -g.signum() * max_step
            };
            step = step.clamp(-max_step, max_step);
            let tol = curve.s_tol(s);
            let noise = {
                let d = (l.r - p).norm();
                8.0 * f64::EPSILON * d * (d + l.r.norm() + p.norm())
            };
            let mut accepted = false;
            for _ in 0..REFINE_MAX_HALVINGS {
                if step.abs() <= tol {
                    break;
                }
                let s_try = curve.wrap(s + step);
                if s_try == s {
                    break;
                }
                let l_try = self.local(s_try);
                let (f_try, g_try, h_try) = l_try.fgh(p);
                if f_try < f || (f_try <= f + noise && g_try.abs() < g.abs()) {
                    (s, l, f, g, h) = (s_try, l_try, f_try, g_try, h_try);
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if !accepted {
                break;
            }
        }
        self.complete(s, &l)
    }

    /// Takes `at`, a point of this curve at this time (the result of a search at it, whose
    /// `r`, `dr/ds` and `d2r/ds2` are the local tape's at `at.s`), as the start of the next
    /// searches from `at.s`: they then do not evaluate it again, for the same bits.
    pub fn start_from(&mut self, at: &CurvePoint) {
        self.start = Some((
            at.s,
            Local {
                r: at.r,
                r1: at.dr_ds,
                r2: at.d2r_ds2,
            },
        ));
    }

    /// The search's start: evaluated once for every search from the same `s`.
    #[inline]
    fn start_at(&mut self, s: f64) -> Local {
        match self.start {
            Some((at, l)) if at.to_bits() == s.to_bits() => l,
            _ => {
                let l = self.local(s);
                self.start = Some((s, l));
                l
            }
        }
    }

    #[inline]
    fn local(&mut self, s: f64) -> Local {
        let v: [f64; 9] = self.local.run(s);
        Local {
            r: Vector3::new(v[0], v[1], v[2]),
            r1: Vector3::new(v[3], v[4], v[5]),
            r2: Vector3::new(v[6], v[7], v[8]),
        }
    }

    /// `CurvePoint` from a `Local` already evaluated at `s` (as `Curve::complete`).
    #[inline]
    fn complete(&mut self, s: f64, l: &Local) -> CurvePoint {
        l.point(s, self.feed_forward.run(s))
    }
}

// ---- tracker -----------------------------------------------------------------------------------

/// Cheap global closest point along a tracked trajectory (the outer loop calls it at 100 Hz).
///
/// # Rule
///
/// Each call runs [`Curve::refine`] from the previous `s*`, then checks against the samples
/// cached at the last global search (the *anchor*: point `p_a`, time `t_a`) that
/// [`Curve::closest_global`] would find the same minimum; if the check fails it runs
/// `closest_global` (bit-identical result) and re-anchors.
///
/// Since the anchor, `p` moved by `|p - p_a|` and every curve point by at most `V (t - t_a)`, so
/// every sampled distance `d_i` changed by at most `sigma = |p - p_a| + V (t - t_a)`. The
/// difference of two neighbouring distances changes much less: its gradient is the difference of
/// two unit vectors, at most `2 c / (d_i + d_j - 2 sigma)` for a chord `c` (Dunkl-Williams), plus
/// how much the chord itself moved, `W (t - t_a)`. Sample `i` can be a sampled local minimum now
/// only if neither neighbour can still be certainly lower; that sets, per sample, the `sigma` at
/// which it becomes a *possible minimum*. `V` and `W` bound `|dr/dt|` and `|d2r/dsdt| x spacing`:
/// 1.5 times their largest values over the samples at nine times spanning the next 0.5 s, cached
/// for 0.25 s (an assumption on how fast the curve's motion changes; exact for the paper's curve,
/// whose `|dr/dt| <= 1 m/s`). The local result is returned when
///
/// 1. the run of possible minima at or next to it (the *zone*) spans at most 24 samples;
/// 2. every possible minimum outside the zone is farther than the local result `d` even in the
///    best case: `(d_i + d_j - 1.25 |r_j - r_i|) / 2 - sigma > d` for the segments next to it (a
///    point of a segment is within its arc length, taken as at most 1.25 chords, of both ends);
/// 3. the zone, sampled now (zone plus one sample each side), has exactly one sampled local
///    minimum, and the local result lies within one sample spacing of it;
///
/// and the anchor is younger than 100 calls and 0.25 s of curve time (`t >= t_a`). Otherwise, and
/// on the first call, after [`reset`], or when the curve's range or sampling differ from the
/// anchor's, the call searches globally. The result is `closest_global`'s, up to the rounding of
/// the Newton iterations. Cost per call: one local search, one comparison per cached sample and a
/// few positions; plus a global search when the anchor expires or the motion since it used up the
/// margin (on the paper's run at 100 Hz: every 25 calls, the age limit).
///
/// # Where the argmin is not unique
///
/// Near focal points (centres of curvature) and self-intersections the distance profile is flat
/// or has two equal minima: the zone grows or condition 2 or 3 fails, the tracker searches
/// globally, and its result jumps to the other branch exactly when `closest_global`'s does, which
/// is the correct global behaviour (the field is discontinuous there anyway).
///
/// Deterministic: the same sequence of calls gives the same bits. One tracker follows one curve;
/// [`reset`] it when the curve changes.
///
/// [`reset`]: ClosestPointTracker::reset
#[derive(Debug, Clone, Default)]
pub struct ClosestPointTracker {
    anchor: Option<Anchor>,
    /// Per sample: the `sigma` from which it may be a sampled local minimum, m.
    threshold: Vec<f64>,
    /// Per sample: lower bound on the distance over the segments next to it at the anchor, m.
    lower: Vec<f64>,
    /// Scratch buffer of the global search.
    scan: Vec<Sample>,
    /// Cached motion bounds.
    motion: Option<MotionBound>,
}

#[derive(Debug, Clone, Copy)]
struct Anchor {
    p: Vector3<f64>,
    t: f64,
    /// Bound on the curve's speed `|dr/dt|`, m/s.
    speed: f64,
    /// The last result.
    s: f64,
    calls: u32,
    /// What identifies the curve the cache belongs to.
    range: (f64, f64),
    samples: usize,
    closed: bool,
}

/// `|dr/dt| <= v` (m/s) and `|d2r/dsdt| spacing <= w` (m/s) for times in `[from, to]`.
#[derive(Debug, Clone, Copy)]
struct MotionBound {
    from: f64,
    to: f64,
    v: f64,
    w: f64,
}

impl ClosestPointTracker {
    /// A tracker with no point yet (the first search is global).
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the tracked branch: the next call searches globally.
    pub fn reset(&mut self) {
        self.anchor = None;
        self.motion = None;
    }

    /// The global closest point of `curve` to `p` at `t` (see the type's documentation).
    pub fn closest(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> CurvePoint {
        if let Some(local) = self.try_local(curve, p, t) {
            return local;
        }
        self.global(curve, p, t)
    }

    fn try_local(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> Option<CurvePoint> {
        let a = self.anchor.as_mut()?;
        let n = curve.samples;
        let same_curve = a.range == curve.s_range()
            && a.samples == n
            && a.closed == curve.closed
            && self.threshold.len() == n;
        if !same_curve {
            self.motion = None;
            return None;
        }
        let age = t - a.t;
        if a.calls >= TRACK_REFRESH_CALLS || !(0.0..=TRACK_MAX_AGE).contains(&age) {
            return None;
        }
        let local = curve.refine(p, t, a.s);
        let d = (p - local.r).norm();
        let sigma = (p - a.p).norm() + a.speed * age;
        let possible = |i: usize| self.threshold[i] <= sigma;
        // 1. The zone: the run of possible minima at or next to the local result.
        let j = curve.nearest_sample(local.s);
        let seed = [Some(j), curve.prev(j), curve.next(j)]
            .into_iter()
            .flatten()
            .find(|&i| possible(i))?;
        let (first, last, len) = zone_around(curve, seed, possible);
        if len > TRACK_MAX_ZONE {
            return None;
        }
        let in_zone = |i: usize| (i + n - first) % n < len;
        // 2. No possible minimum outside the zone can beat the local result.
        if (0..n).any(|i| possible(i) && !in_zone(i) && self.lower[i] - sigma <= d) {
            return None;
        }
        // 3. The zone, sampled now, has one sampled local minimum, next to the local result.
        let mut now = [(0usize, f64::NAN); TRACK_MAX_ZONE + 2];
        let mut m = 0;
        let before = curve.prev(first).filter(|&i| !in_zone(i));
        let after = curve
            .next(last)
            .filter(|&i| !in_zone(i) && Some(i) != before);
        // Positions at one `t`: the position tape fixed at `t`, with the samples' cached values
        // (the same bits as `Curve::position`).
        curve.pos.at_time(&curve.comps, t, |mut pos| {
            let mut push = |i: usize| {
                let r = pos.run_cached::<3>(&curve.pos_at_samples, i, curve.sample_s(i));
                let r = Vector3::from(r);
                now[m] = (i, (r - p).norm_squared());
                m += 1;
            };
            before.into_iter().for_each(&mut push);
            let mut i = first;
            for _ in 0..len {
                push(i);
                i = curve.next(i).unwrap_or(i);
            }
            after.into_iter().for_each(&mut push);
        });
        let now = &now[..m];
        let value = |i: usize| now.iter().find(|x| x.0 == i).map(|x| x.1);
        let mut minima = now.iter().filter(|&&(i, v)| {
            in_zone(i)
                && [curve.prev(i), curve.next(i)]
                    .into_iter()
                    .flatten()
                    .all(|nb| value(nb).is_some_and(|w| v <= w))
        });
        let (k, _) = *minima.next()?;
        if minima.next().is_some() {
            return None;
        }
        let gap = sample_gap(curve, local.s, k);
        if gap.is_nan() || gap > curve.spacing * (1.0 + 1e-9) {
            return None;
        }
        a.s = local.s;
        a.calls += 1;
        Some(local)
    }

    fn global(&mut self, curve: &Curve, p: &Vector3<f64>, t: f64) -> CurvePoint {
        curve.scan(p, t, &mut self.scan);
        let best = curve.best_of_scan(p, t, &self.scan);
        let motion = self.motion_bound(curve, t);
        // How much the chord of a segment can grow, and its two ends move apart, by `t_a + 0.5 s`.
        let chord_motion = motion.w * TRACK_MAX_AGE;
        let scan = &self.scan;
        let d = |i: usize| scan[i].d2.sqrt();
        let chord = |i: usize, j: usize| (scan[j].r - scan[i].r).norm();
        self.threshold.clear();
        self.lower.clear();
        for i in 0..scan.len() {
            let mut threshold = 0.0_f64;
            let mut lower = f64::INFINITY;
            for j in [curve.prev(i), curve.next(i)].into_iter().flatten() {
                lower = lower.min(0.5 * (d(i) + d(j) - TRACK_ARC_FACTOR * chord(i, j)));
                // `i` stays certainly above `j` while the change of `d_i - d_j`, at most
                // `sigma min(2, 2 c / (d_i + d_j - 2 sigma)) + chord_motion`, is below it.
                let e = d(i) - d(j) - chord_motion;
                if e > 0.0 {
                    let c = chord(i, j) + chord_motion;
                    let sum = d(i) + d(j);
                    threshold = threshold.max((0.5 * e).max(e * sum / (2.0 * (c + e))));
                } else if e.is_nan() {
                    threshold = f64::INFINITY; // NaN: never trust this sample
                }
            }
            self.threshold.push(threshold);
            self.lower.push(lower);
        }
        self.anchor = Some(Anchor {
            p: *p,
            t,
            speed: motion.v,
            s: best.s,
            calls: 0,
            range: curve.s_range(),
            samples: curve.samples,
            closed: curve.closed,
        });
        best
    }

    /// Motion bounds valid from `t` to `t + TRACK_MAX_AGE`: sampled over the samples at five times
    /// spanning `2 TRACK_MAX_AGE` and cached, so they are recomputed at most every
    /// `TRACK_MAX_AGE` of curve time.
    fn motion_bound(&mut self, curve: &Curve, t: f64) -> MotionBound {
        let still = MotionBound {
            from: f64::NEG_INFINITY,
            to: f64::INFINITY,
            v: 0.0,
            w: 0.0,
        };
        if !curve.moving {
            return still;
        }
        if let Some(m) = self.motion {
            if t >= m.from && t + TRACK_MAX_AGE <= m.to {
                return m;
            }
        }
        let span = 2.0 * TRACK_MAX_AGE;
        let (mut v, mut w) = (0.0_f64, 0.0_f64);
        let along = if curve.motion_varies_along {
            &self.scan[..]
        } else {
            &self.scan[..1]
        };
        for k in 0..=TRACK_MOTION_TIMES {
            let tk = t + span * k as f64 / TRACK_MOTION_TIMES as f64;
            for x in along {
                let ff: [f64; 6] = curve.run(&curve.feed_forward, x.s, tk);
                v = v.max(Vector3::new(ff[0], ff[1], ff[2]).norm());
                w = w.max(Vector3::new(ff[3], ff[4], ff[5]).norm());
            }
        }
        let m = MotionBound {
            from: t,
            to: t + span,
            v: TRACK_SPEED_FACTOR * v,
            w: TRACK_SPEED_FACTOR * w * curve.spacing,
        };
        self.motion = Some(m);
        m
    }
}

/// The run of samples `possible` holds for around `seed`: `(first, last, len)`, at most the
/// curve's samples long (a closed curve wraps).
fn zone_around(
    curve: &Curve,
    seed: usize,
    possible: impl Fn(usize) -> bool,
) -> (usize, usize, usize) {
    let n = curve.samples;
    let (mut first, mut last, mut len) = (seed, seed, 1);
    while len < n {
        match curve.prev(first) {
            Some(i) if possible(i) => (first, len) = (i, len + 1),
            _ => break,
        }
    }
    while len < n {
        match curve.next(last) {
            Some(i) if possible(i) => (last, len) = (i, len + 1),
            _ => break,
        }
    }
    (first, last, len)
}

/// How far `s` lies from sample `k` along the curve's parameter (the short way round on a
/// closed curve).
fn sample_gap(curve: &Curve, s: f64, k: usize) -> f64 {
    let gap = (s - curve.sample_s(k)).abs();
    if curve.closed {
        gap.min(curve.s_max - curve.s_min - gap)
    } else {
        gap
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::curve::tests::{circle, paper, ros, spec};
    use std::f64::consts::{PI, TAU};

    fn wrapped_diff(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(TAU);
        d.min(TAU - d)
    }

    /// The Jacobian's searches at one time, sharing their start: each the same bits as the
    /// search alone, and as the full evaluation at its result.
    #[test]
    fn searches_sharing_the_curve_at_one_time_give_the_bits_of_each_alone() {
        for c in [paper(), ros(), circle()] {
            for (t, s0) in [(0.0, 0.3), (7.31, 2.0), (55.5, 6.1)] {
                let centre = c.position(s0, t) + Vector3::new(0.4, -0.3, 0.2);
                let h = 1e-5;
                let points: Vec<Vector3<f64>> = (0..3)
                    .flat_map(|i| {
                        let mut d = Vector3::zeros();
                        d[i] = h;
                        [centre + d, centre - d]
                    })
                    .collect();
                let shared: Vec<CurvePoint> =
                    c.at_time(t, |at| points.iter().map(|p| at.refine(p, s0)).collect());
                for (p, cp) in points.iter().zip(&shared) {
                    let alone = c.at_time(t, |at| at.refine(p, s0));
                    assert_eq!(*cp, alone, "{p} at t = {t}");
                    assert_eq!(*cp, c.eval(cp.s, t), "{p} at t = {t}");
                }
            }
        }
    }

    /// Searches started from an earlier search's result at the same time
    /// (`CurveAt::start_from`, as the Jacobian's start from the centre's) give the bits of
    /// searches that evaluate their start.
    #[test]
    fn searches_started_from_a_search_result_give_the_bits_of_searches_that_evaluate_it() {
        for c in [paper(), ros(), circle()] {
            for (t, s0) in [(0.0, 0.3), (7.31, 2.0), (55.5, 6.1)] {
                let centre = c.position(s0, t) + Vector3::new(0.4, -0.3, 0.2);
                for found in [c.closest_global(&centre, t), c.refine(&centre, t, s0 + 0.2)] {
                    for d in [[1e-5, 0.0, 0.0], [0.0, -1e-5, 0.0], [0.0, 0.0, 1e-5]] {
                        let p = centre + Vector3::from(d);
                        let seeded = c.at_time(t, |at| {
                            at.start_from(&found);
                            at.refine(&p, found.s)
                        });
                        assert_eq!(seeded, c.refine(&p, t, found.s), "{p} at t = {t}");
                    }
                }
            }
        }
    }

    #[test]
    fn closest_point_on_circle_matches_radial_projection() {
        let c = circle();
        let points = [
            Vector3::new(30.0, 40.0, 5.0),   // far
            Vector3::new(-18.0, -9.0, 3.0),  // about 20 m from the origin, 10 from the curve
            Vector3::new(-25.0, 12.0, -6.0), // about 20 m from the curve
            Vector3::new(10.1, 0.05, 0.0),   // near
            Vector3::new(0.0, -9.99, 0.01),  // near, at s = 3 pi / 2
            Vector3::new(1.0, 0.001, 0.0),   // near the centre (focal point)
            Vector3::new(-9.9, -1e-9, 0.0),  // near the seam at s = pi
            Vector3::new(9.9, -1e-9, 0.0),   // just below the wrap point s = 0
        ];
        for p in points {
            let cp = c.closest_global(&p, 0.0);
            let s_exact = p.y.atan2(p.x).rem_euclid(TAU);
            let r_exact = 10.0 * Vector3::new(p.x, p.y, 0.0).normalize();
            assert!(
                wrapped_diff(cp.s, s_exact) < 1e-12,
                "{p}: {} vs {s_exact}",
                cp.s
            );
            assert!((cp.r - r_exact).norm() < 1e-10, "{p}");
            assert!((0.0..TAU).contains(&cp.s));
            assert_eq!(cp, c.eval(cp.s, 0.0));
        }
    }

    #[test]
    fn closest_point_on_open_line_matches_projection_and_clamps_at_the_ends() {
        // r(s) = a + s u, s in [-1, 2].
        let c = Curve::from_spec(&spec("1 + s", "2*s", "3 - 0.5*s", -1.0, 2.0, false)).unwrap();
        let a = Vector3::new(1.0, 0.0, 3.0);
        let u = Vector3::new(1.0, 2.0, -0.5);
        for p in [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2.0, 1.0, 7.0),
            Vector3::new(-30.0, 5.0, 1.0),
            Vector3::new(50.0, 60.0, 0.0),   // beyond s_max
            Vector3::new(-10.0, -40.0, 0.0), // beyond s_min
            Vector3::new(1.5, 1.0, 2.75),    // on the line
        ] {
            let s_free: f64 = (p - a).dot(&u) / u.norm_squared();
            let s_exact = s_free.clamp(-1.0, 2.0);
            for cp in [c.closest_global(&p, 0.0), c.refine(&p, 0.0, 0.3)] {
                assert!((cp.s - s_exact).abs() < 1e-12, "{p}: {} vs {s_exact}", cp.s);
                assert!((cp.r - (a + s_exact * u)).norm() < 1e-12);
            }
        }
        // Clamped exactly at the ends.
        assert_eq!(c.closest_global(&Vector3::new(50.0, 60.0, 0.0), 0.0).s, 2.0);
        assert_eq!(
            c.closest_global(&Vector3::new(-10.0, -40.0, 0.0), 0.0).s,
            -1.0
        );
        assert_eq!(c.refine(&Vector3::new(-10.0, -40.0, 0.0), 0.0, 1.9).s, -1.0);
    }

    /// Brute force over `n` uniform samples: (s, distance).
    fn dense(c: &Curve, p: &Vector3<f64>, t: f64, n: usize) -> (f64, f64) {
        let (lo, hi) = c.s_range();
        (0..n)
            .map(|k| {
                let s = lo + (hi - lo) * k as f64 / n as f64;
                (s, (p - c.position(s, t)).norm())
            })
            .fold((0.0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b })
    }

    #[test]
    fn closest_point_from_far_start_on_paper_curve_agrees_with_dense_sampling() {
        let c = paper();
        let cases = [
            (Vector3::new(20.0, -10.0, 5.0), 0.0), // the paper's p(0)
            (Vector3::new(20.0, -10.0, 5.0), 7.3),
            (Vector3::new(-15.0, 22.0, -30.0), 1.0),
            (Vector3::new(3.0, 0.5, -0.2), 2.0), // inside the loop, near the focal region
            (Vector3::new(0.0, 0.0, 12.0), 4.0),
            (Vector3::new(60.0, 1.0, 1.0), 0.5),
        ];
        for (p, t) in cases {
            let cp = c.closest_global(&p, t);
            let d = (p - cp.r).norm();
            let (s_b, d_b) = dense(&c, &p, t, 100_000);
            assert!(d <= d_b + 1e-12, "{p} t={t}: {d} > brute {d_b}");
            assert!(d >= d_b - 1e-6, "{p} t={t}");
            assert!(
                wrapped_diff(cp.s, s_b) < 2e-4,
                "{p} t={t}: s {} vs {s_b}",
                cp.s
            );
            // A stationary point: (r - p).r' = 0.
            assert!((cp.r - p).dot(&cp.dr_ds).abs() < 1e-9 * (1.0 + d));
        }
        let c = ros();
        for (p, t) in [
            (Vector3::new(4.0, -3.0, 0.0), 0.0),
            (Vector3::new(0.0, 0.0, 2.5), 0.0),
            (Vector3::new(-9.0, 6.0, 8.0), 0.0),
        ] {
            let cp = c.closest_global(&p, t);
            let (_, d_b) = dense(&c, &p, t, 100_000);
            let d = (p - cp.r).norm();
            assert!(d <= d_b + 1e-12 && d >= d_b - 1e-6, "{p}: {d} vs {d_b}");
        }
    }

    #[test]
    fn refine_converges_to_machine_precision_from_a_close_start() {
        let c = paper();
        let p = Vector3::new(1.0, 8.0, 7.0);
        let t = 1.5;
        let exact = c.closest_global(&p, t);
        for ds in [0.2, -0.1, 1e-3, 0.0] {
            let cp = c.refine(&p, t, exact.s + ds);
            assert!(
                wrapped_diff(cp.s, exact.s) < 1e-14,
                "from {ds}: {} vs {}",
                cp.s,
                exact.s
            );
            assert!((cp.r - p).dot(&cp.dr_ds).abs() < 1e-12);
        }
    }

    #[test]
    fn refine_wraps_on_closed_and_clamps_on_open_curves() {
        let c = circle();
        // Closest point at s = 0.05; start on the other side of the seam.
        let p = Vector3::new(12.0 * 0.05_f64.cos(), 12.0 * 0.05_f64.sin(), 0.0);
        let cp = c.refine(&p, 0.0, TAU - 0.1);
        assert!((cp.s - 0.05).abs() < 1e-13, "{}", cp.s);
        let cp = c.refine(&Vector3::new(12.0, -0.6, 0.0), 0.0, 0.1);
        assert!((0.0..TAU).contains(&cp.s) && (cp.s - (TAU - 0.05_f64.atan())).abs() < 1e-12);
        // Outside the range s0 is wrapped / clamped first.
        assert!((c.refine(&p, 0.0, 0.05 + 3.0 * TAU).s - 0.05).abs() < 1e-13);
        let line = Curve::from_spec(&spec("s", "0", "0", 0.0, 1.0, false)).unwrap();
        assert_eq!(line.refine(&Vector3::new(5.0, 1.0, 0.0), 0.0, 7.0).s, 1.0);
        assert_eq!(line.refine(&Vector3::new(5.0, 1.0, 0.0), 0.0, 0.2).s, 1.0);
        assert_eq!(line.refine(&Vector3::new(-5.0, 1.0, 0.0), 0.0, 0.7).s, 0.0);
    }

    fn agree(c: &Curve, tracked: &CurvePoint, p: &Vector3<f64>, t: f64) {
        let global = c.closest_global(p, t);
        let (dt, dg) = ((p - tracked.r).norm(), (p - global.r).norm());
        assert!(
            (dt - dg).abs() <= 1e-9 * (1.0 + dg),
            "t={t} p={p}: tracked {} d={dt}, global {} d={dg}",
            tracked.s,
            global.s
        );
    }

    thread_local! {
        /// `Curve::local` evaluations on this thread (the global search's refinements).
        pub(super) static LOCAL_EVALS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
    }

    /// The global search's refinement converges as Newton does, to a root of `g` within its
    /// rounding, from points near and far: a few evaluations per candidate, not a bisection of
    /// the bracket down to the tolerance once `g` is noise (the search used to take about 17 a
    /// candidate, 44 a point on the obstacle experiment's curve). Its distance is no more than
    /// a dense scan's.
    #[test]
    fn the_global_search_refines_each_candidate_in_a_few_evaluations_to_the_dense_minimum() {
        let mut u = crate::testing::uniform();
        for c in [paper(), ros(), circle()] {
            for t in [0.0, 7.31] {
                let dense: Vec<Vector3<f64>> = (0..20_000)
                    .map(|i| c.position(TAU * i as f64 / 20_000.0, t))
                    .collect();
                let (mut evals, n) = (0, 500);
                for _ in 0..n {
                    let p = Vector3::new(15.0 * u(), 15.0 * u(), 15.0 * u());
                    let before = LOCAL_EVALS.with(|e| e.get());
                    let cp = c.closest_global(&p, t);
                    evals += LOCAL_EVALS.with(|e| e.get()) - before;
                    let d = (cp.r - p).norm();
                    let d_dense = dense
                        .iter()
                        .map(|r| (r - p).norm())
                        .fold(f64::MAX, f64::min);
                    assert!(
                        d <= d_dense + 1e-12,
                        "p = {p}, t = {t}: {d} against {d_dense}"
                    );
                    let g = (cp.r - p).dot(&cp.dr_ds);
                    assert!(g.abs() <= 1e-11 * (1.0 + d), "p = {p}, t = {t}: g = {g:e}");
                }
                let per_point = evals as f64 / n as f64;
                assert!(
                    per_point <= 15.0,
                    "t = {t}: {per_point} evaluations a point"
                );
            }
        }
    }

    /// Many points at one time share the samples: each result the bits of the search alone.
    #[test]
    fn closest_global_each_gives_the_bits_of_closest_global() {
        let mut u = crate::testing::uniform();
        for c in [paper(), ros(), circle()] {
            for t in [0.0, 7.31, 55.5] {
                let points: Vec<Vector3<f64>> = (0..200)
                    .map(|_| Vector3::new(15.0 * u(), 15.0 * u(), 15.0 * u()))
                    .collect();
                for (p, each) in points.iter().zip(c.closest_global_each(&points, t)) {
                    assert_eq!(each, c.closest_global(p, t), "p = {p}, t = {t}");
                }
            }
        }
    }

    #[test]
    fn tracker_along_trajectories_always_agrees_with_closest_global() {
        // A vehicle converging to the moving paper curve from the paper's start, steered by a
        // simple field (eq. 13 without feed-forward), then a fast orbit of the ROS curve with a
        // wobbling offset.
        let c = paper();
        let mut tracker = ClosestPointTracker::new();
        let mut p = Vector3::new(20.0, -10.0, 5.0);
        let dt = 0.01;
        let mut locals = 0;
        for k in 0..6000 {
            let t = k as f64 * dt;
            let cp = tracker.closest(&c, &p, t);
            agree(&c, &cp, &p, t);
            if tracker.anchor.is_some_and(|a| a.calls > 0) {
                locals += 1;
            }
            let d = p - cp.r;
            let g = 2.0 / PI * (15.0 * d.norm()).atan();
            let h = (1.0 - g * g).sqrt();
            let v = 2.0 * (-g * d / d.norm().max(1e-12) + h * cp.dr_ds.normalize());
            p += v * dt;
        }
        assert!(
            locals > 5000,
            "the tracker should mostly stay local, {locals}"
        );

        let c = ros();
        let mut tracker = ClosestPointTracker::new();
        for k in 0..4000 {
            let t = k as f64 * 0.01;
            let s = 0.9 * t;
            let off = 0.8 * (1.3 * t).sin();
            let p = c.position(s, t) + Vector3::new(off, 0.5 * off, 0.3 * (0.7 * t).cos());
            let cp = tracker.closest(&c, &p, t);
            agree(&c, &cp, &p, t);
        }
    }

    #[test]
    fn tracker_jumps_branches_with_closest_global_where_the_argmin_is_not_unique() {
        // Across the major axis of an ellipse, inside its evolute: two symmetric closest points
        // at s = +-1.075; and through (next to) the centre of a circle.
        let ellipse = Curve::from_spec(&spec("5*cos(s)", "2*sin(s)", "0", 0.0, TAU, true)).unwrap();
        let line = |k: usize| Vector3::new(2.0, -1.0 + 0.005 * k as f64 + 0.0025, 0.0);
        let across_centre = |k: usize| Vector3::new(14.9625 - 0.075 * k as f64, 1e-3, 0.0);
        for (c, path) in [
            (ellipse, &line as &dyn Fn(usize) -> Vector3<f64>),
            (circle(), &across_centre),
        ] {
            let mut tracker = ClosestPointTracker::new();
            let mut jumps = 0;
            let mut last_s = None;
            for k in 0..400 {
                let p = path(k);
                let cp = tracker.closest(&c, &p, 0.0);
                agree(&c, &cp, &p, 0.0);
                if let Some(s0) = last_s {
                    jumps += usize::from(wrapped_diff(cp.s, s0) > 1.0);
                }
                last_s = Some(cp.s);
            }
            assert_eq!(jumps, 1);
        }
    }

    #[test]
    fn tracker_is_deterministic_and_reset_restarts_globally() {
        let c = paper();
        let run = || {
            let mut tr = ClosestPointTracker::new();
            (0..500)
                .map(|k| {
                    let t = 0.01 * k as f64;
                    let p = Vector3::new(3.0 * t.sin(), 11.0 * (0.3 * t).cos(), 4.0 + t);
                    let cp = tr.closest(&c, &p, t);
                    (cp.s.to_bits(), cp.r.map(f64::to_bits))
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        let mut tr = ClosestPointTracker::new();
        let p = Vector3::new(0.0, 10.5, 0.0);
        tr.closest(&c, &p, 0.0);
        tr.reset();
        // After a reset the result is the global search, bit for bit.
        let q = Vector3::new(0.0, -10.5, 0.2);
        assert_eq!(tr.closest(&c, &q, 0.1), c.closest_global(&q, 0.1));
    }

    #[test]
    fn non_finite_inputs_do_not_panic() {
        let c = paper();
        let nan = Vector3::new(f64::NAN, 0.0, 0.0);
        let _ = c.closest_global(&nan, 0.0);
        let _ = c.refine(&nan, 0.0, 1.0);
        let _ = c.refine(&Vector3::zeros(), f64::NAN, f64::NAN);
        let mut tr = ClosestPointTracker::new();
        let _ = tr.closest(&c, &nan, 0.0);
        let _ = tr.closest(&c, &Vector3::new(1.0, 2.0, 3.0), f64::INFINITY);
        let inf = Vector3::repeat(f64::INFINITY);
        let _ = tr.closest(&c, &inf, 1.0);
    }

    #[test]
    fn tracker_agrees_on_open_rotating_and_self_intersecting_curves() {
        let dt = 0.01;
        // An open parabola, the point running past both ends.
        let parabola = Curve::from_spec(&spec("s", "0.2*s^2", "0", -5.0, 5.0, false)).unwrap();
        // A circle rotating in its plane and bobbing (d2r/dsdt != 0).
        let rotating = Curve::from_spec(&spec(
            "10*cos(s + 0.3*t)",
            "10*sin(s + 0.3*t)",
            "sin(t)",
            0.0,
            TAU,
            true,
        ))
        .unwrap();
        // A figure eight, crossing itself at the origin.
        let eight =
            Curve::from_spec(&spec("10*sin(s)", "5*sin(2*s)", "0", 0.0, TAU, true)).unwrap();
        type Path = fn(f64) -> Vector3<f64>;
        let cases: [(Curve, Path); 3] = [
            (parabola, |t| {
                Vector3::new(-8.0 + 0.4 * t, 2.0 + (0.7 * t).sin(), 0.5)
            }),
            (rotating, |t| {
                Vector3::new(9.0 * (0.5 * t).cos(), 9.0 * (0.5 * t).sin(), 0.3 * t.cos())
            }),
            (eight, |t| {
                Vector3::new(10.0 * (0.4 * t).sin(), 5.0 * (0.8 * t).sin() + 0.3, 0.2)
            }),
        ];
        for (c, path) in cases {
            let mut tracker = ClosestPointTracker::new();
            for k in 0..4000 {
                let t = k as f64 * dt;
                let p = path(t);
                let cp = tracker.closest(&c, &p, t);
                agree(&c, &cp, &p, t);
            }
        }
    }

    /// `cargo test -p igc-core --release --lib curve::closest::tests::bench -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn bench_eval_position_and_closest_point() {
        use std::hint::black_box;
        use std::time::Instant;
        let c = paper();
        let n = 2_000_000;
        let time = |name: &str, n: usize, f: &mut dyn FnMut(usize)| {
            let start = Instant::now();
            for i in 0..n {
                f(i);
            }
            let ns = start.elapsed().as_nanos() as f64 / n as f64;
            println!("{name}: {ns:.1} ns/call");
        };
        let mut acc = 0.0;
        time("position (paper curve)", n, &mut |i| {
            acc += black_box(c.position(black_box(i as f64 * 1e-6), 0.3)).x;
        });
        time("eval (paper curve)", n, &mut |i| {
            acc += black_box(c.eval(black_box(i as f64 * 1e-6), 0.3)).dr_ds.x;
        });
        time("closest_global (paper curve)", 20_000, &mut |i| {
            let p = Vector3::new(20.0, -10.0 + 1e-3 * i as f64, 5.0);
            acc += black_box(c.closest_global(&p, 0.3)).s;
        });
        let mut tr = ClosestPointTracker::new();
        let mut p = Vector3::new(20.0, -10.0, 5.0);
        let mut per_call = Vec::with_capacity(60_000);
        for k in 0..60_000 {
            let t = (k % 6000) as f64 * 0.01;
            if k % 6000 == 0 {
                p = Vector3::new(20.0, -10.0, 5.0);
                tr.reset();
            }
            let start = Instant::now();
            let cp = tr.closest(&c, black_box(&p), t);
            per_call.push(start.elapsed().as_nanos() as f64);
            let d = p - cp.r;
            let g = 2.0 / PI * (15.0 * d.norm()).atan();
            let h = (1.0 - g * g).sqrt();
            p += 0.02 * (-g * d / d.norm().max(1e-12) + h * cp.dr_ds.normalize());
        }
        let mean = per_call.iter().sum::<f64>() / per_call.len() as f64;
        per_call.sort_by(f64::total_cmp);
        println!(
            "tracked closest (paper run, 100 Hz): mean {mean:.0} ns, median {:.0} ns, 99% {:.0} ns, \
             max {:.0} ns",
            per_call[per_call.len() / 2],
            per_call[per_call.len() * 99 / 100],
            per_call[per_call.len() - 1]
        );
        let s0 = c.closest_global(&Vector3::new(0.0, 10.2, 0.1), 0.0).s;
        time("refine from a warm start", 200_000, &mut |i| {
            let p = Vector3::new(0.0, 10.2, 0.1 + 1e-7 * (i % 100) as f64);
            acc += black_box(c.refine(&p, 0.0, s0)).s;
        });
        println!("{acc}");
    }
}
