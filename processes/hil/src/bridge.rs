//! The bridge in the plant's slot: an executor [`Source`] whose states come from the peer and
//! whose guarded commands go to it. The command guard and the input checks are the plant's own
//! ([`CommandInput`]); the commands must also be in the scenario's control mode, the one the
//! peer is sent.
//!
//! Lockstep: state `k` is published, the guarded command for it is sent with state `k`'s time,
//! and the peer steps only then; one command a state. Real time: states are published as they
//! come; a command goes out as soon as the inner loop's next one is taken, and idle motors once
//! a state while the guard holds them.
//!
//! The link opens once the set has started (a free-running peer starts its clock when
//! connected), and the first state may take `hil.connect_timeout_s` more than the others.

use crate::commander::Commander;
use crate::link::{Event, PeerLink};
use crate::lost::LinkLost;
use crate::report::Report;
use crate::sensors::PeerSensors;
use igc::failsafe::FaultLog;
use igc::msg::{ActuatorMsg, Header, SensorMsg, StateMsg};
use igc::node::CommandInput;
use igc::plant::AppliedWrench;
use igc::sensors::Readings;
use igc_mavlink::hil::{self, LinkState};
use igc_mavlink::state_filter::StateFilter;
use igc_runtime::executor::{Context, Pace, Source};
use igc_runtime::ipc::{Res, WaitEnd};
use nalgebra::UnitQuaternion;
use std::time::{Duration, Instant};

pub struct Bridge {
    /// The connection string; the link opens once the set has started.
    spec: String,
    link: Option<PeerLink>,
    commands: CommandInput,
    commander: Commander,
    lockstep: bool,
    /// Plant period, s.
    dt: f64,
    /// Plant time the flight ends at, s (a free-running peer ends it on its own clock).
    duration: f64,
    link_timeout: Duration,
    connect_timeout: Duration,
    give_up: Duration,
    /// The state to publish next.
    k: u64,
    /// The newest state received, and when.
    current: Option<(LinkState, Instant)>,
    /// Since when the first state is awaited.
    awaited_since: Option<Instant>,
    /// A valid command was taken since the last step.
    fresh: bool,
    /// When the last command was sent (lockstep: the peer's next state is due from then).
    sent_at: Option<Instant>,
    /// What the last command sent asks of the vehicle (it rides in the next state).
    applied: AppliedWrench,
    lost: Option<LinkLost>,
    /// `hil.state_filter` on the peer's positions and velocities.
    filter: StateFilter,
    /// `hil.state_filter = "estimator"`: the peer's sensors go to `igc-estimator`, whose
    /// states the set flies on.
    sensors: Option<PeerSensors>,
    /// What the peer's sensors read for the last state.
    readings: Readings,
    /// The newest estimate's attitude (with the sensors, from the driver): a command's torque
    /// is turned into the body with the attitude the inner loop flew on.
    estimated_o: Option<UnitQuaternion<f64>>,
    /// With the sensors, `hil.state_is_truth`: the peer's state messages are its truth, the
    /// states published (the newest at each step) beside the estimate.
    truth: bool,
    /// The peer's newest state message (with the sensors).
    peer_state: Option<LinkState>,
    /// An end without a state to fail safe on (the link lost before the first).
    failure: Option<String>,
    report: Report,
}

impl Bridge {
    /// The bridge to the peer on `link`, once the scenario is known to fly over MAVLink.
    pub fn new(cx: &Context, link: &str) -> Res<Bridge> {
        let commander = Commander::new(&cx.sc, &cx.args.scenario, cx.lockstep())?;
        let hs = &cx.sc.hil;
        let sensors = PeerSensors::from_scenario(&cx.sc);
        Ok(Bridge {
            report: Report::new(link, hs.state_source),
            spec: link.to_string(),
            link: None,
            commands: CommandInput::from_scenario(&cx.sc),
            commander,
            lockstep: cx.lockstep(),
            dt: cx.schedule.dt,
            duration: cx.sc.duration,
            link_timeout: Duration::from_secs_f64(hs.link_timeout_ms * 1e-3),
            connect_timeout: Duration::from_secs_f64(hs.connect_timeout_s),
            give_up: Duration::from_secs_f64(hs.give_up_ms * 1e-3),
            k: 0,
            current: None,
            awaited_since: None,
            fresh: false,
            sent_at: None,
            applied: AppliedWrench::default(),
            lost: None,
            filter: StateFilter::new(hs, &cx.sc.hil_home(), cx.sc.vehicle.g),
            truth: sensors.is_some() && hs.state_is_truth,
            sensors,
            readings: Readings::default(),
            estimated_o: None,
            peer_state: None,
            failure: None,
        })
    }

