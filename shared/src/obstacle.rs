//! STUB (replaced by the real module)
use crate::scenario::ObstacleSpec;
use nalgebra::Vector3;
#[derive(Debug, Clone)]
pub struct Obstacle;
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestObstacle { pub index: usize, pub point: Vector3<f64>, pub distance: f64, pub inside: bool, pub outward: Vector3<f64>, pub velocity: Vector3<f64> }
impl Obstacle {
    pub fn from_spec(_spec: &ObstacleSpec) -> Result<Obstacle, String> { todo!() }
    pub fn nearest(&self, _p: &Vector3<f64>, _t: f64) -> NearestObstacle { todo!() }
}
#[derive(Debug, Clone, Default)]
pub struct ObstacleSet;
impl ObstacleSet {
    pub fn from_specs(_specs: &[ObstacleSpec]) -> Result<ObstacleSet, String> { Ok(Self) }
    pub fn is_empty(&self) -> bool { true }
    pub fn len(&self) -> usize { 0 }
    pub fn get(&self, _i: usize) -> &Obstacle { todo!() }
    pub fn nearest(&self, _p: &Vector3<f64>, _t: f64) -> Option<NearestObstacle> { None }
}
