//! global-stack: every vector lives in a slab of one scratch buffer, and a memory token orders the accesses.
//!
//! Each vector value is assigned a *region* of the per-invocation slab at compile time; at run time the vector
//! is only a token (`Type::Token`), standing for the stores made so far. Regions are assigned per leaf:
//!
//! - `vec_fill` opens a new region; `vec_write` stays in its input's region (in place, which the linearity
//!   analysis makes sound: the input is never used again); bindings, tuples and projections keep regions.
//! - An `if` whose arms end in different regions gets a region of its own, and each arm copies into it.
//! - A `while` state adopts its init's region when the init is a fresh value (not a variable that may be used
//!   again), else it gets a region of its own and the init is copied in; a body that ends in another region
//!   copies back into the state's region (all loads before all stores, so swapping two state vectors works).
//!
//! So two live values never share a region except along one chain of in-place writes, and a value that must
//! survive an iteration is always in a region that nothing inside the loop opens afresh.
//!
//! Elements are stored as `u32`: `f32` and `i32` bitcast, `bool` as 0 or 1. Under `restrict` an index is
//! clamped to `N - 1`; under `read-zero-skip-write` the access is clamped too (so it stays in the slab) and an
//! index `>= N` reads zero, or stores back the word already there (no branch, as the structured form does
//! for native arrays); under `unchecked` it is used as it is. Offsets are `tid * P + base + i` (thread-major) or `(base + i) * threads + tid`
//! (interleaved), with `tid = global_id.y * grid_size.x + global_id.x` and `threads = grid_size.x *
//! grid_size.y`, bound once at the top of the kernel; for workgroup-stack ([`Slabs::Workgroup`]) they are
//! `(base + i) * 64 + lid` in the workgroup's own memory, `lid` the invocation's index in its workgroup
//! (`(global_id.y & 7) * 8 + (global_id.x & 7)` in 2D, `global_id.x & 63` in 1D: dispatches start on
//! workgroup boundaries, so this is the hardware's local index).

use super::build::{Atom, Lets, Out};
use super::Layout;
use lalo_ir::linearity::vec_leaves;
use lalo_ir::verify::KernelInfo;
use lalo_ir::WORKGROUP_INVOCATIONS;
use lalo_ir::{
    Axis, BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Scratch, ScratchLayout,
    Span, Type, VarId,
};
use std::collections::HashMap;

/// A slab region: `len` elements from `base` within each invocation's slab.
#[derive(Clone, Copy, Debug)]
struct Region {
    base: u32,
    len: u32,
}

type RegionId = usize;

/// The region of one vec component, and whether the value is fresh (no variable may still refer to it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Leaf {
    region: RegionId,
    fresh: bool,
}

/// Where the slabs of a stack lowering live.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Slabs {
    /// In the global scratch buffer, in this layout (global-stack).
    Global(Layout),
    /// In each workgroup's own memory, lane-interleaved (workgroup-stack).
    Workgroup,
}

