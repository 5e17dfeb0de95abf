//! The launcher's own account of a run, `OUT/launch.json`: how it ended, each process's role,
//! incarnations and restarts, and every hang it named (a control process's, killed; an
//! observer's or a link's, left running), with the plant time the flight had reached meanwhile.

use super::hang::{Episode, Response};
use super::set::{Role, Set};
use super::supervise::End;
use igc_runtime::ipc;
use serde_json::{json, Value};
use std::path::Path;

/// The file's name in `--out`.
pub const FILE: &str = "launch.json";

/// One line per hang, for the end of the run.
pub fn hang_lines(hangs: &[Episode]) -> Vec<String> {
    let now_ns = ipc::monotonic_ns();
    hangs
        .iter()
        .map(|e| {
            let role = Role::of(e.process).name();
            let plant = match (e.plant_t_named, e.plant_t_closed) {
                (Some(a), Some(b)) => format!(", plant time {a:.3} s to {b:.3} s meanwhile"),
                (Some(a), None) => format!(", named at plant time {a:.3} s"),
                _ => String::new(),
            };
            let after = match (e.response, e.recovered()) {
                (Response::Killed, _) => "killed",
                (Response::LeftRunning, true) => "left running; it beat again",
                (Response::LeftRunning, false) => "left running; it never beat again",
            };
            format!(
                "launch: hang: {} (pid {}, {role}) silent {} ms{plant}: {after}",
                e.process,
                e.pid,
                e.silent_ms(now_ns)
            )
        })
        .collect()
}

fn episode_json(e: &Episode, now_ns: u64) -> Value {
    json!({
        "process": e.process,
        "pid": e.pid,
        "role": Role::of(e.process).name(),
        "response": e.response.name(),
        "silent_ms": e.silent_ms(now_ns),
        "recovered": e.recovered(),
        "plant_t_named": e.plant_t_named,
        "plant_t_closed": e.plant_t_closed,
    })
}

/// The content of `launch.json`.
pub fn to_json(
    run: &str,
    clock: &str,
    end: End,
    hang_budget_ms: f64,
    set: &Set,
    hangs: &[Episode],
    failures: &[String],
) -> Value {
    let now_ns = ipc::monotonic_ns();
    let mut processes = serde_json::Map::new();
    for slot in &set.slots {
        let name = slot.proc.name;
        let pids: Vec<u32> = set
            .all_procs()
            .filter(|p| p.name == name)
            .map(|p| p.pid())
            .collect();
        let hung = hangs.iter().filter(|e| e.process == name).count();
        processes.insert(
            name.to_string(),
            json!({
                "role": Role::of(name).name(),
                "pids": pids,
                "restarts": slot.restarts,
                "hangs": hung,
            }),
        );
    }
    let end = match end {
        End::Finished => "finished".to_string(),
        End::Failed => "failed".to_string(),
        End::Interrupted(signal) => format!("interrupted by {}", signal.name()),
    };
    json!({
        "run": run,
        "clock": clock,
        "end": end,
        "failures": failures,
        "hang_budget_ms": hang_budget_ms,
        "processes": processes,
        "hangs": hangs.iter().map(|e| episode_json(e, now_ns)).collect::<Vec<_>>(),
    })
}

/// Writes `launch.json` into `out` (whole: a temporary file renamed); the error names the file.
pub fn write(out: &Path, account: &Value) -> Result<(), String> {
    let path = out.join(FILE);
    let tmp = out.join("launch.tmp");
    let text = serde_json::to_string_pretty(account).map_err(|e| e.to_string())? + "\n";
    std::fs::write(&tmp, text)
        .and_then(|()| std::fs::rename(&tmp, &path))
        .map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_hang_line_names_the_process_its_role_the_silence_and_what_was_done() {
        let mut e = Episode {
            process: "recorder",
            pid: 42,
            response: Response::LeftRunning,
            silent_from_ns: 0,
            beat_again_ns: None,
            closed_ns: None,
            plant_t_named: Some(6.5),
            plant_t_closed: None,
        };
        e.close(10_050 * MS, Some(10_000 * MS), Some(16.0));
        let killed = Episode {
            process: "guidance",
            response: Response::Killed,
            ..e.clone()
        };
        let lines = hang_lines(&[e, killed]);
        assert_eq!(
            lines[0],
            "launch: hang: recorder (pid 42, observer) silent 10000 ms, plant time 6.500 s to \
             16.000 s meanwhile: left running; it beat again"
        );
        assert!(
            lines[1].contains("guidance (pid 42, control)"),
            "{}",
            lines[1]
        );
        assert!(lines[1].ends_with(": killed"), "{}", lines[1]);
    }
}
