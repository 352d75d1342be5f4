//! The flags of lalo's commands and their value parsers, defined once.
//!
//! - [`SharedArgs`]: every render command (`lalo render`, `lalo view`, `lalo bench render`);
//!   [`SceneArgs`]: one render's scene and kernel (`lalo render`, `lalo view`), with its one conversion
//!   into a [`RenderConfig`]; [`ApproachArgs`]: every command that lowers a kernel.
//! - A typed parser for each flag: [`Choice`] for a value of a fixed list (clap [`ValueEnum`]s, the lists
//!   taken from where the libraries define them, one message for a value not in the list), [`FlagParser`]
//!   for the others (`WxH`, `auto` or N, a camera, a robustness choice, seconds).
//! - [`parse_command_line`]: a value a flag does not take is an error like any other (exit 1).
//!
//! A crate of their own, below both `lalo` and lalo-bench, so that the `lalo` binary's main job builds
//! without the benchmarks' dependencies.

pub mod auto;
pub mod choices;

use anyhow::{bail, Result};
use choices::{parse_robust_choices, Robust};
use clap::builder::{PossibleValue, TypedValueParser};
use clap::error::ErrorKind;
use clap::ValueEnum;
use lalo_auto::CostTarget;
use lalo_ir::{BoundsPolicy, Module, MAX_VEC_LEN};
use lalo_passes::lower::{Approach, LOWERINGS};
use lalo_passes::manager::{self, PassTiming, Pipeline, RunOptions};
use lalo_raytrace::bvh::{Builder, SahParams};
use lalo_raytrace::kernel::{StackElement, Traversal};
use lalo_raytrace::pipeline::{Backend, Chooser, RenderConfig, StackSize};
use lalo_raytrace::rays::{RayKind, RayOrder};
use lalo_raytrace::scene::LoadOptions;
use lalo_raytrace::Camera;
use std::ffi::OsStr;
use std::marker::PhantomData;
use std::process::ExitCode;
use std::sync::LazyLock;
use std::time::Duration;

/// `a, b or c`: the names of `T`'s values.
pub fn or_list<T: ValueEnum>() -> String {
    let names: Vec<String> = T::value_variants()
        .iter()
        .filter_map(|v| v.to_possible_value())
        .map(|p| p.get_name().to_string())
        .collect();
    match names.as_slice() {
        [init @ .., last] if !init.is_empty() => format!("{} or {last}", init.join(", ")),
        _ => names.concat(),
    }
}

/// The error for `value`, which is not one of `T`'s: "unknown WHAT `VALUE`: a, b or c".
pub fn unknown<T: ValueEnum>(what: &str, value: &str) -> String {
    format!("unknown {what} `{value}`: {}", or_list::<T>())
}

/// Parses a flag into `T`, reporting an unknown value as [`unknown`] does.
#[derive(Clone)]
pub struct Choice<T> {
    what: &'static str,
    _value: PhantomData<fn() -> T>,
}

impl<T> Choice<T> {
    /// A parser whose error calls the value a `what`, e.g. "bounds policy".
    pub fn new(what: &'static str) -> Choice<T> {
        Choice {
            what,
            _value: PhantomData,
        }
    }
}

impl<T: ValueEnum + Clone + Send + Sync + 'static> TypedValueParser for Choice<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<T, clap::Error> {
        let text = value.to_string_lossy();
        T::from_str(&text, false).map_err(|_| {
            clap::Error::raw(
                ErrorKind::InvalidValue,
                format!("{}\n", unknown::<T>(self.what, &text)),
            )
            .with_cmd(cmd)
        })
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            T::value_variants()
                .iter()
                .filter_map(ValueEnum::to_possible_value),
        ))
    }
}

