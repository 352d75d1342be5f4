//! The PTX study (`lalo bench ptx`): what NVIDIA's compiler does with each lowering. A *cell* is one kernel
//! under one lowering at one stack size `N`, printed as PTX for one architecture and assembled by `ptxas`
//! (optionally under a `--maxrregcount`); the row holds ptxas's registers, stack frame and spills, the SASS
//! instructions by kind as `nvdisasm` lists them, the occupancy in blocks of 64 threads, and beside them the
//! SIMT model's own estimate of the live registers and local words (`lalo_backends::simt::registers`).
//!
//! Nothing is timed: ptxas's decisions depend on the PTX and on ptxas's version only, so cells run in
//! parallel on rayon's threads.
//!
//! Two producers write the PTX (`producer`): lalo's PTX printer and the seed's path, lalo's LLVM IR printer
//! compiled by LLVM 16's `opt` and `llc` for NVPTX ([`lalo_backends::llvm`]). Who decides where a vector
//! lives is recorded (`storage_by`): `lalo` (the structured form puts a `vec` of up to four elements in
//! registers and a longer one in a `.local` array), `registers` (lalo's printer told to keep every `vec` in
//! registers, [`ArrayStorage::Registers`]) or `llvm` (LLVM vectors, which LLVM's passes keep in registers
//! or put in a local-memory depot); `ptx_local_arrays` and `ptx_local_words` count the `.local` arrays of
//! the PTX. ptxas may then keep a `.local` array in registers after all (a zero stack frame) or spill
//! registers to local memory.

use crate::compile_time::{KernelSource, Lowering};
use crate::csv::{self, Table};
use anyhow::{anyhow, Result};
use lalo_backends::ptx::{self, ArrayStorage, PtxOptions, PtxReport};
use lalo_backends::{llvm, simt, structured};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::manager::{run_pipeline, RunOptions};
use rayon::prelude::*;

/// The columns of the PTX CSV, in order.
pub const COLUMNS: &[&str] = &[
    "kernel",
    "approach",
    "variant",
    "stack",
    "bounds",
    "sm",
    "maxrregcount",
    "producer",
    "storage_by",
    "ptx_local_arrays",
    "ptx_local_words",
    "registers",
    "stack_frame_bytes",
    "spill_store_bytes",
    "spill_load_bytes",
    "sass_instructions",
    "sass_local_loads",
    "sass_local_stores",
    "sass_global_loads",
    "sass_global_stores",
    "sass_generic_loads",
    "sass_generic_stores",
    "sass_other_memory",
    "sass_branches",
    "sass_float",
    "sass_integer",
    "sass_conversions",
    "sass_other",
    "occupancy_warps",
    "occupancy_max_warps",
    "occupancy_limit",
    "simt_live_words",
    "simt_local_words",
    "status",
    "error",
];

/// A kernel of the PTX sweep.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PtxKernel {
    /// The traversal kernel or a `.lalo` file, as the compile sweep builds them.
    Source(KernelSource),
    /// `raytrace-node`: the traversal kernel with the seed's stack of whole 9-scalar node records on
    /// acc-bvh's nested-tuple pile ([`lalo_raytrace::kernel::node_record`]); it has no `vec`, so every
    /// lowering leaves it as it is.
    NodeRecord,
}

impl PtxKernel {
    /// `raytrace-node`, or what [`KernelSource::parse`] takes.
    pub fn parse(s: &str) -> PtxKernel {
        match s {
            "raytrace-node" => PtxKernel::NodeRecord,
            s => PtxKernel::Source(KernelSource::parse(s)),
        }
    }

    /// The name in the CSV.
    pub fn name(&self) -> String {
        match self {
            PtxKernel::Source(k) => k.name(),
            PtxKernel::NodeRecord => "raytrace-node".into(),
        }
    }

    /// The kernel at stack size `n`.
    pub fn build(&self, n: u32) -> Result<Kernel> {
        match self {
            PtxKernel::Source(k) => k.build(n),
            PtxKernel::NodeRecord => lalo_raytrace::kernel::node_record::node_stack_kernel(n),
        }
    }

