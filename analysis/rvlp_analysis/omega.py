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

The estimate used downstream — the better of two rigorous lower bounds
-----------------------------------------------------------------------
With c_s the number of lattice configurations whose minimum is state s (its basin), a bin holds
D = sum_s 1 states, T = sum_s c_s configurations and P = sum_s c_s (c_s - 1)/2 coincident pairs.
Two lower bounds hold for ANY basin sizes:
  Bonferroni (= Eq. (1)):       D >= T - P,
  Cauchy-Schwarz (Hill number 2): D >= T^2 / sum c_s^2 = T^2 / (T + 2P).
The first is exact when no basin holds more than two configurations, the second when all basins
of the bin are equally large (the paper's ansatz that lattice configurations sample the minima
uniformly). The second is the larger exactly when P >= T/2, where Eq. (1) has broken down, and the
two agree at P = T/2, so  Omega^ = max(T^ - P^, T^^2/(T^ + 2P^))  is continuous, never negative,
equals Eq. (1) wherever Eq. (1) is sound, and is what the fits, tapping and figures use (`omega`).
`eq1` keeps the paper's T^ - P^. T^ itself is an upper bound (D <= T).
Why this matters at paper scale: a sampled coincident pair carries the weight 1/pi_ij ~ (N_k/m_k)^2
(~ 2.5e9 for 2e4 runs out of 9.4e8 configurations), so ONE coincidence in a bin makes P^ >> T^ and
Eq. (1) negative; the Hill-number bound stays meaningful (~ n_bin^2 / (2 x pairs)).
A bin without any coincidence has P^ = 0 and Omega^ = T^, although basins larger than one are
not excluded: `omega_lo95` is the one-sided 95 % lower limit, with the Poisson upper limit of the
number of coincident pairs (3.0 for none seen) and T^ at its lower 95 % limit.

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
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from .dedup import DELTA, deduplicate, deduplicate_linkages
from .errors import AnalysisError, AnalysisWarning
from .store import Store

# the abundance threshold A of the default design estimate (None: the unsplit estimate of issue 11);
# 5: chosen on the three censuses (docs/analysis.md, "Abundance split")
DEFAULT_ABUNDANT_HITS = 5


@dataclass
class OmegaEstimate:
    mu: float
    edges: np.ndarray           # bin edges in phi
    first: np.ndarray           # T^ per bin
    pair: np.ndarray            # P^ per bin
    omega: np.ndarray           # max(T^ - P^, T^^2/(T^ + 2 P^)): the estimate used downstream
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
    eq1: np.ndarray = None      # T^ - P^, the paper's Eq. (1)
    eq1_err: np.ndarray = None
    boot_eq1: np.ndarray = None
    omega_lo95: np.ndarray = None   # one-sided 95 % lower limit of omega (see the module docstring)
    n_pairs: np.ndarray = None      # coincident pairs of sampled runs (same state) per bin
    occ: np.ndarray = None          # equal-basin (occupancy) maximum-likelihood number of states
    occ_err: np.ndarray = None      # its standard error (observed Fisher information); inf: no coincidence
    boot_occ: np.ndarray = None     # (B, bins) parametric bootstrap of occ (see occupancy_bootstrap)
    occ_lo95: np.ndarray = None     # one-sided 95 % lower limit of the number of states (all bins)
    design: np.ndarray = None       # design-aware equal-basin estimate T^/c^ (the default; inf: no repeat)
    design_err: np.ndarray = None
    design_lo95: np.ndarray = None  # its 95 % interval (statistical only)
    design_hi95: np.ndarray = None
    design_basin: np.ndarray = None  # c^: configurations per state seen by a run
    boot_design: np.ndarray = None  # (B, bins) log-normal parametric replicates (for phi_peak's CI)
    design_estimator: str = "design"  # which design estimate the design* fields hold (DESIGN_ESTIMATORS)
    abundant_hits: int | None = None  # its abundance threshold A (None: no split)
    design_abundant: np.ndarray = None  # states counted as seen per bin (hit >= A times; 0 without the split)
    design_equal: np.ndarray = None   # the unsplit equal-basin estimate (= design when abundant_hits is None)
    design_equal_lo95: np.ndarray = None
    design_equal_hi95: np.ndarray = None
    design_ht: np.ndarray = None    # the same with design-weighted runs: T^^2/(T^ + 2P^) (inf: no repeat)
    design_ht_lo95: np.ndarray = None
    design_ht_hi95: np.ndarray = None
    transition: np.ndarray = None   # (K, bins): settled runs of stratum k whose state lies in the bin
    stratum_runs: np.ndarray = None  # (K,): runs stored per stratum (settled or not): P_mu(k -> bin) = ratio
    n_planned: int = 0
    n_rows: int = 0
    n_settled: int = 0
    n_unsettled: int = 0
    n_distinct: int = 0
    n_distinct_single: int | None = 0   # connected components (single linkage), for comparison; None: not computed
    dedup: object = None                # the DedupResult the states are (re-used by re-analyses of the same runs)
    dedup_single: object = None         # the single-linkage DedupResult (None: not computed)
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


