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


def fig1a(path, lattice_centers, lattice_counts, estimates, fits):
    """Omega_L(phi') and Omega_mu(phi) for every mu (log scale), fitted exp(S) dashed."""
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    good = lattice_counts > 0
    ax.semilogy(lattice_centers[good], lattice_counts[good], "k-", lw=1.5, label=r"$\Omega_L(\phi')$ (lattice, exact)")
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(estimates), 1)))
    for c, est in zip(colors, estimates):
        x, y, e = est.centers, est.omega, est.omega_err
        pos = y > 0
        lower = np.minimum(e[pos], 0.999 * y[pos])
        ax.errorbar(x[pos], y[pos], yerr=[lower, e[pos]], fmt="o", ms=3.5, color=c, capsize=2,
                    label=rf"$\Omega_\mu$, $\mu$ = {est.mu:g}")
        fl = pos & est.flagged
        if fl.any():
            ax.plot(x[fl], y[fl], "x", color="red", ms=8)
        ch = est.chao > 0
        ax.plot(x[ch], est.chao[ch], "D", mfc="none", color=c, ms=4, alpha=0.8)
        f = fits.get(est.mu)
        if f is not None:
            xx = np.linspace(f.model.phi_rvlp, f.model.phi_rcp, 400)[1:-1]
            ax.semilogy(xx, np.exp(f.model.S(xx)), "--", color=c, lw=1)
    ymin = min([lattice_counts[good].min()] + [e.omega[e.omega > 0].min() for e in estimates if (e.omega > 0).any()])
    ax.set_ylim(bottom=0.3 * ymin)
    xs = [lattice_centers[good]] + [e.centers[(e.omega > 0) | (e.chao > 0)] for e in estimates]
    xs = np.concatenate(xs)
    ax.set_xlim(xs.min() - 0.03, xs.max() + 0.03)
    ax.set_xlabel(r"$\phi$ (lattice: $\phi'$)")
    ax.set_ylabel(r"number of states per bin")
    ax.set_title(r"Fig. 1a: $\Omega_L$, $\Omega_\mu$ Eq. (1) (dots), Chao-Lin (diamonds); dashed: fits; red x: pair term $\geq$ 10%", fontsize=8)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return _save(fig, path)


def fig1b(path, mus, phi_rlp, ci, phi_raw):
    fig, ax = plt.subplots(figsize=(5.2, 4.0))
    mus = np.asarray(mus, float)
    phi_rlp = np.asarray(phi_rlp, float)
    ci = np.asarray(ci, float).reshape(-1, 2)
    yerr = np.abs(np.stack([phi_rlp - ci[:, 0], ci[:, 1] - phi_rlp]))
    ax.errorbar(mus, phi_rlp, yerr=yerr, fmt="o-", capsize=3, label=r"argmax of fitted $S_\mu$ (95% CI)")
    ax.plot(mus, phi_raw, "s", mfc="none", label="argmax of measured $S_\\mu$")
    ax.axhline(PHI_RLP_PAPER, color="gray", ls="--", label=r"paper: $\phi_{rlp}$ = 0.772")
    if np.all(mus > 0) and len(mus) > 1:
        ax.set_xscale("log")
    ax.set_xlabel(r"friction coefficient $\mu$")
    ax.set_ylabel(r"$\phi^{max}$")
    ax.set_title(r"Fig. 1b: $\phi_{rlp}(\mu)$", fontsize=10)
    ax.legend(fontsize=8)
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
    fig, axes = _panels(models)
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
        ax.set_title(f"Fig. 3d: equation of state ({title})", fontsize=9)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
