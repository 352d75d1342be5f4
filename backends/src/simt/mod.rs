//! A SIMT execution model: the structured form run in warps of lanes in lockstep, with counters a GPU cost
//! model rests on.
//!
//! [`run_kernel`] executes a kernel's structured form ([`crate::structured`]) warp by warp. Each warp holds
//! `warp_width` consecutive invocations of a workgroup (the runtime's default workgroup,
//! [`crate::layout::workgroup_for`]: 8x8 for a 2D grid, 64 for a 1D one, linearised x first), and runs every
//! statement once for all its active lanes:
//! - `If`: the lanes whose condition is true run the then block, then the others the else block (an arm
//!   with no active lane is skipped); all reconverge after the `If`;
//! - `While`: the lanes still in the loop run the header; those whose condition is false leave and wait;
//!   the rest run the body; all reconverge at the loop's exit, when no lane is left in it;
//! - `Return`: the lanes end; the grid's edge is such a `Return`.
//!
//! The outputs are the interpreter's (the tests compare them on every example and on the traversal kernel
//! under every lowering). The [`Counters`] are exact and deterministic, and follow the rules below.
//!
//! **Instructions.** One warp instruction is issued per statement or value a warp executes with at least one
//! active lane, counted per kind: arithmetic, compares, selects, conversions and
//! the invocation id 1; bitcasts, constants, uniforms and buffer lengths 0 (a register reinterpretation, or
//! an operand from the constant bank); a register-vector splat `n`; an element of a register vector at a
//! constant index 0 to read and 1 to replace, at a dynamic index `2(n-1)` to read and `2n` to replace (a
//! compare and a select per element); loads and stores of locals held in registers 0 (copies a register
//! allocator coalesces); every memory access (buffer, scratch, local memory, output) 1 per element; an `If`
//! 1 (the branch), each evaluation of a `While`'s condition 1, a `Return` 1. SIMT efficiency is the mean
//! fraction of active lanes over the issued instructions.
//!
//! **Memory.** Each memory instruction moves the distinct 32-byte sectors its active lanes touch (no cache:
//! what the L1 would request). Addresses: element `i` of an input or output buffer is byte `4i` of that
//! buffer; scratch word `w` is byte `4w` of the scratch buffer, so the global-stack layouts are measured as
//! lowered (thread-major slabs, interleaved words). A local array lives in *local memory* when it is an
//! array local (`N > 4`) accessed at a dynamic index somewhere in the function; the hardware interleaves
//! local memory per lane, so element `i` of lane `l` is word `i * warp_width + l` of the warp's slice, and
//! lanes touching the same element coalesce (one sector per 8 lanes). Everything else (scalars, register
//! vectors, arrays indexed only by constants) is in registers and moves no sectors.
//!
//! **Caches** ([`cache`], [`trace`]): each warp's sectors are also recorded at addresses of one space, and
//! replayed through a profile's per-SM L1s and shared L2 ([`SimtRun::cached`]), which gives the sectors
//! each level serves and a time model that charges each level at its own bandwidth ([`model`]).
//!
//! **Workgroup memory** (workgroup-stack's scratch): a warp instruction on it is issued once per wavefront
//! its bank conflicts take ([`cache::shared_wavefronts`]: 32 banks of 4-byte words) and moves no sectors.
//!
//! **Registers** ([`registers`]): the most 32-bit words live at once per lane, by liveness over the
//! structured form, or ptxas's count of lalo's PTX where asked and installed ([`calibrate`]). **Time**
//! ([`model`]): a roofline over named GPU profiles.

pub mod cache;
pub mod calibrate;
mod exec;
pub mod model;
mod regs;
pub mod trace;

pub use calibrate::{ProfileRegisters, RegistersFrom, WeightedSass};
pub use regs::{registers, Registers};

use crate::inputs::{check_inputs, BufferData, InputError, Inputs};
use crate::structured::{self, BuildError};
use lalo_ir::{BoundsPolicy, Kernel};

/// Shared memory a CUDA block may declare statically on both modelled GPUs (compute capability 8.6 and
/// 9.0; more needs the dynamic, opt-in kind): CUDA C++ Programming Guide, "Shared Memory".
pub const MAX_STATIC_SHARED_BYTES: u64 = 48 * 1024;

/// The widest warp the model runs (its active masks are 64-bit).
pub const MAX_WARP_WIDTH: u32 = 64;

/// A GPU's warp width, and the default.
pub const DEFAULT_WARP_WIDTH: u32 = 32;

