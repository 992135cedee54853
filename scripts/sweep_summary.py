#!/usr/bin/env python3
"""The time-of-day sweep of `nbf eval` (maps named by `nbf sky`, sky-e<E>-a<A>-t<T>.hdr):
per sun elevation, each method's mean 8-bit RMSE over the azimuths, as a Markdown table
on stdout and a plot (RMSE against elevation, one line per method).

    python3 scripts/sweep_summary.py docs/results/sweep/results.json docs/results/sweep/elevation.png

Needs matplotlib for the plot; the table is printed without it.
"""
import json
import re
import sys
from collections import defaultdict


def main(results, plot):
    rows = json.load(open(results))
    rmse = defaultdict(lambda: defaultdict(list))
    order = []
    for row in rows:
        m = re.match(r"sky-e([0-9.]+)-a([0-9.-]+)-t([0-9.]+)$", row["env"])
        if not m:
            continue
        if row["method"] not in order:
            order.append(row["method"])
        rmse[row["method"]][float(m.group(1))].append(row["rmse"])
    elevations = sorted({e for per in rmse.values() for e in per})
    mean = {k: {e: sum(v[e]) / len(v[e]) for e in elevations} for k, v in rmse.items()}
    print("| method | " + " | ".join(f"{e:g} deg" for e in elevations) + " | mean |")
    print("|---|" + "---|" * (len(elevations) + 1))
    for k in order:
        values = [mean[k][e] for e in elevations]
        print(f"| {k} | " + " | ".join(f"{v:.2f}" for v in values) + f" | {sum(values) / len(values):.2f} |")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is missing: no plot", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
    for k in order:
        ax.plot(elevations, [mean[k][e] for e in elevations], marker="o", label=k)
    ax.set_xlabel("sun elevation (degrees)")
    ax.set_ylabel("8-bit RMSE, mean over 4 azimuths")
    ax.set_xscale("log")
    ax.minorticks_off()
    ax.set_xticks(elevations)
    ax.set_xticklabels([f"{e:g}" for e in elevations])
    ax.set_title("The unseen dragon under a moving sun (nbf sky, turbidity 3)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(plot)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
