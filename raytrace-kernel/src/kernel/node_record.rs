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
use lalo_ir::builder::{Ex, KernelBuilder};
use lalo_ir::{Expr, ExprId, Kernel, Type};
use lalo_passes::accelerate::pile::{pile_fill, pile_pop, pile_push};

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
    let g = G {
        n: stack,
        nodes,
        tris,
        ids,
    };
    let body = g.body(&mut b, &p, ortho);
    Ok(b.finish(body))
}

struct G {
    n: u32,
    nodes: lalo_ir::builder::Buf<u32>,
    tris: lalo_ir::builder::Buf<f32>,
    ids: lalo_ir::builder::Buf<u32>,
}

fn raw<T>(b: &mut KernelBuilder, e: Expr) -> Ex<T> {
    Ex::from_id(b.raw(e))
}

fn proj<T>(b: &mut KernelBuilder, t: ExprId, index: u32) -> Ex<T> {
    raw(b, Expr::Proj { tuple: t, index })
}

fn tuple(b: &mut KernelBuilder, parts: Vec<ExprId>) -> ExprId {
    b.raw(Expr::Tuple(parts))
}

fn cond(b: &mut KernelBuilder, c: Ex<bool>, then: ExprId, els: ExprId) -> ExprId {
    b.raw(Expr::Cond {
        cond: c.id(),
        then,
        els,
    })
}

fn bind3(b: &mut KernelBuilder, name: &str, v: V3) -> V3 {
    [b.bind(name, v[0]), b.bind(name, v[1]), b.bind(name, v[2])]
}

// The loop state: stack length, pile, best t, best scene id, best slot, overflow.
const LEN: u32 = 0;
const PILE: u32 = 1;
const BEST_T: u32 = 2;
const BEST_ID: u32 = 3;
const BEST_SLOT: u32 = 4;
const OVERFLOW: u32 = 5;

impl G {
    /// The record of node `node`: `(leaf, a, b, min x, y, z, max x, y, z)`.
    fn record(&self, b: &mut KernelBuilder, node: Ex<u32>) -> ExprId {
        let stride = b.lit(NODE_WORDS as u32);
        let base = b.mul(node, stride);
        let base = b.bind("node_base", base);
        let word = |b: &mut KernelBuilder, w: u32| {
            let off = b.lit(w);
            let i = b.add(base, off);
            b.load(self.nodes, i)
        };
        let w7 = word(b, 7);
        let w7 = b.bind("w7", w7);
        let flag = b.lit(LEAF_FLAG);
        let bit = b.and(w7, flag);
        let zero = b.lit(0u32);
        let leaf = b.ne(bit, zero);
        let low = b.lit(!LEAF_FLAG);
        let second = b.and(w7, low);
        let first = word(b, 6);
        let mut parts = vec![leaf.id(), first.id(), second.id()];
        for w in 0..6 {
            let bits = word(b, w);
            parts.push(b.bitcast::<f32, u32>(bits).id());
        }
        tuple(b, parts)
    }

