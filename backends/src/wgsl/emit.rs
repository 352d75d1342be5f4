//! Lowered IR -> `naga::Module`: one compute entry point built expression by expression.
//!
//! The walk is demand driven from the kernel's body and memoised per node (the IR is a DAG). A memo entry
//! is valid in two respects:
//! - where: entries are scoped, and what is emitted inside an `if` arm or a loop body is forgotten when the
//!   block closes, since naga expressions are only visible in the block that emits them;
//! - under which bindings: a shared node may sit under several binders of one variable (as `add-loop-fuel`
//!   makes them: the condition of a loop is evaluated once under the init's `let s` and again under the
//!   body's), so each entry records the innermost binding frame it read, and is reused only while that
//!   frame, and so every frame below it, is still the same.
//!
//! WGSL evaluates expressions over constants at shader-creation time and rejects overflow, division by zero
//! and non-finite results there. So no IR operation is ever emitted over constants only: one operand is
//! first "laundered" through a function-local variable initialised to the constant, which makes it a runtime
//! value with the same bits. Non-finite float constants, which WGSL cannot spell, are always built at run
//! time from their bits.

use super::WgslError;
use crate::layout::{BindingKind, BindingLayout, PARAMS_HEADER_WORDS, SCRATCH_BASE_WORD};
use lalo_ir::linearity::Linearity;
use lalo_ir::{Axis, BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Span, VarId};
use naga::{
    AddressSpace, ArraySize, BinaryOperator as B, Block, Expression as E, Handle, LocalVariable,
    MathFunction, Statement, StorageAccess, Type, TypeInner, UnaryOperator, VectorSize,
};
use std::collections::{HashMap, HashSet};
use std::num::NonZeroU32;

type H = Handle<E>;
const SP: naga::Span = naga::Span::UNDEFINED;

/// An IR value in terms of naga: tuples are flattened into trees.
#[derive(Clone, Debug)]
enum Value {
    /// A scalar expression.
    Scalar(H, Scalar),
    /// A `vecN<T>` value expression, `2 <= N <= 4`.
    Small { expr: H, elem: Scalar, len: u32 },
    /// A vector held in a function-local `array<T, N>` variable.
    Array {
        var: Handle<LocalVariable>,
        elem: Scalar,
        len: u32,
        /// Whether the node that made this value made or updated `var` itself, so that nothing but this value
        /// can still need what `var` held before: an `if` or a `while` may then keep its result in `var`
        /// instead of a copy. Cleared when the value is reached again through a variable or the memo.
        owned: bool,
    },
    /// A tuple.
    Tuple(Vec<Value>),
    /// The memory token: no data, only an identity, to check that effects can be emitted in dependency
    /// order (no load or store on a token that a store has already consumed).
    Token(u32),
}

/// What the emitter knows of a token: effects are emitted in evaluation order, which is token order as long
/// as no token is used after a store (or a move into a loop's or an `if`'s state) consumed it. Each chain of
/// tokens orders its own region of the scratch buffer, as global-stack lowering makes them.
#[derive(Clone, Copy, Debug)]
struct TokenState {
    /// A store or a move consumed it.
    consumed: bool,
    /// The loop nesting depth where it was made: a loop must not consume a token made outside it, since it
    /// would consume it again on the next iteration.
    depth: u32,
}

/// A memoised value, valid while the first `reads` binding frames are the ones it was computed under: the
/// frame at depth `reads` (1-based) still has identity `frame`. A frame changes only together with every
/// frame above it (popped, or renamed while a variable is shadowed, see [`Cx::with_binding`]), so that one
/// check covers every frame below it too.
#[derive(Clone, Debug)]
struct Memo {
    value: Value,
    reads: usize,
    frame: u64,
}

/// Function-local variables that hold a value of some shape across blocks.
#[derive(Clone, Debug)]
enum Slots {
    Scalar(Handle<LocalVariable>, Scalar),
    Small(Handle<LocalVariable>, Scalar, u32),
    /// The last field: whether the value read back owns the variable (see [`Value::Array`]).
    Array(Handle<LocalVariable>, Scalar, u32, bool),
    Tuple(Vec<Slots>),
    Token,
}

/// Builds the module of `k`.
pub(super) fn build(
    k: &Kernel,
    lin: &Linearity,
    layout: &BindingLayout,
    bounds: BoundsPolicy,
    workgroup: (u32, u32, u32),
) -> Result<naga::Module, WgslError> {
    let mut cx = Cx::new(k, lin, bounds);
    cx.declare_globals(layout);
    cx.entry()?;
    let Cx {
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
    Ok(m)
}

struct Cx<'k> {
    k: &'k Kernel,
    /// Which `vec_write`s may update their vector in place.
    lin: &'k Linearity,
    bounds: BoundsPolicy,
    m: naga::Module,
    f: naga::Function,
    /// Blocks being built, innermost last.
    blocks: Vec<Block>,
    /// First expression not yet covered by an `Emit`.
    emit_start: Option<usize>,
    memo: Vec<Option<Memo>>,
    /// Nodes memoised, in order, each with the entry it replaced, for restoring it when its scope closes.
    memo_log: Vec<(ExprId, Option<Memo>)>,
    /// Where each open memo scope starts in `memo_log`.
    scopes: Vec<usize>,
    /// The value of each bound variable and the depth of its frame in `frames`.
    env: Vec<Option<(Value, usize)>>,
    /// The identities of the live binding frames, outermost first (see [`Memo`]).
    frames: Vec<u64>,
    next_frame: u64,
    /// How many frames (counted from the outermost) the node being evaluated has read so far.
    reads: usize,
    /// Operand slots that refer to each node, among nodes reachable from the body.
    uses: Vec<u32>,
    launder: HashMap<Literal, Handle<LocalVariable>>,
    /// Every token made so far (see [`TokenState`]), and an undo log of consumptions for the arms of an `if`.
    tokens: Vec<TokenState>,
    consumed_log: Vec<u32>,
    /// Loop nesting depth of the code being emitted.
    depth: u32,
    small_tmp: HashMap<(Scalar, u32), Handle<LocalVariable>>,
    params: Option<Handle<naga::GlobalVariable>>,
    inputs: Vec<Handle<naga::GlobalVariable>>,
    outputs: Vec<Handle<naga::GlobalVariable>>,
    scratch: Option<Handle<naga::GlobalVariable>>,
    /// The dispatch's scratch base, loaded once at the top when the kernel has a scratch buffer.
    scratch_base: Option<H>,
    coord: [Option<H>; 2],
    size: [Option<H>; 2],
}

