//! Expression nodes, primitive operations and literals.

use crate::arena::Handle;
use crate::types::Scalar;
use std::fmt;

/// A handle to an expression in a kernel's arena.
pub type ExprId = Handle<Expr>;
/// A handle to a variable in a kernel's variable table.
pub type VarId = Handle<Var>;

/// A bound variable: a `let` binder or the state of a `while`.
#[derive(Clone, Debug, PartialEq)]
pub struct Var {
    /// The name the user gave it (not necessarily unique; the printer disambiguates).
    pub name: String,
}

/// A constant scalar value. `F32` holds the exact bits, so NaN payloads and -0.0 survive.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Literal {
    /// `true` / `false`
    Bool(bool),
    /// `5i`, `-3i`
    I32(i32),
    /// `5u`
    U32(u32),
    /// IEEE binary32 bits.
    F32(u32),
}

impl Literal {
    /// A float literal from its value.
    pub fn f32(v: f32) -> Literal {
        Literal::F32(v.to_bits())
    }

    /// The literal's scalar type.
    pub fn scalar(self) -> Scalar {
        match self {
            Literal::Bool(_) => Scalar::Bool,
            Literal::I32(_) => Scalar::I32,
            Literal::U32(_) => Scalar::U32,
            Literal::F32(_) => Scalar::F32,
        }
    }

    /// The 32-bit word a kernel reads for it from a parameter or buffer (`bool` as 0 or 1).
    pub fn word(self) -> u32 {
        match self {
            Literal::Bool(b) => u32::from(b),
            Literal::I32(v) => v as u32,
            Literal::U32(v) | Literal::F32(v) => v,
        }
    }

    /// The zero (or `false`) of a scalar type.
    pub fn zero(s: Scalar) -> Literal {
        match s {
            Scalar::Bool => Literal::Bool(false),
            Scalar::I32 => Literal::I32(0),
            Scalar::U32 => Literal::U32(0),
            Scalar::F32 => Literal::F32(0),
        }
    }
}

/// Which axis of the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Axis {
    /// The first (fastest-varying) axis.
    X,
    /// The second axis (always 0 / size 1 in a 1D grid).
    Y,
}

impl Axis {
    /// `x` or `y`.
    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
        }
    }
}

