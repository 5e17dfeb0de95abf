//! An output file checked before the work that fills it: a benchmark that runs for minutes
//! must not fail at its end because its `--json` or `--out` cannot be written.

use std::fs::OpenOptions;
use std::io::Write;
use std::path::Path;

/// Whether `path` can be written, checked by opening it for writing (without truncating it):
/// a file that did not exist is removed again. The error names `flag` and the path.
pub fn check_file(flag: &str, path: &Path) -> Result<(), String> {
    let shown = path.display();
    if path.as_os_str().is_empty() {
        return Err(format!("{flag}: an empty path (give a file)"));
    }
    if path.is_dir() {
        return Err(format!("{flag} {shown}: is a directory, not a file"));
    }
    let existed = path.exists();
    OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| {
            let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
            match dir {
                Some(d) if !d.is_dir() => {
                    format!(
                        "{flag} {shown}: the directory {} does not exist",
                        d.display()
                    )
                }
                _ => format!("{flag} {shown}: cannot be written: {e}"),
            }
        })?;
    if !existed {
        std::fs::remove_file(path)
            .map_err(|e| format!("{flag} {shown}: cannot remove the probe file: {e}"))?;
    }
    Ok(())
}

/// Creates the directory `dir` (and its parents) and checks that `file` in it can be written;
/// the error names `flag`.
pub fn check_dir_for(flag: &str, dir: &Path, file: &str) -> Result<(), String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("{flag} {}: cannot create the directory: {e}", dir.display()))?;
    check_file(flag, &dir.join(file))
}

/// Writes `text` to stdout; a closed or full stdout is an error that says so (`println!` would
/// panic).
pub fn write_stdout(text: &str) -> Result<(), Box<dyn std::error::Error>> {
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(text.as_bytes())
        .and_then(|()| stdout.flush())
        .map_err(|e| format!("writing to stdout: {e}").into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_directory_or_a_directory_is_refused_by_flag_and_a_probe_leaves_nothing() {
        let base = std::env::temp_dir().join(format!("igc-writable-{}", std::process::id()));
        std::fs::create_dir_all(&base).unwrap();
        let missing = base.join("no/such/dir/out.json");
        let e = check_file("--json", &missing).unwrap_err();
        assert!(e.starts_with("--json "), "{e}");
        assert!(e.contains("does not exist"), "{e}");
        let e = check_file("--json", &base).unwrap_err();
        assert!(e.contains("is a directory"), "{e}");
        let fresh = base.join("out.json");
        check_file("--json", &fresh).unwrap();
        assert!(!fresh.exists(), "the probe is removed");
        // An existing file is kept as it was.
        std::fs::write(&fresh, "kept").unwrap();
        check_file("--json", &fresh).unwrap();
        assert_eq!(std::fs::read_to_string(&fresh).unwrap(), "kept");
        check_dir_for("--out", &base.join("new"), "bench.json").unwrap();
        assert!(base.join("new").is_dir());
        std::fs::remove_dir_all(&base).unwrap();
    }
}
