//! The `lalo bench` subcommands: `compile`, `render`, `plot`, and the hidden `cell` that runs one compile
//! cell in a child process; [`args`] holds the flags and value parsers of lalo's commands, which the render
//! commands share with `lalo bench render`.

/// The flags lalo's commands share, which `bench render` takes too.
pub use lalo_cli as args;

use crate::compile_time::{
    self as compile, CellResult, CellSpec, CompileConfig, KernelSource, Lowering, Worker,
};
use crate::render::{self, Pick, RayKind, RayOrder, RenderSweep, Robust, Row, StackElement};
use anyhow::{bail, Result};
use args::{parse_robust, parse_stack, BuilderArg, Choice, FlagParser, SharedArgs, TraversalArg};
use indicatif::{ProgressBar, ProgressStyle};
use lalo_auto::CostTarget;
use lalo_raytrace::pipeline::{Backend, StackSize};
use std::path::PathBuf;
use std::time::Duration;

/// `lalo bench` subcommands.
#[derive(clap::Subcommand, Clone, Debug)]
pub enum BenchCommand {
    /// Time lowering, simplify and both emissions per approach, variant and stack size.
    Compile(CompileArgs),
    /// Time renders and measure their error against the f64 reference, with CPU peers.
    Render(RenderArgs),
    /// Time a kernel per lowering, size N and backend on the same inputs, checked against the interpreter.
    Run(crate::run::RunArgs),
    /// What NVIDIA's ptxas does with each lowering: registers, spills and SASS by kind per lowering x N x sm.
    Ptx(PtxArgs),
    /// Measure the cost table of `--approach auto` on the probe kernels: ns per vector read and write per
    /// lowering, length and index pattern, on native and lavapipe.
    Costs(crate::costs::CostsArgs),
    /// What `--approach auto` chooses per kernel, N and cost target, with every candidate's cost.
    Auto(crate::auto::AutoArgs),
    /// Draw the figures (SVG and PNG) from the CSV files.
    Plot(PlotArgs),
    /// Run one compile cell and print its stage events as JSON lines (used by `compile`).
    #[command(hide = true)]
    Cell(CellArgs),
    /// Run one simplifier cell and print its runs as JSON lines (used by `compile --simplifier`).
    #[command(hide = true)]
    ModelCell(ModelCellArgs),
}

/// Arguments of the hidden `lalo bench model-cell`.
#[derive(clap::Args, Clone, Debug)]
pub struct ModelCellArgs {
    /// The kernel, as for `compile`.
    #[arg(long)]
    pub kernel: String,
    /// `index` or `node`.
    #[arg(long)]
    pub element: String,
    /// The simplifier.
    #[arg(long)]
    pub simplifier: String,
    /// The stack size.
    #[arg(long)]
    pub stack: u32,
    /// Timed runs after the warm-up.
    #[arg(long)]
    pub runs: u32,
}

/// Arguments of `lalo bench compile`.
#[derive(clap::Args, Clone, Debug)]
pub struct CompileArgs {
    /// `raytrace` (the BVH traversal kernel) or a .lalo file whose `vec_fill<L>` lengths become N.
    #[arg(long, default_value = "raytrace")]
    pub kernel: String,
    /// Stack sizes N, increasing.
    #[arg(long, default_value = "1,2,4,8,10,12,16,24,32,48,64")]
    pub stack: String,
    /// Lowerings: `all`, an approach (all its variants) or APPROACH/VARIANT, comma-separated.
    #[arg(long, default_value = "all")]
    pub approach: String,
    /// Seconds per run of a cell before it is stopped as over budget.
    #[arg(long, default_value_t = 10.0)]
    pub budget_s: f64,
    /// Timed runs per cell after one warm-up.
    #[arg(long, default_value_t = 5)]
    pub runs: u32,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Run cells in threads of this process instead of child processes (an over-budget cell keeps running).
    #[arg(long)]
    pub in_process: bool,
    /// Time only the simplifier on acc-bvh's nested-tuple stack: `all`, or names among lalo, accelerate,
    /// accelerate-no-sharing, accelerate-no-split, accelerate-batched, accelerate-cached-uses,
    /// accelerate-cse.
    #[arg(long)]
    pub simplifier: Option<String>,
    /// With `--simplifier`: what the stack holds, `index` (lalo's kernel) or `node` (whole 9-scalar node
    /// records, as acc-bvh; `--kernel raytrace` only).
    #[arg(long)]
    pub stack_element: Option<String>,
}

