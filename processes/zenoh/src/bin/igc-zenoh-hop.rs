//! `igc-zenoh-hop`: the two ends of a one-hop benchmark of the stack's `state` sample
//! (`igc::msg::StateMsg`, 312 bytes), for `tools/bench-hosts`.
//!
//! - `pub --run A --period-us 1000 --count N` publishes N states on `igc/A/state` on absolute
//!   deadlines, `header.seq` = 0..N-1, `header.stamp_ns` = `CLOCK_MONOTONIC` just before the
//!   send. With `--through B` it first sends probes (seq `u64::MAX`) until one arrives on
//!   `igc/B/state`: whatever joins A to B (two gateways and their Zenoh link) is up before the
//!   first counted sample. Each sample then wakes the outer loop's wake-up service, as the
//!   plant's state of an outer tick does (`--no-wake`: none, as a state between ticks): a
//!   gateway standing in for the outer loop sends it at once.
//! - `sub --run B --count N --warmup W` takes the states on `igc/B/state` and records
//!   `CLOCK_MONOTONIC` now minus the sample's stamp for seq W..N-1. Both ends run on one machine
//!   (network namespaces do not change `CLOCK_MONOTONIC`), so that is the one-way latency.
//!
//! - `zpub --listen EP` / `zsub --connect EP`: the same states over Zenoh alone, with the
//!   gateway's session settings (`igc_zenoh::session`) and wire encoding, no iceoryx2 on either
//!   side: the subscriber times each sample in Zenoh's callback, as the gateway takes it. What
//!   the gateways add to Zenoh is the difference with the hop across them.
//!
//! Each end prints one JSON line on stdout at its end (the subscriber prints `ready` first, once
//! it is subscribed). Neither runs at a real-time priority: the subscriber looks at its queue,
//! sleeps `--idle-us` when it is empty, and looks again, so its figures include up to one such
//! sleep (the same for every path it measures).

use clap::{Args, Parser, Subcommand};
use hdrhistogram::Histogram;
use iceoryx2::prelude::PortFactory;
use igc::msg::{service, StateMsg};
use igc_runtime::ipc::{self, process, wake, Res, Waker};
use igc_runtime::{signals, timing};
use serde::Serialize;
use std::io::Write;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, Parser)]
#[command(about = "One hop of `state`: a paced publisher and a timing subscriber")]
struct Cli {
    #[command(subcommand)]
    mode: Mode,
}

#[derive(Debug, Subcommand)]
enum Mode {
    /// Publish `--count` stamped states on `igc/<run>/state`, one every `--period-us`.
    Pub(PubArgs),
    /// Receive states on `igc/<run>/state` and print their one-way latency.
    Sub(SubArgs),
    /// Put `--count` stamped states on Zenoh alone, once a subscriber matches.
    Zpub(ZpubArgs),
    /// Take them from Zenoh alone and print their one-way latency.
    Zsub(ZsubArgs),
}

/// The Zenoh key of the Zenoh-alone hop.
const ZENOH_KEY: &str = "igc/zenoh-hop/state";

#[derive(Debug, Args)]
struct ZpubArgs {
    /// Zenoh endpoint to listen on (the subscriber connects).
    #[arg(long)]
    listen: String,
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(10..=1_000_000))]
    period_us: u64,
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    count: u64,
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=600))]
    wait_s: u64,
}

#[derive(Debug, Args)]
struct ZsubArgs {
    /// Zenoh endpoint to connect to (the publisher's).
    #[arg(long)]
    connect: String,
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    count: u64,
    #[arg(long, default_value_t = 0)]
    warmup: u64,
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=3600))]
    first_wait_s: u64,
}

#[derive(Debug, Args)]
struct PubArgs {
    #[arg(long, value_parser = parse_run)]
    run: String,
    /// Time between samples, us (absolute deadlines).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(10..=1_000_000))]
    period_us: u64,
    /// Samples sent (seq 0..count-1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    count: u64,
    /// Probe first until a sample arrives on this run's `state` (the link to it is up).
    #[arg(long, value_parser = parse_run)]
    through: Option<String>,
    /// Wake no one after a sample (a gateway takes it at its next poll).
    #[arg(long)]
    no_wake: bool,
    /// How long to wait for a subscriber, and for a probe to come through, s.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=600))]
    wait_s: u64,
}

