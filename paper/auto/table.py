#!/usr/bin/env python3
"""Writes paper/auto/README.md: the cost procedure of `--approach auto`, the cost table it is built with
(paper/auto/data/costs.csv, made by `lalo bench costs` in paper/auto/regenerate) and the regret tables (the
workloads' run_*.csv and decisions_*.csv, the traversal kernel's traversal_*.csv). Every number is read from
those CSVs. Also writes DATA_DIR/regret.csv (target, case, policy, ratio: each case's time under auto and
under the best constant policies over the fastest lowering's), which `lalo bench plot` draws.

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
w("`lalo render` take `--approach auto` (with `--target native|lavapipe|sm_86|sm_90`, by default the one")
w("`--backend` runs on), `lalo view` uses it for its first frame, `lalo run` also takes `--approach tune`,")
w("`lalo bench auto` lists the choices, and `lalo bench render` and `lalo bench run` take `auto` (and `run`")
w("`tune`) in their lists of lowerings; `--explain` prints every candidate's cost. The procedure")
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
w("  model is zero by construction. `lalo render` runs the model on a sample of at most 16,384 of its rays")
w("  (the camera's at a lower resolution, or whole warps of a ray set) and, with `--stack auto` and the stack")
w("  traversal, also chooses the walk: the exact stack at the BVH's bound, or a short stack of 4 or 8")
w("  entries, each with its own best lowering (`cli/src/auto.rs`). On CPU targets the table cannot see a")
w("  short stack's restarts, and the walk is left as given.")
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
            # auto's and tune's own rows are not candidates: they are compared with them below.
            if r["status"] != "ok" or r.get("chosen_by"):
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
            if t in ("native", "lavapipe"):
                summary_regrets.setdefault(t, []).append(reg)
                summary_labels.setdefault(t, []).append(f"{case[0]} N={case[1]}")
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
        if not modelled:
            for p in policies:
                summary_const.setdefault(t, {}).setdefault(p, []).extend(const[p])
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


figure_rows = []


def own_rows():
    """(kernel, N, cost target) -> {"auto"|"tune": (lowering, (median, min, max))}: the rows `lalo bench run`
    made of auto's choice (timed again) and of tune's (timed by tune)."""
    out = {}
    for p in sorted(data.glob("run_*.csv")):
        for r in csv.DictReader(open(p)):
            by = r.get("chosen_by", "")
            target = {"native": "native", "wgsl": "lavapipe"}.get(r["backend"])
            if not by or not target or r["status"] != "ok":
                continue
            l = r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")
            key = "tune" if by == "tune" else "auto"
            out.setdefault((r["kernel"], int(r["stack"]), target), {})[key] = (
                name(l), (float(r["median_ms"]), float(r["min_ms"]), float(r["max_ms"])))
    return out


def spread(t):
    """A row's relative spread: (max - min) / median."""
    return (t[2] - t[1]) / t[0]


