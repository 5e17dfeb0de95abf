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