def lower_bound(t, p):
    """max(T - P, T^2 / (T + 2P)) elementwise (0 where T = 0): see the module docstring."""
    t = np.asarray(t, float)
    p = np.asarray(p, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        hill = np.where(t > 0, t * t / np.where(t > 0, t + 2.0 * p, 1.0), 0.0)
    return np.maximum(t - p, hill)


def occupancy_loglik(D, n, d):
    """log P(n runs spread uniformly over D states hit exactly the observed d distinct states, in
    the observed pattern) = log D!/(D-d)! - n log D; -inf for D < d. D may be an array."""
    from scipy.special import gammaln
    D = np.asarray(D, float)
    ok = D > d - 1 + 1e-12
    Ds = np.where(ok, D, d + 1.0)
    val = gammaln(Ds + 1.0) - gammaln(Ds - d + 1.0) - n * np.log(Ds)
    return np.where(ok, val, -np.inf) if d > 0 else np.zeros_like(D)


def occupancy_mle(n, d):
    """Maximum-likelihood number of states D of a bin whose n runs reached d distinct states, if
    every state of the bin is equally likely (the paper's ansatz), and its standard error from the
    observed information. d = n (no coincidence): the likelihood increases to D = inf (returns
    inf, inf); d = 0: (0, 0)."""
    n, d = int(n), int(d)
    if d == 0:
        return 0.0, 0.0
    if d >= n:
        return float("inf"), float("inf")
    i = np.arange(d, dtype=float)
    score = lambda D: float(np.sum(1.0 / (D - i)) - n / D)   # d/dD log L, decreasing through 0
    if score(float(d)) <= 0:           # so many repeats that D = d (every state seen) is the MLE
        return float(d), 0.0
    hi = 2.0 * d
    while score(hi) > 0:
        hi *= 2.0
    from scipy.optimize import brentq
    D = brentq(score, float(d), hi, xtol=1e-12 * hi, rtol=1e-13)
    info = float(np.sum(1.0 / (D - i) ** 2) - n / D ** 2)
    return float(D), float(1.0 / np.sqrt(info)) if info > 0 else float("inf")


def occupancy_bootstrap(n_runs, occ, n_boot, rng):
    """(B, bins) replicates of the occupancy MLE: in each bin, n runs drawn uniformly from
    round(D^) states, D^ re-estimated from the number of distinct states hit. Keeps n (a
    nonparametric bootstrap of runs would lose a third of the distinct runs and with them the
    coincidences). Bins with D^ = inf (no coincidence) stay inf."""
    nb = len(n_runs)
    out = np.empty((n_boot, nb))
    for j in range(nb):
        n, D = int(n_runs[j]), occ[j]
        if not np.isfinite(D) or n == 0:
            out[:, j] = D
            continue
        k = max(int(round(D)), 1)
        for b in range(n_boot):
            x = np.sort(rng.integers(0, k, n))
            d = 1 + int(np.count_nonzero(x[1:] != x[:-1]))      # distinct states hit (n >= 1)
            out[b, j] = occupancy_mle(n, d)[0]
    return out


def _occupied_moments(D, n):
    """Mean and variance of the number of distinct states hit by n uniform draws over D states."""
    D = float(D)
    q1 = np.exp(n * np.log1p(-1.0 / D))
    q2 = np.exp(n * np.log1p(-2.0 / D)) if D > 2 else 0.0
    mean = D * (1.0 - q1)
    var = D * (D - 1.0) * q2 + D * q1 - D * D * q1 * q1
    return mean, max(var, 0.0)


@njit(cache=True)
def _p_at_least_exact(n, d, D):
    """P(at least d distinct of D equally likely states after n draws): the Markov chain on the
    number seen (absorbing at d), the arithmetic of the numpy form p * (1 - k/D), p * k / D."""
    p = np.zeros(d + 1)
    p[0] = 1.0
    move = np.empty(d + 1)
    for _ in range(n):
        for i in range(d + 1):
            move[i] = p[i] * (1.0 - i / D)
            p[i] = p[i] * i / D
        for i in range(d, 0, -1):
            p[i] += move[i - 1]
        p[d] += move[d]            # absorbing: d or more seen
    return p[d]


def occupancy_lower(n, d, cl=0.95, exact_max_runs=4000):
    """One-sided lower confidence limit of the number of equally likely states given n runs
    and d distinct states: the smallest D whose probability of at least d distinct states is
    >= 1 - cl. Exact (Markov chain on the number seen) up to `exact_max_runs` runs; above, a
    Poisson law for the number of repeats n - d when they are few (<= 10 % of n), else the normal
    approximation of the number of occupied states (exact mean and variance, continuity
    correction); both within 2 % of the exact limit there (tested)."""
    from scipy.optimize import brentq
    from scipy.stats import norm
    n, d = int(n), int(d)
    if d <= 1:
        return float(d)

    if n <= exact_max_runs:
        def p_at_least(D):
            return _p_at_least_exact(n, d, float(D))
    elif n - d <= 0.1 * n:
        # few repeats: the number of repeats n - X is nearly Poisson (mean n - E[X])
        from scipy.stats import poisson

        def p_at_least(D):
            mean, _ = _occupied_moments(D, n)
            return float(poisson.cdf(n - d, max(n - mean, 1e-300)))
    else:
        def p_at_least(D):
            mean, var = _occupied_moments(D, n)
            if var <= 0:
                return 1.0 if mean >= d - 0.5 else 0.0
            return float(norm.sf((d - 0.5 - mean) / np.sqrt(var)))

    lo, hi = float(d), float(d)
    while p_at_least(hi) < 1.0 - cl:
        hi *= 2.0
    if p_at_least(lo) >= 1.0 - cl:
        return lo
    return float(brentq(lambda D: p_at_least(D) - (1.0 - cl), lo, hi, xtol=1e-6 * hi))


def poisson_upper(k, cl=0.95):
    """One-sided upper confidence limit of a Poisson mean after observing k events."""
    from scipy.stats import chi2
    return 0.5 * chi2.ppf(cl, 2.0 * (np.asarray(k, float) + 1.0))


def default_edges(phi, width=0.01):
    lo = np.floor(np.min(phi) / width) * width
    hi = (np.floor(np.max(phi) / width) + 1) * width
    return np.round(np.arange(lo, hi + 0.5 * width, width), 12)


class _PairCells:
    """The (state, stratum) cells of the runs, for `_pair_sums` over many bootstrap replicates."""

    def __init__(self, cls, strat, n_cls, k):
        key = np.asarray(cls, np.int64) * k + np.asarray(strat, np.int64)
        self.cells, self.run_cell = np.unique(key, return_inverse=True)
        self.cell_cls, self.cell_strat = self.cells // k, self.cells % k
        per_cls = np.bincount(self.cell_cls, minlength=n_cls)
        self.multi = np.flatnonzero(per_cls > 1)            # states seen in >= 2 strata
        row = np.full(n_cls, -1, np.int64)
        row[self.multi] = np.arange(len(self.multi))
        self.cell_row = row[self.cell_cls]
        self.in_multi = self.cell_row >= 0
        self.n_cls, self.k = n_cls, k


def _pair_sums(cls, strat, mult, n_cls, inv_same, inv_f, cells=None):
    """Per class: sum over pairs of distinct runs of 1/pi_ij, with run multiplicities `mult`.

    The per-stratum sums m1, m2 are sums of integer multiplicities (exact in any order). A state
    seen in one stratum s only has same = 0.5 (m1^2 - m2) / pi_same(s) and cross = 0 exactly (the
    other strata add exact zeros); the states seen in several get the dense (states x strata)
    formula row by row, so every value is the one of the dense formula over all states, bit for bit,
    for a fraction of its cost (`cells`: the run cells, built once for the bootstrap)."""
    k = len(inv_f)
    c = cells if cells is not None else _PairCells(cls, strat, n_cls, k)
    m1c = np.bincount(c.run_cell, weights=mult, minlength=len(c.cells))
    m2c = np.bincount(c.run_cell, weights=mult * mult, minlength=len(c.cells))
    out = np.zeros(n_cls)
    one = ~c.in_multi
    out[c.cell_cls[one]] = 0.5 * (m1c[one] * m1c[one] - m2c[one]) * inv_same[c.cell_strat[one]]
    if len(c.multi):
        m1 = np.zeros((len(c.multi), k))
        m2 = np.zeros((len(c.multi), k))
        m1[c.cell_row[c.in_multi], c.cell_strat[c.in_multi]] = m1c[c.in_multi]
        m2[c.cell_row[c.in_multi], c.cell_strat[c.in_multi]] = m2c[c.in_multi]
        same = (0.5 * (m1 * m1 - m2) * inv_same[None, :]).sum(axis=1)
        u = m1 * inv_f[None, :]
        cross = 0.5 * (u.sum(axis=1) ** 2 - (u * u).sum(axis=1))
        out[c.multi] = same + cross
    return out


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
    # grad' (diag(f) - f f'/est) grad without the dense matrix: f has one entry per hit count, so a
    # crystal state hit 6.5e4 times made it 31 GB (deep extension store)
    var = float(grad @ (grad * f) - (grad @ f) ** 2 / est)
    return float(est), float(np.sqrt(max(var, 0.0)))


def estimate_omega(store: Store, mu: float, *, edges=None, bin_width=0.01, n_boot=200, seed=0,
                   flag_ratio=0.1, delta=DELTA, dedup=None, linkage="greedy",
                   single_linkage_check=True, abundant_hits=DEFAULT_ABUNDANT_HITS) -> OmegaEstimate:
    """Both estimators of Omega_mu(phi) for friction `mu` of `store`.

    abundant_hits: the abundance threshold A of the default design estimate (`design_estimate`;
    None: the unsplit equal-basin estimate of issue 11, kept in `design_equal` in any case).

    single_linkage_check=False skips the connected-components count kept for comparison
    (`n_distinct_single` is then None): on an exact census, where hundreds of configurations end
    in every minimum, its 2-delta candidate search grows with (runs x states) — 21 GB at N = 10."""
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

    # single linkage (connected components) for comparison: a chain of near-duplicates is one state
    if linkage not in ("greedy", "single"):
        raise AnalysisError(f"unknown linkage {linkage!r} (use 'greedy' or 'single')")
    if dedup is None and single_linkage_check:
        both = deduplicate_linkages(res.positions[ok], store.width, delta)
        dedup, single = both[linkage], both["single"]
    else:
        if dedup is None:
            dedup = deduplicate(res.positions[ok], store.width, delta, linkage=linkage)
        if linkage == "single":
            single = dedup
        elif single_linkage_check:
            single = deduplicate(res.positions[ok], store.width, delta, linkage="single")
        else:
            single = None
    cls = dedup.labels
    n_cls = dedup.n_states
    size = np.bincount(cls, minlength=n_cls)
    cls_phi = np.bincount(cls, weights=phi, minlength=n_cls) / size
    if edges is None:
        edges = default_edges(cls_phi, bin_width)
    edges = np.asarray(edges, float)
    nb = len(edges) - 1
    cbi = _state_bins(cls_phi, edges)
    if np.any(cbi == nb):
        notes.append(f"mu = {mu:g}: {int((cbi == nb).sum())} states outside the phi bins, ignored")
    run_bin = cbi[cls]

    pair_cells = _PairCells(cls, strat, n_cls, k)

    def terms(mult):
        t = np.bincount(run_bin, weights=mult * w[strat], minlength=nb + 1)[:nb]
        ps = _pair_sums(cls, strat, mult, n_cls, inv_same, inv_f, pair_cells)
        p = np.bincount(cbi, weights=ps, minlength=nb + 1)[:nb]
        return t, p

    first, pair = terms(np.ones(n_settled))
    omega = lower_bound(first, pair)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(round(mu * 1e6)),)))
    groups = [np.nonzero(strat == s)[0] for s in range(k)]
    bt, bp = np.zeros((n_boot, nb)), np.zeros((n_boot, nb))
    for b in range(n_boot):
        # each stratum's runs resampled with replacement (draws in stratum order); the counts are
        # integers, so one bincount of all draws = the sum of the per-stratum ones
        draws = [g[rng.integers(0, len(g), len(g))] for g in groups if len(g)]
        mult = np.bincount(np.concatenate(draws), minlength=n_settled).astype(float) if draws \
            else np.zeros(n_settled)
        bt[b], bp[b] = terms(mult)
    boot = lower_bound(bt, bp)
    boot_eq1 = bt - bp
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
    # one-sided 95 % lower limit: coincidences at their Poisson upper limit, T^ at its lower limit
    n_pairs = np.bincount(cbi, weights=size * (size - 1) / 2.0, minlength=nb + 1)[:nb]
    with np.errstate(divide="ignore", invalid="ignore"):
        pair_w = np.where(n_pairs > 0, pair / np.where(n_pairs > 0, n_pairs, 1.0),
                          (first / np.where(n_runs > 0, n_runs, 1.0)) ** 2)
    pair_up = pair + (poisson_upper(n_pairs) - n_pairs) * pair_w
    first_lo = np.clip(first - 1.645 * sd(bt), 0.0, None)
    omega_lo95 = np.where(first > 0, lower_bound(first_lo, pair_up), 0.0)
    occ = np.zeros(nb)
    occ_err = np.zeros(nb)
    for j in range(nb):
        occ[j], occ_err[j] = occupancy_mle(n_runs[j], n_obs[j])
    boot_occ = occupancy_bootstrap(n_runs, occ, n_boot, rng)
    des_equal = design_estimate(cls, strat, pop, m, cbi, nb)
    des = des_equal if abundant_hits is None else design_estimate(cls, strat, pop, m, cbi, nb,
                                                                   abundant_hits=abundant_hits)
    des_ht = design_estimate(cls, strat, pop, m, cbi, nb, run_weights="ht")
    occ_lo95 = np.array([occupancy_lower(r, o) for r, o in zip(n_runs, n_obs)])
    return OmegaEstimate(
        mu=mu, edges=edges, first=first, pair=pair, omega=omega, omega_err=sd(boot),
        first_err=sd(bt), pair_err=sd(bp), flagged=flagged, n_runs=n_runs, n_obs=n_obs,
        chao=chao, chao_err=chao_err, f1=f1, f2=f2, boot_omega=boot, eq1=first - pair,
        eq1_err=sd(boot_eq1), boot_eq1=boot_eq1, omega_lo95=omega_lo95,
        n_pairs=n_pairs.astype(np.int64), occ=occ, occ_err=occ_err, occ_lo95=occ_lo95,
        boot_occ=boot_occ, **_design_fields(des, abundant_hits, n_boot, rng),
        design_equal=des_equal.est, design_equal_lo95=des_equal.lo95, design_equal_hi95=des_equal.hi95,
        design_ht=des_ht.est, design_ht_lo95=des_ht.lo95, design_ht_hi95=des_ht.hi95,
        transition=np.bincount(strat * (nb + 1) + run_bin, minlength=k * (nb + 1)).reshape(k, nb + 1)[:, :nb],
        stratum_runs=np.bincount(store.starts.stratum[res.start_id], minlength=k),
        n_planned=int(res.planned),
        n_rows=int(res.n_rows), n_settled=n_settled, n_unsettled=int(res.n_rows - n_settled),
        n_distinct=int(n_cls), n_distinct_single=None if single is None else int(single.n_states),
        dedup=dedup, dedup_single=single,
        uncovered_population=uncovered, notes=notes)


