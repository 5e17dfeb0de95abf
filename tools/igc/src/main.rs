//! `igc`: the in-process simulation, the field probe and the benchmark of the library.
//!
//! - `igc sim SCENARIO --out DIR`: closed loop in-process; writes `log.csv`, `summary.json`, PNGs.
//! - `igc field SCENARIO --points FILE.csv`: the field at given `x,y,z,t` rows, as CSV.
//! - `igc bench SCENARIO`: step timings and the wall time of a whole run (`--lockstep`: beside
//!   the lockstep set's).
//! - `igc sweep SWEEP.toml --out DIR`: many flights with scenario keys varied, in-process on
//!   every core (`sweep/`); `igc sweep merge DIR...` joins `--shard K/N` runs.

mod bench;
mod launch;
mod rtbench;
mod writable;
use igc_tools::{plots, sweep};
use writable::write_stdout;

use clap::{Parser, Subcommand};
use igc::field::VectorField;
use igc::log::CsvLog;
use igc::metrics::{default_windows, summarize};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use nalgebra::Vector3;
use std::error::Error;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "igc",
    version,
    about = "Integrated vector-field guidance and backstepping control"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the closed loop in-process and write log.csv, summary.json and figures.
    Sim {
        scenario: PathBuf,
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Override the scenario's duration, s.
        #[arg(long)]
        duration: Option<f64>,
        /// Skip the PNG figures.
        #[arg(long)]
        no_plots: bool,
        /// No progress line.
        #[arg(long)]
        quiet: bool,
    },
    /// Evaluate the field at the points of a CSV file with rows x,y,z,t (header optional).
    Field {
        scenario: PathBuf,
        #[arg(long)]
        points: PathBuf,
    },
    /// Start the process set (plant, guidance, outer, inner, recorder) over iceoryx2.
    Launch(LaunchCli),
    /// The set in real time against cyclictest, idle and under load, with one-hop IPC baselines.
    RtBench {
        #[arg(default_value = "scenarios/paper-simulink.toml")]
        scenario: PathBuf,
        /// Seconds per condition.
        #[arg(long, default_value_t = 60)]
        duration: u64,
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
        /// Skip the run under load.
        #[arg(long)]
        idle_only: bool,
    },
    /// One hop of the stack's `state` between two processes: iceoryx2 and a Unix socket, 1 ms
    /// and 200 us, receiver spinning and woken; latency quantiles and peak RSS per row.
    HopBench(rtbench::hop::HopArgs),
    /// One side of `igc hop-bench`, as its own process (spawned by it).
    #[command(hide = true)]
    HopPeer(rtbench::peer::PeerArgs),
    /// Fly many flights of a scenario with keys varied (grids, seeded random draws) on every
    /// core: DIR/flights.csv (a row per flight), DIR/sweep.json, DIR/replay/, figures.
    Sweep(sweep::SweepArgs),
    /// Time one outer step (field + Jacobian + steps 1-2), one inner step, and a whole run.
    Bench {
        scenario: PathBuf,
        /// Samples per step timing (1 to 1000000).
        #[arg(long, default_value_t = 20000, value_parser = parse_count::<{ bench::MAX_SAMPLES }>)]
        samples: usize,
        /// Whole runs to time (1 to 1000).
        #[arg(long, default_value_t = 5, value_parser = parse_count::<{ bench::MAX_RUNS }>)]
        runs: usize,
        /// Also time the lockstep set (`igc launch SCENARIO --no-plots`) `--runs` times,
        /// alternated with as many in-process runs, and print their ratio.
        #[arg(long)]
        lockstep: bool,
        /// Write the figures as JSON here too.
        #[arg(long)]
        json: Option<PathBuf>,
    },
}

