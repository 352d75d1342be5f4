//! The warp executor: the structured form run for all active lanes of a warp at once, counting as it goes
//! (the rules are in the module docs of [`super`]).

use super::cache::Access;
use super::trace::{Space, Traces, MAX_TRACED_ACCESSES};
use super::{Counters, SimtError, SimtOptions};
use crate::inputs::{BufferData, Inputs};
use crate::layout::{workgroup_for, PARAMS_HEADER_WORDS};
use crate::structured::{
    BinOp, Block, Function, Inst, LocalId, StatementIds, Stmt, Ty, UnOp, ValueId,
};
use lalo_ir::{Axis, Kernel, Literal, Scalar, ScratchLayout};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// 32-bit words a value or local of type `ty` holds per lane.
pub(super) fn words(ty: Ty) -> u32 {
    match ty {
        Ty::Scalar(_) => 1,
        Ty::Vector(_, n) | Ty::Array(_, n) => n,
    }
}

/// Which array locals live in local memory: those accessed at a non-constant index anywhere.
pub(super) fn locals_in_memory(f: &Function) -> Vec<bool> {
    let mut mem = vec![false; f.locals.len()];
    let dynamic = |i: ValueId| !matches!(f.value(i).inst, Inst::Const(_));
    for d in &f.values {
        if let Inst::LoadElem(l, i) = d.inst {
            mem[l.index()] |= dynamic(i);
        }
    }
    fn walk(b: &Block, f: &Function, mem: &mut [bool]) {
        for s in b {
            match s {
                Stmt::StoreElem(l, i, _) => {
                    mem[l.index()] |= !matches!(f.value(*i).inst, Inst::Const(_))
                }
                Stmt::If { then, els, .. } => {
                    walk(then, f, mem);
                    walk(els, f, mem);
                }
                Stmt::While { header, body, .. } => {
                    walk(header, f, mem);
                    walk(body, f, mem);
                }
                _ => {}
            }
        }
    }
    walk(&f.body, f, &mut mem);
    for (m, l) in mem.iter_mut().zip(&f.locals) {
        *m &= matches!(l.ty, Ty::Array(..));
    }
    mem
}

/// What every warp of a run shares.
struct Plan<'a> {
    k: &'a Kernel,
    f: &'a Function,
    width: usize,
    voff: Vec<usize>,
    vwords: usize,
    loff: Vec<usize>,
    lwords: usize,
    in_memory: Vec<bool>,
    uniforms: Vec<u32>,
    inputs: &'a [BufferData],
    fuel: u64,
    workgroup: (u32, u32),
    groups: (u32, u32),
    grid: (u32, u32),
    ids: StatementIds,
    /// Where each access lies in the traced space.
    space: Space,
    /// Whether warps record their sector traces.
    trace: bool,
    /// Accesses traced so far, all workers together.
    traced: AtomicU64,
    /// Set when [`MAX_TRACED_ACCESSES`] was passed: no trace is given.
    trace_full: AtomicBool,
    /// Whether the scratch is workgroup memory (workgroup-stack), counted in wavefronts, not sectors.
    shared_scratch: bool,
}

/// Which kind of memory an access touches.
#[derive(Clone, Copy)]
pub(super) enum Kind {
    Input(u32),
    Output(u32),
    ScratchLoad,
    ScratchStore,
    LocalLoad(LocalId),
    LocalStore(LocalId),
}

/// One warp's registers, locals and counters (reused from warp to warp by a worker).
struct Warp<'p, 'a> {
    p: &'p Plan<'a>,
    vals: Vec<u32>,
    locs: Vec<u32>,
    fuel: Vec<u64>,
    gid: Vec<(u32, u32)>,
    c: Counters,
    /// `(output, element, word)` of each output write.
    writes: Vec<(u32, u32, u32)>,
    /// `(invocation, active-lane fraction of its warp)` of each invocation in the grid.
    efficiency: Vec<(u32, f32)>,
    sectors: Vec<u64>,
    /// Whether this warp records its trace.
    tracing: bool,
    /// The running warp's global index (launch order).
    warp_index: u64,
    /// The running warp's trace.
    trace: Vec<Access>,
    /// Finished warps' traces, with their workgroup.
    traces: Vec<(u32, Vec<Access>)>,
}

