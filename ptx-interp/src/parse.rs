//! PTX text to [`Module`]: the module directives, `.entry` functions with their parameters, register and
//! `.local` declarations, labels and instructions. Anything outside the subset is an error with its line and
//! column.

use crate::inst::{decode, Base, Inst, Op, Operand, Special, Ty, Width};
use crate::lex::{lex, Tok, Token};
use crate::ParseError;
use std::collections::HashMap;

/// A parsed PTX module.
#[derive(Clone, Debug)]
pub struct Module {
    /// `.version`, as written.
    pub version: String,
    /// `.target`, as written.
    pub target: String,
    /// The `.entry` functions, in order.
    pub entries: Vec<Entry>,
}

impl Module {
    /// The entry called `name`.
    pub fn entry(&self, name: &str) -> Option<&Entry> {
        self.entries.iter().find(|e| e.name == name)
    }
}

/// A kernel parameter.
#[derive(Clone, Debug)]
pub struct Param {
    pub name: String,
    pub ty: Ty,
}

/// A `.local` array: where it starts in the thread's local frame and its size.
#[derive(Clone, Debug)]
pub struct LocalArray {
    pub name: String,
    pub offset: u64,
    pub bytes: u64,
}

/// An `.entry` function.
#[derive(Clone, Debug)]
pub struct Entry {
    pub name: String,
    pub params: Vec<Param>,
    /// Register names and widths, by register number.
    pub regs: Vec<(String, Width)>,
    pub locals: Vec<LocalArray>,
    /// Bytes of one thread's local frame.
    pub local_bytes: u64,
    /// `.shared` arrays: offsets in the CTA's shared memory.
    pub shared: Vec<LocalArray>,
    /// Bytes of one CTA's shared memory.
    pub shared_bytes: u64,
    pub insts: Vec<Inst>,
}

struct Parser {
    toks: Vec<Token>,
    pos: usize,
}

/// Parses the PTX text `src`.
pub fn parse(src: &str) -> Result<Module, ParseError> {
    let mut p = Parser {
        toks: lex(src)?,
        pos: 0,
    };
    let mut m = Module {
        version: String::new(),
        target: String::new(),
        entries: Vec::new(),
    };
    while let Some(t) = p.peek() {
        match &t.tok {
            Tok::Word(w) if w == ".version" => {
                p.pos += 1;
                m.version = p.number()?;
            }
            Tok::Word(w) if w == ".target" => {
                p.pos += 1;
                m.target = p.word()?;
                while p.eat(',') {
                    m.target.push(',');
                    m.target.push_str(&p.word()?);
                }
            }
            Tok::Word(w) if w == ".address_size" => {
                p.pos += 1;
                let size = p.number()?;
                if size != "64" {
                    return Err(
                        p.error_before(format!("`.address_size {size}`: the subset is 64-bit"))
                    );
                }
            }
            Tok::Word(w) if w == ".visible" || w == ".entry" => {
                m.entries.push(p.entry()?);
            }
            _ => return Err(p.error_here("expected a module directive or `.entry`")),
        }
    }
    Ok(m)
}

/// The names an entry's operands refer to.
#[derive(Default)]
struct Names {
    regs: HashMap<String, u32>,
    /// Register names declared as `%r<N>`: the prefix and its count.
    ranges: HashMap<String, (u32, u32)>,
    locals: HashMap<String, u32>,
    shared: HashMap<String, u32>,
    params: HashMap<String, u32>,
    labels: HashMap<String, usize>,
}

impl Parser {
    fn peek(&self) -> Option<&Token> {
        self.toks.get(self.pos)
    }

    fn next(&mut self) -> Result<Token, ParseError> {
        let t = self.toks.get(self.pos).cloned();
        self.pos += 1;
        t.ok_or_else(|| self.error_end())
    }

    fn error_end(&self) -> ParseError {
        let (line, col) = self.toks.last().map_or((1, 1), |t| (t.line, t.col));
        ParseError::at(line, col, "unexpected end of the module")
    }

