//! `--approach auto` and `--approach tune` as a user drives them: the decision on standard error, the
//! lowered output, plan files, cost tables given by hand, and the errors of flags that do not fit.

use assert_cmd::Command;

fn lalo() -> Command {
    Command::cargo_bin("lalo").unwrap()
}

fn example(name: &str) -> String {
    format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `cmd`: its exit code, standard output and standard error.
fn run(cmd: &mut Command) -> (Option<i32>, String, String) {
    let out = cmd.output().unwrap();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

/// A cost table in which `winner` is the cheapest lowering on native at every length and pattern.
fn table_favouring(winner: &str) -> String {
    let mut t = String::from("target,lowering,n,pattern,read_ns,write_ns,base_ns,runs,device\n");
    for l in lalo_passes::lower::LOWERINGS {
        let name = l.approach.to_string();
        let ns = if name == winner { 0.5 } else { 3.0 };
        for p in ["stack", "random"] {
            t.push_str(&format!("native,{name},4,{p},{ns},{ns},1,1,test\n"));
            t.push_str(&format!("native,{name},64,{p},{ns},{ns},1,1,test\n"));
        }
    }
    t
}

#[test]
fn auto_explains_its_choice_and_emits_the_chosen_lowering() {
    let (code, ir, err) = run(lalo()
        .args(["compile", &example("stack_dfs.lalo"), "--emit", "ir"])
        .args(["--approach", "auto", "--target", "native", "--explain"]));
    assert_eq!(code, Some(0), "{err}");
    let chosen = err
        .lines()
        .find_map(|l| l.strip_prefix("auto: * "))
        .unwrap_or_else(|| panic!("no chosen candidate in {err}"))
        .split_whitespace()
        .next()
        .unwrap()
        .to_string();
    assert!(err.contains("basis: cost table"), "{err}");
    assert!(err.contains("vec<u32, 16>"), "{err}");
    // Every lowering is listed, with a cost or why it was left out.
    for l in lalo_passes::lower::LOWERINGS {
        assert!(
            err.contains(&l.approach.to_string()),
            "{} missing from {err}",
            l.approach
        );
    }
    // The IR printed is that lowering's.
    let (code, fixed, e) = run(lalo()
        .args([
            "compile",
            &example("stack_dfs.lalo"),
            "--emit",
            "ir",
            "--approach",
        ])
        .args(approach_flags(&chosen)));
    assert_eq!(code, Some(0), "{e}");
    assert_eq!(ir, fixed, "auto's IR is not {chosen}'s");
}

/// `--approach A [--variant V] [--hybrid-k K]` for a lowering's name.
fn approach_flags(name: &str) -> Vec<String> {
    let a: lalo_passes::Approach = name.parse().unwrap();
    let mut out = vec![a.family().to_string()];
    if let Some(v) = a.variant() {
        out.extend(["--variant".into(), v.into()]);
    }
    if let lalo_passes::Approach::Hybrid { k, .. } = a {
        out.extend(["--hybrid-k".into(), k.to_string()]);
    }
    out
}

#[test]
fn the_choice_follows_the_cost_table_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    for winner in [
        "expand-tuples/cond-tree",
        "global-stack/interleaved",
        "vector-locals",
    ] {
        let path = dir.path().join("costs.csv");
        std::fs::write(&path, table_favouring(winner)).unwrap();
        let (code, _, err) = run(lalo()
            .args([
                "compile",
                &example("rpn.lalo"),
                "--emit",
                "ir",
                "--approach",
                "auto",
            ])
            .args(["--target", "native", "--costs"])
            .arg(&path));
        assert_eq!(code, Some(0), "{err}");
        assert!(
            err.starts_with(&format!("auto: {winner} for kernel `rpn` on native")),
            "{err}"
        );
    }
    std::fs::write(
        dir.path().join("bad.csv"),
        table_favouring("vector-locals").replace(",64,stack,", ",64,heap,"),
    )
    .unwrap();
    let (code, _, err) = run(lalo()
        .args([
            "compile",
            &example("rpn.lalo"),
            "--approach",
            "auto",
            "--target",
            "native",
            "--costs",
        ])
        .arg(dir.path().join("bad.csv")));
    assert_eq!(code, Some(1));
    assert!(err.contains("bad.csv:3: pattern `heap`"), "{err}");
}

#[test]
fn a_gpu_target_is_chosen_by_the_simt_model() {
    let (code, _, err) = run(lalo()
        .args(["compile", &example("stack_dfs.lalo"), "--emit", "ir"])
        .args(["--approach", "auto", "--target", "sm_90", "--explain"]));
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("basis: SIMT model"), "{err}");
    assert!(err.contains("modelled ms on h100_sxm"), "{err}");
    assert!(err.contains("registers"), "{err}");
}