/// Arguments of `lalo bench ptx`.
#[derive(clap::Args, Clone, Debug)]
pub struct PtxArgs {
    /// Kernels: `raytrace` (the BVH traversal kernel, compiled `unchecked` as `lalo render` does),
    /// `raytrace-records` (the same with `--stack-element node`: eight vectors of node words),
    /// `raytrace-wide` (the walk of the 4-wide BVH, `--bvh-width 4`: three vectors),
    /// `raytrace-node` (its stack of 9-scalar node records on acc-bvh's nested-tuple pile) or .lalo files whose
    /// `vec_fill<L>` lengths become N (compiled `restrict`), comma-separated.
    #[arg(long, default_value = "raytrace", value_delimiter = ',')]
    pub kernel: Vec<String>,
    /// Stack sizes N.
    #[arg(long, default_value = "1,2,4,8,10,12,16,24,32,48,64")]
    pub stack: String,
    /// Lowerings: `all`, an approach (all its variants) or APPROACH/VARIANT, comma-separated.
    #[arg(long, default_value = "all")]
    pub approach: String,
    /// Architectures, as N of sm_N, comma-separated (86: the seed's RTX 3070M; 90: H100).
    #[arg(long, default_value = "86,90", value_delimiter = ',')]
    pub sm: Vec<u32>,
    /// Who writes the PTX, comma-separated: `lalo` (its PTX printer) and `llvm` (its LLVM IR printer, then
    /// Debian's `opt-16 -O3` and `llc-16` for NVPTX, the seed's path).
    #[arg(long, default_value = "lalo", value_delimiter = ',')]
    pub ptx_from: Vec<String>,
    /// For `--ptx-from lalo`: where the vecs longer than four go, comma-separated: `local` (a `.local` array,
    /// lalo's decision) and `registers` (one register per element).
    #[arg(long, default_value = "local", value_delimiter = ',',
          value_parser = FlagParser::new(parse_arrays))]
    pub arrays: Vec<lalo_backends::ptx::ArrayStorage>,
    /// ptxas register limits per thread (`--maxrregcount`), comma-separated; `none` for ptxas's own choice.
    #[arg(long, default_value = "none", value_delimiter = ',',
          value_parser = FlagParser::new(parse_maxrregcount))]
    pub maxrregcount: Vec<Option<u32>>,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// `local` or `registers`.
fn parse_arrays(s: &str) -> Result<lalo_backends::ptx::ArrayStorage> {
    match s {
        "local" => Ok(lalo_backends::ptx::ArrayStorage::Local),
        "registers" => Ok(lalo_backends::ptx::ArrayStorage::Registers),
        other => bail!("unknown array storage `{other}` (local, registers)"),
    }
}

/// `none` or a register limit from 16 to 255.
fn parse_maxrregcount(s: &str) -> Result<Option<u32>> {
    match s {
        "none" => Ok(None),
        n => match n.parse::<u32>() {
            Ok(v) if (16..=255).contains(&v) => Ok(Some(v)),
            _ => bail!("`{n}` is not `none` or a register count from 16 to 255"),
        },
    }
}