/// `igc launch`'s flags.
#[derive(clap::Args)]
pub struct LaunchCli {
    pub scenario: PathBuf,
    #[arg(long, value_enum, default_value_t = igc_runtime::args::Clock::Lockstep)]
    pub clock: igc_runtime::args::Clock,
    #[arg(long)]
    pub duration: Option<f64>,
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Run id (default: derived from the launcher's pid).
    #[arg(long)]
    pub run_id: Option<String>,
    /// Pin a process to a cpu, e.g. `--pin plant=0 --pin recorder=1`.
    #[arg(long, value_parser = parse_pin)]
    pub pin: Vec<(String, usize)>,
    /// No default pins (lockstep: control processes on cpu 0, recorder on cpu 1): with two
    /// cores or more the lockstep hops then spin instead of waking each other.
    #[arg(long)]
    pub no_pin: bool,
    /// Seconds a process waits for an input before it gives up (at most 3600).
    #[arg(long, default_value_t = 5.0, value_parser = parse_input_timeout)]
    pub input_timeout: f64,
    #[arg(long)]
    pub no_plots: bool,
    /// Real time without SCHED_FIFO priorities.
    #[arg(long)]
    pub no_rt: bool,
    /// The plant slot: `sim` (igc-plant) or `hil` (igc-hil, the MAVLink bridge).
    #[arg(long, value_enum, default_value_t = launch::PlantKind::Sim)]
    pub plant: launch::PlantKind,
    /// With `--plant hil`: the MAVLink link (default tcpout:127.0.0.1:4560).
    #[arg(long)]
    pub link: Option<String>,
    /// Ground-station telemetry (igc-gcs), off by default; ADDR defaults to
    /// udpout:127.0.0.1:14550 (QGroundControl, MAVProxy).
    #[arg(long, num_args = 0..=1, default_missing_value = "udpout:127.0.0.1:14550", value_name = "ADDR")]
    pub telemetry: Option<String>,
    /// Live view: the recorder serves the channels of `run.mcap` over the Foxglove
    /// WebSocket protocol while the set flies, off by default; HOST:PORT defaults to
    /// 127.0.0.1:8765 (port 0: a free one, which the recorder prints).
    #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8765", value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// One part of a set split across two hosts: `vehicle` (plant or bridge, inner loop)
    /// or `ground` (guidance, outer loop, recorder, telemetry), each with its Zenoh gateway;
    /// needs --zenoh and the same --run-id on both parts.
    #[arg(long, value_enum, requires = "zenoh")]
    pub part: Option<igc_runtime::part::Part>,
    /// With --part: the Zenoh endpoint of the link, e.g. tcp/10.0.0.2:7447. The vehicle
    /// part listens there (only there), the ground part connects to it.
    #[arg(long, requires = "part", value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
    /// With --part: seconds to wait for the other part before giving up (1 to 3600).
    #[arg(long, default_value_t = 60.0, requires = "part", value_parser = parse_part_wait)]
    pub part_wait: f64,
    /// With --part: mutual TLS on the link, from DIR/ca.pem (the CA that signed both parts'
    /// certificates), DIR/cert.pem and DIR/key.pem (this part's; `chmod 600`); the
    /// endpoint is then tls/HOST:PORT.
    #[arg(long, requires = "part", value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// With --part ground: join the running vehicle part of --run-id again (after the ground
    /// part was lost): no start handshake, the recorder appends to the log in --out.
    #[arg(long, requires = "part")]
    pub join: bool,
}

impl LaunchCli {
    /// Checks the scenario, then runs the set; the launcher's exit code.
    fn run(self) -> Result<i32, Box<dyn std::error::Error>> {
        load(&self.scenario, self.duration)?;
        launch::run(launch::LaunchArgs {
            scenario: self.scenario,
            clock: self.clock,
            duration: self.duration,
            out: self.out,
            run_id: self.run_id,
            pins: self.pin,
            no_pin: self.no_pin,
            input_timeout: self.input_timeout,
            plots: !self.no_plots,
            rt: !self.no_rt,
            plant: self.plant,
            link: self.link,
            telemetry: self.telemetry,
            foxglove: self.foxglove,
            split: self
                .part
                .zip(self.zenoh)
                .map(|(part, endpoint)| launch::Split {
                    part,
                    endpoint,
                    wait: std::time::Duration::from_secs_f64(self.part_wait),
                    join: self.join,
                    tls: self.tls,
                }),
        })
    }
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim {
            scenario,
            out,
            duration,
            no_plots,
            quiet,
        } => sim(&scenario, &out, duration, !no_plots, !quiet),
        Command::Field { scenario, points } => field(&scenario, &points),
        Command::RtBench {
            scenario,
            duration,
            out,
            idle_only,
        } => rtbench::run(&scenario, duration, &out, idle_only),
        Command::HopBench(args) => rtbench::hop::run(&args),
        Command::HopPeer(args) => rtbench::peer::run(&args),
        Command::Launch(args) => match args.run() {
            Ok(code) => std::process::exit(code),
            Err(e) => Err(e),
        },
        Command::Bench {
            scenario,
            samples,
            runs,
            lockstep,
            json,
        } => bench::run(&scenario, samples, runs, lockstep, json.as_deref()),
        Command::Sweep(args) => match sweep::main(args) {
            Ok(code) => std::process::exit(code),
            Err(e) => Err(e.into()),
        },
    };
    if let Err(e) = result {
        igc::say!("igc: {e}");
        std::process::exit(1);
    }
}

