//! `igc-gcs`: the vehicle as a ground station sees it (a PX4-like MAVLink 2 endpoint, system
//! `hil.system_id`, component 1). Subscribes to `state`, `field`, `setpoint` and `actuator` and
//! sends to `--to` (QGroundControl and MAVProxy listen on UDP 14550), in NED/FRD
//! (`igc_mavlink::hil`):
//!
//! - at `--rate-hz` (wall time): `ATTITUDE_QUATERNION`, `ATTITUDE`, `LOCAL_POSITION_NED`,
//!   `GLOBAL_POSITION_INT` (about the scenario's `[home]`), `POSITION_TARGET_LOCAL_NED`
//!   (position target: the field's closest point `r*`; velocity target: the field `F`) and
//!   `ATTITUDE_TARGET` (the outer loop's `o_d`);
//! - at 1 Hz: `HEARTBEAT` (PX4 mode of what the stack does), `SYS_STATUS`,
//!   `EXTENDED_SYS_STATE`, `HOME_POSITION`, `GPS_GLOBAL_ORIGIN`, `NAMED_VALUE_INT` `igc_mode`
//!   and `igc_failsafe`; a `STATUSTEXT` when the mode or a failsafe changes;
//! - when the set flies on its estimator (`igc/estimator`): `ESTIMATOR_STATUS` at 1 Hz and
//!   `ODOMETRY` (the estimate with its variances) at `--rate-hz`;
//! - answers to what ground stations ask (commands, parameters, missions, FTP, time sync):
//!   `igc_mavlink::endpoint`; a `PARAM_SET` the scenario's rules allow goes to the plant's slot
//!   (`igc/params/request`), and its `PARAM_VALUE` follows once the change is in force
//!   (`igc/params`, `igc::tuning`). All of it
//!   sits behind the gate that lets only the configured ground station change
//!   the vehicle (`igc_mavlink::gate`; the scenario's `[gcs]`, or `--gcs-system-id`,
//!   `--gcs-component-id`), with MAVLink 2 signing when there is a key (`[gcs] signing_key` or
//!   `--signing-key`; `igc_mavlink::signing`): then everything it sends is signed.
//!
//! At the end its counters (requests, answers, changes authorised and refused per reason) go
//! to stderr and to `OUT/gcs.json`.
//!
//! Not on the control path and not real time: an observer on the executor
//! (`igc_runtime::executor::run_observer`). It drains its queues every 5 ms (so a lockstep
//! publisher never waits for it) and blocks on its wake-up listener in between; a reader thread
//! takes the link's bytes and wakes it, so a ground station that floods or goes silent never
//! holds the drain up. The state it sends is the newest one on a log row (`seq` a multiple of
//! `rates.log_every`), so each sample matches a row of `log.csv`; `time_boot_ms` is that
//! state's plant time in ms. It ends on SIGTERM/SIGINT, on the STOP the plant's slot sends at
//! the end of the run, or when it takes the final state.

use clap::Parser;
use igc::fault::Topic;
use igc::msg::{service, ActuatorMsg, EstimatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc::msg::{ParamRequestMsg, ParamsMsg};
use igc_mavlink::endpoint::modes::{self, Observed};
use igc_mavlink::endpoint::telemetry::{self, time_ms, time_us};
use igc_mavlink::endpoint::{Answer, Endpoint, Now};
use igc_mavlink::gate::GcsConfig;
use igc_mavlink::hil::{self, MavMessage};
use igc_mavlink::inbound::{Admission, AdmissionCounters, Inbound, Limits, Rate};
use igc_mavlink::link::{LinkRead, LinkWrite};
use igc_mavlink::signing::{self, Key, Signing};
use igc_runtime::args::ProcessArgs;
use igc_runtime::executor::{run_observer, Context, End, Flow, Observer, Outside, Turn};
use igc_runtime::ipc::{self, process::GCS, wake, Pub, Res, Sub, Woken};
use nalgebra::Vector3;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// Where the telemetry goes (a MAVLink connection string: udpout:, tcpout:, serial:, ...).
    #[arg(long, default_value = "udpout:127.0.0.1:14550")]
    to: String,
    /// Telemetry messages per second (wall time).
    #[arg(long, default_value_t = 20.0)]
    rate_hz: f64,
    /// The ground station's system id: only it may change the vehicle (default: the
    /// scenario's `gcs.system_id`, 255).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
    gcs_system_id: Option<u8>,
    /// Its component id, or `any` (default: the scenario's `gcs.component_id`, any).
    #[arg(long, value_parser = parse_component)]
    gcs_component_id: Option<Component>,
    /// MAVLink 2 signing key file (64 hex digits or a passphrase, mode 0600): signing on
    /// (default: the scenario's `gcs.signing_key`).
    #[arg(long, value_name = "FILE")]
    signing_key: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy)]
