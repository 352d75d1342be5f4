#!/usr/bin/env python3
"""Writes paper/beyond/README.md from paper/beyond/data/compile_NAME.csv and run_NAME.csv (made by
paper/beyond/regenerate) for the four workloads knn, median, histogram and rpn: per workload and lowering the
compile time to SPIR-V and the run time on lavapipe (SPIR-V and WGSL) at the run sweep's three sizes, the fastest
per cell, the cells that did not run and why, and the findings, every sentence computed from the same numbers.

Usage: python3 paper/beyond/table.py [paper/beyond/data] > paper/beyond/README.md"""
import csv
import math
import re
import sys
import textwrap
from pathlib import Path

here = Path(__file__).resolve().parent
data = Path(sys.argv[1]) if len(sys.argv) > 1 else here / "data"

# name, the letter of its size, what one invocation is, what the example does (examples/NAME.lalo).
WORKLOADS = [
    ("knn", "K", "queries"),
    ("median", "N", "pixels"),
    ("histogram", "B", "tiles"),
    ("rpn", "N", "programs"),
]
FAMILIES = ["expand-tuples", "global-stack", "vector-locals", "workgroup-stack", "hybrid"]
BACKENDS = [("spv", "SPIR-V"), ("wgsl", "WGSL")]


def read(p):
    return list(csv.DictReader(open(p, newline=""))) if p.exists() else []


