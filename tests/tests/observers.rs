//! Processes that stall without dying, and interrupts: the recorder or a foreign subscriber
//! stopped (SIGSTOP) for 10 s in real time holds nobody up, with the shipped hang budget (the
//! recorder is named hung, counted and left running); the recorder stopped in lockstep holds the
//! run up no longer than the hang budget; the inner loop stopped for 100 ms
//! carries on through the plant's command watchdog; a stopped guidance is named as hung and
//! restarted; Ctrl-C at any moment of a lockstep run is an interrupt, never a failure. Needs the
//! release binaries: `cargo build --release --bins`.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails (the
//! guards' `Drop`).

use igc_integration_tests::*;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

/// `paper-simulink` with `extra` appended, written into `out`.
fn scenario_with(out: &Path, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let path = out.join("input.toml");
    std::fs::write(&path, format!("{text}\n{extra}\n")).unwrap();
    path
}

fn realtime(sc: &Path, duration_s: &str, out: &Path) -> Launch {
    Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            duration_s,
            "--no-plots",
        ],
        out,
    )
}

/// Stops `pid` (a child of `launch`) for `length`, then continues it; returns the plant time
/// when it was stopped.
fn stop_for(launch: &Launch, out: &Path, pid: i32, length: Duration) -> f64 {
    assert!(launch.signal_child(pid, libc::SIGSTOP), "SIGSTOP {pid}");
    wait_until_stopped(pid, Duration::from_secs(2));
    let t = plant_time(out);
    std::thread::sleep(length);
    assert!(launch.signal_child(pid, libc::SIGCONT), "SIGCONT {pid}");
    t
}

fn episodes(out: &Path, process: &str) -> Vec<Value> {
    json(&out.join("failsafe").join(format!("{process}.json")))["episodes"]
        .as_array()
        .unwrap_or_else(|| panic!("{process}.json has no episodes"))
        .clone()
}

/// The episodes of `process` whose cause includes `cause`: `(t_start, t_end)`.
fn episodes_of(out: &Path, process: &str, cause: &str) -> Vec<(f64, Option<f64>)> {
    episodes(out, process)
        .iter()
        .filter(|e| e["cause"].as_str().unwrap().contains(cause))
        .map(|e| (e["t_start"].as_f64().unwrap(), e["t_end"].as_f64()))
        .collect()
}

fn inner_wake_p99_us(out: &Path) -> f64 {
    let lat = json(&out.join("latency.json"));
    lat["inner"]["wake"]["p99_us"]
        .as_f64()
        .unwrap_or_else(|| panic!("no inner.wake.p99_us in {lat}"))
}

