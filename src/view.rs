//! `lalo view`: the traversal kernel live in a window ([`lalo_viewer`]); this module turns flags into
//! [`ViewOptions`].

use anyhow::{bail, Result};
use lalo_cli::{builder_of, parse_frames, BuilderArg, Choice, FlagParser, SceneArgs, ShadeArg};
use lalo_viewer::{Key, ViewOptions, KEYS_HELP};
use std::path::PathBuf;

/// Arguments of `lalo view`.
#[derive(clap::Args)]
#[command(
    after_help = format!("Keys: {KEYS_HELP}."),
    mut_arg("backend", |a| a.help("The kernel as WGSL or as lalo's SPIR-V (the `b` key switches)")),
    mut_arg("adapter", |a| a.help(
        "A substring of the Vulkan adapter's name (else LALO_ADAPTER, else the best that can present)"
    )),
)]
pub struct ViewArgs {
    /// The scene and kernel of the first frame, as `lalo render` takes them.
    #[command(flatten)]
    scene: SceneArgs,
    /// Render this many frames, then exit.
    #[arg(long, value_parser = FlagParser::new(parse_frames))]
    frames: Option<u32>,
    /// Key presses to apply, one before each frame after the first (e.g. `lbl`; `.` is no key).
    #[arg(long, default_value = "", value_parser = FlagParser::new(parse_keys))]
    keys: Keys,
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
    /// What the first frame shows, as `lalo render --shade` draws it (the `v` key cycles normal, nodes,
    /// triangles, restarts, stack, mismatch, simt-efficiency); a heatmap's legend takes the window's bottom rows.
    #[arg(long, default_value = "normal", value_parser = Choice::<ShadeArg>::new("shade"))]
    shade: ShadeArg,
}

/// `--keys`: the key presses of a script.
#[derive(Clone)]
struct Keys(Vec<Key>);

fn parse_keys(s: &str) -> Result<Keys> {
    Key::parse_script(s).map(Keys)
}

/// The options the flags describe.
fn options(args: &ViewArgs) -> Result<ViewOptions> {
    let backend = args.scene.backend.0;
    if !backend.target().is_some_and(|t| t.info().vulkan) {
        bail!(
            "--backend {}: lalo view runs the kernel on the Vulkan adapter (wgsl or spv); `lalo render --backend \
             {}` writes that backend's image",
            backend.name(),
            backend.name()
        );
    }
    // The builder key switches between the builder given and another (median's other is SAH).
    let other = match args.scene.builder {
        BuilderArg::Median => BuilderArg::Sah,
        BuilderArg::Sah | BuilderArg::Obvhs => BuilderArg::Median,
    };
    // The first frame's lowering: the one given, else auto's choice for the backend's target.
    let mut scene = args.scene.clone();
    let named = &scene.approach;
    if named.approach.is_none() && named.variant.is_none() && named.hybrid_k.is_none() {
        scene.approach.approach = Some(lalo_cli::ApproachArg(lalo_cli::AUTO));
    }
    let mut render = scene.render_config()?;
    render.lowering = lalo_raytrace::pipeline::resolve_lowering(&render)?;
    render.choose = None;
    Ok(ViewOptions {
        render,
        builders: vec![
            args.scene.builder(),
            builder_of(other, args.scene.shared.leaf),
        ],
        frames: args.frames,
        keys: args.keys.0.clone(),
        screenshot: args.screenshot.clone(),
        screenshots: args.screenshots.clone(),
        report: args.report.clone(),
        out_dir: args.out_dir.clone(),
        shade: args.shade.shade(),
    })
}

/// Runs `lalo view`.
pub fn run(args: &ViewArgs) -> Result<()> {
    lalo_viewer::run(options(args)?).map(|_| ())
}
