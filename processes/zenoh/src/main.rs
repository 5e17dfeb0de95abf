//! `igc-zenoh`: the gateway of one part of a split set. It forwards chosen topics of its run
//! between the local iceoryx2 services and Zenoh keys `igc/<run>/<topic>`, both ways:
//!
//! - export: every sample published locally on an exported topic is encoded (`wire`) and put
//!   on `igc/<run>/<topic>`;
//! - import: every sample on `igc/<from-run>/<topic>` (`--from-run`, default the own run) is
//!   decoded and published on the local service, and the local consumers are woken as the
//!   producer would have woken them on this host (`topics::consumer_of`).
//!
//! `--part vehicle|ground` chooses the topics (`topics::Part`); `--export` and `--import`
//! override them. Exports run on a thread of their own (`export`), woken by the local producers
//! as the other part's consumers would be, and put each sample on Zenoh at once; a link that
//! cannot keep up holds that thread only (never a producer: iceoryx2 publishers do not wait),
//! and what its queue loses meanwhile is counted per topic. Imports are published into the run
//! by Zenoh's own thread as each comes (`import`; iceoryx2 publishers never wait, so neither
//! does Zenoh's thread), held until the start when launched (`--queue` at most, then dropped
//! and counted). Zenoh itself is reliable and blocking, so every loss is one the gateway
//! counts.
//!
//! Zenoh runs in peer mode, without multicast scouting: the gateway listens only on
//! `--listen` endpoints (none by default) and connects only to `--connect` ones.
//!
//! Like every process: `--scenario` and `--run`, a heartbeat (`igc/<run>/heartbeat/zenoh`),
//! its own wake service (`wake/zenoh`: STOP ends it), and SIGTERM/SIGINT. At the end its
//! counters go to stderr and to `OUT/zenoh.json`.

use clap::Parser;
use igc_runtime::args::ProcessArgs;
use igc_runtime::executor::{run_observer, Context, End, Flow, Observer, Opening, Turn};
use igc_runtime::ipc::{self, Res, Waker, Woken};
use igc_zenoh::counts::{get, Counts};
use igc_zenoh::export::{self, Exporter};
use igc_zenoh::import::{self, Importer};
use igc_zenoh::session;
use igc_zenoh::tls::Tls;
use igc_zenoh::topics::{self, Part, Routes, Topic};
use igc_zenoh::{in_words, link};
use serde::Serialize;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Which part of a split set this gateway serves: its default exports and imports.
    #[arg(long, value_enum)]
    part: Option<Part>,
    /// Topics sent to Zenoh (comma-separated: state, field, setpoint, actuator, params,
    /// params/request), instead of the part's.
    #[arg(long, value_parser = parse_topics)]
    export: Option<Topics>,
    /// Topics taken from Zenoh and published locally, instead of the part's.
    #[arg(long = "import", value_parser = parse_topics)]
    import_: Option<Topics>,
    /// The run whose keys are imported (`igc/<from-run>/<topic>`); default: `--run`.
    #[arg(long, value_parser = parse_run)]
    from_run: Option<String>,
    /// Zenoh endpoint to listen on (e.g. `tcp/10.0.0.1:7447`); repeatable; none by default.
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to; repeatable.
    #[arg(long)]
    connect: Vec<String>,
    /// Imported samples held before the start (launched), at most; more are dropped.
    #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    queue: u32,
    /// Started by `igc launch --part` as one part of a split set: hold the imports until START,
    /// tell the launcher when the other part is ready too, and carry the end of the run both
    /// ways (see `link`).
    #[arg(long, requires = "part")]
    launched: bool,
    /// Mutual TLS on the link: the CA that signed both parts' certificates (PEM); with
    /// --tls-cert and --tls-key, and tls/ endpoints.
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    tls_ca: Option<PathBuf>,
    /// This part's certificate (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    tls_cert: Option<PathBuf>,
    /// This part's private key (PEM, `chmod 600`).
    #[arg(long, requires_all = ["tls_ca", "tls_cert"])]
    tls_key: Option<PathBuf>,
    /// The link counts as lost after this long without a word from the other side, ms (Zenoh's
    /// lease; keep-alives go every quarter of it). Default: 1000 in real time, where the loss
    /// must be named within a second; 10000 (Zenoh's own) in lockstep, where a stall of the
    /// machine is no loss.
    #[arg(long, value_parser = clap::value_parser!(u64).range(200..=60_000))]
    lease_ms: Option<u64>,
    /// The longest time an exported sample waits for the gateway when its producer wakes no one
    /// on the other part (states between outer ticks, commands, parameters), us; also how often
    /// the gateway looks at the link (its own wake-ups wake it at once).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(10..=100_000))]
    poll_us: u64,
}

