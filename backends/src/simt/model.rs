//! Occupancy and a roofline time model over named GPU profiles.
//!
//! **Occupancy.** A lane's registers are its live words ([`super::Registers`]) rounded up to the allocation
//! granularity, [`REG_GRANULE`] per thread (256 per warp, as NVIDIA's occupancy calculator allocates them),
//! capped at [`MAX_REGS_PER_THREAD`] (beyond that a compiler spills, which this model does not count). An SM
//! holds as many whole workgroups (of the runtime's 64 invocations) as its register file and its thread
//! limit allow; occupancy is the resident warps over the SM's maximum. [`occupancy`] states it on the SM
//! the study names, [`STUDY_SM`]: 65,536 registers and 2,048 threads; each profile has its own thread limit.
//!
//! **Time** ([`estimate`]), a roofline with one rule for latency hiding:
//! - issue: `instructions / (SMs x schedulers x clock)`, i.e. the lanes' work at the issue rate times SIMT
//!   efficiency; it needs `schedulers x ALU latency` resident warps per SM to issue every cycle;
//! - memory: `sectors x 32 B / DRAM bandwidth` (every sector from DRAM: no cache); by Little's law it needs
//!   `bandwidth per SM x memory latency` bytes in flight per SM, and each resident warp is taken to have one
//!   memory instruction in flight, of the run's mean sectors per access;
//! - each term is divided by `min(1, resident warps / warps needed)`, where the resident warps per SM are
//!   the occupancy's, or fewer when the grid has fewer warps than the SMs can hold; the frame takes the
//!   larger term.
//!
//! The parameters are the profiles' published figures and two latencies of the order microbenchmarks report;
//! none is fitted to a measurement.
//!
//! **With caches** ([`estimate_cached`]): the run's sector trace replayed through the profile's L1s and L2
//! ([`super::cache`]) gives the sectors each level serves; the memory term is the largest of `L1 sectors x
//! 32 B / L1 bandwidth`, `L2 sectors x 32 B / L2 bandwidth` and `DRAM sectors x 32 B / DRAM bandwidth`, and
//! the latency hidden is the hit-weighted mean of the three levels' latencies. The caches' sizes are the
//! vendors'; their associativity, the L1 and L2 bandwidths and the cache latencies are not published and are
//! assumptions of the order microbenchmarks report (each profile's `memory.assumed` says which). Nothing here
//! can be calibrated without the GPU.

use super::cache::{CacheShape, Hierarchy, HierarchyCounts};
use super::{Counters, Registers};

/// Registers allocated per thread come in multiples of this.
pub const REG_GRANULE: u32 = 8;

/// The most registers a thread may have.
pub const MAX_REGS_PER_THREAD: u32 = 255;

/// Invocations per workgroup of a 2D kernel (8x8), the unit an SM takes.
pub const WORKGROUP_THREADS: u32 = 64;

/// The resources of one SM that bound occupancy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sm {
    /// 32-bit registers.
    pub registers: u32,
    /// Resident threads.
    pub max_threads: u32,
}

/// The SM occupancy is reported on: 65,536 registers and 2,048 threads (compute capability 7.0, 8.0, 9.0).
pub const STUDY_SM: Sm = Sm {
    registers: 65_536,
    max_threads: 2_048,
};

/// What the registers of a kernel allow on an SM.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occupancy {
    /// Registers allocated per thread.
    pub regs_per_thread: u32,
    /// Whether the live words exceed [`MAX_REGS_PER_THREAD`] (a compiler would spill).
    pub spills: bool,
    /// Resident warps per SM.
    pub warps: u32,
    /// Resident warps over the SM's maximum.
    pub fraction: f64,
}

/// The occupancy `regs` allows on `sm` with warps of 32 threads.
pub fn occupancy(regs: &Registers, sm: &Sm) -> Occupancy {
    occupancy_of(regs.live_words, sm)
}

