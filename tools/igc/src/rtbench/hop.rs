//! `igc hop-bench`: one hop of the stack's `state` sample from one process to another.
//!
//! Each row starts two processes of its own (`igc hop-peer sender` and `receiver`, see
//! [`super::peer`]): the sender pinned to cpu 0 at the plant's SCHED_FIFO 70, publishing
//! `igc::msg::StateMsg` (312 bytes) on absolute deadlines through the stack's iceoryx2 ports,
//! or its bytes on a Unix datagram socket; the receiver pinned to cpu 1, either spinning at
//! normal priority or woken at the inner loop's SCHED_FIFO 80 (and, woken, also on cpu 0 with
//! the sender: the stack's own plant/inner layout). Every row says its transport, payload,
//! period, processes and cpus, receiver mode and scheduling; memory is each side's peak RSS.

use super::child::Peer;
use super::hop_table::{self, HopRow, Layout};
use super::peer::{self, Mode, Received, Role, Sent, Transport};
use clap::{Args, ValueEnum};
use igc_runtime::ipc::Res;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The inner loop's period and the old benchmark's, us.
const PERIODS_US: [u64; 2] = [1000, 200];
const SAMPLES: u64 = 10_000;
const WARMUP: u64 = 100;

/// SCHED_FIFO priorities `igc launch` gives the plant (the sender's part) and the inner loop
/// (the woken receiver's); see `launch/spawn.rs`. A spinning receiver runs at normal priority:
/// on this 2-core machine nothing busy-polls at a real-time priority.
const SENDER_PRIORITY: u8 = 70;
const RECEIVER_PRIORITY: u8 = 80;

/// How long the receiver may take to subscribe, and a row's slack past its own length.
const READY_WAIT: Duration = Duration::from_secs(10);
const ROW_SLACK: Duration = Duration::from_secs(15);

#[derive(Debug, Clone, Args)]
pub struct HopArgs {
    /// Samples recorded per row (after the warm-up).
    #[arg(long, default_value_t = SAMPLES)]
    pub samples: u64,
    /// Samples sent first in each row and not recorded.
    #[arg(long, default_value_t = WARMUP)]
    pub warmup: u64,
    /// Periods between samples, us (comma-separated).
    #[arg(long, value_delimiter = ',', default_values_t = PERIODS_US)]
    pub period_us: Vec<u64>,
    /// Write the rows as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

impl Default for HopArgs {
    fn default() -> HopArgs {
        HopArgs {
            samples: SAMPLES,
            warmup: WARMUP,
            period_us: PERIODS_US.to_vec(),
            json: None,
        }
    }
}

/// One row: what is sent how, and who receives it how.
#[derive(Debug, Clone, Copy)]
struct Case {
    transport: Transport,
    period_us: u64,
    layout: Layout,
    mode: Mode,
}

/// Every row for `periods_us`: per transport, a spinning and a woken receiver on the other
/// cpu, and a woken one on the sender's cpu (with one cpu, only the last).
fn cases(periods_us: &[u64], cpus: usize) -> Vec<Case> {
    let receivers: &[(Layout, Mode)] = if cpus >= 2 {
        &[
            (Layout::CrossCpu, Mode::Spinning),
            (Layout::CrossCpu, Mode::Woken),
            (Layout::SameCpu, Mode::Woken),
        ]
    } else {
        &[(Layout::SameCpu, Mode::Woken)]
    };
    let mut v = Vec::new();
    for &period_us in periods_us {
        for transport in [Transport::Iceoryx2, Transport::Uds] {
            for &(layout, mode) in receivers {
                v.push(Case {
                    transport,
                    period_us,
                    layout,
                    mode,
                });
            }
        }
    }
    v
}

/// The most samples (and warm-up samples) a row takes, as `igc bench`'s `--samples`: a row at
/// 1 ms then lasts under 17 minutes.
pub const MAX_SAMPLES: u64 = crate::bench::MAX_SAMPLES as u64;

fn check(a: &HopArgs) -> Res<()> {
    if !(1..=MAX_SAMPLES).contains(&a.samples) {
        return Err(format!(
            "--samples: must be a whole number from 1 to {MAX_SAMPLES}, got {}",
            a.samples
        )
        .into());
    }
    if a.warmup > MAX_SAMPLES {
        return Err(format!(
            "--warmup: must be a whole number from 0 to {MAX_SAMPLES}, got {}",
            a.warmup
        )
        .into());
    }
    if a.period_us.is_empty() {
        return Err("--period-us: give at least one period".into());
    }
    if let Some(p) = a.period_us.iter().find(|&&p| p == 0 || p > 1_000_000) {
        return Err(format!("--period-us: must be 1 to 1000000 us, got {p}").into());
    }
    if let Some(path) = &a.json {
        crate::writable::check_file("--json", path)?;
    }
    Ok(())
}

/// Measures every row; prints a progress line per row on stderr.
pub fn measure(a: &HopArgs) -> Res<Vec<HopRow>> {
    check(a)?;
    igc_runtime::ipc::init_logging();
    let exe = std::env::current_exe().map_err(|e| format!("finding the igc binary: {e}"))?;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        igc::say!("hop-bench: one cpu only: only the rows with both sides on cpu 0");
    }
    let cases = cases(&a.period_us, cpus);
    let mut rows = Vec::with_capacity(cases.len());
    for (i, case) in cases.iter().enumerate() {
        igc::say!(
            "hop-bench [{}/{}]: {}",
            i + 1,
            cases.len(),
            hop_table::describe(case.transport, case.period_us, case.layout, case.mode)
        );
        rows.push(run_case(&exe, *case, a, i)?);
    }
    Ok(rows)
}

