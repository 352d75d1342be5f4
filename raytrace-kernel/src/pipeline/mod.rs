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
//!
//! `config.rs` holds what a render is asked to do, `lower.rs` the kernel's build and pass pipeline,
//! `run.rs` the runs on a target or the reference, `report.rs` what is reported.
//!
//! [`traversal_kernel`]: crate::kernel::traversal_kernel
//! [`BoundsPolicy::Unchecked`]: lalo_ir::BoundsPolicy::Unchecked

mod config;
mod lower;
mod ray_pass;
mod report;
mod run;

pub use config::{Backend, ChooseFn, Chooser, RenderConfig, StackSize, SAMPLE_RAYS};
pub use lower::{gpu_kernel, gpu_ray_kernel, resolve_lowering, walks, GpuKernel, Walk};
pub use ray_pass::{RaysReference, StackDepth};
pub use report::{
    CacheReport, CompileMs, CountersReport, ModelledReport, RaysReport, ReadsReport,
    ReferencePixels, ReferenceReport, RenderOutcome, Report, SectorsReport, ShadeReport,
    SimtReport,
};

use anyhow::{bail, ensure, Context, Result};
use lalo_ir::Kernel;
use std::time::Instant;

use crate::bvh::{self, Bvh};
use crate::camera::Camera;
use crate::kernel::{self, KernelConfig, PixelCounters, StackElement, Traversal, OVERFLOW_RGBA};
use crate::metrics::{compare, hit_checksum, Pixels};
use crate::reference::{self, Accel, Frame};
use crate::robust::{self, Decisions};
use crate::scene::Scene;
use crate::wide::WideBvh;

use lower::{camera_sample, check_scratch, lower_kernel};
use ray_pass::{compare_hits, compare_rays, kernel_pass, reference_pass};
use run::{instrument, run_on, run_reference};

use crate::rays::{self, RayKind, RayOrder, RaySet};
use crate::reference::MISS;

