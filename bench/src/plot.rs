//! The figures of `paper/`, drawn with plotters from the benchmark CSV files, each as SVG and PNG.
//!
//! - `compile_total_vs_n` and `compile_simplify_vs_n`: full compile time (lower + simplify + both emits) and
//!   simplify alone against the stack size `N`, both axes logarithmic, one line per lowering; a cell over
//!   budget is drawn as a cross at the budget.
//! - `render_time`: median run time (min-max bars) per lowering and backend at `--stack auto`, the peers
//!   beside them, for the first scene and builder of the render CSV.
//! - `error_vs_time`: one point per configuration (every scene, builder, stack size, backend and peer):
//!   run time against the fraction of pixels whose triangle differs from the f64 reference; with
//!   `traversal.csv` beside `render.csv`, a second panel of its configurations (another image size), a
//!   marker per traversal (stack, short stack per N, stackless); with `robust.csv`, a third panel with a
//!   point per `--robust` choice, one colour per scene and executor. The SIMT model's rows are left out (its
//!   time is not a frame's).
//! - `simt_ms_rtx3070_laptop_vs_n`, `simt_ms_h100_sxm_vs_n` and `simt_sectors_vs_n`, from `simt.csv` (a
//!   render sweep on the SIMT model): modelled frame time per GPU profile and sectors per ray against the
//!   stack size `N`, one line per lowering.
//!
//! Text is drawn with DejaVu Sans, shipped in `bench/fonts/` (no system fonts are needed).

use crate::csv::Table;
use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");
const SIZE: (u32, u32) = (960, 600);

fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| anyhow!("the shipped font DejaVuSans.ttf does not load"));
    });
    result
}

/// A colour per series, distinguishable and stable across figures.
fn colour(i: usize) -> RGBColor {
    const P: [RGBColor; 16] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
        RGBColor(0, 0, 128),
        RGBColor(128, 128, 0),
        RGBColor(0, 128, 128),
        RGBColor(255, 215, 0),
        RGBColor(128, 0, 0),
        RGBColor(255, 160, 160),
    ];
    P[i % P.len()]
}

fn num(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

/// A figure's data, drawable on any plotters backend.
enum Figure<'a> {
    Lines {
        title: &'a str,
        series: &'a [Series],
        y_label: &'a str,
    },
    Bars {
        title: &'a str,
        bars: &'a [Bar],
    },
    /// One panel per entry: its title and points.
    Errors {
        panels: &'a [(String, Vec<ErrorPoint>)],
    },
}

impl Figure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        match self {
            Figure::Lines {
                title,
                series,
                y_label,
            } => draw_lines(root, title, series, y_label),
            Figure::Bars { title, bars } => draw_bars(root, title, bars),
            Figure::Errors { panels } => {
                root.fill(&WHITE).map_err(|e| anyhow!("drawing: {e:?}"))?;
                // One colour per group across the panels.
                let mut groups: Vec<String> = Vec::new();
                for p in panels.iter().flat_map(|(_, points)| points) {
                    if !groups.contains(&p.group) {
                        groups.push(p.group.clone());
                    }
                }
                let areas = root.split_evenly((1, panels.len().max(1)));
                for (area, (title, points)) in areas.iter().zip(panels.iter()) {
                    draw_errors(area, points, title, &groups)?;
                }
                Ok(())
            }
        }
    }

    /// The image size in pixels (the error figure's legend is long: it is larger).
    fn size(&self) -> (u32, u32) {
        match self {
            Figure::Errors { panels } => (1000.max(820 * panels.len() as u32), 720),
            _ => SIZE,
        }
    }
}

/// Writes `name.svg` and `name.png` under `out`; returns the two paths.
fn both(out: &Path, name: &str, fig: Figure) -> Result<Vec<PathBuf>> {
    register_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let svg = out.join(format!("{name}.svg"));
    let png = out.join(format!("{name}.png"));
    {
        let root = SVGBackend::new(&svg, fig.size()).into_drawing_area();
        fig.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("{}: {e:?}", svg.display()))?;
    }
    {
        let root = BitMapBackend::new(&png, fig.size()).into_drawing_area();
        fig.draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("{}: {e:?}", png.display()))?;
    }
    Ok(vec![svg, png])
}

