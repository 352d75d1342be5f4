//! The typing rules of primitive operations, and the words of the verifier's messages.

use crate::expr::PrimOp;
use crate::types::{Scalar, Type};

/// Result type of `op` applied to operands of types `tys` (`tys.len() == op.arity()`), or the error.
pub(super) fn prim_type(op: PrimOp, tys: &[Type]) -> Result<Type, String> {
    use PrimOp::*;
    let name = op.name();
    let s: Vec<Option<Scalar>> = tys.iter().map(Type::as_scalar).collect();
    let same = |pred: fn(Scalar) -> bool| match s.as_slice() {
        [Some(a), Some(b)] if a == b && pred(*a) => Some(*a),
        _ => None,
    };
    let one = |pred: fn(Scalar) -> bool| match s.as_slice() {
        [Some(a)] if pred(*a) => Some(*a),
        _ => None,
    };
    let found = list_types(tys);
    let (result, expected) = match op {
        Add | Sub | Mul | Div | Min | Max => (
            same(Scalar::is_numeric),
            "operands of the same numeric type",
        ),
        Rem => (same(Scalar::is_int), "operands of the same integer type"),
        Neg | Abs => (
            one(Scalar::is_numeric),
            "a numeric operand (i32, u32 or f32)",
        ),
        Floor | Sqrt => (one(|t| t == Scalar::F32), "an `f32` operand"),
        Fma => (
            s.iter()
                .all(|t| *t == Some(Scalar::F32))
                .then_some(Scalar::F32),
            "three `f32` operands",
        ),
        Eq | Ne | Lt | Le | Gt | Ge => (
            same(|_| true).map(|_| Scalar::Bool),
            "operands of the same scalar type",
        ),
        And | Or | Xor => (
            same(is_logic),
            "operands of the same logic type (bool, i32 or u32)",
        ),
        Not => (one(is_logic), "a logic operand (bool, i32 or u32)"),
        Shl | Shr => (
            match s.as_slice() {
                [Some(a), Some(Scalar::U32)] if a.is_int() => Some(*a),
                _ => None,
            },
            "an integer and a `u32` shift amount",
        ),
        Select => (
            match s.as_slice() {
                [Some(Scalar::Bool), Some(a), Some(b)] if a == b => Some(*a),
                _ => None,
            },
            "a `bool` and two operands of the same scalar type",
        ),
    };
    result
        .map(Type::Scalar)
        .ok_or_else(|| format!("`{name}` expects {expected}, found {found}"))
}

pub(super) fn is_logic(s: Scalar) -> bool {
    s != Scalar::F32
}

/// How deeply tuples nest in `t` (a scalar is 0); recursion is bounded as every type was checked.
pub(super) fn type_depth(t: &Type) -> usize {
    match t {
        Type::Tuple(ts) => 1 + ts.iter().map(type_depth).max().unwrap_or(0),
        _ => 0,
    }
}

/// `1 node`, `3 nodes`.
pub(super) fn count(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

/// "`a`", "`a` and `b`", "`a`, `b` and `c`".
pub(super) fn list_types(tys: &[Type]) -> String {
    let names: Vec<String> = tys.iter().map(|t| format!("`{t}`")).collect();
    match names.as_slice() {
        [] => "no operands".into(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} and {last}", init.join(", ")),
    }
}
