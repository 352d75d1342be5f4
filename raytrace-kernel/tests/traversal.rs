//! The three traversals (`stack`, `short-stack`, `stackless`): the kernels they build, the threaded BVH,
//! and the same closest hit as the full stack at every short-stack size, under every lowering, in the
//! interpreter and on the Vulkan adapter (unless `LALO_SKIP_GPU_TESTS=1`).

mod common;

use lalo_backends::gpu::{Gpu, GpuRunOptions, ShaderInput};
use lalo_backends::inputs::Inputs;
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_backends::{spirv, wgsl};
use lalo_ir::verify::{verify_kernel, VerifyOptions};
use lalo_ir::{BoundsPolicy, Module, Scalar, Type};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_raytrace::bvh::{self, Builder, Bvh, NO_ESCAPE};
use lalo_raytrace::kernel::{
    decode, traversal_inputs, traversal_kernel, KernelConfig, KernelFrame, Traversal,
};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, StackSize};
use lalo_raytrace::reference::{self, Accel, Frame, MISS};
use lalo_raytrace::{builtin, hit_checksum, Camera, Scene};
use std::path::Path;

/// Debian's `assimp-testmodels` install folder.
const ASSIMP: &str = "/usr/share/assimp/models";

fn median(scene: &Scene) -> Bvh {
    bvh::build(scene, &Builder::Median { leaf_size: 30 }).unwrap()
}

fn config(traversal: Traversal, stack: u32) -> KernelConfig {
    KernelConfig {
        traversal,
        ..KernelConfig::new(stack)
    }
}

fn mean(v: &[u32]) -> f64 {
    v.iter().map(|&c| f64::from(c)).sum::<f64>() / v.len() as f64
}

#[test]
fn every_traversal_builds_a_kernel_that_verifies() {
    for traversal in Traversal::ALL {
        for n in [1, 2, 15] {
            let cfg = config(traversal, n);
            let k = traversal_kernel(&cfg).unwrap();
            let info = verify_kernel(&k, &VerifyOptions::default())
                .unwrap_or_else(|e| panic!("{cfg:?}: {}", e[0]));
            let inputs: Vec<&str> = k.inputs.iter().map(|i| i.name.as_str()).collect();
            let mut want = vec!["nodes", "triangles", "triangle_ids"];
            if traversal == Traversal::Stackless {
                want.push("escapes");
            }
            assert_eq!(inputs, want, "{cfg:?}");
            common::assert_kernel_outputs(&k, cfg.counters);
            let vecs: std::collections::HashSet<Type> = k
                .exprs
                .iter()
                .filter_map(|(e, _)| info.get(e))
                .flat_map(common::vec_components)
                .collect();
            let want: Vec<Type> = if traversal.has_stack() {
                vec![Type::Vec {
                    elem: Scalar::U32,
                    len: n,
                }]
            } else {
                Vec::new()
            };
            assert_eq!(vecs.into_iter().collect::<Vec<_>>(), want, "{cfg:?}");
        }
    }
    let err = traversal_kernel(&config(Traversal::ShortStack, 0))
        .unwrap_err()
        .to_string();
    assert!(err.contains("at least 1"), "{err}");
    for t in Traversal::ALL {
        assert_eq!(t.name().parse::<Traversal>().unwrap(), t);
    }
    assert!("ring".parse::<Traversal>().is_err());
}

#[test]
fn escapes_thread_the_tree_in_depth_first_order() {
    let scene = builtin::scene("cornell").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 2 }).unwrap();
    // Entering every node and following escapes after leaves visits the nodes in depth-first order.
    let mut want = Vec::new();
    let mut stack = vec![0u32];
    while let Some(i) = stack.pop() {
        want.push(i);
        if let Some([l, r]) = bvh.nodes[i as usize].children() {
            stack.extend([r, l]);
        }
    }
    let mut got = Vec::new();
    let mut node = 0;
    while node != NO_ESCAPE {
        got.push(node);
        node = match bvh.nodes[node as usize].children() {
            Some([l, _]) => l,
            None => bvh.escapes[node as usize],
        };
    }
    assert_eq!(got, want);
    assert_eq!(bvh.escapes[0], NO_ESCAPE);
    let mut broken = bvh.clone();
    broken.escapes[1] = 0;
    let err = bvh::validate(&broken, &scene).unwrap_err().to_string();
    assert!(err.contains("escapes"), "{err}");
}

/// A scene, its median BVH, a camera, the f64 reference frame and the kernels' inputs at one size.
struct Case {
    scene: Scene,
    bvh: Bvh,
    reference: Frame,
    /// The inputs of the stack kernels and of the stackless kernel.
    inputs: [Inputs; 2],
}

