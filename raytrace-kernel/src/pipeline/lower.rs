//! The traversal kernel built and run through the pass pipeline, and emitted for a GPU that keeps it.

use anyhow::{anyhow, ensure, Context, Result};
use lalo_backends::gpu::ShaderInput;
use lalo_ir::{Kernel, Module, Scalar};
use lalo_passes::manager::{run_pipeline, RunOptions};
use std::time::Instant;

use crate::bvh::Bvh;
use crate::camera::Camera;
use crate::kernel::{self, traversal_kernel, KernelConfig, RaySource, Traversal};
use crate::rays::RaySet;
use crate::robust::Decisions;
use crate::scene::Scene;

use super::run::prepare_options;
use super::{kernel_config, ms_since, CompileMs, Compiled, RenderConfig};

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

/// The scene of `cfg` loaded, its BVH built and its camera, for a choice made before the render.
fn scene_for_auto(cfg: &RenderConfig) -> Result<(Scene, Bvh, Camera)> {
    let (scene, _) = Scene::load_with(&cfg.scene, &cfg.load)?;
    let builder = cfg
        .builder
        .ok_or_else(|| anyhow!("--approach auto needs a BVH: give a builder"))?;
    let bvh = crate::bvh::build(&scene, &builder)?;
    let camera = cfg.camera_for(&scene);
    Ok((scene, bvh, camera))
}

/// The lowering `cfg` renders with: its `lowering`, else what its chooser decides for the kernel that the
/// scene, BVH and camera of `cfg` give (the scene is loaded and the BVH built for it), else none.
pub fn resolve_lowering(cfg: &RenderConfig) -> Result<Option<lalo_passes::Approach>> {
    let (Some(choose), None) = (&cfg.choose, cfg.lowering) else {
        return Ok(cfg.lowering);
    };
    let (scene, bvh, camera) = scene_for_auto(cfg)?;
    let (config, _) = kernel_config(cfg, &scene, &bvh, &camera)?;
    let k = traversal_kernel(&config)?;
    let sample = || camera_sample(&config, &bvh, &scene, &camera, cfg.width, cfg.height);
    (choose.0)(&k, cfg.bounds_policy(), &sample)
}

/// The camera's inputs at the largest resolution of `width / s` x `height / s` (integer `s`) that has at
/// most [`SAMPLE_RAYS`](super::config::SAMPLE_RAYS) pixels: the same view, for a chooser to run.
pub(super) fn camera_sample(
    config: &KernelConfig,
    bvh: &Bvh,
    scene: &Scene,
    camera: &Camera,
    width: u32,
    height: u32,
) -> Result<lalo_backends::inputs::Inputs> {
    let (w, h) = sample_size(width, height);
    kernel::view_inputs(config, bvh, scene, camera, w, h)
}

/// Inputs of a ray-set kernel (`config`'s rays from its `rays` input) holding the camera's rays at the
/// resolution of [`camera_sample`], in `cfg`'s order: a stand-in for a set not yet traced.
fn view_ray_sample(
    cfg: &RenderConfig,
    config: &KernelConfig,
    bvh: &Bvh,
    scene: &Scene,
    camera: &Camera,
) -> Result<lalo_backends::inputs::Inputs> {
    let origin = frame_origin(config, camera);
    let (w, h) = sample_size(cfg.width, cfg.height);
    let set = RaySet::primary(cfg.ray_order, camera, w, h, origin);
    let base = kernel::view_inputs(config, bvh, scene, camera, w, h)?;
    Ok(set.inputs(base, w))
}

/// One way `cfg`'s render could walk the BVH, built for a chooser: the kernel its timed pass runs with
/// this traversal and stack size (the ray set's kernel where it traces one), and a sample of its inputs.
#[derive(Debug)]
pub struct Walk {
    /// The traversal.
    pub traversal: Traversal,
    /// Its stack's entries (the ring's for a short stack).
    pub stack: u32,
    /// The kernel, before any lowering.
    pub kernel: Kernel,
    /// Its inputs for at most [`SAMPLE_RAYS`](super::config::SAMPLE_RAYS) rays: the camera's at a lower
    /// resolution (the same view), standing in for a ray set's.
    pub sample: lalo_backends::inputs::Inputs,
}

