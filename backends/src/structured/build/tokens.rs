//! Memory tokens and scratch accesses: effects are emitted in evaluation order, which must keep the order of
//! their tokens.

use super::{BuildError, FormBuilder, Val};
use crate::structured::{BinOp, Inst, Stmt, ValueId};
use lalo_ir::{ExprId, Scalar};

/// What the builder knows of a token: effects are emitted in evaluation order, which is token order as long
/// as no token is used after a store (or a move into a loop's or an `if`'s state) consumed it. Each chain of
/// tokens orders its own region of the scratch buffer, as global-stack lowering makes them.
#[derive(Clone, Copy, Debug)]
pub(super) struct TokenState {
    /// A store or a move consumed it.
    pub(super) consumed: bool,
    /// The loop nesting depth where it was made: a loop must not consume a token made outside it, since it
    /// would consume it again on the next iteration.
    pub(super) depth: u32,
}

impl FormBuilder<'_> {
    pub(super) fn fresh_token(&mut self) -> Val {
        self.tokens.push(TokenState {
            consumed: false,
            depth: self.depth,
        });
        Val::Token(self.tokens.len() as u32 - 1)
    }

    pub(super) fn token_operand(&mut self, e: ExprId) -> Result<u32, BuildError> {
        match self.eval(e)? {
            Val::Token(t) => Ok(t),
            _ => unreachable!("the verifier types a scratch access's first operand as a token"),
        }
    }

    /// Checks that token `t` may be used by node `at`, and consumes it if `consume`.
    pub(super) fn take_token(
        &mut self,
        t: u32,
        at: ExprId,
        consume: bool,
    ) -> Result<(), BuildError> {
        let state = self.tokens[t as usize];
        let why = if state.consumed {
            "its token was consumed by a store emitted before it, so it cannot be ordered before that store \
             (tokens must be used linearly, as global-stack lowering makes them)"
        } else if consume && state.depth < self.depth {
            "it consumes a token made outside the enclosing loop, once per iteration (only the loop's state \
             may carry a token from one iteration to the next)"
        } else {
            if consume {
                self.tokens[t as usize].consumed = true;
                self.consumed_log.push(t);
            }
            return Ok(());
        };
        Err(self.unsupported(at, why))
    }

    /// Consumes every token in `v`, which moves into the state of a loop or the result of an `if` at `e`.
    pub(super) fn move_tokens(&mut self, e: ExprId, v: &Val) -> Result<(), BuildError> {
        match v {
            Val::Token(t) => self.take_token(*t, e, true),
            Val::Tuple(vs) => vs.iter().try_for_each(|v| self.move_tokens(e, v)),
            _ => Ok(()),
        }
    }

    /// The scratch word of absolute offset `offset`, relative to this dispatch's binding.
    pub(super) fn scratch_index(
        &mut self,
        at: ExprId,
        offset: ExprId,
    ) -> Result<ValueId, BuildError> {
        let Some(base) = self.scratch_base else {
            return Err(self.unsupported(at, "the kernel declares no scratch buffer"));
        };
        let off = self.scalar(offset)?;
        Ok(self.bin(BinOp::Sub, off, base))
    }

    /// A scratch load of an `elem` through `token` at absolute word `offset`: a `u32` word, converted.
    pub(super) fn scratch_load(
        &mut self,
        e: ExprId,
        elem: Scalar,
        token: ExprId,
        offset: ExprId,
    ) -> Result<Val, BuildError> {
        let t = self.token_operand(token)?;
        self.take_token(t, e, false)?;
        let at = self.scratch_index(e, offset)?;
        let word = self.scalar_def(Inst::ScratchLoad(at), Scalar::U32);
        Ok(Val::Scalar(match elem {
            Scalar::U32 => word,
            Scalar::Bool => {
                let zero = self.u32c(0);
                self.bin(BinOp::Ne, word, zero)
            }
            s => self.scalar_def(Inst::Bitcast(s, word), s),
        }))
    }

    /// A scratch store of `value` as a `u32` word through `token` at absolute word `offset`; the new token.
    pub(super) fn scratch_store(
        &mut self,
        e: ExprId,
        token: ExprId,
        offset: ExprId,
        value: ExprId,
    ) -> Result<Val, BuildError> {
        let t = self.token_operand(token)?;
        let at = self.scratch_index(e, offset)?;
        let x = self.scalar(value)?;
        // The operands may still read through the token; the store consumes it after them.
        self.take_token(t, e, true)?;
        let word = match self.scalar_ty(x) {
            Scalar::U32 => x,
            Scalar::Bool => {
                let (one, zero) = (self.u32c(1), self.u32c(0));
                self.select(x, one, zero)
            }
            _ => self.scalar_def(Inst::Bitcast(Scalar::U32, x), Scalar::U32),
        };
        self.stmt(Stmt::ScratchStore(at, word));
        Ok(self.fresh_token())
    }
}
