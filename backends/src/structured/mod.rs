//! The structured form: one function of flat, typed SSA values and structured statements, built once from a
//! lowered kernel and printed by every GPU backend.
//!
//! Every decision a backend would otherwise make on its own is made here, once ([`build`]):
//! - each `vec<T, N>`'s storage: a scalar for `N = 1`, a register vector for `2 <= N <= 4`, a function-local
//!   array above; arrays are updated in place where [`lalo_ir::linearity`] allows and copied otherwise;
//! - `if` and `while` get explicit result and state [`Local`]s; an array that an arm or a loop's init owns
//!   becomes the slot itself, so a stack carried through control flow is not copied;
//! - scratch accesses are statements in the order of their memory tokens, checked once;
//! - the bounds policy (`restrict`, `read-zero-skip-write`, `unchecked`) and the numeric rules of docs/ir.md
//!   (integer division and remainder by a safe divisor, shift amounts masked, saturating float-to-int
//!   casts, `min`/`max` as compare and select, float `neg`/`abs` on the sign bit, bools ordered as 0 and 1)
//!   are expanded into plain operations whose meaning every target shares.
//!
//! What is left to a printer is a mapping table: each [`Inst`] and [`Stmt`] has one meaning, defined for
//! every operand the builder can produce (see the variant docs), so a printer never re-checks the kernel.

mod build;
mod display;
mod validate;

pub use build::{build, build_with, BuildError};
pub use validate::{validate, ValidateError};

use lalo_ir::{Axis, Literal, Scalar};

/// A value of the function: an index into [`Function::values`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ValueId(pub u32);

/// A function-local variable: an index into [`Function::locals`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LocalId(pub u32);

impl ValueId {
    /// The index into [`Function::values`].
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

impl LocalId {
    /// The index into [`Function::locals`].
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// The type of a value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Ty {
    /// A scalar.
    Scalar(Scalar),
    /// A register vector of `2..=4` elements.
    Vector(Scalar, u32),
    /// An array of more than 4 elements: the type of array locals, and of a whole array loaded to be
    /// stored into another (the only use of such a value).
    Array(Scalar, u32),
}

impl Ty {
    /// The scalar, or the vector's element type.
    pub fn elem(self) -> Scalar {
        match self {
            Ty::Scalar(s) | Ty::Vector(s, _) | Ty::Array(s, _) => s,
        }
    }
}

/// A function-local variable.
#[derive(Clone, Debug, PartialEq)]
pub struct Local {
    /// What it holds; an array local is read and written element by element or whole.
    pub ty: Ty,
    /// A name for the output (the IR's binder where there is one).
    pub name: String,
}

/// A unary operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum UnOp {
    /// Wrapping negation of an `i32`.
    Neg,
    /// Logical not of a `bool`, bitwise not of an integer.
    Not,
}

/// A binary operation over two operands of one type (shifts: an integer and a `u32`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BinOp {
    /// Wrapping integer or IEEE float addition (floats never contracted).
    Add,
    /// Wrapping integer or IEEE float subtraction (floats never contracted).
    Sub,
    /// Wrapping integer or IEEE float multiplication (floats never contracted).
    Mul,
    /// IEEE float division, or truncating integer division by a divisor that is never 0 and never -1 with
    /// an `i32::MIN` dividend.
    Div,
    /// Integer remainder (sign of the dividend), with the divisor of [`BinOp::Div`].
    Rem,
    /// Logical (bool) or bitwise (integers) and.
    And,
    /// Logical (bool) or bitwise (integers) or.
    Or,
    /// Bitwise exclusive or of integers (bools use [`BinOp::Ne`]).
    Xor,
    /// Shift left by an amount below 32.
    Shl,
    /// Shift right, logical for `u32` and arithmetic for `i32`, by an amount below 32.
    Shr,
    /// Equality; floats ordered (false on NaN).
    Eq,
    /// Inequality of integers or bools (floats use `not(eq)`).
    Ne,
    /// Less than: signed for `i32`, unsigned for `u32`, ordered for floats; never on bools.
    Lt,
    /// Less or equal, as [`BinOp::Lt`].
    Le,
    /// Greater than, as [`BinOp::Lt`].
    Gt,
    /// Greater or equal, as [`BinOp::Lt`].
    Ge,
}

