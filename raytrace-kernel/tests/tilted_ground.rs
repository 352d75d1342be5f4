//! Small objects on a huge tilted ground, seen from very close: the stress class where the plane
//! distance's f32 plane must be right near the eye, not only at a far vertex.
//!
//! Each case is a 1e-3 mesh sunk into a 1e5-wide ground of two triangles in no coordinate plane, seen
//! from about 5e-4 away with `--robust auto`, and is compared with the f64 reference: at most 0.1% of the
//! ids may differ, none of them a hole, each of them a tie between the halves of the ground quad on its
//! diagonal; depths where the ids agree within [`DEPTH_K`] `u / |n . d|` of the reference's, relative.
//! The untilted control must match exactly.
//! Every case runs in the interpreter, as native code and, unless `LALO_SKIP_GPU_TESTS=1`, as WGSL and
//! SPIR-V on the Vulkan adapter (lavapipe in CI).
//!
//! `cargo test --test tilted_ground -- --ignored --nocapture trace` prints the step-by-step replay of one
//! ray that `paper/robust/tilted-ground-trace.md` records.

mod common;

use glam::{DQuat, DVec3};
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::{self, KernelConfig, PLANE_WORDS};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RenderOutcome};
use lalo_raytrace::reference::{self, Frame, MISS};
use lalo_raytrace::robust::{self, RobustChoice};
use lalo_raytrace::{builtin, Accel, Camera, Projection, Ray, Scene};

const W: u32 = 41;
const H: u32 = 31;
const BUILDER: Builder = Builder::Median { leaf_size: 8 };
/// Largest depth difference from the reference where the ids agree, relative to the distance and in
/// units of `u / |n . d|` (`n` the triangle's unit normal, `d` the ray's direction): f32 rounding of the
/// ray's direction (a few `u` radians), of `n . d` and of the normal (which turns the plane about the
/// eye's foot, at most `2 t` from the hit point) each move a hit by up to about `2 u t / |n . d|`; the
/// offset and the division add `u` each. The reference is no sharper than about half a `u` here: its f64
/// barycentric distance rounds at the ground's 7e4 extent, a few `2^-53 x 7e4 ~ 1e-11`, against distances
/// of 1e-3. Measured: at most 3.5 on every case and backend.
const DEPTH_K: f64 = 8.0;
/// A hit point within this fraction of the ray's distance from an edge counts as on that edge.
const EDGE_REL: f64 = 1e-5;
/// f32's unit roundoff.
const U: f64 = 1.0 / (1u64 << 24) as f64;

/// One scene and view of the class.
struct Case {
    name: String,
    scene: Scene,
    camera: Camera,
}

fn builtin_case(name: &str) -> Case {
    let (scene, _) = builtin::scene(name).unwrap();
    Case {
        name: format!("builtin:{name}"),
        camera: scene.view.unwrap(),
        scene,
    }
}

