//! The examples and random modules lowered by every approach, shared by the SPIR-V, WGSL and PTX tests.

use lalo_ir::random::{random_module, RandomConfig};
use lalo_ir::{Expr, Kernel, Module};
use lalo_passes::{parse_pipeline, run_pipeline, PipelineError, RunOptions};

/// One way to lower `vec`s: a label for snapshot names and the pipeline that does it.
#[derive(Clone, Copy, Debug)]
pub struct Lowering {
    /// `expand-tuples-binary`, `global-stack-interleaved`, `vector-locals`, ...
    pub label: &'static str,
    /// The pass pipeline, in the CLI's syntax.
    pub pipeline: &'static str,
}

impl Lowering {
    /// Whether this lowering writes a scratch stack in place (global-stack, workgroup-stack,
    /// hybrid/global), and so may reject a non-linear program.
    pub fn needs_linear(&self) -> bool {
        self.label.starts_with("global-stack")
            || self.label.starts_with("workgroup-stack")
            || self.label.ends_with("-global")
    }
}

/// Every approach with every variant and layout, each followed by the simplifier.
pub const LOWERINGS: [Lowering; 9] = [
    Lowering {
        label: "expand-tuples-linear",
        pipeline: "lower-locals(approach=expand-tuples,variant=linear),simplify",
    },
    Lowering {
        label: "expand-tuples-binary",
        pipeline: "lower-locals(approach=expand-tuples,variant=binary),simplify",
    },
    Lowering {
        label: "expand-tuples-cond-tree",
        pipeline: "lower-locals(approach=expand-tuples,variant=cond-tree),simplify",
    },
    Lowering {
        label: "global-stack-thread-major",
        pipeline: "lower-locals(approach=global-stack,layout=thread-major),simplify",
    },
    Lowering {
        label: "global-stack-interleaved",
        pipeline: "lower-locals(approach=global-stack,layout=interleaved),simplify",
    },
    Lowering {
        label: "vector-locals",
        pipeline: "lower-locals(approach=vector-locals),simplify",
    },
    Lowering {
        label: "workgroup-stack",
        pipeline: "lower-locals(approach=workgroup-stack),simplify",
    },
    Lowering {
        label: "hybrid-4-local",
        pipeline: "lower-locals(approach=hybrid,k=4,spill=local),simplify",
    },
    Lowering {
        label: "hybrid-4-global",
        pipeline: "lower-locals(approach=hybrid,k=4,spill=global),simplify",
    },
];

/// [`LOWERINGS`] is the lowering registry, in its order (each entry adds a snapshot label).
#[test]
fn the_lowerings_are_the_registrys() {
    let registry: Vec<String> = lalo_passes::lower::Approach::ALL
        .iter()
        .map(|a| a.pipeline(lalo_ir::BoundsPolicy::Restrict).to_string())
        .collect();
    let here: Vec<&str> = LOWERINGS.iter().map(|l| l.pipeline).collect();
    assert_eq!(here, registry, "add the new lowering to LOWERINGS");
}

/// The lowering called `label`.
pub fn lowering(label: &str) -> Lowering {
    *LOWERINGS
        .iter()
        .find(|l| l.label == label)
        .unwrap_or_else(|| panic!("no lowering {label}"))
}

/// Runs the pipeline of `l` on `m`.
pub fn lower(m: &Module, l: &Lowering) -> Result<Module, PipelineError> {
    let pipeline = parse_pipeline(l.pipeline).unwrap_or_else(|e| panic!("{}: {e:?}", l.pipeline));
    run_pipeline(&pipeline, m.clone(), &RunOptions::default(), &mut |_| {}).map(|(m, _)| m)
}

#[path = "../examples/mod.rs"]
mod examples;
pub use examples::{example_modules, parse};

/// The example kernel called `name` (kernel names are unique across the examples).
pub fn example(name: &str) -> Kernel {
    example_modules()
        .into_iter()
        .flat_map(|(_, m)| m.kernels)
        .find(|k| k.name == name)
        .unwrap_or_else(|| panic!("no example kernel {name}"))
}

