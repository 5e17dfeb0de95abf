//! Wind: a mean wind plus Dryden turbulence, the model PX4's and RotorPy's simulators fly.
//!
//! The gusts are the MIL-F-8785C low-altitude Dryden spectra (MIL-HDBK-1797 gives the same
//! ones with `L_v`, `L_w` written as half-lengths), in a frozen turbulence field that passes
//! the vehicle at speed `V` (Taylor's hypothesis, `omega = Omega V`). One-sided, in
//! (m/s)^2/(rad/s):
//!
//! - longitudinal: `Phi_u(w) = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)`,
//! - lateral and vertical: `Phi_v(w) = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) /
//!   (1 + (L_v w / V)^2)^2`, and the same in `w` with `L_w`, `sigma_w`.
//!
//! Each is a shaping filter driven by seeded white noise, discretised exactly at the plant step
//! (the sampled process has the continuous one's covariance at every lag), started from its
//! stationary distribution. The longitudinal axis is the mean wind's horizontal direction
//! (world `x` without one), the lateral one is horizontal to its left, the vertical one is
//! world `z`. Docs: docs/src/scenarios.md, "Wind".

use crate::spec::{TurbulenceLevel, WindSpec};
use nalgebra::{Matrix2, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// m per ft.
pub const FOOT: f64 = 0.3048;
/// m/s per knot.
pub const KNOT: f64 = 1852.0 / 3600.0;
/// The low-altitude model's range of heights above ground, m (10 to 1000 ft).
pub const LOW_ALTITUDE_M: (f64, f64) = (10.0 * FOOT, 1000.0 * FOOT);
/// The smallest default `V`, m/s: without a mean wind the frozen field would not move (RotorPy
/// and wind-dynamics take 1 m/s).
pub const MIN_DEFAULT_SPEED: f64 = 1.0;

/// The wind at 20 ft of the standard's intensity presets, m/s.
pub fn wind_at_20ft(level: TurbulenceLevel) -> f64 {
    KNOT * match level {
        TurbulenceLevel::None => 0.0,
        TurbulenceLevel::Light => 15.0,
        TurbulenceLevel::Moderate => 30.0,
        TurbulenceLevel::Severe => 45.0,
    }
}

/// MIL-F-8785C low altitude: `0.177 + 0.000823 h` for `h` in ft.
fn low_altitude_factor(altitude_m: f64) -> f64 {
    0.177 + 0.000823 * (altitude_m / FOOT)
}

/// Scale lengths `[L_u, L_v, L_w]`, m, at `altitude_m` above ground (MIL-F-8785C:
/// `L_w = h`, `L_u = L_v = h / (0.177 + 0.000823 h)^1.2`, `h` in ft).
pub fn low_altitude_scale_lengths(altitude_m: f64) -> [f64; 3] {
    let l_uv = altitude_m / low_altitude_factor(altitude_m).powf(1.2);
    [l_uv, l_uv, altitude_m]
}

/// Intensities `[sigma_u, sigma_v, sigma_w]`, m/s, for the wind `w20` at 20 ft, at
/// `altitude_m` (MIL-F-8785C: `sigma_w = 0.1 W20`, `sigma_u = sigma_v = sigma_w /
/// (0.177 + 0.000823 h)^0.4`).
pub fn low_altitude_sigmas(w20: f64, altitude_m: f64) -> [f64; 3] {
    let sigma_w = 0.1 * w20;
    let sigma_uv = sigma_w / low_altitude_factor(altitude_m).powf(0.4);
    [sigma_uv, sigma_uv, sigma_w]
}

/// The longitudinal spectrum `Phi_u`, one-sided, (m/s)^2/(rad/s), at `omega` rad/s.
pub fn psd_longitudinal(sigma: f64, scale_length: f64, speed: f64, omega: f64) -> f64 {
    let x = scale_length * omega / speed;
    sigma * sigma * 2.0 * scale_length / (PI * speed) / (1.0 + x * x)
}

/// The lateral and vertical spectrum `Phi_v` (`Phi_w`), one-sided, (m/s)^2/(rad/s).
pub fn psd_transverse(sigma: f64, scale_length: f64, speed: f64, omega: f64) -> f64 {
    let x2 = (scale_length * omega / speed).powi(2);
    sigma * sigma * scale_length / (PI * speed) * (1.0 + 3.0 * x2) / (1.0 + x2).powi(2)
}

/// A `[wind]` table resolved: every default taken.
#[derive(Debug, Clone, PartialEq)]
pub struct WindParams {
    /// World frame, m/s.
    pub mean: Vector3<f64>,
    /// `[sigma_u, sigma_v, sigma_w]`, m/s.
    pub sigma: [f64; 3],
    /// `[L_u, L_v, L_w]`, m.
    pub scale_length: [f64; 3],
    /// The frozen field's speed past the vehicle, m/s.
    pub speed: f64,
    /// The white noise's seed.
    pub seed: u64,
}

impl WindParams {
    /// The wind of `spec` (checked: `crate::scenario`); `start_height` (m, the initial `z`) is
    /// the altitude when the table gives none.
    pub fn from_spec(spec: &WindSpec, start_height: f64) -> WindParams {
        let (lo, hi) = LOW_ALTITUDE_M;
        let altitude = spec.altitude.unwrap_or(start_height.clamp(lo, hi));
        let mean = Vector3::from(spec.mean);
        WindParams {
            mean,
            sigma: spec
                .sigma
                .unwrap_or_else(|| low_altitude_sigmas(wind_at_20ft(spec.turbulence), altitude)),
            scale_length: spec
                .scale_length
                .unwrap_or_else(|| low_altitude_scale_lengths(altitude)),
            speed: spec.speed.unwrap_or(mean.norm().max(MIN_DEFAULT_SPEED)),
            seed: spec.seed,
        }
    }

    /// Does it gust (any intensity above zero)?
    pub fn turbulent(&self) -> bool {
        self.sigma.iter().any(|s| *s > 0.0)
    }
}

/// The longitudinal shaping filter, exact over a step: `y' = e^(-dt/T) y + sigma sqrt(1 -
/// e^(-2 dt/T)) n` with `T = L_u / V` (an Ornstein-Uhlenbeck process of variance `sigma^2`).
#[derive(Debug, Clone)]
struct FirstOrder {
    decay: f64,
    noise_gain: f64,
    y: f64,
}

impl FirstOrder {
    fn new(sigma: f64, time_constant: f64, dt: f64, n0: f64) -> Self {
        FirstOrder {
            decay: (-dt / time_constant).exp(),
            noise_gain: sigma * (-(-2.0 * dt / time_constant).exp_m1()).sqrt(),
            y: sigma * n0,
        }
    }

    fn advance(&mut self, n: f64) {
        self.y = self.decay * self.y + self.noise_gain * n;
    }
}

/// The transverse shaping filter `(1 + sqrt(3) T s) / (1 + T s)^2`, `T = L / V`, as
/// `x'' + (2/T) x' + x / T^2 = q n(t)` with output `y = (x + sqrt(3) T x') / T^2`, exact over
/// a step: `x_{k+1} = Phi x_k + w_k`, `w_k ~ N(0, Q)`, with `Q` the integral of the noise's
/// response over the step (intensity `q = sigma^2 T` gives `var y = sigma^2`).
#[derive(Debug, Clone)]
struct SecondOrder {
    transition: Matrix2<f64>,
    /// Lower Cholesky factor of `Q`.
    noise_factor: Matrix2<f64>,
    output: Vector2<f64>,
    x: Vector2<f64>,
}

/// Past this many time constants per step the filter's state forgets itself within a step (to
/// `e^-40`), and the quadrature would need more pieces than it is worth.
const WHITE_AT_STEPS: f64 = 40.0;

/// Nodes and weights of 5-point Gauss-Legendre quadrature on [-1, 1].
const GAUSS_5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_47),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_47),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_08),
    (0.906_179_845_938_664, 0.236_926_885_056_189_08),
];

