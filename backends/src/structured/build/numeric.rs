//! The numeric rules of docs/ir.md as plain operations: safe divisors, masked shifts, saturating casts,
//! `min`/`max` as compare and select, float `neg`/`abs` on the sign bit, bools ordered as 0 and 1.

use super::FormBuilder;
use crate::structured::{BinOp, Inst, UnOp, ValueId};
use lalo_ir::{Literal, PrimOp, Scalar};

impl FormBuilder<'_> {
    pub(super) fn prim(&mut self, op: PrimOp, a: &[ValueId]) -> ValueId {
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
    pub(super) fn cast(&mut self, x: ValueId, to: Scalar) -> ValueId {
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
