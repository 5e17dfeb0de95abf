//! The output directory of a run (`--out DIR`): one run writes it at a time, a new run removes
//! what the run before it wrote there and nothing else, and the run's scenario is kept there.
//!
//! `DIR/run.json` names the run that writes (or last wrote) the directory, its launcher's pid,
//! and the names of its outputs (`*`: any run of characters within one name). The launcher
//! holds an exclusive `flock` on it for the whole run. A new launch into `DIR`:
//! - fails at once if another run holds the lock, naming that run and its launcher;
//! - refuses files its outputs would overwrite or remove that no `run.json` names (someone
//!   else's: a log of another tool, an `igc sim` output), naming them;
//! - removes the files the previous `run.json` names (a dead run's `summary.json` and figures
//!   do not stay beside the new `log.csv`), and `failsafe/` and `latency/` once empty;
//! - writes `DIR/scenario.toml`, the scenario as it was read at the launch: every process of
//!   the run reads that copy (a restarted one too), so an edit of the file meanwhile changes
//!   nothing.

use igc_runtime::ipc::{process, Res};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

/// The lock and the list of outputs.
pub const RUN_FILE: &str = "run.json";

/// The run's copy of its scenario.
pub const SCENARIO: &str = "scenario.toml";

/// What a launch writes in its directory: the recorder's files (and their temporaries), the
/// launcher's summary, figures and latency table, the bridge's report, every process's
/// failsafe report and latency histograms, the scenario copy.
pub fn launch_outputs() -> Vec<String> {
    let mut names: Vec<String> = [
        "log.csv",
        "params.csv",
        "run.mcap",
        "run.*.mcap",
        "recorder.json",
        "recorder.tmp",
        "status.json",
        "status.tmp",
        "summary.json",
        "latency.json",
        "hil.json",
        "estimator.json",
        "zenoh.json",
        "gcs.json",
        "launch.json",
        "launch.tmp",
        SCENARIO,
        "states.png",
        "errors.png",
        "controls.png",
        "trajectory.png",
        "distances.png",
        "speed.png",
        "lyapunov.png",
    ]
    .map(String::from)
    .into();
    for p in process::ALL {
        names.push(format!("failsafe/{p}.json"));
        names.push(format!("latency/{p}.*"));
    }
    names
}

/// What `igc sim` writes in its directory: the log, the summary and the figures.
pub fn sim_outputs() -> Vec<String> {
    launch_outputs()
        .into_iter()
        .filter(|f| {
            f == "log.csv" || f == "params.csv" || f == "summary.json" || f.ends_with(".png")
        })
        .collect()
}

/// `DIR/run.json`.
#[derive(Debug, Serialize, Deserialize)]
struct RunFile {
    /// `igc launch` or `igc sim`.
    writer: String,
    run: String,
    pid: u32,
    outputs: Vec<String>,
}

/// The output directory, locked for this run.
pub struct OutDir {
    dir: PathBuf,
    /// `run.json`, flocked while it is open.
    lock: File,
    /// The previous run's outputs that are there now, relative to `dir`.
    previous: Vec<String>,
    /// The previous run's id (`run.json`).
    previous_run: Option<String>,
    outputs: Vec<String>,
}

