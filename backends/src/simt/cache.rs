//! A memory hierarchy for the SIMT model: an L1 per SM, one L2 shared by all SMs, DRAM behind it, and the
//! banks of shared memory. Sector traces (the 32-byte sectors each warp memory instruction touches) are
//! replayed through it in a fixed interleaving, so its counts are deterministic.
//!
//! The policy, kept simple and stated so that it can be checked by hand:
//! - **Lines and sectors**: 128-byte lines of four 32-byte sectors, each sector valid on its own (NVIDIA's
//!   L1 and L2 fill per sector); a set-associative cache with least-recently-used replacement of lines.
//! - **L1** (per SM): a load allocates the sectors it misses. A store to global memory writes through to the
//!   L2 and does not allocate in the L1 (a line it hits stays valid). Local memory is write-back in the L1:
//!   a local store allocates its sector dirty, and a dirty sector goes to the L2 when its line is evicted.
//! - **L2** (shared): write-back and write-allocate; a store fills its sector without reading DRAM (the
//!   model's stores write whole sectors' worth of a warp). A miss on a load reads the sector from DRAM; a
//!   dirty sector is written to DRAM when its line is evicted, and every dirty sector left at the end is
//!   written too (the kernel's results must reach memory).
//! - **Interleaving**: warps are placed on SMs by the caller, and an SM holds `resident` of them at once
//!   (the occupancy its registers allow), taking the next in launch order when one ends. Each round every
//!   SM, in order, issues the next memory instruction of its next resident warp, round robin.
//! - **Shared memory**: 32 banks of 4-byte words; an instruction takes as many wavefronts as the most
//!   distinct words any one bank serves (lanes reading one word share it) ([`shared_wavefronts`]).

/// Bytes per sector, the unit every level moves.
pub const SECTOR_BYTES: u64 = 32;
/// Sectors per cache line (128-byte lines).
pub const LINE_SECTORS: u64 = 4;
/// Banks of shared memory, each 4 bytes wide.
pub const SHARED_BANKS: u32 = 32;

/// The size and associativity of one cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CacheShape {
    /// Capacity in bytes (a multiple of `ways` lines).
    pub bytes: u64,
    /// Lines per set.
    pub ways: u32,
}

impl CacheShape {
    /// Sets of `ways` lines.
    pub fn sets(&self) -> u64 {
        self.bytes / (LINE_SECTORS * SECTOR_BYTES * u64::from(self.ways.max(1)))
    }
}

/// Whether a sector is read or written, and where it lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Op {
    /// A load from global memory (buffers, the scratch buffer).
    Load,
    /// A store to global memory.
    Store,
    /// A load from local memory.
    LocalLoad,
    /// A store to local memory.
    LocalStore,
}

/// One sector touched by a warp memory instruction: its global sector number (byte address / 32, below
/// 2^62) and what was done to it, in one word (traces are long).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Access(u64);

impl Access {
    /// Sector `sector` accessed by `op`.
    pub fn new(sector: u64, op: Op) -> Access {
        debug_assert!(sector < 1 << 62);
        Access(((op as u64) << 62) | (sector & ((1 << 62) - 1)))
    }

    /// The sector.
    pub fn sector(self) -> u64 {
        self.0 & ((1 << 62) - 1)
    }

    /// What was done to it.
    pub fn op(self) -> Op {
        match self.0 >> 62 {
            0 => Op::Load,
            1 => Op::Store,
            2 => Op::LocalLoad,
            _ => Op::LocalStore,
        }
    }
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}({})", self.op(), self.sector())
    }
}

/// Sectors a level served and missed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LevelCounts {
    /// Sector lookups that hit.
    pub hits: u64,
    /// Sector lookups that missed.
    pub misses: u64,
}

impl LevelCounts {
    /// Hits over lookups (1 when there were none).
    pub fn hit_rate(&self) -> f64 {
        let n = self.hits + self.misses;
        if n == 0 {
            1.0
        } else {
            self.hits as f64 / n as f64
        }
    }
}

/// What a replay moved at each level, in sectors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HierarchyCounts {
    /// L1 lookups (all SMs): loads and local stores; global stores bypass it.
    pub l1: LevelCounts,
    /// L2 lookups: L1 load misses, global stores and dirty L1 evictions.
    pub l2: LevelCounts,
    /// Sectors read from DRAM (L2 load misses).
    pub dram_read: u64,
    /// Sectors written to DRAM (dirty L2 evictions and what is dirty at the end).
    pub dram_write: u64,
}

#[derive(Clone, Copy, Debug)]
struct Line {
    /// Line number (sector / 4); `u64::MAX` when empty.
    tag: u64,
    /// Valid sectors, one bit each.
    valid: u8,
    /// Dirty sectors, one bit each.
    dirty: u8,
    /// When it was last used.
    used: u64,
}