/// The occupancy of `registers` per thread (live words or ptxas's count) on `sm`.
pub fn occupancy_of(registers: u32, sm: &Sm) -> Occupancy {
    let live = registers.max(1);
    let spills = live > MAX_REGS_PER_THREAD;
    let per_thread = (live.min(MAX_REGS_PER_THREAD)).div_ceil(REG_GRANULE) * REG_GRANULE;
    let by_regs = sm.registers / (per_thread * WORKGROUP_THREADS);
    let by_threads = sm.max_threads / WORKGROUP_THREADS;
    let groups = by_regs.min(by_threads);
    let warps = groups * WORKGROUP_THREADS / 32;
    Occupancy {
        regs_per_thread: per_thread,
        spills,
        warps,
        fraction: f64::from(warps) / f64::from(sm.max_threads / 32),
    }
}

/// A GPU's published figures, with where they come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Profile {
    /// A short key for reports and columns.
    pub key: &'static str,
    /// The product name.
    pub name: &'static str,
    /// Streaming multiprocessors.
    pub sms: u32,
    /// Warp schedulers per SM (each issues one warp instruction a cycle).
    pub schedulers: u32,
    /// Boost clock in MHz.
    pub clock_mhz: f64,
    /// DRAM bandwidth in GB/s.
    pub dram_gb_s: f64,
    /// The SM's registers and thread limit.
    pub sm: Sm,
    /// The architecture lalo's PTX is assembled for when ptxas gives the registers, as N of sm_N.
    pub sm_arch: u32,
    /// Assumed cycles from a memory instruction to its data (DRAM, no cache hit).
    pub mem_latency_cycles: f64,
    /// Assumed cycles between dependent arithmetic instructions.
    pub alu_latency_cycles: f64,
    /// Where the figures come from.
    pub source: &'static str,
    /// The caches.
    pub memory: Memory,
}

/// A profile's caches: sizes, bandwidths and latencies, with where they come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Memory {
    /// Each SM's L1 data cache, with no shared memory carved out of it (lalo's kernels use none).
    pub l1: CacheShape,
    /// The L2.
    pub l2: CacheShape,
    /// Bytes an SM's L1 delivers per clock.
    pub l1_bytes_per_clock: f64,
    /// The L2's bandwidth, all SMs together, in GB/s.
    pub l2_gb_s: f64,
    /// Cycles from a memory instruction to its data on an L1 hit.
    pub l1_latency_cycles: f64,
    /// Cycles on an L2 hit.
    pub l2_latency_cycles: f64,
    /// Where the sizes come from.
    pub source: &'static str,
    /// Which figures are assumptions, and of what order.
    pub assumed: &'static str,
}

impl Profile {
    /// The hierarchy the SIMT model's traces are replayed through on this GPU, for a kernel of `registers`
    /// per thread (its occupancy decides how many warps an SM holds at once).
    pub fn hierarchy(&self, registers: u32) -> Hierarchy {
        Hierarchy {
            sms: self.sms,
            l1: self.memory.l1,
            l2: self.memory.l2,
            resident: occupancy_of(registers, &self.sm).warps.max(1),
        }
    }
}

/// What the microbenchmark literature gives for the figures the vendors do not publish: the same on both
/// profiles, stated once.
const CACHE_ASSUMED: &str = "L1 4-way and L2 16-way LRU over 128-byte lines of 32-byte sectors (the \
     sector and line sizes are NVIDIA's, the ways and LRU are not published); L1 128 bytes per clock per SM \
     (one 32-lane x 4-byte request a clock); L2 bandwidth 2.5x the DRAM's; L1 hit 33 and L2 hit 200 cycles, \
     the order Jia et al. (Dissecting the NVIDIA Volta GPU Architecture via Microbenchmarking, 2018) and \
     Abdelkhalik et al. (Demystifying the NVIDIA Ampere Architecture through Microbenchmarking, 2022) report";

