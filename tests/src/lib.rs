//! The harness of the integration tests that launch the process set: paths, output
//! directories, and [`Launch`], a running `igc launch` that is stopped by pid when dropped.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails (the
//! guard's `Drop`); the launcher's children also get SIGTERM if the launcher dies.
#![warn(missing_docs)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One process set at a time: on 2 cores, concurrent sets would measure each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the lock of the process-set tests: one set runs at a time (drop the guard to let the
/// next one run). A test that panicked while holding it does not block the others.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

/// The workspace root (the folder of `README.md` and `scenarios/`).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The workspace's target directory: `CARGO_TARGET_DIR` when set (relative to the workspace
/// root), else `target/`.
pub fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) => root().join(dir),
        None => root().join("target"),
    }
}

/// A release binary of the workspace.
pub fn bin(name: &str) -> PathBuf {
    let p = target_dir().join("release").join(name);
    assert!(
        p.exists(),
        "{} missing: run `cargo build --release --bins` first",
        p.display()
    );
    p
}

/// The release `igc` binary (panics, naming the build command, when it is not built).
pub fn igc() -> PathBuf {
    bin("igc")
}

/// The shipped scenario `scenarios/NAME.toml`.
pub fn scenario(name: &str) -> PathBuf {
    root().join(format!("scenarios/{name}.toml"))
}

