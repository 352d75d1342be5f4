//! The `.lalo` text format: lexer, parser and printer (grammar in docs/ir.md).
//!
//! Printing is canonical and idempotent, and `parse_module(&print_module(m))` is alpha-equal to `m`
//! (see [`crate::eq::modules_equal`]) for every module whose binder-containing nodes are not shared.

mod lexer;
mod parser;
mod printer;
#[cfg(test)]
mod tests;

pub use parser::parse_module;
pub use printer::{print_expr, print_kernel, print_module};

use crate::span::{render_snippet, Span};
use crate::types::Scalar;
use crate::PrimOp;

/// Deepest expression nesting the parser accepts (let chains do not count: they parse iteratively).
pub const MAX_NESTING: usize = 2_000;

/// A syntax or name-resolution error, with the location of the offending text.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{span}: {message}")]
pub struct ParseError {
    /// What went wrong, e.g. "unknown variable `x`".
    pub message: String,
    /// Where it went wrong.
    pub span: Span,
}

impl ParseError {
    /// An error with `message` at `span`.
    pub fn new(message: impl Into<String>, span: Span) -> ParseError {
        ParseError {
            message: message.into(),
            span,
        }
    }

    /// `file:line:col: message`, then the source line with a caret under the span.
    pub fn render(&self, file: &str, source: &str) -> String {
        render_snippet(file, source, self.span, &self.message)
    }
}

/// Words of the grammar that cannot name a variable, parameter, buffer or kernel.
pub const KEYWORDS: &[&str] = &[
    "kernel",
    "dims",
    "grid",
    "param",
    "input",
    "output",
    "scratch",
    "let",
    "if",
    "else",
    "while",
    "do",
    "true",
    "false",
    "inf",
    "nan",
    "f32_bits",
    "global_id",
    "grid_size",
    "cast",
    "bitcast",
    "vec_fill",
    "vec_index",
    "vec_write",
    "token_start",
    "scratch_load",
    "scratch_store",
];

/// Whether `word` is a keyword, a scalar type or an operation name (so not an identifier).
pub fn is_reserved(word: &str) -> bool {
    KEYWORDS.contains(&word)
        || Scalar::from_name(word).is_some()
        || PrimOp::from_name(word).is_some()
}

/// Whether `name` can be written as an identifier: `[A-Za-z_][A-Za-z0-9_]*` and not reserved.
pub fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !is_reserved(name)
}
