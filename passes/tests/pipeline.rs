//! The pass manager: pipeline parse errors with their columns, verification after a broken pass, printing
//! after each pass and the timing table.

use lalo_ir::text::{parse_module, print_module};
use lalo_ir::verify::Stage;
use lalo_ir::{BoundsPolicy, Expr, Literal, Module};
use lalo_passes::manager::{
    format_timings, parse_pipeline, parse_pipeline_with, registry, run_pipeline, PassTiming,
    PipelineError, RunOptions,
};
use lalo_passes::{Approach, Pass, PassError, PassInfo, PassOptions, PassStats, SIMPLIFY};
use std::time::Duration;

#[track_caller]
fn syntax_error(text: &str) -> (usize, String) {
    match parse_pipeline(text) {
        Err(PipelineError::Syntax { column, message }) => (column, message),
        Err(e) => panic!("`{text}`: not a syntax error: {e}"),
        Ok(p) => panic!("`{text}` parsed as {p}"),
    }
}

#[test]
fn good_pipelines_parse_and_print_back() {
    let text = " lower-locals( approach = expand-tuples , variant=linear ) , simplify ";
    let p = parse_pipeline(text).unwrap();
    assert_eq!(p.passes.len(), 2);
    assert_eq!(p.passes[0].column, 2);
    assert_eq!(p.passes[1].column, text.find("simplify").unwrap() + 1);
    assert_eq!(
        p.to_string(),
        "lower-locals(approach=expand-tuples,variant=linear),simplify"
    );
    let again = parse_pipeline(&p.to_string()).unwrap();
    assert_eq!(again.to_string(), p.to_string());
    assert!(parse_pipeline("simplify(max-iterations=3)").is_ok());
    assert!(parse_pipeline("simplify()").is_ok());
}

#[test]
fn the_registry_lists_lower_locals_and_simplify() {
    let names: Vec<&str> = registry().iter().map(|p| p.name).collect();
    assert!(names.contains(&"lower-locals"), "{names:?}");
    assert!(names.contains(&"simplify"), "{names:?}");
    for p in registry() {
        assert!(!p.description.is_empty(), "{} has no description", p.name);
    }
}

#[test]
fn an_unknown_pass_lists_the_known_ones() {
    let (column, message) = syntax_error("simplify,nonsense");
    assert_eq!(column, 10);
    assert!(
        message.starts_with("unknown pass `nonsense`; known passes: "),
        "{message}"
    );
    for p in registry() {
        assert!(message.contains(p.name), "{message}");
    }
}

#[test]
fn an_unknown_option_lists_the_pass_options() {
    let (column, message) = syntax_error("simplify(max-iters=3)");
    assert_eq!(column, 10);
    assert_eq!(
        message,
        "unknown option `max-iters` of pass `simplify`; `simplify` accepts: max-iterations"
    );
}

#[test]
fn a_bad_value_lists_the_accepted_ones() {
    let (column, message) = syntax_error("lower-locals(approach=stack)");
    assert_eq!(column, 23);
    assert_eq!(
        message,
        "bad value `stack` for option `approach` of `lower-locals`; accepted values: expand-tuples, \
         global-stack, vector-locals, workgroup-stack, hybrid"
    );
    // A value the pass itself rejects is reported at the pass.
    let (column, message) = syntax_error("simplify,simplify(max-iterations=0)");
    assert_eq!(column, 10);
    assert!(
        message.contains("max-iterations must be a positive integer, not `0`"),
        "{message}"
    );
}

#[test]
fn a_missing_paren_points_at_the_end() {
    let (column, message) = syntax_error("simplify(max-iterations=3");
    assert_eq!(column, 26);
    assert_eq!(
        message,
        "missing `)` to close the options of `simplify` opened at column 9"
    );
    let (column, _) = syntax_error("simplify(max-iterations=3 simplify");
    assert_eq!(column, 27);
}

#[test]
fn an_empty_pipeline_is_an_error() {
    for text in ["", "   "] {
        let (column, message) = syntax_error(text);
        assert_eq!(column, 1);
        assert!(message.starts_with("empty pipeline"), "{message}");
    }
    let (column, message) = syntax_error("simplify,");
    assert_eq!(
        (column, message.as_str()),
        (10, "expected a pass name after `,`")
    );
    let (column, message) = syntax_error("simplify simplify");
    assert_eq!(
        (column, message.as_str()),
        (10, "expected `,` between passes, found `s`")
    );
}

#[test]
fn a_lowering_applied_twice_is_an_error() {
    let (column, message) = syntax_error(
        "lower-locals(approach=global-stack),simplify,lower-locals(approach=vector-locals)",
    );
    assert_eq!(column, 46);
    assert_eq!(
        message,
        "`lower-locals` is a lowering and may appear only once in a pipeline (it is already at column 1)"
    );
    // simplify may repeat.
    assert!(parse_pipeline("simplify,simplify").is_ok());
}

