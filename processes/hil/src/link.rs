//! The link to the peer: the transport (`igc_mavlink::link`), opened and read on a thread of
//! its own through the input filter (`igc_mavlink::hil::LinkDecoder`), and the sending half.
//!
//! The reader thread passes every accepted state on and wakes the bridge (its own `plant` wake
//! service, event `STATE`), so the bridge blocks in one place, the executor's wait, for states
//! and commands alike. It also sends the bridge's HEARTBEAT at 1 Hz (wall), whatever the bridge
//! does meanwhile, and, as PX4's simulator module does, asks the peer for the state message
//! (`MAV_CMD_SET_MESSAGE_INTERVAL`, at the plant rate) with each heartbeat until the first state
//! has come (jMAVSim sends `HIL_STATE_QUATERNION` only when asked).

use igc::scenario::HilSpec;
use igc::scenario::PeerIds;
use igc_mavlink::frame;
use igc_mavlink::hil::{
    self, Accepted, Counters, FilterConfig, GnssSample, Home, LinkDecoder, LinkState, MavMessage,
    PeerHeard, SensorSample,
};
use igc_mavlink::link::LinkWrite;
use igc_runtime::ipc::{self, process::PLANT, wake, Waker};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The reader thread's iceoryx2 node (`igc-<run>-plant-link`): it only wakes the bridge.
const READER_NODE: &str = "plant-link";

/// What the link delivers.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    State(LinkState),
    /// With the estimator (`hil.state_filter = "estimator"`): a `HIL_SENSOR` with the gyro
    /// and the accelerometer, the step the bridge publishes a state on.
    Imu(SensorSample),
    /// With the estimator: the peer's state message, an observation of the pose.
    Observation(LinkState),
    /// With the estimator: a `HIL_GPS` fix.
    Gnss(GnssSample),
    /// The link ended (closed by the peer, a read error): why.
    Closed(String),
    /// The link could not be opened: why.
    Failed(String),
}

/// The sending half with its MAVLink sequence number.
struct Outbox {
    /// `None` until connected.
    writer: Option<Box<dyn LinkWrite>>,
    system_id: u8,
    sequence: u8,
    sent: u64,
}

