//! `igc bench`: step timings measured along a real run (not a replayed state, so the closest-point
//! tracker and the field see what they see in flight), and the wall time of whole runs.

use igc::control::{InnerLoop, OuterLoop};
use igc::field::{Guidance, VectorField};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use serde::Serialize;
use std::error::Error;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

#[derive(Debug, Serialize)]
struct Stats {
    samples: usize,
    median_us: f64,
    p90_us: f64,
    p99_us: f64,
    max_us: f64,
}

/// Most samples per step timing (`--samples`): two vectors of this many `u64`.
pub const MAX_SAMPLES: usize = 1_000_000;
/// Most whole runs (`--runs`).
pub const MAX_RUNS: usize = 1000;

/// Quantiles of the samples, us; NaN without samples (found trying the stack: `--samples 0`
/// indexed an empty vector).
fn stats(mut ns: Vec<u64>) -> Stats {
    ns.sort_unstable();
    let q = |f: f64| {
        let last = ns.len().saturating_sub(1);
        ns.get((last as f64 * f).round() as usize)
            .map_or(f64::NAN, |&v| v as f64 / 1000.0)
    };
    Stats {
        samples: ns.len(),
        median_us: q(0.5),
        p90_us: q(0.9),
        p99_us: q(0.99),
        max_us: q(1.0),
    }
}

#[derive(Debug, Serialize)]
struct Report {
    scenario: String,
    outer_step_with_field: Stats,
    inner_step: Stats,
    run_simulated_s: f64,
    run_wall_s_min: f64,
    run_wall_s_median: f64,
    real_time_factor: f64,
    peak_rss_kib: Option<u64>,
    /// `--lockstep`: the set's wall time, runs alternated with the in-process ones.
    lockstep: Option<Lockstep>,
    /// The checkout the binary was run from (`git describe`), if known.
    commit: Option<String>,
}

#[derive(Debug, Serialize)]
struct Lockstep {
    runs: usize,
    /// `igc launch SCENARIO --no-plots` (lockstep), start to exit, s.
    wall_s_median: f64,
    wall_s_min: f64,
    /// The same count of in-process runs, each timed just before a lockstep run, s.
    in_process_wall_s_median: f64,
    /// Lockstep wall over in-process wall (medians).
    ratio: f64,
}

