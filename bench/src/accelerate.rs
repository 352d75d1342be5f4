//! `lalo bench compile --simplifier S --stack-element E`: the simplifier's cost on the seed's own stack.
//!
//! A *cell* is one simplifier at one stack size `N`. The kernel is built with acc-bvh's nested-tuple stack
//! (`lower-pile`): `--stack-element index` is [`lalo_raytrace::kernel::traversal_kernel`] (or a `.lalo`
//! file) with its `vec<u32, N>` lowered to a pile of node indices; `node` is
//! [`lalo_raytrace::kernel::node_record::node_stack_kernel`], whose pile holds whole 9-scalar node records, as
//! acc-bvh's did. Then the simplifier alone is timed, once as a warm-up and `runs` times, and its work
//! counted: `inlines` (lets inlined by shrink, or lalo's inlinings), `rebuilds` (nodes built by
//! substitution and re-indexing; the model only) and the term's size before and after.
//!
//! Cells run in child processes under the budget of [`crate::compile`] (run `k` must end within
//! `(k + 1) * budget`), larger `N` of an over-budget simplifier are skipped, and a growth exponent is fitted
//! per simplifier: least squares of `ln time` and of `ln rebuilds` against `ln N` over the cells that ran
//! with `N >= 2`, and the ratio per step of `N` (least squares of `ln time` against `N`), which is what an
//! exponential shows. With `LALO_ACC_SIMPLIFY` naming the `acc-simplify` executable (Accelerate 1.3's own
//! `simplifyFun` on acc-bvh's kernel, optional), its time at the same `N` is measured in the same run and
//! printed beside the model's.

use crate::compile_time::KernelSource;
use crate::csv::Table;
use anyhow::{anyhow, bail, Context, Result};
use lalo_ir::{Kernel, Module};
use lalo_passes::accelerate::{self, ModelOptions, Sharing, Stop, Substitution, Uses};
use lalo_passes::manager::{parse_pipeline, run_pipeline, RunOptions};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::{Duration, Instant};

/// The simplifiers a sweep can compare: lalo's, the model of Accelerate's, and the model with one
/// ingredient changed.
pub const SIMPLIFIERS: &[&str] = &[
    "lalo",
    "accelerate",
    "accelerate-no-sharing",
    "accelerate-no-split",
    "accelerate-batched",
    "accelerate-cached-uses",
    "accelerate-cse",
    "accelerate-stop-neither",
];

/// The model's configuration for a simplifier name; `None` for `lalo`.
pub fn model_options(name: &str) -> Result<Option<ModelOptions>> {
    let a = ModelOptions::ACCELERATE;
    Ok(Some(match name {
        "lalo" => return Ok(None),
        "accelerate" => a,
        "accelerate-no-sharing" => ModelOptions {
            sharing: Sharing::None,
            ..a
        },
        "accelerate-no-split" => ModelOptions { split: false, ..a },
        "accelerate-batched" => ModelOptions {
            substitution: Substitution::Batched,
            ..a
        },
        "accelerate-cached-uses" => ModelOptions {
            uses: Uses::Cached,
            ..a
        },
        "accelerate-cse" => ModelOptions {
            sharing: Sharing::Cse,
            ..a
        },
        "accelerate-stop-neither" => ModelOptions {
            stop: Stop::Neither,
            ..a
        },
        other => bail!(
            "unknown simplifier `{other}` (expected all or one of {})",
            SIMPLIFIERS.join(", ")
        ),
    }))
}

/// What the stack holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Element {
    /// Node indices (lalo's kernel, `m = 1`).
    Index,
    /// Whole node records (acc-bvh's, `m = 9`).
    Node,
}

impl Element {
    /// Parses `index` or `node`.
    pub fn parse(s: &str) -> Result<Element> {
        match s {
            "index" => Ok(Element::Index),
            "node" => Ok(Element::Node),
            other => bail!("unknown stack element `{other}` (expected index or node)"),
        }
    }

    /// `index` or `node`.
    pub fn name(self) -> &'static str {
        match self {
            Element::Index => "index",
            Element::Node => "node",
        }
    }
}

