//! The SIMT model: the structured form run in warps in lockstep, counting what a GPU would do.

use crate::{
    timed, wall_run, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo,
    TargetRun,
};
use lalo_backends::inputs::Inputs;
use lalo_backends::simt::{self, SimtOptions};
use lalo_ir::Kernel;

/// The SIMT model's entry.
pub static SIMT: Simt = Simt;

static INFO: TargetInfo = TargetInfo {
    name: "simt",
    description: "lalo's SIMT model: warps in lockstep with GPU cost counters and modelled times",
    device: lalo_backends::target::Device::Cpu,
    fused_fma: false,
    interpreted: true,
};

/// The SIMT model as a target.
pub struct Simt;

struct Ready {
    kernel: Kernel,
    opts: SimtOptions,
}

impl Target for Simt {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        let opts = SimtOptions {
            warp_width: o.warp_width,
            bounds: o.bounds,
            fuel: o.fuel.unwrap_or(lalo_backends::interp::DEFAULT_FUEL),
            ..SimtOptions::default()
        };
        Ok(Box::new(Ready {
            kernel: k.clone(),
            opts,
        }))
    }
}

impl Prepared for Ready {
    fn compile_ms(&self) -> f64 {
        0.0
    }

    fn run(&self, inputs: &Inputs, o: &RunOptions) -> Result<TargetRun, TargetError> {
        let (run, times) = timed(o.warmup, o.repeats, || {
            simt::run_kernel(&self.kernel, inputs, &self.opts)
                .map_err(|e| format!("SIMT model: {e}"))
        })?;
        let device = format!(
            "cpu (lalo SIMT model, warps of {}, {} rayon threads)",
            self.opts.warp_width,
            rayon::current_num_threads()
        );
        Ok(wall_run(run.outputs.clone(), &times, device, Some(run)))
    }
}
