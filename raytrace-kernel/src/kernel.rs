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
//! | param | `eye_x`, `eye_y`, `eye_z` | `f32` | the eye |
//! | param | `forward_x`, ... | `f32` | the unit view direction |
//! | param | `right_x`, ... | `f32` | image right, scaled by `tan(fov / 2) * aspect` (pinhole) or `height / 2 * aspect` (ortho) |
//! | param | `up_x`, ... | `f32` | image up, scaled by `tan(fov / 2)` (pinhole) or `height / 2` (ortho) |
//! | param | `ortho` | `u32` | 1 for an orthographic camera, 0 for a pinhole |
//! | output | `id` | `u32` | scene triangle id, `u32::MAX` for a miss |
//! | output | `t` | `f32` | hit distance along the unit direction, `+inf` for a miss |
//! | output | `rgba` | `u32` | packed RGBA8 (R in the low byte); [`OVERFLOW_RGBA`] where the stack overflowed |
//! | output | `overflow` | `u32` | 1 if a push found the stack full |
//!
//! With `(sx, sy)` the pixel's screen position of [`crate::camera`], a pinhole ray starts at the eye with
//! direction `normalize(forward + sx right + sy up)`; an orthographic ray starts at `eye + sx right + sy up`
//! with direction `forward`.
//!
//! # Traversal
//!
//! The loop state is `(node, sp, stack, best_t, best_id, best_slot, overflow)`. At an internal node both
//! children are tested against `best_t * CULL_PAD`; with both hit the farther is pushed (the right one on
//! equal entry distances) and the walk continues with the nearer. A node taken from the stack is tested
//! again against the current closest hit and skipped if it is now too far, as the reference skips by its
//! stored entry distance; the stack keeps node indices only. The loop ends when nothing is left to visit.
//!
//! A push onto a full stack is skipped and sets `overflow`: every `vec_write` sits under `sp < N` and every
//! `vec_index` reads below `sp <= N`, so each access is in range by construction and the bounds policy
//! never applies. A pixel that overflowed may have missed its closest hit; its colour is [`OVERFLOW_RGBA`]
//! so that the image never presents it as right.
//!
//! # Robustness (each can be turned off in [`KernelConfig`])
//!
//! - Safe inverse: a direction component below [`MIN_DIR`] in magnitude becomes `±MIN_DIR` (sign kept) before
//!   `1 / d`, so the slab test never sees `inf` or computes `0 * inf`; a box's far distance of exactly 0 (a
//!   ray lying in one of its planes) counts as +inf, so such a ray still reaches the triangles on that face.
//!   Off: `1 / d` as is.
//! - Ize 2013: the far distance of every box is multiplied by [`IZE_PAD`], `1 + 2 gamma(3)` for f32 rounded
//!   up. Off: no padding.
//! - Watertight ray/triangle test (Woop, Benthin, Wald 2013): per ray the axis of largest `|d|` becomes z,
//!   x and y are swapped when `d.z < 0` to keep the winding, and the vertices are sheared so the ray is the
//!   z axis. The paper recomputes the edge functions in f64 when one of them is exactly 0; a GPU kernel has
//!   no f64 here, so the f32 value is accepted: an edge function of exactly 0 counts as inside (the
//!   boundary belongs to both neighbours), so a ray through a shared edge can hit two triangles, never none,
//!   and the tie goes to the smaller scene id. Off: the Möller-Trumbore test, which can leave cracks.

use anyhow::{bail, ensure, Result};
use lalo_backends::inputs::{BufferData, Inputs};
use lalo_ir::builder::{DynVector, Ex, KernelBuilder};
use lalo_ir::{Kernel, Literal, Scalar, MAX_VEC_LEN};

use crate::bvh::{Bvh, LEAF_FLAG, NODE_WORDS, TRIANGLE_WORDS};
use crate::camera::{Camera, Projection};
use crate::reference::{BACKGROUND, MISS};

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

/// The names of the camera parameters, in declaration order.
pub const CAMERA_PARAMS: [&str; 13] = [
    "eye_x",
    "eye_y",
    "eye_z",
    "forward_x",
    "forward_y",
    "forward_z",
    "right_x",
    "right_y",
    "right_z",
    "up_x",
    "up_y",
    "up_z",
    "ortho",
];

/// Packs RGBA8 bytes into the kernel's `rgba` word (R in the low byte).
pub const fn pack_rgba(c: [u8; 4]) -> u32 {
    u32::from_le_bytes(c)
}

/// How to build the kernel: the stack length and the robustness measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelConfig {
    /// Stack entries (`N` of `vec<u32, N>`); 0 is allowed for a BVH that is a single leaf.
    pub stack: u32,
    /// Replace tiny direction components before inverting (no inf/NaN in the slab test).
    pub robust_inverse: bool,
    /// Pad each box's far distance by `1 + 2 gamma(3)` (Ize 2013).
    pub ize_padding: bool,
    /// Use the watertight ray/triangle test instead of Möller-Trumbore.
    pub watertight: bool,
}

impl KernelConfig {
    /// A robust configuration with a stack of `stack` entries.
    pub fn new(stack: u32) -> KernelConfig {
        KernelConfig {
            stack,
            robust_inverse: true,
            ize_padding: true,
            watertight: true,
        }
    }

