//! What the in-process scenario tests share: a shipped scenario flown by `igc sim`'s loop.

use igc::log::LogRow;
use igc::metrics::{default_windows, summarize, Summary};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use std::path::Path;

/// `scenarios/NAME.toml` flown in-process: the scenario, every log row, the summary.
pub fn run(name: &str) -> (Scenario, Vec<LogRow>, Summary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    let sc = Scenario::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulation::from_scenario(&sc);
    let mut rows = Vec::new();
    sim.run(|r| rows.push(*r));
    let summary = summarize(name, &sc, &rows, &default_windows(&sc));
    (sc, rows, summary)
}
