//! Tests of lalo-bench at tiny sizes: CSV, kernel substitution, the compile sweep (columns, stages, budget,
//! errors), peers against the reference, the render sweep on the interpreter, and the figures.

use lalo_bench::compile_time::{
    self as compile, CellStatus, CompileConfig, KernelSource, Lowering, Stage, Worker, COLUMNS,
    LOWERINGS,
};
use lalo_bench::csv::Table;
use lalo_bench::render::{self, Backend, RenderSweep, StackSize};
use lalo_bench::stats::Summary;
use lalo_ir::BoundsPolicy;
use lalo_ir::Expr;
use lalo_raytrace::pipeline::{self, Shared};
use std::path::PathBuf;
use std::time::Duration;

/// The text of the error-vs-time figure among those `plot_all` draws from `data` into `fig`.
fn error_vs_time_svg(data: &std::path::Path, fig: &std::path::Path) -> String {
    let written = lalo_bench::plot::plot_all(data, fig, 10e3).unwrap();
    let svg = written
        .iter()
        .find(|p| p.ends_with("error_vs_time.svg"))
        .unwrap();
    std::fs::read_to_string(svg).unwrap()
}

fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(name)
}

fn lalo_bench_exe() -> Worker {
    Worker::Process {
        exe: PathBuf::from(env!("CARGO_BIN_EXE_lalo-bench")),
        prefix: Vec::new(),
    }
}

#[test]
fn csv_round_trips_quoted_fields() {
    let mut t = Table::new(&["a", "b,c", "d"]);
    t.push(vec![
        "plain".into(),
        "with, comma".into(),
        "say \"hi\"".into(),
    ]);
    t.push(vec!["".into(), "two\nlines".into(), "x".into()]);
    let text = t.to_csv();
    assert_eq!(text.lines().next(), Some("a,\"b,c\",d"));
    assert_eq!(Table::parse(&text).unwrap(), t);
}

#[test]
fn csv_errors_say_where() {
    let e = Table::parse("a,b\n1,\"open\n").unwrap_err().to_string();
    assert!(e.contains("not closed"), "{e}");
    let e = Table::parse("a,b\n1,2,3\n").unwrap_err().to_string();
    assert!(e.contains("record 2") && e.contains("3 fields"), "{e}");
    let e = Table::parse("a,b\n1,x\"y\n").unwrap_err().to_string();
    assert!(e.contains("line 2"), "{e}");
}

#[test]
fn summary_median_min_max() {
    let s = Summary::of(&[5.0, 1.0, 3.0]).unwrap();
    assert_eq!((s.median, s.min, s.max, s.runs), (3.0, 1.0, 5.0, 3));
    let s = Summary::of(&[4.0, 1.0, 2.0, 8.0]).unwrap();
    assert_eq!(s.median, 3.0);
    assert!(Summary::of(&[]).is_none());
}

#[test]
fn vec_fill_lengths_are_substituted_outside_comments() {
    let text = "// vec_fill<16> in a comment\nlet a = vec_fill<16>(0u); let b = vec_fill < 3 >(1u); my_vec_fill<2>\n";
    let (out, n) = compile::substitute_vec_len(text, 7);
    assert_eq!(n, 2);
    assert_eq!(
        out,
        "// vec_fill<16> in a comment\nlet a = vec_fill<7>(0u); let b = vec_fill<7>(1u); my_vec_fill<2>\n"
    );
}

#[test]
fn file_kernels_get_their_stack_size() {
    let src = KernelSource::File(example("stack_dfs.lalo"));
    assert_eq!(src.name(), "stack_dfs");
    let k = src.build(5).unwrap();
    let lens: Vec<u32> = k
        .exprs
        .iter()
        .filter_map(|(_, e)| match e {
            Expr::VecFill { len, .. } => Some(*len),
            _ => None,
        })
        .collect();
    assert_eq!(lens, vec![5]);
    let e = KernelSource::File(example("collatz.lalo"))
        .build(4)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no `vec_fill<L>`"), "{e}");
}

#[test]
fn lowerings_parse_by_approach_and_variant() {
    assert_eq!(compile::parse_lowerings("all").unwrap(), LOWERINGS.to_vec());
    let et = compile::parse_lowerings("expand-tuples").unwrap();
    assert_eq!(et.len(), 3);
    assert!(et.iter().all(|l| l.family() == "expand-tuples"));
    let one = compile::parse_lowerings("global-stack/interleaved, vector-locals").unwrap();
    assert_eq!(
        one.iter().map(Lowering::to_string).collect::<Vec<_>>(),
        ["global-stack/interleaved", "vector-locals"]
    );
    assert_eq!(
        one[0].lower_pipeline(BoundsPolicy::Restrict).to_string(),
        "lower-locals(approach=global-stack,layout=interleaved)"
    );
    let e = compile::parse_lowerings("stack-tuples")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("unknown approach `stack-tuples`") && e.contains("vector-locals"),
        "{e}"
    );
    let e = compile::parse_lowerings("vector-locals/linear")
        .unwrap_err()
        .to_string();
    assert!(e.contains("known:"), "{e}");
    assert!(compile::parse_stacks("1,0").is_err());
    assert_eq!(compile::parse_stacks("4, 2").unwrap(), vec![4, 2]);
}

