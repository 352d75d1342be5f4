//! Exact constant folding: the value of an operation on literal operands, as docs/ir.md defines it.
//!
//! Every function here is total: an ill-typed combination gives `None` (the verifier reports it), never a
//! panic. Floats are computed with the same IEEE operations the reference interpreter uses, so a folded
//! constant is the bit pattern a run would produce, NaN payloads included; sign operations (`neg`, `abs`)
//! work on the bits, which is what IEEE specifies for them.

use lalo_ir::{Literal, PrimOp, Scalar};

const SIGN: u32 = 0x8000_0000;

/// The result of `op` applied to literal operands, or `None` if the operands do not fit the operation.
pub fn fold_prim(op: PrimOp, args: &[Literal]) -> Option<Literal> {
    match *args {
        [a] => unary(op, a),
        [a, b] => binary(op, a, b),
        [a, b, c] => ternary(op, a, b, c),
        _ => None,
    }
}

fn unary(op: PrimOp, a: Literal) -> Option<Literal> {
    use Literal::*;
    use PrimOp as P;
    Some(match (op, a) {
        (P::Neg, I32(x)) => I32(x.wrapping_neg()),
        (P::Neg, U32(x)) => U32(x.wrapping_neg()),
        (P::Neg, F32(x)) => F32(x ^ SIGN),
        (P::Abs, I32(x)) => I32(x.wrapping_abs()),
        (P::Abs, U32(x)) => U32(x),
        (P::Abs, F32(x)) => F32(x & !SIGN),
        (P::Floor, F32(x)) => F32(f32::from_bits(x).floor().to_bits()),
        (P::Sqrt, F32(x)) => F32(f32::from_bits(x).sqrt().to_bits()),
        (P::Not, Bool(x)) => Bool(!x),
        (P::Not, I32(x)) => I32(!x),
        (P::Not, U32(x)) => U32(!x),
        _ => return None,
    })
}

/// `Some(result)` of a comparison, `None` if `op` is not one.
fn compare<T: PartialOrd>(op: PrimOp, x: T, y: T) -> Option<Literal> {
    let r = match op {
        PrimOp::Eq => x == y,
        PrimOp::Ne => x != y,
        PrimOp::Lt => x < y,
        PrimOp::Le => x <= y,
        PrimOp::Gt => x > y,
        PrimOp::Ge => x >= y,
        _ => return None,
    };
    Some(Literal::Bool(r))
}

fn binary(op: PrimOp, a: Literal, b: Literal) -> Option<Literal> {
    use Literal::*;
    use PrimOp as P;
    Some(match (a, b) {
        (I32(x), I32(y)) => I32(match op {
            P::Add => x.wrapping_add(y),
            P::Sub => x.wrapping_sub(y),
            P::Mul => x.wrapping_mul(y),
            // `x / 0 = x`, `MIN / -1 = MIN`; `x % 0 = 0`, `MIN % -1 = 0` (WGSL's rules).
            P::Div => x.checked_div(y).unwrap_or(x),
            P::Rem => x.checked_rem(y).unwrap_or(0),
            P::Min => select(x < y, x, y),
            P::Max => select(x > y, x, y),
            P::And => x & y,
            P::Or => x | y,
            P::Xor => x ^ y,
            _ => return compare(op, x, y),
        }),
        (U32(x), U32(y)) => U32(match op {
            P::Add => x.wrapping_add(y),
            P::Sub => x.wrapping_sub(y),
            P::Mul => x.wrapping_mul(y),
            P::Div => x.checked_div(y).unwrap_or(x),
            P::Rem => x.checked_rem(y).unwrap_or(0),
            P::Min => select(x < y, x, y),
            P::Max => select(x > y, x, y),
            P::And => x & y,
            P::Or => x | y,
            P::Xor => x ^ y,
            // `wrapping_sh*` take the amount modulo 32; `shr` of a `u32` is logical.
            P::Shl => x.wrapping_shl(y),
            P::Shr => x.wrapping_shr(y),
            _ => return compare(op, x, y),
        }),
        // `shr` of an `i32` is arithmetic.
        (I32(x), U32(s)) => I32(match op {
            P::Shl => x.wrapping_shl(s),
            P::Shr => x.wrapping_shr(s),
            _ => return None,
        }),
        (F32(xb), F32(yb)) => {
            let (x, y) = (f32::from_bits(xb), f32::from_bits(yb));
            F32(match op {
                P::Add => (x + y).to_bits(),
                P::Sub => (x - y).to_bits(),
                P::Mul => (x * y).to_bits(),
                P::Div => (x / y).to_bits(),
                // Compare and select on the bits: a NaN operand gives `y`, and `min(-0.0, 0.0)` is `0.0`.
                P::Min => select(x < y, xb, yb),
                P::Max => select(x > y, xb, yb),
                _ => return compare(op, x, y),
            })
        }
        (Bool(x), Bool(y)) => match op {
            P::And => Bool(x & y),
            P::Or => Bool(x | y),
            P::Xor => Bool(x ^ y),
            _ => return compare(op, x, y),
        },
        _ => return None,
    })
}

