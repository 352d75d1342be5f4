//! The compile-time study (`lalo bench compile`): what each lowering costs at compile time, per stack size.
//!
//! A *cell* is one lowering (approach and variant) at one stack size `N`. It builds the kernel with a
//! `vec<u32, N>` stack, then times six stages: `lower` (the `lower-locals` pass), `simplify`, `emit-spv`,
//! `emit-wgsl`, `emit-ptx` (lalo's PTX for sm_86) and `emit-native` (structured form, CLIF and Cranelift's
//! compilation to machine code), once as a warm-up and then `runs` times; `total` is the sum of the GPU
//! path's four (lower, simplify, emit-spv, emit-wgsl) per run. It records the IR nodes before lowering, after
//! lowering and after simplify, the SPIR-V words, the WGSL and PTX bytes and the bytes of native code.
//!
//! Where ptxas and nvdisasm are installed (`scripts/setup-ptxas`), the last run's PTX is then assembled once
//! (stage `ptxas`) and the `ptx_*` columns hold what ptxas decided for sm_86: registers, stack frame, spill
//! stores, local (`LDL`/`STL`) and generic (`LD`/`ST`) loads and stores in the SASS, and the occupancy; where
//! LLVM 16 is installed too, the same kernel through lalo's LLVM IR printer, `opt-16` and `llc-16` (stage
//! `llvm-ptxas`) fills the `ptx_llvm_*` columns. Both come after the timed runs, with two more `budget`s
//! between them; a cell whose timed runs finished is not over budget for them (their columns stay empty).
//!
//! # Budget
//!
//! Each cell runs in a child process (`lalo bench cell ...`), which reports every finished stage as a JSON
//! line on its standard output. The cell has `budget` per run: run `k` (k = 0 the warm-up) must finish
//! within `(k + 1) * budget` of the cell's start, else the child is killed and the cell is recorded as
//! over budget, with whatever stages it finished. Larger `N` of the same lowering are then skipped, since
//! they only get worse. [`Worker::Thread`] runs cells in a thread of this process instead (for tests and
//! embedding): a thread cannot be cancelled, so a cell over budget is left running detached, and keeps a
//! core busy until it ends; prefer processes for measurements.
//!
//! # Kernels
//!
//! `raytrace` is [`lalo_raytrace::kernel::traversal_kernel`] with a stack of `N`. A `.lalo` FILE gets its `N`
//! by substitution ([`substitute_size`]): every `vec_fill<L>` in it becomes `vec_fill<N>` (vector lengths
//! appear nowhere else in the text format; they are inferred), so all its vectors have length `N`; where
//! every `vec_fill` has the same `L`, each literal `Lu` (the size as a loop bound or modulus, as in
//! `examples/knn.lalo`) becomes `Nu` too. The file must hold one kernel.

mod kernel;

pub use kernel::*;

use crate::csv::{self, Table};
use crate::stats::Summary;
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::{ptx, spirv, wgsl};
use lalo_ir::{BoundsPolicy, Module};
use lalo_passes::manager::{parse_pipeline, run_pipeline, RunOptions};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

/// The stack sizes of the study.
pub const STACK_SIZES: &[u32] = &[1, 2, 4, 8, 10, 12, 16, 24, 32, 48, 64];

/// The columns of the compile CSV, in order.
pub const COLUMNS: &[&str] = &[
    "kernel",
    "approach",
    "variant",
    "stack",
    "stage",
    "median_ms",
    "min_ms",
    "max_ms",
    "runs",
    "nodes_before",
    "nodes_lowered",
    "nodes_after",
    "spirv_words",
    "wgsl_bytes",
    "native_bytes",
    "ptx_bytes",
    "ptx_registers",
    "ptx_stack_frame_bytes",
    "ptx_spill_store_bytes",
    "ptx_local_loads",
    "ptx_local_stores",
    "ptx_generic_loads",
    "ptx_generic_stores",
    "ptx_occupancy_warps",
    "ptx_llvm_registers",
    "ptx_llvm_stack_frame_bytes",
    "ptx_llvm_spill_store_bytes",
    "ptx_llvm_local_loads",
    "ptx_llvm_local_stores",
    "ptx_llvm_generic_loads",
    "ptx_llvm_generic_stores",
    "ptx_llvm_occupancy_warps",
    "over_budget",
    "status",
    "error",
];

