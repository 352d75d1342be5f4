//! The contract between kernels and every runtime that is not a language rule: names of outputs that a
//! pass adds and a runtime reads back.

use crate::{Kernel, Scalar};

/// The output `add-loop-fuel` adds: 1 where an invocation stopped a loop at its iteration limit, else 0.
pub const FUEL_OUTPUT: &str = "fuel_exhausted";

/// The position of `k`'s fuel flag among its outputs, if it has one (a `u32` output named [`FUEL_OUTPUT`]).
pub fn fuel_output(k: &Kernel) -> Option<usize> {
    k.outputs
        .iter()
        .position(|o| o.name == FUEL_OUTPUT && o.elem == Scalar::U32)
}
