//! The reference interpreter: the oracle every other target is tested against.

use crate::{
    timed, wall_run, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo,
    TargetRun,
};
use lalo_backends::inputs::Inputs;
use lalo_backends::interp::{self, InterpOptions};
use lalo_ir::Kernel;

/// The interpreter's entry.
pub static INTERP: Interp = Interp;

static INFO: TargetInfo = TargetInfo {
    name: "interp",
    description: "lalo's reference interpreter (the oracle), on rayon's threads",
    device: lalo_backends::target::Device::Cpu,
    fused_fma: true,
    interpreted: true,
};

/// The reference interpreter as a target.
pub struct Interp;

struct Ready {
    kernel: Kernel,
    opts: InterpOptions,
}

impl Target for Interp {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        let opts = InterpOptions {
            bounds: o.bounds,
            fuel: o.fuel.unwrap_or(interp::DEFAULT_FUEL),
            ..InterpOptions::default()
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
        let (outputs, times) = timed(o.warmup, o.repeats, || {
            interp::run_kernel(&self.kernel, inputs, &self.opts)
                .map_err(|e| format!("interpreter: {e}"))
        })?;
        let device = format!(
            "cpu (lalo interpreter, {} rayon threads)",
            rayon::current_num_threads()
        );
        Ok(wall_run(outputs, &times, device, None))
    }
}
