//! What the launcher prints and writes: the status line during the run, then the plant time
//! reached and the wall time, each process's exit and peak RSS, the shared memory of the run,
//! the summary and figures from the recorder's log, the recorder's accounting, the failsafe
//! episodes and the latency table.

use super::child::Proc;
use igc::log::{read_csv, LogRow};
use igc::metrics::{default_windows, summarize};
use igc::scenario::Scenario;
use igc::schedule::Schedule;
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
fn status_time(out: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(out.join("status.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["t"].as_f64()
}

/// The recorder's log, read once after the run.
pub enum Log {
    Missing,
    /// Why it cannot be read (names the file, the line and the column).
    Unreadable(String),
    Rows(Vec<LogRow>),
}

pub fn read_log(out: &Path) -> Log {
    let path = out.join("log.csv");
    if !path.exists() {
        return Log::Missing;
    }
    match read_csv(&path) {
        Ok(rows) => Log::Rows(rows),
        Err(e) => Log::Unreadable(e),
    }
}

/// The plant time the run reached, s: the newest state the recorder took (its last status) or
/// the log's last row, whichever is later (a recorder that failed may have written rows after
/// its last status).
pub fn simulated(log: &Log, out: &Path) -> Option<f64> {
    let last_row = match log {
        Log::Rows(rows) => rows.last().map(|r| r.t),
        _ => None,
    };
    match (status_time(out), last_row) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// The plant time a part's gateway saw the run reach (`zenoh.json`), s: on the vehicle part
/// of a split set, which keeps no log (the recorder is on the ground).
pub fn gateway_time(out: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(out.join("zenoh.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["newest_state"]["t"].as_f64()
}

/// Why a run that was not interrupted ended short of its duration, if it did: `simulated`
/// (s, `None`: nothing recorded) against the plant time of its final state.
pub fn early_end(simulated: Option<f64>, sc: &Scenario) -> Option<String> {
    let s = Schedule::from_scenario(sc);
    let end = s.steps as f64 * s.dt;
    match simulated {
        // Half a plant step of slack for the rounding of times.
        Some(t) if t + 0.5 * s.dt >= end => None,
        Some(t) => Some(format!(
            "the run ended early: {t:.3} s of {end:.3} s simulated"
        )),
        None => Some(format!(
            "the run ended early: nothing of its {end:.3} s was recorded"
        )),
    }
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
        Some(code) if code != 0 => format!(
            "  FAILSAFE {}",
            igc::failsafe::describe(code as igc::failsafe::Code)
        ),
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

/// The plant time reached and the wall time, and one line per process incarnation: exit and
/// peak RSS.
pub fn processes<'a>(simulated: Option<f64>, wall: f64, procs: impl Iterator<Item = &'a Proc>) {
    match simulated {
        Some(t) => igc::say!(
            "launch: {t:.1} s simulated in {wall:.2} s wall ({:.1}x real time)",
            t / wall
        ),
        None => igc::say!("launch: nothing simulated was recorded, {wall:.2} s wall"),
    }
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

/// The shared-memory line: `topics`, the sample topics of the run (5 with the truth).
pub fn shared_memory((segments, bytes): (usize, u64), topics: usize) {
    igc::say!(
        "  shared memory of the run: {:.1} MiB in {segments} segments (queues of {} samples on {topics} topics, plus the wake services)",
        bytes as f64 / (1024.0 * 1024.0),
        ipc::QUEUE_DEPTH
    );
}

/// Summary and figures from the recorder's log, whatever happened; the rows line. `Err(why)`:
/// no summary (the log unreadable, a file that could not be written: named).
pub fn results(
    out: &Path,
    scenario: &Path,
    sc: &Scenario,
    log: &Log,
    wall: f64,
    plots: bool,
) -> Result<(), String> {
    let rows = match log {
        Log::Missing => return Ok(()),
        Log::Unreadable(why) => return Err(format!("no summary: {why}")),
        Log::Rows(rows) if rows.is_empty() => {
            igc::say!("launch: the log has no rows");
            return Ok(());
        }
        Log::Rows(rows) => rows,
    };
    let name = scenario
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let mut summary = summarize(&name, sc, rows, &default_windows(sc));
    summary.wall_time_s = Some(wall);
    let path = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())? + "\n";
    if let Err(e) = std::fs::write(&path, text) {
        // A summary cut short (the disk full) is no summary.
        let _ = std::fs::remove_file(&path);
        return Err(format!("cannot write {}: {e}", path.display()));
    }
    if plots {
        let scene = igc_tools::plots::scene(sc, &name).map_err(|e| format!("figures: {e}"))?;
        igc_tools::plots::write_figures(out, rows, &scene)
            .map_err(|e| format!("figures in {}: {e}", out.display()))?;
    }
    igc::say!(
        "launch: {} rows; final |D| = {:.4} m; results in {}",
        rows.len(),
        summary.final_dist,
        out.display()
    );
    Ok(())
}

/// One line per topic from `OUT/recorder.json`: samples, missing, duplicate or reordered, and
/// what the recorder's queue lost; then the log rows not made, when any.
pub fn recorder(out: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(out.join("recorder.json")) else {
        return Vec::new();
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return vec!["  recorder.json unreadable".into()];
    };
    let mut lines = Vec::new();
    for (t, c) in v["topics"].as_object().into_iter().flatten() {
        let lost = match c["lost"].as_u64() {
            Some(n) if n > 0 => format!(", {n} lost from the recorder's queue"),
            _ => String::new(),
        };
        lines.push(format!(
            "  {:<16} {:>8} samples, {} missing, {} duplicate/reordered{lost}",
            t, c["count"], c["missing"], c["duplicates_or_reordered"]
        ));
    }
    if let Some(n) = v["rows_lost"].as_u64().filter(|&n| n > 0) {
        lines.push(format!(
            "  {n} log rows not made: their state never reached the recorder"
        ));
    }
    lines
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

/// The failure a lost flight is (`OUT/failsafe/*.json`: the first episode with a lost-flight
/// bit), as `igc sim` says it.
pub fn lost_flight(out: &Path, reaction: igc::scenario::LostFlightReaction) -> Option<String> {
    let mut episodes = Vec::new();
    for p in process::ALL {
        let Ok(text) = std::fs::read_to_string(out.join("failsafe").join(format!("{p}.json")))
        else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            continue;
        };
        for e in v["episodes"].as_array().into_iter().flatten() {
            let code = e["code"].as_u64().unwrap_or(0) as igc::failsafe::Code;
            episodes.push(igc::failsafe::Episode {
                code,
                cause: igc::failsafe::describe(code),
                t_start: e["t_start"].as_f64().unwrap_or(f64::NAN),
                t_end: e["t_end"].as_f64(),
            });
        }
    }
    igc::failsafe::first_lost_flight(&episodes)
        .map(|(code, t)| igc::failsafe::lost_flight_message(code, t, reaction))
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
    let path = out.join("latency.json");
    std::fs::write(&path, serde_json::to_string_pretty(&all)? + "\n")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recorder_lines_show_losses_only_when_there_are_some() {
        let d = std::env::temp_dir().join(format!("igc-report-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let topic = |lost: u64| serde_json::json!({"count": 10, "missing": lost, "duplicates_or_reordered": 0, "lost": lost});
        let write = |lost: u64, rows_lost: u64| {
            let v = serde_json::json!({
                "rows_lost": rows_lost,
                "topics": {"igc/state": topic(lost)}
            });
            std::fs::write(d.join("recorder.json"), v.to_string()).unwrap();
        };
        write(0, 0);
        let lines = recorder(&d);
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert!(!lines[0].contains("lost"), "{lines:?}");
        write(7, 3);
        let lines = recorder(&d);
        assert!(
            lines[0].ends_with(", 7 lost from the recorder's queue"),
            "{lines:?}"
        );
        assert!(lines[1].contains("3 log rows not made"), "{lines:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_run_short_of_its_last_row_ended_early() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper-simulink.toml");
        let mut sc = Scenario::from_file(&path).unwrap();
        sc.duration = 2.0;
        assert_eq!(early_end(Some(2.0), &sc), None);
        assert_eq!(early_end(Some(1.9999999), &sc), None);
        let e = early_end(Some(1.999), &sc).unwrap();
        assert!(e.contains("1.999 s of 2.000 s"), "{e}");
        assert!(early_end(None, &sc).unwrap().contains("nothing"));
    }
}
