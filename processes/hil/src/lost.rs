//! The fail-safe after a lost link: no command from stale state goes out, and the last state is
//! republished at the plant rate (wall) with `failsafe::LINK_LOST` for `hil.give_up_ms`, so the
//! inner loop and the log see the loss; then the bridge gives up (an error: the set stops).

use crate::report::LinkLoss;
use igc::failsafe::LINK_LOST;
use igc::msg::{Header, StateMsg};
use igc::plant::AppliedWrench;
use igc_mavlink::hil::LinkState;
use igc_runtime::executor::Context;
use igc_runtime::ipc::{self, Res, WaitEnd};
use std::time::{Duration, Instant};

pub struct LinkLost {
    /// The last state received, and its sequence number.
    last: LinkState,
    seq: u64,
    started: Instant,
    started_ns: u64,
    give_up: Duration,
    /// Plant period, s.
    dt: f64,
    pub loss: LinkLoss,
}

impl LinkLost {
    /// The loss of the link, detected now: `last` (state `seq`) was received at `received`.
    pub fn detect(
        reason: String,
        last: LinkState,
        seq: u64,
        received: Instant,
        give_up: Duration,
        dt: f64,
    ) -> LinkLost {
        let detected_ms = received.elapsed().as_secs_f64() * 1e3;
        igc::say!(
            "hil: link lost: {reason}; last state t = {:.3} s (seq {seq}), detected {detected_ms:.0} ms \
             after it; failing safe: no commands from stale state, last state republished with \
             LINK_LOST for {:.1} s",
            last.t(),
            give_up.as_secs_f64()
        );
        LinkLost {
            last,
            seq,
            started: Instant::now(),
            started_ns: ipc::monotonic_ns(),
            give_up,
            dt,
            loss: LinkLoss {
                reason,
                t: last.t(),
                seq,
                detected_after_ms: detected_ms,
                ..LinkLoss::default()
            },
        }
    }

    /// State `k`: the last one received again, flagged, its time advanced; at the plant rate
    /// from the detection on. `None` once the fail-safe has lasted `give_up`, or on STOP.
    pub fn republish(
        &mut self,
        cx: &mut Context,
        k: u64,
        applied: &AppliedWrench,
    ) -> Res<Option<StateMsg>> {
        if self.started.elapsed() >= self.give_up {
            return Ok(None);
        }
        let n = self.loss.republished;
        let deadline = self.started_ns + (n as f64 * self.dt * 1e9).round() as u64;
        let left = Duration::from_nanos(deadline.saturating_sub(ipc::monotonic_ns()));
        if let Err(WaitEnd::Stopped | WaitEnd::Terminated) = cx.wait_for(left, || Ok(None::<()>))? {
            return Ok(None);
        }
        let header = Header {
            t: self.last.t() + (k - self.seq) as f64 * self.dt,
            seq: k,
            stamp_ns: 0,
            source_seq: k,
            source_stamp_ns: 0,
        };
        let frozen = self.last.plant_state(applied.rotor_commands);
        self.loss.republished += 1;
        Ok(Some(StateMsg::new(header, &frozen, applied, LINK_LOST)))
    }

    /// A command that came during the fail-safe: not sent.
    pub fn withhold(&mut self) {
        self.loss.withheld_commands += 1;
    }

    /// What the bridge exits with.
    pub fn error(&self) -> String {
        format!(
            "link lost ({}) at t = {:.3} s; gave up after {:.1} s of fail-safe",
            self.loss.reason,
            self.last.t(),
            self.started.elapsed().as_secs_f64()
        )
    }
}
