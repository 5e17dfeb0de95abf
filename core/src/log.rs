//! One row of `log.csv` (the column contract of `docs/src/contracts.md`, plus extra columns for
//! the figures). Written by the in-process `sim` and by the recorder, so both logs compare
//! byte for byte.
//!
//! The trailing rotor columns depend on the vehicle ([`Layout`]): `f1..f4` always (zeros
//! without a rotor model), `f5..fN` for a vehicle with `N > 4` rotors, and `sat` (what the
//! allocator gave up to the rotor limits) for any vehicle with a rotor model. A scenario
//! without a rotor model logs exactly the columns it logged before rotor geometries existed.

use crate::msg::ParamsMsg;
use crate::param::{source, status, Param};
use crate::rotors::{RotorForces, MAX_ROTORS};

/// One logged instant. Vectors are world frame unless named `_body`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogRow {
    /// Plant time, s.
    pub t: f64,
    /// Position, m.
    pub p: [f64; 3],
    /// Velocity, m/s.
    pub v: [f64; 3],
    /// Orientation `[w, x, y, z]`, body to world.
    pub q: [f64; 4],
    /// World-frame angular velocity, rad/s.
    pub omega_world: [f64; 3],
    /// `|D|`, distance to the curve, m.
    pub dist: f64,
    /// Distance to the nearest obstacle surface, m (`inf` without obstacles).
    pub obs_dist: f64,
    /// Total thrust applied, N.
    pub u_t: f64,
    /// Torque command, world frame, N m (rate mode: the torque the vehicle's rate loop made).
    pub tau: [f64; 3],
    /// 0 follow, 1 blend, 2 avoid.
    pub mode: u8,
    /// 0 none; failsafe codes are documented with the watchdogs.
    pub failsafe: crate::failsafe::Code,
    /// Speed `|v|`, m/s.
    pub speed: f64,
    /// Closest curve point `r*`, m.
    pub r_star: [f64; 3],
    /// Its curve parameter `s*`.
    pub s_star: f64,
    /// Field `F`, m/s.
    pub field: [f64; 3],
    /// Errors of the four steps (`z_p = D`).
    pub z_p: [f64; 3],
    /// `z_v = v - F`, m/s.
    pub z_v: [f64; 3],
    /// `z_vI`, m.
    pub z_vi: [f64; 3],
    /// `z_o`, rad.
    pub z_o: [f64; 3],
    /// `z_w`, rad/s.
    pub z_w: [f64; 3],
    /// `z_wI`, rad.
    pub z_wi: [f64; 3],
    /// Desired orientation `[w, x, y, z]`.
    pub q_d: [f64; 4],
    /// Lyapunov functions `V_{p,v}` and `V_{o,w}`.
    pub v_pv: f64,
    /// `V_{o,w}`.
    pub v_ow: f64,
    /// Rotor forces after mixing and saturation, N (zeros without a rotor model).
    pub rotor_forces: RotorForces,
    /// What the allocator gave up to the rotor limits ([`crate::rotors::saturation_bits`]).
    pub saturation: u8,
    /// The estimator's position, m (logged with `[sensors]` only; the truth is `p`).
    pub est_p: [f64; 3],
    /// The estimator's velocity, m/s.
    pub est_v: [f64; 3],
    /// The estimator's orientation `[w, x, y, z]`, body to world.
    pub est_q: [f64; 4],
    /// The flight's phase (`crate::flight::Phase` code; logged with `[flight]` only).
    pub phase: u8,
}

// ---------------------------------------------------------------------------------------------
// Columns
// ---------------------------------------------------------------------------------------------

