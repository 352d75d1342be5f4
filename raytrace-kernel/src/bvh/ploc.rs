//! The `obvhs` crate's PLOC BVH2 (Meister and Bittner 2018, with obvhs's reinsertion and leaf collapse) in
//! lalo's layout, so that lalo's kernels and obvhs's own traversal can run on one tree.
//!
//! obvhs builds over the scene's f32 triangles with [`BvhBuildParams::medium_build`], exactly as the
//! `obvhs-bvh2` peer of `lalo bench render` does; its topology (which nodes, which triangles in which leaf,
//! in its order) is kept, renumbered breadth-first with siblings side by side, and its boxes are refit
//! bottom-up to contain the f64 triangles, as lalo's own builders' boxes do (the f64 reference and the
//! robust modes rely on that; each face moves by at most the f32 rounding of a vertex).

use std::collections::VecDeque;
use std::time::Duration;

use anyhow::{ensure, Result};
use glam34::Vec3A;
use obvhs::bvh2::builder::build_bvh2_from_tris;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

use super::{Node, LEAF_FLAG};
use crate::scene::{Aabb, Scene};

/// Nodes (root first, children adjacent) and the scene triangle id of every slot, in leaf order.
pub(super) fn build(scene: &Scene) -> Result<(Vec<Node>, Vec<u32>)> {
    let tris: Vec<Triangle> = (0..scene.triangles.len() as u32)
        .map(|id| {
            let [v0, v1, v2] = scene.triangle(id).map(Vec3A::from_array);
            Triangle { v0, v1, v2 }
        })
        .collect();
    let tree = build_bvh2_from_tris(
        &tris,
        BvhBuildParams::medium_build(),
        &mut Duration::default(),
    );
    let order = tree.primitive_indices.clone();
    ensure!(
        order.len() == tris.len(),
        "obvhs placed {} of the {} triangles",
        order.len(),
        tris.len()
    );
    ensure!(!tree.nodes.is_empty(), "obvhs built no nodes");
    // Breadth-first from obvhs's root (node 0): `new[k]` is the obvhs node that becomes node k.
    let mut new = vec![0usize];
    let mut nodes = vec![placeholder()];
    let mut queue = VecDeque::from([0usize]);
    while let Some(k) = queue.pop_front() {
        let o = &tree.nodes[new[k]];
        nodes[k] = if o.prim_count == 0 {
            let first = o.first_index as usize;
            ensure!(
                first + 1 < tree.nodes.len(),
                "obvhs node {} has children {first} and {} of {} nodes",
                new[k],
                first + 1,
                tree.nodes.len()
            );
            let left = nodes.len();
            nodes.extend([placeholder(), placeholder()]);
            new.extend([first, first + 1]);
            queue.extend([left, left + 1]);
            Node {
                bounds: Aabb::EMPTY,
                a: left as u32,
                b: left as u32 + 1,
            }
        } else {
            ensure!(
                o.first_index as usize + o.prim_count as usize <= order.len(),
                "obvhs leaf {} holds slots {}..{} of {}",
                new[k],
                o.first_index,
                o.first_index + o.prim_count,
                order.len()
            );
            Node {
                bounds: Aabb::EMPTY,
                a: o.first_index,
                b: LEAF_FLAG | o.prim_count,
            }
        };
        ensure!(
            nodes.len() <= 2 * tree.nodes.len(),
            "obvhs's tree is not a tree (a node is reached twice)"
        );
    }
    refit(&mut nodes, &order, scene);
    Ok((nodes, order))
}

fn placeholder() -> Node {
    Node {
        bounds: Aabb::EMPTY,
        a: 0,
        b: 0,
    }
}

/// Every node's box made the union of its triangles' f64-containing boxes. Children come after their
/// parent, so one pass from the back sees every child before its parent.
fn refit(nodes: &mut [Node], order: &[u32], scene: &Scene) {
    for k in (0..nodes.len()).rev() {
        let n = nodes[k];
        nodes[k].bounds = match n.leaf_range() {
            Some(range) => order[range]
                .iter()
                .fold(Aabb::EMPTY, |b, &id| b.union(&scene.triangle_bounds(id))),
            None => nodes[n.a as usize]
                .bounds
                .union(&nodes[n.b as usize].bounds),
        };
    }
}
