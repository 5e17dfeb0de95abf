//! A scenario loaded, flown in-process and judged: what `igc sim` does, without its files.
//!
//! `cargo run --release -p igc-examples --example fly -- [SCENARIO] [DURATION_S]`
//! (default: the paper's Simulink experiment, its whole duration).

use igc::metrics::{default_windows, summarize};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    match fly() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fly: {e}");
            ExitCode::FAILURE
        }
    }
}

fn fly() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let default = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper-simulink.toml"
    );
    let path = PathBuf::from(args.next().unwrap_or_else(|| default.into()));
    // The file is parsed and checked once; an error names the file, line and key.
    let mut scenario = Scenario::from_file(&path)?;
    if let Some(duration) = args.next() {
        scenario.duration = duration
            .parse()
            .map_err(|e| format!("DURATION_S `{duration}`: {e}"))?;
    }

    // The four guarded nodes the processes run, chained in the lockstep order.
    let mut sim = Simulation::from_scenario(&scenario);
    let mut rows = Vec::new();
    let started = Instant::now();
    sim.run_checked(|row| rows.push(*row))?;
    let wall_s = started.elapsed().as_secs_f64();

    // The paper's figures of merit over the scenario's judged windows.
    let summary = summarize("fly", &scenario, &rows, &default_windows(&scenario));
    println!(
        "{}: {} rows, {:.1} s flown in {:.3} s wall",
        path.display(),
        summary.rows,
        scenario.duration,
        wall_s
    );
    for w in &summary.windows {
        println!(
            "  {:5.1}-{:5.1} s: max |D| {:.2e} m, max speed error {:.3} %",
            w.t_start,
            w.t_end,
            w.max_dist,
            100.0 * w.max_speed_error
        );
    }
    println!("  final |D| {:.2e} m", summary.final_dist);
    Ok(())
}