impl SecondOrder {
    fn new(sigma: f64, time_constant: f64, dt: f64, n0: [f64; 2]) -> Self {
        let t = time_constant;
        let q = sigma * sigma * t;
        // e^(A tau) B = e^(-tau/T) [tau, 1 - tau/T] (a double pole at -1/T).
        let response = |tau: f64| (-tau / t).exp() * Vector2::new(tau, 1.0 - tau / t);
        // The stationary covariance: diag(q T^3 / 4, q T / 4).
        let stationary = Vector2::new(q * t.powi(3) / 4.0, q * t / 4.0);
        let output = Vector2::new(1.0, 3f64.sqrt() * t) / (t * t);
        let x = stationary.map(f64::sqrt).component_mul(&Vector2::from(n0));
        if dt > WHITE_AT_STEPS * t {
            // Uncorrelated from one step to the next (to e^-40): fresh stationary draws.
            return SecondOrder {
                transition: Matrix2::zeros(),
                noise_factor: Matrix2::from_diagonal(&stationary.map(f64::sqrt)),
                output,
                x,
            };
        }
        let a_shift = Matrix2::new(1.0 / t, 1.0, -1.0 / (t * t), -1.0 / t);
        let transition = (-dt / t).exp() * (Matrix2::identity() + a_shift * dt);
        // Q = q * integral over [0, dt] of r r^T: Gauss-Legendre on pieces short enough
        // against T that the exponential is a polynomial to the last bit (a closed form or
        // `P - Phi P Phi^T` would cancel catastrophically for dt << T).
        let pieces = (10.0 * dt / t).ceil().max(1.0) as usize;
        let h = dt / pieces as f64;
        let mut cov = Matrix2::zeros();
        for i in 0..pieces {
            let mid = (i as f64 + 0.5) * h;
            for (node, weight) in GAUSS_5 {
                let r = response(mid + 0.5 * h * node);
                cov += (0.5 * h * weight * q) * r * r.transpose();
            }
        }
        let l11 = cov[(0, 0)].sqrt();
        let l21 = if l11 > 0.0 { cov[(1, 0)] / l11 } else { 0.0 };
        let l22 = (cov[(1, 1)] - l21 * l21).max(0.0).sqrt();
        SecondOrder {
            transition,
            noise_factor: Matrix2::new(l11, 0.0, l21, l22),
            output,
            x,
        }
    }

