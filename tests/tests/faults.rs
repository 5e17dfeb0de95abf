//! Faults that only a process set has: each process killed with SIGKILL mid-flight (lockstep
//! and real time) under the restart policy, the plant killed, and the whole set killed. Needs the
//! release binaries: `cargo build --release --bins`.
//!
//! Checked for a kill: the launcher names the dead process and restarts it; the consumer's
//! failsafe engaged within its budget (plant time, from `OUT/failsafe/<process>.json` and the
//! recorder's sequence accounting); nothing else died or panicked; the flight converges back to
//! the curve; the recorder's sequence numbers show exactly which samples are missing.
//!
//! Corrupted, dropped, delayed and frozen inputs are scripted faults (`[[fault]]`): their
//! failsafes are tested in-process (core/tests/scripted_faults.rs), and the set's equality with
//! `igc sim` under them in tests/tests/scripted_faults.rs.

use igc_integration_tests::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Duration;

const DT: f64 = 1e-3;
const DIVIDER: u64 = 10;

/// `base` with the restart policy, written into `out`. In lockstep the restart waits 1 s,
/// longer than any consumer waits for an owed input (250, 500, 750 ms for outer, inner, plant),
/// so the outage outlasts the watchdog budgets in plant time too (lockstep goes at real-time
/// pace while a producer is lost). In real time 300 ms outlast them already (20 and 50 ms), and
/// the shorter outage lets a shorter flight converge again. The hang budget is 3 s: after a
/// restart into a running lockstep set the plant has been seen without a beat for just over
/// 500 ms (a stall after a restart into a running set, not yet explained).
fn restart_scenario(base: &str, clock: &str, out: &Path) -> PathBuf {
    let text = std::fs::read_to_string(scenario(base)).unwrap();
    let delay_ms = if clock == "lockstep" { 1000 } else { 300 };
    let path = out.join(format!("{base}-restart.toml"));
    std::fs::write(
        &path,
        format!(
            "{text}\n[failsafe]\non_process_exit = \"restart\"\nrestart_delay_ms = {delay_ms}\n"
        ),
    )
    .unwrap();
    path
}

/// Duration and kill time of a kill test, s. In real time the flight is on the curve from
/// about 9 s; it is back on it within a few seconds of a restart, but for the inner loop's: the
/// motors idle until the restarted loop runs (0.3 s of restart delay, and up to a second more
/// for the new process to start on this VM), and the vehicle falls metres.
fn flight(clock: &str, victim: &str) -> (f64, f64) {
    match (clock, victim) {
        ("lockstep", _) => (40.0, 20.0),
        (_, "inner") => (22.0, 9.5),
        _ => (14.0, 9.5),
    }
}

fn kill(pid: i32) {
    // SAFETY: the pid of a process this test started (through the launcher).
    unsafe { libc::kill(pid, libc::SIGKILL) };
}

/// Runs `base` with the restart policy, kills `victim` once plant time passes `t_kill`, and
/// returns the output directory and the launcher's report.
fn fly_and_kill(
    base: &str,
    clock: &str,
    duration: f64,
    t_kill: f64,
    victim: &str,
) -> (PathBuf, String) {
    let out = out_dir(&format!("kill-{clock}-{victim}"));
    let sc = restart_scenario(base, clock, &out);
    let duration_arg = duration.to_string();
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            clock,
            "--duration",
            &duration_arg,
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_plant_time(&out, t_kill, Duration::from_secs(60));
    let pid = launch.pid_of(victim);
    kill(pid);
    let code = launch.wait(Duration::from_secs(120));
    let text = launch.stderr_text();
    assert_eq!(code, 0, "the set recovers and ends cleanly:\n{text}");
    assert!(
        text.contains(&format!(
            "launch: {victim} (pid {pid}) died: killed by signal 9"
        )),
        "the report names the dead process:\n{text}"
    );
    assert!(
        text.contains(&format!("launch: restarted {victim} as pid")),
        "{text}"
    );
    assert!(!text.contains("panicked"), "{text}");
    assert!(!text.contains("left behind"), "{text}");
    for (name, pid) in launch.all_children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    (out, text)
}

