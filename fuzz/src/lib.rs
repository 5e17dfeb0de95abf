//! The checks the fuzz targets run, in one file that `mavlink/tests/fuzz_regressions.rs` also
//! includes (`#[path]`), so that CI replays every kept corpus and crash input through exactly
//! this code on stable without a fuzzer. Depends only on `igc` and `toml`.
//!
//! - [`scenario_bytes`]: arbitrary bytes as a scenario file.
//! - [`scenario_toml`]: bytes decoded as edits to a shipped scenario's TOML tree
//!   ([`mutated_scenario`]), then the same check on the edited text.
//!
//! The check: [`igc::scenario::Scenario::from_str_at`] returns `Ok` or an error whose `Display`
//! names the file (and the line and key it carries, consistently); a scenario that passes (its
//! curve compiled and obstacle shapes built) must make an [`igc::sim::Simulation`] that steps,
//! and the field is evaluated at a few hostile points (on obstacle centres, on the curve, far
//! away). Nothing may panic.
#![warn(missing_docs)]

use igc::scenario::{Scenario, ScenarioError};
use igc::sim::Simulation;
use std::path::Path;

/// The file name the checks pass to the parser; every error must start with it.
pub const INPUT_PATH: &str = "fuzz-input.toml";

/// What one input led to, for the regression tests' report.
#[derive(Debug)]
pub enum Outcome {
    /// Not UTF-8 (the CLI reads files with `read_to_string`, which rejects those itself).
    NotUtf8,
    /// The structure-aware decoder produced no TOML (its bytes ran out before a seed was chosen,
    /// or the edited tree cannot be written as TOML).
    NoText,
    /// Rejected with this error.
    Rejected(ScenarioError),
    /// Accepted, simulated for this many plant steps.
    Simulated(u64),
}

/// Target `scenario`: arbitrary bytes.
pub fn scenario_bytes(data: &[u8]) -> Outcome {
    match std::str::from_utf8(data) {
        Ok(text) => scenario_text(text),
        Err(_) => Outcome::NotUtf8,
    }
}

/// Target `scenario_toml`: bytes as edits to a shipped scenario.
pub fn scenario_toml(data: &[u8]) -> Outcome {
    match mutated_scenario(data) {
        Some(text) => scenario_text(&text),
        None => Outcome::NoText,
    }
}

/// Parses, validates and (if accepted) simulates scenario text; asserts on the error's form.
pub fn scenario_text(text: &str) -> Outcome {
    match Scenario::from_str_at(text, Path::new(INPUT_PATH)) {
        Ok(sc) => exercise(&sc),
        Err(e) => {
            check_error(text, &e);
            Outcome::Rejected(e)
        }
    }
}

/// An error names the file, then its line and key when it has them, then a message.
pub fn check_error(text: &str, e: &ScenarioError) {
    let shown = e.to_string();
    assert_eq!(e.file, Path::new(INPUT_PATH), "{shown}");
    let mut prefix = INPUT_PATH.to_string();
    if let Some(line) = e.line {
        let lines = text.split('\n').count();
        assert!(
            (1..=lines).contains(&line),
            "line {line} outside the text's {lines} lines: {shown}"
        );
        prefix = format!("{prefix}:{line}");
    }
    assert!(
        shown.starts_with(&prefix),
        "{shown} should start with {prefix}"
    );
    if let Some(key) = &e.key {
        assert!(!key.is_empty(), "empty key: {shown}");
        assert!(
            shown.contains(&format!("`{key}`")),
            "{shown} should name {key}"
        );
    }
    assert!(!e.message.trim().is_empty(), "empty message: {shown}");
}

/// Plant steps a check runs: the first outer step and a few inner ones.
const STEPS: u64 = 3;

/// Builds the closed loop of an accepted scenario and steps it; evaluates the field at hostile
/// points.
fn exercise(sc: &Scenario) -> Outcome {
    // The conversions the processes make from the file's values.
    let _ = (sc.deadlines.inner_ns(), sc.deadlines.outer_ns());
    let _ = (sc.rates.outer_divider(), sc.rates.plant_hz.recip());
    let fs = &sc.failsafe;
    let _ = (fs.setpoint_budget(), fs.field_budget(), fs.command_budget());
    let _ = (
        fs.state_budget(),
        igc::schedule::LockstepStage::Plant.wait(fs),
    );
    // As the launcher's restart back-off (tools/igc/src/launch.rs).
    let _ = std::time::Instant::now()
        + std::time::Duration::from_secs_f64(fs.restart_delay_ms * 1e-3)
        + fs.state_budget()
        + igc::schedule::LockstepStage::Plant.wait(fs);
    // The checked scenario holds the curve and obstacles it built (their errors name the file
    // and line), so a scenario it accepts makes a simulation.
    let mut sim = Simulation::from_scenario(sc);
    let mut n = 0;
    while n < STEPS && !sim.done() {
        sim.step();
        n += 1;
    }
    let field = sim.guidance.law().field();
    let mut points: Vec<(igc::Vector3<f64>, f64)> = sc
        .obstacles
        .iter()
        .take(8)
        .map(|o| (o.position.into(), 0.0))
        .collect();
    let on_curve = field.curve().position(sc.curve.s_min, 0.0);
    points.push((on_curve, 0.0));
    points.push((igc::Vector3::new(1e6, -1e6, 1e6), 1e3));
    points.push((sc.initial.position.into(), sc.duration));
    for (p, t) in points {
        let e = field.eval(&p, t);
        let _ = field.derivatives(&p, t, &e, None);
    }
    Outcome::Simulated(n)
}

