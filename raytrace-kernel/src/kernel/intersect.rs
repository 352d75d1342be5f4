//! The ray/box (slab) and ray/triangle (watertight or Möller-Trumbore) tests.

use lalo_ir::builder::{Buf, Ex, Fields, KernelBuilder};

use super::{bind_n, cross, dot, pick, sub3, v3, RayVars, Tracer, IZE_PAD, PLANE_WORDS, V3};
use crate::bvh::{NODE_WORDS, TRIANGLE_WORDS};

lalo_ir::fields! {
    /// What a ray/box or ray/triangle test found.
    pub(super) struct Hit {
        /// Whether the ray meets the box or triangle within range.
        pub(super) hit: bool,
        /// The distance: a box's entry distance, a triangle's hit distance.
        pub(super) t: f32,
    }
}

/// The tuple a test evaluates to.
pub(super) type HitTuple = <Hit as Fields>::Tuple;

impl Tracer {
    /// Word `word` of node `node` (a bound variable or a constant).
    pub(super) fn node_word(&self, b: &mut KernelBuilder, node: Ex<u32>, word: u32) -> Ex<u32> {
        let node = row(b, self.nodes, node, NODE_WORDS as u32);
        let base = b.mul_lit(node, NODE_WORDS as u32);
        let i = b.add_lit(base, word);
        b.load(self.nodes, i)
    }

    /// The three vertices of triangle slot `slot` (a bound variable), bound.
    pub(super) fn vertices(&self, b: &mut KernelBuilder, slot: Ex<u32>) -> [V3; 3] {
        let slot = row(b, self.tris, slot, TRIANGLE_WORDS as u32);
        let base = b.mul_lit(slot, TRIANGLE_WORDS as u32);
        let base = b.bind("base", base);
        let coords: [Ex<f32>; 9] = std::array::from_fn(|w| {
            let i = b.add_lit(base, w as u32);
            b.load(self.tris, i)
        });
        let c = bind_n(b, "vtx", coords);
        [v3(&c, 0), v3(&c, 1), v3(&c, 2)]
    }

    /// The slab test of node `node`'s box (`node` a bound variable or a constant), hit when the ray meets
    /// the box within `[0, tmax]`. With the safe inverse no operand is inf or NaN; NaN from an unsafe
    /// inverse makes a comparison false.
    pub(super) fn slab(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        node: Ex<u32>,
        tmax: Ex<f32>,
    ) -> Ex<HitTuple> {
        b.block(|b| {
            let words: [Ex<u32>; 6] = std::array::from_fn(|w| self.node_word(b, node, w as u32));
            self.slab_of(b, r, words, tmax)
        })
    }

    /// The slab test of the box whose min and max corners' f32 bits are `words` (a node's words 0 to 5),
    /// as [`Tracer::slab`].
    pub(super) fn slab_words(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        words: [Ex<u32>; 6],
        tmax: Ex<f32>,
    ) -> Ex<HitTuple> {
        b.block(|b| self.slab_of(b, r, words, tmax))
    }

    /// The body of the slab test, inside the caller's block.
    fn slab_of(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        words: [Ex<u32>; 6],
        tmax: Ex<f32>,
    ) -> Ex<HitTuple> {
        {
            let planes: [Ex<f32>; 6] = std::array::from_fn(|w| {
                let k = w % 3;
                let p = b.bitcast::<f32, u32>(words[w]);
                let p = b.sub(p, r.origin[k]);
                b.mul(p, r.inv[k])
            });
            let t = bind_n(b, "slab", planes);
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
                // distance of exactly 0 becomes +inf, which only ever keeps a box that could be culled
                // (docs/robustness.md#safe-inverse).
                let at_origin = b.eq_lit(far, 0.0f32);
                let inf = b.lit(f32::INFINITY);
                far = b.select(at_origin, inf, far);
            }
            // Why the padding suffices: docs/robustness.md#ize-padding.
            if self.cfg.ize_padding {
                far = b.mul_lit(far, IZE_PAD);
            }
            let near = b.bind("near", near);
            let in_box = b.le(near, far);
            let in_range = b.le(near, tmax);
            let hit = b.and(in_box, in_range);
            Hit { hit, t: near }.pack(b)
        }
    }

    /// The ray/triangle test of triangle slot `slot` (a bound variable), hit for `t` in `[0, tmax]`.
    pub(super) fn triangle(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        slot: Ex<u32>,
        tmax: Ex<f32>,
    ) -> Ex<HitTuple> {
        b.block(|b| {
            let v = self.vertices(b, slot);
            if self.cfg.watertight {
                let plane = self.planes.map(|buf| {
                    let slot = row(b, buf, slot, PLANE_WORDS as u32);
                    let base = b.mul_lit(slot, PLANE_WORDS as u32);
                    let base = b.bind("plane_base", base);
                    let words: [Ex<f32>; PLANE_WORDS] = std::array::from_fn(|w| {
                        let i = b.add_lit(base, w as u32);
                        b.load(buf, i)
                    });
                    bind_n(b, "plane", words)
                });
                let opts = EdgeOpts {
                    exact: self.cfg.exact_edges,
                    fused_fma: self.cfg.fused_fma,
                };
                watertight(b, r, v, tmax, opts, plane)
            } else {
                moller_trumbore(b, r, v, tmax)
            }
        })
    }
}