fn parse_part_wait(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if (1.0..=3600.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} s is outside 1 to 3600 s"))
    }
}

fn parse_pin(s: &str) -> Result<(String, usize), String> {
    let (name, cpu) = s.split_once('=').ok_or("expected process=cpu")?;
    if !igc_runtime::ipc::process::ALL.contains(&name) {
        return Err(format!(
            "unknown process {name:?}; one of {:?}",
            igc_runtime::ipc::process::ALL
        ));
    }
    let cpu: usize = cpu
        .parse()
        .map_err(|_| format!("cpu {cpu:?} is not a cpu number"))?;
    igc_runtime::timing::check_cpu(cpu)?;
    Ok((name.to_string(), cpu))
}

/// Longest `--input-timeout`, s (one hour, as the scenario's wall-clock budgets).
const MAX_INPUT_TIMEOUT_S: f64 = igc::scenario::MAX_WALL_BUDGET_MS * 1e-3;

fn parse_input_timeout(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number of seconds"))?;
    if (1e-3..=MAX_INPUT_TIMEOUT_S).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "must be at least 0.001 and at most {MAX_INPUT_TIMEOUT_S} s (one hour), got {s}"
        ))
    }
}

/// A count from 1 to `MAX`.
fn parse_count<const MAX: usize>(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=MAX).contains(&n) => Ok(n),
        _ => Err(format!("must be a whole number from 1 to {MAX}, got {s}")),
    }
}

fn load(path: &Path, duration: Option<f64>) -> Result<Scenario, Box<dyn Error>> {
    let mut sc = Scenario::from_file(path)?;
    if let Some(d) = duration {
        sc.set_duration(d)
            .map_err(|e| format!("--duration {d}: {}", e.message))?;
    }
    Ok(sc)
}

/// Most bytes of log rows `igc sim` holds for the summary and the figures (1 GiB).
const MAX_ROW_BYTES: u64 = 1 << 30;