// ---- the structure-aware decoder -----------------------------------------------------------

/// The scenarios the structure-aware target edits (the shipped ones).
pub const SEEDS: [&str; 2] = [
    include_str!("../../scenarios/paper-simulink.toml"),
    include_str!("../../scenarios/paper-obstacles.toml"),
];

/// Every key of the scenario format (also the fuzzer's dictionary, `fuzz/scenario.dict`).
pub const KEYS: &[&str] = &[
    "description",
    "duration",
    "vehicle",
    "mass",
    "inertia",
    "inertia_products",
    "g",
    "rate_time_constant",
    "rotors",
    "preset",
    "rotor",
    "position_frd",
    "axis_frd",
    "km",
    "arm_length",
    "yaw_moment_per_force",
    "force_min",
    "force_max",
    "time_constant",
    "curve",
    "x",
    "y",
    "z",
    "s_min",
    "s_max",
    "closed",
    "direction",
    "samples",
    "field",
    "lambda",
    "d_in",
    "d_in0",
    "k_g_obstacle",
    "jacobian_step_p",
    "jacobian_step_t",
    "max_field_rate",
    "gains",
    "v_r",
    "k_g",
    "k_p",
    "k_vi",
    "k_v",
    "k_o",
    "k_wi",
    "k_w",
    "control",
    "mode",
    "yaw",
    "psi_d",
    "max_tilt_deg",
    "min_accel",
    "max_thrust",
    "rates",
    "plant_hz",
    "outer_hz",
    "plant_substeps",
    "log_every",
    "obstacle",
    "shape",
    "type",
    "radius",
    "half_extents",
    "half_height",
    "points",
    "vertices",
    "triangles",
    "position",
    "rotation",
    "velocity",
    "angular_velocity",
    "disturbance",
    "t_start",
    "t_end",
    "force",
    "torque",
    "initial",
    "orientation",
    "omega_world",
    "deadlines",
    "inner_us",
    "outer_ms",
    "failsafe",
    "setpoint_budget_ms",
    "hold_s",
    "descent_speed",
    "state_budget_ms",
    "field_budget_ms",
    "command_budget_ms",
    "lockstep_wait_ms",
    "on_process_exit",
    "restart_limit",
    "restart_delay_ms",
    "mas",
];

const NUMBERS: &[f64] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    2.0,
    1e-300,
    5e-324,
    1e-9,
    1e9,
    -1e9,
    1e300,
    -1e300,
    f64::MAX,
    f64::MIN,
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.6,
    0.8,
    1.2,
    1000.0,
    100.0,
    89.999999,
    90.0,
    std::f64::consts::TAU,
];

const INTEGERS: &[i64] = &[
    0,
    1,
    -1,
    2,
    3,
    4,
    7,
    8,
    1_000_000,
    u32::MAX as i64,
    u32::MAX as i64 + 1,
    i64::MAX,
    i64::MIN,
];

const STRINGS: &[&str] = &[
    "",
    " ",
    "s",
    "t",
    "0",
    "q",
    "#",
    "{s}",
    "s s",
    "10*cos(s)",
    "10*sin(s)",
    "2*sin(0.5*t) + 0.05*(10*cos(s))^2",
    "1/s",
    "1/(s-s)",
    "0/0",
    "ln(s)",
    "log(0)",
    "sqrt(-1)",
    "sqrt(s)",
    "s^1e308",
    "10^400",
    "1e308*1e308",
    "exp(1000*s)",
    "exp(exp(exp(s)))",
    "atan2(s, t)",
    "atan2(0, 0)",
    "min(s, t)",
    "max(s, 2*t)",
    "max(s,",
    "floor(s)",
    "round(t)",
    "fract(s*t)",
    "signum(s)",
    "abs(s)",
    "tan(s)",
    "asin(s)",
    "acosh(s)",
    "atanh(s)",
    "cbrt(s)",
    "s^-1",
    "s^0.5",
    "s^s",
    "-s^2",
    "-(s^2)",
    "π*s",
    "TAU*t",
    "E^s",
    "((((((((((((((((s))))))))))))))))",
    "s*t^2",
    "ball",
    "cuboid",
    "capsule",
    "cylinder",
    "convex_hull",
    "tri_mesh",
    "quad_x",
    "quad_plus",
    "hex_x",
    "torque",
    "rate",
    "fixed",
    "field",
    "increasing",
    "decreasing",
    "inf",
    "nan",
    "stop",
    "restart",
];