/// The `t` column of a log.
fn log_times(out: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(out.join("log.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t,"), "{header}");
    lines
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

/// The steps between rows that are not 10 ms (strictly increasing `t` everywhere).
fn row_gaps(times: &[f64]) -> Vec<(f64, f64)> {
    let mut gaps = Vec::new();
    for w in times.windows(2) {
        assert!(w[1] > w[0], "rows out of order: {} then {}", w[0], w[1]);
        if (w[1] - w[0] - 0.01).abs() > 1e-6 {
            gaps.push((w[0], w[1]));
        }
    }
    gaps
}

const CONTROL: [&str; 4] = ["plant", "guidance", "outer", "inner"];

/// A real-time run that ends cleanly: exit 0, nothing panicked, hung or died (but for the
/// observer `hung_observer`, which may be named hung and left running), every process gone; its
/// report.
fn ended_cleanly(launch: &mut Launch, timeout: Duration, hung_observer: Option<&str>) -> String {
    let code = launch.wait(timeout);
    let text = launch.stderr_text();
    assert_eq!(code, 0, "{text}");
    let left_running = |l: &str| {
        hung_observer.is_some_and(|name| {
            l.starts_with(&format!("launch: {name} (pid ")) && l.contains("left running")
                || l.starts_with(&format!("launch: hang: {name} (pid "))
        })
    };
    for line in text.lines().filter(|l| !left_running(l)) {
        for bad in ["panicked", "died", "hung", "FAILED", "left behind"] {
            assert!(!line.contains(bad), "`{bad}` in `{line}`:\n{text}");
        }
    }
    for (name, pid) in launch.all_children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    text
}

/// 30 s in real time, with `during` done to the running set (`hung_observer` as for
/// [`ended_cleanly`]); the output directory and the launcher's report.
fn thirty_seconds(
    name: &str,
    hung_observer: Option<&str>,
    during: impl FnOnce(&Launch, &Path),
) -> (PathBuf, String) {
    let out = out_dir(name);
    let sc = scenario_with(&out, "");
    let mut launch = realtime(&sc, "30", &out);
    during(&launch, &out);
    let text = ended_cleanly(&mut launch, Duration::from_secs(90), hung_observer);
    (out, text)
}

/// `launch.json`'s hangs of `process`, and the hangs of every control process (none expected).
fn launch_hangs(out: &Path, process: &str) -> Vec<Value> {
    let account = json(&out.join("launch.json"));
    for p in CONTROL {
        assert_eq!(
            account["processes"][p]["hangs"].as_u64(),
            Some(0),
            "{p}: {account}"
        );
    }
    account["hangs"]
        .as_array()
        .unwrap_or_else(|| panic!("launch.json has no hangs: {account}"))
        .iter()
        .filter(|h| h["process"] == process)
        .cloned()
        .collect()
}

/// What a 30 s real-time run without any stall gives.
struct Baseline {
    inner_wake_p99_us: f64,
    rows: usize,
}

/// A run without any stall, measured beside the stalled run it is compared with: this VM's
/// noise drifts over minutes, and a baseline from another minute would compare the machine,
/// not the stall.
fn baseline(name: &str) -> Baseline {
    let (out, _) = thirty_seconds(name, None, |_, _| {});
    let b = Baseline {
        inner_wake_p99_us: inner_wake_p99_us(&out),
        rows: log_times(&out).len(),
    };
    eprintln!("{name}: inner wake p99 {} us", b.inner_wake_p99_us);
    let _ = std::fs::remove_dir_all(&out);
    b
}

/// A stall of an observer must not disturb the loops: the inner loop's wake-up p99 within 2x of
/// the run without it (plus 20 us: at tens of microseconds the VM's own noise is that large).
/// Beyond that, a second run without the stall, just after, tells the stall from the machine:
/// the stalled run must be within 2x of it too.
fn wake_p99_close_to_baseline(stalled: &Path, before: &Baseline) {
    let p99 = inner_wake_p99_us(stalled);
    let close = |base: f64| p99 <= 2.0 * base + 20.0;
    eprintln!(
        "inner wake p99: {p99} us with the stall, {} us without (before)",
        before.inner_wake_p99_us
    );
    if close(before.inner_wake_p99_us) {
        return;
    }
    let after = baseline("stall-baseline-after").inner_wake_p99_us;
    assert!(
        close(after),
        "inner wake p99 {p99} us with the stall, {} us and {after} us without (before, after)",
        before.inner_wake_p99_us
    );
}

/// No control process engaged a failsafe from the stall of the observer at plant time
/// `stalled_at`, but for the inner loop's state watchdog through one of this VM's own stalls
/// (20-200 ms without the CPU: the run without the observer's stall shows them too). A publisher
/// held up by the observer would engage the command, setpoint or field watchdogs, or hold the
/// state back for seconds. An episode that began before the observer was stopped is not its
/// doing (on a loaded VM the first field can come late at t = 0): printed, not counted.
fn no_failsafe_from_the_stall(out: &Path, stalled_at: f64) {
    for p in CONTROL {
        for e in episodes(out, p) {
            let start = e["t_start"].as_f64().unwrap();
            let length = e["t_end"].as_f64().unwrap_or(f64::INFINITY) - start;
            if start < stalled_at && length <= 0.2 {
                eprintln!("{p}: before the stall: {e}");
                continue;
            }
            let vm_stall = p == "inner" && e["cause"] == "state-stale" && length <= 0.2;
            assert!(vm_stall, "{p}: {e}");
            eprintln!("{p}: a stall of the VM: {e}");
        }
    }
}

/// The recorder stopped with SIGSTOP for 10 s, then continued, in a 30 s real-time run with
/// the shipped defaults (`failsafe.hang_ms` 500 ms): the launcher names it hung, counts it in
/// `launch.json` and leaves it running; the flight goes on to the end and exits 0, and what the
/// recorder missed is counted (`recorder.json`) and placed (`launch.json`'s plant times).
#[test]
fn a_recorder_stopped_for_10_s_holds_nobody_up_and_counts_what_it_lost() {
    let _serial = serial();
    let base = baseline("stall-baseline");
    let mut stopped_at = 0.0;
    let mut pid = 0;
    let (out, text) = thirty_seconds("rec-stop", Some("recorder"), |launch, out| {
        launch.wait_for_plant_time(out, 5.0, Duration::from_secs(30));
        pid = launch.pid_of("recorder");
        stopped_at = stop_for(launch, out, pid, Duration::from_secs(10));
    });
    // Named, left running, and named again when it beat again: one incarnation throughout.
    assert!(
        text.contains(&format!(
            "launch: recorder (pid {pid}) hung: no progress for"
        )),
        "{text}"
    );
    assert!(
        text.contains(&format!("launch: recorder (pid {pid}) beats again after")),
        "{text}"
    );
    let hangs = launch_hangs(&out, "recorder");
    assert_eq!(hangs.len(), 1, "{hangs:?}");
    let hang = &hangs[0];
    assert_eq!(hang["response"], "left running", "{hang}");
    assert_eq!(hang["role"], "observer", "{hang}");
    assert_eq!(hang["recovered"], true, "{hang}");
    assert_eq!(hang["pid"].as_i64(), Some(pid as i64), "{hang}");
    let silent_ms = hang["silent_ms"].as_u64().unwrap();
    assert!(
        (9_500..=11_500).contains(&silent_ms),
        "a 10 s stop: silent {silent_ms} ms"
    );
    // The flight went on meanwhile: the plant time it reached spans the stop.
    let (named, closed) = (
        hang["plant_t_named"].as_f64().unwrap(),
        hang["plant_t_closed"].as_f64().unwrap(),
    );
    assert!(
        named >= stopped_at && named <= stopped_at + 1.5 && closed - named >= 8.5,
        "the plant flew on through the stop at {stopped_at} s: {hang}"
    );
    let account = json(&out.join("launch.json"));
    assert_eq!(account["processes"]["recorder"]["restarts"], 0, "{account}");
    assert_eq!(account["end"], "finished", "{account}");
    no_failsafe_from_the_stall(&out, stopped_at);
    wake_p99_close_to_baseline(&out, &base);
    // Every state the plant published was either taken or counted as lost by the recorder.
    let rec = json(&out.join("recorder.json"));
    let state = &rec["topics"]["igc/state"];
    let (count, lost) = (state["count"].as_u64(), state["lost"].as_u64());
    let (Some(count), Some(lost)) = (count, lost) else {
        panic!("recorder.json igc/state has no count or lost: {state}");
    };
    assert_eq!(count + lost, 30_001, "{state}");
    assert!(
        lost > 5000,
        "a 10 s stop at 1 kHz loses more than its queue: {state}"
    );
    // The rows around the stall are intact: 10 ms apart, one hole where the stall was.
    let times = log_times(&out);
    let gaps = row_gaps(&times);
    assert_eq!(gaps.len(), 1, "one hole in the rows: {gaps:?}");
    let (before, after) = gaps[0];
    assert!(
        before >= stopped_at - 0.5 && after <= stopped_at + 10.5,
        "the hole {gaps:?} is the stall at {stopped_at} s"
    );
    // Inside the stretch the launcher names: the rows it lacks are the recorder's hang.
    assert!(
        before >= named - 1.5 && after <= closed + 0.5,
        "the hole {gaps:?} within the hang's plant times {hang}"
    );
    assert_eq!(
        times.len(),
        base.rows - ((after - before) / 0.01).round() as usize + 1
    );
    assert!(times.last().unwrap() > &29.9, "recorded to the end");
    let _ = std::fs::remove_dir_all(&out);
}

/// In lockstep the plant paces the run to the recorder: a recorder stopped with SIGSTOP holds
/// the run up for the hang budget (`failsafe.hang_ms`, the shipped 500 ms), then the run goes
/// on without it; the launcher leaves it running; after SIGCONT it records on, the run exits 0,
/// and what it missed is counted (taken + lost = published).
#[test]
fn a_recorder_stopped_in_lockstep_holds_the_run_up_only_for_the_hang_budget() {
    let _serial = serial();
    let out = out_dir("rec-stop-lockstep");
    let sc = scenario_with(&out, "");
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "60",
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_plant_time(&out, 5.0, Duration::from_secs(30));
    let pid = launch.pid_of("recorder");
    let stopped_at = stop_for(&launch, &out, pid, Duration::from_secs(3));
    let code = launch.wait(Duration::from_secs(60));
    let text = launch.stderr_text();
    assert_eq!(code, 0, "{text}");
    assert!(
        text.contains("plant: the recorder has been silent for"),
        "the plant names the recorder it stops waiting for:\n{text}"
    );
    assert!(
        text.contains(&format!(
            "launch: recorder (pid {pid}) hung: no progress for"
        )),
        "{text}"
    );
    for bad in ["panicked", "died", "FAILED"] {
        assert!(!text.contains(bad), "`{bad}`:\n{text}");
    }
    let hangs = launch_hangs(&out, "recorder");
    assert_eq!(hangs.len(), 1, "{hangs:?}");
    assert_eq!(hangs[0]["response"], "left running", "{hangs:?}");
    // The run did not wait out the stop: the plant went on past where the recorder stopped.
    let named = hangs[0]["plant_t_named"].as_f64().unwrap();
    let closed = hangs[0]["plant_t_closed"].as_f64().unwrap();
    assert!(
        named >= stopped_at && closed > named + 1.0,
        "stopped at {stopped_at} s: {hangs:?}"
    );
    let rec = json(&out.join("recorder.json"));
    let state = &rec["topics"]["igc/state"];
    let (count, lost) = (state["count"].as_u64(), state["lost"].as_u64());
    let (Some(count), Some(lost)) = (count, lost) else {
        panic!("recorder.json igc/state has no count or lost: {state}");
    };
    assert_eq!(count + lost, 60_001, "{state}");
    assert!(lost > 0, "the run went on without it: {state}");
    let times = log_times(&out);
    assert!(times.last().unwrap() > &59.9, "recorded to the end");
    for (name, pid) in launch.all_children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The ground-station endpoint is an observer too: `igc-gcs` stopped for 2 s in real time is
/// named hung, counted and left running (the same incarnation carries on), and the run exits 0.
#[test]
fn a_ground_station_endpoint_stopped_for_2_s_is_named_counted_and_left_running() {
    let _serial = serial();
    let out = out_dir("gcs-stop");
    let sc = scenario_with(&out, "");
    // Somewhere for the telemetry to go (never read: the kernel drops what overflows).
    let station = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = format!("udpout:{}", station.local_addr().unwrap());
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "6",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    launch.wait_for_plant_time(&out, 1.0, Duration::from_secs(30));
    let pid = launch.pid_of("gcs");
    stop_for(&launch, &out, pid, Duration::from_secs(2));
    let text = ended_cleanly(&mut launch, Duration::from_secs(60), Some("gcs"));
    assert!(
        text.contains(&format!("launch: gcs (pid {pid}) hung: no progress for")),
        "{text}"
    );
    assert!(
        text.contains(&format!("launch: gcs (pid {pid}) beats again after")),
        "{text}"
    );
    let hangs = launch_hangs(&out, "gcs");
    assert_eq!(hangs.len(), 1, "{hangs:?}");
    assert_eq!(hangs[0]["response"], "left running", "{hangs:?}");
    assert_eq!(hangs[0]["recovered"], true, "{hangs:?}");
    let account = json(&out.join("launch.json"));
    assert_eq!(
        account["processes"]["gcs"]["pids"],
        serde_json::json!([pid]),
        "{account}"
    );
    assert_eq!(account["processes"]["recorder"]["hangs"], 0, "{account}");
    let times = log_times(&out);
    assert!(row_gaps(&times).is_empty(), "the recorder lost nothing");
    assert!(times.last().unwrap() > &5.99, "to the end");
    let _ = std::fs::remove_dir_all(&out);
}

/// A subscriber from outside the set, stopped by pid on drop.
struct Subscriber {
    child: Child,
    /// Closing it ends the subscriber.
    stdin: Option<ChildStdin>,
}

impl Subscriber {
    /// Subscribes to the `state` of `run`; returns once it is connected.
    fn start(run: &str) -> Subscriber {
        let mut child = Command::new(env!("CARGO_BIN_EXE_igc-test-subscriber"))
            .arg(run)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take();
        let mut sub = Subscriber { child, stdin };
        let mut line = String::new();
        BufReader::new(sub.child.stdout.as_mut().unwrap())
            .read_line(&mut line)
            .unwrap();
        assert_eq!(line.trim(), "subscribed");
        sub
    }

    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Ends it (stdin closed); the samples it took.
    fn finish(mut self) -> u64 {
        self.stdin = None;
        let mut text = String::new();
        let mut stdout = self.child.stdout.take().unwrap();
        std::io::Read::read_to_string(&mut stdout, &mut text).unwrap();
        let status = self.child.wait().unwrap();
        assert!(status.success(), "subscriber: {status}");
        text.trim()
            .strip_prefix("taken ")
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("subscriber said {text:?}"))
    }
}

impl Drop for Subscriber {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on the subscriber this test started and has not reaped.
            unsafe {
                libc::kill(self.pid(), libc::SIGCONT);
                libc::kill(self.pid(), libc::SIGKILL);
            }
            let _ = self.child.wait();
        }
    }
}

