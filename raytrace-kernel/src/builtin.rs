//! Procedural `builtin:NAME` scenes: deterministic, no files.

use anyhow::{bail, Result};
use glam::DVec3;
use lalo_ir::random::SplitMix64;
use std::collections::HashMap;

use crate::camera::{Camera, Projection};
use crate::scene::{LoadReport, RawMesh, Scene};

/// The built-in scene names with a one-line description each.
pub const NAMES: &[(&str, &str)] = &[
    (
        "cornell",
        "a Cornell-like box with two blocks, 34 triangles",
    ),
    (
        "small",
        "a small terrain with spheres and boxes, 3,786 triangles",
    ),
    (
        "sphere",
        "a closed icosphere of 81,920 triangles (for watertightness checks)",
    ),
    (
        "study",
        "terrain, displaced spheres and boxes, 278,502 triangles (the seed study's size)",
    ),
    (
        "large",
        "the study's scene four times denser, 1,114,002 triangles",
    ),
    (
        "far-sheet",
        "stress: a 0.15-wide bumpy sheet of 7,200 triangles 2.3e4 from the origin, seen from 0.2 away \
         (parameters `:offset=2.3e4`, `:size=0.15`)",
    ),
    (
        "tiny-on-ground",
        "stress: a 1e-3 sphere of 1,280 triangles on a 2e4-wide ground of 2, seen from close \
         (parameters `:radius=1e-3`, `:ground=1e4`)",
    ),
    (
        "tilted-ground",
        "stress: a 1e-3 sphere of 1,280 triangles sunk into a 1e5-wide ground of 2 tilted by 25 degrees, \
         seen from 5e-4 away (parameters `:radius=1e-3`, `:ground=5e4`, `:tilt=25`)",
    ),
    (
        "ortho-cube",
        "stress: a unit cube of 12 triangles, orthographic view along -z (rays in coordinate planes)",
    ),
];

/// The built-in stress scenes: each has its own view ([`Scene::view`]) and optional `:KEY=VALUE`
/// parameters after the name.
const STRESS: &[(&str, &[(&str, f64)])] = &[
    ("far-sheet", &[("offset", 2.3e4), ("size", 0.15)]),
    ("tiny-on-ground", &[("radius", 1e-3), ("ground", 1e4)]),
    (
        "tilted-ground",
        &[("radius", 1e-3), ("ground", 5e4), ("tilt", 25.0)],
    ),
    ("ortho-cube", &[]),
];

/// Builds the built-in scene `name` (a stress scene's name may carry `:KEY=VALUE` parameters).
pub fn scene(name: &str) -> Result<(Scene, LoadReport)> {
    let full = format!("builtin:{name}");
    let base = name.split(':').next().unwrap_or_default();
    if let Some((_, defaults)) = STRESS.iter().find(|(n, _)| *n == base) {
        let mut params: Vec<(&str, f64)> = defaults.to_vec();
        for item in name.split(':').skip(1) {
            let parsed = item
                .split_once('=')
                .and_then(|(k, v)| Some((k.trim(), v.trim().parse::<f64>().ok()?)));
            // Angles may be 0 (`tilt=0` is the untilted control); sizes must be positive.
            let ok =
                |(k, v): &(&str, f64)| v.is_finite() && (*v > 0.0 || (*k == "tilt" && *v == 0.0));
            let Some((key, value)) = parsed.filter(ok) else {
                bail!("{full}: `{item}` is not KEY=VALUE with a positive number (tilt: 0 or more)");
            };
            let Some(p) = params.iter_mut().find(|(k, _)| *k == key) else {
                let keys: Vec<&str> = defaults.iter().map(|(k, _)| *k).collect();
                bail!(
                    "{full}: unknown parameter `{key}`; builtin:{base} takes {}",
                    if keys.is_empty() {
                        "none".to_string()
                    } else {
                        keys.join(", ")
                    }
                );
            };
            p.1 = value;
        }
        let get = |key: &str| params.iter().find(|(k, _)| *k == key).map_or(0.0, |p| p.1);
        let ((positions, triangles), view) = match base {
            "far-sheet" => far_sheet(get("offset"), get("size")),
            "tiny-on-ground" => tiny_on_ground(get("radius"), get("ground")),
            "tilted-ground" => tilted_ground(get("radius"), get("ground"), get("tilt")),
            _ => ortho_cube(),
        };
        let (mut scene, report) = Scene::from_mesh(full, positions, triangles)?;
        scene.view = Some(view?);
        return Ok((scene, report));
    }
    let (positions, triangles) = match name {
        "cornell" => cornell(),
        "small" => field(&Field {
            grid: 24,
            spheres: 8,
            sphere_level: 2,
            boxes: 6,
            extent: 20.0,
        }),
        "sphere" => icosphere(6),
        "study" => field(&Field {
            grid: 256,
            spheres: 115,
            sphere_level: 3,
            boxes: 19,
            extent: 50.0,
        }),
        "large" => field(&Field {
            grid: 512,
            spheres: 460,
            sphere_level: 3,
            boxes: 76,
            extent: 100.0,
        }),
        _ => {
            let known: Vec<String> = NAMES
                .iter()
                .map(|(n, d)| format!("  builtin:{n}: {d}"))
                .collect();
            bail!(
                "unknown built-in scene `{full}`; the known ones are:\n{}",
                known.join("\n")
            );
        }
    };
    Scene::from_mesh(full, positions, triangles)
}