/// A value-producing operation. Operands are values defined earlier, in this block or an enclosing one.
#[derive(Clone, Debug, PartialEq)]
pub enum Inst {
    /// A constant; visible everywhere (never defined by a [`Stmt::Def`]).
    Const(Literal),
    /// A unary operation.
    Un(UnOp, ValueId),
    /// A binary operation.
    Bin(BinOp, ValueId, ValueId),
    /// `c ? a : b` on scalars, both evaluated.
    Select(ValueId, ValueId, ValueId),
    /// Floor of an `f32`.
    Floor(ValueId),
    /// Correctly rounded square root of an `f32`.
    Sqrt(ValueId),
    /// Fused `a * b + c` of `f32`s, one rounding.
    Fma(ValueId, ValueId, ValueId),
    /// The smaller of two `u32`s.
    UMin(ValueId, ValueId),
    /// Numeric conversion: integer to `f32` (round to nearest even), or `f32` to an integer type where the
    /// operand is always in range (NaN and out-of-range inputs are replaced before).
    Convert(Scalar, ValueId),
    /// The same 32 bits as another non-bool scalar type.
    Bitcast(Scalar, ValueId),
    /// A register vector of `len` copies of a scalar.
    Splat(u32, ValueId),
    /// Element `index` of a register vector; in range unless the policy is `unchecked`.
    Extract(ValueId, ValueId),
    /// A register vector with element `index` replaced; in range unless the policy is `unchecked`.
    Insert(ValueId, ValueId, ValueId),
    /// The value of a local (of its type).
    Load(LocalId),
    /// Element `index` of an array local; in range unless the policy is `unchecked`.
    LoadElem(LocalId, ValueId),
    /// The element count of an input buffer (`u32`).
    InputLen(u32),
    /// Element `index` of an input buffer, below its length when that is not 0.
    InputLoad(u32, ValueId),
    /// Element `index` of an input buffer, proven below its length from the kernel's declared facts
    /// ([`lalo_ir::range`]): a backend reads it with no bounds check of its own.
    InputLoadInRange(u32, ValueId),
    /// Word `index` of the uniform block, as this value's type (`u32`, `i32` or `f32`).
    Uniform(u32),
    /// The invocation's built-in id along an axis (`u32`), before the dispatch's offset.
    InvocationId(Axis),
    /// Word `index` of the scratch binding (`u32`), relative to the binding's start.
    ScratchLoad(ValueId),
}

impl Inst {
    /// The values it reads, in order.
    pub fn operands(&self) -> Vec<ValueId> {
        let mut out = Vec::with_capacity(3);
        self.for_each_operand(|v| out.push(v));
        out
    }

    /// Calls `f` on each value it reads, in order (without allocating, for analyses that walk often).
    pub fn for_each_operand(&self, mut f: impl FnMut(ValueId)) {
        match *self {
            Inst::Const(_)
            | Inst::Load(_)
            | Inst::InputLen(_)
            | Inst::Uniform(_)
            | Inst::InvocationId(_) => {}
            Inst::Un(_, a)
            | Inst::Floor(a)
            | Inst::Sqrt(a)
            | Inst::Convert(_, a)
            | Inst::Bitcast(_, a)
            | Inst::Splat(_, a)
            | Inst::LoadElem(_, a)
            | Inst::InputLoad(_, a)
            | Inst::InputLoadInRange(_, a)
            | Inst::ScratchLoad(a) => f(a),
            Inst::Bin(_, a, b) | Inst::UMin(a, b) | Inst::Extract(a, b) => {
                f(a);
                f(b);
            }
            Inst::Select(a, b, c) | Inst::Fma(a, b, c) | Inst::Insert(a, b, c) => {
                f(a);
                f(b);
                f(c);
            }
        }
    }

    /// Whether it reads memory (a local, an input, the scratch buffer or the uniform block).
    pub fn is_load(&self) -> bool {
        matches!(
            self,
            Inst::Load(_)
                | Inst::LoadElem(..)
                | Inst::InputLoad(..)
                | Inst::InputLoadInRange(..)
                | Inst::ScratchLoad(_)
                | Inst::Uniform(_)
                | Inst::InputLen(_)
        )
    }
}

/// A statement; blocks are lists of them, executed in order.
#[derive(Clone, Debug, PartialEq)]
pub enum Stmt {
    /// Computes a value here; it is visible in the rest of this block and the blocks nested in it.
    Def(ValueId),
    /// Sets a local to a value of its type.
    Store(LocalId, ValueId),
    /// Sets element `index` of an array local; in range unless the policy is `unchecked`.
    StoreElem(LocalId, ValueId, ValueId),
    /// Sets every element of an array local to a scalar.
    Fill(LocalId, ValueId),
    /// Writes a `u32` word at `index` of the scratch binding, relative to its start.
    ScratchStore(ValueId, ValueId),
    /// Writes output `output` (in declaration order) at element `index`.
    Output {
        /// Which output.
        output: u32,
        /// The invocation's element.
        index: ValueId,
        /// The value, of the output's type.
        value: ValueId,
    },
    /// Runs one of two blocks.
    If {
        /// A `bool`.
        cond: ValueId,
        /// Run when true.
        then: Block,
        /// Run when false.
        els: Block,
    },
    /// `loop { header; if !cond { break } body }`: values of the header are visible in the body.
    While {
        /// Computes the condition.
        header: Block,
        /// A `bool` of the header.
        cond: ValueId,
        /// The loop's body.
        body: Block,
    },
    /// Ends the invocation.
    Return,
}