/// Arguments of `lalo bench render`: lists of what `lalo render` takes one of, each configuration a row.
#[derive(clap::Args, Clone, Debug)]
pub struct RenderArgs {
    /// Scenes: `builtin:NAME` or .obj/.ply files (repeatable). The stress scenes `builtin:far-sheet`,
    /// `builtin:tiny-on-ground` and `builtin:ortho-cube` bring their own views and take `:KEY=VALUE`
    /// parameters (e.g. `builtin:far-sheet:offset=1e5`).
    #[arg(long = "scene", default_value = "builtin:study")]
    pub scenes: Vec<String>,
    /// Stack sizes: `auto` (the BVH's exact bound) and sizes N, comma-separated.
    #[arg(long, default_value = "auto", value_delimiter = ',',
          value_parser = FlagParser::new(parse_stack))]
    pub stack: Vec<StackSize>,
    /// Traversals, comma-separated: stack, short-stack (a ring of each --stack size with a restart
    /// trail), stackless (run once: it has no stack).
    #[arg(long, default_value = "stack", value_delimiter = ',',
          value_parser = Choice::<TraversalArg>::new("traversal"))]
    pub traversal: Vec<TraversalArg>,
    /// Lowerings: `all`, an approach, APPROACH/VARIANT or `auto` (the one `--approach auto` chooses, a
    /// row per `--target`), comma-separated.
    #[arg(long, default_value = "all", value_parser = FlagParser::new(parse_lowerings))]
    pub approach: Lowerings,
    /// The cost targets `auto` chooses for, comma-separated: native, lavapipe, sm_86, sm_90 (default:
    /// each backend's own).
    #[arg(long, value_delimiter = ',', value_parser = FlagParser::new(CostTarget::parse))]
    pub target: Vec<CostTarget>,
    /// Backends: the targets of `lalo targets`, comma-separated.
    #[arg(long, default_value = "wgsl,spv", value_delimiter = ',',
          value_parser = FlagParser::new(parse_backend))]
    pub backend: Vec<Backend>,
    /// Add the CPU peers (bvh, obvhs BVH2 and CWBVH, lalo's f64 reference).
    #[arg(long)]
    pub peers: bool,
    /// Write each kernel row's heatmaps into DIR, as `lalo render --shade` draws them: nodes visited,
    /// restarts (a short stack) and the mismatch overlay against the f64 reference, named after the row.
    #[arg(long, value_name = "DIR")]
    pub heatmaps: Option<std::path::PathBuf>,
    /// BVH builders: median, sah, obvhs (its PLOC tree), comma-separated.
    #[arg(long, default_value = "median", value_delimiter = ',',
          value_parser = Choice::<BuilderArg>::new("BVH builder"))]
    pub builder: Vec<BuilderArg>,
    /// Timed runs per configuration after one warm-up.
    #[arg(long, default_value = "5", value_parser = FlagParser::new(args::parse_repeat))]
    pub repeat: u32,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Robustness choices to sweep, `;`-separated (quote them), each a configuration of its own, as
    /// `lalo render --robust` takes one: `auto`, `full`, `minimal`, a comma-separated feature list (exactly
    /// those features), or `full-LIST` (every feature but those listed). Features: safe-inverse, ize,
    /// watertight, rebase, exact-edges, plane-distance. E.g. `auto;full;minimal;full-plane-distance`.
    #[arg(long, default_value = "auto", value_delimiter = ';',
          value_parser = FlagParser::new(parse_robust))]
    pub robust: Vec<Robust>,
    /// What stack entries hold, comma-separated: index, node (a whole node record; `stack` traversal only).
    #[arg(long, default_value = "index", value_delimiter = ',',
          value_parser = FlagParser::new(args::parse_stack_element))]
    pub stack_element: Vec<StackElement>,
    /// BVH widths the kernel walks, comma-separated: 2, 4 (the BVH collapsed 4-wide; stack traversal with
    /// index entries only).
    #[arg(long, default_value = "2", value_delimiter = ',',
          value_parser = FlagParser::new(args::parse_bvh_width))]
    pub bvh_width: Vec<u32>,
    /// Ray kinds to sweep, `;`-separated, as `lalo render --rays` takes one: primary, ao[:samples=K,
    /// radius=R], diffuse, shadow[:light=X,Y,Z]. E.g. `primary;ao:samples=4;diffuse;shadow`.
    #[arg(long, default_value = "primary", value_delimiter = ';',
          value_parser = FlagParser::new(RayKind::parse))]
    pub rays: Vec<RayKind>,
    /// Ray orders to sweep, comma-separated: coherent, shuffled.
    #[arg(long, default_value = "coherent", value_delimiter = ',',
          value_parser = FlagParser::new(args::parse_ray_order))]
    pub ray_order: Vec<RayOrder>,
    /// Refuse a scene that loses more than this fraction of its triangles as degenerate (1 never
    /// refuses), as `lalo render` takes it.
    #[arg(long, default_value_t = lalo_raytrace::scene::MAX_DROPPED_FRACTION,
          value_parser = FlagParser::new(args::parse_fraction))]
    pub max_dropped: f64,
    /// Image size, BVH leaves, adapter and GPU timeout, as `lalo render` takes them.
    #[command(flatten)]
    pub shared: SharedArgs,
}