/// The traces of a run, or why there are none.
pub(super) type TraceResult = Result<Traces, String>;

/// What [`run`] returns: the outputs, the summed counters, the traces, and each invocation's warp
/// efficiency (row-major over the grid).
pub(super) type Ran = (Vec<BufferData>, Counters, TraceResult, Vec<f32>);

/// Runs the warps of the whole grid.
pub(super) fn run(
    k: &Kernel,
    f: &Function,
    inputs: &Inputs,
    opts: &SimtOptions,
) -> Result<Ran, SimtError> {
    let width = opts.warp_width as usize;
    let mut voff = Vec::with_capacity(f.values.len());
    let mut vwords = 0;
    for d in &f.values {
        voff.push(vwords);
        vwords += words(d.ty) as usize;
    }
    let mut loff = Vec::with_capacity(f.locals.len());
    let mut lwords = 0;
    for l in &f.locals {
        loff.push(lwords);
        lwords += words(l.ty) as usize;
    }
    let mut uniforms = vec![0u32; PARAMS_HEADER_WORDS as usize];
    uniforms[0] = inputs.grid.0;
    uniforms[1] = inputs.grid.1;
    uniforms.extend(inputs.params.iter().map(|l| l.word()));
    let (wx, wy, _) = workgroup_for((0, 0, 0), k.grid.dims);
    let groups = (inputs.grid.0.div_ceil(wx), inputs.grid.1.div_ceil(wy));
    let in_memory = locals_in_memory(f);
    let plan = Plan {
        space: Space::new(f, &in_memory, width),
        trace: opts.trace,
        traced: AtomicU64::new(0),
        trace_full: AtomicBool::new(false),
        shared_scratch: k
            .scratch
            .is_some_and(|s| s.layout == ScratchLayout::Workgroup),
        k,
        f,
        width,
        voff,
        vwords,
        loff,
        lwords,
        in_memory,
        uniforms,
        inputs: &inputs.buffers,
        fuel: opts.fuel,
        workgroup: (wx, wy),
        groups,
        grid: inputs.grid,
        ids: StatementIds::of(f),
    };
    let total_groups = groups.0 as usize * groups.1 as usize;
    let total = inputs.grid.0 as usize * inputs.grid.1 as usize;
    let threads = match opts.threads {
        0 => rayon::current_num_threads(),
        n => n,
    };
    // Warps with scratch run one after another: one workgroup's memory serves every workgroup, as in the
    // interpreter.
    let mut scratch = vec![
        0u32;
        k.scratch.map_or(0, |s| match s.layout {
            ScratchLayout::Workgroup => (s.workgroup_bytes() / 4) as usize,
            _ => total * s.per_invocation as usize,
        })
    ];
    let results = if k.scratch.is_some() || threads <= 1 || total_groups < 8 {
        vec![run_groups(&plan, 0..total_groups, &mut scratch)]
    } else {
        let chunk = total_groups.div_ceil(threads * 8).max(1);
        let work = || {
            (0..total_groups.div_ceil(chunk))
                .into_par_iter()
                .map(|c| {
                    run_groups(
                        &plan,
                        c * chunk..((c + 1) * chunk).min(total_groups),
                        &mut [],
                    )
                })
                .collect::<Vec<_>>()
        };
        match (opts.threads > 1)
            .then(|| rayon::ThreadPoolBuilder::new().num_threads(threads).build())
        {
            Some(Ok(pool)) => pool.install(work),
            _ => work(),
        }
    };
    let mut counters = Counters {
        warp_width: opts.warp_width,
        sectors: super::Sectors {
            inputs: vec![0; k.inputs.len()],
            ..Default::default()
        },
        statements: vec![0; plan.ids.len()],
        ..Default::default()
    };
    let mut outputs: Vec<BufferData> = k
        .outputs
        .iter()
        .map(|o| BufferData::zeroed(o.elem, total))
        .collect();
    // In group order, so that the error reported is the first group's whatever the threads.
    let mut traces = Traces { warps: Vec::new() };
    let mut efficiency = vec![1.0f32; total];
    for r in results {
        let (c, writes, t, e) = r?;
        counters.add(&c);
        for (o, i, w) in writes {
            outputs[o as usize].words[i as usize] = w;
        }
        for (i, e) in e {
            efficiency[i as usize] = e;
        }
        traces.warps.extend(t);
    }
    let traces = if !opts.trace {
        Err("tracing was not asked for".to_string())
    } else if plan.trace_full.load(Ordering::Relaxed) {
        Err(format!(
            "the run touched more than {MAX_TRACED_ACCESSES} sectors, the trace limit: no cache replay"
        ))
    } else {
        Ok(traces)
    };
    Ok((outputs, counters, traces, efficiency))
}

