//! The canonical printer of the `.lalo` format.
//!
//! Layout: two-space indentation, one `let` per line, `if` arms and `while` condition and body as
//! indented blocks, everything else inline. Every binder in the printed text gets a name of its own
//! (its variable's name, or that name with a `_N` suffix), so the text never depends on shadowing and
//! printing the parsed text again gives the same names: printing is idempotent.

use super::{is_identifier, is_reserved};
use crate::expr::{Expr, ExprId, VarId};
use crate::module::{Kernel, Module, ScratchLayout};
use std::collections::{HashMap, HashSet};
use std::fmt::Write;

/// Prints a module: its kernels in order, separated by blank lines.
pub fn print_module(m: &Module) -> String {
    let mut out = String::new();
    for (i, k) in m.kernels.iter().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        out.push_str(&print_kernel(k));
    }
    out
}

/// Prints one kernel: header, declarations and body.
pub fn print_kernel(k: &Kernel) -> String {
    let mut p = Printer::new(k);
    let _ = write!(p.out, "kernel {} dims({})", k.name, k.grid.dims);
    match k.grid.default {
        Some((w, 1)) if k.grid.dims == 1 => {
            let _ = write!(p.out, " grid({w})");
        }
        Some((w, h)) => {
            let _ = write!(p.out, " grid({w}, {h})");
        }
        None => {}
    }
    p.out.push_str(" {\n");
    for input in &k.inputs {
        let fact = match input.min_len {
            0 => String::new(),
            n => format!(" min_len {n}"),
        };
        let _ = match input.default_len {
            Some(n) => writeln!(
                p.out,
                "  input {}: [{}; {n}]{fact};",
                input.name, input.elem
            ),
            None => writeln!(p.out, "  input {}: [{}]{fact};", input.name, input.elem),
        };
    }
    for param in &k.params {
        let _ = writeln!(p.out, "  param {}: {};", param.name, param.ty);
    }
    for output in &k.outputs {
        let _ = writeln!(p.out, "  output {}: {};", output.name, output.elem);
    }
    if let Some(s) = k.scratch {
        // Thread-major is the default and stays unwritten, so text from before layouts reads the same.
        let layout = match s.layout {
            ScratchLayout::ThreadMajor => "",
            ScratchLayout::Interleaved => " interleaved",
            ScratchLayout::Workgroup => " workgroup",
        };
        let _ = writeln!(
            p.out,
            "  scratch: [{}; {}]{layout};",
            s.elem, s.per_invocation
        );
    }
    if !k.inputs.is_empty() || !k.params.is_empty() || !k.outputs.is_empty() || k.scratch.is_some()
    {
        p.out.push('\n');
    }
    p.indent = 1;
    p.block(k.body);
    p.out.push_str("}\n");
    p.out
}

/// Prints one expression of `k` (for messages); binders outside `e` print by their own names.
pub fn print_expr(k: &Kernel, e: ExprId) -> String {
    let mut p = Printer::new(k);
    p.expr(e);
    p.out
}

struct Printer<'k> {
    k: &'k Kernel,
    out: String,
    /// Indentation level (two spaces each) of the lines being written.
    indent: usize,
    /// Printed names of the binders in scope, innermost last, by variable.
    scope: HashMap<VarId, Vec<String>>,
    /// Names already given to a binder in this printing.
    issued: HashSet<String>,
    /// Every variable name of the kernel (made printable), which a `_N` suffix must not collide with.
    taken: HashSet<String>,
}

/// A variable name made into an identifier that the parser reads back (normally the name itself).
fn printable(name: &str) -> String {
    if is_identifier(name) {
        return name.to_string();
    }
    let mut s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if !s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_') {
        s.insert(0, 'v');
    }
    if is_reserved(&s) {
        s.push('_');
    }
    s
}