/// A stage of a cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stage {
    /// The `lower-locals` pass.
    Lower,
    /// The `simplify` pass after it.
    Simplify,
    /// SPIR-V emission.
    EmitSpv,
    /// WGSL emission (naga module, validation and text).
    EmitWgsl,
    /// PTX emission for sm_86 (structured form and lalo's PTX printer).
    EmitPtx,
    /// Native code: the structured form, its CLIF and Cranelift's compilation (lalo-native).
    EmitNative,
    /// The sum of the GPU path's four stages ([`Stage::GPU_PATH`]), per run.
    Total,
    /// ptxas and nvdisasm on the last run's PTX, once (where they are installed).
    Ptxas,
    /// The same kernel through LLVM (`opt-16`, `llc-16`), then ptxas and nvdisasm, once (where installed).
    LlvmPtxas,
}

impl Stage {
    /// The stages that are measured every run, in order.
    pub const MEASURED: [Stage; 6] = [
        Stage::Lower,
        Stage::Simplify,
        Stage::EmitSpv,
        Stage::EmitWgsl,
        Stage::EmitPtx,
        Stage::EmitNative,
    ];

    /// The stages [`Stage::Total`] adds up: lowering, simplify and both GPU emitters.
    pub const GPU_PATH: [Stage; 4] = [
        Stage::Lower,
        Stage::Simplify,
        Stage::EmitSpv,
        Stage::EmitWgsl,
    ];

    /// The name in the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Lower => "lower",
            Stage::Simplify => "simplify",
            Stage::EmitSpv => "emit-spv",
            Stage::EmitWgsl => "emit-wgsl",
            Stage::EmitPtx => "emit-ptx",
            Stage::EmitNative => "emit-native",
            Stage::Total => "total",
            Stage::Ptxas => "ptxas",
            Stage::LlvmPtxas => "llvm-ptxas",
        }
    }
}

/// A finished stage, as a cell reports it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageEvent {
    /// 0 for the warm-up, then 1..=runs.
    pub run: u32,
    /// Which stage.
    pub stage: Stage,
    /// Its wall time in milliseconds.
    pub ms: f64,
    /// IR nodes before the stage (passes only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nodes_before: Option<usize>,
    /// IR nodes after the stage (passes only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nodes_after: Option<usize>,
    /// SPIR-V words, WGSL or PTX bytes or native code bytes (emissions only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<usize>,
    /// What ptxas decided (stage `ptxas` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ptx: Option<PtxDecision>,
}

/// What ptxas decided for sm_86 and what nvdisasm lists, as the `ptx_*` columns hold it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PtxDecision {
    /// Registers per thread.
    pub registers: u32,
    /// Stack frame bytes per thread.
    pub stack_frame_bytes: u32,
    /// Spill stores in bytes.
    pub spill_store_bytes: u32,
    /// `LDL` instructions in the SASS.
    pub local_loads: u32,
    /// `STL` instructions in the SASS.
    pub local_stores: u32,
    /// Generic `LD` instructions in the SASS.
    pub generic_loads: u32,
    /// Generic `ST` instructions in the SASS.
    pub generic_stores: u32,
    /// Resident warps per SM in blocks of 64 threads.
    pub occupancy_warps: u32,
}

impl PtxDecision {
    /// The decision of a [`ptx::PtxReport`].
    pub fn of(r: &ptx::PtxReport) -> PtxDecision {
        PtxDecision {
            registers: r.ptxas.registers,
            stack_frame_bytes: r.ptxas.stack_frame_bytes,
            spill_store_bytes: r.ptxas.spill_store_bytes,
            local_loads: r.sass.local_loads,
            local_stores: r.sass.local_stores,
            generic_loads: r.sass.generic_loads,
            generic_stores: r.sass.generic_stores,
            occupancy_warps: r.occupancy.map_or(0, |o| o.warps),
        }
    }
}

/// The architecture of the `ptx_*` columns: the seed's RTX 3070M.
pub const PTX_SM: u32 = 86;

/// What one cell is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CellSpec {
    /// The kernel.
    pub kernel: KernelSource,
    /// The lowering.
    pub lowering: Lowering,
    /// The stack size `N`.
    pub stack: u32,
    /// Timed runs after the warm-up.
    pub runs: u32,
}