/// What [`run_groups`] returns: its counters, output writes, traces and invocations' warp efficiencies.
type GroupsResult = Result<
    (
        Counters,
        Vec<(u32, u32, u32)>,
        Vec<(u32, Vec<Access>)>,
        Vec<(u32, f32)>,
    ),
    SimtError,
>;

/// Runs workgroups `range` (linear, x first) warp by warp.
fn run_groups(p: &Plan, range: std::ops::Range<usize>, scratch: &mut [u32]) -> GroupsResult {
    let w = p.width;
    let mut warp = Warp {
        p,
        vals: vec![0; p.vwords * w],
        locs: vec![0; p.lwords * w],
        fuel: vec![0; w],
        gid: vec![(0, 0); w],
        c: Counters {
            sectors: super::Sectors {
                inputs: vec![0; p.k.inputs.len()],
                ..Default::default()
            },
            statements: vec![0; p.ids.len()],
            ..Default::default()
        },
        writes: Vec::new(),
        efficiency: Vec::new(),
        sectors: Vec::with_capacity(w),
        tracing: false,
        warp_index: 0,
        trace: Vec::new(),
        traces: Vec::new(),
    };
    // Constants are never defined by a statement: every lane holds them from the start.
    for (v, d) in p.f.values.iter().enumerate() {
        if let Inst::Const(l) = d.inst {
            let base = p.voff[v] * w;
            warp.vals[base..base + w].fill(Literal::word(l));
        }
    }
    let (wx, wy) = p.workgroup;
    let group_size = (wx * wy) as usize;
    let warps_per_group = group_size.div_ceil(w) as u64;
    for g in range {
        let (gx, gy) = (
            (g % p.groups.0 as usize) as u32,
            (g / p.groups.0 as usize) as u32,
        );
        for (j, first) in (0..group_size).step_by(w).enumerate() {
            let mut mask = 0u64;
            for l in 0..w.min(group_size - first) {
                let li = (first + l) as u32;
                let id = (gx * wx + li % wx, gy * wy + li / wx);
                warp.gid[l] = id;
                warp.fuel[l] = 0;
                mask |= 1 << l;
                if id.0 < p.grid.0 && id.1 < p.grid.1 {
                    warp.c.invocations += 1;
                }
            }
            warp.c.warps += 1;
            warp.warp_index = g as u64 * warps_per_group + j as u64;
            warp.tracing = p.trace && !p.trace_full.load(Ordering::Relaxed);
            let before = (warp.c.instructions, warp.c.lane_instructions);
            warp.block(&p.f.body, mask, scratch)?;
            let issued = warp.c.instructions - before.0;
            let active = warp.c.lane_instructions - before.1;
            let e = if issued == 0 {
                1.0
            } else {
                (active as f64 / (issued as f64 * w as f64)) as f32
            };
            for l in lanes(mask) {
                let (x, y) = warp.gid[l];
                if x < p.grid.0 && y < p.grid.1 {
                    warp.efficiency.push((y * p.grid.0 + x, e));
                }
            }
            if warp.tracing {
                let t = std::mem::take(&mut warp.trace);
                let before = p.traced.fetch_add(t.len() as u64, Ordering::Relaxed);
                if before + t.len() as u64 > MAX_TRACED_ACCESSES {
                    p.trace_full.store(true, Ordering::Relaxed);
                    warp.traces = Vec::new();
                } else {
                    warp.traces.push((g as u32, t));
                }
            }
        }
    }
    Ok((warp.c, warp.writes, warp.traces, warp.efficiency))
}

