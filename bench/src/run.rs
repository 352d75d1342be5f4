//! `lalo bench run`: what each lowering costs at run time, per size `N` and backend.
//!
//! A *cell* is one lowering at one `N` on one backend. The kernel is built as for `lalo bench compile`
//! ([`KernelSource::build`]), lowered (`lower-locals` and `simplify`) and run on inputs that depend only on
//! the seed and the grid, so every cell of a sweep sees the same inputs: the kernel's random inputs
//! (`lalo run --random-inputs`), with each input that declares a length scaled by the grid's size over the
//! kernel's default grid. One untimed run, then `repeat` timed ones, medians with min-max: GPU dispatch time
//! (timestamps where the adapter has them) for `wgsl` and `spv`, wall time over the grid for `interp`. Every
//! cell's outputs are compared with the interpreter's on the unlowered kernel: bit for bit (any NaN for any
//! NaN), or within [`INEXACT_ULPS`] for f32 outputs of a kernel with an f32 `div`, `sqrt` or `fma`.

use crate::compile_time::{KernelSource, Lowering};
use crate::csv::{self, Table};
use crate::stats::Summary;
use anyhow::{anyhow, bail, Context, Result};
use lalo_auto::table::CostTable;
use lalo_auto::CostTarget;
use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_ir::{BoundsPolicy, Kernel, Module, Scalar};
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_targets::{PrepareOptions, RunOptions as TargetRunOptions, Target, TargetRun};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// ULPs allowed on f32 outputs of a kernel with an f32 `div`, `sqrt` or `fma` (docs/ir.md).
pub const INEXACT_ULPS: u64 = 4;

/// The columns of the run CSV, in order.
pub const COLUMNS: &[&str] = &[
    "kernel",
    "approach",
    "variant",
    "stack",
    "backend",
    "adapter",
    "grid_w",
    "grid_h",
    "median_ms",
    "min_ms",
    "max_ms",
    "runs",
    "timing",
    "matches_reference",
    "status",
    "error",
    "chosen_by",
];

/// Parses `--backend`: a comma-separated list of target names (`lalo targets`).
pub fn parse_backends(list: &str) -> Result<Vec<&'static dyn Target>> {
    let mut out: Vec<&'static dyn Target> = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let t = lalo_targets::find(item).map_err(|e| anyhow!("--backend: {e}"))?;
        if !out.iter().any(|o| o.info().name == t.info().name) {
            out.push(t);
        }
    }
    if out.is_empty() {
        bail!(
            "--backend: give at least one of {}",
            lalo_targets::names().join(", ")
        );
    }
    Ok(out)
}

/// A run sweep.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// The kernel.
    pub kernel: KernelSource,
    /// The lowerings, in order.
    pub lowerings: Vec<Lowering>,
    /// The sizes `N`.
    pub stacks: Vec<u32>,
    /// The targets.
    pub backends: Vec<&'static dyn Target>,
    /// Timed runs per cell after one warm-up.
    pub repeat: u32,
    /// The grid; `None` for the kernel's default grid.
    pub grid: Option<(u32, u32)>,
    /// Seed of the inputs.
    pub seed: u64,
    /// Adapter name substring (`None`: `LALO_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
    /// Longest wait for one GPU submission.
    pub timeout: Duration,
    /// Whether each backend also gets a row of the lowering `--approach auto` chooses for its cost target
    /// (the built-in cost table's choice, or the SIMT model's on the sweep's inputs).
    pub auto: bool,
    /// Whether each backend also gets a row of `--approach tune`'s choice, timed by tune itself.
    pub tune: bool,
}

/// One measured cell.
#[derive(Clone, Debug, PartialEq)]
pub struct RunRow {
    /// The lowering.
    pub lowering: Lowering,
    /// The size `N`.
    pub stack: u32,
    /// The target's name.
    pub backend: &'static str,
    /// What ran it: the adapter with its driver, or the CPU with its threads (once it ran).
    pub adapter: Option<String>,
    /// The grid it ran over.
    pub grid: (u32, u32),
    /// Median and range of the timed runs; `None` when the cell failed.
    pub time: Option<Summary>,
    /// `timestamp`, `host` (GPU) or `wall` (interpreter).
    pub timing: String,
    /// Whether the outputs equal the reference's; `None` when the cell failed.
    pub matches: Option<bool>,
    /// Empty, or why the cell failed or which output differs.
    pub error: String,
    /// `auto:TARGET` where `--approach auto` chose the lowering for that cost target, else empty.
    pub chosen_by: String,
}

