//! `igc hop-peer`: one side of the one-hop benchmark, as a process of its own (`igc hop-bench`
//! spawns both sides; not meant to be run by hand).
//!
//! The sender is the plant's publishing path: on absolute deadlines it stamps a `state` sample
//! (`igc::msg::StateMsg`), publishes it on `igc/<run>/state` through the stack's own ports and
//! wakes the inner loop's wake service, or writes the same bytes to a Unix datagram socket. The
//! receiver is a consumer of `state` that either spins on its input or blocks until woken, and
//! records `CLOCK_MONOTONIC` from the stamp to the sample in its hands.
//!
//! Output on stdout (read by `igc hop-bench`): the receiver prints `ready` once it is
//! subscribed, then each side prints one JSON line ([`Sent`], [`Received`]) and exits.

use clap::{Args, ValueEnum};
use hdrhistogram::Histogram;
use iceoryx2::prelude::PortFactory;
use igc::msg::{service, StateMsg};
use igc_runtime::ipc::{self, process, wake, Inbox, Res, Waker};
use igc_runtime::timing;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Role {
    Sender,
    Receiver,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Transport {
    /// The stack's iceoryx2 `state` topic, plus the inner loop's wake event.
    Iceoryx2,
    /// A Unix datagram socket carrying the sample's bytes.
    Uds,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Busy-polls its input (at normal priority only).
    Spinning,
    /// Blocks on the iceoryx2 listener, or in `recv` on the socket.
    Woken,
}

#[derive(Debug, Args)]
pub struct PeerArgs {
    #[arg(value_enum)]
    pub role: Role,
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// Receiver: how it waits for a sample.
    #[arg(long, value_enum, default_value_t = Mode::Woken)]
    pub mode: Mode,
    /// Run id naming the iceoryx2 services (`igc/<run>/state`, `igc/<run>/wake/inner`).
    #[arg(long)]
    pub run: String,
    /// The receiver's socket (bound by the receiver).
    #[arg(long)]
    pub socket: PathBuf,
    /// The cpu this side is pinned to.
    #[arg(long)]
    pub cpu: usize,
    /// SCHED_FIFO priority with memory locked, as the stack's loops run (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    pub rt_priority: u8,
    /// Samples sent, the warm-up included.
    #[arg(long)]
    pub samples: u64,
    /// The first samples, received but not recorded.
    #[arg(long, default_value_t = 0)]
    pub warmup: u64,
    /// Sender: time between samples, us.
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
}

/// What the sender reports.
#[derive(Debug, Serialize, Deserialize)]
pub struct Sent {
    pub sched: String,
    pub sent: u64,
}

/// What the receiver reports: latencies from the sample's stamp to its receipt.
#[derive(Debug, Serialize, Deserialize)]
pub struct Received {
    pub sched: String,
    /// Samples recorded (after the warm-up).
    pub recorded: u64,
    /// Samples after the warm-up that never came.
    pub lost: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// What the receiver prints once it can take samples.
pub const READY: &str = "ready";

/// From the sender's start to its first deadline, so that its set-up is over (ns).
const SETTLE_NS: u64 = 20_000_000;
/// The receiver gives up on a first sample after this long, and after the last one once the
/// stream has been quiet this long (the samples still missing are counted lost).
const FIRST_SAMPLE_WAIT_NS: u64 = 10_000_000_000;
const QUIET_END_NS: u64 = 2_000_000_000;
/// Longest single block of a woken receiver before it re-checks the end.
const WAIT_SLICE: Duration = Duration::from_millis(100);

// The fields of `StateMsg` add up to its 312 bytes (eight rotors wide): no padding holes, so its bytes are all
// initialised (see `state_bytes`). A new field must keep it so.
const _: () = assert!(std::mem::size_of::<StateMsg>() == 312);

pub fn run(a: &PeerArgs) -> Res<()> {
    ipc::init_logging();
    let role = match a.role {
        Role::Sender => "sender",
        Role::Receiver => "receiver",
    };
    let result = match a.role {
        Role::Sender => send(a).map(|s| serde_json::to_string(&s)),
        Role::Receiver => receive(a).map(|r| serde_json::to_string(&r)),
    };
    let line = result.map_err(|e| format!("hop {role}: {e}"))??;
    say_line(&line)
}

/// One line on stdout, flushed (the parent reads it as it comes).
fn say_line(line: &str) -> Res<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")?;
    out.flush()?;
    Ok(())
}

fn pin(cpu: usize) -> Res<()> {
    timing::pin_to_cpu(0, cpu).map_err(|e| format!("pinning to cpu {cpu}: {e}").into())
}

/// Enters the stack's real-time scheduling when asked; says what it got.
fn schedule(priority: u8) -> String {
    if priority == 0 {
        return "normal".into();
    }
    match timing::enter_realtime(priority) {
        Ok(()) => format!("SCHED_FIFO {priority}"),
        Err(why) => {
            igc::say!("hop-peer: {why}");
            format!("normal (SCHED_FIFO {priority} refused)")
        }
    }
}

/// The `seq`-th sample (unstamped).
fn sample(seq: u64, period_ns: u64) -> StateMsg {
    let mut s = StateMsg {
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    s.header.seq = seq;
    s.header.source_seq = seq;
    s.header.t = (seq * period_ns) as f64 * 1e-9;
    s
}

/// The bytes of a sample as they lie in memory, which is what the socket carries.
fn state_bytes(s: &StateMsg) -> &[u8] {
    // SAFETY: `StateMsg` is `#[repr(C)]` and `Copy`, of numbers only, with no padding holes
    // (the assertion above), so all its bytes are initialised; the slice borrows `s`.
    unsafe {
        std::slice::from_raw_parts(
            (s as *const StateMsg).cast::<u8>(),
            std::mem::size_of::<StateMsg>(),
        )
    }
}

/// A sample from a datagram, if it has a sample's size.
fn state_from_bytes(bytes: &[u8]) -> Option<StateMsg> {
    (bytes.len() == std::mem::size_of::<StateMsg>()).then(|| {
        // SAFETY: the length is checked, every bit pattern is a valid `StateMsg` (numbers
        // only), and `read_unaligned` needs no alignment.
        unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<StateMsg>()) }
    })
}

