//! Launches the real process set (separate OS processes over iceoryx2) and checks it against
//! the in-process simulation. Needs the release binaries: `cargo build --release --bins`.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails (the
//! guard's `Drop`); the launcher's children also get SIGTERM if the launcher dies.

use igc_integration_tests::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn sim_log(name: &str, out: &Path, extra: &[&str]) -> Vec<u8> {
    sim_log_at(&scenario(name), out, extra)
}

fn sim_log_at(path: &Path, out: &Path, extra: &[&str]) -> Vec<u8> {
    let status = Command::new(igc())
        .args([
            "sim",
            path.to_str().unwrap(),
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
    std::fs::read(out.join("log.csv")).unwrap()
}

fn mcap_counts(path: &Path) -> Value {
    read_mcap(path, false).unwrap_or_else(|e| panic!("read_mcap.py: {e}"))
}

fn lockstep_matches_sim(name: &str, steps: u64, divider: u64) {
    let out = out_dir(&format!("lockstep-{name}"));
    lockstep_matches_sim_at(&scenario(name), &out, steps, divider);
}

/// [`lockstep_matches_sim`] of the scenario file at `path`, in `out`.
fn lockstep_matches_sim_at(path: &Path, out: &Path, steps: u64, divider: u64) {
    let out = out.to_path_buf();
    let mut launch = Launch::start(
        &[path.to_str().unwrap(), "--clock", "lockstep", "--no-plots"],
        &out,
    );
    let code = launch.wait(Duration::from_secs(300));
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let expected = sim_log_at(path, &out.join("sim"), &[]);
    let got = std::fs::read(out.join("log.csv")).unwrap();
    assert!(got.len() > 1000);
    assert!(
        got == expected,
        "the recorder's log.csv differs from the in-process sim's"
    );
    // Without [sensors], no estimator: the five.
    let processes = &json(&out.join("launch.json"))["processes"];
    let names: Vec<&String> = processes.as_object().unwrap().keys().collect();
    assert_eq!(
        names,
        ["guidance", "inner", "outer", "plant", "recorder"],
        "{processes}"
    );
    // The parameter changes, at the same states.
    let params = |dir: &Path| std::fs::read_to_string(dir.join("params.csv")).unwrap();
    assert_eq!(params(&out), params(&out.join("sim")), "params.csv");
    // Sequence numbers contiguous on every topic: none dropped, none duplicated.
    let rec = json(&out.join("recorder.json"));
    let counts = [
        ("igc/state", steps + 1),
        ("igc/field", steps / divider),
        ("igc/setpoint", steps / divider),
        ("igc/actuator", steps),
    ];
    for (topic, n) in counts {
        let t = &rec["topics"][topic];
        assert_eq!(t["count"].as_u64(), Some(n), "{topic}: {t}");
        assert_eq!(t["missing"].as_u64(), Some(0), "{topic}: {t}");
        assert_eq!(
            t["duplicates_or_reordered"].as_u64(),
            Some(0),
            "{topic}: {t}"
        );
        assert_eq!(t["first"].as_u64(), Some(0));
        assert_eq!(t["last"].as_u64(), Some(n - 1));
    }
    // The MCAP file, read by the `mcap` Python package: one channel per topic, every sample.
    let mcap = mcap_counts(&out.join("run.mcap"));
    for (topic, n) in counts {
        assert_eq!(
            mcap[topic]["count"].as_u64(),
            Some(n),
            "{topic} in MCAP: {mcap}"
        );
        assert_eq!(mcap[topic]["encoding"].as_str(), Some("json"));
    }
    // A summary is left in --out.
    assert!(out.join("summary.json").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn lockstep_paper_simulink_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("paper-simulink", 100_000, 10);
}

#[test]
fn lockstep_paper_obstacles_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("paper-obstacles", 84_000, 10);
}

/// Six rotors through the process set: the plant's allocator, the eight-wide rotor arrays of
/// the samples and the recorder's columns for this vehicle (`f5`, `f6`, `sat`) log what the
/// in-process sim logs, bit for bit.
#[test]
fn lockstep_hex_x_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("hex-x", 60_000, 10);
    let sc = igc::scenario::Scenario::from_file(&scenario("hex-x")).unwrap();
    let header = igc::log::Layout::from_scenario(&sc).header();
    assert_eq!(&header[header.len() - 3..], &["f5", "f6", "sat"]);
}

/// Parameters changed in flight by the scenario's script: every process retunes at the state
/// the change is in force from, so the set still logs what `igc sim` logs, bit for bit, and
/// `params.csv` names the same changes at the same plant times.
#[test]
fn lockstep_with_scripted_parameter_changes_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("paper-simulink-retuned", 60_000, 10);
}

