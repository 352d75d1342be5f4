//! `lalo render`: load a scene, build a BVH, render it and write a PNG and a JSON report.

use anyhow::{bail, Context, Result};
use lalo_raytrace::bvh::{self, Builder, SahParams};
use lalo_raytrace::reference::{self, Accel};
use lalo_raytrace::{hit_checksum, Camera, Scene};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

/// Arguments of `lalo render`.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// The scene: `builtin:NAME` or an .obj/.ply file (optionally .gz).
    #[arg(long, default_value = "builtin:study")]
    scene: String,
    /// Where to render: only `cpu-ref` (the f64 CPU reference) exists so far.
    #[arg(long, default_value = "cpu-ref", value_parser = ["cpu-ref", "wgsl", "spv", "interp"])]
    backend: String,
    /// The BVH builder.
    #[arg(long, default_value = "median", value_parser = ["median", "sah"])]
    builder: String,
    /// Leaves hold fewer than N triangles (the median builder always splits larger nodes, SAH may stop earlier).
    #[arg(long, default_value_t = 30)]
    leaf: u32,
    /// Image size as WxH.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// Camera: `eye=x,y,z;target=x,y,z;up=x,y,z;fov=DEG` or `ortho;eye=...;target=...;up=...;height=H`
    /// (default: a view that frames the scene).
    #[arg(long)]
    camera: Option<String>,
    /// The PNG to write.
    #[arg(long, default_value = "render.png")]
    out: PathBuf,
    /// Where to write the JSON report.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Render this many times and report the median and range of the times.
    #[arg(long, default_value_t = 1)]
    repeat: u32,
    /// Test every triangle for every ray instead of traversing a BVH (small scenes only).
    #[arg(long)]
    brute_force: bool,
}

/// Parses `WxH` with both sides positive.
fn parse_size(s: &str) -> Result<(u32, u32)> {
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

/// Prints a step on stderr when it is a terminal.
struct Progress {
    on: bool,
}

impl Progress {
    fn step(&self, what: &str) {
        if self.on {
            eprintln!("{what}");
        }
    }
}

/// Runs `lalo render`.
pub fn run(args: &RenderArgs) -> Result<()> {
    if args.backend != "cpu-ref" {
        bail!(
            "--backend {}: not available yet (the GPU kernel and the interpreter backend come with the \
             traversal kernel); use --backend cpu-ref",
            args.backend
        );
    }
    let (width, height) = parse_size(&args.size)?;
    if args.leaf < 2 {
        bail!(
            "--leaf {}: leaves must be allowed at least one triangle, so N >= 2",
            args.leaf
        );
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let builder = match args.builder.as_str() {
        "median" => Builder::Median {
            leaf_size: args.leaf,
        },
        _ => Builder::Sah(SahParams {
            max_leaf: args.leaf.saturating_sub(1),
            ..SahParams::default()
        }),
    };
    let progress = Progress {
        on: std::io::stderr().is_terminal(),
    };

    progress.step(&format!("loading {}", args.scene));
    let (scene, load) = Scene::load(&args.scene)?;
    progress.step(&format!("loaded: {load}"));
    let camera = match &args.camera {
        Some(spec) => Camera::parse(spec)?,
        None => Camera::framing(&scene.bounds),
    };

    let bvh = if args.brute_force {
        None
    } else {
        progress.step(&format!("building a {} BVH", builder.name()));
        let bvh = bvh::build(&scene, &builder)?;
        bvh::validate(&bvh, &scene).context("the built BVH is invalid (a bug in the builder)")?;
        let s = &bvh.stats;
        progress.step(&format!(
            "built: {} nodes, {} leaves, depth {}, {}..{} triangles per leaf (mean {:.1}), SAH cost {:.1}, {:.1} ms",
            s.nodes, s.leaves, s.depth, s.leaf_min, s.leaf_max, s.leaf_mean, s.sah_cost, s.build_ms
        ));
        Some(bvh)
    };
    let accel = bvh.as_ref().map_or(Accel::BruteForce, Accel::Bvh);

    let rows_done = AtomicU32::new(0);
    let total_rows = height * args.repeat;
    let tick = || {
        let done = rows_done.fetch_add(1, Ordering::Relaxed) + 1;
        if progress.on && (done & 15 == 0 || done == total_rows) {
            eprint!(
                "\rrendering: {:3}%",
                u64::from(done) * 100 / u64::from(total_rows)
            );
        }
    };
    let mut times = Vec::with_capacity(args.repeat as usize);
    let mut frame = None;
    for _ in 0..args.repeat {
        let started = Instant::now();
        let f = reference::render_with_progress(&scene, accel, &camera, width, height, &tick)?;
        times.push(started.elapsed().as_secs_f64() * 1e3);
        frame = Some(f);
    }
    if progress.on {
        eprintln!();
    }
    let frame = frame.expect("repeat >= 1");
    times.sort_by(f64::total_cmp);
    let median = if times.len() % 2 == 1 {
        times[times.len() / 2]
    } else {
        0.5 * (times[times.len() / 2 - 1] + times[times.len() / 2])
    };
    let pixels = f64::from(width) * f64::from(height);
    let mrays = pixels / (median * 1e3);
    let checksum = hit_checksum(&frame.ids);

    frame.write_png(&args.out)?;
    if let Some(path) = &args.report {
        let report = serde_json::json!({
            "scene": scene.name,
            "triangles": scene.triangles.len(),
            "bvh_builder": bvh.as_ref().map(|b| b.builder.name()),
            "bvh_nodes": bvh.as_ref().map(|b| b.stats.nodes),
            "bvh_depth": bvh.as_ref().map(|b| b.stats.depth),
            "approach": null,
            "variant": null,
            "backend": "cpu-ref",
            "adapter": format!("cpu (f64 reference, {} rayon threads)", reference::worker_threads()),
            "stack_size": bvh.as_ref().map(|b| b.stack_bound()),
            "width": width,
            "height": height,
            "compile_ms": null,
            "build_ms": bvh.as_ref().map(|b| b.stats.build_ms),
            "render_ms_median": median,
            "render_ms_min": times[0],
            "render_ms_max": times[times.len() - 1],
            "mrays_per_s": mrays,
            "overflow_pixels": 0,
            "hit_checksum": checksum,
            "reference": null,
        });
        let text = serde_json::to_string_pretty(&report)? + "\n";
        std::fs::write(path, text)
            .with_context(|| format!("{}: cannot write the report", path.display()))?;
    }
    let hits = frame.ids.iter().filter(|&&i| i != reference::MISS).count();
    println!(
        "{}: {width}x{height}, {} triangles, {}; render {median:.1} ms median of {} ({mrays:.2} Mrays/s), \
         {hits} pixels hit, checksum {checksum:#010x}; wrote {}",
        scene.name,
        scene.triangles.len(),
        match &bvh {
            Some(b) => format!("{} BVH of {} nodes, depth {}", b.builder.name(), b.stats.nodes, b.stats.depth),
            None => "brute force".to_string(),
        },
        args.repeat,
        args.out.display()
    );
    Ok(())
}