/// A fresh, empty output directory for a test, under the temporary directory and named with
/// this process's pid, so that concurrent test binaries do not share one.
pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("igc-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Whether `pid` names a live process (a zombie is not).
pub fn alive(pid: i32) -> bool {
    // A zombie (dead, not yet reaped: an orphan whose new parent has not waited for it yet)
    // counts as gone.
    if let Some(state) = proc_state(pid) {
        return state != 'Z' && state != 'X';
    }
    // SAFETY: signal 0 only checks that the pid exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// A running `igc launch`, stopped by pid on drop (SIGTERM, then SIGKILL), children included.
pub struct Launch {
    /// The launcher's process.
    pub child: Child,
    /// The file the launcher's stderr goes to (`OUT/launch.stderr`).
    pub stderr: PathBuf,
}

impl Launch {
    /// Starts `igc launch ARGS --out OUT`, its stderr to `OUT/launch.stderr`, stdout discarded.
    pub fn start(args: &[&str], out: &Path) -> Launch {
        Self::spawn(args, out, &[], false)
    }

    /// [`Launch::start`] with extra environment variables, which the set inherits.
    pub fn start_with_env(args: &[&str], out: &Path, env: &[(&str, &str)]) -> Launch {
        Self::spawn(args, out, env, false)
    }

    /// [`Launch::start`] as the leader of a process group of its own, which the set inherits: a
    /// test can then signal the whole group as a terminal's Ctrl-C does ([`Launch::interrupt`]).
    pub fn start_in_own_group(args: &[&str], out: &Path) -> Launch {
        Self::spawn(args, out, &[], true)
    }

    fn spawn(args: &[&str], out: &Path, env: &[(&str, &str)], own_group: bool) -> Launch {
        use std::os::unix::process::CommandExt;
        let stderr = out.join("launch.stderr");
        let mut cmd = Command::new(igc());
        cmd.arg("launch")
            .args(args)
            .envs(env.iter().copied())
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap());
        if own_group {
            cmd.process_group(0);
        }
        Launch {
            child: cmd.spawn().unwrap(),
            stderr,
        }
    }

    /// SIGINT to the launcher's process group (it leads it: [`Launch::start_in_own_group`]).
    pub fn interrupt(&self) {
        let pgid = self.child.id() as i32;
        // SAFETY: kill(2) on the process group this test created; the launcher is not reaped
        // yet (`&self` holds the unwaited child), so the group id is still ours.
        assert_eq!(
            unsafe { libc::kill(-pgid, libc::SIGINT) },
            0,
            "SIGINT to group {pgid}"
        );
    }

    /// The pid of the set's process `name` (the first line's).
    pub fn pid_of(&self, name: &str) -> i32 {
        self.children()
            .into_iter()
            .find(|(n, _)| n == name)
            .map(|(_, pid)| pid)
            .unwrap_or_else(|| panic!("no {name} pid in:\n{}", self.stderr_text()))
    }

    /// Sends `signal` to `pid` if it is still a child of this launcher (not reaped, not reused).
    pub fn signal_child(&self, pid: i32, signal: i32) -> bool {
        if parent_of(pid) != Some(self.child.id() as i32) {
            return false;
        }
        // SAFETY: kill(2) on a live child of the launcher this test started.
        unsafe { libc::kill(pid, signal) == 0 }
    }

    /// Blocks until the launcher's stderr contains `what`; when it was seen.
    pub fn wait_for_text(&self, what: &str, timeout: Duration) -> Instant {
        let start = Instant::now();
        loop {
            if self.stderr_text().contains(what) {
                return Instant::now();
            }
            assert!(
                start.elapsed() < timeout,
                "no `{what}` within {timeout:?}:\n{}",
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Blocks until the recorder's plant time (`OUT/status.json`) reaches `t`, s.
    pub fn wait_for_plant_time(&self, out: &Path, t: f64, timeout: Duration) {
        let start = Instant::now();
        while plant_time(out) < t {
            assert!(
                start.elapsed() < timeout,
                "plant time {} s short of {t} s after {timeout:?}:\n{}",
                plant_time(out),
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// What the launcher has written to its stderr so far (empty before the file exists).
    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Pids of the set, from the launcher's first line.
    pub fn children(&self) -> Vec<(String, i32)> {
        let text = self.stderr_text();
        let Some(line) = text.lines().find(|l| l.contains("processes ")) else {
            return Vec::new();
        };
        line.split("processes ")
            .nth(1)
            .unwrap_or("")
            .split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .filter_map(|(k, v)| Some((k.to_string(), v.parse().ok()?)))
            .collect()
    }

    /// Every pid the launcher started: the first line's, and each restart's
    /// (`launch: restarted NAME as pid N`).
    pub fn all_children(&self) -> Vec<(String, i32)> {
        let mut all = self.children();
        for line in self.stderr_text().lines() {
            if let Some(rest) = line.strip_prefix("launch: restarted ") {
                let mut words = rest.split_whitespace();
                let name = words.next().unwrap_or("").to_string();
                if let Some(pid) = words.nth(2).and_then(|p| p.parse().ok()) {
                    all.push((name, pid));
                }
            }
        }
        all
    }

    /// Waits for the launcher to exit, within `timeout` (panics past it, with its stderr), and
    /// returns its exit code, 128 + the signal when a signal ended it (as a shell reports it).
    pub fn wait(&mut self, timeout: Duration) -> i32 {
        use std::os::unix::process::ExitStatusExt;
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code().unwrap_or_else(|| 128 + s.signal().unwrap_or(0));
            }
            assert!(
                t.elapsed() < timeout,
                "launch did not end within {timeout:?}:\n{}",
                self.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Launch {
    fn drop(&mut self) {
        let children = self.all_children();
        if self.child.try_wait().ok().flatten().is_none() {
            // A child a test stopped (SIGSTOP) must run to act on the launcher's SIGTERM.
            for (_, pid) in &children {
                self.signal_child(*pid, libc::SIGCONT);
            }
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while self.child.try_wait().ok().flatten().is_none()
                && t.elapsed() < Duration::from_secs(8)
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        for (_, pid) in children {
            if alive(pid) {
                // SAFETY: the pid of a process this test started (through the launcher).
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
    }
}

/// A JSON file of a run, parsed (panics, naming the file, when it cannot be read).
pub fn json(path: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

/// Plant time the recorder has seen, from `OUT/status.json` (0 before the first), s.
pub fn plant_time(out: &Path) -> f64 {
    std::fs::read_to_string(out.join("status.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .and_then(|v| v["t"].as_f64())
        .unwrap_or(0.0)
}

/// Fields of `/proc/PID/stat` after the command name: state first.
fn stat_fields(pid: i32) -> Option<Vec<String>> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = stat.rsplit_once(')')?.1;
    Some(rest.split_whitespace().map(str::to_string).collect())
}

/// The parent pid of a live process.
pub fn parent_of(pid: i32) -> Option<i32> {
    stat_fields(pid)?.get(1)?.parse().ok()
}

/// The scheduler state of a process (`R`, `S`, `T` stopped, `Z`...).
pub fn proc_state(pid: i32) -> Option<char> {
    stat_fields(pid)?.first()?.chars().next()
}

/// Blocks until `pid` is stopped (a SIGSTOP delivered), within `timeout`.
pub fn wait_until_stopped(pid: i32, timeout: Duration) {
    let start = Instant::now();
    while proc_state(pid) != Some('T') {
        assert!(
            start.elapsed() < timeout,
            "{pid} not stopped after {timeout:?}: state {:?}",
            proc_state(pid)
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// `tests/read_mcap.py` (the `mcap` package) on one file: its channels (JSON), or its error.
pub fn read_mcap(path: &Path, allow_truncated: bool) -> Result<Value, String> {
    let mut cmd = Command::new("python3");
    cmd.arg(root().join("tests/read_mcap.py")).arg(path);
    if allow_truncated {
        cmd.arg("--allow-truncated");
    }
    let out = cmd.output().expect("python3");
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).into_owned());
    }
    Ok(serde_json::from_slice(&out.stdout).unwrap())
}

/// A free port on loopback (`udp`: a UDP one, else TCP), for a peer to listen on.
pub fn free_port(udp: bool) -> u16 {
    let addr = "127.0.0.1:0";
    let local = if udp {
        std::net::UdpSocket::bind(addr).and_then(|s| s.local_addr())
    } else {
        std::net::TcpListener::bind(addr).and_then(|s| s.local_addr())
    };
    local.expect("a free loopback port").port()
}

/// A helper program a test runs beside the set (a Python peer, simulator or ground station),
/// its output in `NAME.stdout` and `NAME.stderr`, stopped by pid on drop (SIGTERM, then
/// SIGKILL after 3 s).
pub struct Helper {
    child: Child,
    name: String,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Helper {
    /// Starts `program ARGS` (stdin closed) and waits up to `timeout` until a line of its
    /// stdout starts with `ready`; panics with its stderr if it exits first.
    pub fn start(
        program: &Path,
        args: &[String],
        out: &Path,
        name: &str,
        ready: &str,
        timeout: Duration,
    ) -> Helper {
        let stdout = out.join(format!("{name}.stdout"));
        let stderr = out.join(format!("{name}.stderr"));
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&stdout).unwrap())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("{name}: {}: {e}", program.display()));
        let mut h = Helper {
            child,
            name: name.to_string(),
            stdout,
            stderr,
        };
        let t = Instant::now();
        while !h.stdout_text().lines().any(|l| l.starts_with(ready)) {
            if let Some(s) = h.child.try_wait().unwrap() {
                panic!(
                    "{name} exited ({s}) before it was ready:\n{}",
                    h.stderr_text()
                );
            }
            assert!(
                t.elapsed() < timeout,
                "{name} not ready after {timeout:?}:\n{}",
                h.stderr_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        h
    }

    /// `python3 ARGS` ([`Helper::start`], 30 s to be ready).
    pub fn python(args: &[String], out: &Path, name: &str, ready: &str) -> Helper {
        let timeout = Duration::from_secs(30);
        Helper::start(Path::new("python3"), args, out, name, ready, timeout)
    }

    /// What it printed so far.
    pub fn stdout_text(&self) -> String {
        std::fs::read_to_string(&self.stdout).unwrap_or_default()
    }

    /// What it printed to stderr so far.
    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Waits up to `timeout` for its exit code (then it is reaped and Drop has nothing to do).
    pub fn wait(&mut self, timeout: Duration) -> Option<i32> {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// The JSON after `prefix` on the first stdout line that starts with it.
    pub fn json_line(&self, prefix: &str) -> Value {
        let text = self.stdout_text();
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix(prefix))
            .unwrap_or_else(|| {
                panic!(
                    "{}: no `{prefix}` line in:\n{text}\n{}",
                    self.name,
                    self.stderr_text()
                )
            });
        serde_json::from_str(line.trim()).unwrap()
    }
}

impl Helper {
    /// Stops it now if it runs: SIGTERM, then SIGKILL after 3 s; its output stays readable.
    pub fn stop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while self.child.try_wait().ok().flatten().is_none()
                && t.elapsed() < Duration::from_secs(3)
            {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The largest distance to `scenario`'s curve (`igc field --points`) of the `x,y,z,t` rows of
/// `points` (a peer's true positions) with `t0 <= t < t1`, m.
pub fn max_true_dist(scenario: &Path, points: &Path, t0: f64, t1: f64) -> f64 {
    let fields = Command::new(igc())
        .args(["field", &scenario.display().to_string(), "--points"])
        .arg(points)
        .output()
        .unwrap();
    assert!(
        fields.status.success(),
        "{}",
        String::from_utf8_lossy(&fields.stderr)
    );
    // x,y,z,t,Fx,Fy,Fz,dist,...
    String::from_utf8(fields.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let v: Vec<f64> = l.split(',').filter_map(|x| x.parse().ok()).collect();
            let inside = v.len() >= 8 && v[3] >= t0 - 1e-9 && v[3] < t1 - 1e-9;
            inside.then(|| v[7])
        })
        .fold(0.0, f64::max)
}
