//! Tests of the SIMT model: outputs equal to the interpreter's (examples under every lowering, random
//! kernels), deterministic counters, and counters derived by hand on tiny kernels.
//!
//! Hand counts use the structured form's entry, which every kernel shares: two uniform loads (0), per axis
//! the invocation id (1), the dispatch offset (0) and an add (1), two compares and an or (3), and the `if`
//! that returns lanes outside the grid (1): 8 instructions. A buffer read `a[i]` is the length (0), `len - 1`
//! (1), the clamp (1), the load (1), `i < len` (1) and a select (1): 5. Each output write is 1.

mod examples;

use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_backends::simt::model::{self, occupancy, STUDY_SM};
use lalo_backends::simt::{self, Counters, Registers, SimtOptions};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::text::parse_module;
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};

const ENTRY: u64 = 8;
const READ: u64 = 5;

fn kernel(src: &str) -> Kernel {
    let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
    m.kernels.into_iter().next().unwrap()
}

fn simt_run(k: &Kernel, inputs: &Inputs, opts: &SimtOptions) -> simt::SimtRun {
    simt::run_kernel(k, inputs, opts).unwrap_or_else(|e| panic!("{}: {e}", k.name))
}

fn counters(src: &str, buffers: Vec<BufferData>, grid: u32) -> Counters {
    let k = kernel(src);
    let inputs = Inputs {
        grid: (grid, 1),
        params: vec![],
        buffers,
    };
    let run = simt_run(&k, &inputs, &SimtOptions::default());
    let want = run_kernel(&k, &inputs, &InterpOptions::default()).unwrap();
    assert_eq!(run.outputs, want, "{}", k.name);
    run.counters
}

fn iota(n: u32) -> BufferData {
    BufferData::from_u32(&(0..n).collect::<Vec<_>>())
}

/// Two full warps read 64 consecutive u32: 4 sectors of 32 bytes per warp, 1 sector per 8 lanes.
#[test]
fn a_coalesced_read_moves_one_sector_per_eight_lanes() {
    let c = counters(
        "kernel k dims(1) { input a: [u32]; output o: u32; a[global_id.x] }",
        vec![iota(64)],
        64,
    );
    assert_eq!(c.warps, 2);
    assert_eq!(c.invocations, 64);
    assert_eq!(c.sectors.inputs, vec![8]);
    // The output is written as coalesced as the read.
    assert_eq!(c.sectors.outputs, 8);
    assert_eq!(c.memory_instructions, 2 * 2);
    assert_eq!(c.instructions, 2 * (ENTRY + READ + 1));
    assert_eq!(c.efficiency(), 1.0);
}

/// Lanes 8 words apart each touch their own sector; 2 words apart, four lanes share one.
#[test]
fn a_strided_read_moves_a_sector_per_lane_group() {
    for (stride, per_warp) in [(8u32, 32u64), (2, 8), (1, 4), (0, 1)] {
        let src = format!(
            "kernel k dims(1) {{ input a: [u32]; output o: u32; a[mul(global_id.x, {stride}u)] }}"
        );
        let c = counters(&src, vec![iota(64 * 8)], 64);
        assert_eq!(c.sectors.inputs, vec![2 * per_warp], "stride {stride}");
        // The multiply is one more instruction.
        assert_eq!(
            c.instructions,
            2 * (ENTRY + 1 + READ + 1),
            "stride {stride}"
        );
    }
}