/// A [`ValueEnum`] wrapping a library type whose values and names the library lists.
macro_rules! named_arg {
    ($(#[$doc:meta])* $arg:ident($inner:ty), $all:expr, $name:expr) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub struct $arg(pub $inner);

        impl ValueEnum for $arg {
            fn value_variants<'a>() -> &'a [Self] {
                static ALL: LazyLock<Vec<$arg>> =
                    LazyLock::new(|| $all.into_iter().map($arg).collect());
                &ALL
            }

            fn to_possible_value(&self) -> Option<PossibleValue> {
                let name: fn($inner) -> &'static str = $name;
                Some(PossibleValue::new(name(self.0)))
            }
        }
    };
}

named_arg!(
    /// `--approach`: an approach of `lower-locals`, as the lowering registry lists them, or `auto` or
    /// `tune` (chosen per kernel and target).
    ApproachArg(&'static str),
    Approach::APPROACHES.iter().copied().chain([AUTO, TUNE]),
    |a| a
);

/// `--approach auto`: the lowering chosen by the cost procedure of `lalo-auto`.
pub const AUTO: &str = "auto";

/// `--approach tune`: the lowering chosen by measuring every candidate.
pub const TUNE: &str = "tune";

/// What `--approach` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    /// No lowering: the source IR.
    None,
    /// This lowering.
    Fixed(Approach),
    /// Chosen by the cost procedure (`auto`).
    Auto,
    /// Chosen by measuring the candidates (`tune`).
    Tune,
}
named_arg!(
    /// `--variant`: a variant or layout of some approach, as the lowering registry lists them.
    VariantArg(&'static str),
    variants(),
    |v| v
);
named_arg!(
    /// `--simt-registers`: where the SIMT model's registers per thread come from.
    SimtRegistersArg(lalo_backends::simt::RegistersFrom),
    lalo_backends::simt::RegistersFrom::ALL,
    lalo_backends::simt::RegistersFrom::name
);
named_arg!(
    /// `--bounds`: a bounds policy.
    BoundsArg(BoundsPolicy),
    BoundsPolicy::ALL,
    BoundsPolicy::name
);
named_arg!(
    /// `lalo run --backend`: a target, as the target list names them.
    TargetArg(&'static str),
    lalo_targets::names(),
    |t| t
);
named_arg!(
    /// `lalo render --backend`: where a render runs.
    RenderBackendArg(Backend),
    choices::render_backends(),
    Backend::name
);
named_arg!(
    /// `--traversal`: how the kernel walks the BVH.
    TraversalArg(Traversal),
    Traversal::ALL,
    Traversal::name
);

/// Every approach's variants, in registry order, each name once.
fn variants() -> Vec<&'static str> {
    let mut out: Vec<&'static str> = Vec::new();
    for v in LOWERINGS.iter().filter_map(|l| l.choice.map(|(_, v)| v)) {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out
}

/// `--builder`: the BVH builder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum BuilderArg {
    /// Median split on the longest axis.
    Median,
    /// The surface area heuristic.
    Sah,
    /// The `obvhs` crate's PLOC BVH2, the tree of its `obvhs-bvh2` peer (`--leaf` does not apply).
    Obvhs,
}

impl BuilderArg {
    /// The name on the command line, `median`, `sah` or `obvhs`.
    pub fn name(self) -> &'static str {
        match self {
            BuilderArg::Median => "median",
            BuilderArg::Sah => "sah",
            BuilderArg::Obvhs => "obvhs",
        }
    }
}

/// `--shade`: the image, or a heatmap of one of the kernel's per-pixel counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ShadeArg {
    /// The shaded image.
    Normal,
    /// Nodes visited per pixel.
    Nodes,
    /// Triangles tested per pixel.
    Triangles,
    /// Short-stack restarts per pixel.
    Restarts,
    /// The deepest stack the f64 reference's walk reached per pixel.
    Stack,
    /// The image with the pixels whose triangle differs from the f64 reference's marked.
    Mismatch,
    /// The active-lane fraction (percent) of each pixel's warp under the SIMT model (--backend simt).
    SimtEfficiency,
}

