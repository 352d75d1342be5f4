//! The figures of the studies in `paper/`, drawn with plotters from the benchmark CSV files, each as SVG and PNG.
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
//!   point per `--robust` choice, one colour per scene and executor. The first panel marks the executor
//!   (the adapter, the native backend, the SIMT model at its modelled ms per GPU profile); the traversal
//!   panel leaves the SIMT model's rows out.
//! - `simt_ms_KEY_vs_n` per profile (`rtx3070_laptop`, `h100_sxm`) and `simt_sectors_vs_n`, from `simt.csv` (a
//!   render sweep on the SIMT model): modelled frame time per GPU profile and sectors per ray against the
//!   stack size `N`, one line per lowering.
//!
//! - `ptx_registers_vs_n_smNN` and `ptx_local_vs_n_smNN` per architecture, from `ptx.csv` (`lalo bench ptx`):
//!   ptxas's registers per thread and the local-memory instructions (`LDL` + `STL`) of the SASS against the
//!   stack size `N`, one line per lowering, for the traversal kernel with the storage lalo decided; and
//!   `ptx_storage_registers_smNN`, `ptx_storage_memory_smNN`: its vector-locals stack stored as each
//!   producer decides (lalo, every element in registers, LLVM), one line per decider, registers and the
//!   stack's memory instructions (`LDL` + `STL` + generic `LD` + `ST`).
//!
//! - `regret_TARGET` per cost target, from `regret.csv` (paper/auto/table.py): each case's time under
//!   `--approach auto`'s choice and under the best constant policy over the fastest lowering's.
//!
//! Text is drawn with DejaVu Sans, shipped in `bench/fonts/` (no system fonts are needed).

use crate::csv::Table;
use crate::schema::simt_ms_column;
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::simt::model::PROFILES;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Once;

mod errors;
mod ptx;
mod rays;
mod regret;

use errors::draw_errors;
pub use errors::{error_points, render_points, robust_points, ErrorPoint, Executor, Walk};
pub use ptx::{ptx_series, storage_series};
pub use regret::regret_bars;