fn tiny_config(worker: Worker, budget: Duration, stacks: Vec<u32>) -> CompileConfig {
    CompileConfig {
        kernel: KernelSource::File(example("stack_dfs.lalo")),
        lowerings: compile::parse_lowerings("vector-locals,expand-tuples/binary").unwrap(),
        stacks,
        budget,
        runs: 2,
        worker,
    }
}

#[test]
fn compile_sweep_rows_hold_every_stage_and_total() {
    let cfg = tiny_config(Worker::Thread, Duration::from_secs(120), vec![1, 3]);
    let mut seen = 0;
    let results = compile::sweep(&cfg, &mut |_| seen += 1).unwrap();
    assert_eq!(seen, 4);
    let t = compile::table(&cfg.kernel, &results);
    assert_eq!(
        t.header,
        COLUMNS.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    );
    // Six measured stages, the total, ptxas and LLVM (scripts/setup-ptxas and scripts/setup-debian install
    // them for the tests).
    assert_eq!(t.rows.len(), 4 * 9);
    for r in &results {
        assert_eq!(r.status, CellStatus::Ok);
        // Warm-up plus two runs of six stages, then ptxas and LLVM once.
        assert_eq!(r.events.len(), 3 * 6 + 2);
        assert_eq!(r.samples(Stage::Ptxas).len(), 1);
        assert_eq!(r.samples(Stage::LlvmPtxas).len(), 1);
        for stage in Stage::MEASURED {
            assert_eq!(r.samples(stage).len(), 2, "{stage:?}");
        }
        // The total of each run is the sum of its GPU path's four stages.
        let mut sums: Vec<f64> = (1..=2)
            .map(|run| {
                r.events
                    .iter()
                    .filter(|e| e.run == run && Stage::GPU_PATH.contains(&e.stage))
                    .map(|e| e.ms)
                    .sum()
            })
            .collect();
        sums.sort_by(f64::total_cmp);
        let mut totals = r.samples(Stage::Total);
        totals.sort_by(f64::total_cmp);
        assert_eq!(totals, sums);
        assert!(r.nodes_before().unwrap() > 10);
        assert!(
            r.spirv_words().unwrap() > 5,
            "a SPIR-V header alone is 5 words"
        );
        assert!(r.wgsl_bytes().unwrap() > 0);
        assert!(r.native_bytes().unwrap() > 0);
        assert!(r.ptx_bytes().unwrap() > 0);
        // What ptxas decided is the PTX study's cell of the same PTX.
        let k = cfg.kernel.build(r.stack).unwrap();
        let (m, _) = lalo_passes::manager::run_pipeline(
            &r.lowering.pipeline(lalo_ir::BoundsPolicy::Restrict),
            lalo_ir::Module { kernels: vec![k] },
            &Default::default(),
            &mut |_| {},
        )
        .unwrap();
        let text = lalo_backends::ptx::emit(&m.kernels[0], &Default::default()).unwrap();
        let want = lalo_backends::ptx::report(&text, compile::PTX_SM, None).unwrap();
        assert_eq!(
            r.ptx(),
            Some(compile::PtxDecision::of(&want)),
            "{}",
            r.lowering
        );
        let ll = lalo_backends::llvm::emit(&m.kernels[0], lalo_ir::BoundsPolicy::Restrict).unwrap();
        let text = lalo_backends::llvm::to_ptx(&ll, compile::PTX_SM).unwrap();
        let want = lalo_backends::ptx::report(&text, compile::PTX_SM, None).unwrap();
        assert_eq!(
            r.ptx_llvm(),
            Some(compile::PtxDecision::of(&want)),
            "{}",
            r.lowering
        );
    }
    // expand-tuples leaves no vector: more nodes after lowering at N = 3 than at N = 1.
    let et: Vec<_> = results
        .iter()
        .filter(|r| r.lowering.family() == "expand-tuples")
        .collect();
    assert!(et[1].nodes_lowered() > et[0].nodes_lowered());
    let csv = Table::parse(&t.to_csv()).unwrap();
    let row = &csv.rows[6];
    assert_eq!(csv.get(row, "stage"), "total");
    assert_eq!(csv.get(&csv.rows[7], "stage"), "ptxas");
    assert_eq!(csv.get(&csv.rows[8], "stage"), "llvm-ptxas");
    assert!(csv.get(row, "ptx_llvm_registers").parse::<u32>().unwrap() > 0);
    assert!(csv.get(row, "ptx_registers").parse::<u32>().unwrap() > 0);
    assert_eq!(csv.get(row, "runs"), "2");
    assert_eq!(csv.get(row, "over_budget"), "false");
}

