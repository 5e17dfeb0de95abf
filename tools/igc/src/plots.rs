//! The figures of a run as PNG files: the paper's Figs. 2-6 (states, errors, controls over
//! time, trajectory with curve and obstacles, `|D|` and `|D_o|` with `D_in0` and `lambda`) plus
//! speed against `v_r` and the two Lyapunov functions.
//!
//! Drawn with plotters' bitmap backend. Text goes through plotters' pure-Rust `ab_glyph` path
//! with DejaVu Sans embedded in the binary (the `dejavu` crate), so rendering needs no system
//! font, fontconfig or freetype.
//!
//! Non-finite samples (`inf` obstacle distance without obstacles, NaN from missing columns) are
//! skipped: lines break there and they never enter an axis range. Long logs are decimated per
//! pixel column (min and max of each bucket are kept, so spikes stay visible).

use std::error::Error;
use std::path::{Path, PathBuf};

use igc::field::VectorField;
use igc::log::LogRow;
use igc::scenario::Scenario;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;

/// What the figures need besides the log: the curve, the obstacles and the parameters to mark.
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// Prefix of every figure title (e.g. the scenario name).
    pub title: String,
    /// The curve at a few times (one polyline for a static curve), world frame, m. The last
    /// one is drawn solid, earlier ones fainter.
    pub curve_polylines: Vec<Vec<[f64; 3]>>,
    /// Surface points of each obstacle, world frame, m.
    pub obstacles: Vec<Vec<[f64; 3]>>,
    /// Obstacle influence distance `D_in0`, m, marked on the distance figure.
    pub d_in0: Option<f64>,
    /// Contour distance `lambda`, m, marked on the distance figure.
    pub lambda: Option<f64>,
    /// Reference speed `v_r`, m/s.
    pub v_r: f64,
    /// Times of disturbances (drawn as vertical dashed lines), s.
    pub disturbance_times: Vec<f64>,
    /// The loops flew on an estimate (`[sensors]`): `estimator.png` shows its errors.
    pub estimated: bool,
}

/// What drawing a figure or a part of one returns (plotters' errors differ by backend: boxed).
type DrawResult = Result<(), Box<dyn Error>>;
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

pub(crate) const FONT: &str = "sans-serif";
const TITLE_SIZE: u32 = 26;
const CAPTION_SIZE: u32 = 19;
const LABEL_SIZE: u32 = 17;
const TICK_SIZE: u32 = 14;
const LEGEND_SIZE: u32 = 16;
const LEGEND_W: u32 = 190;
const WIDTH: u32 = 1400;
const PANEL_H: u32 = 300;
/// Least height of the panels of a figure, px (a single panel gets all of it).
const SINGLE_H: u32 = 520;
/// Buckets per series for decimation (about the plot width in pixels); each keeps 2 points.
const BUCKETS: usize = 800;
/// Points kept of a trajectory or curve polyline.
const PATH_POINTS: usize = 4000;
/// Points kept of each obstacle's surface samples.
const OBSTACLE_POINTS: usize = 2500;
/// Lowest decade shown on a log axis, relative to the largest value.
const LOG_SPAN: f64 = 1e-9;

/// Supersampling: figures are drawn at `SS` times their size, then averaged down, which
/// anti-aliases lines (plotters' bitmap backend draws them aliased). All sizes in this file are
/// output pixels; `px` and `ipx` convert them to drawing pixels. `downsample` assumes 2.
const SS: u32 = 2;

const fn px(n: u32) -> u32 {
    n * SS
}

const fn ipx(n: i32) -> i32 {
    n * SS as i32
}

const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED_: RGBColor = RGBColor(214, 39, 40);
const PURPLE: RGBColor = RGBColor(148, 103, 189);
const BROWN: RGBColor = RGBColor(140, 86, 75);
const GRAY: RGBColor = RGBColor(127, 127, 127);
/// The paper's yellow, dark enough to read on white.
const GOLD: RGBColor = RGBColor(222, 170, 0);
const XYZ: [RGBColor; 3] = [BLUE, ORANGE, GREEN];

/// Registers the embedded font once; plotters looks fonts up by family name.
pub(crate) fn register_font() -> Result<(), String> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "the embedded DejaVu Sans font did not load".to_string())
    })
    .clone()
}