const FONT: &[u8] = include_bytes!("../../fonts/DejaVuSans.ttf");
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
        y_label: &'a str,
    },
    /// Lines over a logarithmic N axis and a linear y axis from zero (counts that may be zero).
    CountLines {
        title: &'a str,
        series: &'a [Series],
        y_label: &'a str,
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
            Figure::Bars {
                title,
                bars,
                y_label,
            } => draw_bars(root, title, bars, y_label),
            Figure::CountLines {
                title,
                series,
                y_label,
            } => ptx::draw_count_lines(root, title, series, y_label),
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

/// [`both`] for a line figure.
fn lines(
    out: &Path,
    name: &str,
    title: &str,
    series: &[Series],
    y_label: &str,
) -> Result<Vec<PathBuf>> {
    let fig = Figure::Lines {
        title,
        series,
        y_label,
    };
    both(out, name, fig)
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
    Ok(series_per_lowering(
        t,
        |r| t.get(r, "backend") == "simt" && t.get(r, "status") == "ok",
        "stack_size",
        |r| num(t.get(r, column)),
    ))
}

/// One series per lowering (`approach/variant`) of the rows `keep` accepts: `y` of each row against its
/// column `x`, in increasing `x`.
fn series_per_lowering(
    t: &Table,
    keep: impl Fn(&[String]) -> bool,
    x: &str,
    y: impl Fn(&[String]) -> Option<f64>,
) -> Vec<Series> {
    let label = |row: &[String]| match t.get(row, "variant") {
        "-" | "" => t.get(row, "approach").to_string(),
        v => format!("{}/{v}", t.get(row, "approach")),
    };
    series_by(t, keep, label, x, y)
}

/// One series per `label` of the rows `keep` accepts, in order of first appearance: `y` of each row against
/// its column `x`, in increasing `x`.
fn series_by(
    t: &Table,
    keep: impl Fn(&[String]) -> bool,
    label: impl Fn(&[String]) -> String,
    x: &str,
    y: impl Fn(&[String]) -> Option<f64>,
) -> Vec<Series> {
    let mut out: Vec<Series> = Vec::new();
    for row in t.rows.iter().filter(|r| keep(r)) {
        let label = label(row);
        let (Some(n), Some(v)) = (num(t.get(row, x)), y(row)) else {
            continue;
        };
        match out.iter_mut().find(|s| s.label == label) {
            Some(s) => s.points.push((n, v)),
            None => out.push(Series {
                label,
                points: vec![(n, v)],
                over: Vec::new(),
            }),
        }
    }
    for s in &mut out {
        s.points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    out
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
    draw_series(&mut chart, series)?;
    legend(&mut chart, SeriesLabelPosition::UpperLeft, 14)?;
    Ok(())
}

/// Draws each series as a line with dots (crosses for points over budget), in its colour, with a legend
/// entry.
fn draw_series<'a, DB, CT>(chart: &mut ChartContext<'a, DB, CT>, series: &[Series]) -> Result<()>
where
    DB: DrawingBackend + 'a,
    CT: plotters::coord::CoordTranslate<From = (f64, f64)>,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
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
    y_label: &str,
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
        .y_desc(y_label)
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
    legend(&mut chart, SeriesLabelPosition::UpperLeft, 14)?;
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

/// Draws every figure whose CSV exists in `data` (`compile.csv`, `render.csv` with `traversal.csv` and
/// `robust.csv`, `simt.csv`, `ptx.csv`, the rays study's `rays_native.csv` and `rays_simt.csv`) into `out`;
/// returns the files written. `budget_ms` places the over-budget
/// crosses.
pub fn plot_all(data: &Path, out: &Path, budget_ms: f64) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let compile = data.join("compile.csv");
    let render = data.join("render.csv");
    let simt = data.join("simt.csv");
    let ptx_csv = data.join("ptx.csv");
    let rays_csv = ["rays_native.csv", "rays_simt.csv"].map(|f| data.join(f));
    if !compile.exists()
        && !render.exists()
        && !simt.exists()
        && !ptx_csv.exists()
        && !rays_csv.iter().any(|p| p.exists())
        && !data.join("regret.csv").exists()
    {
        bail!(
            "{}: none of compile.csv, render.csv, simt.csv, ptx.csv, rays_native.csv, rays_simt.csv and \
             regret.csv is there",
            data.display()
        );
    }
    written.extend(rays::figures(data, out)?);
    written.extend(regret::figures(data, out)?);
    if ptx_csv.exists() {
        written.extend(ptx::figures(&Table::read(&ptx_csv)?, out)?);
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
            written.extend(lines(out, name, title, &series, y)?);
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
                y_label: "render time per frame, ms (median, min-max)",
            },
        )?);
        // The render sweep's points; beside them, the traversal study's (another image size: its own
        // panel), with a marker per traversal and N.
        let mut panels = vec![(
            format!(
                "error against run time, one point per configuration ({})",
                render_size(&t)
            ),
            render_points(&t)?,
        )];
        panels.extend(optional_panel(
            &data.join("traversal.csv"),
            error_points,
            |t| {
                format!(
                    "traversals: stack, short stack per N, stackless ({}, traversal.csv)",
                    render_size(t)
                )
            },
        )?);
        panels.extend(optional_panel(
            &data.join("robust.csv"),
            robust_points,
            |_| "each --robust choice per scene and executor (robust.csv)".to_string(),
        )?);
        written.extend(both(
            out,
            "error_vs_time",
            Figure::Errors { panels: &panels },
        )?);
    }
    if simt.exists() {
        let t = Table::read(&simt)?;
        // A figure of modelled frame time per GPU profile, then one of sectors per ray.
        let mut figures: Vec<(String, String, String, &str)> = PROFILES
            .iter()
            .map(|p| {
                let column = simt_ms_column(p.key);
                let title = format!(
                    "SIMT model: modelled frame time on {} vs stack size",
                    short_name(p.name)
                );
                let name = format!("{column}_vs_n");
                (column, name, title, "modelled ms per frame")
            })
            .collect();
        figures.push((
            "simt_sectors_total".into(),
            "simt_sectors_vs_n".into(),
            "SIMT model: 32-byte sectors per ray vs stack size".into(),
            "sectors per ray",
        ));
        for (column, name, title, y) in &figures {
            let series = simt_series(&t, column)?;
            written.extend(lines(out, name, title, &series, y)?);
        }
    }
    Ok(written)
}

/// A GPU profile's name without its parenthesis (`H100 SXM5 (GH100, 132 SMs)` is `H100 SXM5`).
pub(crate) fn short_name(name: &str) -> &str {
    name.split(" (").next().unwrap_or(name)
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

/// Draws the series' legend boxed at `position`, in `font_size`-pixel type.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_size: u32,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", font_size))
        .draw()
        .map_err(|e| anyhow!("drawing: {e:?}"))
}

/// The error panel of the CSV at `path`, when there is one: its title and its points.
fn optional_panel(
    path: &Path,
    points: fn(&Table) -> Result<Vec<ErrorPoint>>,
    title: impl Fn(&Table) -> String,
) -> Result<Option<(String, Vec<ErrorPoint>)>> {
    if !path.exists() {
        return Ok(None);
    }
    let t = Table::read(path)?;
    Ok(Some((title(&t), points(&t)?)))
}