/// Refuses a run whose rows would not fit in [`MAX_ROW_BYTES`], saying why and what fits.
fn check_rows_fit(sc: &Scenario) -> Result<u64, String> {
    let schedule = igc::schedule::Schedule::from_scenario(sc);
    let rows = schedule.steps / schedule.log_every + 1;
    let row_bytes = std::mem::size_of::<igc::log::LogRow>() as u64;
    let max_rows = MAX_ROW_BYTES / row_bytes;
    if rows <= max_rows {
        return Ok(rows);
    }
    let row_s = schedule.dt * schedule.log_every as f64;
    Err(format!(
        "{} s at {} Hz, a row every {} steps, is {rows} log rows: the summary and the figures \
         hold every row in memory ({:.1} GiB), more than the {} GiB igc sim allows ({max_rows} \
         rows, {:.0} s of this scenario); shorten --duration or raise rates.log_every",
        sc.duration,
        sc.rates.plant_hz,
        schedule.log_every,
        (rows * row_bytes) as f64 / (1u64 << 30) as f64,
        MAX_ROW_BYTES >> 30,
        (max_rows - 1) as f64 * row_s,
    ))
}

/// Creates the output directory; a path that is (or runs through) a file says so.
fn create_out_dir(out: &Path) -> Result<(), String> {
    if out.as_os_str().is_empty() {
        return Err("--out: an empty path (give a directory)".into());
    }
    std::fs::create_dir_all(out).map_err(|e| {
        let file = out.ancestors().find(|a| a.is_file());
        match file {
            Some(f) if f == out => format!("--out {}: is a file, not a directory", out.display()),
            Some(f) => format!(
                "--out {}: {} is a file, not a directory",
                out.display(),
                f.display()
            ),
            None => format!("--out {}: cannot create the directory: {e}", out.display()),
        }
    })
}

/// `log.csv` being written: every error names the file.
struct LogFile {
    path: PathBuf,
    log: CsvLog<std::io::BufWriter<std::fs::File>>,
    rows: u64,
}

impl LogFile {
    fn create(path: PathBuf, layout: igc::log::Layout) -> Result<LogFile, String> {
        let log = CsvLog::create(&path, layout)
            .map_err(|e| format!("{}: cannot write: {e}", path.display()))?;
        Ok(LogFile { path, log, rows: 0 })
    }

    fn write(&mut self, row: &igc::log::LogRow) -> Result<(), String> {
        self.log.write(row).map_err(|e| self.failed(e))?;
        self.rows += 1;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), String> {
        self.log.flush().map_err(|e| self.failed(e))
    }

    fn failed(&self, e: std::io::Error) -> String {
        format!(
            "{}: cannot write (after {} rows): {e}",
            self.path.display(),
            self.rows
        )
    }
}

/// `OUT/params.csv`, as the recorder writes it (`igc::log::params_csv_line`).
fn write_param_changes(out: &Path, changes: &[igc::msg::ParamsMsg]) -> Result<(), Box<dyn Error>> {
    let mut text = String::from(igc::log::PARAMS_CSV_HEADER);
    for m in changes {
        text.push_str(&igc::log::params_csv_line(m));
    }
    let path = out.join("params.csv");
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()).into())
}

