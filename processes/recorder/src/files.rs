//! The recorder's files, written so that a SIGKILL at any instant, or a full disk, leaves them
//! valid up to the last flush:
//! - `log.csv`: whole lines are built in memory and written together at each flush; a write
//!   cut short (the disk full) is cut back to its last whole line, so the file only ever holds
//!   complete lines;
//! - MCAP: chunked; the writer's output is spooled in memory and written at each flush, each
//!   flush ending a chunk, so the file is a sequence of complete records (header, chunks,
//!   message indexes); a flush cut short is cut back whole. Only a normal stop writes the
//!   summary and footer; a file without them is read linearly (`mcap recover`, Foxglove,
//!   `tests/read_mcap.py`), and a restarted recorder closes its predecessor's file with
//!   [`close_unfinished_mcap`];
//! - JSON reports: written to a temporary file and renamed (a temporary cut short is removed).

use igc::log::Layout;
use igc_runtime::error::Error;
use std::cell::RefCell;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

pub use igc_runtime::error::Res;

fn named(path: &Path) -> impl Fn(std::io::Error) -> String + '_ {
    move |e| format!("{}: {e}", path.display())
}

/// Writes `text` to `path` through a temporary file and a rename: readers (and a recorder
/// killed halfway) see the old file or the new one, never a part.
pub fn write_atomic(path: &Path, text: &str) -> Res<()> {
    let tmp = path.with_extension("tmp");
    if let Err(e) = std::fs::write(&tmp, text) {
        let _ = std::fs::remove_file(&tmp);
        return Err(cut_short(path, e));
    }
    std::fs::rename(&tmp, path).map_err(named(path))?;
    Ok(())
}

/// A write to `path` that failed, the file kept as it was before it.
fn cut_short(path: &Path, e: std::io::Error) -> Error {
    format!(
        "cannot write {}: {e}; the recording stops here, the file keeps what was written before",
        path.display()
    )
    .into()
}

/// Appends `bytes` at `*len` (the file's length, which it advances). If the write stops part
/// way (the disk full), the file is cut back to `*len` plus `whole(written)` bytes of what
/// did reach it: whatever is kept is whole (lines, records), never part of one.
fn append_whole(
    file: &mut File,
    len: &mut u64,
    bytes: &[u8],
    path: &Path,
    whole: impl Fn(&[u8]) -> usize,
) -> Res<()> {
    let mut written = 0;
    while written < bytes.len() {
        match file.write(&bytes[written..]) {
            Ok(0) => {
                let e = std::io::Error::from(std::io::ErrorKind::WriteZero);
                return Err(cut_back(file, len, &bytes[..written], path, whole, e));
            }
            Ok(n) => written += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(cut_back(file, len, &bytes[..written], path, whole, e)),
        }
    }
    *len += bytes.len() as u64;
    Ok(())
}

fn cut_back(
    file: &mut File,
    len: &mut u64,
    written: &[u8],
    path: &Path,
    whole: impl Fn(&[u8]) -> usize,
    e: std::io::Error,
) -> Error {
    *len += whole(written) as u64;
    let _ = file.set_len(*len);
    let _ = file.seek(SeekFrom::Start(*len));
    cut_short(path, e)
}

/// The whole lines at the start of `bytes`, bytes.
fn whole_lines(bytes: &[u8]) -> usize {
    bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1)
}

/// `log.csv`, appended to in whole lines.
pub struct CsvFile {
    file: File,
    pub path: PathBuf,
    /// Length of the file: its whole lines, bytes.
    len: u64,
    /// Complete lines not yet written.
    pub pending: String,
}

impl CsvFile {
    /// A new log of `layout`'s columns (truncates `path`); the header goes out with the first
    /// flush.
    pub fn create(path: &Path, layout: &Layout) -> Res<CsvFile> {
        let file = File::create(path).map_err(named(path))?;
        Ok(CsvFile {
            file,
            path: path.to_owned(),
            len: 0,
            pending: igc::log::header_line(layout),
        })
    }

    /// Carries on a log a killed recorder left: appends without a second header. A partial
    /// last line (a write cut short by the kill) is cut off first, so every line stays whole.
    pub fn append(path: &Path, layout: &Layout) -> Res<CsvFile> {
        let mut file = OpenOptions::new()
            .read(true)
            .append(true)
            .create(true)
            .open(path)
            .map_err(named(path))?;
        let mut text = Vec::new();
        file.read_to_end(&mut text).map_err(named(path))?;
        let header = igc::log::header_line(layout);
        let mut pending = String::new();
        let whole = whole_lines(&text);
        if text.is_empty() {
            pending = header;
        } else {
            if !text.starts_with(header.as_bytes()) {
                return Err(format!(
                    "{}: not appending: its header is not this recorder's",
                    path.display()
                )
                .into());
            }
            if whole < text.len() {
                igc::say!(
                    "recorder: {}: cutting a partial last line ({} bytes)",
                    path.display(),
                    text.len() - whole
                );
                file.set_len(whole as u64).map_err(named(path))?;
            }
        }
        Ok(CsvFile {
            file,
            path: path.to_owned(),
            len: whole as u64,
            pending,
        })
    }

