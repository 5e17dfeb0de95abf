//! `igc-recorder`: subscribes to every topic and writes `OUT/log.csv` (the same rows, byte for
//! byte, as the in-process `sim`), `OUT/run.mcap` (every sample, one channel per topic, JSON
//! encoded so Foxglove and the `mcap` package read it), and `OUT/recorder.json` (counts and
//! sequence gaps per topic). Not on the control path: it drains its queues every few
//! milliseconds instead of being woken per sample.

use clap::Parser;
use igc::ipc::{self, process::*, wake, Inbox, Res};
use igc::log::CsvLog;
use igc::msg::{service, ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc::runtime::{Clock, ProcessArgs, Schedule};
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

fn main() -> ExitCode {
    igc::runtime::run_process("recorder", run)
}

/// Drain period, and the bound on how old unflushed data can get.
const DRAIN: Duration = Duration::from_millis(5);
const FLUSH: Duration = Duration::from_millis(200);

/// Sequence bookkeeping of one topic.
#[derive(Debug, Default, Serialize)]
struct SeqCheck {
    count: u64,
    first: Option<u64>,
    last: Option<u64>,
    /// Missing sequence numbers as `[from, to]` ranges (inclusive), at most 100 kept.
    gaps: Vec<[u64; 2]>,
    missing: u64,
    duplicates_or_reordered: u64,
    /// Monotonic stamps of the first and last sample, ns, and the rate between them, Hz.
    first_stamp_ns: u64,
    last_stamp_ns: u64,
    rate_hz: f64,
}

impl SeqCheck {
    fn see(&mut self, seq: u64, stamp_ns: u64) {
        self.count += 1;
        if self.count == 1 {
            self.first_stamp_ns = stamp_ns;
        }
        self.last_stamp_ns = stamp_ns;
        if self.count > 1 && stamp_ns > self.first_stamp_ns {
            self.rate_hz = (self.count - 1) as f64 * 1e9 / (stamp_ns - self.first_stamp_ns) as f64;
        }
        match self.last {
            None => self.first = Some(seq),
            Some(last) if seq == last + 1 => {}
            Some(last) if seq > last + 1 => {
                self.missing += seq - last - 1;
                if self.gaps.len() < 100 {
                    self.gaps.push([last + 1, seq - 1]);
                }
            }
            Some(_) => {
                self.duplicates_or_reordered += 1;
                return;
            }
        }
        self.last = Some(seq);
    }
}

struct Mcap {
    writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 4],
    scratch: Vec<u8>,
}

const TOPICS: [&str; 4] = [
    service::STATE,
    service::FIELD,
    service::SETPOINT,
    service::ACTUATOR,
];

