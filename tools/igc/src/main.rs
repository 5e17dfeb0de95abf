//! `igc`: the in-process simulation, the field probe and the benchmark of the library.
//!
//! - `igc sim SCENARIO --out DIR`: closed loop in-process; writes `log.csv`, `summary.json`, PNGs.
//! - `igc field SCENARIO --points FILE.csv`: the field at given `x,y,z,t` rows, as CSV.
//! - `igc bench SCENARIO`: step timings and the wall time of a whole run.

mod bench;
mod launch;
mod plots;
mod rtbench;

use clap::{Parser, Subcommand};
use igc::field::VectorField;
use igc::log::CsvLog;
use igc::metrics::{default_windows, summarize};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use nalgebra::Vector3;
use std::error::Error;
use std::io::Write;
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
    Launch {
        scenario: PathBuf,
        #[arg(long, value_enum, default_value_t = igc_runtime::args::Clock::Lockstep)]
        clock: igc_runtime::args::Clock,
        #[arg(long)]
        duration: Option<f64>,
        #[arg(long, default_value = "out")]
        out: PathBuf,
        /// Run id (default: derived from the launcher's pid).
        #[arg(long)]
        run_id: Option<String>,
        /// Pin a process to a cpu, e.g. `--pin plant=0 --pin recorder=1`.
        #[arg(long, value_parser = parse_pin)]
        pin: Vec<(String, usize)>,
        /// Seconds a process waits for an input before it gives up.
        #[arg(long, default_value_t = 5.0)]
        input_timeout: f64,
        #[arg(long)]
        no_plots: bool,
        /// Real time without SCHED_FIFO priorities.
        #[arg(long)]
        no_rt: bool,
        /// The plant slot: `sim` (igc-plant) or `hil` (igc-hil, the MAVLink bridge).
        #[arg(long, value_enum, default_value_t = launch::PlantKind::Sim)]
        plant: launch::PlantKind,
        /// With `--plant hil`: the MAVLink link (default tcpout:127.0.0.1:4560).
        #[arg(long)]
        link: Option<String>,
        /// Ground-station telemetry (igc-gcs), off by default; ADDR defaults to
        /// udpout:127.0.0.1:14550 (QGroundControl, MAVProxy).
        #[arg(long, num_args = 0..=1, default_missing_value = "udpout:127.0.0.1:14550", value_name = "ADDR")]
        telemetry: Option<String>,
    },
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
    /// Time one outer step (field + Jacobian + steps 1-2), one inner step, and a whole run.
    Bench {
        scenario: PathBuf,
        /// Samples per step timing.
        #[arg(long, default_value_t = 20000)]
        samples: usize,
        /// Whole runs to time.
        #[arg(long, default_value_t = 5)]
        runs: usize,
        /// Write the figures as JSON here too.
        #[arg(long)]
        json: Option<PathBuf>,
    },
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
        Command::Launch {
            scenario,
            clock,
            duration,
            out,
            run_id,
            pin,
            input_timeout,
            no_plots,
            no_rt,
            plant,
            link,
            telemetry,
        } => match launch::run(launch::LaunchArgs {
            scenario,
            clock,
            duration,
            out,
            run_id,
            pins: pin,
            input_timeout,
            plots: !no_plots,
            rt: !no_rt,
            plant,
            link,
            telemetry,
        }) {
            Ok(code) => std::process::exit(code),
            Err(e) => Err(e),
        },
        Command::Bench {
            scenario,
            samples,
            runs,
            json,
        } => bench::run(&scenario, samples, runs, json.as_deref()),
    };
    if let Err(e) = result {
        igc::say!("igc: {e}");
        std::process::exit(1);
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
    Ok((
        name.to_string(),
        cpu.parse().map_err(|e| format!("cpu {cpu:?}: {e}"))?,
    ))
}