const EMPTY: Line = Line {
    tag: u64::MAX,
    valid: 0,
    dirty: 0,
    used: 0,
};

/// A sector cache with LRU replacement of lines.
#[derive(Clone, Debug)]
pub struct SectorCache {
    sets: u64,
    ways: usize,
    lines: Vec<Line>,
    tick: u64,
    /// Its lookups so far.
    pub counts: LevelCounts,
}

impl SectorCache {
    /// An empty cache of `shape`; an error when it holds no whole set.
    pub fn new(shape: CacheShape) -> Result<SectorCache, String> {
        let sets = shape.sets();
        if shape.ways == 0 || sets == 0 {
            return Err(format!(
                "a cache of {} bytes in {} ways holds no set of 128-byte lines",
                shape.bytes, shape.ways
            ));
        }
        Ok(SectorCache {
            sets,
            ways: shape.ways as usize,
            lines: vec![EMPTY; sets as usize * shape.ways as usize],
            tick: 0,
            counts: LevelCounts::default(),
        })
    }

    /// Looks sector `s` up; on a miss with `fill`, fills it (evicting the set's least recently used line
    /// when its line is absent). `dirty` marks it written. Whether it hit, and the dirty sectors of an
    /// evicted line.
    fn lookup(&mut self, s: u64, fill: bool, dirty: bool) -> (bool, Vec<u64>) {
        self.tick += 1;
        let line = s / LINE_SECTORS;
        let bit = 1u8 << (s % LINE_SECTORS);
        let set = (line % self.sets) as usize;
        let ways = &mut self.lines[set * self.ways..(set + 1) * self.ways];
        let mut evicted = Vec::new();
        let hit = if let Some(l) = ways.iter_mut().find(|l| l.tag == line) {
            let hit = l.valid & bit != 0;
            if hit || fill {
                l.valid |= bit;
                l.used = self.tick;
                if dirty {
                    l.dirty |= bit;
                }
            }
            hit
        } else {
            if fill {
                let victim = ways
                    .iter_mut()
                    .min_by_key(|l| (l.tag != u64::MAX, l.used))
                    .expect("a set has ways");
                if victim.tag != u64::MAX {
                    evicted = dirty_sectors(victim);
                }
                *victim = Line {
                    tag: line,
                    valid: bit,
                    dirty: if dirty { bit } else { 0 },
                    used: self.tick,
                };
            }
            false
        };
        if hit {
            self.counts.hits += 1;
        } else {
            self.counts.misses += 1;
        }
        (hit, evicted)
    }

    /// Every dirty sector still held.
    fn dirty(&self) -> Vec<u64> {
        self.lines.iter().flat_map(dirty_sectors).collect()
    }
}

fn dirty_sectors(l: &Line) -> Vec<u64> {
    (0..LINE_SECTORS)
        .filter(|k| l.dirty & (1 << k) != 0)
        .map(|k| l.tag * LINE_SECTORS + k)
        .collect()
}

/// The L1s, the L2 and the SM count a replay runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hierarchy {
    /// SMs, each with its own L1.
    pub sms: u32,
    /// Each SM's L1 (the part configured as cache, not shared memory).
    pub l1: CacheShape,
    /// The L2.
    pub l2: CacheShape,
    /// Warps resident on an SM at once (0: all of its warps).
    pub resident: u32,
}

impl Hierarchy {
    /// Replays the warps' traces, each `(sm, accesses in program order)`, in the interleaving of the
    /// module's policy; what each level moved.
    pub fn replay(&self, warps: &[(u32, Vec<Access>)]) -> Result<HierarchyCounts, String> {
        self.replay_slices(warps.iter().map(|(sm, t)| (*sm, t.as_slice())))
    }

