//! One flight of a sweep: its scenario from its inputs, flown in-process with the figures
//! computed as its rows stream by, and its CSV row.

use super::keys;
use super::spec::{load, SuccessRule, Sweep};
use igc::metrics::{FlightFigures, FlightMetrics};
use igc::sim::Simulation;

/// What one flight gave.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Its figures (`None` when its scenario did not load).
    pub figures: Option<FlightFigures>,
    /// Why it did not load or fly to the end.
    pub error: Option<String>,
}

/// Flies flight `i` of `sweep`.
pub fn fly(sweep: &Sweep, i: u64) -> (Vec<toml::Value>, Outcome) {
    let inputs = sweep.inputs(i);
    let sc = sweep.document(&inputs).and_then(|doc| load(&doc));
    let outcome = match sc {
        Err(e) => Outcome {
            figures: None,
            error: Some(format!("invalid scenario: {e}")),
        },
        Ok(sc) => {
            let mut metrics = FlightMetrics::new(&sweep.windows, sweep.capture_dist);
            let mut sim = Simulation::from_scenario(&sc).quiet();
            let flown = sim.run_checked(|row| metrics.push(row));
            Outcome {
                figures: Some(metrics.finish()),
                error: flown.err().map(|d| d.to_string()),
            }
        }
    };
    (inputs, outcome)
}

/// The CSV header: `flight`, the inputs, the figures, `success`, `error`.
pub fn header(sweep: &Sweep) -> Vec<String> {
    let mut h = vec!["flight".to_string()];
    h.extend(sweep.dims.iter().map(|d| d.column()));
    h.extend(sweep.windows.iter().map(|&(a, b)| window_column(a, b)));
    h.extend(
        [
            "capture_time",
            "min_clearance",
            "saturation_time",
            "failsafe_episodes",
            "success",
            "error",
        ]
        .map(String::from),
    );
    h
}

/// The column of a window's largest `|D|`: `max_dist_<t_start>_<t_end>`, m.
pub fn window_column(a: f64, b: f64) -> String {
    format!("max_dist_{}_{}", num(a), num(b))
}

fn num(x: f64) -> String {
    let mut s = String::new();
    igc::log::format_f64(x, &mut s);
    s
}

fn opt(x: Option<f64>) -> String {
    x.map(num).unwrap_or_default()
}

/// Whether a flight kept every bound of the rule.
pub fn succeeded(rule: &SuccessRule, o: &Outcome) -> bool {
    let Some(f) = &o.figures else { return false };
    if o.error.is_some() {
        return false;
    }
    let dist_ok = rule
        .max_dist
        .is_none_or(|b| f.max_dist.iter().all(|d| d.is_some_and(|d| d <= b)));
    let capture_ok = rule
        .capture_time
        .is_none_or(|b| f.capture_time.is_some_and(|t| t <= b));
    let clearance_ok = rule
        .min_clearance
        .is_none_or(|b| f.min_clearance.is_none_or(|c| c >= b));
    let sat_ok = rule.saturation_time.is_none_or(|b| f.saturation_time <= b);
    let failsafe_ok = rule
        .failsafe_episodes
        .is_none_or(|b| f.failsafe_episodes <= b);
    dist_ok && capture_ok && clearance_ok && sat_ok && failsafe_ok
}

/// Flight `i`'s CSV row, in [`header`]'s order.
pub fn row(sweep: &Sweep, i: u64, inputs: &[toml::Value], o: &Outcome) -> Vec<String> {
    let mut r = vec![i.to_string()];
    r.extend(inputs.iter().map(keys::cell));
    match &o.figures {
        Some(f) => {
            r.extend(f.max_dist.iter().map(|d| opt(*d)));
            r.push(opt(f.capture_time));
            r.push(opt(f.min_clearance));
            r.push(num(f.saturation_time));
            r.push(f.failsafe_episodes.to_string());
        }
        None => r.extend(std::iter::repeat_n(String::new(), sweep.windows.len() + 4)),
    }
    r.push(succeeded(&sweep.success, o).to_string());
    r.push(o.error.clone().unwrap_or_default());
    r
}
