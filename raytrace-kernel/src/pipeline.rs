//! The render pipeline `lalo render` and the benchmarks share: scene, BVH, kernel, lowering, emission, run,
//! decoding, comparison with the f64 reference, and the report.
//!
//! Steps and what is timed:
//! 1. Load the scene (or take a loaded one), build the BVH (`build_ms`, the builder's own timing) or take a
//!    built one ([`Shared`]).
//! 2. `--stack auto` is [`Bvh::stack_bound`], the exact bound; a given `N` is used as is.
//! 3. Build the kernel for that stack ([`traversal_kernel`]) and run the pass pipeline (`lower-locals(...)`,
//!    `simplify`); `compile_ms.lower` and `compile_ms.simplify` are the pass manager's [`PassTiming`]s.
//! 4. Emit WGSL or SPIR-V (`compile_ms.emit`), then one untimed warm-up and `repeat` timed dispatches; the
//!    render times are the runtime's (GPU timestamps where the adapter has them). The interpreter, the SIMT
//!    model and the f64 reference are timed by wall clock over `repeat` runs; the SIMT model's counters
//!    and modelled GPU times are the report's `simt`.
//! 5. Decode, mark overflowing pixels ([`OVERFLOW_RGBA`]), and with `reference` compare with the f64 renderer
//!    (or its frame rendered once, [`Shared`]).
//!
//! Bounds checks: every stack access of the kernel is guarded (a push only under `sp < N`, a pop only below
//! `sp <= N`), so each index is in range by construction and the default policy for the stack is
//! [`BoundsPolicy::Unchecked`]; [`RenderConfig::bounds`] overrides it. In the interpreter `unchecked` turns
//! an out-of-range access into an error, so an interpreter run of the unlowered or vector-locals kernel also
//! checks the claim. `expand-tuples` and `global-stack` compile the policy into the lowered code (no vector is
//! left for a backend to check); `vector-locals` leaves it to the backend.

use anyhow::{anyhow, bail, ensure, Context, Result};
use lalo_backends::gpu::ShaderInput;
use lalo_backends::inputs::Inputs;
use lalo_backends::simt::{self, model};
use lalo_backends::target::{Device, PrepareOptions, RunOptions as TargetRunOptions, Target};
use lalo_ir::{BoundsPolicy, Kernel, Module, Scalar};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::bvh::{self, Builder, Bvh};
use crate::camera::Camera;
use crate::kernel::{self, traversal_kernel, KernelConfig, Traversal, OVERFLOW_RGBA};
use crate::metrics::{compare, hit_checksum, Pixels};
use crate::reference::{self, Accel, Frame};
use crate::robust::{self, Decisions};
use crate::scene::{LoadOptions, Scene};

/// Where a render runs: the traversal kernel on a target of the target list (handed in by the caller,
/// which chooses from `lalo-targets`), or the f64 reference renderer.
#[derive(Clone, Copy)]
pub enum Backend {
    /// The traversal kernel on this target.
    Kernel(&'static dyn Target),
    /// The f64 CPU reference renderer (no kernel).
    CpuRef,
}

impl Backend {
    /// The reference renderer's name on the command line and in reports.
    pub const CPU_REF: &'static str = "cpu-ref";

    /// The name on the command line and in the report: the target's, or `cpu-ref`.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Kernel(t) => t.info().name,
            Backend::CpuRef => Backend::CPU_REF,
        }
    }

    /// The target the kernel runs on (`None` for the reference renderer).
    pub fn target(self) -> Option<&'static dyn Target> {
        match self {
            Backend::Kernel(t) => Some(t),
            Backend::CpuRef => None,
        }
    }

    /// Whether it runs on a GPU.
    pub fn is_gpu(self) -> bool {
        self.target()
            .is_some_and(|t| t.info().device == Device::Gpu)
    }
}

impl PartialEq for Backend {
    fn eq(&self, other: &Backend) -> bool {
        self.name() == other.name()
    }
}

impl Eq for Backend {}

impl std::fmt::Debug for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The traversal stack's length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StackSize {
    /// The exact bound of the BVH ([`Bvh::stack_bound`]): never overflows.
    Auto,
    /// This many entries; below the bound some pixels may overflow (and are marked).
    Fixed(u32),
}

impl StackSize {
    /// Parses `auto` or a number.
    pub fn parse(s: &str) -> Result<StackSize> {
        match s.trim() {
            "auto" => Ok(StackSize::Auto),
            n => n.parse().map(StackSize::Fixed).map_err(|_| {
                anyhow!("--stack `{s}`: expected `auto` or a number of entries, e.g. 16")
            }),
        }
    }
}

