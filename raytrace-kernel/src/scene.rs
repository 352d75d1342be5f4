//! Triangle scenes: the mesh type, its load report, and loading from files or `builtin:NAME`.

use anyhow::{bail, Context, Result};
use std::fmt;
use std::io::Read;
use std::path::Path;

use crate::{builtin, obj, ply};

/// An axis-aligned bounding box in f32.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// The smallest corner.
    pub min: [f32; 3],
    /// The largest corner.
    pub max: [f32; 3],
}

impl Aabb {
    /// The empty box: `min` is +inf and `max` is -inf, so any union with it is the other operand.
    pub const EMPTY: Aabb = Aabb {
        min: [f32::INFINITY; 3],
        max: [f32::NEG_INFINITY; 3],
    };

    /// The box grown to contain `p`.
    pub fn with_point(self, p: [f32; 3]) -> Aabb {
        Aabb {
            min: [0, 1, 2].map(|k| self.min[k].min(p[k])),
            max: [0, 1, 2].map(|k| self.max[k].max(p[k])),
        }
    }

    /// The smallest box containing both.
    pub fn union(self, o: &Aabb) -> Aabb {
        Aabb {
            min: [0, 1, 2].map(|k| self.min[k].min(o.min[k])),
            max: [0, 1, 2].map(|k| self.max[k].max(o.max[k])),
        }
    }

    /// Whether the box contains nothing (some `min > max`).
    pub fn is_empty(&self) -> bool {
        (0..3).any(|k| self.min[k] > self.max[k])
    }

    /// Whether `o` lies inside this box (boundaries included).
    pub fn contains(&self, o: &Aabb) -> bool {
        (0..3).all(|k| self.min[k] <= o.min[k] && o.max[k] <= self.max[k])
    }

    /// The extent along each axis (zero for an empty box).
    pub fn extent(&self) -> [f32; 3] {
        if self.is_empty() {
            return [0.0; 3];
        }
        [0, 1, 2].map(|k| self.max[k] - self.min[k])
    }

    /// The surface area, in f64 so that huge boxes do not overflow (zero for an empty box).
    pub fn area(&self) -> f64 {
        let [x, y, z] = self.extent().map(f64::from);
        2.0 * (x * y + y * z + z * x)
    }

    /// The centre point.
    pub fn center(&self) -> [f32; 3] {
        [0, 1, 2].map(|k| 0.5 * self.min[k] + 0.5 * self.max[k])
    }
}

impl fmt::Display for Aabb {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [a, b, c] = self.min;
        let [x, y, z] = self.max;
        write!(f, "[{a}, {b}, {c}] .. [{x}, {y}, {z}]")
    }
}

/// A triangle mesh ready for BVH building: finite vertices, in-range indices, no degenerate triangles.
#[derive(Clone, Debug)]
pub struct Scene {
    /// A human-readable name (the file name or `builtin:NAME`).
    pub name: String,
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Triangles as indices into `positions`; a triangle's id is its index here.
    pub triangles: Vec<[u32; 3]>,
    /// The bounds of all vertices referenced by a triangle.
    pub bounds: Aabb,
}

/// Vertex positions and triangles as read, before [`Scene::from_mesh`] checks them.
pub type RawMesh = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// What loading a scene found and dropped.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadReport {
    /// Triangles kept.
    pub triangles: usize,
    /// Vertices in the mesh (referenced or not).
    pub vertices: usize,
    /// Bounds of the kept triangles.
    pub bounds: Aabb,
    /// Triangles dropped because two of their vertex indices are equal.
    pub dropped_repeated_index: usize,
    /// Triangles dropped because their edge cross product, computed exactly in f64, is zero.
    pub dropped_zero_area: usize,
}

impl fmt::Display for LoadReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} triangles, {} vertices, bounds {}, dropped {} with repeated vertex indices and {} of zero area",
            self.triangles,
            self.vertices,
            self.bounds,
            self.dropped_repeated_index,
            self.dropped_zero_area
        )
    }
}

