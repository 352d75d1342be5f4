//! `lalo run`: run a kernel on given or generated inputs and summarise its outputs.

use crate::source;
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::inputs::{self, BufferData, Inputs};
use lalo_backends::interp::InterpOptions;
use lalo_cli::{ApproachArgs, BoundsArg, Choice, FlagParser, SimtRegistersArg, TargetArg};
use lalo_ir::{Kernel, Scalar};
use lalo_targets::{PrepareOptions, RunOptions, Target};
use std::path::PathBuf;

/// Arguments of `lalo run`.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The `.lalo` file (`-` for standard input).
    file: String,
    /// Which kernel to run (needed when the module has several).
    #[arg(long)]
    kernel: Option<String>,
    /// Grid size `W` or `WxH` (default: the kernel's declared grid).
    #[arg(long, value_parser = FlagParser::new(parse_grid))]
    grid: Option<(u32, u32)>,
    /// A uniform parameter value, `NAME=VALUE` (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = FlagParser::new(parse_param))]
    params: Vec<(String, String)>,
    /// An input buffer as raw little-endian elements, `NAME=PATH.bin` (repeatable).
    #[arg(long = "input", value_name = "NAME=PATH", value_parser = FlagParser::new(parse_input))]
    inputs: Vec<(String, String)>,
    /// Fill every input buffer and parameter not given explicitly from this seed.
    #[arg(long, value_name = "SEED")]
    random_inputs: Option<u64>,
    /// Write each output buffer to DIR/NAME.bin.
    #[arg(long, value_name = "DIR")]
    out_dir: Option<PathBuf>,
    /// The lowering of local vectors applied before running.
    #[command(flatten)]
    approach: ApproachArgs,
    /// Where to run, one of the targets (`lalo targets` lists them): `interp` (the reference interpreter),
    /// `native` (Cranelift-compiled code on the CPU), `wgsl` or `spv` (the GPU through wgpu/Vulkan), or
    /// `simt` (lalo's SIMT model: warps in lockstep; its counters and modelled GPU times go to standard error).
    #[arg(long, default_value = "interp", value_parser = Choice::<TargetArg>::new("backend"))]
    backend: TargetArg,
    /// Lanes per warp of the SIMT model (`--backend simt`), 1 to 64.
    #[arg(long, default_value_t = lalo_backends::simt::DEFAULT_WARP_WIDTH)]
    warp_width: u32,
    /// `--backend simt`: where the model's registers per thread come from: `ptxas` (NVIDIA's assembler on
    /// lalo's PTX for each profile's architecture, from `scripts/setup-ptxas`; the estimate where it is
    /// absent, and the report says so) or `estimate` (the model's liveness estimate).
    #[arg(long, default_value = "ptxas", value_parser = Choice::<SimtRegistersArg>::new("register source"))]
    simt_registers: SimtRegistersArg,
    /// Timed repetitions (after one untimed warm-up when more than one); the timing goes to standard error.
    #[arg(long, default_value_t = 1)]
    repeat: u32,
    /// Loop iterations allowed per invocation (interp) or per loop execution (GPU) before the run fails.
    #[arg(long, default_value_t = InterpOptions::default().fuel)]
    fuel: u64,
    /// Out-of-range vector access: restrict, read-zero-skip-write or unchecked.
    #[arg(long, default_value = "restrict", value_parser = Choice::<BoundsArg>::new("bounds policy"))]
    bounds: BoundsArg,
}

/// Parses `W` or `WxH`.
pub fn parse_grid(s: &str) -> Result<(u32, u32)> {
    let bad =
        || anyhow!("bad --grid `{s}`: expected W or WxH with positive integers, e.g. 640x480");
    let (w, h) = match s.split_once('x') {
        Some((w, h)) => (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?),
        None => (s.parse().map_err(|_| bad())?, 1),
    };
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok((w, h))
}

/// `--param NAME=VALUE`.
fn parse_param(s: &str) -> Result<(String, String)> {
    split_assignment("--param", s)
}

/// `--input NAME=PATH`.
fn parse_input(s: &str) -> Result<(String, String)> {
    split_assignment("--input", s)
}

fn split_assignment(flag: &str, s: &str) -> Result<(String, String)> {
    s.split_once('=')
        .map(|(name, value)| (name.to_string(), value.to_string()))
        .ok_or_else(|| anyhow!("bad {flag} `{s}`: expected NAME=VALUE"))
}

/// Resolves the grid: the flag, else the kernel's default.
fn grid_of(k: &Kernel, flag: Option<(u32, u32)>) -> Result<(u32, u32)> {
    let grid = match flag {
        Some(g) => g,
        None => k.grid.default.ok_or_else(|| {
            anyhow!(
                "kernel `{}` declares no default grid; give --grid W{}",
                k.name,
                if k.grid.dims == 2 { "xH" } else { "" }
            )
        })?,
    };
    if k.grid.dims == 1 && grid.1 != 1 {
        bail!(
            "kernel `{}` has a 1D grid, but --grid gives height {}",
            k.name,
            grid.1
        );
    }
    Ok(grid)
}

