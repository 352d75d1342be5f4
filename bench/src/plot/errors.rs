//! The error-against-run-time figure's points and panels: one point per configuration, its colour the
//! group (lowering and executor, or the peer), its marker the traversal where a panel has several, else the
//! executor (the Vulkan adapter, the native backend, the SIMT model per GPU profile).

use super::{colour, log_range, num};
use crate::csv::Table;
use crate::schema::simt_ms_column;
use anyhow::{anyhow, Result};
use lalo_backends::simt::model::PROFILES;
use plotters::coord::Shift;
use plotters::prelude::*;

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

/// Where a configuration of the error figure ran: its marker in a panel of one traversal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Executor {
    /// A Vulkan adapter (WGSL, SPIR-V) or the interpreter, or a CPU peer: a filled circle.
    Measured,
    /// lalo's native backend (Cranelift): a hollow square.
    Native,
    /// The SIMT model on the profile `PROFILES[i]`, at its modelled ms: a hollow diamond or triangle.
    Simt(usize),
}

impl Executor {
    /// The legend text of the marker.
    pub fn label(self) -> String {
        match self {
            Executor::Measured => "Vulkan adapter or peer (measured)".into(),
            Executor::Native => "native, Cranelift (measured)".into(),
            Executor::Simt(i) => format!(
                "SIMT model, {} (modelled)",
                PROFILES.get(i).map_or("?", |p| super::short_name(p.name))
            ),
        }
    }

    /// Its marker (after the traversals' markers; see [`shape_of`]).
    fn shape(self) -> usize {
        match self {
            Executor::Measured => 0,
            Executor::Native => SHORT_STACK_SHAPES + 2,
            Executor::Simt(i) => SHORT_STACK_SHAPES + 3 + i % 2,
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
    /// The executor, for the marker of a panel with one traversal.
    pub executor: Executor,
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
            let executor = match t.get(r, "backend") {
                "native" => Executor::Native,
                _ => Executor::Measured,
            };
            Some(ErrorPoint {
                group,
                walk,
                executor,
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
            executor: Executor::Measured,
            ms,
            mismatch,
        });
    }
    Ok(points)
}

/// The points of the render study's panel: [`error_points`], then the SIMT model's rows, one point per
/// GPU profile at its modelled ms (`simt_ms_KEY`), in the colour of the lowering on `simt`.
pub fn render_points(t: &Table) -> Result<Vec<ErrorPoint>> {
    let mut points = error_points(t)?;
    for r in t
        .rows
        .iter()
        .filter(|r| t.get(r, "status") == "ok" && t.get(r, "backend") == "simt")
    {
        let Some(mismatch) = num(t.get(r, "reference_mismatch_fraction")) else {
            continue;
        };
        for (i, p) in PROFILES.iter().enumerate() {
            if let Some(ms) = num(t.get(r, &simt_ms_column(p.key))) {
                points.push(ErrorPoint {
                    group: format!("{} (simt)", t.get(r, "approach")),
                    walk: Walk::Stack,
                    executor: Executor::Simt(i),
                    ms,
                    mismatch,
                });
            }
        }
    }
    Ok(points)
}

/// The marker shapes of the short stack's sizes, in the order of the sizes, then `bound`.
const SHORT_STACK_SHAPES: usize = 5;

/// The last marker of [`shape_of`].
const MARKERS: usize = SHORT_STACK_SHAPES + 4;

/// Marker `k` (0 a filled circle, 1-5 the short stack's sizes, 6 the stackless walk, 7 the native backend,
/// 8 and 9 the SIMT model's two profiles) as pixel offsets: a filled polygon and two strokes (any of them
/// empty).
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
        6 => (vec![], vec![(-7, 0), (7, 0)], vec![(0, -7), (0, 7)]),
        7 => (
            vec![],
            vec![(-5, -5), (5, -5), (5, 5), (-5, 5), (-5, -5)],
            vec![],
        ),
        8 => (
            vec![],
            vec![(0, -7), (7, 0), (0, 7), (-7, 0), (0, -7)],
            vec![],
        ),
        _ => (vec![], vec![(0, -7), (7, 5), (-7, 5), (0, -7)], vec![]),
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

pub(super) fn draw_errors<DB: DrawingBackend>(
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
    // A panel of several traversals marks the traversal; a panel of one marks the executor.
    let by_walk = points
        .iter()
        .any(|p| !matches!(p.walk, Walk::Stack | Walk::Peer));
    let marker_of = |p: &ErrorPoint| {
        if by_walk {
            shape(p.walk)
        } else {
            p.executor.shape()
        }
    };
    for g in &groups {
        let c = colour(colours.iter().position(|x| x == g).unwrap_or(0));
        let mine: Vec<&ErrorPoint> = points.iter().filter(|p| &p.group == g).collect();
        for k in 0..=MARKERS {
            chart
                .draw_series(
                    mine.iter()
                        .filter(|p| marker_of(p) == k)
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
    let mut executors: Vec<Executor> = points.iter().map(|p| p.executor).collect();
    executors.sort_unstable();
    executors.dedup();
    let legend: Vec<(String, usize)> = if by_walk {
        walks
            .into_iter()
            .filter(|w| *w != Walk::Peer)
            .map(|w| (w.label(), shape(w)))
            .collect()
    } else if executors.iter().any(|e| *e != Executor::Measured) {
        executors.iter().map(|e| (e.label(), e.shape())).collect()
    } else {
        Vec::new()
    };
    for (label, k) in legend {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| marker!((x + 6, y), k, BLACK));
    }
    super::legend(&mut chart, SeriesLabelPosition::UpperRight, 13)?;
    Ok(())
}
