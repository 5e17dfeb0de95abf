//! The sweep file (`igc sweep SWEEP.toml`): the base scenario, fixed overrides (`[set]`), the
//! dimensions to vary (`[[grid]]`, `[[random]]`), the metrics' windows and the success rule.
//! Every error names the file, the line and the key: `file:line: \`key\`: message`.
//!
//! The flights are the grid's product times `draws`: flight `i` is grid point `i / draws` (the
//! first `[[grid]]` varying slowest) and draw `i % draws` of every `[[random]]` dimension.

use super::draws::Distribution;
use super::keys::{self, KeyPath};
use igc::scenario::Scenario;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::{Spanned, Value};

/// Most flights a sweep may ask for.
pub const MAX_FLIGHTS: u64 = 1_000_000_000;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    scenario: Spanned<String>,
    #[serde(default)]
    seed: u64,
    draws: Option<Spanned<u64>>,
    set: Option<Spanned<toml::Table>>,
    #[serde(default)]
    grid: Vec<Spanned<GridFile>>,
    #[serde(default)]
    random: Vec<Spanned<RandomFile>>,
    #[serde(default)]
    metrics: Option<Spanned<MetricsFile>>,
    #[serde(default)]
    success: SuccessRule,
}

/// `set`: replace the value; `scale`: multiply the base scenario's value (each element of an
/// array) by the dimension's value.
#[derive(Deserialize, Debug, Clone, Copy, PartialEq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Op {
    #[default]
    Set,
    Scale,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    key: String,
    #[serde(default)]
    op: Op,
    values: Option<Vec<Value>>,
    from: Option<f64>,
    to: Option<f64>,
    steps: Option<u64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RandomFile {
    key: String,
    #[serde(default)]
    op: Op,
    uniform: Option<[f64; 2]>,
    normal: Option<[f64; 2]>,
    log_uniform: Option<[f64; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MetricsFile {
    windows: Option<Vec<[f64; 2]>>,
    capture_dist: Option<f64>,
}

/// The bounds a flight must keep to succeed (each optional); a flight that fails to load or
/// diverges never succeeds.
#[derive(Deserialize, Debug, Clone, Default, PartialEq, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SuccessRule {
    /// Largest `|D|` in every window at most this, m.
    pub max_dist: Option<f64>,
    /// Captured (within `metrics.capture_dist` to the end) by this plant time, s.
    pub capture_time: Option<f64>,
    /// Closest approach to an obstacle surface at least this, m (no obstacles: kept).
    pub min_clearance: Option<f64>,
    /// Time at a rotor limit at most this, s.
    pub saturation_time: Option<f64>,
    /// Failsafe episodes at most this many.
    pub failsafe_episodes: Option<u32>,
}

/// What a dimension's values are.
#[derive(Debug, Clone, PartialEq)]
pub enum Values {
    /// A grid's values, in order.
    Grid(Vec<Value>),
    /// A seeded random draw.
    Random(Distribution),
}

/// One varied key.
#[derive(Debug, Clone, PartialEq)]
pub struct Dimension {
    /// The scenario key.
    pub key: KeyPath,
    /// Set or scale.
    pub op: Op,
    /// Its values.
    pub values: Values,
}

impl Dimension {
    /// The CSV column of its input: the key, or `scale(key)` for a factor.
    pub fn column(&self) -> String {
        match self.op {
            Op::Set => self.key.as_str().to_string(),
            Op::Scale => format!("scale({})", self.key.as_str()),
        }
    }
}

/// A checked sweep.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep file.
    pub file: PathBuf,
    /// Its text (recorded in `sweep.json`).
    pub text: String,
    /// The base scenario's file.
    pub scenario_file: PathBuf,
    /// The base scenario's text.
    pub scenario_text: String,
    /// The base document with `[set]` applied.
    pub base: Value,
    /// The seed of the random draws.
    pub seed: u64,
    /// Random draws per grid point.
    pub draws: u64,
    /// Grid dimensions, then random ones (the CSV's input columns in this order).
    pub dims: Vec<Dimension>,
    /// Windows of `max |D|`, s.
    pub windows: Vec<(f64, f64)>,
    /// Distance within which the vehicle counts as captured, m.
    pub capture_dist: f64,
    /// The success rule.
    pub success: SuccessRule,
    /// Flights in the sweep.
    pub flights: u64,
}

