//! The per-ray counters of an instrumented kernel ([`KernelConfig::counters`]): nodes visited, triangles
//! tested and restarts from the root, carried through the walk's loop state.
//!
//! The timed kernel carries the empty tuple `()` in their place, which every backend drops: no register,
//! no add, no output buffer. The walk's code is the same either way, so the two kernels find the same hits.
//!
//! [`KernelConfig::counters`]: super::KernelConfig::counters

use lalo_ir::builder::{Ex, KernelBuilder};
use lalo_ir::Expr;

use super::Tracer;

/// The IR type of the counters: `(u32, u32, u32)` (nodes, triangles, restarts) in an instrumented kernel,
/// `()` in the timed one. The builder's types are phantom; this one stands for either.
pub(super) struct Counts;

/// The counters in the order of the tuple and of the kernel's outputs.
pub const COUNTER_NAMES: [&str; 3] = ["visits", "triangle_tests", "restarts"];

/// Which component of [`Counts`] an event adds to.
#[derive(Clone, Copy)]
pub(super) enum Counter {
    /// A node visited: an internal node whose children were tested, a leaf whose triangles were.
    Visit = 0,
    /// Triangles tested.
    Triangle = 1,
    /// A restart from the root (`short-stack`).
    Restart = 2,
}

impl Tracer {
    /// The counters before the walk: zeros, or `()` in the timed kernel.
    pub(super) fn counts_start(&self, b: &mut KernelBuilder) -> Ex<Counts> {
        let parts = if self.cfg.counters {
            let zero = b.lit(0u32).id();
            vec![zero; COUNTER_NAMES.len()]
        } else {
            Vec::new()
        };
        Ex::from_id(b.raw(Expr::Tuple(parts)))
    }

    /// `c` with `by` added to `which`; `c` itself in the timed kernel.
    pub(super) fn count(
        &self,
        b: &mut KernelBuilder,
        c: Ex<Counts>,
        which: Counter,
        by: Ex<u32>,
    ) -> Ex<Counts> {
        if !self.cfg.counters {
            return c;
        }
        let mut parts = self.counts_of(b, c).map(|p| p.id());
        parts[which as usize] = b.add(Ex::<u32>::from_id(parts[which as usize]), by).id();
        Ex::from_id(b.raw(Expr::Tuple(parts.to_vec())))
    }

    /// `c` with one added to `which`.
    pub(super) fn count_one(
        &self,
        b: &mut KernelBuilder,
        c: Ex<Counts>,
        which: Counter,
    ) -> Ex<Counts> {
        if !self.cfg.counters {
            return c;
        }
        let one = b.lit(1u32);
        self.count(b, c, which, one)
    }

    /// The components of `c` (an instrumented kernel's), in [`COUNTER_NAMES`] order.
    pub(super) fn counts_of(&self, b: &mut KernelBuilder, c: Ex<Counts>) -> [Ex<u32>; 3] {
        debug_assert!(self.cfg.counters, "the timed kernel has no counters");
        [0u32, 1, 2].map(|index| {
            Ex::from_id(b.raw(Expr::Proj {
                tuple: c.id(),
                index,
            }))
        })
    }
}