/// Whether the triangle `a, b, c` has exactly zero area. Differences of f32 values and their products are
/// exact in f64 up to the final subtraction, so this is zero only for (numerically) collinear points.
fn zero_area(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> bool {
    let e1 = [0, 1, 2].map(|k| f64::from(b[k]) - f64::from(a[k]));
    let e2 = [0, 1, 2].map(|k| f64::from(c[k]) - f64::from(a[k]));
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    n == [0.0; 3]
}

impl Scene {
    /// Checks a raw mesh (finite coordinates, indices in range), drops degenerate triangles and computes bounds.
    ///
    /// Errors name the offending vertex or face by its index in the input; `name` prefixes every message.
    pub fn from_mesh(
        name: impl Into<String>,
        positions: Vec<[f32; 3]>,
        faces: Vec<[u32; 3]>,
    ) -> Result<(Scene, LoadReport)> {
        let name = name.into();
        if let Some((i, p)) = positions
            .iter()
            .enumerate()
            .find(|(_, p)| p.iter().any(|c| !c.is_finite()))
        {
            bail!(
                "{name}: vertex {i} has a non-finite coordinate ({}, {}, {})",
                p[0],
                p[1],
                p[2]
            );
        }
        let n = positions.len();
        let face_count = faces.len();
        let mut triangles = Vec::with_capacity(faces.len());
        let (mut repeated, mut zero) = (0, 0);
        let mut bounds = Aabb::EMPTY;
        for (i, f) in faces.into_iter().enumerate() {
            if let Some(&bad) = f.iter().find(|&&v| v as usize >= n) {
                bail!("{name}: triangle {i} uses vertex index {bad}, but the mesh has only {n} vertices");
            }
            let [a, b, c] = f.map(|v| positions[v as usize]);
            if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
                repeated += 1;
            } else if zero_area(a, b, c) {
                zero += 1;
            } else {
                bounds = bounds.with_point(a).with_point(b).with_point(c);
                triangles.push(f);
            }
        }
        if triangles.is_empty() {
            if face_count == 0 {
                bail!("{name}: the mesh has no triangles ({n} vertices, no faces)");
            }
            bail!(
                "{name}: the mesh has no triangles left: all {face_count} are degenerate \
                 ({repeated} with repeated vertex indices, {zero} of zero area)"
            );
        }
        let report = LoadReport {
            triangles: triangles.len(),
            vertices: n,
            bounds,
            dropped_repeated_index: repeated,
            dropped_zero_area: zero,
        };
        let scene = Scene {
            name,
            positions,
            triangles,
            bounds,
        };
        Ok((scene, report))
    }

    /// Loads `builtin:NAME` or a file (`.obj`, `.ply`, either optionally gzipped as `.obj.gz`, `.ply.gz`).
    pub fn load(spec: &str) -> Result<(Scene, LoadReport)> {
        match spec.strip_prefix("builtin:") {
            Some(name) => builtin::scene(name),
            None => Scene::load_file(Path::new(spec)),
        }
    }

    /// Loads a mesh file; the format follows the extension.
    pub fn load_file(path: &Path) -> Result<(Scene, LoadReport)> {
        let display = path.display().to_string();
        let lower = display.to_ascii_lowercase();
        let (inner, gz) = match lower.strip_suffix(".gz") {
            Some(inner) => (inner.to_string(), true),
            None => (lower.clone(), false),
        };
        let format = if inner.ends_with(".obj") {
            Format::Obj
        } else if inner.ends_with(".ply") {
            Format::Ply
        } else {
            bail!("{display}: unknown scene format (expected .obj, .ply, .obj.gz or .ply.gz)");
        };
        let raw =
            std::fs::read(path).with_context(|| format!("{display}: cannot read the file"))?;
        let data = if gz {
            let mut out = Vec::new();
            flate2::read::MultiGzDecoder::new(raw.as_slice())
                .read_to_end(&mut out)
                .with_context(|| format!("{display}: not a valid gzip file"))?;
            out
        } else {
            raw
        };
        if data.is_empty() {
            bail!("{display}: the file is empty");
        }
        let (positions, faces) = match format {
            Format::Obj => obj::parse(&display, &data)?,
            Format::Ply => ply::parse(&display, &data)?,
        };
        Scene::from_mesh(display, positions, faces)
    }

    /// The three vertex positions of triangle `id`.
    pub fn triangle(&self, id: u32) -> [[f32; 3]; 3] {
        self.triangles[id as usize].map(|v| self.positions[v as usize])
    }
}

enum Format {
    Obj,
    Ply,
}
