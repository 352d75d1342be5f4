#!/usr/bin/env python3
"""Writes paper/rays/README.md from paper/rays/data/rays_*.csv (made by paper/rays/regenerate): per scene and
executor the spread of frame time across the lowerings (slowest / fastest) per ray kind, order, stack
entry and N; the agreement with the f64 reference ray by ray; the stack depths rays reach; what ptxas makes
of index and node-record stacks; and the sentences that say what the tables show, from the same numbers.

Usage: python3 paper/rays/table.py [paper/rays/data] > paper/rays/README.md"""
import csv
import statistics
import sys
from pathlib import Path

data = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parent / "data")


refused = {}


def read(name):
    p = data / name
    if not p.exists():
        return []
    rows = list(csv.DictReader(open(p)))
    for r in rows:
        if r.get("status", "ok") != "ok":
            entries = r.get("stack_element") or r.get("kernel")
            what = f"{r['approach']}/{r['variant']}, {entries} entries, BVH{r.get('bvh_width') or 2}"
            refused.setdefault((name, what, r["error"]), 0)
            refused[(name, what, r["error"])] += 1
    return [r for r in rows if r.get("status", "ok") == "ok"]


native, simt, lavapipe, ptx = (read(f"rays_{x}.csv") for x in ("native", "simt", "lavapipe", "ptx"))
KINDS = ["primary", "ao", "diffuse", "shadow"]


def lowering(r):
    return r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")


def kind(r):
    return r["rays_kind"].split(":")[0]


def scene(r):
    return Path(r["scene"]).name


def entry(r):
    """The stack entry, with the BVH's width when it is not binary."""
    return r["stack_element"] + (" (BVH4)" if r.get("bvh_width") == "4" else "")


def n_label(r):
    n, b = int(r["stack_size"]), int(r["stack_bound"])
    return f"{n} (bound)" if n == b else str(n)


def f(s):
    return float(s) if s not in ("", None) else None


def groups(rows, time_col):
    """(scene, N, element, kind, order) -> {lowering: time}."""
    out = {}
    for r in rows:
        key = (scene(r), n_label(r), entry(r), kind(r), r["rays_order"])
        t = f(r[time_col])
        if t is not None:
            out.setdefault(key, {})[lowering(r)] = (t, r)
    return out


def order_key(k):
    s, n, e, kd, o = k
    return (s, int(n.split()[0]), e, KINDS.index(kd), o)


def spread_table(rows, time_col, unit, rays_col=True):
    g = groups(rows, time_col)
    noise = any(r.get("pass_median_min") for r in rows)
    lines = [
        f"| scene | N | stack entry | rays | order | rays traced | fastest ({unit}) | slowest ({unit}) | spread |"
        + (" noise |" if noise else ""),
        "|---|---|---|---|---|---|---|---|---|" + ("---|" if noise else ""),
    ]
    spreads = {}
    for k in sorted(g, key=order_key):
        v = g[k]
        if len(v) < 2:
            continue
        best = min(v, key=lambda l: v[l][0])
        worst = max(v, key=lambda l: v[l][0])
        s = v[worst][0] / v[best][0]
        spreads[k] = s
        count = next(iter(v.values()))[1]["rays_count"]
        row = (
            f"| {k[0]} | {k[1]} | {k[2]} | {k[3]} | {k[4]} | {count} | {best} {v[best][0]:.3f} | "
            f"{worst} {v[worst][0]:.3f} | {s:.2f}x |"
        )
        if noise:
            # The widest range of one configuration's pass medians, relative to its own median.
            ranges = [
                f(r["pass_median_max"]) / f(r["pass_median_min"])
                for _, r in v.values()
                if f(r.get("pass_median_min")) and f(r.get("pass_median_max"))
            ]
            row += f" {max(ranges):.2f}x |" if ranges else " - |"
        lines.append(row)
    return "\n".join(lines), spreads


def widen_sentence(spreads, what):
    """Per (scene, N, element): the spread of each kind against primary's, coherent order."""
    out = []
    for (s, n, e) in sorted({(k[0], k[1], k[2]) for k in spreads}, key=lambda x: (x[0], int(x[1].split()[0]), x[2])):
        p = spreads.get((s, n, e, "primary", "coherent"))
        if p is None:
            continue
        parts = []
        for kd in KINDS[1:]:
            for o in ("coherent", "shuffled"):
                v = spreads.get((s, n, e, kd, o))
                if v is not None:
                    parts.append(f"{kd} {o} {v:.2f}x")
        ps = spreads.get((s, n, e, "primary", "shuffled"))
        if ps is not None:
            parts.insert(0, f"primary shuffled {ps:.2f}x")
        out.append(f"- {what}, {s}, N = {n}, {e} entries: primary coherent {p:.2f}x; " + ", ".join(parts) + ".")
    return "\n".join(out)


