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
//!
//! This module holds the entry point and the dispatch over nodes; the rest is split by concern: `walk` (the
//! memo and its scopes), `slots` (`if` and `while`), `bounds` (local vectors and the bounds policy),
//! `tokens` (memory order and scratch accesses) and `numeric` (the numeric rules).

use super::{
    BinOp, Block, Function, Inst, Local, LocalId, Stmt, Ty, UnOp, ValidateError, ValueDef, ValueId,
};
use crate::layout::{PARAMS_HEADER_WORDS, SCRATCH_BASE_WORD};
use lalo_ir::linearity::Linearity;
use lalo_ir::verify::{verify_kernel, KernelInfo, Stage, VerifyError, VerifyOptions};
use lalo_ir::{Axis, BoundsPolicy, Expr, ExprId, Kernel, Literal, Scalar, Span};
use std::collections::HashMap;
use tokens::TokenState;
use walk::{disown, Memo};

mod bounds;
mod numeric;
mod slots;
mod tokens;
mod walk;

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
    let mut fb = FormBuilder::new(k, info, lin, bounds);
    fb.entry()?;
    let body = fb.blocks.pop().unwrap_or_default();
    let f = Function {
        name: k.name.clone(),
        values: fb.values,
        locals: fb.locals,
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

/// The builder's state over one kernel: the form built so far, the memo of the walk, bindings and tokens.
struct FormBuilder<'k> {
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
    /// Which buffer reads the kernel's facts prove in range.
    proven: lalo_ir::range::Prover<'k>,
}

impl<'k> FormBuilder<'k> {
    fn new(k: &'k Kernel, info: &'k KernelInfo, lin: &'k Linearity, bounds: BoundsPolicy) -> Self {
        let n = k.exprs.len();
        FormBuilder {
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
            proven: lalo_ir::range::Prover::new(k),
        }
    }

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

    fn unsupported(&self, e: ExprId, why: impl Into<String>) -> BuildError {
        BuildError::Unsupported {
            what: self.k.expr(e).kind_name(),
            why: why.into(),
            span: self.k.span(e),
        }
    }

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
                self.with_binding(*var, val, |fb| fb.eval(*body))?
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
            Expr::Load { buffer, index } if self.proven.in_range(*buffer, *index) => {
                let elem = k.inputs[*buffer as usize].elem;
                let i = self.scalar(*index)?;
                Val::Scalar(self.scalar_def(Inst::InputLoadInRange(*buffer, i), elem))
            }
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
            Expr::Len(buffer) => Val::Scalar(self.scalar_def(Inst::InputLen(*buffer), Scalar::U32)),
            Expr::VecFill { len, value } => self.vec_fill(*len, *value)?,
            Expr::VecIndex { vec, index } => self.vec_index(e, *vec, *index)?,
            Expr::VecWrite { vec, index, value } => self.vec_write(e, *vec, *index, *value)?,
            Expr::TokenStart => self.fresh_token(),
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => self.scratch_load(e, *elem, *token, *offset)?,
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => self.scratch_store(e, *token, *offset, *value)?,
        })
    }
}

fn axis_index(a: Axis) -> usize {
    match a {
        Axis::X => 0,
        Axis::Y => 1,
    }
}
