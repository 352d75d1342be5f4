//! The BVH traversal kernel `raytrace`, written with lalo's IR builder, and its host-side packing and decoding.
//!
//! One invocation per pixel of a 2D grid (`global_id = (x, y)`, `y = 0` the top row) computes the camera ray
//! of [`crate::camera`] in f32, walks the BVH of [`crate::bvh`] with a `vec<u32, N>` stack and writes the
//! closest hit with the semantics of [`crate::reference`]: the least `(t, scene triangle id)`, a headlight
//! shade `|n . d|` and its RGBA8 colour.
//!
//! # Interface
//!
//! | kind | name | type | meaning |
//! |---|---|---|---|
//! | input | `nodes` | `u32` | [`Bvh::node_words`] |
//! | input | `triangles` | `f32` | [`Bvh::triangle_words`] |
//! | input | `triangle_ids` | `u32` | [`Bvh::triangle_ids`], slot to scene triangle id |
//! | input | `escapes` | `u32` | [`Bvh::escapes`] (`stackless` only) |
//! | param | `eye_x`, `eye_y`, `eye_z` | `f32` | the eye |
//! | param | `forward_x`, ... | `f32` | the unit view direction |
//! | param | `right_x`, ... | `f32` | half a pixel's step along image right ([`Camera::half_steps`]) |
//! | param | `up_x`, ... | `f32` | half a pixel's step along image up |
//! | param | `ortho` | `u32` | 1 for an orthographic camera, 0 for a pinhole |
//! | input | `rays` | `f32` | instead of the camera parameters ([`RaySource::Buffer`]): [`RAY_WORDS`] per invocation |
//! | output | `id` | `u32` | scene triangle id, `u32::MAX` for a miss |
//! | output | `t` | `f32` | hit distance along the direction, `+inf` for a miss (a buffer ray's `tmax`) |
//! | output | `rgba` | `u32` | packed RGBA8 (R in the low byte); [`OVERFLOW_RGBA`] where the stack overflowed |
//! | output | `overflow` | `u32` | 1 if a push found the stack full |
//! | output | `visits` | `u32` | nodes visited: internal nodes whose children were tested, leaves whose triangles were (instrumented kernel only) |
//! | output | `triangle_tests` | `u32` | triangles tested (instrumented kernel only) |
//! | output | `restarts` | `u32` | restarts from the root (`short-stack`; else 0; instrumented kernel only) |
//!
//! The counters are compiled in only with [`KernelConfig::counters`] (the instrumented kernel); the timed
//! kernel carries `()` in their place and has the first four outputs only (`counters.rs`).
//!
//! The ray is [`Camera::ray_with`] in f32; why it is exact and symmetric is in
//! `docs/robustness.md#the-camera-ray`. Built for [`RaySource::Buffer`], the kernel declares no camera
//! parameters and reads invocation `(x, y)`'s ray from `rays` at `y * width + x` (after the other inputs): an
//! origin, a direction and `tmax`, the closest hit so far before the walk starts. With [`Query::Any`] the
//! walk ends after the first leaf that holds a hit (`crate::rays` makes such rays).
//!
//! # Traversal
//!
//! The loop state is a `Walk` (`traverse.rs`): the node to visit, the stack pointer, the stack, the closest hit
//! so far (distance, scene id, triangle slot) and the overflow flag. At an internal node both
//! children are tested against `best_t * CULL_PAD`; with both hit the farther is pushed (the right one on
//! equal entry distances) and the walk continues with the nearer. A node taken from the stack is tested
//! again against the current closest hit and skipped if it is now too far, as the reference skips by its
//! stored entry distance; the stack keeps node indices only. The loop ends when nothing is left to visit.
//!
//! A push onto a full stack is skipped and sets `overflow`, and such a pixel is coloured
//! [`OVERFLOW_RGBA`]; every stack access is in range by construction
//! (`docs/robustness.md#stack-accesses-in-range-by-construction`).
//!
//! # Other traversals ([`Traversal`], `traverse.rs`)
//!
//! - `short-stack`: the stack is a ring of `N >= 1` entries (index `top` modulo `N`, a dynamic index like
//!   the stack's); a push onto a full ring overwrites the oldest entry. A restart trail (Laine 2010, one bit
//!   per level) records at each level whether the walk is in the last child it has to visit there; when the
//!   ring runs dry with work left, the walk restarts at the root and the trail steers it back. Nothing is
//!   ever lost, so every `N` finds the full stack's closest hit; a smaller `N` costs restarts.
//! - `stackless`: each node's escape (the next node in depth-first order outside its subtree) is an input;
//!   the walk tests the node's own box, enters it (a leaf's triangles, or the left child) when hit and
//!   takes the escape otherwise. No local array, a fixed left-first order.
//!
//! # Robustness (each can be turned off in [`KernelConfig`])
//!
//! - Safe inverse: a direction component below [`MIN_DIR`] in magnitude becomes `±MIN_DIR` before `1 / d`.
//! - Ize 2013: every box's far distance is multiplied by [`IZE_PAD`].
//! - Watertight ray/triangle test (Woop, Benthin, Wald 2013), else Möller-Trumbore.
//! - Exact edge signs (`exact_edges`): an edge function that rounds to 0 gets the sign of its exact value.
//! - Plane distance (`plane_distance`): `t` and the edge functions from each triangle's plane and edge
//!   moments ([`PLANE_WORDS`] per slot), computed by the host in f64.
//!
//! Rebasing (`rebase`) changes the inputs, not the code: see [`view_inputs`]. Why each measure is right is
//! `docs/robustness.md`.
//!
//! # Layout
//!
//! `mod.rs` builds the kernel: its interface, the camera ray and the per-ray set-up, then the walk and the
//! shade. `intersect.rs` has the ray/box and ray/triangle tests, `traverse.rs` the walk and its stack
//! disciplines, `shade.rs` the colour, and `host.rs` what the host configures, packs and decodes.
//! `node_record.rs` is a separate kernel with the seed's stack of whole node records.
//!
//! [`Camera::half_steps`]: crate::Camera::half_steps
//! [`Camera::ray_with`]: crate::Camera::ray_with
//! [`Bvh::node_words`]: crate::bvh::Bvh::node_words
//! [`Bvh::triangle_words`]: crate::bvh::Bvh::triangle_words
//! [`Bvh::triangle_ids`]: crate::bvh::Bvh::triangle_ids
//! [`Bvh::escapes`]: crate::bvh::Bvh::escapes

