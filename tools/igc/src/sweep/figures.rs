//! A sweep's figures, from counts gathered in the one pass over `flights.csv` (memory
//! independent of the number of flights): the success rate against each dimension with 95 %
//! Wilson intervals, a heat map of the success rate over the first two dimensions, and the
//! distribution of the largest `|D|`. Drawn as `igc sim`'s figures are (plotters' bitmap
//! backend, DejaVu Sans embedded).

use super::draws::Distribution;
use super::keys::cell;
use super::report::RowView;
use super::spec::{Sweep, Values};
use crate::plots::{register_font, FONT};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::error::Error;
use std::path::Path;

/// What drawing a figure returns (plotters' errors differ by backend: boxed).
type DrawResult = Result<(), Box<dyn Error>>;

const BLUE: RGBColor = RGBColor(31, 119, 180);
const WIDTH: u32 = 1000;
const HEIGHT: u32 = 600;
/// Bins of a random dimension.
const RANDOM_BINS: usize = 10;
/// Decades of the `max |D|` histogram: 1e-5 m to 1e3 m, 5 bins a decade.
const DIST_LOG_MIN: f64 = -5.0;
const DIST_LOG_MAX: f64 = 3.0;
const DIST_BINS_PER_DECADE: f64 = 5.0;
/// The normal quantile of a two-sided 95 % interval.
const Z95: f64 = 1.959_963_984_540_054;

/// How a dimension's values fall into bins.
#[derive(Debug, Clone)]
enum Binning {
    /// One bin per grid value, labelled by it.
    Grid(Vec<String>, Vec<Option<f64>>),
    /// Equal bins over `[lo, hi]` (of `ln x` when `log`).
    Range { lo: f64, hi: f64, log: bool },
}

impl Binning {
    fn of(values: &Values) -> Binning {
        match values {
            Values::Grid(v) => Binning::Grid(
                v.iter().map(cell).collect(),
                v.iter()
                    .map(|x| x.as_float().or(x.as_integer().map(|i| i as f64)))
                    .collect(),
            ),
            Values::Random(d) => {
                let (lo, hi) = d.range();
                match d {
                    Distribution::LogUniform { .. } => Binning::Range {
                        lo: lo.ln(),
                        hi: hi.ln(),
                        log: true,
                    },
                    _ => Binning::Range { lo, hi, log: false },
                }
            }
        }
    }

    fn len(&self) -> usize {
        match self {
            Binning::Grid(labels, _) => labels.len(),
            Binning::Range { .. } => RANDOM_BINS,
        }
    }

    /// The bin of a value (grid: by its text, which is how the row gives it).
    fn bin(&self, v: &toml::Value) -> usize {
        match self {
            Binning::Grid(labels, _) => labels.iter().position(|l| *l == cell(v)).unwrap_or(0),
            Binning::Range { lo, hi, log } => {
                let x = v.as_float().unwrap_or(f64::NAN);
                let x = if *log { x.ln() } else { x };
                let k = ((x - lo) / (hi - lo) * RANDOM_BINS as f64).floor();
                // Normal draws beyond +-3 std count in the end bins.
                (k.max(0.0) as usize).min(RANDOM_BINS - 1)
            }
        }
    }

    /// The bin's position on the x axis and its label.
    fn x(&self, k: usize) -> (f64, String) {
        match self {
            Binning::Grid(labels, xs) => (xs[k].unwrap_or(k as f64), labels[k].clone()),
            Binning::Range { lo, hi, log } => {
                let c = lo + (hi - lo) * (k as f64 + 0.5) / RANDOM_BINS as f64;
                let c = if *log { c.exp() } else { c };
                (c, format!("{c:.3}"))
            }
        }
    }
}

/// Successes and flights per bin.
#[derive(Debug, Clone, Copy, Default)]
struct Tally {
    ok: u64,
    n: u64,
}

/// The counts the figures are drawn from.
pub struct Aggregates {
    columns: Vec<String>,
    binnings: Vec<Binning>,
    per_dim: Vec<Vec<Tally>>,
    /// Success over the first two dimensions' bins, row-major.
    heat: Vec<Tally>,
    dist_hist: Vec<u64>,
    /// Flights with no `|D|` (did not load).
    no_dist: u64,
}

