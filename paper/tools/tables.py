#!/usr/bin/env python3
"""Markdown tables of the paper's studies, from the CSV files that `lalo bench` writes.

Usage: python3 paper/tools/tables.py KIND CSV... > TABLES.md

KIND is one of
  compile     per lowering at N = 10 and 64 (or --stacks): full compile time, each stage, node counts, sizes
              (`lalo bench compile`);
  render      every row of a render sweep: run time, Mrays/s, overflow and error against the reference;
  simt        the SIMT model's counters and modelled ms per lowering and N (rows of backend `simt`);
  accelerate  a simplifier sweep (`lalo bench compile --simplifier ...`); `--stacks 2,5,10` keeps those N;
  beyond      the "Beyond raytracing" tables from a folder holding compile_NAME.csv and run_NAME.csv;
  ptx         what ptxas and nvdisasm report per lowering, N, producer and sm (`lalo bench ptx`); `--stacks`
              keeps those N;
  ptx-model   the SIMT model's register estimate against ptxas's registers per lowering and N (sm_86, the
              storage lalo decides, ptxas's own register choice), with the estimate's error.

compile, render, simt, ptx and ptx-model print a `### \\`NAME.csv\\`` section per CSV; accelerate and beyond print the table
alone. Every table of paper/ is made here, by paper/robust/table.py or by paper/traversal/table.py."""
import csv
import sys
from pathlib import Path


def rows_of(path):
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return reader.fieldnames, list(reader)


def need(header, path, columns):
    missing = [c for c in columns if c not in header]
    if missing:
        sys.exit(f"{path}: the table has no column `{missing[0]}` (columns: {', '.join(header)})")


