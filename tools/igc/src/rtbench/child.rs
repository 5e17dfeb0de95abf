//! A peer process of the one-hop benchmark as its parent holds it: its stdout as lines, its
//! exit and peak RSS from the kernel, and SIGKILL by its pid when the parent lets go of it
//! early (an error, a timeout): no peer outlives its row.

use igc_runtime::ipc::Res;
use std::io::{BufRead, BufReader};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

pub struct Peer {
    role: &'static str,
    child: Child,
    lines: Receiver<String>,
    reaped: bool,
}

/// A peer that exited cleanly.
pub struct Finished {
    /// The last line it printed.
    pub last_line: String,
    /// Peak resident set size, KiB (`ru_maxrss` at the reaping).
    pub peak_rss_kib: i64,
}

impl Peer {
    pub fn spawn(role: &'static str, mut cmd: Command) -> Res<Peer> {
        cmd.stdin(Stdio::null()).stdout(Stdio::piped());
        // SAFETY: prctl is async-signal-safe; between fork and exec it only asks the kernel to
        // SIGKILL the child if the parent dies first (its rows are then of no use).
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        let mut child = cmd
            .spawn()
            .map_err(|e| format!("starting the hop {role}: {e}"))?;
        let Some(stdout) = child.stdout.take() else {
            unreachable!("stdout is piped")
        };
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Peer {
            role,
            child,
            lines,
            reaped: false,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The next line it prints, within `timeout`.
    pub fn line(&mut self, timeout: Duration) -> Res<String> {
        match self.lines.recv_timeout(timeout) {
            Ok(line) => Ok(line),
            Err(RecvTimeoutError::Timeout) => Err(format!(
                "hop {} (pid {}) printed nothing within {timeout:?}",
                self.role,
                self.pid()
            )
            .into()),
            Err(RecvTimeoutError::Disconnected) => {
                let (status, _) = self.reap();
                Err(format!(
                    "hop {} (pid {}) ended early: {}",
                    self.role,
                    self.pid(),
                    describe(&status)
                )
                .into())
            }
        }
    }

    /// Waits up to `timeout` for it to exit; its last line and peak RSS if it exited cleanly.
    pub fn finish(&mut self, timeout: Duration) -> Res<Finished> {
        let deadline = Instant::now() + timeout;
        let mut last_line = None;
        loop {
            match self
                .lines
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            {
                Ok(line) => last_line = Some(line),
                // Its stdout closed: it is exiting.
                Err(RecvTimeoutError::Disconnected) => break,
                Err(RecvTimeoutError::Timeout) => {
                    return Err(format!(
                        "hop {} (pid {}) still running after {timeout:?}",
                        self.role,
                        self.pid()
                    )
                    .into())
                }
            }
        }
        let (status, peak_rss_kib) = self.reap();
        if !status.success() {
            return Err(format!(
                "hop {} (pid {}) failed: {}",
                self.role,
                self.pid(),
                describe(&status)
            )
            .into());
        }
        let last_line = last_line.ok_or_else(|| {
            format!(
                "hop {} (pid {}) exited without a report",
                self.role,
                self.pid()
            )
        })?;
        Ok(Finished {
            last_line,
            peak_rss_kib,
        })
    }

    /// Blocks until it has exited (wait4: its status and peak RSS, KiB).
    fn reap(&mut self) -> (ExitStatus, i64) {
        let mut raw = 0;
        // SAFETY: a zeroed rusage is valid; wait4 on our own unreaped child's pid.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let r = unsafe { libc::wait4(self.pid() as libc::pid_t, &mut raw, 0, &mut usage) };
        self.reaped = true;
        if r == self.pid() as libc::pid_t {
            (ExitStatus::from_raw(raw), usage.ru_maxrss)
        } else {
            // Not our child any more (cannot happen: nothing else reaps it); an exit status
            // of "killed by SIGKILL" keeps the error path.
            (ExitStatus::from_raw(libc::SIGKILL), 0)
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if !self.reaped {
            // SAFETY: kill(2) on the pid of our own child, which is not reaped yet (so the pid
            // is still its own).
            unsafe { libc::kill(self.pid() as libc::pid_t, libc::SIGKILL) };
            self.reap();
        }
    }
}

fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".into(),
    }
}
