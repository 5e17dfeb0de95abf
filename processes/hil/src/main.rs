//! `igc-hil`: the MAVLink hardware-in-the-loop bridge. It takes the plant's slot in the set (same
//! node and wake-up names, same topics): it receives the vehicle state from a simulator or a
//! vehicle over a MAVLink 2 link, publishes it as `state`, and sends every actuator command back
//! (`HIL_ACTUATOR_CONTROLS` in torque mode, `SET_ATTITUDE_TARGET` in rate mode). Conversions and
//! the input filter are `igc_mavlink::hil`; the protocol is in the README ("Hardware in the loop").
//!
//! Lockstep: state `k` is published, the command computed from it is sent with state `k`'s
//! time, and the peer steps only then. Real time: states are published as they come and each
//! command is sent as soon as the inner loop publishes it.
//!
//! Fails safe when the link goes silent: no state for `hil.link_timeout_ms` (wall) is reported
//! (`hil: link lost: ...`), no command derived from the stale state goes out, the last state is
//! republished at the plant rate with `failsafe::LINK_LOST` set for `hil.give_up_ms`, then the
//! bridge stops the set and exits non-zero. `OUT/hil.json` has the link's counters.

use clap::Parser;
use igc::failsafe::{as_output, idle_command, CommandGuard, FaultLog, INVALID_INPUT};
use igc::msg::{check, service, ActuatorMsg, Header, StateMsg};
use igc::plant::{Actuation, AppliedWrench};
use igc::scenario::InputMode;
use igc::vehicle::Vehicle;
use igc_mavlink::hil::{
    self, Accepted, Counters, FilterConfig, Home, LinkDecoder, LinkState, MavMessage,
};
use igc_mavlink::link::{LinkRead, LinkWrite};
use igc_runtime::args::{Clock, ProcessArgs};
use igc_runtime::ipc::{self, process::*, wake, Inbox, Res, WaitEnd, Waker};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::VecDeque;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Parser)]
struct Args {
    #[command(flatten)]
    common: ProcessArgs,
    /// The MAVLink link: tcpout:HOST:PORT (PX4 simulators listen on 4560), tcpin:HOST:PORT,
    /// udpin:HOST:PORT, udpout:HOST:PORT, serial:DEVICE:BAUD.
    #[arg(long, default_value = "tcpout:127.0.0.1:4560")]
    link: String,
}

fn main() -> ExitCode {
    igc_runtime::args::run_process("hil", run)
}

/// What the reader thread passes on.
enum FromLink {
    State(LinkState),
    Heartbeat,
    Closed(String),
}

/// The sending half with its MAVLink sequence number.
struct Outbox {
    writer: Box<dyn LinkWrite>,
    system_id: u8,
    sequence: u8,
    sent: u64,
}