/// Runs a cell in this thread: builds the kernel, then a warm-up and `runs` timed runs, reporting each
/// finished stage to `report` as it ends.
pub fn run_cell(spec: &CellSpec, report: &mut dyn FnMut(StageEvent)) -> Result<()> {
    let kernel = spec.kernel.build(spec.stack)?;
    let lower = spec.lowering.lower_pipeline(BoundsPolicy::Restrict);
    let simplify = parse_pipeline("simplify").map_err(|e| anyhow!("{e}"))?;
    let opts = RunOptions::default();
    let mut last_ptx = String::new();
    let mut last_kernel = None;
    let emitted = |run, stage, started: Instant, size| StageEvent {
        run,
        stage,
        ms: started.elapsed().as_secs_f64() * 1e3,
        nodes_before: None,
        nodes_after: None,
        size: Some(size),
        ptx: None,
    };
    for run in 0..=spec.runs {
        let module = Module {
            kernels: vec![kernel.clone()],
        };
        let mut pass = |pipeline, module, stage| -> Result<Module> {
            let (m, t) =
                run_pipeline(pipeline, module, &opts, &mut |_| {}).map_err(|e| anyhow!("{e}"))?;
            let t = &t[0];
            report(StageEvent {
                run,
                stage,
                ms: t.wall.as_secs_f64() * 1e3,
                nodes_before: Some(t.nodes_before),
                nodes_after: Some(t.nodes_after),
                size: None,
                ptx: None,
            });
            Ok(m)
        };
        let lowered = pass(&lower, module, Stage::Lower)?;
        let simplified = pass(&simplify, lowered, Stage::Simplify)?;
        let k = &simplified.kernels[0];

        let started = Instant::now();
        let words =
            spirv::emit(k, &spirv::SpirvOptions::default()).map_err(|e| anyhow!("SPIR-V: {e}"))?;
        report(emitted(run, Stage::EmitSpv, started, words.len()));
        let started = Instant::now();
        let text =
            wgsl::emit(k, &wgsl::WgslOptions::default()).map_err(|e| anyhow!("WGSL: {e}"))?;
        report(emitted(run, Stage::EmitWgsl, started, text.len()));
        let started = Instant::now();
        last_ptx = ptx::emit(
            k,
            &ptx::PtxOptions {
                sm: PTX_SM,
                ..Default::default()
            },
        )
        .map_err(|e| anyhow!("PTX: {e}"))?;
        report(emitted(run, Stage::EmitPtx, started, last_ptx.len()));
        let started = Instant::now();
        let native = lalo_native::NativeKernel::compile(k, &lalo_native::NativeOptions::default())
            .map_err(|e| anyhow!("native: {e}"))?;
        report(emitted(
            run,
            Stage::EmitNative,
            started,
            native.code_bytes(),
        ));
        if run == spec.runs {
            last_kernel = Some(k.clone());
        }
    }
    if ptx::find_ptxas().is_err() || ptx::find_nvdisasm().is_err() {
        return Ok(());
    }
    let started = Instant::now();
    let r = ptx::report(&last_ptx, PTX_SM, None).map_err(|e| anyhow!("ptxas: {e}"))?;
    report(StageEvent {
        ptx: Some(PtxDecision::of(&r)),
        size: None,
        ..emitted(spec.runs, Stage::Ptxas, started, 0)
    });
    if let (Ok(_), Some(k)) = (lalo_backends::llvm::find_tools(), &last_kernel) {
        let started = Instant::now();
        let ll = lalo_backends::llvm::emit(k, BoundsPolicy::Restrict)
            .map_err(|e| anyhow!("LLVM IR: {e}"))?;
        let text = lalo_backends::llvm::to_ptx(&ll, PTX_SM).map_err(|e| anyhow!("LLVM: {e}"))?;
        let r =
            ptx::report(&text, PTX_SM, None).map_err(|e| anyhow!("ptxas on LLVM's PTX: {e}"))?;
        report(StageEvent {
            ptx: Some(PtxDecision::of(&r)),
            size: None,
            ..emitted(spec.runs, Stage::LlvmPtxas, started, 0)
        });
    }
    Ok(())
}

