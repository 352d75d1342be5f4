//! `lalo render` on every backend: report keys and values, agreement of every lowering and backend, the
//! closed sphere, stack overflow, errors (small sizes only).
//!
//! GPU tests run on whatever Vulkan adapter `lalo` picks (lavapipe in CI) and fail when there is none,
//! unless `LALO_SKIP_GPU_TESTS=1`.

use assert_cmd::Command;
use lalo_passes::lower::Approach;

fn lalo() -> Command {
    Command::cargo_bin("lalo").unwrap()
}

/// Whether GPU tests should run (they are skipped only when asked to be).
fn gpu_tests() -> bool {
    let skip = std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("LALO_SKIP_GPU_TESTS=1: skipping a GPU test");
    }
    !skip
}

/// A view of builtin:small (a 40 x 40 field) from above its front right corner; most pixels hit.
const SMALL_VIEW: &str = "eye=24,19,30;target=-1.2,0,-2.4;fov=40";

/// The keys of the report, in the order README.md gives them.
const KEYS: [&str; 35] = [
    "scene",
    "triangles",
    "dropped_triangles",
    "bvh_builder",
    "bvh_nodes",
    "bvh_depth",
    "approach",
    "variant",
    "backend",
    "adapter",
    "traversal",
    "stack_element",
    "bvh_width",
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
    "nodes_visited_per_ray",
    "triangles_tested_per_ray",
    "restarts_per_ray",
    "counters",
    "reads_in_range",
    "hit_checksum",
    "reference",
    "robust",
    "robust_reason",
    "rays",
    "ray_reference",
    "stack_depth",
];

/// Every lowering of the registry as `--approach A [--variant V]`.
fn lowerings() -> Vec<Vec<&'static str>> {
    Approach::ALL
        .map(|a| match a.variant() {
            Some(v) => vec!["--approach", a.family(), "--variant", v],
            None => vec!["--approach", a.family()],
        })
        .to_vec()
}

/// A finished render: the report's raw text, the parsed report and standard output.
struct Rendered {
    text: String,
    json: serde_json::Value,
    stdout: String,
}