#[test]
fn errors_render_with_a_caret_under_the_column() {
    let text = "simplify,nonsense";
    let e = parse_pipeline(text).unwrap_err();
    let rendered = e.render(text);
    let lines: Vec<&str> = rendered.lines().collect();
    assert!(
        lines[0].starts_with("pipeline, column 10: unknown pass"),
        "{rendered}"
    );
    assert_eq!(lines[1], "  simplify,nonsense");
    assert_eq!(lines[2], "           ^");
}

// ---- running ----

const KERNEL: &str = "kernel k dims(1) grid(4) {
  param p: u32;
  output o: u32;
  let a = add(2u, 3u);
  let unused = mul($p, 7u);
  add($p, a)
}";

fn module() -> Module {
    parse_module(KERNEL).unwrap()
}

/// A pass that breaks the module: it replaces the body by a `bool`, which does not match the `u32` output.
struct Breaker;

static BREAKER: PassInfo = PassInfo {
    name: "break-types",
    description: "test only: leaves a type error behind",
    options: &[],
    create: |_| Ok(Box::new(Breaker)),
};

impl Pass for Breaker {
    fn info(&self) -> &'static PassInfo {
        &BREAKER
    }

    fn run(&self, mut m: Module) -> Result<(Module, PassStats), PassError> {
        for k in &mut m.kernels {
            k.body = k.add(Expr::Const(Literal::Bool(true)));
        }
        Ok((m, PassStats::default()))
    }
}

/// A pass that claims `NoVecs` but leaves a vector behind.
struct KeepsVecs;

static KEEPS_VECS: PassInfo = PassInfo {
    name: "fake-lowering",
    description: "test only: promises no vectors and keeps them",
    options: &[],
    create: |_| Ok(Box::new(KeepsVecs)),
};

impl Pass for KeepsVecs {
    fn info(&self) -> &'static PassInfo {
        &KEEPS_VECS
    }

    fn run(&self, m: Module) -> Result<(Module, PassStats), PassError> {
        Ok((m, PassStats::default()))
    }

    fn stage_after(&self) -> Option<Stage> {
        Some(Stage::NoVecs)
    }
}

#[test]
fn verify_each_catches_a_broken_pass() {
    let p = parse_pipeline_with("simplify,break-types", &[&SIMPLIFY, &BREAKER]).unwrap();
    let opts = RunOptions {
        verify_each: true,
        ..RunOptions::default()
    };
    let err = run_pipeline(&p, module(), &opts, &mut |_| {}).unwrap_err();
    let PipelineError::VerifyAfter { pass, errors, .. } = &err else {
        panic!("not a verification error: {err}")
    };
    assert_eq!(pass, "break-types");
    assert!(!errors.is_empty());
    assert!(
        err.to_string()
            .contains("after pass `break-types`, a bug in that pass"),
        "{err}"
    );
}

#[test]
fn verify_each_checks_the_stage_a_pass_promises() {
    let src = "kernel k dims(1) grid(4) {
  output o: u32;
  vec_index(vec_fill<4>(1u), global_id.x)
}";
    let p = parse_pipeline_with("fake-lowering", &[&KEEPS_VECS]).unwrap();
    let opts = RunOptions {
        verify_each: true,
        ..RunOptions::default()
    };
    let err = run_pipeline(&p, parse_module(src).unwrap(), &opts, &mut |_| {}).unwrap_err();
    let PipelineError::VerifyAfter { pass, stage, .. } = &err else {
        panic!("not a verification error: {err}")
    };
    assert_eq!((pass.as_str(), *stage), ("fake-lowering", Stage::NoVecs));
}

#[test]
fn an_invalid_input_is_rejected_before_any_pass() {
    let mut m = module();
    m.kernels[0].body = m.kernels[0].add(Expr::Const(Literal::I32(1)));
    let text = "simplify";
    let p = parse_pipeline(text).unwrap();
    let err = run_pipeline(&p, m, &RunOptions::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, PipelineError::InvalidInput { .. }), "{err}");
}