#[test]
fn a_cell_over_budget_is_killed_and_larger_stacks_are_skipped() {
    // No child process starts, builds a kernel and reports within a microsecond.
    let cfg = tiny_config(lalo_bench_exe(), Duration::from_micros(1), vec![1, 2, 4]);
    let results = compile::sweep(&cfg, &mut |_| {}).unwrap();
    let statuses: Vec<&str> = results.iter().map(|r| r.status.name()).collect();
    assert_eq!(
        statuses,
        [
            "over-budget",
            "skipped",
            "skipped",
            "over-budget",
            "skipped",
            "skipped"
        ]
    );
    let t = compile::table(&cfg.kernel, &results);
    for row in &t.rows {
        assert_eq!(t.get(row, "over_budget"), "true");
    }
    let skipped = t
        .rows
        .iter()
        .find(|r| t.get(r, "status") == "skipped")
        .unwrap();
    assert_eq!(t.get(skipped, "median_ms"), "");
    assert_eq!(t.get(skipped, "runs"), "0");
}

#[test]
fn cells_in_child_processes_measure_and_report_errors() {
    let cfg = tiny_config(lalo_bench_exe(), Duration::from_secs(120), vec![2]);
    let results = compile::sweep(&cfg, &mut |_| {}).unwrap();
    assert!(
        results.iter().all(|r| r.status == CellStatus::Ok),
        "{results:?}"
    );
    assert_eq!(results[0].samples(Stage::Lower).len(), 2);

    let mut bad = cfg.clone();
    bad.kernel = KernelSource::File(PathBuf::from("no/such/kernel.lalo"));
    let results = compile::sweep(&bad, &mut |_| {}).unwrap();
    match &results[0].status {
        CellStatus::Error(e) => assert!(e.contains("cannot read"), "{e}"),
        s => panic!("expected an error, got {s:?}"),
    }
}

#[test]
fn peers_trace_the_reference_rays_and_agree_with_it() {
    let (scene, _) = lalo_raytrace::Scene::load("builtin:cornell").unwrap();
    let bvh = lalo_raytrace::bvh::build(&scene, &render::builder("median", 4).unwrap()).unwrap();
    let camera = lalo_raytrace::Camera::framing(&scene.bounds);
    let (w, h) = (24, 18);
    let rays = lalo_bench::peers::camera_rays(&camera, w, h);
    assert_eq!(rays.len(), 24 * 18);
    assert_eq!(rays[w as usize + 3], camera.ray(3, 1, w, h));
    let reference =
        lalo_raytrace::reference::render(&scene, lalo_raytrace::Accel::Bvh(&bvh), &camera, w, h)
            .unwrap();
    for peer in lalo_bench::peers::PEERS {
        let p = lalo_bench::peers::run_peer(peer, &scene, &bvh, &camera, (w, h), &rays, 1).unwrap();
        assert_eq!(p.ids.len(), rays.len());
        let (fraction, _) =
            lalo_bench::peers::agreement(&reference.ids, &reference.depth, &p.ids, &p.depth);
        if *peer == "lalo-ref" {
            assert_eq!(p.ids, reference.ids);
        } else {
            // f32 Möller-Trumbore against the f64 watertight reference: at most a few edge pixels.
            assert!(fraction <= 0.02, "{peer}: {fraction}");
        }
        assert!(p.mrays_per_s > 0.0 && p.time.runs == 1);
    }
    assert!(
        lalo_bench::peers::run_peer("embree", &scene, &bvh, &camera, (w, h), &rays, 1).is_err()
    );
}

struct Quiet;

impl render::Progress for Quiet {
    fn step(&mut self, _: &str) {}
    fn row(&mut self, _: &render::Row) {}
}

fn tiny_sweep(stacks: Vec<StackSize>) -> RenderSweep {
    RenderSweep {
        scenes: vec!["builtin:cornell".into()],
        size: (12, 9),
        stacks,
        traversals: vec![render::Traversal::Stack],
        lowerings: vec![render::Pick::Named(
            lalo_passes::lower::Approach::VectorLocals,
        )],
        backends: vec![Backend::Kernel(&lalo_targets::INTERP)],
        builders: vec!["median".into()],
        leaf: 2,
        peers: false,
        repeat: 1,
        timeout: Duration::from_secs(60),
        adapter: None,
        robust: vec![lalo_raytrace::pipeline::RobustChoice::Auto.into()],
        stack_elements: vec![render::StackElement::Index],
        bvh_widths: vec![2],
        rays: vec![render::RayKind::Primary],
        ray_orders: vec![render::RayOrder::Coherent],
        load: lalo_raytrace::LoadOptions::default(),
        heatmaps: None,
    }
}

/// The `lalo render` configuration of one row of [`tiny_sweep`].
fn tiny_render(stack: StackSize) -> pipeline::RenderConfig {
    let mut cfg = pipeline::RenderConfig::new(
        "builtin:cornell",
        Backend::Kernel(&lalo_targets::INTERP),
        12,
        9,
    );
    cfg.builder = Some(render::builder("median", 2).unwrap());
    cfg.stack = stack;
    cfg.lowering = Some(lalo_passes::lower::Approach::VectorLocals);
    cfg.reference = true;
    cfg
}

