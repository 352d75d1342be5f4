//! The f64 CPU reference renderer: closest hit per pixel through the BVH or by brute force.
//!
//! It renders the scene's f64 positions in world coordinates (the BVH's f32 boxes contain them exactly),
//! so it stays the oracle for every f32 measure of the kernel, the rebase at the eye included.
//!
//! Semantics the GPU kernel shares (in f32):
//! - Slab test with a finite safe inverse direction: a direction component below [`MIN_DIR`] in magnitude
//!   is replaced by `±MIN_DIR` (sign kept, so -0.0 becomes `-MIN_DIR`) before inverting, so no `0 * inf`
//!   and no NaN can occur; a far distance of exactly 0 (a ray lying in one of the box's planes) counts as
//!   +inf. The far distance of a box is padded by `1 + 2 gamma(3)` (Ize 2013).
//! - Watertight ray/triangle test (Woop, Benthin, Wald 2013), no backface culling, `t` in `[0, closest]`.
//! - Closest hit is the least `(t, triangle id)`: equal distances go to the smaller id, so the result does
//!   not depend on the order triangles are visited in.
//! - Traversal: at an internal node test both children; if both are hit push the farther (the right one
//!   on equal entry distances) and continue with the nearer; popped nodes farther than the closest hit are
//!   skipped. "Farther than the closest hit" means an entry distance above `closest * CULL_PAD`: rounding in
//!   the slab test and in the triangle test can put a box's entry a few ulps beyond a hit inside it, and a
//!   cull there would make ties on shared edges depend on the tree.

use anyhow::{ensure, Context, Result};
use glam::DVec3;
use rayon::prelude::*;
use std::path::Path;

use crate::bvh::Bvh;
use crate::camera::{Camera, Ray};
use crate::scene::{Aabb, Scene};

/// Smallest magnitude a direction component keeps in the slab test (2^-80).
pub const MIN_DIR: f64 = 8.271_806_125_530_277e-25;
/// Boxes entered beyond `closest * CULL_PAD` are culled (2^-40 relative: far above f64 rounding).
pub const CULL_PAD: f64 = 1.0 + 1.0 / (1u64 << 40) as f64;
/// The miss marker in per-pixel triangle ids.
pub const MISS: u32 = u32::MAX;
/// The RGBA8 colour of a pixel that hits nothing.
pub const BACKGROUND: [u8; 4] = [20, 24, 32, 255];

/// `gamma(n) = n u / (1 - n u)` for f64's unit roundoff `u = 2^-53` (Pharr et al., PBRT 3.9).
pub fn gamma(n: u32) -> f64 {
    let u = f64::EPSILON * 0.5;
    f64::from(n) * u / (1.0 - f64::from(n) * u)
}

/// A closest hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// The scene's triangle id.
    pub triangle: u32,
    /// Distance along the (unit) ray direction.
    pub t: f64,
}

/// Counters of one or more traversals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraceStats {
    /// The most entries the traversal stack held.
    pub max_stack: usize,
    /// Internal and leaf nodes visited.
    pub nodes_visited: u64,
    /// Ray/triangle tests run.
    pub triangle_tests: u64,
}

impl TraceStats {
    fn merge(self, o: TraceStats) -> TraceStats {
        TraceStats {
            max_stack: self.max_stack.max(o.max_stack),
            nodes_visited: self.nodes_visited + o.nodes_visited,
            triangle_tests: self.triangle_tests + o.triangle_tests,
        }
    }
}

/// A ray with its precomputed slab and watertight-test constants.
struct Prepared {
    origin: DVec3,
    inv: DVec3,
    k: [usize; 3],
    shear: DVec3,
}

