//! `lalo bench render`: run time and error against the f64 reference per configuration, and the peers.
//!
//! A configuration is a scene, a BVH builder, a lowering (approach and variant), a stack size (`auto`, the
//! exact bound of the BVH, or a given `N`) and a backend (`wgsl` or `spv` on the chosen Vulkan adapter,
//! `interp` for lalo's reference interpreter). For each, the traversal kernel
//! ([`lalo_raytrace::kernel::traversal_kernel`]) is lowered, simplified and emitted (each timed once),
//! run once as a warm-up and `repeat` times timed (GPU timestamps where the adapter has them), and its
//! image is compared with lalo's f64 reference renderer on the same camera: mismatch fraction of triangle
//! ids, holes, depth RMSE, PSNR, overflow pixels. With `--peers` the rows of [`crate::peers`] follow,
//! same scene, same camera rays.
//!
//! The rows are built here from the kernel, the passes, the backends and the GPU runtime directly: the
//! shared pipeline of `lalo render` had not landed when this was written. Their keys are those of the
//! `lalo render` report (issue 7) flattened (`compile_ms.lower` is `compile_ms_lower`, `reference.psnr_db`
//! is `reference_psnr_db`), plus `peer`, `stack_bound`, `threads`, `status` and `error`.

use crate::compile::Lowering;
use crate::csv::{self, Table};
use crate::peers;
use crate::stats::Summary;
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::gpu::{Gpu, GpuRunOptions, ShaderInput};
use lalo_backends::interp::{self, InterpOptions};
use lalo_backends::{spirv, wgsl};
use lalo_ir::Module;
use lalo_passes::manager::{parse_pipeline, run_pipeline, RunOptions};
use lalo_raytrace::bvh::{self, Builder, SahParams};
use lalo_raytrace::kernel::{self, KernelConfig};
use lalo_raytrace::reference::{self, Accel, Frame};
use lalo_raytrace::{compare, hit_checksum, Camera, Pixels, Scene};
use std::time::{Duration, Instant};

/// The columns of the render CSV, in order.
pub const COLUMNS: &[&str] = &[
    "scene",
    "triangles",
    "bvh_builder",
    "bvh_nodes",
    "bvh_depth",
    "approach",
    "variant",
    "backend",
    "peer",
    "adapter",
    "stack_size",
    "stack_bound",
    "width",
    "height",
    "compile_ms_lower",
    "compile_ms_simplify",
    "compile_ms_emit",
    "build_ms",
    "render_ms_median",
    "render_ms_min",
    "render_ms_max",
    "runs",
    "mrays_per_s",
    "threads",
    "overflow_pixels",
    "hit_checksum",
    "reference_mismatch_pixels",
    "reference_mismatch_fraction",
    "reference_holes",
    "reference_depth_rmse",
    "reference_psnr_db",
    "status",
    "error",
];

/// A stack size choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StackChoice {
    /// The exact bound of the scene's BVH.
    Auto,
    /// This many entries.
    Fixed(u32),
}

/// Parses `auto,N,...`.
pub fn parse_stack_choices(list: &str) -> Result<Vec<StackChoice>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        out.push(match item {
            "auto" => StackChoice::Auto,
            n => match n.parse::<u32>() {
                Ok(n) if (1..=lalo_ir::MAX_VEC_LEN).contains(&n) => StackChoice::Fixed(n),
                _ => bail!(
                    "--stack: `{n}` is neither `auto` nor a size from 1 to {}",
                    lalo_ir::MAX_VEC_LEN
                ),
            },
        });
    }
    if out.is_empty() {
        bail!("--stack: give `auto` or at least one size");
    }
    Ok(out)
}

/// Where a configuration runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// WGSL through wgpu.
    Wgsl,
    /// lalo's SPIR-V, passed through unmodified.
    Spv,
    /// lalo's reference interpreter on the CPU.
    Interp,
}

impl Backend {
    /// `wgsl`, `spv` or `interp`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Wgsl => "wgsl",
            Backend::Spv => "spv",
            Backend::Interp => "interp",
        }
    }
}