    /// The bounds policy it is compiled with: what `lalo render` compiles the traversal kernels with
    /// (`unchecked`: every stack access is guarded), else the default `restrict`.
    pub fn bounds(&self) -> BoundsPolicy {
        match self {
            PtxKernel::Source(KernelSource::File(_)) => BoundsPolicy::Restrict,
            _ => BoundsPolicy::Unchecked,
        }
    }
}

/// Who writes the PTX of a cell, and so who decides where its vectors live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Producer {
    /// lalo's PTX printer, with array locals where it is told.
    Lalo(ArrayStorage),
    /// lalo's LLVM IR printer, then LLVM 16's `opt -O3` and `llc -O3` for NVPTX.
    Llvm,
}

impl Producer {
    /// The producers of `ptx_from` (`lalo`, `llvm`) x `arrays` (which only lalo's printer takes).
    pub fn all(ptx_from: &[&str], arrays: &[ArrayStorage]) -> Result<Vec<Producer>> {
        let mut out = Vec::new();
        for &from in ptx_from {
            match from {
                "lalo" => out.extend(arrays.iter().map(|&a| Producer::Lalo(a))),
                "llvm" => out.push(Producer::Llvm),
                other => return Err(anyhow!("unknown PTX producer `{other}` (lalo, llvm)")),
            }
        }
        Ok(out)
    }

    /// The `producer` column: `lalo` or `llvm`.
    pub fn name(self) -> &'static str {
        match self {
            Producer::Lalo(_) => "lalo",
            Producer::Llvm => "llvm",
        }
    }

    /// The `storage_by` column: `lalo` (its threshold of four), `registers` (every vec in registers) or
    /// `llvm`.
    pub fn storage_by(self) -> &'static str {
        match self {
            Producer::Lalo(ArrayStorage::Local) => "lalo",
            Producer::Lalo(ArrayStorage::Registers) => "registers",
            Producer::Llvm => "llvm",
        }
    }
}

/// A PTX sweep: every kernel x lowering x N x producer x architecture x register limit.
#[derive(Clone, Debug)]
pub struct PtxSweep {
    pub kernels: Vec<PtxKernel>,
    pub lowerings: Vec<Lowering>,
    pub stacks: Vec<u32>,
    pub producers: Vec<Producer>,
    pub sms: Vec<u32>,
    /// `None` for ptxas's own choice.
    pub maxrregcounts: Vec<Option<u32>>,
}

impl PtxSweep {
    /// The rows the sweep makes.
    pub fn rows(&self) -> usize {
        self.kernels.len()
            * self.lowerings.len()
            * self.stacks.len()
            * self.producers.len()
            * self.sms.len()
            * self.maxrregcounts.len()
    }
}

/// One cell's result.
#[derive(Clone, Debug)]
pub struct PtxRow {
    pub kernel: String,
    pub lowering: Lowering,
    pub stack: u32,
    pub bounds: BoundsPolicy,
    pub sm: u32,
    pub maxrregcount: Option<u32>,
    pub producer: Producer,
    /// `.local` arrays in the printed PTX and their words.
    pub local_arrays: usize,
    pub local_words: u64,
    pub simt: Option<simt::Registers>,
    /// ptxas's and nvdisasm's findings, or why there are none (LLVM's messages where it made no PTX).
    pub report: Result<PtxReport, String>,
}

/// `.local` arrays of a PTX module and their 32-bit words: lalo's `.local .align 4 .b32 a0[N];` and LLVM's
/// `.local .align 16 .b8 __local_depot0[BYTES];`.
pub fn local_arrays(ptx: &str) -> (usize, u64) {
    let mut n = (0, 0);
    for line in ptx.lines().filter(|l| l.trim_start().starts_with(".local")) {
        let len = line
            .split_once('[')
            .and_then(|(_, r)| r.split_once(']'))
            .and_then(|(l, _)| l.parse::<u64>().ok())
            .unwrap_or(0);
        let bits = [".b8", ".b16", ".b32", ".b64"]
            .iter()
            .zip([8, 16, 32, 64])
            .find(|(t, _)| line.split_whitespace().any(|w| w == **t))
            .map_or(32, |(_, b)| b);
        n.0 += 1;
        n.1 += (len * bits).div_ceil(32);
    }
    n
}