/// The body of the hidden `cell` subcommand: runs a cell and prints one JSON [`StageEvent`] per line.
pub fn cell_main(spec: &CellSpec) -> Result<()> {
    let stdout = std::io::stdout();
    let mut failed = None;
    run_cell(spec, &mut |event| {
        let mut out = stdout.lock();
        let line = serde_json::to_string(&event).expect("a stage event serialises");
        if let Err(e) = writeln!(out, "{line}").and_then(|()| out.flush()) {
            failed.get_or_insert(e);
        }
    })?;
    match failed {
        Some(e) => Err(anyhow!("cannot write to the parent: {e}")),
        None => Ok(()),
    }
}

/// How cells are run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Worker {
    /// In a child process `exe ARGS... cell ...`, killed when over budget.
    Process {
        /// The executable (`lalo` or `lalo-bench`).
        exe: PathBuf,
        /// Arguments before `cell` (`["bench"]` for `lalo`).
        prefix: Vec<String>,
    },
    /// In a thread of this process, left running detached when over budget.
    Thread,
}

impl Worker {
    /// This executable, with `prefix` before the `cell` subcommand.
    pub fn current_exe(prefix: &[&str]) -> Result<Worker> {
        Ok(Worker::Process {
            exe: std::env::current_exe()
                .context("cannot find the running executable to start cells")?,
            prefix: prefix.iter().map(|s| s.to_string()).collect(),
        })
    }
}

/// A compile sweep.
#[derive(Clone, Debug)]
pub struct CompileConfig {
    /// The kernel.
    pub kernel: KernelSource,
    /// The lowerings, in order.
    pub lowerings: Vec<Lowering>,
    /// The stack sizes, in increasing order (a cell over budget skips the larger ones).
    pub stacks: Vec<u32>,
    /// Time per run of a cell.
    pub budget: Duration,
    /// Timed runs per cell after the warm-up.
    pub runs: u32,
    /// How cells are run.
    pub worker: Worker,
}

/// How a cell ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CellStatus {
    /// Every run finished within budget.
    Ok,
    /// Stopped when over budget.
    OverBudget,
    /// Not run: a smaller stack of the same lowering was over budget.
    Skipped,
    /// The cell failed (the message says why).
    Error(String),
}

impl CellStatus {
    /// `ok`, `over-budget`, `skipped` or `error`.
    pub fn name(&self) -> &'static str {
        match self {
            CellStatus::Ok => "ok",
            CellStatus::OverBudget => "over-budget",
            CellStatus::Skipped => "skipped",
            CellStatus::Error(_) => "error",
        }
    }
}

/// What a cell measured.
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// The lowering.
    pub lowering: Lowering,
    /// The stack size.
    pub stack: u32,
    /// Every stage it finished, warm-up included.
    pub events: Vec<StageEvent>,
    /// How it ended.
    pub status: CellStatus,
}

/// One stage of a cell, summarised.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSummary {
    /// Which stage.
    pub stage: Stage,
    /// Times of the timed runs (of the warm-up when no timed run finished the stage); `None` if never.
    pub time: Option<Summary>,
}

impl CellResult {
    /// The times of `stage` per run, timed runs only, or the warm-up's when no timed run has it.
    pub fn samples(&self, stage: Stage) -> Vec<f64> {
        let per_run = |run_ok: &dyn Fn(u32) -> bool| -> Vec<f64> {
            let runs: std::collections::BTreeSet<u32> = self
                .events
                .iter()
                .map(|e| e.run)
                .filter(|&r| run_ok(r))
                .collect();
            runs.into_iter()
                .filter_map(|r| {
                    let of_run = |s: Stage| {
                        self.events
                            .iter()
                            .find(|e| e.run == r && e.stage == s)
                            .map(|e| e.ms)
                    };
                    match stage {
                        Stage::Total => Stage::GPU_PATH
                            .iter()
                            .map(|&s| of_run(s))
                            .sum::<Option<f64>>(),
                        s => of_run(s),
                    }
                })
                .collect()
        };
        let timed = per_run(&|r| r > 0);
        if timed.is_empty() {
            per_run(&|r| r == 0)
        } else {
            timed
        }
    }

    /// The summary of `stage`.
    pub fn summary(&self, stage: Stage) -> Option<Summary> {
        Summary::of(&self.samples(stage))
    }

    fn first(&self, stage: Stage) -> Option<&StageEvent> {
        self.events.iter().find(|e| e.stage == stage)
    }