fn select<T>(c: bool, a: T, b: T) -> T {
    if c {
        a
    } else {
        b
    }
}

fn ternary(op: PrimOp, a: Literal, b: Literal, c: Literal) -> Option<Literal> {
    match (op, a, b, c) {
        (PrimOp::Fma, Literal::F32(x), Literal::F32(y), Literal::F32(z)) => {
            let r = f32::from_bits(x).mul_add(f32::from_bits(y), f32::from_bits(z));
            Some(Literal::F32(r.to_bits()))
        }
        (PrimOp::Select, Literal::Bool(c), x, y) if x.scalar() == y.scalar() => {
            Some(select(c, x, y))
        }
        _ => None,
    }
}

/// The value of `cast<to>(a)`: floats truncate toward zero and saturate (NaN gives 0), integers round to
/// the nearest float (ties to even), `i32`/`u32` keep their bits, `bool` is `x != 0` and 0 or 1.
pub fn fold_cast(to: Scalar, a: Literal) -> Option<Literal> {
    use Literal::*;
    // Rust's `as` implements exactly these conversions (saturating float-to-int since Rust 1.45).
    Some(match (to, a) {
        (_, a) if a.scalar() == to => a,
        (Scalar::Bool, I32(x)) => Bool(x != 0),
        (Scalar::Bool, U32(x)) => Bool(x != 0),
        (Scalar::Bool, F32(x)) => Bool(f32::from_bits(x) != 0.0),
        (Scalar::I32, Bool(x)) => I32(i32::from(x)),
        (Scalar::I32, U32(x)) => I32(x as i32),
        (Scalar::I32, F32(x)) => I32(f32::from_bits(x) as i32),
        (Scalar::U32, Bool(x)) => U32(u32::from(x)),
        (Scalar::U32, I32(x)) => U32(x as u32),
        (Scalar::U32, F32(x)) => U32(f32::from_bits(x) as u32),
        (Scalar::F32, Bool(x)) => Literal::f32(if x { 1.0 } else { 0.0 }),
        (Scalar::F32, I32(x)) => Literal::f32(x as f32),
        (Scalar::F32, U32(x)) => Literal::f32(x as f32),
        _ => return None,
    })
}

