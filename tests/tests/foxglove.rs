//! The Foxglove scene in `run.mcap`, checked by readers this project did not write
//! (`tests/check_foxglove.py`: the `mcap` package, `jsonschema` with Foxglove's JSON schemas,
//! and Foxglove's protobuf definitions from `foxglove-schemas-protobuf`) against `log.csv` and
//! the scenario flown. Needs the release binaries: `cargo build --release --bins`.
//!
//! Every process the test starts is stopped by the test, by pid, also when it fails (the
//! launch guard's `Drop`).

use igc_integration_tests::*;
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// `paper-obstacles` (ball, cylinder, cuboid near the path) with every other shape added: a
/// capsule that moves and turns, a convex hull and a closed mesh, both away from the path.
const EXTRA: &str = r#"
[[obstacle]]
shape = { type = "capsule", half_height = 0.6, radius = 0.25 }
position = [0.0, 6.0, 3.0]
rotation = [0.0, 0.7853981633974483, 0.0]
velocity = [0.0, -0.15, 0.05]
angular_velocity = [0.0, 0.0, 0.5]

[[obstacle]]
shape = { type = "convex_hull", points = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.2, 0.2, 0.2]] }
position = [10.0, 10.0, 8.0]

[[obstacle]]
shape = { type = "tri_mesh", vertices = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], triangles = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]] }
position = [-10.0, -10.0, 8.0]
rotation = [0.3, 0.0, 0.0]
"#;

fn check(out: &Path, flown: &Path, duration: &str) -> Value {
    let o = Command::new("python3")
        .arg(root().join("tests/check_foxglove.py"))
        .arg(out)
        .arg(flown)
        .arg(duration)
        .output()
        .expect("python3");
    assert!(
        o.status.success(),
        "check_foxglove.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn a_lockstep_run_mcap_is_a_foxglove_scene_that_matches_the_log_and_embeds_the_scenario() {
    let _serial = serial();
    let out = out_dir("foxglove");
    std::fs::create_dir_all(&out).unwrap();
    let text = std::fs::read_to_string(scenario("paper-obstacles")).unwrap();
    let input = out.join("input.toml");
    std::fs::write(&input, format!("{text}\n{EXTRA}")).unwrap();
    let mut launch = Launch::start(
        &[
            input.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "3",
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(120));
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    // The run flew its copy of the input; the attachment must be that file.
    let flown = out.join("scenario.toml");
    assert_eq!(
        std::fs::read(&flown).unwrap(),
        std::fs::read(&input).unwrap()
    );
    let summary = check(&out, &flown, "3");
    // 3 s of 10 ms rows; the moving curve re-sent every 0.1 s, the moving capsule too.
    assert_eq!(summary["rows"].as_u64(), Some(300), "{summary}");
    let counts = &summary["counts"];
    for topic in ["/tf", "/pose", "/scene/vectors"] {
        assert_eq!(counts[topic].as_u64(), Some(300), "{topic}: {summary}");
    }
    assert_eq!(counts["/scene/obstacles"].as_u64(), Some(30), "{summary}");
    assert_eq!(summary["span_ns"].as_u64(), Some(3_000_000_000));
    let rec = json(&out.join("recorder.json"));
    assert_eq!(summary["run"], rec["run"], "the metadata names the run");
    assert_eq!(summary["epoch_ns"], rec["plant_time_epoch_ns"]);
    // The epoch is the wall clock at the start: Foxglove shows the flight's date, not 1970.
    let now_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let epoch = summary["epoch_ns"].as_u64().unwrap();
    assert!(
        epoch <= now_ns && now_ns - epoch < 600_000_000_000,
        "{epoch}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_checker_refuses_a_scenario_that_was_not_flown() {
    // The checker's own evidence: the same run against another scenario file fails.
    let _serial = serial();
    let out = out_dir("foxglove-other");
    std::fs::create_dir_all(&out).unwrap();
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "1",
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(120));
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let summary = check(&out, &out.join("scenario.toml"), "1");
    assert_eq!(summary["rows"].as_u64(), Some(100), "{summary}");
    // No obstacles: no obstacle channel messages; a moving curve: 10 strips in 1 s.
    assert_eq!(summary["counts"]["/scene/curve"].as_u64(), Some(10));
    let o = Command::new("python3")
        .arg(root().join("tests/check_foxglove.py"))
        .arg(&out)
        .arg(scenario("paper-obstacles"))
        .arg("1")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("attachment"), "{err}");
    // And a wrong duration is caught by the span check.
    let o = Command::new("python3")
        .arg(root().join("tests/check_foxglove.py"))
        .arg(&out)
        .arg(out.join("scenario.toml"))
        .arg("2")
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("spans"));
    let _ = std::fs::remove_dir_all(&out);
}

