"""Figures of the lattice model (matplotlib, Agg): Ω_L(φ), total count vs N, one configuration."""
from __future__ import annotations

import math

import numpy as np

from rvlp_hpc.lattice.counting import Histogram
from rvlp_hpc.lattice.model import LatticeModel


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_omega(hist: Histogram, path) -> None:
    """Ω_L(φ) on a log scale (the lattice curve of Fig. 1a)."""
    plt = _plt()
    m = hist.model
    fig, ax = plt.subplots(figsize=(6, 4.2))
    counts = np.array([float(c) for c in hist.count])
    ax.semilogy(hist.phi, counts, "o-", ms=2.5, lw=0.8, color="C0")
    ax.set_xlabel(r"$\phi$ (lattice, $h = 2\langle y\rangle$)")
    ax.set_ylabel(r"$\Omega_L(\phi)$")
    ax.set_title(f"Lattice model: N={m.n}, K={m.resolution}, τ={m.tau}, "
                 f"width={m.width}D — total {hist.total:.4g}".replace("τ", r"$\tau$"))
    ax.grid(True, which="major", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_totals(models: list[LatticeModel], totals: list[int], path) -> None:
    """Total number of stable configurations against N on a log scale (supplement's Fig. "number")."""
    plt = _plt()
    ns = np.array([m.n for m in models])
    tot = np.array([float(t) for t in totals])
    fig, ax = plt.subplots(figsize=(6, 4.2))
    ax.semilogy(ns, tot, "s-", ms=4, color="C3")
    if len(ns) >= 4:   # exponential growth: fit log Ω = a + b N on the upper half
        sel = ns >= ns[len(ns) // 2]
        b, a = np.polyfit(ns[sel], np.log(tot[sel]), 1)
        ax.semilogy(ns, np.exp(a + b * ns), "--", color="gray", lw=0.8,
                    label=rf"fit $\propto e^{{{b:.3f}N}}$ (×{math.exp(b):.2f} per disk)")
        ax.legend()
    m = models[0]
    if m.resolution == 5 and m.width == 4 and len(ns) >= 20:
        i20 = int(np.nonzero(ns == 20)[0][0])
        ax.semilogy([20], [tot[i20]], "o", mfc="none", mec="k", ms=9,
                    label=f"N=20: {int(totals[i20]):,} (paper: slightly more than $10^9$)")
        ax.legend(fontsize=8)
    ax.set_xlabel("N (disks)")
    ax.set_ylabel("number of lattice-stable configurations")
    ax.set_title(f"K={m.resolution}, " + r"$\tau$" + f"={m.tau}, width={m.width}D")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def show_configuration(model: LatticeModel, sites, path, disk: int | None = None,
                       title: str = "") -> None:
    """Draw the disks of one configuration, and for one disk its excluded, L and R sites."""
    plt = _plt()
    from matplotlib.patches import Circle
    k, w = model.resolution, model.columns
    sites = np.asarray(sites)
    pos = model.positions(sites)
    top = float(pos[:, 1].max()) + (1.6 if disk is not None else 0.7)   # room for the legend
    fig, ax = plt.subplots(figsize=(5.2, max(3.0, 5.2 * top / model.width)))
    for x, y in pos:
        for shift in (-model.width, 0, model.width):   # periodic images at the seams
            ax.add_patch(Circle((x + shift, y), 0.5, fc="#cfd8e6", ec="#20406a", lw=1.0))
    if disk is not None:
        i0, j0 = (int(v) for v in sites[disk])
        x0, y0 = pos[disk]
        ax.add_patch(Circle((x0, y0), 0.5, fc="#f6c28b", ec="#a0522d", lw=1.5))
        for marks, color, label in (
                ([o for o in model.exclusion_offsets] + [(dx, -dy) for dx, dy in
                                                          model.exclusion_offsets if dy > 0],
                 "k", "excluded"),
                (model.left_offsets, "C2", "L"), (model.right_offsets, "C3", "R")):
            xs = [((i0 + dx) % w) / k for dx, dy in marks if j0 + dy >= 0]
            ys = [0.5 + (j0 + dy) / k for dx, dy in marks if j0 + dy >= 0]
            ax.plot(xs, ys, "x" if label == "excluded" else "o", ms=3 if label == "excluded" else 5,
                    color=color, label=f"{label} sites", alpha=0.8)
        ax.legend(loc="upper center", fontsize=7, ncol=3, handletextpad=0.2, columnspacing=0.8)
    ax.axhline(0, color="k", lw=2)
    ax.set_xlim(0, model.width)
    ax.set_ylim(-0.1, top)
    ax.set_aspect("equal")
    ax.set_xlabel("x / D (periodic)")
    ax.set_ylabel("y / D")
    ax.set_title(title or f"N={model.n}, K={model.resolution}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