/// How the watertight test computes its edge functions.
#[derive(Clone, Copy)]
struct EdgeOpts {
    /// Exact signs (see the module documentation of `kernel`).
    exact: bool,
    /// Rounding errors by Kahan's fma form rather than Dekker's two-product.
    fused_fma: bool,
}

lalo_ir::fields! {
    /// The three edge functions.
    struct Edges {
        u: f32,
        v: f32,
        w: f32,
    }
}

/// The exact rounding error of `fl(p * q)` (`prod`): `p q - fl(p q)`, by `fma` (Kahan) or by Dekker's
/// two-product with Veltkamp's split; why either is exact: docs/robustness.md#exact-edge-signs.
fn product_error(
    b: &mut KernelBuilder,
    p: Ex<f32>,
    q: Ex<f32>,
    prod: Ex<f32>,
    fused_fma: bool,
) -> Ex<f32> {
    if fused_fma {
        let neg = b.neg(prod);
        return b.fma(p, q, neg);
    }
    // Veltkamp: x = hi + lo with hi holding the top 12 of f32's 24 significand bits, so every product of
    // halves below is exact.
    let split = |b: &mut KernelBuilder, x: Ex<f32>| {
        let c = b.lit(4097.0f32);
        let cx = b.mul(c, x);
        let cx = b.bind("split", cx);
        let d = b.sub(cx, x);
        let hi = b.sub(cx, d);
        let hi = b.bind("hi", hi);
        let lo = b.sub(x, hi);
        (hi, b.bind("lo", lo))
    };
    let (ph, pl) = split(b, p);
    let (qh, ql) = split(b, q);
    let hh = b.mul(ph, qh);
    let e = b.sub(hh, prod);
    let hl = b.mul(ph, ql);
    let e = b.add(e, hl);
    let lh = b.mul(pl, qh);
    let e = b.add(e, lh);
    let ll = b.mul(pl, ql);
    b.add(e, ll)
}

/// The watertight test (docs/robustness.md#watertight-test), from the planes when they are given.
fn watertight(
    b: &mut KernelBuilder,
    r: &RayVars,
    v: [V3; 3],
    tmax: Ex<f32>,
    opts: EdgeOpts,
    plane: Option<[Ex<f32>; PLANE_WORDS]>,
) -> Ex<HitTuple> {
    if let Some(pl) = plane {
        return plane_edges(b, r, v, tmax, pl);
    }
    let sh = r
        .sheared
        .expect("the sheared set-up is bound for the watertight test");
    // Vertices relative to the origin, permuted to (kx, ky, kz), then sheared: the ray becomes +z.
    let rel = v.map(|p| sub3(b, p, r.origin));
    let rel: [Ex<f32>; 9] = bind_n(b, "rel", std::array::from_fn(|i| rel[i / 3][i % 3]));
    let perm: [Ex<f32>; 9] = std::array::from_fn(|i| pick(b, v3(&rel, i / 3), sh.perm[i % 3]));
    let p = bind_n(b, "perm", perm);
    let sheared: [Ex<f32>; 9] = std::array::from_fn(|i| {
        let (v, c) = (i / 3, i % 3);
        let z = p[3 * v + 2];
        let m = b.mul(sh.shear[c], z);
        if c == 2 {
            m
        } else {
            b.sub(p[3 * v + c], m)
        }
    });
    let s = bind_n(b, "shear", sheared);
    watertight_edges(b, s, tmax, opts)
}