impl OutDir {
    /// Creates `dir` if needed and locks it for a run that writes `outputs`; removes nothing
    /// yet. Fails, saying why, if another run holds it or if files the run would overwrite
    /// are not a previous run's.
    /// `scenario_text` is the run's scenario: a `DIR/scenario.toml` that holds exactly it (a
    /// run launched from its own directory's copy) is not someone else's file.
    pub fn lock(dir: &Path, outputs: Vec<String>, scenario_text: &str) -> Res<OutDir> {
        std::fs::create_dir_all(dir).map_err(|e| format!("--out {}: {e}", dir.display()))?;
        let path = dir.join(RUN_FILE);
        let existed = path.exists();
        let mut lock = File::options()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        if !try_flock(&lock).map_err(|e| format!("{}: cannot lock: {e}", path.display()))? {
            return Err(held_by(dir, &mut lock).into());
        }
        let refuse = |why: String| {
            if !existed {
                let _ = std::fs::remove_file(&path);
            }
            why
        };
        let previous_file = read_run_file(&mut lock).map_err(|e| {
            refuse(format!(
                "{}: not an igc run file ({e}): move it away or choose another --out",
                path.display()
            ))
        })?;
        let previous_run = previous_file.as_ref().map(|r| r.run.clone());
        let previous = previous_file.map_or_else(Vec::new, |r| r.outputs);
        // A previous run's names, only as far as they are outputs of a launch: a damaged or
        // foreign list never removes anything else.
        // Over every output an igc run writes, not only this run's: `igc sim` into a launch's
        // directory removes its `run.mcap` too.
        let previous: Vec<String> = present(dir, &launch_outputs())
            .into_iter()
            .filter(|f| previous.iter().any(|p| matches(p, f)))
            .collect();
        let same_scenario = |f: &str| {
            f == SCENARIO && std::fs::read_to_string(dir.join(f)).is_ok_and(|t| t == scenario_text)
        };
        let foreign: Vec<String> = present(dir, &outputs)
            .into_iter()
            .filter(|f| !previous.contains(f) && !same_scenario(f))
            .collect();
        if !foreign.is_empty() {
            return Err(refuse(format!(
                "--out {}: holds {} that no igc run wrote there ({} does not name them), and \
                 this run would overwrite or remove them: move them away or choose another --out",
                dir.display(),
                list(&foreign),
                RUN_FILE
            ))
            .into());
        }
        Ok(OutDir {
            dir: dir.to_path_buf(),
            lock,
            previous,
            previous_run,
            outputs,
        })
    }

    /// Removes the previous run's outputs and writes `run.json` naming run `run` of this
    /// launcher and its outputs.
    pub fn claim(&mut self, run: &str) -> Res<()> {
        self.claim_as("igc launch", run)
    }

    /// [`OutDir::claim`] for another writer (`igc sim`).
    pub fn claim_as(&mut self, writer: &str, run: &str) -> Res<()> {
        for f in &self.previous {
            let path = self.dir.join(f);
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(format!("{}: cannot remove: {e}", path.display()).into()),
            }
        }
        for sub in ["failsafe", "latency"] {
            // Only when empty: someone else's files there stay, and so does the directory.
            let _ = std::fs::remove_dir(self.dir.join(sub));
        }
        let me = RunFile {
            writer: writer.into(),
            run: run.into(),
            pid: std::process::id(),
            outputs: self.outputs.clone(),
        };
        let text = serde_json::to_string_pretty(&me)? + "\n";
        let path = self.dir.join(RUN_FILE);
        let write = |f: &mut File| -> std::io::Result<()> {
            f.set_len(0)?;
            f.seek(SeekFrom::Start(0))?;
            f.write_all(text.as_bytes())
        };
        write(&mut self.lock).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(())
    }

    /// Joins run `run` again (a ground part rejoining its vehicle part): the directory must
    /// hold that run's outputs, which are kept (the recorder appends to them).
    pub fn rejoin(&mut self, run: &str) -> Res<()> {
        match &self.previous_run {
            Some(r) if r == run => {
                // Nothing is removed: the previous run's outputs are this run's.
                self.previous.clear();
                self.claim_as("igc launch --join", run)
            }
            Some(r) => Err(format!(
                "--join: {} holds run {r}, not {run}: give the --out of the part that is rejoined",
                self.dir.display()
            )
            .into()),
            None => Err(format!(
                "--join: {} holds no run to join ({RUN_FILE} missing): give the --out of the part that is rejoined",
                self.dir.display()
            )
            .into()),
        }
    }

    /// Writes the run's copy of its scenario; its path.
    pub fn keep_scenario(&self, text: &str) -> Res<PathBuf> {
        let path = self.dir.join(SCENARIO);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(path)
    }
}