    /// The slab test of a record against the ray: `(hit, entry)`, hit when the box is entered by `tmax`.
    fn slab(
        &self,
        b: &mut KernelBuilder,
        rec: ExprId,
        o: V3,
        inv: V3,
        tmax: Ex<f32>,
    ) -> (Ex<bool>, Ex<f32>) {
        let t: Vec<Ex<f32>> = (0..6)
            .map(|w| {
                let p = proj::<f32>(b, rec, 3 + w);
                let d = b.sub(p, o[(w % 3) as usize]);
                let t = b.mul(d, inv[(w % 3) as usize]);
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

    fn body(
        &self,
        b: &mut KernelBuilder,
        p: &[Ex<f32>],
        ortho: Ex<u32>,
    ) -> Ex<(u32, f32, u32, u32)> {
        let eye = [p[0], p[1], p[2]];
        let fwd = [p[3], p[4], p[5]];
        let right = [p[6], p[7], p[8]];
        let up = [p[9], p[10], p[11]];
        let [sx, sy] = half_steps(b);
        let one = b.lit(1.0f32);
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
        let zero = b.lit(0u32);
        let is_ortho = b.ne(ortho, zero);
        let is_ortho = b.bind("is_ortho", is_ortho);
        let o: V3 = std::array::from_fn(|i| b.select(is_ortho, oo[i], eye[i]));
        let o = bind3(b, "origin", o);
        let dir: V3 = std::array::from_fn(|i| {
            let u = b.div(d[i], len);
            b.select(is_ortho, fwd[i], u)
        });
        let dir = bind3(b, "dir", dir);
        let inv: V3 = std::array::from_fn(|i| b.div(one, dir[i]));
        let inv = bind3(b, "inv", inv);

        let inf = b.lit(f32::INFINITY);
        let root = b.lit(0u32);
        let root_rec = self.record(b, root);
        let (root_hit, _) = self.slab(b, root_rec, o, inv, inf);
        let zero_rec = {
            let f = b.lit(false).id();
            let z = b.lit(0u32).id();
            let zf = b.lit(0.0f32).id();
            let mut parts = vec![f, z, z];
            parts.extend(std::iter::repeat_n(zf, 6));
            tuple(b, parts)
        };
        let pile = {
            let mut add = |e: Expr| b.raw(e);
            let empty = pile_fill(&mut add, self.n, zero_rec);
            let pushed = pile_push(&mut add, self.n, zero.id(), empty, root_rec);
            add(Expr::Proj {
                tuple: pushed,
                index: 1,
            })
        };
        let one = b.lit(1u32);
        let len = b.select(root_hit, one, zero);
        let miss = b.lit(MISS);
        let init = tuple(
            b,
            vec![len.id(), pile, inf.id(), miss.id(), miss.id(), zero.id()],
        );
        let walk = b.while_(
            "walk",
            Ex::<()>::from_id(init),
            |b, s| {
                let len = proj::<u32>(b, s.id(), LEN);
                let zero = b.lit(0u32);
                b.gt(len, zero)
            },
            |b, s| Ex::from_id(self.step(b, s.id(), o, dir, inv)),
        );
        b.let_("hit", walk, |b, fin| {
            let t = proj::<f32>(b, fin.id(), BEST_T);
            let id = proj::<u32>(b, fin.id(), BEST_ID);
            let ov = proj::<u32>(b, fin.id(), OVERFLOW);
            let is_hit = b.ne(id, miss);
            let (hit_c, bg) = (b.lit(HIT_RGBA), b.lit(pack_rgba(BACKGROUND)));
            let colour = b.select(is_hit, hit_c, bg);
            let z = b.lit(0u32);
            let lost = b.ne(ov, z);
            let mark = b.lit(OVERFLOW_RGBA);
            let rgba = b.select(lost, mark, colour);
            b.tuple((id, t, rgba, ov))
        })
    }

    /// One iteration: pop a record; if its box is in reach, test a leaf's triangles, or push an internal
    /// node's children that are hit, the farther first, each push a whole-stack conditional.
    fn step(&self, b: &mut KernelBuilder, s: ExprId, o: V3, dir: V3, inv: V3) -> ExprId {
        let len = proj::<u32>(b, s, LEN);
        let pile = proj::<()>(b, s, PILE).id();
        let bt = proj::<f32>(b, s, BEST_T);
        let bid = proj::<()>(b, s, BEST_ID).id();
        let bslot = proj::<()>(b, s, BEST_SLOT).id();
        let ov = proj::<u32>(b, s, OVERFLOW);
        let one = b.lit(1u32);
        let top = b.sub(len, one);
        let top = b.bind("top", top);
        let rec = {
            let mut add = |e: Expr| b.raw(e);
            pile_pop(&mut add, self.n, top.id(), pile)
        };
        let (reach, _) = self.slab(b, rec, o, inv, bt);
        let reach = b.bind("reach", reach);
        let leaf = proj::<bool>(b, rec, 0);
        let a = proj::<u32>(b, rec, 1);
        let second = proj::<u32>(b, rec, 2);
        let at_leaf = b.and(reach, leaf);
        let best = b.if_(
            at_leaf,
            |b| {
                let init = tuple(b, vec![a.id(), bt.id(), bid, bslot]);
                let end = b.add(a, second);
                let end = b.bind("end", end);
                b.while_(
                    "tri",
                    Ex::<()>::from_id(init),
                    |b, q| {
                        let i = proj::<u32>(b, q.id(), 0);
                        b.lt(i, end)
                    },
                    |b, q| Ex::from_id(self.test_triangle(b, q.id(), o, dir)),
                )
            },
            |b| Ex::from_id(tuple(b, vec![a.id(), bt.id(), bid, bslot])),
        );
        let best = b.bind("best", best).id();
        let not_leaf = b.not(leaf);
        let at_node = b.and(reach, not_leaf);
        let stack = b.if_(
            at_node,
            |b| {
                let bt = proj::<f32>(b, best, 1);
                let l = self.record(b, a);
                let r = self.record(b, second);
                let (hl, nl) = self.slab(b, l, o, inv, bt);
                let (hr, nr) = self.slab(b, r, o, inv, bt);
                let (hl, hr) = (b.bind("hl", hl), b.bind("hr", hr));
                let left_nearer = b.le(nl, nr);
                let left_nearer = b.bind("left_nearer", left_nearer);
                let far = cond(b, left_nearer, r, l);
                let near = cond(b, left_nearer, l, r);
                let hit_far = b.select(left_nearer, hr, hl);
                let hit_near = b.select(left_nearer, hl, hr);
                let cap = b.lit(self.n);
                let unpushed = tuple(b, vec![top.id(), pile]);
                let room = b.lt(top, cap);
                let push = b.and(hit_far, room);
                let s1 = {
                    let mut add = |e: Expr| b.raw(e);
                    pile_push(&mut add, self.n, top.id(), pile, far)
                };
                let s1 = cond(b, push, s1, unpushed);
                let len1 = proj::<u32>(b, s1, 0);
                let room1 = b.lt(len1, cap);
                let push2 = b.and(hit_near, room1);
                let s2 = {
                    let pile1 = proj::<()>(b, s1, 1).id();
                    let mut add = |e: Expr| b.raw(e);
                    pile_push(&mut add, self.n, len1.id(), pile1, near)
                };
                let s2 = cond(b, push2, s2, s1);
                let full = b.not(room);
                let full1 = b.not(room1);
                let lost = b.and(hit_far, full);
                let lost1 = b.and(hit_near, full1);
                let lost = b.or(lost, lost1);
                let ov2 = b.select(lost, one, ov);
                let len2 = proj::<()>(b, s2, 0).id();
                let pile2 = proj::<()>(b, s2, 1).id();
                Ex::<()>::from_id(tuple(b, vec![len2, pile2, ov2.id()]))
            },
            |b| Ex::from_id(tuple(b, vec![top.id(), pile, ov.id()])),
        );
        let stack = stack.id();
        let parts = vec![
            proj::<()>(b, stack, 0).id(),
            proj::<()>(b, stack, 1).id(),
            proj::<()>(b, best, 1).id(),
            proj::<()>(b, best, 2).id(),
            proj::<()>(b, best, 3).id(),
            proj::<()>(b, stack, 2).id(),
        ];
        tuple(b, parts)
    }

    /// Möller-Trumbore on triangle slot `q.0`, keeping the least `(t, scene id)`.
    fn test_triangle(&self, b: &mut KernelBuilder, q: ExprId, o: V3, dir: V3) -> ExprId {
        let slot = proj::<u32>(b, q, 0);
        let bt = proj::<f32>(b, q, 1);
        let bid = proj::<u32>(b, q, 2);
        let bslot = proj::<u32>(b, q, 3);
        let stride = b.lit(TRIANGLE_WORDS as u32);
        let base = b.mul(slot, stride);
        let base = b.bind("tri_base", base);
        let v: Vec<Ex<f32>> = (0..9)
            .map(|j| {
                let off = b.lit(j as u32);
                let i = b.add(base, off);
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
        let id = b.load(self.ids, slot);
        let id = b.bind("id", id);
        let nearer = b.lt(t, bt);
        let same = b.eq(t, bt);
        let smaller = b.lt(id, bid);
        let tie = b.and(same, smaller);
        let better = b.or(nearer, tie);
        let take = b.and(hit, better);
        let take = b.bind("take", take);
        let one_u = b.lit(1u32);
        let next = b.add(slot, one_u);
        let t2 = b.select(take, t, bt);
        let id2 = b.select(take, id, bid);
        let slot2 = b.select(take, slot, bslot);
        tuple(b, vec![next.id(), t2.id(), id2.id(), slot2.id()])
    }
}
