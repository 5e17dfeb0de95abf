//! What the launcher prints and writes: the status line during the run, then the wall time,
//! each process's exit and peak RSS, the shared memory of the run, the summary and figures from
//! the recorder's log, the recorder's accounting, the failsafe episodes and the latency table.

use super::child::Proc;
use igc::log::read_csv;
use igc::metrics::{default_windows, summarize};
use igc::scenario::Scenario;
use igc_runtime::ipc::{self, process, Res};
use std::io::IsTerminal;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime};

/// The one status line: redrawn in place every 200 ms on a terminal, a new line every 5 s
/// otherwise.
pub struct StatusLine {
    tty: bool,
    last: Instant,
    /// A line is drawn without its newline (terminal).
    open: bool,
}

impl StatusLine {
    pub fn new() -> StatusLine {
        StatusLine {
            tty: std::io::stderr().is_terminal(),
            last: Instant::now(),
            open: false,
        }
    }

    /// Draws the line if it is due; `wall`: s since START.
    pub fn tick(&mut self, out: &Path, sc: &Scenario, wall: f64) {
        let every = Duration::from_millis(if self.tty { 200 } else { 5000 });
        if self.last.elapsed() < every {
            return;
        }
        self.last = Instant::now();
        let line = status_text(out, sc, wall);
        if self.tty {
            igc::say_part!("\r{line}\x1b[K");
            self.open = true;
        } else {
            igc::say!("{line}");
        }
    }

    /// Ends a line drawn in place, so that what follows starts on its own line.
    pub fn end(&mut self) {
        if self.open {
            igc::say!();
            self.open = false;
        }
    }
}

/// The plant time of the newest row the recorder has written (`status.json`), s.
pub fn plant_time(out: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(out.join("status.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["t"].as_f64()
}

fn status_text(out: &Path, sc: &Scenario, wall: f64) -> String {
    let Ok(text) = std::fs::read_to_string(out.join("status.json")) else {
        return format!("wall {wall:6.1} s  waiting for the first samples");
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return format!("wall {wall:6.1} s");
    };
    let t = v["t"].as_f64().unwrap_or(0.0);
    let mode = match v["mode"].as_u64() {
        Some(0) => "follow",
        Some(1) => "blend",
        Some(2) => "avoid",
        _ => "?",
    };
    let failsafe = match v["failsafe"].as_u64() {
        Some(code) if code != 0 => format!("  FAILSAFE {}", igc::failsafe::describe(code as u8)),
        _ => String::new(),
    };
    format!(
        "t {t:6.1}/{:.0} s ({:.1}x)  |D| {:.4} m  |v| {:.3} m/s  {mode:<6} obs {}  rows {}{failsafe}",
        sc.duration,
        t / wall.max(1e-9),
        v["dist"].as_f64().unwrap_or(f64::NAN),
        v["speed"].as_f64().unwrap_or(f64::NAN),
        v["obs_dist"]
            .as_f64()
            .map_or("-".into(), |d| format!("{d:.2} m")),
        v["rows"]
    )
}

/// Removes what an earlier run into `out` left that this run writes anew.
pub fn clear_outputs(out: &Path) -> Res<()> {
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let _ = std::fs::remove_file(out.join("status.json"));
    let _ = std::fs::remove_dir_all(out.join("latency"));
    let _ = std::fs::remove_file(out.join("latency.json"));
    let _ = std::fs::remove_dir_all(out.join("failsafe"));
    Ok(())
}

/// The wall time, and one line per process incarnation: exit and peak RSS.
pub fn processes<'a>(duration: f64, wall: f64, procs: impl Iterator<Item = &'a Proc>) {
    igc::say!(
        "launch: {duration:.1} s simulated in {wall:.2} s wall ({:.1}x real time)",
        duration / wall
    );
    for p in procs {
        igc::say!(
            "  {:<9} pid {:<7} {:<16} peak RSS {}",
            p.name,
            p.pid(),
            p.describe_status(),
            p.peak_rss_kib
                .map_or("-".into(), |k| format!("{:.1} MiB", k as f64 / 1024.0))
        );
    }
}

/// Segments and bytes in `/dev/shm` created since `since` (this run's iceoryx2 segments: the
/// launcher starts before its processes).
pub fn shared_memory_since(since: SystemTime) -> (usize, u64) {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with("iox2_"))
                .filter_map(|e| e.metadata().ok())
                .filter(|m| {
                    m.created()
                        .or_else(|_| m.modified())
                        .is_ok_and(|t| t >= since)
                })
                .fold((0, 0), |(n, b), m| (n + 1, b + m.len()))
        })
        .unwrap_or((0, 0))
}

