//! Checks that a structured form keeps the promises its printers rely on without re-checking: values defined
//! before use and in scope, operand and slot types, locals written before they are read, accesses kept in
//! range by the bounds policy, the numeric rules expanded, and `return` only where a printer can end a block.
//!
//! Run after every build in debug builds and on `--verify-each`; linear in the size of the function.

use super::{Block, Function, Inst, LocalId, Stmt, Ty, ValueId};
use lalo_ir::{BoundsPolicy, Literal, Scalar};
use std::collections::HashSet;

mod error;
mod insts;
mod rules;

pub use error::ValidateError;

type Result<T> = std::result::Result<T, ValidateError>;

/// Checks the invariants of the structured form `f`, built under `bounds`.
pub fn validate(f: &Function, bounds: BoundsPolicy) -> Result<()> {
    let mut c = Checker {
        f,
        bounds,
        visible: vec![false; f.values.len()],
        defined: vec![false; f.values.len()],
        written: vec![false; f.locals.len()],
        written_log: Vec::new(),
        path: Vec::new(),
    };
    c.declarations()?;
    c.stmts(&f.body, "body", false)?;
    Ok(())
}

struct Checker<'f> {
    f: &'f Function,
    bounds: BoundsPolicy,
    /// Whether each value's definition is visible at the statement being checked.
    visible: Vec<bool>,
    /// Whether each value has been defined (anywhere so far).
    defined: Vec<bool>,
    /// Whether each local has been written whole on every path to the statement being checked.
    written: Vec<bool>,
    /// Locals marked written, in order, so that an `if` arm's or a loop body's writes can be undone.
    written_log: Vec<LocalId>,
    /// The statement being checked: its block's label and index, outermost first.
    path: Vec<(&'static str, usize)>,
}

