//! The emitter: one walk over the kernel's expression DAG in evaluation order, building SPIR-V with rspirv.

use super::facts::Facts;
use super::{SpirvError, SpirvOptions};
use crate::layout::{BindingKind, BindingLayout, PARAMS_HEADER_WORDS, SCRATCH_BASE_WORD};
use lalo_ir::linearity::Linearity;
use lalo_ir::verify::{verify_kernel, Stage, VerifyOptions};
use lalo_ir::{Axis, BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, VarId};
use rspirv::binary::Assemble;
use rspirv::dr::{self, Builder, InsertPoint, Operand};
use rspirv::spirv::{
    AddressingModel, BuiltIn, Capability, Decoration, ExecutionMode, ExecutionModel,
    FunctionControl, LoopControl, MemoryModel, Op, SelectionControl, StorageClass, Word,
};
use std::collections::HashMap;
use std::collections::HashSet;

type Result<T> = std::result::Result<T, SpirvError>;

/// The SPIR-V universal limit on the id bound (SPIR-V spec, "Universal Limits").
const MAX_ID_BOUND: u64 = 4_194_303;
/// Vulkan's guaranteed `maxUniformBufferRange`.
const MAX_UNIFORM_BYTES: u64 = 16_384;
/// Vulkan's guaranteed `maxComputeWorkGroupInvocations`.
const MAX_WORKGROUP_INVOCATIONS: u64 = 128;
/// Vulkan's guaranteed `maxComputeWorkGroupSize`.
const MAX_WORKGROUP_SIZE: [u32; 3] = [128, 128, 64];

// GLSL.std.450 instruction numbers.
const GLSL_FLOOR: u32 = 8;
const GLSL_SQRT: u32 = 31;
const GLSL_UMIN: u32 = 38;
const GLSL_FMA: u32 = 50;

/// later store has overtaken; reading or writing through it is rejected.
/// A memory token: an index into [`Emitter::tokens`].
type TokenId = usize;

/// What the emitter knows of a token: effects are emitted in evaluation order, which is token order as long
/// as no token is used after a store (or a move into a loop's or an `if`'s state) consumed it.
#[derive(Clone, Copy, Debug)]
struct TokenState {
    /// A store or a move consumed it.
    consumed: bool,
    /// The loop nesting depth where it was made: a loop must not consume a token made outside it, since it
    /// would consume it again on the next iteration.
    depth: u32,
}

/// How a `vec` value is held.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum VecRepr {
    /// `vec<T, 1>`: the element itself.
    One(Word),
    /// `vec<T, 2..=4>`: an `OpTypeVector` value.
    Small(Word),
    /// `vec<T, 5..>`: a pointer to a Function variable of `OpTypeArray` type that holds the value.
    Array(Word),
}

/// An IR value during emission.
#[derive(Clone, Debug, PartialEq)]
enum Val {
    Scalar(Scalar, Word),
    Tuple(Vec<Val>),
    Vec {
        elem: Scalar,
        len: u32,
        repr: VecRepr,
        /// Whether the node that made this value made or updated its array variable itself, so that nothing
        /// but this value can still need what the variable held before: an `if` or a `while` may then keep
        /// its result in that variable instead of a copy. Cleared when the value is reached again through a
        /// variable or the cache.
        owned: bool,
    },
    Token(TokenId),
}

/// Storage for a value across control flow (the state of a loop, the result of an `if`).
#[derive(Clone, Debug)]
enum Slot {
    Scalar(Scalar, Word),
    Tuple(Vec<Slot>),
    /// `owned`: whether the value read back owns `var` (see [`Val::Vec`]).
    Vec {
        elem: Scalar,
        len: u32,
        var: Word,
        owned: bool,
    },
    Token,
}

/// The binding variables and types of the interface.
struct Interface {
    params: Word,
    inputs: Vec<(Word, Scalar)>,
    outputs: Vec<(Word, Scalar)>,
    scratch: Option<Word>,
}

struct Emitter<'k> {
    k: &'k Kernel,
    bounds: BoundsPolicy,
    facts: Facts,
    /// Which `vec_write`s may update their vector in place.
    lin: Linearity,
    b: Builder,
    glsl: Word,
    consts: HashMap<(Word, u32), Word>,
    /// Function variables, hoisted into the entry block at the end.
    fn_vars: Vec<dr::Instruction>,
    /// Non-finite float constants, made in the entry block as bitcasts of their bits (naga rejects NaN and
    /// infinite literals in constant expressions, so they cannot be `OpConstant`s).
    entry_values: Vec<dr::Instruction>,
    io: Interface,
    /// Values of `global_id.x/y` (offset included) and `grid_size.x/y`.
    gid: [Word; 2],
    size: [Word; 2],
    /// The dispatch's scratch base (see [`crate::layout`]), loaded at the top when there is a scratch buffer.
    scratch_base: Word,
    /// The value of each bound variable.
    env: Vec<Option<Val>>,
    /// Variables that have been bound at some point (a second binding invalidates the cache).
    ever_bound: Vec<bool>,
    /// Values of already-emitted nodes that dominate the current block; `scopes` holds the undo logs.
    cache: HashMap<ExprId, Val>,
    scopes: Vec<Vec<ExprId>>,
    /// Every token made so far, and an undo log of consumptions for the arms of an `if`.
    tokens: Vec<TokenState>,
    consumed_log: Vec<TokenId>,
    /// Loop nesting depth of the code being emitted.
    depth: u32,
}

/// Compiles `k`; see [`super::emit`].
pub(super) fn emit(k: &Kernel, o: &SpirvOptions) -> Result<Vec<u32>> {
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
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Lowered,
        },
    )
    .map_err(|errors| SpirvError::Verify { errors })?;

    let mut b = Builder::new();
    b.set_version(1, 3);
    b.capability(Capability::Shader);
    let glsl = b.ext_inst_import("GLSL.std.450");
    b.memory_model(AddressingModel::Logical, MemoryModel::GLSL450);

    let mut e = Emitter {
        k,
        bounds: o.bounds,
        facts: Facts::of(k),
        lin: Linearity::analyze(k, &info),
        b,
        glsl,
        consts: HashMap::new(),
        fn_vars: Vec::new(),
        entry_values: Vec::new(),
        io: Interface {
            params: 0,
            inputs: Vec::new(),
            outputs: Vec::new(),
            scratch: None,
        },
        gid: [0; 2],
        size: [0; 2],
        scratch_base: 0,
        env: vec![None; k.vars.len()],
        ever_bound: vec![false; k.vars.len()],
        cache: HashMap::new(),
        scopes: vec![Vec::new()],
        tokens: Vec::new(),
        consumed_log: Vec::new(),
        depth: 0,
    };
    e.interface(&layout);
    let invocation_id = e.builtin_global_id();
    let void = e.b.type_void();
    let fn_ty = e.b.type_function(void, []);
    let main =
        e.b.begin_function(void, None, FunctionControl::NONE, fn_ty)
            .map_err(internal)?;
    e.b.begin_block(None).map_err(internal)?;
    e.kernel_body(invocation_id)?;
    e.b.end_function().map_err(internal)?;

    // Hoist the Function variables to the top of the entry block, where SPIR-V requires them, followed by the
    // values that must dominate every use.
    e.b.select_function(Some(0)).map_err(internal)?;
    e.b.select_block(Some(0)).map_err(internal)?;
    let mut hoisted = std::mem::take(&mut e.fn_vars);
    hoisted.append(&mut e.entry_values);
    for inst in hoisted.into_iter().rev() {
        e.b.insert_into_block(InsertPoint::Begin, inst)
            .map_err(internal)?;
    }
    e.b.select_block(None).map_err(internal)?;
    e.b.select_function(None).map_err(internal)?;

    e.b.entry_point(ExecutionModel::GLCompute, main, "main", [invocation_id]);
    e.b.execution_mode(main, ExecutionMode::LocalSize, [wg.0, wg.1, wg.2]);
    let module = e.b.module();
    let bound = module.header.as_ref().map_or(0, |h| h.bound);
    if u64::from(bound) > MAX_ID_BOUND {
        return Err(limit(k, "the SPIR-V id bound", bound.into(), MAX_ID_BOUND));
    }
    Ok(module.assemble())
}

