//! What the recorder does with each sample it takes from a queue, apart from writing it to the
//! MCAP file: the sequence accounting of its topic, the row joiner, and the newest values the
//! launcher's status line shows. Pure (no I/O), so that a stall can be replayed in a test.

use crate::join::{Joiner, Res};
use crate::seq::{SeqCheck, Taken};
use igc::msg::{ActuatorMsg, FieldMsg, Header, SetpointMsg, StateMsg};

/// Topic indices, in the order of `recorder.json`'s topics and the MCAP channels.
pub const STATE: usize = 0;
pub const FIELD: usize = 1;
pub const SETPOINT: usize = 2;
pub const ACTUATOR: usize = 3;

pub struct Taker {
    pub checks: [SeqCheck; 4],
    /// `igc/truth`'s, when the recorder takes the truth beside the states.
    pub truth_check: Option<SeqCheck>,
    pub joiner: Joiner,
    /// The newest state and field taken (the status line).
    pub last_state: Option<StateMsg>,
    pub last_field: Option<FieldMsg>,
    /// Newest failsafe code per topic with one: state, setpoint, actuator.
    pub failsafe_now: [igc::failsafe::Code; 3],
}

fn taken(h: &Header, publisher: Option<u128>) -> Taken {
    Taken {
        seq: h.seq,
        stamp_ns: h.stamp_ns,
        t: h.t,
        publisher,
    }
}

impl Taker {
    pub fn new(checks: [SeqCheck; 4], joiner: Joiner) -> Taker {
        Taker {
            checks,
            truth_check: None,
            joiner,
            last_state: None,
            last_field: None,
            failsafe_now: [0; 3],
        }
    }

    /// A state. A plant restart first finishes the old plant's rows into `out`.
    pub fn state(&mut self, s: StateMsg, publisher: Option<u128>, out: &mut String) -> Res<()> {
        let h = s.header;
        if self.checks[STATE].see(taken(&h, publisher)).new_incarnation {
            self.joiner.join(true, out)?;
            self.joiner.new_state_incarnation(&s);
            igc::say!(
                "recorder: a new publisher of states from state seq {} (a restarted plant, or the gateway of a part that joined)",
                h.seq
            );
        }
        self.checks[STATE].see_failsafe(s.failsafe);
        self.failsafe_now[0] = s.failsafe;
        self.joiner.state(s);
        self.last_state = Some(s);
        Ok(())
    }

    /// The truth beside a state (the states are the estimator's).
    pub fn truth(&mut self, s: StateMsg, publisher: Option<u128>) {
        if let Some(check) = &mut self.truth_check {
            check.see(taken(&s.header, publisher));
            check.see_failsafe(s.failsafe);
        }
        self.joiner.truth(s);
    }

    pub fn field(&mut self, s: FieldMsg, publisher: Option<u128>) {
        let h = s.header;
        let c = &mut self.checks[FIELD];
        let gap = c.see(taken(&h, publisher)).missing_before > 0;
        c.see_source(h.source_seq);
        self.joiner.field(s, gap);
        self.last_field = Some(s);
    }

    pub fn setpoint(&mut self, s: SetpointMsg, publisher: Option<u128>) {
        let h = s.header;
        let c = &mut self.checks[SETPOINT];
        let gap = c.see(taken(&h, publisher)).missing_before > 0;
        c.see_source(h.source_seq);
        c.see_failsafe(s.failsafe);
        self.failsafe_now[1] = s.failsafe;
        self.joiner.setpoint(s, gap);
    }

    pub fn actuator(&mut self, s: ActuatorMsg, publisher: Option<u128>) {
        let h = s.header;
        let c = &mut self.checks[ACTUATOR];
        let gap = c.see(taken(&h, publisher)).missing_before > 0;
        c.see_source(h.source_seq);
        c.see_failsafe(s.failsafe);
        self.failsafe_now[2] = s.failsafe;
        self.joiner.actuator(s, gap);
    }