/// A series of points with a label.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Measured points.
    pub points: Vec<(f64, f64)>,
    /// Points over budget (drawn as crosses).
    pub over: Vec<(f64, f64)>,
}

/// The compile-time series of a compile CSV for `stage`, one per lowering, and the largest time.
pub fn compile_series(t: &Table, stage: &str, budget_ms: f64) -> Result<Vec<Series>> {
    for c in [
        "approach",
        "variant",
        "stack",
        "stage",
        "median_ms",
        "status",
    ] {
        t.column(c)?;
    }
    let mut by: BTreeMap<(usize, String), Series> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for row in &t.rows {
        if t.get(row, "stage") != stage {
            continue;
        }
        let label = match t.get(row, "variant") {
            "-" | "" => t.get(row, "approach").to_string(),
            v => format!("{}/{v}", t.get(row, "approach")),
        };
        if !order.contains(&label) {
            order.push(label.clone());
        }
        let idx = order.iter().position(|l| *l == label).expect("just added");
        let s = by.entry((idx, label.clone())).or_insert_with(|| Series {
            label,
            points: Vec::new(),
            over: Vec::new(),
        });
        let Some(n) = num(t.get(row, "stack")) else {
            continue;
        };
        match (t.get(row, "status"), num(t.get(row, "median_ms"))) {
            ("ok", Some(ms)) => s.points.push((n, ms.max(1e-4))),
            ("over-budget", _) | ("skipped", _) => s.over.push((n, budget_ms)),
            _ => {}
        }
    }
    Ok(by.into_values().collect())
}

/// The series of a render CSV's `simt` rows for `column` against the stack size, one per lowering.
pub fn simt_series(t: &Table, column: &str) -> Result<Vec<Series>> {
    for c in [
        "approach",
        "variant",
        "backend",
        "stack_size",
        "status",
        column,
    ] {
        t.column(c)?;
    }
    let mut out: Vec<Series> = Vec::new();
    for row in &t.rows {
        if t.get(row, "backend") != "simt" || t.get(row, "status") != "ok" {
            continue;
        }
        let label = match t.get(row, "variant") {
            "-" | "" => t.get(row, "approach").to_string(),
            v => format!("{}/{v}", t.get(row, "approach")),
        };
        let (Some(n), Some(y)) = (num(t.get(row, "stack_size")), num(t.get(row, column))) else {
            continue;
        };
        match out.iter_mut().find(|s| s.label == label) {
            Some(s) => s.points.push((n, y)),
            None => out.push(Series {
                label,
                points: vec![(n, y)],
                over: Vec::new(),
            }),
        }
    }
    for s in &mut out {
        s.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Ok(out)
}

fn log_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| *v > 0.0 && v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.1, 10.0);
    }
    (lo / pad, hi * pad)
}

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[Series],
    y_label: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let xs = series
        .iter()
        .flat_map(|s| s.points.iter().chain(&s.over))
        .map(|p| p.0);
    let (x0, x1) = log_range(xs, 1.2);
    let ys = series
        .iter()
        .flat_map(|s| s.points.iter().chain(&s.over))
        .map(|p| p.1);
    let (y0, y1) = log_range(ys, 3.0);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("stack size N")
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v}"))
        .draw()
        .map_err(err)?;
    for (i, s) in series.iter().enumerate() {
        let c = colour(i);
        chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart
            .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(err)?;
        chart
            .draw_series(s.over.iter().map(|&p| Cross::new(p, 6, c.stroke_width(2))))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// A labelled run-time measurement for the bar figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Bar {
    /// Category (lowering or peer).
    pub category: String,
    /// Series (backend).
    pub series: String,
    /// Median, min, max in milliseconds.
    pub ms: (f64, f64, f64),
}

