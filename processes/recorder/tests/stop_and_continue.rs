//! The recorder stopped with SIGSTOP and continued with SIGCONT, against publishers driven by
//! this test (no other process of the set): the publishers never wait for it, it carries on
//! after the SIGCONT (the interrupted wait is not a stop), it counts exactly what its queues
//! overwrote, and the log around the stall is intact.

use iceoryx2::prelude::*;
use igc::msg::{ActuatorMsg, FieldMsg, Header, SetpointMsg, StateMsg};
use igc_runtime::heartbeat::Watch;
use igc_runtime::ipc::{self, process::*, wake, Pub, Topic, Waker, QUEUE_DEPTH};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The recorder this test started: stopped by its pid when the test ends, also on failure.
struct Recorder {
    child: Child,
    stderr: PathBuf,
}

impl Recorder {
    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    fn signal(&self, sig: i32) {
        // SAFETY: the pid of the child this test started and has not reaped.
        assert_eq!(unsafe { libc::kill(self.pid(), sig) }, 0);
    }

    /// Blocks until the kernel reports the child stopped (SIGSTOP delivered).
    fn wait_stopped(&self) {
        let mut status = 0;
        // SAFETY: waits for our own child; WUNTRACED reports a stop without reaping it.
        let r = unsafe { libc::waitpid(self.pid(), &mut status, libc::WUNTRACED) };
        assert_eq!(r, self.pid());
        assert!(libc::WIFSTOPPED(status), "status {status:#x}");
    }

