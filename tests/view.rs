//! `lalo view` in a real window: under Xvfb (installed by the setup script) with the Vulkan adapter that can
//! present to it (lavapipe in CI). Screenshots are read back from the presented surface texture, and each is
//! compared pixel for pixel with `lalo render`'s image of the same camera.
//!
//! Fails when Xvfb or the adapter is missing, unless `LALO_SKIP_GPU_TESTS=1`.

use assert_cmd::cargo::cargo_bin;
use std::path::Path;
use std::process::{Command, Output};
use std::sync::Mutex;

/// A view of builtin:small from above its front right corner; most pixels hit.
const CAMERA: &str = "eye=24,19,30;target=-1.2,0,-2.4;fov=40";
const SIZE: &str = "96x72";
/// The scene, size and camera that `lalo view` and `lalo render` both get.
const SCENE: [&str; 6] = [
    "--scene",
    "builtin:small",
    "--size",
    SIZE,
    "--camera",
    CAMERA,
];

fn skip() -> bool {
    let skip = std::env::var("LALO_SKIP_GPU_TESTS").is_ok_and(|v| v == "1");
    if skip {
        eprintln!("LALO_SKIP_GPU_TESTS=1: skipping a window test");
    }
    skip
}

/// One Xvfb at a time: `xvfb-run -a` picks a free display number, and two started at once can pick the same.
static XVFB: Mutex<()> = Mutex::new(());

/// Runs `lalo view ARGS` under a fresh Xvfb display.
fn view(args: &[&str]) -> Output {
    let _one = XVFB.lock().unwrap_or_else(|p| p.into_inner());
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 640x480x24"])
        .arg(cargo_bin("lalo"))
        .arg("view")
        .args(SCENE)
        .args(args)
        .output()
        .expect("xvfb-run must be installed (scripts/setup-debian installs the package xvfb)");
    assert!(
        out.status.success(),
        "lalo view {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `lalo view` for `frames` frames, pressing `keys` one a frame and writing each frame to `shots`,
/// with `more` flags.
fn view_keys(frames: &str, keys: &str, shots: &Path, more: &[&str]) -> Output {
    let shots = shots.to_str().unwrap();
    let args = [
        &["--frames", frames, "--keys", keys, "--screenshots", shots],
        more,
    ]
    .concat();
    view(&args)
}

/// The pixels of frame `i` as `--screenshots` wrote it to `shots`.
fn screenshot(shots: &Path, i: usize) -> Vec<u8> {
    pixels(&shots.join(format!("frame-{i:04}.png")))
}

/// `lalo render`'s image of the same scene and camera, and its report.
fn render(dir: &Path, backend: &str) -> (Vec<u8>, serde_json::Value) {
    render_with(dir, backend, &SCENE, &["--backend", backend])
}

/// `lalo render SCENE MORE`'s image and report, its files named after `name`.
fn render_with(
    dir: &Path,
    name: &str,
    scene: &[&str],
    more: &[&str],
) -> (Vec<u8>, serde_json::Value) {
    let png = dir.join(format!("render-{name}.png"));
    let report = dir.join(format!("render-{name}.json"));
    let out = Command::new(cargo_bin("lalo"))
        .arg("render")
        .args(scene)
        .args(more)
        .arg("--out")
        .arg(&png)
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    (pixels(&png), json(&report))
}

/// The RGBA8 pixels of a PNG, checked to be 96x72.
fn pixels(path: &Path) -> Vec<u8> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut dec = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; dec.output_buffer_size()];
    let info = dec.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (96, 72), "{}", path.display());
    assert_eq!(info.color_type, png::ColorType::Rgba, "{}", path.display());
    buf.truncate(info.buffer_size());
    buf
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Pixels that differ between two RGBA8 images.
fn differing(a: &[u8], b: &[u8]) -> usize {
    assert_eq!(a.len(), b.len());
    a.chunks_exact(4)
        .zip(b.chunks_exact(4))
        .filter(|(p, q)| p != q)
        .count()
}