/// The example kernel `name` lowered by `label`.
pub fn lowered_example(name: &str, label: &str) -> Kernel {
    let m = Module {
        kernels: vec![example(name)],
    };
    let l = lowering(label);
    lower(&m, &l)
        .unwrap_or_else(|e| panic!("{name} under {label}: {e:?}"))
        .kernels
        .remove(0)
}

/// Every example kernel under every lowering, as `(kernel name, lowering, lowered kernel)`. Every
/// lowering must accept every example.
pub fn lowered_examples() -> Vec<(String, Lowering, Kernel)> {
    let mut out = Vec::new();
    for (stem, m) in example_modules() {
        for l in LOWERINGS {
            let lowered = lower(&m, &l)
                .unwrap_or_else(|e| panic!("examples/{stem}.lalo under {}: {e:?}", l.label));
            assert_eq!(lowered.kernels.len(), m.kernels.len());
            for k in lowered.kernels {
                out.push((k.name.clone(), l, k));
            }
        }
    }
    out
}

/// What lowering `count` random modules by each approach gave.
pub struct RandomLowered {
    /// `(seed, lowering, lowered kernel)` for every module a lowering accepted.
    pub kernels: Vec<(u64, Lowering, Kernel)>,
    /// Modules that global-stack rejected (non-linear), per global-stack lowering.
    pub rejected: usize,
}

/// Lowers `count` random source modules (vectors up to `max_vec_len`) by every lowering. Only
/// global-stack may reject a module, and only with a pass error; any other failure fails the test.
pub fn random_lowered(count: u64, max_vec_len: u32) -> RandomLowered {
    let cfg = RandomConfig {
        max_vec_len,
        kernels: 1,
        ..RandomConfig::default()
    };
    let mut kernels = Vec::new();
    let mut rejected = 0;
    for seed in 0..count {
        let m = random_module(seed, &cfg);
        for l in LOWERINGS {
            match lower(&m, &l) {
                Ok(lowered) => kernels.extend(lowered.kernels.into_iter().map(|k| (seed, l, k))),
                Err(PipelineError::Pass(e)) if l.needs_linear() => {
                    assert!(
                        e.message.contains("vec value"),
                        "seed {seed}, {}: {}",
                        l.label,
                        e.message
                    );
                    rejected += 1;
                }
                Err(e) => panic!("seed {seed}, {}: {e:?}", l.label),
            }
        }
    }
    RandomLowered { kernels, rejected }
}

/// A loop that stores through a token made before it (refused by both emitters, at 7:13).
pub const TOKEN_FROM_OUTSIDE_LOOP: &str = "
kernel outside dims(1) {
  scratch: [u32; 2];
  output o: u32;
  let t0 = token_start;
  let r = while s = (0u, 0u) { lt(s.0, 2u) } do {
    let t = scratch_store(t0, s.0, s.0);
    (add(s.0, 1u), add(s.1, scratch_load<u32>(t, 0u)))
  };
  r.1
}";

/// [`TOKEN_FROM_OUTSIDE_LOOP`] with the token carried in the loop's state instead, which both emitters accept.
pub fn token_carried_by_loop() -> String {
    TOKEN_FROM_OUTSIDE_LOOP
        .replace("while s = (0u, 0u)", "while s = (0u, 0u, t0)")
        .replace("scratch_store(t0,", "scratch_store(s.2,")
        .replace(
            "scratch_load<u32>(t, 0u)))",
            "scratch_load<u32>(t, 0u)), t)",
        )
}

/// Nodes of `k` reachable from its body for which `pred` holds.
pub fn count_nodes(k: &Kernel, pred: impl Fn(&Expr) -> bool) -> usize {
    k.reachable()
        .into_iter()
        .filter(|&e| pred(k.expr(e)))
        .count()
}