/// The PTX of one cell for `sm_{sm}`, or why there is none.
fn produce(
    k: &Kernel,
    sf: &structured::Function,
    bounds: BoundsPolicy,
    producer: Producer,
    sm: u32,
) -> Result<String, String> {
    // A workgroup stack beyond a block's static shared memory is refused (ptxas would refuse the module), and
    // recorded as such rather than as a tool's failure.
    ptx::check_shared_memory(k).map_err(|e| format!("{REFUSED}{e}"))?;
    match producer {
        Producer::Lalo(arrays) => Ok(ptx::emit_structured(
            k,
            sf,
            &PtxOptions {
                bounds,
                sm,
                arrays,
                line_info: false,
            },
        )),
        Producer::Llvm => {
            llvm::to_ptx(&llvm::emit_structured(k, sf), sm).map_err(|e| e.to_string())
        }
    }
}

/// How the error of a cell the sweep refuses (rather than one a tool failed on) begins.
pub const REFUSED: &str = "refused: ";

/// Whether the cell ran ptxas and nvdisasm or was refused before; an error that is neither is a failure.
pub fn failed(r: &PtxRow) -> bool {
    r.report.as_ref().is_err_and(|e| !e.starts_with(REFUSED))
}

/// The lowered kernel of one cell.
fn lowered(kernel: &PtxKernel, lowering: Lowering, stack: u32) -> Result<Kernel> {
    let k = kernel.build(stack)?;
    let bounds = kernel.bounds();
    let (m, _) = run_pipeline(
        &lowering.pipeline(bounds),
        Module { kernels: vec![k] },
        &RunOptions::default(),
        &mut |_| {},
    )
    .map_err(|e| anyhow!("{lowering}: {e}"))?;
    Ok(m.kernels
        .into_iter()
        .next()
        .expect("one kernel in, one out"))
}

/// Runs every cell of `cfg`; `progress` is called once per finished row (from rayon's threads).
pub fn sweep(cfg: &PtxSweep, progress: &(dyn Fn(&PtxRow) + Sync)) -> Result<Vec<PtxRow>> {
    let mut cells = Vec::new();
    for kernel in &cfg.kernels {
        for &lowering in &cfg.lowerings {
            for &stack in &cfg.stacks {
                cells.push((kernel, lowering, stack));
            }
        }
    }
    // Deeply nested kernels (the node-record pile, cond-tree ladders) recurse deeply in the printers.
    let pool = rayon::ThreadPoolBuilder::new()
        .stack_size(256 << 20)
        .build()
        .map_err(|e| anyhow!("cannot start the sweep's threads: {e}"))?;
    let rows: Vec<Vec<PtxRow>> = pool.install(|| {
        cells
            .par_iter()
            .map(|&(kernel, lowering, stack)| -> Result<Vec<PtxRow>> {
                let k = lowered(kernel, lowering, stack)?;
                let bounds = kernel.bounds();
                let sf =
                    structured::build(&k, bounds).map_err(|e| anyhow!("{}: {e}", kernel.name()))?;
                let estimate = simt::registers(&sf);
                let mut out = Vec::new();
                for (&producer, &sm) in cfg
                    .producers
                    .iter()
                    .flat_map(|p| cfg.sms.iter().map(move |s| (p, s)))
                {
                    let text = produce(&k, &sf, bounds, producer, sm);
                    let (local_arrays, local_words) = text.as_deref().map_or((0, 0), local_arrays);
                    for &maxrreg in &cfg.maxrregcounts {
                        let row = PtxRow {
                            kernel: kernel.name(),
                            lowering,
                            stack,
                            bounds,
                            sm,
                            maxrregcount: maxrreg,
                            producer,
                            local_arrays,
                            local_words,
                            simt: Some(estimate),
                            report: text.as_deref().map_err(Clone::clone).and_then(|t| {
                                ptx::report(t, sm, maxrreg).map_err(|e| e.to_string())
                            }),
                        };
                        progress(&row);
                        out.push(row);
                    }
                }
                Ok(out)
            })
            .collect::<Result<_>>()
    })?;
    Ok(rows.into_iter().flatten().collect())
}