fn sim(
    path: &Path,
    out: &Path,
    duration: Option<f64>,
    plots: bool,
    progress: bool,
) -> Result<(), Box<dyn Error>> {
    let sc = load(path, duration)?;
    let name = path
        .file_stem()
        .map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let rows_due = check_rows_fit(&sc).map_err(|e| format!("{}: {e}", path.display()))?;
    create_out_dir(out)?;
    // As a launch does: one writer at a time, the previous run's outputs (a launch's
    // `run.mcap` too) removed, someone else's files refused.
    let mut dir = launch::outdir::OutDir::lock(out, launch::outdir::sim_outputs(), "")?;
    dir.claim_as("igc sim", &name)?;
    let mut log = LogFile::create(out.join("log.csv"), igc::log::Layout::from_scenario(&sc))?;
    let mut sim = Simulation::from_scenario(&sc);
    // Rows go to the file as they are made; the summary and the figures need them all after.
    let mut rows = Vec::with_capacity(rows_due as usize);
    let started = Instant::now();
    let mut next_report = 0.0;
    while !sim.done() {
        if let Some(row) = sim.step() {
            log.write(&row)?;
            rows.push(row);
            if progress && row.t >= next_report {
                igc::say_part!(
                    "\rsim {name}: t = {:6.1} / {:.1} s  |D| = {:.4} m   ",
                    row.t,
                    sc.duration,
                    row.dist
                );
                next_report += sc.duration / 50.0;
            }
        }
        if let Some(d) = sim.diverged() {
            if progress {
                igc::say!();
            }
            log.flush()?;
            let lost = lost_flight(&sim, &sc).map_or(String::new(), |m| format!("{m}; then "));
            return Err(format!(
                "{name}: {lost}{d}; {} holds the {} rows before it",
                log.path.display(),
                log.rows
            )
            .into());
        }
    }
    let wall = started.elapsed().as_secs_f64();
    if progress {
        igc::say!(
            "\rsim {name}: {:.1} s simulated in {:.3} s wall ({:.0}x real time)      ",
            sc.duration,
            wall,
            sc.duration / wall
        );
    }
    log.flush()?;
    write_param_changes(out, &sim.param_changes)?;
    write_fault_logs(out, &sim)?;
    let mut summary = summarize(&name, &sc, &rows, &default_windows(&sc));
    summary.wall_time_s = Some(wall);
    let summary_json = serde_json::to_string_pretty(&summary)? + "\n";
    write_file(&out.join("summary.json"), &summary_json)?;
    if plots {
        let scene = plots::scene(&sc, &name)?;
        let files = plots::write_figures(out, &rows, &scene)?;
        if progress {
            igc::say!("figures: {}", files.len());
        }
    }
    write_stdout(&summary_json)?;
    match lost_flight(&sim, &sc) {
        Some(m) => Err(format!("{name}: {m}").into()),
        None => Ok(()),
    }
}

/// What the run says when the flight was lost (a lost-flight failsafe of any node).
fn lost_flight(sim: &Simulation, sc: &igc::scenario::Scenario) -> Option<String> {
    let episodes = sim.fault_logs().into_iter().flat_map(|f| &f.episodes);
    igc::failsafe::first_lost_flight(episodes)
        .map(|(code, t)| igc::failsafe::lost_flight_message(code, t, sc.failsafe.on_lost_flight))
}

/// The nodes' failsafe reports, as the processes write them (`OUT/failsafe/<node>.json`).
fn write_fault_logs(out: &Path, sim: &Simulation) -> Result<(), Box<dyn Error>> {
    for faults in sim.fault_logs() {
        faults
            .write(out)
            .map_err(|e| format!("{}: {e}", out.join("failsafe").display()))?;
    }
    Ok(())
}

/// `text` written to `path`; an error names the file.
fn write_file(path: &Path, text: &str) -> Result<(), Box<dyn Error>> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()).into())
}

/// Largest coordinate or time `igc field` evaluates at, m and s: past it `|D|^2` and the like
/// lose all precision, and at 1e155 overflow (found trying the stack: `x = 1e300` gave F = 0).
const MAX_POINT: f64 = igc::scenario::MAX_MAGNITUDE;