def f(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return None


def lowering(r):
    return r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")


def family(l):
    return l.split("/")[0]


def and_list(items):
    items = list(items)
    if not items:
        return ""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def fx(r):
    return f"{r:.2f}x" if r < 1.995 else f"{r:.1f}x"


def span(vals, digits=2, unit=""):
    lo, hi = min(vals), max(vals)
    return (f"{lo:.{digits}f}" if f"{lo:.{digits}f}" == f"{hi:.{digits}f}" else f"{lo:.{digits}f}-{hi:.{digits}f}") + unit


def span_x(vals):
    lo, hi = min(vals), max(vals)
    return fx(lo) if fx(lo) == fx(hi) else f"{fx(lo)[:-1]}-{fx(hi)}"


def reason(error):
    """A short name for why a cell did not run, and the long one."""
    e = error or ""
    if "function-space" in e and "WGSL" in e:
        m = re.search(r"limit of ([0-9]+) bytes", e)
        return "WGSL limit", f"over WGSL's {int(m.group(1)):,}-byte function-space limit" if m else "over WGSL's limit"
    if "nest" in e and "if" in e:
        d = re.search(r"nest ([0-9]+) deep", e)
        k = re.search(r"only ([0-9]+) nested", e)
        return "nesting", ("`if`s nested " + (f"{d.group(1)} deep" if d else "too deep")
                           + (f", past llvmpipe's {k.group(1)}" if k else "") + ", refused by the runtime")
    if "workgroup" in e and ("storage" in e or "shared" in e or "workgroup stack" in e):
        lim = re.search(r"at most ([0-9]+) bytes", e)
        return "workgroup memory", ("a workgroup stack over the adapter's "
                                    + (f"{int(lim.group(1)):,}-byte limit" if lim else "limit")
                                    + " for a workgroup's memory")
    return "refused", e.split(";")[0][:160]


class Run:
    """One run cell: median (min-max) ms, or why there is none."""

    def __init__(self, row):
        self.row = row
        self.status = row["status"] if row else "-"
        self.med, self.lo, self.hi = (f(row["median_ms"]), f(row["min_ms"]), f(row["max_ms"])) if row else (None,) * 3
        self.ok = self.status == "ok" and self.med is not None


def needs(error):
    """The bytes a refused cell asked for, where its error says."""
    m = re.search(r"needs ([0-9]+) bytes", error or "")
    return int(m.group(1)) if m else None


def possessive(name):
    return name + ("'" if name.endswith("s") else "'s")


def where(cells):
    """'knn K = 64 (both backends), median N = 49 on WGSL' from (workload, size, backend) triples."""
    by = {}
    for name, n, b in cells:
        by.setdefault((name, n), []).append(b)
    return and_list([f"{name} {W[name]['letter']} = {n} " + ("on both backends" if len(bs) == len(BACKENDS) else
                                                           "on " + and_list([dict(BACKENDS)[b] for b in bs]))
                     for (name, n), bs in by.items()])


def ordered(ls):
    return list(dict.fromkeys(ls))


W = {}
for name, letter, unit in WORKLOADS:
    comp, run = read(data / f"compile_{name}.csv"), read(data / f"run_{name}.csv")
    if not run:
        continue
    lows = ordered(lowering(r) for r in run)
    sizes = sorted({int(r["stack"]) for r in run})
    csizes = sorted({int(r["stack"]) for r in comp})

    def compile_ms(l, n, comp=comp):
        parts = [r for r in comp if lowering(r) == l and int(r["stack"]) == n and r["stage"] in ("lower", "simplify", "emit-spv")]
        if len(parts) < 3 or any(f(r["median_ms"]) is None for r in parts):
            return None
        return sum(f(r["median_ms"]) for r in parts)

    cells = {(lowering(r), int(r["stack"]), r["backend"]): Run(r) for r in run}
    g = run[0]
    grid = (int(g["grid_w"]), int(g["grid_h"]))
    W[name] = dict(letter=letter, unit=unit, lows=lows, sizes=sizes, csizes=csizes, comp=comp, run=run,
                   compile_ms=compile_ms, cells=cells, grid=grid,
                   clows=ordered(lowering(r) for r in comp))

all_lows = ordered(l for w in W.values() for l in w["lows"])


def cell(w, l, n, b):
    return w["cells"].get((l, n, b), Run(None))


def best(w, n, b):
    ran = sorted((c.med, l) for l in w["lows"] for c in [cell(w, l, n, b)] if c.ok)
    return (ran[0], ran[-1]) if ran else (None, None)


def size_text(name, ns):
    w = W[name]
    return f"{w['letter']} = {and_list([str(n) for n in ns])}"


def grid_text(name):
    w = W[name]
    gx, gy = w["grid"]
    return f"{gx}x{gy}" if gy > 1 else f"{gx} {w['unit']}"


out = []
p = out.append
p("# Beyond raytracing\n")
p("<!-- generated by paper/beyond/table.py from paper/beyond/data/*.csv (paper/beyond/regenerate); do not edit -->\n")
p("Four workloads that need a dynamically indexed local array, each an example with an oracle written "
  "independently in Rust (`tests/workloads.rs`): `examples/knn.lalo` (per query the K nearest of 128 points, kept "
  "sorted by insertion in two vecs), `median.lalo` (per pixel the s x s window, s = floor(sqrt(N)), sorted by "
  "insertion: N = 9 is 3x3, 25 is 5x5), `histogram.lalo` (B bins incremented at data-dependent indices over a "
  "tile of 64 values) and `rpn.lalo` (8 RPN programs of 32 opcodes from a buffer on an f32 stack of N slots, push "
  "and pop driven by the data). Each is sized by one literal: `lalo bench compile|run --kernel FILE` replace every "
  "`vec_fill<L>` and every `Lu` by N. The tests check oracle = interpreter under every lowering (knn K = 1, 4, 16 "
  "and 64; median 9, 12, 25; histogram 8, 16, 64 and 256; rpn 2, 4, 16; at K = 64 and B = 256 without "
  "expand-tuples, slow in the unoptimised interpreter) and oracle = WGSL = SPIR-V on the adapter under every "
  "lowering at two sizes each; the GPU differential over examples/ and the SPIR-V and WGSL snapshots cover them "
  "too.\n")

# Method: the sweeps, from the CSVs (sizes, runs, timing) and `regenerate` (the budget).
reg = (here / "regenerate").read_text() if (here / "regenerate").exists() else ""
budget = re.search(r"--budget-s ([0-9.]+)", reg)
budget_s = float(budget.group(1)) if budget else None
crange = []
for name, w in W.items():
    if w["csizes"]:
        crange.append((name, w["csizes"][0], w["csizes"][-1]))
common = max(((a, b) for _, a, b in crange), key=lambda ab: sum(1 for _, a, b in crange if (a, b) == ab), default=None)
range_text = (f"{common[0]}-{common[1]}" if common else "") + "".join(
    f"; {a}-{b} for the {n}" for n, a, b in crange if (a, b) != common)
cruns = sorted({r["runs"] for w in W.values() for r in w["comp"] if r["status"] == "ok" and r["runs"]})
rruns = sorted({r["runs"] for w in W.values() for r in w["run"] if r["status"] == "ok" and r["runs"]})
adapter = next((r["adapter"] for w in W.values() for r in w["run"] if r["adapter"]), "")
adapter_short = adapter.split(") (")[0] + ")" if ") (" in adapter else adapter
timing = sorted({r["timing"] for w in W.values() for r in w["run"] if r["timing"]})
slowest = max(((w["compile_ms"](l, n), l, name, n) for name, w in W.items() for l in w["clows"] for n in w["csizes"]
               if w["compile_ms"](l, n) is not None), default=None)
over = [(name, lowering(r), r["stack"]) for name, w in W.items() for r in w["comp"] if r["over_budget"] == "true"]
over = ordered(over)
meth = ("[`regenerate`](regenerate) (also run by `paper/regenerate`) writes `data/*.csv`, the figures "
        "`figures/run_*.png` and the tables [`tables.md`](tables.md) (by `paper/tools/tables.py beyond`). "
        f"Compile sweep: every lowering x N ({range_text}), a warm-up and {and_list(cruns)} timed runs"
        + (f", a {budget_s:g} s budget per run" if budget_s else ", a time budget per run"))
if slowest:
    near = budget_s is not None and slowest[0] >= 0.1 * budget_s * 1000
    meth += (": " + (f"{len(over)} cells went over the budget ({'; '.join(f'{a} {b} at {c}' for a, b, c in over)}); "
                     if over else "" if near else "**no cell came near the budget** ")
             + f"(the slowest, {slowest[1]} on the {slowest[2]} at {W[slowest[2]]['letter']} = {slowest[3]}, takes "
             f"{slowest[0]:.2f} ms to SPIR-V"
             + (f", {100 * slowest[0] / (budget_s * 1000):.1f} % of the budget" if budget_s and (near or over) else "")
             + ")")
NUM = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}
nsz = sorted({len(w["sizes"]) for w in W.values()})
nsz_text = and_list([NUM.get(k, str(k)) for k in nsz])
meth += (f". Run sweep (`lalo bench run`): every lowering x {nsz_text} sizes x WGSL and SPIR-V on lavapipe, "
         f"`{adapter_short}`, a warm-up and {and_list(rruns)} timed dispatches"
         + (" (GPU timestamps)" if timing == ["timestamp"] else f" (timing: {and_list(timing)})")
         + ", the same random inputs for every cell, each cell's outputs compared with the interpreter's.\n")
