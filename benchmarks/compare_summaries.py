"""Overlay S(phi) = log(states per bin) and the distribution of phi_f from several analyses
(`rvlp-analyze report` summary.json files) at one mu: e.g. two lattice resolutions, or a campaign
before and after an extension.

    python benchmarks/compare_summaries.py runs/deep/analysis/summary.json:K=5 \
        runs/k7/analysis/summary.json:K=7 --mu 1 --out docs/reproduction/k7_vs_k5.png \
        --out-md docs/reproduction/k7_vs_k5_table.md

Reads summary.json only (per-bin design estimate, its 95 % interval, runs per bin, phi_rlp,
phi_rvlp and the loose end); a bin without a coincidence is drawn as its lower limit (triangle).
"""
import argparse
import json
import math
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def load(spec, mu, fail):
    path, _, label = spec.partition(":")
    try:
        s = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        fail(f"{path}: not a readable summary.json ({e.__class__.__name__})")
    key = next((k for k in s.get("omega", {}) if math.isclose(float(k), mu)), None)
    if key is None:
        fail(f"{path}: no mu = {mu:g} (has {', '.join(s.get('omega', {})) or 'none'})")
    o = s["omega"][key]
    i = next(j for j, m in enumerate(s["mu"]) if math.isclose(m, mu))   # per-mu lists
    runs = np.asarray(o["n_runs"], float)
    return dict(label=label or path, campaign=s.get("campaign_id"), phi=np.asarray(o["phi"], float),
                est=np.asarray([np.inf if v is None else v for v in o["design"]], float),
                lo=np.asarray(o["design_lo95"], float),
                hi=np.asarray([np.inf if v is None else v for v in o["design_hi95"]], float),
                runs=runs, settled=float(runs.sum()),
                rlp=s["phi_rlp"][i], rlp_ci=s["phi_rlp_ci"][i],
                rvlp=s["phi_rvlp_measured"][i], rvlp_ci=s["phi_rvlp_measured_ci"][i],
                loose=s["loose_end"].get(key) or {}, n_distinct=s["n_distinct"][i])


def _fmt(v, ci):
    if v is None:
        return "—"
    return f"{v:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("summaries", nargs="+", metavar="SUMMARY.json[:LABEL]")
    ap.add_argument("--mu", type=float, required=True)
    ap.add_argument("--out", required=True, help="PNG")
    ap.add_argument("--out-md", help="markdown table")
    a = ap.parse_args(argv)
    if len(a.summaries) < 2:
        ap.error("give at least two summaries to compare")
    data = [load(s, a.mu, ap.error) for s in a.summaries]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for d, c in zip(data, plt.cm.tab10.colors):
        ok = np.isfinite(d["est"]) & (d["est"] > 0)
        S = np.log(d["est"][ok])
        lo = S - np.log(np.maximum(d["lo"][ok], 1.0))
        hi = np.log(d["hi"][ok]) - S
        ax.errorbar(d["phi"][ok], S, yerr=[lo, hi], fmt="o-", ms=4, color=c, capsize=2,
                    label=f"{d['label']} (max of S {_fmt(d['rlp'], d['rlp_ci'])})")
        lim = ~ok & (d["lo"] > 0)
        ax.plot(d["phi"][lim], np.log(d["lo"][lim]), "^", mfc="none", color=c)
        ax2.step(d["phi"], d["runs"] / d["settled"], where="mid", color=c, label=d["label"])
    ax.set_xlabel(r"$\phi_f$"); ax.set_ylabel(r"$S = \ln \Omega_\mu$ per bin (95 %)")
    ax.set_title(f"entropy per bin, mu = {a.mu:g} (triangles: lower limits)")
    ax.legend(fontsize=8); ax.grid(alpha=0.3)
    ax2.set_yscale("log"); ax2.set_xlabel(r"$\phi_f$"); ax2.set_ylabel("fraction of settled runs")
    ax2.set_title("distribution of the minima reached"); ax2.legend(fontsize=8); ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(a.out, dpi=110)
    print(f"wrote {a.out}")
    if a.out_md:
        rows = ["| analysis | campaign | settled runs | distinct states | max of S [95 %] | zero of S (φ_rvlp) | loosest minimum | S at the loose end |",
                "|---|---|---|---|---|---|---|---|"]
        for d in data:
            le = d["loose"]
            rows.append(f"| {d['label']} | `{d['campaign']}` | {d['settled']:.0f} | {d['n_distinct']} | "
                        f"{_fmt(d['rlp'], d['rlp_ci'])} | {_fmt(d['rvlp'], d['rvlp_ci'])} "
                        f"({le.get('status', '—')}) | {le.get('loosest_minimum', float('nan')):.3f} | "
                        f"{le.get('loose_end_bounds') or '—'} |")
        Path(a.out_md).write_text("\n".join(rows) + "\n")
        print(f"wrote {a.out_md}")


if __name__ == "__main__":
    main()