/// `file:line: \`key\`: message`, the line being the one in `span` that sets the key's last
/// part (`grid[0].values` is found at `values = ...`) in the table the span starts, else the
/// span's first.
fn at(
    file: &Path,
    text: &str,
    span: std::ops::Range<usize>,
    key: &str,
    message: impl std::fmt::Display,
) -> String {
    let start = span.start.min(text.len());
    let leaf = key.rsplit('.').next().unwrap_or(key);
    let leaf = leaf.split('[').next().unwrap_or(leaf);
    let sets_leaf = |l: &str| {
        let l = l.trim_start().trim_start_matches('"');
        l.strip_prefix(leaf).is_some_and(|r| {
            r.trim_start()
                .trim_start_matches('"')
                .trim_start()
                .starts_with('=')
        })
    };
    let mut offset = start;
    let mut found = start;
    // toml's span of a table is its header: the keys are on the lines up to the next header.
    for (k, l) in text[start..].split_inclusive('\n').enumerate() {
        if k > 0 && l.trim_start().starts_with('[') {
            break;
        }
        if sets_leaf(l) {
            found = offset;
            break;
        }
        offset += l.len();
    }
    let line = text[..found].matches('\n').count() + 1;
    format!("{}:{line}: `{key}`: {message}", file.display())
}

/// The key set on a line (`mass = 0.7` gives `mass`), for toml's own errors.
fn key_on_line(text: &str, line: usize) -> Option<String> {
    let l = text.lines().nth(line.checked_sub(1)?)?;
    let (k, _) = l.split_once('=')?;
    Some(k.trim().trim_matches('"').to_string())
}

impl Sweep {
    /// Reads and checks a sweep file and its base scenario.
    pub fn from_file(file: &Path) -> Result<Sweep, String> {
        let text = std::fs::read_to_string(file)
            .map_err(|e| format!("{}: cannot read: {e}", file.display()))?;
        let raw: SweepFile = toml::from_str(&text).map_err(|e| {
            let Some(span) = e.span() else {
                return format!("{}: {}", file.display(), e.message().trim());
            };
            let line = text[..span.start].matches('\n').count() + 1;
            match key_on_line(&text, line) {
                Some(k) => format!("{}:{line}: `{k}`: {}", file.display(), e.message().trim()),
                None => format!("{}:{line}: {}", file.display(), e.message().trim()),
            }
        })?;
        Self::check(file, text, raw, None)
    }

    /// A sweep as a `sweep.json` recorded it: its text and its base scenario's text (a merge
    /// needs neither file on disk).
    pub fn from_texts(file: &Path, text: &str, scenario_text: &str) -> Result<Sweep, String> {
        let raw: SweepFile = toml::from_str(text)
            .map_err(|e| format!("{} (as recorded): {}", file.display(), e.message().trim()))?;
        Self::check(file, text.to_string(), raw, Some(scenario_text.to_string()))
    }

    fn check(
        file: &Path,
        text: String,
        raw: SweepFile,
        scenario_text: Option<String>,
    ) -> Result<Sweep, String> {
        let (scenario_file, scenario_text, base) = base_of(file, &text, &raw, scenario_text)?;
        let dims = dimensions(file, &text, &raw, &base)?;
        let draws = draws_of(file, &text, &raw)?;
        let flights = flights_of(file, &dims, draws)?;
        let base_sc = load(&base).map_err(|m| format!("{}: {m}", scenario_file.display()))?;
        let (windows, capture_dist) = metrics(&raw.metrics, &base_sc).map_err(|(k, m)| {
            let span = raw.metrics.as_ref().map_or(0..0, |m| m.span());
            at(file, &text, span, &format!("metrics.{k}"), m)
        })?;
        Ok(Sweep {
            file: file.to_path_buf(),
            text: text.clone(),
            scenario_file,
            scenario_text,
            base,
            seed: raw.seed,
            draws,
            dims,
            windows,
            capture_dist,
            success: raw.success,
            flights,
        })
    }

    /// Flight `i`'s value of each dimension, in [`Sweep::dims`]' order.
    pub fn inputs(&self, flight: u64) -> Vec<Value> {
        let mut grid_index = flight / self.draws;
        let mut out = vec![Value::Boolean(false); self.dims.len()];
        // The last grid dimension varies fastest.
        for (slot, d) in out.iter_mut().zip(&self.dims).rev() {
            if let Values::Grid(v) = &d.values {
                let n = v.len() as u64;
                *slot = v[(grid_index % n) as usize].clone();
                grid_index /= n;
            }
        }
        let mut r = 0;
        for (slot, d) in out.iter_mut().zip(&self.dims) {
            if let Values::Random(dist) = &d.values {
                *slot = Value::Float(dist.draw(self.seed, flight, r));
                r += 1;
            }
        }
        out
    }