/// The [`Walk`] of `cfg` for each (traversal, stack size) of `walks`, or why it cannot be built for this
/// scene (a BVH deeper than a short stack's restart trail); the scene is loaded and the BVH built once.
pub fn walks(
    cfg: &RenderConfig,
    walks: &[(Traversal, super::StackSize)],
) -> Result<Vec<Result<Walk>>> {
    let (scene, bvh, camera) = scene_for_auto(cfg)?;
    Ok(walks
        .iter()
        .map(|&(traversal, stack)| {
            let cfg = RenderConfig {
                traversal,
                stack,
                ..cfg.clone()
            };
            let (config, _) = kernel_config(&cfg, &scene, &bvh, &camera)?;
            let (config, sample) = if cfg.traces_ray_set() {
                let config = KernelConfig {
                    rays: RaySource::Buffer,
                    query: cfg.rays.query(),
                    ..config
                };
                let sample = view_ray_sample(&cfg, &config, &bvh, &scene, &camera)?;
                (config, sample)
            } else {
                let sample = camera_sample(&config, &bvh, &scene, &camera, cfg.width, cfg.height)?;
                (config, sample)
            };
            Ok(Walk {
                traversal,
                stack: config.stack,
                kernel: traversal_kernel(&config)?,
                sample,
            })
        })
        .collect())
}

/// See [`camera_sample`].
fn sample_size(width: u32, height: u32) -> (u32, u32) {
    let (w, h) = (width.max(1), height.max(1));
    let s = (1..)
        .find(|s| (w / s).max(1) as usize * (h / s).max(1) as usize <= super::config::SAMPLE_RAYS)
        .expect("s = max(w, h) leaves one pixel");
    ((w / s).max(1), (h / s).max(1))
}

/// Builds, lowers and emits the traversal kernel of `cfg` (backend `wgsl` or `spv`) for `bvh` over `scene`,
/// with its inputs for `camera`: the timed kernel, or with `counters` the instrumented one
/// ([`KernelConfig::counters`]).
pub fn gpu_kernel(
    cfg: &RenderConfig,
    scene: &Scene,
    bvh: &Bvh,
    camera: &Camera,
    counters: bool,
) -> Result<GpuKernel> {
    ensure_vulkan(cfg)?;
    let (config, decisions) = kernel_config(cfg, scene, bvh, camera)?;
    let config = KernelConfig { counters, ..config };
    let sample = || camera_sample(&config, bvh, scene, camera, cfg.width, cfg.height);
    let compiled = lower_kernel(cfg, &config, &sample, &mut |_| {})?;
    check_scratch(&compiled.kernel, &config, cfg.width, cfg.height)?;
    let inputs = kernel::view_inputs(&config, bvh, scene, camera, cfg.width, cfg.height)?;
    emit_gpu(cfg, camera, config, decisions, compiled, inputs)
}

/// As [`gpu_kernel`], the kernel that traces a ray set of `cfg.rays` instead of the camera's rays (its
/// `rays` input, the kind's query), on a grid of `cfg.width` columns that holds `capacity` rays; its `rays`
/// input starts as padding (rays that meet nothing) for the caller to overwrite
/// ([`RaySet::buffer_on`](crate::rays::RaySet::buffer_on)).
pub fn gpu_ray_kernel(
    cfg: &RenderConfig,
    scene: &Scene,
    bvh: &Bvh,
    camera: &Camera,
    capacity: usize,
) -> Result<GpuKernel> {
    ensure_vulkan(cfg)?;
    let (config, decisions) = kernel_config(cfg, scene, bvh, camera)?;
    let config = KernelConfig {
        rays: RaySource::Buffer,
        query: cfg.rays.query(),
        ..config
    };
    // The view's rays stand in for the set's, which the caller makes later.
    let sample = || view_ray_sample(cfg, &config, bvh, scene, camera);
    let compiled = lower_kernel(cfg, &config, &sample, &mut |_| {})?;
    let origin = frame_origin(&config, camera);
    let empty = RaySet::primary(cfg.ray_order, camera, 0, 0, origin);
    let rows = capacity.div_ceil(cfg.width.max(1) as usize).max(1);
    let grid = (cfg.width.max(1), u32::try_from(rows)?);
    check_scratch(&compiled.kernel, &config, grid.0, grid.1)?;
    let base = kernel::view_inputs(&config, bvh, scene, camera, cfg.width, cfg.height)?;
    let mut inputs = empty.inputs(base, cfg.width);
    inputs.grid = grid;
    *inputs.buffers.last_mut().expect("the rays input") = empty.buffer_on(grid)?;
    emit_gpu(cfg, camera, config, decisions, compiled, inputs)
}