impl ShadeArg {
    /// The heatmap shade it names.
    pub fn shade(self) -> lalo_raytrace::heatmap::Shade {
        use lalo_raytrace::heatmap::Shade;
        match self {
            ShadeArg::Normal => Shade::Normal,
            ShadeArg::Nodes => Shade::Nodes,
            ShadeArg::Triangles => Shade::Triangles,
            ShadeArg::Restarts => Shade::Restarts,
            ShadeArg::Stack => Shade::Stack,
            ShadeArg::Mismatch => Shade::Mismatch,
            ShadeArg::SimtEfficiency => Shade::SimtEfficiency,
        }
    }
}

/// The scene rendered when none is given.
pub const DEFAULT_SCENE: &str = "builtin:study";

/// The view of [`DEFAULT_SCENE`] when no camera is given: over the front right corner of the field, down
/// onto the spheres, the panel at the back in view. ([`Camera::framing`] fits the whole bounding box, which
/// leaves most of a 4:3 image empty for this flat scene.)
pub const DEFAULT_SCENE_CAMERA: &str = "eye=60,48,75;target=-3,0,-6;fov=40";

/// The most pixels an image may have.
pub const MAX_PIXELS: u64 = 1 << 28;

/// Parses a flag's text with a function whose error is the whole message (it names the flag, the value
/// and what is allowed), reported as a usage error of the command.
#[derive(Clone, Copy)]
pub struct FlagParser<T>(fn(&str) -> Result<T>);

impl<T> FlagParser<T> {
    /// A parser that calls `parse`.
    pub fn new(parse: fn(&str) -> Result<T>) -> FlagParser<T> {
        FlagParser(parse)
    }
}

impl<T: Clone + Send + Sync + 'static> TypedValueParser for FlagParser<T> {
    type Value = T;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &OsStr,
    ) -> Result<T, clap::Error> {
        (self.0)(&value.to_string_lossy()).map_err(|e| {
            clap::Error::raw(ErrorKind::ValueValidation, format!("{e:#}\n")).with_cmd(cmd)
        })
    }
}

/// `--size`: `WxH` with both sides positive and at most [`MAX_PIXELS`] pixels.
pub fn parse_size(s: &str) -> Result<(u32, u32)> {
    let parsed = s
        .split_once(['x', 'X'])
        .and_then(|(w, h)| Some((w.trim().parse::<u32>().ok()?, h.trim().parse::<u32>().ok()?)));
    match parsed {
        Some((w, h)) if w > 0 && h > 0 && u64::from(w) * u64::from(h) <= MAX_PIXELS => Ok((w, h)),
        _ => bail!(
            "--size `{s}`: expected WxH with positive sides and at most 2^28 pixels, e.g. 640x480"
        ),
    }
}

/// `--leaf`: at least 2 (leaves hold fewer than N triangles, so at least one).
pub fn parse_leaf(s: &str) -> Result<u32> {
    match s.trim().parse::<u32>() {
        Ok(n) if n >= 2 => Ok(n),
        Ok(n) => bail!("--leaf {n}: leaves must be allowed at least one triangle, so N >= 2"),
        Err(_) => bail!("--leaf `{s}`: expected a number of triangles N >= 2, e.g. 30"),
    }
}

/// `--stack`: `auto` or a number of entries from 0 to [`MAX_VEC_LEN`] (0 loses every push).
pub fn parse_stack(s: &str) -> Result<StackSize> {
    match s.trim() {
        "auto" => Ok(StackSize::Auto),
        n => match n.parse::<u32>() {
            Ok(n) if n <= MAX_VEC_LEN => Ok(StackSize::Fixed(n)),
            _ => bail!(
                "--stack `{s}`: expected `auto` or a number of entries from 0 to {MAX_VEC_LEN}, e.g. 16"
            ),
        },
    }
}