/// The bars of the render figure: rows of the first scene and builder at `stack_size == stack_bound`,
/// and the peers.
pub fn render_bars(t: &Table) -> Result<(String, Vec<Bar>)> {
    for c in [
        "scene",
        "bvh_builder",
        "approach",
        "variant",
        "backend",
        "peer",
        "stack_size",
        "stack_bound",
    ] {
        t.column(c)?;
    }
    let Some(first) = t.rows.iter().find(|r| t.get(r, "status") == "ok") else {
        bail!("the render table has no row that ran");
    };
    let (scene, builder) = (
        t.get(first, "scene").to_string(),
        t.get(first, "bvh_builder").to_string(),
    );
    let mut bars = Vec::new();
    for row in &t.rows {
        if t.get(row, "scene") != scene
            || t.get(row, "bvh_builder") != builder
            || t.get(row, "status") != "ok"
        {
            continue;
        }
        let peer = t.get(row, "peer");
        let auto = t.get(row, "stack_size") == t.get(row, "stack_bound")
            && matches!(t.get(row, "traversal"), "" | "stack");
        if peer.is_empty() && !auto {
            continue;
        }
        let (Some(m), Some(lo), Some(hi)) = (
            num(t.get(row, "render_ms_median")),
            num(t.get(row, "render_ms_min")),
            num(t.get(row, "render_ms_max")),
        ) else {
            continue;
        };
        let category = if peer.is_empty() {
            match t.get(row, "variant") {
                "-" | "" => t.get(row, "approach").to_string(),
                v => format!("{}/{v}", t.get(row, "approach")),
            }
        } else {
            format!("peer {peer}")
        };
        bars.push(Bar {
            category,
            series: t.get(row, "backend").to_string(),
            ms: (m, lo, hi),
        });
    }
    Ok((format!("{scene}, {builder} BVH"), bars))
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    bars: &[Bar],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let mut cats: Vec<String> = Vec::new();
    let mut sers: Vec<String> = Vec::new();
    for b in bars {
        if !cats.contains(&b.category) {
            cats.push(b.category.clone());
        }
        if !sers.contains(&b.series) {
            sers.push(b.series.clone());
        }
    }
    let (y0, y1) = log_range(bars.iter().flat_map(|b| [b.ms.1, b.ms.2]), 1.5);
    let n = cats.len().max(1) as f64;
    let (upper, lower) = root.split_vertically(SIZE.1 - 210);
    let mut chart = ChartBuilder::on(&upper)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(10)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..(n - 0.5), (y0..y1).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc("render time per frame, ms (median, min-max)")
        .label_style(("sans-serif", 14))
        .y_label_formatter(&|v| format!("{v}"))
        .draw()
        .map_err(err)?;
    let k = sers.len().max(1) as f64;
    for (si, s) in sers.iter().enumerate() {
        let c = colour(si);
        let off = |ci: usize| ci as f64 + (si as f64 - (k - 1.0) / 2.0) * (0.6 / k);
        let pts: Vec<(usize, &Bar)> = bars
            .iter()
            .filter(|b| &b.series == s)
            .map(|b| {
                (
                    cats.iter().position(|c| *c == b.category).expect("listed"),
                    b,
                )
            })
            .collect();
        chart
            .draw_series(pts.iter().map(|(ci, b)| {
                Rectangle::new(
                    [(off(*ci) - 0.25 / k, y0), (off(*ci) + 0.25 / k, b.ms.0)],
                    c.mix(0.75).filled(),
                )
            }))
            .map_err(err)?
            .label(s.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled()));
        chart
            .draw_series(pts.iter().map(|(ci, b)| {
                PathElement::new(
                    vec![(off(*ci), b.ms.1), (off(*ci), b.ms.2)],
                    BLACK.stroke_width(2),
                )
            }))
            .map_err(err)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    // Category names, rotated, under their bars (plotters' own labels would need a segmented axis).
    let left = 70 + 12;
    let width = f64::from(SIZE.0 - left - 12);
    for (ci, c) in cats.iter().enumerate() {
        let x = left as f64 + (ci as f64 + 0.5) / n * width;
        let style =
            TextStyle::from(("sans-serif", 14).into_font()).transform(FontTransform::Rotate90);
        lower
            .draw(&Text::new(c.clone(), (x as i32 - 7, 6), style))
            .map_err(err)?;
    }
    Ok(())
}

/// How a configuration of the error figure walks the BVH: its marker.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Walk {
    /// The full stack (or a stack of fixed size that may overflow): a filled circle.
    Stack,
    /// A short stack of `n` entries with a restart trail (`bound`: `n` is the BVH's bound).
    ShortStack {
        /// `n` is the BVH's exact bound.
        bound: bool,
        /// The ring's entries.
        n: u32,
    },
    /// The threaded stackless walk.
    Stackless,
    /// A CPU peer (a filled circle, its own colour).
    Peer,
}

