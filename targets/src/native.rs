//! Native code: the structured form compiled by Cranelift, run over the grid's rows on rayon's threads.

use crate::{
    fuelled, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo, TargetRun,
};
use lalo_backends::inputs::Inputs;
use lalo_ir::Kernel;
use lalo_native::{NativeKernel, NativeOptions, NativeRunOptions};

/// The native target's entry.
pub static NATIVE: Native = Native;

static INFO: TargetInfo = TargetInfo {
    name: "native",
    description: "native code compiled by Cranelift, on rayon's threads",
    device: lalo_backends::target::Device::Cpu,
    fused_fma: false,
    interpreted: false,
    vulkan: false,
};

/// Cranelift-compiled native code as a target.
pub struct Native;

struct Ready {
    kernel: Kernel,
    compiled: NativeKernel,
}

impl Target for Native {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        let fuelled = fuelled(k, o.fuel);
        let opts = NativeOptions {
            bounds: o.bounds,
            ..NativeOptions::default()
        };
        let compiled =
            NativeKernel::compile(&fuelled, &opts).map_err(|e| format!("native: {e}"))?;
        Ok(Box::new(Ready {
            kernel: k.clone(),
            compiled,
        }))
    }
}

impl Prepared for Ready {
    fn compile_ms(&self) -> f64 {
        self.compiled.compile_ms()
    }

    fn run(&self, inputs: &Inputs, o: &RunOptions) -> Result<TargetRun, TargetError> {
        let opts = NativeRunOptions {
            threads: 0,
            warmup: o.warmup,
            repeats: o.repeats.max(1),
        };
        let mut run = self
            .compiled
            .run(inputs, &opts)
            .map_err(|e| format!("native: {e}"))?;
        // The fuel flag, if one was compiled in, is the last output and has been checked.
        run.outputs.truncate(self.kernel.outputs.len());
        Ok(TargetRun {
            time_ms: run.stats(),
            runs: run.times_ms.len() as u32,
            timing: "wall",
            device: format!(
                "cpu (lalo native, Cranelift, {} rayon threads)",
                run.threads
            ),
            outputs: run.outputs,
            phases_ms: Vec::new(),
            simt: None,
        })
    }
}
