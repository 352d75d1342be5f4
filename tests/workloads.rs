//! The four workloads beyond raytracing (`examples/knn.lalo`, `median.lalo`, `histogram.lalo`, `rpn.lalo`)
//! against oracles written independently in plain Rust: the interpreter under every lowering at several
//! sizes, and WGSL and SPIR-V on the Vulkan adapter under every lowering (`LALO_SKIP_GPU_TESTS=1` skips the
//! GPU part). Every operation the workloads use is exact, so outputs are compared bit for bit (any NaN
//! equals any NaN, the one freedom `docs/ir.md` gives a target besides f32 div, sqrt and fma).

use lalo_backends::gpu::{Gpu, GpuRunOptions, ShaderInput, INSTALL_HINT};
use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_backends::{spirv, wgsl};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};

/// The example `name` with its size set to `n`, parsed and verified.
fn sized(name: &str, n: u32) -> Kernel {
    let path = format!("{}/examples/{name}.lalo", env!("CARGO_MANIFEST_DIR"));
    let src = std::fs::read_to_string(&path).unwrap();
    let (text, found) = lalo_bench::compile_time::substitute_size(&src, n);
    assert!(found > 0, "{name}: no vec_fill");
    let m =
        lalo_ir::text::parse_module(&text).unwrap_or_else(|e| panic!("{}", e.render(&path, &text)));
    lalo_ir::verify::verify_module(&m, &Default::default())
        .unwrap_or_else(|e| panic!("{name}: {e:?}"));
    m.kernels.into_iter().next().unwrap()
}

fn lowered(k: &Kernel, a: Approach) -> Kernel {
    let m = Module {
        kernels: vec![k.clone()],
    };
    run_pipeline(
        &a.pipeline(BoundsPolicy::Restrict),
        m,
        &RunOptions::default(),
        &mut |_| {},
    )
    .unwrap_or_else(|e| panic!("{} under {a}: {e}", k.name))
    .0
    .kernels
    .remove(0)
}

/// A small deterministic generator (SplitMix64), independent of the library's.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 32) as u32
    }

    /// A float on a coarse grid in [-4, 4), so that ties and repeats occur.
    fn coarse(&mut self) -> f32 {
        (self.next() % 64) as f32 / 8.0 - 4.0
    }
}

/// One workload: its example, the inputs of a run, and the oracle's outputs as words per output.
struct Case {
    what: String,
    kernel: Kernel,
    inputs: Inputs,
    want: Vec<Vec<u32>>,
}

fn same_word(elem: lalo_ir::Scalar, got: u32, want: u32) -> bool {
    let nan = |w: u32| f32::from_bits(w).is_nan();
    got == want || (elem == lalo_ir::Scalar::F32 && nan(got) && nan(want))
}

fn check(case: &Case, how: &str, got: &[BufferData]) {
    assert_eq!(got.len(), case.want.len(), "{} {how}: outputs", case.what);
    for ((g, w), o) in got.iter().zip(&case.want).zip(&case.kernel.outputs) {
        assert_eq!(
            g.words.len(),
            w.len(),
            "{} {how}: length of `{}`",
            case.what,
            o.name
        );
        if let Some(i) = (0..w.len()).find(|&i| !same_word(g.elem, g.words[i], w[i])) {
            panic!(
                "{} {how}: output `{}` differs at invocation {i}: got {:#010x} ({:?}), oracle {:#010x}",
                case.what,
                o.name,
                g.words[i],
                g.get(i),
                w[i]
            );
        }
    }
}

// ---- the oracles ---------------------------------------------------------------------------------

fn knn(k: u32) -> Case {
    let kernel = sized("knn", k);
    let mut rng = Rng(1);
    let queries: Vec<f32> = (0..128).map(|_| rng.coarse()).collect();
    let points: Vec<f32> = (0..256).map(|_| rng.coarse()).collect();
    let (mut kth, mut nearest, mut ids) = (vec![], vec![], vec![]);
    for q in 0..64 {
        let (qx, qy) = (queries[2 * q], queries[2 * q + 1]);
        let mut cands: Vec<(f32, u32)> = (0..128u32)
            .map(|c| {
                let dx = points[2 * c as usize] - qx;
                let dy = points[2 * c as usize + 1] - qy;
                (dx * dx + dy * dy, c)
            })
            .filter(|(d, _)| *d < f32::INFINITY)
            .collect();
        cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        cands.resize(cands.len().max(k as usize), (f32::INFINITY, u32::MAX));
        let best = &cands[..k as usize];
        kth.push(best[k as usize - 1].0.to_bits());
        nearest.push(best[0].1);
        ids.push(best.iter().fold(2_166_136_261u32, |h, &(_, c)| {
            (h ^ c).wrapping_mul(16_777_619)
        }));
    }
    Case {
        what: format!("knn K={k}"),
        inputs: Inputs {
            grid: (64, 1),
            params: vec![],
            buffers: vec![
                BufferData::from_f32(&queries),
                BufferData::from_f32(&points),
            ],
        },
        kernel,
        want: vec![kth, nearest, ids],
    }
}

