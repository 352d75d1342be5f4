//! Source locations of parsed nodes.

use std::fmt;

/// A byte range in a source text, with the 1-based line and column of its start.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Span {
    /// Byte offset of the first character.
    pub start: u32,
    /// Byte offset one past the last character.
    pub end: u32,
    /// 1-based line of `start`.
    pub line: u32,
    /// 1-based column (in characters) of `start`.
    pub col: u32,
}

impl Span {
    /// Whether this span is the placeholder of a node that was not parsed.
    pub fn is_unknown(&self) -> bool {
        self.line == 0
    }
}

impl fmt::Display for Span {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_unknown() {
            write!(f, "<built>")
        } else {
            write!(f, "{}:{}", self.line, self.col)
        }
    }
}

/// Renders `line:col: message` with the source line and a caret under the span.
pub fn render_snippet(file: &str, source: &str, span: Span, message: &str) -> String {
    if span.is_unknown() {
        return format!("{file}: {message}");
    }
    let line_text = source.lines().nth(span.line as usize - 1).unwrap_or("");
    let col = span.col.max(1) as usize;
    let width = {
        let len = span.end.saturating_sub(span.start) as usize;
        let rest = line_text.chars().count().saturating_sub(col - 1);
        len.clamp(1, rest.max(1))
    };
    let gutter = span.line.to_string().len();
    format!(
        "{file}:{}:{}: {message}\n{:gutter$} |\n{} | {line_text}\n{:gutter$} | {}{}",
        span.line,
        span.col,
        "",
        span.line,
        "",
        " ".repeat(col - 1),
        "^".repeat(width),
    )
}
