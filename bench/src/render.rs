//! `lalo bench render`: run time and error against the f64 reference per configuration, and the peers.
//!
//! A configuration is a scene, a BVH builder, a lowering (approach and variant), a stack size (`auto`, the
//! exact bound of the BVH, or a given `N`) and a backend (`wgsl` or `spv` on the chosen Vulkan adapter,
//! `interp` for lalo's reference interpreter). Each is one render of the shared pipeline of `lalo render`
//! ([`lalo_raytrace::pipeline::render_shared`]): the traversal kernel lowered, simplified and emitted (each
//! timed once), run once as a warm-up on the GPU and `repeat` times timed (GPU timestamps where the adapter
//! has them), its image compared with lalo's f64 reference renderer on the same camera. The adapter is
//! opened once, and each scene loaded, each BVH built and its reference frame rendered once, for all the
//! configurations that share them. With `--peers` the rows of [`crate::peers`] follow, same scene, same
//! camera rays.
//!
//! A row is the pipeline's [`Report`] flattened (`compile_ms.lower` is `compile_ms_lower`,
//! `reference.psnr_db` is `reference_psnr_db`, `null` an empty field, an infinite PSNR `inf`), plus `peer`,
//! `stack_bound`, `runs`, `threads`, `status` and `error`.

use crate::compile_time::Lowering;
use crate::csv::{self, Table};
use crate::peers;
use crate::schema;
use crate::stats::Summary;
use anyhow::{bail, Context, Result};
use lalo_auto::table::CostTable;
use lalo_auto::CostTarget;
use lalo_backends::simt::model::PROFILES;
use lalo_backends::target::Device;
use lalo_raytrace::bvh::{self, Builder, SahParams};
use lalo_raytrace::pipeline::{self, Report, Shared};
use lalo_raytrace::reference::{self, Accel, Frame};
use lalo_raytrace::wide::WideBvh;
use lalo_raytrace::{hit_checksum, Bvh, Camera, Scene};
use std::collections::BTreeMap;
use std::time::Duration;

pub use lalo_raytrace::kernel::{StackElement, Traversal};
pub use lalo_raytrace::pipeline::{Backend, StackSize};
pub use lalo_raytrace::rays::{RayKind, RayOrder};

/// The choice lists of a sweep, parsed as `lalo bench render`'s flags take them.
pub use lalo_cli::choices::{
    parse_backends, parse_robust_choices, parse_stack_choices, render_backend, render_backends,
    Robust,
};

/// The render CSV's columns, defined in [`crate::schema`].
pub use crate::schema::{COLUMNS, EXTRA_COLUMNS, SIMT_COLUMNS};

/// A render sweep.
#[derive(Clone, Debug)]
pub struct RenderSweep {
    /// Scenes: `builtin:NAME` or files.
    pub scenes: Vec<String>,
    /// Image size.
    pub size: (u32, u32),
    /// Stack sizes.
    pub stacks: Vec<StackSize>,
    /// Lowerings, named or chosen by `--approach auto`.
    pub lowerings: Vec<Pick>,
    /// Kernel backends (not [`Backend::CpuRef`]).
    pub backends: Vec<Backend>,
    /// BVH builders: `median`, `sah`.
    pub builders: Vec<String>,
    /// Leaves hold fewer than this many triangles.
    pub leaf: u32,
    /// Whether to add the peers' rows.
    pub peers: bool,
    /// Timed runs per configuration (after one warm-up on the GPU).
    pub repeat: u32,
    /// Longest wait for one GPU submission.
    pub timeout: Duration,
    /// An adapter name substring (else `LALO_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
    /// Robustness choices (`auto`, `full`, `minimal`, feature lists, `full-LIST`); each is a
    /// configuration of its own ([`parse_robust_choices`]).
    pub robust: Vec<Robust>,
    /// Traversals; `stackless` runs once per lowering (it has no stack to size).
    pub traversals: Vec<Traversal>,
    /// What stack entries hold, each a configuration of its own (`node` for the `stack` traversal only).
    pub stack_elements: Vec<StackElement>,
    /// BVH widths the kernel walks (2, 4), each a configuration of its own (4 for the `stack` traversal
    /// with index entries only).
    pub bvh_widths: Vec<u32>,
    /// Ray kinds traced and timed, each a configuration of its own.
    pub rays: Vec<RayKind>,
    /// Ray orders, each a configuration of its own.
    pub ray_orders: Vec<RayOrder>,
    /// How scene files load (the most triangles a load may drop as degenerate).
    pub load: lalo_raytrace::LoadOptions,
    /// Where to write each kernel row's heatmaps (nodes visited, restarts for a short stack, and the
    /// mismatch overlay), if anywhere.
    pub heatmaps: Option<std::path::PathBuf>,
}

