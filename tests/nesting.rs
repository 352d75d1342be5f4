//! The llvmpipe nesting guard (`backends/src/gpu/nesting.rs`) as a user meets it: `lalo run` on lavapipe
//! runs a shader whose `if`s nest 80 deep and gives the interpreter's outputs, and refuses one nested deeper
//! with the documented error, on the SPIR-V path (lalo's own SPIR-V) and on the WGSL path (the SPIR-V that
//! wgpu writes from it). Without the guard the deeper shaders run and give wrong outputs on lavapipe.
//!
//! On another adapter nothing is refused and the deep shaders must be right. Fails when no Vulkan adapter
//! is found, unless `LALO_SKIP_GPU_TESTS=1`.

use assert_cmd::Command;
use std::path::Path;
use std::sync::Mutex;

/// lavapipe uses every core: one GPU test at a time.
static GPU_LOCK: Mutex<()> = Mutex::new(());

/// The documented refusal, as `GpuError::NestingTooDeep` words it, for a shader nested `depth` deep.
fn refusal(depth: u32) -> [String; 3] {
    [
        format!("its `if`s nest {depth} deep"),
        "(Mesa's llvmpipe) keeps execution masks for only 80 nested `if`s".into(),
        "so the results would be wrong; refused".into(),
    ]
}

/// `lalo run FILE ARGS --backend B --random-inputs 1 --out-dir DIR`: success, stderr and the outputs' bytes.
fn run(file: &Path, args: &[&str], backend: &str, dir: &Path) -> (bool, String, Vec<Vec<u8>>) {
    let stem = file.file_stem().unwrap().to_string_lossy();
    let out_dir = dir.join(format!("{stem}-{backend}"));
    let out = Command::cargo_bin("lalo")
        .unwrap()
        .arg("run")
        .arg(file)
        .args(args)
        .args(["--backend", backend, "--random-inputs", "1", "--out-dir"])
        .arg(&out_dir)
        .output()
        .unwrap();
    let mut outputs = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&out_dir) {
        let mut paths: Vec<_> = entries.map(|e| e.unwrap().path()).collect();
        paths.sort();
        outputs = paths.iter().map(|p| std::fs::read(p).unwrap()).collect();
    }
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.success(), err, outputs)
}

/// Whether the GPU tests run here: an adapter exists, or the user opted out.
fn gpu_here() -> bool {
    let out = Command::cargo_bin("lalo")
        .unwrap()
        .arg("adapters")
        .output()
        .unwrap();
    if out.status.success() {
        return true;
    }
    let err = String::from_utf8_lossy(&out.stderr);
    if std::env::var("LALO_SKIP_GPU_TESTS").as_deref() == Ok("1") {
        eprintln!("skipping (LALO_SKIP_GPU_TESTS=1): {err}");
        return false;
    }
    panic!("`lalo adapters` found no Vulkan adapter (LALO_SKIP_GPU_TESTS=1 skips):\n{err}");
}

/// Runs `file` on the interpreter and on `backend`: at `shallow` the GPU must match the interpreter; at
/// `deep` (nested `depth` deep) lavapipe must refuse with the documented error and any other adapter match.
fn guarded(dir: &Path, args: &[&str], backend: &str, shallow: &Path, deep: (&Path, u32)) {
    let what = format!("{args:?} --backend {backend}");
    let (ok, err, want) = run(shallow, args, "interp", dir);
    assert!(ok && !want.is_empty(), "interpreter: {err}");
    let (ok, err, got) = run(shallow, args, backend, dir);
    assert!(ok, "{what}: the shallow kernel must run: {err}");
    assert!(
        got == want,
        "{what}: the shallow kernel differs from the interpreter"
    );
    // The run names its adapter: `wgsl on llvmpipe (LLVM ...) (Mesa ..., Cpu): ...`.
    let llvmpipe = err.contains(" on llvmpipe ");

    let (file, depth) = deep;
    let (_, err, want) = run(file, args, "interp", dir);
    assert!(!want.is_empty(), "interpreter: {err}");
    let (ok, err, got) = run(file, args, backend, dir);
    if llvmpipe {
        let same = if got == want { "match" } else { "differ from" };
        assert!(
            !ok,
            "{what}: llvmpipe ran a shader nested {depth} deep; its outputs {same} the interpreter's"
        );
        for says in refusal(depth) {
            assert!(err.contains(&says), "{what}: `{says}` not in: {err}");
        }
        assert!(got.is_empty(), "{what}: outputs written by a refused run");
    } else {
        assert!(ok && got == want, "{what}: {err}");
    }
}

/// The example histogram with `n` bins, sized as `lalo bench` sizes it.
fn histogram(dir: &Path, n: u32) -> std::path::PathBuf {
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/histogram.lalo"),
    )
    .unwrap();
    let (text, replaced) = lalo_bench::compile_time::substitute_size(&src, n);
    assert_eq!(replaced, 1);
    let path = dir.join(format!("histogram-{n}.lalo"));
    std::fs::write(&path, text).unwrap();
    path
}

const COND_TREE: [&str; 4] = ["--approach", "expand-tuples", "--variant", "cond-tree"];

#[test]
fn the_cond_tree_histogram_is_right_at_80_bins_and_refused_at_88_on_spirv() {
    let _one = GPU_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    if !gpu_here() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Its SPIR-V nests 79 deep at 80 bins and 87 deep at 88 (the runtime's count, in the error).
    let (h80, h88) = (histogram(dir.path(), 80), histogram(dir.path(), 88));
    guarded(dir.path(), &COND_TREE, "spv", &h80, (&h88, 87));
}

/// A kernel whose value is chosen by `depth` `if`s, each nested in the previous one's `else`.
fn if_chain(dir: &Path, depth: u32) -> std::path::PathBuf {
    let ifs: String = (0..depth)
        .map(|i| format!("if eq(b, {i}u) {{ {}u }} else {{ ", 7 * i + 3))
        .collect();
    let text = format!(
        "kernel chain dims(1) grid(64) {{\n  input data: [u32; 64];\n  output out: u32;\n  \
         let b = rem(data[global_id.x], {}u);\n  {ifs}0u{}\n}}\n",
        depth + 1,
        " }".repeat(depth as usize)
    );
    let path = dir.join(format!("chain-{depth}.lalo"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn an_if_chain_is_right_80_deep_and_refused_88_deep_on_wgsl_and_spirv() {
    let _one = GPU_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    if !gpu_here() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The histogram cannot take the WGSL path at these sizes: expand-tuples' variables exceed WGSL's 8 KiB.
    let (ok, err, _) = run(&histogram(dir.path(), 80), &COND_TREE, "wgsl", dir.path());
    assert!(!ok && err.contains("function-space"), "{err}");
    let (c80, c88) = (if_chain(dir.path(), 80), if_chain(dir.path(), 88));
    for backend in ["wgsl", "spv"] {
        guarded(dir.path(), &[], backend, &c80, (&c88, 88));
    }
}