/// A cube of half-size `h`, turned corner-down and sunk 30% into a square ground `2 g` wide, the whole
/// turned 40 degrees about `(0.2, 0.5, 1)` and moved to `(10, 2, -5)`; the eye about `2 h` off the cube.
fn cube_on_tilted_ground(h: f64, g: f64) -> Case {
    let own = DQuat::from_axis_angle(DVec3::new(1.0, 0.0, 1.0).normalize(), 0.6)
        * DQuat::from_rotation_y(0.35);
    let low = (0..8)
        .map(|i| {
            let c = DVec3::new(
                if i & 1 == 0 { -h } else { h },
                if i & 2 == 0 { -h } else { h },
                if i & 4 == 0 { -h } else { h },
            );
            (own * c).y
        })
        .fold(f64::INFINITY, f64::min);
    let centre = DVec3::new(0.0, -0.7 * low, 0.0);
    let mut p = Vec::new();
    for i in 0..8 {
        let c = DVec3::new(
            if i & 1 == 0 { -h } else { h },
            if i & 2 == 0 { -h } else { h },
            if i & 4 == 0 { -h } else { h },
        );
        p.push(centre + own * c);
    }
    let mut t = Vec::new();
    for [a, b, c, d] in lalo_raytrace::builtin::BOX_FACES.map(|f| f.map(|i| i as u32)) {
        t.push([a, b, c]);
        t.push([a, c, d]);
    }
    let base = p.len() as u32;
    p.extend([
        DVec3::new(-g, 0.0, -g),
        DVec3::new(-g, 0.0, g),
        DVec3::new(g, 0.0, g),
        DVec3::new(g, 0.0, -g),
    ]);
    t.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]]);
    let turn = DQuat::from_axis_angle(DVec3::new(0.2, 0.5, 1.0).normalize(), 40f64.to_radians());
    let at = DVec3::new(10.0, 2.0, -5.0);
    let world = |v: DVec3| at + turn * v;
    let positions = p.iter().map(|v| world(*v).to_array()).collect();
    let scene = Scene::from_mesh("cube on a tilted ground", positions, t)
        .unwrap()
        .0;
    let camera = Camera::new(
        world(DVec3::new(2.4 * h, 0.5 * h, 2.8 * h)),
        world(DVec3::new(0.4 * h, 0.0, 0.6 * h)),
        turn * DVec3::Y,
        Projection::Pinhole { fov_deg: 70.0 },
    )
    .unwrap();
    Case {
        name: format!("{:e} cube on a tilted {:e} ground", 2.0 * h, 2.0 * g),
        scene,
        camera,
    }
}

/// The cases that failed before the plane was taken at the eye.
fn tilted() -> Vec<Case> {
    vec![
        builtin_case("tilted-ground"),
        builtin_case("tilted-ground:tilt=63:ground=2e5"),
        cube_on_tilted_ground(5e-4, 5e4),
    ]
}

/// The interpreter, native code (Cranelift) and, with a GPU, WGSL and SPIR-V.
fn backends(gpu: bool) -> Vec<Backend> {
    let mut v = vec![
        Backend::Kernel(&lalo_targets::INTERP),
        Backend::Kernel(&lalo_targets::NATIVE),
    ];
    if gpu {
        v.extend([
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ]);
    }
    v
}

fn render(case: &Case, backend: Backend) -> RenderOutcome {
    render_with(case, backend, RobustChoice::Auto)
}

fn render_with(case: &Case, backend: Backend, robustness: RobustChoice) -> RenderOutcome {
    let cfg = RenderConfig {
        builder: Some(BUILDER),
        camera: Some(case.camera),
        reference: true,
        robustness,
        ..RenderConfig::new("", backend, W, H)
    };
    pipeline::render_scene(&cfg, &case.scene, &mut |_| {})
        .unwrap_or_else(|e| panic!("{}: {backend:?}: {e:#}", case.name))
}

fn reference_frame(case: &Case) -> Frame {
    let bvh = bvh::build(&case.scene, &BUILDER).unwrap();
    reference::render(&case.scene, Accel::Bvh(&bvh), &case.camera, W, H).unwrap()
}

/// Whether triangles `a` and `b` are coplanar, share an edge and the reference's hit point lies on it.
fn shared_edge_tie(scene: &Scene, ray: Ray, a: u32, b: u32, t: f64) -> bool {
    let va = scene.triangle_f64(a).map(DVec3::from);
    let vb = scene.triangle_f64(b).map(DVec3::from);
    let shared: Vec<DVec3> = va.iter().filter(|p| vb.contains(p)).copied().collect();
    if shared.len() < 2 {
        return false;
    }
    let n = (va[1] - va[0]).cross(va[2] - va[0]).normalize();
    let size = (va[1] - va[0]).length().max((va[2] - va[0]).length());
    if vb.iter().any(|x| n.dot(*x - va[0]).abs() > 1e-9 * size) {
        return false;
    }
    let p = ray.origin + ray.dir * t;
    let e = shared[1] - shared[0];
    let s = ((p - shared[0]).dot(e) / e.length_squared()).clamp(0.0, 1.0);
    (shared[0] + e * s - p).length() <= EDGE_REL * t
}

