//! The `raytrace` IR kernel: verification, agreement with the f64 reference in the interpreter, overflow
//! handling, and agreement of every lowering with the unlowered kernel.

mod common;

use lalo_backends::inputs::Inputs;
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_ir::verify::{verify_kernel, VerifyOptions};
use lalo_ir::{BoundsPolicy, Kernel, Module, Scalar, Type};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_raytrace::bvh::{self, Builder, Bvh, SahParams};
use lalo_raytrace::kernel::{
    decode, pack_rgba, scene_inputs, traversal_kernel, KernelConfig, KernelFrame, CAMERA_PARAMS,
    IZE_PAD, MIN_DIR, OVERFLOW_RGBA,
};
use lalo_raytrace::reference::{self, Accel, BACKGROUND, MISS};
use lalo_raytrace::{builtin, hit_checksum, Camera, Scene};

const W: u32 = 48;
const H: u32 = 36;

fn builtin_scene(name: &str) -> Scene {
    builtin::scene(name).unwrap().0
}

fn median(scene: &Scene) -> Bvh {
    bvh::build(scene, &Builder::Median { leaf_size: 30 }).unwrap()
}

fn sah(scene: &Scene) -> Bvh {
    bvh::build(scene, &Builder::Sah(SahParams::default())).unwrap()
}

/// Runs `kernel` in the interpreter with every access checked (`unchecked` makes an out-of-range vector
/// access an error, so a run that succeeds proves every stack access was in range).
fn run(kernel: &Kernel, inputs: &Inputs) -> KernelFrame {
    let opts = InterpOptions {
        bounds: BoundsPolicy::Unchecked,
        ..InterpOptions::default()
    };
    decode(&run_kernel(kernel, inputs, &opts).unwrap()).unwrap()
}

fn render(cfg: &KernelConfig, bvh: &Bvh, cam: &Camera) -> KernelFrame {
    let k = traversal_kernel(cfg).unwrap();
    run(&k, &scene_inputs(bvh, cam, W, H).unwrap())
}

/// Cameras that fill most of the view of a scene centred at the origin with half-extent `r`: a framing view,
/// a close pinhole, an axis-aligned orthographic view (exactly zero direction components) and a camera inside
/// the bounds.
fn cameras(scene: &Scene, r: f64) -> Vec<Camera> {
    vec![
        Camera::framing(&scene.bounds),
        Camera::parse(&format!(
            "eye=0,{},{};target=0,0,0;fov=50",
            0.4 * r,
            1.8 * r
        ))
        .unwrap(),
        Camera::parse(&format!(
            "ortho;eye=0,0,{};target=0,0,0;height={}",
            3.0 * r,
            1.5 * r
        ))
        .unwrap(),
        Camera::parse(&format!(
            "eye={},{},{};target=-{r},-{},-{r};fov=90",
            0.1 * r,
            0.05 * r,
            0.25 * r,
            0.5 * r
        ))
        .unwrap(),
    ]
}

#[test]
fn kernel_verifies_in_every_configuration() {
    let robust = KernelConfig::new(15);
    let mut configs = vec![
        robust,
        KernelConfig::new(0),
        KernelConfig::new(1),
        KernelConfig::new(1024),
    ];
    configs.extend(each_original_feature_off(robust));
    configs.push(KernelConfig {
        counters: true,
        ..robust
    });
    for cfg in configs {
        let k = traversal_kernel(&cfg).unwrap();
        let info = verify_kernel(&k, &VerifyOptions::default())
            .unwrap_or_else(|e| panic!("{cfg:?}: {}", e[0]));
        assert_eq!((k.name.as_str(), k.grid.dims), ("raytrace", 2));
        let params: Vec<&str> = k.params.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(params, CAMERA_PARAMS);
        let inputs: Vec<(&str, Scalar)> =
            k.inputs.iter().map(|i| (i.name.as_str(), i.elem)).collect();
        assert_eq!(
            inputs,
            [
                ("nodes", Scalar::U32),
                ("triangles", Scalar::F32),
                ("triangle_ids", Scalar::U32)
            ]
        );
        common::assert_kernel_outputs(&k, cfg.counters);
        // Exactly one stack vector type occurs: vec<u32, max(N, 1)>.
        let want = Type::Vec {
            elem: Scalar::U32,
            len: cfg.stack.max(1),
        };
        let vec_types: std::collections::HashSet<Type> = k
            .exprs
            .iter()
            .filter_map(|(e, _)| info.get(e))
            .flat_map(common::vec_components)
            .collect();
        assert_eq!(vec_types.into_iter().collect::<Vec<_>>(), [want], "{cfg:?}");
    }
    let err = traversal_kernel(&KernelConfig::new(1025))
        .unwrap_err()
        .to_string();
    assert!(err.contains("1025") && err.contains("1024"), "{err}");
}

