//! The traversal loop: one walk ([`Tracer::walk`], the visit of a node and the leaf's triangle loop)
//! parameterised by a [`Discipline`], which states what differs: the full stack (`stack`), the ring with
//! a restart trail (`short-stack`) and the threaded walk (`stackless`).

use lalo_ir::builder::{Buf, DynVector, Ex, Fields, KernelBuilder};

use super::counters::{Counter, Counts};
use super::intersect::Hit;
use super::records::RecordStack;
use super::wide_walk::WideStack;
use super::{bind_n, Query, RayVars, StackElement, Tracer, Traversal, CULL_PAD, NO_NODE};
use crate::bvh::LEAF_FLAG;
use crate::reference::MISS;

/// The deepest BVH (nodes on its longest root-to-leaf path) the restart trail of `short-stack` can walk:
/// one bit of a `u32` per level below the root, and one that says the walk is done.
pub const MAX_TRAIL_DEPTH: u32 = 32;
/// The trail bit of the root's level; once the trail reaches it every level is done.
const ROOT_LEVEL: u32 = 1 << 31;

/// What every traversal ends with.
pub(super) struct Traced {
    /// Distance of the closest hit, +inf for none.
    pub(super) best_t: Ex<f32>,
    /// Its scene triangle id, [`MISS`] for none.
    pub(super) best_id: Ex<u32>,
    /// Its triangle slot, [`MISS`] for none.
    pub(super) best_slot: Ex<u32>,
    /// 1 if the walk may have missed a hit (a lost push, a BVH too deep for the trail).
    pub(super) overflow: Ex<u32>,
    /// The counters of an instrumented kernel (`()` in the timed one).
    pub(super) counts: Ex<Counts>,
}

lalo_ir::fields! {
    /// The state of the walk over the BVH with a full stack.
    pub(super) struct Walk {
        /// The node to visit next, [`NO_NODE`] for none.
        pub(super) node: u32,
        /// Entries in use on the stack.
        pub(super) sp: u32,
        /// Nodes still to visit, farther children pushed at internal nodes.
        pub(super) stack: DynVector<u32>,
        /// Distance of the closest hit so far, +inf for none.
        pub(super) best_t: f32,
        /// Scene triangle id of the closest hit, [`MISS`] for none.
        pub(super) best_id: u32,
        /// Triangle slot of the closest hit, [`MISS`] for none.
        pub(super) best_slot: u32,
        /// 1 once a push has found the stack full.
        pub(super) overflow: u32,
        /// The counters so far.
        pub(super) counts: Counts,
    }
}

lalo_ir::fields! {
    /// The state of the loop over a leaf's triangles: the slot to test, the closest hit so far.
    pub(super) struct Tris {
        pub(super) slot: u32,
        pub(super) best_t: f32,
        pub(super) best_id: u32,
        pub(super) best_slot: u32,
    }
}

lalo_ir::fields! {
    /// The state of the pop loop: the node chosen ([`NO_NODE`] while none is) and the stack pointer.
    struct Pop {
        node: u32,
        sp: u32,
    }
}

lalo_ir::fields! {
    /// The slab tests of an internal node's two children.
    pub(super) struct Children {
        pub(super) left: (bool, f32),
        pub(super) right: (bool, f32),
    }
}

lalo_ir::fields! {
    /// The state of the short-stack walk (Laine 2010, "Restart trail for stackless BVH traversal").
    ///
    /// Levels are bits: the root's is bit 31, its children's bit 30, and so on. A trail bit set at a
    /// level says the walk there is in the last child it has to visit (the farther of two, or the only
    /// one hit), clear that the farther child is still to come.
    struct Short {
        node: u32,
        /// The level bit of `node` (of the node just finished while `node` is [`NO_NODE`]).
        level: u32,
        trail: u32,
        /// Where the next push goes in the ring, `0..N`.
        top: u32,
        /// Live entries in the ring, `0..=N`.
        count: u32,
        stack: DynVector<u32>,
        best_t: f32,
        best_id: u32,
        best_slot: u32,
        overflow: u32,
        counts: Counts,
    }
}

