//! The shader's interface: one decorated variable per binding of the layout, and the invocation id.

use super::types::TyKey;
use super::Printer;
use crate::layout::{BindingKind, BindingLayout, PARAMS_HEADER_WORDS};
use lalo_ir::Scalar;
use rspirv::dr::{Instruction, Operand};
use rspirv::spirv::{BuiltIn, Decoration, Op, StorageClass, Word};

impl Printer<'_> {
    /// The scratch's storage class and the indices before an element's: a storage buffer's struct member
    /// 0, or a Workgroup array directly.
    pub(super) fn scratch_place(&mut self) -> (StorageClass, Vec<Word>) {
        if self
            .k
            .scratch
            .is_some_and(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
        {
            (StorageClass::Workgroup, vec![])
        } else {
            (StorageClass::StorageBuffer, vec![self.u32c(0)])
        }
    }

    /// Declares the bindings of `layout` and the invocation id.
    pub(super) fn interface(&mut self, layout: &BindingLayout) {
        let u32_t = self.scalar_ty(Scalar::U32);
        for binding in &layout.bindings {
            let (class, st, name) = match binding.kind {
                BindingKind::Params => {
                    let mut members = vec![u32_t; PARAMS_HEADER_WORDS as usize];
                    for p in &self.k.params {
                        // A bool parameter is a u32 word 0 / 1.
                        let s = if p.ty == Scalar::Bool {
                            Scalar::U32
                        } else {
                            p.ty
                        };
                        members.push(self.scalar_ty(s));
                    }
                    let st = self.struct_of(&members);
                    for i in 0..members.len() as u32 {
                        self.member_offset(st, i, 4 * i);
                    }
                    self.name(st, "Params");
                    (StorageClass::Uniform, st, "params")
                }
                _ => {
                    let rta = self.ty(TyKey::RuntimeArray(binding.elem));
                    let st = self.struct_of(&[rta]);
                    self.member_offset(st, 0, 0);
                    if matches!(binding.kind, BindingKind::Input(_)) {
                        self.member_decorate(st, 0, Decoration::NonWritable, None);
                    }
                    (StorageClass::StorageBuffer, st, binding.name.as_str())
                }
            };
            let ptr = self.ty(TyKey::Pointer(class, st));
            let var = self.variable(ptr, class);
            self.decorate(
                var,
                Decoration::DescriptorSet,
                vec![Operand::LiteralBit32(0)],
            );
            self.decorate(
                var,
                Decoration::Binding,
                vec![Operand::LiteralBit32(binding.binding)],
            );
            self.name(var, name);
            match binding.kind {
                BindingKind::Params => self.params = var,
                BindingKind::Input(_) => self.inputs.push(var),
                BindingKind::Output(_) => self.outputs.push(var),
                BindingKind::Scratch => self.scratch = var,
            }
        }
        // Workgroup-stack's scratch: one workgroup's slabs, a Workgroup-class array (no binding).
        if let Some(sc) = self
            .k
            .scratch
            .filter(|s| s.layout == lalo_ir::ScratchLayout::Workgroup)
        {
            let arr = self.ty(TyKey::Array(Scalar::U32, (sc.workgroup_bytes() / 4) as u32));
            let ptr = self.ty(TyKey::Pointer(StorageClass::Workgroup, arr));
            self.scratch = self.variable(ptr, StorageClass::Workgroup);
            self.name(self.scratch, "scratch");
        }
        let v3 = self.ty(TyKey::Vector(Scalar::U32, 3));
        let ptr = self.ty(TyKey::Pointer(StorageClass::Input, v3));
        self.gid_var = self.variable(ptr, StorageClass::Input);
        self.decorate(
            self.gid_var,
            Decoration::BuiltIn,
            vec![Operand::BuiltIn(BuiltIn::GlobalInvocationId)],
        );
        self.name(self.gid_var, "gl_GlobalInvocationID");
    }

    /// A new struct type (structs are never shared: each binding has its own, decorated `Block`).
    fn struct_of(&mut self, members: &[Word]) -> Word {
        let id = self.id();
        self.globals.push(Instruction::new(
            Op::TypeStruct,
            None,
            Some(id),
            members.iter().map(|&m| Operand::IdRef(m)).collect(),
        ));
        self.decorate(id, Decoration::Block, vec![]);
        id
    }

    fn member_offset(&mut self, st: Word, member: u32, offset: u32) {
        self.member_decorate(st, member, Decoration::Offset, Some(offset));
    }

    /// `OpMemberDecorate st member decoration [literal]`.
    fn member_decorate(&mut self, st: Word, member: u32, d: Decoration, literal: Option<u32>) {
        let mut operands = vec![
            Operand::IdRef(st),
            Operand::LiteralBit32(member),
            Operand::Decoration(d),
        ];
        operands.extend(literal.map(Operand::LiteralBit32));
        self.annotations
            .push(Instruction::new(Op::MemberDecorate, None, None, operands));
    }

    fn variable(&mut self, ptr: Word, class: StorageClass) -> Word {
        let id = self.id();
        self.globals.push(Instruction::new(
            Op::Variable,
            Some(ptr),
            Some(id),
            vec![Operand::StorageClass(class)],
        ));
        id
    }
}
