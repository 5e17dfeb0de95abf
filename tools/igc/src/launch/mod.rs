//! `igc launch`: checks its arguments, takes the output directory and the run id (one run
//! each at a time), starts the process set for a scenario, waits until every port is
//! connected, starts the clock, shows a status line, supervises the set (deaths, hangs, the
//! restart policy), stops everything cleanly at the end or on Ctrl-C/SIGTERM, checks that
//! nothing of the run is left in iceoryx2, and writes the summary and figures from the
//! recorder's log.

mod account;
mod check;
mod child;
mod hang;
mod interrupt;
pub mod outdir;
mod ports;
mod report;
mod set;
mod spawn;
mod supervise;

use igc::scenario::{Scenario, StateFilterKind};
use igc_mavlink::signing;
use igc_runtime::args::Clock;
use igc_runtime::ipc::{self, process, wake, Res};
use igc_runtime::part::{Part, GATEWAY};
use interrupt::Interrupt;
use outdir::OutDir;
use ports::Ports;
use set::{Early, Set};
use spawn::Spawner;
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime};
use supervise::{End, Supervisor};

pub struct LaunchArgs {
    pub scenario: PathBuf,
    pub clock: Clock,
    pub duration: Option<f64>,
    pub out: PathBuf,
    pub run_id: Option<String>,
    /// `process=cpu` pins; default in lockstep: control processes on cpu 0, recorder on cpu 1.
    pub pins: Vec<(String, usize)>,
    /// No default pins: every process may run on every cpu of the launcher's mask (lockstep
    /// hops then spin where two cores allow it, `igc_runtime::executor::SpinPolicy`).
    pub no_pin: bool,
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
    /// The recorder's live view at this `HOST:PORT` (`igc-recorder --foxglove`); off when `None`.
    pub foxglove: Option<String>,
    /// One part of a split set (`--part`, `--zenoh`); the whole set on this host when `None`.
    pub split: Option<Split>,
}

/// One part of a set split across two hosts, joined by a Zenoh gateway on each.
#[derive(Debug, Clone)]
pub struct Split {
    pub part: Part,
    /// The link's Zenoh endpoint: the vehicle's gateway listens on it, the ground's connects.
    pub endpoint: String,
    /// How long to wait for the other part before the start.
    pub wait: Duration,
    /// Join the running other part again (a ground part after its loss): no start handshake,
    /// the outputs in `--out` of the same run kept and appended to.
    pub join: bool,
    /// Mutual TLS: the directory with `ca.pem`, `cert.pem` and `key.pem`.
    pub tls: Option<PathBuf>,
}