lalo_ir::fields! {
    /// The state of the short-stack pop loop.
    struct ShortPop {
        node: u32,
        level: u32,
        trail: u32,
        top: u32,
        count: u32,
        counts: Counts,
    }
}

lalo_ir::fields! {
    /// The state of the threaded walk: the node to test next and the closest hit so far.
    struct Thread {
        node: u32,
        best_t: f32,
        best_id: u32,
        best_slot: u32,
        counts: Counts,
    }
}

/// The closest hit so far: distance, scene triangle id, triangle slot.
#[derive(Clone, Copy)]
pub(super) struct Best {
    pub(super) t: Ex<f32>,
    pub(super) id: Ex<u32>,
    pub(super) slot: Ex<u32>,
}

/// What the shared walk reads and writes of a discipline's loop state.
pub(super) trait WalkState: Fields {
    /// The node to visit.
    fn node(&self) -> Ex<u32>;
    /// The closest hit so far.
    fn best(&self) -> Best;
    /// The state with `node` to visit next and closest hit `best`.
    fn with(self, node: Ex<u32>, best: Best) -> Self;
    /// The counters so far.
    fn counts(&self) -> Ex<Counts>;
    /// The state with counters `counts`.
    fn with_counts(self, counts: Ex<Counts>) -> Self;
}

macro_rules! walk_state {
    ($($state:ident),*) => {$(
        impl WalkState for $state {
            fn node(&self) -> Ex<u32> {
                self.node
            }
            fn best(&self) -> super::traverse::Best {
                super::traverse::Best { t: self.best_t, id: self.best_id, slot: self.best_slot }
            }
            fn with(self, node: Ex<u32>, best: super::traverse::Best) -> Self {
                $state { node, best_t: best.t, best_id: best.id, best_slot: best.slot, ..self }
            }
            fn counts(&self) -> Ex<super::counters::Counts> {
                self.counts
            }
            fn with_counts(self, counts: Ex<super::counters::Counts>) -> Self {
                $state { counts, ..self }
            }
        }
    )*};
}
walk_state!(Walk, Short, Thread);
pub(super) use walk_state;

/// A stack discipline: what differs between the traversals. The shared walk ([`Tracer::walk`]) loops
/// while there is a node to visit; a discipline says where the walk starts, what one iteration does
/// around the shared visit ([`Tracer::visit`]: a leaf's triangles, or the discipline's choice among an
/// internal node's children) and what the final state reports.
pub(super) trait Discipline {
    /// The loop state.
    type State: WalkState;
    /// The state before the first iteration.
    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> Self::State;
    /// One iteration from state `s`: the next state.
    fn step(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Self::State,
    ) -> StateTuple<Self>;
    /// The state after internal node `s.node()`, whose children are `left` and `right`.
    fn internal(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Self::State,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> Self::State;
    /// The overflow flag of the final state.
    fn overflow(&self, b: &mut KernelBuilder, hit: &Self::State) -> Ex<u32>;
    /// Words 6 and 7 of the node to visit, bound, and whether it is a leaf: read from the node buffer.
    fn kind(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        s: &Self::State,
    ) -> (Ex<u32>, Ex<u32>, Ex<bool>) {
        t.node_kind(b, s.node())
    }
}

/// A discipline's loop state as one tuple.
pub(super) type StateTuple<D> = Ex<<<D as Discipline>::State as Fields>::Tuple>;

/// The full stack: push the farther child, pop until a node in reach.
struct FullStack {
    /// The vector's length, `max(N, 1)`: a stack of 0 entries (a BVH that is one leaf) never pushes, but
    /// its vector has one.
    len: u32,
}

/// The ring with a restart trail.
struct ShortStack {
    /// The ring's length `N >= 1`.
    len: u32,
}

/// The threaded walk: no stack, each node's escape.
struct Threaded {
    escapes: Buf<u32>,
}

impl Tracer {
    /// Walks the BVH from the root as the configuration's traversal says.
    pub(super) fn trace(&self, b: &mut KernelBuilder, r: &RayVars) -> Traced {
        let len = self.cfg.stack.max(1);
        match self.cfg.traversal {
            Traversal::Stack if self.cfg.bvh_width == 4 => self.walk(b, r, &WideStack { len }),
            Traversal::Stack if self.cfg.stack_element == StackElement::Node => {
                self.walk(b, r, &RecordStack { len })
            }
            Traversal::Stack => self.walk(b, r, &FullStack { len }),
            Traversal::ShortStack => self.walk(b, r, &ShortStack { len }),
            Traversal::Stackless => {
                let escapes = self
                    .escapes
                    .expect("the stackless kernel declares the escapes input");
                self.walk(b, r, &Threaded { escapes })
            }
        }
    }

