"""How the phi_rlp interval shrinks with the runs per mu, across campaigns and their extensions (issue 13):
the width of the statistical 95 % interval of phi_rlp against the settled runs per mu, one line per mu,
from `rvlp-analyze report` summary.json files (e.g. the paper campaign, the deep scan, its extensions)
and, optionally, the equal-allocation prefixes of `depth_intervals.py --out-json`.

    python benchmarks/widths_vs_depth.py docs/reproduction/summary.json:paper \
        docs/reproduction/deep/summary.json:deep docs/reproduction/deep_final/summary.json:extended \
        [--depth-json DEPTH.json] --out docs/reproduction/widths_vs_depth.png [--out-md TABLE.md]

Reads only the files given (no store, no simulation). Bad input: one line from argparse, exit 2.
"""
import argparse
import json
import math
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def read_json(path, fail):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        fail(f"{path}: not a readable JSON file ({e.__class__.__name__})")


def summary_points(spec, fail):
    """(label, [(mu, settled runs, width or None)]) of one summary.json[:LABEL]."""
    path, _, label = spec.partition(":")
    s = read_json(path, fail)
    try:
        rows = [(float(m), int(n), None if ci is None or None in ci else float(ci[1] - ci[0]))
                for m, n, ci in zip(s["mu"], s["n_settled"], s["phi_rlp_ci"])]
    except (KeyError, TypeError, ValueError):
        fail(f"{path}: not an rvlp-analyze summary.json (needs mu, n_settled, phi_rlp_ci)")
    return label or path, rows


def depth_points(path, fail):
    doc = read_json(path, fail)
    try:
        return [(float(r["mu"]), int(r["settled"]), r["phi_rlp_width"]) for r in doc["rows"]]
    except (KeyError, TypeError, ValueError):
        fail(f"{path}: not a depth_intervals.py --out-json file (needs mu, settled, phi_rlp_width)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("summaries", nargs="+", metavar="SUMMARY.json[:LABEL]")
    ap.add_argument("--depth-json", help="rows of benchmarks/depth_intervals.py --out-json (prefixes)")
    ap.add_argument("--target", type=float, default=0.01, help="width drawn as a line (issue 13: 0.01)")
    ap.add_argument("--out", required=True, help="PNG")
    ap.add_argument("--out-md", help="markdown table")
    a = ap.parse_args(argv)
    sets = [summary_points(s, ap.error) for s in a.summaries]
    prefix = depth_points(a.depth_json, ap.error) if a.depth_json else []
    mus = sorted({m for _, rows in sets for m, _, _ in rows} | {m for m, _, _ in prefix})
    colors = dict(zip(mus, plt.cm.viridis(np.linspace(0, 0.9, len(mus)))))
    markers = "osD^v<>p*"
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for mu in mus:
        pts = sorted((n, w) for m, n, w in prefix if math.isclose(m, mu) and w is not None)
        if pts:
            ax.plot(*zip(*pts), ":", color=colors[mu], lw=1, marker=".", ms=5)
        ext = sorted({(n, w) for _, rows in sets for m, n, w in rows if math.isclose(m, mu) and w is not None})
        if ext:
            ax.plot(*zip(*ext), "-", color=colors[mu], lw=1.5, label=f"μ = {mu:g}")
    for (label, rows), mk in zip(sets, markers):
        for m, n, w in rows:
            if w is not None:
                ax.plot(n, w, mk, color=colors[m], ms=7, mfc="none" if mk != "o" else colors[m])
        ax.plot([], [], mk, color="0.3", mfc="none" if mk != "o" else "0.3", label=label)
    ax.axhline(a.target, color="0.4", ls="--", lw=1, label=f"{a.target:g} (issue 13)")
    ax.set_xscale("log"); ax.set_yscale("log")
    ax.set_xlabel("settled runs per μ"); ax.set_ylabel(r"width of the 95 % interval of $\phi_{rlp}$")
    ax.set_title("φ_rlp interval against depth" + (" (dotted: equal-allocation prefixes)" if prefix else ""),
                 fontsize=10)
    ax.grid(alpha=0.3, which="both"); ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")
    if a.out_md:
        lines = ["| analysis | μ | settled runs | φ_rlp 95 % width |", "|---|---|---|---|"]
        lines += [f"| {label} | {m:g} | {n:,} | {'—' if w is None else f'{w:.4f}'} |"
                  for label, rows in sets for m, n, w in rows]
        Path(a.out_md).write_text("\n".join(lines) + "\n")
        print(f"wrote {a.out_md}")


if __name__ == "__main__":
    main()
