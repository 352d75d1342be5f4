//! The tokenizer of the `.lalo` format.

use crate::span::Span;

/// The type suffix of an integer literal.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Suffix {
    /// `5i`
    I,
    /// `5u`
    U,
}

/// What a token is.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum TokenKind<'s> {
    /// A word: an identifier, a keyword or an operation name.
    Word(&'s str),
    /// An integer: `-` sign, magnitude and optional type suffix.
    Int {
        negative: bool,
        magnitude: u64,
        suffix: Option<Suffix>,
    },
    /// A float literal written with digits, or `-inf`: its exact bits.
    Float(u32),
    /// One of `( ) { } [ ] < > , ; : . = $`.
    Punct(char),
    /// A character sequence that is no token; the parser reports it when it gets there.
    Error(String),
    /// The end of the source.
    Eof,
}

/// A token with its source span.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Token<'s> {
    pub kind: TokenKind<'s>,
    pub span: Span,
}

/// Splits `source` into tokens, ending with `Eof` or, at the first bad character, with `Error`.
pub(crate) fn tokenize(source: &str) -> Vec<Token<'_>> {
    let mut lexer = Lexer {
        src: source,
        pos: 0,
        line: 1,
        col: 1,
        after_dot: false,
    };
    let mut tokens = Vec::new();
    loop {
        let token = lexer.next_token();
        let stop = matches!(token.kind, TokenKind::Eof | TokenKind::Error(_));
        tokens.push(token);
        if stop {
            return tokens;
        }
    }
}

struct Lexer<'s> {
    src: &'s str,
    pos: usize,
    line: u32,
    col: u32,
    /// The previous token was `.`: digits form a bare tuple index, so `t.1.0` is not `t` `.` `1.0`.
    after_dot: bool,
}

fn is_ident_start(c: char) -> bool {
    c.is_ascii_alphabetic() || c == '_'
}

fn is_ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

