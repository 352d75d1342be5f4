//! The SPIR-V backend: a lowered kernel -> a Vulkan 1.1 compute shader (SPIR-V 1.3), emitted with rspirv.
//!
//! The module has one GLCompute entry point `main`. Bindings follow [`crate::layout`]. Each invocation reads
//! `gl_GlobalInvocationID`, adds the grid offset, returns at once outside the grid, evaluates the kernel's body
//! and stores one element per output at `y * width + x`.
//!
//! How IR values map to SPIR-V:
//! - scalars are SSA values; tuples are flattened (a tuple is a Rust-side list of its components, never a
//!   SPIR-V struct), and the memory token has no run-time representation at all;
//! - `vec<T, 1>` is a scalar, `vec<T, 2..=4>` an `OpTypeVector` indexed with `OpVectorExtractDynamic` /
//!   `OpVectorInsertDynamic`, `vec<T, 5..>` an `OpTypeArray` in a Function-storage variable accessed through
//!   `OpAccessChain`, updated in place where [`lalo_ir::linearity`] proves the old value dead and copied
//!   otherwise;
//! - `if` is a selection construct whose arms store the result into Function variables; `while` is a loop
//!   construct over Function variables holding the state. An array that an arm (or a loop's init) made or
//!   updated itself becomes the result's variable, so a stack pushed in one arm and passed on in the other,
//!   and carried by a loop, is never copied;
//! - `scratch_load`/`scratch_store` are accesses to the scratch storage buffer at `offset - scratch_base` (the
//!   dispatch's first slab, see [`crate::layout`]), emitted in evaluation order;
//!   the backend checks that no token is used after a store (or a move into a loop's or an `if`'s state)
//!   consumed it, so that this order is the token order; each chain of tokens orders its own region, as
//!   global-stack lowering makes them.
//!
//! The kernel is verified first (at [`Stage::Lowered`](lalo_ir::verify::Stage::Lowered)); an ill-formed
//! kernel gives the verifier's errors, with their spans.
//!
//! Numerics follow docs/ir.md exactly: integer division and remainder are guarded, shift amounts masked,
//! `min`/`max` are compare + select, float to int casts saturate with NaN -> 0, `neg`/`abs` of floats are sign-bit
//! operations, and float arithmetic is decorated `NoContraction` so that no driver fuses it.

mod emit;
mod facts;

use lalo_ir::verify::VerifyError;
use lalo_ir::{BoundsPolicy, Kernel, Span};

/// Options of the SPIR-V backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SpirvOptions {
    /// How out-of-range `vec_index` / `vec_write` behave.
    pub bounds: BoundsPolicy,
    /// The workgroup size (`LocalSize`); [`SpirvOptions::AUTO_WORKGROUP`] picks one per kernel.
    pub workgroup: (u32, u32, u32),
}

impl SpirvOptions {
    /// The `workgroup` value that means "(8, 8, 1) for a 2D kernel, (64, 1, 1) for a 1D kernel".
    pub const AUTO_WORKGROUP: (u32, u32, u32) = (0, 0, 0);

    /// The workgroup size used for `k`.
    pub fn workgroup_for(&self, k: &Kernel) -> (u32, u32, u32) {
        match (self.workgroup, k.grid.dims) {
            (Self::AUTO_WORKGROUP, 2) => (8, 8, 1),
            (Self::AUTO_WORKGROUP, _) => (64, 1, 1),
            (w, _) => w,
        }
    }
}

impl Default for SpirvOptions {
    fn default() -> Self {
        SpirvOptions {
            bounds: BoundsPolicy::Restrict,
            workgroup: Self::AUTO_WORKGROUP,
        }
    }
}

/// Why a kernel could not be compiled to SPIR-V.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SpirvError {
    /// The verifier rejects the kernel (at stage `Lowered`): a type mismatch, an unbound variable, ...
    #[error("{}", verify_message(errors))]
    Verify {
        /// The verifier's errors, in source order; never empty.
        errors: Vec<VerifyError>,
    },
    /// The kernel breaks an invariant of the emitter that the verifier does not check.
    #[error("{span}: {construct}: {message}")]
    Invalid {
        /// The construct at fault (an operation's name, `while`, ...).
        construct: &'static str,
        /// Where it is.
        span: Span,
        /// What is wrong.
        message: String,
    },
    /// A well-typed construct this backend does not compile.
    #[error("{span}: {construct}: not supported by the SPIR-V backend: {message}")]
    Unsupported {
        /// The construct at fault.
        construct: &'static str,
        /// Where it is.
        span: Span,
        /// Why it is not supported.
        message: String,
    },
    /// A constant vector index out of range under the `unchecked` policy, which promises none.
    #[error("{span}: {construct} at constant index {index} is out of range for vec<_, {len}> under the unchecked bounds policy")]
    ConstIndexOutOfRange {
        /// `vec_index` or `vec_write`.
        construct: &'static str,
        /// The index.
        index: u32,
        /// The vector's length.
        len: u32,
        /// Where.
        span: Span,
    },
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
    /// rspirv refused an instruction: a bug in this backend, never the kernel's fault.
    #[error("internal error of the SPIR-V backend: {0}")]
    Internal(String),
}

/// The first verifier error, and how many more there are.
fn verify_message(errors: &[VerifyError]) -> String {
    match errors {
        [] => "the kernel does not verify".into(),
        [one] => one.to_string(),
        [first, rest @ ..] => {
            let s = if rest.len() == 1 { "" } else { "s" };
            format!("{first} (and {} more error{s})", rest.len())
        }
    }
}

/// Compiles `k` (a lowered kernel, verified here first) to the words of a SPIR-V 1.3 module.
pub fn emit(k: &Kernel, o: &SpirvOptions) -> Result<Vec<u32>, SpirvError> {
    emit::emit(k, o)
}

/// The text disassembly of a SPIR-V module (an error line if the words do not parse).
pub fn disassemble(words: &[u32]) -> String {
    use rspirv::binary::Disassemble;
    match rspirv::dr::load_words(words) {
        Ok(module) => module.disassemble(),
        Err(e) => format!("; not a SPIR-V module: {e}"),
    }
}
