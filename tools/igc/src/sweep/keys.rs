//! Scenario keys by their dotted path (`gains.k_v`, `initial.position[0]`,
//! `disturbance[0].force[1]`), read and set on the parsed TOML document before the scenario
//! loader checks it.

use toml::Value;

/// One step of a path: a table's key or an array's index.
#[derive(Debug, Clone, PartialEq)]
enum Step {
    Key(String),
    Index(usize),
}

/// A dotted key path into a scenario document.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyPath {
    text: String,
    steps: Vec<Step>,
}

impl KeyPath {
    /// Parses `a.b[2].c`; the error says what is wrong with the text.
    pub fn parse(text: &str) -> Result<KeyPath, String> {
        let mut steps = Vec::new();
        for part in text.split('.') {
            let (name, mut rest) = part.split_at(part.find('[').unwrap_or(part.len()));
            let name_ok = !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !name_ok {
                return Err(format!(
                    "{text:?} is not a dotted key path (names of letters, digits, `_` or `-`, \
                     joined by `.`, each with optional `[index]`s, e.g. `disturbance[0].force[1]`)"
                ));
            }
            steps.push(Step::Key(name.to_string()));
            while !rest.is_empty() {
                let index = rest
                    .strip_prefix('[')
                    .and_then(|r| r.split_once(']'))
                    .and_then(|(i, r)| Some((i.parse::<usize>().ok()?, r)));
                let Some((i, r)) = index else {
                    return Err(format!(
                        "{text:?}: `{part}` has a malformed index (expected `name[0]`)"
                    ));
                };
                steps.push(Step::Index(i));
                rest = r;
            }
        }
        Ok(KeyPath {
            text: text.to_string(),
            steps,
        })
    }

    /// The path as written.
    pub fn as_str(&self) -> &str {
        &self.text
    }

    /// Whether `other` is this path or lies inside it (or the other way round): setting both
    /// would make one override the other.
    pub fn overlaps(&self, other: &KeyPath) -> bool {
        let n = self.steps.len().min(other.steps.len());
        self.steps[..n] == other.steps[..n]
    }

    /// The value at the path, if the document has one.
    pub fn get<'a>(&self, doc: &'a Value) -> Option<&'a Value> {
        self.steps.iter().try_fold(doc, |node, step| match step {
            Step::Key(k) => node.as_table()?.get(k),
            Step::Index(i) => node.as_array()?.get(*i),
        })
    }

    /// Sets the path to `value`, shaped like the value it replaces (a float where the document
    /// has an integer is rounded, an integer where it has a float becomes a float). Missing
    /// tables on the way are created (`plant.mass` in a scenario without `[plant]`); a missing
    /// array element is an error naming the path.
    pub fn set(&self, doc: &mut Value, value: Value) -> Result<(), String> {
        let value = conform(self.get(doc), value);
        let mut node = doc;
        for (depth, step) in self.steps.iter().enumerate() {
            let last = depth + 1 == self.steps.len();
            let prefix = self.prefix(depth);
            node = match step {
                Step::Key(k) => {
                    let Value::Table(t) = node else {
                        return Err(format!("`{prefix}` is not a table"));
                    };
                    if last {
                        t.insert(k.clone(), value);
                        return Ok(());
                    }
                    if !t.contains_key(k) {
                        if matches!(self.steps[depth + 1], Step::Index(_)) {
                            return Err(format!(
                                "`{}`: the base scenario has no array there",
                                self.prefix(depth + 1)
                            ));
                        }
                        t.insert(k.clone(), Value::Table(toml::Table::new()));
                    }
                    t.get_mut(k).expect("inserted above")
                }
                Step::Index(i) => {
                    let Value::Array(a) = node else {
                        return Err(format!("`{prefix}` is not an array"));
                    };
                    let len = a.len();
                    let Some(item) = a.get_mut(*i) else {
                        return Err(format!(
                            "`{}`: the base scenario has {len} element(s) there",
                            self.prefix(depth + 1)
                        ));
                    };
                    if last {
                        *item = value;
                        return Ok(());
                    }
                    item
                }
            };
        }
        Ok(())
    }

    /// The path's first `n` steps as text (`disturbance[0]`).
    fn prefix(&self, n: usize) -> String {
        let mut s = String::new();
        for step in &self.steps[..n] {
            match step {
                Step::Key(k) if s.is_empty() => s.push_str(k),
                Step::Key(k) => {
                    s.push('.');
                    s.push_str(k)
                }
                Step::Index(i) => s.push_str(&format!("[{i}]")),
            }
        }
        if s.is_empty() {
            "the document".into()
        } else {
            s
        }
    }
}

/// `value` shaped like `old`: a whole number for an integer key, a float for a float key.
fn conform(old: Option<&Value>, value: Value) -> Value {
    match (old, value) {
        (Some(Value::Integer(_)), Value::Float(x)) if x.is_finite() => {
            Value::Integer(x.round() as i64)
        }
        (Some(Value::Float(_)), Value::Integer(i)) => Value::Float(i as f64),
        (_, v) => v,
    }
}

/// `base` times `factor`: a number, or each number of an array (a `scale` dimension, e.g.
/// `vehicle.inertia` by 1.2).
pub fn scaled(base: &Value, factor: f64) -> Option<Value> {
    match base {
        Value::Float(x) => Some(Value::Float(x * factor)),
        Value::Integer(i) => Some(Value::Float(*i as f64 * factor)),
        Value::Array(items) => items
            .iter()
            .map(|v| scaled(v, factor))
            .collect::<Option<Vec<_>>>()
            .map(Value::Array),
        _ => None,
    }
}

/// A value as a CSV cell: numbers in shortest round-trip form, strings bare, the rest as TOML.
pub fn cell(value: &Value) -> String {
    match value {
        Value::Float(x) => {
            let mut s = String::new();
            igc::log::format_f64(*x, &mut s);
            s
        }
        Value::Integer(i) => i.to_string(),
        Value::String(s) => s.clone(),
        v => v.to_string(),
    }
}