/// Parses `wgsl,spv,interp`.
pub fn parse_backends(list: &str) -> Result<Vec<Backend>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let b = match item {
            "wgsl" => Backend::Wgsl,
            "spv" => Backend::Spv,
            "interp" => Backend::Interp,
            other => bail!("--backend: unknown backend `{other}`; known: wgsl, spv, interp"),
        };
        if !out.contains(&b) {
            out.push(b);
        }
    }
    if out.is_empty() {
        bail!("--backend: give at least one backend");
    }
    Ok(out)
}

/// A render sweep.
#[derive(Clone, Debug)]
pub struct RenderConfig {
    /// Scenes: `builtin:NAME` or files.
    pub scenes: Vec<String>,
    /// Image size.
    pub size: (u32, u32),
    /// Stack sizes.
    pub stacks: Vec<StackChoice>,
    /// Lowerings.
    pub lowerings: Vec<Lowering>,
    /// Backends.
    pub backends: Vec<Backend>,
    /// BVH builders: `median`, `sah`.
    pub builders: Vec<String>,
    /// Leaves hold fewer than this many triangles.
    pub leaf: u32,
    /// Whether to add the peers' rows.
    pub peers: bool,
    /// Timed runs per configuration (after one warm-up).
    pub repeat: u32,
    /// Longest wait for one GPU submission.
    pub timeout: Duration,
    /// An adapter name substring (else `LALO_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
}

/// Parses `median,sah` into builders with leaves of fewer than `leaf` triangles.
pub fn builder(name: &str, leaf: u32) -> Result<Builder> {
    match name {
        "median" => Ok(Builder::Median { leaf_size: leaf }),
        "sah" => Ok(Builder::Sah(SahParams {
            max_leaf: leaf.saturating_sub(1),
            ..SahParams::default()
        })),
        other => bail!("--builder: unknown builder `{other}`; known: median, sah"),
    }
}

/// One row of the render table, a kernel configuration or a peer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Row {
    /// Scene name.
    pub scene: String,
    /// Its triangles.
    pub triangles: usize,
    /// `median` or `sah` (the peers': their own builder, named in `peer`).
    pub bvh_builder: String,
    /// Nodes of lalo's BVH.
    pub bvh_nodes: usize,
    /// Its depth.
    pub bvh_depth: u32,
    /// The lowering's approach (empty for a peer).
    pub approach: String,
    /// The lowering's variant (`-` for none, empty for a peer).
    pub variant: String,
    /// `wgsl`, `spv`, `interp` or `cpu`.
    pub backend: String,
    /// The peer's name (empty for a kernel row).
    pub peer: String,
    /// The adapter: name, driver and device type.
    pub adapter: String,
    /// Stack entries of the kernel (empty for a peer).
    pub stack_size: Option<u32>,
    /// The exact bound of lalo's BVH.
    pub stack_bound: u32,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// `lower-locals` wall time.
    pub compile_ms_lower: Option<f64>,
    /// `simplify` wall time.
    pub compile_ms_simplify: Option<f64>,
    /// Emission wall time.
    pub compile_ms_emit: Option<f64>,
    /// BVH build time (the peer's own for a peer).
    pub build_ms: Option<f64>,
    /// Run time.
    pub time: Option<Summary>,
    /// Million rays per second at the median.
    pub mrays_per_s: Option<f64>,
    /// CPU threads (peers, interp, reference).
    pub threads: Option<usize>,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: Option<usize>,
    /// FNV-1a of the per-pixel ids.
    pub hit_checksum: Option<u32>,
    /// Pixels whose id differs from the reference.
    pub mismatch_pixels: Option<usize>,
    /// Their fraction.
    pub mismatch_fraction: Option<f64>,
    /// Reference hits that are misses here.
    pub holes: Option<usize>,
    /// Depth RMSE where both hit.
    pub depth_rmse: Option<f64>,
    /// PSNR of the colours, dB.
    pub psnr_db: Option<f64>,
    /// `ok` or `error`.
    pub status: String,
    /// The error, if any.
    pub error: String,
}

