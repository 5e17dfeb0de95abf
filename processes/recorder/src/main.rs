//! `igc-recorder`: subscribes to every topic and writes `OUT/log.csv` (the same rows, byte for
//! byte, as the in-process `sim`), `OUT/run.mcap` (every sample, one channel per topic, JSON
//! encoded so Foxglove and the `mcap` package read it), and `OUT/recorder.json` (counts,
//! incarnations, gaps, losses and failsafe bits per topic, and the rows it made, made partial or
//! could not make).
//!
//! An observer, never on the control path: its queues overwrite their oldest samples when full
//! (no publisher ever waits for it), and it counts from the sequence numbers exactly what it lost.
//! It drains all four queues every few milliseconds instead of being woken per sample, and
//! publishes a heartbeat with the newest state it took (in lockstep the plant paces the run to
//! it, so that nothing is lost). A stop and continue (SIGSTOP, SIGCONT) or any signal that
//! interrupts its wait is not an error: it carries on; only SIGTERM, SIGINT or the STOP event
//! end it.
//!
//! Crash safety: everything is flushed together every `--flush-ms` (wall) and at the stop or
//! SIGTERM; after a SIGKILL, or when the disk is full, the files are valid up to the last flush
//! (see `files.rs`), and a write that fails ends the recorder with an error naming the file. A
//! recorder restarted into its run by the launcher (`--join`, and `recorder.json` of the same
//! run id) appends to `log.csv`, closes the dead one's MCAP file and starts the next
//! (`run.1.mcap`, ...), and carries on the sequence accounting from the last flush. Any other
//! start is a new recording: the files start afresh (the launcher has removed the previous
//! run's).

mod files;
mod foxglove;
mod join;
mod live;
mod params;
mod seq;
mod take;

use clap::Parser;
use files::{close_unfinished_mcap, mcap_name, write_atomic, CsvFile, McapEnd, McapFile};
use foxglove::SceneWriter;
use iceoryx2::node::Node;
use igc::msg::{service, ActuatorMsg, FieldMsg, Header, SetpointMsg, StateMsg};
use igc::scene::Scene;
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::executor::{run_observer, Context, End, Flow, Observer, Opening, Turn};
use igc_runtime::ipc::{self, process::RECORDER, Res, Sub, Svc, QUEUE_DEPTH};
use join::{Joiner, RowCounts};
use live::{ChannelSpec, Live, LiveReport};
use seq::SeqCheck;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use take::{Taker, ACTUATOR, FIELD, SETPOINT, STATE};

fn main() -> ExitCode {
    let args = Args::parse();
    igc_runtime::executor::observe(
        RECORDER,
        args.common.clone(),
        |o| open_ports(o, &args),
        |cx, opened| run(cx, &args, opened),
    )
}

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Flush `log.csv`, the MCAP file and `recorder.json` at least this often, ms (wall).
    #[arg(long, default_value_t = 100)]
    flush_ms: u64,
    /// Serve the channels of `run.mcap` live over the Foxglove WebSocket protocol at HOST:PORT
    /// (port 0: one the system picks; the recorder says which).
    #[arg(long, value_name = "HOST:PORT")]
    foxglove: Option<String>,
    /// The plant's slot publishes the truth beside its states (`igc/truth`: the set's own
    /// plant on its estimator): the rows show the truth, the states in their `est_*` columns.
    #[arg(long)]
    truth: bool,
}

/// Drain period.
const DRAIN: Duration = Duration::from_millis(5);

/// Samples taken from one queue before the next queue's turn.
const BATCH: usize = 64;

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

/// The channel of the live parameter changes (`params.csv`'s rows, one message each).
const PARAMS_TOPIC: &str = "/params";
const PARAMS_TITLE: &str = "igc.ParamChange";

