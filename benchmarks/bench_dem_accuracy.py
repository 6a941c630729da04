"""DEM speed against error on many lattice starts: each setting against the accurate reference
(dt = 0.5e-4 tau, strict rest criterion), per mu; the evidence behind the default time step.

    # 1. sediment (resumable: results are cached per setting, mu and chunk in benchmarks/out/accuracy/)
    NUMBA_NUM_THREADS=1 nice -n 5 .venv/bin/python benchmarks/bench_dem_accuracy.py run \\
        --starts-file benchmarks/out/lattice_starts_3000.h5 --count 1000 --mu 0.05 1.0 \\
        --setting reference --setting dt1e-4 --setting dt2e-4
    # 2. compare every setting with the reference (markdown table, docs/benchmarks.md) and the figure
    .venv/bin/python benchmarks/bench_dem_accuracy.py table --count 1000 --mu 0.05 1.0
    .venv/bin/python benchmarks/bench_dem_accuracy.py figure --count 1000 --mu 0.05 1.0

Settings (name -> SettleParams overrides, and the ContactModel's `history`: "project" where a setting
does not name it, the arithmetic of every setting before issue 12's "rotate") are in SETTINGS; each
start is one `settle` call.
Columns: settled fraction, CPU s per sedimentation (this process, time.process_time), mean steps,
paired mean of phi_f - phi_f(ref) +- its standard error, mean |dphi_f|, same final state as the
reference (every disk within D/5, periodic in x), two-sample KS p of the phi_f distributions (phi_f
rounded to 1e-4, and raw: see table() for why the raw test is decided by 1e-7 shifts of an atom).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "accuracy")
STRICT = dict(rest_ke=1e-6, rest_force=2e-3, rest_disp=5e-4, rest_window=2.0)
SETTINGS = {
    "reference": dict(dt=0.5e-4, max_steps=4_000_000, **STRICT),
    "dt1e-4": dict(dt=1e-4, rest_window=1.0),  # the defaults of c7772f0
    "dt2e-4": dict(dt=2e-4, rest_window=1.0),
    "dt3e-4": dict(dt=3e-4, rest_window=1.0),
    "dt4e-4": dict(dt=4e-4, rest_window=1.0),
    "dt3e-4-window0.5": dict(dt=3e-4, rest_window=0.5),   # the defaults of issue 12, session 6
    "rotate": dict(dt=3e-4, rest_window=0.5, history="rotate"),   # + the rotating history (session 8)
    "reference-rotate": dict(dt=0.5e-4, max_steps=4_000_000, history="rotate", **STRICT),
}
CHUNK = 100


def _path(setting, mu, lo):
    return os.path.join(OUT, f"{setting}_mu{mu:g}_{lo:05d}.npz")


def models(setting, mu):
    """(ContactModel, SettleParams) of a setting at mu."""
    from rvlp_hpc.dem import ContactModel, SettleParams
    over = dict(SETTINGS[setting])
    return ContactModel(mu=mu, history=over.pop("history", "project")), SettleParams(**over)


def run(args):
    from rvlp_hpc.dem import settle
    from rvlp_hpc.dem.io import read_starts
    starts = read_starts(args.starts_file)[0][:args.count]
    os.makedirs(OUT, exist_ok=True)
    for setting in args.setting:
        for mu in args.mu:
            model, params = models(setting, mu)
            settle(starts[0], model, params=params)           # compile / load the cache
            for lo in (range(0, len(starts), CHUNK)[::-1] if args.reverse else range(0, len(starts), CHUNK)):
                path = _path(setting, mu, lo)
                if os.path.exists(path):
                    continue
                chunk = starts[lo:lo + CHUNK]
                t = time.process_time()
                res = [settle(s, model, params=params) for s in chunk]
                cpu = time.process_time() - t
                np.savez(path + ".tmp.npz", phi=[r.phi for r in res], steps=[r.steps for r in res],
                         settled=[r.status == "settled" for r in res], positions=[r.positions for r in res],
                         cpu=cpu, load=os.getloadavg()[0])
                os.replace(path + ".tmp.npz", path)
                print(f"{setting} mu={mu:g} starts {lo}..{lo + len(chunk)}: {cpu / len(chunk):.4f} CPU-s/sed, "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)


def load(setting, mu, count):
    parts = [np.load(_path(setting, mu, lo)) for lo in range(0, count, CHUNK)]
    cat = {k: np.concatenate([p[k] for p in parts]) for k in ("phi", "steps", "settled", "positions")}
    cat["cpu"] = sum(float(p["cpu"]) for p in parts)
    cat["load"] = [float(p["load"]) for p in parts]
    return cat


def table(args):
    from scipy import stats
    from rvlp_analysis.dedup import DELTA, same_state
    print("| μ | setting | SettleParams | settled | CPU s / sed | mean steps | mean Δφ_f ± s.e. (paired) | "
          "mean \\|Δφ_f\\| | same state | KS p (φ_f to 1e-4) | KS p (raw φ_f) | load during |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for mu in args.mu:
        ref = load(args.reference, mu, args.count)
        for setting in SETTINGS:
            if not os.path.exists(_path(setting, mu, 0)):
                continue
            try:
                r = load(setting, mu, args.count)
            except FileNotFoundError:
                continue
            ok = ref["settled"] & r["settled"]
            d = r["phi"][ok] - ref["phi"][ok]
            same = np.mean([same_state(a, b, 4.0, DELTA) for a, b in zip(ref["positions"][ok], r["positions"][ok])])
            ks = stats.ks_2samp(ref["phi"][ok], r["phi"][ok]).pvalue
            # phi_f has atoms (half the starts at mu = 0.05 end in the crystal, phi = 0.8797): a shift of
            # 1e-7 of an atom (elastic compression, where in the rest window the run stopped) decides the
            # raw KS test; at the resolution 1e-4 (100x finer than the analysis bins) it does not
            ks4 = stats.ks_2samp(np.round(ref["phi"][ok], 4), np.round(r["phi"][ok], 4)).pvalue
            se = d.std(ddof=1) / np.sqrt(len(d))
            over = {k: v for k, v in SETTINGS[setting].items()}
            print(f"| {mu:g} | {setting} | {', '.join(f'{k}={v}' if isinstance(v, str) else f'{k}={v:g}' for k, v in over.items())} | "
                  f"{r['settled'].mean():.3f} | {r['cpu'] / len(r['phi']):.4f} | {r['steps'].mean():.3g} | "
                  f"{d.mean():+.5f} ± {se:.5f} ({abs(d.mean()) / se if se else 0:.2f} s.e.) | {np.abs(d).mean():.4f} | "
                  f"{same:.2f} | {ks4:.2f} | {ks:.2g} | {min(r['load']):.0f}–{max(r['load']):.0f} |")


def figure(args):
    """docs/figures/dem_dt_error.png: paired bias +- s.e. and CPU per sedimentation against dt, per mu,
    and the phi_f distribution of the chosen step against the reference."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    steps = [k for k in SETTINGS if k.startswith("dt") and "window" not in k]
    dts = [SETTINGS[k]["dt"] for k in steps]
    for mu, col in zip(args.mu, ("C0", "C3")):
        ref = load("reference", mu, args.count)
        bias, se, cost = [], [], []
        for k in steps:
            r = load(k, mu, args.count)
            d = r["phi"] - ref["phi"]
            bias.append(d.mean())
            se.append(d.std(ddof=1) / np.sqrt(len(d)))
            cost.append(r["steps"].mean())
        ax[0].errorbar(np.array(dts) * 1e4 + (0.03 if col == "C3" else -0.03), bias, yerr=se, fmt="o-",
                       color=col, capsize=3, label=f"μ = {mu:g}")
        ax[1].plot(np.array(dts) * 1e4, cost, "o-", color=col, label=f"μ = {mu:g}")
        chosen = load("dt3e-4", mu, args.count)
        for data, ls, lab in ((ref["phi"], "-", "reference (dt 0.5e-4, strict)"), (chosen["phi"], "--", "dt 3e-4, default rest")):
            x = np.sort(data)
            ax[2].step(x, np.arange(1, len(x) + 1) / len(x), ls, color=col, where="post", label=f"μ = {mu:g}: {lab}")
    ax[0].axhline(0, color="k", lw=0.5)
    ax[0].set(xlabel="dt (1e-4 τ)", ylabel="paired mean φ_f − φ_f(ref) ± s.e.",
              title=f"bias against the reference, {args.count} lattice starts")
    ax[1].set(xlabel="dt (1e-4 τ)", ylabel="mean steps per sedimentation", yscale="log", title="cost")
    ax[2].set(xlabel="φ_f", ylabel="cumulative fraction", title="φ_f distribution")
    for a in ax:
        a.legend(fontsize=7)
    fig.tight_layout()
    out = os.path.join(os.path.dirname(os.path.dirname(OUT)), "..", "docs", "figures", "dem_dt_error.png")
    fig.savefig(out, dpi=110)
    print("wrote", os.path.normpath(out))