/// The profiles of the study: the seed's RTX 3070 Laptop GPU and an H100 SXM5.
pub const PROFILES: [Profile; 2] = [
    Profile {
        key: "rtx3070_laptop",
        name: "GeForce RTX 3070 Laptop GPU (GA104, 40 SMs)",
        sms: 40,
        schedulers: 4,
        clock_mhz: 1620.0,
        dram_gb_s: 448.0,
        sm: Sm {
            registers: 65_536,
            max_threads: 1_536,
        },
        sm_arch: 86,
        mem_latency_cycles: 500.0,
        alu_latency_cycles: 4.0,
        memory: Memory {
            l1: CacheShape {
                bytes: 128 * 1024,
                ways: 4,
            },
            l2: CacheShape {
                bytes: 4 * 1024 * 1024,
                ways: 16,
            },
            l1_bytes_per_clock: 128.0,
            l2_gb_s: 2.5 * 448.0,
            l1_latency_cycles: 33.0,
            l2_latency_cycles: 200.0,
            source: "NVIDIA Ampere GA102 GPU Architecture whitepaper (128 KB of L1 data cache and shared \
                     memory per SM; GA104's L2 4,096 KB)",
            assumed: CACHE_ASSUMED,
        },
        source: "NVIDIA GeForce RTX 30 Series laptop specifications (5,120 CUDA cores = 40 SMs of 128, \
                 boost 1,290-1,620 MHz, 8 GB GDDR6 on 256 bits; 14 Gbps gives 448 GB/s); NVIDIA Ampere GA102 \
                 whitepaper (4 schedulers, 64K registers per SM); CUDA C++ Programming Guide, compute \
                 capability 8.6 (1,536 threads per SM)",
    },
    Profile {
        key: "h100_sxm",
        name: "H100 SXM5 (GH100, 132 SMs)",
        sms: 132,
        schedulers: 4,
        clock_mhz: 1980.0,
        dram_gb_s: 3350.0,
        sm: Sm {
            registers: 65_536,
            max_threads: 2_048,
        },
        sm_arch: 90,
        mem_latency_cycles: 500.0,
        alu_latency_cycles: 4.0,
        memory: Memory {
            l1: CacheShape {
                bytes: 256 * 1024,
                ways: 4,
            },
            l2: CacheShape {
                bytes: 50 * 1024 * 1024,
                ways: 16,
            },
            l1_bytes_per_clock: 128.0,
            l2_gb_s: 2.5 * 3350.0,
            l1_latency_cycles: 33.0,
            l2_latency_cycles: 200.0,
            source: "NVIDIA H100 Tensor Core GPU Architecture whitepaper (256 KB of combined L1 data cache \
                     and shared memory per SM; 50 MB L2 on H100 SXM5)",
            assumed: CACHE_ASSUMED,
        },
        source: "NVIDIA H100 Tensor Core GPU datasheet (SXM: 3.35 TB/s HBM3, 67 TFLOPS FP32 = 132 SMs x 128 \
                 x 2 x 1.98 GHz); NVIDIA H100 Tensor Core GPU Architecture whitepaper (132 SMs, 4 schedulers, \
                 64K registers, 2,048 threads per SM)",
    },
];

/// The profile with key `key`.
pub fn profile(key: &str) -> Option<&'static Profile> {
    PROFILES.iter().find(|p| p.key == key)
}

/// A modelled frame time and its parts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// The modelled time in milliseconds: the larger of the two terms.
    pub ms: f64,
    /// The issue term, latency hiding included.
    pub issue_ms: f64,
    /// The memory term, latency hiding included.
    pub memory_ms: f64,
    /// Resident warps per SM used for latency hiding.
    pub resident_warps: f64,
    /// The profile's occupancy for the kernel's registers.
    pub occupancy: Occupancy,
}

/// Models the run `c` of a kernel with registers `regs` on profile `p`.
pub fn estimate(c: &Counters, regs: &Registers, p: &Profile) -> Estimate {
    estimate_with(c, regs.live_words, p)
}

