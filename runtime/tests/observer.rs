//! The observer driver (`executor::run_observer`) on a real iceoryx2 node: an outside source
//! wakes it at once, its tick comes at its period, STOP from another process's notifier ends
//! it, and with nothing to do it blocks instead of spinning; what was published before the
//! STOP is taken by a last turn before its end.

use clap::Parser;
use igc::fault::Topic;
use igc::msg::StateMsg;
use igc_runtime::args::ProcessArgs;
use igc_runtime::executor::{run_observer, Context, End, Flow, Observer, Outside, Turn};
use igc_runtime::ipc::{self, wake, Res, Sub, Waker, Woken};
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(20);

/// Counts its callbacks; ends itself after `end_after_ticks` ticks when given.
#[derive(Default)]
struct Probe {
    turns: u32,
    ticks: u32,
    outside: u32,
    /// When the first outside wake-up reached it.
    outside_at: Option<Instant>,
    end_after_ticks: Option<u32>,
    ended: Vec<End>,
}

impl Observer for Probe {
    fn period(&self) -> Option<Duration> {
        Some(PERIOD)
    }

    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow> {
        self.turns += 1;
        turn.took_state(u64::from(self.turns), 0.0);
        Ok(Flow::Wait)
    }

    fn on_wake(&mut self, _turn: &mut Turn, woken: Woken) -> Res<Flow> {
        if woken.has(wake::OUTSIDE) {
            self.outside += 1;
            self.outside_at.get_or_insert_with(Instant::now);
        }
        Ok(Flow::Wait)
    }

    fn on_tick(&mut self, _turn: &mut Turn) -> Res<Flow> {
        self.ticks += 1;
        Ok(match self.end_after_ticks {
            Some(n) if self.ticks >= n => Flow::End,
            _ => Flow::Wait,
        })
    }

    fn on_end(&mut self, _turn: &mut Turn, end: End) -> Res<()> {
        self.ended.push(end);
        Ok(())
    }
}

fn context(name: &'static str, run: &str) -> Context {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper-simulink.toml"
    );
    let out = std::env::temp_dir().join(format!("igc-observer-test-{run}"));
    let args = ProcessArgs::try_parse_from([
        "observer-test",
        "--scenario",
        scenario,
        "--run",
        run,
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap();
    Context::open_with(name, args).unwrap()
}

#[test]
fn an_outside_source_wakes_it_at_once_and_stop_from_another_process_ends_it() {
    ipc::init_logging();
    let run = format!("obs{}a", std::process::id());
    let mut cx = context("probe", &run);
    let outside = Outside::new(&cx).unwrap();
    let stopper_run = run.clone();
    let woke_at = std::sync::Arc::new(std::sync::Mutex::new(None));
    let woke_at_thread = woke_at.clone();
    // Another "process": its own node, waking the probe from a thread.
    let helper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(105));
        *woke_at_thread.lock().unwrap() = Some(Instant::now());
        outside.wake().unwrap();
        std::thread::sleep(Duration::from_millis(200));
        let node = ipc::node(&stopper_run, "stopper").unwrap();
        let waker = Waker::new(&node, &stopper_run, &["probe"]).unwrap();
        waker.wake("probe", wake::STOP).unwrap();
    });
    let mut probe = Probe::default();
    let started = Instant::now();
    let end = run_observer(&mut cx, &mut probe).unwrap();
    let ran = started.elapsed();
    helper.join().unwrap();

    assert_eq!(end, End::Stopped);
    assert_eq!(
        probe.ended,
        vec![End::Stopped],
        "on_end once, with the reason"
    );
    assert_eq!(probe.outside, 1, "one outside wake-up, seen once");
    let sent = woke_at.lock().unwrap().unwrap();
    let latency = probe.outside_at.unwrap().duration_since(sent);
    // At once: well under the period it would otherwise wait for.
    assert!(
        latency < PERIOD / 2,
        "outside wake-up seen after {latency:?}"
    );
    // About one tick per period over the run (~300 ms), none lost, no burst.
    let expected = ran.as_secs_f64() / PERIOD.as_secs_f64();
    assert!(
        f64::from(probe.ticks) > expected * 0.5 && f64::from(probe.ticks) <= expected + 1.0,
        "{} ticks in {ran:?}",
        probe.ticks
    );
    // Blocking, not spinning: a turn per tick, per beat (10 ms) and per wake-up at most.
    let most = ran.as_secs_f64() / 0.010 + f64::from(probe.ticks) + 4.0;
    assert!(
        f64::from(probe.turns) <= most,
        "{} turns in {ran:?}: it spins",
        probe.turns
    );
}