#[test]
fn a_sweep_row_of_auto_reports_the_lowering_the_cost_table_chose() {
    let mut cfg = tiny_sweep(vec![StackSize::Auto]);
    cfg.lowerings = vec![
        render::Pick::Auto(Some(lalo_auto::CostTarget::Native)),
        render::Pick::Auto(None),
    ];
    let rows = render::sweep(&cfg, &mut Quiet).unwrap();
    assert_eq!(rows.len(), 2);
    let mut want = tiny_render(StackSize::Auto);
    want.lowering = None;
    want.choose = Some(pipeline::Chooser(std::sync::Arc::new(|k, bounds, _| {
        let table = lalo_auto::table::CostTable::builtin();
        Ok(lalo_auto::choose_by_table(k, lalo_auto::CostTarget::Native, &table, bounds)?.chosen)
    })));
    let chosen = pipeline::resolve_lowering(&want)
        .unwrap()
        .expect("the kernel has a stack");
    let (native, own) = (&rows[0], &rows[1]);
    assert_eq!(native.status, "ok", "{}", native.error);
    assert_eq!(native.chosen_by, "auto:native");
    assert_eq!(
        (native.approach.as_str(), native.variant.as_str()),
        (chosen.family(), chosen.variant().unwrap_or_default())
    );
    // The interpreter implies no cost target: the row says so instead of choosing for another.
    assert_eq!(own.status, "error");
    assert_eq!(
        (own.approach.as_str(), own.chosen_by.as_str()),
        ("auto", "auto")
    );
    assert!(
        own.error.contains("implies no cost target"),
        "{}",
        own.error
    );
}

#[test]
fn a_chooser_runs_on_a_sample_of_the_view_at_most_sample_rays_large() {
    let mut cfg = tiny_render(StackSize::Auto);
    (cfg.width, cfg.height) = (640, 480);
    cfg.lowering = None;
    let seen = std::sync::Arc::new(std::sync::Mutex::new(None));
    let into = seen.clone();
    cfg.choose = Some(pipeline::Chooser(std::sync::Arc::new(
        move |_, _, sample| {
            *into.lock().unwrap() = Some(sample()?.grid);
            Ok(None)
        },
    )));
    assert_eq!(pipeline::resolve_lowering(&cfg).unwrap(), None);
    let grid = seen.lock().unwrap().expect("the chooser was called");
    // The largest 640/s x 480/s under the limit (160 x 120 is over it): s = 5, the aspect kept.
    assert_eq!(grid, (128, 96));
    assert!((grid.0 * grid.1) as usize <= pipeline::SAMPLE_RAYS);
}

#[test]
fn render_sweep_on_the_interpreter_compares_with_the_reference() {
    let cfg = tiny_sweep(vec![StackSize::Auto, StackSize::Fixed(1)]);
    let rows = render::sweep(&cfg, &mut Quiet).unwrap();
    assert_eq!(rows.len(), 2);
    let (auto, one) = (&rows[0], &rows[1]);
    assert!(
        auto.stack_bound > 1,
        "leaves of one triangle need a deeper stack"
    );
    assert_eq!(auto.stack_size, Some(auto.stack_bound));
    assert_eq!(auto.status, "ok", "{}", auto.error);
    assert_eq!(auto.overflow_pixels, Some(0));
    assert!(auto.reference_mismatch_fraction.unwrap() <= 0.02);
    assert_eq!(
        (auto.approach.as_str(), auto.variant.as_str()),
        ("vector-locals", "")
    );
    assert_eq!(auto.threads, Some(rayon::current_num_threads()));
    assert!(auto.compile_ms_lower.is_some() && auto.compile_ms_emit.is_none());
    assert_eq!(one.stack_size, Some(1));
    assert!(
        one.overflow_pixels.unwrap() > 0,
        "a one-entry stack overflows below the bound"
    );
    let t = render::table(&rows);
    assert_eq!(t.header.len(), render::COLUMNS.len());
    assert_eq!(t.get(&t.rows[0], "backend"), "interp");
    assert!(render::parse_stack_choices("auto,0").is_err());
    assert!(
        render::parse_stack_choices("auto, 8").unwrap() == [StackSize::Auto, StackSize::Fixed(8)]
    );
    assert!(render::parse_backends("metal").is_err());
    let e = render::parse_backends("wgsl,cpu-ref")
        .unwrap_err()
        .to_string();
    assert!(e.contains("lalo-ref"), "{e}");
}

#[test]
fn sweep_rows_are_the_renders_of_lalo_render() {
    // The sweep shares the BVH and reference frame among its rows; a render of its own must agree.
    let rows = render::sweep(
        &tiny_sweep(vec![StackSize::Auto, StackSize::Fixed(2)]),
        &mut Quiet,
    )
    .unwrap();
    for (row, stack) in rows.iter().zip([StackSize::Auto, StackSize::Fixed(2)]) {
        let own = pipeline::render(&tiny_render(stack)).unwrap().report;
        let c = own.reference.unwrap();
        assert_eq!(row.stack_size, own.stack_size);
        assert_eq!(row.hit_checksum, Some(own.hit_checksum));
        assert_eq!(row.overflow_pixels, Some(own.overflow_pixels));
        assert_eq!(row.reference_mismatch_pixels, Some(c.mismatch_pixels));
        assert_eq!(row.reference_holes, Some(c.holes));
        assert_eq!(row.bvh_nodes, own.bvh_nodes.unwrap());
    }
    assert_ne!(
        rows[0].hit_checksum, rows[1].hit_checksum,
        "N = 2 overflows, auto does not"
    );
}