mod counters;
mod host;
mod intersect;
pub mod node_record;
mod records;
mod shade;
mod traverse;
mod wide_walk;

use anyhow::{ensure, Result};
use lalo_ir::builder::{Buf, Ex, KernelBuilder};
use lalo_ir::{Kernel, MAX_VEC_LEN};

pub use counters::COUNTER_NAMES;
pub use host::PixelCounters;
pub use host::{
    camera_params, camera_params_at, decode, pack_rgba, scene_inputs, traversal_inputs,
    view_inputs, KernelConfig, KernelFrame, Query, RaySource, SceneBuffers, StackElement,
    Traversal, CAMERA_PARAMS, PLANE_WORDS, RAY_WORDS,
};
pub use traverse::MAX_TRAIL_DEPTH;

/// The kernel's name.
pub const KERNEL_NAME: &str = "raytrace";
/// Smallest magnitude a direction component keeps in the slab test: 2^-80, as in the reference.
pub const MIN_DIR: f32 = crate::reference::MIN_DIR as f32;
/// `1 + 2 gamma(3)` with f32's unit roundoff 2^-24, rounded up to the next f32 (`1 + 4 * 2^-23`).
pub const IZE_PAD: f32 = 1.000_000_5;
/// Boxes entered beyond `closest * CULL_PAD` are culled. f32 rounding in the slab and triangle tests can
/// put a box's entry some ulps past a hit inside it; 2^-12 relative is far above that and costs nothing.
pub const CULL_PAD: f32 = 1.0 + 1.0 / 4096.0;
/// Marks "nothing to visit" in the node slot of the loop state.
const NO_NODE: u32 = u32::MAX;
/// The packed colour of a pixel whose traversal overflowed the stack (opaque magenta).
pub const OVERFLOW_RGBA: u32 = pack_rgba([255, 0, 255, 255]);