fn median(n: u32) -> Case {
    let kernel = sized("median", n);
    let (w, h) = (32i32, 16i32);
    let mut rng = Rng(2);
    let image: Vec<f32> = (0..w * h).map(|_| rng.coarse()).collect();
    let side = (1..=n).take_while(|s| s * s <= n).last().unwrap() as i32;
    let r = (side - 1) / 2;
    let (mut med, mut lo, mut hi) = (vec![], vec![], vec![]);
    for y in 0..h {
        for x in 0..w {
            let mut win = Vec::new();
            for dy in 0..side {
                for dx in 0..side {
                    let xx = (x + dx - r).clamp(0, w - 1);
                    let yy = (y + dy - r).clamp(0, h - 1);
                    win.push(image[(yy * w + xx) as usize]);
                }
            }
            win.sort_by(f32::total_cmp);
            med.push(win[win.len() / 2].to_bits());
            lo.push(win[0].to_bits());
            hi.push(win[win.len() - 1].to_bits());
        }
    }
    Case {
        what: format!("median N={n} ({side}x{side})"),
        inputs: Inputs {
            grid: (32, 16),
            params: vec![],
            buffers: vec![BufferData::from_f32(&image)],
        },
        kernel,
        want: vec![med, lo, hi],
    }
}

fn histogram(b: u32) -> Case {
    let kernel = sized("histogram", b);
    let mut rng = Rng(3);
    // Skewed data, so that modes differ between tiles.
    let data: Vec<u32> = (0..4096)
        .map(|i| {
            let r = rng.next();
            if r.is_multiple_of(3) {
                (i / 64) * 7
            } else {
                r
            }
        })
        .collect();
    let (mut mode, mut count, mut sum) = (vec![], vec![], vec![]);
    for t in 0..64usize {
        let mut bins = vec![0u32; b as usize];
        for &v in &data[t * 64..(t + 1) * 64] {
            bins[(v % b) as usize] += 1;
        }
        let best = (0..b as usize).fold(0, |m, i| if bins[i] > bins[m] { i } else { m });
        mode.push(best as u32);
        count.push(bins[best]);
        sum.push(bins.iter().enumerate().fold(0u32, |s, (i, &c)| {
            s.wrapping_mul(31)
                .wrapping_add(c.wrapping_mul(i as u32 + 1))
                .wrapping_add(7)
        }));
    }
    Case {
        what: format!("histogram B={b}"),
        inputs: Inputs {
            grid: (64, 1),
            params: vec![],
            buffers: vec![BufferData::from_u32(&data)],
        },
        kernel,
        want: vec![mode, count, sum],
    }
}

fn rpn(n: u32) -> Case {
    let kernel = sized("rpn", n);
    let mut rng = Rng(4);
    // Program p pushes with probability about (p + 1) / 9, so some programs overflow a small stack.
    let prog: Vec<u32> = (0..256)
        .map(|i| {
            let p = i / 32;
            let r = rng.next();
            if r % 9 <= p {
                r % 2 + 8 * (r >> 8)
            } else {
                2 + r % 6
            }
        })
        .collect();
    let consts: Vec<f32> = (0..256).map(|_| rng.coarse()).collect();
    let vals: Vec<f32> = (0..64).map(|_| rng.coarse()).collect();
    let (mut tops, mut depths, mut overflows) = (vec![], vec![], vec![]);
    for (x, &xv) in vals.iter().enumerate() {
        let base = (x % 8) * 32;
        let (mut st, mut over) = (Vec::<f32>::new(), 0u32);
        for pc in 0..32 {
            let push = |st: &mut Vec<f32>, over: &mut u32, v: f32| {
                if st.len() < n as usize {
                    st.push(v);
                } else {
                    *over += 1;
                }
            };
            match prog[base + pc] % 8 {
                0 => push(&mut st, &mut over, xv),
                1 => push(&mut st, &mut over, consts[base + pc]),
                6 if st.len() == n as usize => over += 1,
                6 => {
                    if let Some(&t) = st.last() {
                        st.push(t);
                    }
                }
                7 => {
                    st.pop();
                }
                op if st.len() >= 2 => {
                    let b = st.pop().unwrap();
                    let a = st.pop().unwrap();
                    st.push(match op {
                        2 => a + b,
                        3 => a - b,
                        4 => a * b,
                        _ => {
                            if a > b {
                                a
                            } else {
                                b
                            }
                        }
                    });
                }
                _ => {}
            }
        }
        tops.push(st.last().copied().unwrap_or(0.0).to_bits());
        depths.push(st.len() as u32);
        overflows.push(over);
    }
    Case {
        what: format!("rpn N={n}"),
        inputs: Inputs {
            grid: (64, 1),
            params: vec![],
            buffers: vec![
                BufferData::from_u32(&prog),
                BufferData::from_f32(&consts),
                BufferData::from_f32(&vals),
            ],
        },
        kernel,
        want: vec![tops, depths, overflows],
    }
}

