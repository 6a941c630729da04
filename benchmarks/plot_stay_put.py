"""phi and mu_min of stay-put packs against N and against the bridge fraction (issue 14's figure),
from the pack files (statics: their /certificate) and the bench_stay_put logs (the DEM verdict):

    bench_stay_put.py ... --out PACK.h5 > LOG.txt          # grows, relaxes, prints the verdict row
    rvlp grow --certify PACK.h5 --mu MU --no-dem --no-plot  # statics -> /certificate/mu_<MU>
    .venv/bin/python benchmarks/plot_stay_put.py OUT.png PACK.h5=LOG.txt ...

Every (pack, log row) is one point: phi in the pack's band (filled: certified = admissible at mu
and stays put; cross: not), mu_min of the statics on the right axis.  Colours: the relaxation's mu.
Also prints the table behind the figure.

Points recorded as a table of `bench_certify.py --series` (columns N grown, N kept, W, p_bridge,
bridge fraction, φ, admissible, μ_min, DEM, Δφ, mean displacement, certified; e.g. the one in
docs/growth.md) are added with `--table FILE.md MU` (the first such table in FILE; MU: its μ):

    .venv/bin/python benchmarks/plot_stay_put.py OUT.png PACK.h5=LOG.txt ... --table docs/growth.md 10

    .venv/bin/python benchmarks/plot_stay_put.py --forces PACK.h5 MU OUT.png [MAX_HEIGHT]

draws the force network of the pack's stored DEM relaxation at MU (/relaxed/mu_<MU>, e.g. from
bench_stay_put --pack/--out): the relaxed disks and the DEM's contact forces, line width ∝ F_n.
"""
from __future__ import annotations

import math
import sys

import numpy as np


def _log_rows(path):
    """The verdict rows of a bench_stay_put log: (mu, label, dphi, mean displacement, status, stays put)."""
    rows = []
    for line in open(path, encoding="utf-8"):
        f = [x.strip() for x in line.strip().strip("|").split("|")]
        if line.startswith("| ") and len(f) == 17 and f[6].startswith("preloaded") and "kick" not in f[6]:
            rows.append(dict(mu=float(f[0]), dphi=float(f[9]), disp=float(f[10]), dem=f[13].split()[0],
                             stays_put=f[15] == "yes"))
    return rows


def read(pairs):
    import h5py
    rows = []
    for pair in pairs:
        path, log = pair.split("=", 1)
        with h5py.File(path, "r") as f:
            g = f["grown"].attrs
            for d in _log_rows(log):
                name = f"mu_{d['mu']!r}"
                c = f["certificate"][name].attrs if "certificate" in f and name in f["certificate"] else None
                adm = bool(c["admissible"]) if c is not None else False
                rows.append(dict(d, path=path, n=int(g["n"]), width=float(g["width"]), phi=float(g["phi_band"]),
                                 bridges=float(g["bridge_fraction"]),
                                 mu_g=float(f.attrs.get("param_admissible_mu", math.nan)),
                                 mu_min=float(c["mu_min"]) if c is not None else math.nan, admissible=adm,
                                 certified=adm and d["stays_put"]))
    return rows


def read_series_table(path, mu):
    """The rows of the first bench_certify --series table in a markdown file (φ a number)."""
    rows, inside = [], False
    for line in open(path, encoding="utf-8"):
        f = [x.strip().strip("*").replace("−", "-") for x in line.strip().strip("|").split("|")]
        if line.startswith("| N grown | N kept"):
            inside = True
            continue
        if inside and not line.startswith("|"):
            break
        if not inside or len(f) != 12 or set(f[0]) <= set("-"):
            continue
        try:
            phi = float(f[5])
        except ValueError:      # "– (no band left)"
            continue
        adm = f[6].lower() in ("yes", "true")
        mu_min = float(f[7]) if f[7] not in ("–", "") else math.nan
        rows.append(dict(mu=float(mu), n=int(f[1]), width=float(f[2]), phi=phi, bridges=float(f[4]),
                         mu_g=0.5 * float(mu), mu_min=mu_min, admissible=adm, dem=f[8].split()[0],  # grown at mu/2
                         dphi=float(f[9]), disp=float(f[10]), stays_put=f[11] == "yes", certified=f[11] == "yes",
                         path=path))
    if not rows:
        raise SystemExit(f"plot_stay_put: no bench_certify --series table in {path}")
    return rows


