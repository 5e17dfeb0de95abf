//! Flying a sweep: every flight in-process on a pool of threads, rows written to
//! `flights.csv` in flight order as they come (a bounded window of finished rows waits for a
//! slower one), a progress line, Ctrl-C (SIGINT, SIGTERM) keeping the rows done and `--resume`
//! going on from them.

use super::flight::{fly, header, row};
use super::shard::Shard;
use super::spec::Sweep;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// Finished rows that may wait per thread for an earlier, slower flight: what bounds memory
/// whatever the number of flights.
const WINDOW_PER_THREAD: u64 = 64;

/// How a run went.
pub struct Flown {
    /// Rows in `flights.csv` now.
    pub rows: u64,
    /// Rows flown by this run.
    pub flown: u64,
    /// This run's wall time, s.
    pub wall_s: f64,
    /// Whether a signal stopped it before the end.
    pub interrupted: bool,
}

/// `flights.csv` of `out`.
pub fn flights_csv(out: &Path) -> PathBuf {
    out.join("flights.csv")
}

/// The rows already in `out/flights.csv` for `--resume` (a torn last line cut off), after
/// checking they are this shard's first flights under this header.
pub fn rows_done(sweep: &Sweep, shard: Shard, out: &Path) -> Result<u64, String> {
    let path = flights_csv(out);
    let name = path.display();
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&path)
        .map_err(|e| format!("{name}: cannot open to resume: {e}"))?;
    let mut text = Vec::new();
    file.read_to_end(&mut text)
        .map_err(|e| format!("{name}: cannot read: {e}"))?;
    // A row cut short by a hard kill is flown again.
    let whole = text.iter().rposition(|b| *b == b'\n').map_or(0, |p| p + 1);
    if whole < text.len() {
        file.set_len(whole as u64)
            .map_err(|e| format!("{name}: cannot cut the torn last row: {e}"))?;
    }
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(&text[..whole]);
    let found: Vec<String> = reader
        .headers()
        .map_err(|e| format!("{name}: {e}"))?
        .iter()
        .map(String::from)
        .collect();
    if found != header(sweep) {
        return Err(format!(
            "{name}: its columns are not this sweep's ({}): resume with the sweep file that \
             wrote it",
            found.join(",")
        ));
    }
    let mut n = 0u64;
    for rec in reader.records() {
        let rec = rec.map_err(|e| format!("{name}: {e}"))?;
        let line = rec.position().map_or(0, |p| p.line());
        let expected = shard.flight(n);
        if rec.get(0) != Some(expected.to_string().as_str()) {
            return Err(format!(
                "{name}:{line}: flight {:?} where flight {expected} was due: not the rows of \
                 shard {}/{} of this sweep",
                rec.get(0).unwrap_or(""),
                shard.k,
                shard.n
            ));
        }
        n += 1;
    }
    Ok(n)
}

/// The shared state of the pool: the next position to take and the rows written.
struct Pool {
    next: AtomicU64,
    written: Mutex<u64>,
    advanced: Condvar,
    stop: Arc<AtomicBool>,
}

/// Flies positions `start..` of `shard` with `threads` workers, appending rows to
/// `out/flights.csv` (created with its header when `start` is 0).
pub fn fly_all(
    sweep: &Sweep,
    shard: Shard,
    out: &Path,
    start: u64,
    threads: usize,
    progress: bool,
) -> Result<Flown, String> {
    let path = flights_csv(out);
    let name = path.display().to_string();
    let file = if start == 0 {
        File::create(&path)
    } else {
        OpenOptions::new().append(true).open(&path)
    }
    .map_err(|e| format!("{name}: cannot write: {e}"))?;
    let mut csv_out = csv::Writer::from_writer(BufWriter::new(file));
    if start == 0 {
        csv_out
            .write_record(header(sweep))
            .map_err(|e| format!("{name}: {e}"))?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())
            .map_err(|e| format!("cannot watch for Ctrl-C: {e}"))?;
    }
    let len = shard.len(sweep.flights);
    let pool = Pool {
        next: AtomicU64::new(start),
        written: Mutex::new(start),
        advanced: Condvar::new(),
        stop,
    };
    let window = WINDOW_PER_THREAD * threads as u64;
    let started = Instant::now();
    let (tx, rx) = mpsc::channel::<(u64, Vec<String>)>();
    let written = std::thread::scope(|s| {
        for _ in 0..threads {
            let tx = tx.clone();
            let pool = &pool;
            s.spawn(move || worker(sweep, shard, len, window, pool, tx));
        }
        drop(tx);
        write_in_order(&rx, &pool, &mut csv_out, start, len, progress, started)
    });
    let write_error = written.err();
    csv_out.flush().map_err(|e| format!("{name}: {e}"))?;
    if let Some(e) = write_error {
        return Err(format!("{name}: {e}"));
    }
    let rows = *pool.written.lock().unwrap_or_else(|p| p.into_inner());
    Ok(Flown {
        rows,
        flown: rows - start,
        wall_s: started.elapsed().as_secs_f64(),
        interrupted: rows < len,
    })
}