impl Prepared {
    fn new(ray: &Ray) -> Prepared {
        let d = ray.dir;
        let safe = |c: f64| {
            if c.abs() < MIN_DIR {
                MIN_DIR.copysign(c)
            } else {
                c
            }
        };
        let inv = DVec3::new(1.0 / safe(d.x), 1.0 / safe(d.y), 1.0 / safe(d.z));
        let a = d.abs();
        let kz = if a.x >= a.y && a.x >= a.z {
            0
        } else if a.y >= a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        Prepared {
            origin: ray.origin,
            inv,
            k: [kx, ky, kz],
            shear: DVec3::new(d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]),
        }
    }

    /// The entry distance into `b` if the ray meets it within `[0, tmax]`.
    fn slab(&self, b: &Aabb, tmax: f64) -> Option<f64> {
        let lo = (DVec3::from(b.min.map(f64::from)) - self.origin) * self.inv;
        let hi = (DVec3::from(b.max.map(f64::from)) - self.origin) * self.inv;
        let near = lo.min(hi).max_element().max(0.0);
        let far = lo.max(hi).min_element();
        // With the safe inverse a ray lying in one of the box's planes gets `0 * (1 / MIN_DIR)` = 0 there
        // and would leave at t = 0, missing the triangles on that face: a far distance of exactly 0 counts
        // as +inf (which can only keep a box that might have been culled).
        let far = if far == 0.0 { f64::INFINITY } else { far };
        let far = far * (1.0 + 2.0 * gamma(3));
        (near <= far && near <= tmax).then_some(near)
    }

    /// The watertight test: the hit distance if the ray meets the triangle within `[0, tmax]`.
    fn triangle(&self, v: &[f32; 9], tmax: f64) -> Option<f64> {
        let vert = |i: usize| {
            DVec3::new(
                f64::from(v[3 * i]),
                f64::from(v[3 * i + 1]),
                f64::from(v[3 * i + 2]),
            )
        };
        self.triangle_f64([vert(0), vert(1), vert(2)], tmax)
    }

    /// As [`Prepared::triangle`], for f64 vertices.
    fn triangle_f64(&self, v: [DVec3; 3], tmax: f64) -> Option<f64> {
        let [kx, ky, kz] = self.k;
        let (a, b, c) = (v[0] - self.origin, v[1] - self.origin, v[2] - self.origin);
        let s = self.shear;
        let (ax, ay) = (a[kx] - s.x * a[kz], a[ky] - s.y * a[kz]);
        let (bx, by) = (b[kx] - s.x * b[kz], b[ky] - s.y * b[kz]);
        let (cx, cy) = (c[kx] - s.x * c[kz], c[ky] - s.y * c[kz]);
        let u = cx * by - cy * bx;
        let v = ax * cy - ay * cx;
        let w = bx * ay - by * ax;
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let t_scaled = u * (s.z * a[kz]) + v * (s.z * b[kz]) + w * (s.z * c[kz]);
        let (t_abs, det_abs) = if det < 0.0 {
            (-t_scaled, -det)
        } else {
            (t_scaled, det)
        };
        if t_abs < 0.0 || t_abs > tmax * det_abs {
            return None;
        }
        Some(t_scaled / det)
    }
}

fn closer(t: f64, id: u32, best: &Option<Hit>) -> bool {
    match best {
        None => true,
        Some(h) => t < h.t || (t == h.t && id < h.triangle),
    }
}

/// What a trace looks for: hits in `[0, tmax]`, the closest one or any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Query {
    /// The farthest hit distance.
    pub tmax: f64,
    /// Stop at the first leaf with a hit (the kernel's any-hit walk, in the same order).
    pub any: bool,
}

impl Query {
    /// The closest hit at any distance: a camera ray's query.
    pub const CLOSEST: Query = Query {
        tmax: f64::INFINITY,
        any: false,
    };
}

/// The closest hit of `ray` through `bvh`, testing its f32 triangle buffer, recording the stack occupancy
/// and work in `stats`.
pub fn trace_bvh(bvh: &Bvh, ray: &Ray, stats: &mut TraceStats) -> Option<Hit> {
    trace(bvh, None, ray, Query::CLOSEST, stats)
}

/// As [`trace_bvh`], testing the f64 triangles of `scene` (the scene `bvh` was built over): the oracle.
pub fn trace_bvh_f64(scene: &Scene, bvh: &Bvh, ray: &Ray, stats: &mut TraceStats) -> Option<Hit> {
    trace(bvh, Some(scene), ray, Query::CLOSEST, stats)
}

/// As [`trace_bvh_f64`], for query `q`: with `q.any` the hit is the first leaf's closest, whose presence
/// (not its id) is the answer.
pub fn trace_query_f64(
    scene: &Scene,
    bvh: &Bvh,
    ray: &Ray,
    q: Query,
    stats: &mut TraceStats,
) -> Option<Hit> {
    trace(bvh, Some(scene), ray, q, stats)
}

