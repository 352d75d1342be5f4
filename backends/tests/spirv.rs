//! Tests of the SPIR-V backend over every lowering of the examples and of random modules: every module
//! passes `spirv-val --target-env vulkan1.1` (run for real) and naga's spv-in + validator; shape assertions
//! per lowering; in-place updates; errors; disassembly snapshots per example and lowering.

#[allow(dead_code)] // shared with the WGSL and GPU tests, which use the rest
mod in_memory;
mod lowered;

use lalo_backends::spirv::{disassemble, emit, SpirvError, SpirvOptions};
use lalo_backends::structured::BuildError;
use lalo_ir::{
    BoundsPolicy, Expr, ExprId, Grid, Kernel, Literal, Module, Output, PrimOp, Scalar, Type, VarId,
};
use rspirv::dr;
use rspirv::spirv::{Op, StorageClass};
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

// ----- helpers -----

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn parse(src: &str) -> Vec<Kernel> {
    match lalo_ir::text::parse_module(src) {
        Ok(m) => m.kernels,
        Err(e) => panic!("test kernel does not parse: {}", e.render("<test>", src)),
    }
}

fn parse_one(src: &str) -> Kernel {
    parse(src).remove(0)
}

fn options(bounds: BoundsPolicy) -> SpirvOptions {
    SpirvOptions {
        bounds,
        ..SpirvOptions::default()
    }
}

/// Runs the real `spirv-val`; fails the test if it is missing or rejects the module.
fn spirv_val(words: &[u32], what: &str) {
    if let Err(e) = lalo_backends::spirv::spirv_val(words) {
        panic!("{what}: {e}\n{}", disassemble(words));
    }
}

/// Parses the module back with naga's SPIR-V frontend and validates it.
fn naga_check(words: &[u32], what: &str) {
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    let module = naga::front::spv::parse_u8_slice(&bytes, &naga::front::spv::Options::default())
        .unwrap_or_else(|e| {
            panic!(
                "naga's spv-in rejects the module of {what}: {e:?}\n{}",
                disassemble(words)
            )
        });
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .unwrap_or_else(|e| {
        panic!(
            "naga's validator rejects the module of {what}: {e:?}\n{}",
            disassemble(words)
        )
    });
}

/// Emits, validates with both tools, and returns the words.
fn compile_checked(k: &Kernel, bounds: BoundsPolicy, what: &str) -> Vec<u32> {
    let words =
        emit(k, &options(bounds)).unwrap_or_else(|e| panic!("{what}: emission failed: {e}"));
    let what = format!("{what} ({})", bounds.name());
    spirv_val(&words, &what);
    naga_check(&words, &what);
    words
}

fn load(words: &[u32]) -> dr::Module {
    dr::load_words(words).expect("our own output parses")
}

fn count_ops(m: &dr::Module, op: Op) -> usize {
    m.all_inst_iter().filter(|i| i.class.opcode == op).count()
}

fn result_type_op(m: &dr::Module, id: u32) -> Option<&dr::Instruction> {
    m.types_global_values
        .iter()
        .find(|i| i.result_id == Some(id))
}

/// Ids of Function-storage variables whose pointee is an `OpTypeArray`.
fn function_array_vars(m: &dr::Module) -> Vec<u32> {
    m.all_inst_iter()
        .filter(|i| {
            i.class.opcode == Op::Variable
                && i.operands[0] == dr::Operand::StorageClass(StorageClass::Function)
        })
        .filter(|v| {
            let ptr = result_type_op(m, v.result_type.unwrap()).unwrap();
            let pointee = ptr.operands[1].unwrap_id_ref();
            result_type_op(m, pointee).unwrap().class.opcode == Op::TypeArray
        })
        .map(|v| v.result_id.unwrap())
        .collect()
}

/// The variable decorated with `name` (OpName).
fn named(m: &dr::Module, name: &str) -> u32 {
    m.debug_names
        .iter()
        .find(|i| {
            i.class.opcode == Op::Name && i.operands[1] == dr::Operand::LiteralString(name.into())
        })
        .unwrap_or_else(|| panic!("no OpName {name}"))
        .operands[0]
        .unwrap_id_ref()
}

/// Ids of access chains whose base is `base`.
fn chains_on(m: &dr::Module, base: u32) -> Vec<u32> {
    m.all_inst_iter()
        .filter(|i| i.class.opcode == Op::AccessChain && i.operands[0].unwrap_id_ref() == base)
        .map(|i| i.result_id.unwrap())
        .collect()
}

fn loads_from(m: &dr::Module, ptrs: &[u32]) -> usize {
    m.all_inst_iter()
        .filter(|i| i.class.opcode == Op::Load && ptrs.contains(&i.operands[0].unwrap_id_ref()))
        .count()
}

fn stores_to(m: &dr::Module, ptrs: &[u32]) -> usize {
    m.all_inst_iter()
        .filter(|i| i.class.opcode == Op::Store && ptrs.contains(&i.operands[0].unwrap_id_ref()))
        .count()
}

