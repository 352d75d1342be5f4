//! The reference renderer, BVH builders, cameras and metrics.

use glam::DVec3;
use lalo_raytrace::bvh::{self, Builder, SahParams, LEAF_FLAG, NODE_WORDS};
use lalo_raytrace::reference::{
    self, gamma, trace_bvh, Accel, TraceStats, BACKGROUND, MIN_DIR, MISS,
};
use lalo_raytrace::{builtin, compare, hit_checksum, Camera, Projection, Ray, Scene};

fn icosphere(level: u32) -> Scene {
    let (p, t) = builtin::icosphere(level);
    Scene::from_mesh(format!("icosphere {level}"), p, t)
        .unwrap()
        .0
}

const BUILDERS: [Builder; 4] = [
    Builder::Obvhs,
    Builder::Median { leaf_size: 30 },
    Builder::Median { leaf_size: 2 },
    Builder::Sah(SahParams {
        bins: 8,
        traversal_cost: 1.0,
        intersection_cost: 1.0,
        min_leaf: 1,
        max_leaf: 8,
    }),
];

#[test]
fn bvh_traversal_agrees_with_brute_force_on_every_pixel() {
    let cornell = builtin::scene("cornell").unwrap().0;
    let cams = [
        Camera::framing(&cornell.bounds),
        Camera::parse("eye=0,0,3.5;target=0,0,0;fov=50").unwrap(),
        // Axis-aligned orthographic view: direction components are exactly zero.
        Camera::parse("ortho;eye=0,0,5;target=0,0,0;up=0,1,0;height=2.2").unwrap(),
        // Inside the box.
        Camera::parse("eye=0.2,0.1,0.5;target=-1,-0.5,-1;fov=90").unwrap(),
    ];
    for scene in [
        cornell.clone(),
        icosphere(2),
        builtin::scene("small").unwrap().0,
    ] {
        let brute_cams: Vec<Camera> = if scene.name == cornell.name {
            cams.to_vec()
        } else {
            vec![Camera::framing(&scene.bounds)]
        };
        for cam in &brute_cams {
            let want = reference::render(&scene, Accel::BruteForce, cam, 40, 30).unwrap();
            assert!(
                want.ids.iter().any(|&i| i != MISS),
                "{}: nothing hit",
                scene.name
            );
            for builder in &BUILDERS {
                let bvh = bvh::build(&scene, builder).unwrap();
                bvh::validate(&bvh, &scene).unwrap();
                let got = reference::render(&scene, Accel::Bvh(&bvh), cam, 40, 30).unwrap();
                let bad = got
                    .ids
                    .iter()
                    .zip(&want.ids)
                    .filter(|(a, b)| a != b)
                    .count();
                assert_eq!(
                    bad, 0,
                    "{} {builder:?} {cam}: {bad} pixels differ",
                    scene.name
                );
                let bits = |d: &[f64]| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got.depth), bits(&want.depth));
                assert_eq!(got.rgba, want.rgba);
            }
        }
    }
}

#[test]
fn the_obvhs_builder_keeps_the_tree_obvhs_traverses() {
    use glam34::Vec3A;
    use obvhs::{bvh2::builder::build_bvh2_from_tris, triangle::Triangle, BvhBuildParams};
    let scene = builtin::scene("small").unwrap().0;
    let ours = bvh::build(&scene, &Builder::Obvhs).unwrap();
    bvh::validate(&ours, &scene).unwrap();
    let tris: Vec<Triangle> = (0..scene.triangles.len() as u32)
        .map(|id| {
            let [v0, v1, v2] = scene.triangle(id).map(Vec3A::from_array);
            Triangle { v0, v1, v2 }
        })
        .collect();
    let theirs = build_bvh2_from_tris(
        &tris,
        BvhBuildParams::medium_build(),
        &mut Default::default(),
    );
    // The same leaves: each as its scene triangle ids in slot order, listed in the walk order of both
    // trees (left child first).
    fn leaves_of<N>(
        root: N,
        children: impl Fn(&N) -> Option<[N; 2]>,
        ids: impl Fn(&N) -> Vec<u32>,
    ) -> Vec<Vec<u32>> {
        let (mut out, mut stack) = (Vec::new(), vec![root]);
        while let Some(n) = stack.pop() {
            match children(&n) {
                Some([l, r]) => stack.extend([r, l]),
                None => out.push(ids(&n)),
            }
        }
        out
    }
    let mine = leaves_of(
        0u32,
        |&i| ours.nodes[i as usize].children(),
        |&i| {
            let r = ours.nodes[i as usize].leaf_range().unwrap();
            ours.triangle_ids[r].to_vec()
        },
    );
    let obvhs = leaves_of(
        0usize,
        |&i| {
            let n = &theirs.nodes[i];
            let f = n.first_index as usize;
            (n.prim_count == 0).then_some([f, f + 1])
        },
        |&i| {
            let n = &theirs.nodes[i];
            let f = n.first_index as usize;
            theirs.primitive_indices[f..f + n.prim_count as usize].to_vec()
        },
    );
    assert!(mine.len() > 1, "a tree, not one leaf");
    assert_eq!(mine, obvhs);
    assert_eq!(ours.stats.nodes, 2 * mine.len() - 1);
}