p(meth)

# Data and noise.
ran = [(c.hi / c.lo, name, l, n, b, c) for name, w in W.items() for (l, n, b), c in w["cells"].items() if c.ok and c.lo]
data_par = ("Data: the run of `paper/regenerate` that [paper/README.md](../README.md) records for this study, on "
            "the project's machine: 2 x86-64 cores (AMD EPYC, AVX2, FMA), 24 GiB, no GPU, Vulkan adapter llvmpipe "
            "(LLVM 15.0.6, 256 bits; Mesa 22.3.6).")
if ran:
    ran.sort(key=lambda x: x[0])
    r, name, l, n, b, c = ran[-1]
    other_b = "spv" if b == "wgsl" else "wgsl"
    o = cell(W[name], l, n, other_b)
    wide = sum(1 for x in ran if x[0] > 1.5)
    data_par += (f" Single cells stray: the widest, {l} running the {name} at {W[name]['letter']} = {n} on "
                 f"{dict(BACKENDS)[b]} took {c.med:.2f} ms between {c.lo:.2f} and {c.hi:.2f} ms"
                 + (f", against {o.med:.2f} ms on {dict(BACKENDS)[other_b]}" if o.ok else "")
                 + f"; {wide} of the {len(ran)} cells that ran have a max over min above 1.5x (half of them are under "
                 f"{sorted(x[0] for x in ran)[len(ran) // 2]:.2f}x), so differences between single cells within "
                 f"their min-max ranges should not be read from this run.")
