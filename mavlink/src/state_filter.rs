//! A state filter for quantised link states (`hil.state_filter = "kalman"`): per world axis, a
//! Kalman filter on the constant-acceleration model with white jerk, measuring position and
//! velocity; attitude and rates pass through.
//!
//! Per axis, state `x = [p, v, a]`, step `h` (from the states' `time_usec`):
//!
//! ```text
//! x' = F x + w,   F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]
//! Q = q [[h^5/20, h^4/8, h^3/6], [h^4/8, h^3/3, h^2/2], [h^3/6, h^2/2, h]]   (white jerk, PSD q)
//! z = [p, v] + e,  R = diag(sigma_p^2, sigma_v^2)
//! ```
//!
//! `HIL_STATE_QUATERNION` rounds position to 1e-7 deg (1.11 cm north, 0.75 cm east at PX4's
//! home) and 1 mm up, velocity to 1 cm/s: a uniform error of step `s` has the standard deviation
//! `s / sqrt 12`, the default `sigma_p` per axis and `sigma_v`. The first state initialises the
//! filter (position and velocity as measured, acceleration 0 with a variance of `(10 m/s^2)^2`).
//!
//! The model tracks a constant acceleration without a steady-state error, so a ramp or a
//! parabola is followed without lag once the filter has settled; what it costs is a delay on a
//! change of acceleration, measured by [`latency`] and reported in `hil.json`.

use crate::hil::LinkState;
#[cfg(test)]
use igc::scenario::DEFAULT_FILTER_JERK_PSD;
use igc::scenario::{HilSpec, Home, StateFilterKind, SQRT_12};
use nalgebra::{Matrix2, Matrix2x3, Matrix3, Matrix3x2, Vector2, Vector3};
use serde::Serialize;

/// Initial acceleration variance, (m/s^2)^2: nothing is known of it at the first state.
const INITIAL_ACCEL_VAR: f64 = 100.0;

/// The filter of one world axis.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisKalman {
    /// `[p, v, a]`, m, m/s, m/s^2.
    pub x: Vector3<f64>,
    /// State covariance.
    pub p: Matrix3<f64>,
    /// White-jerk PSD, (m/s^3)^2 / Hz.
    pub jerk_psd: f64,
    /// Measurement covariance of `[p, v]`.
    pub r: Matrix2<f64>,
    /// Variance of an acceleration measurement, (m/s^2)^2.
    pub r_accel: f64,
    /// The last update's gain.
    pub gain: Matrix3x2<f64>,
    started: bool,
}

fn h_matrix() -> Matrix2x3<f64> {
    Matrix2x3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
}

/// Transition and white-jerk process noise of a step `h`, s.
pub fn transition(h: f64, jerk_psd: f64) -> (Matrix3<f64>, Matrix3<f64>) {
    let f = Matrix3::new(1.0, h, 0.5 * h * h, 0.0, 1.0, h, 0.0, 0.0, 1.0);
    let (h2, h3) = (h * h, h * h * h);
    let (h4, h5) = (h3 * h, h3 * h2);
    #[rustfmt::skip]
    let q = Matrix3::new(
        h5 / 20.0, h4 / 8.0, h3 / 6.0,
        h4 / 8.0, h3 / 3.0, h2 / 2.0,
        h3 / 6.0, h2 / 2.0, h,
    ) * jerk_psd;
    (f, q)
}

impl AxisKalman {
    /// One axis: white-jerk spectral density `jerk_psd`, position and velocity measurement
    /// standard deviations `sigma_p` (m) and `sigma_v` (m/s); it starts at the first
    /// measurement.
    pub fn new(jerk_psd: f64, sigma_p: f64, sigma_v: f64) -> AxisKalman {
        AxisKalman {
            x: Vector3::zeros(),
            p: Matrix3::zeros(),
            jerk_psd,
            r: Matrix2::new(sigma_p * sigma_p, 0.0, 0.0, sigma_v * sigma_v),
            r_accel: INITIAL_ACCEL_VAR,
            gain: Matrix3x2::zeros(),
            started: false,
        }
    }