/// Refuses a backend that runs no shader on the Vulkan adapter.
fn ensure_vulkan(cfg: &RenderConfig) -> Result<()> {
    ensure!(
        cfg.backend.target().is_some_and(|t| t.info().vulkan),
        "the {} backend does not run a shader on the Vulkan adapter (the window shows wgsl or spv)",
        cfg.backend.name()
    );
    Ok(())
}

/// The point a kernel's inputs are relative to: the eye when rebased, else the origin.
fn frame_origin(config: &KernelConfig, camera: &Camera) -> glam::DVec3 {
    if config.rebase {
        camera.eye
    } else {
        glam::DVec3::ZERO
    }
}

/// Emits the compiled kernel for the Vulkan target of `cfg`.
fn emit_gpu(
    cfg: &RenderConfig,
    camera: &Camera,
    config: KernelConfig,
    decisions: Decisions,
    compiled: Compiled,
    inputs: lalo_backends::inputs::Inputs,
) -> Result<GpuKernel> {
    let target = cfg
        .backend
        .target()
        .expect("checked above: a Vulkan target");
    let t = Instant::now();
    let shader = target
        .shader(&compiled.kernel, &prepare_options(cfg))
        .ok_or_else(|| anyhow!("the {} target writes no shader", cfg.backend.name()))?
        .map_err(|e| anyhow!("{}: {e}", target.info().name))?;
    let emit = ms_since(t);
    Ok(GpuKernel {
        kernel: compiled.kernel,
        shader,
        config,
        inputs,
        origin: frame_origin(&config, camera),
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

/// Builds the kernel with a stack of `stack` entries and runs the pass pipeline over it; `sample` builds
/// the inputs sample a chooser runs the kernel on.
pub(super) fn lower_kernel(
    cfg: &RenderConfig,
    kcfg: &KernelConfig,
    sample: &dyn Fn() -> Result<lalo_backends::inputs::Inputs>,
    progress: &mut dyn FnMut(&str),
) -> Result<Compiled> {
    let stack = kcfg.stack;
    progress(&format!(
        "building the traversal kernel ({}, stack {stack})",
        cfg.traversal
    ));
    let k = traversal_kernel(kcfg)?;
    let lowering = match (cfg.lowering, &cfg.choose) {
        (Some(l), _) => Some(l),
        (None, Some(choose)) => (choose.0)(&k, cfg.bounds_policy(), sample)?,
        (None, None) => None,
    };
    let Some(lowering) = lowering else {
        return Ok(Compiled {
            kernel: k,
            lowering: None,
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
        lowering: Some(lowering),
        approach: Some(lowering.family().to_string()),
        variant: lowering.variant().map(str::to_string),
        lower_ms: lower,
        simplify_ms: simplify,
    })
}

/// Checks that a global-stack scratch buffer is exactly pixels x N x W words (N = max(stack, 1), the length
/// of the stack's vectors, W of them: one per word of a stack entry).
pub(super) fn check_scratch(
    k: &Kernel,
    kcfg: &KernelConfig,
    width: u32,
    height: u32,
) -> Result<()> {
    let Some(s) = k.scratch else {
        return Ok(());
    };
    let n = kcfg.stack.max(1) * kcfg.stack_words();
    let pixels = u64::from(width) * u64::from(height);
    // Workgroup-stack's memory is one workgroup's, whatever the image.
    let invocations = match s.layout {
        lalo_ir::ScratchLayout::Workgroup => u64::from(lalo_ir::WORKGROUP_INVOCATIONS),
        _ => pixels,
    };
    ensure!(
        s.elem == Scalar::U32
            && s.per_invocation == n
            && s.bytes(pixels) == invocations * u64::from(n) * 4,
        "the lowered kernel reserves {} {} elements of scratch per pixel; the stack has {n} words \
         (a bug in the lowering)",
        s.per_invocation,
        s.elem
    );
    Ok(())
}
