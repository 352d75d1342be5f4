//! The numerical-stability suite: stiff and extreme cases, each rendered by the f32 kernel with
//! `--robust auto` through the shared pipeline and compared with the f64 reference.
//!
//! Every case must have no holes, depths within [`DEPTH_REL`] of the reference where the ids agree (a
//! case may state its own bound, with the reason), and no id differ from the reference but a tie:
//! - on what two triangles share: the two triangles share an edge or a vertex and the reference's hit
//!   point lies on it, within [`EDGE_REL`] of the ray's distance, so both ids are right;
//! - a graze: the nearer answer's hit point lies on an edge of its triangle within [`GRAZE_REL`], closer
//!   than f32's rounding of the ray, and the other answer is a miss or a point of its own triangle behind
//!   it, so hitting the edge and passing it are both right.
//!
//! Ties are counted: at most 0.1% of the pixels; none at all in cases whose rays pass exactly through
//! shared edges of f32-exact geometry ([`Ties::Exact`]); at most the measured count in cases aimed at
//! shared edges the kernel cannot resolve as the reference does ([`Ties::AtMost`]).
//!
//! Every case runs in the interpreter, natively (Cranelift: exact edges by Dekker's two-product), in the
//! SIMT model and, unless `LALO_SKIP_GPU_TESTS=1`, as WGSL and SPIR-V on the Vulkan adapter (lavapipe in
//! CI; the test fails when there is none); a subset runs under every lowering on the GPU backends. Another
//! test shows that the suite fails on its own cases with a feature left out of `auto`'s choice.
//! `cargo test --test stability -- --nocapture` prints the table of cases and figures; the table as
//! measured is `tests/data/stability.md`.
//!
//! Ties are only asked of geometry the kernel can hold: a case whose pixel centres fall exactly on shared
//! edges (the orthographic slivers, the cube) has f32-exact vertices and pixel centres, because a vertex f32
//! cannot hold moves its edges by more than the margin that decides such a centre.
//!
//! Image sizes are odd so that the centre row and column of a pinhole view have exactly zero direction
//! components (`sx = 2 (x + 0.5) / w - 1` is 0 for `x = (w - 1) / 2`).

mod common;

use glam::DVec3;
use lalo_passes::lower::{Approach, Layout};
use lalo_raytrace::bvh::Builder;
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RenderOutcome, StackSize};
use lalo_raytrace::reference::{Frame, MISS};
use lalo_raytrace::robust::{Feature, RobustChoice};
use lalo_raytrace::scene::LoadOptions;
use lalo_raytrace::{builtin, hit_checksum, Accel, Camera, Projection, Scene};

const W: u32 = 41;
/// Small leaves: deeper trees, more boxes between a ray and its hit.
const BUILDER: Builder = Builder::Median { leaf_size: 8 };
const H: u32 = 31;

/// Largest relative depth difference from the reference where the ids agree: the worst measured over the
/// cases but one is 1.3e-6 (`tests/data/stability.md`), a few f32 roundings of the distance.
const DEPTH_REL: f64 = 1e-5;
/// A hit point within this fraction of the ray's distance from an edge counts as on that edge.
const EDGE_REL: f64 = 1e-5;
/// A ray that passes an edge within this fraction of its distance grazes it: f32's rounding of the ray
/// alone (2^-24 of each component) moves it by more, so whether it hits is not the kernel's to decide.
const GRAZE_REL: f64 = 6e-8;

/// A mesh from f64 positions (kept in f64, as a loader does).
fn mesh(name: &str, positions: &[[f64; 3]], triangles: Vec<[u32; 3]>) -> Scene {
    Scene::from_mesh(name, positions.to_vec(), triangles)
        .unwrap()
        .0
}

/// Adds an axis-aligned box `lo..hi` (12 triangles) to a mesh.
fn add_box(p: &mut Vec<[f64; 3]>, t: &mut Vec<[u32; 3]>, lo: [f64; 3], hi: [f64; 3]) {
    let base = p.len() as u32;
    for i in 0..8 {
        let pick = |k: usize| if i >> k & 1 == 0 { lo[k] } else { hi[k] };
        p.push([pick(0), pick(1), pick(2)]);
    }
    for f in lalo_raytrace::builtin::BOX_FACES {
        let [a, b, c, d] = f.map(|v| base + v as u32);
        t.push([a, b, c]);
        t.push([a, c, d]);
    }
}

/// Axis-aligned boxes: a unit cube at the origin, and boxes whose faces and edges lie on the planes
/// x, y, z = 0.5 and 1 that axis-aligned rays travel in.
fn boxes() -> Scene {
    let (mut p, mut t) = (Vec::new(), Vec::new());
    add_box(&mut p, &mut t, [-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]);
    add_box(&mut p, &mut t, [0.5, -1.0, -2.0], [1.5, 0.0, -1.0]);
    add_box(&mut p, &mut t, [-1.5, 0.5, -1.0], [-0.5, 1.0, 0.0]);
    add_box(&mut p, &mut t, [-1.0, -1.5, 0.5], [1.0, -1.0, 1.0]);
    mesh("axis-aligned boxes", &p, t)
}

/// A closed unit icosphere of `20 * 4^level` triangles.
fn sphere(level: u32) -> Scene {
    let (p, t) = builtin::icosphere(level);
    Scene::from_mesh(format!("icosphere {level}"), p, t)
        .unwrap()
        .0
}

