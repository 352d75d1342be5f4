//! The GPU runtime: runs an emitted kernel (WGSL, or our own SPIR-V unmodified) on a Vulkan adapter via wgpu.
//!
//! Buffers follow [`crate::layout`]: binding 0 is the uniform block (grid size, grid offset, parameters),
//! then inputs, outputs and the scratch buffer. The pipeline layout is built explicitly from that layout,
//! which passthrough shaders require and which makes WGSL and SPIR-V runs identical on the host side.
//!
//! A grid larger than the adapter's workgroup-count limit is split into tiles, one dispatch each, with the
//! tile's grid offset in its own slice of the uniform buffer. A global-stack scratch buffer larger than the
//! adapter's storage-binding limit splits the grid too, when its layout is thread-major: each dispatch covers
//! invocations whose slabs are contiguous, binds one shared buffer sized for the largest dispatch, and gets
//! the element its slabs start at as the scratch base (see [`crate::layout`] and `tiles.rs`). wgpu orders
//! the dispatches with a barrier on the read-write scratch binding, so a tile never sees another's slabs.
//! Interleaved scratch spreads every slab over the whole buffer, so it cannot be tiled and a buffer over the
//! limit is a clear error.
//!
//! Every wait is bounded ([`GpuRunOptions::timeout`]); wgpu's validation errors are caught in error scopes,
//! and an uncaptured-error handler keeps wgpu's default (a panic) out of the way.
//!
//! By job: `adapter.rs` chooses the adapter, `device.rs` opens the device and bounds every wait,
//! `buffers.rs` sizes and uploads the buffers, `pipeline.rs` builds shader modules and the pipeline,
//! `dispatch.rs` plans, runs and times the dispatches, `readback.rs` reads the outputs back, `resident.rs`
//! keeps a kernel on the device for repeated dispatches (the viewer), and this file
//! holds the public types and [`Gpu::run`], which goes through those steps in order.

mod adapter;
mod buffers;
mod device;
mod dispatch;
mod error;
pub mod nesting;
mod pipeline;
mod readback;
mod resident;
mod tiles;

pub use adapter::{instance as vulkan_instance, list_adapters, AdapterDesc};
pub use dispatch::{Stats, Timing, TimingSource};
pub use error::{GpuError, INSTALL_HINT};
pub use resident::ResidentKernel;
pub use tiles::{plan as plan_tiles, Tile};

use crate::abi::check_fuel;
use crate::inputs::{check_inputs, BufferData, Inputs};
use crate::layout::BindingLayout;
use lalo_ir::Kernel;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The environment variable that selects an adapter by a substring of its name.
pub const ADAPTER_ENV: &str = "LALO_ADAPTER";

pub use crate::abi::FUEL_OUTPUT;

/// A shader for one kernel, as a backend emitted it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ShaderInput {
    /// WGSL text, compiled by wgpu (naga) for the adapter.
    Wgsl(String),
    /// SPIR-V words, handed to the driver unmodified (needs `PASSTHROUGH_SHADERS`).
    Spirv(Vec<u32>),
}

impl ShaderInput {
    /// `wgsl` or `spv`.
    pub fn kind(&self) -> &'static str {
        match self {
            ShaderInput::Wgsl(_) => "wgsl",
            ShaderInput::Spirv(_) => "spv",
        }
    }
}

/// How to run a kernel on the GPU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GpuRunOptions {
    /// The workgroup size the shader was emitted with; `(0, 0, 0)` means the backends' default
    /// (`(8, 8, 1)` for 2D kernels, `(64, 1, 1)` for 1D).
    pub workgroup: (u32, u32, u32),
    /// Untimed runs before the timed ones.
    pub warmup: u32,
    /// Timed runs (at least one is made).
    pub repeats: u32,
    /// Longest wait for any one submission before giving up with [`GpuError::Timeout`].
    pub timeout: Duration,
    /// Parse and validate SPIR-V with naga before handing it to the driver, so that a malformed module is a
    /// clear error rather than a driver crash.
    pub check_spirv: bool,
    /// A storage-binding limit for the scratch buffer below the adapter's, in bytes (tests use it to force
    /// tiling on small grids); `None` keeps the adapter's.
    pub max_scratch_binding_bytes: Option<u64>,
}

impl Default for GpuRunOptions {
    fn default() -> Self {
        GpuRunOptions {
            workgroup: (0, 0, 0),
            warmup: 0,
            repeats: 1,
            timeout: Duration::from_secs(60),
            check_spirv: true,
            max_scratch_binding_bytes: None,
        }
    }
}

impl GpuRunOptions {
    /// The workgroup size used for `k`: the one given, or the backends' default for its dimensionality.
    pub fn workgroup_for(&self, k: &Kernel) -> (u32, u32, u32) {
        crate::layout::workgroup_for(self.workgroup, k.grid.dims)
    }
}

