//! What the raytrace tests share.

#![allow(dead_code)]

use lalo_backends::gpu::Gpu;
use lalo_ir::{Kernel, Scalar, Type};

/// The traversal kernel's outputs, in order, as `lalo_raytrace::kernel`'s table gives them.
pub const KERNEL_OUTPUTS: [(&str, Scalar); 4] = [
    ("id", Scalar::U32),
    ("t", Scalar::F32),
    ("rgba", Scalar::U32),
    ("overflow", Scalar::U32),
];

/// The counters' outputs, after [`KERNEL_OUTPUTS`] in the instrumented kernel.
pub const COUNTER_OUTPUTS: [(&str, Scalar); 3] = [
    ("visits", Scalar::U32),
    ("triangle_tests", Scalar::U32),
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

/// Asserts that `k` declares [`KERNEL_OUTPUTS`], and then [`COUNTER_OUTPUTS`] if `counters`.
pub fn assert_kernel_outputs(k: &Kernel, counters: bool) {
    let outputs: Vec<(&str, Scalar)> = k
        .outputs
        .iter()
        .map(|o| (o.name.as_str(), o.elem))
        .collect();
    let mut want = KERNEL_OUTPUTS.to_vec();
    if counters {
        want.extend(COUNTER_OUTPUTS);
    }
    assert_eq!(outputs, want);
}

/// The vector types inside `t`.
pub fn vec_components(t: &Type) -> Vec<Type> {
    match t {
        Type::Vec { .. } => vec![t.clone()],
        Type::Tuple(ts) => ts.iter().flat_map(vec_components).collect(),
        _ => Vec::new(),
    }
}
