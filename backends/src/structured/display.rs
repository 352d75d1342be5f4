//! A text dump of the structured form, for `lalo compile --emit structured` and for tests.

use super::{BinOp, Block, Function, Inst, Stmt, Ty, UnOp, ValueId};
use std::fmt::{self, Write};

impl fmt::Display for Ty {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Ty::Scalar(s) => write!(f, "{s}"),
            Ty::Vector(s, n) => write!(f, "vec{n}<{s}>"),
            Ty::Array(s, n) => write!(f, "array<{s}, {n}>"),
        }
    }
}

impl fmt::Display for Function {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "fn {} {{", self.name)?;
        for (i, l) in self.locals.iter().enumerate() {
            writeln!(f, "  local %l{i} {}: {}", l.name, l.ty)?;
        }
        let mut out = String::new();
        self.block(&mut out, &self.body, 1)?;
        f.write_str(&out)?;
        writeln!(f, "}}")
    }
}

impl Function {
    fn operand(&self, v: ValueId) -> String {
        match &self.value(v).inst {
            Inst::Const(l) => l.to_string(),
            _ => format!("%{}", v.0),
        }
    }

    fn inst(&self, inst: &Inst) -> String {
        let o = |v: &ValueId| self.operand(*v);
        match inst {
            Inst::Const(l) => l.to_string(),
            Inst::Un(op, a) => format!(
                "{} {}",
                match op {
                    UnOp::Neg => "neg",
                    UnOp::Not => "not",
                },
                o(a)
            ),
            Inst::Bin(op, a, b) => format!("{} {}, {}", bin_name(*op), o(a), o(b)),
            Inst::Select(c, a, b) => format!("select {}, {}, {}", o(c), o(a), o(b)),
            Inst::Floor(a) => format!("floor {}", o(a)),
            Inst::Sqrt(a) => format!("sqrt {}", o(a)),
            Inst::Fma(a, b, c) => format!("fma {}, {}, {}", o(a), o(b), o(c)),
            Inst::UMin(a, b) => format!("umin {}, {}", o(a), o(b)),
            Inst::Convert(to, a) => format!("convert<{to}> {}", o(a)),
            Inst::Bitcast(to, a) => format!("bitcast<{to}> {}", o(a)),
            Inst::Splat(n, a) => format!("splat<{n}> {}", o(a)),
            Inst::Extract(v, i) => format!("extract {}[{}]", o(v), o(i)),
            Inst::Insert(v, i, x) => format!("insert {}[{}] = {}", o(v), o(i), o(x)),
            Inst::Load(l) => format!("load %l{}", l.0),
            Inst::LoadElem(l, i) => format!("load %l{}[{}]", l.0, o(i)),
            Inst::InputLen(b) => format!("input_len {b}"),
            Inst::InputLoad(b, i) => format!("input {b}[{}]", o(i)),
            Inst::InputLoadInRange(b, i) => format!("input {b}[{}] in range", o(i)),
            Inst::Uniform(w) => format!("uniform {w}"),
            Inst::InvocationId(a) => format!("invocation_id.{}", a.name()),
            Inst::ScratchLoad(i) => format!("scratch[{}]", o(i)),
        }
    }

    fn block(&self, out: &mut String, b: &Block, depth: usize) -> fmt::Result {
        lalo_ir::stack::with_room(|| self.block_inner(out, b, depth))
    }

    fn block_inner(&self, out: &mut String, b: &Block, depth: usize) -> fmt::Result {
        let pad = "  ".repeat(depth);
        for s in b {
            match s {
                Stmt::Def(v) => {
                    let d = self.value(*v);
                    let name = d
                        .name
                        .as_deref()
                        .map(|n| format!(" ({n})"))
                        .unwrap_or_default();
                    writeln!(
                        out,
                        "{pad}%{}: {} = {}{name}",
                        v.0,
                        d.ty,
                        self.inst(&d.inst)
                    )?
                }
                Stmt::Store(l, v) => writeln!(out, "{pad}store %l{} = {}", l.0, self.operand(*v))?,
                Stmt::StoreElem(l, i, v) => writeln!(
                    out,
                    "{pad}store %l{}[{}] = {}",
                    l.0,
                    self.operand(*i),
                    self.operand(*v)
                )?,
                Stmt::Fill(l, v) => writeln!(out, "{pad}fill %l{} = {}", l.0, self.operand(*v))?,
                Stmt::ScratchStore(i, v) => writeln!(
                    out,
                    "{pad}scratch[{}] = {}",
                    self.operand(*i),
                    self.operand(*v)
                )?,
                Stmt::Output {
                    output,
                    index,
                    value,
                } => writeln!(
                    out,
                    "{pad}output {output}[{}] = {}",
                    self.operand(*index),
                    self.operand(*value)
                )?,
                Stmt::If { cond, then, els } => {
                    writeln!(out, "{pad}if {} {{", self.operand(*cond))?;
                    self.block(out, then, depth + 1)?;
                    if !els.is_empty() {
                        writeln!(out, "{pad}}} else {{")?;
                        self.block(out, els, depth + 1)?;
                    }
                    writeln!(out, "{pad}}}")?
                }
                Stmt::While { header, cond, body } => {
                    writeln!(out, "{pad}loop {{")?;
                    self.block(out, header, depth + 1)?;
                    writeln!(out, "{pad}  break unless {}", self.operand(*cond))?;
                    self.block(out, body, depth + 1)?;
                    writeln!(out, "{pad}}}")?
                }
                Stmt::Return => writeln!(out, "{pad}return")?,
            }
        }
        Ok(())
    }
}

fn bin_name(op: BinOp) -> &'static str {
    match op {
        BinOp::Add => "add",
        BinOp::Sub => "sub",
        BinOp::Mul => "mul",
        BinOp::Div => "div",
        BinOp::Rem => "rem",
        BinOp::And => "and",
        BinOp::Or => "or",
        BinOp::Xor => "xor",
        BinOp::Shl => "shl",
        BinOp::Shr => "shr",
        BinOp::Eq => "eq",
        BinOp::Ne => "ne",
        BinOp::Lt => "lt",
        BinOp::Le => "le",
        BinOp::Gt => "gt",
        BinOp::Ge => "ge",
    }
}
