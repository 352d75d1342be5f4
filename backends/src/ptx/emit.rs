//! The printer: registers for values and locals, one instruction sequence per [`Inst`] and [`Stmt`].

use super::{ArrayStorage, PtxOptions};
use crate::structured::{
    BinOp, Block, Function, Inst, LocalId, StatementIds, Stmt, Ty, UnOp, ValueId,
};
use lalo_ir::{Axis, Kernel, Scalar};
use std::fmt::Write;

/// Where a value lives.
#[derive(Clone, Debug)]
enum Repr {
    /// One `.b32` register per element (a scalar has one).
    Regs(Vec<String>),
    /// A whole array, copied into the `.local` array `sym` of its own when it was loaded.
    Array { sym: String },
}

/// Where a local lives.
#[derive(Clone, Debug)]
enum LocalRepr {
    Regs(Vec<String>),
    Array { sym: String, len: u32 },
}

pub(super) struct Printer<'a> {
    k: &'a Kernel,
    f: &'a Function,
    body: String,
    decls: String,
    regs: u32,
    addrs: u32,
    preds: u32,
    labels: u32,
    arrays: u32,
    vals: Vec<Option<Repr>>,
    locals: Vec<LocalRepr>,
    params: String,
    inputs: Vec<(String, String)>,
    outputs: Vec<String>,
    scratch: Option<String>,
    /// The scratch's state space: `global` (a parameter's buffer) or `shared` (workgroup-stack).
    scratch_space: &'static str,
    /// Array locals as per-element registers ([`ArrayStorage::Registers`]).
    arrays_in_registers: bool,
    /// With line info: each statement's `.loc` line is its number plus one.
    lines: Option<StatementIds>,
}

/// The PTX type of arithmetic and comparisons on `s` (bools are `.b32` 0 or 1).
fn ty(s: Scalar) -> &'static str {
    match s {
        Scalar::I32 => "s32",
        Scalar::F32 => "f32",
        Scalar::U32 | Scalar::Bool => "u32",
    }
}

/// Elements of a value or local of type `t` held in registers.
fn elems(t: Ty) -> u32 {
    match t {
        Ty::Scalar(_) => 1,
        Ty::Vector(_, n) | Ty::Array(_, n) => n,
    }
}

