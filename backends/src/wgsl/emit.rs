//! Structured form -> `naga::Module`: a printer, one naga expression or statement per value and statement.
//!
//! What WGSL needs beyond the mapping table:
//! - WGSL evaluates expressions over constants at shader-creation time and rejects overflow, division by
//!   zero and non-finite results there. So no operation is ever emitted over constants only: one operand is
//!   first "laundered" through a function-local variable initialised to the constant, which makes it a
//!   runtime value with the same bits. Non-finite float constants, which WGSL cannot spell, are always built
//!   at run time from their bits.
//! - WGSL cannot insert into a vector value: an [`Inst::Insert`] goes through a function-local temporary.
//! - naga evaluates an expression where an `Emit` statement covers it; expressions are appended in the
//!   structured form's order and covered before each statement, so loads stay ordered with stores.

use crate::layout::{BindingKind, BindingLayout, PARAMS_HEADER_WORDS};
use crate::structured::{BinOp, Block as SBlock, Function, Inst, LocalId, Stmt, Ty, UnOp, ValueId};
use lalo_ir::{Axis, Kernel, Literal, Scalar};
use naga::{
    AddressSpace, ArraySize, BinaryOperator as B, Block, Expression as E, Handle, LocalVariable,
    MathFunction, Statement, StorageAccess, Type, TypeInner, UnaryOperator, VectorSize,
};
use std::collections::HashMap;
use std::num::NonZeroU32;

type H = Handle<E>;
const SP: naga::Span = naga::Span::UNDEFINED;
/// Expressions nested deeper than this are written as a `let` (naga's WGSL parser limits recursion).
const MAX_NESTING: u32 = 48;

/// Builds the module of `k`, whose structured form is `sf`.
pub(super) fn build(
    k: &Kernel,
    sf: &Function,
    layout: &BindingLayout,
    workgroup: (u32, u32, u32),
) -> naga::Module {
    let mut cx = Printer::new(sf);
    cx.declare_globals(k, layout);
    cx.declare_locals();
    let uvec3 = cx.ty(TypeInner::Vector {
        size: VectorSize::Tri,
        scalar: naga::Scalar::U32,
    });
    cx.f.arguments.push(naga::FunctionArgument {
        name: Some("gid".into()),
        ty: uvec3,
        binding: Some(naga::Binding::BuiltIn(naga::BuiltIn::GlobalInvocationId)),
    });
    cx.gid = Some(cx.expr(E::FunctionArgument(0)));
    cx.block(&sf.body);
    cx.flush();
    let Printer {
        mut m,
        mut f,
        mut blocks,
        ..
    } = cx;
    f.body = blocks.pop().unwrap_or_default();
    m.entry_points.push(naga::EntryPoint {
        name: "main".into(),
        stage: naga::ShaderStage::Compute,
        early_depth_test: None,
        workgroup_size: [workgroup.0, workgroup.1, workgroup.2],
        workgroup_size_overrides: None,
        function: f,
        mesh_info: None,
        task_payload: None,
        incoming_ray_payload: None,
    });
    m
}

struct Printer<'f> {
    sf: &'f Function,
    m: naga::Module,
    f: naga::Function,
    /// Blocks being printed, innermost last.
    blocks: Vec<Block>,
    /// First expression not yet covered by an `Emit`.
    emit_start: Option<usize>,
    /// The naga expression of each defined value (constants: made where first used).
    values: Vec<Option<H>>,
    locals: Vec<Handle<LocalVariable>>,
    /// Literal expressions, which need no `Emit` and so serve every block.
    literals: HashMap<Literal, H>,
    /// Variables initialised to constants, for laundering.
    launder: HashMap<Literal, Handle<LocalVariable>>,
    /// Temporaries for inserting into vector values, one per vector type.
    insert_tmp: HashMap<Ty, Handle<LocalVariable>>,
    /// Nesting depth of each value as naga's writer would inline it (see [`Printer::nesting`]).
    depth: Vec<u32>,
    params: Option<Handle<naga::GlobalVariable>>,
    inputs: Vec<Handle<naga::GlobalVariable>>,
    outputs: Vec<Handle<naga::GlobalVariable>>,
    scratch: Option<Handle<naga::GlobalVariable>>,
    gid: Option<H>,
}

