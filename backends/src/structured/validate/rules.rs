//! The rules the builder expands, recognised in the operands it leaves: masked shift amounts, safe divisors,
//! guarded float-to-int conversions, indices kept in range, clamped input and relative scratch indices.

use super::{Checker, Result, ValidateError};
use crate::layout::SCRATCH_BASE_WORD;
use crate::structured::{BinOp, Inst, ValueId};
use lalo_ir::{BoundsPolicy, Literal, Scalar};

impl Checker<'_> {
    /// A shift amount: a constant below 32, or something masked with 31.
    pub(super) fn masked_shift(&self, b: ValueId) -> bool {
        match self.f.value(b).inst {
            Inst::Const(Literal::U32(c)) => c < 32,
            Inst::Bin(BinOp::And, _, m) => {
                matches!(self.const_of(m), Some(Literal::U32(c)) if c <= 31)
            }
            _ => false,
        }
    }

    /// An integer divisor that is never 0 (nor -1, for `i32`): a constant, or `select(bad, 1, y)`.
    pub(super) fn safe_divisor(&self, d: ValueId, s: Scalar) -> bool {
        match self.f.value(d).inst {
            Inst::Const(Literal::U32(c)) => c != 0,
            Inst::Const(Literal::I32(c)) => c != 0 && c != -1,
            Inst::Select(_, one, _) => {
                let want = if s == Scalar::I32 {
                    Literal::I32(1)
                } else {
                    Literal::U32(1)
                };
                self.const_of(one) == Some(want)
            }
            _ => false,
        }
    }

    /// The operand of a float-to-int conversion is replaced by 0.0 when out of range: `select(in, x, 0.0)`.
    pub(super) fn conversion_guarded(&self, a: ValueId) -> Result<()> {
        match self.f.value(a).inst {
            Inst::Select(_, _, zero) if self.const_of(zero) == Some(Literal::F32(0)) => Ok(()),
            _ => Err(ValidateError::Numeric {
                what: format!(
                    "the f32 %{} converted to an integer is not replaced by 0.0 when out of range (a select of 0.0)",
                    a.0
                ),
                at: self.at(),
            }),
        }
    }

    /// An index into `len` elements is in range as the policy promises: a constant index always (the
    /// builder rejects an out-of-range one under `unchecked`), any other through `umin(i, c)`, `c < len`,
    /// unless the policy is `unchecked`.
    pub(super) fn in_range(&self, i: ValueId, len: u32, what: &'static str) -> Result<()> {
        let ok = match self.f.value(i).inst {
            Inst::Const(Literal::U32(c)) => c < len,
            _ if self.bounds == BoundsPolicy::Unchecked => true,
            Inst::UMin(_, c) => matches!(self.const_of(c), Some(Literal::U32(c)) if c < len),
            _ => false,
        };
        if ok {
            return Ok(());
        }
        Err(ValidateError::OutOfBounds {
            what,
            index: match self.const_of(i) {
                Some(l) => l.to_string(),
                None => format!("%{}", i.0),
            },
            len,
            policy: self.bounds,
            at: self.at(),
        })
    }

    /// An input read's index is `umin(i, input_len(buffer) - 1)`.
    pub(super) fn input_index(&self, buffer: u32, i: ValueId) -> Result<()> {
        let clamped = match self.f.value(i).inst {
            Inst::UMin(_, last) => match self.f.value(last).inst {
                Inst::Bin(BinOp::Sub, len, one) => {
                    self.f.value(len).inst == Inst::InputLen(buffer)
                        && self.const_of(one) == Some(Literal::U32(1))
                }
                _ => false,
            },
            _ => false,
        };
        if clamped {
            Ok(())
        } else {
            Err(ValidateError::InputIndex {
                buffer,
                index: i,
                at: self.at(),
            })
        }
    }

    /// A scratch index is `sub(offset, uniform SCRATCH_BASE_WORD)`.
    pub(super) fn scratch_index(&self, i: ValueId) -> Result<()> {
        let relative = matches!(self.f.value(i).inst, Inst::Bin(BinOp::Sub, _, base)
            if self.f.value(base).inst == Inst::Uniform(SCRATCH_BASE_WORD));
        if relative {
            Ok(())
        } else {
            Err(ValidateError::ScratchIndex {
                index: i,
                at: self.at(),
            })
        }
    }
}