def _state_bins(state_phi, edges):
    """Bin of every state (len(edges) - 1 = outside the bins, dropped)."""
    nb = len(edges) - 1
    cb = np.clip(np.searchsorted(edges, state_phi, side="right") - 1, -1, nb)
    inside = (cb >= 0) & (cb < nb) & (state_phi < edges[-1])
    return np.where(inside, cb, nb)


def _design_fields(des, abundant_hits, n_boot, rng):
    """The OmegaEstimate fields of one DesignEstimate, with its log-normal parametric replicates."""
    nb = len(des.est)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        sig_log = np.where(np.isfinite(des.est) & (des.est > 0), des.err / np.where(des.est > 0, des.est, 1.0), 0.0)
        boot = des.est[None, :] * np.exp(sig_log[None, :] * rng.standard_normal((n_boot, nb))
                                         - 0.5 * sig_log[None, :] ** 2)
    return dict(design=des.est, design_err=des.err, design_lo95=des.lo95, design_hi95=des.hi95,
                design_basin=des.basin, boot_design=boot, design_abundant=des.abundant,
                abundant_hits=abundant_hits, design_estimator=design_estimator_name(abundant_hits))


def design_estimator_name(abundant_hits):
    """'design' (unsplit equal-basin) or 'design_abundA' (abundance split at A hits)."""
    return "design" if abundant_hits is None else f"design_abund{int(abundant_hits)}"