/// Where one column's value lives inside a [`LogRow`].
enum Slot<'a> {
    F(&'a mut f64),
    U(&'a mut u8),
    /// The failsafe code (16 bits).
    W(&'a mut u16),
}

type Accessor = fn(&mut LogRow) -> Slot<'_>;

/// The single table that defines the column order, the names and where each value lives: the
/// writer, the reader and [`CSV_HEADER`] are all derived from it, so they cannot drift apart.
const COLUMNS: [(&str, Accessor); NCOLS] = [
    // --- contract columns (docs/src/contracts.md), this exact order ---
    ("t", |r| Slot::F(&mut r.t)),
    ("px", |r| Slot::F(&mut r.p[0])),
    ("py", |r| Slot::F(&mut r.p[1])),
    ("pz", |r| Slot::F(&mut r.p[2])),
    ("vx", |r| Slot::F(&mut r.v[0])),
    ("vy", |r| Slot::F(&mut r.v[1])),
    ("vz", |r| Slot::F(&mut r.v[2])),
    ("qw", |r| Slot::F(&mut r.q[0])),
    ("qx", |r| Slot::F(&mut r.q[1])),
    ("qy", |r| Slot::F(&mut r.q[2])),
    ("qz", |r| Slot::F(&mut r.q[3])),
    ("wx", |r| Slot::F(&mut r.omega_world[0])),
    ("wy", |r| Slot::F(&mut r.omega_world[1])),
    ("wz", |r| Slot::F(&mut r.omega_world[2])),
    ("dist", |r| Slot::F(&mut r.dist)),
    ("obs_dist", |r| Slot::F(&mut r.obs_dist)),
    ("uT", |r| Slot::F(&mut r.u_t)),
    ("taux", |r| Slot::F(&mut r.tau[0])),
    ("tauy", |r| Slot::F(&mut r.tau[1])),
    ("tauz", |r| Slot::F(&mut r.tau[2])),
    ("mode", |r| Slot::U(&mut r.mode)),
    ("failsafe", |r| Slot::W(&mut r.failsafe)),
    // --- extra columns for the figures ---
    ("speed", |r| Slot::F(&mut r.speed)),
    ("rsx", |r| Slot::F(&mut r.r_star[0])),
    ("rsy", |r| Slot::F(&mut r.r_star[1])),
    ("rsz", |r| Slot::F(&mut r.r_star[2])),
    ("s_star", |r| Slot::F(&mut r.s_star)),
    ("Fx", |r| Slot::F(&mut r.field[0])),
    ("Fy", |r| Slot::F(&mut r.field[1])),
    ("Fz", |r| Slot::F(&mut r.field[2])),
    ("zpx", |r| Slot::F(&mut r.z_p[0])),
    ("zpy", |r| Slot::F(&mut r.z_p[1])),
    ("zpz", |r| Slot::F(&mut r.z_p[2])),
    ("zvx", |r| Slot::F(&mut r.z_v[0])),
    ("zvy", |r| Slot::F(&mut r.z_v[1])),
    ("zvz", |r| Slot::F(&mut r.z_v[2])),
    ("zvix", |r| Slot::F(&mut r.z_vi[0])),
    ("zviy", |r| Slot::F(&mut r.z_vi[1])),
    ("zviz", |r| Slot::F(&mut r.z_vi[2])),
    ("zox", |r| Slot::F(&mut r.z_o[0])),
    ("zoy", |r| Slot::F(&mut r.z_o[1])),
    ("zoz", |r| Slot::F(&mut r.z_o[2])),
    ("zwx", |r| Slot::F(&mut r.z_w[0])),
    ("zwy", |r| Slot::F(&mut r.z_w[1])),
    ("zwz", |r| Slot::F(&mut r.z_w[2])),
    ("zwix", |r| Slot::F(&mut r.z_wi[0])),
    ("zwiy", |r| Slot::F(&mut r.z_wi[1])),
    ("zwiz", |r| Slot::F(&mut r.z_wi[2])),
    ("qdw", |r| Slot::F(&mut r.q_d[0])),
    ("qdx", |r| Slot::F(&mut r.q_d[1])),
    ("qdy", |r| Slot::F(&mut r.q_d[2])),
    ("qdz", |r| Slot::F(&mut r.q_d[3])),
    ("V_pv", |r| Slot::F(&mut r.v_pv)),
    ("V_ow", |r| Slot::F(&mut r.v_ow)),
    ("f1", |r| Slot::F(&mut r.rotor_forces[0])),
    ("f2", |r| Slot::F(&mut r.rotor_forces[1])),
    ("f3", |r| Slot::F(&mut r.rotor_forces[2])),
    ("f4", |r| Slot::F(&mut r.rotor_forces[3])),
    // --- the columns of a vehicle with more than four rotors, then of any rotor model ---
    ("f5", |r| Slot::F(&mut r.rotor_forces[4])),
    ("f6", |r| Slot::F(&mut r.rotor_forces[5])),
    ("f7", |r| Slot::F(&mut r.rotor_forces[6])),
    ("f8", |r| Slot::F(&mut r.rotor_forces[7])),
    ("sat", |r| Slot::U(&mut r.saturation)),
    // --- the estimate, with `[sensors]` ---
    ("est_px", |r| Slot::F(&mut r.est_p[0])),
    ("est_py", |r| Slot::F(&mut r.est_p[1])),
    ("est_pz", |r| Slot::F(&mut r.est_p[2])),
    ("est_vx", |r| Slot::F(&mut r.est_v[0])),
    ("est_vy", |r| Slot::F(&mut r.est_v[1])),
    ("est_vz", |r| Slot::F(&mut r.est_v[2])),
    ("est_qw", |r| Slot::F(&mut r.est_q[0])),
    ("est_qx", |r| Slot::F(&mut r.est_q[1])),
    ("est_qy", |r| Slot::F(&mut r.est_q[2])),
    ("est_qz", |r| Slot::F(&mut r.est_q[3])),
    // --- the flight's phase, with `[flight]` ---
    ("phase", |r| Slot::U(&mut r.phase)),
];

/// Number of columns a log may have (every column of the table).
pub const NCOLS: usize = 74;

/// Number of columns every log has (up to `f4`).
pub const N_ALWAYS: usize = 58;

/// Number of estimate columns (`est_*`, with `[sensors]`).
pub const N_ESTIMATE: usize = 10;

const _: () = assert!(NCOLS == N_ALWAYS + (MAX_ROTORS - 4) + 1 + N_ESTIMATE + 1);

/// Number of leading columns that are the `log.csv` contract of `docs/src/contracts.md`.
pub const N_CONTRACT: usize = 22;

/// Contract columns that a log must have to be read back. `failsafe` is a contract column that
/// is always written, but older logs predate it: read as 0 when absent.
const REQUIRED: usize = 21;

const fn column_names() -> [&'static str; NCOLS] {
    let mut names = [""; NCOLS];
    let mut i = 0;
    while i < NCOLS {
        names[i] = COLUMNS[i].0;
        i += 1;
    }
    names
}

const NAMES: [&str; NCOLS] = column_names();

/// The header of a `log.csv` without a rotor model: the contract columns
/// `t,px,py,pz,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,dist,obs_dist,uT,taux,tauy,tauz,mode,failsafe`
/// (in this order), then the extra columns `speed`, `rs{x,y,z}` (`r*`), `s_star`, `F{x,y,z}`,
/// `zp*`, `zv*`, `zvi*`, `zo*`, `zw*`, `zwi*` (`x,y,z` each), `qd{w,x,y,z}`, `V_pv`, `V_ow`,
/// `f1..f4`. [`Layout::header`] gives any vehicle's.
pub const CSV_HEADER: &[&str] = NAMES.split_at(N_ALWAYS).0;

/// Which columns a log has: decided once, by the vehicle, for the whole file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Rotor columns `f1..fN`, `N` in `4..=MAX_ROTORS`.
    rotor_columns: usize,
    /// The `sat` column.
    saturation: bool,
    /// The `est_*` columns (a scenario with `[sensors]`).
    estimate: bool,
    /// The `phase` column (a scenario with `[flight]`).
    phase: bool,
}

impl Default for Layout {
    /// A vehicle without a rotor model: [`CSV_HEADER`].
    fn default() -> Self {
        Layout {
            rotor_columns: 4,
            saturation: false,
            estimate: false,
            phase: false,
        }
    }
}

impl Layout {
    /// The columns of a vehicle with `rotors` rotors (`None`: no rotor model).
    pub fn for_rotors(rotors: Option<usize>) -> Layout {
        match rotors {
            None => Layout::default(),
            Some(n) => Layout {
                rotor_columns: n.clamp(4, MAX_ROTORS),
                saturation: true,
                estimate: false,
                phase: false,
            },
        }
    }

    /// The columns of a scenario's simulated vehicle (its rotors are the plant's: `[plant]`
    /// over `[vehicle]`).
    pub fn from_scenario(sc: &crate::scenario::Scenario) -> Layout {
        Layout::for_rotors(sc.plant.built().rotors.as_ref().map(|r| r.count()))
            .with_estimate(sc.sensors.is_some())
            .with_phase(sc.flight.is_some())
    }

    /// The same columns, and the `phase` one when `phase`.
    pub fn with_phase(self, phase: bool) -> Layout {
        Layout { phase, ..self }
    }

    /// The same columns, and the `est_*` ones when `estimate`.
    pub fn with_estimate(self, estimate: bool) -> Layout {
        Layout { estimate, ..self }
    }

    /// Indices into [`COLUMNS`] of the columns written, in order.
    fn indices(&self) -> impl Iterator<Item = usize> {
        let sat = NCOLS - N_ESTIMATE - 2;
        let estimate = if self.estimate {
            sat + 1..sat + 1 + N_ESTIMATE
        } else {
            0..0
        };
        (0..N_ALWAYS - 4 + self.rotor_columns)
            .chain(self.saturation.then_some(sat))
            .chain(estimate)
            .chain(self.phase.then_some(NCOLS - 1))
    }

    /// The header's column names.
    pub fn header(&self) -> Vec<&'static str> {
        self.indices().map(|k| NAMES[k]).collect()
    }

    /// Number of columns written.
    pub fn len(&self) -> usize {
        self.indices().count()
    }

    /// Never: every log has the contract columns.
    pub fn is_empty(&self) -> bool {
        false
    }
}