/// What a render differs in from the reference.
#[derive(Debug, Default)]
struct Verdict {
    mismatch: usize,
    ties: usize,
    holes: usize,
    /// The largest depth difference where the ids agree, relative, in units of `u / |n . d|`.
    worst_depth: f64,
    rmse_rel: f64,
}

fn judge(case: &Case, want: &Frame, out: &RenderOutcome) -> Verdict {
    let mut v = Verdict::default();
    let (mut sq, mut both) = (0.0, 0usize);
    let dist = case.camera.eye.distance(case.camera.target);
    for i in 0..out.ids.len() {
        let (r, k) = (want.ids[i], out.ids[i]);
        if r != MISS && k != MISS {
            let d = out.depth[i] - want.depth[i];
            sq += d * d;
            both += 1;
        }
        if r == k {
            if r != MISS {
                let rel = (out.depth[i] - want.depth[i]).abs() / want.depth[i];
                let [a, b, c] = case.scene.triangle_f64(r).map(DVec3::from);
                let n = (b - a).cross(c - a).normalize();
                let ray = case.camera.ray(i as u32 % W, i as u32 / W, W, H);
                v.worst_depth = v.worst_depth.max(rel * n.dot(ray.dir).abs() / U);
            }
            continue;
        }
        v.mismatch += 1;
        v.holes += usize::from(r != MISS && k == MISS);
        let ray = case.camera.ray(i as u32 % W, i as u32 / W, W, H);
        if r != MISS && k != MISS && shared_edge_tie(&case.scene, ray, r, k, want.depth[i]) {
            v.ties += 1;
        }
    }
    v.rmse_rel = (sq / both.max(1) as f64).sqrt() / dist;
    v
}

/// The suite's rules for one render.
fn failures(out: &RenderOutcome, v: &Verdict) -> Vec<String> {
    let n = out.ids.len();
    let mut f = Vec::new();
    if v.mismatch * 1000 > n {
        f.push(format!("{} of {n} ids differ (more than 0.1%)", v.mismatch));
    }
    if v.mismatch > v.ties {
        f.push(format!(
            "{} ids differ other than by a tie on a shared edge",
            v.mismatch - v.ties
        ));
    }
    if v.holes > 0 {
        f.push(format!("{} holes", v.holes));
    }
    if v.worst_depth > DEPTH_K {
        f.push(format!(
            "a depth off by {:.2} u / |n . d| relative (more than {DEPTH_K})",
            v.worst_depth
        ));
    }
    for feature in ["rebase", "plane-distance"] {
        if out.report.robust[feature] != "included" {
            f.push(format!("auto left out {feature}"));
        }
    }
    if out.report.overflow_pixels != 0 {
        f.push("overflow with --stack auto".into());
    }
    f
}

