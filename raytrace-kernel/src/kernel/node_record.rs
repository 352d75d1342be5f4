//! The traversal kernel with the seed's stack: whole node records on acc-bvh's nested-tuple `Pile`.
//!
//! acc-bvh pushed each node's record, not its index: a leaf flag, two integers (children, or first
//! triangle and count) and the box's min and max corners, [`RECORD_SCALARS`] scalars, so that a popped
//! node's box is tested without reading memory again. This kernel does the same, on the pile of
//! [`lalo_passes::accelerate::pile`] written into the program (as acc-bvh wrote it in Haskell), for comparing
//! the compile time of the seed's stack with the index stack of [`crate::kernel`] like for like.
//!
//! It has the interface of [`crate::kernel`] (inputs, camera parameters, outputs) and visits nodes in
//! the same order, with a plain slab test and the Möller-Trumbore triangle test; `rgba` is flat grey for a
//! hit. As in acc-bvh's loop, an iteration pops a record and, for an internal node in reach, pushes both
//! children that are hit, the farther first, each push a conditional returning the whole `(len, pile)`:
//! one pop, two pushes and two whole-stack conditionals. The current node lives on the stack, so a
//! stack of `N` here holds what `N - 1` holds in [`crate::kernel`].

use anyhow::{ensure, Result};
use lalo_ir::builder::{Buf, Ex, Fields, KernelBuilder};
use lalo_ir::{Expr, ExprId, Kernel, Type};
use lalo_passes::accelerate::pile;

use super::traverse::{keep_closer, Tris};
use super::{cross, dot, half_steps, pack_rgba, sub3, CAMERA_PARAMS, OVERFLOW_RGBA, V3};
use crate::bvh::{LEAF_FLAG, NODE_WORDS, TRIANGLE_WORDS};
use crate::reference::{BACKGROUND, MISS};

/// The kernel's name.
pub const NODE_KERNEL_NAME: &str = "raytrace_node";
/// Scalars in a stacked node record: leaf flag, two integers, box min and max.
pub const RECORD_SCALARS: u32 = 9;
/// Colour of a hit.
const HIT_RGBA: u32 = pack_rgba([200, 200, 200, 255]);

/// The type of a node record.
pub fn record_type() -> Type {
    let mut fields = vec![Type::BOOL, Type::U32, Type::U32];
    fields.extend(std::iter::repeat_n(Type::F32, 6));
    Type::Tuple(fields)
}

/// Builds the traversal kernel with a pile of `stack >= 1` node records.
pub fn node_stack_kernel(stack: u32) -> Result<Kernel> {
    ensure!(stack >= 1, "the node-record stack needs at least one entry");
    let mut b = KernelBuilder::new(NODE_KERNEL_NAME, 2);
    let k = RecordTracer {
        stack,
        nodes: b.input::<u32>("nodes", None),
        tris: b.input::<f32>("triangles", None),
        ids: b.input::<u32>("triangle_ids", None),
    };
    let p: Vec<Ex<f32>> = CAMERA_PARAMS[..12]
        .iter()
        .map(|name| b.param::<f32>(*name))
        .collect();
    let ortho = b.param::<u32>(CAMERA_PARAMS[12]);
    b.output::<u32>("id")
        .output::<f32>("t")
        .output::<u32>("rgba")
        .output::<u32>("overflow");
    let body = k.body(&mut b, &p, ortho);
    Ok(b.finish(body))
}

/// What the kernel's parts read: the pile's length and the input buffers.
struct RecordTracer {
    stack: u32,
    nodes: Buf<u32>,
    tris: Buf<f32>,
    ids: Buf<u32>,
}

/// Stands for a pile of records, whose IR type ([`pile::pile_type`]) depends on its length.
struct Pile;