def with_design(est: OmegaEstimate, store: Store, abundant_hits, *, seed=0) -> OmegaEstimate:
    """A copy of `est` whose design* fields hold the design estimate with threshold `abundant_hits`
    (same runs, states and bins; the other estimators unchanged): to compare thresholds without
    re-running the deduplication and the bootstraps."""
    res = store.results[est.mu]
    ok = res.settled
    strat = store.starts.stratum[res.start_id[ok]]
    pop = store.design.population
    m = np.bincount(strat, minlength=len(pop)).astype(float)
    cls = est.dedup.labels
    size = np.bincount(cls, minlength=est.dedup.n_states)
    cbi = _state_bins(np.bincount(cls, weights=res.phi[ok], minlength=est.dedup.n_states) / size, est.edges)
    des = design_estimate(cls, strat, pop, m, cbi, len(est.edges) - 1, abundant_hits=abundant_hits)
    n_boot = 0 if est.boot_design is None else est.boot_design.shape[0]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(round(est.mu * 1e6)), 13)))
    return replace(est, **_design_fields(des, abundant_hits, n_boot, rng))


def lattice_density(store: Store, edges):
    """Omega_L per phi bin (exact counts of lattice configurations, binned in phi')."""
    lat = store.lattice
    return np.histogram(lat.phi, bins=edges, weights=lat.count)[0]



