"""Figures (PNG, matplotlib Agg): Figs. 1a, 1b, 3a (with inset), 3b, 3c, 3d of the paper."""
from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import entropy as ent  # noqa: E402
from . import tapping as tap  # noqa: E402

PHI_RLP_PAPER = 0.772


def _save(fig, path):
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


FIG1A_PER_PANEL = 4     # more mu than this: side-by-side panels of at most 4 (8 mu stay legible)


def fig1a(path, lattice_centers, lattice_counts, estimates, fits):
    """Omega_L(phi') and Omega_mu(phi) for every mu (log scale): the design-aware equal-basin
    estimate (dots, 95 % interval), 95 % lower limits where no state was hit twice (triangles),
    the first term T (thin line, an upper bound), the fitted exp(S) (dashed). Up to 4 mu in one
    panel; more are split over panels sharing the axes (same colour per mu throughout)."""
    n_panels = max(1, -(-len(estimates) // FIG1A_PER_PANEL))
    fig, axes = plt.subplots(1, n_panels, figsize=(7.0 if n_panels == 1 else 6.0 * n_panels, 5.0),
                             sharey=True, squeeze=False)
    axes = axes[0]
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(estimates), 1)))
    per = -(-len(estimates) // n_panels) if estimates else 1
    xs, ys = [], []
    for i, ax in enumerate(axes):
        chunk = slice(i * per, (i + 1) * per)
        x, y = _fig1a_panel(ax, lattice_centers, lattice_counts, estimates[chunk], colors[chunk], fits)
        xs.append(x)
        ys.append(y)
    xs = np.concatenate(xs)
    ymin = min(float(np.min(v)) for v in ys if len(v))
    for ax in axes:
        ax.set_ylim(bottom=max(0.3 * ymin, 0.5))
        ax.set_xlim(xs.min() - 0.02, xs.max() + 0.02)
        ax.set_xlabel(r"$\phi$ (lattice: $\phi'$)")
        ax.legend(fontsize=8, loc="lower left")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel(r"states per bin of width 0.01")
    hits = {e.abundant_hits for e in estimates}
    split = "" if hits == {None} else \
        f", abundance split at A = {'/'.join(str(h) for h in sorted(hits, key=lambda h: h or 0))} hits"
    title = (f"Fig. 1a: dots = distinct minima (design-aware equal-basin{split}, 95%); triangles = 95% lower\n"
             "limit where no state was hit twice; thin lines = first term T (upper bound); dashed = fit")
    if n_panels == 1:
        axes[0].set_title(title, fontsize=8)
    else:
        fig.suptitle(title, fontsize=9)         # two lines: on one the wide figure clipped it
    fig.tight_layout(rect=None if n_panels == 1 else (0, 0, 1, 0.94))
    return _save(fig, path)


def _fig1a_panel(ax, lattice_centers, lattice_counts, estimates, colors, fits):
    """One panel of Fig. 1a; returns (phi of every point drawn, the finite estimates drawn)."""
    good = lattice_counts > 0
    ax.semilogy(lattice_centers[good], lattice_counts[good], "k-", lw=1.5,
                label=r"$\Omega_L(\phi')$ (lattice, exact)")
    ys = [lattice_counts[good]]
    xs = [lattice_centers[good]]
    for c, est in zip(colors, estimates):
        x = est.centers
        fin = np.isfinite(est.design) & (est.design > 0)
        y = est.design[fin]
        lo, hi = est.design_lo95[fin], est.design_hi95[fin]
        ax.errorbar(x[fin], y, yerr=[np.clip(y - lo, 0, 0.999 * y), np.clip(hi - y, 0, None)], fmt="o", ms=3.5,
                    color=c, capsize=2, label=rf"$\Omega_\mu$, $\mu$ = {est.mu:g}")
        inf = ~np.isfinite(est.design) & (est.n_runs > 0)
        if inf.any():
            ax.plot(x[inf], np.maximum(est.occ_lo95[inf], 1.0), "^", color=c, ms=6, mfc="none")
        t = est.first > 0
        ax.semilogy(x[t], est.first[t], "-", color=c, lw=0.7, alpha=0.6)
        f = fits.get(est.mu)
        if f is not None and f.estimator == "design":
            xx = np.linspace(f.model.phi_rvlp, f.model.phi_rcp, 400)[1:-1]
            ax.semilogy(xx, np.exp(f.model.S(xx)), "--", color=c, lw=1)
        ys.append(y)
        xs.append(x[fin | inf])
    return np.concatenate(xs), np.concatenate(ys)


def fig1b(path, mus, phi_peak, peak_ci, phi_fit, paper=PHI_RLP_PAPER, systematic=None):
    """phi_rlp(mu): the maximum of the measured S (local parabola, 95 % bootstrap interval), its
    systematic band phi_rlp + [lo, hi] (light bars; None where not calibrated) and the argmax of
    the fitted power law."""
    fig, ax = plt.subplots(figsize=(6.0, 4.8))
    mus = np.asarray(mus, float)
    phi_peak = np.asarray(phi_peak, float)
    ci = np.asarray(peak_ci, float).reshape(-1, 2)
    yerr = np.abs(np.stack([phi_peak - ci[:, 0], ci[:, 1] - phi_peak]))
    yerr = np.where(np.isfinite(yerr), yerr, 0.0)
    if systematic is not None:
        band = np.array([[np.nan, np.nan] if b is None else b for b in systematic], float).reshape(-1, 2)
        have = np.all(np.isfinite(band), axis=1) & np.isfinite(phi_peak)
        if have.any():
            ax.vlines(mus[have], phi_peak[have] + band[have, 0], phi_peak[have] + band[have, 1], colors="C0",
                      lw=9, alpha=0.18, label=r"systematic band (heterogeneity, $\phi$ convention, analysis choices)")
    ax.errorbar(mus, phi_peak, yerr=yerr, fmt="o-", capsize=3, label=r"max of measured $S_\mu$ (95% CI)")
    ax.plot(mus, phi_fit, "s", mfc="none", color="C1", label=r"argmax of fitted power law")
    ax.axhline(paper, color="gray", ls="--", label=r"paper: $\phi_{rlp}$ = 0.772")
    if np.all(mus > 0) and len(mus) > 1:
        ax.set_xscale("log")
        ax.set_xticks(mus)
        ax.set_xticklabels([f"{m:g}" for m in mus], fontsize=8)
        ax.minorticks_off()
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$\phi^{max}$")
    ax.set_title(r"Fig. 1b: $\phi_{rlp}(\mu)$", fontsize=10)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def _panels(models, figsize=(10, 4)):
    fig, axes = plt.subplots(1, len(models), figsize=figsize, squeeze=False)
    return fig, axes[0]


def fig3a(path, models, n_curves=5):
    """P(phi_i -> phi_f) for several phi_i; inset P(phi_f > phi | phi_i)."""
    fig, axes = _panels(models)
    for ax, (title, m) in zip(axes, models.items()):
        a, b = m.support
        phis = np.linspace(a, b, 600)[1:-1]
        starts = np.linspace(a - 0.02, a + 0.8 * (b - a), n_curves)
        inset = ax.inset_axes([0.58, 0.5, 0.38, 0.38])
        for c, pi in zip(plt.cm.plasma(np.linspace(0, 0.85, n_curves)), starts):
            ax.plot(phis, tap.transition_pdf(m, pi, phis), color=c, label=rf"$\phi_i$ = {pi:.3f}")
            inset.plot(phis, tap.survival(m, pi, phis), color=c, lw=1)
        ax.axvline(m.phi_max, color="gray", ls=":", lw=1)
        inset.set_title(r"$P(\phi_f>\phi|\phi_i)$", fontsize=7)
        inset.tick_params(labelsize=6)
        ax.set_xlabel(r"$\phi_f$")
        ax.set_ylabel(r"$P(\phi_i \to \phi_f)$")
        ax.set_title(f"Fig. 3a ({title})", fontsize=9)
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return _save(fig, path)


def fig3b(path, models, dphis=(0.01, 0.03, 0.05, 0.1), n_taps=40):
    fig, axes = _panels(models)
    for ax, (title, m) in zip(axes, models.items()):
        for d in dphis:
            seq = tap.tap_sequence(m, d, n_taps=n_taps)
            ax.plot(np.arange(len(seq)), seq, "o-", ms=2.5, label=rf"$\delta\phi$ = {d:g}")
        ax.set_xlabel("tap number n")
        ax.set_ylabel(r"$\phi_n$")
        ax.set_title(f"Fig. 3b: tap sequences ({title})", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def fig3c(path, models):
    fig, axes = _panels(models)
    for ax, (title, m) in zip(axes, models.items()):
        a, b = m.support
        d = np.geomspace(1e-3 * (b - a), 1.2 * (b - a), 60)
        ax.semilogx(d, [tap.steady_state(m, x) for x in d], "-")
        ax.axhline(m.phi_max, color="gray", ls=":", lw=1, label=r"argmax S")
        ax.set_xlabel(r"tap intensity $\delta\phi$")
        ax.set_ylabel(r"steady state $\phi(\delta\phi)$")
        ax.set_title(f"Fig. 3c ({title})", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return _save(fig, path)


def fig3d(path, models, convention="paper"):
    fig, axes = _panels(models, figsize=(5 * len(models), 4))
    for ax, (title, m) in zip(axes, models.items()):
        a, b = m.support
        # points clustered at both ends, where beta_conf diverges
        u = np.linspace(-1, 1, 801)[1:-1]
        phis = a + (b - a) * 0.5 * (1 + np.sin(0.5 * np.pi * u))
        beta = ent.beta_conf(m, phis, convention)
        ax.plot(beta, phis, "-")
        ax.axvline(0, color="gray", lw=0.8)
        ax.axhline(ent.beta_zero(m), color="gray", ls=":", lw=1)
        lim = np.percentile(np.abs(beta), 80)
        ax.set_xlim(-lim, lim)
        ax.set_xlabel(r"$\beta_{conf}$ [1/(m g D)]")
        ax.set_ylabel(r"$\phi$")
        ax.set_title(f"Fig. 3d: equation of state ({title})", fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