/// Draws all figures into `out_dir` (created if needed) and returns the files written.
pub fn write_figures(
    out_dir: &Path,
    rows: &[LogRow],
    scene: &Scene,
) -> Result<Vec<PathBuf>, String> {
    register_font()?;
    std::fs::create_dir_all(out_dir).map_err(|e| format!("{}: {e}", out_dir.display()))?;
    let data = Data::new(rows);
    type Fig = fn(&Path, &Data, &Scene) -> DrawResult;
    let figures: [(&str, Fig); 7] = [
        ("states.png", fig_states),
        ("errors.png", fig_errors),
        ("controls.png", fig_controls),
        ("trajectory.png", fig_trajectory),
        ("distances.png", fig_distances),
        ("speed.png", fig_speed),
        ("lyapunov.png", fig_lyapunov),
    ];
    // With `[sensors]`: how far the estimate the loops flew on was from the truth (over the
    // bridge the log's truth is the estimate itself: no figure then).
    let truth_known = rows.iter().any(|r| r.est_p != r.p);
    let estimator: Option<(&str, Fig)> =
        (scene.estimated && truth_known).then_some(("estimator.png", fig_estimator));
    let mut written = Vec::with_capacity(figures.len() + 1);
    for (name, draw) in figures.into_iter().chain(estimator) {
        let path = out_dir.join(name);
        draw(&path, &data, scene).map_err(|e| format!("{}: {e}", path.display()))?;
        written.push(path);
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// Data
// ---------------------------------------------------------------------------------------------

/// The log as columns.
struct Data<'a> {
    rows: &'a [LogRow],
    t: Vec<f64>,
}

impl<'a> Data<'a> {
    fn new(rows: &'a [LogRow]) -> Self {
        Self {
            rows,
            t: rows.iter().map(|r| r.t).collect(),
        }
    }

    fn col(&self, f: impl Fn(&LogRow) -> f64) -> Vec<f64> {
        self.rows.iter().map(f).collect()
    }

    /// Time range of the finite samples (never empty).
    fn t_range(&self) -> (f64, f64) {
        let (lo, hi) = finite_range(self.t.iter().copied());
        match (lo, hi) {
            (Some(a), Some(b)) if b > a => (a, b),
            (Some(a), _) => (a, a + 1.0),
            _ => (0.0, 1.0),
        }
    }
}

fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Roll, pitch, yaw (ZYX) in degrees of a body-to-world quaternion `[w, x, y, z]`.
fn euler_deg(q: &[f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = *q;
    let n = (w * w + x * x + y * y + z * z).sqrt();
    if !n.is_finite() || n <= 0.0 {
        return [f64::NAN; 3];
    }
    let (w, x, y, z) = (w / n, x / n, y / n, z / n);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()]
}

/// Breaks an angle series (degrees, wrapped to +-180) where it wraps, so no vertical line is
/// drawn across the plot.
fn break_wraps(ys: &mut [f64]) {
    let mut prev = f64::NAN;
    for y in ys.iter_mut() {
        let cur = *y;
        if (cur - prev).abs() > 180.0 {
            *y = f64::NAN;
        }
        prev = cur;
    }
}

fn finite_range(it: impl Iterator<Item = f64>) -> (Option<f64>, Option<f64>) {
    it.filter(|v| v.is_finite())
        .fold((None, None), |(lo, hi): (Option<f64>, Option<f64>), v| {
            (
                Some(lo.map_or(v, |l| l.min(v))),
                Some(hi.map_or(v, |h| h.max(v))),
            )
        })
}

/// Min/max decimation into at most `buckets` buckets of consecutive samples. Non-finite
/// samples become breaks (`NaN` points); the output keeps sample order.
fn decimate(ts: &[f64], ys: &[f64], buckets: usize) -> Vec<(f64, f64)> {
    let n = ts.len().min(ys.len());
    let b = n.div_ceil(buckets.max(1)).max(1);
    let ok = |i: usize| ts[i].is_finite() && ys[i].is_finite();
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(2 * n.min(buckets * 2) + 8);
    let push_break = |out: &mut Vec<(f64, f64)>| {
        if out.last().is_some_and(|p| p.1.is_finite()) {
            out.push((f64::NAN, f64::NAN));
        }
    };
    let mut i = 0;
    while i < n {
        let end = (i + b).min(n);
        let mut j = i;
        while j < end {
            if !ok(j) {
                push_break(&mut out);
                j += 1;
                continue;
            }
            let (mut lo, mut hi) = (j, j);
            while j < end && ok(j) {
                if ys[j] < ys[lo] {
                    lo = j;
                }
                if ys[j] > ys[hi] {
                    hi = j;
                }
                j += 1;
            }
            let (a, c) = if lo <= hi { (lo, hi) } else { (hi, lo) };
            out.push((ts[a], ys[a]));
            if c != a {
                out.push((ts[c], ys[c]));
            }
        }
        i = end;
    }
    out
}

/// Splits a point list at its breaks.
fn segments(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|p| !p.0.is_finite() || !p.1.is_finite())
        .filter(|s| !s.is_empty())
}

