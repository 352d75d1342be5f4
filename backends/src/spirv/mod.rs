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

/// Why `spirv-val` did not accept a module.
#[derive(Debug, thiserror::Error)]
pub enum SpirvValError {
    /// The validator could not be run.
    #[error("spirv-val could not be run ({0}): install SPIRV-Tools (Debian package spirv-tools)")]
    NotRun(#[source] std::io::Error),
    /// The validator rejected the module; its report.
    #[error("spirv-val rejects the module:\n{0}")]
    Rejected(String),
}

/// Validates `words` with SPIRV-Tools' `spirv-val` under Vulkan 1.1 rules, the checks rspirv's builder
/// does not make (an external program: the tests run it on every module they emit).
pub fn spirv_val(words: &[u32]) -> Result<(), SpirvValError> {
    // Tests validate in parallel: a counter keeps the temporary files apart.
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = std::env::temp_dir().join(format!("lalo-spirv-val-{}-{n}.spv", std::process::id()));
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    std::fs::write(&path, bytes).map_err(SpirvValError::NotRun)?;
    let out = std::process::Command::new("spirv-val")
        .args(["--target-env", "vulkan1.1"])
        .arg(&path)
        .output();
    let _ = std::fs::remove_file(&path);
    let out = out.map_err(SpirvValError::NotRun)?;
    if out.status.success() {
        Ok(())
    } else {
        Err(SpirvValError::Rejected(format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )))
    }
}