/// `builtin:study` seen as `lalo render` sees it by default, or a real mesh, framed, at `w` x `h`.
fn case(name: &str, (w, h): (u32, u32)) -> Case {
    let (scene, camera) = match name {
        "study" => (
            builtin::scene("study").unwrap().0,
            Camera::parse("eye=60,48,75;target=-3,0,-6;fov=40").unwrap(),
        ),
        file => {
            let path = Path::new(ASSIMP).join(file);
            assert!(
                path.exists(),
                "{} is missing: install the Debian package `assimp-testmodels`",
                path.display()
            );
            let scene = Scene::load_file(&path).unwrap().0;
            let camera = Camera::framing(&scene.bounds);
            (scene, camera)
        }
    };
    let bvh = median(&scene);
    bvh::validate(&bvh, &scene).unwrap();
    let reference = reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h).unwrap();
    let inputs = [Traversal::Stack, Traversal::Stackless]
        .map(|t| traversal_inputs(t, &bvh, &camera, w, h).unwrap());
    Case {
        scene,
        bvh,
        reference,
        inputs,
    }
}

/// Where [`run`] runs a kernel.
#[derive(Clone, Copy, Debug)]
enum On<'a> {
    Interp,
    Wgsl(&'a Gpu),
    Spv(&'a Gpu),
}

impl On<'_> {
    fn name(&self) -> &'static str {
        match self {
            On::Interp => "interp",
            On::Wgsl(_) => "wgsl",
            On::Spv(_) => "spv",
        }
    }
}

/// Builds the instrumented kernel of `cfg`, lowers and simplifies it with `lowering`, and runs it on `on`
/// over the case's inputs, every access unchecked (the interpreter fails on one out of range).
fn run(case: &Case, cfg: &KernelConfig, lowering: Approach, on: On) -> KernelFrame {
    let cfg = KernelConfig {
        counters: true,
        ..*cfg
    };
    let k = traversal_kernel(&cfg).unwrap();
    let m = Module { kernels: vec![k] };
    let (m, _) = run_pipeline(
        &lowering.pipeline(BoundsPolicy::Restrict),
        m,
        &RunOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let k = &m.kernels[0];
    let inputs = &case.inputs[usize::from(cfg.traversal == Traversal::Stackless)];
    let bounds = BoundsPolicy::Unchecked;
    let outputs = match on {
        On::Interp => {
            let opts = InterpOptions {
                bounds,
                ..InterpOptions::default()
            };
            run_kernel(k, inputs, &opts).unwrap()
        }
        On::Wgsl(gpu) | On::Spv(gpu) => {
            let shader = if matches!(on, On::Wgsl(_)) {
                let opts = wgsl::WgslOptions {
                    bounds,
                    ..Default::default()
                };
                ShaderInput::Wgsl(wgsl::emit(k, &opts).unwrap())
            } else {
                let opts = spirv::SpirvOptions {
                    bounds,
                    ..Default::default()
                };
                ShaderInput::Spirv(spirv::emit(k, &opts).unwrap())
            };
            let opts = GpuRunOptions {
                warmup: 0,
                repeats: 1,
                ..GpuRunOptions::default()
            };
            gpu.run(k, &shader, inputs, &opts).unwrap().outputs
        }
    };
    decode(&outputs).unwrap()
}

/// On each executor and under every lowering: `stack` with the exact bound, then `short-stack` at the
/// sizes of [`sizes`] and `stackless`, each with the same ids (so the same hit checksum), no
/// overflow, and no pixel off the f64 reference.
fn every_size_matches_the_full_stack(case: &Case, executors: &[On]) {
    every_size_in(case, executors, &sizes(case.bvh.stack_bound()));
}

/// As [`every_size_matches_the_full_stack`], with the short stack at each of `sizes`.
fn every_size_in(case: &Case, executors: &[On], sizes: &[u32]) {
    let bound = case.bvh.stack_bound();
    let name = &case.scene.name;
    assert!(bound >= 2, "{name}: a bound of {bound} tests little");
    let reference = &case.reference;
    for &on in executors {
        for lowering in Approach::ALL {
            let full = run(case, &KernelConfig::new(bound), lowering, on);
            let checksum = hit_checksum(&full.ids);
            let mut configs: Vec<KernelConfig> = sizes
                .iter()
                .map(|&n| config(Traversal::ShortStack, n))
                .collect();
            configs.push(config(Traversal::Stackless, 0));
            let mut restarts = Vec::new();
            for cfg in std::iter::once(KernelConfig::new(bound)).chain(configs) {
                let f = if cfg == KernelConfig::new(bound) {
                    full.clone()
                } else {
                    run(case, &cfg, lowering, on)
                };
                let what = format!(
                    "{name} {lowering} on {}: {} N={}",
                    on.name(),
                    cfg.traversal,
                    cfg.stack
                );
                assert_eq!(f.overflow_pixels, 0, "{what}: overflow");
                assert_eq!(hit_checksum(&f.ids), checksum, "{what}: checksum");
                assert_eq!(f.ids, full.ids, "{what}: ids");
                let off = f
                    .ids
                    .iter()
                    .zip(&reference.ids)
                    .filter(|(a, b)| a != b)
                    .count();
                assert_eq!(off, 0, "{what}: {off} pixels off the f64 reference");
                let c = f
                    .counters
                    .as_ref()
                    .expect("the instrumented kernel's counters");
                assert!(
                    f.ids
                        .iter()
                        .zip(&c.visits)
                        .all(|(&i, &v)| i == MISS || v > 0),
                    "{what}: a hit without a visit"
                );
                if cfg.traversal == Traversal::ShortStack {
                    restarts.push((cfg.stack, mean(&c.restarts)));
                } else {
                    assert!(c.restarts.iter().all(|&r| r == 0), "{what}: restarted");
                }
            }
            // The ring saves restarts: a ring as deep as the bound never restarts, one of 1 does.
            let at = |n: u32| restarts.iter().find(|r| r.0 == n).map(|r| r.1);
            assert_eq!(at(bound), Some(0.0), "{name}: N = bound restarted");
            assert!(at(1) > Some(0.0), "{name}: N = 1 never restarted");
        }
    }
}

/// The short-stack sizes a test sweeps: every `N` from 1 to the bound with `LALO_FULL_TESTS=1`, else the
/// sizes where the ring behaves differently (1, 2, half the bound, one below it and the bound), which keeps
/// the suite within CI's time on two cores.
fn sizes(bound: u32) -> Vec<u32> {
    if std::env::var("LALO_FULL_TESTS").is_ok_and(|v| v == "1") {
        return (1..=bound).collect();
    }
    let mut n = vec![1, 2, bound / 2, bound - 1, bound];
    n.sort_unstable();
    n.dedup();
    n.retain(|&n| n >= 1);
    n
}

fn gpu_or_skip() -> Option<Gpu> {
    if std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("LALO_SKIP_GPU_TESTS=1: skipping the GPU half");
        return None;
    }
    Some(Gpu::new(None).unwrap_or_else(|e| {
        panic!("no Vulkan adapter ({e}); set LALO_SKIP_GPU_TESTS=1 to skip the GPU tests")
    }))
}