fn limit(k: &Kernel, limit: &'static str, value: u64, max: u64) -> SpirvError {
    SpirvError::Limit {
        kernel: k.name.clone(),
        limit,
        value,
        max,
    }
}

fn internal(e: rspirv::dr::Error) -> SpirvError {
    SpirvError::Internal(e.to_string())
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
            return Err(SpirvError::Limit {
                kernel: k.name.clone(),
                limit: NAMES[i],
                value: dims[i].into(),
                max: MAX_WORKGROUP_SIZE[i].into(),
            });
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

impl Emitter<'_> {
    // ----- errors -----

    fn invalid(&self, e: ExprId, message: impl Into<String>) -> SpirvError {
        SpirvError::Invalid {
            construct: self.k.exprs[e].kind_name(),
            span: self.k.span(e),
            message: message.into(),
        }
    }

    fn unsupported(&self, e: ExprId, message: impl Into<String>) -> SpirvError {
        SpirvError::Unsupported {
            construct: self.k.exprs[e].kind_name(),
            span: self.k.span(e),
            message: message.into(),
        }
    }

    // ----- types and constants -----

    fn ty(&mut self, s: Scalar) -> Word {
        match s {
            Scalar::Bool => self.b.type_bool(),
            Scalar::I32 => self.b.type_int(32, 1),
            Scalar::U32 => self.b.type_int(32, 0),
            Scalar::F32 => self.b.type_float(32, None),
        }
    }

    fn vector_ty(&mut self, s: Scalar, len: u32) -> Word {
        let t = self.ty(s);
        self.b.type_vector(t, len)
    }

    fn array_ty(&mut self, s: Scalar, len: u32) -> Word {
        let t = self.ty(s);
        let n = self.c_u32(len);
        self.b.type_array(t, n)
    }

    fn ptr_ty(&mut self, class: StorageClass, pointee: Word) -> Word {
        self.b.type_pointer(None, class, pointee)
    }

    fn constant(&mut self, lit: Literal) -> Word {
        let s = lit.scalar();
        let ty = self.ty(s);
        let bits = match lit {
            Literal::Bool(v) => u32::from(v),
            Literal::I32(v) => v as u32,
            Literal::U32(v) => v,
            Literal::F32(v) => v,
        };
        if let Some(&id) = self.consts.get(&(ty, bits)) {
            return id;
        }
        if s == Scalar::F32 && !f32::from_bits(bits).is_finite() {
            let word = self.c_u32(bits);
            let id = self.b.id();
            self.entry_values.push(dr::Instruction::new(
                Op::Bitcast,
                Some(ty),
                Some(id),
                vec![Operand::IdRef(word)],
            ));
            self.consts.insert((ty, bits), id);
            return id;
        }
        let id = match lit {
            Literal::Bool(true) => self.b.constant_true(ty),
            Literal::Bool(false) => self.b.constant_false(ty),
            _ => self.b.constant_bit32(ty, bits),
        };
        self.consts.insert((ty, bits), id);
        id
    }

    fn c_u32(&mut self, v: u32) -> Word {
        self.constant(Literal::U32(v))
    }

    fn c_i32(&mut self, v: i32) -> Word {
        self.constant(Literal::I32(v))
    }

    fn c_f32(&mut self, bits: u32) -> Word {
        self.constant(Literal::F32(bits))
    }

    fn zero(&mut self, s: Scalar) -> Word {
        self.constant(Literal::zero(s))
    }

    fn one(&mut self, s: Scalar) -> Word {
        match s {
            Scalar::Bool => self.constant(Literal::Bool(true)),
            Scalar::I32 => self.c_i32(1),
            Scalar::U32 => self.c_u32(1),
            Scalar::F32 => self.c_f32(1.0f32.to_bits()),
        }
    }

    // ----- instructions -----

    /// Appends `op` with a result of type `ty` and id operands; returns the result id.
    fn op(&mut self, op: Op, ty: Word, args: &[Word]) -> Result<Word> {
        let id = self.b.id();
        let inst = dr::Instruction::new(
            op,
            Some(ty),
            Some(id),
            args.iter().map(|&a| Operand::IdRef(a)).collect(),
        );
        self.b
            .insert_into_block(InsertPoint::End, inst)
            .map_err(internal)?;
        Ok(id)
    }

    /// A float operation that no driver may fuse with its neighbours (Vulkan allows contraction otherwise).
    fn float_op(&mut self, op: Op, args: &[Word]) -> Result<Word> {
        let f = self.ty(Scalar::F32);
        let id = self.op(op, f, args)?;
        self.b.decorate(id, Decoration::NoContraction, []);
        Ok(id)
    }

    fn glsl(&mut self, inst: u32, ty: Word, args: &[Word]) -> Result<Word> {
        let set = self.glsl;
        self.b
            .ext_inst(ty, None, set, inst, args.iter().map(|&a| Operand::IdRef(a)))
            .map_err(internal)
    }

    fn bool_op(&mut self, op: Op, args: &[Word]) -> Result<Word> {
        let t = self.ty(Scalar::Bool);
        self.op(op, t, args)
    }

    fn select(&mut self, s: Scalar, c: Word, a: Word, b: Word) -> Result<Word> {
        let t = self.ty(s);
        self.op(Op::Select, t, &[c, a, b])
    }

    fn bitcast(&mut self, to: Scalar, x: Word) -> Result<Word> {
        let t = self.ty(to);
        self.op(Op::Bitcast, t, &[x])
    }

    fn load(&mut self, ty: Word, ptr: Word) -> Result<Word> {
        self.b.load(ty, None, ptr, None, []).map_err(internal)
    }

    fn store(&mut self, ptr: Word, v: Word) -> Result<()> {
        self.b.store(ptr, v, None, []).map_err(internal)
    }

    /// A Function variable of type `pointee`, declared in the entry block.
    fn fn_var(&mut self, pointee: Word) -> Word {
        let ptr = self.ptr_ty(StorageClass::Function, pointee);
        let id = self.b.id();
        self.fn_vars.push(dr::Instruction::new(
            Op::Variable,
            Some(ptr),
            Some(id),
            vec![Operand::StorageClass(StorageClass::Function)],
        ));
        id
    }

    fn label(&mut self) -> Word {
        self.b.id()
    }

    fn begin(&mut self, label: Word) -> Result<()> {
        self.b.begin_block(Some(label)).map(drop).map_err(internal)
    }

    fn branch(&mut self, to: Word) -> Result<()> {
        self.b.branch(to).map_err(internal)
    }

    // ----- the interface -----

    /// Declares the bindings of `layout`.
    fn interface(&mut self, layout: &BindingLayout) {
        let u32_t = self.ty(Scalar::U32);
        for binding in &layout.bindings {
            match binding.kind {
                BindingKind::Params => {
                    let mut members = vec![u32_t; PARAMS_HEADER_WORDS as usize];
                    for p in &self.k.params {
                        // A bool parameter is a u32 word 0 / 1.
                        let s = if p.ty == Scalar::Bool {
                            Scalar::U32
                        } else {
                            p.ty
                        };
                        members.push(self.ty(s));
                    }
                    let id = self.b.id();
                    let st = self.b.type_struct_id(Some(id), members.iter().copied());
                    self.b.decorate(st, Decoration::Block, []);
                    for i in 0..members.len() as u32 {
                        self.b.member_decorate(
                            st,
                            i,
                            Decoration::Offset,
                            [Operand::LiteralBit32(4 * i)],
                        );
                    }
                    self.b.name(st, "Params");
                    let ptr = self.ptr_ty(StorageClass::Uniform, st);
                    let var = self.b.variable(ptr, None, StorageClass::Uniform, None);
                    self.decorate_binding(var, binding.binding, &binding.name);
                    self.io.params = var;
                }
                BindingKind::Input(_) | BindingKind::Output(_) | BindingKind::Scratch => {
                    let elem = self.ty(binding.elem);
                    let rta = self.b.type_runtime_array(elem);
                    // Runtime arrays are deduplicated by rspirv: decorate each one once.
                    let decorated = self.b.module_ref().annotations.iter().any(|a| {
                        a.class.opcode == Op::Decorate
                            && a.operands.first() == Some(&Operand::IdRef(rta))
                    });
                    if !decorated {
                        self.b
                            .decorate(rta, Decoration::ArrayStride, [Operand::LiteralBit32(4)]);
                    }
                    let id = self.b.id();
                    let st = self.b.type_struct_id(Some(id), [rta]);
                    self.b.decorate(st, Decoration::Block, []);
                    self.b
                        .member_decorate(st, 0, Decoration::Offset, [Operand::LiteralBit32(0)]);
                    if matches!(binding.kind, BindingKind::Input(_)) {
                        self.b.member_decorate(st, 0, Decoration::NonWritable, []);
                    }
                    let ptr = self.ptr_ty(StorageClass::StorageBuffer, st);
                    let var = self
                        .b
                        .variable(ptr, None, StorageClass::StorageBuffer, None);
                    self.decorate_binding(var, binding.binding, &binding.name);
                    match binding.kind {
                        BindingKind::Input(_) => self.io.inputs.push((var, binding.elem)),
                        BindingKind::Output(_) => self.io.outputs.push((var, binding.elem)),
                        _ => self.io.scratch = Some(var),
                    }
                }
            }
        }
    }

    fn decorate_binding(&mut self, var: Word, binding: u32, name: &str) {
        self.b
            .decorate(var, Decoration::DescriptorSet, [Operand::LiteralBit32(0)]);
        self.b
            .decorate(var, Decoration::Binding, [Operand::LiteralBit32(binding)]);
        self.b.name(var, name);
    }

    fn builtin_global_id(&mut self) -> Word {
        let v3 = self.vector_ty(Scalar::U32, 3);
        let ptr = self.ptr_ty(StorageClass::Input, v3);
        let var = self.b.variable(ptr, None, StorageClass::Input, None);
        self.b.decorate(
            var,
            Decoration::BuiltIn,
            [Operand::BuiltIn(BuiltIn::GlobalInvocationId)],
        );
        self.b.name(var, "gl_GlobalInvocationID");
        var
    }

    /// Loads word `member` of the uniform block as `s`.
    fn uniform(&mut self, member: u32, s: Scalar) -> Result<Word> {
        let t = self.ty(s);
        let ptr = self.ptr_ty(StorageClass::Uniform, t);
        let m = self.c_u32(member);
        let params = self.io.params;
        let p = self
            .b
            .access_chain(ptr, None, params, [m])
            .map_err(internal)?;
        self.load(t, p)
    }

    /// A pointer to element `index` of the runtime array in storage buffer `var`.
    fn element(&mut self, var: Word, s: Scalar, index: Word) -> Result<Word> {
        let t = self.ty(s);
        let ptr = self.ptr_ty(StorageClass::StorageBuffer, t);
        let zero = self.c_u32(0);
        self.b
            .access_chain(ptr, None, var, [zero, index])
            .map_err(internal)
    }

    /// `min(index, arrayLength - 1)`: in range for any non-empty binding (Vulkan forbids empty ones).
    fn clamp_to_buffer(&mut self, var: Word, index: Word) -> Result<(Word, Word)> {
        let u = self.ty(Scalar::U32);
        let len = self.b.array_length(u, None, var, 0).map_err(internal)?;
        let one = self.c_u32(1);
        let last = self.op(Op::ISub, u, &[len, one])?;
        let clamped = self.glsl(GLSL_UMIN, u, &[index, last])?;
        Ok((clamped, len))
    }

    // ----- the kernel -----

    fn kernel_body(&mut self, invocation_id: Word) -> Result<()> {
        let u = self.ty(Scalar::U32);
        let v3 = self.vector_ty(Scalar::U32, 3);
        let id = self.load(v3, invocation_id)?;
        for axis in 0..2u32 {
            let raw = self
                .b
                .composite_extract(u, None, id, [axis])
                .map_err(internal)?;
            let offset = self.uniform(2 + axis, Scalar::U32)?;
            self.gid[axis as usize] = self.op(Op::IAdd, u, &[raw, offset])?;
            self.size[axis as usize] = self.uniform(axis, Scalar::U32)?;
        }
        if self.io.scratch.is_some() {
            self.scratch_base = self.uniform(SCRATCH_BASE_WORD, Scalar::U32)?;
        }
        let in_x = self.bool_op(Op::ULessThan, &[self.gid[0], self.size[0]])?;
        let in_y = self.bool_op(Op::ULessThan, &[self.gid[1], self.size[1]])?;
        let inside = self.bool_op(Op::LogicalAnd, &[in_x, in_y])?;
        let (run, end) = (self.label(), self.label());
        self.b
            .selection_merge(end, SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(inside, run, end, [])
            .map_err(internal)?;
        self.begin(run)?;

        let result = self.expr(self.k.body)?;
        let values = self.outputs_of(result)?;
        let row = self.op(Op::IMul, u, &[self.gid[1], self.size[0]])?;
        let index = self.op(Op::IAdd, u, &[row, self.gid[0]])?;
        for (i, (s, v)) in values.into_iter().enumerate() {
            let (var, elem) = self.io.outputs[i];
            if s != elem {
                return Err(self.invalid(
                    self.k.body,
                    format!(
                        "output `{}` has type {elem} but the body yields {s}",
                        self.k.outputs[i].name
                    ),
                ));
            }
            let p = self.element(var, elem, index)?;
            self.store(p, v)?;
        }
        self.branch(end)?;
        self.begin(end)?;
        self.b.ret().map_err(internal)
    }

    /// The scalars the body yields, one per output.
    fn outputs_of(&self, v: Val) -> Result<Vec<(Scalar, Word)>> {
        let n = self.k.outputs.len();
        let parts = match v {
            Val::Scalar(s, w) if n == 1 => return Ok(vec![(s, w)]),
            Val::Tuple(parts) if parts.len() == n => parts,
            other => {
                return Err(self.invalid(
                    self.k.body,
                    format!(
                        "the body must yield one scalar per output ({n}), not {}",
                        describe(&other)
                    ),
                ))
            }
        };
        parts
            .into_iter()
            .map(|p| match p {
                Val::Scalar(s, w) => Ok((s, w)),
                other => Err(self.invalid(
                    self.k.body,
                    format!("an output value must be a scalar, not {}", describe(&other)),
                )),
            })
            .collect()
    }

    // ----- the cache of emitted values -----

    fn push_scope(&mut self) {
        self.scopes.push(Vec::new());
    }

    fn pop_scope(&mut self) {
        for e in self.scopes.pop().unwrap_or_default() {
            self.cache.remove(&e);
        }
    }

    fn bind(&mut self, e: ExprId, var: VarId, v: Val) -> Result<()> {
        let i = var.index();
        if i >= self.env.len() {
            return Err(self.invalid(e, "binds a variable that is not in the kernel's table"));
        }
        if self.env[i].is_some() {
            return Err(self.unsupported(
                e,
                format!(
                    "variable `{}` is bound again inside its own scope",
                    self.k.var_name(var)
                ),
            ));
        }
        if std::mem::replace(&mut self.ever_bound[i], true) {
            // Cached nodes may depend on the earlier binding of this variable.
            self.cache.clear();
        }
        self.env[i] = Some(v);
        Ok(())
    }

    fn unbind(&mut self, var: VarId) {
        self.env[var.index()] = None;
    }

    // ----- expressions -----

    fn expr(&mut self, e: ExprId) -> Result<Val> {
        if e.index() >= self.k.exprs.len() {
            return Err(SpirvError::Invalid {
                construct: "node",
                span: self.k.span,
                message: format!("operand {e:?} is not a node of the kernel"),
            });
        }
        if let Some(v) = self.cache.get(&e) {
            return Ok(disown(v.clone()));
        }
        let v = stacker::maybe_grow(64 * 1024, 4 * 1024 * 1024, || self.expr_uncached(e))?;
        // A shared node's value comes back from the cache, holding the same variables.
        let v = if self.facts.is_shared(e) {
            disown(v)
        } else {
            v
        };
        self.cache.insert(e, v.clone());
        if let Some(scope) = self.scopes.last_mut() {
            scope.push(e);
        }
        Ok(v)
    }

    fn scalar(&mut self, e: ExprId) -> Result<(Scalar, Word)> {
        match self.expr(e)? {
            Val::Scalar(s, w) => Ok((s, w)),
            other => Err(self.invalid(e, format!("expected a scalar, found {}", describe(&other)))),
        }
    }

    fn scalar_of(&mut self, e: ExprId, want: Scalar, what: &str) -> Result<Word> {
        let (s, w) = self.scalar(e)?;
        if s != want {
            return Err(self.invalid(e, format!("{what} must be {want}, not {s}")));
        }
        Ok(w)
    }

    fn expr_uncached(&mut self, e: ExprId) -> Result<Val> {
        let k = self.k;
        match &k.exprs[e] {
            Expr::Const(lit) => Ok(Val::Scalar(lit.scalar(), self.constant(*lit))),
            Expr::Var(v) => match self.env.get(v.index()) {
                Some(Some(val)) => Ok(disown(val.clone())),
                _ => Err(self.invalid(
                    e,
                    format!("variable `{}` is not bound here", self.var_name(*v)),
                )),
            },
            Expr::Let { var, value, body } => {
                let v = self.expr(*value)?;
                self.bind(e, *var, v)?;
                let r = self.expr(*body);
                self.unbind(*var);
                r
            }
            Expr::Tuple(xs) => Ok(Val::Tuple(
                xs.iter().map(|&x| self.expr(x)).collect::<Result<_>>()?,
            )),
            Expr::Proj { tuple, index } => match self.expr(*tuple)? {
                Val::Tuple(mut parts) if (*index as usize) < parts.len() => {
                    Ok(parts.swap_remove(*index as usize))
                }
                other => Err(self.invalid(e, format!("component {index} of {}", describe(&other)))),
            },
            Expr::Prim { op, args } => {
                if args.len() != op.arity() {
                    return Err(self.invalid(
                        e,
                        format!("takes {} operands, not {}", op.arity(), args.len()),
                    ));
                }
                let vals = args
                    .iter()
                    .map(|&a| self.scalar(a))
                    .collect::<Result<Vec<_>>>()?;
                let (s, w) = self.prim(e, *op, &vals)?;
                Ok(Val::Scalar(s, w))
            }
            Expr::Cast { to, arg } => {
                let (from, x) = self.scalar(*arg)?;
                Ok(Val::Scalar(*to, self.cast(from, *to, x)?))
            }
            Expr::Bitcast { to, arg } => {
                let (from, x) = self.scalar(*arg)?;
                if from == Scalar::Bool || *to == Scalar::Bool {
                    return Err(self.invalid(e, format!("cannot reinterpret {from} as {to}")));
                }
                let w = if from == *to {
                    x
                } else {
                    self.bitcast(*to, x)?
                };
                Ok(Val::Scalar(*to, w))
            }
            Expr::Cond { cond, then, els } => self.cond(e, *cond, *then, *els),
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.while_(e, *state, *init, *cond, *body),
            Expr::Load { buffer, index } => {
                let Some(&(var, elem)) = self.io.inputs.get(*buffer as usize) else {
                    return Err(self.invalid(e, format!("there is no input buffer {buffer}")));
                };
                let i = self.scalar_of(*index, Scalar::U32, "the index")?;
                // An index past the end reads 0: load at a clamped index, then select.
                let (clamped, len) = self.clamp_to_buffer(var, i)?;
                let p = self.element(var, elem, clamped)?;
                let t = self.ty(elem);
                let v = self.load(t, p)?;
                let inside = self.bool_op(Op::ULessThan, &[i, len])?;
                let zero = self.zero(elem);
                Ok(Val::Scalar(elem, self.select(elem, inside, v, zero)?))
            }
            Expr::Param(i) => {
                let Some(p) = k.params.get(*i as usize) else {
                    return Err(self.invalid(e, format!("there is no parameter {i}")));
                };
                let member = PARAMS_HEADER_WORDS + i;
                let w = if p.ty == Scalar::Bool {
                    let word = self.uniform(member, Scalar::U32)?;
                    let zero = self.c_u32(0);
                    self.bool_op(Op::INotEqual, &[word, zero])?
                } else {
                    self.uniform(member, p.ty)?
                };
                Ok(Val::Scalar(p.ty, w))
            }
            Expr::GlobalId(a) => Ok(Val::Scalar(Scalar::U32, self.gid[axis(*a)])),
            Expr::GridSize(a) => Ok(Val::Scalar(Scalar::U32, self.size[axis(*a)])),
            Expr::VecFill { len, value } => {
                if *len == 0 || *len > lalo_ir::MAX_VEC_LEN {
                    return Err(self.invalid(
                        e,
                        format!("length {len} is outside 1..={}", lalo_ir::MAX_VEC_LEN),
                    ));
                }
                let (elem, x) = self.scalar(*value)?;
                let repr = match *len {
                    1 => VecRepr::One(x),
                    n @ 2..=4 => {
                        let t = self.vector_ty(elem, n);
                        VecRepr::Small(self.op(Op::CompositeConstruct, t, &vec![x; n as usize])?)
                    }
                    n => {
                        let t = self.array_ty(elem, n);
                        let var = self.fn_var(t);
                        let value = self.op(Op::CompositeConstruct, t, &vec![x; n as usize])?;
                        self.store(var, value)?;
                        VecRepr::Array(var)
                    }
                };
                Ok(Val::Vec {
                    elem,
                    len: *len,
                    repr,
                    owned: true,
                })
            }
            Expr::VecIndex { vec, index } => {
                let (elem, len, repr) = self.vec_operand(*vec)?;
                let i = self.scalar_of(*index, Scalar::U32, "the index")?;
                self.check_constant_index(e, *index, len)?;
                let w = self.vec_index(*index, elem, len, repr, i)?;
                Ok(Val::Scalar(elem, w))
            }
            Expr::VecWrite { vec, index, value } => {
                let (elem, len, repr) = self.vec_operand(*vec)?;
                let i = self.scalar_of(*index, Scalar::U32, "the index")?;
                let x = self.scalar_of(*value, elem, "the value written")?;
                self.check_constant_index(e, *index, len)?;
                let in_place = self.lin.is_in_place(e);
                let repr = self.vec_write(*index, elem, len, repr, i, x, in_place)?;
                // In place, the write consumed what the variable held; otherwise it wrote a fresh copy.
                Ok(Val::Vec {
                    elem,
                    len,
                    repr,
                    owned: true,
                })
            }
            // Every chain of tokens orders its own region of the scratch buffer (as global-stack lowering
            // makes them), so a new chain may start anywhere.
            Expr::TokenStart => Ok(Val::Token(self.new_token())),
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => {
                let scratch = self.scratch_var(e)?;
                let t = self.token_operand(e, *token)?;
                self.take_token(e, t, false)?;
                let off = self.scalar_of(*offset, Scalar::U32, "the offset")?;
                let off = self.scratch_offset(scratch, off)?;
                let p = self.element(scratch, Scalar::U32, off)?;
                let u = self.ty(Scalar::U32);
                let word = self.load(u, p)?;
                let w = match elem {
                    Scalar::U32 => word,
                    Scalar::Bool => {
                        let zero = self.c_u32(0);
                        self.bool_op(Op::INotEqual, &[word, zero])?
                    }
                    s => self.bitcast(*s, word)?,
                };
                Ok(Val::Scalar(*elem, w))
            }
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => {
                let scratch = self.scratch_var(e)?;
                let t = self.token_operand(e, *token)?;
                let off = self.scalar_of(*offset, Scalar::U32, "the offset")?;
                let (s, x) = self.scalar(*value)?;
                // The operands may still read through the token; the store consumes it after them.
                self.take_token(e, t, true)?;
                let word = match s {
                    Scalar::U32 => x,
                    Scalar::Bool => {
                        let (one, zero) = (self.c_u32(1), self.c_u32(0));
                        self.select(Scalar::U32, x, one, zero)?
                    }
                    _ => self.bitcast(Scalar::U32, x)?,
                };
                let off = self.scratch_offset(scratch, off)?;
                let p = self.element(scratch, Scalar::U32, off)?;
                self.store(p, word)?;
                Ok(Val::Token(self.new_token()))
            }
        }
    }

    fn var_name(&self, v: VarId) -> &str {
        self.k.vars.get(v).map_or("?", |x| x.name.as_str())
    }

    fn new_token(&mut self) -> TokenId {
        self.tokens.push(TokenState {
            consumed: false,
            depth: self.depth,
        });
        self.tokens.len() - 1
    }

    fn scratch_var(&self, e: ExprId) -> Result<Word> {
        self.io
            .scratch
            .ok_or_else(|| self.invalid(e, "the kernel declares no scratch buffer"))
    }

    /// The element accessed for the absolute offset `off`: relative to the dispatch's scratch base (the binding
    /// may hold only this dispatch's slabs), then clamped into the buffer unless the bounds policy is
    /// `unchecked`, so that a faulty offset can never touch memory outside the binding.
    fn scratch_offset(&mut self, scratch: Word, off: Word) -> Result<Word> {
        let u = self.ty(Scalar::U32);
        let rel = self.op(Op::ISub, u, &[off, self.scratch_base])?;
        if self.bounds == BoundsPolicy::Unchecked {
            return Ok(rel);
        }
        Ok(self.clamp_to_buffer(scratch, rel)?.0)
    }

    /// Evaluates the token operand of the scratch access `e`.
    fn token_operand(&mut self, e: ExprId, token: ExprId) -> Result<TokenId> {
        match self.expr(token)? {
            Val::Token(t) => Ok(t),
            other => Err(self.invalid(e, format!("expected a token, found {}", describe(&other)))),
        }
    }

    /// Checks that token `t` may be used at `e`, and consumes it if `consume`.
    fn take_token(&mut self, e: ExprId, t: TokenId, consume: bool) -> Result<()> {
        let state = self.tokens[t];
        if state.consumed {
            return Err(self.unsupported(
                e,
                "its token was consumed by a store emitted before it, so it cannot be ordered before that \
                 store (tokens must be used linearly, as global-stack lowering makes them)",
            ));
        }
        if consume && state.depth < self.depth {
            return Err(self.unsupported(
                e,
                "it consumes a token made outside the enclosing loop, once per iteration (only the loop's \
                 state may carry a token from one iteration to the next)",
            ));
        }
        if consume {
            self.tokens[t].consumed = true;
            self.consumed_log.push(t);
        }
        Ok(())
    }

    /// Consumes every token in `v`, which moves into the state of a loop or the result of an `if` at `e`.
    fn move_tokens(&mut self, e: ExprId, v: &Val) -> Result<()> {
        match v {
            Val::Token(t) => self.take_token(e, *t, true),
            Val::Tuple(parts) => parts.iter().try_for_each(|p| self.move_tokens(e, p)),
            _ => Ok(()),
        }
    }

    // ----- vectors -----

    fn vec_operand(&mut self, e: ExprId) -> Result<(Scalar, u32, VecRepr)> {
        match self.expr(e)? {
            Val::Vec {
                elem, len, repr, ..
            } => Ok((elem, len, repr)),
            other => Err(self.invalid(e, format!("expected a vec, found {}", describe(&other)))),
        }
    }

    /// Under `unchecked`, a constant index out of range is a broken promise that naga and drivers reject:
    /// an error at the access `e`.
    fn check_constant_index(&self, e: ExprId, index: ExprId, len: u32) -> Result<()> {
        match self.k.exprs[index] {
            Expr::Const(Literal::U32(c)) if c >= len && self.bounds == BoundsPolicy::Unchecked => {
                Err(SpirvError::ConstIndexOutOfRange {
                    construct: self.k.exprs[e].kind_name(),
                    index: c,
                    len,
                    span: self.k.span(e),
                })
            }
            _ => Ok(()),
        }
    }

    /// Whether index node `index` is a constant below `len` (then no check is needed under any policy).
    fn index_in_range(&self, index: ExprId, len: u32) -> bool {
        matches!(self.k.exprs[index], Expr::Const(Literal::U32(c)) if c < len)
    }

    /// The index to access and, under `read-zero-skip-write`, the in-range condition.
    fn checked_index(&mut self, index: ExprId, len: u32, i: Word) -> Result<(Word, Option<Word>)> {
        if self.index_in_range(index, len) || self.bounds == BoundsPolicy::Unchecked {
            return Ok((i, None));
        }
        let u = self.ty(Scalar::U32);
        let last = self.c_u32(len - 1);
        let clamped = self.glsl(GLSL_UMIN, u, &[i, last])?;
        let inside = match self.bounds {
            BoundsPolicy::ReadZeroSkipWrite => {
                let n = self.c_u32(len);
                Some(self.bool_op(Op::ULessThan, &[i, n])?)
            }
            _ => None,
        };
        Ok((clamped, inside))
    }

    fn array_elem_ptr(&mut self, var: Word, elem: Scalar, i: Word) -> Result<Word> {
        let t = self.ty(elem);
        let ptr = self.ptr_ty(StorageClass::Function, t);
        self.b.access_chain(ptr, None, var, [i]).map_err(internal)
    }

    fn vec_index(
        &mut self,
        index: ExprId,
        elem: Scalar,
        len: u32,
        repr: VecRepr,
        i: Word,
    ) -> Result<Word> {
        // `vec<T, 1>`: the only element is at index 0, so clamping needs no code.
        if let VecRepr::One(x) = repr {
            if self.bounds != BoundsPolicy::ReadZeroSkipWrite || self.index_in_range(index, 1) {
                return Ok(x);
            }
        }
        let (at, inside) = self.checked_index(index, len, i)?;
        let t = self.ty(elem);
        let v = match repr {
            VecRepr::One(x) => x,
            VecRepr::Small(v) => self.op(Op::VectorExtractDynamic, t, &[v, at])?,
            VecRepr::Array(var) => {
                let p = self.array_elem_ptr(var, elem, at)?;
                self.load(t, p)?
            }
        };
        match inside {
            Some(c) => {
                let zero = self.zero(elem);
                self.select(elem, c, v, zero)
            }
            None => Ok(v),
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn vec_write(
        &mut self,
        index: ExprId,
        elem: Scalar,
        len: u32,
        repr: VecRepr,
        i: Word,
        x: Word,
        in_place: bool,
    ) -> Result<VecRepr> {
        if let VecRepr::One(old) = repr {
            if self.bounds != BoundsPolicy::ReadZeroSkipWrite || self.index_in_range(index, 1) {
                return Ok(VecRepr::One(x));
            }
            let zero = self.c_u32(0);
            let inside = self.bool_op(Op::IEqual, &[i, zero])?;
            return Ok(VecRepr::One(self.select(elem, inside, x, old)?));
        }
        let (at, inside) = self.checked_index(index, len, i)?;
        match repr {
            VecRepr::One(_) => unreachable!("handled above"),
            VecRepr::Small(v) => {
                let t = self.ty(elem);
                // A skipped write stores the element's old value back at the clamped index.
                let x = match inside {
                    Some(c) => {
                        let old = self.op(Op::VectorExtractDynamic, t, &[v, at])?;
                        self.select(elem, c, x, old)?
                    }
                    None => x,
                };
                let vt = self.vector_ty(elem, len);
                Ok(VecRepr::Small(self.op(
                    Op::VectorInsertDynamic,
                    vt,
                    &[v, x, at],
                )?))
            }
            VecRepr::Array(var) => {
                let target = if in_place {
                    var
                } else {
                    let at = self.array_ty(elem, len);
                    let copy = self.fn_var(at);
                    let whole = self.load(at, var)?;
                    self.store(copy, whole)?;
                    copy
                };
                let p = self.array_elem_ptr(target, elem, at)?;
                let x = match inside {
                    Some(c) => {
                        let t = self.ty(elem);
                        let old = self.load(t, p)?;
                        self.select(elem, c, x, old)?
                    }
                    None => x,
                };
                self.store(p, x)?;
                Ok(VecRepr::Array(target))
            }
        }
    }

    // ----- control flow -----

    /// Function variables able to hold values shaped like `v`. An array that `v` owns is its own slot (each
    /// variable at most once, tracked in `claimed`), so storing `v` copies nothing.
    fn alloc_slots(&mut self, v: &Val, claimed: &mut HashSet<Word>) -> Slot {
        match v {
            Val::Scalar(s, _) => {
                let t = self.ty(*s);
                Slot::Scalar(*s, self.fn_var(t))
            }
            Val::Tuple(parts) => {
                Slot::Tuple(parts.iter().map(|p| self.alloc_slots(p, claimed)).collect())
            }
            Val::Vec {
                elem,
                len,
                repr,
                owned,
            } => {
                let var = match *repr {
                    VecRepr::Array(var) if *owned && claimed.insert(var) => var,
                    _ => {
                        let t = self.vec_storage_ty(*elem, *len);
                        self.fn_var(t)
                    }
                };
                Slot::Vec {
                    elem: *elem,
                    len: *len,
                    var,
                    owned: true,
                }
            }
            Val::Token(_) => Slot::Token,
        }
    }

    /// Slots for the result of an `if` whose arms yield `t` and `f` (of one type). An array both arms keep in
    /// one variable stays there; otherwise an array that one arm owns becomes the slot, and only the other
    /// arm stores into it: what that variable held before the `if` is not needed once the owning arm has run,
    /// and in the other arm it is overwritten only at the arm's end.
    fn join_slots(&mut self, t: &Val, f: &Val, claimed: &mut HashSet<Word>) -> Slot {
        match (t, f) {
            (Val::Tuple(ts), Val::Tuple(fs)) if ts.len() == fs.len() => Slot::Tuple(
                ts.iter()
                    .zip(fs)
                    .map(|(t, f)| self.join_slots(t, f, claimed))
                    .collect(),
            ),
            (
                Val::Vec {
                    elem,
                    len,
                    repr: VecRepr::Array(a),
                    owned: ta,
                },
                Val::Vec {
                    repr: VecRepr::Array(b),
                    owned: fb,
                    ..
                },
            ) => {
                let (var, owned) = if a == b && claimed.insert(*a) {
                    (*a, *ta || *fb)
                } else if *ta && claimed.insert(*a) {
                    (*a, true)
                } else if *fb && claimed.insert(*b) {
                    (*b, true)
                } else {
                    let ty = self.array_ty(*elem, *len);
                    (self.fn_var(ty), true)
                };
                Slot::Vec {
                    elem: *elem,
                    len: *len,
                    var,
                    owned,
                }
            }
            _ => self.alloc_slots(t, &mut HashSet::new()),
        }
    }

    fn vec_storage_ty(&mut self, elem: Scalar, len: u32) -> Word {
        match len {
            1 => self.ty(elem),
            2..=4 => self.vector_ty(elem, len),
            _ => self.array_ty(elem, len),
        }
    }

    /// Whether `v` fits `slot` (same type).
    fn fits(slot: &Slot, v: &Val) -> bool {
        match (slot, v) {
            (Slot::Scalar(s, _), Val::Scalar(t, _)) => s == t,
            (Slot::Tuple(ss), Val::Tuple(vs)) => {
                ss.len() == vs.len() && ss.iter().zip(vs).all(|(s, v)| Self::fits(s, v))
            }
            (
                Slot::Vec { elem, len, .. },
                Val::Vec {
                    elem: e, len: l, ..
                },
            ) => elem == e && len == l,
            (Slot::Token, Val::Token(_)) => true,
            _ => false,
        }
    }

    /// Whether `a` and `b` have the same type.
    fn same_type(a: &Val, b: &Val) -> bool {
        match (a, b) {
            (Val::Scalar(s, _), Val::Scalar(t, _)) => s == t,
            (Val::Tuple(xs), Val::Tuple(ys)) => {
                xs.len() == ys.len() && xs.iter().zip(ys).all(|(x, y)| Self::same_type(x, y))
            }
            (
                Val::Vec { elem, len, .. },
                Val::Vec {
                    elem: e, len: l, ..
                },
            ) => elem == e && len == l,
            (Val::Token(_), Val::Token(_)) => true,
            _ => false,
        }
    }

    /// Stores `v` into `slot`, as a parallel assignment: every array is read before any slot is written, so a
    /// value may come from another slot of the same group (a loop that swaps two vectors).
    fn store_slots(&mut self, slot: &Slot, v: &Val) -> Result<()> {
        let mut stores = Vec::new();
        self.collect_stores(slot, v, &mut stores)?;
        for (ptr, value) in stores {
            self.store(ptr, value)?;
        }
        Ok(())
    }

    fn collect_stores(&mut self, slot: &Slot, v: &Val, out: &mut Vec<(Word, Word)>) -> Result<()> {
        match (slot, v) {
            (Slot::Scalar(_, var), Val::Scalar(_, w)) => out.push((*var, *w)),
            (Slot::Tuple(ss), Val::Tuple(vs)) => {
                for (s, v) in ss.iter().zip(vs) {
                    self.collect_stores(s, v, out)?;
                }
            }
            (Slot::Vec { elem, len, var, .. }, Val::Vec { repr, .. }) => match *repr {
                VecRepr::One(w) | VecRepr::Small(w) => out.push((*var, w)),
                VecRepr::Array(src) if src == *var => {}
                VecRepr::Array(src) => {
                    let t = self.array_ty(*elem, *len);
                    let whole = self.load(t, src)?;
                    out.push((*var, whole));
                }
            },
            _ => {}
        }
        Ok(())
    }

    /// The value held in `slot`; tokens come back as new tokens.
    fn load_slots(&mut self, slot: &Slot) -> Result<Val> {
        Ok(match slot {
            Slot::Scalar(s, var) => {
                let t = self.ty(*s);
                Val::Scalar(*s, self.load(t, *var)?)
            }
            Slot::Tuple(ss) => Val::Tuple(
                ss.iter()
                    .map(|s| self.load_slots(s))
                    .collect::<Result<_>>()?,
            ),
            Slot::Vec {
                elem,
                len,
                var,
                owned,
            } => {
                let repr = match len {
                    1..=4 => {
                        let t = self.vec_storage_ty(*elem, *len);
                        let w = self.load(t, *var)?;
                        if *len == 1 {
                            VecRepr::One(w)
                        } else {
                            VecRepr::Small(w)
                        }
                    }
                    _ => VecRepr::Array(*var),
                };
                Val::Vec {
                    elem: *elem,
                    len: *len,
                    repr,
                    owned: *owned,
                }
            }
            Slot::Token => Val::Token(self.new_token()),
        })
    }

    fn cond(&mut self, e: ExprId, cond: ExprId, then: ExprId, els: ExprId) -> Result<Val> {
        let c = self.scalar_of(cond, Scalar::Bool, "the condition")?;
        let (then_l, else_l, merge) = (self.label(), self.label(), self.label());
        self.b
            .selection_merge(merge, SelectionControl::NONE)
            .map_err(internal)?;
        self.b
            .branch_conditional(c, then_l, else_l, [])
            .map_err(internal)?;
        // The arms are separate paths: what the then arm consumes, the else arm may still use.
        let mark = self.consumed_log.len();

        self.begin(then_l)?;
        self.push_scope();
        let tv = self.expr(then);
        self.pop_scope();
        let tv = tv?;
        self.move_tokens(then, &tv)?;
        let then_consumed = self.consumed_log.split_off(mark);
        for &t in &then_consumed {
            self.tokens[t].consumed = false;
        }
        // The then arm's stores wait until the else arm has shown which variables the result can live in.
        let then_end = self
            .b
            .selected_block()
            .ok_or_else(|| SpirvError::Internal("the then arm ends outside a block".into()))?;
        self.b.select_block(None).map_err(internal)?;

        self.begin(else_l)?;
        self.push_scope();
        let ev = self.expr(els);
        self.pop_scope();
        let ev = ev?;
        self.move_tokens(els, &ev)?;
        // After the `if`, a token is consumed if either arm consumed it.
        for t in then_consumed {
            self.tokens[t].consumed = true;
            self.consumed_log.push(t);
        }
        if !Self::same_type(&tv, &ev) {
            return Err(self.invalid(
                e,
                format!(
                    "the arms have different types: {} and {}",
                    describe(&tv),
                    describe(&ev)
                ),
            ));
        }
        let slot = self.join_slots(&tv, &ev, &mut HashSet::new());
        self.store_slots(&slot, &ev)?;
        self.branch(merge)?;

        self.b.select_block(Some(then_end)).map_err(internal)?;
        self.store_slots(&slot, &tv)?;
        self.branch(merge)?;

        self.begin(merge)?;
        self.load_slots(&slot)
    }

    fn while_(
        &mut self,
        e: ExprId,
        state: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
    ) -> Result<Val> {
        let iv = self.expr(init)?;
        // An array the init owns holds the state itself: the loop starts without a copy.
        let slot = self.alloc_slots(&iv, &mut HashSet::new());
        self.store_slots(&slot, &iv)?;
        self.move_tokens(init, &iv)?;

        let (header, cond_l, body_l, cont, merge) = (
            self.label(),
            self.label(),
            self.label(),
            self.label(),
            self.label(),
        );
        self.branch(header)?;
        self.begin(header)?;
        self.b
            .loop_merge(merge, cont, LoopControl::NONE, [])
            .map_err(internal)?;
        self.branch(cond_l)?;
        self.begin(cond_l)?;
        self.depth += 1;
        let sv = self.load_slots(&slot)?;
        self.bind(e, state, sv)?;
        // The condition's blocks dominate the body, so values of the condition stay cached in the body.
        self.push_scope();
        let result = self.loop_cond_body(e, &slot, (cond, body), (body_l, merge));
        self.pop_scope();
        self.unbind(state);
        self.depth -= 1;
        result?;
        self.branch(cont)?;
        self.begin(cont)?;
        self.branch(header)?;

        self.begin(merge)?;
        self.load_slots(&slot)
    }

    /// Emits the condition and the body of a loop.
    fn loop_cond_body(
        &mut self,
        e: ExprId,
        slot: &Slot,
        (cond, body): (ExprId, ExprId),
        (body_l, merge): (Word, Word),
    ) -> Result<()> {
        let c = self.scalar_of(cond, Scalar::Bool, "the loop condition")?;
        self.b
            .branch_conditional(c, body_l, merge, [])
            .map_err(internal)?;
        self.begin(body_l)?;
        let bv = self.expr(body)?;
        if !Self::fits(slot, &bv) {
            let ty = slot_type(slot);
            return Err(self.invalid(
                e,
                format!("the body yields {} but the state is {ty}", describe(&bv)),
            ));
        }
        self.move_tokens(body, &bv)?;
        self.store_slots(slot, &bv)
    }

    // ----- scalar operations -----

    fn prim(&mut self, e: ExprId, op: PrimOp, a: &[(Scalar, Word)]) -> Result<(Scalar, Word)> {
        use PrimOp as P;
        let s = a[0].0;
        let same = |n: usize| a[..n].iter().all(|x| x.0 == s);
        let types = a
            .iter()
            .map(|x| x.0.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let bad =
            |this: &Self, want: &str| this.invalid(e, format!("operands ({types}) must be {want}"));
        let x = a[0].1;
        let y = a.get(1).map_or(0, |v| v.1);
        let t = self.ty(s);
        let w = match op {
            P::Add | P::Sub | P::Mul | P::Div => {
                if !same(2) || !s.is_numeric() {
                    return Err(bad(self, "two operands of one numeric type"));
                }
                match (op, s) {
                    (P::Add, Scalar::F32) => self.float_op(Op::FAdd, &[x, y])?,
                    (P::Sub, Scalar::F32) => self.float_op(Op::FSub, &[x, y])?,
                    (P::Mul, Scalar::F32) => self.float_op(Op::FMul, &[x, y])?,
                    (P::Div, Scalar::F32) => self.float_op(Op::FDiv, &[x, y])?,
                    (P::Add, _) => self.op(Op::IAdd, t, &[x, y])?,
                    (P::Sub, _) => self.op(Op::ISub, t, &[x, y])?,
                    (P::Mul, _) => self.op(Op::IMul, t, &[x, y])?,
                    _ => {
                        let d = self.safe_divisor(s, x, y)?;
                        let op = if s == Scalar::I32 { Op::SDiv } else { Op::UDiv };
                        self.op(op, t, &[x, d])?
                    }
                }
            }
            P::Rem => {
                if !same(2) || !s.is_int() {
                    return Err(bad(self, "two operands of one integer type"));
                }
                // Dividing by the safe divisor 1 gives remainder 0, as `x % 0` and `i32::MIN % -1` must.
                let d = self.safe_divisor(s, x, y)?;
                let op = if s == Scalar::I32 { Op::SRem } else { Op::UMod };
                self.op(op, t, &[x, d])?
            }
            P::Neg | P::Abs => {
                if !s.is_numeric() {
                    return Err(bad(self, "numeric"));
                }
                match (op, s) {
                    (_, Scalar::F32) => {
                        // Sign-bit operations, exact on NaN too.
                        let (bit_op, mask) = if op == P::Neg {
                            (Op::BitwiseXor, 0x8000_0000)
                        } else {
                            (Op::BitwiseAnd, 0x7fff_ffff)
                        };
                        let u = self.ty(Scalar::U32);
                        let bits = self.bitcast(Scalar::U32, x)?;
                        let m = self.c_u32(mask);
                        let r = self.op(bit_op, u, &[bits, m])?;
                        self.bitcast(Scalar::F32, r)?
                    }
                    (P::Neg, Scalar::I32) => self.op(Op::SNegate, t, &[x])?,
                    // naga has no negation of unsigned integers: `0 - x` wraps the same way.
                    (P::Neg, _) => {
                        let zero = self.c_u32(0);
                        self.op(Op::ISub, t, &[zero, x])?
                    }
                    (_, Scalar::U32) => x,
                    _ => {
                        let zero = self.c_i32(0);
                        let negative = self.bool_op(Op::SLessThan, &[x, zero])?;
                        let neg = self.op(Op::SNegate, t, &[x])?;
                        self.select(s, negative, neg, x)?
                    }
                }
            }
            P::Min | P::Max => {
                if !same(2) || !s.is_numeric() {
                    return Err(bad(self, "two operands of one numeric type"));
                }
                let cmp = if op == P::Min { P::Lt } else { P::Gt };
                let c = self.compare(cmp, s, x, y)?;
                self.select(s, c, x, y)?
            }
            P::Floor | P::Sqrt => {
                if s != Scalar::F32 {
                    return Err(bad(self, "f32"));
                }
                let inst = if op == P::Floor {
                    GLSL_FLOOR
                } else {
                    GLSL_SQRT
                };
                self.glsl(inst, t, &[x])?
            }
            P::Fma => {
                if !same(3) || s != Scalar::F32 {
                    return Err(bad(self, "three f32"));
                }
                self.glsl(GLSL_FMA, t, &[x, y, a[2].1])?
            }
            P::Eq | P::Ne | P::Lt | P::Le | P::Gt | P::Ge => {
                if !same(2) {
                    return Err(bad(self, "two operands of one type"));
                }
                return Ok((Scalar::Bool, self.compare(op, s, x, y)?));
            }
            P::And | P::Or | P::Xor => {
                if !same(2) || s == Scalar::F32 {
                    return Err(bad(self, "two operands of one type among bool, i32, u32"));
                }
                let op = match (op, s) {
                    (P::And, Scalar::Bool) => Op::LogicalAnd,
                    (P::Or, Scalar::Bool) => Op::LogicalOr,
                    (P::Xor, Scalar::Bool) => Op::LogicalNotEqual,
                    (P::And, _) => Op::BitwiseAnd,
                    (P::Or, _) => Op::BitwiseOr,
                    _ => Op::BitwiseXor,
                };
                self.op(op, t, &[x, y])?
            }
            P::Not => match s {
                Scalar::Bool => self.op(Op::LogicalNot, t, &[x])?,
                Scalar::I32 | Scalar::U32 => self.op(Op::Not, t, &[x])?,
                Scalar::F32 => return Err(bad(self, "bool, i32 or u32")),
            },
            P::Shl | P::Shr => {
                if !s.is_int() || a[1].0 != Scalar::U32 {
                    return Err(bad(self, "an integer and a u32 shift amount"));
                }
                let u = self.ty(Scalar::U32);
                let mask = self.c_u32(31);
                let amount = self.op(Op::BitwiseAnd, u, &[y, mask])?;
                let op = match (op, s) {
                    (P::Shl, _) => Op::ShiftLeftLogical,
                    (_, Scalar::I32) => Op::ShiftRightArithmetic,
                    _ => Op::ShiftRightLogical,
                };
                self.op(op, t, &[x, amount])?
            }
            P::Select => {
                let (vt, b) = (a[1].0, a[2].1);
                if s != Scalar::Bool || a[2].0 != vt {
                    return Err(bad(self, "a bool and two values of one type"));
                }
                return Ok((vt, self.select(vt, x, y, b)?));
            }
        };
        Ok((s, w))
    }

    /// The divisor actually used: 1 where `y` is 0 (and, for `i32`, where `x / y` is `i32::MIN / -1`).
    fn safe_divisor(&mut self, s: Scalar, x: Word, y: Word) -> Result<Word> {
        let zero = self.zero(s);
        let one = self.one(s);
        let mut bad = self.bool_op(Op::IEqual, &[y, zero])?;
        if s == Scalar::I32 {
            let min = self.c_i32(i32::MIN);
            let minus_one = self.c_i32(-1);
            let is_min = self.bool_op(Op::IEqual, &[x, min])?;
            let is_m1 = self.bool_op(Op::IEqual, &[y, minus_one])?;
            let overflow = self.bool_op(Op::LogicalAnd, &[is_min, is_m1])?;
            bad = self.bool_op(Op::LogicalOr, &[bad, overflow])?;
        }
        self.select(s, bad, one, y)
    }

    fn compare(&mut self, op: PrimOp, s: Scalar, x: Word, y: Word) -> Result<Word> {
        use PrimOp as P;
        let (x, y, s) = if s == Scalar::Bool && !matches!(op, P::Eq | P::Ne) {
            // false < true: compare as 0 / 1.
            (
                self.cast(Scalar::Bool, Scalar::U32, x)?,
                self.cast(Scalar::Bool, Scalar::U32, y)?,
                Scalar::U32,
            )
        } else {
            (x, y, s)
        };
        let op = match (op, s) {
            (P::Eq, Scalar::Bool) => Op::LogicalEqual,
            (P::Ne, Scalar::Bool) => Op::LogicalNotEqual,
            (P::Eq, Scalar::F32) => Op::FOrdEqual,
            // `ne` is `not(eq)`: true on NaN.
            (P::Ne, Scalar::F32) => Op::FUnordNotEqual,
            (P::Lt, Scalar::F32) => Op::FOrdLessThan,
            (P::Le, Scalar::F32) => Op::FOrdLessThanEqual,
            (P::Gt, Scalar::F32) => Op::FOrdGreaterThan,
            (P::Ge, Scalar::F32) => Op::FOrdGreaterThanEqual,
            (P::Eq, _) => Op::IEqual,
            (P::Ne, _) => Op::INotEqual,
            (P::Lt, Scalar::I32) => Op::SLessThan,
            (P::Le, Scalar::I32) => Op::SLessThanEqual,
            (P::Gt, Scalar::I32) => Op::SGreaterThan,
            (P::Ge, Scalar::I32) => Op::SGreaterThanEqual,
            (P::Lt, _) => Op::ULessThan,
            (P::Le, _) => Op::ULessThanEqual,
            (P::Gt, _) => Op::UGreaterThan,
            _ => Op::UGreaterThanEqual,
        };
        self.bool_op(op, &[x, y])
    }

    /// `cast<to>(x)` with the IR's semantics (saturating float to int, NaN -> 0).
    fn cast(&mut self, from: Scalar, to: Scalar, x: Word) -> Result<Word> {
        use Scalar::*;
        const TWO_31: u32 = 0x4f00_0000; // 2147483648.0
        const MINUS_TWO_31: u32 = 0xcf00_0000; // -2147483648.0
        const TWO_32: u32 = 0x4f80_0000; // 4294967296.0
        let t = self.ty(to);
        Ok(match (from, to) {
            _ if from == to => x,
            (I32, U32) | (U32, I32) => self.bitcast(to, x)?,
            (Bool, _) => {
                let (one, zero) = (self.one(to), self.zero(to));
                self.select(to, x, one, zero)?
            }
            (F32, Bool) => {
                let zero = self.c_f32(0);
                self.bool_op(Op::FUnordNotEqual, &[x, zero])?
            }
            (_, Bool) => {
                let zero = self.zero(from);
                self.bool_op(Op::INotEqual, &[x, zero])?
            }
            (I32, F32) => self.op(Op::ConvertSToF, t, &[x])?,
            (U32, F32) => self.op(Op::ConvertUToF, t, &[x])?,
            (F32, I32) => {
                // Convert only values in range (NaN becomes 0.0); saturate the rest.
                let (lo, hi, zero) = (self.c_f32(MINUS_TWO_31), self.c_f32(TWO_31), self.c_f32(0));
                let ge_lo = self.bool_op(Op::FOrdGreaterThanEqual, &[x, lo])?;
                let lt_hi = self.bool_op(Op::FOrdLessThan, &[x, hi])?;
                let inside = self.bool_op(Op::LogicalAnd, &[ge_lo, lt_hi])?;
                let safe = self.select(F32, inside, x, zero)?;
                let v = self.op(Op::ConvertFToS, t, &[safe])?;
                let below = self.bool_op(Op::FOrdLessThan, &[x, lo])?;
                let above = self.bool_op(Op::FOrdGreaterThanEqual, &[x, hi])?;
                let (min, max) = (self.c_i32(i32::MIN), self.c_i32(i32::MAX));
                let v = self.select(I32, below, min, v)?;
                self.select(I32, above, max, v)?
            }
            (F32, U32) => {
                let (hi, zero) = (self.c_f32(TWO_32), self.c_f32(0));
                let ge_0 = self.bool_op(Op::FOrdGreaterThanEqual, &[x, zero])?;
                let lt_hi = self.bool_op(Op::FOrdLessThan, &[x, hi])?;
                let inside = self.bool_op(Op::LogicalAnd, &[ge_0, lt_hi])?;
                let safe = self.select(F32, inside, x, zero)?;
                let v = self.op(Op::ConvertFToU, t, &[safe])?;
                let above = self.bool_op(Op::FOrdGreaterThanEqual, &[x, hi])?;
                let max = self.c_u32(u32::MAX);
                self.select(U32, above, max, v)?
            }
            _ => unreachable!("every pair of distinct scalars is handled above"),
        })
    }
}

/// `v` reached again (through a variable or the cache): it no longer owns its arrays.
fn disown(v: Val) -> Val {
    match v {
        Val::Vec {
            elem, len, repr, ..
        } => Val::Vec {
            elem,
            len,
            repr,
            owned: false,
        },
        Val::Tuple(parts) => Val::Tuple(parts.into_iter().map(disown).collect()),
        other => other,
    }
}

/// A slot's type, for messages.
fn slot_type(slot: &Slot) -> String {
    match slot {
        Slot::Scalar(s, _) => s.to_string(),
        Slot::Tuple(ss) => format!(
            "({})",
            ss.iter().map(slot_type).collect::<Vec<_>>().join(", ")
        ),
        Slot::Vec { elem, len, .. } => format!("vec<{elem}, {len}>"),
        Slot::Token => "token".into(),
    }
}

fn axis(a: Axis) -> usize {
    match a {
        Axis::X => 0,
        Axis::Y => 1,
    }
}

/// A short description of a value's type, for messages.
fn describe(v: &Val) -> String {
    match v {
        Val::Scalar(s, _) => s.to_string(),
        Val::Tuple(parts) => {
            let inner: Vec<_> = parts.iter().map(describe).collect();
            if parts.len() == 1 {
                format!("({},)", inner[0])
            } else {
                format!("({})", inner.join(", "))
            }
        }
        Val::Vec { elem, len, .. } => format!("vec<{elem}, {len}>"),
        Val::Token(_) => "token".into(),
    }
}
