//! The MAVLink simulator peer's own checks (`python3 tests/mavsim.py --self-test`): its quadrotor
//! model against closed forms (hover, free fall, yaw torque, momentum), the frame conversions
//! (ENU/FLU to NED/FRD) round trip, and the lockstep/realtime protocol with injected faults and
//! the ground-station listener against pymavlink clients. Needs pymavlink
//! (`pip install -r tests/requirements.txt`, which `tools/test` does).
//!
//! The process is stopped by its pid (SIGKILL) if it outlives the timeout or the test fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A child process killed by pid on drop if it is still running.
struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            // SAFETY: kill(2) on the pid of our own child.
            unsafe { libc::kill(self.0.id() as i32, libc::SIGKILL) };
            let _ = self.0.wait();
        }
    }
}

#[test]
fn mavsim_self_test_passes() {
    let dir = std::env::temp_dir().join(format!("igc-test-{}-mavsim", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("self-test.out");
    let child = Command::new("python3")
        .arg(root().join("tests/mavsim.py"))
        .arg("--self-test")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&log).unwrap())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("python3");
    let mut guard = Guard(child);
    let t = Instant::now();
    let status = loop {
        if let Some(s) = guard.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "mavsim self-test did not end within 120 s:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(
        status.success(),
        "mavsim self-test failed ({status}):\n{out}"
    );
    assert!(out.contains(" passed"), "unexpected output:\n{out}");
    let _ = std::fs::remove_dir_all(&dir);
}