impl Outbox {
    fn send(&mut self, msg: &MavMessage) -> std::io::Result<()> {
        let bytes = hil::encode(self.system_id, hil::BRIDGE_COMPONENT, self.sequence, msg);
        self.sequence = self.sequence.wrapping_add(1);
        self.writer.write(&bytes)?;
        self.sent += 1;
        Ok(())
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Reads the link until `stop`, filters, and passes states and heartbeats on.
fn reader(
    mut link: Box<dyn LinkRead>,
    config: FilterConfig,
    tx: Sender<FromLink>,
    counters: Arc<Mutex<Counters>>,
    last_rx_ns: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) {
    let mut decoder = LinkDecoder::new(config);
    let mut buf = vec![0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        let n = match link.read(&mut buf) {
            Ok(None) => continue,
            Ok(Some(0)) => {
                let _ = tx.send(FromLink::Closed("the peer closed the connection".into()));
                return;
            }
            Ok(Some(n)) => n,
            Err(e) => {
                let _ = tx.send(FromLink::Closed(format!("read error: {e}")));
                return;
            }
        };
        for a in decoder.push(&buf[..n]) {
            last_rx_ns.store(ipc::monotonic_ns(), Ordering::Relaxed);
            let _ = tx.send(match a {
                Accepted::State(s) => FromLink::State(s),
                Accepted::Heartbeat => FromLink::Heartbeat,
            });
        }
        *lock(&counters) = *decoder.counters();
    }
}

/// Why waiting for a state ended without one.
enum NoState {
    Lost(String),
    Stop,
}

/// The next state from the peer, within `budget` of `since` (wall).
fn next_state(
    rx: &Receiver<FromLink>,
    since: Instant,
    budget: Duration,
    inbox: &Inbox,
    _node: &iceoryx2::node::Node<ipc::Svc>,
) -> Res<Result<LinkState, NoState>> {
    loop {
        let left = budget.saturating_sub(since.elapsed());
        if left.is_zero() {
            return Ok(Err(NoState::Lost(format!(
                "no state from the peer for {:.0} ms (budget {:.0} ms)",
                since.elapsed().as_secs_f64() * 1e3,
                budget.as_secs_f64() * 1e3
            ))));
        }
        // Blocks (in slices, to see SIGTERM and STOP); returns as soon as something arrives.
        match rx.recv_timeout(left.min(Duration::from_millis(10))) {
            Ok(FromLink::State(s)) => return Ok(Ok(s)),
            // Alive, but only a state keeps the control loop fed.
            Ok(FromLink::Heartbeat) => {}
            Ok(FromLink::Closed(why)) => return Ok(Err(NoState::Lost(why))),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                return Ok(Err(NoState::Lost("the link reader ended".into())))
            }
        }
        if inbox.terminated() || inbox.wait(Duration::ZERO)?.has(wake::STOP) {
            return Ok(Err(NoState::Stop));
        }
    }
}

/// The command guard's actuation (idle motors) as the sample the commander turns into MAVLink.
fn guard_sample(st: &LinkState, k: u64, actuation: Actuation, code: u8) -> ActuatorMsg {
    let header = Header {
        t: st.t(),
        source_seq: k,
        ..Header::default()
    };
    ActuatorMsg::new(header, &as_output(actuation), code)
}

/// How the bridge turns an actuator sample into a MAVLink command.
struct Commander {
    vehicle: Vehicle,
    mode: InputMode,
    thrust_scale: f64,
    peer_system_id: u8,
    lockstep: bool,
}

impl Commander {
    /// The command for `a`, computed from state `src`, and what it asks of the vehicle.
    fn command(&self, a: &ActuatorMsg, src: &LinkState) -> Res<(MavMessage, AppliedWrench)> {
        let out = a.output().ok_or("actuator sample with an unknown mode")?;
        match (self.mode, out.actuation) {
            (
                InputMode::Torque,
                Actuation::Torque {
                    thrust,
                    torque_world,
                },
            ) => {
                let rotors = self.vehicle.rotors.as_ref().ok_or("no rotor model")?;
                let forces = hil::rotor_forces(rotors, &src.o, thrust, &torque_world);
                let (t, tau_body) = rotors.wrench(&forces);
                Ok((
                    MavMessage::HIL_ACTUATOR_CONTROLS(hil::hil_actuator_controls(
                        src.time_usec,
                        &forces,
                        rotors.force_max,
                        self.lockstep,
                    )),
                    AppliedWrench {
                        thrust: t,
                        torque_world: src.o.transform_vector(&tau_body),
                        rotor_commands: forces,
                    },
                ))
            }
            (InputMode::Rate, Actuation::Rate { thrust, omega_body }) => Ok((
                MavMessage::SET_ATTITUDE_TARGET(hil::set_attitude_target(
                    (src.time_usec / 1000) as u32,
                    &omega_body,
                    thrust,
                    self.thrust_scale,
                    self.peer_system_id,
                )),
                // The vehicle's own rate loop decides the torque: not known here.
                AppliedWrench {
                    thrust,
                    torque_world: Vector3::zeros(),
                    rotor_commands: [0.0; 4],
                },
            )),
            _ => Err("actuator mode differs from the scenario's control.mode".into()),
        }
    }
}

#[derive(Debug, Default, Serialize)]
struct LinkLoss {
    reason: String,
    /// Plant time and sequence number of the last state received.
    t: f64,
    seq: u64,
    /// Wall time from the last state received to the detection, ms.
    detected_after_ms: f64,
    /// States republished with LINK_LOST, commands not sent.
    republished: u64,
    withheld_commands: u64,
}

#[derive(Debug, Default, Serialize)]
struct Report {
    link: String,
    state_source: hil::StateSource,
    counters: Counters,
    ignored: u64,
    states_published: u64,
    commands_sent: u64,
    messages_sent: u64,
    heartbeats_received: u64,
    /// Lockstep: state received -> its command sent (the stack's response), mean and max, us.
    response_mean_us: f64,
    response_max_us: f64,
    /// Lockstep: command sent -> next state received (the link and the peer's step), us.
    round_trip_mean_us: f64,
    round_trip_max_us: f64,
    link_lost: Option<LinkLoss>,
}

#[derive(Default)]
struct Stat {
    n: u64,
    sum: f64,
    max: f64,
}

impl Stat {
    fn add(&mut self, us: f64) {
        self.n += 1;
        self.sum += us;
        self.max = self.max.max(us);
    }
    fn mean(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            self.sum / self.n as f64
        }
    }
}