    fn error_here(&self, msg: impl Into<String>) -> ParseError {
        match self.peek() {
            Some(t) => ParseError::at(t.line, t.col, msg),
            None => self.error_end(),
        }
    }

    fn error_before(&self, msg: impl Into<String>) -> ParseError {
        let t = &self.toks[self.pos.saturating_sub(1).min(self.toks.len() - 1)];
        ParseError::at(t.line, t.col, msg)
    }

    fn eat(&mut self, c: char) -> bool {
        if matches!(self.peek(), Some(Token { tok: Tok::Punct(p), .. }) if *p == c) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: char) -> Result<(), ParseError> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(self.error_here(format!("expected `{c}`")))
        }
    }

    fn word(&mut self) -> Result<String, ParseError> {
        match self.next()?.tok {
            Tok::Word(w) => Ok(w),
            _ => Err(self.error_before("expected a name")),
        }
    }

    fn number(&mut self) -> Result<String, ParseError> {
        match self.next()?.tok {
            Tok::Number(n) => Ok(n),
            _ => Err(self.error_before("expected a number")),
        }
    }

    fn uint(&mut self) -> Result<u64, ParseError> {
        let n = self.number()?;
        parse_int(&n).ok_or_else(|| self.error_before(format!("`{n}` is not an integer")))
    }

    fn ty(&mut self) -> Result<Ty, ParseError> {
        let w = self.word()?;
        w.strip_prefix('.')
            .and_then(Ty::parse)
            .ok_or_else(|| self.error_before(format!("`{w}` is not a type of the subset")))
    }

    fn entry(&mut self) -> Result<Entry, ParseError> {
        if matches!(self.peek(), Some(Token { tok: Tok::Word(w), .. }) if w == ".visible") {
            self.pos += 1;
        }
        let w = self.word()?;
        if w != ".entry" {
            return Err(self.error_before("expected `.entry` (the subset has no `.func`)"));
        }
        let name = self.word()?;
        let mut names = Names::default();
        let mut params = Vec::new();
        self.expect('(')?;
        if !self.eat(')') {
            loop {
                let w = self.word()?;
                if w != ".param" {
                    return Err(self.error_before("expected `.param`"));
                }
                let ty = self.ty()?;
                if !matches!(
                    ty,
                    Ty::U32 | Ty::U64 | Ty::B32 | Ty::B64 | Ty::S32 | Ty::S64
                ) {
                    return Err(
                        self.error_before("a parameter of the subset is a 32- or 64-bit integer")
                    );
                }
                let pname = self.word()?;
                names.params.insert(pname.clone(), params.len() as u32);
                params.push(Param { name: pname, ty });
                if self.eat(')') {
                    break;
                }
                self.expect(',')?;
            }
        }
        // Performance directives between the parameters and the body do not change what a thread computes.
        while let Some(Token {
            tok: Tok::Word(w), ..
        }) = self.peek()
        {
            if !matches!(
                w.as_str(),
                ".maxntid" | ".reqntid" | ".minnctapersm" | ".maxnreg"
            ) {
                break;
            }
            self.pos += 1;
            self.uint()?;
            while self.eat(',') {
                self.uint()?;
            }
        }
        self.expect('{')?;
        let mut e = Entry {
            name,
            params,
            regs: Vec::new(),
            locals: Vec::new(),
            local_bytes: 0,
            shared: Vec::new(),
            shared_bytes: 0,
            insts: Vec::new(),
        };
        // Operands are kept as tokens until every label is known.
        let mut pending: Vec<(Inst, Vec<Vec<Token>>)> = Vec::new();
        let mut depth = 1;
        while depth > 0 {
            let t = self.next()?;
            match t.tok {
                Tok::Punct('{') => depth += 1,
                Tok::Punct('}') => depth -= 1,
                Tok::Word(w) if w == ".reg" => self.reg_decl(&mut e, &mut names)?,
                Tok::Word(w) if w == ".local" => self.local_decl(&mut e, &mut names, false)?,
                Tok::Word(w) if w == ".shared" => self.local_decl(&mut e, &mut names, true)?,
                Tok::Word(w) if matches!(w.as_str(), ".loc" | ".pragma" | ".file") => {
                    while !self.eat(';') {
                        if self.pos >= self.toks.len() {
                            return Err(self.error_end());
                        }
                        self.pos += 1;
                    }
                }
                Tok::Word(w) if w.starts_with('.') => {
                    return Err(ParseError::at(
                        t.line,
                        t.col,
                        format!("directive `{w}` is outside the subset"),
                    ))
                }
                Tok::Word(w) if self.eat(':') => {
                    if names.labels.insert(w.clone(), pending.len()).is_some() {
                        return Err(ParseError::at(
                            t.line,
                            t.col,
                            format!("label `{w}` defined twice"),
                        ));
                    }
                }
                Tok::Punct('@') | Tok::Word(_) => {
                    self.pos -= 1;
                    let (inst, ops) = self.instruction(&names)?;
                    pending.push((inst, ops));
                }
                _ => {
                    return Err(ParseError::at(
                        t.line,
                        t.col,
                        "expected an instruction, a label or a declaration",
                    ))
                }
            }
        }
        for (mut inst, ops) in pending {
            inst.operands = ops
                .iter()
                .map(|toks| operand(toks, &names))
                .collect::<Result<_, _>>()?;
            check_widths(
                &inst,
                &e,
                ops.first()
                    .map_or((inst.line, 1), |t| (t[0].line, t[0].col)),
            )?;
            e.insts.push(inst);
        }
        Ok(e)
    }

    fn reg_decl(&mut self, e: &mut Entry, names: &mut Names) -> Result<(), ParseError> {
        let width = self.ty()?.width();
        loop {
            let name = self.word()?;
            if self.eat('<') {
                let n = self.uint()? as u32;
                self.expect('>')?;
                names.ranges.insert(name.clone(), (e.regs.len() as u32, n));
                for i in 0..n {
                    e.regs.push((format!("{name}{i}"), width));
                }
            } else {
                names.regs.insert(name.clone(), e.regs.len() as u32);
                e.regs.push((name, width));
            }
            if self.eat(';') {
                return Ok(());
            }
            self.expect(',')?;
        }
    }

    /// A `.local` array, or with `shared` a `.shared` one.
    fn local_decl(
        &mut self,
        e: &mut Entry,
        names: &mut Names,
        shared: bool,
    ) -> Result<(), ParseError> {
        let mut align = 1;
        let mut w = self.word()?;
        if w == ".align" {
            align = self.uint()?;
            w = self.word()?;
        }
        let elem_bytes = match w.as_str() {
            ".b8" | ".u8" | ".s8" => 1,
            ".b16" | ".u16" | ".s16" => 2,
            ".b32" | ".u32" | ".s32" | ".f32" => 4,
            ".b64" | ".u64" | ".s64" => 8,
            _ => {
                return Err(self.error_before(format!("`{w}` is not an element type of the subset")))
            }
        };
        let name = self.word()?;
        self.expect('[')?;
        let len = self.uint()?;
        self.expect(']')?;
        self.expect(';')?;
        let (arrays, bytes, symbols) = if shared {
            (&mut e.shared, &mut e.shared_bytes, &mut names.shared)
        } else {
            (&mut e.locals, &mut e.local_bytes, &mut names.locals)
        };
        let offset = bytes.div_ceil(align.max(1)) * align.max(1);
        symbols.insert(name.clone(), arrays.len() as u32);
        arrays.push(LocalArray {
            name,
            offset,
            bytes: len * elem_bytes,
        });
        *bytes = offset + len * elem_bytes;
        Ok(())
    }

    /// An instruction up to its `;`: the opcode decoded, the operands as token lists.
    fn instruction(&mut self, names: &Names) -> Result<(Inst, Vec<Vec<Token>>), ParseError> {
        let first = self.peek().cloned().ok_or_else(|| self.error_end())?;
        let mut guard = None;
        if self.eat('@') {
            let negated = self.eat('!');
            let name = self.word()?;
            let r = reg_named(&name, names)
                .ok_or_else(|| self.error_before(format!("unknown register `{name}`")))?;
            guard = Some((r, negated));
        }
        let opcode = self.word()?;
        let op = decode(&opcode).map_err(|m| self.error_before(m))?;
        let mut operands = Vec::new();
        let mut current = Vec::new();
        let mut bracket = 0;
        loop {
            let t = self.next()?;
            match t.tok {
                Tok::Punct(';') if bracket == 0 => break,
                Tok::Punct(',') if bracket == 0 => operands.push(std::mem::take(&mut current)),
                Tok::Punct('{') => {
                    return Err(ParseError::at(
                        t.line,
                        t.col,
                        "vector operands are outside the subset",
                    ))
                }
                Tok::Punct(c) => {
                    bracket += i32::from(c == '[') - i32::from(c == ']');
                    current.push(t);
                }
                _ => current.push(t),
            }
        }
        if !current.is_empty() {
            operands.push(current);
        }
        let want = op.widths().len();
        if operands.len() != want {
            return Err(ParseError::at(
                first.line,
                first.col,
                format!("`{opcode}` takes {want} operands, found {}", operands.len()),
            ));
        }
        Ok((
            Inst {
                op,
                guard,
                operands: Vec::new(),
                line: first.line,
                opcode,
            },
            operands,
        ))
    }
}

