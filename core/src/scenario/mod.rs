//! Scenario files (TOML): vehicle, plant, wind, curve, obstacles, gains, rates, disturbances,
//! initial state.
//!
//! Parsed once: [`Scenario::from_file`] reads the file into a [`ScenarioSpec`] (the format, in
//! [`crate::spec`]; unknown keys are rejected there), then [`Scenario::from_spec`] checks the
//! values the types cannot (`rules.rs`) and builds the curve, the obstacles and the vehicle on
//! the way. A [`Scenario`] therefore holds a compiled [`Curve`] and built [`ObstacleSet`] and
//! [`Vehicle`] that everything downstream uses; nothing compiles the curve again. Every error
//! names the file, line and key: `file:line: \`key\`: message`.
//!
//! The spec types are re-exported here, so `igc::scenario::VehicleSpec` and the like still
//! name them.

use std::fmt;
use std::ops::Deref;
use std::path::{Path, PathBuf};

use crate::curve::Curve;
use crate::obstacle::ObstacleSet;
use crate::vehicle::Vehicle;

mod live;
mod project;
mod rules;

pub use live::Refused;

pub use crate::spec::*;
pub use rules::{
    MAX_CURVE_SAMPLES, MAX_DESCRIPTION_CHARS, MAX_GAIN, MAX_MAGNITUDE, MAX_PLANT_HZ,
    MAX_PLANT_STEPS, MAX_PLANT_SUBSTEPS, MAX_WALL_BUDGET_MS, MIN_HANG_MS, MIN_PLANT_HZ,
    MIN_WALL_WAIT_MS,
};

/// A checked scenario: the file's values, with the curve, the obstacles and the vehicle built
/// from them. Made only by [`Scenario::from_spec`] (and so by [`Scenario::from_file`] and
/// [`Scenario::from_str_at`]).
///
/// The fields read as the file's tables (`sc.vehicle.mass`, `sc.curve.s_min`, `sc.obstacles[0]`);
/// `vehicle`, `curve` and `obstacles` also carry what was built from them
/// ([`Built::built`]), and cannot be changed, so the two never disagree. The other fields are
/// plain values that callers may adjust (a command line's `--duration`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Free text shown in reports.
    pub description: String,
    /// Simulated time to run, s.
    pub duration: f64,
    /// `[vehicle]`, with the airframe built from it: the controller's belief.
    pub vehicle: Built<VehicleSpec, Vehicle>,
    /// `[plant]`, with the plant's airframe built from it over `[vehicle]` (the truth).
    pub plant: Built<PlantSpec, Vehicle>,
    /// `[wind]`, when the file has one.
    pub wind: Option<WindSpec>,
    /// `[sensors]`, when the file has one.
    pub sensors: Option<crate::spec::SensorsSpec>,
    /// `[flight]`, when the file has one (`crate::flight`).
    pub flight: Option<crate::spec::FlightSpec>,
    /// `[curve]`, with the compiled curve.
    pub curve: Built<CurveSpec, Curve>,
    /// `[field]`.
    pub field: FieldSpec,
    /// `[gains]`.
    pub gains: GainsSpec,
    /// `[control]`.
    pub control: ControlSpec,
    /// `[rates]`.
    pub rates: RatesSpec,
    /// The MAVLink bridge (`igc-hil`) and its link.
    pub hil: HilSpec,
    /// `[home]`: the local frame's origin on the earth.
    pub home: Home,
    /// `[gcs]`: the ground station allowed to change the vehicle.
    pub gcs: GcsSpec,
    /// `[[obstacle]]` tables, in file order (the set's indices).
    pub obstacles: Built<Vec<ObstacleSpec>, ObstacleSet>,
    /// `[[disturbance]]` tables.
    pub disturbances: Vec<DisturbanceSpec>,
    /// `[initial]`.
    pub initial: InitialSpec,
    /// `[deadlines]`.
    pub deadlines: DeadlineSpec,
    /// `[failsafe]`.
    pub failsafe: FailsafeSpec,
    /// Scripted faults (`[[fault]]`), honoured alike by `igc sim` and the process set.
    pub faults: Vec<crate::fault::FaultSpec>,
    /// Scripted parameter changes (`[[param]]`, [`crate::param`]), checked in order.
    pub params: Vec<ParamChangeSpec>,
}

/// A spec and the domain object built from it when the scenario was checked. Reads go to the
/// spec (`Deref`); there is no mutable access, so the built object always belongs to the spec.
#[derive(Debug, Clone)]
pub struct Built<S, T> {
    spec: S,
    built: T,
}

impl<S, T> Built<S, T> {
    fn new(spec: S, built: T) -> Self {
        Self { spec, built }
    }

    /// The spec as written in the file.
    pub fn spec(&self) -> &S {
        &self.spec
    }

    /// What was built from the spec.
    pub fn built(&self) -> &T {
        &self.built
    }
}

impl<S, T> Deref for Built<S, T> {
    type Target = S;

    fn deref(&self) -> &S {
        &self.spec
    }
}

/// Equal specs build equal objects: only the specs are compared.
impl<S: PartialEq, T> PartialEq for Built<S, T> {
    fn eq(&self, other: &Self) -> bool {
        self.spec == other.spec
    }
}

impl<'a, S, T> IntoIterator for &'a Built<Vec<S>, T> {
    type Item = &'a S;
    type IntoIter = std::slice::Iter<'a, S>;

    fn into_iter(self) -> Self::IntoIter {
        self.spec.iter()
    }
}

/// What is wrong with a scenario, and where.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError {
    /// The scenario file.
    pub file: PathBuf,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// Dotted key path, e.g. `vehicle.mass` or `obstacle[2].radius`.
    pub key: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": `{key}`")?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ScenarioError {}

impl fmt::Display for Invalid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`{}`: {}", self.key, self.message)
    }
}

/// A value that breaks a rule, before the file and line are attached.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// The dotted key (`vehicle.mass`, `obstacle[2].radius`).
    pub key: String,
    /// What is wrong with its value.
    pub message: String,
}

impl Invalid {
    fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
        }
    }
}