def history_figure(args):
    """docs/figures/dem_history_phi.png: the phi_f distributions of the two tangential histories
    (defaults and accurate references) per mu, and their paired offsets from both references."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs = (("reference", "-", "reference, project"), ("reference-rotate", "-", "reference, rotate"),
            ("dt3e-4-window0.5", "--", "default, project"), ("rotate", "--", "default, rotate"))
    fig, ax = plt.subplots(1, len(args.mu) + 1, figsize=(5 * (len(args.mu) + 1), 4))
    for k, mu in enumerate(args.mu):
        for (name, ls, lab), col in zip(runs, ("k", "C3", "C0", "C1")):
            x = np.sort(load(name, mu, args.count)["phi"])
            ax[k].step(x, np.arange(1, len(x) + 1) / len(x), ls, color=col, where="post", label=lab, lw=1)
        ax[k].set(xlabel="φ_f", ylabel="cumulative fraction", title=f"μ = {mu:g}, {args.count} lattice starts")
        ax[k].legend(fontsize=7)
        for j, ref in enumerate(("reference", "reference-rotate")):
            r = load(ref, mu, args.count)
            for i, (name, col) in enumerate((("dt3e-4-window0.5", "C0"), ("rotate", "C1"))):
                a = load(name, mu, args.count)
                ok = a["settled"] & r["settled"]
                d = a["phi"][ok] - r["phi"][ok]
                ax[-1].errorbar(k + 0.1 * (2 * j + i) - 0.15, d.mean(), yerr=d.std(ddof=1) / np.sqrt(len(d)),
                                fmt="os"[j], color=col, capsize=3,
                                label=f"{name} − {ref}" if k == 0 else None)
    ax[-1].axhline(0, color="k", lw=0.5)
    ax[-1].set(xticks=range(len(args.mu)), xticklabels=[f"μ = {m:g}" for m in args.mu],
               ylabel="paired mean Δφ_f ± s.e.", title="offsets from the two accurate references")
    ax[-1].legend(fontsize=7)
    fig.tight_layout()
    out = os.path.join(os.path.dirname(os.path.dirname(OUT)), "..", "docs", "figures", "dem_history_phi.png")
    fig.savefig(out, dpi=110)
    print("wrote", os.path.normpath(out))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("action", choices=("run", "table", "figure", "history-figure"))
    ap.add_argument("--starts-file", default=os.path.join(os.path.dirname(OUT), "lattice_starts_3000.h5"))
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--mu", type=float, nargs="+", default=[0.05, 1.0])
    ap.add_argument("--setting", action="append", default=[])
    ap.add_argument("--reference", default="reference", help="table: the setting the others are compared with")
    ap.add_argument("--reverse", action="store_true", help="chunks last to first (a second process)")
    args = ap.parse_args(argv)
    if args.count % CHUNK:
        ap.error(f"--count must be a multiple of {CHUNK}")
    {"run": run, "table": table, "figure": figure, "history-figure": history_figure}[args.action](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