/// One lowering of a sweep's list: a named one, or the one `--approach auto` chooses for a cost target
/// (`None`: the row's backend's own, [`CostTarget::for_backend`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pick {
    /// This lowering.
    Named(Lowering),
    /// The lowering auto chooses for the built kernel.
    Auto(Option<CostTarget>),
}

impl std::fmt::Display for Pick {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Pick::Named(l) => write!(f, "{l}"),
            Pick::Auto(None) => f.write_str("auto"),
            Pick::Auto(Some(t)) => write!(f, "auto:{t}"),
        }
    }
}

/// The chooser of `--approach auto` for `target`: the built-in cost table's choice on a CPU target, the
/// SIMT model's on the render's inputs sample on a GPU one.
pub fn auto_chooser(target: CostTarget) -> pipeline::Chooser {
    pipeline::Chooser(std::sync::Arc::new(move |k, bounds, sample| {
        let decision = match target {
            CostTarget::Gpu(p) => lalo_auto::gpu::choose(k, p, &sample()?, bounds)?,
            t => lalo_auto::choose_by_table(k, t, &CostTable::builtin(), bounds)?,
        };
        Ok(decision.chosen)
    }))
}

/// Parses `median`, `sah` or `obvhs` into a builder (the first two with leaves of fewer than `leaf`
/// triangles).
pub fn builder(name: &str, leaf: u32) -> Result<Builder> {
    match name {
        "median" => Ok(Builder::Median { leaf_size: leaf }),
        "sah" => Ok(Builder::Sah(SahParams {
            max_leaf: leaf.saturating_sub(1),
            ..SahParams::default()
        })),
        "obvhs" => Ok(Builder::Obvhs),
        other => bail!("--builder: unknown builder `{other}`; known: median, sah, obvhs"),
    }
}

/// One row of the render table, a kernel configuration or a peer.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Row {
    /// Scene name.
    pub scene: String,
    /// Its triangles.
    pub triangles: usize,
    /// Triangles dropped at load as degenerate.
    pub dropped_triangles: usize,
    /// `median` or `sah` (the peers': their own builder, named in `peer`).
    pub bvh_builder: String,
    /// Nodes of lalo's BVH.
    pub bvh_nodes: usize,
    /// Its depth.
    pub bvh_depth: u32,
    /// The lowering's approach (empty for a peer).
    pub approach: String,
    /// The lowering's variant (empty for vector-locals and a peer).
    pub variant: String,
    /// `wgsl`, `spv`, `interp` or `cpu`.
    pub backend: String,
    /// The peer's name (empty for a kernel row).
    pub peer: String,
    /// The adapter: name, driver and device type, or the CPU and its threads.
    pub adapter: String,
    /// `stack`, `short-stack` or `stackless` (empty for a peer).
    pub traversal: String,
    /// `index` or `node` (empty for a peer).
    pub stack_element: String,
    /// Children per BVH node the kernel walks (empty for a peer).
    pub bvh_width: Option<u32>,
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
    /// Emission wall time (GPU backends).
    pub compile_ms_emit: Option<f64>,
    /// BVH build time (the peer's own for a peer).
    pub build_ms: Option<f64>,
    /// Run time.
    pub time: Option<Summary>,
    /// Million rays per second at the median.
    pub mrays_per_s: Option<f64>,
    /// CPU threads (peers, interp, native).
    pub threads: Option<usize>,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: Option<usize>,
    /// Mean BVH nodes visited per ray.
    pub nodes_visited_per_ray: Option<f64>,
    /// Mean triangles tested per ray.
    pub triangles_tested_per_ray: Option<f64>,
    /// Mean restarts from the root per ray.
    pub restarts_per_ray: Option<f64>,
    /// The instrumented kernel that counted: what it compiled in and both kernels' checksums.
    pub counters: Option<pipeline::CountersReport>,
    /// The kernel's reads proven in range.
    pub reads_in_range: Option<pipeline::ReadsReport>,
    /// FNV-1a of the per-pixel ids.
    pub hit_checksum: Option<u32>,
    /// Pixels whose id differs from the reference.
    pub reference_mismatch_pixels: Option<usize>,
    /// Their fraction.
    pub reference_mismatch_fraction: Option<f64>,
    /// Reference hits that are misses here.
    pub reference_holes: Option<usize>,
    /// Depth RMSE where both hit.
    pub reference_depth_rmse: Option<f64>,
    /// PSNR of the colours in dB, infinite for identical images (`None` for a peer: it shades nothing).
    pub reference_psnr_db: Option<f64>,
    /// Per robustness feature, `included` or `left_out` (empty for a peer).
    pub robust: BTreeMap<&'static str, &'static str>,
    /// Per robustness feature, why.
    pub robust_reason: BTreeMap<&'static str, String>,
    /// The `--robust` choice of the configuration (empty for a peer).
    pub robust_choice: String,
    /// `auto:TARGET` where `--approach auto` chose the row's lowering for that cost target, else empty.
    pub chosen_by: String,
    /// The rays traced and timed.
    pub rays: Option<pipeline::RaysReport>,
    /// Their comparison with the reference, ray by ray (a timed ray set only).
    pub ray_reference: Option<pipeline::RaysReference>,
    /// The stack depths they reached in the reference.
    pub stack_depth: Option<pipeline::StackDepth>,
    /// The SIMT model's counters (backend `simt`).
    pub simt: Option<pipeline::SimtReport>,
    /// `ok` or `error`.
    pub status: String,
    /// The error, if any.
    pub error: String,
}

