//! A start and an end on the ground (`[flight]`, `igc::flight`): the shipped ground scenario
//! takes off from any initial heading, reaches the curve, lands and disarms; commands scripted
//! through the live parameter `command` do what they say, under PX4's rules; bad `[flight]`
//! keys are errors that name the key.

use igc::flight::Phase;
use igc::log::{Layout, LogRow};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use igc::spec::FlightStart;
use std::path::Path;

const GROUND: &str = "paper-simulink-quad-x-ground";
/// `plant.ground_m` of the ground scenario, m.
const GROUND_M: f64 = -12.0;

fn shipped_text(name: &str) -> (String, std::path::PathBuf) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    (std::fs::read_to_string(&path).unwrap(), path)
}

/// The ground scenario with `replace` pairs applied to its text and `extra` appended.
fn ground(replace: &[(&str, &str)], extra: &str) -> Result<Scenario, String> {
    let (mut text, path) = shipped_text(GROUND);
    for (from, to) in replace {
        assert!(text.contains(from), "`{from}` not in {GROUND}");
        text = text.replace(from, to);
    }
    text.push_str(extra);
    Scenario::from_str_at(&text, &path).map_err(|e| e.to_string())
}

/// The ground scenario started at heading `yaw_deg` (psi_d is 0).
fn at_heading(yaw_deg: f64) -> Scenario {
    turned(&ground(&[], "").unwrap(), yaw_deg)
}

/// `sc` started at heading `yaw_deg` about the vertical (psi_d is 0 in the shipped ones).
fn turned(sc: &Scenario, yaw_deg: f64) -> Scenario {
    let mut sc = sc.clone();
    let half = yaw_deg.to_radians() / 2.0;
    sc.initial.orientation = [half.cos(), 0.0, 0.0, half.sin()];
    sc
}

/// A ground start's phases, in order, from the ground back to it.
const ON_THE_GROUND_AND_BACK: [Phase; 6] = [
    Phase::Disarmed,
    Phase::Armed,
    Phase::Takeoff,
    Phase::Mission,
    Phase::Land,
    Phase::Landed,
];

/// The phases `f` went through, in order.
fn order(f: &Flown) -> Vec<Phase> {
    f.phases.iter().map(|p| p.1).collect()
}

/// `f` ended landed on the ground at `ground_m`, at rest, and never in a failsafe.
fn assert_landed_at_rest(f: &Flown, ground_m: f64, case: &str) {
    let last = f.rows.last().unwrap();
    assert_eq!(last.phase, Phase::Landed.code(), "{case}");
    assert_eq!(last.p[2], ground_m, "{case}: on the ground at the end");
    let speed = last.speed;
    assert!(speed < 1e-9, "{case}: still moving at {speed} m/s");
    assert!(f.rows.iter().all(|r| r.failsafe == 0), "{case}: a failsafe");
}

struct Flown {
    rows: Vec<LogRow>,
    /// Every phase entered, with its plant time.
    phases: Vec<(f64, Phase)>,
    /// `params.csv` as `igc sim` writes it.
    params_csv: String,
}

fn fly(sc: &Scenario) -> Flown {
    let mut sim = Simulation::from_scenario(sc).quiet();
    let mut rows = Vec::new();
    sim.run_checked(|r| rows.push(*r)).unwrap();
    let phases = sim.outer.flight().unwrap().history().to_vec();
    let mut params_csv = igc::log::PARAMS_CSV_HEADER.to_string();
    for m in &sim.param_changes {
        params_csv.push_str(&igc::log::params_csv_line(m));
    }
    Flown {
        rows,
        phases,
        params_csv,
    }
}

fn entered(f: &Flown, phase: Phase) -> f64 {
    f.phases
        .iter()
        .find(|p| p.1 == phase)
        .unwrap_or_else(|| panic!("never {phase:?}: {:?}", f.phases))
        .0
}

/// The longest stretch of log rows in `phase` with a rotor at a limit, s.
fn longest_saturation(f: &Flown, phase: Phase, dt_log: f64) -> f64 {
    let (mut run, mut longest) = (0usize, 0usize);
    for r in f.rows.iter().filter(|r| r.phase == phase.code()) {
        run = if r.saturation != 0 { run + 1 } else { 0 };
        longest = longest.max(run);
    }
    longest as f64 * dt_log
}

