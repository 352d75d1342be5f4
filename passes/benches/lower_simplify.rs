//! Compile-time cost of each lowering plus `simplify` on the stack example, for stack sizes N.
//!
//! `cargo bench -p lalo-passes` prints one row per approach, variant and N: the median wall time of the
//! lowering and of the simplifier over `RUNS` runs (with min-max), node counts before lowering, after it
//! and after simplify, the simplifier's iterations, and its time per node of its input. Not a test: nothing
//! is asserted beyond the pipeline succeeding.

use lalo_ir::text::parse_module;
use lalo_ir::Module;
use lalo_passes::manager::{module_nodes, parse_pipeline};
use std::time::{Duration, Instant};

const RUNS: usize = 7;
const SIZES: [u32; 8] = [1, 2, 4, 8, 10, 16, 32, 64];
const APPROACHES: [&str; 6] = [
    "approach=expand-tuples,variant=linear",
    "approach=expand-tuples,variant=binary",
    "approach=expand-tuples,variant=cond-tree",
    "approach=global-stack,layout=thread-major",
    "approach=global-stack,layout=interleaved",
    "approach=vector-locals",
];

/// `examples/stack_dfs.lalo` with a stack of `n` entries.
fn stack_kernel(n: u32) -> Module {
    let src = include_str!("../../examples/stack_dfs.lalo")
        .replace("vec_fill<16>", &format!("vec_fill<{n}>"));
    parse_module(&src).expect("the stack example parses")
}

struct Stats {
    median: Duration,
    min: Duration,
    max: Duration,
}

fn stats(mut xs: Vec<Duration>) -> Stats {
    xs.sort();
    Stats {
        median: xs[xs.len() / 2],
        min: xs[0],
        max: xs[xs.len() - 1],
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() {
    // `cargo bench` passes `--bench`; a name filter may follow.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    println!(
        "| approach | N | lower ms (min-max) | simplify ms (min-max) | nodes source | nodes lowered | nodes simplified | iterations | simplify ns/node |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for approach in APPROACHES {
        if filter.as_deref().is_some_and(|f| !approach.contains(f)) {
            continue;
        }
        let lower = parse_pipeline(&format!("lower-locals({approach})")).expect("pipeline");
        let simplify = parse_pipeline("simplify").expect("pipeline");
        for n in SIZES {
            let source = stack_kernel(n);
            let (mut lower_t, mut simp_t) = (Vec::new(), Vec::new());
            let (mut lowered_nodes, mut simplified_nodes, mut iterations) = (0, 0, None);
            for _ in 0..RUNS {
                let m = source.clone();
                let t = Instant::now();
                let (m, _) = lower.passes[0].pass.run(m).expect("lowering");
                lower_t.push(t.elapsed());
                lowered_nodes = module_nodes(&m);
                let t = Instant::now();
                let (m, st) = simplify.passes[0].pass.run(m).expect("simplify");
                simp_t.push(t.elapsed());
                simplified_nodes = module_nodes(&m);
                iterations = st.iterations;
            }
            let (l, s) = (stats(lower_t), stats(simp_t));
            println!(
                "| {approach} | {n} | {:.3} ({:.3}-{:.3}) | {:.3} ({:.3}-{:.3}) | {} | {} | {} | {} | {:.0} |",
                ms(l.median),
                ms(l.min),
                ms(l.max),
                ms(s.median),
                ms(s.min),
                ms(s.max),
                module_nodes(&source),
                lowered_nodes,
                simplified_nodes,
                iterations.map_or("-".into(), |i| i.to_string()),
                s.median.as_secs_f64() * 1e9 / lowered_nodes.max(1) as f64,
            );
        }
    }
}
