//! The scripts find the lalo binary where cargo puts it (`scripts/lalo-binary`), so they work with a
//! `CARGO_TARGET_DIR` set, as it often is in a Rust user's shell.

use std::process::Command;

/// Sources `scripts/lalo-binary` with `LALO_NO_BUILD=1` and `CARGO_TARGET_DIR=target_dir`: its exit status,
/// standard output (the `lalo` it chose) and standard error.
fn chosen(target_dir: &std::path::Path) -> (bool, String, String) {
    let out = Command::new("bash")
        .args([
            "-c",
            "source scripts/lalo-binary && echo \"$lalo\" && echo \"${bench[*]}\"",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("CARGO_TARGET_DIR", target_dir)
        .env("LALO_NO_BUILD", "1")
        .env_remove("LALO")
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_scripts_find_the_binary_in_cargo_target_dir() {
    let dir = tempfile::tempdir().unwrap();
    let want = dir.path().join("release").join("lalo");
    // Not built there yet: a clear error naming the path and the command that builds it.
    let (ok, _, err) = chosen(dir.path());
    assert!(!ok, "no binary, yet it succeeded");
    assert!(err.contains(&want.display().to_string()), "{err}");
    assert!(err.contains("cargo build --release --bin lalo"), "{err}");
    // Built there: that binary, and `lalo bench` through it.
    std::fs::create_dir_all(want.parent().unwrap()).unwrap();
    std::fs::write(&want, "#!/bin/sh\n").unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&want, std::fs::Permissions::from_mode(0o755)).unwrap();
    let (ok, out, err) = chosen(dir.path());
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], want.display().to_string());
    assert_eq!(lines[1], format!("{} bench", want.display()));
}

/// Every script that runs lalo goes through `scripts/lalo-binary` rather than a fixed `target/release` (a
/// study that only reads other studies' data runs no lalo).
#[test]
fn no_script_names_a_fixed_target_directory() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let scripts = [
        "scripts/run-main",
        "scripts/device-study",
        "paper/regenerate",
    ];
    let studies = paper_studies(root);
    assert!(studies.len() >= 9, "{studies:?}");
    let regenerates: Vec<String> = studies
        .iter()
        .map(|s| format!("paper/{s}/regenerate"))
        .collect();
    let scripts = scripts
        .iter()
        .copied()
        .chain(regenerates.iter().map(String::as_str));
    for s in scripts {
        let text = std::fs::read_to_string(root.join(s)).unwrap();
        assert!(!text.contains("target/release"), "{s} names target/release");
        assert!(!text.contains("LALO_BENCH"), "{s} finds lalo another way");
        let runs_lalo = ["bench[@]", "$lalo", "${lalo", "cargo run", "/regenerate\n"]
            .iter()
            .any(|x| text.contains(x));
        assert!(
            !runs_lalo || text.contains("source scripts/lalo-binary"),
            "{s} does not use scripts/lalo-binary"
        );
    }
}

/// The study folders of `paper/`: every folder with a `regenerate` script (`tools/` holds shared tools).
fn paper_studies(root: &std::path::Path) -> Vec<String> {
    let mut studies: Vec<String> = std::fs::read_dir(root.join("paper"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("regenerate").exists())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    studies.sort();
    studies
}

/// Every study has the one layout, `paper/regenerate` calls each study's script, and the top README links
/// each study's README.
#[test]
fn every_study_has_one_layout() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let top = std::fs::read_to_string(root.join("paper/regenerate")).unwrap();
    let readme = std::fs::read_to_string(root.join("paper/README.md")).unwrap();
    let entries: Vec<String> = std::fs::read_dir(root.join("paper"))
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    for e in &entries {
        let path = root.join("paper").join(e);
        assert!(
            path.is_dir() || e == "README.md" || e == "regenerate",
            "paper/{e}: a loose file (each study has its own folder)"
        );
    }
    for s in paper_studies(root) {
        let dir = root.join("paper").join(&s);
        // `figures/` only where the study draws any (git keeps no empty folder).
        for part in ["README.md", "regenerate", "data"] {
            assert!(dir.join(part).exists(), "paper/{s} has no {part}");
        }
        assert!(
            top.contains(&format!("paper/{s}/regenerate")),
            "paper/regenerate does not run paper/{s}/regenerate"
        );
        assert!(
            readme.contains(&format!("]({s}/README.md)")),
            "paper/README.md does not link paper/{s}/README.md"
        );
        let script = std::fs::read_to_string(dir.join("regenerate")).unwrap();
        assert!(
            !script.contains("paper/data") && !script.contains("paper/figures"),
            "paper/{s}/regenerate writes outside its folder"
        );
    }
}

