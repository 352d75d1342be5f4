//! The host side of the kernel: its configuration (the specialisation to a scene), the camera
//! parameters, the input buffers and the decoding of the outputs.

use anyhow::{bail, ensure, Result};
use lalo_backends::inputs::{BufferData, Inputs};
use lalo_ir::{Literal, Scalar};

use crate::bvh::{Bvh, NODE_WORDS};
use crate::camera::{Camera, Projection};
use crate::scene::{Aabb, Scene};
use crate::wide::WideBvh;
use glam::DVec3;

/// The names of the camera parameters, in declaration order.
pub const CAMERA_PARAMS: [&str; 13] = [
    "eye_x",
    "eye_y",
    "eye_z",
    "forward_x",
    "forward_y",
    "forward_z",
    "right_x",
    "right_y",
    "right_z",
    "up_x",
    "up_y",
    "up_z",
    "ortho",
];

/// Packs RGBA8 bytes into the kernel's `rgba` word (R in the low byte).
pub const fn pack_rgba(c: [u8; 4]) -> u32 {
    u32::from_le_bytes(c)
}

/// How the kernel walks the BVH.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Traversal {
    /// A stack of `N` node indices; a push onto a full stack is lost and marks the pixel.
    #[default]
    Stack,
    /// A ring of `N` entries (the oldest dropped when full) and a restart trail: exact for every `N >= 1`.
    ShortStack,
    /// A threaded BVH (each node's escape index) walked in a fixed order with no local array.
    Stackless,
}

impl Traversal {
    /// Every traversal, in the order of tables and sweeps.
    pub const ALL: [Traversal; 3] = [
        Traversal::Stack,
        Traversal::ShortStack,
        Traversal::Stackless,
    ];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Traversal::Stack => "stack",
            Traversal::ShortStack => "short-stack",
            Traversal::Stackless => "stackless",
        }
    }

    /// Whether the kernel holds a `vec<u32, N>` (every traversal but `stackless`).
    pub fn has_stack(self) -> bool {
        self != Traversal::Stackless
    }
}

impl std::fmt::Display for Traversal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Traversal {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Traversal> {
        match Traversal::ALL.into_iter().find(|t| t.name() == s) {
            Some(t) => Ok(t),
            None => bail!("unknown traversal `{s}`: expected stack, short-stack or stackless"),
        }
    }
}

/// Where the kernel's rays come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RaySource {
    /// One camera ray per pixel from the camera parameters.
    #[default]
    Camera,
    /// One ray per invocation from the `rays` input: [`RAY_WORDS`] f32 each (origin, direction, `tmax`),
    /// invocation `(x, y)` reading ray `y * width + x`.
    Buffer,
}

/// What the walk looks for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Query {
    /// The least `(t, scene triangle id)` with `t` in `[0, tmax]`.
    #[default]
    Closest,
    /// Whether any triangle is hit in `[0, tmax]`: the walk stops after the first leaf with a hit, and
    /// the id it reports is that leaf's closest (not the ray's).
    Any,
}

/// What a stack entry holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum StackElement {
    /// The node's index (one `vec<u32, N>`).
    #[default]
    Index,
    /// The node's record, pushed whole as acc-bvh's stack held it: its box (6 words of f32 bits) and its
    /// words 6 and 7 (children, or first triangle and count with the leaf flag), one `vec<u32, N>` each, so a
    /// popped node is tested and visited without reading memory.
    Node,
}

impl StackElement {
    /// Both, in the order of tables and sweeps.
    pub const ALL: [StackElement; 2] = [StackElement::Index, StackElement::Node];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            StackElement::Index => "index",
            StackElement::Node => "node",
        }
    }

    /// The `u32` words one entry takes (the vectors of the stack).
    pub fn words(self) -> u32 {
        match self {
            StackElement::Index => 1,
            StackElement::Node => NODE_WORDS as u32,
        }
    }
}