    /// The walk of discipline `d` while there is a node to visit; the final state bound as `hit`.
    fn walk<D: Discipline>(&self, b: &mut KernelBuilder, r: &RayVars, d: &D) -> Traced {
        let init = d.start(self, b, r);
        let walk = b.while_fields(
            "walk",
            init,
            |b, s| b.ne_lit(s.node(), NO_NODE),
            |b, s| d.step(self, b, r, s),
        );
        let hit: D::State = b.bind_fields("hit", walk);
        let overflow = d.overflow(b, &hit);
        let best = hit.best();
        Traced {
            best_t: best.t,
            best_id: best.id,
            best_slot: best.slot,
            overflow,
            counts: hit.counts(),
        }
    }

    /// Visits `s.node()`: a leaf's triangles are tested and the walk goes on at `after_leaf`; an internal
    /// node's children are the discipline's to choose among.
    fn visit<D: Discipline>(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        d: &D,
        s: D::State,
        after_leaf: impl FnOnce(&mut KernelBuilder, Best) -> Ex<u32>,
    ) -> StateTuple<D> {
        let (a, w7, is_leaf) = d.kind(self, b, &s);
        let counts = self.count_one(b, s.counts(), Counter::Visit);
        let s = s.with_counts(counts);
        b.if_(
            is_leaf,
            |b| {
                let tested = b.and_lit(w7, !LEAF_FLAG);
                let counts = self.count(b, s.counts(), Counter::Triangle, tested);
                let s = s.with_counts(counts);
                let best = self.leaf(b, r, a, w7, s.best());
                let next = after_leaf(b, best);
                s.with(next, best).pack(b)
            },
            |b| d.internal(self, b, r, s, a, w7).pack(b),
        )
    }

    /// The visit of a discipline that pops when it chose no child: the state after `s.node()`, bound as
    /// `visited`, and the cull distance of its closest hit, for the pops.
    pub(super) fn visit_before_pop<D: Discipline>(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        d: &D,
        s: D::State,
    ) -> (D::State, Ex<f32>) {
        let visited = self.visit(b, r, d, s, |b, _| b.lit(NO_NODE));
        let v: D::State = b.bind_fields("visited", visited);
        let cull = self.cull(b, v.best().t);
        (v, cull)
    }

    /// For an any-hit walk, whether closest hit `id` is a hit (the walk is done), bound; `None` for a
    /// closest-hit walk.
    pub(super) fn found(&self, b: &mut KernelBuilder, id: Ex<u32>) -> Option<Ex<bool>> {
        (self.cfg.query == Query::Any).then(|| {
            let found = b.ne_lit(id, MISS);
            b.bind("found", found)
        })
    }

    /// The stack pointer the pops start from after a visit: `sp`, or 0 when an any-hit walk has found its
    /// hit (`id` is the closest hit's), so that nothing is popped and the walk ends.
    pub(super) fn pops_from(&self, b: &mut KernelBuilder, id: Ex<u32>, sp: Ex<u32>) -> Ex<u32> {
        match self.found(b, id) {
            Some(found) => {
                let zero = b.lit(0u32);
                b.select(found, zero, sp)
            }
            None => sp,
        }
    }

    /// The root if the ray meets its box, else [`NO_NODE`].
    pub(super) fn first_node(&self, b: &mut KernelBuilder, r: &RayVars) -> Ex<u32> {
        let root = b.lit(0u32);
        let inf = b.lit(f32::INFINITY);
        let root_test = self.slab(b, r, root, inf);
        let root_hit = Hit::unpack(b, root_test).hit;
        let none = b.lit(NO_NODE);
        b.select(root_hit, root, none)
    }

