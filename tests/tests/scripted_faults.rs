//! Scripted faults (`[[fault]]`) through the process set in lockstep against `igc sim`: every
//! kind on every topic or node it applies to gives the same failsafe episodes (codes and plant
//! times: the `OUT/failsafe/<node>.json` files are equal byte for byte) and the same `log.csv`.
//! The failsafes themselves are judged in-process (core/tests/scripted_faults.rs). Needs the
//! release binaries: `cargo build --release --bins`.

use igc_integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const DURATION: &str = "12";
const NODES: [&str; 4] = ["plant", "guidance", "outer", "inner"];

fn interval(kind: &str, key: &str, what: &str, t: (f64, f64), extra: &str) -> String {
    format!(
        "[[fault]]\nkind = \"{kind}\"\n{key} = \"{what}\"\nt_start = {:?}\nt_end = {:?}\n{extra}\n",
        t.0, t.1
    )
}

fn drop_fault(topic: &str, t: (f64, f64)) -> String {
    interval("drop", "topic", topic, t, "")
}

fn delay_fault(topic: &str, t: (f64, f64), by_s: f64) -> String {
    interval("delay", "topic", topic, t, &format!("delay = {by_s:?}"))
}

fn freeze_fault(node: &str, t: (f64, f64)) -> String {
    interval("freeze", "node", node, t, "")
}

fn corrupt_fault(topic: &str, t_start: f64, value: &str) -> String {
    format!("[[fault]]\nkind = \"corrupt\"\ntopic = \"{topic}\"\nt_start = {t_start:?}\nvalue = {value}\n")
}

/// `paper-simulink` with `faults` appended, written into `out`.
fn with_faults(out: &Path, faults: &[String]) -> PathBuf {
    let text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let path = out.join("input.toml");
    std::fs::write(&path, format!("{text}\n{}", faults.concat())).unwrap();
    path
}

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Runs the scenario both ways and compares; returns the output directory of the set.
fn same_in_process_and_in_lockstep(name: &str, faults: &[String]) -> PathBuf {
    same_in_process_and_in_lockstep_launches(name, faults, 1)
}

/// Runs the scenario in-process once and `launches` times in lockstep (`set`, `set-2`, ...),
/// each launch compared with the in-process run; returns the output directory.
fn same_in_process_and_in_lockstep_launches(
    name: &str,
    faults: &[String],
    launches: usize,
) -> PathBuf {
    let out = out_dir(&format!("scripted-{name}"));
    let sc = with_faults(&out, faults);
    let sim_out = out.join("sim");
    let sim = Command::new(igc())
        .arg("sim")
        .arg(&sc)
        .args(["--duration", DURATION, "--no-plots", "--quiet", "--out"])
        .arg(&sim_out)
        .stdout(Stdio::null())
        .output()
        .unwrap();
    // A frozen inner loop can let the vehicle fall fast enough to be declared lost (the shipped
    // limits): `igc sim` then exits 1 naming it, and the set must do the same.
    let sim_stderr = String::from_utf8_lossy(&sim.stderr);
    let sim_code = sim.status.code().unwrap();
    assert!(
        sim_code == 0 || (sim_code == 1 && sim_stderr.contains("lost flight")),
        "igc sim {}: {sim_stderr}",
        sc.display()
    );
    for launch in 1..=launches {
        let set = match launch {
            1 => "set".to_string(),
            n => format!("set-{n}"),
        };
        same_as_sim_in_lockstep(
            &format!("{name}, launch {launch}"),
            &sc,
            &sim_out,
            &out.join(set),
            sim_code,
        );
    }
    out
}

/// One lockstep launch of `sc` into `set_out`, compared with `igc sim`'s output in `sim_out`.
fn same_as_sim_in_lockstep(name: &str, sc: &Path, sim_out: &Path, set_out: &Path, sim_code: i32) {
    std::fs::create_dir_all(set_out).unwrap();
    let mut launch = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "lockstep",
            "--duration",
            DURATION,
            "--no-plots",
        ],
        set_out,
    );
    let code = launch.wait(Duration::from_secs(120));
    let text = launch.stderr_text();
    assert_eq!(
        code, sim_code,
        "{name}: the exit status of igc sim:\n{text}"
    );
    assert!(!text.contains("panicked"), "{name}:\n{text}");
    // No producer was declared lost: the script told every consumer what not to wait for.
    assert!(
        !text.contains("going on without waiting"),
        "{name}:\n{text}"
    );
    for node in NODES {
        let file = format!("failsafe/{node}.json");
        let (a, b) = (read(&sim_out.join(&file)), read(&set_out.join(&file)));
        assert!(
            a == b,
            "{name}: {file} differs\nigc sim:\n{}\nlockstep:\n{}",
            String::from_utf8_lossy(&a),
            String::from_utf8_lossy(&b)
        );
    }
    let (a, b) = (
        read(&sim_out.join("log.csv")),
        read(&set_out.join("log.csv")),
    );
    assert!(a.len() > 1000, "{name}: a short log");
    assert!(
        a == b,
        "{name}: log.csv differs from igc sim's{}",
        first_difference(&a, &b)
    );
}

/// Where two logs first differ: the line of each.
fn first_difference(a: &[u8], b: &[u8]) -> String {
    let (a, b) = (String::from_utf8_lossy(a), String::from_utf8_lossy(b));
    match a
        .lines()
        .zip(b.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y)
    {
        Some((n, (x, y))) => format!(" at line {}:\nigc sim:  {x}\nlockstep: {y}", n + 1),
        None => format!(
            " in length ({} and {} lines)",
            a.lines().count(),
            b.lines().count()
        ),
    }
}

