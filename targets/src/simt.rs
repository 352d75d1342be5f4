//! The SIMT model: the structured form run in warps in lockstep, counting what a GPU would do.

use crate::{Interpreted, PrepareOptions, Prepared, Target, TargetError, TargetInfo};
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
    vulkan: false,
};

/// The SIMT model as a target.
pub struct Simt;

impl Target for Simt {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        if o.simt_registers == simt::RegistersFrom::Ptxas {
            simt::calibrate::prepare(k, o.bounds);
        }
        Ok(Box::new(Interpreted {
            kernel: k.clone(),
            opts: SimtOptions {
                warp_width: o.warp_width,
                bounds: o.bounds,
                fuel: o.fuel.unwrap_or(lalo_backends::interp::DEFAULT_FUEL),
                registers: o.simt_registers,
                ..SimtOptions::default()
            },
            run: |k, inputs, opts| {
                let run =
                    simt::run_kernel(k, inputs, opts).map_err(|e| format!("SIMT model: {e}"))?;
                Ok((run.outputs.clone(), Some(run)))
            },
            device: |opts| {
                format!(
                    "cpu (lalo SIMT model, warps of {}, {} rayon threads)",
                    opts.warp_width,
                    rayon::current_num_threads()
                )
            },
        }))
    }
}
