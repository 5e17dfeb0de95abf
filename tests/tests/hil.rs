//! The MAVLink bridge (`igc-hil`) and the telemetry (`igc-gcs`) against the pymavlink peer
//! `tests/mavsim.py` and a pymavlink ground station. Needs the release binaries
//! (`cargo build --release --bins`) and `pip install -r tests/requirements.txt`.
//!
//! Every process a test starts (the launcher, the peer, the listener) is stopped by the test by
//! its pid, also when it fails (the guards' `Drop`).
//!
//! Tolerances come from the link's precision: ODOMETRY carries float32 (6e-8 relative: 1.2 um
//! at 20 m, 6e-8 rad of attitude, 0.1 um/s at 2 m/s), and the peer integrates its own model (RK4
//! in NED/FRD, body-frame Euler equation) whose round-off differs from the stack's plant. Those
//! differences are of order 1e-6 m, three orders below the core issue's figures (|D| <= 1 mm,
//! speed error <= 1 %, integral states within 5 % of Theorems 1-2), so the bridged flights are held
//! to the same figures, and to the in-process simulation within 1e-4 m.

use igc_integration_tests::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The peer of the scenario file `sc` on a free port with `extra` options.
fn peer_at(sc: &Path, out: &Path, extra: &[&str]) -> (Helper, u16) {
    let port = free_port(false);
    let mut args = vec![
        root().join("tests/mavsim.py").display().to_string(),
        "--scenario".into(),
        sc.display().to_string(),
        "--port".into(),
        port.to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    (
        Helper::python(&args, out, "mavsim", "mavsim: listening on"),
        port,
    )
}

/// Flies `name` through the bridge against the peer; returns the launcher's exit code.
fn fly(
    name: &str,
    out: &Path,
    peer_extra: &[&str],
    launch_extra: &[&str],
) -> (i32, Launch, Helper) {
    fly_at(&scenario(name), out, peer_extra, launch_extra)
}

/// Flies the scenario file `sc` through the bridge against the peer.
fn fly_at(
    sc: &Path,
    out: &Path,
    peer_extra: &[&str],
    launch_extra: &[&str],
) -> (i32, Launch, Helper) {
    let (mut sim, port) = peer_at(sc, out, peer_extra);
    let link = format!("tcpout:127.0.0.1:{port}");
    let mut args = vec![
        sc.display().to_string(),
        "--plant".into(),
        "hil".into(),
        "--link".into(),
        link,
        "--no-plots".into(),
    ];
    args.extend(launch_extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let mut launch = Launch::start(&args, out);
    let code = launch.wait(Duration::from_secs(400));
    // The peer ends when the bridge disconnects.
    sim.wait(Duration::from_secs(15));
    (code, launch, sim)
}

fn sim_summary(name: &str, out: &Path, extra: &[&str]) -> Value {
    sim_summary_at(&scenario(name), out, extra)
}

fn sim_summary_at(sc: &Path, out: &Path, extra: &[&str]) -> Value {
    let status = Command::new(igc())
        .args([
            "sim",
            sc.to_str().unwrap(),
            "--no-plots",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    json(&out.join("summary.json"))
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// `log.csv` as (header, rows of numbers).
fn log(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|x| {
                    if x.is_empty() {
                        f64::INFINITY
                    } else {
                        x.parse().unwrap()
                    }
                })
                .collect()
        })
        .collect();
    (header, rows)
}

fn col(header: &[String], name: &str) -> usize {
    header.iter().position(|h| h == name).unwrap()
}

fn max_position_difference(a: &Path, b: &Path) -> f64 {
    let (ha, ra) = log(a);
    let (hb, rb) = log(b);
    assert_eq!(ra.len(), rb.len());
    let mut worst: f64 = 0.0;
    for c in ["px", "py", "pz"] {
        let (i, j) = (col(&ha, c), col(&hb, c));
        for (x, y) in ra.iter().zip(&rb) {
            worst = worst.max((x[i] - y[j]).abs());
        }
    }
    worst
}

/// The bridged flight (`summary`, `out/log.csv`) against the in-process one (`reference`,
/// `out/sim/log.csv`): the core issue's figures in every window
/// (core/tests/paper_experiments.rs), `max |D|` within 1e-4 m of the in-process flight's (what
/// float32 states explain), and every logged position within `max_position_m` of it. The
/// integral states are judged against Theorems 1-2 where the in-process flight meets them (a
/// run cut before its disturbance has no scale to judge a zero prediction on).
fn assert_flies_as_in_process(summary: &Value, reference: &Value, out: &Path, max_position_m: f64) {
    let windows = summary["windows"].as_array().unwrap();
    let reference = reference["windows"].as_array().unwrap();
    assert_eq!(windows.len(), reference.len());
    assert!(!windows.is_empty());
    for (w, r) in windows.iter().zip(reference) {
        // The core issue's figures (core/tests/paper_experiments.rs)...
        assert!(f(&w["max_dist"]) <= 1e-3, "{w}");
        assert!(f(&w["max_speed_error"]) <= 0.01, "{w}");
        for key in ["z_vi_settled_error", "z_wi_settled_error"] {
            if f(&r[key]) <= 0.05 {
                assert!(f(&w[key]) <= 0.05, "{key}: {w} against {r}");
            }
        }
        // ... and the in-process flight, within what float32 states explain.
        assert!(
            (f(&w["max_dist"]) - f(&r["max_dist"])).abs() <= 1e-4,
            "{w} against {r}"
        );
    }
    let d = max_position_difference(&out.join("log.csv"), &out.join("sim/log.csv"));
    assert!(
        d <= max_position_m,
        "bridged flight {d} m from the in-process one"
    );
}

/// `name`'s file with `extra` TOML appended (a `[hil]` table), written into `out`.
fn scenario_with(name: &str, out: &Path, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    assert!(!text.contains("[hil]"), "{name} has a [hil] table already");
    let path = out.join(format!("{name}.toml"));
    std::fs::create_dir_all(out).unwrap();
    std::fs::write(&path, format!("{text}\n{extra}")).unwrap();
    path
}

/// A realistic airframe in PX4's motor-command convention through the bridge, lockstep,
/// against the peer (which reads the same geometry and convention from the file and inverts
/// PX4's thrust curve on its side): the flight is the in-process one.
fn px4_normalized_flight(name: &str, duration: &str) {
    let _guard = serial();
    let out = out_dir(&format!("hil-px4-{name}"));
    let sc = scenario_with(
        name,
        &out,
        "[hil]\nactuator_output = \"px4_normalized\"\nthrust_model_factor = 0.6\n",
    );
    let t = Instant::now();
    let (code, launch, peer) = fly_at(
        &sc,
        &out,
        &[
            "--clock",
            "lockstep",
            "--state",
            "odometry",
            "--duration",
            duration,
            "--lag-model",
            "held",
        ],
        &["--duration", duration],
    );
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    eprintln!(
        "{name}: bridged flight of {duration} s in {:?}",
        t.elapsed()
    );
    let s = json(&out.join("summary.json"));
    let reference = sim_summary_at(&sc, &out.join("sim"), &["--duration", duration]);
    // The peer's motor lag discretised as the stack's plant does it (`--lag-model held`), so
    // what is left is float32 on the link: 1.2e-4 m at most over 50 s of paper-simulink-quad-x
    // (with the exact lag inside the step the flights part by up to 1.8 cm along the curve).
    assert_flies_as_in_process(&s, &reference, &out, 1e-3);
    let hil = json(&out.join("hil.json"));
    assert_eq!(hil["actuator_output"], "px4_normalized", "{hil}");
    assert_eq!(hil["ignored"].as_u64(), Some(0), "{hil}");
    let summary = peer.json_line("mavsim: summary ");
    assert_eq!(summary["ignored_commands"].as_u64(), Some(0), "{summary}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn px4_normalized_quad_x_through_the_bridge_flies_as_in_process() {
    px4_normalized_flight("paper-simulink-quad-x", "50");
}

#[test]
fn px4_normalized_hexacopter_through_the_bridge_flies_as_in_process() {
    px4_normalized_flight("hex-x", "30");
}

/// Figures of a `HIL_STATE_QUATERNION` flight over the window `[t0, t1)`: the largest `|D|`
/// the stack saw (the log's `dist`, of the state it was given), the largest true `|D|` (the
/// peer's own positions through `igc field`), and the rotor commands' standard deviation
/// (the largest over rotors) around their slow trend, a centred moving average over 1 s
/// (101 rows): the trend is the hover force following the curve's accelerations, what is
/// left the chatter.
fn quantised_flight_figures(out: &Path, sc: &Path, t0: f64, t1: f64) -> (f64, f64, f64) {
    let (h, rows) = log(&out.join("log.csv"));
    let dist = col(&h, "dist");
    let in_window = |t: f64| t >= t0 - 1e-9 && t < t1 - 1e-9;
    let seen = rows
        .iter()
        .filter(|r| in_window(r[0]))
        .map(|r| r[dist])
        .fold(0.0, f64::max);
    let truth = max_true_dist(sc, &out.join("truth.csv"), t0, t1);
    let mut worst_std: f64 = 0.0;
    let mut rotor = 1;
    while let Some(c) = h.iter().position(|x| *x == format!("f{rotor}")) {
        let f_all: Vec<(f64, f64)> = rows.iter().map(|r| (r[0], r[c])).collect();
        let half = 50;
        let mut residuals = Vec::new();
        for i in half..f_all.len().saturating_sub(half) {
            if !in_window(f_all[i].0) {
                continue;
            }
            let trend: f64 =
                f_all[i - half..=i + half].iter().map(|x| x.1).sum::<f64>() / (2 * half + 1) as f64;
            residuals.push(f_all[i].1 - trend);
        }
        assert!(
            residuals.len() > 100,
            "rotor {rotor}: {} rows",
            residuals.len()
        );
        let n = residuals.len() as f64;
        let mean = residuals.iter().sum::<f64>() / n;
        let var = residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n;
        worst_std = worst_std.max(var.sqrt());
        rotor += 1;
    }
    assert!(rotor >= 5, "no rotor columns");
    (seen, truth, worst_std)
}

/// `paper-simulink-quad-x` on `HIL_STATE_QUATERNION` (1e-7 deg positions, cm/s velocities),
/// PX4's motor commands, 50 s, lockstep; `filter` the `hil.state_filter`. The figures of the
/// window 40-50 s (before the push at 50 s).
fn quantised_flight(filter: &str) -> (f64, f64, f64, Value) {
    let _guard = serial();
    let out = out_dir(&format!("hil-hsq-{filter}"));
    // The unfiltered flight chatters past the lost-flight limits: the tilt (120 deg for 0.3 s,
    // at 11.4 s) and, on some bits of the arithmetic, the speed and the floor near its end (48 s).
    // Switched off, so that both flights run their 50 s and are compared.
    let sc = scenario_with(
        "paper-simulink-quad-x",
        &out,
        &format!(
            "[hil]\nactuator_output = \"px4_normalized\"\nthrust_model_factor = 0.6\n\
             state_source = \"hil_state_quaternion\"\nstate_filter = \"{filter}\"\n\
             filter_accelerometer = true\n[failsafe]\ntilt_limit_deg = 180.0\n\
             speed_limit = 1000.0\nfloor_m = -10000.0\n"
        ),
    );
    let truth = out.join("truth.csv");
    let (code, launch, _peer) = fly_at(
        &sc,
        &out,
        &[
            "--clock",
            "lockstep",
            "--state",
            "hil_state_quaternion",
            "--truth",
            truth.to_str().unwrap(),
            "--duration",
            "50",
        ],
        &["--duration", "50"],
    );
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let (seen, true_dist, std) = quantised_flight_figures(&out, &sc, 40.0, 50.0);
    let hil = json(&out.join("hil.json"));
    eprintln!(
        "HIL_STATE_QUATERNION, state_filter = {filter}, 40-50 s: max |D| {:.2} mm as seen, \
         {:.2} mm true; rotor command std {:.3} N; filter {}",
        seen * 1e3,
        true_dist * 1e3,
        std,
        hil["state_filter"]
    );
    let _ = std::fs::remove_dir_all(&out);
    (seen, true_dist, std, hil)
}

#[test]
fn hil_state_quaternion_with_the_kalman_filter_tracks_within_5_mm_without_chatter() {
    let (seen, true_dist, std, hil) = quantised_flight("kalman");
    assert!(true_dist <= 5e-3, "true |D| {true_dist} m");
    assert!(seen <= 5e-3, "|D| as seen {seen} m");
    assert!(std <= 0.1, "rotor command std {std} N");
    let filter = &hil["state_filter"];
    assert_eq!(filter["kind"], "kalman", "{hil}");
    assert!(
        f(&filter["accel_std_m_s2"]) > 0.0,
        "the accelerometer: {hil}"
    );
    // Per ENU axis, rows p, v, a, columns the p, v, a innovations.
    let gains = filter["steady_gain"].as_array().unwrap();
    assert_eq!(gains.len(), 3, "{hil}");
    assert!(gains.iter().all(|k| f(&k[2][2]) > 0.1), "{hil}");
    let latency = &filter["latency"];
    assert!(f(&latency["ramp_lag_ms"]).abs() < 1e-3, "{latency}");
    assert!(f(&latency["delay_1_hz_ms"]).is_finite(), "{latency}");
}

#[test]
fn hil_state_quaternion_without_a_filter_chatters() {
    // Why the filter exists: the same flight on the quantised states as they come.
    let (seen, true_dist, std, hil) = quantised_flight("none");
    assert_eq!(hil["state_filter"]["kind"], "none", "{hil}");
    assert!(std > 0.3, "rotor command std {std} N: expected chatter");
    assert!(seen.max(true_dist) > 5e-3, "|D| {seen} / {true_dist} m");
}

/// The climb away of issue 19 as jMAVSim caused it: its `HIL_STATE_QUATERNION.alt` is its NED z
/// in mm, so the stack reads the vehicle 488 m below home and, flying on that, climbed away at
/// full thrust (the reading falls as the vehicle climbs). A state that looks valid and is wrong:
/// the lost-flight detector declares it at the first outer tick (below the floor, -50 m) and
/// the run exits 1 naming it. The vehicle never climbs; but the land reaction flies on the same
/// state, whose height now rises as the vehicle sinks, and it falls (docs/src/faults.md).
#[test]
fn a_state_source_that_reads_the_vehicle_488_m_low_is_a_lost_flight_at_once() {
    let _guard = serial();
    let out = out_dir("hil-climb-away");
    let sc = scenario_with(
        "paper-simulink-quad-x",
        &out,
        "[hil]\nactuator_output = \"px4_normalized\"\nthrust_model_factor = 0.6\n\
         state_source = \"hil_state_quaternion\"\nstate_filter = \"kalman\"\n\
         filter_accelerometer = true\n",
    );
    let truth = out.join("truth.csv");
    let peer = [
        "--clock",
        "lockstep",
        "--state",
        "hil_state_quaternion",
        "--alt-as-ned-z-mm",
        "--truth",
        truth.to_str().unwrap(),
        "--duration",
        "8",
    ];
    let (code, launch, _peer) = fly_at(&sc, &out, &peer, &["--duration", "8"]);
    let stderr = launch.stderr_text();
    assert_eq!(code, 1, "a lost flight exits 1:\n{stderr}");
    let said = stderr
        .lines()
        .find_map(|l| l.split("lost flight at t = ").nth(1))
        .unwrap_or_else(|| panic!("no lost flight named:\n{stderr}"));
    assert!(said.contains("below-floor (reaction: land)"), "{said}");
    let t_declared: f64 = said.split(' ').next().unwrap().parse().unwrap();
    assert!(t_declared <= 0.01, "declared at {t_declared} s");
    // The truth (ENU x,y,z,t every 10 states): no climb.
    let rows: Vec<[f64; 4]> = std::fs::read_to_string(&truth)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect();
    let (first, last) = (rows[0], rows[rows.len() - 1]);
    let z_top = rows.iter().map(|r| r[2]).fold(f64::MIN, f64::max);
    eprintln!(
        "climb away: declared at {t_declared} s; true z {:.2} m at 0 s, top {z_top:.2} m, \
         {:.2} m at {:.1} s",
        first[2], last[2], last[3]
    );
    assert!(z_top - first[2] < 0.5, "it climbed {} m", z_top - first[2]);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn torque_mode_paper_simulink_through_the_bridge_meets_the_core_figures() {
    let _guard = serial();
    let out = out_dir("hil-simulink");
    let (code, launch, _peer) = fly("paper-simulink-hil", &out, &["--clock", "lockstep"], &[]);
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let s = json(&out.join("summary.json"));
    let reference = sim_summary("paper-simulink-hil", &out.join("sim"), &[]);
    assert_flies_as_in_process(&s, &reference, &out, 2e-2);
    let after = &s["windows"][1];
    assert!(f(&after["z_vi_error"]) <= 0.05, "{after}");
    let hil = json(&out.join("hil.json"));
    assert_eq!(hil["counters"]["states"].as_u64(), Some(100_001), "{hil}");
    assert_eq!(hil["commands_sent"].as_u64(), Some(100_000), "{hil}");
    assert_eq!(hil["ignored"].as_u64(), Some(0), "{hil}");
    assert!(hil["link_lost"].is_null());
}

#[test]
fn rate_mode_paper_obstacles_through_the_bridge_avoids_every_obstacle() {
    let _guard = serial();
    let out = out_dir("hil-obstacles");
    let (code, launch, _peer) = fly("paper-obstacles", &out, &["--clock", "lockstep"], &[]);
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let s = json(&out.join("summary.json"));
    let lambda = f(&s["lambda"]);
    let min = f(&s["min_obs_dist"]);
    assert!(min >= lambda / 2.0, "came within {min} m of a surface");
    let episodes = s["episodes"].as_array().unwrap();
    assert!(episodes.len() >= 3, "{episodes:?}");
    for e in episodes {
        assert!(f(&e["duration"]) <= 15.0, "{e}");
        assert!(f(&e["dist_after"]) < 0.01, "{e}");
        assert!(f(&e["min_obs_dist"]) > 0.9 * lambda, "{e}");
    }
    assert!(f(&s["laps"]) >= 1.0, "{s}");
    sim_summary("paper-obstacles", &out.join("sim"), &[]);
    let d = max_position_difference(&out.join("log.csv"), &out.join("sim/log.csv"));
    assert!(d <= 2e-2, "bridged flight {d} m from the in-process one");
    let hil = json(&out.join("hil.json"));
    assert_eq!(hil["ignored"].as_u64(), Some(0), "{hil}");
}

#[test]
fn telemetry_received_by_a_ground_station_matches_the_log() {
    let _guard = serial();
    let out = out_dir("hil-telemetry");
    let port = free_port(true);
    // A ground station: pymavlink listening on UDP, one JSON line per message.
    let listener = r#"
import json, os, sys, time
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
m = mavutil.mavlink_connection("udpin:127.0.0.1:" + sys.argv[1], dialect="common")
print("ready", flush=True)
end = time.time() + float(sys.argv[2])
while time.time() < end:
    msg = m.recv_match(blocking=True, timeout=0.2)
    if msg is None or msg.get_type() == "BAD_DATA":
        continue
    d = msg.to_dict()
    d["sysid"] = msg.get_srcSystem()
    print("msg " + json.dumps(d), flush=True)
"#;
    let mut gs = Helper::python(
        &["-c".into(), listener.into(), port.to_string(), "30".into()],
        &out,
        "gcs-listener",
        "ready",
    );
    let to = format!("udpout:127.0.0.1:{port}");
    let sc = scenario("paper-simulink");
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--duration",
            "60",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(120));
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    std::thread::sleep(Duration::from_millis(300));
    gs.stop();
    let text = gs.stdout_text();
    let msgs: Vec<Value> = text
        .lines()
        .filter_map(|l| l.strip_prefix("msg "))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let of = |t: &str| -> Vec<&Value> { msgs.iter().filter(|m| m["mavpackettype"] == t).collect() };
    assert!(!of("HEARTBEAT").is_empty(), "no heartbeat:\n{text}");
    let positions = of("LOCAL_POSITION_NED");
    let attitudes = of("ATTITUDE_QUATERNION");
    assert!(positions.len() >= 5, "{} positions", positions.len());
    assert!(!of("POSITION_TARGET_LOCAL_NED").is_empty());
    // The final state (t = 60 s) has no log row: nothing is computed from it.
    let positions: Vec<&Value> = positions
        .into_iter()
        .filter(|m| m["time_boot_ms"].as_u64() < Some(60_000))
        .collect();
    let attitudes: Vec<&Value> = attitudes
        .into_iter()
        .filter(|m| m["time_boot_ms"].as_u64() < Some(60_000))
        .collect();
    let (h, rows) = log(&out.join("log.csv"));
    let row_at = |ms: u64| -> &Vec<f64> {
        rows.iter()
            .find(|r| (r[0] * 1e3).round() as u64 == ms)
            .unwrap_or_else(|| panic!("no log row at {ms} ms"))
    };
    let (px, py, pz) = (col(&h, "px"), col(&h, "py"), col(&h, "pz"));
    for p in &positions {
        let r = row_at(p["time_boot_ms"].as_u64().unwrap());
        // NED -> ENU, written out here independently of igc_mavlink::hil.
        let enu = [f(&p["y"]), f(&p["x"]), -f(&p["z"])];
        for (i, c) in [px, py, pz].into_iter().enumerate() {
            assert!(
                (enu[i] - r[c]).abs() <= 1e-5 * r[c].abs().max(1.0),
                "{p} against {r:?}"
            );
        }
    }
    let q = ["qw", "qx", "qy", "qz"].map(|c| col(&h, c));
    let s = std::f64::consts::FRAC_1_SQRT_2;
    for a in &attitudes {
        let r = row_at(a["time_boot_ms"].as_u64().unwrap());
        let m = [f(&a["q1"]), f(&a["q2"]), f(&a["q3"]), f(&a["q4"])];
        // q_enu_flu = q_T^-1 m q_B^-1 with q_T = (0, s, s, 0), q_B = (0, 1, 0, 0); both are half
        // turns, so (up to sign) q_T m q_B.
        let mul = |a: [f64; 4], b: [f64; 4]| {
            [
                a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
            ]
        };
        let enu = mul(mul([0.0, s, s, 0.0], m), [0.0, 1.0, 0.0, 0.0]);
        let dot: f64 = (0..4).map(|i| enu[i] * r[q[i]]).sum();
        assert!(dot.abs() > 1.0 - 1e-6, "{a} against {r:?} (dot {dot})");
    }
}

#[test]
fn a_silent_link_is_reported_within_its_budget_and_the_stack_fails_safe() {
    let _guard = serial();
    let out = out_dir("hil-link-loss");
    let (code, launch, _peer) = fly(
        "paper-simulink-hil",
        &out,
        &["--stop-answering-at", "5"],
        &["--duration", "20"],
    );
    let err = launch.stderr_text();
    assert_ne!(code, 0, "a lost link must fail the run:\n{err}");
    assert!(err.contains("hil: link lost:"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    let hil = json(&out.join("hil.json"));
    let lost = &hil["link_lost"];
    // Budget 500 ms (hil.link_timeout_ms) plus one 10 ms wait slice and scheduling.
    assert!(f(&lost["detected_after_ms"]) <= 600.0, "{hil}");
    assert!(f(&lost["detected_after_ms"]) >= 500.0, "{hil}");
    let t_lost = f(&lost["t"]);
    assert!((t_lost - 5.0).abs() < 0.01, "{hil}");
    assert!(lost["republished"].as_u64().unwrap() > 100, "{hil}");
    // The log up to the loss is intact: every row, in order, finite, no failsafe; after it
    // the rows carry LINK_LOST.
    let (h, rows) = log(&out.join("log.csv"));
    let fs = col(&h, "failsafe");
    let before: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] < t_lost - 1e-9).collect();
    assert_eq!(before.len(), 500, "rows before the loss");
    for (i, r) in before.iter().enumerate() {
        assert!(
            (r[0] - i as f64 * 0.01).abs() < 1e-6,
            "row {i}: t = {}",
            r[0]
        );
        assert!(r[..14].iter().all(|x| x.is_finite()), "row {i}");
        assert_eq!(r[fs], 0.0, "row {i}");
    }
    let after: Vec<&Vec<f64>> = rows.iter().filter(|r| r[0] > t_lost + 0.02).collect();
    assert!(!after.is_empty(), "no row after the loss");
    assert!(
        after.iter().all(|r| r[fs] as u64 & 64 != 0),
        "rows after the loss without LINK_LOST"
    );
}

#[test]
fn malformed_truncated_foreign_and_reordered_messages_are_ignored_and_counted() {
    let _guard = serial();
    let out = out_dir("hil-faults");
    let (code, launch, peer) = fly(
        "paper-simulink-hil",
        &out,
        // The peer places its faults at 20, 40, 60, 80 % of its own duration.
        &["--inject-faults", "--state", "odometry", "--duration", "10"],
        &["--duration", "10"],
    );
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let injected = peer.json_line("mavsim: injected ");
    let c = json(&out.join("hil.json"))["counters"].clone();
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or(0);
    assert!(n(&injected, "points") >= 4, "{injected}");
    assert_eq!(n(&c, "wrong_system"), n(&injected, "wrong_system"), "{c}");
    assert_eq!(
        n(&c, "out_of_order"),
        n(&injected, "out_of_order") + n(&injected, "duplicate"),
        "{c} {injected}"
    );
    assert_eq!(n(&c, "invalid_values"), n(&injected, "nan"), "{c}");
    assert!(
        n(&c, "bad_frames") >= n(&injected, "truncated") + n(&injected, "bad_crc"),
        "{c} {injected}"
    );
    assert!(n(&c, "garbage_bytes") > 0);
    assert_eq!(n(&c, "states"), 10_001, "{c}");
    // The flight is unaffected: the same as the in-process one.
    sim_summary(
        "paper-simulink-hil",
        &out.join("sim"),
        &["--duration", "10"],
    );
    let d = max_position_difference(&out.join("log.csv"), &out.join("sim/log.csv"));
    assert!(d <= 1e-4, "faults moved the flight by {d} m");
}

#[test]
fn free_running_over_the_link_flies_in_real_time() {
    // The peer on its own clock (as a real vehicle or an external simulator runs), the set in
    // real time: states as they come, each command sent at once. A Python peer on this noisy
    // VM runs some steps late (it counts them), so the checks are what real time can promise:
    // the run ends cleanly, nearly every state is answered, and the flight converges.
    let _guard = serial();
    let out = out_dir("hil-free-running");
    let (code, launch, _peer) = fly(
        "paper-simulink-hil",
        &out,
        &["--clock", "realtime", "--duration", "10"],
        &["--clock", "realtime", "--duration", "10"],
    );
    let err = launch.stderr_text();
    assert_eq!(code, 0, "{err}");
    assert!(
        !err.contains("link lost"),
        "the peer ending the flight is not a loss:\n{err}"
    );
    let hil = json(&out.join("hil.json"));
    let end = hil["end"].as_str().unwrap_or_default();
    assert!(
        end.contains("a normal end") || end.contains("final state"),
        "{hil}"
    );
    assert!(hil["link_lost"].is_null(), "{hil}");
    let states = hil["states_published"].as_u64().unwrap();
    let commands = hil["commands_sent"].as_u64().unwrap();
    assert!(states >= 9_900, "{hil}");
    assert!(commands as f64 >= 0.95 * states as f64, "{hil}");
    let (h, rows) = log(&out.join("log.csv"));
    let dist = col(&h, "dist");
    let last = rows.last().expect("rows");
    assert!(
        last[dist] < 0.05,
        "converged in real time: |D| = {}",
        last[dist]
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn torque_mode_without_rotors_is_a_clear_error() {
    let _guard = serial();
    let out = out_dir("hil-no-rotors");
    let (code, launch, _peer) = fly("paper-simulink", &out, &[], &["--duration", "1"]);
    assert_ne!(code, 0);
    let err = launch.stderr_text();
    assert!(err.contains("`vehicle.rotors`"), "{err}");
}

#[test]
fn a_link_that_never_connects_is_named_as_such() {
    // Found trying the stack: with nothing listening, the run ended on `guidance: no state
    // within the input timeout`, not on the link that never connected.
    let _guard = serial();
    let out = out_dir("hil-never-connected");
    let text = std::fs::read_to_string(scenario("paper-simulink-hil")).unwrap();
    let sc = out.join("never.toml");
    std::fs::write(&sc, format!("{text}\n[hil]\nconnect_timeout_s = 1\n")).unwrap();
    let link = format!("tcpout:127.0.0.1:{}", free_port(false));
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--plant",
            "hil",
            "--link",
            &link,
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(30));
    let err = launch.stderr_text();
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!("link `{link}` never connected")),
        "{err}"
    );
    assert!(err.contains("connect timeout 1.0 s"), "{err}");
    assert!(!err.contains("input timeout"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn ground_station_clients_get_an_answer_to_every_request() {
    let _guard = serial();
    let out = out_dir("gcs-clients");
    let port = free_port(true);
    // MAVSDK and pymavlink behind a relay that writes both directions to a tlog.
    let mut clients = Helper::python(
        &[
            root().join("tests/gcs_clients.py").display().to_string(),
            "--port".into(),
            port.to_string(),
            "--out".into(),
            out.display().to_string(),
            "--seconds".into(),
            "25".into(),
        ],
        &out,
        "gcs-clients",
        "ready",
    );
    let to = format!("udpout:127.0.0.1:{port}");
    // On its sensors (RTK GNSS, IMU, baro, mag): the estimator's status and odometry too.
    let sc = scenario("paper-simulink-quad-x-rtk");
    let mut launch = Launch::start_in_own_group(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "45",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = clients.wait(Duration::from_secs(90));
    assert_eq!(
        code,
        Some(0),
        "clients failed:\n{}\n{}",
        clients.stdout_text(),
        clients.stderr_text()
    );
    let r = clients.json_line("clients: ");
    // The clients are done: the flight may end.
    launch.interrupt();
    launch.wait(Duration::from_secs(30));
    let sc_text = std::fs::read_to_string(&sc).unwrap();
    let gain = |key: &str| -> f64 {
        let line = sc_text
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{key} ")))
            .unwrap_or_else(|| panic!("{key} not in the scenario"));
        line.split('=').nth(1).unwrap().trim().parse().unwrap()
    };
    // MAVSDK: version, parameters, in air, home, health, mode.
    let sdk = &r["mavsdk"];
    assert!(sdk["timeouts"].is_null(), "MAVSDK waited in vain: {sdk}");
    let version: Vec<u64> = env!("CARGO_PKG_VERSION")
        .split('.')
        .map(|p| p.parse().unwrap())
        .collect();
    assert_eq!(sdk["version"], serde_json::json!(version), "{sdk}");
    let params = sdk["params"].as_object().expect("parameters");
    for key in ["v_r", "k_g", "k_p", "k_vi", "k_v", "k_o", "k_wi", "k_w"] {
        let v = params[key].as_f64().unwrap();
        assert_eq!(v, gain(key) as f32 as f64, "{key}: {sdk}");
    }
    for key in ["lambda", "d_in", "d_in0"] {
        assert!(params.contains_key(key), "{key}: {sdk}");
    }
    assert_eq!(sdk["k_v"].as_f64(), Some(gain("k_v") as f32 as f64));
    assert_eq!(sdk["in_air"], true, "{sdk}");
    assert_eq!(sdk["flight_mode"], "OFFBOARD", "{sdk}");
    let home = sdk["home"].as_array().expect("home");
    assert!(
        (home[0].as_f64().unwrap() - 47.397742).abs() < 1e-6,
        "{sdk}"
    );
    assert!((home[1].as_f64().unwrap() - 8.545594).abs() < 1e-6, "{sdk}");
    assert!((home[2].as_f64().unwrap() - 488.0).abs() < 1e-3, "{sdk}");
    let health = &sdk["health"];
    for key in [
        "is_global_position_ok",
        "is_local_position_ok",
        "is_home_position_ok",
    ] {
        assert_eq!(health[key], true, "{key}: {sdk}");
    }
    // A live change: accepted, read back, in the log from a state between the request and
    // the answer (plant times of the telemetry around them in the tlog).
    assert_eq!(sdk["set_k_v"], "accepted", "{sdk}");
    assert_eq!(sdk["k_v_after"].as_f64(), Some(6.0), "{sdk}");
    let changes = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let row: Vec<&str> = changes
        .lines()
        .find(|l| l.contains(",k_v,6,") && l.contains("ground-station,applied"))
        .unwrap_or_else(|| panic!("no k_v change in params.csv:\n{changes}"))
        .split(',')
        .collect();
    let in_force_from: f64 = row[0].parse().unwrap();
    assert_eq!(row[4].parse::<f64>().unwrap(), gain("k_v"), "{changes}");
    let set = r["audit"]["param_sets"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "k_v" && s["value"] == 6.0)
        .unwrap_or_else(|| panic!("no PARAM_SET k_v in the tlog: {}", r["audit"]));
    let sent = set["sent_t"].as_f64().expect("telemetry before the set");
    let after = set["after_answer_t"]
        .as_f64()
        .expect("telemetry after the answer");
    // Telemetry times are whole ms, and telemetry shows only log rows: the first state sent
    // after the answer may be the log row just before the change came into force.
    let log_row = 0.010; // the default rates: a row every 10 plant steps of 1 ms
    assert!(
        sent <= in_force_from && in_force_from <= after + log_row + 1e-3,
        "in force from {in_force_from} s; sent at {sent} s, answered by {after} s: {set}"
    );
    // A value the scenario's rules refuse: refused, the reason told, nothing changed.
    assert!(
        sdk["set_v_r"].as_str().unwrap().starts_with("refused"),
        "{sdk}"
    );
    assert_eq!(sdk["v_r_after"].as_f64(), Some(gain("v_r")), "{sdk}");
    let texts = r["audit"]["statustexts"].as_array().unwrap();
    assert!(
        texts.iter().any(|t| t
            .as_str()
            .unwrap()
            .starts_with("v_r refused: must be positive")),
        "{texts:?}"
    );
    assert!(!changes.contains(",v_r,"), "{changes}");
    // pymavlink (MAVProxy's mode names): the parameter list and the mode.
    let pm = &r["pymavlink"];
    assert_eq!(pm["autopilot"], 12, "MAV_AUTOPILOT_PX4: {pm}");
    assert_eq!(
        pm["param_count"].as_u64(),
        Some(params.len() as u64),
        "{pm}"
    );
    assert_eq!(
        pm["params"].as_object().unwrap().len(),
        params.len(),
        "{pm}"
    );
    assert!(
        pm["modes"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m == "OFFBOARD"),
        "{pm}"
    );
    assert_eq!(pm["mission_count"], 0, "{pm}");
    assert_eq!(pm["request_message_ack"], 0, "ACCEPTED: {pm}");
    assert!(pm["flight_sw_version"].as_u64().unwrap() > 0, "{pm}");
    assert_eq!(
        pm["home"],
        serde_json::json!([473977420, 85455940, 488000]),
        "{pm}"
    );
    assert_eq!(pm["arm_ack"], 3, "UNSUPPORTED: {pm}");
    assert_eq!(pm["timesync"], true, "{pm}");
    // FTP: seq 8, NAK (129) of OpenFileRO (4), FileNotFound (10).
    let ftp: Vec<u64> = pm["ftp"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!((ftp[0], ftp[3], ftp[5], ftp[6]), (8, 129, 4, 10), "{pm}");
    assert_eq!(pm["igc_mode"], 0, "following: {pm}");
    // The estimator, as PX4 reports EKF2's: a solution in every axis, its test ratios passing,
    // RTK's centimetres; its odometry in LOCAL_NED / BODY_FRD with the variances on the
    // covariance's diagonal (the rates' unknown), read by pymavlink and by MAVSDK.
    let es = &pm["estimator_status"];
    let solution = 1 | 2 | 4 | 8 | 16 | 32; // attitude, velocity, position horizontal and vertical
    assert_eq!(es["flags"].as_u64().unwrap() & solution, solution, "{es}");
    assert_eq!(
        es["flags"].as_u64().unwrap() & 1024,
        0,
        "no GPS glitch: {es}"
    );
    for r in es["ratios"].as_array().unwrap() {
        assert!((0.0..1.0).contains(&r.as_f64().unwrap()), "{es}");
    }
    let accuracy = es["pos_horiz_accuracy"].as_f64().unwrap();
    assert!(accuracy > 0.0 && accuracy < 0.05, "{es}");
    let odo = &pm["odometry"];
    assert_eq!(
        (
            &odo["frame_id"],
            &odo["child_frame_id"],
            &odo["estimator_type"]
        ),
        (
            &serde_json::json!(1),
            &serde_json::json!(12),
            &serde_json::json!(8)
        ),
        "LOCAL_NED, BODY_FRD, AUTOPILOT: {odo}"
    );
    let diagonal = odo["pose_covariance_diagonal"].as_array().unwrap();
    for v in diagonal {
        let v = v.as_f64().expect("finite variances");
        assert!(v > 0.0 && v < 1e-2, "{odo}");
    }
    let sdk_odo = &sdk["odometry"];
    let q: Vec<f64> = sdk_odo["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (q.iter().map(|c| c * c).sum::<f64>() - 1.0).abs() < 1e-5,
        "{sdk_odo}"
    );
    let cov = sdk_odo["pose_covariance"].as_array().unwrap();
    assert!(
        cov[0].as_f64().is_some_and(|v| v > 0.0 && v < 1e-2),
        "MAVSDK's pose covariance: {sdk_odo}"
    );
    // In real time too, the recorder joined every truth with its state: no row lost.
    let rec = json(&out.join("recorder.json"));
    let truth = &rec["topics"]["igc/truth"];
    assert!(truth["count"].as_u64().unwrap() > 1000, "{truth}");
    assert_eq!(truth["missing"], 0, "{truth}");
    assert_eq!(rec["rows_lost"], 0, "{rec}");
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    assert!(
        log.lines().next().unwrap().ends_with("est_qz"),
        "the estimate's columns"
    );
    // Every request either client made of the vehicle was answered.
    let audit = &r["audit"];
    assert!(audit["requests"].as_u64().unwrap() >= 10, "{audit}");
    assert_eq!(
        audit["unanswered"].as_array().unwrap().len(),
        0,
        "unanswered requests: {audit}"
    );
}

/// One realtime flight with `tests/gcs_gate.py` as the ground stations: its `gate:` report and
/// the telemetry's `gcs.json`. With `key`, the key file (mode 0600) is named in a copy of the
/// scenario (`[gcs] signing_key`, relative to the copy's folder).
fn gate_flight(name: &str, key: Option<&str>, attack: Option<&str>) -> (Value, Value, String) {
    use std::os::unix::fs::PermissionsExt;
    let out = out_dir(name);
    let port = free_port(true);
    let mut sc = scenario("paper-simulink");
    let mut py_args = vec![
        root().join("tests/gcs_gate.py").display().to_string(),
        "--port".into(),
        port.to_string(),
    ];
    if let Some(passphrase) = key {
        // Beside the scenario, not in `--out` (where the launch keeps its copy of it).
        let dir = out.join("scenario");
        std::fs::create_dir_all(&dir).unwrap();
        let key_file = dir.join("gcs.key");
        std::fs::write(&key_file, format!("{passphrase}\n")).unwrap();
        std::fs::set_permissions(&key_file, std::fs::Permissions::from_mode(0o600)).unwrap();
        let text = std::fs::read_to_string(&sc).unwrap();
        sc = dir.join("signed.toml");
        std::fs::write(&sc, format!("{text}\n[gcs]\nsigning_key = \"gcs.key\"\n")).unwrap();
        py_args.extend(["--key".into(), key_file.display().to_string()]);
    }
    if let Some(a) = attack {
        py_args.extend(["--attack".into(), a.into()]);
    }
    let mut gate = Helper::python(&py_args, &out, "gcs-gate", "ready");
    let to = format!("udpout:127.0.0.1:{port}");
    let mut launch = Launch::start_in_own_group(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "40",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = gate.wait(Duration::from_secs(60));
    assert_eq!(
        code,
        Some(0),
        "ground stations failed:\n{}\n{}\n{}",
        gate.stdout_text(),
        gate.stderr_text(),
        launch.stderr_text()
    );
    let r = gate.json_line("gate: ");
    launch.interrupt();
    launch.wait(Duration::from_secs(30));
    let gcs = json(&out.join("gcs.json"));
    let err = launch.stderr_text();
    assert!(err.contains("gcs: changes from 255/any"), "{err}");
    let changes = std::fs::read_to_string(out.join("params.csv")).unwrap();
    (r, gcs, changes)
}

/// The one change the authorised ground station made (`tests/gcs_gate.py`: k_v 8) is the only
/// one in the log; what was refused (99) changed nothing.
fn only_the_authorised_change_is_in_the_log(changes: &str) {
    let rows: Vec<&str> = changes.lines().skip(1).collect();
    assert_eq!(rows.len(), 1, "{changes}");
    let f: Vec<&str> = rows[0].split(',').collect();
    assert_eq!(
        (f[2], f[3], f[5], f[6]),
        ("k_v", "8", "ground-station", "applied"),
        "{changes}"
    );
}

fn k_v_of_the_scenario() -> f64 {
    let sc = igc::scenario::Scenario::from_file(&scenario("paper-simulink")).unwrap();
    sc.gains.k_v as f32 as f64
}

/// The gate's reasons in a step's STATUSTEXTs.
fn refused_for(step: &Value, reason: &str) -> bool {
    step["texts"]
        .as_array()
        .unwrap()
        .iter()
        .any(|t| t.as_str().unwrap().contains(&format!("refused: {reason}")))
}

#[test]
fn only_the_ground_station_changes_the_vehicle_on_an_unsigned_link() {
    let _guard = serial();
    let (r, gcs, changes) = gate_flight("gcs-gate-unsigned", None, None);
    only_the_authorised_change_is_in_the_log(&changes);
    let k_v = k_v_of_the_scenario();
    // Another system id: the unchanged value and the reason; the command DENIED (2).
    let s = &r["intruder_set"];
    assert_eq!(s["param_value"].as_f64(), Some(k_v), "{r}");
    assert!(refused_for(s, "not GCS sysid 255"), "{r}");
    assert_eq!(r["intruder_arm"]["ack"], 2, "DENIED: {r}");
    assert!(refused_for(&r["intruder_arm"], "not GCS sysid 255"), "{r}");
    // The ground station passes the gate (the endpoint takes no arming: UNSUPPORTED, 3).
    assert!(r["gcs_set"]["param_value"].is_number(), "{r}");
    assert!(r["gcs_set"]["texts"].as_array().unwrap().is_empty(), "{r}");
    assert_eq!(r["gcs_arm"]["ack"], 3, "{r}");
    // Applied: the new value answered.
    assert_eq!(r["gcs_set"]["param_value"].as_f64(), Some(8.0), "{r}");
    // Its ids from another address: the value in force (the ground station's) answered.
    assert_eq!(r["spoofer_set"]["param_value"].as_f64(), Some(8.0), "{r}");
    assert!(refused_for(&r["spoofer_set"], "not the GCS address"), "{r}");
    assert_eq!(r["spoofer_arm"]["ack"], 2, "DENIED: {r}");
    // Counted per reason; nothing signed.
    let g = &gcs["gate"];
    assert_eq!(
        (
            g["changes"].as_u64(),
            g["authorised"].as_u64(),
            g["refused_system"].as_u64(),
            g["refused_address"].as_u64()
        ),
        (Some(6), Some(2), Some(2), Some(2)),
        "{gcs}"
    );
    assert_eq!(gcs["gcs"]["signing"], false, "{gcs}");
    assert!(gcs["gcs"]["bound_address"].is_string(), "{gcs}");
    assert_eq!(r["vehicle"]["signed"], 0, "{r}");
    assert!(r["vehicle"]["frames"].as_u64().unwrap() > 10, "{r}");
}

#[test]
fn with_signing_only_fresh_signed_changes_pass_and_readers_still_read() {
    let _guard = serial();
    let (r, gcs, changes) = gate_flight(
        "gcs-gate-signed",
        Some("correct horse battery staple"),
        None,
    );
    only_the_authorised_change_is_in_the_log(&changes);
    let k_v = k_v_of_the_scenario();
    // Before the signed change the scenario's value is in force, after it the new one.
    for (step, reason, in_force) in [
        ("unsigned", "unsigned", k_v),
        ("wrong_key", "bad signature", k_v),
        ("replay", "replayed", 8.0),
        ("intruder", "not GCS sysid 255", 8.0),
    ] {
        assert_eq!(
            r[step]["param_value"].as_f64(),
            Some(in_force),
            "{step}: {r}"
        );
        assert!(refused_for(&r[step], reason), "{step}: {r}");
    }
    // The correctly signed set passes the gate (no refusal) and is applied.
    assert_eq!(r["signed"]["param_value"].as_f64(), Some(8.0), "{r}");
    assert!(r["signed"]["texts"].as_array().unwrap().is_empty(), "{r}");
    // A reader without the key reads a parameter and the (signed) telemetry.
    assert_eq!(r["reader"]["param_value"].as_f64(), Some(8.0), "{r}");
    assert!(r["reader"]["heartbeats_read"].as_u64().unwrap() >= 1, "{r}");
    let g = &gcs["gate"];
    for (key, n) in [
        ("refused_unsigned", 1),
        ("refused_bad_signature", 1),
        ("refused_replayed", 1),
        ("refused_system", 1),
        ("authorised", 1),
    ] {
        assert_eq!(g[key].as_u64(), Some(n), "{key}: {gcs}");
    }
    assert_eq!(gcs["gcs"]["signing"], true, "{gcs}");
    // Everything the vehicle sent was signed, and pymavlink accepts every signature.
    let v = &r["vehicle"];
    let frames = v["frames"].as_u64().unwrap();
    assert!(frames > 10, "{r}");
    assert_eq!(v["signed"].as_u64(), Some(frames), "{r}");
    assert_eq!(v["keyed_good"].as_u64(), Some(frames), "{r}");
    assert_eq!(v["keyed_rejected"], 0, "{r}");
}

/// The `ground-station,applied` rows of `params.csv`: `(name, value)`.
fn applied_changes(changes: &str) -> Vec<(String, String)> {
    changes
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[5] == "ground-station" && f[6] == "applied")
        .map(|f| (f[2].to_string(), f[3].to_string()))
        .collect()
}

/// Issue 20, item 1: a PARAM_SET with the ground station's ids cut before its last byte (the
/// checksum's high byte 0xFD) from another address, then the ground station's first heartbeat.
/// Every datagram is parsed on its own, so the heartbeat does not complete the forged frame:
/// nothing is applied, the cut frame is counted, and the heartbeat binds the ground station,
/// whose own change then passes.
#[test]
fn a_frame_cut_by_one_sender_is_never_completed_by_the_next_senders_datagram() {
    let _guard = serial();
    let (r, gcs, changes) = gate_flight("gcs-stitch", None, Some("stitch"));
    assert!(
        r["after_forgery"]["param_value"].is_null(),
        "the forged value came back: {r}"
    );
    assert_eq!(r["gcs_set"]["param_value"].as_f64(), Some(8.0), "{r}");
    assert_eq!(
        applied_changes(&changes),
        vec![("k_v".to_string(), "8".to_string())],
        "{changes}"
    );
    assert_eq!(gcs["gcs"]["bound_address"], r["gcs_address"], "{gcs} {r}");
    let link = &gcs["link"];
    assert!(link["unfinished_frames"].as_u64() >= Some(1), "{gcs}");
    assert_eq!(gcs["gate"]["authorised"].as_u64(), Some(1), "{gcs}");
}

/// Issue 20, item 2: with signing on, a frame flagged signed without its 13 signature bytes
/// from a sender without the key, then the ground station's signed PARAM_SET, twice: both
/// sets are applied and answered (the bogus frame never takes its signature from them).
#[test]
fn a_frame_flagged_signed_without_its_signature_costs_the_ground_station_nothing() {
    let _guard = serial();
    let (r, gcs, changes) = gate_flight(
        "gcs-borrow",
        Some("correct horse battery staple"),
        Some("borrow"),
    );
    assert_eq!(r["first"]["param_value"].as_f64(), Some(8.0), "{r}");
    assert_eq!(r["second"]["param_value"].as_f64(), Some(7.0), "{r}");
    assert_eq!(
        applied_changes(&changes),
        vec![
            ("k_v".to_string(), "8".to_string()),
            ("k_v".to_string(), "7".to_string())
        ],
        "{changes}"
    );
    let g = &gcs["gate"];
    assert_eq!(g["authorised"].as_u64(), Some(2), "{gcs}");
    assert!(
        gcs["link"]["unfinished_frames"].as_u64() >= Some(2),
        "{gcs}"
    );
}

/// Issue 20, items 6 and 7, as a ground station sends them (pymavlink): a byte-wise INT32 set of
/// a REAL32 parameter and a set of type 0 are refused with the unchanged value and a text
/// naming why (PX4's rule); a value of 1e-30 is announced in %g notation and a refused -1 keeps
/// its value in the text, every text ASCII within STATUSTEXT's 50 bytes; `PARAM_EXT_*` are
/// answered. Only the valid change reaches `params.csv`.
#[test]
fn parameter_types_are_honoured_and_every_text_carries_its_value() {
    let _guard = serial();
    let (r, gcs, changes) = gate_flight("gcs-types", None, Some("types"));
    let k_v0 = k_v_of_the_scenario();
    let texts = |step: &str| -> Vec<String> {
        r[step]["texts"]
            .as_array()
            .unwrap_or_else(|| panic!("{step}: {r}"))
            .iter()
            .map(|t| t.as_str().unwrap().to_string())
            .collect()
    };
    for step in ["int32", "type0"] {
        assert_eq!(r[step]["param_value"].as_f64(), Some(k_v0), "{step}: {r}");
        assert!(
            texts(step).iter().any(|t| t.starts_with("k_v refused")),
            "{step}: {r}"
        );
    }
    assert!(texts("int32").iter().any(|t| t.contains("INT32")), "{r}");
    let tiny = r["tiny"]["param_value"]
        .as_f64()
        .unwrap_or_else(|| panic!("{r}"));
    assert!((tiny / 1e-30 - 1.0).abs() < 1e-6, "{r}");
    assert!(texts("tiny").iter().any(|t| t.contains("1e-30")), "{r}");
    assert!(
        texts("negative")
            .iter()
            .any(|t| t.starts_with("v_r refused") && t.contains("-1")),
        "{r}"
    );
    for step in ["int32", "type0", "tiny", "negative", "ext_set"] {
        for t in texts(step) {
            assert!(t.len() <= 50 && t.is_ascii(), "{step}: {t:?}");
        }
    }
    // MAV_PARAM_EXT_TYPE_REAL32 = 9; PARAM_ACK_VALUE_UNSUPPORTED = 1.
    assert_eq!(r["ext_read"]["param_type"].as_u64(), Some(9), "{r}");
    assert_eq!(r["ext_set"]["param_result"].as_u64(), Some(1), "{r}");
    let applied = applied_changes(&changes);
    assert_eq!(applied.len(), 1, "{changes}");
    assert_eq!(applied[0].0, "jacobian_step_t", "{changes}");
    assert!(
        gcs["endpoint"]["param_ext_requests"].as_u64() >= Some(2),
        "{gcs}"
    );
}

#[test]
fn a_signing_key_others_can_read_is_refused_by_name_and_mode() {
    use std::os::unix::fs::PermissionsExt;
    let out = out_dir("gcs-key-mode");
    let key = out.join("open.key");
    std::fs::write(&key, "hello\n").unwrap();
    std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o644)).unwrap();
    let o = Command::new(bin("igc-gcs"))
        .arg("--scenario")
        .arg(scenario("paper-simulink"))
        .args(["--run", "keymode", "--signing-key"])
        .arg(&key)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&key.display().to_string()) && err.contains("mode 0644"),
        "{err}"
    );
    // A launch whose scenario names it refuses before anything starts.
    let text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let sc = out.join("open.toml");
    std::fs::write(&sc, format!("{text}\n[gcs]\nsigning_key = \"open.key\"\n")).unwrap();
    let run = out.join("run");
    let started = Instant::now();
    let o = Command::new(igc())
        .arg("launch")
        .arg(&sc)
        .args(["--telemetry", "udpout:127.0.0.1:9", "--no-plots", "--out"])
        .arg(&run)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&key.display().to_string()) && err.contains("mode 0644"),
        "{err}"
    );
    assert!(!run.join("log.csv").exists(), "nothing started: {err}");
    assert!(started.elapsed() < Duration::from_secs(10), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

/// MAVProxy itself (the PyPI package, non-interactive): it fetches the parameter list (the FTP
/// path refused, then `PARAM_REQUEST_LIST`), saves the scenario's values, and names the mode.
#[test]
fn mavproxy_fetches_the_parameter_list_and_shows_the_mode_name() {
    let _guard = serial();
    let out = out_dir("gcs-mavproxy");
    let port = free_port(true);
    let mavproxy = Helper::python(
        &[
            "-u".into(),
            "-m".into(),
            "MAVProxy.mavproxy".into(),
            format!("--master=udpin:127.0.0.1:{port}"),
            "--non-interactive".into(),
            "--cmd=param fetch".into(),
            format!("--state-basedir={}", out.display()),
            format!("--logfile={}", out.join("mavproxy.tlog").display()),
        ],
        &out,
        "mavproxy",
        "Waiting for heartbeat",
    );
    let sc = scenario("paper-simulink");
    let mut launch = Launch::start_in_own_group(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "20",
            "--telemetry",
            &format!("udpout:127.0.0.1:{port}"),
            "--no-plots",
        ],
        &out,
    );
    let expected: Vec<(&str, f32)> =
        igc::tuning::ParamSet::from_scenario(&igc::scenario::Scenario::from_file(&sc).unwrap())
            .iter()
            .map(|(p, v)| (p.name(), v as f32))
            .collect();
    let want = format!("Received {} parameters", expected.len());
    let t = Instant::now();
    while !(mavproxy.stdout_text().contains(&want)
        && mavproxy.stdout_text().contains("Mode OFFBOARD"))
    {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "MAVProxy did not get there:\n{}\n{}",
            mavproxy.stdout_text(),
            mavproxy.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    launch.interrupt();
    launch.wait(Duration::from_secs(30));
    drop(mavproxy); // stopped by pid
                    // The values MAVProxy saved are the scenario's, float32.
    let saved = std::fs::read_to_string(out.join("mav.parm")).unwrap();
    for &(name, value) in &expected {
        let line = saved
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("{name} not in mav.parm:\n{saved}"));
        let got: f32 = line.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(
            (got - value).abs() <= 1e-6 * value.abs().max(1.0),
            "{name}: {got} against {value}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// The PARAM_SETs a second each phase of the flood sends (issue 20, item 3).
const FLOOD_RATE: f64 = 30_000.0;

/// One 13 s real-time flight of `paper-simulink` with `tests/gcs_flood.py` at `rate` (0: the
/// same flight without a flood): the output directory and the flooder's report.
fn flood_flight(name: &str, rate: f64) -> (PathBuf, Value) {
    let out = out_dir(name);
    let port = free_port(true);
    let mut flooder = Helper::python(
        &[
            root().join("tests/gcs_flood.py").display().to_string(),
            "--port".into(),
            port.to_string(),
            "--rate".into(),
            rate.to_string(),
            "--seconds".into(),
            "5".into(),
        ],
        &out,
        "gcs-flood",
        "ready",
    );
    let to = format!("udpout:127.0.0.1:{port}");
    let sc = scenario("paper-simulink");
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "13",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = flooder.wait(Duration::from_secs(40));
    assert_eq!(
        code,
        Some(0),
        "flooder failed:\n{}\n{}\n{}",
        flooder.stdout_text(),
        flooder.stderr_text(),
        launch.stderr_text()
    );
    let report = flooder.json_line("flood: ");
    let code = launch.wait(Duration::from_secs(60));
    let err = launch.stderr_text();
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("gcs: limits: "), "{err}");
    (out, report)
}

/// `p99_us` of `process`'s wake-ups (`OUT/latency.json`).
fn wake_p99_us(out: &Path, process: &str) -> f64 {
    let lat = json(&out.join("latency.json"));
    lat[process]["wake"]["p99_us"]
        .as_f64()
        .unwrap_or_else(|| panic!("no {process}.wake.p99_us in {lat}"))
}

/// No control process engaged a failsafe, but at the start (the first field can come late on a
/// loaded VM, before any flood: the vehicle's first heartbeat starts it) or for the inner
/// loop's state watchdog through one of this VM's own stalls (at most 0.2 s, as
/// `tests/tests/observers.rs` allows: the runs without a flood show them too).
fn no_control_failsafe(out: &Path) {
    for p in ["plant", "guidance", "outer", "inner"] {
        let f = json(&out.join("failsafe").join(format!("{p}.json")));
        for e in f["episodes"].as_array().unwrap() {
            let start = e["t_start"].as_f64().unwrap();
            let length = e["t_end"].as_f64().unwrap_or(f64::INFINITY) - start;
            let at_start = start == 0.0 && length <= 0.2;
            let vm_stall = at_start || p == "inner" && e["cause"] == "state-stale" && length <= 0.2;
            assert!(vm_stall, "{p}: {e}");
            eprintln!("{p}: at the start or a stall of the VM: {e}");
        }
    }
}

/// Issue 20, item 3: 30 000 PARAM_SETs a second for 5 s from another system's address, then 5 s
/// from the ground station's own address. The reader drops what is over a sender's budget
/// before parsing it, the rest is held to the sender's budget of changes, so only a handful a
/// second reach the plant; the plant's and the inner loop's wake-up p99 stay within 2x of the
/// same flight without the flood (plus 20 us of this VM's noise; measured beside it, once more
/// when beyond), and no control failsafe engages.
#[test]
fn a_parameter_flood_from_any_sender_moves_no_control_loop() {
    let _guard = serial();
    let (base_out, _) = flood_flight("gcs-flood-base", 0.0);
    let base = [
        wake_p99_us(&base_out, "plant"),
        wake_p99_us(&base_out, "inner"),
    ];
    let (out, report) = flood_flight("gcs-flood", FLOOD_RATE);
    eprintln!("flood: {report}");
    for phase in ["unauthorised", "authorised"] {
        let rate = report[phase]["rate"].as_f64().unwrap();
        assert!(
            rate >= 0.95 * FLOOD_RATE,
            "the flooder reached {rate:.0}/s {phase}: {report}"
        );
    }
    let flooded = [wake_p99_us(&out, "plant"), wake_p99_us(&out, "inner")];
    let close = |base: [f64; 2]| (0..2).all(|i| flooded[i] <= 2.0 * base[i] + 20.0);
    eprintln!("wake p99 (plant, inner): {flooded:?} us with the flood, {base:?} us without");
    if !close(base) {
        let (again, _) = flood_flight("gcs-flood-base-after", 0.0);
        let after = [wake_p99_us(&again, "plant"), wake_p99_us(&again, "inner")];
        eprintln!("without the flood, after: {after:?} us");
        assert!(
            close(after),
            "wake p99 (plant, inner) {flooded:?} us with the flood, {base:?} and {after:?} us without"
        );
        let _ = std::fs::remove_dir_all(&again);
    }
    no_control_failsafe(&out);
    // The flood was dropped, and counted: before parsing, or over the senders' change budget.
    let gcs = json(&out.join("gcs.json"));
    let lim = &gcs["limits"];
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k}: {gcs}"));
    let adm = &lim["admission"];
    let dropped_early = n(adm, "dropped_sender_budget")
        + n(adm, "dropped_others_budget")
        + n(adm, "dropped_queue_full");
    let sent: u64 = ["unauthorised", "authorised"]
        .iter()
        .map(|p| report[*p]["sent"].as_u64().unwrap())
        .sum();
    let dropped_changes = n(&lim["dropped"], "dropped_changes");
    assert!(
        dropped_early + dropped_changes >= sent * 9 / 10,
        "{dropped_early} dropped before parsing and {dropped_changes} over budget of {sent}: {gcs}"
    );
    // What reached the plant: the ground station's, within its budget (the defaults of
    // `[gcs]`: 20 at once, 5 a second, over the 13 s flight).
    let changes = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let applied = applied_changes(&changes).len();
    assert!(
        (1..=20 + 5 * 13).contains(&applied),
        "{applied} applied: {gcs}"
    );
    // Item 4 on the shipped budgets: every change that reached the plant is recorded.
    let rec = json(&out.join("recorder.json"));
    let p = &rec["params"];
    assert_eq!(
        (p["lost"].as_u64(), p["revisions_lost"].as_u64()),
        (Some(0), Some(0)),
        "{rec}"
    );
    assert_eq!(rec["complete"], true, "{rec}");
    assert_eq!(n(&gcs["gate"], "refused_address"), 0, "{gcs}");
    assert_eq!(gcs["gcs"]["bound_address"], report["station"], "{gcs}");
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&base_out);
}

/// The rows of `params.csv` as (seq, rev, value, status, request_id).
fn param_rows(text: &str) -> Vec<(u64, u32, f64, String, u64)> {
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,rev,name,value,previous,source,status,request_id,seq")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[8].parse().unwrap(),
                f[1].parse().unwrap(),
                f[3].parse().unwrap(),
                f[6].to_string(),
                f[7].parse().unwrap(),
            )
        })
        .collect()
}