// ---------------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------------

/// Formats `x` with Rust's shortest round-trip formatting: plain decimal (`Display`) for
/// `1e-5 <= |x| < 1e16` and zero, exponent form (`LowerExp`, e.g. `1e-300`) otherwise, and
/// `inf`, `-inf`, `NaN` for the non-finite values. Parsing the text with `str::parse::<f64>`
/// gives back the same bits (NaN payloads excepted), and the same value always gives the same
/// text.
pub fn format_f64(x: f64, out: &mut String) {
    use std::fmt::Write as _;
    let a = x.abs();
    // Writing into a String cannot fail.
    let _ = if x.is_finite() && a != 0.0 && !(1e-5..1e16).contains(&a) {
        write!(out, "{x:e}")
    } else {
        write!(out, "{x}")
    };
}

impl LogRow {
    /// Calls `f` with the text of each field of `layout`, in its header's order. `buf` is
    /// scratch space, reused between fields: nothing is allocated once it has grown.
    pub fn for_each_field<E>(
        &self,
        layout: &Layout,
        buf: &mut String,
        mut f: impl FnMut(&str) -> Result<(), E>,
    ) -> Result<(), E> {
        use std::fmt::Write as _;
        let mut row = *self;
        for k in layout.indices() {
            buf.clear();
            match (COLUMNS[k].1)(&mut row) {
                Slot::F(x) => format_f64(*x, buf),
                Slot::U(u) => {
                    let _ = write!(buf, "{u}");
                }
                Slot::W(w) => {
                    let _ = write!(buf, "{w}");
                }
            }
            f(buf)?;
        }
        Ok(())
    }