/// An integer as PTX writes it: decimal or `0x` hex, with an optional `U` suffix.
fn parse_int(s: &str) -> Option<u64> {
    let s = s.strip_suffix('U').unwrap_or(s);
    match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u64::from_str_radix(h, 16).ok(),
        None => s.parse().ok(),
    }
}

fn reg_named(name: &str, names: &Names) -> Option<u32> {
    if let Some(&r) = names.regs.get(name) {
        return Some(r);
    }
    // `%r12` of a `%r<N>` declaration: the longest declared prefix followed by digits.
    let digits = name.trim_end_matches(|c: char| c.is_ascii_digit());
    let (start, n) = *names.ranges.get(digits)?;
    let i: u32 = name[digits.len()..].parse().ok()?;
    (i < n).then_some(start + i)
}

fn special(name: &str) -> Option<Special> {
    let (reg, axis) = name.split_once('.')?;
    let axis = match axis {
        "x" => 0,
        "y" => 1,
        "z" => 2,
        _ => return None,
    };
    Some(match reg {
        "%tid" => Special::Tid(axis),
        "%ntid" => Special::Ntid(axis),
        "%ctaid" => Special::Ctaid(axis),
        "%nctaid" => Special::Nctaid(axis),
        _ => return None,
    })
}

/// One operand from its tokens.
fn operand(toks: &[Token], names: &Names) -> Result<Operand, ParseError> {
    let t0 = &toks[0];
    let err = |msg: String| ParseError::at(t0.line, t0.col, msg);
    let text: String = toks
        .iter()
        .map(|t| match &t.tok {
            Tok::Word(w) | Tok::Number(w) => w.clone(),
            Tok::Punct(c) => c.to_string(),
        })
        .collect();
    let imm = |toks: &[Token]| -> Option<i64> {
        match toks {
            [Token {
                tok: Tok::Number(n),
                ..
            }] => parse_int(n).map(|v| v as i64),
            [Token {
                tok: Tok::Punct('-'),
                ..
            }, Token {
                tok: Tok::Number(n),
                ..
            }] => parse_int(n).map(|v| (v as i64).wrapping_neg()),
            _ => None,
        }
    };
    match toks {
        [Token {
            tok: Tok::Punct('['),
            ..
        }, inner @ .., Token {
            tok: Tok::Punct(']'),
            ..
        }] => {
            let (base_toks, offset) = match inner {
                [b, Token {
                    tok: Tok::Punct('+'),
                    ..
                }, rest @ ..] => (Some(b), imm(rest)),
                [b] if matches!(b.tok, Tok::Word(_)) => (Some(b), Some(0)),
                rest => (None, imm(rest)),
            };
            let offset =
                offset.ok_or_else(|| err(format!("address `{text}` is outside the subset")))?;
            let base = match base_toks.map(|b| &b.tok) {
                None => Base::None,
                Some(Tok::Word(w)) => {
                    if let Some(r) = reg_named(w, names) {
                        Base::Reg(r)
                    } else if let Some(&l) = names.locals.get(w) {
                        Base::Local(l)
                    } else if let Some(&l) = names.shared.get(w) {
                        Base::Shared(l)
                    } else if let Some(&p) = names.params.get(w) {
                        Base::Param(p)
                    } else {
                        return Err(err(format!("unknown name `{w}` in `{text}`")));
                    }
                }
                Some(_) => return Err(err(format!("address `{text}` is outside the subset"))),
            };
            Ok(Operand::Addr { base, offset })
        }
        [Token {
            tok: Tok::Word(w), ..
        }] => {
            if let Some(r) = reg_named(w, names) {
                Ok(Operand::Reg(r))
            } else if let Some(s) = special(w) {
                Ok(Operand::Special(s))
            } else if let Some(&l) = names.locals.get(w) {
                Ok(Operand::LocalSym(l))
            } else if let Some(&l) = names.shared.get(w) {
                Ok(Operand::SharedSym(l))
            } else if let Some(&i) = names.labels.get(w) {
                Ok(Operand::Label(i))
            } else {
                Err(err(format!("unknown name `{w}`")))
            }
        }
        [Token {
            tok: Tok::Number(n),
            ..
        }] if n.starts_with("0f") || n.starts_with("0F") => u32::from_str_radix(&n[2..], 16)
            .ok()
            .filter(|_| n.len() == 10)
            .map(Operand::F32)
            .ok_or_else(|| {
                err(format!(
                    "`{n}` is not an f32 immediate (0f and 8 hex digits)"
                ))
            }),
        _ => imm(toks)
            .map(|v| Operand::Imm(v as u64))
            .ok_or_else(|| err(format!("operand `{text}` is outside the subset"))),
    }
}

