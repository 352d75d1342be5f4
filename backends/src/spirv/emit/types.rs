//! The module's types, constants, decorations and names, each made once through a table.

use super::Printer;
use crate::structured::Ty;
use lalo_ir::{Literal, Scalar};
use rspirv::dr::{Instruction, Operand};
use rspirv::spirv::{Decoration, Op, StorageClass, Word};

/// A type of the module, for the table that makes each one once.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(super) enum TyKey {
    Void,
    Function,
    Scalar(Scalar),
    Vector(Scalar, u32),
    Array(Scalar, u32),
    RuntimeArray(Scalar),
    Pointer(StorageClass, Word),
}

impl Printer<'_> {
    pub(super) fn ty(&mut self, key: TyKey) -> Word {
        if let Some(&id) = self.types.get(&key) {
            return id;
        }
        let operands = match key {
            TyKey::Void | TyKey::Scalar(Scalar::Bool) => vec![],
            TyKey::Function => {
                let void = self.ty(TyKey::Void);
                vec![Operand::IdRef(void)]
            }
            TyKey::Scalar(Scalar::F32) => vec![Operand::LiteralBit32(32)],
            TyKey::Scalar(s) => vec![
                Operand::LiteralBit32(32),
                Operand::LiteralBit32(u32::from(s == Scalar::I32)),
            ],
            TyKey::Vector(s, n) => {
                let e = self.ty(TyKey::Scalar(s));
                vec![Operand::IdRef(e), Operand::LiteralBit32(n)]
            }
            TyKey::Array(s, n) => {
                let e = self.ty(TyKey::Scalar(s));
                let len = self.constant(Literal::U32(n));
                vec![Operand::IdRef(e), Operand::IdRef(len)]
            }
            TyKey::RuntimeArray(s) => {
                let e = self.ty(TyKey::Scalar(s));
                vec![Operand::IdRef(e)]
            }
            TyKey::Pointer(class, pointee) => {
                vec![Operand::StorageClass(class), Operand::IdRef(pointee)]
            }
        };
        let op = match key {
            TyKey::Void => Op::TypeVoid,
            TyKey::Function => Op::TypeFunction,
            TyKey::Scalar(Scalar::Bool) => Op::TypeBool,
            TyKey::Scalar(Scalar::F32) => Op::TypeFloat,
            TyKey::Scalar(_) => Op::TypeInt,
            TyKey::Vector(..) => Op::TypeVector,
            TyKey::Array(..) => Op::TypeArray,
            TyKey::RuntimeArray(_) => Op::TypeRuntimeArray,
            TyKey::Pointer(..) => Op::TypePointer,
        };
        let id = self.id();
        self.globals
            .push(Instruction::new(op, None, Some(id), operands));
        if let TyKey::RuntimeArray(_) = key {
            self.decorate(id, Decoration::ArrayStride, vec![Operand::LiteralBit32(4)]);
        }
        self.types.insert(key, id);
        id
    }

    pub(super) fn scalar_ty(&mut self, s: Scalar) -> Word {
        self.ty(TyKey::Scalar(s))
    }

    pub(super) fn value_ty(&mut self, t: Ty) -> Word {
        self.ty(match t {
            Ty::Scalar(s) => TyKey::Scalar(s),
            Ty::Vector(s, n) => TyKey::Vector(s, n),
            Ty::Array(s, n) => TyKey::Array(s, n),
        })
    }

    pub(super) fn ptr(&mut self, class: StorageClass, s: Scalar) -> Word {
        let t = self.scalar_ty(s);
        self.ty(TyKey::Pointer(class, t))
    }

    pub(super) fn constant(&mut self, l: Literal) -> Word {
        if let Some(&id) = self.consts.get(&l) {
            return id;
        }
        let ty = self.scalar_ty(l.scalar());
        let id = match l {
            Literal::F32(bits) if !f32::from_bits(bits).is_finite() => {
                let word = self.constant(Literal::U32(bits));
                let id = self.id();
                self.entry_values.push(Instruction::new(
                    Op::Bitcast,
                    Some(ty),
                    Some(id),
                    vec![Operand::IdRef(word)],
                ));
                id
            }
            Literal::Bool(b) => {
                let id = self.id();
                let op = if b {
                    Op::ConstantTrue
                } else {
                    Op::ConstantFalse
                };
                self.globals
                    .push(Instruction::new(op, Some(ty), Some(id), vec![]));
                id
            }
            Literal::I32(v) => self.bit32(ty, v as u32),
            Literal::U32(v) | Literal::F32(v) => self.bit32(ty, v),
        };
        self.consts.insert(l, id);
        id
    }

    fn bit32(&mut self, ty: Word, bits: u32) -> Word {
        let id = self.id();
        self.globals.push(Instruction::new(
            Op::Constant,
            Some(ty),
            Some(id),
            vec![Operand::LiteralBit32(bits)],
        ));
        id
    }

    pub(super) fn u32c(&mut self, v: u32) -> Word {
        self.constant(Literal::U32(v))
    }

    pub(super) fn decorate(&mut self, id: Word, d: Decoration, mut extra: Vec<Operand>) {
        let mut operands = vec![Operand::IdRef(id), Operand::Decoration(d)];
        operands.append(&mut extra);
        self.annotations
            .push(Instruction::new(Op::Decorate, None, None, operands));
    }

    pub(super) fn name(&mut self, id: Word, name: &str) {
        self.names.push(Instruction::new(
            Op::Name,
            None,
            None,
            vec![Operand::IdRef(id), Operand::LiteralString(name.into())],
        ));
    }
}