/// A list of topics as one flag value (clap would take a `Vec` for repeated values).
#[derive(Debug, Clone)]
struct Topics(Vec<Topic>);

fn parse_topics(s: &str) -> Result<Topics, String> {
    topics::parse_list(s).map(Topics)
}

fn parse_run(s: &str) -> Result<String, String> {
    igc_runtime::args::check_run_id(s).map(|()| s.to_string())
}

/// The process name: node `igc-<run>-zenoh`, wake service `wake/zenoh`.
const ZENOH: &str = igc_runtime::part::GATEWAY;
/// The launcher's wake service (`wake/launch`): told when the other part is ready.
const LAUNCH: &str = "launch";

fn main() -> ExitCode {
    let args = Args::parse();
    igc_runtime::executor::observe(
        ZENOH,
        args.common.clone(),
        |o| open_gateway(o, &args),
        |cx, opened| run(cx, &args, opened),
    )
}

#[derive(Debug, Serialize)]
struct TopicReport {
    topic: &'static str,
    direction: &'static str,
    key: String,
    taken: u64,
    export_lost: u64,
    sent: u64,
    send_errors: u64,
    received: u64,
    import_dropped: u64,
    published: u64,
    refused: u64,
}

/// The Zenoh configuration: peer mode, no multicast scouting, only the given endpoints.
fn zenoh_config(args: &Args) -> Res<zenoh::Config> {
    let lease_ms = args.lease_ms.unwrap_or(match args.common.clock {
        igc_runtime::args::Clock::Realtime => 1000,
        igc_runtime::args::Clock::Lockstep => 10_000,
    });
    let tls = match (&args.tls_ca, &args.tls_cert, &args.tls_key) {
        (Some(ca), Some(cert), Some(key)) => Some(Tls {
            ca: ca.clone(),
            cert: cert.clone(),
            key: key.clone(),
        }),
        _ => None,
    };
    session::config(&session::Settings {
        listen: args.listen.clone(),
        connect: args.connect.clone(),
        lease_ms,
        tls,
    })
}

/// The exported and the imported topics: the flags', or the part's.
fn routes(args: &Args) -> Res<(Vec<Topic>, Vec<Topic>)> {
    let exports = args
        .export
        .clone()
        .map(|Topics(v)| v)
        .or(args.part.map(Part::exports))
        .unwrap_or_default();
    let imports = args
        .import_
        .clone()
        .map(|Topics(v)| v)
        .or(args.part.map(Part::imports))
        .unwrap_or_default();
    if exports.is_empty() && imports.is_empty() {
        return Err("nothing to forward: give --part vehicle|ground, or --export/--import".into());
    }
    if let Some(t) = exports.iter().find(|t| imports.contains(t)) {
        return Err(format!(
            "topic `{t}` is both exported and imported: the gateway would send its own samples back"
        )
        .into());
    }
    if args.listen.is_empty() && args.connect.is_empty() {
        return Err("no Zenoh endpoint: give --listen ENDPOINT or --connect ENDPOINT".into());
    }
    Ok((exports, imports))
}

/// One counter set per topic, exports first, then imports: (topic, direction, key).
fn directions(
    run: &str,
    from_run: &str,
    exports: &[Topic],
    imports: &[Topic],
) -> Vec<(Topic, &'static str, String)> {
    let out = exports.iter().map(|&t| (t, "export", topics::key(run, t)));
    out.chain(
        imports
            .iter()
            .map(|&t| (t, "import", topics::key(from_run, t))),
    )
    .collect()
}

