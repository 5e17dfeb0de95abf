//! What a user types into `igc`: each failure found by trying the stack, kept as the command that
//! showed it, and a property test over random argument vectors. Nothing here flies the process
//! set: every `igc launch` is refused while its arguments or scenario are checked, before a
//! process starts. Each command runs with a deadline and is killed by its pid past it.
//!
//! The property test runs a few seconds by default; `IGC_CLI_FUZZ_SECS=600 cargo test --release
//! -p igc-integration-tests --test cli -- fuzz --nocapture` runs it that long and prints what
//! it ran.

use igc_integration_tests::{igc, out_dir, scenario};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// What one command did.
#[derive(Debug)]
struct Ran {
    args: Vec<String>,
    /// Exit code; `None` when a signal ended it.
    code: Option<i32>,
    signal: Option<i32>,
    stdout: String,
    stderr: String,
    took: Duration,
}

impl Ran {
    /// Not a panic (exit code 101), an abort (134, SIGABRT) or any death by a signal, and a
    /// failure says why on stderr.
    fn assert_sane(&self) {
        let shown = format!("igc {:?}\n{}", self.args, self.stderr);
        assert!(
            self.signal.is_none(),
            "killed by signal {:?}: {shown}",
            self.signal
        );
        assert!(
            !matches!(self.code, Some(101 | 134)),
            "exit code {:?}: {shown}",
            self.code
        );
        assert!(!self.stderr.contains("panicked"), "{shown}");
        assert!(!self.stderr.contains("memory allocation"), "{shown}");
        if self.code != Some(0) {
            assert!(
                !self.stderr.trim().is_empty(),
                "failed without a word: {shown}"
            );
        }
    }

    /// A failure (exit code 1, or clap's 2 for a bad argument) whose message contains each of
    /// `words`.
    fn assert_refused(&self, code: i32, words: &[&str]) {
        self.assert_sane();
        assert_eq!(
            self.code,
            Some(code),
            "igc {:?}\n{}",
            self.args,
            self.stderr
        );
        for w in words {
            assert!(
                self.stderr.contains(w),
                "igc {:?}: `{w}` not in:\n{}",
                self.args,
                self.stderr
            );
        }
    }
}

/// Runs `igc args...` with `timeout`; past it the command is killed by its pid (and the test
/// fails).
fn igc_run(args: &[&str], timeout: Duration) -> Ran {
    let out = std::env::temp_dir().join(format!(
        "igc-cli-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&out).unwrap();
    let (stdout_path, stderr_path) = (out.join("stdout"), out.join("stderr"));
    let started = Instant::now();
    let mut child = Command::new(igc())
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&stdout_path).unwrap())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .env_remove("RUST_BACKTRACE")
        .spawn()
        .unwrap();
    let pid = child.id() as i32;
    // The wait blocks in a thread of its own, so the deadline is a channel's, not a poll.
    let (done_tx, done) = mpsc::channel();
    let waiter = std::thread::spawn(move || {
        let status = child.wait();
        let _ = done_tx.send(());
        status
    });
    let timed_out = done.recv_timeout(timeout).is_err();
    if timed_out {
        // SAFETY: kill(2) on the child this function started; not reaped yet (the waiter has
        // not returned), so the pid is still its.
        unsafe { libc::kill(pid, libc::SIGKILL) };
    }
    let status = waiter.join().unwrap().unwrap();
    let took = started.elapsed();
    let read = |p: &Path| String::from_utf8_lossy(&std::fs::read(p).unwrap_or_default()).into();
    let ran = Ran {
        args: args.iter().map(|a| a.to_string()).collect(),
        code: status.code(),
        signal: std::os::unix::process::ExitStatusExt::signal(&status),
        stdout: read(&stdout_path),
        stderr: read(&stderr_path),
        took,
    };
    let _ = std::fs::remove_dir_all(&out);
    assert!(
        !timed_out,
        "igc {args:?} did not end within {timeout:?}:\n{}",
        ran.stderr
    );
    ran
}

fn quick(args: &[&str]) -> Ran {
    igc_run(args, Duration::from_secs(30))
}