struct Mcap {
    file: McapFile,
    channels: [u16; 4],
    params_channel: u16,
    /// Its index among [`channel_specs`] (the live view's).
    params_live: usize,
    /// The truth's channel and live index, with `--truth`.
    truth: Option<(u16, usize)>,
    scratch: Vec<u8>,
    /// MCAP time of plant time 0, ns (see [`foxglove::plant_ns`]).
    epoch_ns: u64,
    scene: SceneWriter,
    /// The live view, when `--foxglove` asked for it: each message written is handed to it.
    live: Option<Live>,
}

/// What the MCAP file says about its run besides the samples.
struct RunInfo<'a> {
    run: &'a str,
    clock: Clock,
    /// The scenario file the processes read (the run's copy) and its bytes, as flown.
    scenario_path: &'a Path,
    scenario: &'a [u8],
    duration: f64,
    epoch_ns: u64,
    recorder_start: u64,
    file_name: &'a str,
}

/// The raw topics' JSON schema (a title and an object: the fields are the message's).
fn raw_schema(title: &str) -> String {
    format!(r#"{{"title":"{title}","type":"object"}}"#)
}

/// The raw truth's channel (`--truth`): after every other, so the others keep their indexes.
const TRUTH_TITLE: &str = "igc.StateMsg";

/// Every channel of the MCAP file, in the order of the live view's channel indexes: the four
/// raw topics, the scene's, the parameter changes, and with `truth` the truth's.
fn channel_specs(truth: bool) -> Vec<ChannelSpec> {
    let raw = TOPICS.iter().zip(TITLES).map(|(topic, title)| ChannelSpec {
        topic: topic.to_string(),
        schema_name: title.to_string(),
        schema: raw_schema(title).into_bytes(),
    });
    let params = ChannelSpec {
        topic: PARAMS_TOPIC.to_string(),
        schema_name: PARAMS_TITLE.to_string(),
        schema: raw_schema(PARAMS_TITLE).into_bytes(),
    };
    let truth = truth.then(|| ChannelSpec {
        topic: service::TRUTH.to_string(),
        schema_name: TRUTH_TITLE.to_string(),
        schema: raw_schema(TRUTH_TITLE).into_bytes(),
    });
    raw.chain(foxglove::channel_specs())
        .chain(std::iter::once(params))
        .chain(truth)
        .collect()
}

impl Mcap {
    fn create(
        path: &Path,
        scene: Scene,
        info: &RunInfo,
        live: Option<Live>,
        truth: bool,
    ) -> Res<Mcap> {
        let mut file = McapFile::create(path)?;
        let mut channels = [0u16; 4];
        for (i, topic) in TOPICS.iter().enumerate() {
            let title = TITLES[i];
            let schema = raw_schema(title);
            let schema_id = file
                .writer
                .add_schema(title, "jsonschema", schema.as_bytes())?;
            channels[i] = file
                .writer
                .add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        }
        let scene = SceneWriter::new(&mut file.writer, scene, info.epoch_ns)?;
        let params_schema = file.writer.add_schema(
            PARAMS_TITLE,
            "jsonschema",
            raw_schema(PARAMS_TITLE).as_bytes(),
        )?;
        let params_channel =
            file.writer
                .add_channel(params_schema, PARAMS_TOPIC, "json", &BTreeMap::new())?;
        let truth = match truth {
            true => {
                let schema = raw_schema(TRUTH_TITLE);
                let id = file
                    .writer
                    .add_schema(TRUTH_TITLE, "jsonschema", schema.as_bytes())?;
                let channel =
                    file.writer
                        .add_channel(id, service::TRUTH, "json", &BTreeMap::new())?;
                Some((channel, channel_specs(true).len() - 1))
            }
            false => None,
        };
        file.writer.attach(&mcap::Attachment {
            log_time: info.epoch_ns,
            create_time: info.epoch_ns,
            name: "scenario.toml".into(),
            media_type: "application/toml".into(),
            data: std::borrow::Cow::Borrowed(info.scenario),
        })?;
        let clock = match info.clock {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        };
        let metadata: BTreeMap<String, String> = [
            ("run", info.run.to_string()),
            ("clock", clock.to_string()),
            ("scenario", info.scenario_path.display().to_string()),
            ("scenario_bytes", info.scenario.len().to_string()),
            ("duration_s", info.duration.to_string()),
            ("plant_time_epoch_ns", info.epoch_ns.to_string()),
            (
                "log_time",
                "plant time: plant_time_epoch_ns + t (ns) on every channel".to_string(),
            ),
            ("recorder_start", info.recorder_start.to_string()),
            ("file", info.file_name.to_string()),
            ("igc_version", env!("CARGO_PKG_VERSION").to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        file.writer.write_metadata(&mcap::records::Metadata {
            name: "igc.run".into(),
            metadata,
        })?;
        Ok(Mcap {
            file,
            channels,
            params_channel,
            params_live: channel_specs(false).len() - 1,
            truth,
            scratch: Vec::with_capacity(2048),
            epoch_ns: info.epoch_ns,
            scene,
            live,
        })
    }

    fn write<T: Serialize>(&mut self, topic: usize, h: &Header, msg: &T) -> Res<()> {
        self.write_on((self.channels[topic], topic), h, msg)
    }

    /// The truth beside a state (`--truth`).
    fn write_truth(&mut self, s: &StateMsg) -> Res<()> {
        match self.truth {
            Some(channel) => self.write_on(channel, &s.header, s),
            None => Ok(()),
        }
    }

    /// `msg` on MCAP channel `channel` (and the live view's channel `live`).
    fn write_on<T: Serialize>(
        &mut self,
        (channel, live): (u16, usize),
        h: &Header,
        msg: &T,
    ) -> Res<()> {
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, msg)?;
        // Plant time, as the scene channels: Foxglove plays the flight at its pace. The
        // monotonic publish stamp stays in the message (`header.stamp_ns`).
        let ns = foxglove::plant_ns(self.epoch_ns, h.t);
        self.file.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: channel,
                sequence: h.seq as u32,
                log_time: ns,
                publish_time: ns,
            },
            &self.scratch,
        )?;
        if let Some(live_view) = &mut self.live {
            live_view.log(live, &self.scratch, ns);
        }
        Ok(())
    }

    /// A live parameter change, at the plant time it is in force from.
    fn write_param(&mut self, m: &igc::msg::ParamsMsg) -> Res<()> {
        let name = igc::tuning::Param::from_index(m.param).map_or("?", |p| p.name());
        let applied = m.status == igc::tuning::status::APPLIED;
        let msg = serde_json::json!({
            "t": m.header.t,
            "rev": m.rev,
            "name": name,
            "value": m.requested,
            "previous": m.previous,
            "source": igc::tuning::source::name(m.source),
            "status": if applied { "applied" } else { "refused" },
            "request_id": m.request_id,
        });
        self.scratch.clear();
        serde_json::to_writer(&mut self.scratch, &msg)?;
        let ns = foxglove::plant_ns(self.epoch_ns, m.header.t);
        self.file.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.params_channel,
                sequence: m.header.seq as u32,
                log_time: ns,
                publish_time: ns,
            },
            &self.scratch,
        )?;
        if let Some(live) = &mut self.live {
            live.log(self.params_live, &self.scratch, ns);
        }
        Ok(())
    }

    /// The scene messages of the rows made since the last call.
    fn scene_rows(&mut self, rows: &mut Vec<igc::log::LogRow>) -> Res<()> {
        let mut last_t = None;
        for row in rows.drain(..) {
            self.scene.row(
                &mut self.file.writer,
                &mut self.scratch,
                &mut self.live,
                &row,
            )?;
            last_t = Some(row.t);
        }
        if let (Some(live), Some(t)) = (&self.live, last_t) {
            live.time(foxglove::plant_ns(self.epoch_ns, t));
        }
        Ok(())
    }
}