impl Scenario {
    /// Reads, parses and checks a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
            file: path.to_path_buf(),
            line: None,
            key: None,
            message: format!("cannot read: {e}"),
        })?;
        Self::from_str_at(&text, path)
    }

    /// Parses and checks scenario text; `path` is only used in errors.
    pub fn from_str_at(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
        let spec: ScenarioSpec = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of(text, s.start));
            ScenarioError {
                file: path.to_path_buf(),
                line,
                key: line.and_then(|l| dotted_key_on_line(text, l)),
                message: e.message().trim().to_string(),
            }
        })?;
        Self::from_spec(spec).map_err(|inv| ScenarioError {
            file: path.to_path_buf(),
            line: locate_key(text, &inv.key),
            key: Some(inv.key.clone()),
            message: inv.message,
        })
    }

    /// The home of `HIL_STATE_QUATERNION` positions: `hil.home`, else `[home]`.
    pub fn hil_home(&self) -> Home {
        match self.hil.home {
            Some([lat_deg, lon_deg, alt_m]) => Home {
                lat_deg,
                lon_deg,
                alt_m,
            },
            None => self.home,
        }
    }

    /// Sets the run's length, s (a command line's `--duration`), under the rules of the file's
    /// `duration`: positive, at least one plant step, at most [`MAX_PLANT_STEPS`].
    pub fn set_duration(&mut self, duration: f64) -> Result<(), Invalid> {
        rules::duration(duration, &self.rates)?;
        self.duration = duration;
        Ok(())
    }

    /// Checks the values the types cannot (signs, orderings, definiteness, expressions) and
    /// builds the curve, the obstacles and the vehicle; the error names the first key that
    /// breaks a rule.
    pub fn from_spec(mut spec: ScenarioSpec) -> Result<Scenario, Invalid> {
        spec.hil.resolve(spec.sensors.is_some());
        let parts = rules::check(&spec)?;
        let ScenarioSpec {
            description,
            duration,
            vehicle,
            plant,
            wind,
            sensors,
            flight,
            curve,
            field,
            gains,
            control,
            rates,
            hil,
            home,
            gcs,
            obstacles,
            disturbances,
            initial,
            deadlines,
            failsafe,
            faults,
            params,
        } = spec;
        let sc = Scenario {
            description,
            duration,
            vehicle: Built::new(vehicle, parts.vehicle),
            plant: Built::new(plant, parts.plant),
            wind,
            sensors,
            flight,
            curve: Built::new(curve, parts.curve),
            field,
            gains,
            control,
            rates,
            hil,
            home,
            gcs,
            obstacles: Built::new(obstacles, parts.obstacles),
            disturbances,
            initial,
            deadlines,
            failsafe,
            faults,
            params,
        };
        sc.check_param_script()?;
        Ok(sc)
    }

    /// `[gains]`, `[field]` and `[control]` under the file's rules (what a live change must keep).
    pub(crate) fn check_tunable(&self) -> Result<(), Invalid> {
        rules::tunable(&self.field, &self.gains, &self.control)?;
        rules::flight_command(self.flight.as_ref())
    }

    /// Each `[[param]]` names a parameter the scenario has, at a time in the run, and every value
    /// keeps the scenario valid when applied in time order.
    fn check_param_script(&self) -> Result<(), Invalid> {
        let mut order: Vec<usize> = (0..self.params.len()).collect();
        order.sort_by(|&a, &b| self.params[a].at.total_cmp(&self.params[b].at));
        let mut sc = self.clone();
        for i in order {
            let c = &self.params[i];
            if !(c.at.is_finite() && c.at >= 0.0) {
                return Err(Invalid::new(
                    format!("param[{i}].at"),
                    format!("must be non-negative and finite, got {}", c.at),
                ));
            }
            // A change after the end would never be in force: a typo in `at` or `duration`.
            if c.at > self.duration {
                return Err(Invalid::new(
                    format!("param[{i}].at"),
                    format!(
                        "{} s is after the end of the run (`duration` = {} s): the change would never be in force",
                        c.at, self.duration
                    ),
                ));
            }
            let Some(p) = crate::param::Param::from_name(&c.name) else {
                let names: Vec<&str> = crate::param::Param::ALL.iter().map(|p| p.name()).collect();
                return Err(Invalid::new(
                    format!("param[{i}].name"),
                    format!("no parameter `{}`; one of {}", c.name, names.join(", ")),
                ));
            };
            sc = sc.with_param(p, c.value).map_err(|e| match e {
                Refused::Unknown(_) => Invalid::new(
                    format!("param[{i}].name"),
                    format!(
                        "this scenario has no `{}` (see its [control] table)",
                        c.name
                    ),
                ),
                Refused::Invalid(inv) => Invalid::new(
                    format!("param[{i}].value"),
                    refused_value_message(&c.name, c.value, c.at, &inv),
                ),
            })?;
        }
        Ok(())
    }
}

/// Why scripted `name = value` at `at` s is refused, named by the parameter it sets: a rule
/// between parameters (`lambda < d_in < d_in0`) is kept under one of their keys, which need
/// not be the one this change sets.
fn refused_value_message(name: &str, value: f64, at: f64, inv: &Invalid) -> String {
    format!("`{name}` = {value} at {at} s: {}", inv.message)
}

/// 1-based line of a byte offset.
fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The key set on a line (`key = value`), for parse errors that only carry a span.
fn key_on_line(text: &str, line: usize) -> Option<String> {
    let l = text.lines().nth(line - 1)?;
    let (key, _) = l.split_once('=')?;
    let key = key.trim();
    (!key.is_empty() && !key.starts_with('#') && !key.contains('{')).then(|| key.to_string())
}