#[test]
fn from_every_heading_it_takes_off_reaches_the_curve_lands_and_disarms() {
    for yaw_deg in [0.0, 90.0, 180.0, 270.0] {
        let sc = at_heading(yaw_deg);
        let dt_log = sc.rates.plant_dt() * Simulation::from_scenario(&sc).log_every as f64;
        let f = fly(&sc);
        let case = format!("{yaw_deg} deg");
        assert_eq!(order(&f), ON_THE_GROUND_AND_BACK, "{case}");
        // The climb of 17 m at 1.5 m/s after 0.5 s of spool-up; measured 12.85 s.
        let mission = entered(&f, Phase::Mission);
        assert!(mission < 15.0, "{yaw_deg} deg: mission at {mission} s");
        // Turning up to 180 deg at 45 deg/s saturates a rotor in short bursts only (measured
        // 0.09 s at most, 0 s from 0 deg).
        let sat = longest_saturation(&f, Phase::Takeoff, dt_log);
        assert!(
            sat <= 0.2,
            "{yaw_deg} deg: a rotor at a limit for {sat} s in the take-off"
        );
        // On the curve: measured max |D| 0.45 mm over 40-60 s.
        let max_d = f
            .rows
            .iter()
            .filter(|r| (40.0..60.0).contains(&r.t))
            .map(|r| r.dist)
            .fold(0.0, f64::max);
        assert!(
            max_d < 0.01,
            "{yaw_deg} deg: max |D| {max_d} m over 40-60 s"
        );
        // Landing from land_at = 60 s at 1 m/s, detected 0.5 s after touch-down: measured 67.15 s.
        let landed = entered(&f, Phase::Landed);
        assert!(
            (60.0..75.0).contains(&landed),
            "{yaw_deg} deg: landed at {landed} s"
        );
        assert_landed_at_rest(&f, GROUND_M, &case);
        let last = f.rows.last().unwrap();
        // Disarmed: the motors idle (the rotors at their lower limit).
        assert!(last.u_t < 0.25 * 0.7 * 9.81, "thrust {} N", last.u_t);
    }
}

/// The shipped scenarios that declare a ground start (`flight.start = "ground"`).
fn shipped_ground_scenarios() -> Vec<(String, Scenario)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut found = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let sc = Scenario::from_file(&path).unwrap();
        if sc
            .flight
            .as_ref()
            .is_some_and(|f| f.start == FlightStart::Ground)
        {
            let name = path.file_stem().unwrap().to_string_lossy().into_owned();
            found.push((name, sc));
        }
    }
    found.sort_by(|a, b| a.0.cmp(&b.0));
    found
}

/// What `|D|` must stay within over the last 10 s of a mission: 1 cm; flown on GNSS fixes alone
/// (no motion capture), three times the receiver's stated horizontal error, as no estimate is
/// better than its fixes for long (measured 22 mm for jMAVSim's, 5 cm fixes).
fn following_bound_m(sc: &Scenario) -> f64 {
    let Some(spec) = &sc.sensors else {
        return 0.01;
    };
    let params = igc::sensors::SensorParams::from_spec(spec);
    match (params.mocap, params.gnss) {
        (None, Some(gnss)) => (3.0 * gnss.horizontal_sigma).max(0.01),
        _ => 0.01,
    }
}