pub fn run(a: &HopArgs) -> Res<()> {
    let rows = measure(a)?;
    print!("{}", hop_table::text(&rows, a.samples, a.warmup));
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&rows)? + "\n")
            .map_err(|e| format!("--json {}: {e}", path.display()))?;
    }
    Ok(())
}

fn value_name<T: ValueEnum>(v: T) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_owned())
        .unwrap_or_default()
}

struct Side {
    role: Role,
    cpu: usize,
    priority: u8,
}

fn peer_command(
    exe: &Path,
    case: Case,
    side: Side,
    a: &HopArgs,
    run: &str,
    socket: &Path,
) -> Command {
    let mut cmd = Command::new(exe);
    cmd.arg("hop-peer")
        .arg(value_name(side.role))
        .arg("--transport")
        .arg(value_name(case.transport))
        .arg("--mode")
        .arg(value_name(case.mode))
        .arg("--run")
        .arg(run)
        .arg("--socket")
        .arg(socket)
        .arg("--cpu")
        .arg(side.cpu.to_string())
        .arg("--rt-priority")
        .arg(side.priority.to_string())
        .arg("--samples")
        .arg((a.warmup + a.samples).to_string())
        .arg("--warmup")
        .arg(a.warmup.to_string())
        .arg("--period-us")
        .arg(case.period_us.to_string());
    cmd
}

fn run_case(exe: &Path, case: Case, a: &HopArgs, index: usize) -> Res<HopRow> {
    let run = format!("hop{}x{index}", std::process::id());
    let socket = std::env::temp_dir().join(format!("igc-{run}.sock"));
    let row = run_peers(exe, case, a, &run, &socket);
    if row.is_err() {
        // The peers were killed (by pid, in `Peer`'s drop): what they left behind goes now,
        // not at the next node's creation. The receiver removes its socket; not if killed.
        remove_dead_nodes();
        let _ = std::fs::remove_file(&socket);
    }
    row
}