#[test]
fn its_own_end_comes_after_the_callbacks_and_beats_carry_its_progress() {
    ipc::init_logging();
    let run = format!("obs{}b", std::process::id());
    let mut cx = context("probe", &run);
    let node = ipc::node(&run, "watcher").unwrap();
    let mut watch = igc_runtime::heartbeat::Watch::new(&node, &run, "probe").unwrap();
    let mut probe = Probe {
        end_after_ticks: Some(3),
        ..Probe::default()
    };
    let started = Instant::now();
    let end = run_observer(&mut cx, &mut probe).unwrap();
    assert_eq!(end, End::Observer);
    assert_eq!(probe.ended, vec![End::Observer]);
    assert_eq!(probe.ticks, 3);
    assert!(started.elapsed() >= PERIOD * 3, "{:?}", started.elapsed());
    // The final beat carries the newest state it took (its last turn).
    let beat = watch.newest().unwrap().expect("a beat");
    assert_eq!(beat.header.source_seq, u64::from(probe.turns));
}

/// Takes states from its subscription; `on_end` notes how many it had by then.
struct Taker {
    states: Sub<StateMsg>,
    taken: Vec<u64>,
    taken_at_end: Option<usize>,
}

impl Observer for Taker {
    fn on_samples(&mut self, turn: &mut Turn) -> Res<Flow> {
        while let Some(s) = ipc::next(&self.states)? {
            self.taken.push(s.header.seq);
            turn.took_state(s.header.seq, s.header.t);
        }
        Ok(Flow::Wait)
    }

    fn on_end(&mut self, _turn: &mut Turn, _end: End) -> Res<()> {
        self.taken_at_end = Some(self.taken.len());
        Ok(())
    }
}

#[test]
fn samples_published_before_a_stop_are_taken_by_a_last_turn_before_the_end() {
    ipc::init_logging();
    let run = format!("obs{}c", std::process::id());
    let mut cx = context("taker", &run);
    let mut taker = Taker {
        states: cx.subscribe(Topic::State).unwrap(),
        taken: Vec::new(),
        taken_at_end: None,
    };
    let node = ipc::node(&run, "watcher").unwrap();
    let mut watch = igc_runtime::heartbeat::Watch::new(&node, &run, "taker").unwrap();
    // Another process publishes five states and stops the run, all before the observer's first
    // wait: the STOP is the first thing it sees, so only a last turn can take the states.
    let producer = context("producer", &run);
    let states = producer.publish::<StateMsg>(Topic::State).unwrap();
    for seq in 0..5 {
        let mut s = StateMsg::default();
        s.header.seq = seq;
        s.header.t = seq as f64 * 1e-3;
        ipc::send(&states, s).unwrap();
    }
    let waker = Waker::new(&producer.node, &run, &["taker"]).unwrap();
    waker.wake("taker", wake::STOP).unwrap();
    let end = run_observer(&mut cx, &mut taker).unwrap();
    assert_eq!(end, End::Stopped);
    assert_eq!(
        taker.taken,
        [0, 1, 2, 3, 4],
        "every state published before the STOP"
    );
    assert_eq!(taker.taken_at_end, Some(5), "taken before on_end");
    // The final beat carries the newest of them.
    let beat = watch.newest().unwrap().expect("a beat");
    assert_eq!(beat.header.source_seq, 4);
}