/// A bumpy sheet `size` wide of 60 x 60 quads, centred `offset` from the origin (along (1, -1/2, 1/4),
/// normalised), seen with a pinhole from about `1.4 size` away: world coordinates far larger than the
/// scene, where f32 quantises them (the case for `rebase`).
fn far_sheet(offset: f64, size: f64) -> (RawMesh, Result<Camera>) {
    let at = DVec3::new(1.0, -0.5, 0.25).normalize() * offset;
    let (p, t) = bumpy_sheet(60, size, at);
    let eye = at + DVec3::new(0.8, 0.667, 1.0) * size;
    let cam = Camera::new(eye, at, DVec3::Y, Projection::Pinhole { fov_deg: 50.0 });
    ((p, t), cam)
}

/// A bumpy sheet of `n x n` quads (`2 n^2` triangles), `size` wide, centred at `at` (computed in f64): its
/// vertices and triangles.
pub fn bumpy_sheet(n: u32, size: f64, at: DVec3) -> RawMesh {
    let (mut p, mut t) = (Vec::new(), Vec::new());
    let step = size / f64::from(n);
    for j in 0..=n {
        for i in 0..=n {
            let (x, z) = (
                f64::from(i) * step - 0.5 * size,
                f64::from(j) * step - 0.5 * size,
            );
            let y = 0.08 * size * (7.0 * x / size).sin() * (5.0 * z / size).cos();
            p.push((at + DVec3::new(x, y, z)).to_array());
        }
    }
    let a = |i: u32, j: u32| j * (n + 1) + i;
    for j in 0..n {
        for i in 0..n {
            t.push([a(i, j), a(i, j + 1), a(i + 1, j + 1)]);
            t.push([a(i, j), a(i + 1, j + 1), a(i + 1, j)]);
        }
    }
    (p, t)
}

/// An icosphere of radius `radius` (1,280 triangles) resting on a square ground `2 ground` wide, seen from
/// a few radii away: a huge triangle much nearer than its size (the case for `plane-distance`).
fn tiny_on_ground(radius: f64, ground: f64) -> (RawMesh, Result<Camera>) {
    let (sphere, mut t) = icosphere(3);
    let r = radius;
    let mut p: Vec<[f64; 3]> = sphere
        .iter()
        .map(|v| [r * v[0], r * (1.2 + v[1]), r * v[2]])
        .collect();
    let (g, b) = (ground, p.len() as u32);
    p.extend([[-g, 0.0, -g], [-g, 0.0, g], [g, 0.0, g], [g, 0.0, -g]]);
    t.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
    let cam = Camera::new(
        DVec3::new(2.0, 0.3, 2.0) * r,
        DVec3::new(0.0, 1.0, 0.0) * r,
        DVec3::Y,
        Projection::Pinhole { fov_deg: 60.0 },
    );
    ((p, t), cam)
}