fn render(dir: &tempfile::TempDir, args: &[&str]) -> Rendered {
    let out = dir.path().join("r.png");
    let rep = dir.path().join("r.json");
    let a = lalo()
        .arg("render")
        .args(args)
        .arg("--out")
        .arg(&out)
        .arg("--report")
        .arg(&rep)
        .assert();
    let o = a.get_output();
    assert!(
        o.status.success(),
        "lalo render {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(std::fs::metadata(&out).unwrap().len() > 0);
    let text = std::fs::read_to_string(&rep).unwrap();
    Rendered {
        json: serde_json::from_str(&text).unwrap(),
        text,
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
    }
}

fn report(dir: &tempfile::TempDir, args: &[&str]) -> serde_json::Value {
    render(dir, args).json
}

/// The top-level keys of a pretty-printed report, in the order they are written.
fn top_level_keys(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.strip_prefix("  \""))
        .filter_map(|l| l.split_once("\":"))
        .map(|(k, _)| k.to_string())
        .collect()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// Median, min and max are ordered and the ray rate follows from the median.
fn assert_times(r: &serde_json::Value) {
    let (lo, med, hi) = (
        f(&r["render_ms_min"]),
        f(&r["render_ms_median"]),
        f(&r["render_ms_max"]),
    );
    assert!(0.0 < lo && lo <= med && med <= hi, "{lo} {med} {hi}");
    let pixels = f(&r["width"]) * f(&r["height"]);
    let mrays = f(&r["mrays_per_s"]);
    assert!((mrays - pixels / (med * 1e3)).abs() <= 1e-9 * mrays);
}

#[test]
fn cpu_ref_report_has_the_fixed_keys_in_order_and_sane_values() {
    let dir = tempfile::tempdir().unwrap();
    let r = render(
        &dir,
        &[
            "--backend",
            "cpu-ref",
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
    assert_eq!(top_level_keys(&r.text), KEYS);
    let r = r.json;
    assert_eq!(r.as_object().unwrap().len(), KEYS.len());
    assert_eq!(r["scene"], "builtin:cornell");
    assert_eq!(r["triangles"], 34);
    assert_eq!(r["backend"], "cpu-ref");
    assert_eq!(r["bvh_builder"], "median");
    assert_eq!(
        (r["width"].as_u64(), r["height"].as_u64()),
        (Some(24), Some(16))
    );
    // Cornell's median BVH with leaves of < 4 is a full tree: one pending sibling per level below the root.
    assert_eq!(
        r["stack_size"].as_u64().unwrap() + 1,
        r["bvh_depth"].as_u64().unwrap()
    );
    assert_eq!(r["overflow_pixels"], 0);
    for k in [
        "reference",
        "approach",
        "variant",
        "compile_ms",
        "stack_element",
        "bvh_width",
        "ray_reference",
        "stack_depth",
    ] {
        assert!(r[k].is_null(), "{k}: {}", r[k]);
    }
    // Camera rays, counted as such.
    assert_eq!(r["rays"]["kind"], "primary");
    assert_eq!(r["rays"]["count"], 24 * 16);
    assert!(r["rays"]["primary_ms"].is_null());
    assert_times(&r);
}

#[test]
fn gpu_report_has_compile_times_and_the_reference_comparison() {
    if !gpu_tests() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (40u32, 30u32);
    let r = render(
        &dir,
        &[
            "--scene",
            "builtin:small",
            "--camera",
            SMALL_VIEW,
            "--size",
            "40x30",
            "--repeat",
            "3",
            "--reference",
        ],
    );
    assert_eq!(top_level_keys(&r.text), KEYS);
    let r = r.json;
    // The defaults: vector-locals on wgsl, the exact stack bound.
    assert_eq!(r["backend"], "wgsl");
    assert_eq!(r["approach"], "vector-locals");
    assert!(r["variant"].is_null());
    assert_eq!(r["triangles"], 3786);
    let adapter = r["adapter"].as_str().unwrap();
    assert!(
        !adapter.is_empty() && !adapter.starts_with("cpu ("),
        "{adapter}"
    );
    let c = r["compile_ms"].as_object().unwrap();
    assert_eq!(
        c.keys().map(String::as_str).collect::<Vec<_>>(),
        ["emit", "lower", "simplify"]
    );
    assert!(c.values().all(|v| f(v) >= 0.0), "{c:?}");
    assert!(f(&r["build_ms"]) >= 0.0);
    assert_eq!(r["overflow_pixels"], 0);
    assert_times(&r);
    let reference = r["reference"].as_object().unwrap();
    let mut keys: Vec<&str> = reference.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "depth_rmse",
            "holes",
            "mismatch_fraction",
            "mismatch_pixels",
            "psnr_db"
        ]
    );
    let mismatch = reference["mismatch_pixels"].as_u64().unwrap();
    assert_eq!(
        f(&reference["mismatch_fraction"]),
        mismatch as f64 / f64::from(w * h)
    );
    assert!(mismatch * 1000 <= u64::from(w * h), "{mismatch} ids differ");
    assert_eq!(reference["holes"], 0);
    // f32 against f64 distances along rays of length ~40: measured 5.1e-6 on lavapipe (~1.3e-7 of the
    // distance, a couple of f32 roundings); 2e-5 (4x) leaves room for another adapter's rounding.
    let rmse = f(&reference["depth_rmse"]);
    eprintln!("depth RMSE against the f64 reference: {rmse:e}");
    assert!(rmse < 2e-5, "depth RMSE {rmse:e} (5.1e-6 measured)");
}

#[test]
fn every_lowering_and_backend_gives_the_same_checksum() {
    let gpu = gpu_tests();
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (64u64, 48u64);
    let base = [
        "--scene",
        "builtin:small",
        "--camera",
        SMALL_VIEW,
        "--size",
        "64x48",
        "--stack",
        "auto",
        "--reference",
    ];
    let unlowered = report(&dir, &[&base[..], &["--backend", "interp"]].concat());
    let want = unlowered["hit_checksum"].clone();
    let bound = unlowered["stack_size"].as_u64().unwrap();
    assert!(bound >= 4, "the test needs a deep BVH, bound {bound}");
    let backends: &[&str] = if gpu {
        &["wgsl", "spv", "interp"]
    } else {
        &["interp"]
    };
    for lowering in lowerings() {
        for backend in backends {
            let args = [&base[..], &lowering, &["--backend", backend]].concat();
            let r = report(&dir, &args);
            assert_eq!(r["hit_checksum"], want, "{args:?}");
            assert_eq!(r["stack_size"].as_u64(), Some(bound), "{args:?}");
            assert_eq!(r["overflow_pixels"], 0, "{args:?}");
            assert_eq!(r["approach"], lowering[1], "{args:?}");
            let variant = lowering
                .get(3)
                .map_or(serde_json::Value::Null, |v| (*v).into());
            assert_eq!(r["variant"], variant, "{args:?}");
            let c = &r["reference"];
            let mismatch = c["mismatch_pixels"].as_u64().unwrap();
            assert!(mismatch * 1000 <= w * h, "{args:?}: {mismatch} ids differ");
            assert_eq!(c["holes"], 0, "{args:?}");
        }
    }
    // A variant left out is reported as the pass's default.
    let r = report(
        &dir,
        &[
            &base[..],
            &["--backend", "interp", "--approach", "global-stack"],
        ]
        .concat(),
    );
    assert_eq!(
        (&r["variant"], &r["hit_checksum"]),
        (&"thread-major".into(), &want)
    );
}

#[test]
fn closed_sphere_filling_the_view_has_no_holes() {
    if !gpu_tests() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // The camera of the kernel tests: every pixel sees the unit sphere (corners 24 degrees off axis, the
    // silhouette at 27).
    let base = [
        "--scene",
        "builtin:sphere",
        "--camera",
        "eye=0.3,0.2,2.2;target=0,0,0;fov=30",
        "--size",
        "64x48",
        "--reference",
    ];
    for backend in ["wgsl", "spv"] {
        let r = render(&dir, &[&base[..], &["--backend", backend]].concat());
        let c = &r.json["reference"];
        assert_eq!(c["holes"], 0, "{backend}");
        assert!(
            r.stdout.contains(&format!("{} pixels hit", 64 * 48)),
            "{backend}: {}",
            r.stdout
        );
        assert!(
            c["mismatch_pixels"].as_u64().unwrap() <= 3,
            "{backend}: {c}"
        );
    }
    // Without the watertight test, Möller-Trumbore may leave cracks: reported, not asserted.
    let r = report(
        &dir,
        &[&base[..], &["--backend", "wgsl", "--no-watertight"]].concat(),
    );
    eprintln!(
        "sphere without the watertight test: {} holes, {} ids differ",
        r["reference"]["holes"], r["reference"]["mismatch_pixels"]
    );
}

#[test]
fn a_stack_below_the_bound_reports_overflow() {
    let gpu = gpu_tests();
    let dir = tempfile::tempdir().unwrap();
    let base = [
        "--scene",
        "builtin:small",
        "--camera",
        SMALL_VIEW,
        "--size",
        "48x36",
    ];
    let backends: &[&str] = if gpu {
        &["wgsl", "interp"]
    } else {
        &["interp"]
    };
    for backend in backends {
        let auto = report(&dir, &[&base[..], &["--backend", backend]].concat());
        assert_eq!(auto["overflow_pixels"], 0, "{backend}");
        for stack in ["2", "0"] {
            let small = report(
                &dir,
                &[&base[..], &["--backend", backend, "--stack", stack]].concat(),
            );
            assert_eq!(small["stack_size"].as_u64(), stack.parse().ok());
            let n = small["overflow_pixels"].as_u64().unwrap();
            assert!(n > 0, "{backend} --stack {stack}: no overflow");
            assert!(n <= 48 * 36);
        }
    }
}

#[test]
fn builders_and_brute_force_give_the_same_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let base = [
        "--backend",
        "cpu-ref",
        "--scene",
        "builtin:cornell",
        "--size",
        "20x15",
    ];
    let median = report(&dir, &base);
    let sah = report(&dir, &[&base[..], &["--builder", "sah"]].concat());
    let obvhs = report(&dir, &[&base[..], &["--builder", "obvhs"]].concat());
    let brute = report(&dir, &[&base[..], &["--brute-force"]].concat());
    assert_eq!(median["hit_checksum"], sah["hit_checksum"]);
    assert_eq!(median["hit_checksum"], obvhs["hit_checksum"]);
    assert_eq!(median["hit_checksum"], brute["hit_checksum"]);
    assert_eq!(sah["bvh_builder"], "sah");
    assert_eq!(obvhs["bvh_builder"], "obvhs");
    assert!(brute["bvh_nodes"].is_null());
}

