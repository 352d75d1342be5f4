#!/usr/bin/env python3
"""Classifies the x86-64 instructions of one native kernel (objdump's Intel-syntax listing on stdin) and prints
one CSV row: LOWERING, then the counts of `COLUMNS`.

Usage: objdump -D -b binary -mi386:x86-64 -M intel KERNEL.bin | python3 paper/native/breakdown.py LOWERING

A frame load or store reads or writes memory at rsp or rbp: a spill or reload of a register, or an access to a
stack-slot array (array locals live there), which the listing cannot tell apart.
"""

import re
import sys

# scalar_fp and packed_fp: float arithmetic (add, sub, mul, div, min, max, sqrt, fused multiply-add, round;
# packed compares too) on one lane (ss) or four (ps).
COLUMNS = ["instructions", "frame_loads", "frame_stores", "cmov", "compares", "branches", "scalar_fp",
           "packed_fp"]


def classify(lines):
    counts = dict.fromkeys(COLUMNS, 0)
    for line in lines:
        parts = line.rstrip("\n").split("\t")
        if len(parts) < 3 or not parts[2].strip():
            continue
        text = parts[2].strip()
        op, _, operands = text.partition(" ")
        if op in ("(bad)",) or op.startswith("."):
            continue
        counts["instructions"] += 1
        operands = operands.strip()
        args = [a.strip() for a in re.split(r",(?![^\[]*\])", operands)] if operands else []
        frame = [i for i, a in enumerate(args) if re.search(r"\[(rsp|rbp)", a)]
        if frame and op != "lea":
            if frame[0] == 0 and len(args) > 1:
                counts["frame_stores"] += 1
            else:
                counts["frame_loads"] += 1
        if op.startswith("cmov"):
            counts["cmov"] += 1
        if op in ("cmp", "test") or re.match(r"v?u?comis[sd]$|v?cmp\w*[sp][sd]$", op):
            counts["compares"] += 1
        if op.startswith("j"):
            counts["branches"] += 1
        if re.match(r"v?(add|sub|mul|div|min|max|sqrt|fmadd\w*|round)ss$", op):
            counts["scalar_fp"] += 1
        if re.match(r"v?(add|sub|mul|div|min|max|sqrt|fmadd\w*|round|cmp\w*)ps$", op):
            counts["packed_fp"] += 1
    return counts


def main():
    if len(sys.argv) != 2:
        sys.exit("usage: breakdown.py LOWERING < objdump's listing")
    counts = classify(sys.stdin)
    if counts["instructions"] == 0:
        sys.exit("breakdown.py: no instructions in the listing")
    print(",".join([sys.argv[1]] + [str(counts[c]) for c in COLUMNS]))


if __name__ == "__main__":
    main()