impl RunRow {
    /// A row not yet run: no adapter, time or verdict.
    fn pending(
        lowering: Lowering,
        stack: u32,
        b: &'static dyn Target,
        grid: (u32, u32),
        chosen_by: String,
    ) -> RunRow {
        RunRow {
            lowering,
            stack,
            backend: b.info().name,
            adapter: None,
            grid,
            time: None,
            timing: String::new(),
            matches: None,
            error: String::new(),
            chosen_by,
        }
    }

    /// `ok`, `mismatch` or `error`.
    pub fn status(&self) -> &'static str {
        match self.matches {
            Some(true) => "ok",
            Some(false) => "mismatch",
            None => "error",
        }
    }
}

/// The inputs of every cell at `grid`: the kernel's random inputs for `seed`, each input with a declared
/// length scaled by the number of invocations over the default grid's.
pub fn sweep_inputs(k: &Kernel, seed: u64, grid: (u32, u32)) -> Inputs {
    let default = k.grid.default.unwrap_or(grid);
    let (inv, def) = (
        u64::from(grid.0) * u64::from(grid.1),
        (u64::from(default.0) * u64::from(default.1)).max(1),
    );
    let mut k = k.clone();
    for input in &mut k.inputs {
        if let Some(len) = input.default_len {
            let scaled = (u64::from(len) * inv).div_ceil(def).max(1);
            input.default_len = Some(u32::try_from(scaled).unwrap_or(u32::MAX));
        }
    }
    random_inputs(&k, seed, grid)
}

/// Whether `k` has an f32 `div`, `sqrt` or `fma`, which a GPU need not round correctly.
pub fn is_inexact(k: &Kernel) -> bool {
    let Ok(info) = lalo_ir::verify::verify_kernel(k, &Default::default()) else {
        return false;
    };
    k.exprs.iter().any(|(id, e)| {
        matches!(e, lalo_ir::Expr::Prim { op, .. }
            if matches!(op, lalo_ir::PrimOp::Div | lalo_ir::PrimOp::Sqrt | lalo_ir::PrimOp::Fma)
                && info.get(id) == Some(&lalo_ir::Type::F32))
    })
}

/// Compares outputs with the reference's; the error names the first difference.
pub fn compare(
    k: &Kernel,
    got: &[BufferData],
    want: &[BufferData],
    ulps: u64,
) -> Result<(), String> {
    if got.len() != want.len() {
        return Err(format!(
            "{} outputs, the reference has {}",
            got.len(),
            want.len()
        ));
    }
    let key = |w: u32| -> i64 {
        if w & 0x8000_0000 != 0 {
            -i64::from(w & 0x7fff_ffff)
        } else {
            i64::from(w)
        }
    };
    for ((g, w), o) in got.iter().zip(want).zip(&k.outputs) {
        if g.words.len() != w.words.len() {
            return Err(format!(
                "output `{}` has {} elements, the reference {}",
                o.name,
                g.len(),
                w.len()
            ));
        }
        let same = |a: u32, b: u32| {
            let nan = |x: u32| f32::from_bits(x).is_nan();
            a == b
                || (w.elem == Scalar::F32
                    && ((nan(a) && nan(b))
                        || (!nan(a) && !nan(b) && key(a).abs_diff(key(b)) <= ulps)))
        };
        if let Some(i) = (0..w.words.len()).find(|&i| !same(g.words[i], w.words[i])) {
            return Err(format!(
                "output `{}` differs at element {i}: {:?}, the reference {:?}",
                o.name,
                g.get(i),
                w.get(i)
            ));
        }
    }
    Ok(())
}

fn lower(k: &Kernel, l: Lowering) -> Result<Kernel> {
    let m = Module {
        kernels: vec![k.clone()],
    };
    let (m, _) = run_pipeline(
        &l.pipeline(BoundsPolicy::Restrict),
        m,
        &RunOptions::default(),
        &mut |_| {},
    )
    .map_err(|e| anyhow!("{l}: {e}"))?;
    Ok(m.kernels.into_iter().next().expect("one kernel"))
}