impl Row {
    /// The fields in [`COLUMNS`] order.
    pub fn fields(&self) -> Vec<String> {
        vec![
            self.scene.clone(),
            self.triangles.to_string(),
            self.bvh_builder.clone(),
            self.bvh_nodes.to_string(),
            self.bvh_depth.to_string(),
            self.approach.clone(),
            self.variant.clone(),
            self.backend.clone(),
            self.peer.clone(),
            self.adapter.clone(),
            csv::int(self.stack_size),
            self.stack_bound.to_string(),
            self.width.to_string(),
            self.height.to_string(),
            csv::float(self.compile_ms_lower),
            csv::float(self.compile_ms_simplify),
            csv::float(self.compile_ms_emit),
            csv::float(self.build_ms),
            csv::float(self.time.map(|t| t.median)),
            csv::float(self.time.map(|t| t.min)),
            csv::float(self.time.map(|t| t.max)),
            self.time.map_or(0, |t| t.runs).to_string(),
            csv::float(self.mrays_per_s),
            csv::int(self.threads),
            csv::int(self.overflow_pixels),
            self.hit_checksum
                .map_or(String::new(), |c| format!("{c:#010x}")),
            csv::int(self.mismatch_pixels),
            csv::float(self.mismatch_fraction),
            csv::int(self.holes),
            csv::float(self.depth_rmse),
            csv::float(
                self.psnr_db
                    .filter(|p| p.is_finite())
                    .or(self.psnr_db.map(|_| f64::INFINITY)),
            ),
            self.status.clone(),
            self.error.clone(),
        ]
    }
}

/// The CSV table of rows.
pub fn table(rows: &[Row]) -> Table {
    let mut t = Table::new(COLUMNS);
    for r in rows {
        t.push(r.fields());
    }
    t
}

/// One scene with one BVH, its reference frame and camera.
struct Prepared<'a> {
    scene: &'a Scene,
    bvh: lalo_raytrace::Bvh,
    camera: Camera,
    reference: Frame,
}

impl Prepared<'_> {
    fn base(&self, size: (u32, u32)) -> Row {
        Row {
            scene: self.scene.name.clone(),
            triangles: self.scene.triangles.len(),
            bvh_builder: self.bvh.builder.name().to_string(),
            bvh_nodes: self.bvh.stats.nodes,
            bvh_depth: self.bvh.stats.depth,
            stack_bound: self.bvh.stack_bound(),
            width: size.0,
            height: size.1,
            build_ms: Some(self.bvh.stats.build_ms),
            status: "ok".into(),
            ..Row::default()
        }
    }
}

/// What a sweep reports as it goes.
pub trait Progress {
    /// A step starts (loading, building, a configuration).
    fn step(&mut self, what: &str);
    /// A row is done.
    fn row(&mut self, row: &Row);
}

