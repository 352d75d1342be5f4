//! The reference interpreter: runs a kernel over its grid, bit-exact IEEE binary32.
//!
//! A run compiles the kernel once into a node form (parameters folded, last uses of variables marked, see
//! `node_form`), then evaluates it once per invocation (`machine`). Large grids run in parallel over chunks of
//! invocations; the outputs and the error reported (that of the first failing invocation in linear order)
//! are the same as in a sequential run. Kernels with a scratch buffer always run sequentially, in linear
//! invocation order, sharing one scratch buffer (offsets are absolute).

mod machine;
mod node_form;
mod value;

use crate::inputs::{check_inputs, BufferData, InputError, Inputs};
use lalo_ir::{BoundsPolicy, ExprId, Kernel, Span};
use rayon::prelude::*;
use std::fmt;

/// Default fuel: loop iterations allowed per invocation.
pub const DEFAULT_FUEL: u64 = 16_777_216;

/// Grids with fewer invocations run sequentially: threads would cost more than they save.
const PARALLEL_MIN_INVOCATIONS: usize = 1024;

/// How to run a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct InterpOptions {
    /// `while` iterations allowed per invocation, over all loops together.
    pub fuel: u64,
    /// What an out-of-range `vec_index` / `vec_write` does.
    pub bounds: BoundsPolicy,
    /// Worker threads: 0 uses rayon's global pool, 1 runs sequentially, n > 1 uses a pool of n.
    pub threads: usize,
}

impl Default for InterpOptions {
    fn default() -> Self {
        InterpOptions {
            fuel: DEFAULT_FUEL,
            bounds: BoundsPolicy::Restrict,
            threads: 0,
        }
    }
}

/// Why a run failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum InterpError {
    /// The inputs do not fit the kernel.
    Inputs(InputError),
    /// An invocation ran more `while` iterations than its fuel allows.
    FuelExhausted {
        /// The kernel.
        kernel: String,
        /// The state variable of the loop that ran out.
        loop_var: String,
        /// The loop's source position.
        span: Span,
        /// The invocation, `(x, y)`.
        invocation: (u32, u32),
        /// The fuel it had.
        fuel: u64,
    },
    /// An out-of-range vector access under [`BoundsPolicy::Unchecked`].
    VecOutOfRange {
        /// The kernel.
        kernel: String,
        /// `vec_index` or `vec_write`.
        op: &'static str,
        /// The index used.
        index: u32,
        /// The vector's length.
        len: u32,
        /// The access's source position.
        span: Span,
        /// The invocation, `(x, y)`.
        invocation: (u32, u32),
    },
    /// A scratch access outside the scratch buffer.
    ScratchOutOfRange {
        /// The kernel.
        kernel: String,
        /// `scratch_load` or `scratch_store`.
        op: &'static str,
        /// The element offset used.
        offset: u32,
        /// The scratch buffer's length in elements.
        len: u64,
        /// The access's source position.
        span: Span,
        /// The invocation, `(x, y)`.
        invocation: (u32, u32),
    },
    /// The kernel is malformed (a verifier would have rejected it): e.g. an operand of the wrong type.
    Internal {
        /// The kernel.
        kernel: String,
        /// What went wrong.
        message: String,
        /// The offending node's source position.
        span: Span,
        /// The invocation, if the problem showed while running one.
        invocation: Option<(u32, u32)>,
    },
}

/// ` at LINE:COL`, or nothing for a node without a source position.
struct At(Span);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_unknown() {
            Ok(())
        } else {
            write!(f, " at {}", self.0)
        }
    }
}

impl fmt::Display for InterpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InterpError::Inputs(e) => write!(f, "{e}"),
            InterpError::FuelExhausted {
                kernel,
                loop_var,
                span,
                invocation: (x, y),
                fuel,
            } => write!(
                f,
                "loop fuel ({fuel} iterations) exhausted in `while {loop_var}`{}, invocation ({x}, {y}) \
                 of kernel `{kernel}`",
                At(*span)
            ),
            InterpError::VecOutOfRange {
                kernel,
                op,
                index,
                len,
                span,
                invocation: (x, y),
            } => write!(
                f,
                "{op}{} with index {index} on a vec of {len} elements (bounds policy `unchecked`), \
                 invocation ({x}, {y}) of kernel `{kernel}`",
                At(*span)
            ),
            InterpError::ScratchOutOfRange {
                kernel,
                op,
                offset,
                len,
                span,
                invocation: (x, y),
            } => write!(
                f,
                "{op}{} at offset {offset}, outside the scratch buffer of {len} elements, \
                 invocation ({x}, {y}) of kernel `{kernel}`",
                At(*span)
            ),
            InterpError::Internal {
                kernel,
                message,
                span,
                invocation,
            } => {
                write!(f, "malformed kernel `{kernel}`{}", At(*span))?;
                if let Some((x, y)) = invocation {
                    write!(f, ", invocation ({x}, {y})")?;
                }
                write!(f, ": {message} (was the kernel verified?)")
            }
        }
    }
}

impl std::error::Error for InterpError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            InterpError::Inputs(e) => Some(e),
            _ => None,
        }
    }
}

impl From<InputError> for InterpError {
    fn from(e: InputError) -> Self {
        InterpError::Inputs(e)
    }
}

/// A failure inside the evaluator, before the kernel and invocation are attached.
#[derive(Debug)]
pub(crate) struct Fault {
    src: ExprId,
    kind: FaultKind,
}

#[derive(Debug)]
pub(crate) enum FaultKind {
    Fuel {
        state: u32,
    },
    VecOutOfRange {
        op: &'static str,
        index: u32,
        len: u32,
    },
    ScratchOutOfRange {
        op: &'static str,
        offset: u32,
        len: u64,
    },
    Internal(String),
}