/// `value` as the CSV writes it: `null` empty, strings as they are, numbers as Rust prints them.
fn csv_of(value: &serde_json::Value) -> String {
    match value {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) => match n.as_u64() {
            Some(u) => u.to_string(),
            None => n.as_f64().unwrap().to_string(),
        },
        // A histogram: its counts, space-separated.
        serde_json::Value::Array(a) => a.iter().map(csv_of).collect::<Vec<_>>().join(" "),
        other => panic!("not a leaf: {other}"),
    }
}

/// The leaf keys of a pretty-printed report in the order written, each with the key of the object it is
/// nested in (serde_json's `Value` sorts keys, so the order comes from the text).
fn flat_keys(text: &str) -> Vec<(String, Option<String>)> {
    let mut keys = Vec::new();
    let mut object = None;
    for line in text.lines() {
        let indent = line.len() - line.trim_start().len();
        let Some((key, rest)) = line
            .trim_start()
            .strip_prefix('"')
            .and_then(|l| l.split_once("\":"))
        else {
            continue;
        };
        match (indent, rest.trim()) {
            (2, "{") => object = Some(key.to_string()),
            (2, _) => keys.push((key.to_string(), None)),
            (4, _) => keys.push((key.to_string(), object.clone())),
            _ => panic!("unexpected nesting: {line}"),
        }
    }
    keys
}

#[test]
fn a_row_is_the_flattened_report_plus_the_extra_columns() {
    let report = pipeline::render(&tiny_render(StackSize::Auto))
        .unwrap()
        .report;
    let text = report.to_json();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let leaves: Vec<(String, serde_json::Value)> = flat_keys(&text)
        .into_iter()
        .map(|(key, object)| match object {
            None => (key.clone(), json[&key].clone()),
            Some(o) => (format!("{o}_{key}"), json[&o][&key].clone()),
        })
        .collect();
    // The report's `compile_ms` and `reference` are objects here: every key is a leaf.
    assert!(leaves.iter().any(|(k, _)| k == "compile_ms_simplify"));
    assert!(leaves.iter().any(|(k, _)| k == "reference_holes"));
    let report_columns: Vec<&str> = render::COLUMNS
        .iter()
        .copied()
        .filter(|c| !render::EXTRA_COLUMNS.contains(c))
        .collect();
    assert_eq!(
        report_columns,
        leaves.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>()
    );
    let row = render::Row::from_report(&report, 7, 3, Some(2));
    let mut t = Table::new(&render::COLUMNS);
    t.push(row.fields());
    let csv = Table::parse(&t.to_csv()).unwrap();
    let fields = &csv.rows[0];
    for (key, value) in &leaves {
        let want = match (key.as_str(), value) {
            // An identical image has an infinite PSNR: `null` in the report, `inf` in the CSV.
            ("reference_psnr_db", serde_json::Value::Null) => "inf".to_string(),
            _ => csv_of(value),
        };
        assert_eq!(csv.get(fields, key), want, "{key}");
    }
    for (key, want) in [
        ("stack_bound", "7"),
        ("runs", "3"),
        ("threads", "2"),
        ("peer", ""),
        ("status", "ok"),
    ] {
        assert_eq!(csv.get(fields, key), want, "{key}");
    }
}

#[test]
fn a_shared_reference_frame_must_have_the_render_size() {
    let (scene, _) = lalo_raytrace::Scene::load("builtin:cornell").unwrap();
    let bvh = lalo_raytrace::bvh::build(&scene, &render::builder("median", 2).unwrap()).unwrap();
    let camera = lalo_raytrace::Camera::framing(&scene.bounds);
    let frame =
        lalo_raytrace::reference::render(&scene, lalo_raytrace::Accel::Bvh(&bvh), &camera, 6, 9)
            .unwrap();
    let shared = Shared {
        bvh: Some(&bvh),
        reference: Some(&frame),
    };
    let e = pipeline::render_shared(&tiny_render(StackSize::Auto), &scene, shared, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("6x9") && e.contains("12x9"), "{e}");
}