/// Models the run `c` of a kernel of `registers` per thread (the estimate's or ptxas's) on profile `p`.
pub fn estimate_with(c: &Counters, registers: u32, p: &Profile) -> Estimate {
    let occ = occupancy_of(registers, &p.sm);
    let clock = p.clock_mhz * 1e6;
    let sms = f64::from(p.sms);
    // A grid smaller than the machine cannot fill every SM to its occupancy.
    let resident = f64::from(occ.warps)
        .min((c.warps as f64 / sms).ceil())
        .max(1.0);
    let issue_need = f64::from(p.schedulers) * p.alu_latency_cycles;
    let issue_s = c.instructions as f64
        / (sms * f64::from(p.schedulers) * clock)
        / (resident / issue_need).min(1.0);
    let bw = p.dram_gb_s * 1e9;
    let bytes = c.sectors.total() as f64 * 32.0;
    let in_flight_need = bw / sms * (p.mem_latency_cycles / clock);
    let in_flight = resident * c.sectors_per_access() * 32.0;
    let hide = if in_flight_need > 0.0 {
        (in_flight / in_flight_need).min(1.0)
    } else {
        1.0
    };
    let memory_s = if bytes == 0.0 { 0.0 } else { bytes / bw / hide };
    Estimate {
        ms: issue_s.max(memory_s) * 1e3,
        issue_ms: issue_s * 1e3,
        memory_ms: memory_s * 1e3,
        resident_warps: resident,
        occupancy: occ,
    }
}

/// A modelled frame time with the caches, its terms and what each level served.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CachedEstimate {
    /// The modelled time in milliseconds: the larger of the issue and memory terms.
    pub ms: f64,
    /// The issue term (as [`estimate_with`]'s).
    pub issue_ms: f64,
    /// The memory term: the slowest level's, latency hiding included.
    pub memory_ms: f64,
    /// Each level's time at its bandwidth, before latency hiding: L1, L2, DRAM.
    pub level_ms: [f64; 3],
    /// The hit-weighted latency in cycles the memory term hides.
    pub latency_cycles: f64,
    /// Sectors served by each level.
    pub counts: HierarchyCounts,
}

/// Models the run `c` (its caches' counts `h`) of a kernel of `registers` per thread on profile `p`.
pub fn estimate_cached(
    c: &Counters,
    h: &HierarchyCounts,
    registers: u32,
    p: &Profile,
) -> CachedEstimate {
    let flat = estimate_with(c, registers, p);
    let m = &p.memory;
    let clock = p.clock_mhz * 1e6;
    let sms = f64::from(p.sms);
    let sector = 32.0;
    let l1_bytes = (h.l1.hits + h.l1.misses) as f64 * sector;
    let l2_bytes = (h.l2.hits + h.l2.misses) as f64 * sector;
    let dram_bytes = (h.dram_read + h.dram_write) as f64 * sector;
    let level_s = [
        l1_bytes / (m.l1_bytes_per_clock * sms * clock),
        l2_bytes / (m.l2_gb_s * 1e9),
        dram_bytes / (p.dram_gb_s * 1e9),
    ];
    // Of the loads that reach the L1, the fractions served by the L1, the L2 and DRAM.
    let lookups = (h.l1.hits + h.l1.misses).max(1) as f64;
    let (f1, f2) = (
        h.l1.hits as f64 / lookups,
        (h.l1.misses.saturating_sub(h.dram_read)) as f64 / lookups,
    );
    let f3 = (1.0 - f1 - f2).max(0.0);
    let latency = f1 * m.l1_latency_cycles + f2 * m.l2_latency_cycles + f3 * p.mem_latency_cycles;
    let bound = level_s.iter().copied().fold(0.0, f64::max);
    let bw = if bound > 0.0 {
        l1_bytes.max(l2_bytes).max(dram_bytes) / bound
    } else {
        0.0
    };
    let in_flight_need = bw / sms * (latency / clock);
    let in_flight = flat.resident_warps * c.sectors_per_access() * sector;
    let hide = if in_flight_need > 0.0 {
        (in_flight / in_flight_need).min(1.0)
    } else {
        1.0
    };
    let memory_s = if bound == 0.0 { 0.0 } else { bound / hide };
    CachedEstimate {
        ms: (flat.issue_ms / 1e3).max(memory_s) * 1e3,
        issue_ms: flat.issue_ms,
        memory_ms: memory_s * 1e3,
        level_ms: level_s.map(|t| t * 1e3),
        latency_cycles: latency,
        counts: *h,
    }
}
