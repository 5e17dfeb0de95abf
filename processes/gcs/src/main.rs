//! `igc-gcs`: ground-station telemetry. Subscribes to `state`, `field` and `setpoint` and sends,
//! at `--rate-hz` (wall time), `ATTITUDE_QUATERNION`, `LOCAL_POSITION_NED`,
//! `POSITION_TARGET_LOCAL_NED` (position target: the field's closest point `r*`; velocity
//! target: the field `F`) and `ATTITUDE_TARGET` (the outer loop's `o_d`), plus a `HEARTBEAT` at
//! 1 Hz, in NED/FRD (`igc_mavlink::hil`), MAVLink 2, to `--to` (QGroundControl and MAVProxy listen on
//! UDP 14550).
//!
//! Not on the control path and not real time: it drains its queues every 5 ms (so a lockstep
//! publisher never waits for it) and sleeps in between. The state it sends is the newest one on
//! a log row (`seq` a multiple of `rates.log_every`), so each sample matches a row of `log.csv`;
//! `time_boot_ms` is that state's plant time in ms. It ends on SIGTERM/SIGINT, or when the
//! state's publisher (plant or bridge) has gone after the run.

use clap::Parser;
use iceoryx2::prelude::PortFactory;
use igc::msg::{service, FieldMsg, SetpointMsg, StateMsg};
use igc_mavlink::hil::{self, MavMessage};
use igc_runtime::args::ProcessArgs;
use igc_runtime::ipc::{self, Res};
use nalgebra::Vector3;
use std::process::ExitCode;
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
}

/// The process name: node `igc-<run>-gcs`.
const GCS: &str = "gcs";
const DRAIN: Duration = Duration::from_millis(5);

fn main() -> ExitCode {
    igc_runtime::args::run_process("gcs", run)
}

fn time_ms(t: f64) -> u32 {
    (t * 1e3).round().clamp(0.0, u32::MAX as f64) as u32
}

fn run() -> Res<()> {
    let args = Args::parse();
    if !(args.rate_hz > 0.0 && args.rate_hz <= 1000.0) {
        return Err(format!("--rate-hz must be in (0, 1000], got {}", args.rate_hz).into());
    }
    let (sc, schedule) = args.common.load()?;
    let run = &args.common.run;
    let node = ipc::node(run, GCS)?;
    let state_topic = ipc::topic::<StateMsg>(&node, run, service::STATE)?;
    let state_sub = ipc::subscriber(&state_topic)?;
    let field_sub = ipc::subscriber(&ipc::topic::<FieldMsg>(&node, run, service::FIELD)?)?;
    let setpoint_sub = ipc::subscriber(&ipc::topic::<SetpointMsg>(&node, run, service::SETPOINT)?)?;
    let mut link = igc_mavlink::link::open(&args.to, Duration::from_secs(10))?;
    let system_id = sc.hil.system_id;
    let thrust_scale = hil::thrust_scale(&igc::vehicle::Vehicle::from_spec(&sc.vehicle));
    let mut sequence = 0u8;
    let mut send = |msg: &MavMessage| -> Res<()> {
        let bytes = hil::encode(system_id, hil::BRIDGE_COMPONENT, sequence, msg);
        sequence = sequence.wrapping_add(1);
        link.writer.write(&bytes)?;
        Ok(())
    };
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let mut next_send = Instant::now();
    let mut next_heartbeat = Instant::now();
    let mut state: Option<StateMsg> = None;
    let mut sent_seq: Option<u64> = None;
    let mut field: Option<FieldMsg> = None;
    let mut setpoint: Option<SetpointMsg> = None;
    let mut seen_publisher = false;
    let mut sent = 0u64;
    let mut beats = igc_runtime::heartbeat::Heartbeat::new(&node, run, GCS)?;
    loop {
        match state {
            Some(s) => beats.progress(s.header.seq, s.header.t)?,
            None => beats.beat()?,
        }
        // Drain everything (an observer: a full queue loses its oldest samples, never stalls a
        // publisher).
        while let Some(s) = ipc::next(&state_sub)? {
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
        let now = Instant::now();
        if now >= next_heartbeat {
            send(&MavMessage::HEARTBEAT(hil::heartbeat(true)))?;
            next_heartbeat += Duration::from_secs(1);
        }
        if now >= next_send {
            next_send += period;
            if next_send < now {
                next_send = now + period; // after a stall: no burst
            }
            if let Some(s) = state.filter(|s| Some(s.header.seq) != sent_seq) {
                sent_seq = Some(s.header.seq);
                let x = s.state();
                let ms = time_ms(x.t);
                send(&MavMessage::ATTITUDE_QUATERNION(hil::attitude_quaternion(
                    ms, &x,
                )))?;
                send(&MavMessage::LOCAL_POSITION_NED(hil::local_position_ned(
                    ms, &x,
                )))?;
                if let Some(f) = &field {
                    send(&MavMessage::POSITION_TARGET_LOCAL_NED(
                        hil::position_target_local_ned(
                            time_ms(f.header.t),
                            &Vector3::from(f.r_star),
                            &Vector3::from(f.f),
                        ),
                    ))?;
                }
                if let Some(sp) = &setpoint {
                    let o_d = sp.setpoint().o_d;
                    send(&MavMessage::ATTITUDE_TARGET(hil::attitude_target(
                        time_ms(sp.header.t),
                        &o_d,
                        sp.thrust / thrust_scale,
                    )))?;
                }
                sent += 1;
            }
        }
        let publishers = state_topic.dynamic_config().number_of_publishers();
        if publishers > 0 {
            seen_publisher = true;
        } else if seen_publisher {
            break; // the plant or bridge has ended
        }
        std::thread::sleep(DRAIN);
        if igc_runtime::signals::received().is_some() {
            break;
        }
    }
    igc::say!("gcs: {sent} telemetry samples sent to {}", args.to);
    Ok(())
}
