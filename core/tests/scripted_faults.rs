//! Scripted faults (`[[fault]]`) in the in-process closed loop: each consumer's checks and
//! watchdogs, judged from the nodes' failsafe reports and the log rows. The process set applies
//! the same script at the same places (tests/tests/scripted_faults.rs checks that a lockstep run
//! gives the same bytes), so what holds here holds there; these take milliseconds each.

use igc::failsafe::{
    Episode, FaultLog, COMMAND_STALE, DESCENT, FIELD_STALE, INVALID_INPUT, SETPOINT_STALE,
};
use igc::log::LogRow;
use igc::scenario::Scenario;
use igc::sim::Simulation;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Plant period, s.
const DT: f64 = 1e-3;
/// Outer period (guidance and outer loop), s.
const OUTER_DT: f64 = 1e-2;
/// Plant times are `k * dt`: equal within this.
const EPS: f64 = 1e-9;

fn base_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-simulink.toml")
}

/// `paper-simulink` flown for `duration` s with `extra` (TOML tables) appended.
fn scenario(duration: f64, extra: &str) -> Scenario {
    let path = base_path();
    let text = std::fs::read_to_string(&path).unwrap();
    let line = "duration = 100.0";
    assert!(text.contains(line), "{}: no `{line}`", path.display());
    let text = text.replace(line, &format!("duration = {duration:?}"));
    Scenario::from_str_at(&format!("{text}\n{extra}\n"), &path).unwrap_or_else(|e| panic!("{e}"))
}

/// One in-process flight: its log rows and each node's failsafe report.
struct Flight {
    sc: Scenario,
    rows: Vec<LogRow>,
    /// plant, guidance, outer, inner.
    logs: BTreeMap<&'static str, FaultLog>,
}

const NODES: [&str; 4] = ["plant", "guidance", "outer", "inner"];

fn fly(sc: Scenario) -> Flight {
    let mut sim = Simulation::from_scenario(&sc);
    let mut rows = Vec::new();
    sim.run(|r| rows.push(*r));
    let logs = NODES
        .into_iter()
        .zip(sim.fault_logs().map(FaultLog::clone))
        .collect();
    Flight { sc, rows, logs }
}

impl Flight {
    fn episodes(&self, node: &str) -> &[Episode] {
        &self.logs[node].episodes
    }

    /// Rejected samples, `(node, topic) -> count`, every node.
    fn rejected(&self) -> BTreeMap<(String, String), u64> {
        self.logs
            .iter()
            .flat_map(|(node, log)| {
                log.rejected
                    .iter()
                    .map(move |(topic, n)| ((node.to_string(), topic.to_string()), *n))
            })
            .collect()
    }

    /// Nodes other than `but` that had a failsafe episode.
    fn others_with_episodes(&self, but: &str) -> Vec<(&str, &[Episode])> {
        NODES
            .into_iter()
            .filter(|n| *n != but)
            .map(|n| (n, self.episodes(n)))
            .filter(|(_, e)| !e.is_empty())
            .collect()
    }

    /// The largest |D| over the rows from `t` on.
    fn max_dist_from(&self, t: f64) -> f64 {
        self.rows
            .iter()
            .filter(|r| r.t >= t - EPS)
            .map(|r| r.dist)
            .fold(0.0, f64::max)
    }

    /// The rows carry `bit` in their failsafe column exactly while `[t_start, t_end)` (within
    /// `edge` s of either end, where a row joins samples from both sides).
    fn flags_exactly_during(&self, bit: igc::failsafe::Code, t_start: f64, t_end: f64, edge: f64) {
        let mut inside = 0;
        for r in &self.rows {
            let flagged = r.failsafe & bit != 0;
            if r.t > t_start + edge && r.t < t_end - edge {
                assert!(flagged, "row t = {} lacks bit {bit}: {}", r.t, r.failsafe);
                inside += 1;
            } else if r.t < t_start - edge || r.t > t_end + edge {
                assert!(
                    !flagged,
                    "row t = {} has bit {bit} outside the episode",
                    r.t
                );
            }
        }
        assert!(inside > 0, "no row inside [{t_start}, {t_end})");
    }
}

/// The one episode of `node`: its code, start and end.
fn only_episode(f: &Flight, node: &str) -> (igc::failsafe::Code, f64, f64) {
    let e = f.episodes(node);
    assert_eq!(e.len(), 1, "{node}: {e:?}");
    let end = e[0]
        .t_end
        .unwrap_or_else(|| panic!("{node}: never cleared: {e:?}"));
    (e[0].code, e[0].t_start, end)
}