pub use crate::robust::{RobustChoice, Robustness};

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
    /// The lowering run, as resolved (`--approach auto`'s choice).
    lowering: Option<lalo_passes::Approach>,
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
    /// The instrumented kernel's counters per pixel (or per ray).
    counters: Option<PixelCounters>,
    /// The instrumented kernel beside the timed one.
    instrumented: Option<CountersReport>,
    /// The SIMT model's active-lane fraction of each invocation's warp (backend `simt`).
    warp_efficiency: Option<Vec<f32>>,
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
                "built: {s}, stack bound {}, {:.1} ms",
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
    // With a ray set timed, the camera's pass runs once, for the primary hits.
    let once;
    let primary_cfg = if cfg.traces_ray_set() {
        once = RenderConfig {
            repeat: 1,
            ..cfg.clone()
        };
        &once
    } else {
        cfg
    };
    let mut kcfg_used = None;
    let (ran, compiled, stack) = match cfg.backend {
        Backend::CpuRef => {
            let accel = bvh.map_or(Accel::BruteForce, Accel::Bvh);
            (
                run_reference(primary_cfg, scene, accel, &camera, progress)?,
                None,
                bvh.map(Bvh::stack_bound),
            )
        }
        Backend::Kernel(target) => {
            let bvh = bvh.expect("checked above: kernel backends have a BVH");
            let (kcfg, why) = kernel_config(cfg, scene, bvh, &camera)?;
            decisions = why;
            kcfg_used = Some(kcfg);
            let stack = kcfg.stack;
            let sample = || camera_sample(&kcfg, bvh, scene, &camera, width, height);
            let compiled = lower_kernel(cfg, &kcfg, &sample, progress)?;
            check_scratch(&compiled.kernel, &kcfg, width, height)?;
            let inputs = kernel::view_inputs(&kcfg, bvh, scene, &camera, width, height)?;
            let pixels = f64::from(width) * f64::from(height);
            let mut outputs = run_on(
                target,
                primary_cfg,
                &compiled.kernel,
                &inputs,
                pixels,
                progress,
            )?;
            if cfg.counters && !cfg.traces_ray_set() {
                let run = &mut outputs;
                instrument(
                    target, cfg, &kcfg, &compiled, &inputs, pixels, run, progress,
                )?;
            }
            (outputs, Some(compiled), Some(stack))
        }
    };

    let mut ran = ran;
    let primary_ms = ran.times_ms.0;
    let per_pixel = !cfg.traces_ray_set();
    let traced = if cfg.traces_ray_set() {
        let frame_origin = match kcfg_used {
            Some(k) if k.rebase => camera.eye,
            _ => glam::DVec3::ZERO,
        };
        let kind = cfg.rays.resolved(scene, &camera);
        let set = RaySet::for_frame(
            kind,
            cfg.ray_order,
            scene,
            &camera,
            width,
            height,
            &ran.ids,
            &ran.depth,
            frame_origin,
        )?;
        let pass = match (cfg.backend, kcfg_used) {
            (Backend::Kernel(target), Some(k)) => {
                let bvh = bvh.expect("checked above: kernel backends have a BVH");
                kernel_pass(target, cfg, &k, bvh, scene, &camera, &set, progress)?
            }
            _ => {
                progress(&format!(
                    "tracing {} {} rays on the f64 reference",
                    set.len(),
                    set.kind.name()
                ));
                reference_pass(scene, bvh, &set, cfg.repeat)?
            }
        };
        (ran.rgba, ran.overflow) = rays::frame_image(
            &set,
            scene,
            (width, height),
            (&ran.ids, &ran.overflow),
            (&pass.ids, &pass.overflow),
        );
        if !kind.is_secondary() {
            ran.ids.clone_from(&pass.ids);
            ran.depth.clone_from(&pass.t);
        }
        Some((set, pass))
    } else {
        None
    };
    // The kernel marks overflow itself; marking here as well keeps the image honest whatever a backend did.
    for (px, &o) in ran.rgba.chunks_exact_mut(4).zip(&ran.overflow) {
        if o {
            px.copy_from_slice(&OVERFLOW_RGBA.to_le_bytes());
        }
    }
    let overflow_pixels = ran.overflow.iter().filter(|&&o| o).count();

    let mut stack_depth = None;
    let mut ray_reference = None;
    let mut reference_pixels = None;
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
        let bound = bvh.map_or(0, Bvh::stack_bound);
        // A secondary kind's image is compared with the one the reference's hits of the same rays make.
        let mut want_rgba = None;
        ray_reference = match &traced {
            Some((set, pass)) => {
                let computed;
                let want_rays = match (cfg.backend, &pass.depth) {
                    (Backend::CpuRef, Some(_)) => pass,
                    _ => {
                        progress("tracing the rays on the f64 reference for comparison");
                        computed = reference_pass(scene, bvh, set, 1)?;
                        &computed
                    }
                };
                if let (Some(d), 2) = (&want_rays.depth, cfg.bvh_width) {
                    stack_depth = Some(StackDepth::of(d, bound));
                }
                if set.kind.is_secondary() {
                    want_rgba = Some(rays::image(
                        set,
                        scene,
                        width,
                        height,
                        &want.ids,
                        &want_rays.ids,
                    ));
                }
                Some(compare_rays(set, want_rays, pass))
            }
            None => {
                if bvh.is_some() && cfg.bvh_width == 2 {
                    stack_depth = Some(StackDepth::of(&want.stack_depth, bound));
                }
                reference_pixels = Some(ReferencePixels {
                    ids: want.ids.clone(),
                    stack_depth: want.stack_depth.clone(),
                });
                Some(compare_hits(
                    false,
                    (&want.ids, &want.depth),
                    (&ran.ids, &ran.depth),
                ))
            }
        };
        let c = compare(
            Pixels {
                rgba: want_rgba.as_deref().unwrap_or(&want.rgba),
                ..want.pixels()
            },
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

    let pixels = f64::from(width) * f64::from(height);
    let primary_hits = ran.ids.iter().filter(|&&id| id != MISS).count();
    let (compiled, emit_ms, rays_traced, rays_report) = match traced {
        Some((set, mut pass)) => {
            ran.times_ms = pass.times_ms;
            ran.adapter = std::mem::take(&mut pass.adapter);
            ran.simt = pass.simt.take();
            ran.counters = pass.counters.take();
            ran.instrumented = pass.instrumented.take();
            let report = RaysReport {
                kind: set.kind.to_string(),
                order: set.order.name(),
                count: set.len(),
                primary_hits,
                skipped: set.skipped,
                hits: pass.ids.iter().filter(|&&id| id != MISS).count(),
                primary_ms: Some(primary_ms),
                hit_checksum: hit_checksum(&pass.ids),
            };
            (
                pass.compiled.or(compiled),
                pass.emit_ms,
                set.len() as f64,
                report,
            )
        }
        None => {
            let report = RaysReport {
                kind: RayKind::Primary.to_string(),
                order: RayOrder::Coherent.name(),
                count: width as usize * height as usize,
                primary_hits,
                skipped: 0,
                hits: primary_hits,
                primary_ms: None,
                hit_checksum: hit_checksum(&ran.ids),
            };
            (compiled, ran.emit_ms, pixels, report)
        }
    };
    let times = ran.times_ms;
    let reads = compiled.as_ref().map(|c| reads_in_range(&c.kernel));
    let (approach, variant, compile_ms) = match compiled {
        None => (None, None, None),
        Some(c) => (
            c.approach,
            c.variant,
            Some(CompileMs {
                lower: c.lower_ms,
                simplify: c.simplify_ms,
                emit: emit_ms,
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
        stack_element: compile_ms.map(|_| cfg.stack_element.name()),
        bvh_width: compile_ms.map(|_| cfg.bvh_width),
        stack_size: stack,
        width,
        height,
        compile_ms,
        build_ms: bvh.map(|b| b.stats.build_ms),
        render_ms_median: times.0,
        render_ms_min: times.1,
        render_ms_max: times.2,
        mrays_per_s: rays_traced / (times.0 * 1e3),
        overflow_pixels,
        nodes_visited_per_ray: ran.counters.as_ref().map(|c| mean(&c.visits)),
        triangles_tested_per_ray: ran.counters.as_ref().map(|c| mean(&c.triangles)),
        restarts_per_ray: ran.counters.as_ref().map(|c| mean(&c.restarts)),
        counters: ran.instrumented.take(),
        reads_in_range: reads,
        hit_checksum: hit_checksum(&ran.ids),
        reference,
        robust: decisions.iter().map(|(f, d)| (*f, d.status)).collect(),
        robust_reason: decisions.into_iter().map(|(f, d)| (f, d.reason)).collect(),
        rays: rays_report,
        ray_reference,
        stack_depth,
        simt: ran.simt.take(),
        shade: None,
    };
    Ok(RenderOutcome {
        report,
        ids: ran.ids,
        depth: ran.depth,
        rgba: ran.rgba,
        overflow: ran.overflow,
        counters: if per_pixel { ran.counters } else { None },
        warp_efficiency: if per_pixel { ran.warp_efficiency } else { None },
        reference_pixels,
    })
}

/// The reads in `k` and how many its inputs' facts prove in range.
fn reads_in_range(k: &Kernel) -> ReadsReport {
    let reads = lalo_ir::range::Prover::new(k).reads();
    let by_buffer: Vec<String> = reads
        .iter()
        .zip(&k.inputs)
        .filter(|(r, _)| r.reads > 0)
        .map(|(r, i)| {
            format!(
                "{} {}/{} (min_len {})",
                r.buffer, r.proven, r.reads, i.min_len
            )
        })
        .collect();
    ReadsReport {
        reads: reads.iter().map(|r| r.reads).sum(),
        proven: reads.iter().map(|r| r.proven).sum(),
        by_buffer: by_buffer.join(", "),
    }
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
        (_, StackSize::Auto) if cfg.bvh_width == 4 => WideBvh::collapse(bvh).stack_bound(bvh),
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
    ensure!(
        cfg.stack_element == StackElement::Index || cfg.traversal == Traversal::Stack,
        "--stack-element {} is for --traversal stack; {} keeps node indices",
        cfg.stack_element,
        cfg.traversal
    );
    let kcfg = r.configure(KernelConfig {
        traversal: cfg.traversal,
        stack_element: cfg.stack_element,
        bvh_width: cfg.bvh_width,
        fused_fma: cfg.backend.target().is_some_and(|t| t.info().fused_fma),
        ..KernelConfig::new(stack)
    });
    Ok((kcfg, why))
}