    /// Boxes entered beyond this distance are culled: the closest hit `best_t` padded, bound.
    pub(super) fn cull(&self, b: &mut KernelBuilder, best_t: Ex<f32>) -> Ex<f32> {
        let cull = b.mul_lit(best_t, CULL_PAD);
        b.bind("cull", cull)
    }

    /// Words 6 and 7 of `node`, bound, and whether it is a leaf.
    fn node_kind(&self, b: &mut KernelBuilder, node: Ex<u32>) -> (Ex<u32>, Ex<u32>, Ex<bool>) {
        let a = self.node_word(b, node, 6);
        let w7 = self.node_word(b, node, 7);
        let [a, w7] = bind_n(b, "child", [a, w7]);
        let leaf_bit = b.and_lit(w7, LEAF_FLAG);
        (a, w7, b.ne_lit(leaf_bit, 0u32))
    }

    /// A leaf's triangles `first .. first + count` (`w7` its word 7) tested against the closest hit
    /// `best`; the new closest hit.
    fn leaf(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        first: Ex<u32>,
        w7: Ex<u32>,
        best: Best,
    ) -> Best {
        let count = b.and_lit(w7, !LEAF_FLAG);
        let end = b.add(first, count);
        let end = b.bind("end", end);
        let init = Tris {
            slot: first,
            best_t: best.t,
            best_id: best.id,
            best_slot: best.slot,
        };
        let tris = b.while_fields(
            "tri",
            init,
            |b, q| b.lt(q.slot, end),
            |b, q| self.test_triangle(b, r, q).pack(b),
        );
        let leaf: Tris = b.bind_fields("leaf", tris);
        Best {
            t: leaf.best_t,
            id: leaf.best_id,
            slot: leaf.best_slot,
        }
    }

    /// Tests triangle slot `q.slot` and keeps the least `(t, scene id)`.
    fn test_triangle(&self, b: &mut KernelBuilder, r: &RayVars, q: Tris) -> Tris {
        let test = self.triangle(b, r, q.slot, q.best_t);
        let test: Hit = b.bind_fields("test", test);
        let id_slot = super::intersect::row(b, self.ids, q.slot, 1);
        keep_closer(b, (self.ids, id_slot), q, test.hit, test.t)
    }

    /// The slab tests of both children of an internal node against the closest hit `best_t`, bound.
    fn children(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        best_t: Ex<f32>,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> (Hit, Hit) {
        let cull = self.cull(b, best_t);
        let slabs = Children {
            left: self.slab(b, r, left, cull),
            right: self.slab(b, r, right, cull),
        }
        .pack(b);
        let slabs: Children = b.bind_fields("slabs", slabs);
        (Hit::unpack(b, slabs.left), Hit::unpack(b, slabs.right))
    }

    /// Node `stack[top]` (`top` an in-range index expression, bound here as `top`) if its box is still
    /// within `cull`, else [`NO_NODE`]; and `top`.
    fn take(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        stack: Ex<DynVector<u32>>,
        top: Ex<u32>,
        cull: Ex<f32>,
    ) -> (Ex<u32>, Ex<u32>) {
        let top = b.bind("top", top);
        let n = b.vec_index_n(stack, top);
        let n = b.bind("popped", n);
        let test = self.slab(b, r, n, cull);
        let reach = Hit::unpack(b, test).hit;
        let none = b.lit(NO_NODE);
        (b.select(reach, n, none), top)
    }
}

/// The loop over a leaf's triangles after testing slot `q.slot` (`hit` at distance `t`): the next slot
/// and the least `(t, scene id)`, with the scene id read from `ids` at `id_slot` (`q.slot`, or it clamped
/// to the table).
pub(super) fn keep_closer(
    b: &mut KernelBuilder,
    (ids, id_slot): (Buf<u32>, Ex<u32>),
    q: Tris,
    hit: Ex<bool>,
    t: Ex<f32>,
) -> Tris {
    let id = b.load(ids, id_slot);
    let id = b.bind("id", id);
    let nearer = b.lt(t, q.best_t);
    let same = b.eq(t, q.best_t);
    let smaller = b.lt(id, q.best_id);
    let tie = b.and(same, smaller);
    let better = b.or(nearer, tie);
    let take = b.and(hit, better);
    let take = b.bind("take", take);
    Tris {
        slot: b.add_lit(q.slot, 1u32),
        best_t: b.select(take, t, q.best_t),
        best_id: b.select(take, id, q.best_id),
        best_slot: b.select(take, q.slot, q.best_slot),
    }
}

impl Discipline for FullStack {
    type State = Walk;

    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> Walk {
        let zero = b.lit(0u32);
        let inf = r.tmax.unwrap_or_else(|| b.lit(f32::INFINITY));
        let miss = b.lit(MISS);
        Walk {
            node: t.first_node(b, r),
            sp: zero,
            stack: b.vec_fill_n(self.len, zero),
            best_t: inf,
            best_id: miss,
            best_slot: miss,
            overflow: zero,
            counts: t.counts_start(b),
        }
    }