/// Builds the `raytrace` kernel for `cfg` (see the module documentation for its interface).
pub fn traversal_kernel(cfg: &KernelConfig) -> Result<Kernel> {
    ensure!(
        cfg.stack <= MAX_VEC_LEN,
        "a traversal stack of {} entries is longer than the longest vector, {MAX_VEC_LEN}",
        cfg.stack
    );
    ensure!(
        cfg.traversal != Traversal::ShortStack || cfg.stack >= 1,
        "a short stack needs at least 1 entry"
    );
    ensure!(
        matches!(cfg.bvh_width, 2 | 4),
        "--bvh-width {}: the kernel walks binary (2) or 4-wide BVHs",
        cfg.bvh_width
    );
    ensure!(
        cfg.bvh_width == 2
            || (cfg.traversal == Traversal::Stack && cfg.stack_element == StackElement::Index),
        "--bvh-width 4 is for --traversal stack with --stack-element index (a wide entry is a child and its \
         entry distance)"
    );
    ensure!(
        cfg.stack_element == StackElement::Index || cfg.traversal == Traversal::Stack,
        "--stack-element {} is for --traversal stack; {} keeps node indices",
        cfg.stack_element,
        cfg.traversal
    );
    let mut b = KernelBuilder::new(KERNEL_NAME, 2);
    let g = Tracer {
        cfg: *cfg,
        nodes: b.input::<u32>("nodes", None),
        tris: b.input::<f32>("triangles", None),
        ids: b.input::<u32>("triangle_ids", None),
        escapes: (cfg.traversal == Traversal::Stackless).then(|| b.input::<u32>("escapes", None)),
        planes: (cfg.plane_distance && cfg.watertight).then(|| b.input::<f32>("planes", None)),
    };
    // Facts the reads rely on (checked when the inputs are bound): every table has a row.
    let node_words = if cfg.bvh_width == 4 {
        crate::wide::WIDE_NODE_WORDS
    } else {
        crate::bvh::NODE_WORDS
    };
    b.require_len(g.nodes, node_words as u32);
    b.require_len(g.tris, crate::bvh::TRIANGLE_WORDS as u32);
    b.require_len(g.ids, 1);
    if let Some(e) = g.escapes {
        b.require_len(e, 1);
    }
    if let Some(p) = g.planes {
        b.require_len(p, PLANE_WORDS as u32);
    }
    let source = match cfg.rays {
        RaySource::Camera => {
            let p: Vec<Ex<f32>> = CAMERA_PARAMS[..12]
                .iter()
                .map(|name| b.param::<f32>(*name))
                .collect();
            Source::Camera(CameraVars {
                eye: [p[0], p[1], p[2]],
                forward: [p[3], p[4], p[5]],
                right: [p[6], p[7], p[8]],
                up: [p[9], p[10], p[11]],
                ortho: b.param::<u32>(CAMERA_PARAMS[12]),
            })
        }
        RaySource::Buffer => Source::Buffer(b.input::<f32>("rays", None)),
    };
    b.output::<u32>("id")
        .output::<f32>("t")
        .output::<u32>("rgba")
        .output::<u32>("overflow");
    if cfg.counters {
        for name in COUNTER_NAMES {
            b.output::<u32>(name);
        }
    }

    let (origin, dir, tmax) = match source {
        Source::Camera(cam) => {
            let (o, d) = camera_ray(&mut b, &cam);
            (o, d, None)
        }
        Source::Buffer(rays) => {
            let (o, d, tmax) = buffer_ray(&mut b, rays);
            (o, d, Some(tmax))
        }
    };
    let mut ray = g.ray_setup(&mut b, origin, dir);
    ray.tmax = tmax;
    let hit = g.trace(&mut b, &ray);
    let rgba = g.shade(&mut b, &ray, hit.best_id, hit.best_slot, hit.overflow);
    let mut parts = vec![
        hit.best_id.id(),
        hit.best_t.id(),
        rgba.id(),
        hit.overflow.id(),
    ];
    if cfg.counters {
        parts.extend(g.counts_of(&mut b, hit.counts).map(|c| c.id()));
    }
    let out = Ex::<()>::from_id(b.raw(lalo_ir::Expr::Tuple(parts)));
    Ok(b.finish(out))
}