lalo_ir::fields! {
    /// A node record, [`record_type`]: for a leaf, `first` is its first triangle slot and `second` the
    /// count; for an internal node, the two children.
    struct Record {
        leaf: bool,
        first: u32,
        second: u32,
        min_x: f32,
        min_y: f32,
        min_z: f32,
        max_x: f32,
        max_y: f32,
        max_z: f32,
    }
}

/// A node record as one tuple.
type RecordTuple = <Record as Fields>::Tuple;

lalo_ir::fields! {
    /// The loop state: the stack's length and pile, the closest hit so far, the overflow flag.
    struct PileWalk {
        len: u32,
        pile: Pile,
        best_t: f32,
        best_id: u32,
        best_slot: u32,
        overflow: u32,
    }
}

lalo_ir::fields! {
    /// A pile with its length, as [`pile::pile_push`] returns it.
    struct Pushed {
        len: u32,
        pile: Pile,
    }
}

lalo_ir::fields! {
    /// The stack after an iteration's pushes.
    struct PileState {
        len: u32,
        pile: Pile,
        overflow: u32,
    }
}

/// The ray, bound: origin, unit direction and its inverse.
struct NodeRay {
    origin: V3,
    dir: V3,
    inv: V3,
}

impl Record {
    /// The box's planes: min x, y, z, then max x, y, z.
    fn planes(&self) -> [Ex<f32>; 6] {
        [
            self.min_x, self.min_y, self.min_z, self.max_x, self.max_y, self.max_z,
        ]
    }
}

/// Runs one of [`pile`]'s builders (which take a node-adding function) on `b`.
fn on_pile<T>(
    b: &mut KernelBuilder,
    f: impl FnOnce(&mut dyn FnMut(Expr) -> ExprId) -> ExprId,
) -> Ex<T> {
    let mut add = |e: Expr| b.raw(e);
    Ex::from_id(f(&mut add))
}

/// Binds the three components of `v`, each as `name`.
fn bind3(b: &mut KernelBuilder, name: &str, v: V3) -> V3 {
    v.map(|x| b.bind(name, x))
}

impl RecordTracer {
    /// The record of node `node`.
    fn record(&self, b: &mut KernelBuilder, node: Ex<u32>) -> Ex<RecordTuple> {
        let base = b.mul_lit(node, NODE_WORDS as u32);
        let base = b.bind("node_base", base);
        let word = |b: &mut KernelBuilder, w: u32| {
            let i = b.add_lit(base, w);
            b.load(self.nodes, i)
        };
        let w7 = word(b, 7);
        let w7 = b.bind("w7", w7);
        let bit = b.and_lit(w7, LEAF_FLAG);
        let leaf = b.ne_lit(bit, 0u32);
        let second = b.and_lit(w7, !LEAF_FLAG);
        let first = word(b, 6);
        let [min_x, min_y, min_z, max_x, max_y, max_z] = std::array::from_fn(|w| {
            let bits = word(b, w as u32);
            b.bitcast::<f32, u32>(bits)
        });
        Record {
            leaf,
            first,
            second,
            min_x,
            min_y,
            min_z,
            max_x,
            max_y,
            max_z,
        }
        .pack(b)
    }

    /// The slab test of a record against the ray: `(hit, entry)`, hit when the box is entered by `tmax`.
    fn slab(
        &self,
        b: &mut KernelBuilder,
        rec: &Record,
        ray: &NodeRay,
        tmax: Ex<f32>,
    ) -> (Ex<bool>, Ex<f32>) {
        let planes = rec.planes();
        let t: Vec<Ex<f32>> = (0..6)
            .map(|w| {
                let d = b.sub(planes[w], ray.origin[w % 3]);
                let t = b.mul(d, ray.inv[w % 3]);
                b.bind("slab", t)
            })
            .collect();
        let near: Vec<Ex<f32>> = (0..3).map(|k| b.min(t[k], t[k + 3])).collect();
        let far: Vec<Ex<f32>> = (0..3).map(|k| b.max(t[k], t[k + 3])).collect();
        let n = b.max(near[0], near[1]);
        let n = b.max(n, near[2]);
        let zero = b.lit(0.0f32);
        let n = b.max(n, zero);
        let n = b.bind("near", n);
        let f = b.min(far[0], far[1]);
        let f = b.min(f, far[2]);
        let inside = b.le(n, f);
        let reach = b.le(n, tmax);
        (b.and(inside, reach), n)
    }