#[test]
fn median_builder_follows_the_study_rule() {
    // 2^k * 17 triangles split evenly: every leaf holds 17 (< 30) and the tree is perfect.
    let scene = builtin::scene("small").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let s = &bvh.stats;
    assert!(s.leaf_max < 30 && s.leaf_min >= 15, "{s:?}");
    assert_eq!(s.nodes, 2 * s.leaves - 1);
    // 3786 triangles halve to fewer than 30 after ceil(log2(3786 / 29)) = 8 splits.
    assert_eq!(s.depth, 9);
    assert_eq!(bvh.stack_bound(), 8);
    assert!((s.leaf_mean - 3786.0 / s.leaves as f64).abs() < 1e-12);
    for n in &bvh.nodes {
        if let Some(r) = n.leaf_range() {
            assert!(r.len() < 30);
        }
    }
}

#[test]
fn sah_beats_median_on_its_own_cost() {
    let scene = builtin::scene("small").unwrap().0;
    let median = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let sah = bvh::build(&scene, &Builder::Sah(SahParams::default())).unwrap();
    bvh::validate(&sah, &scene).unwrap();
    assert!(
        sah.stats.sah_cost < median.stats.sah_cost,
        "{:?} vs {:?}",
        sah.stats,
        median.stats
    );
    assert!(sah.stats.leaf_max <= 29);
}

#[test]
fn builder_parameters_are_checked() {
    let scene = builtin::scene("cornell").unwrap().0;
    assert!(bvh::build(&scene, &Builder::Median { leaf_size: 1 }).is_err());
    for bad in [
        SahParams {
            bins: 1,
            ..SahParams::default()
        },
        SahParams {
            intersection_cost: 0.0,
            ..SahParams::default()
        },
        SahParams {
            traversal_cost: f64::NAN,
            ..SahParams::default()
        },
        SahParams {
            min_leaf: 5,
            max_leaf: 4,
            ..SahParams::default()
        },
    ] {
        assert!(bvh::build(&scene, &Builder::Sah(bad)).is_err(), "{bad:?}");
    }
}

#[test]
fn validator_catches_broken_trees() {
    let scene = builtin::scene("cornell").unwrap().0;
    let good = bvh::build(&scene, &Builder::Median { leaf_size: 4 }).unwrap();
    let mut b = good.clone();
    b.nodes[1].bounds.max[0] -= 0.5;
    assert!(bvh::validate(&b, &scene).is_err());
    let mut b = good.clone();
    b.triangle_ids.swap(0, 1);
    assert!(bvh::validate(&b, &scene)
        .unwrap_err()
        .to_string()
        .contains("differ"));
    let mut b = good.clone();
    let leaf = b.nodes.iter().position(|n| n.is_leaf()).unwrap();
    b.nodes[leaf].b = LEAF_FLAG | ((b.nodes[leaf].b & !LEAF_FLAG) - 1);
    assert!(bvh::validate(&b, &scene)
        .unwrap_err()
        .to_string()
        .contains("in no leaf"));
}

#[test]
fn node_words_follow_the_documented_layout() {
    let scene = builtin::scene("cornell").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 4 }).unwrap();
    let words = bvh.node_words();
    assert_eq!(words.len(), bvh.nodes.len() * NODE_WORDS);
    for (i, n) in bvh.nodes.iter().enumerate() {
        let w = &words[i * 8..i * 8 + 8];
        assert_eq!(f32::from_bits(w[0]), n.bounds.min[0]);
        assert_eq!(f32::from_bits(w[5]), n.bounds.max[2]);
        assert_eq!(w[7] & LEAF_FLAG != 0, n.is_leaf());
        if !n.is_leaf() {
            assert_eq!(w[7], w[6] + 1);
        }
    }
    let tw = bvh.triangle_words();
    let first = scene.triangle(bvh.triangle_ids[0]);
    assert_eq!(&tw[0..3], &first[0]);
    assert_eq!(&tw[6..9], &first[2]);
}