// ---- the tests -----------------------------------------------------------------------------------

fn not_expand_tuples() -> Vec<Approach> {
    Approach::ALL
        .into_iter()
        .filter(|a| a.family() != "expand-tuples")
        .collect()
}

fn interp_every_lowering(case: &Case) {
    interp_lowerings(case, &Approach::ALL);
}

/// The interpreter on the kernel and under `lowerings` against the oracle. (At the largest sizes the tests
/// leave out expand-tuples, whose N-way selections make the unoptimised interpreter slow; the release-mode
/// `lalo bench run` sweep of paper/beyond checks them there.)
fn interp_lowerings(case: &Case, lowerings: &[Approach]) {
    let opts = InterpOptions::default();
    let got = run_kernel(&case.kernel, &case.inputs, &opts).expect("interpreter");
    check(case, "interpreter", &got);
    for &a in lowerings {
        let k = lowered(&case.kernel, a);
        let got = run_kernel(&k, &case.inputs, &opts).expect("interpreter");
        check(case, &format!("interpreter, {a}"), &got);
    }
}

#[test]
fn knn_matches_its_oracle_under_every_lowering() {
    for k in [1, 4, 16] {
        interp_every_lowering(&knn(k));
    }
    interp_lowerings(&knn(64), &not_expand_tuples());
}

#[test]
fn median_matches_its_oracle_for_3x3_and_5x5() {
    for n in [9, 25, 12] {
        interp_every_lowering(&median(n));
    }
}

#[test]
fn histogram_matches_its_oracle_from_8_to_256_bins() {
    for b in [8, 16, 64] {
        interp_every_lowering(&histogram(b));
    }
    interp_lowerings(&histogram(256), &not_expand_tuples());
}

#[test]
fn rpn_matches_its_oracle_and_counts_overflows() {
    for n in [2, 4, 16] {
        interp_every_lowering(&rpn(n));
    }
    assert!(
        rpn(4).want[2].iter().any(|&o| o > 0),
        "a small stack overflows"
    );
    assert!(
        rpn(16).want[1].iter().any(|&d| d > 4),
        "the stack grows past 4"
    );
}

/// WGSL and SPIR-V of every lowering on the Vulkan adapter, at one size per workload and a second where the
/// storage of the vector changes (a register vector at N <= 4, an array above).
#[test]
fn every_lowering_and_gpu_backend_matches_the_oracles() {
    let g = match Gpu::new(None) {
        Ok(g) => g,
        Err(e) if std::env::var("LALO_SKIP_GPU_TESTS").as_deref() == Ok("1") => {
            eprintln!("skipping GPU test (LALO_SKIP_GPU_TESTS=1): {e}");
            return;
        }
        Err(e) => panic!("no usable Vulkan adapter: {e}\n{INSTALL_HINT}"),
    };
    let cases = [
        knn(4),
        knn(16),
        median(9),
        median(25),
        histogram(8),
        histogram(16),
        rpn(4),
        rpn(16),
    ];
    for case in &cases {
        for a in Approach::ALL {
            let k = lowered(&case.kernel, a);
            let shaders = [
                ShaderInput::Wgsl(wgsl::emit(&k, &Default::default()).expect("WGSL")),
                ShaderInput::Spirv(spirv::emit(&k, &Default::default()).expect("SPIR-V")),
            ];
            for shader in &shaders {
                let run = g
                    .run(&k, shader, &case.inputs, &GpuRunOptions::default())
                    .unwrap_or_else(|e| panic!("{} {a} {}: {e}", case.what, shader.kind()));
                check(case, &format!("{a} on {}", shader.kind()), &run.outputs);
            }
        }
    }
}