/// Model mismatch (`[plant]`), Dryden gusts through the drag and a sine torque: the plant
/// process flies its own vehicle in the same seeded wind, so the set still logs what `igc sim`
/// logs, bit for bit.
#[test]
fn lockstep_with_mismatch_gusts_and_a_sine_torque_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("paper-simulink-gusts", 100_000, 10);
}

/// From the ground and back (`[flight]`): the flight sequence in the outer process, its phase on
/// the setpoints, the inner process idling the motors while disarmed, the `phase` column.
#[test]
fn lockstep_from_the_ground_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    lockstep_matches_sim("paper-simulink-quad-x-ground", 90_000, 10);
}

/// Commands over the live-parameter path (`[[param]]` with `command`): arm, take-off, a refused
/// disarm in the air (`refused` in `params.csv`: the plant's slot checks it against the phase
/// its commands carry), land; every process sees each at the same state, so the set logs what
/// `igc sim` logs, bit for bit, and it ends landed and disarmed.
#[test]
fn lockstep_with_scripted_flight_commands_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    let out = out_dir("lockstep-flight-commands");
    let text = std::fs::read_to_string(scenario("paper-simulink-quad-x-ground")).unwrap();
    let mut text = text
        .replace("duration = 90.0", "duration = 45.0")
        .replace("land_at = 60.0 ", "auto_takeoff = false\n# land_at = 60.0 ");
    for (at, code) in [(1.0, 1.0), (2.0, 2.0), (10.0, 5.0), (20.0, 3.0)] {
        text.push_str(&format!(
            "\n[[param]]\nat = {at:?}\nname = \"command\"\nvalue = {code:?}\n"
        ));
    }
    let path = out.join("commanded.toml");
    std::fs::write(&path, text).unwrap();
    // What was flown (the set flew the same, bit for bit): the commands did what they say.
    let sc = igc::scenario::Scenario::from_file(&path).unwrap();
    let mut sim = igc::sim::Simulation::from_scenario(&sc).quiet();
    let mut last = None;
    sim.run(|r| last = Some(*r));
    let phases: Vec<_> = sim.outer.flight().unwrap().history().to_vec();
    let last = last.unwrap();
    assert_eq!(last.phase, igc::flight::Phase::Landed.code(), "{phases:?}");
    assert_eq!(last.p[2], -12.0, "on the ground");
    // The disarm in the air is `refused` in `igc sim`'s `params.csv` (so in the set's, the same
    // bytes), the rest applied.
    let status: Vec<u8> = sim.param_changes.iter().map(|m| m.status).collect();
    use igc::tuning::status::{APPLIED, REFUSED};
    assert_eq!(status, [APPLIED, APPLIED, REFUSED, APPLIED]);
    let set = out.join("set");
    std::fs::create_dir_all(&set).unwrap();
    lockstep_matches_sim_at(&path, &set, 45_000, 10);
    let _ = std::fs::remove_dir_all(&out);
}

