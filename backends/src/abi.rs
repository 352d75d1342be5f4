//! What every runtime reads back the same way: the fuel flag of a kernel compiled with `add-loop-fuel`.

use crate::inputs::BufferData;
use lalo_ir::abi::fuel_output;
use lalo_ir::Kernel;

pub use lalo_ir::abi::FUEL_OUTPUT;

/// An invocation of a fuelled kernel stopped a loop at its iteration limit.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("loop fuel exhausted at invocation ({}, {}) of kernel `{kernel}` ({count} invocations flagged)", .invocation.0, .invocation.1)]
pub struct FuelExhausted {
    /// The kernel.
    pub kernel: String,
    /// The first flagged invocation in linear order, `(x, y)`.
    pub invocation: (u32, u32),
    /// How many invocations were flagged.
    pub count: u64,
}

/// Fails when `k`'s fuel output (if it has one) flags an invocation of a grid `width` wide.
pub fn check_fuel(k: &Kernel, outputs: &[BufferData], width: u32) -> Result<(), FuelExhausted> {
    let Some(i) = fuel_output(k) else {
        return Ok(());
    };
    let words = &outputs[i].words;
    let Some(first) = words.iter().position(|&w| w != 0) else {
        return Ok(());
    };
    let width = width.max(1) as usize;
    Err(FuelExhausted {
        kernel: k.name.clone(),
        invocation: ((first % width) as u32, (first / width) as u32),
        count: words.iter().filter(|&&w| w != 0).count() as u64,
    })
}