/// A list of statements.
pub type Block = Vec<Stmt>;

/// Every statement of a function numbered 0, 1, ... in preorder (an `If` or `While` before the statements of
/// its blocks, a `While`'s header before its body): the key by which the PTX printer's line info (`.loc`) and
/// the SIMT model's per-statement counts meet.
#[derive(Clone, Debug, Default)]
pub struct StatementIds {
    /// By the statement's address (the function is not changed while the numbering is in use).
    ids: std::collections::HashMap<usize, u32, PtrHash>,
}

/// A hash of addresses for [`StatementIds`], which the SIMT model looks up once per statement executed.
#[derive(Clone, Copy, Debug, Default)]
pub struct PtrHash;

impl std::hash::BuildHasher for PtrHash {
    type Hasher = PtrHasher;
    fn build_hasher(&self) -> PtrHasher {
        PtrHasher(0)
    }
}

/// The hasher of [`PtrHash`]: a multiplicative hash of the one address written.
#[derive(Clone, Copy, Debug, Default)]
pub struct PtrHasher(u64);

impl std::hash::Hasher for PtrHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8 | u64::from(b)).wrapping_mul(0x9e37_79b9_7f4a_7c15);
        }
    }
    fn write_usize(&mut self, n: usize) {
        self.0 = (n as u64)
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .rotate_left(29);
    }
}

impl StatementIds {
    /// The numbering of `f`'s statements.
    pub fn of(f: &Function) -> StatementIds {
        type Ids = std::collections::HashMap<usize, u32, PtrHash>;
        fn walk(b: &Block, ids: &mut Ids) {
            // Nested `if`s (a cond-tree lowering) recurse once per level.
            lalo_ir::stack::with_room(|| walk_inner(b, ids));
        }
        fn walk_inner(b: &Block, ids: &mut Ids) {
            for s in b {
                let n = ids.len() as u32;
                ids.insert(s as *const Stmt as usize, n);
                match s {
                    Stmt::If { then, els, .. } => {
                        walk(then, ids);
                        walk(els, ids);
                    }
                    Stmt::While { header, body, .. } => {
                        walk(header, ids);
                        walk(body, ids);
                    }
                    _ => {}
                }
            }
        }
        let mut ids = Ids::default();
        walk(&f.body, &mut ids);
        StatementIds { ids }
    }

    /// The number of `s`, a statement of the function this numbering was made of.
    pub fn id(&self, s: &Stmt) -> u32 {
        self.ids[&(s as *const Stmt as usize)]
    }

    /// How many statements the function has.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether it has none.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// A value's definition.
#[derive(Clone, Debug, PartialEq)]
pub struct ValueDef {
    /// What computes it.
    pub inst: Inst,
    /// Its type.
    pub ty: Ty,
    /// A name for the output (the IR's `let` binder), if any.
    pub name: Option<String>,
}

/// One compute entry point in structured form.
#[derive(Clone, Debug, PartialEq)]
pub struct Function {
    /// The kernel's name.
    pub name: String,
    /// Every value, indexed by [`ValueId`].
    pub values: Vec<ValueDef>,
    /// Every local, indexed by [`LocalId`].
    pub locals: Vec<Local>,
    /// The entry point's body.
    pub body: Block,
}

impl Function {
    /// The definition of `v`.
    pub fn value(&self, v: ValueId) -> &ValueDef {
        &self.values[v.index()]
    }

    /// The type of `v`.
    pub fn ty(&self, v: ValueId) -> Ty {
        self.values[v.index()].ty
    }

    /// The local `l`.
    pub fn local(&self, l: LocalId) -> &Local {
        &self.locals[l.index()]
    }

    /// Statements in the function, nested blocks included.
    pub fn statement_count(&self) -> usize {
        fn count(b: &Block) -> usize {
            b.iter()
                .map(|s| match s {
                    Stmt::If { then, els, .. } => 1 + count(then) + count(els),
                    Stmt::While { header, body, .. } => 1 + count(header) + count(body),
                    _ => 1,
                })
                .sum()
        }
        count(&self.body)
    }
}