#[test]
fn figures_are_written_as_svg_and_png() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = tiny_config(Worker::Thread, Duration::from_secs(120), vec![1, 2]);
    let results = compile::sweep(&cfg, &mut |_| {}).unwrap();
    compile::table(&cfg.kernel, &results)
        .write(&dir.path().join("data/compile.csv"))
        .unwrap();
    // The table of paper/tools/tables.py: the simplifier's time per node of the lowered kernel, in ns.
    let md = paper_table("compile", &dir.path().join("data/compile.csv"), &["1", "2"]);
    assert_eq!(
        md.lines()
            .filter(|l| l.starts_with("| vector-locals | "))
            .count(),
        2,
        "{md}"
    );
    let binary2 = results
        .iter()
        .find(|r| r.lowering.to_string() == "expand-tuples/binary" && r.stack == 2)
        .unwrap();
    let simplify = Summary::of(&binary2.samples(Stage::Simplify))
        .unwrap()
        .median;
    let want = format!(
        "{:.0}",
        simplify * 1e6 / binary2.nodes_lowered().unwrap() as f64
    );
    let line = md
        .lines()
        .find(|l| l.starts_with("| expand-tuples/binary | 2 | "))
        .unwrap_or_else(|| panic!("{md}"));
    let cells: Vec<&str> = line.split('|').map(str::trim).collect();
    assert_eq!(cells[10], want, "{line}");
    assert_eq!(
        cells[8],
        binary2.nodes_lowered().unwrap().to_string(),
        "{line}"
    );
    let mut render_t = Table::new(&render::COLUMNS);
    let mut row = render::Row {
        scene: "s".into(),
        bvh_builder: "median".into(),
        approach: "vector-locals".into(),
        backend: "wgsl".into(),
        stack_size: Some(3),
        stack_bound: 3,
        time: Summary::of(&[2.0, 3.0]),
        reference_mismatch_fraction: Some(0.0),
        status: "ok".into(),
        ..Default::default()
    };
    render_t.push(row.fields());
    row.peer = "bvh".into();
    row.backend = "cpu".into();
    render_t.push(row.fields());
    render_t.write(&dir.path().join("data/render.csv")).unwrap();
    let out = dir.path().join("fig");
    let written = lalo_bench::plot::plot_all(&dir.path().join("data"), &out, 10e3).unwrap();
    assert_eq!(written.len(), 8);
    let md = paper_table("render", &dir.path().join("data/render.csv"), &[]);
    assert!(md.contains("### `render.csv`"), "{md}");
    assert!(md.contains("peer **bvh**"), "{md}");
    for p in &written {
        let bytes = std::fs::read(p).unwrap();
        match p.extension().and_then(|e| e.to_str()) {
            Some("svg") => assert!(
                String::from_utf8_lossy(&bytes).contains("<svg"),
                "{}",
                p.display()
            ),
            _ => assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", p.display()),
        }
    }
    assert!(lalo_bench::plot::plot_all(&dir.path().join("nothing"), &out, 1.0).is_err());
}

#[test]
fn robust_choices_parse_as_lalo_render_takes_them_and_leave_features_out() {
    use lalo_raytrace::robust::{Feature, RobustChoice, Robustness};
    let r = render::parse_robust_choices(
        " auto; full ;minimal;ize, watertight;full-plane-distance;full-ize,rebase;auto",
    )
    .unwrap();
    let labels: Vec<&str> = r.iter().map(|c| c.label.as_str()).collect();
    assert_eq!(
        labels,
        [
            "auto",
            "full",
            "minimal",
            "ize,watertight",
            "full-plane-distance",
            "full-ize,rebase"
        ],
        "trimmed, a repeated choice once"
    );
    assert_eq!(r[0].choice, RobustChoice::Auto);
    assert_eq!(r[1].choice, RobustChoice::Set(Robustness::FULL));
    assert_eq!(r[2].choice, RobustChoice::Set(Robustness::MINIMAL));
    assert_eq!(r[3].choice, RobustChoice::parse("ize,watertight").unwrap());
    assert_eq!(
        r[4].choice,
        RobustChoice::Set(Robustness::FULL.with(Feature::PlaneDistance, false))
    );
    assert_eq!(
        r[5].choice,
        RobustChoice::Set(
            Robustness::FULL
                .with(Feature::Ize, false)
                .with(Feature::Rebase, false)
        )
    );
    for bad in [
        "",
        ";",
        "full-",
        "full-auto",
        "full-full",
        "full-nope",
        "nope",
    ] {
        assert!(render::parse_robust_choices(bad).is_err(), "{bad}");
    }
}

#[test]
fn a_sweep_over_robust_choices_has_a_row_and_a_label_per_choice() {
    let mut cfg = tiny_sweep(vec![StackSize::Auto]);
    cfg.robust = render::parse_robust_choices("auto;full-watertight;minimal").unwrap();
    let rows = render::sweep(&cfg, &mut Quiet).unwrap();
    let t = render::table(&rows);
    let choices: Vec<&str> = t.rows.iter().map(|r| t.get(r, "robust_choice")).collect();
    assert_eq!(choices, ["auto", "full-watertight", "minimal"]);
    let leaves_out = &t.rows[1];
    // Without the watertight test its two refinements go too; the rest of `full` stays.
    for (feature, want) in [
        ("watertight", "left_out"),
        ("exact-edges", "left_out"),
        ("plane-distance", "left_out"),
        ("ize", "included"),
        ("rebase", "included"),
        ("safe-inverse", "included"),
    ] {
        assert_eq!(
            t.get(leaves_out, &format!("robust_{feature}")),
            want,
            "{feature}"
        );
        assert_eq!(t.get(&t.rows[2], &format!("robust_{feature}")), "left_out");
    }
    for r in &t.rows {
        assert_eq!(t.get(r, "status"), "ok", "{}", t.get(r, "error"));
        assert!(!t.get(r, "reference_mismatch_fraction").is_empty());
        assert!(!t.get(r, "reference_holes").is_empty());
        assert!(!t.get(r, "render_ms_median").is_empty());
    }
}

