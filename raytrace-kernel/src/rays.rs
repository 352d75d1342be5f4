//! The rays a render traces beyond the camera's: ambient occlusion, a diffuse bounce and shadow rays,
//! generated on the host from the primary hits, in coherent or shuffled order, with the image each makes.
//!
//! A secondary ray starts at its primary hit: the point `o + t d` of the camera ray, moved onto the f64
//! plane of the triangle hit (so the kernel's f32 `t` leaves no error across the surface), rounded to f32
//! in the kernel's frame (relative to the eye when rebased) and offset from the surface by the method of
//! Wächter and Binder ("A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems, 2019):
//! along the geometric normal turned towards the camera, 256 ulps of each coordinate (a fixed 2^-16 per
//! unit of normal near the origin, where ulps vanish). The direction is drawn in f64 and rounded to f32;
//! the ray the kernel reads is then exactly the ray the f64 reference traces (its words widened), so the
//! comparison is per ray, not per pixel.
//!
//! | kind | rays per hit | direction | `tmax` | query |
//! |---|---|---|---|---|
//! | `ao[:samples=K,radius=R]` | `K` (4) | cosine-weighted about the normal | `R` (a tenth of the scene's diagonal) | any hit |
//! | `diffuse` | 1 | cosine-weighted about the normal | +inf | closest hit |
//! | `shadow[:light=X,Y,Z]` | 1 where the light is in front of the surface | to the point light | its distance | any hit |
//!
//! Samples come from [`SplitMix64`] seeded by [`RAY_SEED`] and the ray's index, so a frame's rays do not
//! depend on the order they are traced in. `shuffled` traces them in a fixed pseudo-random permutation
//! across invocations (Fisher-Yates from [`RAY_SEED`]), so neighbouring lanes take unrelated rays.

use anyhow::{bail, ensure, Context, Result};
use glam::DVec3;
use lalo_backends::inputs::{BufferData, Inputs};
use lalo_ir::random::SplitMix64;

use crate::camera::{Camera, Ray};
use crate::kernel::RAY_WORDS;
use crate::reference::{self, MISS};
use crate::scene::Scene;

/// The seed of every sample and of the shuffle.
pub const RAY_SEED: u64 = 0x1a10_5eed_0bad_cafe;
/// Ambient-occlusion rays per primary hit unless `samples=` says otherwise.
pub const DEFAULT_AO_SAMPLES: u32 = 4;
/// The most ambient-occlusion rays per hit.
pub const MAX_AO_SAMPLES: u32 = 256;

/// Which rays a render traces.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum RayKind {
    /// One camera ray per pixel, closest hit.
    #[default]
    Primary,
    /// Ambient occlusion: `samples` cosine-weighted rays per hit, any hit within `radius`.
    Ao {
        /// Rays per hit.
        samples: u32,
        /// Their length; `None` is a tenth of the scene's diagonal.
        radius: Option<f64>,
    },
    /// One cosine-weighted bounce per hit, closest hit.
    Diffuse,
    /// One ray per hit towards a point light, any hit before it.
    Shadow {
        /// The light; `None` places it above the scene (see [`RayKind::resolved`]).
        light: Option<DVec3>,
    },
}

impl RayKind {
    /// The kinds' names, for messages.
    pub const NAMES: &'static str =
        "primary, ao[:samples=K,radius=R], diffuse, shadow[:light=X,Y,Z]";

