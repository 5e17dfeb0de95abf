//! What the gateway tests share: gateway processes stopped by pid (also when a test fails),
//! random samples, and the probes and checks across a link.
#![allow(dead_code)] // each test file uses its own part

use iceoryx2::prelude::Node;
use igc_runtime::ipc::{self, Pub, Sub, Svc};
use igc_zenoh::wire::{self, Encoded};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/paper-simulink.toml")
}

pub fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("igc-zenoh-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A TCP port free at the moment (the gateway binds it a moment later).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A gateway process, stopped by pid when dropped.
pub struct Gateway {
    child: Option<Child>,
    out: PathBuf,
}

impl Gateway {
    pub fn start(out: &Path, args: &[&str]) -> Gateway {
        Gateway::start_in(None, out, args)
    }

    /// Started inside network namespace `netns` (`/run/netns/<name>`), or in this one. The
    /// namespace is entered between fork and exec (`setns`), so the pid is the gateway's own;
    /// iceoryx2's shared memory is shared across network namespaces.
    pub fn start_in(netns: Option<&Netns>, out: &Path, args: &[&str]) -> Gateway {
        std::fs::create_dir_all(out).unwrap();
        let stderr = std::fs::File::create(out.join("stderr.txt")).unwrap();
        let sc = scenario();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_igc-zenoh"));
        cmd.args([
            "--scenario",
            sc.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(stderr);
        let ns_file = netns.map(|n| {
            std::fs::File::open(n.path()).unwrap_or_else(|e| panic!("{}: {e}", n.path().display()))
        });
        if let Some(f) = &ns_file {
            use std::os::fd::AsRawFd;
            let fd = f.as_raw_fd();
            // SAFETY: setns(2) is async-signal-safe; `fd` stays open until after the spawn.
            unsafe {
                cmd.pre_exec(move || {
                    if libc::setns(fd, libc::CLONE_NEWNET) != 0 {
                        return Err(std::io::Error::last_os_error());
                    }
                    Ok(())
                });
            }
        }
        let child = cmd.spawn().expect("igc-zenoh starts");
        drop(ns_file);
        Gateway {
            child: Some(child),
            out: out.to_path_buf(),
        }
    }

    pub fn stderr(&self) -> String {
        std::fs::read_to_string(self.out.join("stderr.txt")).unwrap_or_default()
    }

    /// SIGTERM, then its exit and its report (`zenoh.json`).
    pub fn stop(mut self) -> serde_json::Value {
        let mut child = self.child.take().unwrap();
        let status = terminate(&mut child);
        assert!(status.success(), "gateway exit {status}: {}", self.stderr());
        let text = std::fs::read_to_string(self.out.join("zenoh.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    }

    pub fn assert_alive(&mut self) {
        let c = self.child.as_mut().unwrap();
        assert!(
            c.try_wait().unwrap().is_none(),
            "the gateway died: {}",
            self.stderr()
        );
    }
}

pub fn terminate(child: &mut Child) -> std::process::ExitStatus {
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
pub struct Bits(pub u64);
impl Bits {
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
}

/// The bytes of a sample as it lies in memory (every type has explicit padding fields).
pub fn raw<T: Copy>(m: &T) -> Vec<u8> {
    // SAFETY: the sample types are `#[repr(C)]` numbers with explicit padding: all bytes are
    // initialised.
    unsafe { std::slice::from_raw_parts(m as *const T as *const u8, std::mem::size_of::<T>()) }
        .to_vec()
}

/// A sample of random bits whose padding is zero (padding is not sent) and whose sequence
/// number is `seq`: take any random pattern, and keep what survives the wire's own decoder,
/// which zeroes exactly the padding.
pub fn random<T: Encoded>(bits: &mut Bits, seq: u64) -> T {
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
pub fn wait_for_link<T: Encoded>(a: &Pub<T>, b: &Sub<T>, gateways: &mut [&mut Gateway]) {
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
pub fn receive<T: Encoded>(b: &Sub<T>, n: usize, timeout: Duration) -> Vec<T> {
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
pub fn crosses_bit_identical<T: Encoded>(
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

pub type Ends<'a> = (&'a Node<Svc>, &'a str, &'a Node<Svc>, &'a str);

/// A publisher of `T` on run A and a subscriber on run B.
pub fn pair<T: Encoded>(
    (node_a, run_a, node_b, run_b): Ends<'_>,
    open: impl Fn(&Node<Svc>, &str) -> ipc::Res<ipc::Topic<T>>,
) -> (Pub<T>, Sub<T>) {
    (
        ipc::publisher(&open(node_a, run_a).unwrap()).unwrap(),
        ipc::subscriber(&open(node_b, run_b).unwrap()).unwrap(),
    )
}

pub fn topic_report<'a>(report: &'a serde_json::Value, topic: &str) -> &'a serde_json::Value {
    report["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == topic)
        .unwrap_or_else(|| panic!("no {topic} in {report}"))
}

pub fn count(v: &serde_json::Value, field: &str) -> u64 {
    v[field]
        .as_u64()
        .unwrap_or_else(|| panic!("no {field} in {v}"))
}

/// Runs `ip ARGS`, failing the test with the command and its error.
pub fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("`ip {}`: {e} (iproute2 is needed)", args.join(" ")));
    assert!(
        out.status.success(),
        "`ip {}` failed ({}): {} (network namespaces need root)",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

/// The output of `ip ARGS`.
pub fn ip_output(args: &[&str]) -> String {
    let out = Command::new("ip").args(args).output().unwrap();
    assert!(out.status.success(), "`ip {}` failed", args.join(" "));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A network namespace made for a test and removed when dropped (with the veth end in it).
pub struct Netns {
    pub name: String,
}

impl Netns {
    pub fn add(name: &str) -> Netns {
        // A namespace left by a test that was killed: same pid-derived name, remove it first.
        let _ = Command::new("ip")
            .args(["netns", "del", name])
            .stderr(Stdio::null())
            .status();
        ip(&["netns", "add", name]);
        let ns = Netns {
            name: name.to_string(),
        };
        ns.exec(&["link", "set", "lo", "up"]);
        ns
    }

    pub fn path(&self) -> PathBuf {
        Path::new("/run/netns").join(&self.name)
    }

    /// `ip -n NAME ARGS`.
    pub fn exec(&self, args: &[&str]) {
        let mut v = vec!["-n", self.name.as_str()];
        v.extend_from_slice(args);
        ip(&v);
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .status();
    }
}

/// Two namespaces joined by a veth pair, `addr_a`/`addr_b` (with prefix length) on its ends:
/// the addresses exist only inside the namespaces.
pub fn veth_pair(a: &Netns, b: &Netns, tag: &str, addr_a: &str, addr_b: &str) {
    // Interface names are at most 15 bytes.
    let (va, vb) = (format!("iza{tag}"), format!("izb{tag}"));
    assert!(va.len() <= 15, "{va}");
    ip(&[
        "link", "add", &va, "netns", &a.name, "type", "veth", "peer", "name", &vb, "netns", &b.name,
    ]);
    a.exec(&["addr", "add", addr_a, "dev", &va]);
    b.exec(&["addr", "add", addr_b, "dev", &vb]);
    a.exec(&["link", "set", &va, "up"]);
    b.exec(&["link", "set", &vb, "up"]);
}
