//! Joins the samples of the four topics into `log.csv` rows.
//!
//! Row `k` (for every `log_every`-th state) is state `k`, the applied wrench of state `k + 1`,
//! and the field, setpoint and actuator computed for it:
//! - lockstep: exactly the samples the in-process loop used (field and setpoint computed from
//!   state `outer_base(k)`, actuator from state `k`), so the log is bit-identical to `sim`;
//! - real time: the newest sample computed from a state at or before `k`, joined once states
//!   beyond `k + bound` arrived (or at the stop), so that one published a little after state
//!   `k + 1` is not missed.
//!
//! In lockstep a missing sample is waited for only while it can still come: once the topic has
//! a newer sample (one publisher per topic, delivered in order) or states beyond `k + bound`
//! arrived, or at the stop, the row takes the newest sample at or before the wanted one instead
//! (as real time does) and counts as degraded. States beyond `k + bound` count only where the
//! chain held the plant for that topic (`FaultScript::paces`): behind a node the scenario's
//! script freezes, its producers are not waited for and may fall behind the plant, late but
//! not lost, and the row waits for them as `sim` has them.
//!
//! Like a flight data recorder, the log has a row for every logging instant whose state `k` and
//! next state `k + 1` reached the recorder, t = 0 included. A topic with no sample to show (none
//! computed yet, e.g. the inner loop has not answered state 0, or the one that applied was lost
//! from the recorder's queue) leaves its columns NaN, and the row counts as partial. A row
//! whose state or next state never reached the recorder cannot be made: it is counted in
//! `rows_lost`, with its interval.

use igc::fault::{FaultScript, Topic};
use igc::log::LogRow;
use igc::msg::{ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc_runtime::args::{Clock, Schedule};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use igc_runtime::error::Res;

/// At most this many intervals of lost rows are kept (the count stays exact).
pub const MAX_INTERVALS: usize = 10_000;

/// Rows the log could not have: log instants `from..=to` (state sequence numbers, every
/// `log_every`-th), plant time `t_from..=t_to` (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RowsLost {
    pub from: u64,
    pub to: u64,
    pub rows: u64,
    pub t_from: f64,
    pub t_to: f64,
}

/// Partial rows per topic whose columns they lack.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ByTopic {
    pub field: u64,
    pub setpoint: u64,
    pub actuator: u64,
}

/// The joiner's counts, as `recorder.json` shows them (carried on by a restarted recorder).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RowCounts {
    /// Rows written, and those joined with an older sample because theirs never came.
    pub rows: u64,
    pub degraded_rows: u64,
    /// Rows written with a topic's columns NaN (no sample of it to show), by topic.
    #[serde(default)]
    pub partial_rows: u64,
    #[serde(default)]
    pub partial_rows_by_topic: ByTopic,
    /// Log instants without a row: their state or next state never reached a recorder (lost
    /// from its queue, or published while none ran).
    #[serde(default)]
    pub rows_lost: u64,
    #[serde(default)]
    pub rows_lost_intervals: Vec<RowsLost>,
    #[serde(default)]
    pub rows_lost_truncated: bool,
    /// The next state sequence number a row would be made of.
    pub next_row: u64,
}

/// What a row shows of a derived topic.
#[derive(Debug, Clone, Copy)]
enum Pick<T> {
    /// The sample it wants.
    Exact(T),
    /// Lockstep: an older one, since the wanted one never came.
    Older(T),
    /// Nothing to show: none computed yet, or the one that applied was lost.
    Unknown,
}

impl<T: Copy> Pick<T> {
    fn sample(&self) -> Option<T> {
        match self {
            Pick::Exact(v) | Pick::Older(v) => Some(*v),
            Pick::Unknown => None,
        }
    }
}

/// The samples of one derived topic by the state they were computed from (`source_seq`), and
/// the source ranges `[lo, hi)` around samples the recorder's queue lost: between the sources
/// of the samples taken just before and just after the hole, the applying sample is not known.
struct Track<T> {
    by_source: BTreeMap<u64, T>,
    holes: Vec<[u64; 2]>,
    last_source: Option<u64>,
}

impl<T: Copy> Track<T> {
    fn new() -> Track<T> {
        Track {
            by_source: BTreeMap::new(),
            holes: Vec::new(),
            last_source: None,
        }
    }

    /// `gap_before`: samples just before this one never reached the recorder.
    fn insert(&mut self, source: u64, v: T, gap_before: bool) {
        if let (true, Some(lo)) = (gap_before, self.last_source) {
            if lo < source {
                self.holes.push([lo, source]);
            }
        }
        self.last_source = Some(self.last_source.map_or(source, |s| s.max(source)));
        self.by_source.insert(source, v);
    }