#[test]
fn small_objects_on_tilted_grounds_match_the_f64_reference() {
    let gpu = common::gpu("the interpreter");
    let mut table = vec![
        "| case | backend | ground px | object px | mismatch | ties | holes | worst depth (u / \\|n . d\\|) | depth RMSE / distance |"
            .to_string(),
        "|---|---|---|---|---|---|---|---|---|".to_string(),
    ];
    let mut all = Vec::new();
    // The same scene with an untilted ground: its normal is exact in f32, and so is every id.
    let control = builtin_case("tilted-ground:tilt=0");
    let cases = tilted().into_iter().map(|c| (c, false));
    for (case, exact) in cases.chain([(control, true)]) {
        let want = reference_frame(&case);
        let ground = case.scene.triangles.len() as u32 - 2;
        for backend in backends(gpu) {
            let out = render(&case, backend);
            let v = judge(&case, &want, &out);
            table.push(format!(
                "| {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.1e} |",
                case.name,
                backend.name(),
                out.ids
                    .iter()
                    .filter(|&&i| i != MISS && i >= ground)
                    .count(),
                out.ids.iter().filter(|&&i| i < ground).count(),
                v.mismatch,
                v.ties,
                v.holes,
                v.worst_depth,
                v.rmse_rel
            ));
            // Both surfaces fill a good part of the view, or the case tests nothing.
            let ground_px = want
                .ids
                .iter()
                .filter(|&&i| i != MISS && i >= ground)
                .count();
            let object_px = want.ids.iter().filter(|&&i| i < ground).count();
            assert!(
                ground_px * 10 > want.ids.len() && object_px * 10 > want.ids.len(),
                "{}: the view shows {ground_px} ground and {object_px} object pixels",
                case.name
            );
            if exact && v.mismatch > 0 {
                all.push(format!(
                    "{} on {}: {} ids differ where the answer is exact",
                    case.name,
                    backend.name(),
                    v.mismatch
                ));
            }
            for f in failures(&out, &v) {
                all.push(format!("{} on {}: {f}", case.name, backend.name()));
            }
        }
    }
    eprintln!("{}", table.join("\n"));
    assert!(all.is_empty(), "{}", all.join("\n"));
}

/// The kernel's inputs for `case` with the features `auto` picks, and the triangle slot of each scene id.
fn kernel_inputs(case: &Case) -> (KernelConfig, Vec<f32>, Vec<usize>) {
    let bvh = bvh::build(&case.scene, &BUILDER).unwrap();
    let (r, _) = robust::resolve(RobustChoice::Auto, &case.scene, &case.camera, W, H);
    let cfg = KernelConfig {
        rebase: r.rebase,
        plane_distance: r.plane_distance,
        exact_edges: r.exact_edges,
        ..KernelConfig::for_bvh(&bvh)
    };
    let inputs = kernel::view_inputs(&cfg, &bvh, &case.scene, &case.camera, W, H).unwrap();
    let planes = inputs.buffers.last().unwrap().to_f32();
    let mut slot = vec![0; bvh.triangle_ids.len()];
    for (s, &id) in bvh.triangle_ids.iter().enumerate() {
        slot[id as usize] = s;
    }
    (cfg, planes, slot)
}

/// The plane step alone: the f32 plane (normal, offset) the host hands the kernel for each ground
/// triangle passes within f32 rounding of the f64 plane's point nearest the eye. Rounding the normal
/// turns the plane about the point its offset is taken at; taken at a vertex 7e4 away, a turn of
/// `u` moved it by more than the eye's distance.
#[test]
fn the_f32_ground_plane_is_exact_at_the_eye() {
    for case in tilted() {
        let (cfg, planes, slot) = kernel_inputs(&case);
        assert!(cfg.rebase && cfg.plane_distance, "{}", case.name);
        let ground = case.scene.triangles.len() as u32 - 2;
        for id in [ground, ground + 1] {
            let [a, b, c] = case.scene.triangle_f64(id).map(DVec3::from);
            let n = (b - a).cross(c - a).normalize();
            let eye = case.camera.eye;
            let dist = n.dot(a - eye);
            let pl = &planes[PLANE_WORDS * slot[id as usize]..][..4];
            let n32 = DVec3::new(pl[0].into(), pl[1].into(), pl[2].into());
            // Rebased: the kernel's coordinates are relative to the eye.
            let off = n32.dot(n * dist) - f64::from(pl[3]);
            assert!(
                off.abs() <= U * dist.abs(),
                "{} triangle {id}: the f32 plane misses the eye's foot on the f64 plane by {off:.3e} \
                 ({:.2e} of the eye's distance {dist:.3e})",
                case.name,
                off.abs() / dist.abs()
            );
        }
    }
}

fn f32s(v: DVec3) -> [f32; 3] {
    v.to_array().map(|c| c as f32)
}

/// `(x0 y0 + x1 y1) + x2 y2` in f32, the kernel's order.
fn dot32(x: [f32; 3], y: [f32; 3]) -> f32 {
    let s = x[0] * y[0] + x[1] * y[1];
    s + x[2] * y[2]
}

