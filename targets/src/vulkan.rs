//! WGSL and lalo's own SPIR-V on a Vulkan adapter through wgpu (Mesa's lavapipe on a machine without a GPU).
//! Both share the runtime; they differ in who writes the shader the driver gets.

use crate::{
    fuelled, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo, TargetRun,
};
use lalo_backends::gpu::{Gpu, GpuRunOptions, ShaderInput};
use lalo_backends::inputs::Inputs;
use lalo_backends::target::Device;
use lalo_backends::{spirv, wgsl};
use lalo_ir::Kernel;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// WGSL compiled by wgpu (naga) for the adapter.
pub static WGSL: Vulkan = Vulkan {
    info: &TargetInfo {
        name: "wgsl",
        description: "WGSL (naga), compiled by wgpu for the Vulkan adapter",
        device: Device::Gpu,
        fused_fma: false,
        interpreted: false,
        vulkan: true,
    },
    spirv: false,
};

/// lalo's SPIR-V, handed to the driver unmodified.
pub static SPV: Vulkan = Vulkan {
    info: &TargetInfo {
        name: "spv",
        description: "lalo's SPIR-V (rspirv), handed to the Vulkan driver unmodified",
        device: Device::Gpu,
        fused_fma: false,
        interpreted: false,
        vulkan: true,
    },
    spirv: true,
};

/// A shader on a Vulkan adapter as a target.
pub struct Vulkan {
    info: &'static TargetInfo,
    /// Whether lalo writes the SPIR-V (else WGSL, which wgpu translates).
    spirv: bool,
}

/// Devices opened so far, by adapter filter: opening one takes long, and every kernel of a process may
/// share it.
static OPENED: Mutex<Vec<(Option<String>, Arc<Gpu>)>> = Mutex::new(Vec::new());

/// The device for `filter`, opened once per process.
pub(crate) fn gpu(filter: Option<&str>) -> Result<Arc<Gpu>, TargetError> {
    let mut opened = OPENED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, g)) = opened.iter().find(|(f, _)| f.as_deref() == filter) {
        return Ok(Arc::clone(g));
    }
    let g = Arc::new(Gpu::new(filter)?);
    opened.push((filter.map(str::to_string), Arc::clone(&g)));
    Ok(g)
}

struct Ready {
    gpu: Arc<Gpu>,
    kernel: Kernel,
    fuelled: Kernel,
    shader: ShaderInput,
    emit_ms: f64,
}

impl Target for Vulkan {
    fn info(&self) -> &'static TargetInfo {
        self.info
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        let fuelled = fuelled(k, o.fuel);
        let t = Instant::now();
        let shader = self.emit(&fuelled, o)?;
        let emit_ms = t.elapsed().as_secs_f64() * 1e3;
        Ok(Box::new(Ready {
            gpu: gpu(o.adapter.as_deref())?,
            kernel: k.clone(),
            fuelled,
            shader,
            emit_ms,
        }))
    }

    fn shader(&self, k: &Kernel, o: &PrepareOptions) -> Option<Result<ShaderInput, TargetError>> {
        Some(self.emit(&fuelled(k, o.fuel), o))
    }
}

impl Vulkan {
    /// `k` as this target's shader.
    fn emit(&self, k: &Kernel, o: &PrepareOptions) -> Result<ShaderInput, TargetError> {
        Ok(if self.spirv {
            let opts = spirv::SpirvOptions {
                bounds: o.bounds,
                ..Default::default()
            };
            ShaderInput::Spirv(spirv::emit(k, &opts).map_err(|e| format!("SPIR-V: {e}"))?)
        } else {
            let opts = wgsl::WgslOptions {
                bounds: o.bounds,
                ..Default::default()
            };
            ShaderInput::Wgsl(wgsl::emit(k, &opts).map_err(|e| format!("WGSL: {e}"))?)
        })
    }
}

impl Prepared for Ready {
    fn compile_ms(&self) -> f64 {
        self.emit_ms
    }

    fn shader(&self) -> Option<&ShaderInput> {
        Some(&self.shader)
    }

    fn run(&self, inputs: &Inputs, o: &RunOptions) -> Result<TargetRun, TargetError> {
        let opts = GpuRunOptions {
            warmup: o.warmup,
            repeats: o.repeats.max(1),
            timeout: o.timeout,
            ..GpuRunOptions::default()
        };
        let run = self.gpu.run(&self.fuelled, &self.shader, inputs, &opts)?;
        let a = self.gpu.adapter();
        let t = &run.timing;
        let mut outputs = run.outputs;
        // The fuel flag, if one was compiled in, is the last output and has been checked.
        outputs.truncate(self.kernel.outputs.len());
        Ok(TargetRun {
            outputs,
            time_ms: t.dispatch_ms,
            runs: opts.repeats,
            timing: t.source.name(),
            device: format!("{} ({}, {})", a.name, a.driver_info, a.device_type),
            phases_ms: vec![("upload", t.upload_ms), ("readback", t.readback_ms)],
            simt: None,
        })
    }
}