fn topics(out: &Path) -> Value {
    json(&out.join("recorder.json"))["topics"].clone()
}

/// Ranges of state seq that no sample of `topic` covers.
fn uncovered(out: &Path, topic: &str) -> Vec<[u64; 2]> {
    serde_json::from_value(topics(out)[topic]["uncovered_source"].clone()).unwrap_or_default()
}

/// Every incarnation of `topic` contiguous: nothing lost while the publisher lived.
fn contiguous(out: &Path, topic: &str) -> usize {
    let t = topics(out);
    let incs = t[topic]["incarnations"]
        .as_array()
        .expect("incarnations")
        .clone();
    for inc in &incs {
        assert_eq!(inc["missing"], 0, "{topic}: {inc}");
        assert_eq!(inc["duplicates"], 0, "{topic}: {inc}");
    }
    incs.len()
}

/// Failsafe episodes of `process` with `cause`: `(t_start, t_end)`.
fn episodes(out: &Path, process: &str, cause: &str) -> Vec<(f64, Option<f64>)> {
    let path = out.join("failsafe").join(format!("{process}.json"));
    let v = json(&path);
    v["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["cause"].as_str().unwrap().contains(cause))
        .map(|e| (e["t_start"].as_f64().unwrap(), e["t_end"].as_f64()))
        .collect()
}

fn final_dist(out: &Path) -> f64 {
    json(&out.join("summary.json"))["final_dist"]
        .as_f64()
        .unwrap()
}

/// The consumer's failsafe engaged once, no later than `budget` plus one period of the
/// consumer after the last sample it had, and ended after the restart.
fn engaged_within(
    out: &Path,
    process: &str,
    cause: &str,
    last_fresh_seq: u64,
    budget: f64,
    period: f64,
) {
    let e = episodes(out, process, cause);
    assert!(!e.is_empty(), "{process} engaged {cause}");
    let (t_start, t_end) = e[0];
    let t_last = last_fresh_seq as f64 * DT;
    assert!(
        t_start - t_last > budget - 1e-9 && t_start - t_last <= budget + period + 1e-9,
        "{process} {cause}: engaged {:.1} ms after its last input (budget {:.0} ms)",
        (t_start - t_last) * 1e3,
        budget * 1e3
    );
    assert!(
        t_end.is_some(),
        "{process} {cause} ended after the restart: {e:?}"
    );
}

fn check_kill_outer(clock: &str) {
    let (duration, t_kill) = flight(clock, "outer");
    let (out, _) = fly_and_kill("paper-simulink", clock, duration, t_kill, "outer");
    assert_eq!(contiguous(&out, "igc/state"), 1);
    assert_eq!(contiguous(&out, "igc/setpoint"), 2, "one restart");
    if clock == "lockstep" {
        // Which states have no setpoint is exact in lockstep only: in real time the 100 Hz
        // loops sample the newest state, so states without one are normal there.
        let gap = uncovered(&out, "igc/setpoint");
        assert_eq!(gap.len(), 1, "one hole in the setpoints: {gap:?}");
        // Lockstep: every tick before and after the hole has its setpoint, and every state its
        // command (the inner loop answered through the failsafe).
        assert!(uncovered(&out, "igc/field").is_empty());
        assert!(uncovered(&out, "igc/actuator").is_empty());
        engaged_within(
            &out,
            "inner",
            "setpoint-stale",
            gap[0][0] - DIVIDER,
            0.050,
            DT,
        );
    } else {
        assert!(!episodes(&out, "inner", "setpoint-stale").is_empty());
    }
    assert!(
        final_dist(&out) < 0.05,
        "back on the curve: {}",
        final_dist(&out)
    );
    let _ = std::fs::remove_dir_all(&out);
}

fn check_kill_guidance(clock: &str) {
    let (duration, t_kill) = flight(clock, "guidance");
    let (out, _) = fly_and_kill("paper-simulink", clock, duration, t_kill, "guidance");
    assert_eq!(contiguous(&out, "igc/field"), 2, "one restart");
    if clock == "lockstep" {
        let gap = uncovered(&out, "igc/field");
        assert_eq!(gap.len(), 1, "{gap:?}");
        assert!(
            uncovered(&out, "igc/setpoint").is_empty(),
            "outer went on in hover"
        );
        assert!(uncovered(&out, "igc/actuator").is_empty());
        engaged_within(
            &out,
            "outer",
            "field-stale",
            gap[0][0] - DIVIDER,
            0.050,
            DIVIDER as f64 * DT,
        );
    } else {
        assert!(!episodes(&out, "outer", "field-stale").is_empty());
    }
    assert!(
        final_dist(&out) < 0.05,
        "back on the curve: {}",
        final_dist(&out)
    );
    let _ = std::fs::remove_dir_all(&out);
}

fn check_kill_inner(clock: &str) {
    let (duration, t_kill) = flight(clock, "inner");
    let (out, _) = fly_and_kill("paper-simulink", clock, duration, t_kill, "inner");
    assert_eq!(contiguous(&out, "igc/state"), 1);
    assert_eq!(contiguous(&out, "igc/actuator"), 2, "one restart");
    if clock == "lockstep" {
        let gap = uncovered(&out, "igc/actuator");
        assert_eq!(gap.len(), 1, "{gap:?}");
        engaged_within(&out, "plant", "command-stale", gap[0][0] - 1, 0.020, DT);
    } else {
        assert!(!episodes(&out, "plant", "command-stale").is_empty());
    }
    assert!(
        final_dist(&out) < 0.05,
        "back on the curve: {}",
        final_dist(&out)
    );
    let _ = std::fs::remove_dir_all(&out);
}

fn check_kill_recorder(clock: &str) {
    // Lockstep runs at ~45x: 200 s, so the restart (after its 1 s back-off) comes well
    // before the end and the new recorder records the rest.
    let (duration, t_kill) = match flight(clock, "recorder") {
        (_, t_kill) if clock == "lockstep" => (200.0, t_kill),
        other => other,
    };
    let (out, _) = fly_and_kill("paper-simulink", clock, duration, t_kill, "recorder");
    // Nobody depends on the recorder: no failsafe in lockstep. In real time this VM's stalls
    // (tens of ms, seen with cyclictest) can outlast a 50 ms budget now and then: such
    // episodes are real but brief, and none lasts.
    for p in ["plant", "outer", "inner"] {
        let v = json(&out.join("failsafe").join(format!("{p}.json")));
        let episodes = v["episodes"].as_array().unwrap();
        if clock == "lockstep" {
            assert_eq!(episodes.len(), 0, "{p}: {v}");
        }
        for e in episodes {
            let length = e["t_end"].as_f64().expect("ended") - e["t_start"].as_f64().unwrap();
            assert!(length < 0.2, "{p}: {e}");
        }
    }
    // What the recorder missed while it was dead is one hole per topic. Any other hole is one
    // its own queue lost and says so (`lost_intervals`): an observer the machine stalls (a
    // write held up by the disk, on a busy CI runner) drops samples rather than hold up the
    // chain, and such losses stay a sliver of the flight.
    let t = topics(&out);
    for topic in ["igc/state", "igc/field", "igc/setpoint", "igc/actuator"] {
        let incs = t[topic]["incarnations"].as_array().unwrap();
        let (mut unexplained, mut lost, mut count) = (0, 0, 0);
        for inc in incs {
            let reported: Vec<[u64; 2]> = inc["lost_intervals"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| [r["from"].as_u64().unwrap(), r["to"].as_u64().unwrap()])
                .collect();
            let gaps: Vec<[u64; 2]> = serde_json::from_value(inc["gaps"].clone()).unwrap();
            unexplained += gaps.iter().filter(|g| !reported.contains(g)).count();
            lost += inc["lost"].as_u64().unwrap();
            count += inc["count"].as_u64().unwrap();
        }
        assert!(unexplained <= 1, "{topic}: {incs:?}");
        assert!(lost * 100 < count, "{topic}: lost {lost} of {count}");
    }
    let rows = igc_rows(&out.join("log.csv"));
    assert!(rows > 0);
    let report = json(&out.join("recorder.json"));
    assert_eq!(report["recorder_starts"], 2, "{report}");
    assert!(
        t["igc/state"]["incarnations"][0]["last"].as_u64().unwrap() as f64 * DT > duration - 1.0,
        "the restarted recorder recorded to the end"
    );
    assert!(final_dist(&out) < 0.05, "{}", final_dist(&out));
    let _ = std::fs::remove_dir_all(&out);
}

/// Data rows of a log, every one complete.
fn igc_rows(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').count();
    lines
        .inspect(|l| assert_eq!(l.split(',').count(), header, "complete row: {l}"))
        .count()
}

#[test]
fn lockstep_kill_outer_inner_holds_level_and_the_flight_resumes() {
    let _serial = serial();
    check_kill_outer("lockstep");
}

#[test]
fn lockstep_kill_guidance_outer_hovers_and_the_flight_resumes() {
    let _serial = serial();
    check_kill_guidance("lockstep");
}

#[test]
fn lockstep_kill_inner_plant_idles_and_the_flight_resumes() {
    let _serial = serial();
    check_kill_inner("lockstep");
}

#[test]
fn lockstep_kill_recorder_the_flight_goes_on() {
    let _serial = serial();
    check_kill_recorder("lockstep");
}

#[test]
fn real_time_kills_of_guidance_outer_and_recorder_fail_safe_and_the_flight_resumes() {
    let _serial = serial();
    check_kill_outer("realtime");
    check_kill_guidance("realtime");
    check_kill_recorder("realtime");
}

#[test]
fn real_time_kill_of_the_inner_loop_fails_safe_and_the_flight_resumes() {
    let _serial = serial();
    check_kill_inner("realtime");
}

/// The plant is never restarted (a new simulator would start a new flight): the set stops,
/// names it, and the inner loop's state watchdog engaged before the stop.
fn check_kill_plant(clock: &str) {
    let out = out_dir(&format!("kill-{clock}-plant"));
    let sc = restart_scenario("paper-simulink", clock, &out);
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            clock,
            "--duration",
            "40",
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_plant_time(&out, 5.0, Duration::from_secs(60));
    let pid = launch.pid_of("plant");
    kill(pid);
    let code = launch.wait(Duration::from_secs(60));
    let text = launch.stderr_text();
    assert_ne!(code, 0, "{text}");
    assert!(
        text.contains(&format!(
            "launch: plant (pid {pid}) died: killed by signal 9"
        )),
        "{text}"
    );
    assert!(!text.contains("restarted plant"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    assert!(
        igc_rows(&out.join("log.csv")) > 0,
        "the log up to the kill is intact"
    );
    for (name, pid) in launch.all_children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_killed_plant_stops_the_set_and_names_it() {
    let _serial = serial();
    check_kill_plant("lockstep");
    check_kill_plant("realtime");
}

#[test]
fn after_kill_9_of_the_whole_set_the_next_launch_with_the_same_run_id_works_at_once() {
    let _serial = serial();
    let out = out_dir("kill-all");
    let run_id = format!("kall{}", std::process::id());
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "30",
            "--no-plots",
            "--run-id",
            &run_id,
        ],
        &out,
    );
    launch.wait_for_plant_time(&out, 1.0, Duration::from_secs(30));
    // The launcher first (so it cannot clean up), then every process of the set.
    kill(launch.child.id() as i32);
    let _ = launch.child.wait();
    for (_, pid) in launch.children() {
        kill(pid);
    }
    std::thread::sleep(Duration::from_millis(100));
    for (name, pid) in launch.children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    let out2 = out_dir("kill-all-again");
    let mut again = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--duration",
            "2",
            "--no-plots",
            "--run-id",
            &run_id,
        ],
        &out2,
    );
    let code = again.wait(Duration::from_secs(60));
    let text = again.stderr_text();
    assert_eq!(code, 0, "{text}");
    assert!(!text.contains("left behind"), "{text}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&out2);
}