    /// A robust configuration whose stack is the exact bound of `bvh` ("--stack auto").
    pub fn for_bvh(bvh: &Bvh) -> KernelConfig {
        KernelConfig::new(bvh.stack_bound())
    }
}

/// Builds the `raytrace` kernel for `cfg` (see the module documentation for its interface).
pub fn traversal_kernel(cfg: &KernelConfig) -> Result<Kernel> {
    ensure!(
        cfg.stack <= MAX_VEC_LEN,
        "a traversal stack of {} entries is longer than the longest vector, {MAX_VEC_LEN}",
        cfg.stack
    );
    let mut b = KernelBuilder::new(KERNEL_NAME, 2);
    let nodes = b.input::<u32>("nodes", None);
    let tris = b.input::<f32>("triangles", None);
    let ids = b.input::<u32>("triangle_ids", None);
    let p: Vec<Ex<f32>> = CAMERA_PARAMS[..12]
        .iter()
        .map(|name| b.param::<f32>(*name))
        .collect();
    let ortho = b.param::<u32>(CAMERA_PARAMS[12]);
    b.output::<u32>("id")
        .output::<f32>("t")
        .output::<u32>("rgba")
        .output::<u32>("overflow");
    let g = Gen {
        cfg: *cfg,
        nodes,
        tris,
        ids,
    };
    let cam = CameraVars {
        eye: [p[0], p[1], p[2]],
        forward: [p[3], p[4], p[5]],
        right: [p[6], p[7], p[8]],
        up: [p[9], p[10], p[11]],
        ortho,
    };
    let body = g.body(&mut b, &cam);
    Ok(b.finish(body))
}

type Buf<T> = lalo_ir::builder::Buf<T>;
type V3 = [Ex<f32>; 3];

/// The loop state: node, stack pointer, stack, best t, best scene id, best slot, overflow.
type State = (u32, u32, DynVector<u32>, f32, u32, u32, u32);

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
    /// Watertight: `d[kx] / d[kz]`, `d[ky] / d[kz]`, `1 / d[kz]`.
    shear: V3,
    /// Watertight: `k == 0` and `k == 1` for k = kx, ky, kz (the permutation as selects).
    perm: [[Ex<bool>; 2]; 3],
}

struct Gen {
    cfg: KernelConfig,
    nodes: Buf<u32>,
    tris: Buf<f32>,
    ids: Buf<u32>,
}

/// `let`-binds each of `values` in turn and continues with the bound variables.
///
/// The IR is a DAG whose shared nodes are evaluated once per parent, so every value used more than once
/// is bound first; projections of bound variables are then the only shared nodes.
fn bind<T: Copy, R, const K: usize>(
    b: &mut KernelBuilder,
    name: &str,
    values: [Ex<T>; K],
    body: impl FnOnce(&mut KernelBuilder, [Ex<T>; K]) -> Ex<R>,
) -> Ex<R> {
    fn go<T: Copy, R, const K: usize, F: FnOnce(&mut KernelBuilder, [Ex<T>; K]) -> Ex<R>>(
        b: &mut KernelBuilder,
        name: &str,
        values: [Ex<T>; K],
        mut bound: Vec<Ex<T>>,
        body: F,
    ) -> Ex<R> {
        match values.get(bound.len()) {
            None => body(b, std::array::from_fn(|i| bound[i])),
            Some(&v) => {
                let var = if K == 1 {
                    name.to_string()
                } else {
                    format!("{name}{}", bound.len())
                };
                b.let_(&var, v, |b, x| {
                    bound.push(x);
                    go(b, name, values, bound, body)
                })
            }
        }
    }
    go(b, name, values, Vec::with_capacity(K), body)
}

fn dot(b: &mut KernelBuilder, x: V3, y: V3) -> Ex<f32> {
    let xx = b.mul(x[0], y[0]);
    let yy = b.mul(x[1], y[1]);
    let zz = b.mul(x[2], y[2]);
    let s = b.add(xx, yy);
    b.add(s, zz)
}

fn sub3(b: &mut KernelBuilder, x: V3, y: V3) -> V3 {
    [0, 1, 2].map(|k| b.sub(x[k], y[k]))
}

fn cross(b: &mut KernelBuilder, x: V3, y: V3) -> V3 {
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
    let m = b.lit(0x8000_0000u32);
    let s = b.and(sbits, m);
    let nm = b.lit(0x7fff_ffffu32);
    let mag = b.and(xbits, nm);
    let r = b.or(s, mag);
    b.bitcast::<f32, u32>(r)
}

/// `k + 1` modulo 3.
fn next_axis(b: &mut KernelBuilder, k: Ex<u32>) -> Ex<u32> {
    let two = b.lit(2u32);
    let is2 = b.eq(k, two);
    let one = b.lit(1u32);
    let next = b.add(k, one);
    let zero = b.lit(0u32);
    b.select(is2, zero, next)
}

/// `[k == 0, k == 1]`, the operands of [`pick`].
fn axis_is(b: &mut KernelBuilder, k: Ex<u32>) -> [Ex<bool>; 2] {
    let (zero, one) = (b.lit(0u32), b.lit(1u32));
    [b.eq(k, zero), b.eq(k, one)]
}

impl Gen {
    /// Word `word` of node `node` (a bound variable or a constant).
    fn node_word(&self, b: &mut KernelBuilder, node: Ex<u32>, word: u32) -> Ex<u32> {
        let stride = b.lit(NODE_WORDS as u32);
        let base = b.mul(node, stride);
        let off = b.lit(word);
        let i = b.add(base, off);
        b.load(self.nodes, i)
    }