    /// With an acceleration measurement of standard deviation `sigma_a`, m/s^2.
    pub fn with_accel(mut self, sigma_a: f64) -> AxisKalman {
        self.r_accel = sigma_a * sigma_a;
        self
    }

    /// Takes the measurement `(pos, vel)` `h` seconds after the previous one; the estimate.
    pub fn step(&mut self, h: f64, pos: f64, vel: f64) -> (f64, f64) {
        self.step_with(h, pos, vel, None)
    }

    /// As [`AxisKalman::step`], with an acceleration measurement `acc` (m/s^2) when there is
    /// one: then `z = [p, v, a]`, `H = I`.
    pub fn step_with(&mut self, h: f64, pos: f64, vel: f64, acc: Option<f64>) -> (f64, f64) {
        if !self.started {
            self.started = true;
            let (a0, var_a0) = match acc {
                Some(a) => (a, self.r_accel),
                None => (0.0, INITIAL_ACCEL_VAR),
            };
            self.x = Vector3::new(pos, vel, a0);
            self.p = Matrix3::from_diagonal(&Vector3::new(self.r[(0, 0)], self.r[(1, 1)], var_a0));
            return (pos, vel);
        }
        if h > 0.0 {
            let (f, q) = transition(h, self.jerk_psd);
            self.x = f * self.x;
            self.p = f * self.p * f.transpose() + q;
        }
        if let Some(acc) = acc {
            let r3 =
                Matrix3::from_diagonal(&Vector3::new(self.r[(0, 0)], self.r[(1, 1)], self.r_accel));
            let Some(s_inv) = (self.p + r3).try_inverse() else {
                return (self.x[0], self.x[1]);
            };
            let k = self.p * s_inv;
            self.x += k * (Vector3::new(pos, vel, acc) - self.x);
            let i_k = Matrix3::identity() - k;
            self.p = i_k * self.p * i_k.transpose() + k * r3 * k.transpose();
            self.gain = k.fixed_view::<3, 2>(0, 0).into_owned();
            return (self.x[0], self.x[1]);
        }
        let hm = h_matrix();
        let s = hm * self.p * hm.transpose() + self.r;
        let Some(s_inv) = s.try_inverse() else {
            return (self.x[0], self.x[1]);
        };
        let k = self.p * hm.transpose() * s_inv;
        let innovation = Vector2::new(pos, vel) - hm * self.x;
        self.x += k * innovation;
        // Joseph form: stays symmetric and positive definite in floating point.
        let i_kh = Matrix3::identity() - k * hm;
        self.p = i_kh * self.p * i_kh.transpose() + k * self.r * k.transpose();
        self.gain = k;
        (self.x[0], self.x[1])
    }
}

/// The measured latency of a filter (its parameters, on synthetic inputs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Steady-state lag on a ramp (constant velocity), ms: error / velocity, after settling.
    pub ramp_lag_ms: f64,
    /// Group (phase) delay of the steady-state filter's position on a sinusoid, ms, at 0.1, 1
    /// and 5 Hz: phase lag / angular frequency, fitted over whole periods after settling.
    pub delay_0_1_hz_ms: f64,
    /// At 1 Hz.
    pub delay_1_hz_ms: f64,
    /// At 5 Hz.
    pub delay_5_hz_ms: f64,
    /// After a step of acceleration (1 m/s^2 from rest), the largest position error, mm, and
    /// when the error first falls back below 10 % of it, ms.
    pub accel_step_peak_error_mm: f64,
    /// See `accel_step_peak_error_mm`.
    pub accel_step_settle_ms: f64,
}

/// The bridge's filter: one [`AxisKalman`] per ENU axis, or none.
#[derive(Debug, Clone, PartialEq)]
pub struct StateFilter {
    axes: Option<[AxisKalman; 3]>,
    last_time_usec: Option<u64>,
    /// Gravity for the accelerometer (ENU, m/s^2), when it is used.
    gravity: Option<Vector3<f64>>,
}