#[test]
fn every_shipped_ground_scenario_takes_off_from_every_heading_follows_and_lands() {
    let shipped = shipped_ground_scenarios();
    let names: Vec<&str> = shipped.iter().map(|s| s.0.as_str()).collect();
    assert!(names.contains(&GROUND), "{names:?}");
    assert!(names.contains(&"rotorpy-px4-quad-x"), "{names:?}");
    assert!(names.contains(&"jmavsim-quad-x"), "{names:?}");
    for (name, base) in &shipped {
        let ground_m = base.plant.ground_m.unwrap();
        for yaw_deg in [0.0, 90.0, 180.0, 270.0] {
            let f = fly(&turned(base, yaw_deg));
            let case = format!("{name} from {yaw_deg} deg");
            assert_eq!(order(&f), ON_THE_GROUND_AND_BACK, "{case}");
            // On the curve over the last 10 s of the mission (printed with --nocapture; measured
            // 0.09 mm for the paper's curve, 3.34-3.62 mm for RotorPy's on its sensors).
            let land = entered(&f, Phase::Land);
            let max_d = f
                .rows
                .iter()
                .filter(|r| r.t >= land - 10.0 && r.t < land)
                .map(|r| r.dist)
                .fold(0.0, f64::max);
            eprintln!("{case}: max |D| {:.2} mm over the last 10 s", max_d * 1e3);
            let bound = following_bound_m(base);
            assert!(
                max_d < bound,
                "{case}: max |D| {max_d} m over the last 10 s"
            );
            assert_landed_at_rest(&f, ground_m, &case);
        }
    }
}

#[test]
fn the_phase_column_is_logged_with_flight_only() {
    let with = Layout::from_scenario(&ground(&[], "").unwrap()).header();
    assert_eq!(with.last(), Some(&"phase"));
    let without = Layout::from_scenario(&igc::testing::shipped("paper-simulink-quad-x")).header();
    assert!(!without.contains(&"phase"));
}

#[test]
fn scripted_commands_arm_take_off_and_land_and_a_disarm_in_the_air_is_refused() {
    let script = "
[[param]]
at = 1.0
name = \"command\"
value = 2.0            # take-off while disarmed: refused

[[param]]
at = 2.0
name = \"command\"
value = 1.0            # arm

[[param]]
at = 3.0
name = \"command\"
value = 2.0            # take-off

[[param]]
at = 25.0
name = \"command\"
value = 5.0            # disarm in the air: refused

[[param]]
at = 30.0
name = \"command\"
value = 3.0            # land
";
    let waits = ("land_at = 60.0 ", "auto_takeoff = false\n# land_at = 60.0 ");
    let sc = ground(&[waits], script).unwrap();
    let f = fly(&sc);
    assert_eq!(order(&f), ON_THE_GROUND_AND_BACK);
    let armed = entered(&f, Phase::Armed);
    assert!((2.0..2.05).contains(&armed), "armed at {armed} s");
    // Armed for longer than the 0.5 s spool-up: the climb begins with the command.
    let takeoff = entered(&f, Phase::Takeoff);
    assert!((3.0..3.05).contains(&takeoff), "take-off at {takeoff} s");
    // The disarm at 25 s was refused: the order above has no disarm before the landing.
    let land = entered(&f, Phase::Land);
    assert!((30.0..30.05).contains(&land), "land at {land} s");
    // Still on the ground before the arm: the take-off command before it was refused.
    assert!(f
        .rows
        .iter()
        .filter(|r| r.t < 2.0)
        .all(|r| r.phase == Phase::Disarmed.code() && r.p[2] == GROUND_M));
    let last = f.rows.last().unwrap();
    assert_eq!((last.phase, last.p[2]), (Phase::Landed.code(), GROUND_M));
    // `params.csv` says which the sequence refused: those rows `refused`, the set and its
    // revision unchanged by them.
    let rows: Vec<Vec<&str>> = f
        .params_csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let got: Vec<(&str, &str, &str)> = rows.iter().map(|r| (r[1], r[3], r[6])).collect();
    assert_eq!(
        got,
        [
            ("0", "2", "refused"),
            ("1", "1", "applied"),
            ("2", "2", "applied"),
            ("2", "5", "refused"),
            ("3", "3", "applied"),
        ],
        "{}",
        f.params_csv
    );
}

