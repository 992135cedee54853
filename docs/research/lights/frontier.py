"""The rate-distortion frontier of `nbf eval` rows under the held-out lights of
setup.sh: mean 8-bit RMSE of every method per light set, as a Markdown table, and
error against bytes per vertex on a log axis (one panel per set) as a PNG.

python3 docs/research/lights/frontier.py [--png OUT.png] [--title TITLE] RESULTS.json...

Rows of several results files are pooled; a method in more than one (a baseline
rerun beside other blobs) keeps its first file's rows.

Sets, by map name: `held-out maps` (pmndrs_*), `low suns` (sky-e2-*, sky-e5-*),
`skies` (the other clear skies, turbidity up to 8), `haze` (turbidity 10), `rooms`
(interior-*), `nights` (night-*); `all`: every map. Rows of another bake ("the truth
at 32", `nbf eval --bake`) are drawn as levels, not at their bytes.
"""
import argparse
import json
import re
import sys
from collections import defaultdict


def light_set(env):
    if env.startswith("pmndrs_"):
        return "held-out maps"
    if env.startswith("interior-"):
        return "rooms"
    if env.startswith("night-"):
        return "nights"
    m = re.match(r"sky-e([\d.]+)-a[-\d.]+-t([\d.]+)", env)
    if m:
        if float(m.group(2)) >= 10:
            return "haze"
        return "low suns" if float(m.group(1)) <= 5 else "skies"
    return "other"


def family(method):
    """The curve a row belongs to: its method without its size."""
    for pattern, name in [
        (r"^SH order", "SH (f32)"),
        (r"^wavelet PRT", "wavelet PRT"),
        (r"^PCA k = \d+ int8.*\(fit on the scene", "PCA int8 (the object's)"),
        (r"^PCA k = \d+ int8", "PCA int8"),
        (r"^CPCA .*fit on the scene", "CPCA (the object's)"),
        (r"^CPCA .*no budget", None),
        (r"^CPCA", "CPCA within the budget"),
    ]:
        if re.search(pattern, method):
            return name
    return method


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--png")
    parser.add_argument("--title", default="")
    parser.add_argument("results", nargs="+")
    args = parser.parse_args()
    out_png, title = args.png, args.title
    rows, seen = [], set()
    for path in args.results:
        new = json.load(open(path))
        rows += [r for r in new if r["method"] not in seen]
        seen |= {r["method"] for r in new}
    sets = ["held-out maps", "low suns", "skies", "haze", "rooms", "nights", "all"]
    errors = defaultdict(list)
    bytes_of = {}
    for r in rows:
        for s in (light_set(r["env"]), "all"):
            errors[(r["method"], s)].append(r["rmse"])
        bytes_of[r["method"]] = r["bytes_per_vertex"]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    print(f"| method | bytes/vertex | " + " | ".join(f"{s} ({len(errors[(methods[0], s)])})" for s in sets) + " |")
    print("|---|---|" + "---|" * len(sets))
    for m in methods:
        cells = [f"{sum(v) / len(v):.2f}" if (v := errors[(m, s)]) else "" for s in sets]
        print(f"| {m} | {bytes_of[m]:.0f} | " + " | ".join(cells) + " |")
    if not out_png:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(sets), figsize=(3.2 * len(sets), 3.6), sharex=True)
    curves = defaultdict(list)
    for m in methods:
        if (f := family(m)) is not None:
            curves[f].append(m)
    for ax, s in zip(axes, sets):
        for f, ms in curves.items():
            points = sorted((bytes_of[m], sum(errors[(m, s)]) / len(errors[(m, s)])) for m in ms if errors[(m, s)])
            if f.startswith("the truth at"):  # another bake: a level, not a rate
                ax.axhline(points[0][1], linestyle="--", linewidth=1, color="grey" if "32" in f else "black", label=f)
            elif len(points) == 1:  # a blob: one rate
                ax.plot(*zip(*points), marker="*", markersize=9, linestyle="none", label=f)
            elif points:
                ax.plot(*zip(*points), marker="o", markersize=3, label=f)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_title(s, fontsize=9)
        ax.set_xlabel("bytes per vertex")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("8-bit RMSE")
    axes[-1].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)


if __name__ == "__main__":
    main()