impl Outbox {
    fn send(&mut self, msg: &MavMessage) -> std::io::Result<()> {
        let writer = self
            .writer
            .as_mut()
            .ok_or(std::io::ErrorKind::NotConnected)?;
        let bytes = frame::encode(self.system_id, hil::BRIDGE_COMPONENT, self.sequence, msg);
        self.sequence = self.sequence.wrapping_add(1);
        writer.write(&bytes)?;
        self.sent += 1;
        Ok(())
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// What the link did, for the report.
#[derive(Debug, Clone, Default)]
pub struct Totals {
    pub counters: Counters,
    /// Every MAVLink message sent (commands, heartbeats and requests).
    pub messages_sent: u64,
    /// `MAV_CMD_SET_MESSAGE_INTERVAL` requests for the state message sent.
    pub interval_requests: u64,
    /// The peer's ids (configured or first heard), once heard.
    pub peer: Option<PeerHeard>,
    /// The peer's stamp of its first state: plant time 0.
    pub time_base_usec: Option<u64>,
    /// Every message taken from the peer, by name.
    pub messages: BTreeMap<&'static str, u64>,
}

/// What the reader thread saw, handed over when it ends.
#[derive(Debug, Clone, Default)]
struct Seen {
    counters: Counters,
    interval_requests: u64,
    peer: Option<PeerHeard>,
    time_base_usec: Option<u64>,
    messages: BTreeMap<&'static str, u64>,
}

pub struct PeerLink {
    events: Receiver<Event>,
    outbox: Arc<Mutex<Outbox>>,
    stop: Arc<AtomicBool>,
    reader: Option<JoinHandle<Seen>>,
    /// What the reader saw, once it has ended.
    seen: Seen,
}

impl PeerLink {
    /// Starts the reader thread of run `run`: it connects to `spec` (for up to
    /// `hil.connect_timeout_s`), then reads, asking for a state every `dt` s. Does not block:
    /// the outcome comes as an [`Event`]. A peer that runs on its own clock starts it when
    /// connected, so the bridge connects only once the set has started.
    pub fn open(spec: &str, hs: &HilSpec, home: Home, dt: f64, run: &str) -> PeerLink {
        let outbox = Arc::new(Mutex::new(Outbox {
            writer: None,
            system_id: hs.system_id,
            sequence: 0,
            sent: 0,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (events_tx, events) = mpsc::channel();
        // Broadcast until the peer is known when it is to be first heard.
        let target = match hs.peer_ids {
            PeerIds::Configured => hs.peer_system_id,
            PeerIds::FirstHeard => 0,
        };
        let message_id = hil::state_message_id(hs.state_source);
        let reading = Reading {
            spec: spec.to_string(),
            connect_timeout: Duration::from_secs_f64(hs.connect_timeout_s),
            decoder: LinkDecoder::new(filter_of(hs, home)),
            events: events_tx,
            outbox: outbox.clone(),
            stop: stop.clone(),
            request: MavMessage::COMMAND_LONG(hil::set_message_interval(
                message_id,
                dt * 1e6,
                target,
                0,
            )),
            interval_requests: 0,
            estimating: estimating(hs),
        };
        let run = run.to_string();
        let reader = std::thread::spawn(move || reading.run(&run));
        PeerLink {
            events,
            outbox,
            stop,
            reader: Some(reader),
            seen: Seen::default(),
        }
    }

    /// The next event, if one has come (does not block).
    pub fn poll(&self) -> Option<Event> {
        match self.events.try_recv() {
            Ok(e) => Some(e),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Event::Closed("the link reader ended".into())),
        }
    }

    pub fn send(&self, msg: &MavMessage) -> std::io::Result<()> {
        lock(&self.outbox).send(msg)
    }

    /// Stops the reader thread; what the link did.
    pub fn close(&mut self) -> Totals {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(reader) = self.reader.take() {
            self.seen = reader.join().unwrap_or_default();
        }
        let seen = self.seen.clone();
        Totals {
            counters: seen.counters,
            messages_sent: lock(&self.outbox).sent,
            interval_requests: seen.interval_requests,
            peer: seen.peer,
            time_base_usec: seen.time_base_usec,
            messages: seen.messages,
        }
    }
}

impl Drop for PeerLink {
    fn drop(&mut self) {
        self.close();
    }
}

fn filter_of(hs: &HilSpec, home: Home) -> FilterConfig {
    FilterConfig {
        peer_system_id: hs.peer_system_id,
        peer_ids: hs.peer_ids,
        source: hs.state_source,
        home,
        sensor_clock: estimating(hs),
    }
}

/// The bridge steps on the estimator, on the peer's sensors.
fn estimating(hs: &HilSpec) -> bool {
    hs.state_filter == igc::scenario::StateFilterKind::Estimator
}

/// The reader thread's side.
struct Reading {
    spec: String,
    connect_timeout: Duration,
    decoder: LinkDecoder,
    events: Sender<Event>,
    outbox: Arc<Mutex<Outbox>>,
    stop: Arc<AtomicBool>,
    /// `MAV_CMD_SET_MESSAGE_INTERVAL` for the state message, sent until a state has come.
    request: MavMessage,
    interval_requests: u64,
    /// The estimator's events (sensor steps, observations) in place of states.
    estimating: bool,
}

impl Reading {
    /// Opens the waker and the link, then reads until `stop` or the end of the link; what it
    /// saw.
    fn run(mut self, run: &str) -> Seen {
        self.read(run);
        Seen {
            counters: *self.decoder.counters(),
            interval_requests: self.interval_requests,
            peer: self.decoder.peer(),
            time_base_usec: self.decoder.time_base_usec(),
            messages: self.decoder.messages().clone(),
        }
    }

    fn read(&mut self, run: &str) {
        let opened = ipc::node(run, READER_NODE)
            .and_then(|node| Ok((Waker::new(&node, run, &[PLANT])?, node)));
        // The node lives as long as its waker.
        let (waker, _node) = match opened {
            Ok(w) => w,
            Err(e) => {
                let _ = self
                    .events
                    .send(Event::Failed(format!("the link reader: {e}")));
                return;
            }
        };
        let stop = self.stop.clone();
        let stopped = move || stop.load(Ordering::Relaxed);
        let mut link =
            match igc_mavlink::link::open_unless(&self.spec, self.connect_timeout, stopped) {
                Ok(link) => link,
                Err(e) => {
                    let _ = self.events.send(Event::Failed(e));
                    let _ = waker.wake(PLANT, wake::STATE);
                    return;
                }
            };
        lock(&self.outbox).writer = Some(link.writer);
        // A UDP link's datagrams are parsed each on its own (a frame never spans two).
        self.decoder.set_framing(link.framing);
        let mut buf = vec![0u8; 65536];
        let mut next_heartbeat = Instant::now();
        while !self.stop.load(Ordering::Relaxed) {
            if Instant::now() >= next_heartbeat {
                let beat = MavMessage::HEARTBEAT(hil::heartbeat(true));
                let _ = lock(&self.outbox).send(&beat);
                if self.decoder.counters().states == 0 {
                    self.interval_requests += 1;
                    let _ = lock(&self.outbox).send(&self.request);
                }
                next_heartbeat += Duration::from_secs(1);
            }
            let (news, ended) = match link.reader.read(&mut buf) {
                Ok(None) => (false, false),
                Ok(Some(0)) => (self.end("the peer closed the connection".into()), true),
                Ok(Some(n)) => (self.accept(&buf[..n]), false),
                Err(e) => (self.end(format!("read error: {e}")), true),
            };
            if news {
                // A lost wake-up costs the bridge one wait slice, never the state.
                let _ = waker.wake(PLANT, wake::STATE);
            }
            if ended {
                return;
            }
        }
    }

    /// Filters `bytes`; true when a step (a state, or with the estimator an IMU sample) was
    /// passed on.
    fn accept(&mut self, bytes: &[u8]) -> bool {
        let mut news = false;
        for a in self.decoder.push(bytes) {
            let (event, step) = match (a, self.estimating) {
                (Accepted::State(s), false) => (Event::State(s), true),
                // Without the estimator sensor samples are parsed and counted only.
                (_, false) | (Accepted::Heartbeat, true) => continue,
                (Accepted::State(s), true) => (Event::Observation(s), false),
                (Accepted::Gnss(g), true) => (Event::Gnss(g), false),
                (Accepted::Sensor(s), true) if s.gyro_body.is_some() && s.accel_body.is_some() => {
                    (Event::Imu(s), true)
                }
                (Accepted::Sensor(_), true) => continue,
            };
            if self.events.send(event).is_err() {
                return news;
            }
            news |= step;
        }
        news
    }

    fn end(&mut self, why: String) -> bool {
        self.events.send(Event::Closed(why)).is_ok()
    }
}