    /// Parses `primary`, `ao`, `ao:samples=8`, `ao:samples=8,radius=0.5`, `diffuse`, `shadow` or
    /// `shadow:light=1,2,3`.
    pub fn parse(spec: &str) -> Result<RayKind> {
        let (name, args) = match spec.split_once(':') {
            Some((n, a)) => (n, Some(a)),
            None => (spec, None),
        };
        let kind = match name {
            "primary" => RayKind::Primary,
            "diffuse" => RayKind::Diffuse,
            "ao" => {
                let (mut samples, mut radius) = (DEFAULT_AO_SAMPLES, None);
                for (key, value) in key_values(spec, args)? {
                    match key {
                        "samples" => {
                            samples = value.parse().ok().filter(|k| (1..=MAX_AO_SAMPLES).contains(k))
                                .with_context(|| format!("--rays `{spec}`: samples=`{value}` is not a count in 1..={MAX_AO_SAMPLES}"))?;
                        }
                        "radius" => {
                            let r: f64 = value.parse().ok().filter(|r: &f64| r.is_finite() && *r > 0.0)
                                .with_context(|| format!("--rays `{spec}`: radius=`{value}` is not a positive finite distance"))?;
                            radius = Some(r);
                        }
                        _ => bail!(
                            "--rays `{spec}`: unknown key `{key}` (ao takes samples= and radius=)"
                        ),
                    }
                }
                return Ok(RayKind::Ao { samples, radius });
            }
            "shadow" => {
                let mut light = None;
                for (key, value) in key_values(spec, args)? {
                    ensure!(
                        key == "light",
                        "--rays `{spec}`: unknown key `{key}` (shadow takes light=X,Y,Z)"
                    );
                    light = Some(point(spec, value)?);
                }
                return Ok(RayKind::Shadow { light });
            }
            _ => bail!(
                "--rays `{spec}`: unknown ray kind `{name}`; expected {}",
                RayKind::NAMES
            ),
        };
        ensure!(
            args.is_none(),
            "--rays `{spec}`: `{name}` takes no parameters"
        );
        Ok(kind)
    }

    /// The kind's name alone (`ao`, `shadow`, ...).
    pub fn name(self) -> &'static str {
        match self {
            RayKind::Primary => "primary",
            RayKind::Ao { .. } => "ao",
            RayKind::Diffuse => "diffuse",
            RayKind::Shadow { .. } => "shadow",
        }
    }

    /// Whether the rays start at primary hits.
    pub fn is_secondary(self) -> bool {
        self != RayKind::Primary
    }

    /// What the kernel looks for along these rays.
    pub fn query(self) -> crate::kernel::Query {
        match self {
            RayKind::Ao { .. } | RayKind::Shadow { .. } => crate::kernel::Query::Any,
            RayKind::Primary | RayKind::Diffuse => crate::kernel::Query::Closest,
        }
    }

    /// Rays per primary hit at most.
    pub fn per_hit(self) -> u32 {
        match self {
            RayKind::Ao { samples, .. } => samples,
            _ => 1,
        }
    }

    /// The kind with its defaults filled in for `scene` seen by `camera`: the AO radius a tenth of the
    /// scene box's diagonal; the light `0.75` diagonals from the box's centre, towards the camera's up
    /// turned half-way to its right and half-way back towards the eye.
    pub fn resolved(self, scene: &Scene, camera: &Camera) -> RayKind {
        let b = &scene.bounds;
        let lo = DVec3::from(b.min.map(f64::from));
        let hi = DVec3::from(b.max.map(f64::from));
        let diagonal = (hi - lo).length().max(f64::MIN_POSITIVE);
        match self {
            RayKind::Ao { samples, radius } => RayKind::Ao {
                samples,
                radius: Some(radius.unwrap_or(0.1 * diagonal)),
            },
            RayKind::Shadow { light: None } => {
                let f = camera.basis();
                let towards = (f.up + 0.5 * f.right - 0.5 * f.forward).normalize();
                RayKind::Shadow {
                    light: Some(0.5 * (lo + hi) + 0.75 * diagonal * towards),
                }
            }
            k => k,
        }
    }
}

impl std::fmt::Display for RayKind {
    /// Writes the kind back in `--rays` syntax (defaults left out).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            RayKind::Ao { samples, radius } => {
                write!(f, "ao:samples={samples}")?;
                match radius {
                    Some(r) => write!(f, ",radius={r:?}"),
                    None => Ok(()),
                }
            }
            RayKind::Shadow { light: Some(l) } => {
                write!(f, "shadow:light={:?},{:?},{:?}", l.x, l.y, l.z)
            }
            k => f.write_str(k.name()),
        }
    }
}