/// Whole-array loads and stores (and `OpCopyMemory`s) in `blocks`: each one copies a vector.
fn whole_array_moves<'a>(m: &dr::Module, blocks: impl IntoIterator<Item = &'a dr::Block>) -> usize {
    let arrays: HashSet<u32> = m
        .types_global_values
        .iter()
        .filter(|i| i.class.opcode == Op::TypeArray)
        .filter_map(|i| i.result_id)
        .collect();
    let types: HashMap<u32, u32> = m
        .all_inst_iter()
        .filter_map(|i| Some((i.result_id?, i.result_type?)))
        .collect();
    blocks
        .into_iter()
        .flat_map(|b| &b.instructions)
        .filter(|i| match i.class.opcode {
            Op::Load => i.result_type.is_some_and(|t| arrays.contains(&t)),
            Op::Store => types
                .get(&i.operands[1].unwrap_id_ref())
                .is_some_and(|t| arrays.contains(t)),
            Op::CopyMemory | Op::CopyMemorySized => true,
            _ => false,
        })
        .count()
}

/// The blocks of the entry point's only loop, from its header to its merge block (exclusive): the
/// emitter lays structured constructs out in order.
fn loop_blocks(m: &dr::Module) -> &[dr::Block] {
    let blocks = &m.functions[0].blocks;
    let (start, merge) = blocks
        .iter()
        .enumerate()
        .find_map(|(i, b)| {
            let lm = b
                .instructions
                .iter()
                .find(|i| i.class.opcode == Op::LoopMerge)?;
            Some((i, lm.operands[0].unwrap_id_ref()))
        })
        .expect("the kernel has a loop");
    assert_eq!(count_ops(m, Op::LoopMerge), 1, "expected exactly one loop");
    let end = blocks
        .iter()
        .position(|b| b.label.as_ref().and_then(|l| l.result_id) == Some(merge))
        .expect("the merge block exists");
    assert!(start < end);
    &blocks[start..end]
}

fn umins(m: &dr::Module) -> usize {
    m.all_inst_iter()
        .filter(|i| {
            i.class.opcode == Op::ExtInst && i.operands[1] == dr::Operand::LiteralExtInstInteger(38)
        })
        .count()
}

/// `examples/stack_dfs.lalo` with a stack of `len` entries instead of 16.
fn stack_dfs_with_len(len: u32) -> Module {
    let src = std::fs::read_to_string(repo_root().join("examples/stack_dfs.lalo")).unwrap();
    assert_eq!(
        src.matches("vec_fill<16>").count(),
        1,
        "the example changed"
    );
    lowered::parse(&src.replace("vec_fill<16>", &format!("vec_fill<{len}>")))
}

fn lower_one(m: &Module, label: &str) -> Kernel {
    lowered::lower(m, &lowered::lowering(label))
        .unwrap_or_else(|e| panic!("{label}: {e:?}"))
        .kernels
        .remove(0)
}

// ----- every lowering of the examples and of random modules is valid -----

#[test]
fn every_example_lowering_and_policy_passes_spirv_val_and_naga() {
    let all = lowered::lowered_examples();
    // 9 kernels in 8 files, 6 lowerings.
    assert_eq!(all.len(), 9 * lowered::LOWERINGS.len());
    let mut jobs = Vec::new();
    for (name, l, k) in &all {
        for bounds in BoundsPolicy::ALL {
            let what = format!("{name} under {} ({})", l.label, bounds.name());
            let words = emit(k, &options(bounds)).unwrap_or_else(|e| panic!("{what}: {e}"));
            jobs.push((what, words));
        }
    }
    validate_all(&jobs);
}

#[test]
fn random_modules_under_every_lowering_pass_spirv_val_and_naga() {
    const SEEDS: u64 = 200;
    let r = lowered::random_lowered(SEEDS, 8);
    // Only global-stack may reject a module (a non-linear one), and most modules are linear.
    let global_stack_tries = 2 * SEEDS as usize;
    assert_eq!(
        r.kernels.len() + r.rejected,
        SEEDS as usize * lowered::LOWERINGS.len()
    );
    assert!(
        r.rejected * 4 <= global_stack_tries,
        "global-stack rejected {} of {global_stack_tries} random modules",
        r.rejected
    );
    let mut jobs = Vec::new();
    let mut broken_promises = 0;
    for (seed, l, k) in &r.kernels {
        let bounds = BoundsPolicy::ALL[(*seed % 3) as usize];
        let what = format!("random seed {seed} under {} ({})", l.label, bounds.name());
        match emit(k, &options(bounds)) {
            Ok(words) => jobs.push((what, words)),
            // A constant index out of range breaks the promise of `unchecked`: refused, never emitted.
            Err(SpirvError::Build(BuildError::ConstIndexOutOfRange { .. }))
                if bounds == BoundsPolicy::Unchecked =>
            {
                broken_promises += 1
            }
            Err(e) => panic!("{what}: {e}"),
        }
    }
    assert!(broken_promises * 10 <= jobs.len(), "{broken_promises}");
    assert!(jobs.len() >= 200 * 5, "{}", jobs.len());
    validate_all(&jobs);
}

/// Runs `spirv-val` and naga on every module, on two threads (the process start dominates).
fn validate_all(jobs: &[(String, Vec<u32>)]) {
    let next = std::sync::atomic::AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                let Some((what, words)) = jobs.get(i) else {
                    break;
                };
                spirv_val(words, what);
                naga_check(words, what);
            });
        }
    });
}

