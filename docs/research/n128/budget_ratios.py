#!/usr/bin/env python3
"""Issue 35, item 3: nbf's blobs against the baselines held to the same budgets, on
the mean and per map, from `nbf eval`'s results.json (docs/research/n128/budget.sh
writes them with --within-budget: env/test in docs/results/n128/budget/, the sweep
in the shadow view in its sweep_shadow/).

  python3 docs/research/n128/budget_ratios.py docs/results/n128/budget/results.json

For each nbf row and each baseline: the ratio of the mean RMSEs, the worst per-map
ratio over the maps where the baseline's own error is at least 1.0 (the issue's
rule), and the maps where nbf is worse than 1.1x the baseline.
"""
import json
import sys
from collections import defaultdict


def main():
    rows = json.load(open(sys.argv[1]))
    rmse = defaultdict(dict)
    for r in rows:
        rmse[r["method"]][r["env"]] = r["rmse"]
    mean = {m: sum(v.values()) / len(v) for m, v in rmse.items()}
    pairs = [
        ("nbf, pretrained, 30 objects", "PCA k = 64 int8 (fit on 30 training bakes)", 0.7),
        ("nbf, pretrained, 30 objects", "CPCA 3 clusters, k = 63 int8, int8 basis (fit on 30 training bakes)", 0.8),
        ("nbf, fine-tuned on the dragon", "PCA k = 61 int8, int8 basis (fit on the scene itself)", 0.8),
        ("nbf, fine-tuned on the dragon", "CPCA 1 clusters, k = 61 int8, int8 basis (fit on the scene itself)", 0.8),
        ("nbf neural, pretrained, 30 objects", "CPCA 3 clusters, k = 63 int8, int8 basis (fit on 30 training bakes)", 0.8),
        ("nbf neural, fine-tuned on the dragon", "PCA k = 61 int8, int8 basis (fit on the scene itself)", 0.8),
    ]
    print(f"{len(next(iter(rmse.values())))} maps")
    print("| nbf | baseline | mean | baseline mean | ratio (target) | worst map ratio (baseline >= 1.0) | maps over 1.1x |")
    print("|---|---|---|---|---|---|---|")
    for nbf, base, target in pairs:
        if nbf not in rmse or base not in rmse:
            continue
        counted = [e for e in rmse[base] if rmse[base][e] >= 1.0]
        ratios = {e: rmse[nbf][e] / rmse[base][e] for e in counted}
        worst = max(ratios, key=ratios.get) if ratios else None
        over = sum(1 for r in ratios.values() if r > 1.1)
        worst_text = f"{ratios[worst]:.2f} ({worst})" if worst else "none"
        print(
            f"| {nbf} | {base} | {mean[nbf]:.2f} | {mean[base]:.2f} | {mean[nbf] / mean[base]:.2f} ({target}) "
            f"| {worst_text} | {over} of {len(counted)} |"
        )


if __name__ == "__main__":
    main()