/// `key=value` pairs of `args` (`None`: none), split at commas that start a new key.
fn key_values<'a>(spec: &str, args: Option<&'a str>) -> Result<Vec<(&'a str, &'a str)>> {
    let Some(args) = args else {
        return Ok(Vec::new());
    };
    let mut out: Vec<(&str, &str)> = Vec::new();
    let mut rest = args;
    while !rest.is_empty() {
        let (key, after) = rest
            .split_once('=')
            .with_context(|| format!("--rays `{spec}`: expected KEY=VALUE, got `{rest}`"))?;
        ensure!(
            !key.is_empty() && !key.contains(','),
            "--rays `{spec}`: expected KEY=VALUE, got `{rest}`"
        );
        // The value runs to the next `,KEY=` (a point's commas stay in it).
        let end = after
            .match_indices(',')
            .map(|(i, _)| i)
            .find(|&i| {
                let next = &after[i + 1..];
                next.split_once('=')
                    .is_some_and(|(k, _)| !k.is_empty() && !k.contains(','))
            })
            .unwrap_or(after.len());
        out.push((key, &after[..end]));
        rest = after.get(end + 1..).unwrap_or("");
    }
    Ok(out)
}

/// Parses `X,Y,Z`, three finite numbers.
fn point(spec: &str, value: &str) -> Result<DVec3> {
    let c: Vec<f64> = value
        .split(',')
        .map(|x| x.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .filter(|c: &Vec<f64>| c.len() == 3)
        .with_context(|| {
            format!("--rays `{spec}`: light=`{value}` is not three finite numbers X,Y,Z")
        })?;
    Ok(DVec3::new(c[0], c[1], c[2]))
}

/// The order rays are traced in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RayOrder {
    /// Pixel order (row-major), a hit's samples together.
    #[default]
    Coherent,
    /// A fixed permutation of all the rays across invocations.
    Shuffled,
}

impl RayOrder {
    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            RayOrder::Coherent => "coherent",
            RayOrder::Shuffled => "shuffled",
        }
    }
}

impl std::str::FromStr for RayOrder {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<RayOrder> {
        match s {
            "coherent" => Ok(RayOrder::Coherent),
            "shuffled" => Ok(RayOrder::Shuffled),
            _ => bail!("unknown ray order `{s}`: expected coherent or shuffled"),
        }
    }
}

/// One ray as the kernel reads it: origin, direction (in the kernel's frame) and `tmax`, in f32.
pub type RayWords = [f32; RAY_WORDS as usize];

/// A set of rays to trace, in the order they were generated (pixel order).
#[derive(Clone, Debug, PartialEq)]
pub struct RaySet {
    /// The kind, its defaults resolved.
    pub kind: RayKind,
    /// The order they are traced in.
    pub order: RayOrder,
    /// Each ray's words, in pixel order.
    pub rays: Vec<RayWords>,
    /// The pixel each ray belongs to (row-major index).
    pub pixel: Vec<u32>,
    /// The kernel's frame: world coordinates minus this point (the eye when rebased, else 0).
    pub frame_origin: DVec3,
    /// Primary hits for which no ray was made (a shadow ray to a light behind the surface).
    pub skipped: usize,
    /// Each ray's cosine with its surface's normal (1 for primary rays): a shadow ray's Lambert factor.
    pub cosine: Vec<f64>,
    /// Per invocation, the ray it traces (the identity for `coherent`).
    pub permutation: Vec<u32>,
}