#[derive(Debug, Args)]
struct SubArgs {
    #[arg(long, value_parser = parse_run)]
    run: String,
    /// Samples the publisher sends (seq 0..count-1), the warm-up included.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    count: u64,
    /// The first samples (seq below this), taken but not recorded.
    #[arg(long, default_value_t = 0)]
    warmup: u64,
    /// Sleep between looks at an empty queue, us (0: spin).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    idle_us: u64,
    /// Give up when no sample came this long after the start, s.
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=3600))]
    first_wait_s: u64,
}

fn parse_run(s: &str) -> Result<String, String> {
    igc_runtime::args::check_run_id(s).map(|()| s.to_string())
}

/// The sequence number of a probe: never one of the counted samples.
const PROBE: u64 = u64::MAX;
/// Between probes while the link comes up, and after the first one came, so that the probes
/// still on their way land before the counted samples (what the gateway tests do too).
const PROBE_GAP: Duration = Duration::from_millis(20);
const PROBE_SETTLE: Duration = Duration::from_millis(200);
/// From the end of the set-up to the first deadline, ns.
const SETTLE_NS: u64 = 20_000_000;
/// The subscriber ends once the stream has been quiet this long after a sample (the samples
/// still missing are counted lost).
const QUIET_END: Duration = Duration::from_secs(2);

fn main() -> ExitCode {
    let cli = Cli::parse();
    igc_runtime::args::run_process("igc-zenoh-hop", || match &cli.mode {
        Mode::Pub(a) => publish(a).and_then(|r| say_json(&r)),
        Mode::Sub(a) => subscribe(a).and_then(|r| say_json(&r)),
        Mode::Zpub(a) => zenoh_publish(a).and_then(|r| say_json(&r)),
        Mode::Zsub(a) => zenoh_subscribe(a).and_then(|r| say_json(&r)),
    })
}

/// One line on stdout, flushed at once (the script reads it as it comes).
fn say_line(line: &str) -> Res<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")?;
    out.flush()?;
    Ok(())
}

fn say_json<T: Serialize>(v: &T) -> Res<()> {
    say_line(&serde_json::to_string(v)?)
}

/// This process's peak resident set (`VmHWM`), KiB.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

fn state(seq: u64, t_s: f64) -> StateMsg {
    let mut s = StateMsg {
        q: [1.0, 0.0, 0.0, 0.0],
        ..Default::default()
    };
    s.header.seq = seq;
    s.header.source_seq = seq;
    s.header.t = t_s;
    s
}

/// Stamps `s` and publishes it: the stamp is the last thing before the send, as in the plant.
fn stamp_and_send(publisher: &ipc::Pub<StateMsg>, mut s: StateMsg) -> Res<()> {
    let now = ipc::monotonic_ns();
    s.header.stamp_ns = now;
    s.header.source_stamp_ns = now;
    ipc::send(publisher, s)
}

#[derive(Debug, Serialize)]
struct PubReport {
    run: String,
    period_us: u64,
    sent: u64,
    /// Probes sent before the link was up (with `--through`).
    probes: u64,
    /// Latest wake-up past a deadline: the publisher's own lateness, part of nothing measured
    /// (the stamp is taken after it), us.
    late_max_us: f64,
    peak_rss_kib: Option<u64>,
}

fn publish(a: &PubArgs) -> Res<PubReport> {
    let node = ipc::node(&a.run, "hop-pub")?;
    let topic = ipc::topic::<StateMsg>(&node, &a.run, service::STATE)?;
    let publisher = ipc::publisher(&topic)?;
    let waker = Waker::new(&node, &a.run, &[process::OUTER])?;
    let wait = Duration::from_secs(a.wait_s);
    if !ipc::wait_until(wait, || topic.dynamic_config().number_of_subscribers() >= 1)? {
        return Err(format!("no subscriber on igc/{}/state within {} s", a.run, a.wait_s).into());
    }
    let probes = match &a.through {
        Some(b) => probe_through(&node, &publisher, &a.run, b, wait)?,
        None => 0,
    };
    paced(&a.run, a.count, a.period_us, probes, |s| {
        stamp_and_send(&publisher, s)?;
        if !a.no_wake {
            waker.wake(process::OUTER, wake::OUTER_TICK)?;
        }
        Ok(())
    })
}