fn trace(
    bvh: &Bvh,
    scene: Option<&Scene>,
    ray: &Ray,
    q: Query,
    stats: &mut TraceStats,
) -> Option<Hit> {
    let r = Prepared::new(ray);
    let mut best: Option<Hit> = None;
    let tmax = |best: &Option<Hit>| best.map_or(q.tmax, |h| h.t);
    let cull = |best: &Option<Hit>| tmax(best) * CULL_PAD;
    r.slab(&bvh.nodes[0].bounds, f64::INFINITY)?;
    let mut stack: Vec<(u32, f64)> = Vec::with_capacity(64);
    let mut node = 0u32;
    'walk: loop {
        stats.nodes_visited += 1;
        let n = &bvh.nodes[node as usize];
        if let Some([l, rt]) = n.children() {
            let t = cull(&best);
            let hl = r.slab(&bvh.nodes[l as usize].bounds, t);
            let hr = r.slab(&bvh.nodes[rt as usize].bounds, t);
            match (hl, hr) {
                (Some(a), Some(b)) => {
                    let (near, far, tfar) = if a <= b { (l, rt, b) } else { (rt, l, a) };
                    stack.push((far, tfar));
                    stats.max_stack = stats.max_stack.max(stack.len());
                    node = near;
                    continue 'walk;
                }
                (Some(_), None) => {
                    node = l;
                    continue 'walk;
                }
                (None, Some(_)) => {
                    node = rt;
                    continue 'walk;
                }
                (None, None) => {}
            }
        } else if let Some(range) = n.leaf_range() {
            for s in range {
                stats.triangle_tests += 1;
                let id = bvh.triangle_ids[s];
                let t = match scene {
                    Some(scene) => r.triangle_f64(vertices(scene, id), tmax(&best)),
                    None => r.triangle(&bvh.triangles[s], tmax(&best)),
                };
                if let Some(t) = t {
                    if closer(t, id, &best) {
                        best = Some(Hit { triangle: id, t });
                    }
                }
            }
            if q.any && best.is_some() {
                return best;
            }
        }
        while let Some((next, tnear)) = stack.pop() {
            if tnear <= cull(&best) {
                node = next;
                continue 'walk;
            }
        }
        return best;
    }
}

/// The closest hit of `ray` by testing every triangle of `scene`.
pub fn trace_brute_force(scene: &Scene, ray: &Ray, stats: &mut TraceStats) -> Option<Hit> {
    let r = Prepared::new(ray);
    let mut best: Option<Hit> = None;
    for id in 0..scene.triangles.len() as u32 {
        stats.triangle_tests += 1;
        if let Some(t) = r.triangle_f64(vertices(scene, id), best.map_or(f64::INFINITY, |h| h.t)) {
            if closer(t, id, &best) {
                best = Some(Hit { triangle: id, t });
            }
        }
    }
    best
}

/// The f64 vertices of triangle `id` of `scene`.
fn vertices(scene: &Scene, id: u32) -> [DVec3; 3] {
    scene.triangle_f64(id).map(DVec3::from)
}

/// How to find hits.
#[derive(Clone, Copy, Debug)]
pub enum Accel<'a> {
    /// Traverse this BVH (built over the same scene).
    Bvh(&'a Bvh),
    /// Test every triangle (for validating traversal on small scenes).
    BruteForce,
}

/// A rendered image: per pixel (row-major, top row first) the triangle id, distance and shade.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Scene triangle id per pixel, [`MISS`] for none.
    pub ids: Vec<u32>,
    /// Hit distance per pixel, +inf for a miss.
    pub depth: Vec<f64>,
    /// Headlight shade `|n . d|` per pixel (n the unit geometric normal), 0 for a miss.
    pub shade: Vec<f64>,
    /// RGBA8 per pixel: grey `round(255 shade)`, or [`BACKGROUND`].
    pub rgba: Vec<u8>,
    /// The deepest stack each pixel's walk reached (0 by brute force).
    pub stack_depth: Vec<u32>,
    /// Traversal counters over all pixels.
    pub stats: TraceStats,
}

/// The shade of a hit: `|n . d|` with `n` the unit geometric normal of the triangle.
pub fn shade(scene: &Scene, triangle: u32, dir: DVec3) -> f64 {
    let [a, b, c] = vertices(scene, triangle);
    let n = (b - a).cross(c - a).normalize_or_zero();
    n.dot(dir).abs().min(1.0)
}

