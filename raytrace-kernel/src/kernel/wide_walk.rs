//! The walk of the 4-wide BVH (`--bvh-width 4`, [`crate::wide`]): at a wide node the four slots' boxes are
//! tested, the hit children sorted by entry distance, the nearest visited and the others pushed farthest
//! first, each stack entry a child (its words 6 and 7) and its entry distance; a popped entry is skipped when
//! its distance is beyond the closest hit, as the f64 reference skips by its stored distance.

use lalo_ir::builder::{DynVector, Ex, Fields, KernelBuilder};

use super::intersect::Hit;
use super::traverse::{walk_state, Discipline, StateTuple, WalkState};
use super::{bind_n, RayVars, Tracer, NO_NODE};
use crate::bvh::{LEAF_FLAG, NODE_WORDS};
use crate::reference::MISS;
use crate::wide::{EMPTY_SLOT, WIDE_NODE_WORDS, WIDTH};

/// The full stack over the 4-wide BVH.
pub(super) struct WideStack {
    /// The vectors' length, `max(N, 1)`.
    pub(super) len: u32,
}

lalo_ir::fields! {
    /// The stack: per entry a child's words 6 and 7 and its entry distance, one vector each.
    pub(super) struct Entries {
        a: DynVector<u32>,
        w7: DynVector<u32>,
        t: DynVector<f32>,
    }
}

/// The tuple of [`Entries`].
pub(super) type EntriesTuple = <Entries as Fields>::Tuple;

lalo_ir::fields! {
    /// The state of the wide walk: the child to visit is its words 6 and 7 (a leaf's range, or a wide node's
    /// index and 0).
    pub(super) struct WideWalk {
        /// 0 while there is a child to visit, [`NO_NODE`] for none.
        node: u32,
        a: u32,
        w7: u32,
        sp: u32,
        stack: EntriesTuple,
        best_t: f32,
        best_id: u32,
        best_slot: u32,
        overflow: u32,
        counts: super::counters::Counts,
    }
}

lalo_ir::fields! {
    /// The state of the wide walk's pop loop.
    struct WidePop {
        node: u32,
        a: u32,
        w7: u32,
        sp: u32,
    }
}

walk_state!(WideWalk);

/// A child of a wide node as the sort sees it: hit, entry distance (+inf when missed), words 6 and 7.
#[derive(Clone, Copy)]
struct Child {
    hit: Ex<bool>,
    t: Ex<f32>,
    a: Ex<u32>,
    w7: Ex<u32>,
}

impl Tracer {
    /// Word `word` of slot `slot` of wide node `node` (a bound variable).
    fn wide_word(&self, b: &mut KernelBuilder, node: Ex<u32>, slot: usize, word: usize) -> Ex<u32> {
        let node = super::intersect::row(b, self.nodes, node, WIDE_NODE_WORDS as u32);
        let base = b.mul_lit(node, WIDE_NODE_WORDS as u32);
        let i = b.add_lit(base, (slot * NODE_WORDS + word) as u32);
        b.load(self.nodes, i)
    }
}

/// `x` and `y` in order of entry distance (a stable compare-exchange: `y` first only when strictly nearer).
fn exchange(b: &mut KernelBuilder, x: Child, y: Child) -> (Child, Child) {
    let swap = b.lt(y.t, x.t);
    let swap = b.bind("swap", swap);
    let first = choose(b, swap, y, x);
    let second = choose(b, swap, x, y);
    (bind_child(b, first), bind_child(b, second))
}

/// `yes` where `c` holds, else `no`, part by part.
fn choose(b: &mut KernelBuilder, c: Ex<bool>, yes: Child, no: Child) -> Child {
    Child {
        hit: b.select(c, yes.hit, no.hit),
        t: b.select(c, yes.t, no.t),
        a: b.select(c, yes.a, no.a),
        w7: b.select(c, yes.w7, no.w7),
    }
}

/// `c` with each part bound.
fn bind_child(b: &mut KernelBuilder, c: Child) -> Child {
    let [a, w7] = bind_n(b, "child_ref", [c.a, c.w7]);
    Child {
        hit: b.bind("child_hit", c.hit),
        t: b.bind("child_t", c.t),
        a,
        w7,
    }
}

impl Discipline for WideStack {
    type State = WideWalk;

