//! Running a compiled kernel: the context table, the buffers, and the grid split over rayon's threads.
//!
//! The context table is what the kernel function reads its bindings from, in 64-bit words (see
//! `codegen::CtxLayout`): the uniform block's pointer (the words of [`lalo_backends::layout`]: grid size,
//! a zero grid offset and scratch base, then the parameters), each input's pointer and length, each
//! output's pointer, and the scratch buffer's pointer and length. The scratch buffer is the interpreter's:
//! exactly `invocations x per_invocation` words, zeroed, shared by every thread (each invocation has its
//! own words, in either layout).

use crate::codegen::CtxLayout;
use crate::{NativeError, NativeKernel};
use lalo_backends::abi::check_fuel;
use lalo_backends::gpu::Stats;
use lalo_backends::inputs::{check_inputs, BufferData, Inputs};
use lalo_backends::layout::PARAMS_HEADER_WORDS;

use rayon::prelude::*;
use std::time::Instant;

/// The kernel function: runs invocations `x0..x1` of row `y`.
pub(crate) type EntryFn = unsafe extern "C" fn(ctx: *const u64, y: u32, x0: u32, x1: u32);

/// How to run a compiled kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NativeRunOptions {
    /// Worker threads: 0 uses rayon's global pool, n > 0 a pool of n.
    pub threads: usize,
    /// Untimed runs before the timed ones.
    pub warmup: u32,
    /// Timed runs (at least one is made).
    pub repeats: u32,
}

impl Default for NativeRunOptions {
    fn default() -> Self {
        NativeRunOptions {
            threads: 0,
            warmup: 0,
            repeats: 1,
        }
    }
}

/// What a native run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct NativeRun {
    /// One buffer per output, in declaration order, `width * height` elements each.
    pub outputs: Vec<BufferData>,
    /// Wall time of each timed run over the whole grid, in milliseconds.
    pub times_ms: Vec<f64>,
    /// The threads that ran it.
    pub threads: usize,
}

impl NativeRun {
    /// Median, min and max of the timed runs.
    pub fn stats(&self) -> Stats {
        Stats::of(&self.times_ms)
    }
}

/// What an empty input buffer points at: one zero word, which is all a clamped load can read.
static EMPTY: [u32; 1] = [0];

/// The context table's address, shared by the threads of one run.
#[derive(Clone, Copy)]
struct Ctx(*const u64);

// SAFETY: the table and every buffer it points to outlive the run; threads only read the table and the
// inputs, and write disjoint output elements and scratch words (each invocation its own).
unsafe impl Send for Ctx {}
unsafe impl Sync for Ctx {}

impl Ctx {
    /// The table (a method, so that closures capture the whole `Ctx`, which is `Sync`).
    fn ptr(self) -> *const u64 {
        self.0
    }
}