/// The test with `plane_distance`: each edge function is `d . ((p - o) x (q - o)) = d . m_pq + (q - p) .
/// (o x d)` with `m_pq` the edge's moment from the host ([`PLANE_WORDS`]), and the distance is the plane's
/// `t = (offset - n . o) / (n . d)`.
///
/// The moments are exact to f32 rounding however large the triangle: the sheared vertices of the other
/// form carry errors of `u` times the vertices' distance, which moves an edge near the eye by far more
/// than a pixel when the triangle reaches far beyond it. The two triangles on an edge read moments of
/// opposite sign and compute `q - p` in the opposite order, so every rounding is mirrored and their edge
/// functions are exact negatives: a ray is inside one of them or on the edge of both
/// (docs/robustness.md#plane-distance).
fn plane_edges(
    b: &mut KernelBuilder,
    r: &RayVars,
    v: [V3; 3],
    tmax: Ex<f32>,
    pl: [Ex<f32>; PLANE_WORDS],
) -> Ex<HitTuple> {
    let moment = r
        .moment
        .expect("the ray's moment is bound with plane_distance");
    let e: [Ex<f32>; 3] = std::array::from_fn(|k| {
        let (p, q) = [(1, 2), (2, 0), (0, 1)][k];
        let m = [pl[4 + 3 * k], pl[5 + 3 * k], pl[6 + 3 * k]];
        let dm = dot(b, r.dir, m);
        let pq = sub3(b, v[q], v[p]);
        let em = dot(b, pq, moment);
        b.add(dm, em)
    });
    let uvw = bind_n(b, "uvw", e);
    let (mixed, det) = signs(b, uvw);
    // t = (offset - n . origin) / (n . d).
    let n = [pl[0], pl[1], pl[2]];
    let no = dot(b, n, r.origin);
    let num = b.sub(pl[3], no);
    let nd = dot(b, n, r.dir);
    let t = b.div(num, nd);
    let det = b.bind("det", det);
    let t = b.bind("t", t);
    let zero = b.lit(0.0f32);
    let det_zero = b.eq(det, zero);
    let behind = b.lt(t, zero);
    let beyond = b.gt(t, tmax);
    let miss = b.or(mixed, det_zero);
    let out = b.or(behind, beyond);
    let miss = b.or(miss, out);
    let hit = b.not(miss);
    // inf and NaN (a ray in the triangle's plane): reject a NaN distance explicitly.
    let t_ok = b.eq(t, t);
    let hit = b.and(hit, t_ok);
    Hit { hit, t }.pack(b)
}

/// Whether the edge functions have mixed signs (a miss; 0 goes with either sign), and their sum.
fn signs(b: &mut KernelBuilder, [u, v, w]: [Ex<f32>; 3]) -> (Ex<bool>, Ex<f32>) {
    let zero = b.lit(0.0f32);
    let (un, vn, wn) = (b.lt(u, zero), b.lt(v, zero), b.lt(w, zero));
    let (up, vp, wp) = (b.gt(u, zero), b.gt(v, zero), b.gt(w, zero));
    let any_neg = b.or(un, vn);
    let any_neg = b.or(any_neg, wn);
    let any_pos = b.or(up, vp);
    let any_pos = b.or(any_pos, wp);
    let mixed = b.and(any_neg, any_pos);
    let uv = b.add(u, v);
    (mixed, b.add(uv, w))
}

