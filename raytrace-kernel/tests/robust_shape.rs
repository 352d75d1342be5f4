//! The robustness features' code: a kernel built without a feature holds none of its code (its constants,
//! inputs and bindings are absent from the IR text and from the WGSL), and with it does; Dekker's
//! two-product decides an edge function whose two products round to the same f32 exactly natively
//! (Cranelift, which must not fuse its multiply and subtract), in the SIMT model and, on the Vulkan adapter
//! (lavapipe in CI), as WGSL and as SPIR-V; and what `--robust auto` includes and leaves out on the study's
//! scene and the stress scenes. `LALO_SKIP_GPU_TESTS=1` skips the GPU half.

use glam::DVec3;
use lalo_backends::gpu::Gpu;
use lalo_backends::wgsl::{emit, WgslOptions};
use lalo_ir::text::print_kernel;
use lalo_raytrace::bvh::Builder;
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, IZE_PAD, MIN_DIR};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RobustChoice, StackSize};
use lalo_raytrace::reference::MISS;
use lalo_raytrace::robust::{resolve, Feature, Robustness};
use lalo_raytrace::{builtin, Accel, Camera, Projection, Scene};

/// The kernel's IR text and WGSL for the features of `r`.
fn texts(r: Robustness) -> (String, String) {
    let cfg = r.configure(KernelConfig::new(8));
    let k = traversal_kernel(&cfg).unwrap();
    let wgsl = emit(&k, &WgslOptions::default()).unwrap();
    (print_kernel(&k), wgsl)
}

/// How an f32 constant appears in the IR text (exact, shortest round-trip decimal).
fn ir_lit(v: f32) -> String {
    format!("{v:?}")
}

/// Whether the text of a kernel holds `needle`.
fn holds(text: &str, needle: &str) -> bool {
    text.contains(needle)
}

/// Each feature against the full set: with it the marker is there, without it it is not.
#[test]
fn a_kernel_without_a_feature_holds_no_code_for_it() {
    // Dekker's split constant (exact edges on the GPU backends; the watertight test must be the
    // sheared one, so plane_distance is off here).
    let base = Robustness::FULL.with(Feature::PlaneDistance, false);
    let cases: [(Feature, Robustness, &str, &str); 4] = [
        (Feature::ExactEdges, base, "4097.0", "4097"),
        (Feature::Ize, base, &ir_lit(IZE_PAD), "1.0000005"),
        (Feature::SafeInverse, base, &ir_lit(MIN_DIR), "8271806"),
        (Feature::PlaneDistance, Robustness::FULL, "planes", "planes"),
    ];
    for (f, with, ir_marker, wgsl_marker) in cases {
        let without = with.with(f, false);
        let (ir_on, wgsl_on) = texts(with);
        let (ir_off, wgsl_off) = texts(without);
        assert!(
            holds(&ir_on, ir_marker),
            "{}: `{ir_marker}` missing from the IR",
            f.name()
        );
        assert!(
            holds(&wgsl_on, wgsl_marker),
            "{}: `{wgsl_marker}` missing from the WGSL",
            f.name()
        );
        assert!(
            !holds(&ir_off, ir_marker),
            "{} off: `{ir_marker}` still in the IR",
            f.name()
        );
        assert!(
            !holds(&wgsl_off, wgsl_marker),
            "{} off: `{wgsl_marker}` still in the WGSL",
            f.name()
        );
    }
}

/// The watertight set-up (axis permutation and shear) exists only in the watertight kernel, and the
/// planes' edge moments only with `plane_distance`.
#[test]
fn the_watertight_set_up_and_the_moments_come_with_their_features() {
    let (wt, _) = texts(Robustness::default());
    let (mt, _) = texts(Robustness::default().with(Feature::Watertight, false));
    for name in ["kz", "shear", "perm"] {
        assert!(holds(&wt, name), "watertight: no `{name}`");
        assert!(
            !holds(&mt, name),
            "Möller-Trumbore: `{name}` is still built"
        );
    }
    assert!(holds(&mt, "mt_uvt") && !holds(&wt, "mt_uvt"));
    let (plane, _) = texts(Robustness::FULL);
    assert!(holds(&plane, "moment") && !holds(&wt, "moment"));
    // With the planes the sheared test is gone, and with it exact edges' correction.
    assert!(!holds(&plane, "4097.0") && !holds(&plane, "shear"));
}

/// Rebasing changes the inputs only: the kernel is the same either way.
#[test]
fn rebase_holds_no_kernel_code() {
    for r in [Robustness::default(), Robustness::FULL] {
        let on = texts(r.with(Feature::Rebase, true));
        let off = texts(r.with(Feature::Rebase, false));
        assert_eq!(on, off);
    }
}

/// `2^-12`.
const H: f32 = 1.0 / 4096.0;

/// A triangle pair sharing the edge `b c` that passes `~2^-25` beside the ray through the origin along
/// -z: in the watertight test's sheared coordinates `(x, y) = (world y, world x)` the edge function of
/// `b c` is `(1 + 2^-12)^2 - (1 + 2^-11) = 2^-24`, whose products both round to `1 + 2^-11` (the first is
/// a tie, rounded to even). Which of the two triangles holds the ray is decided by that `2^-24` alone.
fn rounded_tie_scene() -> Scene {
    let b = [f64::from(1.0 + 2.0 * H), f64::from(1.0 + H), 0.0];
    let c = [-f64::from(1.0 + H), -1.0, 0.0];
    // The far vertices on either side of the line b c.
    let p = vec![b, c, [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]];
    Scene::from_mesh("rounded tie", p, vec![[3, 1, 0], [2, 0, 1]])
        .unwrap()
        .0
}