/// Keeps about `max` points of a path (every k-th, plus the last), dropping non-finite ones.
fn thin<T: Copy>(pts: &[T], max: usize, finite: impl Fn(&T) -> bool) -> Vec<T> {
    let k = pts.len().div_ceil(max.max(1)).max(1);
    let mut out: Vec<T> = pts.iter().step_by(k).copied().filter(&finite).collect();
    if let Some(last) = pts.last() {
        let n = pts.len() - 1;
        if n / k * k != n && finite(last) {
            out.push(*last);
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Time-series panels
// ---------------------------------------------------------------------------------------------

struct Line {
    label: String,
    color: RGBColor,
    ys: Vec<f64>,
    dashed: bool,
}

fn line(label: impl Into<String>, color: RGBColor, ys: Vec<f64>) -> Line {
    Line {
        label: label.into(),
        color,
        ys,
        dashed: false,
    }
}

struct HLine {
    y: f64,
    label: String,
    color: RGBColor,
}

/// A shaded time interval (e.g. the field mode).
struct Band {
    t0: f64,
    t1: f64,
    color: RGBColor,
}

#[derive(Default)]
struct Panel {
    caption: String,
    y_desc: String,
    log_y: bool,
    lines: Vec<Line>,
    hlines: Vec<HLine>,
    bands: Vec<Band>,
    band_legend: Vec<(String, RGBColor)>,
    /// Legend lines without a key.
    notes: Vec<String>,
}

enum Key {
    Line(RGBColor, bool),
    Thin(RGBColor),
    Band(RGBColor),
    Dot(RGBColor),
}

fn font(size: u32) -> TextStyle<'static> {
    (FONT, px(size)).into_font().color(&BLACK)
}

/// Draws a legend into its own strip (never over the data).
fn draw_legend(area: &Area, items: &[(String, Key)]) -> DrawResult {
    let x0 = ipx(8);
    let mut y = ipx(30);
    for (label, key) in items {
        match key {
            Key::Line(c, dashed) => {
                if *dashed {
                    for k in 0..3 {
                        let a = x0 + ipx(k * 11);
                        area.draw(&PathElement::new(
                            vec![(a, y), (a + ipx(6), y)],
                            c.stroke_width(px(3)),
                        ))?;
                    }
                } else {
                    area.draw(&PathElement::new(
                        vec![(x0, y), (x0 + ipx(28), y)],
                        c.stroke_width(px(3)),
                    ))?;
                }
            }
            Key::Thin(c) => {
                area.draw(&PathElement::new(
                    vec![(x0, y), (x0 + ipx(28), y)],
                    c.stroke_width(px(1)),
                ))?;
            }
            Key::Band(c) => {
                area.draw(&Rectangle::new(
                    [(x0, y - ipx(7)), (x0 + ipx(28), y + ipx(7))],
                    c.mix(0.25).filled(),
                ))?;
            }
            Key::Dot(c) => {
                area.draw(&Circle::new((x0 + ipx(14), y), px(5), c.filled()))?;
            }
        }
        area.draw(&Text::new(
            label.clone(),
            (x0 + ipx(36), y - ipx(9)),
            font(LEGEND_SIZE),
        ))?;
        y += ipx(24);
    }
    Ok(())
}

fn fmt_sci(v: &f64) -> String {
    if *v == 0.0 {
        return "0".into();
    }
    let e = v.abs().log10().round();
    if (v.abs().log10() - e).abs() < 1e-6 {
        format!("1e{}", e as i64)
    } else {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    }
}

fn fmt_lin(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

/// Draws stacked time panels sharing the time axis.
fn draw_time_figure(path: &Path, what: &str, d: &Data, s: &Scene, panels: &[Panel]) -> DrawResult {
    let h = 60 + (PANEL_H * panels.len() as u32).max(SINGLE_H);
    render(path, (WIDTH, h), |root| {
        let body = titled(root, &s.title, what)?;
        let areas = body.split_evenly((panels.len(), 1));
        let t_range = d.t_range();
        for (i, (area, p)) in areas.iter().zip(panels).enumerate() {
            draw_time_panel(area, &d.t, t_range, p, s, i + 1 == panels.len())?;
        }
        Ok(())
    })
}

fn draw_time_panel(
    area: &Area,
    ts: &[f64],
    t_range: (f64, f64),
    p: &Panel,
    s: &Scene,
    last: bool,
) -> DrawResult {
    let (w, _) = area.dim_in_pixel();
    let (chart_area, legend_area) = area.split_horizontally(w - px(LEGEND_W));

    // Decimate and (for log axes) clamp to the shown decades.
    let mut pts: Vec<Vec<(f64, f64)>> = p
        .lines
        .iter()
        .map(|l| decimate(ts, &l.ys, BUCKETS))
        .collect();
    let hl: Vec<&HLine> = p.hlines.iter().filter(|h| h.y.is_finite()).collect();
    let (lo, hi, caption) = y_range(p, &mut pts, &hl);

    let mut b = ChartBuilder::on(&chart_area);
    b.margin_left(px(10))
        .margin_right(px(20))
        .margin_top(px(6))
        .margin_bottom(px(4))
        .caption(&caption, font(CAPTION_SIZE))
        .x_label_area_size(px(if last { 48 } else { 28 }))
        .y_label_area_size(px(78));
    let t = t_range.0..t_range.1;
    let draw = DrawSpec {
        pts: &pts,
        hl: &hl,
        lo,
        hi,
        last,
        markers: &s.disturbance_times,
    };
    if p.log_y {
        let mut chart = b.build_cartesian_2d(t, (lo..hi).log_scale())?;
        draw_series(&mut chart, p, &draw, &fmt_sci)?;
    } else {
        let mut chart = b.build_cartesian_2d(t, lo..hi)?;
        draw_series(&mut chart, p, &draw, &fmt_lin)?;
    }

    let items = legend_items(p, &pts, &hl, s, t_range);
    draw_legend(&legend_area, &items)
}

/// The y range a panel shows, and its caption: log axes clamp what lies below the shown decades
/// (and say so in the caption), linear axes pad the data's range.
fn y_range(p: &Panel, pts: &mut [Vec<(f64, f64)>], hl: &[&HLine]) -> (f64, f64, String) {
    let flat: Vec<f64> = pts
        .iter()
        .flatten()
        .map(|q| q.1)
        .chain(hl.iter().map(|h| h.y))
        .collect();
    let all = flat.iter().copied();
    let mut caption = p.caption.clone();
    let (lo, hi) = if p.log_y {
        let hi = all.clone().filter(|v| *v > 0.0).fold(f64::NAN, f64::max);
        if hi.is_finite() {
            let min_pos = all.clone().filter(|v| *v > 0.0).fold(f64::NAN, f64::min);
            // Zeros (or negatives) go one decade below the smallest positive value, a
            // constant gets three decades below it, and nothing spans more than LOG_SPAN.
            let has_zero = all.filter(|v| v.is_finite()).any(|v| v <= 0.0);
            let lo = if has_zero || min_pos >= hi {
                min_pos / if min_pos >= hi { 1e3 } else { 10.0 }
            } else {
                min_pos
            }
            .max(hi * LOG_SPAN);
            let mut clamped = false;
            for v in pts.iter_mut().flatten() {
                if v.1.is_finite() && v.1 < lo {
                    v.1 = lo;
                    clamped = true;
                }
            }
            if clamped {
                caption += &format!(" (values below {} drawn on that line)", fmt_sci(&lo));
            }
            (lo / 2.0, hi * 2.0)
        } else {
            (1e-3, 1.0)
        }
    } else {
        match finite_range(all) {
            (Some(a), Some(b)) if b > a => {
                let pad = 0.06 * (b - a);
                (a - pad, b + pad)
            }
            (Some(a), _) => (a - 0.5f64.max(a.abs() * 0.1), a + 0.5f64.max(a.abs() * 0.1)),
            _ => (-1.0, 1.0),
        }
    };

    (lo, hi, caption)
}

/// The legend of a panel: its lines with data, its reference lines and bands, the disturbance
/// marker when one is in view, and its notes.
fn legend_items(
    p: &Panel,
    pts: &[Vec<(f64, f64)>],
    hl: &[&HLine],
    s: &Scene,
    t_range: (f64, f64),
) -> Vec<(String, Key)> {
    let mut items: Vec<(String, Key)> = p
        .lines
        .iter()
        .zip(pts)
        .filter(|(_, q)| !q.is_empty())
        .map(|(l, _)| (l.label.clone(), Key::Line(l.color, l.dashed)))
        .collect();
    items.extend(
        hl.iter()
            .map(|h| (h.label.clone(), Key::Line(h.color, true))),
    );
    items.extend(
        p.band_legend
            .iter()
            .map(|(l, c)| (l.clone(), Key::Band(*c))),
    );
    if s.disturbance_times
        .iter()
        .any(|&m| m >= t_range.0 && m <= t_range.1)
    {
        items.push(("disturbance".into(), Key::Thin(GRAY)));
    }
    if p.lines.iter().zip(pts).all(|(_, q)| q.is_empty()) {
        items.push(("(no data)".into(), Key::Thin(WHITE)));
    }
    items.extend(p.notes.iter().map(|n| (n.clone(), Key::Thin(WHITE))));
    items
}

struct DrawSpec<'a> {
    pts: &'a [Vec<(f64, f64)>],
    hl: &'a [&'a HLine],
    lo: f64,
    hi: f64,
    last: bool,
    markers: &'a [f64],
}

fn draw_series<Y>(
    chart: &mut ChartContext<BitMapBackend, Cartesian2d<RangedCoordf64, Y>>,
    p: &Panel,
    d: &DrawSpec,
    y_fmt: &dyn Fn(&f64) -> String,
) -> DrawResult
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut mesh = chart.configure_mesh();
    mesh.light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .y_desc(p.y_desc.as_str())
        .label_style(font(TICK_SIZE))
        .axis_desc_style(font(LABEL_SIZE))
        .y_label_formatter(y_fmt)
        .x_label_formatter(&fmt_lin)
        .x_labels(12)
        .y_labels(7);
    if d.last {
        mesh.x_desc("t (s)");
    }
    mesh.draw()?;

    let (t0, t1) = {
        let r = chart.x_range();
        (r.start, r.end)
    };
    for b in &p.bands {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(b.t0.max(t0), d.lo), (b.t1.min(t1), d.hi)],
            b.color.mix(0.18).filled(),
        )))?;
    }
    for &m in d.markers.iter().filter(|m| **m >= t0 && **m <= t1) {
        chart.draw_series(DashedLineSeries::new(
            [(m, d.lo), (m, d.hi)],
            px(6),
            px(5),
            GRAY.stroke_width(px(1)),
        ))?;
    }
    for h in d.hl {
        chart.draw_series(DashedLineSeries::new(
            [(t0, h.y), (t1, h.y)],
            px(10),
            px(6),
            h.color.stroke_width(px(2)),
        ))?;
    }
    for (l, pts) in p.lines.iter().zip(d.pts) {
        let style = l.color.stroke_width(px(2));
        for seg in segments(pts) {
            if l.dashed {
                chart.draw_series(DashedLineSeries::new(
                    seg.iter().copied(),
                    px(7),
                    px(5),
                    style,
                ))?;
            } else {
                wide_line(chart, seg, style)?;
            }
        }
    }
    Ok(())
}

