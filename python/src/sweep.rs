//! `igc.sweep`: an `igc sweep` file's flights flown in-process on every core (the GIL
//! released), returning the rows `flights.csv` would hold, without its files.

use igc_tools::sweep::flight;
use igc_tools::sweep::spec::Sweep;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

/// Flies every flight of the sweep file at `path` (`igc sweep`'s format, the book's chapter
/// "Sweeps") on `threads` threads (default: one per core). Returns `(header, rows)`: the
/// column names of `flights.csv` and each flight's cells as text, in flight order. A sweep
/// file that breaks a rule raises ValueError naming the file, line and key.
#[pyfunction]
#[pyo3(signature = (path, threads = None))]
pub fn sweep_table(
    py: Python<'_>,
    path: PathBuf,
    threads: Option<usize>,
) -> PyResult<(Vec<String>, Vec<Vec<String>>)> {
    let sweep = Sweep::from_file(&path).map_err(PyValueError::new_err)?;
    let threads = match threads {
        Some(0) => return Err(PyValueError::new_err("threads: at least 1")),
        Some(n) => n,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let rows = py.detach(|| fly_all(&sweep, threads));
    Ok((flight::header(&sweep), rows))
}

/// Every flight's row, the flights handed out one at a time to `threads` workers.
fn fly_all(sweep: &Sweep, threads: usize) -> Vec<Vec<String>> {
    let next = AtomicU64::new(0);
    let mut rows: Vec<(u64, Vec<String>)> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads.min(sweep.flights.max(1) as usize))
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= sweep.flights {
                            break mine;
                        }
                        let (inputs, outcome) = flight::fly(sweep, i);
                        mine.push((i, flight::row(sweep, i, &inputs, &outcome)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    rows.sort_by_key(|(i, _)| *i);
    rows.into_iter().map(|(_, row)| row).collect()
}