#[test]
fn the_presented_frame_is_lalo_renders_image() {
    if skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (want, report) = render(dir.path(), "wgsl");
    // Most pixels hit something, so the comparison is about the scene, not the background.
    let background = want.chunks_exact(4).filter(|p| p == &&want[..4]).count();
    assert!(
        background < want.len() / 8,
        "{background} background pixels"
    );

    let shot = dir.path().join("view.png");
    let rep = dir.path().join("view.json");
    view(&[
        "--frames",
        "3",
        "--screenshot",
        shot.to_str().unwrap(),
        "--report",
        rep.to_str().unwrap(),
    ]);
    assert_eq!(differing(&pixels(&shot), &want), 0);

    let r = json(&rep);
    let frames = r["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    // The bytes are counted where the viewer queues a write or maps a buffer. Only the camera goes up,
    // every frame: one uniform block (5 header words, 12 camera floats and the projection flag: 72 bytes, padded to 16) for the one
    // dispatch tile at this size. Only the readout comes down: two 8-byte timestamps and the 4-byte
    // overflow count (the count alone without timestamp queries). The scene went up once.
    let down = match r["timing"].as_str() {
        Some("timestamp") => 20,
        _ => 4,
    };
    for f in frames {
        assert_eq!(f["camera_bytes_up"], 80, "{f}");
        assert_eq!(f["readout_bytes_down"], down, "{f}");
        assert_eq!(f["overflow_pixels"], 0);
    }
    assert_eq!(r["bytes_up_per_frame"], 80);
    assert_eq!(r["bytes_down_per_frame"], down);
    assert!(frames[0]["upload_bytes"].as_u64().unwrap() > 10_000);
    assert_eq!(frames[1]["upload_bytes"], 0);
    assert_eq!(frames[2]["upload_bytes"], 0);
    // The screenshot maps the copied texture: 96 RGBA8 pixels a row, each row padded to 256 bytes.
    assert_eq!(frames[2]["screenshot_bytes_down"], 512 * 72);
    assert_eq!(frames[1]["screenshot_bytes_down"], 0);
    assert_eq!(r["adapter"], report["adapter"]);
}

#[test]
fn switching_lowering_and_backend_mid_run_keeps_the_image() {
    if skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (want, _) = render(dir.path(), "wgsl");
    let (want_spv, _) = render(dir.path(), "spv");
    assert_eq!(differing(&want, &want_spv), 0);
    let shots = dir.path().join("shots");
    let rep = dir.path().join("view.json");
    // Five lowering switches, then SPIR-V, then the short stack: every frame a different kernel.
    view_keys("8", "lllllbt", &shots, &["--report", rep.to_str().unwrap()]);
    let r = json(&rep);
    let frames = r["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 8);
    let mut lowerings: Vec<&str> = frames
        .iter()
        .map(|f| f["lowering"].as_str().unwrap())
        .collect();
    lowerings.dedup();
    assert_eq!(lowerings.len(), 6, "{lowerings:?}");
    assert_eq!(frames[5]["backend"], "wgsl");
    assert_eq!(frames[6]["backend"], "spv");
    assert_eq!(frames[7]["traversal"], "short-stack");
    for (i, f) in frames.iter().enumerate() {
        assert!(
            f["compile_ms"].as_f64().is_some(),
            "frame {i} recompiled: {f}"
        );
        let got = screenshot(&shots, i);
        assert_eq!(differing(&got, &want), 0, "frame {i}: {f}");
    }
}

#[test]
fn the_camera_moves_and_comes_back() {
    if skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (want, _) = render(dir.path(), "wgsl");
    let shots = dir.path().join("shots");
    let out_dir = dir.path().join("p");
    let out = view_keys(
        "4",
        "drp",
        &shots,
        &["--out-dir", out_dir.to_str().unwrap()],
    );
    let frame = |i: usize| screenshot(&shots, i);
    // Orbited: a visibly different image (what was presented, not a stale buffer); reset: the same again.
    assert!(differing(&frame(1), &want) > 96 * 72 / 10);
    assert_eq!(differing(&frame(2), &want), 0);
    assert_eq!(differing(&frame(3), &want), 0);
    // The screenshot key wrote the frame and a report with the render's checksum.
    let p = out_dir.join("lalo-view-0003.png");
    assert_eq!(differing(&pixels(&p), &want), 0);
    let (_, report) = render(dir.path(), "wgsl");
    let shot = json(&p.with_extension("json"));
    assert_eq!(shot["hit_checksum"], report["hit_checksum"]);
    // The first frame's lowering is auto's choice for lavapipe, as standard error says.
    let err = String::from_utf8_lossy(&out.stderr);
    let chosen = err
        .lines()
        .find_map(|l| l.strip_prefix("auto: "))
        .and_then(|l| l.split_whitespace().next())
        .unwrap_or_else(|| panic!("no auto line in {err}"));
    assert!(err.contains("on lavapipe"), "{err}");
    assert_eq!(shot["frame"]["lowering"], chosen);
}

/// A ray set (`--rays`, `--ray-order shuffled`) goes through the host every frame: each presented frame is
/// `lalo render`'s image of that frame's camera and ray kind, through an orbit and back, and the report
/// counts what crossed.
#[test]
fn a_ray_set_is_made_from_each_frames_hits() {
    if skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    for (rays, order) in [
        ("ao:samples=2", "coherent"),
        ("shadow", "coherent"),
        ("primary", "shuffled"),
    ] {
        let name = format!("{}-{order}", rays.replace([':', '='], "-"));
        let shots = dir.path().join(&name);
        let rep = dir.path().join(format!("{name}.json"));
        let flags = ["--rays", rays, "--ray-order", order, "--backend", "wgsl"];
        let more = [&flags[..4], &["--report", rep.to_str().unwrap()]].concat();
        view_keys("3", "dr", &shots, &more);
        let r = json(&rep);
        assert_eq!(r["timing"], "host", "{rays}");
        let frames = r["frames"].as_array().unwrap();
        let (want, first) = render_with(dir.path(), &name, &SCENE, &flags);
        for (i, f) in frames.iter().enumerate() {
            let got = screenshot(&shots, i);
            // The frame's own camera and ray kind (defaults resolved once, at the first camera).
            let camera = f["camera"].as_str().unwrap();
            let kind = f["rays"]["kind"].as_str().unwrap();
            let scene = [
                "--scene",
                "builtin:small",
                "--size",
                SIZE,
                "--camera",
                camera,
            ];
            let at = format!("{name}-{i}");
            let (image, report) = render_with(
                dir.path(),
                &at,
                &scene,
                &["--rays", kind, "--ray-order", order, "--backend", "wgsl"],
            );
            assert_eq!(differing(&got, &image), 0, "{rays} {order} frame {i}: {f}");
            for key in [
                "kind",
                "order",
                "count",
                "primary_hits",
                "skipped",
                "hits",
                "hit_checksum",
            ] {
                assert_eq!(
                    f["rays"][key], report["rays"][key],
                    "{rays} frame {i}: {key}"
                );
            }
            // The first and the reset frame are the render of the flags given; the orbit is another image.
            if i == 1 {
                assert!(differing(&got, &want) > 96 * 72 / 10, "{rays} {order}");
            } else {
                assert_eq!(differing(&got, &want), 0, "{rays} {order} frame {i}");
                assert_eq!(f["rays"]["hit_checksum"], first["rays"]["hit_checksum"]);
            }
            // Up: the camera's uniform block, a full ray buffer (7 floats a ray, room for every pixel's
            // rays) and the image; down: every output of both kernels (four 4-byte words per invocation:
            // the timed kernels have no counters).
            let per_hit = if rays.starts_with("ao") { 2 } else { 1 };
            let capacity = 96 * 72 * per_hit;
            assert_eq!(
                f["camera_bytes_up"],
                80 + capacity * 28 + 96 * 72 * 4,
                "{f}"
            );
            assert_eq!(f["readout_bytes_down"], 4 * 4 * (96 * 72 + capacity), "{f}");
        }
    }
}

/// The `v` key cycles the shades live: each presented frame is `lalo render --shade`'s PNG of the same view,
/// a heatmap's kernel rendering the window's height less the legend's, and the frame's report has the
/// render's `shade`.
#[test]
fn the_shade_key_draws_what_lalo_render_shade_draws() {
    if skip() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let shots = dir.path().join("shots");
    let rep = dir.path().join("view.json");
    // One lowering for both, so that the SIMT model's warps run the same code.
    let lowering = ["--approach", "vector-locals"];
    let more = [&lowering[..], &["--report", rep.to_str().unwrap()]].concat();
    view_keys("7", "vvvvvv", &shots, &more);
    let r = json(&rep);
    let frames = r["frames"].as_array().unwrap();
    let legend = lalo_raytrace::heatmap::legend_height();
    let shades = [
        "normal",
        "nodes",
        "triangles",
        "restarts",
        "stack",
        "mismatch",
        "simt-efficiency",
    ];
    for (i, shade) in shades.iter().enumerate() {
        let f = &frames[i];
        let rows = match *shade {
            "normal" | "mismatch" => 72,
            _ => 72 - legend,
        };
        let size = format!("96x{rows}");
        let scene = [
            "--scene",
            "builtin:small",
            "--size",
            &size,
            "--camera",
            CAMERA,
        ];
        // The SIMT model's efficiency is `lalo render --backend simt`'s; the view runs the model on its kernel.
        let backend = if *shade == "simt-efficiency" {
            "simt"
        } else {
            "wgsl"
        };
        let flags = [&lowering[..], &["--backend", backend, "--shade", shade]].concat();
        let (want, report) = render_with(dir.path(), shade, &scene, &flags);
        assert_eq!(
            differing(&screenshot(&shots, i), &want),
            0,
            "frame {i}, {shade}: {f}"
        );
        assert_eq!(f["height"], rows, "{f}");
        match *shade {
            "normal" => assert!(f["shade"].is_null() && f["kernel_ms"].is_number(), "{f}"),
            _ => assert_eq!(f["shade"], report["shade"], "frame {i}"),
        }
        // The instrumented kernel's frames have no time.
        let counter = matches!(*shade, "nodes" | "triangles" | "restarts");
        assert_eq!(f["kernel_ms"].is_null(), counter, "{f}");
    }
    assert_eq!(r["timing"], "host");
}

#[test]
fn without_a_display_it_says_what_to_do() {
    let out = Command::new(cargo_bin("lalo"))
        .args(["view", "--scene", "builtin:small", "--frames", "1"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no display"), "{err}");
    assert!(err.contains("lalo render"), "{err}");
    assert!(err.contains("xvfb-run"), "{err}");
}

#[test]
fn bad_flags_are_refused_before_a_window_opens() {
    for (args, says) in [
        (vec!["--keys", "lk"], "`k` at position 2"),
        (
            vec!["--backend", "interp"],
            "runs the kernel on the Vulkan adapter",
        ),
        (
            vec!["--backend", "cuda"],
            "runs the kernel on the Vulkan adapter",
        ),
        (vec!["--screenshot", "x.png"], "give --frames"),
        (vec!["--frames", "0"], "at least 1"),
        (vec!["--shade", "nodes", "--rays", "ao"], "traces a ray set"),
    ] {
        let out = Command::new(cargo_bin("lalo"))
            .args(["view", "--scene", "builtin:small"])
            .args(&args)
            .env_remove("DISPLAY")
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
}