/// `git describe --always --dirty` of the checkout this binary lives in.
fn commit() -> Option<String> {
    let exe = std::env::current_exe().ok()?;
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(exe.parent()?)
        .args(["describe", "--always", "--dirty", "--abbrev=7"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !text.trim().is_empty()).then(|| text.trim().to_string())
}

/// One in-process run of `sc`, s.
fn in_process_wall(sc: &Scenario, path: &Path) -> Result<f64, Box<dyn Error>> {
    let mut s = Simulation::from_scenario(sc);
    let t0 = Instant::now();
    let mut last = 0.0;
    s.run_checked(|row| last = row.dist)
        .map_err(|d| format!("{}: {d}", path.display()))?;
    let wall = t0.elapsed().as_secs_f64();
    black_box(last);
    Ok(wall)
}

/// One lockstep run of the set (`igc launch SCENARIO --no-plots`, this binary), s.
fn lockstep_wall(path: &Path, out: &Path) -> Result<f64, Box<dyn Error>> {
    let exe = std::env::current_exe()?;
    let t0 = Instant::now();
    let done = std::process::Command::new(exe)
        .arg("launch")
        .arg(path)
        .args(["--no-plots", "--out"])
        .arg(out)
        .output()
        .map_err(|e| format!("--lockstep: cannot start `igc launch`: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    if !done.status.success() {
        let err = String::from_utf8_lossy(&done.stderr);
        let tail: Vec<&str> = err.lines().rev().take(5).collect();
        return Err(format!(
            "--lockstep: `igc launch {} --no-plots` failed ({}): {}",
            path.display(),
            done.status,
            tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
        )
        .into());
    }
    Ok(wall)
}

/// `runs` in-process runs and `runs` lockstep runs, alternated.
fn lockstep_against_in_process(
    sc: &Scenario,
    path: &Path,
    runs: usize,
) -> Result<Lockstep, Box<dyn Error>> {
    let dir = std::env::temp_dir().join(format!("igc-bench-{}", std::process::id()));
    let (mut inproc, mut set) = (Vec::new(), Vec::new());
    let result = (|| -> Result<(), Box<dyn Error>> {
        for i in 0..runs {
            inproc.push(in_process_wall(sc, path)?);
            set.push(lockstep_wall(path, &dir.join(format!("run-{i}")))?);
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result?;
    inproc.sort_by(f64::total_cmp);
    set.sort_by(f64::total_cmp);
    let (a, b) = (inproc[runs / 2], set[runs / 2]);
    Ok(Lockstep {
        runs,
        wall_s_median: b,
        wall_s_min: set[0],
        in_process_wall_s_median: a,
        ratio: b / a,
    })
}

/// Peak resident set size of this process (`VmHWM`), KiB.
pub fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Step timings along a run, each call of the bare law timed on its own (the nodes add their
/// checks around these; the whole runs include them): outer steps (field + steps 1-2) and
/// inner steps, ns.
fn step_timings(sc: &Scenario, samples: usize) -> Result<(Vec<u64>, Vec<u64>), Box<dyn Error>> {
    let schedule = igc::schedule::Schedule::from_scenario(sc);
    let mut plant = igc::plant::Plant::from_scenario(sc);
    let mut guidance = Guidance::new(VectorField::from_scenario(sc));
    let mut outer = OuterLoop::from_scenario(sc);
    let mut inner = InnerLoop::from_scenario(sc);
    let (dt, dt_outer) = (schedule.dt, schedule.dt_outer());
    let mut outer_ns = Vec::with_capacity(samples);
    let mut inner_ns = Vec::with_capacity(samples);
    let mut sp = None;
    let mut k = 0u64;
    while (outer_ns.len() < samples || inner_ns.len() < samples) && k < schedule.steps {
        let x = *plant.state();
        if schedule.is_tick(k) {
            let t0 = Instant::now();
            let f = guidance.step(&x.p, x.t);
            let s = outer.step(&x, &f, dt_outer);
            outer_ns.push(t0.elapsed().as_nanos() as u64);
            sp = Some(black_box(s));
        }
        let sp_now = sp.ok_or("no setpoint")?;
        let t0 = Instant::now();
        let out = inner.step(&x, &sp_now, dt);
        inner_ns.push(t0.elapsed().as_nanos() as u64);
        plant.step(&out.actuation, dt);
        k += 1;
    }
    Ok((outer_ns, inner_ns))
}

/// What `igc bench` prints.
fn report_text(report: &Report, runs: usize) -> String {
    let o = &report.outer_step_with_field;
    let i = &report.inner_step;
    let mut text = format!(
        "scenario {} (commit {})\n",
        report.scenario,
        report.commit.as_deref().unwrap_or("unknown")
    );
    text += &format!(
        "{:<34} {:>9} {:>9} {:>9} {:>9} {:>8}\n",
        "", "median", "p90", "p99", "max", "samples"
    );
    text += &format!(
        "{:<34} {:>7.2}us {:>7.2}us {:>7.2}us {:>7.2}us {:>8}\n",
        "outer step (field+Jacobian+1-2)", o.median_us, o.p90_us, o.p99_us, o.max_us, o.samples
    );
    text += &format!(
        "{:<34} {:>7.3}us {:>7.3}us {:>7.3}us {:>7.3}us {:>8}\n",
        "inner step (3-4)", i.median_us, i.p90_us, i.p99_us, i.max_us, i.samples
    );
    text += &format!(
        "whole run: {:.0} s simulated in {:.3} s (median of {}, min {:.3} s): {:.0}x real time\n",
        report.run_simulated_s,
        report.run_wall_s_median,
        runs,
        report.run_wall_s_min,
        report.real_time_factor
    );
    if let Some(l) = &report.lockstep {
        text += &format!(
            "lockstep set (igc launch --no-plots): {:.3} s (median of {}, min {:.3} s) against \
             in-process {:.3} s (median of the {} runs alternated with them): {:.1}x\n",
            l.wall_s_median, l.runs, l.wall_s_min, l.in_process_wall_s_median, l.runs, l.ratio
        );
    }
    if let Some(kib) = report.peak_rss_kib {
        text += &format!("peak RSS: {:.1} MiB\n", kib as f64 / 1024.0);
    }
    text
}

pub fn run(
    path: &Path,
    samples: usize,
    runs: usize,
    lockstep: bool,
    json: Option<&Path>,
) -> Result<(), Box<dyn Error>> {
    if !(1..=MAX_SAMPLES).contains(&samples) || !(1..=MAX_RUNS).contains(&runs) {
        return Err(format!(
            "--samples must be 1..={MAX_SAMPLES} and --runs 1..={MAX_RUNS}, got {samples} and {runs}"
        )
        .into());
    }
    if let Some(p) = json {
        crate::writable::check_file("--json", p)?;
    }
    let sc = Scenario::from_file(path)?;
    let (outer_ns, inner_ns) = step_timings(&sc, samples)?;
    // Whole runs, no logging.
    let mut walls = Vec::new();
    for _ in 0..runs {
        walls.push(in_process_wall(&sc, path)?);
    }
    walls.sort_by(f64::total_cmp);
    let lockstep = if lockstep {
        Some(lockstep_against_in_process(&sc, path, runs)?)
    } else {
        None
    };
    let report = Report {
        scenario: path.display().to_string(),
        outer_step_with_field: stats(outer_ns),
        inner_step: stats(inner_ns),
        run_simulated_s: sc.duration,
        run_wall_s_min: walls[0],
        run_wall_s_median: walls[walls.len() / 2],
        real_time_factor: sc.duration / walls[walls.len() / 2],
        peak_rss_kib: peak_rss_kib(),
        lockstep,
        commit: commit(),
    };
    crate::writable::write_stdout(&report_text(&report, walls.len()))?;
    if let Some(p) = json {
        std::fs::write(p, serde_json::to_string_pretty(&report)? + "\n")
            .map_err(|e| format!("--json {}: {e}", p.display()))?;
    }
    Ok(())
}
