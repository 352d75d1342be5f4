//! Values: one instruction (or a short fixed sequence) per instruction of the structured form.

use super::types::TyKey;
use super::Printer;
use crate::structured::{BinOp, Inst, UnOp, ValueId};
use lalo_ir::{Axis, Scalar};
use rspirv::dr::Operand;
use rspirv::spirv::{Decoration, Op, StorageClass, Word};

// GLSL.std.450 instruction numbers.
const GLSL_FLOOR: u32 = 8;
const GLSL_SQRT: u32 = 31;
const GLSL_UMIN: u32 = 38;
const GLSL_FMA: u32 = 50;

impl Printer<'_> {
    pub(super) fn def(&mut self, v: ValueId) -> Word {
        let sf = self.sf;
        let def = sf.value(v);
        let ty = self.value_ty(def.ty);
        match def.inst {
            Inst::Const(l) => self.constant(l),
            Inst::Un(op, a) => {
                let x = self.get(a);
                let op = match (op, sf.ty(a).elem()) {
                    (UnOp::Neg, _) => Op::SNegate,
                    (UnOp::Not, Scalar::Bool) => Op::LogicalNot,
                    (UnOp::Not, _) => Op::Not,
                };
                self.op(op, ty, &[x])
            }
            Inst::Bin(op, a, b) => {
                let (x, y) = (self.get(a), self.get(b));
                let s = sf.ty(a).elem();
                let op = bin_op(op, s);
                let id = self.op(op, ty, &[x, y]);
                if matches!(op, Op::FAdd | Op::FSub | Op::FMul | Op::FDiv) {
                    // Vulkan allows contraction unless forbidden; IR floats are never fused.
                    self.decorate(id, Decoration::NoContraction, vec![]);
                }
                id
            }
            Inst::Select(c, a, b) => {
                let args = [self.get(c), self.get(a), self.get(b)];
                self.op(Op::Select, ty, &args)
            }
            Inst::Floor(a) => {
                let x = self.get(a);
                self.glsl(GLSL_FLOOR, ty, &[x])
            }
            Inst::Sqrt(a) => {
                let x = self.get(a);
                self.glsl(GLSL_SQRT, ty, &[x])
            }
            Inst::Fma(a, b, c) => {
                let args = [self.get(a), self.get(b), self.get(c)];
                self.glsl(GLSL_FMA, ty, &args)
            }
            Inst::UMin(a, b) => {
                let args = [self.get(a), self.get(b)];
                self.glsl(GLSL_UMIN, ty, &args)
            }
            Inst::Convert(to, a) => {
                let x = self.get(a);
                let op = match (sf.ty(a).elem(), to) {
                    (Scalar::I32, _) => Op::ConvertSToF,
                    (Scalar::U32, _) => Op::ConvertUToF,
                    (_, Scalar::I32) => Op::ConvertFToS,
                    _ => Op::ConvertFToU,
                };
                self.op(op, ty, &[x])
            }
            Inst::Bitcast(_, a) => {
                let x = self.get(a);
                self.op(Op::Bitcast, ty, &[x])
            }
            Inst::Splat(n, a) => {
                let x = self.get(a);
                self.op(Op::CompositeConstruct, ty, &vec![x; n as usize])
            }
            Inst::Extract(vec, i) => {
                let args = [self.get(vec), self.get(i)];
                self.op(Op::VectorExtractDynamic, ty, &args)
            }
            Inst::Insert(vec, i, x) => {
                let args = [self.get(vec), self.get(x), self.get(i)];
                self.op(Op::VectorInsertDynamic, ty, &args)
            }
            Inst::Load(l) => {
                let var = self.locals[l.index()];
                self.op(Op::Load, ty, &[var])
            }
            Inst::LoadElem(l, i) => {
                let (var, i) = (self.locals[l.index()], self.get(i));
                let p = self.access(StorageClass::Function, def.ty.elem(), var, &[i]);
                self.op(Op::Load, ty, &[p])
            }
            Inst::InputLen(b) => {
                let id = self.id();
                let var = self.inputs[b as usize];
                self.inst(
                    Op::ArrayLength,
                    Some(ty),
                    Some(id),
                    vec![Operand::IdRef(var), Operand::LiteralBit32(0)],
                );
                id
            }
            Inst::InputLoad(b, i) | Inst::InputLoadInRange(b, i) => {
                let (var, i, zero) = (self.inputs[b as usize], self.get(i), self.u32c(0));
                let p = self.access(StorageClass::StorageBuffer, def.ty.elem(), var, &[zero, i]);
                self.op(Op::Load, ty, &[p])
            }
            Inst::Uniform(word) => {
                let w = self.u32c(word);
                let p = self.access(StorageClass::Uniform, def.ty.elem(), self.params, &[w]);
                self.op(Op::Load, ty, &[p])
            }
            Inst::InvocationId(axis) => {
                let v3 = self.ty(TyKey::Vector(Scalar::U32, 3));
                let gid = self.op(Op::Load, v3, &[self.gid_var]);
                let id = self.id();
                let index = match axis {
                    Axis::X => 0,
                    Axis::Y => 1,
                };
                self.inst(
                    Op::CompositeExtract,
                    Some(ty),
                    Some(id),
                    vec![Operand::IdRef(gid), Operand::LiteralBit32(index)],
                );
                id
            }
            Inst::ScratchLoad(i) => {
                let i = self.get(i);
                let (class, mut at) = self.scratch_place();
                at.push(i);
                let p = self.access(class, Scalar::U32, self.scratch, &at);
                self.op(Op::Load, ty, &[p])
            }
        }
    }
}