/// The value of `bitcast<to>(a)`: the same 32 bits; `None` for `bool` on either side.
pub fn fold_bitcast(to: Scalar, a: Literal) -> Option<Literal> {
    let bits = match a {
        Literal::Bool(_) => return None,
        Literal::I32(x) => x as u32,
        Literal::U32(x) | Literal::F32(x) => x,
    };
    Some(match to {
        Scalar::Bool => return None,
        Scalar::I32 => Literal::I32(bits as i32),
        Scalar::U32 => Literal::U32(bits),
        Scalar::F32 => Literal::F32(bits),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(v: f32) -> Literal {
        Literal::f32(v)
    }

    #[test]
    fn integer_division_follows_wgsl() {
        use Literal::*;
        assert_eq!(fold_prim(PrimOp::Div, &[I32(7), I32(0)]), Some(I32(7)));
        assert_eq!(
            fold_prim(PrimOp::Div, &[I32(i32::MIN), I32(-1)]),
            Some(I32(i32::MIN))
        );
        assert_eq!(
            fold_prim(PrimOp::Rem, &[I32(i32::MIN), I32(-1)]),
            Some(I32(0))
        );
        assert_eq!(fold_prim(PrimOp::Rem, &[U32(9), U32(0)]), Some(U32(0)));
        assert_eq!(fold_prim(PrimOp::Rem, &[I32(-7), I32(2)]), Some(I32(-1)));
        assert_eq!(fold_prim(PrimOp::Div, &[I32(-7), I32(2)]), Some(I32(-3)));
    }

    #[test]
    fn shifts_take_the_amount_modulo_32() {
        use Literal::*;
        assert_eq!(fold_prim(PrimOp::Shl, &[U32(1), U32(33)]), Some(U32(2)));
        assert_eq!(fold_prim(PrimOp::Shr, &[I32(-8), U32(1)]), Some(I32(-4)));
        assert_eq!(
            fold_prim(PrimOp::Shr, &[U32(0x8000_0000), U32(31)]),
            Some(U32(1))
        );
    }

    #[test]
    fn min_max_are_compare_and_select() {
        let nan = f(f32::NAN);
        assert_eq!(fold_prim(PrimOp::Min, &[nan, f(1.0)]), Some(f(1.0)));
        assert_eq!(fold_prim(PrimOp::Min, &[f(1.0), nan]), Some(nan));
        assert_eq!(fold_prim(PrimOp::Min, &[f(-0.0), f(0.0)]), Some(f(0.0)));
        assert_eq!(fold_prim(PrimOp::Max, &[f(0.0), f(-0.0)]), Some(f(-0.0)));
    }

    #[test]
    fn sign_operations_work_on_bits() {
        let payload = Literal::F32(0x7f80_0001); // a signalling NaN
        assert_eq!(
            fold_prim(PrimOp::Neg, &[payload]),
            Some(Literal::F32(0xff80_0001))
        );
        assert_eq!(
            fold_prim(PrimOp::Abs, &[Literal::F32(0xff80_0001)]),
            Some(payload)
        );
        assert_eq!(fold_prim(PrimOp::Neg, &[f(0.0)]), Some(f(-0.0)));
    }

    #[test]
    fn float_comparisons_are_ordered() {
        let nan = f(f32::NAN);
        assert_eq!(
            fold_prim(PrimOp::Eq, &[nan, nan]),
            Some(Literal::Bool(false))
        );
        assert_eq!(
            fold_prim(PrimOp::Ne, &[nan, nan]),
            Some(Literal::Bool(true))
        );
        assert_eq!(
            fold_prim(PrimOp::Eq, &[f(0.0), f(-0.0)]),
            Some(Literal::Bool(true))
        );
    }

    #[test]
    fn casts_saturate_and_round() {
        use Literal::*;
        assert_eq!(fold_cast(Scalar::I32, f(f32::NAN)), Some(I32(0)));
        assert_eq!(fold_cast(Scalar::I32, f(3.0e9)), Some(I32(i32::MAX)));
        assert_eq!(fold_cast(Scalar::U32, f(-5.5)), Some(U32(0)));
        assert_eq!(fold_cast(Scalar::I32, f(-5.9)), Some(I32(-5)));
        // 2^24 + 1 is not representable: ties to even gives 2^24.
        assert_eq!(
            fold_cast(Scalar::F32, U32(16_777_217)),
            Some(f(16_777_216.0))
        );
        assert_eq!(fold_cast(Scalar::Bool, f(-0.0)), Some(Bool(false)));
        assert_eq!(fold_cast(Scalar::Bool, f(f32::NAN)), Some(Bool(true)));
        assert_eq!(fold_cast(Scalar::U32, I32(-1)), Some(U32(u32::MAX)));
        // A cast to the same type keeps the bits, a signalling NaN included.
        assert_eq!(
            fold_cast(Scalar::F32, F32(0x7f80_0001)),
            Some(F32(0x7f80_0001))
        );
    }

    #[test]
    fn bitcasts_keep_bits_and_reject_bool() {
        use Literal::*;
        assert_eq!(fold_bitcast(Scalar::U32, f(-0.0)), Some(U32(0x8000_0000)));
        assert_eq!(fold_bitcast(Scalar::I32, U32(u32::MAX)), Some(I32(-1)));
        assert_eq!(fold_bitcast(Scalar::Bool, U32(1)), None);
        assert_eq!(fold_bitcast(Scalar::U32, Bool(true)), None);
    }

    #[test]
    fn ill_typed_operands_give_none() {
        use Literal::*;
        assert_eq!(fold_prim(PrimOp::Add, &[I32(1), U32(1)]), None);
        assert_eq!(fold_prim(PrimOp::Sqrt, &[I32(4)]), None);
        assert_eq!(
            fold_prim(PrimOp::Select, &[Bool(true), I32(1), U32(2)]),
            None
        );
        assert_eq!(fold_prim(PrimOp::Add, &[]), None);
    }
}