/// `lalo bench render --approach`: the lowerings of the list, in order (`None`: `auto`).
#[derive(Clone, Debug)]
pub struct Lowerings(pub Vec<Option<Lowering>>);

fn parse_lowerings(s: &str) -> Result<Lowerings> {
    let mut out = Vec::new();
    for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        if item == "auto" {
            out.push(None);
        } else {
            out.extend(compile::parse_lowerings(item)?.into_iter().map(Some));
        }
    }
    if out.is_empty() {
        bail!("--approach: give at least one approach");
    }
    let mut distinct = Vec::new();
    for l in out {
        if !distinct.contains(&l) {
            distinct.push(l);
        }
    }
    Ok(Lowerings(distinct))
}

/// One backend of `lalo bench render --backend`: a target (the f64 reference is the peer `lalo-ref`).
fn parse_backend(s: &str) -> Result<Backend> {
    let mut one = render::parse_backends(s)?;
    Ok(one.remove(0))
}

/// Arguments of `lalo bench plot`.
#[derive(clap::Args, Clone, Debug)]
pub struct PlotArgs {
    /// Folder with compile.csv, render.csv (traversal.csv, robust.csv) and/or simt.csv.
    #[arg(long, default_value = "paper/render/data")]
    pub data: PathBuf,
    /// Folder for the figures.
    #[arg(long, default_value = "paper/render/figures")]
    pub out: PathBuf,
    /// The compile budget the CSV was made with, seconds (where over-budget cells are drawn).
    #[arg(long, default_value_t = 10.0)]
    pub budget_s: f64,
}

/// Arguments of the hidden `lalo bench cell`.
#[derive(clap::Args, Clone, Debug)]
pub struct CellArgs {
    /// The kernel, as for `compile`.
    #[arg(long)]
    pub kernel: String,
    /// The approach.
    #[arg(long)]
    pub approach: String,
    /// The variant, `-` for none.
    #[arg(long, default_value = "-")]
    pub variant: String,
    /// The stack size.
    #[arg(long)]
    pub stack: u32,
    /// Timed runs after the warm-up.
    #[arg(long)]
    pub runs: u32,
}

/// Runs a `lalo bench` subcommand; compile cells are started as `current_exe CELL_PREFIX... cell ...`.
pub fn run(cmd: &BenchCommand, cell_prefix: &[&str]) -> Result<()> {
    match cmd {
        BenchCommand::Compile(a) => run_compile(a, cell_prefix),
        BenchCommand::Render(a) => run_render(a),
        BenchCommand::Run(a) => crate::run::run_main(a),
        BenchCommand::Ptx(a) => run_ptx(a),
        BenchCommand::Costs(a) => crate::costs::run(a),
        BenchCommand::Auto(a) => crate::auto::run(a),
        BenchCommand::Plot(a) => {
            let written = crate::plot::plot_all(&a.data, &a.out, a.budget_s * 1e3)?;
            for p in written {
                println!("wrote {}", p.display());
            }
            Ok(())
        }
        BenchCommand::ModelCell(a) => {
            crate::accelerate::cell_main(&a.kernel, &a.element, &a.simplifier, a.stack, a.runs)
        }
        BenchCommand::Cell(a) => compile::cell_main(&CellSpec {
            kernel: KernelSource::parse(&a.kernel),
            lowering: compile::find_lowering(&a.approach, &a.variant)?,
            stack: a.stack,
            runs: a.runs,
        }),
    }
}