/// The wall clock now, floored to a whole second, ns since the UNIX epoch: the MCAP time of
/// plant time 0 of a new recording.
fn epoch_now_ns() -> u64 {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    s * 1_000_000_000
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
    failsafe: igc::failsafe::Code,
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
    /// `rows`, `degraded_rows`, `partial_rows`, `rows_lost`, ..., `next_row`.
    #[serde(flatten)]
    rows: RowCounts,
    /// The MCAP files of the recording, in order.
    mcap_files: Vec<String>,
    /// MCAP time (`log_time`) of plant time 0, ns since the UNIX epoch: the wall clock at the
    /// recording's start, kept by a restarted recorder.
    #[serde(default)]
    plant_time_epoch_ns: u64,
    topics: BTreeMap<String, SeqCheck>,
    /// The live parameter changes: rows of `params.csv`, and the changes and revisions it lacks
    /// (`complete` is false while one is missing).
    #[serde(default)]
    params: params::ParamAccount,
    /// What went to the live view (`--foxglove`), this recorder's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    live: Option<LiveReport>,
}

/// The dead predecessor's report of the same run, if there is one.
fn previous_report(path: &Path, run: &str) -> Option<Report> {
    let text = std::fs::read_to_string(path).ok()?;
    let r: Report = serde_json::from_str(&text).ok()?;
    (r.run == run).then_some(r)
}