/// Small images keep the suite fast; the study's view still meets the deep parts of its BVH.
const GPU_SIZE: (u32, u32) = (32, 24);
const INTERP_SIZE: (u32, u32) = (12, 9);
/// The real mesh: 3,732 faces of Debian's assimp test models.
const MESH: &str = "PLY/Wuson.ply";

#[test]
fn study_every_size_every_lowering_on_the_gpu() {
    let Some(gpu) = gpu_or_skip() else { return };
    every_size_matches_the_full_stack(&case("study", GPU_SIZE), &[On::Wgsl(&gpu), On::Spv(&gpu)]);
}

#[test]
fn mesh_every_size_every_lowering_on_the_gpu() {
    let Some(gpu) = gpu_or_skip() else { return };
    every_size_matches_the_full_stack(&case(MESH, GPU_SIZE), &[On::Wgsl(&gpu), On::Spv(&gpu)]);
}

/// A few rays of the study's view: small enough to run the short stack at every N in CI.
const TINY_SIZE: (u32, u32) = (6, 4);

/// The short stack at every N from 1 to the bound, under every lowering, on a few of the study's rays.
#[test]
fn every_n_every_lowering_on_a_few_rays_in_the_interpreter() {
    let case = case("study", TINY_SIZE);
    let bound = case.bvh.stack_bound();
    let every: Vec<u32> = (1..=bound).collect();
    every_size_in(&case, &[On::Interp], &every);
}

#[test]
fn every_size_every_lowering_in_the_interpreter() {
    for name in ["study", MESH] {
        every_size_matches_the_full_stack(&case(name, INTERP_SIZE), &[On::Interp]);
    }
}

