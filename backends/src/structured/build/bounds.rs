//! Local vectors: their storage by length, and the bounds policy applied to `vec_index` and `vec_write`.

use super::{disown, BuildError, FormBuilder, Val};
use crate::structured::{BinOp, Inst, Stmt, Ty, ValueId};
use lalo_ir::types::VecStorage;
use lalo_ir::{BoundsPolicy, ExprId, Literal, Scalar, Type};

impl FormBuilder<'_> {
    /// `vec_fill<len>(value)`, in the storage of its length.
    pub(super) fn vec_fill(&mut self, len: u32, value: ExprId) -> Result<Val, BuildError> {
        let x = self.scalar(value)?;
        let elem = self.scalar_ty(x);
        Ok(match VecStorage::of(len) {
            VecStorage::Element => Val::One(x),
            VecStorage::Register => {
                Val::Vector(self.def(Inst::Splat(len, x), Ty::Vector(elem, len)))
            }
            VecStorage::Array => {
                let local = self.local(Ty::Array(elem, len), "vec");
                self.stmt(Stmt::Fill(local, x));
                Val::Array { local, owned: true }
            }
        })
    }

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

    pub(super) fn vec_index(
        &mut self,
        e: ExprId,
        vec: ExprId,
        index: ExprId,
    ) -> Result<Val, BuildError> {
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

    pub(super) fn vec_write(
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
}
