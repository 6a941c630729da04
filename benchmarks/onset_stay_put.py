"""Where and when a preloaded pack starts to move (issue 14): one DEM trajectory at MU from the
pack's compatible force network admissible at its admissible_mu, frames every 0.05 tau; the
displacement of every disk from the START (the preloaded positions, so the elastic sag is not
counted), by time, height and x; the first disks past 1e-5 ... 1e-2 D; PNG: displacement maps.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/onset_stay_put.py PACK.h5 MU TMAX OUT.npz [PNG]
    .venv/bin/python benchmarks/onset_stay_put.py --npz OUT.npz [PNG]      # statistics/figure again
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np


def run(path, mu, tmax, out):
    from rvlp_hpc.dem import ContactModel, SettleParams
    from rvlp_hpc.dem.sediment import trajectory
    from rvlp_hpc.growth.relax import DEFAULT_GAMMA_T, preloaded
    from rvlp_hpc.growth.store import read_pack
    pk = read_pack(path)[0]
    model = ContactModel(mu=mu, gamma_t=DEFAULT_GAMMA_T)
    c0 = time.process_time()
    start, springs, slack = preloaded(pk.positions, pk.width, model, pk.params.admissible_mu)
    print(f"{path}: N {pk.n}, W {pk.width:g}; preloaded at mu {pk.params.admissible_mu:g}: {slack:.3g} mg unbalanced; "
          f"{time.process_time() - c0:.0f} s CPU; load {os.getloadavg()[0]:.1f}", flush=True)
    dt = SettleParams().dt
    every = int(round(0.05 / dt))
    steps = int(round(tmax / dt)) // every * every
    c0 = time.process_time()
    status, rec = trajectory(start, model, steps, every=every, width=pk.width, springs=springs)
    print(f"trajectory at mu {mu:g}, {steps} steps ({status}): {time.process_time() - c0:.0f} s CPU; "
          f"load {os.getloadavg()[0]:.1f}", flush=True)
    np.savez_compressed(out, start=start, kind=pk.kind, width=pk.width, t=(np.arange(rec.shape[0]) + 1) * every * dt,
                        x=rec[:, :, 0], y=rec[:, :, 1], th=rec[:, :, 5])


def report(npz, png=None):
    z = np.load(npz)
    w, s, t, kind = float(z["width"]), z["start"], z["t"], z["kind"]
    dx = z["x"] - s[None, :, 0]
    dx -= w * np.round(dx / w)
    d = np.hypot(dx, z["y"] - s[None, :, 1])
    print("| t (τ) | max displacement (D) | mean (D) | > 1e-4 D | > 1e-3 D | > 1e-2 D | max rotation (rad) |")
    print("|---|---|---|---|---|---|---|")
    for k in range(1, len(t), 2):
        print(f"| {t[k]:.2f} | {d[k].max():.3g} | {d[k].mean():.3g} | {np.sum(d[k] > 1e-4)} | {np.sum(d[k] > 1e-3)} | "
              f"{np.sum(d[k] > 1e-2)} | {np.abs(z['th'][k]).max():.3g} |")
    for thr in (1e-5, 1e-4, 1e-3, 1e-2):
        hit = np.flatnonzero((d > thr).any(axis=1))
        if hit.size:
            m = np.flatnonzero(d[hit[0]] > thr)
            print(f"first past {thr:g} D at t = {t[hit[0]]:.2f} τ: disks {m[:8].tolist()} at "
                  f"{[(round(float(s[k, 0]), 2), round(float(s[k, 1]), 2)) for k in m[:8]]}, kinds {kind[m[:8]].tolist()}")
    if png:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        frames = [int(np.argmin(np.abs(t - q))) for q in (0.5, 1.0, t[-1])]
        fig, axes = plt.subplots(1, len(frames), figsize=(15, 5.4), sharey=True)
        for ax, k in zip(axes, frames):
            sc = ax.scatter(s[:, 0], s[:, 1], c=np.log10(np.maximum(d[k], 1e-9)), s=1.2, cmap="viridis",
                            vmin=-8, vmax=-1, rasterized=True)
            top = int(np.argmax(d[k]))
            ax.plot(*s[top], "o", mfc="none", mec="red", ms=14, mew=1.5)
            ax.set_title(f"t = {t[k]:.2f} τ: max {d[k].max():.2g} D (red), median {np.median(d[k]):.1g} D", fontsize=9)
            ax.set_aspect("equal")
            ax.set_xlabel("x (D)")
        axes[0].set_ylabel("y (D)")
        fig.colorbar(sc, ax=axes, shrink=0.8, label="log10 displacement from the preloaded start (D)")
        fig.suptitle(f"{npz.rsplit('/', 1)[-1]}: where the preloaded pack starts to move", fontsize=10)
        fig.savefig(png, dpi=80, bbox_inches="tight")
        print(f"wrote {png}")


def main():
    a = sys.argv[1:]
    if a[:1] == ["--npz"]:
        report(a[1], a[2] if len(a) > 2 else None)
        return
    run(a[0], float(a[1]), float(a[2]), a[3])
    report(a[3], a[4] if len(a) > 4 else None)


if __name__ == "__main__":
    main()