#[test]
fn tune_measures_writes_a_plan_and_auto_reads_it_back() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.json");
    let common = |c: &mut Command| {
        c.args([
            "run",
            &example("stack_dfs.lalo"),
            "--random-inputs",
            "3",
            "--backend",
            "interp",
        ]);
    };
    let mut tune = lalo();
    common(&mut tune);
    let (code, out, err) = run(tune
        .args(["--approach", "tune", "--repeat", "2", "--plan"])
        .arg(&plan));
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("wrote the measured choice"), "{err}");
    let chosen = err
        .lines()
        .find_map(|l| l.strip_prefix("auto: "))
        .and_then(|l| l.split_whitespace().next())
        .unwrap()
        .to_string();
    let saved = std::fs::read_to_string(&plan).unwrap();
    assert!(
        saved.contains(&format!("\"chosen\": \"{chosen}\"")),
        "{saved}"
    );
    // auto with the plan: the measured choice, the same outputs.
    let mut again = lalo();
    common(&mut again);
    let (code, out2, err) = run(again.args(["--approach", "auto", "--plan"]).arg(&plan));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.starts_with(&format!("auto: {chosen} for kernel `stack_dfs` on interp")),
        "{err}"
    );
    assert!(err.contains("measured earlier (plan file)"), "{err}");
    assert_eq!(out, out2);
    // Another grid is not in the plan: the cost procedure decides, and says why.
    let mut other = lalo();
    common(&mut other);
    let (code, _, err) = run(other
        .args([
            "--grid",
            "128",
            "--approach",
            "auto",
            "--target",
            "native",
            "--plan",
        ])
        .arg(&plan));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("holds no measured choice for kernel `stack_dfs` on native over 128x1"),
        "{err}"
    );
    assert!(err.contains("the lowest cost the table predicts"), "{err}");
}

#[test]
fn a_kernel_without_vectors_is_left_as_it_is() {
    let (code, ir, err) = run(lalo().args([
        "compile",
        &example("collatz.lalo"),
        "--emit",
        "ir",
        "--approach",
        "auto",
        "--target",
        "lavapipe",
    ]));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("has no local vectors: auto leaves it as it is"),
        "{err}"
    );
    let (_, plain, _) = run(lalo().args(["compile", &example("collatz.lalo"), "--emit", "ir"]));
    assert_eq!(ir, plain);
}

#[test]
fn flags_that_do_not_fit_are_errors() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["compile", "K", "--explain"],
            "--explain needs --approach auto or tune",
        ),
        (
            &["compile", "K", "--approach", "auto"],
            "say which target to choose for with --target",
        ),
        (
            &["compile", "K", "--approach", "auto", "--target", "sm_75"],
            "unknown cost target `sm_75`",
        ),
        (
            &["compile", "K", "--approach", "tune"],
            "this command does not tune",
        ),
        (
            &["run", "K", "--random-inputs", "1", "--approach", "auto"],
            "--backend interp implies no cost target",
        ),
    ];
    for (args, says) in cases {
        let args: Vec<String> = args
            .iter()
            .map(|a| {
                if *a == "K" {
                    example("stack_dfs.lalo")
                } else {
                    a.to_string()
                }
            })
            .collect();
        let (code, _, err) = run(lalo().args(&args));
        assert_eq!(code, Some(1), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: `{says}` missing from {err}");
    }
    let (code, _, err) = run(lalo().args([
        "compile",
        &example("stack_dfs.lalo"),
        "--approach",
        "auto",
        "--variant",
        "binary",
    ]));
    assert_eq!(code, Some(1));
    assert!(err.contains("chooses the variant itself"), "{err}");
}

#[test]
fn render_chooses_for_the_backend_it_runs_on() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = run(lalo()
        .current_dir(dir.path())
        .args([
            "render",
            "--scene",
            "builtin:cornell",
            "--size",
            "32x24",
            "--backend",
            "native",
        ])
        .args(["--approach", "auto", "--explain", "--report", "r.json"]));
    assert_eq!(code, Some(0), "{err}{out}");
    let chosen = err
        .lines()
        .find_map(|l| l.strip_prefix("auto: * "))
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("no choice in {err}"))
        .to_string();
    assert!(
        err.contains("on native: the lowest cost the table predicts"),
        "{err}"
    );
    // The render's report names the lowering it ran.
    let a: lalo_passes::Approach = chosen.parse().unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("r.json")).unwrap()).unwrap();
    assert_eq!(report["approach"], a.family(), "{report}");
    assert_eq!(report["variant"].as_str(), a.variant(), "{report}");
    let (code, _, err) = run(lalo()
        .current_dir(dir.path())
        .args([
            "render",
            "--scene",
            "builtin:cornell",
            "--size",
            "32x24",
            "--backend",
            "simt",
            "--leaf",
            "2",
        ])
        .args(["--approach", "auto", "--report", "simt.json"]));
    assert_eq!(code, Some(0), "{err}");
    // The SIMT backend's target is sm_86's model: it prices the exact stack and the short ones, each with
    // its best lowering, on the render's rays, and renders with the cheapest.
    let priced: Vec<(&str, f64)> = err
        .lines()
        .filter_map(|l| {
            let walk = l.strip_prefix("auto: ")?.split(':').next()?;
            let cost = l
                .split(" at ")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()?;
            Some((walk, cost))
        })
        .collect();
    assert!(
        priced.iter().any(|(w, _)| w.starts_with("stack N=")),
        "{err}"
    );
    assert!(priced.iter().any(|(w, _)| *w == "short-stack N=4"), "{err}");
    let cheapest = priced.iter().min_by(|a, b| a.1.total_cmp(&b.1)).unwrap().0;
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("simt.json")).unwrap())
            .unwrap();
    let (traversal, n) = cheapest.split_once(" N=").unwrap();
    assert_eq!(report["traversal"], traversal, "{report}");
    assert_eq!(report["stack_size"].to_string(), n, "{report}");
    assert!(err.contains(&format!("auto: {cheapest} with ")), "{err}");
}