pub use crate::robust::{RobustChoice, Robustness};

/// Everything one render needs.
#[derive(Clone, Debug)]
pub struct RenderConfig {
    /// `builtin:NAME` or a scene file (used by [`render`]; [`render_scene`] takes a loaded scene).
    pub scene: String,
    /// The BVH builder; `None` tests every triangle for every ray (cpu-ref only, small scenes).
    pub builder: Option<Builder>,
    /// How the kernel walks the BVH (ignored by cpu-ref).
    pub traversal: Traversal,
    /// The traversal stack's length (the ring's for `short-stack`; unused by `stackless`).
    pub stack: StackSize,
    /// The lowering of the traversal stack; `None` runs the kernel as built. Ignored by cpu-ref.
    pub lowering: Option<Approach>,
    /// Whether `simplify` runs after the lowering.
    pub simplify: bool,
    /// Where to render.
    pub backend: Backend,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The camera; `None` frames the scene ([`Camera::framing`]).
    pub camera: Option<Camera>,
    /// Timed runs (at least 1); GPU runs have one untimed warm-up before them.
    pub repeat: u32,
    /// Compare with the f64 reference renderer.
    pub reference: bool,
    /// The bounds policy of stack accesses; `None` is `unchecked`, sound for the guarded kernel.
    pub bounds: Option<BoundsPolicy>,
    /// How loading `scene` treats degenerate triangles (used by [`render`]).
    pub load: LoadOptions,
    /// The kernel's robustness features: `auto` (decided per scene and camera, [`crate::robust`]) or a set.
    pub robustness: RobustChoice,
    /// A substring of the adapter's name (else `LALO_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
    /// Longest wait for one GPU submission.
    pub timeout: Duration,
    /// Lanes per warp of the SIMT model (backend `simt`).
    pub warp_width: u32,
}

impl RenderConfig {
    /// A robust render of `scene` at `width` x `height` on `backend`, with the median builder (leaves of
    /// fewer than 30 triangles), `--stack auto`, no lowering (simplify after one), the framing camera and
    /// one run.
    pub fn new(
        scene: impl Into<String>,
        backend: Backend,
        width: u32,
        height: u32,
    ) -> RenderConfig {
        RenderConfig {
            scene: scene.into(),
            builder: Some(Builder::Median { leaf_size: 30 }),
            traversal: Traversal::Stack,
            stack: StackSize::Auto,
            lowering: None,
            simplify: true,
            backend,
            width,
            height,
            camera: None,
            repeat: 1,
            reference: false,
            bounds: None,
            load: LoadOptions::default(),
            robustness: RobustChoice::Auto,
            adapter: None,
            timeout: Duration::from_secs(120),
            warp_width: simt::DEFAULT_WARP_WIDTH,
        }
    }
}

impl RenderConfig {
    /// The bounds policy of the stack's accesses: the one given, else `unchecked` (the kernel guards them).
    pub fn bounds_policy(&self) -> BoundsPolicy {
        self.bounds.unwrap_or(BoundsPolicy::Unchecked)
    }

    /// The camera a render of `scene` uses: the given one, else the scene's own view, else the framing one.
    pub fn camera_for(&self, scene: &Scene) -> Camera {
        self.camera
            .or(scene.view)
            .unwrap_or_else(|| Camera::framing(&scene.bounds))
    }
}

/// Compile times in milliseconds; a step that did not run is `None`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CompileMs {
    /// The `lower-locals` passes.
    pub lower: Option<f64>,
    /// The `simplify` passes.
    pub simplify: Option<f64>,
    /// Emitting WGSL or SPIR-V.
    pub emit: Option<f64>,
}

/// The comparison with the f64 reference, as reported.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceReport {
    /// Pixels whose triangle id differs from the reference's.
    pub mismatch_pixels: usize,
    /// Their fraction of all pixels.
    pub mismatch_fraction: f64,
    /// Pixels the reference hits and this render misses.
    pub holes: usize,
    /// RMS depth difference over pixels both hit (`null` if none).
    pub depth_rmse: Option<f64>,
    /// PSNR of the shaded image in dB (`null` when the images are identical: the PSNR is infinite).
    pub psnr_db: Option<f64>,
}