impl Aggregates {
    /// Empty counts for `sweep`'s dimensions.
    pub fn new(sweep: &Sweep) -> Aggregates {
        let binnings: Vec<Binning> = sweep.dims.iter().map(|d| Binning::of(&d.values)).collect();
        let heat_len = if binnings.len() >= 2 {
            binnings[0].len() * binnings[1].len()
        } else {
            0
        };
        let dist_bins = ((DIST_LOG_MAX - DIST_LOG_MIN) * DIST_BINS_PER_DECADE) as usize;
        Aggregates {
            columns: sweep.dims.iter().map(|d| d.column()).collect(),
            per_dim: binnings
                .iter()
                .map(|b| vec![Tally::default(); b.len()])
                .collect(),
            binnings,
            heat: vec![Tally::default(); heat_len],
            dist_hist: vec![0; dist_bins],
            no_dist: 0,
        }
    }

    /// Counts one row.
    pub fn push(&mut self, sweep: &Sweep, row: &RowView) {
        let inputs = sweep.inputs(row.flight);
        let bins: Vec<usize> = self
            .binnings
            .iter()
            .zip(&inputs)
            .map(|(b, v)| b.bin(v))
            .collect();
        for (tallies, &k) in self.per_dim.iter_mut().zip(&bins) {
            tallies[k].n += 1;
            tallies[k].ok += row.success as u64;
        }
        if !self.heat.is_empty() {
            let t = &mut self.heat[bins[0] * self.binnings[1].len() + bins[1]];
            t.n += 1;
            t.ok += row.success as u64;
        }
        match row.max_dist {
            Some(d) if d > 0.0 => {
                let k = ((d.log10() - DIST_LOG_MIN) * DIST_BINS_PER_DECADE).floor();
                let k = (k.max(0.0) as usize).min(self.dist_hist.len() - 1);
                self.dist_hist[k] += 1;
            }
            Some(_) => self.dist_hist[0] += 1,
            None => self.no_dist += 1,
        }
    }

    /// Draws the figures into `out`; the files written.
    pub fn draw(&self, out: &Path) -> Result<Vec<String>, String> {
        register_font()?;
        let mut files = Vec::new();
        let mut draw = |name: String, f: &dyn Fn(&Path) -> DrawResult| {
            let path = out.join(&name);
            f(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            files.push(name);
            Ok::<(), String>(())
        };
        for (d, column) in self.columns.iter().enumerate() {
            let name = format!("success-{}.png", file_name(column));
            draw(name, &|p| self.success_figure(p, d))?;
        }
        if !self.heat.is_empty() {
            draw("success-heatmap.png".into(), &|p| self.heat_figure(p))?;
        }
        draw("max-dist.png".into(), &|p| self.dist_figure(p))?;
        Ok(files)
    }

    fn success_figure(&self, path: &Path, d: usize) -> DrawResult {
        let b = &self.binnings[d];
        let points: Vec<(f64, f64, f64, f64, u64)> = (0..b.len())
            .filter(|&k| self.per_dim[d][k].n > 0)
            .map(|k| {
                let t = self.per_dim[d][k];
                let (lo, hi) = wilson(t.ok, t.n);
                (b.x(k).0, t.ok as f64 / t.n as f64, lo, hi, t.n)
            })
            .collect();
        let (x0, x1) = padded(points.iter().map(|p| p.0));
        let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "success rate against {} (95 % Wilson intervals)",
                    self.columns[d]
                ),
                (FONT, 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, 0.0..1.0)?;
        chart
            .configure_mesh()
            .x_desc(self.columns[d].as_str())
            .y_desc("success rate")
            .label_style((FONT, 15))
            .draw()?;
        chart.draw_series(
            points
                .iter()
                .map(|&(x, p, lo, hi, _)| ErrorBar::new_vertical(x, lo, p, hi, BLUE.filled(), 10)),
        )?;
        chart.draw_series(LineSeries::new(
            points.iter().map(|p| (p.0, p.1)),
            BLUE.stroke_width(2),
        ))?;
        chart.draw_series(
            points
                .iter()
                .map(|p| Circle::new((p.0, p.1), 4, BLUE.filled())),
        )?;
        root.present()?;
        Ok(())
    }

