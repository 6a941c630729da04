"""Omega_mu(phi): the number of distinct minima per phi bin, two estimators with error bars.

Estimator 1 — the paper's Eq. (1), with the weights of the stratified design
----------------------------------------------------------------------------
Eq. (1) is inclusion-exclusion to second order over the lattice population:
  first term  T(phi) = sum_phi' Omega_L(phi') P_mu(phi' -> phi)
             = number of lattice configurations whose minimum lies in the bin,
  pair term   P(phi) = 1/2 sum sum Omega_L(phi') Omega_L(phi'') P_mu(phi', phi'' -> phi)
             = number of unordered pairs of distinct lattice configurations with the same minimum,
  Omega = T - P  (exact when no minimum has more than two lattice preimages).
From a stratified sample without replacement (stratum k: m_k settled runs out of N_k
configurations; unsettled runs are excluded and counted, and treated as missing at random within
their stratum) the Horvitz-Thompson estimators are
  T^ = sum_i N_k(i)/m_k(i) [minimum i in bin],
  P^ = sum_{i<j, same state} 1/pi_ij,  pi_ij = m_k(m_k-1)/(N_k(N_k-1)) (same stratum),
                                             = m_k m_l/(N_k N_l)          (different strata).
With one stratum per height sum, T^ is exactly sum Omega_L(phi') P^(phi' -> phi).
States are the greedy (leader) clusters of rvlp_analysis.dedup (linkage="greedy"; "single" for
connected components). A state's bin is that of the mean phi of its sampled minima (all of them
count in that bin).
Error bars: bootstrap, resampling settled runs with replacement within each stratum (copies of one
run never form a pair). Bins with P^ >= flag_ratio * T^ are flagged: there the neglected higher
orders of inclusion-exclusion (triples, ...) are not small.

Estimator 2 — Chao-Lin (2012) richness for sampling without replacement
------------------------------------------------------------------------
Per bin, with f_k = number of distinct states seen by exactly k settled runs, n = sum k f_k and
q = n / T^ (the bin's sampling fraction):
  D^ = D_obs + f1^2 / (2 f2 n/(n-1) + f1 q/(1-q)),
a lower-bound estimator, exact in expectation for homogeneous class sizes under uniform sampling
(e.g. all states with two preimages, or all with one). Uses the coincidence counts f1, f2 only,
not the pair weights: an independent check on Eq. (1). Variance: delta method with the
multinomial covariance of (f_k) given D^ (as Chao 1987).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .dedup import DELTA, _components, deduplicate
from .errors import AnalysisError, AnalysisWarning
from .store import Store


@dataclass
class OmegaEstimate:
    mu: float
    edges: np.ndarray           # bin edges in phi
    first: np.ndarray           # T^ per bin
    pair: np.ndarray            # P^ per bin
    omega: np.ndarray           # T^ - P^
    omega_err: np.ndarray       # bootstrap standard deviation
    first_err: np.ndarray
    pair_err: np.ndarray
    flagged: np.ndarray         # bool: pair term comparable to the first term
    n_runs: np.ndarray          # settled runs per bin
    n_obs: np.ndarray           # distinct states observed per bin
    chao: np.ndarray            # Chao-Lin estimate per bin
    chao_err: np.ndarray
    f1: np.ndarray
    f2: np.ndarray
    boot_omega: np.ndarray      # (B, bins) bootstrap replicates of omega
    n_planned: int = 0
    n_rows: int = 0
    n_settled: int = 0
    n_unsettled: int = 0
    n_distinct: int = 0
    n_distinct_single: int = 0          # connected components (single linkage), for comparison
    uncovered_population: float = 0.0   # lattice configurations in strata without settled runs
    notes: list = field(default_factory=list)

    @property
    def centers(self):
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    @property
    def entropy(self):
        """S = log Omega (nan where Omega <= 0) and its error sigma_Omega / Omega."""
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(self.omega > 0, np.log(np.where(self.omega > 0, self.omega, 1.0)), np.nan)
            e = np.where(self.omega > 0, self.omega_err / np.where(self.omega > 0, self.omega, 1.0), np.nan)
        return s, e


def default_edges(phi, width=0.01):
    lo = np.floor(np.min(phi) / width) * width
    hi = (np.floor(np.max(phi) / width) + 1) * width
    return np.round(np.arange(lo, hi + 0.5 * width, width), 12)


def _pair_sums(cls, strat, mult, n_cls, inv_same, inv_f):
    """Per class: sum over pairs of distinct runs of 1/pi_ij, with run multiplicities `mult`."""
    k = len(inv_f)
    key = cls * k + strat
    m1 = np.bincount(key, weights=mult, minlength=n_cls * k).reshape(n_cls, k)
    m2 = np.bincount(key, weights=mult * mult, minlength=n_cls * k).reshape(n_cls, k)
    same = (0.5 * (m1 * m1 - m2) * inv_same[None, :]).sum(axis=1)
    u = m1 * inv_f[None, :]
    cross = 0.5 * (u.sum(axis=1) ** 2 - (u * u).sum(axis=1))
    return same + cross


def chao_lin(f, n, q):
    """Chao-Lin estimate and its delta-method standard error from the frequency counts f[k-1]."""
    f = np.asarray(f, float)
    d_obs = f.sum()
    if d_obs == 0:
        return 0.0, 0.0
    if q >= 1.0 - 1e-9:                # a census: every state of the bin was seen
        return float(d_obs), 0.0
    f1 = f[0]
    f2 = f[1] if len(f) > 1 else 0.0
    a = n / (n - 1.0) if n > 1 else 1.0
    q = min(max(q, 0.0), 0.999)
    b = q / (1.0 - q)
    den = 2.0 * a * f2 + b * f1
    if f1 == 0:
        return d_obs, 0.0
    if den <= 0:                       # no doubletons and q ~ 0: bias-corrected Chao1
        g = f1 * (f1 - 1) / 2.0
        g1, g2 = (2 * f1 - 1) / 2.0, 0.0
    else:
        g = f1 * f1 / den
        g1 = (2 * f1 * den - f1 * f1 * b) / den ** 2
        g2 = -f1 * f1 * 2 * a / den ** 2
    est = d_obs + g
    grad = np.ones(len(f))
    grad[0] += g1
    if len(f) > 1:
        grad[1] += g2
    cov = np.diag(f) - np.outer(f, f) / est
    var = float(grad @ cov @ grad)
    return float(est), float(np.sqrt(max(var, 0.0)))


def estimate_omega(store: Store, mu: float, *, edges=None, bin_width=0.01, n_boot=200, seed=0,
                   flag_ratio=0.1, delta=DELTA, dedup=None, linkage="greedy") -> OmegaEstimate:
    """Both estimators of Omega_mu(phi) for friction `mu` of `store`."""
    if mu not in store.results:
        raise AnalysisError(f"store has no results for mu = {mu:g} (has {', '.join(f'{m:g}' for m in store.mus)})")
    res = store.results[mu]
    ok = res.settled
    n_settled = int(ok.sum())
    notes = []
    if n_settled == 0:
        raise AnalysisError(f"no settled runs for mu = {mu:g} ({res.n_rows} runs stored, none settled)")
    sid = res.start_id[ok]
    phi = res.phi[ok]
    strat = store.starts.stratum[sid]
    k = len(store.design.population)
    pop = store.design.population
    m = np.bincount(strat, minlength=k).astype(float)
    cover = m > 0
    uncovered = float(pop[~cover].sum())
    if uncovered > 0:
        msg = (f"mu = {mu:g}: {int((~cover & (pop > 0)).sum())} strata ({uncovered:.4g} lattice "
               f"configurations) have no settled run: Omega_mu misses their share")
        notes.append(msg)
        warnings.warn(msg, AnalysisWarning, stacklevel=2)
    w = np.where(cover, pop / np.where(cover, m, 1), 0.0)
    f_k = np.where(cover, m / pop, 1.0)
    inv_f = np.where(cover, 1.0 / f_k, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_same = np.where(m > 1, pop * (pop - 1) / (m * (m - 1)), 0.0)

    if dedup is None:
        dedup = deduplicate(res.positions[ok], store.width, delta, linkage=linkage)
    cls = dedup.labels
    n_cls = dedup.n_states
    size = np.bincount(cls, minlength=n_cls)
    cls_phi = np.bincount(cls, weights=phi, minlength=n_cls) / size
    if edges is None:
        edges = default_edges(cls_phi, bin_width)
    edges = np.asarray(edges, float)
    nb = len(edges) - 1
    cb = np.clip(np.searchsorted(edges, cls_phi, side="right") - 1, -1, nb)
    inside = (cb >= 0) & (cb < nb) & (cls_phi < edges[-1])
    if not np.all(inside):
        notes.append(f"mu = {mu:g}: {int((~inside).sum())} states outside the phi bins, ignored")
    cbi = np.where(inside, cb, nb)          # overflow bin nb, dropped
    run_bin = cbi[cls]

    def terms(mult):
        t = np.bincount(run_bin, weights=mult * w[strat], minlength=nb + 1)[:nb]
        ps = _pair_sums(cls, strat, mult, n_cls, inv_same, inv_f)
        p = np.bincount(cbi, weights=ps, minlength=nb + 1)[:nb]
        return t, p

    first, pair = terms(np.ones(n_settled))
    omega = first - pair
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(round(mu * 1e6)),)))
    groups = [np.nonzero(strat == s)[0] for s in range(k)]
    bt, bp = np.zeros((n_boot, nb)), np.zeros((n_boot, nb))
    for b in range(n_boot):
        mult = np.zeros(n_settled)
        for g in groups:
            if len(g):
                mult += np.bincount(g[rng.integers(0, len(g), len(g))], minlength=n_settled)
        bt[b], bp[b] = terms(mult)
    boot = bt - bp
    sd = (lambda a: a.std(axis=0, ddof=1)) if n_boot > 1 else (lambda a: np.zeros(nb))

    n_runs = np.bincount(run_bin, minlength=nb + 1)[:nb]
    n_obs = np.bincount(cbi, minlength=nb + 1)[:nb]
    chao = np.zeros(nb)
    chao_err = np.zeros(nb)
    f1 = np.zeros(nb, int)
    f2 = np.zeros(nb, int)
    for j in range(nb):
        sz = size[cbi == j]
        if len(sz) == 0:
            continue
        f = np.bincount(sz)[1:]
        f1[j] = f[0] if len(f) > 0 else 0
        f2[j] = f[1] if len(f) > 1 else 0
        q = n_runs[j] / first[j] if first[j] > 0 else 0.0
        chao[j], chao_err[j] = chao_lin(f, n_runs[j], q)
    with np.errstate(divide="ignore", invalid="ignore"):
        flagged = (first > 0) & (pair >= flag_ratio * first)
    return OmegaEstimate(
        mu=mu, edges=edges, first=first, pair=pair, omega=omega, omega_err=sd(boot),
        first_err=sd(bt), pair_err=sd(bp), flagged=flagged, n_runs=n_runs, n_obs=n_obs,
        chao=chao, chao_err=chao_err, f1=f1, f2=f2, boot_omega=boot, n_planned=int(res.planned),
        n_rows=int(res.n_rows), n_settled=n_settled, n_unsettled=int(res.n_rows - n_settled),
        n_distinct=int(n_cls), n_distinct_single=int(_components(len(cls), dedup.edges)[1]),
        uncovered_population=uncovered, notes=notes)


def lattice_density(store: Store, edges):
    """Omega_L per phi bin (exact counts of lattice configurations, binned in phi')."""
    lat = store.lattice
    return np.histogram(lat.phi, bins=edges, weights=lat.count)[0]