/// `--robust`: one choice, `auto`, `full`, `minimal`, a feature list or `full-LIST` (the sweep of
/// `lalo bench render` separates several with `;`).
pub fn parse_robust(s: &str) -> Result<Robust> {
    let mut choices = parse_robust_choices(s)?;
    match choices.len() {
        1 => Ok(choices.remove(0)),
        _ => bail!(
            "--robust `{s}`: expected one choice (`;` separates the choices of `lalo bench render`)"
        ),
    }
}

/// `--camera`: a view, or the one `lalo bench render` takes for every scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraArg {
    /// The SPEC syntax of [`Camera::parse`].
    Spec(Camera),
    /// `frame`: the scene's own view where it brings one, else one that frames it.
    Frame,
}

/// `--camera`: `frame`, or the SPEC syntax of [`Camera::parse`].
pub fn parse_camera(s: &str) -> Result<CameraArg> {
    if s.trim() == "frame" {
        return Ok(CameraArg::Frame);
    }
    Camera::parse(s)
        .map(CameraArg::Spec)
        .map_err(|e| anyhow::anyhow!("--camera `{s}`: {e:#}"))
}

/// `--timeout`: a positive number of seconds below a million.
pub fn parse_timeout(s: &str) -> Result<Duration> {
    match s.trim().parse::<f64>() {
        Ok(t) if t > 0.0 && t < 1e6 => Ok(Duration::from_secs_f64(t)),
        _ => bail!("--timeout `{s}`: expected a positive number of seconds, e.g. 120"),
    }
}

/// `--max-dropped`: a fraction from 0 to 1.
pub fn parse_fraction(s: &str) -> Result<f64> {
    match s.trim().parse::<f64>() {
        Ok(f) if (0.0..=1.0).contains(&f) => Ok(f),
        _ => bail!("--max-dropped `{s}`: expected a fraction from 0 to 1, e.g. 0.01"),
    }
}

/// `--repeat`: at least 1.
pub fn parse_repeat(s: &str) -> Result<u32> {
    at_least_one("--repeat", s)
}

/// `--bvh-width`: 2 or 4.
pub fn parse_bvh_width(s: &str) -> Result<u32> {
    match s.trim() {
        "2" => Ok(2),
        "4" => Ok(4),
        _ => bail!("--bvh-width `{s}`: expected 2 or 4"),
    }
}

/// `--stack-element`: `index` or `node`.
pub fn parse_stack_element(s: &str) -> Result<StackElement> {
    s.trim()
        .parse()
        .map_err(|e| anyhow::anyhow!("--stack-element: {e}"))
}

/// `--ray-order`: `coherent` or `shuffled`.
pub fn parse_ray_order(s: &str) -> Result<RayOrder> {
    s.trim()
        .parse()
        .map_err(|e| anyhow::anyhow!("--ray-order: {e}"))
}

/// `--frames`: at least 1.
pub fn parse_frames(s: &str) -> Result<u32> {
    at_least_one("--frames", s)
}

fn at_least_one(flag: &str, s: &str) -> Result<u32> {
    match s.trim().parse::<u32>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => bail!("{flag} `{s}`: expected a whole number, at least 1"),
    }
}

/// The flags every render command takes: `lalo render`, `lalo view` and `lalo bench render`.
#[derive(clap::Args, Clone, Debug)]
pub struct SharedArgs {
    /// Image size as WxH.
    #[arg(long, default_value = "640x480", value_parser = FlagParser::new(parse_size))]
    pub size: (u32, u32),
    /// Leaves hold fewer than N triangles (the median builder always splits larger nodes, SAH may stop earlier).
    #[arg(long, value_name = "N", default_value = "30", value_parser = FlagParser::new(parse_leaf))]
    pub leaf: u32,
    /// A substring of the Vulkan adapter's name (else LALO_ADAPTER, else the best adapter).
    #[arg(long)]
    pub adapter: Option<String>,
    /// Longest wait for one GPU submission, in seconds.
    #[arg(long, alias = "timeout-s", value_name = "SECONDS", default_value = "120",
          value_parser = FlagParser::new(parse_timeout))]
    pub timeout: Duration,
}

