//! Peers: primary-ray closest-hit throughput of other BVH code on the CPU, on lalo's scene and camera rays.
//!
//! Every peer traces the same rays, made once by [`lalo_raytrace::camera`] (f64, rounded to f32 for the
//! f32 peers), on rayon's global pool, so all run with the same number of threads. Each peer's per-pixel
//! triangle ids are compared with lalo's f64 reference renderer (the mismatch fraction), which shows that
//! the peers do the same work; the reference itself is a peer too.
//!
//! - `bvh`: the `bvh` crate (svenstaro), its SAH build (`build_par`) and its nearest-first traversal
//!   iterator, stopped at the first box farther than the closest hit; triangles are tested with a two-sided
//!   Möller-Trumbore test in f32 (the crate's own test culls back faces, the reference does not).
//! - `obvhs-bvh2` and `obvhs-cwbvh`: the `obvhs` crate's PLOC BVH2 and its 8-wide compressed CWBVH
//!   (`medium_build`), with its own two-sided Möller-Trumbore `Triangle::intersect`.
//! - `lalo-ref`: [`lalo_raytrace::reference::render`] in f64 over lalo's own BVH (shading included).

use crate::stats::Summary;
use anyhow::{ensure, Result};
use lalo_raytrace::reference::{self, Accel, MISS};
use lalo_raytrace::{Bvh, Camera, Scene};
use rayon::prelude::*;
use std::time::{Duration, Instant};

/// The peers, in the order of the tables.
pub const PEERS: &[&str] = &["bvh", "obvhs-bvh2", "obvhs-cwbvh", "lalo-ref"];

/// One peer's measurement.
#[derive(Clone, Debug, PartialEq)]
pub struct PeerResult {
    /// The peer's name, one of [`PEERS`].
    pub peer: &'static str,
    /// Build time of its acceleration structure in milliseconds (lalo's BVH: the given one's).
    pub build_ms: f64,
    /// Time to trace all rays, over the repetitions.
    pub time: Summary,
    /// Million rays per second at the median time.
    pub mrays_per_s: f64,
    /// Closest-hit triangle id per pixel, [`MISS`] for none.
    pub ids: Vec<u32>,
    /// Hit distance per pixel (+inf for a miss).
    pub depth: Vec<f64>,
    /// Worker threads used.
    pub threads: usize,
}

/// The camera rays of a `width` x `height` image, row-major from the top row.
pub fn camera_rays(camera: &Camera, width: u32, height: u32) -> Vec<lalo_raytrace::Ray> {
    let basis = camera.basis();
    (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| camera.ray_with(&basis, x, y, width, height))
        .collect()
}

/// Times `trace` (one pass over all rays): one warm-up, then `repeat` timed runs; returns the last output.
fn timed<T>(repeat: u32, mut trace: impl FnMut() -> T) -> (Summary, T) {
    let mut out = trace();
    let mut samples = Vec::with_capacity(repeat as usize);
    for _ in 0..repeat.max(1) {
        let started = Instant::now();
        out = trace();
        samples.push(started.elapsed().as_secs_f64() * 1e3);
    }
    (Summary::of(&samples).expect("at least one sample"), out)
}

