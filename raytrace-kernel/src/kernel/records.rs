//! The full stack of whole node records (`--stack-element node`), as the seed's stack held them: a discipline
//! of the shared walk ([`super::traverse`]).

use lalo_ir::builder::{DynVector, Ex, Fields, KernelBuilder};

use super::intersect::Hit;
use super::traverse::{walk_state, Children, Discipline, StateTuple, WalkState};
use super::{bind_n, RayVars, Tracer, NO_NODE};
use crate::bvh::LEAF_FLAG;
use crate::reference::MISS;

/// The full stack of whole node records (`--stack-element node`).
pub(super) struct RecordStack {
    /// The vectors' length, `max(N, 1)`.
    pub(super) len: u32,
}

lalo_ir::fields! {
    /// The records of the stack: a node's words 0 to 7 (its box's f32 bits, then words 6 and 7), one vector
    /// each, an entry at the same index in all.
    pub(super) struct Records {
        w0: DynVector<u32>,
        w1: DynVector<u32>,
        w2: DynVector<u32>,
        w3: DynVector<u32>,
        w4: DynVector<u32>,
        w5: DynVector<u32>,
        w6: DynVector<u32>,
        w7: DynVector<u32>,
    }
}

/// The tuple of [`Records`].
pub(super) type RecordsTuple = <Records as Fields>::Tuple;

lalo_ir::fields! {
    /// The state of the walk with a stack of node records: the node to visit is its words 6 and 7.
    pub(super) struct RecordWalk {
        /// 0 while there is a node to visit, [`NO_NODE`] for none.
        node: u32,
        /// Word 6 of the node to visit.
        a: u32,
        /// Word 7 of the node to visit.
        w7: u32,
        sp: u32,
        stack: RecordsTuple,
        best_t: f32,
        best_id: u32,
        best_slot: u32,
        overflow: u32,
        counts: super::counters::Counts,
    }
}

lalo_ir::fields! {
    /// The state of the record stack's pop loop.
    struct RecordPop {
        node: u32,
        a: u32,
        w7: u32,
        sp: u32,
    }
}

walk_state!(RecordWalk);

/// As [`FullStack`], with the record of the farther child pushed whole: both children's records are
/// read at an internal node, the nearer one's words 6 and 7 become the node to visit, and a popped record
/// is tested by its own box and visited by its own words, with no read of the node buffer.
impl Discipline for RecordStack {
    type State = RecordWalk;

    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> RecordWalk {
        let root = b.lit(0u32);
        let first = t.first_node(b, r);
        let none = b.eq_lit(first, NO_NODE);
        let live = b.lit(0u32);
        let dead = b.lit(NO_NODE);
        let node = b.select(none, dead, live);
        let a = t.node_word(b, root, 6);
        let w7 = t.node_word(b, root, 7);
        let zero = b.lit(0u32);
        let inf = r.tmax.unwrap_or_else(|| b.lit(f32::INFINITY));
        let miss = b.lit(MISS);
        let fill = |b: &mut KernelBuilder| b.vec_fill_n(self.len, zero);
        RecordWalk {
            node,
            a,
            w7,
            sp: zero,
            stack: Records {
                w0: fill(b),
                w1: fill(b),
                w2: fill(b),
                w3: fill(b),
                w4: fill(b),
                w5: fill(b),
                w6: fill(b),
                w7: fill(b),
            }
            .pack(b),
            best_t: inf,
            best_id: miss,
            best_slot: miss,
            overflow: zero,
            counts: t.counts_start(b),
        }
    }

    fn step(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: RecordWalk,
    ) -> StateTuple<Self> {
        let (v, cull) = t.visit_before_pop(b, r, self, s);
        let sp = t.pops_from(b, v.best_id, v.sp);
        let stack: Records = Records::unpack(b, v.stack);
        let init = RecordPop {
            node: v.node,
            a: v.a,
            w7: v.w7,
            sp,
        };
        let popped = b.while_fields(
            "pop",
            init,
            |b, p| {
                let want = b.eq_lit(p.node, NO_NODE);
                let any = b.gt_lit(p.sp, 0u32);
                b.and(want, any)
            },
            |b, p| {
                // `top < sp <= N`: in range by construction (docs/robustness.md).
                let top = b.sub_lit(p.sp, 1u32);
                let top = b.bind("top", top);
                let words = stack.words().map(|w| b.vec_index_n(w, top));
                let rec = bind_n(b, "popped", words);
                let test =
                    t.slab_words(b, r, [rec[0], rec[1], rec[2], rec[3], rec[4], rec[5]], cull);
                let reach = Hit::unpack(b, test).hit;
                let live = b.lit(0u32);
                let none = b.lit(NO_NODE);
                RecordPop {
                    node: b.select(reach, live, none),
                    a: rec[6],
                    w7: rec[7],
                    sp: top,
                }
                .pack(b)
            },
        );
        let p: RecordPop = b.bind_fields("popped", popped);
        RecordWalk {
            node: p.node,
            a: p.a,
            w7: p.w7,
            sp: p.sp,
            ..v
        }
        .pack(b)
    }