/// The lanes of `mask`, lowest first.
fn lanes(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let l = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            l
        })
    })
}

impl Warp<'_, '_> {
    fn issue(&mut self, mask: u64, n: u32) {
        self.c.instructions += u64::from(n);
        self.c.lane_instructions += u64::from(n) * u64::from(mask.count_ones());
    }

    /// One warp instruction on workgroup memory at the words `word` yields for the active lanes: issued
    /// once, replayed once per extra wavefront its bank conflicts take.
    fn shared(&mut self, mask: u64, word: impl Fn(&Self, usize) -> u32) {
        let waves = super::cache::shared_wavefronts(lanes(mask).map(|l| word(self, l)));
        self.issue(mask, waves);
        self.c.shared_instructions += 1;
        self.c.shared_wavefronts += u64::from(waves);
    }

    /// One warp memory instruction over the sectors `sectors` yields for the active lanes.
    fn access(&mut self, kind: Kind, mask: u64, sector: impl Fn(&Self, usize) -> Option<u64>) {
        self.issue(mask, 1);
        self.c.memory_instructions += 1;
        let mut s = std::mem::take(&mut self.sectors);
        s.clear();
        s.extend(lanes(mask).filter_map(|l| sector(self, l)));
        s.sort_unstable();
        s.dedup();
        let n = s.len() as u64;
        self.sectors = s;
        let sec = &mut self.c.sectors;
        match kind {
            Kind::Input(b) => sec.inputs[b as usize] += n,
            Kind::Output(_) => sec.outputs += n,
            Kind::ScratchLoad => sec.scratch_load += n,
            Kind::ScratchStore => sec.scratch_store += n,
            Kind::LocalLoad(_) => sec.local_load += n,
            Kind::LocalStore(_) => sec.local_store += n,
        }
        if matches!(kind, Kind::LocalLoad(_) | Kind::LocalStore(_)) {
            self.c.local_instructions += 1;
        }
        if self.tracing {
            let (base, op) = self.p.space.of(kind, self.warp_index);
            self.trace
                .extend(self.sectors.iter().map(|&s| Access::new(base + s, op)));
        }
    }

    #[inline]
    fn val(&self, v: ValueId, e: usize, l: usize) -> u32 {
        self.vals[(self.p.voff[v.index()] + e) * self.p.width + l]
    }

    #[inline]
    fn set(&mut self, v: ValueId, e: usize, l: usize, x: u32) {
        let w = self.p.width;
        self.vals[(self.p.voff[v.index()] + e) * w + l] = x;
    }

    #[inline]
    fn loc_at(&self, lo: LocalId, e: usize, l: usize) -> usize {
        (self.p.loff[lo.index()] + e) * self.p.width + l
    }

    /// The lanes of `mask` whose `bool` value `c` is true.
    fn true_lanes(&self, c: ValueId, mask: u64) -> u64 {
        let base = self.p.voff[c.index()] * self.p.width;
        lanes(mask)
            .filter(|&l| self.vals[base + l] != 0)
            .fold(0, |m, l| m | 1 << l)
    }

    fn out_of_range(&self, what: &'static str, index: u32, len: u64, l: usize) -> SimtError {
        SimtError::OutOfRange {
            kernel: self.p.k.name.clone(),
            what,
            index,
            len,
            invocation: self.gid[l],
        }
    }