/// Runs the sweep, reporting steps and rows to `progress`.
pub fn sweep(cfg: &RenderConfig, progress: &mut dyn Progress) -> Result<Vec<Row>> {
    if cfg.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if cfg.leaf < 2 {
        bail!(
            "--leaf {}: leaves must be allowed at least one triangle, so it must be at least 2",
            cfg.leaf
        );
    }
    let (w, h) = cfg.size;
    let needs_gpu = cfg.backends.iter().any(|b| *b != Backend::Interp);
    let gpu = if needs_gpu {
        progress.step("opening the Vulkan adapter");
        Some(Gpu::new(cfg.adapter.as_deref()).map_err(|e| anyhow!("{e}"))?)
    } else {
        None
    };
    let adapter = gpu.as_ref().map(|g| {
        let a = g.adapter();
        format!("{} ({}, {})", a.name, a.driver_info, a.device_type)
    });
    let cpu = format!("cpu ({} rayon threads)", rayon::current_num_threads());
    let mut rows = Vec::new();
    for spec in &cfg.scenes {
        progress.step(&format!("loading {spec}"));
        let (scene, _) = Scene::load(spec)?;
        let camera = Camera::framing(&scene.bounds);
        let rays = if cfg.peers {
            peers::camera_rays(&camera, w, h)
        } else {
            Vec::new()
        };
        for builder_name in &cfg.builders {
            let b = builder(builder_name, cfg.leaf)?;
            progress.step(&format!("{}: building a {builder_name} BVH", scene.name));
            let bvh = bvh::build(&scene, &b)?;
            progress.step(&format!("{}: rendering the f64 reference", scene.name));
            let reference = reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h)?;
            let prep = Prepared {
                scene: &scene,
                bvh,
                camera,
                reference,
            };
            let mut stacks: Vec<u32> = cfg
                .stacks
                .iter()
                .map(|s| match s {
                    StackChoice::Auto => prep.bvh.stack_bound().max(1),
                    StackChoice::Fixed(n) => *n,
                })
                .collect();
            stacks.dedup();
            for lowering in &cfg.lowerings {
                for &stack in &stacks {
                    let configs =
                        configuration(&prep, cfg, lowering, stack, gpu.as_ref(), progress);
                    for mut row in configs {
                        row.adapter = match row.backend.as_str() {
                            "interp" => cpu.clone(),
                            _ => adapter.clone().unwrap_or_default(),
                        };
                        progress.row(&row);
                        rows.push(row);
                    }
                }
            }
            if cfg.peers {
                for peer in peers::PEERS {
                    progress.step(&format!("{}: peer {peer}", prep.scene.name));
                    let mut row = prep.base(cfg.size);
                    row.backend = "cpu".into();
                    row.peer = peer.to_string();
                    row.adapter = cpu.clone();
                    match peers::run_peer(
                        peer,
                        prep.scene,
                        &prep.bvh,
                        &prep.camera,
                        cfg.size,
                        &rays,
                        cfg.repeat,
                    ) {
                        Ok(p) => {
                            let (fraction, rmse) = peers::agreement(
                                &prep.reference.ids,
                                &prep.reference.depth,
                                &p.ids,
                                &p.depth,
                            );
                            row.build_ms = Some(p.build_ms);
                            row.time = Some(p.time);
                            row.mrays_per_s = Some(p.mrays_per_s);
                            row.threads = Some(p.threads);
                            row.hit_checksum = Some(hit_checksum(&p.ids));
                            row.mismatch_pixels =
                                Some((fraction * p.ids.len() as f64).round() as usize);
                            row.mismatch_fraction = Some(fraction);
                            row.holes = Some(
                                prep.reference
                                    .ids
                                    .iter()
                                    .zip(&p.ids)
                                    .filter(|(r, c)| {
                                        **r != reference::MISS && **c == reference::MISS
                                    })
                                    .count(),
                            );
                            row.depth_rmse = rmse;
                        }
                        Err(e) => {
                            row.status = "error".into();
                            row.error = format!("{e:#}");
                        }
                    }
                    progress.row(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Outputs, run time, emission time and CPU threads of one run.
type RunOutput = (
    Vec<lalo_backends::inputs::BufferData>,
    Summary,
    f64,
    Option<usize>,
);

/// Every backend's row for one lowering at one stack size.
fn configuration(
    prep: &Prepared,
    cfg: &RenderConfig,
    lowering: &Lowering,
    stack: u32,
    gpu: Option<&Gpu>,
    progress: &mut dyn Progress,
) -> Vec<Row> {
    let mut base = prep.base(cfg.size);
    base.approach = lowering.approach.to_string();
    base.variant = lowering.variant_name().to_string();
    base.stack_size = Some(stack);
    let fail = |mut row: Row, backend: &str, e: anyhow::Error| {
        row.backend = backend.to_string();
        row.status = "error".into();
        row.error = format!("{e:#}").lines().next().unwrap_or("").to_string();
        row
    };
    progress.step(&format!(
        "{} {} N={stack}: lowering",
        prep.scene.name,
        lowering.label()
    ));
    let lowered = (|| -> Result<(lalo_ir::Kernel, f64, f64)> {
        let k = kernel::traversal_kernel(&KernelConfig::new(stack))?;
        let module = Module { kernels: vec![k] };
        let pipeline =
            parse_pipeline(&format!("{},simplify", lowering.pass())).map_err(|e| anyhow!("{e}"))?;
        let (m, t) = run_pipeline(&pipeline, module, &RunOptions::default(), &mut |_| {})
            .map_err(|e| anyhow!("{e}"))?;
        let k = m
            .kernels
            .into_iter()
            .next()
            .context("the pipeline returned no kernel")?;
        Ok((
            k,
            t[0].wall.as_secs_f64() * 1e3,
            t[1].wall.as_secs_f64() * 1e3,
        ))
    })();
    let (k, lower_ms, simplify_ms) = match lowered {
        Ok(x) => x,
        Err(e) => {
            return cfg
                .backends
                .iter()
                .map(|b| fail(base.clone(), b.name(), anyhow!("{e:#}")))
                .collect();
        }
    };
    base.compile_ms_lower = Some(lower_ms);
    base.compile_ms_simplify = Some(simplify_ms);
    let inputs = match kernel::scene_inputs(&prep.bvh, &prep.camera, cfg.size.0, cfg.size.1) {
        Ok(i) => i,
        Err(e) => {
            return cfg
                .backends
                .iter()
                .map(|b| fail(base.clone(), b.name(), anyhow!("{e:#}")))
                .collect()
        }
    };
    let mut rows = Vec::new();
    for &backend in &cfg.backends {
        progress.step(&format!(
            "{} {} N={stack} on {}",
            prep.scene.name,
            lowering.label(),
            backend.name()
        ));
        let mut row = base.clone();
        row.backend = backend.name().to_string();
        let run = (|| -> Result<RunOutput> {
            match backend {
                Backend::Interp => {
                    let opts = InterpOptions::default();
                    let mut samples = Vec::new();
                    let mut outputs =
                        interp::run_kernel(&k, &inputs, &opts).map_err(|e| anyhow!("{e}"))?;
                    for _ in 0..cfg.repeat {
                        let t = Instant::now();
                        outputs =
                            interp::run_kernel(&k, &inputs, &opts).map_err(|e| anyhow!("{e}"))?;
                        samples.push(ms_since(t));
                    }
                    let s = Summary::of(&samples).expect("repeat >= 1");
                    Ok((outputs, s, 0.0, Some(rayon::current_num_threads())))
                }
                Backend::Wgsl | Backend::Spv => {
                    let gpu = gpu.context("no GPU was opened")?;
                    let t = Instant::now();
                    let shader = if backend == Backend::Wgsl {
                        ShaderInput::Wgsl(
                            wgsl::emit(&k, &wgsl::WgslOptions::default())
                                .map_err(|e| anyhow!("WGSL: {e}"))?,
                        )
                    } else {
                        ShaderInput::Spirv(
                            spirv::emit(&k, &spirv::SpirvOptions::default())
                                .map_err(|e| anyhow!("SPIR-V: {e}"))?,
                        )
                    };
                    let emit_ms = ms_since(t);
                    let opts = GpuRunOptions {
                        warmup: 1,
                        repeats: cfg.repeat,
                        timeout: cfg.timeout,
                        ..GpuRunOptions::default()
                    };
                    let r = gpu
                        .run(&k, &shader, &inputs, &opts)
                        .map_err(|e| anyhow!("{e}"))?;
                    let d = r.timing.dispatch_ms;
                    let s = Summary {
                        median: d.median,
                        min: d.min,
                        max: d.max,
                        runs: cfg.repeat as usize,
                    };
                    Ok((r.outputs, s, emit_ms, None))
                }
            }
        })();
        match run.and_then(|(outputs, time, emit_ms, threads)| {
            let frame = kernel::decode(&outputs)?;
            let depth = frame.depth();
            let c = compare(
                prep.reference.pixels(),
                Pixels {
                    ids: &frame.ids,
                    depth: &depth,
                    rgba: &frame.rgba,
                },
            )?;
            Ok((frame, time, emit_ms, threads, c))
        }) {
            Ok((frame, time, emit_ms, threads, c)) => {
                let rays = f64::from(cfg.size.0) * f64::from(cfg.size.1);
                row.compile_ms_emit = (backend != Backend::Interp).then_some(emit_ms);
                row.mrays_per_s = Some(rays / (time.median * 1e3));
                row.time = Some(time);
                row.threads = threads;
                row.overflow_pixels = Some(frame.overflow_pixels);
                row.hit_checksum = Some(hit_checksum(&frame.ids));
                row.mismatch_pixels = Some(c.mismatch_pixels);
                row.mismatch_fraction = Some(c.mismatch_fraction);
                row.holes = Some(c.holes);
                row.depth_rmse = c.depth_rmse;
                row.psnr_db = Some(c.psnr_db);
            }
            Err(e) => row = fail(row, backend.name(), e),
        }
        rows.push(row);
    }
    rows
}
