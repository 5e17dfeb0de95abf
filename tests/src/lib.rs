//! The harness of the integration tests that launch the process set: paths, output
//! directories, and [`Launch`], a running `igc launch` that is stopped by pid when dropped.
//!
//! Every process a test starts is stopped by the test, by pid, also when the test fails (the
//! guard's `Drop`); the launcher's children also get SIGTERM if the launcher dies.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One process set at a time: on 2 cores, concurrent sets would measure each other.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A release binary of the workspace.
pub fn bin(name: &str) -> PathBuf {
    let p = root().join("target/release").join(name);
    assert!(
        p.exists(),
        "{} missing: run `cargo build --release --bins` first",
        p.display()
    );
    p
}

pub fn igc() -> PathBuf {
    bin("igc")
}

pub fn scenario(name: &str) -> PathBuf {
    root().join(format!("scenarios/{name}.toml"))
}

pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("igc-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn alive(pid: i32) -> bool {
    // A zombie (dead, not yet reaped: an orphan whose new parent has not waited for it yet)
    // counts as gone.
    if let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        if let Some(state) = stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().next())
        {
            return state != "Z" && state != "X";
        }
    }
    // SAFETY: signal 0 only checks that the pid exists.
    unsafe { libc::kill(pid, 0) == 0 }
}

/// A running `igc launch`, stopped by pid on drop (SIGTERM, then SIGKILL), children included.
pub struct Launch {
    pub child: Child,
    pub stderr: PathBuf,
}

impl Launch {
    pub fn start(args: &[&str], out: &Path) -> Launch {
        Self::start_with_env(args, out, &[])
    }

    /// [`Launch::start`] with extra environment variables (test hooks), which the set inherits.
    pub fn start_with_env(args: &[&str], out: &Path, env: &[(&str, &str)]) -> Launch {
        let stderr = out.join("launch.stderr");
        let child = Command::new(igc())
            .arg("launch")
            .args(args)
            .envs(env.iter().copied())
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap();
        Launch { child, stderr }
    }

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

    pub fn wait(&mut self, timeout: Duration) -> i32 {
        let t = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code().unwrap_or(-1);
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

pub fn json(path: &Path) -> Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}