/// iceoryx2's dead-node cleanup (as `igc launch` does it after a death).
fn remove_dead_nodes() {
    use iceoryx2::prelude::{CallbackProgression, Node, NodeState};
    let config = iceoryx2::config::Config::global_config();
    let _ = Node::<igc_runtime::ipc::Svc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

/// Starts the receiver, then (once it is ready) the sender; both are killed by pid if anything
/// fails before they exit (see [`Peer`]).
fn run_peers(exe: &Path, case: Case, a: &HopArgs, run: &str, socket: &Path) -> Res<HopRow> {
    let (sender_cpu, receiver_cpu) = case.layout.cpus();
    let receiver_priority = match case.mode {
        Mode::Woken => RECEIVER_PRIORITY,
        Mode::Spinning => 0,
    };
    let receiver_side = Side {
        role: Role::Receiver,
        cpu: receiver_cpu,
        priority: receiver_priority,
    };
    let mut receiver = Peer::spawn(
        "receiver",
        peer_command(exe, case, receiver_side, a, run, socket),
    )?;
    let ready = receiver.line(READY_WAIT)?;
    if ready != peer::READY {
        return Err(format!("hop receiver (pid {}): said {ready:?}", receiver.pid()).into());
    }
    let sender_side = Side {
        role: Role::Sender,
        cpu: sender_cpu,
        priority: SENDER_PRIORITY,
    };
    let mut sender = Peer::spawn(
        "sender",
        peer_command(exe, case, sender_side, a, run, socket),
    )?;
    let length = Duration::from_micros(case.period_us * (a.warmup + a.samples));
    let sent = sender.finish(length + ROW_SLACK)?;
    let received = receiver.finish(ROW_SLACK)?;
    let sent_report: Sent = parse_report(&sent.last_line, "sender", sender.pid())?;
    let got: Received = parse_report(&received.last_line, "receiver", receiver.pid())?;
    Ok(HopRow {
        transport: case.transport,
        payload: "igc::msg::StateMsg (state)",
        payload_bytes: std::mem::size_of::<igc::msg::StateMsg>(),
        period_us: case.period_us,
        processes: 2,
        layout: case.layout,
        sender_cpu,
        receiver_cpu,
        receiver: case.mode,
        sender_sched: sent_report.sched,
        receiver_sched: got.sched,
        sent: sent_report.sent,
        recorded: got.recorded,
        lost: got.lost,
        p50_us: got.p50_us,
        p99_us: got.p99_us,
        p999_us: got.p999_us,
        max_us: got.max_us,
        sender_peak_rss_kib: sent.peak_rss_kib,
        receiver_peak_rss_kib: received.peak_rss_kib,
        sender_pid: sender.pid(),
        receiver_pid: receiver.pid(),
    })
}

fn parse_report<T: serde::de::DeserializeOwned>(line: &str, role: &str, pid: u32) -> Res<T> {
    serde_json::from_str(line)
        .map_err(|e| format!("hop {role} (pid {pid}): report {line:?}: {e}").into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_period_has_both_transports_with_a_spinning_and_two_woken_receivers() {
        let c = cases(&[1000, 200], 2);
        assert_eq!(c.len(), 12);
        assert!(c
            .iter()
            .all(|c| !(c.mode == Mode::Spinning && c.layout == Layout::SameCpu)));
        assert_eq!(c.iter().filter(|c| c.period_us == 200).count(), 6);
        assert_eq!(
            c.iter().filter(|c| c.transport == Transport::Uds).count(),
            6
        );
        let one_cpu = cases(&[1000], 1);
        assert_eq!(one_cpu.len(), 2);
        assert!(one_cpu.iter().all(|c| c.layout == Layout::SameCpu));
    }

    #[test]
    fn bad_arguments_are_named() {
        let mut a = HopArgs {
            samples: 0,
            ..HopArgs::default()
        };
        assert!(check(&a).unwrap_err().to_string().contains("--samples"));
        a.samples = 10;
        a.period_us = vec![1000, 0];
        let e = check(&a).unwrap_err().to_string();
        assert!(e.contains("--period-us") && e.contains("got 0"), "{e}");
        a.period_us = vec![200];
        assert!(check(&a).is_ok());
        // Bounded as `igc bench --samples`: u64::MAX would run until killed.
        a.samples = u64::MAX;
        let e = check(&a).unwrap_err().to_string();
        assert!(e.contains("--samples") && e.contains("1000000"), "{e}");
        a.samples = MAX_SAMPLES;
        a.warmup = MAX_SAMPLES + 1;
        assert!(check(&a).unwrap_err().to_string().contains("--warmup"));
        a.warmup = 0;
        // The output is checked before the first row, not written after the last.
        a.json = Some(PathBuf::from("/no/such/directory/hops.json"));
        let e = check(&a).unwrap_err().to_string();
        assert!(e.contains("--json") && e.contains("does not exist"), "{e}");
    }
}