/// The kernel of a cell, with its stack as acc-bvh's pile, ready for the simplifier.
pub fn build(kernel: &KernelSource, element: Element, n: u32) -> Result<Kernel> {
    let k = match (element, kernel) {
        (Element::Node, KernelSource::Raytrace) => {
            return lalo_raytrace::kernel::node_record::node_stack_kernel(n)
        }
        (Element::Node, KernelSource::File(_)) => {
            bail!("--stack-element node applies to --kernel raytrace only")
        }
        (Element::Index, KernelSource::Raytrace) => {
            lalo_raytrace::kernel::traversal_kernel(&lalo_raytrace::kernel::KernelConfig::new(n))?
        }
        (Element::Index, KernelSource::File(_)) => kernel.build(n)?,
        (_, KernelSource::RaytraceRecords | KernelSource::RaytraceWide) => bail!(
            "the Accelerate model takes --kernel raytrace; its --stack-element node is the seed's pile of \
             records"
        ),
    };
    let lower = parse_pipeline("lower-pile").map_err(|e| anyhow!("{e}"))?;
    let (m, _) = run_pipeline(
        &lower,
        Module { kernels: vec![k] },
        &RunOptions::default(),
        &mut |_| {},
    )
    .map_err(|e| anyhow!("{e}"))?;
    Ok(m.kernels.into_iter().next().expect("one kernel"))
}

/// One run of a cell, as the child reports it. A count that was not measured is `None` (an empty CSV cell).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunEvent {
    /// 0 is the warm-up.
    pub run: u32,
    /// Simplifier time.
    pub ms: f64,
    /// Lets inlined.
    pub inlines: Option<u64>,
    /// Nodes rebuilt by substitution (the model only).
    pub rebuilds: Option<u64>,
    /// Term size before (after sharing recovery, for the model) and after.
    pub size_in: Option<u64>,
    /// Term size after.
    pub size_out: Option<u64>,
    /// Simplify-and-shrink rounds.
    pub iterations: Option<u32>,
}

/// Runs a cell here, reporting each run.
pub fn run_cell(
    kernel: &KernelSource,
    element: Element,
    simplifier: &str,
    n: u32,
    runs: u32,
    report: &mut dyn FnMut(RunEvent),
) -> Result<()> {
    let k = build(kernel, element, n)?;
    let model = model_options(simplifier)?;
    for run in 0..=runs {
        let event = match &model {
            Some(opts) => {
                let t = Instant::now();
                let (_, w) = accelerate::simplify_kernel(&k, opts).map_err(|e| anyhow!("{e}"))?;
                RunEvent {
                    run,
                    ms: t.elapsed().as_secs_f64() * 1e3,
                    inlines: Some(w.inlines),
                    rebuilds: Some(w.rebuilds),
                    size_in: Some(w.size_in),
                    size_out: Some(w.size_out),
                    iterations: Some(w.iterations),
                }
            }
            None => {
                let t = Instant::now();
                let (out, r) =
                    lalo_passes::simplify::simplify_kernel(k.clone(), &Default::default())
                        .map_err(|e| anyhow!("{e}"))?;
                let ms = t.elapsed().as_secs_f64() * 1e3;
                RunEvent {
                    run,
                    ms,
                    inlines: Some(r.counts.inline),
                    rebuilds: None,
                    size_in: Some(k.reachable_nodes() as u64),
                    size_out: Some(out.reachable_nodes() as u64),
                    iterations: Some(r.iterations),
                }
            }
        };
        report(event);
    }
    Ok(())
}

/// The body of the hidden `model-cell` subcommand: one JSON [`RunEvent`] per line.
pub fn cell_main(kernel: &str, element: &str, simplifier: &str, n: u32, runs: u32) -> Result<()> {
    let stdout = std::io::stdout();
    run_cell(
        &KernelSource::parse(kernel),
        Element::parse(element)?,
        simplifier,
        n,
        runs,
        &mut |e| {
            let mut out = stdout.lock();
            let _ = writeln!(out, "{}", serde_json::to_string(&e).expect("serialises"));
            let _ = out.flush();
        },
    )
}

/// A sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The kernel.
    pub kernel: KernelSource,
    /// What the stack holds.
    pub element: Element,
    /// Simplifier names.
    pub simplifiers: Vec<String>,
    /// Stack sizes, increasing.
    pub stacks: Vec<u32>,
    /// Per run of a cell.
    pub budget: Duration,
    /// Timed runs after the warm-up.
    pub runs: u32,
    /// This executable and the arguments before `model-cell`.
    pub exe: PathBuf,
    /// Arguments before `model-cell`.
    pub prefix: Vec<String>,
}