/// Every register operand has the width its position asks for; destinations are registers.
fn check_widths(inst: &Inst, e: &Entry, at: (u32, u32)) -> Result<(), ParseError> {
    let err = |msg: String| ParseError::at(at.0, at.1, format!("`{}`: {msg}", inst.opcode));
    for (i, (operand, want)) in inst.operands.iter().zip(inst.op.widths()).enumerate() {
        let writes = i == 0 && !matches!(inst.op, Op::St(..) | Op::Bra);
        match (operand, want) {
            (Operand::Reg(r), Some(w)) => {
                let (name, have) = &e.regs[*r as usize];
                if *have != w {
                    return Err(err(format!(
                        "operand {} `{name}` is {have:?}, the instruction needs {w:?}",
                        i + 1
                    )));
                }
            }
            (_, _) if writes => return Err(err("the destination must be a register".into())),
            (Operand::Imm(_) | Operand::F32(_), Some(_)) => {}
            (Operand::Special(_), Some(Width::W32)) if matches!(inst.op, Op::Mov(_)) => {}
            (Operand::LocalSym(_) | Operand::SharedSym(_), Some(Width::W64))
                if matches!(inst.op, Op::Mov(_)) => {}
            (Operand::Addr { .. }, None) if matches!(inst.op, Op::Ld(..) | Op::St(..)) => {}
            (Operand::Label(_), None) if inst.op == Op::Bra => {}
            (o, _) => return Err(err(format!("operand {} {o:?} does not fit here", i + 1))),
        }
    }
    if let Some((r, _)) = inst.guard {
        if e.regs[r as usize].1 != Width::Pred {
            return Err(err("the guard must be a predicate".into()));
        }
    }
    Ok(())
}
