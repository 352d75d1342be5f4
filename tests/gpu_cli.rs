//! `lalo run --backend wgsl|spv` against `--backend interp` on every example and lowering, loop fuel on the
//! GPU, and `lalo adapters`, as a user drives them.
//!
//! These tests fail when no Vulkan adapter is found, saying how to install lavapipe; set
//! `LALO_SKIP_GPU_TESTS=1` to skip them on a machine that cannot have one.

#[path = "../backends/tests/ulp/mod.rs"]
mod ulp;

use assert_cmd::Command;
use lalo_backends::gpu::INSTALL_HINT;
use lalo_passes::lower::Approach;
use std::path::Path;
use std::sync::Mutex;
use ulp::ulp_distance;

/// lavapipe uses every core: one GPU test at a time keeps the machine usable.
static GPU_LOCK: Mutex<()> = Mutex::new(());

/// No lowering (the source IR), then every lowering of the registry, as `--approach` / `--variant` flags.
fn approaches() -> Vec<Vec<&'static str>> {
    let flags = |a: Approach| match a.variant() {
        Some(v) => vec!["--approach", a.family(), "--variant", v],
        None => vec!["--approach", a.family()],
    };
    std::iter::once(Vec::new())
        .chain(Approach::ALL.map(flags))
        .collect()
}

const GPU_BACKENDS: [&str; 2] = ["wgsl", "spv"];

fn lalo() -> Command {
    Command::cargo_bin("lalo").unwrap()
}

