//! Starting one process of the set: its binary and arguments, its cpu, its real-time priority.
//! Every process, a restarted one too, reads the run's copy of the scenario (in `--out`), not
//! the file given: an edit of that file during the run changes nothing.

use super::{LaunchArgs, PlantKind, Sensed, GCS};
use igc_runtime::args::Clock;
use igc_runtime::ipc::{process, Res};
use igc_runtime::part::{Part, GATEWAY};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};

/// Starts the processes of one run.
pub struct Spawner<'a> {
    args: &'a LaunchArgs,
    run: &'a str,
    /// The run's copy of the scenario.
    scenario: &'a Path,
    /// Where the process binaries are: beside the launcher's own.
    bin_dir: PathBuf,
    /// The telemetry's signing key file (checked), when the scenario names one.
    signing_key: Option<&'a Path>,
    /// How the set flies on `igc-estimator` (the recorder takes the plant's truth beside the
    /// states, when there is one).
    sensed: Sensed,
}

impl<'a> Spawner<'a> {
    pub fn new(
        args: &'a LaunchArgs,
        run: &'a str,
        scenario: &'a Path,
        signing_key: Option<&'a Path>,
        sensed: Sensed,
    ) -> Res<Spawner<'a>> {
        let bin_dir = std::env::current_exe()?
            .parent()
            .ok_or("cannot locate the process binaries")?
            .to_path_buf();
        Ok(Spawner {
            args,
            run,
            scenario,
            bin_dir,
            signing_key,
            sensed,
        })
    }

    /// Starts `name` (`join`: a restart into the running set, which must not wait for START),
    /// pinned as configured.
    pub fn spawn(&self, name: &'static str, join: bool) -> Res<Child> {
        let mut cmd = self.command(name, join);
        // A child outlives no launcher: if the launcher dies (even by SIGKILL), it gets SIGTERM.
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
            .map_err(|e| format!("cannot start {}: {e}", cmd.get_program().to_string_lossy()))?;
        self.pin(name, child.id());
        Ok(child)
    }

    fn command(&self, name: &'static str, join: bool) -> Command {
        let a = self.args;
        let bridge = name == process::PLANT && a.plant == PlantKind::Hil;
        let exe = if bridge {
            "igc-hil".to_string()
        } else {
            format!("igc-{name}")
        };
        let mut cmd = Command::new(self.bin_dir.join(exe));
        match (&a.link, &a.telemetry) {
            (Some(link), _) if bridge => {
                cmd.arg("--link").arg(link);
            }
            (_, Some(to)) if name == GCS => {
                cmd.arg("--to").arg(to);
                if let Some(key) = self.signing_key {
                    cmd.arg("--signing-key").arg(key);
                }
            }
            _ => {}
        }
        if let (Some(addr), process::RECORDER) = (&a.foxglove, name) {
            cmd.arg("--foxglove").arg(addr);
        }
        if self.sensed.truth && name == process::RECORDER {
            cmd.arg("--truth");
        }
        if let (Some(split), GATEWAY) = (&a.split, name) {
            // The vehicle listens on the link's endpoint, only there; the ground connects.
            let side = match split.part {
                Part::Vehicle => "--listen",
                Part::Ground => "--connect",
            };
            cmd.arg("--part")
                .arg(split.part.name())
                .arg("--launched")
                .arg(side)
                .arg(&split.endpoint);
            if let Some(dir) = &split.tls {
                let abs = std::path::absolute(dir).unwrap_or_else(|_| dir.clone());
                cmd.arg("--tls-ca")
                    .arg(abs.join("ca.pem"))
                    .arg("--tls-cert")
                    .arg(abs.join("cert.pem"))
                    .arg("--tls-key")
                    .arg(abs.join("key.pem"));
            }
        }
        cmd.arg("--scenario")
            .arg(self.scenario)
            .arg("--run")
            .arg(self.run)
            .arg("--clock")
            .arg(clock_arg(a.clock))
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
        if join || a.joins() {
            cmd.arg("--join");
        }
        cmd
    }

    fn pin(&self, name: &str, pid: u32) {
        let cpu = self
            .args
            .pins
            .iter()
            .find(|(p, _)| p == name)
            .map(|(_, c)| *c)
            .or_else(|| (!self.args.no_pin).then(|| default_pin(self.args.clock, name))?);
        if let Some(cpu) = cpu {
            if let Err(e) = igc_runtime::timing::pin_to_cpu(pid as i32, cpu) {
                igc::say!("launch: cannot pin {name} to cpu {cpu}: {e}");
            }
        }
    }
}

fn clock_arg(c: Clock) -> &'static str {
    match c {
        Clock::Lockstep => "lockstep",
        Clock::Realtime => "realtime",
    }
}

/// SCHED_FIFO priorities in real time: the inner loop highest, then the estimator, plant,
/// outer, a split set's gateway, guidance; the recorder is not real-time.
fn rt_priority(name: &str) -> u8 {
    match name {
        process::INNER => 80,
        // On the path from the plant's sensors to the inner loop, as EKF2 is in PX4.
        process::ESTIMATOR => 75,
        process::PLANT => 70,
        process::OUTER => 60,
        process::GUIDANCE => 50,
        // A split set's link is on the control path (states out, setpoints in): below the
        // outer loop, whose setpoint it then carries, above guidance.
        GATEWAY => 55,
        _ => 0,
    }
}

fn default_pin(clock: Clock, name: &str) -> Option<usize> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cpus < 2 {
        return None;
    }
    match clock {
        // Lockstep partners alternate strictly: one core saves the cross-core wake-up (~45 us
        // here against ~7 us on one core). The recorder drains on the other core. (With
        // `--no-pin` they may spin on each other's samples instead: `docs/performance.md`.)
        Clock::Lockstep => Some(if name == process::RECORDER { 1 } else { 0 }),
        // Real time: plant, estimator and inner share a core, guidance and outer the other.
        Clock::Realtime => Some(match name {
            process::PLANT | process::ESTIMATOR | process::INNER => 0,
            _ => 1,
        }),
    }
}