pub fn shared_memory((segments, bytes): (usize, u64)) {
    igc::say!(
        "  shared memory of the run: {:.1} MiB in {segments} segments (queues of {} samples on 4 topics, plus the wake services)",
        bytes as f64 / (1024.0 * 1024.0),
        ipc::QUEUE_DEPTH
    );
}

/// Summary and figures from the recorder's log, whatever happened; the rows line.
/// `Ok(Some(why))`: the log is there but unreadable.
pub fn results(
    out: &Path,
    scenario: &Path,
    sc: &Scenario,
    wall: f64,
    plots: bool,
) -> Res<Option<String>> {
    let log_path = out.join("log.csv");
    if !log_path.exists() {
        return Ok(None);
    }
    let rows = match read_csv(&log_path) {
        Ok(rows) => rows,
        Err(e) => return Ok(Some(format!("log.csv unreadable: {e}"))),
    };
    if rows.is_empty() {
        igc::say!("launch: the log is empty");
        return Ok(None);
    }
    let name = scenario
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let mut summary = summarize(&name, sc, &rows, &default_windows(sc));
    summary.wall_time_s = Some(wall);
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )?;
    if plots {
        let scene = crate::scene(sc, &name)?;
        crate::plots::write_figures(out, &rows, &scene)?;
    }
    igc::say!(
        "launch: {} rows; final |D| = {:.4} m; results in {}",
        rows.len(),
        summary.final_dist,
        out.display()
    );
    Ok(None)
}

/// One line per topic from `OUT/recorder.json`: samples, missing, duplicate or reordered.
pub fn recorder(out: &Path) {
    let Ok(text) = std::fs::read_to_string(out.join("recorder.json")) else {
        return;
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return;
    };
    for (t, c) in v["topics"].as_object().into_iter().flatten() {
        igc::say!(
            "  {:<16} {:>8} samples, {} missing, {} duplicate/reordered",
            t,
            c["count"],
            c["missing"],
            c["duplicates_or_reordered"]
        );
    }
}

/// One line per failsafe episode and per kind of rejected input, from `OUT/failsafe/*.json`.
pub fn failsafe(out: &Path) -> Vec<String> {
    let mut lines = Vec::new();
    for p in process::ALL {
        let Ok(text) = std::fs::read_to_string(out.join("failsafe").join(format!("{p}.json")))
        else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            lines.push(format!("  {p:<9} failsafe/{p}.json unreadable"));
            continue;
        };
        for e in v["episodes"].as_array().into_iter().flatten() {
            let end = e["t_end"]
                .as_f64()
                .map_or("the end".to_string(), |t| format!("{t:.3} s"));
            lines.push(format!(
                "  {p:<9} failsafe {} from t = {:.3} s to {end}",
                e["cause"].as_str().unwrap_or("?"),
                e["t_start"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        for (topic, n) in v["rejected"].as_object().into_iter().flatten() {
            lines.push(format!("  {p:<9} rejected {n} invalid {topic} sample(s)"));
        }
    }
    lines
}

/// Merges `OUT/latency/<process>.json` into `OUT/latency.json` and formats one table.
pub fn latency_table(out: &Path) -> Res<String> {
    let mut all = serde_json::Map::new();
    let mut text = format!(
        "  {:<9} {:<18} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7}\n",
        "process", "metric", "count", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us", "misses"
    );
    for p in process::ALL {
        let path = out.join("latency").join(format!("{p}.json"));
        let Ok(body) = std::fs::read_to_string(&path) else {
            continue;
        };
        let v: serde_json::Value =
            serde_json::from_str(&body).map_err(|e| format!("{}: {e}", path.display()))?;
        for (m, s) in v.as_object().into_iter().flatten() {
            let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
            text += &format!(
                "  {:<9} {:<18} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>7}\n",
                p,
                m,
                s["count"],
                f("p50_us"),
                f("p90_us"),
                f("p99_us"),
                f("p999_us"),
                f("max_us"),
                s["misses"]
            );
        }
        all.insert(p.to_string(), v);
    }
    if all.is_empty() {
        return Err("no process wrote its histograms".into());
    }
    std::fs::write(
        out.join("latency.json"),
        serde_json::to_string_pretty(&all)? + "\n",
    )?;
    Ok(text)
}
