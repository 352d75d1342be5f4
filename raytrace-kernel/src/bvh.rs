//! BVH builders (`median`, binned `sah`, and `obvhs`'s PLOC tree in lalo's layout), the flat GPU layout, statistics, the validator and the exact
//! traversal-stack bound.
//!
//! # GPU layout
//!
//! Node buffer: [`NODE_WORDS`] = 8 `u32` words per node, node 0 the root:
//!
//! | word | internal node | leaf |
//! |---|---|---|
//! | 0..3 | bounds min x, y, z (f32 bits) | the same |
//! | 3..6 | bounds max x, y, z (f32 bits) | the same |
//! | 6 | left child index | first triangle (index into the triangle buffer) |
//! | 7 | right child index (bit 31 clear) | `LEAF_FLAG \| count` |
//!
//! The builders put the two children of a node next to each other (right = left + 1), but a reader must
//! use both words. Triangle buffer: [`TRIANGLE_WORDS`] = 9 `f32` per triangle (vertices a, b, c in the
//! scene's winding), in leaf order; the id buffer maps each slot back to the scene's triangle id.
//!
//! Threading: [`Bvh::escapes`] holds, per node, its *escape*: the node a depth-first walk that visits the
//! left child first reaches next once it is done with (or skips) this node's subtree, [`NO_ESCAPE`] for
//! the root. A left child escapes to its sibling, a right child to its parent's escape. With it a walk
//! needs no stack: enter a node whose box is hit (a leaf's triangles, an internal node's left child), else
//! go to its escape.

use anyhow::{bail, ensure, Result};
use std::time::Instant;

use crate::scene::{Aabb, Scene};

mod ploc;

/// Words per node in [`Bvh::node_words`].
pub const NODE_WORDS: usize = 8;
/// f32 words per triangle in [`Bvh::triangle_words`].
pub const TRIANGLE_WORDS: usize = 9;
/// Bit 31 of a node's word 7: set for a leaf.
pub const LEAF_FLAG: u32 = 1 << 31;
/// The escape of the root: the walk is done.
pub const NO_ESCAPE: u32 = u32::MAX;

/// One BVH node: bounds, and either two children or a triangle range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// The node's bounds (the union of its triangles' bounds).
    pub bounds: Aabb,
    /// Left child index, or the leaf's first triangle.
    pub a: u32,
    /// Right child index, or `LEAF_FLAG | count` for a leaf.
    pub b: u32,
}

impl Node {
    /// Whether this node is a leaf.
    pub fn is_leaf(&self) -> bool {
        self.b & LEAF_FLAG != 0
    }

    /// The children of an internal node.
    pub fn children(&self) -> Option<[u32; 2]> {
        (!self.is_leaf()).then_some([self.a, self.b])
    }

    /// The triangle-buffer range of a leaf.
    pub fn leaf_range(&self) -> Option<std::ops::Range<usize>> {
        self.is_leaf().then(|| {
            let first = self.a as usize;
            first..first + (self.b & !LEAF_FLAG) as usize
        })
    }
}

/// Parameters of the binned SAH builder (Wald 2007).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SahParams {
    /// Bins per axis (2..=64; 8-16 is usual).
    pub bins: u32,
    /// Cost of traversing one internal node.
    pub traversal_cost: f64,
    /// Cost of intersecting one triangle.
    pub intersection_cost: f64,
    /// Nodes with at most this many triangles always become leaves.
    pub min_leaf: u32,
    /// Nodes with more triangles than this are always split.
    pub max_leaf: u32,
}

impl Default for SahParams {
    fn default() -> Self {
        SahParams {
            bins: 12,
            traversal_cost: 1.0,
            intersection_cost: 1.0,
            min_leaf: 1,
            max_leaf: 29,
        }
    }
}

/// Which builder to run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Builder {
    /// Split the longest centroid axis at the median until a node holds fewer than `leaf_size` triangles.
    Median {
        /// A node becomes a leaf when it holds fewer than this many triangles (the study used 30).
        leaf_size: u32,
    },
    /// Binned surface-area heuristic.
    Sah(SahParams),
    /// The `obvhs` crate's PLOC BVH2 (`medium_build`), the tree its `obvhs-bvh2` peer traverses, in
    /// lalo's layout with boxes that contain the f64 triangles.
    Obvhs,
}

