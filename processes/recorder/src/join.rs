//! Joins the samples of the four topics into `log.csv` rows.
//!
//! Row `k` (for every `log_every`-th state) is state `k`, the applied wrench of state `k + 1`,
//! and the field, setpoint and actuator computed for it:
//! - lockstep: exactly the samples the in-process loop used (field and setpoint computed from
//!   state `outer_base(k)`, actuator from state `k`), so the log is bit-identical to `sim`;
//! - real time: the newest sample computed from a state at or before `k`.
//!
//! In lockstep a missing sample is waited for only while it can still come: once the topic has
//! a newer sample (one publisher per topic, delivered in order) or states beyond `k + bound`
//! arrived, or at the stop, the row takes the newest sample at or before the wanted one instead
//! (as real time does). A row is left out only when a topic has no usable sample at all, or when
//! its state or the next state never reached the recorder.

use igc::log::LogRow;
use igc::msg::{ActuatorMsg, FieldMsg, SetpointMsg, StateMsg};
use igc_runtime::args::{Clock, Schedule};
use std::collections::BTreeMap;

pub type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Samples waiting to be joined into log rows.
pub struct Joiner {
    clock: Clock,
    schedule: Schedule,
    /// States beyond `k + bound` mean row `k`'s missing samples will not come.
    bound: u64,
    states: BTreeMap<u64, StateMsg>,
    fields: BTreeMap<u64, FieldMsg>,
    setpoints: BTreeMap<u64, SetpointMsg>,
    actuators: BTreeMap<u64, ActuatorMsg>,
    /// The next state sequence number to make a row of.
    pub next_row: u64,
    /// Rows written; rows made with a stand-in (lockstep: a sample that never came).
    pub rows: u64,
    pub degraded_rows: u64,
    /// Derived samples computed from states older than this stamp belong to a previous plant
    /// incarnation and are not joined.
    epoch_stamp_ns: u64,
    line_buf: String,
}

fn newest_at_or_before<T: Copy>(m: &BTreeMap<u64, T>, k: u64) -> Option<T> {
    m.range(..=k).next_back().map(|(_, v)| *v)
}

/// Lockstep: the sample at `want`, or, once it cannot come any more, the newest before it.
/// `Err(())`: wait.
fn pick<T: Copy>(m: &BTreeMap<u64, T>, want: u64, lost: bool) -> Result<Option<(T, bool)>, ()> {
    if let Some(v) = m.get(&want) {
        return Ok(Some((*v, false)));
    }
    let newer = m.range(want + 1..).next().is_some();
    if lost || newer {
        Ok(newest_at_or_before(m, want).map(|v| (v, true)))
    } else {
        Err(())
    }
}

/// Drops entries older than the newest one at or before `k`.
fn prune_before<T>(m: &mut BTreeMap<u64, T>, k: u64) {
    if let Some(&keep) = m.range(..=k).next_back().map(|(key, _)| key) {
        let rest = m.split_off(&keep);
        *m = rest;
    }
}

impl Joiner {
    pub fn new(clock: Clock, schedule: Schedule) -> Joiner {
        Joiner {
            clock,
            schedule,
            bound: 2 * schedule.divider.max(1),
            states: BTreeMap::new(),
            fields: BTreeMap::new(),
            setpoints: BTreeMap::new(),
            actuators: BTreeMap::new(),
            next_row: 0,
            rows: 0,
            degraded_rows: 0,
            epoch_stamp_ns: 0,
            line_buf: String::with_capacity(32),
        }
    }

    /// The plant restarted (its `seq` went back): rows start again from its new states.
    pub fn new_state_incarnation(&mut self, first: &StateMsg) {
        self.states.clear();
        self.fields.clear();
        self.setpoints.clear();
        self.actuators.clear();
        self.next_row = first.header.seq;
        self.epoch_stamp_ns = first.header.stamp_ns;
    }

    pub fn state(&mut self, s: StateMsg) {
        if s.header.seq >= self.next_row {
            self.states.insert(s.header.seq, s);
        }
    }