impl<'k> Cx<'k> {
    fn new(k: &'k Kernel, lin: &'k Linearity, bounds: BoundsPolicy) -> Self {
        let n = k.exprs.len();
        let mut uses = vec![0u32; n];
        let mut seen = vec![false; n];
        let mut stack = Vec::new();
        if k.body.index() < n {
            stack.push(k.body);
        }
        while let Some(e) = stack.pop() {
            if std::mem::replace(&mut seen[e.index()], true) {
                continue;
            }
            k.expr(e).for_each_child(|c| {
                if c.index() < n {
                    uses[c.index()] += 1;
                    stack.push(c);
                }
            });
        }
        Cx {
            k,
            lin,
            bounds,
            m: naga::Module::default(),
            f: naga::Function {
                name: Some("main".into()),
                ..Default::default()
            },
            blocks: vec![Block::new()],
            emit_start: None,
            memo: vec![None; n],
            memo_log: Vec::new(),
            scopes: Vec::new(),
            env: vec![None; k.vars.len()],
            frames: Vec::new(),
            next_frame: 0,
            reads: 0,
            uses,
            launder: HashMap::new(),
            tokens: Vec::new(),
            consumed_log: Vec::new(),
            depth: 0,
            small_tmp: HashMap::new(),
            params: None,
            inputs: Vec::new(),
            outputs: Vec::new(),
            scratch: None,
            scratch_base: None,
            coord: [None; 2],
            size: [None; 2],
        }
    }

    // ---- types -------------------------------------------------------------------------------------------

    fn ty(&mut self, inner: TypeInner) -> Handle<Type> {
        self.m.types.insert(Type { name: None, inner }, SP)
    }

    fn scalar_ty(&mut self, s: Scalar) -> Handle<Type> {
        self.ty(TypeInner::Scalar(naga_scalar(s)))
    }

