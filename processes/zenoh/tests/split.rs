//! The process set split in two runs joined only by two gateways (loopback TCP), in lockstep:
//! vehicle (plant, inner) in run A, ground (guidance, outer, recorder) in run B. The recorder's
//! log on the ground must equal `igc sim`'s bit for bit.
//!
//! Exploratory for this slice (ignored by default): it needs the other processes' binaries,
//! built beside `igc-zenoh` (`cargo build --release --bins`), and the launcher does not yet
//! start parts, so the test raises START and STOP itself. Run with
//! `cargo test --release -p igc-zenoh --test split -- --ignored`. The second test puts each
//! gateway in its own network namespace, joined by a veth pair the test creates and removes.

mod common;

use common::*;
use igc_runtime::ipc::{self, process, wake, Waker};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn bin(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_igc-zenoh")).parent().unwrap();
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} is missing: build the workspace's binaries first (cargo build --release --bins)",
        p.display()
    );
    p
}

/// A process of the set, stopped by pid when dropped.
struct Proc {
    name: &'static str,
    child: Child,
    out: PathBuf,
}

impl Proc {
    fn start(name: &'static str, run: &str, out: &Path, duration: &str) -> Proc {
        std::fs::create_dir_all(out).unwrap();
        let stderr = std::fs::File::create(out.join(format!("{name}.stderr"))).unwrap();
        let sc = scenario();
        let child = Command::new(bin(&format!("igc-{name}")))
            .args(["--scenario", sc.to_str().unwrap(), "--run", run])
            .args(["--clock", "lockstep", "--duration", duration])
            .arg("--out")
            .arg(out)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .unwrap();
        Proc {
            name,
            child,
            out: out.to_path_buf(),
        }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(self.out.join(format!("{}.stderr", self.name))).unwrap_or_default()
    }

    fn wait(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            terminate(&mut self.child);
        }
    }
}

#[test]
#[ignore = "exploratory: needs every process binary built; the launcher does not start parts yet"]
fn a_split_lockstep_set_logs_what_the_in_process_sim_logs() {
    let listen = format!("tcp/127.0.0.1:{}", free_port());
    split_set_matches_sim("split", None, &listen);
}

#[test]
#[ignore = "exploratory: needs every process binary built, and root for the namespaces"]
fn a_split_lockstep_set_across_a_veth_pair_logs_what_the_in_process_sim_logs() {
    let id = std::process::id();
    let ns_a = Netns::add(&format!("igcz-sa-{id}"));
    let ns_b = Netns::add(&format!("igcz-sb-{id}"));
    let tag = format!("s{}", id % 100_000);
    veth_pair(&ns_a, &ns_b, &tag, "198.18.8.1/30", "198.18.8.2/30");
    split_set_matches_sim("split-netns", Some((&ns_a, &ns_b)), "tcp/198.18.8.1:7447");
}

/// Vehicle part in run A, ground part in run B, one gateway each (in `netns`, if given: the
/// other processes need no network), START raised by hand, the plant's STOP carried to the
/// ground by hand; the ground recorder's log against `igc sim`'s.
fn split_set_matches_sim(name: &str, netns: Option<(&Netns, &Netns)>, endpoint: &str) {
    let id = std::process::id();
    let n = name.len(); // two tests of one binary: runs apart
    let (run_a, run_b) = (format!("zsa{id}-{n}"), format!("zsb{id}-{n}"));
    let out = out_dir(name);
    let (out_a, out_b) = (out.join("vehicle"), out.join("ground"));
    // Plant time, s (`IGC_SPLIT_DURATION` for a longer look).
    let duration = std::env::var("IGC_SPLIT_DURATION").unwrap_or_else(|_| "2".into());
    let duration = duration.as_str();
    let a_args = [
        "--run",
        &run_a,
        "--from-run",
        &run_b,
        "--part",
        "vehicle",
        "--listen",
        endpoint,
    ];
    let b_args = [
        "--run",
        &run_b,
        "--from-run",
        &run_a,
        "--part",
        "ground",
        "--connect",
        endpoint,
    ];
    let mut ga = Gateway::start_in(netns.map(|n| n.0), &out_a.join("gw"), &a_args);
    let mut gb = Gateway::start_in(netns.map(|n| n.1), &out_b.join("gw"), &b_args);
    let vehicle = [process::PLANT, process::INNER];
    let ground = [process::GUIDANCE, process::OUTER, process::RECORDER];
    let mut procs: Vec<Proc> = vehicle
        .iter()
        .map(|p| Proc::start(p, &run_a, &out_a, duration))
        .chain(
            ground
                .iter()
                .map(|p| Proc::start(p, &run_b, &out_b, duration)),
        )
        .collect();
    // No launcher: give the ports and the link a moment, then START both parts.
    std::thread::sleep(Duration::from_secs(2));
    ga.assert_alive();
    gb.assert_alive();
    let node = ipc::node(&run_a, "test").unwrap();
    let node_b = ipc::node(&run_b, "test").unwrap();
    let wake_a = Waker::new(&node, &run_a, &vehicle).unwrap();
    let wake_b = Waker::new(&node_b, &run_b, &ground).unwrap();
    wake_b.wake_all(wake::START).unwrap();
    wake_a.wake_all(wake::START).unwrap();
    let started = Instant::now();
    let plant_exit = procs[0].wait(Duration::from_secs(600));
    eprintln!(
        "{name}: {duration} s of plant time in {:.2} s wall (lockstep)",
        started.elapsed().as_secs_f64()
    );
    // The plant's STOP reaches only its own run: carry it to the ground by hand.
    std::thread::sleep(Duration::from_millis(500));
    wake_b.wake_all(wake::STOP).unwrap();
    let exits: Vec<_> = procs
        .iter_mut()
        .map(|p| (p.name, p.wait(Duration::from_secs(10))))
        .collect();
    let diag = || {
        procs
            .iter()
            .map(|p| format!("--- {}:\n{}", p.name, p.stderr()))
            .collect::<Vec<_>>()
            .join("\n")
            + &format!("\n--- gw A:\n{}\n--- gw B:\n{}", ga.stderr(), gb.stderr())
    };
    assert!(
        plant_exit.is_some_and(|s| s.success()),
        "plant: {plant_exit:?}\n{}",
        diag()
    );
    for (name, e) in &exits {
        assert!(e.is_some_and(|s| s.success()), "{name}: {e:?}\n{}", diag());
    }
    let sim = out.join("sim");
    let status = Command::new(bin("igc"))
        .args(["sim", scenario().to_str().unwrap(), "--no-plots", "--quiet"])
        .args(["--duration", duration, "--out"])
        .arg(&sim)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let expected = std::fs::read(sim.join("log.csv")).unwrap();
    let got = std::fs::read(out_b.join("log.csv")).unwrap();
    assert!(got.len() > 1000, "{}", diag());
    assert!(
        got == expected,
        "the split set's log.csv differs from the in-process sim's ({} vs {} bytes)",
        got.len(),
        expected.len()
    );
}
