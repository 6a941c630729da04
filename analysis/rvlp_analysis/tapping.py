"""Tapping (compaction) from an entropy: Eq. (2) of the paper, tap sequences, steady states.

P(phi_i -> phi_f) = Omega(phi_f) / int_{phi_i}^{phi_rcp} Omega   for phi_f >= phi_i, else 0
(Omega = 0 outside the model's support, so for phi_i < phi_rvlp the integral starts at phi_rvlp).
One tap: phi_{n+1} = <phi_f> under P((phi_n - dphi) -> phi_f); the steady state phi(dphi) is the
fixed point phi = M(phi - dphi), M(x) = <phi_f | phi_i = x>, found by Brent's method on [a, b]
(M(x) >= max(x, a) and M(x) < b, so the bracket always changes sign).
Works with any entropy model of `rvlp_analysis.entropy` (power law or tabulated).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from .errors import AnalysisError


def transition_pdf(model, phi_i, phi_f):
    """P(phi_i -> phi_f) as a density in phi_f (array over phi_f), computed in log space."""
    phi_f = np.asarray(phi_f, float)
    logz, _ = model.log_integrals([phi_i])
    s = model.S(phi_f)
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.where(phi_f >= phi_i, np.exp(s - logz[0]), 0.0)
    return np.where(np.isfinite(out), out, 0.0)


def survival(model, phi_i, phi):
    """P(phi_f > phi | phi_i) for an array phi."""
    phi = np.asarray(phi, float)
    logz_i, _ = model.log_integrals([phi_i])
    logz, _ = model.log_integrals(np.maximum(phi, phi_i))
    out = np.exp(logz - logz_i[0])
    a, b = model.support
    return np.where(phi >= b, 0.0, np.clip(out, 0.0, 1.0))


def mean_final(model, phi_i):
    """M(phi_i) = int phi_f P(phi_i -> phi_f) dphi_f."""
    _, mean = model.log_integrals(np.atleast_1d(phi_i))
    return mean


def tap_sequence(model, dphi, phi0=None, n_taps=60):
    """phi_0, phi_1, ..., phi_n_taps with phi_{n+1} = M(phi_n - dphi)."""
    if not (np.isfinite(dphi) and dphi > 0):
        raise AnalysisError(f"tap intensity dphi must be > 0, got {dphi}")
    a, b = model.support
    phi = float(a if phi0 is None else phi0)
    if not (0 < phi < 1):
        raise AnalysisError(f"initial volume fraction must be in (0, 1), got {phi}")
    seq = [phi]
    for _ in range(int(n_taps)):
        phi = float(mean_final(model, phi - dphi)[0])
        seq.append(phi)
    return np.array(seq)


def steady_state(model, dphi):
    """The fixed point phi(dphi) of the tap map."""
    if not (np.isfinite(dphi) and dphi > 0):
        raise AnalysisError(f"tap intensity dphi must be > 0, got {dphi}")
    a, b = model.support
    g = lambda x: float(mean_final(model, x - dphi)[0]) - x
    lo, hi = a, b - 1e-12 * (b - a)
    glo, ghi = g(lo), g(hi)
    if not (glo > 0 > ghi):
        raise AnalysisError(f"tap map has no fixed point bracket for dphi = {dphi} "
                            f"(g(a) = {glo:.3g}, g(b) = {ghi:.3g})")
    return brentq(g, lo, hi, xtol=1e-12)
