//! `lalo render`: load a scene, build a BVH, render it on a backend and write a PNG and a JSON report.
//!
//! The work is [`lalo_raytrace::pipeline`], shared with `lalo bench`; this module turns flags into a
//! [`RenderConfig`], shows progress on a terminal and writes the outputs.

use crate::choice::{BoundsArg, BuilderArg, Choice, RenderBackendArg};
use crate::lowering::ApproachArgs;
use anyhow::{bail, Context, Result};
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{Builder, SahParams};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RobustChoice, Robustness, StackSize};
use lalo_raytrace::reference::MISS;
use lalo_raytrace::robust::Feature;
use lalo_raytrace::scene::LoadOptions;
use lalo_raytrace::Camera;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The scene rendered when none is given.
pub const DEFAULT_SCENE: &str = "builtin:study";

/// The view of [`DEFAULT_SCENE`] when no camera is given: over the front right corner of the field, down
/// onto the spheres, the panel at the back in view. ([`Camera::framing`] fits the whole bounding box, which
/// leaves most of a 4:3 image empty for this flat scene.)
pub const DEFAULT_SCENE_CAMERA: &str = "eye=60,48,75;target=-3,0,-6;fov=40";

/// Arguments of `lalo render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The scene: `builtin:NAME` or an .obj/.ply file (optionally .gz).
    #[arg(long, default_value = DEFAULT_SCENE)]
    scene: String,
    /// The lowering of the traversal stack (default for the kernel backends: vector-locals).
    #[command(flatten)]
    approach: ApproachArgs,
    /// Where to render: the kernel on a target of `lalo targets` (WGSL or lalo's SPIR-V on the best Vulkan
    /// adapter, the interpreter, native code, or the SIMT model with its counters and modelled GPU times in
    /// the report's `simt`), or `cpu-ref`, the f64 CPU reference renderer.
    #[arg(long, default_value = "wgsl", value_parser = Choice::<RenderBackendArg>::new("backend"))]
    backend: RenderBackendArg,
    /// The BVH builder.
    #[arg(long, default_value = "median", value_parser = Choice::<BuilderArg>::new("BVH builder"))]
    builder: BuilderArg,
    /// Leaves hold fewer than N triangles (the median builder always splits larger nodes, SAH may stop earlier).
    #[arg(long, default_value_t = 30)]
    leaf: u32,
    /// Traversal stack entries: `auto` (the exact bound of the BVH, never overflows) or N.
    #[arg(long, default_value = "auto")]
    stack: String,
    /// How the kernel walks the BVH: `stack` (a stack of --stack entries; a push onto a full one is lost
    /// and marks the pixel), `short-stack` (a ring of --stack entries and a restart trail: exact at every
    /// size) or `stackless` (a threaded BVH, no stack).
    #[arg(long, default_value = "stack")]
    traversal: String,
    /// Image size as WxH.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// Camera: `eye=x,y,z;target=x,y,z;up=x,y,z;fov=DEG` or `ortho;eye=...;target=...;up=...;height=H`
    /// (default: a view that frames the scene; for builtin:study, an overview of the field).
    #[arg(long)]
    camera: Option<String>,
    /// The PNG to write.
    #[arg(long, default_value = "render.png")]
    out: PathBuf,
    /// Where to write the JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Timed runs; GPU backends make one untimed warm-up run first.
    #[arg(long, default_value_t = 1)]
    repeat: u32,
    /// Compare with the f64 reference renderer (mismatching ids, holes, depth RMSE, PSNR).
    #[arg(long)]
    reference: bool,
    /// Bounds policy of stack accesses: unchecked (default: the kernel guards every access), restrict or
    /// read-zero-skip-write.
    #[arg(long, value_parser = Choice::<BoundsArg>::new("bounds policy"))]
    bounds: Option<BoundsArg>,
    /// A substring of the Vulkan adapter's name (else LALO_ADAPTER, else the best adapter).
    #[arg(long)]
    adapter: Option<String>,
    /// Lanes per warp of the SIMT model (`--backend simt`), 1 to 64.
    #[arg(long, default_value_t = lalo_backends::simt::DEFAULT_WARP_WIDTH)]
    warp_width: u32,
    /// Longest wait for one GPU submission, in seconds.
    #[arg(long, default_value_t = 120)]
    timeout: u64,
    /// cpu-ref only: test every triangle for every ray instead of traversing a BVH (small scenes only).
    #[arg(long)]
    brute_force: bool,
    /// Robustness features: `auto` (decided per scene and camera; the report says what and why), `full`,
    /// `minimal`, or a list of safe-inverse, ize, watertight, rebase, exact-edges, plane-distance.
    #[arg(long, default_value = "auto")]
    robust: String,
    /// Refuse a scene that loses more than this fraction of its triangles as degenerate (1 never refuses).
    #[arg(long, default_value_t = lalo_raytrace::scene::MAX_DROPPED_FRACTION)]
    max_dropped: f64,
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
}