#[test]
fn a_return_to_launch_climbs_straight_up_flies_back_at_its_altitude_and_lands_at_the_launch() {
    // At 30 s on the curve (near its low side, z about -6 m), a return with PX4's
    // `RTL_RETURN_ALT` 20 m above the launch point (z = 8 m): up first, then home.
    let script = "
[[param]]
at = 30.0
name = \"command\"
value = 4.0            # return to launch
";
    let no_land_at = (
        "land_at = 60.0 ",
        "return_altitude_m = 20.0\n# land_at = 60.0 ",
    );
    let sc = ground(&[no_land_at], script).unwrap();
    let f = fly(&sc);
    use Phase::*;
    assert_eq!(
        order(&f),
        [Disarmed, Armed, Takeoff, Mission, Return, Land, Landed]
    );
    let (t_return, t_land) = (entered(&f, Return), entered(&f, Land));
    let return_z = GROUND_M + 20.0;
    let from = f.rows.iter().find(|r| r.t >= t_return).unwrap();
    // The climb: until within 0.2 m of the return altitude, it stays over where it began.
    let climbed = f
        .rows
        .iter()
        .find(|r| r.t >= t_return && r.p[2] >= return_z - 0.2)
        .unwrap_or_else(|| panic!("never at the return altitude"));
    let drift = f
        .rows
        .iter()
        .filter(|r| r.t >= t_return && r.t <= climbed.t)
        .map(|r| ((r.p[0] - from.p[0]).powi(2) + (r.p[1] - from.p[1]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    // Back over the launch point at the return altitude, then down onto it.
    let lowest_on_the_way = f
        .rows
        .iter()
        .filter(|r| r.t >= climbed.t && r.t < t_land)
        .map(|r| r.p[2])
        .fold(f64::INFINITY, f64::min);
    let last = f.rows.last().unwrap();
    let off_launch = ((last.p[0] - 20.0).powi(2) + (last.p[1] + 10.0).powi(2)).sqrt();
    eprintln!(
        "return at {t_return:.2} s from z = {:.2} m; at the return altitude at {:.2} s, {drift:.3} m \
         from where it began; lowest on the way back {lowest_on_the_way:.3} m; land at \
         {t_land:.2} s; landed {off_launch:.3} m from the launch point",
        from.p[2], climbed.t
    );
    assert!(
        from.p[2] < return_z - 5.0,
        "the return began low: {}",
        from.p[2]
    );
    assert!(drift < 1.0, "the climb drifted {drift} m");
    assert!(lowest_on_the_way > return_z - 0.5, "{lowest_on_the_way}");
    assert!(
        off_launch < 0.35,
        "landed {off_launch} m off the launch point"
    );
    assert_eq!((last.phase, last.p[2]), (Landed.code(), GROUND_M));
    assert!(f.rows.iter().all(|r| r.failsafe == 0), "no failsafe");
}

#[test]
fn flight_keys_that_break_a_rule_are_named_with_their_line() {
    let no_ground = ground(&[("ground_m = -12.0", "")], "").unwrap_err();
    assert!(
        no_ground.contains("`flight`") && no_ground.contains("plant.ground_m"),
        "{no_ground}"
    );
    let off_ground = ground(
        &[(
            "position = [20.0, -10.0, -12.0]",
            "position = [20.0, -10.0, -11.0]",
        )],
        "",
    )
    .unwrap_err();
    assert!(
        off_ground.contains("`initial.position`") && off_ground.contains("rests on the ground"),
        "{off_ground}"
    );
    let bad_climb = ground(&[("climb_speed = 1.5", "climb_speed = -1.5")], "").unwrap_err();
    assert!(
        bad_climb.contains(".toml:") && bad_climb.contains("`flight.climb_speed`"),
        "{bad_climb}"
    );
    let deep = ground(&[("ground_m = -12.0", "ground_m = -60.0")], "").unwrap_err();
    assert!(
        deep.contains("`plant.ground_m`") && deep.contains("floor_m"),
        "{deep}"
    );
    let late = ground(&[("land_at = 60.0", "land_at = 95.0")], "").unwrap_err();
    assert!(late.contains("`flight.land_at`"), "{late}");
    let bad_command = ground(
        &[],
        "\n[[param]]\nat = 1.0\nname = \"command\"\nvalue = 9.0\n",
    )
    .unwrap_err();
    assert!(
        bad_command.contains("command") && bad_command.contains("command code"),
        "{bad_command}"
    );
}