    /// The next event from the peer within the link's budget (a silent link is a closed one;
    /// the first state may also take the connection's); `None` on STOP or a signal.
    fn receive(&mut self, cx: &mut Context) -> Res<Option<Event>> {
        let (since, budget) = match self.current {
            Some((_, received)) if self.lockstep => {
                (self.sent_at.unwrap_or(received), self.link_timeout)
            }
            Some((_, received)) => (received, self.link_timeout),
            None => (
                *self.awaited_since.get_or_insert_with(Instant::now),
                self.connect_timeout + self.link_timeout,
            ),
        };
        let link = self.link.get_or_insert_with(|| {
            PeerLink::open(
                &self.spec,
                &cx.sc.hil,
                cx.sc.hil_home(),
                self.dt,
                &cx.args.run,
            )
        });
        let left = budget.saturating_sub(since.elapsed());
        Ok(match cx.wait_for(left, || Ok(link.poll()))? {
            Ok(event) => Some(event),
            Err(WaitEnd::TimedOut) => Some(Event::Closed(format!(
                "no state from the peer for {:.0} ms (budget {:.0} ms)",
                since.elapsed().as_secs_f64() * 1e3,
                budget.as_secs_f64() * 1e3
            ))),
            Err(WaitEnd::Stopped | WaitEnd::Terminated) => None,
        })
    }

    /// State `k` from the peer's `st` (filtered as `hil.state_filter` says; with the sensors as
    /// is, the estimator's state is the set's), with what the last command asked and the
    /// guard's code.
    fn accept(&mut self, mut st: LinkState) -> StateMsg {
        let received = Instant::now();
        if let Some((previous, _)) = &self.current {
            st.o = hil::nearest_sign(&st.o, &previous.o);
        }
        let st = match self.sensors {
            Some(_) => st,
            None => self.filter.apply(&st),
        };
        if let (true, Some(sent)) = (self.lockstep, self.sent_at) {
            self.report.round_trip.add(received.duration_since(sent));
        }
        let header = Header {
            t: st.t(),
            seq: self.k,
            stamp_ns: 0,
            source_seq: self.k,
            source_stamp_ns: 0,
        };
        let x = st.plant_state(self.applied.rotor_commands);
        let code = self.commands.state_code();
        let state = StateMsg::new(header, &x, &self.applied, code);
        self.current = Some((st, received));
        state
    }

    /// The step of `HIL_SENSOR` `s`: at its time, the vehicle where the peer's newest state
    /// message has it when that is the truth, else where the newest estimate has it (the
    /// estimator's state for this step comes after it).
    fn sensor_step(&self, s: &hil::SensorSample) -> LinkState {
        let vehicle = match self.truth {
            true => self.peer_state,
            false => self.current.map(|(st, _)| st),
        };
        let (p, v, o, omega_world) = match &vehicle {
            Some(st) => (st.p, st.v, st.o, st.omega_world),
            None => Default::default(),
        };
        LinkState {
            time_usec: (s.t * 1e6).round() as u64,
            peer_time_usec: s.peer_time_usec,
            p,
            v,
            o,
            omega_world,
            specific_force_body: s.accel_body,
        }
    }

    /// The link ended for `reason`: the fail-safe on the last state, or, before the first, the
    /// end. A peer that ends the link at or after the scenario's duration (on its own clock, or
    /// once it has stepped it all) has not been lost: the run ends normally.
    fn lose(&mut self, reason: String) {
        let Some((last, received)) = self.current else {
            self.failure = Some(format!("link lost before the first state: {reason}"));
            return;
        };
        if last.t() >= self.duration - 0.5 * self.dt {
            let end = format!(
                "the peer ended the link ({reason}) after its state at t = {:.3} s, the \
                 scenario's duration {:.3} s: a normal end",
                last.t(),
                self.duration
            );
            igc::say!("hil: {end}");
            self.report.end = Some(end);
            return;
        }
        let seq = self.k - 1;
        let lost = LinkLost::detect(reason, last, seq, received, self.give_up, self.dt);
        self.commands
            .fault_log_mut()
            .update(last.t(), igc::failsafe::LINK_LOST);
        self.lost = Some(lost);
    }

    /// Sends what the guard lets through at the newest state; a failed write loses the link.
    fn send_guarded(&mut self) -> Res<()> {
        let Some((st, received)) = self.current else {
            return Ok(());
        };
        let (actuation, code) = self.commands.command(st.t());
        let fresh = std::mem::take(&mut self.fresh);
        // The lockstep peer steps on every command; a free-running one keeps the last it got.
        if !(self.lockstep || fresh || code != 0) {
            return Ok(());
        }
        // The attitude the inner loop flew on: the estimate's, with the sensors.
        let flown = LinkState {
            o: self.estimated_o.unwrap_or(st.o),
            ..st
        };
        let (msg, asked) = self.commander.command(&actuation, &flown)?;
        let sent = match &self.link {
            Some(link) => link.send(&msg),
            None => Err(std::io::ErrorKind::NotConnected.into()),
        };
        if let Err(e) = sent {
            self.lose(format!("write error: {e}"));
            return Ok(());
        }
        let sent = Instant::now();
        if self.lockstep {
            self.report.response.add(sent.duration_since(received));
        }
        self.report.commands_sent += 1;
        self.sent_at = Some(sent);
        self.applied = asked;
        Ok(())
    }
}

