//! The `lalo` command line as a user drives it: exit codes, messages, files written.

use assert_cmd::Command;

fn lalo() -> Command {
    Command::cargo_bin("lalo").unwrap()
}

fn example(name: &str) -> String {
    format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs `cmd`, checking that it exits 1 with `says` in its standard error; `what` leads the failure
/// messages.
fn assert_refused(cmd: &mut Command, what: &str, says: &str) {
    let out = cmd.output().unwrap();
    let err = stderr_of(&out);
    assert_eq!(out.status.code(), Some(1), "{what}: {err}");
    assert!(err.contains(says), "{what}: `{says}` missing from {err}");
}

#[test]
fn help_lists_every_subcommand() {
    let out = lalo().arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for cmd in ["check", "dump-ir", "run", "render"] {
        assert!(text.contains(cmd), "`{cmd}` missing from --help:\n{text}");
    }
}

#[test]
fn check_accepts_every_example() {
    let files: Vec<String> = [
        "stack_dfs.lalo",
        "collatz.lalo",
        "tuples.lalo",
        "image.lalo",
    ]
    .iter()
    .map(|f| example(f))
    .collect();
    let out = lalo().arg("check").args(&files).output().unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).matches(": ok").count(),
        4
    );
}

#[test]
fn check_reports_a_type_error_with_file_line_and_column_and_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.lalo");
    std::fs::write(
        &path,
        "kernel k dims(1) grid(4) {\n  output o: u32;\n  add(global_id.x, 1.5)\n}\n",
    )
    .unwrap();
    let out = lalo().arg("check").arg(&path).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr_of(&out);
    assert!(err.contains("bad.lalo:3:3"), "{err}");
    assert!(err.contains("u32") && err.contains("f32"), "{err}");
    assert!(err.contains('^'), "a caret snippet: {err}");
}

