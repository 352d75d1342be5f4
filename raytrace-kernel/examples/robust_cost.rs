//! Time and error of each robustness feature: `builtin:study` with `auto` against the original three
//! measures, and the stress scenes with every feature and with each one left out.
//!
//! `cargo run --release -p lalo-raytrace --example robust_cost` (needs a Vulkan adapter). The stress scenes are
//! `builtin:far-sheet`, `builtin:tiny-on-ground` and `builtin:ortho-cube`; `paper/robust/regenerate` measures the
//! same with `lalo bench render` and writes `paper/robust/README.md`.

use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, Shared};
use lalo_raytrace::robust::{Feature, RobustChoice, Robustness};
use lalo_raytrace::{reference, Accel, Camera, Scene};

fn row(
    scene: &Scene,
    camera: Camera,
    size: (u32, u32),
    repeat: u32,
    choices: &[(String, RobustChoice)],
) {
    let builder = Builder::Median { leaf_size: 30 };
    let bvh = bvh::build(scene, &builder).unwrap();
    let refr = reference::render(scene, Accel::Bvh(&bvh), &camera, size.0, size.1).unwrap();
    for (name, choice) in choices {
        let cfg = RenderConfig {
            lowering: Some(Approach::VectorLocals),
            camera: Some(camera),
            reference: true,
            repeat,
            robustness: *choice,
            ..RenderConfig::new("", Backend::Kernel(&lalo_targets::WGSL), size.0, size.1)
        };
        let shared = Shared {
            bvh: Some(&bvh),
            reference: Some(&refr),
        };
        let o = pipeline::render_shared(&cfg, scene, shared, &mut |_| {}).unwrap();
        let r = &o.report;
        let c = r.reference.unwrap();
        let on: Vec<&str> = r
            .robust
            .iter()
            .filter(|(_, s)| **s == "included")
            .map(|(f, _)| *f)
            .collect();
        println!(
            "| {} | {name} | {:.1} ({:.1}-{:.1}) | {:#010x} | {:.4}% | {} | {} |",
            scene.name,
            r.render_ms_median,
            r.render_ms_min,
            r.render_ms_max,
            r.hit_checksum,
            100.0 * c.mismatch_fraction,
            c.holes,
            on.join(" ")
        );
    }
}

fn main() {
    println!(
        "adapter: {}",
        lalo_backends::gpu::Gpu::new(None).unwrap().adapter().name
    );
    println!("| scene | robust | ms median (min-max) | checksum | id mismatch | holes | included |\n|---|---|---|---|---|---|---|");
    let (study, _) = Scene::load("builtin:study").unwrap();
    let cam = Camera::framing(&study.bounds);
    let today = RobustChoice::Set(Robustness::default());
    row(
        &study,
        cam,
        (640, 480),
        10,
        &[
            ("today (safe-inverse,ize,watertight)".into(), today),
            ("auto".into(), RobustChoice::Auto),
            ("today, again".into(), today),
            ("auto, again".into(), RobustChoice::Auto),
            ("full".into(), RobustChoice::Set(Robustness::FULL)),
        ],
    );
    // The stress scenes of `builtin`, each with its own view (`paper/robust/regenerate` measures the same
    // with `lalo bench render`).
    let stress: Vec<(Scene, Camera)> = ["far-sheet", "tiny-on-ground", "ortho-cube"]
        .into_iter()
        .map(|name| {
            let (s, _) = Scene::load(&format!("builtin:{name}")).unwrap();
            let view = s.view.unwrap();
            (s, view)
        })
        .collect();
    for (scene, camera) in &stress {
        let mut choices = vec![
            ("auto".to_string(), RobustChoice::Auto),
            ("full".into(), RobustChoice::Set(Robustness::FULL)),
            ("today".into(), today),
        ];
        for f in Feature::ALL {
            choices.push((
                format!("full - {}", f.name()),
                RobustChoice::Set(Robustness::FULL.with(f, false)),
            ));
        }
        let size = if scene.name.contains("cube") {
            (256, 256)
        } else {
            (200, 150)
        };
        row(scene, *camera, size, 5, &choices);
    }
}