// ----- the shape of each lowering -----

#[test]
fn vector_locals_up_to_four_use_dynamic_extract_and_insert() {
    for len in [2, 4] {
        let k = lower_one(&stack_dfs_with_len(len), "vector-locals");
        let m = load(&compile_checked(&k, BoundsPolicy::Restrict, "stack_dfs"));
        // One read of the stack, two writes of the push (the init's write is at a constant index, but
        // still an insert).
        assert_eq!(count_ops(&m, Op::VectorExtractDynamic), 1, "N = {len}");
        assert_eq!(count_ops(&m, Op::VectorInsertDynamic), 3, "N = {len}");
        assert_eq!(count_ops(&m, Op::TypeArray), 0, "N = {len}");
        assert!(function_array_vars(&m).is_empty(), "N = {len}");
    }
}

#[test]
fn vector_locals_above_four_index_a_function_array() {
    let k = lowered::lowered_example("stack_dfs", "vector-locals");
    let m = load(&compile_checked(&k, BoundsPolicy::Restrict, "stack_dfs"));
    let arrays = function_array_vars(&m);
    assert!(!arrays.is_empty(), "no Function-storage array variable");
    let chains: Vec<u32> = arrays.iter().flat_map(|&v| chains_on(&m, v)).collect();
    // One element read, and the init's write and the two pushes' writes.
    assert_eq!(loads_from(&m, &chains), 1);
    assert_eq!(stores_to(&m, &chains), 3);
    assert_eq!(count_ops(&m, Op::VectorExtractDynamic), 0);
    assert_eq!(count_ops(&m, Op::VectorInsertDynamic), 0);
}

#[test]
fn global_stack_loads_and_stores_the_scratch_buffer() {
    for label in ["global-stack-thread-major", "global-stack-interleaved"] {
        let k = lowered::lowered_example("stack_dfs", label);
        let expect_loads = lowered::count_nodes(&k, |e| matches!(e, Expr::ScratchLoad { .. }));
        let expect_stores = lowered::count_nodes(&k, |e| matches!(e, Expr::ScratchStore { .. }));
        // The fill of 16 entries and the initial push, and the two pushes of the loop.
        assert_eq!((expect_loads, expect_stores), (1, 16 + 1 + 2), "{label}");
        let m = load(&compile_checked(&k, BoundsPolicy::Restrict, label));
        let scratch = named(&m, "scratch");
        let chains = chains_on(&m, scratch);
        assert_eq!(loads_from(&m, &chains), expect_loads, "{label}");
        assert_eq!(stores_to(&m, &chains), expect_stores, "{label}");
        assert_eq!(count_ops(&m, Op::TypeArray), 0, "{label}");
        assert_eq!(count_ops(&m, Op::VectorExtractDynamic), 0, "{label}");
        // Bindings: the uniform block, the input, three outputs, then scratch.
        let binding = m
            .annotations
            .iter()
            .find(|i| {
                i.operands[0] == dr::Operand::IdRef(scratch)
                    && i.operands[1] == dr::Operand::Decoration(rspirv::spirv::Decoration::Binding)
            })
            .map(|i| i.operands[2].clone());
        assert_eq!(binding, Some(dr::Operand::LiteralBit32(5)), "{label}");
    }
}

#[test]
fn expand_tuples_emits_no_arrays_and_no_dynamic_extracts() {
    let mut merges = HashMap::new();
    for variant in ["linear", "binary", "cond-tree"] {
        let label = format!("expand-tuples-{variant}");
        let k = lowered::lowered_example("stack_dfs", &label);
        let m = load(&compile_checked(&k, BoundsPolicy::Restrict, &label));
        assert_eq!(count_ops(&m, Op::TypeArray), 0, "{label}");
        assert_eq!(count_ops(&m, Op::VectorExtractDynamic), 0, "{label}");
        assert_eq!(count_ops(&m, Op::VectorInsertDynamic), 0, "{label}");
        assert!(function_array_vars(&m).is_empty(), "{label}");
        // The only vector type is gl_GlobalInvocationID's uvec3.
        assert_eq!(count_ops(&m, Op::TypeVector), 1, "{label}");
        merges.insert(variant, count_ops(&m, Op::SelectionMerge));
    }
    // The conditional tree branches where the other variants select.
    assert!(merges["cond-tree"] > merges["binary"], "{merges:?}");
    assert!(merges["cond-tree"] > merges["linear"], "{merges:?}");
}

#[test]
fn lowered_scalar_kernels_emit_no_arrays_and_no_dynamic_extracts() {
    // The examples whose kernels hold a vector.
    const WITH_VECS: [&str; 5] = ["stack_dfs", "knn", "median", "histogram", "rpn"];
    for (name, l, k) in lowered::lowered_examples() {
        if WITH_VECS.contains(&name.as_str()) {
            continue;
        }
        let m = load(&emit(&k, &SpirvOptions::default()).unwrap());
        assert_eq!(count_ops(&m, Op::TypeArray), 0, "{name} {}", l.label);
        assert_eq!(count_ops(&m, Op::VectorExtractDynamic), 0, "{name}");
        assert!(function_array_vars(&m).is_empty(), "{name}");
    }
}

