//! `lalo compile`: lower a kernel and emit SPIR-V, its disassembly, WGSL, PTX, the lowered IR, or the native
//! backend's Cranelift IR and machine code.

use crate::choice::{self, BoundsArg, BuilderArg, Choice};
use crate::lowering::ApproachArgs;
use crate::source;
use anyhow::{anyhow, bail, Context, Result};
use clap::ValueEnum;
use lalo_backends::{llvm, ptx, spirv, structured, wgsl};
use lalo_cli::FlagParser;
use lalo_ir::BoundsPolicy;
use lalo_passes::manager::RunOptions;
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
    /// `--kernel raytrace`: the BVH builder, median, sah or obvhs.
    #[arg(long, default_value = "median", value_parser = Choice::<BuilderArg>::new("BVH builder"))]
    builder: BuilderArg,
    /// `--kernel raytrace`: stack entries, `auto` (the BVH's exact bound) or N.
    #[arg(long, default_value = "auto")]
    stack: String,
    /// `--kernel raytrace`: how the kernel walks the BVH: `stack`, `short-stack` (a ring of --stack entries
    /// with a restart trail) or `stackless` (a threaded BVH; its kernel reads the escapes too).
    #[arg(long, default_value = "stack")]
    traversal: String,
    /// `--kernel raytrace`: what a stack entry holds, `index` or `node` (the node's whole record).
    #[arg(long, default_value = "index", value_parser = FlagParser::new(lalo_cli::parse_stack_element))]
    stack_element: lalo_raytrace::kernel::StackElement,
    /// `--kernel raytrace`: children per BVH node, 2 or 4 (the kernel's nodes input is then the 4-wide BVH).
    #[arg(long, default_value = "2", value_parser = FlagParser::new(lalo_cli::parse_bvh_width))]
    bvh_width: u32,
    /// The lowering of local vectors.
    #[command(flatten)]
    approach: ApproachArgs,
    /// Out-of-range vector access: restrict, read-zero-skip-write or unchecked (default: restrict; unchecked for
    /// `--kernel raytrace`, whose stack accesses are all guarded).
    #[arg(long, value_parser = Choice::<BoundsArg>::new("bounds policy"))]
    bounds: Option<BoundsArg>,
    /// Output format: spv (binary), spvasm (disassembly), wgsl, ptx, llvm (LLVM IR for NVPTX), cubin (ptxas's
    /// binary), sass (nvdisasm's listing), ir, structured, clif (Cranelift IR) or asm (native machine code)
    /// (default: from the -o extension, else wgsl).
    #[arg(long, value_parser = Choice::<Emit>::new("output format"))]
    emit: Option<Emit>,
    /// Write the output here instead of standard output (required for --emit spv and cubin).
    #[arg(short = 'o', long = "output", value_name = "OUT")]
    output: Option<PathBuf>,
    /// `--emit ptx|cubin|sass`: the NVIDIA architecture, as N of sm_N (86: GA10x such as the RTX 3070; 90:
    /// H100).
    #[arg(long, default_value_t = 86, value_parser = clap::value_parser!(u32).range(50..=120))]
    sm: u32,
    /// `--emit ptx|cubin|sass`: also print on standard error what NVIDIA's tools made of it: ptxas's
    /// registers, stack frame and spills, the SASS instructions by kind (nvdisasm) and the occupancy (ptxas and
    /// nvdisasm from `scripts/setup-ptxas`).
    #[arg(long)]
    ptxas: bool,
    /// `--emit ptx|cubin|sass`: where the vecs that lalo puts in `.local` arrays (longer than 4) go: `local`
    /// (as lalo decided) or `registers` (one per element, compare-and-select access), to see what ptxas does
    /// with each.
    #[arg(long, default_value = "local", value_parser = Choice::<ArraysArg>::new("array storage"))]
    arrays: ArraysArg,
    /// `--emit ptx|cubin|sass`: who writes the PTX: `lalo` (its PTX printer) or `llvm` (its LLVM IR printer,
    /// then Debian's `opt-16 -O3` and `llc-16` for NVPTX, as accelerate-llvm-ptx goes).
    #[arg(long, default_value = "lalo", value_parser = Choice::<PtxFrom>::new("PTX producer"))]
    ptx_from: PtxFrom,
    /// `--emit ptx|cubin|sass` with `--ptx-from lalo`: a `.loc` line per statement of the structured form (its
    /// number in preorder, plus one, as `--emit structured` lists them), so that `--emit sass` shows which
    /// statement each SASS instruction came from.
    #[arg(long)]
    line_info: bool,
    /// `--emit cubin|sass` and `--ptxas`: ptxas's register limit per thread (`--maxrregcount`; above it, it
    /// spills).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(16..=255))]
    maxrregcount: Option<u32>,
    /// Verify the IR after every lowering pass and validate the structured form before printing it (always
    /// on in debug builds).
    #[arg(long)]
    verify_each: bool,
}