/// What the bridge reports of its filter (`hil.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FilterReport {
    /// `none` or `kalman` (`hil.state_filter`).
    pub kind: String,
    /// `hil.filter_jerk_psd`, m^2/s^5.
    pub jerk_psd: f64,
    /// Position standard deviations, ENU, m.
    pub position_std_m: [f64; 3],
    /// Velocity standard deviation, m/s.
    pub velocity_std_m_s: f64,
    /// The accelerometer measured too, with this standard deviation, m/s^2 (`None`: not used).
    pub accel_std_m_s2: Option<f64>,
    /// Steady-state gains at the plant period, per ENU axis, rows p, v, a; columns the
    /// position, velocity and acceleration innovations (the last 0 without the accelerometer).
    pub steady_gain: Vec<[[f64; 3]; 3]>,
    /// The steady-state filter's delays (`None`: no filter).
    pub latency: Option<Latency>,
}

/// Default position standard deviations, ENU, m: `HIL_STATE_QUATERNION`'s steps at `home`
/// over sqrt(12).
pub fn quantisation_std(home: &Home) -> [f64; 3] {
    let lat_step = (1e-7f64).to_radians() * crate::hil::EARTH_RADIUS_M;
    let lon_step = lat_step * home.lat_deg.to_radians().cos();
    [lon_step / SQRT_12, lat_step / SQRT_12, 1e-3 / SQRT_12]
}

impl StateFilter {
    /// The filter `hil` asks for, states about `home`, gravity `g` (m/s^2, for the
    /// accelerometer).
    pub fn new(hil: &HilSpec, home: &Home, g: f64) -> StateFilter {
        let axes = match hil.state_filter {
            // The estimator is the bridge's own (`igc-hil`), on the sensors: nothing here.
            StateFilterKind::None | StateFilterKind::Estimator => None,
            StateFilterKind::Kalman => {
                let sp = hil
                    .filter_position_std_m
                    .unwrap_or_else(|| quantisation_std(home));
                let sv = hil.filter_velocity_std_m_s;
                Some(sp.map(|s| {
                    AxisKalman::new(hil.filter_jerk_psd, s, sv)
                        .with_accel(hil.filter_accel_std_m_s2)
                }))
            }
        };
        let accel = axes.is_some() && hil.filter_accelerometer;
        StateFilter {
            axes,
            last_time_usec: None,
            gravity: accel.then(|| Vector3::new(0.0, 0.0, -g)),
        }
    }

    /// A filter is in use (`hil.state_filter = "kalman"`).
    pub fn is_on(&self) -> bool {
        self.axes.is_some()
    }

    /// The state to publish for `st`: position and velocity estimated, the rest as received.
    pub fn apply(&mut self, st: &LinkState) -> LinkState {
        let Some(axes) = self.axes.as_mut() else {
            return *st;
        };
        let h = match self.last_time_usec {
            Some(t0) => st.time_usec.saturating_sub(t0) as f64 * 1e-6,
            None => 0.0,
        };
        self.last_time_usec = Some(st.time_usec);
        // World acceleration = attitude * specific force + gravity.
        let accel = match (self.gravity, st.specific_force_body) {
            (Some(g), Some(f)) => Some(st.o.transform_vector(&f) + g),
            _ => None,
        };
        let mut out = *st;
        for (k, axis) in axes.iter_mut().enumerate() {
            let (p, v) = axis.step_with(h, st.p[k], st.v[k], accel.map(|a| a[k]));
            out.p[k] = p;
            out.v[k] = v;
        }
        out
    }

    /// The report: parameters, steady-state gains and latency at the step `h`, s (measured
    /// on fresh copies of the filter; this one is not changed).
    pub fn report(&self, hil: &HilSpec, home: &Home, h: f64) -> FilterReport {
        let kind = match hil.state_filter {
            StateFilterKind::None => "none",
            StateFilterKind::Kalman => "kalman",
            StateFilterKind::Estimator => "estimator",
        };
        let Some(axes) = &self.axes else {
            return FilterReport {
                kind: kind.into(),
                ..FilterReport::default()
            };
        };
        let fresh = StateFilter::new(hil, home, 9.81);
        let fresh_axes = fresh.axes.unwrap_or_else(|| axes.clone());
        let accel = self.gravity.is_some();
        let steady_gain = fresh_axes
            .iter()
            .map(|a| {
                let k = steady_gain_of(a, h, accel);
                [0, 1, 2].map(|r| [k[(r, 0)], k[(r, 1)], k[(r, 2)]])
            })
            .collect();
        FilterReport {
            kind: kind.into(),
            jerk_psd: hil.filter_jerk_psd,
            position_std_m: [0, 1, 2].map(|k| axes[k].r[(0, 0)].sqrt()),
            velocity_std_m_s: axes[0].r[(1, 1)].sqrt(),
            accel_std_m_s2: self.gravity.map(|_| axes[0].r_accel.sqrt()),
            steady_gain,
            // The north axis: the coarsest quantisation, the slowest filter.
            latency: Some(latency_of(&fresh_axes[1], h, accel)),
        }
    }
}

