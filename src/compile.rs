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
    /// The `.lalo` file (`-` for standard input).
    file: String,
    /// Which kernel to compile (needed when the module has several).
    #[arg(long)]
    kernel: Option<String>,
    /// The lowering of local vectors.
    #[command(flatten)]
    approach: ApproachArgs,
    /// Out-of-range vector access: restrict, read-zero-skip-write or unchecked.
    #[arg(long, default_value = "restrict")]
    bounds: String,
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

/// Runs `lalo compile`.
pub fn run(args: &CompileArgs) -> Result<()> {
    let format = emit_format(args)?;
    let bounds = BoundsPolicy::from_name(&args.bounds).ok_or_else(|| {
        anyhow!(
            "unknown bounds policy `{}`: restrict, read-zero-skip-write or unchecked",
            args.bounds
        )
    })?;
    let loaded = source::load(&args.file)?;
    let (module, _) = args.approach.apply(loaded.module.clone())?;
    let k = source::pick_kernel(&loaded.file, &module, args.kernel.as_deref())?;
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
                .map_err(|e| anyhow!("{}: {e}", loaded.file))?
                .into_bytes()
        }
        Emit::Spv | Emit::SpvAsm => {
            let opts = spirv::SpirvOptions {
                bounds,
                ..spirv::SpirvOptions::default()
            };
            let words = spirv::emit(k, &opts).map_err(|e| anyhow!("{}: {e}", loaded.file))?;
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
