//! Simulators written elsewhere that speak PX4's simulator interface, as the stack's plant:
//! RotorPy's PX4 bridge (`rotorpy.vehicles.px4_multirotor.PX4Multirotor`, driven by
//! `tests/rotorpy_px4.py`) against `igc launch ... --plant hil`. Needs the release binaries and
//! RotorPy in the test command's venv, `target/py-venv` (`tools/test` makes it from
//! `python/requirements-test.txt`), or `IGC_ROTORPY_PYTHON` naming a Python that has RotorPy
//! and pymavlink.
//!
//! Every process the test starts (the launcher, the driver) is stopped by it by pid, also when
//! it fails (the guards' `Drop`).

use igc::flight::Phase;
use igc_integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

/// The Python that has RotorPy (panics naming the install command when there is none).
fn rotorpy_python() -> PathBuf {
    let python = std::env::var_os("IGC_ROTORPY_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| target_dir().join("py-venv/bin/python"));
    let has = Command::new(&python)
        .args(["-c", "import rotorpy, pymavlink"])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        has,
        "{}: no RotorPy: run `python3 -m venv target/py-venv && target/py-venv/bin/pip install \
         -r python/requirements-test.txt` (tools/test does), or set IGC_ROTORPY_PYTHON",
        python.display()
    );
    python
}

/// RotorPy's driver (`tests/rotorpy_px4.py`) listening on `port`; returns once it says it is
/// starting (its constructor may then take a while before it listens).
fn rotorpy_driver(sc: &Path, port: u16, out: &Path) -> Helper {
    let args = [
        root().join("tests/rotorpy_px4.py").display().to_string(),
        "--scenario".into(),
        sc.display().to_string(),
        "--port".into(),
        port.to_string(),
        "--truth".into(),
        out.join("truth.csv").display().to_string(),
    ];
    let (ready, timeout) = ("rotorpy_px4: starting", Duration::from_secs(60));
    Helper::start(&rotorpy_python(), &args, out, "rotorpy", ready, timeout)
}

/// `log.csv` columns by name, as numbers.
fn columns(path: &Path, names: &[&str]) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| header.iter().position(|h| h == n).unwrap())
        .collect();
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            idx.iter().map(|&i| v[i].parse().unwrap()).collect()
        })
        .collect()
}

/// The flight's phases in `log`'s `phase` column: asserts they came in the order of a flight
/// from the ground and back (armed, take-off, mission, land, landed) and returns when the
/// mission, the landing and the landed phase began, s.
fn from_the_ground_and_back(log: &Path) -> [f64; 3] {
    let mut entered: Vec<(f64, Phase)> = Vec::new();
    for row in columns(log, &["t", "phase"]) {
        let phase = Phase::from_code(row[1] as u8).expect("a phase code");
        if entered.last().is_none_or(|e| e.1 != phase) {
            entered.push((row[0], phase));
        }
    }
    let order: Vec<Phase> = entered.iter().map(|e| e.1).collect();
    use Phase::*;
    assert_eq!(
        order,
        [Armed, Takeoff, Mission, Land, Landed],
        "{entered:?}"
    );
    let begun = |p: Phase| entered.iter().find(|e| e.1 == p).unwrap().0;
    [begun(Mission), begun(Land), begun(Landed)]
}