    fn y(&self) -> f64 {
        self.output.dot(&self.x)
    }

    fn advance(&mut self, n: [f64; 2]) {
        self.x = self.transition * self.x + self.noise_factor * Vector2::from(n);
    }
}

/// The gusts' three filters and their noise.
#[derive(Debug, Clone)]
struct Dryden {
    u: FirstOrder,
    v: SecondOrder,
    w: SecondOrder,
    rng: ChaCha8Rng,
    /// World directions of the longitudinal and lateral axes.
    longitudinal: Vector3<f64>,
    lateral: Vector3<f64>,
}

/// The wind over a flight: `velocity` is held over a plant step, `advance` moves it one step.
#[derive(Debug, Clone)]
pub struct Wind {
    mean: Vector3<f64>,
    gusts: Option<Dryden>,
    velocity: Vector3<f64>,
}

impl Wind {
    /// The wind of `params`, stepped every `dt` s, at its first step.
    pub fn new(params: &WindParams, dt: f64) -> Wind {
        let gusts = params.turbulent().then(|| {
            let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
            let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
            let [s_u, s_v, s_w] = params.sigma;
            let [l_u, l_v, l_w] = params.scale_length;
            let v = params.speed;
            let (u0, v0, w0) = (n(), [n(), n()], [n(), n()]);
            let horizontal = Vector3::new(params.mean.x, params.mean.y, 0.0);
            let longitudinal = horizontal.try_normalize(1e-9).unwrap_or_else(Vector3::x);
            Dryden {
                u: FirstOrder::new(s_u, l_u / v, dt, u0),
                v: SecondOrder::new(s_v, l_v / v, dt, v0),
                w: SecondOrder::new(s_w, l_w / v, dt, w0),
                rng,
                longitudinal,
                lateral: Vector3::z().cross(&longitudinal),
            }
        });
        let mut wind = Wind {
            mean: params.mean,
            gusts,
            velocity: params.mean,
        };
        wind.update_velocity();
        wind
    }

    /// The wind now, world frame, m/s.
    pub fn velocity(&self) -> Vector3<f64> {
        self.velocity
    }

    /// The gusts now along the longitudinal, lateral and vertical axes, m/s (zeros without
    /// turbulence).
    pub fn gust(&self) -> [f64; 3] {
        self.gusts
            .as_ref()
            .map_or([0.0; 3], |g| [g.u.y, g.v.y(), g.w.y()])
    }

    /// One step on: five fresh normal draws, in the same order every step.
    pub fn advance(&mut self) {
        if let Some(g) = &mut self.gusts {
            let mut draw = || -> f64 { StandardNormal.sample(&mut g.rng) };
            let n = [draw(), draw(), draw(), draw(), draw()];
            g.u.advance(n[0]);
            g.v.advance([n[1], n[2]]);
            g.w.advance([n[3], n[4]]);
        }
        self.update_velocity();
    }

