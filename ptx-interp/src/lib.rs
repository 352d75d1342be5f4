//! An interpreter of the PTX subset that lalo's producers emit, written from NVIDIA's *PTX ISA* manual (version
//! 8.x) and used by tests only: it reads PTX text, never a printer's data structures, so that a printed module's
//! meaning is checked against the manual rather than against the printer's intent.
//!
//! The subset: `.entry` functions with 32- and 64-bit integer parameters; `.reg` registers of `.b32`, `.u32`,
//! `.s32`, `.f32`, `.b64`, `.u64`, `.s64` and `.pred`; `.local` arrays; `mov`, `ld`/`st` on the param, global,
//! local and generic spaces, `cvta`; integer `add`, `sub`, `mul.lo|hi|wide`, `mad.lo`, `div`, `rem`, `and`,
//! `or`, `xor`, `not`, `shl`, `shr`, `min`, `max`, `neg`, `abs`; f32 `add|sub|mul|div.rn`, `fma.rn`, `sqrt.rn`,
//! `min`, `max`, `neg`, `abs`;
//! `setp` with every comparison, `selp`, `cvt`; `bra` and `ret`, each with an optional guard.
//!
//! It is stricter than hardware where hardware's answer is not defined: reading a register or local byte
//! before it is written, an out-of-bounds or misaligned access, integer division by zero, and an f32 add,
//! sub or mul without `.rn` (which ptxas may contract into an fma) are errors, not values.

mod exec;
mod inst;
mod lex;
mod parse;

pub use exec::{run, Arg, Buffer, Launch, Memory, RunStats};
pub use inst::{Op, Ty, Width};
pub use parse::{parse, Entry, LocalArray, Module, Param};

/// PTX text that is not in the subset, with where.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{line}:{col}: {message}")]
pub struct ParseError {
    pub line: u32,
    pub col: u32,
    pub message: String,
}

impl ParseError {
    pub(crate) fn at(line: u32, col: u32, message: impl Into<String>) -> ParseError {
        ParseError {
            line,
            col,
            message: message.into(),
        }
    }
}

/// A run that could not go on: the thread, the instruction and why.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ExecError {
    /// The arguments do not fit the entry.
    #[error("{0}")]
    Setup(String),
    /// An instruction whose result the subset does not define.
    #[error("thread {tid:?} of block {ctaid:?}, line {line} `{opcode}`: {message}")]
    At {
        ctaid: [u32; 3],
        tid: [u32; 3],
        line: u32,
        opcode: String,
        message: String,
    },
}

impl ExecError {
    pub(crate) fn setup(message: String) -> ExecError {
        ExecError::Setup(message)
    }

    pub(crate) fn at(
        ctaid: [u32; 3],
        tid: [u32; 3],
        line: u32,
        opcode: &str,
        message: impl Into<String>,
    ) -> ExecError {
        ExecError::At {
            ctaid,
            tid,
            line,
            opcode: opcode.to_string(),
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests;
