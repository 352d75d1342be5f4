//! `lalo compile`: lower a kernel and emit SPIR-V, its disassembly, WGSL or the lowered IR.

use crate::lowering::ApproachArgs;
use crate::source;
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::{spirv, wgsl};
use lalo_ir::BoundsPolicy;
use std::path::PathBuf;

/// Arguments of `lalo compile`.
#[derive(clap::Args)]
pub struct CompileArgs {
    /// The `.lalo` file (`-` for standard input); none with `--kernel raytrace`.
    file: Option<String>,
    /// Which kernel to compile (needed when the module has several); `raytrace` without a file builds the BVH
    /// traversal kernel specialised to `--scene`.
    #[arg(long)]
    kernel: Option<String>,
    /// `--kernel raytrace`: the scene whose BVH sizes the stack (`builtin:NAME` or an .obj/.ply file).
    #[arg(long, default_value = "builtin:study")]
    scene: String,
    /// `--kernel raytrace`: the BVH builder, median or sah.
    #[arg(long, default_value = "median")]
    builder: String,
    /// `--kernel raytrace`: stack entries, `auto` (the BVH's exact bound) or N.
    #[arg(long, default_value = "auto")]
    stack: String,
    /// The lowering of local vectors.
    #[command(flatten)]
    approach: ApproachArgs,
    /// Out-of-range vector access: restrict, read-zero-skip-write or unchecked (default: restrict; unchecked for
    /// `--kernel raytrace`, whose stack accesses are all guarded).
    #[arg(long)]
    bounds: Option<String>,
    /// Output format: spv (binary), spvasm (disassembly), wgsl or ir (default: from the -o extension, else wgsl).
    #[arg(long)]
    emit: Option<String>,
    /// Write the output here instead of standard output (required for --emit spv).
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    output: Option<PathBuf>,
}

/// The formats `lalo compile` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Emit {
    Spv,
    SpvAsm,
    Wgsl,
    Ir,
}

fn emit_format(args: &CompileArgs) -> Result<Emit> {
    let name = match (&args.emit, &args.output) {
        (Some(e), _) => e.clone(),
        (None, Some(path)) => path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_string(),
        (None, None) => "wgsl".into(),
    };
    Ok(match name.as_str() {
        "spv" => Emit::Spv,
        "spvasm" => Emit::SpvAsm,
        "wgsl" => Emit::Wgsl,
        "ir" | "lalo" => Emit::Ir,
        other => bail!("unknown output format `{other}`: spv, spvasm, wgsl or ir"),
    })
}

/// The BVH traversal kernel specialised to a scene: its stack sized by the scene's BVH.
fn raytrace_module(args: &CompileArgs) -> Result<lalo_ir::Module> {
    use lalo_raytrace::bvh::{self, Builder, SahParams};
    use lalo_raytrace::kernel::{traversal_kernel, KernelConfig};
    let (scene, _) = lalo_raytrace::Scene::load(&args.scene)?;
    let builder = match args.builder.as_str() {
        "median" => Builder::Median { leaf_size: 30 },
        "sah" => Builder::Sah(SahParams::default()),
        other => bail!("unknown BVH builder `{other}`: median or sah"),
    };
    let bvh = bvh::build(&scene, &builder)?;
    let config = match args.stack.as_str() {
        "auto" => KernelConfig::for_bvh(&bvh),
        n => KernelConfig::new(
            n.parse()
                .map_err(|_| anyhow!("bad --stack `{n}`: auto or a number of entries"))?,
        ),
    };
    Ok(lalo_ir::Module {
        kernels: vec![traversal_kernel(&config)?],
    })
}

/// Runs `lalo compile`.
pub fn run(args: &CompileArgs) -> Result<()> {
    let format = emit_format(args)?;
    let raytrace = args.file.is_none();
    if raytrace && args.kernel.as_deref() != Some("raytrace") {
        bail!("give a .lalo file, or --kernel raytrace to compile the BVH traversal kernel");
    }
    let bounds_name =
        args.bounds
            .as_deref()
            .unwrap_or(if raytrace { "unchecked" } else { "restrict" });
    let bounds = BoundsPolicy::from_name(bounds_name).ok_or_else(|| {
        anyhow!(
            "unknown bounds policy `{bounds_name}`: restrict, read-zero-skip-write or unchecked"
        )
    })?;
    let (file, source_module) = match &args.file {
        Some(path) => {
            let loaded = source::load(path)?;
            (loaded.file, loaded.module)
        }
        None => (args.scene.clone(), raytrace_module(args)?),
    };
    let (module, _) = args.approach.apply(source_module)?;
    let k = source::pick_kernel(&file, &module, args.kernel.as_deref())?;
    let bytes: Vec<u8> = match format {
        Emit::Ir => {
            let single = lalo_ir::Module {
                kernels: vec![k.clone()],
            };
            lalo_ir::text::print_module(&single).into_bytes()
        }
        Emit::Wgsl => {
            let opts = wgsl::WgslOptions {
                bounds,
                ..wgsl::WgslOptions::default()
            };
            wgsl::emit(k, &opts)
                .map_err(|e| anyhow!("{file}: {e}"))?
                .into_bytes()
        }
        Emit::Spv | Emit::SpvAsm => {
            let opts = spirv::SpirvOptions {
                bounds,
                ..spirv::SpirvOptions::default()
            };
            let words = spirv::emit(k, &opts).map_err(|e| anyhow!("{file}: {e}"))?;
            if format == Emit::SpvAsm {
                spirv::disassemble(&words).into_bytes()
            } else {
                words.iter().flat_map(|w| w.to_le_bytes()).collect()
            }
        }
    };
    match &args.output {
        Some(path) => std::fs::write(path, bytes)
            .with_context(|| format!("cannot write `{}`", path.display()))?,
        None if format == Emit::Spv => {
            bail!("--emit spv writes a binary: give -o OUT.spv (or use --emit spvasm)")
        }
        None => {
            use std::io::Write;
            std::io::stdout().write_all(&bytes)?;
        }
    }
    Ok(())
}