/// The edge functions, determinant and distance of the watertight test from the sheared vertices
/// `[ax, ay, az, bx, by, bz, cx, cy, cz]` (z already scaled by `1 / d[kz]`).
fn watertight_edges(
    b: &mut KernelBuilder,
    s: [Ex<f32>; 9],
    tmax: Ex<f32>,
    opts: EdgeOpts,
) -> Ex<HitTuple> {
    let [ax, ay, az, bx, by, bz, cx, cy, cz] = s;
    // Each edge function is `p q - s t`; its products are bound for the exact recomputation.
    let pairs = [[cx, by, cy, bx], [ax, cy, ay, cx], [bx, ay, by, ax]];
    let prods: [Ex<f32>; 6] = std::array::from_fn(|i| {
        let [p, q, s, t] = pairs[i / 2];
        if i % 2 == 0 {
            b.mul(p, q)
        } else {
            b.mul(s, t)
        }
    });
    let prods = if opts.exact {
        bind_n(b, "prod", prods)
    } else {
        prods
    };
    let e: [Ex<f32>; 3] = std::array::from_fn(|k| b.sub(prods[2 * k], prods[2 * k + 1]));
    let [u, v, w] = bind_n(b, "uvw", e);
    let [u, v, w] = if opts.exact {
        let zero = b.lit(0.0f32);
        let (uz, vz, wz) = (b.eq(u, zero), b.eq(v, zero), b.eq(w, zero));
        let any = b.or(uz, vz);
        let any = b.or(any, wz);
        // Rarely taken: only where an edge function rounds to exactly 0.
        let exact = b.if_(
            any,
            |b| {
                let fixed: [Ex<f32>; 3] = std::array::from_fn(|k| {
                    let [p, q, s, t] = pairs[k];
                    let ep = product_error(b, p, q, prods[2 * k], opts.fused_fma);
                    let es = product_error(b, s, t, prods[2 * k + 1], opts.fused_fma);
                    let low = b.sub(ep, es);
                    let value = [u, v, w][k];
                    let is_zero = [uz, vz, wz][k];
                    b.select(is_zero, low, value)
                });
                Edges {
                    u: fixed[0],
                    v: fixed[1],
                    w: fixed[2],
                }
                .pack(b)
            },
            |b| Edges { u, v, w }.pack(b),
        );
        let exact: Edges = b.bind_fields("exact", exact);
        [exact.u, exact.v, exact.w]
    } else {
        [u, v, w]
    };
    let (mixed, det) = signs(b, [u, v, w]);
    let tu = b.mul(u, az);
    let tv = b.mul(v, bz);
    let tw = b.mul(w, cz);
    let t_scaled = b.add(tu, tv);
    let t_scaled = b.add(t_scaled, tw);
    let [det, t_scaled] = bind_n(b, "det", [det, t_scaled]);
    let zero = b.lit(0.0f32);
    let det_zero = b.eq(det, zero);
    let det_neg = b.lt(det, zero);
    let det_neg = b.bind("det_neg", det_neg);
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
    let t = b.bind("t", t);
    // inf / inf and the like: reject a NaN distance explicitly.
    let t_ok = b.eq(t, t);
    let hit = b.and(hit, t_ok);
    Hit { hit, t }.pack(b)
}

fn moller_trumbore(b: &mut KernelBuilder, r: &RayVars, v: [V3; 3], tmax: Ex<f32>) -> Ex<HitTuple> {
    let e1 = sub3(b, v[1], v[0]);
    let e2 = sub3(b, v[2], v[0]);
    let s = sub3(b, r.origin, v[0]);
    let m: [Ex<f32>; 9] = bind_n(b, "mt", std::array::from_fn(|i| [e1, e2, s][i / 3][i % 3]));
    let (e1, e2, s) = (v3(&m, 0), v3(&m, 1), v3(&m, 2));
    let pv = cross(b, r.dir, e2);
    let q = cross(b, s, e1);
    let pq: [Ex<f32>; 6] = bind_n(b, "pq", std::array::from_fn(|i| [pv, q][i / 3][i % 3]));
    let (pv, q) = (v3(&pq, 0), v3(&pq, 1));
    let det = dot(b, e1, pv);
    let det = b.bind("det", det);
    let one = b.lit(1.0f32);
    let inv_det = b.div(one, det);
    let inv_det = b.bind("inv_det", inv_det);
    let u = dot(b, s, pv);
    let u = b.mul(u, inv_det);
    let v = dot(b, r.dir, q);
    let v = b.mul(v, inv_det);
    let t = dot(b, e2, q);
    let t = b.mul(t, inv_det);
    let [u, v, t] = bind_n(b, "mt_uvt", [u, v, t]);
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
    Hit { hit: ok, t }.pack(b)
}

/// Row `index` of `buf`, a table of rows of `words` elements, clamped to its last row:
/// `min(index, len(buf) / words - 1)`. With the input's `min_len` of at least `words` (`traversal_kernel`
/// declares it, the host's buffers have it) every read of the row is proven in range ([`lalo_ir::range`])
/// and needs no bounds check; an index past the table, which a valid BVH never holds, reads the last row
/// rather than zeros.
pub(super) fn row<T>(b: &mut KernelBuilder, buf: Buf<T>, index: Ex<u32>, words: u32) -> Ex<u32> {
    let len = b.len(buf);
    let words = b.lit(words);
    let rows = b.div(len, words);
    let last = b.sub_lit(rows, 1u32);
    b.min(index, last)
}
