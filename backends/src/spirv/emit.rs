//! Structured form -> SPIR-V words: a printer that appends one instruction (or a short fixed sequence) per
//! value and statement, with every type and constant kept in a table so that the work per instruction is
//! constant and emission is linear in the size of what is emitted.
//!
//! The module is assembled from `rspirv::dr` sections directly rather than through `dr::Builder`, whose
//! type and constant deduplication searches the whole global section on every call.
//!
//! This module assembles the module; its parts are `types` (types, constants, decorations), `interface`
//! (the bindings), `stmts` (blocks and statements) and `values` (one instruction per value).

use super::{SpirvError, SpirvOptions};
use crate::layout::BindingLayout;
use crate::structured::Function;
use lalo_ir::{Kernel, Literal};
use rspirv::binary::Assemble;
use rspirv::dr::{self, Instruction, Operand};
use rspirv::spirv::{
    AddressingModel, Capability, ExecutionMode, ExecutionModel, FunctionControl, MemoryModel, Op,
    StorageClass, Word,
};
use std::collections::HashMap;
use types::TyKey;

mod interface;
mod stmts;
mod types;
mod values;

type Result<T> = std::result::Result<T, SpirvError>;

/// The SPIR-V universal limit on the id bound (SPIR-V spec, "Universal Limits").
pub const MAX_ID_BOUND: u32 = 4_194_303;
/// Vulkan's guaranteed `maxUniformBufferRange`.
const MAX_UNIFORM_BYTES: u64 = 16_384;
/// Vulkan's guaranteed `maxComputeWorkGroupInvocations`.
const MAX_WORKGROUP_INVOCATIONS: u64 = 128;
/// Vulkan's guaranteed `maxComputeWorkGroupSize`.
const MAX_WORKGROUP_SIZE: [u32; 3] = [128, 128, 64];

/// Compiles `k`; see [`super::emit`].
pub(super) fn emit(k: &Kernel, sf: &Function, o: &SpirvOptions) -> Result<Vec<u32>> {
    let wg = o.workgroup_for(k);
    check_workgroup(k, wg)?;
    let layout = BindingLayout::of(k);
    if u64::from(layout.params_bytes) > MAX_UNIFORM_BYTES {
        return Err(limit(
            k,
            "the uniform block's size in bytes (maxUniformBufferRange)",
            layout.params_bytes.into(),
            MAX_UNIFORM_BYTES,
        ));
    }
    let mut p = Printer::new(k, sf);
    p.interface(&layout);
    let void = p.ty(TyKey::Void);
    let fn_ty = p.ty(TyKey::Function);
    let main = p.id();
    let entry = p.id();
    p.begin_block(entry);
    for l in &sf.locals {
        let pointee = p.value_ty(l.ty);
        let ptr = p.ty(TyKey::Pointer(StorageClass::Function, pointee));
        let var = p.id();
        p.fn_vars.push(Instruction::new(
            Op::Variable,
            Some(ptr),
            Some(var),
            vec![Operand::StorageClass(StorageClass::Function)],
        ));
        p.locals.push(var);
    }
    p.block(&sf.body)?;
    if !p.terminated() {
        p.inst(Op::Return, None, None, vec![]);
    }
    if p.next_id > MAX_ID_BOUND {
        return Err(limit(
            k,
            "the SPIR-V id bound",
            p.next_id.into(),
            MAX_ID_BOUND.into(),
        ));
    }
    // Function variables first in the entry block, where SPIR-V requires them, then the values that must
    // dominate every use.
    let mut head = std::mem::take(&mut p.fn_vars);
    head.append(&mut p.entry_values);
    head.append(&mut p.blocks[0].instructions);
    p.blocks[0].instructions = head;

    let mut header = dr::ModuleHeader::new(p.next_id);
    header.set_version(1, 3);
    let m = dr::Module {
        header: Some(header),
        capabilities: vec![Instruction::new(
            Op::Capability,
            None,
            None,
            vec![Operand::Capability(Capability::Shader)],
        )],
        extensions: vec![],
        ext_inst_imports: vec![Instruction::new(
            Op::ExtInstImport,
            None,
            Some(p.glsl),
            vec![Operand::LiteralString("GLSL.std.450".into())],
        )],
        memory_model: Some(Instruction::new(
            Op::MemoryModel,
            None,
            None,
            vec![
                Operand::AddressingModel(AddressingModel::Logical),
                Operand::MemoryModel(MemoryModel::GLSL450),
            ],
        )),
        entry_points: vec![Instruction::new(
            Op::EntryPoint,
            None,
            None,
            vec![
                Operand::ExecutionModel(ExecutionModel::GLCompute),
                Operand::IdRef(main),
                Operand::LiteralString("main".into()),
                Operand::IdRef(p.gid_var),
            ],
        )],
        execution_modes: vec![Instruction::new(
            Op::ExecutionMode,
            None,
            None,
            vec![
                Operand::IdRef(main),
                Operand::ExecutionMode(ExecutionMode::LocalSize),
                Operand::LiteralBit32(wg.0),
                Operand::LiteralBit32(wg.1),
                Operand::LiteralBit32(wg.2),
            ],
        )],
        debug_string_source: vec![],
        debug_names: std::mem::take(&mut p.names),
        debug_module_processed: vec![],
        annotations: std::mem::take(&mut p.annotations),
        types_global_values: std::mem::take(&mut p.globals),
        functions: vec![dr::Function {
            def: Some(Instruction::new(
                Op::Function,
                Some(void),
                Some(main),
                vec![
                    Operand::FunctionControl(FunctionControl::NONE),
                    Operand::IdRef(fn_ty),
                ],
            )),
            end: Some(Instruction::new(Op::FunctionEnd, None, None, vec![])),
            parameters: vec![],
            blocks: std::mem::take(&mut p.blocks),
        }],
    };
    Ok(m.assemble())
}