/// An icosphere of radius `radius` (1,280 triangles) sunk to 0.8 of its radius into a square ground
/// `2 ground` wide, the whole turned by `tilt` degrees about an axis that is no coordinate axis, seen from
/// about half a radius off the sphere towards the circle where the two meet: a huge triangle in no
/// coordinate plane, nearer than its size, crossing a tiny one at near-equal depths.
fn tilted_ground(radius: f64, ground: f64, tilt: f64) -> (RawMesh, Result<Camera>) {
    let turn =
        glam::DQuat::from_axis_angle(DVec3::new(1.0, 0.35, -0.6).normalize(), tilt.to_radians());
    let r = radius;
    let (sphere, mut t) = icosphere(3);
    let mut p: Vec<[f64; 3]> = sphere
        .iter()
        .map(|v| [r * v[0], r * (0.8 + v[1]), r * v[2]])
        .collect();
    let (g, b) = (ground, p.len() as u32);
    p.extend([[-g, 0.0, -g], [-g, 0.0, g], [g, 0.0, g], [g, 0.0, -g]]);
    t.extend([[b, b + 1, b + 2], [b, b + 2, b + 3]]);
    let p = p
        .iter()
        .map(|v| (turn * DVec3::from(*v)).to_array())
        .collect();
    let cam = Camera::new(
        turn * (DVec3::new(0.9, 0.35, 1.3) * r),
        turn * (DVec3::new(0.34, 0.0, 0.49) * r),
        turn * DVec3::Y,
        Projection::Pinhole { fov_deg: 60.0 },
    );
    ((p, t), cam)
}

/// The cube `[-1/2, 1/2]^3` seen orthographically along -z, 2 high: rays in coordinate planes, through its
/// edges and vertices (the case for `exact-edges`).
fn ortho_cube() -> (RawMesh, Result<Camera>) {
    let mut m = Mesh::default();
    m.block([0.0; 3], [0.5; 3], 0.0);
    let cam = Camera::new(
        DVec3::new(0.0, 0.0, 6.0),
        DVec3::ZERO,
        DVec3::Y,
        Projection::Orthographic { height: 2.0 },
    );
    (m.finish(), cam)
}

/// A mesh under construction.
#[derive(Default)]
struct Mesh {
    positions: Vec<[f64; 3]>,
    triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn vertex(&mut self, p: [f64; 3]) -> u32 {
        self.positions.push(p);
        (self.positions.len() - 1) as u32
    }

    /// A quad `a b c d` (counter-clockwise) as two triangles.
    fn quad(&mut self, q: [[f64; 3]; 4]) {
        let [a, b, c, d] = q.map(|p| self.vertex(p));
        self.triangles.push([a, b, c]);
        self.triangles.push([a, c, d]);
    }

    /// A box of half-size `h` centred at `c`, rotated by `angle` radians about +Y: 12 triangles.
    fn block(&mut self, c: [f64; 3], h: [f64; 3], angle: f64) {
        let (s, co) = angle.sin_cos();
        let corner = |i: usize| {
            let x = if i & 1 == 0 { -h[0] } else { h[0] };
            let y = if i & 2 == 0 { -h[1] } else { h[1] };
            let z = if i & 4 == 0 { -h[2] } else { h[2] };
            [c[0] + co * x + s * z, c[1] + y, c[2] - s * x + co * z]
        };
        for f in BOX_FACES {
            self.quad(f.map(corner));
        }
    }

    fn finish(self) -> RawMesh {
        (self.positions, self.triangles)
    }
}

/// The faces of a box whose corner `i` has bit 0, 1, 2 set for its +x, +y, +z side: corner-index quads,
/// wound outwards.
pub const BOX_FACES: [[usize; 4]; 6] = [
    [0, 2, 3, 1],
    [4, 5, 7, 6],
    [0, 1, 5, 4],
    [2, 6, 7, 3],
    [0, 4, 6, 2],
    [1, 3, 7, 5],
];

/// Uniform in `[lo, hi)`.
fn range(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.unit_f64()
}

fn cornell() -> RawMesh {
    let mut m = Mesh::default();
    let (l, h) = (-1.0, 1.0);
    m.quad([[l, l, l], [h, l, l], [h, l, h], [l, l, h]]); // floor
    m.quad([[l, h, l], [l, h, h], [h, h, h], [h, h, l]]); // ceiling
    m.quad([[l, l, l], [l, h, l], [h, h, l], [h, l, l]]); // back wall
    m.quad([[l, l, l], [l, l, h], [l, h, h], [l, h, l]]); // left wall
    m.quad([[h, l, l], [h, h, l], [h, h, h], [h, l, h]]); // right wall
    m.block([-0.35, -0.4, -0.3], [0.28, 0.6, 0.28], 0.3);
    m.block([0.35, -0.7, 0.3], [0.28, 0.3, 0.28], -0.3);
    m.finish()
}

