//! Buffer reads proven in range from the kernel's declared facts, so that a backend may read them without
//! the bounds check of the IR's load semantics (`docs/ir.md#reads-proven-in-range`).
//!
//! The one fact is an input's `min_len` (checked when inputs are bound). The proof recognises the index
//! a kernel writes to read field `k` of row `c` of a table of rows of `R` elements:
//!
//! ```text
//! c = min(x, sub(div(len(b), R), 1))      (either operand order; `sub(len(b), 1)` for R = 1)
//! b[add(mul(c, R), k)]                    (k < R; `mul(c, R)` alone for k = 0, `c` for R = 1)
//! ```
//!
//! With `min_len(b) >= R`, `len(b) / R >= 1`, so `c <= len(b) / R - 1` and `c * R + k <= len(b) - 1`, with
//! no wrap. Variables are followed to the value of their `let`; nothing else is assumed.

use crate::expr::{Expr, ExprId, Literal, PrimOp};
use crate::module::Kernel;
use crate::VarId;
use std::collections::HashMap;

/// The reads of one input buffer and how many were proven in range.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BufferReads {
    /// The input's name.
    pub buffer: String,
    /// Its reads in the kernel.
    pub reads: usize,
    /// Of them, proven in range.
    pub proven: usize,
}

/// Proves reads of a kernel in range.
pub struct Prover<'k> {
    k: &'k Kernel,
    lets: HashMap<VarId, ExprId>,
}

impl<'k> Prover<'k> {
    /// A prover for `k` (indexes its `let`s; a variable bound more than once is followed nowhere).
    pub fn new(k: &'k Kernel) -> Prover<'k> {
        let mut lets: HashMap<VarId, Option<ExprId>> = HashMap::new();
        for (_, e) in k.exprs.iter() {
            if let Expr::Let { var, value, .. } = e {
                lets.entry(*var)
                    .and_modify(|v| *v = None)
                    .or_insert(Some(*value));
            }
        }
        let lets = lets
            .into_iter()
            .filter_map(|(v, e)| Some((v, e?)))
            .collect();
        Prover { k, lets }
    }

    /// Whether reading input `buffer` at `index` is proven in range.
    pub fn in_range(&self, buffer: u32, index: ExprId) -> bool {
        let Some(input) = self.k.inputs.get(buffer as usize) else {
            return false;
        };
        let min_len = input.min_len;
        let (row, rows_of, field) = match self.prim(index) {
            Some((PrimOp::Add, [a, b])) => match (self.row_times(a), self.lit(b)) {
                (Some((c, r)), Some(k)) => (c, r, k),
                _ => return false,
            },
            Some((PrimOp::Mul, _)) => match self.row_times(index) {
                Some((c, r)) => (c, r, 0),
                None => return false,
            },
            _ => (index, 1, 0),
        };
        rows_of >= 1 && field < rows_of && min_len >= rows_of && self.row(row, buffer, rows_of)
    }

    /// The reads of each input and how many are proven in range.
    pub fn reads(&self) -> Vec<BufferReads> {
        let mut out: Vec<BufferReads> = self
            .k
            .inputs
            .iter()
            .map(|i| BufferReads {
                buffer: i.name.clone(),
                reads: 0,
                proven: 0,
            })
            .collect();
        for (_, e) in self.k.exprs.iter() {
            if let Expr::Load { buffer, index } = e {
                if let Some(r) = out.get_mut(*buffer as usize) {
                    r.reads += 1;
                    r.proven += usize::from(self.in_range(*buffer, *index));
                }
            }
        }
        out
    }

    /// `c` and `R` of `mul(c, R)` (either order).
    fn row_times(&self, e: ExprId) -> Option<(ExprId, u32)> {
        match self.prim(e)? {
            (PrimOp::Mul, [a, b]) => match (self.lit(a), self.lit(b)) {
                (_, Some(r)) => Some((a, r)),
                (Some(r), None) => Some((b, r)),
                _ => None,
            },
            _ => None,
        }
    }

    /// Whether `c` is `min(x, sub(div(len(buffer), R), 1))` (or `sub(len(buffer), 1)` for R = 1).
    fn row(&self, c: ExprId, buffer: u32, rows_of: u32) -> bool {
        let Some((PrimOp::Min, [a, b])) = self.prim(c) else {
            return false;
        };
        self.last_row(a, buffer, rows_of) || self.last_row(b, buffer, rows_of)
    }

    /// Whether `e` is `len(buffer) / rows_of - 1`.
    fn last_row(&self, e: ExprId, buffer: u32, rows_of: u32) -> bool {
        let Some((PrimOp::Sub, [rows, one])) = self.prim(e) else {
            return false;
        };
        if self.lit(one) != Some(1) {
            return false;
        }
        let is_len =
            |e: ExprId| matches!(self.k.expr(self.value_of(e)), Expr::Len(b) if *b == buffer);
        match self.prim(rows) {
            Some((PrimOp::Div, [len, r])) => is_len(len) && self.lit(r) == Some(rows_of),
            _ => rows_of == 1 && is_len(rows),
        }
    }

    /// The operation and operands of the `u32` primitive `e` stands for (through `let`s).
    fn prim(&self, e: ExprId) -> Option<(PrimOp, [ExprId; 2])> {
        match self.k.expr(self.value_of(e)) {
            Expr::Prim { op, args } if args.len() == 2 => Some((*op, [args[0], args[1]])),
            _ => None,
        }
    }

    /// The `u32` literal `e` stands for.
    fn lit(&self, e: ExprId) -> Option<u32> {
        match self.k.expr(self.value_of(e)) {
            Expr::Const(Literal::U32(v)) => Some(*v),
            _ => None,
        }
    }

    /// `e`, or the value of the `let` of the variable it is (repeatedly).
    fn value_of(&self, mut e: ExprId) -> ExprId {
        for _ in 0..64 {
            match self.k.expr(e) {
                Expr::Var(v) => match self.lets.get(v) {
                    Some(&value) => e = value,
                    None => return e,
                },
                _ => return e,
            }
        }
        e
    }
}