    fn newest_at_or_before(&self, k: u64) -> Option<T> {
        self.by_source.range(..=k).next_back().map(|(_, v)| *v)
    }

    /// Real time: the newest sample computed from a state at or before `k`, unless a lost one
    /// may have been newer.
    fn realtime(&self, k: u64) -> Pick<T> {
        if self.holes.iter().any(|h| h[0] <= k && k < h[1]) {
            return Pick::Unknown;
        }
        self.newest_at_or_before(k)
            .map_or(Pick::Unknown, Pick::Exact)
    }

    /// Lockstep: the sample computed from `want`; once it cannot come any more (`gone`, or the
    /// topic has a newer one), the newest before it. `Err(())`: wait.
    fn lockstep(&self, want: u64, gone: bool) -> Result<Pick<T>, ()> {
        if let Some(v) = self.by_source.get(&want) {
            return Ok(Pick::Exact(*v));
        }
        if self.holes.iter().any(|h| h[0] < want && want < h[1]) {
            return Ok(Pick::Unknown);
        }
        let newer = self.by_source.range(want + 1..).next().is_some();
        if gone || newer {
            Ok(self
                .newest_at_or_before(want)
                .map_or(Pick::Unknown, Pick::Older))
        } else {
            Err(())
        }
    }

    /// Drops what no later row can use: samples older than the newest at or before `keep`,
    /// holes ending at or before it.
    fn prune(&mut self, keep: u64) {
        if let Some(&newest) = self.by_source.range(..=keep).next_back().map(|(k, _)| k) {
            self.by_source = self.by_source.split_off(&newest);
        }
        self.holes.retain(|h| h[1] > keep);
    }
}

/// Columns of a topic with nothing to show: NaN (the mode column 0, its value before the
/// field is computed).
fn unknown_field() -> FieldMsg {
    let nan = f64::NAN;
    FieldMsg {
        f: [nan; 3],
        d: [nan; 3],
        r_star: [nan; 3],
        s_star: nan,
        obs_dist: nan,
        ..FieldMsg::default()
    }
}

fn unknown_setpoint() -> SetpointMsg {
    let nan = f64::NAN;
    SetpointMsg {
        o_d: [nan; 4],
        z_p: [nan; 3],
        z_v: [nan; 3],
        z_vi: [nan; 3],
        v_pv: nan,
        ..SetpointMsg::default()
    }
}

fn unknown_actuator() -> ActuatorMsg {
    let nan = f64::NAN;
    ActuatorMsg {
        z_o: [nan; 3],
        z_w: [nan; 3],
        z_wi: [nan; 3],
        v_ow: nan,
        ..ActuatorMsg::default()
    }
}

/// The row of state `x` (next state `x_next`), the state the set flew on for it (`flown`:
/// `x` itself, or the estimate when the recorder gets the truth beside the states) and the
/// samples it shows (NaN columns for a `None`). A mode byte that is no mode is logged as
/// received: the raw byte in `mode`, the values as they came (an observer never refuses a
/// sample).
fn row_of(
    x: &StateMsg,
    x_next: &StateMsg,
    flown: &StateMsg,
    f: Option<FieldMsg>,
    s: Option<SetpointMsg>,
    a: Option<ActuatorMsg>,
) -> Res<LogRow> {
    let f = f.unwrap_or_else(unknown_field);
    let s = s.unwrap_or_else(unknown_setpoint);
    let a = a.unwrap_or_else(unknown_actuator);
    let field = FieldMsg { mode: 0, ..f }
        .sample()
        .ok_or("the field's follow mode does not read back")?;
    let inner = ActuatorMsg { mode: 0, ..a }
        .output()
        .ok_or("the actuator's torque mode does not read back")?;
    let mut row = igc::sim::log_row(&x.state(), &field, &s.setpoint(), &inner, &x_next.applied());
    row.mode = f.mode;
    // The field sample has no failsafe byte; the state's next state carries the plant's
    // failsafe over the step whose wrench the row shows.
    row.failsafe = x.failsafe | flown.failsafe | x_next.failsafe | s.failsafe | a.failsafe;
    row.phase = s.phase;
    // The `est_*` columns (with `[sensors]`): the state the set flew on. Over the bridge on a
    // peer's sensors (hil.state_filter = "estimator") the truth is the peer's own, and these
    // are the states themselves.
    (row.est_p, row.est_v, row.est_q) = (flown.p, flown.v, flown.q);
    Ok(row)
}

/// Where row `k`'s truths are ([`Joiner::truth_of`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TruthOf {
    Here,
    Coming,
    Lost,
}

