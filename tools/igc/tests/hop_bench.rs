//! `igc hop-bench` runs end to end in about a second and prints labelled rows: both
//! transports, every receiver, two processes per row that are gone afterwards. No timing is
//! asserted (the figures depend on the machine).

use std::process::Command;

#[test]
fn a_short_hop_bench_prints_a_labelled_row_per_case_and_leaves_no_process() {
    let json = std::env::temp_dir().join(format!("igc-hop-smoke-{}.json", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_igc"))
        .args(["hop-bench", "--samples", "200", "--warmup", "10"])
        .args(["--period-us", "200", "--json"])
        .arg(&json)
        .output()
        .expect("running igc hop-bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}\n{stdout}\n{stderr}", out.status);
    let rows: Vec<&str> = stdout.lines().filter(|l| l.contains("312 B")).collect();
    let two_cpus = std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2;
    let per_transport = if two_cpus { 3 } else { 1 };
    assert_eq!(rows.len(), 2 * per_transport, "{stdout}");
    for row in &rows {
        assert!(row.contains("200 us") && row.contains("2 procs"), "{row}");
        assert!(row.contains("spinning") || row.contains("woken"), "{row}");
        assert!(row.contains("MiB"), "no peak RSS in {row}");
    }
    for t in ["iceoryx2", "Unix dgram"] {
        assert_eq!(
            rows.iter().filter(|r| r.contains(t)).count(),
            per_transport,
            "{stdout}"
        );
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("the --json file"))
            .expect("JSON rows");
    let _ = std::fs::remove_file(&json);
    for row in report.as_array().expect("an array of rows") {
        assert_eq!(row["payload_bytes"], 312, "{row}");
        assert_eq!(row["period_us"], 200, "{row}");
        assert_eq!(row["processes"], 2, "{row}");
        assert_eq!(row["sent"], 210, "{row}");
        assert_eq!(row["recorded"], 200, "{row}");
        assert_eq!(row["lost"], 0, "{row}");
        for side in ["sender", "receiver"] {
            assert!(
                row[format!("{side}_peak_rss_kib")].as_i64() > Some(0),
                "{row}"
            );
            let pid = row[format!("{side}_pid")].as_u64().expect("a pid");
            assert!(
                !std::path::Path::new(&format!("/proc/{pid}")).exists(),
                "the {side} (pid {pid}) is still there"
            );
        }
    }
}

#[test]
fn a_bad_period_is_named() {
    let out = Command::new(env!("CARGO_BIN_EXE_igc"))
        .args(["hop-bench", "--period-us", "0"])
        .output()
        .expect("running igc hop-bench");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--period-us") && stderr.contains("got 0"),
        "{stderr}"
    );
}