impl std::fmt::Display for StackElement {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for StackElement {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<StackElement> {
        match StackElement::ALL.into_iter().find(|e| e.name() == s) {
            Some(e) => Ok(e),
            None => bail!("unknown stack element `{s}`: expected index or node"),
        }
    }
}

/// f32 words per ray of the `rays` input: origin x, y, z, direction x, y, z, `tmax`.
pub const RAY_WORDS: u32 = 7;

/// How to build the kernel: the traversal, the stack length and the robustness measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelConfig {
    /// How the BVH is walked.
    pub traversal: Traversal,
    /// Stack entries (`N` of `vec<u32, N>`); 0 is allowed for a BVH that is a single leaf, and for a short
    /// stack at least 1 is needed; unused by `stackless`.
    pub stack: u32,
    /// Replace tiny direction components before inverting (no inf/NaN in the slab test).
    pub robust_inverse: bool,
    /// Pad each box's far distance by `1 + 2 gamma(3)` (Ize 2013).
    pub ize_padding: bool,
    /// Use the watertight ray/triangle test instead of Möller-Trumbore.
    pub watertight: bool,
    /// The host rebases vertices and boxes at the eye in f64 ([`view_inputs`]); the kernel's code is the
    /// same either way.
    pub rebase: bool,
    /// Exact signs of the watertight test's edge functions (error-free products where one rounds to 0).
    pub exact_edges: bool,
    /// The hit distance and edge functions from each triangle's plane and edge moments (input `planes`)
    /// instead of the barycentric sum and the sheared vertices.
    pub plane_distance: bool,
    /// The backend promises a fused `fma` (the interpreter): exact edges use Kahan's fma form, else
    /// Dekker's two-product.
    pub fused_fma: bool,
    /// Camera rays or the `rays` input.
    pub rays: RaySource,
    /// Closest hit or any hit.
    pub query: Query,
    /// What the stack holds (`stack` traversal; the others hold indices).
    pub stack_element: StackElement,
    /// Children per BVH node: 2 (the binary BVH) or 4 ([`crate::wide`], `stack` traversal with index
    /// entries: an entry is a child and its entry distance).
    pub bvh_width: u32,
    /// Compile in the per-ray counters (nodes visited, triangles tested, restarts) and their outputs: the
    /// instrumented kernel. The timed kernel leaves them out.
    pub counters: bool,
}

impl KernelConfig {
    /// A robust configuration with a stack of `stack` entries.
    pub fn new(stack: u32) -> KernelConfig {
        KernelConfig {
            traversal: Traversal::Stack,
            stack,
            robust_inverse: true,
            ize_padding: true,
            watertight: true,
            rebase: false,
            exact_edges: false,
            plane_distance: false,
            fused_fma: false,
            rays: RaySource::Camera,
            query: Query::Closest,
            stack_element: StackElement::Index,
            bvh_width: 2,
            counters: false,
        }
    }

    /// The `u32` words one stack entry takes (the vectors of the stack): a node index, a whole record, or a
    /// wide walk's child and entry distance.
    pub fn stack_words(&self) -> u32 {
        match (self.bvh_width, self.stack_element) {
            (4, _) => 3,
            (_, e) => e.words(),
        }
    }

    /// A robust configuration whose stack is the exact bound of `bvh` ("--stack auto").
    pub fn for_bvh(bvh: &Bvh) -> KernelConfig {
        KernelConfig::new(bvh.stack_bound())
    }
}

/// The kernel's three input buffers for one BVH.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneBuffers {
    /// [`Bvh::node_words`].
    pub nodes: Vec<u32>,
    /// [`Bvh::triangle_words`].
    pub triangles: Vec<f32>,
    /// [`Bvh::triangle_ids`].
    pub triangle_ids: Vec<u32>,
}

impl SceneBuffers {
    /// Packs `bvh`.
    pub fn new(bvh: &Bvh) -> SceneBuffers {
        SceneBuffers {
            nodes: bvh.node_words(),
            triangles: bvh.triangle_words(),
            triangle_ids: bvh.triangle_ids.clone(),
        }
    }

    /// The buffers in the kernel's input order.
    pub fn into_buffers(self) -> Vec<BufferData> {
        vec![
            BufferData::from_u32(&self.nodes),
            BufferData::from_f32(&self.triangles),
            BufferData::from_u32(&self.triangle_ids),
        ]
    }
}

