#!/usr/bin/env python3
"""Writes paper/render/README.md from the render study's CSVs (made by paper/render/regenerate): the full table
of data/render.csv and data/render_interp.csv (paper/tools/tables.py's render table, as in tables.md), and the
sentences around it, every number computed from the data: how far the lowerings' frame times spread on
lavapipe and natively, which lowering is faster and whether the min-max ranges of frames separate, the two
BVH builders, WGSL against SPIR-V, native against lavapipe, the CPU peers, the interpreter, the plain stack
kernel (data/gpu_bench.csv), the error against the f64 reference at `--stack auto` and below, and the
error figure's second and third panels (paper/traversal/data/traversal.csv, paper/robust/data/robust.csv).

Usage: python3 paper/render/table.py [--run FILE] [DATA_DIR] > paper/render/README.md

DATA_DIR defaults to paper/render/data. --run FILE: a file whose text (one line, e.g. the dates and commit
of the run) the Data paragraph quotes; without it the paragraph points to the run paper/README.md records."""
import csv
import importlib.util
import math
import re
import statistics
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
args = sys.argv[1:]
run_note = None
if "--run" in args:
    i = args.index("--run")
    run_note = Path(args[i + 1]).read_text().strip()
    args = args[:i] + args[i + 2:]
data = Path(args[0]) if args else here / "data"
traversal_csv = here.parent / "traversal" / "data" / "traversal.csv"
robust_csv = here.parent / "robust" / "data" / "robust.csv"

# The table is the shared tool's, so that it is the one in tables.md.
spec = importlib.util.spec_from_file_location("tables", here.parent / "tools" / "tables.py")
tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tables)


def read(path):
    return list(csv.DictReader(open(path, newline=""))) if path.exists() else []