/// Operators the decoder joins expression fragments with.
const JOINS: &[&str] = &["+", "-", "*", "/", "^", " ", "(", ")", ","];

/// Reads the fuzzer's bytes; zeros once they run out.
struct Bytes<'a> {
    data: &'a [u8],
}

impl Bytes<'_> {
    fn byte(&mut self) -> u8 {
        match self.data.split_first() {
            Some((&b, rest)) => {
                self.data = rest;
                b
            }
            None => 0,
        }
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.byte(), self.byte()])
    }
    fn f64(&mut self) -> f64 {
        let mut b = [0; 8];
        for x in &mut b {
            *x = self.byte();
        }
        f64::from_le_bytes(b)
    }
    fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.u16() as usize % items.len()]
    }
    fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

#[derive(Debug, Clone)]
enum Seg {
    Key(String),
    Index(usize),
}

/// Paths of every value in the tree (tables, arrays and leaves), depth first.
fn paths(value: &toml::Value, prefix: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    out.push(prefix.clone());
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                prefix.push(Seg::Key(k.clone()));
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                prefix.push(Seg::Index(i));
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

fn get_mut<'v>(value: &'v mut toml::Value, path: &[Seg]) -> Option<&'v mut toml::Value> {
    let mut v = value;
    for seg in path {
        v = match (seg, v) {
            (Seg::Key(k), toml::Value::Table(t)) => t.get_mut(k)?,
            (Seg::Index(i), toml::Value::Array(a)) => a.get_mut(*i)?,
            _ => return None,
        };
    }
    Some(v)
}

fn expression(b: &mut Bytes) -> String {
    let n = 1 + b.byte() % 4;
    let mut s = b.pick(STRINGS).to_string();
    for _ in 1..n {
        s.push_str(b.pick(JOINS));
        s.push_str(b.pick(STRINGS));
    }
    s
}

fn number(b: &mut Bytes) -> f64 {
    match b.byte() % 4 {
        0 => b.f64(),
        1 => b.pick(NUMBERS) * f64::powi(2.0, i32::from(b.byte() as i8)),
        _ => b.pick(NUMBERS),
    }
}

/// A value of any TOML type, including nested ones.
fn any_value(b: &mut Bytes, depth: u32) -> toml::Value {
    match b.byte() % 8 {
        0 | 1 => toml::Value::Float(number(b)),
        2 => toml::Value::Integer(b.pick(INTEGERS)),
        3 => toml::Value::String(expression(b)),
        4 => toml::Value::Boolean(b.byte() & 1 == 1),
        5 if depth < 6 => {
            let n = b.byte() % 5;
            toml::Value::Array((0..n).map(|_| any_value(b, depth + 1)).collect())
        }
        6 if depth < 6 => {
            let mut t = toml::Table::new();
            for _ in 0..b.byte() % 4 {
                t.insert(b.pick(KEYS).to_string(), any_value(b, depth + 1));
            }
            toml::Value::Table(t)
        }
        _ => toml::Value::Array(
            (0..3)
                .map(|_| toml::Value::Float(b.pick(NUMBERS)))
                .collect(),
        ),
    }
}