def num(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return None


def fixed(s, digits):
    v = num(s)
    return "-" if v is None else f"{v:.{digits}f}"


def dash(s):
    return s if s else "-"


def label(r):
    v = r.get("variant", "")
    return r["approach"] if v in ("-", "") else f"{r['approach']}/{v}"


def compile_table(path, stacks=(10, 64)):
    header, rows = rows_of(path)
    need(header, path, ["approach", "variant", "stack", "stage", "median_ms", "min_ms", "max_ms", "status"])
    out = ["| lowering | N | total ms (min-max) | lower | simplify | emit-spv | emit-wgsl | nodes lowered | "
           "nodes after | simplify ns/node | SPIR-V words | WGSL bytes | status |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for n in map(str, stacks):
        mine = [r for r in rows if r["stack"] == n]
        for l in dict.fromkeys(label(r) for r in mine):
            def of(stage):
                return next((r for r in mine if label(r) == l and r["stage"] == stage), None)

            total = of("total")
            if total is None:
                continue
            stage_ms = lambda s: "-" if of(s) is None else fixed(of(s)["median_ms"], 3)
            total_ms = "-" if total["median_ms"] == "" else (
                f"{fixed(total['median_ms'], 3)} ({fixed(total['min_ms'], 3)}-{fixed(total['max_ms'], 3)})")
            # Per node of the lowered kernel, the simplifier's input.
            simplify = of("simplify")
            per_node = "-"
            if simplify is not None:
                ms, nodes = num(simplify["median_ms"]), num(simplify.get("nodes_lowered"))
                if ms is not None and nodes is not None:
                    per_node = f"{ms * 1e6 / nodes:.0f}"
            status = f"error: {total['error']}" if total["status"] == "error" else total["status"]
            out.append(f"| {l} | {n} | {total_ms} | {stage_ms('lower')} | {stage_ms('simplify')} | "
                       f"{stage_ms('emit-spv')} | {stage_ms('emit-wgsl')} | {dash(total.get('nodes_lowered'))} | "
                       f"{dash(total.get('nodes_after'))} | {per_node} | {dash(total.get('spirv_words'))} | "
                       f"{dash(total.get('wgsl_bytes'))} | {status} |")
    return out


def render_table(path):
    header, rows = rows_of(path)
    need(header, path, ["scene", "bvh_builder", "backend", "peer", "stack_size", "render_ms_median", "status"])
    out = ["| builder | what | backend | N | ms median (min-max) | Mrays/s | overflow px | mismatch % | holes | "
           "depth RMSE | PSNR dB |",
           "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        what = label(r) if r["peer"] == "" else f"peer **{r['peer']}**"
        if r["status"] != "ok":
            out.append(f"| {r['bvh_builder']} | {what} | {r['backend']} | {r['stack_size']} | "
                       f"error: {r.get('error', '')} | | | | | | |")
            continue
        mismatch = num(r.get("reference_mismatch_fraction"))
        mismatch = "-" if mismatch is None else f"{mismatch * 100:.4f}"
        psnr = r.get("reference_psnr_db", "")
        out.append(f"| {r['bvh_builder']} | {what} | {r['backend']} | {dash(r['stack_size'])} | "
                   f"{fixed(r['render_ms_median'], 1)} ({fixed(r.get('render_ms_min'), 1)}-"
                   f"{fixed(r.get('render_ms_max'), 1)}) | {fixed(r.get('mrays_per_s'), 2)} | "
                   f"{dash(r.get('overflow_pixels'))} | {mismatch} | {dash(r.get('reference_holes'))} | "
                   f"{fixed(r.get('reference_depth_rmse'), 6)} | {'inf' if psnr == 'inf' else fixed(psnr, 1)} |")
    return out


def simt_table(path):
    header, rows = rows_of(path)
    # The SIMT model's columns are those of the render CSV that start with `simt_` (bench/src/schema.rs).
    need(header, path, ["approach", "variant", "backend", "stack_size", "status"])
    if not any(c.startswith("simt_") for c in header):
        sys.exit(f"{path}: no simt_ column: not a render CSV of the SIMT model")
    out = ["| lowering | N | instr/ray | efficiency | nodes | triangles | scratch | local | sectors/ray | "
           "registers | occupancy | RTX 3070 Laptop ms | H100 SXM ms |",
           "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["backend"] != "simt" or r["status"] != "ok":
            continue
        g = lambda c, d: fixed(r.get(f"simt_{c}"), d)
        out.append(f"| {label(r)} | {r['stack_size']} | {g('instructions_per_ray', 0)} | {g('efficiency', 3)} | "
                   f"{g('sectors_nodes', 1)} | {g('sectors_triangles', 1)} | {g('sectors_scratch', 1)} | "
                   f"{g('sectors_local', 1)} | {g('sectors_total', 1)} | {r.get('simt_registers', '')} | "
                   f"{g('occupancy', 3)} | {g('ms_rtx3070_laptop', 3)} | {g('ms_h100_sxm', 3)} |")
    # Data with ptxas's registers and SASS (`--simt-registers ptxas`): the model against NVIDIA's code.
    if "simt_registers_source_rtx3070_laptop" not in header:
        return out
    out += ["", "The model against ptxas's code for sm_86 (RTX 3070 Laptop profile) and sm_90 (H100): registers "
            "the profile is modelled with (and where they come from) beside the model's estimate; warp "
            "instructions and local-memory instructions per ray, the model's own and ptxas's SASS of each "
            "statement weighted by the model's count of it.", "",
            "| lowering | N | model live words | sm_86 registers | sm_90 registers | model instr/ray | "
            "SASS instr/ray sm_86 (ratio) | SASS instr/ray sm_90 (ratio) | model local/ray | SASS LDL+STL/ray sm_86 "
            "(ratio) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def ratio(a, b, digits=0):
        a, b = num(a), num(b)
        return "-" if a is None or not b else f"{a:.{digits}f} ({a / b:.2f})"

    for r in rows:
        if r["backend"] != "simt" or r["status"] != "ok":
            continue
        regs = lambda k: f"{r[f'simt_registers_{k}']} ({r[f'simt_registers_source_{k}']})"
        model_i, model_l = r["simt_instructions_per_ray"], r["simt_local_instructions_per_ray"]
        out.append(f"| {label(r)} | {r['stack_size']} | {r['simt_registers']} | {regs('rtx3070_laptop')} | "
                   f"{regs('h100_sxm')} | {fixed(model_i, 0)} | "
                   f"{ratio(r['simt_sass_instructions_per_ray_rtx3070_laptop'], num(model_i))} | "
                   f"{ratio(r['simt_sass_instructions_per_ray_h100_sxm'], num(model_i))} | {fixed(model_l, 1)} | "
                   f"{ratio(r['simt_sass_local_per_ray_rtx3070_laptop'], num(model_l), 1)} |")
    # Data with the caches' columns: the same run replayed through each profile's L1s and L2.
    if "simt_cache_ms_rtx3070_laptop" not in header:
        return out
    out += ["", "With each profile's caches (the run's sectors replayed through a per-SM L1 and the shared L2): "
            "hit rates, L2 and DRAM sectors per ray, and the modelled frame time beside the DRAM-only one "
            "(ratio: DRAM-only / cached).", "",
            "| lowering | N | L1 hit sm_86 | L2 hit sm_86 | L2 sectors/ray sm_86 | DRAM sectors/ray sm_86 | "
            "RTX 3070 Laptop ms cached (ratio) | L1 hit sm_90 | DRAM sectors/ray sm_90 | H100 SXM ms cached (ratio) |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["backend"] != "simt" or r["status"] != "ok":
            continue
        g = lambda c, d: fixed(r.get(f"simt_{c}"), d)

        def cached(k):
            c, flat = num(r.get(f"simt_cache_ms_{k}")), num(r.get(f"simt_ms_{k}"))
            return "-" if c is None or flat is None or not c else f"{c:.3f} ({flat / c:.1f}x)"

        out.append(f"| {label(r)} | {r['stack_size']} | {g('l1_hit_rate_rtx3070_laptop', 3)} | "
                   f"{g('l2_hit_rate_rtx3070_laptop', 3)} | {g('l2_sectors_per_ray_rtx3070_laptop', 1)} | "
                   f"{g('dram_sectors_per_ray_rtx3070_laptop', 1)} | {cached('rtx3070_laptop')} | "
                   f"{g('l1_hit_rate_h100_sxm', 3)} | {g('dram_sectors_per_ray_h100_sxm', 1)} | "
                   f"{cached('h100_sxm')} |")
    return out


def accelerate_table(path, stacks=None):
    """A time is `median (min-max)` in ms, 3 decimals below 10 and 1 from there; empty cells print as `-`."""
    header, rows = rows_of(path)
    need(header, path, ["simplifier", "stack", "median_ms", "min_ms", "max_ms", "runs", "inlines", "rebuilds",
                        "size_in", "size_out", "status"])

    def t(x):
        if x == "":
            return "-"
        return f"{float(x):.3f}" if float(x) < 10 else f"{float(x):.1f}"

    def thousands(x):
        return "-" if x == "" else f"{int(x):,}"

    out = ["| simplifier | N | median ms (min-max) | inlines | rebuilds | term size in -> out | status |",
           "|---|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        if r["simplifier"].startswith("#") or (stacks and r["stack"] not in stacks) or r["status"] == "skipped":
            continue
        ms = "-" if r["median_ms"] == "" else f"{t(r['median_ms'])} ({t(r['min_ms'])}-{t(r['max_ms'])})"
        if r["median_ms"] != "" and r["runs"] == "1":
            ms = t(r["median_ms"])
        size = "-" if r["size_in"] == "" and r["size_out"] == "" else f"{dash(r['size_in'])} -> {dash(r['size_out'])}"
        out.append(f"| {r['simplifier']} | {r['stack']} | {ms} | {dash(r['inlines'])} | {thousands(r['rebuilds'])} | "
                   f"{size} | {r['status']} |")
    return out


def beyond_tables(data):
    """Per workload and lowering, compile time to SPIR-V (lower + simplify + emit-spv, median ms) and GPU run
    time (median dispatch ms, SPIR-V and WGSL) at the three sizes of the run sweep, and the fastest lowering
    per size."""
    out = []
    for name in ["knn", "median", "histogram", "rpn"]:
        comp, run = data / f"compile_{name}.csv", data / f"run_{name}.csv"
        if not comp.exists() or not run.exists():
            continue
        c, r = rows_of(comp)[1], rows_of(run)[1]
        sizes = sorted({int(x["stack"]) for x in r})
        lowerings = list(dict.fromkeys(label(x) for x in r))

        def compile_ms(l, n):
            parts = [x for x in c if label(x) == l and int(x["stack"]) == n
                     and x["stage"] in ("lower", "simplify", "emit-spv")]
            if len(parts) < 3 or any(p["median_ms"] == "" for p in parts):
                return None, next((x["status"] for x in c if label(x) == l and int(x["stack"]) == n), "-")
            return sum(float(p["median_ms"]) for p in parts), "ok"

        def run_ms(l, n, b):
            row = next((x for x in r if label(x) == l and int(x["stack"]) == n and x["backend"] == b), None)
            if row is None or row["median_ms"] == "":
                return None, "error" if row else "-"
            return float(row["median_ms"]), row["status"]

        grid = f'{r[0]["grid_w"]}x{r[0]["grid_h"]}'
        out.append(f"**{name}** (run over a {grid} grid; compile = lower + simplify + emit-spv; run = median GPU "
                   f"dispatch)\n")
        head = " | ".join(f"compile N={n}" for n in sizes) + " | " + " | ".join(
            f"spv N={n} | wgsl N={n}" for n in sizes)
        out.append(f"| lowering | {head} |")
        out.append("|---|" + "---:|" * (3 * len(sizes)))
        fmt = lambda v, st: ("-" if v is None else f"{v:.2f}") + ("" if st == "ok" else f" ({st})")
        for l in lowerings:
            cells = [fmt(*compile_ms(l, n)) for n in sizes]
            for n in sizes:
                cells += [fmt(*run_ms(l, n, "spv")), fmt(*run_ms(l, n, "wgsl"))]
            out.append(f"| {l} | " + " | ".join(cells) + " |")
        wins = []
        for n in sizes:
            best = {}
            for b in ("spv", "wgsl"):
                ok = [(run_ms(l, n, b)[0], l) for l in lowerings if run_ms(l, n, b)[1] == "ok"]
                if ok:
                    best[b] = min(ok)
            cm = [(compile_ms(l, n)[0], l) for l in lowerings if compile_ms(l, n)[0] is not None]
            wins.append(f"N={n}: run {', '.join(f'{b} {v[1]} ({v[0]:.2f} ms)' for b, v in best.items())}; "
                        f"compile {min(cm)[1]} ({min(cm)[0]:.2f} ms)")
        out.append("\nFastest: " + "; ".join(wins) + ".\n")
    return out


def ptx_table(path, stacks=None):
    header, rows = rows_of(path)
    need(header, path, ["kernel", "approach", "variant", "stack", "sm", "maxrregcount", "registers",
                        "stack_frame_bytes", "spill_store_bytes", "spill_load_bytes", "sass_instructions",
                        "sass_local_loads", "sass_local_stores", "occupancy_warps", "occupancy_max_warps",
                        "occupancy_limit", "simt_live_words", "simt_local_words", "ptx_local_words", "status"])
    limited = any(r["maxrregcount"] for r in rows)
    # Data written before the sweep had producers hold lalo's PTX only.
    stored = "storage_by" in header and len({r["storage_by"] for r in rows}) > 1
    generic = "sass_generic_loads" in header
    out = [f"| kernel | lowering | N | sm |{' maxrregcount |' if limited else ''}{' stored by |' if stored else ''}"
           " registers | model live words | .local words | stack frame B | spill st/ld B | SASS | LDL | STL |"
           f" LDG | STG |{' LD | ST |' if generic else ''} warps/SM | status |",
           f"|---|---|---:|---:|{'---:|' if limited else ''}{'---|' if stored else ''}---:|---:|---:|---:|---:|"
           f"---:|---:|---:|---:|---:|{'---:|---:|' if generic else ''}---:|---|"]
    for r in rows:
        if stacks and r["stack"] not in stacks:
            continue
        lead = (f"| {r['kernel']} | {label(r)} | {r['stack']} | {r['sm']} |"
                f"{' ' + dash(r['maxrregcount']) + ' |' if limited else ''}"
                f"{' ' + r['storage_by'] + ' |' if stored else ''}")
        if r["status"] != "ok":
            out.append(lead + " - |" * (13 if generic else 11) + f" {r['status']} |")
            continue
        warps = f"{r['occupancy_warps']}/{r['occupancy_max_warps']} ({r['occupancy_limit']})"
        ld_st = f" {r['sass_generic_loads']} | {r['sass_generic_stores']} |" if generic else ""
        out.append(lead + f" {r['registers']} | "
                   f"{r['simt_live_words']} | {r['ptx_local_words']} | {r['stack_frame_bytes']} | "
                   f"{r['spill_store_bytes']}/{r['spill_load_bytes']} | {r['sass_instructions']} | "
                   f"{r['sass_local_loads']} | {r['sass_local_stores']} | {r['sass_global_loads']} | "
                   f"{r['sass_global_stores']} |{ld_st} {warps} | ok |")
    return out


def ptx_model_table(path):
    """The model's live words against ptxas's registers, one row per kernel and lowering, one column per N."""
    header, rows = rows_of(path)
    need(header, path, ["kernel", "approach", "variant", "stack", "sm", "maxrregcount", "registers",
                        "simt_live_words", "status"])
    keep = [r for r in rows if r["sm"] == "86" and not r["maxrregcount"] and r["status"] == "ok"
            and r.get("storage_by", "lalo") == "lalo"]
    stacks = sorted({int(r["stack"]) for r in keep})
    lines = []
    for r in keep:
        key = (r["kernel"], label(r))
        if key not in lines:
            lines.append(key)
    out = ["| kernel | lowering | " + " | ".join(f"N = {n}" for n in stacks) + " | mean abs. error |",
           "|---|---|" + "---:|" * (len(stacks) + 1)]
    for kernel, lowering in lines:
        cells, errors = [], []
        for n in stacks:
            r = next((r for r in keep if (r["kernel"], label(r)) == (kernel, lowering) and int(r["stack"]) == n),
                     None)
            if r is None:
                cells.append("-")
                continue
            model, regs = int(r["simt_live_words"]), int(r["registers"])
            err = (model - regs) / regs
            errors.append(abs(err))
            cells.append(f"{model} / {regs} ({100 * err:+.0f}%)")
        mean = f"{100 * sum(errors) / len(errors):.0f}%" if errors else "-"
        out.append(f"| {kernel} | {lowering} | " + " | ".join(cells) + f" | {mean} |")
    return out


def main(argv):
    if len(argv) < 2:
        sys.exit(__doc__)
    kind, args = argv[0], argv[1:]
    stacks = None
    if "--stacks" in args:
        i = args.index("--stacks")
        stacks, args = args[i + 1].split(","), args[:i] + args[i + 2:]
    sections = {"compile": lambda p: compile_table(p, stacks or (10, 64)), "render": render_table,
                "simt": simt_table, "ptx": lambda p: ptx_table(p, set(stacks) if stacks else None),
                "ptx-model": ptx_model_table}
    if kind in sections:
        out = [f"<!-- generated by paper/tools/tables.py {kind} from the CSV files; do not edit -->"]
        for path in args:
            out += ["", f"### `{Path(path).name}`", ""] + sections[kind](path)
        print("\n".join(out))
    elif kind == "accelerate":
        print("\n".join(accelerate_table(args[0], set(stacks) if stacks else None)))
    elif kind == "beyond":
        print("\n".join(beyond_tables(Path(args[0]))))
    else:
        sys.exit(f"unknown table kind `{kind}`\n\n{__doc__}")


if __name__ == "__main__":
    main(sys.argv[1:])
