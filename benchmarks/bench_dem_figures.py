"""Figures for docs/dem.md: validation against analytic results, and example sedimentations.

    .venv/bin/python benchmarks/bench_dem_figures.py      # writes docs/figures/dem_validation.png,
                                                            # docs/figures/dem_example.png
Prints the measured deviations as a markdown table.
"""
from __future__ import annotations

import math
import os
import sys

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory  # noqa: E402
from rvlp_hpc.dem.plot import draw_state  # noqa: E402
from rvlp_hpc.dem.starts import deposition_starts  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "dem"))
from test_analytic import clipped_oscillator  # noqa: E402

FIG = os.path.join(os.path.dirname(__file__), "..", "docs", "figures")


def validation():
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    # (a) restitution against gamma_n: simulation at two dt vs the clipped and textbook formulas
    gs = np.linspace(5, 600, 14)
    print("| gamma_n | e analytic (clipped) | e sim dt=1e-4 | e sim dt=1e-6 | textbook exp(-eta pi/omega) |")
    print("|---|---|---|---|---|")
    for dt, mk in ((1e-4, "s"), (1e-6, "o")):
        es = []
        for g in gs:
            m = ContactModel(mu=0.0, gamma_n=g)
            steps = int(0.012 / dt)
            _, rec = trajectory(np.array([[1.0, 20.0], [2.0, 20.0]]), m, steps, width=10.0,
                                params=SettleParams(dt=dt), velocities=np.array([[0.5, 0], [-0.5, 0]]))
            es.append(rec[-1, 1, 2] - rec[-1, 0, 2])
        ax[0].plot(gs, es, mk, mfc="none", label=f"rvlp-hpc, dt = {dt:g} tau")
        if dt == 1e-6:
            e_fine = es
        else:
            e_coarse = es
    ea = [clipped_oscillator(4e5, g, 1.0)[1] for g in gs]
    et = [math.exp(-g / 2 * math.pi / math.sqrt(4e5 - g * g / 4)) for g in gs]
    for g, a, c, f, t in zip(gs, ea, e_coarse, e_fine, et):
        print(f"| {g:.0f} | {a:.6f} | {c:.6f} | {f:.6f} | {t:.6f} |")
    ax[0].plot(gs, ea, "-", color="k", label="analytic, force clipped at 0")
    ax[0].plot(gs, et, "--", color="0.5", label="textbook exp(-eta pi / omega)")
    ax[0].set_xlabel("gamma_n (sqrt(g/D))")
    ax[0].set_ylabel("restitution coefficient (disk-disk)")
    ax[0].legend(fontsize=7)
    ax[0].set_title("binary collision, kn = 2e5 mg/D", fontsize=9)
    # (b) floor impact: overlap vs time
    dt = 1e-6
    _, rec = trajectory(np.array([[2.0, 0.5]]), ContactModel(mu=0.0), 12000, width=4.0,
                        params=SettleParams(dt=dt), velocities=np.array([[0.0, -1.0]]))
    t = dt * np.arange(1, 12001)
    ax[1].plot(t * 1e3, (0.5 - rec[:, 0, 1]) * 1e3, label="rvlp-hpc, dt = 1e-6 tau")
    tc, vout = clipped_oscillator(2e5, 50.0, 1.0, g=1.0)
    ax[1].axvline(tc * 1e3, color="k", linestyle="--", label=f"analytic contact end {tc * 1e3:.3f}e-3 tau")
    ax[1].axhline(0, color="0.6", linewidth=0.6)
    ax[1].set_xlabel("t (1e-3 tau)")
    ax[1].set_ylabel("overlap with the floor (1e-3 D)")
    ax[1].legend(fontsize=7)
    ax[1].set_title(f"floor impact at 1 sqrt(gD): exit speed {vout:.4f} (analytic)", fontsize=9)
    # (c) sliding then rolling disk
    mu, v0, dt = 0.3, 1.0, 1e-5
    steps = 250000
    _, rec = trajectory(np.array([[1.0, 0.5 - 1 / 2e5]]), ContactModel(mu=mu), steps, every=100,
                        width=50.0, params=SettleParams(dt=dt), velocities=np.array([[v0, 0.0]]))
    t = dt * 100 * np.arange(1, rec.shape[0] + 1)
    ts = v0 / (3 * mu)
    ax[2].plot(t, rec[:, 0, 2], label="v_x (rvlp-hpc)")
    ax[2].plot(t, -0.5 * rec[:, 0, 4], label="-omega D/2 (rvlp-hpc)")
    ax[2].plot(t, np.where(t < ts, v0 - mu * t, 2 * v0 / 3), "k--", linewidth=0.8, label="analytic")
    ax[2].plot(t, np.where(t < ts, 2 * mu * t, 2 * v0 / 3), "k--", linewidth=0.8)
    ax[2].axvline(ts, color="0.6", linewidth=0.6)
    ax[2].set_xlabel("t (tau)")
    ax[2].set_ylabel("sqrt(gD)")
    ax[2].set_title(f"disk launched along the floor, mu = {mu}: rolls at t = v0/(3 mu g)", fontsize=9)
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(FIG, "dem_validation.png"), dpi=120)


def example():
    start = deposition_starts(6, 20, seed=2024)[5]
    fig, ax = plt.subplots(1, 3, figsize=(12, 5.2))
    for a, mu in zip(ax, (0.05, 0.5, 2.0)):
        m = ContactModel(mu=mu)
        r = settle(start, m)
        draw_state(a, r.positions, r.contacts, 4.0, start=start,
                   title=f"mu = {mu}: {r.status}, phi_f = {r.phi:.3f}, mu_min = {r.mu_min:.2f}\n"
                         f"z = {r.coordination:.2f}, {r.steps} steps, sliding {r.sliding_fraction:.2f}")
    fig.suptitle("One deposition start (dashed) sedimented at three friction coefficients; "
                 "line width ~ |F_n|", fontsize=10)
    fig.tight_layout()
    fig.savefig(os.path.join(FIG, "dem_example.png"), dpi=120)


if __name__ == "__main__":
    os.makedirs(FIG, exist_ok=True)
    validation()
    example()