/// The export thread: it takes from iceoryx2 and puts on Zenoh; its last publisher ends the
/// run on the other part (`link::stop_key`), after every sample before it.
fn start_exports(
    session: &zenoh::Session,
    args: &Args,
    exports: &[Topic],
    counts: Arc<Vec<Counts>>,
) -> Res<Exporter> {
    let run = &args.common.run;
    let declare = |key: String| {
        session
            .declare_publisher(key.clone())
            // Block: only the gateway's export thread waits for a congested link (the
            // producers never wait for it, and what they publish meanwhile waits in its
            // iceoryx2 queue, or is lost from it and counted), and a link blocked for a lease
            // is closed (`session`); zenoh's own `Drop` would lose samples uncounted.
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .priority(zenoh::qos::Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| format!("declaring the Zenoh publisher {key}: {}", in_words(&e)).into())
    };
    let mut publishers = exports
        .iter()
        .map(|&t| declare(topics::key(run, t)))
        .collect::<Res<Vec<_>>>()?;
    publishers.push(declare(link::stop_key(run))?);
    let plan = export::Plan {
        run: run.clone(),
        topics: exports.to_vec(),
        stand_ins: topics::stand_ins(args.part, exports),
        poll: Duration::from_micros(args.poll_us),
    };
    Exporter::start(plan, publishers, counts)
}

/// The Zenoh subscribers of the imports: Zenoh's callbacks publish into the run (`import`).
fn subscribe_imports(
    session: &zenoh::Session,
    importer: &Arc<Importer>,
    imports: &[Topic],
    from_run: &str,
) -> Res<Vec<zenoh::pubsub::Subscriber<()>>> {
    let mut subscribers = Vec::new();
    for (j, &t) in imports.iter().enumerate() {
        let key = topics::key(from_run, t);
        let importer = importer.clone();
        subscribers.push(
            session
                .declare_subscriber(key.clone())
                .callback(move |sample| importer.offer(j, &sample.payload().to_bytes()))
                .wait()
                .map_err(|e| format!("declaring the Zenoh subscriber {key}: {}", in_words(&e)))?,
        );
    }
    Ok(subscribers)
}

/// The flag the other part's end sets: after every sample it sent before was published (one
/// Zenoh channel, in order, each published in its callback).
fn watch_remote_stop(
    session: &zenoh::Session,
    from_run: &str,
    flag: Arc<AtomicBool>,
) -> Res<zenoh::pubsub::Subscriber<()>> {
    let key = link::stop_key(from_run);
    Ok(session
        .declare_subscriber(key.clone())
        .callback(move |_| flag.store(true, Ordering::Release))
        .wait()
        .map_err(|e| format!("declaring the Zenoh subscriber {key}: {}", in_words(&e)))?)
}

fn open_gateway(o: Opening<'_>, args: &Args) -> Res<Opened> {
    let (exports, imports) = routes(args)?;
    let run = args.common.run.clone();
    let from_run = args.from_run.clone().unwrap_or_else(|| run.clone());
    // Before Zenoh starts its threads, which inherit it: in real time the link is part of the
    // control path (`--rt-priority`, set by the launcher).
    args.common.enter_realtime(ZENOH);
    let session = zenoh::open(zenoh_config(args)?)
        .wait()
        .map_err(|e| format!("opening the Zenoh session: {}", in_words(&e)))?;
    let directions = directions(&run, &from_run, &exports, &imports);
    let counts: Arc<Vec<Counts>> = Arc::new(directions.iter().map(|_| Counts::default()).collect());
    let exporter = start_exports(&session, args, &exports, counts.clone())?;
    let importer = Importer::new(
        import::Plan {
            run: run.clone(),
            topics: imports.clone(),
            keys: imports.iter().map(|&t| topics::key(&from_run, t)).collect(),
            first_count: exports.len(),
            divider: o.schedule.divider,
            here: args.part.map(Part::processes),
            hold_max: args.queue as usize,
        },
        counts.clone(),
    )?;
    let subscribers = subscribe_imports(&session, &importer, &imports, &from_run)?;
    let stopped_remotely = Arc::new(AtomicBool::new(false));
    let stop_sub = watch_remote_stop(&session, &from_run, stopped_remotely.clone())?;
    let link = match (args.launched, args.part) {
        (true, Some(part)) => Some(link::Link::open(
            &session,
            &run,
            part.name(),
            part.other().name(),
        )?),
        _ => None,
    };
    Ok(Opened {
        session,
        exports,
        imports,
        from_run,
        directions,
        counts,
        exporter,
        importer,
        subscribers,
        stop_sub,
        stopped_remotely,
        link,
    })
}