    fn internal(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: RecordWalk,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> RecordWalk {
        let lw: [Ex<u32>; 8] = std::array::from_fn(|w| t.node_word(b, left, w as u32));
        let lw = bind_n(b, "left", lw);
        let rw: [Ex<u32>; 8] = std::array::from_fn(|w| t.node_word(b, right, w as u32));
        let rw = bind_n(b, "right", rw);
        let cull = t.cull(b, s.best_t);
        let boxes = |w: [Ex<u32>; 8]| [w[0], w[1], w[2], w[3], w[4], w[5]];
        let slabs = Children {
            left: t.slab_words(b, r, boxes(lw), cull),
            right: t.slab_words(b, r, boxes(rw), cull),
        }
        .pack(b);
        let slabs: Children = b.bind_fields("slabs", slabs);
        let (l, rt) = (Hit::unpack(b, slabs.left), Hit::unpack(b, slabs.right));
        let both = b.and(l.hit, rt.hit);
        let left_nearer = b.le(l.t, rt.t);
        let room = b.lt_lit(s.sp, t.cfg.stack);
        let push = b.and(both, room);
        let full = b.not(room);
        let lost = b.and(both, full);
        let any = b.or(l.hit, rt.hit);
        let [hl, both, left_nearer, push, lost, any] =
            bind_n(b, "choice", [l.hit, both, left_nearer, push, lost, any]);
        let farther: [Ex<u32>; 8] = std::array::from_fn(|w| b.select(left_nearer, rw[w], lw[w]));
        let farther = bind_n(b, "farther", farther);
        let old = Records::unpack(b, s.stack);
        // The writes are reached only when `sp < N`: in range by construction (docs/robustness.md).
        let stack = b.if_(
            push,
            |b| {
                let [w0, w1, w2, w3, w4, w5, w6, w7] = old.words();
                let write = |b: &mut KernelBuilder, v, k: usize| b.vec_write_n(v, s.sp, farther[k]);
                Records {
                    w0: write(b, w0, 0),
                    w1: write(b, w1, 1),
                    w2: write(b, w2, 2),
                    w3: write(b, w3, 3),
                    w4: write(b, w4, 4),
                    w5: write(b, w5, 5),
                    w6: write(b, w6, 6),
                    w7: write(b, w7, 7),
                }
                .pack(b)
            },
            |_| s.stack,
        );
        // The node to visit: the nearer of two, else the one hit (the left if it is).
        let pick = |b: &mut KernelBuilder, w: usize| {
            let nearer = b.select(left_nearer, lw[w], rw[w]);
            let one = b.select(hl, lw[w], rw[w]);
            b.select(both, nearer, one)
        };
        let one = b.lit(1u32);
        let sp1 = b.add(s.sp, one);
        let live = b.lit(0u32);
        let none = b.lit(NO_NODE);
        RecordWalk {
            node: b.select(any, live, none),
            a: pick(b, 6),
            w7: pick(b, 7),
            sp: b.select(push, sp1, s.sp),
            stack,
            overflow: b.select(lost, one, s.overflow),
            ..s
        }
    }

    fn overflow(&self, _: &mut KernelBuilder, hit: &RecordWalk) -> Ex<u32> {
        hit.overflow
    }

    fn kind(
        &self,
        _: &Tracer,
        b: &mut KernelBuilder,
        s: &RecordWalk,
    ) -> (Ex<u32>, Ex<u32>, Ex<bool>) {
        let leaf_bit = b.and_lit(s.w7, LEAF_FLAG);
        (s.a, s.w7, b.ne_lit(leaf_bit, 0u32))
    }
}

impl Records {
    /// The eight vectors, word 0 first.
    fn words(&self) -> [Ex<DynVector<u32>>; 8] {
        [
            self.w0, self.w1, self.w2, self.w3, self.w4, self.w5, self.w6, self.w7,
        ]
    }
}
