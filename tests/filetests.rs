//! File tests in Cranelift's style: each `.lalo` file under `tests/filetests/` holds a kernel and, in comments
//! after it, the output expected from it. The folder says what is run:
//!
//! - `verify/`: parse and verify the file; the expectation is one `line:col: message` per diagnostic (the
//!   parse error, or every verifier error).
//! - `lower/`: run every lowering of the registry followed by `simplify`; the expectation has one section per
//!   lowering, named by its stable name: the notes of `lower-locals` (`note: ...`), then the lowered and
//!   simplified module, or the error.
//! - `structured/`: lower the file with the lowering its `// lowering: NAME` line names (default
//!   `vector-locals`) and `simplify`, under the policy its `// bounds: POLICY` line names (default
//!   `restrict`), and build the structured form. The sections are `structured` (the form's text, then the validator's
//!   verdict), `wgsl` (the WGSL text), `spirv` (the SPIR-V disassembly) and `ptx` (PTX for sm_86), lines
//!   without trailing spaces;
//!   or `error` where the lowering or the build fails.
//!
//! An expectation is a block of `//` comment lines opened by `// ==== expect ====` (or
//! `// ==== expect NAME ====`). The lines before the first block are the test's source; the whole file is
//! parsed, so line numbers are the file's own. A missing or differing expectation fails with a diff;
//! `LALO_BLESS=1` rewrites the expectations from the current output instead.

use lalo_ir::text::{parse_module, print_module};
use lalo_ir::verify::{verify_module, VerifyOptions};
use lalo_ir::BoundsPolicy;
use lalo_passes::lower::Approach;
use lalo_passes::manager::{input_stage, run_pipeline, RunOptions};
use std::path::{Path, PathBuf};

const MARKER: &str = "// ==== expect";

/// One expectation block: its name (empty for a single unnamed one) and its text.
#[derive(Clone, Debug, PartialEq)]
struct Section {
    name: String,
    text: String,
}

/// A test file split into its source lines and its expectation blocks.
struct TestFile {
    source: String,
    sections: Vec<Section>,
}

fn split(text: &str) -> Result<TestFile, String> {
    let mut source = String::new();
    let mut sections: Vec<Section> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.strip_prefix(MARKER) {
            let name = rest
                .trim()
                .strip_suffix("====")
                .ok_or_else(|| format!("line {}: a marker ends with `====`", i + 1))?
                .trim();
            sections.push(Section {
                name: name.to_string(),
                text: String::new(),
            });
        } else if let Some(s) = sections.last_mut() {
            // Blank lines separate blocks; a blank line of the output is written `//`.
            if line.trim().is_empty() {
                continue;
            }
            let content = match line {
                "//" => "",
                _ => line.strip_prefix("// ").ok_or_else(|| {
                    format!(
                        "line {}: inside an expectation every line is a `// ` comment",
                        i + 1
                    )
                })?,
            };
            s.text.push_str(content);
            s.text.push('\n');
        } else {
            source.push_str(line);
            source.push('\n');
        }
    }
    Ok(TestFile {
        source: source.trim_end().to_string() + "\n",
        sections,
    })
}

fn join(source: &str, sections: &[Section]) -> String {
    let mut out = source.to_string();
    for s in sections {
        out.push('\n');
        if s.name.is_empty() {
            out.push_str(&format!("{MARKER} ====\n"));
        } else {
            out.push_str(&format!("{MARKER} {} ====\n", s.name));
        }
        for line in s.text.lines() {
            if line.is_empty() {
                out.push_str("//\n");
            } else {
                out.push_str(&format!("// {line}\n"));
            }
        }
    }
    out
}

/// The diagnostics of parsing and verifying `text`, one `line:col: message` per line.
fn verify_output(text: &str) -> String {
    let module = match parse_module(text) {
        Ok(m) => m,
        Err(e) => return format!("{e}\n"),
    };
    let stage = input_stage(&module);
    match verify_module(&module, &VerifyOptions { stage }) {
        Ok(_) => "ok\n".to_string(),
        Err(errors) => errors.iter().map(|e| format!("{e}\n")).collect(),
    }
}

