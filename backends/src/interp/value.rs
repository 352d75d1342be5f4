//! Runtime values and the semantics of every primitive operation.

use lalo_ir::{Literal, PrimOp, Scalar};
use std::rc::Rc;

/// A value during evaluation. Scalars are plain data; tuples and vectors are shared, copy-on-write.
#[derive(Clone, Debug)]
pub(crate) enum Value {
    Bool(bool),
    I32(i32),
    U32(u32),
    F32(f32),
    Tuple(Rc<[Value]>),
    /// Elements as 32-bit words (`bool` as 0/1, `f32` as bits), so a write is one store.
    Vec(Scalar, Rc<[u32]>),
    Token,
}

impl Value {
    pub(crate) fn from_literal(l: Literal) -> Value {
        match l {
            Literal::Bool(b) => Value::Bool(b),
            Literal::I32(v) => Value::I32(v),
            Literal::U32(v) => Value::U32(v),
            Literal::F32(bits) => Value::F32(f32::from_bits(bits)),
        }
    }

    pub(crate) fn from_word(elem: Scalar, w: u32) -> Value {
        match elem {
            Scalar::Bool => Value::Bool(w != 0),
            Scalar::I32 => Value::I32(w as i32),
            Scalar::U32 => Value::U32(w),
            Scalar::F32 => Value::F32(f32::from_bits(w)),
        }
    }

    /// The scalar type and 32-bit word of a scalar value.
    pub(crate) fn to_word(&self) -> Option<(Scalar, u32)> {
        Some(match *self {
            Value::Bool(b) => (Scalar::Bool, u32::from(b)),
            Value::I32(v) => (Scalar::I32, v as u32),
            Value::U32(v) => (Scalar::U32, v),
            Value::F32(v) => (Scalar::F32, v.to_bits()),
            _ => return None,
        })
    }

    /// A short description of the value's type, for messages.
    pub(crate) fn type_name(&self) -> String {
        match self {
            Value::Bool(_) => "bool".into(),
            Value::I32(_) => "i32".into(),
            Value::U32(_) => "u32".into(),
            Value::F32(_) => "f32".into(),
            Value::Tuple(xs) => {
                let parts: Vec<String> = xs.iter().map(Value::type_name).collect();
                if parts.len() == 1 {
                    format!("({},)", parts[0])
                } else {
                    format!("({})", parts.join(", "))
                }
            }
            Value::Vec(elem, xs) => format!("vec<{elem}, {}>", xs.len()),
            Value::Token => "token".into(),
        }
    }
}

/// A placeholder left behind when a component is moved out of a uniquely owned tuple.
impl Default for Value {
    fn default() -> Value {
        Value::Token
    }
}

fn mismatch(op: PrimOp, args: &[&Value]) -> String {
    let types: Vec<String> = args.iter().map(|v| v.type_name()).collect();
    format!(
        "`{}` is not defined on operands of type {}",
        op.name(),
        types.join(", ")
    )
}

/// Applies a one-operand operation.
pub(crate) fn unary(op: PrimOp, a: Value) -> Result<Value, String> {
    Ok(match (op, &a) {
        (PrimOp::Neg, Value::I32(x)) => Value::I32(x.wrapping_neg()),
        (PrimOp::Neg, Value::U32(x)) => Value::U32(x.wrapping_neg()),
        // Rust's `-` on f32 flips the sign bit only, NaN included.
        (PrimOp::Neg, Value::F32(x)) => Value::F32(-x),
        (PrimOp::Abs, Value::I32(x)) => Value::I32(x.wrapping_abs()),
        (PrimOp::Abs, Value::U32(x)) => Value::U32(*x),
        (PrimOp::Abs, Value::F32(x)) => Value::F32(x.abs()),
        (PrimOp::Floor, Value::F32(x)) => Value::F32(x.floor()),
        (PrimOp::Sqrt, Value::F32(x)) => Value::F32(x.sqrt()),
        (PrimOp::Not, Value::Bool(x)) => Value::Bool(!x),
        (PrimOp::Not, Value::I32(x)) => Value::I32(!x),
        (PrimOp::Not, Value::U32(x)) => Value::U32(!x),
        _ => return Err(mismatch(op, &[&a])),
    })
}