/// The sign of `p q - s t` for f32 operands, exactly (each product is exact in f64, and a correctly
/// rounded difference keeps the sign).
fn exact_sign(p: f32, q: f32, s: f32, t: f32) -> f64 {
    (f64::from(p) * f64::from(q) - f64::from(s) * f64::from(t)).signum()
}

#[test]
fn the_rounded_tie_is_one_that_f32_cannot_see() {
    // The edge function of b c in the sheared coordinates (x, y) = (world y, world x).
    let (bx, by) = (1.0 + H, 1.0 + 2.0 * H);
    let (cx, cy) = (-1.0f32, -(1.0 + H));
    assert_eq!(cx * by, cy * bx, "both products round to the same f32");
    assert_eq!(cx * by - cy * bx, 0.0);
    assert_ne!(exact_sign(cx, by, cy, bx), 0.0, "but they differ exactly");
}

/// The ray through the origin of a one-pixel orthographic view along -z: `(2x + 1 - w) = 0` half-steps,
/// so the origin is the eye exactly.
fn view() -> Camera {
    Camera::new(
        DVec3::new(0.0, 0.0, 5.0),
        DVec3::ZERO,
        DVec3::Y,
        Projection::Orthographic { height: 1.0 },
    )
    .unwrap()
}

fn render_tie(backend: Backend, r: Robustness) -> u32 {
    let scene = rounded_tie_scene();
    let cfg = RenderConfig {
        builder: Some(Builder::Median { leaf_size: 2 }),
        stack: StackSize::Auto,
        camera: Some(view()),
        robustness: RobustChoice::Set(r),
        ..RenderConfig::new("", backend, 1, 1)
    };
    pipeline::render_scene(&cfg, &scene, &mut |_| {})
        .unwrap()
        .ids[0]
}

/// Dekker's two-product (native, SIMT, WGSL, SPIR-V) and Kahan's fma form (the interpreter) give the
/// exact sign of an edge function whose f32 value is 0; without exact edges the ray hits both triangles and
/// the tie goes to the smaller id, which is the wrong one. Native code computes Dekker's error terms right
/// only if Cranelift keeps each product and difference a separately rounded operation.
#[test]
fn exact_edges_decide_a_rounded_tie_on_every_backend() {
    let scene = rounded_tie_scene();
    let want = lalo_raytrace::reference::render(&scene, Accel::BruteForce, &view(), 1, 1)
        .unwrap()
        .ids[0];
    assert_eq!(
        want, 1,
        "the f64 reference puts the ray in the second triangle"
    );
    let exact = Robustness::default().with(Feature::ExactEdges, true);
    let plain = Robustness::default();
    let mut backends = vec![
        Backend::Kernel(&lalo_targets::INTERP),
        Backend::Kernel(&lalo_targets::NATIVE),
        Backend::Kernel(&lalo_targets::SIMT),
    ];
    if std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1") {
        eprintln!("LALO_SKIP_GPU_TESTS=1: the CPU targets only (Dekker's form on WGSL and SPIR-V untested)");
    } else {
        Gpu::new(None).unwrap_or_else(|e| {
            panic!("no Vulkan adapter ({e}); set LALO_SKIP_GPU_TESTS=1 to skip the GPU half")
        });
        backends.extend([
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ]);
    }
    for backend in backends {
        assert_eq!(
            render_tie(backend, exact),
            want,
            "{}: exact edges",
            backend.name()
        );
        let got = render_tie(backend, plain);
        assert_ne!(got, MISS, "{}: without exact edges", backend.name());
        assert_eq!(
            got,
            0,
            "{}: without exact edges the f32 tie takes the smaller id",
            backend.name()
        );
    }
}

/// What `--robust auto` includes (every other feature is left out) on `builtin:study` and the stress
/// scenes, each in its own view at the sizes of the robustness study (`paper/robust/data/robust.csv`'s `auto`
/// rows): an analysis that includes more than a scene needs (auto = full) or less fails here.
#[test]
fn auto_includes_and_leaves_out_per_scene() {
    use Feature::*;
    let base = [SafeInverse, Ize, Watertight];
    let table: [(&str, u32, u32, Vec<Feature>); 5] = [
        ("study", 160, 120, base.to_vec()),
        ("study", 640, 480, base.to_vec()),
        ("far-sheet", 200, 150, [&base[..], &[Rebase]].concat()),
        (
            "tiny-on-ground",
            200,
            150,
            [&base[..], &[Rebase, PlaneDistance]].concat(),
        ),
        ("ortho-cube", 200, 150, [&base[..], &[ExactEdges]].concat()),
    ];
    let mut scenes: Vec<(&str, Scene)> = Vec::new();
    for (name, w, h, want) in table {
        if !scenes.iter().any(|(n, _)| *n == name) {
            scenes.push((name, builtin::scene(name).unwrap().0));
        }
        let scene = &scenes.iter().find(|(n, _)| *n == name).unwrap().1;
        let camera =
            RenderConfig::new("", Backend::Kernel(&lalo_targets::INTERP), w, h).camera_for(scene);
        let (chosen, decisions) = resolve(RobustChoice::Auto, scene, &camera, w, h);
        let included: Vec<Feature> = Feature::ALL
            .into_iter()
            .filter(|&f| chosen.has(f))
            .collect();
        assert_eq!(included, want, "builtin:{name} at {w}x{h}: {decisions:?}");
        for f in Feature::ALL {
            let status = if want.contains(&f) {
                "included"
            } else {
                "left_out"
            };
            assert_eq!(
                decisions[f.name()].status,
                status,
                "builtin:{name} at {w}x{h}: {} ({})",
                f.name(),
                decisions[f.name()].reason
            );
        }
    }
}