#[test]
fn robustness_constants() {
    // gamma(3) for f32 (u = 2^-24), exactly in f64; the padding must not round below it.
    let u = 2f64.powi(-24);
    let exact = 1.0 + 2.0 * (3.0 * u / (1.0 - 3.0 * u));
    assert!(f64::from(IZE_PAD) >= exact);
    assert!(f64::from(f32::from_bits(IZE_PAD.to_bits() - 1)) < exact);
    assert_eq!(MIN_DIR, 2f32.powi(-80));
    assert!((1.0 / MIN_DIR).is_finite());
    assert_eq!(pack_rgba(BACKGROUND).to_le_bytes(), BACKGROUND);
    assert_eq!(OVERFLOW_RGBA.to_le_bytes(), [255, 0, 255, 255]);
}

#[test]
fn decode_rejects_bad_outputs() {
    use lalo_backends::inputs::BufferData;
    let ok = || {
        vec![
            BufferData::from_u32(&[7, MISS]),
            BufferData::from_f32(&[1.5, f32::INFINITY]),
            BufferData::from_u32(&[pack_rgba([1, 2, 3, 255]), pack_rgba(BACKGROUND)]),
            BufferData::from_u32(&[0, 1]),
            BufferData::from_u32(&[3, 0]),
            BufferData::from_u32(&[9, 0]),
            BufferData::from_u32(&[1, 0]),
        ]
    };
    let f = decode(&ok()).unwrap();
    assert_eq!(f.ids, [7, MISS]);
    assert_eq!(f.t, [1.5, f32::INFINITY]);
    assert_eq!(f.rgba, [1, 2, 3, 255, 20, 24, 32, 255]);
    assert_eq!(
        (f.overflow.as_slice(), f.overflow_pixels),
        ([false, true].as_slice(), 1)
    );
    let c = f
        .counters
        .expect("seven outputs: the instrumented kernel's");
    assert_eq!(
        (
            c.visits.as_slice(),
            c.triangles.as_slice(),
            c.restarts.as_slice()
        ),
        (&[3, 0][..], &[9, 0][..], &[1, 0][..])
    );
    // The timed kernel's four outputs: the same frame, no counters.
    let timed = decode(&ok()[..4]).unwrap();
    assert_eq!((timed.ids, timed.rgba), (f.ids, f.rgba));
    assert_eq!(timed.counters, None);
    assert!(decode(&ok()[..5])
        .unwrap_err()
        .to_string()
        .contains("got 5"));
    assert!(decode(&ok()[..3])
        .unwrap_err()
        .to_string()
        .contains("got 3"));
    let mut short = ok();
    short[2] = BufferData::from_u32(&[0]);
    assert!(decode(&short)
        .unwrap_err()
        .to_string()
        .contains("`rgba` has 1"));
    let mut typed = ok();
    typed[1] = BufferData::from_u32(&[0, 0]);
    assert!(decode(&typed).unwrap_err().to_string().contains("`t`"));
}

#[test]
fn scene_inputs_rejects_an_empty_image() {
    let scene = builtin_scene("cornell");
    let err = scene_inputs(&median(&scene), &Camera::framing(&scene.bounds), 0, 4).unwrap_err();
    assert!(err.to_string().contains("0x4"), "{err}");
}

/// Ids, depth and shade against the reference on every pixel where the ids agree.
fn assert_close_to_reference(
    what: &str,
    scene: &Scene,
    bvh: &Bvh,
    cam: &Camera,
    f: &KernelFrame,
) -> usize {
    let r = reference::render(scene, Accel::Bvh(bvh), cam, W, H).unwrap();
    let mut mismatch = 0;
    for i in 0..r.ids.len() {
        if r.ids[i] != f.ids[i] {
            mismatch += 1;
            continue;
        }
        if r.ids[i] == MISS {
            assert_eq!(f.t[i], f32::INFINITY, "{what}: pixel {i}");
            assert_eq!(&f.rgba[4 * i..4 * i + 4], BACKGROUND, "{what}: pixel {i}");
            continue;
        }
        let rel = (f64::from(f.t[i]) - r.depth[i]).abs() / r.depth[i];
        assert!(
            rel < 1e-5,
            "{what}: pixel {i}: t {} against {}",
            f.t[i],
            r.depth[i]
        );
        let (got, want) = (f.rgba[4 * i], r.rgba[4 * i]);
        assert!(
            got.abs_diff(want) <= 1,
            "{what}: pixel {i}: grey {got} against {want}"
        );
        assert_eq!(&f.rgba[4 * i..4 * i + 4], [got, got, got, 255]);
    }
    let holes = r
        .ids
        .iter()
        .zip(&f.ids)
        .filter(|&(&a, &b)| a != MISS && b == MISS)
        .count();
    assert_eq!(holes, 0, "{what}: holes");
    let hits = f.ids.iter().filter(|&&i| i != MISS).count();
    eprintln!(
        "{what}: {mismatch} of {} pixels differ, {hits} hit",
        r.ids.len()
    );
    mismatch
}