/// Applies a two-operand operation.
pub(crate) fn binary(op: PrimOp, a: Value, b: Value) -> Result<Value, String> {
    use PrimOp as P;
    use Value as V;
    Ok(match (&a, &b) {
        (V::I32(x), V::I32(y)) => {
            let (x, y) = (*x, *y);
            match op {
                P::Add => V::I32(x.wrapping_add(y)),
                P::Sub => V::I32(x.wrapping_sub(y)),
                P::Mul => V::I32(x.wrapping_mul(y)),
                // None for y == 0 and for i32::MIN / -1: both give x (WGSL).
                P::Div => V::I32(x.checked_div(y).unwrap_or(x)),
                P::Rem => V::I32(x.checked_rem(y).unwrap_or(0)),
                P::Min => V::I32(if x < y { x } else { y }),
                P::Max => V::I32(if x > y { x } else { y }),
                P::And => V::I32(x & y),
                P::Or => V::I32(x | y),
                P::Xor => V::I32(x ^ y),
                _ => return compare(op, &a, &b),
            }
        }
        (V::U32(x), V::U32(y)) => {
            let (x, y) = (*x, *y);
            match op {
                P::Add => V::U32(x.wrapping_add(y)),
                P::Sub => V::U32(x.wrapping_sub(y)),
                P::Mul => V::U32(x.wrapping_mul(y)),
                P::Div => V::U32(x.checked_div(y).unwrap_or(x)),
                P::Rem => V::U32(x.checked_rem(y).unwrap_or(0)),
                P::Min => V::U32(if x < y { x } else { y }),
                P::Max => V::U32(if x > y { x } else { y }),
                P::And => V::U32(x & y),
                P::Or => V::U32(x | y),
                P::Xor => V::U32(x ^ y),
                // `wrapping_sh*` take the amount modulo 32.
                P::Shl => V::U32(x.wrapping_shl(y)),
                P::Shr => V::U32(x.wrapping_shr(y)),
                _ => return compare(op, &a, &b),
            }
        }
        (V::I32(x), V::U32(s)) if matches!(op, P::Shl | P::Shr) => {
            if op == P::Shl {
                V::I32(x.wrapping_shl(*s))
            } else {
                V::I32(x.wrapping_shr(*s))
            }
        }
        (V::F32(x), V::F32(y)) => {
            let (x, y) = (*x, *y);
            match op {
                P::Add => V::F32(x + y),
                P::Sub => V::F32(x - y),
                P::Mul => V::F32(x * y),
                P::Div => V::F32(x / y),
                // Compare and select, as the IR defines them: a NaN operand gives `y`.
                P::Min => V::F32(if x < y { x } else { y }),
                P::Max => V::F32(if x > y { x } else { y }),
                _ => return compare(op, &a, &b),
            }
        }
        (V::Bool(x), V::Bool(y)) => {
            let (x, y) = (*x, *y);
            match op {
                P::And => V::Bool(x & y),
                P::Or => V::Bool(x | y),
                P::Xor => V::Bool(x ^ y),
                _ => return compare(op, &a, &b),
            }
        }
        _ => return Err(mismatch(op, &[&a, &b])),
    })
}

/// Comparisons of two scalars of one type; float comparisons are ordered (Rust's `PartialOrd`).
fn compare(op: PrimOp, a: &Value, b: &Value) -> Result<Value, String> {
    fn cmp<T: PartialOrd>(op: PrimOp, x: T, y: T) -> Option<bool> {
        Some(match op {
            PrimOp::Eq => x == y,
            PrimOp::Ne => x != y,
            PrimOp::Lt => x < y,
            PrimOp::Le => x <= y,
            PrimOp::Gt => x > y,
            PrimOp::Ge => x >= y,
            _ => return None,
        })
    }
    let r = match (a, b) {
        (Value::Bool(x), Value::Bool(y)) => cmp(op, x, y),
        (Value::I32(x), Value::I32(y)) => cmp(op, x, y),
        (Value::U32(x), Value::U32(y)) => cmp(op, x, y),
        // `!=` on f32 is true for NaN, which is exactly `not(eq)`.
        (Value::F32(x), Value::F32(y)) => cmp(op, x, y),
        _ => None,
    };
    r.map(Value::Bool).ok_or_else(|| mismatch(op, &[a, b]))
}

/// Applies a three-operand operation.
pub(crate) fn ternary(op: PrimOp, a: Value, b: Value, c: Value) -> Result<Value, String> {
    match (op, &a, &b, &c) {
        (PrimOp::Fma, Value::F32(x), Value::F32(y), Value::F32(z)) => {
            Ok(Value::F32(x.mul_add(*y, *z)))
        }
        (PrimOp::Select, Value::Bool(cond), _, _) => match (b.to_word(), c.to_word()) {
            (Some((tb, _)), Some((tc, _))) if tb == tc => Ok(if *cond { b } else { c }),
            _ => Err(mismatch(op, &[&a, &b, &c])),
        },
        _ => Err(mismatch(op, &[&a, &b, &c])),
    }
}

/// `cast<to>(v)`: saturating float-to-int (NaN gives 0), round-to-nearest int-to-float, bits kept between ints.
pub(crate) fn cast(to: Scalar, v: Value) -> Result<Value, String> {
    Ok(match (to, v) {
        (Scalar::Bool, Value::Bool(x)) => Value::Bool(x),
        (Scalar::Bool, Value::I32(x)) => Value::Bool(x != 0),
        (Scalar::Bool, Value::U32(x)) => Value::Bool(x != 0),
        // -0.0 != 0.0 is false, NaN != 0.0 is true: `x != 0` under ordered equality.
        (Scalar::Bool, Value::F32(x)) => Value::Bool(x != 0.0),
        (Scalar::I32, Value::Bool(x)) => Value::I32(i32::from(x)),
        (Scalar::I32, Value::I32(x)) => Value::I32(x),
        (Scalar::I32, Value::U32(x)) => Value::I32(x as i32),
        (Scalar::I32, Value::F32(x)) => Value::I32(x as i32),
        (Scalar::U32, Value::Bool(x)) => Value::U32(u32::from(x)),
        (Scalar::U32, Value::I32(x)) => Value::U32(x as u32),
        (Scalar::U32, Value::U32(x)) => Value::U32(x),
        (Scalar::U32, Value::F32(x)) => Value::U32(x as u32),
        (Scalar::F32, Value::Bool(x)) => Value::F32(if x { 1.0 } else { 0.0 }),
        (Scalar::F32, Value::I32(x)) => Value::F32(x as f32),
        (Scalar::F32, Value::U32(x)) => Value::F32(x as f32),
        (Scalar::F32, Value::F32(x)) => Value::F32(x),
        (to, v) => return Err(format!("cannot cast a {} to {to}", v.type_name())),
    })
}

/// `bitcast<to>(v)` between the 32-bit types.
pub(crate) fn bitcast(to: Scalar, v: Value) -> Result<Value, String> {
    match v.to_word() {
        Some((from, w)) if from != Scalar::Bool && to != Scalar::Bool => {
            Ok(Value::from_word(to, w))
        }
        _ => Err(format!("cannot bitcast a {} to {to}", v.type_name())),
    }
}
