//! The printer: locals as `alloca`s (which `opt` promotes), values as SSA values, vectors and array locals as
//! LLVM vectors with dynamic `extractelement`/`insertelement`, `if`/`while` as basic blocks.

use crate::structured::{BinOp, Block, Function, Inst, LocalId, Stmt, Ty, UnOp, ValueId};
use lalo_ir::{Axis, Kernel, Literal, Scalar};
use std::collections::BTreeSet;
use std::fmt::Write;

pub(super) struct Printer<'a> {
    k: &'a Kernel,
    f: &'a Function,
    body: String,
    temps: u32,
    labels: u32,
    declares: BTreeSet<String>,
}

/// The LLVM type of a scalar (bools are `i1`).
fn scalar(s: Scalar) -> &'static str {
    match s {
        Scalar::F32 => "float",
        Scalar::Bool => "i1",
        Scalar::I32 | Scalar::U32 => "i32",
    }
}

/// The LLVM type of a value or local: a scalar, or a vector of `n` (register vectors and array locals alike).
fn ty(t: Ty) -> String {
    match t {
        Ty::Scalar(s) => scalar(s).to_string(),
        Ty::Vector(s, n) | Ty::Array(s, n) => format!("<{n} x {}>", scalar(s)),
    }
}

/// Elements of a type (1 for a scalar).
fn lanes(t: Ty) -> Option<u32> {
    match t {
        Ty::Scalar(_) => None,
        Ty::Vector(_, n) | Ty::Array(_, n) => Some(n),
    }
}

/// The intrinsic-name suffix of a type: `f32`, `i32`, `v4f32`, ...
fn mangle(t: Ty) -> String {
    let s = match t.elem() {
        Scalar::F32 => "f32",
        Scalar::Bool => "i1",
        _ => "i32",
    };
    match lanes(t) {
        Some(n) => format!("v{n}{s}"),
        None => s.to_string(),
    }
}

/// A literal as an LLVM constant of its scalar type.
fn literal(l: Literal) -> String {
    match l.scalar() {
        Scalar::Bool => (l.word() != 0).to_string(),
        Scalar::F32 => {
            let x = f32::from_bits(l.word());
            if x.is_nan() {
                // A NaN keeps its payload only through its bits.
                format!("bitcast (i32 {} to float)", l.word() as i32)
            } else {
                // LLVM writes a float constant as the hex of the double of the same value.
                format!("0x{:016X}", f64::from(x).to_bits())
            }
        }
        Scalar::I32 | Scalar::U32 => (l.word() as i32).to_string(),
    }
}