def tune_section():
    """tune's choice against the side-by-side sweep, and where auto and tune disagree."""
    own = own_rows()
    measured = measured_times()
    cases = sorted(k for k, v in own.items() if "tune" in v and k in measured)
    if not cases:
        return []
    o = ["## tune", ""]
    o.append("The same `lalo bench run` sweeps end with one row per backend of `--approach tune`: every lowering")
    o.append("run again by tune itself (warm-up + 7 runs, outputs checked against the interpreter), the fastest")
    o.append("median kept. Its choice is scored on the sweep's side-by-side rows, an independent measurement:")
    o.append("*regret* as above, and *noise* the larger relative spread ((max - min) / median) of the two rows")
    o.append("compared, the fastest's and tune's choice's. tune is within the noise where its regret is at most")
    o.append("that.")
    o.append("")
    o.append("| kernel | N | target | tune chose | fastest | tune's regret | noise | within noise | tune's own ms |")
    o.append("|---|---|---|---|---|---|---|---|---|")
    verdicts = {}
    for case in cases:
        times = measured[case]
        best_l = min(times, key=lambda l: times[l][0])
        chosen, own_ms = own[case]["tune"]
        if chosen not in times:
            continue
        reg = times[chosen][0] / times[best_l][0] - 1
        noise = max(spread(times[best_l]), spread(times[chosen]))
        ok = reg <= noise + 1e-12
        verdicts.setdefault(case[2], []).append((ok, reg, noise, case, chosen, best_l))
        o.append(f"| {case[0]} | {case[1]} | {case[2]} | {chosen} | {best_l} | {pct(reg)} | {pct(noise)} | "
                 f"{'yes' if ok else 'no'} | {own_ms[0]:.3f} |")
    o.append("")
    for t, vs in verdicts.items():
        within = sum(v[0] for v in vs)
        worst = max(vs, key=lambda v: v[1] - v[2])
        o.append(f"- {t}: tune within the noise in {within} of {len(vs)} cases; median regret "
                 f"{pct(median([v[1] for v in vs]))}; the largest excess over the noise: {worst[3][0]} at N = "
                 f"{worst[3][1]}, regret {pct(worst[1])} against noise {pct(worst[2])} (chose {worst[4]}, "
                 f"fastest {worst[5]}).")
    o.append("")
    o.append("### Where auto and tune disagree")
    o.append("")
    o.append("auto's choice (the cost table's) against tune's (measured), both scored on the side-by-side rows;")
    o.append("*auto / tune* is the time of auto's choice over that of tune's. *auto's own row* is the time of")
    o.append("`lalo bench run`'s row of auto's choice, run a second time after the sweep, over the sweep's row")
    o.append("of the same lowering: the measurement's own noise.")
    o.append("")
    o.append("| kernel | N | target | auto chose | tune chose | auto / tune | auto's own row |")
    o.append("|---|---|---|---|---|---|---|")
    agree = 0
    total = 0
    for case in cases:
        times = measured[case]
        if "auto" not in own[case]:
            continue
        a, a_ms = own[case]["auto"]
        tn, _ = own[case]["tune"]
        if a not in times or tn not in times:
            continue
        total += 1
        if a == tn:
            agree += 1
            continue
        o.append(f"| {case[0]} | {case[1]} | {case[2]} | {a} | {tn} | {times[a][0] / times[tn][0]:.2f}x | "
                 f"{a_ms[0] / times[a][0]:.2f}x |")
    o.append("")
    o.append(f"auto and tune chose the same lowering in {agree} of {total} cases.")
    o.append("")
    return o


def pass_spread(r):
    """The spread of a merged row's pass medians, (max - min) / median; 0 for a single pass."""
    if not r.get("pass_median_min"):
        return 0.0
    return (float(r["pass_median_max"]) - float(r["pass_median_min"])) / float(r["render_ms_median"])


summary_regrets = {}
summary_const = {}
summary_labels = {}


def summary_section():
    """auto's regret per measured target over every case of both tables."""
    if not summary_regrets:
        return []
    o = ["## Summary", ""]
    o.append("Measured regret over every case of the two tables below (the workloads and the traversal kernel),")
    o.append("per CPU target, beside the best constant policy over the same cases (no GPU regret is claimed:")
    o.append("nothing here ran on a GPU):")
    o.append("")
    for t, regs in summary_regrets.items():
        const = {p: v for p, v in summary_const.get(t, {}).items() if len(v) == len(regs)}
        line = (f"- {t}: auto's median regret {pct(median(regs))}, worst {pct(max(regs))}, "
                f"{sum(r <= 0.05 for r in regs)} of {len(regs)} cases within 5 %")
        if const:
            best = min(const, key=lambda p: (median(const[p]), max(const[p])))
            beats = sum(a < c - 1e-12 for a, c in zip(regs, const[best]))
            loses = sum(a > c + 1e-12 for a, c in zip(regs, const[best]))
            line += (f"; the best constant policy, always {best}: median {pct(median(const[best]))}, worst "
                     f"{pct(max(const[best]))}; auto beats it in {beats} cases and loses to it in {loses}.")
            for label, a, c in zip(summary_labels[t], regs, const[best]):
                figure_rows.append((t, label, "auto", 1 + a))
                figure_rows.append((t, label, f"always {best}", 1 + c))
        o.append(line)
    o.append("")
    return o