    /// Flight `i`'s scenario document.
    pub fn document(&self, inputs: &[Value]) -> Result<Value, String> {
        let mut doc = self.base.clone();
        for (d, v) in self.dims.iter().zip(inputs) {
            apply(d, &self.base, &mut doc, v.clone())?;
        }
        Ok(doc)
    }
}

/// Sets dimension `d` to `value` in `doc` (scaling the base's value for `scale`).
fn apply(d: &Dimension, base: &Value, doc: &mut Value, value: Value) -> Result<(), String> {
    let value = match d.op {
        Op::Set => value,
        Op::Scale => {
            let factor = match value {
                Value::Float(x) => x,
                Value::Integer(i) => i as f64,
                v => return Err(format!("a scale factor must be a number, got {v}")),
            };
            let old = d.key.get(base).ok_or_else(|| {
                format!(
                    "`{}`: the base scenario has no value to scale",
                    d.key.as_str()
                )
            })?;
            keys::scaled(old, factor).ok_or_else(|| {
                format!(
                    "`{}` = {old} is not a number or an array of numbers to scale",
                    d.key.as_str()
                )
            })?
        }
    };
    d.key.set(doc, value)
}

/// The base scenario's file, text and document with the sweep's `[set]` applied; the base must
/// load on its own (its errors are the scenario file's), and with `[set]` too.
fn base_of(
    file: &Path,
    text: &str,
    raw: &SweepFile,
    scenario_text: Option<String>,
) -> Result<(PathBuf, String, Value), String> {
    let err = |span: std::ops::Range<usize>, key: &str, m: String| at(file, text, span, key, m);
    let scenario_file = file
        .parent()
        .unwrap_or(Path::new(""))
        .join(raw.scenario.get_ref());
    let scenario_text = match scenario_text {
        Some(t) => t,
        None => std::fs::read_to_string(&scenario_file).map_err(|e| {
            err(
                raw.scenario.span(),
                "scenario",
                format!("{}: cannot read: {e}", scenario_file.display()),
            )
        })?,
    };
    Scenario::from_str_at(&scenario_text, &scenario_file).map_err(|e| e.to_string())?;
    let mut base = Value::Table(
        scenario_text
            .parse::<toml::Table>()
            .map_err(|e| format!("{}: {}", scenario_file.display(), e.message()))?,
    );
    if let Some(set) = &raw.set {
        let mut leaves = Vec::new();
        flatten("", set.get_ref(), &mut leaves);
        for (key, value) in leaves {
            let path =
                KeyPath::parse(&key).map_err(|m| err(set.span(), &format!("set.{key}"), m))?;
            path.set(&mut base, value)
                .map_err(|m| err(set.span(), &format!("set.{key}"), m))?;
        }
        load(&base).map_err(|m| err(set.span(), "set", m))?;
    }
    Ok((scenario_file, scenario_text, base))
}

/// The grid's and the draws' dimensions, in that order, each on a key of the base that no
/// other dimension varies.
fn dimensions(
    file: &Path,
    text: &str,
    raw: &SweepFile,
    base: &Value,
) -> Result<Vec<Dimension>, String> {
    let err = |span: std::ops::Range<usize>, key: &str, m: String| at(file, text, span, key, m);
    let mut dims = Vec::new();
    for (i, g) in raw.grid.iter().enumerate() {
        let name = format!("grid[{i}]");
        let d = grid_dimension(g.get_ref(), base)
            .map_err(|(k, m)| err(g.span(), &format!("{name}.{k}"), m))?;
        dims.push((g.span(), name, d));
    }
    for (i, r) in raw.random.iter().enumerate() {
        let name = format!("random[{i}]");
        let d = random_dimension(r.get_ref(), base)
            .map_err(|(k, m)| err(r.span(), &format!("{name}.{k}"), m))?;
        dims.push((r.span(), name, d));
    }
    for (j, (span, name, d)) in dims.iter().enumerate() {
        if let Some((_, other, _)) = dims[..j].iter().find(|(_, _, e)| e.key.overlaps(&d.key)) {
            return Err(err(
                span.clone(),
                &format!("{name}.key"),
                format!(
                    "{:?} is also varied by {other}: one key, one dimension",
                    d.key.as_str()
                ),
            ));
        }
        check_key_exists(d, base).map_err(|m| err(span.clone(), &format!("{name}.key"), m))?;
    }
    Ok(dims.into_iter().map(|(_, _, d)| d).collect())
}