    /// Writes the pending lines; on a failure (the disk full) the file keeps the whole lines
    /// that fitted, and the error names it.
    pub fn flush(&mut self) -> Res<()> {
        if !self.pending.is_empty() {
            append_whole(
                &mut self.file,
                &mut self.len,
                self.pending.as_bytes(),
                &self.path,
                whole_lines,
            )?;
            self.pending.clear();
        }
        Ok(())
    }
}

/// An in-memory sink for the MCAP writer: the bytes it wrote since the last drain, and their
/// offset in the file.
#[derive(Default)]
struct SpoolInner {
    buf: Vec<u8>,
    base: u64,
}

#[derive(Clone, Default)]
pub struct Spool(Rc<RefCell<SpoolInner>>);

impl Write for Spool {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().buf.extend_from_slice(data);
        Ok(data.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Spool {
    /// Only the position can be asked (the writer runs with seeking disabled).
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let s = self.0.borrow();
        let end = s.base + s.buf.len() as u64;
        match pos {
            SeekFrom::Current(0) | SeekFrom::End(0) => Ok(end),
            SeekFrom::Start(p) if p == end => Ok(end),
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                "the MCAP spool cannot seek",
            )),
        }
    }
}

/// One MCAP file of the recording.
pub struct McapFile {
    pub writer: mcap::Writer<Spool>,
    spool: Spool,
    file: File,
    pub path: PathBuf,
}

impl McapFile {
    /// Creates `path` (truncates). Nothing reaches the file before [`McapFile::flush`].
    pub fn create(path: &Path) -> Res<McapFile> {
        let file = File::create(path).map_err(named(path))?;
        let spool = Spool::default();
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library("igc-recorder")
            .disable_seeking(true)
            // Chunks of at most ~768 KiB (compressed as they fill, into the spool), and one
            // always ends at a flush: a chunk never straddles a flush.
            .chunk_size(Some(768 * 1024))
            // One thread at zstd's fastest level: on a 2-core machine the recorder is an
            // observer and must leave the cores to the control chain (zstd's default of one
            // worker per core made it a third of a lockstep run's CPU).
            .compression_threads(0)
            .compression_level(1)
            .create(spool.clone())?;
        Ok(McapFile {
            writer,
            spool,
            file,
            path: path.to_owned(),
        })
    }

    fn drain(&mut self) -> Res<()> {
        let mut s = self.spool.0.borrow_mut();
        if !s.buf.is_empty() {
            let SpoolInner { buf, base } = &mut *s;
            // A chunk cut short is dropped whole: the file stays a sequence of records.
            append_whole(&mut self.file, base, buf, &self.path, |_| 0)?;
            buf.clear();
        }
        Ok(())
    }

    /// Ends the current chunk and writes it (with its message indexes).
    pub fn flush(&mut self) -> Res<()> {
        self.writer.flush()?;
        self.drain()
    }

    /// Writes the summary and footer: the file is complete and indexed.
    pub fn finish(&mut self) -> Res<()> {
        self.writer.finish()?;
        self.drain()
    }
}

/// `run.mcap`, `run.1.mcap`, `run.2.mcap`, ...: the `n`-th MCAP file of a recording.
pub fn mcap_name(n: usize) -> String {
    if n == 0 {
        "run.mcap".to_string()
    } else {
        format!("run.{n}.mcap")
    }
}

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_DATA_END: u8 = 0x0F;

/// What [`close_unfinished_mcap`] did.
#[derive(Debug, PartialEq, Eq)]
pub enum McapEnd {
    /// It had its footer already.
    Complete,
    /// Cut to its last whole record (`cut` bytes of a partial one dropped) and closed with a
    /// data end and a footer without summary (readers read it linearly).
    Repaired { cut: u64 },
    /// Not an MCAP file (left alone).
    NotMcap,
}

