//! Parameter changes in flight (`igc::tuning`), in-process: a change is in force from the state
//! at or after its time, and only from there; the law's own state is kept across it.

mod common;

use igc::log::LogRow;
use igc::msg::{Header, ParamRequestMsg};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use igc::tuning::{status, Param};

fn fly(sc: &Scenario, mut before_step: impl FnMut(&mut Simulation)) -> Vec<LogRow> {
    let mut sim = Simulation::from_scenario(sc);
    let mut rows = Vec::new();
    while !sim.done() {
        before_step(&mut sim);
        if let Some(r) = sim.step() {
            rows.push(r);
        }
    }
    rows
}

/// The retuned scenario without its script: the same flight until the first change.
fn unchanged(sc: &Scenario) -> Scenario {
    let mut plain = sc.clone();
    plain.params.clear();
    plain
}

#[test]
fn the_shipped_script_changes_the_flight_from_its_first_change_on_and_not_before() {
    let (sc, rows, _) = common::run("paper-simulink-retuned");
    let plain = fly(&unchanged(&sc), |_| {});
    assert_eq!(rows.len(), plain.len());
    let first_change = sc.params.iter().map(|c| c.at).fold(f64::INFINITY, f64::min);
    for (a, b) in rows.iter().zip(&plain) {
        if a.t < first_change {
            assert_eq!(a, b, "t = {}: differs before the first change", a.t);
        }
    }
    // From the change on, the speed follows the new v_r (1 m/s): 5 s after it, within 1 %.
    let after = rows
        .iter()
        .find(|r| r.t >= first_change + 5.0)
        .expect("a row 5 s after the change");
    assert!(
        (after.speed - 1.0).abs() < 0.01,
        "speed {} at t = {}",
        after.speed,
        after.t
    );
    let before = rows.iter().rev().find(|r| r.t < first_change).unwrap();
    assert!((before.speed - 2.0).abs() < 0.01, "speed {}", before.speed);
}

#[test]
fn a_request_applies_at_the_next_state_and_a_refused_one_changes_nothing() {
    let (sc, _, _) = common::run("paper-simulink");
    let mut sc = unchanged(&sc);
    sc.duration = 4.0;
    let request = |param: Param, value: f64, id: u32| {
        let r = igc::tuning::Request {
            id,
            param: param as u8,
            value,
        };
        ParamRequestMsg::new(Header::default(), &r)
    };
    // A refused request at 1 s: the flight is the unchanged one.
    let mut asked = false;
    let mut sim_log = Vec::new();
    let refused = {
        let mut sim = Simulation::from_scenario(&sc);
        let mut rows = Vec::new();
        while !sim.done() {
            if !asked && sim.step_index() == 1000 {
                sim.request_param(request(Param::VR, -1.0, 1));
                asked = true;
            }
            if let Some(r) = sim.step() {
                rows.push(r);
            }
        }
        sim_log.extend(sim.param_changes.iter().copied());
        rows
    };
    assert_eq!(refused, fly(&sc, |_| {}));
    assert_eq!(sim_log.len(), 1);
    assert_eq!(sim_log[0].status, status::REFUSED);
    assert_eq!(sim_log[0].rev, 0);
    // An accepted one asked before step 1000 is in force from state 1001 (the next one made).
    let mut asked = false;
    let tuned = fly(&sc, |sim| {
        if !asked && sim.step_index() == 1000 {
            sim.request_param(request(Param::KV, 5.0, 2));
            asked = true;
        }
    });
    let plain = fly(&sc, |_| {});
    let first_diff = tuned.iter().zip(&plain).position(|(a, b)| a != b).unwrap();
    // Rows every 10 steps: state 1001 is first logged in row 101 (the row of state 1010).
    assert_eq!(first_diff, 101, "t = {}", tuned[first_diff].t);
}