impl<'k> Printer<'k> {
    fn new(k: &'k Kernel) -> Printer<'k> {
        Printer {
            k,
            out: String::new(),
            indent: 0,
            scope: HashMap::new(),
            issued: HashSet::new(),
            taken: k.vars.iter().map(|(_, v)| printable(&v.name)).collect(),
        }
    }

    fn var_name(&self, v: VarId) -> String {
        self.k
            .vars
            .get(v)
            .map_or_else(|| format!("v{}", v.index()), |var| printable(&var.name))
    }

    /// A name for a new binder of `v`: its own name, or the first free `name_N`.
    fn fresh(&mut self, v: VarId) -> String {
        let base = self.var_name(v);
        let name = if !self.issued.contains(&base) {
            base
        } else {
            (1u64..)
                .map(|i| format!("{base}_{i}"))
                .find(|n| !self.taken.contains(n) && !self.issued.contains(n))
                .expect("some suffix is free")
        };
        self.issued.insert(name.clone());
        name
    }

    fn bind(&mut self, v: VarId, name: String) {
        self.scope.entry(v).or_default().push(name);
    }

    fn unbind(&mut self, v: VarId) {
        if let Some(names) = self.scope.get_mut(&v) {
            names.pop();
        }
    }

    fn pad(&mut self) {
        for _ in 0..self.indent {
            self.out.push_str("  ");
        }
    }

    /// Writes `e` as indented lines: its chain of lets, one per line, then its final expression.
    fn block(&mut self, e: ExprId) {
        let mut e = e;
        let mut bound = Vec::new();
        while let Some(&Expr::Let { var, value, body }) = self.k.exprs.get(e) {
            let name = self.fresh(var);
            self.pad();
            let _ = write!(self.out, "let {name} = ");
            self.expr(value);
            self.out.push_str(";\n");
            self.bind(var, name);
            bound.push(var);
            e = body;
        }
        self.pad();
        self.expr(e);
        self.out.push('\n');
        for v in bound.into_iter().rev() {
            self.unbind(v);
        }
    }

    /// Writes `{`, then `e` as a block one level deeper, then `}` on a line of its own.
    fn braced(&mut self, e: ExprId) {
        self.out.push_str("{\n");
        self.indent += 1;
        self.block(e);
        self.indent -= 1;
        self.pad();
        self.out.push('}');
    }

    fn list(&mut self, items: &[ExprId]) {
        for (i, &x) in items.iter().enumerate() {
            if i > 0 {
                self.out.push_str(", ");
            }
            self.expr(x);
        }
    }

    fn call(&mut self, name: &str, args: &[ExprId]) {
        self.out.push_str(name);
        self.out.push('(');
        self.list(args);
        self.out.push(')');
    }

    fn expr(&mut self, e: ExprId) {
        crate::stack::with_room(|| self.expr_inner(e))
    }

    fn expr_inner(&mut self, e: ExprId) {
        let k = self.k;
        let Some(node) = k.exprs.get(e) else {
            let _ = write!(self.out, "<invalid node {}>", e.index());
            return;
        };
        match node {
            Expr::Const(l) => {
                let _ = write!(self.out, "{l}");
            }
            Expr::Var(v) => {
                let name = match self.scope.get(v).and_then(|s| s.last()) {
                    Some(n) => n.clone(),
                    None => self.var_name(*v),
                };
                self.out.push_str(&name);
            }
            Expr::Let { .. } => self.braced(e),
            Expr::Tuple(items) => {
                self.out.push('(');
                self.list(items);
                if items.len() == 1 {
                    self.out.push(',');
                }
                self.out.push(')');
            }
            Expr::Proj { tuple, index } => {
                self.expr(*tuple);
                let _ = write!(self.out, ".{index}");
            }
            Expr::Prim { op, args } => self.call(op.name(), args),
            Expr::Cast { to, arg } => self.call(&format!("cast<{to}>"), &[*arg]),
            Expr::Bitcast { to, arg } => self.call(&format!("bitcast<{to}>"), &[*arg]),
            Expr::Cond { cond, then, els } => {
                self.out.push_str("if ");
                self.expr(*cond);
                self.out.push(' ');
                self.braced(*then);
                self.out.push_str(" else ");
                self.braced(*els);
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => {
                let name = self.fresh(*state);
                let _ = write!(self.out, "while {name} = ");
                self.expr(*init);
                self.out.push(' ');
                self.bind(*state, name);
                self.braced(*cond);
                self.out.push_str(" do ");
                self.braced(*body);
                self.unbind(*state);
            }
            Expr::Load { buffer, index } => {
                match k.inputs.get(*buffer as usize) {
                    Some(input) => self.out.push_str(&input.name),
                    None => {
                        let _ = write!(self.out, "<missing input {buffer}>");
                    }
                }
                self.out.push('[');
                self.expr(*index);
                self.out.push(']');
            }
            Expr::Param(i) => match k.params.get(*i as usize) {
                Some(p) => {
                    let _ = write!(self.out, "${}", p.name);
                }
                None => {
                    let _ = write!(self.out, "$<missing parameter {i}>");
                }
            },
            Expr::GlobalId(a) => {
                let _ = write!(self.out, "global_id.{}", a.name());
            }
            Expr::GridSize(a) => {
                let _ = write!(self.out, "grid_size.{}", a.name());
            }
            Expr::Len(buffer) => match k.inputs.get(*buffer as usize) {
                Some(input) => {
                    let _ = write!(self.out, "len({})", input.name);
                }
                None => {
                    let _ = write!(self.out, "len(<missing input {buffer}>)");
                }
            },
            Expr::VecFill { len, value } => self.call(&format!("vec_fill<{len}>"), &[*value]),
            Expr::VecIndex { vec, index } => self.call("vec_index", &[*vec, *index]),
            Expr::VecWrite { vec, index, value } => self.call("vec_write", &[*vec, *index, *value]),
            Expr::TokenStart => self.out.push_str("token_start"),
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => self.call(&format!("scratch_load<{elem}>"), &[*token, *offset]),
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => self.call("scratch_store", &[*token, *offset, *value]),
        }
    }
}
