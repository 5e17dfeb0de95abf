//! The process set split across two "hosts" by the launcher: `igc launch --part vehicle` and
//! `igc launch --part ground`, each with its own gateway, joined only by Zenoh.
//!
//! Each part runs as a host of its own would: in its own mount namespace with a private
//! `/dev/shm` and `/tmp/iceoryx2` (so the two parts share no iceoryx2 resource and use the same
//! run id, as on two machines), and, where a test says so, in its own network namespace joined
//! to the other by a veth pair the test creates and removes. The namespaces are entered between
//! fork and exec, so the pid the test holds is the launcher's; every launcher is stopped by pid
//! when its guard drops, also when an assertion fails.
//!
//! Needs every binary of the workspace (`cargo build --release --workspace --bins`, which the
//! README's test command runs first) and root (namespaces, mounts).

mod common;

use common::*;
use std::ffi::CString;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// One split set at a time: the real-time ones measure the flight, and two sets on two cores
/// would disturb each other.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn bin(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_igc-zenoh")).parent().unwrap();
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is missing: build the workspace's binaries first (cargo build --release --workspace --bins)",
        p.display()
    );
    p
}

/// One part's launcher, as a host of its own (see the file's comment).
struct Host {
    child: Option<Child>,
    out: PathBuf,
}

/// What `pre_exec` needs, made before the fork (nothing may allocate after it).
struct Isolation {
    netns: Option<std::fs::File>,
    shm: CString,
    iox: CString,
    tmpfs: CString,
    root: CString,
}

impl Isolation {
    /// In the child: own mounts (private), tmpfs on iceoryx2's two directories, and the
    /// network namespace if given.
    fn enter(&self) -> std::io::Result<()> {
        let err = std::io::Error::last_os_error;
        // SAFETY: unshare, mount, mkdir and setns are async-signal-safe system calls, on
        // strings and a descriptor made before the fork.
        unsafe {
            if libc::unshare(libc::CLONE_NEWNS) != 0 {
                return Err(err());
            }
            let rec_private = libc::MS_REC | libc::MS_PRIVATE;
            if libc::mount(
                std::ptr::null(),
                self.root.as_ptr(),
                std::ptr::null(),
                rec_private,
                std::ptr::null(),
            ) != 0
            {
                return Err(err());
            }
            for dir in [&self.shm, &self.iox] {
                libc::mkdir(dir.as_ptr(), 0o1777);
                if libc::mount(
                    self.tmpfs.as_ptr(),
                    dir.as_ptr(),
                    self.tmpfs.as_ptr(),
                    0,
                    std::ptr::null(),
                ) != 0
                {
                    return Err(err());
                }
            }
            if let Some(f) = &self.netns {
                use std::os::fd::AsRawFd;
                if libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) != 0 {
                    return Err(err());
                }
            }
        }
        Ok(())
    }
}

