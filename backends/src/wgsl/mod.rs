//! The WGSL backend: a printer of the structured form ([`crate::structured`]) into a `naga::Module`, which
//! naga's validator must accept before naga's WGSL writer prints it.
//!
//! Mapping: scalars and register vectors are naga expressions (`vecN<T>`, read with a dynamic `Access`,
//! inserted into through a function-local temporary); array locals are `var a: array<T, N>`; structured
//! `if` is `if`, and `while` is a `loop` that breaks when the condition is false; the scratch buffer of
//! global-stack code is `var<storage, read_write> scratch: array<u32>`; bindings follow [`crate::layout`].

mod emit;

use crate::layout::BindingLayout;
use crate::structured::{self, BuildError};
use lalo_ir::Kernel;
use naga::valid::{Capabilities, ValidationFlags, Validator};

/// WGSL's limit on the bytes of function-space variables of one function.
pub const MAX_FUNCTION_SPACE_BYTES: u32 = 8192;

/// WGSL's (and wgpu's default) limit on the invocations of one workgroup.
pub const MAX_WORKGROUP_INVOCATIONS: u32 = 256;

/// The WGSL printer's options: the shader options every printer takes.
pub type WgslOptions = crate::layout::ShaderOptions;

/// Why a kernel could not be emitted as WGSL.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WgslError {
    /// The structured form could not be built: the kernel does not verify, a construct cannot be put in
    /// statement order, or a constant index breaks the `unchecked` promise.
    #[error(transparent)]
    Build(#[from] BuildError),
    /// The kernel needs more function-space memory than WGSL allows.
    #[error("kernel `{kernel}`: {bytes} bytes of function-space variables exceed WGSL's limit of {limit} bytes per function")]
    FunctionSpaceLimit {
        /// The kernel.
        kernel: String,
        /// Bytes the emitted function would declare.
        bytes: u32,
        /// The limit, [`MAX_FUNCTION_SPACE_BYTES`].
        limit: u32,
    },
    /// The requested workgroup size is out of WGSL's limits.
    #[error("kernel `{kernel}`: workgroup size {size:?} is out of range: each of x, y must be 1..=256, z 1..=64, and x*y*z at most {limit}")]
    Workgroup {
        /// The kernel.
        kernel: String,
        /// The size asked for.
        size: (u32, u32, u32),
        /// The limit on invocations, [`MAX_WORKGROUP_INVOCATIONS`].
        limit: u32,
    },
    /// naga's validator rejected the module built (a bug of this backend, reported rather than written).
    #[error("kernel `{kernel}`: naga's validator rejected the emitted module: {message}")]
    Invalid {
        /// The kernel.
        kernel: String,
        /// naga's message.
        message: String,
    },
    /// naga's WGSL writer failed.
    #[error("kernel `{kernel}`: naga's WGSL writer failed: {message}")]
    Write {
        /// The kernel.
        kernel: String,
        /// naga's message.
        message: String,
    },
}

/// Builds and validates the `naga::Module` of `k`: one compute entry point `main`.
pub fn emit_module(k: &Kernel, o: &WgslOptions) -> Result<naga::Module, WgslError> {
    let sf = structured::build(k, o.bounds)?;
    emit_validated(k, &sf, o).map(|(m, _)| m)
}

/// Emits `k` as WGSL text, from a module that naga's validator accepted.
pub fn emit(k: &Kernel, o: &WgslOptions) -> Result<String, WgslError> {
    let sf = structured::build(k, o.bounds)?;
    emit_structured(k, &sf, o)
}

/// Emits WGSL text for `k` from its structured form `sf`, built under `o.bounds`.
pub fn emit_structured(
    k: &Kernel,
    sf: &structured::Function,
    o: &WgslOptions,
) -> Result<String, WgslError> {
    let (module, info) = emit_validated(k, sf, o)?;
    naga::back::wgsl::write_string(&module, &info, naga::back::wgsl::WriterFlags::empty()).map_err(
        |e| WgslError::Write {
            kernel: k.name.clone(),
            message: e.to_string(),
        },
    )
}

fn emit_validated(
    k: &Kernel,
    sf: &structured::Function,
    o: &WgslOptions,
) -> Result<(naga::Module, naga::valid::ModuleInfo), WgslError> {
    let workgroup = o.workgroup_for(k);
    check_workgroup(k, workgroup)?;
    // The structured form's locals are a lower bound of the function's variables: refuse early what can
    // never fit, before printing a module that may be large.
    let at_least = sf
        .locals
        .iter()
        .map(|l| match l.ty {
            structured::Ty::Scalar(_) => 4,
            structured::Ty::Vector(_, n) | structured::Ty::Array(_, n) => 4 * n,
        })
        .fold(0u32, u32::saturating_add);
    if at_least > MAX_FUNCTION_SPACE_BYTES {
        return Err(WgslError::FunctionSpaceLimit {
            kernel: k.name.clone(),
            bytes: at_least,
            limit: MAX_FUNCTION_SPACE_BYTES,
        });
    }
    let module = emit::build(k, sf, &BindingLayout::of(k), workgroup);
    let bytes = function_space_bytes(&module);
    if bytes > MAX_FUNCTION_SPACE_BYTES {
        return Err(WgslError::FunctionSpaceLimit {
            kernel: k.name.clone(),
            bytes,
            limit: MAX_FUNCTION_SPACE_BYTES,
        });
    }
    let info = Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&module)
        .map_err(|e| WgslError::Invalid {
            kernel: k.name.clone(),
            message: error_chain(&e),
        })?;
    Ok((module, info))
}

fn check_workgroup(k: &Kernel, (x, y, z): (u32, u32, u32)) -> Result<(), WgslError> {
    let ok = (1..=256).contains(&x)
        && (1..=256).contains(&y)
        && (1..=64).contains(&z)
        && u64::from(x) * u64::from(y) * u64::from(z) <= u64::from(MAX_WORKGROUP_INVOCATIONS);
    if ok {
        Ok(())
    } else {
        Err(WgslError::Workgroup {
            kernel: k.name.clone(),
            size: (x, y, z),
            limit: MAX_WORKGROUP_INVOCATIONS,
        })
    }
}

/// Bytes of the entry point's function-space variables, as WGSL sizes them (`bool` takes 4 bytes).
pub fn function_space_bytes(m: &naga::Module) -> u32 {
    m.entry_points
        .iter()
        .map(|ep| {
            ep.function
                .local_variables
                .iter()
                .map(|(_, v)| type_bytes(m, v.ty))
                .fold(0u32, u32::saturating_add)
        })
        .max()
        .unwrap_or(0)
}

fn type_bytes(m: &naga::Module, ty: naga::Handle<naga::Type>) -> u32 {
    match m.types[ty].inner {
        naga::TypeInner::Scalar(_) => 4,
        naga::TypeInner::Vector { size, .. } => 4 * size as u32,
        naga::TypeInner::Array {
            base,
            size: naga::ArraySize::Constant(n),
            ..
        } => type_bytes(m, base).saturating_mul(n.get()),
        ref other => other.size(m.to_ctx()),
    }
}

/// An error and its sources, joined, since naga's top-level messages are terse.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(cause) = src {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        src = cause.source();
    }
    s
}