    pub fn field(&mut self, s: FieldMsg) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.fields.insert(s.header.source_seq, s);
        }
    }

    pub fn setpoint(&mut self, s: SetpointMsg) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.setpoints.insert(s.header.source_seq, s);
        }
    }

    pub fn actuator(&mut self, s: ActuatorMsg) {
        if s.header.source_stamp_ns >= self.epoch_stamp_ns {
            self.actuators.insert(s.header.source_seq, s);
        }
    }

    /// Appends every row that can be made now to `out` as complete CSV lines. `stop`: no more
    /// samples will come; everything left that has a next state is joined.
    pub fn join(&mut self, stop: bool, out: &mut String) -> Res<()> {
        loop {
            // States below `next_row` are gone; a lost state is skipped once a later one is here.
            let Some((&first, _)) = self.states.iter().next() else {
                return Ok(());
            };
            self.next_row = self.next_row.max(first);
            let k = self.next_row;
            let base = self.schedule.outer_base(k);
            if k.is_multiple_of(self.schedule.log_every) {
                let Some((&next_seq, _)) = self.states.range(k + 1..).next() else {
                    return Ok(()); // the next state is not here yet
                };
                if next_seq == k + 1 {
                    let newest = *self.states.keys().next_back().unwrap_or(&k);
                    match self.make_row(k, base, stop || newest > k + self.bound)? {
                        Made::Row(row) => {
                            row.write_line(&mut self.line_buf, out);
                            self.rows += 1;
                        }
                        Made::Skip => {}
                        Made::Wait if stop => {}
                        Made::Wait => return Ok(()),
                    }
                }
                // else: state k + 1 never came (lost); the row cannot be made.
            }
            self.states.remove(&k);
            let keep = base.min(k);
            prune_before(&mut self.fields, keep);
            prune_before(&mut self.setpoints, keep);
            prune_before(&mut self.actuators, keep);
            self.next_row = k + 1;
        }
    }

    /// Row `k`, or wait (lockstep: a sample may still come), or leave the row out (a topic has
    /// no sample to use and will not get one).
    fn make_row(&mut self, k: u64, base: u64, lost: bool) -> Res<Made> {
        let x = self.states[&k];
        let x_next = self.states[&(k + 1)];
        let (f, s, a, degraded) = match self.clock {
            Clock::Lockstep => {
                let (Ok(f), Ok(s), Ok(a)) = (
                    pick(&self.fields, base, lost),
                    pick(&self.setpoints, base, lost),
                    pick(&self.actuators, k, lost),
                ) else {
                    return Ok(Made::Wait);
                };
                let (Some((f, df)), Some((s, ds)), Some((a, da))) = (f, s, a) else {
                    return Ok(Made::Skip);
                };
                (f, s, a, df || ds || da)
            }
            Clock::Realtime => match (
                newest_at_or_before(&self.fields, k),
                newest_at_or_before(&self.setpoints, k),
                newest_at_or_before(&self.actuators, k),
            ) {
                (Some(f), Some(s), Some(a)) => (f, s, a, false),
                _ => return Ok(Made::Skip),
            },
        };
        let field = f.sample().ok_or("field sample with an unknown mode")?;
        let inner = a.output().ok_or("actuator sample with an unknown mode")?;
        let mut row =
            igc::sim::log_row(&x.state(), &field, &s.setpoint(), &inner, &x_next.applied());
        // The field sample has no failsafe byte; the state's next state carries the plant's
        // failsafe over the step whose wrench the row shows.
        row.failsafe = x.failsafe | x_next.failsafe | s.failsafe | a.failsafe;
        if degraded {
            self.degraded_rows += 1;
        }
        Ok(Made::Row(Box::new(row)))
    }
}

enum Made {
    Row(Box<LogRow>),
    Wait,
    Skip,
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
        igc::log::read_csv_from(format!("{}{text}", igc::log::header_line()).as_bytes()).unwrap()
    }

    /// Feeds states `0..=n` and, for each, the derived samples `keep` allows.
    fn run(clock: Clock, n: u64, keep: impl Fn(&str, u64) -> bool, stop: bool) -> (Joiner, String) {
        let mut j = Joiner::new(clock, schedule());
        let mut out = String::new();
        for k in 0..=n {
            j.state(state(k));
            if k < n {
                if k % 10 == 0 && keep("field", k) {
                    j.field(field(k));
                }
                if k % 10 == 0 && keep("setpoint", k) {
                    j.setpoint(setpoint(k));
                }
                if keep("actuator", k) {
                    j.actuator(actuator(k));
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
        assert_eq!(j.degraded_rows, 0);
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
        assert_eq!(j.degraded_rows, 14);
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
        assert_eq!(j.degraded_rows, 1);
    }

    #[test]
    fn a_topic_with_no_sample_at_all_leaves_rows_out_only() {
        let (j, out) = run(Clock::Lockstep, 100, |t, _| t != "setpoint", true);
        assert_eq!(rows(&out).len(), 0);
        assert_eq!(j.next_row, 100, "no stall: every state was passed");
    }

    #[test]
    fn lost_states_are_skipped() {
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in (0..=40).filter(|k| !(15..=21).contains(k)) {
            j.state(state(k));
            if k % 10 == 0 {
                j.field(field(k));
                j.setpoint(setpoint(k));
            }
            j.actuator(actuator(k));
            j.join(false, &mut out).unwrap();
        }
        let t: Vec<f64> = rows(&out).iter().map(|r| r.p[0]).collect();
        assert_eq!(
            t,
            vec![0.0, 10.0, 30.0],
            "row 20 has no state; 40 has no next state"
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
        j.field(field(0));
        j.setpoint(sp);
        j.actuator(a);
        for k in 1..10 {
            j.actuator(actuator(k));
        }
        j.field(field(10));
        j.setpoint(setpoint(10));
        j.actuator(actuator(10));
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
    fn a_plant_restart_starts_the_rows_again() {
        let mut j = Joiner::new(Clock::Lockstep, schedule());
        let mut out = String::new();
        for k in 0..=15 {
            j.state(state(k));
            j.actuator(actuator(k));
            if k % 10 == 0 {
                j.field(field(k));
                j.setpoint(setpoint(k));
            }
        }
        j.join(false, &mut out).unwrap();
        assert_eq!(rows(&out).len(), 2);
        let mut first = state(0);
        first.header.stamp_ns = 1_000_000;
        j.new_state_incarnation(&first);
        assert_eq!(j.next_row, 0);
        // A late actuator of the old plant is not joined with the new states.
        j.actuator(actuator(14));
        assert!(j.actuators.is_empty());
    }
}