/// Runs the sweep, calling `progress` after each cell.
pub fn sweep(cfg: &RunConfig, progress: &mut dyn FnMut(&RunRow)) -> Result<Vec<RunRow>> {
    if cfg.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let mut rows = Vec::new();
    for &n in &cfg.stacks {
        let source = cfg.kernel.build(n)?;
        let grid = cfg.grid.or(source.grid.default).unwrap_or((64, 1));
        let inputs = sweep_inputs(&source, cfg.seed, grid);
        let reference = run_kernel(&source, &inputs, &InterpOptions::default())
            .map_err(|e| anyhow!("N = {n}: the interpreter on the unlowered kernel: {e}"))?;
        let ulps = if is_inexact(&source) { INEXACT_ULPS } else { 0 };
        let mut cells: Vec<(Lowering, &'static dyn Target, Result<Kernel>, String)> = Vec::new();
        for &l in &cfg.lowerings {
            let lowered = lower(&source, l);
            for &b in &cfg.backends {
                let lowered = lowered.as_ref().map_err(|e| anyhow!("{e}")).cloned();
                cells.push((l, b, lowered, String::new()));
            }
        }
        if cfg.auto {
            for &b in &cfg.backends {
                let (l, lowered, by) = auto_cell(&source, b.info().name, &inputs);
                cells.push((l, b, lowered, by));
            }
        }
        for (l, b, lowered, chosen_by) in cells {
            {
                let mut row = RunRow::pending(l, n, b, grid, chosen_by);
                let measured = lowered.and_then(|k| {
                    let run = run_one(&k, b, &inputs, cfg)?;
                    Ok((k, run))
                });
                match measured {
                    Ok((k, run)) => {
                        let outputs = run.outputs;
                        row.adapter = Some(run.device);
                        row.time = Some(Summary {
                            median: run.time_ms.median,
                            min: run.time_ms.min,
                            max: run.time_ms.max,
                            runs: run.runs as usize,
                        });
                        row.timing = run.timing.to_string();
                        match compare(&k, &outputs, &reference, ulps) {
                            Ok(()) => row.matches = Some(true),
                            Err(e) => {
                                row.matches = Some(false);
                                row.error = e;
                            }
                        }
                    }
                    Err(e) => row.error = format!("{e:#}").lines().next().unwrap_or("").to_string(),
                }
                progress(&row);
                rows.push(row);
            }
        }
        if cfg.tune {
            for &b in &cfg.backends {
                let row = tune_row(&source, b, n, grid, &inputs, cfg);
                progress(&row);
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// The row of `--approach tune` on `b`: every lowering measured (warm-up + at least
/// [`MIN_TUNE_RUNS`](lalo_auto::plan::MIN_TUNE_RUNS) runs) and checked against the interpreter, the
/// fastest median kept; its time is tune's own measurement of it.
fn tune_row(
    source: &Kernel,
    b: &'static dyn Target,
    n: u32,
    grid: (u32, u32),
    inputs: &Inputs,
    cfg: &RunConfig,
) -> RunRow {
    let mut row = RunRow::pending(Lowering::VectorLocals, n, b, grid, "tune".into());
    let prepare = PrepareOptions {
        adapter: cfg.adapter.clone(),
        ..PrepareOptions::default()
    };
    let runs = TargetRunOptions {
        warmup: 1,
        repeats: cfg.repeat.max(lalo_auto::plan::MIN_TUNE_RUNS),
        timeout: cfg.timeout,
    };
    let tuned = lalo_auto::plan::tune(source, b, &prepare, inputs, &runs).and_then(|(d, entry)| {
        let (Some(chosen), Some(entry)) = (d.chosen, entry) else {
            bail!("tune: {}", d.reason);
        };
        let name = chosen.to_string();
        let ms = entry
            .candidates
            .iter()
            .find(|c| c.lowering == name)
            .and_then(|c| c.ms)
            .context("tune kept no time for its choice")?;
        Ok((chosen, ms, entry))
    });
    match tuned {
        Ok((chosen, (median, min, max), entry)) => {
            row.lowering = chosen;
            row.adapter = Some(entry.device);
            row.time = Some(Summary {
                median,
                min,
                max,
                runs: entry.runs as usize,
            });
            row.timing = "tune".into();
            // tune keeps only candidates whose outputs equal the interpreter's.
            row.matches = Some(true);
        }
        Err(e) => row.error = format!("{e:#}").lines().next().unwrap_or("").to_string(),
    }
    row
}

/// The lowering `--approach auto` chooses for `source` on `backend`'s cost target, the kernel it lowers
/// to (an error where auto cannot choose) and the row's `chosen_by`.
fn auto_cell(
    source: &Kernel,
    backend: &str,
    inputs: &Inputs,
) -> (Lowering, Result<Kernel>, String) {
    let Some(target) = CostTarget::for_backend(backend) else {
        let why = anyhow!("--approach auto: the {backend} backend implies no cost target");
        return (Lowering::VectorLocals, Err(why), "auto".into());
    };
    let by = format!("auto:{target}");
    let table = CostTable::builtin();
    match lalo_auto::choose(source, target, &table, inputs, BoundsPolicy::Restrict) {
        Ok(d) => match d.chosen {
            Some(l) => (l, lower(source, l), by),
            None => (
                Lowering::VectorLocals,
                Err(anyhow!("auto: {}", d.reason)),
                by,
            ),
        },
        Err(e) => (Lowering::VectorLocals, Err(e), by),
    }
}

/// Prepares `k` for target `t` and runs it: one warm-up, then `cfg.repeat` timed runs.
fn run_one(k: &Kernel, t: &dyn Target, inputs: &Inputs, cfg: &RunConfig) -> Result<TargetRun> {
    let prepare = PrepareOptions {
        adapter: cfg.adapter.clone(),
        ..PrepareOptions::default()
    };
    let prepared = t
        .prepare(k, &prepare)
        .map_err(|e| anyhow!("{}: {e}", t.info().name))?;
    let opts = TargetRunOptions {
        warmup: 1,
        repeats: cfg.repeat,
        timeout: cfg.timeout,
    };
    prepared
        .run(inputs, &opts)
        .map_err(|e| anyhow!("{}: {e}", t.info().name))
}

/// The CSV table of a sweep, in [`COLUMNS`] order.
pub fn table(kernel: &KernelSource, rows: &[RunRow]) -> Table {
    let mut t = Table::new(COLUMNS);
    for r in rows {
        // An auto row that chose nothing names no lowering.
        let (approach, variant) = if !r.chosen_by.is_empty() && r.time.is_none() {
            ("auto", "-")
        } else {
            (r.lowering.family(), r.lowering.variant().unwrap_or("-"))
        };
        t.push(vec![
            kernel.name(),
            approach.to_string(),
            variant.to_string(),
            r.stack.to_string(),
            r.backend.to_string(),
            r.adapter.clone().unwrap_or_default(),
            r.grid.0.to_string(),
            r.grid.1.to_string(),
            csv::float(r.time.map(|s| s.median)),
            csv::float(r.time.map(|s| s.min)),
            csv::float(r.time.map(|s| s.max)),
            r.time.map_or(0, |s| s.runs).to_string(),
            r.timing.clone(),
            r.matches.map_or(String::new(), |m| m.to_string()),
            r.status().to_string(),
            r.error.clone(),
            r.chosen_by.clone(),
        ]);
    }
    t
}

/// A readable table of a sweep: one line per cell.
pub fn format_rows(rows: &[RunRow]) -> String {
    let mut out = format!(
        "{:<26} {:>4} {:>6} {:>24}  status\n",
        "lowering", "N", "backend", "ms median (min-max)"
    );
    for r in rows {
        let t = r.time.map_or("-".into(), |s| {
            format!("{:.3} ({:.3}-{:.3})", s.median, s.min, s.max)
        });
        out.push_str(&format!(
            "{:<26} {:>4} {:>6} {:>24}  {}{}\n",
            if r.chosen_by.is_empty() {
                r.lowering.to_string()
            } else {
                format!("{} ({})", r.lowering, r.chosen_by)
            },
            r.stack,
            r.backend,
            t,
            r.status(),
            if r.error.is_empty() {
                String::new()
            } else {
                format!(": {}", r.error)
            }
        ));
    }
    out
}

type Point = (String, String, f64, f64);

/// The run figure's data: (backend, lowering, N, median ms) points and the axes' ranges.
struct RunFigure<'a> {
    kernel: &'a str,
    backends: &'a [String],
    lowerings: &'a [String],
    points: &'a [Point],
    xs: (f64, f64),
    ys: (f64, f64),
}

const RUN_COLOURS: [plotters::style::RGBColor; 6] = [
    plotters::style::RGBColor(31, 119, 180),
    plotters::style::RGBColor(255, 127, 14),
    plotters::style::RGBColor(44, 160, 44),
    plotters::style::RGBColor(214, 39, 40),
    plotters::style::RGBColor(148, 103, 189),
    plotters::style::RGBColor(140, 86, 75),
];

impl RunFigure<'_> {
    fn draw<DB: plotters::prelude::DrawingBackend>(
        &self,
        root: plotters::prelude::DrawingArea<DB, plotters::coord::Shift>,
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        use plotters::prelude::*;
        root.fill(&WHITE).map_err(|e| anyhow!("{e:?}"))?;
        let panels = root.split_evenly((1, self.backends.len()));
        for (panel, b) in panels.iter().zip(self.backends) {
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{}: run time on {b}", self.kernel),
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(
                    (self.xs.0..self.xs.1).log_scale(),
                    (self.ys.0..self.ys.1).log_scale(),
                )
                .map_err(|e| anyhow!("{e:?}"))?;
            chart
                .configure_mesh()
                .x_desc("N")
                .y_desc("median ms")
                .draw()
                .map_err(|e| anyhow!("{e:?}"))?;
            for (i, l) in self.lowerings.iter().enumerate() {
                let mut line: Vec<(f64, f64)> = self
                    .points
                    .iter()
                    .filter(|p| &p.0 == b && &p.1 == l)
                    .map(|p| (p.2, p.3))
                    .collect();
                line.sort_by(|a, b| a.0.total_cmp(&b.0));
                let c = RUN_COLOURS[i % RUN_COLOURS.len()];
                chart
                    .draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))
                    .map_err(|e| anyhow!("{e:?}"))?
                    .label(l.clone())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 16, y)], c.stroke_width(2))
                    });
                chart
                    .draw_series(line.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(|e| anyhow!("{e:?}"))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperLeft)
                .draw()
                .map_err(|e| anyhow!("{e:?}"))?;
        }
        root.present().map_err(|e| anyhow!("{e:?}"))?;
        Ok(())
    }
}

const FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Draws `NAME.svg` and `NAME.png` under `out` from a run CSV: median time against `N` (both axes
/// logarithmic), one panel per backend, one line per lowering; returns the paths.
pub fn plot(t: &Table, out: &Path, name: &str) -> Result<Vec<PathBuf>> {
    use plotters::prelude::*;
    for c in [
        "approach",
        "variant",
        "stack",
        "backend",
        "median_ms",
        "kernel",
    ] {
        t.column(c)?;
    }
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow!("the shipped font DejaVuSans.ttf does not load"))?;
    let mut backends: Vec<String> = Vec::new();
    let mut lowerings: Vec<String> = Vec::new();
    let mut points: Vec<Point> = Vec::new();
    for row in &t.rows {
        let b = t.get(row, "backend").to_string();
        let l = match t.get(row, "variant") {
            // The rows auto chose are a line of their own.
            _ if !t.get(row, "chosen_by").is_empty() => "auto".to_string(),
            "-" | "" => t.get(row, "approach").to_string(),
            v => format!("{}/{v}", t.get(row, "approach")),
        };
        if !backends.contains(&b) {
            backends.push(b.clone());
        }
        if !lowerings.contains(&l) {
            lowerings.push(l.clone());
        }
        let (Ok(n), Ok(ms)) = (
            t.get(row, "stack").parse::<f64>(),
            t.get(row, "median_ms").parse::<f64>(),
        ) else {
            continue;
        };
        if ms > 0.0 {
            points.push((b, l, n, ms));
        }
    }
    if points.is_empty() {
        bail!("no measured cell to draw");
    }
    let kernel = t
        .rows
        .first()
        .map_or("", |r| t.get(r, "kernel"))
        .to_string();
    let range = |f: &dyn Fn(&Point) -> f64| {
        let lo = points.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = points.iter().map(f).fold(0.0, f64::max);
        (lo / 1.3, hi * 1.3)
    };
    let (xs, ys) = (range(&|p| p.2), range(&|p| p.3));
    std::fs::create_dir_all(out).with_context(|| format!("cannot create `{}`", out.display()))?;
    let size = (480 * backends.len() as u32 + 40, 520);
    let fig = RunFigure {
        kernel: &kernel,
        backends: &backends,
        lowerings: &lowerings,
        points: &points,
        xs,
        ys,
    };
    let svg = out.join(format!("{name}.svg"));
    let png = out.join(format!("{name}.png"));
    fig.draw(SVGBackend::new(&svg, size).into_drawing_area())?;
    fig.draw(BitMapBackend::new(&png, size).into_drawing_area())?;
    Ok(vec![svg, png])
}