/// An exclusive, non-blocking `flock`: false when another holds it. The lock goes with the
/// file (the launcher's exit, even by SIGKILL), and children do not inherit it (`O_CLOEXEC`).
fn try_flock(f: &File) -> std::io::Result<bool> {
    // SAFETY: flock(2) on a descriptor this `File` owns.
    if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

/// The error for a directory another run holds: which run, which launcher.
fn held_by(dir: &Path, lock: &mut File) -> String {
    let holder = match read_run_file(lock) {
        Ok(Some(r)) => format!("run {} ({}, pid {})", r.run, r.writer, r.pid),
        // Locked, not yet written: a launch just starting.
        _ => "another run".into(),
    };
    format!(
        "--out {}: in use by {holder}: one directory takes one run at a time; wait for it to \
         end or choose another --out",
        dir.display()
    )
}

/// `run.json`'s content; `None` when empty (just created, or a launch killed before it wrote).
fn read_run_file(f: &mut File) -> Result<Option<RunFile>, String> {
    let mut text = String::new();
    f.seek(SeekFrom::Start(0))
        .and_then(|_| f.read_to_string(&mut text))
        .map_err(|e| e.to_string())?;
    if text.trim().is_empty() {
        return Ok(None);
    }
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| e.to_string())
}

/// The files in `dir` that one of `patterns` names, relative to `dir`, sorted.
fn present(dir: &Path, patterns: &[String]) -> Vec<String> {
    let mut found = Vec::new();
    for p in patterns {
        let (sub, name) = p.rsplit_once('/').unwrap_or(("", p));
        let Ok(entries) = std::fs::read_dir(dir.join(sub)) else {
            continue;
        };
        for e in entries.flatten() {
            let file = e.file_name().to_string_lossy().into_owned();
            let is_file = e.file_type().is_ok_and(|t| !t.is_dir());
            if is_file && matches(name, &file) {
                let rel = if sub.is_empty() {
                    file
                } else {
                    format!("{sub}/{file}")
                };
                if !found.contains(&rel) {
                    found.push(rel);
                }
            }
        }
    }
    found.sort();
    found
}

/// Does `name` match `pattern`, where `*` stands for any run of characters (`/` included
/// only where the pattern has one)?
fn matches(pattern: &str, name: &str) -> bool {
    let (psub, pname) = pattern.rsplit_once('/').unwrap_or(("", pattern));
    let (nsub, nname) = name.rsplit_once('/').unwrap_or(("", name));
    psub == nsub && glob(pname, nname)
}

fn glob(pattern: &str, name: &str) -> bool {
    let mut parts = pattern.split('*');
    let first = parts.next().unwrap_or("");
    let Some(mut rest) = name.strip_prefix(first) else {
        return false;
    };
    let parts: Vec<&str> = parts.collect();
    let Some((last, middle)) = parts.split_last() else {
        return rest.is_empty();
    };
    for part in middle {
        match rest.find(part) {
            Some(i) => rest = &rest[i + part.len()..],
            None => return false,
        }
    }
    rest.len() >= last.len() && rest.ends_with(last)
}

