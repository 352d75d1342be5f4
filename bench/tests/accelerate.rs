//! The simplifier sweep on acc-bvh's stack: every configuration of the model is exact on both traversal
//! kernels, the node kernel finds the f64 reference's hits, the model's counts at N = 5 are the committed
//! ones, and the fit and the CSV behave.

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_bench::accelerate::{
    acc_simplify_cell, build, fit, model_options, table, Element, COLUMNS, SIMPLIFIERS,
};
use lalo_bench::compile_time::KernelSource;
use lalo_ir::Kernel;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::scene_inputs;
use lalo_raytrace::reference::{self, Accel, MISS};
use lalo_raytrace::Camera;

const W: u32 = 5;
const H: u32 = 4;

/// The Cornell box through a camera with random-ish parameters per seed, at W x H.
fn inputs(seed: u32) -> Inputs {
    scene_and_inputs(seed).1
}

/// The f64 reference's ids and depths, and the kernel inputs, of [`inputs`]'s view.
fn scene_and_inputs(seed: u32) -> (reference::Frame, Inputs) {
    let (scene, _) = lalo_raytrace::builtin::scene("cornell").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 2 }).unwrap();
    let c = scene.bounds.center().map(f64::from);
    let r = f64::from(seed) * 0.7;
    let size = (0..3)
        .map(|k| f64::from(scene.bounds.max[k] - scene.bounds.min[k]))
        .fold(0.0, f64::max);
    let eye = [
        c[0] + 1.5 * size * r.cos(),
        c[1] + 0.1 * size * f64::from(seed),
        c[2] + 1.5 * size * r.sin(),
    ];
    let cam = Camera::parse(&format!(
        "eye={},{},{};target={},{},{};up=0,1,0;fov=50",
        eye[0], eye[1], eye[2], c[0], c[1], c[2]
    ))
    .unwrap();
    let frame = reference::render(&scene, Accel::Bvh(&bvh), &cam, W, H).unwrap();
    (frame, scene_inputs(&bvh, &cam, W, H).unwrap())
}

fn run(k: &Kernel, i: &Inputs) -> Vec<Vec<u32>> {
    run_kernel(
        k,
        i,
        &InterpOptions {
            threads: 1,
            ..InterpOptions::default()
        },
    )
    .unwrap()
    .into_iter()
    .map(|b: BufferData| b.words)
    .collect()
}

#[test]
fn every_model_configuration_is_exact_on_both_traversal_kernels() {
    let mut compared = Vec::new();
    let mut refused = Vec::new();
    for element in [Element::Index, Element::Node] {
        let k0 = build(&KernelSource::Raytrace, element, 3).unwrap();
        for name in SIMPLIFIERS.iter().filter(|s| **s != "lalo") {
            // Unsharing the node-record kernel is exponential (gigabytes at N = 3): passes/tests/accelerate.rs
            // checks that mode on smaller kernels.
            if element == Element::Node && *name == "accelerate-no-sharing" {
                continue;
            }
            let mut opts = model_options(name).unwrap().unwrap();
            opts.node_limit = 200_000;
            let k1 = match lalo_passes::accelerate::simplify_kernel(&k0, &opts) {
                Ok((k1, _)) => k1,
                // Unfolding the DAG may pass the limit: the no-sharing mode's point.
                Err(e) if e.message.contains("limit") => {
                    refused.push((element, *name));
                    continue;
                }
                Err(e) => panic!("{name}: {e}"),
            };
            for seed in 0..2 {
                let i = inputs(seed);
                assert_eq!(run(&k0, &i), run(&k1, &i), "{element:?} {name} seed {seed}");
            }
            compared.push((element, *name));
        }
    }
    // Every configuration but lalo's, on both kernels, less the one left out above: none refused.
    let models = SIMPLIFIERS.len() - 1;
    assert_eq!(refused, [], "refused past the node limit");
    assert_eq!(compared.len(), 2 * models - 1, "{compared:?}");
}

/// Where the node kernel and the f64 reference disagree, whether it is a tie: both hit, at the same distance
/// (a ray through an edge or vertex shared by the two triangles).
fn tie(ref_t: f64, t: f32) -> bool {
    ref_t.is_finite() && (f64::from(t) - ref_t).abs() <= 1e-5 * ref_t
}