/// Parses `WxH` with both sides positive.
pub(crate) fn parse_size(s: &str) -> Result<(u32, u32)> {
    let parsed = s
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)));
    match parsed {
        Some((w, h)) if w > 0 && h > 0 && u64::from(w) * u64::from(h) <= 1 << 28 => Ok((w, h)),
        _ => bail!(
            "--size `{s}`: expected WxH with positive sides and at most 2^28 pixels, e.g. 640x480"
        ),
    }
}

/// The builder `--builder` and `--leaf` name.
pub(crate) fn builder_of(arg: BuilderArg, leaf: u32) -> Result<Builder> {
    if leaf < 2 {
        bail!("--leaf {leaf}: leaves must be allowed at least one triangle, so N >= 2");
    }
    Ok(match arg {
        BuilderArg::Median => Builder::Median { leaf_size: leaf },
        BuilderArg::Sah => Builder::Sah(SahParams {
            max_leaf: leaf.saturating_sub(1),
            ..SahParams::default()
        }),
    })
}

/// The camera `--camera` gives, else the default view of [`DEFAULT_SCENE`], else none (the scene's own).
pub(crate) fn camera_of(spec: Option<&str>, scene: &str) -> Result<Option<Camera>> {
    Ok(match (spec, scene) {
        (Some(spec), _) => Some(Camera::parse(spec)?),
        (None, DEFAULT_SCENE) => Some(Camera::parse(DEFAULT_SCENE_CAMERA)?),
        (None, _) => None,
    })
}

/// The configuration the flags describe.
fn config(args: &RenderArgs) -> Result<RenderConfig> {
    let backend = args.backend.0;
    let (width, height) = parse_size(&args.size)?;
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let builder = builder_of(args.builder, args.leaf)?;
    if args.brute_force && backend != Backend::CpuRef {
        bail!("--brute-force is for --backend cpu-ref; the kernel always traverses a BVH");
    }
    let lowering = if backend == Backend::CpuRef {
        if args.approach.approach.is_some() || args.approach.variant.is_some() {
            bail!("--approach and --variant lower the kernel; --backend cpu-ref renders without it, in f64");
        }
        None
    } else {
        Some(args.approach.lowering()?.unwrap_or(Approach::VectorLocals))
    };
    Ok(RenderConfig {
        scene: args.scene.clone(),
        builder: (!args.brute_force).then_some(builder),
        traversal: args.traversal.parse()?,
        stack: StackSize::parse(&args.stack)?,
        lowering,
        simplify: !args.approach.no_simplify,
        backend,
        width,
        height,
        camera: camera_of(args.camera.as_deref(), &args.scene)?,
        repeat: args.repeat,
        reference: args.reference,
        bounds: args.bounds.map(|b| b.0),
        load: LoadOptions {
            max_dropped_fraction: args.max_dropped,
        },
        robustness: robust_choice(args)?,
        adapter: args.adapter.clone(),
        timeout: Duration::from_secs(args.timeout.max(1)),
        warp_width: args.warp_width,
    })
}

