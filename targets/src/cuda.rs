//! lalo's PTX on an NVIDIA GPU through the CUDA driver API (cudarc, which loads `libcuda` at run time: lalo
//! builds and runs its other targets where CUDA is absent, and this one says so clearly).
//!
//! The module is the PTX printer's for the device's own architecture, JIT-compiled by the driver. The launch
//! has the buffers of the PTX entry ([`lalo_backends::ptx`]): the uniform words (grid size, offset 0, scratch
//! base 0, parameters), each input with its length, the outputs and the scratch buffer, in blocks of the
//! shader backends' workgroup size. GPU time comes from CUDA events around each launch.

use crate::{
    fuelled, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo, TargetRun,
};
use cudarc::driver::{sys, CudaContext, CudaFunction, CudaSlice, LaunchConfig, PushKernelArg};
use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::layout::{workgroup_for, PARAMS_HEADER_WORDS};
use lalo_backends::ptx::{self, PtxOptions};
use lalo_backends::target::Device;
use lalo_ir::Kernel;
use std::sync::Arc;
use std::time::Instant;

/// The CUDA target's entry.
pub static CUDA: Cuda = Cuda;

static INFO: TargetInfo = TargetInfo {
    name: "cuda",
    description: "lalo's PTX on an NVIDIA GPU through the CUDA driver (loaded at run time)",
    device: Device::Gpu,
    fused_fma: false,
    interpreted: false,
    vulkan: false,
};

/// The CUDA driver as a target.
pub struct Cuda;

struct Ready {
    ctx: Arc<CudaContext>,
    function: CudaFunction,
    kernel: Kernel,
    fuelled: Kernel,
    device: String,
    compile_ms: f64,
}

/// Why there is no CUDA device to run on, in words a user can act on.
fn open() -> Result<(Arc<CudaContext>, u32, String), TargetError> {
    // SAFETY: only looks for the library; nothing is called through it.
    if !unsafe { sys::is_culib_present() } {
        return Err("target `cuda`: no CUDA driver on this machine (libcuda.so was not found); it needs an \
                    NVIDIA GPU with its driver installed"
            .into());
    }
    let ctx = CudaContext::new(0).map_err(|e| format!("target `cuda`: no CUDA device 0: {e}"))?;
    let (major, minor) = ctx
        .compute_capability()
        .map_err(|e| format!("target `cuda`: {e}"))?;
    let name = ctx.name().unwrap_or_else(|_| "CUDA device 0".into());
    let sm = (major * 10 + minor) as u32;
    Ok((ctx, sm, format!("{name} (CUDA driver, sm_{sm})")))
}

impl Target for Cuda {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        let (ctx, sm, device) = open()?;
        let fuelled = fuelled(k, o.fuel);
        let t = Instant::now();
        let text = ptx::emit(
            &fuelled,
            &PtxOptions {
                bounds: o.bounds,
                sm,
                ..PtxOptions::default()
            },
        )
        .map_err(|e| format!("PTX: {e}"))?;
        let module = ctx
            .load_module(cudarc::nvrtc::Ptx::from_src(text))
            .map_err(|e| format!("the CUDA driver rejects the PTX for sm_{sm}: {e}"))?;
        let function = module
            .load_function(&k.name)
            .map_err(|e| format!("no entry `{}` in the module: {e}", k.name))?;
        Ok(Box::new(Ready {
            ctx,
            function,
            kernel: k.clone(),
            fuelled,
            device,
            compile_ms: t.elapsed().as_secs_f64() * 1e3,
        }))
    }
}

/// `words` on the device; an empty buffer gets one zero word (the driver allocates no empty buffer, and the
/// kernel reads none of it: its length is 0).
fn upload(
    stream: &Arc<cudarc::driver::CudaStream>,
    words: &[u32],
) -> Result<CudaSlice<u32>, TargetError> {
    let words = if words.is_empty() { &[0u32][..] } else { words };
    Ok(stream.memcpy_stod(words)?)
}