/// Takes positions until the end or a stop, staying within `window` of the rows written.
fn worker(
    sweep: &Sweep,
    shard: Shard,
    len: u64,
    window: u64,
    pool: &Pool,
    tx: mpsc::Sender<(u64, Vec<String>)>,
) {
    loop {
        if pool.stop.load(Ordering::Relaxed) {
            return;
        }
        let j = pool.next.fetch_add(1, Ordering::Relaxed);
        if j >= len {
            return;
        }
        let mut written = pool.written.lock().unwrap_or_else(|p| p.into_inner());
        while j >= *written + window {
            if pool.stop.load(Ordering::Relaxed) {
                return;
            }
            // A timeout, so that a stop is seen without a notification.
            written = pool
                .advanced
                .wait_timeout(written, Duration::from_millis(100))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        drop(written);
        let i = shard.flight(j);
        let (inputs, outcome) = fly(sweep, i);
        if tx.send((j, row(sweep, i, &inputs, &outcome))).is_err() {
            return;
        }
    }
}

/// Writes rows in position order as they arrive, printing progress, until every worker is
/// done; returns the rows written (a row past a gap left by a stop is dropped).
fn write_in_order(
    rx: &mpsc::Receiver<(u64, Vec<String>)>,
    pool: &Pool,
    out: &mut csv::Writer<BufWriter<File>>,
    start: u64,
    len: u64,
    progress: bool,
    started: Instant,
) -> Result<u64, csv::Error> {
    let mut pending: BTreeMap<u64, Vec<String>> = BTreeMap::new();
    let mut next = start;
    let mut last_report = Instant::now();
    let mut last_flush = Instant::now();
    loop {
        match rx.recv_timeout(Duration::from_millis(250)) {
            Ok((j, rec)) => {
                pending.insert(j, rec);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        let before = next;
        while let Some(rec) = pending.remove(&next) {
            out.write_record(&rec)?;
            next += 1;
        }
        if next != before {
            *pool.written.lock().unwrap_or_else(|p| p.into_inner()) = next;
            pool.advanced.notify_all();
        }
        // Rows reach the disk every second, so that a hard kill loses little.
        if last_flush.elapsed() >= Duration::from_secs(1) {
            out.flush()?;
            last_flush = Instant::now();
        }
        if progress && last_report.elapsed() >= Duration::from_millis(500) {
            report(next, start, len, started);
            last_report = Instant::now();
        }
    }
    if progress {
        report(next, start, len, started);
        igc::say!();
    }
    Ok(next)
}

/// The progress line: rows done, the rate and the time left.
fn report(done: u64, start: u64, len: u64, started: Instant) {
    let wall = started.elapsed().as_secs_f64();
    let rate = (done - start) as f64 / wall.max(1e-9);
    let left = if rate > 0.0 {
        hms((len - done) as f64 / rate)
    } else {
        "?".into()
    };
    igc::say_part!(
        "\rsweep: {done}/{len} flights ({:.1} %)  {rate:.1} flights/s  {left} left   ",
        100.0 * done as f64 / len.max(1) as f64
    );
}

/// Seconds as `1h02m03s`, `2m03s` or `3s`.
fn hms(s: f64) -> String {
    let s = s.round() as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m{sec:02}s"),
        (h, m, sec) => format!("{h}h{m:02}m{sec:02}s"),
    }
}

/// Peak resident set size of this process, KiB.
pub fn peak_rss_kib() -> i64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } == 0 {
        ru.ru_maxrss
    } else {
        -1
    }
}