/// One cell's outcome.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Simplifier name.
    pub simplifier: String,
    /// Stack size.
    pub stack: u32,
    /// `ok`, `over-budget`, `skipped` or `error`.
    pub status: String,
    /// The error, if any.
    pub error: String,
    /// Timed runs (the warm-up excluded).
    pub runs: Vec<RunEvent>,
}

impl Cell {
    /// Median, min and max of the timed runs.
    pub fn ms(&self) -> Option<(f64, f64, f64)> {
        if self.runs.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.runs.iter().map(|r| r.ms).collect();
        v.sort_by(f64::total_cmp);
        Some((v[v.len() / 2], v[0], v[v.len() - 1]))
    }
}

/// Runs every cell, smaller `N` first per simplifier.
pub fn sweep(s: &Sweep, progress: &mut dyn FnMut(&Cell)) -> Result<Vec<Cell>> {
    let mut cells = Vec::new();
    for simp in &s.simplifiers {
        model_options(simp)?;
        let mut stopped = false;
        for &n in &s.stacks {
            let cell = if stopped {
                Cell {
                    simplifier: simp.clone(),
                    stack: n,
                    status: "skipped".into(),
                    error: String::new(),
                    runs: Vec::new(),
                }
            } else {
                run_child(s, simp, n)?
            };
            stopped |= cell.status != "ok";
            progress(&cell);
            cells.push(cell);
        }
    }
    Ok(cells)
}

fn run_child(s: &Sweep, simp: &str, n: u32) -> Result<Cell> {
    let mut child = Command::new(&s.exe)
        .args(&s.prefix)
        .arg("model-cell")
        .args(["--kernel", &s.kernel.arg(), "--element", s.element.name()])
        .args(["--simplifier", simp, "--stack", &n.to_string()])
        .args(["--runs", &s.runs.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start a cell with {}", s.exe.display()))?;
    let stdout = child.stdout.take().expect("piped");
    let mut stderr = child.stderr.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let err_reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = std::io::Read::read_to_string(&mut stderr, &mut text);
        text
    });
    let start = Instant::now();
    let mut events: Vec<RunEvent> = Vec::new();
    let mut over = false;
    loop {
        let deadline = start + s.budget.saturating_mul(events.len() as u32 + 1);
        let wait = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait) {
            Ok(line) => {
                if let Ok(e) = serde_json::from_str::<RunEvent>(&line) {
                    events.push(e);
                }
            }
            Err(RecvTimeoutError::Timeout) => {
                over = true;
                let _ = child.kill();
                break;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    let status = child.wait()?;
    let err = err_reader.join().unwrap_or_default();
    let (status, error) = if over {
        ("over-budget", String::new())
    } else if !status.success() {
        ("error", err.lines().last().unwrap_or("").to_string())
    } else {
        ("ok", String::new())
    };
    Ok(Cell {
        simplifier: simp.to_string(),
        stack: n,
        status: status.to_string(),
        error,
        runs: events.into_iter().filter(|e| e.run > 0).collect(),
    })
}

/// Least-squares slope and intercept of `y` against `x`; `None` with fewer than two points.
pub fn fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = points.iter().map(|(x, _)| (x - mx) * (x - mx)).sum();
    let sxy: f64 = points.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
    if sxx == 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, my - slope * mx))
}

/// The growth of one simplifier: time and rebuild exponents in `N`, and time ratio per step of `N`.
#[derive(Clone, Debug, PartialEq)]
pub struct Growth {
    /// Simplifier name.
    pub simplifier: String,
    /// Cells used (`N >= 2`, status ok).
    pub cells: usize,
    /// Smallest and largest `N` used.
    pub range: (u32, u32),
    /// Slope of ln time against ln N.
    pub time_exponent: Option<f64>,
    /// Slope of ln rebuilds against ln N.
    pub rebuild_exponent: Option<f64>,
    /// exp(slope of ln time against N).
    pub ratio_per_step: Option<f64>,
}