# --------------------------------------------------------------------------------------------------
# The design-aware equal-basin estimator (the default; docs/analysis.md, "Estimator 0")
@dataclass
class DesignEstimate:
    """Per-bin output of `design_estimate`; inf where no state of the bin was hit twice (the
    basin size is then not identified and D is only bounded from below)."""
    est: np.ndarray        # D^ = T^ / c^ (Hill number of order 2 of the basin sizes; = D for equal basins)
    err: np.ndarray        # linearisation standard error (observed states as units)
    lo95: np.ndarray       # two-sided 95 % interval, log-normal in D^ - d (d = states seen)
    hi95: np.ndarray
    basin: np.ndarray      # c^ = 1 + sum_i x_i / n: mean basin size seen by a run (also without a repeat)
    first: np.ndarray      # T^ (Horvitz-Thompson number of configurations in the bin)
    abundant: np.ndarray = None  # states counted as seen (hit >= abundant_hits times; 0 without the split)


def run_other_weights(strat, population, m):
    """1/pi_(j|i): the weight with which a sampled run j stands for configurations of its stratum
    l, given that a run i of stratum k was sampled: N_l/m_l for l != k, (N_k-1)/(m_k-1) for l = k."""
    pop = np.asarray(population, float)
    m = np.asarray(m, float)
    other = np.where(m > 0, pop / np.where(m > 0, m, 1.0), 0.0)
    same = np.where(m > 1, (pop - 1.0) / np.where(m > 1, m - 1.0, 1.0), 0.0)
    return other, same