impl Builder {
    /// The builder's name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            Builder::Median { .. } => "median",
            Builder::Sah(_) => "sah",
            Builder::Obvhs => "obvhs",
        }
    }
}

/// Statistics of a built BVH.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhStats {
    /// Number of nodes.
    pub nodes: usize,
    /// Number of leaves.
    pub leaves: usize,
    /// Nodes on the longest root-to-leaf path (a lone root leaf has depth 1).
    pub depth: u32,
    /// Fewest triangles in a leaf.
    pub leaf_min: usize,
    /// Mean triangles per leaf.
    pub leaf_mean: f64,
    /// Most triangles in a leaf.
    pub leaf_max: usize,
    /// SAH cost of the tree with [`SahParams::default`]'s costs, relative to the root's area.
    pub sah_cost: f64,
    /// Wall time of the build in milliseconds.
    pub build_ms: f64,
}

impl std::fmt::Display for BvhStats {
    /// `N nodes, L leaves, depth D, a..b triangles per leaf (mean m), SAH cost c` (the build time apart).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} nodes, {} leaves, depth {}, {}..{} triangles per leaf (mean {:.1}), SAH cost {:.1}",
            self.nodes,
            self.leaves,
            self.depth,
            self.leaf_min,
            self.leaf_max,
            self.leaf_mean,
            self.sah_cost
        )
    }
}

/// A built BVH in the flat layout described in the module documentation.
#[derive(Clone, Debug)]
pub struct Bvh {
    /// Nodes, root first.
    pub nodes: Vec<Node>,
    /// Triangle vertices in leaf order: a, b, c as x, y, z.
    pub triangles: Vec<[f32; 9]>,
    /// The scene's triangle id of each slot of `triangles`.
    pub triangle_ids: Vec<u32>,
    /// Each node's escape (see the module documentation), made by [`thread`] at build time.
    pub escapes: Vec<u32>,
    /// The builder that made it.
    pub builder: Builder,
    /// Build statistics.
    pub stats: BvhStats,
}

/// Per-triangle data the builders work on.
struct Prims {
    bounds: Vec<Aabb>,
    centroids: Vec<[f32; 3]>,
}

struct Task {
    node: usize,
    start: usize,
    end: usize,
}

/// Builds a BVH over `scene` with `builder`.
pub fn build(scene: &Scene, builder: &Builder) -> Result<Bvh> {
    let started = Instant::now();
    match builder {
        Builder::Median { leaf_size } => {
            ensure!(
                *leaf_size >= 2,
                "the median builder needs a leaf size of at least 2, got {leaf_size}"
            );
        }
        Builder::Sah(p) => {
            ensure!(
                (2..=64).contains(&p.bins),
                "SAH bins must be 2..=64, got {}",
                p.bins
            );
            ensure!(
                p.traversal_cost.is_finite() && p.traversal_cost >= 0.0,
                "the SAH traversal cost must be finite and non-negative, got {}",
                p.traversal_cost
            );
            ensure!(
                p.intersection_cost.is_finite() && p.intersection_cost > 0.0,
                "the SAH intersection cost must be finite and positive, got {}",
                p.intersection_cost
            );
            ensure!(
                p.min_leaf >= 1 && p.max_leaf >= p.min_leaf,
                "SAH leaf sizes need 1 <= min_leaf <= max_leaf, got {}..={}",
                p.min_leaf,
                p.max_leaf
            );
        }
        Builder::Obvhs => {}
    }
    ensure!(
        !scene.triangles.is_empty(),
        "{}: no triangles to build a BVH over",
        scene.name
    );
    ensure!(
        scene.triangles.len() < LEAF_FLAG as usize,
        "{}: too many triangles for 31-bit indices",
        scene.name
    );
    if let Builder::Obvhs = builder {
        let (nodes, order) = ploc::build(scene)?;
        return Ok(assemble(scene, nodes, order, builder, started));
    }

    // Boxes that contain the f64 triangles (and so their f32 roundings) exactly.
    let bounds: Vec<Aabb> = (0..scene.triangles.len() as u32)
        .map(|i| scene.triangle_bounds(i))
        .collect();
    let prims = Prims {
        centroids: bounds.iter().map(Aabb::center).collect(),
        bounds,
    };
    let mut order: Vec<u32> = (0..scene.triangles.len() as u32).collect();
    let mut nodes = vec![Node {
        bounds: Aabb::EMPTY,
        a: 0,
        b: 0,
    }];
    let mut work = vec![Task {
        node: 0,
        start: 0,
        end: order.len(),
    }];
    while let Some(Task { node, start, end }) = work.pop() {
        let range = &mut order[start..end];
        let bounds = range
            .iter()
            .fold(Aabb::EMPTY, |b, &i| b.union(&prims.bounds[i as usize]));
        let split = match builder {
            Builder::Median { leaf_size } => median_split(range, &prims, *leaf_size),
            Builder::Sah(p) => sah_split(range, &prims, p, &bounds),
            Builder::Obvhs => None,
        };
        match split {
            None => {
                nodes[node] = Node {
                    bounds,
                    a: start as u32,
                    b: LEAF_FLAG | (end - start) as u32,
                };
            }
            Some(mid) => {
                let left = nodes.len();
                let placeholder = nodes[node];
                nodes.extend([placeholder, placeholder]);
                nodes[node] = Node {
                    bounds,
                    a: left as u32,
                    b: left as u32 + 1,
                };
                work.push(Task {
                    node: left + 1,
                    start: start + mid,
                    end,
                });
                work.push(Task {
                    node: left,
                    start,
                    end: start + mid,
                });
            }
        }
    }
    Ok(assemble(scene, nodes, order, builder, started))
}