/// A unit square made of `n` slivers fanned from one corner, and a disc of `n` slivers around its centre:
/// both closed, so a ray through their inside must hit. `f32_exact` rounds the vertices to f32.
fn slivers(n: u32, f32_exact: bool) -> Scene {
    let mut p: Vec<[f64; 3]> = vec![[0.0, 0.0, 0.0]];
    let mut t = Vec::new();
    // The fan: corner (0, 0); far ends from (0, 1) along the top edge to (1, 1), then down the right edge
    // to (1, 0), so the fan covers the square.
    for i in 0..=n {
        let s = f64::from(i) / f64::from(n);
        p.push(if s <= 0.5 {
            [2.0 * s, 1.0, 0.0]
        } else {
            [1.0, 2.0 - 2.0 * s, 0.0]
        });
    }
    for i in 1..=n {
        t.push([0, i, i + 1]);
    }
    // The disc: centre (3, 0.5), rim of radius 0.5.
    let c = p.len() as u32;
    p.push([3.0, 0.5, 0.0]);
    for i in 0..n {
        let a = std::f64::consts::TAU * f64::from(i) / f64::from(n);
        p.push([3.0 + 0.5 * a.cos(), 0.5 + 0.5 * a.sin(), 0.0]);
    }
    for i in 0..n {
        t.push([c, c + 1 + i, c + 1 + (i + 1) % n]);
    }
    // Every vertex held exactly in f32, so a tie in this geometry is a tie for the kernel too: a vertex
    // f32 cannot hold moves its edges by ~3e-8, far more than the 1e-16 that decides a centre on an edge
    // (f64's sin(pi) alone tilts the disc's edges by one ulp of 0.5).
    if f32_exact {
        p = p.iter().map(|v| v.map(|c| f64::from(c as f32))).collect();
    }
    mesh(&format!("{n} slivers"), &p, t)
}

/// Degenerate triangles (dropped at load, counted) next to needles and near-collinear slivers.
fn degenerate() -> (Scene, usize) {
    let mut p: Vec<[f64; 3]> = Vec::new();
    let mut t = Vec::new();
    let mut tri = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
        let i = p.len() as u32;
        p.extend([a, b, c]);
        t.push([i, i + 1, i + 2]);
    };
    // Zero area: collinear, and a repeated point (distinct indices, same position).
    tri([0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0]);
    tri([0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]);
    // Needles one f32 ulp of 1.0 wide, along and across the view.
    let ulp = f64::from(f32::EPSILON);
    for k in 0..8 {
        let y = -1.0 + 0.25 * f64::from(k);
        tri([-1.0, y, 0.0], [1.0, y, 0.0], [0.0, y + ulp, 0.0]);
        tri([y, -1.0, 0.1], [y, 1.0, 0.1], [y + ulp * 64.0, 0.0, 0.1]);
    }
    // A big triangle behind everything, so the needles have something to be in front of.
    tri([-2.0, -2.0, -1.0], [2.0, -2.0, -1.0], [0.0, 2.0, -1.0]);
    let dropped = 2;
    let n = t.len();
    let all = LoadOptions {
        max_dropped_fraction: 1.0,
    };
    let (scene, report) = Scene::from_mesh_with("degenerate and needles", p, t, &all).unwrap();
    assert_eq!(
        report.dropped_zero_area + report.dropped_repeated_index,
        dropped
    );
    assert_eq!(scene.triangles.len(), n - dropped);
    (scene, dropped)
}

/// A tiny detailed sphere (radius 1e-3, 1,280 triangles) on a ground plane of half-size 1e4: seven orders
/// of magnitude apart.
fn stiff() -> Scene {
    let (sp, st) = builtin::icosphere(3);
    let r = 1e-3;
    let mut p: Vec<[f64; 3]> = sp
        .iter()
        .map(|v| [r * v[0], r * (1.0 + v[1]), r * v[2]])
        .collect();
    let mut t = st;
    let g = 1e4;
    let b = p.len() as u32;
    p.extend([[-g, 0.0, -g], [-g, 0.0, g], [g, 0.0, g], [g, 0.0, -g]]);
    t.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
    mesh("stiff: 1e-3 sphere on a 1e4 plane", &p, t)
}

/// `scene` with every vertex mapped by `f` (in f64).
fn transformed(scene: &Scene, name: &str, f: impl Fn(DVec3) -> DVec3) -> Scene {
    let p = scene
        .positions
        .iter()
        .map(|v| f(DVec3::from(*v)).to_array())
        .collect();
    Scene::from_mesh(name, p, scene.triangles.clone())
        .unwrap()
        .0
}

/// `camera` with its eye and target mapped by `f` and an orthographic height scaled by `s`.
fn camera_mapped(c: &Camera, s: f64, f: impl Fn(DVec3) -> DVec3) -> Camera {
    let projection = match c.projection {
        Projection::Orthographic { height } => Projection::Orthographic { height: height * s },
        p => p,
    };
    Camera::new(f(c.eye), f(c.target), c.up, projection).unwrap()
}

/// Whether the triangles `a` and `b` share an edge or a vertex (positions) and the reference's hit point
/// lies on what they share, within [`EDGE_REL`] of the ray's distance: the point is on both triangles,
/// so either id is a right answer (the halves of a quad on their diagonal, a fan's triangles at their
/// common corner, the triangles around a vertex of a bumpy sheet).
fn shared_edge_tie(scene: &Scene, ray: lalo_raytrace::Ray, a: u32, b: u32, t: f64) -> bool {
    let va = scene.triangle_f64(a).map(DVec3::from);
    let vb = scene.triangle_f64(b).map(DVec3::from);
    let shared: Vec<DVec3> = va.iter().filter(|p| vb.contains(p)).copied().collect();
    let p = ray.origin + ray.dir * t;
    // The nearest point of the shared vertex, or of the shared edge.
    let near = match shared[..] {
        [v] => v,
        [u, v] => {
            let e = v - u;
            u + e * ((p - u).dot(e) / e.length_squared()).clamp(0.0, 1.0)
        }
        _ => return false,
    };
    (near - p).length() <= EDGE_REL * (p - ray.origin).length()
}