    /// Runs `b` for the lanes of `mask`; returns the lanes that did not return.
    fn block(&mut self, b: &Block, mask: u64, scratch: &mut [u32]) -> Result<u64, SimtError> {
        // Nested `if`s (a cond-tree lowering) recurse once per level.
        lalo_ir::stack::with_room(|| self.block_inner(b, mask, scratch))
    }

    fn block_inner(&mut self, b: &Block, mask: u64, scratch: &mut [u32]) -> Result<u64, SimtError> {
        let mut m = mask;
        for s in b {
            if m == 0 {
                break;
            }
            let id = self.p.ids.id(s) as usize;
            if !matches!(s, Stmt::While { .. }) {
                self.c.statements[id] += 1;
            }
            match s {
                Stmt::Def(v) => self.def(*v, m, scratch)?,
                Stmt::Store(lo, v) => self.store(*lo, *v, m),
                Stmt::StoreElem(lo, i, x) => self.store_elem(*lo, *i, *x, m)?,
                Stmt::Fill(lo, x) => {
                    let n = words(self.p.f.local(*lo).ty) as usize;
                    if self.p.in_memory[lo.index()] {
                        for e in 0..n {
                            let w = self.p.width as u64;
                            self.access(Kind::LocalStore(*lo), m, |_, l| {
                                Some((e as u64 * w + l as u64) / 8)
                            });
                        }
                    } else {
                        self.issue(m, n as u32);
                    }
                    for l in lanes(m) {
                        let x = self.val(*x, 0, l);
                        for e in 0..n {
                            let at = self.loc_at(*lo, e, l);
                            self.locs[at] = x;
                        }
                    }
                }
                Stmt::ScratchStore(i, x) => {
                    for l in lanes(m) {
                        let at = self.val(*i, 0, l);
                        let Some(slot) = scratch.get_mut(at as usize) else {
                            return Err(self.out_of_range(
                                "scratch_store",
                                at,
                                scratch.len() as u64,
                                l,
                            ));
                        };
                        *slot = self.val(*x, 0, l);
                    }
                    if self.p.shared_scratch {
                        self.shared(m, |w, l| w.val(*i, 0, l));
                    } else {
                        self.access(Kind::ScratchStore, m, |w, l| {
                            Some(u64::from(w.val(*i, 0, l)) / 8)
                        });
                    }
                }
                Stmt::Output {
                    output,
                    index,
                    value,
                } => {
                    for l in lanes(m) {
                        let rec = (*output, self.val(*index, 0, l), self.val(*value, 0, l));
                        self.writes.push(rec);
                    }
                    self.access(Kind::Output(*output), m, |w, l| {
                        Some(u64::from(w.val(*index, 0, l)) / 8)
                    });
                }
                Stmt::If { cond, then, els } => {
                    self.issue(m, 1);
                    let t = self.true_lanes(*cond, m);
                    let e = m & !t;
                    let mut alive = 0;
                    if t != 0 {
                        alive |= self.block(then, t, scratch)?;
                    }
                    if e != 0 {
                        alive |= self.block(els, e, scratch)?;
                    }
                    m = alive;
                }
                Stmt::While { header, cond, body } => {
                    let mut inside = m;
                    let mut left = 0;
                    while inside != 0 {
                        let h = self.block(header, inside, scratch)?;
                        if h == 0 {
                            break;
                        }
                        self.issue(h, 1);
                        self.c.statements[id] += 1;
                        let go = self.true_lanes(*cond, h);
                        left |= h & !go;
                        if go == 0 {
                            break;
                        }
                        for l in lanes(go) {
                            if self.fuel[l] >= self.p.fuel {
                                return Err(SimtError::FuelExhausted {
                                    kernel: self.p.k.name.clone(),
                                    invocation: self.gid[l],
                                    fuel: self.p.fuel,
                                });
                            }
                            self.fuel[l] += 1;
                        }
                        inside = self.block(body, go, scratch)?;
                    }
                    m = left;
                }
                Stmt::Return => {
                    self.issue(m, 1);
                    m = 0;
                }
            }
        }
        Ok(m)
    }