    /// Visit `s.node`, then, if no child was chosen, pop until a node still worth visiting is found or
    /// the stack is empty.
    fn step(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars, s: Walk) -> StateTuple<Self> {
        let (v, cull) = t.visit_before_pop(b, r, self, s);
        let sp = t.pops_from(b, v.best_id, v.sp);
        let init = Pop { node: v.node, sp };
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
                let (node, top) = t.take(b, r, v.stack, top, cull);
                Pop { node, sp: top }.pack(b)
            },
        );
        let p: Pop = b.bind_fields("popped", popped);
        Walk {
            node: p.node,
            sp: p.sp,
            ..v
        }
        .pack(b)
    }

    /// Continue with the nearer hit child, pushing the farther if both are hit.
    fn internal(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Walk,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> Walk {
        let (l, rt) = t.children(b, r, s.best_t, left, right);
        let both = b.and(l.hit, rt.hit);
        let left_nearer = b.le(l.t, rt.t);
        let room = b.lt_lit(s.sp, t.cfg.stack);
        let push = b.and(both, room);
        let full = b.not(room);
        let lost = b.and(both, full);
        let [hl, hr, both, left_nearer, push, lost] =
            bind_n(b, "choice", [l.hit, rt.hit, both, left_nearer, push, lost]);
        let farther = b.select(left_nearer, right, left);
        // The write is reached only when `sp < N`: in range by construction (docs/robustness.md).
        let stack = b.if_(push, |b| b.vec_write_n(s.stack, s.sp, farther), |_| s.stack);
        let one = b.lit(1u32);
        let sp1 = b.add(s.sp, one);
        let none = b.lit(NO_NODE);
        let nearer = b.select(left_nearer, left, right);
        let only_right = b.select(hr, right, none);
        let one_child = b.select(hl, left, only_right);
        Walk {
            node: b.select(both, nearer, one_child),
            sp: b.select(push, sp1, s.sp),
            stack,
            overflow: b.select(lost, one, s.overflow),
            ..s
        }
    }

    fn overflow(&self, _: &mut KernelBuilder, hit: &Walk) -> Ex<u32> {
        hit.overflow
    }
}

/// Finishing a node at level `L` (a leaf, an internal node with no child hit, a popped node now out of
/// reach) adds `L` to the trail with the bits below `L` cleared; the ring's top entry, or a restart at
/// the root, continues the walk. Why every `N >= 1` finds the full stack's closest hit:
/// docs/robustness.md#the-short-stack-finds-the-full-stacks-hit.
impl Discipline for ShortStack {
    type State = Short;

    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> Short {
        let zero = b.lit(0u32);
        let inf = r.tmax.unwrap_or_else(|| b.lit(f32::INFINITY));
        let miss = b.lit(MISS);
        Short {
            node: t.first_node(b, r),
            level: b.lit(ROOT_LEVEL),
            trail: zero,
            top: zero,
            count: zero,
            stack: b.vec_fill_n(self.len, zero),
            best_t: inf,
            best_id: miss,
            best_slot: miss,
            overflow: zero,
            counts: t.counts_start(b),
        }
    }