/// Draws a wide polyline as separate two-point segments (plotters joins the segments of a wide
/// polyline with miters, which spike far out of the plot at sharp turns), after dropping points
/// that land within 2 (output) px of the previous one kept.
fn wide_line<CT>(
    chart: &mut ChartContext<BitMapBackend, CT>,
    pts: &[CT::From],
    style: ShapeStyle,
) -> DrawResult
where
    CT: CoordTranslate,
    CT::From: Clone + 'static,
{
    let spec = chart.as_coord_spec();
    let mut kept: Vec<CT::From> = Vec::with_capacity(pts.len().min(4096));
    let mut last: Option<(i32, i32)> = None;
    for (k, p) in pts.iter().enumerate() {
        let q = spec.translate(p);
        let far = last.is_none_or(|l| (q.0 - l.0).abs().max((q.1 - l.1).abs()) >= ipx(2));
        if far || k + 1 == pts.len() {
            kept.push(p.clone());
            last = Some(q);
        }
    }
    if kept.len() == 1 {
        chart.draw_series(std::iter::once(Circle::new(
            kept[0].clone(),
            px(1),
            style.filled(),
        )))?;
    }
    chart.draw_series(
        kept.windows(2)
            .map(|w| PathElement::new(vec![w[0].clone(), w[1].clone()], style)),
    )?;
    Ok(())
}

/// Draws a `size` figure at `SS` times the size, averages it down and writes the PNG.
fn render(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> DrawResult {
    let (w, h) = (size.0 as usize, size.1 as usize);
    let (bw, bh) = (w * SS as usize, h * SS as usize);
    let mut big = vec![255u8; bw * bh * 3];
    {
        let root =
            BitMapBackend::with_buffer(&mut big, (px(size.0), px(size.1))).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root.margin(px(8), 0, 0, 0))?;
        root.present()?;
    }
    let small = downsample(&big, bw);
    let mut out = BitMapBackend::new(path, size);
    out.blit_bitmap((0, 0), size, &small)?;
    out.present()?;
    Ok(())
}

/// Averages the 2 x 2 blocks of an RGB image `bw` pixels wide.
fn downsample(big: &[u8], bw: usize) -> Vec<u8> {
    let w = bw / 2;
    let mut small = vec![0u8; big.len() / 4];
    for (out_row, band) in small.chunks_exact_mut(w * 3).zip(big.chunks_exact(bw * 6)) {
        let (r0, r1) = band.split_at(bw * 3);
        for ((o, a), b) in out_row
            .chunks_exact_mut(3)
            .zip(r0.chunks_exact(6))
            .zip(r1.chunks_exact(6))
        {
            // `as` rather than `From`: this loop also runs in unoptimized test builds.
            o[0] = ((a[0] as u16 + a[3] as u16 + b[0] as u16 + b[3] as u16 + 2) >> 2) as u8;
            o[1] = ((a[1] as u16 + a[4] as u16 + b[1] as u16 + b[4] as u16 + 2) >> 2) as u8;
            o[2] = ((a[2] as u16 + a[5] as u16 + b[2] as u16 + b[5] as u16 + 2) >> 2) as u8;
        }
    }
    small
}

/// Puts the figure title `"{prefix} — {what}"` on top, on one line, shortening `prefix` with an
/// ellipsis if the title is too wide ([`fit_title`]).
fn titled<'a>(root: &Area<'a>, prefix: &str, what: &str) -> Result<Area<'a>, Box<dyn Error>> {
    let style = font(TITLE_SIZE);
    let max_w = root.dim_in_pixel().0.saturating_sub(px(40));
    // Every glyph is at least a pixel wide: no more characters than pixels can fit.
    let shown = fit_title(prefix, what, max_w as usize, |title| {
        Ok::<_, Box<dyn Error>>(root.estimate_text_size(title, &style)?.0 <= max_w)
    })?;
    Ok(root.titled(&shown, style)?)
}

