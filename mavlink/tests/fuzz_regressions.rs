//! Replays the fuzzers' kept inputs on stable, without a fuzzer: every file of
//! `fuzz/seeds/<target>/`, `fuzz/corpus/<target>/` and `fuzz/artifacts/<target>/` (crash inputs
//! found and fixed) through the very checks the fuzz targets run (`fuzz/src/lib.rs`, included
//! here). Each must not panic, and every rejection must name the file and, where it carries
//! them, the line and the key. The hand-written seeds must also be rejected for the reason
//! their name gives, at the line and key expected.

#[allow(dead_code)]
#[path = "../../fuzz/src/lib.rs"]
mod checks;

use checks::Outcome;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../fuzz")
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file() && !p.file_name().unwrap().to_string_lossy().starts_with('.'))
        .collect();
    out.sort();
    out
}

/// Runs `check` on every kept input of `target`; returns how many ran and panics listing every
/// input that panicked.
fn replay<T>(target: &str, check: fn(&[u8]) -> T) -> usize {
    let mut ran = 0;
    let mut failures = Vec::new();
    for kind in ["seeds", "corpus", "artifacts"] {
        for path in files(&fuzz_dir().join(kind).join(target)) {
            // A running fuzzer replaces corpus files as it reduces them.
            let Ok(data) = std::fs::read(&path) else {
                continue;
            };
            ran += 1;
            if let Err(e) = catch_unwind(AssertUnwindSafe(|| check(&data))) {
                let msg = e
                    .downcast_ref::<String>()
                    .cloned()
                    .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                    .unwrap_or_default();
                failures.push(format!("{}: {msg}", path.display()));
            }
        }
    }
    assert!(failures.is_empty(), "panicked:\n{}", failures.join("\n"));
    ran
}

#[test]
fn scenario_inputs_never_panic_and_errors_name_file_line_key() {
    let n = replay("scenario", checks::scenario_bytes);
    assert!(n >= 20, "only {n} kept inputs for `scenario`");
}

#[test]
fn structured_scenario_inputs_never_panic() {
    let n = replay("scenario_toml", checks::scenario_toml);
    assert!(n >= 2, "only {n} kept inputs for `scenario_toml`");
}

#[test]
fn mavlink_inputs_never_panic() {
    let n = replay("mavlink_input", checks::mavlink_input);
    assert!(n >= 2, "only {n} kept inputs for `mavlink_input`");
}

/// Each hand-written bad case: (file in `fuzz/seeds/scenario/`, line, key, words of the message).
const BAD_CASES: &[(&str, Option<usize>, Option<&str>, &str)] = &[
    (
        "unknown-key.toml",
        Some(9),
        Some("vehicle.mas"),
        "unknown field",
    ),
    (
        "negative-mass.toml",
        Some(8),
        Some("vehicle.mass"),
        "positive",
    ),
    ("nan-mass.toml", Some(8), Some("vehicle.mass"), "NaN"),
    (
        "inertia-not-pd.toml",
        Some(9),
        Some("vehicle.inertia"),
        "positive definite",
    ),
    (
        "inertia-products-not-pd.toml",
        Some(9),
        Some("vehicle.inertia"),
        "positive definite",
    ),
    (
        "lambda-above-d-in.toml",
        Some(23),
        Some("field.d_in"),
        "lambda < d_in < d_in0",
    ),
    (
        "d-in0-below-d-in.toml",
        Some(23),
        Some("field.d_in"),
        "lambda < d_in < d_in0",
    ),
    ("v-r-zero.toml", Some(22), Some("gains.v_r"), "positive"),
    ("v-r-negative.toml", Some(22), Some("gains.v_r"), "positive"),
    ("expression-unbalanced.toml", Some(14), Some("curve.y"), ""),
    (
        "expression-unknown-name.toml",
        Some(14),
        Some("curve.y"),
        "cosine",
    ),
    ("huge-literal.toml", Some(5), Some("duration"), ""),
    ("inf-duration.toml", Some(5), Some("duration"), "inf"),
    (
        "nan-inf-position.toml",
        Some(41),
        Some("initial.position"),
        "finite",
    ),
    (
        "huge-samples.toml",
        Some(20),
        Some("curve.samples"),
        "8..=100000",
    ),
    ("empty.toml", Some(1), None, "missing field `duration`"),
    ("not-toml.toml", Some(1), Some("duration"), "expected"),
];

#[test]
fn hand_written_bad_cases_name_line_and_key() {
    let dir = fuzz_dir().join("seeds/scenario");
    for &(name, line, key, words) in BAD_CASES {
        let data = std::fs::read(dir.join(name)).unwrap();
        let Outcome::Rejected(e) = checks::scenario_bytes(&data) else {
            panic!("{name} was not rejected");
        };
        let shown = e.to_string();
        assert_eq!(e.line, line, "{name}: {shown}");
        assert_eq!(e.key.as_deref(), key, "{name}: {shown}");
        assert!(shown.contains(words), "{name}: {shown} should say {words}");
    }
}

#[test]
fn shipped_scenarios_simulate_in_the_check() {
    for seed in checks::SEEDS {
        assert!(
            matches!(checks::scenario_text(seed), Outcome::Simulated(3)),
            "a shipped scenario did not simulate"
        );
    }
}

#[test]
fn ground_station_inputs_never_panic() {
    let n = replay("gcs_input", checks::gcs_input);
    assert!(n >= 8, "only {n} kept inputs for `gcs_input`");
}

fn gcs_seed(name: &str) -> checks::GcsOutcome {
    checks::gcs_input(&std::fs::read(fuzz_dir().join("seeds/gcs_input").join(name)).unwrap())
}

/// Issue 20, items 1 and 2, at the endpoint's input: another sender's cut frame is never
/// completed by the ground station's next datagram, nor lent its signature.
#[test]
fn forged_frames_of_other_senders_are_dropped_and_the_ground_stations_frames_read_whole() {
    // A PARAM_SET cut before its checksum's last byte (0xFD, the heartbeat's first byte), from
    // another address, then the ground station's heartbeat: nothing changed, the cut frame
    // counted, the heartbeat read (it binds the station).
    let o = gcs_seed("stitched-param-set");
    assert_eq!(o.changes, 0, "{o:?}");
    assert_eq!((o.link.unfinished_frames, o.link.frames), (1, 1), "{o:?}");
    // Signing on: a frame flagged signed without its signature, then the ground station's
    // signed heartbeat and signed PARAM_SET: the set goes on to the plant.
    let o = gcs_seed("unsigned-signature-borrow");
    assert_eq!(o.changes, 1, "{o:?}");
    assert_eq!((o.link.unfinished_frames, o.link.frames), (2, 2), "{o:?}");
    // Floods: a sender's 80 parameter lists bring back a bounded stream; the station's 30 sets
    // among 90 from three senders pass within its budget, nobody else's.
    let o = gcs_seed("list-flood");
    assert!(o.answers < 200, "{o:?}");
    let o = gcs_seed("set-flood");
    assert!(o.changes >= 1 && o.changes <= 30, "{o:?}");
}