/// The camera parameters for a `width` x `height` image, in [`CAMERA_PARAMS`] order.
pub fn camera_params(camera: &Camera, width: u32, height: u32) -> Vec<Literal> {
    camera_params_at(camera, width, height, DVec3::ZERO)
}

/// As [`camera_params`], with the eye given relative to `origin` (subtracted in f64).
pub fn camera_params_at(camera: &Camera, _width: u32, height: u32, origin: DVec3) -> Vec<Literal> {
    let basis = camera.basis();
    let (right, up) = camera.half_steps(&basis, height);
    let ortho = u32::from(matches!(camera.projection, Projection::Orthographic { .. }));
    let mut out = Vec::with_capacity(CAMERA_PARAMS.len());
    for v in [camera.eye - origin, basis.forward, right, up] {
        out.extend(v.to_array().map(|c| Literal::f32(c as f32)));
    }
    out.push(Literal::U32(ortho));
    out
}

/// Everything the kernel reads to render `bvh` through `camera` at `width` x `height`.
pub fn scene_inputs(bvh: &Bvh, camera: &Camera, width: u32, height: u32) -> Result<Inputs> {
    ensure!(
        width > 0 && height > 0,
        "the image size must be positive, got {width}x{height}"
    );
    ensure!(!bvh.nodes.is_empty(), "the BVH has no nodes");
    Ok(Inputs {
        grid: (width, height),
        params: camera_params(camera, width, height),
        buffers: SceneBuffers::new(bvh).into_buffers(),
    })
}

/// [`scene_inputs`] for the kernel of `traversal`: the stackless kernel also reads
/// [`Bvh::escapes`].
pub fn traversal_inputs(
    traversal: Traversal,
    bvh: &Bvh,
    camera: &Camera,
    width: u32,
    height: u32,
) -> Result<Inputs> {
    let mut inputs = scene_inputs(bvh, camera, width, height)?;
    if traversal == Traversal::Stackless {
        inputs.buffers.push(BufferData::from_u32(&bvh.escapes));
    }
    Ok(inputs)
}

/// Everything the kernel built for `cfg` reads to render `bvh` (built over `scene`) through `camera`: with
/// `cfg.rebase` the vertices and boxes relative to the eye, with `cfg.plane_distance` the planes, with the
/// stackless walk the escapes.
///
/// Rebase: each vertex is `p - eye` computed in f64 and rounded to the nearest f32, and every box is the
/// union of its triangles' rounded vertices, built bottom-up, so it contains what the kernel tests exactly.
/// Planes ([`PLANE_WORDS`] per triangle slot): the unit normal of the f64 triangle rounded to f32, the
/// offset in f64 with that rounded normal at the f64 plane's point nearest the eye, and the moments
/// `(p - origin) x (q - origin)` of its edges in f64, each rounded to f32; `origin` is the eye when rebased
/// (else 0). Rounding the normal turns the plane about the point its offset is taken at, by up to `u`
/// radians: taken at the eye's foot, the f32 plane is off by `u |p - foot| <= 2 u t` at a hit point `p` at
/// distance `t`, where taken at a vertex it was off by `u` times that vertex's distance (1e5 away, more
/// than the whole view's depth). The planes therefore depend on the eye, rebased or not.
pub fn view_inputs(
    cfg: &KernelConfig,
    bvh: &Bvh,
    scene: &Scene,
    camera: &Camera,
    width: u32,
    height: u32,
) -> Result<Inputs> {
    ensure!(
        bvh.triangle_ids.len() == scene.triangles.len(),
        "the BVH was built over {} triangles, the scene has {}",
        bvh.triangle_ids.len(),
        scene.triangles.len()
    );
    let mut inputs = traversal_inputs(cfg.traversal, bvh, camera, width, height)?;
    let origin = if cfg.rebase { camera.eye } else { DVec3::ZERO };
    if cfg.rebase {
        let (nodes, triangles) = rebased(bvh, scene, origin);
        inputs.buffers[0] = BufferData::from_u32(&nodes);
        inputs.buffers[1] = BufferData::from_f32(&triangles);
        inputs.params = camera_params_at(camera, width, height, origin);
    }
    if cfg.plane_distance && cfg.watertight {
        inputs.buffers.push(BufferData::from_f32(&planes(
            bvh, scene, origin, camera.eye,
        )));
    }
    if cfg.bvh_width == 4 {
        // The wide nodes' slots copy the (possibly rebased) binary words.
        let binary = inputs.buffers[0].words.clone();
        let wide = WideBvh::collapse(bvh);
        inputs.buffers[0] = BufferData::from_u32(&wide.node_words(bvh, &binary));
    }
    Ok(inputs)
}