impl LaunchArgs {
    /// A ground part joining a running vehicle part.
    pub fn joins(&self) -> bool {
        self.split.as_ref().is_some_and(|s| s.join)
    }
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

/// Runs the set; the launcher's exit code (0, 1 on a failure, 128 + the signal when
/// interrupted).
pub fn run(a: LaunchArgs) -> Res<i32> {
    // First: a Ctrl-C from here on stops the set (or what of it exists) and says so. Before this
    // line the default action ends the launcher, which has started nothing yet.
    let interrupt = Interrupt::install()?;
    check::arguments(&a)?;
    ipc::init_logging();
    // Read once: the copy every process reads is these bytes, whatever happens to the file.
    let text = std::fs::read_to_string(&a.scenario)
        .map_err(|e| format!("{}: cannot read: {e}", a.scenario.display()))?;
    let sc = scenario(&a, &text)?;
    let sensed = sensed(&a, &sc);
    let signing_key = signing_key(&a, &sc)?;
    let run = a.run_id.clone().unwrap_or_else(check::default_run_id);
    let mut out = OutDir::lock(&a.out, outdir::launch_outputs(), &text)?;
    let launched_at = SystemTime::now() - Duration::from_secs(1);
    let members = names(&a, sensed);
    let ports = Ports::open(&run, a.split.as_ref().map(|s| s.part), &members, sensed)?;
    // Only once the run id is this launch's: a refused launch removes nothing.
    if a.joins() {
        out.rejoin(&run)?;
    } else {
        out.claim(&run)?;
    }
    let scenario_copy = out.keep_scenario(&text)?;
    let spawner = Spawner::new(&a, &run, &scenario_copy, signing_key.as_deref(), sensed)?;
    let mut set = Set::spawn(&spawner, &ports, &members)?;
    igc::say!(
        "launch: run {run}, {} clock, processes {}",
        clock_name(a.clock),
        set.pids()
    );
    if let Some(code) = start(&mut set, &ports, &interrupt, a.split.as_ref(), &run)? {
        return Ok(code);
    }
    let shm = report::shared_memory_since(launched_at);
    let started = Instant::now();
    let mut supervisor = Supervisor::new(set, &spawner, &ports, &sc, &a.out, &interrupt);
    let end = supervisor.supervise();
    let (set, mut failures, hangs) = supervisor.finish(end);
    let wall = started.elapsed().as_secs_f64();
    drop(ports);
    failures.extend(left_behind(&run)?);
    // What ran, from the log: an interrupted or cut-short run ends before the scenario does.
    let log = report::read_log(&a.out);
    let simulated = match &a.split {
        Some(Split {
            part: Part::Vehicle,
            ..
        }) => report::gateway_time(&a.out),
        _ => report::simulated(&log, &a.out),
    };
    report::processes(simulated, wall, set.all_procs());
    report::shared_memory(
        shm,
        4 + usize::from(sensed.estimator) + usize::from(sensed.truth),
    );
    report_results(&a, &sc, &log, wall, &mut failures);
    failures.extend(report::lost_flight(&a.out, sc.failsafe.on_lost_flight));
    if !matches!(end, End::Interrupted(_)) {
        failures.extend(report::early_end(simulated, &sc));
    }
    for line in account::hang_lines(&hangs) {
        igc::say!("{line}");
    }
    let launch_account = account::to_json(
        &run,
        clock_name(a.clock),
        end,
        sc.failsafe.hang_ms,
        &set,
        &hangs,
        &failures,
    );
    if let Err(e) = account::write(&a.out, &launch_account) {
        failures.push(e);
    }
    for f in &failures {
        igc::say!("launch: FAILED: {f}");
    }
    Ok(match end {
        End::Interrupted(signal) => signal.exit_code(),
        _ if failures.is_empty() => 0,
        _ => 1,
    })
}

/// The ground station's signing key file, resolved and checked before anything starts: it is
/// named relative to the scenario given, and the processes read a copy of the scenario
/// elsewhere (handed to igc-gcs). `None` without `--telemetry` or without a key.
fn signing_key(a: &LaunchArgs, sc: &Scenario) -> Res<Option<std::path::PathBuf>> {
    Ok(
        match (
            &a.telemetry,
            signing::key_file(&a.scenario, sc.gcs.signing_key.as_deref()),
        ) {
            (Some(_), Some(path)) => {
                signing::Key::from_file(&path)?;
                Some(std::path::absolute(&path)?)
            }
            _ => None,
        },
    )
}

/// The failure to report when iceoryx2 resources of `run` outlive the set.
fn left_behind(run: &str) -> Res<Option<String>> {
    let leftovers = ports::leftovers(run)?;
    Ok((!leftovers.is_empty()).then(|| {
        let left = leftovers.join(", ");
        format!("iceoryx2 resources of run {run} left behind: {left}")
    }))
}

/// How the set flies on `igc-estimator` (with `[sensors]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sensed {
    /// The estimator is a process of the set: the plant's slot publishes what the sensors
    /// read (`igc/sensors`), the estimator the states.
    pub estimator: bool,
    /// The plant's slot publishes its states as the truth (`igc/truth`: the set's own plant's,
    /// or a peer's state messages with `hil.state_is_truth`), which the recorder logs beside
    /// the estimate.
    pub truth: bool,
}

/// How the set flies on its estimator: the set's own plant with `[sensors]`, or the bridge
/// with `hil.state_filter = "estimator"` (the scenario's rules: [`scenario`]).
fn sensed(a: &LaunchArgs, sc: &Scenario) -> Sensed {
    let bridge = a.plant == PlantKind::Hil;
    let estimator =
        sc.sensors.is_some() && (!bridge || sc.hil.state_filter == StateFilterKind::Estimator);
    Sensed {
        estimator,
        truth: estimator && (!bridge || sc.hil.state_is_truth),
    }
}

