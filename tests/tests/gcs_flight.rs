//! A ground station flies a ground start (`[flight]`) through `igc-gcs`: `tests/gcs_flight.py`
//! (pymavlink) sends ARM, TAKEOFF, a DISARM in the air and LAND to `igc launch` of the ground
//! scenario in real time, and each does what it says (or is refused by PX4's rules). Needs the
//! release binaries (`cargo build --release --bins`) and `pip install -r tests/requirements.txt`.
//!
//! Every process the test starts (the launcher, the ground station) is stopped by the test by
//! its pid, also when it fails (the guards' `Drop`).

use igc_integration_tests::*;
use serde_json::Value;
use std::time::Duration;

/// `MAV_RESULT`s.
const ACCEPTED: u64 = 0;
const DENIED: u64 = 2;

#[test]
fn arm_takeoff_and_land_from_a_ground_station_do_what_they_say() {
    let _serial = serial();
    let out = out_dir("gcs-flight");
    // The ground scenario waiting for commands, with a take-off of 3 m (1.5 m/s: 2 s).
    let text = std::fs::read_to_string(scenario("paper-simulink-quad-x-ground")).unwrap();
    let text = text
        .replace("land_at = 60.0 ", "auto_takeoff = false\n# land_at = 60.0 ")
        .replace("takeoff_altitude_m = 17.0", "takeoff_altitude_m = 3.0");
    let sc = out.join("commanded.toml");
    std::fs::write(&sc, text).unwrap();
    let port = free_port(true);
    let mut station = Helper::python(
        &[
            root().join("tests/gcs_flight.py").display().to_string(),
            "--port".into(),
            port.to_string(),
        ],
        &out,
        "gcs-flight",
        "ready",
    );
    let to = format!("udpout:127.0.0.1:{port}");
    let mut launch = Launch::start_in_own_group(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "60",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = station.wait(Duration::from_secs(75));
    let said = station.stdout_text();
    launch.interrupt();
    launch.wait(Duration::from_secs(30));
    assert_eq!(
        code,
        Some(0),
        "the ground station failed:\n{said}\n{}",
        launch.stderr_text()
    );
    let line = said
        .lines()
        .find_map(|l| l.strip_prefix("flight: "))
        .unwrap_or_else(|| panic!("no `flight:` line in:\n{said}"));
    let r: Value = serde_json::from_str(line).unwrap();
    eprintln!("ground station: {r}");
    assert_eq!(r["disarmed_at_start"], true, "{r}");
    assert_eq!(r["takeoff_disarmed"].as_u64(), Some(DENIED), "{r}");
    assert_eq!(r["arm"].as_u64(), Some(ACCEPTED), "{r}");
    assert_eq!(r["takeoff"].as_u64(), Some(ACCEPTED), "{r}");
    assert_eq!(r["disarm_in_air"].as_u64(), Some(DENIED), "{r}");
    assert_eq!(r["land"].as_u64(), Some(ACCEPTED), "{r}");
    assert_eq!(r["armed_at_end"], false, "{r}");
    // The modes in order: on the ground, the take-off, the mission, the landing, on the ground.
    let modes: Vec<&str> = r["modes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    // (In order; a failsafe's mode between them, on a loaded machine, is allowed.)
    let mut want = ["READY", "TAKEOFF", "OFFBOARD", "LAND", "READY"]
        .into_iter()
        .peekable();
    for m in &modes {
        if want.peek() == Some(m) {
            want.next();
        }
    }
    assert!(want.peek().is_none(), "modes {modes:?}: {r}");
    // NED z (down) is -(z - home): the ground at -12 m is 12 m down; back there at the end.
    let (start, end) = (
        r["start_down_m"].as_f64().unwrap(),
        r["end_down_m"].as_f64().unwrap(),
    );
    assert!(
        (start - 12.0).abs() < 1e-3 && (end - 12.0).abs() < 1e-3,
        "{r}"
    );
    // The take-off's param7 (16 m above the ground, in metres above mean sea level; the
    // scenario's own take-off height is 17 m): the mission began there, within the take-off's
    // 0.2 m.
    let mission = r["mission_down_m"].as_f64().unwrap();
    assert!((mission - (start - 16.0)).abs() < 0.25, "{r}");
    // The commands are in the log as changes of `command` from the ground station.
    let changes = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let commands: Vec<&str> = changes
        .lines()
        .filter(|l| l.contains(",command,") && l.contains("ground-station"))
        .collect();
    assert_eq!(commands.len(), 3, "arm, takeoff, land:\n{changes}");
    let _ = std::fs::remove_dir_all(&out);
}