/// Hands `count` states (seq 0..count-1) to `send`, one every `period_us` on absolute
/// deadlines, and reports it.
fn paced(
    run: &str,
    count: u64,
    period_us: u64,
    probes: u64,
    mut send: impl FnMut(StateMsg) -> Res<()>,
) -> Res<PubReport> {
    let period_ns = period_us * 1000;
    let mut deadline = ipc::monotonic_ns() + SETTLE_NS;
    let mut late_max_ns = 0;
    let mut sent = 0;
    for seq in 0..count {
        if signals::received().is_some() {
            return Err(format!("terminated after {sent} of {count} samples").into());
        }
        timing::sleep_until(deadline);
        late_max_ns = late_max_ns.max(ipc::monotonic_ns().saturating_sub(deadline));
        send(state(seq, (seq * period_ns) as f64 * 1e-9))?;
        sent += 1;
        deadline += period_ns;
    }
    Ok(PubReport {
        run: run.to_string(),
        period_us,
        sent,
        probes,
        late_max_us: late_max_ns as f64 / 1000.0,
        peak_rss_kib: peak_rss_kib(),
    })
}

/// Probes on our run until one arrives on run `b`; then lets the ones in flight land.
fn probe_through(
    node: &iceoryx2::prelude::Node<ipc::Svc>,
    publisher: &ipc::Pub<StateMsg>,
    run: &str,
    b: &str,
    wait: Duration,
) -> Res<u64> {
    let far = ipc::subscriber(&ipc::topic::<StateMsg>(node, b, service::STATE)?)?;
    let start = Instant::now();
    let mut probes = 0;
    loop {
        stamp_and_send(publisher, state(PROBE, 0.0))?;
        probes += 1;
        std::thread::sleep(PROBE_GAP);
        if ipc::latest(&far)?.is_some() {
            std::thread::sleep(PROBE_SETTLE);
            return Ok(probes);
        }
        if signals::received().is_some() {
            return Err("terminated while probing the link".into());
        }
        if start.elapsed() > wait {
            return Err(format!(
                "no probe from igc/{run}/state reached igc/{b}/state within {} s: the gateways \
                 or their link are not up",
                wait.as_secs()
            )
            .into());
        }
    }
}

#[derive(Debug, Serialize)]
struct SubReport {
    run: String,
    /// Samples after the warm-up (seq warmup..count-1).
    expected: u64,
    /// Of those, recorded; lost: never came (gaps in seq, and the tail); out of order: came
    /// after a later one (or twice), not recorded.
    count: u64,
    lost: u64,
    out_of_order: u64,
    /// Probes and warm-up samples taken and not recorded.
    probes: u64,
    warmup: u64,
    idle_us: u64,
    p50_us: f64,
    p99_us: f64,
    p999_us: f64,
    max_us: f64,
    mean_us: f64,
    peak_rss_kib: Option<u64>,
}

/// The latencies of the samples after the warm-up, and what came how.
struct Tally {
    latency_ns: Histogram<u64>,
    warmup: u64,
    count: u64,
    /// The next seq expected (gaps before it counted lost already).
    next_seq: u64,
    lost: u64,
    out_of_order: u64,
    probes: u64,
}

impl Tally {
    fn new(a: &SubArgs) -> Res<Tally> {
        Ok(Tally {
            // 1 ns .. 100 s at 3 significant digits.
            latency_ns: Histogram::new_with_bounds(1, 100_000_000_000, 3)
                .map_err(|e| format!("histogram: {e}"))?,
            warmup: a.warmup,
            count: a.count,
            next_seq: a.warmup,
            lost: 0,
            out_of_order: 0,
            probes: 0,
        })
    }

    /// Takes a sample received at `now_ns`; true once it is the last one.
    fn take(&mut self, s: &StateMsg, now_ns: u64) -> bool {
        let seq = s.header.seq;
        if seq == PROBE {
            self.probes += 1;
            return false;
        }
        if seq < self.warmup || seq >= self.count {
            return seq + 1 >= self.count;
        }
        if seq < self.next_seq {
            self.out_of_order += 1;
            return false;
        }
        self.lost += seq - self.next_seq;
        self.next_seq = seq + 1;
        self.latency_ns
            .saturating_record(now_ns.saturating_sub(s.header.stamp_ns).max(1));
        seq + 1 >= self.count
    }

