//! The figures a run is judged by, computed from its log rows: tracking in the converged
//! windows, the integral states against Theorems 1-2, and the avoidance episodes.

use crate::log::LogRow;
use crate::scenario::Scenario;
use crate::sim::predicted_integral_equilibria;
use nalgebra::{UnitQuaternion, Vector3, Vector4};
use serde::Serialize;

/// Tracking over one window `[t_start, t_end)`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Window {
    /// Window start, s.
    pub t_start: f64,
    /// Window end, s.
    pub t_end: f64,
    /// Largest `|D|`, m.
    pub max_dist: f64,
    /// Largest `| |v| - v_r | / v_r`.
    pub max_speed_error: f64,
    /// `z_vI` and `z_wI` at the end of the window and what Theorems 1-2 predict there.
    pub z_vi: [f64; 3],
    /// `z_vI*` of Theorem 1, m.
    pub z_vi_predicted: [f64; 3],
    /// `|z_vI - z_vI*| / |z_vI*|` (absolute when the prediction is zero).
    pub z_vi_error: f64,
    /// `z_wI` at the end of the window, rad.
    pub z_wi: [f64; 3],
    /// `z_wI*` of Theorem 2, rad.
    pub z_wi_predicted: [f64; 3],
    /// `|z_wI - z_wI*| / |z_wI*|` (absolute when the prediction is zero).
    pub z_wi_error: f64,
    /// Where the integral states are heading: Aitken's extrapolation of the exponential
    /// approach from samples at `t_end - 10`, `t_end - 5` and `t_end` (the paper's inner gains
    /// give a ~20 s slow mode, so `z_wI` is still on its way at the end of a 50 s window).
    pub z_vi_settled: [f64; 3],
    /// Aitken's extrapolation of `z_wI`, rad.
    pub z_wi_settled: [f64; 3],
    /// `|z_wI,settled - z_wI*| / scale`, the scale being the largest predicted `|z_wI*|` of the
    /// run (so a window predicting zero is judged on the run's own scale).
    pub z_wi_settled_error: f64,
    /// `|z_vI,settled - z_vI*| / scale`, the scale being the largest predicted `|z_vI*|`.
    pub z_vi_settled_error: f64,
    /// `(z(t_end) - z(t_end-5)) / (z(t_end-5) - z(t_end-10))` of the slowest-settling component of
    /// `z_wI`: `exp(5 lambda)` for a mode `exp(lambda t)`.
    pub z_wi_decay_ratio: f64,
}

/// One stretch of `mode != 0`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Episode {
    /// Plant time the episode began, s.
    pub t_start: f64,
    /// Plant time it ended, s.
    pub t_end: f64,
    /// `t_end - t_start`, s.
    pub duration: f64,
    /// Closest approach to an obstacle surface during the episode, m.
    pub min_obs_dist: f64,
    /// Smallest `|D|` between the end of this episode and the start of the next (or the end of
    /// the run), m: the vehicle rejoined the curve when it is small.
    pub dist_after: f64,
}

/// What `igc sim` reports of a run (`summary.json`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Summary {
    /// The scenario's name.
    pub scenario: String,
    /// Simulated time, s.
    pub duration: f64,
    /// Log rows read.
    pub rows: usize,
    /// Tracking per window.
    pub windows: Vec<Window>,
    /// Closest approach to any obstacle surface over the run, m (`null` without obstacles).
    pub min_obs_dist: Option<f64>,
    /// The scenario's `lambda`, m (the distance the field keeps).
    pub lambda: f64,
    /// Every stretch of `mode != 0`.
    pub episodes: Vec<Episode>,
    /// The longest episode, s.
    pub max_episode_duration: f64,
    /// Laps completed along the direction of travel (progress of `s*` over the range).
    pub laps: f64,
    /// `|D|` of the last row, m.
    pub final_dist: f64,
    /// Wall time of the simulation alone, s (filled by the caller).
    pub wall_time_s: Option<f64>,
}

/// Aitken's delta-squared extrapolation of `z0, z1, z2` (equally spaced samples of an
/// exponential approach); the last sample where the sequence is not contracting.
fn aitken(z0: f64, z1: f64, z2: f64) -> f64 {
    let d1 = z1 - z0;
    let d2 = z2 - z1;
    let den = d2 - d1;
    if den.abs() < 1e-15 || (d2 / d1).is_nan() || !(0.0..1.0).contains(&(d2 / d1)) {
        z2
    } else {
        z2 - d2 * d2 / den
    }
}

fn rel_error(z: &Vector3<f64>, z_star: &Vector3<f64>) -> f64 {
    let n = z_star.norm();
    if n > 1e-12 {
        (z - z_star).norm() / n
    } else {
        z.norm()
    }
}

/// Windows judged by default: the last 10 s before each disturbance change and before the end.
pub fn default_windows(sc: &Scenario) -> Vec<(f64, f64)> {
    let mut ends: Vec<f64> = sc
        .disturbances
        .iter()
        .flat_map(|d| [d.t_start, d.t_end])
        .filter(|t| t.is_finite() && *t > 10.0 && *t < sc.duration)
        .collect();
    ends.push(sc.duration);
    ends.sort_by(f64::total_cmp);
    ends.dedup();
    ends.into_iter().map(|e| (e - 10.0, e)).collect()
}