def design_estimate(cls, strat, population, m, state_bin, nb, run_weights="equal", abundant_hits=None):
    """Design-aware equal-basin estimate of the number of states per bin.

    cls: state of every settled run; strat: its stratum; population[k] = N_k, m[k] = settled runs
    of stratum k; state_bin[s] in 0..nb-1 (nb = outside the bins).
    For every sampled run i, x_i = sum over the other sampled runs j of its state of 1/pi_(j|i) is
    an unbiased estimate of c_s(i) - 1, whatever the strata the basin lies in. Under equal basins
    (c_s = c in the bin) c - 1 = E[x_i] for every run of every stratum, so
      c^ = 1 + sum_i x_i / n,   D^ = T^ / c^,   T^ = sum_i N_k(i)/m_k(i).
    run_weights="equal" averages the x_i with equal weights (the default: smallest variance when
    the fractions differ); "ht" with the design weights N_k/m_k, which makes D^ = T^^2/(T^ + 2 P^).
    With unequal basins the "ht" form estimates the Hill number (sum c)^2 / sum c^2 = D / (1 + CV^2)
    of the bin at every coverage (CV: coefficient of variation of the basin sizes over the bin's
    states); the "equal" form estimates the same if basin sizes do not depend on the stratum.

    abundant_hits=A (the abundance split, in the spirit of Chao & Lee's ACE): the states of a bin
    hit by >= A settled runs are counted as seen, one each, and taken out of T^, x and n; the
    remaining (rare) states, seen or not, get the equal-basin estimate of their own runs:
      D^ = d_abundant + T^_rare / c^_rare.
    A few huge basins then no longer set the basin size of the many small ones. The abundant
    states add no variance (they are counted, not estimated): the linearisation runs over the rare
    states only. A bin whose rare states were all hit once has D^ = inf (only bounded from below,
    as any bin without a repeat); a bin without rare states has D^ = d_abundant exactly."""
    strat = np.asarray(strat)
    cls = np.asarray(cls)
    n_cls = len(state_bin)
    other, same = run_other_weights(strat, population, m)
    k = len(other)
    key = cls * k + strat
    hk = np.bincount(key, minlength=n_cls * k).reshape(n_cls, k).astype(float)
    h = hk.sum(axis=1)
    v = np.ones(k) if run_weights == "equal" else other            # weight of a run of stratum k
    if run_weights not in ("equal", "ht"):
        raise ValueError(f"run_weights must be 'equal' or 'ht', got {run_weights!r}")
    if abundant_hits is not None and int(abundant_hits) < 2:
        raise ValueError(f"abundant_hits must be >= 2 (or None: no split), got {abundant_hits!r}")
    t_state = (hk * other[None, :]).sum(axis=1)              # HT configurations per state
    # per state: sum_i v_i x_i = sum_l v_l h_sl [(t_s - h_sl N_l/m_l) + (h_sl - 1)(N_l-1)/(m_l-1)]
    x_state = (v[None, :] * hk * ((t_state[:, None] - hk * other[None, :])
                                  + np.clip(hk - 1.0, 0, None) * same[None, :])).sum(axis=1)
    h_w = (hk * v[None, :]).sum(axis=1)                      # weighted runs per state
    sb = np.asarray(state_bin)
    abundant = (h >= abundant_hits) if abundant_hits is not None else np.zeros(n_cls, bool)
    inside = sb < nb
    rare = inside & ~abundant
    nbins = lambda v, use=rare: np.bincount(sb[use], weights=v[use], minlength=nb)[:nb]
    n = nbins(h_w)
    x = nbins(x_state)
    t = nbins(t_state)
    d = nbins(np.ones(n_cls), inside)                        # states seen (rare and abundant)
    d_ab = nbins(np.ones(n_cls), inside & abundant)
    d_rare = d - d_ab
    repeat = nbins((h >= 2).astype(float)) > 0               # a rare state hit twice
    out = DesignEstimate(*(np.zeros(nb) for _ in range(5)), first=nbins(t_state, inside), abundant=d_ab)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = 1.0 + x / np.where(n > 0, n, 1.0)
        est = d_ab + t / c
    # linearisation over observed rare states: D = d_ab + t / (1 + x/n),
    # z_s = dD/dt t_s + dD/dx x_s + dD/dn h_s
    with np.errstate(divide="ignore", invalid="ignore"):
        dt_ = 1.0 / c
        dx_ = -t / (c * c * np.where(n > 0, n, 1.0))
        dn_ = t * x / (c * c * np.where(n > 0, n, 1.0) ** 2)
    var = np.zeros(nb)
    for j in np.nonzero(repeat)[0]:
        sel = (sb == j) & rare
        z = dt_[j] * t_state[sel] + dx_[j] * x_state[sel] + dn_[j] * h_w[sel]
        var[j] = float(np.sum((z - z.mean()) ** 2)) * sel.sum() / max(sel.sum() - 1, 1)
    for j in range(nb):
        if d[j] == 0:
            continue
        out.basin[j] = c[j] if d_rare[j] > 0 else 0.0
        if d_rare[j] == 0:                     # every state of the bin counted
            out.est[j] = out.lo95[j] = out.hi95[j] = d[j]
            continue
        if not repeat[j]:
            out.est[j] = out.err[j] = out.hi95[j] = np.inf
            out.lo95[j] = d[j]
            continue
        out.est[j], out.err[j] = est[j], np.sqrt(var[j])
        extra = max(est[j] - d[j], 0.0)        # = D^_rare - d_rare
        if extra <= 1e-9 * max(est[j], 1.0) or var[j] <= 0:
            out.lo95[j] = out.hi95[j] = est[j]
        else:
            C = np.exp(1.96 * np.sqrt(np.log1p(var[j] / extra ** 2)))
            out.lo95[j], out.hi95[j] = d[j] + extra / C, d[j] + extra * C
    return out
