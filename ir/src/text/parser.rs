//! The parser of the `.lalo` format: a recursive-descent parser over the token list.

use super::lexer::{tokenize, Suffix, Token, TokenKind};
use super::{is_reserved, ParseError, MAX_NESTING};
use crate::expr::{Axis, Expr, ExprId, Literal, PrimOp, VarId};
use crate::module::{Grid, Input, Kernel, Module, Output, Param, Scratch, ScratchLayout};
use crate::span::Span;
use crate::types::Scalar;
use std::collections::HashMap;

type PResult<T> = Result<T, ParseError>;

/// Parses a whole `.lalo` source into a module (not yet verified).
pub fn parse_module(source: &str) -> Result<Module, ParseError> {
    if u32::try_from(source.len()).is_err() {
        return Err(ParseError {
            message: "source is larger than 4 GiB".to_string(),
            span: Span::default(),
        });
    }
    let mut p = Parser {
        src: source,
        tokens: tokenize(source),
        pos: 0,
        kernel: Kernel::default(),
        scope: HashMap::new(),
        depth: 0,
    };
    let mut module = Module::default();
    let mut seen: HashMap<String, Span> = HashMap::new();
    while !p.at_eof() {
        let (kernel, name_span) = p.kernel()?;
        if let Some(first) = seen.get(&kernel.name) {
            return Err(ParseError::new(
                format!(
                    "duplicate kernel `{}` (first defined at {first})",
                    kernel.name
                ),
                name_span,
            ));
        }
        seen.insert(kernel.name.clone(), name_span);
        module.kernels.push(kernel);
    }
    Ok(module)
}

struct Parser<'s> {
    src: &'s str,
    tokens: Vec<Token<'s>>,
    pos: usize,
    /// The kernel being built.
    kernel: Kernel,
    /// Variables in scope by name, innermost last.
    scope: HashMap<&'s str, Vec<VarId>>,
    /// Current expression nesting, bounded by `MAX_NESTING`.
    depth: usize,
}

impl<'s> Parser<'s> {
    // ---- token helpers ----