impl RaySet {
    /// The rays of `kind` (resolved) from the primary hits `ids` and `depth` of `camera` at `width` x
    /// `height` over `scene`, in the kernel frame relative to `frame_origin`, traced in `order`.
    #[allow(clippy::too_many_arguments)]
    pub fn secondary(
        kind: RayKind,
        order: RayOrder,
        scene: &Scene,
        camera: &Camera,
        width: u32,
        height: u32,
        ids: &[u32],
        depth: &[f64],
        frame_origin: DVec3,
    ) -> Result<RaySet> {
        let n = width as usize * height as usize;
        ensure!(
            ids.len() == n && depth.len() == n,
            "the primary frame has {} ids and {} depths for a {width}x{height} image",
            ids.len(),
            depth.len()
        );
        let basis = camera.basis();
        let mut set = RaySet {
            kind,
            order,
            rays: Vec::new(),
            pixel: Vec::new(),
            frame_origin,
            skipped: 0,
            cosine: Vec::new(),
            permutation: Vec::new(),
        };
        for (px, (&id, &t)) in ids.iter().zip(depth).enumerate() {
            if id == MISS || !t.is_finite() {
                continue;
            }
            let (x, y) = (px as u32 % width, px as u32 / width);
            let ray = camera.ray_with(&basis, x, y, width, height);
            let Some(surface) = Surface::at(scene, id, &ray, t) else {
                continue;
            };
            let origin = surface.origin(frame_origin);
            for s in 0..kind.per_hit() {
                let index = px as u64 * u64::from(kind.per_hit()) + u64::from(s);
                let (dir, tmax) = match kind {
                    RayKind::Ao { radius, .. } => (
                        cosine_direction(surface.normal, index),
                        radius.expect("resolved"),
                    ),
                    RayKind::Diffuse => (cosine_direction(surface.normal, index), f64::INFINITY),
                    RayKind::Shadow { light } => {
                        let to = light.expect("resolved") - surface.point;
                        let dist = to.length();
                        let dir = to / dist;
                        if !(dist > 0.0 && dir.dot(surface.normal) > 0.0) {
                            set.skipped += 1;
                            continue;
                        }
                        (dir, dist)
                    }
                    RayKind::Primary => unreachable!("primary rays are not made from hits"),
                };
                let d = dir.to_array().map(|c| c as f32);
                set.rays.push([
                    origin[0],
                    origin[1],
                    origin[2],
                    d[0],
                    d[1],
                    d[2],
                    tmax as f32,
                ]);
                set.pixel.push(px as u32);
                set.cosine.push(dir.dot(surface.normal));
            }
        }
        set.permutation = permutation(set.rays.len(), order);
        Ok(set)
    }

    /// The rays of `kind` (resolved) for a primary frame (`ids` and `depth` of `camera` at `width` x
    /// `height`): made from its hits for a secondary kind, the camera's own rays for `primary`.
    #[allow(clippy::too_many_arguments)]
    pub fn for_frame(
        kind: RayKind,
        order: RayOrder,
        scene: &Scene,
        camera: &Camera,
        width: u32,
        height: u32,
        ids: &[u32],
        depth: &[f64],
        frame_origin: DVec3,
    ) -> Result<RaySet> {
        if kind.is_secondary() {
            RaySet::secondary(
                kind,
                order,
                scene,
                camera,
                width,
                height,
                ids,
                depth,
                frame_origin,
            )
        } else {
            Ok(RaySet::primary(order, camera, width, height, frame_origin))
        }
    }

    /// The camera's rays as a ray set (for primary rays in `shuffled` order): each rounded to f32 in the
    /// kernel's frame, `tmax` +inf.
    pub fn primary(
        order: RayOrder,
        camera: &Camera,
        width: u32,
        height: u32,
        frame_origin: DVec3,
    ) -> RaySet {
        let basis = camera.basis();
        let mut rays = Vec::with_capacity(width as usize * height as usize);
        for y in 0..height {
            for x in 0..width {
                let r = camera.ray_with(&basis, x, y, width, height);
                let o = (r.origin - frame_origin).to_array().map(|c| c as f32);
                let d = r.dir.to_array().map(|c| c as f32);
                rays.push([o[0], o[1], o[2], d[0], d[1], d[2], f32::INFINITY]);
            }
        }
        let n = rays.len();
        RaySet {
            kind: RayKind::Primary,
            order,
            rays,
            pixel: (0..n as u32).collect(),
            frame_origin,
            skipped: 0,
            cosine: vec![1.0; n],
            permutation: permutation(n, order),
        }
    }

