//! A small CSV writer and reader (RFC 4180 quoting) for the benchmark tables.
//!
//! Every table has a fixed header; a row is a list of fields in header order. Empty fields stand for
//! "not measured" (e.g. the time of a stage that ran out of budget).

use anyhow::{bail, Context, Result};
use std::path::Path;

/// A table: a header and rows of the same width.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Table {
    /// Column names.
    pub header: Vec<String>,
    /// Rows, each as wide as the header.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// An empty table with these columns.
    pub fn new(header: &[&str]) -> Table {
        Table {
            header: header.iter().map(|s| s.to_string()).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row; it must be as wide as the header.
    pub fn push(&mut self, row: Vec<String>) {
        assert_eq!(
            row.len(),
            self.header.len(),
            "a CSV row must have one field per column"
        );
        self.rows.push(row);
    }

    /// The index of column `name`.
    pub fn column(&self, name: &str) -> Result<usize> {
        self.header.iter().position(|h| h == name).with_context(|| {
            format!(
                "the table has no column `{name}` (columns: {})",
                self.header.join(", ")
            )
        })
    }

    /// The field of `row` in column `name` (empty when the column is missing).
    pub fn get<'a>(&self, row: &'a [String], name: &str) -> &'a str {
        self.column(name)
            .ok()
            .and_then(|i| row.get(i))
            .map_or("", String::as_str)
    }

    /// The table as CSV text, header first, `\n` line ends.
    pub fn to_csv(&self) -> String {
        let mut out = String::new();
        for line in std::iter::once(&self.header).chain(&self.rows) {
            let fields: Vec<String> = line.iter().map(|f| quote(f)).collect();
            out.push_str(&fields.join(","));
            out.push('\n');
        }
        out
    }

    /// Writes the table to `path`, creating its folder.
    pub fn write(&self, path: &Path) -> Result<()> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create `{}`", dir.display()))?;
        }
        std::fs::write(path, self.to_csv())
            .with_context(|| format!("cannot write `{}`", path.display()))
    }

    /// Parses CSV text written by [`Table::to_csv`] (or any RFC 4180 file with a header).
    pub fn parse(text: &str) -> Result<Table> {
        let mut records = parse_records(text)?.into_iter();
        let Some(header) = records.next() else {
            bail!("empty CSV: no header line");
        };
        let mut table = Table {
            header,
            rows: Vec::new(),
        };
        for (i, row) in records.enumerate() {
            if row.len() != table.header.len() {
                bail!(
                    "CSV record {} has {} fields, the header has {}",
                    i + 2,
                    row.len(),
                    table.header.len()
                );
            }
            table.rows.push(row);
        }
        Ok(table)
    }

    /// Reads and parses the CSV file at `path`.
    pub fn read(path: &Path) -> Result<Table> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read `{}`", path.display()))?;
        Table::parse(&text).with_context(|| format!("{}", path.display()))
    }
}

/// A field, quoted when it holds a comma, a quote or a line break.
fn quote(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

fn parse_records(text: &str) -> Result<Vec<Vec<String>>> {
    let mut records = Vec::new();
    let mut record = Vec::new();
    let mut field = String::new();
    let mut chars = text.chars().peekable();
    let (mut line, mut in_quotes, mut quoted) = (1usize, false, false);
    while let Some(c) = chars.next() {
        match (c, in_quotes) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                field.push('"');
            }
            ('"', true) => in_quotes = false,
            ('"', false) if field.is_empty() && !quoted => {
                in_quotes = true;
                quoted = true;
            }
            ('"', false) => bail!("line {line}: a quote inside an unquoted field"),
            (',', false) => {
                record.push(std::mem::take(&mut field));
                quoted = false;
            }
            ('\r', false) if chars.peek() == Some(&'\n') => {}
            ('\n', false) => {
                record.push(std::mem::take(&mut field));
                records.push(std::mem::take(&mut record));
                quoted = false;
                line += 1;
            }
            (c, _) => {
                if c == '\n' {
                    line += 1;
                }
                field.push(c);
            }
        }
    }
    if in_quotes {
        bail!("line {line}: a quoted field is not closed");
    }
    if !field.is_empty() || !record.is_empty() || quoted {
        record.push(field);
        records.push(record);
    }
    Ok(records)
}

/// A float field: empty for `None`, else the shortest text that reads back exactly.
pub fn float(v: Option<f64>) -> String {
    v.map_or(String::new(), |v| format!("{v}"))
}

/// An optional integer field.
pub fn int<T: std::fmt::Display>(v: Option<T>) -> String {
    v.map_or(String::new(), |v| v.to_string())
}