/// The scene and kernel of one render: the flags `lalo render` and `lalo view` share.
#[derive(clap::Args, Clone, Debug)]
pub struct SceneArgs {
    /// The scene: `builtin:NAME` or an .obj/.ply file (optionally .gz).
    #[arg(long, default_value = DEFAULT_SCENE)]
    pub scene: String,
    /// The lowering of the traversal stack (default for the kernel backends: vector-locals).
    #[command(flatten)]
    pub approach: ApproachArgs,
    /// Where to render: the kernel on a target of `lalo targets` (WGSL or lalo's SPIR-V on the best Vulkan
    /// adapter, the interpreter, native code, or the SIMT model with its counters and modelled GPU times in
    /// the report's `simt`), or `cpu-ref`, the f64 CPU reference renderer.
    #[arg(long, default_value = "wgsl", value_parser = Choice::<RenderBackendArg>::new("backend"))]
    pub backend: RenderBackendArg,
    /// The BVH builder.
    #[arg(long, default_value = "median", value_parser = Choice::<BuilderArg>::new("BVH builder"))]
    pub builder: BuilderArg,
    /// Traversal stack entries: `auto` (the exact bound of the BVH, never overflows) or N.
    #[arg(long, default_value = "auto", value_parser = FlagParser::new(parse_stack))]
    pub stack: StackSize,
    /// How the kernel walks the BVH: `stack` (a stack of --stack entries; a push onto a full one is lost
    /// and marks the pixel), `short-stack` (a ring of --stack entries and a restart trail: exact at every
    /// size) or `stackless` (a threaded BVH, no stack).
    #[arg(long, default_value = "stack", value_parser = Choice::<TraversalArg>::new("traversal"))]
    pub traversal: TraversalArg,
    /// Camera: `eye=x,y,z;target=x,y,z;up=x,y,z;fov=DEG`, `ortho;eye=...;target=...;up=...;height=H` or
    /// `frame` (the scene's own view, else one that frames it: what `lalo bench render` renders) (default:
    /// `frame`; for builtin:study, an overview of the field).
    #[arg(long, value_name = "SPEC", value_parser = FlagParser::new(parse_camera))]
    pub camera: Option<CameraArg>,
    /// What a stack entry holds (`--traversal stack`): `index` (the node's) or `node` (its whole record: box
    /// and children, eight words, pushed and popped together, so a popped node needs no memory read).
    #[arg(long, default_value = "index", value_parser = FlagParser::new(parse_stack_element))]
    pub stack_element: StackElement,
    /// Children per BVH node the kernel walks: 2 (the built BVH) or 4 (it collapsed into a 4-wide BVH;
    /// `--traversal stack` with index entries: children sorted by distance, an entry a child and its
    /// entry distance).
    #[arg(long, default_value = "2", value_parser = FlagParser::new(parse_bvh_width))]
    pub bvh_width: u32,
    /// The rays traced and timed: `primary` (the camera's), or rays from the primary hits: `ao` (ambient
    /// occlusion, any hit; `ao:samples=K,radius=R`), `diffuse` (one cosine-weighted bounce, closest hit) or
    /// `shadow` (towards a point light, any hit; `shadow:light=X,Y,Z`).
    #[arg(long, default_value = "primary", value_parser = FlagParser::new(RayKind::parse))]
    pub rays: RayKind,
    /// The order rays are traced in: `coherent` (pixel order) or `shuffled` (a fixed permutation of the
    /// rays across invocations).
    #[arg(long, default_value = "coherent", value_parser = FlagParser::new(parse_ray_order))]
    pub ray_order: RayOrder,
    /// Robustness features: `auto` (decided per scene and camera; the report says what and why), `full`,
    /// `minimal`, a list of safe-inverse, ize, watertight, rebase, exact-edges, plane-distance (exactly
    /// those), or `full-LIST` (every feature but those listed).
    #[arg(long, default_value = "auto", value_parser = FlagParser::new(parse_robust))]
    pub robust: Robust,
    /// Refuse a scene that loses more than this fraction of its triangles as degenerate (1 never refuses).
    #[arg(long, default_value_t = lalo_raytrace::scene::MAX_DROPPED_FRACTION,
          value_parser = FlagParser::new(parse_fraction))]
    pub max_dropped: f64,
    /// Image size, BVH leaves, adapter and GPU timeout.
    #[command(flatten)]
    pub shared: SharedArgs,
}