/// The rows as the PTX CSV.
pub fn table(rows: &[PtxRow]) -> Table {
    let mut t = Table::new(COLUMNS);
    for r in rows {
        let ok = r.report.as_ref().ok();
        let p = ok.map(|r| r.ptxas);
        let s = ok.map(|r| r.sass);
        let o = ok.and_then(|r| r.occupancy);
        // The node-record kernel's stack is a nested-tuple pile, not a `vec`: no lowering changes it.
        let (approach, variant) = if r.kernel == PtxKernel::NodeRecord.name() {
            ("acc-bvh-pile", "-")
        } else {
            (r.lowering.family(), r.lowering.variant().unwrap_or("-"))
        };
        let mut row = vec![
            r.kernel.clone(),
            approach.to_string(),
            variant.to_string(),
            r.stack.to_string(),
            r.bounds.name().to_string(),
            r.sm.to_string(),
            csv::int(r.maxrregcount),
            r.producer.name().to_string(),
            r.producer.storage_by().to_string(),
            r.local_arrays.to_string(),
            r.local_words.to_string(),
        ];
        row.extend(
            [
                p.map(|p| p.registers),
                p.map(|p| p.stack_frame_bytes),
                p.map(|p| p.spill_store_bytes),
                p.map(|p| p.spill_load_bytes),
                s.map(|s| s.instructions),
                s.map(|s| s.local_loads),
                s.map(|s| s.local_stores),
                s.map(|s| s.global_loads),
                s.map(|s| s.global_stores),
                s.map(|s| s.generic_loads),
                s.map(|s| s.generic_stores),
                s.map(|s| s.other_memory),
                s.map(|s| s.branches),
                s.map(|s| s.float),
                s.map(|s| s.integer),
                s.map(|s| s.conversions),
                s.map(|s| s.other),
                o.map(|o| o.warps),
                o.map(|o| o.max_warps),
            ]
            .map(csv::int),
        );
        row.push(o.map_or(String::new(), |o| o.limit.to_string()));
        row.push(csv::int(r.simt.map(|s| s.live_words)));
        row.push(csv::int(r.simt.map(|s| s.local_words)));
        match &r.report {
            Ok(_) => row.extend(["ok".to_string(), String::new()]),
            Err(e) => match e.strip_prefix(REFUSED) {
                Some(why) => row.extend(["refused".to_string(), why.to_string()]),
                None => row.extend(["error".to_string(), e.clone()]),
            },
        }
        t.push(row);
    }
    t
}

/// One line per row, for the terminal.
pub fn format_row(r: &PtxRow) -> String {
    let cell = format!(
        "{} {} N={} {} sm_{}{}",
        r.kernel,
        r.lowering,
        r.stack,
        r.producer.storage_by(),
        r.sm,
        r.maxrregcount
            .map_or(String::new(), |n| format!(" maxrreg {n}"))
    );
    match &r.report {
        Ok(rep) => format!(
            "{cell}: {} regs, {} B stack frame, {} B spilled, {} SASS ({} LDL, {} STL), {} of {} warps; model {} live words",
            rep.ptxas.registers,
            rep.ptxas.stack_frame_bytes,
            rep.ptxas.spill_store_bytes,
            rep.sass.instructions,
            rep.sass.local_loads,
            rep.sass.local_stores,
            rep.occupancy.map_or(0, |o| o.warps),
            rep.occupancy.map_or(0, |o| o.max_warps),
            r.simt.map_or(0, |s| s.live_words)
        ),
        Err(e) => format!("{cell}: error: {}", e.lines().next().unwrap_or("")),
    }
}
