//! `igc-recorder`: subscribes to every topic and writes `OUT/log.csv` (the same rows, byte for
//! byte, as the in-process `sim`), `OUT/run.mcap` (every sample, one channel per topic, JSON
//! encoded so Foxglove and the `mcap` package read it), and `OUT/recorder.json` (counts,
//! incarnations, gaps and failsafe bits per topic). Not on the control path: it drains its
//! queues every few milliseconds instead of being woken per sample.
//!
//! Crash safety: everything is flushed together every `--flush-ms` (wall) and at the stop or
//! SIGTERM; after a SIGKILL the files are valid up to the last flush (see `files.rs`). A
//! recorder restarted in the same run (same run id, found in `recorder.json`) appends to
//! `log.csv`, closes the dead one's MCAP file and starts the next (`run.1.mcap`, ...), and
//! carries on the sequence accounting from the last flush.

mod files;
mod join;
mod seq;

use clap::Parser;
use files::{close_unfinished_mcap, mcap_name, write_atomic, CsvFile, McapEnd, McapFile};
use igc::msg::{service, ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res};
use join::Joiner;
use seq::{Seen, SeqCheck};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

fn main() -> ExitCode {
    igc_runtime::args::run_process("recorder", run)
}

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Flush `log.csv`, the MCAP file and `recorder.json` at least this often, ms (wall).
    #[arg(long, default_value_t = 100)]
    flush_ms: u64,
}

/// Drain period.
const DRAIN: Duration = Duration::from_millis(5);

const TOPICS: [&str; 4] = [
    service::STATE,
    service::FIELD,
    service::SETPOINT,
    service::ACTUATOR,
];

const TITLES: [&str; 4] = [
    "igc.StateMsg",
    "igc.FieldMsg",
    "igc.SetpointMsg",
    "igc.ActuatorMsg",
];

struct Mcap {
    file: McapFile,
    channels: [u16; 4],
    scratch: Vec<u8>,
}

impl Mcap {
    fn create(path: &Path) -> Res<Mcap> {
        let mut file = McapFile::create(path)?;
        let mut channels = [0u16; 4];
        for (i, topic) in TOPICS.iter().enumerate() {
            let title = TITLES[i];
            let schema = format!(r#"{{"title":"{title}","type":"object"}}"#);
            let schema_id = file
                .writer
                .add_schema(title, "jsonschema", schema.as_bytes())?;
            channels[i] = file
                .writer
                .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        }
        Ok(Mcap {
            file,
            channels,
            scratch: Vec::with_capacity(2048),
        })
    }

    fn write<T: Serialize>(&mut self, topic: usize, seq: u64, stamp_ns: u64, msg: &T) -> Res<()> {
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, msg)?;
        self.file.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.channels[topic],
                sequence: seq as u32,
                log_time: stamp_ns,
                publish_time: stamp_ns,
            },
            &self.scratch,
        )?;
        Ok(())
    }
}

#[derive(Serialize)]
struct Status {
    t: f64,
    dist: f64,
    obs_dist: Option<f64>,
    mode: u8,
    speed: f64,
    rows: u64,
    samples: [u64; 4],
    /// OR of the newest state, setpoint and actuator failsafe codes (the launcher's status line).
    failsafe: u8,
}

/// `recorder.json`, rewritten at every flush.
#[derive(Debug, Default, Serialize, Deserialize)]
struct Report {
    /// The run id: a recorder started again in the same run carries on from this report.
    run: String,
    /// How many recorders of this run started (1 unless one was restarted).
    recorder_starts: u64,
    /// True once a recorder stopped normally (everything flushed, MCAP finished).
    complete: bool,
    flush_ms: u64,
    /// Rows in `log.csv`, and those joined with an older sample because theirs never came.
    rows: u64,
    degraded_rows: u64,
    /// The next state sequence number a row would be made of.
    next_row: u64,
    /// The MCAP files of the recording, in order.
    mcap_files: Vec<String>,
    topics: BTreeMap<String, SeqCheck>,
}

/// A fresh report, or the dead predecessor's of the same run.
fn previous_report(path: &Path, run: &str) -> Option<Report> {
    let text = std::fs::read_to_string(path).ok()?;
    let r: Report = serde_json::from_str(&text).ok()?;
    (r.run == run).then_some(r)
}