/// Engaged no earlier than `budget` after the last fresh input and within one period of it.
fn engaged_within(what: &str, t_start: f64, t_last_input: f64, budget: f64, period: f64) {
    let age = t_start - t_last_input;
    assert!(
        age > budget - EPS && age <= budget + period + EPS,
        "{what}: engaged {:.1} ms after its last input (budget {:.0} ms, period {:.0} ms)",
        age * 1e3,
        budget * 1e3,
        period * 1e3
    );
}

fn corrupt(topic: &str, t_start: f64, value: &str) -> String {
    format!("[[fault]]\nkind = \"corrupt\"\ntopic = \"{topic}\"\nt_start = {t_start:?}\nvalue = {value}\n")
}

fn interval(kind: &str, key: &str, what: &str, t_start: f64, t_end: f64) -> String {
    format!(
        "[[fault]]\nkind = \"{kind}\"\n{key} = \"{what}\"\nt_start = {t_start:?}\nt_end = {t_end:?}\n"
    )
}

#[test]
fn nan_infinities_and_absurd_values_on_every_topic_are_rejected_once_and_never_applied() {
    const T_FAULT: f64 = 12.0;
    let clean = fly(scenario(20.0, ""));
    // Topic, the nodes that consume it (each rejects the sample once).
    let cases: [(&str, &[&str]); 4] = [
        ("state", &["guidance", "outer", "inner"]),
        ("field", &["outer"]),
        ("setpoint", &["inner"]),
        ("actuator", &["plant"]),
    ];
    for (topic, consumers) in cases {
        for value in ["nan", "inf", "-inf", "1e300"] {
            let case = format!("{topic} = {value}");
            let f = fly(scenario(20.0, &corrupt(topic, T_FAULT, value)));
            let want: BTreeMap<(String, String), u64> = consumers
                .iter()
                .map(|n| ((n.to_string(), topic.to_string()), 1))
                .collect();
            assert_eq!(
                f.rejected(),
                want,
                "{case}: rejected once, by its consumers"
            );
            // Nothing before the fault changed.
            let before = |rows: &[LogRow]| {
                rows.iter()
                    .filter(|r| r.t < T_FAULT - EPS)
                    .map(|r| format!("{r:?}"))
                    .collect::<Vec<_>>()
            };
            assert_eq!(before(&f.rows), before(&clean.rows), "{case}");
            // What the plant applied (uT, tau*) stays finite and sane in every row.
            for r in &f.rows {
                let applied = [r.u_t, r.tau[0], r.tau[1], r.tau[2]];
                assert!(
                    applied.iter().all(|v| v.is_finite() && v.abs() < 1e6),
                    "{case}: applied {applied:?} at t = {}",
                    r.t
                );
            }
            // The rejection is flagged in the log, in the rows of the corrupted sample only.
            let flagged: Vec<f64> = f
                .rows
                .iter()
                .filter(|r| r.failsafe & INVALID_INPUT != 0)
                .map(|r| r.t)
                .collect();
            assert!(!flagged.is_empty(), "{case}: no row flagged invalid-input");
            assert!(
                flagged
                    .iter()
                    .all(|t| *t >= T_FAULT - EPS && *t < T_FAULT + 2.0 * OUTER_DT),
                "{case}: flagged at {flagged:?}"
            );
            // Whatever engaged was brief, from the fault on.
            for node in NODES {
                for e in f.episodes(node) {
                    let end = e.t_end.unwrap_or(f64::INFINITY);
                    assert!(
                        e.t_start >= T_FAULT - EPS && end < T_FAULT + 0.1,
                        "{case}: {node}: {e:?}"
                    );
                }
            }
            // Back on the curve 8 s later.
            let d = f.max_dist_from(f.sc.duration - 0.1);
            assert!(d < 0.01, "{case}: |D| = {d} m at the end");
        }
    }
}