/// `--ptx-from`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum PtxFrom {
    /// lalo's PTX printer.
    Lalo,
    /// lalo's LLVM IR printer and LLVM's NVPTX backend.
    Llvm,
}

/// `--arrays`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum ArraysArg {
    /// `.local` arrays.
    Local,
    /// Registers.
    Registers,
}

/// The formats `lalo compile` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Emit {
    /// A SPIR-V binary.
    Spv,
    /// SPIR-V disassembly.
    #[value(name = "spvasm")]
    SpvAsm,
    /// WGSL text.
    Wgsl,
    /// NVIDIA PTX text (for `--sm`), from lalo's printer or LLVM's (`--ptx-from`).
    Ptx,
    /// LLVM IR text for the NVPTX target (the seed's path to the GPU).
    #[value(alias = "ll")]
    Llvm,
    /// The PTX assembled by ptxas for `--sm` (an ELF cubin).
    Cubin,
    /// The cubin's SASS, as nvdisasm lists it.
    Sass,
    /// The lowered IR in lalo's text format (`.lalo`).
    #[value(alias = "lalo")]
    Ir,
    /// The structured form every backend prints (values, locals, blocks), as text.
    Structured,
    /// The native backend's Cranelift IR, as printed from the structured form (before Cranelift optimises it).
    Clif,
    /// The native backend's machine code for this CPU, as Cranelift lists it.
    Asm,
}

/// `--emit`, else the format the extension of `-o` names, else WGSL.
fn emit_format(args: &CompileArgs) -> Result<Emit> {
    match (args.emit, &args.output) {
        (Some(e), _) => Ok(e),
        (None, Some(path)) => {
            let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
            Emit::from_str(ext, false)
                .map_err(|_| anyhow!(choice::unknown::<Emit>("output format", ext)))
        }
        (None, None) => Ok(Emit::Wgsl),
    }
}