/// Decodes `data` into edits of a shipped scenario and returns the edited file, or `None` when
/// the tree cannot be written as TOML (a table inside an array of values after edits, say).
///
/// Byte layout: one byte picks the seed, then each edit is an opcode byte, a 16-bit path index
/// (into the tree's values, depth first) and the opcode's operands, until the bytes run out (at
/// most 32 edits).
pub fn mutated_scenario(data: &[u8]) -> Option<String> {
    let mut b = Bytes { data };
    let seed = SEEDS[b.byte() as usize % SEEDS.len()];
    let mut root = toml::Value::Table(seed.parse::<toml::Table>().ok()?);
    for _ in 0..32 {
        if b.is_empty() {
            break;
        }
        let op = b.byte();
        let mut all = Vec::new();
        paths(&root, &mut Vec::new(), &mut all);
        let path = all[b.u16() as usize % all.len()].clone();
        match op % 12 {
            // Replace the value (or a scalar leaf) by a hostile one of its own type.
            0..=3 => {
                let new = match get_mut(&mut root, &path)? {
                    toml::Value::Float(_) | toml::Value::Integer(_) if op.is_multiple_of(2) => {
                        toml::Value::Float(number(&mut b))
                    }
                    toml::Value::Float(_) | toml::Value::Integer(_) => {
                        toml::Value::Integer(b.pick(INTEGERS))
                    }
                    toml::Value::String(_) => toml::Value::String(expression(&mut b)),
                    toml::Value::Boolean(x) => toml::Value::Boolean(!*x),
                    toml::Value::Array(a) if !a.is_empty() => {
                        let i = b.byte() as usize % a.len();
                        let v = number(&mut b);
                        let mut a = a.clone();
                        a[i] = toml::Value::Float(v);
                        toml::Value::Array(a)
                    }
                    _ => any_value(&mut b, 0),
                };
                *get_mut(&mut root, &path)? = new;
            }
            // Any value of any type.
            4 | 5 => {
                let v = any_value(&mut b, 0);
                if path.is_empty() {
                    continue;
                }
                *get_mut(&mut root, &path)? = v;
            }
            // Remove the key or element.
            6 => {
                let (last, parent) = path.split_last()?;
                match (last, get_mut(&mut root, parent)?) {
                    (Seg::Key(k), toml::Value::Table(t)) => {
                        t.remove(k);
                    }
                    (Seg::Index(i), toml::Value::Array(a)) => {
                        a.remove(*i);
                    }
                    _ => {}
                }
            }
            // Add a key (known, misplaced or misspelt) to a table, or grow an array.
            7 | 8 => {
                let key = b.pick(KEYS).to_string();
                let v = any_value(&mut b, 0);
                match get_mut(&mut root, &path)? {
                    toml::Value::Table(t) => {
                        t.insert(key, v);
                    }
                    toml::Value::Array(a) => match a.first().cloned() {
                        Some(first) if op.is_multiple_of(2) => a.push(first),
                        _ => a.push(v),
                    },
                    _ => {}
                }
            }
            // Copy one value over another (type confusion between keys).
            9 => {
                let from = all[b.u16() as usize % all.len()].clone();
                let v = get_mut(&mut root, &from)?.clone();
                if path.is_empty() || !matches!(v, toml::Value::Table(_)) && from.is_empty() {
                    continue;
                }
                if let toml::Value::Table(_) = v {
                    if path.len() < from.len() {
                        continue; // a table into its own descendant would nest forever
                    }
                }
                *get_mut(&mut root, &path)? = v;
            }
            // Scale a number.
            10 => {
                let k = i32::from(b.byte() as i8);
                if let toml::Value::Float(x) = get_mut(&mut root, &path)? {
                    *x *= f64::powi(2.0, k);
                    if k % 3 == 0 {
                        *x = -*x;
                    }
                }
            }
            // Duplicate the whole obstacle or disturbance list (many shapes).
            _ => {
                if let toml::Value::Table(t) = &mut root {
                    for key in ["obstacle", "disturbance"] {
                        if let Some(toml::Value::Array(a)) = t.get_mut(key) {
                            if a.len() > 64 {
                                continue; // big enough: the field's cost is linear in them
                            }
                            let copy = a.clone();
                            a.extend(copy);
                        }
                    }
                }
            }
        }
    }
    toml::to_string(&root).ok()
}

// ---- mavlink_input: the bridge's link decoder -------------------------------------------------

use igc_mavlink::frame::{self, STX_V2};
use igc_mavlink::hil::{
    self, Accepted, Counters, FilterConfig, LinkDecoder, MavMessage, StateSource,
};
use mavlink::Message as _;

/// Target `mavlink_input`. The first byte picks the state source the filter expects (bit 1),
/// the chunk size the stream is pushed in (bits 2..) and whether the rest is the raw link stream
/// (bit 0 clear) or a recipe of frames ([`mavlink_stream`]): valid frames of the messages the
/// bridge reads, with mutations (bits flipped with or without a fixed checksum, truncation,
/// other system ids, duplicates, garbage between, MAVLink 1). Returns the decoder's counters.
///
/// Checked: no panic; every byte is counted; accepted states are finite, unit-attitude and in
/// strictly increasing time; the counters agree with what came out.
pub fn mavlink_input(data: &[u8]) -> Counters {
    let mut b = Bytes { data };
    let mode = b.byte();
    let config = FilterConfig {
        source: if mode & 2 == 0 {
            StateSource::Odometry
        } else {
            StateSource::HilStateQuaternion
        },
        ..FilterConfig::default()
    };
    let stream = if mode & 1 == 0 {
        b.data.to_vec()
    } else {
        mavlink_stream(&mut b)
    };
    const CHUNKS: [usize; 7] = [usize::MAX, 1, 2, 7, 64, 280, 13];
    let size = CHUNKS[(mode >> 2) as usize % CHUNKS.len()];
    let mut dec = LinkDecoder::new(config);
    let mut accepted = Vec::new();
    for chunk in stream.chunks(size.clamp(1, stream.len().max(1))) {
        accepted.extend(dec.push(chunk));
    }
    accepted.extend(dec.push(&[]));
    let c = *dec.counters();
    assert_eq!(c.bytes, stream.len() as u64);
    let mut last = None;
    let (mut states, mut heartbeats) = (0, 0);
    for a in &accepted {
        match a {
            Accepted::State(s) => {
                states += 1;
                let finite = |v: &igc::Vector3<f64>| v.iter().all(|x| x.is_finite());
                assert!(
                    finite(&s.p) && finite(&s.v) && finite(&s.omega_world),
                    "{s:?}"
                );
                let q = s.o.quaternion();
                assert!((q.norm() - 1.0).abs() < 1e-9, "{s:?}");
                assert!(last.is_none_or(|t| s.time_usec > t), "{s:?} after {last:?}");
                last = Some(s.time_usec);
            }
            Accepted::Heartbeat => heartbeats += 1,
            Accepted::Sensor(_) | Accepted::Gnss(_) => {}
        }
    }
    assert_eq!((c.states, c.heartbeats), (states, heartbeats), "{c:?}");
    assert!(c.frames >= c.states + c.heartbeats, "{c:?}");
    c
}