/// RotorPy's PX4 bridge as it ships (its constructor's arguments chosen, its
/// `autopilot_controller` on) flies the set in lockstep from the ground as it flies PX4: from
/// its sensors, through the estimator (`hil.state_filter = "estimator"`: each `HIL_SENSOR` a
/// step, its `HIL_STATE_QUATERNION` a pose). The link comes up, RotorPy's ids (pymavlink's
/// 255/0) are first heard and named in `hil.json`; the vehicle arms, takes off, follows the
/// curve, lands and disarms; the end of the link at the duration is a normal end (exit 0 on both
/// sides). The estimate the set flew on is held to RotorPy's truth (position RMS <= 5 cm,
/// attitude RMS <= 1 degree), and the true distance to the curve over the last 10 s of the
/// mission to 5 cm.
#[test]
fn rotorpy_px4_bridge_flies_the_set_in_lockstep_from_the_ground_and_back() {
    let _one = serial();
    let out = out_dir("rotorpy-px4");
    let sc = scenario("rotorpy-px4-quad-x");
    let port = free_port(false);
    let started = Instant::now();
    let mut driver = rotorpy_driver(&sc, port, &out);
    let link = format!("tcpout:127.0.0.1:{port}");
    let args = [
        sc.to_str().unwrap(),
        "--plant",
        "hil",
        "--link",
        &link,
        "--no-plots",
    ];
    let mut launch = Launch::start(&args, &out);
    let code = launch.wait(Duration::from_secs(900));
    let driver_code = driver.wait(Duration::from_secs(60));
    let wall = started.elapsed().as_secs_f64();
    let stderr = launch.stderr_text();
    assert_eq!(code, 0, "{stderr}");
    assert_eq!(driver_code, Some(0), "{}", driver.stderr_text());

    // 32 s at 200 Hz: states 0..=6400, a command for every one but the last.
    let steps = 6400;
    let summary = driver.json_line("rotorpy_px4: summary ");
    assert_eq!(summary["steps"], steps + 1, "{summary}");
    let hil = json(&out.join("hil.json"));
    assert_eq!(hil["states_published"], steps + 1, "{hil}");
    assert_eq!(hil["commands_sent"], steps, "{hil}");
    assert_eq!(hil["ignored"], 0, "{hil}");
    assert!(hil["link_lost"].is_null(), "{hil}");
    let end = hil["end"].as_str().unwrap_or_default();
    assert!(
        end.contains("final state") || end.contains("a normal end"),
        "{hil}"
    );
    assert_eq!(hil["peer"]["system_id"], 255, "{hil}");
    assert_eq!(hil["peer"]["component_id"], 0, "{hil}");
    assert_eq!(hil["peer"]["ids"], "first_heard", "{hil}");
    assert_eq!(hil["time_base_usec"], 0, "RotorPy stamps from 0: {hil}");
    assert!(hil["interval_requests"].as_u64() >= Some(1), "{hil}");
    // Every message RotorPy sends is used: HIL_SENSOR steps the estimator, HIL_STATE_QUATERNION
    // corrects it.
    let received = &hil["messages_received"];
    assert!(received["HIL_SENSOR"].as_u64() >= Some(steps + 1), "{hil}");
    assert_eq!(hil["unused_messages"], serde_json::json!({}), "{hil}");
    let given = &hil["sensors"];
    assert_eq!(given["imu_samples"].as_u64(), Some(steps + 1), "{hil}");
    assert_eq!(given["imu_off_period"], 0, "one HIL_SENSOR a step: {hil}");
    assert_eq!(
        given["poses_replaced"], 0,
        "one state message a step: {hil}"
    );
    // The estimator, a process of the set, stepped on every one of them.
    let e = json(&out.join("estimator.json"));
    assert_eq!(e["imu_steps"].as_u64(), Some(steps + 1), "{e}");
    assert_eq!(e["unhealthy_steps"], 0, "{e}");
    let pose = &e["sources"]["mocap"];
    let (fused, rejected) = (pose["fused"].as_u64(), pose["rejected"].as_u64());
    assert!(fused >= Some(steps * 9 / 10), "{e}");
    assert_eq!(
        fused.zip(rejected).map(|(f, r)| f + r),
        given["poses"].as_u64(),
        "{e}"
    );
    assert!(
        stderr.contains("peer system 255 component 0 (first heard)"),
        "{stderr}"
    );

    // The estimate the set flew on against RotorPy's truth, state for state (log_every = 2).
    let names = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"];
    let est = [
        "t", "est_px", "est_py", "est_pz", "est_qw", "est_qx", "est_qy", "est_qz",
    ];
    let logged = columns(&out.join("log.csv"), &est);
    let truth = columns(&out.join("truth.csv"), &names);
    // The log's truth is RotorPy's state as its HIL_STATE_QUATERNION says (`hil.state_is_truth`):
    // RotorPy's own, within the message's steps (1e-7 deg, 1.1 cm of latitude; mm of altitude).
    let logged_truth = columns(&out.join("log.csv"), &names);
    let recorded = &json(&out.join("recorder.json"))["topics"]["igc/truth"];
    assert_eq!(recorded["count"].as_u64(), Some(steps + 1), "{recorded}");
    let truth_gap = logged_truth
        .iter()
        .map(|row| {
            let true_row = &truth[(row[0] * 200.0).round() as usize];
            (1..4)
                .map(|a| (row[a] - true_row[a]).abs())
                .fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(
        truth_gap < 0.02,
        "the logged truth is {truth_gap} m off RotorPy's"
    );
    // A row every other state, the final state's not logged (as in `igc sim`): 0 .. 31.99 s.
    assert_eq!(logged.len(), 3200);
    let [mission, land, landed] = from_the_ground_and_back(&out.join("log.csv"));
    let final_z = truth.last().unwrap()[3];
    assert!(final_z.abs() < 0.01, "RotorPy's final altitude {final_z} m");
    let (mut sq_position, mut sq_angle, mut worst_position) = (0.0, 0.0, 0.0f64);
    for row in &logged {
        let k = (row[0] * 200.0).round() as usize;
        let true_row = &truth[k];
        assert!((true_row[0] - row[0]).abs() < 1e-5, "{row:?} {true_row:?}");
        let d2: f64 = (1..4).map(|a| (row[a] - true_row[a]).powi(2)).sum();
        let dot: f64 = (4..8).map(|a| row[a] * true_row[a]).sum();
        let angle = 2.0 * dot.abs().min(1.0).acos();
        sq_position += d2;
        sq_angle += angle * angle;
        worst_position = worst_position.max(d2.sqrt());
    }
    let n = logged.len() as f64;
    let (rms_position, rms_angle_deg) =
        ((sq_position / n).sqrt(), (sq_angle / n).sqrt().to_degrees());
    // The true distance to the curve, from RotorPy's positions (x, y, z, t rows).
    let points = out.join("truth-points.csv");
    let rows: Vec<String> = truth
        .iter()
        .map(|r| format!("{},{},{},{}", r[1], r[2], r[3], r[0]))
        .collect();
    std::fs::write(&points, rows.join("\n") + "\n").unwrap();
    let true_dist = max_true_dist(&sc, &points, land - 10.0, land);
    println!(
        "rotorpy_px4: exit 0, {} states in {wall:.1} s wall (RotorPy {:.1} s), on its sensors \
         through the estimator ({} poses fused, {} rejected); the estimate against RotorPy's \
         truth: position RMS {:.2} mm (worst {:.2} mm), attitude RMS {:.3} deg; mission at \
         {mission:.2} s, landing at {land:.2} s, landed at {landed:.2} s; true max |D| over the \
         last 10 s of the mission {:.1} mm; altitude {:.2}..{:.2} m; response max {:.0} us; the \
         logged truth within {:.1} mm of RotorPy's",
        steps + 1,
        summary["wall_s"].as_f64().unwrap_or(f64::NAN),
        fused.unwrap_or(0),
        rejected.unwrap_or(0),
        rms_position * 1e3,
        worst_position * 1e3,
        rms_angle_deg,
        true_dist * 1e3,
        summary["z_min"].as_f64().unwrap_or(f64::NAN),
        summary["z_max"].as_f64().unwrap_or(f64::NAN),
        hil["response_max_us"].as_f64().unwrap_or(f64::NAN),
        truth_gap * 1e3,
    );
    assert!(rms_position <= 0.05, "position RMS {rms_position} m");
    assert!(rms_angle_deg <= 1.0, "attitude RMS {rms_angle_deg} deg");
    assert!(
        true_dist <= 0.05,
        "true max |D| over {:.2}-{land:.2} s: {true_dist} m",
        land - 10.0
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A peer that speaks as PX4's stock simulators do (`tests/mavsim.py --px4-sim`, as jMAVSim:
/// stamps from the epoch, no state until asked with `MAV_CMD_SET_MESSAGE_INTERVAL`, and that
/// only at the second request, `SYSTEM_TIME` and `HIL_SENSOR` with every state, system 255):
/// the bridge asks until the state comes, takes the first heard ids, flies plant time from 0,
/// counts what it does not use by name, and the run ends normally.
#[test]
fn a_peer_that_speaks_as_px4s_simulators_is_asked_for_its_state_and_flown_from_time_zero() {
    let _one = serial();
    let out = out_dir("px4-sim-protocol");
    let base = std::fs::read_to_string(scenario("paper-simulink-hil")).unwrap();
    let sc = out.join("px4-sim.toml");
    let hil = "[hil]\nstate_source = \"hil_state_quaternion\"\npeer_ids = \"first_heard\"\n";
    let base = base.replacen("duration = ", "duration = 3.0 #", 1);
    std::fs::write(&sc, format!("{base}\n{hil}")).unwrap();
    let port = free_port(false);
    let args = [
        root().join("tests/mavsim.py").display().to_string(),
        "--scenario".into(),
        sc.display().to_string(),
        "--port".into(),
        port.to_string(),
        "--state".into(),
        "hil_state_quaternion".into(),
        "--system-id".into(),
        "255".into(),
        "--px4-sim".into(),
    ];
    let mut peer = Helper::python(&args, &out, "mavsim", "mavsim: listening on");
    let link = format!("tcpout:127.0.0.1:{port}");
    let launch_args = [
        sc.to_str().unwrap(),
        "--plant",
        "hil",
        "--link",
        &link,
        "--no-plots",
    ];
    let mut launch = Launch::start(&launch_args, &out);
    let code = launch.wait(Duration::from_secs(300));
    peer.wait(Duration::from_secs(30));
    let stderr = launch.stderr_text();
    assert_eq!(code, 0, "{stderr}");
    let hil = json(&out.join("hil.json"));
    // 3 s at 1 kHz.
    assert_eq!(hil["states_published"], 3001, "{hil}");
    assert!(
        hil["interval_requests"].as_u64() >= Some(2),
        "asked again: {hil}"
    );
    assert_eq!(hil["time_base_usec"], 1_798_070_400_000_000u64, "{hil}");
    assert_eq!(hil["peer"]["system_id"], 255, "{hil}");
    assert_eq!(hil["peer"]["component_id"], 51, "{hil}");
    assert_eq!(hil["peer"]["ids"], "first_heard", "{hil}");
    assert_eq!(hil["ignored"], 0, "{hil}");
    let unused = &hil["unused_messages"];
    assert!(unused["SYSTEM_TIME"].as_u64() >= Some(3001), "{hil}");
    assert!(unused["HIL_SENSOR"].as_u64() >= Some(3001), "{hil}");
    assert!(unused.get("HIL_STATE_QUATERNION").is_none(), "{hil}");
    let c = &hil["counters"];
    assert!(c["samples_before_first_state"].as_u64() >= Some(1), "{hil}");
    assert!(c["sensor_samples"].as_u64() >= Some(3000), "{hil}");
    let summary = peer.json_line("mavsim: summary ");
    assert_eq!(
        summary["interval_requests"], hil["interval_requests"],
        "{summary}"
    );
    // Plant time from 0: the log starts at 0 and ends at 2.99 s, as `igc sim`'s.
    let t = columns(&out.join("log.csv"), &["t", "dist"]);
    assert_eq!(t[0][0], 0.0);
    assert!((t.last().unwrap()[0] - 2.99).abs() < 1e-9, "{:?}", t.last());
    assert!(
        t.last().unwrap()[1] < 0.6 * t[0][1],
        "approaching the curve on the peer's states: {:?} {:?}",
        t[0],
        t.last()
    );
    // Lockstep on the peer's own stamps: every command was for the state it had sent.
    assert_eq!(summary["commands_used"], 3000, "{summary}");
    assert_eq!(summary["ignored"]["wrong_time"], 0, "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}

/// jMAVSim, PX4's Java simulator, as it ships (its default quadrotor, `-lockstep -r 1000
/// -no-gui`), flies the set from its ground on its sensors: `HIL_SENSOR` steps the estimator,
/// `HIL_GPS` (20 Hz, 200 ms late) corrects it; its `HIL_STATE_QUATERNION`, asked for, is the
/// truth, recorded by the relay between the two (`tests/mavlink_tap.py`). Both sides run to the
/// end, the vehicle arms, waits for the GNSS's fix on the ground, takes off, follows the curve,
/// lands and disarms; the estimate within 5 cm RMS of jMAVSim's truth and the true distance to
/// the curve within 5 cm over the last 10 s of following.
///
/// By hand: no package registry has jMAVSim, so the test command cannot fetch it. Build it from
/// its repository (docs/src/hil.md), then
/// `IGC_JMAVSIM_DIR=DIR cargo test --release -p igc-integration-tests --test px4_sim --
/// --ignored jmavsim --nocapture`, `DIR` holding its compiled classes in `out/` and `lib/`.
#[test]
#[ignore = "needs jMAVSim built by hand (IGC_JMAVSIM_DIR), which no package registry has"]
fn jmavsim_flies_the_set_from_its_ground_on_its_sensors() {
    let _one = serial();
    let dir = PathBuf::from(
        std::env::var_os("IGC_JMAVSIM_DIR")
            .expect("IGC_JMAVSIM_DIR: a jMAVSim checkout with its classes in out/ (see the doc)"),
    );
    let out = out_dir("jmavsim");
    let sc = scenario("jmavsim-quad-x");
    let (sim_port, tap_port) = (free_port(false), free_port(false));
    // In its own directory: it reads its MAVLink schema from `mavlink/message_definitions`
    // there (`exec`: the pid the guard stops is the JVM's).
    let command = format!(
        "cd '{}' && exec java -Djava.awt.headless=true -cp 'out:lib/*' \
         me.drton.jmavsim.Simulator -tcp 127.0.0.1:{sim_port} -lockstep -r 1000 -no-gui",
        dir.display()
    );
    let ready = ("Options parsed", Duration::from_secs(30));
    let sh_args = ["-c".to_string(), command];
    let _jmavsim = Helper::start(Path::new("sh"), &sh_args, &out, "jmavsim", ready.0, ready.1);
    let truth = out.join("truth-points.csv");
    let tap_args = [
        root().join("tests/mavlink_tap.py").display().to_string(),
        "--listen".into(),
        tap_port.to_string(),
        "--to".into(),
        format!("127.0.0.1:{sim_port}"),
        "--home".into(),
        "47.397742,8.545594,488".into(),
        "--alt-as-ned-z-mm".into(),
        "--points".into(),
        truth.display().to_string(),
    ];
    let mut tap = Helper::python(&tap_args, &out, "tap", "mavlink_tap: listening");
    let link = format!("tcpout:127.0.0.1:{tap_port}");
    let args = [
        sc.to_str().unwrap(),
        "--plant",
        "hil",
        "--link",
        &link,
        "--no-plots",
    ];
    let started = Instant::now();
    let mut launch = Launch::start(&args, &out);
    let code = launch.wait(Duration::from_secs(600));
    let wall = started.elapsed().as_secs_f64();
    assert_eq!(code, 0, "{}", launch.stderr_text());
    assert_eq!(
        tap.wait(Duration::from_secs(30)),
        Some(0),
        "{}",
        tap.stderr_text()
    );

    // 48 s at 1 kHz: states 0..=48000, a command for every one but the last.
    let hil = json(&out.join("hil.json"));
    assert_eq!(hil["commands_sent"], 48000, "{hil}");
    assert!(hil["link_lost"].is_null(), "{hil}");
    assert_eq!(hil["peer"]["ids"], "first_heard", "{hil}");
    assert_eq!(
        hil["sensors"]["imu_off_period"], 0,
        "one HIL_SENSOR a step: {hil}"
    );
    let e = json(&out.join("estimator.json"));
    assert_eq!(e["unhealthy_steps"], 0, "{e}");
    let gnss = &e["sources"]["gnss-position"];
    assert_eq!(gnss["rejected"], 0, "{e}");
    assert!(
        gnss["fused"].as_u64() >= Some(700),
        "20 Hz from the fix on: {e}"
    );

    let [mission, land, _] = from_the_ground_and_back(&out.join("log.csv"));

    // The estimate against jMAVSim's truth at the same plant times, over the mission.
    let logged = columns(&out.join("log.csv"), &["t", "px", "py", "pz"]);
    let true_rows = columns(&truth, &["t", "x", "y", "z"]);
    let by_ms: std::collections::HashMap<i64, &Vec<f64>> = true_rows
        .iter()
        .map(|r| ((r[0] * 1e3).round() as i64, r))
        .collect();
    let (mut sq, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    for row in logged.iter().filter(|r| r[0] >= mission && r[0] < land) {
        let Some(t) = by_ms.get(&((row[0] * 1e3).round() as i64)) else {
            continue;
        };
        let d2: f64 = (1..4).map(|a| (row[a] - t[a]).powi(2)).sum();
        sq += d2;
        n += 1;
        worst = worst.max(d2.sqrt());
    }
    assert!(
        n * 10 >= 9 * ((land - mission) * 100.0) as usize,
        "{n} rows with a truth"
    );
    let rms = (sq / n as f64).sqrt();
    let true_dist = max_true_dist(&sc, &truth, land - 10.0, land);
    let final_z = true_rows.last().unwrap()[3];
    println!(
        "jmavsim: exit 0 in {wall:.1} s wall; mission at {mission:.2} s, landing at {land:.2} s; \
         {} fixes fused; the estimate against jMAVSim's truth: position RMS {:.1} mm (worst \
         {:.1} mm); true max |D| over the last 10 s of the mission {:.1} mm; final height {:.3} m",
        gnss["fused"],
        rms * 1e3,
        worst * 1e3,
        true_dist * 1e3,
        final_z
    );
    assert!(final_z.abs() < 0.05, "jMAVSim's final height {final_z} m");
    assert!(rms <= 0.05, "position RMS {rms} m");
    assert!(true_dist <= 0.05, "true max |D| {true_dist} m");
    let _ = std::fs::remove_dir_all(&out);
}