impl Fault {
    pub(crate) fn internal(src: ExprId, message: String) -> Fault {
        Fault {
            src,
            kind: FaultKind::Internal(message),
        }
    }

    fn into_error(self, k: &Kernel, invocation: Option<(u32, u32)>, fuel: u64) -> InterpError {
        let kernel = k.name.clone();
        let span = k.span(self.src);
        let inv = invocation.unwrap_or_default();
        match self.kind {
            FaultKind::Fuel { state } => InterpError::FuelExhausted {
                kernel,
                loop_var: k
                    .vars
                    .get(lalo_ir::VarId::from_index(state as usize))
                    .map_or_else(|| "?".to_owned(), |v| v.name.clone()),
                span,
                invocation: inv,
                fuel,
            },
            FaultKind::VecOutOfRange { op, index, len } => InterpError::VecOutOfRange {
                kernel,
                op,
                index,
                len,
                span,
                invocation: inv,
            },
            FaultKind::ScratchOutOfRange { op, offset, len } => InterpError::ScratchOutOfRange {
                kernel,
                op,
                offset,
                len,
                span,
                invocation: inv,
            },
            FaultKind::Internal(message) => InterpError::Internal {
                kernel,
                message,
                span,
                invocation,
            },
        }
    }
}

/// Runs `k` once per point of `inputs.grid` and returns its output buffers in declaration order.
///
/// Each output holds `width * height` elements; invocation `(x, y)` writes element `y * width + x`.
pub fn run_kernel(
    k: &Kernel,
    inputs: &Inputs,
    opts: &InterpOptions,
) -> Result<Vec<BufferData>, InterpError> {
    check_inputs(k, inputs)?;
    let lens: Vec<u32> = inputs.buffers.iter().map(|b| b.len() as u32).collect();
    let prog = node_form::compile(k, &inputs.params, inputs.grid, &lens)
        .map_err(|f| f.into_error(k, None, opts.fuel))?;
    let var_names: Vec<String> = k.vars.iter().map(|(_, v)| v.name.clone()).collect();
    let (width, height) = inputs.grid;
    let total = width as usize * height as usize;
    // Invocations with scratch run one after another: one workgroup's memory serves every workgroup (each
    // invocation writes a word before it reads it, and only its own).
    let scratch_words = k.scratch.map_or(0, |s| match s.layout {
        lalo_ir::ScratchLayout::Workgroup => (s.workgroup_bytes() / 4) as usize,
        _ => total * s.per_invocation as usize,
    });
    let outs = k.outputs.len();

    // Runs invocations `range` (linear indices) on one thread into `words` (interleaved outputs).
    let run_range = |range: std::ops::Range<usize>, scratch_words: usize| {
        let mut m = machine::Machine::new(
            &prog,
            &var_names,
            &inputs.buffers,
            opts.bounds,
            opts.fuel,
            scratch_words,
        );
        let mut words = Vec::with_capacity(range.len() * outs);
        for i in range {
            let gid = ((i % width as usize) as u32, (i / width as usize) as u32);
            let v = m
                .invoke(gid)
                .map_err(|f| f.into_error(k, Some(gid), opts.fuel))?;
            push_outputs(k, &v, gid, &mut words)?;
        }
        Ok::<_, InterpError>(words)
    };

    let threads = match opts.threads {
        0 => rayon::current_num_threads(),
        n => n,
    };
    let words = if k.scratch.is_some() || threads <= 1 || total < PARALLEL_MIN_INVOCATIONS {
        run_range(0..total, scratch_words)?
    } else {
        let chunk = total.div_ceil(threads * 8).max(64);
        let run_all = || {
            (0..total.div_ceil(chunk))
                .into_par_iter()
                .map(|c| run_range(c * chunk..((c + 1) * chunk).min(total), 0))
                .collect::<Vec<_>>()
        };
        let chunks = if opts.threads > 1 {
            match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                Ok(pool) => pool.install(run_all),
                Err(_) => run_all(),
            }
        } else {
            run_all()
        };
        // Chunks are in invocation order, so the first error is the sequential run's error.
        let mut words = Vec::with_capacity(total * outs);
        for c in chunks {
            words.extend(c?);
        }
        words
    };

    Ok(k.outputs
        .iter()
        .enumerate()
        .map(|(j, o)| BufferData {
            elem: o.elem,
            words: words.iter().skip(j).step_by(outs).copied().collect(),
        })
        .collect())
}

/// Appends one invocation's output words, checking the body's value against the declared outputs.
fn push_outputs(
    k: &Kernel,
    v: &value::Value,
    gid: (u32, u32),
    words: &mut Vec<u32>,
) -> Result<(), InterpError> {
    let bad = |message: String| InterpError::Internal {
        kernel: k.name.clone(),
        message,
        span: k.span(k.body),
        invocation: Some(gid),
    };
    let one = |v: &value::Value, o: &lalo_ir::Output| {
        machine::output_word(v, o.elem).ok_or_else(|| {
            bad(format!(
                "output `{}` is {}, but the body yields a {}",
                o.name,
                o.elem,
                v.type_name()
            ))
        })
    };
    match (&k.outputs[..], v) {
        ([o], v) => words.push(one(v, o)?),
        (outs, value::Value::Tuple(xs)) if xs.len() == outs.len() => {
            for (o, x) in outs.iter().zip(xs.iter()) {
                words.push(one(x, o)?);
            }
        }
        (outs, v) => {
            return Err(bad(format!(
                "the kernel declares {} outputs, so the body must yield a {}-tuple, not a {}",
                outs.len(),
                outs.len(),
                v.type_name()
            )))
        }
    }
    Ok(())
}
