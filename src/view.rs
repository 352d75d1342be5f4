//! `lalo view`: the traversal kernel live in a window ([`lalo_viewer`]); this module turns flags into
//! [`ViewOptions`].

use crate::choice::{BuilderArg, Choice, RenderBackendArg};
use crate::lowering::ApproachArgs;
use crate::render::{builder_of, camera_of, parse_size, DEFAULT_SCENE};
use anyhow::{bail, Result};
use lalo_passes::lower::Approach;
use lalo_raytrace::pipeline::{Backend, RenderConfig, RobustChoice, StackSize};
use lalo_raytrace::scene::LoadOptions;
use lalo_viewer::{Key, ViewOptions, KEYS_HELP};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `lalo view`.
#[derive(clap::Args)]
#[command(after_help = format!("Keys: {KEYS_HELP}."))]
pub struct ViewArgs {
    /// The scene: `builtin:NAME` or an .obj/.ply file (optionally .gz).
    #[arg(long, default_value = DEFAULT_SCENE)]
    scene: String,
    /// The lowering of the traversal stack to start with (default: vector-locals).
    #[command(flatten)]
    approach: ApproachArgs,
    /// The kernel as WGSL or as lalo's SPIR-V (the `b` key switches).
    #[arg(long, default_value = "wgsl", value_parser = Choice::<RenderBackendArg>::new("backend"))]
    backend: RenderBackendArg,
    /// The BVH builder to start with (the `h` key switches).
    #[arg(long, default_value = "median", value_parser = Choice::<BuilderArg>::new("BVH builder"))]
    builder: BuilderArg,
    /// Leaves hold fewer than N triangles.
    #[arg(long, default_value_t = 30)]
    leaf: u32,
    /// Traversal stack entries: `auto` (the exact bound) or N (`[`, `]` and `0` change it).
    #[arg(long, default_value = "auto")]
    stack: String,
    /// How the kernel walks the BVH: stack, short-stack or stackless (the `t` key cycles).
    #[arg(long, default_value = "stack")]
    traversal: String,
    /// Window (and image) size as WxH.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// The first camera, as `lalo render --camera` takes it.
    #[arg(long)]
    camera: Option<String>,
    /// Robustness features, as `lalo render --robust` takes them (decided once per kernel build).
    #[arg(long, default_value = "auto")]
    robust: String,
    /// A substring of the Vulkan adapter's name (else LALO_ADAPTER, else the best that can present).
    #[arg(long)]
    adapter: Option<String>,
    /// Render this many frames, then exit.
    #[arg(long)]
    frames: Option<u32>,
    /// Key presses to apply, one before each frame after the first (e.g. `lbl`; `.` is no key).
    #[arg(long, default_value = "")]
    keys: String,
    /// Write the last frame, read back from the window's surface, as a PNG (needs --frames).
    #[arg(long)]
    screenshot: Option<PathBuf>,
    /// Write every frame, read back from the window's surface, into this folder (frame-NNNN.png).
    #[arg(long)]
    screenshots: Option<PathBuf>,
    /// Write the JSON report of every frame here when the window closes.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Where the `p` key writes its PNG and JSON.
    #[arg(long, default_value = ".")]
    out_dir: PathBuf,
    /// Refuse a scene that loses more than this fraction of its triangles as degenerate.
    #[arg(long, default_value_t = lalo_raytrace::scene::MAX_DROPPED_FRACTION)]
    max_dropped: f64,
    /// Longest wait for one GPU submission, in seconds.
    #[arg(long, default_value_t = 120)]
    timeout: u64,
}

/// The options the flags describe.
fn options(args: &ViewArgs) -> Result<ViewOptions> {
    let (width, height) = parse_size(&args.size)?;
    let backend = args.backend.0;
    if !backend.is_gpu() {
        bail!(
            "--backend {}: lalo view runs the kernel on the GPU (wgsl or spv); `lalo render --backend {}` \
             writes that backend's image",
            backend.name(),
            backend.name()
        );
    }
    if args.frames == Some(0) {
        bail!("--frames must be at least 1");
    }
    let first = builder_of(args.builder, args.leaf)?;
    let other = builder_of(
        match args.builder {
            BuilderArg::Median => BuilderArg::Sah,
            BuilderArg::Sah => BuilderArg::Median,
        },
        args.leaf,
    )?;
    let mut render = RenderConfig::new(args.scene.clone(), backend, width, height);
    render.lowering = Some(args.approach.lowering()?.unwrap_or(Approach::VectorLocals));
    render.simplify = !args.approach.no_simplify;
    render.traversal = args.traversal.parse()?;
    render.stack = StackSize::parse(&args.stack)?;
    render.camera = camera_of(args.camera.as_deref(), &args.scene)?;
    render.robustness = RobustChoice::parse(&args.robust)?;
    render.adapter = args.adapter.clone();
    render.timeout = Duration::from_secs(args.timeout.max(1));
    render.load = LoadOptions {
        max_dropped_fraction: args.max_dropped,
    };
    debug_assert!(render.backend != Backend::CpuRef);
    Ok(ViewOptions {
        render,
        builders: vec![first, other],
        frames: args.frames,
        keys: Key::parse_script(&args.keys)?,
        screenshot: args.screenshot.clone(),
        screenshots: args.screenshots.clone(),
        report: args.report.clone(),
        out_dir: args.out_dir.clone(),
    })
}

/// Runs `lalo view`.
pub fn run(args: &ViewArgs) -> Result<()> {
    lalo_viewer::run(options(args)?).map(|_| ())
}