/// Builds the kernel's inputs from the flags.
fn gather_inputs(k: &Kernel, args: &RunArgs, grid: (u32, u32)) -> Result<Inputs> {
    let mut given_params = vec![None; k.params.len()];
    for (name, value) in &args.params {
        let i = k
            .param_index(name)
            .ok_or_else(|| anyhow!("kernel `{}` has no parameter `{name}`", k.name))?;
        let ty = k.params[i as usize].ty;
        let lit = inputs::parse_literal(value, ty)
            .map_err(anyhow::Error::msg)
            .with_context(|| format!("bad value for parameter `{name}: {ty}`"))?;
        given_params[i as usize] = Some(lit);
    }
    let mut given_buffers: Vec<Option<BufferData>> = vec![None; k.inputs.len()];
    for (name, path) in &args.inputs {
        let i = k
            .input_index(name)
            .ok_or_else(|| anyhow!("kernel `{}` has no input buffer `{name}`", k.name))?;
        let bytes = std::fs::read(path).with_context(|| format!("cannot read `{path}`"))?;
        let elem = k.inputs[i as usize].elem;
        let data = BufferData::from_le_bytes(elem, &bytes)
            .with_context(|| format!("input `{name}` from `{path}`"))?;
        given_buffers[i as usize] = Some(data);
    }
    let random = args
        .random_inputs
        .map(|seed| inputs::random_inputs(k, seed, grid));
    let mut params = Vec::new();
    for (i, p) in k.params.iter().enumerate() {
        match (given_params[i].take(), &random) {
            (Some(v), _) => params.push(v),
            (None, Some(r)) => params.push(r.params[i]),
            (None, None) => bail!(
                "parameter `{}: {}` needs a value: --param {}=VALUE, or --random-inputs SEED",
                p.name,
                p.ty,
                p.name
            ),
        }
    }
    let mut buffers = Vec::new();
    for (i, b) in k.inputs.iter().enumerate() {
        match (given_buffers[i].take(), &random) {
            (Some(v), _) => buffers.push(v),
            (None, Some(r)) => buffers.push(r.buffers[i].clone()),
            (None, None) => bail!(
                "input buffer `{}` needs data: --input {}=PATH.bin, or --random-inputs SEED",
                b.name,
                b.name
            ),
        }
    }
    Ok(Inputs {
        grid,
        params,
        buffers,
    })
}

/// A one-line summary: count, type, checksum and the first values.
pub fn summarize(name: &str, data: &BufferData) -> String {
    let shown: Vec<String> = data
        .words
        .iter()
        .take(8)
        .map(|&w| match data.elem {
            Scalar::I32 => (w as i32).to_string(),
            Scalar::F32 => format!("{:?}", f32::from_bits(w)),
            _ => w.to_string(),
        })
        .collect();
    let more = if data.words.len() > 8 { ", ..." } else { "" };
    format!(
        "{name}: {} x {}, fnv1a 0x{:016x}, [{}{more}]",
        data.words.len(),
        data.elem,
        inputs::fnv1a(&data.to_le_bytes()),
        shown.join(", ")
    )
}

/// How the flags prepare a kernel.
fn prepare_options(args: &RunArgs) -> PrepareOptions {
    PrepareOptions {
        bounds: args.bounds.0,
        fuel: Some(args.fuel),
        warp_width: args.warp_width,
        simt_registers: args.simt_registers.0,
        adapter: None,
    }
}

/// How the flags run a prepared kernel: `--repeat` timed runs, after a warm-up when more than one.
fn run_options(args: &RunArgs) -> RunOptions {
    RunOptions {
        warmup: u32::from(args.repeat > 1),
        repeats: args.repeat.max(1),
        ..RunOptions::default()
    }
}

/// Runs `k` on `target` and prints its timing (and the SIMT model's counters) to standard error.
fn run_on(
    target: &dyn Target,
    k: &Kernel,
    inputs: &Inputs,
    args: &RunArgs,
) -> Result<Vec<BufferData>> {
    let prepared = target
        .prepare(k, &prepare_options(args))
        .map_err(|e| anyhow!("{e}"))?;
    let run = prepared
        .run(inputs, &run_options(args))
        .map_err(|e| anyhow!("{e}"))?;
    let t = &run.time_ms;
    let phases: String = run
        .phases_ms
        .iter()
        .map(|(what, ms)| format!(", {what} {ms:.3} ms"))
        .collect();
    eprintln!(
        "{} on {}: compile {:.3} ms, run {:.3} ms median ({:.3}-{:.3}, {} run{}, {}){phases}",
        target.info().name,
        run.device,
        prepared.compile_ms(),
        t.median,
        t.min,
        t.max,
        run.runs,
        if run.runs == 1 { "" } else { "s" },
        run.timing,
    );
    if let Some(simt) = &run.simt {
        print_simt(simt);
    }
    Ok(run.outputs)
}