/// The report of one render, with the keys (and key order) README.md documents.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The scene's name.
    pub scene: String,
    /// Its triangles.
    pub triangles: usize,
    /// Triangles dropped at load as degenerate in f64.
    pub dropped_triangles: usize,
    /// `median` or `sah`; `null` for brute force.
    pub bvh_builder: Option<&'static str>,
    /// Nodes of the BVH.
    pub bvh_nodes: Option<usize>,
    /// Nodes on its longest root-to-leaf path.
    pub bvh_depth: Option<u32>,
    /// The lowering's approach; `null` when the kernel ran as built or on cpu-ref.
    pub approach: Option<String>,
    /// The expand-tuples variant or global-stack layout (defaults filled in); `null` for vector-locals.
    pub variant: Option<String>,
    /// `wgsl`, `spv`, `interp`, `cpu-ref` or `simt`.
    pub backend: &'static str,
    /// The adapter (name, driver, device type) or the CPU and its threads.
    pub adapter: String,
    /// `stack`, `short-stack` or `stackless`; `null` for cpu-ref.
    pub traversal: Option<&'static str>,
    /// Stack entries of the kernel (0 for `stackless`; for cpu-ref: the BVH's bound).
    pub stack_size: Option<u32>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Compile times; `null` for cpu-ref.
    pub compile_ms: Option<CompileMs>,
    /// BVH build time.
    pub build_ms: Option<f64>,
    /// Median render time over the timed runs.
    pub render_ms_median: f64,
    /// Fastest timed run.
    pub render_ms_min: f64,
    /// Slowest timed run.
    pub render_ms_max: f64,
    /// Million primary rays per second at the median.
    pub mrays_per_s: f64,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: usize,
    /// Mean BVH nodes visited per ray (internal nodes whose children were tested, leaves whose triangles
    /// were); `null` for cpu-ref.
    pub nodes_visited_per_ray: Option<f64>,
    /// Mean restarts from the root per ray (`short-stack`; 0 otherwise); `null` for cpu-ref.
    pub restarts_per_ray: Option<f64>,
    /// FNV-1a of the per-pixel triangle ids ([`hit_checksum`]).
    pub hit_checksum: u32,
    /// The comparison with the f64 reference; `null` unless asked for.
    pub reference: Option<ReferenceReport>,
    /// Per robustness feature (by name), `included` or `left_out` (all `left_out` for cpu-ref).
    pub robust: BTreeMap<&'static str, &'static str>,
    /// Per robustness feature, why it was included or left out.
    pub robust_reason: BTreeMap<&'static str, String>,
    /// The SIMT model's counters and modelled times; only for the `simt` backend (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simt: Option<SimtReport>,
}

/// Sectors of 32 bytes per ray, by kind, as reported.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SectorsReport {
    /// BVH node reads.
    pub nodes: f64,
    /// Triangle reads (vertices and triangle ids).
    pub triangles: f64,
    /// The global-stack scratch buffer, reads and writes.
    pub scratch: f64,
    /// Local arrays in local memory, reads and writes.
    pub local: f64,
    /// The output buffers.
    pub outputs: f64,
    /// All of them.
    pub total: f64,
}

/// The modelled frame time on one GPU profile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelledReport {
    /// The profile's key ([`model::PROFILES`]).
    pub profile: &'static str,
    /// The modelled frame time in milliseconds.
    pub ms: f64,
    /// The issue term.
    pub issue_ms: f64,
    /// The memory term.
    pub memory_ms: f64,
    /// The occupancy on this profile's SM.
    pub occupancy: f64,
}

/// What the SIMT model counted over one frame ([`lalo_backends::simt`] states the rules).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimtReport {
    /// Lanes per warp.
    pub warp_width: u32,
    /// Warps launched.
    pub warps: u64,
    /// Warp instructions issued.
    pub instructions: u64,
    /// Warp instructions per ray (pixel).
    pub instructions_per_ray: f64,
    /// Active lanes / warp width over the issued instructions.
    pub efficiency: f64,
    /// Warp memory instructions.
    pub memory_instructions: u64,
    /// Sectors per ray by kind.
    pub sectors_per_ray: SectorsReport,
    /// Live 32-bit registers per lane (the liveness estimate).
    pub registers: u32,
    /// Words per lane of local arrays in local memory.
    pub local_words: u32,
    /// Occupancy on the study's SM (65,536 registers, 2,048 threads, 8-register granularity).
    pub occupancy: f64,
    /// The modelled time on each profile, in [`model::PROFILES`] order.
    pub modelled: Vec<ModelledReport>,
}