    /// The camera ray (as [`super::traversal_kernel`] computes it, without the safe inverse), bound.
    fn camera_ray(
        &self,
        b: &mut KernelBuilder,
        p: &[Ex<f32>],
        ortho: Ex<u32>,
        zero: Ex<u32>,
    ) -> NodeRay {
        let eye = [p[0], p[1], p[2]];
        let fwd = [p[3], p[4], p[5]];
        let right = [p[6], p[7], p[8]];
        let up = [p[9], p[10], p[11]];
        let [sx, sy] = half_steps(b);
        let (sx, sy) = (b.bind("sx", sx), b.bind("sy", sy));
        let axpy = |b: &mut KernelBuilder, a: V3, s: Ex<f32>, v: V3| -> V3 {
            std::array::from_fn(|i| {
                let m = b.mul(s, v[i]);
                b.add(a[i], m)
            })
        };
        let d = axpy(b, fwd, sx, right);
        let d = axpy(b, d, sy, up);
        let d = bind3(b, "pin_dir", d);
        let oo = axpy(b, eye, sx, right);
        let oo = axpy(b, oo, sy, up);
        let len2 = dot(b, d, d);
        let len = b.sqrt(len2);
        let len = b.bind("len", len);
        let is_ortho = b.ne(ortho, zero);
        let is_ortho = b.bind("is_ortho", is_ortho);
        let o: V3 = std::array::from_fn(|i| b.select(is_ortho, oo[i], eye[i]));
        let origin = bind3(b, "origin", o);
        let dir: V3 = std::array::from_fn(|i| {
            let u = b.div(d[i], len);
            b.select(is_ortho, fwd[i], u)
        });
        let dir = bind3(b, "dir", dir);
        let one = b.lit(1.0f32);
        let inv: V3 = std::array::from_fn(|i| b.div(one, dir[i]));
        let inv = bind3(b, "inv", inv);
        NodeRay { origin, dir, inv }
    }

    fn body(
        &self,
        b: &mut KernelBuilder,
        p: &[Ex<f32>],
        ortho: Ex<u32>,
    ) -> Ex<(u32, f32, u32, u32)> {
        // The simplifier's work (bench `accelerate`) depends on which nodes are shared, not only on the
        // tree: `zero`, `one`, `cap` and the closest hit's projections are shared as acc-bvh's port
        // shared them, so the committed counts stay valid.
        let zero = b.lit(0u32);
        let ray = self.camera_ray(b, p, ortho, zero);
        let inf = b.lit(f32::INFINITY);
        let root = b.lit(0u32);
        let root_rec = self.record(b, root);
        let root_fields = Record::unpack(b, root_rec);
        let (root_hit, _) = self.slab(b, &root_fields, &ray, inf);
        let zero_rec = {
            let zf = b.lit(0.0f32);
            let z = b.lit(0u32);
            Record {
                leaf: b.lit(false),
                first: z,
                second: z,
                min_x: zf,
                min_y: zf,
                min_z: zf,
                max_x: zf,
                max_y: zf,
                max_z: zf,
            }
            .pack(b)
        };
        let n = self.stack;
        let empty: Ex<Pile> = on_pile(b, |add| pile::pile_fill(add, n, zero_rec.id()));
        let pushed = on_pile(b, |add| {
            pile::pile_push(add, n, zero.id(), empty.id(), root_rec.id())
        });
        let one = b.lit(1u32);
        let miss = b.lit(MISS);
        let init = PileWalk {
            len: b.select(root_hit, one, zero),
            pile: Pushed::unpack(b, pushed).pile,
            best_t: inf,
            best_id: miss,
            best_slot: miss,
            overflow: zero,
        };
        let walk = b.while_fields(
            "walk",
            init,
            |b, s| b.gt_lit(s.len, 0u32),
            |b, s| self.step(b, s, &ray).pack(b),
        );
        let hit: PileWalk = b.bind_fields("hit", walk);
        let is_hit = b.ne(hit.best_id, miss);
        let (hit_c, bg) = (b.lit(HIT_RGBA), b.lit(pack_rgba(BACKGROUND)));
        let colour = b.select(is_hit, hit_c, bg);
        let lost = b.ne_lit(hit.overflow, 0u32);
        let mark = b.lit(OVERFLOW_RGBA);
        let rgba = b.select(lost, mark, colour);
        b.tuple((hit.best_id, hit.best_t, rgba, hit.overflow))
    }