/// The SIMT model's counters, register estimate, occupancy and modelled times, on standard error.
fn print_simt(run: &lalo_backends::simt::SimtRun) {
    use lalo_backends::simt::model;
    let c = &run.counters;
    let s = &c.sectors;
    let occ = model::occupancy(&run.registers, &model::STUDY_SM);
    eprintln!(
        "simt: {} warps of {}, {} warp instructions ({:.1} per invocation), efficiency {:.3}, sectors: \
         inputs {}, scratch {}, local {}, outputs {}; {} live registers ({} allocated), occupancy {:.3}",
        c.warps,
        c.warp_width,
        c.instructions,
        c.instructions as f64 / c.invocations.max(1) as f64,
        c.efficiency(),
        s.input_total(),
        s.scratch(),
        s.local(),
        s.outputs,
        run.registers.live_words,
        occ.regs_per_thread,
        occ.fraction,
    );
    for (p, r, e) in run.modelled() {
        let source = match (r.source, &r.note) {
            (lalo_backends::simt::RegistersFrom::Ptxas, _) => format!(
                "{} registers from ptxas for sm_{} ({} B spilled; the estimate: {})",
                r.registers, r.sm, r.spill_store_bytes, r.estimate
            ),
            (_, Some(note)) => format!(
                "{} registers estimated (ptxas: {})",
                r.registers,
                note.lines().next().unwrap_or("")
            ),
            (_, None) => format!("{} registers estimated", r.registers),
        };
        eprintln!(
            "simt: modelled on {}: {:.4} ms (issue {:.4}, memory {:.4}); occupancy {:.3} with {source}; \
             registers_source: {}",
            p.key,
            e.ms,
            e.issue_ms,
            e.memory_ms,
            e.occupancy.fraction,
            r.source.name()
        );
        if let Some(w) = r.sass {
            let ratio = |a: u64, b: u64| {
                if b == 0 {
                    "-".to_string()
                } else {
                    format!("{:.2}", a as f64 / b as f64)
                }
            };
            eprintln!(
                "simt: ptxas's SASS for sm_{} on this run: {} warp instructions (model {}, ratio {}), {} \
                 local-memory ones (model {}, ratio {})",
                r.sm,
                w.instructions,
                c.instructions,
                ratio(w.instructions, c.instructions),
                w.local,
                c.local_instructions,
                ratio(w.local, c.local_instructions)
            );
        }
    }
}

/// Runs `lalo run`.
pub fn run(args: &RunArgs) -> Result<()> {
    let bounds = args.bounds.0;
    let loaded = source::load(&args.file)?;
    let source_kernel = source::pick_kernel(&loaded.file, &loaded.module, args.kernel.as_deref())?;
    let grid = grid_of(source_kernel, args.grid)?;
    let inputs = gather_inputs(source_kernel, args, grid)?;
    inputs::check_inputs(source_kernel, &inputs)
        .with_context(|| format!("kernel `{}`", source_kernel.name))?;
    let target = lalo_targets::find(args.backend.0).map_err(|e| anyhow!("{e}"))?;
    let run_on_target = lalo_cli::auto::RunOn {
        target,
        prepare: Some(&prepare_options(args)),
        runs: &run_options(args),
    };
    let lowering = lalo_cli::auto::lowering_for(
        &args.approach,
        source_kernel,
        bounds,
        Some(&inputs),
        Some(run_on_target),
    )
    .with_context(|| loaded.file.clone())?;
    let lowered;
    let k = match lowering {
        None => source_kernel,
        Some(a) => {
            let module = lalo_ir::Module {
                kernels: vec![source_kernel.clone()],
            };
            let pipeline = args.approach.pipeline_of(a, bounds);
            let (module, _) = lalo_passes::manager::run_pipeline(
                &pipeline,
                module,
                &Default::default(),
                &mut |_| {},
            )?;
            lowered = module;
            &lowered.kernels[0]
        }
    };
    let outputs = run_on(target, k, &inputs, args).with_context(|| loaded.file.clone())?;
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create output directory `{}`", dir.display()))?;
    }
    for (o, data) in k.outputs.iter().zip(&outputs) {
        if let Some(dir) = &args.out_dir {
            let path = dir.join(format!("{}.bin", o.name));
            std::fs::write(&path, data.to_le_bytes())
                .with_context(|| format!("cannot write `{}`", path.display()))?;
        }
        println!("{}", summarize(&o.name, data));
    }
    Ok(())
}