/// `"{prefix} — {what}"` with `prefix` on one line (whitespace runs become one space) and cut
/// to at most `max_chars` characters, then as far as needed for `fits`, with an ellipsis. The
/// length is found by bisection: trying every length of a 10 KB description, one character at
/// a time, took 17 s a figure set.
fn fit_title<E>(
    prefix: &str,
    what: &str,
    max_chars: usize,
    mut fits: impl FnMut(&str) -> Result<bool, E>,
) -> Result<String, E> {
    let chars: Vec<char> = one_line(prefix).chars().collect();
    let title = |n: usize| {
        let p: String = chars[..n].iter().collect();
        let p = if n < chars.len() {
            p.trim_end().to_string() + "…"
        } else {
            p
        };
        if p.is_empty() {
            what.to_string()
        } else {
            format!("{p} — {what}")
        }
    };
    let cap = chars.len().min(max_chars);
    if fits(&title(cap))? {
        return Ok(title(cap));
    }
    // `lo` fits (or is 0, the shortest there is), `hi` does not.
    let (mut lo, mut hi) = (0, cap);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if fits(&title(mid))? {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(title(lo))
}

/// `text` on one line: every run of whitespace (newlines included) as one space.
fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

// ---------------------------------------------------------------------------------------------
// The figures
// ---------------------------------------------------------------------------------------------

/// Fig. 2: position, velocity, orientation (roll, pitch, yaw and their desired values) and
/// angular velocity over time.
fn fig_states(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let axes = ["x", "y", "z"];
    let vec_panel = |caption: &str, sym: &str, unit: &str, f: &dyn Fn(&LogRow) -> [f64; 3]| Panel {
        caption: caption.into(),
        y_desc: format!("{sym} ({unit})"),
        lines: (0..3)
            .map(|k| line(format!("{sym}_{}", axes[k]), XYZ[k], d.col(|r| f(r)[k])))
            .collect(),
        ..Panel::default()
    };
    let mut euler: [Vec<f64>; 3] = Default::default();
    let mut euler_d: [Vec<f64>; 3] = Default::default();
    for r in d.rows {
        let (e, ed) = (euler_deg(&r.q), euler_deg(&r.q_d));
        for k in 0..3 {
            euler[k].push(e[k]);
            euler_d[k].push(ed[k]);
        }
    }
    break_wraps(&mut euler[2]);
    break_wraps(&mut euler_d[2]);
    let names = ["roll φ", "pitch θ", "yaw ψ"];
    let mut att = Panel {
        caption: "Orientation (ZYX Euler angles of o; dashed: desired o_d)".into(),
        y_desc: "angle (deg)".into(),
        ..Panel::default()
    };
    for (k, (e, ed)) in euler.into_iter().zip(euler_d).enumerate() {
        att.lines.push(line(names[k], XYZ[k], e));
        if ed.iter().any(|v| v.is_finite()) {
            att.lines.push(Line {
                label: format!("{} desired", &names[k][names[k].len() - 2..]),
                color: XYZ[k],
                ys: ed,
                dashed: true,
            });
        }
    }
    let panels = [
        vec_panel("Position p", "p", "m", &|r| r.p),
        vec_panel("Velocity v", "v", "m/s", &|r| r.v),
        att,
        vec_panel("Angular velocity ω (world frame)", "ω", "rad/s", &|r| {
            r.omega_world
        }),
    ];
    draw_time_figure(path, "states", d, s, &panels)
}

/// Fig. 3: error norms (log scale) and the integral states.
fn fig_errors(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let norms = Panel {
        caption: "Error norms".into(),
        y_desc: "norm".into(),
        log_y: true,
        lines: vec![
            line("|z_p| = |D| (m)", BLUE, d.col(|r| norm3(&r.z_p))),
            line("|z_v| (m/s)", ORANGE, d.col(|r| norm3(&r.z_v))),
            line("|z_o| (rad)", GREEN, d.col(|r| norm3(&r.z_o))),
            line("|z_ω| (rad/s)", RED_, d.col(|r| norm3(&r.z_w))),
        ],
        ..Panel::default()
    };
    let axes = ["x", "y", "z"];
    let comp = |caption: &str, sym: &str, unit: &str, f: &dyn Fn(&LogRow) -> [f64; 3]| Panel {
        caption: caption.into(),
        y_desc: format!("{sym} ({unit})"),
        lines: (0..3)
            .map(|k| line(format!("{sym},{}", axes[k]), XYZ[k], d.col(|r| f(r)[k])))
            .collect(),
        ..Panel::default()
    };
    let panels = [
        norms,
        comp("Velocity error z_v", "z_v", "m/s", &|r| r.z_v),
        comp("Integral state z_vI = ∫ z_v dt", "z_vI", "m", &|r| r.z_vi),
        comp("Integral state z_ωI = ∫ z_ω dt", "z_ωI", "rad", &|r| {
            r.z_wi
        }),
    ];
    draw_time_figure(path, "errors", d, s, &panels)
}

/// The estimator's errors against the truth (`[sensors]`): position and velocity per axis, and
/// the attitude's angle.
fn fig_estimator(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let axes = ["x", "y", "z"];
    let comp = |caption: &str, sym: &str, unit: &str, f: &dyn Fn(&LogRow, usize) -> f64| Panel {
        caption: caption.into(),
        y_desc: format!("{sym} ({unit})"),
        lines: (0..3)
            .map(|k| line(format!("{sym},{}", axes[k]), XYZ[k], d.col(|r| f(r, k))))
            .collect(),
        ..Panel::default()
    };
    let attitude_deg = |r: &LogRow| {
        let dot: f64 = (0..4).map(|i| r.q[i] * r.est_q[i]).sum();
        // `clamp` keeps a NaN (a diverged estimate) a NaN, not a zero error.
        2.0 * dot.abs().clamp(0.0, 1.0).acos().to_degrees()
    };
    let panels = [
        comp(
            "Position error of the estimate",
            "p_est - p",
            "m",
            &|r, k| r.est_p[k] - r.p[k],
        ),
        comp(
            "Velocity error of the estimate",
            "v_est - v",
            "m/s",
            &|r, k| r.est_v[k] - r.v[k],
        ),
        Panel {
            caption: "Attitude error of the estimate (the angle between the two)".into(),
            y_desc: "angle (deg)".into(),
            lines: vec![line("attitude error", PURPLE, d.col(attitude_deg))],
            ..Panel::default()
        },
    ];
    draw_time_figure(path, "estimator", d, s, &panels)
}

/// Fig. 4: thrust, torques and (with a rotor model) rotor forces.
fn fig_controls(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let axes = ["x", "y", "z"];
    let mut panels = vec![
        Panel {
            caption: "Total thrust u_T".into(),
            y_desc: "u_T (N)".into(),
            lines: vec![line("u_T", BLUE, d.col(|r| r.u_t))],
            ..Panel::default()
        },
        Panel {
            caption: "Torque τ (world frame)".into(),
            y_desc: "τ (N m)".into(),
            lines: (0..3)
                .map(|k| line(format!("τ_{}", axes[k]), XYZ[k], d.col(|r| r.tau[k])))
                .collect(),
            ..Panel::default()
        },
    ];
    // Rotors 1..n, n the last rotor that ever carries a force (at least four: the columns every
    // log has); none without a rotor model.
    let rotors = d
        .rows
        .iter()
        .filter_map(|r| {
            r.rotor_forces
                .iter()
                .rposition(|f| f.is_finite() && *f != 0.0)
        })
        .max()
        .map(|last| (last + 1).max(4));
    if let Some(n) = rotors {
        let colors = [BLUE, ORANGE, GREEN, PURPLE, BROWN, RED_, GRAY, GOLD];
        panels.push(Panel {
            caption: "Rotor forces commanded (after the allocator and the limits)".into(),
            y_desc: "f_i (N)".into(),
            lines: (0..n.min(colors.len()))
                .map(|k| {
                    line(
                        format!("f{}", k + 1),
                        colors[k],
                        d.col(|r| r.rotor_forces[k]),
                    )
                })
                .collect(),
            ..Panel::default()
        });
    }
    draw_time_figure(path, "control signals", d, s, &panels)
}

/// Fig. 6: `|D|` and `|D_o|` with `D_in0` and `lambda`, field mode shaded.
fn fig_distances(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let mut hlines = Vec::new();
    if let Some(v) = s.d_in0 {
        hlines.push(HLine {
            y: v,
            label: format!("D_in0 = {} m", fmt_lin(&v)),
            color: GOLD,
        });
    }
    if let Some(v) = s.lambda {
        hlines.push(HLine {
            y: v,
            label: format!("λ = {} m", fmt_lin(&v)),
            color: GREEN,
        });
    }
    let mut bands = Vec::new();
    let mut used = [false; 3];
    let mut i = 0;
    let rows = d.rows;
    while i < rows.len() {
        let m = rows[i].mode;
        let mut j = i;
        while j + 1 < rows.len() && rows[j + 1].mode == m {
            j += 1;
        }
        if (1..=2).contains(&m) {
            used[m as usize] = true;
            let t1 = rows.get(j + 1).map_or(rows[j].t, |r| r.t);
            bands.push(Band {
                t0: rows[i].t,
                t1,
                color: if m == 1 { GOLD } else { RED_ },
            });
        }
        i = j + 1;
    }
    let mut band_legend = Vec::new();
    if used[1] {
        band_legend.push(("mode: blend".to_string(), GOLD));
    }
    if used[2] {
        band_legend.push(("mode: avoid".to_string(), RED_));
    }
    let obs = d.col(|r| r.obs_dist);
    let mut lines = vec![line("|D| (curve)", BLUE, d.col(|r| r.dist))];
    let mut notes = Vec::new();
    let caption = if obs.iter().any(|v| v.is_finite()) {
        lines.push(line("|D_o| (obstacle)", RED_, obs));
        "Distance to the curve |D| and to the nearest obstacle |D_o|"
    } else {
        notes.push("no obstacles".to_string());
        "Distance to the curve |D|"
    };
    let panel = Panel {
        caption: caption.into(),
        notes,
        y_desc: "distance (m)".into(),
        lines,
        hlines,
        bands,
        band_legend,
        ..Panel::default()
    };
    draw_time_figure(path, "distances", d, s, &[panel])
}

/// Speed `|v|` against `v_r` (and `|F|`).
fn fig_speed(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let speed = d.col(|r| {
        if r.speed.is_finite() {
            r.speed
        } else {
            norm3(&r.v)
        }
    });
    let mut lines = Vec::new();
    let field = d.col(|r| norm3(&r.field));
    if field.iter().any(|v| v.is_finite()) {
        lines.push(line("|F| (field)", GRAY, field));
    }
    lines.push(line("|v|", BLUE, speed));
    let panel = Panel {
        caption: "Speed |v| against the reference speed v_r".into(),
        y_desc: "speed (m/s)".into(),
        lines,
        hlines: vec![HLine {
            y: s.v_r,
            label: format!("v_r = {} m/s", fmt_lin(&s.v_r)),
            color: RED_,
        }],
        ..Panel::default()
    };
    draw_time_figure(path, "speed", d, s, &[panel])
}

/// The Lyapunov functions of the two halves (log scale).
fn fig_lyapunov(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let panel = Panel {
        caption: "V_p,v (position, velocity) and V_o,ω (orientation, angular velocity)".into(),
        y_desc: "V".into(),
        log_y: true,
        lines: vec![
            line("V_p,v", BLUE, d.col(|r| r.v_pv)),
            line("V_o,ω", RED_, d.col(|r| r.v_ow)),
        ],
        ..Panel::default()
    };
    draw_time_figure(path, "Lyapunov functions", d, s, &[panel])
}

// ---------------------------------------------------------------------------------------------
// Trajectory (Fig. 5)
// ---------------------------------------------------------------------------------------------

fn finite3(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

struct Paths {
    traj: Vec<[f64; 3]>,
    curves: Vec<Vec<[f64; 3]>>,
    obstacles: Vec<Vec<[f64; 3]>>,
}

/// Center and half-width of each world axis over everything drawn.
fn bounds(p: &Paths) -> [(f64, f64); 3] {
    let mut out = [(0.0, 1.0); 3];
    for (k, o) in out.iter_mut().enumerate() {
        let all = p
            .traj
            .iter()
            .chain(p.curves.iter().flatten())
            .chain(p.obstacles.iter().flatten())
            .map(|q| q[k]);
        if let (Some(a), Some(b)) = finite_range(all) {
            *o = ((a + b) / 2.0, ((b - a) / 2.0).max(0.5));
        }
    }
    out
}

fn fig_trajectory(path: &Path, d: &Data, s: &Scene) -> DrawResult {
    let traj: Vec<[f64; 3]> = d.rows.iter().map(|r| r.p).collect();
    let paths = Paths {
        traj: thin(&traj, PATH_POINTS, finite3),
        curves: s
            .curve_polylines
            .iter()
            .map(|c| thin(c, PATH_POINTS, finite3))
            .collect(),
        obstacles: s
            .obstacles
            .iter()
            .map(|o| thin(o, OBSTACLE_POINTS, finite3))
            .collect(),
    };
    render(path, (WIDTH, 1150), |root| draw_trajectory(root, &paths, s))
}

fn draw_trajectory(root: &Area, paths: &Paths, s: &Scene) -> DrawResult {
    let body = titled(root, &s.title, "trajectory")?;
    let (bw, _) = body.dim_in_pixel();
    let (plots, legend) = body.split_horizontally(bw - px(LEGEND_W));
    let cells = plots.split_evenly((2, 2));
    let b = bounds(paths);
    for (cell, (i, j, name)) in cells.iter().zip([(0, 1, "XY"), (0, 2, "XZ"), (1, 2, "YZ")]) {
        draw_projection(cell, paths, b, i, j, name)?;
    }
    draw_3d(&cells[3], paths, b)?;

    let mut items = Vec::new();
    if !paths.curves.is_empty() {
        let label = if paths.curves.len() > 1 {
            format!("curve C ({} times)", paths.curves.len())
        } else {
            "curve C".into()
        };
        items.push((label, Key::Line(BLACK, false)));
    }
    items.push(("trajectory p(t)".into(), Key::Line(BLUE, false)));
    if !paths.obstacles.is_empty() {
        items.push(("obstacles O".into(), Key::Dot(RED_)));
    }
    if !paths.traj.is_empty() {
        items.push(("start".into(), Key::Dot(GREEN)));
        items.push(("end".into(), Key::Dot(BROWN)));
    }
    draw_legend(&legend, &items)
}

/// Obstacles (red points), then the curve (black; earlier times fainter), then the trajectory
/// (blue), in the chart's coordinates given by `pr`.
fn draw_paths<CT>(
    chart: &mut ChartContext<BitMapBackend, CT>,
    p: &Paths,
    pr: impl Fn(&[f64; 3]) -> CT::From,
) -> DrawResult
where
    CT: CoordTranslate,
    CT::From: Clone + 'static,
{
    for o in &p.obstacles {
        chart.draw_series(
            o.iter()
                .map(|q| Circle::new(pr(q), px(2), RED_.mix(0.35).filled())),
        )?;
    }
    let n = p.curves.len();
    for (k, c) in p.curves.iter().enumerate() {
        let pts: Vec<CT::From> = c.iter().map(&pr).collect();
        if k + 1 == n {
            wide_line(chart, &pts, BLACK.stroke_width(px(2)))?;
        } else {
            chart.draw_series(LineSeries::new(pts, BLACK.mix(0.3).stroke_width(px(1))))?;
        }
    }
    let pts: Vec<CT::From> = p.traj.iter().map(&pr).collect();
    wide_line(chart, &pts, BLUE.stroke_width(px(2)))
}

/// One orthographic projection with equal scales on both axes.
fn draw_projection(
    area: &Area,
    p: &Paths,
    b: [(f64, f64); 3],
    i: usize,
    j: usize,
    name: &str,
) -> DrawResult {
    let (ylab, xlab, margin, caption) = (px(70), px(50), px(12), px(34));
    let (w, h) = area.dim_in_pixel();
    let pw = w.saturating_sub(ylab + 2 * margin).max(10) as f64;
    let ph = h.saturating_sub(xlab + 2 * margin + caption).max(10) as f64;
    let scale = ((2.0 * b[i].1) / pw).max((2.0 * b[j].1) / ph) * 1.08;
    let (hx, hy) = (scale * pw / 2.0, scale * ph / 2.0);
    let axis = ["x", "y", "z"];
    let mut chart = ChartBuilder::on(area)
        .margin(margin)
        .caption(format!("{name} projection"), font(CAPTION_SIZE))
        .x_label_area_size(xlab)
        .y_label_area_size(ylab)
        .build_cartesian_2d((b[i].0 - hx)..(b[i].0 + hx), (b[j].0 - hy)..(b[j].0 + hy))?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .x_desc(format!("{} (m)", axis[i]))
        .y_desc(format!("{} (m)", axis[j]))
        .label_style(font(TICK_SIZE))
        .axis_desc_style(font(LABEL_SIZE))
        .x_label_formatter(&fmt_lin)
        .y_label_formatter(&fmt_lin)
        .draw()?;
    let pr = |q: &[f64; 3]| (q[i], q[j]);
    draw_paths(&mut chart, p, pr)?;
    if let (Some(a), Some(z)) = (p.traj.first(), p.traj.last()) {
        chart.draw_series([
            Circle::new(pr(a), px(6), GREEN.filled()),
            Circle::new(pr(z), px(6), BROWN.filled()),
        ])?;
    }
    Ok(())
}

/// A 3D axis label, left out near the ends of the axis (where the labels of two axes meet).
fn inner_label(axis: &str, v: f64, center: f64, half: f64) -> String {
    if (v - center).abs() > 0.9 * half {
        String::new()
    } else {
        format!("{axis}={}", fmt_lin(&v))
    }
}

/// A 3D view, z up, equal scales on the three axes.
fn draw_3d(area: &Area, p: &Paths, b: [(f64, f64); 3]) -> DrawResult {
    let r = b.iter().map(|a| a.1).fold(0.0, f64::max) * 1.05;
    let rng = |k: usize| (b[k].0 - r)..(b[k].0 + r);
    // plotters' 3D y axis is the vertical one: world (x, y, z) -> chart (x, z, y).
    let mut chart = ChartBuilder::on(area)
        .margin(px(12))
        .caption("3D view (z up, m)", font(CAPTION_SIZE))
        .build_cartesian_3d(rng(0), rng(2), rng(1))?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.35;
        pb.scale = 0.85;
        pb.into_matrix()
    });
    chart
        .configure_axes()
        .light_grid_style(RGBColor(235, 235, 235))
        .bold_grid_style(RGBColor(210, 210, 210))
        .label_style(font(TICK_SIZE))
        .x_formatter(&|v| inner_label("x", *v, b[0].0, r))
        .y_formatter(&|v| inner_label("z", *v, b[2].0, r))
        .z_formatter(&|v| inner_label("y", *v, b[1].0, r))
        .x_labels(5)
        .y_labels(5)
        .z_labels(5)
        .draw()?;
    let pr = |q: &[f64; 3]| (q[0], q[2], q[1]);
    draw_paths(&mut chart, p, pr)?;
    if let (Some(a), Some(z)) = (p.traj.first(), p.traj.last()) {
        chart.draw_series([
            Circle::new(pr(a), px(6), GREEN.filled()),
            Circle::new(pr(z), px(6), BROWN.filled()),
        ])?;
    }
    Ok(())
}

