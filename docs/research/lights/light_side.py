"""Per-map ratios of the light-side rows of one `nbf eval` (README.md, "A light side
for any light"): each budgeted blob against its own dense light side, fine-tuned
against pretrained, and each blob against the 64-byte baselines on the maps where
the baseline's error is at least 1.0. Prints the worst ratio, its map, and how many
maps are over 1.05 and over 1.00.

python3 docs/research/lights/light_side.py RESULTS.json
"""
import json
import sys
from collections import defaultdict

PRE, FT, FT4 = "nbf coded, pretrained", "nbf coded, fine-tuned", "nbf coded, fine-tuned, 4 MiB"
PRE_SUPPORT = "nbf coded, pretrained, support"
PRE_DENSE, FT_DENSE = "nbf coded, pretrained, dense light", "nbf coded, fine-tuned, dense light"


def main(path):
    rmse = defaultdict(dict)
    for row in json.load(open(path)):
        rmse[row["method"]][row["env"]] = row["rmse"]
    envs = sorted(rmse[PRE])

    def compare(a, b, floor=0.0):
        ratios = [(rmse[a][e] / rmse[b][e], e) for e in envs if rmse[b][e] >= floor]
        worst, where = max(ratios)
        over = lambda limit: sum(1 for r, _ in ratios if r > limit)
        return f"worst {worst:.2f} ({where}), {over(1.05)} of {len(ratios)} over 1.05, {over(1.0)} over 1.00"

    for method, by_env in rmse.items():
        print(f"{method:<70} mean {sum(by_env.values()) / len(envs):.2f}")
    for a, b in [(PRE, PRE_DENSE), (PRE_SUPPORT, PRE_DENSE), (FT, FT_DENSE), (FT4, FT_DENSE), (FT, PRE), (FT4, PRE)]:
        print(f"{a} / {b}: {compare(a, b)}")
    baselines = [m for m in rmse if m.startswith("PCA k = 64 int8") or m.startswith("CPCA")]
    for b in baselines:
        for a in (PRE, FT, FT4):
            print(f"{a} / {b} (its error at least 1.0): {compare(a, b, 1.0)}")


if __name__ == "__main__":
    main(sys.argv[1])