impl Row {
    /// The row of a finished render: its report, the BVH's bound, the number of timed runs, CPU threads.
    pub fn from_report(r: &Report, stack_bound: u32, runs: u32, threads: Option<usize>) -> Row {
        let compile = r.compile_ms.unwrap_or_default();
        let reference = r.reference.as_ref();
        Row {
            scene: r.scene.clone(),
            triangles: r.triangles,
            dropped_triangles: r.dropped_triangles,
            bvh_builder: r.bvh_builder.unwrap_or_default().to_string(),
            bvh_nodes: r.bvh_nodes.unwrap_or_default(),
            bvh_depth: r.bvh_depth.unwrap_or_default(),
            approach: r.approach.clone().unwrap_or_default(),
            variant: r.variant.clone().unwrap_or_default(),
            backend: r.backend.to_string(),
            peer: String::new(),
            adapter: r.adapter.clone(),
            traversal: r.traversal.unwrap_or_default().to_string(),
            stack_element: r.stack_element.unwrap_or_default().to_string(),
            bvh_width: r.bvh_width,
            stack_size: r.stack_size,
            stack_bound,
            width: r.width,
            height: r.height,
            compile_ms_lower: compile.lower,
            compile_ms_simplify: compile.simplify,
            compile_ms_emit: compile.emit,
            build_ms: r.build_ms,
            time: Some(Summary {
                median: r.render_ms_median,
                min: r.render_ms_min,
                max: r.render_ms_max,
                runs: runs as usize,
            }),
            mrays_per_s: Some(r.mrays_per_s),
            threads,
            overflow_pixels: Some(r.overflow_pixels),
            nodes_visited_per_ray: r.nodes_visited_per_ray,
            triangles_tested_per_ray: r.triangles_tested_per_ray,
            restarts_per_ray: r.restarts_per_ray,
            counters: r.counters.clone(),
            reads_in_range: r.reads_in_range.clone(),
            hit_checksum: Some(r.hit_checksum),
            reference_mismatch_pixels: reference.map(|c| c.mismatch_pixels),
            reference_mismatch_fraction: reference.map(|c| c.mismatch_fraction),
            reference_holes: reference.map(|c| c.holes),
            reference_depth_rmse: reference.and_then(|c| c.depth_rmse),
            // The report's `null` PSNR is an infinite one (identical images).
            reference_psnr_db: reference.map(|c| c.psnr_db.unwrap_or(f64::INFINITY)),
            robust: r.robust.clone(),
            robust_reason: r.robust_reason.clone(),
            robust_choice: String::new(),
            chosen_by: String::new(),
            rays: Some(r.rays.clone()),
            ray_reference: r.ray_reference,
            stack_depth: r.stack_depth.clone(),
            simt: r.simt.clone(),
            status: "ok".into(),
            error: String::new(),
        }
    }