/// The distance of the point at `t` along `ray` from the nearest edge of triangle `id`, over the ray's
/// distance to it.
fn edge_distance(scene: &Scene, ray: lalo_raytrace::Ray, id: u32, t: f64) -> f64 {
    let v = scene.triangle_f64(id).map(DVec3::from);
    let p = ray.origin + ray.dir * t;
    (0..3)
        .map(|k| {
            let (u, w) = (v[k], v[(k + 1) % 3]);
            let e = w - u;
            let near = u + e * ((p - u).dot(e) / e.length_squared()).clamp(0.0, 1.0);
            (near - p).length()
        })
        .fold(f64::INFINITY, f64::min)
        / (p - ray.origin).length()
}

/// The distance of the point at `t` along `ray` from triangle `id`, over the ray's distance to it.
fn triangle_distance(scene: &Scene, ray: lalo_raytrace::Ray, id: u32, t: f64) -> f64 {
    let [a, b, c] = scene.triangle_f64(id).map(DVec3::from);
    let p = ray.origin + ray.dir * t;
    let n = (b - a).cross(c - a).normalize();
    let q = p - n * n.dot(p - a);
    // Inside when q is on the inner side of every edge.
    let inside = [(a, b), (b, c), (c, a)]
        .iter()
        .all(|&(u, v)| (v - u).cross(q - u).dot(n) >= 0.0);
    if inside {
        n.dot(p - a).abs() / (p - ray.origin).length()
    } else {
        edge_distance(scene, ray, id, t)
    }
}

fn cam(spec: &str) -> Camera {
    Camera::parse(spec).unwrap()
}

/// What a case asks of rays whose hit point lies on what two triangles share (see [`shared_edge_tie`]).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Ties {
    /// Rays are not aimed at shared edges: a tie is excused, and counts towards the 0.1%.
    Excused,
    /// Rays pass exactly through shared edges and vertices of f32-exact geometry: every id must match.
    Exact,
    /// Rays are aimed at shared edges and vertices: every mismatch must be a tie, and at most this many
    /// (measured; the 0.1% bound does not apply).
    AtMost(usize),
}

/// One case of the suite.
struct Case {
    name: String,
    scene: Scene,
    camera: Camera,
    /// Whether every pixel must hit (a closed surface fills the view).
    all_hit: bool,
    /// What the case asks of rays on what two triangles share.
    ties: Ties,
    /// Largest relative depth difference from the reference where the ids agree.
    depth_rel: f64,
    /// The index of an earlier case whose ids this one must reproduce exactly.
    same_ids_as: Option<usize>,
}

impl Case {
    fn new(name: impl Into<String>, scene: Scene, camera: Camera) -> Case {
        Case {
            name: name.into(),
            scene,
            camera,
            all_hit: false,
            ties: Ties::Excused,
            depth_rel: DEPTH_REL,
            same_ids_as: None,
        }
    }

    fn all_hit(self) -> Case {
        Case {
            all_hit: true,
            ..self
        }
    }

    fn exact_ties(self) -> Case {
        self.ties(Ties::Exact)
    }

    fn ties(self, ties: Ties) -> Case {
        Case { ties, ..self }
    }

    fn depth_rel(self, depth_rel: f64) -> Case {
        Case { depth_rel, ..self }
    }

    fn same_ids_as(self, i: usize) -> Case {
        Case {
            same_ids_as: Some(i),
            ..self
        }
    }
}

/// A bumpy sheet of `2 n^2` triangles, `size` wide, centred at `at` (`far-sheet`'s, as a scene).
fn sheet(n: u32, size: f64, at: DVec3) -> Scene {
    let (p, t) = lalo_raytrace::builtin::bumpy_sheet(n, size, at);
    mesh(&format!("sheet of {} at {at}", t.len()), &p, t)
}

/// A flat grid of `n` x `n` unit quads in z = 0 from the origin, each split along its diagonal.
fn quad_grid(n: u32) -> Scene {
    let mut p = Vec::new();
    let mut t = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            p.push([f64::from(i), f64::from(j), 0.0]);
        }
    }
    let at = |i: u32, j: u32| j * (n + 1) + i;
    for j in 0..n {
        for i in 0..n {
            t.push([at(i, j), at(i + 1, j), at(i + 1, j + 1)]);
            t.push([at(i, j), at(i + 1, j + 1), at(i, j + 1)]);
        }
    }
    mesh(&format!("{n}x{n} quad grid"), &p, t)
}

/// A sphere of radius `r` resting on a square ground of half-size `g`, both centred on the origin.
fn on_ground(r: f64, g: f64, extra: &[([f64; 3], [f64; 3])]) -> Scene {
    let (sp, st) = builtin::icosphere(3);
    let mut p: Vec<[f64; 3]> = sp
        .iter()
        // Lifted by 0.2 r: surfaces in contact have no f32 answer to which is in front.
        .map(|v| [r * v[0], r * (1.2 + v[1]), r * v[2]])
        .collect();
    let mut t = st;
    let b = p.len() as u32;
    p.extend([[-g, 0.0, -g], [-g, 0.0, g], [g, 0.0, g], [g, 0.0, -g]]);
    t.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
    for &(lo, hi) in extra {
        add_box(&mut p, &mut t, lo, hi);
    }
    mesh(&format!("{r:e} sphere on a {g:e} ground"), &p, t)
}

