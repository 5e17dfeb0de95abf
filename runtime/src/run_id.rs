//! The run id that names a run's iceoryx2 services and nodes (a leaf: `args` checks
//! `--run` with it, `ipc` names what it cannot use).

/// Longest run id: `igc-<run>-recorder` must fit iceoryx2's node names (128 bytes) with room
/// to spare, and it reads in a terminal line.
pub const MAX_RUN_ID_LEN: usize = 64;

/// A run id names iceoryx2 services and nodes (`igc/<run>/state`, `igc-<run>-plant`): ASCII
/// letters, digits, `-` and `_`, starting with a letter or digit, at most [`MAX_RUN_ID_LEN`]
/// characters. Returns what is wrong, for `--run-id` / `--run`.
pub fn check_run_id(id: &str) -> Result<(), String> {
    if id.is_empty() {
        return Err("is empty".into());
    }
    if id.chars().count() > MAX_RUN_ID_LEN {
        return Err(format!(
            "is {} characters long, at most {MAX_RUN_ID_LEN} are allowed",
            id.chars().count()
        ));
    }
    if let Some(c) = id
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "contains {c:?}: only ASCII letters, digits, `-` and `_` are allowed"
        ));
    }
    if !id.starts_with(|c: char| c.is_ascii_alphanumeric()) {
        return Err("must start with an ASCII letter or digit".into());
    }
    Ok(())
}