    /// The fields in [`COLUMNS`] order.
    pub fn fields(&self) -> Vec<String> {
        let s = self.simt.as_ref();
        let mut out = vec![
            self.scene.clone(),
            self.triangles.to_string(),
            self.dropped_triangles.to_string(),
            self.bvh_builder.clone(),
            self.bvh_nodes.to_string(),
            self.bvh_depth.to_string(),
            self.approach.clone(),
            self.variant.clone(),
            self.backend.clone(),
            self.peer.clone(),
            self.adapter.clone(),
            self.traversal.clone(),
            self.stack_element.clone(),
            csv::int(self.bvh_width),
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
            csv::float(self.nodes_visited_per_ray),
            csv::float(self.triangles_tested_per_ray),
            csv::float(self.restarts_per_ray),
            self.counters
                .as_ref()
                .map_or(String::new(), |c| c.compiled_in.join(" ")),
            csv::int(self.counters.as_ref().map(|c| c.timed_checksum)),
            csv::int(self.counters.as_ref().map(|c| c.instrumented_checksum)),
            csv::int(self.reads_in_range.as_ref().map(|r| r.reads)),
            csv::int(self.reads_in_range.as_ref().map(|r| r.proven)),
            self.reads_in_range
                .as_ref()
                .map_or(String::new(), |r| r.by_buffer.clone()),
            csv::int(self.hit_checksum),
            csv::int(self.reference_mismatch_pixels),
            csv::float(self.reference_mismatch_fraction),
            csv::int(self.reference_holes),
            csv::float(self.reference_depth_rmse),
            csv::float(self.reference_psnr_db),
        ];
        debug_assert_eq!(out.len(), schema::HEAD.len());
        let features = schema::robust_features();
        for f in &features {
            out.push(self.robust.get(f).map_or(String::new(), |v| v.to_string()));
        }
        for f in &features {
            out.push(self.robust_reason.get(f).cloned().unwrap_or_default());
        }
        out.push(self.robust_choice.clone());
        out.push(self.chosen_by.clone());
        let (r, c, d) = (
            self.rays.as_ref(),
            self.ray_reference.as_ref(),
            self.stack_depth.as_ref(),
        );
        out.extend([
            r.map_or(String::new(), |r| r.kind.clone()),
            r.map_or(String::new(), |r| r.order.to_string()),
            csv::int(r.map(|r| r.count)),
            csv::int(r.map(|r| r.primary_hits)),
            csv::int(r.map(|r| r.skipped)),
            csv::int(r.map(|r| r.hits)),
            csv::float(r.and_then(|r| r.primary_ms)),
            csv::int(r.map(|r| r.hit_checksum)),
            csv::int(c.map(|c| c.rays)),
            csv::int(c.map(|c| c.mismatch_rays)),
            csv::float(c.map(|c| c.mismatch_fraction)),
            csv::int(c.map(|c| c.holes)),
            csv::int(c.map(|c| c.extra_hits)),
            csv::float(c.and_then(|c| c.depth_rmse)),
            csv::int(d.map(|d| d.bound)),
            csv::int(d.map(|d| d.max)),
            csv::float(d.map(|d| d.mean)),
            d.map_or(String::new(), |d| {
                let h: Vec<String> = d.histogram.iter().map(u64::to_string).collect();
                h.join(" ")
            }),
        ]);
        out.extend(
            schema::SIMT_COUNTERS
                .iter()
                .map(|c| s.map_or(String::new(), c.field)),
        );
        for p in &PROFILES {
            let m = s.and_then(|s| s.modelled.iter().find(|m| m.profile == p.key));
            out.extend([
                csv::float(m.map(|m| m.ms)),
                csv::int(m.map(|m| m.registers)),
                m.map_or(String::new(), |m| m.registers_source.to_string()),
                csv::float(m.and_then(|m| m.sass_instructions_per_ray)),
                csv::float(m.and_then(|m| m.sass_local_per_ray)),
            ]);
            let c = m.and_then(|m| m.cache.as_ref());
            out.extend([
                csv::float(c.map(|c| c.ms)),
                csv::float(c.map(|c| c.l1_hit_rate)),
                csv::float(c.map(|c| c.l2_hit_rate)),
                csv::float(c.map(|c| c.l2_sectors_per_ray)),
                csv::float(c.map(|c| c.dram_sectors_per_ray)),
            ]);
        }
        out.extend([self.status.clone(), self.error.clone()]);
        out
    }
}