#[test]
fn interpreter_matches_the_f64_reference_on_builtin_scenes() {
    let mut pixels = 0;
    let mut mismatch = 0;
    for (name, r) in [("cornell", 1.0), ("small", 20.0)] {
        let scene = builtin_scene(name);
        let obvhs = bvh::build(&scene, &Builder::Obvhs).unwrap();
        for (bname, bvh) in [
            ("median", median(&scene)),
            ("sah", sah(&scene)),
            ("obvhs", obvhs),
        ] {
            let k = traversal_kernel(&KernelConfig::for_bvh(&bvh)).unwrap();
            for (c, cam) in cameras(&scene, r).iter().enumerate() {
                let f = run(&k, &scene_inputs(&bvh, cam, W, H).unwrap());
                assert_eq!(f.overflow_pixels, 0, "the exact bound never overflows");
                mismatch += assert_close_to_reference(
                    &format!("{name}/{bname}/camera {c}"),
                    &scene,
                    &bvh,
                    cam,
                    &f,
                );
                pixels += f.ids.len();
            }
        }
    }
    // Measured (this test's own lines on stderr, `-- --nocapture`): 0 of 27,648. The 16 once allowed for
    // here, on the diagonal shared by cornell's back wall in the orthographic view (an f64 ray origin 1e-16
    // off the edge, the f32 one on it), no longer occur; any mismatch now is a change.
    assert_eq!(
        mismatch, 0,
        "{mismatch} of {pixels} pixels differ (0 measured)"
    );
}

#[test]
fn closed_sphere_filling_the_view_has_no_holes() {
    let scene = builtin_scene("sphere");
    let bvh = median(&scene);
    // Pinhole at distance 2.2 with a 30-degree fov: the image's corners are 24 degrees off axis and the
    // sphere's silhouette 27 degrees, so every pixel sees the sphere. Orthographic height 1: corners at 0.83.
    let cams = [
        Camera::parse("eye=0.3,0.2,2.2;target=0,0,0;fov=30").unwrap(),
        Camera::parse("ortho;eye=0,0,3;target=0,0,0;height=1").unwrap(),
    ];
    let k = traversal_kernel(&KernelConfig::for_bvh(&bvh)).unwrap();
    for (c, cam) in cams.iter().enumerate() {
        let f = run(&k, &scene_inputs(&bvh, cam, W, H).unwrap());
        let misses = f.ids.iter().filter(|&&i| i == MISS).count();
        assert_eq!(
            misses, 0,
            "camera {c}: {misses} pixels see through the closed sphere"
        );
        let m = assert_close_to_reference(&format!("sphere/camera {c}"), &scene, &bvh, cam, &f);
        assert!(m <= 2, "camera {c}: {m} pixels differ");
    }
}

#[test]
fn each_robustness_measure_can_be_turned_off() {
    let scene = builtin_scene("cornell");
    let bvh = median(&scene);
    let cam = &cameras(&scene, 1.0)[2];
    let robust = KernelConfig::for_bvh(&bvh);
    let full = render(&robust, &bvh, cam);
    for cfg in each_original_feature_off(robust) {
        let f = render(&cfg, &bvh, cam);
        let n = scene.triangles.len() as u32;
        assert!(f.ids.iter().all(|&i| i == MISS || i < n), "{cfg:?}");
        let differ = f.ids.iter().zip(&full.ids).filter(|(a, b)| a != b).count();
        eprintln!("{cfg:?}: {differ} pixels differ from the robust kernel");
    }
}

