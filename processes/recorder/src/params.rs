//! `params.csv`: every live parameter change as the plant's slot published it (`igc::tuning`),
//! one row each, the same bytes `igc sim` writes, and the accounting of them in
//! `recorder.json` (`params`).
//!
//! Every change carries its message number (`header.seq`, the `seq` column: 0, 1, 2, ... over
//! applied and refused changes) and the revision in force after it (`rev`, one up per applied
//! change), and every state carries the revision in force (`param_rev`). So a change the
//! recorder never got is seen: a jump in the numbers, or a state of a newer revision than the
//! newest change taken. A restarted recorder is handed the changes it missed by the service's
//! history (`ipc::PARAMS_HISTORY`); it drops those `params.csv` already has (by number) and
//! carries the accounting on from the file itself.

use iceoryx2::prelude::Node;
use igc::msg::ParamsMsg;
use igc::tuning::{source, status};
use igc_runtime::error::Res;
use igc_runtime::ipc::{self, Sub, Svc};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Ranges of lost numbers listed by name in `recorder.json`; beyond, only counted.
const MAX_RANGES: usize = 64;

/// `recorder.json`'s `params`: what `params.csv` holds and what it lacks.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ParamAccount {
    /// Rows in `params.csv` (changes written), and of those applied and refused.
    pub changes: u64,
    pub applied: u64,
    pub refused: u64,
    /// The newest revision written (0: the scenario's values).
    pub last_rev: u32,
    /// The number (`seq`) the next change should have.
    pub next_seq: u64,
    /// Changes never received (jumps in `seq`), and their numbers as `[first, last]` ranges
    /// (the first [`MAX_RANGES`]).
    pub lost: u64,
    pub lost_seq: Vec<[u64; 2]>,
    /// Applied revisions that no row shows (a jump in `rev`, or a state of a newer revision
    /// than the newest row), as `[first, last]` ranges (the first [`MAX_RANGES`]).
    pub revisions_lost: u64,
    pub lost_revisions: Vec<[u32; 2]>,
    /// Changes received again and not written twice (a restarted recorder is handed the
    /// service's history, which overlaps what the dead one wrote).
    pub duplicates_dropped: u64,
}

impl ParamAccount {
    /// Nothing missing.
    pub fn whole(&self) -> bool {
        self.lost == 0 && self.revisions_lost == 0
    }

    /// Takes `m` (false: already written, drop it).
    fn take(&mut self, m: &ParamsMsg) -> bool {
        let seq = m.header.seq;
        if m.source == source::RESTART {
            // A restarted plant's slot numbers from 0 again, at the scenario's values.
            self.next_seq = seq;
            self.last_rev = m.rev;
        }
        if seq < self.next_seq {
            self.duplicates_dropped += 1;
            return false;
        }
        if seq > self.next_seq {
            self.lost += seq - self.next_seq;
            push_range(&mut self.lost_seq, [self.next_seq, seq - 1]);
        }
        self.next_seq = seq + 1;
        // An applied change makes `rev`; a refused one leaves it: both say which came before.
        let newest_before = if m.status == status::APPLIED {
            m.rev.saturating_sub(1)
        } else {
            m.rev
        };
        self.revisions_upto(newest_before);
        self.last_rev = self.last_rev.max(m.rev);
        self.changes += 1;
        if m.status == status::APPLIED {
            self.applied += 1;
        } else {
            self.refused += 1;
        }
        true
    }

    /// Revision `rev` is known to be in force (a state carries it, or a change came after it):
    /// the ones between the newest written and it were lost.
    fn revisions_upto(&mut self, rev: u32) {
        if rev > self.last_rev {
            self.revisions_lost += (rev - self.last_rev) as u64;
            push_range(&mut self.lost_revisions, [self.last_rev + 1, rev]);
            self.last_rev = rev;
        }
    }
}

fn push_range<T: Copy>(ranges: &mut Vec<[T; 2]>, r: [T; 2]) {
    if ranges.len() < MAX_RANGES {
        ranges.push(r);
    }
}

/// The accounting of an existing `params.csv` (its rows after the header, as written).
fn account_of(text: &str) -> ParamAccount {
    let mut a = ParamAccount::default();
    for line in text.split_inclusive('\n').skip(1) {
        // A line cut by a full disk (no newline) is not a change.
        let Some(row) = line.strip_suffix('\n') else {
            continue;
        };
        let f: Vec<&str> = row.split(',').collect();
        let (Some(rev), Some(state), Some(seq)) = (
            f.get(1).and_then(|r| r.parse().ok()),
            f.get(6),
            f.get(8).and_then(|s| s.parse().ok()),
        ) else {
            continue;
        };
        let mut m = ParamsMsg::default();
        m.header.seq = seq;
        m.rev = rev;
        m.status = if *state == "applied" {
            status::APPLIED
        } else {
            status::REFUSED
        };
        m.source = match f.get(5) {
            Some(&"restart") => source::RESTART,
            _ => source::SCRIPT,
        };
        a.take(&m);
    }
    a
}

pub struct ParamLog {
    sub: Sub<ParamsMsg>,
    file: std::fs::File,
    path: PathBuf,
    pub account: ParamAccount,
    /// The number after the newest change the MCAP files hold on `/params` (a dead recorder's
    /// file ends at its last flush, which may be before its last `params.csv` row).
    mcap_next_seq: u64,
}