p(data_par + "\n")

# The table: every lowering, compile at the run sizes, run on SPIR-V and WGSL; bold the fastest per column.
p("Compile time = lower + simplify + emit-spv, median ms; run time = median dispatch ms:\n")
p(f"| workload | lowering | compile, {nsz_text} sizes | spv run, {nsz_text} sizes | wgsl run, {nsz_text} sizes |")
p("|---|---|---:|---:|---:|")
for name, w in W.items():
    label = f"{name} {size_text(name, w['sizes'])} ({grid_text(name)})"
    for i, l in enumerate(w["lows"]):
        comp = ", ".join("-" if w["compile_ms"](l, n) is None else f"{w['compile_ms'](l, n):.2f}" for n in w["sizes"])
        runs = []
        for b, _ in BACKENDS:
            parts = []
            for n in w["sizes"]:
                c = cell(w, l, n, b)
                if c.ok:
                    fastest, _ = best(w, n, b)
                    v = f"{c.med:.2f}"
                    parts.append(f"**{v}**" if fastest and fastest[1] == l else v)
                elif c.row is None:
                    parts.append("-")
                elif c.status == "mismatch":
                    parts.append(f"{c.med:.2f} (wrong)" if c.med is not None else "wrong")
                else:
                    parts.append(f"refused ({reason(c.row['error'])[0]})")
            runs.append(", ".join(parts))
        p(f"| {label if i == 0 else ''} | {l} | {comp} | {runs[0]} | {runs[1]} |")
p("")
p(f"(Bold: the fastest of all {len(all_lows)} lowerings at that size and backend; refused: the cell did not run, "
  "for the reason in brackets, listed under Outputs below; the full tables, every compile stage, are in "
  "`tables.md`.)\n")

# --- Findings -------------------------------------------------------------------------------------------------
bullets = []

# Compile time: winners over every compile size, growth per lowering, WGSL's limit.
wins, total = {}, 0
for name, w in W.items():
    for n in w["csizes"]:
        c = sorted((w["compile_ms"](l, n), l) for l in w["clows"] if w["compile_ms"](l, n) is not None)
        if c:
            total += 1
            wins.setdefault(c[0][1], []).append((name, n, c[0][0]))
