//! The life of a run as a user drives it: run ids used again, output directories shared or
//! holding other files, two launches at once, a full disk, a scenario edited mid-run, bad flags,
//! a run cut short, another user. Short lockstep launches (a few seconds of plant time). Needs
//! the release binaries: `cargo build --release --bins`.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails (the
//! guards' `Drop`); the launcher's children also get SIGTERM if the launcher dies.

use igc_integration_tests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn simulink() -> String {
    scenario("paper-simulink").to_str().unwrap().to_string()
}

/// Launches `args` into `out`, waits for the end; the exit code and the launcher's stderr.
fn launch(args: &[&str], out: &Path) -> (i32, String) {
    let mut l = Launch::start(args, out);
    let code = l.wait(Duration::from_secs(60));
    (code, l.stderr_text())
}

/// The plant times of `log.csv`'s rows (its first column), s.
fn row_times(out: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(out.join("log.csv")).unwrap();
    assert!(text.ends_with('\n'), "a partial last line");
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let fields = header.split(',').count();
    lines
        .map(|l| {
            assert_eq!(l.split(',').count(), fields, "a line cut short: {l}");
            l.split(',').next().unwrap().parse().unwrap()
        })
        .collect()
}

/// The run id the launcher printed (`launch: run ID, ...`).
fn run_id(text: &str) -> String {
    text.lines()
        .find_map(|l| l.strip_prefix("launch: run "))
        .and_then(|rest| rest.split(',').next())
        .unwrap_or_else(|| panic!("no run id in:\n{text}"))
        .to_string()
}

/// The `N s simulated` figure of the launcher's report.
fn simulated(text: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix("launch: ")?.split_once(" s simulated"))
        .and_then(|(t, _)| t.parse().ok())
        .unwrap_or_else(|| panic!("no `s simulated` line in:\n{text}"))
}

/// The report says the run ended early, at the plant time of its `simulated` line `t` (which
/// is rounded to 0.1 s).
fn assert_early_end_at(text: &str, t: f64) {
    let early: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("launch: FAILED: the run ended early: "))
        .and_then(|l| l.strip_suffix(" s of 1000.000 s simulated"))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no early end of a 1000 s run reported:\n{text}"));
    // Half the rounding step, inclusive: 2.350 s prints as 2.3 (and 2.35 - 2.3 > 0.05 in f64).
    assert!(
        (early - t).abs() <= 0.05 + 1e-9,
        "{early} s vs {t} s:\n{text}"
    );
}

/// 200 rows from t = 0 in steps of 10 ms: a fresh 2 s recording.
fn assert_fresh_2_s_log(out: &Path, text: &str) {
    let t = row_times(out);
    assert_eq!(t.len(), 200, "{text}");
    assert_eq!(t[0], 0.0);
    assert!(
        t.windows(2).all(|w| w[1] > w[0]),
        "time jumps back:\n{text}"
    );
    let rec = json(&out.join("recorder.json"));
    assert_eq!(rec["recorder_starts"].as_u64(), Some(1), "{rec}");
    assert!(!text.contains("appending"), "{text}");
}

/// No flag error may reach the user as a usage text, a panic or a library's type name.
fn assert_plain_error(text: &str) {
    for raw in ["Usage", "panicked", "Error::", "Failure::", "InternalError"] {
        assert!(!text.contains(raw), "`{raw}` in:\n{text}");
    }
}