/// Ids of the messages the filter reads, and a few it does not.
const MESSAGE_IDS: &[u32] = &[
    331, 115, 0, 30, 31, 32, 33, 93, 105, 107, 113, 24, 74, 12915,
];

const F32S: &[f32] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1e6,
    1.000_001e6,
    -1e6,
    f32::MAX,
    f32::MIN_POSITIVE,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    0.9,
    1.1,
];

/// A plant state from the fuzzer's bytes: mostly plausible, sometimes extreme.
fn link_state(b: &mut Bytes) -> igc::plant::PlantState {
    let mut v = || {
        let k = b.byte();
        if k < 32 {
            number(b)
        } else {
            f64::from(k as i8) * 0.25
        }
    };
    let p = igc::Vector3::new(v(), v(), v());
    let vel = igc::Vector3::new(v(), v(), v());
    let w = igc::Vector3::new(v(), v(), v());
    let q = nalgebra::Quaternion::new(v(), v(), v(), v());
    let o = nalgebra::UnitQuaternion::try_new(q, 1e-6).unwrap_or_default();
    igc::plant::PlantState {
        t: 0.0,
        p,
        v: vel,
        o,
        omega_world: w,
        rotor_forces: [0.0; igc::rotors::MAX_ROTORS],
    }
}

/// Decodes the rest of the bytes into a link stream (see [`mavlink_input`]).
fn mavlink_stream(b: &mut Bytes) -> Vec<u8> {
    let mut out = Vec::new();
    let mut time_usec = 0u64;
    let mut seq = 0u8;
    let mut previous: Vec<u8> = Vec::new();
    for _ in 0..64 {
        if b.is_empty() {
            break;
        }
        let op = b.byte();
        let system = if b.byte() < 224 { 1 } else { b.byte() };
        time_usec = match b.byte() {
            0 => time_usec,                           // a duplicate time
            1 => time_usec.saturating_sub(1000),      // reordered
            255 => u64::from_le_bytes([b.byte(); 8]), // far jump
            k => time_usec.saturating_add(u64::from(k) * 100),
        };
        seq = seq.wrapping_add(1);
        let message = match op % 9 {
            0 | 1 => Some(MavMessage::ODOMETRY(hil::odometry(
                &link_state(b),
                time_usec,
            ))),
            2 => Some(MavMessage::HIL_STATE_QUATERNION(hil::hil_state_quaternion(
                &link_state(b),
                time_usec,
                &hil::Home::default(),
            ))),
            3 => Some(MavMessage::HEARTBEAT(hil::heartbeat(b.byte() & 1 == 1))),
            4 => MavMessage::default_message_from_id(b.pick(MESSAGE_IDS)),
            _ => None,
        };
        let mut frame = match (message, op % 9) {
            (Some(m), _) => frame::encode(system, hil::PEER_COMPONENT, seq, &m),
            // A frame with any payload, its checksum right: reaches the payload decoder.
            (None, 5) => {
                let id = if b.byte() < 200 {
                    b.pick(MESSAGE_IDS)
                } else {
                    u32::from(b.u16())
                };
                let n = b.byte();
                let mut f = vec![STX_V2, n, 0, 0, seq, system, hil::PEER_COMPONENT];
                f.extend_from_slice(&id.to_le_bytes()[..3]);
                f.extend((0..n).map(|_| b.byte()));
                f.extend([0, 0]);
                frame::write_checksum(&mut f);
                f
            }
            // The previous frame again (a duplicate on the link).
            (None, 6) => previous.clone(),
            // Noise.
            (None, 7) => (0..b.byte() % 40).map(|_| b.byte()).collect(),
            // MAVLink 1.
            _ => {
                let mut f = Vec::new();
                let header = mavlink::MavHeader {
                    system_id: system.into(),
                    component_id: hil::PEER_COMPONENT,
                    sequence: seq,
                };
                let hb = MavMessage::HEARTBEAT(hil::heartbeat(false));
                let _ = mavlink::write_v1_msg(&mut f, header, &hb);
                f
            }
        };
        if !frame.is_empty() {
            let i = b.u16() as usize % frame.len();
            match b.byte() % 10 {
                // A payload value replaced, checksum fixed: hostile values in a valid frame.
                4 | 5 if frame.len() > 12 => {
                    let at = 10 + i % (frame.len() - 12);
                    if b.byte() & 1 == 0 {
                        frame[at] = b.byte();
                    } else if at + 4 <= frame.len() - 2 {
                        let x = b.pick(F32S).to_le_bytes();
                        frame[at..at + 4].copy_from_slice(&x);
                    }
                    frame::write_checksum(&mut frame);
                }
                // A bit flipped on the wire.
                6 => frame[i] ^= 1 << (b.byte() % 8),
                // Truncated.
                7 => frame.truncate(i),
                // A header byte changed (length, flags, system, id), checksum fixed.
                8 if frame.len() > 10 => {
                    frame[1 + i % 9] = b.byte();
                    frame::write_checksum(&mut frame);
                }
                // Signed flag set (13 more bytes expected).
                9 if frame.len() > 2 && frame[0] == STX_V2 => {
                    frame[2] |= 1;
                    frame::write_checksum(&mut frame);
                    frame.extend((0..13).map(|_| b.byte()));
                }
                _ => {}
            }
        }
        out.extend_from_slice(&frame);
        previous = frame;
    }
    out
}