/// On its sensors (`[sensors]`): the plant's slot sends what its sensors read to the estimator's
/// own process (`igc-estimator`, a sixth), the loops fly its estimate, and the recorder logs the
/// plant's truth (`igc/truth`) with the estimate in the `est_*` columns, bit for bit what
/// `igc sim` logs: motion capture, RTK and standard GNSS (delayed fixes, barometer,
/// magnetometer).
#[test]
fn lockstep_on_the_estimator_is_bit_identical_to_the_in_process_sim() {
    let _serial = serial();
    // Motion capture for 30 s (its MCAP file read too: the Python reader takes a while), RTK and
    // GNSS for the whole 100 s.
    for (name, duration) in [
        ("paper-simulink-quad-x-mocap", "30"),
        ("paper-simulink-quad-x-rtk", "100"),
        ("paper-simulink-quad-x-gnss", "100"),
    ] {
        let out = out_dir(&format!("lockstep-{name}"));
        let mut launch = Launch::start(
            &[
                scenario(name).to_str().unwrap(),
                "--clock",
                "lockstep",
                "--duration",
                duration,
                "--no-plots",
            ],
            &out,
        );
        let code = launch.wait(Duration::from_secs(300));
        assert_eq!(code, 0, "{name}: launch failed:\n{}", launch.stderr_text());
        let processes = &json(&out.join("launch.json"))["processes"];
        let pid = |p: &str| processes[p]["pids"][0].as_u64();
        assert!(
            pid("estimator").is_some() && pid("estimator") != pid("plant"),
            "{name}: the estimator is a process of its own: {processes}"
        );
        let expected = sim_log(name, &out.join("sim"), &["--duration", duration]);
        let got = std::fs::read(out.join("log.csv")).unwrap();
        assert!(got == expected, "{name}: log.csv differs from igc sim's");
        let states = duration.parse::<u64>().unwrap() * 1000 + 1;
        let truth = &json(&out.join("recorder.json"))["topics"]["igc/truth"];
        assert_eq!(truth["count"].as_u64(), Some(states), "{name}: {truth}");
        assert_eq!(truth["missing"].as_u64(), Some(0), "{name}: {truth}");
        if duration == "30" {
            // Both in the MCAP file (read by the `mcap` package): the estimate on `igc/state`,
            // the truth on `igc/truth`.
            let mcap = mcap_counts(&out.join("run.mcap"));
            for topic in ["igc/state", "igc/truth"] {
                assert_eq!(
                    mcap[topic]["count"].as_u64(),
                    Some(states),
                    "{topic}: {mcap}"
                );
            }
        }
        // The estimate is not the truth: the set flew on the sensors.
        let rows = igc::log::read_csv_from(&got[..]).unwrap();
        let worst = rows
            .iter()
            .map(|r| {
                (0..3)
                    .map(|i| (r.est_p[i] - r.p[i]).abs())
                    .fold(0.0, f64::max)
            })
            .fold(0.0, f64::max);
        println!("{name}: set == igc sim, {states} truths, worst estimate error {worst:.4} m");
        assert!(
            worst > 1e-4 && worst < 3.0,
            "{name}: worst |est_p - p| = {worst} m"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
}

/// The changes of a retuned run are in `run.mcap` too (`/params`, at the plant time they are
/// in force from), as `params.csv` has them.
#[test]
fn scripted_parameter_changes_are_in_the_mcap_file_at_their_plant_times() {
    let _serial = serial();
    let out = out_dir("retuned-mcap");
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink-retuned").to_str().unwrap(),
            "--duration",
            "31",
            "--no-plots",
        ],
        &out,
    );
    assert_eq!(
        launch.wait(Duration::from_secs(120)),
        0,
        "{}",
        launch.stderr_text()
    );
    let csv = std::fs::read_to_string(out.join("params.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "v_r at 20 s, k_v at 30 s:\n{csv}");
    let mcap = mcap_counts(&out.join("run.mcap"));
    assert_eq!(mcap["/params"]["count"].as_u64(), Some(2), "{mcap}");
    assert_eq!(mcap["/params"]["first"].as_u64(), Some(0), "{mcap}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn free_running_set_samples_at_1_khz_and_100_hz() {
    let _serial = serial();
    let out = out_dir("realtime");
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "5",
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(60));
    assert_eq!(code, 0, "launch failed:\n{}", launch.stderr_text());
    let rec = json(&out.join("recorder.json"));
    for (topic, hz, count) in [
        ("igc/state", 1000.0, 5001.0),
        ("igc/actuator", 1000.0, 5000.0),
        ("igc/field", 100.0, 500.0),
        ("igc/setpoint", 100.0, 500.0),
    ] {
        let t = &rec["topics"][topic];
        let rate = t["rate_hz"].as_f64().unwrap();
        let n = t["count"].as_f64().unwrap();
        assert!(
            (rate - hz).abs() <= 0.01 * hz,
            "{topic}: {rate} Hz, expected {hz}: {t}"
        );
        assert!(
            (n - count).abs() <= 0.01 * count,
            "{topic}: {n} samples, expected {count}: {t}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn launch_reports_a_killed_process_leaves_nothing_behind_and_relaunches_at_once() {
    let _serial = serial();
    let out = out_dir("kill");
    let run_id = format!("t{}", std::process::id());
    let sc = scenario("paper-simulink");
    let args = [
        sc.to_str().unwrap(),
        "--clock",
        "realtime",
        "--duration",
        "30",
        "--no-plots",
        "--run-id",
        run_id.as_str(),
    ];
    let mut launch = Launch::start(&args, &out);
    // Wait until the set runs, then kill -9 the outer loop.
    let t = Instant::now();
    while !launch.stderr_text().contains("starting the clock") {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "{}",
            launch.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(500));
    let (_, outer) = launch
        .children()
        .into_iter()
        .find(|(n, _)| n == "outer")
        .expect("outer pid");
    // SAFETY: the pid of the outer process this test started.
    unsafe { libc::kill(outer, libc::SIGKILL) };
    let code = launch.wait(Duration::from_secs(30));
    let text = launch.stderr_text();
    assert_ne!(code, 0, "{text}");
    assert!(
        text.contains("outer") && text.contains("signal 9"),
        "the report names the dead process:\n{text}"
    );
    assert!(!text.contains("left behind"), "{text}");
    for (name, pid) in launch.children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    drop(launch);
    // The same run id again, at once: the dead node's resources were cleaned up.
    let out2 = out_dir("kill-again");
    let mut again = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--duration",
            "2",
            "--no-plots",
            "--run-id",
            run_id.as_str(),
        ],
        &out2,
    );
    let code = again.wait(Duration::from_secs(60));
    assert_eq!(code, 0, "second launch:\n{}", again.stderr_text());
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&out2);
}

#[test]
fn two_runs_on_one_machine_do_not_see_each_other() {
    let _serial = serial();
    let (a, b) = (out_dir("iso-a"), out_dir("iso-b"));
    let mut la = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--duration",
            "20",
            "--no-plots",
        ],
        &a,
    );
    let mut lb = Launch::start(
        &[
            scenario("paper-obstacles").to_str().unwrap(),
            "--duration",
            "20",
            "--no-plots",
        ],
        &b,
    );
    assert_eq!(la.wait(Duration::from_secs(120)), 0, "{}", la.stderr_text());
    assert_eq!(lb.wait(Duration::from_secs(120)), 0, "{}", lb.stderr_text());
    for (out, name) in [(&a, "paper-simulink"), (&b, "paper-obstacles")] {
        let expected = sim_log(name, &out.join("sim"), &["--duration", "20"]);
        assert!(
            std::fs::read(out.join("log.csv")).unwrap() == expected,
            "{name} differs"
        );
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

fn realtime_run(
    name: &str,
    extra: &[&str],
    env: &[(&str, &str)],
    wrapper: Option<&[&str]>,
) -> (PathBuf, String) {
    let out = out_dir(name);
    let stderr = out.join("launch.stderr");
    let mut cmd = match wrapper {
        Some(w) => {
            let mut c = Command::new(w[0]);
            c.args(&w[1..]).arg(igc());
            c
        }
        None => Command::new(igc()),
    };
    cmd.arg("launch")
        .arg(scenario("paper-simulink"))
        .args(["--clock", "realtime", "--no-plots", "--out"])
        .arg(&out)
        .args(extra)
        .envs(env.iter().copied())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).unwrap());
    let mut launch = Launch {
        child: cmd.spawn().unwrap(),
        stderr,
    };
    let code = launch.wait(Duration::from_secs(60));
    let text = launch.stderr_text();
    assert_eq!(code, 0, "{text}");
    (out, text)
}