def f(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return None


label = tables.label
all_rows = read(data / "render.csv")
rows = [r for r in all_rows if r["status"] == "ok"]
failed = [r for r in all_rows if r["status"] != "ok"]
kern = [r for r in rows if r["peer"] == ""]
peers = [r for r in rows if r["peer"] != ""]
interp = [r for r in read(data / "render_interp.csv") if r["status"] == "ok"]
bench = read(data / "gpu_bench.csv")

NAME = {"wgsl": "WGSL", "spv": "SPIR-V", "native": "native", "simt": "SIMT model", "interp": "interpreter"}
BNAME = {"median": "median", "sah": "SAH"}
PROFILE = {"rtx3070_laptop": "RTX 3070 Laptop", "h100_sxm": "H100 SXM"}
builders = list(dict.fromkeys(r["bvh_builder"] for r in kern))
lowerings = list(dict.fromkeys(label(r) for r in all_rows if r["peer"] == ""))
backends = list(dict.fromkeys(r["backend"] for r in kern))
lava = [e for e in ("wgsl", "spv") if e in backends]
measured = lava + [e for e in ("native",) if e in backends]
bound = {b: int(next(r["stack_bound"] for r in kern if r["bvh_builder"] == b)) for b in builders}
below = sorted({int(r["stack_size"]) for r in kern if int(r["stack_size"]) < int(r["stack_bound"])}, reverse=True)
LEVELS = ["bound"] + below
profiles = [c.removeprefix("simt_ms_") for c in (all_rows[0].keys() if all_rows else []) if c.startswith("simt_ms_")]


def level(r):
    return "bound" if r["stack_size"] == r["stack_bound"] else int(r["stack_size"])


cells = {(r["bvh_builder"], label(r), r["backend"], level(r)): r for r in kern}


def cell(b, l, e, n):
    return cells.get((b, l, e, n))


def ms(r):
    return f(r["render_ms_median"])


def lo(r):
    return f(r["render_ms_min"])


def hi(r):
    return f(r["render_ms_max"])


def apart(a, b):
    """Whether the min-max ranges of two rows' frames do not overlap."""
    return hi(a) < lo(b) or hi(b) < lo(a)


def poss(l):
    return l + ("'" if l.endswith("s") else "'s")


def bn(b):
    return BNAME.get(b, b)


def nl(n, b=None):
    if n == "bound":
        return "the bound" if b is None else f"the bound ({bound[b]})"
    return f"N = {n}"


def one(v, d=1):
    return f"{v:.{d}f}"


def span(vals, d=1):
    vals = [v for v in vals if v is not None]
    a, z = min(vals), max(vals)
    return one(a, d) if one(a, d) == one(z, d) else f"{one(a, d)}-{one(z, d)}"


def sig(v, n=2):
    """v to n significant digits, trailing zeros kept (0.10, 0.0013, 2.4)."""
    if v == 0:
        return "0"
    d = max(0, n - 1 - math.floor(math.log10(abs(v))))
    return f"{v:.{d}f}"


def pct_span(vals):
    vals = sorted(vals)
    a, z = sig(100 * vals[0]), sig(100 * vals[-1])
    return f"{a}%" if a == z else f"{a}-{z}%"


def and_list(items):
    items = list(items)
    if not items:
        return "none"
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def of(k, n, what="", none="none"):
    """`k of the n WHAT`, `all n WHAT`, `none of the n WHAT`."""
    w = f" {what}" if what else ""
    if n == 0:
        return f"no{w}"
    if k == n:
        return f"all {n}{w}" if n > 2 else (f"both{w}" if n == 2 else f"the one{w}")
    if k == 0:
        return f"{none} of the {n}{w}"
    return f"{k} of the {n}{w}"


def behind(v, best):
    d = 100 * (v / best - 1)
    return f"{d:.1f}%" if d < 1 else f"{d:.0f}%"


def where(b, e):
    return f"{NAME[e]} with the {bn(b)} BVH"


def group_rows(b, e, n):
    return {l: cell(b, l, e, n) for l in lowerings if cell(b, l, e, n)}


def beats(g):
    """{lowering: [lowerings whose range lies wholly above its own]} of a group {lowering: row}."""
    return {l: [m for m in g if m != l and hi(g[l]) < lo(g[m])] for l in g}


def pairs_apart(g):
    ls = list(g)
    return sum(apart(g[a], g[c]) for i, a in enumerate(ls) for c in ls[i + 1:]), len(ls) * (len(ls) - 1) // 2


def beat_text(g, show=lambda l, r: ""):
    """`A (t) is faster than B and C; D ...`: the lowerings whose range lies below another's, fastest first,
    those that beat the same set together."""
    bt = beats(g)
    groups = {}
    for l in sorted(g, key=lambda l: ms(g[l])):
        if bt[l]:
            groups.setdefault(tuple(sorted(bt[l], key=lambda m: ms(g[m]))), []).append(l)
    parts = []
    for beaten, ls in groups.items():
        who = and_list(f"{l}{show(l, g[l])}" for l in ls)
        parts.append(f"{who} {'is' if len(ls) == 1 else 'are'} faster than {and_list(beaten)}")
    return "; ".join(parts)


out = []
p = out.append
first = (kern or rows)[0]
W, H = int(first["width"]), int(first["height"])
pixels = W * H
runs = int(first["runs"])
p("# Run time and error against the reference\n")
p("<!-- generated by paper/render/table.py from paper/render/data/*.csv and the traversal and robustness "
  "studies' CSVs (paper/render/regenerate); do not edit -->\n")
p("![run time per approach and backend](figures/render_time.png)\n")
p(f"`{first['scene']}` ({int(first['triangles']):,} triangles), {W}x{H}, "
  + " and ".join(f"the {bn(b)} BVH (stack bound {bound[b]})" for b in builders)
  + f", every one of the {len(lowerings)} lowerings at `--stack auto` (the bound) and at "
  + and_list(f"N = {n}" for n in below) + " on "
  + and_list(x for x in [f"lavapipe ({' and '.join(NAME[e] for e in lava)})" if lava else ""]
             + [("lalo's native backend" if e == "native" else "the SIMT model" if e == "simt" else NAME.get(e, e))
                for e in backends if e not in lava] if x)
  + f", {runs} timed frames each (ms median with the min-max of the frames), beside the CPU peers; "
  f"mismatch is the pixels whose triangle differs from lalo's f64 reference, overflow the pixels whose "
  f"stack overflowed. The SIMT model's ms here are its run on the CPU; its modelled GPU times are the "
  f"[SIMT study](../simt/README.md)'s.\n")
p("\n".join(tables.render_table(data / "render.csv")))
p("")
if interp:
    ir = interp[0]
    p(f"The interpreter on the same scene at {ir['width']}x{ir['height']} (`data/render_interp.csv`), stack "
      + ("auto" if all(r["stack_size"] == r["stack_bound"] for r in interp) else "as shown")
      + (", one run each" if all(r["runs"] == "1" for r in interp) else "") + ":\n")
    p("\n".join(tables.render_table(data / "render_interp.csv")))
    p("")
if failed:
    why = {}
    for r in failed:
        why.setdefault((label(r) if not r["peer"] else r["peer"], r["backend"], r["error"]), []).append(r)
    p(f"{len(failed)} configurations did not run (the table's error rows): "
      + "; ".join(f"{w} on {NAME.get(e, e)} ({len(rs)} row{'s' if len(rs) > 1 else ''}: "
                  + and_list(f"{bn(b)} BVH" for b in dict.fromkeys(r["bvh_builder"] for r in rs))
                  + (", every N" if {level(r) for r in rs} == set(LEVELS)
                     else f", N = {', '.join(dict.fromkeys(r['stack_size'] for r in rs))}") + f"): {err}"
                  for (w, e, err), rs in why.items()) + ".\n")

bullets = []
b1 = builders[0]
b2 = builders[1] if len(builders) > 1 else None

# 1. How far the lowerings spread at the bound, per builder; native and the SIMT model's CPU run; the builders.
if lava:
    groups_b = {b: [r for r in kern if r["bvh_builder"] == b and r["backend"] in lava and level(r) == "bound"]
                for b in builders}
    up_to = max(max(ms(r) for r in g) / min(ms(r) for r in g) for g in groups_b.values() if g)
    s = (f"**On lavapipe the lowerings differ by up to {up_to:.2f}x at `--stack auto`** (slowest median over "
         f"fastest, over every lowering and lavapipe backend of one builder): "
         + ", ".join(f"with the {bn(b)} BVH " + ("every lowering and backend takes " if i == 0 else "")
                     + f"{span(ms(r) for r in g)} ms" + (" a frame" if i == 0 else "")
                     + f" (fastest frames {span(lo(r) for r in g)} ms; {span((f(r['mrays_per_s']) for r in g), 1)} "
                     f"Mrays/s)" for i, (b, g) in enumerate((b, g) for b, g in groups_b.items() if g)) + ".")
    nat = {b: [r for r in kern if r["bvh_builder"] == b and r["backend"] == "native" and level(r) == "bound"]
           for b in builders}
    if any(nat.values()):
        s += (" lalo's native backend takes " + " and ".join(span(ms(r) for r in g) for g in nat.values() if g)
              + " ms (" + " and ".join(span(f(r["mrays_per_s"]) for r in g) for g in nat.values() if g)
              + " Mrays/s)")
    simt = [r for r in kern if r["backend"] == "simt"]
    if simt:
        s += (f"; the SIMT model, run on the CPU, takes {span((ms(r) for r in simt), 0)} ms a frame over every "
              f"N and builder (its modelled GPU times are the [SIMT study](../simt/README.md)'s)")
    s += "."
    if b2:
        keys = [(l, e, n) for l in lowerings for e in measured for n in LEVELS
                if cell(b1, l, e, n) and cell(b2, l, e, n)]
        ratio = {}
        for e in measured:
            ks = [k for k in keys if k[1] == e]
            if ks:
                ratio[e] = (statistics.mean(ms(cell(b1, *k)) for k in ks)
                            / statistics.mean(ms(cell(b2, *k)) for k in ks))
        lead = (f"The {bn(b2)} BVH is faster on average" if all(v > 1 for v in ratio.values()) else
                f"The {bn(b1)} BVH is faster on average" if all(v < 1 for v in ratio.values()) else
                "Neither BVH is faster on every backend on average")
        faster2 = sum(ms(cell(b2, *k)) < ms(cell(b1, *k)) for k in keys)
        at = [k for k in keys if k[2] == "bound"]
        r_l = [ms(cell(b1, *k)) / ms(cell(b2, *k)) for k in at if k[1] in lava]
        r_n = [ms(cell(b1, *k)) / ms(cell(b2, *k)) for k in at if k[1] == "native"]
        sep_l = sum(apart(cell(b1, *k), cell(b2, *k)) for k in at if k[1] in lava)
        sep_n = sum(apart(cell(b1, *k), cell(b2, *k)) for k in at if k[1] == "native")
        s += (f" {lead} (the mean of the medians over all N, {bn(b1)} over {bn(b2)}: "
              + ", ".join(f"{v:.2f}x {NAME[e] if e != 'native' else 'native'}" for e, v in ratio.items())
              + f"), and {bn(b2)} is the faster in {of(faster2, len(keys), 'lavapipe and native configurations')} "
              f"(lowering x backend x N)")
        if r_l or r_n:
            s += (f"; at the bound {bn(b1)} over {bn(b2)} is "
                  + " and ".join(x for x in [f"{min(r_l):.2f}-{max(r_l):.2f}x on lavapipe" if r_l else "",
                                             f"{min(r_n):.2f}-{max(r_n):.2f}x native" if r_n else ""] if x)
                  + ", with separate min-max ranges for "
                  + " and ".join(x for x in [
                      f"{of(sep_n, len(r_n), 'native lowerings')}" if r_n else "",
                      f"{of(sep_l, len(r_l), 'lavapipe lowering x backend pairs')}" if r_l else ""] if x))
            slower = [k for k in at if ms(cell(b2, *k)) > ms(cell(b1, *k))]
            if slower and len(slower) <= 4:
                s += (f" ({'the one' if len(slower) == 1 else 'the ' + str(len(slower))} slower with {bn(b2)}: "
                      + "; ".join(f"{k[0]} on {NAME[k[1]]}, {ms(cell(b2, *k)):.1f} against {ms(cell(b1, *k)):.1f} ms"
                                  + (", ranges apart" if apart(cell(b1, *k), cell(b2, *k)) else ", within overlapping ranges")
                                  for k in slower) + ")")
            elif slower:
                s += f" ({len(slower)} of the {len(at)} are slower with {bn(b2)})"
            s += "."
        else:
            s += "."
    bullets.append(s)

# 2. Which lowering is faster: ranges at the bound on lavapipe, the leader per group, native's separations.
if lava:
    G = [(b, e) for b in builders for e in lava if group_rows(b, e, "bound")]
    sep_tot = [pairs_apart(group_rows(b, e, "bound")) for b, e in G]
    k_sep, k_all = sum(x[0] for x in sep_tot), sum(x[1] for x in sep_tot)
    s = "**Which lowering is faster**: "
    if k_sep == 0:
        s += (f"on lavapipe this run cannot rank them at the bound: in each of the {len(G)} builder x backend "
              f"groups every lowering's min-max range overlaps every other's.")
    else:
        texts = [f"{where(b, e)}, {beat_text(group_rows(b, e, 'bound'))}" for b, e in G
                 if pairs_apart(group_rows(b, e, "bound"))[0]]
        s += (f"on lavapipe the min-max ranges at the bound separate {k_sep} of the {k_all} pairs of lowerings "
              f"within a builder x backend group ({'; '.join(texts)}); the other pairs overlap.")
    leader = {(b, e): min(group_rows(b, e, "bound").items(), key=lambda x: ms(x[1])) for b, e in G}
    slowest = {(b, e): max(group_rows(b, e, "bound").items(), key=lambda x: ms(x[1])) for b, e in G}
    count = {}
    for g, (l, r) in leader.items():
        count.setdefault(l, []).append(g)
    order = sorted(count, key=lambda l: -len(count[l]))
    top = order[0]
    parts = []
    for i, l in enumerate(order):
        det = []
        for b, e in count[l]:
            d = f"{ms(leader[(b, e)][1]):.1f} ms {where(b, e)}"
            if i > 0 and cell(b, top, e, "bound"):
                d += f", where {top} is {behind(ms(cell(b, top, e, 'bound')), ms(leader[(b, e)][1]))} behind"
            det.append(d)
        n_l = len(count[l])
        parts.append(f"{l} {'leads ' if i == 0 else ''}{n_l if i else of(n_l, len(G), 'groups')} ({'; '.join(det)})")
    s += " By median " + (parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1])
    s += ("; the slowest are " + ", ".join(
        f"{l} ({ms(r):.1f} ms, {behind(ms(r), ms(leader[g][1]))} behind, {where(*g)})" for g, (l, r) in slowest.items())
          + ".")
    # Native: the ranges are tighter or not; which lowerings separate.
    if "native" in backends:
        spread = lambda e: statistics.median(hi(r) / lo(r) for r in kern if r["backend"] in e)
        s += (f" Native ranges are {'tighter' if spread(['native']) < spread(lava) else 'not tighter'} "
              f"(a configuration's slowest frame over its fastest: {spread(['native']):.2f}x the median natively, "
              f"{spread(lava):.2f}x on lavapipe)")
        nat_parts = []
        for b in builders:
            g = group_rows(b, "native", "bound")
            if not g:
                continue
            k, n = pairs_apart(g)
            t = beat_text(g, lambda l, r: f" ({ms(r):.1f} ms, {lo(r):.1f}-{hi(r):.1f})")
            fast = min(g, key=lambda l: ms(g[l]))
            slow = max(g, key=lambda l: ms(g[l]))
            above = [m for m in g if m != slow and hi(g[m]) < lo(g[slow])]
            nat_parts.append(
                f"with the {bn(b)} BVH they separate {k} of the {n} pairs"
                + (f" ({t})" if t else "")
                + f", the fastest by median is {fast} ({ms(g[fast]):.1f} ms) and the slowest {slow} "
                f"({ms(g[slow]):.1f} ms, {behind(ms(g[slow]), ms(g[fast]))} behind, slower beyond the ranges than "
                f"{of(len(above), len(g) - 1, 'others')})")
        if nat_parts:
            s += ": " + "; ".join(nat_parts)
        s += "."
    # The frames' spread, and the SIMT model's identical counters.
    ratios = lambda es: [hi(r) / lo(r) for r in kern if r["backend"] in es]
    s += (f" **The spread of the frames is as large as the lowerings' differences**" if
          statistics.median(ratios(lava)) >= up_to else " **The spread of the frames**")
    s += (f": a configuration's {runs} frames span {min(ratios(lava)):.2f}-{max(ratios(lava)):.2f}x from fastest "
          f"to slowest on lavapipe ({statistics.median(ratios(lava)):.2f}x the median)")
    if "native" in backends:
        s += (f" and {min(ratios(['native'])):.2f}-{max(ratios(['native'])):.2f}x natively "
              f"({statistics.median(ratios(['native'])):.2f}x)")
    simt = [r for r in kern if r["backend"] == "simt"]
    counters = [c for c in (all_rows[0].keys() if all_rows else [])
                if c.startswith("simt_") and c != "simt_warp_width"] + ["hit_checksum"]
    same = {}
    for r in simt:
        same.setdefault((r["bvh_builder"], level(r), tuple(r[c] for c in counters)), []).append(r)
    twins = [(max(g, key=ms), min(g, key=ms)) for g in same.values() if len(g) > 1]
    if twins:
        a, z = max(twins, key=lambda t: ms(t[0]) / ms(t[1]))
        n_pairs = sum(len(g) * (len(g) - 1) // 2 for g in same.values() if len(g) > 1)
        s += (f"; the SIMT model's counters are identical for {z and label(z)} and {label(a)} with the "
              f"{bn(a['bvh_builder'])} BVH at {nl(level(a))} ({n_pairs} such pair{'s' if n_pairs > 1 else ''} "
              f"of lowerings in all), yet its frames on the CPU took {ms(z):.1f} and {ms(a):.1f} ms there "
              f"({lo(z):.1f}-{hi(z):.1f} and {lo(a):.1f}-{hi(a):.1f} ms)")
    s += "."
    # Below the bound on lavapipe.
    GB = [(b, e, n) for b in builders for n in below for e in lava if group_rows(b, e, n)]
    if GB:
        sep = [(pairs_apart(group_rows(*g[:2], g[2])), g) for g in GB]
        k_b, n_b = sum(x[0][0] for x in sep), sum(x[0][1] for x in sep)
        s += f" Below the bound {k_b} of the {n_b} lavapipe pairs separate"
        best = None
        for b, e, n in GB:
            g = group_rows(b, e, n)
            for l, beaten in beats(g).items():
                if beaten and (best is None or len(beaten) > len(best[4])):
                    best = (b, e, n, l, beaten, ms(g[l]))
        if best:
            b, e, n, l, beaten, t = best
            s += (f" (the most for one lowering: {l} at N = {n}, {where(b, e)}, {t:.1f} ms, faster than "
                  f"{and_list(sorted(beaten, key=lambda m: lowerings.index(m)))})")
        lead_all = {}
        for b in builders:
            for n in LEVELS:
                for e in lava:
                    g = group_rows(b, e, n)
                    if g:
                        lead_all.setdefault(min(g, key=lambda l: ms(g[l])), []).append((b, e, n))
        n_g = sum(len(v) for v in lead_all.values())
        order = sorted(lead_all, key=lambda l: -len(lead_all[l]))
        s += (f"; over all {n_g} builder x N x lavapipe-backend groups the lowest median is "
              + and_list(f"{poss(l)} in {len(lead_all[l])}" for l in order)
              + (f": {order[0]} leads every one." if len(lead_all[order[0]]) == n_g else
                 ": no lowering leads everywhere."))
    bullets.append(s)

# 3. WGSL against SPIR-V; native against lavapipe.
if len(lava) == 2:
    keys = [(b, l, n) for b in builders for l in lowerings for n in LEVELS
            if cell(b, l, "wgsl", n) and cell(b, l, "spv", n)]
    wf = sum(ms(cell(b, l, "wgsl", n)) < ms(cell(b, l, "spv", n)) for b, l, n in keys)
    ws = sum(apart(cell(b, l, "wgsl", n), cell(b, l, "spv", n)) for b, l, n in keys)
    means = []
    for b in builders:
        ks = [k for k in keys if k[0] == b]
        if ks:
            means.append(f"{statistics.mean(ms(cell(b, l, 'wgsl', n)) for _, l, n in ks):.1f} and "
                         f"{statistics.mean(ms(cell(b, l, 'spv', n)) for _, l, n in ks):.1f} ms ({bn(b)} BVH)")
    lead = ("no consistent difference" if 0.25 * len(keys) <= wf <= 0.75 * len(keys) and ws <= 0.1 * len(keys)
            else "WGSL the faster" if wf > len(keys) / 2 else "SPIR-V the faster")
    s = (f"**WGSL against SPIR-V**: {lead}; the means of the medians are {', '.join(means)}, WGSL is the faster "
         f"in {wf} of {len(keys)} configurations and the two ranges separate in {ws}.")
    if "native" in backends:
        nk = [(b, l, n, e) for b in builders for l in lowerings for n in LEVELS for e in lava
              if cell(b, l, e, n) and cell(b, l, "native", n)]
        rat = {k: ms(cell(k[0], k[1], k[3], k[2])) / ms(cell(k[0], k[1], "native", k[2])) for k in nk}
        nf = sum(v > 1 for v in rat.values())
        clear = sum(hi(cell(b, l, "native", n)) < lo(cell(b, l, e, n)) for b, l, n, e in nk)
        s += (f" The native backend is faster than lavapipe on {of(nf, len(nk), 'configurations').replace('all ', 'every one of the ')}"
              f" (lowering x builder x N x lavapipe backend), lavapipe's median over native's "
              f"{min(rat.values()):.2f}-{max(rat.values()):.2f}x ("
              + ", ".join(f"median {statistics.median(v for k, v in rat.items() if k[0] == b):.2f}x with the {bn(b)} BVH"
                          for b in builders if any(k[0] == b for k in rat))
              + f"); its slowest frame is faster than lavapipe's fastest in {of(clear, len(nk))}.")
    bullets.append(s)

# 4. The plain stack kernel (gpu_bench.csv): per N and shader, the fastest and slowest lowering.
if bench:
    okb = [r for r in bench if r["error"] == "" and f(r["median_ms"]) is not None]
    errb = [r for r in bench if r["error"] != ""]
    bl = list(dict.fromkeys(r["approach"] for r in bench))
    shaders = list(dict.fromkeys(r["shader"] for r in bench))
    parts = []
    for n in dict.fromkeys(r["stack"] for r in bench):
        sh = []
        for shd in shaders:
            g = [r for r in okb if r["stack"] == n and r["shader"] == shd]
            if len(g) < 2:
                continue
            a, z = min(g, key=lambda r: f(r["median_ms"])), max(g, key=lambda r: f(r["median_ms"]))
            sh.append(f"{NAME.get(shd, shd)} {a['approach']} {f(a['median_ms']):.1f} ms to {z['approach']} "
                      f"{f(z['median_ms']):.1f} ms ({f(z['median_ms']) / f(a['median_ms']):.2f}x)")
        if sh:
            parts.append(f"at N = {n} " + ", ".join(sh))
    s = (f"**The plain stack kernel** (`examples/stack_dfs.lalo` run by `backends/examples/gpu_bench.rs`, "
         f"`data/gpu_bench.csv`: {len(bl)} lowerings, {okb[0]['runs'] if okb else '-'} timed dispatches each; "
         f"fastest to slowest median): " + "; ".join(parts) + ".")
    renamed = [(a, re.sub(r"\(\d+\)", "", a)) for a in bl if a != re.sub(r"\(\d+\)", "", a)]
    renamed = [(a, t) for a, t in renamed if t in lowerings]
    if renamed:
        s += (" (" + and_list(f"{a} is the table's {t}" for a, t in renamed) + ", the registry's name with its "
              "window length.)")
    split = [r for r in okb if int(r["dispatches"] or 1) > 1]
    if split:
        s += (" " + and_list(sorted({f"{r['approach']} at N = {r['stack']}" for r in split}))
              + " ran in " + and_list(sorted({r["dispatches"] for r in split})) + " dispatches (its scratch buffer "
              "split to fit the adapter's storage binding).")
    if errb:
        why = {}
        for r in errb:
            m = re.search(r"needs \d+ bytes \(([^)]+)\) but adapter .* allows at most \d+ bytes \(([^)]+)\)",
                          r["error"])
            reason = (f"its scratch buffer needs {m.group(1)}, the adapter binds at most {m.group(2)}" if m
                      else r["error"].replace("; ", ", "))
            why.setdefault((r["approach"], r["stack"], reason), []).append(NAME.get(r["shader"], r["shader"]))
        s += (f" {len(errb)} configurations were refused: "
              + "; ".join(f"{a} at N = {n} on {and_list(sh)} ({reason})" for (a, n, reason), sh in why.items()) + ".")
    bullets.append(s)

# 5. The peers and the interpreter.
if peers:
    best_lalo = {b: min((r for r in kern if r["bvh_builder"] == b and r["backend"] != "simt"), key=ms)
                 for b in builders}
    pnames = list(dict.fromkeys(r["peer"] for r in peers))
    prow = {(r["bvh_builder"], r["peer"]): r for r in peers}
    winners = [q for q in pnames if all((b, q) in prow and ms(prow[(b, q)]) < ms(best_lalo[b]) for b in builders)]
    if winners:
        s = (f"**{and_list(winners)} {'is' if len(winners) == 1 else 'are'} faster than every lalo kernel on the "
             f"same CPU, at every N**: ")
    else:
        s = "**No peer is faster than every lalo kernel on the same CPU**: "
    s += ", ".join(f"{q} " + " / ".join(f"{f(prow[(b, q)]['mrays_per_s']):.1f}" for b in builders if (b, q) in prow)
                   + " Mrays/s (" + " / ".join(f"{ms(prow[(b, q)]):.1f}" for b in builders if (b, q) in prow) + " ms)"
                   for q in pnames)
    s += " (" + " / ".join(f"{bn(b)}" for b in builders) + " BVH rows)"
    fp = min(pnames, key=lambda q: max(ms(prow[(b, q)]) for b in builders if (b, q) in prow))
    vs = []
    for es, what in [(lava, "lavapipe"), (["native"], "native")]:
        rs = []
        for b in builders:
            g = [r for r in kern if r["bvh_builder"] == b and r["backend"] in es and level(r) == "bound"]
            if g and (b, fp) in prow:
                rs.append(f"{min(ms(r) for r in g) / ms(prow[(b, fp)]):.1f}-"
                          f"{max(ms(r) for r in g) / ms(prow[(b, fp)]):.1f}x ({bn(b)} BVH)")
        if rs:
            vs.append(f"lalo's {what} kernels {' and '.join(rs)}")
    s += f"; at the bound, against {fp}, the fastest peer, " + ", ".join(vs) + " its time"
    bl_all = min((r for r in kern if r["backend"] != "simt"), key=ms)
    s += (f" (the fastest lalo kernel at any N, {bn(bl_all['bvh_builder'])} {label(bl_all)} "
          f"{NAME[bl_all['backend']]} at {nl(level(bl_all), bl_all['bvh_builder'])}, takes {ms(bl_all):.1f} ms at "
          f"{sig(100 * f(bl_all['reference_mismatch_fraction']))}% error).")
    if interp:
        fam = {}
        for r in interp:
            fam.setdefault(r["approach"], []).append(r)
        fams = sorted(fam, key=lambda a: min(ms(r) for r in fam[a]))
        fast_i, slow_i = min(interp, key=ms), max(interp, key=ms)
        by_span = {}
        for a in fams:
            by_span.setdefault(span((ms(r) / 1000 for r in fam[a]), 2), []).append(a)
        s += (f" The interpreter is lalo's oracle, at {span((f(r['mrays_per_s']) for r in interp), 3)} Mrays/s"
              + (" (one run each)" if all(r["runs"] == "1" for r in interp) else "")
              + "; in it " + ", ".join(f"{and_list(a)} {sp} s" for sp, a in by_span.items())
              + f", the slowest ({label(slow_i)}) {ms(slow_i) / ms(fast_i):.1f}x as long as the fastest "
              f"({label(fast_i)}).")
    bullets.append(s)

# 6. The error at the bound.
at_bound = [r for r in kern if level(r) == "bound"]
if at_bound:
    fr = [f(r["reference_mismatch_fraction"]) for r in at_bound]
    px = [int(r["reference_mismatch_pixels"]) for r in at_bound]
    holes = [int(r["reference_holes"]) for r in at_bound]
    rmse = [f(r["reference_depth_rmse"]) for r in at_bound]
    psnr = [f(r["reference_psnr_db"]) for r in at_bound if f(r["reference_psnr_db"]) is not None]
    lead = (f"**Every configuration at `--stack auto` agrees with the reference** up to {sig(100 * max(fr))}% of "
            f"pixels" if max(fr) < 1e-3 else
            f"**At `--stack auto` the configurations differ from the reference** in up to {sig(100 * max(fr))}% of "
            f"pixels")
    s = (lead + f" ({max(px)} of {pixels:,}), with "
         + ("no holes" if max(holes) == 0 else f"up to {max(holes)} holes")
         + f", depth RMSE {max(rmse):.1e}".replace("e-0", "e-") + (f" at most" if min(rmse) != max(rmse) else "")
         + (f" and {min(psnr):.1f} dB PSNR" + (" at least" if min(psnr) != max(psnr) else "") if psnr else ""))
    others = [r for r in peers if f(r["reference_mismatch_fraction"])]
    if others:
        s += (f"; {and_list(dict.fromkeys(r['peer'] for r in others))} differ in "
              f"{pct_span(f(r['reference_mismatch_fraction']) for r in others)} "
              f"({span((int(r['reference_mismatch_pixels']) for r in others), 0)} pixels)")
    # One image per stack size and builder?
    by = {}
    for r in kern:
        by.setdefault((r["bvh_builder"], level(r)), set()).add((r["hit_checksum"], r["reference_mismatch_fraction"]))
    execs = and_list(NAME[e] for e in backends)
    if all(len(v) == 1 for v in by.values()):
        s += (f". All {len(lowerings)} lowerings and all {len(backends)} executors ({execs}) give the same images "
              f"(one hit checksum and one mismatch fraction per stack size and builder).")
    else:
        diff = [k for k, v in by.items() if len(v) > 1]
        s += (f". The lowerings and executors ({execs}) do not all give the same image: "
              + and_list(f"{bn(b)} BVH at {nl(n)} ({len(by[(b, n)])} distinct)" for b, n in diff) + ".")
    bullets.append(s)

for s in bullets:
    p("- " + s)
p("")

# The error figure, in words.
p("![error against run time](figures/error_vs_time.png)\n")
fig = [r for r in kern if r["backend"] != "simt"]
if fig:
    s = "**Error against run time, in words**: "
    per = {(b, n): sorted({f(r["reference_mismatch_fraction"]) for r in fig if r["bvh_builder"] == b and level(r) == n})
           for b in builders for n in LEVELS}
    one_each = all(len(v) <= 1 for v in per.values())
    s += ("every builder and stack size gives one error for every kernel, so the points form horizontal bands: "
          if one_each else "the points spread over the errors of each builder and stack size: ")
    texts = []
    for n in LEVELS:
        g = {b: [r for r in fig if r["bvh_builder"] == b and level(r) == n] for b in builders}
        if not any(g.values()):
            continue
        errs = list(dict.fromkeys(pct_span(per[(b, n)]) for b in builders if g[b]))
        errs = " and ".join(errs)
        who = " and ".join(bn(b) for b in builders if g[b])
        ov = [span((int(r["overflow_pixels"]) for r in g[b]), 0) for b in builders if g[b]]
        if n == "bound":
            texts.append(f"at the exact bound ({', '.join(f'{bound[b]} {bn(b)}' for b in builders)}) every kernel "
                         f"sits at {errs}" + (f" ({who})" if " and " in errs else "")
                         + (f" with {' and '.join(ov)} overflowing pixels" if any(o != "0" for o in ov) else ""))
        else:
            texts.append(f"at N = {n} the overflowing pixels ({' and '.join(f'{int(o):,}' if o.isdigit() else o for o in ov)}, "
                         f"{who}) raise it to {errs}")
    s += "; ".join(texts) + " (an overflowing pixel is shown magenta in the image, never as a wrong colour)."
    # Below the bound: faster or not, per builder and N, lavapipe and native.
    if below:
        s += " Whether a smaller stack buys speed:"
        rng = []
        for b in builders:
            for es, what in [(lava, "lavapipe")]:
                g = lambda n: [ms(r) for r in fig if r["bvh_builder"] == b and r["backend"] in es and level(r) == n]
                if g("bound"):
                    rng.append(f"{bn(b)} BVH frames on {what} take " + " and ".join(
                        f"{span(g(n))} ms at N = {n}" for n in below if g(n)) + f" against {span(g('bound'))} ms at the bound")
        s += " " + ", ".join(rng) + "."
        counts = {}
        for es in (lava, ["native"]):
            for b in builders:
                for n in below:
                    ks = [(l, e) for l in lowerings for e in es if cell(b, l, e, n) and cell(b, l, e, "bound")]
                    counts[(tuple(es), b, n)] = (sum(ms(cell(b, l, e, n)) < ms(cell(b, l, e, "bound")) for l, e in ks),
                                                 len(ks))
        def faster_text(es):
            return "; ".join(f"with the {bn(b)} BVH " + " and ".join(
                f"in {counts[(tuple(es), b, n)][0]} of {counts[(tuple(es), b, n)][1]} cases at N = {n}" for n in below)
                for b in builders)
        s += f" A lowering on a lavapipe backend is faster below the bound {faster_text(lava)}"
        if "native" in backends:
            s += f" (native: {faster_text(['native'])})"

        def sep_text(es):
            ks = [(b, l, e, n) for b in builders for l in lowerings for e in es for n in below
                  if cell(b, l, e, n) and cell(b, l, e, "bound")]
            fast = [k for k in ks if hi(cell(*k)) < lo(cell(k[0], k[1], k[2], "bound"))]
            slow = [k for k in ks if lo(cell(*k)) > hi(cell(k[0], k[1], k[2], "bound"))]
            def desc(xs, what):
                by_b = [(b, sum(k[0] == b for k in xs)) for b in builders]
                by_b = [(b, c) for b, c in by_b if c]
                if not xs:
                    return f"none {what}"
                if len(by_b) == 1 and len(builders) > 1:
                    return f"{len(xs)} {what} (all {bn(by_b[0][0])})"
                return f"{len(xs)} {what} (" + ", ".join(f"{bn(b)} {c}" for b, c in by_b) + ")"
            return len(fast) + len(slow), len(ks), desc(fast, "faster"), desc(slow, "slower")
        k, n, fa, sl = sep_text(lava)
        s += f"; its range separates from the bound's in {k} of the {n} lavapipe cases, {fa} and {sl}"
        if "native" in backends:
            k, n, fa, sl = sep_text(["native"])
            s += f" (native: {k} of {n}, {fa} and {sl})"
        s += "."
    nat = [ms(r) for r in fig if r["backend"] == "native"]
    lav = [ms(r) for r in fig if r["backend"] in lava]
    if nat and lav:
        s += (f" The native points, with a marker of their own (hollow squares, {span(nat)} ms), "
              + (f"lie left of every lavapipe one ({span(lav)} ms)" if max(nat) < min(lav)
                 else f"overlap the lavapipe ones ({span(lav)} ms)"))
    if peers:
        pm = [ms(r) for r in peers]
        s += (f"; the peers lie at {span(pm)} ms, at {pct_span(f(r['reference_mismatch_fraction']) for r in peers)}")
        rest = [ms(r) for r in fig]
        left = [q for q in dict.fromkeys(r["peer"] for r in peers)
                if max(ms(r) for r in peers if r["peer"] == q) < min(rest)]
        if left:
            lm = [ms(r) for r in peers if r["peer"] in left]
            s += f" ({and_list(left)}, at {span(lm)} ms, left of every lalo point)"
    simt = [r for r in kern if r["backend"] == "simt"]
    if simt and profiles:
        sm = {pr: [f(r[f"simt_ms_{pr}"]) for r in simt if f(r[f"simt_ms_{pr}"]) is not None] for pr in profiles}
        allm = [v for vs in sm.values() for v in vs]
        s += ("; the SIMT model's points, one marker per GPU profile at its modelled frame time (not a measured "
              "one), lie " + ("far to the left, " if allm and max(allm) < min(ms(r) for r in fig) else "")
              + "at " + " and ".join(f"{span(v, 2)} ms ({PROFILE.get(pr, pr)})" for pr, v in sm.items() if v))
    s += "."
    p(s + "\n")

# The second panel: the traversal study.
trav = [r for r in read(traversal_csv) if r["status"] == "ok" and r["peer"] == "" and r["backend"] != "simt"]
if trav:
    t0 = trav[0]
    tb = int(t0["stack_bound"])
    tl = list(dict.fromkeys(label(r) for r in trav))
    te = list(dict.fromkeys(r["backend"] for r in trav))
    tlava = [e for e in te if e in ("wgsl", "spv")]
    short = sorted({int(r["stack_size"]) for r in trav if r["traversal"] == "short-stack"})
    has_simt = any(r["backend"] == "simt" for r in read(traversal_csv))
    tm = [f(r["reference_mismatch_fraction"]) for r in trav]
    walks = []
    if any(r["traversal"] == "stack" for r in trav):
        walks.append("the full stack at the bound")
    if short:
        walks.append("the short stack at N = " + ", ".join(str(n) for n in short if n != tb)
                     + (" and the bound" if tb in short else ""))
    if any(r["traversal"] == "stackless" for r in trav):
        walks.append("the stackless walk")
    s = (f"The second panel is the traversal study ([traversal](../traversal/README.md): `{t0['scene']}` at "
         f"{t0['width']}x{t0['height']}, its own sweep, so its times are not comparable with the left panel's): "
         f"every configuration of {and_list(walks)}, under every one of its {len(tl)} lowerings on "
         + and_list(x for x in [f"lavapipe ({', '.join(NAME[e] for e in tlava)})" if tlava else "",
                                "native" if "native" in te else ""] if x))
    if max(tm) == 0:
        s += (", finds the reference's triangle at every pixel, so the panel is one band at 0%"
              + (" (its SIMT rows are not drawn)" if has_simt else ""))
    else:
        s += f", differs from the reference in {pct_span(tm)} of pixels" + (" (its SIMT rows are not drawn)" if has_simt else "")
    rng = lambda es, less: [ms(r) for r in trav if r["backend"] in es and (r["traversal"] == "stackless") == less]
    parts = []
    for es, what in [(["native"], "native"), (tlava, "lavapipe")]:
        if rng(es, False):
            parts.append(f"the {what} points lie at {span(rng(es, False))} ms"
                         + (f" (stackless {span(rng(es, True))} ms)" if rng(es, True) else ""))
    s += ". Along it " + " and ".join(parts)
    # The markers: the short stack's sizes, increasing, the bound last (bench/src/plot/errors.rs).
    SHAPES = ["triangles", "squares", "diamonds", "crosses", "rings"]
    sizes = sorted({(int(r["stack_size"]) == tb, int(r["stack_size"])) for r in trav if r["traversal"] == "short-stack"})
    mark = {n: SHAPES[i % len(SHAPES)] for i, (_, n) in enumerate(sizes)}

    def means(e):
        out_ = []
        for n in short:
            v = [ms(r) for r in trav if r["backend"] == e and r["traversal"] == "short-stack" and int(r["stack_size"]) == n]
            if v:
                out_.append((n, statistics.mean(v)))
        return out_
    mparts = []
    for e in [x for x in ("wgsl", "native") if x in te]:
        m = means(e)
        if m:
            mparts.append((e, m))
    if mparts and len(short) > 1:
        small = short[0]
        slower_small = [e for e, m in mparts if m[0][1] > m[-1][1]]
        s += (f"; the short stack's smallest N ({', '.join(f'N = {n} {mark[n]}' for n in short[:2])}) "
              + ("sit at the slow end of each cloud" if len(slower_small) == len(mparts)
                 else "do not sit at the slow end of every cloud")
              + " (the mean over the lowerings "
              + "; ".join(f"{'on lavapipe WGSL' if e == 'wgsl' else 'native'}: "
                          + ", ".join(f"{v:.1f} ms at {'the bound' if n == tb else f'N = {n}'}" for n, v in m)
                          for e, m in mparts) + ")")
    p(s + ".\n")

# The third panel: the robustness study.
rob = [r for r in read(robust_csv) if r["status"] == "ok" and r["peer"] == "" and r["backend"] != "simt"]
if rob:
    re_ = list(dict.fromkeys(r["backend"] for r in rob))
    worst = max(rob, key=lambda r: f(r["reference_mismatch_fraction"]))
    best = min(f(r["reference_mismatch_fraction"]) for r in rob)
    ch = worst["robust_choice"]
    what = (f"`{worst['scene']}` without {ch.removeprefix('full-')}" if ch.startswith("full-")
            else f"`{worst['scene']}` with `--robust {ch}`")
    s = (f"The third panel is the robustness study ([robust](../robust/README.md)): one point per `--robust` "
         f"choice, scene and executor ({and_list(('lavapipe ' + NAME[e]) if e in ('wgsl', 'spv') else NAME[e] for e in re_)}). "
         f"Its points run from {sig(100 * best)}% to {sig(100 * f(worst['reference_mismatch_fraction']), 3)}% "
         f"({what}, {int(worst['reference_mismatch_pixels']):,} pixels)")
    auto = [r for r in rob if r["robust_choice"] == "auto"]
    if auto:
        sizes = list(dict.fromkeys(f"{r['width']}x{r['height']}" for r in rob))
        by_frac = {}
        for size in sizes:
            mine = [r for r in auto if f"{r['width']}x{r['height']}" == size]
            scenes = list(dict.fromkeys(r["scene"] for r in rob if f"{r['width']}x{r['height']}" == size))
            fracs = sorted({f(r["reference_mismatch_fraction"]) for r in mine})
            for fr_ in fracs:
                sc = list(dict.fromkeys(r["scene"] for r in mine if f(r["reference_mismatch_fraction"]) == fr_))
                if len(fracs) == 1 and len(sc) == len(scenes) and len(sc) > 1:
                    by_frac.setdefault(fr_, []).append(f"every scene at {size}")
                else:
                    by_frac.setdefault(fr_, []).append(f"{and_list(f'`{x}`' for x in sc)} at {size}")
        s += "; `auto` sits at " + ", and ".join(f"{sig(100 * fr_)}% on {and_list(w)}" for fr_, w in sorted(by_frac.items()))
    p(s + ".\n")

# Data.
adapter = next((r["adapter"] for r in kern if r["backend"] in lava), "")
m = re.match(r"(.*?\)) \((Mesa [0-9.]+)", adapter)
adapter = f"{m.group(1)[:-1]}; {m.group(2)})" if m else adapter
cpu_threads = {}
for r in rows + interp:
    t = re.search(r"([0-9]+) rayon threads", r["adapter"])
    if t:
        who = "the peers" if r["peer"] else {"native": "the native backend", "simt": "the SIMT model",
                                              "interp": "the interpreter"}.get(r["backend"], r["backend"])
        cpu_threads.setdefault(t.group(1), []).append(who)
t_lowerings = len({label(r) for r in read(traversal_csv) if r["peer"] == ""})
r_lowerings = len({label(r) for r in read(robust_csv) if r["peer"] == ""})
s = ("Data: " + (f"one run ({run_note})" if run_note else
                 "the run recorded in [paper/README.md](../README.md)")
     + " on this project's machine: 2 x86-64 cores (AMD EPYC), 24 GiB, no GPU"
     + (f", Vulkan adapter {adapter}" if adapter else "")
     + "".join(f"; {and_list(dict.fromkeys(w))} on {t} rayon threads" for t, w in cpu_threads.items())
     + ". [`regenerate`](regenerate) writes `data/render.csv`, `data/render_interp.csv` and `data/gpu_bench.csv`, "
       "the figures in [`figures/`](figures) (`lalo bench plot`, with the traversal and robustness studies' CSVs as "
       "the error figure's other panels), every row in [`tables.md`](tables.md) (`paper/tools/tables.py render`) "
       "and this page (`table.py`, from the same CSVs).")
if trav or rob:
    s += (" The second and third panels' data are those studies' own runs ("
          + "; ".join(x for x in [f"`../traversal/data/traversal.csv`, {t_lowerings} lowerings" if trav else "",
                                  f"`../robust/data/robust.csv`, {r_lowerings} lowering{'s' if r_lowerings != 1 else ''}"
                                  if rob else ""] if x) + ").")
p(s)
print("\n".join(out))