/// Issue 20, items 4 and 8: thousands of changes from the authorised ground station, its budgets
/// raised in `[gcs]` so that the plant, the recorder and `igc-gcs` carry them all (with the
/// default budget of 5 a second the flood test above shows the drops): every applied revision
/// is in `params.csv` and `/params`, every answer is a value in force, the counters count what
/// happened.
#[test]
fn a_burst_of_parameter_sets_is_recorded_whole_and_every_answer_is_what_is_in_force() {
    let _guard = serial();
    let out = out_dir("gcs-burst");
    let sc = scenario_with(
        "paper-simulink",
        &out,
        "[gcs]\nchanges_per_s = 1e6\nchanges_burst = 1e6\ndatagrams_per_s = 1e6\n",
    );
    let port = free_port(true);
    let mut burst = Helper::python(
        &[
            root().join("tests/gcs_burst.py").display().to_string(),
            "--port".into(),
            port.to_string(),
            "--sets".into(),
            "2000".into(),
            "--seconds".into(),
            "15".into(),
        ],
        &out,
        "gcs-burst",
        "ready",
    );
    let to = format!("udpout:127.0.0.1:{port}");
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "12",
            "--telemetry",
            &to,
            "--no-plots",
        ],
        &out,
    );
    let code = burst.wait(Duration::from_secs(40));
    assert_eq!(
        code,
        Some(0),
        "the ground station failed:\n{}\n{}\n{}",
        burst.stdout_text(),
        burst.stderr_text(),
        launch.stderr_text()
    );
    let r = burst.json_line("burst: ");
    let code = launch.wait(Duration::from_secs(40));
    let err = launch.stderr_text();
    assert_eq!(code, 0, "{err}");
    // The window's sets were all answered: the burst's too (applied or refused busy).
    assert_eq!(r["window_answers"], r["window_sets"], "{err}");
    assert_eq!(r["window_sets"], 2000);

    // params.csv: every change numbered without a gap, every applied revision once, in order.
    let csv = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let rows = param_rows(&csv);
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.0, i as u64, "seq of row {}: {row:?}", i + 2);
    }
    let applied: Vec<&(u64, u32, f64, String, u64)> =
        rows.iter().filter(|r| r.3 == "applied").collect();
    for (i, row) in applied.iter().enumerate() {
        assert_eq!(
            row.1,
            i as u32 + 1,
            "revision of an applied change: {row:?}"
        );
    }
    assert!(applied.len() > 2000, "{} applied", applied.len());
    let rec = json(&out.join("recorder.json"));
    let p = &rec["params"];
    assert_eq!(p["changes"].as_u64(), Some(rows.len() as u64), "{p}");
    assert_eq!(
        (p["lost"].as_u64(), p["revisions_lost"].as_u64()),
        (Some(0), Some(0)),
        "{p}"
    );
    assert_eq!(rec["complete"], true, "{rec}");
    // /params in run.mcap: the same changes, numbered the same.
    let m = read_mcap(&out.join("run.mcap"), false).unwrap_or_else(|e| panic!("read_mcap.py: {e}"));
    let ch = &m["/params"];
    assert_eq!(ch["count"].as_u64(), Some(rows.len() as u64), "{m}");
    assert_eq!(
        (ch["first"].as_u64(), ch["last"].as_u64()),
        (Some(0), Some(rows.len() as u64 - 1)),
        "{m}"
    );

    // Every PARAM_VALUE the station got is a value in force, in the order they were in force
    // (the values are all different: each names its revision); every applied one was told.
    // Compared as float32, what PARAM_VALUE carries (serde_json's float parsing may be an ulp
    // off in f64).
    let k_v0 = k_v_of_the_scenario() as f32;
    let mut in_force: Vec<f32> = vec![k_v0];
    in_force.extend(applied.iter().map(|r| r.2 as f32));
    let rev_of = |v: f32| in_force.iter().position(|&x| x == v);
    let values: Vec<f32> = r["values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap() as f32)
        .collect();
    let mut newest = 0;
    for v in &values {
        let rev = rev_of(*v).unwrap_or_else(|| panic!("k_v = {v} was never in force"));
        assert!(
            rev >= newest,
            "k_v = {v} (revision {rev}) told after revision {newest}"
        );
        newest = rev;
    }
    for (rev, v) in in_force.iter().enumerate().skip(1) {
        assert!(values.contains(v), "revision {rev} (k_v = {v}) never told");
    }
    let texts: Vec<&str> = r["texts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap())
        .collect();
    assert!(
        !texts
            .iter()
            .any(|t| t.contains("not in force after") || t.contains("lost")),
        "{texts:?}"
    );
    for t in &texts {
        assert!(t.len() <= 50 && t.is_ascii(), "{t:?}");
    }

    // gcs.json counts what happened: every request answered; what it says it sent, less what
    // the answer budget withheld (the burst's busy refusals, answered at once), is what the
    // station received.
    let gcs = json(&out.join("gcs.json"));
    let c = &gcs["endpoint"];
    let withheld = &gcs["limits"]["dropped"]["withheld"];
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k}: {gcs}"));
    assert_eq!(c["requests"], c["answered"], "{c}");
    assert_eq!(c["param_sets"].as_u64(), Some(applied.len() as u64), "{c}");
    let busy = texts.iter().filter(|t| t.contains("busy")).count() as u64;
    assert_eq!(
        n(c, "param_sets_busy"),
        busy + n(withheld, "statustext"),
        "{gcs}"
    );
    assert_eq!(
        n(c, "requests"),
        applied.len() as u64 + n(c, "param_sets_busy"),
        "every set was applied or refused busy: {c}"
    );
    for zero in [
        "param_sets_timed_out",
        "param_sets_answer_lost",
        "param_changes_lost",
    ] {
        assert_eq!(c[zero], 0, "{zero}: {c}");
    }
    assert_eq!(
        c["param_changes_seen"].as_u64(),
        Some(rows.len() as u64),
        "{c}"
    );
    for (kind, received) in [("param_value", values.len()), ("statustext", texts.len())] {
        assert_eq!(
            n(&c["answers"], kind) - n(withheld, kind),
            received as u64,
            "{kind}: {gcs}"
        );
    }
    assert_eq!(c["announcements"]["total"], 0, "{c}");
    let _ = std::fs::remove_dir_all(&out);
}