impl<'a> Printer<'a> {
    pub(super) fn new(k: &'a Kernel, f: &'a Function) -> Printer<'a> {
        Printer {
            k,
            f,
            body: String::new(),
            temps: 0,
            labels: 0,
            declares: BTreeSet::new(),
        }
    }

    /// The whole module.
    pub(super) fn print(mut self) -> String {
        let mut params = vec!["ptr addrspace(1) %params".to_string()];
        for i in 0..self.k.inputs.len() {
            params.push(format!("ptr addrspace(1) %in{i}"));
            params.push(format!("i32 %in{i}_len"));
        }
        for i in 0..self.k.outputs.len() {
            params.push(format!("ptr addrspace(1) %out{i}"));
        }
        if self
            .k
            .scratch
            .is_some_and(|s| s.layout != lalo_ir::ScratchLayout::Workgroup)
        {
            params.push("ptr addrspace(1) %scratch".to_string());
        }
        for (l, local) in self.f.locals.iter().enumerate() {
            let _ = writeln!(self.body, "  %l{l} = alloca {}", ty(local.ty));
        }
        let f = self.f;
        self.block(&f.body);
        self.line("ret void");
        let name = self.global_name();
        let mut out = String::new();
        let _ = writeln!(
            out,
            "; kernel `{}`, printed by lalo from its structured form",
            self.k.name
        );
        out.push_str("target datalayout = \"e-i64:64-i128:128-v16:16-v32:32-n16:32:64\"\n");
        out.push_str("target triple = \"nvptx64-nvidia-cuda\"\n\n");
        if let Some(s) = self
            .k
            .scratch
            .filter(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
        {
            // Workgroup-stack's scratch: one workgroup's slabs in shared memory (address space 3).
            let _ = writeln!(
                out,
                "@scratch_wg = internal addrspace(3) global [{} x i32] undef, align 4\n",
                s.workgroup_bytes() / 4
            );
        }
        let _ = writeln!(out, "define void {name}({}) {{\nentry:", params.join(", "));
        out.push_str(&self.body);
        out.push_str("}\n\n");
        for d in &self.declares {
            let _ = writeln!(out, "{d}");
        }
        let _ = writeln!(
            out,
            "\n!nvvm.annotations = !{{!0}}\n!0 = !{{ptr {name}, !\"kernel\", i32 1}}"
        );
        out
    }

    fn global_name(&self) -> String {
        let plain = self
            .k
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_');
        if plain {
            format!("@{}", self.k.name)
        } else {
            format!("@\"{}\"", self.k.name)
        }
    }

    fn line(&mut self, s: &str) {
        self.body.push_str("  ");
        self.body.push_str(s);
        self.body.push('\n');
    }

    fn label(&mut self, what: &str) -> String {
        self.labels += 1;
        format!("{what}{}", self.labels)
    }

    fn start(&mut self, label: &str) {
        let _ = writeln!(self.body, "{label}:");
    }

    fn temp(&mut self) -> String {
        self.temps += 1;
        format!("%t{}", self.temps)
    }

    /// Declares an intrinsic once.
    fn declare(&mut self, signature: String) {
        self.declares.insert(format!("declare {signature}"));
    }

    fn ty_of(&self, v: ValueId) -> Ty {
        self.f.ty(v)
    }

    /// The operand text of `v`: its SSA name, or its constant.
    fn v(&self, v: ValueId) -> String {
        match self.f.values[v.index()].inst {
            Inst::Const(l) => literal(l),
            _ => format!("%v{}", v.index()),
        }
    }

    /// `T %v` for an operand.
    fn typed(&self, v: ValueId) -> String {
        format!("{} {}", ty(self.ty_of(v)), self.v(v))
    }

    /// A constant of type `t` whose every element is `elem` (an LLVM scalar constant).
    fn splat_const(t: Ty, elem: &str) -> String {
        match lanes(t) {
            None => elem.to_string(),
            Some(n) => {
                let s = scalar(t.elem());
                let parts: Vec<String> = (0..n).map(|_| format!("{s} {elem}")).collect();
                format!("<{}>", parts.join(", "))
            }
        }
    }

    /// `%t = zext i32 index to i64; %p = getelementptr T, ptr addrspace(1) base, i64 %t`: the address.
    fn element_ptr(&mut self, base: &str, index: &str) -> String {
        self.element_ptr_in(1, base, index)
    }

    fn element_ptr_in(&mut self, space: u32, base: &str, index: &str) -> String {
        let wide = self.temp();
        self.line(&format!("{wide} = zext i32 {index} to i64"));
        let p = self.temp();
        self.line(&format!(
            "{p} = getelementptr i32, ptr addrspace({space}) {base}, i64 {wide}"
        ));
        p
    }

    /// The scratch's address space and base: the `%scratch` parameter (1), or `@scratch_wg` (3).
    fn scratch_base(&self) -> (u32, &'static str) {
        match self.k.scratch {
            Some(s) if s.layout == lalo_ir::ScratchLayout::Workgroup => (3, "@scratch_wg"),
            _ => (1, "%scratch"),
        }
    }

    fn block(&mut self, b: &Block) {
        for s in b {
            self.stmt(s);
        }
    }

    fn stmt(&mut self, s: &Stmt) {
        match s {
            Stmt::Def(v) => self.def(*v),
            Stmt::Store(l, v) => {
                let t = self.typed(*v);
                self.line(&format!("store {t}, ptr %l{}", l.index()));
            }
            Stmt::StoreElem(l, i, x) => {
                let lt = ty(self.local_ty(*l));
                let (old, new) = (self.temp(), self.temp());
                self.line(&format!("{old} = load {lt}, ptr %l{}", l.index()));
                let (x, i) = (self.typed(*x), self.v(*i));
                self.line(&format!("{new} = insertelement {lt} {old}, {x}, i32 {i}"));
                self.line(&format!("store {lt} {new}, ptr %l{}", l.index()));
            }
            Stmt::Fill(l, x) => {
                let t = self.local_ty(*l);
                let value = self.splat(t, *x);
                self.line(&format!("store {} {value}, ptr %l{}", ty(t), l.index()));
            }
            Stmt::ScratchStore(i, x) => {
                let i = self.v(*i);
                let (space, base) = self.scratch_base();
                let p = self.element_ptr_in(space, base, &i);
                let x = self.typed(*x);
                self.line(&format!("store {x}, ptr addrspace({space}) {p}"));
            }
            Stmt::Output {
                output,
                index,
                value,
            } => {
                let i = self.v(*index);
                let p = self.element_ptr(&format!("%out{output}"), &i);
                let x = if self.ty_of(*value).elem() == Scalar::Bool {
                    let w = self.temp();
                    let b = self.v(*value);
                    self.line(&format!("{w} = zext i1 {b} to i32"));
                    format!("i32 {w}")
                } else {
                    self.typed(*value)
                };
                self.line(&format!("store {x}, ptr addrspace(1) {p}"));
            }
            Stmt::If { cond, then, els } => {
                let (t, e, end) = (self.label("then"), self.label("else"), self.label("endif"));
                let c = self.v(*cond);
                self.line(&format!("br i1 {c}, label %{t}, label %{e}"));
                self.start(&t);
                self.block(then);
                self.line(&format!("br label %{end}"));
                self.start(&e);
                self.block(els);
                self.line(&format!("br label %{end}"));
                self.start(&end);
            }
            Stmt::While { header, cond, body } => {
                let (head, b, exit) = (self.label("head"), self.label("body"), self.label("exit"));
                self.line(&format!("br label %{head}"));
                self.start(&head);
                self.block(header);
                let c = self.v(*cond);
                self.line(&format!("br i1 {c}, label %{b}, label %{exit}"));
                self.start(&b);
                self.block(body);
                self.line(&format!("br label %{head}"));
                self.start(&exit);
            }
            Stmt::Return => {
                self.line("ret void");
                // What follows a return in its block is unreachable, in a block of its own.
                let dead = self.label("dead");
                self.start(&dead);
            }
        }
    }

    fn local_ty(&self, l: LocalId) -> Ty {
        self.f.locals[l.index()].ty
    }

    /// A value of type `t` every element of which is `x` (`x` itself for a scalar type).
    fn splat(&mut self, t: Ty, x: ValueId) -> String {
        let Some(n) = lanes(t) else {
            return self.v(x);
        };
        let s = scalar(t.elem());
        let (one, all) = (self.temp(), self.temp());
        let x = self.typed(x);
        self.line(&format!(
            "{one} = insertelement <{n} x {s}> poison, {x}, i32 0"
        ));
        self.line(&format!(
            "{all} = shufflevector <{n} x {s}> {one}, <{n} x {s}> poison, <{n} x i32> zeroinitializer"
        ));
        all
    }

    fn def(&mut self, v: ValueId) {
        let def = &self.f.values[v.index()];
        let out = def.ty;
        let d = format!("%v{}", v.index());
        let text = match def.inst.clone() {
            Inst::Const(_) => return,
            Inst::Un(op, a) => {
                let t = self.ty_of(a);
                let (x, tt) = (self.v(a), ty(t));
                match (op, t.elem()) {
                    (UnOp::Neg, Scalar::F32) => format!("fneg {tt} {x}"),
                    (UnOp::Neg, _) => format!("sub {tt} zeroinitializer, {x}"),
                    (UnOp::Not, Scalar::Bool) => {
                        format!("xor {tt} {x}, {}", Self::splat_const(t, "true"))
                    }
                    (UnOp::Not, _) => format!("xor {tt} {x}, {}", Self::splat_const(t, "-1")),
                }
            }
            Inst::Bin(op, a, b) => self.bin(op, a, b),
            Inst::Select(c, a, b) => format!(
                "select i1 {}, {}, {}",
                self.v(c),
                self.typed(a),
                self.typed(b)
            ),
            Inst::Floor(a) => self.intrinsic("floor", out, &[a]),
            Inst::Sqrt(a) => self.intrinsic("sqrt", out, &[a]),
            Inst::Fma(a, b, c) => self.intrinsic("fma", out, &[a, b, c]),
            Inst::UMin(a, b) => self.intrinsic("umin", out, &[a, b]),
            Inst::Convert(to, a) => self.convert(a, to, out),
            Inst::Bitcast(_, a) => format!("bitcast {} to {}", self.typed(a), ty(out)),
            Inst::Splat(_, x) => {
                let all = self.splat(out, x);
                format!("bitcast {} {all} to {}", ty(out), ty(out))
            }
            Inst::Extract(vec, i) => {
                format!("extractelement {}, i32 {}", self.typed(vec), self.v(i))
            }
            Inst::Insert(vec, i, x) => {
                format!(
                    "insertelement {}, {}, i32 {}",
                    self.typed(vec),
                    self.typed(x),
                    self.v(i)
                )
            }
            Inst::Load(l) => format!("load {}, ptr %l{}", ty(self.local_ty(l)), l.index()),
            Inst::LoadElem(l, i) => {
                let lt = ty(self.local_ty(l));
                let whole = self.temp();
                self.line(&format!("{whole} = load {lt}, ptr %l{}", l.index()));
                format!("extractelement {lt} {whole}, i32 {}", self.v(i))
            }
            Inst::InputLen(b) => format!("bitcast i32 %in{b}_len to i32"),
            Inst::InputLoad(b, i) | Inst::InputLoadInRange(b, i) => {
                let i = self.v(i);
                let p = self.element_ptr(&format!("%in{b}"), &i);
                if out.elem() == Scalar::Bool {
                    // A bool input word is any non-zero word for true.
                    let w = self.temp();
                    self.line(&format!("{w} = load i32, ptr addrspace(1) {p}"));
                    format!("icmp ne i32 {w}, 0")
                } else {
                    format!("load {}, ptr addrspace(1) {p}", ty(out))
                }
            }
            Inst::Uniform(w) => {
                let p = self.element_ptr("%params", &w.to_string());
                format!("load {}, ptr addrspace(1) {p}", ty(out))
            }
            Inst::InvocationId(axis) => {
                let c = match axis {
                    Axis::X => "x",
                    Axis::Y => "y",
                };
                let read = |p: &mut Printer, reg: &str| {
                    let name = format!("@llvm.nvvm.read.ptx.sreg.{reg}.{c}");
                    p.declare(format!("i32 {name}()"));
                    let t = p.temp();
                    p.line(&format!("{t} = call i32 {name}()"));
                    t
                };
                let (block, size, thread) =
                    (read(self, "ctaid"), read(self, "ntid"), read(self, "tid"));
                let base = self.temp();
                self.line(&format!("{base} = mul i32 {block}, {size}"));
                format!("add i32 {base}, {thread}")
            }
            Inst::ScratchLoad(i) => {
                let i = self.v(i);
                let (space, base) = self.scratch_base();
                let p = self.element_ptr_in(space, base, &i);
                format!("load {}, ptr addrspace({space}) {p}", ty(out))
            }
        };
        self.line(&format!("{d} = {text}"));
    }

    /// A call of `llvm.NAME` on `args`, of type `out`.
    fn intrinsic(&mut self, name: &str, out: Ty, args: &[ValueId]) -> String {
        let full = format!("@llvm.{name}.{}", mangle(out));
        let arg_tys: Vec<String> = args.iter().map(|&a| ty(self.ty_of(a))).collect();
        self.declare(format!("{} {full}({})", ty(out), arg_tys.join(", ")));
        let operands: Vec<String> = args.iter().map(|&a| self.typed(a)).collect();
        format!("call {} {full}({})", ty(out), operands.join(", "))
    }

    fn bin(&mut self, op: BinOp, a: ValueId, b: ValueId) -> String {
        let t = self.ty_of(a);
        let s = t.elem();
        let float = s == Scalar::F32;
        let (x, y, tt) = (self.v(a), self.v(b), ty(t));
        let name = match op {
            BinOp::Add if float => "fadd",
            BinOp::Sub if float => "fsub",
            BinOp::Mul if float => "fmul",
            BinOp::Div if float => "fdiv",
            BinOp::Add => "add",
            BinOp::Sub => "sub",
            BinOp::Mul => "mul",
            BinOp::Div if s == Scalar::I32 => "sdiv",
            BinOp::Div => "udiv",
            BinOp::Rem if s == Scalar::I32 => "srem",
            BinOp::Rem => "urem",
            BinOp::And => "and",
            BinOp::Or => "or",
            BinOp::Xor => "xor",
            BinOp::Shl => "shl",
            BinOp::Shr if s == Scalar::I32 => "ashr",
            BinOp::Shr => "lshr",
            BinOp::Eq | BinOp::Ne | BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
                let (signed, ordered) = (s == Scalar::I32, float);
                let cond = match (op, ordered, signed) {
                    (BinOp::Eq, true, _) => "oeq",
                    (BinOp::Ne, true, _) => "one",
                    (BinOp::Lt, true, _) => "olt",
                    (BinOp::Le, true, _) => "ole",
                    (BinOp::Gt, true, _) => "ogt",
                    (BinOp::Ge, true, _) => "oge",
                    (BinOp::Eq, false, _) => "eq",
                    (BinOp::Ne, false, _) => "ne",
                    (BinOp::Lt, false, true) => "slt",
                    (BinOp::Le, false, true) => "sle",
                    (BinOp::Gt, false, true) => "sgt",
                    (BinOp::Ge, false, true) => "sge",
                    (BinOp::Lt, false, false) => "ult",
                    (BinOp::Le, false, false) => "ule",
                    (BinOp::Gt, false, false) => "ugt",
                    _ => "uge",
                };
                let cmp = if float { "fcmp" } else { "icmp" };
                return format!("{cmp} {cond} {tt} {x}, {y}");
            }
        };
        format!("{name} {tt} {x}, {y}")
    }

    /// `cast<to>(a)` as docs/ir.md defines it (the structured form has made float-to-integer operands in
    /// range; the saturating conversions make sure of it anyway).
    fn convert(&mut self, a: ValueId, to: Scalar, out: Ty) -> String {
        use Scalar::*;
        let from_t = self.ty_of(a);
        let (from, x, ot) = (from_t.elem(), self.typed(a), ty(out));
        match (from, to) {
            (I32, F32) => format!("sitofp {x} to {ot}"),
            (U32 | Bool, F32) => format!("uitofp {x} to {ot}"),
            (F32, I32) | (F32, U32) => {
                let kind = if to == I32 { "fptosi" } else { "fptoui" };
                let full = format!("@llvm.{kind}.sat.{}.{}", mangle(out), mangle(from_t));
                self.declare(format!("{ot} {full}({})", ty(from_t)));
                format!("call {ot} {full}({x})")
            }
            (F32, Bool) => format!("fcmp une {x}, {}", Self::splat_const(from_t, "0.0")),
            (I32 | U32, Bool) => format!("icmp ne {x}, {}", Self::splat_const(from_t, "0")),
            (Bool, I32 | U32) => format!("zext {x} to {ot}"),
            _ => format!("bitcast {x} to {ot}"),
        }
    }
}
