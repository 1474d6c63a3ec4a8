#!/usr/bin/env python3
"""Prints docs/benchmarks.md's training-throughput table from the JSON lines that
benches/peers/train_throughput.sh wrote: for each shape and thread count, the samples/s of each
side (median over the repeats) and the ratio nestdex / PyTorch, both malloc settings, as the
median over the repeats of the ratio within one repeat (a repeat's three runs are back to back)
with its range."""
import json
import statistics
import sys
from collections import defaultdict


def main(path: str) -> None:
    runs = defaultdict(lambda: defaultdict(list))
    for line in open(path):
        r = json.loads(line)
        key = (r["model"], int(r["horizon"]), int(r["threads"]))
        side = r.get("malloc", "nestdex") if "peer" in r else "nestdex"
        runs[key][side].append(r["samples_per_s"])
    print("| shape | threads | PyTorch (default / kept) samples/s | nestdex samples/s "
          "| ratio vs default, median (range) | ratio vs kept, median (range) |")
    print("|---|---:|---:|---:|---:|---:|")
    for (model, horizon, threads), sides in runs.items():
        ours = sides["nestdex"]
        cells = []
        for peer in ("default", "kept"):
            ratios = [a / b for a, b in zip(ours, sides[peer])]
            cells.append(f"{statistics.median(ratios):.2f} ({min(ratios):.2f}–{max(ratios):.2f})")
        name = f"tiny outer, H = {horizon}, batch 16" if model == "outer" else \
            f"small inner, h = H = {horizon}, batch 64"
        print(f"| {name} | {threads} | {statistics.median(sides['default']):.0f} / "
              f"{statistics.median(sides['kept']):.0f} | {statistics.median(ours):.0f} | "
              f"{cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main(sys.argv[1])