/// The CSV table of rows.
pub fn table(rows: &[Row]) -> Table {
    let mut t = Table::new(&COLUMNS);
    for r in rows {
        t.push(r.fields());
    }
    t
}

/// What a sweep reports as it goes.
pub trait Progress {
    /// A step starts (loading, building, a configuration, a step of the pipeline).
    fn step(&mut self, what: &str);
    /// A row is done.
    fn row(&mut self, row: &Row);
}

/// One scene with one BVH, the camera and the reference frame every configuration of them shares.
struct Prepared<'a> {
    spec: &'a str,
    scene: &'a Scene,
    bvh: Bvh,
    camera: Camera,
    reference: Frame,
}

impl Prepared<'_> {
    /// A row with what the scene and BVH say, before any render.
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

/// Runs the sweep, reporting steps and rows to `progress`.
pub fn sweep(cfg: &RenderSweep, progress: &mut dyn Progress) -> Result<Vec<Row>> {
    if cfg.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    if cfg.leaf < 2 {
        bail!(
            "--leaf {}: leaves must be allowed at least one triangle, so it must be at least 2",
            cfg.leaf
        );
    }
    if cfg.backends.contains(&Backend::CpuRef) {
        bail!("the f64 reference runs no kernel; it is the peer `lalo-ref`");
    }
    if let Some(dir) = &cfg.heatmaps {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--heatmaps {}: cannot create the folder", dir.display()))?;
    }
    let builders = cfg
        .builders
        .iter()
        .map(|name| builder(name, cfg.leaf))
        .collect::<Result<Vec<_>>>()?;
    let (w, h) = cfg.size;
    let mut rows = Vec::new();
    for spec in &cfg.scenes {
        progress.step(&format!("loading {spec}"));
        let (scene, _) = Scene::load_with(spec, &cfg.load)?;
        let camera = scene.view.unwrap_or_else(|| Camera::framing(&scene.bounds));
        let rays = if cfg.peers {
            peers::camera_rays(&camera, w, h)
        } else {
            Vec::new()
        };
        for b in &builders {
            progress.step(&format!("{}: building a {} BVH", scene.name, b.name()));
            let bvh = bvh::build(&scene, b)?;
            bvh::validate(&bvh, &scene)
                .context("the built BVH is invalid (a bug in the builder)")?;
            progress.step(&format!("{}: rendering the f64 reference", scene.name));
            let reference = reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h)?;
            let prep = Prepared {
                spec,
                scene: &scene,
                bvh,
                camera,
                reference,
            };
            // `auto` is the bound of the walk: the binary BVH's, or the 4-wide one's.
            let wide_bound = WideBvh::collapse(&prep.bvh).stack_bound(&prep.bvh);
            let bound_of = |w: u32| {
                if w == 4 {
                    wide_bound
                } else {
                    prep.bvh.stack_bound()
                }
            };
            let stacks_of = |w: u32| {
                let mut n: Vec<u32> = cfg
                    .stacks
                    .iter()
                    .map(|s| match s {
                        StackSize::Auto => bound_of(w),
                        StackSize::Fixed(n) => *n,
                    })
                    .collect();
                n.dedup();
                n
            };
            for lowering in &cfg.lowerings {
                let mut sized = Vec::new();
                for &t in &cfg.traversals {
                    for &e in &cfg.stack_elements {
                        if e != StackElement::Index && t != Traversal::Stack {
                            continue;
                        }
                        for &w in &cfg.bvh_widths {
                            if w == 4 && (t != Traversal::Stack || e != StackElement::Index) {
                                continue;
                            }
                            let n = stacks_of(w);
                            let n = if t.has_stack() { &n[..] } else { &n[..1] };
                            sized.extend(n.iter().map(|&s| (t, s, e, w)));
                        }
                    }
                }
                for (traversal, stack_n, element, width) in sized {
                    for &backend in &cfg.backends {
                        for robust in &cfg.robust {
                            for &rays in &cfg.rays {
                                for &order in &cfg.ray_orders {
                                    let row = configuration(
                                        &prep,
                                        cfg,
                                        lowering,
                                        (
                                            traversal,
                                            stack_n,
                                            element,
                                            (width, bound_of(width)),
                                            robust,
                                        ),
                                        (rays, order),
                                        backend,
                                        progress,
                                    );
                                    progress.row(&row);
                                    rows.push(row);
                                }
                            }
                        }
                    }
                }
            }
            if cfg.peers {
                for peer in peers::PEERS {
                    progress.step(&format!("{}: peer {peer}", prep.scene.name));
                    let row = peer_row(&prep, cfg, peer, &rays);
                    progress.row(&row);
                    rows.push(row);
                }
            }
        }
    }
    Ok(rows)
}