#[test]
fn print_after_all_prints_each_pass_with_its_notes() {
    let p = parse_pipeline("simplify,simplify(max-iterations=2)").unwrap();
    let mut printed = Vec::new();
    let opts = RunOptions {
        print_after_all: true,
        ..RunOptions::default()
    };
    let (m, _) = run_pipeline(&p, module(), &opts, &mut |s| printed.push(s.to_string())).unwrap();
    assert_eq!(printed.len(), 2);
    assert!(
        printed[0].starts_with("// after simplify\n// note: kernel `k`: fixpoint after"),
        "{}",
        printed[0]
    );
    assert!(
        printed[1].starts_with("// after simplify(max-iterations=2)\n"),
        "{}",
        printed[1]
    );
    // The IR printed is the module's, and it reads back.
    assert!(printed[1].ends_with(&print_module(&m)));
    let reread = parse_module(&printed[1]).unwrap();
    assert!(lalo_ir::eq::modules_equal(&reread, &m));
    // `let a = 5u` was folded and inlined, the unused let dropped.
    assert!(
        print_module(&m).contains("add($p, 5u)"),
        "{}",
        print_module(&m)
    );
}

#[test]
fn time_passes_records_nodes_iterations_and_prints_a_table() {
    let p = parse_pipeline("simplify").unwrap();
    let mut printed = String::new();
    let opts = RunOptions {
        time_passes: true,
        ..RunOptions::default()
    };
    let before = module().kernels[0].reachable_nodes();
    let (m, timings) = run_pipeline(&p, module(), &opts, &mut |s| printed.push_str(s)).unwrap();
    assert_eq!(timings.len(), 1);
    let t = &timings[0];
    assert_eq!(t.pass, "simplify");
    assert_eq!(t.nodes_before, before);
    assert_eq!(t.nodes_after, m.kernels[0].reachable_nodes());
    // add($p, 5u): three nodes.
    assert_eq!(t.nodes_after, 3);
    assert!(t.iterations.is_some_and(|n| n >= 2), "{t:?}");
    assert_eq!(printed, format_timings(&timings));
}

#[test]
fn the_timing_table_has_one_row_per_pass_and_a_total() {
    let rows = [
        PassTiming {
            pass: "lower-locals(approach=expand-tuples)".into(),
            wall: Duration::from_micros(1500),
            nodes_before: 120,
            nodes_after: 480,
            iterations: None,
            notes: vec![],
        },
        PassTiming {
            pass: "simplify".into(),
            wall: Duration::from_micros(250),
            nodes_before: 480,
            nodes_after: 300,
            iterations: Some(3),
            notes: vec!["kernel `k`: fixpoint after 3 iterations (fold 2)".into()],
        },
    ];
    let table = format_timings(&rows);
    let lines: Vec<Vec<&str>> = table
        .lines()
        .map(|l| l.split_whitespace().collect())
        .collect();
    assert_eq!(lines.len(), 4, "{table}");
    assert_eq!(
        lines[0],
        [
            "pass",
            "wall",
            "ms",
            "nodes",
            "before",
            "nodes",
            "after",
            "iterations",
            "notes"
        ]
    );
    assert_eq!(
        lines[1],
        [
            "lower-locals(approach=expand-tuples)",
            "1.500",
            "120",
            "480",
            "-",
            "-"
        ]
    );
    assert_eq!(&lines[2][..5], ["simplify", "0.250", "480", "300", "3"]);
    assert_eq!(
        lines[2][5..].join(" "),
        "kernel `k`: fixpoint after 3 iterations (fold 2)"
    );
    assert_eq!(lines[3], ["total", "1.750"]);
}

#[test]
fn options_reach_the_pass() {
    let p = parse_pipeline("simplify(max-iterations=1)").unwrap();
    let (_, timings) = run_pipeline(&p, module(), &RunOptions::default(), &mut |_| {}).unwrap();
    assert_eq!(timings[0].iterations, Some(1));
    assert_eq!(p.passes[0].options, {
        let mut o = PassOptions::default();
        o.0.insert("max-iterations".into(), "1".into());
        o
    });
}

#[test]
fn every_lowering_then_simplify_keeps_the_stack_example_exact() {
    use lalo_backends::inputs::random_inputs;
    use lalo_backends::interp::{run_kernel, InterpOptions};
    let src = std::fs::read_to_string(format!(
        "{}/../examples/stack_dfs.lalo",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let source = parse_module(&src).unwrap();
    let k0 = &source.kernels[0];
    let inputs = random_inputs(k0, 3, (64, 1));
    let want = run_kernel(k0, &inputs, &InterpOptions::default()).unwrap();
    for approach in Approach::ALL {
        let p = approach.pipeline(BoundsPolicy::Restrict);
        let opts = RunOptions {
            verify_each: true,
            ..RunOptions::default()
        };
        let (m, timings) = run_pipeline(&p, source.clone(), &opts, &mut |_| {})
            .unwrap_or_else(|e| panic!("{approach}: {e}"));
        assert_eq!(timings.len(), 2);
        let got = run_kernel(&m.kernels[0], &inputs, &InterpOptions::default()).unwrap();
        assert_eq!(got, want, "{approach}\n{}", print_module(&m));
    }
}