    /// The nine coordinates of triangle slot `slot` (a bound variable).
    fn vertices<R>(
        &self,
        b: &mut KernelBuilder,
        slot: Ex<u32>,
        body: impl FnOnce(&mut KernelBuilder, [V3; 3]) -> Ex<R>,
    ) -> Ex<R> {
        let stride = b.lit(TRIANGLE_WORDS as u32);
        let base = b.mul(slot, stride);
        bind(b, "base", [base], |b, [base]| {
            let coords: [Ex<f32>; 9] = std::array::from_fn(|w| {
                let off = b.lit(w as u32);
                let i = b.add(base, off);
                b.load(self.tris, i)
            });
            bind(b, "vtx", coords, |b, c| {
                body(
                    b,
                    [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]]],
                )
            })
        })
    }

    /// The slab test of node `node`'s box (`node` a bound variable or a constant): a `(hit, entry distance)`
    /// tuple, hit when the ray meets the box within `[0, tmax]`. With the safe inverse no operand is inf or
    /// NaN; NaN from an unsafe inverse makes a comparison false.
    fn slab(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        node: Ex<u32>,
        tmax: Ex<f32>,
    ) -> Ex<(bool, f32)> {
        let planes: [Ex<f32>; 6] = std::array::from_fn(|w| {
            let k = w % 3;
            let bits = self.node_word(b, node, w as u32);
            let p = b.bitcast::<f32, u32>(bits);
            let p = b.sub(p, r.origin[k]);
            b.mul(p, r.inv[k])
        });
        bind(b, "slab", planes, |b, t| {
            let near_k: [Ex<f32>; 3] = std::array::from_fn(|k| b.min(t[k], t[k + 3]));
            let far_k: [Ex<f32>; 3] = std::array::from_fn(|k| b.max(t[k], t[k + 3]));
            let near = b.max(near_k[0], near_k[1]);
            let near = b.max(near, near_k[2]);
            // The entry distance is never behind the origin.
            let zero = b.lit(0.0f32);
            let near = b.max(near, zero);
            let far = b.min(far_k[0], far_k[1]);
            let mut far = b.min(far, far_k[2]);
            if self.cfg.robust_inverse {
                // A ray parallel to an axis and lying in one of the box's planes gets `0 * (1 / MIN_DIR)`
                // = 0 there: it would leave the box at t = 0 and miss what lies on that face. A far
                // distance of exactly 0 becomes +inf, which only ever keeps a box that could be culled.
                let zero = b.lit(0.0f32);
                let at_origin = b.eq(far, zero);
                let inf = b.lit(f32::INFINITY);
                far = b.select(at_origin, inf, far);
            }
            if self.cfg.ize_padding {
                let pad = b.lit(IZE_PAD);
                far = b.mul(far, pad);
            }
            bind(b, "near", [near], |b, [near]| {
                let in_box = b.le(near, far);
                let in_range = b.le(near, tmax);
                let hit = b.and(in_box, in_range);
                b.tuple((hit, near))
            })
        })
    }

    /// The ray/triangle test of triangle slot `slot` (a bound variable): a `(hit, t)` tuple, hit for `t` in
    /// `[0, tmax]`.
    fn triangle(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        slot: Ex<u32>,
        tmax: Ex<f32>,
    ) -> Ex<(bool, f32)> {
        self.vertices(b, slot, |b, v| {
            if self.cfg.watertight {
                self.watertight(b, r, v, tmax)
            } else {
                self.moller_trumbore(b, r, v, tmax)
            }
        })
    }

    fn watertight(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        v: [V3; 3],
        tmax: Ex<f32>,
    ) -> Ex<(bool, f32)> {
        // Vertices relative to the origin, permuted to (kx, ky, kz), then sheared: the ray becomes +z.
        let rel = v.map(|p| sub3(b, p, r.origin));
        let rel = [rel[0], rel[1], rel[2]].concat();
        bind(
            b,
            "rel",
            std::array::from_fn::<_, 9, _>(|i| rel[i]),
            |b, rel| {
                let perm: [Ex<f32>; 9] = std::array::from_fn(|i| {
                    let p = [rel[i / 3 * 3], rel[i / 3 * 3 + 1], rel[i / 3 * 3 + 2]];
                    pick(b, p, r.perm[i % 3])
                });
                bind(b, "perm", perm, |b, p| {
                    let sheared: [Ex<f32>; 9] = std::array::from_fn(|i| {
                        let (v, c) = (i / 3, i % 3);
                        let z = p[3 * v + 2];
                        let m = b.mul(r.shear[c], z);
                        if c == 2 {
                            m
                        } else {
                            b.sub(p[3 * v + c], m)
                        }
                    });
                    bind(b, "shear", sheared, |b, s| {
                        self.watertight_edges(b, s, tmax)
                    })
                })
            },
        )
    }

    /// The edge functions, determinant and distance of the watertight test from the sheared vertices
    /// `[ax, ay, az, bx, by, bz, cx, cy, cz]` (z already scaled by `1 / d[kz]`).
    fn watertight_edges(
        &self,
        b: &mut KernelBuilder,
        s: [Ex<f32>; 9],
        tmax: Ex<f32>,
    ) -> Ex<(bool, f32)> {
        let [ax, ay, az, bx, by, bz, cx, cy, cz] = s;
        let edge = |b: &mut KernelBuilder, p: Ex<f32>, q: Ex<f32>, s: Ex<f32>, t: Ex<f32>| {
            let l = b.mul(p, q);
            let m = b.mul(s, t);
            b.sub(l, m)
        };
        let u = edge(b, cx, by, cy, bx);
        let v = edge(b, ax, cy, ay, cx);
        let w = edge(b, bx, ay, by, ax);
        bind(b, "uvw", [u, v, w], |b, [u, v, w]| {
            let zero = b.lit(0.0f32);
            let (un, vn, wn) = (b.lt(u, zero), b.lt(v, zero), b.lt(w, zero));
            let (up, vp, wp) = (b.gt(u, zero), b.gt(v, zero), b.gt(w, zero));
            let any_neg = b.or(un, vn);
            let any_neg = b.or(any_neg, wn);
            let any_pos = b.or(up, vp);
            let any_pos = b.or(any_pos, wp);
            let mixed = b.and(any_neg, any_pos);
            let uv = b.add(u, v);
            let det = b.add(uv, w);
            let tu = b.mul(u, az);
            let tv = b.mul(v, bz);
            let tw = b.mul(w, cz);
            let t_scaled = b.add(tu, tv);
            let t_scaled = b.add(t_scaled, tw);
            bind(b, "det", [det, t_scaled], |b, [det, t_scaled]| {
                let zero = b.lit(0.0f32);
                let det_zero = b.eq(det, zero);
                let det_neg = b.lt(det, zero);
                bind(b, "det_neg", [det_neg], |b, [det_neg]| {
                    let neg_t = b.neg(t_scaled);
                    let t_abs = b.select(det_neg, neg_t, t_scaled);
                    let neg_det = b.neg(det);
                    let det_abs = b.select(det_neg, neg_det, det);
                    let behind = b.lt(t_abs, zero);
                    let limit = b.mul(tmax, det_abs);
                    let beyond = b.gt(t_abs, limit);
                    let miss = b.or(mixed, det_zero);
                    let out = b.or(behind, beyond);
                    let miss = b.or(miss, out);
                    let hit = b.not(miss);
                    let t = b.div(t_scaled, det);
                    bind(b, "t", [t], |b, [t]| {
                        // inf / inf and the like: reject a NaN distance explicitly.
                        let t_ok = b.eq(t, t);
                        let hit = b.and(hit, t_ok);
                        b.tuple((hit, t))
                    })
                })
            })
        })
    }

    fn moller_trumbore(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        v: [V3; 3],
        tmax: Ex<f32>,
    ) -> Ex<(bool, f32)> {
        let e1 = sub3(b, v[1], v[0]);
        let e2 = sub3(b, v[2], v[0]);
        let s = sub3(b, r.origin, v[0]);
        let all = [e1, e2, s].concat();
        bind(
            b,
            "mt",
            std::array::from_fn::<_, 9, _>(|i| all[i]),
            |b, m| {
                let (e1, e2, s) = ([m[0], m[1], m[2]], [m[3], m[4], m[5]], [m[6], m[7], m[8]]);
                let pv = cross(b, r.dir, e2);
                let q = cross(b, s, e1);
                let pq = [pv, q].concat();
                bind(
                    b,
                    "pq",
                    std::array::from_fn::<_, 6, _>(|i| pq[i]),
                    |b, pq| {
                        let (pv, q) = ([pq[0], pq[1], pq[2]], [pq[3], pq[4], pq[5]]);
                        let det = dot(b, e1, pv);
                        bind(b, "det", [det], |b, [det]| {
                            let one = b.lit(1.0f32);
                            let inv_det = b.div(one, det);
                            bind(b, "inv_det", [inv_det], |b, [inv_det]| {
                                let u = dot(b, s, pv);
                                let u = b.mul(u, inv_det);
                                let v = dot(b, r.dir, q);
                                let v = b.mul(v, inv_det);
                                let t = dot(b, e2, q);
                                let t = b.mul(t, inv_det);
                                bind(b, "mt_uvt", [u, v, t], |b, [u, v, t]| {
                                    let (zero, one) = (b.lit(0.0f32), b.lit(1.0f32));
                                    let uv = b.add(u, v);
                                    let mut ok = b.ne(det, zero);
                                    for c in [
                                        b.ge(u, zero),
                                        b.le(u, one),
                                        b.ge(v, zero),
                                        b.le(uv, one),
                                        b.ge(t, zero),
                                        b.le(t, tmax),
                                    ] {
                                        ok = b.and(ok, c);
                                    }
                                    b.tuple((ok, t))
                                })
                            })
                        })
                    },
                )
            },
        )
    }

    /// Binds this invocation's camera ray and continues with `(origin, unit direction)`.
    fn camera_ray<R>(
        &self,
        b: &mut KernelBuilder,
        cam: &CameraVars,
        body: impl FnOnce(&mut KernelBuilder, V3, V3) -> Ex<R>,
    ) -> Ex<R> {
        let x = b.global_id_x();
        let y = b.global_id_y();
        let w = b.grid_width();
        let h = b.grid_height();
        let (x, y) = (b.cast::<f32, u32>(x), b.cast::<f32, u32>(y));
        let (w, h) = (b.cast::<f32, u32>(w), b.cast::<f32, u32>(h));
        let half = b.lit(0.5f32);
        let two = b.lit(2.0f32);
        let one = b.lit(1.0f32);
        // sx = 2 (x + 0.5) / w - 1, sy = 1 - 2 (y + 0.5) / h, as in `Camera::ray_with`.
        let xc = b.add(x, half);
        let xc = b.mul(two, xc);
        let xc = b.div(xc, w);
        let sx = b.sub(xc, one);
        let yc = b.add(y, half);
        let yc = b.mul(two, yc);
        let yc = b.div(yc, h);
        let sy = b.sub(one, yc);
        bind(b, "screen", [sx, sy], |b, [sx, sy]| {
            let d = axpy(b, cam.forward, sx, cam.right);
            let d = axpy(b, d, sy, cam.up);
            let o = axpy(b, cam.eye, sx, cam.right);
            let o = axpy(b, o, sy, cam.up);
            bind(b, "pin", [d[0], d[1], d[2], o[0], o[1], o[2]], |b, p| {
                let d = [p[0], p[1], p[2]];
                let len2 = dot(b, d, d);
                let len = b.sqrt(len2);
                bind(b, "len", [len], |b, [len]| {
                    let zero = b.lit(0u32);
                    let ortho = b.ne(cam.ortho, zero);
                    bind(b, "is_ortho", [ortho], |b, [ortho]| {
                        let ray: [Ex<f32>; 6] = std::array::from_fn(|i| {
                            if i < 3 {
                                b.select(ortho, p[3 + i], cam.eye[i])
                            } else {
                                let unit = b.div(p[i - 3], len);
                                b.select(ortho, cam.forward[i - 3], unit)
                            }
                        });
                        bind(b, "ray", ray, |b, r| {
                            body(b, [r[0], r[1], r[2]], [r[3], r[4], r[5]])
                        })
                    })
                })
            })
        })
    }

    fn body(&self, b: &mut KernelBuilder, cam: &CameraVars) -> Ex<(u32, f32, u32, u32)> {
        self.camera_ray(b, cam, |b, origin, dir| {
            let one = b.lit(1.0f32);
            let inv = dir.map(|d| {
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
            // Watertight set-up: kz the axis of largest |d|, kx and ky the next two, swapped when d[kz] < 0
            // so that the winding (and the sign of the edge functions) is kept.
            let a = dir.map(|d| b.abs(d));
            bind(b, "abs_dir", a, |b, a| {
                let x_ge_y = b.ge(a[0], a[1]);
                let x_ge_z = b.ge(a[0], a[2]);
                let y_ge_z = b.ge(a[1], a[2]);
                let kz_is_x = b.and(x_ge_y, x_ge_z);
                let (k0, k1, k2) = (b.lit(0u32), b.lit(1u32), b.lit(2u32));
                let yz = b.select(y_ge_z, k1, k2);
                let kz = b.select(kz_is_x, k0, yz);
                bind(b, "kz", [kz], |b, [kz]| {
                    let kx = next_axis(b, kz);
                    bind(b, "kx", [kx], |b, [kx]| {
                        let ky = next_axis(b, kx);
                        let kz_is = axis_is(b, kz);
                        let dkz = pick(b, dir, kz_is);
                        bind(b, "dkz", [dkz], |b, [dkz]| {
                            let zero = b.lit(0.0f32);
                            let flip = b.lt(dkz, zero);
                            bind(b, "flip", [flip], |b, [flip]| {
                                let kx2 = b.select(flip, ky, kx);
                                let ky2 = b.select(flip, kx, ky);
                                bind(b, "kxy", [kx2, ky2], |b, [kx, ky]| {
                                    let kx_is = axis_is(b, kx);
                                    let ky_is = axis_is(b, ky);
                                    let dkx = pick(b, dir, kx_is);
                                    let dky = pick(b, dir, ky_is);
                                    let one = b.lit(1.0f32);
                                    let shear = [b.div(dkx, dkz), b.div(dky, dkz), b.div(one, dkz)];
                                    let f = [inv[0], inv[1], inv[2], shear[0], shear[1], shear[2]];
                                    let kz_is = axis_is(b, kz);
                                    let p = [
                                        kx_is[0], kx_is[1], ky_is[0], ky_is[1], kz_is[0], kz_is[1],
                                    ];
                                    bind(b, "inv", f, |b, f| {
                                        bind(b, "axis", p, |b, p| {
                                            let r = RayVars {
                                                origin,
                                                dir,
                                                inv: [f[0], f[1], f[2]],
                                                shear: [f[3], f[4], f[5]],
                                                perm: [[p[0], p[1]], [p[2], p[3]], [p[4], p[5]]],
                                            };
                                            self.trace_and_shade(b, &r)
                                        })
                                    })
                                })
                            })
                        })
                    })
                })
            })
        })
    }

    fn trace_and_shade(&self, b: &mut KernelBuilder, r: &RayVars) -> Ex<(u32, f32, u32, u32)> {
        let root = b.lit(0u32);
        let inf = b.lit(f32::INFINITY);
        let root_test = self.slab(b, r, root, inf);
        let root_hit = b.get::<0, _>(root_test);
        let none = b.lit(NO_NODE);
        let start = b.select(root_hit, root, none);
        let zero = b.lit(0u32);
        let stack = b.vec_fill_n(self.cfg.stack.max(1), zero);
        let miss = b.lit(MISS);
        let init = b.tuple((start, zero, stack, inf, miss, miss, zero));
        let walk = b.while_(
            "walk",
            init,
            |b, s| {
                let node = b.get::<0, _>(s);
                let none = b.lit(NO_NODE);
                b.ne(node, none)
            },
            |b, s| self.step(b, r, s),
        );
        b.let_("hit", walk, |b, fin| {
            let best_t = b.get::<3, _>(fin);
            let best_id = b.get::<4, _>(fin);
            let best_slot = b.get::<5, _>(fin);
            let overflow = b.get::<6, _>(fin);
            let rgba = self.shade(b, r, best_id, best_slot, overflow);
            b.tuple((best_id, best_t, rgba, overflow))
        })
    }

    /// One iteration: visit `node` (test a leaf's triangles, or choose among an internal node's children),
    /// then, if no child was chosen, pop until a node still worth visiting is found or the stack is empty.
    fn step(&self, b: &mut KernelBuilder, r: &RayVars, s: Ex<State>) -> Ex<State> {
        let node = b.get::<0, _>(s);
        let a = self.node_word(b, node, 6);
        let w7 = self.node_word(b, node, 7);
        bind(b, "child", [a, w7], |b, [a, w7]| {
            let flag = b.lit(LEAF_FLAG);
            let leaf_bit = b.and(w7, flag);
            let zero = b.lit(0u32);
            let is_leaf = b.ne(leaf_bit, zero);
            let visited = b.if_(
                is_leaf,
                |b| self.leaf(b, r, s, a, w7),
                |b| self.internal(b, r, s, a, w7),
            );
            b.let_("visited", visited, |b, v| self.pop(b, r, v))
        })
    }

    /// A leaf: test its triangles `first .. first + count`; nothing is chosen next.
    fn leaf(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Ex<State>,
        first: Ex<u32>,
        w7: Ex<u32>,
    ) -> Ex<State> {
        let count_mask = b.lit(!LEAF_FLAG);
        let count = b.and(w7, count_mask);
        let end = b.add(first, count);
        bind(b, "end", [end], |b, [end]| {
            let bt = b.get::<3, _>(s);
            let bid = b.get::<4, _>(s);
            let bslot = b.get::<5, _>(s);
            let init = b.tuple((first, bt, bid, bslot));
            let tris = b.while_(
                "tri",
                init,
                |b, q| {
                    let i = b.get::<0, _>(q);
                    b.lt(i, end)
                },
                |b, q| self.test_triangle(b, r, q),
            );
            b.let_("leaf", tris, |b, leaf| {
                let none = b.lit(NO_NODE);
                let (sp, stack, ov) = (b.get::<1, _>(s), b.get::<2, _>(s), b.get::<6, _>(s));
                let (bt, bid, bslot) = (
                    b.get::<1, _>(leaf),
                    b.get::<2, _>(leaf),
                    b.get::<3, _>(leaf),
                );
                b.tuple((none, sp, stack, bt, bid, bslot, ov))
            })
        })
    }

    /// Tests triangle slot `q.0` and keeps the least `(t, scene id)`.
    fn test_triangle(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        q: Ex<(u32, f32, u32, u32)>,
    ) -> Ex<(u32, f32, u32, u32)> {
        let slot = b.get::<0, _>(q);
        let bt = b.get::<1, _>(q);
        let test = self.triangle(b, r, slot, bt);
        b.let_("test", test, |b, test| {
            let slot = b.get::<0, _>(q);
            let id = b.load(self.ids, slot);
            bind(b, "id", [id], |b, [id]| {
                let (hit, t) = (b.get::<0, _>(test), b.get::<1, _>(test));
                let bt = b.get::<1, _>(q);
                let bid = b.get::<2, _>(q);
                let nearer = b.lt(t, bt);
                let same = b.eq(t, bt);
                let smaller = b.lt(id, bid);
                let tie = b.and(same, smaller);
                let better = b.or(nearer, tie);
                let take = b.and(hit, better);
                bind(b, "take", [take], |b, [take]| {
                    let one = b.lit(1u32);
                    let next = b.add(slot, one);
                    let bslot = b.get::<3, _>(q);
                    let t2 = b.select(take, t, bt);
                    let id2 = b.select(take, id, bid);
                    let slot2 = b.select(take, slot, bslot);
                    b.tuple((next, t2, id2, slot2))
                })
            })
        })
    }

    /// An internal node: continue with the nearer hit child, pushing the farther if both are hit.
    fn internal(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Ex<State>,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> Ex<State> {
        let bt = b.get::<3, _>(s);
        let pad = b.lit(CULL_PAD);
        let cull = b.mul(bt, pad);
        bind(b, "cull", [cull], |b, [cull]| {
            let tl = self.slab(b, r, left, cull);
            let tr = self.slab(b, r, right, cull);
            let both = b.tuple((tl, tr));
            b.let_("slabs", both, |b, t| {
                let l = b.get::<0, _>(t);
                let rt = b.get::<1, _>(t);
                let (hl, nl) = (b.get::<0, _>(l), b.get::<1, _>(l));
                let (hr, nr) = (b.get::<0, _>(rt), b.get::<1, _>(rt));
                let both = b.and(hl, hr);
                let left_nearer = b.le(nl, nr);
                let sp = b.get::<1, _>(s);
                let cap = b.lit(self.cfg.stack);
                let room = b.lt(sp, cap);
                let push = b.and(both, room);
                let full = b.not(room);
                let lost = b.and(both, full);
                bind(
                    b,
                    "choice",
                    [hl, hr, both, left_nearer, push, lost],
                    |b, c| {
                        let [hl, hr, both, left_nearer, push, lost] = c;
                        let farther = b.select(left_nearer, right, left);
                        // The write is reached only when `sp < N`: in range by construction.
                        let stack = b.if_(
                            push,
                            |b| {
                                let stack = b.get::<2, _>(s);
                                b.vec_write_n(stack, sp, farther)
                            },
                            |b| b.get::<2, _>(s),
                        );
                        let one = b.lit(1u32);
                        let sp1 = b.add(sp, one);
                        let sp = b.select(push, sp1, sp);
                        let ov = b.get::<6, _>(s);
                        let ov = b.select(lost, one, ov);
                        let none = b.lit(NO_NODE);
                        let nearer = b.select(left_nearer, left, right);
                        let only_right = b.select(hr, right, none);
                        let one_child = b.select(hl, left, only_right);
                        let next = b.select(both, nearer, one_child);
                        let (bid, bslot) = (b.get::<4, _>(s), b.get::<5, _>(s));
                        b.tuple((next, sp, stack, bt, bid, bslot, ov))
                    },
                )
            })
        })
    }

    /// While no node is chosen and the stack is not empty, pop, keeping the node if its box is still in reach.
    fn pop(&self, b: &mut KernelBuilder, r: &RayVars, v: Ex<State>) -> Ex<State> {
        let bt = b.get::<3, _>(v);
        let pad = b.lit(CULL_PAD);
        let cull = b.mul(bt, pad);
        bind(b, "cull", [cull], |b, [cull]| {
            let node = b.get::<0, _>(v);
            let sp = b.get::<1, _>(v);
            let init = b.tuple((node, sp));
            let popped = b.while_(
                "pop",
                init,
                |b, p| {
                    let n = b.get::<0, _>(p);
                    let none = b.lit(NO_NODE);
                    let want = b.eq(n, none);
                    let sp = b.get::<1, _>(p);
                    let zero = b.lit(0u32);
                    let any = b.gt(sp, zero);
                    b.and(want, any)
                },
                |b, p| {
                    let sp = b.get::<1, _>(p);
                    let one = b.lit(1u32);
                    let top = b.sub(sp, one);
                    bind(b, "top", [top], |b, [top]| {
                        // `top < sp <= N`: in range by construction.
                        let stack = b.get::<2, _>(v);
                        let n = b.vec_index_n(stack, top);
                        bind(b, "popped", [n], |b, [n]| {
                            let test = self.slab(b, r, n, cull);
                            let reach = b.get::<0, _>(test);
                            let none = b.lit(NO_NODE);
                            let next = b.select(reach, n, none);
                            b.tuple((next, top))
                        })
                    })
                },
            );
            b.let_("popped", popped, |b, p| {
                let (node, sp) = (b.get::<0, _>(p), b.get::<1, _>(p));
                let stack = b.get::<2, _>(v);
                let (bid, bslot, ov) = (b.get::<4, _>(v), b.get::<5, _>(v), b.get::<6, _>(v));
                b.tuple((node, sp, stack, bt, bid, bslot, ov))
            })
        })
    }

    /// The packed colour: grey `round(255 |n . d|)` for a hit, the background for a miss, magenta on overflow.
    fn shade(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        id: Ex<u32>,
        slot: Ex<u32>,
        overflow: Ex<u32>,
    ) -> Ex<u32> {
        self.vertices(b, slot, |b, [va, vb, vc]| {
            let e1 = sub3(b, vb, va);
            let e2 = sub3(b, vc, va);
            let e = [e1, e2].concat();
            bind(
                b,
                "edge",
                std::array::from_fn::<_, 6, _>(|i| e[i]),
                |b, e| {
                    let n = cross(b, [e[0], e[1], e[2]], [e[3], e[4], e[5]]);
                    bind(b, "normal", n, |b, n| {
                        let len2 = dot(b, n, n);
                        let len = b.sqrt(len2);
                        let nd = dot(b, n, r.dir);
                        let nd = b.abs(nd);
                        bind(b, "len", [len, nd], |b, [len, nd]| {
                            let shade = b.div(nd, len);
                            let one = b.lit(1.0f32);
                            let shade = b.min(shade, one);
                            bind(b, "shade", [shade], |b, [shade]| {
                                // As `normalize_or_zero`: a zero or overflowing normal shades 0; NaN is rejected.
                                let zero = b.lit(0.0f32);
                                let inf = b.lit(f32::INFINITY);
                                let len_ok = b.gt(len, zero);
                                let len_finite = b.lt(len, inf);
                                let ok = b.and(len_ok, len_finite);
                                let not_nan = b.eq(shade, shade);
                                let ok = b.and(ok, not_nan);
                                let shade = b.select(ok, shade, zero);
                                let s255 = b.lit(255.0f32);
                                let q = b.mul(s255, shade);
                                let half = b.lit(0.5f32);
                                let q = b.add(q, half);
                                let q = b.floor(q);
                                let q = b.min(q, s255);
                                let q = b.cast::<u32, f32>(q);
                                bind(b, "grey", [q], |b, [q]| {
                                    let (s8, s16) = (b.lit(8u32), b.lit(16u32));
                                    let g8 = b.shl(q, s8);
                                    let g16 = b.shl(q, s16);
                                    let alpha = b.lit(0xff00_0000u32);
                                    let grey = b.or(q, g8);
                                    let grey = b.or(grey, g16);
                                    let grey = b.or(grey, alpha);
                                    let miss = b.lit(MISS);
                                    let is_hit = b.ne(id, miss);
                                    let bg = b.lit(pack_rgba(BACKGROUND));
                                    let colour = b.select(is_hit, grey, bg);
                                    let z = b.lit(0u32);
                                    let ov = b.ne(overflow, z);
                                    let mark = b.lit(OVERFLOW_RGBA);
                                    b.select(ov, mark, colour)
                                })
                            })
                        })
                    })
                },
            )
        })
    }
}

/// The kernel's three input buffers for one BVH.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneBuffers {
    /// [`Bvh::node_words`].
    pub nodes: Vec<u32>,
    /// [`Bvh::triangle_words`].
    pub triangles: Vec<f32>,
    /// [`Bvh::triangle_ids`].
    pub triangle_ids: Vec<u32>,
}

impl SceneBuffers {
    /// Packs `bvh`.
    pub fn new(bvh: &Bvh) -> SceneBuffers {
        SceneBuffers {
            nodes: bvh.node_words(),
            triangles: bvh.triangle_words(),
            triangle_ids: bvh.triangle_ids.clone(),
        }
    }

    /// The buffers in the kernel's input order.
    pub fn into_buffers(self) -> Vec<BufferData> {
        vec![
            BufferData::from_u32(&self.nodes),
            BufferData::from_f32(&self.triangles),
            BufferData::from_u32(&self.triangle_ids),
        ]
    }
}

/// The camera parameters for a `width` x `height` image, in [`CAMERA_PARAMS`] order.
pub fn camera_params(camera: &Camera, width: u32, height: u32) -> Vec<Literal> {
    let basis = camera.basis();
    let aspect = f64::from(width) / f64::from(height);
    let (half_w, half_h, ortho) = match camera.projection {
        Projection::Pinhole { fov_deg } => {
            let half = (0.5 * fov_deg.to_radians()).tan();
            (half * aspect, half, 0)
        }
        Projection::Orthographic { height } => (0.5 * height * aspect, 0.5 * height, 1),
    };
    let mut out = Vec::with_capacity(CAMERA_PARAMS.len());
    for v in [
        camera.eye,
        basis.forward,
        basis.right * half_w,
        basis.up * half_h,
    ] {
        out.extend(v.to_array().map(|c| Literal::f32(c as f32)));
    }
    out.push(Literal::U32(ortho));
    out
}

/// Everything the kernel reads to render `bvh` through `camera` at `width` x `height`.
pub fn scene_inputs(bvh: &Bvh, camera: &Camera, width: u32, height: u32) -> Result<Inputs> {
    ensure!(
        width > 0 && height > 0,
        "the image size must be positive, got {width}x{height}"
    );
    ensure!(!bvh.nodes.is_empty(), "the BVH has no nodes");
    Ok(Inputs {
        grid: (width, height),
        params: camera_params(camera, width, height),
        buffers: SceneBuffers::new(bvh).into_buffers(),
    })
}

/// The kernel's outputs, per pixel in row-major order (top row first).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelFrame {
    /// Scene triangle id, [`MISS`] for none.
    pub ids: Vec<u32>,
    /// Hit distance, +inf for a miss.
    pub t: Vec<f32>,
    /// RGBA8, 4 bytes per pixel.
    pub rgba: Vec<u8>,
    /// Whether the pixel's traversal overflowed the stack.
    pub overflow: Vec<bool>,
    /// Number of pixels that overflowed.
    pub overflow_pixels: usize,
}

