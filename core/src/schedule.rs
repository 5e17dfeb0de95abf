//! The fixed schedule of a run: plant period, outer divider, steps.

use crate::scenario::Scenario;

/// The fixed schedule of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Plant period, s.
    pub dt: f64,
    /// Plant steps per outer step.
    pub divider: u64,
    /// Plant steps in the run (states `0..=steps` are published).
    pub steps: u64,
    pub log_every: u64,
}

impl Schedule {
    pub fn of(sc: &Scenario) -> Schedule {
        Schedule {
            dt: 1.0 / sc.rates.plant_hz,
            divider: sc.rates.outer_divider(),
            steps: (sc.duration * sc.rates.plant_hz).round() as u64,
            log_every: sc.rates.log_every as u64,
        }
    }

    /// Outer period, s.
    pub fn dt_outer(&self) -> f64 {
        self.dt * self.divider as f64
    }

    /// The state guidance and outer compute from for state `k`.
    pub fn outer_base(&self, k: u64) -> u64 {
        k - k % self.divider
    }

    /// Is state `k` an outer tick (guidance and the outer loop compute from it)?
    pub fn is_tick(&self, k: u64) -> bool {
        k.is_multiple_of(self.divider)
    }
}