impl NativeKernel {
    /// Runs the kernel over `inputs.grid` and returns its outputs.
    ///
    /// A kernel with a `u32` output named [`FUEL_OUTPUT`](lalo_backends::abi::FUEL_OUTPUT) (see `add-loop-fuel`) fails with
    /// [`NativeError::LoopFuelExhausted`] when any invocation set it.
    pub fn run(&self, inputs: &Inputs, o: &NativeRunOptions) -> Result<NativeRun, NativeError> {
        let k = &self.kernel;
        check_inputs(k, inputs)?;
        let (width, height) = inputs.grid;
        let total = width as usize * height as usize;
        let scratch_words = k
            .scratch
            .map_or(0, |s| s.words_for_grid(inputs.grid, k.grid.dims));
        if scratch_words > u64::from(u32::MAX) {
            return Err(NativeError::Options(format!(
                "a scratch buffer of {scratch_words} words is beyond the 32-bit offsets of the kernel"
            )));
        }
        let mut uniform = vec![width, height, 0, 0, 0];
        debug_assert_eq!(uniform.len() as u32, PARAMS_HEADER_WORDS);
        uniform.extend(inputs.params.iter().map(|p| p.word()));
        let mut outputs: Vec<Vec<u32>> = k.outputs.iter().map(|_| vec![0u32; total]).collect();
        let mut scratch = vec![0u32; scratch_words as usize];

        let layout = CtxLayout {
            inputs: k.inputs.len() as u32,
            outputs: k.outputs.len() as u32,
            workgroup: crate::codegen::workgroup_of(k),
        };
        let mut table = vec![0u64; layout.words() as usize];
        table[CtxLayout::UNIFORM as usize] = uniform.as_ptr() as u64;
        for (i, b) in inputs.buffers.iter().enumerate() {
            let at = CtxLayout::input(i as u32) as usize;
            table[at] = if b.words.is_empty() {
                EMPTY.as_ptr() as u64
            } else {
                b.words.as_ptr() as u64
            };
            table[at + 1] = b.words.len() as u64;
        }
        for (i, out) in outputs.iter_mut().enumerate() {
            table[layout.output(i as u32) as usize] = out.as_mut_ptr() as u64;
        }
        table[layout.scratch() as usize] = scratch.as_mut_ptr() as u64;
        table[layout.scratch() as usize + 1] = scratch_words;

        let pieces = pieces(width, height, threads_of(o));
        let ctx = Ctx(table.as_ptr());
        let entry = self.entry;
        let grid = || {
            pieces.par_iter().for_each(|&(y, x0, x1)| {
                // SAFETY: see `Ctx`; the function reads only the bindings in the table, at clamped indices.
                unsafe { entry(ctx.ptr(), y, x0, x1) }
            })
        };
        let pool = match o.threads {
            0 => None,
            n => Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| NativeError::Options(format!("a pool of {n} threads: {e}")))?,
            ),
        };
        let threads = pool
            .as_ref()
            .map_or_else(rayon::current_num_threads, |p| p.current_num_threads());
        let run_once = || match &pool {
            Some(p) => p.install(grid),
            None => grid(),
        };
        for _ in 0..o.warmup {
            run_once();
        }
        let mut times_ms = Vec::new();
        for _ in 0..o.repeats.max(1) {
            let t = Instant::now();
            run_once();
            times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        drop(table);
        let outputs: Vec<BufferData> = k
            .outputs
            .iter()
            .zip(outputs)
            .map(|(d, words)| BufferData {
                elem: d.elem,
                words,
            })
            .collect();
        check_fuel(k, &outputs, width)?;
        Ok(NativeRun {
            outputs,
            times_ms,
            threads,
        })
    }
}

fn threads_of(o: &NativeRunOptions) -> usize {
    match o.threads {
        0 => rayon::current_num_threads(),
        n => n,
    }
}

/// The grid as pieces of rows, `(y, x0, x1)`: whole rows when there are enough of them to keep every
/// thread busy, else each row cut into pieces (a 1D grid is one row).
fn pieces(width: u32, height: u32, threads: usize) -> Vec<(u32, u32, u32)> {
    let total = u64::from(width) * u64::from(height);
    // About 32 pieces per thread, each at least 64 invocations, none longer than a row.
    let want = (threads.max(1) as u64 * 32).max(1);
    let len = total.div_ceil(want).max(64).min(u64::from(width.max(1))) as u32;
    let mut out = Vec::new();
    for y in 0..height {
        let mut x = 0;
        while x < width {
            let end = x.saturating_add(len).min(width);
            out.push((y, x, end));
            x = end;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::pieces;

    #[test]
    fn pieces_cover_the_grid_once_in_order() {
        for (w, h, t) in [
            (640, 480, 2),
            (1000, 1, 4),
            (7, 5, 16),
            (1, 1, 1),
            (64, 2, 8),
        ] {
            let p = pieces(w, h, t);
            let mut next = (0, 0);
            for &(y, x0, x1) in &p {
                assert_eq!((y, x0), next, "{w}x{h}");
                assert!(x1 > x0 && x1 <= w);
                next = if x1 == w { (y + 1, 0) } else { (y, x1) };
            }
            assert_eq!(next, (h, 0));
        }
        assert_eq!(
            pieces(640, 480, 2).len(),
            480,
            "whole rows when there are enough"
        );
        assert!(pieces(100_000, 1, 2).len() >= 64, "a long row is cut");
    }
}
