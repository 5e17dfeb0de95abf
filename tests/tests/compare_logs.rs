//! `tools/compare-logs`: the check that a change moves no shipped scenario's logs
//! (docs/src/performance.md). It makes a baseline from a binary, finds the same binary's logs
//! identical to it, names a log that differs, and refuses bad arguments.

use igc_integration_tests::{igc, out_dir, root};
use std::process::{Command, Output};

fn compare_logs(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(root().join("tools/compare-logs"))
        .args(args)
        .output()
        .expect("tools/compare-logs runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

#[test]
fn a_baseline_of_the_same_binary_matches_and_a_changed_log_is_named() {
    let dir = out_dir("compare-logs");
    let base = dir.join("base");
    let igc = igc();
    let made = compare_logs(&["--make".as_ref(), igc.as_os_str(), base.as_os_str()]);
    assert!(made.status.success(), "{}", text(&made));
    let log = base.join("paper-simulink/log.csv");
    assert!(log.exists(), "{}", text(&made));

    let same = compare_logs(&[igc.as_os_str(), base.as_os_str()]);
    assert!(same.status.success(), "{}", text(&same));
    assert!(text(&same).contains("identical"), "{}", text(&same));

    // One byte of one log changed: that log, and only it, is named.
    let mut bytes = std::fs::read(&log).unwrap();
    let last = bytes.len() - 2;
    bytes[last] = if bytes[last] == b'1' { b'2' } else { b'1' };
    std::fs::write(&log, bytes).unwrap();
    let differs = compare_logs(&[igc.as_os_str(), base.as_os_str()]);
    assert_eq!(differs.status.code(), Some(1), "{}", text(&differs));
    assert_eq!(
        String::from_utf8_lossy(&differs.stdout).trim(),
        "DIFF paper-simulink/log.csv"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_are_refused_with_what_is_wrong() {
    let usage = compare_logs(&[]);
    assert_eq!(usage.status.code(), Some(2));
    assert!(text(&usage).contains("Usage"), "{}", text(&usage));
    let not_igc = compare_logs(&["/nonexistent/igc".as_ref(), "/tmp".as_ref()]);
    assert_eq!(not_igc.status.code(), Some(2));
    assert!(
        text(&not_igc).contains("/nonexistent/igc"),
        "{}",
        text(&not_igc)
    );
    let no_base = compare_logs(&[igc().as_os_str(), "/nonexistent/base".as_ref()]);
    assert_eq!(no_base.status.code(), Some(2));
    assert!(
        text(&no_base).contains("/nonexistent/base") && text(&no_base).contains("--make"),
        "{}",
        text(&no_base)
    );
}