/// Even lanes take one arm and odd lanes the other: each arm is issued once, for 16 of 32 lanes.
#[test]
fn a_divergent_if_runs_each_arm_at_half_efficiency() {
    let arms = |cond: &str| {
        format!(
            "kernel k dims(1) {{ output o: u32; let x = global_id.x; \
             if {cond} {{ add(x, 7u) }} else {{ mul(x, 3u) }} }}"
        )
    };
    // Outside the arms: the entry, `and`, `eq`, the `if` and the output (results move through a local,
    // which costs nothing).
    let outside = ENTRY + 2 + 1 + 1;
    let divergent = counters(&arms("eq(and(x, 1u), 0u)"), vec![], 64);
    assert_eq!(divergent.instructions, 2 * (outside + 2));
    let arm_lanes = divergent.lane_instructions - 2 * outside * 32;
    // Two arms a warp, 16 lanes each: 50% efficiency inside the `if`.
    assert_eq!(arm_lanes, 2 * 2 * 16);
    assert_eq!(arm_lanes as f64 / (2.0 * 2.0 * 32.0), 0.5);
    assert!(
        (divergent.efficiency() - (outside * 32 + 32) as f64 / ((outside + 2) * 32) as f64).abs()
            < 1e-12
    );

    // A condition true for every lane runs one arm at full width.
    let uniform = counters(&arms("lt(x, 1000u)"), vec![], 64);
    // No `and`, one arm.
    assert_eq!(uniform.instructions, 2 * (outside - 1 + 1));
    assert_eq!(uniform.efficiency(), 1.0);
}

/// Lane `x` loops `x` times: the warp runs the header until its last lane leaves, with fewer lanes each
/// time, and reconverges after the loop.
#[test]
fn a_loop_where_lanes_leave_early_loses_efficiency() {
    let c = counters(
        "kernel k dims(1) { output o: u32; let x = global_id.x; \
         while s = 0u { lt(s, x) } do { add(s, 1u) } }",
        vec![],
        64,
    );
    // Per header evaluation: `lt` and the loop's branch; per body: `add`.
    let (mut instructions, mut lanes) = (0u64, 0u64);
    for warp in 0..2u64 {
        let xs: Vec<u64> = (warp * 32..warp * 32 + 32).collect();
        let last = *xs.iter().max().unwrap();
        for t in 0..=last {
            let in_header = xs.iter().filter(|&&x| t <= x).count() as u64;
            instructions += 2;
            lanes += 2 * in_header;
            let in_body = xs.iter().filter(|&&x| t < x).count() as u64;
            if in_body > 0 {
                instructions += 1;
                lanes += in_body;
            }
        }
        // The entry and the output, all lanes.
        instructions += ENTRY + 1;
        lanes += (ENTRY + 1) * 32;
    }
    assert_eq!(c.instructions, instructions);
    assert_eq!(c.lane_instructions, lanes);
    // Warp 0 (x = 0..31): 32 header evaluations, 31 bodies; warp 1 (x = 32..63): 64 and 63.
    assert_eq!(
        c.instructions,
        (32 * 2 + 31) + (64 * 2 + 63) + 2 * (ENTRY + 1)
    );
    assert!(c.efficiency() < 0.8, "{}", c.efficiency());
}

/// Each invocation gets its own warp's efficiency: lane `x` loops `x` times, counted by hand per warp.
#[test]
fn each_invocation_gets_its_warps_efficiency() {
    let k = kernel(
        "kernel k dims(1) { output o: u32; let x = global_id.x; \
         while s = 0u { lt(s, x) } do { add(s, 1u) } }",
    );
    let inputs = Inputs {
        grid: (80, 1),
        params: vec![],
        buffers: vec![],
    };
    let run = simt_run(&k, &inputs, &SimtOptions::default());
    assert_eq!(run.warp_efficiency.len(), 80);
    // Warps of 32 lanes; the third holds x = 64..79 and 16 lanes past the grid, which take the entry's
    // `return`, one more instruction.
    for warp in 0..3u64 {
        let xs: Vec<u64> = (warp * 32..(warp * 32 + 32).min(80)).collect();
        let last = *xs.iter().max().unwrap();
        let n = xs.len() as u64;
        // The entry (all 32 lanes), the return (the lanes past the grid, if any) and the output.
        let past = 32 - n;
        let (mut instructions, mut lanes) =
            (ENTRY + u64::from(past > 0) + 1, ENTRY * 32 + past + n);
        for t in 0..=last {
            instructions += 2;
            lanes += 2 * xs.iter().filter(|&&x| t <= x).count() as u64;
            let in_body = xs.iter().filter(|&&x| t < x).count() as u64;
            if in_body > 0 {
                instructions += 1;
                lanes += in_body;
            }
        }
        let want = lanes as f64 / (instructions * 32) as f64;
        for &x in &xs {
            let got = f64::from(run.warp_efficiency[x as usize]);
            assert!((got - want).abs() < 1e-6, "x = {x}: {got}, by hand {want}");
        }
    }
    // Warp 1's lanes loop together 32 times before the first leaves: better than warp 0's.
    assert!(run.warp_efficiency[40] > run.warp_efficiency[0]);
}