struct Component(Option<u8>);

fn parse_component(s: &str) -> Result<Component, String> {
    if s == "any" {
        return Ok(Component(None));
    }
    s.parse::<u8>()
        .map(|c| Component(Some(c)))
        .map_err(|_| format!("expected a component id 0..=255 or `any`, got `{s}`"))
}

/// The signing link id of what the vehicle sends (it has one link).
const LINK_ID: u8 = 0;

/// How often the endpoint looks at its queues, its requests' timeouts and its schedule.
const DRAIN: Duration = Duration::from_millis(5);

fn main() -> ExitCode {
    let args = Args::parse();
    igc_runtime::executor::main_with(GCS, args.common.clone(), |cx| run(cx, &args))
}

/// Datagrams (or stream reads) the reader thread may hold for the main loop: a flood waits in
/// the socket's buffer or is dropped there, never in this process's memory.
const QUEUE: usize = 256;

fn run(cx: &mut Context, args: &Args) -> Res<()> {
    if !(args.rate_hz > 0.0 && args.rate_hz <= 1000.0) {
        return Err(format!("--rate-hz must be in (0, 1000], got {}", args.rate_hz).into());
    }
    let sc = &cx.sc;
    // A key path in the scenario is relative to the scenario's folder (a launch passes
    // `--signing-key`: its processes read a copy of the scenario in `--out`).
    let key_path = args
        .signing_key
        .clone()
        .or_else(|| signing::key_file(&args.common.scenario, sc.gcs.signing_key.as_deref()));
    let signing = match &key_path {
        Some(path) => Some(Signing::new(Key::from_file(path)?, LINK_ID)),
        None => None,
    };
    let link = igc_mavlink::link::open(&args.to, Duration::from_secs(10))?;
    let limits = limits(sc);
    let started = Instant::now();
    let (reader, bytes) = Reader::spawn(link.reader, limits, started, Arc::new(Outside::new(cx)?))?;
    let wiring = Wiring {
        sender: Sender {
            writer: link.writer,
            signing,
            system_id: sc.hil.system_id,
            sequence: 0,
        },
        bytes,
        framing: link.framing,
        limits,
        started,
        signed: key_path.is_some(),
    };
    let mut gcs = Gcs::open(cx, args, wiring)?;
    let result = run_observer(cx, &mut gcs);
    let admitted = reader.stop(gcs.bytes.rx.take());
    result?;
    report(
        args,
        &gcs.endpoint,
        &gcs.inbound,
        &admitted,
        key_path.is_some(),
        gcs.sent,
    )
}

/// What the endpoint is given of its link.
struct Wiring {
    sender: Sender,
    bytes: Bytes,
    framing: igc_mavlink::frame::Framing,
    limits: Limits,
    /// The start of this process's clock.
    started: Instant,
    /// Signing is on.
    signed: bool,
}

/// The ground station's budgets are the scenario's (`[gcs]`); the rest are the defaults.
fn limits(sc: &igc::scenario::Scenario) -> Limits {
    Limits {
        changes: Rate {
            per_s: sc.gcs.changes_per_s,
            burst: sc.gcs.changes_burst,
        },
        datagrams: Rate {
            per_s: sc.gcs.datagrams_per_s,
            burst: sc.gcs.datagrams_per_s,
        },
        ..Limits::default()
    }
}

/// This process's clock, ns since `started` (`TIMESYNC`, the budgets).
fn clock_ns(started: Instant) -> i64 {
    started.elapsed().as_nanos().min(i64::MAX as u128) as i64
}