fn run() -> Res<()> {
    let args = Args::parse();
    let (sc, schedule) = args.common.load()?;
    let vehicle = Vehicle::from_spec(&sc.vehicle);
    if sc.control.mode == InputMode::Torque && vehicle.rotors.is_none() {
        return Err(format!(
            "{}: `vehicle.rotors`: torque mode over MAVLink sends rotor commands \
             (HIL_ACTUATOR_CONTROLS, u_i = f_i / force_max) and needs the scenario's rotor model; \
             add [vehicle.rotors] or use control.mode = \"rate\"",
            args.common.scenario.display()
        )
        .into());
    }
    let hs = sc.hil.clone();
    let lockstep = args.common.clock == Clock::Lockstep;
    let commander = Commander {
        thrust_scale: hil::thrust_scale(&vehicle),
        vehicle,
        mode: sc.control.mode,
        peer_system_id: hs.peer_system_id,
        lockstep,
    };
    let node = ipc::node(&args.common.run, PLANT)?;
    let state_pub = ipc::publisher(&ipc::topic::<StateMsg>(
        &node,
        &args.common.run,
        service::STATE,
    )?)?;
    let actuator_sub = ipc::subscriber(&ipc::topic::<ActuatorMsg>(
        &node,
        &args.common.run,
        service::ACTUATOR,
    )?)?;
    let inbox = Inbox::new(&node, &args.common.run, PLANT)?;
    let waker = Waker::new(&node, &args.common.run, &[GUIDANCE, OUTER, INNER, RECORDER])?;

    let guard = CommandGuard::new(&sc);
    let mut faults = FaultLog::new(PLANT);
    let mut last_command: Option<ActuatorMsg> = None;
    let mut waited_out: Option<u64> = None;
    let mut rejected = false;
    let mut state_code = 0u8;
    // Real time: plant time of the state the newest forwarded command answers.
    let mut last_forwarded_t: Option<f64> = None;
    // The actuator mode byte the scenario's control mode sends (msg.rs): any other is rejected.
    let mode_byte = match sc.control.mode {
        InputMode::Torque => 0,
        InputMode::Rate => 1,
    };
    let link = igc_mavlink::link::open(&args.link, Duration::from_secs_f64(hs.connect_timeout_s))?;
    let filter = FilterConfig {
        peer_system_id: hs.peer_system_id,
        source: hs.state_source,
        home: Home {
            lat_deg: hs.home[0],
            lon_deg: hs.home[1],
            alt_m: hs.home[2],
        },
    };
    let stop = Arc::new(AtomicBool::new(false));
    let counters = Arc::new(Mutex::new(Counters::default()));
    let last_rx_ns = Arc::new(AtomicU64::new(ipc::monotonic_ns()));
    let (tx, rx) = mpsc::channel();
    let reader_thread = {
        let (counters, last_rx_ns, stop) = (counters.clone(), last_rx_ns.clone(), stop.clone());
        let link_reader = link.reader;
        std::thread::spawn(move || reader(link_reader, filter, tx, counters, last_rx_ns, stop))
    };
    let outbox = Arc::new(Mutex::new(Outbox {
        writer: link.writer,
        system_id: hs.system_id,
        sequence: 0,
        sent: 0,
    }));
    // Heartbeats at 1 Hz (wall), whatever the main loop does.
    let heartbeat_thread = {
        let (outbox, stop) = (outbox.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                if Instant::now() >= next {
                    let _ = lock(&outbox).send(&MavMessage::HEARTBEAT(hil::heartbeat(true)));
                    next += Duration::from_secs(1);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    let shutdown = |stop: &AtomicBool| {
        stop.store(true, Ordering::Relaxed);
    };

    if !inbox.wait_start(Duration::from_secs(60))? {
        shutdown(&stop);
        return Ok(());
    }
    args.common.enter_realtime(PLANT);

    let link_timeout = Duration::from_secs_f64(hs.link_timeout_ms * 1e-3);
    let mut report = Report {
        link: args.link.clone(),
        state_source: hs.state_source,
        ..Default::default()
    };
    let mut response = Stat::default();
    let mut round_trip = Stat::default();
    let mut applied = AppliedWrench::default();
    let mut rotor_forces = [0.0; 4];
    let mut heartbeats = 0u64;
    // Recent states by sequence number (real time: commands come back for any of them).
    let mut recent: VecDeque<(u64, LinkState)> = VecDeque::with_capacity(256);
    let mut last: Option<(u64, LinkState, Instant)> = None;
    let mut since = Instant::now();
    // Real time: the peer runs before the start; begin with its newest state.
    let mut first: Option<LinkState> = None;
    let mut lost: Option<String> = None;
    while let Ok(m) = rx.try_recv() {
        match m {
            FromLink::State(s) => first = Some(s),
            FromLink::Heartbeat => heartbeats += 1,
            FromLink::Closed(why) => lost = Some(why),
        }
    }
    let mut k = 0u64;
    let mut result: Res<()> = Ok(());
    if lost.is_none() {
        loop {
            let got = match first.take() {
                Some(s) => Ok(s),
                None => next_state(&rx, since, link_timeout, &inbox, &node)?,
            };
            let mut st = match got {
                Ok(s) => s,
                Err(NoState::Stop) => break,
                Err(NoState::Lost(why)) => {
                    // A peer that stops at the end of the flight (free-running: its own clock
                    // ends the run) has not been lost.
                    let ended = last
                        .as_ref()
                        .is_some_and(|(_, prev, _)| prev.t() >= sc.duration - 0.5 * schedule.dt);
                    if !ended {
                        lost = Some(why);
                    }
                    break;
                }
            };
            if let Some((_, prev, _)) = &last {
                st.o = hil::nearest_sign(&st.o, &prev.o);
            }
            let received = Instant::now();
            if lockstep && k > 0 {
                round_trip.add(received.duration_since(since).as_secs_f64() * 1e6);
            }
            let stamp = ipc::monotonic_ns();
            let header = Header {
                t: st.t(),
                seq: k,
                stamp_ns: stamp,
                source_seq: k,
                source_stamp_ns: stamp,
            };
            ipc::send(
                &state_pub,
                StateMsg::new(header, &st.plant_state(rotor_forces), &applied, state_code),
            )?;
            report.states_published += 1;
            last = Some((k, st, received));
            if k == schedule.steps {
                break;
            }
            waker.wake(INNER, wake::STATE)?;
            if lockstep {
                if k.is_multiple_of(schedule.divider) {
                    waker.wake(GUIDANCE, wake::OUTER_TICK)?;
                    waker.wake(OUTER, wake::OUTER_TICK)?;
                }
                let got = inbox.wait_for(sc.failsafe.lockstep_wait(3), || {
                    ipc::next_computed_from(&actuator_sub, k)
                })?;
                match got {
                    Ok(a) if check::actuator(&a) && a.mode == mode_byte => last_command = Some(a),
                    Ok(a) => {
                        faults.reject("actuator", a.header.t);
                        rejected = true;
                    }
                    Err(WaitEnd::Terminated | WaitEnd::Stopped) => break,
                    Err(WaitEnd::TimedOut) => {
                        if waited_out.is_none() {
                            igc::say!(
                                "hil: no command for state {k} within {} ms: the peer gets the command guard's",
                                sc.failsafe.lockstep_wait(3).as_millis()
                            );
                        }
                        waited_out = Some(k);
                    }
                }
                // The command guard, as in the plant: the newest valid command within budget,
                // motors to idle past it (the peer steps either way: lockstep goes on).
                let fresh = last_command
                    .map(|a| (a.header.t, a.output().map(|o| o.actuation)))
                    .and_then(|(t, act)| Some((t, act?)));
                let (actuation, code) = guard.command(st.t(), fresh);
                faults.update(st.t(), code);
                state_code = code | if rejected { INVALID_INPUT } else { 0 };
                rejected = false;
                let a = match last_command.filter(|_| code == 0) {
                    Some(a) => a,
                    None => guard_sample(&st, k, actuation, code),
                };
                let (msg, wrench) = commander.command(&a, &st)?;
                if let Err(e) = lock(&outbox).send(&msg) {
                    lost = Some(format!("write error: {e}"));
                    break;
                }
                report.commands_sent += 1;
                since = Instant::now();
                response.add(since.duration_since(received).as_secs_f64() * 1e6);
                applied = wrench;
                rotor_forces = wrench.rotor_commands;
            } else {
                since = received;
                recent.push_back((k, st));
                if recent.len() > 256 {
                    recent.pop_front();
                }
                // Forward commands as they come, the one for this state included (waited for
                // up to one plant period; later ones go out with the next state).
                let mut sent_for_k = false;
                let budget = Duration::from_secs_f64(schedule.dt);
                let got = inbox.wait_for(budget, || {
                    while let Some(a) = ipc::next(&actuator_sub)? {
                        if !check::actuator(&a) || a.mode != mode_byte {
                            // Never forwarded: the peer keeps the last good command.
                            faults.reject("actuator", a.header.t);
                            rejected = true;
                            continue;
                        }
                        last_forwarded_t = Some(a.header.t);
                        let Some((_, src)) = recent.iter().find(|(s, _)| *s == a.header.source_seq)
                        else {
                            continue;
                        };
                        let (msg, wrench) = commander.command(&a, src)?;
                        lock(&outbox).send(&msg)?;
                        report.commands_sent += 1;
                        applied = wrench;
                        rotor_forces = wrench.rotor_commands;
                        sent_for_k |= a.header.source_seq == k;
                    }
                    Ok(sent_for_k.then_some(()))
                });
                match got {
                    Ok(Ok(())) | Ok(Err(WaitEnd::TimedOut)) => {}
                    Ok(Err(WaitEnd::Terminated | WaitEnd::Stopped)) => break,
                    Err(e) => {
                        lost = Some(format!("write error: {e}"));
                        break;
                    }
                }
                // The command guard, as in the plant: past its budget the peer gets idle
                // motors (once per state) until commands come back.
                let idle = idle_command(sc.control.mode);
                let (_, code) = guard.command(st.t(), last_forwarded_t.map(|t| (t, idle)));
                faults.update(st.t(), code);
                state_code = code | if rejected { INVALID_INPUT } else { 0 };
                rejected = false;
                if code != 0 {
                    let a = guard_sample(&st, k, idle, code);
                    let (msg, wrench) = commander.command(&a, &st)?;
                    if let Err(e) = lock(&outbox).send(&msg) {
                        lost = Some(format!("write error: {e}"));
                        break;
                    }
                    applied = wrench;
                    rotor_forces = wrench.rotor_commands;
                }
            }
            k += 1;
        }
    }

    if let Some(reason) = lost {
        let (seq, st, at) = match last {
            Some(l) => l,
            None => {
                shutdown(&stop);
                waker.wake_all(wake::STOP)?;
                let _ = reader_thread.join();
                let _ = heartbeat_thread.join();
                let _ = faults.write(&args.common.out);
                finish(
                    &args,
                    &mut report,
                    &counters,
                    &response,
                    &round_trip,
                    heartbeats,
                    &outbox,
                )?;
                return Err(format!("link lost before the first state: {reason}").into());
            }
        };
        let detected = at.elapsed();
        faults.update(st.t(), igc::failsafe::LINK_LOST);
        igc::say!(
            "hil: link lost: {reason}; last state t = {:.3} s (seq {seq}), detected {:.0} ms after it; \
             failing safe: no commands from stale state, last state republished with LINK_LOST for {:.1} s",
            st.t(),
            detected.as_secs_f64() * 1e3,
            hs.give_up_ms * 1e-3
        );
        let mut loss = LinkLoss {
            reason: reason.clone(),
            t: st.t(),
            seq,
            detected_after_ms: detected.as_secs_f64() * 1e3,
            ..Default::default()
        };
        // The last state again, flagged, at the plant rate (wall), so the inner loop and the
        // log see the loss; its time advances, its values are the last received.
        let give_up = Duration::from_secs_f64(hs.give_up_ms * 1e-3);
        let started = Instant::now();
        let dt_ns = (schedule.dt * 1e9).round() as u64;
        let t0_ns = ipc::monotonic_ns();
        let mut n = 0u64;
        let mut k = seq + 1;
        while started.elapsed() < give_up && k <= schedule.steps {
            let stamp = ipc::monotonic_ns();
            let header = Header {
                t: st.t() + (k - seq) as f64 * schedule.dt,
                seq: k,
                stamp_ns: stamp,
                source_seq: k,
                source_stamp_ns: stamp,
            };
            let frozen = st.plant_state(rotor_forces);
            ipc::send(
                &state_pub,
                StateMsg::new(header, &frozen, &applied, igc::failsafe::LINK_LOST),
            )?;
            report.states_published += 1;
            loss.republished += 1;
            if k == schedule.steps {
                break;
            }
            waker.wake(INNER, wake::STATE)?;
            if lockstep && k.is_multiple_of(schedule.divider) {
                waker.wake(GUIDANCE, wake::OUTER_TICK)?;
            }
            n += 1;
            igc_runtime::timing::sleep_until(t0_ns + n * dt_ns);
            while ipc::next(&actuator_sub)?.is_some() {
                loss.withheld_commands += 1;
            }
            if inbox.terminated() {
                break;
            }
            k += 1;
        }
        report.link_lost = Some(loss);
        result = Err(format!(
            "link lost ({reason}) at t = {:.3} s; gave up after {:.1} s of fail-safe",
            st.t(),
            started.elapsed().as_secs_f64()
        )
        .into());
    }
    waker.wake_all(wake::STOP)?;
    shutdown(&stop);
    let _ = reader_thread.join();
    let _ = heartbeat_thread.join();
    while let Ok(m) = rx.try_recv() {
        if matches!(m, FromLink::Heartbeat) {
            heartbeats += 1;
        }
    }
    faults.write(&args.common.out)?;
    finish(
        &args,
        &mut report,
        &counters,
        &response,
        &round_trip,
        heartbeats,
        &outbox,
    )?;
    result
}

/// Counters on stderr and in `OUT/hil.json`.
fn finish(
    args: &Args,
    report: &mut Report,
    counters: &Mutex<Counters>,
    response: &Stat,
    round_trip: &Stat,
    heartbeats: u64,
    outbox: &Mutex<Outbox>,
) -> Res<()> {
    let c = *lock(counters);
    report.counters = c;
    report.ignored = c.ignored();
    report.heartbeats_received = c.heartbeats.max(heartbeats);
    report.messages_sent = lock(outbox).sent;
    report.response_mean_us = response.mean();
    report.response_max_us = response.max;
    report.round_trip_mean_us = round_trip.mean();
    report.round_trip_max_us = round_trip.max;
    igc::say!(
        "hil: link {}: {} states accepted, {} commands sent; ignored {} (bad frames {}, MAVLink 1 {}, \
         unparseable {}, wrong system {}, invalid values {}, out of order {}, unsupported frame {}), \
         garbage bytes {}",
        report.link,
        c.states,
        report.commands_sent,
        c.ignored(),
        c.bad_frames,
        c.mavlink1,
        c.unparseable,
        c.wrong_system,
        c.invalid_values,
        c.out_of_order,
        c.unsupported_frame,
        c.garbage_bytes
    );
    std::fs::create_dir_all(&args.common.out)?;
    let path = args.common.out.join("hil.json");
    std::fs::write(&path, serde_json::to_string_pretty(report)? + "\n")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(())
}