/// A grid that ends inside a warp leaves lanes idle from the start.
#[test]
fn lanes_past_the_grid_return_at_the_entry() {
    let c = counters(
        "kernel k dims(1) { input a: [u32]; output o: u32; a[global_id.x] }",
        vec![iota(64)],
        40,
    );
    assert_eq!(c.warps, 2);
    assert_eq!(c.invocations, 40);
    // Warp 1: 8 lanes in the grid, 24 that return (the `return` is one more instruction).
    assert_eq!(c.instructions, (ENTRY + READ + 1) + (ENTRY + 1 + READ + 1));
    assert_eq!(c.sectors.inputs, vec![4 + 1]);
}

/// A dynamically indexed array of more than 4 elements lives in local memory, interleaved per lane: lanes
/// at one index coalesce, lanes at different indices do not.
#[test]
fn local_arrays_indexed_dynamically_live_in_interleaved_local_memory() {
    let src = |index: &str| {
        format!(
            "kernel k dims(1) {{ output o: u32; let x = global_id.x; \
             let v = vec_write(vec_fill<8>(0u), and(x, 7u), x); vec_index(v, {index}) }}"
        )
    };
    let same = counters(&src("0u"), vec![], 64);
    // Element i of lane l is word 32i + l of the warp's slice, sector 4i + l/8. The fill: 8 stores of 4
    // sectors a warp; the write at x & 7: each lane its own sector, 32; the read at index 0: 4.
    assert_eq!(same.sectors.local_store, 2 * (8 * 4 + 32));
    assert_eq!(same.sectors.local_load, 2 * 4);
    let spread = counters(&src("and(x, 7u)"), vec![], 64);
    assert_eq!(spread.sectors.local_load, 2 * 32);

    // Constant indices only: the array stays in registers and moves nothing.
    let regs = counters(
        "kernel k dims(1) { output o: u32; let v = vec_write(vec_fill<8>(0u), 3u, global_id.x); \
         vec_index(v, 3u) }",
        vec![],
        64,
    );
    assert_eq!(regs.sectors.local(), 0);
}

/// A thread-major scratch slab puts each lane `N` words from the next; interleaved words coalesce.
#[test]
fn global_stack_scratch_is_measured_at_its_layout() {
    let src = "kernel k dims(1) { output o: u32; let x = global_id.x; \
               let v = vec_write(vec_fill<8>(0u), and(x, 7u), x); vec_index(v, and(x, 7u)) }";
    let m = parse_module(src).unwrap();
    let lowered = |a: Approach| {
        let (m, _) = run_pipeline(
            &a.pipeline(BoundsPolicy::Restrict),
            m.clone(),
            &RunOptions::default(),
            &mut |_| {},
        )
        .unwrap();
        m.kernels.into_iter().next().unwrap()
    };
    let inputs = Inputs {
        grid: (64, 1),
        params: vec![],
        buffers: vec![],
    };
    let mut per_access = Vec::new();
    for a in Approach::ALL {
        let Approach::GlobalStack(layout) = a else {
            continue;
        };
        let k = lowered(a);
        let run = simt_run(&k, &inputs, &SimtOptions::default());
        assert_eq!(
            run.outputs,
            run_kernel(&k, &inputs, &InterpOptions::default()).unwrap()
        );
        let c = &run.counters;
        let accesses = (c.memory_instructions - 2) as f64; // less the output writes
        per_access.push((layout, c.sectors.scratch() as f64 / accesses));
    }
    // Per warp: 8 fill stores, the indexed store and the indexed load. Thread-major: lanes 8 words apart,
    // 32 sectors every access. Interleaved (word 64j + x): 4 sectors a fill store, and 32 for each indexed
    // access (j = x & 7 sends every lane to its own sector): 96 over 10.
    let (tm, il) = (per_access[0].1, per_access[1].1);
    assert_eq!(tm, 32.0, "{per_access:?}");
    assert_eq!(il, 9.6, "{per_access:?}");
}