/// `paper-simulink` with `from` replaced by `to` (or `to` appended when `from` is empty),
/// written as `dir/name.toml`.
fn variant(dir: &Path, name: &str, from: &str, to: &str) -> PathBuf {
    let text = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let text = if from.is_empty() {
        format!("{text}\n{to}\n")
    } else {
        assert!(text.contains(from), "{from} not in paper-simulink");
        text.replacen(from, to, 1)
    };
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn a_pin_to_a_cpu_that_does_not_exist_is_refused_naming_the_usable_ones() {
    // Found trying the stack: `--pin inner=1024` aborted in CPU_SET (rc 134); `--pin inner=7` on
    // 2 cpus only warned. Refused while the arguments are parsed: nothing starts.
    let usable = igc_runtime::timing::usable_cpus();
    let past = (usable.last().unwrap() + 1).to_string();
    let sc = scenario("paper-simulink");
    for cpu in ["1024", past.as_str()] {
        let pin = format!("inner={cpu}");
        let r = quick(&["launch", s(&sc), "--pin", &pin]);
        r.assert_refused(2, &["--pin", "usable cpus are"]);
    }
    for cpu in ["-1", "99999999999999999999999", "one"] {
        let pin = format!("inner={cpu}");
        let r = quick(&["launch", s(&sc), "--pin", &pin]);
        r.assert_refused(2, &["is not a cpu number"]);
    }
}

#[test]
fn absurd_wall_clock_budgets_are_refused_before_the_set_starts() {
    // Found trying the stack: `[hil] connect_timeout_s = 1e300` and `link_timeout_ms = 1e300`
    // panicked in igc-hil; `lockstep_wait_ms = 1e-300` printed 566 000 lines in 2 s.
    let dir = out_dir("cli-budgets");
    for (table, key, v) in [
        ("hil", "connect_timeout_s", "1e300"),
        ("hil", "link_timeout_ms", "1e300"),
        ("failsafe", "lockstep_wait_ms", "1e-300"),
    ] {
        let sc = variant(&dir, key, "", &format!("[{table}]\n{key} = {v}"));
        let r = quick(&["launch", s(&sc), "--plant", "hil", "--out", s(&dir)]);
        r.assert_refused(1, &[&format!("`{table}.{key}`"), "one hour", s(&sc)]);
        assert!(
            !r.stderr.contains("launch: run"),
            "a set was started:\n{}",
            r.stderr
        );
    }
    let sc = scenario("paper-simulink");
    for t in ["1e300", "0", "nan"] {
        let r = quick(&["launch", s(&sc), "--input-timeout", t]);
        r.assert_refused(2, &["--input-timeout", "one hour"]);
    }
    let r = quick(&["launch", s(&sc), "--duration", "1e-9", "--out", s(&dir)]);
    r.assert_refused(1, &["--duration", "no plant step"]);
}

#[test]
fn a_live_view_address_that_cannot_be_served_is_refused_naming_the_flag() {
    let sc = scenario("paper-simulink");
    let dir = out_dir("cli-foxglove");
    for addr in [
        "x",
        "127.0.0.1",
        "127.0.0.1:99999",
        "localhost:http-alt-nope",
    ] {
        let r = quick(&["launch", s(&sc), "--foxglove", addr, "--out", s(&dir)]);
        r.assert_refused(1, &[&format!("--foxglove {addr}"), "HOST:PORT"]);
        assert!(!r.stderr.contains("launch: run"), "{}", r.stderr);
    }
}

#[test]
fn a_run_too_long_to_hold_is_refused_at_once_saying_why() {
    // Found trying the stack: `--duration 1e7` and `plant_hz = 1e9` aborted with `memory
    // allocation of 456000000456 bytes failed` and an empty log.
    let dir = out_dir("cli-long");
    let sc = scenario("paper-simulink");
    let out = dir.join("run");
    let r = quick(&["sim", s(&sc), "--duration", "1e7", "--out", s(&out)]);
    r.assert_refused(
        1,
        &["log rows", "GiB", "shorten --duration", "rates.log_every"],
    );
    assert!(r.took < Duration::from_secs(5), "{:?}", r.took);
    assert!(!out.join("log.csv").exists(), "a log was started");
    let fast = variant(&dir, "fast", "", "[rates]\nplant_hz = 1e9\nouter_hz = 1e8");
    let r = quick(&["sim", s(&fast), "--out", s(&out)]);
    r.assert_refused(1, &["`rates.plant_hz`", "got 1000000000"]);
}

#[test]
fn rates_and_gains_that_give_no_or_no_finite_flight_are_refused() {
    // Found trying the stack: `plant_hz = 0.001` ran 0 steps, "the log is empty", exit 0;
    // `k_w = 1e300` wrote NaN rows, exit 0.
    let dir = out_dir("cli-rates");
    let out = dir.join("run");
    let slow = variant(
        &dir,
        "slow",
        "",
        "[rates]\nplant_hz = 0.001\nouter_hz = 0.001",
    );
    let r = quick(&["sim", s(&slow), "--out", s(&out)]);
    r.assert_refused(1, &["`rates.plant_hz`"]);
    let wild = variant(&dir, "wild", "k_w = 200.0", "k_w = 1e300");
    let r = quick(&["sim", s(&wild), "--out", s(&out)]);
    r.assert_refused(1, &["`gains.k_w`", "at most 1e6"]);
    // Gains within bounds that the law still cannot fly at this rate: the run stops at the
    // first state that is not finite, and says when.
    let coarse = variant(
        &dir,
        "coarse",
        "",
        "[rates]\nplant_hz = 1\nouter_hz = 1\nlog_every = 1",
    );
    let r = quick(&["sim", s(&coarse), "--out", s(&out), "--no-plots", "--quiet"]);
    r.assert_refused(1, &["diverged", "not finite at t = ", "log.csv"]);
    assert!(!r.stdout.contains("NaN"), "{}", r.stdout);
}

#[test]
fn bench_counts_outside_their_range_are_refused() {
    // Found trying the stack: `igc bench S --samples 0` indexed an empty vector.
    let sc = scenario("paper-simulink");
    for (flag, v) in [
        ("--samples", "0"),
        ("--samples", "1000001"),
        ("--runs", "0"),
    ] {
        let r = quick(&["bench", s(&sc), flag, v]);
        r.assert_refused(2, &[flag, "from 1 to"]);
    }
}

#[test]
fn field_points_that_are_not_points_are_errors_naming_file_and_line() {
    // Found trying the stack: a bad first row was taken for a header (no output, exit 0); a
    // `;`-separated file printed nothing, exit 0; `x = 1e300` gave F = 0.
    let dir = out_dir("cli-field");
    let sc = scenario("paper-simulink");
    let points = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let cases = [
        ("bad-first.csv", "1,2,abc,0\n3,4,5,0\n", ":1: column 3 (z)"),
        (
            "semicolons.csv",
            "1;2;3;0\n4;5;6;0\n",
            ":1: expected 4 comma-separated",
        ),
        (
            "far.csv",
            "x,y,z,t\n0,0,0,0\n1e300,0,0,0\n",
            ":3: column 1 (x): 1e300 is out of range",
        ),
        ("short.csv", "1,2,3\n", ":1: expected 4 numbers"),
        ("empty.csv", "", ": no points"),
        ("header-only.csv", "x,y,z,t\n", ": no points"),
        (
            "nan.csv",
            "0,0,nan,0\n",
            ":1: column 3 (z): nan is out of range",
        ),
    ];
    for (name, text, words) in cases {
        let p = points(name, text);
        let r = quick(&["field", s(&sc), "--points", s(&p)]);
        r.assert_refused(1, &[&format!("{}{words}", p.display())]);
    }
    let r = quick(&["field", s(&sc), "--points", s(&dir.join("none.csv"))]);
    r.assert_refused(1, &["none.csv: cannot read"]);
    // A header naming the columns, comments, and rows: one output row each.
    let p = points("good.csv", "# probe\nx, y, z, t\n20,-10,5,0\n0,0,0,1.5\n");
    let r = quick(&["field", s(&sc), "--points", s(&p)]);
    r.assert_sane();
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let lines: Vec<&str> = r.stdout.lines().collect();
    assert_eq!(lines.len(), 3, "{}", r.stdout);
    assert!(lines[0].starts_with("x,y,z,t,Fx"), "{}", r.stdout);
    assert!(lines[1].starts_with("20,-10,5,0,"), "{}", r.stdout);
}

#[test]
fn field_at_a_time_the_curve_is_undefined_is_refused_naming_the_curve_and_the_time() {
    // Found trying the stack: `x = "2*sin(0.5*t)/(t-5)"` at t = 5 printed F = 0,0,0 and
    // dist = inf, exit 0 (the file's curve is checked at t = 0 only).
    let dir = out_dir("cli-field-undefined");
    let sc = variant(
        &dir,
        "undefined",
        "x = \"2*sin(0.5*t) + 0.05*(10*cos(s))^2\"",
        "x = \"2*sin(0.5*t)/(t-5)\"",
    );
    let points = dir.join("points.csv");
    std::fs::write(&points, "x,y,z,t\n20,-10,5,0\n20,-10,5,5\n").unwrap();
    let r = quick(&["field", s(&sc), "--points", s(&points)]);
    r.assert_refused(
        1,
        &[
            &format!("{}:3: no field at t = 5 s", points.display()),
            "curve x = `2*sin(0.5*t)/(t-5)`",
        ],
    );
    assert!(!r.stdout.contains("inf"), "{}", r.stdout);
    // Defined at other times: the same curve answers there.
    std::fs::write(&points, "20,-10,5,0\n20,-10,5,4.5\n").unwrap();
    let r = quick(&["field", s(&sc), "--points", s(&points)]);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    assert_eq!(r.stdout.lines().count(), 3, "{}", r.stdout);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The 1-based line of the last line of `path` that is `line`.
fn line_in(path: &Path, line: &str) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    lines
        .iter()
        .rposition(|l| *l == line)
        .unwrap_or_else(|| panic!("{line} not in {}", path.display()))
        + 1
}

#[test]
fn a_scripted_change_that_is_wrong_is_named_by_its_entry_key_file_and_line() {
    // Found trying the stack: `lambda = 0.9` was reported as `field.d_in`, `value = "6"` as
    // `value`, and a change after the end of the run was accepted.
    let dir = out_dir("cli-param");
    let change = |at: &str, name: &str, value: &str| {
        format!("[[param]]\nat = {at}\nname = \"{name}\"\nvalue = {value}\n")
    };
    let cases = [
        (
            "lambda",
            change("5.0", "lambda", "0.9"),
            "value = 0.9",
            "`param[0].value`: `lambda` = 0.9 at 5 s: lambda < d_in < d_in0",
        ),
        (
            "string",
            change("5.0", "k_v", "\"6\""),
            "value = \"6\"",
            "`param[0].value`: ",
        ),
        (
            "late",
            change("5.0", "k_v", "6.0") + &change("150.0", "k_v", "7.0"),
            "at = 150.0",
            "`param[1].at`: 150 s is after the end of the run (`duration` = 100 s)",
        ),
    ];
    for (name, tables, line, words) in cases {
        let sc = variant(&dir, name, "", &tables);
        let at = format!("{}:{}: {words}", sc.display(), line_in(&sc, line));
        let r = quick(&[
            "sim",
            s(&sc),
            "--out",
            s(&dir.join("run")),
            "--duration",
            "0.1",
        ]);
        r.assert_refused(1, &[&at]);
        assert!(!r.stderr.contains("field.d_in"), "{}", r.stderr);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn hop_bench_is_bounded_and_every_benchmark_output_is_checked_before_it_runs() {
    // Found trying the stack: `hop-bench --samples 18446744073709551615` ran until killed, and
    // `--json` into a missing directory failed after the whole benchmark.
    let dir = out_dir("cli-bench-out");
    let sc = scenario("paper-simulink");
    for (flag, v) in [
        ("--samples", "18446744073709551615"),
        ("--samples", "1000001"),
        ("--samples", "0"),
        ("--warmup", "18446744073709551615"),
    ] {
        let r = quick(&["hop-bench", flag, v]);
        r.assert_refused(1, &[&format!("{flag}: must be a whole number from")]);
        assert!(r.took < Duration::from_secs(5), "{:?}", r.took);
    }
    let missing = dir.join("no-such-dir").join("hops.json");
    let shown = format!("--json {}: the directory", missing.display());
    let r = quick(&["hop-bench", "--samples", "1", "--json", s(&missing)]);
    r.assert_refused(1, &[&shown, "does not exist"]);
    assert!(
        !r.stderr.contains("hop-bench [1/"),
        "refused before any row:\n{}",
        r.stderr
    );
    let r = quick(&["bench", s(&sc), "--json", s(&missing)]);
    r.assert_refused(1, &[&shown, "does not exist"]);
    assert!(
        r.took < Duration::from_secs(5),
        "before the benchmark: {:?}",
        r.took
    );
    let file = dir.join("a-file");
    std::fs::write(&file, "").unwrap();
    let r = quick(&["rt-bench", s(&sc), "--out", s(&file.join("bench"))]);
    r.assert_refused(
        1,
        &[&format!(
            "--out {}: cannot create",
            file.join("bench").display()
        )],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_absurd_description_is_refused() {
    // Found trying the stack: a 10 KB description made the figures take 17 s (100 KB: over
    // 100 s). Long ones are refused; the title is cut to the figure (plots.rs tests it).
    let dir = out_dir("cli-description");
    let long = "y".repeat(10_000);
    let sc = variant(
        &dir,
        "long",
        "description = \"Paper, Section V-A: time-varying curve, disturbance at 50 s\"",
        &format!("description = \"{long}\""),
    );
    let r = quick(&["sim", s(&sc), "--out", s(&dir), "--duration", "0.1"]);
    r.assert_refused(
        1,
        &[
            "`description`",
            "10000 characters",
            &format!("{}:4", s(&sc)),
        ],
    );
}

#[test]
fn an_output_that_cannot_be_written_names_the_file() {
    // Found trying the stack: a full disk said `No space left on device`, no file named; `--out`
    // on a file said `File exists`.
    let dir = out_dir("cli-disk");
    let sc = scenario("paper-simulink");
    let mnt = dir.join("tmpfs");
    std::fs::create_dir_all(&mnt).unwrap();
    // A 64 KiB tmpfs in a mount namespace of its own (gone with it): a full disk.
    let script = r#"
        mount -t tmpfs -o size=64k igc-test "$1" || exit 97
        exec timeout -s KILL 60 "$2" sim "$3" --out "$1/run" --no-plots --quiet
    "#;
    let started = Instant::now();
    let done = Command::new("unshare")
        .args([
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
            script,
            "sh",
        ])
        .arg(&mnt)
        .arg(igc())
        .arg(&sc)
        .output()
        .unwrap();
    let took = started.elapsed();
    let stderr = String::from_utf8_lossy(&done.stderr);
    // The test command runs as root with util-linux (tools/test installs it): the tmpfs is
    // there, and its absence is a broken precondition, not a pass.
    assert_ne!(
        done.status.code(),
        Some(97),
        "this test needs a tmpfs in a mount namespace (`unshare --mount`, as root, util-linux): \
         {stderr}"
    );
    {
        let log = mnt.join("run/log.csv");
        assert_eq!(done.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains(&format!("{}: cannot write", log.display()))
                && stderr.contains("No space left"),
            "{stderr}"
        );
        assert!(!stderr.contains("panicked"), "{stderr}");
        // It stops at the first failed write, not at the end of the run.
        assert!(took < Duration::from_secs(10), "{took:?}");
    }

    let file = dir.join("a-file");
    std::fs::write(&file, "").unwrap();
    let r = quick(&["sim", s(&sc), "--out", s(&file), "--duration", "0.1"]);
    r.assert_refused(1, &[&format!("--out {}: is a file", file.display())]);
    let below = file.join("run");
    let r = quick(&["sim", s(&sc), "--out", s(&below), "--duration", "0.1"]);
    r.assert_refused(1, &[&format!("{} is a file", file.display())]);
}

// ---- the property test -------------------------------------------------------------------

/// xorshift64*: a fixed seed gives the same cases on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn pick<'a>(&mut self, items: &[&'a str]) -> &'a str {
        items[self.below(items.len())]
    }

    fn chance(&mut self, percent: u64) -> bool {
        self.next() % 100 < percent
    }
}

/// Numbers a user (or a slipped finger) might type.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "0.05",
    "0.1",
    "2",
    "1e-300",
    "1e-9",
    "1e300",
    "-1e300",
    "1e7",
    "nan",
    "inf",
    "-inf",
    "NaN",
    "18446744073709551616",
    "abc",
    "",
    " ",
    "1,5",
    "0x10",
    "1e",
    "5e-3",
];
const COUNTS: &[&str] = &[
    "0",
    "1",
    "3",
    "-1",
    "1000000",
    "1000001",
    "1e9",
    "abc",
    "",
    "18446744073709551616",
];
const PROCESSES: &[&str] = &[
    "plant",
    "estimator",
    "guidance",
    "outer",
    "inner",
    "recorder",
    "gcs",
    "PLANT",
    "",
    "=",
];
const JUNK: &[&str] = &[
    "--",
    "-",
    "--help",
    "--version",
    "--bogus",
    "-x",
    "é",
    "\u{7f}",
    "sim",
    "--out",
    "--duration",
];

/// The files the cases use: short scenarios, broken ones, points files, a file where a
/// directory goes.
struct Files {
    dir: PathBuf,
    scenarios: Vec<String>,
    points: Vec<String>,
    outs: Vec<String>,
}

impl Files {
    fn new(dir: &Path) -> Files {
        let short = |name: &str, to: &str| {
            let p = variant(dir, name, "duration = 100.0", to);
            p.to_str().unwrap().to_string()
        };
        let mut scenarios = vec![
            short("short", "duration = 0.05"),
            short("short-obstacles", "duration = 0.05\n[[obstacle]]\nshape = { type = \"ball\", radius = 1.0 }\nposition = [20.0, -10.0, 5.0]"),
            short("tiny-rate", "duration = 0.05\n[rates]\nplant_hz = 1\nouter_hz = 1"),
            short("bad-key", "duration = 0.05\nduratoin = 1"),
            short("exponent", "duration = 0.05\n[field]\nlambda = 6e-1"),
        ];
        let write = |name: &str, bytes: &[u8]| {
            let p = dir.join(name);
            std::fs::write(&p, bytes).unwrap();
            p.to_str().unwrap().to_string()
        };
        scenarios.push(write("empty.toml", b""));
        scenarios.push(write("binary.toml", &[0xff, 0xfe, 0, 1, 2]));
        scenarios.push(dir.join("missing.toml").to_str().unwrap().to_string());
        scenarios.push(dir.to_str().unwrap().to_string());
        scenarios.push(s(&scenario("paper-simulink")).to_string());
        let points = vec![
            write("p-good.csv", b"x,y,z,t\n20,-10,5,0\n0,0,0,1\n"),
            write("p-bad.csv", b"1,2,abc,0\n"),
            write("p-semi.csv", b"1;2;3;4\n"),
            write("p-far.csv", b"1e300,0,0,0\n"),
            write("p-empty.csv", b""),
            write("p-binary.csv", &[0xff, b',', 0xfe, b'\n']),
            write("p-ragged.csv", b"1,2,3,4,5\n1\n"),
            dir.join("p-missing.csv").to_str().unwrap().to_string(),
        ];
        let a_file = write("a-file", b"");
        let outs = vec![
            dir.join("out").to_str().unwrap().to_string(),
            a_file.clone(),
            format!("{a_file}/below"),
            String::new(),
        ];
        Files {
            dir: dir.to_path_buf(),
            scenarios,
            points,
            outs,
        }
    }

    /// One of the files, or (a third of the time) the short scenario with one or two values
    /// replaced by numbers a user might type, so that the commands run on odd but valid values
    /// too. `long_ok`: the duration may be among them (`igc sim` refuses what it cannot hold;
    /// `igc bench` runs whatever it is given, for as long as that takes).
    fn scenario(&self, rng: &mut Rng, long_ok: bool) -> String {
        if rng.chance(67) {
            return self.scenarios[rng.below(self.scenarios.len())].clone();
        }
        let text = std::fs::read_to_string(&self.scenarios[0]).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        for _ in 0..1 + rng.below(2) {
            let numeric: Vec<usize> = (0..lines.len())
                .filter(|&i| {
                    lines[i].split_once(" = ").is_some_and(|(k, v)| {
                        v.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '[')
                            && (long_ok || k != "duration")
                    })
                })
                .collect();
            let i = numeric[rng.below(numeric.len())];
            let key = lines[i].split_once(" = ").unwrap().0.to_string();
            let v = if rng.chance(50) {
                rng.pick(NUMBERS)
            } else {
                rng.pick(&["0.5", "3", "1e3", "1e5", "1e6", "1e9", "1e-3", "50", "-5"])
            };
            lines[i] = if lines[i].contains('[') && rng.chance(70) {
                format!("{key} = [{v}, {v}, {v}]")
            } else {
                format!("{key} = {v}")
            };
        }
        if rng.chance(30) {
            let table = rng.pick(&[
                "[rates]\nplant_hz = 1e4\nouter_hz = 100",
                "[rates]\nlog_every = 1",
                "[rates]\nplant_substeps = 50",
                "[field]\nmax_field_rate = 1e9",
                "[control]\nmax_thrust = 1e-3",
                "[failsafe]\nhold_s = 0",
            ]);
            lines.push(table.to_string());
        }
        let path = self.dir.join("mutant.toml");
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        path.to_str().unwrap().to_string()
    }
}

/// One random argument vector for `igc`. `launch` always carries an argument that the checks
/// refuse before any process starts (so nothing flies); `sim` and `bench` run short scenarios
/// or refused durations.
fn case(rng: &mut Rng, f: &Files) -> Vec<String> {
    let mut a: Vec<String> = Vec::new();
    let push = |a: &mut Vec<String>, items: &[&str]| a.extend(items.iter().map(|s| s.to_string()));
    match rng.below(5) {
        0 => {
            push(&mut a, &["launch"]);
            a.push(f.scenario(rng, true));
            let poison = rng.below(4);
            match poison {
                0 => push(
                    &mut a,
                    &[
                        "--duration",
                        rng.pick(&["0", "-1", "nan", "inf", "1e300", "1e-9"]),
                    ],
                ),
                1 => {
                    let pin = format!("{}={}", rng.pick(PROCESSES), rng.pick(COUNTS));
                    // The pin may be a valid one: a refused duration too.
                    push(&mut a, &["--pin", &pin, "--duration", "0"]);
                }
                2 => push(
                    &mut a,
                    &[
                        "--input-timeout",
                        rng.pick(&["0", "-1", "nan", "1e300", "abc"]),
                    ],
                ),
                _ => push(&mut a, &["--clock", rng.pick(&["fast", "", "LOCKSTEP"])]),
            }
            for _ in 0..rng.below(4) {
                match rng.below(8) {
                    0 => push(&mut a, &["--clock", rng.pick(&["lockstep", "realtime"])]),
                    1 => push(&mut a, &["--plant", rng.pick(&["sim", "hil", "x"])]),
                    2 => push(
                        &mut a,
                        &["--link", rng.pick(&["tcpout:127.0.0.1:1", "x", ""])],
                    ),
                    3 => push(&mut a, &["--no-rt"]),
                    4 => push(&mut a, &["--telemetry"]),
                    5 => push(&mut a, &["--run-id", rng.pick(&["r", "", "a/b", "é"])]),
                    6 => {
                        push(&mut a, &["--foxglove"]);
                        if rng.chance(70) {
                            let addr = ["127.0.0.1:0", "x", "", "127.0.0.1:99999", "[::1]:0"];
                            push(&mut a, &[rng.pick(&addr)]);
                        }
                    }
                    _ => push(&mut a, &["--no-plots"]),
                }
            }
            a.push("--out".into());
            a.push(f.dir.join("launch").to_str().unwrap().to_string());
        }
        1 => {
            push(&mut a, &["sim"]);
            a.push(f.scenario(rng, true));
            // The shipped scenario is 100 s: short or refused durations only.
            let shipped = a[1].ends_with("paper-simulink.toml");
            if shipped || rng.chance(50) {
                let d = if rng.chance(50) {
                    rng.pick(&["0.05", "0.02", "0.2", "1e-3"])
                } else {
                    rng.pick(&["0", "-1", "nan", "1e7", "1e300", "1e-9", "abc", "1e-3"])
                };
                push(&mut a, &["--duration", d]);
            }
            if rng.chance(80) {
                push(&mut a, &["--no-plots"]);
            }
            if rng.chance(70) {
                push(&mut a, &["--quiet"]);
            }
            a.push("--out".into());
            a.push(f.outs[rng.below(f.outs.len())].clone());
        }
        2 => {
            push(&mut a, &["field"]);
            a.push(f.scenario(rng, true));
            if rng.chance(90) {
                a.push("--points".into());
                a.push(f.points[rng.below(f.points.len())].clone());
            }
        }
        3 => {
            push(&mut a, &["bench"]);
            let sc = f.scenario(rng, false);
            let shipped = sc.ends_with("paper-simulink.toml");
            a.push(sc);
            let samples = if rng.chance(50) {
                "100"
            } else {
                rng.pick(COUNTS)
            };
            push(&mut a, &["--samples", samples]);
            // Whole runs of the 100 s scenario take a while: refused counts only there.
            let runs = if shipped {
                rng.pick(&["0", "abc", "1001"])
            } else {
                rng.pick(&["0", "1", "3", "-1", "1001", "abc", ""])
            };
            push(&mut a, &["--runs", runs]);
        }
        _ => {
            // Anything: junk, numbers, a subcommand in the wrong place (never `launch` or
            // `rt-bench`: with their defaults they would run).
            for _ in 0..rng.below(5) {
                match rng.below(3) {
                    0 => push(&mut a, &[rng.pick(JUNK)]),
                    1 => push(&mut a, &[rng.pick(NUMBERS)]),
                    _ => push(&mut a, &[rng.pick(&["field", "bench", "sim"])]),
                }
            }
        }
    }
    // Now and then a number or junk anywhere after the subcommand (not into a launch: it could
    // take the place of the refused argument).
    if rng.chance(15) && a.len() > 1 && a[0] != "launch" {
        let at = 1 + rng.below(a.len() - 1);
        let junk = if rng.chance(50) {
            rng.pick(NUMBERS)
        } else {
            rng.pick(JUNK)
        };
        a.insert(at, junk.to_string());
    }
    a
}

/// Runs random argument vectors for `budget`; returns how many ran. Every one must end within
/// its deadline without a panic, an abort or a signal, and a failure must say why.
fn fuzz_for(budget: Duration, seed: u64) -> usize {
    let dir = out_dir(&format!("cli-fuzz-{seed}"));
    let files = Files::new(&dir);
    let mut rng = Rng(seed);
    let started = Instant::now();
    let mut n = 0;
    let mut codes = std::collections::BTreeMap::new();
    while started.elapsed() < budget {
        let args = case(&mut rng, &files);
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = igc_run(&refs, Duration::from_secs(60));
        r.assert_sane();
        if refs.first() == Some(&"launch") {
            assert_ne!(r.code, Some(0), "a launch was not refused: {refs:?}");
            assert!(
                !r.stderr.contains("launch: run"),
                "a set started: {refs:?}\n{}",
                r.stderr
            );
        }
        *codes.entry(r.code).or_insert(0usize) += 1;
        n += 1;
    }
    println!(
        "cli fuzz: {n} cases in {:?}, seed {seed:#x}, exit codes {codes:?}, 0 panics",
        started.elapsed()
    );
    let _ = std::fs::remove_dir_all(&dir);
    n
}

#[test]
fn random_argument_vectors_never_panic() {
    let secs: u64 = std::env::var("IGC_CLI_FUZZ_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4);
    let n = fuzz_for(Duration::from_secs(secs), 0x0016_cc11_f022);
    assert!(n >= 10, "only {n} cases ran");
}

#[test]
fn a_scenario_with_sensors_is_refused_where_the_set_cannot_fly_its_estimator() {
    // The set's own plant flies [sensors] on its estimator (`process_set`); a split set does not
    // carry the truth between its parts, and over the bridge only the estimator on the peer's
    // sensors reads them: neither may fly the truth in their place without a word.
    let dir = out_dir("cli-sensors");
    let sc = scenario("paper-simulink-quad-x-rtk");
    let r = quick(&[
        "launch",
        s(&sc),
        "--part",
        "vehicle",
        "--zenoh",
        "tcp/127.0.0.1:1",
        "--run-id",
        "cli-sensors",
        "--out",
        s(&dir),
    ]);
    r.assert_refused(1, &["[sensors] with --part", "igc/truth", s(&sc)]);
    // Over the bridge too: the estimator's process has no part yet.
    let r = quick(&[
        "launch",
        s(&sc),
        "--plant",
        "hil",
        "--part",
        "vehicle",
        "--zenoh",
        "tcp/127.0.0.1:1",
        "--run-id",
        "cli-sensors-hil",
        "--out",
        s(&dir),
    ]);
    r.assert_refused(1, &["[sensors] with --part", "igc-estimator", s(&sc)]);
    // Over the bridge [sensors] make the estimator the default; a filter of the peer's state
    // written beside them is refused.
    std::fs::create_dir_all(&dir).unwrap();
    let on_state = dir.join("rtk-on-the-state.toml");
    let text = std::fs::read_to_string(&sc).unwrap() + "\n[hil]\nstate_filter = \"kalman\"\n";
    std::fs::write(&on_state, text).unwrap();
    let r = quick(&[
        "launch",
        s(&on_state),
        "--plant",
        "hil",
        "--out",
        s(&dir.join("o")),
    ]);
    r.assert_refused(
        1,
        &[
            "[sensors]",
            "hil.state_filter = \"estimator\"",
            s(&on_state),
        ],
    );
    assert!(
        !r.stderr.contains("launch: run"),
        "a set was started:\n{}",
        r.stderr
    );
    // The peer's HIL_SENSOR steps the set: an IMU at another rate than the plant's is refused.
    let slow_imu = dir.join("rtk-slow-imu.toml");
    let text = std::fs::read_to_string(&sc).unwrap().replacen(
        "preset = \"icm-42688-p\"",
        "preset = \"icm-42688-p\"\nrate_hz = 500.0",
        1,
    );
    std::fs::write(&slow_imu, text).unwrap();
    let out = dir.join("o");
    let r = quick(&["launch", s(&slow_imu), "--plant", "hil", "--out", s(&out)]);
    r.assert_refused(
        1,
        &[
            "sensors.imu.rate_hz = 500",
            "rates.plant_hz = 1000",
            s(&slow_imu),
        ],
    );
}
