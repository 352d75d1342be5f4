//! `lalo bench ptx` on the traversal kernel: each row's statistics are ptxas's and nvdisasm's, and the CSV
//! holds them (ptxas and nvdisasm from `scripts/setup-ptxas`).

use lalo_backends::ptx::ArrayStorage;
use lalo_bench::compile_time::{parse_lowerings, KernelSource};
use lalo_bench::ptx::{local_arrays, sweep, table, Producer, PtxKernel, PtxSweep, COLUMNS};

#[test]
fn the_sweep_reports_what_ptxas_decided_per_lowering_and_n() {
    let cfg = PtxSweep {
        kernels: vec![PtxKernel::Source(KernelSource::Raytrace)],
        lowerings: parse_lowerings("expand-tuples/linear,vector-locals").unwrap(),
        stacks: vec![4, 64],
        producers: vec![Producer::Lalo(ArrayStorage::Local)],
        sms: vec![86],
        maxrregcounts: vec![None],
    };
    let rows = sweep(&cfg, &|_| {}).unwrap();
    assert_eq!(rows.len(), 2 * 2);
    let node = PtxSweep {
        kernels: vec![PtxKernel::NodeRecord],
        lowerings: parse_lowerings("vector-locals").unwrap(),
        stacks: vec![5, 10],
        ..cfg.clone()
    };
    let mut rows = rows;
    rows.extend(sweep(&node, &|_| {}).unwrap());
    let t = table(&rows);
    assert_eq!(t.header, COLUMNS);
    let cell = |kernel: &str, approach: &str, n: &str, column: &str| -> u32 {
        let row = t
            .rows
            .iter()
            .find(|r| {
                t.get(r, "kernel") == kernel
                    && t.get(r, "approach") == approach
                    && t.get(r, "stack") == n
            })
            .unwrap_or_else(|| panic!("no row {kernel} {approach} {n}"));
        assert_eq!(t.get(row, "status"), "ok", "{row:?}");
        t.get(row, column)
            .parse()
            .unwrap_or_else(|_| panic!("{column} of {row:?}"))
    };
    // lalo gives vector-locals a .local array above 4 elements; ptxas keeps it there: 4 bytes per entry.
    assert_eq!(cell("raytrace", "vector-locals", "4", "ptx_local_words"), 0);
    assert_eq!(
        cell("raytrace", "vector-locals", "64", "ptx_local_words"),
        64
    );
    assert_eq!(
        cell("raytrace", "vector-locals", "64", "stack_frame_bytes"),
        256
    );
    assert!(cell("raytrace", "vector-locals", "64", "sass_local_stores") > 0);
    // Expanded into scalars, a 64-entry stack costs registers instead, and occupancy with them.
    let regs = |n| cell("raytrace", "expand-tuples", n, "registers");
    assert!(
        regs("64") > regs("4") + 40,
        "{} -> {}",
        regs("4"),
        regs("64")
    );
    assert_eq!(
        cell("raytrace", "expand-tuples", "64", "sass_local_loads"),
        0
    );
    assert!(
        cell("raytrace", "expand-tuples", "64", "occupancy_warps")
            < cell("raytrace", "vector-locals", "64", "occupancy_warps")
    );
    // The node-record kernel has no vec: it is labelled as the pile it is, whatever lowering ran.
    assert!(t
        .rows
        .iter()
        .filter(|r| t.get(r, "kernel") == "raytrace-node")
        .all(|r| t.get(r, "approach") == "acc-bvh-pile"));
    let pile = |n| cell("raytrace-node", "acc-bvh-pile", n, "registers");
    assert!(
        pile("10") > pile("5") + 30 && pile("5") > regs("4"),
        "{} -> {}",
        pile("5"),
        pile("10")
    );
}