#[test]
fn control_flow_is_structured() {
    let k = lowered::lowered_example("stack_dfs", "vector-locals");
    let m = load(&compile_checked(&k, BoundsPolicy::Restrict, "stack_dfs"));
    assert_eq!(count_ops(&m, Op::LoopMerge), 1);
    // The grid guard and the `if` of the loop body.
    assert_eq!(count_ops(&m, Op::SelectionMerge), 2);
    assert_eq!(count_ops(&m, Op::Phi), 0);
}

// ----- in place -----

#[test]
fn the_loop_carried_stack_is_updated_in_place() {
    let k = lowered::lowered_example("stack_dfs", "vector-locals");
    for bounds in BoundsPolicy::ALL {
        let m = load(&compile_checked(&k, bounds, "stack_dfs"));
        // No copy per iteration: the pushes write the state's variable, which also holds the `if`'s result.
        assert_eq!(
            whole_array_moves(&m, loop_blocks(&m)),
            0,
            "{}",
            bounds.name()
        );
        // In all, one whole-array store: the fill, whose variable then holds the loop state.
        assert_eq!(whole_array_moves(&m, &m.functions[0].blocks), 1);
        assert_eq!(function_array_vars(&m).len(), 1, "{}", bounds.name());
    }
}

#[test]
fn a_stack_read_after_its_push_is_copied() {
    // The body reads the old stack after pushing: the write must not clobber it.
    let src = std::fs::read_to_string(repo_root().join("examples/stack_dfs.lalo")).unwrap();
    let old = "(add(sp, 2u), pushed, sum, visited, max(s.4, add(sp, 2u)))";
    assert_eq!(src.matches(old).count(), 1, "the example changed");
    let src = src.replace(
        old,
        "(add(sp, 2u), pushed, add(sum, vec_index(s.1, sp)), visited, max(s.4, add(sp, 2u)))",
    );
    let k = lower_one(&lowered::parse(&src), "vector-locals");
    let m = load(&compile_checked(
        &k,
        BoundsPolicy::Restrict,
        "stack_dfs_copy",
    ));
    // The first push copies the stack (a load and a store), and the if's result is a copy of one arm.
    assert!(whole_array_moves(&m, loop_blocks(&m)) >= 2);
}

// ----- hand-written vector-locals kernels -----

/// vector-locals with N <= 4: a `vec<f32, 3>` and a `vec<bool, 2>` indexed and written dynamically.
const SMALL_VECS: &str = "
kernel small dims(1) grid(64) {
  input data: [f32; 64];
  output out: f32;
  output flag: u32;
  let x = global_id.x;
  let v = vec_write(vec_fill<3>(0.0), rem(x, 5u), data[x]);
  let b = vec_write(vec_fill<2>(false), and(x, 3u), gt(data[x], 0.5));
  (add(vec_index(v, rem(add(x, 1u), 5u)), vec_index(v, 2u)), select(vec_index(b, shr(x, 1u)), 1u, 0u))
}";

/// vector-locals with N > 4: a stack of 8 in a loop, and a `vec<u32, 1>`.
const BIG_VEC: &str = "
kernel big dims(2) grid(16, 16) {
  param n: u32;
  output out: u32;
  let one = vec_write(vec_fill<1>(7u), global_id.y, global_id.x);
  let r = while s = (0u, vec_fill<8>(vec_index(one, 0u))) { lt(s.0, $n) } do {
    (add(s.0, 1u), vec_write(s.1, s.0, add(vec_index(s.1, sub(s.0, 1u)), s.0)))
  };
  vec_index(r.1, and(global_id.x, 7u))
}";

#[test]
fn hand_written_vectors_pass_spirv_val_and_naga() {
    for src in [SMALL_VECS, BIG_VEC] {
        for bounds in BoundsPolicy::ALL {
            compile_checked(&parse_one(src), bounds, "hand-written");
        }
    }
}

#[test]
fn small_vectors_clamp_only_dynamic_indices() {
    let m = load(&compile_checked(
        &parse_one(SMALL_VECS),
        BoundsPolicy::Restrict,
        "small",
    ));
    assert!(count_ops(&m, Op::VectorExtractDynamic) >= 3);
    assert!(count_ops(&m, Op::VectorInsertDynamic) >= 2);
    assert_eq!(count_ops(&m, Op::TypeArray), 0);
    // The constant index 2 of a vec of 3 needs no clamp, the other 4 vec accesses do, and so do the two
    // input reads (`data[x]` is written twice, two nodes).
    assert_eq!(umins(&m), 6);
}

#[test]
fn vec_of_one_is_a_scalar() {
    let m = load(&compile_checked(
        &parse_one(BIG_VEC),
        BoundsPolicy::Restrict,
        "big",
    ));
    assert_eq!(
        count_ops(&m, Op::TypeVector),
        1,
        "only the uvec3 of gl_GlobalInvocationID"
    );
    // The loop writes its state in place.
    assert_eq!(whole_array_moves(&m, loop_blocks(&m)), 0);
}

