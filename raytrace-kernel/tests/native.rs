//! The native backend renders `builtin:study` exactly as the interpreter does under every lowering, and as the
//! GPU does (SPIR-V on the Vulkan adapter) unless `LALO_SKIP_GPU_TESTS=1`.

use lalo_backends::gpu::Gpu;
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, Shared};
use lalo_raytrace::Scene;

/// Small enough for the interpreter (a few thousand rays per lowering).
const SIZE: (u32, u32) = (40, 30);

#[test]
fn study_checksums_agree_with_the_interpreter_and_the_gpu_under_every_lowering() {
    let (scene, _) = Scene::load("builtin:study").expect("builtin:study");
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).expect("BVH");
    let shared = Shared {
        bvh: Some(&bvh),
        reference: None,
    };
    let gpu = if std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("LALO_SKIP_GPU_TESTS=1: native against the interpreter only");
        None
    } else {
        Some(Gpu::new(None).unwrap_or_else(|e| {
            panic!("no Vulkan adapter ({e}); set LALO_SKIP_GPU_TESTS=1 to skip the GPU comparison")
        }))
    };
    let render = |a: Approach, backend: Backend| {
        let cfg = RenderConfig {
            lowering: Some(a),
            ..RenderConfig::new("builtin:study", backend, SIZE.0, SIZE.1)
        };
        pipeline::render_shared(&cfg, &scene, shared, &mut |_| {})
            .unwrap_or_else(|e| panic!("{a} on {backend:?}: {e:#}"))
    };
    let mut checksums = Vec::new();
    for a in Approach::ALL {
        let native = render(a, Backend::Kernel(&lalo_targets::NATIVE));
        assert!(native.report.adapter.contains("native"));
        let interp = render(a, Backend::Kernel(&lalo_targets::INTERP));
        assert_eq!(
            native.ids, interp.ids,
            "{a}: triangle ids, native vs interpreter"
        );
        assert_eq!(
            native.report.hit_checksum, interp.report.hit_checksum,
            "{a}: native vs interpreter"
        );
        assert_eq!(
            native.rgba, interp.rgba,
            "{a}: colours, native vs interpreter"
        );
        if gpu.is_some() {
            let spv = render(a, Backend::Kernel(&lalo_targets::SPV));
            assert_eq!(
                native.report.hit_checksum, spv.report.hit_checksum,
                "{a}: native vs SPIR-V on the GPU"
            );
        }
        checksums.push(native.report.hit_checksum);
    }
    // Every lowering computes the same image.
    assert!(checksums.windows(2).all(|w| w[0] == w[1]), "{checksums:x?}");
}
