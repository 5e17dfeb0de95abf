//! What every process of the set shares around its step function: arguments, the scenario, the
//! schedule, and the clock mode. The math stays in the step functions; this is only wiring.

use clap::{Parser, ValueEnum};
use igc::scenario::Scenario;
use std::path::PathBuf;
use std::time::Duration;

/// How the set keeps time (`--clock`).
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
    #[arg(long, value_parser = parse_run_id)]
    pub run: String,
    /// Lockstep (bit-identical to the in-process run) or real time.
    #[arg(long, value_enum, default_value_t = Clock::Lockstep)]
    pub clock: Clock,
    /// Override the scenario's duration, s.
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<f64>,
    /// Output directory (recorder).
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// SCHED_FIFO priority of the loop in real time (0: normal scheduling).
    #[arg(long, default_value_t = 0)]
    pub rt_priority: u8,
    /// How long a process waits for an input before it gives up, s.
    #[arg(long, default_value_t = 5.0, value_parser = parse_input_timeout)]
    pub input_timeout: f64,
    /// Restarted by the launcher into a running set: do not wait for the start event.
    #[arg(long)]
    pub join: bool,
}

pub use igc::schedule::Schedule;

impl ProcessArgs {
    /// The scenario (with `--duration` applied) and the schedule it gives; an error names
    /// the file and what is wrong.
    pub fn load(&self) -> Result<(Scenario, Schedule), crate::error::Error> {
        let mut sc = Scenario::from_file(&self.scenario)?;
        if let Some(d) = self.duration {
            sc.duration = check_duration(d)?;
        }
        let schedule = Schedule::from_scenario(&sc);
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

    /// `--input-timeout` as a duration.
    pub fn input_timeout(&self) -> Duration {
        // Within [MIN_INPUT_TIMEOUT_S, MAX_INPUT_TIMEOUT_S] (the parser's bounds): converts.
        Duration::from_secs_f64(
            self.input_timeout
                .clamp(MIN_INPUT_TIMEOUT_S, MAX_INPUT_TIMEOUT_S),
        )
    }
}

pub use crate::run_id::{check_run_id, MAX_RUN_ID_LEN};

fn parse_run_id(s: &str) -> Result<String, String> {
    check_run_id(s).map(|()| s.to_string())
}

/// `--duration`: positive and finite, s.
pub fn check_duration(d: f64) -> Result<f64, String> {
    if d > 0.0 && d.is_finite() {
        Ok(d)
    } else {
        Err(format!("--duration must be positive and finite, got {d}"))
    }
}

fn parse_duration(s: &str) -> Result<f64, String> {
    let d: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    check_duration(d)
}

/// Bounds of `--input-timeout`, s: a millisecond to an hour (longer is no timeout in
/// practice, and must still convert to a `Duration`).
pub const MIN_INPUT_TIMEOUT_S: f64 = 0.001;
/// The longest `--input-timeout`, s (see [`MIN_INPUT_TIMEOUT_S`]).
pub const MAX_INPUT_TIMEOUT_S: f64 = 3600.0;

/// `--input-timeout`: within [`MIN_INPUT_TIMEOUT_S`, `MAX_INPUT_TIMEOUT_S`], s.
pub fn check_input_timeout(t: f64) -> Result<f64, String> {
    if (MIN_INPUT_TIMEOUT_S..=MAX_INPUT_TIMEOUT_S).contains(&t) {
        Ok(t)
    } else {
        Err(format!(
            "--input-timeout must be between {MIN_INPUT_TIMEOUT_S} and {MAX_INPUT_TIMEOUT_S} s, got {t}"
        ))
    }
}

fn parse_input_timeout(s: &str) -> Result<f64, String> {
    let t: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    check_input_timeout(t)
}

/// The `main` of every process: iceoryx2 logging and timer slack set up, `run` called, an
/// error printed as `name: error` with a failing exit code.
pub fn run_process(
    name: &str,
    run: impl FnOnce() -> Result<(), crate::error::Error>,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_short_ascii_names() {
        for ok in ["r123", "myrun", "a-b", "T_1", "0"] {
            assert_eq!(check_run_id(ok), Ok(()), "{ok}");
        }
        assert!(check_run_id("ünï").unwrap_err().contains("only ASCII"));
        assert!(check_run_id("a/b").unwrap_err().contains("'/'"));
        assert!(check_run_id("-a").unwrap_err().contains("start"));
        assert!(check_run_id("").unwrap_err().contains("empty"));
        let long = "x".repeat(MAX_RUN_ID_LEN + 1);
        assert!(check_run_id(&long).unwrap_err().contains("at most 64"));
        assert_eq!(check_run_id(&long[1..]), Ok(()));
    }

    #[test]
    fn durations_and_input_timeouts_are_bounded_with_the_flag_named() {
        assert_eq!(check_duration(2.0), Ok(2.0));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                check_duration(bad).unwrap_err().contains("--duration"),
                "{bad}"
            );
        }
        assert_eq!(check_input_timeout(5.0), Ok(5.0));
        for bad in [0.0, f64::INFINITY, 1e30, f64::NAN, -1.0] {
            let e = check_input_timeout(bad).unwrap_err();
            assert!(e.contains("--input-timeout"), "{e}");
        }
        assert!(parse_input_timeout("inf").is_err());
        assert!(parse_duration("soon").unwrap_err().contains("not a number"));
    }
}