/// Runs `python3 ARGS...` in the repository root: its standard output.
fn python(args: &[&str]) -> String {
    let out = Command::new("python3")
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python3 {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Every committed table is what its generator makes of the committed CSVs, byte for byte.
#[test]
fn the_committed_tables_come_from_the_committed_csvs() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let tool = "paper/tools/tables.py";
    let cases: [(&str, Vec<&str>); 13] = [
        (
            "paper/compile-time/tables.md",
            vec![
                tool,
                "compile",
                "paper/compile-time/data/compile.csv",
                "paper/compile-time/data/compile_stack_dfs.csv",
            ],
        ),
        (
            "paper/render/tables.md",
            vec![
                tool,
                "render",
                "paper/render/data/render.csv",
                "paper/render/data/render_interp.csv",
            ],
        ),
        (
            "paper/native/tables.md",
            vec![tool, "render", "paper/native/data/render_native.csv"],
        ),
        (
            "paper/simt/tables.md",
            vec![tool, "simt", "paper/simt/data/simt.csv"],
        ),
        (
            "paper/beyond/tables.md",
            vec![tool, "beyond", "paper/beyond/data"],
        ),
        (
            "paper/robust/README.md",
            vec!["paper/robust/table.py", "paper/robust/data/robust.csv"],
        ),
        (
            "paper/traversal/README.md",
            vec![
                "paper/traversal/table.py",
                "paper/traversal/data/traversal.csv",
            ],
        ),
        (
            "paper/rays/README.md",
            vec!["paper/rays/table.py", "paper/rays/data"],
        ),
        (
            "paper/design-space/README.md",
            vec!["paper/design-space/table.py", "paper"],
        ),
        ("paper/render/README.md", vec!["paper/render/table.py"]),
        (
            "paper/native/README.md",
            vec!["paper/native/table.py", "paper/native/data"],
        ),
        (
            "paper/beyond/README.md",
            vec!["paper/beyond/table.py", "paper/beyond/data"],
        ),
        (
            "paper/auto/README.md",
            vec!["paper/auto/table.py", "paper/auto/data"],
        ),
    ];
    for (committed, args) in cases {
        let want = std::fs::read_to_string(root.join(committed)).unwrap();
        assert!(
            python(&args) == want,
            "{committed} differs from `python3 {args:?}`"
        );
    }
    // The PTX study's tables: the model against ptxas, a blank line, then every row (paper/ptx/regenerate).
    let data = |names: &[&str]| -> Vec<String> {
        names
            .iter()
            .map(|n| format!("paper/ptx/data/ptx{n}.csv"))
            .collect()
    };
    let workloads = ["_stack_dfs", "_knn", "_median", "_histogram", "_rpn"];
    let model: Vec<String> = [tool.to_string(), "ptx-model".into()]
        .into_iter()
        .chain(data(&["", "_node"]))
        .chain(data(&workloads))
        .collect();
    let rows: Vec<String> = [tool.to_string(), "ptx".into()]
        .into_iter()
        .chain(data(&["", "_maxrregcount", "_node"]))
        .chain(data(&workloads))
        .collect();
    fn as_strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let want = std::fs::read_to_string(root.join("paper/ptx/tables.md")).unwrap();
    assert!(
        python(&as_strs(&model)) + "\n" + &python(&as_strs(&rows)) == want,
        "paper/ptx/tables.md differs from tables.py ptx-model and ptx"
    );
    // The accelerate study's README quotes its node-stack table whole.
    let readme = std::fs::read_to_string(root.join("paper/accelerate/README.md")).unwrap();
    let node = python(&[
        tool,
        "accelerate",
        "paper/accelerate/data/accelerate_node.csv",
    ]);
    assert!(
        readme.contains(&node),
        "paper/accelerate/README.md's node table"
    );
}