/// f32 words per triangle slot in the `planes` input: normal x, y, z, offset, and the moments of the edges
/// `b c`, `c a` and `a b` (x, y, z each).
pub const PLANE_WORDS: usize = 13;

/// The node and triangle words of `bvh` with everything relative to `origin` (see [`view_inputs`]).
fn rebased(bvh: &Bvh, scene: &Scene, origin: DVec3) -> (Vec<u32>, Vec<f32>) {
    let mut tris = Vec::with_capacity(9 * bvh.triangle_ids.len());
    for &id in &bvh.triangle_ids {
        for p in scene.triangle_f64(id) {
            tris.extend((DVec3::from(p) - origin).to_array().map(|c| c as f32));
        }
    }
    // Post-order over the tree: a node's box is the union of its children's, a leaf's of its vertices.
    let mut boxes = vec![Aabb::EMPTY; bvh.nodes.len()];
    let mut todo = vec![(0usize, false)];
    while let Some((i, done)) = todo.pop() {
        let n = &bvh.nodes[i];
        if let Some(range) = n.leaf_range() {
            let mut b = Aabb::EMPTY;
            for v in tris[9 * range.start..9 * range.end].chunks_exact(3) {
                b = b.with_point([v[0], v[1], v[2]]);
            }
            boxes[i] = b;
        } else if let Some([l, r]) = n.children() {
            if done {
                boxes[i] = boxes[l as usize].union(&boxes[r as usize]);
            } else {
                todo.extend([(i, true), (l as usize, false), (r as usize, false)]);
            }
        }
    }
    let mut words = bvh.node_words();
    let stride = words.len() / bvh.nodes.len().max(1);
    debug_assert!(stride >= NODE_WORDS);
    for (i, b) in boxes.iter().enumerate() {
        for k in 0..3 {
            words[stride * i + k] = b.min[k].to_bits();
            words[stride * i + 3 + k] = b.max[k].to_bits();
        }
    }
    (words, tris)
}

/// The `planes` input for a view from `eye` (see [`view_inputs`]).
fn planes(bvh: &Bvh, scene: &Scene, origin: DVec3, eye: DVec3) -> Vec<f32> {
    let mut out = Vec::with_capacity(PLANE_WORDS * bvh.triangle_ids.len());
    for &id in &bvh.triangle_ids {
        let [a, b, c] = scene.triangle_f64(id).map(DVec3::from);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let nf = n.to_array().map(|c| c as f32);
        let n32 = DVec3::from(nf.map(f64::from));
        // The f64 plane's signed distance from the eye, from the vertex nearest it (the shortest lever
        // for the f64 normal's own rounding); its point nearest the eye is `eye + dist n`, and the
        // offset there is `n32 . (eye - origin) + dist (n32 . n)`, whose first term is exactly 0 when
        // rebased (`eye + dist n - eye` would round at the eye's magnitude instead).
        let near = [b, c].into_iter().fold(a, |best, p| {
            if p.distance_squared(eye) < best.distance_squared(eye) {
                p
            } else {
                best
            }
        });
        let dist = n.dot(near - eye);
        let offset = n32.dot(eye - origin) + dist * n32.dot(n);
        out.extend(nf);
        out.push(offset as f32);
        // `p x q` is exactly `-(q x p)` in f64 (each component is `fl(fl(x y) - fl(z w))`), so the two
        // triangles on an edge read moments of opposite sign, bit for bit.
        let [a, b, c] = [a, b, c].map(|p| p - origin);
        for (p, q) in [(b, c), (c, a), (a, b)] {
            out.extend(p.cross(q).to_array().map(|c| c as f32));
        }
    }
    out
}