/// Samples waiting to be joined into log rows.
pub struct Joiner {
    clock: Clock,
    schedule: Schedule,
    /// States beyond `k + bound` mean row `k`'s missing samples will not come (where the
    /// chain held the plant for them: `script`).
    bound: u64,
    /// The scenario's scripted faults.
    script: FaultScript,
    states: BTreeMap<u64, StateMsg>,
    /// The truth beside each state (`igc/truth`), when the states are the estimator's: the
    /// rows show the truth, the states in their `est_*` columns.
    truths: Option<BTreeMap<u64, StateMsg>>,
    fields: Track<FieldMsg>,
    setpoints: Track<SetpointMsg>,
    actuators: Track<ActuatorMsg>,
    pub counts: RowCounts,
    /// Derived samples computed from states older than this stamp belong to a previous plant
    /// incarnation and are not joined.
    epoch_stamp_ns: u64,
    line_buf: String,
    /// The columns of the log: the scenario's vehicle decides its rotor columns.
    pub layout: igc::log::Layout,
    /// The rows written since the caller last took them (the MCAP file's scene messages).
    pub made: Vec<LogRow>,
}

impl Joiner {
    pub fn new(clock: Clock, schedule: Schedule) -> Joiner {
        Joiner {
            clock,
            schedule,
            bound: 2 * schedule.divider.max(1),
            script: FaultScript::default(),
            states: BTreeMap::new(),
            truths: None,
            fields: Track::new(),
            setpoints: Track::new(),
            actuators: Track::new(),
            counts: RowCounts::default(),
            epoch_stamp_ns: 0,
            line_buf: String::with_capacity(32),
            layout: igc::log::Layout::default(),
            made: Vec::new(),
        }
    }

    /// The scenario's scripted faults (none by default).
    pub fn with_script(mut self, script: FaultScript) -> Joiner {
        self.script = script;
        self
    }

    /// The states are an estimate, the truth comes beside them ([`Joiner::truth`]).
    pub fn with_truth(mut self) -> Joiner {
        self.truths = Some(BTreeMap::new());
        self
    }

    /// Lockstep: can `topic`'s sample computed from state `want` (row `k`'s) no longer come?
    /// At the stop, or once states beyond `k + bound` came while the chain held the plant for
    /// that topic at some state from `want` on: its producer was waited for then, so it gave
    /// up on `want` (it died or was declared lost).
    fn gone(&self, topic: Topic, want: u64, k: u64, newest: u64, stop: bool) -> bool {
        if stop {
            return true;
        }
        if newest <= k + self.bound {
            return false;
        }
        let (dt, schedule) = (self.schedule.dt, &self.schedule);
        self.script.is_empty()
            || (want..newest - self.bound).any(|j| {
                self.script
                    .paces(topic, j as f64 * dt, dt, schedule.is_tick(j))
            })
    }

    /// The plant restarted (its `seq` went back): rows start again from its new states.
    pub fn new_state_incarnation(&mut self, first: &StateMsg) {
        self.states.clear();
        if let Some(truths) = &mut self.truths {
            // Its truths go before its states: the new plant's first may be here already.
            truths.retain(|_, t| t.header.stamp_ns >= first.header.stamp_ns);
        }
        self.fields = Track::new();
        self.setpoints = Track::new();
        self.actuators = Track::new();
        self.counts.next_row = first.header.seq;
        self.epoch_stamp_ns = first.header.stamp_ns;
    }

    pub fn state(&mut self, s: StateMsg) {
        if s.header.seq >= self.counts.next_row {
            self.states.insert(s.header.seq, s);
        }
    }

    /// The truth of a state ([`Joiner::with_truth`]; ignored otherwise). Kept whatever its
    /// `seq`: a restarted plant's first truths come before its first state, while the rows
    /// still count the old plant's (those of rows already made go with the next row).
    pub fn truth(&mut self, s: StateMsg) {
        if let Some(truths) = &mut self.truths {
            truths.insert(s.header.seq, s);
        }
    }