#[test]
fn numerics_follow_the_ir() {
    let src = "
kernel num dims(1) grid(64) {
  input a: [f32];
  input n: [i32];
  output o1: f32;
  output o2: i32;
  output o3: u32;
  output o4: u32;
  let x = a[global_id.x];
  let i = n[global_id.x];
  (add(max(x, neg(x)), abs(mul(x, x))),
   add(div(i, n[1u]), cast<i32>(x)),
   add(shl(cast<u32>(x), global_id.x), rem(global_id.x, cast<u32>(i))),
   select(ne(x, x), 1u, 0u))
}";
    let m = load(&compile_checked(
        &parse_one(src),
        BoundsPolicy::Restrict,
        "num",
    ));
    let ext: Vec<u32> = m
        .all_inst_iter()
        .filter(|i| i.class.opcode == Op::ExtInst)
        .map(|i| match i.operands[1] {
            dr::Operand::LiteralExtInstInteger(n) => n,
            _ => unreachable!(),
        })
        .collect();
    // Only UMin (38) for the buffer-read clamps: no FMin/FMax/FAbs/FClamp.
    assert!(ext.iter().all(|&n| n == 38), "{ext:?}");
    assert_eq!(count_ops(&m, Op::FNegate), 0);
    // `ne` on floats is `not(eq)`, true on NaN.
    assert_eq!(count_ops(&m, Op::FUnordNotEqual), 0);
    assert_eq!(count_ops(&m, Op::FOrdEqual), 1);
    assert!(count_ops(&m, Op::LogicalNot) >= 1);
    assert!(
        count_ops(&m, Op::FOrdGreaterThan) >= 1,
        "max is compare + select"
    );
    // fadd and fmul are NoContraction.
    let nocontract = m
        .annotations
        .iter()
        .filter(|i| {
            i.operands.get(1)
                == Some(&dr::Operand::Decoration(
                    rspirv::spirv::Decoration::NoContraction,
                ))
        })
        .count();
    assert_eq!(
        nocontract,
        count_ops(&m, Op::FAdd) + count_ops(&m, Op::FMul)
    );
    // Division and remainder run on a guarded divisor; the shift amount is masked.
    assert_eq!(count_ops(&m, Op::SDiv), 1);
    assert_eq!(count_ops(&m, Op::UMod), 1);
    assert!(count_ops(&m, Op::Select) >= 8);
    assert!(count_ops(&m, Op::ConvertFToS) == 1 && count_ops(&m, Op::ConvertFToU) == 1);
}

#[test]
fn read_zero_skip_write_selects_and_unchecked_does_not_clamp() {
    let k = parse_one(BIG_VEC);
    let umin = |m: &dr::Module| {
        m.all_inst_iter()
            .filter(|i| {
                i.class.opcode == Op::ExtInst
                    && i.operands[1] == dr::Operand::LiteralExtInstInteger(38)
            })
            .count()
    };
    let restrict = load(&compile_checked(&k, BoundsPolicy::Restrict, "big"));
    let rzsw = load(&compile_checked(&k, BoundsPolicy::ReadZeroSkipWrite, "big"));
    let unchecked = load(&compile_checked(&k, BoundsPolicy::Unchecked, "big"));
    // Three dynamic accesses of the vec of 8, clamped under restrict and read-zero-skip-write.
    assert_eq!(umin(&restrict), 3);
    assert_eq!(umin(&rzsw), 3);
    assert_eq!(umin(&unchecked), 0);
    assert!(count_ops(&rzsw, Op::Select) > count_ops(&restrict, Op::Select));
}

// ----- errors -----

#[test]
fn ill_typed_kernels_give_the_verifiers_errors_with_spans() {
    let src = "kernel bad dims(1) {\n  output o: u32;\n  add(1u, 2.0)\n}";
    let e = emit(&parse_one(src), &SpirvOptions::default()).unwrap_err();
    let SpirvError::Build(BuildError::Verify { errors }) = &e else {
        panic!("expected the verifier's error, got {e:?}");
    };
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!((errors[0].span.line, errors[0].span.col), (3, 3));
    assert!(e.to_string().starts_with("3:3: in kernel `bad`"), "{e}");
    assert_eq!(e.to_string(), errors[0].to_string());

    // The body's type against the outputs, and a count of further errors.
    let src = "kernel bad dims(1) {\n  output o: u32;\n  let x = add(1u, 2.0);\n  let y = sub(true, 1i);\n  1.5\n}";
    let e = emit(&parse_one(src), &SpirvOptions::default()).unwrap_err();
    let SpirvError::Build(BuildError::Verify { errors }) = &e else {
        panic!("expected the verifier's error, got {e:?}");
    };
    assert!(errors.len() >= 2, "{errors:?}");
    assert!(e.to_string().starts_with("3:11:"), "{e}");
    assert!(
        e.to_string().ends_with(&format!(
            "(and {} more error{})",
            errors.len() - 1,
            if errors.len() == 2 { "" } else { "s" }
        )),
        "{e}"
    );

    // What the verifier lets through at stage `Lowered` but the emitter cannot compile names itself.
    let src = "kernel bad dims(1) {\n  output o: u32;\n  scratch_load<u32>(token_start, 0u)\n}";
    let e = unsupported(src, "scratch_load");
    assert!(e.to_string().starts_with("3:3: scratch_load:"), "{e}");
}

