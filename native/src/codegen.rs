//! The structured form printed as CLIF with cranelift-frontend: one function per kernel that runs the
//! invocations `x0..x1` of row `y`.
//!
//! Signature: `fn(ctx: *const u64, y: u32, x0: u32, x1: u32)`, where `ctx` is the [`crate::Context`]
//! table (see `run.rs`). The kernel's body sits inside a loop over `x`; its `return` continues with the
//! next invocation.
//!
//! Representation:
//! - scalars are Cranelift values (`bool` is an `i8` holding 0 or 1, `i32` and `u32` are both `i32`);
//! - a register vector (`2..=4` elements) is one value per element, and a vector local one `Variable` per
//!   element: a dynamic `extract` or `insert` is a chain of selects over the elements;
//! - an array local is a stack slot, read and written at dynamic addresses; a whole-array value is
//!   copied into its destination when stored (through a temporary only where the source changes in
//!   between, as in a swap of two loop-state arrays);
//! - uniform words and input lengths are loaded once per call, before the loop.
//!
//! Memory safety does not rest on the kernel: an index into an array local, an input or the scratch
//! buffer that the structured form does not already bound (`unchecked`) is clamped into range. That
//! changes nothing for a program the interpreter accepts, which reports such an access as an error.

use cranelift_codegen::ir::condcodes::{FloatCC, IntCC};
use cranelift_codegen::ir::{
    types, AbiParam, Block as ClBlock, InstBuilder, MemFlagsData, Signature, StackSlot,
    StackSlotData, StackSlotKind, Type, Value,
};
use cranelift_codegen::isa::{CallConv, TargetFrontendConfig};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext, Variable};
use lalo_backends::structured::{BinOp, Block, Function, Inst, LocalId, Stmt, Ty, UnOp, ValueId};
use lalo_ir::{Axis, BoundsPolicy, Literal, Scalar};
use std::collections::{HashMap, HashSet};

/// Where the parts of the context table are, in 64-bit words (see `run.rs`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct CtxLayout {
    pub inputs: u32,
    pub outputs: u32,
    /// For workgroup-stack's scratch: the workgroup's `(width, height)` and its words; each workgroup's
    /// slabs are then their own block of the scratch buffer, so that workgroups on other threads never
    /// share a word.
    pub workgroup: Option<((u32, u32), u32)>,
}

