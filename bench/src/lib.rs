//! lalo's benchmarks: the compile-time sweep, the render sweep with CPU peers, their CSV files and figures.
//!
//! - [`accelerate`]: the simplifier alone (lalo's, or the model of Accelerate's and its ablations) on
//!   acc-bvh's nested-tuple stack, with work counts and fitted growth.
//! - [`compile_time`]: the compile-time study: lowering, simplify and the emissions per approach, variant
//!   and stack size, each cell run in a child process under a time budget.
//! - [`ptx`]: what NVIDIA's `ptxas` does with each lowering: registers, spills, local memory and the SASS by
//!   kind, per kernel, lowering, stack size and architecture (no GPU needed).
//! - [`render`]: run time and error against the f64 reference per approach, variant, backend, stack size
//!   and BVH builder, on lavapipe or whatever adapter is chosen.
//! - [`auto`]: what `--approach auto` chooses per kernel, size and target, with every candidate's cost.
//! - [`costs`]: the cost table of `--approach auto`, measured on its probe kernels.
//! - [`run`]: run time of a kernel per lowering, size and backend, on the same inputs, checked against
//!   the interpreter.
//! - [`peers`]: primary-ray closest-hit throughput of the `bvh` and `obvhs` crates and of lalo's own f64
//!   reference renderer, on the same rays.
//! - [`plot`]: the figures of the studies in `paper/`, drawn with plotters from the CSV files (their
//!   Markdown tables are `paper/tools/tables.py`'s).
//! - [`cli`]: the `lalo bench` subcommands.
//! - [`csv`], [`schema`] and [`stats`]: the tables' CSV reader and writer, the render CSV's columns, and
//!   the median and range of repeated runs.

pub mod accelerate;
pub mod auto;
pub mod cli;
pub mod compile_time;
pub mod costs;
pub mod csv;
pub mod peers;
pub mod plot;
pub mod ptx;
pub mod render;
pub mod run;
pub mod schema;
pub mod stats;