fn limit(k: &Kernel, limit: &'static str, value: u64, max: u64) -> SpirvError {
    SpirvError::Limit {
        kernel: k.name.clone(),
        limit,
        value,
        max,
    }
}

fn check_workgroup(k: &Kernel, wg: (u32, u32, u32)) -> Result<()> {
    let dims = [wg.0, wg.1, wg.2];
    const NAMES: [&str; 3] = [
        "the workgroup size x (maxComputeWorkGroupSize[0])",
        "the workgroup size y (maxComputeWorkGroupSize[1])",
        "the workgroup size z (maxComputeWorkGroupSize[2])",
    ];
    for i in 0..3 {
        if dims[i] == 0 || dims[i] > MAX_WORKGROUP_SIZE[i] {
            return Err(limit(
                k,
                NAMES[i],
                dims[i].into(),
                MAX_WORKGROUP_SIZE[i].into(),
            ));
        }
    }
    let total = dims.iter().map(|&d| u64::from(d)).product::<u64>();
    if total > MAX_WORKGROUP_INVOCATIONS {
        return Err(limit(
            k,
            "the invocations per workgroup (maxComputeWorkGroupInvocations)",
            total,
            MAX_WORKGROUP_INVOCATIONS,
        ));
    }
    Ok(())
}

/// The printer's state: the module's sections so far, and the id of each value and local.
struct Printer<'f> {
    k: &'f Kernel,
    sf: &'f Function,
    next_id: Word,
    glsl: Word,
    names: Vec<Instruction>,
    annotations: Vec<Instruction>,
    globals: Vec<Instruction>,
    types: HashMap<TyKey, Word>,
    consts: HashMap<Literal, Word>,
    /// Function variables, hoisted into the entry block at the end.
    fn_vars: Vec<Instruction>,
    /// Non-finite float constants, made in the entry block as bitcasts of their bits (naga rejects NaN and
    /// infinite literals in constant expressions, so they cannot be `OpConstant`s).
    entry_values: Vec<Instruction>,
    blocks: Vec<dr::Block>,
    /// The id of each defined value (0 until defined).
    values: Vec<Word>,
    locals: Vec<Word>,
    params: Word,
    inputs: Vec<Word>,
    outputs: Vec<Word>,
    scratch: Word,
    gid_var: Word,
}

impl<'f> Printer<'f> {
    fn new(k: &'f Kernel, sf: &'f Function) -> Self {
        Printer {
            k,
            sf,
            next_id: 2,
            glsl: 1,
            names: Vec::new(),
            annotations: Vec::new(),
            globals: Vec::new(),
            types: HashMap::new(),
            consts: HashMap::new(),
            fn_vars: Vec::new(),
            entry_values: Vec::new(),
            blocks: Vec::new(),
            values: vec![0; sf.values.len()],
            locals: Vec::new(),
            params: 0,
            inputs: Vec::new(),
            outputs: Vec::new(),
            scratch: 0,
            gid_var: 0,
        }
    }

    fn id(&mut self) -> Word {
        let id = self.next_id;
        self.next_id = self.next_id.saturating_add(1);
        id
    }
}