/// `--robust` with the `--no-*` flags applied.
fn robust_choice(args: &RenderArgs) -> Result<RobustChoice> {
    let choice = RobustChoice::parse(&args.robust)?;
    let off = [
        (args.no_safe_inverse, Feature::SafeInverse),
        (args.no_ize_padding, Feature::Ize),
        (args.no_watertight, Feature::Watertight),
    ];
    if off.iter().all(|(no, _)| !no) {
        return Ok(choice);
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
    Ok(RobustChoice::Set(set))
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
    let out = pipeline::render_with(&cfg, &mut progress)?;
    out.write_png(&args.out)?;
    let r = &out.report;
    if let Some(path) = &args.report {
        std::fs::write(path, r.to_json())
            .with_context(|| format!("{}: cannot write the report", path.display()))?;
    }
    let hits = out.ids.iter().filter(|&&i| i != MISS).count();
    let lowering = match (&r.approach, &r.variant) {
        (Some(a), Some(v)) => format!("{a} ({v}), "),
        (Some(a), None) => format!("{a}, "),
        _ => String::new(),
    };
    println!(
        "{}: {}x{}, {} triangles, {}; {}{} on {}: {:.2} ms median of {} ({:.2} Mrays/s), {hits} pixels hit, \
         {} overflowed, checksum {:#010x}; wrote {}",
        r.scene,
        r.width,
        r.height,
        r.triangles,
        match (r.bvh_builder, r.bvh_nodes, r.bvh_depth) {
            (Some(b), Some(n), Some(d)) => format!("{b} BVH of {n} nodes, depth {d}"),
            _ => "brute force".to_string(),
        },
        lowering,
        r.backend,
        r.adapter,
        r.render_ms_median,
        args.repeat,
        r.mrays_per_s,
        r.overflow_pixels,
        r.hit_checksum,
        args.out.display()
    );
    if let Some(c) = &r.reference {
        println!(
            "against the f64 reference: {} pixels ({:.4}%) differ in triangle id, {} holes, depth RMSE {}, PSNR {}",
            c.mismatch_pixels,
            100.0 * c.mismatch_fraction,
            c.holes,
            c.depth_rmse.map_or("-".into(), |d| format!("{d:.3e}")),
            c.psnr_db.map_or("inf".into(), |p| format!("{p:.1} dB")),
        );
    }
    if let Some(s) = &r.simt {
        let modelled: Vec<String> = s
            .modelled
            .iter()
            .map(|m| format!("{} {:.3} ms", m.profile, m.ms))
            .collect();
        println!(
            "simt: {:.0} warp instructions per ray, efficiency {:.3}, {:.1} sectors per ray (nodes {:.1}, \
             triangles {:.1}, scratch {:.1}, local {:.1}), {} live registers, occupancy {:.3}; modelled {}",
            s.instructions_per_ray,
            s.efficiency,
            s.sectors_per_ray.total,
            s.sectors_per_ray.nodes,
            s.sectors_per_ray.triangles,
            s.sectors_per_ray.scratch,
            s.sectors_per_ray.local,
            s.registers,
            s.occupancy,
            modelled.join(", ")
        );
    }
    if !r.robust.is_empty() {
        let part = |want: &str| {
            let v: Vec<&str> = r
                .robust
                .iter()
                .filter(|(_, status)| **status == want)
                .map(|(f, _)| *f)
                .collect();
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        println!(
            "robust ({}): included {}; left out {}",
            args.robust,
            part("included"),
            part("left_out")
        );
    }
    if r.dropped_triangles > 0 {
        eprintln!(
            "warning: {} triangles were dropped at load as degenerate in f64 (see dropped_triangles in the \
             report)",
            r.dropped_triangles
        );
    }
    if r.overflow_pixels > 0 {
        eprintln!(
            "warning: {} pixels overflowed the stack of {} entries and are marked magenta; --stack auto never \
             overflows",
            r.overflow_pixels,
            r.stack_size.unwrap_or(0)
        );
    }
    Ok(())
}
