//! The SPIR-V backend: a printer of the structured form ([`crate::structured`]) into a Vulkan 1.1 compute
//! shader (SPIR-V 1.3), assembled with rspirv.
//!
//! The module has one GLCompute entry point `main`; bindings follow [`crate::layout`]. Mapping: scalars and
//! register vectors are SSA values (`OpTypeVector` indexed with `OpVectorExtractDynamic` /
//! `OpVectorInsertDynamic`); array locals are `OpTypeArray` Function variables accessed through
//! `OpAccessChain`; structured `if` is a selection construct and `while` a loop construct whose header
//! computes the condition; scratch accesses go to the scratch storage buffer; float add, sub, mul and div
//! are decorated `NoContraction` so that no driver fuses them. Every decision about storage, bounds and
//! numerics was made in the structured form; this backend checks only SPIR-V's and Vulkan's own limits.

mod emit;

pub use emit::MAX_ID_BOUND;

use crate::structured::BuildError;
use lalo_ir::Kernel;

/// The SPIR-V printer's options: the shader options every printer takes.
pub type SpirvOptions = crate::layout::ShaderOptions;

/// Why a kernel could not be compiled to SPIR-V.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpirvError {
    /// The structured form could not be built: the kernel does not verify, a construct cannot be put in
    /// statement order, or a constant index breaks the `unchecked` promise.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// A target limit would be exceeded.
    #[error("kernel `{kernel}`: {limit} would be {value}, above the limit of {max}")]
    Limit {
        /// The kernel.
        kernel: String,
        /// The limit, in words.
        limit: &'static str,
        /// The value the kernel needs.
        value: u64,
        /// The largest value allowed.
        max: u64,
    },
}

/// Compiles `k` (a lowered kernel, verified here first) to the words of a SPIR-V 1.3 module.
pub fn emit(k: &Kernel, o: &SpirvOptions) -> Result<Vec<u32>, SpirvError> {
    let sf = crate::structured::build(k, o.bounds)?;
    emit::emit(k, &sf, o)
}

/// Compiles `k` from its structured form `sf`, built under `o.bounds`.
pub fn emit_structured(
    k: &Kernel,
    sf: &crate::structured::Function,
    o: &SpirvOptions,
) -> Result<Vec<u32>, SpirvError> {
    emit::emit(k, sf, o)
}

/// The text disassembly of a SPIR-V module (an error line if the words do not parse).
pub fn disassemble(words: &[u32]) -> String {
    use rspirv::binary::Disassemble;
    match rspirv::dr::load_words(words) {
        Ok(module) => module.disassemble(),
        Err(e) => format!("; not a SPIR-V module: {e}"),
    }
}