// ---- gcs_input: the ground-station endpoint (frame reader, budgets, gate, signing, answers) ---

use igc_mavlink::endpoint::{Answer, Endpoint, Now};
use igc_mavlink::frame::{Framing, LinkCounters};
use igc_mavlink::gate::GcsConfig;
use igc_mavlink::inbound::{answer_len, Admission, Inbound, Limits};
use igc_mavlink::signing::{Key, Signing};
use mavlink::dialects::common as mav;
use std::net::SocketAddr;

/// The scenario the endpoint flies (read once: the fuzzer runs the target millions of times).
fn gcs_scenario() -> &'static igc::scenario::Scenario {
    static SCENARIO: std::sync::OnceLock<igc::scenario::Scenario> = std::sync::OnceLock::new();
    SCENARIO.get_or_init(|| {
        igc::scenario::Scenario::from_str_at(SEEDS[0], Path::new("paper-simulink.toml"))
            .unwrap_or_else(|e| panic!("{e}"))
    })
}

/// What one `gcs_input` run saw, for the regression tests.
#[derive(Debug)]
pub struct GcsOutcome {
    /// The frame reader's byte and frame counters (what `gcs.json` reports as `link`).
    pub link: LinkCounters,
    /// Datagrams (or stream chunks) the input decoded into, each sent to the reader.
    pub datagrams: usize,
    /// Messages the endpoint sent in answer.
    pub answers: usize,
    /// Changes sent on to the plant's slot.
    pub changes: usize,
}

/// The senders of the fuzzed link: 0 is the ground station (255/190, the only one with the
/// key); 1 another system; 2 the ground station's ids from another address; 3 any ids.
const SENDERS: usize = 4;

fn sender_address(i: usize) -> SocketAddr {
    SocketAddr::from(([127, 0, 0, 1], 14_550 + i as u16))
}

const PARAM_NAMES: &[&str] = &[
    "k_v",
    "v_r",
    "lambda",
    "d_in",
    "psi_d",
    "",
    "nope",
    "k_g_obstacle",
];

const COMMANDS: &[u32] = &[512, 520, 410, 400, 176, 246, 511, 45_000, 0];

/// One message a sender might send (its fields from the fuzzer's bytes).
#[allow(deprecated)] // MISSION_REQUEST, as ground stations still send it
fn gcs_message(b: &mut Bytes) -> MavMessage {
    let target_system = if b.byte() < 240 { 1 } else { b.byte() };
    let target_component = if b.byte() < 240 { 1 } else { b.byte() };
    match b.byte() % 10 {
        0 | 1 => MavMessage::PARAM_SET(mav::PARAM_SET_DATA {
            param_value: b.pick(F32S),
            target_system,
            target_component,
            param_id: b.pick(PARAM_NAMES).into(),
            param_type: mav::MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
        2 => MavMessage::PARAM_REQUEST_LIST(mav::PARAM_REQUEST_LIST_DATA {
            target_system,
            target_component,
        }),
        3 => MavMessage::PARAM_REQUEST_READ(mav::PARAM_REQUEST_READ_DATA {
            param_index: b.u16() as i16 % 24,
            target_system,
            target_component,
            param_id: b.pick(PARAM_NAMES).into(),
        }),
        4 => MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
            mavtype: mav::MavType::MAV_TYPE_GCS,
            ..Default::default()
        }),
        5 => {
            let id = b.pick(COMMANDS);
            let mut m = MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
                target_system,
                target_component,
                param1: b.pick(F32S),
                ..Default::default()
            });
            if let MavMessage::COMMAND_LONG(c) = &mut m {
                if let Some(cmd) = num_traits_from_u32(id) {
                    c.command = cmd;
                }
            }
            m
        }
        6 => MavMessage::MISSION_COUNT(mav::MISSION_COUNT_DATA {
            count: b.u16(),
            target_system,
            target_component,
            ..Default::default()
        }),
        7 => MavMessage::TIMESYNC(mav::TIMESYNC_DATA {
            tc1: 0,
            ts1: b.u16() as i64,
            target_system,
            target_component,
        }),
        8 => MavMessage::FILE_TRANSFER_PROTOCOL(mav::FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system,
            target_component,
            payload: {
                let mut p = [0u8; 251];
                for x in p.iter_mut().take(16) {
                    *x = b.byte();
                }
                p
            },
        }),
        _ => MavMessage::MISSION_REQUEST(mav::MISSION_REQUEST_DATA {
            seq: b.u16(),
            target_system,
            target_component,
            ..Default::default()
        }),
    }
}