#[test]
fn check_of_a_missing_file_says_so() {
    let out = lalo()
        .args(["check", "no/such/file.lalo"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr_of(&out);
    assert!(err.contains("cannot read `no/such/file.lalo`"), "{err}");
}

#[test]
fn dump_ir_of_the_dump_is_the_same_text() {
    for f in [
        "stack_dfs.lalo",
        "collatz.lalo",
        "tuples.lalo",
        "image.lalo",
    ] {
        let first = lalo().arg("dump-ir").arg(example(f)).output().unwrap();
        assert!(first.status.success(), "{}", stderr_of(&first));
        let second = lalo()
            .args(["dump-ir", "-"])
            .write_stdin(first.stdout.clone())
            .output()
            .unwrap();
        assert!(second.status.success(), "{}", stderr_of(&second));
        assert_eq!(
            String::from_utf8_lossy(&first.stdout),
            String::from_utf8_lossy(&second.stdout),
            "{f}"
        );
    }
}

#[test]
fn run_writes_outputs_as_little_endian_files_and_summarises_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = lalo()
        .args(["run", &example("collatz.lalo"), "--grid", "8", "--out-dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let bytes = std::fs::read(dir.path().join("steps.bin")).unwrap();
    let steps: Vec<u32> = bytes
        .chunks(4)
        .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    // Steps to reach 1 from 1..=8, counted by hand.
    assert_eq!(steps, [0, 1, 7, 2, 5, 8, 16, 3]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.starts_with("steps: 8 x u32, fnv1a 0x"), "{stdout}");
    assert!(stdout.contains("[0, 1, 7, 2, 5, 8, 16, 3]"), "{stdout}");
}

#[test]
fn run_with_random_inputs_is_deterministic_and_needs_inputs_otherwise() {
    let run = |seed: &str| {
        let out = lalo()
            .args(["run", &example("image.lalo"), "--random-inputs", seed])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    assert_eq!(run("7"), run("7"));
    assert_ne!(run("7"), run("8"));
    assert_refused(
        lalo().args(["run", &example("image.lalo")]),
        "",
        "parameter `scale: f32` needs a value",
    );
}

#[test]
fn the_simt_model_says_where_each_profiles_registers_come_from() {
    let knn = example("knn.lalo");
    let simt = ["run", &knn, "--random-inputs", "1", "--backend", "simt"];
    let run = |extra: &[&str]| {
        let out = lalo().args(simt).args(extra).output().unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        (
            String::from_utf8_lossy(&out.stdout).into_owned(),
            stderr_of(&out),
        )
    };
    // ptxas (scripts/setup-ptxas) is the default; the outputs do not depend on it.
    let (out, err) = run(&[]);
    for sm in ["sm_86", "sm_90"] {
        assert!(
            err.contains(&format!("registers from ptxas for {sm}")),
            "{err}"
        );
    }
    assert_eq!(err.matches("registers_source: ptxas").count(), 2, "{err}");
    // ptxas's SASS weighted by the model's statement counts, beside the model's own count.
    assert_eq!(err.matches("ptxas's SASS for sm_").count(), 2, "{err}");
    assert!(err.contains("warp instructions (model "), "{err}");
    let (estimated, err) = run(&["--simt-registers", "estimate"]);
    assert_eq!(out, estimated);
    assert_eq!(
        err.matches("registers_source: estimate").count(),
        2,
        "{err}"
    );
    assert_refused(
        lalo().args(simt).args(["--simt-registers", "nvcc"]),
        "--simt-registers nvcc",
        "unknown register source `nvcc`",
    );
}

#[test]
fn run_with_explicit_params_and_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let image: Vec<u8> = (0..64 * 32)
        .flat_map(|i| (i as f32).to_le_bytes())
        .collect();
    let input = dir.path().join("image.bin");
    std::fs::write(&input, image).unwrap();
    let out = lalo()
        .args([
            "run",
            &example("image.lalo"),
            "--param",
            "scale=2.0",
            "--param",
            "bias=-0.0",
        ])
        .arg("--input")
        .arg(format!("image={}", input.display()))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    // Pixel 1 of row 0: (0 + 1 + 2) / 3 * 2 - 0 = 2.
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("filtered: 2048 x f32"), "{stdout}");
    assert!(stdout.contains("[0.6666667, 2.0, 4.0"), "{stdout}");
}

#[test]
fn run_reports_exhausted_fuel_naming_the_loop_and_invocation() {
    let out = lalo()
        .args([
            "run",
            &example("collatz.lalo"),
            "--grid",
            "4",
            "--fuel",
            "5",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr_of(&out);
    assert!(err.contains("fuel") && err.contains("`while s`"), "{err}");
    assert!(
        err.contains("(2, 0)"),
        "x = 2 (n = 3) is the first to need more than 5 steps: {err}"
    );
}

#[test]
fn run_rejects_unknown_kernel_grid_and_backend() {
    let cases: [(&[&str], &str); 11] = [
        (&["--kernel", "nope"], "no kernel `nope`"),
        (&["--grid", "0"], "bad --grid"),
        (&["--grid", "4x2"], "1D grid"),
        (
            &["--backend", "metal"],
            "unknown backend `metal`: wgsl, spv, interp, native, simt or cuda",
        ),
        (
            &["--bounds", "loose"],
            "unknown bounds policy `loose`: restrict, read-zero-skip-write or unchecked",
        ),
        (
            &["--approach", "unroll"],
            "unknown approach `unroll`: expand-tuples, global-stack, vector-locals, workgroup-stack, hybrid, auto or tune",
        ),
        (&["--variant", "binary"], "--variant needs --approach"),
        (
            &["--approach", "expand-tuples", "--variant", "interleaved"],
            "expand-tuples has no variant `interleaved`: linear, binary or cond-tree",
        ),
        (
            &["--approach", "vector-locals", "--variant", "binary"],
            "vector-locals has no variants (got `binary`)",
        ),
        (
            &["--approach", "expand-tuples", "--hybrid-k", "2"],
            "--hybrid-k needs --approach hybrid",
        ),
        (
            &["--approach", "hybrid", "--hybrid-k", "17"],
            "hybrid's k must be 1 to 16 (got `17`)",
        ),
    ];
    for (args, expected) in cases {
        assert_refused(
            lalo().args(["run", &example("collatz.lalo")]).args(args),
            &format!("{args:?}"),
            expected,
        );
    }
}

#[test]
fn a_module_with_several_kernels_needs_kernel() {
    assert_refused(
        lalo().args(["run", &example("tuples.lalo")]),
        "",
        "--kernel",
    );
    let out = lalo()
        .args(["run", &example("tuples.lalo"), "--kernel", "swaps"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
}

#[test]
fn lowered_output_of_opt_checks_and_runs_like_the_source() {
    let dir = tempfile::tempdir().unwrap();
    let source_run = lalo()
        .args(["run", &example("stack_dfs.lalo"), "--random-inputs", "3"])
        .output()
        .unwrap();
    assert!(source_run.status.success(), "{}", stderr_of(&source_run));
    for pipeline in [
        "lower-locals(approach=global-stack,layout=interleaved),simplify",
        "lower-locals(approach=expand-tuples,variant=cond-tree),simplify",
        "lower-locals(approach=vector-locals)",
    ] {
        let lowered = dir.path().join("lowered.lalo");
        let out = lalo()
            .args([
                "opt",
                &example("stack_dfs.lalo"),
                "--passes",
                pipeline,
                "-o",
            ])
            .arg(&lowered)
            .output()
            .unwrap();
        assert!(out.status.success(), "{pipeline}: {}", stderr_of(&out));
        let check = lalo().arg("check").arg(&lowered).output().unwrap();
        assert!(check.status.success(), "{pipeline}: {}", stderr_of(&check));
        let run = lalo()
            .arg("run")
            .arg(&lowered)
            .args(["--random-inputs", "3"])
            .output()
            .unwrap();
        assert!(run.status.success(), "{pipeline}: {}", stderr_of(&run));
        assert_eq!(run.stdout, source_run.stdout, "{pipeline}");
    }
}

#[test]
fn opt_time_passes_prints_one_table_and_bad_pipelines_exit_1() {
    let out = lalo()
        .args([
            "opt",
            &example("stack_dfs.lalo"),
            "--passes",
            "lower-locals(approach=expand-tuples,variant=linear),simplify",
            "--time-passes",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let err = stderr_of(&out);
    assert_eq!(err.matches("nodes before").count(), 1, "{err}");
    assert!(err.contains("simplify") && err.contains("total"), "{err}");
    for (pipeline, expected) in [
        ("nonsense", "unknown pass `nonsense`"),
        ("lower-locals(approach=vector)", "bad value `vector`"),
        (
            "lower-locals(approach=vector-locals),lower-locals(approach=global-stack)",
            "may appear only once",
        ),
    ] {
        assert_refused(
            lalo().args(["opt", &example("collatz.lalo"), "--passes", pipeline]),
            pipeline,
            expected,
        );
    }
}

#[test]
fn compile_writes_valid_spirv_and_infers_the_format_from_the_extension() {
    let dir = tempfile::tempdir().unwrap();
    let spv = dir.path().join("k.spv");
    let out = lalo()
        .args([
            "compile",
            &example("stack_dfs.lalo"),
            "--approach",
            "vector-locals",
            "-o",
        ])
        .arg(&spv)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let bytes = std::fs::read(&spv).unwrap();
    assert_eq!(
        &bytes[..4],
        &0x0723_0203u32.to_le_bytes(),
        "SPIR-V magic number"
    );
    let val = std::process::Command::new("spirv-val")
        .args(["--target-env", "vulkan1.1"])
        .arg(&spv)
        .output()
        .expect(
            "spirv-val (Debian spirv-tools) must be installed: scripts/setup-debian installs it",
        );
    assert!(
        val.status.success(),
        "{}",
        String::from_utf8_lossy(&val.stderr)
    );
    let asm = lalo()
        .args([
            "compile",
            &example("stack_dfs.lalo"),
            "--approach",
            "vector-locals",
            "--emit",
            "spvasm",
        ])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&asm.stdout).contains("OpLoopMerge"));
    let wgsl = lalo()
        .args(["compile", &example("collatz.lalo"), "--emit", "wgsl"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&wgsl.stdout).contains("@compute"));
    let binary_to_terminal = lalo()
        .args(["compile", &example("collatz.lalo"), "--emit", "spv"])
        .output()
        .unwrap();
    assert_eq!(binary_to_terminal.status.code(), Some(1));
    assert!(stderr_of(&binary_to_terminal).contains("-o OUT.spv"));
}

#[test]
fn compile_names_the_formats_it_knows() {
    let dir = tempfile::tempdir().unwrap();
    for (args, expected) in [
        (
            vec!["--emit", "metal"],
            "unknown output format `metal`: spv, spvasm, wgsl, ptx, llvm, cubin, sass, ir, structured, clif or asm",
        ),
        (
            vec!["-o", "k.txt"],
            "unknown output format `txt`: spv, spvasm, wgsl, ptx, llvm, cubin, sass, ir, structured, clif or asm",
        ),
        (
            vec!["--bounds", "wrap"],
            "unknown bounds policy `wrap`: restrict, read-zero-skip-write or unchecked",
        ),
    ] {
        assert_refused(
            lalo()
                .current_dir(dir.path())
                .args(["compile", &example("collatz.lalo")])
                .args(&args),
            &format!("{args:?}"),
            expected,
        );
    }
    // `lalo` is the IR's own extension, and `--emit lalo` its alias.
    let ir = dir.path().join("k.lalo");
    let out = lalo()
        .args(["compile", &example("collatz.lalo"), "-o"])
        .arg(&ir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = std::fs::read_to_string(&ir).unwrap();
    assert!(text.starts_with("kernel "), "{text}");
    let out = lalo()
        .args(["compile", &example("collatz.lalo"), "--emit", "lalo"])
        .output()
        .unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), text);
}

#[test]
fn help_lists_the_values_of_each_enumerated_flag() {
    let out = lalo().args(["run", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for values in [
        "[possible values: expand-tuples, global-stack, vector-locals, workgroup-stack, hybrid, auto, tune]",
        "[possible values: linear, binary, cond-tree, thread-major, interleaved, local, global]",
        "[possible values: restrict, read-zero-skip-write, unchecked]",
    ] {
        assert!(text.contains(values), "`{values}` missing from:\n{text}");
    }
}

#[test]
fn compile_emits_the_structured_form_every_backend_prints() {
    let text = |approach: &str| {
        let out = lalo()
            .args([
                "compile",
                &example("stack_dfs.lalo"),
                "--approach",
                approach,
            ])
            .args(["--emit", "structured"])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        String::from_utf8(out.stdout).unwrap()
    };
    // vector-locals keeps the vec<u32, 16> stack as one array local, updated element by element.
    let vl = text("vector-locals");
    assert!(vl.starts_with("fn stack_dfs {"), "{vl}");
    assert!(vl.contains("local %l0 vec: array<u32, 16>"), "{vl}");
    assert!(vl.contains("break unless"), "{vl}");
    assert!(vl.contains("store %l0["), "{vl}");
    // global-stack has no array local: the stack lives in the scratch buffer.
    let gs = text("global-stack");
    assert!(!gs.contains("array<"), "{gs}");
    assert!(gs.contains("scratch["), "{gs}");
}

#[test]
fn compile_verify_each_validates_the_structured_form_before_printing() {
    for approach in ["vector-locals", "global-stack", "expand-tuples"] {
        for (emit, marker) in [("wgsl", "@compute"), ("spvasm", "OpEntryPoint GLCompute")] {
            let out = lalo()
                .args([
                    "compile",
                    &example("stack_dfs.lalo"),
                    "--approach",
                    approach,
                ])
                .args([
                    "--bounds",
                    "read-zero-skip-write",
                    "--verify-each",
                    "--emit",
                    emit,
                ])
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{approach} {emit}: {}",
                stderr_of(&out)
            );
            let text = String::from_utf8(out.stdout).unwrap();
            assert!(text.contains(marker), "{approach} {emit}:\n{text}");
        }
    }
}

#[test]
fn run_native_prints_what_the_interpreter_prints_and_compile_emits_clif_and_asm() {
    for approach in ["vector-locals", "global-stack", "expand-tuples"] {
        let run = |backend: &str| {
            let out = lalo()
                .args(["run", &example("stack_dfs.lalo"), "--random-inputs", "3"])
                .args(["--approach", approach, "--backend", backend])
                .output()
                .unwrap();
            assert!(out.status.success(), "{backend}: {}", stderr_of(&out));
            (
                String::from_utf8(out.stdout.clone()).unwrap(),
                stderr_of(&out),
            )
        };
        let (native, timing) = run("native");
        assert_eq!(native, run("interp").0, "{approach}");
        assert!(timing.contains("rayon threads"), "{timing}");
    }
    for (emit, needle) in [("clif", "function %stack_dfs"), ("asm", "block0")] {
        let out = lalo()
            .args([
                "compile",
                &example("stack_dfs.lalo"),
                "--approach",
                "vector-locals",
            ])
            .args(["--emit", emit])
            .output()
            .unwrap();
        assert!(out.status.success(), "{emit}: {}", stderr_of(&out));
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(text.contains(needle), "{emit}: {text}");
    }
}

#[test]
fn a_file_that_is_not_utf8_is_rejected_at_its_first_bad_byte() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.lalo");
    // Line 2, after the 7 characters "  // é " (é is one character of two bytes): column 8.
    let mut bytes = b"kernel k dims(1) {\n  // \xc3\xa9 ".to_vec();
    bytes.extend_from_slice(b"\xff\xfe\n  output o: u32;\n  1u\n}\n");
    std::fs::write(&path, &bytes).unwrap();
    let p = path.to_str().unwrap();
    for cmd in [vec!["check", p], vec!["dump-ir", p], vec!["run", p]] {
        let out = lalo().args(&cmd).output().unwrap();
        assert_eq!(out.status.code(), Some(1), "{cmd:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("{p}:2:8: the file is not UTF-8 (byte 0xff")),
            "{cmd:?}: {err}"
        );
    }
}

/// `--bounds` reaches the lowering: a one-element vector read and written at the invocation's index gives
/// the same outputs under every approach as without one, for each policy, on the interpreter and natively.
#[test]
fn run_bounds_policy_means_the_same_under_every_approach() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("one.lalo");
    std::fs::write(
        &path,
        "kernel one dims(1) grid(4) {\n  output o: u32;\n  let i = global_id.x;\n  \
         let v = vec_write(vec_fill<1>(5u), i, 9u);\n  add(mul(vec_index(v, 0u), 100u), vec_index(v, i))\n}\n",
    )
    .unwrap();
    let summary = |args: &[&str]| {
        let out = lalo().arg("run").arg(&path).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", stderr_of(&out));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    // Invocation 0 writes 9; the others clamp onto it (restrict) or skip the write and read zero.
    for (bounds, first) in [
        ("restrict", "[909, 909, 909"),
        ("read-zero-skip-write", "[909, 500, 500"),
    ] {
        let plain = summary(&["--bounds", bounds]);
        assert!(plain.contains(first), "{bounds}: {plain}");
        for approach in ["expand-tuples", "global-stack", "vector-locals"] {
            for backend in ["interp", "native"] {
                let got = summary(&[
                    "--bounds",
                    bounds,
                    "--approach",
                    approach,
                    "--backend",
                    backend,
                ]);
                assert_eq!(got, plain, "{bounds} {approach} {backend}");
            }
        }
    }
}

/// `lalo targets` lists the one target list, and `lalo run --backend` takes exactly its names.
#[test]
fn targets_lists_every_target_and_run_takes_each_name() {
    let out = lalo().arg("targets").output().unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let names: Vec<&str> = text
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        names,
        ["wgsl", "spv", "interp", "native", "simt", "cuda"],
        "{text}"
    );
    let out = lalo()
        .args(["run", &example("collatz.lalo"), "--backend", "cuda-nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr_of(&out);
    for name in &names {
        assert!(err.contains(name), "the refusal lists `{name}`: {err}");
    }
}

/// The CUDA target loads the driver when it runs: where there is none, `--backend cuda` is a clear error (exit
/// 1, no panic); where there is one, the collatz example runs and agrees with the interpreter.
#[test]
fn the_cuda_target_runs_where_a_driver_is_and_says_so_where_none_is() {
    let run = |backend: &str| {
        lalo()
            .args(["run", &example("collatz.lalo"), "--backend", backend])
            .output()
            .unwrap()
    };
    let out = run("cuda");
    let err = stderr_of(&out);
    let has_driver = [
        "/usr/lib/x86_64-linux-gnu/libcuda.so.1",
        "/usr/lib64/libcuda.so.1",
    ]
    .iter()
    .any(|p| std::path::Path::new(p).exists());
    if has_driver {
        assert!(out.status.success(), "{err}");
        // The first line names the device and its times; the rest are the outputs' checksums and values.
        let outputs = |o: &std::process::Output| -> Vec<String> {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .skip(1)
                .map(str::to_string)
                .collect()
        };
        assert_eq!(
            outputs(&out),
            outputs(&run("interp")),
            "cuda against the interpreter"
        );
    } else {
        eprintln!("no CUDA driver here: only the refusal is checked");
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains("no CUDA driver on this machine"), "{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

/// The flags `lalo render`, `lalo view` and `lalo bench render` share are parsed by one parser each: a bad
/// value exits 1 before any work, with a message naming the flag, the value and what is allowed, the same
/// in every command (bench render's lists check each element).
#[test]
fn render_flags_refuse_bad_values_alike_in_every_render_command() {
    let cases: [(&[&str], &[&str]); 11] = [
        (
            &["--size", "0x5"],
            &["--size `0x5`", "positive sides", "640x480"],
        ),
        (&["--size", "abc"], &["--size `abc`", "expected WxH"]),
        (
            &["--size", "100000x100000"],
            &["--size `100000x100000`", "2^28 pixels"],
        ),
        (&["--leaf", "1"], &["--leaf 1", "N >= 2"]),
        (&["--leaf", "many"], &["--leaf `many`", "N >= 2"]),
        (
            &["--timeout", "0"],
            &["--timeout `0`", "positive number of seconds"],
        ),
        (&["--timeout", "soon"], &["--timeout `soon`", "seconds"]),
        (
            &["--stack", "deep"],
            &["--stack `deep`", "`auto`", "0 to 1024"],
        ),
        (
            &["--traversal", "loop"],
            &[
                "unknown traversal `loop`",
                "stack, short-stack or stackless",
            ],
        ),
        (
            &["--rays", "ao:samples=0"],
            &["--rays `ao:samples=0`", "1..=256"],
        ),
        (
            &["--ray-order", "random"],
            &["unknown ray order `random`", "coherent or shuffled"],
        ),
    ];
    for command in [&["render"][..], &["view"], &["bench", "render"]] {
        for (args, says) in &cases {
            let out = lalo()
                .args(command)
                .args(*args)
                .env_remove("DISPLAY")
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(1), "{command:?} {args:?}");
            let err = stderr_of(&out);
            for s in *says {
                assert!(
                    err.contains(s),
                    "{command:?} {args:?}: `{s}` missing from {err}"
                );
            }
        }
    }
}

/// The flags of one render (`lalo render`, `lalo view`) and the elements of bench render's lists.
#[test]
fn single_render_and_sweep_flags_name_the_bad_value() {
    let single: [(&[&str], &str); 7] = [
        (&["--robust", "ize,nope"], "unknown feature `nope`"),
        (
            &["--robust", "auto;full"],
            "--robust `auto;full`: expected one choice",
        ),
        (
            &["--robust", "full-"],
            "name the features `full-` leaves out",
        ),
        (
            &["--max-dropped", "2"],
            "--max-dropped `2`: expected a fraction from 0 to 1",
        ),
        (&["--camera", "eye=0,0,1"], "--camera `eye=0,0,1`"),
        (&["--backend", "metal"], "unknown backend `metal`"),
        (
            &["--builder", "kd"],
            "unknown BVH builder `kd`: median, sah or obvhs",
        ),
    ];
    for command in ["render", "view"] {
        for (args, says) in single {
            assert_refused(
                lalo().arg(command).args(args).env_remove("DISPLAY"),
                &format!("{command} {args:?}"),
                says,
            );
        }
    }
    let sweep: [(&[&str], &str); 6] = [
        (&["--stack", "auto,8,x"], "--stack `x`"),
        (&["--traversal", "stack,loop"], "unknown traversal `loop`"),
        (&["--backend", "wgsl,cpu-ref"], "`cpu-ref` runs no kernel"),
        (&["--builder", "median,kd"], "unknown BVH builder `kd`"),
        (&["--robust", "auto;full-;full"], "`full-` leaves out"),
        (
            &["--repeat", "0"],
            "--repeat `0`: expected a whole number, at least 1",
        ),
    ];
    for (args, says) in sweep {
        assert_refused(
            lalo().args(["bench", "render"]).args(args),
            &format!("{args:?}"),
            says,
        );
    }
    // bench render's old spelling of the timeout still parses it, with the same check.
    assert_refused(
        lalo().args(["bench", "render", "--timeout-s", "0.0"]),
        "",
        "--timeout `0.0`",
    );
}

/// `lalo render` prints its summary: the headline, the reference comparison, the stack depth, the counters
/// and the robustness line, the last naming the `--robust` choice as given (`full-LIST` as bench render
/// takes it).
#[test]
fn render_prints_a_summary_line_per_part() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("r.png");
    let out = lalo()
        .args([
            "render",
            "--backend",
            "interp",
            "--scene",
            "builtin:cornell",
        ])
        .args([
            "--size",
            "8x6",
            "--reference",
            "--robust",
            "full-ize",
            "--out",
        ])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    assert!(lines[0].starts_with("builtin:cornell: 8x6, "), "{text}");
    assert!(lines[0].contains("median of 1"), "{text}");
    assert!(
        lines[0].ends_with(&format!("wrote {}", png.display())),
        "{text}"
    );
    assert!(
        lines[1].starts_with("against the f64 reference: "),
        "{text}"
    );
    assert!(
        lines[2].starts_with("stack depth (f64 reference): mean "),
        "{text}"
    );
    assert!(
        lines[3].starts_with("counters: ") && lines[3].contains("triangles tested"),
        "{text}"
    );
    assert!(
        lines[4].starts_with("robust (full-ize): included "),
        "{text}"
    );
    let left_out = lines[4].split("left out ").nth(1).unwrap();
    assert!(left_out.split(", ").any(|f| f == "ize"), "{text}");
}

/// `lalo render --rays ao` times the AO rays of the primary hits and compares them ray by ray; the report
/// counts them and the summary says so.
#[test]
fn render_traces_ambient_occlusion_rays_and_reports_them() {
    let dir = tempfile::tempdir().unwrap();
    let (png, json) = (dir.path().join("ao.png"), dir.path().join("ao.json"));
    let out = lalo()
        .args([
            "render",
            "--backend",
            "interp",
            "--scene",
            "builtin:cornell",
        ])
        .args([
            "--size",
            "16x12",
            "--reference",
            "--rays",
            "ao:samples=3",
            "--ray-order",
            "shuffled",
        ])
        .arg("--out")
        .arg(&png)
        .arg("--report")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rays = &report["rays"];
    let hits = rays["primary_hits"].as_u64().unwrap();
    assert!(hits > 50, "{rays}");
    assert_eq!(rays["count"].as_u64().unwrap(), 3 * hits, "{rays}");
    assert_eq!(rays["order"], "shuffled");
    assert!(
        rays["kind"]
            .as_str()
            .unwrap()
            .starts_with("ao:samples=3,radius="),
        "{rays}"
    );
    assert_eq!(report["ray_reference"]["mismatch_rays"], 0, "{report}");
    assert_eq!(report["ray_reference"]["rays"], rays["count"]);
    let histogram: u64 = report["stack_depth"]["histogram"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(histogram, 3 * hits);
    let line = text
        .lines()
        .find(|l| l.starts_with("rays ao:samples=3,"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(line.contains(&format!("{} traced", 3 * hits)), "{line}");
    assert!(line.contains("0 rays (0.0000%) differ"), "{line}");
}

/// `lalo run`'s grid and assignments are parsed with the flags: a bad one exits 1 naming flag and value.
#[test]
fn run_refuses_a_bad_grid_or_assignment_while_parsing() {
    for (args, says) in [
        (["--grid", "0x4"], "bad --grid `0x4`: expected W or WxH"),
        (["--grid", "wide"], "bad --grid `wide`"),
        (
            ["--param", "scale"],
            "bad --param `scale`: expected NAME=VALUE",
        ),
        (
            ["--input", "image"],
            "bad --input `image`: expected NAME=VALUE",
        ),
    ] {
        // The file does not exist: a flag refused while parsing is reported before the file is read.
        let out = lalo()
            .args(["run", "no/such/file.lalo"])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = stderr_of(&out);
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!err.contains("no/such/file.lalo"), "{args:?}: {err}");
    }
}

#[test]
fn compile_emits_ptx_that_ptxas_assembles_and_reports() {
    let out = lalo()
        .args([
            "compile",
            &example("stack_dfs.lalo"),
            "--approach",
            "vector-locals",
        ])
        .args(["--emit", "ptx", "--sm", "90", "--ptxas"])
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(out.status.success(), "{err}");
    let ptx = String::from_utf8(out.stdout).unwrap();
    assert!(
        ptx.contains(".target sm_90") && ptx.contains(".visible .entry"),
        "{ptx}"
    );
    assert!(
        err.contains("ptxas sm_90: ") && err.contains(" registers, "),
        "{err}"
    );
    assert_refused(
        lalo().args([
            "compile",
            &example("stack_dfs.lalo"),
            "--emit",
            "ptx",
            "--sm",
            "20",
        ]),
        "an architecture ptxas does not know",
        "--sm",
    );
}

/// A 64-entry stack: ptxas keeps a dynamically indexed array that large in local memory.
fn deep_stack_dfs(dir: &std::path::Path) -> String {
    let src = std::fs::read_to_string(example("stack_dfs.lalo")).unwrap();
    let path = dir.join("dfs64.lalo");
    std::fs::write(&path, src.replace("vec_fill<16>", "vec_fill<64>")).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn compile_line_info_names_each_statement_in_the_ptx_and_the_sass() {
    let knn = example("knn.lalo");
    let emit = |format: &str, line_info: bool| {
        let mut cmd = lalo();
        cmd.args([
            "compile",
            &knn,
            "--approach",
            "vector-locals",
            "--emit",
            format,
        ]);
        if line_info {
            cmd.arg("--line-info");
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        String::from_utf8(out.stdout).unwrap()
    };
    let ptx = emit("ptx", true);
    assert!(ptx.contains(".file 1 \"knn.structured\""), "{ptx}");
    assert!(ptx.contains(".loc 1 1 0"), "{ptx}");
    assert!(!emit("ptx", false).contains(".loc 1 "));
    // The SASS names the statements it came from; the instructions are the same ones.
    let sass = emit("sass", true);
    assert!(
        sass.contains("//## File \"knn.structured\", line "),
        "{sass}"
    );
    let count = |s: &str| {
        s.lines()
            .filter(|l| l.trim_start().starts_with("/*"))
            .count()
    };
    assert_eq!(count(&sass), count(&emit("sass", false)));
}

#[test]
fn compile_emits_sass_and_cubin_with_local_memory_counted() {
    let dir = tempfile::tempdir().unwrap();
    let dfs = deep_stack_dfs(dir.path());
    let out = lalo()
        .args(["compile", &dfs, "--approach", "vector-locals"])
        .args(["--emit", "sass", "--ptxas"])
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(out.status.success(), "{err}");
    let sass = String::from_utf8(out.stdout).unwrap();
    assert!(sass.contains("STL") && sass.contains("LDL"), "{sass}");
    // The report counts what the listing shows: 64 words of stack frame, local stores and loads.
    assert!(
        err.contains("ptxas sm_86: ") && err.contains("256 bytes stack frame"),
        "{err}"
    );
    let stores = sass.lines().filter(|l| l.contains(" STL")).count();
    assert!(
        err.contains(&format!(" {stores} local stores")),
        "{stores} STL in the listing; {err}"
    );
    assert!(err.contains("occupancy "), "{err}");

    // The same stack as registers: no local memory, no stack frame.
    let out = lalo()
        .args([
            "compile",
            &dfs,
            "--approach",
            "vector-locals",
            "--arrays",
            "registers",
        ])
        .args(["--emit", "sass", "--ptxas"])
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(" 0 bytes stack frame") && err.contains(" 0 local stores"),
        "{err}"
    );
    assert!(!String::from_utf8_lossy(&out.stdout).contains("STL"));

    let cubin = dir.path().join("k.cubin");
    let out = lalo()
        .args([
            "compile",
            &dfs,
            "--approach",
            "vector-locals",
            "--sm",
            "90",
            "-o",
        ])
        .arg(&cubin)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    assert!(std::fs::read(&cubin).unwrap().starts_with(b"\x7fELF"));
    let binary_to_terminal = lalo()
        .args(["compile", &dfs, "--emit", "cubin"])
        .output()
        .unwrap();
    assert_eq!(binary_to_terminal.status.code(), Some(1));
    assert!(stderr_of(&binary_to_terminal).contains("-o OUT.cubin"));
}

/// `--emit llvm` prints LLVM IR for NVPTX; `--ptx-from llvm` sends it through `opt-16` and `llc-16`, and
/// ptxas assembles what comes out.
#[test]
fn compile_takes_the_seeds_path_through_llvm() {
    let dfs = example("stack_dfs.lalo");
    let out = lalo()
        .args([
            "compile",
            &dfs,
            "--approach",
            "vector-locals",
            "--emit",
            "llvm",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let ll = String::from_utf8(out.stdout).unwrap();
    assert!(
        ll.contains("target triple = \"nvptx64-nvidia-cuda\"")
            && ll.contains("extractelement <16 x i32>"),
        "{ll}"
    );
    let out = lalo()
        .args([
            "compile",
            &dfs,
            "--approach",
            "vector-locals",
            "--ptx-from",
            "llvm",
            "--emit",
            "ptx",
            "--ptxas",
        ])
        .output()
        .unwrap();
    let err = stderr_of(&out);
    assert!(out.status.success(), "{err}");
    let ptx = String::from_utf8(out.stdout).unwrap();
    assert!(
        ptx.contains("Generated by LLVM NVPTX Back-End") && ptx.contains("__local_depot"),
        "{ptx}"
    );
    assert!(err.contains("ptxas sm_86: "), "{err}");
    assert_refused(
        lalo().args([
            "compile",
            &dfs,
            "--ptx-from",
            "llvm",
            "--arrays",
            "registers",
            "--emit",
            "ptx",
        ]),
        "registers with LLVM",
        "--arrays registers",
    );
}

#[test]
fn compile_maxrregcount_makes_ptxas_spill() {
    let dir = tempfile::tempdir().unwrap();
    let dfs = deep_stack_dfs(dir.path());
    let spills = |limit: Option<&str>| {
        let mut cmd = lalo();
        cmd.args([
            "compile",
            &dfs,
            "--approach",
            "expand-tuples",
            "--emit",
            "ptx",
            "--ptxas",
        ]);
        if let Some(n) = limit {
            cmd.args(["--maxrregcount", n]);
        }
        let out = cmd.output().unwrap();
        let err = stderr_of(&out);
        assert!(out.status.success(), "{err}");
        let at = err
            .find(" bytes spill stores")
            .unwrap_or_else(|| panic!("{err}"));
        err[..at]
            .rsplit(' ')
            .next()
            .unwrap()
            .parse::<u32>()
            .unwrap()
    };
    // 64 words of stack as registers: unlimited, ptxas keeps them all; at 32 registers it must spill.
    assert_eq!(spills(None), 0);
    assert!(spills(Some("32")) > 0);
}

#[test]
fn run_hybrid_at_any_window_length_gives_the_source_outputs() {
    let run = |extra: &[&str]| {
        let out = lalo()
            .args(["run", &example("stack_dfs.lalo"), "--backend", "interp"])
            .args(["--random-inputs", "1"])
            .args(extra)
            .output()
            .unwrap();
        assert!(out.status.success(), "{extra:?}: {}", stderr_of(&out));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let want = run(&[]);
    for k in ["1", "3", "16"] {
        for spill in ["local", "global"] {
            let got = run(&["--approach", "hybrid", "--variant", spill, "--hybrid-k", k]);
            assert_eq!(got, want, "hybrid({k})/{spill}");
        }
    }
}

/// Output into a pipe whose reader is gone (`lalo passes | true`) ends `lalo` as it ends other Unix tools: no
/// panic of `print!` on the broken pipe.
#[cfg(unix)]
#[test]
fn a_closed_pipe_on_standard_output_is_no_panic() {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = std::process::Command::new(assert_cmd::cargo::cargo_bin("lalo"))
        .arg("passes")
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    // Killed by SIGPIPE (13 on Linux), as `cat` would be.
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(out.status.signal(), Some(13), "{:?}", out.status);
}