#[test]
fn a_3_s_real_time_run_writes_histograms_with_the_expected_counts() {
    let _serial = serial();
    let (out, text) = realtime_run("rt-hist", &["--duration", "3"], &[], None);
    assert!(
        text.contains("p99.9 us"),
        "the launcher prints the table:\n{text}"
    );
    let lat = json(&out.join("latency.json"));
    let rec = json(&out.join("recorder.json"));
    let count = |p: &str, m: &str| {
        lat[p][m]["count"]
            .as_u64()
            .unwrap_or_else(|| panic!("{p}.{m} in {lat}"))
    };
    let samples = |t: &str| rec["topics"][t]["count"].as_u64().unwrap();
    // One wake-up and one step per plant period; one inner step per command; one outer step per
    // setpoint; one guidance step per field.
    assert_eq!(count("plant", "wake"), 3000);
    assert_eq!(count("plant", "compute"), 3000);
    // The inner loop also sends the safe command when no state comes for its budget (this
    // VM stalls now and then): those are commands without a step.
    let state_stale = rec["topics"]["igc/actuator"]["failsafe"]["state-stale"]
        .as_u64()
        .unwrap_or(0);
    assert_eq!(
        count("inner", "compute"),
        samples("igc/actuator") - state_stale
    );
    assert_eq!(
        count("plant", "sensor_to_actuator"),
        samples("igc/actuator")
    );
    assert_eq!(count("outer", "compute"), samples("igc/setpoint"));
    assert_eq!(count("guidance", "compute"), samples("igc/field"));
    for p in ["plant", "guidance", "outer", "inner"] {
        for m in ["wake", "compute", "input_age"] {
            let s = &lat[p][m];
            for k in ["p50_us", "p90_us", "p99_us", "p999_us", "max_us", "misses"] {
                assert!(s[k].is_number(), "{p}.{m}.{k} in {s}");
            }
            let hlog = std::fs::read_to_string(out.join(format!("latency/{p}.{m}.hlog"))).unwrap();
            assert!(hlog.contains("#[StartTime:"), "{hlog}");
            // One interval line: start, length, max, then the base64 histogram.
            let intervals = hlog
                .lines()
                .filter(|l| l.chars().next().is_some_and(|c| c.is_ascii_digit()))
                .count();
            assert_eq!(intervals, 1, "{hlog}");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// A scripted freeze in real time is a real stall of the node for the freeze's length (no
/// output, no heartbeat), and no longer: a 60 ms freeze of the inner loop idles the motors
/// through the plant's command watchdog (20 ms) for the rest of the 60 ms.
#[test]
fn a_real_time_freeze_of_the_inner_loop_stalls_it_for_the_freeze_only() {
    let _serial = serial();
    let out = out_dir("rt-freeze");
    let text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let (t0, t1) = (1.0, 1.06);
    let sc = out.join("freeze.toml");
    std::fs::write(
        &sc,
        format!(
            "{text}\n[[fault]]\nkind = \"freeze\"\nnode = \"inner\"\nt_start = {t0:?}\nt_end = {t1:?}\n"
        ),
    )
    .unwrap();
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "3",
            "--no-plots",
        ],
        &out,
    );
    let code = launch.wait(Duration::from_secs(60));
    assert_eq!(code, 0, "{}", launch.stderr_text());
    let plant = json(&out.join("failsafe/plant.json"));
    let stale: Vec<(f64, f64)> = plant["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["cause"] == "command-stale")
        .map(|e| {
            (
                e["t_start"].as_f64().unwrap(),
                e["t_end"].as_f64().unwrap_or(f64::NAN),
            )
        })
        .collect();
    // Real time: plant time is wall time; 30 ms of slack for this VM.
    let budget = 0.020;
    assert!(
        stale.iter().any(|&(start, end)| start >= t0 + budget - 1e-6
            && start <= t0 + budget + 0.03
            && end >= t1 - 1e-6
            && end <= t1 + 0.03),
        "command-stale from {:.3} s to about {t1} s expected: {stale:?}",
        t0 + budget
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn without_permission_for_real_time_it_warns_once_and_still_works() {
    let _serial = serial();
    // Drop CAP_SYS_NICE (root keeps nothing it could regain it with); RLIMIT_RTPRIO 0.
    let wrapper: &[&str] = &[
        "setpriv",
        "--bounding-set=-sys_nice",
        "--inh-caps=-sys_nice",
        "prlimit",
        "--rtprio=0",
        "--",
    ];
    let (out, text) = realtime_run("rt-nonroot", &["--duration", "2"], &[], Some(wrapper));
    for p in ["plant", "guidance", "outer", "inner"] {
        let warnings = text
            .lines()
            .filter(|l| l.starts_with(&format!("{p}: warning: SCHED_FIFO")))
            .count();
        assert_eq!(warnings, 1, "{p} warns once:\n{text}");
    }
    let rec = json(&out.join("recorder.json"));
    assert_eq!(rec["topics"]["igc/state"]["count"].as_u64(), Some(2001));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigterm_to_the_launcher_stops_the_set_cleanly_and_keeps_the_log() {
    let _serial = serial();
    let out = out_dir("sigterm");
    let mut launch = Launch::start(
        &[
            scenario("paper-simulink").to_str().unwrap(),
            "--clock",
            "realtime",
            "--duration",
            "30",
            "--no-plots",
        ],
        &out,
    );
    let t = Instant::now();
    while !launch.stderr_text().contains("starting the clock") {
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "{}",
            launch.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(1));
    // SAFETY: the pid of the launcher this test started.
    unsafe { libc::kill(launch.child.id() as i32, libc::SIGTERM) };
    let stopped = Instant::now();
    let code = launch.wait(Duration::from_secs(10));
    let text = launch.stderr_text();
    assert_eq!(code, 143, "128 + SIGTERM: {text}");
    assert!(
        stopped.elapsed() < Duration::from_secs(5),
        "took {:?}",
        stopped.elapsed()
    );
    assert!(
        text.contains("interrupted") && !text.contains("left behind"),
        "{text}"
    );
    for (name, pid) in launch.children() {
        assert!(!alive(pid), "{name} ({pid}) still running");
    }
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    assert!(
        log.ends_with('\n') && log.lines().count() > 50,
        "log kept up to the stop"
    );
    let _ = std::fs::remove_dir_all(&out);
}