    fn update_velocity(&mut self) {
        if let Some(g) = &self.gusts {
            let [u, v, w] = [g.u.y, g.v.y(), g.w.y()];
            self.velocity = self.mean + u * g.longitudinal + v * g.lateral + w * Vector3::z();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// In-place radix-2 FFT of `(re, im)` (length a power of two).
    fn fft(re: &mut [f64], im: &mut [f64]) {
        let n = re.len();
        let mut j = 0;
        for i in 1..n {
            let mut bit = n >> 1;
            while j & bit != 0 {
                j ^= bit;
                bit >>= 1;
            }
            j |= bit;
            if i < j {
                re.swap(i, j);
                im.swap(i, j);
            }
        }
        let mut len = 2;
        while len <= n {
            let (ws, wc) = (-2.0 * PI / len as f64).sin_cos();
            for start in (0..n).step_by(len) {
                let (mut cr, mut ci) = (1.0, 0.0);
                for k in 0..len / 2 {
                    let (a, b) = (start + k, start + k + len / 2);
                    let (tr, ti) = (re[b] * cr - im[b] * ci, re[b] * ci + im[b] * cr);
                    re[b] = re[a] - tr;
                    im[b] = im[a] - ti;
                    re[a] += tr;
                    im[a] += ti;
                    (cr, ci) = (cr * wc - ci * ws, cr * ws + ci * wc);
                }
            }
            len <<= 1;
        }
    }

    /// The periodogram of `x` (sampled every `dt`) averaged over Hann-windowed segments of `n`
    /// samples overlapping by half (Welch), one-sided, (m/s)^2/Hz, at every bin
    /// (`f = k / (n dt)`).
    fn welch(x: &[f64], n: usize, dt: f64) -> Vec<f64> {
        let window: Vec<f64> = (0..n)
            .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos())
            .collect();
        let power: f64 = window.iter().map(|w| w * w).sum();
        let mut sums = vec![0.0; n / 2];
        let mut segments = 0;
        let mut start = 0;
        while start + n <= x.len() {
            let seg = &x[start..start + n];
            let mean = seg.iter().sum::<f64>() / n as f64;
            let mut re: Vec<f64> = seg
                .iter()
                .zip(&window)
                .map(|(s, w)| (s - mean) * w)
                .collect();
            let mut im = vec![0.0; n];
            fft(&mut re, &mut im);
            for (k, sum) in sums.iter_mut().enumerate() {
                *sum += (re[k] * re[k] + im[k] * im[k]) * 2.0 * dt / power;
            }
            segments += 1;
            start += n / 2;
        }
        sums.iter().map(|s| s / segments as f64).collect()
    }

    /// Over a long seeded record the gusts have the Dryden spectra (within 10 % averaged over
    /// each band, far enough below the Nyquist rate that aliasing is under 1 %) and the
    /// variances sigma^2 (within 5 %).
    #[test]
    fn the_gusts_have_the_dryden_spectra_and_variances() {
        let params = WindParams {
            mean: Vector3::new(0.0, 8.0, 0.0),
            sigma: [1.5, 1.0, 0.7],
            scale_length: [20.0, 10.0, 5.0],
            speed: 8.0,
            seed: 7,
        };
        let dt = 0.02;
        let mut wind = Wind::new(&params, dt);
        let samples = 1_000_000;
        let mut record = [vec![], vec![], vec![]];
        for _ in 0..samples {
            let g = wind.gust();
            for (r, v) in record.iter_mut().zip(g) {
                r.push(v);
            }
            // The gusts sit on the axes of the mean wind: along +y, lateral is -x.
            let expected = params.mean + Vector3::new(-g[1], g[0], g[2]);
            assert!((wind.velocity() - expected).norm() < 1e-12);
            wind.advance();
        }
        let n = 4096;
        let df = 1.0 / (n as f64 * dt);
        // Bands in Hz: below, at and above the corners (V / (2 pi L) = 0.06 to 0.25 Hz), up
        // to where the aliases of a 25 Hz Nyquist rate add about 1 %.
        let bands = [(0.05, 0.1), (0.1, 0.2), (0.3, 0.6), (1.0, 2.0), (2.0, 4.0)];
        for (axis, r) in record.iter().enumerate() {
            let var = r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64;
            let s2 = params.sigma[axis].powi(2);
            assert!(
                (var / s2 - 1.0).abs() < 0.05,
                "axis {axis}: var {var} vs {s2}"
            );
            let psd = welch(r, n, dt);
            for (lo, hi) in bands {
                let bins: Vec<usize> =
                    ((lo / df).ceil() as usize..=(hi / df).floor() as usize).collect();
                let measured: f64 = bins.iter().map(|&k| psd[k]).sum();
                let model: f64 = bins
                    .iter()
                    .map(|&k| {
                        let omega = 2.0 * PI * k as f64 * df;
                        let (s, l, v) = (params.sigma[axis], params.scale_length[axis], 8.0);
                        // One-sided per Hz = 2 pi times per rad/s.
                        2.0 * PI
                            * if axis == 0 {
                                psd_longitudinal(s, l, v, omega)
                            } else {
                                psd_transverse(s, l, v, omega)
                            }
                    })
                    .sum();
                let ratio = measured / model;
                assert!(
                    (ratio - 1.0).abs() < 0.10,
                    "axis {axis}, {lo}-{hi} Hz: measured / model = {ratio}"
                );
            }
        }
    }

    /// The filters are exact at any step: the variance holds at the plant's 1 ms step against
    /// a long scale length (where `P - Phi P Phi^T` would have cancelled to noise), and the
    /// one-step correlation is the continuous one's.
    #[test]
    fn the_discretisation_is_exact_at_a_short_step() {
        let params = WindParams {
            mean: Vector3::zeros(),
            sigma: [0.0, 1.0, 0.0],
            scale_length: [1.0, 60.0, 1.0],
            speed: 1.0,
            seed: 3,
        };
        let f = SecondOrder::new(1.0, 60.0, 1e-3, [0.0, 0.0]);
        // Stationary: Phi P Phi^T + Q = P, so the variance of y stays 1 step after step.
        let p = Matrix2::new(60f64.powi(4) / 4.0, 0.0, 0.0, 60f64.powi(2) / 4.0);
        let q = f.noise_factor * f.noise_factor.transpose();
        let next = f.transition * p * f.transition.transpose() + q;
        assert!(((next - p).norm() / p.norm()) < 1e-12, "{next} vs {p}");
        assert!((f.output.dot(&(p * f.output)) - 1.0).abs() < 1e-12);
        // Two winds of one seed are the same wind; another seed is another.
        let mut a = Wind::new(&params, 1e-3);
        let mut b = Wind::new(&params, 1e-3);
        let mut c = Wind::new(&WindParams { seed: 4, ..params }, 1e-3);
        for _ in 0..100 {
            a.advance();
            b.advance();
            c.advance();
        }
        assert_eq!(a.velocity(), b.velocity());
        assert_ne!(a.velocity(), c.velocity());
    }

    /// A scale length far below the step's (a sweep's corner): built at once, white at the
    /// step, with the variance sigma^2.
    #[test]
    fn a_scale_length_far_below_a_step_gives_white_gusts_of_the_same_variance() {
        let params = WindParams {
            mean: Vector3::zeros(),
            sigma: [2.0, 2.0, 2.0],
            scale_length: [1e-9; 3],
            speed: 1e3,
            seed: 1,
        };
        let mut wind = Wind::new(&params, 1e-3);
        let n = 20_000;
        let mut sums = [0.0; 3];
        for _ in 0..n {
            wind.advance();
            for (s, g) in sums.iter_mut().zip(wind.gust()) {
                *s += g * g / n as f64;
            }
        }
        for s in sums {
            assert!((s / 4.0 - 1.0).abs() < 0.05, "variance {s}");
        }
    }

    #[test]
    fn the_standards_low_altitude_values() {
        // At 1000 ft the scale lengths are all 1000 ft and the intensities equal.
        let h = 1000.0 * FOOT;
        let l = low_altitude_scale_lengths(h);
        assert!((l[0] / h - 1.0).abs() < 1e-3 && l[2] == h, "{l:?}");
        let s = low_altitude_sigmas(wind_at_20ft(TurbulenceLevel::Moderate), h);
        assert!((s[0] / s[2] - 1.0).abs() < 1e-3, "{s:?}");
        assert!((s[2] - 0.1 * 30.0 * KNOT).abs() < 1e-12);
        // Near the ground the horizontal gusts are longer and stronger than the vertical ones.
        let l = low_altitude_scale_lengths(10.0);
        let s = low_altitude_sigmas(10.0, 10.0);
        assert!(l[0] > 5.0 * l[2] && s[0] > 1.5 * s[2], "{l:?} {s:?}");
    }
}
