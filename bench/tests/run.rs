//! `lalo bench run` in process: the sizing of a workload file, a sweep on the interpreter (every lowering
//! equal to the reference, one row per cell), its CSV, and the comparison rule.

use lalo_backends::inputs::BufferData;
use lalo_bench::compile_time::{substitute_size, KernelSource, LOWERINGS};
use lalo_bench::run::{compare, sweep, table, RunConfig, COLUMNS};
use std::time::Duration;

fn example(name: &str) -> String {
    format!("{}/../examples/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn sizing_replaces_vec_fill_lengths_and_the_size_literal_only() {
    let src = "kernel k dims(1) {\n  output o: u32;\n  // 16u in a comment stays\n  let v = vec_fill<16>(16u);\n  add(vec_index(v, rem(global_id.x, 16u)), add(160u, 0x16u))\n}\n";
    let (out, n) = substitute_size(src, 4);
    assert_eq!(n, 1);
    assert!(out.contains("vec_fill<4>(4u)"), "{out}");
    assert!(out.contains("rem(global_id.x, 4u)"), "{out}");
    assert!(out.contains("// 16u in a comment stays"), "{out}");
    assert!(out.contains("add(160u, 0x16u)"), "{out}");
    // Vectors of several lengths: only the lengths change.
    let two = "let a = vec_fill<4>(0u); let b = vec_fill<8>(4u);";
    assert_eq!(
        substitute_size(two, 2).0,
        "let a = vec_fill<2>(0u); let b = vec_fill<2>(4u);"
    );
}

#[test]
fn an_interpreter_sweep_checks_every_lowering_against_the_reference() {
    let kernel = KernelSource::parse(&example("rpn.lalo"));
    let cfg = RunConfig {
        kernel: kernel.clone(),
        lowerings: LOWERINGS.to_vec(),
        stacks: vec![2, 8],
        backends: vec![&lalo_targets::INTERP],
        repeat: 1,
        grid: Some((128, 1)),
        seed: 5,
        adapter: None,
        timeout: Duration::from_secs(10),
        auto: false,
        tune: false,
    };
    let mut seen = 0;
    let rows = sweep(&cfg, &mut |_| seen += 1).unwrap();
    assert_eq!(rows.len(), 2 * LOWERINGS.len());
    assert_eq!(seen, rows.len());
    for r in &rows {
        assert_eq!(
            r.matches,
            Some(true),
            "{} N={}: {}",
            r.lowering,
            r.stack,
            r.error
        );
        assert_eq!(r.grid, (128, 1));
        assert!(r.time.is_some_and(|t| t.runs == 1 && t.min <= t.median));
    }
    let t = table(&kernel, &rows);
    assert_eq!(t.rows.len(), rows.len());
    assert_eq!(t.get(&t.rows[0], "kernel"), "rpn");
    assert_eq!(t.get(&t.rows[0], "status"), "ok");
    assert_eq!(COLUMNS.len(), t.rows[0].len());
}

#[test]
fn comparison_is_exact_for_integers_and_within_the_ulps_for_floats() {
    let k =
        lalo_ir::text::parse_module("kernel k dims(1) { output f: f32; output u: u32; (1.0, 1u) }")
            .unwrap()
            .kernels
            .remove(0);
    let want = [BufferData::from_f32(&[1.0]), BufferData::from_u32(&[7])];
    let next = f32::from_bits(1.0f32.to_bits() + 2);
    let close = [BufferData::from_f32(&[next]), BufferData::from_u32(&[7])];
    assert!(compare(&k, &close, &want, 0).is_err());
    assert!(compare(&k, &close, &want, 4).is_ok());
    let wrong = [BufferData::from_f32(&[1.0]), BufferData::from_u32(&[8])];
    let e = compare(&k, &wrong, &want, 4).unwrap_err();
    assert!(e.contains("`u`"), "{e}");
    let nans = [
        BufferData::from_f32(&[f32::NAN]),
        BufferData::from_u32(&[7]),
    ];
    assert!(compare(
        &k,
        &nans,
        &[
            BufferData::from_f32(&[-f32::NAN]),
            BufferData::from_u32(&[7])
        ],
        0
    )
    .is_ok());
}

#[test]
fn an_auto_row_runs_the_lowering_the_cost_table_chose_for_the_backend() {
    let kernel = KernelSource::parse(&example("knn.lalo"));
    let native = lalo_targets::find("native").unwrap();
    let cfg = RunConfig {
        kernel: kernel.clone(),
        lowerings: Vec::new(),
        stacks: vec![5],
        backends: vec![native, &lalo_targets::INTERP],
        repeat: 1,
        grid: Some((64, 1)),
        seed: 5,
        adapter: None,
        timeout: Duration::from_secs(10),
        auto: true,
        tune: false,
    };
    let rows = sweep(&cfg, &mut |_| {}).unwrap();
    assert_eq!(rows.len(), 2);
    let k = kernel.build(5).unwrap();
    let costs = lalo_auto::table::CostTable::builtin();
    let want = lalo_auto::choose_by_table(
        &k,
        lalo_auto::CostTarget::Native,
        &costs,
        lalo_ir::BoundsPolicy::Restrict,
    )
    .unwrap();
    assert_eq!(Some(rows[0].lowering), want.chosen);
    assert_eq!(rows[0].chosen_by, "auto:native");
    assert_eq!(rows[0].matches, Some(true), "{}", rows[0].error);
    // The interpreter implies no cost target: an error row, named auto in the CSV.
    assert_eq!(rows[1].chosen_by, "auto");
    assert!(
        rows[1].error.contains("no cost target"),
        "{}",
        rows[1].error
    );
    let t = table(&kernel, &rows);
    assert_eq!(t.get(&t.rows[1], "approach"), "auto");
    assert_eq!(t.get(&t.rows[0], "chosen_by"), "auto:native");
}

#[test]
fn a_tune_row_is_the_fastest_of_tunes_own_measurements_and_checked() {
    let kernel = KernelSource::parse(&example("rpn.lalo"));
    let cfg = RunConfig {
        kernel,
        lowerings: Vec::new(),
        stacks: vec![6],
        backends: vec![lalo_targets::find("native").unwrap()],
        repeat: 1,
        grid: Some((256, 1)),
        seed: 5,
        adapter: None,
        timeout: Duration::from_secs(10),
        auto: false,
        tune: true,
    };
    let rows = sweep(&cfg, &mut |_| {}).unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(
        (r.chosen_by.as_str(), r.matches),
        ("tune", Some(true)),
        "{}",
        r.error
    );
    assert!(LOWERINGS.contains(&r.lowering));
    let t = r.time.expect("tune's time of its choice");
    // At least MIN_TUNE_RUNS runs whatever --repeat says.
    assert!(t.runs >= lalo_auto::plan::MIN_TUNE_RUNS as usize, "{t:?}");
    assert!(t.min <= t.median && t.median <= t.max);
}