/// The classic HdrHistogram percentile-distribution chart: latency (us, log) against
/// `1 / (1 - q)` (log), so 90 %, 99 %, 99.9 % ... sit a decade apart. `series`: name and
/// `(quantile, latency_us)` points.
pub fn percentile_plot(
    path: &Path,
    title: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> Result<(), String> {
    register_font()?;
    let colors = [BLUE, ORANGE, GREEN, RED_, PURPLE, BROWN, GRAY, GOLD];
    let pts: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|(_, v)| {
            v.iter()
                .filter(|(q, us)| *q < 1.0 && us.is_finite() && *us > 0.0)
                .map(|(q, us)| (1.0 / (1.0 - q), *us))
                .collect()
        })
        .collect();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for p in pts.iter().flatten() {
        lo = lo.min(p.1);
        hi = hi.max(p.1);
    }
    if !(lo.is_finite() && hi > 0.0) {
        return Err(format!("{}: nothing to plot", path.display()));
    }
    let x_max = pts.iter().flatten().map(|p| p.0).fold(10.0, f64::max);
    let draw = |root: &Area| -> DrawResult {
        let (plot, legend) = root.split_horizontally(px(980));
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, font(20))
            .margin(px(10))
            .x_label_area_size(px(50))
            .y_label_area_size(px(70))
            .build_cartesian_2d(
                (1.0..x_max).log_scale(),
                ((lo * 0.8)..(hi * 1.25)).log_scale(),
            )?;
        chart
            .configure_mesh()
            .x_desc("percentile, as 1/(1-q): 10 = 90 %, 100 = 99 %, 1000 = 99.9 %")
            .y_desc("latency (us)")
            .label_style(font(13))
            .axis_desc_style(font(15))
            .draw()?;
        let mut items = Vec::new();
        for (i, ((name, _), p)) in series.iter().zip(&pts).enumerate() {
            let c = colors[i % colors.len()];
            chart.draw_series(LineSeries::new(p.iter().copied(), c.stroke_width(px(2))))?;
            items.push((name.clone(), Key::Line(c, false)));
        }
        draw_legend(&legend, &items)?;
        Ok(())
    };
    render(path, (1300, 700), draw).map_err(|e| format!("{}: {e}", path.display()))
}

