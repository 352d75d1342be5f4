//! Benchmark (not a test): build times of both builders on `builtin:study` and the reference renderer's
//! Mrays/s at 640x480. Run with `RAYON_NUM_THREADS=2 cargo run --release -p lalo-raytrace --example bench`.

use lalo_raytrace::bvh::{self, Builder, SahParams};
use lalo_raytrace::reference::{self, Accel};
use lalo_raytrace::{hit_checksum, Camera, Scene};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let spec = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "builtin:study".into());
    let t = Instant::now();
    let (scene, report) = Scene::load(&spec)?;
    println!(
        "{spec}: {report}; loaded in {:.0} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    println!("threads: {}", reference::worker_threads());
    let camera = Camera::framing(&scene.bounds);
    let (w, h) = (640, 480);
    for builder in [
        Builder::Median { leaf_size: 30 },
        Builder::Sah(SahParams::default()),
    ] {
        let builds: Vec<f64> = (0..3)
            .map(|_| bvh::build(&scene, &builder).map(|b| b.stats.build_ms))
            .collect::<anyhow::Result<_>>()?;
        let bvh = bvh::build(&scene, &builder)?;
        bvh::validate(&bvh, &scene)?;
        let s = &bvh.stats;
        println!(
            "{}: build {:.0} ms median of 3 ({:.0}..{:.0}); {s}, stack bound {}",
            builder.name(),
            median(builds.clone()),
            builds.iter().cloned().fold(f64::INFINITY, f64::min),
            builds.iter().cloned().fold(0.0, f64::max),
            bvh.stack_bound()
        );
        reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h)?; // warm-up
        let mut times = Vec::new();
        let mut frame = None;
        for _ in 0..5 {
            let t = Instant::now();
            frame = Some(reference::render(&scene, Accel::Bvh(&bvh), &camera, w, h)?);
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let frame = frame.expect("five renders");
        let m = median(times.clone());
        println!(
            "  render {w}x{h}: {m:.0} ms median of 5 ({:.0}..{:.0}), {:.2} Mrays/s, max stack {}, checksum {:#010x}",
            times.iter().cloned().fold(f64::INFINITY, f64::min),
            times.iter().cloned().fold(0.0, f64::max),
            f64::from(w * h) / (m * 1e3),
            frame.stats.max_stack,
            hit_checksum(&frame.ids)
        );
    }
    Ok(())
}