#[test]
fn a_field_dropped_past_its_budget_engages_field_stale_within_budget_plus_a_period_then_clears() {
    let (t0, t1) = (10.0, 10.5);
    let f = fly(scenario(20.0, &interval("drop", "topic", "field", t0, t1)));
    let (code, t_start, t_end) = only_episode(&f, "outer");
    assert_eq!(code, FIELD_STALE);
    // The last field before the drop is the tick before t0's.
    let budget = f.sc.failsafe.field_budget_ms * 1e-3;
    engaged_within(
        "outer field-stale",
        t_start,
        t0 - OUTER_DT,
        budget,
        OUTER_DT,
    );
    assert!(
        (t_end - t1).abs() < EPS,
        "cleared at {t_end} s, the first field after the drop is at {t1} s"
    );
    // The outer loop went on (hovering): nobody downstream noticed.
    assert!(f.others_with_episodes("outer").is_empty());
    assert!(f.rejected().is_empty());
    f.flags_exactly_during(FIELD_STALE, t_start, t_end, EPS);
    let d = f.max_dist_from(19.9);
    assert!(d < 0.01, "back on the curve: |D| = {d} m");
}

#[test]
fn a_frozen_outer_loop_engages_the_inner_loops_setpoint_stale() {
    let (t0, t1) = (10.0, 10.5);
    let f = fly(scenario(20.0, &interval("freeze", "node", "outer", t0, t1)));
    let (code, t_start, t_end) = only_episode(&f, "inner");
    assert_eq!(code, SETPOINT_STALE);
    let budget = f.sc.failsafe.setpoint_budget_ms * 1e-3;
    engaged_within("inner setpoint-stale", t_start, t0 - OUTER_DT, budget, DT);
    assert!((t_end - t1).abs() < EPS, "cleared at {t_end} s");
    assert!(f.others_with_episodes("inner").is_empty());
    f.flags_exactly_during(SETPOINT_STALE, t_start, t_end, DT + EPS);
    let d = f.max_dist_from(19.9);
    assert!(d < 0.01, "back on the curve: |D| = {d} m");
}

#[test]
fn a_frozen_inner_loop_engages_the_plants_command_stale() {
    let (t0, t1) = (10.0, 10.5);
    let f = fly(scenario(20.0, &interval("freeze", "node", "inner", t0, t1)));
    let (code, t_start, t_end) = only_episode(&f, "plant");
    assert_eq!(code, COMMAND_STALE);
    let budget = f.sc.failsafe.command_budget_ms * 1e-3;
    engaged_within("plant command-stale", t_start, t0 - DT, budget, DT);
    assert!((t_end - t1).abs() < EPS, "cleared at {t_end} s");
    assert!(f.others_with_episodes("plant").is_empty());
    // The state carries the plant's code from the step before it: one period of slack.
    f.flags_exactly_during(COMMAND_STALE, t_start, t_end, DT + EPS);
    // Motors idle for 0.48 s, then the chain takes over again.
    let d = f.max_dist_from(19.9);
    assert!(d < 0.05, "back near the curve: |D| = {d} m");
}

#[test]
fn a_setpoint_outage_longer_than_the_hold_reaches_the_controlled_descent() {
    let (t0, t1) = (10.0, 16.0);
    let f = fly(scenario(
        20.0,
        &interval("drop", "topic", "setpoint", t0, t1),
    ));
    let e = f.episodes("inner");
    assert_eq!(e.len(), 2, "hold, then descent: {e:?}");
    assert_eq!(e[0].code, SETPOINT_STALE, "{e:?}");
    assert_eq!(e[1].code, SETPOINT_STALE | DESCENT, "{e:?}");
    let fs = &f.sc.failsafe;
    engaged_within(
        "inner setpoint-stale",
        e[0].t_start,
        t0 - OUTER_DT,
        fs.setpoint_budget_ms * 1e-3,
        DT,
    );
    assert_eq!(e[0].t_end, Some(e[1].t_start));
    let hold = e[1].t_start - e[0].t_start;
    assert!(
        hold >= fs.hold_s - EPS && hold <= fs.hold_s + DT + EPS,
        "descent after a {hold} s hold, hold_s = {}",
        fs.hold_s
    );
    let end = e[1].t_end.expect("cleared when setpoints came back");
    assert!((end - t1).abs() < EPS, "cleared at {end} s");
    assert!(f.others_with_episodes("inner").is_empty());
    // Settled at the descent speed before the setpoints came back.
    for r in f.rows.iter().filter(|r| r.t > t1 - 1.0 && r.t < t1) {
        assert!(
            (r.v[2] + fs.descent_speed).abs() < 0.02,
            "vz = {} m/s at t = {}, descent_speed {}",
            r.v[2],
            r.t,
            fs.descent_speed
        );
    }
    f.flags_exactly_during(DESCENT, e[1].t_start, end, DT + EPS);
}
