//! A lost flight is a run that says so and exits non-zero, in `igc sim` and in the lockstep
//! process set alike (core/tests/lost_flight.rs checks the detector and the reactions). Needs
//! the release binaries: `cargo build --release --bins`.

use igc_integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

/// What both runs must say: `k_v = 1e6` from t = 20 s tilts the quad X past its limit.
const SAID: &str = "lost flight at t = 21.040 s: tilt-limit (reaction: land)";

/// The quad X of `paper-simulink-quad-x` given `k_v = 1e6` at t = 20 s, as a live change.
fn k_v_of_a_million(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(scenario("paper-simulink-quad-x")).unwrap()
        + "\n[[param]]\nat = 20.0\nname = \"k_v\"\nvalue = 1e6\n";
    let path = dir.join("k-v-1e6.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `igc sim` of `path` for `duration` s: exit code and stderr.
fn sim(path: &Path, out: &Path, duration: &str) -> (Option<i32>, String) {
    let ran = Command::new(igc())
        .args(["sim", path.to_str().unwrap(), "--no-plots", "--quiet"])
        .args(["--duration", duration, "--out"])
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .output()
        .unwrap();
    (
        ran.status.code(),
        String::from_utf8_lossy(&ran.stderr).into(),
    )
}

#[test]
fn igc_sim_names_the_lost_flight_and_its_time_and_exits_non_zero() {
    let dir = out_dir("lost-flight-sim");
    let path = k_v_of_a_million(&dir);
    let (code, stderr) = sim(&path, &dir.join("sim"), "25");
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains(SAID), "{stderr}");
    // The run's outputs are all there, and the log's failsafe column says it from then on.
    let log = std::fs::read_to_string(dir.join("sim/log.csv")).unwrap();
    let last = log.lines().last().unwrap();
    let failsafe: u16 = last.split(',').nth(21).unwrap().parse().unwrap();
    assert_ne!(failsafe & igc::failsafe::TILT_LIMIT, 0, "{last}");
    assert!(dir.join("sim/summary.json").exists());
    // Without the change, the same 25 s exit 0.
    let (code, stderr) = sim(&scenario("paper-simulink-quad-x"), &dir.join("plain"), "25");
    assert_eq!(code, Some(0), "{stderr}");
}

#[test]
fn igc_launch_in_lockstep_says_the_same_exits_non_zero_and_logs_what_igc_sim_logs() {
    let _one = serial();
    let dir = out_dir("lost-flight-launch");
    let path = k_v_of_a_million(&dir);
    let out = dir.join("launch");
    std::fs::create_dir_all(&out).unwrap();
    let mut launch = Launch::start(
        &[
            path.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            "25",
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(300));
    let stderr = launch.stderr_text();
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains(SAID), "{stderr}");
    let (sim_code, sim_stderr) = sim(&path, &dir.join("sim"), "25");
    assert_eq!(sim_code, Some(1), "{sim_stderr}");
    let read = |d: &Path| std::fs::read(d.join("log.csv")).unwrap();
    assert!(
        read(&out) == read(&dir.join("sim")),
        "the recorder's log.csv differs from igc sim's"
    );
}