/// Arguments of `lalo bench run`.
#[derive(clap::Args, Clone, Debug)]
pub struct RunArgs {
    /// A .lalo file sized as for `compile` (its `vec_fill<L>` and literals `Lu` become N), or `raytrace`.
    #[arg(long)]
    pub kernel: String,
    /// Sizes N.
    #[arg(long, default_value = "4,16,64")]
    pub stack: String,
    /// Lowerings: `all`, an approach (all its variants), APPROACH/VARIANT, `auto` (a row per backend of
    /// the lowering `--approach auto` chooses for it) or `tune` (a row per backend of tune's choice, timed
    /// by tune), comma-separated.
    #[arg(long, default_value = "all")]
    pub approach: String,
    /// Targets (`lalo targets`), comma-separated: e.g. interp, wgsl, spv, native, simt.
    #[arg(long, default_value = "wgsl,spv")]
    pub backend: String,
    /// Timed runs per cell after one warm-up.
    #[arg(long, default_value_t = 5)]
    pub repeat: u32,
    /// The grid, W or WxH (default: the kernel's); inputs with a declared length grow with it.
    #[arg(long)]
    pub grid: Option<String>,
    /// Seed of the random inputs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Adapter name substring (default: `LALO_ADAPTER`, else the best adapter).
    #[arg(long)]
    pub adapter: Option<String>,
    /// Longest wait for one GPU submission, seconds.
    #[arg(long, default_value_t = 120.0)]
    pub timeout_s: f64,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Draw the figure (NAME.svg and NAME.png) into this folder, named `run_<kernel>`.
    #[arg(long)]
    pub figure: Option<PathBuf>,
}