/// Two triangles in z = 0 sharing the edge `b c`, which passes `~2^-25` beside the origin: seen along -z
/// the watertight test's sheared coordinates are `(world y, world x)`, and the edge function of `b c` at
/// the origin is `(1 + 2^-12)^2 - (1 + 2^-11) = 2^-24` while both products round to `1 + 2^-11` in f32.
/// The ray through the origin lies in the second triangle; an f32 value of 0 would give it to both and
/// the tie to the first.
fn rounded_tie() -> Scene {
    let h = 1.0 / 4096.0;
    let b = [1.0 + 2.0 * h, 1.0 + h, 0.0];
    let c = [-(1.0 + h), -1.0, 0.0];
    let p = [b, c, [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]];
    mesh("rounded tie", &p, vec![[3, 1, 0], [2, 0, 1]])
}

/// The categories of cases the first version of the suite did not have.
fn new_categories(small: &Scene, small_view: &Camera) -> Vec<Case> {
    let mut v = Vec::new();
    // Objects at offsets of 1e4-1e6 times their size.
    for (size, offset) in [
        (1.0, DVec3::new(2.5e4, 1.0e3, -1.5e4)),
        (0.3, DVec3::new(-3e5, 2e5, 1e5)),
    ] {
        let view = |o: DVec3| {
            let eye = o + DVec3::new(0.9, 0.7, 1.1) * size;
            Camera::new(eye, o, DVec3::Y, Projection::Pinhole { fov_deg: 50.0 }).unwrap()
        };
        v.push(Case::new(
            format!(
                "sheet {size} wide at {:.0e} times its size",
                offset.length() / size
            ),
            sheet(24, size, offset),
            view(offset),
        ));
    }
    v.push(Case::new(
        "builtin:small at 1e6 times its size",
        transformed(small, "far", |p| p + DVec3::new(2e7, 0.0, -1e7)),
        camera_mapped(small_view, 1.0, |p| p + DVec3::new(2e7, 0.0, -1e7)),
    ));
    // A small object on a ground 1e6-1e8 times larger, seen from very close.
    v.push(Case::new(
        "1e-3 sphere on a 5e4 ground, from 2e-3",
        on_ground(1e-3, 5e4, &[]),
        cam("eye=0.0016,0.0011,0.0013;target=0,0.0009,0;fov=60"),
    ));
    v.push(Case::new(
        "1e-2 sphere on a 1e5 ground, eye 5e-4 above it",
        on_ground(1e-2, 1e5, &[]),
        cam("eye=0.02,0.0005,0.03;target=0,0.006,0;fov=70"),
    ));
    // Axis-aligned orthographic rays through shared diagonals and vertices: at 32 x 32 (see `size_of`)
    // the pixel centres lie exactly on a 1/4 grid, in f32 as in f64.
    let grid = quad_grid(8);
    v.push(
        Case::new(
            "ortho onto a quad grid, rays on diagonals and vertices",
            grid.clone(),
            cam("ortho;eye=4.125,4.125,5;target=4.125,4.125,0;height=8"),
        )
        .exact_ties(),
    );
    v.push(
        Case::new(
            "ortho onto the quad grid from below",
            grid,
            cam("ortho;eye=4.125,4.125,-5;target=4.125,4.125,0;height=8"),
        )
        .exact_ties(),
    );
    // Two triangles on an edge whose edge function at the centre pixel's ray is `2^-24`, with both of its
    // products rounding to the same f32: only an exact sign puts the ray in the right one.
    v.push(
        Case::new(
            "ortho onto an edge whose products round to the same f32",
            rounded_tie(),
            cam("ortho;eye=-0.125,0.125,5;target=-0.125,0.125,0;height=8"),
        )
        .exact_ties(),
    );
    // Grazing rays along huge triangles: the eye just above a 1e5 ground, looking at the horizon.
    v.push(Case::new(
        "grazing along a 1e5 ground",
        on_ground(0.5, 1e5, &[([3.0, 0.0, -20.0], [5.0, 2.0, -18.0])]),
        cam("eye=0,0.01,10;target=0,0.0099,-100;fov=40"),
    ));
    // Scale factors that are not powers of two, tiny and huge.
    for s in [3.7e-9, 7.3e8] {
        v.push(Case::new(
            format!("builtin:small x {s:e}"),
            transformed(small, "scaled", |p| p * s),
            camera_mapped(small_view, s, |p| p * s),
        ));
    }
    v
}

