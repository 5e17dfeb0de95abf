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
    let field = &sim.guidance.law.field;
    let mut points: Vec<(igc::Vector3<f64>, f64)> = sc
        .obstacles
        .iter()
        .take(8)
        .map(|o| (o.position.into(), 0.0))
        .collect();
    let on_curve = field.curve.position(sc.curve.s_min, 0.0);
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
        }
    }
    assert_eq!((c.states, c.heartbeats), (states, heartbeats), "{c:?}");
    assert!(c.frames >= c.states + c.heartbeats, "{c:?}");
    c
}

const STX_V2: u8 = 0xFD;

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

/// Fixes the checksum of a MAVLink 2 frame after an edit (when the frame is complete).
fn fix_crc(frame: &mut [u8]) {
    if frame.len() < 12 || frame[0] != STX_V2 {
        return;
    }
    let n = frame[1] as usize;
    if frame.len() < 12 + n {
        return;
    }
    let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let crc = mavlink::calculate_crc(&frame[1..10 + n], MavMessage::extra_crc(id));
    frame[10 + n..12 + n].copy_from_slice(&crc.to_le_bytes());
}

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
            (Some(m), _) => hil::encode(system, hil::PEER_COMPONENT, seq, &m),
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
                fix_crc(&mut f);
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
                    fix_crc(&mut frame);
                }
                // A bit flipped on the wire.
                6 => frame[i] ^= 1 << (b.byte() % 8),
                // Truncated.
                7 => frame.truncate(i),
                // A header byte changed (length, flags, system, id), checksum fixed.
                8 if frame.len() > 10 => {
                    frame[1 + i % 9] = b.byte();
                    fix_crc(&mut frame);
                }
                // Signed flag set (13 more bytes expected).
                9 if frame.len() > 2 && frame[0] == STX_V2 => {
                    frame[2] |= 1;
                    fix_crc(&mut frame);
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