    fn heat_figure(&self, path: &Path) -> DrawResult {
        let (nx, ny) = (self.binnings[0].len(), self.binnings[1].len());
        let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "success rate over {} and {}",
                    self.columns[0], self.columns[1]
                ),
                (FONT, 22),
            )
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d((0..nx).into_segmented(), (0..ny).into_segmented())?;
        // Each cell's label at its centre, none at its edges.
        let label = |b: &Binning, v: &SegmentValue<usize>| match v {
            SegmentValue::CenterOf(k) if *k < b.len() => b.x(*k).1,
            _ => String::new(),
        };
        let xl = |v: &SegmentValue<usize>| label(&self.binnings[0], v);
        let yl = |v: &SegmentValue<usize>| label(&self.binnings[1], v);
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(self.columns[0].as_str())
            .y_desc(self.columns[1].as_str())
            .x_labels(nx.min(12))
            .y_labels(ny.min(12))
            .x_label_formatter(&xl)
            .y_label_formatter(&yl)
            .label_style((FONT, 14))
            .draw()?;
        chart.draw_series(
            (0..nx)
                .flat_map(|i| (0..ny).map(move |j| (i, j)))
                .map(|(i, j)| {
                    let t = self.heat[i * ny + j];
                    let color = if t.n == 0 {
                        RGBColor(220, 220, 220)
                    } else {
                        // Red (none succeeded) to green (all did).
                        let p = t.ok as f64 / t.n as f64;
                        let mix = |a: f64, b: f64| (a * (1.0 - p) + b * p) as u8;
                        RGBColor(mix(214.0, 44.0), mix(39.0, 160.0), mix(40.0, 44.0))
                    };
                    let (a, b) = (SegmentValue::Exact(i), SegmentValue::Exact(j));
                    let (c, d) = (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1));
                    Rectangle::new([(a, b), (c, d)], color.filled())
                }),
        )?;
        // Each cell's count, `succeeded/flown`, so that a reader need not guess the colour.
        let centred = TextStyle::from((FONT, 13).into_font())
            .color(&WHITE)
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart.draw_series(
            (0..nx)
                .flat_map(|i| (0..ny).map(move |j| (i, j)))
                .filter(|&(i, j)| self.heat[i * ny + j].n > 0)
                .map(|(i, j)| {
                    let t = self.heat[i * ny + j];
                    let at = (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j));
                    Text::new(format!("{}/{}", t.ok, t.n), at, centred.clone())
                }),
        )?;
        root.present()?;
        Ok(())
    }

    fn dist_figure(&self, path: &Path) -> DrawResult {
        let width = 1.0 / DIST_BINS_PER_DECADE;
        let used: Vec<usize> = (0..self.dist_hist.len())
            .filter(|&k| self.dist_hist[k] > 0)
            .collect();
        let (k0, k1) = match (used.first(), used.last()) {
            (Some(&a), Some(&b)) => (a, b + 1),
            _ => (0, self.dist_hist.len()),
        };
        let top = self.dist_hist.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
        let lx = |k: usize| DIST_LOG_MIN + k as f64 * width;
        let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE)?;
        let caption = match self.no_dist {
            0 => "largest |D| over the windows".to_string(),
            n => format!("largest |D| over the windows ({n} flights without one)"),
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT, 22))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(lx(k0)..lx(k1), 0.0..top)?;
        let fmt = |x: &f64| format!("{:.0e}", 10f64.powf(*x));
        chart
            .configure_mesh()
            .x_desc("max |D|, m (log scale)")
            .y_desc("flights")
            .x_label_formatter(&fmt)
            .label_style((FONT, 15))
            .draw()?;
        chart.draw_series((k0..k1).map(|k| {
            Rectangle::new(
                [(lx(k), 0.0), (lx(k + 1), self.dist_hist[k] as f64)],
                BLUE.filled(),
            )
        }))?;
        root.present()?;
        Ok(())
    }
}

/// The 95 % Wilson score interval of `ok` successes in `n` trials.
pub fn wilson(ok: u64, n: u64) -> (f64, f64) {
    let n = n as f64;
    let p = ok as f64 / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// A range around the values with a margin (a unit around a single value).
fn padded(xs: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        (hi - lo) * 0.05
    } else {
        0.5_f64.max(lo.abs() * 0.1)
    };
    (lo - pad, hi + pad)
}

/// A column as a file name: `scale(vehicle.mass)` gives `scale-vehicle.mass`.
fn file_name(column: &str) -> String {
    column
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '_' || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect::<String>()
        .trim_matches('-')
        .to_string()
}
