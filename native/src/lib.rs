//! lalo's native CPU backend: a lowered kernel's structured form printed as Cranelift IR, compiled to one
//! native function and run over the grid by rayon threads.
//!
//! [`NativeKernel::compile`] builds the structured form ([`lalo_backends::structured::build`]), prints it
//! as CLIF (`codegen.rs`) and compiles it with Cranelift's JIT for the host CPU; [`NativeKernel::run`]
//! calls it once per row (or piece of a row) from rayon's threads. The semantics are the interpreter's,
//! bit for bit: f32 division and square root are IEEE operations on the CPU, `fma` is fused (an FMA
//! instruction, or a call to a correctly rounded `fmaf` where the CPU has none), NaNs are never
//! canonicalised, and the structured form has already made every integer operation total.

mod codegen;
mod run;

pub use run::{NativeRun, NativeRunOptions};

use cranelift_codegen::ir::{Function as ClifFunction, UserFuncName};
use cranelift_codegen::settings::{self, Configurable};
use cranelift_codegen::Context as ClifContext;
use cranelift_frontend::FunctionBuilderContext;
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{default_libcall_names, Linkage, Module as _};
use lalo_backends::structured::{self, BuildError};
use lalo_ir::{BoundsPolicy, Kernel};
use std::time::Instant;

/// Why a kernel could not be compiled or run natively.
#[derive(Debug, thiserror::Error)]
pub enum NativeError {
    /// The kernel has no structured form.
    #[error("{0}")]
    Build(#[from] BuildError),
    /// Cranelift rejected the function or could not compile it (a bug in this backend).
    #[error("Cranelift: {0}")]
    Codegen(String),
    /// The inputs do not fit the kernel.
    #[error("{0}")]
    Inputs(#[from] lalo_backends::inputs::InputError),
    /// A run option is out of range.
    #[error("{0}")]
    Options(String),
    /// An invocation stopped a loop at the limit of `add-loop-fuel`.
    #[error(transparent)]
    LoopFuelExhausted(#[from] lalo_backends::abi::FuelExhausted),
}

/// How to compile a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NativeOptions {
    /// What an out-of-range vector access does.
    pub bounds: BoundsPolicy,
    /// Compile for the architecture's baseline instead of the host CPU's features (x86-64: no SSE4.1 and
    /// no FMA, so `floor` and `fma` become calls): portable code, and the way to test those calls.
    pub baseline_isa: bool,
}

impl Default for NativeOptions {
    fn default() -> Self {
        NativeOptions {
            bounds: BoundsPolicy::Restrict,
            baseline_isa: false,
        }
    }
}

/// A kernel compiled to native code, ready to run.
pub struct NativeKernel {
    kernel: Kernel,
    module: Option<JITModule>,
    entry: run::EntryFn,
    clif: String,
    code_bytes: usize,
    compile_ms: f64,
}

impl std::fmt::Debug for NativeKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NativeKernel")
            .field("kernel", &self.kernel.name)
            .field("compile_ms", &self.compile_ms)
            .finish_non_exhaustive()
    }
}

impl Drop for NativeKernel {
    fn drop(&mut self) {
        if let Some(m) = self.module.take() {
            // SAFETY: `entry` points into this module's memory, and it is only called through `&self`.
            unsafe { m.free_memory() };
        }
    }
}

/// The host ISA with lalo's settings: optimised for speed, no NaN canonicalisation.
fn isa(baseline: bool) -> Result<cranelift_codegen::isa::OwnedTargetIsa, NativeError> {
    let mut flags = settings::builder();
    let set = |flags: &mut settings::Builder, k: &str, v: &str| {
        flags
            .set(k, v)
            .map_err(|e| NativeError::Codegen(format!("setting {k}={v}: {e}")))
    };
    set(&mut flags, "opt_level", "speed")?;
    set(&mut flags, "enable_nan_canonicalization", "false")?;
    set(&mut flags, "use_colocated_libcalls", "false")?;
    set(&mut flags, "is_pic", "false")?;
    set(
        &mut flags,
        "enable_verifier",
        if cfg!(debug_assertions) {
            "true"
        } else {
            "false"
        },
    )?;
    let builder = cranelift_native::builder_with_options(!baseline)
        .map_err(|e| NativeError::Codegen(e.to_string()))?;
    builder
        .finish(settings::Flags::new(flags))
        .map_err(|e| NativeError::Codegen(e.to_string()))
}

/// The functions Cranelift may call where the CPU lacks an instruction, bound to Rust's correctly
/// rounded ones so that they resolve the same way on every host.
extern "C" fn fmaf(a: f32, b: f32, c: f32) -> f32 {
    a.mul_add(b, c)
}
extern "C" fn floorf(a: f32) -> f32 {
    a.floor()
}
extern "C" fn ceilf(a: f32) -> f32 {
    a.ceil()
}
extern "C" fn truncf(a: f32) -> f32 {
    a.trunc()
}
extern "C" fn nearbyintf(a: f32) -> f32 {
    a.round_ties_even()
}

/// The environment variable that makes [`NativeKernel::compile`] announce each kernel to `perf`: a line in
/// perf's map file of the process (`perf-PID.map` in the temporary directory) and the machine code beside it
/// (`lalo-native-PID-KERNEL.bin`, to disassemble at the map's address).
pub const PERF_MAP_ENV: &str = "LALO_PERF_MAP";

