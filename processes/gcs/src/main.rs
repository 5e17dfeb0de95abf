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
//! Not on the control path and not real time: it drains its queues every 5 ms (so a lockstep
//! publisher never waits for it) and sleeps in between; a reader thread takes the link's bytes,
//! so a ground station that floods or goes silent never holds the drain up. The state it sends
//! is the newest one on a log row (`seq` a multiple of `rates.log_every`), so each sample
//! matches a row of `log.csv`; `time_boot_ms` is that state's plant time in ms. It ends on
//! SIGTERM/SIGINT, or when the state's publisher (plant or bridge) has gone after the run.

use clap::Parser;
use iceoryx2::prelude::PortFactory;
use igc::msg::{service, ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc_mavlink::endpoint::modes::{self, Observed};
use igc_mavlink::endpoint::telemetry::{self, time_ms};
use igc_mavlink::endpoint::{Answer, Endpoint, Now};
use igc_mavlink::gate::GcsConfig;
use igc_mavlink::hil::{self, MavMessage};
use igc_mavlink::inbound::{Admission, AdmissionCounters, Inbound, Limits, Rate};
use igc_mavlink::signing::{self, Key, Signing};
use igc_runtime::args::ProcessArgs;
use igc_runtime::ipc::{self, Res};
use nalgebra::Vector3;
use std::cell::RefCell;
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

/// The process name: node `igc-<run>-gcs`.
const GCS: &str = "gcs";
const DRAIN: Duration = Duration::from_millis(5);

fn main() -> ExitCode {
    igc_runtime::args::run_process("gcs", run)
}

/// Datagrams (or stream reads) the reader thread may hold for the main loop: a flood waits in
/// the socket's buffer or is dropped there, never in this process's memory.
const QUEUE: usize = 256;

fn run() -> Res<()> {
    let args = Args::parse();
    if !(args.rate_hz > 0.0 && args.rate_hz <= 1000.0) {
        return Err(format!("--rate-hz must be in (0, 1000], got {}", args.rate_hz).into());
    }
    let (sc, schedule) = args.common.load()?;
    let gcs = GcsConfig {
        system_id: args.gcs_system_id.unwrap_or(sc.gcs.system_id),
        component_id: args
            .gcs_component_id
            .map_or(sc.gcs.component_id, |Component(c)| c),
    };
    // A key path in the scenario is relative to the scenario's folder (a launch passes
    // `--signing-key`: its processes read a copy of the scenario in `--out`).
    let key_path = args
        .signing_key
        .clone()
        .or_else(|| signing::key_file(&args.common.scenario, sc.gcs.signing_key.as_deref()));
    let signing = RefCell::new(match &key_path {
        Some(path) => Some(Signing::new(Key::from_file(path)?, LINK_ID)),
        None => None,
    });
    let run = &args.common.run;
    let node = ipc::node(run, GCS)?;
    let state_topic = ipc::topic::<StateMsg>(&node, run, service::STATE)?;
    let state_sub = ipc::subscriber(&state_topic)?;
    let field_sub = ipc::subscriber(&ipc::topic::<FieldMsg>(&node, run, service::FIELD)?)?;
    let setpoint_sub = ipc::subscriber(&ipc::topic::<SetpointMsg>(&node, run, service::SETPOINT)?)?;
    let actuator_sub = ipc::subscriber(&ipc::topic::<ActuatorMsg>(&node, run, service::ACTUATOR)?)?;
    // Live parameters: changes in force (any source), and this ground station's requests.
    let params_sub = ipc::subscriber(&ipc::params_topic(&node, run)?)?;
    let requests = ipc::publisher(&ipc::param_request_topic(&node, run)?)?;
    let link = igc_mavlink::link::open(&args.to, Duration::from_secs(10))?;
    let mut writer = link.writer;
    // The link's reader blocks up to `READ_SLICE`: it runs on its own thread and hands the
    // bytes over, so the drain below never waits for a ground station. UDP datagrams over
    // their sender's budget are dropped there, before they cost any parsing
    // (`igc_mavlink::inbound`); a stream's reads wait for room (TCP holds its peer back).
    let stop = Arc::new(AtomicBool::new(false));
    // The ground station's budgets are the scenario's (`[gcs]`); the rest are the defaults.
    let limits = Limits {
        changes: Rate {
            per_s: sc.gcs.changes_per_s,
            burst: sc.gcs.changes_burst,
        },
        datagrams: Rate {
            per_s: sc.gcs.datagrams_per_s,
            burst: sc.gcs.datagrams_per_s,
        },
        ..Limits::default()
    };
    let started = Instant::now();
    let clock_ns = move || started.elapsed().as_nanos().min(i64::MAX as u128) as i64;
    let ground_station: Arc<Mutex<Option<SocketAddr>>> = Arc::new(Mutex::new(None));
    let (bytes_tx, bytes_rx) = mpsc::sync_channel::<(Vec<u8>, Option<SocketAddr>)>(QUEUE);
    let framing = link.framing;
    let reader = {
        let stop = stop.clone();
        let ground_station = ground_station.clone();
        let mut r = link.reader;
        std::thread::Builder::new().name("gcs-link".into()).spawn(
            move || -> AdmissionCounters {
                let mut admission = Admission::new(limits, clock_ns());
                let mut buf = vec![0u8; 65536];
                while !stop.load(Ordering::Relaxed) {
                    match r.read_from(&mut buf) {
                        Ok(Some((0, _))) => break, // TCP peer closed
                        Ok(Some((n, Some(from)))) => {
                            let gs = *ground_station.lock().unwrap_or_else(|e| e.into_inner());
                            if !admission.admit(from, n, gs, clock_ns()) {
                                continue;
                            }
                            match bytes_tx.try_send((buf[..n].to_vec(), Some(from))) {
                                Ok(()) => {}
                                Err(mpsc::TrySendError::Full(_)) => {
                                    admission.counters.dropped_queue_full += 1;
                                    admission.counters.dropped_bytes += n as u64;
                                }
                                Err(mpsc::TrySendError::Disconnected(_)) => break,
                            }
                        }
                        Ok(Some((n, None))) => {
                            if bytes_tx.send((buf[..n].to_vec(), None)).is_err() {
                                break;
                            }
                        }
                        Ok(None) => {}
                        Err(e) => {
                            igc::say!("gcs: link read failed: {e}");
                            break;
                        }
                    }
                }
                admission.counters
            },
        )?
    };
    let system_id = sc.hil.system_id;
    let home = sc.home;
    let thrust_scale = hil::thrust_scale(&igc::vehicle::Vehicle::from_spec(&sc.vehicle));
    let mut endpoint = Endpoint::new(&sc);
    let mut inbound = Inbound::new(gcs, system_id, framing, limits, key_path.is_some());
    let mut sequence = 0u8;
    let mut send = |answer: &Answer| -> Res<()> {
        let mut bytes = answer.frame(system_id, sequence);
        if let Some(s) = signing.borrow_mut().as_mut() {
            s.sign(&mut bytes, signing::timestamp_now());
        }
        sequence = sequence.wrapping_add(1);
        writer.write(&bytes)?;
        Ok(())
    };
    let msg = |m: MavMessage| Answer::Message(m);
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let mut next_send = Instant::now();
    let mut next_heartbeat = Instant::now();
    let mut state: Option<StateMsg> = None;
    let mut sent_seq: Option<u64> = None;
    let mut field: Option<FieldMsg> = None;
    let mut setpoint: Option<SetpointMsg> = None;
    let mut actuator: Option<ActuatorMsg> = None;
    let mut state_failsafe = 0u8;
    let mut reported: Option<(Observed, &'static str)> = None;
    let mut seen_publisher = false;
    let mut sent = 0u64;
    let mut beats = igc_runtime::heartbeat::Heartbeat::new(&node, run, GCS)?;
    let result = (|| -> Res<()> {
        loop {
            match state {
                Some(s) => beats.progress(s.header.seq, s.header.t)?,
                None => beats.beat()?,
            }
            // Drain everything (an observer: a full queue loses its oldest samples, never
            // stalls a publisher).
            while let Some(s) = ipc::next(&state_sub)? {
                state_failsafe = s.failsafe;
                if s.header.seq.is_multiple_of(schedule.log_every) {
                    state = Some(s);
                }
            }
            if let Some(f) = ipc::latest(&field_sub)? {
                field = Some(f);
            }
            if let Some(s) = ipc::latest(&setpoint_sub)? {
                setpoint = Some(s);
            }
            if let Some(a) = ipc::latest(&actuator_sub)? {
                actuator = Some(a);
            }
            let observed = Observed {
                have_state: state.is_some(),
                field_mode: field.map(|f| f.mode),
                failsafe: state_failsafe
                    | setpoint.map_or(0, |s| s.failsafe)
                    | actuator.map_or(0, |a| a.failsafe),
            };
            let x = state.map(|s| s.state());
            let now_ms = x.as_ref().map_or(0, |x| time_ms(x.t));
            // Requests first: their answers use what was just drained.
            let now = Now {
                observed,
                state: x.as_ref(),
                clock_ns: clock_ns(),
            };
            while let Ok((bytes, from)) = bytes_rx.try_recv() {
                let answers = inbound.on_bytes(
                    &bytes,
                    from,
                    &mut endpoint,
                    signing.borrow_mut().as_mut(),
                    signing::timestamp_now(),
                    &now,
                );
                for answer in answers {
                    send(&answer)?;
                }
            }
            *ground_station.lock().unwrap_or_else(|e| e.into_inner()) =
                inbound.ground_station_address();
            for answer in inbound.paced(&endpoint, clock_ns()) {
                send(&answer)?;
            }
            for r in endpoint.outbox.drain(..) {
                ipc::send(&requests, r)?;
            }
            while let Some(m) = ipc::next(&params_sub)? {
                for answer in endpoint.on_params(&m) {
                    send(&answer)?;
                }
            }
            for answer in endpoint.expire(&now) {
                send(&answer)?;
            }
            let mode = modes::flight_mode(&observed);
            if reported.is_none_or(|(o, name)| o != observed || name != mode.name) {
                send(&msg(modes::status_text(&observed)))?;
                reported = Some((observed, mode.name));
                next_heartbeat = Instant::now(); // the new mode at once
            }
            let now_wall = Instant::now();
            if now_wall >= next_heartbeat {
                send(&msg(MavMessage::HEARTBEAT(modes::heartbeat(&observed))))?;
                send(&msg(MavMessage::SYS_STATUS(telemetry::sys_status(
                    &observed,
                ))))?;
                send(&msg(MavMessage::EXTENDED_SYS_STATE(
                    telemetry::extended_sys_state(&observed),
                )))?;
                send(&msg(MavMessage::HOME_POSITION(telemetry::home_position(
                    &home,
                ))))?;
                send(&msg(MavMessage::GPS_GLOBAL_ORIGIN(
                    telemetry::gps_global_origin(&home),
                )))?;
                for v in modes::named_values(now_ms, &observed) {
                    send(&msg(MavMessage::NAMED_VALUE_INT(v)))?;
                }
                next_heartbeat = now_wall + Duration::from_secs(1);
            }
            if now_wall >= next_send {
                next_send += period;
                if next_send < now_wall {
                    next_send = now_wall + period; // after a stall: no burst
                }
                if let Some(s) = state.filter(|s| Some(s.header.seq) != sent_seq) {
                    sent_seq = Some(s.header.seq);
                    let x = s.state();
                    let ms = time_ms(x.t);
                    send(&msg(MavMessage::ATTITUDE_QUATERNION(
                        telemetry::attitude_quaternion(ms, &x),
                    )))?;
                    send(&msg(MavMessage::ATTITUDE(telemetry::attitude(ms, &x))))?;
                    send(&msg(MavMessage::LOCAL_POSITION_NED(
                        telemetry::local_position_ned(ms, &x),
                    )))?;
                    send(&msg(MavMessage::GLOBAL_POSITION_INT(
                        telemetry::global_position_int(ms, &x, &home),
                    )))?;
                    if let Some(f) = &field {
                        send(&msg(MavMessage::POSITION_TARGET_LOCAL_NED(
                            telemetry::position_target_local_ned(
                                time_ms(f.header.t),
                                &Vector3::from(f.r_star),
                                &Vector3::from(f.f),
                            ),
                        )))?;
                    }
                    if let Some(sp) = &setpoint {
                        let o_d = sp.setpoint().o_d;
                        send(&msg(MavMessage::ATTITUDE_TARGET(
                            telemetry::attitude_target(
                                time_ms(sp.header.t),
                                &o_d,
                                sp.thrust / thrust_scale,
                            ),
                        )))?;
                    }
                    sent += 1;
                }
            }
            let publishers = state_topic.dynamic_config().number_of_publishers();
            if publishers > 0 {
                seen_publisher = true;
            } else if seen_publisher {
                return Ok(()); // the plant or bridge has ended
            }
            std::thread::sleep(DRAIN);
            if igc_runtime::signals::received().is_some() {
                return Ok(());
            }
        }
    })();
    stop.store(true, Ordering::Relaxed);
    drop(bytes_rx); // a stream's reader waiting for room ends
    let admitted = reader.join().unwrap_or_default();
    result?;
    report(
        &args,
        &endpoint,
        &inbound,
        &admitted,
        key_path.is_some(),
        sent,
    )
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