/// The kernel's outputs, per pixel in row-major order (top row first).
#[derive(Clone, Debug, PartialEq)]
pub struct KernelFrame {
    /// Scene triangle id, [`MISS`](crate::reference::MISS) for none.
    pub ids: Vec<u32>,
    /// Hit distance, +inf for a miss.
    pub t: Vec<f32>,
    /// RGBA8, 4 bytes per pixel.
    pub rgba: Vec<u8>,
    /// Whether the pixel's traversal overflowed the stack.
    pub overflow: Vec<bool>,
    /// Number of pixels that overflowed.
    pub overflow_pixels: usize,
    /// The instrumented kernel's counters; `None` for the timed kernel.
    pub counters: Option<PixelCounters>,
}

/// The per-pixel (or per-ray) counters of an instrumented kernel.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PixelCounters {
    /// BVH nodes the traversal visited.
    pub visits: Vec<u32>,
    /// Triangles it tested.
    pub triangles: Vec<u32>,
    /// Times it restarted from the root.
    pub restarts: Vec<u32>,
}

impl PixelCounters {
    /// The counters in `order` (an index into these per entry, e.g. a ray set's permutation).
    pub fn gather(&self, order: impl Fn(&[u32]) -> Result<Vec<u32>>) -> Result<PixelCounters> {
        Ok(PixelCounters {
            visits: order(&self.visits)?,
            triangles: order(&self.triangles)?,
            restarts: order(&self.restarts)?,
        })
    }
}

impl KernelFrame {
    /// Hit distances in f64, for [`crate::metrics::Pixels`].
    pub fn depth(&self) -> Vec<f64> {
        self.t.iter().map(|&t| f64::from(t)).collect()
    }
}

/// Reads the kernel's output buffers into a frame: `id`, `t`, `rgba`, `overflow`, and the instrumented
/// kernel's `visits`, `triangle_tests`, `restarts`.
pub fn decode(outputs: &[BufferData]) -> Result<KernelFrame> {
    let (id, t, rgba, overflow, counters) = match outputs {
        [id, t, rgba, overflow] => (id, t, rgba, overflow, None),
        [id, t, rgba, overflow, visits, triangles, restarts] => {
            (id, t, rgba, overflow, Some([visits, triangles, restarts]))
        }
        _ => bail!(
            "the raytrace kernel has 4 outputs (id, t, rgba, overflow), or 7 with the counters ({}), got {} \
             buffers",
            super::COUNTER_NAMES.join(", "),
            outputs.len()
        ),
    };
    let n = id.len();
    let counted = counters.iter().flat_map(|c| {
        super::COUNTER_NAMES
            .iter()
            .zip(c)
            .map(|(name, buf)| (*name, *buf, Scalar::U32))
    });
    for (name, buf, elem) in [
        ("id", id, Scalar::U32),
        ("t", t, Scalar::F32),
        ("rgba", rgba, Scalar::U32),
        ("overflow", overflow, Scalar::U32),
    ]
    .into_iter()
    .chain(counted)
    {
        ensure!(
            buf.elem == elem,
            "output `{name}` holds {} elements, expected {elem}",
            buf.elem
        );
        ensure!(
            buf.len() == n,
            "output `{name}` has {} elements, `id` has {n}",
            buf.len()
        );
    }
    let overflow: Vec<bool> = overflow.words.iter().map(|&w| w != 0).collect();
    Ok(KernelFrame {
        ids: id.words.clone(),
        t: t.to_f32(),
        rgba: rgba.to_le_bytes(),
        overflow_pixels: overflow.iter().filter(|&&o| o).count(),
        overflow,
        counters: counters.map(|[visits, triangles, restarts]| PixelCounters {
            visits: visits.words.clone(),
            triangles: triangles.words.clone(),
            restarts: restarts.words.clone(),
        }),
    })
}