/// The unit icosphere after `level` subdivisions of an icosahedron: `20 * 4^level` triangles, closed, with
/// shared vertices (so the mesh is watertight).
pub fn icosphere(level: u32) -> RawMesh {
    icosphere_f64(level)
}

fn icosphere_f64(level: u32) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut pos: Vec<[f64; 3]> = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .map(normalize)
    .to_vec();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, pos: &mut Vec<[f64; 3]>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                let (p, q) = (pos[a as usize], pos[b as usize]);
                pos.push(normalize([0, 1, 2].map(|k| p[k] + q[k])));
                (pos.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut pos);
            let bc = midpoint(b, c, &mut pos);
            let ca = midpoint(c, a, &mut pos);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    (pos, tris)
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|c| c / l)
}

/// Parameters of the terrain-with-objects scenes.
struct Field {
    /// Terrain quads per side (`2 * grid^2` triangles).
    grid: u32,
    /// Displaced icospheres.
    spheres: u32,
    /// Subdivision level of each sphere (`20 * 4^level` triangles).
    sphere_level: u32,
    /// Rotated boxes (12 triangles each).
    boxes: u32,
    /// Half the terrain's side length.
    extent: f64,
}

fn terrain_height(x: f64, z: f64) -> f64 {
    4.0 * (0.08 * x).sin() * (0.06 * z).cos()
        + 1.5 * (0.23 * x + 1.0).sin() * (0.19 * z + 2.0).sin()
        + 0.4 * (0.7 * x).sin() * (0.9 * z).cos()
}

/// A rolling terrain with displaced spheres, boxes and one upright panel (2 triangles).
fn field(f: &Field) -> RawMesh {
    let mut m = Mesh::default();
    let n = f.grid as usize;
    let e = f.extent;
    let step = 2.0 * e / n as f64;
    let base = m.positions.len() as u32;
    for j in 0..=n {
        for i in 0..=n {
            let (x, z) = (-e + i as f64 * step, -e + j as f64 * step);
            m.vertex([x, terrain_height(x, z), z]);
        }
    }
    let at = |i: usize, j: usize| base + (j * (n + 1) + i) as u32;
    for j in 0..n {
        for i in 0..n {
            m.triangles.push([at(i, j), at(i, j + 1), at(i + 1, j + 1)]);
            m.triangles.push([at(i, j), at(i + 1, j + 1), at(i + 1, j)]);
        }
    }

    let mut rng = SplitMix64::new(0x1a10_5eed);
    let (unit, unit_tris) = icosphere_f64(f.sphere_level);
    let inner = 0.85 * e;
    for _ in 0..f.spheres {
        let (cx, cz) = (
            range(&mut rng, -inner, inner),
            range(&mut rng, -inner, inner),
        );
        let r = range(&mut rng, 0.03, 0.1) * e;
        let cy = terrain_height(cx, cz) + 0.7 * r;
        let (fx, fy, fz) = (
            range(&mut rng, 3.0, 7.0),
            range(&mut rng, 3.0, 7.0),
            range(&mut rng, 3.0, 7.0),
        );
        let phase = range(&mut rng, 0.0, std::f64::consts::TAU);
        let amp = range(&mut rng, 0.05, 0.2);
        let first = m.positions.len() as u32;
        for p in &unit {
            let bump = (fx * p[0] + phase).sin() * (fy * p[1]).sin() * (fz * p[2] + phase).cos();
            let s = r * (1.0 + amp * bump);
            m.vertex([cx + s * p[0], cy + s * p[1], cz + s * p[2]]);
        }
        m.triangles
            .extend(unit_tris.iter().map(|t| t.map(|v| first + v)));
    }
    for _ in 0..f.boxes {
        let (cx, cz) = (
            range(&mut rng, -inner, inner),
            range(&mut rng, -inner, inner),
        );
        let h = [
            range(&mut rng, 0.01, 0.04) * e,
            range(&mut rng, 0.02, 0.12) * e,
            range(&mut rng, 0.01, 0.04) * e,
        ];
        let cy = terrain_height(cx, cz) + 0.8 * h[1];
        m.block([cx, cy, cz], h, range(&mut rng, 0.0, 1.57));
    }
    let (w, top) = (0.3 * e, 0.35 * e);
    let z = -0.9 * e;
    m.quad([[-w, 0.0, z], [w, 0.0, z], [w, top, z], [-w, top, z]]);
    m.finish()
}