impl Mcap {
    fn create(path: &Path) -> Res<Mcap> {
        let file = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .create(BufWriter::new(file))?;
        let mut channels = [0u16; 4];
        for (i, topic) in TOPICS.iter().enumerate() {
            let title = [
                "igc.StateMsg",
                "igc.FieldMsg",
                "igc.SetpointMsg",
                "igc.ActuatorMsg",
            ][i];
            let schema = format!(r#"{{"title":"{title}","type":"object"}}"#);
            let schema_id = writer.add_schema(title, "jsonschema", schema.as_bytes())?;
            channels[i] = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        }
        Ok(Mcap {
            writer,
            channels,
            scratch: Vec::with_capacity(2048),
        })
    }

    fn write<T: Serialize>(&mut self, topic: usize, seq: u64, stamp_ns: u64, msg: &T) -> Res<()> {
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, msg)?;
        self.writer.write_to_known_channel(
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

/// Samples waiting to be joined into log rows.
#[derive(Default)]
struct Pending {
    states: BTreeMap<u64, StateMsg>,
    fields: BTreeMap<u64, FieldMsg>,
    setpoints: BTreeMap<u64, SetpointMsg>,
    actuators: BTreeMap<u64, ActuatorMsg>,
    next_row: u64,
    rows: u64,
}

fn newest_at_or_before<T: Copy>(m: &BTreeMap<u64, T>, k: u64) -> Option<T> {
    m.range(..=k).next_back().map(|(_, v)| *v)
}

impl Pending {
    /// Writes every row whose inputs are all here. Lockstep joins exactly what the in-process
    /// loop used; real time joins the newest samples at or before each state.
    fn join(
        &mut self,
        clock: Clock,
        schedule: &Schedule,
        csv: &mut CsvLog<BufWriter<File>>,
    ) -> Res<()> {
        loop {
            let k = self.next_row;
            let (Some(x), Some(x_next)) = (
                self.states.get(&k).copied(),
                self.states.get(&(k + 1)).copied(),
            ) else {
                return Ok(());
            };
            let base = schedule.outer_base(k);
            let parts = match clock {
                Clock::Lockstep => {
                    let (Some(f), Some(s), Some(a)) = (
                        self.fields.get(&base),
                        self.setpoints.get(&base),
                        self.actuators.get(&k),
                    ) else {
                        return Ok(());
                    };
                    Some((*f, *s, *a))
                }
                Clock::Realtime => match (
                    newest_at_or_before(&self.fields, k),
                    newest_at_or_before(&self.setpoints, k),
                    newest_at_or_before(&self.actuators, k),
                ) {
                    (Some(f), Some(s), Some(a)) => Some((f, s, a)),
                    _ => None,
                },
            };
            if let Some((f, s, a)) = parts {
                if k.is_multiple_of(schedule.log_every) {
                    let field = f.sample().ok_or("field sample with an unknown mode")?;
                    let inner = a.output().ok_or("actuator sample with an unknown mode")?;
                    let row = igc::sim::log_row(
                        &x.state(),
                        &field,
                        &s.setpoint(),
                        &inner,
                        &x_next.applied(),
                    );
                    csv.write(&row)?;
                    self.rows += 1;
                }
            }
            // Keep the newest sample at or before k of each derived topic for the next rows.
            self.states.remove(&k);
            for m in [
                &mut self.fields as &mut dyn Prune,
                &mut self.setpoints,
                &mut self.actuators,
            ] {
                m.prune_before(base.min(k));
            }
            self.next_row += 1;
        }
    }
}

trait Prune {
    fn prune_before(&mut self, k: u64);
}

impl<T> Prune for BTreeMap<u64, T> {
    /// Drops entries older than the newest one at or before `k`.
    fn prune_before(&mut self, k: u64) {
        if let Some(&keep) = self.range(..=k).next_back().map(|(key, _)| key) {
            let old: BTreeSet<u64> = self.range(..keep).map(|(key, _)| *key).collect();
            for key in old {
                self.remove(&key);
            }
        }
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
}

#[derive(Serialize)]
struct Report<'a> {
    rows: u64,
    topics: BTreeMap<&'a str, &'a SeqCheck>,
}

fn write_atomic(path: &Path, text: &str) -> Res<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}

fn run() -> Res<()> {
    let args = ProcessArgs::parse();
    let (_sc, schedule) = args.load()?;
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let node = ipc::node(&args.run, RECORDER)?;
    let state_sub = ipc::subscriber(&ipc::topic::<StateMsg>(&node, &args.run, service::STATE)?)?;
    let field_sub = ipc::subscriber(&ipc::topic::<FieldMsg>(&node, &args.run, service::FIELD)?)?;
    let setpoint_sub = ipc::subscriber(&ipc::topic::<SetpointMsg>(
        &node,
        &args.run,
        service::SETPOINT,
    )?)?;
    let actuator_sub = ipc::subscriber(&ipc::topic::<ActuatorMsg>(
        &node,
        &args.run,
        service::ACTUATOR,
    )?)?;
    let inbox = Inbox::new(&node, &args.run, RECORDER)?;
    let csv_path = args.out.join("log.csv");
    let mut csv = CsvLog::new(BufWriter::new(
        File::create(&csv_path).map_err(|e| format!("{}: {e}", csv_path.display()))?,
    ))?;
    let mut mcap = Mcap::create(&args.out.join("run.mcap"))?;
    let mut checks: [SeqCheck; 4] = Default::default();
    let mut pending = Pending::default();
    let mut last_flush = Instant::now();
    let mut last_state: Option<StateMsg> = None;
    let mut last_field: Option<FieldMsg> = None;
    loop {
        let woken = inbox.wait(DRAIN)?;
        let stop = woken.has(wake::STOP) || inbox.terminated(&node);
        // Drain everything queued; with `stop`, everything published before the stop is here.
        while let Some(s) = ipc::next(&state_sub)? {
            checks[0].see(s.header.seq, s.header.stamp_ns);
            mcap.write(0, s.header.seq, s.header.stamp_ns, &s)?;
            pending.states.insert(s.header.seq, s);
            last_state = Some(s);
        }
        while let Some(s) = ipc::next(&field_sub)? {
            checks[1].see(s.header.seq, s.header.stamp_ns);
            mcap.write(1, s.header.seq, s.header.stamp_ns, &s)?;
            pending.fields.insert(s.header.source_seq, s);
            last_field = Some(s);
        }
        while let Some(s) = ipc::next(&setpoint_sub)? {
            checks[2].see(s.header.seq, s.header.stamp_ns);
            mcap.write(2, s.header.seq, s.header.stamp_ns, &s)?;
            pending.setpoints.insert(s.header.source_seq, s);
        }
        while let Some(s) = ipc::next(&actuator_sub)? {
            checks[3].see(s.header.seq, s.header.stamp_ns);
            mcap.write(3, s.header.seq, s.header.stamp_ns, &s)?;
            pending.actuators.insert(s.header.source_seq, s);
        }
        pending.join(args.clock, &schedule, &mut csv)?;
        if stop || last_flush.elapsed() >= FLUSH {
            csv.flush()?;
            mcap.writer.flush()?;
            last_flush = Instant::now();
            if let (Some(x), Some(f)) = (last_state, last_field) {
                let status = Status {
                    t: x.header.t,
                    dist: igc::Vector3::from(f.d).norm(),
                    obs_dist: f.obs_dist.is_finite().then_some(f.obs_dist),
                    mode: f.mode,
                    speed: igc::Vector3::from(x.v).norm(),
                    rows: pending.rows,
                    samples: [
                        checks[0].count,
                        checks[1].count,
                        checks[2].count,
                        checks[3].count,
                    ],
                };
                write_atomic(
                    &args.out.join("status.json"),
                    &serde_json::to_string(&status)?,
                )?;
            }
        }
        if stop {
            break;
        }
    }
    csv.flush()?;
    mcap.writer.finish()?;
    let report = Report {
        rows: pending.rows,
        topics: TOPICS.iter().copied().zip(checks.iter()).collect(),
    };
    write_atomic(
        &args.out.join("recorder.json"),
        &(serde_json::to_string_pretty(&report)? + "\n"),
    )?;
    Ok(())
}
