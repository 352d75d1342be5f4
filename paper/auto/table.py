#!/usr/bin/env python3
"""Writes paper/auto/README.md: the cost procedure of `--approach auto` and the cost table it is built with
(paper/auto/data/costs.csv, made by `lalo bench costs` in paper/auto/regenerate). Every number is read from
that CSV.

Usage: python3 paper/auto/table.py [DATA_DIR] > paper/auto/README.md"""
import csv
import sys
from pathlib import Path

data = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data")
rows = list(csv.DictReader(open(data / "costs.csv")))
if not rows:
    sys.exit(f"{data / 'costs.csv'}: no rows")

targets = list(dict.fromkeys(r["target"] for r in rows))
lowerings = list(dict.fromkeys(r["lowering"] for r in rows))
lengths = sorted({int(r["n"]) for r in rows})
patterns = list(dict.fromkeys(r["pattern"] for r in rows))
by = {(r["target"], r["lowering"], int(r["n"]), r["pattern"]): r for r in rows}

out = []
w = out.append
w("# `--approach auto`: the lowering chosen per target")
w("")
w("Written by `paper/auto/table.py` from `data/costs.csv` (`paper/auto/regenerate`); do not edit by hand.")
w("")
w("A user should not have to read this paper to pick one of nine lowerings. `lalo compile`, `lalo run` and")
w("`lalo render` (CPU targets) take `--approach auto` (with `--target native|lavapipe|sm_86|sm_90`, by default")
w("the one `--backend` runs on), `lalo view` uses it for its first frame, `lalo run` also takes `--approach")
w("tune`, and `lalo bench auto` lists the choices; `--explain` prints every candidate's cost. The procedure")
w("(`auto/src/lib.rs`):")
w("")
w("- **CPU targets** (`native`, `lavapipe`): the kernel's vector accesses are counted in its source IR: reads")
w("  and writes per vector length, each weighted 8x per enclosing loop, their indices classed as *stack* (a")
w("  constant, or loop state plus or minus a constant, through `let`, `min`/`max` of a constant and `select`")
w("  of two such) or *random* (anything else). Each candidate's cost is the sum of those counts times the")
w("  table's cost of a read and of a write at that length and pattern (linear in log2 N between the measured")
w("  lengths; a cost below zero, the noise of a difference of medians, counts as zero); the cheapest lowering")
w("  that accepts the kernel wins (global-stack, workgroup-stack and hybrid/global need linear vectors; on")
w("  lavapipe its WGSL must also be writable, within WGSL's limits).")
w("- **GPU targets** (`sm_86`, `sm_90`, the SIMT model's RTX 3070 Laptop and H100 SXM profiles): every")
w("  candidate is lowered and run in the SIMT model on the kernel's inputs, with ptxas's registers for the")
w("  architecture (the model's estimate where ptxas is absent, and the report says so), and priced by the")
w("  cache-aware roofline. Nothing is measured: this is the model's choice, and its regret against the")
w("  model is zero by construction.")
w("- **`tune`**: every candidate is run on the `--backend` with the run's inputs and checked against the")
w("  interpreter; the fastest median wins and, with `--plan FILE`, is kept in a JSON plan file that")
w("  `--approach auto --plan FILE` reuses for the same kernel, target and grid.")
w("- A kernel without local vectors is left as it is, and the report says so.")
w("")
w("## The cost table")
w("")
devices = list(dict.fromkeys(f"`{r['target']}` on {r['device']}" for r in rows))
runs = sorted({r["runs"] for r in rows})
w(f"Measured on {'; '.join(devices)}: the probe kernels of `auto/src/probe.rs` (65,536 invocations x 64 loop")
w(f"steps; per step one write and one or three reads of a `vec<u32, N>`; the loop carrying the vector")
w(f"untouched, the fill; and the loop without any vector, the base), every probe lowered and simplified,")
w(f"warm-up + {', '.join(runs)} timed runs each, medians. A read costs half the difference between the")
w("three-read and the one-read loop; a write what the one-read loop adds to the fill, less its read.")
w("Nanoseconds per access and invocation, as measured: a difference below the noise can come out negative")
w("(the prediction counts it as zero). `refused`: the probe could not run there, and a kernel's cost that")
w("rests on that length is not predicted.")
w("")
for t in targets:
    for p in patterns:
        w(f"### {t}, {p} indices: read / write ns")
        w("")
        w("| lowering | " + " | ".join(f"N = {n}" for n in lengths) + " |")
        w("|---|" + "---|" * len(lengths))
        for l in lowerings:
            cells = []
            for n in lengths:
                r = by.get((t, l, n, p))
                if r is None:
                    cells.append("-")
                elif r.get("error"):
                    cells.append("refused")
                else:
                    cells.append(f"{float(r['read_ns']):.2f} / {float(r['write_ns']):.2f}")
            w(f"| {l} | " + " | ".join(cells) + " |")
        w("")
        refused = sorted({(r["lowering"], r["error"].split(";")[0]) for r in rows
                          if r["target"] == t and r["pattern"] == p and r.get("error")})
        for l, e in refused:
            w(f"- {l} refused at some N: {e}")
        if refused:
            w("")
        bases = [float(by[(t, lowerings[0], n, p)]["base_ns"]) for n in lengths if (t, lowerings[0], n, p) in by]
        if bases:
            w(f"The loop without the vector: {min(bases):.2f}-{max(bases):.2f} ns per step and invocation.")
            w("")