/// `lalo render`'s pipeline: the traversal, its counters and the same checksum in the report.
#[test]
fn the_render_pipeline_reports_traversal_and_counters() {
    let scene = builtin::scene("small").unwrap().0;
    let mut reports = Vec::new();
    for (traversal, stack) in [
        (Traversal::Stack, StackSize::Auto),
        (Traversal::ShortStack, StackSize::Fixed(1)),
        (Traversal::Stackless, StackSize::Auto),
    ] {
        let cfg = RenderConfig {
            traversal,
            stack,
            lowering: Some(Approach::VectorLocals),
            reference: true,
            ..RenderConfig::new("", Backend::Kernel(&lalo_targets::INTERP), 16, 12)
        };
        let o = pipeline::render_scene(&cfg, &scene, &mut |_| {}).unwrap();
        reports.push(o.report);
    }
    let bound = median(&scene).stack_bound();
    let [full, short, threaded] = &reports[..] else {
        unreachable!()
    };
    assert_eq!(full.traversal, Some("stack"));
    assert_eq!(short.traversal, Some("short-stack"));
    assert_eq!(threaded.traversal, Some("stackless"));
    assert_eq!(
        [full.stack_size, short.stack_size, threaded.stack_size],
        [Some(bound), Some(1), Some(0)]
    );
    for r in &reports {
        assert_eq!(r.hit_checksum, full.hit_checksum);
        assert_eq!(r.overflow_pixels, 0);
        assert!(r.nodes_visited_per_ray.unwrap() > 0.0);
    }
    assert_eq!(full.restarts_per_ray, Some(0.0));
    assert!(short.restarts_per_ray.unwrap() > 0.0);
    let json = short.to_json();
    for key in [
        "\"traversal\"",
        "\"nodes_visited_per_ray\"",
        "\"restarts_per_ray\"",
    ] {
        assert!(json.contains(key), "{json}");
    }
    let cpu = RenderConfig {
        lowering: None,
        ..RenderConfig::new("", Backend::CpuRef, 8, 6)
    };
    let r = pipeline::render_scene(&cpu, &scene, &mut |_| {})
        .unwrap()
        .report;
    assert_eq!((r.traversal, r.nodes_visited_per_ray), (None, None));
}

/// The note's table: `builtin:study` at 160x120 on the Vulkan adapter, vector-locals and expand-tuples
/// (cond-tree) on WGSL, stack at the bound, short-stack at N = 1, 2, 4, 8 and the bound, and stackless.
/// Run by hand in release mode: `cargo test --release -p lalo-raytrace --test traversal -- --ignored`.
#[test]
#[ignore = "a measurement, not a check"]
fn table_of_traversals_on_the_study_scene() {
    if gpu_or_skip().is_none() {
        return;
    }
    let scene = builtin::scene("study").unwrap().0;
    let bvh = median(&scene);
    let camera = Camera::parse("eye=60,48,75;target=-3,0,-6;fov=40").unwrap();
    let (w, h) = (160, 120);
    let reference = reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h).unwrap();
    let bound = bvh.stack_bound();
    let mut rows = vec![(Traversal::Stack, bound)];
    for n in [1, 2, 4, 8, bound] {
        rows.push((Traversal::ShortStack, n));
    }
    rows.push((Traversal::Stackless, 0));
    for lowering in [
        Approach::VectorLocals,
        "expand-tuples/cond-tree".parse().unwrap(),
        "global-stack/thread-major".parse().unwrap(),
    ] {
        for &backend in &[
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ] {
            for &(traversal, n) in &rows {
                let cfg = RenderConfig {
                    builder: Some(bvh.builder),
                    traversal,
                    stack: StackSize::Fixed(n),
                    lowering: Some(lowering),
                    camera: Some(camera),
                    reference: true,
                    repeat: 9,
                    ..RenderConfig::new("", backend, w, h)
                };
                let shared = pipeline::Shared {
                    bvh: Some(&bvh),
                    reference: Some(&reference),
                };
                let r = pipeline::render_shared(&cfg, &scene, shared, &mut |_| {})
                    .unwrap()
                    .report;
                eprintln!(
                    "| {lowering} | {} | {traversal} | {n} | {:.1} ({:.1}-{:.1}) | {:.2} | {:.4} | {} | {} |",
                    backend.name(),
                    r.render_ms_median,
                    r.render_ms_min,
                    r.render_ms_max,
                    r.nodes_visited_per_ray.unwrap(),
                    r.restarts_per_ray.unwrap(),
                    r.reference.unwrap().mismatch_pixels,
                    r.hit_checksum
                );
            }
        }
    }
}
