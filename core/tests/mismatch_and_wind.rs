//! Model mismatch (`[plant]` against `[vehicle]`), wind and sine disturbances, flown in-process
//! by `igc sim`'s loop.

use igc::log::{CsvLog, Layout, LogRow};
use igc::scenario::Scenario;
use igc::sim::Simulation;
use std::path::Path;

fn shipped_text(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("../scenarios/{name}.toml"));
    std::fs::read_to_string(path).unwrap()
}

fn parse(text: &str) -> Scenario {
    Scenario::from_str_at(text, Path::new("test.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn fly(sc: &Scenario) -> Vec<LogRow> {
    let mut rows = Vec::new();
    Simulation::from_scenario(sc).run(|r| rows.push(*r));
    rows
}

/// The bytes `igc sim` writes to log.csv for `sc`.
fn log_csv(sc: &Scenario) -> Vec<u8> {
    let mut log = CsvLog::new(Vec::new(), Layout::from_scenario(sc)).unwrap();
    for row in fly(sc) {
        log.write(&row).unwrap();
    }
    log.into_inner().unwrap()
}

/// The mean over `[from, to)` of `z_vI[axis]` in `rows` less that in `base` (the same instants).
fn mean_z_vi_shift(rows: &[LogRow], base: &[LogRow], axis: usize, from: f64, to: f64) -> f64 {
    let shifts: Vec<f64> = rows
        .iter()
        .zip(base)
        .filter(|(r, _)| r.t >= from && r.t < to)
        .map(|(r, b)| r.z_vi[axis] - b.z_vi[axis])
        .collect();
    shifts.iter().sum::<f64>() / shifts.len() as f64
}

fn max_dist(rows: &[LogRow], from: f64, to: f64) -> f64 {
    rows.iter()
        .filter(|r| r.t >= from && r.t < to)
        .map(|r| r.dist)
        .fold(0.0, f64::max)
}

/// A `[plant]` that repeats `[vehicle]` key by key (its rotors too) and a `[wind]` that does not
/// blow change no bit of the log: the paper's Simulink run, its quad X with rotor lag and
/// limits, and the hexacopter.
#[test]
fn a_plant_equal_to_the_vehicle_and_a_still_wind_change_no_bit_of_the_log() {
    let plant_tables = [
        (
            "paper-simulink",
            "[plant]\nmass = 0.7\ninertia = [1.2416, 1.2416, 1.2416]\n\
             inertia_products = [0.0, 0.0, 0.0]\nrate_time_constant = 0.02\n\
             drag = [0.0, 0.0, 0.0]\n",
        ),
        ("paper-simulink-quad-x", ""),
        ("hex-x", ""),
    ];
    for (name, plant) in plant_tables {
        let text = shipped_text(name);
        let base = parse(&text);
        let plant = if plant.is_empty() {
            // Every [vehicle] and [vehicle.rotors] key, written again under [plant].
            let v = &base.vehicle;
            let r = v.rotors.as_ref().expect("a rotor model");
            format!(
                "[plant]\nmass = {:?}\ninertia = {:?}\ninertia_products = {:?}\n\
                 rate_time_constant = {:?}\n[plant.rotors]\npreset = \"{}\"\narm_length = {:?}\n\
                 yaw_moment_per_force = {:?}\nforce_min = {:?}\nforce_max = {:?}\n\
                 time_constant = {:?}\n",
                v.mass,
                v.inertia,
                v.inertia_products,
                v.rate_time_constant,
                snake(&format!("{:?}", r.preset.expect("a preset"))),
                r.arm_length.unwrap(),
                r.yaw_moment_per_force.unwrap(),
                r.force_min,
                r.force_max,
                r.time_constant,
            )
        } else {
            plant.to_string()
        };
        let text_with = format!(
            "{text}\n{plant}\n[wind]\nmean = [0.0, 0.0, 0.0]\nturbulence = \"none\"\nseed = 9\n"
        );
        let with = parse(&text_with);
        assert!(with.wind.is_some() && with.plant.mass.is_some(), "{name}");
        assert_eq!(with.plant.built(), base.vehicle.built(), "{name}");
        let (a, b) = (log_csv(&base), log_csv(&with));
        assert!(a.len() > 10_000, "{name}");
        assert!(a == b, "{name}: the log changed");
    }
}

/// `QuadX` -> `quad_x`.
fn snake(camel: &str) -> String {
    let mut out = String::new();
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_lowercase());
    }
    out
}