#[test]
fn the_node_record_stack_finds_the_f64_references_hits() {
    let node = build(&KernelSource::Raytrace, Element::Node, 9).unwrap();
    let (mut compared, mut hits, mut ties) = (0, 0, 0);
    let mut worst = 0f64;
    for seed in 0..3 {
        let (frame, i) = scene_and_inputs(seed);
        let out = run(&node, &i);
        assert!(
            out[3].iter().all(|&o| o == 0),
            "seed {seed}: the node stack overflowed"
        );
        for (p, (&id, &ref_id)) in out[0].iter().zip(&frame.ids).enumerate() {
            let t = f32::from_bits(out[1][p]);
            compared += 1;
            hits += usize::from(ref_id != MISS);
            if id == ref_id {
                if ref_id != MISS {
                    // The plain slab and Möller-Trumbore tests in f32 against the f64 watertight ones.
                    let rel = (f64::from(t) - frame.depth[p]).abs() / frame.depth[p];
                    worst = worst.max(rel);
                }
            } else {
                assert!(
                    tie(frame.depth[p], t),
                    "seed {seed} pixel {p}: id {id} (t {t}) where the reference has {ref_id} (t {})",
                    frame.depth[p]
                );
                ties += 1;
            }
        }
    }
    assert_eq!(compared, 3 * (W * H) as usize);
    eprintln!("{compared} pixels compared, {hits} hits, {ties} ties, worst relative depth error {worst:e}");
    // Measured: 1.44e-7 (f32 rounding of the distance); about ten times that is the bound.
    assert!(worst <= 1.5e-6, "relative depth error {worst:e}");
    assert!(hits * 2 >= compared, "only {hits} of {compared} pixels hit");
    assert!(ties * 20 <= compared, "{ties} ties in {compared} pixels");
}

/// The committed sweep's row of `simplifier` at `stack`, by column name.
fn committed_row(csv: &str, simplifier: &str, stack: u32) -> Option<Vec<(String, String)>> {
    let path = format!(
        "{}/../paper/accelerate/data/{csv}",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<String> = lines.next()?.split(',').map(str::to_string).collect();
    lines
        .map(|l| l.split(',').map(str::to_string).collect::<Vec<_>>())
        .find_map(|row| {
            let get = |c: &str| header.iter().position(|h| h == c).map(|i| row[i].as_str());
            (get("simplifier") == Some(simplifier) && get("stack") == Some(&stack.to_string()))
                .then(|| header.iter().cloned().zip(row.iter().cloned()).collect())
        })
}

#[test]
fn the_models_node_stack_counts_at_five_are_the_committed_ones() {
    let k = build(&KernelSource::Raytrace, Element::Node, 5).unwrap();
    let mut pinned = Vec::new();
    for name in [
        "accelerate",
        "accelerate-no-split",
        "accelerate-batched",
        "accelerate-stop-neither",
    ] {
        let row = committed_row("accelerate_node.csv", name, 5)
            .unwrap_or_else(|| panic!("no committed row of {name} at N = 5"));
        let get = |c: &str| row.iter().find(|(h, _)| h == c).unwrap().1.clone();
        assert_eq!(get("status"), "ok", "{name}");
        let (_, w) =
            lalo_passes::accelerate::simplify_kernel(&k, &model_options(name).unwrap().unwrap())
                .unwrap();
        let got = [
            w.inlines.to_string(),
            w.rebuilds.to_string(),
            w.size_in.to_string(),
            w.size_out.to_string(),
            w.iterations.to_string(),
        ];
        let committed = ["inlines", "rebuilds", "size_in", "size_out", "iterations"].map(get);
        assert_eq!(
            got, committed,
            "{name} at N = 5: the model against paper/accelerate/data/accelerate_node.csv"
        );
        pinned.push(name);
    }
    assert_eq!(pinned.len(), 4);
}

#[test]
fn an_acc_simplify_cell_leaves_what_it_did_not_measure_empty() {
    let t = table(
        &KernelSource::Raytrace,
        Element::Node,
        &[acc_simplify_cell(10, 20.1, 6086)],
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.csv");
    t.write(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header, COLUMNS);
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    let get = |c: &str| row[header.iter().position(|h| *h == c).unwrap()];
    assert_eq!(get("simplifier"), "acc-simplify");
    assert_eq!(get("median_ms"), "20100.000");
    assert_eq!(get("size_out"), "6086");
    for c in ["inlines", "rebuilds", "size_in", "iterations"] {
        assert_eq!(get(c), "", "{c} was never measured");
    }
    // The committed sweeps say the same of their acc-simplify rows.
    for csv in ["accelerate_vs_acc.csv", "accelerate_node.csv"] {
        let mut seen = 0;
        for n in 1..=12 {
            if let Some(row) = committed_row(csv, "acc-simplify", n) {
                for (h, v) in &row {
                    if ["inlines", "rebuilds", "size_in", "iterations"].contains(&h.as_str()) {
                        assert_eq!(v, "", "{csv} N = {n}: {h}");
                    }
                }
                seen += 1;
            }
        }
        assert!(
            seen > 0 || csv == "accelerate_node.csv",
            "{csv} has no acc-simplify rows"
        );
    }
}

#[test]
fn the_fit_recovers_a_power_law() {
    let pts: Vec<(f64, f64)> = (2..=12)
        .map(|n| (f64::from(n).ln(), (3.0 * f64::from(n).powf(3.7)).ln()))
        .collect();
    let (slope, icept) = fit(&pts).unwrap();
    assert!((slope - 3.7).abs() < 1e-9 && (icept - 3f64.ln()).abs() < 1e-9);
    assert!(fit(&pts[..1]).is_none());
    assert!(model_options("accelerate-fast").is_err());
    assert!(Element::parse("leaf").is_err());
}
