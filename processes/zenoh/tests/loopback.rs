//! Two gateways on one host over loopback TCP, two run ids: samples published on run A reach
//! run B through `igc/A/<topic>`, bit-identical and in order; a gateway that cannot keep up
//! drops and counts instead of blocking. Every gateway started here is stopped by its pid, also
//! when an assertion fails (`Gateway`'s drop).

use iceoryx2::prelude::Node;
use igc::msg::{ActuatorMsg, FieldMsg, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg};
use igc_runtime::ipc::{self, Pub, Sub, Svc};
use igc_zenoh::wire::{self, Encoded};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper-simulink.toml")
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("igc-zenoh-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A TCP port free at the moment (the gateway binds it a moment later).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A gateway process, stopped by pid when dropped.
struct Gateway {
    child: Option<Child>,
    out: PathBuf,
}

impl Gateway {
    fn start(out: &Path, args: &[&str]) -> Gateway {
        std::fs::create_dir_all(out).unwrap();
        let stderr = std::fs::File::create(out.join("stderr.txt")).unwrap();
        let sc = scenario();
        let child = Command::new(env!("CARGO_BIN_EXE_igc-zenoh"))
            .args([
                "--scenario",
                sc.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("igc-zenoh starts");
        Gateway {
            child: Some(child),
            out: out.to_path_buf(),
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(self.out.join("stderr.txt")).unwrap_or_default()
    }

    /// SIGTERM, then its exit and its report (`zenoh.json`).
    fn stop(mut self) -> serde_json::Value {
        let mut child = self.child.take().unwrap();
        let status = terminate(&mut child);
        assert!(status.success(), "gateway exit {status}: {}", self.stderr());
        let text = std::fs::read_to_string(self.out.join("zenoh.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    fn assert_alive(&mut self) {
        let c = self.child.as_mut().unwrap();
        assert!(
            c.try_wait().unwrap().is_none(),
            "the gateway died: {}",
            self.stderr()
        );
    }
}

fn terminate(child: &mut Child) -> std::process::ExitStatus {
    // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            return child.wait().unwrap();
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            terminate(&mut c);
        }
    }
}

/// xorshift64*: random bit patterns for every field.
struct Bits(u64);
impl Bits {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
}

/// The bytes of a sample as it lies in memory (every type has explicit padding fields).
fn raw<T: Copy>(m: &T) -> Vec<u8> {
    // SAFETY: the sample types are `#[repr(C)]` numbers with explicit padding: all bytes are
    // initialised.
    unsafe { std::slice::from_raw_parts(m as *const T as *const u8, std::mem::size_of::<T>()) }
        .to_vec()
}

/// A sample of random bits whose padding is zero (padding is not sent) and whose sequence
/// number is `seq`: take any random pattern, and keep what survives the wire's own decoder,
/// which zeroes exactly the padding.
fn random<T: Encoded>(bits: &mut Bits, seq: u64) -> T {
    let mut m = T::default();
    let n = std::mem::size_of::<T>();
    let mut bytes = Vec::new();
    while bytes.len() < n {
        bytes.extend_from_slice(&bits.next().to_le_bytes());
    }
    // SAFETY: `T` holds integers and floats only: every bit pattern is valid.
    unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), &mut m as *mut T as *mut u8, n) };
    m.header_mut().seq = seq;
    wire::decode(&wire::encode(&m)).unwrap()
}

/// Publishes probes on A until one arrives on B: both gateways and the link are up.
fn wait_for_link<T: Encoded>(a: &Pub<T>, b: &Sub<T>, gateways: &mut [&mut Gateway]) {
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut probe = T::default();
    probe.header_mut().seq = u64::MAX;
    loop {
        ipc::send(a, probe).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        if ipc::latest(b).unwrap().is_some() {
            // Probes still on their way: let them land, then drop them.
            std::thread::sleep(Duration::from_millis(200));
            while ipc::next(b).unwrap().is_some() {}
            return;
        }
        for g in gateways.iter_mut() {
            g.assert_alive();
        }
        assert!(
            Instant::now() < deadline,
            "no probe crossed the link in 20 s: {}",
            gateways
                .iter()
                .map(|g| g.stderr())
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
}

/// Receives on `b` until `n` samples came or `timeout` passed.
fn receive<T: Encoded>(b: &Sub<T>, n: usize, timeout: Duration) -> Vec<T> {
    let deadline = Instant::now() + timeout;
    let mut got = Vec::new();
    while got.len() < n && Instant::now() < deadline {
        match ipc::next(b).unwrap() {
            Some(m) => got.push(m),
            None => std::thread::sleep(Duration::from_micros(200)),
        }
    }
    got
}

/// Sends `n` random samples of `T` on A (one every `gap`) and expects each on B, in order and
/// bit for bit.
fn crosses_bit_identical<T: Encoded>(
    a: &Pub<T>,
    b: &Sub<T>,
    n: u64,
    gap: Duration,
    bits: &mut Bits,
) -> Result<(), String> {
    let sent: Vec<T> = (0..n).map(|k| random(bits, k)).collect();
    for m in &sent {
        ipc::send(a, *m).unwrap();
        std::thread::sleep(gap);
    }
    let got = receive(b, sent.len(), Duration::from_secs(10));
    if got.len() != sent.len() {
        return Err(format!(
            "{}: {} of {} samples arrived",
            T::TYPE_NAME,
            got.len(),
            sent.len()
        ));
    }
    for (k, (s, g)) in sent.iter().zip(&got).enumerate() {
        if raw(g) != raw(s) {
            return Err(format!("{} sample {k} differs", T::TYPE_NAME));
        }
    }
    Ok(())
}

type Ends<'a> = (&'a Node<Svc>, &'a str, &'a Node<Svc>, &'a str);

/// A publisher of `T` on run A and a subscriber on run B.
fn pair<T: Encoded>(
    (node_a, run_a, node_b, run_b): Ends<'_>,
    open: impl Fn(&Node<Svc>, &str) -> ipc::Res<ipc::Topic<T>>,
) -> (Pub<T>, Sub<T>) {
    (
        ipc::publisher(&open(node_a, run_a).unwrap()).unwrap(),
        ipc::subscriber(&open(node_b, run_b).unwrap()).unwrap(),
    )
}

fn topic_report<'a>(report: &'a serde_json::Value, topic: &str) -> &'a serde_json::Value {
    report["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == topic)
        .unwrap_or_else(|| panic!("no {topic} in {report}"))
}

fn count(v: &serde_json::Value, field: &str) -> u64 {
    v[field]
        .as_u64()
        .unwrap_or_else(|| panic!("no {field} in {v}"))
}

#[test]
fn every_sample_type_crosses_from_run_a_to_run_b_bit_identical() {
    let id = std::process::id();
    let (run_a, run_b) = (format!("zla{id}"), format!("zlb{id}"));
    let out = out_dir("types");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    let all = "state,field,setpoint,actuator,params,params/request";
    let mut ga = Gateway::start(
        &out.join("a"),
        &["--run", &run_a, "--export", all, "--listen", &listen],
    );
    let mut gb = Gateway::start(
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            all,
            "--connect",
            &listen,
        ],
    );
    let node_a = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let ends = (&node_a, run_a.as_str(), &node_b, run_b.as_str());
    let (state_a, state_b) = pair::<StateMsg>(ends, |n, r| ipc::topic(n, r, "igc/state"));
    let (field_a, field_b) = pair::<FieldMsg>(ends, |n, r| ipc::topic(n, r, "igc/field"));
    let (sp_a, sp_b) = pair::<SetpointMsg>(ends, |n, r| ipc::topic(n, r, "igc/setpoint"));
    let (act_a, act_b) = pair::<ActuatorMsg>(ends, |n, r| ipc::topic(n, r, "igc/actuator"));
    let (par_a, par_b) = pair::<ParamsMsg>(ends, ipc::params_topic);
    let (req_a, req_b) = pair::<ParamRequestMsg>(ends, ipc::param_request_topic);

    wait_for_link(&state_a, &state_b, &mut [&mut ga, &mut gb]);
    let mut bits = Bits(0x1234_5678_9abc_def1);
    let gap = Duration::from_micros(200);
    let results = [
        crosses_bit_identical(&state_a, &state_b, 2000, gap, &mut bits),
        // The others were declared with the state's: their links are up too.
        crosses_bit_identical(&field_a, &field_b, 50, gap, &mut bits),
        crosses_bit_identical(&sp_a, &sp_b, 50, gap, &mut bits),
        crosses_bit_identical(&act_a, &act_b, 50, gap, &mut bits),
        crosses_bit_identical(&par_a, &par_b, 50, gap, &mut bits),
        crosses_bit_identical(&req_a, &req_b, 50, gap, &mut bits),
    ];
    let rb = gb.stop();
    let ra = ga.stop();
    let failed: Vec<&String> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(failed.is_empty(), "{failed:?}\nA: {ra:#}\nB: {rb:#}");
    // Nothing was dropped or refused.
    let state_out = topic_report(&ra, "state");
    let state_in = topic_report(&rb, "state");
    assert_eq!(count(state_out, "export_dropped"), 0);
    assert_eq!(count(state_in, "import_dropped"), 0);
    assert_eq!(count(state_in, "refused"), 0);
    assert!(count(state_out, "sent") >= 2001, "{state_out}");
    assert_eq!(count(state_in, "published"), count(state_in, "received"));
    assert_eq!(state_in["key"], format!("igc/{run_a}/state"));
    for t in ["field", "setpoint", "actuator", "params", "params/request"] {
        assert_eq!(count(topic_report(&rb, t), "published"), 50, "{t}");
    }
}

#[test]
fn a_gateway_that_cannot_keep_up_drops_and_counts_instead_of_blocking() {
    let id = std::process::id();
    let (run_a, run_b) = (format!("zda{id}"), format!("zdb{id}"));
    let out = out_dir("drops");
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    // A drains its iceoryx2 queue only every 100 ms, into an outbox of 4: each drain offers a
    // burst far faster than Zenoh takes it.
    let mut ga = Gateway::start(
        &out.join("a"),
        &[
            "--run",
            &run_a,
            "--export",
            "state",
            "--listen",
            &listen,
            "--queue",
            "4",
            "--poll-us",
            "100000",
        ],
    );
    let mut gb = Gateway::start(
        &out.join("b"),
        &[
            "--run",
            &run_b,
            "--from-run",
            &run_a,
            "--import",
            "state",
            "--connect",
            &listen,
        ],
    );
    let node_a = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let state_a =
        ipc::publisher(&ipc::topic::<StateMsg>(&node_a, &run_a, "igc/state").unwrap()).unwrap();
    let state_b =
        ipc::subscriber(&ipc::topic::<StateMsg>(&node_b, &run_b, "igc/state").unwrap()).unwrap();
    wait_for_link(&state_a, &state_b, &mut [&mut ga, &mut gb]);

    let mut bits = Bits(0xfeed_beef_0bad_cafe);
    let n = 3000u64;
    let sent: Vec<StateMsg> = (0..n).map(|k| random(&mut bits, k)).collect();
    let start = Instant::now();
    for m in &sent {
        ipc::send(&state_a, *m).unwrap();
    }
    let publish_time = start.elapsed();
    // Two drains' worth of time, then whatever crossed.
    std::thread::sleep(Duration::from_millis(600));
    let got = receive(&state_b, sent.len(), Duration::from_millis(500));
    ga.assert_alive();
    let ra = ga.stop();
    let rb = gb.stop();
    let out_a = topic_report(&ra, "state");
    let dropped = count(out_a, "export_dropped");
    let queued = count(out_a, "queued");
    assert!(
        dropped > 0,
        "nothing dropped: the test shows nothing ({out_a})"
    );
    // Every sample (and the probes) was either queued or dropped and counted.
    let probes = queued + dropped - n;
    assert!(probes >= 1, "{out_a}");
    assert_eq!(count(out_a, "sent"), queued, "{out_a}");
    // What crossed is in order and bit-identical (probes excepted).
    let got: Vec<&StateMsg> = got.iter().filter(|m| m.header.seq != u64::MAX).collect();
    assert!(!got.is_empty());
    assert!(
        got.len() < n as usize,
        "everything crossed: nothing was dropped"
    );
    assert!(got.windows(2).all(|w| w[0].header.seq < w[1].header.seq));
    for g in &got {
        assert_eq!(raw(*g), raw(&sent[g.header.seq as usize]));
    }
    let in_b = topic_report(&rb, "state");
    assert_eq!(count(in_b, "published"), count(in_b, "received"), "{in_b}");
    assert!(
        count(in_b, "received") <= count(out_a, "sent"),
        "{in_b} {out_a}"
    );
    // The local publisher never waited for the gateway (iceoryx2's safe overflow): 3000
    // samples in well under the gateway's 100 ms drain period.
    assert!(
        publish_time < Duration::from_millis(100),
        "publishing took {publish_time:?}"
    );
}
