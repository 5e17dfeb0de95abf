//! One child process of the set: how the launcher signals and reaps it (always by its pid), and
//! how its end is judged.

use std::os::unix::process::ExitStatusExt;
use std::process::{Child, ExitStatus};
use std::time::Instant;

/// One incarnation of a process of the set.
pub struct Proc {
    pub name: &'static str,
    child: Child,
    /// How it ended, once reaped.
    pub status: Option<ExitStatus>,
    /// Peak resident set size, KiB (from the kernel when the child is reaped).
    pub peak_rss_kib: Option<i64>,
    /// When it was reaped.
    pub reaped_at: Option<Instant>,
}

impl Proc {
    pub fn new(name: &'static str, child: Child) -> Proc {
        Proc {
            name,
            child,
            status: None,
            peak_rss_kib: None,
            reaped_at: None,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Not reaped yet (a stopped process, SIGSTOP, is still running).
    pub fn running(&self) -> bool {
        self.status.is_none()
    }

    /// Reaps the child if it has exited, without blocking.
    pub fn poll(&mut self) {
        self.reap(libc::WNOHANG);
    }

    /// Sends `sig`, only while the child is unreaped (so the pid is still this child's).
    pub fn signal(&self, sig: i32) {
        if self.running() {
            // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
            unsafe {
                libc::kill(self.pid() as libc::pid_t, sig);
            }
        }
    }

    /// SIGKILL, then reaps it (blocking: SIGKILL ends a process at once, a stopped one too).
    pub fn kill(&mut self) {
        if self.running() {
            self.signal(libc::SIGKILL);
            self.reap(0);
        }
    }

    fn reap(&mut self, flags: i32) {
        if !self.running() {
            return;
        }
        // wait4 instead of try_wait: it also gives the child's peak RSS.
        let mut raw = 0;
        // SAFETY: a zeroed rusage is valid; wait4 on our own child's pid.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let r = unsafe { libc::wait4(self.pid() as libc::pid_t, &mut raw, flags, &mut usage) };
        if r == self.pid() as libc::pid_t {
            self.status = Some(ExitStatus::from_raw(raw));
            self.peak_rss_kib = Some(usage.ru_maxrss);
            self.reaped_at = Some(Instant::now());
        }
    }

    /// `exit code 1`, `killed by signal 9`, or `not reaped`.
    pub fn describe_status(&self) -> String {
        self.status.as_ref().map_or("not reaped".into(), describe)
    }
}

pub fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown".into(),
    }
}

/// How a child ended, judged after the launcher was interrupted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Exit code 0.
    Clean,
    /// Ended by the same SIGINT/SIGTERM as the launcher: exit code 130 or 143 (128 + the
    /// signal, a process that handled it), or killed by it.
    Interrupted,
    /// Anything else: a failure even when interrupted.
    Failed,
}

/// The ending of an exit with `code` (a normal exit) or `signal` (killed).
pub fn ending(code: Option<i32>, signal: Option<i32>) -> Ending {
    const BY_SIGINT: i32 = 128 + libc::SIGINT;
    const BY_SIGTERM: i32 = 128 + libc::SIGTERM;
    match (code, signal) {
        (Some(0), _) => Ending::Clean,
        (Some(BY_SIGINT | BY_SIGTERM), _) => Ending::Interrupted,
        (None, Some(libc::SIGINT | libc::SIGTERM)) => Ending::Interrupted,
        _ => Ending::Failed,
    }
}

pub fn ending_of(status: &ExitStatus) -> Ending {
    ending(status.code(), status.signal())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_interrupt_ends_a_child_cleanly_or_by_the_signal_and_nothing_else() {
        assert_eq!(ending(Some(0), None), Ending::Clean);
        assert_eq!(ending(Some(130), None), Ending::Interrupted);
        assert_eq!(ending(Some(143), None), Ending::Interrupted);
        assert_eq!(ending(None, Some(libc::SIGINT)), Ending::Interrupted);
        assert_eq!(ending(None, Some(libc::SIGTERM)), Ending::Interrupted);
        // An error exit, a crash or a SIGKILL is a failure, interrupted or not.
        assert_eq!(ending(Some(1), None), Ending::Failed);
        assert_eq!(ending(Some(137), None), Ending::Failed);
        assert_eq!(ending(None, Some(libc::SIGKILL)), Ending::Failed);
        assert_eq!(ending(None, Some(libc::SIGSEGV)), Ending::Failed);
        assert_eq!(ending(None, None), Ending::Failed);
    }

    #[test]
    fn raw_wait_statuses_are_judged_by_their_code_or_signal() {
        // wait(2) encodings: exit code in bits 8-15, terminating signal in bits 0-6.
        assert_eq!(
            ending_of(&ExitStatus::from_raw(130 << 8)),
            Ending::Interrupted
        );
        assert_eq!(ending_of(&ExitStatus::from_raw(1 << 8)), Ending::Failed);
        assert_eq!(
            ending_of(&ExitStatus::from_raw(libc::SIGINT)),
            Ending::Interrupted
        );
        assert_eq!(
            ending_of(&ExitStatus::from_raw(libc::SIGKILL)),
            Ending::Failed
        );
        assert_eq!(
            describe(&ExitStatus::from_raw(libc::SIGKILL)),
            "killed by signal 9"
        );
        assert_eq!(describe(&ExitStatus::from_raw(3 << 8)), "exit code 3");
    }
}
