//! Scenario keys set from Python: a dotted path (`vehicle.mass`, `obstacle[1].radius`,
//! `gains.k_p`) into the file's TOML document, and Python values as TOML values.

use pyo3::exceptions::{PyKeyError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use toml::Value;

/// One step of a key path: a table key, optionally indexed (`obstacle[1]`).
struct Step<'a> {
    name: &'a str,
    index: Option<usize>,
}

fn parse(key: &str) -> Result<Vec<Step<'_>>, String> {
    let mut steps = Vec::new();
    for part in key.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => {
                let digits = rest
                    .strip_suffix(']')
                    .ok_or_else(|| format!("`{key}`: `{part}` lacks its closing `]`"))?;
                let i = digits
                    .parse::<usize>()
                    .map_err(|_| format!("`{key}`: `[{digits}]` is not an index"))?;
                (name, Some(i))
            }
            None => (part, None),
        };
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!("`{key}`: `{part}` is not a key name"));
        }
        steps.push(Step { name, index });
    }
    Ok(steps)
}

/// Sets `key` in `doc` to `value`, creating missing tables on the way (`wind.speed` in a file
/// without `[wind]`). An integer given where the file has a float becomes a float.
pub fn set(doc: &mut toml::Table, key: &str, value: Value) -> PyResult<()> {
    let steps = parse(key).map_err(PyKeyError::new_err)?;
    let (last, path) = steps.split_last().expect("split gives one part at least");
    let mut table = doc;
    for step in path {
        let slot = table
            .entry(step.name)
            .or_insert_with(|| Value::Table(Default::default()));
        let slot = match step.index {
            None => slot,
            Some(i) => index_into(slot, i, key, step.name)?,
        };
        table = slot.as_table_mut().ok_or_else(|| {
            PyKeyError::new_err(format!("`{key}`: `{}` is not a table", step.name))
        })?;
    }
    let slot = match last.index {
        None => {
            let old = table.get(last.name);
            let value = conform(old, value);
            table.insert(last.name.to_string(), value);
            return Ok(());
        }
        Some(i) => {
            let arr = table
                .get_mut(last.name)
                .ok_or_else(|| PyKeyError::new_err(format!("`{key}`: no `{}`", last.name)))?;
            index_into(arr, i, key, last.name)?
        }
    };
    *slot = conform(Some(slot), value);
    Ok(())
}

fn index_into<'a>(slot: &'a mut Value, i: usize, key: &str, name: &str) -> PyResult<&'a mut Value> {
    let arr = slot
        .as_array_mut()
        .ok_or_else(|| PyKeyError::new_err(format!("`{key}`: `{name}` is not an array")))?;
    let len = arr.len();
    arr.get_mut(i).ok_or_else(|| {
        PyKeyError::new_err(format!("`{key}`: `{name}` has {len} entries, no index {i}"))
    })
}

/// An integer where the file has a float is the float (`vehicle.mass = 1`).
fn conform(old: Option<&Value>, value: Value) -> Value {
    match (old, value) {
        (Some(Value::Float(_)), Value::Integer(i)) => Value::Float(i as f64),
        (Some(Value::Array(old)), Value::Array(new)) => Value::Array(
            new.into_iter()
                .enumerate()
                .map(|(k, v)| conform(old.get(k).or(old.first()), v))
                .collect(),
        ),
        (_, value) => value,
    }
}

/// A Python value (bool, int, float, str, list/tuple, dict, or a numpy array or scalar through
/// `tolist()`) as a TOML value.
pub fn to_toml(v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<Value>> = v.try_iter()?.map(|x| to_toml(&x?)).collect();
        return Ok(Value::Array(items?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, x) in d.iter() {
            t.insert(k.extract::<String>()?, to_toml(&x)?);
        }
        return Ok(Value::Table(t));
    }
    if v.hasattr("tolist")? {
        return to_toml(&v.call_method0("tolist")?);
    }
    Err(PyTypeError::new_err(format!(
        "a scenario value must be a bool, int, float, str, list or dict, got {}",
        v.get_type().name()?
    )))
}