#[test]
fn closed_sphere_filling_the_view_has_no_holes() {
    let scene = icosphere(4);
    let bvh = bvh::build(&scene, &Builder::Sah(SahParams::default())).unwrap();
    // A 20-degree view from distance 2 sees only the sphere (its silhouette spans 60 degrees).
    let cam = Camera::parse("eye=0.3,2,0.1;target=0,0,0;fov=20").unwrap();
    let f = reference::render(&scene, Accel::Bvh(&bvh), &cam, 96, 72).unwrap();
    assert!(
        f.ids.iter().all(|&i| i != MISS),
        "{} holes",
        f.ids.iter().filter(|&&i| i == MISS).count()
    );
    // Every hit lies on the unit sphere's tessellation: between the inscribed and the unit radius.
    let basis = cam.basis();
    for (p, &t) in f.depth.iter().enumerate() {
        let ray = cam.ray_with(&basis, (p % 96) as u32, (p / 96) as u32, 96, 72);
        let r = (ray.origin + ray.dir * t).length();
        assert!((0.99..=1.0 + 1e-12).contains(&r), "pixel {p}: radius {r}");
    }
}

#[test]
fn rays_with_zero_direction_components_hit_box_faces() {
    // Axis-aligned rays (two direction components +0.0 or -0.0) through an axis-aligned box's faces.
    let scene = builtin::scene("cornell").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 2 }).unwrap();
    for (dir, want_t) in [(DVec3::NEG_Z, 1.5), (DVec3::new(-0.0, -1.0, 0.0), 1.5)] {
        let ray = Ray {
            origin: DVec3::new(0.9, 0.5, 0.5),
            dir,
        };
        let mut st = TraceStats::default();
        let hit = trace_bvh(&bvh, &ray, &mut st).expect("hit");
        let brute = reference::trace_brute_force(&scene, &ray, &mut st).unwrap();
        assert_eq!(hit, brute);
        assert!(
            (hit.t - want_t).abs() <= 4.0 * f64::EPSILON,
            "t = {}",
            hit.t
        );
    }
    assert_eq!(MIN_DIR, 2f64.powi(-80));
    assert_eq!(
        gamma(3),
        3.0 * f64::EPSILON / 2.0 / (1.0 - 3.0 * f64::EPSILON / 2.0)
    );
}

#[test]
fn camera_specs_parse_and_errors_are_clear() {
    let c = Camera::parse("eye=1,2,3;target=0,0,0;up=0,1,0;fov=30").unwrap();
    assert_eq!(c.eye, DVec3::new(1.0, 2.0, 3.0));
    assert_eq!(c.projection, Projection::Pinhole { fov_deg: 30.0 });
    assert_eq!(Camera::parse(&c.to_string()).unwrap(), c);
    let o = Camera::parse(" ortho ; eye=0,0,5 ; target=0,0,0 ; height=2 ").unwrap();
    assert_eq!(o.projection, Projection::Orthographic { height: 2.0 });
    assert_eq!(o.up, DVec3::Y);
    assert_eq!(Camera::parse(&o.to_string()).unwrap(), o);
    for (spec, needle) in [
        ("eye=1,2;target=0,0,0", "three comma-separated numbers"),
        ("target=0,0,0", "`eye=x,y,z` is missing"),
        ("eye=1,1,1;target=1,1,1", "same point"),
        ("eye=0,5,0;target=0,0,0;up=0,1,0", "parallel"),
        ("eye=0,0,5;target=0,0,0;fov=180", "between 0 and 180"),
        (
            "eye=0,0,5;target=0,0,0;height=2",
            "start the spec with `ortho;`",
        ),
        ("ortho;eye=0,0,5;target=0,0,0", "needs `height=H`"),
        ("ortho;eye=0,0,5;target=0,0,0;height=-1", "positive"),
        ("eye=0,0,5;target=0,0,0;zoom=2", "unknown key `zoom`"),
        ("eye=0,0,5;eye=0,0,4;target=0,0,0", "given twice"),
        ("eye=0,0,nan;target=0,0,0", "not finite"),
        ("eye", "KEY=VALUE"),
    ] {
        let e = Camera::parse(spec).unwrap_err().to_string();
        assert!(e.contains(needle), "{spec}: {e}");
    }
}