#[test]
fn bad_flags_fail_at_once_with_one_error_naming_the_flag() {
    let _serial = serial();
    let out = out_dir("flags");
    let long = "x".repeat(100);
    let cases: [(&[&str], &str); 10] = [
        (&["--duration", "0"], "--duration"),
        (&["--duration", "nan"], "--duration"),
        (&["--duration", "inf"], "--duration"),
        (&["--duration=-1"], "--duration"),
        (&["--input-timeout", "inf"], "--input-timeout"),
        (&["--input-timeout", "1e30"], "--input-timeout"),
        (&["--run-id", "ünï"], "--run-id"),
        (&["--run-id", &long], "at most 64"),
        (&["--telemetry", "bogus"], "--telemetry"),
        (&["--telemetry", "udpout:127.0.0.1"], "--telemetry"),
    ];
    let sc = simulink();
    for (flags, named) in cases {
        let mut args = vec![sc.as_str(), "--no-plots"];
        args.extend_from_slice(flags);
        let t = Instant::now();
        let (code, text) = launch(&args, &out);
        // The launcher's own checks exit 1 with one `igc:` line; clap's exit 2 with its usage
        // hint after the one error line.
        assert!(code == 1 || code == 2, "{flags:?}: exit {code}:\n{text}");
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "{flags:?}: not at once"
        );
        assert!(
            !text.contains("processes "),
            "{flags:?}: processes started:\n{text}"
        );
        let errors: Vec<&str> = text
            .lines()
            .filter(|l| l.starts_with("igc: ") || l.starts_with("error: "))
            .collect();
        assert_eq!(errors.len(), 1, "{flags:?}: one error:\n{text}");
        assert!(errors[0].contains(named), "{flags:?}:\n{text}");
        if code == 2 {
            assert!(
                errors[0].starts_with("error: invalid value"),
                "{flags:?}:\n{text}"
            );
        }
        assert_plain_error(&text);
    }
    assert!(
        !out.join("run.json").exists(),
        "a refused launch takes no directory"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_id_used_again_starts_a_fresh_recording() {
    let _serial = serial();
    let out = out_dir("again");
    let id = format!("tagain{}", std::process::id());
    let sc = simulink();
    let args = [
        sc.as_str(),
        "--duration",
        "2",
        "--no-plots",
        "--run-id",
        &id,
    ];
    for n in 0..2 {
        let (code, text) = launch(&args, &out);
        assert_eq!(code, 0, "launch {n}:\n{text}");
        assert_fresh_2_s_log(&out, &text);
        assert!(
            text.contains("launch: 2.0 s simulated"),
            "what ran:\n{text}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

/// Every container's launcher can be pid 1: default run ids must still differ.
#[test]
fn default_run_ids_differ_between_launches_with_the_same_pid() {
    let _serial = serial();
    let out = out_dir("pid1");
    let mut ids = Vec::new();
    for n in 0..2 {
        let stderr = out.join(format!("launch{n}.stderr"));
        // A pid namespace of its own: the launcher is pid 1 there. Killed with it (`--kill-child`)
        // if this test gives up on it; the set inside dies with its pid 1.
        let mut child = Command::new("unshare")
            .args(["--pid", "--fork", "--kill-child", "--mount-proc"])
            .arg(igc())
            .args([
                "launch",
                &simulink(),
                "--duration",
                "2",
                "--no-plots",
                "--out",
            ])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        let code = wait_or_kill(&mut child, Duration::from_secs(60));
        let text = std::fs::read_to_string(&stderr).unwrap();
        // The test command runs as root with util-linux (tools/test installs it): a pid
        // namespace is there, and its absence is a broken precondition, not a pass.
        assert!(
            !(code != 0 && text.contains("unshare:")),
            "this test needs a pid namespace (`unshare --pid`, as root, util-linux): {text}"
        );
        assert_eq!(code, 0, "launch {n}:\n{text}");
        assert_fresh_2_s_log(&out, &text);
        let id = run_id(&text);
        assert!(id.starts_with("r1-"), "pid 1 in its namespace: {id}");
        ids.push(id);
    }
    assert_ne!(ids[0], ids[1]);
    let _ = std::fs::remove_dir_all(&out);
}

/// Waits for `child` up to `timeout`, then kills it by pid; its exit code (-1: killed).
fn wait_or_kill(child: &mut Child, timeout: Duration) -> i32 {
    let t = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code().unwrap_or(-1);
        }
        if t.elapsed() > timeout {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{:?} did not end within {timeout:?}", child.id());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every file of `dir` (relative paths), but for `except`.
fn files(dir: &Path, except: &[&str]) -> Vec<String> {
    let mut all = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if e.file_type().unwrap().is_dir() {
            for f in files(&e.path(), &[]) {
                all.push(format!("{name}/{f}"));
            }
        } else if !except.contains(&name.as_str()) {
            all.push(name);
        }
    }
    all.sort();
    all
}

/// `name` against a `run.json` pattern (`*`: any run of characters within one name).
fn matches(pattern: &str, name: &str) -> bool {
    let (pdir, pfile) = pattern.rsplit_once('/').unwrap_or(("", pattern));
    let (ndir, nfile) = name.rsplit_once('/').unwrap_or(("", name));
    if pdir != ndir {
        return false;
    }
    match pfile.split_once('*') {
        None => pfile == nfile,
        Some((a, b)) => {
            nfile.len() >= a.len() + b.len() && nfile.starts_with(a) && nfile.ends_with(b)
        }
    }
}

#[test]
fn a_new_run_replaces_only_the_previous_runs_outputs() {
    let _serial = serial();
    let out = out_dir("outputs");
    let mine = [
        "notes.txt",
        "failsafe/mine.txt",
        "latency/mine.txt",
        "run.csv",
    ];
    for f in mine {
        let p = out.join(f);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, "the user's").unwrap();
    }
    let sc = simulink();
    // With figures: every file the run leaves is one `run.json` names.
    let (code, text) = launch(&[&sc, "--duration", "2"], &out);
    assert_eq!(code, 0, "{text}");
    let outputs: Vec<String> = json(&out.join("run.json"))["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    for f in files(&out, &["launch.stderr", "run.json"]) {
        assert!(
            mine.contains(&f.as_str()) || outputs.iter().any(|p| matches(p, &f)),
            "{f}: not named in run.json {outputs:?}"
        );
    }
    for f in ["summary.json", "states.png", "run.mcap", "scenario.toml"] {
        assert!(out.join(f).exists(), "{f}:\n{text}");
    }
    // A second run that dies (its launcher killed): none of the first run's results stay
    // beside its log.
    let mut second = Launch::start(&[&sc, "--duration", "100", "--no-plots"], &out);
    second.wait_for_text("starting the clock", Duration::from_secs(30));
    second.wait_for_plant_time(&out, 0.5, Duration::from_secs(30));
    // SAFETY: the pid of the launcher this test started, not reaped yet.
    unsafe { libc::kill(second.child.id() as i32, libc::SIGKILL) };
    let _ = second.wait(Duration::from_secs(10));
    drop(second);
    for f in ["summary.json", "states.png", "errors.png", "lyapunov.png"] {
        assert!(!out.join(f).exists(), "{f} of the first run stayed");
    }
    for f in mine {
        assert_eq!(
            std::fs::read_to_string(out.join(f)).unwrap(),
            "the user's",
            "{f}"
        );
    }
    // The dead run's log is its own, from t = 0.
    assert_eq!(row_times(&out).first(), Some(&0.0));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn igc_sim_into_a_launch_directory_removes_the_launchs_outputs_and_refuses_foreign_ones() {
    let _serial = serial();
    let out = out_dir("sim-after-launch");
    let sc = simulink();
    let (code, text) = launch(&[&sc, "--duration", "1", "--no-plots"], &out);
    assert_eq!(code, 0, "{text}");
    assert!(out.join("run.mcap").exists(), "{text}");
    let sim = |dir: &Path| {
        Command::new(igc())
            .args(["sim", &sc, "--duration", "2", "--no-plots", "--out"])
            .arg(dir)
            .output()
            .unwrap()
    };
    let done = sim(&out);
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{stderr}");
    for f in ["run.mcap", "recorder.json", "latency.json", "scenario.toml"] {
        assert!(
            !out.join(f).exists(),
            "the launch's {f} stayed beside igc sim's log"
        );
    }
    assert_eq!(row_times(&out).len(), 200, "igc sim's own 2 s log");
    assert_eq!(json(&out.join("run.json"))["writer"], "igc sim");
    // A log no igc run wrote there is someone else's: refused by name, left as it was.
    let theirs = out_dir("sim-foreign");
    std::fs::write(theirs.join("log.csv"), "theirs").unwrap();
    let refused = sim(&theirs);
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("holds log.csv that no igc run wrote there"),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read_to_string(theirs.join("log.csv")).unwrap(),
        "theirs"
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&theirs);
}

#[test]
fn files_no_run_wrote_are_refused_by_name_and_left_alone() {
    let _serial = serial();
    let out = out_dir("foreign");
    for f in ["latency.json", "run.3.mcap"] {
        std::fs::write(out.join(f), "someone else's").unwrap();
    }
    let (code, text) = launch(&[&simulink(), "--duration", "2", "--no-plots"], &out);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains(&out.display().to_string()) && text.contains("latency.json and run.3.mcap"),
        "{text}"
    );
    assert!(!text.contains("processes "), "{text}");
    for f in ["latency.json", "run.3.mcap"] {
        assert_eq!(
            std::fs::read_to_string(out.join(f)).unwrap(),
            "someone else's"
        );
    }
    assert!(!out.join("run.json").exists());
    let _ = std::fs::remove_dir_all(&out);
}

/// A launch into a busy directory, or with a run id in use, fails at once naming the run that
/// holds it, and the running launch goes on untouched; a run `a` that ends while run `a-b`
/// runs sees none of `a-b`'s nodes as its own.
#[test]
fn a_busy_directory_or_run_id_is_refused_and_the_running_launch_goes_on() {
    let _serial = serial();
    let (da, db, dc) = (out_dir("busy-a"), out_dir("busy-b"), out_dir("busy-c"));
    let id = format!("tbusy{}", std::process::id());
    let long_id = format!("{id}-b");
    let sc = simulink();
    // The run that holds both, 3 s in real time (normal scheduling).
    let mut held = vec![
        sc.as_str(),
        "--clock",
        "realtime",
        "--no-rt",
        "--duration",
        "3",
    ];
    held.extend(["--no-plots", "--run-id", &long_id]);
    let mut holder = Launch::start(&held, &da);
    holder.wait_for_text("starting the clock", Duration::from_secs(30));
    let holder_pid = holder.child.id().to_string();
    let lockstep = [sc.as_str(), "--duration", "2", "--no-plots", "--run-id"];

    // Same directory, another run id.
    let other = format!("{id}x");
    let t = Instant::now();
    let mut args = lockstep.to_vec();
    args.push(&other);
    let mut same_dir = Command::new(igc())
        .arg("launch")
        .args(&args)
        .arg("--out")
        .arg(&da)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let code = wait_or_kill(&mut same_dir, Duration::from_secs(10));
    let mut text = String::new();
    std::io::Read::read_to_string(&mut same_dir.stderr.take().unwrap(), &mut text).unwrap();
    assert_eq!(code, 1, "{text}");
    assert!(t.elapsed() < Duration::from_secs(3), "not at once");
    assert!(
        text.contains(&da.display().to_string())
            && text.contains(&format!("in use by run {long_id}"))
            && text.contains(&holder_pid),
        "{text}"
    );

    // Same run id, another directory.
    let t = Instant::now();
    let mut args = lockstep.to_vec();
    args.push(&long_id);
    let (code, text) = launch(&args, &db);
    assert_eq!(code, 1, "{text}");
    assert!(t.elapsed() < Duration::from_secs(3), "not at once");
    assert!(
        text.contains(&format!("run id {long_id} is in use"))
            && text.contains(&format!("launcher pid {holder_pid}")),
        "{text}"
    );
    assert!(!text.contains("processes "), "{text}");

    // Run `id` ends while run `id-b` runs.
    let mut args = lockstep.to_vec();
    args.push(&id);
    let (code, text) = launch(&args, &dc);
    assert_eq!(code, 0, "{text}");
    assert!(!text.contains("left behind"), "{text}");
    assert!(
        holder.child.try_wait().unwrap().is_none(),
        "the holder was still running: the test shows nothing"
    );

    let code = holder.wait(Duration::from_secs(30));
    let text = holder.stderr_text();
    assert_eq!(code, 0, "{text}");
    let rec = json(&da.join("recorder.json"));
    assert_eq!(
        rec["topics"]["igc/state"]["count"].as_u64(),
        Some(3001),
        "{rec}"
    );
    assert_eq!(rec["recorder_starts"].as_u64(), Some(1), "{rec}");
    for d in [da, db, dc] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// The launcher inside a mount namespace of its own with `--out` on a 200 KiB tmpfs; stopped by
/// pid on drop (the launcher's, from its pid file, and the shell's).
struct FullDisk {
    shell: Child,
    dir: PathBuf,
}

impl FullDisk {
    fn launcher_pid(&self) -> Option<i32> {
        std::fs::read_to_string(self.dir.join("launcher.pid"))
            .ok()?
            .trim()
            .parse()
            .ok()
    }
}

impl Drop for FullDisk {
    fn drop(&mut self) {
        if let Some(pid) = self.launcher_pid() {
            if parent_of(pid) == Some(self.shell.id() as i32) {
                // SAFETY: the pid of the launcher this test started, still the shell's child.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
        let _ = self.shell.kill();
        let _ = self.shell.wait();
    }
}

#[test]
fn a_full_disk_stops_the_run_with_whole_lines_and_the_file_named() {
    let _serial = serial();
    let dir = out_dir("full");
    let mnt = dir.join("tmpfs");
    std::fs::create_dir_all(&mnt).unwrap();
    // The mount lives and dies with the namespace; the results are copied out of it.
    let script = r#"
        mount -t tmpfs -o size=200k igc-test "$1" || exit 97
        "$2" launch "$3" --duration 10 --no-plots --out "$1/run" 2>"$4/launch.stderr" &
        echo $! >"$4/launcher.pid"
        wait $!
        echo $? >"$4/code"
        cp -r "$1/run" "$4/run"
    "#;
    let mut full = FullDisk {
        shell: Command::new("unshare")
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
            .arg(simulink())
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
        dir: dir.clone(),
    };
    let code = wait_or_kill(&mut full.shell, Duration::from_secs(60));
    if code == 97 || !dir.join("code").exists() {
        let mut why = String::new();
        let _ = std::io::Read::read_to_string(&mut full.shell.stderr.take().unwrap(), &mut why);
        panic!(
            "this test needs a tmpfs in a mount namespace (`unshare --mount`, as root, \
             util-linux): exit {code}: {why}"
        );
    }
    let launch_code = std::fs::read_to_string(dir.join("code")).unwrap();
    let text = std::fs::read_to_string(dir.join("launch.stderr")).unwrap();
    assert_eq!(launch_code.trim(), "1", "{text}");
    let run = dir.join("run");
    // The file whose write found the disk full is named: the log or the MCAP file, whichever
    // flush crossed the limit (the MCAP file, with its scene channels, grows the faster).
    assert!(
        ["log.csv", "run.mcap"]
            .iter()
            .any(|f| text.contains(&format!(
                "cannot write {}: No space left on device",
                mnt.join("run").join(f).display()
            ))),
        "{text}"
    );
    // Whole lines only, and as many as fitted. How many fit depends on how well the MCAP
    // file's chunks compress, which depends on how many samples each 100 ms flush holds: on a
    // loaded machine (the set slower than real time) 44 rows fitted, on a quiet one more.
    let t = row_times(&run);
    assert!(t.len() > 20, "{} rows:\n{text}", t.len());
    assert!(!text.contains("fields"), "{text}");
    // What ran is what the log holds, and the run says it ended early; no process panicked or
    // was left running.
    assert!(
        (simulated(&text) - t.last().unwrap()).abs() < 0.05,
        "{text}"
    );
    assert!(text.contains("ended early"), "{text}");
    assert_plain_error(&text);
    assert!(
        !text.contains("left behind") && !text.contains("still running"),
        "{text}"
    );
    drop(full);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_process_reads_the_runs_copy_of_the_scenario_also_after_a_restart() {
    let _serial = serial();
    let out = out_dir("copy");
    let original = std::fs::read_to_string(scenario("paper-simulink")).unwrap();
    let text = format!(
        "{original}\n[failsafe]\non_process_exit = \"restart\"\nrestart_delay_ms = 100\nhang_ms = 3000\n"
    );
    let sc = out.join("edited.toml");
    std::fs::write(&sc, &text).unwrap();
    let mut l = Launch::start(
        &[
            sc.to_str().unwrap(),
            "--clock",
            "realtime",
            "--no-rt",
            "--duration",
            "4",
            "--no-plots",
        ],
        &out,
    );
    l.wait_for_plant_time(&out, 1.0, Duration::from_secs(30));
    // The file changes mid-run; the run's copy does not.
    std::fs::write(&sc, text.replace("v_r = 2.0", "v_r = 8.0")).unwrap();
    let guidance = l.pid_of("guidance");
    assert!(l.signal_child(guidance, libc::SIGKILL));
    l.wait_for_text("launch: restarted guidance", Duration::from_secs(10));
    let (_, restarted) = l
        .all_children()
        .into_iter()
        .rfind(|(n, _)| n == "guidance")
        .unwrap();
    let cmdline = std::fs::read(format!("/proc/{restarted}/cmdline")).unwrap_or_default();
    let args: Vec<String> = cmdline
        .split(|&b| b == 0)
        .map(|a| String::from_utf8_lossy(a).into_owned())
        .collect();
    let copy = out.join("scenario.toml");
    let at = args.iter().position(|a| a == "--scenario");
    assert_eq!(
        at.and_then(|i| args.get(i + 1)).map(PathBuf::from),
        Some(copy.clone()),
        "the restarted guidance's arguments: {args:?}"
    );
    let code = l.wait(Duration::from_secs(30));
    assert_eq!(code, 0, "{}", l.stderr_text());
    assert_eq!(std::fs::read_to_string(&copy).unwrap(), text);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_cut_short_says_what_ran_and_fails() {
    let _serial = serial();
    let sc = simulink();
    // The plant alone stopped with SIGTERM: it ends the run, cleanly, at a plant time of its own.
    let out = out_dir("short-plant");
    let mut l = Launch::start(&[&sc, "--duration", "1000", "--no-plots"], &out);
    l.wait_for_plant_time(&out, 1.0, Duration::from_secs(30));
    assert!(l.signal_child(l.pid_of("plant"), libc::SIGTERM));
    let code = l.wait(Duration::from_secs(30));
    let text = l.stderr_text();
    assert_eq!(code, 1, "{text}");
    let t = simulated(&text);
    assert!((1.0..900.0).contains(&t), "{text}");
    assert_early_end_at(&text, t);
    drop(l);
    // Another process alone: it left the set, as if it had died.
    let out2 = out_dir("short-inner");
    let mut l = Launch::start(&[&sc, "--duration", "1000", "--no-plots"], &out2);
    l.wait_for_plant_time(&out2, 1.0, Duration::from_secs(30));
    let inner = l.pid_of("inner");
    assert!(l.signal_child(inner, libc::SIGTERM));
    let code = l.wait(Duration::from_secs(30));
    let text = l.stderr_text();
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains(&format!(
            "inner (pid {inner}) died: exited with code 0 before the end of the run"
        )),
        "{text}"
    );
    drop(l);
    // Ctrl-C: interrupted, with the plant time reached, not the scenario's.
    let out3 = out_dir("short-ctrl-c");
    let mut l = Launch::start_in_own_group(&[&sc, "--duration", "1e6", "--no-plots"], &out3);
    l.wait_for_plant_time(&out3, 1.0, Duration::from_secs(30));
    l.interrupt();
    let code = l.wait(Duration::from_secs(30));
    let text = l.stderr_text();
    assert_eq!(code, 130, "{text}");
    let t = simulated(&text);
    assert!((1.0..1000.0).contains(&t), "{text}");
    assert!(!text.contains("FAILED"), "{text}");
    drop(l);
    for d in [out, out2, out3] {
        let _ = std::fs::remove_dir_all(&d);
    }
}

/// iceoryx2 makes its directory mode 0750: after root ran a set, another user cannot. The
/// launcher says so and what to do, not `NodeCreationFailure::InternalError`.
#[test]
fn another_user_than_iceoryx2s_directorys_owner_is_told_why_and_what_to_do() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let _serial = serial();
    let root_dir = Path::new("/tmp/iceoryx2");
    // SAFETY: getuid(2) cannot fail.
    let uid = unsafe { libc::getuid() };
    assert_eq!(
        uid, 0,
        "this test needs root (the test command runs as root): it runs a set as root, then \
         one as nobody"
    );
    // Root's set makes the directory, as iceoryx2 does on a fresh machine.
    if !root_dir.exists() {
        let made = out_dir("iceoryx2-dir");
        let mut l = Launch::start(&[&simulink(), "--duration", "0.1", "--no-plots"], &made);
        assert_eq!(l.wait(Duration::from_secs(60)), 0, "{}", l.stderr_text());
        drop(l);
        let _ = std::fs::remove_dir_all(&made);
    }
    let meta = std::fs::metadata(root_dir)
        .unwrap_or_else(|e| panic!("{}: not made by a set run as root: {e}", root_dir.display()));
    assert!(
        meta.uid() == 0 && meta.mode() & 0o002 == 0,
        "{} must be root's and closed to others, as iceoryx2 makes it (uid {}, mode {:o}): \
         something on this machine changed it",
        root_dir.display(),
        meta.uid(),
        meta.mode() & 0o7777
    );
    let out = out_dir("nobody");
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o777)).unwrap();
    let stderr = out.join("launch.stderr");
    let mut child = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(igc())
        .args([
            "launch",
            &simulink(),
            "--duration",
            "2",
            "--no-plots",
            "--out",
        ])
        .arg(out.join("run"))
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr).unwrap())
        .spawn()
        .unwrap();
    let code = wait_or_kill(&mut child, Duration::from_secs(20));
    let text = std::fs::read_to_string(&stderr).unwrap();
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("cannot write iceoryx2's directory /tmp/iceoryx2")
            && text.contains("run as uid 0"),
        "{text}"
    );
    assert_plain_error(&text);
    assert!(!text.contains("processes "), "{text}");
    let _ = std::fs::remove_dir_all(&out);
}