    /// Visit `s.node`, then, while no node is chosen and the walk is not done, finish the current level
    /// in the trail and take the next node from the ring, or restart at the root when the ring is empty.
    fn step(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars, s: Short) -> StateTuple<Self> {
        let (v, cull) = t.visit_before_pop(b, r, self, s);
        // An any-hit walk that found one marks the trail done: the walk ends.
        let trail = match t.found(b, v.best_id) {
            Some(found) => {
                let done = b.lit(ROOT_LEVEL);
                b.select(found, done, v.trail)
            }
            None => v.trail,
        };
        let init = ShortPop {
            node: v.node,
            level: v.level,
            trail,
            top: v.top,
            count: v.count,
            counts: v.counts,
        };
        let popped = b.while_fields(
            "pop",
            init,
            |b, p| {
                let want = b.eq_lit(p.node, NO_NODE);
                let root_bit = b.and_lit(p.trail, ROOT_LEVEL);
                let running = b.eq_lit(root_bit, 0u32);
                b.and(want, running)
            },
            |b, p| {
                // trail = (trail with the bits below `level` cleared) + level.
                let zero = b.lit(0u32);
                let at_or_above = b.sub(zero, p.level);
                let kept = b.and(p.trail, at_or_above);
                let trail = b.add(kept, p.level);
                let trail = b.bind("trail", trail);
                let root_bit = b.and_lit(trail, ROOT_LEVEL);
                let finished = b.ne(root_bit, zero);
                let has = b.gt(p.count, zero);
                let [finished, has] = bind_n(b, "pop_state", [finished, has]);
                b.if_(
                    finished,
                    |b| ShortPop { trail, ..p }.pack(b),
                    |b| {
                        b.if_(
                            has,
                            |b| self.ring_pop(t, b, r, p, v.stack, trail, cull).pack(b),
                            |b| {
                                ShortPop {
                                    node: b.lit(0u32),
                                    level: b.lit(ROOT_LEVEL),
                                    trail,
                                    counts: t.count_one(b, p.counts, Counter::Restart),
                                    ..p
                                }
                                .pack(b)
                            },
                        )
                    },
                )
            },
        );
        let p: ShortPop = b.bind_fields("popped", popped);
        Short {
            node: p.node,
            level: p.level,
            trail: p.trail,
            top: p.top,
            count: p.count,
            counts: p.counts,
            ..v
        }
        .pack(b)
    }

    /// With both children hit, the nearer if the trail says the walk has not been there (pushing the
    /// farther), else the farther; with one hit, that one (its trail bit set: no sibling to come back
    /// for); with none, nothing.
    fn internal(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        s: Short,
        left: Ex<u32>,
        right: Ex<u32>,
    ) -> Short {
        let (l, rt) = t.children(b, r, s.best_t, left, right);
        let both = b.and(l.hit, rt.hit);
        let any = b.or(l.hit, rt.hit);
        let left_nearer = b.le(l.t, rt.t);
        let one = b.lit(1u32);
        let child_level = b.shr(s.level, one);
        let zero = b.lit(0u32);
        let in_trail = b.and(s.trail, child_level);
        let taken = b.ne(in_trail, zero);
        // A level below bit 0 has no trail bit: the BVH is deeper than the trail (the host refuses such
        // a BVH; the kernel marks the pixel rather than loop).
        let too_deep = b.eq(child_level, zero);
        let child_level = b.bind("child_level", child_level);
        let [hl, hr, both, any, left_nearer, taken, too_deep] = bind_n(
            b,
            "choice",
            [l.hit, rt.hit, both, any, left_nearer, taken, too_deep],
        );
        let not_taken = b.not(taken);
        let push = b.and(both, not_taken);
        let fits = b.not(too_deep);
        let push = b.and(push, fits);
        let push = b.bind("push", push);
        let nearer = b.select(left_nearer, left, right);
        let farther = b.select(left_nearer, right, left);
        let farther = b.bind("farther", farther);
        let none = b.lit(NO_NODE);
        let only_right = b.select(hr, right, none);
        let one_child = b.select(hl, left, only_right);
        let of_both = b.select(taken, farther, nearer);
        let next = b.select(both, of_both, one_child);
        let next = b.select(too_deep, none, next);
        // The write is at `top < N`: in range by construction (docs/robustness.md).
        let stack = b.if_(
            push,
            |b| b.vec_write_n(s.stack, s.top, farther),
            |_| s.stack,
        );
        let top1 = b.add(s.top, one);
        let top1 = b.bind("top1", top1);
        let wraps = b.eq_lit(top1, self.len);
        let next_top = b.select(wraps, zero, top1);
        let count1 = b.add(s.count, one);
        let count1 = b.min_lit(count1, self.len);
        let single = b.not(both);
        let single = b.and(any, single);
        let marked = b.or(s.trail, child_level);
        let trail = b.select(single, marked, s.trail);
        let done = b.lit(ROOT_LEVEL);
        let deep_hit = b.and(too_deep, any);
        let deep_hit = b.bind("deep_hit", deep_hit);
        Short {
            node: next,
            level: b.select(any, child_level, s.level),
            trail: b.select(deep_hit, done, trail),
            top: b.select(push, next_top, s.top),
            count: b.select(push, count1, s.count),
            stack,
            overflow: b.select(deep_hit, one, s.overflow),
            ..s
        }
    }

