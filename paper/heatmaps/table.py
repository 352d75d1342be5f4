#!/usr/bin/env python3
"""Writes paper/heatmaps/README.md from the reports of paper/heatmaps/regenerate.

Usage: python3 paper/heatmaps/table.py paper/heatmaps/data > paper/heatmaps/README.md
"""

import json
import os
import sys
from pathlib import Path

FIGURES = [
    ("study_nodes", "builtin:study, the full stack: nodes visited"),
    ("study_triangles", "builtin:study, the full stack: triangles tested"),
    ("study_simt_efficiency", "builtin:study, the SIMT model: active lanes of each pixel's warp (%)"),
    ("wuson_nodes_stack", "Wuson.ply, the full stack: nodes visited"),
    ("wuson_nodes_short1", "Wuson.ply, a short stack of 1: nodes visited"),
    ("wuson_restarts_short1", "Wuson.ply, a short stack of 1: restarts"),
    ("wuson_stack", "Wuson.ply: the deepest stack of the f64 reference's walk"),
    ("far_sheet_minimal", "builtin:far-sheet, --robust minimal: pixels unlike the f64 reference's"),
    ("far_sheet_auto", "builtin:far-sheet, --robust auto: pixels unlike the f64 reference's"),
]


def main():
    data = Path(sys.argv[1] if len(sys.argv) > 1 else "paper/heatmaps/data")
    reports = {n: json.load(open(data / f"{n}.json")) for n, _ in FIGURES if (data / f"{n}.json").exists()}
    o = ["# Heatmaps: where the traversal's work goes", ""]
    o.append("Written by `paper/heatmaps/table.py` from `data/*.json` (`paper/heatmaps/regenerate`); do not edit by "
             "hand.")
    o.append("")
    o.append("`lalo render --shade nodes|triangles|restarts` draws one of the kernel's per-pixel counters instead "
             "of the image: the viridis colour map from the smallest count (dark blue) to the largest (yellow), "
             "the bar and the range's two ends below the image, and the counter's min, median and max in the "
             "report (`shade`). Nodes visited are internal nodes whose children the kernel tested and leaves "
             "whose triangles it tested; a restart is a short stack's walk starting again from the root's trail. "
             "The counters come from an instrumented kernel run once beside the timed one, whose outputs must "
             "equal the timed kernel's (both checksums below); the timed kernel has none. `--shade "
             "simt-efficiency` (`--backend simt`) colours each pixel by the active-lane percentage of its warp "
             "of 8 x 4 pixels, over a fixed 0-100 range. Each render here is native (the SIMT model's on the "
             "simt backend), 640x480, median BVH (leaves of fewer than 30 triangles); the image is the same as "
             "without `--shade` (the hit checksum below).")
    o.append("")
    o.append("| figure | scene | triangles | backend | traversal | stack | counter | min | median | max | mean "
             "nodes per pixel | mean triangles per pixel | hit checksum | timed / instrumented checksum |")
    o.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    for name, _ in FIGURES:
        r = reports.get(name)
        if r is None or "min" not in r["shade"]:
            continue
        s = r["shade"]
        c = r.get("counters")
        sums = "-" if c is None else f"{c['timed_checksum']} / {c['instrumented_checksum']}"
        o.append(f"| `{name}.png` | {os.path.basename(r['scene'])} | {r['triangles']:,} | {r['backend']} "
                 f"| {r['traversal']} | {r['stack_size']} | {s['counter']} | {s['min']} | {s['median']} "
                 f"| {s['max']} | {num(r['nodes_visited_per_ray'], '.1f')} "
                 f"| {num(r.get('triangles_tested_per_ray'), '.1f')} | {r['hit_checksum']} | {sums} |")
    eff = reports.get("study_simt_efficiency")
    if eff and eff.get("simt"):
        o.append("")
        o.append(f"The SIMT model's run of builtin:study (warps of 32 lanes) has an overall efficiency of "
                 f"{100 * eff['simt']['efficiency']:.1f} % (active lanes over issued instructions); per warp it "
                 f"runs from {eff['shade']['min']} % to {eff['shade']['max']} %, median "
                 f"{eff['shade']['median']} % (the figure: warps whose rays all miss at the top, the mesh's below).")
    o.append("")
    full, short = reports.get("wuson_nodes_stack"), reports.get("wuson_nodes_short1")
    if full and short:
        ratio = short["nodes_visited_per_ray"] / full["nodes_visited_per_ray"]
        same = "the same" if full["hit_checksum"] == short["hit_checksum"] else "a different"
        o.append(f"On Wuson.ply a short stack of one entry visits {ratio:.2f}x the nodes of the full stack "
                 f"({short['nodes_visited_per_ray']:.1f} against {full['nodes_visited_per_ray']:.1f} per "
                 f"pixel, {short['restarts_per_ray']:.2f} restarts per pixel) and renders {same} image (hit "
                 f"checksum).")
        o.append("")
    marked = [(n, reports[n]) for n, _ in FIGURES if n in reports and "ties" in reports[n]["shade"]]
    if marked:
        o.append("`--shade mismatch` paints, on the image, each pixel whose triangle differs from the f64 "
                 "reference's: blue where the two triangles share an edge (a tie along it), red for another "
                 "mismatch, magenta for a hole (the reference hits, the render misses).")
        o.append("")
        o.append("| figure | scene | robustness | ties (blue) | mismatches (red) | holes (magenta) | mismatching "
                 "pixels in the report |")
        o.append("|---|---|---|---|---|---|---|")
        for name, r in marked:
            s = r["shade"]
            included = ", ".join(f for f, v in r["robust"].items() if v == "included") or "none"
            o.append(f"| `{name}.png` | {r['scene']} | {included} | {s['ties']} | {s['mismatches']} | "
                     f"{s['holes']} | {r['reference']['mismatch_pixels']} |")
        o.append("")
    for name, caption in FIGURES:
        if name in reports:
            o.append(f"**{caption}**")
            o.append("")
            o.append(f"![{caption}](figures/{name}.png)")
            o.append("")
    print("\n".join(o).rstrip("\n"))


if __name__ == "__main__":
    main()
