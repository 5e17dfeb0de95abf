//! What every process opens once: arguments, scenario, schedule, fault script, iceoryx2 node,
//! wake-up inbox, heartbeat; and the waits, which beat while they block.

use super::observer::Opening;
use super::spin::{Awaited, SpinPolicy};
use crate::args::{Clock, ProcessArgs, Schedule};
use crate::heartbeat::Heartbeat;
use crate::ipc::{self, Inbox, Pub, Res, Sub, Svc, WaitEnd, WAIT_SLICE};
use clap::Parser;
use iceoryx2::prelude::Node;
use igc::fault::{FaultScript, Topic};
use igc::msg::Wire;
use igc::scenario::Scenario;
use std::time::{Duration, Instant};

/// What every process of the set opens once (see this file's module docs).
pub struct Context {
    /// The process name (its node, wake service and heartbeat).
    pub name: &'static str,
    /// Its arguments.
    pub args: ProcessArgs,
    /// The scenario, as flown.
    pub sc: Scenario,
    /// The schedule the scenario gives.
    pub schedule: Schedule,
    /// The scenario's scripted faults.
    pub script: FaultScript,
    /// Its iceoryx2 node.
    pub node: Node<Svc>,
    /// Its wake-up listener.
    pub inbox: Inbox,
    /// Its heartbeat.
    pub heartbeat: Heartbeat,
    /// Which lockstep waits spin before they block (`super::spin`); set at the start.
    pub spin: SpinPolicy,
}

/// The `main` of every process: signal handlers and iceoryx2 logging set up, the context
/// opened, `body` run; an error is printed as `name: error` with a failing exit code.
pub fn main(
    name: &'static str,
    body: impl FnOnce(&mut Context) -> Res<()>,
) -> std::process::ExitCode {
    main_with(name, ProcessArgs::parse(), body)
}

/// [`main`] for a process that takes options of its own besides [`ProcessArgs`] (the bridge's
/// link): it parses them, and hands the common ones here.
pub fn main_with(
    name: &'static str,
    args: ProcessArgs,
    body: impl FnOnce(&mut Context) -> Res<()>,
) -> std::process::ExitCode {
    run_main(name, || {
        let mut cx = Context::open_with(name, args)?;
        body(&mut cx)
    })
}