def scene_name(s):
    return s.split(":", 1)[1] if s.startswith("builtin:") else Path(s).stem


def traversal_rows(path):
    """(scene, ray kind) -> (named rows by lowering, auto rows by cost target), from a render CSV."""
    out = {}
    if not path.exists():
        return out
    for r in csv.DictReader(open(path)):
        if r["status"] != "ok":
            continue
        l = r["approach"] + (f"/{r['variant']}" if r["variant"] not in ("", "-") else "")
        case = (scene_name(r["scene"]), r["rays_kind"].split(":")[0])
        named, auto = out.setdefault(case, ({}, {}))
        by = r.get("chosen_by", "")
        if by.startswith("auto:"):
            auto[by[5:]] = (l, r)
        elif not by:
            named[l] = r
    return out


def sweep_of(name, rows):
    """How a traversal sweep was run: its size, passes and frames per pass, from its rows."""
    r = next((r for _, (named, _) in rows.items() for r in named.values()), None)
    if r is None:
        return f"{name}: not run"
    passes = int(r.get("passes") or 1)
    return f"{name} {r['width']}x{r['height']}, {passes} x (warm-up + {int(r['runs']) // passes} frames)"


def traversal_section():
    native = traversal_rows(data / "traversal_native.csv")
    lavapipe = traversal_rows(data / "traversal_lavapipe.csv")
    simt = traversal_rows(data / "traversal_simt.csv")
    if not (native or lavapipe or simt):
        return []
    o = ["## Regret on the traversal kernel", ""]
    o.append("The BVH traversal kernel (median BVH, the stack at the BVH's bound) on builtin:study and two meshes")
    o.append("of assimp's test models (Wuson.ply, spider.obj), for primary, ambient-occlusion (4 rays per hit)")
    o.append("and shadow rays: every lowering and auto's choice rendered by `lalo bench render --approach")
    o.append(f"all,auto` ({sweep_of('native', native)};")
    o.append(f"{sweep_of('lavapipe', lavapipe)}; the median of the pass medians of the timed rays' pass).")
    o.append("Regret uses the side-by-side row of the lowering auto chose; *auto's own row* is the frame time")
    o.append("of the render auto made itself over that row, the measurement's noise. The traversal kernel was")
    o.append("in no cost sweep. Scenes:")
    o.append("")
    scenes = {}
    for rows in (native, lavapipe, simt):
        for (s, _), (named, _) in rows.items():
            r = next(iter(named.values()), None)
            if r:
                scenes.setdefault(s, r)
    for s, r in scenes.items():
        o.append(f"- {s}: {int(r['triangles']):,} triangles ({r['dropped_triangles']} dropped at load), BVH of "
                 f"{int(r['bvh_nodes']):,} nodes, stack bound {r['stack_bound']}.")
    o.append("")
    for t, rows, what in (("native", native, "native (measured)"), ("lavapipe", lavapipe, "lavapipe (measured)")):
        if not rows:
            continue
        o.append(f"### {what}")
        o.append("")
        o.append("| scene | rays | auto chose | fastest | auto's regret | noise | auto's own row |")
        o.append("|---|---|---|---|---|---|---|")
        regs = []
        const = {}
        within = 0
        for case in sorted(rows):
            named, auto = rows[case]
            if t not in auto or not named:
                continue
            times = {name(l): float(r["render_ms_median"]) for l, r in named.items()}
            chosen, own = auto[t]
            chosen = name(chosen)
            best_l = min(times, key=times.get)
            reg = times[chosen] / times[best_l] - 1 if chosen in times else float("inf")
            regs.append((reg, case, chosen, best_l))
            for l in times:
                const.setdefault(l, {})[case] = times[l] / times[best_l] - 1
            own_ratio = float(own["render_ms_median"]) / times[chosen] if chosen in times else float("nan")
            rows_by = {name(l): r for l, r in named.items()}
            noise = max(pass_spread(rows_by[best_l]), pass_spread(rows_by.get(chosen, rows_by[best_l])))
            within += reg <= noise + 1e-12
            o.append(f"| {case[0]} | {case[1]} | {chosen} | {best_l} | {pct(reg)} | {pct(noise)} | "
                     f"{own_ratio:.2f}x |")
        o.append("")
        if not regs:
            continue
        worst = max(regs)
        o.append(f"auto: median regret {pct(median([r[0] for r in regs]))}, worst {pct(worst[0])} ({worst[1][0]}, "
                 f"{worst[1][1]} rays, chose {worst[2]}, fastest {worst[3]}), over {len(regs)} cases; within the "
                 f"noise (the larger spread of the two rows' pass medians, (max - min) / median) in {within}.")
        o.append("")
        summary_regrets.setdefault(t, []).extend(r[0] for r in regs)
        summary_labels.setdefault(t, []).extend(f"{r[1][0]} {r[1][1]}" for r in regs)
        cases = [r[1] for r in regs]
        policies = {l: [c.get(k, float("inf")) for k in cases] for l, c in const.items()}
        for p, values in policies.items():
            summary_const.setdefault(t, {}).setdefault(p, []).extend(values)
        ranked = sorted(policies, key=lambda p: (median(policies[p]), max(policies[p])))
        o.append("| constant policy | median regret | worst regret |")
        o.append("|---|---|---|")
        for p in ranked:
            o.append(f"| {p} | {pct(median(policies[p]))} | {pct(max(policies[p]))} |")
        o.append("")
        bestp = ranked[0]
        beats = sum(r[0] < c - 1e-12 for r, c in zip(regs, policies[bestp]))
        loses = sum(r[0] > c + 1e-12 for r, c in zip(regs, policies[bestp]))
        o.append(f"The best constant policy here is {bestp} (median {pct(median(policies[bestp]))}); auto beats it "
                 f"in {beats} of {len(regs)} cases and loses to it in {loses}.")
        o.append("")
    if simt:
        o.append("### The SIMT model (modelled, not measured)")
        o.append("")
        o.append("At 96x72, one run per lowering; auto chose for each GPU profile by the model on a sample of at")
        o.append("most 16,384 of the rays traced (here all of them), so its choice should be the model's fastest")
        o.append("row: a check of the procedure, not a regret. The constant policies' modelled regret:")
        o.append("")
        for target, key in (("sm_86", "rtx3070_laptop"), ("sm_90", "h100_sxm")):
            column = f"simt_cache_ms_{key}"
            const = {}
            same = 0
            total = 0
            missed = []
            for case in sorted(simt):
                named, auto = simt[case]
                times = {name(l): float(r[column]) for l, r in named.items() if r.get(column)}
                if not times:
                    continue
                best_l = min(times, key=times.get)
                for l in times:
                    const.setdefault(l, []).append(times[l] / times[best_l] - 1)
                if target in auto:
                    total += 1
                    chosen = name(auto[target][0])
                    if chosen == best_l:
                        same += 1
                    else:
                        missed.append(f"{case[0]} {case[1]}: chose {chosen}, the rows' fastest {best_l} "
                                      f"({pct(times.get(chosen, float('inf')) / times[best_l] - 1)})")
            if not const:
                continue
            o.append(f"**{target}** ({key}): auto chose the model's fastest row in {same} of {total} cases"
                     + (f"; elsewhere {'; '.join(missed)}." if missed else "."))
            o.append("")
            o.append("| constant policy | median regret | worst regret |")
            o.append("|---|---|---|")
            for p in sorted(const, key=lambda p: (median(const[p]), max(const[p]))):
                o.append(f"| {p} | {pct(median(const[p]))} | {pct(max(const[p]))} |")
            o.append("")
    return o