/// What a GPU run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct GpuRun {
    /// One buffer per output, in declaration order, `width * height` elements each.
    pub outputs: Vec<BufferData>,
    /// How long it took.
    pub timing: Timing,
    /// The dispatches made per run.
    pub tiles: Vec<Tile>,
}

/// An open Vulkan device on the chosen adapter.
pub struct Gpu {
    adapter: AdapterDesc,
    raw_adapter: wgpu::Adapter,
    device: wgpu::Device,
    queue: wgpu::Queue,
    timestamps: bool,
    passthrough: bool,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Vec<String>>>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.adapter)
            .field("timestamps", &self.timestamps)
            .field("passthrough", &self.passthrough)
            .finish_non_exhaustive()
    }
}

impl Gpu {
    /// Runs `k` (whose code is `shader`) over `inputs.grid` and reads its outputs back.
    ///
    /// A kernel with a `u32` output named [`FUEL_OUTPUT`] (see `add-loop-fuel`) fails with
    /// [`GpuError::LoopFuelExhausted`] when any invocation set it.
    pub fn run(
        &self,
        k: &Kernel,
        shader: &ShaderInput,
        inputs: &Inputs,
        o: &GpuRunOptions,
    ) -> Result<GpuRun, GpuError> {
        let (layout, plan, sizes) = self.plan_run(k, inputs, o)?;
        let tiles = plan.tiles;

        let pipeline = self.pipeline(k, shader, &layout, o)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let result = self.execute(k, &layout, &sizes, inputs, &tiles, &pipeline, o);
        let oom = pollster::block_on(oom.pop());
        let validation = pollster::block_on(scope.pop());
        self.check_no_loss(k)?;
        if let Some(e) = validation.or(oom) {
            return Err(GpuError::Run {
                kernel: k.name.clone(),
                message: error_chain(&e),
            });
        }
        if let Some(message) = self.take_uncaptured() {
            return Err(GpuError::Run {
                kernel: k.name.clone(),
                message,
            });
        }
        let (outputs, timing) = result?;
        check_fuel(k, &outputs, inputs.grid.0)?;
        Ok(GpuRun {
            outputs,
            timing,
            tiles,
        })
    }

    /// The checks every run makes before touching the device, its binding layout, its dispatches and the byte
    /// size of every binding.
    fn plan_run(
        &self,
        k: &Kernel,
        inputs: &Inputs,
        o: &GpuRunOptions,
    ) -> Result<(BindingLayout, tiles::Plan, Vec<u64>), GpuError> {
        check_inputs(k, inputs)?;
        let wg = o.workgroup_for(k);
        if wg.0 == 0 || wg.1 == 0 || wg.2 != 1 {
            return Err(GpuError::Options(format!(
                "workgroup size {wg:?}: x and y must be at least 1 and z must be 1"
            )));
        }
        if let Some(s) = k.scratch {
            let own = k.grid.workgroup();
            if s.layout == lalo_ir::ScratchLayout::Workgroup && (wg.0, wg.1) != own {
                return Err(GpuError::Options(format!(
                    "workgroup size {wg:?}: kernel `{}` keeps its stack in workgroup memory laid out for \
                     workgroups of {}x{}, the size it must run with",
                    k.name, own.0, own.1
                )));
            }
        }
        self.check_no_loss(k)?;
        let layout = BindingLayout::of(k);
        let limits = self.device.limits();
        let plan = self.dispatch_plan(k, inputs, (wg.0, wg.1), &limits, o)?;
        let sizes = self.buffer_sizes(k, &layout, inputs, plan.scratch_invocations, &limits)?;
        Ok((layout, plan, sizes))
    }

    /// Uploads, dispatches (warm-up and timed runs) and reads back.
    #[allow(clippy::too_many_arguments)]
    fn execute(
        &self,
        k: &Kernel,
        layout: &BindingLayout,
        sizes: &[u64],
        inputs: &Inputs,
        tiles: &[Tile],
        pipeline: &wgpu::ComputePipeline,
        o: &GpuRunOptions,
    ) -> Result<(Vec<BufferData>, Timing), GpuError> {
        let up = self.upload(k, layout, sizes, inputs, tiles, o)?;
        let samples = self.dispatch(k, &up, tiles, pipeline, o)?;
        let (outputs, readback_ms) = self.read_outputs(k, layout, &up.buffers, inputs, o)?;
        Ok((
            outputs,
            Timing {
                upload_ms: up.upload_ms,
                dispatch_ms: Stats::of(&samples),
                readback_ms,
                source: if self.timestamps {
                    TimingSource::Timestamp
                } else {
                    TimingSource::Host
                },
            },
        ))
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// An error and its sources, `outer: inner: ...`.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(inner) = cur {
        let m = inner.to_string();
        if !s.contains(&m) {
            s.push_str(": ");
            s.push_str(&m);
        }
        cur = inner.source();
    }
    s
}