/// Best effort: profiling aids must not fail a compile.
fn perf_map(name: &str, ptr: *const u8, code: &[u8]) {
    use std::io::Write;
    let dir = std::env::temp_dir();
    let pid = std::process::id();
    let line = format!("{:x} {:x} lalo-native::{name}\n", ptr as usize, code.len());
    if let Ok(mut f) = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.join(format!("perf-{pid}.map")))
    {
        let _ = f.write_all(line.as_bytes());
    }
    let _ = std::fs::write(dir.join(format!("lalo-native-{pid}-{name}.bin")), code);
}

/// The CLIF of `k`'s structured form under `bounds`, as printed before Cranelift's optimiser.
fn clif_function(
    k: &Kernel,
    bounds: BoundsPolicy,
    isa: &dyn cranelift_codegen::isa::TargetIsa,
) -> Result<ClifFunction, NativeError> {
    let f = structured::build(k, bounds)?;
    let layout = codegen::CtxLayout {
        inputs: k.inputs.len() as u32,
        outputs: k.outputs.len() as u32,
        workgroup: codegen::workgroup_of(k),
    };
    let mut func = ClifFunction::with_name_signature(
        UserFuncName::testcase(k.name.as_str()),
        codegen::signature(isa.default_call_conv()),
    );
    let mut fctx = FunctionBuilderContext::new();
    codegen::print(
        &f,
        &mut func,
        &mut fctx,
        layout,
        bounds,
        isa.frontend_config(),
    );
    Ok(func)
}

/// The Cranelift IR of `k` under `bounds`, as text (what `lalo compile --emit clif` prints).
pub fn emit_clif(k: &Kernel, bounds: BoundsPolicy) -> Result<String, NativeError> {
    let isa = isa(false)?;
    Ok(clif_function(k, bounds, isa.as_ref())?
        .display()
        .to_string())
}

/// The machine code Cranelift makes of `k` under `bounds`, as its own listing of the host's instructions.
pub fn emit_asm(k: &Kernel, bounds: BoundsPolicy) -> Result<String, NativeError> {
    let isa = isa(false)?;
    let func = clif_function(k, bounds, isa.as_ref())?;
    let mut ctx = ClifContext::for_function(func);
    ctx.set_disasm(true);
    let code = ctx
        .compile(isa.as_ref(), &mut Default::default())
        .map_err(|e| NativeError::Codegen(format!("{:?}", e.inner)))?;
    Ok(code.vcode.clone().unwrap_or_default())
}

impl NativeKernel {
    /// Compiles `k` (lowered: any stage the structured form accepts) for the host CPU.
    pub fn compile(k: &Kernel, opts: &NativeOptions) -> Result<NativeKernel, NativeError> {
        let started = Instant::now();
        let isa = isa(opts.baseline_isa)?;
        let func = clif_function(k, opts.bounds, isa.as_ref())?;
        let clif = func.display().to_string();
        let mut builder = JITBuilder::with_isa(isa, default_libcall_names());
        builder.symbols([
            ("fmaf", fmaf as *const u8),
            ("floorf", floorf as *const u8),
            ("ceilf", ceilf as *const u8),
            ("truncf", truncf as *const u8),
            ("nearbyintf", nearbyintf as *const u8),
        ]);
        let mut module = JITModule::new(builder);
        let id = module
            .declare_function("kernel", Linkage::Export, &func.signature)
            .map_err(|e| NativeError::Codegen(e.to_string()))?;
        let mut ctx = ClifContext::for_function(func);
        module
            .define_function(id, &mut ctx)
            .map_err(|e| NativeError::Codegen(format!("{e:?}")))?;
        let code_bytes = ctx.compiled_code().map_or(0, |c| c.code_buffer().len());
        module
            .finalize_definitions()
            .map_err(|e| NativeError::Codegen(e.to_string()))?;
        let ptr = module.get_finalized_function(id);
        if std::env::var_os(PERF_MAP_ENV).is_some() {
            let code = ctx.compiled_code().map_or(&[][..], |c| c.code_buffer());
            perf_map(&k.name, ptr, code);
        }
        // SAFETY: the function was compiled with the signature `EntryFn` describes (`codegen::signature`).
        let entry: run::EntryFn = unsafe { std::mem::transmute::<*const u8, run::EntryFn>(ptr) };
        Ok(NativeKernel {
            kernel: k.clone(),
            module: Some(module),
            entry,
            clif,
            code_bytes,
            compile_ms: started.elapsed().as_secs_f64() * 1e3,
        })
    }

    /// The kernel it was compiled from.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// The CLIF it was compiled from.
    pub fn clif(&self) -> &str {
        &self.clif
    }

    /// Bytes of machine code of the kernel function.
    pub fn code_bytes(&self) -> usize {
        self.code_bytes
    }

    /// Wall time of [`NativeKernel::compile`]: structured form, CLIF and Cranelift, in milliseconds.
    pub fn compile_ms(&self) -> f64 {
        self.compile_ms
    }
}

/// Compiles and runs `k` once (what the differential tests do); outputs in declaration order.
pub fn run_kernel(
    k: &Kernel,
    inputs: &lalo_backends::inputs::Inputs,
    bounds: BoundsPolicy,
) -> Result<Vec<lalo_backends::inputs::BufferData>, NativeError> {
    let opts = NativeOptions {
        bounds,
        ..NativeOptions::default()
    };
    let nk = NativeKernel::compile(k, &opts)?;
    Ok(nk.run(inputs, &NativeRunOptions::default())?.outputs)
}
