//! The driver of an observer: a process that watches the run and holds no loop up (the
//! recorder, the ground-station endpoint `igc-gcs`, a split set's gateway).
//!
//! An observer declares its inputs as subscriptions ([`Context::subscribe`] and friends: their
//! queues overwrite their oldest samples when full, so no producer ever waits for it) and,
//! optionally, outside sources (a socket read on a thread of its own, a library's callback)
//! that wake it through an [`Outside`] handle. [`run_observer`] then blocks on the process's
//! wake-up listener, never in a sleep, and calls it back:
//!
//! - [`Observer::on_samples`] on every turn, to take what has come on its inputs, and once more
//!   when STOP or a signal ends the run (that wake-up ends the loop before its turn), so that
//!   what was published before the end is taken before [`Observer::on_end`];
//! - [`Observer::on_wake`] when a wake-up other than STOP came (an [`Outside`] one, START);
//! - [`Observer::on_tick`] every [`Observer::period`], if it has one;
//! - [`Observer::on_end`] once, at the end of the run.
//!
//! The driver gives it what the control processes have: heartbeats carrying the newest state it
//! took ([`Turn::took_state`]), the end of the run as the set says it (the STOP wake-up, which
//! the plant's slot sends every observer after the final state, or the final state itself for
//! an observer that asks for it), and SIGINT/SIGTERM. It never enters real-time scheduling and
//! never spins: with nothing queued it blocks until the next wake-up, tick or beat.

use super::context::Context;
use crate::args::{ProcessArgs, Schedule};
use crate::error::Context as _;
use crate::heartbeat::BEAT_EVERY_NS;
use crate::ipc::{self, wake, Res, SharedSvc, Svc, Woken};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::Node;
use igc::scenario::Scenario;
use std::time::{Duration, Instant};

/// What an observer's `ports` are opened with: its node, arguments, scenario and schedule.
pub struct Opening<'a> {
    /// The process's iceoryx2 node.
    pub node: &'a Node<Svc>,
    /// Its arguments.
    pub args: &'a ProcessArgs,
    /// The scenario, as flown.
    pub sc: &'a Scenario,
    /// The schedule the scenario gives.
    pub schedule: Schedule,
}

/// The `main` of an observer: [`super::main_with`], but `ports` (its inputs and outputs, and
/// whatever must fail before they connect) are opened on the node before the wake-up listener
/// and the heartbeat, because the launcher counts a process connected once its listener is
/// there (another observer's subscribers must not stand in for this one's). `body` gets the
/// context and what `ports` opened.
pub fn observe<P>(
    name: &'static str,
    args: ProcessArgs,
    ports: impl FnOnce(Opening<'_>) -> Res<P>,
    body: impl FnOnce(&mut Context, P) -> Res<()>,
) -> std::process::ExitCode {
    super::context::run_main(name, || {
        let (mut cx, opened) = Context::open_ports_first(name, args, ports)?;
        body(&mut cx, opened)
    })
}

/// What an observer asks of the driver after a callback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Wait for the next wake-up or tick.
    Wait,
    /// More may be queued: the next turn at once, without waiting.
    Again,
    /// The observer's own end of the run (its reason is its own to keep).
    End,
}

impl Flow {
    /// The stronger of two: an end wins, then another turn at once.
    fn and(self, other: Flow) -> Flow {
        match (self, other) {
            (Flow::End, _) | (_, Flow::End) => Flow::End,
            (Flow::Again, _) | (_, Flow::Again) => Flow::Again,
            _ => Flow::Wait,
        }
    }
}

/// Why an observer's run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// The STOP wake-up: the plant's slot ended the run, or the launcher stopped the set.
    Stopped,
    /// SIGINT or SIGTERM.
    Terminated,
    /// The final state was taken (an observer whose [`Observer::ends_at_final_state`] is true).
    FinalState,
    /// A callback returned [`Flow::End`].
    Observer,
}

/// What a callback tells the driver besides its [`Flow`].
#[derive(Debug, Default)]
pub struct Turn {
    newest: Option<(u64, f64)>,
}

impl Turn {
    /// The observer took state `seq` (plant time `t`): its heartbeats carry it from now on.
    pub fn took_state(&mut self, seq: u64, t: f64) {
        self.newest = Some((seq, t));
    }

    /// The newest state taken so far: (sequence number, plant time).
    pub fn newest(&self) -> Option<(u64, f64)> {
        self.newest
    }
}

/// A process that watches the run: see this file's module docs.
pub trait Observer {
    /// A turn at least this often (wall time), with [`Observer::on_tick`]; `None`: turns only
    /// on wake-ups (and the beats).
    fn period(&self) -> Option<Duration> {
        None
    }

    /// True when the final state ends its run, besides STOP (an observer the set may not
    /// send STOP to, such as a ground-station endpoint started by hand).
    fn ends_at_final_state(&self) -> bool {
        false
    }

    /// Takes what has come on its inputs; every turn, first.
    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow>;