if wins:
    top = max(wins, key=lambda l: len(wins[l]))
    tv = [w["compile_ms"](top, n) for w in W.values() for n in w["csizes"] if w["compile_ms"](top, n) is not None]
    per_w = [max(v) / min(v) for w in W.values()
             for v in [[w["compile_ms"](top, n) for n in w["csizes"] if w["compile_ms"](top, n) is not None]] if v]
    flat = max(per_w) < 2
    txt = (f"**Compile time: {top} is the fastest at {len(wins[top])} of the {total} sizes**"
           + (", flat in N" if flat else "") + f" ({span(tv, unit=' ms')} on every workload at every size)")
    others = [(l, x) for l, xs in wins.items() if l != top for x in xs]
    if others:
        txt += ("; the other " + (f"{len(others)} go" if len(others) > 1 else "one goes") + " to "
                + "; ".join(f"{l} on the {name} at {W[name]['letter']} = {n} ({t:.2f} ms against "
                            f"{W[name]['compile_ms'](top, n):.2f})" if W[name]['compile_ms'](top, n) is not None
                            else f"{l} on the {name} at {W[name]['letter']} = {n} ({t:.2f} ms)"
                            for l, (name, n, t) in others))
    txt += "."
    growth = {}
    for name, w in W.items():
        for l in w["clows"]:
            v = [(n, w["compile_ms"](l, n)) for n in w["csizes"] if w["compile_ms"](l, n) is not None]
            if len(v) >= 2 and v[0][1]:
                growth.setdefault(l, []).append(v[-1][1] / v[0][1])
    if growth:
        txt += (" Each lowering's compile time at the largest size over its time at the smallest (range over the "
                "workloads): " + ", ".join(f"{l} {span_x(growth[l])}" for l in sorted(growth, key=lambda l: max(growth[l])))
                + ".")
    lim = {}
    for name, w in W.items():
        for r in w["comp"]:
            if r["status"] != "ok" and r["stage"] == "lower":
                spv = w["compile_ms"](lowering(r), int(r["stack"])) is not None
                what = "its WGSL fails" if spv else "its compile fails"
                lim.setdefault((lowering(r), what, reason(r["error"])[1]), {}).setdefault(name, []).append(int(r["stack"]))
    for (l, what, why), by in lim.items():
        txt += (f" {l}: {what} ({why}) from "
                + and_list([f"{name} {W[name]['letter']} = {min(ns)}" for name, ns in by.items()])
                + " (the compile CSVs record the error"
                + ("; its SPIR-V is timed above)." if what == "its WGSL fails" else ")."))
    bullets.append(txt)

# Run time, per workload.
cell_wins = {}
for name, w in W.items():
    for n in w["sizes"]:
        for b, _ in BACKENDS:
            fb, _ = best(w, n, b)
            if fb:
                cell_wins.setdefault(name, {}).setdefault(fb[1], 0)
                cell_wins[name][fb[1]] += 1
