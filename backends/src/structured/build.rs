//! Lowered IR -> structured form: one walk over the kernel's expression DAG in evaluation order.
//!
//! The walk is demand driven from the kernel's body and memoised per node (the IR is a DAG). A memo entry
//! is valid in two respects:
//! - where: entries are scoped, and what is defined inside an `if` arm or a loop is forgotten when the
//!   block closes, since a value is visible only in the block that defines it and the blocks nested there;
//! - under which bindings: a shared node may sit under several binders of one variable (as `add-loop-fuel`
//!   makes them: the condition of a loop is evaluated once under the init's `let s` and again under the
//!   body's), so each entry records the innermost binding frame it read, and is reused only while that
//!   frame, and so every frame below it, is still the same. A variable may be bound again inside its own
//!   scope (the verifier allows it): the inner binding shadows the outer one.
//!
//! The kernel is verified here (stage `Lowered`), so the walk trusts the types; what it still checks is
//! what the verifier cannot: that memory tokens are used in an order the emitted statements can keep, and
//! constant indices under the `unchecked` policy.

use super::{
    BinOp, Block, Function, Inst, Local, LocalId, Stmt, Ty, UnOp, ValidateError, ValueDef, ValueId,
};
use crate::layout::{PARAMS_HEADER_WORDS, SCRATCH_BASE_WORD};
use lalo_ir::linearity::Linearity;
use lalo_ir::types::VecStorage;
use lalo_ir::verify::{verify_kernel, KernelInfo, Stage, VerifyError, VerifyOptions};
use lalo_ir::{
    Axis, BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Span, Type, VarId,
};
use std::collections::{HashMap, HashSet};

/// Why a kernel has no structured form.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BuildError {
    /// The verifier rejects the kernel (at stage `Lowered`): a type mismatch, an unbound variable, ...
    #[error("{}", crate::verify_message(errors))]
    Verify {
        /// The verifier's errors, in source order; never empty.
        errors: Vec<VerifyError>,
    },
    /// A well-typed construct that cannot be put in statement order.
    #[error("{span}: {what}: {why}")]
    Unsupported {
        /// The construct.
        what: &'static str,
        /// Why not.
        why: String,
        /// Where.
        span: Span,
    },
    /// A constant vector index out of range under the `unchecked` policy, which promises none.
    #[error("{span}: {what} at constant index {index} is out of range for vec<_, {len}> under the unchecked bounds policy")]
    ConstIndexOutOfRange {
        /// `vec_index` or `vec_write`.
        what: &'static str,
        /// The index.
        index: u32,
        /// The vector's length.
        len: u32,
        /// Where.
        span: Span,
    },
    /// The form built breaks an invariant its printers rely on (a bug of the builder, reported rather than
    /// printed; checked in debug builds and on `--verify-each`).
    #[error("kernel `{kernel}`: the structured form is invalid: {error}")]
    Invalid {
        /// The kernel.
        kernel: String,
        /// The broken invariant.
        error: ValidateError,
    },
}

/// Verifies `k` and builds its structured form under `bounds`.
pub fn build(k: &Kernel, bounds: BoundsPolicy) -> Result<Function, BuildError> {
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Lowered,
        },
    )
    .map_err(|errors| BuildError::Verify { errors })?;
    let lin = Linearity::analyze(k, &info);
    build_with(k, &info, &lin, bounds)
}

/// Builds the structured form of `k` from analyses already computed: `info` from verifying `k` at stage
/// `Lowered`, and `lin` its linearity.
pub fn build_with(
    k: &Kernel,
    info: &KernelInfo,
    lin: &Linearity,
    bounds: BoundsPolicy,
) -> Result<Function, BuildError> {
    let mut cx = Cx::new(k, info, lin, bounds);
    cx.entry()?;
    let body = cx.blocks.pop().unwrap_or_default();
    let f = Function {
        name: k.name.clone(),
        values: cx.values,
        locals: cx.locals,
        body,
    };
    if cfg!(debug_assertions) {
        checked(&f, bounds)?;
    }
    Ok(f)
}

/// Validates `f`, built from a kernel under `bounds`, as a [`BuildError`].
fn checked(f: &Function, bounds: BoundsPolicy) -> Result<(), BuildError> {
    super::validate(f, bounds).map_err(|error| BuildError::Invalid {
        kernel: f.name.clone(),
        error,
    })
}

/// An IR value in structured terms: tuples are flattened into trees.
#[derive(Clone, Debug)]
enum Val {
    /// A scalar.
    Scalar(ValueId),
    /// A `vec<T, 1>`: its one element.
    One(ValueId),
    /// A `vec<T, 2..=4>`: a register vector.
    Vector(ValueId),
    /// A `vec<T, 5..>` held in an array local.
    Array {
        local: LocalId,
        /// Whether the node that made this value made or updated `local` itself, so that nothing but this
        /// value can still need what `local` held before: an `if` or a `while` may then keep its result in
        /// `local` instead of a copy. Cleared when the value is reached again through a variable or the memo.
        owned: bool,
    },
    Tuple(Vec<Val>),
    /// The memory token: no data, only an identity, to check that effects can be emitted in dependency
    /// order (no load or store on a token that a store has already consumed).
    Token(u32),
}

/// Locals that hold a value of some shape across blocks.
#[derive(Clone, Debug)]
enum Slot {
    Scalar(LocalId),
    One(LocalId),
    Vector(LocalId),
    /// `owned`: whether the value read back owns the local (see [`Val::Array`]).
    Array(LocalId, bool),
    Tuple(Vec<Slot>),
    Token,
}