/// A two-sided Möller-Trumbore test in f32; the distance, or +inf for a miss.
fn moller_trumbore(o: [f32; 3], d: [f32; 3], t: &[[f32; 3]; 3]) -> f32 {
    let sub = |a: [f32; 3], b: [f32; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (e1, e2) = (sub(t[1], t[0]), sub(t[2], t[0]));
    let p = cross(d, e2);
    let det = dot(e1, p);
    if det == 0.0 || !det.is_finite() {
        return f32::INFINITY;
    }
    let inv = 1.0 / det;
    let s = sub(o, t[0]);
    let u = dot(s, p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return f32::INFINITY;
    }
    let q = cross(s, e1);
    let v = dot(d, q) * inv;
    if v < 0.0 || u + v > 1.0 {
        return f32::INFINITY;
    }
    let dist = dot(e2, q) * inv;
    if dist > 0.0 {
        dist
    } else {
        f32::INFINITY
    }
}

fn f32x3(v: glam::DVec3) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The closest hit of `(t, id)` pairs: least `t`, then least id (the reference's order).
fn closer(a: (f32, u32), b: (f32, u32)) -> (f32, u32) {
    if b.0 < a.0 || (b.0 == a.0 && b.1 < a.1) {
        b
    } else {
        a
    }
}

struct BvhTri {
    v: [[f32; 3]; 3],
    id: u32,
    node: usize,
}

impl bvh::aabb::Bounded<f32, 3> for BvhTri {
    fn aabb(&self) -> bvh::aabb::Aabb<f32, 3> {
        let p = |v: [f32; 3]| nalgebra::Point3::new(v[0], v[1], v[2]);
        bvh::aabb::Aabb::empty()
            .grow(&p(self.v[0]))
            .grow(&p(self.v[1]))
            .grow(&p(self.v[2]))
    }
}

impl bvh::bounding_hierarchy::BHShape<f32, 3> for BvhTri {
    fn set_bh_node_index(&mut self, index: usize) {
        self.node = index;
    }

    fn bh_node_index(&self) -> usize {
        self.node
    }
}

fn hits_to_result(
    peer: &'static str,
    build_ms: f64,
    time: Summary,
    hits: Vec<(f32, u32)>,
) -> PeerResult {
    let rays = hits.len() as f64;
    let (depth, ids) = hits
        .into_iter()
        .map(|(t, id)| {
            if id == MISS {
                (f64::INFINITY, MISS)
            } else {
                (f64::from(t), id)
            }
        })
        .unzip();
    PeerResult {
        peer,
        build_ms,
        mrays_per_s: rays / (time.median * 1e3),
        time,
        ids,
        depth,
        threads: rayon::current_num_threads(),
    }
}

/// Runs peer `name` on `rays` (the rays of `camera` at `width` x `height`) with `repeat` timed runs.
pub fn run_peer(
    name: &str,
    scene: &Scene,
    lalo_bvh: &Bvh,
    camera: &Camera,
    (width, height): (u32, u32),
    rays: &[lalo_raytrace::Ray],
    repeat: u32,
) -> Result<PeerResult> {
    ensure!(
        rays.len() == width as usize * height as usize,
        "{} rays for a {width}x{height} image",
        rays.len()
    );
    let rays32: Vec<([f32; 3], [f32; 3])> = rays
        .iter()
        .map(|r| (f32x3(r.origin), f32x3(r.dir)))
        .collect();
    let tris: Vec<[[f32; 3]; 3]> = (0..scene.triangles.len() as u32)
        .map(|i| scene.triangle(i))
        .collect();
    match name {
        "bvh" => {
            let mut shapes: Vec<BvhTri> = tris
                .iter()
                .enumerate()
                .map(|(i, v)| BvhTri {
                    v: *v,
                    id: i as u32,
                    node: 0,
                })
                .collect();
            let started = Instant::now();
            let tree = <bvh::bvh::Bvh<f32, 3> as bvh::bounding_hierarchy::BoundingHierarchy<
                f32,
                3,
            >>::build_par(&mut shapes);
            let build_ms = started.elapsed().as_secs_f64() * 1e3;
            let trace = || -> Vec<(f32, u32)> {
                rays32
                    .par_iter()
                    .map(|&(o, d)| {
                        let ray = bvh::ray::Ray::new(
                            nalgebra::Point3::new(o[0], o[1], o[2]),
                            nalgebra::Vector3::new(d[0], d[1], d[2]),
                        );
                        let mut best = (f32::INFINITY, MISS);
                        for shape in tree.nearest_traverse_iterator(&ray, &shapes) {
                            let entry = ray
                                .intersection_slice_for_aabb(&bvh::aabb::Bounded::aabb(shape))
                                .map_or(f32::INFINITY, |(t0, _)| t0);
                            if entry > best.0 {
                                break;
                            }
                            let t = moller_trumbore(o, d, &shape.v);
                            if t.is_finite() {
                                best = closer(best, (t, shape.id));
                            }
                        }
                        best
                    })
                    .collect()
            };
            let (time, hits) = timed(repeat, trace);
            Ok(hits_to_result("bvh", build_ms, time, hits))
        }
        "obvhs-bvh2" | "obvhs-cwbvh" => {
            use glam34::Vec3A;
            let otris: Vec<obvhs::triangle::Triangle> = tris
                .iter()
                .map(|v| obvhs::triangle::Triangle {
                    v0: Vec3A::from_array(v[0]),
                    v1: Vec3A::from_array(v[1]),
                    v2: Vec3A::from_array(v[2]),
                })
                .collect();
            let mut core = Duration::default();
            let params = obvhs::BvhBuildParams::medium_build();
            let ray_of = |&(o, d): &([f32; 3], [f32; 3])| {
                obvhs::ray::Ray::new_inf(Vec3A::from_array(o), Vec3A::from_array(d))
            };
            let started = Instant::now();
            // The two obvhs trees share their traversal API but no trait, so one macro traces either.
            macro_rules! trace_with {
                ($peer:literal, $tree:expr) => {{
                    let tree = $tree;
                    let build_ms = started.elapsed().as_secs_f64() * 1e3;
                    let trace = || -> Vec<(f32, u32)> {
                        rays32
                            .par_iter()
                            .map(|r| {
                                let mut hit = obvhs::ray::RayHit::none();
                                let found = tree.ray_traverse(ray_of(r), &mut hit, |ray, id| {
                                    otris[tree.primitive_indices[id] as usize].intersect(ray)
                                });
                                if found {
                                    (hit.t, tree.primitive_indices[hit.primitive_id as usize])
                                } else {
                                    (f32::INFINITY, MISS)
                                }
                            })
                            .collect()
                    };
                    let (time, hits) = timed(repeat, trace);
                    Ok(hits_to_result($peer, build_ms, time, hits))
                }};
            }
            if name == "obvhs-bvh2" {
                trace_with!(
                    "obvhs-bvh2",
                    obvhs::bvh2::builder::build_bvh2_from_tris(&otris, params, &mut core)
                )
            } else {
                trace_with!(
                    "obvhs-cwbvh",
                    obvhs::cwbvh::builder::build_cwbvh_from_tris(&otris, params, &mut core)
                )
            }
        }
        "lalo-ref" => {
            let mut err = None;
            let (time, frame) = timed(repeat, || {
                match reference::render(scene, Accel::Bvh(lalo_bvh), camera, width, height) {
                    Ok(f) => Some(f),
                    Err(e) => {
                        err.get_or_insert(e);
                        None
                    }
                }
            });
            if let Some(e) = err {
                return Err(e);
            }
            let frame = frame.expect("no error, so a frame");
            let rays = rays.len() as f64;
            Ok(PeerResult {
                peer: "lalo-ref",
                build_ms: lalo_bvh.stats.build_ms,
                mrays_per_s: rays / (time.median * 1e3),
                time,
                ids: frame.ids,
                depth: frame.depth,
                threads: reference::worker_threads(),
            })
        }
        other => anyhow::bail!("unknown peer `{other}`; peers: {}", PEERS.join(", ")),
    }
}

/// The fraction of pixels whose id differs from `reference`, and the RMSE of depth where both hit.
pub fn agreement(
    reference: &[u32],
    ref_depth: &[f64],
    ids: &[u32],
    depth: &[f64],
) -> (f64, Option<f64>) {
    let n = reference.len().max(1);
    let mismatch = reference.iter().zip(ids).filter(|(a, b)| a != b).count();
    let (mut sq, mut both) = (0.0, 0usize);
    for i in 0..reference.len().min(ids.len()) {
        if reference[i] != MISS && ids[i] != MISS {
            let d = ref_depth[i] - depth[i];
            sq += d * d;
            both += 1;
        }
    }
    (
        mismatch as f64 / n as f64,
        (both > 0).then(|| (sq / both as f64).sqrt()),
    )
}