impl Prepared for Ready {
    fn compile_ms(&self) -> f64 {
        self.compile_ms
    }

    fn run(&self, inputs: &Inputs, o: &RunOptions) -> Result<TargetRun, TargetError> {
        let k = &self.fuelled;
        lalo_backends::inputs::check_inputs(k, inputs)?;
        let stream = self.ctx.default_stream();
        let up = Instant::now();
        let mut uniform = vec![inputs.grid.0, inputs.grid.1, 0, 0, 0];
        debug_assert_eq!(uniform.len() as u32, PARAMS_HEADER_WORDS);
        uniform.extend(inputs.params.iter().map(|p| p.word()));
        let params = upload(&stream, &uniform)?;
        let ins: Vec<(CudaSlice<u32>, u32)> = inputs
            .buffers
            .iter()
            .map(|b| Ok((upload(&stream, &b.words)?, b.words.len() as u32)))
            .collect::<Result<_, TargetError>>()?;
        let invocations = inputs.invocations() as usize;
        let mut outs: Vec<CudaSlice<u32>> = (0..k.outputs.len())
            .map(|_| stream.alloc_zeros::<u32>(invocations.max(1)))
            .collect::<Result<_, _>>()?;
        // Workgroup-stack's scratch is the block's shared memory, declared by the PTX: no parameter.
        let scratch = match k.scratch {
            Some(s) if s.layout == lalo_ir::ScratchLayout::Workgroup => None,
            Some(s) => Some(
                stream.alloc_zeros::<u32>(((s.bytes(invocations as u64) / 4) as usize).max(1))?,
            ),
            None => None,
        };
        stream.synchronize()?;
        let upload_ms = up.elapsed().as_secs_f64() * 1e3;

        let block = workgroup_for((0, 0, 0), k.grid.dims);
        let cfg = LaunchConfig {
            grid_dim: (
                inputs.grid.0.div_ceil(block.0).max(1),
                inputs.grid.1.div_ceil(block.1).max(1),
                1,
            ),
            block_dim: block,
            shared_mem_bytes: 0,
        };
        let timing = Some(sys::CUevent_flags::CU_EVENT_DEFAULT);
        let mut times = Vec::new();
        for run in 0..o.warmup + o.repeats.max(1) {
            let (start, end) = (self.ctx.new_event(timing)?, self.ctx.new_event(timing)?);
            let mut launch = stream.launch_builder(&self.function);
            launch.arg(&params);
            for (buf, len) in &ins {
                launch.arg(buf).arg(len);
            }
            for out in &mut outs {
                launch.arg(out);
            }
            if let Some(s) = &scratch {
                launch.arg(s);
            }
            start.record(&stream)?;
            // SAFETY: the arguments are the entry's parameters in order and of their types (a u64 address per
            // buffer, a u32 per length), every buffer as large as the kernel reads and writes.
            unsafe { launch.launch(cfg) }?;
            end.record(&stream)?;
            end.synchronize()?;
            if run >= o.warmup {
                times.push(f64::from(start.elapsed_ms(&end)?));
            }
        }
        let back = Instant::now();
        let mut outputs: Vec<BufferData> = outs
            .iter()
            .zip(&k.outputs)
            .map(|(d, out)| {
                let mut words = stream.memcpy_dtov(d)?;
                words.truncate(invocations);
                Ok(BufferData {
                    elem: out.elem,
                    words,
                })
            })
            .collect::<Result<_, TargetError>>()?;
        let readback_ms = back.elapsed().as_secs_f64() * 1e3;
        lalo_backends::abi::check_fuel(k, &outputs, inputs.grid.0)?;
        // The fuel flag, if one was compiled in, is the last output and has been checked.
        outputs.truncate(self.kernel.outputs.len());
        Ok(TargetRun {
            outputs,
            time_ms: lalo_backends::gpu::Stats::of(&times),
            runs: times.len() as u32,
            timing: "cuda-events",
            device: self.device.clone(),
            phases_ms: vec![("upload", upload_ms), ("readback", readback_ms)],
            simt: None,
        })
    }
}
