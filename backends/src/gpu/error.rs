//! Why a GPU run failed.

use crate::inputs::InputError;

/// How to get a Vulkan driver on a machine without a GPU, for messages.
pub const INSTALL_HINT: &str =
    "on a machine without a GPU, install Mesa's CPU Vulkan driver (lavapipe): \
                                `apt-get install mesa-vulkan-drivers libvulkan1`";

/// Why creating a [`super::Gpu`] or running a kernel on it failed.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No Vulkan adapter at all.
    #[error("no Vulkan adapter found; {INSTALL_HINT}")]
    NoAdapter,
    /// Adapters exist, but none matches the requested name.
    #[error("no Vulkan adapter matches `{filter}`{}; the adapters are: {}", env_note(.from_env), list(.available))]
    NoMatchingAdapter {
        /// The substring asked for.
        filter: String,
        /// Whether it came from `LALO_ADAPTER`.
        from_env: bool,
        /// Names of the adapters found.
        available: Vec<String>,
    },
    /// Adapters exist, but none can present to the window's surface.
    #[error("no Vulkan adapter can present to this window; the adapters are: {}", list(.available))]
    NoPresentingAdapter {
        /// Names of the adapters found.
        available: Vec<String>,
    },
    /// The driver would run the shader but compute wrong results: its `if`s nest deeper than it keeps
    /// execution masks for.
    #[error(
        "kernel `{kernel}`: its `if`s nest {depth} deep, and `{adapter}` (Mesa's llvmpipe) keeps execution masks \
         for only {limit} nested `if`s and runs deeper ones under the wrong mask without an error, so the \
         results would be wrong; refused. A lowering with shallower code (vector-locals, expand-tuples/binary) \
         or another adapter runs it"
    )]
    NestingTooDeep {
        /// The kernel's name.
        kernel: String,
        /// The adapter's name.
        adapter: String,
        /// The shader's deepest nesting of selection constructs.
        depth: u32,
        /// The driver's limit.
        limit: u32,
    },
    /// The device could not be created.
    #[error("could not open adapter `{adapter}`: {message}")]
    RequestDevice {
        /// The adapter's name.
        adapter: String,
        /// wgpu's message.
        message: String,
    },
    /// A SPIR-V shader was given, but the adapter cannot take shaders unmodified.
    #[error("adapter `{adapter}` does not offer PASSTHROUGH_SHADERS, so it cannot run SPIR-V unmodified; use WGSL")]
    NoPassthrough {
        /// The adapter's name.
        adapter: String,
    },
    /// The inputs do not fit the kernel.
    #[error(transparent)]
    Inputs(#[from] InputError),
    /// The run options are unusable.
    #[error("invalid run options: {0}")]
    Options(String),
    /// A buffer is larger than the adapter allows.
    #[error("buffer `{buffer}` of kernel `{kernel}` needs {} but adapter `{adapter}` allows at most {} ({limit_name}){note}", bytes(*.size), bytes(*.limit))]
    BufferTooLarge {
        /// The kernel.
        kernel: String,
        /// The buffer's name (`params` and `scratch` included).
        buffer: String,
        /// Its size in bytes.
        size: u64,
        /// The adapter's limit in bytes.
        limit: u64,
        /// The name of the wgpu limit.
        limit_name: &'static str,
        /// The adapter's name.
        adapter: String,
        /// Why the runtime could not split the buffer, starting with `; ` (empty for buffers it never splits;
        /// boxed to keep the error small).
        note: Box<str>,
    },
    /// The shader did not compile or validate, or the pipeline could not be created from it.
    #[error("shader for kernel `{kernel}` was rejected ({stage}): {message}")]
    Shader {
        /// The kernel.
        kernel: String,
        /// `wgsl`, `wgsl (spir-v for the driver)`, `spir-v header`, `spir-v (naga)`, `shader module` or `pipeline`.
        stage: &'static str,
        /// What the compiler or validator said.
        message: String,
    },
    /// wgpu reported a validation or out-of-memory error while running.
    #[error("GPU error while running kernel `{kernel}`: {message}")]
    Run {
        /// The kernel.
        kernel: String,
        /// wgpu's message.
        message: String,
    },
    /// The device was lost (driver crash, reset, or a timeout of the driver's own).
    #[error("GPU device lost while running kernel `{kernel}`: {message}")]
    DeviceLost {
        /// The kernel.
        kernel: String,
        /// The reason wgpu gave.
        message: String,
    },
    /// The GPU did not finish in time.
    #[error("kernel `{kernel}` did not finish within {seconds} s during {what} (a loop that never ends? add `add-loop-fuel`)")]
    Timeout {
        /// The kernel.
        kernel: String,
        /// The wait that ran out.
        seconds: f64,
        /// `upload`, `dispatch` or `readback`.
        what: &'static str,
    },
    /// An invocation of a fuelled kernel stopped a loop at its iteration limit.
    #[error(transparent)]
    LoopFuelExhausted(#[from] crate::abi::FuelExhausted),
}

fn env_note(yes: &bool) -> &'static str {
    if *yes {
        " (from LALO_ADAPTER)"
    } else {
        ""
    }
}

fn list(names: &[String]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// `N bytes (M MiB)`.
pub(super) fn bytes(n: u64) -> String {
    format!("{n} bytes ({:.1} MiB)", n as f64 / (1024.0 * 1024.0))
}