/// A `MavCmd` the dialect knows, by id.
fn num_traits_from_u32(id: u32) -> Option<mav::MavCmd> {
    let mut payload = [0u8; 33];
    payload[28..30].copy_from_slice(&(id as u16).to_le_bytes());
    match MavMessage::parse(mavlink::MavlinkVersion::V2, 76, &payload) {
        Ok(MavMessage::COMMAND_LONG(c)) => Some(c.command),
        _ => None,
    }
}

/// Sets the signed flag of a MAVLink 2 frame and fixes its checksum (no signature appended).
fn flag_signed(frame: &mut [u8]) {
    if frame.len() > 2 && frame[0] == STX_V2 {
        frame[2] |= 1;
        frame::write_checksum(frame);
    }
}

/// One datagram of the fuzzed link: its sender, its bytes, ms since the previous one.
type Datagram = (usize, Vec<u8>, u8);

/// Decodes the fuzzer's bytes into datagrams, and the frames signed with the key.
///
/// Each datagram starts with a sender byte and a gap byte (ms since the previous one). Raw
/// mode: then a length byte and that many bytes. Recipe mode: an opcode and a message
/// ([`gcs_message`]) framed with the sender's ids, signed with the key (the ground station
/// only), with a wrong key or not at all, then cut, flagged signed without a signature,
/// doubled, bit-flipped, replaced by the ground station's last frame (a replay) or left alone.
fn gcs_datagrams(b: &mut Bytes, raw: bool, key: &Key) -> (Vec<Datagram>, Vec<Vec<u8>>) {
    let mut out = Vec::new();
    let mut signed_with_key = Vec::new();
    let mut own = Signing::new(key.clone(), 1);
    let mut wrong = Signing::new(Key::from_passphrase("guess"), 1);
    let mut seq = 0u8;
    let mut ts = 500_000_000_000u64;
    for _ in 0..96 {
        if b.is_empty() {
            break;
        }
        let sender = b.byte() as usize % SENDERS;
        let gap_ms = b.byte();
        if raw {
            let n = b.byte() as usize;
            out.push((
                sender,
                (0..n).map(|_| b.byte()).collect::<Vec<u8>>(),
                gap_ms,
            ));
            continue;
        }
        let op = b.byte();
        let system = match sender {
            0 | 2 => 255,
            1 => 250,
            _ => b.byte(),
        };
        let m = gcs_message(b);
        seq = seq.wrapping_add(1);
        let mut frame = frame::encode(system, 190, seq, &m);
        ts += 1 + u64::from(b.byte());
        match (op >> 4) % 4 {
            1 if sender == 0 => {
                own.sign(&mut frame, ts);
                signed_with_key.push(frame.clone());
            }
            2 => wrong.sign(&mut frame, ts),
            _ => {}
        }
        match op % 8 {
            // Cut before its end (a frame the next datagram must not complete).
            0 => {
                let at = b.u16() as usize % frame.len().max(1);
                frame.truncate(at);
            }
            // Flagged signed, without the 13 signature bytes.
            1 => flag_signed(&mut frame),
            // Two frames in one datagram (the second from the same sender).
            2 => {
                let second = frame::encode(system, 190, seq, &gcs_message(b));
                frame.extend(second);
            }
            // A bit flipped on the way.
            3 if !frame.is_empty() => {
                let i = b.u16() as usize % frame.len();
                frame[i] ^= 1 << (b.byte() % 8);
            }
            // The ground station's last signed frame again (a replay), from this sender.
            4 => {
                if let Some((_, last, _)) = out.iter().rev().find(|(s, _, _)| *s == 0) {
                    frame = last.clone();
                }
            }
            _ => {}
        }
        out.push((sender, frame, gap_ms));
    }
    (out, signed_with_key)
}