impl<'f> Printer<'f> {
    fn new(sf: &'f Function) -> Self {
        Printer {
            sf,
            m: naga::Module::default(),
            f: naga::Function {
                name: Some("main".into()),
                ..Default::default()
            },
            blocks: vec![Block::new()],
            emit_start: None,
            values: vec![None; sf.values.len()],
            locals: Vec::new(),
            literals: HashMap::new(),
            launder: HashMap::new(),
            insert_tmp: HashMap::new(),
            depth: vec![0; sf.values.len()],
            params: None,
            inputs: Vec::new(),
            outputs: Vec::new(),
            scratch: None,
            gid: None,
        }
    }

    // ---- types -------------------------------------------------------------------------------------------

    fn ty(&mut self, inner: TypeInner) -> Handle<Type> {
        self.m.types.insert(Type { name: None, inner }, SP)
    }

    fn scalar_ty(&mut self, s: Scalar) -> Handle<Type> {
        self.ty(TypeInner::Scalar(naga_scalar(s)))
    }

    fn array_ty(&mut self, elem: Scalar, len: Option<u32>) -> Handle<Type> {
        let base = self.scalar_ty(elem);
        let stride = self.m.types[base].inner.size(self.m.to_ctx());
        let size = match len.and_then(NonZeroU32::new) {
            Some(n) => ArraySize::Constant(n),
            None => ArraySize::Dynamic,
        };
        self.ty(TypeInner::Array { base, size, stride })
    }

    fn value_ty(&mut self, t: Ty) -> Handle<Type> {
        match t {
            Ty::Scalar(s) => self.scalar_ty(s),
            Ty::Vector(s, n) => self.ty(TypeInner::Vector {
                size: vector_size(n),
                scalar: naga_scalar(s),
            }),
            Ty::Array(s, n) => self.array_ty(s, Some(n)),
        }
    }

    // ---- expressions, statements and blocks -----------------------------------------------------------

    fn expr(&mut self, e: E) -> H {
        if e.needs_pre_emit() {
            self.flush();
            return self.f.expressions.append(e, SP);
        }
        if self.emit_start.is_none() {
            self.emit_start = Some(self.f.expressions.len());
        }
        self.f.expressions.append(e, SP)
    }

    fn flush(&mut self) {
        if let Some(start) = self.emit_start.take() {
            if self.f.expressions.len() > start {
                let range = self.f.expressions.range_from(start);
                self.cur().push(Statement::Emit(range), SP);
            }
        }
    }

    fn cur(&mut self) -> &mut Block {
        self.blocks
            .last_mut()
            .expect("the function's block is always open")
    }

    fn stmt(&mut self, s: Statement) {
        self.flush();
        self.cur().push(s, SP);
    }

    /// Closes the block opened for a loop's body and emits `loop { body }` (it leaves by `break`).
    fn close_loop(&mut self) {
        self.flush();
        let body = self.blocks.pop().unwrap_or_default();
        self.stmt(Statement::Loop {
            body,
            continuing: Block::new(),
            break_if: None,
        });
    }

    /// `if condition { break; }`: leaves the enclosing loop.
    fn break_if(&mut self, condition: Handle<E>) {
        let mut brk = Block::new();
        brk.push(Statement::Break, SP);
        self.stmt(Statement::If {
            condition,
            accept: brk,
            reject: Block::new(),
        });
    }

    fn nested(&mut self, b: &SBlock) -> Block {
        self.flush();
        self.blocks.push(Block::new());
        self.block(b);
        self.flush();
        self.blocks.pop().unwrap_or_default()
    }

    fn local(&mut self, name: &str, ty: Handle<Type>, init: Option<H>) -> Handle<LocalVariable> {
        self.f.local_variables.append(
            LocalVariable {
                name: Some(name.into()),
                ty,
                init,
            },
            SP,
        )
    }

    fn local_ptr(&mut self, l: LocalId) -> H {
        let v = self.locals[l.index()];
        self.expr(E::LocalVariable(v))
    }

    fn load_var(&mut self, v: Handle<LocalVariable>) -> H {
        let p = self.expr(E::LocalVariable(v));
        self.expr(E::Load { pointer: p })
    }