#[test]
fn the_error_figure_takes_the_traversal_study_s_points() {
    use lalo_bench::plot::{self, Walk};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let row = |traversal: &str, n: u32, backend: &str| render::Row {
        scene: "s".into(),
        bvh_builder: "median".into(),
        approach: "vector-locals".into(),
        backend: backend.into(),
        traversal: traversal.into(),
        stack_size: Some(n),
        stack_bound: 14,
        width: 16,
        height: 10,
        time: Summary::of(&[2.0]),
        reference_mismatch_fraction: Some(0.0),
        status: "ok".into(),
        ..Default::default()
    };
    render::table(&[row("stack", 14, "wgsl")])
        .write(&data.join("render.csv"))
        .unwrap();
    let mut rows = vec![row("stack", 14, "wgsl"), row("stackless", 14, "native")];
    for n in [1, 2, 4, 8, 14] {
        rows.push(row("short-stack", n, "spv"));
    }
    rows.push(row("short-stack", 4, "simt"));
    let t = render::table(&rows);
    t.write(&data.join("traversal.csv")).unwrap();
    let points = plot::error_points(&t).unwrap();
    assert_eq!(points.len(), 7, "the SIMT model's row is left out");
    assert_eq!(points[0].walk, Walk::Stack);
    assert_eq!(points[1].walk, Walk::Stackless);
    assert_eq!(points[1].group, "vector-locals (native)");
    assert_eq!(points[2].walk, Walk::ShortStack { bound: false, n: 1 });
    assert_eq!(points[6].walk, Walk::ShortStack { bound: true, n: 14 });
    assert_eq!(points[6].walk.label(), "short-stack, N = bound");
    assert_eq!(points[0].ms, 2.0);
    let text = error_vs_time_svg(&data, &dir.path().join("fig"));
    for label in [
        "short-stack, N = 1",
        "short-stack, N = 8",
        "short-stack, N = bound",
        "stackless",
        "traversal.csv",
    ] {
        assert!(text.contains(label), "{label}");
    }
    assert!(
        !text.contains("robust.csv"),
        "no robustness panel without its CSV"
    );

    // The robustness sweep: a third panel, one colour per scene and executor.
    let robust = |scene: &str, backend: &str, mismatch: f64| render::Row {
        scene: scene.into(),
        reference_mismatch_fraction: Some(mismatch),
        ..row("stack", 14, backend)
    };
    let t = render::table(&[
        robust("builtin:far-sheet", "wgsl", 0.1),
        robust("builtin:far-sheet", "wgsl", 0.0),
        robust("builtin:ortho-cube", "native", 0.0),
        robust("builtin:ortho-cube", "simt", 0.0),
    ]);
    t.write(&data.join("robust.csv")).unwrap();
    let points = plot::robust_points(&t).unwrap();
    assert_eq!(points.len(), 3, "the SIMT model's row is left out");
    assert_eq!(points[0].group, "far-sheet 16x10 (wgsl)");
    assert_eq!(points[0].mismatch, 0.1);
    assert_eq!(points[2].group, "ortho-cube 16x10 (native)");
    let text = error_vs_time_svg(&data, &dir.path().join("fig"));
    for label in [
        "robust.csv",
        "far-sheet 16x10 (wgsl)",
        "ortho-cube 16x10 (native)",
    ] {
        assert!(text.contains(label), "{label}");
    }
}

#[test]
fn the_stress_scenes_load_with_their_views_and_parameters() {
    use lalo_raytrace::Scene;
    for (name, triangles) in [
        ("far-sheet", 7_200),
        ("tiny-on-ground", 1_282),
        ("ortho-cube", 12),
    ] {
        let (scene, _) = Scene::load(&format!("builtin:{name}")).unwrap();
        assert_eq!(scene.triangles.len(), triangles, "{name}");
        assert!(scene.view.is_some(), "{name} has its own view");
    }
    let (near, _) = Scene::load("builtin:far-sheet:offset=10").unwrap();
    let (far, _) = Scene::load("builtin:far-sheet").unwrap();
    assert!(near.bounds.max[0] < 20.0 && far.bounds.min[0] > 1.0e4);
    let (small, _) = Scene::load("builtin:tiny-on-ground:radius=1e-4:ground=10").unwrap();
    assert!(small.bounds.max[1] < 3e-4 && small.bounds.max[0] >= 10.0);
    for bad in [
        "builtin:far-sheet:offset=-1",
        "builtin:far-sheet:depth=2",
        "builtin:ortho-cube:size=2",
        "builtin:far-sheet:offset",
    ] {
        assert!(Scene::load(bad).is_err(), "{bad}");
    }
}