    fn store(&mut self, lo: LocalId, v: ValueId, m: u64) {
        let n = words(self.p.f.local(lo).ty) as usize;
        if self.p.in_memory[lo.index()] {
            let w = self.p.width as u64;
            for e in 0..n {
                self.access(Kind::LocalStore(lo), m, |_, l| {
                    Some((e as u64 * w + l as u64) / 8)
                });
            }
        }
        for l in lanes(m) {
            for e in 0..n {
                let at = self.loc_at(lo, e, l);
                self.locs[at] = self.val(v, e, l);
            }
        }
    }

    fn store_elem(&mut self, lo: LocalId, i: ValueId, x: ValueId, m: u64) -> Result<(), SimtError> {
        let n = words(self.p.f.local(lo).ty);
        for l in lanes(m) {
            let e = self.val(i, 0, l);
            if e >= n {
                return Err(self.out_of_range("an array element", e, n.into(), l));
            }
            let at = self.loc_at(lo, e as usize, l);
            self.locs[at] = self.val(x, 0, l);
        }
        if self.p.in_memory[lo.index()] {
            let w = self.p.width as u64;
            self.access(Kind::LocalStore(lo), m, |s, l| {
                Some((u64::from(s.val(i, 0, l)) * w + l as u64) / 8)
            });
        } else {
            self.issue(m, 1);
        }
        Ok(())
    }