/// The emitter's error for the one kernel in `src`, which must be that it cannot compile `what`.
fn unsupported(src: &str, what: &str) -> SpirvError {
    let e = emit(&parse_one(src), &SpirvOptions::default()).unwrap_err();
    assert!(
        matches!(&e, SpirvError::Build(BuildError::Unsupported { what: w, .. }) if *w == what),
        "{e:?}"
    );
    e
}

#[test]
fn a_loop_must_not_consume_a_token_made_outside_it() {
    let src = lowered::TOKEN_FROM_OUTSIDE_LOOP;
    let e = unsupported(src, "scratch_store");
    assert!(e.to_string().starts_with("7:13:"), "{e}");
    assert!(e.to_string().contains("outside the enclosing loop"), "{e}");
    // The same chain carried by the loop's state is fine.
    let carried = lowered::token_carried_by_loop();
    compile_checked(&parse_one(&carried), BoundsPolicy::Restrict, "carried");
}

#[test]
fn a_load_through_an_overtaken_token_is_rejected() {
    let src = "
kernel stale dims(1) {
  scratch: [u32; 2];
  output o: u32;
  let t0 = token_start;
  let t1 = scratch_store(t0, 0u, 1u);
  add(scratch_load<u32>(t0, 0u), scratch_load<u32>(t1, 0u))
}";
    let e = unsupported(src, "scratch_load");
    assert!(e.to_string().starts_with("7:7: scratch_load:"), "{e}");
}

#[test]
fn deep_kernels_do_not_overflow_the_stack() {
    let mut k = Kernel::new("deep", Grid::default());
    k.outputs.push(Output {
        name: "o".into(),
        elem: Scalar::U32,
    });
    let mut e = k.add(Expr::GlobalId(lalo_ir::Axis::X));
    for i in 0..100_000u32 {
        let c = k.add(Expr::Const(Literal::U32(i)));
        e = k.add(Expr::Prim {
            op: PrimOp::Add,
            args: vec![e, c],
        });
    }
    k.body = e;
    let words = emit(&k, &SpirvOptions::default()).unwrap();
    // Plus the grid offsets of x and y (a 1D kernel's output index is x itself).
    assert_eq!(count_ops(&load(&words), Op::IAdd), 100_000 + 2);
}

// ----- random kernels -----

/// A small generator of well-typed kernels: scalars of all types, lets, tuples, ifs, loops, casts, reads and
/// vectors of lengths 1..=8 of every scalar type (vector-locals form).
struct Gen {
    state: u64,
    k: Kernel,
    scope: Vec<(VarId, Type)>,
}