/// One row of the points file: `Some([x, y, z, t])`, `None` for the header, else an error naming
/// the line and the column.
fn parse_point(
    record: &csv::StringRecord,
    line: u64,
    first: bool,
) -> Result<Option<[f64; 4]>, String> {
    const COLUMNS: [&str; 4] = ["x", "y", "z", "t"];
    let fields: Vec<&str> = record.iter().collect();
    // A header, on the first row only, names the columns (found trying the stack: any bad
    // first row was taken for one, and a file of nothing else printed nothing, exit 0).
    if first && fields.iter().map(|f| f.to_ascii_lowercase()).eq(COLUMNS) {
        return Ok(None);
    }
    if fields.len() == 1 && fields[0].contains([';', '\t', ' ']) {
        return Err(format!(
            "{line}: expected 4 comma-separated numbers x,y,z,t, got {:?} (separate the \
             columns with commas)",
            fields[0]
        ));
    }
    if fields.len() != 4 {
        return Err(format!(
            "{line}: expected 4 numbers x,y,z,t, got {} fields {fields:?}",
            fields.len()
        ));
    }
    let mut point = [0.0f64; 4];
    for (k, (text, slot)) in fields.iter().zip(&mut point).enumerate() {
        let col = COLUMNS[k];
        let v: f64 = text
            .parse()
            .map_err(|_| format!("{line}: column {} ({col}): {text:?} is not a number", k + 1))?;
        *slot = v;
        if !(v.is_finite() && v.abs() <= MAX_POINT) {
            return Err(format!(
                "{line}: column {} ({col}): {text} is out of range: at most {MAX_POINT:e} in \
                 magnitude",
                k + 1
            ));
        }
    }
    Ok(Some(point))
}

/// A CSV reader's error in words, `file:line: ...` (not the reader's own `CSV parse error:
/// record ...`).
fn csv_error(file: &Path, e: &csv::Error) -> String {
    let at = match e.position() {
        Some(p) => format!("{}:{}", file.display(), p.line()),
        None => file.display().to_string(),
    };
    match e.kind() {
        csv::ErrorKind::Io(io) => format!("{at}: cannot read: {io}"),
        csv::ErrorKind::Utf8 { .. } => format!("{at}: not UTF-8 text"),
        _ => format!("{at}: {e}"),
    }
}

fn field(path: &Path, points: &Path) -> Result<(), Box<dyn Error>> {
    let sc = load(path, None)?;
    let vf = VectorField::from_scenario(&sc);
    let file = points.display();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .flexible(true)
        .from_path(points)
        .map_err(|e| csv_error(points, &e))?;
    let mut text = String::from("x,y,z,t,Fx,Fy,Fz,dist,mode,obs_dist\n");
    let mut n = 0usize;
    // The file's curve is checked at t = 0 only: each time asked for is checked here.
    let mut defined_at: Option<f64> = None;
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| csv_error(points, &e))?;
        let line = record.position().map_or(i as u64 + 1, |p| p.line());
        let Some([x, y, z, t]) =
            parse_point(&record, line, i == 0).map_err(|e| format!("{file}:{e}"))?
        else {
            continue;
        };
        if defined_at != Some(t) {
            if let Some(why) = sc.curve.built().undefined_at(t) {
                return Err(format!(
                    "{file}:{line}: no field at t = {t} s: the scenario's curve is undefined \
                     there ({why}; {})",
                    path.display()
                )
                .into());
            }
            defined_at = Some(t);
        }
        let e = vf.eval(&Vector3::new(x, y, z), t);
        if !e.curve.d.norm().is_finite() {
            return Err(format!(
                "{file}:{line}: no field at ({x}, {y}, {z}) m, t = {t} s: the distance to the \
                 curve is {} there",
                e.curve.d.norm()
            )
            .into());
        }
        let obs = e.obstacle.map_or(f64::INFINITY, |o| o.distance);
        if !e.f.iter().all(|v| v.is_finite()) {
            return Err(format!(
                "{file}:{line}: the field is not finite at ({x}, {y}, {z}) m, t = {t} s: \
                 F = [{}, {}, {}]",
                e.f.x, e.f.y, e.f.z
            )
            .into());
        }
        text += &format!(
            "{x},{y},{z},{t},{},{},{},{},{},{obs}\n",
            e.f.x,
            e.f.y,
            e.f.z,
            e.curve.d.norm(),
            e.mode as u8
        );
        n += 1;
        // Printed in blocks, so that a large file is not held whole.
        if text.len() > 1 << 16 {
            write_stdout(&std::mem::take(&mut text))?;
        }
    }
    if n == 0 {
        return Err(format!("{file}: no points (rows x,y,z,t)").into());
    }
    write_stdout(&text)
}