/// Three f32 components: a point or direction.
pub(crate) type V3 = [Ex<f32>; 3];

/// Where the kernel's rays come from, as declared.
enum Source {
    /// The camera parameters.
    Camera(CameraVars),
    /// The `rays` input.
    Buffer(Buf<f32>),
}

/// The camera parameters (see the module documentation).
struct CameraVars {
    eye: V3,
    forward: V3,
    right: V3,
    up: V3,
    ortho: Ex<u32>,
}

/// Everything a ray needs in the loop, each bound once by a `let`.
#[derive(Clone, Copy)]
struct RayVars {
    origin: V3,
    dir: V3,
    inv: V3,
    /// The sheared watertight test's set-up (not built for Möller-Trumbore or the plane test).
    sheared: Option<Shear>,
    /// With `plane_distance`: the ray's moment `origin x dir`.
    moment: Option<V3>,
    /// The farthest hit distance of a ray from the `rays` input; camera rays reach +inf.
    tmax: Option<Ex<f32>>,
}

/// The per-ray constants of the sheared watertight test.
#[derive(Clone, Copy)]
struct Shear {
    /// `d[kx] / d[kz]`, `d[ky] / d[kz]`, `1 / d[kz]`.
    shear: V3,
    /// `k == 0` and `k == 1` for k = kx, ky, kz (the permutation as selects).
    perm: [[Ex<bool>; 2]; 3],
}

/// Binds the watertight test's axis permutation and shear for direction `dir`: kz the axis of largest
/// `|d|`, kx and ky the next two, swapped when `d[kz] < 0` so that the winding (and the sign of the edge
/// functions) is kept.
fn shear_setup(b: &mut KernelBuilder, dir: V3) -> Shear {
    let a = dir.map(|d| b.abs(d));
    let a = bind_n(b, "abs_dir", a);
    let x_ge_y = b.ge(a[0], a[1]);
    let x_ge_z = b.ge(a[0], a[2]);
    let y_ge_z = b.ge(a[1], a[2]);
    let kz_is_x = b.and(x_ge_y, x_ge_z);
    let (k0, k1, k2) = (b.lit(0u32), b.lit(1u32), b.lit(2u32));
    let yz = b.select(y_ge_z, k1, k2);
    let kz = b.select(kz_is_x, k0, yz);
    let kz = b.bind("kz", kz);
    let kx = next_axis(b, kz);
    let kx = b.bind("kx", kx);
    let ky = next_axis(b, kx);
    let kz_is = axis_is(b, kz);
    let dkz = pick(b, dir, kz_is);
    let dkz = b.bind("dkz", dkz);
    let flip = b.lt_lit(dkz, 0.0f32);
    let flip = b.bind("flip", flip);
    let kx2 = b.select(flip, ky, kx);
    let ky2 = b.select(flip, kx, ky);
    let [kx, ky] = bind_n(b, "kxy", [kx2, ky2]);
    let kx_is = axis_is(b, kx);
    let ky_is = axis_is(b, ky);
    let dkx = pick(b, dir, kx_is);
    let dky = pick(b, dir, ky_is);
    let one = b.lit(1.0f32);
    let shear = [b.div(dkx, dkz), b.div(dky, dkz), b.div(one, dkz)];
    let shear = bind_n(b, "shear", shear);
    let kz_is = axis_is(b, kz);
    let p = bind_n(
        b,
        "axis",
        [kx_is[0], kx_is[1], ky_is[0], ky_is[1], kz_is[0], kz_is[1]],
    );
    Shear {
        shear,
        perm: [[p[0], p[1]], [p[2], p[3]], [p[4], p[5]]],
    }
}

