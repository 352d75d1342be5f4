//! What the stack holds and what it walks: a stack of whole node records (`--stack-element node`) finds what
//! a stack of indices finds, bit for bit, on every target and under every lowering (ids, colours, visits
//! and overflow, for camera rays and for any-hit rays, at the exact bound and below it); the 4-wide BVH
//! (`--bvh-width 4`) finds the binary BVH's hits with fewer visits, and its collapse keeps every leaf once.

mod common;

use lalo_backends::target::Target;
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, StackElement, Traversal};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RenderOutcome, Shared, StackSize};
use lalo_raytrace::rays::RayKind;
use lalo_raytrace::wide::{WideBvh, WIDTH};
use lalo_raytrace::Scene;

fn render(
    scene: &Scene,
    bvh: &lalo_raytrace::Bvh,
    target: &'static dyn Target,
    (approach, stack, element, rays): (Approach, StackSize, StackElement, RayKind),
    size: (u32, u32),
) -> RenderOutcome {
    render_wide(
        scene,
        bvh,
        target,
        (approach, stack, element, rays),
        size,
        2,
    )
}

fn render_wide(
    scene: &Scene,
    bvh: &lalo_raytrace::Bvh,
    target: &'static dyn Target,
    (approach, stack, element, rays): (Approach, StackSize, StackElement, RayKind),
    size: (u32, u32),
    width: u32,
) -> RenderOutcome {
    try_render(
        scene,
        bvh,
        target,
        (approach, stack, element, rays),
        size,
        width,
    )
    .unwrap_or_else(|e| {
        panic!(
            "{approach} {element} {rays} on {}: {e:#}",
            target.info().name
        )
    })
}

fn try_render(
    scene: &Scene,
    bvh: &lalo_raytrace::Bvh,
    target: &'static dyn Target,
    (approach, stack, element, rays): (Approach, StackSize, StackElement, RayKind),
    size: (u32, u32),
    width: u32,
) -> anyhow::Result<RenderOutcome> {
    let cfg = RenderConfig {
        lowering: Some(approach),
        stack,
        stack_element: element,
        bvh_width: width,
        rays,
        builder: Some(bvh.builder),
        ..RenderConfig::new(scene.name.clone(), Backend::Kernel(target), size.0, size.1)
    };
    let shared = Shared {
        bvh: Some(bvh),
        reference: None,
    };
    pipeline::render_shared(&cfg, scene, shared, &mut |_| {})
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

#[test]
fn the_wide_bvh_finds_the_binary_bvhs_hits_on_every_target_under_every_lowering() {
    let (scene, _) = Scene::load("builtin:study").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let ao = RayKind::parse("ao:samples=2").unwrap();
    let mut targets: Vec<&'static dyn Target> = vec![
        &lalo_targets::INTERP,
        &lalo_targets::NATIVE,
        &lalo_targets::SIMT,
    ];
    if common::gpu("the CPU targets") {
        targets.extend([&lalo_targets::WGSL as &dyn Target, &lalo_targets::SPV]);
    }
    let wide_bound = WideBvh::collapse(&bvh).stack_bound(&bvh);
    let mut refused = Vec::new();
    for target in targets {
        let name = target.info().name;
        let size = if target.info().interpreted {
            (12, 9)
        } else {
            (32, 24)
        };
        for a in Approach::ALL {
            for rays in [RayKind::Primary, ao] {
                let cfg = (a, StackSize::Auto, StackElement::Index, rays);
                let binary = render_wide(&scene, &bvh, target, cfg, size, 2);
                let what = format!("{a} {rays} on {name}");
                let wide = match try_render(&scene, &bvh, target, cfg, size, 4) {
                    Ok(w) => w,
                    // Three vectors of 27 entries as scalars with a cond-tree per index: more
                    // function-space variables than WGSL allows, refused with the reason.
                    Err(e)
                        if name == "wgsl" && format!("{e:#}").contains("exceed WGSL's limit") =>
                    {
                        refused.push(what);
                        continue;
                    }
                    Err(e) => panic!("{what}: {e:#}"),
                };
                assert_eq!(binary.ids, wide.ids, "{what}: primary ids");
                assert_eq!(binary.rgba, wide.rgba, "{what}: image");
                assert_eq!(
                    binary.report.rays.hit_checksum, wide.report.rays.hit_checksum,
                    "{what}: per-ray hits"
                );
                assert_eq!(wide.report.bvh_width, Some(4));
                assert_eq!(wide.report.stack_size, Some(wide_bound), "{what}");
                assert_eq!(wide.report.overflow_pixels, 0, "{what}");
                let (vb, vw) = (
                    binary.report.nodes_visited_per_ray.unwrap(),
                    wide.report.nodes_visited_per_ray.unwrap(),
                );
                assert!(
                    vw < vb,
                    "{what}: the wide walk visits {vw} nodes per ray, the binary {vb}"
                );
            }
        }
    }
    assert!(
        refused.iter().all(|w| w.contains("expand-tuples")),
        "only expanded stacks outgrow WGSL's function space: {refused:?}"
    );
}

#[test]
fn the_collapse_keeps_every_leaf_once_in_nodes_of_at_most_four() {
    for (spec, leaf) in [
        ("builtin:study", 30),
        ("builtin:cornell", 4),
        ("builtin:cornell", 64),
    ] {
        let (scene, _) = Scene::load(spec).unwrap();
        let bvh = bvh::build(&scene, &Builder::Median { leaf_size: leaf }).unwrap();
        let wide = WideBvh::collapse(&bvh);
        let mut leaves: Vec<u32> = wide
            .nodes
            .iter()
            .flatten()
            .copied()
            .filter(|&s| bvh.nodes[s as usize].is_leaf())
            .collect();
        leaves.sort_unstable();
        let mut want: Vec<u32> = (0..bvh.nodes.len() as u32)
            .filter(|&i| bvh.nodes[i as usize].is_leaf())
            .collect();
        want.sort_unstable();
        assert_eq!(leaves, want, "{spec}: every binary leaf in one slot");
        assert!(wide.nodes.iter().all(|s| !s.is_empty() && s.len() <= WIDTH));
        // Every binary internal node is a slot once, the root's node excepted, or was collapsed away.
        let internal_slots = wide
            .nodes
            .iter()
            .flatten()
            .filter(|&&s| !bvh.nodes[s as usize].is_leaf())
            .count();
        assert_eq!(
            internal_slots + 1,
            wide.nodes.len(),
            "{spec}: one wide node per internal slot"
        );
        let words = wide.node_words(&bvh, &bvh.node_words());
        assert_eq!(
            words.len(),
            wide.nodes.len() * lalo_raytrace::wide::WIDE_NODE_WORDS
        );
        if bvh.nodes.len() > 1 {
            assert!(
                wide.nodes.len() < bvh.nodes.len() / 2,
                "{spec}: {} wide nodes",
                wide.nodes.len()
            );
        }
    }
    let bad = KernelConfig {
        bvh_width: 4,
        stack_element: StackElement::Node,
        ..KernelConfig::new(6)
    };
    let e = traversal_kernel(&bad).unwrap_err();
    assert!(format!("{e:#}")
        .contains("--bvh-width 4 is for --traversal stack with --stack-element index"));
}