    /// IR nodes of the source kernel.
    pub fn nodes_before(&self) -> Option<usize> {
        self.first(Stage::Lower).and_then(|e| e.nodes_before)
    }

    /// IR nodes after lowering.
    pub fn nodes_lowered(&self) -> Option<usize> {
        self.first(Stage::Lower).and_then(|e| e.nodes_after)
    }

    /// IR nodes after simplify.
    pub fn nodes_after(&self) -> Option<usize> {
        self.first(Stage::Simplify).and_then(|e| e.nodes_after)
    }

    /// SPIR-V words.
    pub fn spirv_words(&self) -> Option<usize> {
        self.first(Stage::EmitSpv).and_then(|e| e.size)
    }

    /// WGSL bytes.
    pub fn wgsl_bytes(&self) -> Option<usize> {
        self.first(Stage::EmitWgsl).and_then(|e| e.size)
    }

    /// Bytes of native code.
    pub fn native_bytes(&self) -> Option<usize> {
        self.first(Stage::EmitNative).and_then(|e| e.size)
    }

    /// Bytes of the PTX.
    pub fn ptx_bytes(&self) -> Option<usize> {
        self.first(Stage::EmitPtx).and_then(|e| e.size)
    }

    /// What ptxas decided on the LLVM path's PTX, where LLVM and ptxas ran.
    pub fn ptx_llvm(&self) -> Option<PtxDecision> {
        self.first(Stage::LlvmPtxas).and_then(|e| e.ptx)
    }

    /// What ptxas decided, where it ran.
    pub fn ptx(&self) -> Option<PtxDecision> {
        self.first(Stage::Ptxas).and_then(|e| e.ptx)
    }
}

/// Runs the sweep, calling `progress` after each cell.
pub fn sweep(
    cfg: &CompileConfig,
    progress: &mut dyn FnMut(&CellResult),
) -> Result<Vec<CellResult>> {
    if cfg.runs == 0 {
        bail!("--runs must be at least 1");
    }
    let mut results = Vec::new();
    for &lowering in &cfg.lowerings {
        let mut over = false;
        for &stack in &cfg.stacks {
            let result = if over {
                CellResult {
                    lowering,
                    stack,
                    events: Vec::new(),
                    status: CellStatus::Skipped,
                }
            } else {
                let spec = CellSpec {
                    kernel: cfg.kernel.clone(),
                    lowering,
                    stack,
                    runs: cfg.runs,
                };
                let (events, status) = match &cfg.worker {
                    Worker::Process { exe, prefix } => {
                        run_in_process(&spec, exe, prefix, cfg.budget)?
                    }
                    Worker::Thread => run_in_thread(&spec, cfg.budget),
                };
                over = status == CellStatus::OverBudget;
                CellResult {
                    lowering,
                    stack,
                    events,
                    status,
                }
            };
            progress(&result);
            results.push(result);
        }
    }
    Ok(results)
}

/// Messages from a cell's worker to the sweep.
enum Msg {
    Event(StageEvent),
    Done(Result<(), String>),
}

/// Collects events until the worker is done or a run misses its deadline; `true` when over budget.
fn collect(
    rx: &mpsc::Receiver<Msg>,
    runs: u32,
    budget: Duration,
) -> (Vec<StageEvent>, Option<Result<(), String>>) {
    let start = Instant::now();
    let mut events = Vec::new();
    let mut run = 0u32;
    loop {
        let deadline = start + budget.saturating_mul(run + 1);
        let wait = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait) {
            Ok(Msg::Event(e)) => {
                // After the last timed run, two more budgets for ptxas and LLVM.
                if e.stage == Stage::MEASURED[Stage::MEASURED.len() - 1] {
                    run = if e.run >= runs { runs + 2 } else { e.run + 1 };
                }
                events.push(e);
            }
            Ok(Msg::Done(r)) => return (events, Some(r)),
            // Only the extras after the timed runs were left: the cell is done (its worker is stopped).
            Err(RecvTimeoutError::Timeout) if run > runs => {
                return (events, Some(Err(EXTRAS_CUT.into())))
            }
            Err(RecvTimeoutError::Timeout) => return (events, None),
            Err(RecvTimeoutError::Disconnected) => {
                return (
                    events,
                    Some(Err("the cell's worker stopped without a result".into())),
                )
            }
        }
    }
}