impl Checker<'_> {
    fn at(&self) -> String {
        let mut s = String::new();
        for (i, (label, n)) in self.path.iter().enumerate() {
            if i > 0 {
                s.push('.');
            }
            s.push_str(&format!("{label}[{n}]"));
        }
        s
    }

    fn type_error(&self, what: String) -> ValidateError {
        ValidateError::Type {
            what,
            at: self.at(),
        }
    }

    fn ty(&self, v: ValueId) -> Ty {
        self.f.ty(v)
    }

    fn const_of(&self, v: ValueId) -> Option<Literal> {
        match self.f.value(v).inst {
            Inst::Const(l) => Some(l),
            _ => None,
        }
    }

    /// Value and local types have storage, and constants have their literal's type.
    fn declarations(&self) -> Result<()> {
        let shape = |ty: Ty, at: String| match ty {
            Ty::Vector(_, n) if !(2..=4).contains(&n) => Err(ValidateError::BadShape {
                ty,
                why: "a register vector has 2 to 4 elements",
                at,
            }),
            Ty::Array(_, n) if n <= 4 => Err(ValidateError::BadShape {
                ty,
                why: "a vector of at most 4 elements is a scalar or a register vector",
                at,
            }),
            _ => Ok(()),
        };
        for (i, d) in self.f.values.iter().enumerate() {
            shape(d.ty, format!("values[%{i}]"))?;
            if let Inst::Const(l) = d.inst {
                if d.ty != Ty::Scalar(l.scalar()) {
                    return Err(ValidateError::Type {
                        what: format!("constant {l} is declared {}", d.ty),
                        at: format!("values[%{i}]"),
                    });
                }
            }
        }
        for (i, l) in self.f.locals.iter().enumerate() {
            shape(l.ty, format!("locals[%l{i}]"))?;
        }
        Ok(())
    }

    // ---- blocks and statements ---------------------------------------------------------------------

    /// Checks block `b`, labelled `label` in paths, and returns whether it always ends in a `return` and
    /// the values it defines (still visible, so that a loop's condition can read its header's).
    fn stmts(
        &mut self,
        b: &Block,
        label: &'static str,
        in_loop: bool,
    ) -> Result<(bool, Vec<ValueId>)> {
        lalo_ir::stack::with_room(|| self.stmts_inner(b, label, in_loop))
    }

    fn stmts_inner(
        &mut self,
        b: &Block,
        label: &'static str,
        in_loop: bool,
    ) -> Result<(bool, Vec<ValueId>)> {
        let mut defs = Vec::new();
        let mut diverges = false;
        for (i, s) in b.iter().enumerate() {
            self.path.push((label, i));
            diverges = self.stmt(s, i + 1 == b.len(), in_loop, &mut defs)?;
            self.path.pop();
        }
        Ok((diverges, defs))
    }

    /// Hides the definitions of a block that has closed.
    fn hide(&mut self, defs: Vec<ValueId>) {
        for v in defs {
            self.visible[v.index()] = false;
        }
    }

    /// Checks a block that closes: its definitions are not visible after it.
    fn closed(&mut self, b: &Block, label: &'static str, in_loop: bool) -> Result<bool> {
        let (diverges, defs) = self.stmts(b, label, in_loop)?;
        self.hide(defs);
        Ok(diverges)
    }

    /// Checks one statement; returns whether it always returns.
    fn stmt(
        &mut self,
        s: &Stmt,
        last: bool,
        in_loop: bool,
        defs: &mut Vec<ValueId>,
    ) -> Result<bool> {
        match s {
            Stmt::Def(v) => {
                self.exists(*v)?;
                let why = if matches!(self.f.value(*v).inst, Inst::Const(_)) {
                    Some("a constant is visible everywhere and never defined by a statement")
                } else if self.defined[v.index()] {
                    Some("is defined a second time")
                } else {
                    None
                };
                if let Some(why) = why {
                    return Err(ValidateError::BadDef {
                        value: *v,
                        why,
                        at: self.at(),
                    });
                }
                self.inst(*v)?;
                self.defined[v.index()] = true;
                self.visible[v.index()] = true;
                defs.push(*v);
            }
            Stmt::Store(l, v) => {
                self.local_exists(*l)?;
                self.use_value(*v)?;
                let want = self.f.local(*l).ty;
                if self.ty(*v) != want {
                    return Err(self.type_error(format!(
                        "store of %{} ({}) into %l{} of type {want}",
                        v.0,
                        self.ty(*v),
                        l.0
                    )));
                }
                self.write(*l);
            }
            Stmt::StoreElem(l, i, v) => {
                let (s, n) = self.array_local(*l, "store")?;
                self.read_local(*l)?;
                self.use_all(&[*i, *v])?;
                self.want(*i, Ty::Scalar(Scalar::U32), "the index of an element store")?;
                self.want(*v, Ty::Scalar(s), "the value of an element store")?;
                self.in_range(*i, n, "store")?;
            }
            Stmt::Fill(l, v) => {
                let (s, _) = self.array_local(*l, "fill")?;
                self.use_value(*v)?;
                self.want(*v, Ty::Scalar(s), "the value of a fill")?;
                self.write(*l);
            }
            Stmt::ScratchStore(i, v) => {
                self.use_all(&[*i, *v])?;
                self.want(*i, Ty::Scalar(Scalar::U32), "the index of a scratch store")?;
                self.want(*v, Ty::Scalar(Scalar::U32), "the word of a scratch store")?;
                self.scratch_index(*i)?;
            }
            Stmt::Output { index, value, .. } => {
                self.use_all(&[*index, *value])?;
                self.want(*index, Ty::Scalar(Scalar::U32), "an output's index")?;
                if !matches!(self.ty(*value), Ty::Scalar(_)) {
                    return Err(self.type_error(format!(
                        "an output's value %{} is {}, not a scalar",
                        value.0,
                        self.ty(*value)
                    )));
                }
            }
            Stmt::If { cond, then, els } => {
                self.use_value(*cond)?;
                self.want(*cond, Ty::Scalar(Scalar::Bool), "an if's condition")?;
                let mark = self.written_log.len();
                let then_returns = self.closed(then, "then", false)?;
                let then_wrote = self.undo_writes(mark);
                let else_returns = self.closed(els, "else", false)?;
                let else_wrote = self.undo_writes(mark);
                // After the `if`, a local is written if every arm that falls through wrote it.
                let after: Vec<LocalId> = match (then_returns, else_returns) {
                    (true, true) => Vec::new(),
                    (true, false) => else_wrote,
                    (false, true) => then_wrote,
                    (false, false) => {
                        let t: HashSet<LocalId> = then_wrote.into_iter().collect();
                        else_wrote.into_iter().filter(|l| t.contains(l)).collect()
                    }
                };
                for l in after {
                    self.write(l);
                }
                return Ok(then_returns && else_returns);
            }
            Stmt::While { header, cond, body } => {
                let (_, header_defs) = self.stmts(header, "header", true)?;
                self.use_value(*cond)?;
                self.want(*cond, Ty::Scalar(Scalar::Bool), "a loop's condition")?;
                // The body may run no time: what it writes is not written after the loop.
                let mark = self.written_log.len();
                self.closed(body, "loop", true)?;
                self.undo_writes(mark);
                self.hide(header_defs);
            }
            Stmt::Return => {
                let why = if !last {
                    Some("is not the last statement of its block")
                } else if in_loop {
                    Some("is directly in a loop's header or body, where the loop's branch would follow it")
                } else {
                    None
                };
                if let Some(why) = why {
                    return Err(ValidateError::MisplacedReturn { why, at: self.at() });
                }
                return Ok(true);
            }
        }
        Ok(false)
    }

    // ---- locals ------------------------------------------------------------------------------------

    fn local_exists(&self, l: LocalId) -> Result<()> {
        if l.index() < self.f.locals.len() {
            Ok(())
        } else {
            Err(ValidateError::NoSuchLocal {
                local: l,
                count: self.f.locals.len(),
                at: self.at(),
            })
        }
    }

    /// The element type and length of array local `l`.
    fn array_local(&self, l: LocalId, what: &str) -> Result<(Scalar, u32)> {
        self.local_exists(l)?;
        match self.f.local(l).ty {
            Ty::Array(s, n) => Ok((s, n)),
            t => Err(self.type_error(format!(
                "{what} of %l{} of type {t}, which is not an array local",
                l.0
            ))),
        }
    }

    fn write(&mut self, l: LocalId) {
        if !self.written[l.index()] {
            self.written[l.index()] = true;
            self.written_log.push(l);
        }
    }

    /// Forgets the writes logged since `mark`; returns them.
    fn undo_writes(&mut self, mark: usize) -> Vec<LocalId> {
        let undone = self.written_log.split_off(mark);
        for l in &undone {
            self.written[l.index()] = false;
        }
        undone
    }

    fn read_local(&self, l: LocalId) -> Result<()> {
        if self.written[l.index()] {
            Ok(())
        } else {
            Err(ValidateError::Uninitialized {
                local: l,
                name: self.f.local(l).name.clone(),
                at: self.at(),
            })
        }
    }

    // ---- values ------------------------------------------------------------------------------------

    fn exists(&self, v: ValueId) -> Result<()> {
        if v.index() < self.f.values.len() {
            Ok(())
        } else {
            Err(ValidateError::NoSuchValue {
                value: v,
                count: self.f.values.len(),
                at: self.at(),
            })
        }
    }

    /// `v` is an operand here: it exists and is a constant or visible.
    fn use_value(&self, v: ValueId) -> Result<()> {
        self.exists(v)?;
        if self.visible[v.index()] || self.const_of(v).is_some() {
            Ok(())
        } else {
            Err(ValidateError::NotInScope {
                value: v,
                at: self.at(),
            })
        }
    }

    fn use_all(&self, vs: &[ValueId]) -> Result<()> {
        vs.iter().try_for_each(|&v| self.use_value(v))
    }

    /// `v`, the `role` of an operation, has type `ty`.
    fn want(&self, v: ValueId, ty: Ty, role: &str) -> Result<()> {
        if self.ty(v) == ty {
            Ok(())
        } else {
            Err(self.type_error(format!("{role} %{} is {}, expected {ty}", v.0, self.ty(v))))
        }
    }

    /// `v`, the `role` of an operation, is a scalar accepted by `ok`, described as `expected`.
    fn want_scalar(
        &self,
        v: ValueId,
        ok: impl Fn(Scalar) -> bool,
        role: &str,
        expected: &str,
    ) -> Result<Scalar> {
        match self.ty(v) {
            Ty::Scalar(s) if ok(s) => Ok(s),
            t => Err(self.type_error(format!("{role} %{} is {t}, expected {expected}", v.0))),
        }
    }

    /// The value `v` of an instruction has the declared type `ty`.
    fn result(&self, v: ValueId, ty: Ty, what: &str) -> Result<()> {
        let declared = self.ty(v);
        if declared == ty {
            Ok(())
        } else {
            Err(self.type_error(format!(
                "%{} = {what} is declared {declared}, but {what} gives {ty}",
                v.0
            )))
        }
    }
}

#[cfg(test)]
mod tests;