/// A process's `main` around `body` (which opens its context): iceoryx2 logging and the signal
/// handlers set up first; an error printed as `name: error` with a failing exit code.
pub(super) fn run_main(name: &str, body: impl FnOnce() -> Res<()>) -> std::process::ExitCode {
    ipc::init_logging();
    let run = || -> Res<()> {
        crate::signals::install()?;
        body()
    };
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            igc::say!("{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

impl Context {
    /// [`Context::open_with`] the command line's arguments.
    pub fn open(name: &'static str) -> Res<Context> {
        Self::open_with(name, ProcessArgs::parse())
    }

    /// Loads the scenario and opens the node, the wake-up inbox and the heartbeat of `name`.
    pub fn open_with(name: &'static str, args: ProcessArgs) -> Res<Context> {
        Ok(Self::open_ports_first(name, args, |_| Ok(()))?.0)
    }

    /// [`Context::open_with`], with `ports` opened on the node before the wake-up inbox and the
    /// heartbeat (see [`super::observe`]); the context and what `ports` opened.
    pub(super) fn open_ports_first<P>(
        name: &'static str,
        args: ProcessArgs,
        ports: impl FnOnce(Opening<'_>) -> Res<P>,
    ) -> Res<(Context, P)> {
        let (sc, schedule) = args.load()?;
        let node = ipc::node(&args.run, name)?;
        let opened = ports(Opening {
            node: &node,
            args: &args,
            sc: &sc,
            schedule,
        })?;
        let inbox = Inbox::new(&node, &args.run, name)?;
        let heartbeat = Heartbeat::new(&node, &args.run, name)?;
        let cx = Context {
            name,
            script: FaultScript::new(&sc.faults),
            args,
            sc,
            schedule,
            node,
            inbox,
            heartbeat,
            spin: SpinPolicy::never(),
        };
        Ok((cx, opened))
    }

    /// Whether the set runs in lockstep.
    pub fn lockstep(&self) -> bool {
        self.args.clock == Clock::Lockstep
    }

    /// A subscriber on `topic` (an observer's input too: a full queue loses its oldest
    /// sample, no producer waits for it).
    pub fn subscribe<T: Wire>(&self, topic: Topic) -> Res<Sub<T>> {
        let t = ipc::topic::<T>(&self.node, &self.args.run, super::service_of(topic))?;
        ipc::subscriber(&t)
    }

    /// A publisher on `topic` (it never waits for a subscriber).
    pub fn publish<T: Wire>(&self, topic: Topic) -> Res<Pub<T>> {
        let t = ipc::topic::<T>(&self.node, &self.args.run, super::service_of(topic))?;
        ipc::publisher(&t)
    }

    /// Writes the node's failsafe report (`OUT/failsafe/`); an error names where.
    pub fn write_fault_log(&self, log: &igc::failsafe::FaultLog) -> Res<()> {
        log.write(&self.args.out).map_err(|e| {
            let dir = self.args.out.join("failsafe");
            format!("cannot write its failsafe report in {}: {e}", dir.display()).into()
        })
    }

    /// Writes the latency histograms (`OUT/latency/`); an error names where.
    pub fn write_latency(&self, monitor: &crate::timing::Monitor) -> Res<()> {
        monitor.write(&self.args.out).map_err(|e| {
            let dir = self.args.out.join("latency");
            format!(
                "cannot write its latency histograms in {}: {e}",
                dir.display()
            )
            .into()
        })
    }

    /// Waits for the launcher's START (at once for a restarted process), beating; then enters
    /// real-time scheduling when asked. False when the set stopped first.
    pub fn start(&mut self) -> Res<bool> {
        if !self.args.join {
            let deadline = Instant::now() + Duration::from_secs(60);
            loop {
                self.heartbeat.beat()?;
                if self.inbox.terminated() {
                    return Ok(false);
                }
                let woken = self.inbox.wait(Duration::from_millis(5))?;
                if woken.has(ipc::wake::START) {
                    break;
                }
                if woken.has(ipc::wake::STOP) {
                    return Ok(false);
                }
                if Instant::now() > deadline {
                    return Err("no start signal within 60 s".into());
                }
            }
        }
        self.args.enter_realtime(self.name);
        // After START: the launcher has pinned the process by now.
        self.spin = SpinPolicy::now(self.lockstep());
        Ok(true)
    }

    /// Blocks until `ready` yields a value, re-checking it after every wake-up (and at least
    /// every [`WAIT_SLICE`]: blocking, not polling), beating all the while. Ends early on STOP
    /// (after a last look), on SIGINT/SIGTERM, or when `budget` passes.
    pub fn wait_for<T>(
        &mut self,
        budget: Duration,
        mut ready: impl FnMut() -> Res<Option<T>>,
    ) -> Res<Result<T, WaitEnd>> {
        let start = Instant::now();
        loop {
            if let Some(v) = ready()? {
                return Ok(Ok(v));
            }
            self.heartbeat.beat()?;
            if self.inbox.terminated() {
                return Ok(Err(WaitEnd::Terminated));
            }
            let left = budget.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Ok(Err(WaitEnd::TimedOut));
            }
            if self.inbox.wait(left.min(WAIT_SLICE))?.has(ipc::wake::STOP) {
                return Ok(match ready()? {
                    Some(v) => Ok(v),
                    None => Err(WaitEnd::Stopped),
                });
            }
        }
    }

    /// [`Context::wait_for`] after a spin on `ready` as the spin policy allows for `what`
    /// (lockstep only; see `super::spin`).
    pub fn wait_spinning<T>(
        &mut self,
        what: Awaited,
        budget: Duration,
        mut ready: impl FnMut() -> Res<Option<T>>,
    ) -> Res<Result<T, WaitEnd>> {
        let spin = self.spin.budget(what).min(budget);
        let inbox = &self.inbox;
        if let Some(v) = self.spin.spin(spin, &mut ready, || inbox.terminated())? {
            return Ok(Ok(v));
        }
        self.wait_for(budget, ready)
    }

    /// Real time: has the run been ended (a signal, or STOP)? Does not block.
    pub fn stopped_now(&self) -> Res<bool> {
        Ok(self.inbox.terminated() || self.inbox.wait(Duration::ZERO)?.has(ipc::wake::STOP))
    }
}