def name(lowering):
    """A lowering's name without hybrid's window, as `lalo bench run` writes approach/variant."""
    import re
    return re.sub(r"\(\d+\)", "", lowering)


def measured_times():
    """(kernel, N, cost target) -> lowering -> (median, min, max) ms, from `lalo bench run`'s CSVs."""
    measured = {}
    for p in sorted(data.glob("run_*.csv")):
        for r in csv.DictReader(open(p)):
            if r["status"] != "ok":
                continue
            l = r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")
            target = {"native": "native", "wgsl": "lavapipe"}.get(r["backend"])
            if target:
                measured.setdefault((r["kernel"], int(r["stack"]), target), {})[l] = (
                    float(r["median_ms"]), float(r["min_ms"]), float(r["max_ms"]))
    return measured


def regret_section():
    decisions = {}
    for p in sorted(data.glob("decisions_*.csv")):
        for r in csv.DictReader(open(p)):
            decisions.setdefault((r["kernel"], int(r["stack"]), r["target"]), []).append(r)
    measured = measured_times()
    if not decisions:
        return []
    o = ["## Regret", ""]
    o.append("Each case is one workload of `examples/` at one size N that the cost sweep did not measure, on one")
    o.append("target. *Regret* is the time of the lowering auto chose over the best time measured for that case,")
    o.append("minus 1 (0 % when auto chose the fastest); beside it, the regret of each constant policy (always")
    o.append("that lowering). Measured cases: `lalo bench run`, warm-up + 7 runs, medians; the chosen lowering's")
    o.append("own row is used, not a second run. For the SIMT model's GPU profiles, auto chooses by the model, so")
    o.append("its regret against the model is zero by construction and is not reported; the constant policies'")
    o.append("modelled regret is.")
    o.append("")
    policies = sorted({name(r["lowering"]) for rs in decisions.values() for r in rs if r["lowering"] != "-"})
    targets_seen = list(dict.fromkeys(t for (_, _, t) in decisions))
    for t in targets_seen:
        cases = sorted(k for k in decisions if k[2] == t)
        rows = []
        const = {p: [] for p in policies}
        for case in cases:
            rs = decisions[case]
            chosen = next((name(r["lowering"]) for r in rs if r["chosen"] == "true" and r["lowering"] != "-"), None)
            if t in ("native", "lavapipe"):
                times = {l: v[0] for l, v in measured.get(case, {}).items()}
            else:
                times = {name(r["lowering"]): float(r["cost"]) for r in rs if r["cost"]}
            if not times or chosen is None:
                continue
            best_l = min(times, key=times.get)
            best = times[best_l]
            for p in policies:
                const[p].append(times[p] / best - 1 if p in times else float("inf"))
            reg = times[chosen] / best - 1 if chosen in times else float("inf")
            rows.append((case, chosen, best_l, reg))
        if not rows:
            continue
        modelled = t not in ("native", "lavapipe")
        o.append(f"### {t}" + (" (the SIMT model: modelled, not measured)" if modelled else " (measured)"))
        o.append("")
        o.append("| kernel | N | auto chose | fastest | auto's regret |")
        o.append("|---|---|---|---|---|")
        for (k, n, _), chosen, best_l, reg in rows:
            shown = "(model's choice)" if modelled else pct(reg)
            o.append(f"| {k} | {n} | {chosen} | {best_l} | {shown} |")
        o.append("")
        regs = sorted(r[3] for r in rows)
        if not modelled:
            worst = max(rows, key=lambda r: r[3])
            o.append(f"auto: median regret {pct(median(regs))}, worst {pct(worst[3])} ({worst[0][0]} at N = "
                     f"{worst[0][1]}, chose {worst[1]}, fastest {worst[2]}), over {len(rows)} cases.")
            o.append("")
        o.append("| constant policy | median regret | worst regret |")
        o.append("|---|---|---|")
        ranked = sorted(policies, key=lambda p: (median(sorted(const[p])), max(const[p])))
        for p in ranked:
            o.append(f"| {p} | {pct(median(sorted(const[p])))} | {pct(max(const[p]))} |")
        o.append("")
        if not modelled:
            bestp = ranked[0]
            beats = [r for r, c in zip(rows, const[bestp]) if r[3] < c - 1e-12]
            loses = [r for r, c in zip(rows, const[bestp]) if r[3] > c + 1e-12]
            o.append(f"The best constant policy here is {bestp} (median {pct(median(sorted(const[bestp])))}); auto "
                     f"beats it in {len(beats)} of {len(rows)} cases and loses to it in {len(loses)}.")
            o.append("")
    return o