impl Walk {
    /// The legend text of the marker.
    pub fn label(self) -> String {
        match self {
            Walk::Stack => "stack".into(),
            Walk::ShortStack { bound: true, .. } => "short-stack, N = bound".into(),
            Walk::ShortStack { n, .. } => format!("short-stack, N = {n}"),
            Walk::Stackless => "stackless".into(),
            Walk::Peer => "peer".into(),
        }
    }
}

/// One configuration of the error figure.
#[derive(Clone, Debug, PartialEq)]
pub struct ErrorPoint {
    /// Group (approach and backend, or `peer NAME`), for the colour.
    pub group: String,
    /// The traversal, for the marker.
    pub walk: Walk,
    /// Median run time per frame, ms.
    pub ms: f64,
    /// Mismatch fraction against the reference.
    pub mismatch: f64,
}

/// The points of the error figure: every row of a render table that ran and was compared, on a backend
/// that measures time (the SIMT model's rows are left out: its time is the model's own, not a frame's).
/// A table without a `traversal` column (an older one) holds stack rows.
pub fn error_points(t: &Table) -> Result<Vec<ErrorPoint>> {
    for c in [
        "approach",
        "peer",
        "backend",
        "render_ms_median",
        "reference_mismatch_fraction",
        "status",
    ] {
        t.column(c)?;
    }
    Ok(t.rows
        .iter()
        .filter(|r| t.get(r, "status") == "ok" && t.get(r, "backend") != "simt")
        .filter_map(|r| {
            let (group, walk) = match t.get(r, "peer") {
                "" => {
                    let walk = match t.get(r, "traversal") {
                        "" | "stack" => Walk::Stack,
                        "short-stack" => Walk::ShortStack {
                            bound: t.get(r, "stack_size") == t.get(r, "stack_bound"),
                            n: t.get(r, "stack_size").parse().ok()?,
                        },
                        "stackless" => Walk::Stackless,
                        _ => return None,
                    };
                    let group = format!("{} ({})", t.get(r, "approach"), t.get(r, "backend"));
                    (group, walk)
                }
                p => (format!("peer {p}"), Walk::Peer),
            };
            Some(ErrorPoint {
                group,
                walk,
                ms: num(t.get(r, "render_ms_median"))?,
                mismatch: num(t.get(r, "reference_mismatch_fraction"))?,
            })
        })
        .collect())
}

/// The points of the robustness sweep: as [`error_points`], one colour per scene and executor (each point
/// one `--robust` choice).
pub fn robust_points(t: &Table) -> Result<Vec<ErrorPoint>> {
    t.column("scene")?;
    let mut points = Vec::new();
    for r in t
        .rows
        .iter()
        .filter(|r| t.get(r, "status") == "ok" && t.get(r, "backend") != "simt")
    {
        let (Some(ms), Some(mismatch)) = (
            num(t.get(r, "render_ms_median")),
            num(t.get(r, "reference_mismatch_fraction")),
        ) else {
            continue;
        };
        let scene = t.get(r, "scene");
        let scene = scene.strip_prefix("builtin:").unwrap_or(scene);
        points.push(ErrorPoint {
            group: format!(
                "{} {}x{} ({})",
                scene.split(':').next().unwrap_or(scene),
                t.get(r, "width"),
                t.get(r, "height"),
                t.get(r, "backend")
            ),
            walk: Walk::Stack,
            ms,
            mismatch,
        });
    }
    Ok(points)
}

/// The marker shapes of the short stack's sizes, in the order of the sizes, then `bound`.
const SHORT_STACK_SHAPES: usize = 5;

/// Marker `k` (0 a filled circle, 1-5 the short stack's sizes, 6 the stackless walk) as pixel offsets: a
/// filled polygon and two strokes (any of them empty).
type Shape = (Vec<(i32, i32)>, Vec<(i32, i32)>, Vec<(i32, i32)>);

fn shape_of(k: usize) -> Shape {
    let ring = |r: f64, n: usize| -> Vec<(i32, i32)> {
        (0..=n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                ((r * a.cos()).round() as i32, (r * a.sin()).round() as i32)
            })
            .collect()
    };
    match k {
        0 => (ring(4.5, 16), vec![], vec![]),
        1 => (vec![(0, -6), (6, 5), (-6, 5)], vec![], vec![]),
        2 => (vec![(-4, -4), (4, -4), (4, 4), (-4, 4)], vec![], vec![]),
        3 => (vec![(0, -6), (6, 0), (0, 6), (-6, 0)], vec![], vec![]),
        4 => (vec![], vec![(-5, -5), (5, 5)], vec![(-5, 5), (5, -5)]),
        5 => (vec![], ring(6.0, 20), vec![]),
        _ => (vec![], vec![(-7, 0), (7, 0)], vec![(0, -7), (0, 7)]),
    }
}

