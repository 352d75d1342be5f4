//! `lalo render`: load a scene, build a BVH, render it on a backend and write a PNG and a JSON report.
//!
//! The work is [`lalo_raytrace::pipeline`], shared with `lalo bench`; the flags it shares with `lalo view`
//! are [`SceneArgs`], which converts them into a [`RenderConfig`]. This module adds the render's own flags,
//! shows progress on a terminal, writes the outputs and prints the [`Summary`].

mod shade;
mod summary;

use anyhow::{bail, Context, Result};
use lalo_cli::{
    parse_repeat, BoundsArg, Choice, FlagParser, SceneArgs, ShadeArg, SimtRegistersArg,
};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RobustChoice, Robustness};
use lalo_raytrace::robust::Feature;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;
pub use summary::Summary;

/// Arguments of `lalo render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The scene and kernel, as `lalo view` takes them.
    #[command(flatten)]
    scene: SceneArgs,
    /// The PNG to write.
    #[arg(long, default_value = "render.png")]
    out: PathBuf,
    /// Where to write the JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// What the PNG shows: `normal` (the shaded image); a heatmap (viridis, the legend and the range below
    /// the image) of a per-pixel counter: the instrumented kernel's `nodes` (nodes visited), `triangles`
    /// (triangles tested) or `restarts` (short-stack restarts), `stack` (the deepest stack the f64
    /// reference's walk reached) or `simt-efficiency` (the active-lane percentage of the pixel's warp under
    /// the SIMT model, `--backend simt`); or `mismatch`: the image with the pixels whose triangle differs
    /// from the f64 reference's marked (blue: a tie along an edge the two triangles share, red: another
    /// mismatch, magenta: a hole). Of the camera's rays; `stack` and `mismatch` imply `--reference`.
    #[arg(long, default_value = "normal", value_parser = Choice::<ShadeArg>::new("shade"))]
    shade: ShadeArg,
    /// Timed runs; GPU backends make one untimed warm-up run first.
    #[arg(long, default_value = "1", value_parser = FlagParser::new(parse_repeat))]
    repeat: u32,
    /// Compare with the f64 reference renderer (mismatching ids, holes, depth RMSE, PSNR).
    #[arg(long)]
    reference: bool,
    /// Bounds policy of stack accesses: unchecked (default: the kernel guards every access), restrict or
    /// read-zero-skip-write.
    #[arg(long, value_parser = Choice::<BoundsArg>::new("bounds policy"))]
    bounds: Option<BoundsArg>,
    /// Lanes per warp of the SIMT model (`--backend simt`), 1 to 64.
    #[arg(long, default_value_t = lalo_backends::simt::DEFAULT_WARP_WIDTH,
          value_parser = clap::value_parser!(u32).range(1..=64))]
    warp_width: u32,
    /// `--backend simt`: where the model's registers per thread come from: `ptxas` (NVIDIA's assembler on
    /// lalo's PTX for each profile's architecture, from `scripts/setup-ptxas`; the estimate where it is
    /// absent, and the report says so) or `estimate` (the model's liveness estimate).
    #[arg(long, default_value = "ptxas", value_parser = Choice::<SimtRegistersArg>::new("register source"))]
    simt_registers: SimtRegistersArg,
    /// cpu-ref only: test every triangle for every ray instead of traversing a BVH (small scenes only).
    #[arg(long)]
    brute_force: bool,
    /// Use the Möller-Trumbore ray/triangle test instead of the watertight one (with `--robust auto`:
    /// the three original measures, less this one).
    #[arg(long)]
    no_watertight: bool,
    /// Do not pad box far distances (Ize 2013).
    #[arg(long)]
    no_ize_padding: bool,
    /// Invert direction components as they are (no safe inverse).
    #[arg(long)]
    no_safe_inverse: bool,
    /// Skip the instrumented kernel's untimed run: no per-ray counters (nodes visited, triangles tested,
    /// restarts; the report's are null) and no counter shades. The timed kernel never has them.
    #[arg(long)]
    no_counters: bool,
}

/// The configuration the flags describe.
fn config(args: &RenderArgs) -> Result<RenderConfig> {
    if args.brute_force && args.scene.backend.0 != Backend::CpuRef {
        bail!("--brute-force is for --backend cpu-ref; the kernel always traverses a BVH");
    }
    let mut cfg = args.scene.render_config()?;
    if args.brute_force {
        cfg.builder = None;
    }
    cfg.repeat = args.repeat;
    cfg.reference = args.reference || matches!(args.shade, ShadeArg::Stack | ShadeArg::Mismatch);
    cfg.bounds = args.bounds.map(|b| b.0);
    cfg.warp_width = args.warp_width;
    cfg.simt_registers = args.simt_registers.0;
    cfg.robustness = robust_choice(args);
    cfg.counters = !args.no_counters;
    lalo_cli::auto::choose_walk(&args.scene.approach, &mut cfg)?;
    Ok(cfg)
}

/// `--robust` with the `--no-*` flags applied.
fn robust_choice(args: &RenderArgs) -> RobustChoice {
    let choice = args.scene.robust.choice;
    let off = [
        (args.no_safe_inverse, Feature::SafeInverse),
        (args.no_ize_padding, Feature::Ize),
        (args.no_watertight, Feature::Watertight),
    ];
    if off.iter().all(|(no, _)| !no) {
        return choice;
    }
    let mut set = match choice {
        RobustChoice::Auto => Robustness::default(),
        RobustChoice::Set(s) => s,
    };
    for (no, f) in off {
        if no {
            set = set.with(f, false);
        }
    }
    RobustChoice::Set(set)
}

/// Runs `lalo render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    let cfg = config(args)?;
    let terminal = std::io::stderr().is_terminal();
    let started = Instant::now();
    let mut progress = |step: &str| {
        if terminal {
            eprintln!("[{:6.1} s] {step}", started.elapsed().as_secs_f64());
        }
    };
    let shown = args.shade.shade();
    shade::check(shown, &cfg)?;
    // The scene is loaded here rather than in the pipeline so that the shade can draw from it too.
    progress(&format!("loading {}", cfg.scene));
    let (scene, load) = lalo_raytrace::Scene::load_with(&cfg.scene, &cfg.load)?;
    progress(&format!("loaded: {load}"));
    let mut out = pipeline::render_scene(&cfg, &scene, &mut progress)?;
    shade::write(&mut out, &scene, shown, &args.out)?;
    if let Some(path) = &args.report {
        std::fs::write(path, out.report.to_json())
            .with_context(|| format!("{}: cannot write the report", path.display()))?;
    }
    let summary = Summary::new(&out, cfg.repeat, &args.scene.robust.label, &args.out);
    print!("{summary}");
    match out.report.shade.as_ref().map(|s| (s.counter, s.stats, s.marked)) {
        Some((counter, Some(s), _)) => println!(
            "shade {counter}: per pixel min {}, median {}, max {} (viridis; the legend below the image)",
            s.min, s.median, s.max
        ),
        Some((counter, None, Some(m))) => println!(
            "shade {counter}: {} ties along a shared edge (blue), {} other mismatches (red), {} holes \
             (magenta)",
            m.ties, m.mismatches, m.holes
        ),
        _ => {}
    }
    eprint!("{}", summary.warnings());
    Ok(())
}