    fn def(&mut self, v: ValueId, m: u64, scratch: &[u32]) -> Result<(), SimtError> {
        let f = self.p.f;
        let d = f.value(v);
        let is_const = |x: ValueId| matches!(f.value(x).inst, Inst::Const(_));
        match d.inst {
            Inst::Const(_) => {}
            Inst::Un(op, a) => {
                self.issue(m, 1);
                let s = f.ty(a).elem();
                for l in lanes(m) {
                    let x = self.val(a, 0, l);
                    let r = match (op, s) {
                        (UnOp::Neg, _) => (x as i32).wrapping_neg() as u32,
                        (UnOp::Not, Scalar::Bool) => x ^ 1,
                        (UnOp::Not, _) => !x,
                    };
                    self.set(v, 0, l, r);
                }
            }
            Inst::Bin(op, a, b) => {
                self.issue(m, 1);
                let s = f.ty(a).elem();
                for l in lanes(m) {
                    let r = bin(op, s, self.val(a, 0, l), self.val(b, 0, l));
                    self.set(v, 0, l, r);
                }
            }
            Inst::Select(c, a, b) => {
                self.issue(m, 1);
                let n = words(d.ty) as usize;
                for l in lanes(m) {
                    let from = if self.val(c, 0, l) != 0 { a } else { b };
                    for e in 0..n {
                        let x = self.val(from, e, l);
                        self.set(v, e, l, x);
                    }
                }
            }
            Inst::Floor(a) => self.float1(v, a, m, f32::floor),
            Inst::Sqrt(a) => self.float1(v, a, m, f32::sqrt),
            Inst::Fma(a, b, c) => {
                self.issue(m, 1);
                for l in lanes(m) {
                    let [x, y, z] = [a, b, c].map(|o| f32::from_bits(self.val(o, 0, l)));
                    self.set(v, 0, l, x.mul_add(y, z).to_bits());
                }
            }
            Inst::UMin(a, b) => {
                self.issue(m, 1);
                for l in lanes(m) {
                    let r = self.val(a, 0, l).min(self.val(b, 0, l));
                    self.set(v, 0, l, r);
                }
            }
            Inst::Convert(to, a) => {
                self.issue(m, 1);
                let from = f.ty(a).elem();
                for l in lanes(m) {
                    let r = convert(from, to, self.val(a, 0, l));
                    self.set(v, 0, l, r);
                }
            }
            Inst::Bitcast(_, a) => {
                for l in lanes(m) {
                    let x = self.val(a, 0, l);
                    self.set(v, 0, l, x);
                }
            }
            Inst::Splat(n, a) => {
                self.issue(m, n);
                for l in lanes(m) {
                    let x = self.val(a, 0, l);
                    for e in 0..n as usize {
                        self.set(v, e, l, x);
                    }
                }
            }
            Inst::Extract(vec, i) => {
                let n = words(f.ty(vec));
                self.issue(m, if is_const(i) { 0 } else { 2 * (n - 1) });
                for l in lanes(m) {
                    let e = self.val(i, 0, l);
                    if e >= n {
                        return Err(self.out_of_range("a vector element", e, n.into(), l));
                    }
                    let x = self.val(vec, e as usize, l);
                    self.set(v, 0, l, x);
                }
            }
            Inst::Insert(vec, i, x) => {
                let n = words(f.ty(vec));
                self.issue(m, if is_const(i) { 1 } else { 2 * n });
                for l in lanes(m) {
                    let at = self.val(i, 0, l);
                    if at >= n {
                        return Err(self.out_of_range("a vector element", at, n.into(), l));
                    }
                    for e in 0..n {
                        let y = if e == at {
                            self.val(x, 0, l)
                        } else {
                            self.val(vec, e as usize, l)
                        };
                        self.set(v, e as usize, l, y);
                    }
                }
            }
            Inst::Load(lo) => {
                let n = words(f.local(lo).ty) as usize;
                if self.p.in_memory[lo.index()] {
                    let w = self.p.width as u64;
                    for e in 0..n {
                        self.access(Kind::LocalLoad(lo), m, |_, l| {
                            Some((e as u64 * w + l as u64) / 8)
                        });
                    }
                }
                for l in lanes(m) {
                    for e in 0..n {
                        let x = self.locs[self.loc_at(lo, e, l)];
                        self.set(v, e, l, x);
                    }
                }
            }
            Inst::LoadElem(lo, i) => {
                let n = words(f.local(lo).ty);
                for l in lanes(m) {
                    let e = self.val(i, 0, l);
                    if e >= n {
                        return Err(self.out_of_range("an array element", e, n.into(), l));
                    }
                    let x = self.locs[self.loc_at(lo, e as usize, l)];
                    self.set(v, 0, l, x);
                }
                if self.p.in_memory[lo.index()] {
                    let w = self.p.width as u64;
                    self.access(Kind::LocalLoad(lo), m, |s, l| {
                        Some((u64::from(s.val(i, 0, l)) * w + l as u64) / 8)
                    });
                }
            }
            Inst::InputLen(b) => {
                let n = self.p.inputs[b as usize].words.len() as u32;
                for l in lanes(m) {
                    self.set(v, 0, l, n);
                }
            }
            Inst::InputLoad(b, i) | Inst::InputLoadInRange(b, i) => {
                let buf = &self.p.inputs[b as usize].words;
                for l in lanes(m) {
                    let x = buf.get(self.val(i, 0, l) as usize).copied().unwrap_or(0);
                    self.set(v, 0, l, x);
                }
                let len = buf.len() as u64;
                self.access(Kind::Input(b), m, |s, l| {
                    let at = u64::from(s.val(i, 0, l));
                    (at < len).then_some(at / 8)
                });
            }
            Inst::Uniform(word) => {
                let x = self.p.uniforms.get(word as usize).copied().unwrap_or(0);
                for l in lanes(m) {
                    self.set(v, 0, l, x);
                }
            }
            Inst::InvocationId(axis) => {
                self.issue(m, 1);
                for l in lanes(m) {
                    let (x, y) = self.gid[l];
                    self.set(v, 0, l, if axis == Axis::X { x } else { y });
                }
            }
            Inst::ScratchLoad(i) => {
                for l in lanes(m) {
                    let at = self.val(i, 0, l);
                    let Some(&x) = scratch.get(at as usize) else {
                        return Err(self.out_of_range("scratch_load", at, scratch.len() as u64, l));
                    };
                    self.set(v, 0, l, x);
                }
                if self.p.shared_scratch {
                    self.shared(m, |s, l| s.val(i, 0, l));
                } else {
                    self.access(Kind::ScratchLoad, m, |s, l| {
                        Some(u64::from(s.val(i, 0, l)) / 8)
                    });
                }
            }
        }
        Ok(())
    }

