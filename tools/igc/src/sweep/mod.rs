//! `igc sweep SWEEP.toml --out DIR`: many flights of one scenario with keys varied (grids and
//! seeded random draws), all in-process on every core; one row per flight in `flights.csv`,
//! (and `flights.parquet`), the run in `sweep.json`, the worst flights as plain scenarios in `replay/`, and figures.
//! `igc sweep merge DIR... --out DIR` joins the shards of `--shard K/N` runs into the same
//! files as one run. The book's chapter "Sweeps" has the file format and the commands.

mod draws;
mod figures;
pub mod flight;
mod keys;
mod merge;
mod parquet_out;
mod record;
mod report;
mod run;
mod shard;
pub mod spec;

use clap::{Args, Subcommand};
use record::{check_same_run, finish, read_json, run_record, write_json};
use serde_json::json;
use shard::Shard;
use spec::Sweep;
use std::path::{Path, PathBuf};

/// `igc sweep`'s arguments.
#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SweepArgs {
    #[command(subcommand)]
    command: Option<SweepCommand>,
    /// The sweep file.
    sweep: Option<PathBuf>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum SweepCommand {
    /// Join the `--shard K/N` runs of one sweep (their --out directories) into one result.
    Merge {
        /// The shards' output directories, all N of them.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        #[command(flatten)]
        output: Output,
    },
}

/// What a run and a merge write, and how loudly.
#[derive(Args)]
struct Output {
    #[arg(long, default_value = "out/sweep")]
    out: PathBuf,
    /// Flights listed as the worst (each with a replay scenario).
    #[arg(long, default_value_t = 10)]
    worst: usize,
    /// Skip the PNG figures.
    #[arg(long)]
    no_plots: bool,
    /// No progress or summary lines.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct RunArgs {
    #[command(flatten)]
    output: Output,
    /// Worker threads (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Fly only the flights with index % N == K - 1, e.g. `--shard 2/4`.
    #[arg(long, value_parser = Shard::parse, value_name = "K/N")]
    shard: Option<Shard>,
    /// Go on from the rows already in DIR/flights.csv (after Ctrl-C or a lost job).
    #[arg(long)]
    resume: bool,
}

/// Runs `igc sweep`; the exit code (130 when interrupted).
pub fn main(args: SweepArgs) -> Result<i32, String> {
    match (args.command, args.sweep) {
        (Some(SweepCommand::Merge { dirs, output: o }), _) => {
            merge::merge(&dirs, &o.out, o.worst, !o.no_plots, !o.quiet).map(|()| 0)
        }
        (None, Some(file)) => run_sweep(&file, &args.run),
        (None, None) => Err("igc sweep: give a sweep file (SWEEP.toml) or `merge DIR...`".into()),
    }
}

/// The thread count: `--threads`, else the cores this process may use.
fn threads(asked: Option<usize>) -> Result<usize, String> {
    match asked {
        Some(0) => Err("--threads 0: at least 1".into()),
        Some(n) if n > 1024 => Err(format!("--threads {n}: at most 1024")),
        Some(n) => Ok(n),
        None => Ok(std::thread::available_parallelism().map_or(1, |n| n.get())),
    }
}

/// Creates `out`; a path that is a file says so.
fn create_out(out: &Path) -> Result<(), String> {
    if out.is_file() {
        return Err(format!(
            "--out {}: is a file, not a directory",
            out.display()
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| format!("--out {}: cannot create: {e}", out.display()))
}

fn run_sweep(file: &Path, a: &RunArgs) -> Result<i32, String> {
    let sweep = Sweep::from_file(file)?;
    let shard = a.shard.unwrap_or(Shard::WHOLE);
    let threads = threads(a.threads)?;
    create_out(&a.output.out)?;
    let csv_path = run::flights_csv(&a.output.out);
    let json_path = a.output.out.join("sweep.json");
    let (start, wall_before) = if a.resume {
        let before = read_json(&json_path)?;
        check_same_run(&before, &sweep, shard, &json_path)?;
        let wall = before["wall_time_s"].as_f64().unwrap_or(0.0);
        (run::rows_done(&sweep, shard, &a.output.out)?, wall)
    } else if csv_path.exists() {
        return Err(format!(
            "{}: exists: give --resume to go on from its rows, or another --out",
            csv_path.display()
        ));
    } else {
        (0, 0.0)
    };
    let len = shard.len(sweep.flights);
    if !a.output.quiet {
        igc::say!(
            "sweep {}: {} flights ({} in shard {}/{}), {} done, {threads} threads",
            file.display(),
            sweep.flights,
            len,
            shard.k,
            shard.n,
            start
        );
    }
    let mut record = run_record(&sweep, shard, threads);
    record["complete"] = json!(false);
    record["wall_time_s"] = json!(wall_before);
    write_json(&json_path, &record)?;
    let flown = run::fly_all(
        &sweep,
        shard,
        &a.output.out,
        start,
        threads,
        !a.output.quiet,
    )?;
    let wall = wall_before + flown.wall_s;
    record["wall_time_s"] = json!(wall);
    record["this_run"] = json!({
        "flights": flown.flown,
        "wall_time_s": flown.wall_s,
        "flights_per_s": flown.flown as f64 / flown.wall_s.max(1e-9),
        "flights_per_s_per_thread": flown.flown as f64 / flown.wall_s.max(1e-9) / threads as f64,
    });
    record["peak_rss_kib"] = json!(run::peak_rss_kib());
    if flown.interrupted {
        record["flights"] = json!({ "done": flown.rows });
        write_json(&json_path, &record)?;
        igc::say!(
            "sweep: stopped with {} of {len} flights in {}; go on with --resume",
            flown.rows,
            csv_path.display()
        );
        return Ok(130);
    }
    finish(
        &sweep,
        &a.output.out,
        a.output.worst,
        !a.output.no_plots,
        &mut record,
        !a.output.quiet,
    )?;
    record["complete"] = json!(true);
    write_json(&json_path, &record)?;
    Ok(0)
}