/// The four queues, and the truth's with `--truth`.
struct Ports {
    state: Sub<StateMsg>,
    /// `igc/truth`, with `--truth`.
    truth: Option<Sub<StateMsg>>,
    field: Sub<FieldMsg>,
    setpoint: Sub<SetpointMsg>,
    actuator: Sub<ActuatorMsg>,
}

/// The next sample in a queue, with the id of the publisher that sent it.
fn next_with_publisher<T: igc::msg::Wire>(sub: &Sub<T>) -> Res<Option<(T, u128)>> {
    Ok(sub
        .receive()?
        .map(|s| (s.payload().0, s.header().publisher_id().value())))
}

impl Ports {
    fn new(node: &Node<Svc>, run: &str, truth: bool) -> Res<Ports> {
        let states = |name| ipc::subscriber(&ipc::topic::<StateMsg>(node, run, name)?);
        Ok(Ports {
            state: states(service::STATE)?,
            truth: truth.then(|| states(service::TRUTH)).transpose()?,
            field: ipc::subscriber(&ipc::topic::<FieldMsg>(node, run, service::FIELD)?)?,
            setpoint: ipc::subscriber(&ipc::topic::<SetpointMsg>(node, run, service::SETPOINT)?)?,
            actuator: ipc::subscriber(&ipc::topic::<ActuatorMsg>(node, run, service::ACTUATOR)?)?,
        })
    }

    /// Takes what is queued on all four topics (and the truth, with `--truth`): at most one queue's depth per topic, which
    /// is everything queued when the drain began, so a drain ends even while the publishers
    /// outpace the recorder (then the rows are joined and flushed and the heartbeat goes out
    /// before the next). In rounds of at most [`BATCH`] samples per topic: after a stall the
    /// queues are full, and draining one whole queue first would let the others overflow
    /// meanwhile. Each round takes states first: a derived sample is published after the state
    /// it was computed from. Finished rows of a restarted plant go to `out`. Returns true if a
    /// topic may have more queued.
    fn drain(&self, taker: &mut Taker, mcap: &mut Mcap, out: &mut String) -> Res<bool> {
        let mut left = [QUEUE_DEPTH; 4];
        let mut truths_left = QUEUE_DEPTH;
        loop {
            let taken = [
                take_some(&self.state, STATE, &mut left, mcap, |s, id| {
                    taker.state(s, id, out)
                })?,
                take_truths(self.truth.as_ref(), &mut truths_left, mcap, taker)?,
                take_some(&self.field, FIELD, &mut left, mcap, |s, id| {
                    taker.field(s, id);
                    Ok(())
                })?,
                take_some(&self.setpoint, SETPOINT, &mut left, mcap, |s, id| {
                    taker.setpoint(s, id);
                    Ok(())
                })?,
                take_some(&self.actuator, ACTUATOR, &mut left, mcap, |s, id| {
                    taker.actuator(s, id);
                    Ok(())
                })?,
            ];
            if taken.iter().sum::<usize>() == 0 {
                return Ok(left.contains(&0) || truths_left == 0);
            }
        }
    }
}

