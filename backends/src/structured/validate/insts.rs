//! The operand and result types of each instruction, and the rules on its operands it must keep.

use super::{Checker, Result, ValidateError};
use crate::structured::{BinOp, Inst, Ty, UnOp, ValueId};
use lalo_ir::Scalar;

impl Checker<'_> {
    /// Checks the instruction defining `v`: operands visible and typed, its declared type, and the bounds
    /// and numeric rules on its operands.
    pub(super) fn inst(&mut self, v: ValueId) -> Result<()> {
        let inst = &self.f.value(v).inst;
        self.use_all(&inst.operands())?;
        let number = |s: Scalar| s != Scalar::Bool;
        let u = Ty::Scalar(Scalar::U32);
        let f = Ty::Scalar(Scalar::F32);
        match *inst {
            Inst::Const(_) => unreachable!("a Def of a constant is rejected before"),
            Inst::Un(op, a) => {
                let s = match op {
                    UnOp::Neg => {
                        self.want_scalar(a, |s| s == Scalar::I32, "neg's operand", "i32")?
                    }
                    UnOp::Not => self.want_scalar(
                        a,
                        |s| s != Scalar::F32,
                        "not's operand",
                        "a bool or an integer",
                    )?,
                };
                self.result(v, Ty::Scalar(s), "the unary operation")?;
            }
            Inst::Bin(op, a, b) => self.bin(v, op, a, b)?,
            Inst::Select(c, a, b) => {
                self.want(c, Ty::Scalar(Scalar::Bool), "select's condition")?;
                let s = self.want_scalar(a, |_| true, "select's first choice", "a scalar")?;
                self.want(b, Ty::Scalar(s), "select's second choice")?;
                self.result(v, Ty::Scalar(s), "select")?;
            }
            Inst::Floor(a) | Inst::Sqrt(a) => {
                self.want(a, f, "the operand of floor or sqrt")?;
                self.result(v, f, "floor or sqrt")?;
            }
            Inst::Fma(a, b, c) => {
                for x in [a, b, c] {
                    self.want(x, f, "an operand of fma")?;
                }
                self.result(v, f, "fma")?;
            }
            Inst::UMin(a, b) => {
                self.want(a, u, "umin's first operand")?;
                self.want(b, u, "umin's second operand")?;
                self.result(v, u, "umin")?;
            }
            Inst::Convert(to, a) => {
                let from = self.want_scalar(a, number, "convert's operand", "a number")?;
                let ok = match (from, to) {
                    (Scalar::I32 | Scalar::U32, Scalar::F32) => true,
                    (Scalar::F32, Scalar::I32 | Scalar::U32) => {
                        self.conversion_guarded(a)?;
                        true
                    }
                    _ => false,
                };
                if !ok {
                    return Err(self.type_error(format!(
                        "convert<{to}> of %{} ({from}): only integers to f32 and f32 to integers convert",
                        a.0
                    )));
                }
                self.result(v, Ty::Scalar(to), "convert")?;
            }
            Inst::Bitcast(to, a) => {
                self.want_scalar(a, number, "bitcast's operand", "a non-bool scalar")?;
                if to == Scalar::Bool {
                    return Err(self.type_error("bitcast to bool".to_string()));
                }
                self.result(v, Ty::Scalar(to), "bitcast")?;
            }
            Inst::Splat(n, a) => {
                let s = self.want_scalar(a, |_| true, "splat's operand", "a scalar")?;
                self.result(v, Ty::Vector(s, n), "splat")?;
            }
            Inst::Extract(vec, i) => {
                let (s, n) = self.vector(vec, "extract's vector")?;
                self.want(i, u, "extract's index")?;
                self.result(v, Ty::Scalar(s), "extract")?;
                self.in_range(i, n, "extract")?;
            }
            Inst::Insert(vec, i, x) => {
                let (s, n) = self.vector(vec, "insert's vector")?;
                self.want(i, u, "insert's index")?;
                self.want(x, Ty::Scalar(s), "insert's element")?;
                self.result(v, Ty::Vector(s, n), "insert")?;
                self.in_range(i, n, "insert")?;
            }
            Inst::Load(l) => {
                self.local_exists(l)?;
                self.read_local(l)?;
                self.result(v, self.f.local(l).ty, "load")?;
            }
            Inst::LoadElem(l, i) => {
                let (s, n) = self.array_local(l, "element load")?;
                self.read_local(l)?;
                self.want(i, u, "an element load's index")?;
                self.result(v, Ty::Scalar(s), "an element load")?;
                self.in_range(i, n, "load")?;
            }
            Inst::InputLen(_) | Inst::InvocationId(_) => self.result(v, u, "the built-in")?,
            Inst::InputLoad(buffer, i) | Inst::InputLoadInRange(buffer, i) => {
                self.want(i, u, "an input load's index")?;
                if !matches!(self.ty(v), Ty::Scalar(_)) {
                    return Err(self.type_error(format!("input load %{} is not a scalar", v.0)));
                }
                // A load in range was proven so on the IR, from the kernel's facts (lalo_ir::range); the
                // form does not carry them to prove it again.
                if matches!(self.f.value(v).inst, Inst::InputLoad(..)) {
                    self.input_index(buffer, i)?;
                }
            }
            Inst::Uniform(_) => {
                if !matches!(self.ty(v), Ty::Scalar(s) if number(s)) {
                    return Err(self.type_error(format!(
                        "uniform word %{} is declared {}, not a u32, i32 or f32",
                        v.0,
                        self.ty(v)
                    )));
                }
            }
            Inst::ScratchLoad(i) => {
                self.want(i, u, "a scratch load's index")?;
                self.result(v, u, "a scratch load")?;
                self.scratch_index(i)?;
            }
        }
        Ok(())
    }

    fn vector(&self, v: ValueId, role: &str) -> Result<(Scalar, u32)> {
        match self.ty(v) {
            Ty::Vector(s, n) => Ok((s, n)),
            t => Err(self.type_error(format!("{role} %{} is {t}, not a register vector", v.0))),
        }
    }

    fn bin(&self, v: ValueId, op: BinOp, a: ValueId, b: ValueId) -> Result<()> {
        use BinOp::*;
        let name = format!("{op:?}").to_lowercase();
        let (ok, expected): (fn(Scalar) -> bool, &str) = match op {
            Add | Sub | Mul | Div => (|s| s != Scalar::Bool, "a number"),
            Rem | Xor | Shl | Shr => (|s| matches!(s, Scalar::I32 | Scalar::U32), "an integer"),
            And | Or => (|s| s != Scalar::F32, "a bool or an integer"),
            Eq => (|_| true, "a scalar"),
            Ne => (|s| s != Scalar::F32, "not an f32 (floats use not(eq))"),
            Lt | Le | Gt | Ge => (
                |s| s != Scalar::Bool,
                "a number (bools are compared as u32)",
            ),
        };
        let s = self.want_scalar(a, ok, &format!("{name}'s first operand"), expected)?;
        let second = if matches!(op, Shl | Shr) {
            Scalar::U32
        } else {
            s
        };
        self.want(b, Ty::Scalar(second), &format!("{name}'s second operand"))?;
        let out = if matches!(op, Eq | Ne | Lt | Le | Gt | Ge) {
            Scalar::Bool
        } else {
            s
        };
        self.result(v, Ty::Scalar(out), &name)?;
        match op {
            Shl | Shr if !self.masked_shift(b) => Err(ValidateError::Numeric {
                what: format!(
                    "the shift amount %{} of {name} is not a constant below 32 or masked with 31",
                    b.0
                ),
                at: self.at(),
            }),
            Div | Rem if s != Scalar::F32 && !self.safe_divisor(b, s) => {
                Err(ValidateError::Numeric {
                    what: format!(
                        "the divisor %{} of {name} may be 0{}: it is not a safe constant or a select of 1",
                        b.0,
                        if s == Scalar::I32 { " or -1" } else { "" }
                    ),
                    at: self.at(),
                })
            }
            _ => Ok(()),
        }
    }
}