    /// Rays in the set.
    pub fn len(&self) -> usize {
        self.rays.len()
    }

    /// Whether there are none (every pixel missed).
    pub fn is_empty(&self) -> bool {
        self.rays.is_empty()
    }

    /// A set of at most `max` rays for a chooser to run: whole warps of 32 invocations, evenly spaced in
    /// traced order, traced in that order (the set itself when it is small enough).
    pub fn warp_sample(&self, max: usize) -> RaySet {
        const WARP: usize = 32;
        let warps = self.len().div_ceil(WARP);
        let keep = (max / WARP).max(1);
        if warps <= keep {
            return self.clone();
        }
        let invocations: Vec<usize> = (0..keep)
            .map(|i| i * warps / keep)
            .flat_map(|w| w * WARP..((w + 1) * WARP).min(self.len()))
            .collect();
        let rays = invocations.iter().map(|&i| self.permutation[i] as usize);
        let rays: Vec<usize> = rays.collect();
        RaySet {
            kind: self.kind,
            order: self.order,
            rays: rays.iter().map(|&r| self.rays[r]).collect(),
            pixel: rays.iter().map(|&r| self.pixel[r]).collect(),
            frame_origin: self.frame_origin,
            skipped: 0,
            cosine: rays.iter().map(|&r| self.cosine[r]).collect(),
            permutation: (0..rays.len() as u32).collect(),
        }
    }

    /// The grid they are traced on: rows of `width` invocations, the last padded.
    pub fn grid(&self, width: u32) -> (u32, u32) {
        let w = width.max(1);
        let rows = self.len().div_ceil(w as usize).max(1);
        (w, rows as u32)
    }

    /// The kernel's `rays` input for the grid of [`RaySet::grid`]: ray `permutation[i]` at invocation
    /// `i`; padding invocations trace a ray with `tmax = -1`, which meets no triangle.
    pub fn buffer(&self, width: u32) -> BufferData {
        self.buffer_on(self.grid(width))
            .expect("the set's own grid holds every ray")
    }

    /// As [`RaySet::buffer`], on a given grid (a kernel kept on the device for at most `w * h` rays);
    /// an error when the set has more rays than the grid invocations.
    pub fn buffer_on(&self, (w, h): (u32, u32)) -> Result<BufferData> {
        let capacity = w as usize * h as usize;
        ensure!(
            self.len() <= capacity,
            "{} {} rays do not fit a grid of {w}x{h} invocations",
            self.len(),
            self.kind.name()
        );
        let mut words = Vec::with_capacity(capacity * RAY_WORDS as usize);
        for &r in &self.permutation {
            words.extend_from_slice(&self.rays[r as usize]);
        }
        let pad = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, -1.0];
        while words.len() < capacity * RAY_WORDS as usize {
            words.extend_from_slice(&pad);
        }
        Ok(BufferData::from_f32(&words))
    }

    /// Per-invocation outputs (`per_invocation[i]` for invocation `i`, padding included) back in ray order.
    pub fn unpermute<T: Copy>(&self, per_invocation: &[T]) -> Result<Vec<T>> {
        ensure!(
            per_invocation.len() >= self.len(),
            "{} outputs for {} rays",
            per_invocation.len(),
            self.len()
        );
        let mut out: Vec<Option<T>> = vec![None; self.len()];
        for (i, &r) in self.permutation.iter().enumerate() {
            out[r as usize] = Some(per_invocation[i]);
        }
        Ok(out
            .into_iter()
            .map(|v| v.expect("a permutation covers every ray"))
            .collect())
    }

    /// Ray `i` as the f64 reference traces it: its f32 words widened, the origin back in world
    /// coordinates; and its query.
    pub fn reference_ray(&self, i: usize) -> (Ray, reference::Query) {
        let w = self.rays[i].map(f64::from);
        let ray = Ray {
            origin: DVec3::new(w[0], w[1], w[2]) + self.frame_origin,
            dir: DVec3::new(w[3], w[4], w[5]),
        };
        let query = reference::Query {
            tmax: w[6],
            any: self.kind.query() == crate::kernel::Query::Any,
        };
        (ray, query)
    }

    /// The kernel's inputs for these rays: `base` (the scene's buffers for the kernel's configuration)
    /// with the camera parameters dropped and the `rays` input appended, on this set's grid.
    pub fn inputs(&self, base: Inputs, width: u32) -> Inputs {
        let mut buffers = base.buffers;
        buffers.push(self.buffer(width));
        Inputs {
            grid: self.grid(width),
            params: Vec::new(),
            buffers,
        }
    }
}

