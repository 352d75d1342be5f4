//! The binding layout shared by the SPIR-V and WGSL backends and the runtime.
//!
//! Everything is in descriptor set / bind group 0:
//!
//! | binding | what | SPIR-V | WGSL |
//! |---|---|---|---|
//! | 0 | the uniform block: grid width, grid height, grid offset x, grid offset y, scratch base (u32 each), then the kernel's parameters in declaration order, one 4-byte word each (`bool` as u32 0/1) | `Uniform` `Block` struct | `var<uniform> params: Params` |
//! | 1 .. 1+I | the input buffers, in declaration order | `StorageBuffer` `Block` struct with a `NonWritable` runtime array | `var<storage, read> NAME: array<T>` |
//! | 1+I .. 1+I+O | the output buffers, in declaration order | `StorageBuffer` `Block` struct with a runtime array | `var<storage, read_write> NAME: array<T>` |
//! | 1+I+O | the scratch buffer of global-stack, if the kernel has one (u32 words) | as outputs | `var<storage, read_write> scratch: array<u32>` |
//!
//! The grid offset lets the runtime split a large grid into several dispatches: the invocation's coordinate is
//! `offset + gl_GlobalInvocationID`, and invocations outside the grid return at once.
//!
//! The scratch base lets those dispatches share one scratch buffer smaller than the whole grid's: lowered code
//! computes absolute scratch offsets (over the whole grid), and generated code accesses element
//! `offset - scratch_base` (wrapping, like all u32 arithmetic) of the scratch binding. A single dispatch has
//! `scratch_base = 0`; see [`crate::gpu`] for how thread-major kernels are tiled.

use lalo_ir::{Kernel, Scalar};

/// What a binding holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    /// The uniform block of grid size, grid offset, scratch base and parameters.
    Params,
    /// A read-only input buffer (index into the kernel's inputs).
    Input(u32),
    /// An output buffer (index into the kernel's outputs).
    Output(u32),
    /// The global-stack scratch buffer.
    Scratch,
}

/// One binding of group 0.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Binding {
    /// The binding number.
    pub binding: u32,
    /// What it holds.
    pub kind: BindingKind,
    /// The name used in generated code.
    pub name: String,
    /// Element type (u32 for the uniform block's words and for scratch).
    pub elem: Scalar,
}

/// How a kernel becomes a shader, for every shader printer (WGSL and SPIR-V take the same options).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShaderOptions {
    /// What an out-of-range `vec_index` / `vec_write` does.
    pub bounds: lalo_ir::BoundsPolicy,
    /// The workgroup size; [`ShaderOptions::AUTO_WORKGROUP`] (the default) picks one per kernel.
    pub workgroup: (u32, u32, u32),
}

impl ShaderOptions {
    /// The `workgroup` value that means "(8, 8, 1) for a 2D kernel, (64, 1, 1) for a 1D kernel".
    pub const AUTO_WORKGROUP: (u32, u32, u32) = (0, 0, 0);

    /// The workgroup size used for `k`: the one given, or the default for its dimensionality.
    pub fn workgroup_for(&self, k: &lalo_ir::Kernel) -> (u32, u32, u32) {
        workgroup_for(self.workgroup, k.grid.dims)
    }
}

impl Default for ShaderOptions {
    fn default() -> Self {
        ShaderOptions {
            bounds: lalo_ir::BoundsPolicy::Restrict,
            workgroup: Self::AUTO_WORKGROUP,
        }
    }
}

/// The workgroup size asked for, or, for `(0, 0, 0)`, the default for a kernel of `dims` dimensions:
/// 8x8 for a 2D grid, 64 for a 1D one (both within every limit the backends check).
pub fn workgroup_for(asked: (u32, u32, u32), dims: u8) -> (u32, u32, u32) {
    match (asked, dims) {
        ((0, 0, 0), 2) => (8, 8, 1),
        ((0, 0, 0), _) => (64, 1, 1),
        (given, _) => given,
    }
}

/// Number of u32 words in the uniform block before the kernel's parameters.
pub const PARAMS_HEADER_WORDS: u32 = 5;

/// The header word that holds the scratch base, in elements of the scratch buffer.
pub const SCRATCH_BASE_WORD: u32 = 4;

/// The bindings of a kernel, in binding order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BindingLayout {
    /// All bindings, binding numbers 0, 1, 2, ... in order.
    pub bindings: Vec<Binding>,
    /// Size in bytes of the uniform block (a multiple of 16).
    pub params_bytes: u32,
}

impl BindingLayout {
    /// The layout of `k`.
    pub fn of(k: &Kernel) -> BindingLayout {
        let mut bindings = vec![Binding {
            binding: 0,
            kind: BindingKind::Params,
            name: "params".into(),
            elem: Scalar::U32,
        }];
        let mut push = |kind, name: &str, elem| {
            let binding = bindings.len() as u32;
            bindings.push(Binding {
                binding,
                kind,
                name: name.to_string(),
                elem,
            });
        };
        for (i, b) in k.inputs.iter().enumerate() {
            push(BindingKind::Input(i as u32), &b.name, b.elem);
        }
        for (i, b) in k.outputs.iter().enumerate() {
            push(BindingKind::Output(i as u32), &b.name, b.elem);
        }
        // Workgroup-stack's scratch is workgroup memory, declared by the shader, not bound.
        if k.scratch
            .is_some_and(|s| s.layout != lalo_ir::ScratchLayout::Workgroup)
        {
            push(BindingKind::Scratch, "scratch", Scalar::U32);
        }
        let words = PARAMS_HEADER_WORDS + k.params.len() as u32;
        BindingLayout {
            bindings,
            params_bytes: words.div_ceil(4) * 16,
        }
    }
}