/// What the gateway opens before its wake-up listener (the launcher counts it connected once
/// that is there): the Zenoh session, the export thread, the imports, and the link.
struct Opened {
    session: zenoh::Session,
    exports: Vec<Topic>,
    imports: Vec<Topic>,
    /// The run whose keys are imported.
    from_run: String,
    /// (topic, direction, key) of each counter set.
    directions: Vec<(Topic, &'static str, String)>,
    counts: Arc<Vec<Counts>>,
    exporter: Exporter,
    importer: Arc<Importer>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// The other part's end.
    stop_sub: zenoh::pubsub::Subscriber<()>,
    stopped_remotely: Arc<AtomicBool>,
    link: Option<link::Link>,
}

fn run(cx: &mut Context, args: &Args, opened: Opened) -> Res<()> {
    let Opened {
        session,
        exports,
        imports,
        from_run,
        directions,
        counts,
        exporter,
        importer,
        subscribers,
        stop_sub: _stop_sub,
        stopped_remotely,
        link,
    } = opened;
    let run = &args.common.run;
    let waker = Waker::new(&cx.node, run, if link.is_some() { &[LAUNCH] } else { &[] })?;
    say_routes(args, &from_run, &exports, &imports);
    // Standalone, the imports go out at once; launched, from START on (the local subscribers
    // are all connected by then, and the other part started too); joining a running set, at
    // once too.
    if link.is_none() || args.common.join {
        importer.start();
    }
    let mut gateway = Gateway {
        args,
        session: &session,
        exporter: &exporter,
        importer: &importer,
        stopped_remotely,
        link,
        waker,
        stats: LinkStats::default(),
        newest: None,
        ready: false,
        link_up_said: false,
        present: false,
        lost_at: None,
        stopped_there: false,
        looked: false,
    };
    let result = run_observer(cx, &mut gateway).map(|end| gateway.end(end));
    let (stats, seen) = (std::mem::take(&mut gateway.stats), gateway.newest);
    let link = gateway.link.take();
    let (end, exported) = close(result, exporter, &importer, session, (subscribers, link))?;
    // How far the run got: the newest state either way, the last exported ones included.
    let newest = [seen, exported, importer.newest()]
        .into_iter()
        .flatten()
        .max_by_key(|(seq, _)| *seq);
    if end == GatewayEnd::StoppedThere {
        let other = args.part.map_or("other", |p| p.other().name());
        igc::say!("zenoh: the {other} part ended the run");
    }
    report(args, &directions, &counts, &stats, newest)
}

/// What the gateway forwards and where, on stderr.
fn say_routes(args: &Args, from_run: &str, exports: &[Topic], imports: &[Topic]) {
    let run = &args.common.run;
    let names = |v: &[Topic]| v.iter().map(|t| t.name()).collect::<Vec<_>>().join(", ");
    igc::say!(
        "zenoh: run {run}: exporting [{}] to igc/{run}/..., importing [{}] from igc/{from_run}/...; listening on [{}], connecting to [{}]",
        names(exports),
        names(imports),
        args.listen.join(", "),
        args.connect.join(", "),
    );
}

/// After the loop: the export thread ended, the held imports dropped, the Zenoh ports and
/// session closed; the loop's end, or the first error.
fn close(
    result: Res<GatewayEnd>,
    exporter: Exporter,
    importer: &Importer,
    session: zenoh::Session,
    ports: (Vec<zenoh::pubsub::Subscriber<()>>, Option<link::Link>),
) -> Res<(GatewayEnd, Option<(u64, f64)>)> {
    // Ending the run here (the launcher's STOP): the other part learns it after every sample
    // sent before. A gateway that is terminated (its launcher gone) carries no end: the other
    // part sees the link lost, and fails safe.
    let exported = exporter.finish(matches!(result, Ok(GatewayEnd::StoppedHere)));
    importer.discard_held();
    if let (Err(_), Err(e)) = (&result, &exported) {
        igc::say!("zenoh: the export thread failed too: {e}");
    }
    drop(ports);
    let _ = session.close().wait();
    let end = result?;
    Ok((end, exported?))
}

/// The gateway on the observer driver: it looks at the link at every wake-up and every
/// `--poll-us`, and at the other part's end.
struct Gateway<'a> {
    args: &'a Args,
    session: &'a zenoh::Session,
    exporter: &'a Exporter,
    importer: &'a Importer,
    stopped_remotely: Arc<AtomicBool>,
    link: Option<link::Link>,
    /// The launcher's wake service (a launched gateway's).
    waker: Waker,
    stats: LinkStats,
    /// The newest state seen either way: (seq, plant time).
    newest: Option<(u64, f64)>,
    /// This part is ready (the launcher said READY) and has said so on the link.
    ready: bool,
    /// The launcher has been told LINK_UP.
    link_up_said: bool,
    /// The other part is there (as far as the gateway knows).
    present: bool,
    /// When and at which plant time the link was lost.
    lost_at: Option<(Instant, f64)>,
    /// The other part put the stop key.
    stopped_there: bool,
    /// The link was looked at in this turn.
    looked: bool,
}