/// The BVH traversal kernel specialised to a scene: its stack sized by the scene's BVH.
fn raytrace_module(args: &CompileArgs) -> Result<lalo_ir::Module> {
    use lalo_raytrace::bvh::{self, Builder, SahParams};
    use lalo_raytrace::kernel::{traversal_kernel, KernelConfig};
    let (scene, _) = lalo_raytrace::Scene::load(&args.scene)?;
    let builder = match args.builder {
        BuilderArg::Median => Builder::Median { leaf_size: 30 },
        BuilderArg::Sah => Builder::Sah(SahParams::default()),
        BuilderArg::Obvhs => Builder::Obvhs,
    };
    let bvh = bvh::build(&scene, &builder)?;
    let config = match args.stack.as_str() {
        "auto" if args.bvh_width == 4 => {
            KernelConfig::new(lalo_raytrace::wide::WideBvh::collapse(&bvh).stack_bound(&bvh))
        }
        "auto" => KernelConfig::for_bvh(&bvh),
        n => KernelConfig::new(
            n.parse()
                .map_err(|_| anyhow!("bad --stack `{n}`: auto or a number of entries"))?,
        ),
    };
    let config = KernelConfig {
        traversal: args.traversal.parse()?,
        stack_element: args.stack_element,
        bvh_width: args.bvh_width,
        ..config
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
    let bounds = match args.bounds {
        Some(b) => b.0,
        None if raytrace => BoundsPolicy::Unchecked,
        None => BoundsPolicy::Restrict,
    };
    let (file, source_module) = match &args.file {
        Some(path) => {
            let loaded = source::load(path)?;
            (loaded.file, loaded.module)
        }
        None => (args.scene.clone(), raytrace_module(args)?),
    };
    let run = RunOptions {
        verify_each: args.verify_each,
        ..RunOptions::default()
    };
    let lowering = {
        let k = source::pick_kernel(&file, &source_module, args.kernel.as_deref())?;
        let auto = args.approach.selection()? == lalo_cli::Selection::Auto;
        let gpu = args
            .approach
            .target
            .as_deref()
            .map(lalo_auto::CostTarget::parse)
            .transpose()?
            .is_some_and(|t| matches!(t, lalo_auto::CostTarget::Gpu(_)));
        if auto && gpu && raytrace {
            bail!(
                "--approach auto --target {}: the SIMT model needs the traversal kernel's scene inputs; \
                 compile it for a CPU target (native, lavapipe)",
                args.approach.target.as_deref().unwrap_or_default()
            );
        }
        // The SIMT model's inputs where it chooses, and the grid a plan is looked up for: random ones
        // over the kernel's default grid.
        let inputs = (auto && (gpu || args.approach.plan.is_some())).then(|| {
            let grid = k
                .grid
                .default
                .unwrap_or((64, if k.grid.dims == 2 { 64 } else { 1 }));
            lalo_backends::inputs::random_inputs(k, 1, grid)
        });
        lalo_cli::auto::lowering_for(&args.approach, k, bounds, inputs.as_ref(), None)
            .with_context(|| file.clone())?
    };
    let module = match lowering {
        None => source_module,
        Some(a) => {
            lalo_passes::manager::run_pipeline(
                &args.approach.pipeline_of(a, bounds),
                source_module,
                &run,
                &mut |_| {},
            )?
            .0
        }
    };
    let k = source::pick_kernel(&file, &module, args.kernel.as_deref())?;
    // The structured form every shader printer prints, validated on `--verify-each` (a debug build's
    // `build` validates it already).
    let structured = || -> Result<structured::Function> {
        let sf = structured::build(k, bounds).with_context(|| file.clone())?;
        if args.verify_each {
            structured::validate(&sf, bounds).with_context(|| file.clone())?;
        }
        Ok(sf)
    };
    let bytes: Vec<u8> = match format {
        Emit::Ir => {
            let single = lalo_ir::Module {
                kernels: vec![k.clone()],
            };
            lalo_ir::text::print_module(&single).into_bytes()
        }
        Emit::Structured => structured()?.to_string().into_bytes(),
        Emit::Llvm => llvm::emit_structured(k, &structured()?).into_bytes(),
        #[cfg(not(feature = "native"))]
        Emit::Clif | Emit::Asm => anyhow::bail!(
            "`--emit clif|asm` prints Cranelift's code, which this build leaves out; build lalo with \
             `--features native`"
        ),
        #[cfg(feature = "native")]
        Emit::Clif => lalo_native::emit_clif(k, bounds)
            .with_context(|| file.clone())?
            .into_bytes(),
        #[cfg(feature = "native")]
        Emit::Asm => lalo_native::emit_asm(k, bounds)
            .with_context(|| file.clone())?
            .into_bytes(),
        Emit::Wgsl => {
            let opts = wgsl::WgslOptions {
                bounds,
                ..wgsl::WgslOptions::default()
            };
            wgsl::emit_structured(k, &structured()?, &opts)
                .with_context(|| file.clone())?
                .into_bytes()
        }
        Emit::Ptx | Emit::Cubin | Emit::Sass => {
            let opts = ptx::PtxOptions {
                bounds,
                sm: args.sm,
                arrays: match args.arrays {
                    ArraysArg::Local => ptx::ArrayStorage::Local,
                    ArraysArg::Registers => ptx::ArrayStorage::Registers,
                },
                line_info: args.line_info,
            };
            let text = match args.ptx_from {
                PtxFrom::Lalo => ptx::emit_structured(k, &structured()?, &opts),
                PtxFrom::Llvm => {
                    if args.arrays == ArraysArg::Registers {
                        bail!("--arrays registers is lalo's PTX printer's choice; LLVM decides for itself");
                    }
                    let ll = llvm::emit_structured(k, &structured()?);
                    llvm::to_ptx(&ll, args.sm).with_context(|| file.clone())?
                }
            };
            let assembled = || {
                ptx::assemble(&text, args.sm, args.maxrregcount).with_context(|| file.clone())
            };
            if args.ptxas {
                let r = ptx::report(&text, args.sm, args.maxrregcount).with_context(|| file.clone())?;
                eprintln!("ptxas {r}");
            }
            match format {
                Emit::Ptx => text.into_bytes(),
                Emit::Cubin => assembled()?.cubin,
                _ => ptx::disassemble_with(&assembled()?.cubin, args.line_info)
                    .with_context(|| file.clone())?
                    .into_bytes(),
            }
        }
        Emit::Spv | Emit::SpvAsm => {
            let opts = spirv::SpirvOptions {
                bounds,
                ..spirv::SpirvOptions::default()
            };
            let words =
                spirv::emit_structured(k, &structured()?, &opts).with_context(|| file.clone())?;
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
        None if format == Emit::Cubin => {
            bail!("--emit cubin writes a binary: give -o OUT.cubin (or use --emit sass)")
        }
        None => {
            use std::io::Write;
            std::io::stdout().write_all(&bytes)?;
        }
    }
    Ok(())
}