fn load(path: &Path, duration: Option<f64>) -> Result<Scenario, Box<dyn Error>> {
    let mut sc = Scenario::from_file(path)?;
    if let Some(d) = duration {
        if !(d > 0.0 && d.is_finite()) {
            return Err(format!("--duration must be positive, got {d}").into());
        }
        sc.duration = d;
    }
    Ok(sc)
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
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let log_path = out.join("log.csv");
    let file =
        std::fs::File::create(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
    let mut log = CsvLog::new(std::io::BufWriter::new(file))?;
    let mut sim = Simulation::from_scenario(&sc)?;
    let mut rows = Vec::with_capacity((sim.steps / sim.log_every + 1) as usize);
    let started = Instant::now();
    let mut next_report = 0.0;
    let mut io_error = None;
    while !sim.done() {
        if let Some(row) = sim.step() {
            if io_error.is_none() {
                io_error = log.write(&row).err();
            }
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
    if let Some(e) = io_error {
        return Err(format!("{}: {e}", log_path.display()).into());
    }
    // The nodes' failsafe reports, as the processes write them (`OUT/failsafe/<node>.json`).
    for faults in sim.fault_logs() {
        faults
            .write(out)
            .map_err(|e| format!("{}: {e}", out.join("failsafe").display()))?;
    }
    let mut summary = summarize(&name, &sc, &rows, &default_windows(&sc));
    summary.wall_time_s = Some(wall);
    let summary_path = out.join("summary.json");
    std::fs::write(
        &summary_path,
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .map_err(|e| format!("{}: {e}", summary_path.display()))?;
    if plots {
        let scene = scene(&sc, &name)?;
        let files = plots::write_figures(out, &rows, &scene)?;
        if progress {
            igc::say!("figures: {}", files.len());
        }
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}

fn field(path: &Path, points: &Path) -> Result<(), Box<dyn Error>> {
    let sc = load(path, None)?;
    let vf = VectorField::from_scenario(&sc)?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .flexible(true)
        .from_path(points)
        .map_err(|e| format!("{}: {e}", points.display()))?;
    let stdout = std::io::stdout();
    let mut out = csv::Writer::from_writer(stdout.lock());
    out.write_record([
        "x", "y", "z", "t", "Fx", "Fy", "Fz", "dist", "mode", "obs_dist",
    ])?;
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| format!("{}: {e}", points.display()))?;
        let line = record.position().map_or(i as u64 + 1, |p| p.line());
        let parsed: Result<Vec<f64>, _> = record.iter().map(str::parse::<f64>).collect();
        let values = match parsed {
            Ok(v) => v,
            // A header row is allowed on the first line only.
            Err(_) if line == 1 => continue,
            Err(_) => {
                let col = record
                    .iter()
                    .position(|f| f.parse::<f64>().is_err())
                    .unwrap_or(0);
                return Err(format!(
                    "{}:{line}: column {} ({:?}) is not a number",
                    points.display(),
                    ["x", "y", "z", "t"].get(col).unwrap_or(&"extra"),
                    record.get(col).unwrap_or("")
                )
                .into());
            }
        };
        if values.len() != 4 || values.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "{}:{line}: expected 4 finite numbers x,y,z,t, got {:?}",
                points.display(),
                record.iter().collect::<Vec<_>>()
            )
            .into());
        }
        let p = Vector3::new(values[0], values[1], values[2]);
        let e = vf.eval(&p, values[3]);
        let obs = e.obstacle.map_or(f64::INFINITY, |o| o.distance);
        out.write_record([
            values[0].to_string(),
            values[1].to_string(),
            values[2].to_string(),
            values[3].to_string(),
            e.f.x.to_string(),
            e.f.y.to_string(),
            e.f.z.to_string(),
            e.curve.d.norm().to_string(),
            (e.mode as u8).to_string(),
            obs.to_string(),
        ])?;
    }
    out.flush()?;
    std::io::stdout().flush()?;
    Ok(())
}

/// What the figures draw besides the log: the curve at a few times, obstacle surfaces, markers.
fn scene(sc: &Scenario, name: &str) -> Result<plots::Scene, Box<dyn Error>> {
    let vf = VectorField::from_scenario(sc)?;
    let times = [0.0, sc.duration / 3.0, 2.0 * sc.duration / 3.0];
    let curve_polylines = times
        .iter()
        .map(|&t| {
            vf.curve
                .polyline(t, 400)
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect()
        })
        .collect();
    let obstacles = (0..vf.obstacles.len())
        .map(|i| {
            vf.obstacles
                .get(i)
                .surface_points(0.0, 400)
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect()
        })
        .collect();
    let has_obstacles = !vf.obstacles.is_empty();
    Ok(plots::Scene {
        title: format!("{name}: {}", sc.description),
        curve_polylines,
        obstacles,
        d_in0: has_obstacles.then_some(sc.field.d_in0),
        lambda: has_obstacles.then_some(sc.field.lambda),
        v_r: sc.gains.v_r,
        disturbance_times: sc.disturbances.iter().map(|d| d.t_start).collect(),
    })
}