fn seconds(what: &str, s: f64) -> Result<Duration> {
    if !(s > 0.0 && s.is_finite() && s < 1e6) {
        bail!("{what}: `{s}` is not a positive number of seconds");
    }
    Ok(Duration::from_secs_f64(s))
}

fn bar(len: u64) -> ProgressBar {
    let pb = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template("{bar:30} {pos}/{len} {elapsed_precise} {msg}")
    {
        pb.set_style(style);
    }
    pb
}

fn run_compile(a: &CompileArgs, cell_prefix: &[&str]) -> Result<()> {
    if a.simplifier.is_some() || a.stack_element.is_some() {
        return crate::accelerate::run_sweep(a, cell_prefix);
    }
    let mut stacks = compile::parse_stacks(&a.stack)?;
    stacks.sort_unstable();
    stacks.dedup();
    let cfg = CompileConfig {
        kernel: KernelSource::parse(&a.kernel),
        lowerings: compile::parse_lowerings(&a.approach)?,
        stacks,
        budget: seconds("--budget-s", a.budget_s)?,
        runs: a.runs,
        worker: if a.in_process {
            Worker::Thread
        } else {
            Worker::current_exe(cell_prefix)?
        },
    };
    // Fail early on a kernel that cannot be built, rather than once per cell.
    cfg.kernel.build(cfg.stacks[0])?;
    let pb = bar((cfg.lowerings.len() * cfg.stacks.len()) as u64);
    let results = compile::sweep(&cfg, &mut |r: &CellResult| {
        pb.inc(1);
        pb.set_message(format!("{} N={}: {}", r.lowering, r.stack, r.status.name()));
    });
    pb.finish_and_clear();
    let results = results?;
    print!("{}", compile::format_results(&results));
    if let Some(path) = &a.csv {
        compile::table(&cfg.kernel, &results).write(path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn run_ptx(a: &PtxArgs) -> Result<()> {
    let cfg = crate::ptx::PtxSweep {
        kernels: a
            .kernel
            .iter()
            .map(|k| crate::ptx::PtxKernel::parse(k))
            .collect(),
        lowerings: compile::parse_lowerings(&a.approach)?,
        stacks: compile::parse_stacks(&a.stack)?,
        producers: crate::ptx::Producer::all(
            &distinct(&a.ptx_from)
                .iter()
                .map(String::as_str)
                .collect::<Vec<_>>(),
            &distinct(&a.arrays),
        )?,
        sms: distinct(&a.sm),
        maxrregcounts: distinct(&a.maxrregcount),
    };
    // Fail early on a missing tool or a kernel that cannot be built, rather than once per cell.
    lalo_backends::ptx::find_ptxas()?;
    lalo_backends::ptx::find_nvdisasm()?;
    if cfg.producers.contains(&crate::ptx::Producer::Llvm) {
        lalo_backends::llvm::find_tools()?;
    }
    for k in &cfg.kernels {
        k.build(cfg.stacks[0])?;
    }
    let pb = bar(cfg.rows() as u64);
    let rows = crate::ptx::sweep(&cfg, &|r| {
        pb.inc(1);
        pb.suspend(|| println!("{}", crate::ptx::format_row(r)));
    });
    pb.finish_and_clear();
    let rows = rows?;
    let failed = rows.iter().filter(|r| crate::ptx::failed(r)).count();
    if let Some(path) = &a.csv {
        crate::ptx::table(&rows).write(path)?;
        println!("wrote {}", path.display());
    }
    if failed > 0 {
        bail!(
            "ptxas or nvdisasm failed on {failed} of {} cells: see the error column",
            rows.len()
        );
    }
    Ok(())
}

struct RenderProgress {
    pb: ProgressBar,
}

impl render::Progress for RenderProgress {
    fn step(&mut self, what: &str) {
        self.pb.set_message(what.to_string());
        self.pb.tick();
    }

    fn row(&mut self, r: &Row) {
        let what = if r.peer.is_empty() {
            format!(
                "{} {} {}{} {} N={} --robust {} {}",
                r.scene,
                r.bvh_builder,
                r.approach,
                if r.variant.is_empty() {
                    String::new()
                } else {
                    format!("/{}", r.variant)
                },
                r.traversal,
                r.stack_size.unwrap_or(0),
                r.robust_choice,
                r.backend
            )
        } else {
            format!("{} peer {}", r.scene, r.peer)
        };
        let line = match (&r.time, r.status.as_str()) {
            (Some(t), "ok") => format!(
                "{what}: {:.1} ms ({:.1}..{:.1}), {:.3} Mrays/s, mismatch {:.4}%, overflow {}",
                t.median,
                t.min,
                t.max,
                r.mrays_per_s.unwrap_or(0.0),
                r.reference_mismatch_fraction.unwrap_or(0.0) * 100.0,
                r.overflow_pixels.map_or("-".into(), |o| o.to_string())
            ),
            _ => format!("{what}: error: {}", r.error),
        };
        self.pb.suspend(|| println!("{line}"));
    }
}

/// The sweep's lowerings: `auto` once per target (once, for each backend's own, without one).
fn picks(list: &Lowerings, targets: &[CostTarget]) -> Result<Vec<Pick>> {
    if !targets.is_empty() && !list.0.contains(&None) {
        bail!("--target: it is the cost target of `--approach auto`; add auto to --approach");
    }
    Ok(list
        .0
        .iter()
        .flat_map(|l| match l {
            Some(l) => vec![Pick::Named(*l)],
            None if targets.is_empty() => vec![Pick::Auto(None)],
            None => targets.iter().map(|&t| Pick::Auto(Some(t))).collect(),
        })
        .collect())
}

fn run_render(a: &RenderArgs) -> Result<()> {
    let cfg = RenderSweep {
        scenes: a.scenes.clone(),
        size: a.shared.size,
        stacks: a.stack.clone(),
        traversals: a.traversal.iter().map(|t| t.0).collect(),
        lowerings: picks(&a.approach, &a.target)?,
        backends: distinct(&a.backend),
        builders: distinct(&a.builder)
            .iter()
            .map(|b| b.name().to_string())
            .collect(),
        leaf: a.shared.leaf,
        peers: a.peers,
        repeat: a.repeat,
        timeout: a.shared.timeout,
        adapter: a.shared.adapter.clone(),
        robust: distinct(&a.robust),
        stack_elements: distinct(&a.stack_element),
        bvh_widths: distinct(&a.bvh_width),
        rays: a.rays.clone(),
        ray_orders: a.ray_order.clone(),
        load: lalo_raytrace::LoadOptions {
            max_dropped_fraction: a.max_dropped,
        },
        heatmaps: a.heatmaps.clone(),
    };
    let pb = ProgressBar::new_spinner();
    pb.enable_steady_tick(Duration::from_millis(200));
    let mut progress = RenderProgress { pb };
    let rows = render::sweep(&cfg, &mut progress);
    progress.pb.finish_and_clear();
    let rows = rows?;
    if let Some(path) = &a.csv {
        render::table(&rows).write(path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// `items` in order, each once.
fn distinct<T: Clone + PartialEq>(items: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::new();
    for i in items {
        if !out.contains(i) {
            out.push(i.clone());
        }
    }
    out
}