/// Sends `a.samples` samples on absolute deadlines `a.period_us` apart, stamping each just
/// before `publish`, as the plant does.
fn paced(a: &PeerArgs, mut publish: impl FnMut(StateMsg) -> Res<()>) -> Res<u64> {
    let period_ns = a.period_us * 1000;
    let mut deadline = ipc::monotonic_ns() + SETTLE_NS;
    for seq in 0..a.samples {
        timing::sleep_until(deadline);
        let mut s = sample(seq, period_ns);
        let stamp = ipc::monotonic_ns();
        s.header.stamp_ns = stamp;
        s.header.source_stamp_ns = stamp;
        publish(s)?;
        deadline += period_ns;
    }
    Ok(a.samples)
}

fn send(a: &PeerArgs) -> Res<Sent> {
    pin(a.cpu)?;
    match a.transport {
        Transport::Iceoryx2 => {
            let node = ipc::node(&a.run, process::PLANT)?;
            let topic = ipc::topic::<StateMsg>(&node, &a.run, service::STATE)?;
            let publisher = ipc::publisher(&topic)?;
            let waker = Waker::new(&node, &a.run, &[process::INNER])?;
            let subscribed = ipc::wait_until(Duration::from_secs(5), || {
                topic.dynamic_config().number_of_subscribers() >= 1
            })?;
            if !subscribed {
                return Err(format!("no receiver on igc/{}/state within 5 s", a.run).into());
            }
            let sched = schedule(a.rt_priority);
            let sent = paced(a, |s| {
                ipc::send(&publisher, s)?;
                waker.wake(process::INNER, wake::STATE)
            })?;
            Ok(Sent { sched, sent })
        }
        Transport::Uds => {
            let socket = UnixDatagram::unbound()?;
            socket
                .connect(&a.socket)
                .map_err(|e| format!("connecting to {}: {e}", a.socket.display()))?;
            let sched = schedule(a.rt_priority);
            let sent = paced(a, |s| {
                socket
                    .send(state_bytes(&s))
                    .map_err(|e| format!("sending to {}: {e}", a.socket.display()))?;
                Ok(())
            })?;
            Ok(Sent { sched, sent })
        }
    }
}

/// Latencies of the samples after the warm-up, ns.
struct Latencies {
    hist: Histogram<u64>,
    warmup: u64,
    last_seq: u64,
}

impl Latencies {
    fn new(a: &PeerArgs) -> Res<Latencies> {
        Ok(Latencies {
            // 1 ns .. 10 s at 3 significant digits, as the stack's monitors.
            hist: Histogram::new_with_bounds(1, 10_000_000_000, 3)
                .map_err(|e| format!("histogram: {e}"))?,
            warmup: a.warmup,
            last_seq: a.samples.saturating_sub(1),
        })
    }

    /// Records a sample taken at `now_ns`; true once it is the last one.
    fn take(&mut self, s: &StateMsg, now_ns: u64) -> bool {
        if s.header.seq >= self.warmup {
            self.hist
                .saturating_record(now_ns.saturating_sub(s.header.stamp_ns).max(1));
        }
        s.header.seq >= self.last_seq
    }

    fn report(&self, sched: String) -> Received {
        let us = |ns: u64| ns as f64 / 1000.0;
        let expected = (self.last_seq + 1).saturating_sub(self.warmup);
        Received {
            sched,
            recorded: self.hist.len(),
            lost: expected.saturating_sub(self.hist.len()),
            p50_us: us(self.hist.value_at_quantile(0.5)),
            p99_us: us(self.hist.value_at_quantile(0.99)),
            p999_us: us(self.hist.value_at_quantile(0.999)),
            max_us: us(self.hist.max()),
        }
    }
}