#[test]
fn the_png_has_the_requested_size() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("img.png");
    lalo()
        .args([
            "render",
            "--backend",
            "interp",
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
        (vec!["--scene", "builtin:nope"], "builtin:cornell"),
        (vec!["--size", "10"], "expected WxH"),
        (vec!["--camera", "eye=0,0,1"], "target"),
        (vec!["--leaf", "1"], "--leaf 1"),
        (vec!["--scene", "no/such/file.obj"], "no/such/file.obj"),
        (vec!["--repeat", "0"], "--repeat"),
        (vec!["--stack", "deep"], "--stack `deep`"),
        (vec!["--stack", "2000"], "2000"),
        (vec!["--bounds", "loose"], "unknown bounds policy `loose`"),
        (vec!["--approach", "unroll"], "unknown approach `unroll`"),
        (vec!["--variant", "x"], "unknown variant `x`"),
        (
            vec!["--approach", "vector-locals", "--variant", "binary"],
            "vector-locals has no variants (got `binary`)",
        ),
        (
            vec!["--approach", "global-stack", "--variant", "linear"],
            "global-stack has no variant `linear`: thread-major or interleaved",
        ),
        (
            vec!["--builder", "kd"],
            "unknown BVH builder `kd`: median, sah or obvhs",
        ),
        (vec!["--variant", "binary"], "--variant needs --approach"),
        (vec!["--brute-force"], "cpu-ref"),
        (
            vec!["--backend", "cpu-ref", "--approach", "vector-locals"],
            "cpu-ref",
        ),
    ] {
        let a = lalo()
            .arg("render")
            .args(if args.contains(&"--backend") {
                &[][..]
            } else {
                &["--backend", "interp"][..]
            })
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

/// The size and RGBA8 pixels of a PNG.
fn png_pixels(path: &std::path::Path) -> ((u32, u32), Vec<u8>) {
    let file = std::fs::File::open(path).unwrap();
    let mut dec = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size()];
    let info = dec.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    ((info.width, info.height), buf)
}

#[test]
fn shade_draws_a_counters_heatmap_above_its_legend_and_normal_is_the_image() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("r.png");
    let base = [
        "--backend",
        "native",
        "--scene",
        "builtin:small",
        "--size",
        "32x24",
    ];
    let plain = render(&dir, &base);
    let (size, image) = png_pixels(&png);
    assert_eq!(size, (32, 24));
    assert!(plain.json.get("shade").is_none());
    render(&dir, &[&base[..], &["--shade", "normal"]].concat());
    assert_eq!(png_pixels(&png).1, image, "--shade normal is the image");
    let nodes = render(&dir, &[&base[..], &["--shade", "nodes"]].concat());
    let ((w, h), heat) = png_pixels(&png);
    assert_eq!(w, 32);
    assert_eq!(h, 24 + lalo_raytrace::heatmap::legend_height());
    let shade = &nodes.json["shade"];
    assert_eq!(shade["counter"], "nodes");
    let (min, median, max) = (f(&shade["min"]), f(&shade["median"]), f(&shade["max"]));
    assert!(min <= median && median < max, "{shade}");
    // The pixels carry the map's colours of the range's ends somewhere, and the image is not the plain one.
    let lo = lalo_raytrace::heatmap::viridis(0.0);
    let hi = lalo_raytrace::heatmap::viridis(1.0);
    let top = &heat[..32 * 24 * 4];
    assert!(top.chunks(4).any(|p| p[..3] == lo) && top.chunks(4).any(|p| p[..3] == hi));
    assert_ne!(top, &image[..]);
    assert_eq!(nodes.json["hit_checksum"], plain.json["hit_checksum"]);
    assert!(
        nodes.stdout.contains("shade nodes: per pixel min"),
        "{}",
        nodes.stdout
    );
    // The counters come from the instrumented kernel, run beside the timed one with equal outputs.
    let counted = &nodes.json["counters"];
    assert_eq!(
        counted["compiled_in"],
        serde_json::json!(["visits", "triangle_tests", "restarts"])
    );
    assert_eq!(counted["timed_checksum"], counted["instrumented_checksum"]);
    assert!(
        nodes.stdout.contains("triangles tested"),
        "{}",
        nodes.stdout
    );
    let tris = render(&dir, &[&base[..], &["--shade", "triangles"]].concat());
    assert_eq!(tris.json["shade"]["counter"], "triangles");
    assert!(
        f(&tris.json["shade"]["max"]) > max,
        "more triangles than nodes somewhere"
    );
    let lean = render(&dir, &[&base[..], &["--no-counters"]].concat());
    assert!(lean.json["counters"].is_null() && lean.json["nodes_visited_per_ray"].is_null());
    assert_eq!(lean.json["hit_checksum"], plain.json["hit_checksum"]);
    assert_eq!(png_pixels(&png).1, image, "--no-counters: the same image");
    let simt = ["--backend", "simt", "--shade", "simt-efficiency"];
    let eff = render(&dir, &[&base[2..], &simt[..]].concat());
    let shade = &eff.json["shade"];
    assert_eq!(shade["counter"], "simt-efficiency");
    let (lo, hi) = (f(&shade["min"]), f(&shade["max"]));
    let overall = 100.0 * f(&eff.json["simt"]["efficiency"]);
    assert!(
        lo <= overall.ceil() && overall.floor() <= hi && hi <= 100.0,
        "{shade} {overall}"
    );
}

