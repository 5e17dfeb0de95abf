//! Sequence accounting per topic: which samples the recorder got, which are missing (and no
//! others), duplicates and reordered samples, publisher restarts (incarnations), failsafe bits,
//! and for derived topics which states no sample was computed from.
//!
//! Pure bookkeeping (no I/O), serialised to `recorder.json` and read back by a restarted
//! recorder, which carries on from the last flush.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// At most this many gap ranges are kept per incarnation (then `gaps_truncated`); the counts
/// stay exact.
pub const MAX_GAPS: usize = 10_000;

/// One run of a publisher: its `seq` counts up from where it (re)started.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Incarnation {
    /// First and last (highest) sequence number seen.
    pub first: u64,
    pub last: u64,
    pub count: u64,
    /// Missing sequence numbers as inclusive `[from, to]` ranges, in order. Starts at 0: a
    /// publisher's first samples that never reached the recorder are missing too.
    pub gaps: Vec<[u64; 2]>,
    #[serde(default)]
    pub gaps_truncated: bool,
    pub missing: u64,
    /// A sequence number seen twice.
    pub duplicates: u64,
    /// A sequence number that came after a higher one (it is no longer missing).
    pub reordered: u64,
    pub first_stamp_ns: u64,
    pub last_stamp_ns: u64,
}

impl Incarnation {
    fn start(seq: u64, stamp_ns: u64) -> Incarnation {
        let mut inc = Incarnation {
            first: seq,
            last: seq,
            count: 1,
            first_stamp_ns: stamp_ns,
            last_stamp_ns: stamp_ns,
            ..Incarnation::default()
        };
        if seq > 0 {
            inc.add_gap(0, seq - 1);
        }
        inc
    }

    fn add_gap(&mut self, from: u64, to: u64) {
        self.missing += to - from + 1;
        if self.gaps.len() < MAX_GAPS {
            self.gaps.push([from, to]);
        } else {
            self.gaps_truncated = true;
        }
    }

    fn see(&mut self, seq: u64, stamp_ns: u64) {
        self.count += 1;
        if seq > self.last {
            if seq > self.last + 1 {
                self.add_gap(self.last + 1, seq - 1);
            }
            self.last = seq;
            self.last_stamp_ns = stamp_ns;
            return;
        }
        // At or below the highest: fills a gap (reordered) or was seen already (duplicate).
        let i = self.gaps.partition_point(|g| g[1] < seq);
        match self.gaps.get(i).copied() {
            Some([from, to]) if from <= seq => {
                self.reordered += 1;
                self.missing -= 1;
                match (from == seq, to == seq) {
                    (true, true) => {
                        self.gaps.remove(i);
                    }
                    (true, false) => self.gaps[i][0] = seq + 1,
                    (false, true) => self.gaps[i][1] = seq - 1,
                    (false, false) => {
                        self.gaps[i][1] = seq - 1;
                        self.gaps.insert(i + 1, [seq + 1, to]);
                    }
                }
                self.first = self.first.min(seq);
            }
            // Below the first seq with the gap list full: not knowable; call it reordered.
            _ if self.gaps_truncated && seq < self.first => self.reordered += 1,
            _ => self.duplicates += 1,
        }
    }
}

/// What [`SeqCheck::see`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Seen {
    /// The next sample of the current incarnation (or a gap, duplicate, reordered one).
    Same,
    /// The publisher restarted: this sample starts a new incarnation.
    NewIncarnation,
}

/// Which state sequence numbers (`header.source_seq`) the samples of a derived topic cover:
/// each sample covers `step` states from its source (1 for `actuator`, `divider` for `field`
/// and `setpoint`). Kept as sorted, merged, inclusive ranges.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Coverage {
    pub step: u64,
    pub covered: Vec<[u64; 2]>,
}

impl Coverage {
    pub fn new(step: u64) -> Coverage {
        Coverage {
            step: step.max(1),
            covered: Vec::new(),
        }
    }