/// Every channel of `run.mcap`, and so of the live view.
const LIVE_TOPICS: [&str; 11] = [
    "igc/state",
    "igc/field",
    "igc/setpoint",
    "igc/actuator",
    "/tf",
    "/pose",
    "/scene/vectors",
    "/scene/curve",
    "/scene/obstacles",
    "/flight",
    "/params",
];

/// `tests/foxglove_live.py KIND URL OUT [opts]`, stopped by pid on drop.
struct Client(std::process::Child);

impl Client {
    fn start(kind: &str, url: &str, out: &Path, opts: &[&str]) -> Client {
        Client(
            Command::new("python3")
                .arg(root().join("tests/foxglove_live.py"))
                .args([kind, url, out.to_str().unwrap()])
                .args(opts)
                .stdout(std::process::Stdio::null())
                .stderr(std::fs::File::create(out.with_extension("stderr")).unwrap())
                .spawn()
                .expect("python3"),
        )
    }

    /// Its exit code, within `timeout`.
    fn wait(&mut self, timeout: Duration) -> Option<i32> {
        let t = std::time::Instant::now();
        while t.elapsed() < timeout {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

/// Blocks until `path` exists (the client wrote it), at most `timeout`.
fn wait_for_file(path: &Path, timeout: Duration, launch: &Launch) {
    let t = std::time::Instant::now();
    while !path.exists() {
        assert!(
            t.elapsed() < timeout,
            "no {} after {timeout:?}; client: {}\nlaunch:\n{}",
            path.display(),
            std::fs::read_to_string(path.with_extension("stderr")).unwrap_or_default(),
            launch.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Equal as float32 values are: within one float32 step of the larger.
fn f32_close(a: f64, b: f64) -> bool {
    (a - b).abs() <= f32::EPSILON as f64 * a.abs().max(b.abs()).max(1.0)
}

/// A real-time `--foxglove` launch (port 0: the recorder says which port it got) with two
/// clients: one that subscribes to every channel and never reads its socket again (a 4 KiB
/// receive buffer), connected first, and one that reads everything (`websockets`). The reader
/// is advertised exactly the channels of `run.mcap`, and the poses of every `/tf` and `/pose`
/// it receives match `log.csv` at the row of the same plant time, to float32, with no row
/// missing between its first and its last; the stalled client disturbs nothing: exit 0, no
/// failsafe but the VM's own stalls, every row and sample recorded, while the recorder handed
/// the server far more than the stalled client's queue and socket could hold.
#[test]
fn a_live_view_serves_the_runs_channels_and_a_stalled_client_disturbs_nothing() {
    let _serial = serial();
    let out = out_dir("foxglove-live");
    std::fs::create_dir_all(&out).unwrap();
    let clients = out_dir("foxglove-live-clients");
    std::fs::create_dir_all(&clients).unwrap();
    let sc = scenario("paper-simulink");
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "8",
            "--no-plots",
            "--foxglove",
            "127.0.0.1:0",
        ],
        &out,
    );
    launch.wait_for_text("live view on ws://", Duration::from_secs(20));
    let text = launch.stderr_text();
    let url = text
        .split_whitespace()
        .find(|w| w.starts_with("ws://"))
        .unwrap()
        .to_string();
    let stall_out = clients.join("stall.json");
    let mut stalled = Client::start("stall", &url, &stall_out, &["--hold", "50"]);
    wait_for_file(&stall_out, Duration::from_secs(10), &launch);
    let read_out = clients.join("read.json");
    let mut reader = Client::start("read", &url, &read_out, &["--timeout", "50"]);

    let code = launch.wait(Duration::from_secs(60));
    let text = launch.stderr_text();
    assert_eq!(code, 0, "{text}");
    for bad in ["panicked", "died", "hung", "FAILED", "left behind"] {
        assert!(!text.contains(bad), "`{bad}`:\n{text}");
    }
    // The server closes the connections at the recorder's stop: the reader ends by itself.
    assert_eq!(
        reader.wait(Duration::from_secs(15)),
        Some(0),
        "reader: {}",
        std::fs::read_to_string(read_out.with_extension("stderr")).unwrap_or_default()
    );
    assert_eq!(
        stalled.0.try_wait().unwrap(),
        None,
        "the stalled client held on"
    );
    drop(stalled);

    let got = json(&read_out);
    let subscribed = json(&stall_out);
    assert!(
        got["closed"]
            .as_str()
            .unwrap()
            .starts_with("closed by the server"),
        "{}",
        got["closed"]
    );
    let mut advertised: Vec<&str> = got["channels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    advertised.sort_unstable();
    let mut expected = LIVE_TOPICS.to_vec();
    expected.sort_unstable();
    assert_eq!(advertised, expected, "the live channels are run.mcap's");
    assert_eq!(
        subscribed["subscribed"].as_array().unwrap().len(),
        LIVE_TOPICS.len()
    );
    for c in got["channels"].as_array().unwrap() {
        assert_eq!(c["encoding"], "json", "{c}");
        assert_eq!(c["schemaEncoding"], "jsonschema", "{c}");
    }
    // The same topics, schemas and encoding as the file (read by the `mcap` package).
    let o = Command::new("python3")
        .arg(root().join("tests/read_mcap.py"))
        .arg(out.join("run.mcap"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let file: Value = serde_json::from_slice(&o.stdout).unwrap();
    for c in got["channels"].as_array().unwrap() {
        let topic = c["topic"].as_str().unwrap();
        if let Some(f) = file.get(topic) {
            assert_eq!(f["schema"], c["schemaName"], "{topic}");
        } else {
            // Only a channel without a message is absent from the reader's listing (no
            // obstacles, no parameter change in this flight).
            assert!(
                ["/scene/obstacles", "/params"].contains(&topic),
                "{topic} not in run.mcap"
            );
        }
    }

    let rows = igc::log::read_csv(out.join("log.csv")).unwrap();
    assert_eq!(rows.len(), 800, "every row of 8 s");
    let rec = json(&out.join("recorder.json"));
    let epoch = rec["plant_time_epoch_ns"].as_u64().unwrap();
    let mut checked = 0;
    for topic in ["/tf", "/pose"] {
        let poses = got["poses"][topic].as_array().unwrap();
        assert!(
            poses.len() >= 300,
            "{topic}: {} messages in 8 s",
            poses.len()
        );
        let index = |p: &Value| {
            let ns = p[0].as_u64().unwrap() - epoch;
            assert_eq!(ns % 10_000_000, 0, "{topic}: a log time off the rows: {p}");
            (ns / 10_000_000) as usize
        };
        let (first, last) = (index(&poses[0]), index(poses.last().unwrap()));
        assert_eq!(
            poses.len(),
            last - first + 1,
            "{topic}: a reading client misses no row between its first and last"
        );
        for p in poses {
            let i = index(p);
            let row = &rows[i];
            assert!(
                (row.t - i as f64 * 0.01).abs() < 1e-9,
                "row {i} is t = {}",
                row.t
            );
            let v: Vec<f64> = (1..8).map(|i| p[i].as_f64().unwrap()).collect();
            let want = [
                row.p[0], row.p[1], row.p[2], row.q[1], row.q[2], row.q[3], row.q[0],
            ];
            for (a, b) in v.iter().zip(want) {
                assert!(
                    f32_close(*a, b),
                    "{topic} at t = {}: {v:?} vs {want:?}",
                    row.t
                );
            }
            checked += 1;
        }
    }
    assert!(got["time_messages"].as_u64().unwrap() > 0, "server time");
    eprintln!(
        "{checked} live poses match log.csv; reader counts {}",
        got["counts"]
    );

    // The stalled client held nobody up.
    assert_eq!(rec["rows_lost"].as_u64(), Some(0), "{rec}");
    // Rows without their actuator command only where a real-time run without any live view
    // has them too: at the start (the states before the first setpoint get no command; more of
    // them on a loaded machine) and at the end (the plant ends the run before the last command
    // arrives). None in the flight, where the stalled client was connected.
    let last_state = rec["topics"]["igc/state"]["last"].as_u64().unwrap();
    for gap in rec["topics"]["igc/actuator"]["uncovered_source"]
        .as_array()
        .unwrap()
    {
        let (from, to) = (gap[0].as_u64().unwrap(), gap[1].as_u64().unwrap());
        assert!(
            from == 0 || to + 1 >= last_state,
            "states {from}..={to} without a command mid-flight: {rec}"
        );
    }
    assert_eq!(
        rec["partial_rows"], rec["partial_rows_by_topic"]["actuator"],
        "{rec}"
    );
    for (topic, t) in rec["topics"].as_object().unwrap() {
        assert_eq!(t["lost"].as_u64(), Some(0), "{topic}: {t}");
    }
    for p in ["plant", "guidance", "outer", "inner"] {
        let f = json(&out.join("failsafe").join(format!("{p}.json")));
        for e in f["episodes"].as_array().unwrap() {
            let length =
                e["t_end"].as_f64().unwrap_or(f64::INFINITY) - e["t_start"].as_f64().unwrap();
            // A VM stall of 20-200 ms trips the inner loop's state watchdog with or without
            // any observer (tests/tests/observers.rs measures that baseline).
            let vm_stall = p == "inner" && e["cause"] == "state-stale" && length <= 0.2;
            // The first outer tick's field, computed cold, can miss the outer loop's half-period
            // wait: one tick of field-stale at t = 0, before any client matters.
            let cold_start = p == "outer"
                && e["cause"] == "field-stale"
                && e["t_start"].as_f64() == Some(0.0)
                && length <= 0.02;
            assert!(vm_stall || cold_start, "{p}: {e}");
        }
    }
    let live = &rec["live"];
    assert!(live["clients_connected"].as_u64().unwrap() >= 2, "{live}");
    assert!(live["subscriptions"].as_u64().unwrap() >= 20, "{live}");
    let offered: u64 = live["offered"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    // The stalled client was subscribed to all of it: far more than its queue plus a 4 KiB
    // socket could hold, so the server dropped for it rather than wait.
    let backlog = live["backlog_per_client"].as_u64().unwrap();
    assert!(offered > backlog + 1000, "{live}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&clients);
}

/// A live view that cannot be served (its port in use) stops the launch before any process
/// starts, with an error naming the flag and the address.
#[test]
fn a_live_view_port_in_use_stops_the_launch_before_any_process_starts() {
    let _serial = serial();
    let out = out_dir("foxglove-port-in-use");
    std::fs::create_dir_all(&out).unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--duration",
            "1",
            "--no-plots",
            "--foxglove",
            &addr,
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(30));
    let text = launch.stderr_text();
    assert_ne!(code, 0, "{text}");
    assert!(
        text.contains(&format!("--foxglove {addr}")) && text.contains("cannot listen"),
        "{text}"
    );
    assert!(!text.contains("launch: run"), "a set started:\n{text}");
    assert!(!out.join("log.csv").exists());
    drop(taken);
    let _ = std::fs::remove_dir_all(&out);
}