    fn small_ty(&mut self, elem: Scalar, len: u32) -> Handle<Type> {
        self.ty(TypeInner::Vector {
            size: vector_size(len),
            scalar: naga_scalar(elem),
        })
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
                self.block().push(Statement::Emit(range), SP);
            }
        }
    }

    fn block(&mut self) -> &mut Block {
        self.blocks
            .last_mut()
            .expect("the function's block is always open")
    }

    fn stmt(&mut self, s: Statement) {
        self.flush();
        self.block().push(s, SP);
    }

    fn open(&mut self) {
        self.flush();
        self.blocks.push(Block::new());
        self.push_scope();
    }

    fn close(&mut self) -> Block {
        self.flush();
        self.pop_scope();
        self.blocks.pop().unwrap_or_default()
    }

    /// Starts a memo scope: nodes memoised from here on are forgotten at [`Cx::pop_scope`].
    fn push_scope(&mut self) {
        self.scopes.push(self.memo_log.len());
    }

    fn pop_scope(&mut self) {
        let mark = self.scopes.pop().unwrap_or(0);
        // In reverse, so that a node memoised twice in the scope gets back the entry from before it.
        for (e, before) in self.memo_log.drain(mark..).rev() {
            self.memo[e.index()] = before;
        }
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

    fn var_ptr(&mut self, v: Handle<LocalVariable>) -> H {
        self.expr(E::LocalVariable(v))
    }

    fn load_var(&mut self, v: Handle<LocalVariable>) -> H {
        let p = self.var_ptr(v);
        self.expr(E::Load { pointer: p })
    }

    fn store(&mut self, pointer: H, value: H) {
        self.stmt(Statement::Store { pointer, value });
    }

    fn bin(&mut self, op: B, left: H, right: H) -> H {
        self.expr(E::Binary { op, left, right })
    }

    fn un(&mut self, op: UnaryOperator, expr: H) -> H {
        self.expr(E::Unary { op, expr })
    }

    fn select(&mut self, condition: H, accept: H, reject: H) -> H {
        self.expr(E::Select {
            condition,
            accept,
            reject,
        })
    }

    fn math(&mut self, fun: MathFunction, args: &[H]) -> H {
        self.expr(E::Math {
            fun,
            arg: args[0],
            arg1: args.get(1).copied(),
            arg2: args.get(2).copied(),
            arg3: None,
        })
    }

    fn as_(&mut self, expr: H, to: Scalar, convert: bool) -> H {
        let s = naga_scalar(to);
        self.expr(E::As {
            expr,
            kind: s.kind,
            convert: convert.then_some(s.width),
        })
    }

    fn u32c(&mut self, v: u32) -> H {
        self.expr(E::Literal(naga::Literal::U32(v)))
    }

    fn is_const(&self, h: H) -> bool {
        matches!(self.f.expressions[h], E::Literal(_))
    }

    /// A scalar constant; non-finite floats are built at run time from their bits.
    fn literal(&mut self, l: Literal) -> H {
        match l {
            Literal::Bool(b) => self.expr(E::Literal(naga::Literal::Bool(b))),
            Literal::I32(v) => self.expr(E::Literal(naga::Literal::I32(v))),
            Literal::U32(v) => self.u32c(v),
            Literal::F32(bits) if f32::from_bits(bits).is_finite() => {
                self.expr(E::Literal(naga::Literal::F32(f32::from_bits(bits))))
            }
            Literal::F32(bits) => {
                let raw = self.launder_literal(Literal::U32(bits));
                self.as_(raw, Scalar::F32, false)
            }
        }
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

    fn launder(&mut self, h: H) -> H {
        let l = match self.f.expressions[h] {
            E::Literal(naga::Literal::Bool(b)) => Literal::Bool(b),
            E::Literal(naga::Literal::I32(v)) => Literal::I32(v),
            E::Literal(naga::Literal::U32(v)) => Literal::U32(v),
            E::Literal(naga::Literal::F32(v)) => Literal::F32(v.to_bits()),
            _ => return h,
        };
        self.launder_literal(l)
    }

    // ---- globals and the entry point ------------------------------------------------------------------

    fn declare_globals(&mut self, layout: &BindingLayout) {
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
        for (i, p) in self.k.params.iter().enumerate() {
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
    }

    fn uniform_word(&mut self, index: u32) -> H {
        let gv = self.params.expect("the uniform block is always declared");
        let base = self.expr(E::GlobalVariable(gv));
        let p = self.expr(E::AccessIndex { base, index });
        self.expr(E::Load { pointer: p })
    }

    fn entry(&mut self) -> Result<(), WgslError> {
        let uvec3 = self.ty(TypeInner::Vector {
            size: VectorSize::Tri,
            scalar: naga::Scalar::U32,
        });
        self.f.arguments.push(naga::FunctionArgument {
            name: Some("gid".into()),
            ty: uvec3,
            binding: Some(naga::Binding::BuiltIn(naga::BuiltIn::GlobalInvocationId)),
        });
        let gid = self.expr(E::FunctionArgument(0));
        let width = self.uniform_word(0);
        let height = self.uniform_word(1);
        let mut coord = [gid; 2];
        for (axis, c) in coord.iter_mut().enumerate() {
            let g = self.expr(E::AccessIndex {
                base: gid,
                index: axis as u32,
            });
            let off = self.uniform_word(2 + axis as u32);
            *c = self.bin(B::Add, g, off);
        }
        let out_x = self.bin(B::GreaterEqual, coord[0], width);
        let out_y = self.bin(B::GreaterEqual, coord[1], height);
        let outside = self.bin(B::LogicalOr, out_x, out_y);
        let mut ret = Block::new();
        ret.push(Statement::Return { value: None }, SP);
        self.stmt(Statement::If {
            condition: outside,
            accept: ret,
            reject: Block::new(),
        });
        self.coord = [Some(coord[0]), Some(coord[1])];
        self.size = [Some(width), Some(height)];
        if self.scratch.is_some() {
            let base = self.uniform_word(SCRATCH_BASE_WORD);
            self.name_values(&Value::Scalar(base, Scalar::U32), "scratch_base");
            self.scratch_base = Some(base);
        }
        let index = if self.k.grid.dims == 2 {
            let row = self.bin(B::Multiply, coord[1], width);
            self.bin(B::Add, row, coord[0])
        } else {
            coord[0]
        };

        let body = self.k.body;
        if body.index() >= self.k.exprs.len() {
            return Err(ill(self.k.span, "kernel", "the kernel has no body"));
        }
        let value = self.eval(body)?;
        let leaves = match (self.k.outputs.len(), value) {
            (1, v @ Value::Scalar(..)) => vec![v],
            (n, Value::Tuple(vs)) if vs.len() == n && n != 1 => vs,
            (n, _) => {
                return Err(ill(
                    self.k.span(body),
                    "kernel body",
                    format!("the body must yield one scalar per output ({n})"),
                ))
            }
        };
        for (i, leaf) in leaves.into_iter().enumerate() {
            let elem = self.k.outputs[i].elem;
            let h = match leaf {
                Value::Scalar(h, s) if s == elem => h,
                _ => {
                    return Err(ill(
                        self.k.span(body),
                        "kernel body",
                        format!("output `{}` needs a {elem}", self.k.outputs[i].name),
                    ))
                }
            };
            let base = self.expr(E::GlobalVariable(self.outputs[i]));
            let p = self.expr(E::Access { base, index });
            self.store(p, h);
        }
        self.flush();
        Ok(())
    }

    // ---- the walk --------------------------------------------------------------------------------------

    fn eval(&mut self, e: ExprId) -> Result<Value, WgslError> {
        if let Some(m) = self.memo.get(e.index()).and_then(Option::as_ref) {
            if m.reads == 0 || self.frames.get(m.reads - 1) == Some(&m.frame) {
                self.reads = self.reads.max(m.reads);
                return Ok(disown(m.value.clone()));
            }
        }
        let start = self.frames.len();
        let outer = std::mem::replace(&mut self.reads, 0);
        let v = stacker::maybe_grow(64 * 1024, 4 * 1024 * 1024, || self.eval_node(e))?;
        // Frames above `start` were bound inside `e` and are gone now. What `e` read below them is only
        // known as a maximum, so a read of an inner frame counts as a read of every outer one.
        let reads = self.reads.min(start);
        self.reads = outer.max(reads);
        // A shared node's value comes back from the memo, holding the same variables.
        let v = if self.uses.get(e.index()).is_some_and(|&n| n > 1) {
            disown(v)
        } else {
            v
        };
        let entry = Memo {
            value: v.clone(),
            reads,
            frame: reads.checked_sub(1).map_or(0, |d| self.frames[d]),
        };
        if let Some(slot) = self.memo.get_mut(e.index()) {
            let before = slot.replace(entry);
            self.memo_log.push((e, before));
        }
        Ok(v)
    }

    fn scalar(&mut self, e: ExprId) -> Result<(H, Scalar), WgslError> {
        match self.eval(e)? {
            Value::Scalar(h, s) => Ok((h, s)),
            _ => Err(ill(
                self.k.span(e),
                self.k.expr(e).kind_name(),
                "expected a scalar",
            )),
        }
    }

    fn scalar_of(&mut self, e: ExprId, want: Scalar) -> Result<H, WgslError> {
        match self.scalar(e)? {
            (h, s) if s == want => Ok(h),
            (_, s) => Err(ill(
                self.k.span(e),
                self.k.expr(e).kind_name(),
                format!("expected a {want}, found a {s}"),
            )),
        }
    }

    fn eval_node(&mut self, e: ExprId) -> Result<Value, WgslError> {
        let k = self.k;
        let span = k.span(e);
        Ok(match k.expr(e) {
            Expr::Const(l) => Value::Scalar(self.literal(*l), l.scalar()),
            Expr::Var(v) => match self.env.get(v.index()).cloned().flatten() {
                Some((val, depth)) => {
                    self.reads = self.reads.max(depth);
                    disown(val)
                }
                None => return Err(ill(span, "variable", "use of an unbound variable")),
            },
            Expr::Let { var, value, body } => {
                let val = self.eval(*value)?;
                self.name_values(&val, k.var_name(*var));
                self.with_binding(*var, val, |cx| cx.eval(*body))?
            }
            Expr::Tuple(xs) => {
                Value::Tuple(xs.iter().map(|x| self.eval(*x)).collect::<Result<_, _>>()?)
            }
            Expr::Proj { tuple, index } => match self.eval(*tuple)? {
                Value::Tuple(mut vs) if (*index as usize) < vs.len() => {
                    vs.swap_remove(*index as usize)
                }
                _ => return Err(ill(span, "projection", format!("no component {index}"))),
            },
            Expr::Prim { op, args } => self.prim(e, *op, args)?,
            Expr::Cast { to, arg } => {
                let (h, from) = self.scalar(*arg)?;
                let h = if self.is_const(h) { self.launder(h) } else { h };
                Value::Scalar(self.cast(h, from, *to), *to)
            }
            Expr::Bitcast { to, arg } => {
                let (h, from) = self.scalar(*arg)?;
                if from == Scalar::Bool || *to == Scalar::Bool {
                    return Err(ill(span, "bitcast", "bool has no bits to reinterpret"));
                }
                let h = if self.is_const(h) { self.launder(h) } else { h };
                let r = if from == *to {
                    h
                } else {
                    self.as_(h, *to, false)
                };
                Value::Scalar(r, *to)
            }
            Expr::Cond { cond, then, els } => self.cond(*cond, *then, *els)?,
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.while_(*state, *init, *cond, *body)?,
            Expr::Load { buffer, index } => {
                let Some(&gv) = self.inputs.get(*buffer as usize) else {
                    return Err(ill(
                        span,
                        "buffer read",
                        format!("no input buffer {buffer}"),
                    ));
                };
                let elem = k.inputs[*buffer as usize].elem;
                let i = self.scalar_of(*index, Scalar::U32)?;
                let base = self.expr(E::GlobalVariable(gv));
                let len = self.expr(E::ArrayLength(base));
                let one = self.u32c(1);
                let last = self.bin(B::Subtract, len, one);
                let clamped = self.math(MathFunction::Min, &[i, last]);
                let p = self.expr(E::Access {
                    base,
                    index: clamped,
                });
                let loaded = self.expr(E::Load { pointer: p });
                let in_range = self.bin(B::Less, i, len);
                let zero = self.literal(Literal::zero(elem));
                Value::Scalar(self.select(in_range, loaded, zero), elem)
            }
            Expr::Param(i) => {
                let Some(p) = k.params.get(*i as usize) else {
                    return Err(ill(span, "parameter", format!("no parameter {i}")));
                };
                let word = self.uniform_word(PARAMS_HEADER_WORDS + i);
                let h = if p.ty == Scalar::Bool {
                    let zero = self.u32c(0);
                    self.bin(B::NotEqual, word, zero)
                } else {
                    word
                };
                Value::Scalar(h, p.ty)
            }
            Expr::GlobalId(axis) => Value::Scalar(self.axis(self.coord, *axis, 0), Scalar::U32),
            Expr::GridSize(axis) => Value::Scalar(self.axis(self.size, *axis, 1), Scalar::U32),
            Expr::VecFill { len, value } => self.vec_fill(e, *len, *value)?,
            Expr::VecIndex { vec, index } => self.vec_index(e, *vec, *index)?,
            Expr::VecWrite { vec, index, value } => self.vec_write(e, *vec, *index, *value)?,
            Expr::TokenStart => self.fresh_token(),
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => {
                let t = self.token_operand(*token)?;
                self.take_token(t, span, "scratch_load", false)?;
                let p = self.scratch_ptr(span, "scratch_load", *offset)?;
                let word = self.expr(E::Load { pointer: p });
                let h = match elem {
                    Scalar::U32 => word,
                    Scalar::Bool => {
                        let zero = self.u32c(0);
                        self.bin(B::NotEqual, word, zero)
                    }
                    s => self.as_(word, *s, false),
                };
                Value::Scalar(h, *elem)
            }
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => {
                let t = self.token_operand(*token)?;
                let p = self.scratch_ptr(span, "scratch_store", *offset)?;
                let (x, s) = self.scalar(*value)?;
                // The operands may still read through the token; the store consumes it after them.
                self.take_token(t, span, "scratch_store", true)?;
                let word = match s {
                    Scalar::U32 => x,
                    Scalar::Bool => {
                        let (one, zero) = (self.u32c(1), self.u32c(0));
                        self.select(x, one, zero)
                    }
                    _ => self.as_(x, Scalar::U32, false),
                };
                self.store(p, word);
                self.fresh_token()
            }
        })
    }

    fn axis(&mut self, table: [Option<H>; 2], axis: Axis, one_d_y: u32) -> H {
        match (axis, self.k.grid.dims) {
            (Axis::X, _) => table[0].expect("set before the body is walked"),
            (Axis::Y, 2) => table[1].expect("set before the body is walked"),
            (Axis::Y, _) => self.u32c(one_d_y),
        }
    }

    /// Binds `var` to `val` in a new frame while `f` runs.
    ///
    /// A new frame has a new identity, which is what keeps entries memoised under an earlier binding of
    /// `var` (a sibling binder, or the same binder walked again) from being reused. Shadowing a live
    /// binding of `var` needs more: entries that read the shadowed frame, or any frame above it, were
    /// memoised with `var` meaning the old value, so those frames get new identities for the duration.
    fn with_binding<T>(
        &mut self,
        var: VarId,
        val: Value,
        f: impl FnOnce(&mut Self) -> Result<T, WgslError>,
    ) -> Result<T, WgslError> {
        let i = var.index();
        if i >= self.env.len() {
            return Err(ill(
                Span::default(),
                "binder",
                "a variable outside the kernel's table",
            ));
        }
        let shadowed = self.env[i].as_ref().map(|&(_, depth)| depth);
        let mut renamed = Vec::new();
        if let Some(depth) = shadowed {
            for d in depth - 1..self.frames.len() {
                let fresh = self.fresh_frame();
                renamed.push((d, std::mem::replace(&mut self.frames[d], fresh)));
            }
        }
        let frame = self.fresh_frame();
        self.frames.push(frame);
        let old = self.env[i].replace((val, self.frames.len()));
        let r = f(self);
        self.env[i] = old;
        self.frames.pop();
        // Entries memoised before the shadowing binding are valid again; those made under it are not.
        for (d, id) in renamed {
            self.frames[d] = id;
        }
        r
    }

    fn fresh_frame(&mut self) -> u64 {
        self.next_frame += 1;
        self.next_frame
    }

    /// Gives the let-bound scalar `v` the IR's name in the output, where naga allows a name.
    fn name_values(&mut self, v: &Value, name: &str) {
        if let Value::Scalar(h, _) | Value::Small { expr: h, .. } = *v {
            if !self.f.expressions[h].needs_pre_emit() && !self.f.named_expressions.contains_key(&h)
            {
                self.f.named_expressions.insert(h, name.to_string());
            }
        }
    }

    fn fresh_token(&mut self) -> Value {
        self.tokens.push(TokenState {
            consumed: false,
            depth: self.depth,
        });
        Value::Token(self.tokens.len() as u32 - 1)
    }

    /// Evaluates the token operand `e` of a scratch access.
    fn token_operand(&mut self, e: ExprId) -> Result<u32, WgslError> {
        match self.eval(e)? {
            Value::Token(t) => Ok(t),
            _ => Err(ill(
                self.k.span(e),
                self.k.expr(e).kind_name(),
                "expected a token",
            )),
        }
    }

    /// Checks that token `t` may be used by `what` at `span`, and consumes it if `consume`.
    fn take_token(
        &mut self,
        t: u32,
        span: Span,
        what: &'static str,
        consume: bool,
    ) -> Result<(), WgslError> {
        let state = self.tokens[t as usize];
        let why = if state.consumed {
            "its token was consumed by a store emitted before it, so it cannot be ordered before that store \
             (tokens must be used linearly, as global-stack lowering makes them)"
        } else if consume && state.depth < self.depth {
            "it consumes a token made outside the enclosing loop, once per iteration (only the loop's state \
             may carry a token from one iteration to the next)"
        } else {
            if consume {
                self.tokens[t as usize].consumed = true;
                self.consumed_log.push(t);
            }
            return Ok(());
        };
        Err(WgslError::Unsupported {
            what,
            why: why.into(),
            span,
        })
    }

    /// Consumes every token in `v`, which moves into the state of a loop or the result of an `if` at `e`.
    fn move_tokens(&mut self, e: ExprId, v: &Value) -> Result<(), WgslError> {
        match v {
            Value::Token(t) => {
                self.take_token(*t, self.k.span(e), self.k.expr(e).kind_name(), true)
            }
            Value::Tuple(vs) => vs.iter().try_for_each(|v| self.move_tokens(e, v)),
            _ => Ok(()),
        }
    }

    fn scratch_ptr(
        &mut self,
        span: Span,
        what: &'static str,
        offset: ExprId,
    ) -> Result<H, WgslError> {
        let Some(gv) = self.scratch else {
            return Err(WgslError::Unsupported {
                what,
                why: "the kernel declares no scratch buffer".into(),
                span,
            });
        };
        let off = self.scalar_of(offset, Scalar::U32)?;
        // Offsets are absolute over the grid; the binding starts at this dispatch's scratch base.
        let first = self
            .scratch_base
            .expect("the scratch base is loaded with the scratch buffer");
        let index = self.bin(B::Subtract, off, first);
        let base = self.expr(E::GlobalVariable(gv));
        Ok(self.expr(E::Access { base, index }))
    }

    // ---- control flow ----------------------------------------------------------------------------------

    fn cond(&mut self, cond: ExprId, then: ExprId, els: ExprId) -> Result<Value, WgslError> {
        let c = self.scalar_of(cond, Scalar::Bool)?;
        // The arms are separate paths: what the then arm consumes, the else arm may still use.
        let mark = self.consumed_log.len();
        self.open();
        let t = self.eval(then)?;
        self.move_tokens(then, &t)?;
        let then_consumed = self.consumed_log.split_off(mark);
        for &tok in &then_consumed {
            self.tokens[tok as usize].consumed = false;
        }
        // The then arm's stores wait until the else arm has shown which variables the result can live in.
        let accept = self.close();
        self.open();
        let f = self.eval(els)?;
        self.move_tokens(els, &f)?;
        // After the `if`, a token is consumed if either arm consumed it.
        for tok in then_consumed {
            self.tokens[tok as usize].consumed = true;
            self.consumed_log.push(tok);
        }
        let slots = self.join_slots(&t, &f, "branch", &mut HashSet::new());
        self.store_slots(&slots, &f, els)?;
        let reject = self.close();
        self.blocks.push(accept);
        self.store_slots(&slots, &t, then)?;
        self.flush();
        let accept = self.blocks.pop().unwrap_or_default();
        self.stmt(Statement::If {
            condition: c,
            accept,
            reject,
        });
        Ok(self.read_slots(&slots))
    }

    fn while_(
        &mut self,
        state: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
    ) -> Result<Value, WgslError> {
        let v0 = self.eval(init)?;
        let name = self
            .k
            .vars
            .get(state)
            .map_or("state", |v| v.name.as_str())
            .to_string();
        // An array the init owns holds the state itself: the loop starts without a copy.
        let slots = self.slots_for(&v0, &name, &mut HashSet::new());
        self.store_slots(&slots, &v0, init)?;
        self.move_tokens(init, &v0)?;
        self.open();
        self.depth += 1;
        let s = self.read_slots(&slots);
        let r = self.with_binding(state, s, |cx| {
            let c = cx.scalar_of(cond, Scalar::Bool)?;
            let stop = cx.un(UnaryOperator::LogicalNot, c);
            let mut brk = Block::new();
            brk.push(Statement::Break, SP);
            cx.stmt(Statement::If {
                condition: stop,
                accept: brk,
                reject: Block::new(),
            });
            let next = cx.eval(body)?;
            cx.move_tokens(body, &next)?;
            cx.store_slots(&slots, &next, body)
        });
        self.depth -= 1;
        r?;
        let body = self.close();
        self.stmt(Statement::Loop {
            body,
            continuing: Block::new(),
            break_if: None,
        });
        Ok(self.read_slots(&slots))
    }

    /// Function-local variables able to hold values shaped like `v`. An array that `v` owns is its own slot
    /// (each variable at most once, tracked in `claimed`), so storing `v` copies nothing.
    fn slots_for(
        &mut self,
        v: &Value,
        name: &str,
        claimed: &mut HashSet<Handle<LocalVariable>>,
    ) -> Slots {
        match v {
            Value::Scalar(_, s) => {
                let ty = self.scalar_ty(*s);
                Slots::Scalar(self.local(name, ty, None), *s)
            }
            Value::Small { elem, len, .. } => {
                let ty = self.small_ty(*elem, *len);
                Slots::Small(self.local(name, ty, None), *elem, *len)
            }
            Value::Array {
                var,
                elem,
                len,
                owned,
            } => {
                let var = if *owned && claimed.insert(*var) {
                    *var
                } else {
                    let ty = self.array_ty(*elem, Some(*len));
                    self.local(name, ty, None)
                };
                Slots::Array(var, *elem, *len, true)
            }
            Value::Tuple(vs) => Slots::Tuple(
                vs.iter()
                    .map(|v| self.slots_for(v, name, claimed))
                    .collect(),
            ),
            Value::Token(_) => Slots::Token,
        }
    }

    /// Slots for the result of an `if` whose arms yield `t` and `f`. An array both arms keep in one variable
    /// stays there; otherwise an array that one arm owns becomes the slot, and only the other arm stores into
    /// it: what that variable held before the `if` is not needed once the owning arm has run, and in the
    /// other arm it is overwritten only at the arm's end.
    fn join_slots(
        &mut self,
        t: &Value,
        f: &Value,
        name: &str,
        claimed: &mut HashSet<Handle<LocalVariable>>,
    ) -> Slots {
        match (t, f) {
            (Value::Tuple(ts), Value::Tuple(fs)) if ts.len() == fs.len() => Slots::Tuple(
                ts.iter()
                    .zip(fs)
                    .map(|(t, f)| self.join_slots(t, f, name, claimed))
                    .collect(),
            ),
            (
                Value::Array {
                    var: a,
                    elem,
                    len,
                    owned: ta,
                },
                Value::Array {
                    var: b, owned: fb, ..
                },
            ) => {
                let (var, owned) = if a == b && claimed.insert(*a) {
                    (*a, *ta || *fb)
                } else if *ta && claimed.insert(*a) {
                    (*a, true)
                } else if *fb && claimed.insert(*b) {
                    (*b, true)
                } else {
                    let ty = self.array_ty(*elem, Some(*len));
                    (self.local(name, ty, None), true)
                };
                Slots::Array(var, *elem, *len, owned)
            }
            _ => self.slots_for(t, name, &mut HashSet::new()),
        }
    }

    /// Stores `v` into `slots`. Every value is loaded before the first store, so a store cannot change a
    /// value that a later store of the same group reads (as in a swap of two state components).
    fn store_slots(&mut self, slots: &Slots, v: &Value, at: ExprId) -> Result<(), WgslError> {
        let mut pairs = Vec::new();
        self.pair_slots(slots, v, at, &mut pairs)?;
        for (var, h) in pairs {
            let p = self.var_ptr(var);
            self.store(p, h);
        }
        Ok(())
    }

    fn pair_slots(
        &mut self,
        slots: &Slots,
        v: &Value,
        at: ExprId,
        out: &mut Vec<(Handle<LocalVariable>, H)>,
    ) -> Result<(), WgslError> {
        match (slots, v) {
            (Slots::Scalar(var, s), Value::Scalar(h, t)) if s == t => out.push((*var, *h)),
            (Slots::Small(var, s, n), Value::Small { expr, elem, len })
                if (s, n) == (elem, len) =>
            {
                out.push((*var, *expr))
            }
            (
                Slots::Array(var, s, n, _),
                Value::Array {
                    var: src,
                    elem,
                    len,
                    ..
                },
            ) if (s, n) == (elem, len) => {
                if var != src {
                    let h = self.load_var(*src);
                    out.push((*var, h));
                }
            }
            (Slots::Tuple(ss), Value::Tuple(vs)) if ss.len() == vs.len() => {
                for (s, v) in ss.iter().zip(vs) {
                    self.pair_slots(s, v, at, out)?;
                }
            }
            (Slots::Token, Value::Token(_)) => {}
            _ => {
                return Err(ill(
                    self.k.span(at),
                    self.k.expr(at).kind_name(),
                    "the arms of an `if` or the state of a `while` disagree in type",
                ))
            }
        }
        Ok(())
    }

    fn read_slots(&mut self, slots: &Slots) -> Value {
        match slots {
            Slots::Scalar(var, s) => Value::Scalar(self.load_var(*var), *s),
            Slots::Small(var, elem, len) => Value::Small {
                expr: self.load_var(*var),
                elem: *elem,
                len: *len,
            },
            Slots::Array(var, elem, len, owned) => Value::Array {
                var: *var,
                elem: *elem,
                len: *len,
                owned: *owned,
            },
            Slots::Tuple(ss) => Value::Tuple(ss.iter().map(|s| self.read_slots(s)).collect()),
            Slots::Token => self.fresh_token(),
        }
    }

    // ---- vectors ---------------------------------------------------------------------------------------

    fn vec_fill(&mut self, e: ExprId, len: u32, value: ExprId) -> Result<Value, WgslError> {
        let (x, elem) = self.scalar(value)?;
        if !(1..=lalo_ir::MAX_VEC_LEN).contains(&len) {
            return Err(ill(
                self.k.span(e),
                "vec_fill",
                format!("length {len} is out of 1..=1024"),
            ));
        }
        if is_small(len) {
            // A splat of a constant is a constant expression, which WGSL would fold with its uses.
            let x = if self.is_const(x) { self.launder(x) } else { x };
            let expr = self.expr(E::Splat {
                size: vector_size(len),
                value: x,
            });
            return Ok(Value::Small { expr, elem, len });
        }
        let ty = self.array_ty(elem, Some(len));
        let var = self.local("vec", ty, None);
        let ptr = self.var_ptr(var);
        let is_zero = matches!(
            self.f.expressions[x],
            E::Literal(naga::Literal::U32(0) | naga::Literal::I32(0) | naga::Literal::Bool(false))
        ) || matches!(self.f.expressions[x], E::Literal(naga::Literal::F32(f)) if f.to_bits() == 0);
        if is_zero {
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
            let ip = self.var_ptr(i);
            let zero = self.u32c(0);
            self.store(ip, zero);
            self.open();
            let iv = self.load_var(i);
            let n = self.u32c(len);
            let done = self.bin(B::GreaterEqual, iv, n);
            let mut brk = Block::new();
            brk.push(Statement::Break, SP);
            self.stmt(Statement::If {
                condition: done,
                accept: brk,
                reject: Block::new(),
            });
            let p = self.expr(E::Access {
                base: ptr,
                index: iv,
            });
            self.store(p, x);
            let one = self.u32c(1);
            let next = self.bin(B::Add, iv, one);
            self.store(ip, next);
            let body = self.close();
            self.stmt(Statement::Loop {
                body,
                continuing: Block::new(),
                break_if: None,
            });
        }
        Ok(Value::Array {
            var,
            elem,
            len,
            owned: true,
        })
    }

    /// The index to use for an access of a `len`-element vector, after the bounds policy; `None` when the
    /// access is statically out of range under `read-zero-skip-write`. The guard, when one is returned, is
    /// the run-time in-range test the access must sit under.
    fn bounded_index(
        &mut self,
        e: ExprId,
        what: &'static str,
        index: ExprId,
        len: u32,
    ) -> Result<Option<(H, Option<H>)>, WgslError> {
        let i = self.scalar_of(index, Scalar::U32)?;
        if let E::Literal(naga::Literal::U32(c)) = self.f.expressions[i] {
            return match (c < len, self.bounds) {
                (true, _) => Ok(Some((i, None))),
                (false, BoundsPolicy::Restrict) => Ok(Some((self.u32c(len - 1), None))),
                (false, BoundsPolicy::ReadZeroSkipWrite) => Ok(None),
                (false, BoundsPolicy::Unchecked) => Err(WgslError::ConstIndexOutOfRange {
                    what,
                    index: c,
                    len,
                    span: self.k.span(e),
                }),
            };
        }
        Ok(Some(match self.bounds {
            BoundsPolicy::Restrict => {
                let last = self.u32c(len - 1);
                (self.math(MathFunction::Min, &[i, last]), None)
            }
            BoundsPolicy::ReadZeroSkipWrite => {
                let n = self.u32c(len);
                let ok = self.bin(B::Less, i, n);
                // Reads clamp as well, so that the access is in range whichever way `select` evaluates.
                let last = self.u32c(len - 1);
                let clamped = if what == "vec_index" {
                    self.math(MathFunction::Min, &[i, last])
                } else {
                    i
                };
                (clamped, Some(ok))
            }
            BoundsPolicy::Unchecked => (i, None),
        }))
    }

    fn vec_index(&mut self, e: ExprId, vec: ExprId, index: ExprId) -> Result<Value, WgslError> {
        let v = self.eval(vec)?;
        let (elem, len) =
            vec_shape(&v).ok_or_else(|| ill(self.k.span(vec), "vec_index", "expected a vec"))?;
        let Some((i, guard)) = self.bounded_index(e, "vec_index", index, len)? else {
            return Ok(Value::Scalar(self.literal(Literal::zero(elem)), elem));
        };
        let x = match v {
            Value::Small { expr, .. } => self.expr(E::Access {
                base: expr,
                index: i,
            }),
            Value::Array { var, .. } => {
                let base = self.var_ptr(var);
                let p = self.expr(E::Access { base, index: i });
                self.expr(E::Load { pointer: p })
            }
            _ => unreachable!("vec_shape accepted it"),
        };
        let x = match guard {
            Some(ok) => {
                let zero = self.literal(Literal::zero(elem));
                self.select(ok, x, zero)
            }
            None => x,
        };
        Ok(Value::Scalar(x, elem))
    }

    fn vec_write(
        &mut self,
        e: ExprId,
        vec: ExprId,
        index: ExprId,
        value: ExprId,
    ) -> Result<Value, WgslError> {
        let v = self.eval(vec)?;
        let (elem, len) =
            vec_shape(&v).ok_or_else(|| ill(self.k.span(vec), "vec_write", "expected a vec"))?;
        let bounded = self.bounded_index(e, "vec_write", index, len)?;
        let x = self.scalar_of(value, elem)?;
        let Some((i, guard)) = bounded else {
            // Statically skipped: the same vector, which the operand may still need.
            return Ok(disown(v));
        };
        let (var, result_small) = match v {
            Value::Small { expr, .. } => {
                let var = match self.small_tmp.get(&(elem, len)) {
                    Some(&t) => t,
                    None => {
                        let ty = self.small_ty(elem, len);
                        let t = self.local("tmp", ty, None);
                        self.small_tmp.insert((elem, len), t);
                        t
                    }
                };
                let p = self.var_ptr(var);
                self.store(p, expr);
                (var, true)
            }
            Value::Array { var, .. } if self.lin.is_in_place(e) => (var, false),
            Value::Array { var: src, .. } => {
                let ty = self.array_ty(elem, Some(len));
                let var = self.local("vec", ty, None);
                let copy = self.load_var(src);
                let p = self.var_ptr(var);
                self.store(p, copy);
                (var, false)
            }
            _ => unreachable!("vec_shape accepted it"),
        };
        let base = self.var_ptr(var);
        let p = self.expr(E::Access { base, index: i });
        match guard {
            Some(ok) => {
                self.flush();
                let mut accept = Block::new();
                accept.push(
                    Statement::Store {
                        pointer: p,
                        value: x,
                    },
                    SP,
                );
                self.stmt(Statement::If {
                    condition: ok,
                    accept,
                    reject: Block::new(),
                });
            }
            None => self.store(p, x),
        }
        Ok(if result_small {
            Value::Small {
                expr: self.load_var(var),
                elem,
                len,
            }
        } else {
            // In place, the write consumed what the variable held; otherwise it wrote a fresh copy.
            Value::Array {
                var,
                elem,
                len,
                owned: true,
            }
        })
    }

    // ---- operations ------------------------------------------------------------------------------------

    fn prim(&mut self, e: ExprId, op: PrimOp, args: &[ExprId]) -> Result<Value, WgslError> {
        let span = self.k.span(e);
        if args.len() != op.arity() {
            return Err(ill(
                span,
                op.name(),
                format!("takes {} operands", op.arity()),
            ));
        }
        let mut hs = Vec::with_capacity(args.len());
        let mut ts = Vec::with_capacity(args.len());
        for a in args {
            let (h, t) = self.scalar(*a)?;
            hs.push(h);
            ts.push(t);
        }
        if hs.iter().all(|&h| self.is_const(h)) {
            hs[0] = self.launder(hs[0]);
        }
        let bad = |why: &str| ill(span, op.name(), why.to_string());
        let same = |ts: &[Scalar]| ts.windows(2).all(|w| w[0] == w[1]);
        use PrimOp as P;
        let t = ts[0];
        let (h, out) = match op {
            P::Add | P::Sub | P::Mul | P::Div | P::Rem | P::Min | P::Max => {
                if !same(&ts) || !t.is_numeric() || (op == P::Rem && !t.is_int()) {
                    return Err(bad("operands must be numbers of one type"));
                }
                let (a, b) = (hs[0], hs[1]);
                let h = match op {
                    P::Add => self.bin(B::Add, a, b),
                    P::Sub => self.bin(B::Subtract, a, b),
                    P::Mul => self.bin(B::Multiply, a, b),
                    P::Div if t == Scalar::F32 => self.bin(B::Divide, a, b),
                    P::Div => self.int_div(B::Divide, a, b, t),
                    P::Rem => self.int_div(B::Modulo, a, b, t),
                    P::Min => {
                        let c = self.bin(B::Less, a, b);
                        self.select(c, a, b)
                    }
                    _ => {
                        let c = self.bin(B::Greater, a, b);
                        self.select(c, a, b)
                    }
                };
                (h, t)
            }
            P::Neg | P::Abs => {
                let a = hs[0];
                let h = match (op, t) {
                    (_, Scalar::Bool) => return Err(bad("operand must be a number")),
                    (P::Neg, Scalar::I32) => self.un(UnaryOperator::Negate, a),
                    (P::Neg, Scalar::U32) => {
                        let zero = self.u32c(0);
                        self.bin(B::Subtract, zero, a)
                    }
                    (P::Abs, Scalar::I32) => self.math(MathFunction::Abs, &[a]),
                    (P::Abs, Scalar::U32) => a,
                    // Sign-bit arithmetic, so that NaN payloads and signs are exact.
                    (P::Neg, _) => self.float_bits(a, B::ExclusiveOr, 0x8000_0000),
                    _ => self.float_bits(a, B::And, 0x7fff_ffff),
                };
                (h, t)
            }
            P::Floor | P::Sqrt | P::Fma => {
                if !same(&ts) || t != Scalar::F32 {
                    return Err(bad("operands must be f32"));
                }
                let fun = match op {
                    P::Floor => MathFunction::Floor,
                    P::Sqrt => MathFunction::Sqrt,
                    _ => MathFunction::Fma,
                };
                (self.math(fun, &hs), t)
            }
            P::Eq | P::Ne | P::Lt | P::Le | P::Gt | P::Ge => {
                if !same(&ts) {
                    return Err(bad("operands must have one type"));
                }
                let (mut a, mut b) = (hs[0], hs[1]);
                if t == Scalar::Bool && !matches!(op, P::Eq | P::Ne) {
                    // WGSL orders no bools: compare them as 0 and 1.
                    a = self.cast(a, Scalar::Bool, Scalar::U32);
                    b = self.cast(b, Scalar::Bool, Scalar::U32);
                }
                let h = match op {
                    P::Eq => self.bin(B::Equal, a, b),
                    // `ne` is `not(eq)`: true on NaN.
                    P::Ne if t == Scalar::F32 => {
                        let eq = self.bin(B::Equal, a, b);
                        self.un(UnaryOperator::LogicalNot, eq)
                    }
                    P::Ne => self.bin(B::NotEqual, a, b),
                    P::Lt => self.bin(B::Less, a, b),
                    P::Le => self.bin(B::LessEqual, a, b),
                    P::Gt => self.bin(B::Greater, a, b),
                    _ => self.bin(B::GreaterEqual, a, b),
                };
                (h, Scalar::Bool)
            }
            P::And | P::Or | P::Xor => {
                if !same(&ts) || t == Scalar::F32 {
                    return Err(bad("operands must be bool, i32 or u32, of one type"));
                }
                let (a, b) = (hs[0], hs[1]);
                let bop = match (op, t) {
                    (P::And, _) => B::And,
                    (P::Or, _) => B::InclusiveOr,
                    (_, Scalar::Bool) => B::NotEqual,
                    _ => B::ExclusiveOr,
                };
                (self.bin(bop, a, b), t)
            }
            P::Not => {
                let h = match t {
                    Scalar::Bool => self.un(UnaryOperator::LogicalNot, hs[0]),
                    Scalar::F32 => return Err(bad("operand must be bool, i32 or u32")),
                    _ => self.un(UnaryOperator::BitwiseNot, hs[0]),
                };
                (h, t)
            }
            P::Shl | P::Shr => {
                if !t.is_int() || ts[1] != Scalar::U32 {
                    return Err(bad("operands must be an integer and a u32 amount"));
                }
                let mask = self.u32c(31);
                let amount = self.bin(B::And, hs[1], mask);
                let bop = if op == P::Shl {
                    B::ShiftLeft
                } else {
                    B::ShiftRight
                };
                (self.bin(bop, hs[0], amount), t)
            }
            P::Select => {
                if t != Scalar::Bool || ts[1] != ts[2] {
                    return Err(bad("operands must be a bool and two scalars of one type"));
                }
                (self.select(hs[0], hs[1], hs[2]), ts[1])
            }
        };
        Ok(Value::Scalar(h, out))
    }

    /// Integer `/` or `%` with WGSL's rule made explicit: a zero divisor (and `i32::MIN / -1`) divides by
    /// one instead, which gives `x / 0 = x`, `x % 0 = 0`, `MIN / -1 = MIN`, `MIN % -1 = 0`.
    fn int_div(&mut self, op: B, a: H, b: H, t: Scalar) -> H {
        let zero = self.literal(Literal::zero(t));
        let one = self.literal(if t == Scalar::I32 {
            Literal::I32(1)
        } else {
            Literal::U32(1)
        });
        let mut unsafe_b = self.bin(B::Equal, b, zero);
        if t == Scalar::I32 {
            let min = self.literal(Literal::I32(i32::MIN));
            let minus_one = self.literal(Literal::I32(-1));
            let a_min = self.bin(B::Equal, a, min);
            let b_m1 = self.bin(B::Equal, b, minus_one);
            let overflow = self.bin(B::And, a_min, b_m1);
            unsafe_b = self.bin(B::InclusiveOr, unsafe_b, overflow);
        }
        let divisor = self.select(unsafe_b, one, b);
        self.bin(op, a, divisor)
    }

    fn float_bits(&mut self, a: H, op: B, mask: u32) -> H {
        let bits = self.as_(a, Scalar::U32, false);
        let m = self.u32c(mask);
        let r = self.bin(op, bits, m);
        self.as_(r, Scalar::F32, false)
    }

    /// `cast<to>(h)` with docs/ir.md's rules; float to int saturates and maps NaN to 0 explicitly.
    fn cast(&mut self, h: H, from: Scalar, to: Scalar) -> H {
        use Scalar::*;
        match (from, to) {
            _ if from == to => h,
            (Bool, _) => {
                let one = self.literal(match to {
                    I32 => Literal::I32(1),
                    U32 => Literal::U32(1),
                    _ => Literal::f32(1.0),
                });
                let zero = self.literal(Literal::zero(to));
                self.select(h, one, zero)
            }
            (_, Bool) => {
                let zero = self.literal(Literal::zero(from));
                let eq = self.bin(B::Equal, h, zero);
                self.un(UnaryOperator::LogicalNot, eq)
            }
            (F32, I32 | U32) => {
                // In range: -2^31 <= f < 2^31 (i32) or -1 < f < 2^32 (u32); false for NaN.
                let (lo, lo_op, hi, min, max) = if to == I32 {
                    (
                        -2147483648.0f32,
                        B::GreaterEqual,
                        2147483648.0f32,
                        Literal::I32(i32::MIN),
                        Literal::I32(i32::MAX),
                    )
                } else {
                    (
                        -1.0,
                        B::Greater,
                        4294967296.0,
                        Literal::U32(0),
                        Literal::U32(u32::MAX),
                    )
                };
                let lo_h = self.literal(Literal::f32(lo));
                let hi_h = self.literal(Literal::f32(hi));
                let above_lo = self.bin(lo_op, h, lo_h);
                let below_hi = self.bin(B::Less, h, hi_h);
                let in_range = self.bin(B::LogicalAnd, above_lo, below_hi);
                let fzero = self.literal(Literal::f32(0.0));
                let safe = self.select(in_range, h, fzero);
                let converted = self.as_(safe, to, true);
                let zero = self.literal(Literal::zero(to));
                let (min_h, max_h) = (self.literal(min), self.literal(max));
                let neg = self.bin(B::Less, h, fzero);
                let pos = self.bin(B::Greater, h, fzero);
                let low = self.select(neg, min_h, zero);
                let saturated = self.select(pos, max_h, low);
                self.select(in_range, converted, saturated)
            }
            _ => self.as_(h, to, true),
        }
    }
}

/// `v` reached again (through a variable or the memo): it no longer owns its arrays.
fn disown(v: Value) -> Value {
    match v {
        Value::Array { var, elem, len, .. } => Value::Array {
            var,
            elem,
            len,
            owned: false,
        },
        Value::Tuple(vs) => Value::Tuple(vs.into_iter().map(disown).collect()),
        other => other,
    }
}

fn ill(span: Span, what: &'static str, why: impl Into<String>) -> WgslError {
    WgslError::IllTyped {
        what,
        why: why.into(),
        span,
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

/// Whether a `vec<T, len>` is a WGSL vector (else an array: WGSL has no one-element vector).
fn is_small(len: u32) -> bool {
    (2..=4).contains(&len)
}

fn vector_size(len: u32) -> VectorSize {
    match len {
        2 => VectorSize::Bi,
        3 => VectorSize::Tri,
        _ => VectorSize::Quad,
    }
}

fn vec_shape(v: &Value) -> Option<(Scalar, u32)> {
    match *v {
        Value::Small { elem, len, .. } | Value::Array { elem, len, .. } => Some((elem, len)),
        _ => None,
    }
}
