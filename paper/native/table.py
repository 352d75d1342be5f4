#!/usr/bin/env python3
"""Writes paper/native/README.md from paper/native/data/render_native.csv and stack_dfs_native.csv (made by
paper/native/regenerate): what each lowering's stack becomes in the native code, the traversal kernel's frame
time per lowering and N beside the CPU peers, stack_dfs's run time per lowering and N, and the sentences that
say what the tables show, computed from the same numbers. Where the render study's data
(paper/render/data/render.csv) are there, the introduction's lavapipe figures and the comparison with the
render study's native rows come from them; without them those sentences are left out.

Usage: python3 paper/native/table.py [paper/native/data [paper/render/data/render.csv]] > paper/native/README.md"""
import csv
import os
import re
import sys
import textwrap
from pathlib import Path

here = Path(__file__).resolve().parent
data = Path(sys.argv[1]) if len(sys.argv) > 1 else here / "data"
render_csv = Path(sys.argv[2]) if len(sys.argv) > 2 else here.parent / "render" / "data" / "render.csv"
repo = here.parent.parent


def read(p):
    return list(csv.DictReader(open(p, newline=""))) if p.exists() else []


def f(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return None


def lowering(r):
    return r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")


def is_ok(r):
    return r.get("status", "ok") in ("ok", "") and f(r.get("median_ms", r.get("render_ms_median"))) is not None


def and_list(items):
    items = list(items)
    if not items:
        return ""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def ordinal(k):
    return f"{k}{'th' if 10 <= k % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(k % 10, 'th')}"


def fx(r):
    """A ratio, with two decimals while it is close to 1."""
    return f"{r:.2f}x" if r < 1.995 else f"{r:.1f}x"


def pct(frac):
    return f"{100 * frac:.4f} %".replace("0.0000 %", "0 %")


# --- The traversal kernel: this study's render rows (native lowerings and the CPU peers). ---------------------
render_rows = read(data / "render_native.csv")
mine = [r for r in render_rows if r["peer"] == "" and r["backend"] == "native"]
peers = [r for r in render_rows if r["peer"] != ""]
lowerings = list(dict.fromkeys(lowering(r) for r in mine))
bound = int(next(r["stack_bound"] for r in render_rows if r["stack_bound"]))
t_ns = sorted({int(r["stack_size"]) for r in mine}, key=lambda n: (n != bound, n))


class Cell:
    """One configuration: its median and min-max (ms), or why it did not run."""

    def __init__(self, row, med, lo, hi):
        self.row = row
        self.ok = row is not None and is_ok(row)
        self.med, self.lo, self.hi = (f(row[med]), f(row[lo]), f(row[hi])) if self.ok else (None, None, None)
        self.error = "" if row is None or self.ok else (row.get("error") or row.get("status") or "no time")


def tcell(l, n):
    row = next((r for r in mine if lowering(r) == l and int(r["stack_size"]) == n), None)
    return Cell(row, "render_ms_median", "render_ms_min", "render_ms_max")


def fmt_t(c, digits=1):
    if c.row is None:
        return "-"
    if not c.ok:
        return "refused"
    return f"{c.med:.{digits}f} ({c.lo:.{digits}f}-{c.hi:.{digits}f})"


def n_label(n):
    return f"bound ({n})" if n == bound else str(n)


def at(n):
    """'at the bound (23)' or 'at N = 16'."""
    return f"at the bound ({n})" if n == bound else f"at N = {n}"


# --- stack_dfs ------------------------------------------------------------------------------------------------
dfs_rows = read(data / "stack_dfs_native.csv")
dfs_lowerings = list(dict.fromkeys(lowering(r) for r in dfs_rows))
s_ns = sorted({int(r["stack"]) for r in dfs_rows})


def scell(l, n):
    row = next((r for r in dfs_rows if lowering(r) == l and int(r["stack"]) == n), None)
    return Cell(row, "median_ms", "min_ms", "max_ms")


def fmt_s(c):
    return fmt_t(c, 0)


def overlap(a, b):
    return a.ok and b.ok and not (a.hi < b.lo or b.hi < a.lo)


def versus(a, b, what_b, unit="ms", digits=1):
    """`a` against `b`: 'Rx faster than B (a against b ms)', or within the noise when the ranges overlap."""
    if not (a.ok and b.ok):
        return f"not comparable with {what_b} (a cell was refused)"
    nums = f"{a.med:.{digits}f} against {b.med:.{digits}f} {unit}"
    if overlap(a, b):
        return f"within the noise of {what_b} ({nums}; the min-max ranges overlap)"
    if a.med < b.med:
        return f"{fx(b.med / a.med)} faster than {what_b} ({nums})"
    return f"{fx(a.med / b.med)} slower than {what_b} ({nums})"


def fastest(cells):
    """(lowering, cell) of the lowest median among `cells` {lowering: Cell} that ran, and the slowest."""
    ran = [(c.med, l, c) for l, c in cells.items() if c.ok]
    if not ran:
        return None, None
    ran.sort()
    return (ran[0][1], ran[0][2]), (ran[-1][1], ran[-1][2])


# --- The render study's rows, for the introduction (optional) ---------------------------------------------------
other = [r for r in read(render_csv) if r.get("status", "ok") == "ok"]


def cranelift_version():
    lock = repo / "Cargo.lock"
    if not lock.exists():
        return None
    m = re.search(r'name = "cranelift-codegen"\nversion = "([^"]+)"', lock.read_text())
    return m.group(1) if m else None


out = []
p = out.append
p("# The native CPU backend: where the stack's representation shows\n")
p("<!-- generated by paper/native/table.py from paper/native/data/*.csv (paper/native/regenerate); do not edit -->\n")

# The introduction: lavapipe's spread (render study), then how the native backend compiles a kernel.
intro = []
lava = [r for r in other if r["peer"] == "" and r["backend"] in ("wgsl", "spv") and r["stack_size"] == r["stack_bound"]]
if lava:
    pairs = sorted({(r["bvh_builder"], r["backend"]) for r in lava})
    spreads, winners, overlaps = [], {}, 0
    for b, be in pairs:
        cells = {lowering(r): Cell(r, "render_ms_median", "render_ms_min", "render_ms_max")
                 for r in lava if r["bvh_builder"] == b and r["backend"] == be}
        (fl, fc), (sl, sc) = fastest(cells)
        spreads.append(sc.med / fc.med)
        winners.setdefault(fl, []).append(f"{b.upper() if b == 'sah' else b} BVH through {'WGSL' if be == 'wgsl' else 'SPIR-V'}")
        overlaps += overlap(fc, sc)
    n_low = len({lowering(r) for r in lava})
    top = sorted(winners.items(), key=lambda x: -len(x[1]))
    win_text = ", ".join(f"{l} in {len(w)}" + (f" of the {len(pairs)} BVH x shader-path pairs" if i == 0 else "")
                         + (f" ({and_list(w)})" if i > 0 else "")
                         for i, (l, w) in enumerate(top))
    intro.append(
        f"On lavapipe the {n_low} lowerings of the traversal kernel span {min(spreads):.2f}-{max(spreads):.2f}x "
        f"at the stack bound (slowest over fastest median; fastest: {win_text}), and in "
        + (f"all {len(pairs)}" if overlaps == len(pairs) else f"{overlaps} of the {len(pairs)}")
        + f" pairs the fastest and the slowest lowering's min-max ranges overlap "
        f"([render](../render/README.md), `render/data/render.csv`)"
        + (", which says little about the approaches. " if overlaps == len(pairs) else
           (". " if overlaps == 0 else f"; in the other {len(pairs) - overlaps} the gap is beyond that range. ")))
cl = cranelift_version()
intro.append(
    f"`--backend native` compiles the same lowered kernel with Cranelift{' ' + cl if cl else ''} to one "
    "function per kernel: the structured form printed as CLIF (`native/src/codegen.rs`), the kernel's body "
    "inside a loop over a row's invocations, called for pieces of rows by rayon's threads. How each "
    "lowering's stack ends up on the CPU:\n")
p("".join(intro))

# What each stack becomes: a description of the backend (native/src/codegen.rs, passes/src/lower/), with the
# variants the data hold; a family the data do not hold is marked.
FAMILIES = [
    ("expand-tuples", ["linear", "binary", "cond-tree"],
     "N scalar SSA values: a `vec_index` is a chain (linear) or ladder (binary) of `select`s, or a tree of "
     "branches (cond-tree)"),
    ("global-stack", ["thread-major", "interleaved"],
     "words of one heap buffer of invocations x P words (P the words of an invocation's slab, N for one "
     "stack), shared by the threads: thread-major keeps an invocation's slab contiguous, interleaved puts "
     "word j of invocation t at j x invocations + t"),
    ("vector-locals", [],
     "an N-word stack slot read and written at dynamic addresses (N <= 4: one value per element, selects)"),
    ("workgroup-stack", [],
     "the same kind of heap buffer, cut into one block of 64 slabs per workgroup of invocations (8x8 in 2D, "
     "64 in 1D) so that threads running different workgroups share no word; inside its block word j of the "
     "invocation with local index l is at j x 64 + l (lane-interleaved, as in a GPU's workgroup memory), and "
     "each access adds its workgroup's block offset, computed from x and y"),
    ("hybrid", ["local", "global"],
     "a window of k = 4 scalar SSA values (select ladders, as expand-tuples/binary) and its base over the "
     "whole vector in memory: an N-word stack slot (local) or the invocation's thread-major slab of the heap "
     "buffer (global); a write outside the window spills it and refills it from memory. At N <= 4 the vector "
     "is the scalars alone"),
]
seen = set(lowerings) | set(dfs_lowerings)
p("| lowering | the stack becomes |")
p("|---|---|")
for fam, variants, what in FAMILIES:
    have = [v for v in variants if f"{fam}/{v}" in seen]
    name = fam + (f" ({', '.join(variants)})" if variants else "")
    absent = not (have or fam in seen)
    p(f"| {name} | {what}{' (not in this run' + chr(39) + 's data)' if absent else ''} |")
p("")

p("Native output equals the interpreter's bit for bit: every example under every lowering and bounds policy, "
  "1,000 random kernels, f32 division, square root, fma and floor on NaNs, subnormals and signed zeros, on the "
  "host's instructions and on the x86-64 baseline (where `fma` and `floor` are calls to Rust's correctly "
  "rounded functions), and the image of `builtin:study` under every lowering (`native/tests/`, "
  "`raytrace-kernel/tests/native.rs`, which also compares with SPIR-V on the Vulkan adapter).\n")

# Data: the run, the machine, the threads, the runs per configuration; against the render study's native rows.
threads = sorted({r["threads"] for r in render_rows + dfs_rows if r.get("threads")})
peer_threads = sorted({r["threads"] for r in peers if r.get("threads")})
runs = sorted({r["runs"] for r in mine if r.get("runs")})
# The stack_dfs CSV has no runs column: the last `--repeat` of `regenerate` is its `lalo run`'s.
m = re.findall(r"--repeat ([0-9]+)", (here / "regenerate").read_text()) if (here / "regenerate").exists() else []
dfs_runs = m[-1] if m else None
data_par = (
    "Data: [`regenerate`](regenerate) (writes `data/render_native.csv`, `data/stack_dfs_native.csv` and "
    "[`tables.md`](tables.md)), in the run of `paper/regenerate` that [paper/README.md](../README.md) records for "
    "this study, on the project's machine: 2 x86-64 cores (AMD EPYC, AVX2, FMA), 24 GiB, no GPU, Vulkan adapter "
    "llvmpipe (LLVM 15.0.6, 256 bits; Mesa 22.3.6); "
    + (f"{and_list(threads)} rayon threads for lalo" if threads else "rayon threads for lalo")
    + (f" and {and_list(peer_threads)} for the peers" if peer_threads and peer_threads != threads else
       " and for the peers alike" if peer_threads else "")
    + ". ")
same = []
for r in mine:
    if not is_ok(r):
        continue
    o = next((x for x in other if x["peer"] == "" and x["backend"] == "native" and x["bvh_builder"] == r["bvh_builder"]
              and lowering(x) == lowering(r) and x["stack_size"] == r["stack_size"]), None)
    if o and f(o["render_ms_median"]):
        same.append((f(r["render_ms_median"]) / f(o["render_ms_median"]), r, o))
if same:
    vl = next(((r, o) for _, r, o in same if lowering(r) == "vector-locals" and int(r["stack_size"]) == bound), None)
    lo_r, hi_r = min(s[0] for s in same), max(s[0] for s in same)
    data_par += (
        f"This study's frame times are {lo_r:.2f}-{hi_r:.2f}x those of the same {len(same)} configurations in "
        f"the render study's native rows (`render/data/render.csv`"
        + (f"; vector-locals at the bound: {f(vl[0]['render_ms_median']):.1f} ms here, "
           f"{f(vl[1]['render_ms_median']):.1f} there" if vl else "")
        + "): read ratios of neighbouring rows, not single figures. ")
data_par += (
    (f"Medians of {and_list(runs)} timed frames after a warm-up" if runs else "Medians of the timed frames")
    + (f" ({dfs_runs} timed runs for stack_dfs)" if dfs_runs and dfs_runs not in runs else "")
    + ", min-max in parentheses.\n")
p(data_par)

# The traversal kernel's table.
first = mine[0]
w, h = int(first["width"]), int(first["height"])
p(f"## The traversal kernel ({first['scene']}, {w}x{h}, {first['bvh_builder'].upper() if first['bvh_builder'] == 'sah' else first['bvh_builder']} BVH, bound N = {bound})\n")
p("| lowering | " + " | ".join(f"N = {n_label(n)}" for n in t_ns) + " |")
p("|---|" + "---:|" * len(t_ns))
for l in lowerings:
    p(f"| {l} | " + " | ".join(fmt_t(tcell(l, n)) for n in t_ns) + " |")
p("")

# Overflow and mismatch per N, grouped; the hit checksums; the fastest per N.
by_err = {}
for n in t_ns:
    rs = [r for r in mine if int(r["stack_size"]) == n and is_ok(r)]
    key = (tuple(sorted({r["overflow_pixels"] for r in rs})),
           tuple(sorted({f"{float(r['reference_mismatch_fraction']):.6f}" for r in rs if r["reference_mismatch_fraction"]})))
    by_err.setdefault(key, []).append(n)
parts = []
for i, ((ov, mm), ns) in enumerate(sorted(by_err.items(), key=lambda x: min(x[1]))):
    where = "at N = " + and_list([str(n) for n in sorted(ns)])
    mm_text = " to ".join(pct(float(x)) for x in mm) + (" of the pixels differ from the f64 reference" if i == 0 else "")
    if ov == ("0",):
        parts.append(f"{where} no pixel overflows ({mm_text})")
    else:
        parts.append(f"{where} {and_list([f'{int(x):,}' for x in ov])} pixels overflow ({mm_text})")
sums_ok = all(len({r["hit_checksum"] for r in mine if int(r["stack_size"]) == n and is_ok(r)}) == 1 for n in t_ns)
fast_parts = []
for n in t_ns:
    best, worst = fastest({l: tcell(l, n) for l in lowerings})
    if best:
        fast_parts.append(
            f"{at(n)} {best[0]} ({best[1].med:.1f} ms), the slowest {worst[0]} ({worst[1].med:.1f}; "
            + ("their ranges overlap" if overlap(best[1], worst[1]) else f"{fx(worst[1].med / best[1].med)}, beyond the noise")
            + ")")
p(f"ms per frame ({w * h:,} primary rays). " + "; ".join(parts).capitalize()[0] + "; ".join(parts)[1:] + ". "
  + ("At each N every lowering finds the same triangles (one hit checksum per N). " if sums_ok else
     "Hit checksums differ between lowerings at some N (see the CSV). ")
  + "Fastest: " + "; ".join(fast_parts) + ".\n")

# The peers, beside the fastest native lowering at the bound and vector-locals there (the seed's approach).
PEER = {"bvh": "`bvh` crate", "obvhs-bvh2": "`obvhs` BVH2", "obvhs-cwbvh": "`obvhs` CWBVH", "lalo-ref": "lalo's f64 reference"}
at_bound = {l: tcell(l, bound) for l in lowerings}
best_b, _ = fastest(at_bound)
all_native = {(l, n): tcell(l, n) for l in lowerings for n in t_ns}
best_any = min(((c.med, k, c) for k, c in all_native.items() if c.ok), default=None)
native_rows = []
if best_b:
    native_rows.append((f"native {best_b[0]}, N = {bound} (fastest native at the bound)", best_b[1]))
if "vector-locals" in at_bound and at_bound["vector-locals"].ok and (not best_b or best_b[0] != "vector-locals"):
    native_rows.append((f"native vector-locals, N = {bound}", at_bound["vector-locals"]))
if best_any and best_any[1][1] != bound:
    native_rows.append((f"native {best_any[1][0]}, N = {best_any[1][1]} (fastest native row)", best_any[2]))
peer_cells = [(PEER.get(r["peer"], f"`{r['peer']}`"), r["peer"], Cell(r, "render_ms_median", "render_ms_min", "render_ms_max"))
              for r in peers]
if peers or native_rows:
    p(f"Peers in the same run, same rays, same {and_list(peer_threads) or '-'} threads:\n")
    p("| | ms | Mrays/s |")
    p("|---|---:|---:|")
    for name, c in native_rows:
        p(f"| {name} | {fmt_t(c)} | {float(c.row['mrays_per_s']):.2f} |")
    for name, _, c in peer_cells:
        p(f"| {name} | {fmt_t(c)} | " + (f"{float(c.row['mrays_per_s']):.2f}" if c.ok else "-") + " |")
    p("")


def rel(a, b):
    """'Rx faster than' / 'Rx slower than' of medians a and b."""
    return f"{fx(b / a)} faster than" if a < b else f"{fx(a / b)} slower than"


bvh = next((c for _, k, c in peer_cells if k == "bvh" and c.ok), None)
obvhs = sorted(((c.med, name, c) for name, k, c in peer_cells if k.startswith("obvhs") and c.ok))
if native_rows and (bvh or obvhs):
    vl = at_bound.get("vector-locals")
    subject = ("native vector-locals", vl) if vl and vl.ok else (f"native {best_b[0]}", best_b[1])
    s = subject[1].med
    text = [f"At the bound {subject[0]} is"]
    if bvh:
        text.append(f" {rel(s, bvh.med)} the `bvh` crate (goal {'met' if s < bvh.med else 'missed'})")
    if obvhs:
        yard = obvhs[0]
        text.append((" and" if bvh else "") + f" {rel(s, yard[0])} {yard[1]}"
                    + "".join(f" ({rel(s, o[0])} {o[1]})" for o in obvhs[1:]))
        text.append(f": the goal of \"within 2x\" of obvhs (its faster tree here, {yard[1]}) is "
                    + ("met" if s <= 2 * yard[0] else "missed") + " here")
        ro = [r for r in other if r["bvh_builder"] == first["bvh_builder"]]
        o_vl = next((r for r in ro if r["peer"] == "" and r["backend"] == "native" and lowering(r) == "vector-locals"
                     and r["stack_size"] == r["stack_bound"]), None)
        o_ob = sorted((f(r["render_ms_median"]), r["peer"]) for r in ro if r["peer"].startswith("obvhs"))
        if subject[0] == "native vector-locals" and o_vl and o_ob:
            text.append(f"; the render study's rows give {fx(f(o_vl['render_ms_median']) / o_ob[0][0])} "
                        f"({f(o_vl['render_ms_median']):.1f} ms against {o_ob[0][0]:.1f})")
        text.append(". ")
        if best_b and best_b[0] != "vector-locals":
            text.append(f"The fastest native lowering at the bound, {best_b[0]} ({best_b[1].med:.1f} ms), is "
                        f"{rel(best_b[1].med, yard[0])} {yard[1]}")
            text.append(". ")
        if best_any and best_any[1][1] != bound:
            text.append(f"The fastest native row of all, {best_any[1][0]} at N = {best_any[1][1]} "
                        f"({best_any[0]:.1f} ms), is {rel(best_any[0], yard[0])} {yard[1]} "
                        f"({'within' if best_any[0] <= 2 * yard[0] else 'beyond'} 2x).")
    p("".join(text).rstrip() + "\n")

# stack_dfs.
if dfs_rows:
    inv = int(dfs_rows[0]["invocations"])
    p(f"## stack_dfs ({inv:,} invocations, its `vec_fill<16>` set to N)\n")
    p("| lowering | " + " | ".join(f"N = {n}" for n in s_ns) + " |")
    p("|---|" + "---:|" * len(s_ns))
    for l in dfs_lowerings:
        p(f"| {l} | " + " | ".join(fmt_s(scell(l, n)) for n in s_ns) + " |")
    p("")
    same_out = all(len({r["sum_fnv1a"] for r in dfs_rows if int(r["stack"]) == n and is_ok(r)}) == 1 for n in s_ns)
    fast_parts = []
    for n in s_ns:
        best, worst = fastest({l: scell(l, n) for l in dfs_lowerings})
        if best:
            fast_parts.append(
                f"at N = {n} {best[0]} ({best[1].med:.0f} ms), the slowest {worst[0]} ({worst[1].med:.0f}, "
                f"{fx(worst[1].med / best[1].med)})")
    p("ms per run (wall clock); "
      + ("every lowering gives the same outputs at each N (`sum_fnv1a` in the CSV). " if same_out else
         "the outputs (`sum_fnv1a` in the CSV) differ between lowerings at some N: see the CSV. ")
      + "Fastest: " + "; ".join(fast_parts) + ".\n")

refused = [(l, n, c.error, "traversal kernel") for l in lowerings for n in t_ns for c in [tcell(l, n)] if c.row and not c.ok]
refused += [(l, n, c.error, "stack_dfs") for l in dfs_lowerings for n in s_ns for c in [scell(l, n)] if c.row and not c.ok]
if refused:
    p("Refused (no time; the cells marked so above):\n")
    for l, n, e, what in refused:
        p(f"- {what}, {l} at N = {n}: {e}")
    p("")

# --- What the native backend shows: every claim decided by the numbers. ---------------------------------------
p("## What the native backend shows that lavapipe could not\n")
lo_n, hi_n = (s_ns[0], s_ns[-1]) if s_ns else (None, None)
mid_n = s_ns[-2] if len(s_ns) >= 3 else None
t_mid = [n for n in t_ns if n != bound]
t_lo, t_hi = (min(t_mid), max(t_mid)) if t_mid else (None, None)
t_pre = sorted(n for n in t_mid if n < t_hi)[-1] if len(t_mid) >= 2 else None
bullets = []


def trend(a, b):
    """How `b` stands to `a` (a cell at a smaller N): grows, falls, or stays within the noise."""
    if not (a.ok and b.ok):
        return "refused"
    if overlap(a, b):
        return "flat"
    return "grows" if b.med > a.med else "falls"


def series(cellf, l, ns, digits):
    return and_list([f"{cellf(l, n).med:.{digits}f}" if cellf(l, n).ok else "refused" for n in ns])


# vector-locals: its time past the middle N.
if "vector-locals" in lowerings and mid_n and t_pre:
    tt = trend(tcell("vector-locals", t_pre), tcell("vector-locals", t_hi))
    ts = trend(scell("vector-locals", mid_n), scell("vector-locals", hi_n))
    word = {"flat": "does not grow", "falls": "does not grow", "grows": "grows"}
    if tt == ts or {tt, ts} <= {"flat", "falls"}:
        head = f"**vector-locals {word.get(tt, 'is refused')} past N = {mid_n}**"
    else:
        head = (f"**vector-locals past N = {mid_n}: {word.get(tt, 'refused')} on the traversal kernel, "
                f"{word.get(ts, 'refused')} on stack_dfs**")
    tl = {n: tcell("vector-locals", n) for n in t_ns}
    best_n = min((c.med, n) for n, c in tl.items() if c.ok)[1]
    others = sorted([n for n in t_ns if n != best_n], key=lambda n: -n)
    txt = (f"{head}, where its stack is a slot (at N <= 4 one value per element): on the traversal kernel its "
           f"lowest median is {at(best_n)} ({tl[best_n].med:.1f} ms, against "
           + and_list([f"{tl[n].med:.1f} {at(n)}" for n in others if tl[n].ok]) + "), "
           f"on stack_dfs {series(scell, 'vector-locals', s_ns, 0)} ms at N = {and_list([str(n) for n in s_ns])}")
    if tt in ("flat", "falls") and ts in ("flat", "falls"):
        txt += ": a stack slot costs one address computation per access whatever its size."
    else:
        txt += "."
    bullets.append(txt)

# expand-tuples: growth with N on stack_dfs, the variants against each other, and the traversal kernel.
et = [l for l in dfs_lowerings if l.startswith("expand-tuples/")]
if et and lo_n is not None and hi_n != lo_n:
    grow = {l: [scell(l, n).med / scell(l, lo_n).med if scell(l, n).ok and scell(l, lo_n).ok else None
                for n in s_ns[1:]] for l in et}
    all_grow = all(trend(scell(l, lo_n), scell(l, hi_n)) == "grows" for l in et)
    head = "**expand-tuples grows with N**" if all_grow else "**expand-tuples and N**"
    per = "; ".join(f"{l.split('/')[1]} " + " and ".join(
        f"{fx(g)} (N = {n})" for g, n in zip(grow[l], s_ns[1:]) if g is not None) for l in et)
    txt = f"{head}: on stack_dfs, against each variant's time at N = {lo_n}: {per}."
    lin, bina, ct = "expand-tuples/linear", "expand-tuples/binary", "expand-tuples/cond-tree"
    if lin in et and bina in et:
        outcome = {}
        for n in s_ns:
            a, b = scell(bina, n), scell(lin, n)
            if not (a.ok and b.ok):
                continue
            word = "within the noise" if overlap(a, b) else ("faster" if a.med < b.med else "slower")
            outcome.setdefault(word, []).append(str(n))
        cmp_ = [f"{w} at N = {and_list(ns)}" for w, ns in sorted(outcome.items(), key=lambda x: int(x[1][0]))]
        hi_b, hi_l = scell(bina, hi_n), scell(lin, hi_n)
        txt += (f" The binary ladder against linear's chain: {and_list(cmp_)} ({hi_b.med:.0f} against "
                f"{hi_l.med:.0f} ms at N = {hi_n})")
        if hi_b.ok and hi_l.ok and (overlap(hi_b, hi_l) or hi_b.med >= hi_l.med * 0.8):
            txt += ": each access still touches all N values; the ladder only shortens the dependency chain."
        else:
            txt += "."
    if ct in et:
        best_var = {n: fastest({l: scell(l, n) for l in et})[0] for n in s_ns}
        wins = [n for n in s_ns if best_var[n] and best_var[n][0] == ct]
        if wins:
            suffix = wins == s_ns[s_ns.index(wins[0]):]
            txt += (f" cond-tree, branches instead of selects, is the fastest expand-tuples variant "
                    + (f"from N = {wins[0]} on" if suffix and len(wins) > 1 else f"at N = {and_list([str(n) for n in wins])}")
                    + f" ({scell(ct, hi_n).med:.0f} ms at N = {hi_n}, {fx(scell(ct, hi_n).med / scell(ct, lo_n).med)} "
                    f"its N = {lo_n}), since a branch skips the untaken values.")
        else:
            txt += f" cond-tree, branches instead of selects, is the fastest expand-tuples variant at no N."
    ranked = sorted((c.med, l) for l in dfs_lowerings for c in [scell(l, lo_n)] if c.ok)
    if ct in et and scell(ct, lo_n).ok and ranked:
        pos = [l for _, l in ranked].index(ct)
        word = ("the fastest" if pos == 0 else "the slowest" if pos == len(ranked) - 1 else
                f"the {ordinal(pos + 1)} fastest")
        txt += (f" At N = {lo_n} cond-tree is {word} of the {len(ranked)} lowerings ({scell(ct, lo_n).med:.0f} ms"
                + (f"; the fastest, {ranked[0][1]}, {ranked[0][0]:.0f} ms" if pos else "") + ").")
    tet = [l for l in lowerings if l.startswith("expand-tuples/")]
    if tet and t_hi:
        rs = [(tcell(l, t_hi), tcell(l, bound)) for l in tet]
        rs = [(a, b) for a, b in rs if a.ok and b.ok]
        if rs:
            ratios = [a.med / b.med for a, b in rs]
            rest = [l for l in lowerings if not l.startswith("expand-tuples/") and tcell(l, t_hi).ok and tcell(l, bound).ok]
            small = max(ratios) < 1.25
            txt += (f" On the traversal kernel, whose stack is touched once per node visit among many "
                    f"floating-point operations, at N = {t_hi} the {len(rs)} variants take "
                    f"{min(a.med for a, _ in rs):.1f}-{max(a.med for a, _ in rs):.1f} ms, "
                    f"{min(ratios):.2f}-{max(ratios):.2f}x their time at the bound"
                    + (" (little growth)" if small else "")
                    + ("; the others: " + ", ".join(f"{l} {tcell(l, t_hi).med / tcell(l, bound).med:.2f}x" for l in rest)
                       if rest else "") + ".")
    bullets.append(txt)

# global-stack: the layout against the size.
tm, il = "global-stack/thread-major", "global-stack/interleaved"
if tm in dfs_lowerings and lo_n is not None:
    g = {l: scell(l, hi_n).med / scell(l, lo_n).med for l in dfs_lowerings if scell(l, hi_n).ok and scell(l, lo_n).ok}
    order = sorted(g, key=g.get)
    size_cost = g.get(tm)
    layout_s = scell(il, hi_n).med / scell(tm, hi_n).med if il in dfs_lowerings and scell(il, hi_n).ok and scell(tm, hi_n).ok else None
    layout_t = (tcell(il, t_hi).med / tcell(tm, t_hi).med
                if il in lowerings and t_hi and tcell(il, t_hi).ok and tcell(tm, t_hi).ok else None)
    if layout_s and size_cost:
        head = ("**global-stack pays for the layout more than for the size**" if layout_s > size_cost else
                "**global-stack pays for the size more than for the layout**")
    else:
        head = "**global-stack**"
    rank = order.index(tm) + 1 if tm in order else None
    txt = (f"{head}: thread-major keeps a thread's slab contiguous; on stack_dfs it takes "
           f"{series(scell, tm, s_ns, 0)} ms at N = {and_list([str(n) for n in s_ns])} ({fx(size_cost)} from "
           f"N = {lo_n} to {hi_n}, the {ordinal(rank)} smallest growth of the {len(order)} lowerings; all of them: "
           + ", ".join(f"{l} {fx(g[l])}" for l in order) + ")")
    if "vector-locals" in lowerings:
        vr = [tcell(tm, n).med / tcell("vector-locals", n).med for n in t_ns if tcell(tm, n).ok and tcell("vector-locals", n).ok]
        if vr:
            txt += f", and on the traversal kernel it takes {min(vr):.2f}-{max(vr):.2f}x of vector-locals' time over the N"
    txt += "."
    if layout_s:
        txt += (f" Interleaved spreads a slab over the whole buffer (a stride of invocations x 4 bytes), so each "
                f"access is its own cache line: at N = {hi_n} it is {fx(layout_s)} thread-major's time on stack_dfs "
                f"({scell(il, hi_n).med:.0f} against {scell(tm, hi_n).med:.0f} ms)")
        if layout_t:
            txt += (f" and {fx(layout_t)} on the traversal kernel" + (f" at N = {t_hi}" if t_hi != hi_n else "")
                    + f" ({tcell(il, t_hi).med:.1f} against {tcell(tm, t_hi).med:.1f} ms)")
        v_s, v_t = scell("vector-locals", hi_n), tcell("vector-locals", t_hi) if t_hi else None
        if v_s.ok and scell(il, hi_n).ok:
            txt += (f"; against vector-locals, {rel(scell(il, hi_n).med, v_s.med)} it on stack_dfs "
                    f"({scell(il, hi_n).med:.0f} against {v_s.med:.0f} ms)")
            if v_t and v_t.ok and tcell(il, t_hi).ok:
                txt += (f" and {rel(tcell(il, t_hi).med, v_t.med)} it on the traversal kernel "
                        f"({tcell(il, t_hi).med:.1f} against {v_t.med:.1f} ms)")
        txt += (". On a GPU interleaved is the coalesced layout; on a CPU thread it is the strided one."
                if layout_s > 1 else ".")
    bullets.append(txt)

# workgroup-stack: a block per workgroup, lane-interleaved inside it.
wg = "workgroup-stack"


def standing(c, ref, name, digits):
    """How cell `c` stands to `ref`: 'level with NAME' within the noise, else 'Rx faster/slower than NAME'."""
    if overlap(c, ref):
        return f"level with {name} ({c.med:.{digits}f} against {ref.med:.{digits}f} ms, within the noise)"
    return f"{rel(c.med, ref.med)} {name} ({c.med:.{digits}f} against {ref.med:.{digits}f} ms)"


if wg in lowerings or wg in dfs_lowerings:
    parts, head_parts = [], []
    for what, ls, cellf, ns, d in [("stack_dfs", dfs_lowerings, scell, s_ns, 0),
                                   ("the traversal kernel", lowerings, tcell, t_ns, 1)]:
        plain = [n for n in ns if n != bound]
        if wg not in ls or not plain:
            continue
        top, low = max(plain), min(plain)
        c = cellf(wg, top)
        if not c.ok:
            ran = [n for n in plain if cellf(wg, n).ok]
            parts.append(f"on {what} it was refused at N = {top}"
                         + (f" (it ran up to N = {max(ran)}: {cellf(wg, max(ran)).med:.{d}f} ms)" if ran else ""))
            continue
        refs = [standing(c, cellf(l, top), l.split("/")[-1], d) for l in (tm, il) if l in ls and cellf(l, top).ok]
        grow = f", {fx(c.med / cellf(wg, low).med)} its time at N = {low}" if cellf(wg, low).ok and low != top else ""
        parts.append(f"on {what} at N = {top} it is " + ", ".join(refs) + grow)
        if what == "stack_dfs":
            head_parts = [r.split(" (")[0] for r in refs]
    head = (f"**workgroup-stack at N = {hi_n} on stack_dfs: {and_list(head_parts)}**" if head_parts
            else "**workgroup-stack**")
    if parts:
        bullets.append(
            f"{head}. Its slabs are interleaved across the 64 lanes of a workgroup, not across all invocations: a "
            f"thread's consecutive entries are 256 bytes apart, but its workgroup's block (64 x N words) stays small; " + "; ".join(parts) + ".")

# hybrid: at N <= k the vector is scalars (as expand-tuples/binary); above, a window over vector-locals' slot
# (local) or thread-major's slab (global).
hy = [l for l in dict.fromkeys(lowerings + dfs_lowerings) if l.startswith("hybrid")]
K = 4
HOLDS = {"hybrid/local": "vector-locals", "hybrid/global": tm}
if hy:
    parts, near, beyond = [], [], False
    for l in hy:
        base = HOLDS.get(l)
        sub = []
        for what, ls, cellf, ns, d in [("stack_dfs", dfs_lowerings, scell, s_ns, 0),
                                       ("the traversal kernel", lowerings, tcell, t_ns, 1)]:
            if l not in ls:
                continue
            cells = []
            for n in sorted(ns):
                c = cellf(l, n)
                ref = "expand-tuples/binary" if n <= K else base
                if not c.ok:
                    cells.append(f"refused {at(n)}")
                elif ref in ls and cellf(ref, n).ok:
                    r = c.med / cellf(ref, n).med
                    mark = "" if overlap(c, cellf(ref, n)) else "*"
                    beyond |= bool(mark)
                    cells.append(f"{r:.2f}x{mark} {at(n)}")
                    if n > K and ref == base:
                        near.append(r)
            if cells:
                sub.append(f"on {what} " + ", ".join(cells))
        if sub:
            parts.append(f"{l} ({base} above N = {K}): " + "; ".join(sub))
    if parts:
        head = "**hybrid (k = 4)**"
        if near:
            head = (f"**hybrid (k = 4) takes {min(near):.2f}-{max(near):.2f}x the time of the lowering that holds "
                    f"its memory** above N = {K}")
        bullets.append(
            f"{head}: at N <= {K} its vector is {K} scalars, as expand-tuples/binary makes them; above, each "
            f"write outside the window spills and refills it. Its time over expand-tuples/binary's at N <= {K} "
            f"and over that of the lowering that holds its memory above"
            + (" (* beyond the noise: the min-max ranges do not overlap)" if beyond else " (all within the noise)")
            + ": " + "; ".join(parts) + ".")

for b in bullets:
    p("- " + b)
p("")

# Compiler against library on one tree: lalo's kernel over obvhs's BVH2 against obvhs's own traversal.
same = read(data / "same_tree.csv")
if same:
    p("## On the same tree: lalo native against obvhs's BVH2\n")
    s0 = same[0]
    p(f"`--builder obvhs`: the tree the `obvhs-bvh2` peer builds and traverses (PLOC, `medium_build`), loaded "
      f"into lalo's layout, its boxes refit to the f64 triangles; {s0['width']}x{s0['height']} primary rays, "
      f"the stack at the tree's bound, warm-up + {s0['runs']} frames, {s0['threads']} threads, in one run "
      f"(`data/same_tree.csv`). Mrays/s at the median frame (min-max of the frames); *ratio* is lalo's best "
      f"lowering over `obvhs-bvh2`; `obvhs-cwbvh` is obvhs's 8-wide tree, another tree, for scale. "
      f"*Visits* and *triangles per ray* are lalo's kernel's own counts (internal nodes whose children it tested, "
      f"leaves whose triangles it tested; triangles tested), averaged over all pixels, from the instrumented "
      f"kernel run once beside the timed one (`-` in data from before it counted triangles).\n")
    p("| scene | triangles | nodes | lalo's best lowering | lalo Mrays/s | visits per ray | triangles per ray "
      "| obvhs-bvh2 Mrays/s | ratio | obvhs-cwbvh Mrays/s |")
    p("|---|---|---|---|---|---|---|---|---|---|")
    ratios = []
    for scene in dict.fromkeys(r["scene"] for r in same):
        rows = [r for r in same if r["scene"] == scene]
        ours = [r for r in rows if not r["peer"] and is_ok(r)]
        peer = {r["peer"]: r for r in rows if r["peer"] and is_ok(r)}
        if not ours or "obvhs-bvh2" not in peer:
            continue
        best = max(ours, key=lambda r: f(r["mrays_per_s"]))
        rays = int(best["width"]) * int(best["height"])

        def mr(r):
            lo, hi = rays / (f(r["render_ms_max"]) * 1e3), rays / (f(r["render_ms_min"]) * 1e3)
            return f"{f(r['mrays_per_s']):.2f} ({lo:.2f}-{hi:.2f})"
        ratio = f(best["mrays_per_s"]) / f(peer["obvhs-bvh2"]["mrays_per_s"])
        ratios.append((os.path.basename(scene), ratio))
        cw = mr(peer["obvhs-cwbvh"]) if "obvhs-cwbvh" in peer else "-"
        tris = f"{f(best['triangles_tested_per_ray']):.1f}" if best.get("triangles_tested_per_ray") else "-"
        p(f"| {os.path.basename(scene)} | {int(best['triangles']):,} | {int(best['bvh_nodes']):,} | {lowering(best)} | {mr(best)} "
          f"| {f(best['nodes_visited_per_ray']):.1f} | {tris} | {mr(peer['obvhs-bvh2'])} | {ratio:.2f}x | {cw} |")
    p("")
    if ratios:
        met = [s for s, x in ratios if x >= 1.0]
        p(f"lalo native reaches obvhs-bvh2 on its own tree in {len(met)} of {len(ratios)} scenes "
          f"(ratio {min(x for _, x in ratios):.2f}-{max(x for _, x in ratios):.2f}x).\n")

# The machine code per lowering on that tree: what Cranelift made of each (paper/native/breakdown.py).
code = read(data / "breakdown.csv")
if code:
    p("## The machine code of the traversal kernel\n")
    p("The kernel on obvhs's tree of builtin:study at the bound, per lowering, as Cranelift compiled it (x86-64; "
      "`LALO_PERF_MAP=1` writes it, objdump disassembles it, `breakdown.py` counts; nothing is timed). *Frame "
      "loads and stores* touch memory at `rsp`/`rbp`: spills and reloads, and the accesses of arrays kept in "
      "stack slots (the listing cannot tell them apart). *FP* is float arithmetic on one lane (scalar) or four "
      "(packed).\n")
    p("| lowering | instructions | frame loads | frame stores | cmov | compares | branches | scalar FP | packed FP |")
    p("|---|---|---|---|---|---|---|---|---|")
    for r in code:
        p(f"| {r['lowering']} | {r['instructions']} | {r['frame_loads']} | {r['frame_stores']} | {r['cmov']} "
          f"| {r['compares']} | {r['branches']} | {r['scalar_fp']} | {r['packed_fp']} |")
    p("")
    vl = next((r for r in code if r["lowering"] == "vector-locals"), None)
    if vl:
        frame = int(vl["frame_loads"]) + int(vl["frame_stores"])
        p(f"vector-locals: {frame} of its {vl['instructions']} instructions touch the frame "
          f"({100 * frame / int(vl['instructions']):.0f} %), {vl['cmov']} are conditional moves, and "
          f"{'no' if vl['packed_fp'] == '0' else vl['packed_fp']} float instruction works on more than one "
          f"lane.\n")

# Why the gap to obvhs: facts of the code, not measured here; and how close the lowerings lie at the bound.
p("## Why the native kernel trails obvhs\n")
txt = ("From the code, not measured by `regenerate`: the box test is 3 axes x 2 slabs of scalar "
       "arithmetic, where `obvhs` tests with SIMD vectors (`Vec3A`) and a node layout built for it, and Cranelift "
       "does not vectorise. The buffer reads no longer carry the IR's load semantics, `select(i < len, "
       "buf[min(i, len - 1)], 0)`, a compare, a clamp and a conditional move per load: the kernel clamps each node "
       "and triangle index once to its table's last row, and its inputs' declared `min_len` proves every read of "
       "the row in range (docs/ir.md, *Reads proven in range*; the report's `reads_in_range`). None of this "
       "depends on the lowering")
ran = sorted((c.med, l) for l, c in at_bound.items() if c.ok)
if ran:
    near = [(t, l) for t, l in ran if t <= 1.10 * ran[0][0]]
    far = [(t, l) for t, l in ran if t > 1.10 * ran[0][0]]
    txt += (f": at the bound {len(near)} of the {len(ran)} lowerings lie within "
            f"{100 * (near[-1][0] / near[0][0] - 1):.0f} % of the fastest ({near[0][0]:.1f}-{near[-1][0]:.1f} ms)")
    if far:
        txt += "; the others: " + ", ".join(f"{l} ({t:.1f} ms)" for t, l in far)
txt += "."
p(txt)


def wrap(lines, width=115):
    """Paragraphs and bullets wrapped at `width`; headings, tables and comments as they are."""
    done = []
    glue = "\x00"
    for block in "\n".join(lines).split("\n"):
        # Keep "N = 16", "1.2 ms" and the like on one line.
        block = re.sub(r"(?<=\b[A-Za-z]) = (?=\S)", glue + "=" + glue, block)
        block = re.sub(r"(?<=[0-9]) (?=(ms|x|%|s)\b)", glue, block)
        if not block or block[0] in "|#<!" or block.startswith("    "):
            done.append(block)
        elif block.startswith("- "):
            done.append(textwrap.fill(block, width, subsequent_indent="  ", break_long_words=False,
                                      break_on_hyphens=False))
        else:
            done.append(textwrap.fill(block, width, break_long_words=False, break_on_hyphens=False))
    return "\n".join(done).replace(glue, " ")


print(wrap(out))