#[test]
fn pinhole_and_orthographic_rays_go_where_expected() {
    let c = Camera::parse("eye=0,0,5;target=0,0,0;fov=90").unwrap();
    // Pixel centres of a 2x2 image sit at sx, sy = +-0.5; with tan(45 deg) = 1 the directions are (+-0.5, +-0.5, -1).
    let r = c.ray(1, 0, 2, 2);
    let want = DVec3::new(0.5, 0.5, -1.0).normalize();
    assert!((r.dir - want).length() < 1e-15 && r.origin == c.eye);
    let o = Camera::parse("ortho;eye=0,0,5;target=0,0,0;height=4").unwrap();
    let r = o.ray(0, 1, 4, 2); // sx = -0.75 of half-width 4, sy = -0.5 of half-height 2
    assert!((r.origin - DVec3::new(-3.0, -1.0, 5.0)).length() < 1e-15);
    assert_eq!(r.dir, DVec3::NEG_Z);
    // The framing camera sees the whole scene: the bounds' centre is hit at the image centre.
    let scene = icosphere(2);
    let f = Camera::framing(&scene.bounds);
    let frame = reference::render(&scene, Accel::BruteForce, &f, 9, 9).unwrap();
    assert_ne!(frame.ids[40], MISS);
    assert_eq!(&frame.rgba[0..4], &BACKGROUND);
}

#[test]
fn metrics_count_what_they_say() {
    use lalo_raytrace::Pixels;
    let rgba = [10u8; 16];
    let mut crgba = rgba;
    crgba[0] = 20; // one channel of twelve off by 10: MSE = 100 / 12
    let reference = Pixels {
        ids: &[1, 2, MISS, 4],
        depth: &[1.0, 2.0, f64::INFINITY, 4.0],
        rgba: &rgba,
    };
    let candidate = Pixels {
        ids: &[1, MISS, 3, 5],
        depth: &[1.5, f64::INFINITY, 3.0, 2.0],
        rgba: &crgba,
    };
    let c = compare(reference, candidate).unwrap();
    assert_eq!(c.mismatch_pixels, 3);
    assert_eq!(c.mismatch_fraction, 0.75);
    assert_eq!(c.holes, 1);
    // Both hit in pixels 0 and 3: errors 0.5 and 2.0.
    assert_eq!(c.depth_rmse, Some(((0.25 + 4.0) / 2.0f64).sqrt()));
    assert!((c.psnr_db - 10.0 * (255.0f64 * 255.0 * 12.0 / 100.0).log10()).abs() < 1e-12);
    let one = Pixels {
        ids: &[7],
        depth: &[1.0],
        rgba: &[1, 2, 3, 4],
    };
    let same = compare(one, one).unwrap();
    assert_eq!(
        (same.mismatch_pixels, same.holes, same.depth_rmse),
        (0, 0, Some(0.0))
    );
    assert_eq!(same.psnr_db, f64::INFINITY);
    let misses = Pixels {
        ids: &[MISS],
        depth: &[f64::INFINITY],
        rgba: &[1, 2, 3, 4],
    };
    assert_eq!(compare(misses, misses).unwrap().depth_rmse, None);
    assert!(compare(
        one,
        Pixels {
            ids: &[7, 8],
            ..one
        }
    )
    .is_err());
}

#[test]
fn hit_checksum_is_fnv1a_of_little_endian_ids() {
    // FNV-1a of no bytes is the offset basis; of the bytes "a" it is 0xe40c292c (the published test vector).
    assert_eq!(hit_checksum(&[]), 0x811c_9dc5);
    let mut h: u32 = 0x811c_9dc5;
    for b in [0x01u8, 0x00, 0x00, 0x00, 0xff, 0xff, 0xff, 0xff] {
        h = (h ^ u32::from(b)).wrapping_mul(16_777_619);
    }
    assert_eq!(hit_checksum(&[1, MISS]), h);
    let mut a: u32 = 0x811c_9dc5;
    a = (a ^ u32::from(b'a')).wrapping_mul(16_777_619);
    assert_eq!(a, 0xe40c_292c);
}

#[test]
fn png_round_trips() {
    let scene = builtin::scene("cornell").unwrap().0;
    let f = reference::render(
        &scene,
        Accel::BruteForce,
        &Camera::framing(&scene.bounds),
        8,
        6,
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.png");
    f.write_png(&path).unwrap();
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    assert_eq!((info.width, info.height), (8, 6));
    assert_eq!(&buf[..info.buffer_size()], &f.rgba[..]);
    assert!(reference::write_png(&path, 2, 2, &[0; 3]).is_err());
}
