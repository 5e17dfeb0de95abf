//! `igc launch`: starts the process set for a scenario, waits until every port is connected,
//! starts the clock, shows a status line, stops everything cleanly at the end or on
//! Ctrl-C/SIGTERM, checks that nothing of the run is left in iceoryx2, and writes the summary
//! and figures from the recorder's log.

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use igc::log::read_csv;
use igc::metrics::{default_windows, summarize};
use igc::msg::{service, ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc::scenario::{ExitPolicy, Scenario};
use igc_runtime::args::Clock;
use igc_runtime::ipc::{self, process, topology, wake, Waker};
use std::error::Error;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub struct LaunchArgs {
    pub scenario: PathBuf,
    pub clock: Clock,
    pub duration: Option<f64>,
    pub out: PathBuf,
    pub run_id: Option<String>,
    /// `process=cpu` pins; default in lockstep: control processes on cpu 0, recorder on cpu 1.
    pub pins: Vec<(String, usize)>,
    pub input_timeout: f64,
    pub plots: bool,
    /// Real time: run the loops at SCHED_FIFO priorities.
    pub rt: bool,
    /// What fills the plant slot: the simulated plant or the MAVLink bridge.
    pub plant: PlantKind,
    /// The bridge's MAVLink link (`igc-hil --link`; its default when `None`).
    pub link: Option<String>,
    /// Ground-station telemetry to this MAVLink address (`igc-gcs --to`); off when `None`.
    pub telemetry: Option<String>,
}

/// The binary in the plant slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlantKind {
    /// `igc-plant`, the simulated vehicle.
    Sim,
    /// `igc-hil`, the MAVLink bridge to an external simulator or a vehicle.
    Hil,
}

/// The telemetry process (not one of the set's five: nothing waits for it).
pub const GCS: &str = "gcs";

/// SCHED_FIFO priorities in real time: the inner loop highest, then plant, outer, guidance;
/// the recorder is not real-time.
fn rt_priority(name: &str) -> u8 {
    match name {
        process::INNER => 80,
        process::PLANT => 70,
        process::OUTER => 60,
        process::GUIDANCE => 50,
        _ => 0,
    }
}

struct Proc {
    name: &'static str,
    child: Child,
    status: Option<ExitStatus>,
    /// Peak resident set size, KiB (from the kernel when the child is reaped).
    peak_rss_kib: Option<i64>,
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown".into(),
    }
}

fn default_pin(clock: Clock, name: &str) -> Option<usize> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        return None;
    }
    match clock {
        // Lockstep partners alternate strictly: one core saves the cross-core wake-up (~45 us
        // here against ~7 us on one core). The recorder drains on the other core.
        Clock::Lockstep => Some(if name == process::RECORDER { 1 } else { 0 }),
        // Real time: plant and inner share a core, guidance and outer the other.
        Clock::Realtime => Some(match name {
            process::PLANT | process::INNER => 0,
            _ => 1,
        }),
    }
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on the pid of a child we spawned and have not reaped.
    unsafe {
        libc::kill(pid as libc::pid_t, sig);
    }
}