/// What [`collect`] reports for a cell whose timed runs finished but whose ptxas or LLVM stage did not.
const EXTRAS_CUT: &str =
    "the ptxas and LLVM stages after the timed runs took more than two budgets";

fn status_of(done: Option<Result<(), String>>) -> CellStatus {
    match done {
        None => CellStatus::OverBudget,
        Some(Err(e)) if e == EXTRAS_CUT => CellStatus::Ok,
        Some(Ok(())) => CellStatus::Ok,
        Some(Err(e)) => CellStatus::Error(e),
    }
}

fn run_in_thread(spec: &CellSpec, budget: Duration) -> (Vec<StageEvent>, CellStatus) {
    let (tx, rx) = mpsc::channel();
    let spec2 = spec.clone();
    // Detached on purpose: an over-budget cell cannot be cancelled, see the module documentation.
    let spawned = std::thread::Builder::new()
        .name(format!("cell {} N={}", spec.lowering, spec.stack))
        .stack_size(64 << 20)
        .spawn(move || {
            let r = run_cell(&spec2, &mut |e| {
                let _ = tx.send(Msg::Event(e));
            });
            let _ = tx.send(Msg::Done(r.map_err(|e| format!("{e:#}"))));
        });
    if let Err(e) = spawned {
        return (
            Vec::new(),
            CellStatus::Error(format!("cannot start a thread: {e}")),
        );
    }
    let (events, done) = collect(&rx, spec.runs, budget);
    (events, status_of(done))
}

fn run_in_process(
    spec: &CellSpec,
    exe: &std::path::Path,
    prefix: &[String],
    budget: Duration,
) -> Result<(Vec<StageEvent>, CellStatus)> {
    let mut cmd = Command::new(exe);
    cmd.args(prefix)
        .arg("cell")
        .arg("--kernel")
        .arg(spec.kernel.arg())
        .arg("--approach")
        .arg(spec.lowering.family())
        .arg("--variant")
        .arg(spec.lowering.variant().unwrap_or("-"))
        .arg("--stack")
        .arg(spec.stack.to_string())
        .arg("--runs")
        .arg(spec.runs.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd
        .spawn()
        .with_context(|| format!("cannot start the cell process `{}`", exe.display()))?;
    let stdout = child.stdout.take().expect("stdout is piped");
    let stderr = child.stderr.take().expect("stderr is piped");
    let (tx, rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            match serde_json::from_str::<StageEvent>(&line) {
                Ok(e) => {
                    if tx.send(Msg::Event(e)).is_err() {
                        break;
                    }
                }
                Err(e) => {
                    let _ = tx.send(Msg::Done(Err(format!(
                        "bad line from the cell process ({e}): {line}"
                    ))));
                    return;
                }
            }
        }
        let _ = tx.send(Msg::Done(Ok(())));
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = std::io::Read::read_to_string(&mut BufReader::new(stderr), &mut s);
        s
    });
    let (events, done) = collect(&rx, spec.runs, budget);
    let cut = matches!(&done, Some(Err(e)) if e == EXTRAS_CUT);
    if done.is_none() || cut {
        // Over budget: kill the cell; its pipes close, which ends both readers.
        let _ = child.kill();
    }
    let exit = child.wait().context("cannot wait for the cell process")?;
    let _ = reader.join();
    let stderr = err_reader.join().unwrap_or_default();
    let status = match done {
        None => CellStatus::OverBudget,
        Some(Err(_)) if cut => CellStatus::Ok,
        Some(Err(e)) => CellStatus::Error(e),
        Some(Ok(())) if exit.success() => CellStatus::Ok,
        Some(Ok(())) => {
            let msg = stderr.trim().trim_start_matches("error: ");
            CellStatus::Error(if msg.is_empty() {
                format!("the cell process failed ({exit})")
            } else {
                msg.to_string()
            })
        }
    };
    Ok((events, status))
}