    /// The walk starts at the wide root (node 0, an internal reference), without a box test of its own:
    /// its slots are tested at the first visit.
    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> WideWalk {
        let zero = b.lit(0u32);
        let inf = r.tmax.unwrap_or_else(|| b.lit(f32::INFINITY));
        let miss = b.lit(MISS);
        let stack = Entries {
            a: b.vec_fill_n(self.len, zero),
            w7: b.vec_fill_n(self.len, zero),
            t: {
                let z = b.lit(0.0f32);
                b.vec_fill_n(self.len, z)
            },
        }
        .pack(b);
        WideWalk {
            node: zero,
            a: zero,
            w7: zero,
            sp: zero,
            stack,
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
        s: WideWalk,
    ) -> StateTuple<Self> {
        let (v, cull) = t.visit_before_pop(b, r, self, s);
        let sp = t.pops_from(b, v.best_id, v.sp);
        let stack = Entries::unpack(b, v.stack);
        let init = WidePop {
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
                let ea = b.vec_index_n(stack.a, top);
                let ew7 = b.vec_index_n(stack.w7, top);
                let et = b.vec_index_n(stack.t, top);
                let [ea, ew7] = bind_n(b, "popped", [ea, ew7]);
                let reach = b.le(et, cull);
                let live = b.lit(0u32);
                let none = b.lit(NO_NODE);
                WidePop {
                    node: b.select(reach, live, none),
                    a: ea,
                    w7: ew7,
                    sp: top,
                }
                .pack(b)
            },
        );
        let p: WidePop = b.bind_fields("popped", popped);
        WideWalk {
            node: p.node,
            a: p.a,
            w7: p.w7,
            sp: p.sp,
            ..v
        }
        .pack(b)
    }

    /// Wide node `node` (word 6 of its reference): its hit children in order of entry distance, the
    /// nearest visited, the others pushed farthest first while there is room.
    fn internal(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: WideWalk,
        node: Ex<u32>,
        _: Ex<u32>,
    ) -> WideWalk {
        let cull = t.cull(b, s.best_t);
        let inf = b.lit(f32::INFINITY);
        let mut kids: Vec<Child> = (0..WIDTH)
            .map(|k| {
                let w: [Ex<u32>; 8] = std::array::from_fn(|i| t.wide_word(b, node, k, i));
                let w = bind_n(b, &format!("slot{k}_"), w);
                let test = t.slab_words(b, r, [w[0], w[1], w[2], w[3], w[4], w[5]], cull);
                let h: Hit = b.bind_fields(&format!("slab{k}"), test);
                let used = b.ne_lit(w[7], EMPTY_SLOT);
                let hit = b.and(h.hit, used);
                let hit = b.bind(&format!("hit{k}"), hit);
                let key = b.select(hit, h.t, inf);
                bind_child(
                    b,
                    Child {
                        hit,
                        t: key,
                        a: w[6],
                        w7: w[7],
                    },
                )
            })
            .collect();
        // A sorting network of four: (0 1) (2 3) (0 2) (1 3) (1 2).
        for (i, j) in [(0, 1), (2, 3), (0, 2), (1, 3), (1, 2)] {
            let (x, y) = exchange(b, kids[i], kids[j]);
            kids[i] = x;
            kids[j] = y;
        }
        // Push the hit children after the nearest, farthest first: the next nearest ends on top.
        let one = b.lit(1u32);
        let (mut stack, mut sp, mut overflow) = (s.stack, s.sp, s.overflow);
        for c in kids[1..].iter().rev() {
            let room = b.lt_lit(sp, t.cfg.stack);
            let push = b.and(c.hit, room);
            let full = b.not(room);
            let lost = b.and(c.hit, full);
            let [push, lost] = bind_n(b, "push", [push, lost]);
            let at = sp;
            // The writes are reached only when `sp < N`: in range by construction (docs/robustness.md).
            stack = b.if_(
                push,
                |b| {
                    let e = Entries::unpack(b, stack);
                    Entries {
                        a: b.vec_write_n(e.a, at, c.a),
                        w7: b.vec_write_n(e.w7, at, c.w7),
                        t: b.vec_write_n(e.t, at, c.t),
                    }
                    .pack(b)
                },
                |_| stack,
            );
            let stack_var = b.bind("pushed", stack);
            stack = stack_var;
            let sp1 = b.add(sp, one);
            let next_sp = b.select(push, sp1, sp);
            sp = b.bind("sp", next_sp);
            let next_overflow = b.select(lost, one, overflow);
            overflow = b.bind("overflow", next_overflow);
        }
        let nearest = kids[0];
        let live = b.lit(0u32);
        let none = b.lit(NO_NODE);
        WideWalk {
            node: b.select(nearest.hit, live, none),
            a: nearest.a,
            w7: nearest.w7,
            sp,
            stack,
            overflow,
            ..s
        }
    }

    fn overflow(&self, _: &mut KernelBuilder, hit: &WideWalk) -> Ex<u32> {
        hit.overflow
    }

    fn kind(
        &self,
        _: &Tracer,
        b: &mut KernelBuilder,
        s: &WideWalk,
    ) -> (Ex<u32>, Ex<u32>, Ex<bool>) {
        let leaf_bit = b.and_lit(s.w7, LEAF_FLAG);
        (s.a, s.w7, b.ne_lit(leaf_bit, 0u32))
    }
}