impl Gateway<'_> {
    fn other(&self) -> &'static str {
        self.args.part.map_or("other", |p| p.other().name())
    }

    /// Why the loop ended, in the gateway's words.
    fn end(&self, end: End) -> GatewayEnd {
        match end {
            End::Stopped => GatewayEnd::StoppedHere,
            End::Terminated => GatewayEnd::Terminated,
            _ if self.stopped_there => GatewayEnd::StoppedThere,
            _ => GatewayEnd::ExportEnded,
        }
    }

    /// A launched gateway: READY and START from the launcher, the other part's readiness,
    /// LINK_UP, and the link's losses and returns.
    fn look(&mut self, woken: Woken) -> Res<()> {
        self.looked = true;
        let Some(link) = self.link.as_mut() else {
            return Ok(());
        };
        let peer = link.peer.clone();
        if woken.has(ipc::wake::READY) && !self.ready {
            link.declare_ready(self.session)?;
            self.ready = true;
        }
        if woken.has(ipc::wake::START) {
            self.importer.start();
            if self.args.part == Some(Part::Ground) {
                link.declare_started(self.session)?;
            }
        }
        if !self.link_up_said {
            return self.await_link_up(&peer);
        }
        self.watch_link(&peer)
    }

    /// Before the start: LINK_UP to the launcher once both parts are ready.
    fn await_link_up(&mut self, peer: &link::Peer) -> Res<()> {
        let (args, run) = (self.args, &self.args.common.run);
        if let Some(other_run) = peer.other_run().filter(|_| !peer.present()) {
            return Err(format!(
                "the {} part at [{}] is of run {other_run}, not {run}: give both parts the \
                 same --run-id",
                self.other(),
                args.listen
                    .iter()
                    .chain(&args.connect)
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )
            .into());
        }
        // The ground starts as soon as both are ready, the vehicle once the ground has.
        let other_ready = match args.part {
            Some(Part::Vehicle) => peer.ready() && peer.ground_started(),
            _ => peer.ready(),
        };
        if self.ready && other_ready || args.common.join && peer.present() {
            self.waker.wake(LAUNCH, ipc::wake::LINK_UP)?;
            self.link_up_said = true;
            self.present = true;
            if args.common.join {
                igc::say!("zenoh: joined the running {} part", self.other());
            }
        }
        Ok(())
    }

    /// After the start: the link's losses and returns said and counted; a ground part gives up
    /// after the input budget without the vehicle.
    fn watch_link(&mut self, peer: &link::Peer) -> Res<()> {
        let t = self.newest.map_or(0.0, |(_, t)| t);
        let other = self.other();
        // The other part going at the end of the run is no loss of the link.
        let ending = self.stopped_remotely.load(Ordering::Acquire);
        match (self.present, peer.present() || ending) {
            (true, false) => {
                igc::say!("zenoh: link to the {other} part lost at plant time {t:.3} s");
                self.lost_at = Some((Instant::now(), t));
                self.present = false;
            }
            (false, false) if self.args.part == Some(Part::Ground) => {
                // The ground has nothing to do without the vehicle: after the budget of any
                // input it gives up (the vehicle flies on, failing safe, and a ground part can
                // join it again with `igc launch --part ground --join`).
                let budget = self.args.common.input_timeout();
                if self.lost_at.is_some_and(|(at, _)| at.elapsed() > budget) {
                    return Err(format!(
                        "the vehicle part has been gone for {:.1} s (--input-timeout): the \
                         ground part ends; start it again with --join to rejoin a vehicle \
                         still flying",
                        budget.as_secs_f64()
                    )
                    .into());
                }
            }
            (false, true) => {
                if let Some((at, t_lost)) = self.lost_at.take() {
                    let outage = at.elapsed().as_secs_f64();
                    self.stats.outage_s += outage;
                    self.stats.longest_outage_s = self.stats.longest_outage_s.max(outage);
                    igc::say!(
                        "zenoh: link to the {other} part regained at plant time {t:.3} s, after {outage:.3} s (lost at {t_lost:.3} s)"
                    );
                }
                self.present = true;
            }
            _ => {}
        }
        self.stats.lost = peer.lost();
        Ok(())
    }
}

