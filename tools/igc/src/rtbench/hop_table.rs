//! The one-hop benchmark's rows and how they are printed: each row names its transport,
//! payload, period, processes and cpus, receiver mode and the scheduling of both sides.

use super::peer::{Mode, Transport};
use serde::Serialize;

/// Where the two processes run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Sender on cpu 0, receiver on cpu 1.
    CrossCpu,
    /// Both on cpu 0, as `igc launch` places the plant and the inner loop in real time.
    SameCpu,
}

impl Layout {
    /// (sender, receiver) cpus.
    pub fn cpus(self) -> (usize, usize) {
        match self {
            Layout::CrossCpu => (0, 1),
            Layout::SameCpu => (0, 0),
        }
    }
}

/// One measured row (latencies: the sample's stamp, taken just before the send, to the sample
/// in the receiver's hands, `CLOCK_MONOTONIC`).
#[derive(Debug, Clone, Serialize)]
pub struct HopRow {
    pub transport: Transport,
    pub payload: &'static str,
    pub payload_bytes: usize,
    pub period_us: u64,
    pub processes: u32,
    pub layout: Layout,
    pub sender_cpu: usize,
    pub receiver_cpu: usize,
    pub receiver: Mode,
    pub sender_sched: String,
    pub receiver_sched: String,
    /// Samples sent, the warm-up included.
    pub sent: u64,
    /// Samples recorded after the warm-up, and those of them that never came.
    pub recorded: u64,
    pub lost: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub sender_peak_rss_kib: i64,
    pub receiver_peak_rss_kib: i64,
    pub sender_pid: u32,
    pub receiver_pid: u32,
}

fn transport_name(t: Transport) -> &'static str {
    match t {
        Transport::Iceoryx2 => "iceoryx2",
        Transport::Uds => "Unix dgram",
    }
}

fn period_name(period_us: u64) -> String {
    if period_us.is_multiple_of(1000) {
        format!("{} ms", period_us / 1000)
    } else {
        format!("{period_us} us")
    }
}

fn layout_name(l: Layout) -> &'static str {
    match l {
        Layout::CrossCpu => "2 procs, cpu 0 -> 1",
        Layout::SameCpu => "2 procs, both cpu 0",
    }
}

fn mode_name(t: Transport, m: Mode) -> &'static str {
    match (t, m) {
        (_, Mode::Spinning) => "spinning",
        (Transport::Iceoryx2, Mode::Woken) => "woken (listener)",
        (Transport::Uds, Mode::Woken) => "woken (recv)",
    }
}

/// `SCHED_FIFO 70` as `FIFO 70`, to keep the rows short.
fn sched_name(s: &str) -> String {
    s.replace("SCHED_FIFO", "FIFO")
}

/// A row's conditions in words (the progress line).
pub fn describe(t: Transport, period_us: u64, l: Layout, m: Mode) -> String {
    format!(
        "{}, {} B state every {}, {}, receiver {}",
        transport_name(t),
        std::mem::size_of::<igc::msg::StateMsg>(),
        period_name(period_us),
        layout_name(l),
        mode_name(t, m)
    )
}

fn mib(kib: i64) -> f64 {
    kib as f64 / 1024.0
}

/// The table, with a heading that says what is measured.
pub fn text(rows: &[HopRow], samples: u64, warmup: u64) -> String {
    let mut s = format!(
        "one hop of `state` between two processes: stamp before the send -> sample in the \
         receiver's hands; {samples} samples per row after {warmup} warm-up\n"
    );
    s += &format!(
        "  {:<10} {:>7} {:>7}  {:<20} {:<17} {:<17} {:>8} {:>8} {:>8} {:>8} {:>5}  {}\n",
        "transport",
        "payload",
        "period",
        "processes, cpus",
        "receiver",
        "sched tx / rx",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "max us",
        "lost",
        "peak RSS tx / rx"
    );
    for r in rows {
        s += &format!(
            "  {:<10} {:>7} {:>7}  {:<20} {:<17} {:<17} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>5}  {:.1} / {:.1} MiB\n",
            transport_name(r.transport),
            format!("{} B", r.payload_bytes),
            period_name(r.period_us),
            layout_name(r.layout),
            mode_name(r.transport, r.receiver),
            format!(
                "{} / {}",
                sched_name(&r.sender_sched),
                sched_name(&r.receiver_sched)
            ),
            r.p50_us,
            r.p99_us,
            r.p999_us,
            r.max_us,
            r.lost,
            mib(r.sender_peak_rss_kib),
            mib(r.receiver_peak_rss_kib)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_names_its_payload_period_processes_and_receiver() {
        let row = HopRow {
            transport: Transport::Uds,
            payload: "igc::msg::StateMsg (state)",
            payload_bytes: 312,
            period_us: 200,
            processes: 2,
            layout: Layout::SameCpu,
            sender_cpu: 0,
            receiver_cpu: 0,
            receiver: Mode::Woken,
            sender_sched: "SCHED_FIFO 70".into(),
            receiver_sched: "SCHED_FIFO 80".into(),
            sent: 110,
            recorded: 100,
            lost: 0,
            p50_us: 7.25,
            p99_us: 20.0,
            p999_us: 30.0,
            max_us: 41.0,
            sender_peak_rss_kib: 2048,
            receiver_peak_rss_kib: 3072,
            sender_pid: 1,
            receiver_pid: 2,
        };
        let t = text(&[row], 100, 10);
        let line = t.lines().nth(2).unwrap();
        for part in [
            "Unix dgram",
            "312 B",
            "200 us",
            "2 procs, both cpu 0",
            "woken (recv)",
            "FIFO 70 / FIFO 80",
            "2.0 / 3.0 MiB",
        ] {
            assert!(line.contains(part), "{part:?} not in {line:?}");
        }
        assert_eq!(period_name(1000), "1 ms");
    }
}