/// One section per lowering: its notes and the module after it and `simplify`, or its error.
fn lower_output(text: &str) -> Result<Vec<Section>, String> {
    let module = parse_module(text).map_err(|e| format!("the source does not parse: {e}"))?;
    let mut out = Vec::new();
    for a in Approach::ALL {
        let run = run_pipeline(
            &a.pipeline(BoundsPolicy::Restrict),
            module.clone(),
            &RunOptions {
                verify_each: true,
                ..RunOptions::default()
            },
            &mut |_| {},
        );
        let text = match run {
            Ok((m, timings)) => {
                let mut s = String::new();
                // The lowering's notes (the simplifier's are rule counts, not part of the lowering).
                for note in &timings[0].notes {
                    s.push_str(&format!("note: {note}\n"));
                }
                s + &print_module(&m)
            }
            Err(e) => format!("error: {e}\n"),
        };
        out.push(Section {
            name: a.to_string(),
            text,
        });
    }
    Ok(out)
}

/// The value of the `// KEY: VALUE` header line of `text`, if it has one.
fn header<'t>(text: &'t str, key: &str) -> Option<&'t str> {
    text.lines()
        .find_map(|l| l.strip_prefix("// ")?.strip_prefix(key)?.strip_prefix(':'))
        .map(str::trim)
}

/// The structured form of the file's kernel with the validator's verdict, and the WGSL, SPIR-V and PTX
/// printed from it.
fn structured_output(text: &str, source: &str) -> Result<Vec<Section>, String> {
    use lalo_backends::{ptx, spirv, structured, wgsl};
    let lowering: Approach = header(source, "lowering")
        .unwrap_or("vector-locals")
        .parse()
        .map_err(|e| format!("the `// lowering:` line: {e}"))?;
    let bounds = match header(source, "bounds") {
        None => BoundsPolicy::Restrict,
        Some(name) => BoundsPolicy::from_name(name)
            .ok_or_else(|| format!("the `// bounds:` line names no policy: `{name}`"))?,
    };
    let module = parse_module(text).map_err(|e| format!("the source does not parse: {e}"))?;
    let section = |name: &str, text: String| Section {
        name: name.to_string(),
        text,
    };
    let error = |e: &dyn std::fmt::Display| Ok(vec![section("error", format!("{e}\n"))]);
    let opts = RunOptions {
        verify_each: true,
        ..RunOptions::default()
    };
    let m = match run_pipeline(&lowering.pipeline(bounds), module, &opts, &mut |_| {}) {
        Ok((m, _)) => m,
        Err(e) => return error(&e),
    };
    let [k] = &m.kernels[..] else {
        return Err("a structured file test holds one kernel".into());
    };
    let sf = match structured::build(k, bounds) {
        Ok(sf) => sf,
        Err(e) => return error(&e),
    };
    let verdict = match structured::validate(&sf, bounds) {
        Ok(()) => "valid".to_string(),
        Err(e) => format!("invalid: {e}"),
    };
    let shader = lalo_backends::layout::ShaderOptions {
        bounds,
        ..Default::default()
    };
    // Each line without naga's trailing spaces, the last one ended.
    let lines = |s: String| {
        s.lines()
            .map(|l| l.trim_end().to_string() + "\n")
            .collect::<String>()
    };
    let wgsl = match wgsl::emit_structured(k, &sf, &shader) {
        Ok(text) => lines(text),
        Err(e) => format!("error: {e}\n"),
    };
    let spirv = match spirv::emit_structured(k, &sf, &shader) {
        Ok(words) => lines(spirv::disassemble(&words)),
        Err(e) => format!("error: {e}\n"),
    };
    let ptx = ptx::emit_structured(
        k,
        &sf,
        &ptx::PtxOptions {
            bounds,
            sm: 86,
            ..Default::default()
        },
    );
    Ok(vec![
        section("structured", format!("{sf}{verdict}\n")),
        section("wgsl", wgsl),
        section("spirv", spirv),
        section("ptx", lines(ptx)),
    ])
}

/// A line diff of `want` against `got` (longest common subsequence), `-` for expected, `+` for actual.
fn diff(want: &str, got: &str) -> String {
    let (a, b): (Vec<&str>, Vec<&str>) = (want.lines().collect(), got.lines().collect());
    let mut lcs = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for i in (0..a.len()).rev() {
        for j in (0..b.len()).rev() {
            lcs[i][j] = if a[i] == b[j] {
                lcs[i + 1][j + 1] + 1
            } else {
                lcs[i + 1][j].max(lcs[i][j + 1])
            };
        }
    }
    let (mut i, mut j, mut out) = (0, 0, String::new());
    while i < a.len() || j < b.len() {
        if i < a.len() && j < b.len() && a[i] == b[j] {
            out.push_str(&format!("  {}\n", a[i]));
            i += 1;
            j += 1;
        } else if i < a.len() && (j == b.len() || lcs[i + 1][j] >= lcs[i][j + 1]) {
            out.push_str(&format!("- {}\n", a[i]));
            i += 1;
        } else {
            out.push_str(&format!("+ {}\n", b[j]));
            j += 1;
        }
    }
    out
}

