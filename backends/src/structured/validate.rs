//! Checks that a structured form keeps the promises its printers rely on without re-checking: values defined
//! before use and in scope, operand and slot types, locals written before they are read, accesses kept in
//! range by the bounds policy, the numeric rules expanded, and `return` only where a printer can end a block.
//!
//! Run after every build in debug builds and on `--verify-each`; linear in the size of the function.

use super::{BinOp, Block, Function, Inst, LocalId, Stmt, Ty, UnOp, ValueId};
use crate::layout::SCRATCH_BASE_WORD;
use lalo_ir::{BoundsPolicy, Literal, Scalar};
use std::collections::HashSet;

/// Why a structured form breaks an invariant of the form; `at` is the statement's path, e.g.
/// `body[7].else[2]`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ValidateError {
    /// An operand or a statement names a value the function does not have.
    #[error("{at}: %{} names no value (the function has {count})", value.0)]
    NoSuchValue {
        /// The value named.
        value: ValueId,
        /// How many values the function has.
        count: usize,
        /// Where.
        at: String,
    },
    /// A statement or an instruction names a local the function does not have.
    #[error("{at}: %l{} names no local (the function has {count})", local.0)]
    NoSuchLocal {
        /// The local named.
        local: LocalId,
        /// How many locals the function has.
        count: usize,
        /// Where.
        at: String,
    },
    /// A value used where no definition of it is visible: before its `Def`, or outside the block that
    /// defines it and the blocks nested there.
    #[error("{at}: %{} is used where it is not defined (before its definition, or outside the block that defines it)", value.0)]
    NotInScope {
        /// The value used.
        value: ValueId,
        /// Where.
        at: String,
    },
    /// A `Def` of a value already defined, or of a constant (constants are visible everywhere).
    #[error("{at}: %{}: {why}", value.0)]
    BadDef {
        /// The value.
        value: ValueId,
        /// What is wrong.
        why: &'static str,
        /// Where.
        at: String,
    },
    /// An operand, a result or a stored value of a type the instruction or statement does not take.
    #[error("{at}: {what}")]
    Type {
        /// The operand and the types involved.
        what: String,
        /// Where (`values` or `locals` for a declaration).
        at: String,
    },
    /// A type with no storage in the form: a vector of other than 2..=4 elements, an array of at most 4.
    #[error("{at}: {ty} is not a type of the structured form ({why})")]
    BadShape {
        /// The type.
        ty: Ty,
        /// Why not.
        why: &'static str,
        /// The value or local declared with it.
        at: String,
    },
    /// A vector or array access whose index the bounds policy does not keep in range.
    #[error("{at}: {what} of {len} elements at index {index} is not kept in range under the {} bounds policy", policy.name())]
    OutOfBounds {
        /// The access (`extract`, `insert`, `load`, `store`).
        what: &'static str,
        /// The index: a constant, or the value.
        index: String,
        /// The element count.
        len: u32,
        /// The policy the form was built under.
        policy: BoundsPolicy,
        /// Where.
        at: String,
    },
    /// An input buffer read whose index is not clamped below the buffer's length.
    #[error("{at}: input {buffer}[%{}] is not clamped to the buffer's last element (umin of the index and input_len - 1)", index.0)]
    InputIndex {
        /// The buffer.
        buffer: u32,
        /// The index value.
        index: ValueId,
        /// Where.
        at: String,
    },
    /// A scratch access whose index is not made relative to the dispatch's scratch base.
    #[error("{at}: scratch index %{} is not relative to the dispatch's scratch base (sub of an offset and uniform {SCRATCH_BASE_WORD})", index.0)]
    ScratchIndex {
        /// The index value.
        index: ValueId,
        /// Where.
        at: String,
    },
    /// A local read before every path to the read has written it whole (a SPIR-V local starts undefined).
    #[error("{at}: %l{} ({name}) is read before every path to here has written it", local.0)]
    Uninitialized {
        /// The local.
        local: LocalId,
        /// Its name.
        name: String,
        /// Where.
        at: String,
    },
    /// A `return` that is not the last statement of its block, or that is directly in a loop's header or
    /// body, where a printer appends the loop's branch after it.
    #[error("{at}: return {why}")]
    MisplacedReturn {
        /// What is wrong.
        why: &'static str,
        /// Where.
        at: String,
    },
    /// An operation left with an operand a numeric rule of the form excludes: an unmasked shift amount, a
    /// divisor that may be 0 (or -1), a float-to-int conversion of a value not replaced when out of range.
    #[error("{at}: {what}")]
    Numeric {
        /// The rule broken.
        what: String,
        /// Where.
        at: String,
    },
}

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

    /// Checks the instruction defining `v`: operands visible and typed, its declared type, and the bounds
    /// and numeric rules on its operands.
    fn inst(&mut self, v: ValueId) -> Result<()> {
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
            Inst::InputLoad(buffer, i) => {
                self.want(i, u, "an input load's index")?;
                if !matches!(self.ty(v), Ty::Scalar(_)) {
                    return Err(self.type_error(format!("input load %{} is not a scalar", v.0)));
                }
                self.input_index(buffer, i)?;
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

    // ---- the rules of the form ---------------------------------------------------------------------

    /// A shift amount: a constant below 32, or something masked with 31.
    fn masked_shift(&self, b: ValueId) -> bool {
        match self.f.value(b).inst {
            Inst::Const(Literal::U32(c)) => c < 32,
            Inst::Bin(BinOp::And, _, m) => {
                matches!(self.const_of(m), Some(Literal::U32(c)) if c <= 31)
            }
            _ => false,
        }
    }

    /// An integer divisor that is never 0 (nor -1, for `i32`): a constant, or `select(bad, 1, y)`.
    fn safe_divisor(&self, d: ValueId, s: Scalar) -> bool {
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
    fn conversion_guarded(&self, a: ValueId) -> Result<()> {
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
    fn in_range(&self, i: ValueId, len: u32, what: &'static str) -> Result<()> {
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
    fn input_index(&self, buffer: u32, i: ValueId) -> Result<()> {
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
    fn scratch_index(&self, i: ValueId) -> Result<()> {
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

#[cfg(test)]
mod tests;