    /// As [`Hierarchy::replay`], over borrowed traces.
    pub fn replay_slices<'t>(
        &self,
        warps: impl IntoIterator<Item = (u32, &'t [Access])>,
    ) -> Result<HierarchyCounts, String> {
        let sms = self.sms.max(1) as usize;
        let mut l1: Vec<SectorCache> = (0..sms)
            .map(|_| SectorCache::new(self.l1))
            .collect::<Result<_, _>>()?;
        let mut l2 = SectorCache::new(self.l2)?;
        let mut dram = (0u64, 0u64);
        // Per SM: its warps' traces in launch order, and the resident ones with where each stands.
        let mut queues: Vec<std::collections::VecDeque<&[Access]>> = vec![Default::default(); sms];
        for (sm, trace) in warps {
            if sm as usize >= sms {
                return Err(format!("a warp on SM {sm} of {sms}"));
            }
            queues[sm as usize].push_back(trace);
        }
        let resident = match self.resident {
            0 => usize::MAX,
            r => r as usize,
        };
        let mut active: Vec<Vec<(&[Access], usize)>> = vec![Vec::new(); sms];
        let mut turn = vec![0usize; sms];
        let to_l2 = |l2: &mut SectorCache, s: u64, op: Op, dram: &mut (u64, u64)| {
            let store = matches!(op, Op::Store | Op::LocalStore);
            let (hit, evicted) = l2.lookup(s, true, store);
            if !hit && !store {
                dram.0 += 1;
            }
            dram.1 += evicted.len() as u64;
        };
        loop {
            let mut issued = false;
            for (sm, q) in active.iter_mut().enumerate() {
                // Finished warps leave; waiting ones take their places.
                q.retain(|(t, at)| *at < t.len());
                while q.len() < resident {
                    match queues[sm].pop_front() {
                        Some([]) => {}
                        Some(t) => q.push((t, 0)),
                        None => break,
                    }
                }
                if q.is_empty() {
                    continue;
                }
                let k = turn[sm] % q.len();
                turn[sm] = k + 1;
                let (trace, at) = &mut q[k];
                let a = trace[*at];
                *at += 1;
                issued = true;
                match a.op() {
                    Op::Store => {
                        // Write-through, no allocation: a line that holds the sector keeps it.
                        to_l2(&mut l2, a.sector(), Op::Store, &mut dram);
                    }
                    op @ (Op::Load | Op::LocalLoad | Op::LocalStore) => {
                        let store = op == Op::LocalStore;
                        let (hit, evicted) = l1[sm].lookup(a.sector(), true, store);
                        if !hit && !store {
                            to_l2(&mut l2, a.sector(), Op::Load, &mut dram);
                        }
                        for s in evicted {
                            to_l2(&mut l2, s, Op::LocalStore, &mut dram);
                        }
                    }
                }
            }
            if !issued {
                break;
            }
        }
        // What the L1s still hold dirty goes to the L2, then the L2's dirty sectors to DRAM.
        for c in &l1 {
            for s in c.dirty() {
                to_l2(&mut l2, s, Op::LocalStore, &mut dram);
            }
        }
        dram.1 += l2.dirty().len() as u64;
        let mut out = HierarchyCounts {
            l2: l2.counts,
            dram_read: dram.0,
            dram_write: dram.1,
            ..Default::default()
        };
        for c in &l1 {
            out.l1.hits += c.counts.hits;
            out.l1.misses += c.counts.misses;
        }
        Ok(out)
    }
}