impl<'s> Lexer<'s> {
    /// A word: identifier characters, with single inner hyphens between letters as in the keyword
    /// `thread-major` (the text has no infix minus, so `a-b` cannot mean anything else).
    fn word(&mut self) -> &'s str {
        let start = self.pos;
        loop {
            self.eat_while(is_ident_char);
            let rest = &self.src[self.pos..];
            let mut cs = rest.chars();
            let joined =
                cs.next() == Some('-') && cs.next().is_some_and(|c| c.is_ascii_alphabetic());
            if !joined || !self.src[..self.pos].ends_with(|c: char| c.is_ascii_alphabetic()) {
                break;
            }
            self.bump();
        }
        &self.src[start..self.pos]
    }

    fn peek(&self) -> Option<char> {
        self.src[self.pos..].chars().next()
    }

    fn peek_at(&self, offset: usize) -> Option<char> {
        self.src
            .as_bytes()
            .get(self.pos + offset)
            .map(|&b| b as char)
    }

    fn bump(&mut self) -> Option<char> {
        let c = self.peek()?;
        self.pos += c.len_utf8();
        if c == '\n' {
            self.line += 1;
            self.col = 1;
        } else {
            self.col += 1;
        }
        Some(c)
    }

    fn eat_while(&mut self, f: impl Fn(char) -> bool) -> &'s str {
        let start = self.pos;
        while self.peek().is_some_and(&f) {
            self.bump();
        }
        &self.src[start..self.pos]
    }

    fn skip_trivia(&mut self) {
        loop {
            match self.peek() {
                Some(c) if c.is_whitespace() => {
                    self.bump();
                }
                Some('/') if self.peek_at(1) == Some('/') => {
                    self.eat_while(|c| c != '\n');
                }
                _ => return,
            }
        }
    }

    fn next_token(&mut self) -> Token<'s> {
        self.skip_trivia();
        let (start, line, col) = (self.pos, self.line, self.col);
        let after_dot = std::mem::replace(&mut self.after_dot, false);
        let kind = match self.peek() {
            None => TokenKind::Eof,
            Some(c) if after_dot && c.is_ascii_digit() => {
                let digits = self.eat_while(|c| c.is_ascii_digit());
                match digits.parse::<u64>() {
                    Ok(magnitude) => TokenKind::Int {
                        negative: false,
                        magnitude,
                        suffix: None,
                    },
                    Err(_) => TokenKind::Error(format!("tuple index `{digits}` is too large")),
                }
            }
            Some(c) if is_ident_start(c) => TokenKind::Word(self.word()),
            Some(c) if c.is_ascii_digit() => self.number(start),
            Some('-') => {
                let rest = &self.src[self.pos + 1..];
                if rest.starts_with(|c: char| c.is_ascii_digit()) {
                    self.number(start)
                } else if rest.starts_with("inf") && !rest[3..].starts_with(is_ident_char) {
                    for _ in 0..4 {
                        self.bump();
                    }
                    TokenKind::Float(f32::NEG_INFINITY.to_bits())
                } else {
                    self.bump();
                    TokenKind::Error(
                        "unexpected `-`: a negative literal is written without a space, as `-3i`, \
                         `-0.5` or `-inf`"
                            .to_string(),
                    )
                }
            }
            Some(c) if "(){}[]<>,;:.=$".contains(c) => {
                self.bump();
                self.after_dot = c == '.';
                TokenKind::Punct(c)
            }
            Some(c) => {
                self.bump();
                TokenKind::Error(format!("unexpected character `{}`", c.escape_debug()))
            }
        };
        Token {
            kind,
            span: Span {
                start: start as u32,
                end: self.pos as u32,
                line,
                col,
            },
        }
    }

    /// Lexes `-`? then a decimal or hex integer with an optional `i`/`u` suffix, or a float.
    fn number(&mut self, start: usize) -> TokenKind<'s> {
        let negative = self.peek() == Some('-');
        if negative {
            self.bump();
        }
        let hex = self.peek() == Some('0') && matches!(self.peek_at(1), Some('x' | 'X'));
        let magnitude = if hex {
            self.bump();
            self.bump();
            let digits = self.eat_while(|c| c.is_ascii_hexdigit());
            if digits.is_empty() {
                return TokenKind::Error("expected hexadecimal digits after `0x`".to_string());
            }
            u64::from_str_radix(digits, 16).ok()
        } else {
            let digits = self.eat_while(|c| c.is_ascii_digit());
            let fraction =
                self.peek() == Some('.') && self.peek_at(1).is_some_and(|c| c.is_ascii_digit());
            if fraction {
                self.bump();
                self.eat_while(|c| c.is_ascii_digit());
            }
            let exponent = matches!(self.peek(), Some('e' | 'E'))
                && match self.peek_at(1) {
                    Some('+' | '-') => self.peek_at(2).is_some_and(|c| c.is_ascii_digit()),
                    c => c.is_some_and(|c| c.is_ascii_digit()),
                };
            if exponent {
                self.bump();
                if matches!(self.peek(), Some('+' | '-')) {
                    self.bump();
                }
                self.eat_while(|c| c.is_ascii_digit());
            }
            if fraction || exponent {
                let text = &self.src[start..self.pos];
                if self.peek().is_some_and(is_ident_char) {
                    let suffix = self.eat_while(is_ident_char);
                    return TokenKind::Error(format!(
                        "unexpected suffix `{suffix}` on float literal `{text}`"
                    ));
                }
                // Rust's float parser is correctly rounded (overflow gives an infinity).
                return match text.parse::<f32>() {
                    Ok(v) => TokenKind::Float(v.to_bits()),
                    Err(_) => TokenKind::Error(format!("malformed float literal `{text}`")),
                };
            }
            digits.parse::<u64>().ok()
        };
        let suffix = match self.peek() {
            Some(c) if is_ident_char(c) => {
                let word = self.eat_while(is_ident_char);
                match word {
                    "i" => Some(Suffix::I),
                    "u" => Some(Suffix::U),
                    _ => {
                        return TokenKind::Error(format!(
                            "invalid suffix `{word}` on integer literal `{}` (expected `i` or `u`)",
                            &self.src[start..self.pos - word.len()]
                        ))
                    }
                }
            }
            _ => None,
        };
        match magnitude {
            Some(magnitude) => TokenKind::Int {
                negative,
                magnitude,
                suffix,
            },
            None => TokenKind::Error(format!(
                "integer literal `{}` is out of range",
                &self.src[start..self.pos]
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kinds(src: &str) -> Vec<TokenKind<'_>> {
        tokenize(src).into_iter().map(|t| t.kind).collect()
    }

    #[test]
    fn projection_digits_are_not_floats() {
        use TokenKind::*;
        assert_eq!(
            kinds("r.1.0"),
            vec![
                Word("r"),
                Punct('.'),
                Int {
                    negative: false,
                    magnitude: 1,
                    suffix: None
                },
                Punct('.'),
                Int {
                    negative: false,
                    magnitude: 0,
                    suffix: None
                },
                Eof
            ]
        );
    }

    #[test]
    fn numbers() {
        use TokenKind::*;
        assert_eq!(
            kinds("-3i 0xffu -0.0 1e-45 -inf"),
            vec![
                Int {
                    negative: true,
                    magnitude: 3,
                    suffix: Some(Suffix::I)
                },
                Int {
                    negative: false,
                    magnitude: 255,
                    suffix: Some(Suffix::U)
                },
                Float(0x8000_0000),
                Float(1),
                Float(0xff80_0000),
                Eof
            ]
        );
    }

    #[test]
    fn spans_count_lines_and_characters() {
        let toks = tokenize("// é\n  é");
        assert_eq!(toks.len(), 1);
        assert_eq!((toks[0].span.line, toks[0].span.col), (2, 3));
        assert!(matches!(toks[0].kind, TokenKind::Error(_)));
    }
}