/// How to run a kernel in the SIMT model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimtOptions {
    /// Lanes per warp, 1 to [`MAX_WARP_WIDTH`].
    pub warp_width: u32,
    /// `while` iterations allowed per invocation, over all loops together (as in the interpreter).
    pub fuel: u64,
    /// The bounds policy the structured form is built with.
    pub bounds: BoundsPolicy,
    /// Worker threads: 0 uses rayon's global pool, 1 runs sequentially (kernels with scratch always do).
    pub threads: usize,
    /// Where each profile's registers per thread come from.
    pub registers: RegistersFrom,
    /// Record every warp's sector trace for the cache model ([`trace`]; up to
    /// [`trace::MAX_TRACED_ACCESSES`]).
    pub trace: bool,
}

impl Default for SimtOptions {
    fn default() -> Self {
        SimtOptions {
            warp_width: DEFAULT_WARP_WIDTH,
            fuel: crate::interp::DEFAULT_FUEL,
            bounds: BoundsPolicy::Restrict,
            threads: 0,
            registers: RegistersFrom::Estimate,
            trace: true,
        }
    }
}

/// Sectors of 32 bytes moved, by what was accessed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Sectors {
    /// Reads of each input buffer, in declaration order.
    pub inputs: Vec<u64>,
    /// Writes of the output buffers.
    pub outputs: u64,
    /// Reads of the global-stack scratch buffer.
    pub scratch_load: u64,
    /// Writes of the global-stack scratch buffer.
    pub scratch_store: u64,
    /// Reads of local arrays in local memory.
    pub local_load: u64,
    /// Writes of local arrays in local memory.
    pub local_store: u64,
}

impl Sectors {
    /// Reads of all input buffers.
    pub fn input_total(&self) -> u64 {
        self.inputs.iter().sum()
    }

    /// Scratch reads and writes.
    pub fn scratch(&self) -> u64 {
        self.scratch_load + self.scratch_store
    }

    /// Local-memory reads and writes.
    pub fn local(&self) -> u64 {
        self.local_load + self.local_store
    }

    /// Every sector moved.
    pub fn total(&self) -> u64 {
        self.input_total() + self.outputs + self.scratch() + self.local()
    }

    fn add(&mut self, o: &Sectors) {
        if self.inputs.len() < o.inputs.len() {
            self.inputs.resize(o.inputs.len(), 0);
        }
        for (a, b) in self.inputs.iter_mut().zip(&o.inputs) {
            *a += b;
        }
        self.outputs += o.outputs;
        self.scratch_load += o.scratch_load;
        self.scratch_store += o.scratch_store;
        self.local_load += o.local_load;
        self.local_store += o.local_store;
    }
}

/// What one run of a kernel did, counted warp by warp.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Lanes per warp.
    pub warp_width: u32,
    /// Warps launched (every workgroup's, edge workgroups included).
    pub warps: u64,
    /// Invocations inside the grid.
    pub invocations: u64,
    /// Warp instructions issued.
    pub instructions: u64,
    /// Active lanes summed over the issued instructions.
    pub lane_instructions: u64,
    /// Warp memory instructions (each element of a buffer, scratch, local-memory or output access).
    pub memory_instructions: u64,
    /// Of them, to local memory.
    pub local_instructions: u64,
    /// Warp instructions on workgroup memory (workgroup-stack's scratch).
    pub shared_instructions: u64,
    /// Wavefronts they took: one each, and one more per extra distinct word a bank serves (bank
    /// conflicts); each wavefront is an issued instruction.
    pub shared_wavefronts: u64,
    /// Sectors moved by kind.
    pub sectors: Sectors,
    /// Warp executions (with an active lane) of each statement, by its number
    /// ([`crate::structured::StatementIds`]); a `While` counts each evaluation of its condition.
    pub statements: Vec<u64>,
}

impl Counters {
    /// Active lanes / warp width, averaged over the issued instructions (1 when none were issued).
    pub fn efficiency(&self) -> f64 {
        if self.instructions == 0 {
            1.0
        } else {
            self.lane_instructions as f64 / (self.instructions as f64 * f64::from(self.warp_width))
        }
    }

    /// Sectors per warp memory instruction (0 when there were none).
    pub fn sectors_per_access(&self) -> f64 {
        if self.memory_instructions == 0 {
            0.0
        } else {
            self.sectors.total() as f64 / self.memory_instructions as f64
        }
    }

    fn add(&mut self, o: &Counters) {
        self.warps += o.warps;
        self.invocations += o.invocations;
        self.instructions += o.instructions;
        self.lane_instructions += o.lane_instructions;
        self.memory_instructions += o.memory_instructions;
        self.local_instructions += o.local_instructions;
        self.shared_instructions += o.shared_instructions;
        self.shared_wavefronts += o.shared_wavefronts;
        self.sectors.add(&o.sectors);
        if self.statements.len() < o.statements.len() {
            self.statements.resize(o.statements.len(), 0);
        }
        for (a, b) in self.statements.iter_mut().zip(&o.statements) {
            *a += b;
        }
    }
}

