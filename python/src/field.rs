//! The field, the closest curve point and the obstacles at arrays of points: one call, a Rust
//! loop over the points (the GIL released), the same evaluation as one point at a time.

use igc::curve::{Curve, CurvePoint};
use igc::field::VectorField;
use igc::scenario::{Scenario, MAX_MAGNITUDE};
use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Points and their times, checked: finite, within [`MAX_MAGNITUDE`], at times where the curve
/// is defined.
pub struct Points {
    p: Vec<[f64; 3]>,
    t: Vec<f64>,
}

impl Points {
    /// From an (N, 3) array and a time (a number, or an (N,) array).
    pub fn new(
        sc: &Scenario,
        points: &PyReadonlyArray2<'_, f64>,
        t: &Bound<'_, PyAny>,
    ) -> PyResult<Points> {
        let shape = points.shape();
        if shape[1] != 3 {
            return Err(PyValueError::new_err(format!(
                "points: shape (N, 3) expected, got ({}, {})",
                shape[0], shape[1]
            )));
        }
        let view = points.as_array();
        let p: Vec<[f64; 3]> = view
            .rows()
            .into_iter()
            .map(|r| [r[0], r[1], r[2]])
            .collect();
        let t = match t.extract::<f64>() {
            Ok(t) => vec![t; p.len()],
            Err(_) => {
                let arr: PyReadonlyArray1<'_, f64> = t.extract().map_err(|_| {
                    PyValueError::new_err("t: a number or a float64 array of shape (N,)")
                })?;
                if arr.len() != p.len() {
                    return Err(PyValueError::new_err(format!(
                        "t: {} times for {} points",
                        arr.len(),
                        p.len()
                    )));
                }
                arr.as_array().to_vec()
            }
        };
        let mut defined_at = None;
        for (i, (&pi, &ti)) in p.iter().zip(&t).enumerate() {
            if defined_at != Some(ti) {
                check_time(sc, ti, i)?;
                defined_at = Some(ti);
            }
            check_coordinates(pi, ti, i)?;
        }
        Ok(Points { p, t })
    }

    fn len(&self) -> usize {
        self.p.len()
    }

    fn iter(&self) -> impl Iterator<Item = (Vector3<f64>, f64)> + '_ {
        self.p
            .iter()
            .zip(&self.t)
            .map(|(p, &t)| (Vector3::from(*p), t))
    }

    /// Each point with its global closest curve point (`Curve::closest_global`'s bits), found
    /// on every core in contiguous chunks, run by run of equal times within a chunk: the
    /// curve's samples at a time are evaluated once for the run.
    fn with_closest(&self, curve: &Curve) -> Vec<(Vector3<f64>, f64, CurvePoint)> {
        in_chunks(self.len(), |r| {
            closest_runs(curve, &self.p[r.clone()], &self.t[r])
        })
        .concat()
    }
}

/// The closest curve points of `p` at times `t`, run by run of equal times.
fn closest_runs(curve: &Curve, p: &[[f64; 3]], t: &[f64]) -> Vec<(Vector3<f64>, f64, CurvePoint)> {
    let mut out = Vec::with_capacity(p.len());
    let mut start = 0;
    while start < p.len() {
        let t_run = t[start];
        let end = start + t[start..].iter().take_while(|&&ti| ti == t_run).count();
        let run: Vec<Vector3<f64>> = p[start..end].iter().map(|x| Vector3::from(*x)).collect();
        let closest = curve.closest_global_each(&run, t_run);
        out.extend(run.into_iter().zip(closest).map(|(x, c)| (x, t_run, c)));
        start = end;
    }
    out
}

/// `t` checked as [`Points::new`] checks each time (`i` names the point in the error).
pub fn check_time(sc: &Scenario, t: f64, i: usize) -> PyResult<()> {
    if !(t.is_finite() && t.abs() <= MAX_MAGNITUDE) {
        return Err(PyValueError::new_err(format!(
            "point {i}: t = {t} s: at most {MAX_MAGNITUDE:e} in magnitude and finite"
        )));
    }
    match sc.curve.built().undefined_at(t) {
        Some(why) => Err(PyValueError::new_err(format!(
            "point {i}: no field at t = {t} s: the scenario's curve is undefined there ({why})"
        ))),
        None => Ok(()),
    }
}

/// `p` checked as [`Points::new`] checks each point.
pub fn check_coordinates(p: [f64; 3], t: f64, i: usize) -> PyResult<()> {
    if p.iter().all(|x| x.is_finite() && x.abs() <= MAX_MAGNITUDE) {
        return Ok(());
    }
    Err(PyValueError::new_err(format!(
        "point {i}: ({}, {}, {}) m at t = {t} s: each coordinate at most {MAX_MAGNITUDE:e} in \
         magnitude and finite",
        p[0], p[1], p[2]
    )))
}

