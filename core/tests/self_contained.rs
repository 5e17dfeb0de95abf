//! The project stands on its own: no tracked file points at material outside the repository (the
//! reading notes and references it was built from) or at the paths the core crate had before it
//! moved to `core/`. The project's own conventions, departures and contracts are in `docs/`.

use std::path::Path;
use std::process::Command;

/// What no tracked file may mention. Spelt in pieces so that this file does not match itself.
fn forbidden() -> Vec<String> {
    vec![
        ["..", "/shared"].concat(),
        ["paper", "-notes.md"].concat(),
        ["shared", "/src/"].concat(),
        ["shared", "/tests/"].concat(),
    ]
}

fn tracked_files(root: &Path) -> Vec<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["ls-files", "-z"])
        .output()
        .unwrap_or_else(|e| panic!("this test lists the tracked files with `git ls-files`: {e}"));
    assert!(
        out.status.success(),
        "`git ls-files` in {} failed (not a git checkout?): {}",
        root.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .expect("tracked file names are UTF-8")
        .split('\0')
        .filter(|name| !name.is_empty())
        .map(str::to_string)
        .collect()
}

#[test]
fn no_tracked_file_points_outside_the_project() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let files = tracked_files(&root);
    assert!(files.len() > 100, "only {} tracked files", files.len());
    let forbidden = forbidden();
    let mut found = Vec::new();
    for name in &files {
        // A file deleted in the work tree but still tracked has nothing to say.
        let Ok(bytes) = std::fs::read(root.join(name)) else {
            continue;
        };
        let text = String::from_utf8_lossy(&bytes);
        for (number, line) in text.lines().enumerate() {
            for word in &forbidden {
                if line.contains(word.as_str()) {
                    found.push(format!("{name}:{}: {word}: {}", number + 1, line.trim()));
                }
            }
        }
    }
    assert!(
        found.is_empty(),
        "tracked files point outside the project (docs/ has the project's own notes):\n{}",
        found.join("\n")
    );
}
