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
    /// A log row every this many plant steps.
    pub log_every: u64,
}

impl Schedule {
    /// The schedule of `sc`'s `[rates]` and `duration`.
    pub fn from_scenario(sc: &Scenario) -> Schedule {
        Schedule {
            dt: sc.rates.plant_dt(),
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

/// How far down the chain a lockstep consumer is. Its wait for an owed input grows with it
/// (`failsafe.lockstep_wait_ms` times the stage), so that a producer further up is declared
/// lost first, its consumer's failsafe output reaches the next process before that one's own
/// wait ends, and only the process that is really gone is declared lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LockstepStage {
    /// The outer loop, owed the field.
    Outer = 1,
    /// The inner loop, owed the setpoint.
    Inner = 2,
    /// The plant or the bridge, owed the command.
    Plant = 3,
}

impl LockstepStage {
    /// How long (wall) this stage waits for an owed input.
    pub fn wait(self, failsafe: &crate::scenario::FailsafeSpec) -> std::time::Duration {
        std::time::Duration::from_secs_f64(failsafe.lockstep_wait_ms * 1e-3 * self as u32 as f64)
    }
}
