#!/usr/bin/env python3
"""Merges passes of one `lalo bench render` sweep into one table, a row per configuration.

A sweep run several times in turn (passes) spreads the load of a shared machine over every configuration
alike, rather than letting it fall on whichever ran while it lasted. Each configuration's merged row is its
first pass's row with: render_ms_median the median of the passes' medians, render_ms_min and render_ms_max
the extremes over every pass, runs the frames of all passes, mrays_per_s from the merged median, and a
`passes` column, and `pass_median_min` and `pass_median_max`, the range of the passes' medians (how far
one pass's median can move: differences within it are noise). Every other field (counters, checksums, errors, the SIMT model's modelled ms) is the same in
every pass, or is the first pass's.

Usage: python3 paper/tools/merge_passes.py OUT.csv PASS.csv... (each PASS.csv one pass: the render CSV of the
whole sweep, or its parts in order)"""
import csv
import statistics
import sys

KEY = ["scene", "width", "height", "bvh_builder", "approach", "variant", "backend", "peer", "traversal",
       "stack_element", "bvh_width", "stack_size", "robust_choice", "chosen_by", "rays_kind", "rays_order"]

out_path, parts = sys.argv[1], sys.argv[2:]
header = None
merged = {}
for part in parts:
    with open(part, newline="") as fh:
        reader = csv.DictReader(fh)
        if header is None:
            header = reader.fieldnames
        elif reader.fieldnames != header:
            sys.exit(f"{part}: its columns differ from {parts[0]}'s")
        for row in reader:
            merged.setdefault(tuple(row.get(k, "") for k in KEY), []).append(row)

with open(out_path, "w", newline="") as fh:
    writer = csv.DictWriter(fh, fieldnames=header + ["passes", "pass_median_min", "pass_median_max"],
                            lineterminator="\n")
    writer.writeheader()
    for rows in merged.values():
        row = dict(rows[0])
        timed = [r for r in rows if r["status"] == "ok" and r["render_ms_median"] != ""]
        row["pass_median_min"] = row["pass_median_max"] = ""
        if timed:
            medians = [float(r["render_ms_median"]) for r in timed]
            median = statistics.median(medians)
            row["pass_median_min"], row["pass_median_max"] = repr(min(medians)), repr(max(medians))
            row["render_ms_median"] = repr(median)
            row["render_ms_min"] = repr(min(float(r["render_ms_min"]) for r in timed))
            row["render_ms_max"] = repr(max(float(r["render_ms_max"]) for r in timed))
            row["runs"] = str(sum(int(r["runs"]) for r in timed))
            pixels = float(row["width"]) * float(row["height"])
            row["mrays_per_s"] = repr(pixels / (median * 1e3))
        if any(r["status"] != "ok" for r in rows):
            bad = next(r for r in rows if r["status"] != "ok")
            row["status"], row["error"] = bad["status"], bad["error"]
        row["passes"] = str(len(timed))
        writer.writerow(row)
print(f"wrote {out_path} ({len(merged)} configurations from {len(parts)} files)")