/// Target `gcs_input`. The first byte: signing on (bit 0), raw datagrams or a recipe (bit 1,
/// [`gcs_datagrams`]), UDP datagrams or a TCP stream (bit 2; a stream has one peer and no
/// addresses). Every datagram goes through what `igc-gcs` does with it: the reader thread's
/// [`Admission`] (UDP), then [`Inbound::on_bytes`], then the paced parameter lists.
///
/// Checked: no panic; every byte counted (`bytes = frame_bytes + garbage_bytes +
/// unfinished_bytes +` what a stream holds); on UDP a change reaches the plant's slot only in
/// a datagram from the address the gate has bound (with signing on, in a recipe, only in a
/// frame signed with the key, which only the ground station holds); the gate's counters add up; every answer encodes, and all
/// answers together stay within the answer budgets for the time that passed.
pub fn gcs_input(data: &[u8]) -> GcsOutcome {
    let mut b = Bytes { data };
    let mode = b.byte();
    let signing_on = mode & 1 != 0;
    let raw = mode & 2 == 0;
    let framing = if mode & 4 == 0 {
        Framing::Datagrams
    } else {
        Framing::Stream
    };
    let key = Key::from_passphrase("correct horse battery staple");
    let (datagrams, signed_with_key) = gcs_datagrams(&mut b, raw, &key);
    let sc = gcs_scenario();
    let mut endpoint = Endpoint::new(sc);
    let limits = Limits::default();
    let gcs = GcsConfig {
        system_id: 255,
        component_id: None,
    };
    let mut inbound = Inbound::new(gcs, sc.hil.system_id, framing, limits, signing_on);
    let mut admission = Admission::new(limits, 0);
    let mut vehicle_signing = signing_on.then(|| Signing::new(key.clone(), 0));
    let mut now_ns = 0i64;
    let mut pushed = 0u64;
    let (mut answers, mut answer_bytes, mut changes) = (0usize, 0usize, 0usize);
    let count = |a: &[Answer], answers: &mut usize, bytes: &mut usize| {
        for x in a {
            if let Answer::Message(m) = x {
                let _ = frame::encode(1, 1, 0, m);
            }
            *bytes += answer_len(x, signing_on);
        }
        *answers += a.len();
    };
    for (sender, bytes, gap_ms) in &datagrams {
        now_ns += i64::from(*gap_ms) * 1_000_000;
        let from = (framing == Framing::Datagrams).then(|| sender_address(*sender));
        if let Some(addr) = from {
            if !admission.admit(addr, bytes.len(), inbound.ground_station_address(), now_ns) {
                continue;
            }
        }
        pushed += bytes.len() as u64;
        let now = Now {
            clock_ns: now_ns,
            ..Now::default()
        };
        let before = endpoint.outbox.len();
        let a = inbound.on_bytes(
            bytes,
            from,
            &mut endpoint,
            vehicle_signing.as_mut(),
            500_000_000_000 + (now_ns / 10_000) as u64,
            &now,
        );
        count(&a, &mut answers, &mut answer_bytes);
        if endpoint.outbox.len() > before {
            if let Some(addr) = from {
                assert_eq!(
                    inbound.gate.bound(),
                    Some(Some(addr)),
                    "a change from {addr}, not the bound address"
                );
                // Only the ground station holds the key: a change passes in a frame it signed
                // (its own datagram, or another sender's replay of it that came first).
                if signing_on && !raw {
                    let carries = |f: &Vec<u8>| bytes.windows(f.len()).any(|w| w == f.as_slice());
                    assert!(
                        signed_with_key.iter().any(carries),
                        "a change without a frame signed with the key, from sender {sender}"
                    );
                }
            }
            changes += endpoint.outbox.len() - before;
        }
        endpoint.outbox.clear();
        let paced = inbound.paced(&endpoint, now_ns);
        count(&paced, &mut answers, &mut answer_bytes);
        let _ = endpoint.expire(&now);
    }
    // The rest of the parameter lists.
    for _ in 0..64 {
        if inbound.lists_in_progress() == 0 {
            break;
        }
        now_ns += 10_000_000;
        let paced = inbound.paced(&endpoint, now_ns);
        count(&paced, &mut answers, &mut answer_bytes);
    }
    let link = inbound.reader.counters;
    assert_eq!(link.bytes, pushed, "{link:?}");
    assert_eq!(
        link.bytes,
        link.frame_bytes
            + link.garbage_bytes
            + link.unfinished_bytes
            + inbound.reader.buffered() as u64,
        "{link:?}"
    );
    if framing == Framing::Stream {
        assert_eq!(link.unfinished_frames, 0, "{link:?}");
    }
    let g = inbound.gate.counters;
    assert_eq!(g.changes, g.authorised + g.refused(), "{g:?}");
    let l = inbound.counters;
    assert!(
        l.dropped_changes + l.dropped_lists + l.dropped_reads <= link.frames,
        "{l:?} {link:?}"
    );
    // The ground station's own budget and everyone else's, for the time that passed.
    let t_s = now_ns as f64 * 1e-9;
    let budget = |r: igc_mavlink::inbound::Rate| r.burst + r.per_s * t_s;
    let bound = budget(limits.answer_bytes) + budget(limits.others_answer_bytes);
    assert!(
        answer_bytes as f64 <= bound + 1.0,
        "{answer_bytes} answer bytes in {t_s} s, budget {bound}"
    );
    GcsOutcome {
        link,
        datagrams: datagrams.len(),
        answers,
        changes,
    }
}