    /// Calls `f` with the value of each field of `layout`, in its header's order (the integer
    /// columns as `f64`, exactly): the numbers [`LogRow::for_each_field`] prints, unformatted.
    pub fn for_each_value(&self, layout: &Layout, mut f: impl FnMut(f64)) {
        let mut row = *self;
        for k in layout.indices() {
            match (COLUMNS[k].1)(&mut row) {
                Slot::F(x) => f(*x),
                Slot::U(u) => f(f64::from(*u)),
                Slot::W(w) => f(f64::from(*w)),
            }
        }
    }

    /// Appends this row as one complete `log.csv` line (fields joined by `,`, then `\n`), byte
    /// for byte what [`CsvLog`] writes (no field ever needs quoting: numbers only). For writers
    /// that must never leave a partial line in the file: build whole lines, write them at once.
    pub fn write_line(&self, layout: &Layout, buf: &mut String, out: &mut String) {
        let mut first = true;
        let _ = self.for_each_field(layout, buf, |s| {
            if !first {
                out.push(',');
            }
            first = false;
            out.push_str(s);
            Ok::<(), ()>(())
        });
        out.push('\n');
    }

    /// The fields of `layout` as text, in its header's order (allocates; [`CsvLog`] does not).
    pub fn to_record(&self, layout: &Layout, out: &mut Vec<String>) {
        out.clear();
        let mut buf = String::new();
        let _ = self.for_each_field(layout, &mut buf, |s| {
            out.push(s.to_owned());
            Ok::<(), ()>(())
        });
    }
}

/// The header of a `log.csv` of `layout` as one line, `\n` included (what [`CsvLog::new`]
/// writes first).
pub fn header_line(layout: &Layout) -> String {
    let mut line = layout.header().join(",");
    line.push('\n');
    line
}