/// What the link's reader thread hands the endpoint.
struct Bytes {
    rx: Option<mpsc::Receiver<(Vec<u8>, Option<SocketAddr>)>>,
    /// The bound ground station's address, for the reader's admission.
    ground_station: Arc<Mutex<Option<SocketAddr>>>,
    /// Set by the reader with each handover, cleared by the endpoint before it takes them: one
    /// outside wake-up per batch, not one per datagram.
    pending: Arc<AtomicBool>,
}

/// The link's reader, on a thread of its own: it blocks up to the link's read slice and hands
/// the bytes over, so the endpoint never waits for a ground station. UDP datagrams over their
/// sender's budget are dropped there, before they cost any parsing (`igc_mavlink::inbound`); a
/// stream's reads wait for room (TCP holds its peer back).
struct Reader {
    thread: std::thread::JoinHandle<AdmissionCounters>,
    stop: Arc<AtomicBool>,
}

impl Reader {
    /// Starts the thread; the endpoint's side of what it hands over.
    fn spawn(
        mut r: Box<dyn LinkRead>,
        limits: Limits,
        started: Instant,
        outside: Arc<Outside>,
    ) -> Res<(Reader, Bytes)> {
        let stop = Arc::new(AtomicBool::new(false));
        let ground_station: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
        let pending = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::sync_channel::<(Vec<u8>, Option<SocketAddr>)>(QUEUE);
        let handover = Handover {
            tx,
            pending: pending.clone(),
            outside,
        };
        let (stop_r, gs) = (stop.clone(), ground_station.clone());
        let thread = std::thread::Builder::new()
            .name("gcs-link".into())
            .spawn(move || read_link(&mut *r, limits, started, &stop_r, &gs, &handover))?;
        let bytes = Bytes {
            rx: Some(rx),
            ground_station,
            pending,
        };
        Ok((Reader { thread, stop }, bytes))
    }

    /// Ends the thread (`rx` dropped: a stream's reader waiting for room ends); its admission
    /// counters.
    fn stop(self, rx: Option<mpsc::Receiver<(Vec<u8>, Option<SocketAddr>)>>) -> AdmissionCounters {
        self.stop.store(true, Ordering::Relaxed);
        drop(rx);
        self.thread.join().unwrap_or_default()
    }
}

/// The reader's way to the endpoint: the queue, and a wake-up when it was empty.
struct Handover {
    tx: mpsc::SyncSender<(Vec<u8>, Option<SocketAddr>)>,
    pending: Arc<AtomicBool>,
    outside: Arc<Outside>,
}

impl Handover {
    /// Wakes the endpoint unless a wake-up is already pending. A wake-up that cannot be sent is
    /// no loss: the endpoint takes the bytes at its next tick.
    fn wake(&self) {
        if !self.pending.swap(true, Ordering::AcqRel) {
            let _ = self.outside.wake();
        }
    }
}

/// The reader thread's loop, until `stop`, the peer's close or a read error.
fn read_link(
    r: &mut dyn LinkRead,
    limits: Limits,
    started: Instant,
    stop: &AtomicBool,
    ground_station: &Mutex<Option<SocketAddr>>,
    out: &Handover,
) -> AdmissionCounters {
    let mut admission = Admission::new(limits, clock_ns(started));
    let mut buf = vec![0u8; 65536];
    while !stop.load(Ordering::Relaxed) {
        match r.read_from(&mut buf) {
            Ok(Some((0, _))) => break, // TCP peer closed
            Ok(Some((n, Some(from)))) => {
                let gs = *ground_station.lock().unwrap_or_else(|e| e.into_inner());
                if !admission.admit(from, n, gs, clock_ns(started)) {
                    continue;
                }
                match out.tx.try_send((buf[..n].to_vec(), Some(from))) {
                    Ok(()) => out.wake(),
                    Err(mpsc::TrySendError::Full(_)) => {
                        admission.counters.dropped_queue_full += 1;
                        admission.counters.dropped_bytes += n as u64;
                    }
                    Err(mpsc::TrySendError::Disconnected(_)) => break,
                }
            }
            Ok(Some((n, None))) => {
                if out.tx.send((buf[..n].to_vec(), None)).is_err() {
                    break;
                }
                out.wake();
            }
            Ok(None) => {}
            Err(e) => {
                igc::say!("gcs: link read failed: {e}");
                break;
            }
        }
    }
    admission.counters
}