    /// One iteration: pop a record; if its box is in reach, test a leaf's triangles, or push an internal
    /// node's children that are hit, the farther first, each push a whole-stack conditional.
    fn step(&self, b: &mut KernelBuilder, s: PileWalk, ray: &NodeRay) -> PileWalk {
        let n = self.stack;
        let one = b.lit(1u32);
        let top = b.sub(s.len, one);
        let top = b.bind("top", top);
        let rec: Ex<RecordTuple> = on_pile(b, |add| pile::pile_pop(add, n, top.id(), s.pile.id()));
        let rec = Record::unpack(b, rec);
        let (reach, _) = self.slab(b, &rec, ray, s.best_t);
        let reach = b.bind("reach", reach);
        let at_leaf = b.and(reach, rec.leaf);
        let tris = Tris {
            slot: rec.first,
            best_t: s.best_t,
            best_id: s.best_id,
            best_slot: s.best_slot,
        };
        let best = b.if_(
            at_leaf,
            |b| {
                let end = b.add(rec.first, rec.second);
                let end = b.bind("end", end);
                b.while_fields(
                    "tri",
                    tris,
                    |b, q| b.lt(q.slot, end),
                    |b, q| self.test_triangle(b, q, ray).pack(b),
                )
            },
            |b| tris.pack(b),
        );
        let best = b.bind("best", best);
        let not_leaf = b.not(rec.leaf);
        let at_node = b.and(reach, not_leaf);
        let unchanged = PileState {
            len: top,
            pile: s.pile,
            overflow: s.overflow,
        };
        let stack = b.if_(
            at_node,
            |b| {
                let best_t = Tris::unpack(b, best).best_t;
                self.push_children(b, &rec, best_t, unchanged, one, ray)
                    .pack(b)
            },
            |b| unchanged.pack(b),
        );
        // Unbound, as acc-bvh's loop has it: each component re-evaluates the conditional.
        let stack = PileState::unpack(b, stack);
        let best = Tris::unpack(b, best);
        PileWalk {
            len: stack.len,
            pile: stack.pile,
            best_t: best.best_t,
            best_id: best.best_id,
            best_slot: best.best_slot,
            overflow: stack.overflow,
        }
    }