/// [`take_some`] of the truth's queue.
fn take_truths(
    sub: Option<&Sub<StateMsg>>,
    left: &mut usize,
    mcap: &mut Mcap,
    taker: &mut Taker,
) -> Res<usize> {
    let Some(sub) = sub else {
        return Ok(0);
    };
    let most = BATCH.min(*left);
    let mut n = 0;
    while n < most {
        let Some((s, id)) = next_with_publisher(sub)? else {
            break;
        };
        mcap.write_truth(&s)?;
        taker.truth(s, Some(id));
        n += 1;
    }
    *left -= n;
    Ok(n)
}

/// Takes at most [`BATCH`] samples, and at most `left[topic]`, from one queue: each to the
/// MCAP file, then to `take`. Returns how many.
fn take_some<T: igc::msg::Wire + igc::msg::Stamped + Serialize>(
    sub: &Sub<T>,
    topic: usize,
    left: &mut [usize; 4],
    mcap: &mut Mcap,
    mut take: impl FnMut(T, Option<u128>) -> Res<()>,
) -> Res<usize> {
    let most = BATCH.min(left[topic]);
    for n in 0..most {
        let Some((s, id)) = next_with_publisher(sub)? else {
            left[topic] -= n;
            return Ok(n);
        };
        mcap.write(topic, s.header(), &s)?;
        take(s, Some(id))?;
    }
    left[topic] -= most;
    Ok(most)
}

/// The recorder's open files.
struct Files {
    csv: CsvFile,
    mcap: Mcap,
    report_path: PathBuf,
}

/// Flushes everything together: CSV lines, an MCAP chunk (the summary and footer at the stop),
/// then the report that counts them. States whose derived samples may still be on their way
/// (the last `bound`) are not judged before the stop.
fn flush(
    files: &mut Files,
    taker: &mut Taker,
    report: &mut Report,
    params: &params::ParamAccount,
    bound: u64,
    stop: bool,
) -> Res<()> {
    files.csv.flush()?;
    if stop {
        files.mcap.file.finish()?;
    } else {
        files.mcap.file.flush()?;
    }
    let last_state = taker.checks[STATE].last.unwrap_or(0);
    let until = if stop {
        last_state
    } else {
        last_state.saturating_sub(bound)
    };
    for c in taker.checks.iter_mut().chain(taker.truth_check.as_mut()) {
        c.update_report(until);
    }
    report.rows = taker.joiner.counts.clone();
    report.live = files.mcap.live.as_ref().map(Live::report);
    report.params = params.clone();
    // Stopped normally, and no parameter change missing from `params.csv`.
    report.complete = stop && params.whole();
    report.topics = TOPICS
        .iter()
        .zip(taker.checks.iter())
        .map(|(t, c)| (t.to_string(), c.clone()))
        .chain((taker.truth_check.as_ref()).map(|c| (service::TRUTH.to_string(), c.clone())))
        .collect();
    let text = serde_json::to_string_pretty(&report)? + "\n";
    report.topics.clear();
    write_atomic(&files.report_path, &text)
}

/// The launcher's status line, from the newest samples.
fn write_status(out: &Path, taker: &Taker) -> Res<()> {
    let (Some(x), Some(f)) = (taker.last_state, taker.last_field) else {
        return Ok(());
    };
    let status = Status {
        t: x.header.t,
        dist: igc::Vector3::from(f.d).norm(),
        obs_dist: f.obs_dist.is_finite().then_some(f.obs_dist),
        mode: f.mode,
        speed: igc::Vector3::from(x.v).norm(),
        rows: taker.joiner.counts.rows,
        samples: [0, 1, 2, 3].map(|i| taker.checks[i].count),
        failsafe: taker.failsafe_now.iter().fold(0, |a, b| a | b),
    };
    write_atomic(&out.join("status.json"), &serde_json::to_string(&status)?)
}