impl Host {
    /// `igc launch SCENARIO ARGS...` into `out`, on a host of its own (in `netns` if given).
    fn launch(netns: Option<&Netns>, scenario: &Path, out: &Path, args: &[&str]) -> Host {
        std::fs::create_dir_all(out).unwrap();
        let log = std::fs::File::create(out.with_extension("stderr")).unwrap();
        let iso = Isolation {
            netns: netns.map(|n| std::fs::File::open(n.path()).unwrap()),
            shm: CString::new("/dev/shm").unwrap(),
            iox: CString::new("/tmp/iceoryx2").unwrap(),
            tmpfs: CString::new("tmpfs").unwrap(),
            root: CString::new("/").unwrap(),
        };
        let mut cmd = Command::new(bin("igc"));
        cmd.arg("launch")
            .arg(scenario)
            .args(["--no-plots", "--out"])
            .arg(out)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(log);
        // SAFETY: `enter` makes only async-signal-safe system calls (see there).
        unsafe { cmd.pre_exec(move || iso.enter()) };
        Host {
            child: Some(cmd.spawn().expect("igc launch starts")),
            out: out.to_path_buf(),
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(self.out.with_extension("stderr")).unwrap_or_default()
    }

    /// Its exit code, waiting up to `timeout` (then stopped, and the test fails).
    fn wait(&mut self, timeout: Duration) -> i32 {
        let deadline = Instant::now() + timeout;
        loop {
            let child = self.child.as_mut().unwrap();
            if let Some(s) = child.try_wait().unwrap() {
                self.child = None;
                return s.code().unwrap_or(-1);
            }
            if Instant::now() > deadline {
                terminate(child);
                self.child = None;
                panic!(
                    "the launcher did not end within {timeout:?}:\n{}",
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            terminate(&mut c);
        }
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn sim(out: &Path, scenario: &Path, duration: &str) -> PathBuf {
    let dir = out.join("sim");
    let status = Command::new(bin("igc"))
        .args(["sim", scenario.to_str().unwrap(), "--no-plots", "--quiet"])
        .args(["--duration", duration, "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    dir
}

/// Two network namespaces joined by a veth pair; the vehicle's end is `198.18.<net>.1`.
fn two_hosts(net: u8) -> (Netns, Netns, String) {
    let id = std::process::id();
    let vehicle = Netns::add(&format!("igcz-v{net}-{id}"));
    let ground = Netns::add(&format!("igcz-g{net}-{id}"));
    let tag = format!("{net}{}", id % 10_000);
    veth_pair(
        &vehicle,
        &ground,
        &tag,
        &format!("198.18.{net}.1/30"),
        &format!("198.18.{net}.2/30"),
    );
    (vehicle, ground, format!("tcp/198.18.{net}.1:7447"))
}

#[test]
fn a_set_split_across_two_hosts_in_lockstep_logs_what_igc_sim_logs() {
    let _serial = serial();
    let (ns_v, ns_g, endpoint) = two_hosts(9);
    let out = out_dir("split-lockstep");
    let run = format!("split{}", std::process::id());
    // With its first scripted parameter change at 20 s: the parameters cross too.
    let sc = scenario().with_file_name("paper-simulink-retuned.toml");
    let duration = "22";
    let common = [
        "--duration",
        duration,
        "--zenoh",
        &endpoint,
        "--run-id",
        &run,
    ];
    let args = |part: &'static str| {
        let mut v = vec!["--part", part];
        v.extend_from_slice(&common);
        v
    };
    let mut vehicle = Host::launch(Some(&ns_v), &sc, &out.join("vehicle"), &args("vehicle"));
    let mut ground = Host::launch(Some(&ns_g), &sc, &out.join("ground"), &args("ground"));
    let (v, g) = (
        vehicle.wait(Duration::from_secs(120)),
        ground.wait(Duration::from_secs(120)),
    );
    let both = || {
        format!(
            "--- vehicle:\n{}\n--- ground:\n{}",
            vehicle.stderr(),
            ground.stderr()
        )
    };
    assert_eq!((v, g), (0, 0), "{}", both());
    let text = both();
    assert!(
        text.contains("zenoh: the vehicle part ended the run"),
        "{text}"
    );
    for bad in ["FAILED", "died", "hung", "panicked"] {
        assert!(!text.contains(bad), "`{bad}`: {text}");
    }
    // The ground's recorder logged what the in-process simulation logs, bit for bit.
    let sim = sim(&out, &sc, duration);
    for file in ["log.csv", "params.csv"] {
        let expected = std::fs::read_to_string(sim.join(file)).unwrap();
        let got = std::fs::read_to_string(out.join("ground").join(file)).unwrap();
        assert!(expected.lines().count() > 1, "{file} has no rows");
        assert!(
            got == expected,
            "{file} of the split set differs from igc sim's ({} vs {} bytes)",
            got.len(),
            expected.len()
        );
    }
    // Every state crossed once, nothing was dropped either way.
    let gv = json(&out.join("vehicle/zenoh.json"));
    let gg = json(&out.join("ground/zenoh.json"));
    assert_eq!(count(topic_report(&gv, "state"), "sent"), 22_001, "{gv}");
    assert_eq!(
        count(topic_report(&gg, "state"), "published"),
        22_001,
        "{gg}"
    );
    assert_eq!(count(topic_report(&gg, "params"), "published"), 1, "{gg}");
    for (g, t) in [(&gv, "actuator"), (&gg, "setpoint")] {
        let r = topic_report(g, t);
        assert_eq!(count(r, "export_lost"), 0, "{r}");
    }
    assert_eq!(gv["newest_state"]["seq"], 22_000, "{gv}");
    assert!(text.contains("launch: 22.0 s simulated"), "{text}");
}

#[test]
fn a_part_whose_other_part_never_appears_fails_before_the_start_naming_it() {
    let _serial = serial();
    let out = out_dir("split-alone");
    let run = format!("alone{}", std::process::id());
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let t = Instant::now();
    let mut vehicle = Host::launch(
        None,
        &scenario(),
        &out.join("vehicle"),
        &[
            "--part",
            "vehicle",
            "--zenoh",
            &endpoint,
            "--run-id",
            &run,
            "--part-wait",
            "3",
        ],
    );
    assert_eq!(vehicle.wait(Duration::from_secs(60)), 1);
    let text = vehicle.stderr();
    assert!(
        text.contains(&format!(
            "the ground part of run {run} did not appear at {endpoint} within 3 s"
        )) && text.contains("--part ground"),
        "{text}"
    );
    assert!(!text.contains("panicked"), "{text}");
    assert!(t.elapsed() < Duration::from_secs(30), "{:?}", t.elapsed());
}

#[test]
fn a_part_of_another_run_is_refused_and_named() {
    let _serial = serial();
    let out = out_dir("split-other-run");
    let id = std::process::id();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (run_v, run_g) = (format!("runv{id}"), format!("rung{id}"));
    let part = |part: &'static str, run: &str| {
        [
            "--part",
            part,
            "--zenoh",
            &endpoint,
            "--run-id",
            run,
            "--part-wait",
            "20",
        ]
        .map(String::from)
    };
    let v_args = part("vehicle", &run_v);
    let g_args = part("ground", &run_g);
    let v_args: Vec<&str> = v_args.iter().map(String::as_str).collect();
    let g_args: Vec<&str> = g_args.iter().map(String::as_str).collect();
    let _vehicle = Host::launch(None, &scenario(), &out.join("vehicle"), &v_args);
    let mut ground = Host::launch(None, &scenario(), &out.join("ground"), &g_args);
    assert_eq!(ground.wait(Duration::from_secs(60)), 1);
    let text = ground.stderr();
    assert!(
        text.contains(&format!("is of run {run_v}, not {run_g}")) && text.contains("--run-id"),
        "{text}"
    );
}

/// `igc launch` flags of one part of run `run` on `endpoint`, in real time for `duration` s
/// (`None`: the scenario's).
fn realtime_part<'a>(
    part: &'a str,
    endpoint: &'a str,
    run: &'a str,
    duration: Option<&'a str>,
) -> Vec<&'a str> {
    let mut v = vec![
        "--part", part, "--clock", "realtime", "--zenoh", endpoint, "--run-id", run,
    ];
    if let Some(d) = duration {
        v.extend_from_slice(&["--duration", d]);
    }
    v
}

/// The inner loop's failsafe episodes but for its state watchdog through one of this VM's own
/// stalls (at most 200 ms without the CPU; a run on one host shows them too).
fn vm_stalls_aside(inner: &serde_json::Value) -> Vec<serde_json::Value> {
    inner["episodes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| {
            let length =
                e["t_end"].as_f64().unwrap_or(f64::INFINITY) - e["t_start"].as_f64().unwrap();
            !(e["cause"] == "state-stale" && length <= 0.2)
        })
        .cloned()
        .collect()
}

/// The plant time of the newest row the ground's recorder has written (`status.json`), s.
fn ground_time(out: &Path) -> f64 {
    std::fs::read_to_string(out.join("status.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["t"].as_f64())
        .unwrap_or(0.0)
}

/// A real-time flight split across two hosts (net `net`) whose vehicle's end of the only cable
/// goes down for `down` once the ground has recorded 2.5 s, and comes up again.
struct CutFlight {
    out: PathBuf,
    vehicle: Host,
    ground: Host,
    /// The ground's plant time when the cable went down, s.
    t_down: f64,
    /// Kept until the parts are stopped (their drop removes them).
    _hosts: (Netns, Netns),
}

fn flight_with_a_cable_cut(net: u8, name: &str, duration: &str, down: Duration) -> CutFlight {
    let (ns_v, ns_g, endpoint) = two_hosts(net);
    let out = out_dir(name);
    let run = format!("cut{net}x{}", std::process::id());
    let args = |part: &'static str| realtime_part(part, &endpoint, &run, Some(duration));
    let sc = scenario();
    let vehicle = Host::launch(Some(&ns_v), &sc, &out.join("vehicle"), &args("vehicle"));
    let ground = Host::launch(Some(&ns_g), &sc, &out.join("ground"), &args("ground"));
    let deadline = Instant::now() + Duration::from_secs(60);
    while ground_time(&out.join("ground")) < 2.5 {
        assert!(Instant::now() < deadline, "{}", ground.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    let t_down = ground_time(&out.join("ground"));
    let veth = format!("iza{net}{}", std::process::id() % 10_000);
    ns_v.exec(&["link", "set", &veth, "down"]);
    std::thread::sleep(down);
    ns_v.exec(&["link", "set", &veth, "up"]);
    CutFlight {
        out,
        vehicle,
        ground,
        t_down,
        _hosts: (ns_v, ns_g),
    }
}

#[test]
fn a_lost_link_engages_the_vehicles_setpoint_failsafe_and_both_parts_recover() {
    let _serial = serial();
    // The cable down for 1.5 s (longer than a lease, 1 s).
    let cut = flight_with_a_cable_cut(10, "split-link-loss", "9", Duration::from_millis(1500));
    let CutFlight {
        out,
        mut vehicle,
        mut ground,
        ..
    } = cut;
    let (v, g) = (
        vehicle.wait(Duration::from_secs(60)),
        ground.wait(Duration::from_secs(60)),
    );
    let (tv, tg) = (vehicle.stderr(), ground.stderr());
    let both = format!("--- vehicle:\n{tv}\n--- ground:\n{tg}");
    assert_eq!((v, g), (0, 0), "{both}");
    for (text, other) in [(&tv, "ground"), (&tg, "vehicle")] {
        for what in ["lost", "regained"] {
            let line = format!("zenoh: link to the {other} part {what} at plant time");
            assert!(text.contains(&line), "no `{line}`:\n{both}");
        }
    }
    assert!(
        !both.contains("FAILED") && !both.contains("panicked"),
        "{both}"
    );
    // The vehicle's inner loop held without setpoints and took them again: one failsafe
    // stretch (stale setpoints, then the descent), which began after 2.5 s and ended.
    let inner = json(&out.join("vehicle/failsafe/inner.json"));
    let episodes = vm_stalls_aside(&inner);
    assert!(!episodes.is_empty(), "{inner}");
    for e in &episodes {
        assert!(
            e["cause"].as_str().unwrap().starts_with("setpoint-stale"),
            "{inner}"
        );
        assert!(e["t_start"].as_f64().unwrap() > 2.5, "{inner}");
        assert!(e["t_end"].as_f64().is_some_and(|t| t < 8.9), "{inner}");
    }
    // No control loop was held up: every state the plant made was taken by the vehicle's
    // gateway, sent or dropped and counted; the ground recorded up to the end.
    let gv = json(&out.join("vehicle/zenoh.json"));
    let state = topic_report(&gv, "state");
    assert_eq!(
        count(state, "taken") + count(state, "export_lost"),
        9_001,
        "{gv}"
    );
    assert!(count(&gv["link"], "lost") >= 1, "{gv}");
    let rec = json(&out.join("ground/recorder.json"));
    let s = &rec["topics"]["igc/state"];
    assert!(
        count(s, "lost") > 0 && count(s, "count") + count(s, "lost") == 9_001,
        "{s}"
    );
    assert!(ground_time(&out.join("ground")) > 8.9, "{tg}");
}

/// The pids a launcher named on its first line (`launch: run ..., processes a=1 b=2`).
fn children_of(stderr: &str) -> Vec<i32> {
    let line = stderr
        .lines()
        .find(|l| l.starts_with("launch: run "))
        .unwrap_or_else(|| panic!("no first line: {stderr}"));
    line.split("processes ")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .filter_map(|kv| kv.split_once('=').and_then(|(_, p)| p.parse().ok()))
        .collect()
}

/// Waits until `pids` are gone (a launcher's children, stopped by their parent-death signal);
/// kills by pid those that are not after 5 s.
fn wait_gone(pids: &[i32]) {
    let alive = |p: i32| Path::new(&format!("/proc/{p}")).exists();
    let deadline = Instant::now() + Duration::from_secs(5);
    while pids.iter().any(|&p| alive(p)) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    for &p in pids.iter().filter(|&&p| alive(p)) {
        // SAFETY: kill(2) on a pid this test's launcher started; it outlived its parent.
        unsafe { libc::kill(p, libc::SIGKILL) };
    }
}

#[test]
fn a_killed_ground_part_engages_the_vehicles_failsafe_and_a_joined_one_resumes_the_flight() {
    let _serial = serial();
    let (ns_v, ns_g, endpoint) = two_hosts(11);
    let out = out_dir("split-rejoin");
    let run = format!("rejoin{}", std::process::id());
    let args = |part: &'static str| realtime_part(part, &endpoint, &run, Some("12"));
    let sc = scenario();
    let ground_out = out.join("ground");
    let mut vehicle = Host::launch(Some(&ns_v), &sc, &out.join("vehicle"), &args("vehicle"));
    let mut ground = Host::launch(Some(&ns_g), &sc, &ground_out, &args("ground"));
    let deadline = Instant::now() + Duration::from_secs(60);
    while ground_time(&ground_out) < 3.0 {
        assert!(Instant::now() < deadline, "{}", ground.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    // The ground part killed mid-flight: its launcher by SIGKILL (its processes follow, by
    // their parent-death signal: nothing says goodbye to the vehicle).
    let first = ground.stderr();
    let pid = ground.child.as_ref().unwrap().id() as i32;
    // SAFETY: kill(2) on the launcher this test started and has not reaped.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    assert_eq!(ground.wait(Duration::from_secs(10)), -1);
    wait_gone(&children_of(&first));
    std::thread::sleep(Duration::from_millis(1000));
    let mut joined_args = args("ground");
    joined_args.push("--join");
    let mut joined = Host::launch(Some(&ns_g), &sc, &ground_out, &joined_args);
    let (v, g) = (
        vehicle.wait(Duration::from_secs(60)),
        joined.wait(Duration::from_secs(60)),
    );
    let (tv, tj) = (vehicle.stderr(), joined.stderr());
    let all = format!("--- vehicle:\n{tv}\n--- ground (joined):\n{tj}");
    assert_eq!((v, g), (0, 0), "{all}");
    assert!(
        tv.contains("zenoh: link to the ground part lost at plant time"),
        "{all}"
    );
    assert!(
        tv.contains("zenoh: link to the ground part regained"),
        "{all}"
    );
    assert!(
        tj.contains("zenoh: joined the running vehicle part"),
        "{all}"
    );
    assert!(
        tj.contains("zenoh: the vehicle part ended the run"),
        "{all}"
    );
    // The log has the rows before the kill and after the join, one hole between.
    let text = std::fs::read_to_string(ground_out.join("log.csv")).unwrap();
    let times: Vec<f64> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    let hole = times
        .windows(2)
        .find(|w| w[1] - w[0] > 0.5)
        .unwrap_or_else(|| panic!("no hole in the ground's log: {all}"));
    let (last_before, first_after) = (hole[0], hole[1]);
    assert!(
        last_before > 2.9 && *times.last().unwrap() > 11.9,
        "{hole:?} {all}"
    );
    // The vehicle's inner loop engaged the setpoint failsafe within its budget (50 ms) of the
    // last setpoint it could have had (the ground's last row: the recorder may miss the last
    // one or two: 100 ms of slack), and cleared it once the joined ground sent again.
    let inner = json(&out.join("vehicle/failsafe/inner.json"));
    let episodes = vm_stalls_aside(&inner);
    let first_episode = episodes.first().unwrap_or_else(|| panic!("{inner}"));
    let t_start = first_episode["t_start"].as_f64().unwrap();
    assert!(
        t_start > last_before && t_start <= last_before + 0.05 + 0.1,
        "engaged at {t_start} s, the last setpoint logged at {last_before} s: {inner}"
    );
    let t_end = episodes.last().unwrap()["t_end"].as_f64();
    assert!(
        t_end.is_some_and(|t| t >= first_after - 0.5 && t < 11.9),
        "cleared at {t_end:?}, rows again from {first_after} s: {inner}"
    );
}

/// Runs `openssl ARGS` in `dir`, failing the test with its error.
fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap_or_else(|e| panic!("openssl: {e}"));
    assert!(
        out.status.success(),
        "openssl {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A CA in `dir` (`ca.pem`, `ca.key`) and, for each `(name, ip)`, a directory `dir/name` as
/// `igc launch --tls` takes it: `ca.pem`, `cert.pem` (signed by the CA, for `ip`), `key.pem`.
fn certificates(dir: &Path, ca_name: &str, parts: &[(&str, &str)]) {
    std::fs::create_dir_all(dir).unwrap();
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    let mut ca = vec![
        "req", "-x509", "-days", "2", "-keyout", "ca.key", "-out", "ca.pem",
    ];
    ca.extend_from_slice(&ec);
    let subject = format!("/CN={ca_name}");
    ca.extend_from_slice(&["-subj", &subject]);
    openssl(dir, &ca);
    for (name, ip) in parts {
        let d = dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        let ext = d.join("ext.cnf");
        std::fs::write(
            &ext,
            format!("subjectAltName=IP:{ip}\nextendedKeyUsage=serverAuth,clientAuth\n"),
        )
        .unwrap();
        let (key, csr, cert) = (
            format!("{name}/key.pem"),
            format!("{name}/req.csr"),
            format!("{name}/cert.pem"),
        );
        let subject = format!("/CN={name}");
        let mut req = vec!["req", "-keyout", &key, "-out", &csr, "-subj", &subject];
        req.extend_from_slice(&ec);
        openssl(dir, &req);
        let ext_file = format!("{name}/ext.cnf");
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-in",
                &csr,
                "-CA",
                "ca.pem",
                "-CAkey",
                "ca.key",
                "-CAcreateserial",
                "-days",
                "2",
                "-out",
                &cert,
                "-extfile",
                &ext_file,
            ],
        );
        std::fs::copy(dir.join("ca.pem"), d.join("ca.pem")).unwrap();
        std::fs::set_permissions(
            d.join("key.pem"),
            std::os::unix::fs::PermissionsExt::from_mode(0o600),
        )
        .unwrap();
    }
}

/// An intruder: a gateway outside both parts (in the root iceoryx2 world, in the ground's
/// network namespace, so it reaches the vehicle's endpoint) under local run id `local`, that
/// exports setpoints (to `igc/<local>/setpoint`) and imports the states of run `run`, with
/// `tls` files or none (`tcp/` to the TLS port).
fn intruder(
    ns: &Netns,
    out: &Path,
    (local, run): (&str, &str),
    endpoint: &str,
    tls: Option<&Path>,
) -> Gateway {
    let mut args = vec![
        "--run".to_string(),
        local.to_string(),
        "--from-run".to_string(),
        run.to_string(),
        "--export".into(),
        "setpoint".into(),
        "--import".into(),
        "state".into(),
    ];
    match tls {
        Some(dir) => {
            args.extend(["--connect".into(), endpoint.to_string()]);
            for (flag, f) in [
                ("--tls-ca", "ca.pem"),
                ("--tls-cert", "cert.pem"),
                ("--tls-key", "key.pem"),
            ] {
                args.extend([flag.to_string(), dir.join(f).display().to_string()]);
            }
        }
        None => args.extend(["--connect".into(), endpoint.replace("tls/", "tcp/")]),
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    Gateway::start_in(Some(ns), out, &args)
}

#[test]
fn with_tls_a_third_process_without_the_runs_certificate_gets_no_sample_and_sends_none() {
    use igc::msg::{SetpointMsg, StateMsg};
    use igc_runtime::ipc;
    let (ns_v, ns_g, tcp_endpoint) = two_hosts(12);
    let endpoint = tcp_endpoint.replace("tcp/", "tls/");
    let vehicle_ip = "198.18.12.1";
    let out = out_dir("split-tls");
    let run = format!("tls{}", std::process::id());
    // The run's CA signed both parts; another CA signed the intruder's certificate.
    let pki = out.join("pki");
    certificates(
        &pki,
        "igc-run-ca",
        &[("vehicle", vehicle_ip), ("ground", "198.18.12.2")],
    );
    certificates(
        &pki.join("other"),
        "another-ca",
        &[("intruder", "198.18.12.2")],
    );
    // The intruders first, so that they try through the whole flight; and the test's own ends
    // of run `run` in the root iceoryx2 world, which only the intruders reach.
    let node = ipc::node(&run, "test").unwrap();
    let feed = ipc::publisher(
        &ipc::topic::<SetpointMsg>(&node, &run, igc::msg::service::SETPOINT).unwrap(),
    )
    .unwrap();
    let spy =
        ipc::subscriber(&ipc::topic::<StateMsg>(&node, &run, igc::msg::service::STATE).unwrap())
            .unwrap();
    let other_ca = pki.join("other/intruder");
    // The one with a certificate of another CA poses as the run itself (its setpoints go to
    // the run's key); the one without any certificate only tries to read the run's states.
    let mut with_wrong_cert = intruder(
        &ns_g,
        &out.join("intruder-cert"),
        (&run, &run),
        &endpoint,
        Some(&other_ca),
    );
    let plain = format!("{run}plain");
    let mut without_cert = intruder(
        &ns_g,
        &out.join("intruder-plain"),
        (&plain, &run),
        &endpoint,
        None,
    );
    let sc = scenario();
    let args = |part: &'static str, dir: &Path| {
        [
            "--part",
            part,
            "--duration",
            "10",
            "--zenoh",
            endpoint.as_str(),
            "--run-id",
            run.as_str(),
            "--tls",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([dir.display().to_string()])
        .collect::<Vec<String>>()
    };
    let (va, ga) = (
        args("vehicle", &pki.join("vehicle")),
        args("ground", &pki.join("ground")),
    );
    let mut vehicle = Host::launch(Some(&ns_v), &sc, &out.join("vehicle"), &strs(&va));
    let mut ground = Host::launch(Some(&ns_g), &sc, &out.join("ground"), &strs(&ga));
    // While they fly: the vehicle listens on its one endpoint only, and the intruders feed
    // setpoints that must never reach it.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut listening = String::new();
    let mut fed = 0u64;
    while ground_time(&out.join("ground")) < 5.0 {
        assert!(Instant::now() < deadline, "{}", ground.stderr());
        let mut sp = SetpointMsg::default();
        sp.header.seq = fed;
        ipc::send(&feed, sp).unwrap();
        fed += 1;
        if listening.is_empty() && ground_time(&out.join("ground")) > 1.0 {
            listening = ip_output(&["netns", "exec", &ns_v.name, "ss", "-Hltn"]);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let (v, g) = (
        vehicle.wait(Duration::from_secs(60)),
        ground.wait(Duration::from_secs(60)),
    );
    let both = format!(
        "--- vehicle:\n{}\n--- ground:\n{}",
        vehicle.stderr(),
        ground.stderr()
    );
    assert_eq!((v, g), (0, 0), "{both}");
    let sockets: Vec<&str> = listening.lines().collect();
    assert!(
        sockets.len() == 1 && sockets[0].contains(&format!("{vehicle_ip}:7447")),
        "the vehicle listens only on its endpoint: {listening}"
    );
    // No foreign setpoint entered the set: the vehicle took no more setpoints than the ground
    // sent (the intruders fed thousands). Not asserted: that the log is igc sim's. Each refused
    // handshake makes Zenoh 1.10 drop and re-make the parts' own link (about 40 ms; seen with
    // both intruders, never without them), which a lockstep set rides out by its watchdogs:
    // the README says so.
    let gv = json(&out.join("vehicle/zenoh.json"));
    let gg = json(&out.join("ground/zenoh.json"));
    let (taken, sent) = (
        count(topic_report(&gv, "setpoint"), "published"),
        count(topic_report(&gg, "setpoint"), "sent"),
    );
    assert!(taken <= sent && sent >= 900, "{gv}\n{gg}");
    let log = std::fs::read_to_string(out.join("ground/log.csv")).unwrap();
    assert!(log.lines().count() > 900, "{both}");
    // The intruders fed hundreds of setpoints and got no state.
    assert!(fed > 100, "{fed}");
    assert!(
        ipc::next(&spy).unwrap().is_none(),
        "a state reached the intruders"
    );
    for g in [&mut with_wrong_cert, &mut without_cert] {
        g.assert_alive();
    }
    for (name, g) in [
        ("wrong certificate", with_wrong_cert),
        ("no certificate", without_cert),
    ] {
        let report = g.stop();
        let state = topic_report(&report, "state");
        assert_eq!(count(state, "received"), 0, "{name}: {report}");
    }
}

/// The plant time of the first `zenoh: link to the <other> part lost at plant time T s` line.
fn lost_at(stderr: &str, other: &str) -> Option<f64> {
    let head = format!("zenoh: link to the {other} part lost at plant time ");
    stderr
        .lines()
        .find_map(|l| l.strip_prefix(&head))
        .and_then(|rest| rest.trim_end_matches(" s").parse().ok())
}

#[test]
fn a_long_outage_is_named_by_the_vehicle_within_two_leases_while_it_lasts() {
    // Down for 6 s: far longer than the vehicle's socket buffer holds of its states and
    // commands. A transport that writes under the link's lock without a time limit (Zenoh's
    // low-latency one) named such an outage only once the cable was back; the gateway's own
    // closes a blocked link after a lease, so the loss is named while the cable is still down.
    let _serial = serial();
    let cut = flight_with_a_cable_cut(14, "split-long-outage", "10", Duration::from_secs(6));
    let CutFlight {
        out,
        mut vehicle,
        mut ground,
        t_down,
        ..
    } = cut;
    let v = vehicle.wait(Duration::from_secs(60));
    // The ground gives up after --input-timeout (5 s) without the vehicle: its exit is not
    // what is judged here.
    ground.wait(Duration::from_secs(60));
    let (tv, tg) = (vehicle.stderr(), ground.stderr());
    let both = format!("--- vehicle:\n{tv}\n--- ground:\n{tg}");
    assert_eq!(v, 0, "{both}");
    // The lease is 1 s in real time, and a blocked link is closed after another.
    let named = lost_at(&tv, "ground").unwrap_or_else(|| panic!("no loss named:\n{both}"));
    eprintln!("cable down at plant time {t_down:.3} s, the vehicle named the loss at {named:.3} s");
    assert!(
        named > t_down && named < t_down + 2.5,
        "down at {t_down:.3} s, named at {named:.3} s (the cable was down for 6 s):\n{both}"
    );
    let gv = json(&out.join("vehicle/zenoh.json"));
    assert!(count(&gv["link"], "lost") >= 1, "{gv}");
}

fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn a_real_time_flight_split_across_two_hosts_meets_the_core_tracking_figures() {
    let _serial = serial();
    let (ns_v, ns_g, endpoint) = two_hosts(13);
    let out = out_dir("split-realtime");
    let run = format!("rt{}", std::process::id());
    // The whole paper-simulink flight (100 s): its judged windows are the 10 s before the
    // disturbance at 50 s and before the end.
    let args = |part: &'static str| realtime_part(part, &endpoint, &run, None);
    let sc = scenario();
    let mut vehicle = Host::launch(Some(&ns_v), &sc, &out.join("vehicle"), &args("vehicle"));
    let mut ground = Host::launch(Some(&ns_g), &sc, &out.join("ground"), &args("ground"));
    let (v, g) = (
        vehicle.wait(Duration::from_secs(200)),
        ground.wait(Duration::from_secs(200)),
    );
    let both = format!(
        "--- vehicle:\n{}\n--- ground:\n{}",
        vehicle.stderr(),
        ground.stderr()
    );
    assert_eq!((v, g), (0, 0), "{both}");
    // The figures the in-process experiment is held to (core/tests/paper_experiments.rs), with
    // the outer loop on the other host: |D| within a millimetre, the speed within 1 % of v_r,
    // the integral states within 5 % of Theorems 1-2.
    let summary = json(&out.join("ground/summary.json"));
    let windows = summary["windows"].as_array().unwrap();
    assert_eq!(windows.len(), 2, "{summary}");
    for w in windows {
        let get = |k: &str| w[k].as_f64().unwrap_or_else(|| panic!("no {k} in {w}"));
        eprintln!(
            "judged window: max |D| {:.2e} m, speed error {:.2e}, z_vI {:.2e}, z_wI {:.2e}",
            get("max_dist"),
            get("max_speed_error"),
            get("z_vi_settled_error"),
            get("z_wi_settled_error")
        );
        assert!(get("max_dist") <= 1e-3, "{w}\n{both}");
        assert!(get("max_speed_error") <= 0.01, "{w}\n{both}");
        assert!(get("z_vi_settled_error") <= 0.05, "{w}");
        assert!(get("z_wi_settled_error") <= 0.05, "{w}");
    }
}
