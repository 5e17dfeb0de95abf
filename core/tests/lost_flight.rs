//! Lost flights are failsafes (`igc::failsafe::LostFlightDetector`, `[failsafe]`'s geofence,
//! floor, tilt and speed limits): the three lost flights of issue 19 each end in a named
//! failsafe within a stated time (docs/src/faults.md), and the reactions do what they say.

use igc::failsafe::{
    first_lost_flight, Code, BELOW_FLOOR, GEOFENCE, LOST_FLIGHT, SPEED_LIMIT, TILT_LIMIT,
};
use igc::log::LogRow;
use igc::scenario::Scenario;
use igc::sim::Simulation;
use std::path::Path;

fn shipped_text(name: &str) -> (String, std::path::PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    (std::fs::read_to_string(&path).unwrap(), path)
}

/// The shipped scenario `name` with `extra` TOML appended (new tables) and `replace` pairs
/// applied to its text.
fn scenario(name: &str, replace: &[(&str, &str)], extra: &str) -> Scenario {
    let (mut text, path) = shipped_text(name);
    for (from, to) in replace {
        assert!(text.contains(from), "`{from}` not in {name}");
        text = text.replace(from, to);
    }
    text.push_str(extra);
    Scenario::from_str_at(&text, &path).unwrap_or_else(|e| panic!("{e}"))
}

/// What a flight did: its rows, the first lost-flight bits and their time, whether it diverged.
struct Flown {
    rows: Vec<LogRow>,
    lost: Option<(Code, f64)>,
    diverged: bool,
}

fn fly(sc: &Scenario) -> Flown {
    let mut sim = Simulation::from_scenario(sc);
    let mut rows = Vec::new();
    let diverged = sim.run_checked(|r| rows.push(*r)).is_err();
    let lost = first_lost_flight(sim.fault_logs().into_iter().flat_map(|f| &f.episodes));
    Flown {
        rows,
        lost,
        diverged,
    }
}

/// Quad X rotor tables in PX4's order with the thrust axis `az` (FRD: -1 up, +1 down).
fn quad_x_rotors(az: f64) -> String {
    let a = 0.17 / std::f64::consts::SQRT_2;
    let rotors = [
        (a, a, 0.016),
        (-a, -a, 0.016),
        (a, -a, -0.016),
        (-a, a, -0.016),
    ];
    rotors
        .iter()
        .map(|(x, y, km)| {
            format!(
                "\n[[vehicle.rotors.rotor]]\nposition_frd = [{x}, {y}, 0.0]\naxis_frd = [0.0, 0.0, {az}]\nkm = {km}\n"
            )
        })
        .collect()
}

const QUAD_X_PRESET: &str = "preset = \"quad_x\"                   # PX4's order: 1 front right, 2 rear left, 3 front left, 4 rear right\narm_length = 0.17                   # m, centre of mass to each rotor axis\nyaw_moment_per_force = 0.016        # |KM|, m\n";

#[test]
fn the_quad_x_rotor_tables_with_thrust_up_fly_as_the_preset_and_raise_nothing() {
    // The tables of the next test, with the thrust up: the same flight as the preset's, so
    // only the axis differs there. 20 s of it.
    let preset = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 20.0")],
        "",
    );
    let tables = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 20.0"), (QUAD_X_PRESET, "")],
        &quad_x_rotors(-1.0),
    );
    let (a, b) = (fly(&preset), fly(&tables));
    assert_eq!(a.lost, None);
    assert_eq!(b.lost, None);
    let last = (a.rows.last().unwrap(), b.rows.last().unwrap());
    assert!(
        (igc::Vector3::from(last.0.p) - igc::Vector3::from(last.1.p)).norm() < 1e-6,
        "{:?} vs {:?}",
        last.0.p,
        last.1.p
    );
    assert!(a.rows.iter().all(|r| r.failsafe == 0));
}

#[test]
fn rotors_whose_thrust_points_down_are_a_lost_flight_within_three_seconds() {
    let sc = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 20.0"), (QUAD_X_PRESET, "")],
        &quad_x_rotors(1.0),
    );
    let f = fly(&sc);
    let (code, t) = f.lost.expect("a lost flight");
    eprintln!(
        "thrust down: {} at t = {t:.3} s",
        igc::failsafe::describe(code)
    );
    assert!(t <= 3.0, "declared at t = {t} s");
    assert_ne!(
        code & (BELOW_FLOOR | SPEED_LIMIT | GEOFENCE | TILT_LIMIT),
        0
    );
    // From then on every row says so.
    assert!(f
        .rows
        .iter()
        .filter(|r| r.t > t + 0.02)
        .all(|r| r.failsafe & LOST_FLIGHT != 0));
}

#[test]
fn k_v_of_a_million_as_a_live_change_is_a_lost_flight_within_two_seconds_of_it() {
    let sc = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 30.0")],
        "\n[[param]]\nat = 20.0\nname = \"k_v\"\nvalue = 1e6\n",
    );
    let f = fly(&sc);
    let (code, t) = f.lost.expect("a lost flight");
    eprintln!(
        "k_v = 1e6: {} at t = {t:.3} s",
        igc::failsafe::describe(code)
    );
    assert!((20.0..=22.0).contains(&t), "declared at t = {t} s");
    assert_ne!(code & LOST_FLIGHT, 0);
    // Nothing before the change.
    assert!(f
        .rows
        .iter()
        .filter(|r| r.t < 20.0)
        .all(|r| r.failsafe == 0));
}

#[test]
fn a_geofence_breach_lands_where_it_was_declared() {
    // The quad X starts 15 m from the curve: a 5 m geofence is breached from the start and
    // declared after geofence_s; the land reaction then holds the vertical and sinks at
    // descent_speed.
    let sc = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 20.0")],
        "\n[failsafe]\ngeofence_m = 5.0\ngeofence_s = 0.5\n",
    );
    let f = fly(&sc);
    let (code, t) = f.lost.expect("a lost flight");
    assert_eq!(code, GEOFENCE);
    assert!((t - 0.5).abs() < 0.02, "declared at t = {t} s");
    assert!(!f.diverged);
    let at = f.rows.iter().find(|r| r.t >= t).unwrap().p;
    let last = f.rows.last().unwrap();
    assert!(
        (last.v[2] + sc.failsafe.descent_speed).abs() < 0.05,
        "sinks at the descent speed: vz {}",
        last.v[2]
    );
    let drift = ((last.p[0] - at[0]).powi(2) + (last.p[1] - at[1]).powi(2)).sqrt();
    assert!(drift < 2.0, "back over where it was declared: {drift} m");
}

#[test]
fn terminate_cuts_the_motors_once_the_flight_is_lost() {
    let sc = scenario(
        "paper-simulink-quad-x",
        &[("duration = 100.0", "duration = 5.0")],
        "\n[failsafe]\ngeofence_m = 5.0\ngeofence_s = 0.5\non_lost_flight = \"terminate\"\n",
    );
    let f = fly(&sc);
    let (_, t) = f.lost.expect("a lost flight");
    let idle = 4.0 * 0.2 + 0.01;
    // The command is idle at once; the motors reach it within ten lag constants (0.2 s).
    for r in f.rows.iter().filter(|r| r.t > t + 0.2) {
        assert!(
            r.u_t <= idle,
            "t = {}: thrust {} N after termination",
            r.t,
            r.u_t
        );
    }
    // It falls: free fall after the motors stop.
    let last = f.rows.last().unwrap();
    assert!(last.v[2] < -20.0, "vz {}", last.v[2]);
}
