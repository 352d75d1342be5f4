//! The 4-wide BVH: the binary BVH collapsed so that each node holds up to four children, for the kernel's
//! `--bvh-width 4` walk (children sorted by entry distance, a stack entry of child and entry distance).
//!
//! # Layout
//!
//! [`WIDE_NODE_WORDS`] = 32 `u32` words per wide node, node 0 the root: four slots of [`NODE_WORDS`] words,
//! each slot the child's binary node words (its box, then words 6 and 7) with one change: an internal
//! child's word 6 is its wide node's index (word 7 stays 0). A leaf child is the binary leaf as it is (word
//! 6 its first triangle, word 7 `LEAF_FLAG | count`), so the triangle buffer is the binary BVH's. An unused
//! slot has the empty box (`+inf` min, `-inf` max), which no ray meets, and words 6 and 7 zero.
//!
//! # Collapse
//!
//! A wide node starts from a binary internal node's two children and, while it has fewer than four, replaces
//! the internal child of largest surface area by its two children (the usual collapse of a BVH2 into a
//! BVH4). A binary BVH that is one leaf becomes one wide node with that leaf in its first slot.

use crate::bvh::{Bvh, LEAF_FLAG, NODE_WORDS};

/// Words per wide node: four slots of a binary node's words.
pub const WIDE_NODE_WORDS: usize = 4 * NODE_WORDS;
/// Children per wide node at most.
pub const WIDTH: usize = 4;
/// Word 7 of an unused slot: a leaf of no triangles, which the walk never takes (a slab test is symmetric
/// in a box's corners, so the inverted box alone would not keep rays out).
pub const EMPTY_SLOT: u32 = LEAF_FLAG;

/// A 4-wide BVH over a binary one's leaves.
#[derive(Clone, Debug, PartialEq)]
pub struct WideBvh {
    /// Per wide node, its slots as binary node indices (at most [`WIDTH`]).
    pub nodes: Vec<Vec<u32>>,
}

impl WideBvh {
    /// Collapses `bvh`.
    pub fn collapse(bvh: &Bvh) -> WideBvh {
        let mut nodes: Vec<Vec<u32>> = Vec::new();
        // Each wide node is made from a binary node: the root, then internal children in breadth-first order.
        let mut todo = std::collections::VecDeque::from([0u32]);
        while let Some(b) = todo.pop_front() {
            let slots = match bvh.nodes[b as usize].children() {
                None => vec![b],
                Some(pair) => {
                    let mut slots = pair.to_vec();
                    while slots.len() < WIDTH {
                        let widest = slots
                            .iter()
                            .enumerate()
                            .filter(|(_, &s)| !bvh.nodes[s as usize].is_leaf())
                            .max_by(|x, y| {
                                let area = |i: u32| bvh.nodes[i as usize].bounds.area();
                                area(*x.1).total_cmp(&area(*y.1))
                            })
                            .map(|(i, _)| i);
                        let Some(i) = widest else { break };
                        let [l, r] = bvh.nodes[slots[i] as usize]
                            .children()
                            .expect("an internal node");
                        slots.splice(i..=i, [l, r]);
                    }
                    slots
                }
            };
            for &s in &slots {
                if !bvh.nodes[s as usize].is_leaf() {
                    todo.push_back(s);
                }
            }
            nodes.push(slots);
        }
        WideBvh { nodes }
    }

    /// The wide node buffer from the binary node words `binary` ([`Bvh::node_words`], or rebased ones:
    /// boxes are copied from them).
    pub fn node_words(&self, bvh: &Bvh, binary: &[u32]) -> Vec<u32> {
        let wide_of = self.wide_of(bvh);
        let mut out = Vec::with_capacity(self.nodes.len() * WIDE_NODE_WORDS);
        for slots in &self.nodes {
            for k in 0..WIDTH {
                match slots.get(k) {
                    Some(&s) => {
                        let w = &binary[NODE_WORDS * s as usize..NODE_WORDS * (s as usize + 1)];
                        out.extend_from_slice(&w[..6]);
                        if bvh.nodes[s as usize].is_leaf() {
                            out.extend_from_slice(&w[6..8]);
                        } else {
                            out.extend([wide_of[s as usize] as u32, 0]);
                        }
                    }
                    None => {
                        out.extend([f32::INFINITY.to_bits(); 3]);
                        out.extend([f32::NEG_INFINITY.to_bits(); 3]);
                        out.extend([0, EMPTY_SLOT]);
                    }
                }
            }
        }
        out
    }

    /// Per binary node, the wide node it heads (internal slots, numbered in the order the wide nodes were
    /// made; `usize::MAX` for the others).
    fn wide_of(&self, bvh: &Bvh) -> Vec<usize> {
        let mut wide_of = vec![usize::MAX; bvh.nodes.len()];
        let internal = self
            .nodes
            .iter()
            .flatten()
            .filter(|&&s| !bvh.nodes[s as usize].is_leaf());
        for (i, &s) in internal.enumerate() {
            wide_of[s as usize] = i + 1;
        }
        wide_of
    }

    /// The exact stack bound of the wide walk ("visit the nearest hit child, push the other hit children
    /// farthest first"): at a node with `k` children up to `k - 1` are pushed before its nearest child is
    /// visited, so its bound is `k - 1` plus the largest bound of an internal child (0 for leaves); a ray
    /// that hits every child of every node on the deepest such path, the path's child nearest, reaches it.
    pub fn stack_bound(&self, bvh: &Bvh) -> u32 {
        // Wide nodes are made parents first: fill bounds children first, from the end.
        let wide_of = self.wide_of(bvh);
        let mut bound = vec![0u32; self.nodes.len()];
        for (i, slots) in self.nodes.iter().enumerate().rev() {
            let below = slots
                .iter()
                .filter(|&&s| !bvh.nodes[s as usize].is_leaf())
                .map(|&s| bound[wide_of[s as usize]])
                .max()
                .unwrap_or(0);
            bound[i] = (slots.len() as u32).saturating_sub(1) + below;
        }
        bound.first().copied().unwrap_or(0)
    }
}