/// `draws`: 1 when absent; more than one only with a `[[random]]` dimension.
fn draws_of(file: &Path, text: &str, raw: &SweepFile) -> Result<u64, String> {
    match &raw.draws {
        None => Ok(1),
        Some(d) if *d.get_ref() == 0 => {
            Err(at(file, text, d.span(), "draws", "must be at least 1"))
        }
        Some(d) if *d.get_ref() > 1 && raw.random.is_empty() => Err(at(
            file,
            text,
            d.span(),
            "draws",
            format!(
                "{} draws without a [[random]] dimension would fly every grid point {} times alike",
                d.get_ref(),
                d.get_ref()
            ),
        )),
        Some(d) => Ok(*d.get_ref()),
    }
}

/// The grid's product times `draws`, at most [`MAX_FLIGHTS`].
fn flights_of(file: &Path, dims: &[Dimension], draws: u64) -> Result<u64, String> {
    let grid_points = dims.iter().try_fold(1u64, |n, d| match &d.values {
        Values::Grid(v) => n.checked_mul(v.len() as u64),
        Values::Random(_) => Some(n),
    });
    grid_points
        .and_then(|g| g.checked_mul(draws))
        .filter(|n| *n <= MAX_FLIGHTS)
        .ok_or_else(|| {
            format!(
                "{}: the grid's product times `draws` is more than {MAX_FLIGHTS} flights",
                file.display()
            )
        })
}

/// A scenario document parsed into a checked scenario; the error says which key is wrong.
pub fn load(doc: &Value) -> Result<Scenario, String> {
    let spec: igc::scenario::ScenarioSpec = doc
        .clone()
        .try_into()
        .map_err(|e: toml::de::Error| e.message().trim().to_string())?;
    Scenario::from_spec(spec).map_err(|e| e.to_string())
}

/// Whether a document's error is of its shape (an unknown key, a wrong type), not of a value
/// the rules refuse: toml's deserialiser found it, not [`Scenario::from_spec`].
fn shape_error(doc: &Value) -> Option<String> {
    let r: Result<igc::scenario::ScenarioSpec, _> = doc.clone().try_into();
    r.err()
        .map(|e: toml::de::Error| e.message().trim().to_string())
}

/// The dimension's key must name a key of the scenario: its first value set on the base must
/// give a document of the scenario's shape.
fn check_key_exists(d: &Dimension, base: &Value) -> Result<(), String> {
    let first = match &d.values {
        Values::Grid(v) => v[0].clone(),
        Values::Random(dist) => Value::Float(dist.range().0),
    };
    let mut doc = base.clone();
    apply(d, base, &mut doc, first)?;
    match shape_error(&doc) {
        None => Ok(()),
        Some(m) => Err(format!(
            "{:?} is not a scenario key of this type: {m}",
            d.key.as_str()
        )),
    }
}

/// The leaves of a `[set]` table as dotted paths (nested tables joined with `.`).
fn flatten(prefix: &str, t: &toml::Table, out: &mut Vec<(String, Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            Value::Table(inner) => flatten(&key, inner, out),
            v => out.push((key, v.clone())),
        }
    }
}