/// The scenario from `text` (read from `a.scenario`), with `--duration` (checked already).
fn scenario(a: &LaunchArgs, text: &str) -> Res<Scenario> {
    let mut sc = Scenario::from_str_at(text, &a.scenario)?;
    let file = a.scenario.display();
    // Over the bridge, `[sensors]` are the peer's, and only its estimator reads them.
    let bridge = a.plant == PlantKind::Hil;
    if sc.sensors.is_some() && bridge && sc.hil.state_filter != StateFilterKind::Estimator {
        return Err(format!(
            "{file}: [sensors] over the bridge describe the peer's sensors, which only \
             hil.state_filter = \"estimator\" (the default with [sensors]) reads: drop \
             hil.state_filter, or drop [sensors] to fly the peer's state"
        )
        .into());
    }
    if let (true, Some(spec)) = (bridge, &sc.sensors) {
        let imu_hz = igc::sensors::SensorParams::from_spec(spec).imu.rate_hz;
        let plant_hz = 1.0 / sc.rates.plant_dt();
        if (imu_hz - plant_hz).abs() > 1e-9 * plant_hz {
            return Err(format!(
                "{file}: sensors.imu.rate_hz = {imu_hz} over the bridge: the peer's HIL_SENSOR \
                 steps the set once a plant step, so it must be rates.plant_hz = {plant_hz}"
            )
            .into());
        }
    }
    if sc.sensors.is_some() && a.split.is_some() {
        return Err(format!(
            "{file}: [sensors] with --part: a split set does not place igc-estimator in a part, \
             nor carry the plant's truth (igc/truth) between its parts, yet: fly it on one \
             host, or without [sensors]"
        )
        .into());
    }
    if let Some(d) = a.duration {
        sc.duration = d;
    }
    Ok(sc)
}

/// The processes to start, in order: the five, and the estimator when the set flies on it, or
/// a part's own and its gateway; telemetry when asked for.
pub fn names(a: &LaunchArgs, sensed: Sensed) -> Vec<&'static str> {
    let mut names = match &a.split {
        None => process::of_set(sensed.estimator),
        Some(s) => {
            let mut v = s.part.processes().to_vec();
            v.push(GATEWAY);
            v
        }
    };
    if a.telemetry.is_some() {
        names.push(GCS);
    }
    names
}

/// Every port connected (in a part: the other part's too, as its gateway tells), then START:
/// no sample is lost at the start. `Some(code)`: the set was stopped before (interrupted).
fn start(
    set: &mut Set,
    ports: &Ports,
    interrupt: &Interrupt,
    split: Option<&Split>,
    run: &str,
) -> Res<Option<i32>> {
    let awaited = set.await_ports(ports, interrupt).and_then(|t| match split {
        None => Ok(t),
        // Its processes do not wait for START: the other part is running.
        Some(s) if s.join => Ok(t),
        Some(s) => {
            igc::say!(
                "launch: the {} part is connected; waiting for the {} part of run {run} at {} (up to {:.0} s)",
                s.part,
                s.part.other(),
                s.endpoint,
                s.wait.as_secs_f64()
            );
            set.await_other_part(ports, interrupt, s, run).map(|u| t + u)
        }
    });
    let connected_after = match awaited {
        Ok(t) => t,
        Err(early) => {
            set.stop(&ports.waker);
            return match early {
                Early::Interrupted(signal) => {
                    igc::say!("launch: interrupted by {} before the start", signal.name());
                    Ok(Some(signal.exit_code()))
                }
                Early::Failed(e) => Err(e),
            };
        }
    };
    igc::say!(
        "launch: all ports connected after {:.0} ms; starting the clock",
        connected_after.as_secs_f64() * 1e3
    );
    set.started(ipc::monotonic_ns());
    if let Err(e) = ports.waker.wake_all(wake::START) {
        set.stop(&ports.waker);
        return Err(e);
    }
    Ok(None)
}

/// The summary, figures and the recorder's, failsafes' and latencies' reports; what could
/// not be made is a failure.
fn report_results(
    a: &LaunchArgs,
    sc: &Scenario,
    log: &report::Log,
    wall: f64,
    failures: &mut Vec<String>,
) {
    if let Err(why) = report::results(&a.out, &a.scenario, sc, log, wall, a.plots) {
        failures.push(why);
    }
    for line in report::recorder(&a.out)
        .into_iter()
        .chain(report::failsafe(&a.out))
    {
        igc::say!("{line}");
    }
    if a.clock == Clock::Realtime {
        match report::latency_table(&a.out) {
            Ok(table) => igc::say_part!("{table}"),
            Err(e) => failures.push(format!("latency histograms: {e}")),
        }
    }
}

fn clock_name(c: Clock) -> &'static str {
    match c {
        Clock::Lockstep => "lockstep",
        Clock::Realtime => "real-time",
    }
}