/// The key set on a line as its dotted path from the file's top, for parse errors: `value` in
/// the second `[[param]]` is `param[1].value`, `mass` under `[vehicle]` is `vehicle.mass`.
fn dotted_key_on_line(text: &str, line: usize) -> Option<String> {
    let key = key_on_line(text, line)?;
    let lines: Vec<&str> = text.lines().take(line).collect();
    let header_at = lines.iter().rposition(|l| l.trim_start().starts_with('['));
    let Some(h) = header_at else {
        return Some(key);
    };
    let header = table_header(lines[h]);
    let table = match header {
        Some(TableHeader::Table(name)) => name.to_string(),
        Some(TableHeader::Array(name)) => {
            let index = lines[..h]
                .iter()
                .filter(|l| table_header(l) == Some(TableHeader::Array(name)))
                .count();
            format!("{name}[{index}]")
        }
        None => return Some(key),
    };
    Some(format!("{table}.{key}"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TableHeader<'a> {
    /// `[name]`
    Table(&'a str),
    /// `[[name]]`
    Array(&'a str),
}

/// The table a header line opens (a comment after it aside).
fn table_header(line: &str) -> Option<TableHeader<'_>> {
    let l = line.split('#').next()?.trim();
    if let Some(name) = l.strip_prefix("[[").and_then(|r| r.strip_suffix("]]")) {
        return Some(TableHeader::Array(name.trim()));
    }
    let name = l.strip_prefix('[')?.strip_suffix(']')?;
    Some(TableHeader::Table(name.trim()))
}

/// Line where a dotted key (`vehicle.mass`, `obstacle[2].radius`) is set, found through the
/// spans of toml's document model. Falls back to the table's line, then to none.
fn locate_key(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = doc.get_ref();
    let mut best: Option<usize> = None;
    let parts: Vec<&str> = key.split('.').collect();
    for (depth, part) in parts.iter().enumerate() {
        let (name, index) = match part.find('[') {
            Some(b) => (
                &part[..b],
                part[b + 1..part.len() - 1].parse::<usize>().ok(),
            ),
            None => (*part, None),
        };
        // A key that is not there (a missing required one) is placed at its table.
        let Some((k, v)) = table.get_key_value(name) else {
            return best;
        };
        best = Some(line_of(text, k.span().start));
        let mut value = v;
        if let Some(i) = index {
            match value.get_ref() {
                toml::de::DeValue::Array(items) => {
                    let Some(item) = items.get(i) else {
                        return best;
                    };
                    value = item;
                    best = Some(line_of(text, value.span().start));
                }
                _ => return best,
            }
        }
        if depth + 1 == parts.len() {
            return best;
        }
        match value.get_ref() {
            toml::de::DeValue::Table(t) => table = t,
            _ => return best,
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
duration = 10.0

[vehicle]
mass = 0.7
inertia = [1.2416, 1.2416, 1.2416]

[curve]
x = "10*cos(s)"
y = "10*sin(s)"
z = "2"
s_min = 0.0
s_max = 6.283185307179586

[gains]
v_r = 2.0
k_g = 15.0
k_p = 0.1
k_vi = 2.0
k_v = 10.0
k_o = 100.0
k_wi = 10.0
k_w = 200.0

[[obstacle]]
shape = { type = "ball", radius = 0.5 }
position = [10.0, 0.0, 2.0]

[initial]
position = [20.0, -10.0, 5.0]
"#;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::from_str_at(text, Path::new("test.toml"))
    }

    /// Replaces the first occurrence of `from` and expects an error at `line` naming `key`.
    fn expect_error(from: &str, to: &str, line: usize, needle: &str) -> ScenarioError {
        assert!(GOOD.contains(from), "{from} not in the base scenario");
        let e = parse(&GOOD.replacen(from, to, 1)).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.line, Some(line), "{shown}");
        assert!(shown.contains(needle), "{shown} should mention {needle}");
        assert!(shown.starts_with("test.toml:"), "{shown}");
        e
    }

    #[test]
    fn the_base_scenario_parses() {
        let sc = parse(GOOD).unwrap();
        assert_eq!(sc.obstacles.len(), 1);
        assert_eq!(sc.rates.outer_divider(), 10);
    }

    #[test]
    fn the_scenario_holds_what_it_built_from_its_specs() {
        let sc = parse(GOOD).unwrap();
        // Reads go to the specs as written ...
        assert_eq!(sc.vehicle.mass, 0.7);
        assert_eq!(sc.curve.x, "10*cos(s)");
        assert_eq!(sc.obstacles.len(), 1);
        assert_eq!((&sc.obstacles).into_iter().count(), 1);
        // ... and what was built is what those specs build.
        let fresh = Curve::from_spec(&sc.curve).unwrap();
        for s in [0.0, 1.0, 4.0] {
            assert_eq!(sc.curve.built().eval(s, 0.3), fresh.eval(s, 0.3));
        }
        let above = nalgebra::Vector3::new(10.0, 0.0, 3.0);
        let nearest = sc.obstacles.built().nearest(&above, 0.0).unwrap();
        assert_eq!((sc.obstacles.built().len(), nearest.distance), (1, 0.5));
        assert_eq!(*sc.vehicle.built(), Vehicle::from_spec(&sc.vehicle));
        // A clone carries them along, and equal specs are equal scenarios.
        assert_eq!(sc.clone(), sc);
    }

    #[test]
    fn a_spec_that_breaks_a_rule_is_no_scenario() {
        let mut spec: ScenarioSpec = toml::from_str(GOOD).unwrap();
        spec.curve.z = "2/(s - s)".into();
        let e = Scenario::from_spec(spec).unwrap_err();
        assert_eq!(e.key, "curve.z", "{e:?}");
    }

    #[test]
    fn the_ground_station_defaults_to_255_any_component_no_signing_and_is_checked() {
        let sc = parse(GOOD).unwrap();
        assert_eq!(sc.gcs, GcsSpec::default());
        assert_eq!(
            (sc.gcs.system_id, sc.gcs.component_id, &sc.gcs.signing_key),
            (255, None, &None)
        );
        let with = |t: &str| GOOD.replacen("[initial]", &format!("{t}\n[initial]"), 1);
        let sc = parse(&with(
            "[gcs]\nsystem_id = 245\ncomponent_id = 190\nsigning_key = \"k\"",
        ))
        .unwrap();
        assert_eq!((sc.gcs.system_id, sc.gcs.component_id), (245, Some(190)));
        assert_eq!(sc.gcs.signing_key.as_deref(), Some(Path::new("k")));
        let e = parse(&with("[gcs]\nsystem_id = 0"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`gcs.system_id`") && e.contains("broadcast"),
            "{e}"
        );
        let e = parse(&with("[gcs]\nsigning_key = \"\""))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`gcs.signing_key`"), "{e}");
        let sc = parse(&with(
            "[gcs]\nchanges_per_s = 50\nchanges_burst = 100\ndatagrams_per_s = 2000",
        ))
        .unwrap();
        assert_eq!(
            (
                sc.gcs.changes_per_s,
                sc.gcs.changes_burst,
                sc.gcs.datagrams_per_s
            ),
            (50.0, 100.0, 2000.0)
        );
        for (bad, key) in [
            ("changes_per_s = 0", "gcs.changes_per_s"),
            ("changes_per_s = nan", "gcs.changes_per_s"),
            ("changes_burst = 0.5", "gcs.changes_burst"),
            ("datagrams_per_s = 1e300", "gcs.datagrams_per_s"),
        ] {
            let e = parse(&with(&format!("[gcs]\n{bad}")))
                .unwrap_err()
                .to_string();
            assert!(e.contains(&format!("`{key}`")), "{bad}: {e}");
        }
        let e = parse(&with("[gcs]\nsystem = 1")).unwrap_err().to_string();
        assert!(e.contains("unknown field `system`"), "{e}");
        let e = parse(&with("[gcs]\ncomponent_id = 256"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("test.toml:") && e.contains("component_id"),
            "{e}"
        );
    }

    #[test]
    fn home_defaults_to_px4s_and_is_checked_key_by_key() {
        let sc = parse(GOOD).unwrap();
        assert_eq!(sc.home, Home::default());
        assert_eq!(sc.hil_home(), Home::default());
        let with = |t: &str| GOOD.replacen("[initial]", &format!("{t}\n[initial]"), 1);
        let sc = parse(&with("[home]\nlat_deg = -33.9\nlon_deg = 151.2")).unwrap();
        assert_eq!((sc.home.lat_deg, sc.home.lon_deg), (-33.9, 151.2));
        assert_eq!(sc.home.alt_m, Home::default().alt_m);
        // `hil.home` follows `[home]` unless it is given.
        assert_eq!(sc.hil_home(), sc.home);
        let sc = parse(&with("[home]\nalt_m = 10.0\n[hil]\nhome = [1.0, 2.0, 3.0]")).unwrap();
        assert_eq!(sc.home.alt_m, 10.0);
        assert_eq!(
            (
                sc.hil_home().lat_deg,
                sc.hil_home().lon_deg,
                sc.hil_home().alt_m
            ),
            (1.0, 2.0, 3.0)
        );
        for (table, key) in [
            ("[home]\nlat_deg = 90.0", "home.lat_deg"),
            ("[home]\nlon_deg = -180.5", "home.lon_deg"),
            ("[home]\nalt_m = nan", "home.alt_m"),
            ("[home]\nalt_m = 2e5", "home.alt_m"),
            ("[hil]\nhome = [95.0, 0.0, 0.0]", "hil.home"),
        ] {
            let e = parse(&with(table)).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{e}");
            assert!(e.line.is_some(), "{e}");
        }
        let e = parse(&with("[home]\nlatitude = 1.0")).unwrap_err();
        assert!(e.to_string().contains("latitude"), "{e}");
    }

    #[test]
    fn a_param_script_is_checked_in_time_order_and_errors_name_the_table_and_line() {
        let with = |t: &str| format!("{GOOD}\n{t}");
        let change = |at: &str, name: &str, value: &str| {
            format!("[[param]]\nat = {at}\nname = \"{name}\"\nvalue = {value}\n")
        };
        let sc = parse(&with(&change("1.0", "k_v", "5.0"))).unwrap();
        assert_eq!(sc.params.len(), 1);
        for (tables, key, says) in [
            (
                change("1.0", "kv", "5.0"),
                "param[0].name",
                "no parameter `kv`",
            ),
            (
                change("1.0", "v_r", "-1.0"),
                "param[0].value",
                "must be positive",
            ),
            (change("-1.0", "k_v", "5.0"), "param[0].at", "non-negative"),
            (change("nan", "k_v", "5.0"), "param[0].at", "finite"),
            // Each is fine alone; in time order the second breaks lambda < d_in < d_in0.
            (
                change("2.0", "d_in", "1.1") + &change("1.0", "d_in0", "1.0"),
                "param[0].value",
                "lambda < d_in < d_in0",
            ),
        ] {
            let e = parse(&with(&tables)).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{e}");
            assert!(e.message.contains(says), "{e}");
            assert!(e.line.is_some(), "{e}");
        }
        let e = parse(&with(
            "[[param]]\nat = 1.0\nname = \"k_v\"\nvalue = 5.0\nwhen = 2\n",
        ))
        .unwrap_err();
        assert!(e.to_string().contains("when"), "{e}");
    }

    /// The issue's three: a rule between parameters is named by the parameter set, a value of
    /// the wrong type by its `param[N]` path, a change after the end is refused.
    #[test]
    fn a_param_script_error_names_the_entry_and_the_parameter_it_sets() {
        let with = |t: &str| format!("{GOOD}\n{t}");
        let change = |at: &str, name: &str, value: &str| {
            format!("[[param]]\nat = {at}\nname = \"{name}\"\nvalue = {value}\n")
        };
        let base_lines = with("").lines().count();
        // lambda past d_in: the rule is kept under `field.d_in`, the wrong key is `lambda`.
        let e = parse(&with(&change("5.0", "lambda", "0.9"))).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("param[0].value"), "{e}");
        assert!(e.message.starts_with("`lambda` = 0.9 at 5 s: "), "{e}");
        assert!(e.message.contains("lambda < d_in < d_in0"), "{e}");
        assert!(!e.to_string().contains("field.d_in"), "{e}");
        assert_eq!(e.line, Some(base_lines + 4), "{e}");
        // A string where a number belongs, in the second entry.
        let two = change("1.0", "k_v", "5.0") + &change("2.0", "k_v", "\"6\"");
        let e = parse(&with(&two)).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("param[1].value"), "{e}");
        assert_eq!(e.line, Some(base_lines + 8), "{e}");
        // After the end of the run (duration 10 s): never in force.
        let e = parse(&with(&change("10.5", "k_v", "5.0"))).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("param[0].at"), "{e}");
        assert!(e.message.contains("after the end of the run"), "{e}");
        assert_eq!(e.line, Some(base_lines + 2), "{e}");
        // At the end is still in the run.
        parse(&with(&change("10.0", "k_v", "5.0"))).unwrap();
    }

    #[test]
    fn a_parse_error_names_its_key_by_the_table_it_is_in() {
        let e = parse(&GOOD.replacen("mass = 0.7", "mass = \"heavy\"", 1)).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("vehicle.mass"), "{e}");
        assert_eq!(e.line, Some(5), "{e}");
        assert_eq!(
            table_header("[[obstacle]] # one"),
            Some(TableHeader::Array("obstacle"))
        );
        assert_eq!(
            table_header(" [vehicle.rotors]"),
            Some(TableHeader::Table("vehicle.rotors"))
        );
        assert_eq!(table_header("x = [1, 2]"), None);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_line() {
        expect_error("mass = 0.7", "mass = 0.7\nmas = 1.0", 6, "mas");
    }

    #[test]
    fn non_positive_mass_is_rejected_with_line_and_key() {
        let e = expect_error("mass = 0.7", "mass = -0.7", 5, "vehicle.mass");
        assert_eq!(e.key.as_deref(), Some("vehicle.mass"));
    }

    #[test]
    fn inertia_not_positive_definite_is_rejected() {
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, 1.0, -1.0]",
            6,
            "positive definite",
        );
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, 1.0, 1.0]\ninertia_products = [2.0, 0.0, 0.0]",
            6,
            "positive definite",
        );
    }

    #[test]
    fn switching_thresholds_out_of_order_are_rejected() {
        let e = expect_error(
            "[gains]",
            "[field]\nlambda = 0.9\nd_in = 0.8\nd_in0 = 1.2\n\n[gains]",
            17,
            "lambda < d_in < d_in0",
        );
        assert_eq!(e.key.as_deref(), Some("field.d_in"));
    }

    #[test]
    fn non_positive_speed_is_rejected() {
        expect_error("v_r = 2.0", "v_r = 0.0", 16, "gains.v_r");
    }

    #[test]
    fn expression_that_does_not_parse_is_rejected_with_where() {
        expect_error(r#"y = "10*sin(s)""#, r#"y = "10*sin(s""#, 10, "curve.y");
    }

    #[test]
    fn obstacle_value_errors_name_the_obstacle() {
        expect_error(
            "radius = 0.5",
            "radius = -0.5",
            26,
            "obstacle[0].shape.radius",
        );
    }

    #[test]
    fn wrong_type_is_rejected_with_its_line() {
        expect_error("duration = 10.0", "duration = \"long\"", 2, "duration");
    }

    #[test]
    fn unknown_shape_is_rejected() {
        expect_error(r#"type = "ball""#, r#"type = "blob""#, 26, "blob");
    }

    #[test]
    fn unknown_key_in_a_nested_table_is_rejected_with_its_line() {
        expect_error(
            "position = [10.0, 0.0, 2.0]",
            "position = [10.0, 0.0, 2.0]\nradius = 1.0",
            28,
            "radius",
        );
        expect_error(
            r#"type = "ball", "#,
            r#"type = "ball", radus = 1.0, "#,
            26,
            "radus",
        );
    }

    #[test]
    fn zero_and_nan_mass_are_rejected() {
        expect_error("mass = 0.7", "mass = 0.0", 5, "vehicle.mass");
        expect_error("mass = 0.7", "mass = nan", 5, "got NaN");
        expect_error("mass = 0.7", "mass = inf", 5, "got inf");
    }

    #[test]
    fn inertia_with_nan_is_rejected() {
        expect_error(
            "inertia = [1.2416, 1.2416, 1.2416]",
            "inertia = [1.0, nan, 1.0]",
            6,
            "vehicle.inertia",
        );
    }

    #[test]
    fn each_switching_threshold_ordering_is_checked() {
        let field = |lambda: &str, d_in: &str, d_in0: &str| {
            format!("[field]\nlambda = {lambda}\nd_in = {d_in}\nd_in0 = {d_in0}\n\n[gains]")
        };
        // d_in >= d_in0, lambda == d_in, d_in0 infinite, lambda zero (not positive).
        for (l, d, d0, line, needle) in [
            ("0.6", "1.2", "1.0", 17, "lambda < d_in < d_in0"),
            ("0.6", "0.6", "1.0", 17, "lambda < d_in < d_in0"),
            ("0.6", "0.8", "inf", 17, "lambda < d_in < d_in0"),
            ("0.0", "0.8", "1.2", 16, "field.lambda"),
            ("nan", "0.8", "1.2", 16, "field.lambda"),
        ] {
            expect_error("[gains]", &field(l, d, d0), line, needle);
        }
    }

    #[test]
    fn negative_and_nan_speed_are_rejected() {
        expect_error("v_r = 2.0", "v_r = -2.0", 16, "gains.v_r");
        expect_error("v_r = 2.0", "v_r = nan", 16, "gains.v_r");
    }

    #[test]
    fn expression_errors_say_where_in_the_expression() {
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "10*cos(q)""#, 9, "curve.x");
        assert!(e.message.contains("character 8"), "{e}");
        expect_error(r#"z = "2""#, r#"z = """#, 11, "empty expression");
    }

    #[test]
    fn empty_and_garbled_files_are_clear_errors() {
        let e = parse("").unwrap_err();
        assert!(e.to_string().starts_with("test.toml"), "{e}");
        assert!(e.message.contains("missing field"), "{e}");
        let e = parse("duration == 3\n").unwrap_err();
        assert_eq!(e.line, Some(1), "{e}");
    }

    #[test]
    fn absurd_sample_and_substep_counts_are_rejected() {
        // Found by fuzzing: 2^64 - 1 samples hung the curve's construction.
        expect_error(
            "s_max = 6.283185307179586",
            "s_max = 6.283185307179586\nsamples = 18446744073709551615",
            14,
            "curve.samples",
        );
        expect_error(
            "[initial]",
            "[rates]\nplant_substeps = 4294967295\n\n[initial]",
            30,
            "rates.plant_substeps",
        );
    }

    #[test]
    fn absurd_wall_clock_budgets_are_rejected() {
        // Found by fuzzing: `Duration::from_secs_f64` panicked on 1e300 ms.
        for key in [
            "state_budget_ms",
            "lockstep_wait_ms",
            "restart_delay_ms",
            "hang_ms",
        ] {
            let e = expect_error(
                "[initial]",
                &format!("[failsafe]\n{key} = 1e300\n\n[initial]"),
                30,
                key,
            );
            assert!(e.message.contains("one hour"), "{e}");
        }
        let mut ok = parse(GOOD).unwrap().failsafe;
        ok.state_budget_ms = MAX_WALL_BUDGET_MS;
        assert_eq!(ok.state_budget().as_secs(), 3600);
    }

    #[test]
    fn every_wall_clock_value_of_every_table_is_bounded() {
        // Found trying the stack: `[hil] connect_timeout_s = 1e300` and `link_timeout_ms =
        // 1e300` passed validation and panicked in `igc-hil`.
        for (table, key, v) in [
            ("hil", "connect_timeout_s", "1e300"),
            ("hil", "link_timeout_ms", "1e300"),
            ("hil", "give_up_ms", "1e300"),
            ("hil", "link_timeout_ms", "0"),
            ("hil", "connect_timeout_s", "1e-9"),
            ("deadlines", "inner_us", "1e300"),
            ("deadlines", "outer_ms", "inf"),
            ("failsafe", "lockstep_wait_ms", "1e-300"),
            ("failsafe", "hang_ms", "1"),
            ("failsafe", "state_budget_ms", "0.0001"),
        ] {
            let e = expect_error(
                "[initial]",
                &format!("[{table}]\n{key} = {v}\n\n[initial]"),
                30,
                &format!("{table}.{key}"),
            );
            assert!(e.message.contains("one hour"), "{e}");
            assert!(
                e.message
                    .contains(&format!("got {:?}", v.parse::<f64>().unwrap())),
                "{e}"
            );
        }
        let e = expect_error(
            "[initial]",
            "[failsafe]\nhang_ms = 50\n\n[initial]",
            30,
            "at least 100 ms",
        );
        assert_eq!(e.key.as_deref(), Some("failsafe.hang_ms"));
        let e = expect_error(
            "[initial]",
            "[hil]\nconnect_timeout_s = 7200\n\n[initial]",
            30,
            "at most 3600 s",
        );
        assert_eq!(e.key.as_deref(), Some("hil.connect_timeout_s"));
        // The edges are accepted.
        let ok = format!(
            "{GOOD}\n[hil]\nconnect_timeout_s = 3600\nlink_timeout_ms = 1\ngive_up_ms = 0\n\
             \n[failsafe]\nlockstep_wait_ms = 1\nhang_ms = 100\n"
        );
        parse(&ok).unwrap();
    }

    #[test]
    fn px4_actuator_output_and_the_state_filter_are_read_and_bad_values_named() {
        let sc = parse(&format!(
            "{GOOD}\n[hil]\nactuator_output = \"px4_normalized\"\nthrust_model_factor = 0.3\n\
             state_filter = \"kalman\"\nfilter_jerk_psd = 2.5\n"
        ))
        .unwrap();
        assert_eq!(sc.hil.actuator_output, ActuatorOutput::Px4Normalized);
        assert_eq!(sc.hil.thrust_model_factor, 0.3);
        assert_eq!(sc.hil.state_filter, StateFilterKind::Kalman);
        assert_eq!(sc.hil.filter_jerk_psd, 2.5);
        let d = parse(GOOD).unwrap().hil;
        assert_eq!(d.actuator_output, ActuatorOutput::ForceLinear);
        assert_eq!(d.state_filter, StateFilterKind::None);
        // THR_MDL_FAC outside [0, 1], and filter noises that would make it singular.
        for (key, v, needle) in [
            ("thrust_model_factor", "1.5", "THR_MDL_FAC"),
            ("thrust_model_factor", "-0.1", "THR_MDL_FAC"),
            ("thrust_model_factor", "nan", "THR_MDL_FAC"),
            ("filter_jerk_psd", "0", "positive"),
            ("filter_velocity_std_m_s", "0", "1e-9"),
            ("filter_position_std_m", "[0.01, 0.0, 0.01]", "1e-9"),
        ] {
            let e = expect_error(
                "[initial]",
                &format!("[hil]\n{key} = {v}\n\n[initial]"),
                30,
                needle,
            );
            assert_eq!(e.key.as_deref(), Some(format!("hil.{key}").as_str()), "{e}");
        }
        // A mode that is not one: the parse error names the line and the key.
        let e = expect_error(
            "[initial]",
            "[hil]\nactuator_output = \"pwm\"\n\n[initial]",
            30,
            "force_linear",
        );
        assert_eq!(e.key.as_deref(), Some("hil.actuator_output"), "{e}");
        // The estimator on a peer's sensors needs [sensors] with a position source.
        let estimator = format!("{GOOD}\n[hil]\nstate_filter = \"estimator\"\n");
        let e = parse(&estimator).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("hil.state_filter"), "{e}");
        assert!(e.to_string().contains("[sensors.mocap]"), "{e}");
        let imu_only = format!("{estimator}\n[sensors]\n[sensors.imu]\npreset = \"ideal\"\n");
        let e = parse(&imu_only).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("sensors"), "a position source: {e}");
        let posed = format!("{imu_only}\n[sensors.mocap]\npreset = \"vicon\"\n");
        assert_eq!(
            parse(&posed).unwrap().hil.state_filter,
            StateFilterKind::Estimator
        );
        // Not written: the estimator with [sensors] (PX4 flies a simulator on its sensors),
        // the peer's state without; written, as written.
        assert_eq!(parse(GOOD).unwrap().hil.state_filter, StateFilterKind::None);
        let unwritten = posed.replace("state_filter = \"estimator\"\n", "");
        assert!(!unwritten.contains("state_filter"), "{unwritten}");
        assert_eq!(
            parse(&unwritten).unwrap().hil.state_filter,
            StateFilterKind::Estimator
        );
        let kalman = posed.replace("\"estimator\"", "\"kalman\"");
        assert_eq!(
            parse(&kalman).unwrap().hil.state_filter,
            StateFilterKind::Kalman
        );
        // The peer's state as the truth: only beside an estimate.
        let e = parse(&format!("{GOOD}\n[hil]\nstate_is_truth = true\n")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("hil.state_is_truth"), "{e}");
        let truth = posed.replace("state_filter = ", "state_is_truth = true\nstate_filter = ");
        assert!(parse(&truth).unwrap().hil.state_is_truth);
    }

    #[test]
    fn the_peers_ids_are_configured_by_default_or_first_heard() {
        assert_eq!(parse(GOOD).unwrap().hil.peer_ids, PeerIds::Configured);
        let sc = parse(&format!("{GOOD}\n[hil]\npeer_ids = \"first_heard\"\n")).unwrap();
        assert_eq!(sc.hil.peer_ids, PeerIds::FirstHeard);
        let e = expect_error(
            "[initial]",
            "[hil]\npeer_ids = \"any\"\n\n[initial]",
            30,
            "first_heard",
        );
        assert_eq!(e.key.as_deref(), Some("hil.peer_ids"), "{e}");
    }

    #[test]
    fn rates_that_give_no_step_or_absurd_ones_are_rejected() {
        // Found trying the stack: 0.001 Hz ran no step and wrote an empty log, exit 0; 1e9 Hz
        // aborted asking for 456 GB of rows.
        for hz in ["0.001", "1e9", "nan"] {
            expect_error(
                "[initial]",
                &format!("[rates]\nplant_hz = {hz}\nouter_hz = 0.001\n\n[initial]"),
                30,
                "rates.plant_hz",
            );
        }
        let e = expect_error("duration = 10.0", "duration = 0.0001", 2, "no plant step");
        assert_eq!(e.key.as_deref(), Some("duration"));
        let e = expect_error("duration = 10.0", "duration = 1e8", 2, "at most 1e10");
        assert!(e.message.contains("plant steps"), "{e}");
        let mut sc = parse(GOOD).unwrap();
        let e = sc.set_duration(1e-4).unwrap_err();
        assert!(e.message.contains("no plant step"), "{e}");
        assert_eq!(e.to_string(), format!("`duration`: {}", e.message));
        assert!(sc.set_duration(-1.0).is_err());
        assert!(sc.set_duration(f64::NAN).is_err());
        assert!(sc.set_duration(1e7 * 1e3).is_err());
        assert_eq!(sc.duration, 10.0, "a refused duration changes nothing");
        sc.set_duration(0.001).unwrap();
        assert_eq!(crate::schedule::Schedule::from_scenario(&sc).steps, 1);
    }

    #[test]
    fn gains_and_other_numbers_are_bounded() {
        // Found trying the stack: `k_w = 1e300` flew NaN rows and exited 0.
        let e = expect_error("k_w = 200.0", "k_w = 1e300", 23, "gains.k_w");
        assert!(e.message.contains("at most 1e6"), "{e}");
        expect_error("k_g = 15.0", "k_g = 1e7", 17, "gains.k_g");
        expect_error("mass = 0.7", "mass = 1e300", 5, "vehicle.mass");
        expect_error(
            "position = [20.0, -10.0, 5.0]",
            "position = [1e300, -10.0, 5.0]",
            30,
            "initial.position",
        );
        expect_error(
            "position = [10.0, 0.0, 2.0]",
            "position = [10.0, 1e10, 2.0]",
            27,
            "obstacle[0].position",
        );
        expect_error("s_min = 0.0", "s_min = -1e300", 12, "curve.s_min");
        expect_error(
            "[gains]",
            "[field]\nd_in0 = 1e300\n\n[gains]",
            16,
            "field.d_in0",
        );
    }

    #[test]
    fn an_absurd_description_is_rejected() {
        // Found trying the stack: a 10 KB description made the figures take 17 s.
        let long = "x".repeat(MAX_DESCRIPTION_CHARS + 1);
        let text = format!("description = \"{long}\"\n{GOOD}");
        let e = parse(&text).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("description"), "{e}");
        assert_eq!(e.line, Some(1), "{e}");
        assert!(e.message.contains("2001 characters"), "{e}");
        let fits = "é".repeat(MAX_DESCRIPTION_CHARS);
        parse(&format!("description = \"{fits}\"\n{GOOD}")).unwrap();
    }

    #[test]
    fn curves_that_cannot_be_built_are_rejected_with_line_and_key() {
        // Found by fuzzing: these passed validation and failed later in `Simulation` with a
        // message naming neither the file nor the line.
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "1/s""#, 9, "curve.x");
        assert!(e.message.contains("inf"), "{e}");
        let e = expect_error(r#"y = "10*sin(s)""#, r#"y = "ln(s - 1)""#, 10, "curve.y");
        assert!(e.message.contains("NaN"), "{e}");
        let e = expect_error(r#"x = "10*cos(s)""#, r#"x = "s""#, 8, "`curve`");
        assert!(e.message.contains("closed"), "{e}");
    }

    /// `GOOD` with `[vehicle.rotors]` text after the `[vehicle]` table (line 7 on).
    fn with_rotors(rotors: &str) -> String {
        GOOD.replacen(
            "inertia = [1.2416, 1.2416, 1.2416]\n",
            &format!("inertia = [1.2416, 1.2416, 1.2416]\n{rotors}"),
            1,
        )
    }

    /// Parses `GOOD` with `rotors` and expects an error at `line` naming `key`.
    fn rotor_error(rotors: &str, line: usize, key: &str, needle: &str) -> ScenarioError {
        let e = parse(&with_rotors(rotors)).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.line, Some(line), "{shown}");
        assert_eq!(e.key.as_deref(), Some(key), "{shown}");
        assert!(shown.starts_with("test.toml:"), "{shown}");
        assert!(shown.contains(needle), "{shown} should mention {needle}");
        e
    }

    /// Four rotor tables of a quad X in PX4's convention; `{km3}` is rotor 3's `km`.
    fn px4_quad_x(km3: &str, axis2: &str) -> String {
        let rotor = |px: f64, py: f64, km: &str, axis: &str| {
            format!("[[vehicle.rotors.rotor]]\nposition_frd = [{px}, {py}, 0.0]\n{axis}km = {km}\n")
        };
        format!(
            "[vehicle.rotors]\nforce_max = 6.0\n{}{}{}{}",
            rotor(0.1, 0.1, "0.016", ""),
            rotor(-0.1, -0.1, "0.016", axis2),
            rotor(0.1, -0.1, km3, ""),
            rotor(-0.1, 0.1, "-0.016", ""),
        )
    }

    #[test]
    fn rotor_presets_and_px4_rotor_tables_parse() {
        for preset in ["quad_x", "quad_plus", "hex_x"] {
            let text = with_rotors(&format!(
                "[vehicle.rotors]\npreset = \"{preset}\"\narm_length = 0.25\n\
                 yaw_moment_per_force = 0.016\nforce_max = 6.0\n"
            ));
            let sc = parse(&text).unwrap_or_else(|e| panic!("{e}"));
            let n = sc.vehicle.built().rotors.as_ref().unwrap().count();
            assert_eq!(n, if preset == "hex_x" { 6 } else { 4 });
        }
        // The tables, each rotor's axis defaulting to up.
        let sc = parse(&with_rotors(&px4_quad_x("-0.016", ""))).unwrap_or_else(|e| panic!("{e}"));
        let spec = sc.vehicle.rotors.as_ref().unwrap();
        assert_eq!(spec.rotors.len(), 4);
        assert_eq!(spec.rotors[0].axis_frd, [0.0, 0.0, -1.0]);
        assert_eq!(spec.rotors[2].km, -0.016);
    }

    #[test]
    fn rotor_errors_name_the_file_the_line_and_the_key() {
        // An unknown preset: the parser's error, at its line.
        let e = parse(&with_rotors(
            "[vehicle.rotors]\npreset = \"quad_y\"\narm_length = 0.25\n",
        ))
        .unwrap_err();
        assert_eq!(e.line, Some(8), "{e}");
        assert!(e.to_string().contains("quad_x"), "{e}");
        // A preset without its arm: placed at the table.
        rotor_error(
            "[vehicle.rotors]\npreset = \"quad_x\"\nyaw_moment_per_force = 0.016\n\
             force_max = 6.0\n",
            7,
            "vehicle.rotors.arm_length",
            "missing",
        );
        rotor_error(
            "[vehicle.rotors]\npreset = \"hex_x\"\narm_length = -0.25\n\
             yaw_moment_per_force = 0.016\nforce_max = 6.0\n",
            9,
            "vehicle.rotors.arm_length",
            "positive",
        );
        // Rotor tables and a preset's keys together.
        let mut text = px4_quad_x("-0.016", "");
        text = text.replacen(
            "force_max = 6.0\n",
            "force_max = 6.0\narm_length = 0.2\n",
            1,
        );
        rotor_error(&text, 9, "vehicle.rotors.arm_length", "not with");
        // A rotor's bad km, and a rotor axis that is no direction: the rotor's own line.
        rotor_error(
            &px4_quad_x("inf", ""),
            17,
            "vehicle.rotors.rotor[2].km",
            "finite",
        );
        rotor_error(
            &px4_quad_x("-0.016", "axis_frd = [0.0, 0.0, 0.0]\n"),
            14,
            "vehicle.rotors.rotor[1].axis_frd",
            "direction",
        );
        // Spins that cannot yaw: km of one sign on every rotor (rank 3).
        rotor_error(
            &px4_quad_x("0.016", "").replace("km = -0.016", "km = 0.016"),
            9,
            "vehicle.rotors.rotor",
            "rank 3",
        );
        // Three rotors.
        let three: String = px4_quad_x("-0.016", "")
            .split_inclusive("[[vehicle.rotors.rotor]]")
            .take(4)
            .collect::<String>()
            .trim_end_matches("[[vehicle.rotors.rotor]]")
            .to_string();
        rotor_error(&three, 9, "vehicle.rotors.rotor", "3 rotor tables");
        // Limits out of order.
        rotor_error(
            "[vehicle.rotors]\narm_length = 0.25\nyaw_moment_per_force = 0.016\n\
             force_min = 6.0\nforce_max = 1.0\n",
            11,
            "vehicle.rotors.force_max",
            "force_min < force_max",
        );
    }

    /// `tables` after `GOOD`: the error names `key` at line `rel` of `tables` (1-based).
    fn appended_error(tables: &str, rel: usize, key: &str, needle: &str) {
        let e = parse(&format!("{GOOD}{tables}")).unwrap_err();
        let shown = e.to_string();
        assert_eq!(e.key.as_deref(), Some(key), "{shown}");
        assert_eq!(e.line, Some(GOOD.lines().count() + rel), "{shown}");
        assert!(shown.starts_with("test.toml:"), "{shown}");
        assert!(shown.contains(needle), "{shown} should mention {needle}");
    }

    #[test]
    fn the_plant_defaults_to_the_vehicle_key_by_key() {
        let sc = parse(GOOD).unwrap();
        assert_eq!(sc.plant.built(), sc.vehicle.built());
        assert!(sc.wind.is_none());
        let sc = parse(&format!(
            "{GOOD}[plant]\nmass = 0.9\ndrag = [0.1, 0.1, 0.05]\n"
        ))
        .unwrap();
        assert_eq!((sc.plant.built().mass, sc.vehicle.built().mass), (0.9, 0.7));
        assert_eq!(
            sc.plant.built().inertia_body,
            sc.vehicle.built().inertia_body
        );
        assert_eq!(sc.plant.drag, [0.1, 0.1, 0.05]);
        // Rotors: the limits and the lag key by key, the geometry from the vehicle.
        let text = format!(
            "{}[plant.rotors]\nforce_max = 4.0\ntime_constant = 0.05\n",
            with_rotors(
                "[vehicle.rotors]\npreset = \"quad_x\"\narm_length = 0.25\n\
                 yaw_moment_per_force = 0.016\nforce_min = 0.5\nforce_max = 6.0\n"
            )
        );
        let sc = parse(&text).unwrap_or_else(|e| panic!("{e}"));
        let (p, v) = (
            sc.plant.built().rotors.as_ref().unwrap(),
            sc.vehicle.built().rotors.as_ref().unwrap(),
        );
        assert_eq!(
            (p.force_min, p.force_max, p.time_constant),
            (0.5, 4.0, 0.05)
        );
        assert_eq!((v.force_max, v.time_constant), (6.0, 0.0));
        assert_eq!(p.allocation, v.allocation);
        // A longer arm: the preset and its moment stay the vehicle's.
        let sc = parse(&text.replace("force_max = 4.0", "arm_length = 0.3")).unwrap();
        let p = sc.plant.built().rotors.as_ref().unwrap();
        assert_ne!(p.allocation, v.allocation);
        assert_eq!(p.geometry.count(), 4);
    }

    #[test]
    fn plant_wind_and_sine_errors_name_the_file_the_line_and_the_key() {
        appended_error("[plant]\nmass = -1.0\n", 2, "plant.mass", "positive");
        appended_error(
            "[plant]\ninertia = [1.0, 1.0, -1.0]\n",
            2,
            "plant.inertia",
            "positive definite",
        );
        // Gravity is shared: `plant.g` is no key.
        appended_error("[plant]\ng = 9.0\n", 2, "plant.g", "unknown field");
        appended_error(
            "[plant]\ndrag = [0.1, -0.1, 0.0]\n",
            2,
            "plant.drag",
            "non-negative",
        );
        // Rotors on a plant whose vehicle has none: the limits must be given.
        appended_error(
            "[plant.rotors]\narm_length = 0.2\nyaw_moment_per_force = 0.016\n",
            1,
            "plant.rotors.force_max",
            "no rotors",
        );
        appended_error(
            "[plant.rotors]\narm_length = 0.2\nyaw_moment_per_force = 0.016\n\
             force_min = 2.0\nforce_max = 1.0\n",
            5,
            "plant.rotors.force_max",
            "force_min < force_max",
        );
        // A wind without drag would do nothing.
        appended_error("[wind]\nmean = [3.0, 0.0, 0.0]\n", 1, "wind", "plant.drag");
        let drag = "[plant]\ndrag = [0.1, 0.1, 0.1]\n";
        appended_error(
            &format!("{drag}[wind]\nturbulence = \"light\"\nsigma = [1.0, 1.0, 1.0]\n"),
            5,
            "wind.sigma",
            "not with",
        );
        appended_error(
            &format!("{drag}[wind]\nsigma = [1.0, -1.0, 1.0]\n"),
            4,
            "wind.sigma",
            "non-negative",
        );
        appended_error(
            &format!("{drag}[wind]\nturbulence = \"gale\"\n"),
            4,
            "wind.turbulence",
            "moderate",
        );
        appended_error(
            &format!("{drag}[wind]\nturbulence = \"light\"\naltitude = 1.0\n"),
            5,
            "wind.altitude",
            "1000 ft",
        );
        appended_error(
            &format!("{drag}[wind]\nscale_length = [1.0, 0.0, 1.0]\n"),
            4,
            "wind.scale_length",
            "positive",
        );
        appended_error(
            "[[disturbance]]\nt_start = 1.0\ntorque = [0.0, 1.0, 0.0]\n\
             sine = { frequency_hz = 600.0 }\n",
            4,
            "disturbance[0].sine.frequency_hz",
            "half of rates.plant_hz",
        );
        appended_error(
            "[[disturbance]]\nt_start = 1.0\nsine = { frequency_hz = 1.0, phase = inf }\n",
            3,
            "disturbance[0].sine.phase",
            "finite",
        );
        appended_error(
            "[[disturbance]]\nt_start = 1.0\nsine = { frequency = 1.0 }\n",
            3,
            "disturbance[0].sine",
            "unknown field",
        );
        // The good ones parse.
        let sc = parse(&format!(
            "{GOOD}{drag}[wind]\nmean = [2.0, 0.0, 0.0]\nturbulence = \"severe\"\nseed = 4\n\
             [[disturbance]]\nt_start = 1.0\ntorque = [0.0, 1.0, 0.0]\n\
             sine = {{ frequency_hz = 2.0, phase = 0.5 }}\n"
        ))
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(sc.wind.as_ref().unwrap().seed, 4);
        assert_eq!(sc.disturbances[0].sine.unwrap().frequency_hz, 2.0);
    }

    #[test]
    fn missing_file_is_a_clear_error() {
        let e = Scenario::from_file(Path::new("/nonexistent/x.toml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.toml"));
    }

    #[test]
    fn the_shipped_scenarios_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
        let mut n = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2);
    }

    #[test]
    fn sensor_errors_name_the_file_the_line_and_the_key() {
        let gnss = "[sensors.gnss]\npreset = \"neo-m9n\"\n";
        appended_error(
            &format!("{gnss}delay_s = 0.8\n"),
            3,
            "sensors.gnss.delay_s",
            "at most",
        );
        appended_error(
            &format!("[sensors.imu]\nrate_hz = 5000.0\n{gnss}"),
            2,
            "sensors.imu.rate_hz",
            "at most",
        );
        appended_error(
            "[sensors.gnss]\npreset = \"neo-m8\"\n",
            2,
            "sensors.gnss.preset",
            "unknown variant",
        );
        appended_error("[sensors]\nseed = 1\n", 1, "sensors", "position source");
        let sc = parse(&format!(
            "{GOOD}[sensors]\nseed = 2\n[sensors.gnss]\npreset = \"zed-f9p-rtk\"\nrate_hz = 5.0\n"
        ))
        .unwrap();
        let p = crate::sensors::SensorParams::from_spec(sc.sensors.as_ref().unwrap());
        assert_eq!(p.seed, 2);
        assert_eq!(p.gnss.unwrap().rate_hz, 5.0, "the override");
        assert_eq!(
            p.gnss.unwrap().horizontal_sigma,
            crate::sensors::GnssParams::ZED_F9P_RTK.horizontal_sigma,
            "the preset"
        );
        assert_eq!(p.imu, crate::sensors::ImuParams::ICM_42688_P);
        assert!(parse(GOOD).unwrap().sensors.is_none());
    }

    #[test]
    fn the_estimators_own_beliefs_are_checked_and_taken_apart_from_the_sensors() {
        let gnss = "[sensors.gnss]\npreset = \"neo-m9n\"\n";
        appended_error(
            &format!("{gnss}[sensors.estimator]\naccel_noise_density = -1.0\n"),
            4,
            "sensors.estimator.accel_noise_density",
            "",
        );
        appended_error(
            &format!("{gnss}[sensors.estimator]\nmocap_position_sigma = 0.01\n"),
            4,
            "sensors.estimator.mocap_position_sigma",
            "needs [sensors.mocap]",
        );
        appended_error(
            &format!("{gnss}[sensors.estimator]\naccel_noise = 0.35\n"),
            4,
            "sensors.estimator.accel_noise",
            "unknown field",
        );
        let believed =
            "[sensors.estimator]\naccel_noise_density = 2e-2\ngyro_noise_density = 2e-3\n";
        let sc = parse(&format!("{GOOD}{gnss}{believed}")).unwrap();
        // The simulated IMU keeps its datasheet; the filter believes the table.
        let p = crate::sensors::SensorParams::from_spec(sc.sensors.as_ref().unwrap());
        assert_eq!(p.imu, crate::sensors::ImuParams::ICM_42688_P);
        let filter = crate::node::estimator_of(&sc, 1e-3).unwrap();
        let q = filter.params().process;
        assert_eq!((q.accel_noise_density, q.gyro_noise_density), (2e-2, 2e-3));
        let plain = parse(&format!("{GOOD}{gnss}")).unwrap();
        let q = crate::node::estimator_of(&plain, 1e-3)
            .unwrap()
            .params()
            .process;
        assert_eq!(
            q.accel_noise_density,
            crate::sensors::ImuParams::ICM_42688_P.accel_noise_density
        );
    }
}