    fn report(&self, a: &SubArgs) -> SubReport {
        let us = |ns: u64| ns as f64 / 1000.0;
        let h = &self.latency_ns;
        SubReport {
            run: a.run.clone(),
            expected: self.count.saturating_sub(self.warmup),
            count: h.len(),
            // The tail that never came, too.
            lost: self.lost + self.count.saturating_sub(self.next_seq),
            out_of_order: self.out_of_order,
            probes: self.probes,
            warmup: self.warmup,
            idle_us: a.idle_us,
            p50_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
            mean_us: h.mean() / 1000.0,
            peak_rss_kib: peak_rss_kib(),
        }
    }
}

fn subscribe(a: &SubArgs) -> Res<SubReport> {
    if a.warmup >= a.count {
        return Err(format!(
            "--warmup {} leaves nothing of --count {} to record",
            a.warmup, a.count
        )
        .into());
    }
    let node = ipc::node(&a.run, "hop-sub")?;
    let sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &a.run, service::STATE)?)?;
    let mut tally = Tally::new(a)?;
    let idle = Duration::from_micros(a.idle_us);
    say_line("ready")?;
    let start = Instant::now();
    let mut last_sample: Option<Instant> = None;
    loop {
        // Everything queued, each timed as it is taken.
        let mut done = false;
        while let Some(s) = ipc::next(&sub)? {
            last_sample = Some(Instant::now());
            done |= tally.take(&s, ipc::monotonic_ns());
        }
        if done || signals::received().is_some() {
            break;
        }
        match last_sample {
            Some(t) if t.elapsed() > QUIET_END => break,
            None if start.elapsed() > Duration::from_secs(a.first_wait_s) => {
                return Err(format!(
                    "no sample on igc/{}/state within {} s (--first-wait-s)",
                    a.run, a.first_wait_s
                )
                .into());
            }
            _ => {}
        }
        if a.idle_us == 0 {
            std::hint::spin_loop();
        } else {
            std::thread::sleep(idle);
        }
    }
    Ok(tally.report(a))
}

fn zenoh_session(listen: &[String], connect: &[String]) -> Res<zenoh::Session> {
    let settings = igc_zenoh::session::Settings {
        listen: listen.to_vec(),
        connect: connect.to_vec(),
        // As a gateway in real time.
        lease_ms: 1000,
        tls: None,
    };
    zenoh::open(igc_zenoh::session::config(&settings)?)
        .wait()
        .map_err(|e| format!("opening the Zenoh session: {}", igc_zenoh::in_words(&e)).into())
}

fn zenoh_publish(a: &ZpubArgs) -> Res<PubReport> {
    let session = zenoh_session(std::slice::from_ref(&a.listen), &[])?;
    // As the gateway declares its publishers.
    let publisher = session
        .declare_publisher(ZENOH_KEY)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::RealTime)
        .express(true)
        .wait()
        .map_err(|e| format!("declaring {ZENOH_KEY}: {}", igc_zenoh::in_words(&e)))?;
    let matched = || {
        publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
    };
    if !ipc::wait_until(Duration::from_secs(a.wait_s), matched)? {
        return Err(format!("no Zenoh subscriber on {ZENOH_KEY} within {} s", a.wait_s).into());
    }
    std::thread::sleep(PROBE_SETTLE);
    let report = paced("zenoh", a.count, a.period_us, 0, |mut s| {
        s.header.stamp_ns = ipc::monotonic_ns();
        publisher
            .put(igc_zenoh::wire::encode(&s))
            .wait()
            .map_err(|e| format!("putting on {ZENOH_KEY}: {}", igc_zenoh::in_words(&e)).into())
    })?;
    // The subscriber has them all before the session goes.
    std::thread::sleep(Duration::from_millis(500));
    Ok(report)
}