/// The number after the newest change on `topic` in the MCAP files `paths` (the newest file
/// that has one decides; an unreadable file counts as none).
pub fn next_seq_in_mcap(paths: &[PathBuf], topic: &str) -> u64 {
    for p in paths.iter().rev() {
        let Ok(bytes) = std::fs::read(p) else {
            continue;
        };
        let Ok(stream) = mcap::MessageStream::new(&bytes) else {
            continue;
        };
        let newest = stream
            .map_while(Result::ok)
            .filter(|m| m.channel.topic == topic)
            .map(|m| m.sequence as u64 + 1)
            .max();
        if let Some(next) = newest {
            return next;
        }
    }
    0
}

impl ParamLog {
    /// Creates `params.csv`, or appends to it after a restart (`append`), its accounting read
    /// from the rows it has.
    pub fn open(
        node: &Node<Svc>,
        run: &str,
        out: &Path,
        append: bool,
        mcap_next_seq: u64,
    ) -> Res<ParamLog> {
        let path = out.join("params.csv");
        let existing = if append {
            std::fs::read_to_string(&path).ok()
        } else {
            None
        };
        let named = |e: std::io::Error| format!("{}: {e}", path.display());
        let (file, account) = match existing {
            Some(text) if text.starts_with(igc::log::PARAMS_CSV_HEADER) => {
                let mut f = std::fs::OpenOptions::new()
                    .append(true)
                    .open(&path)
                    .map_err(named)?;
                if !text.ends_with('\n') {
                    // The dead recorder's last row was cut: end it, so the next starts a line.
                    f.write_all(b"\n").map_err(named)?;
                }
                (f, account_of(&text))
            }
            _ => {
                let mut f = std::fs::File::create(&path).map_err(named)?;
                f.write_all(igc::log::PARAMS_CSV_HEADER.as_bytes())
                    .map_err(named)?;
                (f, ParamAccount::default())
            }
        };
        let sub = ipc::subscriber(&ipc::params_topic(node, run)?)?;
        Ok(ParamLog {
            sub,
            file,
            path,
            account,
            mcap_next_seq,
        })
    }

    /// Writes what has come (what the file has already is dropped); returns the changes the
    /// MCAP files do not have yet.
    pub fn drain(&mut self) -> Res<Vec<ParamsMsg>> {
        let mut for_mcap = Vec::new();
        while let Some(m) = ipc::next(&self.sub)? {
            if m.header.seq >= self.mcap_next_seq || m.source == source::RESTART {
                self.mcap_next_seq = m.header.seq + 1;
                for_mcap.push(m);
            }
            if self.account.take(&m) {
                self.file
                    .write_all(igc::log::params_csv_line(&m).as_bytes())
                    .map_err(|e| format!("{}: {e}", self.path.display()))?;
            }
        }
        Ok(for_mcap)
    }

    /// The newest state taken carries revision `rev`: its change was published before it, so
    /// it has been drained by now unless it was lost.
    pub fn state_in_force(&mut self, rev: u32) {
        self.account.revisions_upto(rev);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn change(seq: u64, rev: u32, applied: bool) -> ParamsMsg {
        let mut m = ParamsMsg::default();
        m.header.seq = seq;
        m.rev = rev;
        m.status = if applied {
            status::APPLIED
        } else {
            status::REFUSED
        };
        m.source = source::GROUND_STATION;
        m.param = igc::tuning::Param::KV as u8;
        m
    }

    #[test]
    fn gaps_in_the_numbers_and_revisions_are_counted_and_named() {
        let mut a = ParamAccount::default();
        assert!(a.take(&change(0, 1, true)));
        assert!(a.take(&change(1, 1, false)));
        // Numbers 2..=4 lost: revisions 2 and 3 with them (4 is this one's).
        assert!(a.take(&change(5, 4, true)));
        assert_eq!((a.lost, a.lost_seq.clone()), (3, vec![[2, 4]]));
        assert_eq!(
            (a.revisions_lost, a.lost_revisions.clone()),
            (2, vec![[2, 3]])
        );
        // Handed again (a restarted recorder's history): dropped.
        assert!(!a.take(&change(5, 4, true)));
        assert_eq!(a.duplicates_dropped, 1);
        // A state of revision 6 with no change 5 or 6 taken: both lost.
        a.revisions_upto(6);
        assert_eq!(a.lost_revisions, vec![[2, 3], [5, 6]]);
        assert_eq!((a.changes, a.applied, a.refused), (3, 2, 1));
        assert!(!a.whole());
        let mut clean = ParamAccount::default();
        for i in 0..10 {
            clean.take(&change(i, i as u32 + 1, true));
        }
        clean.revisions_upto(10);
        assert!(clean.whole(), "{clean:?}");
    }

    #[test]
    fn a_restarted_recorder_reads_its_accounting_from_the_file() {
        let mut text = igc::log::PARAMS_CSV_HEADER.to_string();
        for m in [change(0, 1, true), change(1, 1, false), change(3, 2, true)] {
            text.push_str(&igc::log::params_csv_line(&m));
        }
        text.push_str("0.5,3,k_v"); // cut by a kill
        let a = account_of(&text);
        assert_eq!((a.changes, a.next_seq, a.last_rev, a.lost), (3, 4, 2, 1));
        assert_eq!(a.lost_seq, vec![[2, 2]]);
        assert_eq!(a.revisions_lost, 0);
    }
}