    fn float1(&mut self, v: ValueId, a: ValueId, m: u64, op: fn(f32) -> f32) {
        self.issue(m, 1);
        for l in lanes(m) {
            let x = op(f32::from_bits(self.val(a, 0, l)));
            self.set(v, 0, l, x.to_bits());
        }
    }
}

/// A binary operation on two words of scalar type `s` (shift amounts: a `u32`).
fn bin(op: BinOp, s: Scalar, a: u32, b: u32) -> u32 {
    use BinOp::*;
    match s {
        Scalar::F32 => {
            let (x, y) = (f32::from_bits(a), f32::from_bits(b));
            match op {
                Add => (x + y).to_bits(),
                Sub => (x - y).to_bits(),
                Mul => (x * y).to_bits(),
                Div => (x / y).to_bits(),
                Rem => (x % y).to_bits(),
                Eq => u32::from(x == y),
                Ne => u32::from(x != y),
                Lt => u32::from(x < y),
                Le => u32::from(x <= y),
                Gt => u32::from(x > y),
                Ge => u32::from(x >= y),
                And => a & b,
                Or => a | b,
                Xor => a ^ b,
                Shl => a.wrapping_shl(b),
                Shr => a.wrapping_shr(b),
            }
        }
        Scalar::I32 => {
            let (x, y) = (a as i32, b as i32);
            match op {
                Add => x.wrapping_add(y) as u32,
                Sub => x.wrapping_sub(y) as u32,
                Mul => x.wrapping_mul(y) as u32,
                Div => x.checked_div(y).unwrap_or(0) as u32,
                Rem => x.checked_rem(y).unwrap_or(0) as u32,
                And => a & b,
                Or => a | b,
                Xor => a ^ b,
                Shl => a.wrapping_shl(b),
                Shr => x.wrapping_shr(b) as u32,
                Eq => u32::from(x == y),
                Ne => u32::from(x != y),
                Lt => u32::from(x < y),
                Le => u32::from(x <= y),
                Gt => u32::from(x > y),
                Ge => u32::from(x >= y),
            }
        }
        Scalar::U32 | Scalar::Bool => match op {
            Add => a.wrapping_add(b),
            Sub => a.wrapping_sub(b),
            Mul => a.wrapping_mul(b),
            Div => a.checked_div(b).unwrap_or(0),
            Rem => a.checked_rem(b).unwrap_or(0),
            And => a & b,
            Or => a | b,
            Xor => a ^ b,
            Shl => a.wrapping_shl(b),
            Shr => a.wrapping_shr(b),
            Eq => u32::from(a == b),
            Ne => u32::from(a != b),
            Lt => u32::from(a < b),
            Le => u32::from(a <= b),
            Gt => u32::from(a > b),
            Ge => u32::from(a >= b),
        },
    }
}

/// A numeric conversion of a word of type `from` to type `to`.
fn convert(from: Scalar, to: Scalar, x: u32) -> u32 {
    match (from, to) {
        (_, Scalar::Bool) => u32::from(x != 0),
        (Scalar::I32, Scalar::F32) => ((x as i32) as f32).to_bits(),
        (Scalar::U32 | Scalar::Bool, Scalar::F32) => (x as f32).to_bits(),
        (Scalar::F32, Scalar::I32) => (f32::from_bits(x) as i32) as u32,
        (Scalar::F32, Scalar::U32) => f32::from_bits(x) as u32,
        _ => x,
    }
}
