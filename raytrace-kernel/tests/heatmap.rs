//! Heatmaps of the kernel's per-pixel counters: every target counts what the interpreter counts, the
//! heatmap draws those counts, and the counters live in the instrumented kernel only.

mod common;

use lalo_raytrace::heatmap::{heatmap, position, viridis};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, Traversal, COUNTER_NAMES};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, StackSize};
use lalo_raytrace::rays::RayKind;
use lalo_raytrace::reference::MISS;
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
fn every_target_counts_the_interpreters_nodes_triangles_and_restarts_per_pixel() {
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
        let c = want.counters.clone().expect("the interpreter's counters");
        let (visits, restarts) = (&c.visits, &c.restarts);
        assert_eq!(visits.len(), (W * H) as usize);
        assert!(visits.iter().any(|&v| v > 1), "{traversal:?}: visits vary");
        // A hit was found in a leaf, so its pixel tested a triangle; and no leaf holds more than 30.
        for (i, (&t, &v)) in c.triangles.iter().zip(visits).enumerate() {
            assert!(
                want.ids[i] == MISS || t >= 1,
                "pixel {i}: a hit, no triangle tested"
            );
            assert!(t <= 30 * v, "pixel {i}: {t} triangles in {v} visits");
        }
        assert!(
            c.triangles.iter().any(|&t| t > 30),
            "{traversal:?}: several leaves"
        );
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
        let map = heatmap(visits, W, H).unwrap();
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

#[test]
fn the_timed_kernel_leaves_the_counters_out_and_finds_the_instrumented_kernels_outputs() {
    let timed = traversal_kernel(&KernelConfig::new(8)).unwrap();
    let instrumented = traversal_kernel(&KernelConfig {
        counters: true,
        ..KernelConfig::new(8)
    })
    .unwrap();
    let names = |k: &lalo_ir::Kernel| k.outputs.iter().map(|o| o.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&timed), ["id", "t", "rgba", "overflow"]);
    assert_eq!(names(&instrumented)[4..], COUNTER_NAMES.map(String::from));
    // Fewer nodes: no adds, no loop state for the counters.
    assert!(timed.exprs.len() < instrumented.exprs.len());

    let out = render(
        Backend::Kernel(&lalo_targets::NATIVE),
        Traversal::ShortStack,
        2,
    );
    let r = out
        .report
        .counters
        .as_ref()
        .expect("the instrumented run's report");
    assert_eq!(r.compiled_in, COUNTER_NAMES);
    assert_eq!(r.timed_checksum, r.instrumented_checksum);
    assert!(
        out.report.triangles_tested_per_ray.unwrap() > out.report.nodes_visited_per_ray.unwrap()
    );

    let scene = builtin::scene("small").unwrap().0;
    let cfg = RenderConfig {
        counters: false,
        ..RenderConfig::new("", Backend::Kernel(&lalo_targets::NATIVE), W, H)
    };
    let lean = pipeline::render_scene(&cfg, &scene, &mut |_| {}).unwrap();
    assert!(lean.counters.is_none() && lean.report.counters.is_none());
    assert_eq!(lean.report.nodes_visited_per_ray, None);
    assert_eq!(lean.report.triangles_tested_per_ray, None);
}

#[test]
fn the_simt_efficiency_of_a_pixel_is_its_warps() {
    let out = render(Backend::Kernel(&lalo_targets::SIMT), Traversal::Stack, 16);
    let e = out
        .warp_efficiency
        .as_ref()
        .expect("the SIMT model's efficiency");
    assert_eq!(e.len(), (W * H) as usize);
    // A warp is 8 x 4 pixels of an 8 x 8 workgroup: one value per block.
    let mut blocks = std::collections::BTreeMap::new();
    for (i, &v) in e.iter().enumerate() {
        let (x, y) = (i as u32 % W, i as u32 / W);
        let first = *blocks.entry((x / 8, y / 4)).or_insert(v);
        assert_eq!(v, first, "pixel ({x}, {y}) and its warp");
    }
    assert_eq!(blocks.len(), 5 * 8);
    // The run's efficiency is the warps' weighted by their instructions: between the least and the most.
    let overall = out.report.simt.as_ref().unwrap().efficiency;
    let (min, max) = e
        .iter()
        .fold((1.0f32, 0.0f32), |(a, b), &v| (a.min(v), b.max(v)));
    assert!(
        f64::from(min) <= overall && overall <= f64::from(max),
        "{min} {overall} {max}"
    );
    assert!(min < max, "warps diverge differently");
    // The heatmap is over 0-100 %, whatever the range.
    let map = lalo_raytrace::heatmap::heatmap_over(
        &lalo_raytrace::heatmap::percent(e),
        W,
        H,
        Some((0, 100)),
    )
    .unwrap();
    let p = (f64::from(e[0]) * 100.0).round() as u32;
    assert_eq!(map.rgba[..3], viridis(f64::from(p) / 100.0));
    let native = render(Backend::Kernel(&lalo_targets::NATIVE), Traversal::Stack, 16);
    assert!(native.warp_efficiency.is_none());
}
