//! Every example parses, verifies, prints idempotently and runs in the interpreter with outputs that the tests
//! compute independently, in plain Rust.

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_ir::verify::{verify_module, VerifyOptions};
use lalo_ir::{text, Literal, Module};

fn load(name: &str) -> Module {
    let path = format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"));
    let src = std::fs::read_to_string(&path).unwrap();
    let m = text::parse_module(&src).unwrap_or_else(|e| panic!("{}", e.render(&path, &src)));
    if let Err(errs) = verify_module(&m, &VerifyOptions::default()) {
        panic!(
            "{}",
            errs.iter()
                .map(|e| e.render(&path, &src))
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
    m
}

fn run(
    m: &Module,
    kernel: &str,
    params: Vec<Literal>,
    buffers: Vec<BufferData>,
) -> Vec<BufferData> {
    let k = m.kernel(kernel).unwrap();
    let grid = k.grid.default.unwrap();
    run_kernel(
        k,
        &Inputs {
            grid,
            params,
            buffers,
        },
        &InterpOptions::default(),
    )
    .unwrap()
}

#[test]
fn every_example_prints_idempotently_and_round_trips() {
    let dir = format!("{}/examples", env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "lalo") {
            let m = load(path.file_name().unwrap().to_str().unwrap());
            let printed = text::print_module(&m);
            let reparsed = text::parse_module(&printed).unwrap();
            assert!(
                lalo_ir::eq::modules_equal(&m, &reparsed),
                "{}",
                path.display()
            );
            assert_eq!(text::print_module(&reparsed), printed, "{}", path.display());
            n += 1;
        }
    }
    assert!(n >= 4, "expected at least four examples, found {n}");
}

#[test]
fn collatz_counts_steps() {
    let m = load("collatz.lalo");
    let out = run(&m, "collatz", vec![], vec![]);
    assert_eq!(out.len(), 1);
    for (x, &steps) in out[0].words.iter().enumerate() {
        let (mut n, mut s) = (x as u32 + 1, 0u32);
        while n != 1 && s < 1000 {
            n = if n % 2 == 0 {
                n / 2
            } else {
                n.wrapping_mul(3).wrapping_add(1)
            };
            s += 1;
        }
        assert_eq!(steps, s, "x = {x}");
    }
    assert_eq!(out[0].words[26], 111, "27 takes 111 steps");
}

#[test]
fn stack_dfs_matches_a_rust_traversal() {
    let m = load("stack_dfs.lalo");
    let weights: Vec<u32> = (0..1024u32)
        .map(|n| n.wrapping_mul(2654435761) >> 20)
        .collect();
    let out = run(
        &m,
        "stack_dfs",
        vec![],
        vec![BufferData::from_u32(&weights)],
    );
    assert_eq!(out.len(), 3);
    for x in 0..256u32 {
        let (mut stack, mut sum, mut visited, mut deepest) = (vec![1u32], 0u32, 0u32, 1u32);
        while let Some(n) = stack.pop() {
            sum = sum.wrapping_add(weights[n as usize]);
            visited += 1;
            if n < 512 && (n ^ x) & 3 != 0 {
                stack.push(2 * n + 1);
                stack.push(2 * n);
                deepest = deepest.max(stack.len() as u32);
            }
        }
        let i = x as usize;
        assert_eq!(
            (out[0].words[i], out[1].words[i], out[2].words[i]),
            (sum, visited, deepest),
            "x = {x}"
        );
        assert!(deepest <= 16, "the stack of 16 suffices");
    }
}

#[test]
fn classify_and_swaps() {
    let m = load("tuples.lalo");
    let out = run(&m, "classify", vec![], vec![]);
    for x in 0..64u32 {
        let (two, three) = (x % 2 == 0, x % 3 == 0);
        let code = match (two, three) {
            (true, true) => 6,
            (true, false) => 2,
            (false, true) => 3,
            (false, false) => 63 - x,
        };
        let score = if two && !three {
            -(x as i32)
        } else {
            x as i32 * 3
        };
        let ratio = x as f32 / (code as f32 + 0.5);
        let i = x as usize;
        assert_eq!(out[0].words[i], code, "code, x = {x}");
        assert_eq!(out[1].words[i] as i32, score, "score, x = {x}");
        assert_eq!(out[2].words[i], ratio.to_bits(), "ratio, x = {x}");
    }
    let out = run(&m, "swaps", vec![], vec![]);
    for x in 0..16u32 {
        let mut pair = (x, x * 10);
        for _ in 0..x {
            pair = (pair.1, pair.0 + 1);
        }
        assert_eq!(out[0].words[x as usize], pair.0 * 1000 + pair.1, "x = {x}");
    }
}

#[test]
fn filter_scales_biases_and_box_filters_an_image() {
    let m = load("image.lalo");
    let (w, h) = (64usize, 32usize);
    let image: Vec<f32> = (0..w * h)
        .map(|i| ((i * 37) % 101) as f32 / 50.0 - 0.5)
        .collect();
    let (scale, bias) = (0.75f32, -0.125f32);
    let out = run(
        &m,
        "filter",
        vec![Literal::f32(scale), Literal::f32(bias)],
        vec![BufferData::from_f32(&image)],
    );
    for y in 0..h {
        for x in 0..w {
            let left = if x > 0 { x - 1 } else { x };
            let right = (x + 1).min(w - 1);
            let row = y * w;
            let sum = image[row + left] + image[row + x] + image[row + right];
            let v = (sum / 3.0).mul_add(scale, bias);
            let i = row + x;
            assert_eq!(out[0].words[i], v.to_bits(), "filtered at ({x}, {y})");
            assert_eq!(out[1].words[i], u32::from(v > 0.5), "bright at ({x}, {y})");
        }
    }
}
