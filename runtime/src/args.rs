//! What every process of the set shares around its step function: arguments, the scenario, the
//! schedule, and the clock mode. The math stays in the step functions; this is only wiring.

use clap::{Parser, ValueEnum};
use igc::scenario::Scenario;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Clock {
    /// The plant advances only when the command for the current step has arrived; bit-identical
    /// to the in-process `sim`, and as fast as the machine allows.
    Lockstep,
    /// Each process on its own period, using the latest samples.
    Realtime,
}

/// Arguments every process takes.
#[derive(Debug, Clone, Parser)]
pub struct ProcessArgs {
    /// Scenario file (TOML).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Run id: names every service, so two runs on one machine stay apart.
    #[arg(long)]
    pub run: String,
    #[arg(long, value_enum, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// Override the scenario's duration, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Output directory (recorder).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// SCHED_FIFO priority of the loop in real time (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    pub rt_priority: u8,
    /// How long a process waits for an input before it gives up, s.
    #[arg(long, default_value_t = 5.0)]
    pub input_timeout: f64,
    /// Restarted by the launcher into a running set: do not wait for the start event.
    #[arg(long)]
    pub join: bool,
}

pub use igc::schedule::Schedule;

impl ProcessArgs {
    pub fn load(&self) -> Result<(Scenario, Schedule), Box<dyn std::error::Error>> {
        let mut sc = Scenario::from_file(&self.scenario)?;
        if let Some(d) = self.duration {
            if !(d > 0.0 && d.is_finite()) {
                return Err(format!("--duration must be positive, got {d}").into());
            }
            sc.duration = d;
        }
        let schedule = Schedule::of(&sc);
        Ok((sc, schedule))
    }

    /// Real time only: SCHED_FIFO and locked memory when asked for; one warning when refused.
    pub fn enter_realtime(&self, process: &str) {
        if self.clock == Clock::Realtime && self.rt_priority > 0 {
            if let Err(why) = crate::timing::enter_realtime(self.rt_priority) {
                igc::say!("{process}: warning: {why}");
            }
        }
    }

    pub fn input_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.input_timeout.max(0.001))
    }
}

/// The `main` of every process: iceoryx2 logging and timer slack set up, `run` called, an
/// error printed as `name: error` with a failing exit code.
pub fn run_process(
    name: &str,
    run: impl FnOnce() -> Result<(), Box<dyn std::error::Error>>,
) -> std::process::ExitCode {
    crate::ipc::init_logging();
    if let Err(e) = crate::signals::install() {
        igc::say!("{name}: cannot install signal handlers: {e}");
        return std::process::ExitCode::FAILURE;
    }
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            igc::say!("{name}: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