#[test]
fn registers_are_the_most_words_live_at_once() {
    let k = kernel(
        "kernel k dims(1) { output o: u32; let x = global_id.x; \
         let a = add(x, 1u); let b = add(x, 2u); let c = add(x, 3u); add(add(a, b), c) }",
    );
    let f = lalo_backends::structured::build(&k, BoundsPolicy::Restrict).unwrap();
    let r = simt::registers(&f);
    // x, a, b, c live together, plus the output index (x itself, the same value).
    assert_eq!(r.live_words, 4);
    assert_eq!(r.local_arrays, 0);
    // The stack of stack_dfs is in local memory under vector-locals: 16 words that cost no register.
    let src = include_str!("../../examples/stack_dfs.lalo");
    let m = parse_module(src).unwrap();
    let (m, _) = run_pipeline(
        &Approach::VectorLocals.pipeline(BoundsPolicy::Restrict),
        m,
        &RunOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    let f = lalo_backends::structured::build(&m.kernels[0], BoundsPolicy::Restrict).unwrap();
    let r = simt::registers(&f);
    assert_eq!((r.local_arrays, r.local_words), (1, 16));
    assert!(r.live_words < 16, "{r:?}");
}

#[test]
fn occupancy_follows_the_register_file_and_the_thread_limit() {
    let at = |live_words| {
        occupancy(
            &Registers {
                live_words,
                ..Registers::default()
            },
            &STUDY_SM,
        )
    };
    // 32 registers: 65,536 / (32 x 64) = 32 workgroups = 64 warps, the thread limit.
    assert_eq!(
        (at(32).regs_per_thread, at(32).warps, at(32).fraction),
        (32, 64, 1.0)
    );
    // 33 rounds up to 40: 65,536 / (40 x 64) = 25 workgroups = 50 warps.
    assert_eq!((at(33).regs_per_thread, at(33).warps), (40, 50));
    // 128: 8 workgroups, 16 warps = 25%.
    assert_eq!((at(128).warps, at(128).fraction), (16, 0.25));
    assert!(at(300).spills && at(300).regs_per_thread == 256);
}

#[test]
fn the_model_is_a_roofline_of_issue_and_memory() {
    let mut c = Counters {
        warp_width: 32,
        warps: 1_000_000,
        instructions: 4_000_000_000,
        memory_instructions: 1,
        ..Counters::default()
    };
    let regs = Registers {
        live_words: 32,
        ..Registers::default()
    };
    let p = model::profile("h100_sxm").unwrap();
    let e = model::estimate(&c, &regs, p);
    // 4e9 instructions / (132 SMs x 4 x 1.98 GHz) = 3.826 ms, all warps resident.
    assert!((e.issue_ms - 4e9 / (132.0 * 4.0 * 1.98e9) * 1e3).abs() < 1e-9);
    assert_eq!(e.ms, e.issue_ms);
    c.sectors.inputs = vec![1_000_000_000];
    c.memory_instructions = 1_000_000_000 / 32;
    let e = model::estimate(&c, &regs, p);
    // 32 GB at 3.35 TB/s, latency hidden: 64 warps x 32 sectors x 32 B in flight per SM.
    assert!((e.memory_ms - 32e9 / 3350e9 * 1e3).abs() < 1e-9);
    assert_eq!(e.ms, e.memory_ms);
    assert!(model::PROFILES.iter().any(|p| p.key == "rtx3070_laptop"));
}

/// The traced run of a 1D kernel over `groups` workgroups of 64, replayed through the RTX 3070 Laptop's
/// caches (40 SMs).
fn replayed(src: &str, buffers: Vec<BufferData>, groups: u32) -> simt::cache::HierarchyCounts {
    let k = kernel(src);
    let inputs = Inputs {
        grid: (64 * groups, 1),
        params: vec![],
        buffers,
    };
    let run = simt_run(&k, &inputs, &SimtOptions::default());
    let p = model::profile("rtx3070_laptop").unwrap();
    run.traces
        .as_ref()
        .unwrap()
        .replay(&p.hierarchy(32))
        .unwrap()
}

/// Every lane of 100 workgroups (200 warps, dealt round robin to 40 SMs) reads `a[0]`: each SM's L1
/// misses its sector once and serves the other warps; the L2 misses it once. Each warp's output write (32
/// lanes x 4 B = 4 sectors) goes through to the L2, which has never seen it, and to DRAM at the end.
#[test]
fn a_sector_all_warps_read_misses_once_per_sm_and_once_in_the_l2() {
    let c = replayed(
        "kernel k dims(1) { input a: [u32]; output o: u32; a[0u] }",
        vec![iota(8)],
        100,
    );
    assert_eq!((c.l1.hits, c.l1.misses), (160, 40));
    assert_eq!((c.l2.hits, c.l2.misses), (39, 1 + 800));
    assert_eq!((c.dram_read, c.dram_write), (1, 800));
}

/// Each lane reads its own word: every line is new, so every sector misses the L1 and the L2 and is read
/// from DRAM once (4 per warp), whatever the SM.
#[test]
fn a_stream_misses_every_level_once() {
    let c = replayed(
        "kernel k dims(1) { input a: [u32]; output o: u32; a[global_id.x] }",
        vec![iota(64 * 100)],
        100,
    );
    assert_eq!((c.l1.hits, c.l1.misses), (0, 800));
    assert_eq!((c.l2.hits, c.l2.misses), (0, 1600));
    assert_eq!((c.dram_read, c.dram_write), (800, 800));
}

/// A local array indexed dynamically, written then read by the same warp: the reads hit the L1 (local
/// memory is write-back there) and only the final write-back reaches the L2.
#[test]
fn local_memory_written_and_read_back_stays_in_the_l1() {
    let src = "kernel k dims(1) { input a: [u32]; output o: u32; let x = global_id.x; \
               let v = vec_write(vec_fill<8>(0u), and(x, 7u), x); vec_index(v, and(a[x], 7u)) }";
    let k = kernel(src);
    let inputs = Inputs {
        grid: (64, 1),
        params: vec![],
        buffers: vec![iota(64)],
    };
    let run = simt_run(&k, &inputs, &SimtOptions::default());
    let want = run_kernel(&k, &inputs, &InterpOptions::default()).unwrap();
    assert_eq!(run.outputs, want);
    let local = run.counters.sectors.local();
    assert!(
        local > 0,
        "the array must be in local memory: {:?}",
        run.counters.sectors
    );
    let p = model::profile("rtx3070_laptop").unwrap();
    let c = run
        .traces
        .as_ref()
        .unwrap()
        .replay(&p.hierarchy(32))
        .unwrap();
    // Loads of `a` (4 sectors a warp) miss; local stores fill and reads hit, so the L1 misses are the
    // input's plus each local sector's first store.
    let input = run.counters.sectors.inputs[0];
    assert_eq!(c.l1.hits + c.l1.misses, input + local);
    assert_eq!(c.dram_read, input, "nothing local is read from DRAM");
}

/// The traces, and so every level's counts, are the same whatever the worker threads.
#[test]
fn cache_counts_are_deterministic_across_threads() {
    let m = examples::example_module("stack_dfs");
    for a in Approach::ALL {
        let m = lower(&m, a);
        let k = &m.kernels[0];
        let inputs = random_inputs(k, 7, (640, 1));
        let run = |threads| {
            let o = SimtOptions {
                threads,
                ..SimtOptions::default()
            };
            let r = simt_run(k, &inputs, &o);
            r.cached()
                .into_iter()
                .map(Result::unwrap)
                .collect::<Vec<_>>()
        };
        assert_eq!(run(1), run(4), "{a}");
    }
}

fn lower(m: &Module, a: Approach) -> Module {
    run_pipeline(
        &a.pipeline(BoundsPolicy::Restrict),
        m.clone(),
        &RunOptions::default(),
        &mut |_| {},
    )
    .unwrap_or_else(|e| panic!("{a}: {e}"))
    .0
}

/// Every example, as written and under every lowering: the interpreter's outputs, and the same counters
/// whatever the threads and on a second run.
#[test]
fn every_example_and_lowering_matches_the_interpreter() {
    for (name, m) in examples::example_modules() {
        let mut modules = vec![("as written".to_string(), m.clone())];
        modules.extend(Approach::ALL.iter().map(|a| (a.to_string(), lower(&m, *a))));
        for (what, m) in modules {
            for k in &m.kernels {
                let inputs = random_inputs(k, 3, k.grid.default.unwrap_or((64, 1)));
                let want = run_kernel(k, &inputs, &InterpOptions::default()).unwrap();
                let one = simt_run(
                    k,
                    &inputs,
                    &SimtOptions {
                        threads: 1,
                        ..SimtOptions::default()
                    },
                );
                let many = simt_run(
                    k,
                    &inputs,
                    &SimtOptions {
                        threads: 2,
                        ..SimtOptions::default()
                    },
                );
                let name = format!("{name} `{}` {what}", k.name);
                assert_eq!(one.outputs, want, "{name}");
                assert_eq!(many, one, "{name}");
                assert!(one.counters.instructions > 0, "{name}");
                // Another warp width changes the counters, not the outputs.
                let narrow = simt_run(
                    k,
                    &inputs,
                    &SimtOptions {
                        warp_width: 8,
                        ..SimtOptions::default()
                    },
                );
                assert_eq!(narrow.outputs, want, "{name} at width 8");
            }
        }
    }
}

#[test]
fn random_kernels_match_the_interpreter() {
    let cfg = RandomConfig {
        kernels: 1,
        ..RandomConfig::default()
    };
    let mut ran = 0;
    for seed in 0..150u64 {
        let k = random_kernel(seed, &cfg);
        let m = Module { kernels: vec![k] };
        let a = Approach::ALL[seed as usize % Approach::ALL.len()];
        let Ok((m, _)) = run_pipeline(
            &a.pipeline(BoundsPolicy::Restrict),
            m,
            &RunOptions::default(),
            &mut |_| {},
        ) else {
            continue;
        };
        let k = &m.kernels[0];
        let inputs = random_inputs(k, seed, k.grid.default.unwrap_or((37, 1)));
        let Ok(want) = run_kernel(k, &inputs, &InterpOptions::default()) else {
            continue;
        };
        let got = simt_run(k, &inputs, &SimtOptions::default());
        assert_eq!(got.outputs, want, "seed {seed} {a}");
        ran += 1;
    }
    assert!(ran >= 60, "only {ran} random kernels ran");
}

#[test]
fn fuel_and_bad_widths_are_errors() {
    let k = kernel("kernel k dims(1) { output o: u32; while s = 0u { true } do { add(s, 1u) } }");
    let inputs = Inputs {
        grid: (4, 1),
        params: vec![],
        buffers: vec![],
    };
    let refused = |opts: SimtOptions| simt::run_kernel(&k, &inputs, &opts).unwrap_err();
    let e = refused(SimtOptions {
        fuel: 100,
        ..SimtOptions::default()
    });
    assert!(e.to_string().contains("loop fuel (100 iterations)"), "{e}");
    let e = refused(SimtOptions {
        warp_width: 65,
        ..SimtOptions::default()
    });
    assert!(e.to_string().contains("1 to 64 lanes"), "{e}");
}

/// With ptxas installed (`scripts/setup-ptxas`), each profile is modelled with ptxas's registers of lalo's PTX
/// for its architecture, and its occupancy follows them; the estimate stays beside them.
#[test]
fn profiles_are_modelled_with_the_registers_ptxas_gives_lalos_ptx() {
    let src = include_str!("../../examples/knn.lalo");
    let m = lower(&parse_module(src).unwrap(), Approach::VectorLocals);
    let k = &m.kernels[0];
    let inputs = random_inputs(k, 3, (64, 1));
    let estimate = simt_run(k, &inputs, &SimtOptions::default());
    let calibrated = simt_run(
        k,
        &inputs,
        &SimtOptions {
            registers: simt::RegistersFrom::Ptxas,
            ..SimtOptions::default()
        },
    );
    assert_eq!(calibrated.outputs, estimate.outputs);
    assert_eq!(calibrated.counters, estimate.counters);
    assert_eq!(calibrated.profiles.len(), model::PROFILES.len());
    for (p, r) in model::PROFILES.iter().zip(&calibrated.profiles) {
        let text = lalo_backends::ptx::emit(
            k,
            &lalo_backends::ptx::PtxOptions {
                sm: p.sm_arch,
                ..Default::default()
            },
        )
        .unwrap();
        let ptxas = lalo_backends::ptx::ptxas(&text, p.sm_arch).unwrap();
        assert_eq!(
            (r.profile, r.source, r.registers, r.note.as_deref()),
            (p.key, simt::RegistersFrom::Ptxas, ptxas.registers, None)
        );
        assert_eq!(r.estimate, estimate.registers.live_words);
    }
    for ((p, r, e), (_, er, ee)) in calibrated.modelled().into_iter().zip(estimate.modelled()) {
        assert_eq!(er.source, simt::RegistersFrom::Estimate);
        assert_eq!(er.registers, estimate.registers.live_words);
        assert_eq!(e.occupancy, model::occupancy_of(r.registers, &p.sm));
        assert_eq!(ee.occupancy, model::occupancy_of(er.registers, &p.sm));
    }
    // knn's estimate (its stack costs no register in local memory) is well under what ptxas allocates.
    assert!(calibrated.profiles[0].registers > calibrated.profiles[0].estimate);
}

/// The model counts each statement's warp executions; ptxas's SASS per statement (`.loc` line info and
/// `nvdisasm -g`), weighted by them, is what NVIDIA's code would issue on the same run.
#[test]
fn statements_are_counted_and_weigh_ptxas_sass() {
    // One workgroup of two warps; lane x loops `x mod 4` times: in each warp the loop's condition is
    // evaluated 4 times.
    let k = kernel(
        "kernel k dims(1) { output o: u32; let x = global_id.x; \
         while s = 0u { lt(s, rem(x, 4u)) } do { add(s, 1u) } }",
    );
    let inputs = Inputs {
        grid: (64, 1),
        params: vec![],
        buffers: vec![],
    };
    let f = lalo_backends::structured::build(&k, BoundsPolicy::Restrict).unwrap();
    let ids = lalo_backends::structured::StatementIds::of(&f);
    let run = simt_run(
        &k,
        &inputs,
        &SimtOptions {
            registers: simt::RegistersFrom::Ptxas,
            ..SimtOptions::default()
        },
    );
    let c = &run.counters;
    assert_eq!(c.statements.len(), ids.len());
    // Every top-level statement runs once per warp; the loop's condition 4 times per warp.
    assert_eq!(c.warps, 2);
    let mut whiles = 0;
    for s in &f.body {
        let n = c.statements[ids.id(s) as usize];
        match s {
            lalo_backends::structured::Stmt::While { .. } => {
                whiles += 1;
                assert_eq!(n, 2 * 4);
            }
            _ => assert_eq!(n, 2),
        }
    }
    assert_eq!(whiles, 1);
    // Weighting: line 0 once per warp, line L by statement L - 1.
    let mut by_line = std::collections::BTreeMap::new();
    let stats = |instructions, local_loads| lalo_backends::ptx::SassStats {
        instructions,
        local_loads,
        ..Default::default()
    };
    by_line.insert(0, stats(5, 0));
    let loop_line = 1 + f
        .body
        .iter()
        .find(|s| matches!(s, lalo_backends::structured::Stmt::While { .. }))
        .map(|s| ids.id(s))
        .unwrap();
    by_line.insert(loop_line, stats(3, 1));
    let w = simt::calibrate::weigh(&by_line, c);
    assert_eq!((w.instructions, w.local), (5 * 2 + 3 * 8, 8));
    // With ptxas: every profile has its SASS weighted, at least one instruction per statement executed.
    for r in &run.profiles {
        let sass = r.sass.expect("ptxas and nvdisasm are installed");
        assert!(sass.instructions >= c.statements.iter().filter(|&&n| n > 0).count() as u64);
        assert_eq!(sass.local, 0);
    }
}

/// Line info changes nothing ptxas decides.
#[test]
fn line_info_leaves_ptxas_decisions_as_they_are() {
    for (name, src) in [
        ("knn", include_str!("../../examples/knn.lalo")),
        ("median", include_str!("../../examples/median.lalo")),
    ] {
        for a in Approach::ALL {
            let m = lower(&parse_module(src).unwrap(), a);
            let k = &m.kernels[0];
            let report = |line_info| {
                let o = lalo_backends::ptx::PtxOptions {
                    line_info,
                    ..Default::default()
                };
                let text = lalo_backends::ptx::emit(k, &o).unwrap();
                assert_eq!(lalo_backends::ptx::has_line_info(&text), line_info);
                lalo_backends::ptx::report(&text, 86, None).unwrap()
            };
            let (plain, lines) = (report(false), report(true));
            assert_eq!(plain.ptxas, lines.ptxas, "{name} {a}");
            assert_eq!(
                plain.sass.instructions, lines.sass.instructions,
                "{name} {a}"
            );
        }
    }
}

/// A read proven in range by `min_len` (`lalo_ir::range`) loses its bounds check in the structured form,
/// and reads what the interpreter reads; a buffer shorter than `min_len` is refused before any lane runs.
#[test]
fn a_read_proven_in_range_drops_its_check_and_keeps_its_value() {
    let src = "kernel k dims(1) { input a: [u32] min_len 4; output o: u32; \
               let c = min(global_id.x, sub(div(len(a), 4u), 1u)); a[add(mul(c, 4u), 3u)] }";
    let k = kernel(src);
    let f = lalo_backends::structured::build(&k, BoundsPolicy::Restrict).unwrap();
    let text = format!("{f}");
    assert!(text.contains("in range"), "{text}");
    // 10 elements: rows 0 and 1 (the 2 left over are past the last row); lanes past row 1 read row 1.
    let inputs = Inputs {
        grid: (5, 1),
        params: vec![],
        buffers: vec![iota(10)],
    };
    let run = simt_run(&k, &inputs, &SimtOptions::default());
    let want = run_kernel(&k, &inputs, &InterpOptions::default()).unwrap();
    assert_eq!(run.outputs, want);
    assert_eq!(want[0].words, [3, 7, 7, 7, 7]);
    let short = Inputs {
        buffers: vec![iota(3)],
        ..inputs
    };
    let e = simt::run_kernel(&k, &short, &SimtOptions::default()).unwrap_err();
    let says = e.to_string();
    assert!(
        says.contains("input `a` has 3 elements") && says.contains("at least 4"),
        "{says}"
    );
    let e = run_kernel(&k, &short, &InterpOptions::default()).unwrap_err();
    assert!(e.to_string().contains("input `a` has 3 elements"), "{e}");
}