/// Wavefronts one shared-memory instruction takes for the 4-byte word addresses its active lanes touch:
/// the most distinct words in any one of the [`SHARED_BANKS`] banks (1 for none).
pub fn shared_wavefronts(words: impl IntoIterator<Item = u32>) -> u32 {
    let mut per_bank: Vec<Vec<u32>> = vec![Vec::new(); SHARED_BANKS as usize];
    for w in words {
        let b = &mut per_bank[(w % SHARED_BANKS) as usize];
        if !b.contains(&w) {
            b.push(w);
        }
    }
    per_bank
        .iter()
        .map(|b| b.len() as u32)
        .max()
        .unwrap_or(0)
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(sector: u64) -> Access {
        Access::new(sector, Op::Load)
    }

    const SMALL: Hierarchy = Hierarchy {
        sms: 2,
        resident: 0,
        // 2 sets of 2 lines.
        l1: CacheShape {
            bytes: 512,
            ways: 2,
        },
        l2: CacheShape {
            bytes: 64 * 1024,
            ways: 16,
        },
    };

    /// Every warp reads the same sector: each SM's L1 misses it once, the L2 misses it once in all.
    #[test]
    fn a_shared_sector_misses_once_per_sm_and_once_in_the_l2() {
        let warps: Vec<(u32, Vec<Access>)> = (0..6).map(|w| (w % 2, vec![load(7); 3])).collect();
        let c = SMALL.replay(&warps).unwrap();
        assert_eq!(
            c.l1,
            LevelCounts {
                hits: 16,
                misses: 2
            }
        );
        assert_eq!(c.l2, LevelCounts { hits: 1, misses: 1 });
        assert_eq!((c.dram_read, c.dram_write), (1, 0));
    }

    /// A stream of distinct sectors misses everywhere, each read from DRAM once.
    #[test]
    fn a_stream_misses_every_level() {
        let warps: Vec<(u32, Vec<Access>)> = (0..4)
            .map(|w| (w % 2, (0..8).map(|i| load(w as u64 * 8 + i)).collect()))
            .collect();
        let c = SMALL.replay(&warps).unwrap();
        // Sectors fill one at a time: a line's second sector misses too.
        assert_eq!(
            c.l1,
            LevelCounts {
                hits: 0,
                misses: 32
            }
        );
        assert_eq!(c.l2.misses, 32);
        assert_eq!(c.dram_read, 32);
    }

    /// LRU in a 2-way set: lines A, B, A, C evict B (the least recently used), so A still hits and B misses.
    #[test]
    fn the_least_recently_used_line_is_evicted() {
        // Lines 0, 2, 4 map to set 0 of 2 sets; sector = line * 4.
        let (a, b, c) = (load(0), load(8), load(16));
        let one = Hierarchy { sms: 1, ..SMALL };
        let run = |t: Vec<Access>| one.replay(&[(0, t)]).unwrap().l1;
        assert_eq!(run(vec![a, b, a, c, a]), LevelCounts { hits: 2, misses: 3 });
        assert_eq!(run(vec![a, b, a, c, b]), LevelCounts { hits: 1, misses: 4 });
    }

    /// Local stores stay in the L1 until evicted; global stores go straight to the L2 and then DRAM.
    #[test]
    fn local_memory_is_written_back_and_global_stores_written_through() {
        let one = Hierarchy { sms: 1, ..SMALL };
        let st = Access::new;
        // A local store then its reload: the reload hits, nothing reaches the L2 until the end.
        let c = one
            .replay(&[(0, vec![st(0, Op::LocalStore), st(0, Op::LocalLoad)])])
            .unwrap();
        assert_eq!(c.l1, LevelCounts { hits: 1, misses: 1 });
        assert_eq!(c.l2.hits + c.l2.misses, 1, "the final write-back");
        assert_eq!((c.dram_read, c.dram_write), (0, 1));
        // A global store is not kept in the L1: the load after it misses there and hits the L2.
        let c = one
            .replay(&[(0, vec![st(0, Op::Store), st(0, Op::Load)])])
            .unwrap();
        assert_eq!(c.l1, LevelCounts { hits: 0, misses: 1 });
        assert_eq!(c.l2, LevelCounts { hits: 1, misses: 1 });
        assert_eq!((c.dram_read, c.dram_write), (0, 1));
    }

    /// Two SMs interleave: warp 0 on SM 0 loads a sector the L2 then holds for warp 1 on SM 1.
    #[test]
    fn the_l2_is_shared_between_sms() {
        let c = SMALL
            .replay(&[(0, vec![load(3)]), (1, vec![load(3)])])
            .unwrap();
        assert_eq!(c.l1.misses, 2);
        assert_eq!(c.l2, LevelCounts { hits: 1, misses: 1 });
    }

    /// With one warp resident per SM the warps run one after another: warp 1 rereads what warp 0 left in
    /// the 4-line L1 before warp 2 evicts it; with all resident, their interleaved streams evict each other.
    #[test]
    fn residency_decides_what_the_l1_still_holds() {
        // Each warp reads lines 0..4 of its own set of sectors twice (4 lines = the whole L1).
        let lines = |w: u64| (0..4).map(move |l| load((w * 4 + l) * 4));
        let warps: Vec<(u32, Vec<Access>)> = (0..3)
            .map(|w| (0, lines(w).chain(lines(w)).collect()))
            .collect();
        let one = Hierarchy {
            sms: 1,
            resident: 1,
            ..SMALL
        };
        assert_eq!(
            one.replay(&warps).unwrap().l1,
            LevelCounts {
                hits: 12,
                misses: 12
            }
        );
        let all = Hierarchy { resident: 0, ..one };
        assert_eq!(all.replay(&warps).unwrap().l1.hits, 0);
    }

    #[test]
    fn bank_conflicts_count_distinct_words_per_bank() {
        // Lane-interleaved (element e of lane l at word e * 32 + l): one wavefront.
        assert_eq!(shared_wavefronts((0..32).map(|l| 5 * 32 + l)), 1);
        // Thread-major with a 32-word stride: every lane in bank 0, 32 wavefronts; a 33-word stride: 1.
        assert_eq!(shared_wavefronts((0..32).map(|l| l * 32 + 5)), 32);
        assert_eq!(shared_wavefronts((0..32).map(|l| l * 33 + 5)), 1);
        // Every lane on one word: a broadcast.
        assert_eq!(shared_wavefronts([9; 32]), 1);
    }

    #[test]
    fn an_access_keeps_its_sector_and_op() {
        for op in [Op::Load, Op::Store, Op::LocalLoad, Op::LocalStore] {
            for s in [0, 1, (1 << 62) - 1] {
                let a = Access::new(s, op);
                assert_eq!((a.sector(), a.op()), (s, op));
            }
        }
    }

    #[test]
    fn a_cache_without_a_whole_set_is_refused() {
        let e = SectorCache::new(CacheShape { bytes: 64, ways: 1 }).unwrap_err();
        assert!(e.contains("holds no set"), "{e}");
    }
}
