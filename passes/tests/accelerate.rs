//! The Accelerate model: every configuration is exact (interpreter outputs bit for bit), the passes run in
//! pipelines, and its work has the shape the seed's profile shows.

mod common;

use common::{observe, run};
use lalo_backends::inputs::random_inputs;
use lalo_ir::random::{random_module, RandomConfig};
use lalo_ir::text::{parse_module, print_module};
use lalo_ir::verify::{verify_module, Stage, VerifyOptions};
use lalo_ir::{Kernel, Module};
use lalo_passes::accelerate::{
    simplify_kernel, ModelOptions, Sharing, Stop, Substitution, Uses, Work,
};
use lalo_passes::{parse_pipeline, run_pipeline, RunOptions};

/// Accelerate's pipeline and each ablation.
fn configurations() -> Vec<(&'static str, ModelOptions)> {
    let a = ModelOptions::ACCELERATE;
    vec![
        ("accelerate", a),
        (
            "no-sharing",
            ModelOptions {
                sharing: Sharing::None,
                ..a
            },
        ),
        ("no-split", ModelOptions { split: false, ..a }),
        (
            "batched",
            ModelOptions {
                substitution: Substitution::Batched,
                ..a
            },
        ),
        (
            "cached-uses",
            ModelOptions {
                uses: Uses::Cached,
                ..a
            },
        ),
        (
            "cse",
            ModelOptions {
                sharing: Sharing::Cse,
                ..a
            },
        ),
        (
            "stop-neither",
            ModelOptions {
                stop: Stop::Neither,
                ..a
            },
        ),
    ]
}

fn grid_for(k: &Kernel) -> (u32, u32) {
    k.grid
        .default
        .unwrap_or(if k.grid.dims == 2 { (3, 2) } else { (6, 1) })
}

/// Simplifies every kernel of `m` with every configuration and compares outputs on random inputs.
fn assert_exact(m: &Module, what: &str, seeds: u64) {
    for (name, opts) in configurations() {
        // Unfolding a DAG can grow exponentially: past the limit the model refuses, which is not a bug.
        let opts = ModelOptions {
            node_limit: 200_000,
            ..opts
        };
        for k0 in &m.kernels {
            let k1 = match simplify_kernel(k0, &opts) {
                Ok((k1, _)) => k1,
                Err(e) if opts.sharing == Sharing::None && e.message.contains("limit") => continue,
                Err(e) => panic!("{what}, {name}: the model failed: {e}"),
            };
            let out = Module {
                kernels: vec![k1.clone()],
            };
            if let Err(e) = verify_module(
                &out,
                &VerifyOptions {
                    stage: Stage::Lowered,
                },
            ) {
                panic!("{what}, {name}: the result does not verify: {e:?}");
            }
            for seed in 0..seeds {
                let inputs = random_inputs(k0, seed, grid_for(k0));
                assert_eq!(
                    observe(run(k0, &inputs)),
                    observe(run(&k1, &inputs)),
                    "{what}, {name}, inputs {seed}: results differ\nbefore:\n{}\nafter:\n{}",
                    print_module(&Module {
                        kernels: vec![k0.clone()]
                    }),
                    print_module(&out)
                );
            }
        }
    }
}

fn example(name: &str) -> Module {
    let path = format!("{}/../examples/{name}.lalo", env!("CARGO_MANIFEST_DIR"));
    parse_module(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn lower(m: Module, variant: &str) -> Module {
    let p = parse_pipeline(&format!(
        "lower-locals(approach=expand-tuples,variant={variant})"
    ))
    .unwrap();
    run_pipeline(&p, m, &RunOptions::default(), &mut |_| {})
        .unwrap()
        .0
}

#[test]
fn every_configuration_keeps_the_examples_results_bit_for_bit() {
    for name in ["collatz", "image", "stack_dfs", "tuples"] {
        assert_exact(&example(name), name, 2);
    }
    assert_exact(&lower(example("stack_dfs"), "cond-tree"), "cond-tree", 1);
    let pile = parse_pipeline("lower-pile").unwrap();
    let m = run_pipeline(
        &pile,
        example("stack_dfs"),
        &RunOptions::default(),
        &mut |_| {},
    )
    .unwrap()
    .0;
    assert_exact(&m, "pile", 1);
}

#[test]
fn every_configuration_keeps_random_modules_results_bit_for_bit() {
    let cfg = RandomConfig::default();
    for seed in 0..60 {
        assert_exact(&random_module(seed, &cfg), &format!("seed {seed}"), 2);
    }
    let lowered = RandomConfig {
        lowered: true,
        ..RandomConfig::default()
    };
    for seed in 0..30 {
        assert_exact(
            &random_module(5_000 + seed, &lowered),
            &format!("lowered seed {seed}"),
            2,
        );
    }
}

fn work(m: &Module, opts: &ModelOptions) -> Work {
    simplify_kernel(&m.kernels[0], opts).unwrap().1
}

#[test]
fn splitting_and_per_let_substitution_are_what_costs() {
    let m = lower(example("stack_dfs"), "cond-tree");
    let a = work(&m, &ModelOptions::ACCELERATE);
    assert!(a.settled && a.iterations < 25, "{a}");
    assert!(a.splits > 0 && a.inlines > 0, "{a}");
    let batched = work(
        &m,
        &ModelOptions {
            substitution: Substitution::Batched,
            ..ModelOptions::ACCELERATE
        },
    );
    assert!(batched.rebuilds * 10 < a.rebuilds, "{batched} against {a}");
    let no_split = work(
        &m,
        &ModelOptions {
            split: false,
            ..ModelOptions::ACCELERATE
        },
    );
    assert!(no_split.inlines < a.inlines, "{no_split} against {a}");
    let cached = work(
        &m,
        &ModelOptions {
            uses: Uses::Cached,
            ..ModelOptions::ACCELERATE
        },
    );
    assert_eq!(cached.inlines, a.inlines, "{cached} against {a}");
}

#[test]
fn the_model_passes_run_in_pipelines() {
    let text = "lower-locals(approach=expand-tuples,variant=cond-tree),share(mode=accelerate),\
                split-tuple-lets,shrink(mode=accelerate),shrink(mode=batched,uses=cached),expand-sharing,\
                accelerate-simplify(sharing=cse,split=off,substitution=batched,uses=cached,max-iterations=3),\
                accelerate-simplify(stop=neither)";
    let p = parse_pipeline(text).unwrap();
    let m0 = example("stack_dfs");
    let (m1, _) = run_pipeline(&p, m0.clone(), &RunOptions::default(), &mut |_| {}).unwrap();
    let (k0, k1) = (&m0.kernels[0], &m1.kernels[0]);
    let inputs = random_inputs(k0, 1, grid_for(k0));
    assert_eq!(observe(run(k0, &inputs)), observe(run(k1, &inputs)));
    for bad in [
        "share(mode=lalo)",
        "shrink(mode=fast)",
        "accelerate-simplify(split=maybe)",
        "accelerate-simplify(max-iterations=0)",
        "accelerate-simplify(stop=both)",
    ] {
        assert!(parse_pipeline(bad).is_err(), "{bad}");
    }
}