    fn exit_code(&mut self, timeout: Duration) -> Option<i32> {
        let start = Instant::now();
        while start.elapsed() < timeout {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            // SAFETY: the pid of our own child, not yet reaped.
            unsafe {
                libc::kill(self.pid(), libc::SIGCONT);
                libc::kill(self.pid(), libc::SIGKILL);
            }
            let _ = self.child.wait();
        }
    }
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn header(seq: u64, source: u64) -> Header {
    let stamp = ipc::monotonic_ns();
    Header {
        t: source as f64 * 0.001,
        seq,
        stamp_ns: stamp,
        source_seq: source,
        source_stamp_ns: stamp,
    }
}

/// Stands in for plant, guidance, outer and inner: what they publish at plant step `k`.
struct Set {
    state: Pub<StateMsg>,
    field: Pub<FieldMsg>,
    setpoint: Pub<SetpointMsg>,
    actuator: Pub<ActuatorMsg>,
}

impl Set {
    fn step(&self, k: u64) {
        let v = k as f64;
        let state = StateMsg {
            header: header(k, k),
            q: [1.0, 0.0, 0.0, 0.0],
            p: [v, 0.0, 0.0],
            ..StateMsg::default()
        };
        ipc::send(&self.state, state).unwrap();
        if k.is_multiple_of(10) {
            let field = FieldMsg {
                header: header(k / 10, k),
                f: [v, 0.0, 0.0],
                ..FieldMsg::default()
            };
            ipc::send(&self.field, field).unwrap();
            let setpoint = SetpointMsg {
                header: header(k / 10, k),
                o_d: [1.0, 0.0, 0.0, 0.0],
                z_p: [v, 0.0, 0.0],
                ..SetpointMsg::default()
            };
            ipc::send(&self.setpoint, setpoint).unwrap();
        }
        let actuator = ActuatorMsg {
            header: header(k, k),
            z_o: [v, 0.0, 0.0],
            ..ActuatorMsg::default()
        };
        ipc::send(&self.actuator, actuator).unwrap();
    }
}

fn subscribed<T: igc::msg::Wire>(topic: &Topic<T>) -> bool {
    topic.dynamic_config().number_of_subscribers() >= 1
}

/// Waits until the recorder's heartbeat says it took state `seq`.
fn wait_progress(watch: &mut Watch, seq: u64, rec: &Recorder) {
    let start = Instant::now();
    loop {
        if watch.newest().unwrap().map(|b| b.header.source_seq) == Some(seq) {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the recorder never took state {seq}: {:?}\n{}",
            watch.newest(),
            rec.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_recorder_stopped_for_10000_states_carries_on_and_counts_exactly_what_it_lost() {
    ipc::init_logging();
    let run = format!("recstop{}", std::process::id());
    let out = std::env::temp_dir().join(format!("igc-{run}"));
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let stderr = out.join("recorder.stderr");
    let mut rec = Recorder {
        child: Command::new(env!("CARGO_BIN_EXE_igc-recorder"))
            .arg("--scenario")
            .arg(root().join("scenarios/paper-simulink.toml"))
            .args(["--run", &run, "--clock", "realtime", "--out"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .unwrap(),
        stderr,
    };

    let node = ipc::node(&run, PLANT).unwrap();
    let topics = (
        ipc::topic::<StateMsg>(&node, &run, igc::msg::service::STATE).unwrap(),
        ipc::topic::<FieldMsg>(&node, &run, igc::msg::service::FIELD).unwrap(),
        ipc::topic::<SetpointMsg>(&node, &run, igc::msg::service::SETPOINT).unwrap(),
        ipc::topic::<ActuatorMsg>(&node, &run, igc::msg::service::ACTUATOR).unwrap(),
    );
    let set = Set {
        state: ipc::publisher(&topics.0).unwrap(),
        field: ipc::publisher(&topics.1).unwrap(),
        setpoint: ipc::publisher(&topics.2).unwrap(),
        actuator: ipc::publisher(&topics.3).unwrap(),
    };
    let waker = Waker::new(&node, &run, &[RECORDER]).unwrap();
    let mut watch = Watch::new(&node, &run, RECORDER).unwrap();
    let start = Instant::now();
    while !(subscribed(&topics.0)
        && subscribed(&topics.1)
        && subscribed(&topics.2)
        && subscribed(&topics.3)
        && watch.newest().unwrap().is_some())
    {
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the recorder did not subscribe: {}",
            rec.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(10));
    }

    // States 0..=999, all taken.
    for k in 0..1000 {
        set.step(k);
    }
    wait_progress(&mut watch, 999, &rec);
    // Stopped: 10 000 states (and as many commands) published into 4096-sample queues, at
    // once, without waiting for it.
    rec.signal(libc::SIGSTOP);
    rec.wait_stopped();
    let published = Instant::now();
    for k in 1000..11_000 {
        set.step(k);
    }
    assert!(
        published.elapsed() < Duration::from_secs(5),
        "the publishers waited for the stopped recorder: {:?}",
        published.elapsed()
    );
    rec.signal(libc::SIGCONT);
    // It carries on after the SIGCONT: it drains the full queues (before the next states,
    // which would overwrite more of them), then takes the states that follow.
    wait_progress(&mut watch, 10_999, &rec);
    for k in 11_000..12_000 {
        set.step(k);
    }
    wait_progress(&mut watch, 11_999, &rec);
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(rec.child.try_wait().unwrap(), None, "{}", rec.stderr_text());
    waker.wake(RECORDER, wake::STOP).unwrap();
    let code = rec.exit_code(Duration::from_secs(10));
    let text = rec.stderr_text();
    assert_eq!(code, Some(0), "{text}");

    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(report["complete"], true, "{report}");
    let lost = (10_000 - QUEUE_DEPTH) as u64;
    for topic in ["igc/state", "igc/actuator"] {
        let t = &report["topics"][topic];
        assert_eq!(t["lost"].as_u64(), Some(lost), "{topic}: {t}");
        assert_eq!(t["missing"].as_u64(), Some(lost), "{topic}");
        assert_eq!(t["count"].as_u64(), Some(12_000 - lost), "{topic}");
        let i = &t["lost_intervals"];
        assert_eq!(i.as_array().unwrap().len(), 1, "{topic}: {i}");
        assert_eq!(i[0]["from"], 1000, "{topic}: {i}");
        assert_eq!(i[0]["to"].as_u64(), Some(1000 + lost - 1), "{topic}: {i}");
        assert_eq!(i[0]["t_before"].as_f64(), Some(0.999), "{topic}: {i}");
    }
    for topic in ["igc/field", "igc/setpoint"] {
        let t = &report["topics"][topic];
        assert_eq!(t["lost"].as_u64(), Some(0), "{topic}: {t}");
        assert_eq!(t["count"].as_u64(), Some(1200), "{topic}");
    }
    // States 1000..=6903 never reached the log: rows 1000..=6900 are counted, not made.
    assert_eq!(report["rows_lost"].as_u64(), Some(591), "{report}");
    assert_eq!(report["rows_lost_intervals"][0]["from"], 1000);
    assert_eq!(report["rows_lost_intervals"][0]["to"], 6900);
    assert_eq!(report["partial_rows"].as_u64(), Some(0));
    assert_eq!(report["rows"].as_u64(), Some(1200 - 591));
    assert!(
        text.contains("samples lost (gaps in the sequence"),
        "{text}"
    );

    // The log: one header, whole lines, rows in order, each once, each the right state.
    let log = std::fs::read_to_string(out.join("log.csv")).unwrap();
    assert!(log.ends_with('\n'));
    let rows = igc::log::read_csv_from(log.as_bytes()).unwrap();
    assert_eq!(rows.len(), 1200 - 591);
    let want: Vec<u64> = (0..1200)
        .map(|i| i * 10)
        .filter(|k| !(1000..=6900).contains(k))
        .collect();
    let got: Vec<u64> = rows.iter().map(|r| r.p[0] as u64).collect();
    assert_eq!(got, want);
    for r in &rows {
        assert_eq!((r.field[0], r.z_p[0], r.z_o[0]), (r.p[0], r.p[0], r.p[0]));
    }
    let _ = std::fs::remove_dir_all(&out);
}
