//! Secondary rays: every ray kind against the f64 reference on every target, the any-hit walk against the
//! closest-hit one, shuffled against coherent order, and the offset that keeps a ray off its own surface.

mod common;

use glam::DVec3;
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, RenderOutcome, Shared};
use lalo_raytrace::rays::{offset_origin, RayKind, RayOrder};
use lalo_raytrace::{Camera, Projection, Scene};

const SIZE: (u32, u32) = (24, 18);

fn kinds() -> [RayKind; 4] {
    [
        RayKind::Primary,
        RayKind::parse("ao:samples=3").unwrap(),
        RayKind::Diffuse,
        RayKind::Shadow { light: None },
    ]
}

fn render(
    scene: &Scene,
    bvh: &lalo_raytrace::Bvh,
    backend: Backend,
    rays: RayKind,
    order: RayOrder,
    approach: Approach,
) -> RenderOutcome {
    let cfg = RenderConfig {
        lowering: Some(approach),
        reference: true,
        rays,
        ray_order: order,
        builder: Some(bvh.builder),
        ..RenderConfig::new(scene.name.clone(), backend, SIZE.0, SIZE.1)
    };
    let shared = Shared {
        bvh: Some(bvh),
        reference: None,
    };
    pipeline::render_shared(&cfg, scene, shared, &mut |_| {})
        .unwrap_or_else(|e| panic!("{rays} {} on {backend:?}: {e:#}", order.name()))
}

#[test]
fn every_ray_kind_agrees_with_the_reference_on_every_target() {
    let (scene, _) = Scene::load("builtin:cornell").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 4 }).unwrap();
    let gpu = common::gpu("the CPU targets");
    for kind in kinds() {
        let interp = render(
            &scene,
            &bvh,
            Backend::Kernel(&lalo_targets::INTERP),
            kind,
            RayOrder::Coherent,
            Approach::VectorLocals,
        );
        let rays = &interp.report.rays;
        let pixels = interp.report.reference.expect("--reference");
        assert_eq!(pixels.mismatch_pixels, 0, "{kind}: primary hits");
        assert_eq!(pixels.holes, 0, "{kind}: primary holes");
        if kind.is_secondary() {
            assert!(
                rays.count > 100,
                "{kind}: {} rays from {} hits",
                rays.count,
                rays.primary_hits
            );
        }
        let c = interp.report.ray_reference.expect("--reference");
        assert_eq!(c.rays, rays.count, "{kind}");
        assert_eq!(c.mismatch_rays, 0, "{kind}: {c:?}");
        let depth = interp
            .report
            .stack_depth
            .as_ref()
            .expect("with --reference");
        assert_eq!(depth.histogram.iter().sum::<u64>() as usize, rays.count);
        assert!(depth.max <= depth.bound, "{kind}: {depth:?}");
        let mut targets: Vec<&'static dyn lalo_backends::target::Target> =
            vec![&lalo_targets::NATIVE, &lalo_targets::SIMT];
        if gpu {
            targets.extend([
                &lalo_targets::WGSL as &dyn lalo_backends::target::Target,
                &lalo_targets::SPV,
            ]);
        }
        for t in targets {
            let o = render(
                &scene,
                &bvh,
                Backend::Kernel(t),
                kind,
                RayOrder::Coherent,
                Approach::VectorLocals,
            );
            let name = t.info().name;
            assert_eq!(o.report.rays.count, rays.count, "{kind} on {name}");
            let c = o.report.reference.unwrap();
            assert_eq!(c.holes, 0, "{kind} on {name}: primary holes");
            if !t.info().vulkan {
                // Bit-exact with the interpreter: the same rays, the same hits.
                assert_eq!(
                    o.report.rays.hit_checksum, rays.hit_checksum,
                    "{kind} on {name}"
                );
                assert_eq!(o.rgba, interp.rgba, "{kind} on {name}: image");
            }
            let c = o.report.ray_reference.unwrap();
            assert!(c.mismatch_fraction <= 1e-3, "{kind} on {name}: {c:?}");
        }
    }
}

#[test]
fn shuffled_order_and_every_lowering_trace_the_same_rays_to_the_same_hits() {
    let (scene, _) = Scene::load("builtin:cornell").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 4 }).unwrap();
    let native = Backend::Kernel(&lalo_targets::NATIVE);
    for kind in kinds() {
        let coherent = render(
            &scene,
            &bvh,
            native,
            kind,
            RayOrder::Coherent,
            Approach::VectorLocals,
        );
        for a in Approach::ALL {
            let shuffled = render(&scene, &bvh, native, kind, RayOrder::Shuffled, a);
            assert_eq!(shuffled.report.rays.order, "shuffled");
            assert_eq!(
                shuffled.report.rays.hit_checksum, coherent.report.rays.hit_checksum,
                "{kind} under {a}: per-ray hits in ray order"
            );
            assert_eq!(shuffled.rgba, coherent.rgba, "{kind} under {a}: image");
        }
    }
}

