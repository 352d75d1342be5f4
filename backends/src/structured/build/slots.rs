//! Control flow: the result and state locals ("slots") of `if` and `while`, and which arrays become them.

use super::{BuildError, FormBuilder, Val};
use crate::structured::{Inst, LocalId, Stmt, Ty, ValueId};
use lalo_ir::{ExprId, VarId};
use std::collections::HashSet;

/// Locals that hold a value of some shape across blocks.
#[derive(Clone, Debug)]
enum Slot {
    Scalar(LocalId),
    One(LocalId),
    Vector(LocalId),
    /// `owned`: whether the value read back owns the local (see [`Val::Array`]).
    Array(LocalId, bool),
    Tuple(Vec<Slot>),
    Token,
}

impl FormBuilder<'_> {
    pub(super) fn cond(
        &mut self,
        cond: ExprId,
        then: ExprId,
        els: ExprId,
    ) -> Result<Val, BuildError> {
        let c = self.scalar(cond)?;
        // The arms are separate paths: what the then arm consumes, the else arm may still use.
        let mark = self.consumed_log.len();
        self.open();
        let t = self.eval(then)?;
        self.move_tokens(then, &t)?;
        let then_consumed = self.consumed_log.split_off(mark);
        for &tok in &then_consumed {
            self.tokens[tok as usize].consumed = false;
        }
        // The then arm's stores wait until the else arm has shown which locals the result can live in.
        let then_block = self.close();
        self.open();
        let f = self.eval(els)?;
        self.move_tokens(els, &f)?;
        // After the `if`, a token is consumed if either arm consumed it.
        for tok in then_consumed {
            self.tokens[tok as usize].consumed = true;
            self.consumed_log.push(tok);
        }
        let slots = self.join_slots(&t, &f, &mut HashSet::new());
        self.store_slots(&slots, &f);
        let els_block = self.close();
        self.blocks.push(then_block);
        self.store_slots(&slots, &t);
        let then_block = self.blocks.pop().unwrap_or_default();
        self.stmt(Stmt::If {
            cond: c,
            then: then_block,
            els: els_block,
        });
        Ok(self.read_slots(&slots))
    }

    pub(super) fn while_(
        &mut self,
        state: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
    ) -> Result<Val, BuildError> {
        let v0 = self.eval(init)?;
        let name = self.k.var_name(state).to_string();
        // An array the init owns holds the state itself: the loop starts without a copy.
        let slots = self.slots_for(&v0, &name, &mut HashSet::new());
        self.store_slots(&slots, &v0);
        self.move_tokens(init, &v0)?;
        self.depth += 1;
        self.open();
        let s = self.read_slots(&slots);
        let r = self.with_binding(state, s, |fb| {
            let c = fb.scalar(cond)?;
            fb.open();
            let next = fb.eval(body);
            let next = next.and_then(|next| {
                fb.move_tokens(body, &next)?;
                fb.store_slots(&slots, &next);
                Ok(())
            });
            let body = fb.close();
            next.map(|()| (c, body))
        });
        let header = self.close();
        self.depth -= 1;
        let (c, body) = r?;
        self.stmt(Stmt::While {
            header,
            cond: c,
            body,
        });
        Ok(self.read_slots(&slots))
    }

    /// Locals able to hold values shaped like `v`. An array that `v` owns is its own slot (each local at
    /// most once, tracked in `claimed`), so storing `v` copies nothing.
    fn slots_for(&mut self, v: &Val, name: &str, claimed: &mut HashSet<LocalId>) -> Slot {
        match v {
            Val::Scalar(x) => Slot::Scalar(self.local(self.ty(*x), name)),
            Val::One(x) => Slot::One(self.local(self.ty(*x), name)),
            Val::Vector(x) => Slot::Vector(self.local(self.ty(*x), name)),
            Val::Array { local, owned } => {
                let local = if *owned && claimed.insert(*local) {
                    *local
                } else {
                    let (elem, len) = self.array_shape(*local);
                    self.local(Ty::Array(elem, len), name)
                };
                Slot::Array(local, true)
            }
            Val::Tuple(vs) => Slot::Tuple(
                vs.iter()
                    .map(|v| self.slots_for(v, name, claimed))
                    .collect(),
            ),
            Val::Token(_) => Slot::Token,
        }
    }

    /// Slots for the result of an `if` whose arms yield `t` and `f`. An array both arms keep in one local
    /// stays there; otherwise an array that one arm owns becomes the slot, and only the other arm stores into
    /// it: what that local held before the `if` is not needed once the owning arm has run, and in the other
    /// arm it is overwritten only at the arm's end.
    fn join_slots(&mut self, t: &Val, f: &Val, claimed: &mut HashSet<LocalId>) -> Slot {
        match (t, f) {
            (Val::Tuple(ts), Val::Tuple(fs)) => Slot::Tuple(
                ts.iter()
                    .zip(fs)
                    .map(|(t, f)| self.join_slots(t, f, claimed))
                    .collect(),
            ),
            (
                Val::Array {
                    local: a,
                    owned: ta,
                },
                Val::Array {
                    local: b,
                    owned: fb,
                },
            ) => {
                let (local, owned) = if a == b && claimed.insert(*a) {
                    (*a, *ta || *fb)
                } else if *ta && claimed.insert(*a) {
                    (*a, true)
                } else if *fb && claimed.insert(*b) {
                    (*b, true)
                } else {
                    let (elem, len) = self.array_shape(*a);
                    (self.local(Ty::Array(elem, len), "branch"), true)
                };
                Slot::Array(local, owned)
            }
            _ => self.slots_for(t, "branch", &mut HashSet::new()),
        }
    }

    /// Stores `v` into `slots`. Every array is loaded before the first store, so a store cannot change a
    /// value that a later store of the same group reads (as in a swap of two state components).
    fn store_slots(&mut self, slots: &Slot, v: &Val) {
        let mut pairs = Vec::new();
        self.pair_slots(slots, v, &mut pairs);
        for (local, x) in pairs {
            self.stmt(Stmt::Store(local, x));
        }
    }

    fn pair_slots(&mut self, slots: &Slot, v: &Val, out: &mut Vec<(LocalId, ValueId)>) {
        match (slots, v) {
            (Slot::Scalar(l), Val::Scalar(x))
            | (Slot::One(l), Val::One(x))
            | (Slot::Vector(l), Val::Vector(x)) => out.push((*l, *x)),
            (Slot::Array(l, _), Val::Array { local: src, .. }) => {
                if l != src {
                    let (elem, len) = self.array_shape(*src);
                    let whole = self.def(Inst::Load(*src), Ty::Array(elem, len));
                    out.push((*l, whole));
                }
            }
            (Slot::Tuple(ss), Val::Tuple(vs)) => {
                for (s, v) in ss.iter().zip(vs) {
                    self.pair_slots(s, v, out);
                }
            }
            (Slot::Token, Val::Token(_)) => {}
            _ => {
                unreachable!("the verifier gives both arms of an `if` and a loop's state one type")
            }
        }
    }

    fn read_slots(&mut self, slots: &Slot) -> Val {
        match slots {
            Slot::Scalar(l) => Val::Scalar(self.load(*l)),
            Slot::One(l) => Val::One(self.load(*l)),
            Slot::Vector(l) => Val::Vector(self.load(*l)),
            Slot::Array(l, owned) => Val::Array {
                local: *l,
                owned: *owned,
            },
            Slot::Tuple(ss) => Val::Tuple(ss.iter().map(|s| self.read_slots(s)).collect()),
            Slot::Token => self.fresh_token(),
        }
    }

    fn load(&mut self, l: LocalId) -> ValueId {
        let ty = self.locals[l.index()].ty;
        self.def(Inst::Load(l), ty)
    }
}