/// The row of one lowering at one stack size on one backend: a render of the shared pipeline.
fn configuration(
    prep: &Prepared,
    cfg: &RenderSweep,
    pick: &Pick,
    (traversal, stack, element, (width, bound), robust): (
        Traversal,
        u32,
        StackElement,
        (u32, u32),
        &Robust,
    ),
    (rays, ray_order): (RayKind, RayOrder),
    backend: Backend,
    progress: &mut dyn Progress,
) -> Row {
    let what = format!(
        "{} {} {traversal} N={stack} ({element}, BVH{width}) --robust {} --rays {rays} {} on {}",
        prep.scene.name,
        pick,
        robust.label,
        ray_order.name(),
        backend.name()
    );
    progress.step(&what);
    let (lowering, target) = match *pick {
        Pick::Named(l) => (Some(l), None),
        Pick::Auto(t) => (
            None,
            Some(t.or_else(|| CostTarget::for_backend(backend.name()))),
        ),
    };
    let chosen_by = match target {
        Some(Some(t)) => format!("auto:{t}"),
        Some(None) => "auto".to_string(),
        None => String::new(),
    };
    let choose = target.flatten().map(auto_chooser);
    let render = pipeline::RenderConfig {
        scene: prep.spec.to_string(),
        builder: Some(prep.bvh.builder),
        traversal,
        stack: StackSize::Fixed(stack),
        lowering,
        choose,
        simplify: true,
        backend,
        width: cfg.size.0,
        height: cfg.size.1,
        camera: Some(prep.camera),
        repeat: cfg.repeat,
        reference: true,
        bounds: None,
        load: cfg.load,
        robustness: robust.choice,
        adapter: cfg.adapter.clone(),
        timeout: cfg.timeout,
        warp_width: lalo_backends::simt::DEFAULT_WARP_WIDTH,
        // The study's model runs on ptxas's registers where ptxas is installed (the row says which).
        simt_registers: lalo_backends::simt::RegistersFrom::Ptxas,
        stack_element: element,
        bvh_width: width,
        rays,
        ray_order,
        counters: true,
    };
    let shared = Shared {
        bvh: Some(&prep.bvh),
        reference: Some(&prep.reference),
    };
    let outcome = if target == Some(None) {
        Err(anyhow::anyhow!(
            "--approach auto: the {} backend implies no cost target; give --target",
            backend.name()
        ))
    } else {
        pipeline::render_shared(&render, prep.scene, shared, &mut |step| {
            progress.step(&format!("{what}: {step}"))
        })
    };
    match outcome {
        Ok(o) => {
            // Every CPU target runs on rayon's pool.
            let cpu = backend
                .target()
                .is_some_and(|t| t.info().device == Device::Cpu);
            let threads = cpu.then(rayon::current_num_threads);
            let mut row = Row {
                robust_choice: robust.label.clone(),
                chosen_by,
                ..Row::from_report(&o.report, bound, cfg.repeat, threads)
            };
            if let Some(dir) = &cfg.heatmaps {
                if let Err(e) = write_heatmaps(dir, &row, &o, prep.scene) {
                    row.status = "error".into();
                    row.error = format!("{e:#}").lines().next().unwrap_or("").to_string();
                }
            }
            row
        }
        Err(e) => Row {
            robust_choice: robust.label.clone(),
            chosen_by,
            approach: lowering.map_or("auto", |l| l.family()).to_string(),
            variant: lowering
                .and_then(|l| l.variant())
                .unwrap_or_default()
                .to_string(),
            backend: backend.name().to_string(),
            traversal: traversal.name().to_string(),
            stack_element: element.name().to_string(),
            bvh_width: Some(width),
            stack_size: Some(stack),
            stack_bound: bound,
            status: "error".into(),
            error: format!("{e:#}").lines().next().unwrap_or("").to_string(),
            ..prep.base(cfg.size)
        },
    }
}