/// A fresh report for run `run`: every topic's accounting empty.
fn fresh_report(run: &str, divider: u64) -> Report {
    let steps = [None, Some(divider), Some(divider), Some(1)];
    Report {
        run: run.to_string(),
        recorder_starts: 1,
        topics: TOPICS
            .iter()
            .enumerate()
            .map(|(i, t)| (t.to_string(), SeqCheck::new(i != FIELD, steps[i])))
            .collect(),
        ..Report::default()
    }
}

/// The dead predecessor's report, its MCAP files closed so that every reader opens them.
fn carry_on(mut r: Report, out: &Path, csv_path: &Path) -> Report {
    r.recorder_starts += 1;
    r.complete = false;
    for name in &r.mcap_files {
        let p = out.join(name);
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
        r.run,
        csv_path.display()
    );
    r
}

/// What the recording lacks, on stderr at the end (the counts are in `recorder.json`).
fn say_losses(taker: &Taker, clock: Clock) {
    let truth = taker.truth_check.as_ref().map(|c| (&service::TRUTH, c));
    for (topic, c) in TOPICS.iter().zip(&taker.checks).chain(truth) {
        if c.lost > 0 {
            let span = match (c.lost_intervals.first(), c.lost_intervals.last()) {
                (Some(a), Some(b)) => format!(
                    ", {} interval(s) between t = {:.3} s and {:.3} s",
                    c.lost_intervals.len(),
                    a.t_before.unwrap_or(0.0),
                    b.t_after
                ),
                _ => String::new(),
            };
            igc::say!(
                "recorder: {topic}: {} samples lost (gaps in the sequence: overwritten in its queue while it was behind, or, across a split set's link, never delivered){span}",
                c.lost
            );
        }
    }
    let r = &taker.joiner.counts;
    if r.rows_lost > 0 {
        igc::say!(
            "recorder: {} log rows not made: their state, next state or (with the truth beside the states) a truth never reached the recorder",
            r.rows_lost
        );
    }
    if r.partial_rows > 0 {
        let by = r.partial_rows_by_topic;
        igc::say!(
            "recorder: {} rows written with a topic's columns NaN (nothing to show: field {}, setpoint {}, actuator {})",
            r.partial_rows,
            by.field,
            by.setpoint,
            by.actuator
        );
    }
    if clock == Clock::Lockstep && r.degraded_rows > 0 {
        igc::say!(
            "recorder: {} rows joined with an older sample (theirs never came)",
            r.degraded_rows
        );
    }
}