/// A `log.csv` writer: header on creation, one line per [`LogRow`].
pub struct CsvLog<W: std::io::Write> {
    wtr: csv::Writer<W>,
    buf: String,
    layout: Layout,
}

impl<W: std::io::Write> CsvLog<W> {
    /// Wraps `w` and writes the header row of `layout`.
    pub fn new(w: W, layout: Layout) -> std::io::Result<Self> {
        let mut wtr = csv::WriterBuilder::new().has_headers(false).from_writer(w);
        wtr.write_record(layout.header())?;
        Ok(Self {
            wtr,
            buf: String::with_capacity(32),
            layout,
        })
    }

    /// Writes one row.
    pub fn write(&mut self, row: &LogRow) -> std::io::Result<()> {
        let wtr = &mut self.wtr;
        row.for_each_field(&self.layout, &mut self.buf, |s| wtr.write_field(s))?;
        wtr.write_record(None::<&[u8]>)?;
        Ok(())
    }

    /// Flushes the buffered lines to the underlying writer.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.wtr.flush()
    }

    /// Flushes and returns the underlying writer.
    pub fn into_inner(self) -> std::io::Result<W> {
        self.wtr.into_inner().map_err(|e| e.into_error())
    }
}

impl CsvLog<std::io::BufWriter<std::fs::File>> {
    /// Creates (truncates) the file at `path` and writes the header of `layout`.
    pub fn create(path: impl AsRef<std::path::Path>, layout: Layout) -> std::io::Result<Self> {
        Self::new(
            std::io::BufWriter::new(std::fs::File::create(path)?),
            layout,
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------------

/// Reads a `log.csv` file. See [`read_csv_from`].
pub fn read_csv(path: impl AsRef<std::path::Path>) -> Result<Vec<LogRow>, String> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    read_csv_from(std::io::BufReader::new(file)).map_err(|e| format!("{}: {e}", path.display()))
}

/// Reads `log.csv` text. Columns are found by header name, in any order; unknown columns are
/// ignored. A missing contract column is an error that names it (`failsafe` excepted: read as
/// 0 when absent, for logs that predate it); a missing extra column reads as NaN (0 for
/// `f1..f8` and `sat`: no such rotor). `obs_dist` may be empty, meaning `inf`. Errors name the line
/// (1-based, the header is line 1) and the column.
pub fn read_csv_from<R: std::io::Read>(r: R) -> Result<Vec<LogRow>, String> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .trim(csv::Trim::All)
        .from_reader(r);
    let headers = rdr
        .headers()
        .map_err(|e| format!("reading the header: {e}"))?
        .clone();
    let mut index: [Option<usize>; NCOLS] = [None; NCOLS];
    for (j, name) in headers.iter().enumerate() {
        if let Some(k) = NAMES.iter().position(|n| *n == name) {
            index[k].get_or_insert(j);
        }
    }
    if let Some(k) = (0..REQUIRED).find(|&k| index[k].is_none()) {
        return Err(format!(
            "line 1: missing column `{}` (header: {})",
            NAMES[k],
            headers.iter().collect::<Vec<_>>().join(",")
        ));
    }
    let obs_k = NAMES.iter().position(|n| *n == "obs_dist");
    let first_rotor = NAMES.iter().position(|n| *n == "f1").unwrap_or(NCOLS);

    let mut template = LogRow::default();
    for (k, (_, acc)) in COLUMNS.iter().enumerate() {
        if index[k].is_none() {
            if let Slot::F(x) = acc(&mut template) {
                *x = if k >= first_rotor { 0.0 } else { f64::NAN };
            }
        }
    }

    let mut rows = Vec::new();
    let mut rec = csv::StringRecord::new();
    loop {
        match rdr.read_record(&mut rec) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line());
                return Err(format!("line {line}: {e}"));
            }
        }
        let line = rec.position().map_or(0, |p| p.line());
        let mut row = template;
        for (k, (name, acc)) in COLUMNS.iter().enumerate() {
            let Some(j) = index[k] else { continue };
            let text = rec.get(j).unwrap_or("");
            let bad =
                |what: &str| format!("line {line}, column {} (`{name}`): {what} {text:?}", j + 1);
            match acc(&mut row) {
                Slot::F(x) => {
                    *x = if text.is_empty() && Some(k) == obs_k {
                        f64::INFINITY
                    } else {
                        text.parse::<f64>().map_err(|_| bad("not a number:"))?
                    };
                }
                Slot::U(u) => {
                    *u = text
                        .parse::<u8>()
                        .map_err(|_| bad("not an integer 0..255:"))?;
                }
                Slot::W(w) => {
                    *w = text
                        .parse::<u16>()
                        .map_err(|_| bad("not an integer 0..65535:"))?;
                }
            }
        }
        rows.push(row);
    }
    Ok(rows)
}