if cell_wins:
    by_top = {}
    for name, c in cell_wins.items():
        by_top.setdefault(max(c, key=c.get), []).append(name)
    head = ("**Run time, the lowering fastest in the most cells: "
            + "; ".join(f"{l} on " + and_list([f"{n} ({cell_wins[n][l]} of "
                                               f"{sum(cell_wins[n].values())})" for n in ns])
                        for l, ns in by_top.items()) + ".**")
    bullets.append(head)
    for name, w in W.items():
        letter = w["letter"]
        ncells = sum(1 for n in w["sizes"] for b, _ in BACKENDS if best(w, n, b)[0])
        per = []
        for n in w["sizes"]:
            bs = {b: best(w, n, b)[0] for b, _ in BACKENDS}
            if all(bs.values()) and len({v[1] for v in bs.values()}) == 1:
                l = bs["spv"][1]
                per.append(f"{letter} = {n} {l} ({bs['spv'][0]:.2f} / {bs['wgsl'][0]:.2f} ms)")
            else:
                per.append(f"{letter} = {n} " + ", ".join(f"{v[1]} on {dict(BACKENDS)[b]} ({v[0]:.2f} ms)"
                                                          for b, v in bs.items() if v))
        txt = f"**{name}**: the fastest (ms on SPIR-V / WGSL) at " + "; at ".join(per)
        # The slowest per cell and how far behind.
        slow = {}
        ratios = []
        for n in w["sizes"]:
            for b, _ in BACKENDS:
                fb, sb = best(w, n, b)
                if fb:
                    slow.setdefault(sb[1], 0)
                    slow[sb[1]] += 1
                    ratios.append(sb[0] / fb[0])
        if slow:
            ranked = sorted(slow.items(), key=lambda x: -x[1])
            txt += ("; the slowest " + ", ".join(f"{l} in {k}" + (f" of the {ncells} cells" if i == 0 else "")
                                                  for i, (l, k) in enumerate(ranked))
                    + f", {span_x(ratios)} the fastest's time")
            if name in ("knn", "median") and all(family(l) == "global-stack" for l in slow):
                txt += " (in global-stack each insertion step is a scratch load and store)"
        vl = [cell(w, "vector-locals", n, b).med / best(w, n, b)[0][0] for n in w["sizes"] for b, _ in BACKENDS
              if cell(w, "vector-locals", n, b).ok and best(w, n, b)[0]]
        if vl:
            txt += ("; vector-locals, the seed's approach, is the fastest in every cell" if max(vl) == 1 else
                    f"; vector-locals, the seed's approach, takes {span_x(vl)} the fastest's time")
        # The best of each family at the largest size, on SPIR-V.
        top_n = w["sizes"][-1]
        fam_best = []
        for fam in FAMILIES:
            v = sorted((c.med, l) for l in w["lows"] if family(l) == fam for c in [cell(w, l, top_n, "spv")] if c.ok)
            if v:
                fam_best.append(f"{fam} {v[0][0]:.2f}" + (f" ({v[0][1].split('/', 1)[1]})" if "/" in v[0][1] else ""))
            elif any(family(l) == fam for l in w["lows"]):
                fam_best.append(f"{fam} refused")
        if fam_best:
            txt += f". At {letter} = {top_n} on SPIR-V the best of each family (ms): " + ", ".join(fam_best)
        if name == "rpn":
            allv = [c.med for (l, n, b), c in w["cells"].items() if c.ok]
            txt += (". rpn's stack is shallow (with random opcodes, pushes are 2 of 8 and dup 1 of 8, while each of 5 "
                    f"others pops): every lowering takes {span(allv, unit=' ms')}")
        bullets.append("  - " + txt + ".")

# The lowerings added to the registry: against the fastest and against their relatives.
REL = {"workgroup-stack": ["global-stack/thread-major", "global-stack/interleaved"],
       "hybrid/local": ["vector-locals"], "hybrid/global": ["global-stack/thread-major"]}
new = [l for l in all_lows if l in REL]
if new:
    parts = []
    for l in new:
        per_w = []
        for name, w in W.items():
            if l not in w["lows"]:
                continue
            r = [cell(w, l, n, b).med / best(w, n, b)[0][0] for n in w["sizes"] for b, _ in BACKENDS
                 if cell(w, l, n, b).ok and best(w, n, b)[0]]
            refused = [(n, b) for n in w["sizes"] for b, _ in BACKENDS
                       if cell(w, l, n, b).row and not cell(w, l, n, b).ok]
            rel_txt = []
            for other in REL[l]:
                q = [cell(w, l, n, b).med / cell(w, other, n, b).med for n in w["sizes"] for b, _ in BACKENDS
                     if cell(w, l, n, b).ok and cell(w, other, n, b).ok]
                if q:
                    gm = math.exp(sum(map(math.log, q)) / len(q))
                    rel_txt.append(f"{fx(gm)} {possessive(other)}")
            per_w.append(f"{name} " + (span_x(r) if r else "-")
                         + (f" (geometric mean {', '.join(rel_txt)})" if rel_txt else "")
                         + (", refused at " + where([(name, n, b) for n, b in refused]) if refused else ""))
        if per_w:
            parts.append(f"{l}: " + "; ".join(per_w))
    if parts:
        bullets.append("**workgroup-stack and hybrid (k = 4)**, per workload: their time over the fastest lowering's "
                       "in each cell (range), and over that of the lowering nearest in kind (geometric mean over the "
                       "cells both ran): " + ". ".join(parts) + ".")