/// Builds the parts of the traversal kernel from what they all read: the configuration and the input
/// buffers.
struct Tracer {
    cfg: KernelConfig,
    nodes: Buf<u32>,
    tris: Buf<f32>,
    ids: Buf<u32>,
    /// [`Bvh::escapes`](crate::bvh::Bvh::escapes), for the stackless walk only.
    escapes: Option<Buf<u32>>,
    /// The triangles' planes ([`PLANE_WORDS`] per slot), with `plane_distance` only.
    planes: Option<Buf<f32>>,
}

/// `let`-binds each of `values` for the rest of the scope, as `name0`, `name1`, ... (`name` when there is
/// one), and returns the variables.
///
/// The IR is a DAG whose shared nodes are evaluated once per parent, so every value used more than once
/// is bound first; projections of bound variables are then the only shared nodes.
fn bind_n<T, const K: usize>(b: &mut KernelBuilder, name: &str, values: [Ex<T>; K]) -> [Ex<T>; K] {
    let mut i = 0;
    values.map(|v| {
        let var = if K == 1 {
            name.to_string()
        } else {
            format!("{name}{i}")
        };
        i += 1;
        b.bind(&var, v)
    })
}

/// The three components of `v` from component `3 * i`.
fn v3<const K: usize>(v: &[Ex<f32>; K], i: usize) -> V3 {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

pub(crate) fn dot(b: &mut KernelBuilder, x: V3, y: V3) -> Ex<f32> {
    let xx = b.mul(x[0], y[0]);
    let yy = b.mul(x[1], y[1]);
    let zz = b.mul(x[2], y[2]);
    let s = b.add(xx, yy);
    b.add(s, zz)
}

pub(crate) fn sub3(b: &mut KernelBuilder, x: V3, y: V3) -> V3 {
    [0, 1, 2].map(|k| b.sub(x[k], y[k]))
}

pub(crate) fn cross(b: &mut KernelBuilder, x: V3, y: V3) -> V3 {
    let mut c = |i: usize, j: usize| {
        let p = b.mul(x[i], y[j]);
        let q = b.mul(x[j], y[i]);
        b.sub(p, q)
    };
    [c(1, 2), c(2, 0), c(0, 1)]
}

/// `a + s * x` per component.
fn axpy(b: &mut KernelBuilder, a: V3, s: Ex<f32>, x: V3) -> V3 {
    [0, 1, 2].map(|k| {
        let m = b.mul(s, x[k]);
        b.add(a[k], m)
    })
}

/// Component `k` of `v`, with `is` = `[k == 0, k == 1]`.
fn pick(b: &mut KernelBuilder, v: V3, is: [Ex<bool>; 2]) -> Ex<f32> {
    let yz = b.select(is[1], v[1], v[2]);
    b.select(is[0], v[0], yz)
}

/// `x` with the sign bit of `sign` (so -0.0 counts as negative).
fn copysign(b: &mut KernelBuilder, x: Ex<f32>, sign: Ex<f32>) -> Ex<f32> {
    let sbits = b.bitcast::<u32, f32>(sign);
    let xbits = b.bitcast::<u32, f32>(x);
    let s = b.and_lit(sbits, 0x8000_0000u32);
    let mag = b.and_lit(xbits, 0x7fff_ffffu32);
    let r = b.or(s, mag);
    b.bitcast::<f32, u32>(r)
}

/// `k + 1` modulo 3.
fn next_axis(b: &mut KernelBuilder, k: Ex<u32>) -> Ex<u32> {
    let is2 = b.eq_lit(k, 2u32);
    let next = b.add_lit(k, 1u32);
    let zero = b.lit(0u32);
    b.select(is2, zero, next)
}

/// `[k == 0, k == 1]`, the operands of [`pick`].
fn axis_is(b: &mut KernelBuilder, k: Ex<u32>) -> [Ex<bool>; 2] {
    [b.eq_lit(k, 0u32), b.eq_lit(k, 1u32)]
}

/// This invocation's offset from the image centre in half-pixel steps, `[2x + 1 - w, h - 1 - 2y]`: exact
/// integers (the image is below 2^23 pixels on a side), as in [`Camera::ray_with`](crate::Camera::ray_with).
pub(crate) fn half_steps(b: &mut KernelBuilder) -> [Ex<f32>; 2] {
    let two = b.lit(2u32);
    let x = b.global_id_x();
    let y = b.global_id_y();
    let x2 = b.mul(two, x);
    let x2 = b.add_lit(x2, 1u32);
    let y2 = b.mul(two, y);
    let y2 = b.add_lit(y2, 1u32);
    let w = b.grid_width();
    let h = b.grid_height();
    let [x2, y2, w, h] = [x2, y2, w, h].map(|v| b.cast::<f32, u32>(v));
    [b.sub(x2, w), b.sub(h, y2)]
}

/// This invocation's camera ray, bound: `(origin, unit direction)`; exact and symmetric as
/// docs/robustness.md#the-camera-ray says.
fn camera_ray(b: &mut KernelBuilder, cam: &CameraVars) -> (V3, V3) {
    let [sx, sy] = half_steps(b);
    let [sx, sy] = bind_n(b, "screen", [sx, sy]);

    // The pinhole direction (unnormalised) and the orthographic origin.
    let d = axpy(b, cam.forward, sx, cam.right);
    let d = axpy(b, d, sy, cam.up);
    let o = axpy(b, cam.eye, sx, cam.right);
    let o = axpy(b, o, sy, cam.up);
    let pin = bind_n(b, "pin", [d[0], d[1], d[2], o[0], o[1], o[2]]);
    let (d, o) = (v3(&pin, 0), v3(&pin, 1));
    let len2 = dot(b, d, d);
    let len = b.sqrt(len2);
    let len = b.bind("len", len);
    let ortho = b.ne_lit(cam.ortho, 0u32);
    let ortho = b.bind("is_ortho", ortho);
    let ray: [Ex<f32>; 6] = std::array::from_fn(|i| {
        if i < 3 {
            b.select(ortho, o[i], cam.eye[i])
        } else {
            let unit = b.div(d[i - 3], len);
            b.select(ortho, cam.forward[i - 3], unit)
        }
    });
    let ray = bind_n(b, "ray", ray);
    (v3(&ray, 0), v3(&ray, 1))
}

/// This invocation's ray from the `rays` input ([`RAY_WORDS`] per ray, row-major over the grid), bound:
/// `(origin, direction, tmax)`.
fn buffer_ray(b: &mut KernelBuilder, rays: Buf<f32>) -> (V3, V3, Ex<f32>) {
    let x = b.global_id_x();
    let y = b.global_id_y();
    let w = b.grid_width();
    let row = b.mul(y, w);
    let i = b.add(row, x);
    let base = b.mul_lit(i, RAY_WORDS);
    let base = b.bind("ray_base", base);
    let words: [Ex<f32>; 7] = std::array::from_fn(|k| {
        let at = b.add_lit(base, k as u32);
        b.load(rays, at)
    });
    let ray = bind_n(b, "ray", words);
    (v3(&ray, 0), v3(&ray, 1), ray[6])
}

impl Tracer {
    /// Binds what the tests need of the ray beyond origin and direction: the safe inverse and the
    /// watertight test's axis permutation and shear.
    fn ray_setup(&self, b: &mut KernelBuilder, origin: V3, dir: V3) -> RayVars {
        let one = b.lit(1.0f32);
        let inv = dir.map(|d| {
            // docs/robustness.md#safe-inverse
            let d = if self.cfg.robust_inverse {
                let a = b.abs(d);
                let min_dir = b.lit(MIN_DIR);
                let tiny = b.lt(a, min_dir);
                let signed = copysign(b, min_dir, d);
                b.select(tiny, signed, d)
            } else {
                d
            };
            b.div(one, d)
        });
        let inv = bind_n(b, "inv", inv);
        let sheared = (self.cfg.watertight && self.planes.is_none()).then(|| shear_setup(b, dir));
        let moment = self.planes.map(|_| {
            let m = cross(b, origin, dir);
            bind_n(b, "moment", m)
        });
        RayVars {
            origin,
            dir,
            moment,
            inv,
            sheared,
            tmax: None,
        }
    }
}