    /// The sequence number and plant time of the newest state taken (the heartbeat's
    /// progress).
    pub fn progress(&self) -> Option<(u64, f64)> {
        self.last_state.map(|s| (s.header.seq, s.header.t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use igc::log::LogRow;
    use igc_runtime::args::{Clock, Schedule};
    use std::collections::VecDeque;

    fn schedule() -> Schedule {
        Schedule {
            dt: 0.001,
            divider: 10,
            steps: 12_000,
            log_every: 10,
        }
    }

    fn header(seq: u64, source: u64) -> Header {
        Header {
            t: source as f64 * 0.001,
            seq,
            stamp_ns: 1_000_000 * source,
            source_seq: source,
            source_stamp_ns: 1_000_000 * source,
        }
    }

    enum Sample {
        State(StateMsg),
        Field(FieldMsg),
        Setpoint(SetpointMsg),
        Actuator(ActuatorMsg),
    }

    /// The set publishing into the recorder's four queues, each `depth` samples deep with
    /// safe overflow (a full queue drops its oldest sample).
    struct Set {
        queues: [VecDeque<Sample>; 4],
        depth: [usize; 4],
    }

    impl Set {
        fn push(&mut self, topic: usize, s: Sample) {
            let q = &mut self.queues[topic];
            if q.len() == self.depth[topic] {
                q.pop_front();
            }
            q.push_back(s);
        }

        /// Plant step `k` in real time: state `k`, then the field and setpoint computed from
        /// it on a tick, and the actuator command computed from it.
        fn step(&mut self, k: u64) {
            let v = k as f64;
            self.push(
                STATE,
                Sample::State(StateMsg {
                    header: header(k, k),
                    q: [1.0, 0.0, 0.0, 0.0],
                    p: [v, 0.0, 0.0],
                    applied_thrust: v,
                    ..StateMsg::default()
                }),
            );
            if k.is_multiple_of(10) {
                let h = header(k / 10, k);
                self.push(
                    FIELD,
                    Sample::Field(FieldMsg {
                        header: h,
                        f: [v, 0.0, 0.0],
                        ..FieldMsg::default()
                    }),
                );
                self.push(
                    SETPOINT,
                    Sample::Setpoint(SetpointMsg {
                        header: h,
                        o_d: [1.0, 0.0, 0.0, 0.0],
                        z_p: [v, 0.0, 0.0],
                        ..SetpointMsg::default()
                    }),
                );
            }
            self.push(
                ACTUATOR,
                Sample::Actuator(ActuatorMsg {
                    header: header(k, k),
                    z_o: [v, 0.0, 0.0],
                    ..ActuatorMsg::default()
                }),
            );
        }

        /// The recorder's drain: all four queues, states first, then the join.
        fn drain(&mut self, taker: &mut Taker, out: &mut String) {
            for q in &mut self.queues {
                while let Some(s) = q.pop_front() {
                    match s {
                        Sample::State(s) => taker.state(s, Some(1), out).unwrap(),
                        Sample::Field(s) => taker.field(s, Some(2)),
                        Sample::Setpoint(s) => taker.setpoint(s, Some(3)),
                        Sample::Actuator(s) => taker.actuator(s, Some(4)),
                    }
                }
            }
            taker.joiner.join(false, out).unwrap();
        }
    }

    /// A real-time run of states `0..=12000`, drained every 5 steps except while the recorder
    /// is stopped (`stalled` steps); the log it writes and what it counted.
    fn fly(
        stalled: Option<std::ops::RangeInclusive<u64>>,
        depth: [usize; 4],
    ) -> (Taker, Vec<String>) {
        let checks = [
            SeqCheck::new(true, None),
            SeqCheck::new(false, Some(10)),
            SeqCheck::new(true, Some(10)),
            SeqCheck::new(true, Some(1)),
        ];
        let mut taker = Taker::new(checks, Joiner::new(Clock::Realtime, schedule()));
        let mut set = Set {
            queues: Default::default(),
            depth,
        };
        let mut out = String::new();
        for k in 0..=12_000 {
            set.step(k);
            if k % 5 == 4 && !stalled.as_ref().is_some_and(|r| r.contains(&k)) {
                set.drain(&mut taker, &mut out);
            }
        }
        set.drain(&mut taker, &mut out);
        taker.joiner.join(true, &mut out).unwrap();
        for c in taker.checks.iter_mut() {
            c.update_report(12_000);
        }
        (taker, out.lines().map(str::to_string).collect())
    }

    fn parse(line: &str) -> LogRow {
        let text = format!(
            "{}{line}\n",
            igc::log::header_line(&igc::log::Layout::default())
        );
        igc::log::read_csv_from(text.as_bytes()).unwrap()[0]
    }

    #[test]
    fn a_stopped_recorder_counts_what_it_lost_and_the_rows_around_the_stall_are_intact() {
        let (_, reference) = fly(None, [4096; 4]);
        assert_eq!(reference.len(), 1200, "rows 0, 10, ..., 11990");
        // Stopped for 10 s after taking state 1004; its actuator queue is a little shorter
        // than its state queue, so a few rows after the stall have states but no command.
        let (taker, log) = fly(Some(1005..=11_003), [4096, 4096, 4096, 4000]);
        // 10 000 states were published while it was stopped; the queue kept the newest 4096.
        let states = &taker.checks[STATE];
        assert_eq!(states.lost, 10_000 - 4096);
        assert_eq!(states.missing, states.lost);
        let lost = states.lost_intervals[0];
        assert_eq!(states.lost_intervals.len(), 1);
        assert_eq!((lost.from, lost.to), (1005, 6908));
        assert_eq!((lost.t_before, lost.t_after), (Some(1.004), 6.909));
        assert_eq!(taker.checks[ACTUATOR].lost, 10_000 - 4000);
        // 1000 fields and setpoints in the stall fit their queues.
        assert_eq!(
            (taker.checks[FIELD].lost, taker.checks[SETPOINT].lost),
            (0, 0)
        );
        // Rows 1010..=6900 had no state: counted, with their interval.
        let c = &taker.joiner.counts;
        assert_eq!(c.rows_lost, 590);
        let r = c.rows_lost_intervals[0];
        assert_eq!((r.from, r.to, r.rows), (1010, 6900, 590));
        assert_eq!(c.rows_lost_intervals.len(), 1);
        // Rows 6910..=7000 have their states but the command that applied was lost.
        assert_eq!(c.partial_rows, 10);
        assert_eq!(c.partial_rows_by_topic.actuator, 10);
        assert_eq!(c.rows as usize, log.len());
        assert_eq!(log.len() + 590, reference.len());
        // Every other row is the row of an uninterrupted recording, whole, in order, once.
        let mut reference = reference.iter().peekable();
        let mut last_t = -1.0;
        for line in &log {
            let row = parse(line);
            assert!(row.t > last_t, "in order, no duplicates: {line}");
            last_t = row.t;
            while reference.peek().is_some_and(|r| parse(r).t < row.t) {
                reference.next();
            }
            let want = reference.next().expect("a row of the uninterrupted log");
            if (6.91..=7.0001).contains(&row.t) {
                let full = parse(want);
                assert!(row.z_o[0].is_nan(), "{line}");
                assert_eq!((row.p, row.z_p, row.u_t), (full.p, full.z_p, full.u_t));
            } else {
                assert_eq!(line, want);
            }
        }
    }

    #[test]
    fn the_heartbeat_progress_is_the_newest_state_taken() {
        let mut taker = Taker::new(Default::default(), Joiner::new(Clock::Realtime, schedule()));
        assert_eq!(taker.progress(), None);
        let mut set = Set {
            queues: Default::default(),
            depth: [4096; 4],
        };
        let mut out = String::new();
        for k in 0..=42 {
            set.step(k);
        }
        set.drain(&mut taker, &mut out);
        assert_eq!(taker.progress(), Some((42, 0.042)));
    }
}