/// What the endpoint sends: each answer framed, signed when signing is on, and written.
struct Sender {
    writer: Box<dyn LinkWrite>,
    signing: Option<Signing>,
    system_id: u8,
    sequence: u8,
}

impl Sender {
    fn send(&mut self, answer: &Answer) -> Res<()> {
        let mut bytes = answer.frame(self.system_id, self.sequence);
        if let Some(s) = self.signing.as_mut() {
            s.sign(&mut bytes, signing::timestamp_now());
        }
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write(&bytes)?;
        Ok(())
    }

    fn send_all(&mut self, answers: impl IntoIterator<Item = Answer>) -> Res<()> {
        answers.into_iter().try_for_each(|a| self.send(&a))
    }

    fn message(&mut self, m: MavMessage) -> Res<()> {
        self.send(&Answer::Message(m))
    }
}

/// The newest samples the endpoint shows.
#[derive(Default)]
struct Seen {
    /// The newest state on a log row (`seq` a multiple of `rates.log_every`).
    state: Option<StateMsg>,
    field: Option<FieldMsg>,
    setpoint: Option<SetpointMsg>,
    actuator: Option<ActuatorMsg>,
    /// The estimator's newest status, when the set flies on one (`[sensors]`).
    estimator: Option<EstimatorMsg>,
    /// The newest state's failsafe code, on a log row or not.
    state_failsafe: igc::failsafe::Code,
}

impl Seen {
    fn observed(&self) -> Observed {
        Observed {
            have_state: self.state.is_some(),
            field_mode: self.field.map(|f| f.mode),
            failsafe: self.state_failsafe
                | self.setpoint.map_or(0, |s| s.failsafe)
                | self.actuator.map_or(0, |a| a.failsafe),
            phase: self.setpoint.map_or(0, |s| s.phase),
        }
    }
}

/// The queues the endpoint drains (an observer: a full queue loses its oldest samples, never
/// stalls a publisher), and where its parameter requests go.
struct Ports {
    state: Sub<StateMsg>,
    field: Sub<FieldMsg>,
    setpoint: Sub<SetpointMsg>,
    actuator: Sub<ActuatorMsg>,
    /// The estimator's status (published only when the set flies on one).
    estimator: Sub<EstimatorMsg>,
    /// Live parameters: changes in force (any source).
    params: Sub<ParamsMsg>,
    /// This ground station's requests, to the plant's slot.
    requests: Pub<ParamRequestMsg>,
}

impl Ports {
    fn open(cx: &Context) -> Res<Ports> {
        let (node, run) = (&cx.node, &cx.args.run);
        Ok(Ports {
            state: cx.subscribe(Topic::State)?,
            field: cx.subscribe(Topic::Field)?,
            setpoint: cx.subscribe(Topic::Setpoint)?,
            actuator: cx.subscribe(Topic::Actuator)?,
            estimator: ipc::subscriber(&ipc::topic(node, run, service::ESTIMATOR)?)?,
            params: ipc::subscriber(&ipc::params_topic(node, run)?)?,
            requests: ipc::publisher(&ipc::param_request_topic(node, run)?)?,
        })
    }
}

/// The ground-station endpoint on the observer driver.
struct Gcs {
    ports: Ports,
    bytes: Bytes,
    sender: Sender,
    endpoint: Endpoint,
    inbound: Inbound,
    seen: Seen,
    log_every: u64,
    started: Instant,
    home: igc::spec::Home,
    thrust_scale: f64,
    /// The telemetry's period (`--rate-hz`, wall time) and when it is next due.
    period: Duration,
    next_send: Instant,
    next_heartbeat: Instant,
    /// The state last sent as telemetry.
    sent_seq: Option<u64>,
    /// What the last `STATUSTEXT` said.
    reported: Option<(Observed, &'static str)>,
    /// Telemetry samples sent.
    sent: u64,
}

impl Gcs {
    fn open(cx: &Context, args: &Args, wiring: Wiring) -> Res<Gcs> {
        let sc = &cx.sc;
        let gcs = GcsConfig {
            system_id: args.gcs_system_id.unwrap_or(sc.gcs.system_id),
            component_id: args
                .gcs_component_id
                .map_or(sc.gcs.component_id, |Component(c)| c),
        };
        let w = wiring;
        Ok(Gcs {
            ports: Ports::open(cx)?,
            bytes: w.bytes,
            sender: w.sender,
            endpoint: Endpoint::new(sc),
            inbound: Inbound::new(gcs, sc.hil.system_id, w.framing, w.limits, w.signed),
            seen: Seen::default(),
            log_every: cx.schedule.log_every,
            started: w.started,
            home: sc.home,
            thrust_scale: hil::thrust_scale(&igc::vehicle::Vehicle::from_spec(&sc.vehicle)),
            period: Duration::from_secs_f64(1.0 / args.rate_hz),
            next_send: Instant::now(),
            next_heartbeat: Instant::now(),
            sent_seq: None,
            reported: None,
            sent: 0,
        })
    }

