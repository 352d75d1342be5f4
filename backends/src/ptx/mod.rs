//! The PTX backend: a printer of the structured form ([`crate::structured`]) into NVIDIA's PTX ISA (8.0, a
//! `.visible .entry` for sm_86 by default), for NVIDIA's assembler `ptxas` to turn into SASS, which NVIDIA's
//! `nvdisasm` lists and [`report`] counts.
//!
//! The entry's parameters mirror [`crate::layout`]'s bindings: the uniform block (`params`), then per input
//! buffer its address and element count (`NAME`, `NAME_len`), per output buffer its address, and the scratch
//! buffer's address; every address is a global one. An invocation's coordinate along an axis is
//! `ctaid * ntid + tid` (the structured form adds the grid offset and returns outside the grid itself).
//!
//! Mapping: every 32-bit value (bools as 0 or 1) is a `.b32` register, a register vector one register per
//! element, dynamic element access a compare-and-select chain; array locals are `.local` arrays read and
//! written with `ld.local`/`st.local`; `if` and `while` become labels and branches. Floats are IEEE without
//! fast-math: `add`/`sub`/`mul` carry `.rn` (which keeps ptxas from contracting them into `fma`), `div.rn`,
//! `sqrt.rn`, `fma.rn`, no `.ftz`. Every other numeric rule was made explicit by the structured form.

mod emit;
mod ptxas;
mod sass;

pub use ptxas::{
    assemble, cache_path, find_ptxas, has_line_info, parse_report, ptxas, Assembled, PtxasError,
    PtxasStats,
};
pub use sass::{
    classify, disassemble, disassemble_with, find_nvdisasm, nvdisasm_cache_path, occupancy,
    opcodes, report, sass_by_line, sass_stats, sm_limits, Occupancy, PtxReport, SassKind,
    SassStats, SmLimits,
};

use crate::structured::{self, BuildError};
use lalo_ir::Kernel;

/// How a kernel becomes PTX.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PtxOptions {
    /// What an out-of-range `vec_index` / `vec_write` does.
    pub bounds: lalo_ir::BoundsPolicy,
    /// The `.target` architecture, as `sm_NN` without the prefix (86: GA10x such as the RTX 3070; 90: H100).
    pub sm: u32,
    /// Where the structured form's array locals (the vecs it did not put in registers) go.
    pub arrays: ArrayStorage,
    /// Line info: a `.loc` per statement of the structured form, its line the statement's number plus one
    /// ([`crate::structured::StatementIds`]), so that `nvdisasm -g` attributes each SASS instruction to one.
    pub line_info: bool,
}

/// Where array locals go in the PTX: the structured form's decision, or registers regardless.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ArrayStorage {
    /// A `.local` array, read and written with `ld.local`/`st.local` (what the structured form decided).
    #[default]
    Local,
    /// One register per element, a dynamic element access a compare-and-select over all of them (what lalo
    /// does for a vec of up to four elements), so that ptxas is shown both forms at every size.
    Registers,
}

impl Default for PtxOptions {
    fn default() -> Self {
        PtxOptions {
            bounds: lalo_ir::BoundsPolicy::Restrict,
            sm: 86,
            arrays: ArrayStorage::Local,
            line_info: false,
        }
    }
}

/// Why a kernel could not be printed as PTX.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PtxError {
    /// The structured form could not be built.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// A workgroup stack larger than the shared memory a block may declare statically.
    #[error(
        "workgroup-stack needs {bytes} bytes of shared memory per block (64 invocations x {words} words), \
         more than the {limit} a CUDA block declares statically; use a smaller stack or another lowering"
    )]
    SharedMemory {
        /// Bytes the kernel's workgroup scratch needs per block.
        bytes: u64,
        /// Words per invocation.
        words: u32,
        /// The limit.
        limit: u64,
    },
}

/// Whether `k`'s workgroup scratch, if any, fits the static shared memory of a block.
pub fn check_shared_memory(k: &Kernel) -> Result<(), PtxError> {
    match k.scratch {
        Some(s)
            if s.layout == lalo_ir::ScratchLayout::Workgroup
                && s.workgroup_bytes() > crate::simt::MAX_STATIC_SHARED_BYTES =>
        {
            Err(PtxError::SharedMemory {
                bytes: s.workgroup_bytes(),
                words: s.per_invocation,
                limit: crate::simt::MAX_STATIC_SHARED_BYTES,
            })
        }
        _ => Ok(()),
    }
}

/// PTX text for `k`; refused where its workgroup stack does not fit a block's shared memory.
pub fn emit(k: &Kernel, o: &PtxOptions) -> Result<String, PtxError> {
    check_shared_memory(k)?;
    let sf = structured::build(k, o.bounds)?;
    Ok(emit_structured(k, &sf, o))
}

/// PTX text for `k` from its structured form `sf`, built under `o.bounds`.
pub fn emit_structured(k: &Kernel, sf: &structured::Function, o: &PtxOptions) -> String {
    emit::Printer::new(k, sf).print(o)
}
