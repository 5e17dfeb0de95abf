//! Lockstep waits without a system call per hop, where the cores allow it: a consumer that
//! expects its next sample within microseconds spins on its input for a bounded time before it
//! blocks on its wake-up. The one place that decides who spins, and for how long.
//!
//! Policy: only in lockstep (never in real time, so never at a real-time priority), and only
//! when the process may run on as many cores as there are processes busy during the wait (the
//! one computing the sample, and every one spinning meanwhile): on one core nothing spins. The
//! plant spins for the inner loop's command between outer ticks (plant and inner loop busy:
//! two); the inner loop for the next state (two) and for its tick's setpoint (guidance, then the
//! outer loop, and itself: two, the plant blocking on a tick); the outer loop for its tick's
//! field only with three cores (guidance, itself and the inner loop spinning); guidance and the
//! outer loop block for the states, which come `divider` states apart.
//!
//! A spin that ends without the sample means the producer did not run meanwhile (the cores are
//! taken by other processes of the machine): after [`GIVE_UP_AFTER`] such spins in a row the
//! waiter blocks for the next [`BLOCKED_WAITS`] waits before it tries again, so a loaded
//! machine costs a few spins, not a core.
//!
//! Bit-identical either way: what a node computes does not depend on how it waited.

use std::time::{Duration, Instant};

/// Longest spin on one input before blocking.
pub const SPIN_BUDGET: Duration = Duration::from_micros(50);
/// Spins in a row that end without the sample before the waiter blocks for a while ...
pub const GIVE_UP_AFTER: u32 = 4;
/// ... for this many waits.
pub const BLOCKED_WAITS: u32 = 1000;

/// What a lockstep consumer waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Awaited {
    /// The plant: the command computed from state `k`.
    Command {
        /// State `k` is an outer tick: guidance and the outer loop compute before the inner
        /// loop.
        tick: bool,
    },
    /// The inner loop: the next state.
    NextState,
    /// The inner loop: its tick's setpoint.
    Setpoint,
    /// The outer loop: its tick's field.
    Field,
    /// Guidance and the outer loop: the next tick's state.
    TickState,
}

impl Awaited {
    /// Processes busy while this wait spins (itself included); `None`: never worth a spin.
    fn busy(self) -> Option<usize> {
        match self {
            Awaited::Command { tick: false } | Awaited::NextState | Awaited::Setpoint => Some(2),
            Awaited::Command { tick: true } | Awaited::Field => Some(3),
            Awaited::TickState => None,
        }
    }
}

/// The spin policy of one process.
#[derive(Debug, Clone)]
pub struct SpinPolicy {
    /// Cores this process may run on; 0 in real time (never spins).
    cores: usize,
    budget: Duration,
    /// Spins in a row that ended without the sample.
    misses: u32,
    /// Waits left that block without a spin.
    blocked_for: u32,
}

impl SpinPolicy {
    /// Real time, or a process that has not started: never spins.
    pub fn never() -> SpinPolicy {
        SpinPolicy::with_cores(0)
    }

    /// The policy of a process now (after the launcher pinned it): lockstep on the cores of its
    /// affinity mask, real time never.
    pub fn now(lockstep: bool) -> SpinPolicy {
        if lockstep {
            SpinPolicy::with_cores(cores_now())
        } else {
            SpinPolicy::never()
        }
    }

    /// Lockstep on `cores` cores (0: never spins).
    pub fn with_cores(cores: usize) -> SpinPolicy {
        SpinPolicy {
            cores,
            budget: SPIN_BUDGET,
            misses: 0,
            blocked_for: 0,
        }
    }

    /// How long to spin before blocking for `what` (zero: block at once).
    pub fn budget(&mut self, what: Awaited) -> Duration {
        let fits = what
            .busy()
            .is_some_and(|b| self.cores >= 2 && self.cores >= b);
        if !fits {
            return Duration::ZERO;
        }
        if self.blocked_for > 0 {
            self.blocked_for -= 1;
            return Duration::ZERO;
        }
        self.budget
    }