/// The header of `params.csv` (one row per change, written by `igc sim` and the recorder
/// byte for byte alike), `\n` included.
pub const PARAMS_CSV_HEADER: &str = "t,rev,name,value,previous,source,status,request_id,seq\n";

/// One row of `params.csv`: the plant time from which the change is in force (the state it
/// came with), the revision, the parameter, the value asked for, the one before, who asked,
/// `applied` or `refused` (the set unchanged), the ground station's request id (0 scripted),
/// and the message's number (`header.seq`: 0, 1, 2, ... over every change, applied or
/// refused; a gap is a change the writer never got).
pub fn params_csv_line(m: &ParamsMsg) -> String {
    let mut line = String::new();
    let num = |x: f64, line: &mut String| {
        format_f64(x, line);
        line.push(',');
    };
    num(m.header.t, &mut line);
    line.push_str(&format!("{},", m.rev));
    line.push_str(Param::from_index(m.param).map_or("*", Param::name));
    line.push(',');
    num(m.requested, &mut line);
    num(m.previous, &mut line);
    line.push_str(source::name(m.source));
    line.push(',');
    line.push_str(if m.status == status::APPLIED {
        "applied"
    } else {
        "refused"
    });
    line.push_str(&format!(",{},{}\n", m.request_id, m.header.seq));
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    const AWKWARD: [f64; 16] = [
        1e-300,
        -0.0,
        0.1 + 0.2,
        f64::INFINITY,
        f64::NEG_INFINITY,
        5e-324,
        f64::MIN_POSITIVE,
        f64::MAX,
        -f64::MAX,
        1e16,
        9_999_999_999_999_998.0,
        1e-5,
        9.999_999_999_999_999e-6,
        123.456,
        -7.0,
        std::f64::consts::PI,
    ];

    /// Rows whose every float field takes awkward values, and pseudo-random bit patterns.
    fn awkward_rows() -> Vec<LogRow> {
        let mut rows = Vec::new();
        let mut seed = 0x9E37_79B9_7F4A_7C15_u64;
        for i in 0..64 {
            let mut row = LogRow::default();
            for (k, (_, acc)) in COLUMNS.iter().enumerate() {
                match acc(&mut row) {
                    Slot::F(x) => {
                        *x = if i < 32 {
                            AWKWARD[(i + k) % AWKWARD.len()]
                        } else {
                            seed ^= seed << 13;
                            seed ^= seed >> 7;
                            seed ^= seed << 17;
                            let v = f64::from_bits(seed);
                            if v.is_nan() {
                                0.5
                            } else {
                                v
                            }
                        }
                    }
                    Slot::U(u) => *u = ((i * 37 + k) % 256) as u8,
                    Slot::W(w) => *w = ((i * 4099 + k) % 65536) as u16,
                }
            }
            rows.push(row);
        }
        rows
    }

    /// Every column of the table: the widest log.
    fn full() -> Layout {
        Layout::for_rotors(Some(MAX_ROTORS))
            .with_estimate(true)
            .with_phase(true)
    }

    fn write_all(rows: &[LogRow]) -> Vec<u8> {
        let mut log = CsvLog::new(Vec::new(), full()).unwrap();
        for r in rows {
            log.write(r).unwrap();
        }
        log.into_inner().unwrap()
    }

    fn bits(r: &LogRow) -> Vec<u64> {
        let mut r = *r;
        COLUMNS
            .iter()
            .map(|(_, acc)| match acc(&mut r) {
                Slot::F(x) => x.to_bits(),
                Slot::U(u) => u64::from(*u),
                Slot::W(w) => u64::from(*w),
            })
            .collect()
    }

    #[test]
    fn round_trip_is_bit_exact_and_deterministic() {
        let rows = awkward_rows();
        let a = write_all(&rows);
        let b = write_all(&rows);
        assert_eq!(a, b, "two logs of the same values differ");
        let back = read_csv_from(&a[..]).unwrap();
        assert_eq!(back.len(), rows.len());
        for (x, y) in rows.iter().zip(&back) {
            assert_eq!(bits(x), bits(y));
        }
        let text = String::from_utf8(a).unwrap();
        assert!(text.contains(",1e-300,"), "1e-300 not in short form");
        assert!(text.contains(",inf,") && text.contains(",-inf,"));
        assert!(text.contains(",-0,"));
        assert!(text.contains(",0.30000000000000004,"));
    }

    #[test]
    fn header_starts_with_the_contract_columns() {
        let contract = "t,px,py,pz,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,dist,obs_dist,uT,taux,tauy,tauz,\
                        mode,failsafe";
        assert_eq!(CSV_HEADER[..N_CONTRACT].join(","), contract);
        assert_eq!(CSV_HEADER.len(), N_ALWAYS);
        assert_eq!(CSV_HEADER.last(), Some(&"f4"));
        assert_eq!(full().header(), NAMES.to_vec());
        for name in [
            "speed", "rsx", "s_star", "Fz", "zvix", "zwiz", "qdw", "V_pv", "V_ow", "f4",
        ] {
            assert!(CSV_HEADER.contains(&name), "{name}");
        }
        let mut unique = NAMES.to_vec();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), NCOLS, "duplicate column names");
        let out = write_all(&[]);
        assert_eq!(String::from_utf8(out).unwrap(), header_line(&full()));
    }

    #[test]
    fn the_vehicle_decides_the_trailing_rotor_columns() {
        // No rotor model: the columns logs had before rotor geometries, f1..f4 included.
        assert_eq!(Layout::for_rotors(None).header(), CSV_HEADER.to_vec());
        assert_eq!(Layout::default(), Layout::for_rotors(None));
        let with = |extra: &[&'static str]| {
            let mut h = CSV_HEADER.to_vec();
            h.extend_from_slice(extra);
            h
        };
        // Columns are only ever added at the end.
        assert_eq!(Layout::for_rotors(Some(4)).header(), with(&["sat"]));
        assert_eq!(
            Layout::for_rotors(Some(6)).header(),
            with(&["f5", "f6", "sat"])
        );
        assert_eq!(Layout::for_rotors(Some(6)).len(), N_ALWAYS + 3);
        // A row writes exactly its layout's fields, and reads back with the others zero.
        let row = LogRow {
            rotor_forces: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0, 0.0],
            saturation: 5,
            ..LogRow::default()
        };
        let hex = Layout::for_rotors(Some(6));
        let mut text = header_line(&hex);
        row.write_line(&hex, &mut String::new(), &mut text);
        assert!(text.ends_with(",4,5,6,5\n"), "{text}");
        let back = read_csv_from(text.as_bytes()).unwrap();
        assert_eq!(back[0].rotor_forces, row.rotor_forces);
        assert_eq!(back[0].saturation, 5);
        let mut text = header_line(&Layout::default());
        row.write_line(&Layout::default(), &mut String::new(), &mut text);
        let back = read_csv_from(text.as_bytes()).unwrap();
        assert_eq!(
            back[0].rotor_forces,
            [1.0, 2.0, 3.0, 4.0, 0.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(back[0].saturation, 0);
    }

    #[test]
    fn every_field_has_exactly_one_column() {
        // Each column writes its own field: no two accessors alias.
        let mut row = LogRow::default();
        for (k, (_, acc)) in COLUMNS.iter().enumerate() {
            match acc(&mut row) {
                Slot::F(x) => *x = k as f64,
                Slot::U(u) => *u = k as u8,
                Slot::W(w) => *w = k as u16,
            }
        }
        for (k, (name, acc)) in COLUMNS.iter().enumerate() {
            let v = match acc(&mut row) {
                Slot::F(x) => *x,
                Slot::U(u) => f64::from(*u),
                Slot::W(w) => f64::from(*w),
            };
            assert_eq!(v, k as f64, "column `{name}` shares its field");
        }
        // And no field is left out: the f64 fields plus the four integer fields (8 bytes) fill the struct.
        assert_eq!(
            std::mem::size_of::<LogRow>(),
            (NCOLS - 4) * 8 + 8,
            "a LogRow field was added or removed: update COLUMNS (and NCOLS)"
        );
    }

    #[test]
    fn whole_lines_are_what_the_csv_writer_writes() {
        let rows = awkward_rows();
        let mut text = header_line(&full());
        let mut buf = String::new();
        for r in &rows {
            let before = text.len();
            r.write_line(&full(), &mut buf, &mut text);
            assert!(text.ends_with('\n'));
            assert_eq!(text[before..].matches('\n').count(), 1, "one line per row");
        }
        assert_eq!(text.as_bytes(), &write_all(&rows)[..]);
    }

    #[test]
    fn integers_are_written_as_integers() {
        let row = LogRow {
            mode: 2,
            failsafe: 3,
            ..LogRow::default()
        };
        let mut rec = Vec::new();
        row.to_record(&full(), &mut rec);
        assert_eq!(rec.len(), NCOLS);
        assert_eq!(rec[20], "2");
        assert_eq!(rec[21], "3");
        assert_eq!(rec[0], "0");
    }

    #[test]
    fn columns_by_name_extra_missing_and_empty_obs_dist() {
        // Reordered contract columns, an unknown column, no extra columns, empty obs_dist.
        let text =
            "mode,t,px,py,pz,vx,vy,vz,qw,qx,qy,qz,wx,wy,wz,dist,obs_dist,uT,taux,tauy,tauz,note\n\
                    1,0.5,1,2,3,4,5,6,1,0,0,0,7,8,9,0.25,,10,0.1,0.2,0.3,hello\n";
        let rows = read_csv_from(text.as_bytes()).unwrap();
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!(r.mode, 1);
        assert_eq!(r.failsafe, 0);
        assert_eq!(r.t, 0.5);
        assert_eq!(r.p, [1.0, 2.0, 3.0]);
        assert_eq!(r.obs_dist, f64::INFINITY);
        assert_eq!(r.tau, [0.1, 0.2, 0.3]);
        assert!(r.speed.is_nan() && r.v_pv.is_nan());
        assert_eq!(r.rotor_forces, [0.0; MAX_ROTORS]);
        assert_eq!(r.saturation, 0);
    }

    #[test]
    fn missing_contract_column_is_named() {
        let header: Vec<&str> = CSV_HEADER.iter().copied().filter(|c| *c != "uT").collect();
        let err = read_csv_from(format!("{}\n", header.join(",")).as_bytes()).unwrap_err();
        assert!(err.contains("`uT`"), "{err}");
        assert!(err.contains("line 1"), "{err}");
    }

    #[test]
    fn bad_number_names_line_and_column() {
        let rows = [LogRow::default(); 3];
        let text = String::from_utf8(write_all(&rows)).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
        // Line 3 of the file (second data row): break column 6, `vy`.
        let mut f: Vec<&str> = lines[2].split(',').collect();
        f[5] = "1.2.3";
        lines[2] = f.join(",");
        let err = read_csv_from(lines.join("\n").as_bytes()).unwrap_err();
        assert!(err.contains("line 3"), "{err}");
        assert!(err.contains("column 6"), "{err}");
        assert!(err.contains("`vy`"), "{err}");
        assert!(err.contains("1.2.3"), "{err}");

        let mut f: Vec<&str> = lines[1].split(',').collect();
        f[20] = "2.0";
        lines[1] = f.join(",");
        let err = read_csv_from(lines.join("\n").as_bytes()).unwrap_err();
        assert!(err.contains("line 2, column 21 (`mode`)"), "{err}");
    }

    #[test]
    fn short_line_names_the_line() {
        let text = String::from_utf8(write_all(&[LogRow::default(); 2])).unwrap();
        let text = text.trim_end().rsplit_once(',').unwrap().0.to_owned();
        let err = read_csv_from(text.as_bytes()).unwrap_err();
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn file_round_trip() {
        let dir = std::env::temp_dir().join(format!("igc-log-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("log.csv");
        let rows = awkward_rows();
        let mut log = CsvLog::create(&path, full()).unwrap();
        for r in &rows {
            log.write(r).unwrap();
        }
        log.flush().unwrap();
        drop(log);
        let back = read_csv(&path).unwrap();
        assert_eq!(back.len(), rows.len());
        assert!(rows.iter().zip(&back).all(|(a, b)| bits(a) == bits(b)));
        let err = read_csv(dir.join("nope.csv")).unwrap_err();
        assert!(err.contains("nope.csv"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