/// The gain `axis` settles to at the step `h` (run on noiseless zero measurements), position
/// and velocity measured.
pub fn steady_gain(axis: &AxisKalman, h: f64) -> Matrix3x2<f64> {
    steady_gain_of(axis, h, false)
        .fixed_view::<3, 2>(0, 0)
        .into_owned()
}

/// A fresh filter of `axis`'s parameters.
fn fresh(axis: &AxisKalman) -> AxisKalman {
    AxisKalman::new(axis.jerk_psd, axis.r[(0, 0)].sqrt(), axis.r[(1, 1)].sqrt())
        .with_accel(axis.r_accel.sqrt())
}

/// The gain `axis` settles to, `[p, v, a]` innovations (the last column 0 unless `accel`).
pub fn steady_gain_of(axis: &AxisKalman, h: f64, accel: bool) -> Matrix3<f64> {
    let mut a = fresh(axis);
    let mut k = Matrix3::zeros();
    let mut previous = Matrix3::zeros();
    for i in 0..1_000_000 {
        let p_pred = {
            let (f, q) = transition(h, a.jerk_psd);
            f * a.p * f.transpose() + q
        };
        a.step_with(h, 0.0, 0.0, accel.then_some(0.0));
        k = if accel {
            let r3 = Matrix3::from_diagonal(&Vector3::new(a.r[(0, 0)], a.r[(1, 1)], a.r_accel));
            p_pred * (p_pred + r3).try_inverse().unwrap_or_default()
        } else {
            let mut k3 = Matrix3::zeros();
            k3.fixed_view_mut::<3, 2>(0, 0).copy_from(&a.gain);
            k3
        };
        if i > 10 && (k - previous).abs().max() <= 1e-14 * k.abs().max() {
            break;
        }
        previous = k;
    }
    k
}

/// Runs a settled copy of `axis` on the truth `p(t), v(t), a(t)` (no noise; the acceleration
/// measured when `accel`) for `seconds` after a settling time, with the step `h`; the errors
/// `estimate - truth` of position, with time.
fn run(
    axis: &AxisKalman,
    h: f64,
    accel: bool,
    seconds: f64,
    truth: impl Fn(f64) -> (f64, f64, f64),
) -> Vec<(f64, f64)> {
    let mut a = fresh(axis);
    // Settle the covariance at rest at the truth's start (a filter long at rest).
    let (p0, _, _) = truth(0.0);
    let settle = (10.0 / h) as usize;
    for _ in 0..settle {
        a.step_with(h, p0, 0.0, accel.then_some(0.0));
    }
    let n = (seconds / h).round() as usize;
    (1..=n)
        .map(|i| {
            let t = i as f64 * h;
            let (p, v, acc) = truth(t);
            let (pe, _) = a.step_with(h, p, v, accel.then_some(acc));
            (t, pe - p)
        })
        .collect()
}

/// The latency of `axis`'s filter at the step `h`, position and velocity measured.
pub fn latency(axis: &AxisKalman, h: f64) -> Latency {
    latency_of(axis, h, false)
}