impl SimtReport {
    /// The report of a run of the traversal kernel (inputs `nodes`, `triangles`, `triangle_ids`) over
    /// `rays` pixels.
    pub fn new(run: &simt::SimtRun, k: &Kernel, rays: f64) -> SimtReport {
        let c = &run.counters;
        let input = |name: &str| {
            k.input_index(name)
                .and_then(|i| c.sectors.inputs.get(i as usize))
                .copied()
                .unwrap_or(0) as f64
        };
        let per = |x: f64| x / rays;
        let s = &c.sectors;
        SimtReport {
            warp_width: c.warp_width,
            warps: c.warps,
            instructions: c.instructions,
            instructions_per_ray: per(c.instructions as f64),
            efficiency: c.efficiency(),
            memory_instructions: c.memory_instructions,
            sectors_per_ray: SectorsReport {
                nodes: per(input("nodes")),
                triangles: per(input("triangles") + input("triangle_ids")),
                scratch: per(s.scratch() as f64),
                local: per(s.local() as f64),
                outputs: per(s.outputs as f64),
                total: per(s.total() as f64),
            },
            registers: run.registers.live_words,
            local_words: run.registers.local_words,
            occupancy: model::occupancy(&run.registers, &model::STUDY_SM).fraction,
            modelled: model::PROFILES
                .iter()
                .map(|p| {
                    let e = model::estimate(c, &run.registers, p);
                    ModelledReport {
                        profile: p.key,
                        ms: e.ms,
                        issue_ms: e.issue_ms,
                        memory_ms: e.memory_ms,
                        occupancy: e.occupancy.fraction,
                    }
                })
                .collect(),
        }
    }
}

impl Report {
    /// The report as pretty-printed JSON with a final newline.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serialises") + "\n"
    }
}

/// A finished render: the report and the per-pixel results.
#[derive(Clone, Debug)]
pub struct RenderOutcome {
    /// The report.
    pub report: Report,
    /// Triangle id per pixel (row-major, top row first), [`reference::MISS`] for a miss.
    pub ids: Vec<u32>,
    /// Hit distance per pixel, +inf for a miss.
    pub depth: Vec<f64>,
    /// RGBA8 per pixel; overflowing pixels are [`OVERFLOW_RGBA`].
    pub rgba: Vec<u8>,
    /// Whether each pixel's traversal overflowed the stack.
    pub overflow: Vec<bool>,
}

impl RenderOutcome {
    /// Writes the image as a PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        reference::write_png(path, self.report.width, self.report.height, &self.rgba)
    }

    /// The per-pixel results as [`Pixels`].
    pub fn pixels(&self) -> Pixels<'_> {
        Pixels {
            ids: &self.ids,
            depth: &self.depth,
            rgba: &self.rgba,
        }
    }
}

/// Loads `cfg.scene` and renders it (see [`render_scene`]).
pub fn render(cfg: &RenderConfig) -> Result<RenderOutcome> {
    render_with(cfg, &mut |_| {})
}

/// As [`render`], reporting each step to `progress`.
pub fn render_with(cfg: &RenderConfig, progress: &mut dyn FnMut(&str)) -> Result<RenderOutcome> {
    progress(&format!("loading {}", cfg.scene));
    let (scene, load) = Scene::load_with(&cfg.scene, &cfg.load)?;
    progress(&format!("loaded: {load}"));
    render_scene(cfg, &scene, progress)
}

/// The kernel after the pass pipeline, with what the report says about it.
struct Compiled {
    kernel: Kernel,
    approach: Option<String>,
    variant: Option<String>,
    lower_ms: Option<f64>,
    simplify_ms: Option<f64>,
}

/// What a backend produced: outputs in the reference's form plus timing.
struct Ran {
    ids: Vec<u32>,
    depth: Vec<f64>,
    rgba: Vec<u8>,
    overflow: Vec<bool>,
    /// Nodes visited and restarts per pixel, from the kernel's counters.
    counters: Option<(Vec<u32>, Vec<u32>)>,
    /// Median, min and max render time in milliseconds.
    times_ms: (f64, f64, f64),
    emit_ms: Option<f64>,
    adapter: String,
    simt: Option<SimtReport>,
}