impl Observer for Gateway<'_> {
    /// The link's liveliness is no wake-up: it is looked at every `--poll-us`.
    fn period(&self) -> Option<Duration> {
        Some(Duration::from_micros(self.args.poll_us))
    }

    /// The gateway's inputs are the export thread's and Zenoh's callbacks': how far they got,
    /// whether they failed, and the other part's end.
    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow> {
        self.looked = false;
        if let Some(seq_t) = self.exporter.newest().or(self.importer.newest()) {
            self.newest = Some(seq_t);
        }
        if let Some((seq, t)) = self.newest {
            turn.took_state(seq, t);
        }
        if self.exporter.has_ended() {
            return Ok(Flow::End);
        }
        if let Some(why) = self.importer.failure() {
            return Err(why.into());
        }
        // Every sample that came before the stop was published in its callback, before it.
        if self.stopped_remotely.load(Ordering::Acquire) {
            self.stopped_there = true;
            return Ok(Flow::End);
        }
        Ok(Flow::Wait)
    }

    fn on_wake(&mut self, _turn: &mut Turn, woken: Woken) -> Res<Flow> {
        self.look(woken)?;
        Ok(Flow::Wait)
    }

    fn on_tick(&mut self, _turn: &mut Turn) -> Res<Flow> {
        if !self.looked {
            self.look(Woken::default())?;
        }
        Ok(Flow::Wait)
    }

    /// How far the run got was taken by the driver's last `on_samples` turn.
    fn on_end(&mut self, _turn: &mut Turn, _end: End) -> Res<()> {
        Ok(())
    }
}

/// How the gateway's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GatewayEnd {
    /// STOP from this part (its launcher, at the end of the run or on Ctrl-C).
    StoppedHere,
    /// The other part's gateway put the stop key.
    StoppedThere,
    /// SIGTERM / SIGINT.
    Terminated,
    /// The export thread ended by itself (its error is the gateway's).
    ExportEnded,
}

/// Outages of the link to the other part, for `zenoh.json`.
#[derive(Debug, Default, Serialize)]
struct LinkStats {
    /// Times the other part's gateway went away.
    lost: u64,
    /// Total and longest time without it, s.
    outage_s: f64,
    longest_outage_s: f64,
}