    fn tok(&self) -> &Token<'s> {
        &self.tokens[self.pos]
    }

    fn at_eof(&self) -> bool {
        self.tok().kind == TokenKind::Eof
    }

    fn bump(&mut self) -> Token<'s> {
        let t = self.tok().clone();
        // The last token (Eof or Error) is never consumed: every later look sees it again.
        if self.pos + 1 < self.tokens.len() {
            self.pos += 1;
        }
        t
    }

    /// The end of the previously consumed token.
    fn prev_end(&self) -> u32 {
        self.pos
            .checked_sub(1)
            .map_or(0, |i| self.tokens[i].span.end)
    }

    /// The span from `start` to the end of the last consumed token.
    fn since(&self, start: Span) -> Span {
        Span {
            end: self.prev_end().max(start.start),
            ..start
        }
    }

    fn is_punct(&self, c: char) -> bool {
        self.tok().kind == TokenKind::Punct(c)
    }

    fn is_word(&self, w: &str) -> bool {
        self.tok().kind == TokenKind::Word(w)
    }

    /// What the current token is, for "found ..." in messages.
    fn found(&self) -> String {
        let t = self.tok();
        match t.kind {
            TokenKind::Eof => "end of input".to_string(),
            _ => format!(
                "`{}`",
                &self.src[t.span.start as usize..t.span.end as usize]
            ),
        }
    }

    /// An error at the current token: "expected {what}, found ...", or the lexer's own complaint.
    fn unexpected(&self, what: &str) -> ParseError {
        let t = self.tok();
        match &t.kind {
            TokenKind::Error(msg) => ParseError::new(msg.clone(), t.span),
            _ => ParseError::new(format!("expected {what}, found {}", self.found()), t.span),
        }
    }

    fn expect_punct(&mut self, c: char, context: &str) -> PResult<Span> {
        if self.is_punct(c) {
            Ok(self.bump().span)
        } else {
            Err(self.unexpected(&format!("`{c}` {context}")))
        }
    }

    fn expect_word(&mut self, w: &str, context: &str) -> PResult<Span> {
        if self.is_word(w) {
            Ok(self.bump().span)
        } else {
            Err(self.unexpected(&format!("`{w}` {context}")))
        }
    }

    /// An identifier (not a keyword): its text and span.
    fn ident(&mut self, what: &str) -> PResult<(&'s str, Span)> {
        match self.tok().kind {
            TokenKind::Word(w) if w.contains('-') => Err(ParseError::new(
                format!("expected {what}, found `{w}`: names are written with `_`, not `-`"),
                self.tok().span,
            )),
            TokenKind::Word(w) if !is_reserved(w) => {
                let span = self.bump().span;
                Ok((w, span))
            }
            TokenKind::Word(w) => Err(ParseError::new(
                format!("expected {what}, found keyword `{w}`"),
                self.tok().span,
            )),
            _ => Err(self.unexpected(what)),
        }
    }

    /// An unsuffixed non-negative integer that fits in `u32`.
    fn uint(&mut self, what: &str) -> PResult<(u32, Span)> {
        let t = self.tok().clone();
        match t.kind {
            TokenKind::Int {
                negative: false,
                magnitude,
                suffix: None,
            } => {
                self.bump();
                let v = u32::try_from(magnitude).map_err(|_| {
                    ParseError::new(
                        format!(
                            "`{magnitude}` is too large for {what} (at most {})",
                            u32::MAX
                        ),
                        t.span,
                    )
                })?;
                Ok((v, t.span))
            }
            TokenKind::Int { .. } => Err(ParseError::new(
                format!(
                    "expected {what} (a plain non-negative integer), found {}",
                    self.found()
                ),
                t.span,
            )),
            _ => Err(self.unexpected(what)),
        }
    }

    fn scalar(&mut self, context: &str) -> PResult<Scalar> {
        match self.tok().kind {
            TokenKind::Word(w) => match Scalar::from_name(w) {
                Some(s) => {
                    self.bump();
                    Ok(s)
                }
                None => Err(self.unexpected(&format!("a scalar type {context}"))),
            },
            _ => Err(self.unexpected(&format!("a scalar type {context}"))),
        }
    }

    // ---- kernels and declarations ----

    fn kernel(&mut self) -> PResult<(Kernel, Span)> {
        let start = self.expect_word("kernel", "to start a kernel")?;
        let (name, name_span) = self.ident("a kernel name after `kernel`")?;
        self.expect_word("dims", &format!("after the name of kernel `{name}`"))?;
        self.expect_punct('(', "after `dims`")?;
        let (dims, dims_span) = self.uint("the number of grid dimensions")?;
        let dims = u8::try_from(dims)
            .map_err(|_| ParseError::new(format!("`dims({dims})`: expected 1 or 2"), dims_span))?;
        self.expect_punct(')', "after the number of dimensions")?;
        let default = if self.is_word("grid") {
            self.bump();
            self.expect_punct('(', "after `grid`")?;
            let (w, _) = self.uint("the grid width")?;
            let h = if self.is_punct(',') {
                self.bump();
                self.uint("the grid height")?.0
            } else {
                1
            };
            self.expect_punct(')', "after the grid size")?;
            Some((w, h))
        } else {
            None
        };
        let header = self.since(start);
        self.expect_punct('{', &format!("to open the body of kernel `{name}`"))?;

        self.kernel = Kernel::new(name, Grid { dims, default });
        self.kernel.span = header;
        self.scope.clear();
        self.declarations()?;
        let body = self.block()?;
        self.expect_punct('}', &format!("to close kernel `{name}`"))?;
        self.kernel.body = body;
        Ok((std::mem::take(&mut self.kernel), name_span))
    }

    fn declarations(&mut self) -> PResult<()> {
        let mut params: HashMap<&str, Span> = HashMap::new();
        let mut buffers: HashMap<&str, Span> = HashMap::new();
        let mut scratch: Option<Span> = None;
        loop {
            let start = self.tok().span;
            let TokenKind::Word(kw) = self.tok().kind else {
                return Ok(());
            };
            match kw {
                "param" => {
                    self.bump();
                    let (name, span) = self.ident("a parameter name after `param`")?;
                    if let Some(first) = params.insert(name, span) {
                        return Err(ParseError::new(
                            format!("duplicate parameter `{name}` (first declared at {first})"),
                            span,
                        ));
                    }
                    self.expect_punct(':', &format!("after parameter `{name}`"))?;
                    let ty = self.scalar(&format!("for parameter `{name}`"))?;
                    self.expect_punct(';', &format!("after the declaration of `{name}`"))?;
                    self.kernel.params.push(Param {
                        name: name.to_string(),
                        ty,
                    });
                }
                "input" | "output" => {
                    self.bump();
                    let (name, span) = self.ident(&format!("a buffer name after `{kw}`"))?;
                    if let Some(first) = buffers.insert(name, span) {
                        return Err(ParseError::new(
                            format!("duplicate buffer `{name}` (first declared at {first})"),
                            span,
                        ));
                    }
                    self.expect_punct(':', &format!("after buffer `{name}`"))?;
                    if kw == "input" {
                        self.expect_punct('[', &format!("before the element type of `{name}`"))?;
                        let elem = self.scalar(&format!("for the elements of `{name}`"))?;
                        let default_len = if self.is_punct(';') {
                            self.bump();
                            Some(self.uint("the default length of an input")?.0)
                        } else {
                            None
                        };
                        self.expect_punct(']', &format!("after the element type of `{name}`"))?;
                        let min_len = if matches!(self.tok().kind, TokenKind::Word("min_len")) {
                            self.bump();
                            self.uint(&format!("the fewest elements of `{name}` after `min_len`"))?
                                .0
                        } else {
                            0
                        };
                        self.kernel.inputs.push(Input {
                            name: name.to_string(),
                            elem,
                            default_len,
                            min_len,
                        });
                    } else {
                        let elem = self.scalar(&format!("for output `{name}`"))?;
                        self.kernel.outputs.push(Output {
                            name: name.to_string(),
                            elem,
                        });
                    }
                    self.expect_punct(';', &format!("after the declaration of `{name}`"))?;
                }
                "scratch" => {
                    self.bump();
                    if let Some(first) = scratch {
                        return Err(ParseError::new(
                            format!("duplicate `scratch` declaration (first at {first})"),
                            start,
                        ));
                    }
                    scratch = Some(start);
                    self.expect_punct(':', "after `scratch`")?;
                    self.expect_punct('[', "before the scratch element type")?;
                    let elem = self.scalar("for the scratch elements")?;
                    self.expect_punct(';', "after the scratch element type")?;
                    let (per_invocation, _) = self.uint("the scratch elements per invocation")?;
                    self.expect_punct(']', "after the scratch size")?;
                    let layout = match self.tok().kind {
                        TokenKind::Word("thread-major") => ScratchLayout::ThreadMajor,
                        TokenKind::Word("interleaved") => ScratchLayout::Interleaved,
                        TokenKind::Word("workgroup") => ScratchLayout::Workgroup,
                        TokenKind::Word(w) => {
                            return Err(ParseError::new(
                                format!("unknown scratch layout `{w}`; the layouts are `thread-major` (the default), `interleaved` and `workgroup`"),
                                self.tok().span,
                            ))
                        }
                        _ => ScratchLayout::ThreadMajor,
                    };
                    if matches!(self.tok().kind, TokenKind::Word(_)) {
                        self.bump();
                    }
                    self.expect_punct(';', "after the scratch declaration")?;
                    self.kernel.scratch = Some(Scratch {
                        elem,
                        per_invocation,
                        layout,
                    });
                }
                _ => return Ok(()),
            }
        }
    }

    // ---- expressions ----

    fn add(&mut self, e: Expr, span: Span) -> ExprId {
        self.kernel.add_spanned(e, span)
    }

    /// `('let' IDENT '=' expr ';')* expr`, iterative over the lets so chains of any length parse.
    fn block(&mut self) -> PResult<ExprId> {
        let mut lets: Vec<(VarId, ExprId, Span, &'s str)> = Vec::new();
        let result = self.block_lets(&mut lets);
        // Leave the scope as it was, on success and on error alike.
        for &(_, _, _, name) in &lets {
            self.unbind(name);
        }
        let mut e = result?;
        for (var, value, span, _) in lets.into_iter().rev() {
            e = self.add(
                Expr::Let {
                    var,
                    value,
                    body: e,
                },
                span,
            );
        }
        Ok(e)
    }

    fn block_lets(&mut self, lets: &mut Vec<(VarId, ExprId, Span, &'s str)>) -> PResult<ExprId> {
        while self.is_word("let") {
            let start = self.bump().span;
            let (name, _) = self.ident("a variable name after `let`")?;
            self.expect_punct('=', &format!("after `let {name}`"))?;
            let value = self.expr()?;
            self.expect_punct(';', &format!("after the value of `let {name}`"))?;
            let var = self.bind(name);
            lets.push((var, value, self.since(start), name));
        }
        self.expr()
    }

    fn bind(&mut self, name: &'s str) -> VarId {
        let var = self.kernel.add_var(name);
        self.scope.entry(name).or_default().push(var);
        var
    }

    fn unbind(&mut self, name: &str) {
        if let Some(stack) = self.scope.get_mut(name) {
            stack.pop();
        }
    }

    /// `primary ('.' INT)*`, with a bound on nesting so deep input gives an error, not a stack overflow.
    fn expr(&mut self) -> PResult<ExprId> {
        if self.depth >= MAX_NESTING {
            return Err(ParseError::new(
                format!("expression nested too deeply (more than {MAX_NESTING} levels)"),
                self.tok().span,
            ));
        }
        self.depth += 1;
        let r = crate::stack::with_room(|| self.postfix());
        self.depth -= 1;
        r
    }

    fn postfix(&mut self) -> PResult<ExprId> {
        let start = self.tok().span;
        let mut e = self.primary()?;
        while self.is_punct('.') {
            self.bump();
            let (index, _) = self.uint("a tuple index after `.`")?;
            e = self.add(Expr::Proj { tuple: e, index }, self.since(start));
        }
        Ok(e)
    }

    fn primary(&mut self) -> PResult<ExprId> {
        let t = self.tok().clone();
        let start = t.span;
        match t.kind {
            TokenKind::Int {
                negative,
                magnitude,
                suffix,
            } => {
                self.bump();
                let lit = int_literal(negative, magnitude, suffix, self.text(start), start)?;
                Ok(self.add(Expr::Const(lit), start))
            }
            TokenKind::Float(bits) => {
                self.bump();
                Ok(self.add(Expr::Const(Literal::F32(bits)), start))
            }
            TokenKind::Punct('$') => {
                self.bump();
                let (name, span) = self.ident("a parameter name after `$`")?;
                let index = self
                    .kernel
                    .param_index(name)
                    .ok_or_else(|| ParseError::new(format!("unknown parameter `${name}`"), span))?;
                Ok(self.add(Expr::Param(index), self.since(start)))
            }
            TokenKind::Punct('(') => self.tuple(start),
            TokenKind::Punct('{') => {
                self.bump();
                let e = self.block()?;
                self.expect_punct('}', "to close the block")?;
                Ok(e)
            }
            TokenKind::Word(w) => self.word(w, start),
            _ => Err(self.unexpected("an expression")),
        }
    }

    fn text(&self, span: Span) -> &'s str {
        &self.src[span.start as usize..span.end as usize]
    }

    /// `()`, `(e,)`, `(e)`, `(e, e, ...)`.
    fn tuple(&mut self, start: Span) -> PResult<ExprId> {
        self.bump();
        let mut items = Vec::new();
        let mut trailing_comma = false;
        while !self.is_punct(')') {
            items.push(self.expr()?);
            trailing_comma = false;
            if self.is_punct(',') {
                self.bump();
                trailing_comma = true;
            } else if !self.is_punct(')') {
                return Err(self.unexpected("`,` or `)` in a parenthesized expression"));
            }
        }
        self.bump();
        if items.len() == 1 && !trailing_comma {
            return Ok(items[0]);
        }
        Ok(self.add(Expr::Tuple(items), self.since(start)))
    }

    /// `'(' expr (',' expr)* ')'` after the name of `op`, which takes exactly `arity` operands.
    fn args(&mut self, op: &str, op_span: Span, arity: usize) -> PResult<Vec<ExprId>> {
        self.expect_punct('(', &format!("after `{op}`"))?;
        let mut args = Vec::new();
        if !self.is_punct(')') {
            loop {
                args.push(self.expr()?);
                if self.is_punct(',') {
                    self.bump();
                } else if self.is_punct(')') {
                    break;
                } else {
                    return Err(self.unexpected(&format!("`)` after arguments of `{op}`")));
                }
            }
        }
        self.bump();
        if args.len() != arity {
            let plural = if arity == 1 { "" } else { "s" };
            return Err(ParseError::new(
                format!("`{op}` takes {arity} operand{plural}, found {}", args.len()),
                self.since(op_span),
            ));
        }
        Ok(args)
    }

    /// `'<' scalar '>'` after `op`.
    fn type_arg(&mut self, op: &str) -> PResult<Scalar> {
        self.expect_punct('<', &format!("after `{op}`"))?;
        let s = self.scalar(&format!("in `{op}<...>`"))?;
        self.expect_punct('>', &format!("after the type of `{op}`"))?;
        Ok(s)
    }

    fn word(&mut self, w: &'s str, start: Span) -> PResult<ExprId> {
        let lit = |l| Some(Expr::Const(l));
        let leaf = match w {
            "true" => lit(Literal::Bool(true)),
            "false" => lit(Literal::Bool(false)),
            "inf" => lit(Literal::f32(f32::INFINITY)),
            "nan" => lit(Literal::F32(f32::NAN.to_bits())),
            "token_start" => Some(Expr::TokenStart),
            _ => None,
        };
        if let Some(e) = leaf {
            self.bump();
            return Ok(self.add(e, start));
        }
        if let Some(op) = PrimOp::from_name(w) {
            self.bump();
            let args = self.args(w, start, op.arity())?;
            return Ok(self.add(Expr::Prim { op, args }, self.since(start)));
        }
        let e = match w {
            "f32_bits" => {
                self.bump();
                self.expect_punct('(', "after `f32_bits`")?;
                let (bits, _) = self.uint("the bits of `f32_bits`")?;
                self.expect_punct(')', "after the bits of `f32_bits`")?;
                Expr::Const(Literal::F32(bits))
            }
            "global_id" | "grid_size" => {
                self.bump();
                self.expect_punct('.', &format!("after `{w}`"))?;
                let axis = match self.tok().kind {
                    TokenKind::Word("x") => Axis::X,
                    TokenKind::Word("y") => Axis::Y,
                    _ => return Err(self.unexpected(&format!("`x` or `y` after `{w}.`"))),
                };
                self.bump();
                if w == "global_id" {
                    Expr::GlobalId(axis)
                } else {
                    Expr::GridSize(axis)
                }
            }
            // `len(b)` is the length of input `b`; `len` alone stays a name (no value can be called).
            "len"
                if matches!(
                    self.tokens.get(self.pos + 1).map(|t| &t.kind),
                    Some(TokenKind::Punct('('))
                ) =>
            {
                self.bump();
                self.expect_punct('(', "after `len`")?;
                let (name, at) = self.ident("an input buffer's name in `len(..)`")?;
                let buffer = self
                    .kernel
                    .input_index(name)
                    .ok_or_else(|| ParseError::new(format!("unknown input buffer `{name}`"), at))?;
                self.expect_punct(')', &format!("after `len({name}`"))?;
                Expr::Len(buffer)
            }
            "cast" | "bitcast" => {
                self.bump();
                let to = self.type_arg(w)?;
                let arg = self.args(w, start, 1)?[0];
                if w == "cast" {
                    Expr::Cast { to, arg }
                } else {
                    Expr::Bitcast { to, arg }
                }
            }
            "vec_fill" => {
                self.bump();
                self.expect_punct('<', "after `vec_fill`")?;
                let (len, _) = self.uint("the length of `vec_fill`")?;
                self.expect_punct('>', "after the length of `vec_fill`")?;
                let value = self.args(w, start, 1)?[0];
                Expr::VecFill { len, value }
            }
            "vec_index" => {
                self.bump();
                let a = self.args(w, start, 2)?;
                Expr::VecIndex {
                    vec: a[0],
                    index: a[1],
                }
            }
            "vec_write" => {
                self.bump();
                let a = self.args(w, start, 3)?;
                Expr::VecWrite {
                    vec: a[0],
                    index: a[1],
                    value: a[2],
                }
            }
            "scratch_load" => {
                self.bump();
                let elem = self.type_arg(w)?;
                let a = self.args(w, start, 2)?;
                Expr::ScratchLoad {
                    elem,
                    token: a[0],
                    offset: a[1],
                }
            }
            "scratch_store" => {
                self.bump();
                let a = self.args(w, start, 3)?;
                Expr::ScratchStore {
                    token: a[0],
                    offset: a[1],
                    value: a[2],
                }
            }
            "if" => {
                self.bump();
                let cond = self.expr()?;
                self.expect_punct('{', "to open the `then` block of `if`")?;
                let then = self.block()?;
                self.expect_punct('}', "to close the `then` block of `if`")?;
                self.expect_word("else", "after the `then` block of `if`")?;
                self.expect_punct('{', "to open the `else` block of `if`")?;
                let els = self.block()?;
                self.expect_punct('}', "to close the `else` block of `if`")?;
                Expr::Cond { cond, then, els }
            }
            "while" => return self.while_loop(start),
            _ if is_reserved(w) => return Err(self.unexpected("an expression")),
            _ => {
                self.bump();
                if self.is_punct('[') {
                    let buffer = self.kernel.input_index(w).ok_or_else(|| {
                        ParseError::new(format!("unknown input buffer `{w}`"), start)
                    })?;
                    self.bump();
                    let index = self.expr()?;
                    self.expect_punct(']', &format!("after the index into `{w}`"))?;
                    Expr::Load { buffer, index }
                } else {
                    let var = self
                        .scope
                        .get(w)
                        .and_then(|s| s.last().copied())
                        .ok_or_else(|| ParseError::new(format!("unknown variable `{w}`"), start))?;
                    Expr::Var(var)
                }
            }
        };
        Ok(self.add(e, self.since(start)))
    }

    /// `'while' IDENT '=' expr '{' block '}' 'do' '{' block '}'`.
    fn while_loop(&mut self, start: Span) -> PResult<ExprId> {
        self.bump();
        let (name, _) = self.ident("a state variable name after `while`")?;
        self.expect_punct('=', &format!("after `while {name}`"))?;
        let init = self.expr()?;
        let state = self.bind(name);
        let parts = self.while_blocks();
        self.unbind(name);
        let (cond, body) = parts?;
        Ok(self.add(
            Expr::While {
                state,
                init,
                cond,
                body,
            },
            self.since(start),
        ))
    }

    fn while_blocks(&mut self) -> PResult<(ExprId, ExprId)> {
        self.expect_punct('{', "to open the condition of `while`")?;
        let cond = self.block()?;
        self.expect_punct('}', "to close the condition of `while`")?;
        self.expect_word("do", "after the condition of `while`")?;
        self.expect_punct('{', "to open the body of `while`")?;
        let body = self.block()?;
        self.expect_punct('}', "to close the body of `while`")?;
        Ok((cond, body))
    }
}

/// Checks an integer literal against the range of its suffix's type.
fn int_literal(
    negative: bool,
    magnitude: u64,
    suffix: Option<Suffix>,
    text: &str,
    span: Span,
) -> PResult<Literal> {
    let out_of_range = |ty: &str| {
        ParseError::new(
            format!("integer literal `{text}` is out of range for `{ty}`"),
            span,
        )
    };
    match suffix {
        Some(Suffix::I) => {
            let v = if negative {
                -i64::try_from(magnitude).map_err(|_| out_of_range("i32"))?
            } else {
                i64::try_from(magnitude).map_err(|_| out_of_range("i32"))?
            };
            i32::try_from(v)
                .map(Literal::I32)
                .map_err(|_| out_of_range("i32"))
        }
        Some(Suffix::U) if negative => Err(ParseError::new(
            format!("integer literal `{text}` is negative but `u32` is unsigned"),
            span,
        )),
        Some(Suffix::U) => u32::try_from(magnitude)
            .map(Literal::U32)
            .map_err(|_| out_of_range("u32")),
        None => Err(ParseError::new(
            format!(
                "integer literal `{text}` needs a type suffix: `{text}i` for i32 or `{text}u` for u32"
            ),
            span,
        )),
    }
}