/// The summary of a run of `sc` named `name` from its log rows, over `windows`.
pub fn summarize(name: &str, sc: &Scenario, rows: &[LogRow], windows: &[(f64, f64)]) -> Summary {
    let windows = window_stats(sc, rows, windows);
    let min_obs = rows
        .iter()
        .map(|r| r.obs_dist)
        .filter(|d| d.is_finite())
        .fold(f64::INFINITY, f64::min);
    let episodes = avoidance_episodes(rows);
    let (progress, period, sign) = curve_progress(sc, rows);
    Summary {
        scenario: name.to_string(),
        duration: sc.duration,
        rows: rows.len(),
        windows,
        min_obs_dist: min_obs.is_finite().then_some(min_obs),
        lambda: sc.field.lambda,
        max_episode_duration: episodes.iter().map(|e| e.duration).fold(0.0, f64::max),
        episodes,
        laps: sign * progress / period,
        final_dist: rows.last().map_or(f64::NAN, |r| r.dist),
        wall_time_s: None,
    }
}

/// The row nearest plant time `t` (a default row when there is none).
fn row_at(rows: &[LogRow], t: f64) -> LogRow {
    rows.iter()
        .min_by(|x, y| (x.t - t).abs().total_cmp(&(y.t - t).abs()))
        .copied()
        .unwrap_or_default()
}

/// Tracking and the integral states against Theorems 1-2 over each window.
fn window_stats(sc: &Scenario, rows: &[LogRow], windows: &[(f64, f64)]) -> Vec<Window> {
    let disturbances = crate::plant::Disturbances::from_specs(&sc.disturbances);
    let v_r = sc.gains.v_r;
    let at = |t: f64| row_at(rows, t);
    // The run's scale for z_wI: the largest equilibrium it predicts.
    let zwi_scale = windows
        .iter()
        .map(|&(_, b)| {
            let last = at(b);
            let [w, x, y, z] = last.q;
            let o = UnitQuaternion::from_quaternion(Vector4::new(x, y, z, w).into());
            let (a_v, a_omega) = disturbances.at(b - 1e-9);
            let (v, w_) = predicted_integral_equilibria(sc, &a_v, &a_omega, &o);
            (v.norm(), w_.norm())
        })
        .fold((0.0f64, 0.0f64), |m, x| (m.0.max(x.0), m.1.max(x.1)));
    windows
        .iter()
        .filter_map(|&(a, b)| {
            let inside: Vec<&LogRow> = rows.iter().filter(|r| r.t >= a && r.t < b).collect();
            let last = inside.last()?;
            let [w, x, y, z] = last.q;
            let o = UnitQuaternion::from_quaternion(Vector4::new(x, y, z, w).into());
            let (a_v, a_omega) = disturbances.at(last.t);
            let (zvi_star, zwi_star) = predicted_integral_equilibria(sc, &a_v, &a_omega, &o);
            let zvi = Vector3::from(last.z_vi);
            let zwi = Vector3::from(last.z_wi);
            let (r0, r1) = (at(last.t - 10.0), at(last.t - 5.0));
            let settle = |f: fn(&LogRow) -> [f64; 3]| -> Vector3<f64> {
                Vector3::from_fn(|i, _| aitken(f(&r0)[i], f(&r1)[i], f(last)[i]))
            };
            let zvi_settled = settle(|r| r.z_vi);
            let zwi_settled = settle(|r| r.z_wi);
            let slowest = (0..3)
                .max_by(|&i, &j| {
                    (last.z_wi[i] - r1.z_wi[i])
                        .abs()
                        .total_cmp(&(last.z_wi[j] - r1.z_wi[j]).abs())
                })
                .unwrap_or(0);
            let decay =
                (last.z_wi[slowest] - r1.z_wi[slowest]) / (r1.z_wi[slowest] - r0.z_wi[slowest]);
            Some(Window {
                t_start: a,
                t_end: b,
                max_dist: inside.iter().map(|r| r.dist).fold(0.0, f64::max),
                max_speed_error: inside
                    .iter()
                    .map(|r| (r.speed - v_r).abs() / v_r)
                    .fold(0.0, f64::max),
                z_vi: last.z_vi,
                z_vi_predicted: zvi_star.into(),
                z_vi_error: rel_error(&zvi, &zvi_star),
                z_wi: last.z_wi,
                z_wi_predicted: zwi_star.into(),
                z_wi_error: rel_error(&zwi, &zwi_star),
                z_vi_settled: zvi_settled.into(),
                z_wi_settled: zwi_settled.into(),
                z_wi_settled_error: (zwi_settled - zwi_star).norm() / zwi_scale.1.max(1e-12),
                z_vi_settled_error: (zvi_settled - zvi_star).norm() / zwi_scale.0.max(1e-12),
                z_wi_decay_ratio: decay,
            })
        })
        .collect()
}