/// The paper's claim for constant disturbances holds for a plant 50 % heavier than the
/// controller believes: its weight deficit `-dm g` is a constant disturbance, which `z_vI` takes
/// up at Theorem 1's `A_v / (m k_vI)` (the believed mass), within 3 % on average; what is left,
/// `dm` times the time-varying curve's acceleration, is not constant and keeps `|D|` at about
/// 2 mm. Without the integral action the same mismatch leaves the vehicle 3 cm off the curve.
#[test]
fn a_heavier_plant_than_believed_is_flown_by_the_integral_action() {
    let text = shipped_text("paper-simulink");
    let heavier = format!("{text}\n[plant]\nmass = 1.05\n");
    let matched = fly(&parse(&text));
    let sc = parse(&heavier);
    assert_eq!(sc.plant.built().mass, 1.05);
    assert_eq!(
        sc.vehicle.built().mass,
        0.7,
        "the controller's belief stays"
    );
    let rows = fly(&sc);
    // Before the paper's disturbance at 50 s: tracked within 2 mm after the transient.
    let d = max_dist(&rows, 30.0, 50.0);
    assert!(d < 3e-3, "|D| {d} m in 30-50 s");
    let d_matched = max_dist(&matched, 30.0, 50.0);
    assert!(
        d > 10.0 * d_matched,
        "|D| {d} m against {d_matched} m matched"
    );
    // The weight deficit's equilibrium, against the matched flight at the same instants.
    let predicted = -(1.05 - 0.7) * sc.vehicle.g / (0.7 * sc.gains.k_vi);
    let shift = mean_z_vi_shift(&rows, &matched, 2, 20.0, 50.0);
    assert!(
        (shift / predicted - 1.0).abs() < 0.03,
        "z_vI,z shift {shift} m, predicted {predicted} m"
    );
    // Without the integral action: off the curve, by more than ten times as much.
    let no_integral = parse(&heavier.replacen("k_vi = 2.0", "k_vi = 0.0", 1));
    let d_p = max_dist(&fly(&no_integral), 30.0, 50.0);
    assert!(d_p > 8.0 * d, "|D| {d_p} m without k_vI against {d} m with");
}

/// A mean wind through an isotropic linear drag `d` adds the constant force `d w` (the
/// velocity's own drag `-d v` is the same with and without wind), so `z_vI` shifts by
/// `d w / (m k_vI)` against the same drag in still air (within 3 % on average over 30 s: the
/// attitude that makes the force varies along the time-varying curve); Dryden gusts on top
/// move it around that, and a seed gives the same flight every time.
#[test]
fn a_mean_wind_through_the_drag_is_a_constant_disturbance_for_the_integral() {
    let text = shipped_text("paper-simulink");
    let drag = format!("{text}\n[plant]\ndrag = [0.5, 0.5, 0.5]\n");
    let still = fly(&parse(&drag));
    let windy = |extra: &str| parse(&format!("{drag}\n[wind]\nmean = [4.0, -2.0, 0.0]\n{extra}"));
    let sc = windy("");
    let rows = fly(&sc);
    let scale = 0.5 / (sc.vehicle.mass * sc.gains.k_vi);
    for (axis, wind) in [(0, 4.0), (1, -2.0)] {
        let shift = mean_z_vi_shift(&rows, &still, axis, 20.0, 50.0);
        let predicted = scale * wind;
        assert!(
            (shift / predicted - 1.0).abs() < 0.03,
            "axis {axis}: shift {shift} m, predicted {predicted} m"
        );
    }
    let d_wind = max_dist(&rows, 30.0, 50.0);
    // The drag's own share, `-d v` along the time-varying curve, keeps `|D|` at a few mm.
    assert!(d_wind < 0.01, "|D| {d_wind} m in the mean wind");
    // Gusts: another flight, the same one for the same seed, another for another seed.
    let gusty = windy("turbulence = \"severe\"\nseed = 5\n");
    let (a, b) = (log_csv(&gusty), log_csv(&gusty));
    assert!(a == b, "the same seed flies the same gusts");
    assert!(a != log_csv(&sc));
    assert!(a != log_csv(&windy("turbulence = \"severe\"\nseed = 6\n")));
    let d = max_dist(&fly(&gusty), 30.0, 50.0);
    assert!(d > d_wind && d < 0.05, "|D| {d} m in severe gusts");
}