pub fn run(a: LaunchArgs) -> Result<i32, Box<dyn Error>> {
    if a.link.is_some() && a.plant != PlantKind::Hil {
        return Err("--link needs --plant hil".into());
    }
    ipc::init_logging();
    let mut sc = Scenario::from_file(&a.scenario)?;
    if let Some(d) = a.duration {
        sc.duration = d;
    }
    let run = a
        .run_id
        .clone()
        .unwrap_or_else(|| format!("r{}", std::process::id()));
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let _ = std::fs::remove_file(a.out.join("status.json"));
    let _ = std::fs::remove_dir_all(a.out.join("latency"));
    let _ = std::fs::remove_file(a.out.join("latency.json"));
    let _ = std::fs::remove_dir_all(a.out.join("failsafe"));
    let launched_at = std::time::SystemTime::now() - Duration::from_secs(1);
    let bin_dir = std::env::current_exe()?
        .parent()
        .ok_or("cannot locate the process binaries")?
        .to_path_buf();

    let stop_requested = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop_requested.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop_requested.clone())?;

    // The launcher's node exists before the children so it sees every port they open.
    // The launcher handles SIGINT/SIGTERM itself (above): iceoryx2 must not take them over.
    // What a set killed with `kill -9` left behind (this run id's or another's) goes first.
    remove_dead_nodes();
    let node = ipc::node_without_signal_handling(&run, "launch")?;
    let topics = (
        ipc::topic::<StateMsg>(&node, &run, service::STATE)?,
        ipc::topic::<FieldMsg>(&node, &run, service::FIELD)?,
        ipc::topic::<SetpointMsg>(&node, &run, service::SETPOINT)?,
        ipc::topic::<ActuatorMsg>(&node, &run, service::ACTUATOR)?,
    );
    let waker = Waker::new(&node, &run, &process::ALL)?;
    let wake_services: Vec<_> = process::ALL
        .iter()
        .map(|p| ipc::wake_service(&node, &run, p))
        .collect::<Result<_, _>>()?;

    let mut procs: Vec<Proc> = Vec::new();
    for name in process::ALL {
        match spawn(name, &a, &run, &bin_dir, false) {
            Ok(child) => procs.push(Proc {
                name,
                child,
                status: None,
                peak_rss_kib: None,
            }),
            Err(e) => {
                stop_all(&mut procs, &waker);
                return Err(e);
            }
        }
    }
    if a.telemetry.is_some() {
        match spawn(GCS, &a, &run, &bin_dir, false) {
            Ok(child) => procs.push(Proc {
                name: GCS,
                child,
                status: None,
                peak_rss_kib: None,
            }),
            Err(e) => {
                stop_all(&mut procs, &waker);
                return Err(e);
            }
        }
    }
    let pids: Vec<String> = procs
        .iter()
        .map(|p| format!("{}={}", p.name, p.child.id()))
        .collect();
    igc::say!(
        "launch: run {run}, {} clock, processes {}",
        clock_name(a.clock),
        pids.join(" ")
    );

    // Every port connected before the clock starts: no sample is lost at the start.
    let expected = |topic: &str| {
        topology::SUBSCRIBERS
            .iter()
            .find(|(t, _)| *t == topic)
            .map_or(0, |(_, s)| s.len())
    };
    let connected = || {
        let dc = [
            (
                topics.0.dynamic_config().number_of_publishers(),
                topics.0.dynamic_config().number_of_subscribers(),
                service::STATE,
            ),
            (
                topics.1.dynamic_config().number_of_publishers(),
                topics.1.dynamic_config().number_of_subscribers(),
                service::FIELD,
            ),
            (
                topics.2.dynamic_config().number_of_publishers(),
                topics.2.dynamic_config().number_of_subscribers(),
                service::SETPOINT,
            ),
            (
                topics.3.dynamic_config().number_of_publishers(),
                topics.3.dynamic_config().number_of_subscribers(),
                service::ACTUATOR,
            ),
        ];
        dc.iter().all(|(p, s, t)| *p >= 1 && *s >= expected(t))
            && wake_services
                .iter()
                .all(|w| w.dynamic_config().number_of_listeners() >= 1)
    };
    let t_connect = Instant::now();
    while !connected() {
        if let Some(failed) = reap(&mut procs) {
            stop_all(&mut procs, &waker);
            return Err(format!("{failed} before the start").into());
        }
        if stop_requested.load(Ordering::Relaxed) {
            stop_all(&mut procs, &waker);
            return Ok(130);
        }
        if t_connect.elapsed() > Duration::from_secs(30) {
            stop_all(&mut procs, &waker);
            return Err("processes did not connect within 30 s".into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    igc::say!(
        "launch: all ports connected after {:.0} ms; starting the clock",
        t_connect.elapsed().as_secs_f64() * 1e3
    );
    let shm = shared_memory_since(launched_at);
    let started = Instant::now();
    waker.wake_all(wake::START)?;

    let tty = std::io::stderr().is_terminal();
    let mut last_print = Instant::now();
    let mut failures: Vec<String> = Vec::new();
    let mut interrupted = false;
    let mut gone: Vec<Proc> = Vec::new();
    let mut restarts: Vec<(&str, u32)> = Vec::new();
    // Dead processes waiting for their restart: (index in `procs`, when).
    let mut pending: Vec<(usize, Instant)> = Vec::new();
    let mut handled: Vec<u32> = Vec::new();
    let mut run_over = false;
    let mut last_stop = Instant::now();
    let restart_delay = Duration::from_secs_f64(sc.failsafe.restart_delay_ms * 1e-3);
    'run: loop {
        // A dead child is seen within one 10 ms poll. The restart policy decides.
        let _ = reap(&mut procs);
        for (i, p) in procs.iter().enumerate() {
            let Some(status) = p.status else { continue };
            if status.success() || handled.contains(&p.child.id()) {
                continue;
            }
            handled.push(p.child.id());
            // Its node's stale iceoryx2 resources go at once (iceoryx2's own dead-node
            // cleanup): publishers stop waiting on its queues, and a restart opens clean services.
            remove_dead_nodes();
            let name = p.name;
            let n = restarts.iter().find(|(r, _)| *r == name).map_or(0, |r| r.1);
            igc::say!(
                "launch: {name} (pid {}) died: {}",
                p.child.id(),
                describe(&status)
            );
            let why = format!(
                "{name} (pid {}) failed: {}",
                p.child.id(),
                describe(&status)
            );
            if name == GCS {
                // Telemetry is not part of the flight: its loss is reported, not acted on.
                continue;
            }
            if run_over {
                // The plant has ended the run: nothing to restart for.
                continue;
            }
            if sc.failsafe.on_process_exit != ExitPolicy::Restart || name == process::PLANT {
                failures.push(why);
                break 'run;
            }
            if n >= sc.failsafe.restart_limit {
                failures.push(format!(
                    "{why}; restart limit {} reached",
                    sc.failsafe.restart_limit
                ));
                break 'run;
            }
            pending.push((i, Instant::now() + restart_delay));
        }
        let due: Vec<usize> = pending
            .iter()
            .filter(|(_, at)| Instant::now() >= *at)
            .map(|(i, _)| *i)
            .collect();
        pending.retain(|(_, at)| Instant::now() < *at);
        for i in due {
            let name = procs[i].name;
            let n = restarts.iter().find(|(r, _)| *r == name).map_or(0, |r| r.1);
            remove_dead_nodes();
            match spawn(name, &a, &run, &bin_dir, true) {
                Ok(child) => {
                    igc::say!(
                        "launch: restarted {name} as pid {} (restart {} of {})",
                        child.id(),
                        n + 1,
                        sc.failsafe.restart_limit
                    );
                    let new = Proc {
                        name,
                        child,
                        status: None,
                        peak_rss_kib: None,
                    };
                    gone.push(std::mem::replace(&mut procs[i], new));
                    match restarts.iter_mut().find(|(r, _)| *r == name) {
                        Some(r) => r.1 += 1,
                        None => restarts.push((name, 1)),
                    }
                }
                Err(e) => {
                    failures.push(format!("{name} restart failed: {e}"));
                    break 'run;
                }
            }
        }
        // The plant ended the run (its STOP went out then): nothing is restarted any more, and
        // a process restarted since has not seen that STOP, so it is raised again every 100 ms
        // (a process just started may not be listening yet) until the set has exited.
        if procs
            .iter()
            .any(|p| p.name == process::PLANT && p.status.is_some_and(|s| s.success()))
        {
            run_over = true;
            pending.clear();
            if !gone.is_empty() && last_stop.elapsed() >= Duration::from_millis(100) {
                let _ = waker.wake_all(wake::STOP);
                last_stop = Instant::now();
            }
        }
        if !pending.is_empty() {
            std::thread::sleep(Duration::from_millis(2));
            continue;
        }
        if procs.iter().all(|p| p.status.is_some()) {
            break;
        }
        if stop_requested.load(Ordering::Relaxed) {
            interrupted = true;
            igc::say!("\nlaunch: interrupted, stopping the set");
            break;
        }
        if last_print.elapsed() >= Duration::from_millis(if tty { 200 } else { 5000 }) {
            last_print = Instant::now();
            let line = status_line(&a.out, &sc, started.elapsed().as_secs_f64());
            if tty {
                igc::say_part!("\r{line}\x1b[K");
            } else {
                igc::say!("{line}");
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    if tty {
        igc::say!();
    }
    // Failure or interruption: stop the rest; a clean end: give them a moment to exit.
    let clean_end = failures.is_empty() && !interrupted;
    if !clean_end {
        stop_all(&mut procs, &waker);
    } else {
        let t = Instant::now();
        while procs.iter().any(|p| p.status.is_none()) && t.elapsed() < Duration::from_secs(10) {
            if let Some(failed) = reap(&mut procs) {
                failures.push(failed);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        stop_all(&mut procs, &waker);
    }
    for p in &procs {
        if let Some(s) = &p.status {
            if !s.success() && !failures.iter().any(|f| f.starts_with(p.name)) && !interrupted {
                failures.push(format!("{} failed ({})", p.name, describe(s)));
            }
        }
    }
    let wall = started.elapsed().as_secs_f64();
    drop(waker);
    drop(wake_services);
    drop(topics);
    drop(node);
    let leftovers = cleanup(&run)?;

    igc::say!(
        "launch: {:.1} s simulated in {:.2} s wall ({:.1}x real time)",
        sc.duration,
        wall,
        sc.duration / wall
    );
    for p in gone.iter().chain(&procs) {
        igc::say!(
            "  {:<9} pid {:<7} {:<16} peak RSS {}",
            p.name,
            p.child.id(),
            p.status.as_ref().map_or("not reaped".into(), describe),
            p.peak_rss_kib
                .map_or("-".into(), |k| format!("{:.1} MiB", k as f64 / 1024.0))
        );
    }
    igc::say!(
        "  shared memory of the run: {:.1} MiB in {} segments (queues of {} samples on 4 topics, plus the wake services)",
        shm.1 as f64 / (1024.0 * 1024.0),
        shm.0,
        ipc::QUEUE_DEPTH
    );
    if !leftovers.is_empty() {
        failures.push(format!(
            "iceoryx2 resources of run {run} left behind: {}",
            leftovers.join(", ")
        ));
    }
    // Results: summary and figures from the recorder's log, whatever happened.
    let log_path = a.out.join("log.csv");
    if log_path.exists() {
        match read_csv(&log_path) {
            Ok(rows) if !rows.is_empty() => {
                let name = a
                    .scenario
                    .file_stem()
                    .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
                let mut summary = summarize(&name, &sc, &rows, &default_windows(&sc));
                summary.wall_time_s = Some(wall);
                std::fs::write(
                    a.out.join("summary.json"),
                    serde_json::to_string_pretty(&summary)? + "\n",
                )?;
                if a.plots {
                    let scene = crate::scene(&sc, &name)?;
                    crate::plots::write_figures(&a.out, &rows, &scene)?;
                }
                igc::say!(
                    "launch: {} rows; final |D| = {:.4} m; results in {}",
                    rows.len(),
                    summary.final_dist,
                    a.out.display()
                );
            }
            Ok(_) => igc::say!("launch: the log is empty"),
            Err(e) => failures.push(format!("log.csv unreadable: {e}")),
        }
    }
    if let Ok(text) = std::fs::read_to_string(a.out.join("recorder.json")) {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
            if let Some(topics) = v["topics"].as_object() {
                for (t, c) in topics {
                    igc::say!(
                        "  {:<16} {:>8} samples, {} missing, {} duplicate/reordered",
                        t,
                        c["count"],
                        c["missing"],
                        c["duplicates_or_reordered"]
                    );
                }
            }
        }
    }
    for line in failsafe_report(&a.out) {
        igc::say!("{line}");
    }
    if a.clock == Clock::Realtime {
        match latency_table(&a.out) {
            Ok(table) => igc::say_part!("{table}"),
            Err(e) => failures.push(format!("latency histograms: {e}")),
        }
    }
    if interrupted {
        return Ok(130);
    }
    if failures.is_empty() {
        Ok(0)
    } else {
        for f in &failures {
            igc::say!("launch: FAILED: {f}");
        }
        Ok(1)
    }
}

/// Starts one process of the set (`join`: a restart, which must not wait for the start event),
/// pinned as configured.
fn spawn(
    name: &'static str,
    a: &LaunchArgs,
    run: &str,
    bin_dir: &Path,
    join: bool,
) -> Result<Child, Box<dyn Error>> {
    let bridge = name == process::PLANT && a.plant == PlantKind::Hil;
    let exe = bin_dir.join(if bridge {
        "igc-hil".to_string()
    } else {
        format!("igc-{name}")
    });
    let mut cmd = Command::new(&exe);
    match (&a.link, &a.telemetry) {
        (Some(link), _) if bridge => {
            cmd.arg("--link").arg(link);
        }
        (_, Some(to)) if name == GCS => {
            cmd.arg("--to").arg(to);
        }
        _ => {}
    }
    cmd.arg("--scenario")
        .arg(&a.scenario)
        .arg("--run")
        .arg(run)
        .arg("--clock")
        .arg(match a.clock {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        })
        .arg("--out")
        .arg(&a.out)
        .arg("--input-timeout")
        .arg(a.input_timeout.to_string());
    if let Some(d) = a.duration {
        cmd.arg("--duration").arg(d.to_string());
    }
    if a.rt && a.clock == Clock::Realtime {
        cmd.arg("--rt-priority").arg(rt_priority(name).to_string());
    }
    if join {
        cmd.arg("--join");
    }
    // A child outlives no launcher: if we die (even by SIGKILL), it gets SIGTERM.
    // SAFETY: prctl is async-signal-safe and touches only the child being set up.
    unsafe {
        use std::os::unix::process::CommandExt;
        cmd.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    let cpu = a
        .pins
        .iter()
        .find(|(p, _)| p == name)
        .map(|(_, c)| *c)
        .or_else(|| default_pin(a.clock, name));
    if let Some(cpu) = cpu {
        if let Err(e) = igc_runtime::timing::pin_to_cpu(child.id() as i32, cpu) {
            igc::say!("launch: cannot pin {name} to cpu {cpu}: {e}");
        }
    }
    Ok(child)
}

fn clock_name(c: Clock) -> &'static str {
    match c {
        Clock::Lockstep => "lockstep",
        Clock::Realtime => "real-time",
    }
}

/// Collects exited children; the first one that failed, described.
fn reap(procs: &mut [Proc]) -> Option<String> {
    let mut failed = None;
    for p in procs.iter_mut().filter(|p| p.status.is_none()) {
        // wait4 instead of try_wait: it also gives the child's peak RSS.
        let mut raw = 0;
        // SAFETY: a zeroed rusage is valid; wait4 on our own child's pid, without blocking.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let r = unsafe {
            libc::wait4(
                p.child.id() as libc::pid_t,
                &mut raw,
                libc::WNOHANG,
                &mut usage,
            )
        };
        if r == p.child.id() as libc::pid_t {
            use std::os::unix::process::ExitStatusExt;
            let s = ExitStatus::from_raw(raw);
            if !s.success() && failed.is_none() {
                failed = Some(format!(
                    "{} (pid {}) failed: {}",
                    p.name,
                    p.child.id(),
                    describe(&s)
                ));
            }
            p.status = Some(s);
            p.peak_rss_kib = Some(usage.ru_maxrss);
        }
    }
    failed
}

/// STOP wake-up, then SIGTERM, then SIGKILL after 3 s; every child reaped, by pid.
fn stop_all(procs: &mut [Proc], waker: &Waker) {
    let _ = waker.wake_all(wake::STOP);
    let t = Instant::now();
    let mut termed = false;
    loop {
        let _ = reap(procs);
        if procs.iter().all(|p| p.status.is_some()) {
            return;
        }
        if !termed && t.elapsed() > Duration::from_millis(500) {
            for p in procs.iter().filter(|p| p.status.is_none()) {
                signal(p.child.id(), libc::SIGTERM);
            }
            termed = true;
        }
        if t.elapsed() > Duration::from_secs(3) && procs.iter().any(|p| p.status.is_none()) {
            for p in procs.iter().filter(|p| p.status.is_none()) {
                signal(p.child.id(), libc::SIGKILL);
            }
            std::thread::sleep(Duration::from_millis(50));
            let _ = reap(procs);
            continue;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn status_line(out: &Path, sc: &Scenario, wall: f64) -> String {
    let Ok(text) = std::fs::read_to_string(out.join("status.json")) else {
        return format!("wall {wall:6.1} s  waiting for the first samples");
    };
    let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
        return format!("wall {wall:6.1} s");
    };
    let t = v["t"].as_f64().unwrap_or(0.0);
    let mode = match v["mode"].as_u64() {
        Some(0) => "follow",
        Some(1) => "blend",
        Some(2) => "avoid",
        _ => "?",
    };
    let failsafe = match v["failsafe"].as_u64() {
        Some(code) if code != 0 => format!("  FAILSAFE {}", igc::failsafe::describe(code as u8)),
        _ => String::new(),
    };
    format!(
        "t {t:6.1}/{:.0} s ({:.1}x)  |D| {:.4} m  |v| {:.3} m/s  {mode:<6} obs {}  rows {}{failsafe}",
        sc.duration,
        t / wall.max(1e-9),
        v["dist"].as_f64().unwrap_or(f64::NAN),
        v["speed"].as_f64().unwrap_or(f64::NAN),
        v["obs_dist"]
            .as_f64()
            .map_or("-".into(), |d| format!("{d:.2} m")),
        v["rows"]
    )
}

/// One line per failsafe episode and per kind of rejected input, from `OUT/failsafe/*.json`.
fn failsafe_report(out: &Path) -> Vec<String> {
    let mut lines = Vec::new();
    for p in process::ALL {
        let Ok(text) = std::fs::read_to_string(out.join("failsafe").join(format!("{p}.json")))
        else {
            continue;
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            lines.push(format!("  {p:<9} failsafe/{p}.json unreadable"));
            continue;
        };
        for e in v["episodes"].as_array().into_iter().flatten() {
            let end = e["t_end"]
                .as_f64()
                .map_or("the end".to_string(), |t| format!("{t:.3} s"));
            lines.push(format!(
                "  {p:<9} failsafe {} from t = {:.3} s to {end}",
                e["cause"].as_str().unwrap_or("?"),
                e["t_start"].as_f64().unwrap_or(f64::NAN)
            ));
        }
        for (topic, n) in v["rejected"].as_object().into_iter().flatten() {
            lines.push(format!("  {p:<9} rejected {n} invalid {topic} sample(s)"));
        }
    }
    lines
}

/// Merges `OUT/latency/<process>.json` into `OUT/latency.json` and formats one table.
fn latency_table(out: &Path) -> Result<String, Box<dyn Error>> {
    let mut all = serde_json::Map::new();
    let mut text = format!(
        "  {:<9} {:<18} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7}\n",
        "process", "metric", "count", "p50 us", "p90 us", "p99 us", "p99.9 us", "max us", "misses"
    );
    for p in process::ALL {
        let path = out.join("latency").join(format!("{p}.json"));
        let Ok(body) = std::fs::read_to_string(&path) else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&body)?;
        if let Some(metrics) = v.as_object() {
            for (m, s) in metrics {
                let f = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
                text += &format!(
                    "  {:<9} {:<18} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>7}\n",
                    p,
                    m,
                    s["count"],
                    f("p50_us"),
                    f("p90_us"),
                    f("p99_us"),
                    f("p999_us"),
                    f("max_us"),
                    s["misses"]
                );
            }
        }
        all.insert(p.to_string(), v);
    }
    if all.is_empty() {
        return Err("no process wrote its histograms".into());
    }
    std::fs::write(
        out.join("latency.json"),
        serde_json::to_string_pretty(&all)? + "\n",
    )?;
    Ok(text)
}

/// Segments and bytes in `/dev/shm` created since `since` (this run's iceoryx2 segments: the
/// launcher starts before its processes).
fn shared_memory_since(since: std::time::SystemTime) -> (usize, u64) {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter(|e| e.file_name().to_string_lossy().starts_with("iox2_"))
                .filter_map(|e| e.metadata().ok())
                .filter(|m| {
                    m.created()
                        .or_else(|_| m.modified())
                        .is_ok_and(|t| t >= since)
                })
                .fold((0, 0), |(n, b), m| (n + 1, b + m.len()))
        })
        .unwrap_or((0, 0))
}

/// Removes what dead nodes of this run left (iceoryx2's own cleanup) and returns what remains.
/// iceoryx2's dead-node cleanup: the resources of every dead node are removed.
fn remove_dead_nodes() {
    let config = iceoryx2::config::Config::global_config();
    let _ = Node::<ipc::Svc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}

fn cleanup(run: &str) -> Result<Vec<String>, Box<dyn Error>> {
    let config = iceoryx2::config::Config::global_config();
    let node_prefix = format!("igc-{run}-");
    let service_prefix = format!("igc/{run}/");
    let mut left = Vec::new();
    Node::<ipc::Svc>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Alive(view) => {
                if let Some(d) = view.details() {
                    if d.name().as_str().starts_with(&node_prefix) {
                        left.push(format!("node {}", d.name().as_str()));
                    }
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })?;
    ipc::Svc::list(config, |s| {
        let name = s.static_details.name().as_str();
        if name.starts_with(&service_prefix) {
            left.push(format!("service {name}"));
        }
        CallbackProgression::Continue
    })?;
    Ok(left)
}