/// Lowers every vector of `k` (verified as `info`, and linear) to scratch accesses in `layout`, out-of-range
/// indices as `bounds` says.
pub(crate) fn stack_kernel(
    k: &Kernel,
    info: &KernelInfo,
    layout: Slabs,
    bounds: BoundsPolicy,
) -> Kernel {
    let parents = k.use_counts();
    let mut out = Out::new(k);
    let tid = out.k.add_var("tid");
    let threads = out.k.add_var("threads");
    let slab = out.k.add_var("slab");
    let mut s = Stacker {
        src: k,
        info,
        layout,
        bounds,
        out,
        parents,
        memo: vec![None; k.exprs.len()],
        var_leaves: HashMap::new(),
        regions: Vec::new(),
        tid,
        threads,
        slab,
    };
    let body = s.rw(k.body).0;
    let per_invocation: u32 = s.regions.iter().map(|r| r.len).sum();
    let mut out = s.out;
    if per_invocation == 0 {
        out.k.body = body;
        return out.k;
    }
    // The invocation's place in the grid, bound once for every offset.
    let sp = k.span(k.body);
    let mut lets = Lets::default();
    let (gx, gy) = (
        out.add(Expr::GlobalId(Axis::X), sp),
        out.add(Expr::GlobalId(Axis::Y), sp),
    );
    let (w, h) = (
        out.add(Expr::GridSize(Axis::X), sp),
        out.add(Expr::GridSize(Axis::Y), sp),
    );
    let w2 = out.add(Expr::GridSize(Axis::X), sp);
    let row = out.prim(PrimOp::Mul, vec![gy, w], sp);
    let tid_value = out.prim(PrimOp::Add, vec![row, gx], sp);
    lets.0.push((tid, tid_value, sp));
    match layout {
        Slabs::Global(Layout::ThreadMajor) => {
            let t = out.add(Expr::Var(tid), sp);
            let p = out.u32(per_invocation, sp);
            let slab_value = out.prim(PrimOp::Mul, vec![t, p], sp);
            lets.0.push((slab, slab_value, sp));
        }
        Slabs::Global(Layout::Interleaved) => {
            let threads_value = out.prim(PrimOp::Mul, vec![w2, h], sp);
            lets.0.push((threads, threads_value, sp));
        }
        Slabs::Workgroup => {
            // The local index, held in `slab`.
            let (wx, _) = k.grid.workgroup();
            let x = out.add(Expr::GlobalId(Axis::X), sp);
            let mx = out.u32(wx - 1, sp);
            let lx = out.prim(PrimOp::And, vec![x, mx], sp);
            let lid = if k.grid.dims == 2 {
                let y = out.add(Expr::GlobalId(Axis::Y), sp);
                let my = out.u32(WORKGROUP_INVOCATIONS / wx - 1, sp);
                let ly = out.prim(PrimOp::And, vec![y, my], sp);
                let w = out.u32(wx, sp);
                let row = out.prim(PrimOp::Mul, vec![ly, w], sp);
                out.prim(PrimOp::Add, vec![row, lx], sp)
            } else {
                lx
            };
            lets.0.push((slab, lid, sp));
        }
    }
    out.k.body = out.wrap(lets, body);
    out.k.scratch = Some(Scratch {
        elem: Scalar::U32,
        per_invocation,
        layout: match layout {
            Slabs::Global(Layout::ThreadMajor) => ScratchLayout::ThreadMajor,
            Slabs::Global(Layout::Interleaved) => ScratchLayout::Interleaved,
            Slabs::Workgroup => ScratchLayout::Workgroup,
        },
    });
    out.k
}

struct Stacker<'a> {
    src: &'a Kernel,
    info: &'a KernelInfo,
    layout: Slabs,
    bounds: BoundsPolicy,
    out: Out,
    parents: Vec<u32>,
    memo: Vec<Option<(ExprId, Vec<Leaf>)>>,
    var_leaves: HashMap<VarId, Vec<Leaf>>,
    regions: Vec<Region>,
    tid: VarId,
    threads: VarId,
    slab: VarId,
}