    /// Woken by something other than STOP (an [`Outside`] source, START, READY).
    fn on_wake(&mut self, _turn: &mut Turn, _woken: Woken) -> Res<Flow> {
        Ok(Flow::Wait)
    }

    /// Its period has passed.
    fn on_tick(&mut self, _turn: &mut Turn) -> Res<Flow> {
        Ok(Flow::Wait)
    }

    /// The end of the run, after a last [`Observer::on_samples`] turn (everything published
    /// before a STOP is queued by then, so that turn took it): the files finished. An error
    /// fails the process.
    fn on_end(&mut self, turn: &mut Turn, end: End) -> Res<()>;
}

/// The longest single block with nothing to do: the heartbeat's own period, so that the
/// launcher sees an idle observer alive.
const IDLE_WAIT: Duration = Duration::from_nanos(BEAT_EVERY_NS);

/// Runs `observer` until the end of the run (see this file's module docs); returns why it ended.
pub fn run_observer<O: Observer>(cx: &mut Context, observer: &mut O) -> Res<End> {
    let mut turn = Turn::default();
    let mut beats = Beats::default();
    let period = observer.period();
    let mut next_tick = period.map(|p| Instant::now() + p);
    let mut flow = Flow::Wait;
    let end = loop {
        let wait = match (flow, next_tick) {
            (Flow::Again, _) => Duration::ZERO,
            (_, Some(at)) => at.saturating_duration_since(Instant::now()).min(IDLE_WAIT),
            (_, None) => IDLE_WAIT,
        };
        let woken = cx.inbox.wait(wait)?;
        if cx.inbox.terminated() {
            break End::Terminated;
        }
        if woken.has(wake::STOP) {
            break End::Stopped;
        }
        flow = observer.on_samples(&mut turn)?;
        beats.beat(cx, &turn, false);
        if observer.ends_at_final_state() && final_taken(cx, &turn) {
            break End::FinalState;
        }
        if flow != Flow::End && woken.ids != 0 {
            flow = flow.and(observer.on_wake(&mut turn, woken)?);
        }
        if let (Some(p), Some(at)) = (period, next_tick) {
            let now = Instant::now();
            if flow != Flow::End && now >= at {
                // After a stall: the next tick one period from now, no burst of ticks.
                next_tick = Some((at + p).max(now));
                flow = flow.and(observer.on_tick(&mut turn)?);
            }
        }
        if flow == Flow::End {
            break End::Observer;
        }
    };
    if matches!(end, End::Stopped | End::Terminated) {
        // The wake-up that ended the loop came before this turn's look at the inputs. Its
        // `Flow` is moot: the run is over either way.
        observer.on_samples(&mut turn)?;
    }
    observer.on_end(&mut turn, end)?;
    beats.beat(cx, &turn, true);
    Ok(end)
}

/// The final state (`seq` = the schedule's steps) has been taken.
fn final_taken(cx: &Context, turn: &Turn) -> bool {
    turn.newest.is_some_and(|(seq, _)| seq >= cx.schedule.steps)
}

/// The observer's heartbeats. One that cannot be sent is said once: what it watches does not
/// depend on it.
#[derive(Default)]
struct Beats {
    failed: bool,
}

impl Beats {
    /// Beats with the newest state taken; `last`: now, whenever the last beat was (the final
    /// progress at the end).
    fn beat(&mut self, cx: &mut Context, turn: &Turn, last: bool) {
        let beat = match turn.newest {
            Some((seq, t)) => cx.heartbeat.progress(seq, t),
            None => cx.heartbeat.beat(),
        }
        .and_then(|()| match last {
            true => cx.heartbeat.beat_now(ipc::monotonic_ns()),
            false => Ok(()),
        });
        if let Err(e) = beat {
            if !std::mem::replace(&mut self.failed, true) {
                igc::say!("{}: heartbeat not sent: {e} (it goes on)", cx.name);
            }
        }
    }
}

/// Wakes an observer from an outside source (a thread of its own, a library's callback): its
/// [`Observer::on_wake`] follows with [`wake::OUTSIDE`]. It may be moved to and shared between
/// threads.
pub struct Outside {
    notifier: Notifier<SharedSvc>,
    /// Kept for the notifier's sake.
    _node: Node<SharedSvc>,
}

impl Outside {
    /// A handle that wakes the observer of `cx`.
    pub fn new(cx: &Context) -> Res<Outside> {
        let node = ipc::node_of::<SharedSvc>(&cx.args.run, cx.name)?;
        let notifier = ipc::wake_service(&node, &cx.args.run, cx.name)?
            .notifier_builder()
            .create()
            .context(format!("creating the outside wake-up of {}", cx.name))?;
        Ok(Outside {
            notifier,
            _node: node,
        })
    }

    /// Wakes the observer (at once if it waits, else at its next wait).
    pub fn wake(&self) -> Res<()> {
        self.notifier
            .notify_with_custom_event_id(wake::OUTSIDE)
            .context("waking the observer from outside")?;
        Ok(())
    }
}
