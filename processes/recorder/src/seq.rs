//! Sequence accounting per topic: which samples the recorder got, which are missing (and no
//! others), which of those its own queue lost, duplicates and reordered samples, publisher
//! restarts (incarnations), failsafe bits, and for derived topics which states no sample was
//! computed from.
//!
//! A publisher numbers its samples 0, 1, 2, ..., and a full queue overwrites its oldest sample
//! (iceoryx2 safe overflow) and delivers the rest in order. So a hole between two samples one
//! recorder took is exactly what its queue lost (`lost`); a hole before the first sample a
//! recorder took (a restarted recorder) was published while no recorder was there to queue it:
//! missing, not lost. Incarnations are told apart by iceoryx2's publisher id, so a publisher
//! restarted while the recorder's queue overflowed is still seen as a restart.
//!
//! Pure bookkeeping (no I/O), serialised to `recorder.json` and read back by a restarted
//! recorder, which carries on from the last flush.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// At most this many gap ranges (and as many lost ranges) are kept per incarnation (then
/// `gaps_truncated`, `lost_truncated`); the counts stay exact.
pub const MAX_GAPS: usize = 10_000;

/// One sample as the accounting sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Taken {
    pub seq: u64,
    /// Monotonic publish stamp, ns.
    pub stamp_ns: u64,
    /// Plant time of the sample, s.
    pub t: f64,
    /// iceoryx2's id of the publisher that sent it (`None`: unknown; a restart is then told by
    /// `seq` going back with a newer stamp).
    pub publisher: Option<u128>,
}

/// Samples the recorder's queue lost: sequence numbers `from..=to`, and the plant times of the
/// samples taken just before and just after them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LostRange {
    pub from: u64,
    pub to: u64,
    /// s; `None` when the hole opens an incarnation.
    pub t_before: Option<f64>,
    /// s
    pub t_after: f64,
}

impl LostRange {
    pub fn len(&self) -> u64 {
        self.to - self.from + 1
    }
}