/// The element of marker `k` at `at` in colour `c`.
macro_rules! marker {
    ($at:expr, $k:expr, $c:expr) => {{
        let (fill, a, b) = shape_of($k);
        EmptyElement::at($at)
            + Polygon::new(fill, $c.filled())
            + PathElement::new(a, $c.stroke_width(2))
            + PathElement::new(b, $c.stroke_width(2))
    }};
}

fn draw_errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[ErrorPoint],
    title: &str,
    colours: &[String],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    let (x0, x1) = log_range(points.iter().map(|p| p.ms), 1.5);
    let ymax = points
        .iter()
        .map(|p| p.mismatch * 100.0)
        .fold(0.0, f64::max)
        .max(0.1)
        * 1.1;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((x0..x1).log_scale(), -ymax * 0.03..ymax)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("render time per frame, ms (median)")
        .y_desc("pixels whose triangle differs from the f64 reference, %")
        .label_style(("sans-serif", 14))
        .x_label_formatter(&|v| format!("{v}"))
        .draw()
        .map_err(err)?;
    let mut groups: Vec<String> = Vec::new();
    for p in points {
        if !groups.contains(&p.group) {
            groups.push(p.group.clone());
        }
    }
    // The short stack's sizes, increasing, `bound` last: each its own shape.
    let mut short: Vec<Walk> = points
        .iter()
        .map(|p| p.walk)
        .filter(|w| matches!(w, Walk::ShortStack { .. }))
        .collect();
    short.sort_unstable();
    short.dedup();
    let shape = |w: Walk| match w {
        Walk::ShortStack { .. } => {
            1 + short.iter().position(|s| *s == w).unwrap_or(0) % SHORT_STACK_SHAPES
        }
        Walk::Stackless => 1 + SHORT_STACK_SHAPES,
        Walk::Stack | Walk::Peer => 0,
    };
    for g in &groups {
        let c = colour(colours.iter().position(|x| x == g).unwrap_or(0));
        let mine: Vec<&ErrorPoint> = points.iter().filter(|p| &p.group == g).collect();
        for k in 0..=SHORT_STACK_SHAPES + 1 {
            chart
                .draw_series(
                    mine.iter()
                        .filter(|p| shape(p.walk) == k)
                        .map(|p| marker!((p.ms, p.mismatch * 100.0), k, c)),
                )
                .map_err(err)?;
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(err)?
            .label(g.clone())
            .legend(move |(x, y)| Circle::new((x + 6, y), 4, c.filled()));
    }
    // The traversals' markers, in black.
    let mut walks: Vec<Walk> = points.iter().map(|p| p.walk).collect();
    walks.sort_unstable();
    walks.dedup();
    if walks.iter().any(|w| !matches!(w, Walk::Stack | Walk::Peer)) {
        for w in walks.into_iter().filter(|w| *w != Walk::Peer) {
            let k = shape(w);
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(err)?
                .label(w.label())
                .legend(move |(x, y)| marker!((x + 6, y), k, BLACK));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    Ok(())
}

/// Draws every figure whose CSV exists in `data` (`compile.csv`, `render.csv`) into `out`, and writes
/// `tables.md` there ([`write_tables`]); returns the files written. `budget_ms` places the over-budget crosses.
pub fn plot_all(data: &Path, out: &Path, budget_ms: f64) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let compile = data.join("compile.csv");
    let render = data.join("render.csv");
    let simt = data.join("simt.csv");
    if !compile.exists() && !render.exists() && !simt.exists() {
        bail!(
            "{}: none of compile.csv, render.csv and simt.csv is there",
            data.display()
        );
    }
    if compile.exists() {
        let t = Table::read(&compile)?;
        for (stage, name, title, y) in [
            (
                "total",
                "compile_total_vs_n",
                "full compile time (lower + simplify + SPIR-V + WGSL) vs stack size",
                "ms (median)",
            ),
            (
                "simplify",
                "compile_simplify_vs_n",
                "simplifier time vs stack size",
                "ms (median)",
            ),
        ] {
            let series = compile_series(&t, stage, budget_ms)?;
            written.extend(both(
                out,
                name,
                Figure::Lines {
                    title,
                    series: &series,
                    y_label: y,
                },
            )?);
        }
    }
    if render.exists() {
        let t = Table::read(&render)?;
        let (title, bars) = render_bars(&t)?;
        let title = format!("run time per approach and backend at --stack auto ({title})");
        written.extend(both(
            out,
            "render_time",
            Figure::Bars {
                title: &title,
                bars: &bars,
            },
        )?);
        // The render sweep's points; beside them, the traversal study's (another image size: its own
        // panel), with a marker per traversal and N.
        let mut panels = vec![(
            format!(
                "error against run time, one point per configuration ({})",
                render_size(&t)
            ),
            error_points(&t)?,
        )];
        let traversal = data.join("traversal.csv");
        if traversal.exists() {
            let t = Table::read(&traversal)?;
            panels.push((
                format!(
                    "traversals: stack, short stack per N, stackless ({}, traversal.csv)",
                    render_size(&t)
                ),
                error_points(&t)?,
            ));
        }
        let robust = data.join("robust.csv");
        if robust.exists() {
            let t = Table::read(&robust)?;
            panels.push((
                "each --robust choice per scene and executor (robust.csv)".to_string(),
                robust_points(&t)?,
            ));
        }
        written.extend(both(
            out,
            "error_vs_time",
            Figure::Errors { panels: &panels },
        )?);
    }
    if simt.exists() {
        let t = Table::read(&simt)?;
        for (column, name, title, y) in [
            (
                "simt_ms_rtx3070_laptop",
                "simt_ms_rtx3070_laptop_vs_n",
                "SIMT model: modelled frame time on an RTX 3070 Laptop GPU vs stack size",
                "modelled ms per frame",
            ),
            (
                "simt_ms_h100_sxm",
                "simt_ms_h100_sxm_vs_n",
                "SIMT model: modelled frame time on an H100 SXM vs stack size",
                "modelled ms per frame",
            ),
            (
                "simt_sectors_total",
                "simt_sectors_vs_n",
                "SIMT model: 32-byte sectors per ray vs stack size",
                "sectors per ray",
            ),
        ] {
            let series = simt_series(&t, column)?;
            written.extend(both(
                out,
                name,
                Figure::Lines {
                    title,
                    series: &series,
                    y_label: y,
                },
            )?);
        }
    }
    written.push(write_tables(data, out)?);
    Ok(written)
}

/// The image sizes of a render table's rows that ran, `WxH` (comma-separated if several).
fn render_size(t: &Table) -> String {
    let mut sizes: Vec<String> = Vec::new();
    for r in t.rows.iter().filter(|r| t.get(r, "status") == "ok") {
        let s = format!("{}x{}", t.get(r, "width"), t.get(r, "height"));
        if !sizes.contains(&s) {
            sizes.push(s);
        }
    }
    sizes.join(", ")
}

/// Writes `out/tables.md`: the Markdown tables of every CSV in `data` that [`crate::tables`] knows
/// (`compile*.csv` at N = 10 and 64, `render*.csv` in full).
pub fn write_tables(data: &Path, out: &Path) -> Result<PathBuf> {
    let mut names: Vec<PathBuf> = std::fs::read_dir(data)
        .with_context(|| format!("cannot list `{}`", data.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    names.sort();
    let mut md =
        String::from("<!-- generated by `lalo bench plot` from the CSV files; do not edit -->\n");
    for path in names {
        let name = path
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let t = Table::read(&path)?;
        let body = if name.starts_with("compile") {
            crate::tables::compile_markdown(&t, &[10, 64])?
        } else if name.starts_with("render") {
            crate::tables::render_markdown(&t)?
        } else if name.starts_with("simt") {
            crate::tables::simt_markdown(&t)?
        } else {
            continue;
        };
        md.push_str(&format!("\n### `{name}.csv`\n\n{body}"));
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let path = out.join("tables.md");
    std::fs::write(&path, md).with_context(|| format!("cannot write `{}`", path.display()))?;
    Ok(path)
}
