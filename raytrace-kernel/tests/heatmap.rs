//! Heatmaps of the kernel's per-pixel counters: every target counts what the interpreter counts, and the
//! heatmap draws those counts.

mod common;

use lalo_raytrace::heatmap::{heatmap, position, viridis};
use lalo_raytrace::kernel::Traversal;
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, StackSize};
use lalo_raytrace::rays::RayKind;
use lalo_raytrace::{builtin, Camera};

const W: u32 = 40;
const H: u32 = 30;

fn render(backend: Backend, traversal: Traversal, stack: u32) -> pipeline::RenderOutcome {
    let scene = builtin::scene("small").unwrap().0;
    let cfg = RenderConfig {
        traversal,
        stack: StackSize::Fixed(stack),
        camera: Some(Camera::parse("eye=20,12,30;target=0,0,0;fov=35").unwrap()),
        ..RenderConfig::new("", backend, W, H)
    };
    pipeline::render_scene(&cfg, &scene, &mut |_| {})
        .unwrap_or_else(|e| panic!("{backend:?}: {e:#}"))
}

#[test]
fn every_target_counts_the_interpreters_nodes_and_restarts_per_pixel() {
    let mut backends = vec![
        Backend::Kernel(&lalo_targets::NATIVE),
        Backend::Kernel(&lalo_targets::SIMT),
    ];
    if common::gpu("the interpreter, native and the SIMT model") {
        backends.extend([
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ]);
    }
    // A short stack of 2 restarts on this scene, so both counters vary.
    for (traversal, stack) in [(Traversal::Stack, 16), (Traversal::ShortStack, 2)] {
        let want = render(Backend::Kernel(&lalo_targets::INTERP), traversal, stack);
        let (visits, restarts) = want.counters.clone().expect("the interpreter's counters");
        assert_eq!(visits.len(), (W * H) as usize);
        assert!(visits.iter().any(|&v| v > 1), "{traversal:?}: visits vary");
        if traversal == Traversal::ShortStack {
            assert!(
                restarts.iter().any(|&r| r > 0),
                "a short stack of 2 restarts"
            );
        } else {
            assert!(
                restarts.iter().all(|&r| r == 0),
                "the full stack never restarts"
            );
        }
        for &b in &backends {
            let got = render(b, traversal, stack);
            assert_eq!(got.counters, want.counters, "{b:?} {traversal:?}");
        }
        // The heatmap colours each pixel by its count's place in the range.
        let map = heatmap(&visits, W, H).unwrap();
        for (i, &v) in visits.iter().enumerate() {
            assert_eq!(
                map.rgba[4 * i..4 * i + 3],
                viridis(position(v, &map.stats)),
                "pixel {i}"
            );
        }
        assert_eq!(map.stats.max, *visits.iter().max().unwrap());
    }
}

#[test]
fn a_ray_set_and_the_reference_have_no_per_pixel_counters() {
    let scene = builtin::scene("small").unwrap().0;
    let cfg = RenderConfig {
        rays: RayKind::parse("ao:samples=2").unwrap(),
        ..RenderConfig::new("", Backend::Kernel(&lalo_targets::INTERP), 16, 12)
    };
    let out = pipeline::render_scene(&cfg, &scene, &mut |_| {}).unwrap();
    assert!(
        out.counters.is_none(),
        "counters are per ray of the set, not per pixel"
    );
    let reference = RenderConfig::new("", Backend::CpuRef, 16, 12);
    let out = pipeline::render_scene(&reference, &scene, &mut |_| {}).unwrap();
    assert!(out.counters.is_none());
}