/// A publisher id as 32 hex digits in JSON (a `u128` does not fit a JSON number).
mod hex_id {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(id: &Option<u128>, s: S) -> Result<S::Ok, S::Error> {
        match id {
            Some(id) => s.serialize_str(&format!("{id:032x}")),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<u128>, D::Error> {
        let text: Option<String> = Option::deserialize(d)?;
        text.map(|t| u128::from_str_radix(&t, 16).map_err(serde::de::Error::custom))
            .transpose()
    }
}

/// One run of a publisher: its `seq` counts up from where it (re)started.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Incarnation {
    /// iceoryx2's id of the publisher (absent in reports that predate it).
    #[serde(default, with = "hex_id", skip_serializing_if = "Option::is_none")]
    pub publisher: Option<u128>,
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
    /// The missing samples the recorder's own queue lost (the rest were published while no
    /// recorder was subscribed), and where.
    #[serde(default)]
    pub lost: u64,
    #[serde(default)]
    pub lost_intervals: Vec<LostRange>,
    #[serde(default)]
    pub lost_truncated: bool,
    /// A sequence number seen twice.
    pub duplicates: u64,
    /// A sequence number that came after a higher one (it is no longer missing).
    pub reordered: u64,
    pub first_stamp_ns: u64,
    pub last_stamp_ns: u64,
    /// Plant time of the last (highest) sample, s.
    #[serde(default)]
    pub last_t: Option<f64>,
}

/// Removes `seq` from sorted, disjoint, inclusive ranges; true if it was in one.
fn remove_from_ranges(ranges: &mut Vec<[u64; 2]>, seq: u64) -> bool {
    let i = ranges.partition_point(|g| g[1] < seq);
    let Some([from, to]) = ranges.get(i).copied() else {
        return false;
    };
    if from > seq {
        return false;
    }
    match (from == seq, to == seq) {
        (true, true) => {
            ranges.remove(i);
        }
        (true, false) => ranges[i][0] = seq + 1,
        (false, true) => ranges[i][1] = seq - 1,
        (false, false) => {
            ranges[i][1] = seq - 1;
            ranges.insert(i + 1, [seq + 1, to]);
        }
    }
    true
}

/// The same for lost ranges: the sample that came late (plant time `t`) bounds both halves.
fn remove_from_lost(ranges: &mut Vec<LostRange>, seq: u64, t: f64) -> bool {
    let i = ranges.partition_point(|g| g.to < seq);
    let Some(r) = ranges.get(i).copied() else {
        return false;
    };
    if r.from > seq {
        return false;
    }
    let before = LostRange {
        to: seq.wrapping_sub(1),
        t_after: t,
        ..r
    };
    let after = LostRange {
        from: seq + 1,
        t_before: Some(t),
        ..r
    };
    match (r.from == seq, r.to == seq) {
        (true, true) => {
            ranges.remove(i);
        }
        (true, false) => ranges[i] = after,
        (false, true) => ranges[i] = before,
        (false, false) => {
            ranges[i] = before;
            ranges.insert(i + 1, after);
        }
    }
    true
}

impl Incarnation {
    /// The first sample of a publisher run. `lost`: its earlier samples, if any, were lost by
    /// this recorder's queue (it was subscribed when they were published).
    fn start(x: &Taken, lost: bool) -> Incarnation {
        let mut inc = Incarnation {
            publisher: x.publisher,
            first: x.seq,
            last: x.seq,
            count: 1,
            first_stamp_ns: x.stamp_ns,
            last_stamp_ns: x.stamp_ns,
            last_t: Some(x.t),
            ..Incarnation::default()
        };
        if x.seq > 0 {
            inc.add_gap(0, x.seq - 1);
            if lost {
                inc.add_lost(LostRange {
                    from: 0,
                    to: x.seq - 1,
                    t_before: None,
                    t_after: x.t,
                });
            }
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

    fn add_lost(&mut self, r: LostRange) {
        self.lost += r.len();
        if self.lost_intervals.len() < MAX_GAPS {
            self.lost_intervals.push(r);
        } else {
            self.lost_truncated = true;
        }
    }

    /// Counts sample `x`; returns how many samples just before it are missing. `lost`: a hole
    /// it reveals was lost by this recorder's queue.
    fn see(&mut self, x: &Taken, lost: bool) -> u64 {
        self.count += 1;
        self.publisher = self.publisher.or(x.publisher);
        if x.seq > self.last {
            let missing = x.seq - self.last - 1;
            if missing > 0 {
                self.add_gap(self.last + 1, x.seq - 1);
                if lost {
                    self.add_lost(LostRange {
                        from: self.last + 1,
                        to: x.seq - 1,
                        t_before: self.last_t,
                        t_after: x.t,
                    });
                }
            }
            self.last = x.seq;
            self.last_stamp_ns = x.stamp_ns;
            self.last_t = Some(x.t);
            return missing;
        }
        // At or below the highest: fills a gap (reordered) or was seen already (duplicate).
        if remove_from_ranges(&mut self.gaps, x.seq) {
            self.reordered += 1;
            self.missing -= 1;
            if remove_from_lost(&mut self.lost_intervals, x.seq, x.t) {
                self.lost -= 1;
            }
            self.first = self.first.min(x.seq);
        } else if self.gaps_truncated && x.seq < self.first {
            // Below the first seq with the gap list full: not knowable; call it reordered.
            self.reordered += 1;
        } else {
            self.duplicates += 1;
        }
        0
    }

    /// Does `x` belong to this run of the publisher?
    fn continues_with(&self, x: &Taken) -> bool {
        match (self.publisher, x.publisher) {
            (Some(a), Some(b)) => a == b,
            // A restart sets `seq` back, with newer stamps.
            _ => !(x.seq <= self.last && x.stamp_ns > self.last_stamp_ns),
        }
    }
}

/// What [`SeqCheck::see`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    /// The publisher restarted: this sample starts a new incarnation.
    pub new_incarnation: bool,
    /// Samples of the publisher just before this one that never reached the recorder (lost or
    /// published before it subscribed).
    pub missing_before: u64,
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
    /// The missing samples the recorder's queue lost (overwritten while it was too slow or
    /// stopped), every incarnation's ranges in order; `missing - lost` were published while no
    /// recorder was subscribed.
    #[serde(default)]
    pub lost: u64,
    #[serde(default)]
    pub lost_intervals: Vec<LostRange>,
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
    /// This recorder process took a sample of the topic: a hole after it is a loss of its own
    /// queue (not carried over to a restarted recorder).
    #[serde(skip)]
    taken_here: bool,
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

    pub fn see(&mut self, x: Taken) -> Seen {
        self.count += 1;
        if self.count == 1 {
            self.first_stamp_ns = x.stamp_ns;
            self.first = Some(x.seq);
        }
        self.last_stamp_ns = self.last_stamp_ns.max(x.stamp_ns);
        if self.count > 1 && x.stamp_ns > self.first_stamp_ns {
            self.rate_hz =
                (self.count - 1) as f64 * 1e9 / (self.last_stamp_ns - self.first_stamp_ns) as f64;
        }
        let lost = self.taken_here;
        self.taken_here = true;
        let seen = match self.incarnations.last_mut() {
            Some(inc) if inc.continues_with(&x) => {
                let before = (inc.missing, inc.lost, inc.duplicates + inc.reordered);
                let missing_before = inc.see(&x, lost);
                self.missing = self.missing + inc.missing - before.0;
                self.lost = self.lost + inc.lost - before.1;
                self.duplicates_or_reordered += inc.duplicates + inc.reordered - before.2;
                Seen {
                    new_incarnation: false,
                    missing_before,
                }
            }
            previous => {
                let inc = Incarnation::start(&x, lost);
                self.missing += inc.missing;
                self.lost += inc.lost;
                let seen = Seen {
                    new_incarnation: previous.is_some(),
                    missing_before: inc.missing,
                };
                self.incarnations.push(inc);
                seen
            }
        };
        self.last = self.incarnations.last().map(|i| i.last);
        seen
    }

    /// Counts the bits of a sample's failsafe code.
    pub fn see_failsafe(&mut self, code: igc::failsafe::Code) {
        if code == 0 {
            return;
        }
        if let Some(counts) = &mut self.failsafe {
            for bit in 0..igc::failsafe::Code::BITS as usize {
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

    /// Fills the derived keys (`gaps` and `lost_intervals` of every incarnation, uncovered
    /// sources below `until`).
    pub fn update_report(&mut self, until: u64) {
        self.gaps = self
            .incarnations
            .iter()
            .flat_map(|i| i.gaps.iter().copied())
            .collect();
        self.lost_intervals = self
            .incarnations
            .iter()
            .flat_map(|i| i.lost_intervals.iter().copied())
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

    /// Sample `seq` published at `stamp` (ns), plant time `seq` ms, publisher unknown.
    fn at(seq: u64, stamp: u64) -> Taken {
        Taken {
            seq,
            stamp_ns: stamp,
            t: seq as f64 * 1e-3,
            publisher: None,
        }
    }

    fn check(seqs: &[u64]) -> SeqCheck {
        let mut c = SeqCheck::new(false, None);
        for (i, &s) in seqs.iter().enumerate() {
            c.see(at(s, 1000 + i as u64));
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
        // 0 and 1 came before the first sample this recorder took: missing, not lost.
        assert_eq!(c.lost, 4);
        assert_eq!(
            c.lost_intervals,
            vec![
                LostRange {
                    from: 4,
                    to: 6,
                    t_before: Some(0.003),
                    t_after: 0.007
                },
                LostRange {
                    from: 9,
                    to: 9,
                    t_before: Some(0.008),
                    t_after: 0.010
                },
            ]
        );
    }

    /// A subscriber queue of `depth` samples with safe overflow: a full queue drops its oldest.
    struct Queue {
        depth: usize,
        samples: std::collections::VecDeque<u64>,
    }

    impl Queue {
        fn publish(&mut self, seq: u64) {
            if self.samples.len() == self.depth {
                self.samples.pop_front();
            }
            self.samples.push_back(seq);
        }
    }

    #[test]
    fn what_an_overflowing_queue_overwrote_is_counted_exactly() {
        // States at 1 kHz; the recorder takes everything up to 999, then stops for 10 s while
        // 10 000 states are published into its 4096-sample queue, then drains and carries on.
        let mut q = Queue {
            depth: 4096,
            samples: Default::default(),
        };
        let mut c = SeqCheck::new(false, None);
        let take = |q: &mut Queue, c: &mut SeqCheck| {
            while let Some(seq) = q.samples.pop_front() {
                c.see(at(seq, 1_000_000 * seq));
            }
        };
        for seq in 0..1000 {
            q.publish(seq);
            take(&mut q, &mut c);
        }
        for seq in 1000..11_000 {
            q.publish(seq);
        }
        take(&mut q, &mut c);
        for seq in 11_000..12_000 {
            q.publish(seq);
            take(&mut q, &mut c);
        }
        c.update_report(0);
        assert_eq!(c.lost, 10_000 - 4096);
        assert_eq!(c.missing, c.lost);
        assert_eq!(c.count, 12_000 - c.lost);
        assert_eq!(
            c.lost_intervals,
            vec![LostRange {
                from: 1000,
                to: 1000 + 10_000 - 4096 - 1,
                t_before: Some(0.999),
                t_after: (1000 + 10_000 - 4096) as f64 * 1e-3,
            }]
        );
        assert_eq!(c.duplicates_or_reordered, 0);
        assert_eq!(c.incarnations.len(), 1);
    }

    #[test]
    fn a_restart_during_an_overflow_is_told_by_the_publisher_id() {
        let sample = |publisher, seq, stamp| Taken {
            seq,
            stamp_ns: stamp,
            t: stamp as f64 * 1e-9,
            publisher: Some(publisher),
        };
        let mut c = SeqCheck::new(false, None);
        for seq in 0..=500 {
            c.see(sample(7, seq, seq));
        }
        // The queue overflowed while the publisher restarted: the first sample of the new one
        // the recorder takes has a higher seq than the old one's last (seq alone cannot tell).
        let seen = c.see(sample(8, 700, 10_000));
        assert!(seen.new_incarnation);
        assert_eq!(seen.missing_before, 700);
        c.see(sample(8, 701, 10_001));
        c.update_report(0);
        assert_eq!(c.incarnations.len(), 2);
        assert_eq!(c.incarnations[1].gaps, vec![[0, 699]]);
        assert_eq!((c.lost, c.missing), (700, 700));
        assert_eq!(c.incarnations[1].publisher, Some(8));
        // Without the ids it would have read as one run with a hole.
        let mut blind = SeqCheck::new(false, None);
        for seq in 0..=500 {
            blind.see(at(seq, seq));
        }
        assert!(!blind.see(at(700, 10_000)).new_incarnation);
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
            assert!(!c.see(at(seq, stamp)).new_incarnation);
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
            c.see(at(seq, stamp));
        }
        c.update_report(0);
        assert_eq!(c.gaps, vec![[1, 3], [5, 8]]);
        assert_eq!((c.missing, c.lost), (7, 7));
        // The late sample bounds both halves of the lost range.
        let bounds: Vec<_> = c
            .lost_intervals
            .iter()
            .map(|r| (r.from, r.to, r.t_before, r.t_after))
            .collect();
        assert_eq!(
            bounds,
            vec![(1, 3, Some(0.0), 0.004), (5, 8, Some(0.004), 9.0 * 1e-3)]
        );
    }

    #[test]
    fn a_restart_starts_a_new_incarnation_with_its_own_gaps() {
        let mut c = SeqCheck::new(false, None);
        let mut t = 0;
        let mut see = |c: &mut SeqCheck, s| {
            t += 1;
            c.see(at(s, t))
        };
        for s in [0, 1, 2, 4] {
            assert!(!see(&mut c, s).new_incarnation);
        }
        // Restarted: seq back to 0, newer stamps.
        assert!(see(&mut c, 0).new_incarnation);
        for s in [1, 3] {
            assert!(!see(&mut c, s).new_incarnation);
        }
        // Restarted again, and its first two samples were lost.
        assert!(see(&mut c, 2).new_incarnation);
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
        // The recorder was there all along: every hole is its queue's loss.
        assert_eq!(c.lost, 4);
        assert_eq!(c.duplicates_or_reordered, 0);
    }

    #[test]
    fn a_duplicate_of_seq_0_is_not_a_restart() {
        let mut c = SeqCheck::new(false, None);
        assert!(!c.see(at(0, 5)).new_incarnation);
        assert!(!c.see(at(0, 5)).new_incarnation);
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
        c.see_failsafe(igc::failsafe::GEOFENCE | 0x1000);
        let f = c.failsafe.as_ref().unwrap();
        assert_eq!(f["setpoint-stale"], 2);
        assert_eq!(f["descent"], 1);
        assert_eq!(f["link-lost"], 0);
        assert_eq!(f["geofence"], 1);
        assert_eq!(
            f["bit12"], 1,
            "a bit without a name is counted by its number"
        );
    }

    #[test]
    fn the_report_survives_a_round_trip_through_json() {
        let mut c = SeqCheck::new(true, Some(10));
        for (s, t) in [(0, 1), (1, 2), (3, 3)] {
            c.see(Taken {
                publisher: Some(u128::MAX - 5),
                ..at(s, t)
            });
            c.see_source(s * 10);
        }
        c.update_report(50);
        let text = serde_json::to_string(&c).unwrap();
        assert!(text.contains("\"publisher\":\"fffffffffffffffffffffffffffffffa\""));
        let mut back: SeqCheck = serde_json::from_str(&text).unwrap();
        assert_eq!(back.incarnations, c.incarnations);
        assert_eq!(back.uncovered_source, Some(vec![[20, 29], [40, 49]]));
        // And it carries on: the restarted recorder's next sample is judged against it. What
        // was published while no recorder ran is missing, not lost; later holes are losses.
        for s in [5, 7] {
            back.see(Taken {
                publisher: Some(u128::MAX - 5),
                ..at(s, 9 + s)
            });
        }
        back.update_report(0);
        assert_eq!(back.incarnations.len(), 1);
        assert_eq!(back.gaps, vec![[2, 2], [4, 4], [6, 6]]);
        assert_eq!((back.missing, back.lost), (3, 2));
        let lost: Vec<_> = back.lost_intervals.iter().map(|r| r.from).collect();
        assert_eq!(lost, vec![2, 6]);
    }
}