/// Checks one file; with `bless`, rewrites its expectations instead. `Err` is the failure to report.
fn check_file(path: &Path, bless: bool) -> Result<(), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read: {e}"))?;
    let file = split(&text)?;
    let kind = path
        .parent()
        .and_then(|p| p.file_name())
        .and_then(|n| n.to_str())
        .unwrap_or("");
    let got = match kind {
        "verify" => vec![Section {
            name: String::new(),
            text: verify_output(&text),
        }],
        "lower" => lower_output(&text)?,
        "structured" => structured_output(&text, &file.source)?,
        other => return Err(format!("unknown kind of file test `{other}/`")),
    };
    if bless {
        if got != file.sections {
            std::fs::write(path, join(&file.source, &got))
                .map_err(|e| format!("cannot write: {e}"))?;
        }
        return Ok(());
    }
    let mut failures = Vec::new();
    for g in &got {
        let label = if g.name.is_empty() {
            "the expectation".to_string()
        } else {
            format!("the expectation `{}`", g.name)
        };
        match file.sections.iter().find(|s| s.name == g.name) {
            None => failures.push(format!(
                "{label} is missing; LALO_BLESS=1 writes it from the output:\n{}",
                g.text
            )),
            Some(s) if s.text != g.text => failures.push(format!(
                "{label} differs (- expected, + actual):\n{}",
                diff(&s.text, &g.text)
            )),
            Some(_) => {}
        }
    }
    for s in &file.sections {
        if !got.iter().any(|g| g.name == s.name) {
            failures.push(format!(
                "the expectation `{}` names no output of this test; LALO_BLESS=1 removes it",
                s.name
            ));
        }
    }
    if failures.is_empty() {
        Ok(())
    } else {
        Err(failures.join("\n"))
    }
}

fn test_files() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/filetests");
    let mut files = Vec::new();
    for kind in ["verify", "lower", "structured"] {
        let dir = root.join(kind);
        let entries = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()));
        let mut found: Vec<PathBuf> = entries
            .map(|e| e.expect("a readable directory entry").path())
            .filter(|p| p.extension().is_some_and(|x| x == "lalo"))
            .collect();
        assert!(
            !found.is_empty(),
            "no .lalo file tests in {}",
            dir.display()
        );
        found.sort();
        files.extend(found);
    }
    files
}

#[test]
fn filetests() {
    let bless = std::env::var("LALO_BLESS").is_ok_and(|v| v == "1");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut failures = Vec::new();
    let files = test_files();
    for path in &files {
        if let Err(e) = check_file(path, bless) {
            let shown = path.strip_prefix(root).unwrap_or(path);
            failures.push(format!("{}: {e}", shown.display()));
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} file tests failed:\n\n{}",
        failures.len(),
        files.len(),
        failures.join("\n\n")
    );
}

#[test]
fn a_file_splits_into_source_and_expectations_and_joins_back() {
    let text = "kernel k dims(1) {\n  output o: u32;\n  1u\n}\n\n// ==== expect a/b ====\n// x\n//\n// y\n";
    let f = split(text).unwrap();
    assert_eq!(f.source, "kernel k dims(1) {\n  output o: u32;\n  1u\n}\n");
    assert_eq!(
        f.sections,
        [Section {
            name: "a/b".into(),
            text: "x\n\ny\n".into()
        }]
    );
    assert_eq!(join(&f.source, &f.sections), text);
    assert!(split("// ==== expect ====\nnot a comment\n").is_err());
}

#[test]
fn a_header_line_names_a_setting() {
    let text =
        "// A test.\n// bounds: unchecked\nkernel k dims(1) {\n  // lowering: not a header\n}\n";
    assert_eq!(header(text, "bounds"), Some("unchecked"));
    assert_eq!(header(text, "lowering"), None);
    assert_eq!(header(text, "approach"), None);
}

#[test]
fn the_diff_marks_removed_and_added_lines() {
    assert_eq!(diff("a\nb\nc\n", "a\nx\nc\n"), "  a\n- b\n+ x\n  c\n");
    assert_eq!(diff("", "a\n"), "+ a\n");
}
