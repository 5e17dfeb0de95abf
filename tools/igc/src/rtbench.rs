//! `igc rt-bench`: the process set in real time against the machine's own floor.
//!
//! For each condition (idle, then under a CPU load it starts and stops itself with `stress-ng`),
//! it runs `cyclictest` at the inner loop's priority on both cores for the same duration as a
//! real-time run of the set, then the one-hop benchmark between two processes ([`hop`]). Prints
//! a table per condition and writes `OUT/bench.json`.

mod child;
pub mod hop;
mod hop_table;
pub mod peer;

use crate::launch::{self, LaunchArgs};
use igc_runtime::args::Clock;
use serde::Serialize;
use serde_json::{json, Value};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Quantiles {
    pub count: u64,
    /// cyclictest only: wake-ups later than the inner loop's budget.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub over_budget: Option<u64>,
    pub p50_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

fn ensure_tools() -> Result<(), Box<dyn Error>> {
    let have = |t: &str| {
        Command::new("sh")
            .arg("-c")
            .arg(format!("command -v {t}"))
            .stdout(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if have("cyclictest") && have("stress-ng") {
        return Ok(());
    }
    igc::say!("rt-bench: installing rt-tests and stress-ng (apt-get)");
    let ok = Command::new("sh")
        .arg("-c")
        .arg("(apt-get install -y -q rt-tests stress-ng || (apt-get update -q && apt-get install -y -q rt-tests stress-ng)) >/dev/null 2>&1")
        .status()?
        .success();
    if !ok || !have("cyclictest") {
        return Err("cannot install rt-tests/stress-ng: install them (Debian: apt-get install rt-tests stress-ng)".into());
    }
    Ok(())
}

/// cyclictest on both cores at `priority`, `duration_s`; quantiles from its histogram (us).
fn cyclictest(priority: u8, duration_s: u64) -> Result<std::process::Child, Box<dyn Error>> {
    Ok(Command::new("cyclictest")
        .args([
            "-m", "-q", "-i", "1000", "-t", "2", "-a", "0,1", "-h", "200000",
        ])
        .arg("-p")
        .arg(priority.to_string())
        .arg("-D")
        .arg(duration_s.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()?)
}

/// cyclictest's `-h` histogram: `(latency_us, count over all threads)` per bucket.
fn cyclictest_buckets(text: &str) -> Vec<(u64, u64)> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|line| {
            let nums: Vec<u64> = line
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            (nums.len() >= 2).then(|| (nums[0], nums[1..].iter().sum()))
        })
        .collect()
}

/// The numbers of a `# Label: n n` summary line of cyclictest.
fn cyclictest_summary(text: &str, label: &str) -> Vec<u64> {
    text.lines()
        .find_map(|l| l.strip_prefix(label))
        .map_or_else(Vec::new, |r| {
            r.split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect()
        })
}

/// Latency (us) at quantile `q` of the buckets; `None` past the histogram (overflows).
fn bucket_quantile(buckets: &[(u64, u64)], q: f64) -> Option<u64> {
    let total: u64 = buckets.iter().map(|b| b.1).sum();
    let target = ((total as f64) * q).ceil().max(1.0) as u64;
    let mut acc = 0;
    buckets
        .iter()
        .find(|(_, n)| {
            acc += n;
            acc >= target
        })
        .map(|(us, _)| *us)
}

fn parse_cyclictest(text: &str, budget_us: u64) -> Quantiles {
    let buckets = cyclictest_buckets(text);
    let max = cyclictest_summary(text, "# Max Latencies:")
        .into_iter()
        .max()
        .unwrap_or(0) as f64;
    let over = buckets
        .iter()
        .filter(|(us, _)| *us > budget_us)
        .map(|b| b.1)
        .sum::<u64>()
        + cyclictest_summary(text, "# Histogram Overflows:")
            .iter()
            .sum::<u64>();
    let at = |q: f64| bucket_quantile(&buckets, q).map_or(max, |us| us as f64);
    Quantiles {
        count: buckets.iter().map(|b| b.1).sum(),
        over_budget: Some(over),
        p50_us: at(0.5),
        p99_us: at(0.99),
        max_us: max,
    }
}

/// The load generator of a condition, stopped by its pid when the condition ends, also on an
/// error.
struct Load(std::process::Child);

impl Drop for Load {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the stress-ng we started and have not reaped, by pid; its
        // workers follow it.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

/// stress-ng on both cores at 60 %, for as long as a condition of `duration` s can take.
fn start_load(duration: u64) -> Result<Load, Box<dyn Error>> {
    // The timeout is only a backstop (it is stopped by pid): the set, then the hops.
    Ok(Load(
        Command::new("stress-ng")
            .args(["--cpu", "2", "--cpu-load", "60", "--timeout"])
            .arg(format!("{}s", 2 * duration + 600))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()?,
    ))
}

fn condition(
    name: &str,
    scenario: &Path,
    duration: u64,
    out: &Path,
    load: bool,
) -> Result<(Value, Vec<hop_table::HopRow>), Box<dyn Error>> {
    let dir = out.join(name);
    let stress = if load {
        Some(start_load(duration)?)
    } else {
        None
    };
    igc::say!("rt-bench [{name}]: cyclictest and the process set in real time for {duration} s");
    let ct = cyclictest(80, duration)?;
    let started = Instant::now();
    let code = launch::run(LaunchArgs {
        scenario: scenario.to_path_buf(),
        clock: Clock::Realtime,
        duration: Some(duration as f64),
        out: dir.clone(),
        run_id: None,
        pins: Vec::new(),
        no_pin: false,
        input_timeout: 5.0,
        plots: false,
        rt: true,
        plant: launch::PlantKind::Sim,
        link: None,
        telemetry: None,
        foxglove: None,
        split: None,
    })?;
    let ct_out = ct.wait_with_output()?;
    let budget_us = igc::scenario::Scenario::from_file(scenario)?
        .deadlines
        .inner_us as u64;
    let floor = parse_cyclictest(&String::from_utf8_lossy(&ct_out.stdout), budget_us);
    igc::say!(
        "rt-bench [{name}]: set ran {:.1} s (exit {code}); one hop between two processes",
        started.elapsed().as_secs_f64()
    );
    let hops = hop::measure(&hop::HopArgs::default());
    drop(stress);
    let hops = hops?;
    let latency: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("latency.json"))?)?;
    let mut series = vec![(
        "cyclictest (timer floor)".to_string(),
        cyclictest_points(&String::from_utf8_lossy(&ct_out.stdout)),
    )];
    for (p, m) in [
        ("inner", "wake"),
        ("plant", "wake"),
        ("plant", "sensor_to_actuator"),
        ("outer", "wake"),
        ("guidance", "wake"),
    ] {
        if let Ok(points) = hlog_points(&dir.join(format!("latency/{p}.{m}.hlog"))) {
            series.push((format!("{p} {m}"), points));
        }
    }
    let png = out.join(format!("percentiles-{name}.png"));
    igc_tools::plots::percentile_plot(
        &png,
        &format!("latency percentiles, {name}, {duration} s"),
        &series,
    )?;
    let report = json!({
        "cyclictest": floor,
        "latency": latency,
        "ipc_one_hop": serde_json::to_value(&hops)?,
        "launch_exit": code,
    });
    Ok((report, hops))
}

/// Quantiles from 0 to 1 - 1e-5, evenly spaced in log(1 / (1 - q)).
fn grid() -> Vec<f64> {
    (0..=100)
        .map(|i| 1.0 - 10f64.powf(-(i as f64) * 0.05))
        .collect()
}

/// A histogram from `OUT/latency/<process>.<metric>.hlog`, as (q, us) points.
fn hlog_points(path: &Path) -> Result<Vec<(f64, f64)>, Box<dyn Error>> {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    let text = std::fs::read(path)?;
    let mut deserializer = hdrhistogram::serialization::Deserializer::new();
    for entry in IntervalLogIterator::new(&text) {
        if let Ok(LogEntry::Interval(h)) = entry {
            use base64::Engine;
            let bytes = base64::engine::general_purpose::STANDARD.decode(h.encoded_histogram())?;
            let hist: hdrhistogram::Histogram<u64> =
                deserializer.deserialize(&mut std::io::Cursor::new(bytes))?;
            return Ok(grid()
                .into_iter()
                .map(|q| (q, hist.value_at_quantile(q) as f64 / 1000.0))
                .collect());
        }
    }
    Err(format!("{}: no interval", path.display()).into())
}

/// cyclictest's histogram (us buckets) as (q, us) points.
fn cyclictest_points(text: &str) -> Vec<(f64, f64)> {
    let buckets = cyclictest_buckets(text);
    grid()
        .into_iter()
        .filter_map(|q| bucket_quantile(&buckets, q).map(|us| (q, us.max(1) as f64)))
        .collect()
}

fn row(label: &str, q: &Value) -> String {
    let f = |k: &str| q[k].as_f64().map_or("-".into(), |v| format!("{v:.1}"));
    format!(
        "  {label:<44} {:>10} {:>10} {:>10}\n",
        f("p50_us"),
        f("p99_us"),
        f("max_us")
    )
}

pub fn run(
    scenario: &Path,
    duration: u64,
    out: &Path,
    idle_only: bool,
) -> Result<(), Box<dyn Error>> {
    crate::writable::check_dir_for("--out", out, "bench.json")?;
    ensure_tools()?;
    let mut report = serde_json::Map::new();
    let conditions: &[(&str, bool)] = if idle_only {
        &[("idle", false)]
    } else {
        &[("idle", false), ("load", true)]
    };
    let mut text = String::new();
    for &(name, load) in conditions {
        let (r, hops) = condition(name, scenario, duration, out, load)?;
        let ct = &r["cyclictest"];
        let lat = &r["latency"];
        text += &format!(
            "\n{name} ({duration} s, this machine: a 2-core VM):\n  {:<44} {:>10} {:>10} {:>10}\n",
            "", "p50 us", "p99 us", "max us"
        );
        text += &row("timer wake-up, cyclictest (prio 80, both cores)", ct);
        for p in ["inner", "plant", "outer", "guidance"] {
            text += &row(&format!("{p}: wake"), &lat[p]["wake"]);
        }
        text += &row(
            "plant: sensor-to-actuator",
            &lat["plant"]["sensor_to_actuator"],
        );
        for p in ["inner", "outer", "guidance", "plant"] {
            text += &row(&format!("{p}: compute"), &lat[p]["compute"]);
        }
        text += &row(
            "inner: state -> command (response)",
            &lat["inner"]["response"],
        );
        text += &row(
            "outer: state -> setpoint (response)",
            &lat["outer"]["response"],
        );
        let misses = |p: &str, m: &str| lat[p][m]["misses"].as_u64().unwrap_or(0);
        text += &format!(
            "  deadline misses: inner {} (budget {} us), outer {}, plant sensor-to-actuator {}; cyclictest wake-ups over the inner budget: {}\n",
            misses("inner", "response"),
            lat["inner"]["response"]["budget_us"],
            misses("outer", "response"),
            misses("plant", "sensor_to_actuator"),
            ct["over_budget"]
        );
        let defaults = hop::HopArgs::default();
        text += &hop_table::text(&hops, defaults.samples, defaults.warmup);
        report.insert(name.to_string(), r);
    }
    print!("{text}");
    let path: PathBuf = out.join("bench.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&Value::Object(report))? + "\n",
    )?;
    igc::say!(
        "rt-bench: {} and per-condition histograms under {}",
        path.display(),
        out.display()
    );
    Ok(())
}