def relaxed_forces(path, mu, png, max_height=None):
    """The DEM force network of /relaxed/mu_<mu> (growth.plot.plot_force_network)."""
    from rvlp_hpc.growth.certify import ContactNetwork
    from rvlp_hpc.growth.plot import plot_force_network
    from rvlp_hpc.growth.store import read_pack, read_relaxed
    pk, grown = read_pack(path)
    r = read_relaxed(path, mu)
    pos, i, j = r["positions"], r["contacts_i"].astype(np.int64), r["contacts_j"].astype(np.int64)
    lo, hi = np.maximum(i, j), np.where(j >= 0, np.minimum(i, j), -1)    # the plot's convention: j below i
    d = np.tile([0.0, 1.0], (i.size, 1))
    disk = hi >= 0
    dd = pos[lo[disk]] - pos[hi[disk]]
    dd[:, 0] -= pk.width * np.round(dd[:, 0] / pk.width)
    d[disk] = dd / np.hypot(dd[:, 0], dd[:, 1])[:, None]
    net = ContactNetwork(n=len(pos), width=pk.width, positions=pos, i=lo, j=hi, normal=d, gap=np.zeros(i.size))
    fn = r["contacts_fn"]
    plot_force_network(png, net, fn, pk.kind,
                       f"N = {pk.n}, W = {pk.width:g}, φ = {float(grown['phi_band']):.4f}, grown at μ_g = {pk.params.admissible_mu:g}, relaxed at μ = {mu:g}\n"
                       f"({r['status']}, Δφ = {r['delta_phi']:+.5f}, mean displacement {r['mean_displacement']:.2g} D): "
                       f"DEM contact forces, line width ∝ F_n (max {fn.max():.0f} mg)", max_height=max_height)
    print(f"wrote {png}: {i.size} contacts, F_n max {fn.max():.3g} mg, median {np.median(fn):.3g} mg")


def main():
    if sys.argv[1:2] == ["--forces"]:
        a = sys.argv[2:]
        relaxed_forces(a[0], float(a[1]), a[2], float(a[3]) if len(a) > 3 else None)
        return
    png, paths, tables = sys.argv[1], sys.argv[2:], []
    while "--table" in paths:
        k = paths.index("--table")
        tables.append((paths[k + 1], float(paths[k + 2])))
        del paths[k:k + 3]
    rows = read(paths) + [r for t in tables for r in read_series_table(*t)]
    print("| N | W | μ | grown at | bridge fraction | φ | μ_min | admissible | DEM | Δφ | mean disp. (D) | certified |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["mu"], r["n"], r["bridges"])):
        print(f"| {r['n']} | {r['width']:g} | {r['mu']:g} | {r['mu_g']:g} | {r['bridges']:.3f} | {r['phi']:.4f} | "
              f"{r['mu_min']:.3g} | {r['admissible']} | {r['dem']} | {r['dphi']:+.5f} | {r['disp']:.2g} | "
              f"{'yes' if r['certified'] else 'no'} |")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    mus = sorted({r["mu"] for r in rows})
    colours = dict(zip(mus, plt.cm.viridis(np.linspace(0.1, 0.8, max(1, len(mus))))))
    for ax, key, label, log in ((axes[0], "n", "N (disks)", True), (axes[1], "bridges", "bridge fraction", False)):
        twin = ax.twinx()
        for r in rows:
            col = colours[r["mu"]]
            ax.plot(r[key], r["phi"], "o" if r["certified"] else "x", color=col, ms=8,
                    mfc=col if r["certified"] else "none")
            if math.isfinite(r["mu_min"]):
                twin.plot(r[key], r["mu_min"], "s", color=col, ms=5, mfc="none")
        ax.set_xlabel(label)
        ax.set_ylabel("φ in the band (o certified, x not)")
        twin.set_ylabel("μ_min of the statics (open squares)")
        twin.set_ylim(0, max([1.0] + [r["mu_min"] * 1.15 for r in rows if math.isfinite(r["mu_min"])]))
        if log:
            ax.set_xscale("log")
        ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], color=colours[m], marker="o", ls="", label=f"relaxed at μ = {m:g}") for m in mus]
    axes[0].legend(handles=handles, fontsize=8, loc="best")
    fig.suptitle("stay-put packs (grown and pruned at μ_g, preloaded DEM relaxation at μ): φ and μ_min; "
                 "certified = admissible at μ and stays put (settled, |Δφ| ≤ 0.005, mean displacement ≤ 0.02 D)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