impl Gen {
    fn next(&mut self) -> u64 {
        // xorshift64*
        self.state ^= self.state >> 12;
        self.state ^= self.state << 25;
        self.state ^= self.state >> 27;
        self.state.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    fn add(&mut self, e: Expr) -> ExprId {
        self.k.add(e)
    }

    fn scalar_ty(&mut self) -> Scalar {
        Scalar::ALL[self.below(4) as usize]
    }

    fn literal(&mut self, s: Scalar) -> ExprId {
        let specials = [0, 1, 0x8000_0000, 0x7f80_0000, 0x7fc0_0000, 0xffff_ffff];
        let bits = if self.below(2) == 0 {
            specials[self.below(6) as usize]
        } else {
            self.next() as u32
        };
        let lit = match s {
            Scalar::Bool => Literal::Bool(bits & 1 == 1),
            Scalar::I32 => Literal::I32(bits as i32),
            Scalar::U32 => Literal::U32(bits),
            Scalar::F32 => Literal::F32(bits),
        };
        self.add(Expr::Const(lit))
    }

    fn var_of(&mut self, t: &Type) -> Option<ExprId> {
        let vars: Vec<VarId> = self
            .scope
            .iter()
            .filter(|(_, vt)| vt == t)
            .map(|(v, _)| *v)
            .collect();
        if vars.is_empty() {
            return None;
        }
        let v = vars[self.below(vars.len() as u64) as usize];
        Some(self.add(Expr::Var(v)))
    }

    fn leaf(&mut self, s: Scalar) -> ExprId {
        if let Some(v) = (self.below(2) == 0)
            .then(|| self.var_of(&Type::Scalar(s)))
            .flatten()
        {
            return v;
        }
        match (s, self.below(4)) {
            (Scalar::U32, 0) => self.add(Expr::GlobalId(lalo_ir::Axis::X)),
            (Scalar::U32, 1) => self.add(Expr::GridSize(lalo_ir::Axis::Y)),
            (_, 2) => {
                let i = self.k.params.iter().position(|p| p.ty == s).unwrap() as u32;
                self.add(Expr::Param(i))
            }
            (Scalar::I32 | Scalar::U32 | Scalar::F32, 3) => {
                let b = self.k.inputs.iter().position(|p| p.elem == s).unwrap() as u32;
                let index = self.leaf(Scalar::U32);
                self.add(Expr::Load { buffer: b, index })
            }
            _ => self.literal(s),
        }
    }

    fn prim(&mut self, op: PrimOp, args: Vec<ExprId>) -> ExprId {
        self.add(Expr::Prim { op, args })
    }

    fn bind<R>(&mut self, t: Type, f: impl FnOnce(&mut Gen, VarId) -> R) -> R {
        let v = self.k.add_var(format!("v{}", self.k.vars.len()));
        self.scope.push((v, t));
        let r = f(self, v);
        self.scope.pop();
        r
    }

    fn scalar(&mut self, s: Scalar, d: u32) -> ExprId {
        if d == 0 {
            return self.leaf(s);
        }
        use PrimOp as P;
        match self.below(12) {
            0 | 1 => {
                let ops: &[PrimOp] = match s {
                    Scalar::Bool => &[P::And, P::Or, P::Xor],
                    Scalar::F32 => &[P::Add, P::Sub, P::Mul, P::Div, P::Min, P::Max],
                    _ => &[
                        P::Add,
                        P::Sub,
                        P::Mul,
                        P::Div,
                        P::Rem,
                        P::Min,
                        P::Max,
                        P::And,
                        P::Or,
                        P::Xor,
                    ],
                };
                let op = ops[self.below(ops.len() as u64) as usize];
                let (a, b) = (self.scalar(s, d - 1), self.scalar(s, d - 1));
                self.prim(op, vec![a, b])
            }
            2 => {
                let ops: &[PrimOp] = match s {
                    Scalar::Bool => &[P::Not],
                    Scalar::F32 => &[P::Neg, P::Abs, P::Floor, P::Sqrt, P::Fma],
                    _ => &[P::Neg, P::Abs, P::Not, P::Shl, P::Shr],
                };
                let op = ops[self.below(ops.len() as u64) as usize];
                let a = self.scalar(s, d - 1);
                let args = match op {
                    P::Shl | P::Shr => vec![a, self.scalar(Scalar::U32, d - 1)],
                    P::Fma => vec![a, self.scalar(s, d - 1), self.scalar(s, d - 1)],
                    _ => vec![a],
                };
                self.prim(op, args)
            }
            3 if s == Scalar::Bool => {
                let ops = [P::Eq, P::Ne, P::Lt, P::Le, P::Gt, P::Ge];
                let op = ops[self.below(6) as usize];
                let t = self.scalar_ty();
                let (a, b) = (self.scalar(t, d - 1), self.scalar(t, d - 1));
                self.prim(op, vec![a, b])
            }
            3 | 4 => {
                let from = self.scalar_ty();
                let arg = self.scalar(from, d - 1);
                if s != Scalar::Bool && from != Scalar::Bool && self.below(2) == 0 {
                    self.add(Expr::Bitcast { to: s, arg })
                } else {
                    self.add(Expr::Cast { to: s, arg })
                }
            }
            5 => {
                let c = self.scalar(Scalar::Bool, d - 1);
                let (a, b) = (self.scalar(s, d - 1), self.scalar(s, d - 1));
                if self.below(2) == 0 {
                    self.prim(P::Select, vec![c, a, b])
                } else {
                    self.add(Expr::Cond {
                        cond: c,
                        then: a,
                        els: b,
                    })
                }
            }
            6 => {
                // let of a scalar, a vec or a tuple
                let (value, t) = match self.below(3) {
                    0 => {
                        let t = self.scalar_ty();
                        (self.scalar(t, d - 1), Type::Scalar(t))
                    }
                    1 => {
                        let (elem, len) = (self.scalar_ty(), 1 + self.below(8) as u32);
                        (self.vec(elem, len, d - 1), Type::Vec { elem, len })
                    }
                    _ => {
                        let t = self.scalar_ty();
                        let (a, b) = (self.scalar(t, d - 1), self.scalar(s, d - 1));
                        (
                            self.add(Expr::Tuple(vec![a, b])),
                            Type::Tuple(vec![Type::Scalar(t), Type::Scalar(s)]),
                        )
                    }
                };
                self.bind(t, |g, var| {
                    let body = g.scalar(s, d - 1);
                    g.add(Expr::Let { var, value, body })
                })
            }
            7 | 8 => {
                let len = 1 + self.below(8) as u32;
                let v = self.vec(s, len, d - 1);
                let index = self.scalar(Scalar::U32, d - 1);
                self.add(Expr::VecIndex { vec: v, index })
            }
            9 => {
                // A counted loop over (counter, value, vec).
                let len = 1 + self.below(8) as u32;
                let init_n = self.literal(Scalar::U32);
                let init_x = self.scalar(s, d - 1);
                let init_v = self.vec(s, len, d - 1);
                let init = self.add(Expr::Tuple(vec![init_n, init_x, init_v]));
                let t = Type::Tuple(vec![Type::U32, Type::Scalar(s), Type::Vec { elem: s, len }]);
                let w = self.bind(t, |g, state| {
                    let sv = g.add(Expr::Var(state));
                    let n = g.add(Expr::Proj {
                        tuple: sv,
                        index: 0,
                    });
                    let limit = g.add(Expr::Const(Literal::U32(3)));
                    let and = g.add(Expr::Const(Literal::U32(3)));
                    let masked = g.prim(P::And, vec![n, and]);
                    let cond = g.prim(P::Lt, vec![masked, limit]);
                    let one = g.add(Expr::Const(Literal::U32(1)));
                    let n1 = g.prim(P::Add, vec![n, one]);
                    let x = g.scalar(s, d - 1);
                    let vec = g.add(Expr::Proj {
                        tuple: sv,
                        index: 2,
                    });
                    let v1 = g.add(Expr::VecWrite {
                        vec,
                        index: n,
                        value: x,
                    });
                    let body = g.add(Expr::Tuple(vec![n1, x, v1]));
                    g.add(Expr::While {
                        state,
                        init,
                        cond,
                        body,
                    })
                });
                let index = self.below(3) as u32;
                if index == 2 {
                    let i = self.scalar(Scalar::U32, 0);
                    let v = self.add(Expr::Proj { tuple: w, index: 2 });
                    self.add(Expr::VecIndex { vec: v, index: i })
                } else if index == 1 {
                    self.add(Expr::Proj { tuple: w, index: 1 })
                } else {
                    let n = self.add(Expr::Proj { tuple: w, index: 0 });
                    self.add(Expr::Cast { to: s, arg: n })
                }
            }
            _ => self.leaf(s),
        }
    }

    fn vec(&mut self, elem: Scalar, len: u32, d: u32) -> ExprId {
        let t = Type::Vec { elem, len };
        if let Some(v) = (self.below(2) == 0).then(|| self.var_of(&t)).flatten() {
            return v;
        }
        if d == 0 {
            let value = self.leaf(elem);
            return self.add(Expr::VecFill { len, value });
        }
        match self.below(3) {
            0 => {
                let value = self.scalar(elem, d - 1);
                self.add(Expr::VecFill { len, value })
            }
            1 => {
                let v = self.vec(elem, len, d - 1);
                let index = self.scalar(Scalar::U32, d - 1);
                let value = self.scalar(elem, d - 1);
                self.add(Expr::VecWrite {
                    vec: v,
                    index,
                    value,
                })
            }
            _ => {
                let cond = self.scalar(Scalar::Bool, d - 1);
                let (then, els) = (self.vec(elem, len, d - 1), self.vec(elem, len, d - 1));
                self.add(Expr::Cond { cond, then, els })
            }
        }
    }

    fn kernel(seed: u64) -> Kernel {
        let mut k = Kernel::new(
            format!("random{seed}"),
            Grid {
                dims: 1 + (seed % 2) as u8,
                default: None,
            },
        );
        for s in Scalar::ALL {
            k.params.push(lalo_ir::Param {
                name: format!("p_{s}"),
                ty: s,
            });
            if s != Scalar::Bool {
                k.inputs.push(lalo_ir::Input {
                    name: format!("in_{s}"),
                    elem: s,
                    default_len: None,
                    min_len: 0,
                });
                k.outputs.push(Output {
                    name: format!("out_{s}"),
                    elem: s,
                });
            }
        }
        let mut g = Gen {
            state: seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1,
            k,
            scope: Vec::new(),
        };
        let outs: Vec<ExprId> = [Scalar::I32, Scalar::U32, Scalar::F32]
            .into_iter()
            .map(|s| g.scalar(s, 4))
            .collect();
        g.k.body = g.add(Expr::Tuple(outs));
        g.k
    }
}

#[test]
fn random_vector_kernels_pass_spirv_val_and_naga() {
    let jobs: Vec<(String, Vec<u32>)> = (0..120u64)
        .map(|seed| {
            let k = Gen::kernel(seed);
            let bounds = BoundsPolicy::ALL[(seed % 3) as usize];
            let what = format!("random vector kernel {seed} ({})", bounds.name());
            let words = emit(&k, &options(bounds)).unwrap_or_else(|e| panic!("{what}: {e}"));
            (what, words)
        })
        .collect();
    validate_all(&jobs);
}

// ----- snapshots -----

/// The disassembly of every example kernel under every lowering, as `spirv__KERNEL__LOWERING`.
#[test]
fn disassembly_snapshots() {
    for (name, l, k) in lowered::lowered_examples() {
        let words = emit(&k, &SpirvOptions::default()).unwrap();
        insta::assert_snapshot!(format!("{name}__{}", l.label), disassemble(&words));
    }
}

#[test]
fn variables_bound_again_inside_their_own_scope_compile_and_validate() {
    // The verifier accepts a variable bound at sibling binders and again inside its own scope.
    for k in [in_memory::rebound(), in_memory::shadowed()] {
        assert!(in_memory::rebound_vars(&k) >= 1, "{}", k.name);
        for bounds in BoundsPolicy::ALL {
            compile_checked(&k, bounds, &k.name);
        }
    }
}

#[test]
fn spirv_val_rejects_a_module_that_is_only_a_header() {
    // Magic, version 1.3, generator, id bound 1, schema: no capability, no entry point.
    let header = [0x0723_0203, 0x0001_0300, 0, 1, 0];
    match lalo_backends::spirv::spirv_val(&header) {
        Err(lalo_backends::spirv::SpirvValError::Rejected(report)) => {
            assert!(!report.trim().is_empty(), "a rejection says why")
        }
        other => panic!("expected a rejection, got {other:?}"),
    }
}