/// Parameter changes `params.csv` lacks, on stderr at the end (also in `recorder.json`).
fn say_param_losses(p: &params::ParamAccount) {
    let ranges = |r: &[[u64; 2]]| {
        r.iter()
            .map(|[a, b]| {
                if a == b {
                    a.to_string()
                } else {
                    format!("{a}-{b}")
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    if p.lost > 0 {
        igc::say!(
            "recorder: params: {} changes never received (numbers {}): params.csv and /params lack them",
            p.lost,
            ranges(&p.lost_seq)
        );
    }
    if p.revisions_lost > 0 {
        let revs: Vec<[u64; 2]> = p
            .lost_revisions
            .iter()
            .map(|[a, b]| [*a as u64, *b as u64])
            .collect();
        igc::say!(
            "recorder: params: {} applied revisions missing ({})",
            p.revisions_lost,
            ranges(&revs)
        );
    }
}

/// The recorder on the observer driver: its queues, its files and its accounting.
struct Recorder {
    out: PathBuf,
    clock: Clock,
    ports: Ports,
    params: params::ParamLog,
    files: Files,
    taker: Taker,
    report: Report,
    /// States whose derived samples may still be on their way (not judged before the stop).
    bound: u64,
    flush_every: Duration,
    last_flush: Instant,
}

impl Recorder {
    /// Takes what is queued (everything published before a stop is queued by then), joins
    /// the rows, and flushes when one is due or at the stop. True if a queue may have more.
    fn take(&mut self, turn: &mut Turn, stop: bool) -> Res<bool> {
        let files = &mut self.files;
        let backlog = self
            .ports
            .drain(&mut self.taker, &mut files.mcap, &mut files.csv.pending)?;
        for m in self.params.drain()? {
            files.mcap.write_param(&m)?;
        }
        if let Some(s) = self.taker.last_state {
            self.params.state_in_force(s.param_rev);
        }
        if let Some((seq, t)) = self.taker.progress() {
            turn.took_state(seq, t);
        }
        self.taker.joiner.join(stop, &mut files.csv.pending)?;
        files.mcap.scene_rows(&mut self.taker.joiner.made)?;
        if stop || self.last_flush.elapsed() >= self.flush_every {
            self.flush(stop)?;
            write_status(&self.out, &self.taker)?;
        }
        Ok(backlog)
    }

    fn flush(&mut self, stop: bool) -> Res<()> {
        let account = &self.params.account;
        flush(
            &mut self.files,
            &mut self.taker,
            &mut self.report,
            account,
            self.bound,
            stop,
        )?;
        self.last_flush = Instant::now();
        Ok(())
    }
}

impl Observer for Recorder {
    /// It drains every few milliseconds instead of being woken per sample.
    fn period(&self) -> Option<Duration> {
        Some(DRAIN)
    }

    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow> {
        Ok(match self.take(turn, false)? {
            true => Flow::Again,
            false => Flow::Wait,
        })
    }

    fn on_end(&mut self, turn: &mut Turn, _end: End) -> Res<()> {
        self.take(turn, true)?;
        // After the last flush: the clients have had every message (or lost them to their queue).
        if let Some(live) = &mut self.files.mcap.live {
            live.stop();
        }
        say_losses(&self.taker, self.clock);
        say_param_losses(&self.params.account);
        Ok(())
    }
}

/// What is opened before the recorder's wake-up listener: its queues, and the live view.
struct Opened {
    ports: Ports,
    live: Option<Live>,
    /// The bytes of the scenario as flown (the run's copy), for the MCAP attachment.
    scenario_bytes: Vec<u8>,
}

fn open_ports(o: Opening<'_>, args: &Args) -> Res<Opened> {
    if !(1..=60_000).contains(&args.flush_ms) {
        return Err(format!("--flush-ms must be 1..=60000, got {}", args.flush_ms).into());
    }
    let a = o.args;
    let scenario_bytes =
        std::fs::read(&a.scenario).map_err(|e| format!("{}: {e}", a.scenario.display()))?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    // The live view before the ports: an address it cannot serve (the port in use) ends the
    // recorder before its ports connect, so the launcher never starts the clock.
    let live = match &args.foxglove {
        Some(spec) => Some(start_live(spec, args.truth)?),
        None => None,
    };
    Ok(Opened {
        ports: Ports::new(o.node, &a.run, args.truth)?,
        live,
        scenario_bytes,
    })
}

fn run(cx: &mut Context, args: &Args, opened: Opened) -> Res<()> {
    let Opened {
        ports,
        live,
        scenario_bytes,
    } = opened;
    let mut recorder = open(cx, args, &scenario_bytes, ports, live)?;
    // At once: the report names this run before any row reaches the log, so a recorder
    // restarted after a kill appends instead of starting afresh.
    recorder.flush(false)?;
    run_observer(cx, &mut recorder)?;
    Ok(())
}

/// The live view on `spec` (`--foxglove HOST:PORT`).
fn start_live(spec: &str, truth: bool) -> Res<Live> {
    let addr = live::parse_addr(spec).map_err(|why| format!("--foxglove {spec}: {why}"))?;
    let live = Live::start(addr, &channel_specs(truth))?;
    igc::say!(
        "recorder: live view on ws://{} (Foxglove: Open connection -> Foxglove WebSocket)",
        live.addr()
    );
    Ok(live)
}

/// The report this recorder carries on (a restart by the launcher into the running set, with
/// `recorder.json` of the same run id) or starts afresh (any other start, even with a run id
/// used before).
fn open_report(a: &ProcessArgs, divider: u64, flush_ms: u64) -> Report {
    let report_path = a.out.join("recorder.json");
    let previous = a
        .join
        .then(|| previous_report(&report_path, &a.run))
        .flatten();
    let mut report = match previous {
        Some(r) => carry_on(r, &a.out, &a.out.join("log.csv")),
        None => fresh_report(&a.run, divider),
    };
    report.flush_ms = flush_ms;
    if report.plant_time_epoch_ns == 0 {
        report.plant_time_epoch_ns = epoch_now_ns();
    }
    report
}

/// The recorder's files, its parameter log and its accounting, opened for `report`.
fn open(
    cx: &Context,
    args: &Args,
    scenario_bytes: &[u8],
    ports: Ports,
    live: Option<Live>,
) -> Res<Recorder> {
    let (a, sc, schedule) = (&cx.args, &cx.sc, cx.schedule);
    let layout = igc::log::Layout::from_scenario(sc);
    let mut report = open_report(a, schedule.divider, args.flush_ms);
    let restarted = report.recorder_starts > 1;
    // A dead recorder's MCAP file (closed by `carry_on`) ends at its last flush: the changes
    // after it go into the next file, from the service's history.
    let mcap_params_next = if restarted {
        let files: Vec<PathBuf> = report.mcap_files.iter().map(|f| a.out.join(f)).collect();
        params::next_seq_in_mcap(&files, PARAMS_TOPIC)
    } else {
        0
    };
    let params = params::ParamLog::open(&cx.node, &a.run, &a.out, restarted, mcap_params_next)?;
    let mut checks: [SeqCheck; 4] = Default::default();
    for (i, t) in TOPICS.iter().enumerate() {
        checks[i] = report.topics.remove(*t).unwrap_or_default();
    }
    let truth_check = args.truth.then(|| {
        (report.topics.remove(service::TRUTH)).unwrap_or_else(|| SeqCheck::new(true, None))
    });
    let csv_path = a.out.join("log.csv");
    let csv = if restarted {
        CsvFile::append(&csv_path, &layout)?
    } else {
        CsvFile::create(&csv_path, &layout)?
    };
    let mcap = open_mcap(cx, &mut report, scenario_bytes, live, args.truth)?;
    let mut joiner =
        Joiner::new(a.clock, schedule).with_script(igc::fault::FaultScript::new(&sc.faults));
    if args.truth {
        joiner = joiner.with_truth();
    }
    joiner.layout = layout;
    joiner.counts = report.rows.clone();
    Ok(Recorder {
        out: a.out.clone(),
        clock: a.clock,
        ports,
        params,
        files: Files {
            csv,
            mcap,
            report_path: a.out.join("recorder.json"),
        },
        taker: Taker {
            truth_check,
            ..Taker::new(checks, joiner)
        },
        report,
        bound: 2 * schedule.divider,
        flush_every: Duration::from_millis(args.flush_ms),
        last_flush: Instant::now(),
    })
}

/// The next MCAP file of the recording (`run.mcap`, or after a restart the first unused
/// `run.N.mcap`), named in `report`.
fn open_mcap(
    cx: &Context,
    report: &mut Report,
    scenario_bytes: &[u8],
    live: Option<Live>,
    truth: bool,
) -> Res<Mcap> {
    let a = &cx.args;
    let mcap_index = if report.recorder_starts > 1 {
        (report.mcap_files.len()..)
            .find(|&n| !a.out.join(mcap_name(n)).exists())
            .unwrap_or(report.mcap_files.len())
    } else {
        0
    };
    let name = mcap_name(mcap_index);
    let info = RunInfo {
        run: &a.run,
        clock: a.clock,
        scenario_path: &a.scenario,
        scenario: scenario_bytes,
        duration: cx.sc.duration,
        epoch_ns: report.plant_time_epoch_ns,
        recorder_start: report.recorder_starts,
        file_name: &name,
    };
    let mcap = Mcap::create(
        &a.out.join(&name),
        Scene::from_scenario(&cx.sc),
        &info,
        live,
        truth,
    )?;
    report.mcap_files.push(name);
    Ok(mcap)
}