    fn store(&mut self, pointer: H, value: H) {
        self.stmt(Statement::Store { pointer, value });
    }

    fn u32c(&mut self, v: u32) -> H {
        self.literal(Literal::U32(v))
    }

    fn is_literal(&self, h: H) -> bool {
        matches!(self.f.expressions[h], E::Literal(_))
    }

    /// A scalar constant; non-finite floats are built at run time from their bits.
    fn literal(&mut self, l: Literal) -> H {
        if let Literal::F32(bits) = l {
            if !f32::from_bits(bits).is_finite() {
                let raw = self.launder_literal(Literal::U32(bits));
                return self.expr(E::As {
                    expr: raw,
                    kind: naga::ScalarKind::Float,
                    convert: None,
                });
            }
        }
        if let Some(&h) = self.literals.get(&l) {
            return h;
        }
        let h = self.expr(E::Literal(match l {
            Literal::Bool(b) => naga::Literal::Bool(b),
            Literal::I32(v) => naga::Literal::I32(v),
            Literal::U32(v) => naga::Literal::U32(v),
            Literal::F32(bits) => naga::Literal::F32(f32::from_bits(bits)),
        }));
        self.literals.insert(l, h);
        h
    }

    /// A runtime copy of constant `l`: the load of a variable initialised to it.
    fn launder_literal(&mut self, l: Literal) -> H {
        let var = match self.launder.get(&l) {
            Some(&v) => v,
            None => {
                let ty = self.scalar_ty(l.scalar());
                let init = self.literal(l);
                let v = self.local("k", ty, Some(init));
                self.launder.insert(l, v);
                v
            }
        };
        self.load_var(var)
    }

    /// The expression of operand `v`.
    fn get(&mut self, v: ValueId) -> H {
        match self.sf.value(v).inst {
            Inst::Const(l) => self.literal(l),
            _ => {
                self.values[v.index()].expect("the structured form defines a value before its uses")
            }
        }
    }

    /// The operands' expressions, the first laundered when all are constants (see the module docs).
    fn operands<const N: usize>(&mut self, vs: [ValueId; N]) -> [H; N] {
        let mut hs = vs.map(|v| self.get(v));
        if hs.iter().all(|&h| self.is_literal(h)) {
            if let Inst::Const(l) = self.sf.value(vs[0]).inst {
                hs[0] = self.launder_literal(l);
            }
        }
        hs
    }

    // ---- globals -----------------------------------------------------------------------------------------