/// Per invocation, the ray it traces: the identity, or a Fisher-Yates shuffle from [`RAY_SEED`].
fn permutation(n: usize, order: RayOrder) -> Vec<u32> {
    let mut p: Vec<u32> = (0..n as u32).collect();
    if order == RayOrder::Shuffled {
        let mut rng = SplitMix64::new(RAY_SEED);
        for i in (1..n).rev() {
            p.swap(i, rng.below(i + 1));
        }
    }
    p
}

/// A primary hit as secondary rays start from it.
struct Surface {
    /// The hit point on the triangle's f64 plane, world coordinates.
    point: DVec3,
    /// The unit geometric normal, turned towards the camera ray's origin.
    normal: DVec3,
}

impl Surface {
    /// The hit of `ray` on triangle `id` at distance `t`; `None` for a degenerate triangle.
    fn at(scene: &Scene, id: u32, ray: &Ray, t: f64) -> Option<Surface> {
        let [a, b, c] = scene.triangle_f64(id).map(DVec3::from);
        let n = (b - a).cross(c - a).normalize_or_zero();
        if n == DVec3::ZERO {
            return None;
        }
        let n = if n.dot(ray.dir) > 0.0 { -n } else { n };
        let p = ray.origin + t * ray.dir;
        Some(Surface {
            point: p - n.dot(p - a) * n,
            normal: n,
        })
    }

    /// The offset origin in f32 in the frame relative to `frame_origin`.
    fn origin(&self, frame_origin: DVec3) -> [f32; 3] {
        let p = (self.point - frame_origin).to_array().map(|c| c as f32);
        offset_origin(p, self.normal.to_array().map(|c| c as f32))
    }
}

/// Wächter and Binder's offset of `p` along `n`: 256 ulps of each coordinate, or `2^-16 n` near 0.
pub fn offset_origin(p: [f32; 3], n: [f32; 3]) -> [f32; 3] {
    const NEAR_ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    std::array::from_fn(|k| {
        if p[k].abs() < NEAR_ORIGIN {
            p[k] + FLOAT_SCALE * n[k]
        } else {
            let ulps = (INT_SCALE * n[k]) as i32;
            let step = if p[k] < 0.0 { -ulps } else { ulps };
            f32::from_bits((p[k].to_bits() as i32).wrapping_add(step) as u32)
        }
    })
}

/// A cosine-weighted direction about the unit normal `n` for ray `index`, in f64.
fn cosine_direction(n: DVec3, index: u64) -> DVec3 {
    let mut rng = SplitMix64::new(RAY_SEED ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let (u1, u2) = (rng.unit_f64(), rng.unit_f64());
    let r = u1.sqrt();
    let phi = std::f64::consts::TAU * u2;
    let local = DVec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u1).max(0.0).sqrt());
    // Duff et al., "Building an Orthonormal Basis, Revisited" (JCGT 2017).
    let sign = 1.0f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    let t = DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let bt = DVec3::new(b, sign + n.y * n.y * a, -n.y);
    (local.x * t + local.y * bt + local.z * n).normalize()
}