/// Parses `W` or `WxH`.
pub fn parse_grid(s: &str) -> Result<(u32, u32)> {
    let parsed = match s.split_once(['x', 'X']) {
        Some((w, h)) => w.trim().parse().ok().zip(h.trim().parse().ok()),
        None => s.trim().parse().ok().map(|w| (w, 1)),
    };
    match parsed {
        Some((w, h)) if w > 0 && h > 0 && u64::from(w) * u64::from(h) <= 1 << 26 => Ok((w, h)),
        _ => bail!(
            "--grid `{s}`: expected W or WxH with positive sides and at most 2^26 invocations"
        ),
    }
}

/// Runs `lalo bench run`.
pub fn run_main(a: &RunArgs) -> Result<()> {
    if !(a.timeout_s > 0.0 && a.timeout_s.is_finite()) {
        bail!(
            "--timeout-s: `{}` is not a positive number of seconds",
            a.timeout_s
        );
    }
    let items: Vec<&str> = a.approach.split(',').map(str::trim).collect();
    let (auto, tune) = (items.contains(&"auto"), items.contains(&"tune"));
    let named: Vec<&str> = items
        .into_iter()
        .filter(|&i| i != "auto" && i != "tune")
        .collect();
    let named = if (auto || tune) && named.iter().all(|i| i.is_empty()) {
        Vec::new()
    } else {
        crate::compile_time::parse_lowerings(&named.join(","))?
    };
    let cfg = RunConfig {
        kernel: KernelSource::parse(&a.kernel),
        lowerings: named,
        stacks: crate::compile_time::parse_stacks(&a.stack)?,
        backends: parse_backends(&a.backend)?,
        auto,
        tune,
        repeat: a.repeat,
        grid: a.grid.as_deref().map(parse_grid).transpose()?,
        seed: a.seed,
        adapter: a.adapter.clone(),
        timeout: Duration::from_secs_f64(a.timeout_s),
    };
    let rows = sweep(&cfg, &mut |r| {
        let t = r.time.map_or("-".into(), |s| format!("{:.3} ms", s.median));
        eprintln!(
            "{} N={} {}: {t} {}",
            r.lowering,
            r.stack,
            r.backend,
            r.status()
        );
    })?;
    print!("{}", format_rows(&rows));
    let t = table(&cfg.kernel, &rows);
    if let Some(path) = &a.csv {
        t.write(path)?;
        println!("wrote {}", path.display());
    }
    if let Some(dir) = &a.figure {
        for p in plot(&t, dir, &format!("run_{}", cfg.kernel.name()))? {
            println!("wrote {}", p.display());
        }
    }
    let bad = rows.iter().filter(|r| r.matches == Some(false)).count();
    if bad > 0 {
        bail!("{bad} cell(s) differ from the reference (see the status column)");
    }
    Ok(())
}
