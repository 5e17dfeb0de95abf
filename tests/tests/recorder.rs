//! The recorder under faults: SIGKILL of the recorder itself (files valid up to the last flush,
//! a restarted recorder appends and closes the dead one's MCAP file), and a killed outer loop
//! (the recorder keeps making rows). Needs the release binaries: `cargo build --release --bins`.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails.

use igc_integration_tests::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A child stopped by pid on drop (SIGTERM, then SIGKILL); for the launcher, its children too.
struct Proc {
    child: Child,
    stderr: PathBuf,
}

impl Proc {
    fn launch(args: &[&str], out: &Path) -> Proc {
        let stderr = out.join("launch.stderr");
        let child = Command::new(bin("igc"))
            .arg("launch")
            .args(args)
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Proc { child, stderr }
    }

    fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Pids of the set, from the launcher's first line (`processes plant=PID ...`), then those
    /// of restarted processes (`launch: restarted NAME as pid PID`).
    fn children(&self) -> Vec<(String, i32)> {
        let text = self.stderr_text();
        let Some(line) = text.lines().find(|l| l.contains("processes ")) else {
            return Vec::new();
        };
        let mut all: Vec<(String, i32)> = line
            .split("processes ")
            .nth(1)
            .unwrap_or("")
            .split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
            .collect();
        for l in text.lines() {
            if let Some(rest) = l.strip_prefix("launch: restarted ") {
                let w: Vec<&str> = rest.split_whitespace().collect();
                if let (Some(name), Some(Ok(pid))) = (w.first(), w.get(3).map(|p| p.parse())) {
                    all.push((name.to_string(), pid));
                }
            }
        }
        all
    }