/// The [`CtxLayout::workgroup`] of `k`: its workgroup and words, for workgroup-stack's scratch.
pub(crate) fn workgroup_of(k: &lalo_ir::Kernel) -> Option<((u32, u32), u32)> {
    k.scratch
        .filter(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
        .map(|s| (k.grid.workgroup(), (s.workgroup_bytes() / 4) as u32))
}

impl CtxLayout {
    /// Word of the uniform block's pointer.
    pub const UNIFORM: u32 = 0;

    /// Word of input `i`'s pointer; its length follows.
    pub fn input(i: u32) -> u32 {
        1 + 2 * i
    }

    /// Word of output `o`'s pointer.
    pub fn output(&self, o: u32) -> u32 {
        1 + 2 * self.inputs + o
    }

    /// Word of the scratch buffer's pointer; its length in words follows.
    pub fn scratch(&self) -> u32 {
        1 + 2 * self.inputs + self.outputs
    }

    /// Words in the table.
    pub fn words(&self) -> u32 {
        self.scratch() + 2
    }
}

/// The signature of every kernel function.
pub(crate) fn signature(call_conv: CallConv) -> Signature {
    let mut sig = Signature::new(call_conv);
    sig.params.push(AbiParam::new(types::I64));
    for _ in 0..3 {
        sig.params.push(AbiParam::new(types::I32));
    }
    sig
}

fn cl_type(s: Scalar) -> Type {
    match s {
        Scalar::Bool => types::I8,
        Scalar::I32 | Scalar::U32 => types::I32,
        Scalar::F32 => types::F32,
    }
}

/// A value of the structured form in Cranelift terms.
#[derive(Clone, Debug)]
enum Repr {
    Scalar(Value),
    /// A register vector: one value per element.
    Vector(Vec<Value>),
    /// A whole array: the slot that holds it until it is stored.
    Array(StackSlot),
}

/// Where a local lives.
#[derive(Clone, Debug)]
enum LocalRepr {
    /// A scalar (one variable) or a register vector (one per element).
    Vars(Vec<Variable>),
    /// An array in a stack slot of `len` elements.
    Slot { slot: StackSlot, len: u32 },
}

const TRUSTED: MemFlagsData = MemFlagsData::trusted();

/// Workgroup-stack's scratch in the native code: which block of the buffer an invocation's workgroup owns.
#[derive(Clone, Copy)]
struct Workgroup {
    /// The workgroup's width and height.
    shape: (u32, u32),
    /// Words of one workgroup's slabs.
    words: u32,
    /// Workgroups per row of the grid.
    per_row: Value,
}

/// Prints `f` into `func` (a function with [`signature`]).
pub(crate) fn print(
    f: &Function,
    func: &mut cranelift_codegen::ir::Function,
    fctx: &mut FunctionBuilderContext,
    layout: CtxLayout,
    bounds: BoundsPolicy,
    frontend: TargetFrontendConfig,
) {
    let mut b = FunctionBuilder::new(func, fctx);
    let entry = b.create_block();
    b.append_block_params_for_function_params(entry);
    b.switch_to_block(entry);
    b.seal_block(entry);
    let params = b.block_params(entry).to_vec();
    let (ctx, y, x0, x1) = (params[0], params[1], params[2], params[3]);

    let word = |b: &mut FunctionBuilder, w: u32| {
        b.ins()
            .load(types::I64, TRUSTED.with_readonly(), ctx, (w * 8) as i32)
    };
    let uniform_ptr = word(&mut b, CtxLayout::UNIFORM);
    let mut inputs = Vec::new();
    for i in 0..layout.inputs {
        let ptr = word(&mut b, CtxLayout::input(i));
        let len64 = word(&mut b, CtxLayout::input(i) + 1);
        let len = b.ins().ireduce(types::I32, len64);
        // The last index a load may use: 0 for an empty buffer, whose pointer is one zero word.
        let one = b.ins().iconst(types::I32, 1);
        let m1 = b.ins().isub(len, one);
        let zero = b.ins().iconst(types::I32, 0);
        let is_empty = b.ins().icmp_imm_u(IntCC::Equal, len, 0);
        let last = b.ins().select(is_empty, zero, m1);
        inputs.push((ptr, len, last));
    }
    let outputs: Vec<Value> = (0..layout.outputs)
        .map(|o| word(&mut b, layout.output(o)))
        .collect();
    let scratch = {
        let ptr = word(&mut b, layout.scratch());
        let len64 = word(&mut b, layout.scratch() + 1);
        let len = b.ins().ireduce(types::I32, len64);
        let one = b.ins().iconst(types::I32, 1);
        let last = b.ins().isub(len, one);
        (ptr, last)
    };
    // Workgroups per row of the grid (the uniform block's word 0 is the grid's width).
    let workgroup = layout.workgroup.map(|((wx, wy), words)| {
        let width = b
            .ins()
            .load(types::I32, TRUSTED.with_readonly(), uniform_ptr, 0);
        let up = b.ins().iadd_imm_u(width, i64::from(wx - 1));
        let per_row = b.ins().udiv_imm_u(up, i64::from(wx));
        Workgroup {
            shape: (wx, wy),
            words,
            per_row,
        }
    });

    // Values that do not change over the call: constants, uniform words, input lengths.
    let mut vals: Vec<Option<Repr>> = vec![None; f.values.len()];
    let mut uniforms: HashMap<(u32, Type), Value> = HashMap::new();
    for (i, d) in f.values.iter().enumerate() {
        let v = match d.inst {
            Inst::Const(l) => Some(konst(&mut b, l)),
            Inst::Uniform(w) => {
                let ty = cl_type(d.ty.elem());
                Some(*uniforms.entry((w, ty)).or_insert_with(|| {
                    b.ins()
                        .load(ty, TRUSTED.with_readonly(), uniform_ptr, (w * 4) as i32)
                }))
            }
            Inst::InputLen(i) => Some(inputs[i as usize].1),
            _ => None,
        };
        vals[i] = v.map(Repr::Scalar);
    }

    let locals = f
        .locals
        .iter()
        .map(|l| match l.ty {
            Ty::Scalar(s) => LocalRepr::Vars(vec![b.declare_var(cl_type(s))]),
            Ty::Vector(s, n) => {
                LocalRepr::Vars((0..n).map(|_| b.declare_var(cl_type(s))).collect())
            }
            Ty::Array(_, n) => LocalRepr::Slot {
                slot: array_slot(&mut b, n),
                len: n,
            },
        })
        .collect();

    let head = b.create_block();
    let x = b.append_block_param(head, types::I32);
    let latch = b.create_block();
    let exit = b.create_block();
    let any = b.ins().icmp(IntCC::UnsignedLessThan, x0, x1);
    b.ins().brif(any, head, &[x0.into()], exit, &[]);
    b.switch_to_block(head);

    let mut snapshots = HashSet::new();
    find_snapshots(f, &f.body, &mut snapshots);
    let mut g = Translator {
        f,
        b,
        vals,
        locals,
        inputs,
        outputs,
        scratch,
        workgroup,
        x,
        y,
        latch,
        bounds,
        snapshots,
    };
    if g.block(&f.body) {
        g.b.ins().jump(latch, &[]);
    }
    let mut b = g.b;
    b.switch_to_block(latch);
    b.seal_block(latch);
    let next = b.ins().iadd_imm_u(x, 1);
    let more = b.ins().icmp(IntCC::UnsignedLessThan, next, x1);
    b.ins().brif(more, head, &[next.into()], exit, &[]);
    b.seal_block(head);
    b.switch_to_block(exit);
    b.seal_block(exit);
    b.ins().return_(&[]);
    b.finalize(frontend);
}

fn konst(b: &mut FunctionBuilder, l: Literal) -> Value {
    match l {
        Literal::Bool(v) => b.ins().iconst(types::I8, i64::from(v)),
        Literal::I32(v) => b.ins().iconst(types::I32, i64::from(v as u32)),
        Literal::U32(v) => b.ins().iconst(types::I32, i64::from(v)),
        Literal::F32(bits) => b.ins().f32const(f32::from_bits(bits)),
    }
}

fn array_slot(b: &mut FunctionBuilder, len: u32) -> StackSlot {
    b.create_sized_stack_slot(StackSlotData::new(StackSlotKind::ExplicitSlot, len * 4, 4))
}

/// The array loads whose source local is written before the value is stored: those are copied at once.
fn find_snapshots(f: &Function, block: &Block, out: &mut HashSet<ValueId>) {
    for (i, s) in block.iter().enumerate() {
        match s {
            Stmt::Def(v) => {
                if let (Inst::Load(src), Ty::Array(..)) = (&f.value(*v).inst, f.ty(*v)) {
                    let rest = &block[i + 1..];
                    let used_at = rest
                        .iter()
                        .position(|s| matches!(s, Stmt::Store(_, x) if x == v));
                    let safe = used_at.is_some_and(|u| !rest[..u].iter().any(|s| writes(s, *src)));
                    if !safe {
                        out.insert(*v);
                    }
                }
            }
            Stmt::If { then, els, .. } => {
                find_snapshots(f, then, out);
                find_snapshots(f, els, out);
            }
            Stmt::While { header, body, .. } => {
                find_snapshots(f, header, out);
                find_snapshots(f, body, out);
            }
            _ => {}
        }
    }
}

/// Whether `s` may write local `l`.
fn writes(s: &Stmt, l: LocalId) -> bool {
    match s {
        Stmt::Store(d, _) | Stmt::StoreElem(d, _, _) | Stmt::Fill(d, _) => *d == l,
        Stmt::If { then, els, .. } => then.iter().chain(els).any(|s| writes(s, l)),
        Stmt::While { header, body, .. } => header.iter().chain(body).any(|s| writes(s, l)),
        _ => false,
    }
}

/// Translates one structured function into Cranelift IR, value by value.
struct Translator<'f, 'b> {
    f: &'f Function,
    b: FunctionBuilder<'b>,
    vals: Vec<Option<Repr>>,
    locals: Vec<LocalRepr>,
    /// Per input: pointer, length, last index a load may use.
    inputs: Vec<(Value, Value, Value)>,
    outputs: Vec<Value>,
    /// The scratch buffer's pointer and last word index.
    scratch: (Value, Value),
    /// Workgroup-stack's per-workgroup blocks of the scratch buffer.
    workgroup: Option<Workgroup>,
    x: Value,
    y: Value,
    /// Where a `return` goes: the next invocation.
    latch: ClBlock,
    bounds: BoundsPolicy,
    snapshots: HashSet<ValueId>,
}

impl Translator<'_, '_> {
    fn s(&self, v: ValueId) -> Value {
        match &self.vals[v.index()] {
            Some(Repr::Scalar(x)) => *x,
            other => unreachable!("value %{} is used as a scalar but is {other:?}", v.0),
        }
    }

    fn vector(&self, v: ValueId) -> Vec<Value> {
        match &self.vals[v.index()] {
            Some(Repr::Vector(xs)) => xs.clone(),
            other => unreachable!("value %{} is used as a vector but is {other:?}", v.0),
        }
    }

    fn elem(&self, v: ValueId) -> Scalar {
        self.f.ty(v).elem()
    }

    /// Emits `stmts`; false when they end the invocation (nothing after them is reachable).
    fn block(&mut self, stmts: &Block) -> bool {
        // Nested `if`s (a cond-tree lowering) recurse once per level.
        lalo_ir::stack::with_room(|| self.block_inner(stmts))
    }

    fn block_inner(&mut self, stmts: &Block) -> bool {
        for s in stmts {
            if !self.stmt(s) {
                return false;
            }
        }
        true
    }

    fn stmt(&mut self, s: &Stmt) -> bool {
        match s {
            Stmt::Def(v) => {
                if self.vals[v.index()].is_none() {
                    let r = self.inst(*v);
                    self.vals[v.index()] = Some(r);
                }
            }
            Stmt::Store(l, v) => match self.locals[l.index()].clone() {
                LocalRepr::Vars(vars) => {
                    let xs = match self.vals[v.index()].clone() {
                        Some(Repr::Scalar(x)) => vec![x],
                        Some(Repr::Vector(xs)) => xs,
                        other => unreachable!("a store of {other:?} to a variable"),
                    };
                    for (var, x) in vars.iter().zip(xs) {
                        self.b.def_var(*var, x);
                    }
                }
                LocalRepr::Slot { slot, len } => {
                    let Some(Repr::Array(src)) = self.vals[v.index()] else {
                        unreachable!("only a whole array is stored into an array local")
                    };
                    self.copy(src, slot, len);
                }
            },
            Stmt::StoreElem(l, i, x) => {
                let addr = self.elem_addr(*l, *i);
                let x = self.s(*x);
                self.b.ins().store(TRUSTED, x, addr, 0);
            }
            Stmt::Fill(l, x) => {
                let LocalRepr::Slot { slot, len } = self.locals[l.index()] else {
                    unreachable!("fill is for array locals")
                };
                let x = self.s(*x);
                self.fill(slot, len, x);
            }
            Stmt::ScratchStore(i, w) => {
                let addr = self.scratch_addr(*i);
                let w = self.s(*w);
                self.b.ins().store(TRUSTED, w, addr, 0);
            }
            Stmt::Output {
                output,
                index,
                value,
            } => {
                let base = self.outputs[*output as usize];
                let addr = self.word_addr(base, self.s(*index));
                let v = self.s(*value);
                self.b.ins().store(TRUSTED, v, addr, 0);
            }
            Stmt::If { cond, then, els } => {
                let c = self.s(*cond);
                let (tb, eb, merge) = (
                    self.b.create_block(),
                    self.b.create_block(),
                    self.b.create_block(),
                );
                self.b.ins().brif(c, tb, &[], eb, &[]);
                self.b.seal_block(tb);
                self.b.seal_block(eb);
                self.b.switch_to_block(tb);
                let t = self.block(then);
                if t {
                    self.b.ins().jump(merge, &[]);
                }
                self.b.switch_to_block(eb);
                let e = self.block(els);
                if e {
                    self.b.ins().jump(merge, &[]);
                }
                if !t && !e {
                    return false;
                }
                self.b.switch_to_block(merge);
                self.b.seal_block(merge);
            }
            Stmt::While { header, cond, body } => {
                let (hb, bb, exit) = (
                    self.b.create_block(),
                    self.b.create_block(),
                    self.b.create_block(),
                );
                self.b.ins().jump(hb, &[]);
                self.b.switch_to_block(hb);
                if !self.block(header) {
                    self.b.seal_block(hb);
                    return false;
                }
                let c = self.s(*cond);
                self.b.ins().brif(c, bb, &[], exit, &[]);
                self.b.seal_block(bb);
                self.b.switch_to_block(bb);
                if self.block(body) {
                    self.b.ins().jump(hb, &[]);
                }
                self.b.seal_block(hb);
                self.b.switch_to_block(exit);
                self.b.seal_block(exit);
            }
            Stmt::Return => {
                self.b.ins().jump(self.latch, &[]);
                return false;
            }
        }
        true
    }

    fn inst(&mut self, v: ValueId) -> Repr {
        let d = self.f.value(v);
        let s = |x: &ValueId| self.s(*x);
        let sc = Repr::Scalar;
        match &d.inst {
            Inst::Const(_) | Inst::Uniform(_) | Inst::InputLen(_) => {
                unreachable!("defined before the loop")
            }
            Inst::Un(op, a) => {
                let x = s(a);
                sc(match (op, self.elem(*a)) {
                    (UnOp::Neg, _) => self.b.ins().ineg(x),
                    (UnOp::Not, Scalar::Bool) => self.b.ins().bxor_imm_u(x, 1),
                    (UnOp::Not, _) => self.b.ins().bnot(x),
                })
            }
            Inst::Bin(op, a, c) => {
                let (x, y) = (s(a), s(c));
                sc(self.bin(*op, self.elem(*a), x, y))
            }
            Inst::Select(c, a, e) => {
                let (c, x, y) = (s(c), s(a), s(e));
                sc(self.b.ins().select(c, x, y))
            }
            Inst::Floor(a) => {
                // A NaN comes back as it went in, as from Rust's `floor` (the instruction would quiet a
                // signalling one).
                let x = s(a);
                let fl = self.b.ins().floor(x);
                let nan = self.b.ins().fcmp(FloatCC::Unordered, x, x);
                sc(self.b.ins().select(nan, x, fl))
            }
            Inst::Sqrt(a) => {
                let x = s(a);
                sc(self.b.ins().sqrt(x))
            }
            Inst::Fma(a, m, c) => {
                let (x, y, z) = (s(a), s(m), s(c));
                sc(self.b.ins().fma(x, y, z))
            }
            Inst::UMin(a, c) => {
                let (x, y) = (s(a), s(c));
                sc(self.b.ins().umin(x, y))
            }
            Inst::Convert(to, a) => {
                let x = s(a);
                sc(match (self.elem(*a), to) {
                    (Scalar::U32, Scalar::F32) => self.b.ins().fcvt_from_uint(types::F32, x),
                    (_, Scalar::F32) => self.b.ins().fcvt_from_sint(types::F32, x),
                    (_, Scalar::U32) => self.b.ins().fcvt_to_uint_sat(types::I32, x),
                    _ => self.b.ins().fcvt_to_sint_sat(types::I32, x),
                })
            }
            Inst::Bitcast(to, a) => {
                let x = s(a);
                let (from, to) = (cl_type(self.elem(*a)), cl_type(*to));
                sc(if from == to {
                    x
                } else {
                    self.b.ins().bitcast(to, MemFlagsData::new(), x)
                })
            }
            Inst::Splat(n, a) => Repr::Vector(vec![s(a); *n as usize]),
            Inst::Extract(vec, i) => {
                let xs = self.vector(*vec);
                let i = self.s(*i);
                sc(self.pick(&xs, i))
            }
            Inst::Insert(vec, i, x) => {
                let mut xs = self.vector(*vec);
                let (i, x) = (self.s(*i), self.s(*x));
                match self.const_u32(i) {
                    Some(c) if (c as usize) < xs.len() => xs[c as usize] = x,
                    _ => {
                        for (j, e) in xs.iter_mut().enumerate() {
                            let here = self.b.ins().icmp_imm_u(IntCC::Equal, i, j as i64);
                            *e = self.b.ins().select(here, x, *e);
                        }
                    }
                }
                Repr::Vector(xs)
            }
            Inst::Load(l) => match self.locals[l.index()].clone() {
                LocalRepr::Vars(vars) => {
                    let xs: Vec<Value> = vars.iter().map(|v| self.b.use_var(*v)).collect();
                    match d.ty {
                        Ty::Scalar(_) => sc(xs[0]),
                        _ => Repr::Vector(xs),
                    }
                }
                LocalRepr::Slot { slot, len } => {
                    if self.snapshots.contains(&v) {
                        let tmp = array_slot(&mut self.b, len);
                        self.copy(slot, tmp, len);
                        Repr::Array(tmp)
                    } else {
                        Repr::Array(slot)
                    }
                }
            },
            Inst::LoadElem(l, i) => {
                let addr = self.elem_addr(*l, *i);
                sc(self.b.ins().load(cl_type(d.ty.elem()), TRUSTED, addr, 0))
            }
            Inst::InputLoadInRange(buf, i) => {
                let (ptr, _, _) = self.inputs[*buf as usize];
                let addr = self.word_addr(ptr, s(i));
                sc(self
                    .b
                    .ins()
                    .load(cl_type(d.ty.elem()), TRUSTED.with_readonly(), addr, 0))
            }
            Inst::InputLoad(buf, i) => {
                let (ptr, _, last) = self.inputs[*buf as usize];
                // The structured form clamps to `len - 1`, which is no bound for an empty buffer: clamp
                // the unclamped index to `last` instead (the same cost).
                let raw = match &self.f.value(*i).inst {
                    Inst::UMin(x, bound) if self.is_len_minus_one(*bound, *buf) => s(x),
                    _ => s(i),
                };
                let at = self.b.ins().umin(raw, last);
                let addr = self.word_addr(ptr, at);
                sc(self
                    .b
                    .ins()
                    .load(cl_type(d.ty.elem()), TRUSTED.with_readonly(), addr, 0))
            }
            Inst::InvocationId(Axis::X) => sc(self.x),
            Inst::InvocationId(Axis::Y) => sc(self.y),
            Inst::ScratchLoad(i) => {
                let addr = self.scratch_addr(*i);
                sc(self.b.ins().load(types::I32, TRUSTED, addr, 0))
            }
        }
    }

    fn bin(&mut self, op: BinOp, s: Scalar, x: Value, y: Value) -> Value {
        let f = s == Scalar::F32;
        let signed = s == Scalar::I32;
        let ins = self.b.ins();
        let int_cc = |signed_cc, unsigned_cc| if signed { signed_cc } else { unsigned_cc };
        match op {
            BinOp::Add if f => ins.fadd(x, y),
            BinOp::Add => ins.iadd(x, y),
            BinOp::Sub if f => ins.fsub(x, y),
            BinOp::Sub => ins.isub(x, y),
            BinOp::Mul if f => ins.fmul(x, y),
            BinOp::Mul => ins.imul(x, y),
            BinOp::Div if f => ins.fdiv(x, y),
            BinOp::Div if signed => ins.sdiv(x, y),
            BinOp::Div => ins.udiv(x, y),
            BinOp::Rem if signed => ins.srem(x, y),
            BinOp::Rem => ins.urem(x, y),
            BinOp::And => ins.band(x, y),
            BinOp::Or => ins.bor(x, y),
            BinOp::Xor => ins.bxor(x, y),
            BinOp::Shl => ins.ishl(x, y),
            BinOp::Shr if signed => ins.sshr(x, y),
            BinOp::Shr => ins.ushr(x, y),
            BinOp::Eq if f => ins.fcmp(FloatCC::Equal, x, y),
            BinOp::Eq => ins.icmp(IntCC::Equal, x, y),
            BinOp::Ne if f => ins.fcmp(FloatCC::NotEqual, x, y),
            BinOp::Ne => ins.icmp(IntCC::NotEqual, x, y),
            BinOp::Lt if f => ins.fcmp(FloatCC::LessThan, x, y),
            BinOp::Lt => ins.icmp(int_cc(IntCC::SignedLessThan, IntCC::UnsignedLessThan), x, y),
            BinOp::Le if f => ins.fcmp(FloatCC::LessThanOrEqual, x, y),
            BinOp::Le => ins.icmp(
                int_cc(IntCC::SignedLessThanOrEqual, IntCC::UnsignedLessThanOrEqual),
                x,
                y,
            ),
            BinOp::Gt if f => ins.fcmp(FloatCC::GreaterThan, x, y),
            BinOp::Gt => ins.icmp(
                int_cc(IntCC::SignedGreaterThan, IntCC::UnsignedGreaterThan),
                x,
                y,
            ),
            BinOp::Ge if f => ins.fcmp(FloatCC::GreaterThanOrEqual, x, y),
            BinOp::Ge => ins.icmp(
                int_cc(
                    IntCC::SignedGreaterThanOrEqual,
                    IntCC::UnsignedGreaterThanOrEqual,
                ),
                x,
                y,
            ),
        }
    }

    /// The constant behind `v`, if the structured form made it one.
    fn const_u32(&self, v: Value) -> Option<u32> {
        let dfg = &self.b.func.dfg;
        let inst = dfg.value_def(v).inst()?;
        match dfg.insts[inst] {
            cranelift_codegen::ir::InstructionData::UnaryImm { imm, .. } => Some(imm.bits() as u32),
            _ => None,
        }
    }

    /// Element `i` of `xs` (the last one for an index out of range, which only `unchecked` lets through).
    fn pick(&mut self, xs: &[Value], i: Value) -> Value {
        if let Some(c) = self.const_u32(i) {
            return xs[(c as usize).min(xs.len() - 1)];
        }
        let mut r = xs[xs.len() - 1];
        for j in (0..xs.len() - 1).rev() {
            let here = self.b.ins().icmp_imm_u(IntCC::Equal, i, j as i64);
            r = self.b.ins().select(here, xs[j], r);
        }
        r
    }

    /// Whether `v` is `input_len(buf) - 1`.
    fn is_len_minus_one(&self, v: ValueId, buf: u32) -> bool {
        match &self.f.value(v).inst {
            Inst::Bin(BinOp::Sub, a, c) => {
                matches!(self.f.value(*a).inst, Inst::InputLen(b) if b == buf)
                    && matches!(self.f.value(*c).inst, Inst::Const(Literal::U32(1)))
            }
            _ => false,
        }
    }

    /// Whether index `i` of a `len`-element array is in range by construction.
    fn index_in_range(&self, i: ValueId, len: u32) -> bool {
        if self.bounds != BoundsPolicy::Unchecked {
            return true;
        }
        match &self.f.value(i).inst {
            Inst::Const(Literal::U32(c)) => *c < len,
            Inst::UMin(_, b) => {
                matches!(self.f.value(*b).inst, Inst::Const(Literal::U32(c)) if c < len)
            }
            _ => false,
        }
    }

    fn word_addr(&mut self, base: Value, index: Value) -> Value {
        let wide = self.b.ins().uextend(types::I64, index);
        let bytes = self.b.ins().ishl_imm_u(wide, 2);
        self.b.ins().iadd(base, bytes)
    }

    fn elem_addr(&mut self, l: LocalId, i: ValueId) -> Value {
        let LocalRepr::Slot { slot, len } = self.locals[l.index()] else {
            unreachable!("element access is for array locals")
        };
        let mut at = self.s(i);
        if !self.index_in_range(i, len) {
            let last = self.b.ins().iconst(types::I32, i64::from(len - 1));
            at = self.b.ins().umin(at, last);
        }
        let base = self.b.ins().stack_addr(types::I64, slot, 0);
        self.word_addr(base, at)
    }

    fn scratch_addr(&mut self, i: ValueId) -> Value {
        let (ptr, last) = self.scratch;
        let mut at = self.s(i);
        if let Some(w) = self.workgroup {
            // Offsets are within one workgroup's slabs: add the invocation's workgroup's block.
            let gx = self.b.ins().udiv_imm_u(self.x, i64::from(w.shape.0));
            let gy = self.b.ins().udiv_imm_u(self.y, i64::from(w.shape.1));
            let row = self.b.ins().imul(gy, w.per_row);
            let group = self.b.ins().iadd(row, gx);
            let base = self.b.ins().imul_imm_u(group, i64::from(w.words));
            at = self.b.ins().iadd(at, base);
        }
        let at = self.b.ins().umin(at, last);
        self.word_addr(ptr, at)
    }

    /// Copies `len` words from one stack slot to another, 16 bytes at a time where it can.
    fn copy(&mut self, from: StackSlot, to: StackSlot, len: u32) {
        if from == to {
            return;
        }
        let mut off = 0;
        while off < len {
            let (ty, n) = chunk(len - off);
            let x = self
                .b
                .ins()
                .stack_load(types::I64, ty, from, (off * 4) as i32);
            self.b
                .ins()
                .stack_store(types::I64, x, to, (off * 4) as i32);
            off += n;
        }
    }

    /// Sets every word of a stack slot to `x`.
    fn fill(&mut self, slot: StackSlot, len: u32, x: Value) {
        let bits = match self.b.func.dfg.value_type(x) {
            types::I8 => self.b.ins().uextend(types::I32, x),
            types::F32 => self.b.ins().bitcast(types::I32, MemFlagsData::new(), x),
            _ => x,
        };
        let wide = (len >= 4).then(|| self.b.ins().splat(types::I32X4, bits));
        let mut off = 0;
        while off < len {
            let (ty, n) = chunk(len - off);
            let v = if ty == types::I32X4 {
                wide.expect("made for len >= 4")
            } else {
                bits
            };
            self.b
                .ins()
                .stack_store(types::I64, v, slot, (off * 4) as i32);
            off += n;
        }
    }
}

/// The widest piece of a copy of `left` words: four words as one vector, else one.
fn chunk(left: u32) -> (Type, u32) {
    if left >= 4 {
        (types::I32X4, 4)
    } else {
        (types::I32, 1)
    }
}