#[test]
fn a_stack_below_the_bound_overflows_without_undefined_behaviour() {
    let scene = builtin_scene("small");
    let bvh = median(&scene);
    let bound = bvh.stack_bound();
    assert!(bound >= 4, "the test needs a deep BVH, bound {bound}");
    let cam = &cameras(&scene, 20.0)[1];
    let exact = render(&KernelConfig::new(bound), &bvh, cam);
    assert_eq!(exact.overflow_pixels, 0);
    // A pixel that overflows with a stack of N + 1 overflows with N: the walks agree until the first overflow.
    let mut larger: Option<KernelFrame> = None;
    for stack in [bound - 1, bound / 2, 1, 0] {
        // Every stack below the bound overflows somewhere; at 48x36 this view reaches depth `bound - 1`
        // nowhere, so only the smaller stacks are asserted to overflow here.
        // `run` uses the `unchecked` policy: an out-of-range stack access would fail the run.
        let f = render(&KernelConfig::new(stack), &bvh, cam);
        if stack <= bound / 2 {
            assert!(
                f.overflow_pixels > 0,
                "stack {stack} of bound {bound}: no overflow"
            );
        }
        if let Some(l) = &larger {
            assert!(l
                .overflow
                .iter()
                .zip(&f.overflow)
                .all(|(&big, &small)| !big || small));
            assert!(f.overflow_pixels >= l.overflow_pixels);
        }
        for i in 0..f.ids.len() {
            let rgba = u32::from_le_bytes(f.rgba[4 * i..4 * i + 4].try_into().unwrap());
            if f.overflow[i] {
                assert_eq!(
                    rgba, OVERFLOW_RGBA,
                    "stack {stack}: pixel {i} is not marked"
                );
            } else {
                // Without an overflow nothing was dropped: the result is the exact kernel's.
                assert_eq!(f.ids[i], exact.ids[i], "stack {stack}: pixel {i}");
                assert_eq!(&f.rgba[4 * i..4 * i + 4], &exact.rgba[4 * i..4 * i + 4]);
            }
        }
        eprintln!(
            "stack {stack} of {bound}: {} overflow pixels",
            f.overflow_pixels
        );
        larger = Some(f);
    }
    // A larger stack than needed changes nothing.
    let roomy = render(&KernelConfig::new(bound + 3), &bvh, cam);
    assert_eq!((roomy.ids, roomy.overflow_pixels), (exact.ids, 0));
}

#[test]
fn every_lowering_gives_the_unlowered_kernels_ids() {
    let (w, h) = (24, 18);
    for (name, builder) in [
        ("cornell", Builder::Sah(SahParams::default())),
        ("small", Builder::Median { leaf_size: 30 }),
    ] {
        let scene = builtin_scene(name);
        let bvh = bvh::build(&scene, &builder).unwrap();
        let cfg = KernelConfig::for_bvh(&bvh);
        let k = traversal_kernel(&cfg).unwrap();
        let cam = Camera::framing(&scene.bounds);
        let inputs = scene_inputs(&bvh, &cam, w, h).unwrap();
        let base = run(&k, &inputs);
        assert!(base.ids.iter().any(|&i| i != MISS));
        let want = hit_checksum(&base.ids);
        let before = k.reachable_nodes();
        for lowering in Approach::ALL {
            let pipeline = lowering.pipeline(BoundsPolicy::Restrict);
            let text = pipeline.to_string();
            let module = Module {
                kernels: vec![k.clone()],
            };
            let (lowered, _) = run_pipeline(&pipeline, module, &RunOptions::default(), &mut |_| {})
                .unwrap_or_else(|e| panic!("{text}: {e}"));
            let lk = &lowered.kernels[0];
            let f = run(lk, &inputs);
            assert_eq!(hit_checksum(&f.ids), want, "{name} N={}: {text}", cfg.stack);
            assert_eq!(
                (f.t, f.rgba),
                (base.t.clone(), base.rgba.clone()),
                "{name}: {text}"
            );
            eprintln!(
                "{name} N={}: {before} nodes -> {} after {text}",
                cfg.stack,
                lk.reachable_nodes()
            );
        }
    }
}

/// `robust` with each of the original three features (safe inverse, Ize padding, watertight) off in turn.
fn each_original_feature_off(robust: KernelConfig) -> [KernelConfig; 3] {
    [
        KernelConfig {
            robust_inverse: false,
            ..robust
        },
        KernelConfig {
            ize_padding: false,
            ..robust
        },
        KernelConfig {
            watertight: false,
            ..robust
        },
    ]
}

/// The kernel declares a node, a triangle and an id per table (`min_len`): every read of them is proven in
/// range, and inputs without one are refused when bound, naming the buffer.
#[test]
fn every_table_read_is_proven_in_range_and_a_table_without_a_row_is_refused() {
    use lalo_ir::range::Prover;
    for cfg in [
        KernelConfig::new(8),
        KernelConfig {
            traversal: lalo_raytrace::kernel::Traversal::Stackless,
            ..KernelConfig::new(0)
        },
    ] {
        let k = traversal_kernel(&cfg).unwrap();
        for r in Prover::new(&k).reads() {
            assert_eq!(r.proven, r.reads, "{cfg:?}: {r:?}");
        }
    }
    let k = traversal_kernel(&KernelConfig::new(8)).unwrap();
    let scene = builtin::scene("cornell").unwrap().0;
    let cam = Camera::framing(&scene.bounds);
    let mut inputs = scene_inputs(&median(&scene), &cam, 4, 3).unwrap();
    inputs.buffers[0] = lalo_backends::inputs::BufferData::from_u32(&[0; 7]);
    let e = run_kernel(&k, &inputs, &InterpOptions::default()).unwrap_err();
    let says = e.to_string();
    assert!(
        says.contains("input `nodes` has 7 elements, but the kernel declares at least 8"),
        "{says}"
    );
}