/// The run id from the launcher's first line (`launch: run ID, ...`).
fn run_id(launch: &Launch) -> String {
    launch.wait_for_text("processes ", Duration::from_secs(30));
    let text = launch.stderr_text();
    let line = text
        .lines()
        .find(|l| l.starts_with("launch: run "))
        .unwrap();
    line["launch: run ".len()..]
        .split(',')
        .next()
        .unwrap()
        .to_string()
}

#[test]
fn a_foreign_subscriber_stopped_for_10_s_holds_nobody_up() {
    let _serial = serial();
    let before = baseline("stall-baseline");
    let mut taken = 0;
    let mut stopped_at = 0.0;
    // Hang supervision on: nothing of the set may hang for a stalled stranger.
    let (out, _) = thirty_seconds("tap-stop", None, |launch, out| {
        let sub = Subscriber::start(&run_id(launch));
        launch.wait_for_plant_time(out, 5.0, Duration::from_secs(30));
        // SAFETY: kill(2) on the subscriber this test started.
        unsafe { libc::kill(sub.pid(), libc::SIGSTOP) };
        wait_until_stopped(sub.pid(), Duration::from_secs(2));
        stopped_at = plant_time(out);
        std::thread::sleep(Duration::from_secs(10));
        // SAFETY: as above.
        unsafe { libc::kill(sub.pid(), libc::SIGCONT) };
        // Before the end of the run: the launcher finds no node of the run left behind.
        launch.wait_for_plant_time(out, 17.0, Duration::from_secs(30));
        taken = sub.finish();
    });
    assert!(taken > 10_000, "the subscriber took {taken} states");
    no_failsafe_from_the_stall(&out, stopped_at);
    wake_p99_close_to_baseline(&out, &before);
    // The recorder lost nothing.
    let rec = json(&out.join("recorder.json"));
    let state = &rec["topics"]["igc/state"];
    assert_eq!(state["count"].as_u64(), Some(30_001), "{state}");
    assert_eq!(state["missing"].as_u64(), Some(0), "{state}");
    let times = log_times(&out);
    assert!(row_gaps(&times).is_empty());
    assert_eq!(times.len(), before.rows);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn an_inner_loop_stopped_for_100_ms_carries_on_through_the_plants_command_watchdog() {
    let _serial = serial();
    let out = out_dir("inner-stop");
    let sc = scenario_with(&out, "");
    let mut launch = realtime(&sc, "5", &out);
    launch.wait_for_plant_time(&out, 2.0, Duration::from_secs(30));
    let pid = launch.pid_of("inner");
    let stopped_at = stop_for(&launch, &out, pid, Duration::from_millis(100));
    ended_cleanly(&mut launch, Duration::from_secs(30), None);
    // Idle motors while it was stopped, and commands again after.
    let stale = episodes_of(&out, "plant", "command-stale");
    assert!(!stale.is_empty(), "plant: {:?}", episodes(&out, "plant"));
    for (t_start, t_end) in &stale {
        let t_end = t_end.unwrap_or_else(|| panic!("command-stale never cleared: {stale:?}"));
        assert!(
            *t_start >= stopped_at - 0.2 && t_end <= stopped_at + 0.5,
            "{stale:?} for a stop at {stopped_at} s"
        );
    }
    // It carried on: commands to the end, and its late answers counted as misses.
    // Every state answered from the first setpoint (real time: the first few states come
    // before it) to the end, the ones of the stop included (worked off after it).
    let rec = json(&out.join("recorder.json"));
    let actuator = &rec["topics"]["igc/actuator"];
    let uncovered = actuator["uncovered_source"].as_array().unwrap();
    assert!(
        uncovered.len() <= 1
            && uncovered
                .iter()
                .all(|r| r[0].as_u64() == Some(0) && r[1].as_u64().unwrap() < 100),
        "states without a command: {actuator}"
    );
    let last_t = actuator["incarnations"][0]["last_t"].as_f64().unwrap();
    assert!(last_t > 4.99, "last command at t = {last_t} s");
    let lat = json(&out.join("latency.json"));
    let misses = |p: &str, m: &str| lat[p][m]["misses"].as_u64().unwrap();
    assert!(misses("inner", "response") >= 1, "{}", lat["inner"]);
    assert!(
        misses("plant", "sensor_to_actuator") >= 1,
        "{}",
        lat["plant"]
    );
    assert!(
        lat["inner"]["response"]["max_us"].as_f64().unwrap() >= 50_000.0,
        "a 100 ms stop answers some states 50 ms late or more: {}",
        lat["inner"]
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Deterministic pseudo-random numbers in `[0, 1)` (xorshift), seeded.
fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed | 1;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn ctrl_c_at_random_moments_of_a_lockstep_run_is_an_interrupt_every_time() {
    let _serial = serial();
    let seed = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let mut random = uniform(seed);
    let mut failures = Vec::new();
    for i in 0..20 {
        let out = out_dir(&format!("ctrl-c-{i}"));
        let mut launch = Launch::start_in_own_group(
            &[
                scenario("paper-simulink").to_str().unwrap(),
                "--clock",
                "lockstep",
                "--no-plots",
            ],
            &out,
        );
        // From before the processes are up to well into the flight (100 s take about 2 s).
        let after = Duration::from_secs_f64(1.5 * random());
        std::thread::sleep(after);
        launch.interrupt();
        let code = launch.wait(Duration::from_secs(20));
        let text = launch.stderr_text();
        let case = format!("run {i}, Ctrl-C {after:?} after the start");
        let mut wrong = Vec::new();
        if code != 130 {
            wrong.push(format!("exit code {code}"));
        }
        // A Ctrl-C before the launcher's handler is installed (its first milliseconds) ends it
        // by the signal's default action, with nothing started: the shell's 130 and no words.
        let started_nothing = launch.all_children().is_empty() && text.trim().is_empty();
        if started_nothing && after > Duration::from_millis(100) {
            wrong.push("nothing started and nothing said after 100 ms".to_string());
        }
        if !text.contains("launch: interrupted") && !started_nothing {
            wrong.push("no `launch: interrupted`".to_string());
        }
        for bad in ["FAILED", "panicked", "left behind"] {
            if text.contains(bad) {
                wrong.push(format!("`{bad}`"));
            }
        }
        for (name, pid) in launch.all_children() {
            if alive(pid) {
                wrong.push(format!("{name} ({pid}) still running"));
            }
        }
        if !wrong.is_empty() {
            failures.push(format!("{case}: {}:\n{text}", wrong.join(", ")));
        }
        drop(launch);
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(
        failures.is_empty(),
        "{} of 20 runs (seed {seed}):\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn a_guidance_stopped_for_5_s_is_named_hung_within_its_budget_and_restarted() {
    let _serial = serial();
    let out = out_dir("guidance-hang");
    let sc = scenario_with(
        &out,
        "[failsafe]\non_process_exit = \"restart\"\nrestart_delay_ms = 100\nhang_ms = 500\n",
    );
    let mut launch = realtime(&sc, "20", &out);
    launch.wait_for_plant_time(&out, 5.0, Duration::from_secs(30));
    let pid = launch.pid_of("guidance");
    assert!(launch.signal_child(pid, libc::SIGSTOP));
    wait_until_stopped(pid, Duration::from_secs(2));
    let stopped = Instant::now();
    let hung = format!("launch: guidance (pid {pid}) hung: no progress for");
    let named = launch.wait_for_text(&hung, Duration::from_secs(5));
    let after = named.duration_since(stopped);
    eprintln!("guidance named hung {after:?} after its SIGSTOP");
    // 500 ms of silence (it beat every 10 ms until the stop), seen within one 10 ms poll of
    // the launcher; 200 ms of slack for this VM.
    assert!(
        after >= Duration::from_millis(480) && after <= Duration::from_millis(700),
        "named {after:?} after the stop:\n{}",
        launch.stderr_text()
    );
    // The stop lasts 5 s unless the launcher has ended it (it kills a hung process).
    std::thread::sleep(Duration::from_secs(5).saturating_sub(stopped.elapsed()));
    launch.signal_child(pid, libc::SIGCONT);
    let code = launch.wait(Duration::from_secs(60));
    let text = launch.stderr_text();
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("launch: restarted guidance as pid"), "{text}");
    assert!(!text.contains("panicked"), "{text}");
    let stale = episodes_of(&out, "outer", "field-stale");
    assert!(!stale.is_empty(), "outer: {:?}", episodes(&out, "outer"));
    assert!(stale.iter().all(|(_, end)| end.is_some()), "{stale:?}");
    let d = json(&out.join("summary.json"))["final_dist"]
        .as_f64()
        .unwrap();
    assert!(d < 0.05, "back on the curve: |D| = {d} m");
    let _ = std::fs::remove_dir_all(&out);
}