def agreement_table(rows_by_exec):
    lines = [
        "| executor | scene | rays | rows | rays compared | most mismatching rays in a row | largest fraction | holes (all rows) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    worst = 0.0
    for name, rows in rows_by_exec:
        # Overflowing rows (N below the bound) are the error study's, not the rays'; all rows here are at or
        # above the bound.
        keyed = {}
        for r in rows:
            keyed.setdefault((scene(r), kind(r)), []).append(r)
        for (s, kd) in sorted(keyed, key=lambda x: (x[0], KINDS.index(x[1]))):
            rs = keyed[(s, kd)]
            fr = [f(r["ray_reference_mismatch_fraction"]) or 0.0 for r in rs]
            mm = [int(r["ray_reference_mismatch_rays"] or 0) for r in rs]
            holes = sum(int(r["ray_reference_holes"] or 0) for r in rs)
            worst = max(worst, max(fr))
            lines.append(
                f"| {name} | {s} | {kd} | {len(rs)} | {rs[0]['ray_reference_rays']} | {max(mm)} | "
                f"{100 * max(fr):.4f}% | {holes} |"
            )
    return "\n".join(lines), worst


def depth_table(rows):
    lines = [
        "| scene | rays | order | rays traced | bound | max depth | mean depth | rays by depth 0, 1, 2, ... |",
        "|---|---|---|---|---|---|---|---|",
    ]
    seen = set()
    for r in sorted(rows, key=lambda r: (scene(r), KINDS.index(kind(r)), r["rays_order"])):
        key = (scene(r), kind(r), r["rays_order"])
        if key in seen or r["stack_depth_bound"] == "":
            continue
        seen.add(key)
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {r['rays_count']} | {r['stack_depth_bound']} | "
            f"{r['stack_depth_max']} | {float(r['stack_depth_mean']):.2f} | {r['stack_depth_histogram'].replace(' ', ', ')} |"
        )
    return "\n".join(lines)