/// The growth of every simplifier of `cells`.
pub fn growth(cells: &[Cell], simplifiers: &[String]) -> Vec<Growth> {
    simplifiers
        .iter()
        .map(|s| {
            let ok: Vec<&Cell> = cells
                .iter()
                .filter(|c| &c.simplifier == s && c.status == "ok" && c.stack >= 2)
                .collect();
            let t: Vec<(u32, f64)> = ok
                .iter()
                .filter_map(|c| c.ms().map(|m| (c.stack, m.0)))
                .filter(|(_, m)| *m > 0.0)
                .collect();
            let r: Vec<(f64, f64)> = ok
                .iter()
                .filter_map(|c| {
                    let r = c.runs.first()?.rebuilds?;
                    (r > 0).then(|| (f64::from(c.stack).ln(), (r as f64).ln()))
                })
                .collect();
            let loglog: Vec<(f64, f64)> = t
                .iter()
                .map(|(n, m)| (f64::from(*n).ln(), m.ln()))
                .collect();
            let semilog: Vec<(f64, f64)> = t.iter().map(|(n, m)| (f64::from(*n), m.ln())).collect();
            Growth {
                simplifier: s.clone(),
                cells: t.len(),
                range: (t.first().map_or(0, |x| x.0), t.last().map_or(0, |x| x.0)),
                time_exponent: fit(&loglog).map(|f| f.0),
                rebuild_exponent: fit(&r).map(|f| f.0),
                ratio_per_step: fit(&semilog).map(|f| f.0.exp()),
            }
        })
        .collect()
}

