//! lalo's backends: the reference interpreter (the oracle), the structured form that the SPIR-V (rspirv),
//! WGSL (naga) and PTX emitters print, a SIMT execution and cost model of it, the binding layout they share, kernel
//! inputs and outputs, and the GPU runtime (Vulkan through wgpu).

pub mod abi;
pub mod gpu;
pub mod inputs;
pub mod interp;
pub mod layout;
pub mod llvm;
pub mod ptx;
pub mod simt;
pub mod spirv;
pub mod structured;
pub mod target;
pub mod wgsl;

/// The first verifier error, and how many more there are.
pub(crate) fn verify_message(errors: &[lalo_ir::verify::VerifyError]) -> String {
    match errors {
        [] => "the kernel does not verify".into(),
        [one] => one.to_string(),
        [first, rest @ ..] => {
            let s = if rest.len() == 1 { "" } else { "s" };
            format!("{first} (and {} more error{s})", rest.len())
        }
    }
}
