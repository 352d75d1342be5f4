//! `lalo render --backend cpu-ref`: outputs, report keys and errors (small sizes only).

use assert_cmd::Command;

fn lalo() -> Command {
    Command::cargo_bin("lalo").unwrap()
}

fn report(dir: &tempfile::TempDir, args: &[&str]) -> serde_json::Value {
    let out = dir.path().join("r.png");
    let rep = dir.path().join("r.json");
    lalo()
        .arg("render")
        .args(args)
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(&rep)
        .assert()
        .success();
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap()
}

#[test]
fn report_has_the_fixed_keys_and_sane_values() {
    let dir = tempfile::tempdir().unwrap();
    let r = report(
        &dir,
        &[
            "--scene",
            "builtin:cornell",
            "--size",
            "24x16",
            "--leaf",
            "4",
            "--repeat",
            "3",
        ],
    );
    let keys = [
        "scene",
        "triangles",
        "bvh_builder",
        "bvh_nodes",
        "bvh_depth",
        "approach",
        "variant",
        "backend",
        "adapter",
        "stack_size",
        "width",
        "height",
        "compile_ms",
        "build_ms",
        "render_ms_median",
        "render_ms_min",
        "render_ms_max",
        "mrays_per_s",
        "overflow_pixels",
        "hit_checksum",
        "reference",
    ];
    let obj = r.as_object().unwrap();
    for k in keys {
        assert!(obj.contains_key(k), "missing key {k}");
    }
    assert_eq!(obj.len(), keys.len());
    assert_eq!(r["scene"], "builtin:cornell");
    assert_eq!(r["triangles"], 34);
    assert_eq!(r["backend"], "cpu-ref");
    assert_eq!(r["bvh_builder"], "median");
    assert_eq!(
        (r["width"].as_u64(), r["height"].as_u64()),
        (Some(24), Some(16))
    );
    assert_eq!(
        r["stack_size"].as_u64().unwrap() + 1,
        r["bvh_depth"].as_u64().unwrap()
    );
    assert_eq!(r["overflow_pixels"], 0);
    assert!(r["reference"].is_null() && r["approach"].is_null());
    let (lo, med, hi) = (
        r["render_ms_min"].as_f64().unwrap(),
        r["render_ms_median"].as_f64().unwrap(),
        r["render_ms_max"].as_f64().unwrap(),
    );
    assert!(lo <= med && med <= hi);
    let mrays = r["mrays_per_s"].as_f64().unwrap();
    assert!((mrays - 24.0 * 16.0 / (med * 1e3)).abs() <= 1e-9 * mrays);
}

#[test]
fn builders_and_brute_force_give_the_same_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let base = ["--scene", "builtin:cornell", "--size", "20x15"];
    let median = report(&dir, &base);
    let sah = report(&dir, &[&base[..], &["--builder", "sah"]].concat());
    let brute = report(&dir, &[&base[..], &["--brute-force"]].concat());
    assert_eq!(median["hit_checksum"], sah["hit_checksum"]);
    assert_eq!(median["hit_checksum"], brute["hit_checksum"]);
    assert_eq!(sah["bvh_builder"], "sah");
    assert!(brute["bvh_nodes"].is_null());
}

#[test]
fn the_png_has_the_requested_size() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("img.png");
    lalo()
        .args([
            "render",
            "--scene",
            "builtin:cornell",
            "--size",
            "13x7",
            "--camera",
        ])
        .arg("ortho;eye=0,0,5;target=0,0,0;up=0,1,0;height=2")
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    // The PNG signature, then the IHDR chunk: width and height as big-endian u32 at bytes 16..24.
    let b = std::fs::read(&out).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(&b[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    assert_eq!((be(16), be(20)), (13, 7));
}

#[test]
fn errors_are_clear_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    for (args, needle) in [
        (vec!["--backend", "wgsl"], "not available yet"),
        (vec!["--backend", "interp"], "not available yet"),
        (vec!["--scene", "builtin:nope"], "builtin:cornell"),
        (vec!["--size", "10"], "expected WxH"),
        (vec!["--camera", "eye=0,0,1"], "target"),
        (vec!["--leaf", "1"], "--leaf 1"),
        (vec!["--scene", "no/such/file.obj"], "no/such/file.obj"),
        (vec!["--repeat", "0"], "--repeat"),
    ] {
        let a = lalo()
            .arg("render")
            .args(if args.contains(&"--scene") {
                &[][..]
            } else {
                &["--scene", "builtin:cornell"][..]
            })
            .args(if args.contains(&"--size") {
                &[][..]
            } else {
                &["--size", "8x8"][..]
            })
            .args(&args)
            .arg("--out")
            .arg(&out)
            .assert()
            .code(1);
        let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}