/// `a, b and c` (at most 6 names, then how many more).
fn list(files: &[String]) -> String {
    let shown: Vec<&str> = files.iter().take(6).map(String::as_str).collect();
    match files.len() {
        1 => shown[0].to_string(),
        n if n <= 6 => format!("{} and {}", shown[..n - 1].join(", "), shown[n - 1]),
        n => format!("{} and {} more", shown.join(", "), n - 6),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("igc-outdir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn touch(d: &Path, f: &str) {
        let p = d.join(f);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, "x").unwrap();
    }

    #[test]
    fn patterns_match_names_within_one_directory() {
        assert!(glob("run.*.mcap", "run.1.mcap"));
        assert!(!glob("run.*.mcap", "run.mcap"));
        assert!(glob("plant.*", "plant.wake.hlog"));
        assert!(!glob("plant.*", "planter.json"));
        assert!(glob("log.csv", "log.csv"));
        assert!(!glob("log.csv", "log.csv.bak"));
        assert!(matches("latency/plant.*", "latency/plant.json"));
        assert!(!matches("latency/plant.*", "plant.json"));
        assert!(!matches("failsafe/plant.json", "x/failsafe/plant.json"));
    }

    #[test]
    fn a_new_run_removes_the_previous_runs_outputs_and_nothing_else() {
        let d = dir("claim");
        let mut first = OutDir::lock(&d, launch_outputs(), "").unwrap();
        first.claim("one").unwrap();
        for f in ["log.csv", "summary.json", "states.png", "run.2.mcap"] {
            touch(&d, f);
        }
        touch(&d, "failsafe/inner.json");
        touch(&d, "latency/plant.wake.hlog");
        drop(first);
        // Someone else's files beside and inside the run's subdirectories.
        for f in ["notes.txt", "failsafe/mine.txt", "run.csv"] {
            touch(&d, f);
        }
        let mut second = OutDir::lock(&d, launch_outputs(), "").unwrap();
        second.claim("two").unwrap();
        for gone in ["log.csv", "summary.json", "states.png", "run.2.mcap"] {
            assert!(!d.join(gone).exists(), "{gone}");
        }
        assert!(!d.join("failsafe/inner.json").exists());
        assert!(!d.join("latency").exists(), "emptied, removed");
        for kept in ["notes.txt", "failsafe/mine.txt", "run.csv"] {
            assert!(d.join(kept).exists(), "{kept}");
        }
        let text = std::fs::read_to_string(d.join(RUN_FILE)).unwrap();
        assert!(text.contains("\"two\""), "{text}");
        drop(second);
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_scenario_launched_from_the_directory_it_is_copied_to_is_not_foreign() {
        let d = dir("own-scenario");
        std::fs::write(d.join(SCENARIO), "duration = 1.0\n").unwrap();
        let mut out = OutDir::lock(&d, launch_outputs(), "duration = 1.0\n").unwrap();
        out.claim("r").unwrap();
        out.keep_scenario("duration = 1.0\n").unwrap();
        drop(out);
        // Another file of that name, with other contents, is someone else's.
        std::fs::remove_file(d.join(RUN_FILE)).unwrap();
        let e = OutDir::lock(&d, launch_outputs(), "duration = 2.0\n")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("holds scenario.toml"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn files_no_run_wrote_are_refused_by_name_and_left_alone() {
        let d = dir("foreign");
        touch(&d, "log.csv");
        touch(&d, "latency/outer.json");
        let e = OutDir::lock(&d, launch_outputs(), "")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("latency/outer.json and log.csv"), "{e}");
        assert!(e.contains(&d.display().to_string()), "{e}");
        assert!(d.join("log.csv").exists());
        assert!(!d.join(RUN_FILE).exists(), "nothing of a refused run stays");
        // A run.json that is not ours is not overwritten either.
        std::fs::remove_file(d.join("log.csv")).unwrap();
        std::fs::remove_file(d.join("latency/outer.json")).unwrap();
        std::fs::write(d.join(RUN_FILE), "{\"theirs\": 1}").unwrap();
        let e = OutDir::lock(&d, launch_outputs(), "")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("not an igc run file"), "{e}");
        assert_eq!(
            std::fs::read_to_string(d.join(RUN_FILE)).unwrap(),
            "{\"theirs\": 1}"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_locked_directory_is_refused_naming_the_run_that_holds_it() {
        let d = dir("locked");
        let mut first = OutDir::lock(&d, launch_outputs(), "").unwrap();
        first.claim("holder").unwrap();
        let e = OutDir::lock(&d, launch_outputs(), "")
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("in use by run holder"), "{e}");
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        drop(first);
        assert!(
            OutDir::lock(&d, launch_outputs(), "").is_ok(),
            "free once it ends"
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