impl<'a> Printer<'a> {
    pub(super) fn new(k: &'a Kernel, f: &'a Function) -> Printer<'a> {
        Printer {
            k,
            f,
            body: String::new(),
            decls: String::new(),
            regs: 0,
            addrs: 0,
            preds: 0,
            labels: 0,
            arrays: 0,
            vals: vec![None; f.values.len()],
            locals: Vec::new(),
            params: String::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            scratch: None,
            scratch_space: "global",
            arrays_in_registers: false,
            lines: None,
        }
    }

    /// The whole module.
    pub(super) fn print(mut self, o: &PtxOptions) -> String {
        self.arrays_in_registers = o.arrays == ArrayStorage::Registers;
        if o.line_info {
            self.lines = Some(StatementIds::of(self.f));
        }
        let mut params = vec![".param .u64 p_params".to_string()];
        for i in 0..self.k.inputs.len() {
            params.push(format!(".param .u64 p_in{i}"));
            params.push(format!(".param .u32 p_in{i}_len"));
        }
        for i in 0..self.k.outputs.len() {
            params.push(format!(".param .u64 p_out{i}"));
        }
        if self.k.scratch.is_some_and(|s| !workgroup(&s)) {
            params.push(".param .u64 p_scratch".to_string());
        }
        self.entry();
        let f = self.f;
        self.block(&f.body);
        self.line("ret;");
        let mut out = String::new();
        let _ = writeln!(
            out,
            "// kernel `{}`, printed by lalo from its structured form",
            self.k.name
        );
        let _ = writeln!(out, ".version 8.0\n.target sm_{}\n.address_size 64\n", o.sm);
        if o.line_info {
            // One line per statement of the structured form, in preorder (`StatementIds`).
            let _ = writeln!(out, ".file 1 \"{}.structured\"\n", self.k.name);
        }
        let _ = writeln!(out, ".visible .entry {}(", self.k.name);
        let _ = writeln!(out, "\t{}\n)\n{{", params.join(",\n\t"));
        let _ = writeln!(out, "\t.reg .b32 %r<{}>;", self.regs + 1);
        let _ = writeln!(out, "\t.reg .b64 %rd<{}>;", self.addrs + 1);
        let _ = writeln!(out, "\t.reg .pred %p<{}>;", self.preds + 1);
        out.push_str(&self.decls);
        out.push_str(&self.body);
        out.push_str("}\n");
        out
    }

    fn line(&mut self, s: &str) {
        self.body.push('\t');
        self.body.push_str(s);
        self.body.push('\n');
    }

    fn reg(&mut self) -> String {
        self.regs += 1;
        format!("%r{}", self.regs)
    }

    fn addr(&mut self) -> String {
        self.addrs += 1;
        format!("%rd{}", self.addrs)
    }

    fn pred(&mut self) -> String {
        self.preds += 1;
        format!("%p{}", self.preds)
    }

    fn label(&mut self) -> String {
        self.labels += 1;
        format!("$L_{}", self.labels)
    }

    /// A `.local` array of `len` words.
    fn local_array(&mut self, name: &str, len: u32) -> String {
        self.arrays += 1;
        let sym = format!(
            "a{}_{}",
            self.arrays,
            name.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
        );
        let _ = writeln!(self.decls, "\t.local .align 4 .b32 {sym}[{len}];");
        sym
    }

    /// Reads the parameters, allocates the locals and materialises the constants (visible everywhere).
    fn entry(&mut self) {
        let global = |p: &mut Printer, param: &str| {
            let a = p.addr();
            p.line(&format!("ld.param.u64 {a}, [{param}];"));
            p.line(&format!("cvta.to.global.u64 {a}, {a};"));
            a
        };
        self.params = global(self, "p_params");
        for i in 0..self.k.inputs.len() {
            let ptr = global(self, &format!("p_in{i}"));
            let len = self.reg();
            self.line(&format!("ld.param.u32 {len}, [p_in{i}_len];"));
            self.inputs.push((ptr, len));
        }
        for i in 0..self.k.outputs.len() {
            let ptr = global(self, &format!("p_out{i}"));
            self.outputs.push(ptr);
        }
        match self.k.scratch {
            Some(s) if workgroup(&s) => {
                // One workgroup's slabs in shared memory (the CTA's).
                let words = s.workgroup_bytes() / 4;
                let _ = writeln!(self.decls, "\t.shared .align 4 .b32 scratch_wg[{words}];");
                let a = self.addr();
                self.line(&format!("mov.u64 {a}, scratch_wg;"));
                self.scratch = Some(a);
                self.scratch_space = "shared";
            }
            Some(_) => self.scratch = Some(global(self, "p_scratch")),
            None => {}
        }
        for l in 0..self.f.locals.len() {
            let local = &self.f.locals[l];
            let repr = match local.ty {
                Ty::Array(_, len) if !self.arrays_in_registers => {
                    let name = local.name.clone();
                    LocalRepr::Array {
                        sym: self.local_array(&name, len),
                        len,
                    }
                }
                t => LocalRepr::Regs((0..elems(t)).map(|_| self.reg()).collect()),
            };
            self.locals.push(repr);
        }
        for v in 0..self.f.values.len() {
            if let Inst::Const(lit) = self.f.values[v].inst {
                let r = self.reg();
                self.line(&format!("mov.b32 {r}, 0x{:08x};", lit.word()));
                self.vals[v] = Some(Repr::Regs(vec![r]));
            }
        }
    }

    fn regs_of(&self, v: ValueId) -> Vec<String> {
        match &self.vals[v.index()] {
            Some(Repr::Regs(r)) => r.clone(),
            other => {
                panic!("value {v:?} is used before its definition or as a whole array: {other:?}")
            }
        }
    }

    fn r(&self, v: ValueId) -> String {
        self.regs_of(v).swap_remove(0)
    }

    fn elem(&self, v: ValueId) -> Scalar {
        self.f.ty(v).elem()
    }

    /// `%rd = base + 4 * index` (`index` a `u32` register).
    fn word_addr(&mut self, base: &str, index: &str) -> String {
        let off = self.addr();
        self.line(&format!("mul.wide.u32 {off}, {index}, 4;"));
        let a = self.addr();
        self.line(&format!("add.s64 {a}, {base}, {off};"));
        a
    }

    /// The address of element `index` of the `.local` array `sym`.
    fn local_addr(&mut self, sym: &str, index: &str) -> String {
        let base = self.addr();
        self.line(&format!("mov.u64 {base}, {sym};"));
        self.word_addr(&base, index)
    }

    /// `d = p ? 1 : 0`.
    fn bool_of(&mut self, p: &str) -> String {
        let d = self.reg();
        self.line(&format!("selp.u32 {d}, 1, 0, {p};"));
        d
    }

    /// The predicate `c != 0` of a bool register.
    fn test(&mut self, c: &str) -> String {
        let p = self.pred();
        self.line(&format!("setp.ne.u32 {p}, {c}, 0;"));
        p
    }

    fn block(&mut self, b: &Block) {
        for s in b {
            self.stmt(s);
        }
    }

    /// The `.loc` of statement `s`, with line info.
    fn loc(&mut self, s: &Stmt) {
        if let Some(ids) = &self.lines {
            let line = ids.id(s) + 1;
            self.line(&format!(".loc 1 {line} 0"));
        }
    }

    fn stmt(&mut self, s: &Stmt) {
        self.loc(s);
        match s {
            Stmt::Def(v) => self.def(*v),
            Stmt::Store(l, v) => self.store(*l, *v),
            Stmt::StoreElem(l, i, x) => {
                let (i, x) = (self.r(*i), self.r(*x));
                match self.locals[l.index()].clone() {
                    LocalRepr::Array { sym, .. } => {
                        let a = self.local_addr(&sym, &i);
                        self.line(&format!("st.local.b32 [{a}], {x};"));
                    }
                    // Every element keeps its value but the one at `i`.
                    LocalRepr::Regs(rs) => {
                        for (e, r) in rs.iter().enumerate() {
                            let p = self.pred();
                            self.line(&format!("setp.eq.u32 {p}, {i}, {e};"));
                            self.line(&format!("selp.b32 {r}, {x}, {r}, {p};"));
                        }
                    }
                }
            }
            Stmt::Fill(l, x) => {
                let x = self.r(*x);
                match self.locals[l.index()].clone() {
                    LocalRepr::Array { sym, len } => {
                        for e in 0..len {
                            self.line(&format!("st.local.b32 [{sym}+{}], {x};", 4 * e));
                        }
                    }
                    LocalRepr::Regs(rs) => {
                        for d in rs {
                            self.line(&format!("mov.b32 {d}, {x};"));
                        }
                    }
                }
            }
            Stmt::ScratchStore(i, x) => {
                let (i, x) = (self.r(*i), self.r(*x));
                let base = self
                    .scratch
                    .clone()
                    .expect("a scratch store has a scratch buffer");
                let a = self.word_addr(&base, &i);
                let space = self.scratch_space;
                self.line(&format!("st.{space}.b32 [{a}], {x};"));
            }
            Stmt::Output {
                output,
                index,
                value,
            } => {
                let (i, x) = (self.r(*index), self.r(*value));
                let base = self.outputs[*output as usize].clone();
                let a = self.word_addr(&base, &i);
                self.line(&format!("st.global.b32 [{a}], {x};"));
            }
            Stmt::If { cond, then, els } => {
                let c = self.r(*cond);
                let p = self.test(&c);
                let (else_l, end_l) = (self.label(), self.label());
                self.line(&format!("@!{p} bra {else_l};"));
                self.block(then);
                self.loc(s);
                self.line(&format!("bra {end_l};"));
                self.body.push_str(&format!("{else_l}:\n"));
                self.block(els);
                self.body.push_str(&format!("{end_l}:\n"));
            }
            Stmt::While { header, cond, body } => {
                let (head_l, end_l) = (self.label(), self.label());
                self.body.push_str(&format!("{head_l}:\n"));
                self.block(header);
                self.loc(s);
                let c = self.r(*cond);
                let p = self.test(&c);
                self.line(&format!("@!{p} bra {end_l};"));
                self.block(body);
                self.loc(s);
                self.line(&format!("bra {head_l};"));
                self.body.push_str(&format!("{end_l}:\n"));
            }
            Stmt::Return => self.line("ret;"),
        }
    }

    fn store(&mut self, l: LocalId, v: ValueId) {
        match (self.locals[l.index()].clone(), self.vals[v.index()].clone()) {
            (LocalRepr::Regs(ds), Some(Repr::Regs(xs))) => {
                for (d, x) in ds.iter().zip(&xs) {
                    self.line(&format!("mov.b32 {d}, {x};"));
                }
            }
            (LocalRepr::Array { sym, len }, Some(Repr::Array { sym: from })) => {
                self.copy_array(&from, &sym, len)
            }
            (local, value) => unreachable!("store of {value:?} into {local:?}"),
        }
    }

    fn copy_array(&mut self, from: &str, to: &str, len: u32) {
        let r = self.reg();
        for e in 0..len {
            self.line(&format!("ld.local.b32 {r}, [{from}+{}];", 4 * e));
            self.line(&format!("st.local.b32 [{to}+{}], {r};", 4 * e));
        }
    }

    fn def(&mut self, v: ValueId) {
        let def = &self.f.values[v.index()];
        let out_ty = def.ty;
        let repr = match def.inst.clone() {
            Inst::Const(_) => return,
            Inst::Load(l) => match self.locals[l.index()].clone() {
                LocalRepr::Regs(xs) => {
                    let ds: Vec<String> = xs.iter().map(|_| self.reg()).collect();
                    for (d, x) in ds.iter().zip(&xs) {
                        self.line(&format!("mov.b32 {d}, {x};"));
                    }
                    Repr::Regs(ds)
                }
                LocalRepr::Array { sym, len } => {
                    let copy = self.local_array("copy", len);
                    self.copy_array(&sym, &copy, len);
                    Repr::Array { sym: copy }
                }
            },
            inst => Repr::Regs(self.inst(&inst, out_ty)),
        };
        self.vals[v.index()] = Some(repr);
    }

    /// The registers of an instruction's result, of type `out`.
    fn inst(&mut self, inst: &Inst, out: Ty) -> Vec<String> {
        match *inst {
            Inst::Const(_) | Inst::Load(_) => unreachable!("handled by def"),
            Inst::Un(op, a) => {
                let s = self.elem(a);
                self.map1(a, |p, d, x| match (op, s) {
                    (UnOp::Neg, _) => p.line(&format!("neg.s32 {d}, {x};")),
                    (UnOp::Not, Scalar::Bool) => p.line(&format!("xor.b32 {d}, {x}, 1;")),
                    (UnOp::Not, _) => p.line(&format!("not.b32 {d}, {x};")),
                })
            }
            Inst::Bin(op, a, b) => self.bin(op, a, b),
            Inst::Select(c, a, b) => {
                let c = self.r(c);
                let p = self.test(&c);
                let (xs, ys) = (self.regs_of(a), self.regs_of(b));
                let mut ds = Vec::new();
                for (x, y) in xs.iter().zip(&ys) {
                    let d = self.reg();
                    self.line(&format!("selp.b32 {d}, {x}, {y}, {p};"));
                    ds.push(d);
                }
                ds
            }
            Inst::Floor(a) => self.map1(a, |p, d, x| p.line(&format!("cvt.rmi.f32.f32 {d}, {x};"))),
            Inst::Sqrt(a) => self.map1(a, |p, d, x| p.line(&format!("sqrt.rn.f32 {d}, {x};"))),
            Inst::Fma(a, b, c) => {
                let (a, b, c) = (self.r(a), self.r(b), self.r(c));
                let d = self.reg();
                self.line(&format!("fma.rn.f32 {d}, {a}, {b}, {c};"));
                vec![d]
            }
            Inst::UMin(a, b) => {
                let (a, b) = (self.r(a), self.r(b));
                let d = self.reg();
                self.line(&format!("min.u32 {d}, {a}, {b};"));
                vec![d]
            }
            Inst::Convert(to, a) => {
                let from = self.elem(a);
                self.map1(a, |p, d, x| p.convert(d, x, from, to))
            }
            Inst::Bitcast(_, a) => self.map1(a, |p, d, x| p.line(&format!("mov.b32 {d}, {x};"))),
            Inst::Splat(n, x) => {
                let x = self.r(x);
                (0..n)
                    .map(|_| {
                        let d = self.reg();
                        self.line(&format!("mov.b32 {d}, {x};"));
                        d
                    })
                    .collect()
            }
            Inst::Extract(v, i) => {
                let (xs, i) = (self.regs_of(v), self.r(i));
                vec![self.select_elem(&xs, &i)]
            }
            Inst::Insert(v, i, x) => {
                let (xs, i, x) = (self.regs_of(v), self.r(i), self.r(x));
                let mut ds = Vec::new();
                for (e, old) in xs.iter().enumerate() {
                    let p = self.pred();
                    let d = self.reg();
                    self.line(&format!("setp.eq.u32 {p}, {i}, {e};"));
                    self.line(&format!("selp.b32 {d}, {x}, {old}, {p};"));
                    ds.push(d);
                }
                ds
            }
            Inst::LoadElem(l, i) => {
                let i = self.r(i);
                match self.locals[l.index()].clone() {
                    LocalRepr::Array { sym, .. } => {
                        let a = self.local_addr(&sym, &i);
                        let d = self.reg();
                        self.line(&format!("ld.local.b32 {d}, [{a}];"));
                        vec![d]
                    }
                    LocalRepr::Regs(rs) => vec![self.select_elem(&rs, &i)],
                }
            }
            Inst::InputLen(b) => {
                let d = self.reg();
                let len = self.inputs[b as usize].1.clone();
                self.line(&format!("mov.b32 {d}, {len};"));
                vec![d]
            }
            Inst::InputLoad(b, i) | Inst::InputLoadInRange(b, i) => {
                let (base, i) = (self.inputs[b as usize].0.clone(), self.r(i));
                let a = self.word_addr(&base, &i);
                let d = self.reg();
                self.line(&format!("ld.global.b32 {d}, [{a}];"));
                if out.elem() == Scalar::Bool {
                    // A bool input word is any non-zero word for true.
                    let p = self.test(&d);
                    return vec![self.bool_of(&p)];
                }
                vec![d]
            }
            Inst::Uniform(w) => {
                let d = self.reg();
                let params = self.params.clone();
                self.line(&format!("ld.global.b32 {d}, [{params}+{}];", 4 * w));
                vec![d]
            }
            Inst::InvocationId(axis) => {
                let c = match axis {
                    Axis::X => "x",
                    Axis::Y => "y",
                };
                let (block, size, thread, d) = (self.reg(), self.reg(), self.reg(), self.reg());
                self.line(&format!("mov.u32 {block}, %ctaid.{c};"));
                self.line(&format!("mov.u32 {size}, %ntid.{c};"));
                self.line(&format!("mov.u32 {thread}, %tid.{c};"));
                self.line(&format!("mad.lo.u32 {d}, {block}, {size}, {thread};"));
                vec![d]
            }
            Inst::ScratchLoad(i) => {
                let i = self.r(i);
                let base = self
                    .scratch
                    .clone()
                    .expect("a scratch load has a scratch buffer");
                let a = self.word_addr(&base, &i);
                let d = self.reg();
                let space = self.scratch_space;
                self.line(&format!("ld.{space}.b32 {d}, [{a}];"));
                vec![d]
            }
        }
    }

    /// Element `i` of the registers `xs`: the last one unless a compare-and-select picks an earlier one (the
    /// structured form has made `i` in range where the bounds policy asks for it).
    fn select_elem(&mut self, xs: &[String], i: &str) -> String {
        let d = self.reg();
        self.line(&format!("mov.b32 {d}, {};", xs[xs.len() - 1]));
        for e in (0..xs.len() - 1).rev() {
            let p = self.pred();
            self.line(&format!("setp.eq.u32 {p}, {i}, {e};"));
            self.line(&format!("selp.b32 {d}, {}, {d}, {p};", xs[e]));
        }
        d
    }

    /// One instruction per element of `a`, each writing a fresh register.
    fn map1(&mut self, a: ValueId, mut f: impl FnMut(&mut Printer, &str, &str)) -> Vec<String> {
        let xs = self.regs_of(a);
        let mut ds = Vec::new();
        for x in &xs {
            let d = self.reg();
            f(self, &d, x);
            ds.push(d);
        }
        ds
    }

    fn bin(&mut self, op: BinOp, a: ValueId, b: ValueId) -> Vec<String> {
        let s = self.elem(a);
        let (xs, ys) = (self.regs_of(a), self.regs_of(b));
        let t = ty(s);
        let float = s == Scalar::F32;
        let mut ds = Vec::new();
        for (x, y) in xs.iter().zip(&ys) {
            let d = self.reg();
            let plain = |name: &str| format!("{name} {d}, {x}, {y};");
            let text = match op {
                BinOp::Add | BinOp::Sub | BinOp::Mul if float => {
                    // `.rn` keeps ptxas from fusing a multiply and an add into one rounding.
                    let name = match op {
                        BinOp::Add => "add",
                        BinOp::Sub => "sub",
                        _ => "mul",
                    };
                    plain(&format!("{name}.rn.f32"))
                }
                BinOp::Add => plain("add.u32"),
                BinOp::Sub => plain("sub.u32"),
                BinOp::Mul => plain("mul.lo.u32"),
                BinOp::Div if float => plain("div.rn.f32"),
                BinOp::Div => plain(&format!("div.{t}")),
                BinOp::Rem => plain(&format!("rem.{t}")),
                BinOp::And => plain("and.b32"),
                BinOp::Or => plain("or.b32"),
                BinOp::Xor => plain("xor.b32"),
                BinOp::Shl => plain("shl.b32"),
                BinOp::Shr => plain(&format!(
                    "shr.{}",
                    if s == Scalar::I32 { "s32" } else { "u32" }
                )),
                BinOp::Eq | BinOp::Ne | BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
                    let cmp = match op {
                        BinOp::Eq => "eq",
                        BinOp::Ne => "ne",
                        BinOp::Lt => "lt",
                        BinOp::Le => "le",
                        BinOp::Gt => "gt",
                        _ => "ge",
                    };
                    // Ordered comparisons: false when a float operand is NaN.
                    let p = self.pred();
                    self.line(&format!("setp.{cmp}.{t} {p}, {x}, {y};"));
                    format!("selp.u32 {d}, 1, 0, {p};")
                }
            };
            self.line(&text);
            ds.push(d);
        }
        ds
    }

    /// `d = cast<to>(x)` for `x` of type `from`, as docs/ir.md defines casts (the structured form has made
    /// float-to-integer operands in range).
    fn convert(&mut self, d: &str, x: &str, from: Scalar, to: Scalar) {
        use Scalar::*;
        let text = match (from, to) {
            (I32, F32) => format!("cvt.rn.f32.s32 {d}, {x};"),
            (U32 | Bool, F32) => format!("cvt.rn.f32.u32 {d}, {x};"),
            (F32, I32) => format!("cvt.rzi.s32.f32 {d}, {x};"),
            (F32, U32) => format!("cvt.rzi.u32.f32 {d}, {x};"),
            (F32, Bool) => {
                // `x != 0`, true on NaN.
                let p = self.pred();
                self.line(&format!("setp.neu.f32 {p}, {x}, 0f00000000;"));
                format!("selp.u32 {d}, 1, 0, {p};")
            }
            (I32 | U32, Bool) => {
                let p = self.pred();
                self.line(&format!("setp.ne.u32 {p}, {x}, 0;"));
                format!("selp.u32 {d}, 1, 0, {p};")
            }
            _ => format!("mov.b32 {d}, {x};"),
        };
        self.line(&text);
    }
}

/// Whether `s` is workgroup-stack's scratch (shared memory, not a parameter's buffer).
fn workgroup(s: &lalo_ir::Scratch) -> bool {
    s.layout == lalo_ir::ScratchLayout::Workgroup
}