# Outputs: what ran equals the interpreter; what did not run, and why.
ran_cells = [(name, l, n, b, c) for name, w in W.items() for (l, n, b), c in w["cells"].items() if c.row is not None]
okc = [x for x in ran_cells if x[4].ok]
wrong = [x for x in ran_cells if x[4].status == "mismatch"]
notrun = [x for x in ran_cells if not x[4].ok and x[4].status != "mismatch"]
txt = "**Outputs**: " + ("every cell that ran equals the interpreter" if not wrong else
                         f"{len(wrong)} cells differ from the interpreter ("
                         + "; ".join(f"{l} on the {name} at {W[name]['letter']} = {n}, {dict(BACKENDS)[b]}: "
                                     f"{c.row['error']}" for name, l, n, b, c in wrong) + ")")
txt += f" ({len(okc)} cells)."
if notrun:
    by = {}
    for name, l, n, b, c in notrun:
        by.setdefault((l, reason(c.row["error"])[1]), []).append((name, n, b, needs(c.row["error"])))
    groups = []
    for (l, why), cs in by.items():
        asked = sorted({x[3] for x in cs if x[3]})
        groups.append(f"{l}, {why}" + (f" (it asks for {asked[0]:,}" + (f"-{asked[-1]:,}" if asked[-1] != asked[0] else "") + " bytes)"
                                           if asked else "") + ": "
                      + where([x[:3] for x in cs]))
    txt += (f" {len(notrun)} " + ("cell" if len(notrun) == 1 else "cells") + " did not run: " + "; ".join(groups)
            + " (the run CSV's `status` and `error` columns).")
    nest = [c for name, l, n, b, c in notrun if reason(c.row["error"])[0] == "nesting"]
    nest_l = ordered(lowering(c.row) for c in nest)
    if nest:
        k = re.search(r"only ([0-9]+) nested", nest[0].row["error"])
        k = k.group(1) if k else "a fixed number of"
        txt += (" The nesting refusal guards against lavapipe, not the SPIR-V: "
                + ("cond-tree writes through a chain of `if`s one level per element, and "
                   if nest_l == ["expand-tuples/cond-tree"] else f"{and_list(nest_l)} nest `if`s deeply, and ")
                + f"llvmpipe keeps an execution mask for only {k} nested `if`s "
                f"(gallivm's `LP_MAX_TGSI_NESTING`; `lp_exec_mask_cond_push` stops pushing past it without an error), "
                f"so the runtime refuses, on llvmpipe, any shader whose `if`s nest deeper than {k} "
                f"(`backends/src/gpu/nesting.rs`) with an error that says why, instead of returning wrong values; the "
                f"interpreter, the native backend and the SIMT model run the same structured form.")
bullets.append(txt)
bullets.append("As for the raytracer, lavapipe is a CPU: a GPU's register file and spilling may rank the lowerings "
               "differently, which `lalo bench run` on another adapter would show.")

for b in bullets:
    p(b if b.startswith("  - ") else "- " + b)


def wrap(lines, width=115):
    """Paragraphs and bullets wrapped at `width`; headings, tables and comments as they are."""
    done = []
    glue = "\x00"
    for block in "\n".join(lines).split("\n"):
        block = re.sub(r"(?<=\b[A-Za-z]) = (?=\S)", glue + "=" + glue, block)
        block = re.sub(r"(?<=[0-9]) (?=(ms|x|%|s)\b)", glue, block)
        if not block or block[0] in "|#<!":
            done.append(block)
        elif block.startswith("  - "):
            done.append(textwrap.fill(block, width, initial_indent="", subsequent_indent="    ",
                                      break_long_words=False, break_on_hyphens=False))
        elif block.startswith("- "):
            done.append(textwrap.fill(block, width, subsequent_indent="  ", break_long_words=False,
                                      break_on_hyphens=False))
        else:
            done.append(textwrap.fill(block, width, break_long_words=False, break_on_hyphens=False))
    return "\n".join(done).replace(glue, " ")


print(wrap(out))
