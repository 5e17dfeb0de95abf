//! `sweep.json`: what a sweep was (the spec, the seed, the shard) and what it gave (the counts,
//! the worst flights, the figures), shared by a run and a merge.

use super::figures;
use super::flight;
use super::parquet_out;
use super::report;
use super::shard::Shard;
use super::spec::Sweep;
use serde_json::json;
use std::path::Path;

/// What `sweep.json` says of the sweep before any flight: the spec, the seed, the shard.
pub fn run_record(sweep: &Sweep, shard: Shard, threads: usize) -> serde_json::Value {
    let spec: serde_json::Value = sweep
        .text
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| serde_json::to_value(t).ok())
        .unwrap_or_default();
    json!({
        "sweep_file": sweep.file,
        "scenario_file": sweep.scenario_file,
        "seed": sweep.seed,
        "spec": spec,
        "sweep_toml": sweep.text,
        "scenario_toml": sweep.scenario_text,
        "flights_in_sweep": sweep.flights,
        "shard": { "k": shard.k, "n": shard.n, "flights": shard.len(sweep.flights) },
        "threads": threads,
        "columns": flight::header(sweep),
    })
}

/// A resumed run must be the same sweep, seed and shard.
pub fn check_same_run(
    before: &serde_json::Value,
    sweep: &Sweep,
    shard: Shard,
    path: &Path,
) -> Result<(), String> {
    let now = run_record(sweep, shard, 1);
    for key in ["sweep_toml", "scenario_toml", "seed", "shard"] {
        if before[key] != now[key] {
            return Err(format!(
                "{}: `{key}` differs from this run's: --resume goes on only with the same sweep \
                 file, base scenario and --shard",
                path.display()
            ));
        }
    }
    Ok(())
}

/// The counts, the worst flights with their replays and the figures, into `record`.
pub fn finish(
    sweep: &Sweep,
    out: &Path,
    worst: usize,
    plots: bool,
    record: &mut serde_json::Value,
    say: bool,
) -> Result<(), String> {
    let mut agg = figures::Aggregates::new(sweep);
    let (counts, worst) = report::read_rows(sweep, out, worst, |r| agg.push(sweep, r))?;
    let listed = report::write_replays(sweep, out, &worst)?;
    parquet_out::write(sweep, out)?;
    let files = if plots { agg.draw(out)? } else { Vec::new() };
    let wall = record["wall_time_s"].as_f64().unwrap_or(0.0);
    record["flights"] = serde_json::to_value(&counts).unwrap_or_default();
    record["flights_per_s"] = json!(counts.flights as f64 / wall.max(1e-9));
    record["worst"] = serde_json::to_value(&listed).unwrap_or_default();
    record["figures"] = json!(files);
    if say {
        igc::say!(
            "sweep: {} flights, {} succeeded, {} failed ({} invalid, {} diverged) in {wall:.1} s \
             ({:.1} flights/s)",
            counts.flights,
            counts.succeeded,
            counts.failed,
            counts.invalid,
            counts.diverged,
            counts.flights as f64 / wall.max(1e-9)
        );
        for w in &listed {
            let d = w.max_dist.map_or("-".into(), |d| format!("{d:.4} m"));
            igc::say!("worst: flight {} (max |D| {d}): {}", w.flight, w.replay);
        }
    }
    Ok(())
}

pub fn read_json(path: &Path) -> Result<serde_json::Value, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

pub fn write_json(path: &Path, v: &serde_json::Value) -> Result<(), String> {
    let text = serde_json::to_string_pretty(v).unwrap_or_default() + "\n";
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}