def ptx_table(rows):
    lines = [
        "| stack entry | lowering | N | registers | stack frame (B) | spill stores (B) | SASS | LDL | STL |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["producer"] != "lalo":
            continue
        what = {"raytrace-records": "node", "raytrace-wide": "index (BVH4)"}.get(r["kernel"], "index")
        lines.append(
            f"| {what} | {lowering(r)} | {r['stack']} | {r['registers']} | {r['stack_frame_bytes']} | "
            f"{r['spill_store_bytes']} | {r['sass_instructions']} | {r['sass_local_loads']} | {r['sass_local_stores']} |"
        )
    return "\n".join(lines)


def machine(rows):
    return rows[0]["adapter"] if rows else "-"


print("# Rays where the stack matters")
print()
print(
    "Every frame time of the other studies comes from coherent camera rays, whose stack stays shallow and\n"
    "whose warps diverge little. This study traces what a path tracer traces beyond them, from the primary\n"
    "hits: ambient occlusion (4 cosine-weighted rays per hit, any hit within a tenth of the scene's diagonal),\n"
    "one diffuse bounce (closest hit) and a shadow ray to a point light (any hit), each in coherent and in\n"
    "shuffled order, with the stack holding node indices or whole node records (`--stack-element node`, the\n"
    "seed's stack: box and child words, eight vectors). Every row is checked ray by ray against the f64\n"
    "reference tracing the same rays. `paper/rays/regenerate` makes every number below; `table.py` writes this\n"
    "file from its CSVs."
)
print()
print(f"Machine: native on `{machine(native)}`; lavapipe on `{machine(lavapipe)}`; the SIMT model's times are")
print("modelled (RTX 3070 Laptop and H100 SXM profiles, registers from ptxas where installed), not measured.")
print()

def spread_range(rows, col, pred):
    _, spreads = spread_table(rows, col, "ms")
    v = [x for k, x in spreads.items() if pred(k)]
    return (min(v), max(v)) if v else None


def fmt_range(r):
    return "-" if r is None else (f"{r[0]:.2f}x" if abs(r[0] - r[1]) < 0.005 else f"{r[0]:.2f}x to {r[1]:.2f}x")


def ptx_row(kernel, lw, n):
    for r in ptx:
        if r["kernel"] == kernel and lowering(r) == lw and r["stack"] == str(n) and r["producer"] == "lalo":
            return r
    return None


def mean_of(rows, col, pred):
    v = [f(r[col]) for r in rows if pred(r) and f(r[col]) is not None]
    return statistics.mean(v) if v else None


print("## What it shows")
print()
at_bound = lambda k: "bound" in k[1]
for name, rows, col in [
    ("Native (measured)", native, "render_ms_median"),
    ("The SIMT model on the RTX 3070 Laptop (modelled)", simt, "simt_ms_rtx3070_laptop"),
]:
    if not rows:
        continue
    by = lambda e, b: spread_range(rows, col, lambda k: k[0] == "builtin:study" and k[2] == e and at_bound(k) == b)
    print(
        f"- {name}, builtin:study, slowest over fastest lowering across every ray kind and order: index entries "
        f"{fmt_range(by('index', True))} at the bound and {fmt_range(by('index', False))} at N = 64; node records "
        f"{fmt_range(by('node', True))} at the bound and {fmt_range(by('node', False))} at N = 64; the 4-wide BVH "
        f"{fmt_range(by('index (BVH4)', True))} at its bound."
    )
if native:
    for kd in KINDS:
        pick = lambda w: (lambda r: r["scene"] == "builtin:study" and kind(r) == kd and r["rays_order"] == "coherent"
                          and r["stack_element"] == "index" and r.get("bvh_width") == w
                          and r["stack_size"] == r["stack_bound"] and lowering(r) == "vector-locals")
        v2, v4 = mean_of(native, "nodes_visited_per_ray", pick("2")), mean_of(native, "nodes_visited_per_ray", pick("4"))
        t2, t4 = mean_of(native, "render_ms_median", pick("2")), mean_of(native, "render_ms_median", pick("4"))
        if None not in (v2, v4, t2, t4):
            print(
                f"- {kd} rays, builtin:study, vector-locals on native: the 4-wide walk visits {v4:.1f} nodes per ray "
                f"against the binary walk's {v2:.1f}, in {t4 / t2:.2f}x its frame time."
            )
if ptx:
    for kernel, what in [("raytrace", "index entries"), ("raytrace-records", "node records"),
                         ("raytrace-wide", "4-wide entries")]:
        parts = []
        for lw in ["vector-locals", "expand-tuples/linear", "global-stack/thread-major"]:
            r = ptx_row(kernel, lw, 64)
            if r:
                parts.append(f"{lw} {r['registers']} registers, {r['spill_store_bytes']} B spilled, "
                             f"{r['sass_local_loads']} LDL + {r['sass_local_stores']} STL")
        if parts:
            print(f"- ptxas (sm_86) at N = 64 with {what}: " + "; ".join(parts) + ".")
print()
for fig, what in [("rays_spread_native", "native"), ("rays_spread_simt_rtx3070", "SIMT model, RTX 3070 Laptop"),
                  ("rays_spread_simt_h100", "SIMT model, H100 SXM")]:
    if (data.parent / "figures" / f"{fig}.png").exists():
        print(f"![{what}: slowest over fastest lowering per ray kind](figures/{fig}.png)")
        print()

print("## Agreement with the f64 reference, ray by ray")
print()
t, worst = agreement_table([("native", native), ("SIMT model", simt), ("lavapipe WGSL", lavapipe)])
print(t)
print()
print(
    f"The largest fraction of rays that differ in any row is {100 * worst:.4f}% (the bound asked for is 0.1%):\n"
    "for an any-hit kind a ray differs when its occlusion bit does, for a closest-hit kind when its triangle\n"
    "id does. Secondary rays start on the f64 plane of their triangle, moved off it by 256 ulps per coordinate\n"
    "along the normal turned to the camera (Wächter and Binder 2019)."
)
print()

for name, rows, col, unit in [
    ("native (Cranelift), measured", native, "render_ms_median", "ms"),
    ("SIMT model, RTX 3070 Laptop, modelled", simt, "simt_ms_rtx3070_laptop", "ms"),
    ("SIMT model, H100 SXM, modelled", simt, "simt_ms_h100_sxm", "ms"),
    ("lavapipe WGSL, measured", lavapipe, "render_ms_median", "ms"),
]:
    if not rows:
        continue
    print(f"## Spread across the {len({lowering(r) for r in rows})} lowerings: {name}")
    print()
    t, spreads = spread_table(rows, col, unit)
    print(t)
    print()
    if any(r.get("pass_median_min") for r in rows):
        print(
            "Noise: the widest ratio between the slowest and the fastest of one configuration's pass medians in\n"
            "the group. A whole pass can run slower when the shared machine is loaded; the time in the table is\n"
            "the median of the passes' medians, which leaves one such pass out."
        )
        print()
    print("Against primary rays (slowest over fastest lowering):")
    print()
    print(widen_sentence(spreads, name.split(",")[0]))
    print()

if refused:
    print("## Configurations refused")
    print()
    for (name, what, error), n in sorted(refused.items()):
        print(f"- `{name}`: {what} ({n} rows): {error}")
    print()

print("## How deep the stack goes")
print()
print(
    "The deepest stack each ray's walk reached, in the f64 reference (the kernel's push order: the farther\n"
    "child pushed, the nearer visited), from the native rows at N = bound with index entries:"
)
print()
print(depth_table([r for r in native if entry(r) == "index" and lowering(r) == "vector-locals"
                   and r["stack_size"] == r["stack_bound"]]))
print()

if ptx:
    print("## What ptxas makes of each stack (sm_86)")
    print()
    print(ptx_table(ptx))
    print()