/// Makes an MCAP file a killed recorder left readable by every reader: keeps its whole
/// records and appends `DataEnd` and a `Footer` (no summary section) and the closing magic.
pub fn close_unfinished_mcap(path: &Path) -> Res<McapEnd> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(named(path))?;
    if bytes.len() < MAGIC.len() || &bytes[..MAGIC.len()] != MAGIC {
        return Ok(McapEnd::NotMcap);
    }
    let mut pos = MAGIC.len();
    while bytes.len() - pos >= 9 {
        let op = bytes[pos];
        let mut len = [0u8; 8];
        len.copy_from_slice(&bytes[pos + 1..pos + 9]);
        let len = u64::from_le_bytes(len);
        let Some(end) = (pos as u64 + 9)
            .checked_add(len)
            .filter(|&e| e <= bytes.len() as u64)
        else {
            break;
        };
        if op == OP_FOOTER && bytes[end as usize..].starts_with(MAGIC) {
            return Ok(McapEnd::Complete);
        }
        pos = end as usize;
    }
    let cut = (bytes.len() - pos) as u64;
    let mut tail = Vec::with_capacity(13 + 29 + 8);
    tail.push(OP_DATA_END);
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes()); // data section crc: not computed
    tail.push(OP_FOOTER);
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&0u64.to_le_bytes()); // summary_start: no summary
    tail.extend_from_slice(&0u64.to_le_bytes()); // summary_offset_start
    tail.extend_from_slice(&0u32.to_le_bytes()); // summary_crc
    tail.extend_from_slice(MAGIC);
    let mut f = OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(named(path))?;
    f.set_len(pos as u64).map_err(named(path))?;
    f.seek(SeekFrom::Start(pos as u64)).map_err(named(path))?;
    f.write_all(&tail).map_err(named(path))?;
    Ok(McapEnd::Repaired { cut })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("igc-rec-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn csv_lines_reach_the_file_whole_and_only_at_a_flush() {
        let d = dir("csv");
        let p = d.join("log.csv");
        let mut csv = CsvFile::create(&p, &Layout::default()).unwrap();
        let row = igc::log::LogRow {
            t: 0.25,
            ..Default::default()
        };
        let mut buf = String::new();
        row.write_line(&Layout::default(), &mut buf, &mut csv.pending);
        assert_eq!(
            std::fs::read(&p).unwrap().len(),
            0,
            "nothing before the flush"
        );
        csv.flush().unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.ends_with('\n'));
        assert_eq!(text.lines().count(), 2);
        drop(csv);
        // A killed writer's partial line is cut, and the restarted one appends, no header.
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(b"0.5,1,2").unwrap();
        let mut csv = CsvFile::append(&p, &Layout::default()).unwrap();
        row.write_line(&Layout::default(), &mut buf, &mut csv.pending);
        csv.flush().unwrap();
        let rows = igc::log::read_csv(&p).unwrap();
        assert_eq!(rows.len(), 2);
        let text = std::fs::read_to_string(&p).unwrap();
        assert_eq!(text.matches("t,px").count(), 1, "one header");
        // Not our log: refused, untouched.
        std::fs::write(d.join("other.csv"), "a,b\n1,2\n").unwrap();
        let err = CsvFile::append(&d.join("other.csv"), &Layout::default())
            .err()
            .unwrap();
        assert!(err.to_string().contains("header"), "{err}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_full_disk_is_an_error_naming_the_log_and_only_whole_lines_are_kept() {
        assert_eq!(whole_lines(b"a,b\n1,2\n3,"), 8);
        assert_eq!(whole_lines(b"a,b"), 0);
        // /dev/full: every write fails with ENOSPC.
        let mut csv = CsvFile::create(Path::new("/dev/full"), &Layout::default()).unwrap();
        let err = csv.flush().unwrap_err().to_string();
        assert!(
            err.contains("/dev/full") && err.contains("No space left"),
            "{err}"
        );
    }

    fn mcap_with(path: &Path, n: u32, finish: bool) -> u64 {
        let mut m = McapFile::create(path).unwrap();
        let schema = m.writer.add_schema("s", "jsonschema", b"{}").unwrap();
        let ch = m
            .writer
            .add_channel(schema, "t", "json", &BTreeMap::new())
            .unwrap();
        let mut flushed = 0;
        for i in 0..n {
            m.writer
                .write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i,
                        log_time: i as u64,
                        publish_time: i as u64,
                    },
                    format!("{{\"i\":{i}}}").as_bytes(),
                )
                .unwrap();
            if i % 10 == 9 {
                m.flush().unwrap();
                flushed = std::fs::metadata(path).unwrap().len();
            }
        }
        if finish {
            m.finish().unwrap();
        }
        flushed
    }

    fn count(path: &Path) -> usize {
        let bytes = std::fs::read(path).unwrap();
        let mut n = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            m.unwrap();
            n += 1;
        }
        n
    }

    #[test]
    fn an_unfinished_mcap_holds_whole_chunks_and_is_closed_after_a_kill() {
        let d = dir("mcap");
        let p = d.join("run.mcap");
        // 35 messages, flushes after 10, 20, 30: 30 on disk, the rest still in memory.
        let flushed = mcap_with(&p, 35, false);
        assert_eq!(std::fs::metadata(&p).unwrap().len(), flushed);
        // A kill halfway through a write leaves a partial record: simulate one.
        let mut f = OpenOptions::new().append(true).open(&p).unwrap();
        f.write_all(&[0x06, 200, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3])
            .unwrap();
        drop(f);
        assert_eq!(
            close_unfinished_mcap(&p).unwrap(),
            McapEnd::Repaired { cut: 12 }
        );
        assert_eq!(count(&p), 30);
        assert_eq!(close_unfinished_mcap(&p).unwrap(), McapEnd::Complete);
        // A finished file is left alone.
        let q = d.join("done.mcap");
        mcap_with(&q, 15, true);
        let before = std::fs::read(&q).unwrap();
        assert_eq!(close_unfinished_mcap(&q).unwrap(), McapEnd::Complete);
        assert_eq!(std::fs::read(&q).unwrap(), before);
        assert_eq!(count(&q), 15);
        std::fs::write(d.join("x.mcap"), b"hello").unwrap();
        assert_eq!(
            close_unfinished_mcap(&d.join("x.mcap")).unwrap(),
            McapEnd::NotMcap
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