/// The BVH of `nodes` over the scene's triangles in slot order `order`: vertices, threading, statistics.
fn assemble(
    scene: &Scene,
    nodes: Vec<Node>,
    order: Vec<u32>,
    builder: &Builder,
    started: Instant,
) -> Bvh {
    let triangles = order
        .iter()
        .map(|&id| {
            let [a, b, c] = scene.triangle(id);
            [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]]
        })
        .collect();
    let mut bvh = Bvh {
        escapes: thread(&nodes),
        nodes,
        triangles,
        triangle_ids: order,
        builder: *builder,
        stats: BvhStats {
            nodes: 0,
            leaves: 0,
            depth: 0,
            leaf_min: 0,
            leaf_mean: 0.0,
            leaf_max: 0,
            sah_cost: 0.0,
            build_ms: 0.0,
        },
    };
    bvh.stats = bvh.compute_stats(started.elapsed().as_secs_f64() * 1e3);
    bvh
}

/// The escape of every node of a tree rooted at node 0 (see the module documentation).
pub fn thread(nodes: &[Node]) -> Vec<u32> {
    let mut escapes = vec![NO_ESCAPE; nodes.len()];
    let mut work = vec![0u32];
    while let Some(i) = work.pop() {
        if let Some([l, r]) = nodes[i as usize].children() {
            escapes[l as usize] = r;
            escapes[r as usize] = escapes[i as usize];
            work.extend([l, r]);
        }
    }
    escapes
}

fn longest_axis(e: [f32; 3]) -> usize {
    if e[0] >= e[1] && e[0] >= e[2] {
        0
    } else if e[1] >= e[2] {
        1
    } else {
        2
    }
}

fn centroid_bounds(range: &[u32], prims: &Prims) -> Aabb {
    range.iter().fold(Aabb::EMPTY, |b, &i| {
        b.with_point(prims.centroids[i as usize])
    })
}

/// The median split: `None` for a leaf, else the size of the left part after reordering `range`.
fn median_split(range: &mut [u32], prims: &Prims, leaf_size: u32) -> Option<usize> {
    if range.len() < leaf_size as usize {
        return None;
    }
    let axis = longest_axis(centroid_bounds(range, prims).extent());
    let mid = range.len() / 2;
    // Ties broken by id, so the partition is a function of the scene alone.
    range.select_nth_unstable_by(mid, |&x, &y| {
        let (cx, cy) = (
            prims.centroids[x as usize][axis],
            prims.centroids[y as usize][axis],
        );
        cx.total_cmp(&cy).then(x.cmp(&y))
    });
    Some(mid)
}