    fn declare_globals(&mut self, k: &Kernel, layout: &BindingLayout) {
        let u32_ty = self.scalar_ty(Scalar::U32);
        let mut members = Vec::new();
        let header = ["width", "height", "offset_x", "offset_y", "scratch_base"];
        debug_assert_eq!(header.len() as u32, PARAMS_HEADER_WORDS);
        for (i, name) in header.into_iter().enumerate() {
            members.push(naga::StructMember {
                name: Some(name.into()),
                ty: u32_ty,
                binding: None,
                offset: 4 * i as u32,
            });
        }
        for (i, p) in k.params.iter().enumerate() {
            let elem = if p.ty == Scalar::Bool {
                Scalar::U32
            } else {
                p.ty
            };
            members.push(naga::StructMember {
                name: Some(p.name.clone()),
                ty: self.scalar_ty(elem),
                binding: None,
                offset: 4 * (PARAMS_HEADER_WORDS + i as u32),
            });
        }
        let params_ty = self.m.types.insert(
            Type {
                name: Some("Params".into()),
                inner: TypeInner::Struct {
                    members,
                    span: layout.params_bytes,
                },
            },
            SP,
        );
        for b in &layout.bindings {
            let (space, ty) = match b.kind {
                BindingKind::Params => (AddressSpace::Uniform, params_ty),
                BindingKind::Input(_) => (
                    AddressSpace::Storage {
                        access: StorageAccess::LOAD,
                    },
                    self.array_ty(b.elem, None),
                ),
                BindingKind::Output(_) | BindingKind::Scratch => (
                    AddressSpace::Storage {
                        access: StorageAccess::LOAD | StorageAccess::STORE,
                    },
                    self.array_ty(b.elem, None),
                ),
            };
            let gv = self.m.global_variables.append(
                naga::GlobalVariable {
                    name: Some(b.name.clone()),
                    space,
                    binding: Some(naga::ResourceBinding {
                        group: 0,
                        binding: b.binding,
                    }),
                    ty,
                    init: None,
                    memory_decorations: Default::default(),
                },
                SP,
            );
            match b.kind {
                BindingKind::Params => self.params = Some(gv),
                BindingKind::Input(_) => self.inputs.push(gv),
                BindingKind::Output(_) => self.outputs.push(gv),
                BindingKind::Scratch => self.scratch = Some(gv),
            }
        }
        // Workgroup-stack's scratch: one workgroup's slabs in workgroup memory (WGSL zero-initializes it;
        // the lowering writes every word before it reads it).
        if let Some(sc) = k
            .scratch
            .filter(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
        {
            let words = (sc.workgroup_bytes() / 4) as u32;
            let ty = self.array_ty(Scalar::U32, Some(words));
            let gv = self.m.global_variables.append(
                naga::GlobalVariable {
                    name: Some("scratch".into()),
                    space: AddressSpace::WorkGroup,
                    binding: None,
                    ty,
                    init: None,
                    memory_decorations: Default::default(),
                },
                SP,
            );
            self.scratch = Some(gv);
        }
    }

    fn declare_locals(&mut self) {
        for l in &self.sf.locals {
            let ty = self.value_ty(l.ty);
            let v = self.local(&l.name, ty, None);
            self.locals.push(v);
        }
    }

    fn global(&mut self, gv: Option<Handle<naga::GlobalVariable>>) -> H {
        let gv = gv.expect("the layout declares every binding the kernel uses");
        self.expr(E::GlobalVariable(gv))
    }

    // ---- statements --------------------------------------------------------------------------------------

    fn block(&mut self, b: &SBlock) {
        // Nested `if`s (a cond-tree lowering) recurse once per level.
        lalo_ir::stack::with_room(|| self.block_inner(b))
    }

    fn block_inner(&mut self, b: &SBlock) {
        for s in b {
            match s {
                Stmt::Def(v) => {
                    let h = self.def(*v);
                    self.values[v.index()] = Some(h);
                    let name = match &self.sf.value(*v).name {
                        Some(name) => Some(name.clone()),
                        // naga's writer inlines single-use expressions and its parser limits nesting: a
                        // long chain (expand-tuples' selects over hundreds of elements) is cut into lets.
                        None if self.cut_nesting(*v) => Some(format!("t{}", v.0)),
                        None => None,
                    };
                    if let Some(name) = name {
                        if !self.f.expressions[h].needs_pre_emit()
                            && !self.f.named_expressions.contains_key(&h)
                        {
                            self.f.named_expressions.insert(h, name);
                        }
                    }
                }
                Stmt::Store(l, v) => {
                    let value = self.get(*v);
                    let p = self.local_ptr(*l);
                    self.store(p, value);
                }
                Stmt::StoreElem(l, i, v) => {
                    let (index, value) = (self.get(*i), self.get(*v));
                    let base = self.local_ptr(*l);
                    let p = self.expr(E::Access { base, index });
                    self.store(p, value);
                }
                Stmt::Fill(l, v) => self.fill(*l, *v),
                Stmt::ScratchStore(i, v) => {
                    let (index, value) = (self.get(*i), self.get(*v));
                    let base = self.global(self.scratch);
                    let p = self.expr(E::Access { base, index });
                    self.store(p, value);
                }
                Stmt::Output {
                    output,
                    index,
                    value,
                } => {
                    let (index, value) = (self.get(*index), self.get(*value));
                    let base = self.global(Some(self.outputs[*output as usize]));
                    let p = self.expr(E::Access { base, index });
                    self.store(p, value);
                }
                Stmt::If { cond, then, els } => {
                    let condition = self.get(*cond);
                    let accept = self.nested(then);
                    let reject = self.nested(els);
                    self.stmt(Statement::If {
                        condition,
                        accept,
                        reject,
                    });
                }
                Stmt::While { header, cond, body } => {
                    self.flush();
                    self.blocks.push(Block::new());
                    self.block(header);
                    let c = self.get(*cond);
                    let stop = self.expr(E::Unary {
                        op: UnaryOperator::LogicalNot,
                        expr: c,
                    });
                    self.break_if(stop);
                    self.block(body);
                    self.close_loop();
                }
                Stmt::Return => self.stmt(Statement::Return { value: None }),
            }
        }
    }

    /// Records how deeply value `v` nests the expressions naga's writer would inline into it (loads and
    /// constants are written on their own and end a nesting); whether it must be cut off as a `let`.
    fn cut_nesting(&mut self, v: ValueId) -> bool {
        let inst = &self.sf.value(v).inst;
        let d = if inst.is_load() || matches!(inst, Inst::Insert(..)) {
            0
        } else {
            1 + inst
                .operands()
                .iter()
                .map(|o| self.depth[o.index()])
                .max()
                .unwrap_or(0)
        };
        let cut = d >= MAX_NESTING;
        self.depth[v.index()] = if cut { 0 } else { d };
        cut
    }

    fn fill(&mut self, l: LocalId, v: ValueId) {
        let Ty::Array(_, len) = self.sf.local(l).ty else {
            unreachable!("only array locals are filled")
        };
        let ty = self.value_ty(self.sf.local(l).ty);
        let x = self.get(v);
        let ptr = self.local_ptr(l);
        let zero =
            matches!(self.sf.value(v).inst, Inst::Const(c) if c == Literal::zero(c.scalar()));
        if zero {
            let z = self.expr(E::ZeroValue(ty));
            self.store(ptr, z);
        } else if len <= 8 {
            let all = self.expr(E::Compose {
                ty,
                components: vec![x; len as usize],
            });
            self.store(ptr, all);
        } else {
            // for (var i = 0u; i < len; i++) { vec[i] = x; }
            let u = self.scalar_ty(Scalar::U32);
            let i = self.local("i", u, None);
            let ip = self.expr(E::LocalVariable(i));
            let zero = self.u32c(0);
            self.store(ip, zero);
            self.flush();
            self.blocks.push(Block::new());
            let iv = self.load_var(i);
            let n = self.u32c(len);
            let done = self.expr(E::Binary {
                op: B::GreaterEqual,
                left: iv,
                right: n,
            });
            self.break_if(done);
            let p = self.expr(E::Access {
                base: ptr,
                index: iv,
            });
            self.store(p, x);
            let one = self.u32c(1);
            let next = self.expr(E::Binary {
                op: B::Add,
                left: iv,
                right: one,
            });
            self.store(ip, next);
            self.close_loop();
        }
    }

    // ---- values ------------------------------------------------------------------------------------------

    fn def(&mut self, v: ValueId) -> H {
        let sf = self.sf;
        match sf.value(v).inst {
            Inst::Const(l) => self.literal(l),
            Inst::Un(op, a) => {
                let [expr] = self.operands([a]);
                let op = match (op, sf.ty(a).elem()) {
                    (UnOp::Neg, _) => UnaryOperator::Negate,
                    (UnOp::Not, Scalar::Bool) => UnaryOperator::LogicalNot,
                    (UnOp::Not, _) => UnaryOperator::BitwiseNot,
                };
                self.expr(E::Unary { op, expr })
            }
            Inst::Bin(op, a, b) => {
                let [left, right] = self.operands([a, b]);
                let op = match op {
                    BinOp::Add => B::Add,
                    BinOp::Sub => B::Subtract,
                    BinOp::Mul => B::Multiply,
                    BinOp::Div => B::Divide,
                    BinOp::Rem => B::Modulo,
                    BinOp::And => B::And,
                    BinOp::Or => B::InclusiveOr,
                    BinOp::Xor => B::ExclusiveOr,
                    BinOp::Shl => B::ShiftLeft,
                    BinOp::Shr => B::ShiftRight,
                    BinOp::Eq => B::Equal,
                    BinOp::Ne => B::NotEqual,
                    BinOp::Lt => B::Less,
                    BinOp::Le => B::LessEqual,
                    BinOp::Gt => B::Greater,
                    BinOp::Ge => B::GreaterEqual,
                };
                self.expr(E::Binary { op, left, right })
            }
            Inst::Select(c, a, b) => {
                let [condition, accept, reject] = self.operands([c, a, b]);
                self.expr(E::Select {
                    condition,
                    accept,
                    reject,
                })
            }
            Inst::Floor(a) => {
                let [a] = self.operands([a]);
                self.math(MathFunction::Floor, a, None, None)
            }
            Inst::Sqrt(a) => {
                let [a] = self.operands([a]);
                self.math(MathFunction::Sqrt, a, None, None)
            }
            Inst::Fma(a, b, c) => {
                let [a, b, c] = self.operands([a, b, c]);
                self.math(MathFunction::Fma, a, Some(b), Some(c))
            }
            Inst::UMin(a, b) => {
                let [a, b] = self.operands([a, b]);
                self.math(MathFunction::Min, a, Some(b), None)
            }
            Inst::Convert(to, a) | Inst::Bitcast(to, a) => {
                let [expr] = self.operands([a]);
                let s = naga_scalar(to);
                let convert = matches!(sf.value(v).inst, Inst::Convert(..)).then_some(s.width);
                self.expr(E::As {
                    expr,
                    kind: s.kind,
                    convert,
                })
            }
            Inst::Splat(n, a) => {
                let [value] = self.operands([a]);
                self.expr(E::Splat {
                    size: vector_size(n),
                    value,
                })
            }
            Inst::Extract(vec, i) => {
                let (base, index) = (self.get(vec), self.get(i));
                self.expr(E::Access { base, index })
            }
            Inst::Insert(vec, i, x) => {
                let ty = sf.ty(vec);
                let tmp = match self.insert_tmp.get(&ty) {
                    Some(&t) => t,
                    None => {
                        let nty = self.value_ty(ty);
                        let t = self.local("tmp", nty, None);
                        self.insert_tmp.insert(ty, t);
                        t
                    }
                };
                let (old, index, x) = (self.get(vec), self.get(i), self.get(x));
                let p = self.expr(E::LocalVariable(tmp));
                self.store(p, old);
                let elem = self.expr(E::Access { base: p, index });
                self.store(elem, x);
                self.load_var(tmp)
            }
            Inst::Load(l) => {
                let pointer = self.local_ptr(l);
                self.expr(E::Load { pointer })
            }
            Inst::LoadElem(l, i) => {
                let index = self.get(i);
                let base = self.local_ptr(l);
                let pointer = self.expr(E::Access { base, index });
                self.expr(E::Load { pointer })
            }
            Inst::InputLen(b) => {
                let base = self.global(Some(self.inputs[b as usize]));
                self.expr(E::ArrayLength(base))
            }
            Inst::InputLoad(b, i) | Inst::InputLoadInRange(b, i) => {
                let index = self.get(i);
                let base = self.global(Some(self.inputs[b as usize]));
                let pointer = self.expr(E::Access { base, index });
                self.expr(E::Load { pointer })
            }
            Inst::Uniform(word) => {
                let base = self.global(self.params);
                let pointer = self.expr(E::AccessIndex { base, index: word });
                self.expr(E::Load { pointer })
            }
            Inst::InvocationId(axis) => {
                let base = self
                    .gid
                    .expect("the entry point's argument is declared first");
                let index = match axis {
                    Axis::X => 0,
                    Axis::Y => 1,
                };
                self.expr(E::AccessIndex { base, index })
            }
            Inst::ScratchLoad(i) => {
                let index = self.get(i);
                let base = self.global(self.scratch);
                let pointer = self.expr(E::Access { base, index });
                self.expr(E::Load { pointer })
            }
        }
    }

    fn math(&mut self, fun: MathFunction, arg: H, arg1: Option<H>, arg2: Option<H>) -> H {
        self.expr(E::Math {
            fun,
            arg,
            arg1,
            arg2,
            arg3: None,
        })
    }
}

fn naga_scalar(s: Scalar) -> naga::Scalar {
    match s {
        Scalar::Bool => naga::Scalar::BOOL,
        Scalar::I32 => naga::Scalar::I32,
        Scalar::U32 => naga::Scalar::U32,
        Scalar::F32 => naga::Scalar::F32,
    }
}

fn vector_size(len: u32) -> VectorSize {
    match len {
        2 => VectorSize::Bi,
        3 => VectorSize::Tri,
        _ => VectorSize::Quad,
    }
}