/// What a caller that renders one scene many times (the benchmarks) makes once, for [`render_shared`].
#[derive(Clone, Copy, Debug, Default)]
pub struct Shared<'a> {
    /// The scene's BVH, used instead of building one from `cfg.builder` (its builder is reported).
    pub bvh: Option<&'a Bvh>,
    /// The f64 reference frame of this scene, BVH, camera and image size, compared with when
    /// `cfg.reference` instead of rendering it again.
    pub reference: Option<&'a Frame>,
}

/// Renders the loaded `scene` as `cfg` says (`cfg.scene` is not read), reporting each step to `progress`.
/// A GPU target opens the adapter of `cfg.adapter` once per process.
pub fn render_scene(
    cfg: &RenderConfig,
    scene: &Scene,
    progress: &mut dyn FnMut(&str),
) -> Result<RenderOutcome> {
    render_shared(cfg, scene, Shared::default(), progress)
}

/// As [`render_scene`], with the BVH and reference frame of `shared` where given.
pub fn render_shared(
    cfg: &RenderConfig,
    scene: &Scene,
    shared: Shared,
    progress: &mut dyn FnMut(&str),
) -> Result<RenderOutcome> {
    let (width, height) = (cfg.width, cfg.height);
    ensure!(
        width > 0 && height > 0,
        "the image size must be positive, got {width}x{height}"
    );
    ensure!(cfg.repeat >= 1, "repeat must be at least 1");
    if cfg.builder.is_none() && shared.bvh.is_none() && cfg.backend != Backend::CpuRef {
        bail!(
            "brute force (no BVH) exists only in the f64 reference (cpu-ref); the {} backend runs the \
             BVH traversal kernel",
            cfg.backend.name()
        );
    }
    if let Some(f) = shared.reference {
        ensure!(
            (f.width, f.height) == (width, height),
            "the shared reference frame is {}x{}, the render {width}x{height}",
            f.width,
            f.height
        );
    }
    let camera = cfg.camera_for(scene);

    let built;
    let bvh = match (shared.bvh, &cfg.builder) {
        (Some(bvh), _) => Some(bvh),
        (None, None) => None,
        (None, Some(builder)) => {
            progress(&format!(
                "building a {} BVH over {} triangles",
                builder.name(),
                scene.triangles.len()
            ));
            let bvh = bvh::build(scene, builder)?;
            bvh::validate(&bvh, scene)
                .context("the built BVH is invalid (a bug in the builder)")?;
            let s = &bvh.stats;
            progress(&format!(
                "built: {} nodes, {} leaves, depth {}, {}..{} triangles per leaf (mean {:.1}), stack bound {}, \
                 {:.1} ms",
                s.nodes,
                s.leaves,
                s.depth,
                s.leaf_min,
                s.leaf_max,
                s.leaf_mean,
                bvh.stack_bound(),
                s.build_ms
            ));
            built = bvh;
            Some(&built)
        }
    };

    let mut decisions: Decisions = robust::Feature::ALL
        .iter()
        .map(|f| {
            let d = robust::Decision {
                status: "left_out",
                reason: "the f64 reference runs no kernel".into(),
            };
            (f.name(), d)
        })
        .collect();
    let (ran, compiled, stack) = match cfg.backend {
        Backend::CpuRef => {
            let accel = bvh.map_or(Accel::BruteForce, Accel::Bvh);
            (
                run_reference(cfg, scene, accel, &camera, progress)?,
                None,
                bvh.map(Bvh::stack_bound),
            )
        }
        Backend::Kernel(target) => {
            let bvh = bvh.expect("checked above: kernel backends have a BVH");
            let (kcfg, why) = kernel_config(cfg, scene, bvh, &camera)?;
            decisions = why;
            let stack = kcfg.stack;
            let compiled = compile(cfg, &kcfg, progress)?;
            check_scratch(&compiled.kernel, stack, width, height)?;
            let inputs = kernel::view_inputs(&kcfg, bvh, scene, &camera, width, height)?;
            let outputs = run_on(target, cfg, &compiled.kernel, &inputs, progress)?;
            (outputs, Some(compiled), Some(stack))
        }
    };

    let mut ran = ran;
    // The kernel marks overflow itself; marking here as well keeps the image honest whatever a backend did.
    for (px, &o) in ran.rgba.chunks_exact_mut(4).zip(&ran.overflow) {
        if o {
            px.copy_from_slice(&OVERFLOW_RGBA.to_le_bytes());
        }
    }
    let overflow_pixels = ran.overflow.iter().filter(|&&o| o).count();

    let reference = if cfg.reference {
        let rendered;
        let want = match shared.reference {
            Some(frame) => frame,
            None => {
                progress("rendering the f64 reference for comparison");
                let accel = bvh.map_or(Accel::BruteForce, Accel::Bvh);
                rendered = reference::render(scene, accel, &camera, width, height)?;
                &rendered
            }
        };
        let c = compare(
            want.pixels(),
            Pixels {
                ids: &ran.ids,
                depth: &ran.depth,
                rgba: &ran.rgba,
            },
        )?;
        Some(ReferenceReport {
            mismatch_pixels: c.mismatch_pixels,
            mismatch_fraction: c.mismatch_fraction,
            holes: c.holes,
            depth_rmse: c.depth_rmse,
            psnr_db: Some(c.psnr_db).filter(|p| p.is_finite()),
        })
    } else {
        None
    };

    let times = ran.times_ms;
    let pixels = f64::from(width) * f64::from(height);
    let (approach, variant, compile_ms) = match compiled {
        None => (None, None, None),
        Some(c) => (
            c.approach,
            c.variant,
            Some(CompileMs {
                lower: c.lower_ms,
                simplify: c.simplify_ms,
                emit: ran.emit_ms,
            }),
        ),
    };
    let report = Report {
        scene: scene.name.clone(),
        triangles: scene.triangles.len(),
        dropped_triangles: scene.dropped_triangles,
        bvh_builder: bvh.map(|b| b.builder.name()),
        bvh_nodes: bvh.map(|b| b.stats.nodes),
        bvh_depth: bvh.map(|b| b.stats.depth),
        approach,
        variant,
        backend: cfg.backend.name(),
        adapter: ran.adapter,
        traversal: compile_ms.map(|_| cfg.traversal.name()),
        stack_size: stack,
        width,
        height,
        compile_ms,
        build_ms: bvh.map(|b| b.stats.build_ms),
        render_ms_median: times.0,
        render_ms_min: times.1,
        render_ms_max: times.2,
        mrays_per_s: pixels / (times.0 * 1e3),
        overflow_pixels,
        nodes_visited_per_ray: ran.counters.as_ref().map(|c| mean(&c.0)),
        restarts_per_ray: ran.counters.as_ref().map(|c| mean(&c.1)),
        hit_checksum: hit_checksum(&ran.ids),
        reference,
        robust: decisions.iter().map(|(f, d)| (*f, d.status)).collect(),
        robust_reason: decisions.into_iter().map(|(f, d)| (f, d.reason)).collect(),
        simt: ran.simt.take(),
    };
    Ok(RenderOutcome {
        report,
        ids: ran.ids,
        depth: ran.depth,
        rgba: ran.rgba,
        overflow: ran.overflow,
    })
}