fn wide(v: [f32; 3]) -> DVec3 {
    DVec3::new(v[0].into(), v[1].into(), v[2].into())
}

/// `case` reduced to the triangles `ids`, same view.
fn only(case: &Case, ids: &[u32]) -> Case {
    let p: Vec<[f64; 3]> = ids
        .iter()
        .flat_map(|&id| case.scene.triangle_f64(id))
        .collect();
    let t = (0..ids.len() as u32)
        .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
        .collect();
    Case {
        name: format!("{} (triangles {ids:?})", case.name),
        scene: Scene::from_mesh("part", p, t).unwrap().0,
        camera: case.camera,
    }
}

/// Replays the ray of pixel (15, 15) of `builtin:tilted-ground` at 41 x 31 in f64 and in the kernel's
/// f32, step by step, beside what the interpreter's kernel returns for the ground and the sphere alone
/// and together; prints the markdown of `paper/robust/tilted-ground-trace.md`.
#[test]
#[ignore = "prints a trace; run with --ignored --nocapture"]
fn trace() {
    let case = builtin_case("tilted-ground");
    let (x, y) = (15u32, 15u32);
    let px = (y * W + x) as usize;
    let want = reference_frame(&case);
    let sphere_id = 730u32;
    let ground = case.scene.triangles.len() as u32 - 2;
    let (_, planes, slot) = kernel_inputs(&case);
    // The triangles alone are rendered with the whole scene's features.
    let (chosen, _) = robust::resolve(RobustChoice::Auto, &case.scene, &case.camera, W, H);
    let eye = case.camera.eye;
    let ray = case.camera.ray(x, y, W, H);
    // The kernel's ray: `forward + sx right + sy up`, one rounding per operation, then normalised.
    let basis = case.camera.basis();
    let (right, up) = case.camera.half_steps(&basis, H);
    let (f, r, u) = (f32s(basis.forward), f32s(right), f32s(up));
    let (sx, sy) = ((2 * x + 1) as f32 - W as f32, H as f32 - (2 * y + 1) as f32);
    let d: [f32; 3] = std::array::from_fn(|k| (f[k] + sx * r[k]) + sy * u[k]);
    let len = dot32(d, d).sqrt();
    let d = d.map(|c| c / len);
    let mut md = Vec::new();
    md.push(format!(
        "Pixel ({x}, {y}) of `builtin:tilted-ground` at {W} x {H}, `--robust auto` ({}), \
         interpreter. Eye {:?}; ray direction f64 {:.9}, kernel f32 {:?} (angle between them \
         {:.1e} rad).\n",
        robust::resolve(RobustChoice::Auto, &case.scene, &case.camera, W, H)
            .0
            .list(),
        eye.to_array(),
        ray.dir,
        d,
        ray.dir.angle_between(wide(d))
    ));
    md.push(format!(
        "The reference hits triangle {} at t = {:.9e}.\n",
        want.ids[px], want.depth[px]
    ));
    md.push("| step | triangle | f64 (reference geometry, f64 ray) | kernel f32 |".into());
    md.push("|---|---|---|---|".into());
    let mut kernel_t = Vec::new();
    for id in [ground, sphere_id] {
        let [a, b, c] = case.scene.triangle_f64(id).map(DVec3::from);
        let pl = &planes[PLANE_WORDS * slot[id as usize]..][..PLANE_WORDS];
        // Edge functions d . m with m = (p - eye) x (q - eye): the ray's moment is 0 when rebased.
        let m64 = [(b, c), (c, a), (a, b)].map(|(p, q)| (p - eye).cross(q - eye));
        let e64 = m64.map(|m| ray.dir.dot(m));
        let e32: [f32; 3] =
            std::array::from_fn(|k| dot32(d, [pl[4 + 3 * k], pl[5 + 3 * k], pl[6 + 3 * k]]));
        md.push(format!(
            "| edge functions `d . m` | {id} | {:.4e}, {:.4e}, {:.4e} | {:.4e}, {:.4e}, {:.4e} |",
            e64[0], e64[1], e64[2], e32[0], e32[1], e32[2]
        ));
        let n = (b - a).cross(c - a).normalize();
        let n32 = [pl[0], pl[1], pl[2]];
        md.push(format!(
            "| unit normal | {id} | {:.9e}, {:.9e}, {:.9e} | {:?} (error {:.2e}, of it {:.2e} in the plane) |",
            n.x,
            n.y,
            n.z,
            n32,
            (wide(n32) - n).length(),
            ((wide(n32) - n) - n * n.dot(wide(n32) - n)).length()
        ));
        let dist = n.dot(a - eye);
        let at_vertex = (wide(n32).dot(a - eye)) as f32;
        md.push(format!(
            "| offset (rebased at the eye) | {id} | `n . (a - eye)` = {dist:.9e} | {:.9e} (`n32 . (a - eye)` \
             would be {at_vertex:.9e}; `a` is {:.2e} from the eye) |",
            pl[3],
            a.distance(eye)
        ));
        let hit = ray.origin + ray.dir * (n.dot(a - eye) / n.dot(ray.dir));
        md.push(format!(
            "| f32 plane's distance from the f64 hit point | {id} | 0 | {:.3e} |",
            wide(n32).dot(hit - eye) - f64::from(pl[3])
        ));
        let nd = dot32(n32, d);
        let t32 = pl[3] / nd;
        let t64 = dist / n.dot(ray.dir);
        md.push(format!(
            "| `n . d` | {id} | {:.9e} | {nd:.9e} |",
            n.dot(ray.dir)
        ));
        let alone = only(&case, &[id]);
        let out = render_with(
            &alone,
            Backend::Kernel(&lalo_targets::INTERP),
            RobustChoice::Set(chosen),
        );
        let k = out.depth[px];
        md.push(format!(
            "| t = offset / `n . d` | {id} | {t64:.9e} | {t32:.9e} (interpreter, triangle alone: {k:.9e}, {}) |",
            if k == f64::from(t32) {
                "bit for bit"
            } else {
                "differs"
            }
        ));
        kernel_t.push((id, k));
    }
    let out = render(&case, Backend::Kernel(&lalo_targets::INTERP));
    md.push(format!(
        "\nt comparison: the kernel's ground at {:.9e} against sphere triangle {} at {:.9e}; the whole \
         scene's kernel returns triangle {} at {:.9e}, the reference triangle {} at {:.9e}.",
        kernel_t[0].1, kernel_t[1].0, kernel_t[1].1, out.ids[px], out.depth[px], want.ids[px],
        want.depth[px]
    ));
    println!("{}", md.join("\n"));
}

/// The builtin's parameters: `tilt=0` is the untilted control (its ground exactly in y = 0, so its f32
/// normal is exact), a negative tilt or a size of 0 is refused.
#[test]
fn the_builtin_takes_its_parameters() {
    let (scene, _) = builtin::scene("tilted-ground").unwrap();
    assert_eq!(scene.triangles.len(), 1_282);
    assert!(scene.view.is_some());
    let (flat, _) = builtin::scene("tilted-ground:tilt=0:ground=1e3").unwrap();
    let ground = flat.triangles.len() as u32 - 2;
    for id in [ground, ground + 1] {
        assert!(flat.triangle_f64(id).iter().all(|v| v[1] == 0.0));
        assert!(flat.triangle_f64(id).iter().all(|v| v[0].abs() == 1e3));
    }
    let ys: Vec<f64> = scene.triangle_f64(ground).iter().map(|v| v[1]).collect();
    assert!(ys.iter().any(|&y| y.abs() > 1e4), "tilted: {ys:?}");
    for bad in ["tilt=-1", "radius=0", "ground=-5", "height=2"] {
        assert!(
            builtin::scene(&format!("tilted-ground:{bad}")).is_err(),
            "{bad}"
        );
    }
}