    /// The requests that have come, answered with what was just drained.
    fn requests(&mut self) -> Res<()> {
        self.bytes.pending.store(false, Ordering::Release);
        let observed = self.seen.observed();
        let x = self.seen.state.map(|s| s.state());
        let now = Now {
            observed,
            state: x.as_ref(),
            clock_ns: clock_ns(self.started),
        };
        if let Some(rx) = &self.bytes.rx {
            while let Ok((bytes, from)) = rx.try_recv() {
                let answers = self.inbound.on_bytes(
                    &bytes,
                    from,
                    &mut self.endpoint,
                    self.sender.signing.as_mut(),
                    signing::timestamp_now(),
                    &now,
                );
                self.sender.send_all(answers)?;
            }
        }
        *self
            .bytes
            .ground_station
            .lock()
            .unwrap_or_else(|e| e.into_inner()) = self.inbound.ground_station_address();
        let paced = self.inbound.paced(&self.endpoint, clock_ns(self.started));
        self.sender.send_all(paced)?;
        for r in self.endpoint.outbox.drain(..) {
            ipc::send(&self.ports.requests, r)?;
        }
        Ok(())
    }

    /// The changes now in force answered, and the requests that timed out.
    fn params(&mut self) -> Res<()> {
        while let Some(m) = ipc::next(&self.ports.params)? {
            let answers = self.endpoint.on_params(&m);
            self.sender.send_all(answers)?;
        }
        let x = self.seen.state.map(|s| s.state());
        let now = Now {
            observed: self.seen.observed(),
            state: x.as_ref(),
            clock_ns: clock_ns(self.started),
        };
        let expired = self.endpoint.expire(&now);
        self.sender.send_all(expired)
    }

    /// A `STATUSTEXT` when the mode or a failsafe changed; at 1 Hz (and at once after a
    /// change) the heartbeat and status messages.
    fn status(&mut self) -> Res<()> {
        let observed = self.seen.observed();
        let mode = modes::flight_mode(&observed);
        if self
            .reported
            .is_none_or(|(o, name)| o != observed || name != mode.name)
        {
            self.sender.message(modes::status_text(&observed))?;
            self.reported = Some((observed, mode.name));
            self.next_heartbeat = Instant::now(); // the new mode at once
        }
        let now_wall = Instant::now();
        if now_wall < self.next_heartbeat {
            return Ok(());
        }
        let now_ms = self.seen.state.map_or(0, |s| time_ms(s.state().t));
        let s = &mut self.sender;
        s.message(MavMessage::HEARTBEAT(modes::heartbeat(&observed)))?;
        s.message(MavMessage::SYS_STATUS(telemetry::sys_status(&observed)))?;
        s.message(MavMessage::EXTENDED_SYS_STATE(
            telemetry::extended_sys_state(&observed),
        ))?;
        s.message(MavMessage::HOME_POSITION(telemetry::home_position(
            &self.home,
        )))?;
        s.message(MavMessage::GPS_GLOBAL_ORIGIN(telemetry::gps_global_origin(
            &self.home,
        )))?;
        for v in modes::named_values(now_ms, &observed) {
            s.message(MavMessage::NAMED_VALUE_INT(v))?;
        }
        if let Some(e) = &self.seen.estimator {
            s.message(MavMessage::ESTIMATOR_STATUS(telemetry::estimator_status(
                time_us(e.header.t),
                e,
            )))?;
        }
        self.next_heartbeat = now_wall + Duration::from_secs(1);
        Ok(())
    }