fn run() -> Res<()> {
    let args = Args::parse();
    if !(1..=60_000).contains(&args.flush_ms) {
        return Err(format!("--flush-ms must be 1..=60000, got {}", args.flush_ms).into());
    }
    let flush_every = Duration::from_millis(args.flush_ms);
    let a = &args.common;
    let (_sc, schedule) = a.load()?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    // The node first: SIGTERM is handled (flush, finish) from here on.
    let node = ipc::node(&a.run, RECORDER)?;
    let state_sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &a.run, service::STATE)?)?;
    let field_sub = ipc::subscriber(&ipc::topic::<FieldMsg>(&node, &a.run, service::FIELD)?)?;
    let setpoint_sub = ipc::subscriber(&ipc::topic::<SetpointMsg>(
        &node,
        &a.run,
        service::SETPOINT,
    )?)?;
    let actuator_sub = ipc::subscriber(&ipc::topic::<ActuatorMsg>(
        &node,
        &a.run,
        service::ACTUATOR,
    )?)?;
    let inbox = Inbox::new(&node, &a.run, RECORDER)?;
    // SIGTERM/SIGINT handlers are installed by `run_process` before anything else: a SIGTERM
    // from here on is a stop, not a death.
    let report_path = a.out.join("recorder.json");
    let csv_path = a.out.join("log.csv");
    // A restart within the run appends; a new run starts the files afresh.
    let mut report = match previous_report(&report_path, &a.run) {
        Some(mut r) => {
            r.recorder_starts += 1;
            r.complete = false;
            for name in &r.mcap_files {
                let p = a.out.join(name);
                if let Ok(McapEnd::Repaired { cut }) = close_unfinished_mcap(&p) {
                    igc::say!(
                        "recorder: closed {} left by the previous recorder ({cut} bytes of a partial record dropped)",
                        p.display()
                    );
                }
            }
            igc::say!(
                "recorder: restarted (start {} of run {}): appending to {}",
                r.recorder_starts,
                a.run,
                csv_path.display()
            );
            r
        }
        None => {
            // Segments of an earlier run in this directory would read as part of this one.
            for n in 1.. {
                let p = a.out.join(mcap_name(n));
                if std::fs::remove_file(&p).is_err() {
                    break;
                }
            }
            Report {
                run: a.run.clone(),
                recorder_starts: 1,
                topics: TOPICS
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        let step = [
                            None,
                            Some(schedule.divider),
                            Some(schedule.divider),
                            Some(1),
                        ];
                        (t.to_string(), SeqCheck::new(i != 1, step[i]))
                    })
                    .collect(),
                ..Report::default()
            }
        }
    };
    report.flush_ms = args.flush_ms;
    let restarted = report.recorder_starts > 1;
    let mut checks: [SeqCheck; 4] = Default::default();
    for (i, t) in TOPICS.iter().enumerate() {
        checks[i] = report.topics.remove(*t).unwrap_or_default();
    }
    let mut csv = if restarted {
        CsvFile::append(&csv_path)?
    } else {
        CsvFile::create(&csv_path)?
    };
    let mcap_index = if restarted {
        (report.mcap_files.len()..)
            .find(|&n| !a.out.join(mcap_name(n)).exists())
            .unwrap_or(report.mcap_files.len())
    } else {
        0
    };
    let name = mcap_name(mcap_index);
    let mut mcap = Mcap::create(&a.out.join(&name))?;
    report.mcap_files.push(name);

    let mut joiner = Joiner::new(a.clock, schedule);
    joiner.next_row = report.next_row;
    joiner.rows = report.rows;
    joiner.degraded_rows = report.degraded_rows;
    let bound = 2 * schedule.divider;
    let mut last_state: Option<StateMsg> = None;
    let mut last_field: Option<FieldMsg> = None;
    // Newest failsafe code per topic with one: state, setpoint, actuator.
    let mut failsafe_now = [0u8; 3];

    // Everything flushed together: CSV lines, an MCAP chunk, then the report that counts them.
    let flush = |csv: &mut CsvFile,
                 mcap: &mut Mcap,
                 checks: &mut [SeqCheck; 4],
                 joiner: &Joiner,
                 report: &mut Report,
                 stop: bool|
     -> Res<()> {
        csv.flush()?;
        if stop {
            mcap.file.finish()?;
        } else {
            mcap.file.flush()?;
        }
        // States whose derived samples may still be on their way are not judged yet.
        let last_state = checks[0].last.unwrap_or(0);
        let until = if stop {
            last_state
        } else {
            last_state.saturating_sub(bound)
        };
        for c in checks.iter_mut() {
            c.update_report(until);
        }
        report.rows = joiner.rows;
        report.degraded_rows = joiner.degraded_rows;
        report.next_row = joiner.next_row;
        report.complete = stop;
        report.topics = TOPICS
            .iter()
            .zip(checks.iter())
            .map(|(t, c)| (t.to_string(), c.clone()))
            .collect();
        let text = serde_json::to_string_pretty(&report)? + "\n";
        report.topics.clear();
        write_atomic(&report_path, &text)
    };
    // At once: the report names this run before any row reaches the log, so a recorder
    // restarted after a kill appends instead of starting afresh.
    flush(
        &mut csv,
        &mut mcap,
        &mut checks,
        &joiner,
        &mut report,
        false,
    )?;
    let mut last_flush = Instant::now();
    let mut hb = igc_runtime::heartbeat::Heartbeat::new(&node, &a.run, RECORDER)?;
    loop {
        if let Some(s) = last_state {
            hb.progress(s.header.seq, s.header.t)?;
        } else {
            hb.beat()?;
        }
        // A signal that interrupts the wait is not an error (a stop/continue); SIGTERM or
        // SIGINT is a stop: flush and finish.
        let stopped = inbox.wait(DRAIN)?.has(wake::STOP);
        let stop = stopped || inbox.terminated();
        // Drain everything queued; with `stop`, everything published before the stop is here.
        while let Some(s) = ipc::next(&state_sub)? {
            let h = s.header;
            if checks[0].see(h.seq, h.stamp_ns) == Seen::NewIncarnation {
                // The plant restarted: finish the old rows, then start again from this state.
                joiner.join(true, &mut csv.pending)?;
                joiner.new_state_incarnation(&s);
                igc::say!("recorder: the plant restarted (state seq {})", h.seq);
            }
            checks[0].see_failsafe(s.failsafe);
            failsafe_now[0] = s.failsafe;
            mcap.write(0, h.seq, h.stamp_ns, &s)?;
            joiner.state(s);
            last_state = Some(s);
        }
        while let Some(s) = ipc::next(&field_sub)? {
            let h = s.header;
            checks[1].see(h.seq, h.stamp_ns);
            checks[1].see_source(h.source_seq);
            mcap.write(1, h.seq, h.stamp_ns, &s)?;
            joiner.field(s);
            last_field = Some(s);
        }
        while let Some(s) = ipc::next(&setpoint_sub)? {
            let h = s.header;
            checks[2].see(h.seq, h.stamp_ns);
            checks[2].see_source(h.source_seq);
            checks[2].see_failsafe(s.failsafe);
            failsafe_now[1] = s.failsafe;
            mcap.write(2, h.seq, h.stamp_ns, &s)?;
            joiner.setpoint(s);
        }
        while let Some(s) = ipc::next(&actuator_sub)? {
            let h = s.header;
            checks[3].see(h.seq, h.stamp_ns);
            checks[3].see_source(h.source_seq);
            checks[3].see_failsafe(s.failsafe);
            failsafe_now[2] = s.failsafe;
            mcap.write(3, h.seq, h.stamp_ns, &s)?;
            joiner.actuator(s);
        }
        joiner.join(stop, &mut csv.pending)?;
        if stop || last_flush.elapsed() >= flush_every {
            flush(&mut csv, &mut mcap, &mut checks, &joiner, &mut report, stop)?;
            last_flush = Instant::now();
            if let (Some(x), Some(f)) = (last_state, last_field) {
                let status = Status {
                    t: x.header.t,
                    dist: igc::Vector3::from(f.d).norm(),
                    obs_dist: f.obs_dist.is_finite().then_some(f.obs_dist),
                    mode: f.mode,
                    speed: igc::Vector3::from(x.v).norm(),
                    rows: joiner.rows,
                    samples: [
                        checks[0].count,
                        checks[1].count,
                        checks[2].count,
                        checks[3].count,
                    ],
                    failsafe: failsafe_now.iter().fold(0, |a, b| a | b),
                };
                write_atomic(&a.out.join("status.json"), &serde_json::to_string(&status)?)?;
            }
        }
        if stop {
            break;
        }
    }
    if a.clock == Clock::Lockstep && joiner.degraded_rows > 0 {
        igc::say!(
            "recorder: {} rows joined with an older sample (theirs never came)",
            joiner.degraded_rows
        );
    }
    Ok(())
}