    /// `gap_before`: field samples just before this one never reached the recorder.
    pub fn field(&mut self, s: FieldMsg, gap_before: bool) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.fields.insert(s.header.source_seq, s, gap_before);
        }
    }

    pub fn setpoint(&mut self, s: SetpointMsg, gap_before: bool) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.setpoints.insert(s.header.source_seq, s, gap_before);
        }
    }

    pub fn actuator(&mut self, s: ActuatorMsg, gap_before: bool) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.actuators.insert(s.header.source_seq, s, gap_before);
        }
    }

    /// Counts the log instants among states `from..=to` as rows that cannot be made.
    fn lose_rows(&mut self, from: u64, to: u64) {
        let every = self.schedule.log_every.max(1);
        let first = from.div_ceil(every) * every;
        if first > to {
            return;
        }
        let last = to - to % every;
        let rows = (last - first) / every + 1;
        let c = &mut self.counts;
        c.rows_lost += rows;
        let dt = self.schedule.dt;
        let full = c.rows_lost_intervals.len() >= MAX_INTERVALS;
        match c.rows_lost_intervals.last_mut() {
            Some(r) if r.to + every == first => {
                r.to = last;
                r.rows += rows;
                r.t_to = last as f64 * dt;
            }
            _ if full => c.rows_lost_truncated = true,
            _ => c.rows_lost_intervals.push(RowsLost {
                from: first,
                to: last,
                rows,
                t_from: first as f64 * dt,
                t_to: last as f64 * dt,
            }),
        }
    }

    /// Appends every row that can be made now to `out` as complete CSV lines. `stop`: no more
    /// samples will come; everything left that has a next state is joined.
    pub fn join(&mut self, stop: bool, out: &mut String) -> Res<()> {
        loop {
            let Some((&first, _)) = self.states.iter().next() else {
                return Ok(());
            };
            // States below `next_row` are done; the ones up to `first` never came.
            if first > self.counts.next_row {
                self.lose_rows(self.counts.next_row, first - 1);
                self.counts.next_row = first;
            }
            let k = self.counts.next_row;
            let base = self.schedule.outer_base(k);
            if k.is_multiple_of(self.schedule.log_every) {
                let Some((&next_seq, _)) = self.states.range(k + 1..).next() else {
                    return Ok(()); // the next state is not here yet
                };
                let newest = *self.states.keys().next_back().unwrap_or(&k);
                let truth = self.truth_of(k, newest, stop);
                if truth == TruthOf::Coming {
                    return Ok(()); // published before its state: on its way
                }
                if next_seq == k + 1 && truth == TruthOf::Here {
                    match self.make_row(k, base, newest, stop)? {
                        Some(row) => {
                            row.write_line(&self.layout, &mut self.line_buf, out);
                            self.made.push(row);
                            self.counts.rows += 1;
                        }
                        None if stop => {}
                        None => return Ok(()), // wait: a sample may still come
                    }
                } else {
                    // State k + 1 (the row's applied wrench) or a truth never came.
                    self.lose_rows(k, k);
                }
            }
            let done = self.states.remove(&k).map_or(0, |s| s.header.stamp_ns);
            if let Some(truths) = &mut self.truths {
                // Up to this one, but not a restarted plant's (published after it: newer).
                truths.retain(|&j, t| j > k || t.header.stamp_ns > done);
            }
            let keep = base.min(k);
            self.fields.prune(keep);
            self.setpoints.prune(keep);
            self.actuators.prune(keep);
            self.counts.next_row = k + 1;
        }
    }

    /// Are truths `k` and `k + 1` (row `k`'s) here, on their way, or lost? `newest`: the newest
    /// state here; `stop`: no more samples will come. A truth is published before its state,
    /// so one missing once states beyond `k + bound` came was lost.
    fn truth_of(&self, k: u64, newest: u64, stop: bool) -> TruthOf {
        let Some(truths) = &self.truths else {
            return TruthOf::Here;
        };
        if truths.contains_key(&k) && truths.contains_key(&(k + 1)) {
            TruthOf::Here
        } else if stop || newest > k + self.bound {
            TruthOf::Lost
        } else {
            TruthOf::Coming
        }
    }

    /// Row `k`, or `None`: wait (lockstep: a sample may still come). `newest`: the newest state
    /// here; `stop`: no more samples will come.
    fn make_row(&mut self, k: u64, base: u64, newest: u64, stop: bool) -> Res<Option<LogRow>> {
        let (f, s, a) = match self.clock {
            Clock::Lockstep => {
                let gone = |topic, want| self.gone(topic, want, k, newest, stop);
                let (Ok(f), Ok(s), Ok(a)) = (
                    self.fields.lockstep(base, gone(Topic::Field, base)),
                    self.setpoints.lockstep(base, gone(Topic::Setpoint, base)),
                    self.actuators.lockstep(k, gone(Topic::Actuator, k)),
                ) else {
                    return Ok(None);
                };
                (f, s, a)
            }
            // A sample computed from a state at or before `k` may still be on its way.
            Clock::Realtime if !(stop || newest > k + self.bound) => return Ok(None),
            Clock::Realtime => (
                self.fields.realtime(k),
                self.setpoints.realtime(k),
                self.actuators.realtime(k),
            ),
        };
        let flown = &self.states[&k];
        let (x, x_next) = match &self.truths {
            Some(truths) => (&truths[&k], &truths[&(k + 1)]),
            None => (flown, &self.states[&(k + 1)]),
        };
        let row = row_of(x, x_next, flown, f.sample(), s.sample(), a.sample())?;
        let c = &mut self.counts;
        if matches!(f, Pick::Older(_)) || matches!(s, Pick::Older(_)) || matches!(a, Pick::Older(_))
        {
            c.degraded_rows += 1;
        }
        let unknown = [
            matches!(f, Pick::Unknown),
            matches!(s, Pick::Unknown),
            matches!(a, Pick::Unknown),
        ];
        if unknown.contains(&true) {
            c.partial_rows += 1;
            let by = &mut c.partial_rows_by_topic;
            for (n, u) in [&mut by.field, &mut by.setpoint, &mut by.actuator]
                .into_iter()
                .zip(unknown)
            {
                *n += u as u64;
            }
        }
        Ok(Some(row))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use igc::msg::Header;

    fn schedule() -> Schedule {
        Schedule {
            dt: 0.001,
            divider: 10,
            steps: 1000,
            log_every: 10,
        }
    }

    fn header(seq: u64, source: u64) -> Header {
        Header {
            t: source as f64 * 0.001,
            seq,
            stamp_ns: 1_000 + source,
            source_seq: source,
            source_stamp_ns: 1_000 + source,
        }
    }

    fn state(k: u64) -> StateMsg {
        StateMsg {
            header: header(k, k),
            q: [1.0, 0.0, 0.0, 0.0],
            p: [k as f64, 0.0, 0.0],
            ..StateMsg::default()
        }
    }

    fn field(base: u64) -> FieldMsg {
        FieldMsg {
            header: header(base / 10, base),
            f: [base as f64, 0.0, 0.0],
            ..FieldMsg::default()
        }
    }

    fn setpoint(base: u64) -> SetpointMsg {
        SetpointMsg {
            header: header(base / 10, base),
            o_d: [1.0, 0.0, 0.0, 0.0],
            z_p: [base as f64, 0.0, 0.0],
            ..SetpointMsg::default()
        }
    }

    fn actuator(k: u64) -> ActuatorMsg {
        ActuatorMsg {
            header: header(k, k),
            z_o: [k as f64, 0.0, 0.0],
            ..ActuatorMsg::default()
        }
    }

    fn rows(text: &str) -> Vec<LogRow> {
        igc::log::read_csv_from(
            format!(
                "{}{text}",
                igc::log::header_line(&igc::log::Layout::default())
            )
            .as_bytes(),
        )
        .unwrap()
    }

    /// Feeds states `0..=n` and, for each, the derived samples `keep` allows.
    fn run(clock: Clock, n: u64, keep: impl Fn(&str, u64) -> bool, stop: bool) -> (Joiner, String) {
        let mut j = Joiner::new(clock, schedule());
        let mut out = String::new();
        for k in 0..=n {
            j.state(state(k));
            if k < n {
                if k % 10 == 0 && keep("field", k) {
                    j.field(field(k), false);
                }
                if k % 10 == 0 && keep("setpoint", k) {
                    j.setpoint(setpoint(k), false);
                }
                if keep("actuator", k) {
                    j.actuator(actuator(k), false);
                }
            }
            j.join(false, &mut out).unwrap();
        }
        if stop {
            j.join(true, &mut out).unwrap();
        }
        (j, out)
    }

    #[test]
    fn every_input_present_gives_exact_rows() {
        let (j, out) = run(Clock::Lockstep, 100, |_, _| true, false);
        let r = rows(&out);
        assert_eq!(r.len(), 10);
        assert_eq!(j.counts.degraded_rows, 0);
        for (i, row) in r.iter().enumerate() {
            let k = (i * 10) as f64;
            assert_eq!(
                (row.p[0], row.field[0], row.z_p[0], row.z_o[0]),
                (k, k, k, k)
            );
        }
    }

    #[test]
    fn a_dead_outer_loop_does_not_stall_the_log() {
        // Setpoints stop after base 30: rows 40.. take setpoint 30 once states run 20 ahead.
        let (j, out) = run(
            Clock::Lockstep,
            200,
            |t, k| t != "setpoint" || k <= 30,
            false,
        );
        let r = rows(&out);
        // States up to 200 arrived: rows up to 200 - bound (20) are written.
        assert_eq!(
            r.last().unwrap().t,
            0.17,
            "{:?}",
            r.iter().map(|r| r.t).collect::<Vec<_>>()
        );
        assert_eq!(r.len(), 18);
        for row in &r {
            let base = row.p[0];
            assert_eq!(row.field[0], base);
            assert_eq!(row.z_p[0], base.min(30.0), "row {base}");
        }
        assert_eq!(j.counts.degraded_rows, 14);
        // At the stop the rest is joined too.
        let (_, out) = run(
            Clock::Lockstep,
            200,
            |t, k| t != "setpoint" || k <= 30,
            true,
        );
        assert_eq!(rows(&out).len(), 20);
    }

    #[test]
    fn a_newer_sample_on_the_topic_means_the_missing_one_never_comes() {
        // Actuator 50 lost: row 50 uses actuator 49 as soon as actuator 51 is here.
        let (j, out) = run(
            Clock::Lockstep,
            60,
            |t, k| t != "actuator" || k != 50,
            false,
        );
        let r = rows(&out);
        let row50 = r.iter().find(|r| r.p[0] == 50.0).expect("row 50");
        assert_eq!(row50.z_o[0], 49.0);
        assert_eq!(j.counts.degraded_rows, 1);
    }

    #[test]
    fn a_topic_with_no_sample_at_all_leaves_its_columns_nan() {
        let (j, out) = run(Clock::Lockstep, 100, |t, _| t != "setpoint", true);
        let r = rows(&out);
        assert_eq!(r.len(), 10, "every log instant has its row");
        for row in &r {
            assert!(row.z_p[0].is_nan() && row.v_pv.is_nan() && row.q_d[0].is_nan());
            assert_eq!(
                (row.p[0], row.field[0], row.z_o[0]),
                (row.p[0], row.p[0], row.p[0])
            );
        }
        assert_eq!(j.counts.next_row, 100, "no stall: every state was passed");
        assert_eq!(j.counts.partial_rows, 10);
        assert_eq!(
            j.counts.partial_rows_by_topic,
            ByTopic {
                field: 0,
                setpoint: 10,
                actuator: 0
            }
        );
    }

    #[test]
    fn the_first_row_is_t_0_when_the_first_command_comes_late() {
        // The inner loop answers state 3 first: rows 0 shows the state, the field, the
        // setpoint, the applied wrench, and NaN for the actuator's columns.
        for clock in [Clock::Lockstep, Clock::Realtime] {
            let (j, out) = run(clock, 30, |t, k| t != "actuator" || k >= 3, true);
            let r = rows(&out);
            let t: Vec<f64> = r.iter().map(|r| r.p[0]).collect();
            assert_eq!(t, vec![0.0, 10.0, 20.0], "{clock:?}");
            assert_eq!(r[0].t, 0.0);
            assert_eq!((r[0].field[0], r[0].z_p[0]), (0.0, 0.0));
            assert!(r[0].z_o[0].is_nan() && r[0].z_wi[2].is_nan() && r[0].v_ow.is_nan());
            assert!(r[0].u_t.is_finite(), "what the plant applied is known");
            assert_eq!(r[1].z_o[0], 10.0);
            assert_eq!(j.counts.partial_rows, 1, "{clock:?}");
            assert_eq!(j.counts.partial_rows_by_topic.actuator, 1);
            assert_eq!((j.counts.rows_lost, j.counts.degraded_rows), (0, 0));
        }
    }

    /// Lockstep with the outer loop frozen over states 100-399 (plant time 0.1-0.4 s): guidance
    /// is waited for by no one and falls 300 states behind the plant, its fields late, not
    /// lost; each row has the field it was computed from, as `sim` has it.
    fn behind_a_frozen_outer_loop(script: bool) -> (Joiner, Vec<LogRow>) {
        let freeze = igc::fault::FaultSpec {
            kind: igc::fault::FaultKind::Freeze,
            topic: None,
            node: Some(igc::fault::NodeKind::Outer),
            t_start: 0.1,
            t_end: Some(0.4),
            delay: None,
            value: None,
        };
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        if script {
            j = j.with_script(FaultScript::new(&[freeze]));
        }
        let mut out = String::new();
        for k in 0..=450 {
            j.state(state(k));
            if k == 400 {
                for base in (100..=400).step_by(10) {
                    j.field(field(base), false);
                }
            } else if k % 10 == 0 && !(100..400).contains(&k) {
                j.field(field(k), false);
            }
            if k % 10 == 0 && !(100..400).contains(&k) {
                j.setpoint(setpoint(k), false);
            }
            j.actuator(actuator(k), false);
            j.join(false, &mut out).unwrap();
        }
        (j, rows(&out))
    }

    #[test]
    fn behind_a_frozen_node_a_late_sample_is_waited_for_not_taken_as_lost() {
        let (j, r) = behind_a_frozen_outer_loop(true);
        assert_eq!(r.len(), 45, "rows 0-440");
        for row in &r {
            let base = (row.p[0] / 10.0).floor() * 10.0;
            assert_eq!(row.field[0], base, "row {}: its own field", row.p[0]);
            let frozen = (100.0..400.0).contains(&row.p[0]);
            let sp = if frozen { 90.0 } else { base };
            assert_eq!(
                row.z_p[0], sp,
                "row {}: the setpoint before the freeze",
                row.p[0]
            );
        }
        assert_eq!(
            j.counts.degraded_rows, 30,
            "the setpoints of the frozen outer loop"
        );
        // Without the script the late fields are taken as lost.
        let (_, r) = behind_a_frozen_outer_loop(false);
        assert_eq!(r[15].field[0], 90.0, "row 150: an older field");
    }

    #[test]
    fn a_sample_of_unknown_mode_is_logged_as_it_came() {
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in 0..=1 {
            j.state(state(k));
        }
        j.field(
            FieldMsg {
                mode: 9,
                ..field(0)
            },
            false,
        );
        j.setpoint(setpoint(0), false);
        j.actuator(
            ActuatorMsg {
                mode: 7,
                ..actuator(0)
            },
            false,
        );
        j.join(true, &mut out).unwrap();
        let r = rows(&out);
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].mode, r[0].z_o[0]), (9, 0.0));
    }

    #[test]
    fn lost_states_are_skipped() {
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in (0..=40).filter(|k| !(15..=21).contains(k)) {
            j.state(state(k));
            if k % 10 == 0 {
                j.field(field(k), false);
                j.setpoint(setpoint(k), false);
            }
            j.actuator(actuator(k), false);
            j.join(false, &mut out).unwrap();
        }
        let t: Vec<f64> = rows(&out).iter().map(|r| r.p[0]).collect();
        assert_eq!(
            t,
            vec![0.0, 10.0, 30.0],
            "row 20 has no state; 40 has no next state"
        );
        assert_eq!(j.counts.rows_lost, 1, "row 20, counted");
        assert_eq!(
            j.counts.rows_lost_intervals,
            vec![RowsLost {
                from: 20,
                to: 20,
                rows: 1,
                t_from: 0.02,
                t_to: 0.02
            }]
        );
    }

    #[test]
    fn the_failsafe_column_is_the_or_of_the_joined_samples() {
        use igc::failsafe::{COMMAND_STALE, FIELD_STALE, SETPOINT_STALE};
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in 0..=11 {
            let mut s = state(k);
            if k == 1 {
                s.failsafe = COMMAND_STALE;
            }
            j.state(s);
        }
        let mut sp = setpoint(0);
        sp.failsafe = FIELD_STALE;
        let mut a = actuator(0);
        a.failsafe = SETPOINT_STALE;
        j.field(field(0), false);
        j.setpoint(sp, false);
        j.actuator(a, false);
        for k in 1..10 {
            j.actuator(actuator(k), false);
        }
        j.field(field(10), false);
        j.setpoint(setpoint(10), false);
        j.actuator(actuator(10), false);
        j.join(false, &mut out).unwrap();
        let r = rows(&out);
        assert_eq!(r.len(), 2);
        assert_eq!(r[0].failsafe, COMMAND_STALE | FIELD_STALE | SETPOINT_STALE);
        assert_eq!(r[1].failsafe, 0);
    }

    #[test]
    fn real_time_joins_the_newest_at_or_before() {
        let (_, out) = run(
            Clock::Realtime,
            100,
            |t, k| t != "setpoint" || k <= 30,
            true,
        );
        let r = rows(&out);
        assert_eq!(r.len(), 10);
        assert_eq!(r[9].z_p[0], 30.0);
    }

    #[test]
    fn real_time_takes_a_sample_published_just_after_the_next_state() {
        let mut j = Joiner::new(Clock::Realtime, schedule());
        let mut out = String::new();
        for k in 0..=12 {
            j.state(state(k));
            if k < 10 {
                j.actuator(actuator(k), false);
            }
        }
        j.field(field(0), false);
        j.setpoint(setpoint(0), false);
        j.join(false, &mut out).unwrap();
        assert_eq!(rows(&out).len(), 0, "row 0 waits for states beyond 20");
        // The outer and inner loops answer state 10 after states 11 and 12 are out.
        j.field(field(10), false);
        j.setpoint(setpoint(10), false);
        j.actuator(actuator(10), false);
        for k in 13..=31 {
            j.state(state(k));
        }
        j.join(false, &mut out).unwrap();
        let r = rows(&out);
        assert_eq!(r.len(), 2);
        assert_eq!(
            (r[1].field[0], r[1].z_p[0], r[1].z_o[0]),
            (10.0, 10.0, 10.0)
        );
    }

    #[test]
    fn a_plant_restart_starts_the_rows_again() {
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in 0..=15 {
            j.state(state(k));
            j.actuator(actuator(k), false);
            if k % 10 == 0 {
                j.field(field(k), false);
                j.setpoint(setpoint(k), false);
            }
        }
        j.join(false, &mut out).unwrap();
        assert_eq!(rows(&out).len(), 2);
        let mut first = state(0);
        first.header.stamp_ns = 1_000_000;
        j.new_state_incarnation(&first);
        assert_eq!(j.counts.next_row, 0);
        // A late actuator of the old plant is not joined with the new states.
        j.actuator(actuator(14), false);
        assert!(j.actuators.by_source.is_empty());
    }

    /// With the truth beside the states (the set on its estimator): each row shows truth `k`,
    /// the applied wrench and failsafe of truth `k + 1`, the state (the estimate) in its
    /// `est_*` columns and its failsafe bits; a row waits for a truth still on its way, and a
    /// truth that never comes loses its row only.
    #[test]
    fn the_rows_show_the_truth_and_the_states_as_the_estimate() {
        use igc::failsafe::{ESTIMATOR_UNHEALTHY, GEOFENCE};
        let mut j = Joiner::new(Clock::Lockstep, schedule()).with_truth();
        let mut out = String::new();
        let truth = |k: u64| StateMsg {
            p: [1000.0 + k as f64, 0.0, 0.0],
            failsafe: if k == 11 { GEOFENCE } else { 0 },
            ..state(k)
        };
        let estimate = |k: u64| StateMsg {
            failsafe: if k == 30 { ESTIMATOR_UNHEALTHY } else { 0 },
            ..state(k)
        };
        for k in 0..=60 {
            // Truth 20 is lost; truth 41 comes late, after state 41.
            if k != 20 && k != 41 {
                j.truth(truth(k));
            }
            j.state(estimate(k));
            j.actuator(actuator(k), false);
            if k % 10 == 0 {
                j.field(field(k), false);
                j.setpoint(setpoint(k), false);
            }
            j.join(false, &mut out).unwrap();
            if k == 45 {
                // Row 40 waits for truth 41 (states are not yet `bound` beyond it).
                assert_eq!(j.counts.next_row, 40, "row 40 waits for its truths");
                j.truth(truth(41));
            }
        }
        j.join(true, &mut out).unwrap();
        let made: Vec<(f64, f64, u16)> = j
            .made
            .iter()
            .map(|r| (r.p[0], r.est_p[0], r.failsafe))
            .collect();
        assert_eq!(
            made,
            [
                (1000.0, 0.0, 0),
                (1010.0, 10.0, GEOFENCE),
                (1030.0, 30.0, ESTIMATOR_UNHEALTHY),
                (1040.0, 40.0, 0),
                (1050.0, 50.0, 0),
            ],
            "rows 0..50 (20 lost; 60 has no next state)"
        );
        assert_eq!(j.counts.rows_lost, 1, "row 20, whose truth never came");
    }

    /// A restarted plant publishes its first truth before its first state: a drain can take
    /// the truth while the old plant's rows are still being finished. It is kept for the new
    /// plant's first row.
    #[test]
    fn a_restarted_plants_first_truth_taken_before_its_state_makes_its_row() {
        let mut j = Joiner::new(Clock::Lockstep, schedule()).with_truth();
        let mut out = String::new();
        let feed = |j: &mut Joiner, s: StateMsg, truth_first: bool| {
            if truth_first {
                j.truth(s);
            }
            j.state(s);
            let k = s.header.seq;
            let restamped = |h: Header| Header {
                source_stamp_ns: s.header.stamp_ns,
                ..h
            };
            let mut a = actuator(k);
            a.header = restamped(a.header);
            j.actuator(a, false);
            if k.is_multiple_of(10) {
                let (mut f, mut sp) = (field(k), setpoint(k));
                (f.header, sp.header) = (restamped(f.header), restamped(sp.header));
                j.field(f, false);
                j.setpoint(sp, false);
            }
        };
        for k in 0..=35 {
            feed(&mut j, state(k), true);
        }
        j.join(false, &mut out).unwrap();
        let new = |k: u64| {
            let mut s = state(k);
            s.header.stamp_ns += 1_000_000;
            s.header.source_stamp_ns += 1_000_000;
            s
        };
        // The new plant's truth 0 comes, then (as the Taker does on a new incarnation) the old
        // rows are finished, then its state 0.
        j.truth(new(0));
        j.join(true, &mut out).unwrap();
        j.new_state_incarnation(&new(0));
        let made_before = j.made.len();
        for k in 0..=11 {
            if k > 0 {
                j.truth(new(k));
            }
            feed(&mut j, new(k), false);
            j.join(false, &mut out).unwrap();
        }
        j.join(true, &mut out).unwrap();
        let rows: Vec<f64> = j.made[made_before..].iter().map(|r| r.t).collect();
        assert_eq!(rows, [0.0, 0.01], "the new plant's rows 0 and 10");
    }
}
