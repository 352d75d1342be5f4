//! The traversal kernel on the `cuda` target renders what native code renders (which is the interpreter's
//! image, bit for bit), under every lowering and traversal, so it differs from the f64 reference exactly as
//! they do, wherever a CUDA device exists; where none does, the test says it skipped.

use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::Traversal;
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, Shared};
use lalo_raytrace::Scene;

#[test]
fn the_traversal_kernel_on_cuda_renders_the_native_image() {
    let (scene, _) = Scene::load("builtin:study").expect("builtin:study");
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).expect("BVH");
    let shared = Shared {
        bvh: Some(&bvh),
        reference: None,
    };
    let render = |a: Approach, traversal: Traversal, backend: Backend| {
        let cfg = RenderConfig {
            lowering: Some(a),
            traversal,
            reference: true,
            ..RenderConfig::new("builtin:study", backend, 160, 120)
        };
        pipeline::render_shared(&cfg, &scene, shared, &mut |_| {})
    };
    let probe = render(
        Approach::ALL[0],
        Traversal::Stack,
        Backend::Kernel(&lalo_targets::CUDA),
    );
    if let Err(e) = &probe {
        let e = format!("{e:#}");
        assert!(e.contains("no CUDA"), "an unclear refusal: {e}");
        eprintln!("skipped: no CUDA device here ({e})");
        return;
    }
    for traversal in Traversal::ALL {
        for a in Approach::ALL {
            let cuda = render(a, traversal, Backend::Kernel(&lalo_targets::CUDA)).unwrap();
            let native = render(a, traversal, Backend::Kernel(&lalo_targets::NATIVE)).unwrap();
            assert_eq!(
                cuda.ids, native.ids,
                "{traversal:?} under {a}: ids, CUDA vs native"
            );
            assert_eq!(
                cuda.report.hit_checksum, native.report.hit_checksum,
                "{traversal:?} under {a}"
            );
        }
    }
}
