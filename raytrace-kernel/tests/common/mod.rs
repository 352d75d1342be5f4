//! What the raytrace tests share.

#![allow(dead_code)]

use lalo_backends::gpu::Gpu;
use lalo_ir::{Kernel, Scalar, Type};

/// The traversal kernel's outputs, in order, as `lalo_raytrace::kernel`'s table gives them.
pub const KERNEL_OUTPUTS: [(&str, Scalar); 6] = [
    ("id", Scalar::U32),
    ("t", Scalar::F32),
    ("rgba", Scalar::U32),
    ("overflow", Scalar::U32),
    ("visits", Scalar::U32),
    ("restarts", Scalar::U32),
];

/// Whether the GPU half of a test runs: a Vulkan adapter opens (else the test fails saying how to skip),
/// unless `LALO_SKIP_GPU_TESTS=1`; `cpu_half` names what runs without one.
pub fn gpu(cpu_half: &str) -> bool {
    if std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("LALO_SKIP_GPU_TESTS=1: {cpu_half} only");
        return false;
    }
    Gpu::new(None).unwrap_or_else(|e| {
        panic!("no Vulkan adapter for the GPU half of the test ({e}); set LALO_SKIP_GPU_TESTS=1 to skip it")
    });
    true
}

/// Asserts that `k` declares [`KERNEL_OUTPUTS`].
pub fn assert_kernel_outputs(k: &Kernel) {
    let outputs: Vec<(&str, Scalar)> = k
        .outputs
        .iter()
        .map(|o| (o.name.as_str(), o.elem))
        .collect();
    assert_eq!(outputs, KERNEL_OUTPUTS);
}

/// The vector types inside `t`.
pub fn vec_components(t: &Type) -> Vec<Type> {
    match t {
        Type::Vec { .. } => vec![t.clone()],
        Type::Tuple(ts) => ts.iter().flat_map(vec_components).collect(),
        _ => Vec::new(),
    }
}
