//! `igc sweep`: shards merged equal one run byte for byte, a run interrupted with Ctrl-C and
//! resumed equals one never interrupted, one thread equals two, a worst flight replayed as a
//! plain scenario gives its row's metrics, bad sweep files name file:line:key, and the streamed
//! per-flight figures.

use igc::log::{format_f64, LogRow};
use igc::metrics::FlightMetrics;
use igc_integration_tests::{igc, json, out_dir, root, scenario};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// A sweep of 2 s paper-simulink flights: a grid of 3 velocity gains times 2 draws of an
/// initial offset and a mass scale (12 flights), the mass grid's second value invalid.
fn small_sweep(dir: &Path, name: &str, draws: u32, extra: &str) -> PathBuf {
    let text = format!(
        r#"scenario = "{}"
seed = 42
draws = {draws}

[set]
duration = 2.0

[[grid]]
key = "gains.k_v"
values = [5.0, 10.0, 20.0]

[[random]]
key = "initial.position[0]"
normal = [20.0, 1.0]

[[random]]
key = "vehicle.mass"
op = "scale"
log_uniform = [0.5, 2.0]

[metrics]
windows = [[0.5, 1.0], [1.0, 2.0]]
capture_dist = 0.5
{extra}
[success]
max_dist = 0.4
"#,
        scenario("paper-simulink").display()
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// `igc sweep ARGS`, waited for.
fn sweep(args: &[&str]) -> Output {
    Command::new(igc())
        .arg("sweep")
        .args(args)
        .arg("--quiet")
        .arg("--no-plots")
        .output()
        .unwrap()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "igc sweep failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn shards_merged_equal_one_run_byte_for_byte_and_one_thread_equals_two() {
    let dir = out_dir("sweep-shards");
    let file = small_sweep(&dir, "s.toml", 4, "");
    let whole = dir.join("whole");
    ok(&sweep(&[s(&file), "--out", s(&whole), "--threads", "2"]));
    let one = dir.join("one-thread");
    ok(&sweep(&[s(&file), "--out", s(&one), "--threads", "1"]));
    let rows = read(&whole.join("flights.csv"));
    assert_eq!(rows.lines().count(), 1 + 12, "{rows}");
    assert_eq!(rows, read(&one.join("flights.csv")), "1 thread vs 2");
    let mut shards = Vec::new();
    for k in 1..=4 {
        let d = dir.join(format!("shard-{k}"));
        ok(&sweep(&[
            s(&file),
            "--out",
            s(&d),
            "--shard",
            &format!("{k}/4"),
        ]));
        let part = read(&d.join("flights.csv"));
        assert_eq!(part.lines().count(), 1 + 3, "shard {k}/4: {part}");
        shards.push(d);
    }
    let merged = dir.join("merged");
    let mut args = vec!["merge".to_string()];
    args.extend(shards.iter().rev().map(|d| s(d).to_string()));
    args.extend(["--out".into(), s(&merged).into()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&sweep(&args));
    assert_eq!(read(&merged.join("flights.csv")), rows, "4 shards merged");
    let parquet = std::fs::read(whole.join("flights.parquet")).unwrap();
    assert!(parquet.starts_with(b"PAR1") && parquet.ends_with(b"PAR1"));
    assert_eq!(
        std::fs::read(merged.join("flights.parquet")).unwrap(),
        parquet,
        "the merged Parquet file"
    );
    let record = json(&merged.join("sweep.json"));
    assert_eq!(record["flights"]["flights"], 12);
    assert_eq!(record["complete"], true);
    // A merge missing a shard is refused, naming what it got.
    let o = sweep(&[
        "merge",
        s(&shards[0]),
        s(&shards[1]),
        "--out",
        s(&dir.join("bad")),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("needs shards 1/4 to 4/4"), "{err}");
}

#[test]
fn an_invalid_draw_is_a_row_with_its_error_not_a_crash() {
    let dir = out_dir("sweep-invalid");
    let file = small_sweep(
        &dir,
        "s.toml",
        1,
        "\n[[grid]]\nkey = \"vehicle.inertia[1]\"\nvalues = [1.2416, -1.0]\n",
    );
    let out = dir.join("out");
    ok(&sweep(&[s(&file), "--out", s(&out)]));
    let rows = read(&out.join("flights.csv"));
    let bad: Vec<&str> = rows
        .lines()
        .filter(|l| l.contains("invalid scenario"))
        .collect();
    assert_eq!(bad.len(), 3, "{rows}");
    assert!(bad.iter().all(|l| l.contains("vehicle.inertia")), "{rows}");
    let record = json(&out.join("sweep.json"));
    assert_eq!(record["flights"]["invalid"], 3, "{record}");
    assert_eq!(record["flights"]["flights"], 6, "{record}");
}

#[test]
fn failsafes_of_the_flights_are_counted_in_rows_not_printed() {
    // A state corrupted at 5 s (NaN): each loop rejects it and engages a failsafe, which a
    // single `igc sim` prints; the flight then goes on.
    let dir = out_dir("sweep-quiet");
    let base = dir.join("base.toml");
    let faulty = format!(
        "{}\n[[fault]]\nkind = \"corrupt\"\ntopic = \"state\"\nt_start = 5.0\nvalue = nan\n",
        read(&scenario("paper-simulink"))
    );
    std::fs::write(&base, faulty).unwrap();
    let file = dir.join("s.toml");
    let text = format!(
        "scenario = \"{}\"\nseed = 1\ndraws = 1\n[set]\nduration = 20.0\n[[grid]]\n\
         key = \"gains.k_v\"\nvalues = [10.0, 12.0]\n[metrics]\nwindows = [[10.0, 20.0]]\n",
        base.display()
    );
    std::fs::write(&file, text).unwrap();
    let out = dir.join("out");
    let o = sweep(&[s(&file), "--out", s(&out)]);
    ok(&o);
    let rows = read(&out.join("flights.csv"));
    let episodes: Vec<u64> = rows
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    assert!(episodes.iter().all(|&n| n > 0), "{rows}");
    assert!(!rows.contains("diverged"), "{rows}");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("failsafe"), "{stderr}");
    assert!(!stderr.contains("rejected"), "{stderr}");
}

#[test]
fn every_shipped_study_loads_and_its_first_flight_flies() {
    // The studies themselves take minutes (docs: "Robustness"); here each file is checked and
    // its flight 0 flown (`--shard 1/N` with N beyond the flight count keeps flight 0 only).
    let dir = out_dir("sweep-studies");
    let mut studies: Vec<PathBuf> = std::fs::read_dir(root().join("studies"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    studies.sort();
    assert!(studies.len() >= 6, "{studies:?}");
    for study in &studies {
        let out = dir.join(study.file_stem().unwrap());
        let o = sweep(&[s(study), "--out", s(&out), "--shard", "1/1000000"]);
        assert!(o.status.success(), "{}: {o:?}", study.display());
        let rows = read(&out.join("flights.csv"));
        assert_eq!(rows.lines().count(), 2, "{}: {rows}", study.display());
        assert!(
            !rows.contains("invalid scenario"),
            "{}: flight 0 is not a valid scenario: {rows}",
            study.display()
        );
    }
}

/// A running `igc sweep`, killed by its pid when dropped (also when the test fails).
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn interrupted_and_resumed_equals_one_run() {
    let dir = out_dir("sweep-resume");
    // 300 flights: long enough to be stopped part way on any machine this runs on (rows
    // reach the file in blocks of the writer's buffer, about 50 rows, or every second).
    let file = small_sweep(&dir, "s.toml", 100, "");
    let whole = dir.join("whole");
    ok(&sweep(&[s(&file), "--out", s(&whole)]));
    let cut = dir.join("cut");
    let mut run = Running(
        Command::new(igc())
            .args([
                "sweep",
                s(&file),
                "--out",
                s(&cut),
                "--threads",
                "1",
                "--quiet",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let csv = cut.join("flights.csv");
    let t0 = Instant::now();
    while std::fs::read_to_string(&csv).map_or(0, |t| t.lines().count()) < 5 {
        assert!(t0.elapsed() < Duration::from_secs(60), "no rows in 60 s");
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: kill(2) on the pid of the child this test started and has not reaped.
    assert_eq!(unsafe { libc::kill(run.0.id() as i32, libc::SIGINT) }, 0);
    let status = run.0.wait().unwrap();
    assert_eq!(status.code(), Some(130), "exit after Ctrl-C");
    let kept = read(&csv).lines().count() - 1;
    assert!(kept < 300, "the run finished before the interruption");
    assert_eq!(json(&cut.join("sweep.json"))["complete"], false);
    ok(&sweep(&[s(&file), "--out", s(&cut), "--resume"]));
    assert_eq!(
        read(&csv),
        read(&whole.join("flights.csv")),
        "kept {kept} rows"
    );
    assert_eq!(json(&cut.join("sweep.json"))["complete"], true);
    // Without --resume an existing result is not overwritten.
    let o = sweep(&[s(&file), "--out", s(&cut)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
}

/// A figure as flights.csv writes it (empty for none).
fn cell(x: Option<f64>) -> String {
    let mut s = String::new();
    if let Some(x) = x {
        format_f64(x, &mut s);
    }
    s
}

#[test]
fn a_replayed_worst_flight_gives_its_rows_metrics_exactly() {
    let dir = out_dir("sweep-replay");
    let file = small_sweep(&dir, "s.toml", 2, "");
    let out = dir.join("out");
    ok(&sweep(&[s(&file), "--out", s(&out), "--worst", "2"]));
    let record = json(&out.join("sweep.json"));
    let worst = &record["worst"][0];
    let flight = worst["flight"].as_u64().unwrap();
    let replay = PathBuf::from(worst["scenario"].as_str().unwrap());
    assert!(worst["replay"].as_str().unwrap().starts_with("igc sim "));
    let sim_out = dir.join("replayed");
    let o = Command::new(igc())
        .arg("sim")
        .arg(&replay)
        .args(["--out", s(&sim_out), "--no-plots", "--quiet"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let log = igc::log::read_csv(sim_out.join("log.csv")).unwrap();
    let mut m = FlightMetrics::new(&[(0.5, 1.0), (1.0, 2.0)], 0.5);
    log.iter().for_each(|r| m.push(r));
    let f = m.finish();
    let mut replayed: Vec<String> = f.max_dist.iter().map(|d| cell(*d)).collect();
    replayed.extend([
        cell(f.capture_time),
        cell(f.min_clearance),
        cell(Some(f.saturation_time)),
        f.failsafe_episodes.to_string(),
    ]);
    let rows = read(&out.join("flights.csv"));
    let row = rows
        .lines()
        .find(|l| l.split(',').next() == Some(&flight.to_string()))
        .unwrap();
    // flight, 3 inputs, then the figures, success, error.
    let cells: Vec<&str> = row.split(',').collect();
    assert_eq!(cells[4..10], replayed[..], "flight {flight}: {row}");
    // The worst flight's listed |D| is its row's largest (to JSON's parsing, not exact).
    let row_max = cells[4..6]
        .iter()
        .map(|c| c.parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    let listed = worst["max_dist"].as_f64().unwrap();
    assert!(
        (listed - row_max).abs() <= 1e-12 * row_max,
        "{listed} vs {row}"
    );
}

/// `igc sweep FILE` of a bad file: its stderr (it must fail, not panic).
fn refused(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let o = sweep(&[s(&path), "--out", s(&dir.join("out"))]);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{name}: {err}");
    assert!(!err.contains("panicked"), "{name}: {err}");
    err
}

#[test]
fn bad_sweep_files_name_file_line_and_key() {
    let dir = out_dir("sweep-bad");
    let base = format!("scenario = \"{}\"\n", scenario("paper-simulink").display());
    let cases = [
        ("unknown.toml", "[[grid]]\nkey = \"gains.k_v\"\nvaluez = [1.0]\n", ":4: `valuez`: unknown field"),
        ("empty.toml", "[[grid]]\nkey = \"gains.k_v\"\nvalues = []\n", ":4: `grid[0].values`: empty"),
        ("range.toml", "[[grid]]\nkey = \"gains.k_v\"\nfrom = 1.0\nto = 1.0\nsteps = 3\n", ":5: `grid[0].to`: empty range"),
        ("steps.toml", "[[grid]]\nkey = \"gains.k_v\"\nfrom = 1.0\nto = 2.0\nsteps = 0\n", ":6: `grid[0].steps`: empty range"),
        ("uniform.toml", "\n[[random]]\nkey = \"gains.k_v\"\nuniform = [2.0, 1.0]\n", ":5: `random[0].uniform`: empty range"),
        ("nokey.toml", "[[grid]]\nkey = \"vehicle.masss\"\nvalues = [1.0]\n", ":3: `grid[0].key`: \"vehicle.masss\" is not a scenario key"),
        ("index.toml", "[[grid]]\nkey = \"disturbance[3].force[1]\"\nvalues = [1.0]\n", ":3: `grid[0].key`: `disturbance[3]`: the base scenario has 1 element(s)"),
        ("twice.toml", "[[grid]]\nkey = \"gains.k_v\"\nvalues = [1.0]\n[[random]]\nkey = \"gains.k_v\"\nuniform = [1.0, 2.0]\n", ":6: `random[0].key`"),
    ];
    for (name, body, want) in cases {
        let err = refused(&dir, name, &format!("{base}{body}"));
        let want = format!("{}{want}", dir.join(name).display());
        assert!(err.contains(&want), "{name}: expected {want:?} in {err:?}");
    }
}

fn row(t: f64, dist: f64, saturation: u8, failsafe: u16) -> LogRow {
    LogRow {
        t,
        dist,
        obs_dist: f64::INFINITY,
        saturation,
        failsafe,
        ..LogRow::default()
    }
}

#[test]
fn flight_figures_stream_capture_saturation_and_failsafe_episodes() {
    let mut m = FlightMetrics::new(&[(0.0, 2.0), (2.0, 4.0), (9.0, 10.0)], 0.1);
    let rows = [
        row(0.0, 1.0, 0, 0),
        row(1.0, 0.05, 1, 1),
        row(2.0, 0.2, 1, 1),
        row(3.0, 0.05, 0, 0),
        row(4.0, 0.01, 0, 2),
    ];
    rows.iter().for_each(|r| m.push(r));
    let f = m.finish();
    assert_eq!(f.max_dist, vec![Some(1.0), Some(0.2), None]);
    // |D| left the capture distance at t = 2 and came back at t = 3 for good.
    assert_eq!(f.capture_time, Some(3.0));
    assert_eq!(f.min_clearance, None);
    // Saturated rows at t = 1 and 2, each until the next row.
    assert_eq!(f.saturation_time, 2.0);
    assert_eq!(f.failsafe_episodes, 2);
    assert_eq!(f.rows, 5);
}
