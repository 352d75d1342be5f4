//! `lalo bench ptx` on the traversal kernel: each row's statistics are ptxas's and nvdisasm's, and the CSV
//! holds them (ptxas and nvdisasm from `scripts/setup-ptxas`).

use lalo_bench::compile_time::{parse_lowerings, KernelSource};
use lalo_bench::ptx::{sweep, table, PtxKernel, PtxSweep, COLUMNS};

#[test]
fn the_sweep_reports_what_ptxas_decided_per_lowering_and_n() {
    let cfg = PtxSweep {
        kernels: vec![PtxKernel::Source(KernelSource::Raytrace)],
        lowerings: parse_lowerings("expand-tuples/linear,vector-locals").unwrap(),
        stacks: vec![4, 64],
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