/// The outputs of a SIMT run, its counters and the kernel's register estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct SimtRun {
    /// The output buffers, in declaration order (as [`crate::interp::run_kernel`] returns them).
    pub outputs: Vec<BufferData>,
    /// What the warps did.
    pub counters: Counters,
    /// Live registers per lane (the liveness estimate).
    pub registers: Registers,
    /// The registers each profile is modelled with, in [`model::PROFILES`] order.
    pub profiles: Vec<ProfileRegisters>,
    /// Every warp's sector trace, or why there is none.
    pub traces: Result<trace::Traces, String>,
    /// Each invocation's warp's [`Counters::efficiency`], row-major over the grid (x first).
    pub warp_efficiency: Vec<f32>,
}

impl SimtRun {
    /// The modelled time on each profile, with the registers [`SimtRun::profiles`] gives it.
    pub fn modelled(&self) -> Vec<(&'static model::Profile, &ProfileRegisters, model::Estimate)> {
        model::PROFILES
            .iter()
            .zip(&self.profiles)
            .map(|(p, r)| (p, r, model::estimate_with(&self.counters, r.registers, p)))
            .collect()
    }

    /// The modelled time on each profile with its caches (the traces replayed through its hierarchy), in
    /// [`model::PROFILES`] order; why not, where the run has no trace.
    pub fn cached(&self) -> Vec<Result<model::CachedEstimate, String>> {
        model::PROFILES
            .iter()
            .zip(&self.profiles)
            .map(|(p, r)| {
                let traces = self.traces.as_ref().map_err(Clone::clone)?;
                let h = traces.replay(&p.hierarchy(r.registers))?;
                Ok(model::estimate_cached(&self.counters, &h, r.registers, p))
            })
            .collect()
    }
}

/// Why a SIMT run failed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SimtError {
    /// The inputs do not fit the kernel.
    #[error("{0}")]
    Inputs(#[from] InputError),
    /// The kernel has no structured form.
    #[error("{0}")]
    Build(#[from] BuildError),
    /// The warp width is out of range.
    #[error("a warp has 1 to {MAX_WARP_WIDTH} lanes, not {0}")]
    WarpWidth(u32),
    /// Workgroup-stack's memory is more than a workgroup may declare statically.
    #[error("kernel `{kernel}`: its workgroup stack needs {bytes} bytes of shared memory per workgroup; a \
             block declares at most {MAX_STATIC_SHARED_BYTES} statically on the modelled GPUs (a smaller \
             stack, or global-stack, fits)")]
    SharedTooLarge {
        /// The kernel.
        kernel: String,
        /// Bytes it needs.
        bytes: u64,
    },
    /// An invocation ran more `while` iterations than its fuel allows.
    #[error("loop fuel ({fuel} iterations) exhausted, invocation ({}, {}) of kernel `{kernel}`", invocation.0, invocation.1)]
    FuelExhausted {
        /// The kernel.
        kernel: String,
        /// The invocation, `(x, y)`.
        invocation: (u32, u32),
        /// The fuel it had.
        fuel: u64,
    },
    /// An access out of range: a vector element under `unchecked`, or a scratch word.
    #[error("{what} at index {index}, outside its {len} elements, invocation ({}, {}) of kernel `{kernel}`", invocation.0, invocation.1)]
    OutOfRange {
        /// The kernel.
        kernel: String,
        /// What was accessed.
        what: &'static str,
        /// The index used.
        index: u32,
        /// The number of elements.
        len: u64,
        /// The invocation, `(x, y)`.
        invocation: (u32, u32),
    },
}

/// Runs `k` over `inputs.grid` in warps and returns its outputs, counters and register estimate.
pub fn run_kernel(k: &Kernel, inputs: &Inputs, opts: &SimtOptions) -> Result<SimtRun, SimtError> {
    if !(1..=MAX_WARP_WIDTH).contains(&opts.warp_width) {
        return Err(SimtError::WarpWidth(opts.warp_width));
    }
    check_inputs(k, inputs)?;
    if let Some(s) = k
        .scratch
        .filter(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
    {
        if s.workgroup_bytes() > MAX_STATIC_SHARED_BYTES {
            return Err(SimtError::SharedTooLarge {
                kernel: k.name.clone(),
                bytes: s.workgroup_bytes(),
            });
        }
    }
    let f = structured::build(k, opts.bounds)?;
    let registers = registers(&f);
    let (outputs, counters, traces, warp_efficiency) = exec::run(k, &f, inputs, opts)?;
    let profiles =
        calibrate::profile_registers(k, &f, opts.bounds, &registers, opts.registers, &counters);
    Ok(SimtRun {
        outputs,
        counters,
        registers,
        profiles,
        traces,
        warp_efficiency,
    })
}