#[test]
fn an_any_hit_walk_stops_where_the_closest_hit_walk_finds_its_first_hit() {
    // One AO sample per hit and one diffuse bounce per hit draw the same direction (same seed, same ray
    // index): with a radius of 1e30 they are the same rays under the two queries.
    let (scene, _) = Scene::load("builtin:study").unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 8 }).unwrap();
    let interp = Backend::Kernel(&lalo_targets::INTERP);
    let ao = render(
        &scene,
        &bvh,
        interp,
        RayKind::parse("ao:samples=1,radius=1e30").unwrap(),
        RayOrder::Coherent,
        Approach::VectorLocals,
    );
    let diffuse = render(
        &scene,
        &bvh,
        interp,
        RayKind::Diffuse,
        RayOrder::Coherent,
        Approach::VectorLocals,
    );
    // Up to its first leaf with a hit the any-hit walk is the closest-hit walk; then it stops.
    assert_eq!(ao.report.rays.count, diffuse.report.rays.count);
    let (a, d) = (&ao.report, &diffuse.report);
    assert_eq!(
        a.rays.hits, d.rays.hits,
        "occluded rays are the rays that hit"
    );
    let (va, vd) = (
        a.nodes_visited_per_ray.unwrap(),
        d.nodes_visited_per_ray.unwrap(),
    );
    assert!(
        va < vd,
        "any hit visits {va} nodes per ray, closest hit {vd}"
    );
    assert_eq!(a.ray_reference.unwrap().mismatch_rays, 0);
    assert_eq!(d.ray_reference.unwrap().mismatch_rays, 0);
}

#[test]
fn rays_from_an_open_surface_never_hit_it() {
    // A ground quad far from the origin (coordinates where an f32 ulp is large) and nothing above it: every
    // ambient-occlusion and diffuse ray escapes, every shadow ray reaches the light.
    let at = 3.0e4;
    let positions = vec![
        [at - 50.0, 7.0, at - 50.0],
        [at + 50.0, 7.0, at - 50.0],
        [at + 50.0, 7.0, at + 50.0],
        [at - 50.0, 7.0, at + 50.0],
    ];
    let (scene, _) = Scene::from_mesh("quad", positions, vec![[0, 2, 1], [0, 3, 2]]).unwrap();
    let camera = Camera::new(
        DVec3::new(at - 30.0, 40.0, at - 30.0),
        DVec3::new(at, 7.0, at),
        DVec3::Y,
        Projection::Pinhole { fov_deg: 60.0 },
    )
    .unwrap();
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 4 }).unwrap();
    for kind in [
        RayKind::parse("ao:samples=8,radius=1000").unwrap(),
        RayKind::Diffuse,
        RayKind::Shadow {
            light: Some(DVec3::new(at, 500.0, at)),
        },
    ] {
        let cfg = RenderConfig {
            lowering: Some(Approach::VectorLocals),
            camera: Some(camera),
            reference: true,
            rays: kind,
            builder: Some(bvh.builder),
            ..RenderConfig::new(
                "quad",
                Backend::Kernel(&lalo_targets::NATIVE),
                SIZE.0,
                SIZE.1,
            )
        };
        let shared = Shared {
            bvh: Some(&bvh),
            reference: None,
        };
        let o = pipeline::render_shared(&cfg, &scene, shared, &mut |_| {}).unwrap();
        let r = &o.report.rays;
        assert!(r.primary_hits > 300, "{kind}: {} hits", r.primary_hits);
        assert_eq!(r.count, r.primary_hits * kind.per_hit() as usize, "{kind}");
        assert_eq!(r.hits, 0, "{kind}: rays that hit their own surface");
        assert_eq!(o.report.ray_reference.unwrap().holes, 0);
    }
}

#[test]
fn the_offset_moves_a_point_off_its_plane_by_ulps() {
    let p = [1.0e4f32, -3.5, 0.01];
    let n = [0.0f32, 1.0, 0.0];
    let q = offset_origin(p, n);
    assert_eq!(q[0], p[0], "no normal component, no move");
    assert_eq!(
        q[1].to_bits(),
        p[1].to_bits() - 256,
        "towards +y from a negative y: smaller magnitude"
    );
    assert_eq!(q[2], p[2]);
    let q = offset_origin(p, [1.0, 0.0, -1.0]);
    assert_eq!(q[0].to_bits(), p[0].to_bits() + 256);
    assert_eq!(q[2], 0.01 - 1.0 / 65536.0, "near the origin a fixed step");
}

#[test]
fn ray_kinds_parse_and_print_back() {
    for spec in [
        "primary",
        "diffuse",
        "ao:samples=4",
        "ao:samples=16,radius=0.5",
        "shadow",
        "shadow:light=1.0,2.5,-3.0",
    ] {
        let k = RayKind::parse(spec).unwrap();
        assert_eq!(RayKind::parse(&k.to_string()).unwrap(), k, "{spec}");
    }
    assert_eq!(
        RayKind::parse("ao:radius=2,samples=8").unwrap(),
        RayKind::Ao {
            samples: 8,
            radius: Some(2.0)
        }
    );
    for (bad, says) in [
        ("ambient", "unknown ray kind `ambient`"),
        ("ao:samples=0", "samples=`0`"),
        ("ao:samples=1000", "1..=256"),
        ("ao:radius=-1", "radius=`-1`"),
        ("ao:depth=3", "unknown key `depth`"),
        ("shadow:light=1,2", "light=`1,2`"),
        ("diffuse:samples=2", "takes no parameters"),
        ("ao:samples", "KEY=VALUE"),
    ] {
        let e = format!("{:#}", RayKind::parse(bad).unwrap_err());
        assert!(e.contains(says), "{bad}: {e}");
    }
    assert!("sideways".parse::<RayOrder>().is_err());
}