/// What the builder knows of a token: effects are emitted in evaluation order, which is token order as long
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
    value: Val,
    reads: usize,
    frame: u64,
}

struct Cx<'k> {
    k: &'k Kernel,
    info: &'k KernelInfo,
    /// Which `vec_write`s may update their vector in place.
    lin: &'k Linearity,
    bounds: BoundsPolicy,
    values: Vec<ValueDef>,
    locals: Vec<Local>,
    consts: HashMap<Literal, ValueId>,
    /// Blocks being built, innermost last.
    blocks: Vec<Block>,
    memo: Vec<Option<Memo>>,
    /// Nodes memoised, in order, each with the entry it replaced, for restoring it when its scope closes.
    memo_log: Vec<(ExprId, Option<Memo>)>,
    /// Where each open memo scope starts in `memo_log`.
    scopes: Vec<usize>,
    /// The value of each bound variable and the depth of its frame in `frames`.
    env: Vec<Option<(Val, usize)>>,
    /// The identities of the live binding frames, outermost first (see [`Memo`]).
    frames: Vec<u64>,
    next_frame: u64,
    /// How many frames (counted from the outermost) the node being evaluated has read so far.
    reads: usize,
    /// Operand slots that refer to each node, among nodes reachable from the body.
    uses: Vec<u32>,
    /// Every token made so far (see [`TokenState`]), and an undo log of consumptions for the arms of an `if`.
    tokens: Vec<TokenState>,
    consumed_log: Vec<u32>,
    /// Loop nesting depth of the code being built.
    depth: u32,
    coord: [ValueId; 2],
    size: [ValueId; 2],
    /// The dispatch's first scratch word, when the kernel has a scratch buffer.
    scratch_base: Option<ValueId>,
}

impl<'k> Cx<'k> {
    fn new(k: &'k Kernel, info: &'k KernelInfo, lin: &'k Linearity, bounds: BoundsPolicy) -> Self {
        let n = k.exprs.len();
        Cx {
            k,
            info,
            lin,
            bounds,
            values: Vec::new(),
            locals: Vec::new(),
            consts: HashMap::new(),
            blocks: vec![Block::new()],
            memo: vec![None; n],
            memo_log: Vec::new(),
            scopes: Vec::new(),
            env: vec![None; k.vars.len()],
            frames: Vec::new(),
            next_frame: 0,
            reads: 0,
            uses: k.use_counts(),
            tokens: Vec::new(),
            consumed_log: Vec::new(),
            depth: 0,
            coord: [ValueId(0); 2],
            size: [ValueId(0); 2],
            scratch_base: None,
        }
    }

    // ---- values, locals and blocks ---------------------------------------------------------------------

    /// Defines a value computed by `inst` at this point of the current block.
    fn def(&mut self, inst: Inst, ty: Ty) -> ValueId {
        let v = ValueId(self.values.len() as u32);
        self.values.push(ValueDef {
            inst,
            ty,
            name: None,
        });
        self.block().push(Stmt::Def(v));
        v
    }

    fn scalar_def(&mut self, inst: Inst, s: Scalar) -> ValueId {
        self.def(inst, Ty::Scalar(s))
    }

    fn konst(&mut self, l: Literal) -> ValueId {
        if let Some(&v) = self.consts.get(&l) {
            return v;
        }
        let v = ValueId(self.values.len() as u32);
        self.values.push(ValueDef {
            inst: Inst::Const(l),
            ty: Ty::Scalar(l.scalar()),
            name: None,
        });
        self.consts.insert(l, v);
        v
    }

    fn u32c(&mut self, x: u32) -> ValueId {
        self.konst(Literal::U32(x))
    }

    fn zero(&mut self, s: Scalar) -> ValueId {
        self.konst(Literal::zero(s))
    }

    fn one(&mut self, s: Scalar) -> ValueId {
        self.konst(match s {
            Scalar::Bool => Literal::Bool(true),
            Scalar::I32 => Literal::I32(1),
            Scalar::U32 => Literal::U32(1),
            Scalar::F32 => Literal::f32(1.0),
        })
    }

    fn const_of(&self, v: ValueId) -> Option<Literal> {
        match self.values[v.index()].inst {
            Inst::Const(l) => Some(l),
            _ => None,
        }
    }

    fn ty(&self, v: ValueId) -> Ty {
        self.values[v.index()].ty
    }

    fn scalar_ty(&self, v: ValueId) -> Scalar {
        self.ty(v).elem()
    }