    pub fn cover(&mut self, source: u64) {
        let (from, to) = (source, source.saturating_add(self.step - 1));
        // Usual case: at or just past the end.
        if let Some(last) = self.covered.last_mut() {
            if from >= last[0] && from <= last[1].saturating_add(1) {
                last[1] = last[1].max(to);
                return;
            }
        }
        // The first range that ends at or after `from - 1`, and every following one that
        // starts at or before `to + 1`, merge with the new one.
        let i = self
            .covered
            .partition_point(|r| r[1].saturating_add(1) < from);
        let mut new = [from, to];
        let mut j = i;
        while j < self.covered.len() && self.covered[j][0] <= to.saturating_add(1) {
            new[0] = new[0].min(self.covered[j][0]);
            new[1] = new[1].max(self.covered[j][1]);
            j += 1;
        }
        self.covered.splice(i..j, [new]);
    }

    /// State sequence numbers in `[0, end)` no sample covers, as inclusive ranges.
    pub fn uncovered(&self, end: u64) -> Vec<[u64; 2]> {
        let mut out = Vec::new();
        let mut next = 0;
        for r in &self.covered {
            if r[0] >= end {
                break;
            }
            if r[0] > next {
                out.push([next, r[0] - 1]);
            }
            next = next.max(r[1] + 1);
        }
        if next < end {
            out.push([next, end - 1]);
        }
        out
    }
}

/// The bookkeeping of one topic, as `recorder.json` shows it.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct SeqCheck {
    /// Samples received (every incarnation).
    pub count: u64,
    /// First sequence number seen, and the highest of the current incarnation.
    pub first: Option<u64>,
    pub last: Option<u64>,
    /// Every incarnation's gaps, in order (see `incarnations` for which one each belongs to).
    pub gaps: Vec<[u64; 2]>,
    pub missing: u64,
    pub duplicates_or_reordered: u64,
    /// Monotonic stamps of the first and last sample, ns, and the rate between them, Hz.
    pub first_stamp_ns: u64,
    pub last_stamp_ns: u64,
    pub rate_hz: f64,
    /// One entry per publisher start: a sequence number at or below the highest seen with a
    /// newer stamp than any before (a restart sets `seq` back to 0).
    #[serde(default)]
    pub incarnations: Vec<Incarnation>,
    /// Samples carrying each failsafe bit (topics with a failsafe byte), by name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failsafe: Option<BTreeMap<String, u64>>,
    /// Derived topics: the state sequence numbers covered, and those below
    /// `source_checked_until` that no sample covers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<Coverage>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncovered_source: Option<Vec<[u64; 2]>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncovered_source_count: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_checked_until: Option<u64>,
}

impl SeqCheck {
    /// A topic with a failsafe byte and/or a source coverage of `step` states per sample.
    pub fn new(has_failsafe: bool, source_step: Option<u64>) -> SeqCheck {
        SeqCheck {
            failsafe: has_failsafe.then(|| {
                igc::failsafe::NAMES
                    .iter()
                    .map(|n| (n.to_string(), 0))
                    .collect()
            }),
            source: source_step.map(Coverage::new),
            ..SeqCheck::default()
        }
    }

    pub fn see(&mut self, seq: u64, stamp_ns: u64) -> Seen {
        self.count += 1;
        if self.count == 1 {
            self.first_stamp_ns = stamp_ns;
            self.first = Some(seq);
        }
        self.last_stamp_ns = self.last_stamp_ns.max(stamp_ns);
        if self.count > 1 && stamp_ns > self.first_stamp_ns {
            self.rate_hz =
                (self.count - 1) as f64 * 1e9 / (self.last_stamp_ns - self.first_stamp_ns) as f64;
        }
        let seen = match self.incarnations.last_mut() {
            Some(inc) if !(seq <= inc.last && stamp_ns > inc.last_stamp_ns) => {
                let (missing, dup) = (inc.missing, inc.duplicates + inc.reordered);
                inc.see(seq, stamp_ns);
                self.missing = self.missing + inc.missing - missing;
                self.duplicates_or_reordered += inc.duplicates + inc.reordered - dup;
                Seen::Same
            }
            previous => {
                let seen = if previous.is_some() {
                    Seen::NewIncarnation
                } else {
                    Seen::Same
                };
                let inc = Incarnation::start(seq, stamp_ns);
                self.missing += inc.missing;
                self.incarnations.push(inc);
                seen
            }
        };
        self.last = self.incarnations.last().map(|i| i.last);
        seen
    }

