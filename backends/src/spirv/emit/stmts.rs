//! Blocks and statements: structured `if` as a selection construct, `while` as a loop construct whose header
//! computes the condition, and the instructions of stores and accesses.

use super::{limit, Printer, Result, MAX_ID_BOUND};
use crate::structured::{Block, Inst, Stmt, Ty, ValueId};
use lalo_ir::Scalar;
use rspirv::dr::{self, Instruction, Operand};
use rspirv::spirv::{LoopControl, Op, SelectionControl, StorageClass, Word};

impl Printer<'_> {
    pub(super) fn begin_block(&mut self, label: Word) {
        self.blocks.push(dr::Block {
            label: Some(Instruction::new(Op::Label, None, Some(label), vec![])),
            instructions: Vec::new(),
        });
    }

    pub(super) fn inst(
        &mut self,
        op: Op,
        ty: Option<Word>,
        id: Option<Word>,
        operands: Vec<Operand>,
    ) {
        self.blocks
            .last_mut()
            .expect("the entry block is begun before any instruction")
            .instructions
            .push(Instruction::new(op, ty, id, operands));
    }

    /// Appends `op` with a result of type `ty` and id operands; returns the result id.
    pub(super) fn op(&mut self, op: Op, ty: Word, args: &[Word]) -> Word {
        let id = self.id();
        self.inst(
            op,
            Some(ty),
            Some(id),
            args.iter().map(|&a| Operand::IdRef(a)).collect(),
        );
        id
    }

    pub(super) fn glsl(&mut self, inst: u32, ty: Word, args: &[Word]) -> Word {
        let id = self.id();
        let mut operands = vec![
            Operand::IdRef(self.glsl),
            Operand::LiteralExtInstInteger(inst),
        ];
        operands.extend(args.iter().map(|&a| Operand::IdRef(a)));
        self.inst(Op::ExtInst, Some(ty), Some(id), operands);
        id
    }

    pub(super) fn branch(&mut self, to: Word) {
        self.inst(Op::Branch, None, None, vec![Operand::IdRef(to)]);
    }

    pub(super) fn branch_conditional(&mut self, c: Word, t: Word, f: Word) {
        self.inst(
            Op::BranchConditional,
            None,
            None,
            vec![Operand::IdRef(c), Operand::IdRef(t), Operand::IdRef(f)],
        );
    }

    /// Whether the current block already ends in a branch or a return.
    pub(super) fn terminated(&self) -> bool {
        self.blocks
            .last()
            .and_then(|b| b.instructions.last())
            .is_some_and(|i| {
                matches!(
                    i.class.opcode,
                    Op::Return | Op::Branch | Op::BranchConditional
                )
            })
    }

    pub(super) fn get(&mut self, v: ValueId) -> Word {
        match self.sf.value(v).inst {
            Inst::Const(l) => self.constant(l),
            _ => self.values[v.index()],
        }
    }

    pub(super) fn access(
        &mut self,
        class: StorageClass,
        s: Scalar,
        base: Word,
        indices: &[Word],
    ) -> Word {
        let ptr = self.ptr(class, s);
        let mut args = vec![base];
        args.extend_from_slice(indices);
        self.op(Op::AccessChain, ptr, &args)
    }

    pub(super) fn store(&mut self, ptr: Word, value: Word) {
        self.inst(
            Op::Store,
            None,
            None,
            vec![Operand::IdRef(ptr), Operand::IdRef(value)],
        );
    }

    // ---- statements ----------------------------------------------------------------------------------

    pub(super) fn block(&mut self, b: &Block) -> Result<()> {
        // Nested `if`s (a cond-tree lowering) recurse once per level.
        lalo_ir::stack::with_room(|| self.block_inner(b))
    }

    fn block_inner(&mut self, b: &Block) -> Result<()> {
        for s in b {
            if self.next_id > MAX_ID_BOUND {
                return Err(limit(
                    self.k,
                    "the SPIR-V id bound",
                    self.next_id.into(),
                    MAX_ID_BOUND.into(),
                ));
            }
            match s {
                Stmt::Def(v) => {
                    let id = self.def(*v);
                    self.values[v.index()] = id;
                }
                Stmt::Store(l, v) => {
                    let (var, x) = (self.locals[l.index()], self.get(*v));
                    self.store(var, x);
                }
                Stmt::StoreElem(l, i, v) => {
                    let (var, i, x) = (self.locals[l.index()], self.get(*i), self.get(*v));
                    let elem = self.sf.local(*l).ty.elem();
                    let p = self.access(StorageClass::Function, elem, var, &[i]);
                    self.store(p, x);
                }
                Stmt::Fill(l, v) => {
                    let ty = self.sf.local(*l).ty;
                    let Ty::Array(_, n) = ty else {
                        unreachable!("only array locals are filled")
                    };
                    let (var, x) = (self.locals[l.index()], self.get(*v));
                    let t = self.value_ty(ty);
                    let all = self.op(Op::CompositeConstruct, t, &vec![x; n as usize]);
                    self.store(var, all);
                }
                Stmt::ScratchStore(i, v) => {
                    let (i, x) = (self.get(*i), self.get(*v));
                    let (class, mut at) = self.scratch_place();
                    at.push(i);
                    let p = self.access(class, Scalar::U32, self.scratch, &at);
                    self.store(p, x);
                }
                Stmt::Output {
                    output,
                    index,
                    value,
                } => {
                    let (i, x, zero) = (self.get(*index), self.get(*value), self.u32c(0));
                    let elem = self.k.outputs[*output as usize].elem;
                    let var = self.outputs[*output as usize];
                    let p = self.access(StorageClass::StorageBuffer, elem, var, &[zero, i]);
                    self.store(p, x);
                }
                Stmt::If { cond, then, els } => {
                    let c = self.get(*cond);
                    let (then_l, merge) = (self.id(), self.id());
                    let else_l = if els.is_empty() { merge } else { self.id() };
                    self.inst(
                        Op::SelectionMerge,
                        None,
                        None,
                        vec![
                            Operand::IdRef(merge),
                            Operand::SelectionControl(SelectionControl::NONE),
                        ],
                    );
                    self.branch_conditional(c, then_l, else_l);
                    self.begin_block(then_l);
                    self.block(then)?;
                    if !self.terminated() {
                        self.branch(merge);
                    }
                    if !els.is_empty() {
                        self.begin_block(else_l);
                        self.block(els)?;
                        if !self.terminated() {
                            self.branch(merge);
                        }
                    }
                    self.begin_block(merge);
                }
                Stmt::While { header, cond, body } => {
                    let (head_l, cond_l, body_l, cont_l, merge) =
                        (self.id(), self.id(), self.id(), self.id(), self.id());
                    self.branch(head_l);
                    self.begin_block(head_l);
                    self.inst(
                        Op::LoopMerge,
                        None,
                        None,
                        vec![
                            Operand::IdRef(merge),
                            Operand::IdRef(cont_l),
                            Operand::LoopControl(LoopControl::NONE),
                        ],
                    );
                    self.branch(cond_l);
                    self.begin_block(cond_l);
                    self.block(header)?;
                    let c = self.get(*cond);
                    self.branch_conditional(c, body_l, merge);
                    self.begin_block(body_l);
                    self.block(body)?;
                    self.branch(cont_l);
                    self.begin_block(cont_l);
                    self.branch(head_l);
                    self.begin_block(merge);
                }
                Stmt::Return => self.inst(Op::Return, None, None, vec![]),
            }
        }
        Ok(())
    }
}
