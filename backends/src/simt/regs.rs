//! Live 32-bit registers per lane: backward liveness over the structured form.
//!
//! Values and locals are the variables. A value costs its words (a scalar or a bool 1, a register vector
//! `n`) from its definition to its last use; constants, uniforms and buffer lengths cost nothing (they are
//! constant-bank operands on a GPU), nor do whole-array values (a copy moves one element at a time). A
//! local costs its words from a store to its last load, except an array local in local memory (see
//! [`super::exec::locals_in_memory`]), which costs no register. `If` joins the live sets of its arms;
//! `While` iterates to a fixpoint (the header's live-in flows into the end of the body); `Return` ends
//! every live range. The estimate is the most words live at any point: a lower bound on what a register
//! allocator needs (no addresses, no temporaries of instruction selection).

use super::exec::{locals_in_memory, words};
use crate::structured::{Block, Function, Inst, Stmt, ValueId};

/// The register estimate of a function.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Registers {
    /// The most 32-bit words live at once per lane.
    pub live_words: u32,
    /// Array locals placed in local memory.
    pub local_arrays: u32,
    /// Their words per lane.
    pub local_words: u32,
}

/// Estimates the live registers of `f` per lane.
pub fn registers(f: &Function) -> Registers {
    let mem = locals_in_memory(f);
    let nv = f.values.len();
    let mut weight: Vec<u32> = f
        .values
        .iter()
        .map(|d| match (&d.inst, d.ty) {
            (Inst::Const(_) | Inst::Uniform(_) | Inst::InputLen(_), _) => 0,
            (_, crate::structured::Ty::Array(..)) => 0,
            (_, ty) => words(ty),
        })
        .collect();
    weight.extend(
        f.locals
            .iter()
            .zip(&mem)
            .map(|(l, &m)| if m { 0 } else { words(l.ty) }),
    );
    let mut cx = Live {
        weight,
        nv,
        max: 0,
        words: (nv + f.locals.len()).div_ceil(64),
    };
    let empty = cx.empty();
    cx.block(f, &f.body, empty);
    Registers {
        live_words: cx.max,
        local_arrays: mem.iter().filter(|&&m| m).count() as u32,
        local_words: f
            .locals
            .iter()
            .zip(&mem)
            .filter(|(_, &m)| m)
            .map(|(l, _)| words(l.ty))
            .sum(),
    }
}

/// A live set: a bit per value, then per local, with its weight.
#[derive(Clone, PartialEq, Eq)]
struct Set {
    bits: Vec<u64>,
    weight: u32,
}

struct Live {
    weight: Vec<u32>,
    nv: usize,
    max: u32,
    words: usize,
}

impl Live {
    fn empty(&self) -> Set {
        Set {
            bits: vec![0; self.words],
            weight: 0,
        }
    }

    fn insert(&self, s: &mut Set, i: usize) {
        let (w, b) = (i / 64, 1u64 << (i % 64));
        if s.bits[w] & b == 0 {
            s.bits[w] |= b;
            s.weight += self.weight[i];
        }
    }

    fn remove(&self, s: &mut Set, i: usize) {
        let (w, b) = (i / 64, 1u64 << (i % 64));
        if s.bits[w] & b != 0 {
            s.bits[w] &= !b;
            s.weight -= self.weight[i];
        }
    }

    fn has(s: &Set, i: usize) -> bool {
        s.bits[i / 64] & (1 << (i % 64)) != 0
    }

    fn union(&self, a: &mut Set, b: &Set) {
        for (i, (x, &y)) in a.bits.iter_mut().zip(&b.bits).enumerate() {
            let mut new = y & !*x;
            *x |= y;
            while new != 0 {
                let j = i * 64 + new.trailing_zeros() as usize;
                new &= new - 1;
                a.weight += self.weight[j];
            }
        }
    }

    fn v(&self, s: &mut Set, v: ValueId) {
        self.insert(s, v.index());
    }

    fn note(&mut self, w: u32) {
        self.max = self.max.max(w);
    }

    /// The live set before `b`, given the one after it.
    fn block(&mut self, f: &Function, b: &Block, out: Set) -> Set {
        lalo_ir::stack::with_room(|| self.block_inner(f, b, out))
    }

    fn block_inner(&mut self, f: &Function, b: &Block, out: Set) -> Set {
        let mut live = out;
        for s in b.iter().rev() {
            match s {
                Stmt::Def(v) => {
                    let i = v.index();
                    let extra = if Self::has(&live, i) {
                        0
                    } else {
                        self.weight[i]
                    };
                    self.note(live.weight + extra);
                    self.remove(&mut live, i);
                    self.uses(f, *v, &mut live);
                }
                Stmt::Store(l, v) => {
                    let li = self.nv + l.index();
                    let extra = if Self::has(&live, li) {
                        0
                    } else {
                        self.weight[li]
                    };
                    self.note(live.weight + extra);
                    self.remove(&mut live, li);
                    self.v(&mut live, *v);
                }
                Stmt::StoreElem(l, i, x) => {
                    self.insert(&mut live, self.nv + l.index());
                    self.v(&mut live, *i);
                    self.v(&mut live, *x);
                }
                Stmt::Fill(l, x) => {
                    self.remove(&mut live, self.nv + l.index());
                    self.v(&mut live, *x);
                }
                Stmt::ScratchStore(i, x) => {
                    self.v(&mut live, *i);
                    self.v(&mut live, *x);
                }
                Stmt::Output { index, value, .. } => {
                    self.v(&mut live, *index);
                    self.v(&mut live, *value);
                }
                Stmt::If { cond, then, els } => {
                    let t = self.block(f, then, live.clone());
                    let mut e = self.block(f, els, live);
                    self.union(&mut e, &t);
                    live = e;
                    self.v(&mut live, *cond);
                }
                Stmt::While { header, cond, body } => {
                    let exit = live;
                    let mut head = self.empty();
                    loop {
                        let mut after_header = self.block(f, body, head.clone());
                        self.union(&mut after_header, &exit);
                        self.v(&mut after_header, *cond);
                        let mut next = self.block(f, header, after_header);
                        self.union(&mut next, &head);
                        if next == head {
                            break;
                        }
                        head = next;
                    }
                    live = head;
                }
                Stmt::Return => live = self.empty(),
            }
            self.note(live.weight);
        }
        live
    }

    /// Adds the operands of `v`'s instruction to `live`, and the local it loads.
    fn uses(&self, f: &Function, v: ValueId, live: &mut Set) {
        let inst = &f.value(v).inst;
        inst.for_each_operand(|x| self.insert(live, x.index()));
        if let Inst::Load(l) | Inst::LoadElem(l, _) = *inst {
            self.insert(live, self.nv + l.index());
        }
    }
}