    /// Counts the bits of a sample's failsafe byte.
    pub fn see_failsafe(&mut self, code: u8) {
        if code == 0 {
            return;
        }
        if let Some(counts) = &mut self.failsafe {
            for bit in 0..8 {
                if code & (1 << bit) != 0 {
                    let name = igc::failsafe::NAMES
                        .get(bit)
                        .map_or_else(|| format!("bit{bit}"), |n| n.to_string());
                    *counts.entry(name).or_insert(0) += 1;
                }
            }
        }
    }

    pub fn see_source(&mut self, source_seq: u64) {
        if let Some(c) = &mut self.source {
            c.cover(source_seq);
        }
    }

    /// Fills the derived keys (`gaps` of every incarnation, uncovered sources below `until`).
    pub fn update_report(&mut self, until: u64) {
        self.gaps = self
            .incarnations
            .iter()
            .flat_map(|i| i.gaps.iter().copied())
            .collect();
        if let Some(c) = &self.source {
            let u = c.uncovered(until);
            self.uncovered_source_count = Some(u.iter().map(|r| r[1] - r[0] + 1).sum());
            self.uncovered_source = Some(u);
            self.source_checked_until = Some(until);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(seqs: &[u64]) -> SeqCheck {
        let mut c = SeqCheck::new(false, None);
        for (i, &s) in seqs.iter().enumerate() {
            c.see(s, 1000 + i as u64);
        }
        c.update_report(0);
        c
    }

    #[test]
    fn contiguous_has_nothing_missing() {
        let c = check(&[0, 1, 2, 3, 4]);
        assert_eq!(
            (c.count, c.first, c.last, c.missing),
            (5, Some(0), Some(4), 0)
        );
        assert_eq!(c.duplicates_or_reordered, 0);
        assert_eq!(c.incarnations.len(), 1);
        assert!(c.gaps.is_empty());
    }

    #[test]
    fn gaps_are_exact_ranges_and_the_missing_start_counts() {
        let c = check(&[2, 3, 7, 8, 10]);
        assert_eq!(c.gaps, vec![[0, 1], [4, 6], [9, 9]]);
        assert_eq!(c.missing, 6);
    }

    #[test]
    fn a_late_sample_fills_its_gap_and_a_duplicate_is_counted() {
        // Stamps in publish order: the late ones were published before the ones after them.
        let mut c = SeqCheck::new(false, None);
        for (seq, stamp) in [
            (0, 10),
            (1, 11),
            (5, 15),
            (3, 13),
            (3, 13),
            (2, 12),
            (4, 14),
        ] {
            assert_eq!(c.see(seq, stamp), Seen::Same);
        }
        c.update_report(0);
        assert_eq!(c.missing, 0, "{c:?}");
        assert!(c.gaps.is_empty());
        let inc = &c.incarnations[0];
        assert_eq!((inc.reordered, inc.duplicates), (3, 1));
        assert_eq!(c.duplicates_or_reordered, 4);
        // Filling the middle of a gap splits it.
        let mut c = SeqCheck::new(false, None);
        for (seq, stamp) in [(0, 0), (9, 9), (4, 4)] {
            c.see(seq, stamp);
        }
        c.update_report(0);
        assert_eq!(c.gaps, vec![[1, 3], [5, 8]]);
        assert_eq!(c.missing, 7);
    }

    #[test]
    fn a_restart_starts_a_new_incarnation_with_its_own_gaps() {
        let mut c = SeqCheck::new(false, None);
        let mut t = 0;
        let mut see = |c: &mut SeqCheck, s| {
            t += 1;
            c.see(s, t)
        };
        for s in [0, 1, 2, 4] {
            assert_eq!(see(&mut c, s), Seen::Same);
        }
        // Restarted: seq back to 0, newer stamps.
        assert_eq!(see(&mut c, 0), Seen::NewIncarnation);
        for s in [1, 3] {
            assert_eq!(see(&mut c, s), Seen::Same);
        }
        // Restarted again, and its first two samples were lost.
        assert_eq!(see(&mut c, 2), Seen::NewIncarnation);
        see(&mut c, 3);
        c.update_report(0);
        assert_eq!(c.incarnations.len(), 3);
        assert_eq!(c.incarnations[0].gaps, vec![[3, 3]]);
        assert_eq!(c.incarnations[1].gaps, vec![[2, 2]]);
        assert_eq!(c.incarnations[2].gaps, vec![[0, 1]]);
        assert_eq!(
            (c.first, c.last, c.count, c.missing),
            (Some(0), Some(3), 9, 4)
        );
        assert_eq!(c.gaps, vec![[3, 3], [2, 2], [0, 1]]);
        assert_eq!(c.duplicates_or_reordered, 0);
    }

    #[test]
    fn a_duplicate_of_seq_0_is_not_a_restart() {
        let mut c = SeqCheck::new(false, None);
        assert_eq!(c.see(0, 5), Seen::Same);
        assert_eq!(c.see(0, 5), Seen::Same);
        assert_eq!(c.incarnations.len(), 1);
        assert_eq!(c.duplicates_or_reordered, 1);
    }

    #[test]
    fn coverage_finds_the_states_no_sample_was_computed_from() {
        let mut c = Coverage::new(10);
        for s in [0, 10, 20, 50, 60, 40] {
            c.cover(s);
        }
        assert_eq!(c.covered, vec![[0, 29], [40, 69]]);
        assert_eq!(c.uncovered(100), vec![[30, 39], [70, 99]]);
        assert_eq!(c.uncovered(70), vec![[30, 39]]);
        assert_eq!(c.uncovered(0), Vec::<[u64; 2]>::new());
        let mut a = Coverage::new(1);
        for s in [5, 3, 4, 0, 1, 9] {
            a.cover(s);
        }
        assert_eq!(a.covered, vec![[0, 1], [3, 5], [9, 9]]);
        assert_eq!(a.uncovered(10), vec![[2, 2], [6, 8]]);
        // Filling the hole merges both sides.
        a.cover(2);
        a.cover(7);
        a.cover(6);
        a.cover(8);
        assert_eq!(a.covered, vec![[0, 9]]);
    }

    #[test]
    fn failsafe_bits_are_counted_by_name() {
        use igc::failsafe::{DESCENT, SETPOINT_STALE};
        let mut c = SeqCheck::new(true, Some(1));
        c.see_failsafe(0);
        c.see_failsafe(SETPOINT_STALE);
        c.see_failsafe(SETPOINT_STALE | DESCENT);
        c.see_failsafe(0x80);
        let f = c.failsafe.as_ref().unwrap();
        assert_eq!(f["setpoint-stale"], 2);
        assert_eq!(f["descent"], 1);
        assert_eq!(f["link-lost"], 0);
        assert_eq!(f["bit7"], 1);
    }

    #[test]
    fn the_report_survives_a_round_trip_through_json() {
        let mut c = SeqCheck::new(true, Some(10));
        for (s, t) in [(0, 1), (1, 2), (3, 3)] {
            c.see(s, t);
            c.see_source(s * 10);
        }
        c.update_report(50);
        let text = serde_json::to_string(&c).unwrap();
        let mut back: SeqCheck = serde_json::from_str(&text).unwrap();
        assert_eq!(back.incarnations, c.incarnations);
        assert_eq!(back.uncovered_source, Some(vec![[20, 29], [40, 49]]));
        // And it carries on: the restarted recorder's next sample is judged against it.
        back.see(5, 9);
        back.update_report(0);
        assert_eq!(back.gaps, vec![[2, 2], [4, 4]]);
    }
}