    fn bin(&mut self, op: BinOp, a: ValueId, b: ValueId) -> ValueId {
        let ty = match op {
            BinOp::Eq | BinOp::Ne | BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
                Ty::Scalar(Scalar::Bool)
            }
            _ => self.ty(a),
        };
        self.def(Inst::Bin(op, a, b), ty)
    }

    fn un(&mut self, op: UnOp, a: ValueId) -> ValueId {
        let ty = self.ty(a);
        self.def(Inst::Un(op, a), ty)
    }

    fn select(&mut self, c: ValueId, a: ValueId, b: ValueId) -> ValueId {
        let ty = self.ty(a);
        self.def(Inst::Select(c, a, b), ty)
    }

    fn local(&mut self, ty: Ty, name: &str) -> LocalId {
        let l = LocalId(self.locals.len() as u32);
        self.locals.push(Local {
            ty,
            name: name.to_string(),
        });
        l
    }

    fn array_shape(&self, l: LocalId) -> (Scalar, u32) {
        match self.locals[l.index()].ty {
            Ty::Array(s, n) => (s, n),
            t => (t.elem(), 1),
        }
    }

    fn block(&mut self) -> &mut Block {
        self.blocks
            .last_mut()
            .expect("the function's block is always open")
    }

    fn stmt(&mut self, s: Stmt) {
        self.block().push(s);
    }

    fn open(&mut self) {
        self.blocks.push(Block::new());
        self.scopes.push(self.memo_log.len());
    }

    fn close(&mut self) -> Block {
        let mark = self.scopes.pop().unwrap_or(0);
        // In reverse, so that a node memoised twice in the scope gets back the entry from before it.
        for (e, before) in self.memo_log.drain(mark..).rev() {
            self.memo[e.index()] = before;
        }
        self.blocks.pop().unwrap_or_default()
    }

    fn unsupported(&self, e: ExprId, why: impl Into<String>) -> BuildError {
        BuildError::Unsupported {
            what: self.k.expr(e).kind_name(),
            why: why.into(),
            span: self.k.span(e),
        }
    }

    // ---- the entry point -------------------------------------------------------------------------------

    fn entry(&mut self) -> Result<(), BuildError> {
        let u = Scalar::U32;
        let width = self.scalar_def(Inst::Uniform(0), u);
        let height = self.scalar_def(Inst::Uniform(1), u);
        let mut coord = [width; 2];
        for (i, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
            let raw = self.scalar_def(Inst::InvocationId(axis), u);
            let offset = self.scalar_def(Inst::Uniform(2 + i as u32), u);
            coord[i] = self.bin(BinOp::Add, raw, offset);
        }
        let out_x = self.bin(BinOp::Ge, coord[0], width);
        let out_y = self.bin(BinOp::Ge, coord[1], height);
        let outside = self.bin(BinOp::Or, out_x, out_y);
        self.stmt(Stmt::If {
            cond: outside,
            then: vec![Stmt::Return],
            els: Block::new(),
        });
        self.coord = coord;
        self.size = [width, height];
        if self.k.scratch.is_some() {
            let base = self.scalar_def(Inst::Uniform(SCRATCH_BASE_WORD), u);
            self.values[base.index()].name = Some("scratch_base".into());
            self.scratch_base = Some(base);
        }
        let index = if self.k.grid.dims == 2 {
            let row = self.bin(BinOp::Mul, coord[1], width);
            self.bin(BinOp::Add, row, coord[0])
        } else {
            coord[0]
        };
        let value = self.eval(self.k.body)?;
        let leaves = match value {
            Val::Tuple(vs) if self.k.outputs.len() != 1 => vs,
            v => vec![v],
        };
        for (i, leaf) in leaves.into_iter().enumerate() {
            let Val::Scalar(v) = leaf else {
                unreachable!("the verifier types the body as the outputs' scalars")
            };
            self.stmt(Stmt::Output {
                output: i as u32,
                index,
                value: v,
            });
        }
        Ok(())
    }

    // ---- the walk --------------------------------------------------------------------------------------

    fn eval(&mut self, e: ExprId) -> Result<Val, BuildError> {
        if let Some(m) = self.memo[e.index()].as_ref() {
            if m.reads == 0 || self.frames.get(m.reads - 1) == Some(&m.frame) {
                self.reads = self.reads.max(m.reads);
                return Ok(disown(m.value.clone()));
            }
        }
        let start = self.frames.len();
        let outer = std::mem::replace(&mut self.reads, 0);
        let v = lalo_ir::stack::with_room(|| self.eval_node(e))?;
        // Frames above `start` were bound inside `e` and are gone now. What `e` read below them is only
        // known as a maximum, so a read of an inner frame counts as a read of every outer one.
        let reads = self.reads.min(start);
        self.reads = outer.max(reads);
        // A shared node's value comes back from the memo, holding the same locals.
        let v = if self.uses[e.index()] > 1 {
            disown(v)
        } else {
            v
        };
        let entry = Memo {
            value: v.clone(),
            reads,
            frame: reads.checked_sub(1).map_or(0, |d| self.frames[d]),
        };
        let before = self.memo[e.index()].replace(entry);
        self.memo_log.push((e, before));
        Ok(v)
    }

    fn scalar(&mut self, e: ExprId) -> Result<ValueId, BuildError> {
        match self.eval(e)? {
            Val::Scalar(v) => Ok(v),
            _ => unreachable!("the verifier types this operand as a scalar"),
        }
    }

    fn eval_node(&mut self, e: ExprId) -> Result<Val, BuildError> {
        let k = self.k;
        Ok(match k.expr(e) {
            Expr::Const(l) => Val::Scalar(self.konst(*l)),
            Expr::Var(v) => {
                let (val, depth) = self.env[v.index()]
                    .clone()
                    .expect("the verifier checks that every variable is bound");
                self.reads = self.reads.max(depth);
                disown(val)
            }
            Expr::Let { var, value, body } => {
                let val = self.eval(*value)?;
                self.name_values(&val, k.var_name(*var));
                self.with_binding(*var, val, |cx| cx.eval(*body))?
            }
            Expr::Tuple(xs) => {
                Val::Tuple(xs.iter().map(|x| self.eval(*x)).collect::<Result<_, _>>()?)
            }
            Expr::Proj { tuple, index } => match self.eval(*tuple)? {
                Val::Tuple(mut vs) => vs.swap_remove(*index as usize),
                _ => unreachable!("the verifier types a projection's operand as a tuple"),
            },
            Expr::Prim { op, args } => {
                let xs = args
                    .iter()
                    .map(|a| self.scalar(*a))
                    .collect::<Result<Vec<_>, _>>()?;
                Val::Scalar(self.prim(*op, &xs))
            }
            Expr::Cast { to, arg } => {
                let x = self.scalar(*arg)?;
                Val::Scalar(self.cast(x, *to))
            }
            Expr::Bitcast { to, arg } => {
                let x = self.scalar(*arg)?;
                Val::Scalar(if self.scalar_ty(x) == *to {
                    x
                } else {
                    self.scalar_def(Inst::Bitcast(*to, x), *to)
                })
            }
            Expr::Cond { cond, then, els } => self.cond(*cond, *then, *els)?,
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.while_(*state, *init, *cond, *body)?,
            Expr::Load { buffer, index } => {
                let elem = k.inputs[*buffer as usize].elem;
                let i = self.scalar(*index)?;
                let len = self.scalar_def(Inst::InputLen(*buffer), Scalar::U32);
                let one = self.u32c(1);
                let last = self.bin(BinOp::Sub, len, one);
                let clamped = self.scalar_def(Inst::UMin(i, last), Scalar::U32);
                let loaded = self.scalar_def(Inst::InputLoad(*buffer, clamped), elem);
                let in_range = self.bin(BinOp::Lt, i, len);
                let zero = self.zero(elem);
                Val::Scalar(self.select(in_range, loaded, zero))
            }
            Expr::Param(i) => {
                let ty = k.params[*i as usize].ty;
                let word = PARAMS_HEADER_WORDS + i;
                Val::Scalar(if ty == Scalar::Bool {
                    let w = self.scalar_def(Inst::Uniform(word), Scalar::U32);
                    let zero = self.u32c(0);
                    self.bin(BinOp::Ne, w, zero)
                } else {
                    self.scalar_def(Inst::Uniform(word), ty)
                })
            }
            // A 1D grid's y is 0 of 1 at run time; it stays a run-time value, so that it is never a
            // constant index that `unchecked` would have to reject.
            Expr::GlobalId(axis) => Val::Scalar(self.coord[axis_index(*axis)]),
            Expr::GridSize(axis) => Val::Scalar(self.size[axis_index(*axis)]),
            Expr::VecFill { len, value } => {
                let x = self.scalar(*value)?;
                let elem = self.scalar_ty(x);
                let n = *len;
                match VecStorage::of(n) {
                    VecStorage::Element => Val::One(x),
                    VecStorage::Register => {
                        Val::Vector(self.def(Inst::Splat(n, x), Ty::Vector(elem, n)))
                    }
                    VecStorage::Array => {
                        let local = self.local(Ty::Array(elem, n), "vec");
                        self.stmt(Stmt::Fill(local, x));
                        Val::Array { local, owned: true }
                    }
                }
            }
            Expr::VecIndex { vec, index } => self.vec_index(e, *vec, *index)?,
            Expr::VecWrite { vec, index, value } => self.vec_write(e, *vec, *index, *value)?,
            Expr::TokenStart => self.fresh_token(),
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => {
                let t = self.token_operand(*token)?;
                self.take_token(t, e, false)?;
                let at = self.scratch_index(e, *offset)?;
                let word = self.scalar_def(Inst::ScratchLoad(at), Scalar::U32);
                Val::Scalar(match elem {
                    Scalar::U32 => word,
                    Scalar::Bool => {
                        let zero = self.u32c(0);
                        self.bin(BinOp::Ne, word, zero)
                    }
                    s => self.scalar_def(Inst::Bitcast(*s, word), *s),
                })
            }
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => {
                let t = self.token_operand(*token)?;
                let at = self.scratch_index(e, *offset)?;
                let x = self.scalar(*value)?;
                // The operands may still read through the token; the store consumes it after them.
                self.take_token(t, e, true)?;
                let word = match self.scalar_ty(x) {
                    Scalar::U32 => x,
                    Scalar::Bool => {
                        let (one, zero) = (self.u32c(1), self.u32c(0));
                        self.select(x, one, zero)
                    }
                    _ => self.scalar_def(Inst::Bitcast(Scalar::U32, x), Scalar::U32),
                };
                self.stmt(Stmt::ScratchStore(at, word));
                self.fresh_token()
            }
        })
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
        val: Val,
        f: impl FnOnce(&mut Self) -> Result<T, BuildError>,
    ) -> Result<T, BuildError> {
        let i = var.index();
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

    /// Gives the let-bound value `v` the IR's name in the output.
    fn name_values(&mut self, v: &Val, name: &str) {
        if let Val::Scalar(x) | Val::One(x) | Val::Vector(x) = *v {
            let def = &mut self.values[x.index()];
            if def.name.is_none() && !matches!(def.inst, Inst::Const(_)) {
                def.name = Some(name.to_string());
            }
        }
    }

    // ---- memory tokens ---------------------------------------------------------------------------------

    fn fresh_token(&mut self) -> Val {
        self.tokens.push(TokenState {
            consumed: false,
            depth: self.depth,
        });
        Val::Token(self.tokens.len() as u32 - 1)
    }

    fn token_operand(&mut self, e: ExprId) -> Result<u32, BuildError> {
        match self.eval(e)? {
            Val::Token(t) => Ok(t),
            _ => unreachable!("the verifier types a scratch access's first operand as a token"),
        }
    }

    /// Checks that token `t` may be used by node `at`, and consumes it if `consume`.
    fn take_token(&mut self, t: u32, at: ExprId, consume: bool) -> Result<(), BuildError> {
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
        Err(self.unsupported(at, why))
    }

    /// Consumes every token in `v`, which moves into the state of a loop or the result of an `if` at `e`.
    fn move_tokens(&mut self, e: ExprId, v: &Val) -> Result<(), BuildError> {
        match v {
            Val::Token(t) => self.take_token(*t, e, true),
            Val::Tuple(vs) => vs.iter().try_for_each(|v| self.move_tokens(e, v)),
            _ => Ok(()),
        }
    }

    /// The scratch word of absolute offset `offset`, relative to this dispatch's binding.
    fn scratch_index(&mut self, at: ExprId, offset: ExprId) -> Result<ValueId, BuildError> {
        let Some(base) = self.scratch_base else {
            return Err(self.unsupported(at, "the kernel declares no scratch buffer"));
        };
        let off = self.scalar(offset)?;
        Ok(self.bin(BinOp::Sub, off, base))
    }

    // ---- control flow ----------------------------------------------------------------------------------

    fn cond(&mut self, cond: ExprId, then: ExprId, els: ExprId) -> Result<Val, BuildError> {
        let c = self.scalar(cond)?;
        // The arms are separate paths: what the then arm consumes, the else arm may still use.
        let mark = self.consumed_log.len();
        self.open();
        let t = self.eval(then)?;
        self.move_tokens(then, &t)?;
        let then_consumed = self.consumed_log.split_off(mark);
        for &tok in &then_consumed {
            self.tokens[tok as usize].consumed = false;
        }
        // The then arm's stores wait until the else arm has shown which locals the result can live in.
        let then_block = self.close();
        self.open();
        let f = self.eval(els)?;
        self.move_tokens(els, &f)?;
        // After the `if`, a token is consumed if either arm consumed it.
        for tok in then_consumed {
            self.tokens[tok as usize].consumed = true;
            self.consumed_log.push(tok);
        }
        let slots = self.join_slots(&t, &f, &mut HashSet::new());
        self.store_slots(&slots, &f);
        let els_block = self.close();
        self.blocks.push(then_block);
        self.store_slots(&slots, &t);
        let then_block = self.blocks.pop().unwrap_or_default();
        self.stmt(Stmt::If {
            cond: c,
            then: then_block,
            els: els_block,
        });
        Ok(self.read_slots(&slots))
    }

    fn while_(
        &mut self,
        state: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
    ) -> Result<Val, BuildError> {
        let v0 = self.eval(init)?;
        let name = self.k.var_name(state).to_string();
        // An array the init owns holds the state itself: the loop starts without a copy.
        let slots = self.slots_for(&v0, &name, &mut HashSet::new());
        self.store_slots(&slots, &v0);
        self.move_tokens(init, &v0)?;
        self.depth += 1;
        self.open();
        let s = self.read_slots(&slots);
        let r = self.with_binding(state, s, |cx| {
            let c = cx.scalar(cond)?;
            cx.open();
            let next = cx.eval(body);
            let next = next.and_then(|next| {
                cx.move_tokens(body, &next)?;
                cx.store_slots(&slots, &next);
                Ok(())
            });
            let body = cx.close();
            next.map(|()| (c, body))
        });
        let header = self.close();
        self.depth -= 1;
        let (c, body) = r?;
        self.stmt(Stmt::While {
            header,
            cond: c,
            body,
        });
        Ok(self.read_slots(&slots))
    }

    /// Locals able to hold values shaped like `v`. An array that `v` owns is its own slot (each local at
    /// most once, tracked in `claimed`), so storing `v` copies nothing.
    fn slots_for(&mut self, v: &Val, name: &str, claimed: &mut HashSet<LocalId>) -> Slot {
        match v {
            Val::Scalar(x) => Slot::Scalar(self.local(self.ty(*x), name)),
            Val::One(x) => Slot::One(self.local(self.ty(*x), name)),
            Val::Vector(x) => Slot::Vector(self.local(self.ty(*x), name)),
            Val::Array { local, owned } => {
                let local = if *owned && claimed.insert(*local) {
                    *local
                } else {
                    let (elem, len) = self.array_shape(*local);
                    self.local(Ty::Array(elem, len), name)
                };
                Slot::Array(local, true)
            }
            Val::Tuple(vs) => Slot::Tuple(
                vs.iter()
                    .map(|v| self.slots_for(v, name, claimed))
                    .collect(),
            ),
            Val::Token(_) => Slot::Token,
        }
    }

    /// Slots for the result of an `if` whose arms yield `t` and `f`. An array both arms keep in one local
    /// stays there; otherwise an array that one arm owns becomes the slot, and only the other arm stores into
    /// it: what that local held before the `if` is not needed once the owning arm has run, and in the other
    /// arm it is overwritten only at the arm's end.
    fn join_slots(&mut self, t: &Val, f: &Val, claimed: &mut HashSet<LocalId>) -> Slot {
        match (t, f) {
            (Val::Tuple(ts), Val::Tuple(fs)) => Slot::Tuple(
                ts.iter()
                    .zip(fs)
                    .map(|(t, f)| self.join_slots(t, f, claimed))
                    .collect(),
            ),
            (
                Val::Array {
                    local: a,
                    owned: ta,
                },
                Val::Array {
                    local: b,
                    owned: fb,
                },
            ) => {
                let (local, owned) = if a == b && claimed.insert(*a) {
                    (*a, *ta || *fb)
                } else if *ta && claimed.insert(*a) {
                    (*a, true)
                } else if *fb && claimed.insert(*b) {
                    (*b, true)
                } else {
                    let (elem, len) = self.array_shape(*a);
                    (self.local(Ty::Array(elem, len), "branch"), true)
                };
                Slot::Array(local, owned)
            }
            _ => self.slots_for(t, "branch", &mut HashSet::new()),
        }
    }

    /// Stores `v` into `slots`. Every array is loaded before the first store, so a store cannot change a
    /// value that a later store of the same group reads (as in a swap of two state components).
    fn store_slots(&mut self, slots: &Slot, v: &Val) {
        let mut pairs = Vec::new();
        self.pair_slots(slots, v, &mut pairs);
        for (local, x) in pairs {
            self.stmt(Stmt::Store(local, x));
        }
    }

    fn pair_slots(&mut self, slots: &Slot, v: &Val, out: &mut Vec<(LocalId, ValueId)>) {
        match (slots, v) {
            (Slot::Scalar(l), Val::Scalar(x))
            | (Slot::One(l), Val::One(x))
            | (Slot::Vector(l), Val::Vector(x)) => out.push((*l, *x)),
            (Slot::Array(l, _), Val::Array { local: src, .. }) => {
                if l != src {
                    let (elem, len) = self.array_shape(*src);
                    let whole = self.def(Inst::Load(*src), Ty::Array(elem, len));
                    out.push((*l, whole));
                }
            }
            (Slot::Tuple(ss), Val::Tuple(vs)) => {
                for (s, v) in ss.iter().zip(vs) {
                    self.pair_slots(s, v, out);
                }
            }
            (Slot::Token, Val::Token(_)) => {}
            _ => {
                unreachable!("the verifier gives both arms of an `if` and a loop's state one type")
            }
        }
    }

    fn read_slots(&mut self, slots: &Slot) -> Val {
        match slots {
            Slot::Scalar(l) => Val::Scalar(self.load(*l)),
            Slot::One(l) => Val::One(self.load(*l)),
            Slot::Vector(l) => Val::Vector(self.load(*l)),
            Slot::Array(l, owned) => Val::Array {
                local: *l,
                owned: *owned,
            },
            Slot::Tuple(ss) => Val::Tuple(ss.iter().map(|s| self.read_slots(s)).collect()),
            Slot::Token => self.fresh_token(),
        }
    }

    fn load(&mut self, l: LocalId) -> ValueId {
        let ty = self.locals[l.index()].ty;
        self.def(Inst::Load(l), ty)
    }

    // ---- vectors ---------------------------------------------------------------------------------------

    fn vec_shape(&self, vec: ExprId) -> (Scalar, u32) {
        match self.info.ty(vec) {
            Type::Vec { elem, len } => (*elem, *len),
            _ => unreachable!("the verifier types a vector access's operand as a vec"),
        }
    }

    /// The index an access of a `len`-element vector uses after the bounds policy, and the in-range test
    /// it must be guarded by (`read-zero-skip-write`); `None` when the access is statically out of range
    /// under `read-zero-skip-write`.
    fn bounded_index(
        &mut self,
        e: ExprId,
        index: ExprId,
        len: u32,
    ) -> Result<Option<(ValueId, Option<ValueId>)>, BuildError> {
        let i = self.scalar(index)?;
        if let Some(Literal::U32(c)) = self.const_of(i) {
            return match (c < len, self.bounds) {
                (true, _) => Ok(Some((i, None))),
                (false, BoundsPolicy::Restrict) => Ok(Some((self.u32c(len - 1), None))),
                (false, BoundsPolicy::ReadZeroSkipWrite) => Ok(None),
                (false, BoundsPolicy::Unchecked) => Err(BuildError::ConstIndexOutOfRange {
                    what: self.k.expr(e).kind_name(),
                    index: c,
                    len,
                    span: self.k.span(e),
                }),
            };
        }
        Ok(Some(match self.bounds {
            BoundsPolicy::Unchecked => (i, None),
            // A one-element vector has one place to go, whatever the index.
            BoundsPolicy::Restrict if len == 1 => (self.u32c(0), None),
            BoundsPolicy::Restrict => {
                let last = self.u32c(len - 1);
                (self.scalar_def(Inst::UMin(i, last), Scalar::U32), None)
            }
            BoundsPolicy::ReadZeroSkipWrite => {
                let n = self.u32c(len);
                let ok = self.bin(BinOp::Lt, i, n);
                // The access itself is clamped too, so that it is in range whichever way the guard goes.
                let at = if len == 1 {
                    self.u32c(0)
                } else {
                    let last = self.u32c(len - 1);
                    self.scalar_def(Inst::UMin(i, last), Scalar::U32)
                };
                (at, Some(ok))
            }
        }))
    }

    fn vec_index(&mut self, e: ExprId, vec: ExprId, index: ExprId) -> Result<Val, BuildError> {
        let v = self.eval(vec)?;
        let (elem, len) = self.vec_shape(vec);
        let Some((at, guard)) = self.bounded_index(e, index, len)? else {
            return Ok(Val::Scalar(self.zero(elem)));
        };
        let x = match v {
            Val::One(x) => x,
            Val::Vector(x) => self.scalar_def(Inst::Extract(x, at), elem),
            Val::Array { local, .. } => self.scalar_def(Inst::LoadElem(local, at), elem),
            _ => unreachable!("a vec value is one of the three forms"),
        };
        Ok(Val::Scalar(match guard {
            Some(ok) => {
                let zero = self.zero(elem);
                self.select(ok, x, zero)
            }
            None => x,
        }))
    }

    fn vec_write(
        &mut self,
        e: ExprId,
        vec: ExprId,
        index: ExprId,
        value: ExprId,
    ) -> Result<Val, BuildError> {
        let v = self.eval(vec)?;
        let (elem, len) = self.vec_shape(vec);
        let bounded = self.bounded_index(e, index, len)?;
        let x = self.scalar(value)?;
        let Some((at, guard)) = bounded else {
            // Statically skipped: the same vector, which the operand may still need.
            return Ok(disown(v));
        };
        // A skipped write stores the element's old value back at the clamped index: no branch needed.
        Ok(match v {
            Val::One(old) => Val::One(match guard {
                Some(ok) => self.select(ok, x, old),
                None => x,
            }),
            Val::Vector(old) => {
                let x = match guard {
                    Some(ok) => {
                        let before = self.scalar_def(Inst::Extract(old, at), elem);
                        self.select(ok, x, before)
                    }
                    None => x,
                };
                Val::Vector(self.def(Inst::Insert(old, at, x), Ty::Vector(elem, len)))
            }
            Val::Array { local: src, .. } => {
                let local = if self.lin.is_in_place(e) {
                    src
                } else {
                    let copy = self.local(Ty::Array(elem, len), "vec");
                    let whole = self.def(Inst::Load(src), Ty::Array(elem, len));
                    self.stmt(Stmt::Store(copy, whole));
                    copy
                };
                let x = match guard {
                    Some(ok) => {
                        let before = self.scalar_def(Inst::LoadElem(local, at), elem);
                        self.select(ok, x, before)
                    }
                    None => x,
                };
                self.stmt(Stmt::StoreElem(local, at, x));
                // In place, the write consumed what the local held; otherwise it wrote a fresh copy.
                Val::Array { local, owned: true }
            }
            _ => unreachable!("a vec value is one of the three forms"),
        })
    }

    // ---- operations ------------------------------------------------------------------------------------

    fn prim(&mut self, op: PrimOp, a: &[ValueId]) -> ValueId {
        use PrimOp as P;
        let t = self.scalar_ty(a[0]);
        match op {
            P::Add => self.bin(BinOp::Add, a[0], a[1]),
            P::Sub => self.bin(BinOp::Sub, a[0], a[1]),
            P::Mul => self.bin(BinOp::Mul, a[0], a[1]),
            P::Div if t == Scalar::F32 => self.bin(BinOp::Div, a[0], a[1]),
            P::Div => {
                let d = self.safe_divisor(a[0], a[1]);
                self.bin(BinOp::Div, a[0], d)
            }
            P::Rem => {
                // Dividing by the safe divisor 1 gives remainder 0, as `x % 0` and `i32::MIN % -1` must.
                let d = self.safe_divisor(a[0], a[1]);
                self.bin(BinOp::Rem, a[0], d)
            }
            P::Neg => match t {
                Scalar::I32 => self.un(UnOp::Neg, a[0]),
                Scalar::U32 => {
                    let zero = self.u32c(0);
                    self.bin(BinOp::Sub, zero, a[0])
                }
                // Sign-bit arithmetic, so that NaN payloads and signs are exact.
                _ => self.float_bits(a[0], BinOp::Xor, 0x8000_0000),
            },
            P::Abs => match t {
                Scalar::I32 => {
                    let zero = self.zero(t);
                    let negative = self.bin(BinOp::Lt, a[0], zero);
                    let neg = self.un(UnOp::Neg, a[0]);
                    self.select(negative, neg, a[0])
                }
                Scalar::U32 => a[0],
                _ => self.float_bits(a[0], BinOp::And, 0x7fff_ffff),
            },
            P::Min => {
                let c = self.compare(P::Lt, a[0], a[1]);
                self.select(c, a[0], a[1])
            }
            P::Max => {
                let c = self.compare(P::Gt, a[0], a[1]);
                self.select(c, a[0], a[1])
            }
            P::Floor => self.scalar_def(Inst::Floor(a[0]), t),
            P::Sqrt => self.scalar_def(Inst::Sqrt(a[0]), t),
            P::Fma => self.scalar_def(Inst::Fma(a[0], a[1], a[2]), t),
            P::Eq | P::Ne | P::Lt | P::Le | P::Gt | P::Ge => self.compare(op, a[0], a[1]),
            P::And => self.bin(BinOp::And, a[0], a[1]),
            P::Or => self.bin(BinOp::Or, a[0], a[1]),
            P::Xor if t == Scalar::Bool => self.bin(BinOp::Ne, a[0], a[1]),
            P::Xor => self.bin(BinOp::Xor, a[0], a[1]),
            P::Not => self.un(UnOp::Not, a[0]),
            P::Shl | P::Shr => {
                let amount = match self.const_of(a[1]) {
                    Some(Literal::U32(c)) => self.u32c(c & 31),
                    _ => {
                        let mask = self.u32c(31);
                        self.bin(BinOp::And, a[1], mask)
                    }
                };
                let op = if op == P::Shl { BinOp::Shl } else { BinOp::Shr };
                self.bin(op, a[0], amount)
            }
            P::Select => self.select(a[0], a[1], a[2]),
        }
    }

    /// The divisor actually used: 1 where `y` is 0 (and, for `i32`, where `x / y` is `i32::MIN / -1`),
    /// which gives `x / 0 = x`, `x % 0 = 0`, `MIN / -1 = MIN` and `MIN % -1 = 0`.
    fn safe_divisor(&mut self, x: ValueId, y: ValueId) -> ValueId {
        let s = self.scalar_ty(y);
        if let Some(Literal::U32(1..) | Literal::I32(i32::MIN..=-2 | 1..)) = self.const_of(y) {
            return y;
        }
        let (zero, one) = (self.zero(s), self.one(s));
        let mut bad = self.bin(BinOp::Eq, y, zero);
        if s == Scalar::I32 {
            let min = self.konst(Literal::I32(i32::MIN));
            let minus_one = self.konst(Literal::I32(-1));
            let is_min = self.bin(BinOp::Eq, x, min);
            let is_m1 = self.bin(BinOp::Eq, y, minus_one);
            let overflow = self.bin(BinOp::And, is_min, is_m1);
            bad = self.bin(BinOp::Or, bad, overflow);
        }
        self.select(bad, one, y)
    }

    fn compare(&mut self, op: PrimOp, x: ValueId, y: ValueId) -> ValueId {
        use PrimOp as P;
        let s = self.scalar_ty(x);
        let (x, y) = if s == Scalar::Bool && !matches!(op, P::Eq | P::Ne) {
            // false < true: compare as 0 and 1 (no target orders bools).
            (self.cast(x, Scalar::U32), self.cast(y, Scalar::U32))
        } else {
            (x, y)
        };
        let op = match op {
            P::Eq => BinOp::Eq,
            // `ne` is `not(eq)`: true on NaN.
            P::Ne if s == Scalar::F32 => {
                let eq = self.bin(BinOp::Eq, x, y);
                return self.un(UnOp::Not, eq);
            }
            P::Ne => BinOp::Ne,
            P::Lt => BinOp::Lt,
            P::Le => BinOp::Le,
            P::Gt => BinOp::Gt,
            _ => BinOp::Ge,
        };
        self.bin(op, x, y)
    }

    fn float_bits(&mut self, x: ValueId, op: BinOp, mask: u32) -> ValueId {
        let bits = self.scalar_def(Inst::Bitcast(Scalar::U32, x), Scalar::U32);
        let m = self.u32c(mask);
        let r = self.bin(op, bits, m);
        self.scalar_def(Inst::Bitcast(Scalar::F32, r), Scalar::F32)
    }

    /// `cast<to>(x)` with docs/ir.md's rules: integers wrap, float to int saturates and maps NaN to 0.
    fn cast(&mut self, x: ValueId, to: Scalar) -> ValueId {
        use Scalar::*;
        let from = self.scalar_ty(x);
        match (from, to) {
            _ if from == to => x,
            (I32, U32) | (U32, I32) => self.scalar_def(Inst::Bitcast(to, x), to),
            (Bool, _) => {
                let (one, zero) = (self.one(to), self.zero(to));
                self.select(x, one, zero)
            }
            (F32, Bool) => {
                let zero = self.zero(F32);
                let eq = self.bin(BinOp::Eq, x, zero);
                self.un(UnOp::Not, eq)
            }
            (_, Bool) => {
                let zero = self.zero(from);
                self.bin(BinOp::Ne, x, zero)
            }
            (I32 | U32, F32) => self.scalar_def(Inst::Convert(F32, x), F32),
            (F32, _) => {
                // Convert only values in range (NaN becomes 0.0 first); saturate the rest.
                let (lo, hi) = if to == I32 {
                    (-2147483648.0f32, 2147483648.0f32)
                } else {
                    (0.0, 4294967296.0)
                };
                let (lo_c, hi_c) = (self.konst(Literal::f32(lo)), self.konst(Literal::f32(hi)));
                let fzero = self.zero(F32);
                let ge_lo = self.bin(BinOp::Ge, x, lo_c);
                let lt_hi = self.bin(BinOp::Lt, x, hi_c);
                let inside = self.bin(BinOp::And, ge_lo, lt_hi);
                let safe = self.select(inside, x, fzero);
                let mut v = self.scalar_def(Inst::Convert(to, safe), to);
                if to == I32 {
                    let below = self.bin(BinOp::Lt, x, lo_c);
                    let min = self.konst(Literal::I32(i32::MIN));
                    v = self.select(below, min, v);
                }
                let above = self.bin(BinOp::Ge, x, hi_c);
                let max = self.konst(if to == I32 {
                    Literal::I32(i32::MAX)
                } else {
                    Literal::U32(u32::MAX)
                });
                self.select(above, max, v)
            }
            _ => unreachable!("every pair of distinct scalars is handled above"),
        }
    }
}

fn axis_index(a: Axis) -> usize {
    match a {
        Axis::X => 0,
        Axis::Y => 1,
    }
}

/// `v` reached again (through a variable or the memo): it no longer owns its arrays.
fn disown(v: Val) -> Val {
    match v {
        Val::Array { local, .. } => Val::Array {
            local,
            owned: false,
        },
        Val::Tuple(vs) => Val::Tuple(vs.into_iter().map(disown).collect()),
        other => other,
    }
}