/// Median, min and max of at least one sample.
fn stats(samples: &[f64]) -> (f64, f64, f64) {
    let s = lalo_backends::gpu::Stats::of(samples);
    (s.median, s.min, s.max)
}

/// The mean of per-pixel counts.
fn mean(counts: &[u32]) -> f64 {
    counts.iter().map(|&c| f64::from(c)).sum::<f64>() / counts.len().max(1) as f64
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The kernel's configuration for `cfg` on `bvh`: the stack (`auto` resolved; 0 for `stackless`), checked
/// against the traversal, and the robustness features with why each was chosen for `scene` and `camera`.
fn kernel_config(
    cfg: &RenderConfig,
    scene: &Scene,
    bvh: &Bvh,
    camera: &Camera,
) -> Result<(KernelConfig, Decisions)> {
    let stack = match (cfg.traversal, cfg.stack) {
        (Traversal::Stackless, _) => 0,
        (_, StackSize::Auto) => bvh.stack_bound(),
        (_, StackSize::Fixed(n)) => n,
    };
    if cfg.traversal == Traversal::ShortStack {
        ensure!(
            stack >= 1,
            "--traversal short-stack needs a stack of at least 1 entry"
        );
        ensure!(
            bvh.stats.depth <= kernel::MAX_TRAIL_DEPTH,
            "the BVH is {} levels deep; the short stack's restart trail has room for {}",
            bvh.stats.depth,
            kernel::MAX_TRAIL_DEPTH
        );
    }
    let (r, why) = robust::resolve(cfg.robustness, scene, camera, cfg.width, cfg.height);
    let kcfg = KernelConfig {
        traversal: cfg.traversal,
        stack,
        robust_inverse: r.robust_inverse,
        ize_padding: r.ize_padding,
        watertight: r.watertight,
        rebase: r.rebase,
        exact_edges: r.exact_edges,
        plane_distance: r.plane_distance,
        fused_fma: cfg.backend.target().is_some_and(|t| t.info().fused_fma),
    };
    Ok((kcfg, why))
}

/// The traversal kernel compiled for a GPU backend, with the inputs of one camera: what a caller that keeps
/// the kernel on the device (`lalo view`) needs.
#[derive(Debug)]
pub struct GpuKernel {
    /// The kernel after the pass pipeline.
    pub kernel: Kernel,
    /// Its WGSL or SPIR-V.
    pub shader: ShaderInput,
    /// What it was built for.
    pub config: KernelConfig,
    /// Its inputs for the camera it was prepared with (rebased at its eye when `config.rebase`).
    pub inputs: lalo_backends::inputs::Inputs,
    /// The point the inputs are relative to (the eye, rebased; else the origin): later cameras' eyes are
    /// given relative to it ([`kernel::camera_params_at`]).
    pub origin: glam::DVec3,
    /// Each robustness feature's status and reason.
    pub decisions: Decisions,
    /// The lowering's approach and variant, as the report names them.
    pub approach: Option<String>,
    /// See `approach`.
    pub variant: Option<String>,
    /// Lowering, simplify and emit times.
    pub compile_ms: CompileMs,
}

/// Builds, lowers and emits the traversal kernel of `cfg` (backend `wgsl` or `spv`) for `bvh` over `scene`,
/// with its inputs for `camera`.
pub fn gpu_kernel(
    cfg: &RenderConfig,
    scene: &Scene,
    bvh: &Bvh,
    camera: &Camera,
) -> Result<GpuKernel> {
    ensure!(
        cfg.backend.is_gpu(),
        "the {} backend does not run on a GPU",
        cfg.backend.name()
    );
    let (config, decisions) = kernel_config(cfg, scene, bvh, camera)?;
    let compiled = compile(cfg, &config, &mut |_| {})?;
    check_scratch(&compiled.kernel, config.stack, cfg.width, cfg.height)?;
    let inputs = kernel::view_inputs(&config, bvh, scene, camera, cfg.width, cfg.height)?;
    let target = cfg.backend.target().expect("checked above: a GPU target");
    let t = Instant::now();
    let shader = target
        .shader(&compiled.kernel, &prepare_options(cfg))
        .expect("a GPU target writes a shader")
        .map_err(|e| anyhow!("{}: {e}", target.info().name))?;
    let emit = ms_since(t);
    Ok(GpuKernel {
        kernel: compiled.kernel,
        shader,
        config,
        inputs,
        origin: if config.rebase {
            camera.eye
        } else {
            glam::DVec3::ZERO
        },
        decisions,
        approach: compiled.approach,
        variant: compiled.variant,
        compile_ms: CompileMs {
            lower: compiled.lower_ms,
            simplify: compiled.simplify_ms,
            emit: Some(emit),
        },
    })
}

/// Builds the kernel with a stack of `stack` entries and runs the pass pipeline over it.
fn compile(
    cfg: &RenderConfig,
    kcfg: &KernelConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<Compiled> {
    let stack = kcfg.stack;
    progress(&format!(
        "building the traversal kernel ({}, stack {stack})",
        cfg.traversal
    ));
    let k = traversal_kernel(kcfg)?;
    let Some(lowering) = cfg.lowering else {
        return Ok(Compiled {
            kernel: k,
            approach: None,
            variant: None,
            lower_ms: None,
            simplify_ms: None,
        });
    };
    let pipeline = if cfg.simplify {
        lowering.pipeline(cfg.bounds_policy())
    } else {
        lowering.lower_pipeline(cfg.bounds_policy())
    };
    progress(&format!("compiling: {pipeline}"));
    let module = Module { kernels: vec![k] };
    let (module, timings) = run_pipeline(&pipeline, module, &RunOptions::default(), &mut |_| {})
        .with_context(|| format!("pipeline `{pipeline}`"))?;
    let kernel = module
        .kernels
        .into_iter()
        .next()
        .context("the pass pipeline returned no kernel")?;
    let (mut lower, mut simplify) = (None::<f64>, None::<f64>);
    for (p, t) in pipeline.passes.iter().zip(&timings) {
        let ms = t.wall.as_secs_f64() * 1e3;
        let slot = match p.pass.info().name {
            "lower-locals" => &mut lower,
            "simplify" => &mut simplify,
            _ => continue,
        };
        *slot = Some(slot.unwrap_or(0.0) + ms);
    }
    Ok(Compiled {
        kernel,
        approach: Some(lowering.family().to_string()),
        variant: lowering.variant().map(str::to_string),
        lower_ms: lower,
        simplify_ms: simplify,
    })
}

/// Checks that a global-stack scratch buffer is exactly pixels x N words (N = max(stack, 1), the length of
/// the stack vector).
fn check_scratch(k: &Kernel, stack: u32, width: u32, height: u32) -> Result<()> {
    let Some(s) = k.scratch else {
        return Ok(());
    };
    let n = stack.max(1);
    let pixels = u64::from(width) * u64::from(height);
    ensure!(
        s.elem == Scalar::U32 && s.per_invocation == n && s.bytes(pixels) == pixels * u64::from(n) * 4,
        "the lowered kernel reserves {} {} elements of scratch per pixel; the stack has {n} entries \
         (a bug in the lowering)",
        s.per_invocation,
        s.elem
    );
    Ok(())
}

fn from_frame(
    f: kernel::KernelFrame,
    times_ms: (f64, f64, f64),
    emit_ms: Option<f64>,
    adapter: String,
) -> Ran {
    Ran {
        depth: f.depth(),
        ids: f.ids,
        rgba: f.rgba,
        overflow: f.overflow,
        counters: Some((f.visits, f.restarts)),
        times_ms,
        emit_ms,
        adapter,
        simt: None,
    }
}

fn run_reference(
    cfg: &RenderConfig,
    scene: &Scene,
    accel: Accel,
    camera: &Camera,
    progress: &mut dyn FnMut(&str),
) -> Result<Ran> {
    let mut times = Vec::with_capacity(cfg.repeat as usize);
    let mut frame = None;
    for run in 1..=cfg.repeat {
        progress(&format!(
            "rendering on the f64 reference, run {run} of {}",
            cfg.repeat
        ));
        let t = Instant::now();
        frame = Some(reference::render(
            scene, accel, camera, cfg.width, cfg.height,
        )?);
        times.push(ms_since(t));
    }
    let f = frame.expect("repeat >= 1");
    Ok(Ran {
        overflow: vec![false; f.ids.len()],
        counters: None,
        ids: f.ids,
        depth: f.depth,
        rgba: f.rgba,
        times_ms: stats(&times),
        emit_ms: None,
        simt: None,
        adapter: format!(
            "cpu (f64 reference, {} rayon threads)",
            reference::worker_threads()
        ),
    })
}

/// How the render's kernel is prepared on its target.
fn prepare_options(cfg: &RenderConfig) -> PrepareOptions {
    PrepareOptions {
        bounds: cfg.bounds_policy(),
        fuel: None,
        warp_width: cfg.warp_width,
        adapter: cfg.adapter.clone(),
    }
}

/// Prepares the kernel on `target` (its emit or compile time is the report's `compile_ms.emit`) and runs
/// it: `cfg.repeat` timed runs, after one untimed warm-up where the target compiles (an interpreter's
/// warm-up would measure nothing).
fn run_on(
    target: &dyn Target,
    cfg: &RenderConfig,
    k: &Kernel,
    inputs: &Inputs,
    progress: &mut dyn FnMut(&str),
) -> Result<Ran> {
    let name = target.info().name;
    progress(&format!("preparing the kernel for {name}"));
    let prepared = target
        .prepare(k, &prepare_options(cfg))
        .map_err(|e| anyhow!("{name}: {e}"))?;
    let warmup = u32::from(!target.info().interpreted);
    progress(&format!(
        "rendering on {name}: {warmup} warm-up and {} timed run{}",
        cfg.repeat,
        if cfg.repeat == 1 { "" } else { "s" }
    ));
    let opts = TargetRunOptions {
        warmup,
        repeats: cfg.repeat,
        timeout: cfg.timeout,
    };
    let run = prepared
        .run(inputs, &opts)
        .map_err(|e| anyhow!("{name}: {e}"))?;
    let t = run.time_ms;
    let mut ran = from_frame(
        kernel::decode(&run.outputs)?,
        (t.median, t.min, t.max),
        (!target.info().interpreted).then(|| prepared.compile_ms()),
        run.device,
    );
    if let Some(simt) = &run.simt {
        let rays = f64::from(cfg.width) * f64::from(cfg.height);
        ran.simt = Some(SimtReport::new(simt, k, rays));
    }
    Ok(ran)
}