    /// At `--rate-hz`: the newest logged state not sent yet, with the targets.
    fn telemetry(&mut self) -> Res<()> {
        let now_wall = Instant::now();
        if now_wall < self.next_send {
            return Ok(());
        }
        self.next_send += self.period;
        if self.next_send < now_wall {
            self.next_send = now_wall + self.period; // after a stall: no burst
        }
        let Some(s) = self
            .seen
            .state
            .filter(|s| Some(s.header.seq) != self.sent_seq)
        else {
            return Ok(());
        };
        self.sent_seq = Some(s.header.seq);
        let x = s.state();
        let ms = time_ms(x.t);
        let (home, out) = (&self.home, &mut self.sender);
        out.message(MavMessage::ATTITUDE_QUATERNION(
            telemetry::attitude_quaternion(ms, &x),
        ))?;
        out.message(MavMessage::ATTITUDE(telemetry::attitude(ms, &x)))?;
        out.message(MavMessage::LOCAL_POSITION_NED(
            telemetry::local_position_ned(ms, &x),
        ))?;
        out.message(MavMessage::GLOBAL_POSITION_INT(
            telemetry::global_position_int(ms, &x, home),
        ))?;
        if let Some(e) = &self.seen.estimator {
            // The estimate's odometry, with the newest status (from this log row or an
            // earlier one: both are published on log rows).
            out.message(MavMessage::ODOMETRY(telemetry::odometry(
                time_us(x.t),
                &x,
                e,
            )))?;
        }
        if let Some(f) = &self.seen.field {
            out.message(MavMessage::POSITION_TARGET_LOCAL_NED(
                telemetry::position_target_local_ned(
                    time_ms(f.header.t),
                    &Vector3::from(f.r_star),
                    &Vector3::from(f.f),
                ),
            ))?;
        }
        if let Some(sp) = &self.seen.setpoint {
            out.message(MavMessage::ATTITUDE_TARGET(telemetry::attitude_target(
                time_ms(sp.header.t),
                &sp.setpoint().o_d,
                sp.thrust / self.thrust_scale,
            )))?;
        }
        self.sent += 1;
        Ok(())
    }
}

impl Observer for Gcs {
    /// Parameter answers, paced lists and timeouts are looked at every few milliseconds.
    fn period(&self) -> Option<Duration> {
        Some(DRAIN)
    }

    /// The set may not wake it (started by hand beside a set): the final state ends it too.
    fn ends_at_final_state(&self) -> bool {
        true
    }

    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow> {
        let seen = &mut self.seen;
        while let Some(s) = ipc::next(&self.ports.state)? {
            seen.state_failsafe = s.failsafe;
            turn.took_state(s.header.seq, s.header.t);
            if s.header.seq.is_multiple_of(self.log_every) {
                seen.state = Some(s);
            }
        }
        seen.field = ipc::latest(&self.ports.field)?.or(seen.field);
        seen.setpoint = ipc::latest(&self.ports.setpoint)?.or(seen.setpoint);
        seen.actuator = ipc::latest(&self.ports.actuator)?.or(seen.actuator);
        seen.estimator = ipc::latest(&self.ports.estimator)?.or(seen.estimator);
        Ok(Flow::Wait)
    }

    /// The link's reader handed bytes over: answered at once.
    fn on_wake(&mut self, _turn: &mut Turn, woken: Woken) -> Res<Flow> {
        if woken.has(wake::OUTSIDE) {
            self.requests()?;
        }
        Ok(Flow::Wait)
    }

    fn on_tick(&mut self, _turn: &mut Turn) -> Res<Flow> {
        // Requests first: their answers use what was just drained.
        self.requests()?;
        self.params()?;
        self.status()?;
        self.telemetry()?;
        Ok(Flow::Wait)
    }