/// Every stretch of `mode != 0`, with its closest approach and how close to the curve the
/// vehicle came before the next.
fn avoidance_episodes(rows: &[LogRow]) -> Vec<Episode> {
    // Episodes of mode != 0.
    let mut spans: Vec<(usize, usize)> = Vec::new();
    let mut start = None;
    for (i, r) in rows.iter().enumerate() {
        match (r.mode != 0, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, rows.len()));
    }
    spans
        .iter()
        .enumerate()
        .map(|(k, &(s, e))| {
            let next = spans.get(k + 1).map_or(rows.len(), |n| n.0);
            let t_end = rows.get(e).map_or(rows[e - 1].t, |r| r.t);
            Episode {
                t_start: rows[s].t,
                t_end,
                duration: t_end - rows[s].t,
                min_obs_dist: rows[s..e]
                    .iter()
                    .map(|r| r.obs_dist)
                    .fold(f64::INFINITY, f64::min),
                dist_after: rows[e.min(rows.len())..next]
                    .iter()
                    .map(|r| r.dist)
                    .fold(f64::INFINITY, f64::min),
            }
        })
        .collect()
}

/// Progress of `s*` along the direction of travel over the run (unwrapped on a closed curve),
/// the parameter range and the direction's sign.
fn curve_progress(sc: &Scenario, rows: &[LogRow]) -> (f64, f64, f64) {
    // Laps: unwrap s* and measure progress along the direction of travel.
    let period = sc.curve.s_max - sc.curve.s_min;
    let sign = match sc.curve.direction {
        crate::scenario::Direction::Increasing => 1.0,
        crate::scenario::Direction::Decreasing => -1.0,
    };
    let mut progress = 0.0;
    for w in rows.windows(2) {
        let mut ds = w[1].s_star - w[0].s_star;
        if sc.curve.closed {
            ds -= period * (ds / period).round();
        }
        progress += ds;
    }
    (progress, period, sign)
}

/// A sweep's figures of one flight (`igc sweep`), computed as its log rows stream by, so that
/// no flight's rows are held.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightFigures {
    /// Largest `|D|` per window `[t_start, t_end)`, m (`None` when no row fell in it).
    pub max_dist: Vec<Option<f64>>,
    /// Plant time from which `|D|` stayed at or below the capture distance to the end of the
    /// run, s (`None`: not captured by the last row).
    pub capture_time: Option<f64>,
    /// Closest approach to any obstacle surface, m (`None` without obstacles).
    pub min_clearance: Option<f64>,
    /// Time the allocator spent at a rotor limit (`saturation != 0`), s: each saturated row
    /// counts until the next row.
    pub saturation_time: f64,
    /// Stretches of rows with `failsafe != 0`.
    pub failsafe_episodes: u32,
    /// Log rows seen.
    pub rows: u64,
}

/// Accumulates [`FlightFigures`] one log row at a time.
#[derive(Debug, Clone)]
pub struct FlightMetrics {
    windows: Vec<(f64, f64)>,
    capture_dist: f64,
    figures: FlightFigures,
    /// The previous row's time and whether it was saturated.
    last: Option<(f64, bool)>,
    in_failsafe: bool,
}

impl FlightMetrics {
    /// Figures over `windows` (s), capture within `capture_dist` (m) of the curve.
    pub fn new(windows: &[(f64, f64)], capture_dist: f64) -> FlightMetrics {
        FlightMetrics {
            windows: windows.to_vec(),
            capture_dist,
            figures: FlightFigures {
                max_dist: vec![None; windows.len()],
                capture_time: None,
                min_clearance: None,
                saturation_time: 0.0,
                failsafe_episodes: 0,
                rows: 0,
            },
            last: None,
            in_failsafe: false,
        }
    }

    /// Takes the next log row (rows in time order).
    pub fn push(&mut self, row: &LogRow) {
        let f = &mut self.figures;
        for (m, &(a, b)) in f.max_dist.iter_mut().zip(&self.windows) {
            if row.t >= a && row.t < b {
                *m = Some(m.map_or(row.dist, |x: f64| x.max(row.dist)));
            }
        }
        // A NaN distance is never within the capture distance.
        if row.dist <= self.capture_dist {
            f.capture_time.get_or_insert(row.t);
        } else {
            f.capture_time = None;
        }
        if row.obs_dist.is_finite() {
            f.min_clearance = Some(
                f.min_clearance
                    .map_or(row.obs_dist, |c| c.min(row.obs_dist)),
            );
        }
        if let Some((t_prev, true)) = self.last {
            f.saturation_time += row.t - t_prev;
        }
        self.last = Some((row.t, row.saturation != 0));
        let failsafe = row.failsafe != 0;
        if failsafe && !self.in_failsafe {
            f.failsafe_episodes += 1;
        }
        self.in_failsafe = failsafe;
        f.rows += 1;
    }

    /// The figures of the rows taken.
    pub fn finish(self) -> FlightFigures {
        self.figures
    }
}
