//! The interface every target implements: prepare a kernel once (emit, compile, open a device), then run it
//! on inputs, getting back its outputs, timing and counters. The implementations and the one list of them
//! are the crate `lalo-targets`; code that only runs kernels (the render pipeline) takes a `&dyn Target`.

use crate::gpu::{ShaderInput, Stats};
use crate::inputs::{BufferData, Inputs};
use crate::simt::SimtRun;
use lalo_ir::{BoundsPolicy, Kernel};
use std::time::Duration;

/// Any error a target reports; its message says what failed and where.
pub type TargetError = Box<dyn std::error::Error + Send + Sync>;

/// Where a target's code runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Device {
    /// This machine's CPU.
    Cpu,
    /// A GPU (or a Vulkan driver on the CPU, such as lavapipe).
    Gpu,
}

/// A target's entry in the list: what the command line and the reports call it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetInfo {
    /// Its name on the command line and in reports, e.g. `wgsl`.
    pub name: &'static str,
    /// One line for `--help`.
    pub description: &'static str,
    /// Where it runs.
    pub device: Device,
    /// Whether it computes a fused multiply-add exactly rounded where the kernel asks for one (kernels may
    /// then use it for exact edge functions instead of an error-free split).
    pub fused_fma: bool,
    /// Whether it runs the IR without compiling it, so that a warm-up run measures nothing.
    pub interpreted: bool,
    /// Whether it runs a shader on the Vulkan adapter (what `lalo view` can show in its window).
    pub vulkan: bool,
}

/// How a kernel is prepared.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PrepareOptions {
    /// What an out-of-range vector access does.
    pub bounds: BoundsPolicy,
    /// Loop fuel: the interpreter and the SIMT model allow this many `while` iterations per invocation;
    /// compiled targets bound every loop by it (`add-loop-fuel`) and fail when an invocation hits it.
    /// `None`: the interpreter's default, and compiled kernels run as they are.
    pub fuel: Option<u64>,
    /// Lanes per warp (the SIMT model).
    pub warp_width: u32,
    /// Where the SIMT model's registers per thread come from.
    pub simt_registers: crate::simt::RegistersFrom,
    /// A substring of the Vulkan adapter's name (`None`: `LALO_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
}

impl Default for PrepareOptions {
    fn default() -> Self {
        PrepareOptions {
            bounds: BoundsPolicy::Restrict,
            fuel: None,
            warp_width: crate::simt::DEFAULT_WARP_WIDTH,
            simt_registers: crate::simt::RegistersFrom::Estimate,
            adapter: None,
        }
    }
}

/// How a prepared kernel is run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOptions {
    /// Untimed runs first.
    pub warmup: u32,
    /// Timed runs (at least one is made).
    pub repeats: u32,
    /// Longest wait for one GPU submission.
    pub timeout: Duration,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            warmup: 0,
            repeats: 1,
            timeout: Duration::from_secs(60),
        }
    }
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct TargetRun {
    /// One buffer per output the kernel declares, in order (a fuel flag that was added is checked and
    /// dropped).
    pub outputs: Vec<BufferData>,
    /// Median, min and max of the timed runs, in milliseconds.
    pub time_ms: Stats,
    /// How many runs were timed.
    pub runs: u32,
    /// Where the times come from, e.g. `gpu-timestamps` or `wall`.
    pub timing: &'static str,
    /// What ran it: the adapter with its driver, or the CPU with its threads.
    pub device: String,
    /// Host-side phases around the timed runs, e.g. `("upload", ms)`.
    pub phases_ms: Vec<(&'static str, f64)>,
    /// The SIMT model's counters and register estimate (that target only).
    pub simt: Option<SimtRun>,
}

/// A kernel made ready by a target.
pub trait Prepared {
    /// Time spent preparing (emitting or compiling), in milliseconds.
    fn compile_ms(&self) -> f64;

    /// The shader handed to a GPU driver, for targets that have one.
    fn shader(&self) -> Option<&ShaderInput> {
        None
    }

    /// Runs the kernel on `inputs`.
    fn run(&self, inputs: &Inputs, opts: &RunOptions) -> Result<TargetRun, TargetError>;
}

/// A place a kernel runs.
pub trait Target: Sync {
    /// Its entry in the list.
    fn info(&self) -> &'static TargetInfo;

    /// Makes `k` ready to run (emitting, compiling, opening a device as needed).
    fn prepare(&self, k: &Kernel, opts: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError>;

    /// The shader a GPU target hands its driver for `k`, written without opening a device (for callers
    /// that keep the kernel on a device of their own); `None` for targets without one.
    fn shader(
        &self,
        _k: &Kernel,
        _opts: &PrepareOptions,
    ) -> Option<Result<ShaderInput, TargetError>> {
        None
    }
}

impl std::fmt::Debug for dyn Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.info().name)
    }
}
