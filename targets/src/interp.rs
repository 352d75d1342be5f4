//! The reference interpreter: the oracle every other target is tested against.

use crate::{Interpreted, PrepareOptions, Prepared, Target, TargetError, TargetInfo};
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
    vulkan: false,
};

/// The reference interpreter as a target.
pub struct Interp;

impl Target for Interp {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        Ok(Box::new(Interpreted {
            kernel: k.clone(),
            opts: InterpOptions {
                bounds: o.bounds,
                fuel: o.fuel.unwrap_or(interp::DEFAULT_FUEL),
                ..InterpOptions::default()
            },
            run: |k, inputs, opts| {
                let outputs =
                    interp::run_kernel(k, inputs, opts).map_err(|e| format!("interpreter: {e}"))?;
                Ok((outputs, None))
            },
            device: |_| {
                format!(
                    "cpu (lalo interpreter, {} rayon threads)",
                    rayon::current_num_threads()
                )
            },
        }))
    }
}
