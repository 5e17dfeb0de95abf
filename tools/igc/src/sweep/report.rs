//! What a sweep's rows add up to, read back from `flights.csv` in one streaming pass (so that a
//! resumed or merged sweep reports alike): the counts, the worst flights and the replay file of
//! each (`replay/flight-N.toml`, a plain scenario for `igc sim`).

use super::flight::header;
use super::spec::Sweep;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The counts of a sweep's rows.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counts {
    /// Rows read.
    pub flights: u64,
    /// Rows that kept the success rule.
    pub succeeded: u64,
    /// Rows that did not.
    pub failed: u64,
    /// Rows whose scenario did not load (the `error` column says why).
    pub invalid: u64,
    /// Rows that loaded but did not fly to the end (diverged).
    pub diverged: u64,
}

/// One of the worst flights.
#[derive(Debug, Clone, Serialize)]
pub struct Worst {
    /// Its index in the sweep.
    pub flight: u64,
    /// Its largest `|D|` over the windows, m (`null` when it has none).
    pub max_dist: Option<f64>,
    /// Whether it kept the success rule.
    pub success: bool,
    /// Its error, if any.
    pub error: String,
    /// Its scenario, for `igc sim`.
    pub scenario: PathBuf,
    /// The command that replays it.
    pub replay: String,
}

/// A flight ranked among the worst.
#[derive(Debug, Clone)]
pub struct Ranked {
    /// Its index in the sweep.
    pub flight: u64,
    /// Its largest `|D|` over the windows, m.
    pub max_dist: Option<f64>,
    /// Whether it kept the rule.
    pub success: bool,
    /// Its error, if any.
    pub error: String,
}

/// A row as the report needs it.
pub struct RowView {
    /// The flight's index.
    pub flight: u64,
    /// Its largest `|D|` over the windows, m.
    pub max_dist: Option<f64>,
    /// Whether it kept the rule.
    pub success: bool,
}

/// Reads `flights.csv` of `out`, handing each row to `each`, and returns the counts and the
/// `worst` flights (no `|D|`, i.e. an error, first, then the largest `|D|`; ties by index).
pub fn read_rows(
    sweep: &Sweep,
    out: &Path,
    worst: usize,
    mut each: impl FnMut(&RowView),
) -> Result<(Counts, Vec<Ranked>), String> {
    let path = out.join("flights.csv");
    let name = path.display();
    let mut reader = csv::Reader::from_path(&path).map_err(|e| format!("{name}: {e}"))?;
    let columns = header(sweep);
    let dist_cols: Vec<usize> = (0..columns.len())
        .filter(|&c| columns[c].starts_with("max_dist_"))
        .collect();
    let success_col = columns.len() - 2;
    let mut counts = Counts::default();
    let mut kept: Vec<Ranked> = Vec::new();
    for rec in reader.records() {
        let rec = rec.map_err(|e| format!("{name}: {e}"))?;
        let bad = |what: &str| {
            let line = rec.position().map_or(0, |p| p.line());
            format!("{name}:{line}: {what}")
        };
        let flight: u64 = rec
            .get(0)
            .and_then(|f| f.parse().ok())
            .ok_or_else(|| bad("no flight index"))?;
        let max_dist = dist_cols
            .iter()
            .map(|&c| rec.get(c).and_then(|v| v.parse::<f64>().ok()))
            .try_fold(f64::NEG_INFINITY, |m, d| d.map(|d| m.max(d)))
            .filter(|d| d.is_finite());
        let success = rec.get(success_col) == Some("true");
        let error = rec.get(success_col + 1).unwrap_or("").to_string();
        counts.flights += 1;
        if success {
            counts.succeeded += 1;
        } else {
            counts.failed += 1;
        }
        if error.starts_with("invalid scenario") {
            counts.invalid += 1;
        } else if !error.is_empty() {
            counts.diverged += 1;
        }
        each(&RowView {
            flight,
            max_dist,
            success,
        });
        kept.push(Ranked {
            flight,
            max_dist,
            success,
            error,
        });
        // Worst first: no distance (an error) ranks above any distance.
        kept.sort_by(|a, b| {
            let key = |d: Option<f64>| d.unwrap_or(f64::INFINITY);
            key(b.max_dist)
                .total_cmp(&key(a.max_dist))
                .then(a.flight.cmp(&b.flight))
        });
        kept.truncate(worst);
    }
    Ok((counts, kept))
}

/// Writes `out/replay/flight-N.toml` for each of `worst` and says how to replay it.
pub fn write_replays(sweep: &Sweep, out: &Path, worst: &[Ranked]) -> Result<Vec<Worst>, String> {
    let dir = out.join("replay");
    if !worst.is_empty() {
        std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let mut listed = Vec::new();
    for r in worst {
        let flight = &r.flight;
        let inputs = sweep.inputs(*flight);
        let doc = sweep.document(&inputs)?;
        let path = dir.join(format!("flight-{flight}.toml"));
        let replay = format!(
            "igc sim {} --out {}",
            path.display(),
            dir.join(format!("flight-{flight}")).display()
        );
        let mut text = format!(
            "# Flight {flight} of the sweep {} (seed {}): the base scenario {} with\n",
            sweep.file.display(),
            sweep.seed,
            sweep.scenario_file.display()
        );
        for (d, v) in sweep.dims.iter().zip(&inputs) {
            text += &format!("#   {} = {}\n", d.column(), super::keys::cell(v));
        }
        text += &format!("# Replay: {replay}\n");
        text += &toml::to_string(&doc).map_err(|e| format!("{}: {e}", path.display()))?;
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
        listed.push(Worst {
            flight: *flight,
            max_dist: r.max_dist,
            success: r.success,
            error: r.error.clone(),
            scenario: path,
            replay,
        });
    }
    Ok(listed)
}