/// The Markdown table of `paper/tools/tables.py KIND CSV` (for `compile`, at the stack sizes `stacks`).
fn paper_table(kind: &str, csv: &std::path::Path, stacks: &[&str]) -> String {
    let tool = concat!(env!("CARGO_MANIFEST_DIR"), "/../paper/tools/tables.py");
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(tool).arg(kind).arg(csv);
    if !stacks.is_empty() {
        cmd.args(["--stacks", &stacks.join(",")]);
    }
    let out = cmd.output().expect("python3 runs paper/tools/tables.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_render_panel_marks_native_and_simt_points() {
    use lalo_bench::plot::{self, Executor, Walk};
    let row = |backend: &str| render::Row {
        scene: "s".into(),
        bvh_builder: "median".into(),
        approach: "vector-locals".into(),
        backend: backend.into(),
        traversal: "stack".into(),
        stack_size: Some(14),
        stack_bound: 14,
        width: 16,
        height: 10,
        time: Summary::of(&[2.0]),
        reference_mismatch_fraction: Some(0.01),
        status: "ok".into(),
        ..Default::default()
    };
    let mut t = render::table(&[row("wgsl"), row("native"), row("simt")]);
    // The SIMT row's modelled ms, one per profile (a sweep fills them from the model's report).
    for (i, ms) in [(0, "0.5"), (1, "0.25")] {
        let key = lalo_backends::simt::model::PROFILES[i].key;
        let c = t.column(&lalo_bench::schema::simt_ms_column(key)).unwrap();
        t.rows[2][c] = ms.into();
    }
    let points = plot::render_points(&t).unwrap();
    let executors: Vec<Executor> = points.iter().map(|p| p.executor).collect();
    assert_eq!(
        executors,
        [
            Executor::Measured,
            Executor::Native,
            Executor::Simt(0),
            Executor::Simt(1)
        ]
    );
    assert!(points.iter().all(|p| p.walk == Walk::Stack));
    assert_eq!((points[2].ms, points[3].ms), (0.5, 0.25), "the modelled ms");
    assert_eq!(points[2].group, "vector-locals (simt)");
    // The traversal panel's points leave the model out.
    assert_eq!(plot::error_points(&t).unwrap().len(), 2);

    let dir = tempfile::tempdir().unwrap();
    t.write(&dir.path().join("data/render.csv")).unwrap();
    let text = error_vs_time_svg(&dir.path().join("data"), &dir.path().join("fig"));
    for label in [
        "native, Cranelift (measured)",
        "SIMT model, GeForce RTX 3070 Laptop GPU (modelled)",
        "SIMT model, H100 SXM5 (modelled)",
        "vector-locals (simt)",
        "vector-locals (native)",
    ] {
        assert!(text.contains(label), "{label}");
    }
}

/// Every column of the render CSV comes from `schema`: the SIMT model's among them, in the writer's order.
#[test]
fn the_render_columns_come_from_one_definition() {
    use lalo_bench::schema;
    let row = render::Row::default();
    assert_eq!(row.fields().len(), render::COLUMNS.len());
    let simt: Vec<&str> = render::COLUMNS
        .iter()
        .copied()
        .filter(|c| c.starts_with("simt_"))
        .collect();
    assert_eq!(simt, *render::SIMT_COLUMNS);
    for p in lalo_backends::simt::model::PROFILES {
        assert!(simt.contains(&schema::simt_ms_column(p.key).as_str()));
    }
    for c in render::SIMT_COLUMNS.iter() {
        assert!(render::EXTRA_COLUMNS.contains(c), "{c}");
    }
}

#[test]
fn heatmaps_are_written_for_every_kernel_row_as_lalo_render_draws_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = tiny_sweep(vec![StackSize::Fixed(2)]);
    cfg.traversals = vec![render::Traversal::Stack, render::Traversal::ShortStack];
    cfg.heatmaps = Some(dir.path().join("maps"));
    let rows = render::sweep(&cfg, &mut Quiet).unwrap();
    assert_eq!(rows.len(), 2);
    for row in &rows {
        assert_eq!(row.status, "ok", "{}", row.error);
        let stem = render::heatmap_stem(row);
        assert!(stem.starts_with("cornell_median_"), "{stem}");
        let short = row.traversal == "short-stack";
        for (name, want) in [
            ("nodes", true),
            ("triangles", true),
            ("restarts", short),
            ("mismatch", true),
        ] {
            let path = dir.path().join("maps").join(format!("{stem}_{name}.png"));
            assert_eq!(path.exists(), want, "{}", path.display());
        }
    }
    // The nodes heatmap of the short-stack row is the one of the same render's counters.
    let short = rows.iter().find(|r| r.traversal == "short-stack").unwrap();
    let mut want = tiny_render(StackSize::Fixed(2));
    want.traversal = render::Traversal::ShortStack;
    let out = pipeline::render_with(&want, &mut |_| {}).unwrap();
    let counters = out.counters.expect("the interpreter's counters");
    let map = lalo_raytrace::heatmap::heatmap(&counters.visits, 12, 9).unwrap();
    let path = dir
        .path()
        .join("maps")
        .join(format!("{}_nodes.png", render::heatmap_stem(short)));
    let file = std::fs::File::open(&path).unwrap();
    let mut dec = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size()];
    let info = dec.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (map.width, map.height));
    buf.truncate(info.buffer_size());
    assert_eq!(buf, map.rgba);
}