/// The SPIR-V opcode of `op` on operands of type `s`.
fn bin_op(op: BinOp, s: Scalar) -> Op {
    use Scalar::*;
    match (op, s) {
        (BinOp::Add, F32) => Op::FAdd,
        (BinOp::Sub, F32) => Op::FSub,
        (BinOp::Mul, F32) => Op::FMul,
        (BinOp::Div, F32) => Op::FDiv,
        (BinOp::Add, _) => Op::IAdd,
        (BinOp::Sub, _) => Op::ISub,
        (BinOp::Mul, _) => Op::IMul,
        (BinOp::Div, I32) => Op::SDiv,
        (BinOp::Div, _) => Op::UDiv,
        (BinOp::Rem, I32) => Op::SRem,
        (BinOp::Rem, _) => Op::UMod,
        (BinOp::And, Bool) => Op::LogicalAnd,
        (BinOp::Or, Bool) => Op::LogicalOr,
        (BinOp::And, _) => Op::BitwiseAnd,
        (BinOp::Or, _) => Op::BitwiseOr,
        (BinOp::Xor, _) => Op::BitwiseXor,
        (BinOp::Shl, _) => Op::ShiftLeftLogical,
        (BinOp::Shr, I32) => Op::ShiftRightArithmetic,
        (BinOp::Shr, _) => Op::ShiftRightLogical,
        (BinOp::Eq, Bool) => Op::LogicalEqual,
        (BinOp::Ne, Bool) => Op::LogicalNotEqual,
        (BinOp::Eq, F32) => Op::FOrdEqual,
        (BinOp::Ne, F32) => Op::FUnordNotEqual,
        (BinOp::Lt, F32) => Op::FOrdLessThan,
        (BinOp::Le, F32) => Op::FOrdLessThanEqual,
        (BinOp::Gt, F32) => Op::FOrdGreaterThan,
        (BinOp::Ge, F32) => Op::FOrdGreaterThanEqual,
        (BinOp::Eq, _) => Op::IEqual,
        (BinOp::Ne, _) => Op::INotEqual,
        (BinOp::Lt, I32) => Op::SLessThan,
        (BinOp::Le, I32) => Op::SLessThanEqual,
        (BinOp::Gt, I32) => Op::SGreaterThan,
        (BinOp::Ge, I32) => Op::SGreaterThanEqual,
        (BinOp::Lt, _) => Op::ULessThan,
        (BinOp::Le, _) => Op::ULessThanEqual,
        (BinOp::Gt, _) => Op::UGreaterThan,
        (BinOp::Ge, _) => Op::UGreaterThanEqual,
    }
}
