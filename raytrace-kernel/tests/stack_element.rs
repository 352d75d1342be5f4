//! A stack of whole node records (`--stack-element node`) finds what a stack of indices finds, bit for bit,
//! on every target and under every lowering: ids, colours, visits and overflow, for camera rays and for
//! any-hit rays, at the exact bound and below it.

mod common;

use lalo_backends::target::Target;
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, StackElement, Traversal};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RenderOutcome, Shared, StackSize};
use lalo_raytrace::rays::RayKind;
use lalo_raytrace::Scene;

fn render(
    scene: &Scene,
    bvh: &lalo_raytrace::Bvh,
    target: &'static dyn Target,
    (approach, stack, element, rays): (Approach, StackSize, StackElement, RayKind),
    size: (u32, u32),
) -> RenderOutcome {
    let cfg = RenderConfig {
        lowering: Some(approach),
        stack,
        stack_element: element,
        rays,
        builder: Some(bvh.builder),
        ..RenderConfig::new(scene.name.clone(), Backend::Kernel(target), size.0, size.1)
    };
    let shared = Shared {
        bvh: Some(bvh),
        reference: None,
    };
    pipeline::render_shared(&cfg, scene, shared, &mut |_| {}).unwrap_or_else(|e| {
        panic!(
            "{approach} {element} {rays} on {}: {e:#}",
            target.info().name
        )
    })
}

fn assert_same(index: &RenderOutcome, node: &RenderOutcome, what: &str) {
    assert_eq!(index.ids, node.ids, "{what}: ids");
    assert_eq!(index.rgba, node.rgba, "{what}: colours");
    assert_eq!(index.overflow, node.overflow, "{what}: overflow");
    let (i, n) = (&index.report, &node.report);
    assert_eq!(
        i.rays.hit_checksum, n.rays.hit_checksum,
        "{what}: per-ray hits"
    );
    assert_eq!(
        i.nodes_visited_per_ray, n.nodes_visited_per_ray,
        "{what}: visits"
    );
    assert_eq!(n.stack_element, Some("node"), "{what}");
}

#[test]
fn node_records_find_what_indices_find_on_every_target_under_every_lowering() {
    let (scene, _) = Scene::load("builtin:study").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let bound = bvh.stack_bound();
    let ao = RayKind::parse("ao:samples=2").unwrap();
    let mut targets: Vec<&'static dyn Target> = vec![
        &lalo_targets::INTERP,
        &lalo_targets::NATIVE,
        &lalo_targets::SIMT,
    ];
    if common::gpu("the CPU targets") {
        targets.extend([&lalo_targets::WGSL as &dyn Target, &lalo_targets::SPV]);
    }
    for target in targets {
        let name = target.info().name;
        // The interpreter is slow: fewer rays there.
        let size = if target.info().interpreted {
            (12, 9)
        } else {
            (32, 24)
        };
        for a in Approach::ALL {
            // Camera rays at the bound and below it (overflowing pixels), any-hit rays at the bound.
            let cases = [
                (StackSize::Auto, RayKind::Primary),
                (StackSize::Fixed(bound / 3), RayKind::Primary),
                (StackSize::Auto, ao),
            ];
            for (stack, rays) in cases {
                let index = render(
                    &scene,
                    &bvh,
                    target,
                    (a, stack, StackElement::Index, rays),
                    size,
                );
                let node = render(
                    &scene,
                    &bvh,
                    target,
                    (a, stack, StackElement::Node, rays),
                    size,
                );
                assert_same(&index, &node, &format!("{a} {stack:?} {rays} on {name}"));
                if stack != StackSize::Auto {
                    assert!(
                        node.report.overflow_pixels > 0,
                        "{a} on {name}: N = {} overflows",
                        bound / 3
                    );
                }
            }
        }
    }
}

#[test]
fn a_record_stack_holds_eight_vectors_and_only_the_stack_traversal_takes_it() {
    let cfg = KernelConfig {
        stack_element: StackElement::Node,
        ..KernelConfig::new(6)
    };
    let k = traversal_kernel(&cfg).unwrap();
    let text = lalo_ir::text::print_kernel(&k);
    assert_eq!(
        text.matches("vec_fill<6>").count(),
        8,
        "one vector per word of a record"
    );
    let index = traversal_kernel(&KernelConfig::new(6)).unwrap();
    assert_eq!(
        lalo_ir::text::print_kernel(&index)
            .matches("vec_fill<6>")
            .count(),
        1
    );
    for t in [Traversal::ShortStack, Traversal::Stackless] {
        let e = traversal_kernel(&KernelConfig {
            traversal: t,
            ..cfg
        })
        .unwrap_err();
        assert!(
            format!("{e:#}").contains("--stack-element node is for --traversal stack"),
            "{e:#}"
        );
    }
}