/// The binned SAH split: `None` for a leaf, else the size of the left part after reordering `range`.
fn sah_split(range: &mut [u32], prims: &Prims, p: &SahParams, bounds: &Aabb) -> Option<usize> {
    let n = range.len();
    if n <= p.min_leaf as usize {
        return None;
    }
    let cb = centroid_bounds(range, prims);
    let bins = p.bins as usize;
    let bin_of = |c: f32, axis: usize| -> usize {
        let lo = f64::from(cb.min[axis]);
        let ext = f64::from(cb.max[axis]) - lo;
        let b = ((f64::from(c) - lo) * bins as f64 / ext) as usize;
        b.min(bins - 1)
    };
    // Costs scaled by the node's area (no division, so a zero-area node compares cleanly).
    let area = bounds.area();
    let leaf_cost = p.intersection_cost * n as f64 * area;
    let mut best: Option<(f64, usize, usize)> = None; // (cost, axis, bins on the left)
    for axis in 0..3 {
        if cb.max[axis] <= cb.min[axis] {
            continue;
        }
        let mut count = vec![0usize; bins];
        let mut bbox = vec![Aabb::EMPTY; bins];
        for &i in range.iter() {
            let b = bin_of(prims.centroids[i as usize][axis], axis);
            count[b] += 1;
            bbox[b] = bbox[b].union(&prims.bounds[i as usize]);
        }
        let mut right_area = vec![0.0; bins];
        let mut right_count = vec![0usize; bins];
        let (mut acc, mut accn) = (Aabb::EMPTY, 0);
        for b in (1..bins).rev() {
            acc = acc.union(&bbox[b]);
            accn += count[b];
            right_area[b] = acc.area();
            right_count[b] = accn;
        }
        let (mut acc, mut accn) = (Aabb::EMPTY, 0);
        for split in 1..bins {
            acc = acc.union(&bbox[split - 1]);
            accn += count[split - 1];
            let (nl, nr) = (accn, right_count[split]);
            if nl == 0 || nr == 0 {
                continue;
            }
            let cost = p.traversal_cost * area
                + p.intersection_cost * (acc.area() * nl as f64 + right_area[split] * nr as f64);
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, split));
            }
        }
    }
    let fits = n <= p.max_leaf as usize;
    match best {
        Some((cost, _, _)) if fits && cost >= leaf_cost => None,
        None if fits => None,
        Some((_, axis, split)) => {
            // Partition in place: bins below `split` to the left.
            let mut left = 0;
            for k in 0..n {
                if bin_of(prims.centroids[range[k] as usize][axis], axis) < split {
                    range.swap(left, k);
                    left += 1;
                }
            }
            Some(left)
        }
        // All centroids coincide and the node is too big for a leaf: split by count.
        None => Some(n / 2),
    }
}

impl Bvh {
    fn compute_stats(&self, build_ms: f64) -> BvhStats {
        let costs = SahParams::default();
        let root_area = self.nodes[0].bounds.area();
        let (mut leaves, mut leaf_min, mut leaf_max, mut depth) = (0, usize::MAX, 0, 0);
        let mut cost = 0.0;
        let mut stack = vec![(0u32, 1u32)];
        while let Some((i, d)) = stack.pop() {
            let node = &self.nodes[i as usize];
            let rel = if root_area > 0.0 {
                node.bounds.area() / root_area
            } else {
                1.0
            };
            match node.leaf_range() {
                Some(r) => {
                    leaves += 1;
                    leaf_min = leaf_min.min(r.len());
                    leaf_max = leaf_max.max(r.len());
                    depth = depth.max(d);
                    cost += costs.intersection_cost * r.len() as f64 * rel;
                }
                None => {
                    cost += costs.traversal_cost * rel;
                    stack.extend([(node.a, d + 1), (node.b, d + 1)]);
                }
            }
        }
        BvhStats {
            nodes: self.nodes.len(),
            leaves,
            depth,
            leaf_min,
            leaf_mean: self.triangle_ids.len() as f64 / leaves as f64,
            leaf_max,
            sah_cost: cost,
            build_ms,
        }
    }

    /// The exact maximum stack occupancy of the traversal "pop a node; at an internal node whose children
    /// are both hit, push the farther and continue with the nearer; at one hit child continue with it".
    ///
    /// Claim: every stack entry is the sibling of a distinct node on the path from the root to the current
    /// node, one per depth, the deepest on top. Pushing at node `v` adds the sibling of `v`'s chosen child;
    /// popping removes the deepest entry `s`, and the new path runs through `s`'s parent, which still has all
    /// the remaining entries' depths above it. So at a node of depth `d` (the root has depth 0) the stack
    /// holds at most `d` entries, and the maximum over all rays is at most the largest leaf depth, i.e. the
    /// number of internal nodes on the longest root-to-leaf path, `stats.depth - 1`. A ray that meets both
    /// children of every node on that path with the path's child nearer reaches it, so no smaller bound
    /// holds for every ray a BVH of this shape can meet. A kernel that starts by pushing the root pops it
    /// before any other push, so its bound is the same.
    pub fn stack_bound(&self) -> u32 {
        self.stats.depth.saturating_sub(1)
    }