/// Named output columns: `(name, values, width)`, width 1 or 3; values are f64, u8 or i64.
pub struct Columns(Vec<(&'static str, Column)>);

/// One output column.
pub enum Column {
    F(Vec<f64>, usize),
    U8(Vec<u8>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
}

impl Columns {
    /// As a dict of numpy arrays, shape (N,) or (N, 3).
    pub fn into_dict(self, py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        let d = PyDict::new(py);
        for (name, col) in self.0 {
            match col {
                Column::F(v, 1) => d.set_item(name, PyArray1::from_vec(py, v))?,
                Column::F(v, w) => {
                    let n = v.len() / w;
                    d.set_item(name, PyArray1::from_vec(py, v).reshape([n, w])?)?
                }
                Column::U8(v) => d.set_item(name, PyArray1::from_vec(py, v))?,
                Column::I64(v) => d.set_item(name, PyArray1::from_vec(py, v))?,
                Column::Bool(v) => d.set_item(name, PyArray1::from_vec(py, v))?,
            }
        }
        Ok(d)
    }

    /// One point's values as a dict of floats (width 1) and lists (width 3).
    pub fn into_point_dict(self, py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
        let d = PyDict::new(py);
        for (name, col) in self.0 {
            match col {
                Column::F(v, 1) => d.set_item(name, v[0])?,
                Column::F(v, _) => d.set_item(name, v)?,
                Column::U8(v) => d.set_item(name, v[0])?,
                Column::I64(v) => d.set_item(name, v[0])?,
                Column::Bool(v) => d.set_item(name, v[0])?,
            }
        }
        Ok(d)
    }
}

/// The field's evaluation of each point: one [`VectorField::eval`] per point, the points in
/// contiguous chunks on every core (each chunk with its own field: the same bits as one).
pub fn field(sc: &Scenario, pts: &Points) -> Columns {
    let parts = in_chunks(pts.len(), |range| {
        let vf = VectorField::from_scenario(sc);
        let mut part = FieldPart::with_capacity(range.len());
        for (p, t, closest) in closest_runs(vf.curve(), &pts.p[range.clone()], &pts.t[range]) {
            let e = vf.eval_from(&p, t, closest);
            part.f.extend_from_slice(e.f.as_slice());
            part.dist.push(e.curve.d.norm());
            part.r_star.extend_from_slice(e.curve.closest.r.as_slice());
            part.s_star.push(e.curve.closest.s);
            part.mode.push(e.mode as u8);
            part.obs_dist
                .push(e.obstacle.map_or(f64::INFINITY, |o| o.distance));
        }
        part
    });
    let mut all = FieldPart::with_capacity(pts.len());
    for part in parts {
        all.f.extend(part.f);
        all.dist.extend(part.dist);
        all.r_star.extend(part.r_star);
        all.s_star.extend(part.s_star);
        all.mode.extend(part.mode);
        all.obs_dist.extend(part.obs_dist);
    }
    Columns(vec![
        ("F", Column::F(all.f, 3)),
        ("dist", Column::F(all.dist, 1)),
        ("r_star", Column::F(all.r_star, 3)),
        ("s_star", Column::F(all.s_star, 1)),
        ("mode", Column::U8(all.mode)),
        ("obs_dist", Column::F(all.obs_dist, 1)),
    ])
}

/// The field's columns of some points.
struct FieldPart {
    f: Vec<f64>,
    dist: Vec<f64>,
    r_star: Vec<f64>,
    s_star: Vec<f64>,
    mode: Vec<u8>,
    obs_dist: Vec<f64>,
}

impl FieldPart {
    fn with_capacity(n: usize) -> FieldPart {
        FieldPart {
            f: Vec::with_capacity(3 * n),
            dist: Vec::with_capacity(n),
            r_star: Vec::with_capacity(3 * n),
            s_star: Vec::with_capacity(n),
            mode: Vec::with_capacity(n),
            obs_dist: Vec::with_capacity(n),
        }
    }
}

/// `work` on `0..n` cut into contiguous ranges, one thread per core (one range below a few
/// thousand points: a thread costs more than it saves), the results in order.
fn in_chunks<T: Send>(n: usize, work: impl Fn(std::ops::Range<usize>) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let chunk = n.div_ceil(threads).max(4096);
    if chunk >= n {
        return vec![work(0..n)];
    }
    let work = &work;
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..n)
            .step_by(chunk)
            .map(|start| scope.spawn(move || work(start..(start + chunk).min(n))))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// [`field`] at one point.
pub fn field_at(sc: &Scenario, p: [f64; 3], t: f64) -> Columns {
    field(
        sc,
        &Points {
            p: vec![p],
            t: vec![t],
        },
    )
}

/// The global closest curve point of each point.
pub fn closest(sc: &Scenario, pts: &Points) -> Columns {
    let curve = sc.curve.built();
    let n = pts.len();
    let (mut s, mut r, mut dist) = (
        Vec::with_capacity(n),
        Vec::with_capacity(3 * n),
        Vec::with_capacity(n),
    );
    for (p, _, c) in pts.with_closest(curve) {
        s.push(c.s);
        r.extend_from_slice(c.r.as_slice());
        dist.push((c.r - p).norm());
    }
    Columns(vec![
        ("s", Column::F(s, 1)),
        ("r", Column::F(r, 3)),
        ("dist", Column::F(dist, 1)),
    ])
}

/// The nearest obstacle of each point.
pub fn obstacles(sc: &Scenario, pts: &Points) -> Columns {
    let set = sc.obstacles.built();
    let n = pts.len();
    let (mut distance, mut index, mut point, mut inside) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(3 * n),
        Vec::with_capacity(n),
    );
    for (p, t) in pts.iter() {
        match set.nearest(&p, t) {
            Some(o) => {
                distance.push(o.distance);
                index.push(o.index as i64);
                point.extend_from_slice(o.point.as_slice());
                inside.push(o.inside);
            }
            None => {
                distance.push(f64::INFINITY);
                index.push(-1);
                point.extend_from_slice(&[f64::NAN; 3]);
                inside.push(false);
            }
        }
    }
    Columns(vec![
        ("distance", Column::F(distance, 1)),
        ("index", Column::I64(index)),
        ("point", Column::F(point, 3)),
        ("inside", Column::Bool(inside)),
    ])
}