impl KernelFrame {
    /// Hit distances in f64, for [`crate::metrics::Pixels`].
    pub fn depth(&self) -> Vec<f64> {
        self.t.iter().map(|&t| f64::from(t)).collect()
    }
}

/// Reads the kernel's four output buffers (`id`, `t`, `rgba`, `overflow`) into a frame.
pub fn decode(outputs: &[BufferData]) -> Result<KernelFrame> {
    let [id, t, rgba, overflow] = outputs else {
        bail!(
            "the raytrace kernel has 4 outputs (id, t, rgba, overflow), got {} buffers",
            outputs.len()
        );
    };
    let n = id.len();
    for (name, buf, elem) in [
        ("id", id, Scalar::U32),
        ("t", t, Scalar::F32),
        ("rgba", rgba, Scalar::U32),
        ("overflow", overflow, Scalar::U32),
    ] {
        ensure!(
            buf.elem == elem,
            "output `{name}` holds {} elements, expected {elem}",
            buf.elem
        );
        ensure!(
            buf.len() == n,
            "output `{name}` has {} elements, `id` has {n}",
            buf.len()
        );
    }
    let overflow: Vec<bool> = overflow.words.iter().map(|&w| w != 0).collect();
    Ok(KernelFrame {
        ids: id.words.clone(),
        t: t.to_f32(),
        rgba: rgba.to_le_bytes(),
        overflow_pixels: overflow.iter().filter(|&&o| o).count(),
        overflow,
    })
}
