//! What one render is asked to do: where it runs, the stack's length, and the whole configuration.

use anyhow::{anyhow, Result};
use lalo_backends::simt;
use lalo_backends::target::{Device, Target};
use lalo_ir::BoundsPolicy;
use lalo_passes::lower::Approach;
use std::time::Duration;

use crate::bvh::Builder;
use crate::camera::Camera;
use crate::kernel::{StackElement, Traversal};
use crate::rays::{RayKind, RayOrder};
use crate::robust::RobustChoice;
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

/// The function of a [`Chooser`]: the lowering of a built kernel under a bounds policy, or `None`. The
/// third argument builds a sample of the kernel's inputs on demand ([`SAMPLE_RAYS`] rays at most), for a
/// chooser that runs the kernel (the SIMT model's).
pub type ChooseFn = dyn Fn(
        &lalo_ir::Kernel,
        BoundsPolicy,
        &dyn Fn() -> Result<lalo_backends::inputs::Inputs>,
    ) -> Result<Option<Approach>>
    + Send
    + Sync;

/// The most rays of the inputs sample a [`Chooser`] is given: the camera's at a lower resolution (the same
/// view), or whole warps of 32 of a ray set, evenly spaced in traced order.
pub const SAMPLE_RAYS: usize = 16_384;

/// Decides the lowering of a built traversal kernel under the render's bounds policy (`None`: leave it as
/// it is), for `--approach auto`.
#[derive(Clone)]
pub struct Chooser(pub std::sync::Arc<ChooseFn>);

impl std::fmt::Debug for Chooser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Chooser")
    }
}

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
    /// The lowering of the traversal stack; `None` runs the kernel as built (or as `choose` decides).
    /// Ignored by cpu-ref.
    pub lowering: Option<Approach>,
    /// Where `lowering` is `None`: decides the lowering from the built kernel (`--approach auto`).
    pub choose: Option<Chooser>,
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
    /// Where the SIMT model's registers per thread come from (backend `simt`).
    pub simt_registers: simt::RegistersFrom,
    /// What the stack holds (`stack` traversal).
    pub stack_element: StackElement,
    /// Children per BVH node the kernel walks: 2, or 4 (the binary BVH collapsed, [`crate::wide`]).
    pub bvh_width: u32,
    /// The rays traced and timed: the camera's, or secondary rays from its hits.
    pub rays: RayKind,
    /// The order they are traced in.
    pub ray_order: RayOrder,
    /// Run the instrumented kernel once, untimed, beside the timed one, for the per-ray counters (nodes
    /// visited, triangles tested, restarts) and their heatmaps; the timed kernel never has them.
    pub counters: bool,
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
            choose: None,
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
            simt_registers: simt::RegistersFrom::Estimate,
            stack_element: StackElement::Index,
            bvh_width: 2,
            rays: RayKind::Primary,
            ray_order: RayOrder::Coherent,
            counters: true,
        }
    }
}

impl RenderConfig {
    /// Whether the timed pass traces a ray set from the `rays` input rather than the camera's rays.
    pub fn traces_ray_set(&self) -> bool {
        self.rays.is_secondary() || self.ray_order == RayOrder::Shuffled
    }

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