fn example(name: &str) -> String {
    format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Runs `lalo ARGS`, returning (exit code, stdout, stderr).
fn lalo_run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = lalo().args(args).output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `body` with the GPU lock held when `lalo adapters` finds an adapter; fails the test when it does
/// not, unless the user opted out with `LALO_SKIP_GPU_TESTS=1`.
fn with_gpu(body: impl FnOnce()) {
    let _guard = GPU_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    let (code, _, err) = lalo_run(&["adapters"]);
    if code != Some(0) {
        if std::env::var("LALO_SKIP_GPU_TESTS").as_deref() == Ok("1") {
            eprintln!("skipping GPU CLI test (LALO_SKIP_GPU_TESTS=1): {err}");
            return;
        }
        panic!(
            "`lalo adapters` found no usable Vulkan adapter:\n{err}\n{INSTALL_HINT}\n\
             (set LALO_SKIP_GPU_TESTS=1 to skip the GPU tests)"
        );
    }
    body();
}

/// Runs `lalo run FILE ARGS --backend B` for `interp` and both GPU backends, and checks that each prints
/// the interpreter's summary lines (counts, FNV-1a checksums of the bits, first values).
fn same_summaries(file: &str, args: &[&str]) {
    let path = example(file);
    let run = |backend: &str| {
        let mut all = vec!["run", path.as_str(), "--backend", backend];
        all.extend_from_slice(args);
        let (code, out, err) = lalo_run(&all);
        assert_eq!(code, Some(0), "lalo {}: {err}", all.join(" "));
        out
    };
    let want = run("interp");
    assert!(want.contains("fnv1a 0x"), "{file} {args:?}: {want}");
    for backend in GPU_BACKENDS {
        let got = run(backend);
        assert_eq!(got, want, "{file} {args:?} --backend {backend}");
    }
}

#[test]
fn collatz_stack_dfs_and_tuples_match_the_interpreter_under_every_approach() {
    with_gpu(|| {
        for approach in &approaches() {
            same_summaries("collatz.lalo", approach);
            let mut stack_dfs = vec!["--random-inputs", "7"];
            stack_dfs.extend_from_slice(approach);
            same_summaries("stack_dfs.lalo", &stack_dfs);
            for kernel in ["classify", "swaps"] {
                let mut tuples = vec!["--kernel", kernel];
                tuples.extend_from_slice(approach);
                same_summaries("tuples.lalo", &tuples);
            }
        }
    });
}

/// Raw output buffers written by `--out-dir`, as little-endian words.
fn words(path: &Path) -> Vec<u32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn image_matches_the_interpreter_within_vulkans_division_and_fma_precision() {
    // `filtered` (f32) has a `div` and an `fma`, which Vulkan does not round correctly (docs/ir.md: within
    // 4 ULP); `bright` (u32) derives from it, so it must match exactly wherever `filtered` is bit-identical.
    with_gpu(|| {
        let dir = tempfile::tempdir().unwrap();
        let path = example("image.lalo");
        for (i, approach) in approaches().iter().enumerate() {
            let out_dir = |backend: &str| dir.path().join(format!("{i}-{backend}"));
            let run = |backend: &str| {
                let out = out_dir(backend);
                let mut all = vec!["run", path.as_str(), "--random-inputs", "3"];
                all.extend_from_slice(approach);
                all.extend(["--backend", backend, "--out-dir", out.to_str().unwrap()]);
                let (code, _, err) = lalo_run(&all);
                assert_eq!(code, Some(0), "lalo {}: {err}", all.join(" "));
                (
                    words(&out.join("filtered.bin")),
                    words(&out.join("bright.bin")),
                )
            };
            let (want_f, want_b) = run("interp");
            assert_eq!(want_f.len(), 64 * 32);
            for backend in GPU_BACKENDS {
                let (f, b) = run(backend);
                assert_eq!((f.len(), b.len()), (want_f.len(), want_b.len()));
                for j in 0..f.len() {
                    let (g, w) = (f[j], want_f[j]);
                    let nan = |x: u32| f32::from_bits(x).is_nan();
                    let close = g == w
                        || (nan(g) && nan(w))
                        || (!nan(g) && !nan(w) && ulp_distance(g, w) <= 4);
                    let what = format!("{approach:?} {backend} at {j}");
                    assert!(close, "{what}: filtered {g:#010x}, interpreter {w:#010x}");
                    if g == w {
                        assert_eq!(b[j], want_b[j], "{what}: bright");
                    }
                }
            }
        }
    });
}

/// Collatz steps of `n`, capped like examples/collatz.lalo.
fn collatz_steps(mut n: u32) -> u32 {
    let mut steps = 0;
    while n != 1 && steps < 1000 {
        n = if n.is_multiple_of(2) {
            n / 2
        } else {
            3 * n + 1
        };
        steps += 1;
    }
    steps
}

#[test]
fn fuel_five_on_collatz_fails_at_the_first_invocation_that_needs_more() {
    // Invocation x computes the steps of x + 1: 0, 1, 7, ... The first that needs more than 5 is (2, 0).
    let first = (0..1024u32).find(|&x| collatz_steps(x + 1) > 5).unwrap();
    let flagged = (0..1024u32).filter(|&x| collatz_steps(x + 1) > 5).count();
    assert_eq!(first, 2);
    with_gpu(|| {
        for backend in GPU_BACKENDS {
            let path = example("collatz.lalo");
            let (code, out, err) = lalo_run(&["run", &path, "--backend", backend, "--fuel", "5"]);
            assert_eq!(code, Some(1), "{backend}: {out}{err}");
            let want = format!("loop fuel exhausted at invocation ({first}, 0)");
            assert!(err.contains(&want), "{backend}: {err}");
            assert!(
                err.contains(&format!("({flagged} invocations flagged)")),
                "{backend}: {err}"
            );
            assert!(
                out.is_empty(),
                "{backend}: no summary after a failed run: {out}"
            );
            // With the fuel the longest chain needs (the cap of 1000), the run succeeds.
            let (code, _, err) = lalo_run(&["run", &path, "--backend", backend, "--fuel", "1000"]);
            assert_eq!(code, Some(0), "{backend}: {err}");
        }
    });
}

/// The adapters `lalo adapters` lists, as (name, device type) from its `INDEX: NAME (TYPE)` lines.
fn listed_adapters(out: &str) -> Vec<(String, String)> {
    out.lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
        .filter_map(|l| {
            let (_, rest) = l.split_once(": ")?;
            let (name, ty) = rest.rsplit_once(" (")?;
            Some((name.to_string(), ty.strip_suffix(')')?.to_string()))
        })
        .collect()
}

#[test]
fn adapters_lists_the_adapter_that_gpu_runs_use() {
    with_gpu(|| {
        let (code, out, err) = lalo_run(&["adapters"]);
        assert_eq!(code, Some(0), "{err}");
        let listed = listed_adapters(&out);
        assert!(
            !listed.is_empty(),
            "no adapter line ({INSTALL_HINT}):\n{out}"
        );
        for (name, ty) in &listed {
            assert!(!name.is_empty() && !ty.is_empty(), "{out}");
        }
        assert!(out.contains("SPIR-V passthrough: "), "{out}");
        // A GPU run names its adapter as `lalo adapters` does, whichever adapter the machine has.
        let path = example("collatz.lalo");
        let (code, _, err) = lalo_run(&["run", &path, "--backend", "wgsl"]);
        assert_eq!(code, Some(0), "{err}");
        let used = listed
            .iter()
            .find(|(name, ty)| {
                err.contains(&format!("wgsl on {name} (")) && err.contains(ty.as_str())
            })
            .unwrap_or_else(|| {
                panic!("the run's adapter is not among those listed:\n{err}\n{out}")
            });
        // With LALO_ADAPTER set to that name, the same adapter is chosen.
        let out2 = lalo()
            .args(["run", &path, "--backend", "spv"])
            .env("LALO_ADAPTER", &used.0)
            .output()
            .unwrap();
        let err2 = String::from_utf8_lossy(&out2.stderr);
        assert!(out2.status.success(), "{err2}");
        assert!(err2.contains(&format!("spv on {} (", used.0)), "{err2}");
    });
}
