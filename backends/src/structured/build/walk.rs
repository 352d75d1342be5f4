//! The memoised walk over the kernel's DAG: memo entries scoped to the block being built and valid under the
//! binding frames they read (see the docs of the `build` module).

use super::{BuildError, FormBuilder, Val};
use crate::structured::{Block, Inst, ValueId};
use lalo_ir::{ExprId, VarId};

/// A memoised value, valid while the first `reads` binding frames are the ones it was computed under: the
/// frame at depth `reads` (1-based) still has identity `frame`. A frame changes only together with every
/// frame above it (popped, or renamed while a variable is shadowed, see [`FormBuilder::with_binding`]), so
/// that one check covers every frame below it too.
#[derive(Clone, Debug)]
pub(super) struct Memo {
    value: Val,
    reads: usize,
    frame: u64,
}

impl FormBuilder<'_> {
    /// Opens a block, and a memo scope that ends with it.
    pub(super) fn open(&mut self) {
        self.blocks.push(Block::new());
        self.scopes.push(self.memo_log.len());
    }

    /// Closes the innermost block, forgetting what was memoised in it.
    pub(super) fn close(&mut self) -> Block {
        let mark = self.scopes.pop().unwrap_or(0);
        // In reverse, so that a node memoised twice in the scope gets back the entry from before it.
        for (e, before) in self.memo_log.drain(mark..).rev() {
            self.memo[e.index()] = before;
        }
        self.blocks.pop().unwrap_or_default()
    }

    pub(super) fn eval(&mut self, e: ExprId) -> Result<Val, BuildError> {
        if let Some(m) = self.memo[e.index()].as_ref() {
            if m.reads == 0 || self.frames.get(m.reads - 1) == Some(&m.frame) {
                self.reads = self.reads.max(m.reads);
                return Ok(disown(m.value.clone()));
            }
        }
        let start = self.frames.len();
        let outer = std::mem::replace(&mut self.reads, 0);
        let v = lalo_ir::stack::with_room(|| self.eval_node(e))?;
        // Frames above `start` were bound inside `e` and are gone now. What `e` read below them is only
        // known as a maximum, so a read of an inner frame counts as a read of every outer one.
        let reads = self.reads.min(start);
        self.reads = outer.max(reads);
        // A shared node's value comes back from the memo, holding the same locals.
        let v = if self.uses[e.index()] > 1 {
            disown(v)
        } else {
            v
        };
        let entry = Memo {
            value: v.clone(),
            reads,
            frame: reads.checked_sub(1).map_or(0, |d| self.frames[d]),
        };
        let before = self.memo[e.index()].replace(entry);
        self.memo_log.push((e, before));
        Ok(v)
    }

    pub(super) fn scalar(&mut self, e: ExprId) -> Result<ValueId, BuildError> {
        match self.eval(e)? {
            Val::Scalar(v) => Ok(v),
            _ => unreachable!("the verifier types this operand as a scalar"),
        }
    }

    /// Binds `var` to `val` in a new frame while `f` runs.
    ///
    /// A new frame has a new identity, which is what keeps entries memoised under an earlier binding of
    /// `var` (a sibling binder, or the same binder walked again) from being reused. Shadowing a live
    /// binding of `var` needs more: entries that read the shadowed frame, or any frame above it, were
    /// memoised with `var` meaning the old value, so those frames get new identities for the duration.
    pub(super) fn with_binding<T>(
        &mut self,
        var: VarId,
        val: Val,
        f: impl FnOnce(&mut Self) -> Result<T, BuildError>,
    ) -> Result<T, BuildError> {
        let i = var.index();
        let shadowed = self.env[i].as_ref().map(|&(_, depth)| depth);
        let mut renamed = Vec::new();
        if let Some(depth) = shadowed {
            for d in depth - 1..self.frames.len() {
                let fresh = self.fresh_frame();
                renamed.push((d, std::mem::replace(&mut self.frames[d], fresh)));
            }
        }
        let frame = self.fresh_frame();
        self.frames.push(frame);
        let old = self.env[i].replace((val, self.frames.len()));
        let r = f(self);
        self.env[i] = old;
        self.frames.pop();
        // Entries memoised before the shadowing binding are valid again; those made under it are not.
        for (d, id) in renamed {
            self.frames[d] = id;
        }
        r
    }

    pub(super) fn fresh_frame(&mut self) -> u64 {
        self.next_frame += 1;
        self.next_frame
    }

    /// Gives the let-bound value `v` the IR's name in the output.
    pub(super) fn name_values(&mut self, v: &Val, name: &str) {
        if let Val::Scalar(x) | Val::One(x) | Val::Vector(x) = *v {
            let def = &mut self.values[x.index()];
            if def.name.is_none() && !matches!(def.inst, Inst::Const(_)) {
                def.name = Some(name.to_string());
            }
        }
    }
}

/// `v` reached again (through a variable or the memo): it no longer owns its arrays.
pub(super) fn disown(v: Val) -> Val {
    match v {
        Val::Array { local, .. } => Val::Array {
            local,
            owned: false,
        },
        Val::Tuple(vs) => Val::Tuple(vs.into_iter().map(disown).collect()),
        other => other,
    }
}
