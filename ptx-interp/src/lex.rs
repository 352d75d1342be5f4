//! Tokens of PTX text, each with its line and column (comments dropped).

use crate::ParseError;

/// What a token is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum Tok {
    /// An identifier, directive, opcode or register: `ld.param.u64`, `.reg`, `%r1`, `%tid.x`, `$L_1`.
    Word(String),
    /// A number as written: `4`, `0x3f800000`, `0f3F800000`, `8.0`.
    Number(String),
    /// One punctuation character: `, ; : [ ] { } ( ) < > + - @ !`.
    Punct(char),
}

/// A token and where it starts (1-based).
#[derive(Clone, Debug)]
pub(crate) struct Token {
    pub tok: Tok,
    pub line: u32,
    pub col: u32,
}

fn word_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '$' | '%' | '.')
}

/// Splits `src` into tokens; `//` and `/* */` comments are skipped.
pub(crate) fn lex(src: &str) -> Result<Vec<Token>, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let (mut i, mut line, mut col) = (0usize, 1u32, 1u32);
    let mut out = Vec::new();
    let advance = |i: &mut usize, line: &mut u32, col: &mut u32, c: char| {
        *i += 1;
        if c == '\n' {
            *line += 1;
            *col = 1;
        } else {
            *col += 1;
        }
    };
    while i < chars.len() {
        let c = chars[i];
        let (l0, c0) = (line, col);
        if c.is_whitespace() {
            advance(&mut i, &mut line, &mut col, c);
        } else if c == '/' && chars.get(i + 1) == Some(&'/') {
            while i < chars.len() && chars[i] != '\n' {
                {
                    let ch = chars[i];
                    advance(&mut i, &mut line, &mut col, ch);
                }
            }
        } else if c == '/' && chars.get(i + 1) == Some(&'*') {
            loop {
                if i + 1 >= chars.len() {
                    return Err(ParseError::at(l0, c0, "unterminated `/*` comment"));
                }
                if chars[i] == '*' && chars[i + 1] == '/' {
                    advance(&mut i, &mut line, &mut col, '*');
                    advance(&mut i, &mut line, &mut col, '/');
                    break;
                }
                {
                    let ch = chars[i];
                    advance(&mut i, &mut line, &mut col, ch);
                }
            }
        } else if c == '"' {
            // A string (of a `.pragma`): one word, quotes included.
            let start = i;
            loop {
                let ch = chars[i];
                advance(&mut i, &mut line, &mut col, ch);
                if i >= chars.len() {
                    return Err(ParseError::at(l0, c0, "unterminated string"));
                }
                if chars[i] == '"' {
                    advance(&mut i, &mut line, &mut col, '"');
                    break;
                }
            }
            out.push(Token {
                tok: Tok::Word(chars[start..i].iter().collect()),
                line: l0,
                col: c0,
            });
        } else if c.is_ascii_digit() {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '.') {
                {
                    let ch = chars[i];
                    advance(&mut i, &mut line, &mut col, ch);
                }
            }
            let text: String = chars[start..i].iter().collect();
            out.push(Token {
                tok: Tok::Number(text),
                line: l0,
                col: c0,
            });
        } else if word_char(c) {
            let start = i;
            while i < chars.len() && word_char(chars[i]) {
                {
                    let ch = chars[i];
                    advance(&mut i, &mut line, &mut col, ch);
                }
            }
            let text: String = chars[start..i].iter().collect();
            out.push(Token {
                tok: Tok::Word(text),
                line: l0,
                col: c0,
            });
        } else if ",;:[]{}()<>+-@!".contains(c) {
            advance(&mut i, &mut line, &mut col, c);
            out.push(Token {
                tok: Tok::Punct(c),
                line: l0,
                col: c0,
            });
        } else {
            return Err(ParseError::at(
                l0,
                c0,
                format!("unexpected character `{c}`"),
            ));
        }
    }
    Ok(out)
}