impl SceneArgs {
    /// The builder `--builder` and `--leaf` name.
    pub fn builder(&self) -> Builder {
        builder_of(self.builder, self.shared.leaf)
    }

    /// The render the flags describe; what they do not set is as [`RenderConfig::new`] sets it.
    pub fn render_config(&self) -> Result<RenderConfig> {
        let backend = self.backend.0;
        let lowering = if backend == Backend::CpuRef {
            if self.approach.approach.is_some() || self.approach.variant.is_some() {
                bail!("--approach and --variant lower the kernel; --backend cpu-ref renders without it, in f64");
            }
            None
        } else {
            match self.approach.selection()? {
                Selection::Auto | Selection::Tune => None,
                _ => Some(self.approach.lowering()?.unwrap_or(Approach::VectorLocals)),
            }
        };
        let (width, height) = self.shared.size;
        let mut cfg = RenderConfig::new(self.scene.clone(), backend, width, height);
        cfg.builder = Some(self.builder());
        cfg.traversal = self.traversal.0;
        cfg.stack = self.stack;
        cfg.lowering = lowering;
        let selection = self.approach.selection()?;
        if selection == Selection::Tune {
            bail!("--approach tune: lalo render does not tune; measure with `lalo run FILE --approach tune`, or use --approach auto");
        }
        if selection == Selection::Auto && self.approach.plan.is_some() {
            bail!(
                "--plan: lalo render does not read plan files yet (lalo compile and lalo run do)"
            );
        }
        if let (Selection::Auto, Backend::Kernel(target)) = (selection, backend) {
            let args = self.approach.clone();
            // The SIMT model chooses by running the kernel: on a sample of the render's rays.
            let runs_kernel = matches!(
                args.target.as_deref().map(CostTarget::parse).transpose()?,
                Some(CostTarget::Gpu(_))
            );
            cfg.choose = Some(Chooser(std::sync::Arc::new(move |k, bounds, sample| {
                let run_on = auto::RunOn {
                    target,
                    prepare: None,
                    runs: &lalo_targets::RunOptions::default(),
                };
                let inputs = runs_kernel.then(sample).transpose()?;
                auto::lowering_for(&args, k, bounds, inputs.as_ref(), Some(run_on))
            })));
        }
        cfg.simplify = !self.approach.no_simplify;
        cfg.camera = camera_of(self.camera, &self.scene)?;
        cfg.robustness = self.robust.choice;
        cfg.stack_element = self.stack_element;
        cfg.bvh_width = self.bvh_width;
        cfg.rays = self.rays;
        cfg.ray_order = self.ray_order;
        cfg.load = LoadOptions {
            max_dropped_fraction: self.max_dropped,
        };
        cfg.adapter = self.shared.adapter.clone();
        cfg.timeout = self.shared.timeout;
        Ok(cfg)
    }
}

/// The builder `arg` names with leaves of fewer than `leaf` triangles.
pub fn builder_of(arg: BuilderArg, leaf: u32) -> Builder {
    match arg {
        BuilderArg::Median => Builder::Median { leaf_size: leaf },
        BuilderArg::Sah => Builder::Sah(SahParams {
            max_leaf: leaf.saturating_sub(1),
            ..SahParams::default()
        }),
        BuilderArg::Obvhs => Builder::Obvhs,
    }
}