/// The CSV table of a sweep: one row per cell and stage (`total` included), in [`COLUMNS`] order.
pub fn table(kernel: &KernelSource, results: &[CellResult]) -> Table {
    let mut t = Table::new(COLUMNS);
    let name = kernel.name();
    for r in results {
        let (p, l) = (r.ptx(), r.ptx_llvm());
        for stage in
            Stage::MEASURED
                .iter()
                .copied()
                .chain([Stage::Total, Stage::Ptxas, Stage::LlvmPtxas])
        {
            let s = r.summary(stage);
            if matches!(stage, Stage::Ptxas | Stage::LlvmPtxas) && s.is_none() {
                continue;
            }
            t.push(vec![
                name.clone(),
                r.lowering.family().to_string(),
                r.lowering.variant().unwrap_or("-").to_string(),
                r.stack.to_string(),
                stage.name().to_string(),
                csv::float(s.map(|s| s.median)),
                csv::float(s.map(|s| s.min)),
                csv::float(s.map(|s| s.max)),
                s.map_or(0, |s| s.runs).to_string(),
                csv::int(r.nodes_before()),
                csv::int(r.nodes_lowered()),
                csv::int(r.nodes_after()),
                csv::int(r.spirv_words()),
                csv::int(r.wgsl_bytes()),
                csv::int(r.native_bytes()),
                csv::int(r.ptx_bytes()),
                csv::int(p.map(|p| p.registers)),
                csv::int(p.map(|p| p.stack_frame_bytes)),
                csv::int(p.map(|p| p.spill_store_bytes)),
                csv::int(p.map(|p| p.local_loads)),
                csv::int(p.map(|p| p.local_stores)),
                csv::int(p.map(|p| p.generic_loads)),
                csv::int(p.map(|p| p.generic_stores)),
                csv::int(p.map(|p| p.occupancy_warps)),
                csv::int(l.map(|p| p.registers)),
                csv::int(l.map(|p| p.stack_frame_bytes)),
                csv::int(l.map(|p| p.spill_store_bytes)),
                csv::int(l.map(|p| p.local_loads)),
                csv::int(l.map(|p| p.local_stores)),
                csv::int(l.map(|p| p.generic_loads)),
                csv::int(l.map(|p| p.generic_stores)),
                csv::int(l.map(|p| p.occupancy_warps)),
                matches!(r.status, CellStatus::OverBudget | CellStatus::Skipped).to_string(),
                r.status.name().to_string(),
                match &r.status {
                    CellStatus::Error(e) => e.lines().next().unwrap_or("").to_string(),
                    _ => String::new(),
                },
            ]);
        }
    }
    t
}

fn ms(s: Option<Summary>) -> String {
    s.map_or("-".into(), |s| format!("{:.3}", s.median))
}

/// A readable table of a sweep: one line per cell with the median of each stage.
pub fn format_results(results: &[CellResult]) -> String {
    let width = results
        .iter()
        .map(|r| r.lowering.to_string().len())
        .chain([8])
        .max()
        .unwrap_or(8);
    let mut out = format!(
        "{:<width$} {:>4} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11} {:>10} {:>8} {:>8} {:>8} {:>8} {:>8}  status\n",
        "lowering",
        "N",
        "lower ms",
        "simplify",
        "emit-spv",
        "emit-wgsl",
        "emit-ptx",
        "emit-native",
        "total",
        "nodes",
        "after",
        "words",
        "wgsl B",
        "ptx regs"
    );
    for r in results {
        let opt = |v: Option<usize>| v.map_or("-".into(), |v| v.to_string());
        out.push_str(&format!(
            "{:<width$} {:>4} {:>10} {:>10} {:>10} {:>10} {:>10} {:>11} {:>10} {:>8} {:>8} {:>8} {:>8} {:>8}  {}\n",
            r.lowering.to_string(),
            r.stack,
            ms(r.summary(Stage::Lower)),
            ms(r.summary(Stage::Simplify)),
            ms(r.summary(Stage::EmitSpv)),
            ms(r.summary(Stage::EmitWgsl)),
            ms(r.summary(Stage::EmitPtx)),
            ms(r.summary(Stage::EmitNative)),
            ms(r.summary(Stage::Total)),
            opt(r.nodes_before()),
            opt(r.nodes_after()),
            opt(r.spirv_words()),
            opt(r.wgsl_bytes()),
            opt(r.ptx().map(|p| p.registers as usize)),
            match &r.status {
                CellStatus::Error(e) => format!("error: {}", e.lines().next().unwrap_or("")),
                s => s.name().to_string(),
            }
        ));
    }
    out
}