/// The causes of `node`'s episodes, in order.
fn causes(out: &Path, node: &str) -> Vec<String> {
    let v = json(&out.join(format!("set/failsafe/{node}.json")));
    v["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["cause"].as_str().unwrap().to_string())
        .collect()
}

fn rejected(out: &Path, node: &str, topic: &str) -> u64 {
    let v = json(&out.join(format!("set/failsafe/{node}.json")));
    v["rejected"][topic].as_u64().unwrap_or(0)
}

#[test]
fn dropped_samples_of_every_topic_fail_safe_alike_in_process_and_in_lockstep() {
    let _serial = serial();
    let out = same_in_process_and_in_lockstep(
        "drop",
        &[
            drop_fault("state", (2.0, 2.3)),
            drop_fault("field", (4.0, 4.5)),
            drop_fault("setpoint", (6.0, 6.5)),
            drop_fault("actuator", (8.0, 8.1)),
        ],
    );
    // Without states nothing answers the plant (idle), then the commands themselves stop.
    assert_eq!(causes(&out, "plant"), ["command-stale", "command-stale"]);
    assert_eq!(causes(&out, "outer"), ["field-stale"]);
    assert_eq!(causes(&out, "inner"), ["setpoint-stale"]);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn delays_and_a_frozen_guidance_fail_safe_alike_in_process_and_in_lockstep() {
    let _serial = serial();
    // Each delay is longer than its consumer's budget (50, 50, 20 ms).
    let out = same_in_process_and_in_lockstep(
        "delay",
        &[
            delay_fault("field", (2.0, 2.5), 0.08),
            delay_fault("setpoint", (4.0, 4.5), 0.07),
            delay_fault("actuator", (6.0, 6.3), 0.025),
            freeze_fault("guidance", (8.0, 8.5)),
        ],
    );
    assert_eq!(causes(&out, "outer"), ["field-stale", "field-stale"]);
    assert_eq!(causes(&out, "inner"), ["setpoint-stale"]);
    assert_eq!(causes(&out, "plant"), ["command-stale"]);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn corrupted_samples_and_frozen_loops_fail_safe_alike_in_process_and_in_lockstep() {
    let _serial = serial();
    let out = same_in_process_and_in_lockstep(
        "corrupt-freeze",
        &[
            corrupt_fault("state", 2.0, "nan"),
            corrupt_fault("field", 3.0, "inf"),
            corrupt_fault("setpoint", 4.0, "-inf"),
            corrupt_fault("actuator", 5.0, "1e300"),
            freeze_fault("outer", (7.0, 7.5)),
            freeze_fault("inner", (9.0, 9.2)),
        ],
    );
    for (node, topic) in [
        ("guidance", "state"),
        ("outer", "state"),
        ("inner", "state"),
        ("outer", "field"),
        ("inner", "setpoint"),
        ("plant", "actuator"),
    ] {
        assert_eq!(
            rejected(&out, node, topic),
            1,
            "{node} rejected one {topic}"
        );
    }
    assert!(causes(&out, "inner").contains(&"setpoint-stale".to_string()));
    assert!(causes(&out, "plant").contains(&"command-stale".to_string()));
    let _ = std::fs::remove_dir_all(&out);
}

/// Faults that overlap, four launches each against one `igc sim`: a command corrupted inside
/// an interval that drops the commands, just as a frozen inner loop comes back (the corruption,
/// listed first, wins: the plant rejects it at 6.00 s). The plant did not wait for a command
/// the drop covered, took the corrupted one at whatever later state it had reached, and the
/// `invalid-input` bit of `log.csv` moved (6.20 s, 7.04 s, or no logged row) from launch to
/// launch.
#[test]
fn a_corrupted_command_inside_a_drop_behind_a_frozen_inner_loop_is_taken_as_in_process() {
    let _serial = serial();
    let out = same_in_process_and_in_lockstep_launches(
        "corrupt-in-drop",
        &[
            freeze_fault("inner", (3.0, 6.0)),
            corrupt_fault("actuator", 5.0, "inf"),
            drop_fault("actuator", (4.0, 9.0)),
        ],
        4,
    );
    assert_eq!(rejected(&out, "plant", "actuator"), 1);
    let log = std::fs::read_to_string(out.join("set/log.csv")).unwrap();
    let mut lines = log.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let column = |name| header.iter().position(|c| *c == name).unwrap();
    let (t, failsafe) = (column("t"), column("failsafe"));
    let flagged: Vec<String> = lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|row| row[failsafe].parse::<u16>().unwrap() & 32 != 0)
        .map(|row| format!("{:.2}", row[t].parse::<f64>().unwrap()))
        .collect();
    assert_eq!(flagged, ["6.00"], "invalid-input on the row of 6.00 s only");
    let _ = std::fs::remove_dir_all(&out);
}

/// The same class on the other topics, two launches: a setpoint corrupted inside a drop of the
/// setpoints while the outer loop is frozen (guidance, which no one waits for then, falls
/// behind the plant: its fields are late, not lost), and a state corrupted inside a drop of
/// the states.
#[test]
fn corrupted_samples_inside_drops_and_a_long_outer_freeze_are_taken_as_in_process() {
    let _serial = serial();
    let out = same_in_process_and_in_lockstep_launches(
        "corrupt-in-drop-outer",
        &[
            freeze_fault("outer", (2.0, 5.0)),
            corrupt_fault("setpoint", 3.0, "inf"),
            drop_fault("setpoint", (2.5, 6.0)),
            corrupt_fault("state", 7.2, "nan"),
            drop_fault("state", (7.0, 7.5)),
        ],
        2,
    );
    assert_eq!(rejected(&out, "inner", "setpoint"), 1);
    assert_eq!(rejected(&out, "inner", "state"), 1);
    let _ = std::fs::remove_dir_all(&out);
}