fn report(
    args: &Args,
    directions: &[(Topic, &'static str, String)],
    counts: &[Counts],
    link: &LinkStats,
    newest: Option<(u64, f64)>,
) -> Res<()> {
    let topics: Vec<TopicReport> = directions
        .iter()
        .zip(counts)
        .map(|((t, dir, key), c)| TopicReport {
            topic: t.name(),
            direction: dir,
            key: key.clone(),
            taken: get(&c.taken),
            export_lost: get(&c.export_lost),
            sent: get(&c.sent),
            send_errors: get(&c.send_errors),
            received: get(&c.received),
            import_dropped: get(&c.import_dropped),
            published: get(&c.published),
            refused: get(&c.refused),
        })
        .collect();
    for r in &topics {
        if r.direction == "export" {
            igc::say!(
                "zenoh: {} -> {}: {} sent, {} lost before they were taken (gaps in the sequence), {} refused by zenoh",
                r.topic,
                r.key,
                r.sent,
                r.export_lost,
                r.send_errors
            );
        } else {
            igc::say!(
                "zenoh: {} <- {}: {} received, {} published, {} dropped (more than --queue before the start), {} refused (not a sample of {})",
                r.topic,
                r.key,
                r.received,
                r.published,
                r.import_dropped,
                r.refused,
                r.topic
            );
        }
    }
    let out = &args.common.out;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let path = out.join("zenoh.json");
    let json = serde_json::json!({
        "run": args.common.run,
        "listen": args.listen,
        "connect": args.connect,
        "queue": args.queue,
        "topics": topics,
        "link": link,
        // The newest state that crossed, either way: how far the run got on this part.
        "newest_state": newest.map(|(seq, t)| serde_json::json!({"seq": seq, "t": t})),
    });
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    fn parse(extra: &[&str]) -> Result<Args, clap::Error> {
        let mut v = vec!["igc-zenoh", "--scenario", "s.toml", "--run", "r1"];
        v.extend_from_slice(extra);
        Args::try_parse_from(v)
    }

    #[test]
    fn flags_parse_and_bad_ones_are_named() {
        Args::command().debug_assert();
        let a = parse(&[
            "--export",
            "state,params",
            "--import",
            "setpoint",
            "--listen",
            "tcp/127.0.0.1:7447",
        ])
        .unwrap();
        assert_eq!(a.export.unwrap().0, vec![Topic::State, Topic::Params]);
        assert_eq!(a.import_.unwrap().0, vec![Topic::Setpoint]);
        assert_eq!(a.listen, vec!["tcp/127.0.0.1:7447"]);
        let a = parse(&["--part", "ground", "--connect", "tcp/10.0.0.1:7447"]).unwrap();
        assert_eq!(a.part, Some(Part::Ground));
        let e = parse(&["--export", "state,bogus"]).unwrap_err().to_string();
        assert!(e.contains("--export") && e.contains("`bogus`"), "{e}");
        let e = parse(&["--from-run", "a/b"]).unwrap_err().to_string();
        assert!(e.contains("--from-run"), "{e}");
        let e = parse(&["--queue", "0"]).unwrap_err().to_string();
        assert!(e.contains("--queue"), "{e}");
    }

    #[test]
    fn zenoh_errors_are_said_without_their_source_location() {
        let e =
            "Str(\"unknown key\") at /root/.cargo/registry/src/zenoh-1.10.2/src/api/config.rs:86.";
        assert_eq!(in_words(&e), "unknown key");
        assert_eq!(
            in_words(&"Can not create a new TCP listener"),
            "Can not create a new TCP listener"
        );
    }

    #[test]
    fn the_zenoh_configuration_takes_the_endpoints_and_refuses_bad_ones() {
        let a = parse(&["--part", "vehicle", "--listen", "tcp/127.0.0.1:7447"]).unwrap();
        let c = zenoh_config(&a).unwrap();
        let listen = c.get_json("listen/endpoints").unwrap();
        assert!(listen.contains("tcp/127.0.0.1:7447"), "{listen}");
        let a = parse(&["--part", "vehicle", "--listen", "nonsense"]).unwrap();
        let e = zenoh_config(&a).unwrap_err().to_string();
        assert!(e.contains("--listen") && e.contains("nonsense"), "{e}");
    }
}