def median(xs):
    xs = sorted(xs)
    if not xs:
        return float("nan")
    m = len(xs) // 2
    return xs[m] if len(xs) % 2 else (xs[m - 1] + xs[m]) / 2


def pct(x):
    return "refused" if x == float("inf") else f"{100 * x:.1f} %"


def first_run_section():
    """The decisions of the procedure before negative costs counted as zero (data/first/), on the same
    measured times: the change was made after this table showed them, so both are reported."""
    first = data / "first"
    if not first.is_dir():
        return []
    def chosen_by(folder):
        out = {}
        for p in sorted(folder.glob("decisions_*.csv")):
            for r in csv.DictReader(open(p)):
                if r["chosen"] == "true" and r["lowering"] != "-" and r["target"] in ("native", "lavapipe"):
                    out[(r["kernel"], int(r["stack"]), r["target"])] = name(r["lowering"])
        return out
    before, now = chosen_by(first), chosen_by(data)
    measured = {case: {l: t[0] for l, t in times.items()} for case, times in measured_times().items()}
    o = ["### Before negative costs counted as zero", ""]
    o.append("The first regret run used the table's costs as measured, negative ones included (`data/first/`, the")
    o.append("choices `lalo bench auto` made then, at commit 9fa0a5a, on the same measured times). Its worst cases")
    o.append("led to the rule that a cost below zero counts as zero, so the table above was scored on kernels that")
    o.append("had already shaped the procedure once; the first run's regret, for comparison:")
    o.append("")
    for t in ("native", "lavapipe"):
        regs = []
        changed = 0
        for case, l in sorted(before.items()):
            if case[2] != t or case not in measured:
                continue
            times = measured[case]
            best = min(times.values())
            regs.append((times[l] / best - 1 if l in times else float("inf"), case, l))
            changed += now.get(case) != l
        if regs:
            worst = max(regs)
            o.append(f"- {t}: median regret {pct(median([r[0] for r in regs]))}, worst {pct(worst[0])} "
                     f"({worst[1][0]} at N = {worst[1][1]}, chose {worst[2]}); the rule changed {changed} of "
                     f"{len(regs)} choices.")
    o.append("")
    return o


out.extend(regret_section())
out.extend(first_run_section())
print("\n".join(out))
