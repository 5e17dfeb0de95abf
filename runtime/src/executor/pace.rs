//! Lockstep pacing to the recorder: the plant publishes a state only while it is no more than
//! [`RECORDER_LAG`] states ahead of the newest one the recorder has taken (the recorder's queues
//! hold 4096): the recorder loses nothing, and a slow recorder slows the run instead of
//! stopping it. A recorder that stops beating for the hang budget (`failsafe.hang_ms`: it is
//! stopped, not slow) is an observer that hung: the run goes on without it, and what it misses
//! it counts from the sequence numbers (`recorder.json`); it paces the run again from its next
//! beat. Real time never paces: there the recorder is an observer that loses samples.

use super::context::Context;
use crate::heartbeat::{Watch, NO_PROGRESS};
use crate::ipc::{process::RECORDER, Res, WaitEnd};
use std::time::{Duration, Instant};

/// How far the plant may run ahead of the recorder, states.
pub const RECORDER_LAG: u64 = 2048;

/// How long the plant waits for a first heartbeat of the recorder before it runs unpaced (a set
/// without a recorder, or one that died before its first beat).
const FIRST_BEAT_WAIT: Duration = Duration::from_secs(2);

/// The recorder as the plant sees it.
pub struct RecorderPace {
    watch: Watch,
    /// The recorder has reported a state taken in this run: a later report of none means it
    /// was restarted and takes whatever comes next.
    took_any: bool,
    /// No recorder beat within [`FIRST_BEAT_WAIT`]: nothing to pace to.
    absent: bool,
    /// A recorder silent this long holds the run up no longer (`failsafe.hang_ms`), ns.
    hang_ns: u64,
    /// The run went on without the recorder, silent since its beat with this count: it paces
    /// the run again from its next beat.
    gave_up_at_beat: Option<u64>,
}

impl RecorderPace {
    pub fn new(cx: &Context) -> Res<RecorderPace> {
        Ok(RecorderPace {
            watch: Watch::new(&cx.node, &cx.args.run, RECORDER)?,
            took_any: false,
            absent: false,
            hang_ns: cx.sc.failsafe.hang().as_nanos() as u64,
            gave_up_at_beat: None,
        })
    }

    /// True when state `k` may be published now, given the recorder's newest beat (`None`: it
    /// has not beaten yet).
    fn may_publish(&mut self, k: u64) -> Res<bool> {
        let newest = self.watch.newest()?;
        let still_silent = newest.is_some_and(|b| Some(b.header.seq) == self.gave_up_at_beat);
        if !still_silent {
            self.gave_up_at_beat = None;
        }
        let progress = newest.map(|b| b.header.source_seq);
        Ok(match progress {
            _ if self.absent || still_silent => true,
            // At the start the recorder's queue fills from state 0: it may hold the first
            // `RECORDER_LAG` states before the recorder takes any.
            None => k <= RECORDER_LAG,
            Some(NO_PROGRESS) if !self.took_any => k <= RECORDER_LAG,
            Some(NO_PROGRESS) => true,
            Some(taken) => {
                self.took_any = true;
                k <= taken.saturating_add(RECORDER_LAG)
            }
        })
    }

    /// Waits (beating) until state `k` may be published; names a recorder that holds the run
    /// up. False when the run was stopped meanwhile.
    pub fn wait(&mut self, cx: &mut Context, k: u64) -> Res<bool> {
        if self.may_publish(k)? {
            return Ok(true);
        }
        let since = Instant::now();
        let mut named = false;
        loop {
            let never_beat = self.watch.newest()?.is_none();
            if never_beat && since.elapsed() > FIRST_BEAT_WAIT {
                self.absent = true;
                igc::say!("plant: no heartbeat from the recorder; the run goes on unpaced");
                return Ok(true);
            }
            if let Some(beat) = self.watch.newest()? {
                let silent_ns = crate::ipc::monotonic_ns().saturating_sub(beat.header.stamp_ns);
                if silent_ns > self.hang_ns {
                    self.gave_up_at_beat = Some(beat.header.seq);
                    igc::say!(
                        "plant: the recorder has been silent for {} ms (failsafe.hang_ms) at state {k}: the run goes on without it, and it counts what it misses",
                        silent_ns / 1_000_000
                    );
                    return Ok(true);
                }
            }
            if !named && since.elapsed() > Duration::from_millis(500) {
                named = true;
                let behind = match self.watch.newest()?.map(|b| b.header.source_seq) {
                    Some(taken) if taken != NO_PROGRESS => k.saturating_sub(taken),
                    _ => k,
                };
                igc::say!(
                    "plant: the recorder is {behind} states behind at state {k}: the run waits for it"
                );
            }
            match cx.wait_for(Duration::from_millis(50), || {
                Ok(self.may_publish(k)?.then_some(()))
            })? {
                Ok(()) => {
                    if named {
                        igc::say!("plant: the recorder caught up; the run goes on");
                    }
                    return Ok(true);
                }
                Err(WaitEnd::TimedOut) => {}
                Err(WaitEnd::Stopped | WaitEnd::Terminated) => return Ok(false),
            }
        }
    }
}