    /// How the spin granted by [`SpinPolicy::budget`] ended.
    pub fn spun(&mut self, got_it: bool) {
        if got_it {
            self.misses = 0;
            return;
        }
        self.misses += 1;
        if self.misses >= GIVE_UP_AFTER {
            self.misses = 0;
            self.blocked_for = BLOCKED_WAITS;
        }
    }

    /// Spins (checking `ready`, and `stop` for a signal) up to `budget`; the value when it came.
    pub fn spin<T, E>(
        &mut self,
        budget: Duration,
        mut ready: impl FnMut() -> Result<Option<T>, E>,
        stop: impl Fn() -> bool,
    ) -> Result<Option<T>, E> {
        if budget.is_zero() {
            return Ok(None);
        }
        let start = Instant::now();
        let mut polls = 0u32;
        loop {
            if let Some(v) = ready()? {
                self.spun(true);
                return Ok(Some(v));
            }
            polls = polls.wrapping_add(1);
            // The clock and the signal flag every few polls: a poll is a few loads.
            if polls.is_multiple_of(16) && (stop() || start.elapsed() >= budget) {
                self.spun(false);
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }
}

/// Cores this process may run on: its affinity mask (and cgroup quota), as the standard
/// library reads them.
pub fn cores_now() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_core_or_real_time_never_spins() {
        for what in [
            Awaited::Command { tick: false },
            Awaited::NextState,
            Awaited::Setpoint,
            Awaited::Field,
            Awaited::TickState,
        ] {
            assert_eq!(SpinPolicy::with_cores(1).budget(what), Duration::ZERO);
            assert_eq!(SpinPolicy::never().budget(what), Duration::ZERO);
            assert_eq!(SpinPolicy::now(false).budget(what), Duration::ZERO);
        }
    }

    #[test]
    fn on_two_cores_only_the_hops_of_two_busy_processes_spin() {
        let mut p = SpinPolicy::with_cores(2);
        assert_eq!(p.budget(Awaited::Command { tick: false }), SPIN_BUDGET);
        assert_eq!(p.budget(Awaited::NextState), SPIN_BUDGET);
        assert_eq!(p.budget(Awaited::Setpoint), SPIN_BUDGET);
        // Three busy on two cores: the waiting ones block.
        assert_eq!(p.budget(Awaited::Command { tick: true }), Duration::ZERO);
        assert_eq!(p.budget(Awaited::Field), Duration::ZERO);
        assert_eq!(p.budget(Awaited::TickState), Duration::ZERO);
        let mut p3 = SpinPolicy::with_cores(3);
        assert_eq!(p3.budget(Awaited::Field), SPIN_BUDGET);
        assert_eq!(p3.budget(Awaited::TickState), Duration::ZERO);
    }

    #[test]
    fn spins_that_miss_make_the_waiter_block_for_a_while_then_try_again() {
        let mut p = SpinPolicy::with_cores(2);
        for _ in 0..GIVE_UP_AFTER {
            let b = p.budget(Awaited::NextState);
            assert_eq!(b, SPIN_BUDGET);
            let got = p.spin(b, || Ok::<_, ()>(None::<()>), || false).unwrap();
            assert!(got.is_none());
        }
        for _ in 0..BLOCKED_WAITS {
            assert_eq!(p.budget(Awaited::NextState), Duration::ZERO);
        }
        assert_eq!(p.budget(Awaited::NextState), SPIN_BUDGET);
    }

    #[test]
    fn a_spin_takes_the_sample_that_comes_and_stops_on_a_signal() {
        let mut p = SpinPolicy::with_cores(2);
        let mut polls = 0;
        let got = p
            .spin(
                Duration::from_secs(10),
                || {
                    polls += 1;
                    Ok::<_, ()>((polls == 100).then_some(7))
                },
                || false,
            )
            .unwrap();
        assert_eq!(got, Some(7));
        let t0 = Instant::now();
        let stopped = p
            .spin(Duration::from_secs(10), || Ok::<_, ()>(None::<()>), || true)
            .unwrap();
        assert!(stopped.is_none());
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "a signal ends the spin"
        );
    }
}
