//! One part of a set split across two hosts (`igc launch --part`): which processes run where.
//! The two parts are joined by a gateway each (`igc-zenoh`), which carries the topics that cross
//! and the start and the end of the run.

use crate::ipc::process::*;
use std::fmt;

/// The process name of a part's gateway (node `igc-<run>-zenoh`, wake service `wake/zenoh`).
pub const GATEWAY: &str = "zenoh";

/// One part of a split set, by where its processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Part {
    /// Plant (or the MAVLink bridge) and inner loop: the flight computer.
    Vehicle,
    /// Guidance, outer loop, recorder and telemetry: a companion or ground computer.
    Ground,
}

impl Part {
    /// The processes of the set that run in this part (its gateway aside).
    pub fn processes(self) -> &'static [&'static str] {
        match self {
            Part::Vehicle => &[PLANT, INNER],
            Part::Ground => &[GUIDANCE, OUTER, RECORDER],
        }
    }

    /// The part across the link.
    pub fn other(self) -> Part {
        match self {
            Part::Vehicle => Part::Ground,
            Part::Ground => Part::Vehicle,
        }
    }

    /// Its name, as `--part` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Part::Vehicle => "vehicle",
            Part::Ground => "ground",
        }
    }
}

impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_two_parts_hold_each_process_of_the_set_once() {
        let mut all: Vec<&str> = [Part::Vehicle, Part::Ground]
            .iter()
            .flat_map(|p| p.processes().iter().copied())
            .collect();
        all.sort_unstable();
        // A split set never flies on an estimator (`[sensors]` with `--part` is refused).
        let mut expected = of_set(false);
        expected.sort_unstable();
        assert_eq!(all, expected);
        assert_eq!(Part::Vehicle.other(), Part::Ground);
        assert_eq!(Part::Ground.other().other(), Part::Ground);
    }
}