fn cases() -> Vec<Case> {
    let boxes = boxes();
    let small = builtin::scene("small").unwrap().0;
    let small_view = cam("eye=24,19,30;target=-1.2,0,-2.4;fov=40");
    let mut v = vec![
        // Zero direction components: pinhole views straight down each axis (centre row and column exactly
        // zero), and orthographic views along the axes (two components zero for every ray).
        Case::new(
            "pinhole along -z",
            boxes.clone(),
            cam("eye=0,0,6;target=0,0,0;fov=40"),
        ),
        Case::new(
            "pinhole along +x",
            boxes.clone(),
            cam("eye=-6,0,0;target=0,0,0;fov=40"),
        ),
        Case::new(
            "pinhole along -y",
            boxes.clone(),
            cam("eye=0,6,0;target=0,0,0;up=0,0,-1;fov=40"),
        ),
        Case::new(
            "ortho along -z",
            boxes.clone(),
            cam("ortho;eye=0,0,6;target=0,0,0;height=4"),
        )
        .exact_ties(),
        Case::new(
            "ortho along +x",
            boxes.clone(),
            cam("ortho;eye=-6,0,0;target=0,0,0;height=4"),
        ),
        Case::new(
            "ortho along +y",
            boxes.clone(),
            cam("ortho;eye=0,-6,0;target=0,0,0;up=0,0,1;height=4"),
        ),
        // Grazing: the pixel grid puts ray origins exactly on the faces x, y = 0.5 (height 31/8 over 31 rows
        // and 41 columns: pitch 1/8, centres on multiples of 1/8) so rays run inside the side faces and along
        // their edges.
        Case::new(
            "ortho grazing faces and edges",
            boxes.clone(),
            cam("ortho;eye=0,0,6;target=0,0,0;height=3.875"),
        ),
        // Pinhole with the eye in the plane of the cube's top face (y = 0.5): the centre row grazes it.
        Case::new(
            "pinhole grazing the top face",
            boxes.clone(),
            cam("eye=0.25,0.5,6;target=0.25,0.5,0;fov=40"),
        ),
        // The reference scene of the scaling cases.
        Case::new("builtin:small", small.clone(), small_view),
    ];
    let base = v.len() - 1;
    // Powers of two: every f32 operation of the kernel scales exactly, so the ids must not change.
    for k in [-40, -20, -8, 8, 20, 30] {
        let s = 2f64.powi(k);
        v.push(
            Case::new(
                format!("builtin:small x 2^{k}"),
                transformed(&small, "scaled", |p| p * s),
                camera_mapped(&small_view, s, |p| p * s),
            )
            .same_ids_as(base),
        );
    }
    for s in [0.1, 3.0, 1000.7] {
        v.push(Case::new(
            format!("builtin:small x {s}"),
            transformed(&small, "scaled", |p| p * s),
            camera_mapped(&small_view, s, |p| p * s),
        ));
    }
    let far = DVec3::new(1e5, -2e5, 3e5);
    v.push(Case::new(
        "builtin:small at (1e5, -2e5, 3e5)",
        transformed(&small, "far", |p| p + far),
        camera_mapped(&small_view, 1.0, |p| p + far),
    ));
    v.push(Case::new(
        "stiff: 1e-3 sphere on 1e4 plane",
        stiff(),
        cam("eye=0.004,0.003,0.005;target=0,0.001,0;fov=50"),
    ));
    v.push(Case::new(
        "stiff: plane to the horizon",
        stiff(),
        cam("eye=0.003,0.0005,0.004;target=0,0.0008,0;fov=70"),
    ));
    // Height 31/8 over 31 rows: pixel centres on the 1/8 grid, exact in f32, many exactly on fan edges;
    // one, the disc's centre (3, 0.5), on the vertex its 2048 triangles share, where the kernel's f32
    // distances to the vertex differ by triangle and the nearest is another of them than the reference's.
    v.push(
        Case::new(
            "slivers (fan and disc of 2048)",
            slivers(2048, true),
            cam("ortho;eye=1.75,0.5,3;target=1.75,0.5,0;height=3.875"),
        )
        .ties(Ties::AtMost(1)),
    );
    // The suite's first sliver case, vertices as f64 computes them: 7 pixel centres lie within 1e-16 of a
    // shared edge (2 on a fan edge in real arithmetic, 5 on disc edges that f64's sin and cos tilt by one
    // ulp of 0.5 while the kernel's f32 vertices do not), below what the kernel can resolve. Each must be a
    // tie; they are 0.55% of the pixels, so the 0.1% bound is not asked of this case.
    v.push(
        Case::new(
            "slivers (fan and disc of 2000, f64 vertices)",
            slivers(2000, false),
            cam("ortho;eye=1.75,0.5,3;target=1.75,0.5,0;height=2.8"),
        )
        .ties(Ties::AtMost(7)),
    );
    // Measured 9.8e-6 relative depth: auto leaves plane distance out here, and the barycentric sum over
    // a triangle 2000 times longer than wide loses more than over a fat one (1.5e-7 with plane distance).
    v.push(
        Case::new(
            "slivers, pinhole, oblique",
            slivers(2000, true),
            cam("eye=2.5,-1.5,2;target=1.75,0.5,0;fov=50"),
        )
        .depth_rel(5e-5),
    );
    let (degenerate, _) = degenerate();
    v.push(Case::new(
        "degenerate and needles",
        degenerate,
        cam("eye=0.1,0.05,4;target=0,0,0;fov=45"),
    ));
    v.push(
        Case::new(
            "camera inside a closed sphere",
            sphere(4),
            cam("eye=0.1,-0.2,0.3;target=1,0.5,-1;fov=100"),
        )
        .all_hit(),
    );
    v.push(Case::new(
        "camera inside the boxes' bounds",
        boxes.clone(),
        cam("eye=0,0,0.8;target=0.3,0.2,-3;fov=90"),
    ));
    v.push(Case::new(
        "camera inside builtin:small, low",
        small.clone(),
        cam("eye=2,3,5;target=-10,0,-12;fov=80"),
    ));
    v.extend(new_categories(&small, &small_view));
    v
}

/// Renders `case` on `backend` with `lowering` and `robust`.
fn render_with(
    case: &Case,
    backend: Backend,
    lowering: Approach,
    robust: RobustChoice,
) -> RenderOutcome {
    let cfg = RenderConfig {
        builder: Some(BUILDER),
        stack: StackSize::Auto,
        lowering: Some(lowering),
        camera: Some(case.camera),
        reference: true,
        robustness: robust,
        ..RenderConfig::new("", backend, size_of(case).0, size_of(case).1)
    };
    pipeline::render_scene(&cfg, &case.scene, &mut |_| {})
        .unwrap_or_else(|e| panic!("{}: {backend:?}: {e:#}", case.name))
}

