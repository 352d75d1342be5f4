//! Every target in one list, as lowerings are in `LOWERINGS`: the command line, `lalo bench`, the render
//! pipeline and the viewer choose from [`TARGETS`] and print its names. A target is one file here behind
//! [`Target`]; adding one touches its file and one entry of the list.

#[cfg(feature = "cuda")]
mod cuda;
mod interp;
#[cfg(feature = "native")]
mod native;
mod simt;
mod vulkan;

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::simt::SimtRun;
use lalo_ir::Kernel;

pub use lalo_backends::target::{
    Device, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo, TargetRun,
};

#[cfg(feature = "cuda")]
pub use cuda::CUDA;
pub use interp::INTERP;
#[cfg(feature = "native")]
pub use native::NATIVE;
pub use simt::SIMT;
pub use vulkan::{SPV, WGSL};

/// Every target of this build, in the order of `--help` and of tables.
pub static TARGETS: &[&dyn Target] = &[
    &WGSL,
    &SPV,
    &INTERP,
    #[cfg(feature = "native")]
    &NATIVE,
    &SIMT,
    #[cfg(feature = "cuda")]
    &CUDA,
];

/// Targets this build leaves out, with the cargo feature that brings each in (they cost build time
/// the main job does not need).
pub static LEFT_OUT: &[(&str, &str)] = &[
    #[cfg(not(feature = "native"))]
    ("native", "native"),
    #[cfg(not(feature = "cuda"))]
    ("cuda", "cuda"),
];

/// The target called `name`.
pub fn by_name(name: &str) -> Option<&'static dyn Target> {
    TARGETS.iter().copied().find(|t| t.info().name == name)
}

/// The names of every target, in order.
pub fn names() -> Vec<&'static str> {
    TARGETS.iter().map(|t| t.info().name).collect()
}

/// The target called `name`, or an error that lists the known ones (or names the feature it needs).
pub fn find(name: &str) -> Result<&'static dyn Target, TargetError> {
    if let Some((_, feature)) = LEFT_OUT.iter().find(|(n, _)| *n == name) {
        return Err(format!(
            "target `{name}` is not in this build; build lalo with `--features {feature}`"
        )
        .into());
    }
    by_name(name)
        .ok_or_else(|| format!("unknown target `{name}`; known: {}", names().join(", ")).into())
}

/// `k` with loop fuel compiled in when `fuel` is given (compiled targets: no per-invocation budget to
/// count, so every loop is bounded and the runtime checks the flag the pass adds).
fn fuelled(k: &Kernel, fuel: Option<u64>) -> Kernel {
    match fuel {
        Some(n) => lalo_passes::fuel::add_loop_fuel(k, u32::try_from(n).unwrap_or(u32::MAX)),
        None => k.clone(),
    }
}

/// One run of an interpreting target: the outputs and, for the SIMT model, its counters.
type InterpretedRun = (Vec<BufferData>, Option<SimtRun>);

/// A kernel prepared for a target that interprets it on every run (nothing is compiled), with the
/// target's options `O`.
struct Interpreted<O> {
    kernel: Kernel,
    opts: O,
    /// Runs the kernel once.
    run: fn(&Kernel, &Inputs, &O) -> Result<InterpretedRun, String>,
    /// The device line of the run's record.
    device: fn(&O) -> String,
}

impl<O> Prepared for Interpreted<O> {
    fn compile_ms(&self) -> f64 {
        0.0
    }

    fn run(&self, inputs: &Inputs, o: &RunOptions) -> Result<TargetRun, TargetError> {
        let ((outputs, simt), times) = timed(o.warmup, o.repeats, || {
            (self.run)(&self.kernel, inputs, &self.opts)
        })?;
        Ok(TargetRun {
            outputs,
            time_ms: lalo_backends::gpu::Stats::of(&times),
            runs: times.len() as u32,
            timing: "wall",
            device: (self.device)(&self.opts),
            phases_ms: Vec::new(),
            simt,
        })
    }
}

/// Wall-clock runs of `f`: `warmup` untimed, then `repeats` (at least one) timed; the last result and the
/// times in milliseconds.
fn timed<T, E>(
    warmup: u32,
    repeats: u32,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<(T, Vec<f64>), E> {
    for _ in 0..warmup {
        f()?;
    }
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..repeats.max(1) {
        let t = std::time::Instant::now();
        last = Some(f()?);
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok((last.expect("at least one run"), times))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_is_found_by_its_name_and_a_left_out_one_names_its_feature() {
        for t in TARGETS {
            assert_eq!(find(t.info().name).unwrap().info().name, t.info().name);
        }
        for (name, feature) in LEFT_OUT {
            assert!(by_name(name).is_none());
            let e = find(name)
                .map(|_| ())
                .expect_err("a left-out target is an error")
                .to_string();
            assert!(e.contains(&format!("--features {feature}")), "{e}");
        }
        assert_eq!(
            TARGETS.len() + LEFT_OUT.len(),
            6,
            "wgsl, spv, interp, native, simt and cuda"
        );
        let e = find("ptx").map(|_| ()).expect_err("unknown").to_string();
        assert!(
            e.starts_with("unknown target `ptx`; known: wgsl, spv"),
            "{e}"
        );
    }
}