/// The camera given, else the default view of [`DEFAULT_SCENE`], else none (the scene's own).
pub fn camera_of(given: Option<CameraArg>, scene: &str) -> Result<Option<Camera>> {
    Ok(match (given, scene) {
        (Some(CameraArg::Spec(c)), _) => Some(c),
        (Some(CameraArg::Frame), _) => None,
        (None, DEFAULT_SCENE) => Some(Camera::parse(DEFAULT_SCENE_CAMERA)?),
        (None, _) => None,
    })
}

/// Flags that choose a lowering of local vectors.
#[derive(clap::Args, Clone, Debug)]
pub struct ApproachArgs {
    /// How local vectors are lowered (none: run the source IR).
    #[arg(long, value_parser = Choice::<ApproachArg>::new("approach"))]
    pub approach: Option<ApproachArg>,
    /// expand-tuples: linear, binary or cond-tree; global-stack: thread-major or interleaved; hybrid: where
    /// the entries outside the register window live, local or global.
    #[arg(long, value_parser = Choice::<VariantArg>::new("variant"))]
    pub variant: Option<VariantArg>,
    /// hybrid: how many entries of each vector stay in registers (1 to 16; default 4).
    #[arg(long, value_name = "K")]
    pub hybrid_k: Option<u8>,
    /// Do not run `simplify` after the lowering.
    #[arg(long)]
    pub no_simplify: bool,
    /// `--approach auto`: the target the lowering is chosen for: native, lavapipe, sm_86 or sm_90 (the
    /// SIMT model's GPU profiles); default: the one `--backend` runs on.
    #[arg(long, value_name = "TARGET")]
    pub target: Option<String>,
    /// `--approach auto`: use the choice this plan file holds for the kernel, target and grid (written by
    /// `--approach tune --plan FILE`), where it holds one; `tune`: add the measured choice to it.
    #[arg(long, value_name = "FILE")]
    pub plan: Option<std::path::PathBuf>,
    /// `--approach auto`: a cost table measured by `lalo bench costs --csv FILE` instead of the built-in
    /// one.
    #[arg(long, value_name = "FILE")]
    pub costs: Option<std::path::PathBuf>,
    /// `--approach auto|tune`: print every candidate's predicted or measured cost and why one was chosen.
    #[arg(long)]
    pub explain: bool,
}

impl ApproachArgs {
    /// What the flags ask for; the flags of `auto` and `tune` without them are errors.
    pub fn selection(&self) -> Result<Selection> {
        let chosen = match self.approach.map(|a| a.0) {
            Some(AUTO) => Selection::Auto,
            Some(TUNE) => Selection::Tune,
            _ => match self.lowering()? {
                Some(a) => Selection::Fixed(a),
                None => Selection::None,
            },
        };
        if matches!(chosen, Selection::Auto | Selection::Tune) {
            if self.variant.is_some() || self.hybrid_k.is_some() {
                bail!(
                    "--approach {}: chooses the variant itself; leave out --variant and --hybrid-k",
                    self.approach.map_or("", |a| a.0)
                );
            }
        } else {
            for (given, flag, needs) in [
                (self.target.is_some(), "--target", "auto"),
                (self.costs.is_some(), "--costs", "auto"),
                (self.plan.is_some(), "--plan", "auto or tune"),
                (self.explain, "--explain", "auto or tune"),
            ] {
                if given {
                    bail!("{flag} needs --approach {needs}");
                }
            }
        }
        Ok(chosen)
    }

