//! STUB (replaced by the real module)
use crate::scenario::CurveSpec;
use nalgebra::Vector3;
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint { pub s: f64, pub r: Vector3<f64>, pub dr_ds: Vector3<f64>, pub d2r_ds2: Vector3<f64>, pub dr_dt: Vector3<f64>, pub d2r_dsdt: Vector3<f64> }
#[derive(Debug, Clone)]
pub struct Curve;
impl Curve {
    pub fn from_spec(_spec: &CurveSpec) -> Result<Curve, String> { todo!() }
    pub fn eval(&self, _s: f64, _t: f64) -> CurvePoint { todo!() }
    pub fn position(&self, _s: f64, _t: f64) -> Vector3<f64> { todo!() }
    pub fn direction_sign(&self) -> f64 { todo!() }
    pub fn is_closed(&self) -> bool { todo!() }
    pub fn s_range(&self) -> (f64, f64) { todo!() }
    pub fn closest_global(&self, _p: &Vector3<f64>, _t: f64) -> CurvePoint { todo!() }
    pub fn refine(&self, _p: &Vector3<f64>, _t: f64, _s0: f64) -> CurvePoint { todo!() }
    pub fn polyline(&self, _t: f64, _n: usize) -> Vec<Vector3<f64>> { todo!() }
}
#[derive(Debug, Clone, Default)]
pub struct ClosestPointTracker;
impl ClosestPointTracker {
    pub fn new() -> Self { Self }
    pub fn closest(&mut self, _curve: &Curve, _p: &Vector3<f64>, _t: f64) -> CurvePoint { todo!() }
    pub fn reset(&mut self) {}
}
pub fn check_expression(_text: &str) -> Result<(), String> { Ok(()) }
