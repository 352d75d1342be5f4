//! What the pass tests share: running a kernel on the interpreter and observing its outputs bit for bit.

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpError, InterpOptions};
use lalo_ir::Kernel;

/// `k` on the interpreter, on one thread (so a failing run names the same invocation each time).
pub fn run(k: &Kernel, inputs: &Inputs) -> Result<Vec<BufferData>, InterpError> {
    let opts = InterpOptions {
        threads: 1,
        ..InterpOptions::default()
    };
    run_kernel(k, inputs, &opts)
}

/// Outputs as raw words (NaN payloads compared bit for bit), errors by their message.
pub fn observe(r: Result<Vec<BufferData>, InterpError>) -> Result<Vec<Vec<u32>>, String> {
    r.map(|bufs| bufs.into_iter().map(|b| b.words).collect())
        .map_err(|e| format!("{e:?}"))
}