    fn on_end(&mut self, _turn: &mut Turn, _end: End) -> Res<()> {
        Ok(())
    }
}

/// The exit report: on stderr, and in `OUT/gcs.json`.
fn report(
    args: &Args,
    endpoint: &Endpoint,
    inbound: &Inbound,
    admitted: &AdmissionCounters,
    signed: bool,
    sent: u64,
) -> Res<()> {
    say_traffic(args, endpoint, inbound, sent);
    say_limits(inbound, admitted);
    let bound = say_gate(inbound, signed);
    let c = &endpoint.counters;
    let link = &inbound.reader.counters;
    let l = &inbound.counters;
    let gate = &inbound.gate;
    let g = &gate.counters;
    let out = &args.common.out;
    std::fs::create_dir_all(out)?;
    let path = out.join("gcs.json");
    let json = serde_json::json!({
        "to": args.to,
        "telemetry_samples": sent,
        "endpoint": c,
        "link": link,
        "limits": {
            "admission": admitted,
            "dropped": l,
        },
        "gcs": {
            "system_id": gate.config.system_id,
            "component_id": gate.config.component_id,
            "signing": signed,
            "bound_address": bound,
        },
        "gate": g,
    });
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}

/// What was asked and answered, and what the link carried.
fn say_traffic(args: &Args, endpoint: &Endpoint, inbound: &Inbound, sent: u64) {
    let c = &endpoint.counters;
    let link = &inbound.reader.counters;
    igc::say!(
        "gcs: {sent} telemetry samples sent to {}; {} requests from ground stations, {} answered with {} messages ({} commands, {} parameter reads, {} parameter sets in force, {} refused ({} busy), {} timed out, {} answers lost, {} extended-parameter requests, {} mission, {} FTP, {} time sync); {} parameter changes seen, {} missed; {} frames, {} not for this vehicle",
        args.to,
        c.requests,
        c.answered,
        c.answers.total,
        c.commands,
        c.param_reads,
        c.param_sets,
        c.param_sets_refused,
        c.param_sets_busy,
        c.param_sets_timed_out,
        c.param_sets_answer_lost,
        c.param_ext_requests,
        c.mission_requests,
        c.ftp_requests,
        c.timesyncs,
        c.param_changes_seen,
        c.param_changes_lost,
        link.frames,
        c.not_for_us
    );
    igc::say!(
        "gcs: link: {} bytes in {} datagrams, {} frames, {} garbage bytes ({} broken frames), {} unfinished frames dropped ({} bytes), {} unparseable",
        link.bytes,
        link.datagrams,
        link.frames,
        link.garbage_bytes,
        link.broken_frames,
        link.unfinished_frames,
        link.unfinished_bytes,
        link.unparseable
    );
}

/// What the budgets dropped.
fn say_limits(inbound: &Inbound, admitted: &AdmissionCounters) {
    let l = &inbound.counters;
    igc::say!(
        "gcs: limits: dropped {} datagrams before parsing (sender budget {}, all others' budget {}, queue full {}; {} bytes), {} changes, {} parameter lists, {} requests, {} answers ({} bytes) over their budgets; {} lists started over, {} list values sent",
        admitted.dropped_sender_budget + admitted.dropped_others_budget + admitted.dropped_queue_full,
        admitted.dropped_sender_budget,
        admitted.dropped_others_budget,
        admitted.dropped_queue_full,
        admitted.dropped_bytes,
        l.dropped_changes,
        l.dropped_lists,
        l.dropped_reads,
        l.dropped_answers,
        l.dropped_answer_bytes,
        l.lists_restarted,
        l.list_values_sent
    );
}

/// What the gate let through and refused; the bound ground station's address.
fn say_gate(inbound: &Inbound, signed: bool) -> Option<String> {
    let gate = &inbound.gate;
    let g = &gate.counters;
    let component = gate
        .config
        .component_id
        .map_or("any".to_string(), |c| c.to_string());
    let bound = gate
        .bound()
        .map(|a| a.map_or("the link's peer".to_string(), |a| a.to_string()));
    igc::say!(
        "gcs: changes from {}/{component}{}: {} authorised, {} refused (system {}, component {}, unsigned {}, bad signature {}, replayed {}, stale {}, address {}); ground station {}",
        gate.config.system_id,
        if signed { ", signed" } else { "" },
        g.authorised,
        g.refused(),
        g.refused_system,
        g.refused_component,
        g.refused_unsigned,
        g.refused_bad_signature,
        g.refused_replayed,
        g.refused_too_old,
        g.refused_address,
        bound.as_deref().map_or("never heard".to_string(), |a| format!("at {a}"))
    );
    bound
}