    /// Pushes the children of internal node `rec` that are hit within `best_t` onto `s` (the popped
    /// stack), the farther first, each push a whole-stack conditional.
    fn push_children(
        &self,
        b: &mut KernelBuilder,
        rec: &Record,
        best_t: Ex<f32>,
        s: PileState,
        one: Ex<u32>,
        ray: &NodeRay,
    ) -> PileState {
        let n = self.stack;
        let cap = b.lit(n);
        let l = self.record(b, rec.first);
        let r = self.record(b, rec.second);
        let (lf, rf) = (Record::unpack(b, l), Record::unpack(b, r));
        let (hl, nl) = self.slab(b, &lf, ray, best_t);
        let (hr, nr) = self.slab(b, &rf, ray, best_t);
        let (hl, hr) = (b.bind("hl", hl), b.bind("hr", hr));
        let left_nearer = b.le(nl, nr);
        let left_nearer = b.bind("left_nearer", left_nearer);
        let far = b.if_(left_nearer, |_| r, |_| l);
        let near = b.if_(left_nearer, |_| l, |_| r);
        let hit_far = b.select(left_nearer, hr, hl);
        let hit_near = b.select(left_nearer, hl, hr);
        let unpushed = Pushed {
            len: s.len,
            pile: s.pile,
        }
        .pack(b);
        let room = b.lt(s.len, cap);
        let push = b.and(hit_far, room);
        let s1 = on_pile(b, |add| {
            pile::pile_push(add, n, s.len.id(), s.pile.id(), far.id())
        });
        let s1 = b.if_(push, |_| s1, |_| unpushed);
        let s1_fields = Pushed::unpack(b, s1);
        let room1 = b.lt(s1_fields.len, cap);
        let push2 = b.and(hit_near, room1);
        let s2 = on_pile(b, |add| {
            pile::pile_push(add, n, s1_fields.len.id(), s1_fields.pile.id(), near.id())
        });
        let s2 = b.if_(push2, |_| s2, |_| s1);
        let full = b.not(room);
        let full1 = b.not(room1);
        let lost = b.and(hit_far, full);
        let lost1 = b.and(hit_near, full1);
        let lost = b.or(lost, lost1);
        let s2 = Pushed::unpack(b, s2);
        PileState {
            len: s2.len,
            pile: s2.pile,
            overflow: b.select(lost, one, s.overflow),
        }
    }

    /// Möller-Trumbore on triangle slot `q.slot`, keeping the least `(t, scene id)`.
    fn test_triangle(&self, b: &mut KernelBuilder, q: Tris, ray: &NodeRay) -> Tris {
        let (o, dir) = (ray.origin, ray.dir);
        let base = b.mul_lit(q.slot, TRIANGLE_WORDS as u32);
        let base = b.bind("tri_base", base);
        let v: Vec<Ex<f32>> = (0..9)
            .map(|j| {
                let i = b.add_lit(base, j as u32);
                let x = b.load(self.tris, i);
                b.bind("vertex", x)
            })
            .collect();
        let (v0, v1, v2) = ([v[0], v[1], v[2]], [v[3], v[4], v[5]], [v[6], v[7], v[8]]);
        let e1 = sub3(b, v1, v0);
        let e1 = bind3(b, "e1", e1);
        let e2 = sub3(b, v2, v0);
        let e2 = bind3(b, "e2", e2);
        let pv = cross(b, dir, e2);
        let pv = bind3(b, "pvec", pv);
        let det = dot(b, e1, pv);
        let det = b.bind("det", det);
        let one = b.lit(1.0f32);
        let inv_det = b.div(one, det);
        let inv_det = b.bind("inv_det", inv_det);
        let sv = sub3(b, o, v0);
        let sv = bind3(b, "tvec", sv);
        let u = dot(b, sv, pv);
        let u = b.mul(u, inv_det);
        let u = b.bind("u", u);
        let qv = cross(b, sv, e1);
        let qv = bind3(b, "qvec", qv);
        let vv = dot(b, dir, qv);
        let vv = b.mul(vv, inv_det);
        let vv = b.bind("v", vv);
        let t = dot(b, e2, qv);
        let t = b.mul(t, inv_det);
        let t = b.bind("t", t);
        let zero = b.lit(0.0f32);
        let c1 = b.ne(det, zero);
        let c2 = b.ge(u, zero);
        let c3 = b.ge(vv, zero);
        let uv = b.add(u, vv);
        let c4 = b.le(uv, one);
        let c5 = b.ge(t, zero);
        let hit = b.and(c1, c2);
        let hit = b.and(hit, c3);
        let hit = b.and(hit, c4);
        let hit = b.and(hit, c5);
        keep_closer(b, (self.ids, q.slot), q, hit, t)
    }
}