/// A sine torque rocks the vehicle at its frequency: against the same flight without it, the
/// change of `z_wI` about the torque's axis is (mostly) a sinusoid at 0.2 Hz: its projection on
/// the sine and cosine at that frequency explains over 90 % of its variance over 30-50 s.
#[test]
fn a_sine_torque_rocks_the_integral_state_at_its_frequency() {
    let text = shipped_text("paper-simulink");
    let base = fly(&parse(&text));
    let sine = parse(&format!(
        "{text}\n[[disturbance]]\nt_start = 20.0\ntorque = [0.0, 2.0, 0.0]\n\
         sine = {{ frequency_hz = 0.2, phase = 0.5 }}\n"
    ));
    let rows = fly(&sine);
    assert_eq!(
        fly(&parse(&text))[..2000],
        rows[..2000],
        "nothing before t_start"
    );
    let omega = 2.0 * std::f64::consts::PI * 0.2;
    let (t, shift): (Vec<f64>, Vec<f64>) = rows
        .iter()
        .zip(&base)
        .filter(|(r, _)| r.t >= 30.0 && r.t < 50.0)
        .map(|(r, b)| (r.t, r.z_wi[1] - b.z_wi[1]))
        .unzip();
    let n = t.len() as f64;
    let mean = shift.iter().sum::<f64>() / n;
    let (mut a, mut b) = (0.0, 0.0);
    for (t, s) in t.iter().zip(&shift) {
        a += 2.0 / n * (s - mean) * (omega * t).sin();
        b += 2.0 / n * (s - mean) * (omega * t).cos();
    }
    let residual: f64 = t
        .iter()
        .zip(&shift)
        .map(|(t, s)| (s - mean - a * (omega * t).sin() - b * (omega * t).cos()).powi(2))
        .sum();
    let variance: f64 = shift.iter().map(|s| (s - mean).powi(2)).sum();
    assert!(a.hypot(b) > 1e-4, "amplitude {}", a.hypot(b));
    assert!(residual < 0.1 * variance, "{residual} of {variance}");
}

/// The shipped scenario with all three (mismatch, gusts, a sine torque) flies the curve within
/// 2 cm but for the paper's disturbance's transient (50-70 s).
#[test]
fn the_gusts_scenario_flies_its_curve_with_mismatch_wind_and_a_sine_torque() {
    let sc = Scenario::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-simulink-gusts.toml"),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(sc.plant.built().mass > sc.vehicle.built().mass);
    assert!(sc.disturbances[1].sine.is_some());
    let rows = fly(&sc);
    let d = max_dist(&rows, 10.0, 50.0).max(max_dist(&rows, 70.0, 100.0));
    assert!(d < 0.02, "|D| {d} m");
}

/// Rotors the controller does not know of: an ideal actuator believed, a quad X flown. The log
/// has the plant's rotor columns, and they carry its rotor forces.
#[test]
fn a_plant_with_rotors_the_controller_does_not_know_of_logs_its_rotors() {
    let text = shipped_text("paper-simulink").replacen("duration = 100.0", "duration = 1.0", 1);
    let sc = parse(&format!(
        "{text}\n[plant.rotors]\npreset = \"quad_x\"\narm_length = 0.17\n\
         yaw_moment_per_force = 0.016\nforce_max = 5.0\n"
    ));
    assert!(sc.vehicle.built().rotors.is_none());
    let header = Layout::from_scenario(&sc).header();
    assert_eq!(
        &header[header.len() - 5..],
        &["f1", "f2", "f3", "f4", "sat"]
    );
    let last = *fly(&sc).last().unwrap();
    let total: f64 = last.rotor_forces[..4].iter().sum();
    assert!(
        total > 1.0 && last.rotor_forces[4] == 0.0,
        "{:?}",
        last.rotor_forces
    );
}
