//! The parts of the `igc` command that other crates reuse: `igc sweep` (its file, its flights
//! and their table: the Python package runs sweeps through it) and the figures it draws.

pub mod plots;
pub mod sweep;