/// The RGBA8 colour of a pixel with this hit and shade.
pub fn pixel_colour(hit: bool, shade: f64) -> [u8; 4] {
    if hit {
        let q = (255.0 * shade).round().clamp(0.0, 255.0) as u8;
        [q, q, q, 255]
    } else {
        BACKGROUND
    }
}

/// The number of threads [`render`] uses (rayon's global pool).
pub fn worker_threads() -> usize {
    rayon::current_num_threads()
}

/// Renders `scene` seen by `camera` at `width` x `height`, rows in parallel.
pub fn render(
    scene: &Scene,
    accel: Accel,
    camera: &Camera,
    width: u32,
    height: u32,
) -> Result<Frame> {
    render_with_progress(scene, accel, camera, width, height, &|| {})
}

/// As [`render`], calling `row_done` after each finished row (from worker threads).
pub fn render_with_progress(
    scene: &Scene,
    accel: Accel,
    camera: &Camera,
    width: u32,
    height: u32,
    row_done: &(dyn Fn() + Sync),
) -> Result<Frame> {
    ensure!(
        width > 0 && height > 0,
        "the image size must be positive, got {width}x{height}"
    );
    if let Accel::Bvh(bvh) = accel {
        ensure!(
            bvh.triangle_ids.len() == scene.triangles.len(),
            "the BVH was built over {} triangles, the scene has {}",
            bvh.triangle_ids.len(),
            scene.triangles.len()
        );
    }
    let basis = camera.basis();
    type Row = (Vec<Option<Hit>>, Vec<DVec3>, Vec<u32>, TraceStats);
    let rows: Vec<Row> = (0..height)
        .into_par_iter()
        .map(|y| {
            let mut stats = TraceStats::default();
            let mut hits = Vec::with_capacity(width as usize);
            let mut dirs = Vec::with_capacity(width as usize);
            let mut depths = Vec::with_capacity(width as usize);
            for x in 0..width {
                let ray = camera.ray_with(&basis, x, y, width, height);
                let mut s = TraceStats::default();
                hits.push(match accel {
                    Accel::Bvh(bvh) => trace_bvh_f64(scene, bvh, &ray, &mut s),
                    Accel::BruteForce => trace_brute_force(scene, &ray, &mut s),
                });
                dirs.push(ray.dir);
                depths.push(s.max_stack as u32);
                stats = stats.merge(s);
            }
            row_done();
            (hits, dirs, depths, stats)
        })
        .collect();
    let n = width as usize * height as usize;
    let mut frame = Frame {
        width,
        height,
        ids: Vec::with_capacity(n),
        depth: Vec::with_capacity(n),
        shade: Vec::with_capacity(n),
        rgba: Vec::with_capacity(4 * n),
        stack_depth: Vec::with_capacity(n),
        stats: TraceStats::default(),
    };
    for (hits, dirs, depths, stats) in rows {
        frame.stats = frame.stats.merge(stats);
        frame.stack_depth.extend(depths);
        for (hit, dir) in hits.into_iter().zip(dirs) {
            let s = hit.map_or(0.0, |h| shade(scene, h.triangle, dir));
            frame.ids.push(hit.map_or(MISS, |h| h.triangle));
            frame.depth.push(hit.map_or(f64::INFINITY, |h| h.t));
            frame.shade.push(s);
            frame.rgba.extend(pixel_colour(hit.is_some(), s));
        }
    }
    Ok(frame)
}

impl Frame {
    /// Writes the RGBA8 image as a PNG file.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_png(path, self.width, self.height, &self.rgba)
    }
}

/// Writes `rgba` (`width * height * 4` bytes, top row first) as an 8-bit RGBA PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<()> {
    ensure!(
        rgba.len() == width as usize * height as usize * 4,
        "{}: {} bytes is not a {width}x{height} RGBA8 image",
        path.display(),
        rgba.len()
    );
    let file = std::fs::File::create(path)
        .with_context(|| format!("{}: cannot create the file", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgba);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc
        .write_header()
        .with_context(|| format!("{}: cannot write the PNG header", path.display()))?;
    writer
        .write_image_data(rgba)
        .with_context(|| format!("{}: cannot write the PNG data", path.display()))?;
    writer
        .finish()
        .with_context(|| format!("{}: cannot finish the PNG", path.display()))?;
    Ok(())
}