/// What the figures draw besides the log: the curve at a few times, obstacle surfaces, markers.
pub fn scene(sc: &Scenario, name: &str) -> Result<Scene, Box<dyn Error>> {
    let vf = VectorField::from_scenario(sc);
    let times = [0.0, sc.duration / 3.0, 2.0 * sc.duration / 3.0];
    let curve_polylines = times
        .iter()
        .map(|&t| {
            vf.curve()
                .polyline(t, 400)
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect()
        })
        .collect();
    let obstacles = (0..vf.obstacles().len())
        .map(|i| {
            vf.obstacles()
                .get(i)
                .surface_points(0.0, 400)
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect()
        })
        .collect();
    let has_obstacles = !vf.obstacles().is_empty();
    Ok(Scene {
        title: format!("{name}: {}", sc.description),
        curve_polylines,
        obstacles,
        d_in0: has_obstacles.then_some(sc.field.d_in0),
        lambda: has_obstacles.then_some(sc.field.lambda),
        v_r: sc.gains.v_r,
        disturbance_times: sc.disturbances.iter().map(|d| d.t_start).collect(),
        estimated: sc.sensors.is_some(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimate_keeps_extremes_and_breaks_at_non_finite() {
        let ts: Vec<f64> = (0..10_000).map(|i| i as f64).collect();
        let mut ys: Vec<f64> = ts.iter().map(|t| (t / 300.0).sin()).collect();
        ys[5000] = 50.0;
        ys[7000] = f64::INFINITY;
        let out = decimate(&ts, &ys, 500);
        assert!(out.len() <= 2 * 500 + 4);
        assert!(out.contains(&(5000.0, 50.0)));
        assert_eq!(out.iter().filter(|p| p.1.is_nan()).count(), 1);
        assert!(out.iter().all(|p| p.1.is_nan() || p.1.is_finite()));
        assert_eq!(segments(&out).count(), 2);
        let short = decimate(&[0.0, 1.0, 2.0], &[1.0, f64::NAN, 3.0], 500);
        assert_eq!(segments(&short).count(), 2);
    }

    #[test]
    fn euler_of_yaw_quaternion() {
        let a = 0.5f64;
        let e = euler_deg(&[(a / 2.0).cos(), 0.0, 0.0, (a / 2.0).sin()]);
        assert!(e[0].abs() < 1e-12 && e[1].abs() < 1e-12);
        assert!((e[2] - a.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn a_long_description_is_cut_to_the_figure_in_a_few_tries() {
        // Found trying the stack: a 10 KB description made the figures take 17 s, 100 KB over
        // 100 s (the title was shortened one character at a time).
        let long = "a long\ndescription ".repeat(5000);
        let mut tries = 0;
        let shown = fit_title(&long, "speed", 2000, |t| {
            tries += 1;
            Ok::<_, ()>(t.chars().count() <= 60)
        })
        .unwrap();
        assert!(tries <= 13, "{tries} tries");
        assert!(shown.chars().count() <= 60, "{shown}");
        assert!(
            shown.ends_with("… — speed") && !shown.contains('\n'),
            "{shown}"
        );
        assert!(shown.starts_with("a long description a long"), "{shown}");
        // Short enough: as it is; nothing fits: the ellipsis alone; no prefix: the figure's name.
        let ok = |t: &str| Ok::<_, ()>(t.chars().count() <= 60);
        assert_eq!(
            fit_title("paper  run", "speed", 2000, ok).unwrap(),
            "paper run — speed"
        );
        let none = |_: &str| Ok::<_, ()>(false);
        assert_eq!(fit_title(&long, "speed", 2000, none).unwrap(), "… — speed");
        assert_eq!(fit_title("", "speed", 2000, ok).unwrap(), "speed");
        // And a figure with it is drawn at once.
        register_font().unwrap();
        let dir = std::env::temp_dir().join(format!("igc-plots-title-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let rows = [LogRow {
            q: [1.0, 0.0, 0.0, 0.0],
            ..LogRow::default()
        }; 2];
        let scene = Scene {
            title: long,
            ..Scene::default()
        };
        let started = std::time::Instant::now();
        fig_speed(&dir.join("s.png"), &Data::new(&rows), &scene).unwrap();
        let took = started.elapsed();
        assert!(took < std::time::Duration::from_secs(5), "{took:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn renders_all_figures_from_a_few_rows_and_from_none() {
        let dir = std::env::temp_dir().join(format!("igc-plots-test-{}", std::process::id()));
        let rows: Vec<LogRow> = (0..3)
            .map(|i| LogRow {
                t: i as f64 * 0.01,
                q: [1.0, 0.0, 0.0, 0.0],
                obs_dist: f64::INFINITY,
                v_pv: [1.0, 0.0, f64::NAN][i],
                speed: f64::NAN,
                ..LogRow::default()
            })
            .collect();
        let scene = Scene {
            d_in0: Some(1.2),
            lambda: Some(f64::NAN),
            disturbance_times: vec![0.01, 1e9],
            ..Scene::default()
        };
        let files = write_figures(&dir, &rows, &scene).unwrap();
        assert_eq!(files.len(), 7);
        // On sensors, the estimator's errors too.
        let sensed = Scene {
            estimated: true,
            ..scene.clone()
        };
        let off: Vec<LogRow> = rows
            .iter()
            .map(|r| LogRow {
                est_p: [0.01, 0.0, 0.0],
                est_q: [1.0, 0.0, 0.0, 0.0],
                ..*r
            })
            .collect();
        assert_eq!(
            write_figures(&dir, &rows, &sensed).unwrap().len(),
            7,
            "est = p"
        );
        let files = write_figures(&dir, &off, &sensed).unwrap();
        assert_eq!(files.len(), 8);
        assert!(files[7].ends_with("estimator.png"));
        for f in &files {
            assert!(
                std::fs::metadata(f).unwrap().len() > 1000,
                "{}",
                f.display()
            );
        }
        // No rows at all: empty axes, no panic.
        register_font().unwrap();
        let empty = Data::new(&[]);
        let s = Scene::default();
        fig_errors(&dir.join("e.png"), &empty, &s).unwrap();
        fig_distances(&dir.join("d.png"), &empty, &s).unwrap();
        fig_trajectory(&dir.join("t.png"), &empty, &s).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