/// The file stem of a row's heatmaps: its configuration, one field after another.
pub fn heatmap_stem(row: &Row) -> String {
    let scene = match row.scene.strip_prefix("builtin:") {
        Some(name) => name.to_string(),
        None => std::path::Path::new(&row.scene)
            .file_stem()
            .map_or(row.scene.clone(), |s| s.to_string_lossy().into_owned()),
    };
    let lowering = if row.variant.is_empty() {
        row.approach.clone()
    } else {
        format!("{}-{}", row.approach, row.variant)
    };
    let rays = row.rays.as_ref().map_or("primary", |r| r.kind.as_str());
    let stem = format!(
        "{scene}_{}_{}_{}_{}_{lowering}_{}_{}_{rays}",
        row.bvh_builder,
        row.traversal,
        row.stack_element,
        row.stack_size.map_or("-".to_string(), |n| n.to_string()),
        row.backend,
        row.robust_choice,
    );
    stem.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_-".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Writes `STEM_nodes.png`, `STEM_triangles.png` (and `STEM_restarts.png` for a short stack) and `STEM_mismatch.png` of a
/// kernel row into `dir`, as `lalo render --shade` draws them; a ray set has no per-pixel counters, and
/// gets the mismatch overlay only.
fn write_heatmaps(
    dir: &std::path::Path,
    row: &Row,
    o: &pipeline::RenderOutcome,
    scene: &lalo_raytrace::Scene,
) -> Result<()> {
    use lalo_raytrace::heatmap;
    use lalo_raytrace::reference::write_png;
    let stem = heatmap_stem(row);
    let (w, h) = (o.report.width, o.report.height);
    if let Some(c) = &o.counters {
        let mut maps = vec![("nodes", &c.visits), ("triangles", &c.triangles)];
        if row.traversal == Traversal::ShortStack.name() {
            maps.push(("restarts", &c.restarts));
        }
        for (name, values) in maps {
            let m = heatmap::heatmap(values, w, h)?;
            write_png(
                &dir.join(format!("{stem}_{name}.png")),
                m.width,
                m.height,
                &m.rgba,
            )?;
        }
    }
    if let Some(reference) = &o.reference_pixels {
        let (rgba, _) = heatmap::mismatch_overlay(scene, &o.rgba, &reference.ids, &o.ids)?;
        write_png(&dir.join(format!("{stem}_mismatch.png")), w, h, &rgba)?;
    }
    Ok(())
}

/// The row of one peer on the prepared scene's camera rays.
fn peer_row(prep: &Prepared, cfg: &RenderSweep, peer: &str, rays: &[lalo_raytrace::Ray]) -> Row {
    let mut row = Row {
        backend: "cpu".into(),
        peer: peer.to_string(),
        adapter: format!("cpu ({} rayon threads)", rayon::current_num_threads()),
        ..prep.base(cfg.size)
    };
    let reference = &prep.reference;
    match peers::run_peer(
        peer,
        prep.scene,
        &prep.bvh,
        &prep.camera,
        cfg.size,
        rays,
        cfg.repeat,
    ) {
        Ok(p) => {
            let (fraction, rmse) =
                peers::agreement(&reference.ids, &reference.depth, &p.ids, &p.depth);
            let holes = reference
                .ids
                .iter()
                .zip(&p.ids)
                .filter(|(r, c)| **r != reference::MISS && **c == reference::MISS)
                .count();
            row.build_ms = Some(p.build_ms);
            row.time = Some(p.time);
            row.mrays_per_s = Some(p.mrays_per_s);
            row.threads = Some(p.threads);
            row.hit_checksum = Some(hit_checksum(&p.ids));
            row.reference_mismatch_pixels = Some((fraction * p.ids.len() as f64).round() as usize);
            row.reference_mismatch_fraction = Some(fraction);
            row.reference_holes = Some(holes);
            row.reference_depth_rmse = rmse;
        }
        Err(e) => {
            row.status = "error".into();
            row.error = format!("{e:#}");
        }
    }
    row
}