/// `acc-simplify`'s `simplifyFun` time in seconds and term size at `N`, if `LALO_ACC_SIMPLIFY` names it.
pub fn acc_simplify(n: u32, budget: Duration) -> Option<Result<(f64, u64)>> {
    let exe = std::env::var_os("LALO_ACC_SIMPLIFY")?;
    Some((|| {
        let mut child = Command::new(&exe)
            .args(["kernel", &n.to_string(), &n.to_string()])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .context("cannot start LALO_ACC_SIMPLIFY")?;
        let start = Instant::now();
        while child.try_wait()?.is_none() {
            if start.elapsed() > budget.saturating_mul(30) {
                let _ = child.kill();
                bail!(
                    "acc-simplify took longer than {:?}",
                    budget.saturating_mul(30)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut text = String::new();
        std::io::Read::read_to_string(&mut child.stdout.take().expect("piped"), &mut text)?;
        // `kernel N= 10 sharing 0.0075s size 9974 | simplify 20.1s size 6086`
        let after = text
            .split("| simplify")
            .nth(1)
            .ok_or_else(|| anyhow!("unexpected acc-simplify output: {text}"))?;
        let mut words = after.split_whitespace();
        let secs: f64 = words
            .next()
            .and_then(|w| w.trim_end_matches('s').parse().ok())
            .ok_or_else(|| anyhow!("no time in acc-simplify output: {text}"))?;
        let size: u64 = words
            .nth(1)
            .and_then(|w| w.parse().ok())
            .ok_or_else(|| anyhow!("no size in acc-simplify output: {text}"))?;
        Ok((secs, size))
    })())
}

/// The cell of one `acc-simplify` run: its time and the simplified term's size, the only things it prints
/// (its inlines, rebuilds, input size and rounds are not measured, so they stay empty).
pub fn acc_simplify_cell(n: u32, secs: f64, size: u64) -> Cell {
    Cell {
        simplifier: "acc-simplify".into(),
        stack: n,
        status: "ok".into(),
        error: String::new(),
        runs: vec![RunEvent {
            run: 1,
            ms: secs * 1e3,
            inlines: None,
            rebuilds: None,
            size_in: None,
            size_out: Some(size),
            iterations: None,
        }],
    }
}

/// The columns of the CSV, in order.
pub const COLUMNS: &[&str] = &[
    "kernel",
    "element",
    "simplifier",
    "stack",
    "median_ms",
    "min_ms",
    "max_ms",
    "runs",
    "inlines",
    "rebuilds",
    "size_in",
    "size_out",
    "iterations",
    "status",
    "error",
];

/// The cells as a table.
pub fn table(kernel: &KernelSource, element: Element, cells: &[Cell]) -> Table {
    let mut t = Table::new(COLUMNS);
    for c in cells {
        let ms = c.ms();
        let f = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.3}"));
        let first = c.runs.first();
        let count = |x: Option<u64>| x.map_or(String::new(), |v| v.to_string());
        t.push(vec![
            kernel.name(),
            element.name().into(),
            c.simplifier.clone(),
            c.stack.to_string(),
            f(ms.map(|m| m.0)),
            f(ms.map(|m| m.1)),
            f(ms.map(|m| m.2)),
            c.runs.len().to_string(),
            count(first.and_then(|r| r.inlines)),
            count(first.and_then(|r| r.rebuilds)),
            count(first.and_then(|r| r.size_in)),
            count(first.and_then(|r| r.size_out)),
            count(first.and_then(|r| r.iterations).map(u64::from)),
            c.status.clone(),
            c.error.clone(),
        ]);
    }
    t
}

/// The cells and fits as text.
pub fn format(cells: &[Cell], growth: &[Growth]) -> String {
    let mut s = format!(
        "{:<24} {:>3} {:>12} {:>10} {:>14} {:>9} {:>9} {}\n",
        "simplifier", "N", "median ms", "inlines", "rebuilds", "size in", "size out", "status"
    );
    let dash = |x: Option<u64>| x.map_or("-".into(), |v: u64| v.to_string());
    for c in cells {
        let r = c.runs.first();
        s += &format!(
            "{:<24} {:>3} {:>12} {:>10} {:>14} {:>9} {:>9} {}\n",
            c.simplifier,
            c.stack,
            c.ms().map_or("-".into(), |m| format!("{:.3}", m.0)),
            dash(r.and_then(|r| r.inlines)),
            dash(r.and_then(|r| r.rebuilds)),
            dash(r.and_then(|r| r.size_in)),
            dash(r.and_then(|r| r.size_out)),
            c.status
        );
    }
    s += "\nfitted growth (least squares over the cells that ran, N >= 2)\n";
    for g in growth {
        let f = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v:.2}"));
        s += &format!(
            "{:<24} N {}-{} ({} cells): time ~ N^{}, rebuilds ~ N^{}, time ratio per N step {}\n",
            g.simplifier,
            g.range.0,
            g.range.1,
            g.cells,
            f(g.time_exponent),
            f(g.rebuild_exponent),
            f(g.ratio_per_step)
        );
    }
    s
}

/// The arguments of a sweep from the command line's text.
pub fn parse_simplifiers(list: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for s in list.split(',').map(str::trim) {
        if s == "all" {
            out.extend(SIMPLIFIERS.iter().map(|s| s.to_string()));
        } else {
            model_options(s)?;
            out.push(s.to_string());
        }
    }
    Ok(out)
}

/// `lalo bench compile --simplifier ... [--stack-element ...]`.
pub fn run_sweep(a: &crate::cli::CompileArgs, cell_prefix: &[&str]) -> Result<()> {
    let mut stacks = crate::compile_time::parse_stacks(&a.stack)?;
    stacks.sort_unstable();
    stacks.dedup();
    let element = Element::parse(a.stack_element.as_deref().unwrap_or("index"))?;
    let kernel = KernelSource::parse(&a.kernel);
    let s = Sweep {
        kernel: kernel.clone(),
        element,
        simplifiers: parse_simplifiers(a.simplifier.as_deref().unwrap_or("all"))?,
        stacks,
        budget: Duration::from_secs_f64(a.budget_s.clamp(1e-3, 1e6)),
        runs: a.runs,
        exe: std::env::current_exe().context("cannot find the running executable")?,
        prefix: cell_prefix.iter().map(|s| s.to_string()).collect(),
    };
    build(&s.kernel, element, s.stacks[0])?;
    let mut cells = sweep(&s, &mut |c| {
        eprintln!("{} N={}: {}", c.simplifier, c.stack, c.status);
    })?;
    let g = growth(&cells, &s.simplifiers);
    print!("{}", format(&cells, &g));
    if element == Element::Node && kernel == KernelSource::Raytrace {
        // Accelerate's own time, at the sizes the seed's claim is about (it takes 20 s and more from N = 10).
        for &n in s.stacks.iter().filter(|&&n| n <= 10) {
            let Some(r) = acc_simplify(n, s.budget) else {
                break;
            };
            match r {
                Ok((secs, size)) => {
                    let model = cells
                        .iter()
                        .find(|c| c.simplifier == "accelerate" && c.stack == n);
                    let ratio = model
                        .and_then(Cell::ms)
                        .map_or("-".into(), |m| format!("{:.4}", m.0 / (secs * 1e3)));
                    println!(
                        "acc-simplify (Accelerate 1.3) N={n}: simplifyFun {secs:.3} s, size {size}; \
                         model / Accelerate time ratio {ratio}"
                    );
                    cells.push(acc_simplify_cell(n, secs, size));
                }
                Err(e) => {
                    println!("acc-simplify N={n}: {e}");
                    break;
                }
            }
        }
    }
    if let Some(path) = &a.csv {
        table(&s.kernel, element, &cells).write(path)?;
        println!("wrote {}", path.display());
        let fits = path.with_extension("fits.txt");
        std::fs::write(&fits, format(&[], &g))?;
        println!("wrote {}", fits.display());
    }
    Ok(())
}