impl Stacker<'_> {
    fn rw(&mut self, e: ExprId) -> (ExprId, Vec<Leaf>) {
        if let Some(done) = &self.memo[e.index()] {
            return done.clone();
        }
        let (new, mut leaves) = lalo_ir::stack::with_room(|| self.rw_node(e));
        if self.parents[e.index()] > 1 {
            // Every parent sees the same value: none may treat it as its own.
            leaves.iter_mut().for_each(|l| l.fresh = false);
        }
        self.memo[e.index()] = Some((new, leaves.clone()));
        (new, leaves)
    }

    fn new_region(&mut self, len: u32) -> RegionId {
        let base = self.regions.iter().map(|r| r.len).sum();
        self.regions.push(Region { base, len });
        self.regions.len() - 1
    }

    fn vec_type(&self, v: ExprId) -> (Scalar, u32) {
        match self.info.ty(v) {
            Type::Vec { elem, len } => (*elem, *len),
            other => unreachable!("a verified vec operand has a vec type, not {other}"),
        }
    }

    fn rw_node(&mut self, e: ExprId) -> (ExprId, Vec<Leaf>) {
        let span = self.src.span(e);
        match self.src.expr(e) {
            Expr::Var(v) => {
                let leaves = self.var_leaves.get(v).cloned().unwrap_or_default();
                let node = self.out.add(Expr::Var(*v), span);
                (
                    node,
                    leaves
                        .into_iter()
                        .map(|l| Leaf { fresh: false, ..l })
                        .collect(),
                )
            }
            Expr::Proj { tuple, index } => {
                let (t, leaves) = self.rw(*tuple);
                let Type::Tuple(ts) = self.info.ty(*tuple) else {
                    unreachable!("a verified projection is of a tuple")
                };
                let start: usize = ts[..*index as usize].iter().map(vec_leaves).sum();
                let len = vec_leaves(&ts[*index as usize]);
                let node = self.out.proj(t, *index, span);
                (node, leaves[start..start + len].to_vec())
            }
            Expr::Tuple(xs) => {
                let mut parts = Vec::with_capacity(xs.len());
                let mut leaves = Vec::new();
                for &x in xs {
                    let (p, l) = self.rw(x);
                    parts.push(p);
                    leaves.extend(l);
                }
                (self.out.add(Expr::Tuple(parts), span), leaves)
            }
            Expr::Let { var, value, body } => {
                let (value, leaves) = self.rw(*value);
                self.var_leaves.insert(*var, leaves);
                let (body, leaves) = self.rw(*body);
                let node = self.out.add(
                    Expr::Let {
                        var: *var,
                        value,
                        body,
                    },
                    span,
                );
                (node, leaves)
            }
            Expr::Cond { cond, then, els } => {
                let ty = self.info.ty(e);
                let cond = self.rw(*cond).0;
                let (then, lt) = self.rw(*then);
                let (els, le) = self.rw(*els);
                let leaves: Vec<Leaf> = lt
                    .iter()
                    .zip(&le)
                    .map(|(a, b)| {
                        if a.region == b.region {
                            Leaf {
                                region: a.region,
                                fresh: a.fresh && b.fresh,
                            }
                        } else {
                            let len = self.regions[a.region].len;
                            Leaf {
                                region: self.new_region(len),
                                fresh: true,
                            }
                        }
                    })
                    .collect();
                let then = self.retarget(then, ty, &lt, &leaves, span);
                let els = self.retarget(els, ty, &le, &leaves, span);
                (self.out.add(Expr::Cond { cond, then, els }, span), leaves)
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => {
                let ty = self.info.ty(e);
                let (init, li) = self.rw(*init);
                let mut leaves: Vec<Leaf> = Vec::with_capacity(li.len());
                for (k, l) in li.iter().enumerate() {
                    let taken = li[..k].iter().any(|o| o.region == l.region);
                    let region = if l.fresh && !taken {
                        l.region
                    } else {
                        self.new_region(self.regions[l.region].len)
                    };
                    leaves.push(Leaf {
                        region,
                        fresh: true,
                    });
                }
                let init = self.retarget(init, ty, &li, &leaves, span);
                self.var_leaves.insert(*state, leaves.clone());
                let cond = self.rw(*cond).0;
                let (body, lb) = self.rw(*body);
                let body = self.retarget(body, ty, &lb, &leaves, span);
                let node = self.out.add(
                    Expr::While {
                        state: *state,
                        init,
                        cond,
                        body,
                    },
                    span,
                );
                (node, leaves)
            }
            Expr::VecFill { len, value } => {
                let (elem, _) = self.vec_type(e);
                let region = self.new_region(*len);
                let value = self.rw(*value).0;
                let word = self.encode(value, elem, span);
                let mut lets = Lets::default();
                let w = self.out.atom(word, "fill", span, &mut lets);
                let mut tok = self.out.add(Expr::TokenStart, span);
                for j in 0..*len {
                    let off = self.const_offset(region, j, span);
                    let value = self.out.get(w, span);
                    tok = self.out.add(
                        Expr::ScratchStore {
                            token: tok,
                            offset: off,
                            value,
                        },
                        span,
                    );
                }
                let node = self.out.wrap(lets, tok);
                (
                    node,
                    vec![Leaf {
                        region,
                        fresh: true,
                    }],
                )
            }
            Expr::VecIndex { vec, index } => {
                let (elem, len) = self.vec_type(*vec);
                let (token, lv) = self.rw(*vec);
                let index = self.rw(*index).0;
                let mut lets = Lets::default();
                let i = self.out.atom(index, "index", span, &mut lets);
                let at = self.out.get(i, span);
                let offset = self.dyn_offset(lv[0].region, at, len, span);
                let word = self.out.add(
                    Expr::ScratchLoad {
                        elem: Scalar::U32,
                        token,
                        offset,
                    },
                    span,
                );
                let x = self.decode(word, elem, span);
                let x = match self.inside(i, len, span) {
                    Some(ok) => {
                        let zero = self.out.lit(Literal::zero(elem), span);
                        self.out.prim(PrimOp::Select, vec![ok, x, zero], span)
                    }
                    None => x,
                };
                (self.out.wrap(lets, x), Vec::new())
            }
            Expr::VecWrite { vec, index, value } => {
                let (elem, len) = self.vec_type(*vec);
                let (token, lv) = self.rw(*vec);
                let index = self.rw(*index).0;
                let value = self.rw(*value).0;
                let mut lets = Lets::default();
                let i = self.out.atom(index, "index", span, &mut lets);
                let at = self.out.get(i, span);
                let offset = self.dyn_offset(lv[0].region, at, len, span);
                let value = self.encode(value, elem, span);
                let (token, offset, value) = match self.inside(i, len, span) {
                    Some(ok) => {
                        // A skipped write stores back the word it would have replaced.
                        let tok = self.out.atom(token, "token", span, &mut lets);
                        let off = self.out.atom(offset, "offset", span, &mut lets);
                        let (t, o) = (self.out.get(tok, span), self.out.get(off, span));
                        let old = self.out.add(
                            Expr::ScratchLoad {
                                elem: Scalar::U32,
                                token: t,
                                offset: o,
                            },
                            span,
                        );
                        let value = self.out.prim(PrimOp::Select, vec![ok, value, old], span);
                        (self.out.get(tok, span), self.out.get(off, span), value)
                    }
                    None => (token, offset, value),
                };
                let node = self.out.add(
                    Expr::ScratchStore {
                        token,
                        offset,
                        value,
                    },
                    span,
                );
                (
                    self.out.wrap(lets, node),
                    vec![Leaf {
                        region: lv[0].region,
                        fresh: true,
                    }],
                )
            }
            other => {
                let node = other.map_children(|c| self.rw(c).0);
                (self.out.add(node, span), Vec::new())
            }
        }
    }

    /// `x` (of type `elem`) as the `u32` word the slab holds.
    fn encode(&mut self, x: ExprId, elem: Scalar, span: Span) -> ExprId {
        self.word_cast(x, elem, Scalar::U32, span)
    }

    /// The slab word `w` read back as `elem`.
    fn decode(&mut self, w: ExprId, elem: Scalar, span: Span) -> ExprId {
        self.word_cast(w, elem, elem, span)
    }

    /// `x` converted to `to` between `elem` and its word: nothing for `u32`, a cast for `bool` (0 or 1),
    /// a bitcast for `i32` and `f32` (so every bit, NaN payloads and -0.0 included, survives).
    fn word_cast(&mut self, x: ExprId, elem: Scalar, to: Scalar, span: Span) -> ExprId {
        match elem {
            Scalar::U32 => x,
            Scalar::Bool => self.out.add(Expr::Cast { to, arg: x }, span),
            Scalar::I32 | Scalar::F32 => self.out.add(Expr::Bitcast { to, arg: x }, span),
        }
    }

    fn var(&mut self, v: VarId, span: Span) -> ExprId {
        self.out.add(Expr::Var(v), span)
    }

    /// The absolute offset of slab position `pos` (a `u32` node) in this invocation.
    fn offset(&mut self, pos: ExprId, span: Span) -> ExprId {
        match self.layout {
            Slabs::Global(Layout::ThreadMajor) => {
                let slab = self.var(self.slab, span);
                self.out.prim(PrimOp::Add, vec![slab, pos], span)
            }
            Slabs::Global(Layout::Interleaved) => {
                let threads = self.var(self.threads, span);
                let tid = self.var(self.tid, span);
                let row = self.out.prim(PrimOp::Mul, vec![pos, threads], span);
                self.out.prim(PrimOp::Add, vec![row, tid], span)
            }
            Slabs::Workgroup => {
                let lid = self.var(self.slab, span);
                let g = self.out.u32(WORKGROUP_INVOCATIONS, span);
                let row = self.out.prim(PrimOp::Mul, vec![pos, g], span);
                self.out.prim(PrimOp::Add, vec![row, lid], span)
            }
        }
    }

    fn const_offset(&mut self, region: RegionId, j: u32, span: Span) -> ExprId {
        let pos = self.out.u32(self.regions[region].base + j, span);
        self.offset(pos, span)
    }

    /// The offset of element `index` of `region`: `min(index, len - 1)` unless the policy is `unchecked`.
    fn dyn_offset(&mut self, region: RegionId, index: ExprId, len: u32, span: Span) -> ExprId {
        let at = if self.bounds == BoundsPolicy::Unchecked {
            index
        } else {
            let last = self.out.u32(len - 1, span);
            self.out.prim(PrimOp::Min, vec![index, last], span)
        };
        let base = self.out.u32(self.regions[region].base, span);
        let pos = self.out.prim(PrimOp::Add, vec![base, at], span);
        self.offset(pos, span)
    }

    /// `lt(i, len)`, the guard of an access under `read-zero-skip-write`; `None` under the other policies.
    fn inside(&mut self, i: Atom, len: u32, span: Span) -> Option<ExprId> {
        if self.bounds != BoundsPolicy::ReadZeroSkipWrite {
            return None;
        }
        let i = self.out.get(i, span);
        let n = self.out.u32(len, span);
        Some(self.out.prim(PrimOp::Lt, vec![i, n], span))
    }

    /// `value` (of source type `ty`, its vec leaves in regions `from`) with every leaf moved to `to`: leaves in
    /// another region are copied, all loads first.
    fn retarget(
        &mut self,
        value: ExprId,
        ty: &Type,
        from: &[Leaf],
        to: &[Leaf],
        span: Span,
    ) -> ExprId {
        if from.iter().zip(to).all(|(a, b)| a.region == b.region) {
            return value;
        }
        let mut lets = Lets::default();
        let moved = self.out.k.add_var("moved");
        lets.0.push((moved, value, span));
        let whole = self.var(moved, span);
        let mut loads = Vec::new();
        let mut leaf = 0;
        self.load_moved(whole, ty, from, to, &mut leaf, &mut loads, &mut lets, span);
        let whole = self.var(moved, span);
        let mut leaf = 0;
        let mut loads = loads.into_iter();
        let rebuilt = self.store_moved(whole, ty, from, to, &mut leaf, &mut loads, span);
        self.out.wrap(lets, rebuilt)
    }

    /// Binds every element of each leaf of `v` that changes region, in leaf order.
    #[allow(clippy::too_many_arguments)]
    fn load_moved(
        &mut self,
        v: ExprId,
        ty: &Type,
        from: &[Leaf],
        to: &[Leaf],
        leaf: &mut usize,
        loads: &mut Vec<VarId>,
        lets: &mut Lets,
        span: Span,
    ) {
        match ty {
            Type::Vec { len, .. } => {
                let (src, dst) = (from[*leaf].region, to[*leaf].region);
                *leaf += 1;
                if src == dst {
                    return;
                }
                for j in 0..*len {
                    let offset = self.const_offset(src, j, span);
                    let load = self.out.add(
                        Expr::ScratchLoad {
                            elem: Scalar::U32,
                            token: v,
                            offset,
                        },
                        span,
                    );
                    let x = self.out.k.add_var("word");
                    lets.0.push((x, load, span));
                    loads.push(x);
                }
            }
            Type::Tuple(ts) => {
                for (i, t) in ts.iter().enumerate() {
                    if vec_leaves(t) == 0 {
                        continue;
                    }
                    let p = self.out.proj(v, i as u32, span);
                    self.load_moved(p, t, from, to, leaf, loads, lets, span);
                }
            }
            _ => {}
        }
    }

    /// Rebuilds `v` with each moved leaf a fresh chain of stores of its loaded words.
    #[allow(clippy::too_many_arguments)]
    fn store_moved(
        &mut self,
        v: ExprId,
        ty: &Type,
        from: &[Leaf],
        to: &[Leaf],
        leaf: &mut usize,
        loads: &mut std::vec::IntoIter<VarId>,
        span: Span,
    ) -> ExprId {
        let n = vec_leaves(ty);
        if from[*leaf..*leaf + n]
            .iter()
            .zip(&to[*leaf..*leaf + n])
            .all(|(a, b)| a.region == b.region)
        {
            *leaf += n;
            return v;
        }
        match ty {
            Type::Vec { len, .. } => {
                let dst = to[*leaf].region;
                *leaf += 1;
                let mut tok = self.out.add(Expr::TokenStart, span);
                for j in 0..*len {
                    let offset = self.const_offset(dst, j, span);
                    let x = loads.next().expect("one load per moved element");
                    let value = self.var(x, span);
                    tok = self.out.add(
                        Expr::ScratchStore {
                            token: tok,
                            offset,
                            value,
                        },
                        span,
                    );
                }
                tok
            }
            Type::Tuple(ts) => {
                let parts = ts
                    .iter()
                    .enumerate()
                    .map(|(i, t)| {
                        let p = self.out.proj(v, i as u32, span);
                        self.store_moved(p, t, from, to, leaf, loads, span)
                    })
                    .collect();
                self.out.add(Expr::Tuple(parts), span)
            }
            _ => v,
        }
    }
}