#[test]
fn each_producer_decides_where_the_stack_lives() {
    let cfg = PtxSweep {
        kernels: vec![PtxKernel::Source(KernelSource::Raytrace)],
        lowerings: parse_lowerings("vector-locals").unwrap(),
        stacks: vec![64],
        producers: Producer::all(
            &["lalo", "llvm"],
            &[ArrayStorage::Local, ArrayStorage::Registers],
        )
        .unwrap(),
        sms: vec![86],
        maxrregcounts: vec![None],
    };
    assert_eq!(cfg.producers.len(), 3);
    let rows = sweep(&cfg, &|_| {}).unwrap();
    assert_eq!(rows.len(), cfg.rows());
    let t = table(&rows);
    let cell = |storage_by: &str, column: &str| -> u32 {
        let row = t
            .rows
            .iter()
            .find(|r| t.get(r, "storage_by") == storage_by)
            .unwrap_or_else(|| panic!("no row stored by {storage_by}"));
        assert_eq!(t.get(row, "status"), "ok", "{row:?}");
        t.get(row, column).parse().unwrap()
    };
    // lalo's decision: a .local array of 64 words, read and written with LDL/STL.
    assert_eq!(cell("lalo", "ptx_local_words"), 64);
    assert!(cell("lalo", "sass_local_loads") > 0);
    // Every element in a register: no local memory at all, and many more registers.
    assert_eq!(cell("registers", "ptx_local_words"), 0);
    assert_eq!(cell("registers", "stack_frame_bytes"), 0);
    assert!(cell("registers", "registers") > cell("lalo", "registers") + 40);
    // LLVM's vector goes to a local depot of at least the vector's size.
    assert!(cell("llvm", "ptx_local_words") >= 64);
    assert!(cell("llvm", "stack_frame_bytes") >= 256);
    assert_eq!(
        t.rows
            .iter()
            .map(|r| t.get(r, "producer"))
            .collect::<Vec<_>>(),
        ["lalo", "lalo", "llvm"]
    );
    // The storage figures have one line per decider; the per-lowering figures keep lalo's decision only.
    let dir = tempfile::tempdir().unwrap();
    t.write(&dir.path().join("ptx.csv")).unwrap();
    let written = lalo_bench::plot::plot_all(dir.path(), dir.path(), 1.0).unwrap();
    assert!(written
        .iter()
        .any(|p| p.ends_with("ptx_storage_memory_sm86.svg")));
    let storage =
        lalo_bench::plot::storage_series(&t, 86, |t, r| t.get(r, "registers").parse().ok());
    assert_eq!(storage.len(), 3);
    let per_lowering = lalo_bench::plot::ptx_series(&t, "raytrace", 86, |t, r| {
        t.get(r, "registers").parse().ok()
    })
    .unwrap();
    assert_eq!(per_lowering.len(), 1);
    assert_eq!(
        per_lowering[0].points,
        [(64.0, f64::from(cell("lalo", "registers")))]
    );
}

#[test]
fn local_arrays_are_counted_in_words_for_both_producers() {
    let ptx = "\t.local .align 4 .b32 a0[14];\n\t.local .align 16 .b8 __local_depot0[512];\n\tld.local.u32 %r1, [a0];\n";
    assert_eq!(local_arrays(ptx), (2, 14 + 128));
    assert!(Producer::all(&["nvcc"], &[ArrayStorage::Local]).is_err());
}

#[test]
fn a_workgroup_stack_beyond_a_blocks_shared_memory_is_refused_not_failed() {
    // 64 invocations x 192 words x 4 bytes = 48 KiB fits; 193 words is one word per invocation too many.
    let cfg = PtxSweep {
        kernels: vec![PtxKernel::Source(KernelSource::Raytrace)],
        lowerings: parse_lowerings("workgroup-stack").unwrap(),
        stacks: vec![64, 200],
        producers: vec![Producer::Lalo(ArrayStorage::Local)],
        sms: vec![86],
        maxrregcounts: vec![None],
    };
    let rows = sweep(&cfg, &|_| {}).unwrap();
    assert!(rows.iter().all(|r| !lalo_bench::ptx::failed(r)));
    let t = table(&rows);
    let status = |n: &str| {
        let r = t.rows.iter().find(|r| t.get(r, "stack") == n).unwrap();
        (
            t.get(r, "status").to_string(),
            t.get(r, "error").to_string(),
        )
    };
    assert_eq!(status("64").0, "ok");
    let (s, why) = status("200");
    assert_eq!(s, "refused");
    assert!(
        why.contains("needs 51200 bytes of shared memory per block (64 invocations x 200 words), more than the 49152"),
        "{why}"
    );
}