/// The image a traced set makes at `width` x `height` (RGBA8, row-major), from the primary hits
/// `primary` and each ray's hit id `ids` (in ray order):
/// - `primary`: the headlight shade of [`reference::shade`] (the primary frame's own image is used instead);
/// - `ao`: the fraction of a hit's rays that escape;
/// - `diffuse`: one bounce under a white sky with albedo 1/2: 1/2 where the bounce escapes, `|n . d| / 4`
///   of the surface it meets otherwise;
/// - `shadow`: `0.15 + 0.85 cos` where the light is seen (`cos` its angle with the normal), 0.15 where it
///   is not or lies behind the surface.
///
/// Pixels without a primary hit are the background.
pub fn image(
    set: &RaySet,
    scene: &Scene,
    width: u32,
    height: u32,
    primary: &[u32],
    ids: &[u32],
) -> Vec<u8> {
    let n = width as usize * height as usize;
    let mut sum = vec![0.0f64; n];
    let mut count = vec![0u32; n];
    for (i, &id) in ids.iter().enumerate() {
        let px = set.pixel[i] as usize;
        let hit = id != MISS;
        sum[px] += match set.kind {
            RayKind::Ao { .. } => f64::from(u8::from(!hit)),
            RayKind::Diffuse if hit => {
                let dir = DVec3::from(std::array::from_fn::<f64, 3, _>(|k| {
                    f64::from(set.rays[i][3 + k])
                }));
                0.25 * reference::shade(scene, id, dir.normalize_or_zero())
            }
            RayKind::Diffuse => 0.5,
            RayKind::Shadow { .. } if hit => 0.0,
            RayKind::Shadow { .. } => 0.85 * set.cosine[i].clamp(0.0, 1.0),
            RayKind::Primary if hit => {
                let dir = DVec3::from(std::array::from_fn::<f64, 3, _>(|k| {
                    f64::from(set.rays[i][3 + k])
                }));
                reference::shade(scene, id, dir.normalize_or_zero())
            }
            RayKind::Primary => 0.0,
        };
        count[px] += 1;
    }
    let mut rgba = Vec::with_capacity(4 * n);
    for px in 0..n {
        let hit = primary[px] != MISS;
        let value = match set.kind {
            RayKind::Shadow { .. } => 0.15 + sum[px],
            RayKind::Primary => sum[px],
            _ => sum[px] / f64::from(count[px].max(1)),
        };
        rgba.extend(reference::pixel_colour(hit, value));
    }
    rgba
}

/// The frame a traced set makes at `width` x `height`: its [`image`] and each pixel's overflow, from the
/// primary frame's hits and overflow (`primary`) and the set's per ray, in ray order (`traced`). A primary
/// set's own walk replaces the camera frame's; a secondary ray's overflow marks its pixel as well. Pixels that
/// overflowed are painted [`OVERFLOW_RGBA`](crate::kernel::OVERFLOW_RGBA).
pub fn frame_image(
    set: &RaySet,
    scene: &Scene,
    (width, height): (u32, u32),
    primary: (&[u32], &[bool]),
    traced: (&[u32], &[bool]),
) -> (Vec<u8>, Vec<bool>) {
    let n = width as usize * height as usize;
    let (hits, mut overflow) = if set.kind.is_secondary() {
        (primary.0, primary.1.to_vec())
    } else {
        (traced.0, vec![false; n])
    };
    let mut rgba = image(set, scene, width, height, hits, traced.0);
    for (i, &o) in traced.1.iter().enumerate() {
        overflow[set.pixel[i] as usize] |= o;
    }
    for (px, &o) in rgba.chunks_exact_mut(4).zip(&overflow) {
        if o {
            px.copy_from_slice(&crate::kernel::OVERFLOW_RGBA.to_le_bytes());
        }
    }
    (rgba, overflow)
}