    /// The node buffer: [`NODE_WORDS`] words per node (see the module documentation).
    pub fn node_words(&self) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.nodes.len() * NODE_WORDS);
        for n in &self.nodes {
            out.extend(n.bounds.min.map(f32::to_bits));
            out.extend(n.bounds.max.map(f32::to_bits));
            out.extend([n.a, n.b]);
        }
        out
    }

    /// The triangle buffer: [`TRIANGLE_WORDS`] f32 per triangle, in leaf order.
    pub fn triangle_words(&self) -> Vec<f32> {
        self.triangles.iter().flatten().copied().collect()
    }
}

/// Checks a BVH against its scene: every node reachable exactly once, child bounds inside parent bounds,
/// leaf bounds containing their triangles, each scene triangle in exactly one leaf with its vertices.
pub fn validate(bvh: &Bvh, scene: &Scene) -> Result<()> {
    let n_nodes = bvh.nodes.len();
    let n_tris = scene.triangles.len();
    ensure!(n_nodes > 0, "the BVH has no nodes");
    ensure!(
        bvh.triangles.len() == n_tris && bvh.triangle_ids.len() == n_tris,
        "the BVH holds {} triangles and {} ids, the scene {n_tris} triangles",
        bvh.triangles.len(),
        bvh.triangle_ids.len()
    );
    let mut seen_node = vec![false; n_nodes];
    let mut slot_leaf = vec![u32::MAX; n_tris];
    let mut stack = vec![0u32];
    seen_node[0] = true;
    while let Some(i) = stack.pop() {
        let node = &bvh.nodes[i as usize];
        if let Some([l, r]) = node.children() {
            for c in [l, r] {
                ensure!(
                    (c as usize) < n_nodes,
                    "node {i}: child {c} is out of range ({n_nodes} nodes)"
                );
                ensure!(
                    !seen_node[c as usize],
                    "node {c} is reachable twice (second time from node {i})"
                );
                seen_node[c as usize] = true;
                let cb = &bvh.nodes[c as usize].bounds;
                ensure!(
                    node.bounds.contains(cb),
                    "node {i}: child {c}'s bounds {cb} are not inside {}",
                    node.bounds
                );
                stack.push(c);
            }
        } else if let Some(range) = node.leaf_range() {
            ensure!(!range.is_empty(), "leaf {i} holds no triangles");
            ensure!(
                range.end <= n_tris,
                "leaf {i}: range {range:?} is past the {n_tris} triangles"
            );
            for s in range {
                ensure!(
                    slot_leaf[s] == u32::MAX,
                    "triangle slot {s} is in leaves {} and {i}",
                    slot_leaf[s]
                );
                slot_leaf[s] = i;
                let v = bvh.triangles[s];
                for k in 0..3 {
                    let p = [v[3 * k], v[3 * k + 1], v[3 * k + 2]];
                    ensure!(
                        node.bounds.contains(&Aabb::EMPTY.with_point(p)),
                        "leaf {i}: triangle slot {s} has vertex {p:?} outside {}",
                        node.bounds
                    );
                }
            }
        }
    }
    if let Some(i) = seen_node.iter().position(|&s| !s) {
        bail!("node {i} is not reachable from the root");
    }
    ensure!(
        bvh.escapes == thread(&bvh.nodes),
        "the escapes are not the tree's threading ({} escapes, {n_nodes} nodes)",
        bvh.escapes.len()
    );
    if let Some(s) = slot_leaf.iter().position(|&l| l == u32::MAX) {
        bail!("triangle slot {s} is in no leaf");
    }
    let mut seen_id = vec![false; n_tris];
    for (s, &id) in bvh.triangle_ids.iter().enumerate() {
        ensure!(
            (id as usize) < n_tris,
            "slot {s}: triangle id {id} is out of range"
        );
        ensure!(!seen_id[id as usize], "triangle {id} appears in two slots");
        seen_id[id as usize] = true;
        let [a, b, c] = scene.triangle(id);
        let expect = [a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2]];
        ensure!(
            bvh.triangles[s].map(f32::to_bits) == expect.map(f32::to_bits),
            "slot {s}: the vertices differ from scene triangle {id}"
        );
    }
    Ok(())
}