/// The latency of `axis`'s filter at the step `h`, the acceleration measured too if `accel`.
pub fn latency_of(axis: &AxisKalman, h: f64, accel: bool) -> Latency {
    // Ramp: 1 m/s from t = 0; the lag is the error after 20 s, over the velocity.
    let ramp = run(axis, h, accel, 20.0, |t| (t, 1.0, 0.0));
    let ramp_lag_ms = -ramp.last().map(|e| e.1).unwrap_or(0.0) * 1e3;
    let delay = |hz: f64| {
        let w = 2.0 * std::f64::consts::PI * hz;
        let periods = (hz * 20.0).ceil().max(4.0);
        let seconds = periods / hz + 5.0;
        // p = sin(w t): fit the estimate a sin + b cos over whole periods after 5 s.
        let mut f = fresh(axis);
        let n = (seconds / h).round() as usize;
        let (mut ss, mut sc) = (0.0, 0.0);
        let start = ((seconds - periods / hz) / h).round() as usize;
        for i in 0..=n {
            let t = i as f64 * h;
            let acc = accel.then(|| -w * w * (w * t).sin());
            let (pe, _) = f.step_with(h, (w * t).sin(), w * (w * t).cos(), acc);
            if i > start {
                ss += pe * (w * t).sin();
                sc += pe * (w * t).cos();
            }
        }
        // estimate ~ A sin(w t - phi): ss ~ A cos(phi) N/2, sc ~ -A sin(phi) N/2.
        let phi = (-sc).atan2(ss);
        phi / w * 1e3
    };
    // Acceleration step: 1 m/s^2 from rest at t = 0.
    let step = run(axis, h, accel, 5.0, |t| (0.5 * t * t, t, 1.0));
    let peak = step.iter().map(|e| e.1.abs()).fold(0.0, f64::max);
    let settle = step
        .iter()
        .skip_while(|e| e.1.abs() < peak)
        .find(|e| e.1.abs() < 0.1 * peak)
        .map(|e| e.0 * 1e3)
        .unwrap_or(f64::INFINITY);
    Latency {
        ramp_lag_ms,
        delay_0_1_hz_ms: delay(0.1),
        delay_1_hz_ms: delay(1.0),
        delay_5_hz_ms: delay(5.0),
        accel_step_peak_error_mm: peak * 1e3,
        accel_step_settle_ms: settle,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: f64 = 1e-3;

    fn axis(q: f64) -> AxisKalman {
        AxisKalman::new(q, 0.0111 / SQRT_12, 0.01 / SQRT_12)
    }

    /// The filtering DARE `P = F P F' - F P H' (H P H' + R)^-1 H P F' + Q` (predicted
    /// covariance) solved by the structured doubling algorithm, independently of the filter's
    /// recursion: `A = F'`, `G = H' R^-1 H`, `X = Q`, iterated to its quadratic convergence.
    fn dare_gain(a: &AxisKalman, h: f64) -> Matrix3x2<f64> {
        let (f, q) = transition(h, a.jerk_psd);
        let hm = h_matrix();
        let mut ak = f.transpose();
        let mut gk = hm.transpose() * a.r.try_inverse().unwrap() * hm;
        let mut xk = q;
        for _ in 0..60 {
            let w = (Matrix3::identity() + gk * xk).try_inverse().unwrap();
            let a_next = ak * w * ak;
            let g_next = gk + ak * w * gk * ak.transpose();
            let x_next = xk + ak.transpose() * xk * w * ak;
            ak = a_next;
            gk = g_next;
            xk = x_next;
        }
        let p_pred = xk;
        p_pred * hm.transpose() * (hm * p_pred * hm.transpose() + a.r).try_inverse().unwrap()
    }

    #[test]
    fn the_steady_state_gain_is_the_riccati_solutions() {
        for q in [0.1, 1.0, 100.0] {
            let a = axis(q);
            let k = steady_gain(&a, H);
            let k_dare = dare_gain(&a, H);
            let scale = k_dare.abs().max();
            assert!(
                (k - k_dare).abs().max() <= 1e-8 * scale.max(1.0),
                "q {q}:\n{k}\n{k_dare}"
            );
            // Gains of a stable estimator: all positive, the position gain below 1.
            assert!(k[(0, 0)] > 0.0 && k[(0, 0)] < 1.0, "{k}");
        }
    }

    #[test]
    fn a_scalar_limit_is_the_hand_checked_one() {
        // Position only (a velocity noise far above anything) and a huge jerk: the filter
        // trusts each new position, K_p -> 1. With a tiny jerk and equal noises on position
        // and velocity it is a least-squares average of ever more samples: K_p -> 0.
        let trusting = AxisKalman::new(1e18, 0.01, 1e6);
        let k = steady_gain(&trusting, H);
        assert!((k[(0, 0)] - 1.0).abs() < 1e-4, "{k}");
        let averaging = AxisKalman::new(1e-12, 0.01, 0.01);
        let k = steady_gain(&averaging, H);
        assert!(k[(0, 0)] < 1e-3, "{k}");
    }

    #[test]
    fn a_constant_velocity_track_converges_without_lag() {
        let mut a = axis(1.0);
        let (p0, v) = (3.0, -1.7);
        a.step(0.0, p0 + 0.2, v + 0.3); // a wrong start
        let mut last = (0.0, 0.0);
        for i in 1..=20_000 {
            let t = i as f64 * H;
            last = a.step(H, p0 + v * t, v);
        }
        let t = 20.0;
        assert!((last.0 - (p0 + v * t)).abs() < 1e-9, "{last:?}");
        assert!((last.1 - v).abs() < 1e-9, "{last:?}");
        let l = latency(&axis(1.0), H);
        assert!(l.ramp_lag_ms.abs() < 1e-3, "{l:?}");
    }

    #[test]
    fn quantisation_noise_variance_is_reduced() {
        // A circle of 10 m at 0.2 rad/s (the paper's curve's speed, 2 m/s), measured as
        // HIL_STATE_QUATERNION rounds it: 1.11 cm position steps, 1 cm/s velocity steps.
        let step_p = 0.0111;
        let step_v = 0.01;
        let mut a = axis(DEFAULT_FILTER_JERK_PSD);
        let (mut raw, mut est, mut vraw, mut vest) = (0.0, 0.0, 0.0, 0.0);
        let mut n = 0.0;
        for i in 0..60_000 {
            let t = i as f64 * H;
            let p = 10.0 * (0.2 * t).cos() + 0.003;
            let v = -2.0 * (0.2 * t).sin();
            let zp = (p / step_p).round() * step_p;
            let zv = (v / step_v).round() * step_v;
            let (pe, ve) = a.step(if i == 0 { 0.0 } else { H }, zp, zv);
            if t > 10.0 {
                raw += (zp - p).powi(2);
                est += (pe - p).powi(2);
                vraw += (zv - v).powi(2);
                vest += (ve - v).powi(2);
                n += 1.0;
            }
        }
        let (raw, est) = ((raw / n).sqrt(), (est / n).sqrt());
        let (vraw, vest) = ((vraw / n).sqrt(), (vest / n).sqrt());
        // Quantisation: step / sqrt 12 (3.2 mm, 2.9 mm/s).
        assert!(
            (raw - step_p / SQRT_12).abs() < 0.2 * step_p / SQRT_12,
            "{raw}"
        );
        // Measured with the default jerk PSD: 0.11 mm against 3.2 mm, 1.2 against 2.9 mm/s.
        assert!(est < raw / 10.0, "position rms {est} against {raw}");
        assert!(vest < vraw / 2.0, "velocity rms {vest} against {vraw}");
    }

    #[test]
    fn the_latency_is_small_at_low_frequencies_and_grows_with_the_bandwidth() {
        let slow = latency(&axis(0.1), H);
        let fast = latency(&axis(100.0), H);
        for l in [slow, fast] {
            assert!(l.ramp_lag_ms.abs() < 1e-3, "{l:?}");
            assert!(l.delay_0_1_hz_ms.abs() < 5.0, "{l:?}");
            assert!(l.accel_step_peak_error_mm > 0.0, "{l:?}");
            assert!(l.accel_step_settle_ms.is_finite(), "{l:?}");
        }
        // A filter that trusts its model more lags more on a change of acceleration.
        assert!(
            slow.accel_step_peak_error_mm > fast.accel_step_peak_error_mm,
            "{slow:?} {fast:?}"
        );
    }

    #[test]
    fn the_accelerometer_removes_the_lag_of_a_manoeuvre() {
        // A jerk of 100 m/s^3 for 0.1 s (a 10 m/s^2 change, a vehicle tilting hard), measured
        // with HIL_STATE_QUATERNION's steps: without the accelerometer the slow model lags in
        // velocity by centimetres per second, with it by millimetres per second.
        let steps = (0.0111, 0.01, 9.80665e-3);
        let truth = |t: f64| {
            let j = 100.0;
            let tt = t.clamp(0.0, 0.1);
            let a = j * tt;
            let v = 0.5 * j * tt * tt + a * (t - tt);
            let p =
                j * tt.powi(3) / 6.0 + 0.5 * j * tt * tt * (t - tt) + 0.5 * a * (t - tt).powi(2);
            (p, v, a)
        };
        let q = |x: f64, s: f64| (x / s).round() * s;
        let worst = |accel: bool| {
            let mut f = axis(DEFAULT_FILTER_JERK_PSD).with_accel(steps.2 / SQRT_12);
            let mut worst: f64 = 0.0;
            for i in -2000..500 {
                let t = i as f64 * H;
                let (p, v, a) = truth(t);
                let acc = accel.then(|| q(a, steps.2));
                let (_, ve) = f.step_with(H, q(p, steps.0), q(v, steps.1), acc);
                if t >= 0.0 {
                    worst = worst.max((ve - v).abs());
                }
            }
            worst
        };
        let (without, with) = (worst(false), worst(true));
        assert!(without > 0.02, "{without}");
        assert!(with < 0.006, "{with}");
    }

    #[test]
    fn no_filter_passes_states_through_and_attitude_is_never_touched() {
        let hil = HilSpec::default();
        let home = Home::default();
        let mut none = StateFilter::new(&hil, &home, 9.81);
        let st = LinkState {
            time_usec: 5,
            peer_time_usec: 5,
            p: Vector3::new(1.0, 2.0, 3.0),
            v: Vector3::new(0.1, 0.2, 0.3),
            o: nalgebra::UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            omega_world: Vector3::new(0.5, 0.6, 0.7),
            specific_force_body: None,
        };
        assert_eq!(none.apply(&st), st);
        let kalman = HilSpec {
            state_filter: StateFilterKind::Kalman,
            ..HilSpec::default()
        };
        let mut k = StateFilter::new(&kalman, &home, 9.81);
        assert!(k.is_on());
        k.apply(&st);
        let next = LinkState {
            time_usec: 1005,
            peer_time_usec: 1005,
            p: Vector3::new(1.1, 2.0, 3.0),
            ..st
        };
        let out = k.apply(&next);
        assert_eq!(out.o, next.o);
        assert_eq!(out.omega_world, next.omega_world);
        assert_eq!(out.time_usec, next.time_usec);
        assert!(out.p.x > 1.0 && out.p.x < 1.1, "{}", out.p);
        let report = k.report(&kalman, &home, H);
        assert_eq!(report.kind, "kalman");
        assert_eq!(report.steady_gain.len(), 3);
        assert!(report.accel_std_m_s2.is_none());
        assert!(report
            .steady_gain
            .iter()
            .all(|k| k.iter().all(|r| r[2] == 0.0)));
        let with_accel = HilSpec {
            filter_accelerometer: true,
            ..kalman.clone()
        };
        let a = StateFilter::new(&with_accel, &home, 9.81).report(&with_accel, &home, H);
        assert!(a.accel_std_m_s2.is_some());
        // The acceleration innovation moves the acceleration estimate most.
        assert!(a.steady_gain.iter().all(|k| k[2][2] > 0.1), "{a:?}");
        let l = a.latency.unwrap();
        assert!(l.ramp_lag_ms.abs() < 1e-3, "{l:?}");
        // The step reaches the estimate within one step through the accelerometer: a
        // tenth of a millimetre at most (0.096 mm measured), decaying at the position gain.
        assert!(l.accel_step_peak_error_mm < 0.2, "{l:?}");
        // PX4's home: 0.75 cm east, 1.11 cm north, 1 mm up, over sqrt 12.
        let s = quantisation_std(&home);
        assert!((s[0] - 0.00754 / SQRT_12).abs() < 2e-5, "{s:?}");
        assert!((s[1] - 0.01113 / SQRT_12).abs() < 2e-5, "{s:?}");
        assert!((s[2] - 0.001 / SQRT_12).abs() < 1e-12, "{s:?}");
    }
}
