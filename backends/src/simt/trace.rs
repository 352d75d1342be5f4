//! The sector trace of a SIMT run: every sector each warp memory instruction touched, in program order, at
//! an address of one space of sectors, for the memory hierarchy to replay ([`super::cache`]).
//!
//! The space: each input buffer, each output buffer and the scratch buffer is a region of its own
//! (`tag << 50` sectors, so regions never share a line); local memory is one region in which warp `w` owns
//! the slice `w * slice .. (w + 1) * slice`, each of its local arrays in memory starting on a sector of
//! its own, lane-interleaved as the execution model counts it.

use super::cache::{Access, Hierarchy, HierarchyCounts, Op};
use super::exec::Kind;
use crate::structured::Function;

/// Sector accesses traced per run at most (8 bytes each: 1 GiB); beyond it the run keeps its counters and
/// gives no trace, saying so.
pub const MAX_TRACED_ACCESSES: u64 = 1 << 27;

const REGION: u32 = 50;
const OUTPUT_TAG: u64 = 1 << 10;
const SCRATCH_TAG: u64 = 2 << 10;
const LOCAL_TAG: u64 = 3 << 10;

/// Where each kind of memory lies.
#[derive(Clone, Debug)]
pub(super) struct Space {
    /// Per local: the first sector of its array within a warp's slice (in-memory locals only).
    local_base: Vec<u64>,
    /// Sectors of one warp's slice of local memory.
    slice: u64,
}

impl Space {
    /// The space of `f`'s locals in memory (`in_memory`), for warps of `width` lanes.
    pub(super) fn new(f: &Function, in_memory: &[bool], width: usize) -> Space {
        let mut local_base = Vec::with_capacity(f.locals.len());
        let mut at = 0;
        for (l, &mem) in f.locals.iter().zip(in_memory) {
            local_base.push(at);
            if mem {
                let words = u64::from(super::exec::words(l.ty));
                at += (words * width as u64).div_ceil(8);
            }
        }
        Space {
            local_base,
            slice: at,
        }
    }

    /// The first sector of what `kind` touches for global warp `warp`, and how it is touched: the
    /// execution model's sector numbers (relative to the buffer, or to the local array's slice) are added
    /// to it.
    pub(super) fn of(&self, kind: Kind, warp: u64) -> (u64, Op) {
        let region = |tag: u64| tag << REGION;
        let local = |lo: crate::structured::LocalId| {
            region(LOCAL_TAG) + warp * self.slice + self.local_base[lo.index()]
        };
        match kind {
            Kind::Input(b) => (region(1 + u64::from(b)), Op::Load),
            Kind::Output(o) => (region(OUTPUT_TAG + u64::from(o)), Op::Store),
            Kind::ScratchLoad => (region(SCRATCH_TAG), Op::Load),
            Kind::ScratchStore => (region(SCRATCH_TAG), Op::Store),
            Kind::LocalLoad(lo) => (local(lo), Op::LocalLoad),
            Kind::LocalStore(lo) => (local(lo), Op::LocalStore),
        }
    }
}

/// Every warp's trace, in launch order (workgroup by workgroup, x first).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Traces {
    /// Per warp: its workgroup's linear index and its accesses in program order.
    pub warps: Vec<(u32, Vec<Access>)>,
}

impl Traces {
    /// Sector accesses traced.
    pub fn len(&self) -> u64 {
        self.warps.iter().map(|(_, t)| t.len() as u64).sum()
    }

    /// Whether nothing was traced.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The traces replayed through `h`, workgroup `g` on SM `g mod sms` (the hardware's block scheduler
    /// deals blocks out in order; round robin is the model's choice).
    pub fn replay(&self, h: &Hierarchy) -> Result<HierarchyCounts, String> {
        let sms = h.sms.max(1);
        h.replay_slices(self.warps.iter().map(|(g, t)| (g % sms, t.as_slice())))
    }
}