#[test]
fn a_shade_the_render_cannot_draw_is_an_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.png");
    for (args, says) in [
        (
            &["--backend", "cpu-ref", "--shade", "nodes"][..],
            "--backend cpu-ref leaves no per-pixel counters",
        ),
        (&["--shade", "heat"][..], "shade"),
        (
            &["--shade", "stack", "--bvh-width", "4"][..],
            "--bvh-width 2",
        ),
        (
            &["--shade", "nodes", "--rays", "ao"][..],
            "traces a ray set",
        ),
        (
            &["--shade", "triangles", "--no-counters"][..],
            "--no-counters leaves out the instrumented kernel",
        ),
        (
            &["--shade", "simt-efficiency", "--backend", "native"][..],
            "give --backend simt",
        ),
    ] {
        let o = lalo()
            .args(["render", "--scene", "builtin:cornell", "--size", "8x6"])
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!out.exists(), "{args:?}: a refused shade writes no image");
    }
}

#[test]
fn the_mismatch_overlay_marks_exactly_the_pixels_the_report_counts() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("r.png");
    // Without the robustness measures the far sheet's shared edges tie and some rays slip through.
    let base = [
        "--backend",
        "native",
        "--scene",
        "builtin:far-sheet",
        "--robust",
        "minimal",
        "--size",
        "64x48",
    ];
    render(&dir, &base);
    let (_, plain) = png_pixels(&png);
    let r = render(&dir, &[&base[..], &["--shade", "mismatch"]].concat());
    let (size, marked) = png_pixels(&png);
    assert_eq!(size, (64, 48), "the overlay keeps the image's size");
    let shade = &r.json["shade"];
    let n = |k: &str| shade[k].as_u64().unwrap_or_else(|| panic!("{shade}: {k}")) as usize;
    let (ties, mismatches, holes) = (n("ties"), n("mismatches"), n("holes"));
    let reference = &r.json["reference"];
    assert_eq!(
        ties + mismatches + holes,
        reference["mismatch_pixels"].as_u64().unwrap() as usize
    );
    assert_eq!(holes, reference["holes"].as_u64().unwrap() as usize);
    assert!(ties > 0 && mismatches > 0, "{shade}");
    use lalo_raytrace::heatmap::PixelError;
    let count = |e: PixelError| {
        marked
            .chunks(4)
            .zip(plain.chunks(4))
            .filter(|(m, p)| m[..3] == e.rgb() && m != p)
            .count()
    };
    assert_eq!(count(PixelError::Tie), ties);
    assert_eq!(count(PixelError::Mismatch), mismatches);
    assert_eq!(count(PixelError::Hole), holes);
    let changed = marked
        .chunks(4)
        .zip(plain.chunks(4))
        .filter(|(m, p)| m != p)
        .count();
    assert_eq!(changed, ties + mismatches + holes, "no other pixel changes");
}

#[test]
fn the_stack_shade_is_the_references_depth() {
    let dir = tempfile::tempdir().unwrap();
    let base = [
        "--backend",
        "native",
        "--scene",
        "builtin:small",
        "--size",
        "32x24",
    ];
    let r = render(&dir, &[&base[..], &["--shade", "stack"]].concat());
    let shade = &r.json["shade"];
    assert_eq!(shade["counter"], "stack");
    assert_eq!(shade["max"], r.json["stack_depth"]["max"]);
    assert!(shade["max"].as_u64().unwrap() <= r.json["stack_depth"]["bound"].as_u64().unwrap());
}