fn zenoh_subscribe(a: &ZsubArgs) -> Res<SubReport> {
    let sub_args = SubArgs {
        run: "zenoh".into(),
        count: a.count,
        warmup: a.warmup,
        idle_us: 0,
        first_wait_s: a.first_wait_s,
    };
    let tally = std::sync::Arc::new(std::sync::Mutex::new(Tally::new(&sub_args)?));
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let session = zenoh_session(&[], std::slice::from_ref(&a.connect))?;
    let _subscriber = {
        let (tally, done) = (tally.clone(), done.clone());
        session
            .declare_subscriber(ZENOH_KEY)
            .callback(move |sample| {
                let now = ipc::monotonic_ns();
                let bytes = sample.payload().to_bytes();
                if let Ok(s) = igc_zenoh::wire::decode::<StateMsg>(&bytes) {
                    if let Ok(mut t) = tally.lock() {
                        if t.take(&s, now) {
                            done.store(true, std::sync::atomic::Ordering::Release);
                        }
                    }
                }
            })
            .wait()
            .map_err(|e| format!("subscribing to {ZENOH_KEY}: {}", igc_zenoh::in_words(&e)))?
    };
    say_line("ready")?;
    let start = Instant::now();
    let mut last = (0, Instant::now());
    while !done.load(std::sync::atomic::Ordering::Acquire) && signals::received().is_none() {
        std::thread::sleep(Duration::from_millis(50));
        let taken = tally.lock().map_or(0, |t| t.latency_ns.len() + t.probes);
        if taken != last.0 {
            last = (taken, Instant::now());
        } else if taken > 0 && last.1.elapsed() > QUIET_END {
            break;
        } else if taken == 0 && start.elapsed() > Duration::from_secs(a.first_wait_s) {
            return Err(format!(
                "no sample on {ZENOH_KEY} within {} s (--first-wait-s)",
                a.first_wait_s
            )
            .into());
        }
    }
    let report = tally
        .lock()
        .map_err(|_| "the subscriber's tally was poisoned")?
        .report(&sub_args);
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(count: u64, warmup: u64) -> SubArgs {
        SubArgs {
            run: "t".into(),
            count,
            warmup,
            idle_us: 50,
            first_wait_s: 1,
        }
    }

    fn stamped(seq: u64, stamp_ns: u64) -> StateMsg {
        let mut s = state(seq, 0.0);
        s.header.stamp_ns = stamp_ns;
        s
    }

    #[test]
    fn probes_and_the_warm_up_are_not_recorded_and_gaps_and_the_tail_are_lost() {
        let a = args(10, 2);
        let mut t = Tally::new(&a).unwrap();
        assert!(!t.take(&stamped(PROBE, 0), 5_000));
        // Recorded: 3 (seq 2), 5 (seq 3) and 7 us (seq 6); 4 and 5 lost; 3 again out of order.
        for (seq, now) in [(0, 1_000), (1, 1_000), (2, 4_000), (3, 6_000), (6, 8_000)] {
            assert!(!t.take(&stamped(seq, 1_000), now));
        }
        assert!(!t.take(&stamped(3, 1_000), 9_000));
        let r = t.report(&a);
        assert_eq!((r.expected, r.count, r.probes), (8, 3, 1));
        // 4, 5 (gap) and 7, 8, 9 (the tail).
        assert_eq!((r.lost, r.out_of_order), (5, 1));
        assert!((r.p50_us - 5.0).abs() < 0.01, "p50 {}", r.p50_us);
        assert!((r.max_us - 7.0).abs() < 0.01, "max {}", r.max_us);
        assert!(
            t.take(&stamped(9, 1_000), 10_000),
            "seq 9 is the last of 10"
        );
        assert_eq!(t.report(&a).lost, 4);
    }

    #[test]
    fn flags_are_checked_and_named() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
        let p = |v: &[&str]| Cli::try_parse_from(v).map_err(|e| e.to_string());
        assert!(p(&["x", "pub", "--run", "a", "--count", "10"]).is_ok());
        let e = p(&["x", "pub", "--run", "a/b", "--count", "10"]).unwrap_err();
        assert!(e.contains("--run"), "{e}");
        let e = p(&["x", "pub", "--run", "a", "--count", "0"]).unwrap_err();
        assert!(e.contains("--count"), "{e}");
        let e = p(&["x", "sub", "--run", "b", "--count", "5", "--idle-us", "x"]).unwrap_err();
        assert!(e.contains("--idle-us"), "{e}");
    }

    #[test]
    fn the_peak_rss_is_read_from_proc() {
        assert!(peak_rss_kib().is_some_and(|k| k > 0));
    }
}