impl Source for Bridge {
    fn next_state(&mut self, cx: &mut Context) -> Res<Option<StateMsg>> {
        if self.lost.is_none() {
            // The observations come between the sensor steps, each gathered for the next.
            let mut event = self.receive(cx)?;
            while let Some(Event::Observation(_) | Event::Gnss(_)) = &event {
                match (&event, self.sensors.as_mut()) {
                    (Some(Event::Observation(st)), Some(e)) => {
                        e.observe(st);
                        self.peer_state = Some(*st);
                    }
                    (Some(Event::Gnss(g)), Some(e)) => e.gnss(g),
                    _ => {}
                }
                event = self.receive(cx)?;
            }
            let stepped = match (event, self.sensors.as_mut()) {
                (Some(Event::State(st)), _) => Some(st),
                (Some(Event::Imu(s)), Some(e)) => {
                    self.readings = e.step(&s);
                    Some(self.sensor_step(&s))
                }
                (Some(Event::Closed(reason)), _) => {
                    self.lose(reason);
                    None
                }
                (Some(Event::Failed(why)), _) => {
                    self.failure = Some(why);
                    None
                }
                (None, _) => return Ok(None),
                // Sensor events without the sensors are never sent.
                (Some(_), _) => None,
            };
            if let Some(st) = stepped {
                let state = self.accept(st);
                self.k += 1;
                self.report.states_published += 1;
                return Ok(Some(state));
            }
        }
        let Some(lost) = self.lost.as_mut() else {
            return Ok(None);
        };
        // No sensor reads anything meanwhile: the estimator holds its estimate.
        self.readings = Readings::default();
        let state = lost.republish(cx, self.k, &self.applied)?;
        if state.is_some() {
            self.k += 1;
            self.report.states_published += 1;
        }
        Ok(state)
    }

    fn take(&mut self, command: &ActuatorMsg) {
        if let Some(lost) = self.lost.as_mut() {
            lost.withhold();
        } else if command.mode != self.commander.mode_byte() {
            self.commands.reject(command.header.t);
        } else {
            self.fresh |= self.commands.take(command);
        }
    }

    fn step(&mut self) -> Res<()> {
        if self.lost.is_some() {
            return Ok(());
        }
        self.send_guarded()
    }

    fn pace(&self) -> Pace {
        Pace::Peer
    }

    fn fault_log(&self) -> &FaultLog {
        self.commands.fault_log()
    }

    fn sensed(&self) -> bool {
        self.sensors.is_some()
    }

    /// The peer's state messages, when they are its truth (`hil.state_is_truth`).
    fn publishes_truth(&self) -> bool {
        self.truth
    }

    fn sensors(&self, stamped: &StateMsg) -> Option<SensorMsg> {
        Some(SensorMsg::new(stamped, &self.readings))
    }

    /// The newest state has the estimator's motion for it (the state the inner loop's command
    /// was computed from, in lockstep), unless the states are the peer's truth.
    fn estimated(&mut self, state: &StateMsg) {
        let x = state.state();
        self.estimated_o = Some(x.o);
        if let (false, Some((st, _))) = (self.truth, self.current.as_mut()) {
            (st.p, st.v, st.o, st.omega_world) = (x.p, x.v, x.o, x.omega_world);
        }
    }

    fn finish(&mut self, cx: &Context) -> Res<()> {
        let totals = self.link.as_mut().map(PeerLink::close).unwrap_or_default();
        self.report.link_lost = self.lost.as_ref().map(|l| l.loss.clone());
        if self.report.end.is_none() && self.lost.is_none() && self.failure.is_none() {
            let t = self.current.map_or(0.0, |(st, _)| st.t());
            self.report.end = Some(format!(
                "the set ended the run at its final state, t = {t:.3} s"
            ));
        }
        let (hs, home) = (&cx.sc.hil, cx.sc.hil_home());
        self.report.state_filter = self.filter.report(hs, &home, self.dt);
        self.report.sensors = self.sensors.as_ref().map(PeerSensors::report);
        self.report.actuator_output = hs.actuator_output;
        self.report.thrust_model_factor = hs.thrust_model_factor;
        self.report.write(totals, &cx.args.out)?;
        match (self.failure.take(), &self.lost) {
            (Some(failure), _) => Err(failure.into()),
            (None, Some(lost)) => Err(lost.error().into()),
            (None, None) => Ok(()),
        }
    }
}
