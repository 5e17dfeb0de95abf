//! `params.csv`: every live parameter change as the plant's slot published it (`igc::tuning`),
//! one row each, the same bytes `igc sim` writes.

use iceoryx2::prelude::Node;
use igc::msg::ParamsMsg;
use igc_runtime::error::Res;
use igc_runtime::ipc::{self, Sub, Svc};
use std::io::Write;
use std::path::{Path, PathBuf};

pub struct ParamLog {
    sub: Sub<ParamsMsg>,
    file: std::fs::File,
    path: PathBuf,
    /// Messages already in the file (a restarted recorder is handed the newest again).
    written: u64,
}

impl ParamLog {
    /// Creates `params.csv`, or appends to it after a restart (`append`).
    pub fn open(node: &Node<Svc>, run: &str, out: &Path, append: bool) -> Res<ParamLog> {
        let path = out.join("params.csv");
        let existing = if append {
            std::fs::read_to_string(&path).ok()
        } else {
            None
        };
        let named = |e: std::io::Error| format!("{}: {e}", path.display());
        let (file, written) = match existing {
            Some(text) if text.starts_with(igc::tuning::CSV_HEADER) => {
                let rows = text.lines().count().saturating_sub(1) as u64;
                let f = std::fs::OpenOptions::new()
                    .append(true)
                    .open(&path)
                    .map_err(named)?;
                (f, rows)
            }
            _ => {
                let mut f = std::fs::File::create(&path).map_err(named)?;
                f.write_all(igc::tuning::CSV_HEADER.as_bytes())
                    .map_err(named)?;
                (f, 0)
            }
        };
        let sub = ipc::subscriber(&ipc::params_topic(node, run)?)?;
        Ok(ParamLog {
            sub,
            file,
            path,
            written,
        })
    }

    /// Writes what has come; returns the changes taken (for the MCAP file).
    pub fn drain(&mut self) -> Res<Vec<ParamsMsg>> {
        let mut taken = Vec::new();
        while let Some(m) = ipc::next(&self.sub)? {
            if m.header.seq < self.written {
                continue;
            }
            self.file
                .write_all(igc::tuning::csv_line(&m).as_bytes())
                .map_err(|e| format!("{}: {e}", self.path.display()))?;
            self.written = m.header.seq + 1;
            taken.push(m);
        }
        Ok(taken)
    }
}