def walks_section():
    """`lalo render --approach auto` on the SIMT model: the walk it chose (exact stack or short stack) with
    its lowering, against the sweep's best exact-stack row of the same case."""
    import json
    folder = data / "walks"
    reports = sorted(folder.glob("*.json")) if folder.is_dir() else []
    if not reports:
        return []
    simt = traversal_rows(data / "traversal_simt.csv")
    profiles = {"sm_86": "rtx3070_laptop", "sm_90": "h100_sxm"}
    o = ["### The walk: exact stack or short stack (the SIMT model)", ""]
    o.append("`lalo render --approach auto --target sm_86|sm_90` with `--stack auto` also chooses how the kernel")
    o.append("walks the BVH: the exact stack at the BVH's bound, or a short stack of 4 or 8 entries (a ring that")
    o.append("restarts from a trail instead of overflowing: exact too), each priced with its own best lowering by")
    o.append("the model on the camera's rays at most 16,384 of them (for secondary rays a stand-in: the set is")
    o.append("traced after the choice). Its render (96x72, `data/walks/`) against the sweep's fastest")
    o.append("exact-stack row of the same case; below 1 the short stack beat every lowering of the exact one.")
    o.append("")
    o.append("| scene | rays | target | walks priced (modelled ms) | auto chose | its modelled ms | / best exact-stack row |")
    o.append("|---|---|---|---|---|---|---|")
    shorter = 0
    for p in reports:
        import re
        stem, kind, target = re.fullmatch(r"(.+)_([a-z]+)_(sm_\d+)", p.stem).groups()
        r = json.load(open(p))
        key = profiles[target]
        ms = next((m["cache"]["ms"] for m in r["simt"]["modelled"] if m["profile"] == key and m.get("cache")), None)
        lowering = r["approach"] + (f"/{r['variant']}" if r.get("variant") else "")
        chosen = f"{r['traversal']} N={r['stack_size']}, {lowering}"
        priced = []
        txt = p.with_suffix(".txt")
        if txt.exists():
            for line in open(txt):
                head, _, rest = line.strip().partition(": ")
                walk = rest.split(":")[0]
                if head == "auto" and " at " in rest and walk.count("N=") == 1 and " with " not in walk:
                    walk = rest.split(":")[0]
                    priced.append(f"{walk} {float(rest.split(' at ')[1].split()[0]):.4f}")
        named, _ = simt.get((stem, kind), ({}, {}))
        column = f"simt_cache_ms_{key}"
        times = [float(x[column]) for x in named.values() if x.get(column)]
        ratio = f"{ms / min(times):.2f}" if ms and times else "-"
        shorter += r["traversal"] == "short-stack"
        o.append(f"| {stem} | {kind} | {target} | {'; '.join(priced)} | {chosen} | "
                 f"{ms:.4f} | {ratio} |" if ms else f"| {stem} | {kind} | {target} | {'; '.join(priced)} | {chosen} | - | - |")
    o.append("")
    o.append(f"auto chose a short stack in {shorter} of {len(reports)} cases.")
    o.append("")
    return o


def write_figure_rows():
    with open(data / "regret.csv", "w", newline="") as f:
        w_ = csv.writer(f, lineterminator="\n")
        w_.writerow(["target", "case", "policy", "ratio"])
        for t, case, policy, ratio in figure_rows:
            w_.writerow([t, case, policy, "inf" if ratio == float("inf") else f"{ratio:.6f}"])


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
out.extend(tune_section())
out.extend(traversal_section())
out.extend(walks_section())
at = out.index("## The cost table")
out[at:at] = summary_section()
if figure_rows:
    write_figure_rows()
    out.append("## Figures")
    out.append("")
    out.append("Per measured target, each case's time under auto's choice and under the best constant policy of")
    out.append("the summary over the fastest lowering's (1 = no regret; `lalo bench plot` from `data/regret.csv`):")
    out.append("")
    for t in dict.fromkeys(r[0] for r in figure_rows):
        out.append(f"![regret on {t}](figures/regret_{t}.svg)")
        out.append("")
print("\n".join(out))
