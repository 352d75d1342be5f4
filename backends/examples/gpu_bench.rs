//! Benchmark: every lowering of `lower-locals` on examples/stack_dfs.lalo with stacks of N = 4, 16, 64
//! over a 1024x1024 grid (as 1D, one invocation per point), WGSL and SPIR-V, on the chosen adapter.
//! Where a global-stack scratch buffer exceeds the adapter's storage-binding limit, thread-major is split
//! into several dispatches and interleaved is refused.
//!
//! `cargo run --release -p lalo-backends --example gpu_bench [-- REPEATS [CSV]]`; `LALO_ADAPTER` picks the
//! adapter. With CSV, the rows are also written there (`paper/render/regenerate` writes `paper/render/data/gpu_bench.csv`).

use lalo_backends::gpu::{Gpu, GpuRunOptions, ShaderInput};
use lalo_backends::inputs::random_inputs;
use lalo_backends::{spirv, wgsl};
use lalo_ir::text::parse_module;
use lalo_ir::BoundsPolicy;
use lalo_passes::lower::LOWERINGS;
use lalo_passes::manager::{run_pipeline, RunOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let repeats: u32 = std::env::args().nth(1).map_or(Ok(5), |s| s.parse())?;
    let csv_path = std::env::args().nth(2);
    let mut csv = String::from(
        "adapter,stack,approach,shader,median_ms,min_ms,max_ms,runs,timing,dispatches,error\n",
    );
    let src = include_str!("../../examples/stack_dfs.lalo");
    let gpu = Gpu::new(None)?;
    let a = gpu.adapter();
    println!(
        "adapter: {} ({}, {}, {})",
        a.name, a.driver, a.driver_info, a.device_type
    );
    println!("| N | approach | shader | median ms | min-max ms | timing | dispatches |");
    println!("|---|---|---|---|---|---|---|");
    for n in [4u32, 16, 64] {
        let text = src
            .replace("vec_fill<16>", &format!("vec_fill<{n}>"))
            .replace("grid(256)", "grid(1048576)");
        let m = parse_module(&text).map_err(|e| e.render("stack_dfs.lalo", &text))?;
        for lowering in LOWERINGS {
            let name = lowering.approach.to_string();
            let p = lowering.approach.pipeline(BoundsPolicy::default());
            let lowered = match run_pipeline(&p, m.clone(), &RunOptions::default(), &mut |_| {}) {
                Ok((m, _)) => m,
                Err(e) => {
                    println!("| {n} | {name} | - | lowering failed: {e} | | | |");
                    continue;
                }
            };
            let k = &lowered.kernels[0];
            let inputs = random_inputs(k, 1, (1024 * 1024, 1));
            // A shader that cannot be emitted (e.g. beyond a function-space limit) is a row of its own.
            let emitted = [
                (
                    "wgsl",
                    wgsl::emit(k, &wgsl::WgslOptions::default())
                        .map(ShaderInput::Wgsl)
                        .map_err(|e| e.to_string()),
                ),
                (
                    "spv",
                    spirv::emit(k, &spirv::SpirvOptions::default())
                        .map(ShaderInput::Spirv)
                        .map_err(|e| e.to_string()),
                ),
            ];
            let mut shaders = Vec::new();
            for (kind, shader) in emitted {
                match shader {
                    Ok(s) => shaders.push(s),
                    Err(e) => {
                        println!("| {n} | {name} | {kind} | emit error: {e} | | | |");
                        let e = e.replace([',', '\n'], ";");
                        csv.push_str(&format!("\"{}\",{n},{name},{kind},,,,0,,,{e}\n", a.name));
                    }
                }
            }
            for shader in &shaders {
                let o = GpuRunOptions {
                    warmup: 1,
                    repeats,
                    ..GpuRunOptions::default()
                };
                match gpu.run(k, shader, &inputs, &o) {
                    Ok(r) => {
                        let d = r.timing.dispatch_ms;
                        csv.push_str(&format!(
                            "\"{}\",{n},{name},{},{:.4},{:.4},{:.4},{repeats},{},{},\n",
                            a.name,
                            shader.kind(),
                            d.median,
                            d.min,
                            d.max,
                            r.timing.source.name(),
                            r.tiles.len()
                        ));
                        println!(
                            "| {n} | {name} | {} | {:.2} | {:.2}-{:.2} | {} | {} |",
                            shader.kind(),
                            d.median,
                            d.min,
                            d.max,
                            r.timing.source.name(),
                            r.tiles.len()
                        );
                    }
                    Err(e) => {
                        println!("| {n} | {name} | {} | error: {e} | | | |", shader.kind());
                        let e = e.to_string().replace([',', '\n'], ";");
                        csv.push_str(&format!(
                            "\"{}\",{n},{name},{},,,,0,,,{e}\n",
                            a.name,
                            shader.kind()
                        ));
                    }
                }
            }
        }
    }
    if let Some(path) = csv_path {
        std::fs::write(&path, csv)?;
        println!("wrote {path}");
    }
    Ok(())
}