/// The f64 reference of a case.
fn reference(case: &Case) -> Frame {
    let bvh = lalo_raytrace::bvh::build(&case.scene, &BUILDER).unwrap();
    let (w, h) = size_of(case);
    lalo_raytrace::reference::render(&case.scene, Accel::Bvh(&bvh), &case.camera, w, h).unwrap()
}

/// The image size of a case: 32 x 32 where ties must be exact (pixel centres then exact in f32 and
/// f64 alike), else `W` x `H`.
fn size_of(case: &Case) -> (u32, u32) {
    if case.ties == Ties::Exact {
        (32, 32)
    } else {
        (W, H)
    }
}

/// A triangle id or `miss`, for messages.
fn id_name(id: u32) -> String {
    if id == MISS {
        "miss".into()
    } else {
        format!("triangle {id}")
    }
}

/// What the comparison of a render with the reference found.
struct Verdict {
    mismatch: usize,
    /// Mismatches on what two triangles share ([`shared_edge_tie`]).
    excused: usize,
    /// Mismatches where the nearer answer's hit point is on its triangle's edge (within [`GRAZE_REL`]).
    grazes: usize,
    holes: usize,
    depth_off: usize,
    worst_depth: f64,
    failures: Vec<String>,
}

/// Checks `out` against `reference` by the suite's rules (see the module documentation).
fn judge(case: &Case, reference: &Frame, out: &RenderOutcome) -> Verdict {
    let n = out.ids.len();
    let (mut mismatch, mut excused, mut holes, mut depth_off) = (0, 0, 0, 0);
    let mut worst_depth = 0.0f64;
    let mut not_ties = Vec::new();
    let mut grazes = 0;
    for i in 0..n {
        let (r, k) = (reference.ids[i], out.ids[i]);
        if r == k {
            if r != MISS {
                let rel = (out.depth[i] - reference.depth[i]).abs() / reference.depth[i];
                worst_depth = worst_depth.max(rel);
                depth_off += usize::from(rel > case.depth_rel);
            }
            continue;
        }
        mismatch += 1;
        holes += usize::from(r != MISS && k == MISS);
        let (w, h) = size_of(case);
        let (x, y) = (i as u32 % w, i as u32 / w);
        let ray = case.camera.ray(x, y, w, h);
        // A graze: the nearer answer's hit point is on its triangle's edge, and the other answer is a miss
        // or a point of its own triangle clearly behind (what the ray meets once past that edge).
        let (kt, rt) = ((k, out.depth[i]), (r, reference.depth[i]));
        let (near, far) = if kt.1 < rt.1 { (kt, rt) } else { (rt, kt) };
        let graze = edge_distance(&case.scene, ray, near.0, near.1) <= GRAZE_REL
            && (far.0 == MISS
                || far.1 > near.1 * (1.0 + case.depth_rel)
                    && triangle_distance(&case.scene, ray, far.0, far.1) <= EDGE_REL);
        // A tie on what two triangles share, at the same distance.
        let same_point = (kt.1 - rt.1).abs() <= case.depth_rel * rt.1;
        if r != MISS && k != MISS && same_point && shared_edge_tie(&case.scene, ray, r, k, rt.1) {
            excused += 1;
        } else if graze {
            grazes += 1;
        } else {
            let edge = |id: u32, t: f64| {
                if id == MISS {
                    String::new()
                } else {
                    format!(
                        " ({:.1e} from an edge)",
                        edge_distance(&case.scene, ray, id, t)
                    )
                }
            };
            not_ties.push(format!(
                "({x}, {y}): {} at {:e}{}, reference {} at {:e}{}",
                id_name(k),
                out.depth[i],
                edge(k, out.depth[i]),
                id_name(r),
                reference.depth[i],
                edge(r, reference.depth[i])
            ));
        }
    }
    let mut failures = Vec::new();
    let tri = case.scene.triangles.len() as u32;
    if !out.ids.iter().all(|&i| i == MISS || i < tri) {
        failures.push("an id out of range".into());
    }
    if !out
        .ids
        .iter()
        .zip(&out.depth)
        .all(|(&i, &t)| (i == MISS) == (t == f64::INFINITY) && t >= 0.0)
    {
        failures.push("a hit without a finite distance".into());
    }
    match case.ties {
        Ties::AtMost(most) if excused + grazes > most => failures.push(format!(
            "{excused} ties on shared edges and {grazes} grazes, more than the {most} measured"
        )),
        Ties::AtMost(_) => {}
        _ if mismatch * 1000 > n => {
            failures.push(format!("{mismatch} of {n} ids differ (more than 0.1%)"))
        }
        _ => {}
    }
    if !not_ties.is_empty() {
        failures.push(format!(
            "{} ids differ that are no tie: {}",
            not_ties.len(),
            not_ties.join("; ")
        ));
    }
    if holes > 0 {
        failures.push(format!("{holes} holes"));
    }
    if case.ties == Ties::Exact && mismatch > 0 {
        failures.push(format!(
            "{mismatch} ids differ where the answer is exact ({excused} ties, {grazes} grazes)"
        ));
    }
    if depth_off > 0 {
        failures.push(format!(
            "{depth_off} depths off by more than {:e} relative (worst {worst_depth:.2e})",
            case.depth_rel
        ));
    }
    let hits = out.ids.iter().filter(|&&i| i != MISS).count();
    if case.all_hit && hits != n {
        failures.push(format!("{} of {n} pixels see through", n - hits));
    }
    if out.report.overflow_pixels != 0 {
        failures.push("overflow with --stack auto".into());
    }
    Verdict {
        mismatch,
        excused,
        grazes,
        holes,
        depth_off,
        worst_depth,
        failures,
    }
}