/// Takes samples until the last one, or until the stream has been quiet too long. `next`
/// returns a sample if one is there (a woken receiver blocks in it, up to a slice); `idle` is
/// what to do between empty looks.
fn take_all(
    lat: &mut Latencies,
    mut next: impl FnMut() -> Res<Option<StateMsg>>,
    mut idle: impl FnMut() -> Res<()>,
) -> Res<()> {
    let mut last_activity = ipc::monotonic_ns();
    let mut quiet_limit = FIRST_SAMPLE_WAIT_NS;
    loop {
        match next()? {
            Some(s) => {
                let now = ipc::monotonic_ns();
                if lat.take(&s, now) {
                    return Ok(());
                }
                last_activity = now;
                quiet_limit = QUIET_END_NS;
            }
            None if ipc::monotonic_ns().saturating_sub(last_activity) > quiet_limit => {
                return Ok(())
            }
            None => idle()?,
        }
    }
}

fn receive(a: &PeerArgs) -> Res<Received> {
    pin(a.cpu)?;
    let mut lat = Latencies::new(a)?;
    match a.transport {
        Transport::Iceoryx2 => {
            let node = ipc::node(&a.run, process::INNER)?;
            let topic = ipc::topic::<StateMsg>(&node, &a.run, service::STATE)?;
            let sub = ipc::subscriber(&topic)?;
            let inbox = match a.mode {
                Mode::Woken => Some(Inbox::new(&node, &a.run, process::INNER)?),
                Mode::Spinning => None,
            };
            let sched = schedule(a.rt_priority);
            say_line(READY)?;
            take_all(
                &mut lat,
                || ipc::next(&sub),
                || match &inbox {
                    Some(inbox) => inbox.wait(WAIT_SLICE).map(|_| ()),
                    None => {
                        std::hint::spin_loop();
                        Ok(())
                    }
                },
            )?;
            Ok(lat.report(sched))
        }
        Transport::Uds => {
            // A socket left by a killed run of the same name would make bind fail.
            let _ = std::fs::remove_file(&a.socket);
            let socket = UnixDatagram::bind(&a.socket)
                .map_err(|e| format!("binding {}: {e}", a.socket.display()))?;
            match a.mode {
                Mode::Spinning => socket.set_nonblocking(true)?,
                Mode::Woken => socket.set_read_timeout(Some(WAIT_SLICE))?,
            }
            let sched = schedule(a.rt_priority);
            say_line(READY)?;
            // Larger than a sample, so that a datagram of another size is seen as one.
            let mut buf = [0u8; 512];
            let taken = take_all(
                &mut lat,
                || match socket.recv(&mut buf) {
                    Ok(n) => state_from_bytes(&buf[..n]).map(Some).ok_or_else(|| {
                        format!(
                            "{}: a datagram of {n} bytes, not a {}-byte state",
                            a.socket.display(),
                            std::mem::size_of::<StateMsg>()
                        )
                        .into()
                    }),
                    Err(e)
                        if matches!(
                            e.kind(),
                            std::io::ErrorKind::WouldBlock
                                | std::io::ErrorKind::TimedOut
                                | std::io::ErrorKind::Interrupted
                        ) =>
                    {
                        Ok(None)
                    }
                    Err(e) => Err(format!("receiving on {}: {e}", a.socket.display()).into()),
                },
                || {
                    std::hint::spin_loop();
                    Ok(())
                },
            );
            let _ = std::fs::remove_file(&a.socket);
            taken?;
            Ok(lat.report(sched))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_crosses_the_socket_as_its_bytes_and_nothing_else_is_taken_for_one() {
        let mut s = sample(7, 1_000_000);
        s.header.stamp_ns = 123;
        s.p = [1.0, -2.0, 3.5];
        s.failsafe = 4;
        assert_eq!(state_from_bytes(state_bytes(&s)), Some(s));
        assert_eq!(state_from_bytes(&state_bytes(&s)[..247]), None);
        assert_eq!(state_from_bytes(&[0u8; 8]), None);
    }

    #[test]
    fn the_warm_up_is_not_recorded_and_missing_samples_are_lost() {
        let args = PeerArgs {
            role: Role::Receiver,
            transport: Transport::Uds,
            mode: Mode::Woken,
            run: "t".into(),
            socket: "/nonexistent".into(),
            cpu: 0,
            rt_priority: 0,
            samples: 10,
            warmup: 2,
            period_us: 1000,
        };
        let mut lat = Latencies::new(&args).unwrap();
        let mut done = false;
        for seq in [0, 1, 2, 3, 5, 9] {
            let mut s = sample(seq, 1_000_000);
            s.header.stamp_ns = 1_000;
            done = lat.take(&s, 1_000 + 1_000 * (seq + 1));
        }
        assert!(done, "seq 9 is the last of 10");
        let r = lat.report("normal".into());
        assert_eq!((r.recorded, r.lost), (4, 4));
        // Recorded: 3, 4, 6 and 10 us.
        assert!((r.p50_us - 4.0).abs() < 0.01, "p50 {}", r.p50_us);
        assert!((r.max_us - 10.0).abs() < 0.01, "max {}", r.max_us);
    }
}