    /// The lowering the flags name; `None` when no approach is given (an error for `auto` and `tune`,
    /// which the caller chooses per kernel: see [`ApproachArgs::selection`]).
    pub fn lowering(&self) -> Result<Option<Approach>> {
        let lowering = match (self.approach, self.variant) {
            (None, None) => None,
            (None, Some(_)) => bail!("--variant needs --approach"),
            (Some(a), _) if a.0 == AUTO || a.0 == TUNE => {
                bail!("--approach {}: not available in this command (lalo compile and lalo run choose per kernel)", a.0)
            }
            (Some(a), v) => Some(Approach::from_pair(a.0, v.map(|v| v.0))?),
        };
        match (lowering, self.hybrid_k) {
            (_, None) => Ok(lowering),
            (Some(a @ Approach::Hybrid { .. }), Some(k)) => Ok(Some(a.with_hybrid_k(k)?)),
            (_, Some(_)) => bail!("--hybrid-k needs --approach hybrid"),
        }
    }

    /// The pass pipeline of `lowering` under `bounds`: the lowering, then `simplify` unless `--no-simplify`.
    pub fn pipeline_of(&self, lowering: Approach, bounds: BoundsPolicy) -> Pipeline {
        if self.no_simplify {
            lowering.lower_pipeline(bounds)
        } else {
            lowering.pipeline(bounds)
        }
    }

    /// Lowers `module` as the flags say, out-of-range vector accesses as `bounds` says (unchanged when no
    /// approach is given).
    pub fn apply(&self, module: Module, bounds: BoundsPolicy) -> Result<(Module, Vec<PassTiming>)> {
        self.apply_with(module, bounds, &RunOptions::default())
    }

    /// [`ApproachArgs::apply`], running the pipeline with `opts` (e.g. verifying after every pass).
    pub fn apply_with(
        &self,
        module: Module,
        bounds: BoundsPolicy,
        opts: &RunOptions,
    ) -> Result<(Module, Vec<PassTiming>)> {
        match self.lowering()? {
            None => Ok((module, Vec::new())),
            Some(a) => Ok(manager::run_pipeline(
                &self.pipeline_of(a, bounds),
                module,
                opts,
                &mut |_| {},
            )?),
        }
    }
}

/// Parses the command line into `P`. A value a flag does not take is an error like any other of lalo's
/// (printed, `Err` exit status 1); other usage errors, help and version exit here as clap has them.
pub fn parse_command_line<P: clap::Parser>() -> Result<P, ExitCode> {
    match P::try_parse() {
        Ok(p) => Ok(p),
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::InvalidValue | ErrorKind::ValueValidation
            ) =>
        {
            let _ = e.print();
            Err(ExitCode::FAILURE)
        }
        Err(e) => e.exit(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_stacks_at_their_bounds() {
        assert_eq!(parse_size("16384X16384").unwrap(), (16384, 16384));
        assert!(parse_size("16385x16384").is_err());
        assert_eq!(parse_size(" 4 x 3").unwrap(), (4, 3));
        assert_eq!(parse_stack("0").unwrap(), StackSize::Fixed(0));
        assert_eq!(parse_stack("1024").unwrap(), StackSize::Fixed(1024));
        assert!(parse_stack("1025").is_err());
        assert_eq!(parse_stack(" auto ").unwrap(), StackSize::Auto);
    }

    #[test]
    fn the_default_scene_has_its_camera_and_others_none() {
        let CameraArg::Spec(given) = parse_camera("eye=0,0,5;target=0,0,0").unwrap() else {
            panic!("a SPEC parses as a view");
        };
        assert_eq!(
            camera_of(Some(CameraArg::Spec(given)), DEFAULT_SCENE).unwrap(),
            Some(given)
        );
        assert_eq!(
            camera_of(Some(CameraArg::Frame), DEFAULT_SCENE).unwrap(),
            None
        );
        assert!(camera_of(None, DEFAULT_SCENE).unwrap().is_some());
        assert_eq!(camera_of(None, "builtin:cornell").unwrap(), None);
    }
}