#[test]
fn stiff_and_extreme_cases_match_the_f64_reference() {
    let gpu = common::gpu("the CPU targets");
    let cases = cases();
    let mut backends = vec![
        Backend::Kernel(&lalo_targets::INTERP),
        Backend::Kernel(&lalo_targets::NATIVE),
        Backend::Kernel(&lalo_targets::SIMT),
    ];
    if gpu {
        backends.extend([
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ]);
    }
    let mut table = vec![
        "| case | backend | hits | mismatch | fraction | ties | grazes | holes | worst depth | auto included |\n\
         |---|---|---|---|---|---|---|---|---|---|"
            .to_string(),
    ];
    let mut ids: Vec<Vec<Vec<u32>>> = Vec::new();
    let mut failures = Vec::new();
    for case in &cases {
        let reference = reference(case);
        // The reference's traversal must agree with testing every triangle, or it is no reference.
        if case.scene.triangles.len() <= 5000 {
            let (w, h) = size_of(case);
            let brute = lalo_raytrace::reference::render(
                &case.scene,
                Accel::BruteForce,
                &case.camera,
                w,
                h,
            )
            .unwrap();
            let differ = brute
                .ids
                .iter()
                .zip(&reference.ids)
                .filter(|(a, b)| a != b)
                .count();
            if differ > 0 {
                failures.push(format!(
                    "{}: the reference's BVH traversal and brute force differ on {differ} pixels",
                    case.name
                ));
            }
        }
        let mut per_backend = Vec::new();
        for &backend in &backends {
            let out = render_with(case, backend, Approach::VectorLocals, RobustChoice::Auto);
            let v = judge(case, &reference, &out);
            let included: Vec<&str> = out
                .report
                .robust
                .iter()
                .filter(|(_, s)| **s == "included")
                .map(|(f, _)| *f)
                .collect();
            table.push(format!(
                "| {} | {} | {} | {} | {:.4}% | {} | {} | {} | {:.1e} | {} |",
                case.name,
                backend.name(),
                out.ids.iter().filter(|&&i| i != MISS).count(),
                v.mismatch,
                100.0 * v.mismatch as f64 / out.ids.len() as f64,
                v.excused,
                v.grazes,
                v.holes,
                v.worst_depth,
                included.join(" ")
            ));
            for f in v.failures {
                failures.push(format!("{} on {}: {f}", case.name, backend.name()));
            }
            if let Some(j) = case.same_ids_as {
                let want: &Vec<u32> = &ids[j][per_backend.len()];
                if !(hit_checksum(&out.ids) == hit_checksum(want) && &out.ids == want) {
                    failures.push(format!(
                        "{} on {}: {} ids differ from `{}`",
                        case.name,
                        backend.name(),
                        out.ids.iter().zip(want).filter(|(a, b)| a != b).count(),
                        cases[j].name
                    ));
                }
            }
            per_backend.push(out.ids);
        }
        ids.push(per_backend);
    }
    eprintln!("{}", table.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A few hard cases under every lowering on both GPU backends (and in the interpreter without a GPU).
#[test]
fn a_subset_holds_under_every_lowering_and_backend() {
    let gpu = common::gpu("the CPU targets");
    let backends: Vec<Backend> = if gpu {
        vec![
            Backend::Kernel(&lalo_targets::WGSL),
            Backend::Kernel(&lalo_targets::SPV),
        ]
    } else {
        vec![Backend::Kernel(&lalo_targets::INTERP)]
    };
    let all = cases();
    let subset: Vec<&Case> = all
        .iter()
        .filter(|c| {
            c.name == "ortho along -z"
                || c.name.starts_with("1e-3 sphere on a 5e4 ground")
                || c.name.starts_with("sheet 0.3 wide")
        })
        .collect();
    assert_eq!(subset.len(), 3);
    let mut failures = Vec::new();
    for case in subset {
        let reference = reference(case);
        for lowering in Approach::ALL {
            for &backend in &backends {
                let out = render_with(case, backend, lowering, RobustChoice::Auto);
                for f in judge(case, &reference, &out).failures {
                    failures.push(format!(
                        "{} / {lowering} / {}: {f}",
                        case.name,
                        backend.name()
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The suite can fail: each new feature, left out of `auto`'s choice, breaks a case that needs it.
#[test]
fn the_suite_fails_with_the_features_off() {
    let gpu = common::gpu("the CPU targets");
    // Natively too: the features' code is the same IR, but each executor compiles it its own way.
    let backends = [
        if gpu {
            Backend::Kernel(&lalo_targets::WGSL)
        } else {
            Backend::Kernel(&lalo_targets::INTERP)
        },
        Backend::Kernel(&lalo_targets::NATIVE),
    ];
    let all = cases();
    let find = |prefix: &str| all.iter().find(|c| c.name.starts_with(prefix)).unwrap();
    for (prefix, feature) in [
        ("sheet 0.3 wide", Feature::Rebase),
        ("1e-3 sphere on a 5e4 ground", Feature::PlaneDistance),
        ("ortho onto an edge whose products", Feature::ExactEdges),
    ] {
        let case = find(prefix);
        let reference = reference(case);
        for backend in backends {
            let what = format!("{} on {}", case.name, backend.name());
            let auto = render_with(case, backend, Approach::VectorLocals, RobustChoice::Auto);
            assert_eq!(
                auto.report.robust[feature.name()],
                "included",
                "{what}: auto should include {}",
                feature.name()
            );
            let v = judge(case, &reference, &auto);
            assert!(v.failures.is_empty(), "{what}: {:?}", v.failures);
            let (w, h) = size_of(case);
            let (chosen, _) =
                lalo_raytrace::robust::resolve(RobustChoice::Auto, &case.scene, &case.camera, w, h);
            let off = RobustChoice::Set(chosen.with(feature, false));
            let out = render_with(case, backend, Approach::VectorLocals, off);
            let v = judge(case, &reference, &out);
            eprintln!(
                "{what} without {}: {} mismatches, {} holes, {} depths off: {:?}",
                feature.name(),
                v.mismatch,
                v.holes,
                v.depth_off,
                v.failures
            );
            assert!(
                !v.failures.is_empty(),
                "{what}: the suite should fail without {}",
                feature.name()
            );
        }
    }
}

/// A mesh far from the origin keeps every triangle that is not degenerate in f64.
#[test]
fn a_far_mesh_keeps_every_triangle() {
    let counts: Vec<usize> = [0.0, 1e5, 1e7]
        .map(|o| {
            sheet(200, 0.15, DVec3::new(o, -0.5 * o, 0.25 * o))
                .triangles
                .len()
        })
        .to_vec();
    assert_eq!(counts, vec![80_000; 3]);
    // A PLY file of doubles keeps them too.
    let s = sheet(20, 0.15, DVec3::splat(1e7));
    let mut text = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        s.positions.len(),
        s.triangles.len()
    );
    for p in &s.positions {
        text += &format!("{:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for t in &s.triangles {
        text += &format!("3 {} {} {}\n", t[0], t[1], t[2]);
    }
    let dir = std::env::temp_dir().join(format!("lalo-far-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("far.ply");
    std::fs::write(&path, text).unwrap();
    let (loaded, report) = Scene::load_file(&path).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(loaded.triangles.len(), s.triangles.len());
    assert_eq!(report.dropped(), 0);
    assert_eq!(loaded.positions, s.positions);
}

/// A load that would drop more than the stated fraction is refused unless allowed.
#[test]
fn a_load_that_drops_too_much_is_refused() {
    // 2 of 3 triangles collapse to a point.
    let p = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [5.0, 5.0, 5.0],
    ];
    let t = vec![[0, 1, 2], [3, 3, 1], [3, 3, 2]];
    let e = Scene::from_mesh("m", p.clone(), t.clone()).unwrap_err();
    assert!(e.to_string().contains("2 of 3 triangles"), "{e}");
    let (scene, report) = Scene::from_mesh_with(
        "m",
        p,
        t,
        &LoadOptions {
            max_dropped_fraction: 1.0,
        },
    )
    .unwrap();
    assert_eq!((scene.triangles.len(), scene.dropped_triangles), (1, 2));
    assert!(report
        .warning()
        .unwrap()
        .contains("2 of 3 triangles dropped"));
}

#[test]
fn overflowing_pixels_are_counted_and_marked_magenta() {
    let scene = builtin::scene("small").unwrap().0;
    let cfg = RenderConfig {
        stack: StackSize::Fixed(2),
        lowering: Some(Approach::GlobalStack(Layout::ThreadMajor)),
        camera: Some(cam("eye=24,19,30;target=-1.2,0,-2.4;fov=40")),
        ..RenderConfig::new("", Backend::Kernel(&lalo_targets::INTERP), W, H)
    };
    let out = pipeline::render_scene(&cfg, &scene, &mut |_| {}).unwrap();
    let marked = out
        .rgba
        .chunks_exact(4)
        .filter(|px| *px == lalo_raytrace::kernel::OVERFLOW_RGBA.to_le_bytes())
        .count();
    assert!(out.report.overflow_pixels > 0);
    assert_eq!(marked, out.report.overflow_pixels);
    assert_eq!(out.overflow.iter().filter(|&&o| o).count(), marked);
    assert_eq!(out.report.stack_size, Some(2));
    let auto = RenderConfig {
        stack: StackSize::Auto,
        ..cfg
    };
    let out = pipeline::render_scene(&auto, &scene, &mut |_| {}).unwrap();
    assert_eq!(out.report.overflow_pixels, 0);
}

/// Pixel centres are odd multiples of a half-pixel step from the image centre, each one rounded product:
/// centres that are representable are exact, and mirrored pixels get mirrored rays (the grazing and
/// pinhole cases above rely on both, in f64 here and in the kernel's f32).
#[test]
fn pixel_centres_are_exact_and_symmetric() {
    let ortho = cam("ortho;eye=0,0,6;target=0,0,0;height=3.875");
    for x in 0..W {
        let o = ortho.ray(x, 0, W, H).origin;
        assert_eq!(
            o.x,
            (2.0 * f64::from(x) + 1.0 - f64::from(W)) / 16.0,
            "column {x}"
        );
    }
    let pin = cam("eye=0,0,6;target=0,0,0;fov=40");
    // Pixels (20 - k, 15 - k) lie on the image's diagonal x = y (in half-steps: i = j = -2k).
    for k in 1..=15 {
        let d = pin.ray(20 - k, 15 + k, W, H).dir;
        assert_eq!(d.x, d.y, "k = {k}");
        let e = pin.ray(20 + k, 15 + k, W, H).dir;
        assert_eq!(e.x, -d.x, "k = {k}");
    }
}