    fn overflow(&self, _: &mut KernelBuilder, hit: &Short) -> Ex<u32> {
        hit.overflow
    }
}

impl ShortStack {
    /// Takes the ring's newest entry, at the trail's deepest set level, keeping it if its box is still in
    /// reach.
    #[allow(clippy::too_many_arguments)]
    fn ring_pop(
        &self,
        t: &Tracer,
        b: &mut KernelBuilder,
        r: &RayVars,
        p: ShortPop,
        ring: Ex<DynVector<u32>>,
        trail: Ex<u32>,
        cull: Ex<f32>,
    ) -> ShortPop {
        let at_start = b.eq_lit(p.top, 0u32);
        let below = b.sub_lit(p.top, 1u32);
        let last = b.lit(self.len - 1);
        // `top < N`: in range by construction.
        let top = b.select(at_start, last, below);
        let (node, top) = t.take(b, r, ring, top, cull);
        let zero = b.lit(0u32);
        let neg = b.sub(zero, trail);
        ShortPop {
            node,
            level: b.and(trail, neg),
            trail,
            top,
            count: b.sub_lit(p.count, 1u32),
            counts: p.counts,
        }
    }
}

/// Test the node's box; if it is hit, a leaf's triangles are tested and an internal node continues with
/// its left child, else (and after a leaf) the walk goes to the node's escape, the next node in
/// depth-first order outside its subtree.
impl Discipline for Threaded {
    type State = Thread;

    fn start(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars) -> Thread {
        let zero = b.lit(0u32);
        let inf = r.tmax.unwrap_or_else(|| b.lit(f32::INFINITY));
        let miss = b.lit(MISS);
        Thread {
            node: zero,
            best_t: inf,
            best_id: miss,
            best_slot: miss,
            counts: t.counts_start(b),
        }
    }

    fn step(&self, t: &Tracer, b: &mut KernelBuilder, r: &RayVars, s: Thread) -> StateTuple<Self> {
        let cull = t.cull(b, s.best_t);
        let test = t.slab(b, r, s.node, cull);
        let enter = Hit::unpack(b, test).hit;
        let enter = b.bind("enter", enter);
        let node = super::intersect::row(b, self.escapes, s.node, 1);
        let escape = b.load(self.escapes, node);
        let escape = b.bind("escape", escape);
        b.if_(
            enter,
            |b| {
                t.visit(b, r, self, s, |b, best| match t.found(b, best.id) {
                    Some(found) => {
                        let none = b.lit(NO_NODE);
                        b.select(found, none, escape)
                    }
                    None => escape,
                })
            },
            |b| Thread { node: escape, ..s }.pack(b),
        )
    }

    fn internal(
        &self,
        _: &Tracer,
        _: &mut KernelBuilder,
        _: &RayVars,
        s: Thread,
        left: Ex<u32>,
        _: Ex<u32>,
    ) -> Thread {
        Thread { node: left, ..s }
    }

    fn overflow(&self, b: &mut KernelBuilder, _: &Thread) -> Ex<u32> {
        b.lit(0u32)
    }
}