macro_rules! prim_ops {
    ($($(#[$doc:meta])* $variant:ident = $name:literal / $arity:literal,)*) => {
        /// A primitive operation. Semantics are defined for every input (see docs/ir.md).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum PrimOp {
            $($(#[$doc])* $variant,)*
        }

        impl PrimOp {
            /// Every operation, in declaration order.
            pub const ALL: &'static [PrimOp] = &[$(PrimOp::$variant,)*];

            /// The operation's name in the text format.
            pub fn name(self) -> &'static str {
                match self { $(PrimOp::$variant => $name,)* }
            }

            /// Number of operands.
            pub fn arity(self) -> usize {
                match self { $(PrimOp::$variant => $arity,)* }
            }

            /// Looks an operation up by its text-format name (casts excluded).
            pub fn from_name(s: &str) -> Option<PrimOp> {
                match s { $($name => Some(PrimOp::$variant),)* _ => None }
            }
        }
    };
}

prim_ops! {
    /// Wrapping integer or IEEE float addition.
    Add = "add" / 2,
    /// Wrapping integer or IEEE float subtraction.
    Sub = "sub" / 2,
    /// Wrapping integer or IEEE float multiplication.
    Mul = "mul" / 2,
    /// Division; integers: `x / 0 = x`, `i32::MIN / -1 = i32::MIN` (WGSL's rule), truncating.
    Div = "div" / 2,
    /// Integer remainder (sign of the dividend); `x % 0 = 0`, `i32::MIN % -1 = 0`.
    Rem = "rem" / 2,
    /// Negation (wrapping for integers; flips the sign bit for floats).
    Neg = "neg" / 1,
    /// Absolute value (`abs(i32::MIN) = i32::MIN`; clears the sign bit for floats).
    Abs = "abs" / 1,
    /// `a < b ? a : b`, as compare and select.
    Min = "min" / 2,
    /// `a > b ? a : b`, as compare and select.
    Max = "max" / 2,
    /// Floor of a float.
    Floor = "floor" / 1,
    /// Correctly rounded square root of a float.
    Sqrt = "sqrt" / 1,
    /// Fused multiply-add `a * b + c` with one rounding.
    Fma = "fma" / 3,
    /// Equality (floats: ordered, so NaN is unequal to everything).
    Eq = "eq" / 2,
    /// Inequality, the negation of `eq`.
    Ne = "ne" / 2,
    /// Less than (floats: ordered).
    Lt = "lt" / 2,
    /// Less or equal (floats: ordered).
    Le = "le" / 2,
    /// Greater than (floats: ordered).
    Gt = "gt" / 2,
    /// Greater or equal (floats: ordered).
    Ge = "ge" / 2,
    /// Logical and (bool, both operands evaluated) or bitwise and (integers).
    And = "and" / 2,
    /// Logical or (bool, both operands evaluated) or bitwise or (integers).
    Or = "or" / 2,
    /// Logical or bitwise exclusive or.
    Xor = "xor" / 2,
    /// Logical or bitwise not.
    Not = "not" / 1,
    /// Shift left; the `u32` shift amount is taken modulo 32.
    Shl = "shl" / 2,
    /// Shift right: logical for `u32`, arithmetic for `i32`; amount modulo 32.
    Shr = "shr" / 2,
    /// `select(c, a, b)`: `a` if `c` else `b`, both evaluated; scalars only.
    Select = "select" / 3,
}

/// A node of the expression arena.
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    /// A scalar constant.
    Const(Literal),
    /// A use of a bound variable.
    Var(VarId),
    /// `let var = value; body`
    Let {
        /// The binder, in scope in `body` only.
        var: VarId,
        /// The bound expression.
        value: ExprId,
        /// The expression the `let` evaluates to.
        body: ExprId,
    },
    /// A tuple of any length; `()` is the empty tuple.
    Tuple(Vec<ExprId>),
    /// Component `index` of a tuple.
    Proj {
        /// The tuple.
        tuple: ExprId,
        /// Zero-based component index.
        index: u32,
    },
    /// A primitive operation applied to its operands.
    Prim {
        /// The operation.
        op: PrimOp,
        /// Operands, `op.arity()` of them.
        args: Vec<ExprId>,
    },
    /// Numeric conversion to `to` (float to int saturates, NaN gives 0; int to int wraps).
    Cast {
        /// Target type.
        to: Scalar,
        /// Operand.
        arg: ExprId,
    },
    /// Reinterprets the 32 bits of a non-bool scalar as another non-bool scalar.
    Bitcast {
        /// Target type.
        to: Scalar,
        /// Operand.
        arg: ExprId,
    },
    /// `if cond { then } else { els }`: only the taken arm is evaluated.
    Cond {
        /// A `bool`.
        cond: ExprId,
        /// Value when true.
        then: ExprId,
        /// Value when false.
        els: ExprId,
    },
    /// `while s = init { cond } { body }`: while `cond(s)`, `s = body(s)`; evaluates to the final `s`.
    While {
        /// The loop state, bound in `cond` and in `body`.
        state: VarId,
        /// Initial state.
        init: ExprId,
        /// Loop condition, a `bool` over `state`.
        cond: ExprId,
        /// Next state from `state`.
        body: ExprId,
    },
    /// Reads element `index` (a `u32`) of a read-only input buffer; out of range reads 0.
    Load {
        /// Index into the kernel's inputs.
        buffer: u32,
        /// Element index.
        index: ExprId,
    },
    /// The value of a uniform parameter.
    Param(u32),
    /// The invocation's coordinate along an axis (`u32`).
    GlobalId(Axis),
    /// The grid's size along an axis (`u32`).
    GridSize(Axis),
    /// The number of elements of an input buffer (`u32`), by index into the kernel's inputs.
    Len(u32),
    /// A vector of `len` copies of `value`.
    VecFill {
        /// Element count.
        len: u32,
        /// A scalar.
        value: ExprId,
    },
    /// Element `index` (a `u32`) of a vector; out of range follows the bounds policy.
    VecIndex {
        /// The vector.
        vec: ExprId,
        /// Element index.
        index: ExprId,
    },
    /// A copy of `vec` with element `index` replaced by `value`.
    VecWrite {
        /// The vector.
        vec: ExprId,
        /// Element index.
        index: ExprId,
        /// New element value.
        value: ExprId,
    },
    /// A fresh memory token (lowered code only).
    TokenStart,
    /// Reads scratch element `offset` after the effects `token` stands for (lowered code only).
    ScratchLoad {
        /// Element type of the scratch buffer.
        elem: Scalar,
        /// Orders the load after earlier stores.
        token: ExprId,
        /// Absolute element offset in the scratch buffer (`u32`).
        offset: ExprId,
    },
    /// Writes scratch element `offset`; evaluates to the token after the store (lowered code only).
    ScratchStore {
        /// Orders the store after earlier effects.
        token: ExprId,
        /// Absolute element offset in the scratch buffer (`u32`).
        offset: ExprId,
        /// The scalar stored.
        value: ExprId,
    },
}

impl Expr {
    /// A short name of the node kind, for messages.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Expr::Const(_) => "constant",
            Expr::Var(_) => "variable",
            Expr::Let { .. } => "let",
            Expr::Tuple(_) => "tuple",
            Expr::Proj { .. } => "projection",
            Expr::Prim { op, .. } => op.name(),
            Expr::Cast { .. } => "cast",
            Expr::Bitcast { .. } => "bitcast",
            Expr::Cond { .. } => "if",
            Expr::While { .. } => "while",
            Expr::Load { .. } => "buffer read",
            Expr::Param(_) => "parameter",
            Expr::GlobalId(_) => "global_id",
            Expr::GridSize(_) => "grid_size",
            Expr::Len(_) => "len",
            Expr::VecFill { .. } => "vec_fill",
            Expr::VecIndex { .. } => "vec_index",
            Expr::VecWrite { .. } => "vec_write",
            Expr::TokenStart => "token_start",
            Expr::ScratchLoad { .. } => "scratch_load",
            Expr::ScratchStore { .. } => "scratch_store",
        }
    }

    /// The direct operands of this node, in evaluation order.
    pub fn children(&self) -> Vec<ExprId> {
        let mut out = Vec::new();
        self.for_each_child(|c| out.push(c));
        out
    }

    /// Calls `f` on each direct operand, in evaluation order.
    pub fn for_each_child(&self, mut f: impl FnMut(ExprId)) {
        match self {
            Expr::Const(_)
            | Expr::Var(_)
            | Expr::Param(_)
            | Expr::GlobalId(_)
            | Expr::GridSize(_)
            | Expr::Len(_)
            | Expr::TokenStart => {}
            Expr::Let { value, body, .. } => {
                f(*value);
                f(*body)
            }
            Expr::Tuple(xs) | Expr::Prim { args: xs, .. } => xs.iter().copied().for_each(f),
            Expr::Proj { tuple: a, .. }
            | Expr::Cast { arg: a, .. }
            | Expr::Bitcast { arg: a, .. }
            | Expr::Load { index: a, .. }
            | Expr::VecFill { value: a, .. } => f(*a),
            Expr::Cond { cond, then, els } => {
                f(*cond);
                f(*then);
                f(*els)
            }
            Expr::While {
                init, cond, body, ..
            } => {
                f(*init);
                f(*cond);
                f(*body)
            }
            Expr::VecIndex { vec, index } => {
                f(*vec);
                f(*index)
            }
            Expr::VecWrite { vec, index, value } => {
                f(*vec);
                f(*index);
                f(*value)
            }
            Expr::ScratchLoad { token, offset, .. } => {
                f(*token);
                f(*offset)
            }
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => {
                f(*token);
                f(*offset);
                f(*value)
            }
        }
    }

    /// The same node with every operand replaced by `f(operand)`.
    pub fn map_children(&self, mut f: impl FnMut(ExprId) -> ExprId) -> Expr {
        match self {
            Expr::Const(_)
            | Expr::Var(_)
            | Expr::Param(_)
            | Expr::GlobalId(_)
            | Expr::GridSize(_)
            | Expr::Len(_)
            | Expr::TokenStart => self.clone(),
            Expr::Let { var, value, body } => Expr::Let {
                var: *var,
                value: f(*value),
                body: f(*body),
            },
            Expr::Tuple(xs) => Expr::Tuple(xs.iter().map(|x| f(*x)).collect()),
            Expr::Prim { op, args } => Expr::Prim {
                op: *op,
                args: args.iter().map(|x| f(*x)).collect(),
            },
            Expr::Proj { tuple, index } => Expr::Proj {
                tuple: f(*tuple),
                index: *index,
            },
            Expr::Cast { to, arg } => Expr::Cast {
                to: *to,
                arg: f(*arg),
            },
            Expr::Bitcast { to, arg } => Expr::Bitcast {
                to: *to,
                arg: f(*arg),
            },
            Expr::Load { buffer, index } => Expr::Load {
                buffer: *buffer,
                index: f(*index),
            },
            Expr::VecFill { len, value } => Expr::VecFill {
                len: *len,
                value: f(*value),
            },
            Expr::Cond { cond, then, els } => Expr::Cond {
                cond: f(*cond),
                then: f(*then),
                els: f(*els),
            },
            Expr::While {
                state,
                init,
                cond,
                body,
            } => Expr::While {
                state: *state,
                init: f(*init),
                cond: f(*cond),
                body: f(*body),
            },
            Expr::VecIndex { vec, index } => Expr::VecIndex {
                vec: f(*vec),
                index: f(*index),
            },
            Expr::VecWrite { vec, index, value } => Expr::VecWrite {
                vec: f(*vec),
                index: f(*index),
                value: f(*value),
            },
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => Expr::ScratchLoad {
                elem: *elem,
                token: f(*token),
                offset: f(*offset),
            },
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => Expr::ScratchStore {
                token: f(*token),
                offset: f(*offset),
                value: f(*value),
            },
        }
    }
}

impl fmt::Display for Literal {
    /// Prints the literal in the text format (exact: floats round-trip bit for bit).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Literal::Bool(b) => write!(f, "{b}"),
            Literal::I32(v) => write!(f, "{v}i"),
            Literal::U32(v) => write!(f, "{v}u"),
            Literal::F32(bits) => {
                let v = f32::from_bits(bits);
                if v.is_nan() {
                    if bits == f32::NAN.to_bits() {
                        f.write_str("nan")
                    } else {
                        write!(f, "f32_bits(0x{bits:08x})")
                    }
                } else if v.is_infinite() {
                    f.write_str(if v > 0.0 { "inf" } else { "-inf" })
                } else {
                    // `{:?}` prints the shortest decimal that parses back to the same bits.
                    write!(f, "{v:?}")
                }
            }
        }
    }
}