    fn pid_of(&self, name: &str) -> i32 {
        self.children()
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p)
            .unwrap_or_else(|| panic!("no {name} pid in:\n{}", self.stderr_text()))
    }

    fn wait_for_text(&self, what: &str, timeout: Duration) {
        let t = Instant::now();
        while !self.stderr_text().contains(what) {
            assert!(
                t.elapsed() < timeout,
                "no `{what}` within {timeout:?}:\n{}",
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn wait(&mut self, timeout: Duration) -> i32 {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code().unwrap_or(-1);
            }
            assert!(
                t.elapsed() < timeout,
                "did not end within {timeout:?}:\n{}",
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let children = self.children();
        if self.child.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while self.child.try_wait().ok().flatten().is_none()
                && t.elapsed() < Duration::from_secs(8)
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        for (_, pid) in children {
            if alive(pid) {
                // SAFETY: the pid of a process this test started (through the launcher).
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
    }
}

/// Checks `log.csv` is one header and whole lines of numbers; returns the rows' `t`.
fn whole_csv(path: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.ends_with('\n'), "log.csv ends mid-line");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    assert_eq!(header[0], "t");
    assert!(header.contains(&"failsafe"));
    let mut t = Vec::new();
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        assert_eq!(
            fields.len(),
            header.len(),
            "line {} has {} fields: {line}",
            i + 2,
            fields.len()
        );
        for f in &fields {
            assert!(f.parse::<f64>().is_ok(), "line {}: {f:?} in {line}", i + 2);
        }
        t.push(fields[0].parse().unwrap());
    }
    t
}

const TOPICS: [&str; 4] = ["igc/state", "igc/field", "igc/setpoint", "igc/actuator"];

/// Samples per topic over every MCAP file of the recording.
fn mcap_counts(out: &Path, rec: &Value, allow_truncated: bool) -> [u64; 4] {
    let mut n = [0; 4];
    for f in rec["mcap_files"].as_array().unwrap() {
        let p = out.join(f.as_str().unwrap());
        let m = read_mcap(&p, allow_truncated).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        for (i, t) in TOPICS.iter().enumerate() {
            n[i] += m[*t]["count"].as_u64().unwrap_or(0);
        }
    }
    n
}

#[test]
fn a_recorder_killed_with_sigkill_leaves_valid_files_and_a_restarted_one_appends() {
    let _serial = serial();
    let out = out_dir("rec-kill");
    let run_id = format!("trk{}", std::process::id());
    let sc = scenario("paper-simulink");
    let mut launch = Proc::launch(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--no-plots",
            "--run-id",
            &run_id,
        ],
        &out,
    );
    launch.wait_for_text("starting the clock", Duration::from_secs(30));
    // Mid-run (100 s in about 2 s wall), after several flushes.
    std::thread::sleep(Duration::from_millis(700));
    let recorder = launch.pid_of("recorder");
    // SAFETY: the pid of the recorder this test started (through the launcher).
    unsafe { libc::kill(recorder, libc::SIGKILL) };
    let _ = launch.wait(Duration::from_secs(120));
    let text = launch.stderr_text();
    drop(launch);

    // Valid up to the last flush: whole lines, a report, MCAP files the `mcap` package reads.
    let t = whole_csv(&out.join("log.csv"));
    let rec = json(&out.join("recorder.json"));
    let starts = rec["recorder_starts"].as_u64().unwrap();
    let rows = rec["rows"].as_u64().unwrap();
    assert!(rows > 0, "{rec}\n{text}");
    // The log is written before the report at each flush: it has at least the report's rows.
    assert!(t.len() as u64 >= rows, "{} rows, report {rows}", t.len());
    let got = mcap_counts(&out, &rec, true);
    for (i, topic) in TOPICS.iter().enumerate() {
        let counted = rec["topics"][topic]["count"].as_u64().unwrap();
        assert!(
            got[i] >= counted,
            "{topic}: {} in MCAP, {counted} in the report",
            got[i]
        );
        assert_eq!(rec["topics"][topic]["missing"].as_u64(), Some(0), "{topic}");
    }
    // Unless the launcher restarted it, the run.mcap of the dead recorder has no footer.
    if starts == 1 {
        assert!(!rec["complete"].as_bool().unwrap());
        assert!(t.len() < 10_000, "killed mid-run, yet {} rows", t.len());
        assert!(read_mcap(&out.join("run.mcap"), false).is_err());
    }

    // A recorder started again into the same run (as the launcher restarts one, `--join`):
    // appends, closes the dead one's MCAP file.
    let stderr = out.join("recorder2.stderr");
    let mut again = Proc {
        child: Command::new(bin("igc-recorder"))
            .arg("--scenario")
            .arg(&sc)
            .args(["--run", &run_id, "--clock", "lockstep", "--join", "--out"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap(),
        stderr,
    };
    let t0 = Instant::now();
    while json(&out.join("recorder.json"))["recorder_starts"].as_u64() != Some(starts + 1) {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{}",
            again.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: the pid of the recorder this test started.
    unsafe { libc::kill(again.child.id() as i32, libc::SIGTERM) };
    let code = again.wait(Duration::from_secs(10));
    assert_eq!(code, 0, "{}", again.stderr_text());
    let rec2 = json(&out.join("recorder.json"));
    assert_eq!(rec2["complete"].as_bool(), Some(true), "{rec2}");
    let files = rec2["mcap_files"].as_array().unwrap();
    assert_eq!(files.len() as u64, starts + 1, "{rec2}");
    assert_eq!(
        files.last().unwrap().as_str(),
        Some(&*format!("run.{starts}.mcap"))
    );
    // Every MCAP file now reads without help; the log kept every row, one header.
    let after = mcap_counts(&out, &rec2, false);
    assert!(after[0] >= rec["topics"]["igc/state"]["count"].as_u64().unwrap());
    let t2 = whole_csv(&out.join("log.csv"));
    assert!(t2.len() >= t.len() && t2[..t.len()] == t[..], "rows lost");
    // The accounting carried on from the dead recorder's last flush.
    assert_eq!(
        rec2["topics"]["igc/state"]["count"],
        rec["topics"]["igc/state"]["count"]
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn with_the_outer_loop_killed_the_recorder_keeps_making_rows() {
    let _serial = serial();
    let out = out_dir("rec-outer");
    let mut launch = Proc::launch(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "60",
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_text("starting the clock", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(300));
    let outer = launch.pid_of("outer");
    // SAFETY: the pid of the outer loop this test started (through the launcher).
    unsafe { libc::kill(outer, libc::SIGKILL) };
    let _ = launch.wait(Duration::from_secs(120));
    let text = launch.stderr_text();
    assert!(text.contains("outer"), "{text}");
    let recorder = launch.pid_of("recorder");
    drop(launch);
    assert!(!alive(recorder));

    let rec = json(&out.join("recorder.json"));
    assert_eq!(
        rec["complete"].as_bool(),
        Some(true),
        "stopped cleanly: {rec}"
    );
    let t = whole_csv(&out.join("log.csv"));
    assert_eq!(t.len() as u64, rec["rows"].as_u64().unwrap());
    // Rows up to the last state the recorder got (a row needs the next state), even though the
    // setpoints stopped earlier (unless the launcher restarted the outer loop).
    let state = &rec["topics"]["igc/state"];
    let last_state_t = state["last"].as_u64().unwrap() as f64 * 1e-3;
    let last_row = *t.last().unwrap();
    assert!(
        last_row >= last_state_t - 0.0105,
        "last row at {last_row} s, last state at {last_state_t} s: {rec}"
    );
    let setpoint = &rec["topics"]["igc/setpoint"];
    let setpoint_incarnations = setpoint["incarnations"].as_array().unwrap().len();
    let last_setpoint_t = setpoint["last"].as_u64().unwrap() as f64 * 1e-2;
    if setpoint_incarnations == 1 && last_state_t > last_setpoint_t + 0.05 {
        // The outer loop did not come back: rows after its last setpoint were still made.
        assert!(
            t.iter().filter(|&&x| x > last_setpoint_t + 0.02).count() >= 1,
            "no row after the last setpoint at {last_setpoint_t} s: {rec}"
        );
        assert!(rec["degraded_rows"].as_u64().unwrap() >= 1, "{rec}");
    }
    // The states that no setpoint covers are named.
    let uncovered = setpoint["uncovered_source"].as_array().unwrap();
    if last_state_t > last_setpoint_t + 0.05 {
        assert!(!uncovered.is_empty(), "{setpoint}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Every `/params` message over the recording's MCAP files: their numbers (`sequence`).
fn mcap_param_count(out: &Path, rec: &Value) -> u64 {
    rec["mcap_files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let p = out.join(f.as_str().unwrap());
            let m = read_mcap(&p, false).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            m["/params"]["count"].as_u64().unwrap_or(0)
        })
        .sum()
}

#[test]
fn a_restarted_recorder_gets_the_parameter_changes_made_while_it_was_down() {
    let _serial = serial();
    let out = out_dir("rec-params");
    // A change every 0.1 s from 1 s to 4.9 s; the recorder killed at 2 s and back about
    // 0.7 s later (a restart delay, then its start): several changes are made meanwhile.
    let mut text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    text.push_str(
        "\n[failsafe]\non_process_exit = \"restart\"\nrestart_delay_ms = 700\nhang_ms = 3000\n",
    );
    for i in 0..40 {
        text.push_str(&format!(
            "\n[[param]]\nat = {}\nname = \"k_v\"\nvalue = {}\n",
            1.0 + 0.1 * i as f64,
            9.0 + 0.01 * i as f64
        ));
    }
    let sc = out.join("changes.toml");
    std::fs::write(&sc, &text).unwrap();
    let mut launch = Proc::launch(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--no-rt",
            "--duration",
            "5.5",
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_text("starting the clock", Duration::from_secs(30));
    let t0 = Instant::now();
    while plant_time(&out) < 2.0 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{}",
            launch.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    let killed_at = plant_time(&out);
    let recorder = launch.pid_of("recorder");
    // SAFETY: the pid of the recorder this test started (through the launcher).
    unsafe { libc::kill(recorder, libc::SIGKILL) };
    let code = launch.wait(Duration::from_secs(60));
    let err = launch.stderr_text();
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("launch: restarted recorder"), "{err}");

    // Every change, once, in order: the same bytes as `igc sim` writes.
    let sim = out.join("sim");
    let status = Command::new(bin("igc"))
        .args([
            "sim",
            sc.to_str().unwrap(),
            "--duration",
            "5.5",
            "--no-plots",
            "--quiet",
            "--out",
        ])
        .arg(&sim)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let got = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let want = std::fs::read_to_string(sim.join("params.csv")).unwrap();
    assert_eq!(got, want, "params.csv differs from igc sim's");
    assert_eq!(got.lines().count(), 41);
    // Some of them were made while the recorder was down.
    let down: Vec<f64> = got
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .filter(|&t: &f64| t > killed_at + 0.1 && t < killed_at + 0.6)
        .collect();
    assert!(
        !down.is_empty(),
        "no change between {killed_at} s and 0.6 s later"
    );
    let rec = json(&out.join("recorder.json"));
    assert_eq!(rec["recorder_starts"], 2, "{rec}");
    let p = &rec["params"];
    assert_eq!(
        (p["changes"].as_u64(), p["lost"].as_u64()),
        (Some(40), Some(0)),
        "{p}"
    );
    assert_eq!(p["revisions_lost"], 0, "{p}");
    // The history handed the restarted recorder what the dead one had written too: dropped.
    assert!(p["duplicates_dropped"].as_u64().unwrap() > 0, "{p}");
    assert_eq!(rec["complete"], true, "{rec}");
    // /params over both MCAP files: each change once.
    assert_eq!(mcap_param_count(&out, &rec), 40, "{rec}");
    let _ = std::fs::remove_dir_all(&out);
}