/// `(key within the table, message)`.
type FieldError = (&'static str, String);

fn grid_dimension(g: &GridFile, base: &Value) -> Result<Dimension, FieldError> {
    let key = KeyPath::parse(&g.key).map_err(|m| ("key", m))?;
    let values = match (&g.values, g.from, g.to, g.steps) {
        (Some(_), Some(_), _, _) | (Some(_), _, Some(_), _) | (Some(_), _, _, Some(_)) => {
            return Err((
                "values",
                "give either `values` or `from`, `to` and `steps`, not both".into(),
            ))
        }
        (Some(v), ..) if v.is_empty() => {
            return Err(("values", "empty: give at least one value".into()))
        }
        (Some(v), ..) => v.clone(),
        (None, Some(from), Some(to), Some(steps)) => linspace(from, to, steps)?,
        (None, ..) => {
            return Err((
                "values",
                "give `values = [...]` or `from`, `to` and `steps`".into(),
            ))
        }
    };
    if g.op == Op::Scale && !values.iter().all(|v| v.is_float() || v.is_integer()) {
        return Err((
            "values",
            "a `scale` dimension's values are numbers (factors)".into(),
        ));
    }
    if g.op == Op::Scale && key.get(base).is_none() {
        return Err((
            "key",
            format!("{:?}: the base scenario has no value to scale", g.key),
        ));
    }
    Ok(Dimension {
        key,
        op: g.op,
        values: Values::Grid(values),
    })
}

/// `steps` values from `from` to `to`, both included.
fn linspace(from: f64, to: f64, steps: u64) -> Result<Vec<Value>, FieldError> {
    if !(from.is_finite() && to.is_finite()) {
        return Err((
            "from",
            format!("from = {from}, to = {to}: both must be finite"),
        ));
    }
    match steps {
        0 => Err(("steps", "empty range: at least 1 step".into())),
        1 if from != to => Err((
            "steps",
            format!("1 step cannot span {from} to {to}: give steps >= 2, or from = to"),
        )),
        1 => Ok(vec![Value::Float(from)]),
        _ if from == to => Err((
            "to",
            format!("empty range: from = to = {from} with {steps} steps"),
        )),
        n if n > 1_000_000 => Err(("steps", format!("{n} steps: at most 1000000"))),
        n => Ok((0..n)
            .map(|k| {
                let x = if k + 1 == n {
                    to
                } else {
                    from + (to - from) * k as f64 / (n - 1) as f64
                };
                Value::Float(x)
            })
            .collect()),
    }
}

fn random_dimension(r: &RandomFile, base: &Value) -> Result<Dimension, FieldError> {
    let key = KeyPath::parse(&r.key).map_err(|m| ("key", m))?;
    let given = [
        r.uniform.is_some(),
        r.normal.is_some(),
        r.log_uniform.is_some(),
    ];
    if given.iter().filter(|g| **g).count() != 1 {
        return Err(("uniform", "give exactly one of `uniform = [lo, hi]`, `normal = [mean, std]`, `log_uniform = [lo, hi]`".into()));
    }
    let finite = |k: &'static str, [a, b]: [f64; 2]| {
        if a.is_finite() && b.is_finite() {
            Ok((a, b))
        } else {
            Err((k, format!("[{a}, {b}]: both must be finite")))
        }
    };
    let dist = if let Some(u) = r.uniform {
        let (lo, hi) = finite("uniform", u)?;
        if lo >= hi {
            return Err((
                "uniform",
                format!("empty range [{lo}, {hi}]: lo must be below hi"),
            ));
        }
        Distribution::Uniform { lo, hi }
    } else if let Some(n) = r.normal {
        let (mean, std) = finite("normal", n)?;
        if std <= 0.0 {
            return Err(("normal", format!("std = {std}: must be positive")));
        }
        Distribution::Normal { mean, std }
    } else {
        let (lo, hi) = finite("log_uniform", r.log_uniform.unwrap_or_default())?;
        if !(lo > 0.0 && lo < hi) {
            return Err(("log_uniform", format!("[{lo}, {hi}]: needs 0 < lo < hi")));
        }
        Distribution::LogUniform { lo, hi }
    };
    if r.op == Op::Scale && key.get(base).is_none() {
        return Err((
            "key",
            format!("{:?}: the base scenario has no value to scale", r.key),
        ));
    }
    Ok(Dimension {
        key,
        op: r.op,
        values: Values::Random(dist),
    })
}

/// The windows (default: the base scenario's, as `igc sim`'s summary) and capture distance.
fn metrics(
    m: &Option<Spanned<MetricsFile>>,
    base: &Scenario,
) -> Result<(Vec<(f64, f64)>, f64), FieldError> {
    let m = m.as_ref().map(|m| m.get_ref());
    let windows: Vec<(f64, f64)> = match m.and_then(|m| m.windows.as_ref()) {
        None => igc::metrics::default_windows(base),
        Some(w) if w.is_empty() => {
            return Err((
                "windows",
                "empty: give at least one [t_start, t_end]".into(),
            ))
        }
        Some(w) => w.iter().map(|&[a, b]| (a, b)).collect(),
    };
    if let Some(&(a, b)) = windows
        .iter()
        .find(|(a, b)| !(a.is_finite() && b.is_finite() && a < b))
    {
        return Err((
            "windows",
            format!("[{a}, {b}]: an empty window (t_start must be below t_end)"),
        ));
    }
    let capture_dist = m.and_then(|m| m.capture_dist).unwrap_or(0.1);
    if !(capture_dist.is_finite() && capture_dist > 0.0) {
        return Err((
            "capture_dist",
            format!("{capture_dist}: must be a positive distance, m"),
        ));
    }
    Ok((windows, capture_dist))
}
