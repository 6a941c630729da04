"""The sampling planner (`rvlp-analyze plan`): where new starts of a campaign buy the most.

Method (docs/analysis.md, "The sampling planner"). For every friction coefficient and phi bin b the
store gives the settled runs n_b, the design estimate D^_b of the number of states and, per
stratum k, the measured transition P_mu(k -> b) = (runs of stratum k whose state lies in b) /
(runs of stratum k, settled or not). A new start in stratum k adds P_mu(k -> b) expected runs to
bin b. Planning model: equal basins in a bin, spread over the strata like the bin's
configurations; then the expected coincident pairs of the bin are n_b^2 / (2 D_b) whatever strata
the runs come from, and the relative variance of D^_b is about one over them (Poisson pairs).
The planner minimises

    F(a) = sum over the target (mu, bin) of 2 D_b / (n_b + sum_k a_k P_mu(k -> b))^2

over the integer allocation a (sum a_k = starts, 0 <= a_k <= population_k - n_starts_k): convex,
solved by greedy marginal steps of decreasing size, then pairwise exchanges until none improves.
A bin without a repeat has D^ = inf; it is planned with D_b = max(d_b, n_b (n_b - 1)/6, T^_b / c^),
with T^_b its Horvitz-Thompson number of configurations and c^ the design estimate's basin size of
the nearest bin (in phi) that has a repeat (1 if none has): the basin size varies smoothly with phi,
and n (n - 1)/6 is the 95 % lower limit its n_b runs without a repeat set. Bins without runs carry
no transition and cannot be planned for.

The budget counts sedimentations: the new starts (budget // the number of mu they are sedimented
at) are sedimented at every mu of the job, or, with `mus`, only at those (a table entry of
design.extensions, docs/campaign.md).
"""
from __future__ import annotations

import json
import math
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from .entropy import PEAK_HALF_WIDTH, estimate_series, peak_location
from .errors import AnalysisError
from .omega import estimate_omega
from .store import Store, job_mus_of

TARGETS = ("loose", "peak", "all")
MAX_BUDGET = 1_000_000   # the campaign's own limit of starts (rvlp_hpc.lattice.sampling.MAX_STARTS)


@dataclass
class MuPlan:
    """The planning quantities of one friction coefficient, per phi bin."""
    mu: float
    centers: np.ndarray        # bin centres
    n_runs: np.ndarray         # settled runs per bin now
    states: np.ndarray         # D_b the plan assumes (design estimate, or the no-repeat value)
    two_sided: np.ndarray      # bool: the bin's design estimate has a two-sided interval (a repeat)
    target: np.ndarray         # bool: the bin is in the objective
    gain: np.ndarray           # (K, bins): expected settled runs in the bin per new start of stratum k
    phi_peak: float            # maximum of the measured S (nan: no bin with a repeat)


@dataclass
class Plan:
    budget: int                # sedimentations
    target: str
    allocation: np.ndarray     # (K,) new starts per stratum
    capacity: np.ndarray       # (K,) configurations of each stratum not yet drawn
    per_mu: list               # MuPlan per mu
    objective_before: float
    objective_after: float
    notes: list = field(default_factory=list)
    only_mu: list = None       # the mu the new starts are sedimented at; None: every mu of the job

    def added_runs(self, mp: MuPlan) -> np.ndarray:
        return self.allocation @ mp.gain


def peak_contenders(lo95, hi95):
    """Bins that could hold the maximum of S: a two-sided 95 % interval whose upper end reaches the
    largest lower end of any bin. The bootstrap of phi_rlp jumps to such a bin wherever it lies (at
    low mu a bin 0.05 below the window, resolved by a few dozen runs, widened the interval to 0.05),
    so a plan that sharpens the maximum must serve it too."""
    lo, hi = np.asarray(lo95, float), np.asarray(hi95, float)
    two_sided = np.isfinite(lo) & np.isfinite(hi) & (lo > 0)
    if not two_sided.any():
        return np.zeros(len(lo), bool)
    return two_sided & (hi >= lo[two_sided].max())


def target_bins(mp_centers, n_runs, phi_peak, target, contenders=None):
    """Which bins the objective counts: `all` every bin with runs, `peak` those within the peak
    window of the maximum of S and the `contenders` (bins elsewhere that could hold the maximum),
    `loose` those looser than the maximum (every occupied bin if the maximum is not located)."""
    occupied = n_runs > 0
    if target == "all":
        return occupied
    if not np.isfinite(phi_peak):
        if target == "peak":
            return np.zeros_like(occupied)
        return occupied
    if target == "peak":
        rivals = np.zeros_like(occupied) if contenders is None else np.asarray(contenders, bool)
        return occupied & ((np.abs(mp_centers - phi_peak) <= PEAK_HALF_WIDTH + 1e-12) | rivals)
    # the loose end starts below the peak's window (a flat top must not count as "loose")
    return occupied & (mp_centers < phi_peak - PEAK_HALF_WIDTH - 1e-12)


def planning_states(centers, design, basin, first, n_runs, n_obs):
    """D_b of the plan: the design estimate where a state was hit twice; elsewhere
    max(d, n (n - 1)/6, T^ / c^ of the nearest bin with a repeat) (see the module docstring)."""
    finite = np.isfinite(design) & (design > 0)
    if finite.any():
        near = np.flatnonzero(finite)[np.argmin(np.abs(centers[:, None] - centers[finite][None, :]), axis=1)]
        c = basin[near]
    else:
        c = np.ones(len(centers))
    guess = np.maximum.reduce([n_obs, n_runs * (n_runs - 1.0) / 6.0, first / c])
    return np.where(finite, design, guess), finite


def mu_plan(store: Store, mu: float, target: str, bin_width: float) -> MuPlan:
    # the single-linkage comparison count plays no part in a plan (~30 min per mu at 6.5e5 minima)
    est = estimate_omega(store, mu, bin_width=bin_width, n_boot=1, single_linkage_check=False)
    s, s_err, _, _ = estimate_series(est, "design")
    phi_peak = peak_location(est.centers, s, s_err) if np.isfinite(s).any() else float("nan")
    n = est.n_runs.astype(float)
    states, two_sided = planning_states(est.centers, est.design, est.design_basin, est.first, n,
                                        est.n_obs.astype(float))
    runs = est.stratum_runs.astype(float)
    gain = np.where(runs[:, None] > 0, est.transition / np.where(runs > 0, runs, 1.0)[:, None], 0.0)
    rivals = peak_contenders(est.design_lo95, est.design_hi95)
    return MuPlan(mu, est.centers, n, states, two_sided,
                  target_bins(est.centers, n, phi_peak, target, rivals), gain, phi_peak)


# -- the optimisation ------------------------------------------------------------------------------
def objective(a, gain, n, states):
    """F(a) = sum_t 2 D_t / (n_t + (a @ gain)_t)^2 over the columns t of `gain` (targets, n_t > 0)."""
    x = n + np.asarray(a, float) @ gain
    return float(np.sum(2.0 * states / (x * x)))


def solve(gain, n, states, capacity, budget):
    """Integer allocation minimising `objective` with sum a = budget (or less, if the strata that
    reach a target hold fewer configurations), 0 <= a <= capacity. gain: (K, T), n, states: (T,)."""
    gain, n, states = (np.asarray(v, float) for v in (gain, n, states))
    capacity = np.asarray(capacity, np.int64)
    useful = (gain > 0).any(axis=1) & (capacity > 0)
    budget = int(min(budget, capacity[useful].sum()))
    a = np.zeros(len(capacity), np.int64)
    if budget == 0:
        return a
    # greedy marginal steps of decreasing size: each puts `step` starts where F drops the most
    step = max(1, budget // 256)
    left = budget
    while left > 0:
        step = min(step, left)
        best, best_f = -1, np.inf
        for k in np.flatnonzero(useful & (capacity - a >= step)):
            a[k] += step
            f = objective(a, gain, n, states)
            a[k] -= step
            if f < best_f:
                best, best_f = k, f
        if best < 0:            # no stratum has room for a whole step: smaller steps
            step = max(1, step // 2)
            continue
        a[best] += step
        left -= step
    # pairwise exchanges (move `step` starts from k to l) until none improves, finer and finer
    step = max(1, budget // 64)
    f = objective(a, gain, n, states)
    while True:
        improved = False
        for k in np.flatnonzero(a >= step):
            for l_ in np.flatnonzero(useful & (capacity - a >= step)):
                if l_ == k:
                    continue
                a[k] -= step
                a[l_] += step
                g = objective(a, gain, n, states)
                if g < f * (1 - 1e-12):
                    f, improved = g, True
                    break
                a[k] += step
                a[l_] -= step
        if not improved:
            if step == 1:
                return a
            step = max(1, step // 2)


def plan_allocation(store: Store, budget: int, *, target: str = "loose", mus=None,
                    bin_width: float = 0.01) -> Plan:
    """The allocation of `budget` new sedimentations: starts sedimented at every mu of the job, or
    with `mus` only at those (and planned for their bins alone)."""
    if target not in TARGETS:
        raise AnalysisError(f"--target must be one of {', '.join(TARGETS)}, got {target!r}")
    job_mus = job_mus_of(store.job_toml) or list(store.mus)     # where a plain extension is sedimented
    only = None if not mus else list(dict.fromkeys(float(m) for m in mus))   # a repeated --mu counts once
    for m in only or ():
        if m not in store.results:
            raise AnalysisError(f"store has no results for mu = {m:g} (has {', '.join(f'{x:g}' for x in store.mus)})")
    if only is not None and set(only) == set(job_mus):
        only = None                   # every mu of the job: a plain extension
    mus = store.mus if only is None else only
    per_start = len(job_mus) if only is None else len(only)       # sedimentations per new start
    starts = budget // per_start
    if starts == 0:
        raise AnalysisError(f"--budget {budget:,} sedimentations is less than one new start: each is sedimented "
                            f"at {per_start} mu")
    d = store.design
    capacity = (np.rint(d.population).astype(np.int64) - d.n_starts).clip(0)
    starts_now = int(d.n_starts.sum())
    if starts_now + starts > MAX_BUDGET:
        raise AnalysisError(f"--budget {budget:,} ({starts:,} new starts) would bring the campaign to "
                            f"{starts_now + starts:,} starts, above the campaign's maximum of {MAX_BUDGET:,}")
    if starts > capacity.sum():
        raise AnalysisError(f"--budget {budget:,} ({starts:,} new starts) exceeds the {int(capacity.sum()):,} "
                            "lattice configurations not yet drawn")
    per_mu = [mu_plan(store, m, target, bin_width) for m in mus]
    notes = []
    for mp in per_mu:
        if target == "peak" and not np.isfinite(mp.phi_peak):
            raise AnalysisError(f"--target peak: mu = {mp.mu:g} has no bin with a repeated state, so the maximum of S is not "
                                "located; plan with --target loose or all")
        unreachable = mp.target & ~(mp.gain > 0).any(axis=0)
        if unreachable.any():
            notes.append(f"mu = {mp.mu:g}: {int(unreachable.sum())} target bins hold only runs of strata "
                         "without room for more starts")
    gain = np.concatenate([mp.gain[:, mp.target] for mp in per_mu], axis=1)
    n = np.concatenate([mp.n_runs[mp.target] for mp in per_mu])
    states = np.concatenate([mp.states[mp.target] for mp in per_mu])
    if gain.shape[1] == 0 or not ((gain > 0).any(axis=1) & (capacity > 0)).any():
        raise AnalysisError(f"no stratum with configurations left to draw has runs in the {target} bins "
                            f"of mu = {', '.join(f'{m:g}' for m in mus)}: nothing to plan")
    a = solve(gain, n, states, capacity, starts)
    if a.sum() < starts:
        notes.append(f"only {int(a.sum()):,} of the {starts:,} starts are placed: the strata whose runs "
                     f"reach the {target} bins hold no more configurations")
    if budget % per_start:
        notes.append(f"{budget % per_start} of the {budget:,} sedimentations are left over (a new start is "
                     f"sedimented at {per_start} mu)")
    return Plan(budget, target, a, capacity, per_mu, objective(np.zeros_like(a), gain, n, states),
                objective(a, gain, n, states), notes, only)


# -- the job file of the extension ---------------------------------------------------------------
def _toml_value(v, key):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)         # a TOML basic string (same escapes)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x, key) for x in v) + "]"
    if isinstance(v, dict):            # an inline table (a design.extensions entry restricted to some mu)
        return "{ " + ", ".join(f"{k} = {_toml_value(x, f'{key}.{k}')}" for k, x in v.items()) + " }"
    raise AnalysisError(f"store job_toml: {key} holds a {type(v).__name__}, which the planner cannot rewrite")


def extension_job(store: Store, plan: Plan, header=()) -> str:
    """The store's job with the plan appended to design.extensions (TOML text): a list of new starts
    per stratum, or the table {starts = [...], mu = [...]} when they are sedimented at some mu only."""
    try:
        job = tomllib.loads(store.job_toml)
    except tomllib.TOMLDecodeError as exc:
        raise AnalysisError(f"store job_toml is not valid TOML ({exc}): cannot write an extension") from None
    if not isinstance(job.get("design"), dict) or not isinstance(job.get("run"), dict) or "dem" not in job:
        raise AnalysisError("store job_toml is not a campaign job file (no [run], [design] or [dem] table): "
                            "cannot write an extension")
    ext = job["design"].get("extensions", [])
    if not isinstance(ext, list):
        raise AnalysisError("store job_toml: design.extensions is not a list")
    added = [int(x) for x in plan.allocation]
    entry = added if plan.only_mu is None else {"starts": added, "mu": [float(m) for m in plan.only_mu]}
    job["design"]["extensions"] = ext + [entry]
    lines = [f"# {h}" for h in header]
    for table, keys in job.items():
        if not isinstance(keys, dict):
            raise AnalysisError(f"store job_toml: {table} is not a table")
        lines.append(f"\n[{table}]")
        lines += [f"{k} = {_toml_value(v, f'{table}.{k}')}" for k, v in keys.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def describe(store: Store, plan: Plan) -> list[str]:
    """The plan in lines of text: the allocation per stratum, then per mu the target bins before and
    after (runs, expected coincident pairs, relative error of D ~ 1/sqrt(pairs))."""
    d = store.design
    lat = store.lattice
    phi_of = lambda s: float(np.interp(s, lat.height_sum, lat.phi))
    where = "every mu of the job" if plan.only_mu is None else \
        "mu = " + ", ".join(f"{m:g}" for m in plan.only_mu) + " only"
    out = [f"plan: {int(plan.allocation.sum()):,} new starts, sedimented at {where} ({plan.target} bins of mu = "
           f"{', '.join(f'{mp.mu:g}' for mp in plan.per_mu)}); objective sum 1/pairs "
           f"{plan.objective_before:.4g} -> {plan.objective_after:.4g}",
           "stratum  phi' range       population    starts  new"]
    for k in np.flatnonzero(plan.allocation):
        out.append(f"{k:7d}  {phi_of(d.s_hi[k]):.4f}-{phi_of(d.s_lo[k]):.4f}  {d.population[k]:12.6g}  "
                   f"{int(d.n_starts[k]):6d}  {int(plan.allocation[k]):6d}")
    for mp in plan.per_mu:
        peak = "not located" if not np.isfinite(mp.phi_peak) else f"{mp.phi_peak:.4f}"
        out.append(f"mu = {mp.mu:g} (max of S at {peak}): phi  runs -> expected  pairs -> expected  "
                   f"rel. error -> expected")
        added = plan.added_runs(mp)
        for b in np.flatnonzero(mp.target):
            p0 = mp.n_runs[b] ** 2 / (2 * mp.states[b])
            p1 = (mp.n_runs[b] + added[b]) ** 2 / (2 * mp.states[b])
            out.append(f"  {mp.centers[b]:.3f}  {int(mp.n_runs[b])} -> {mp.n_runs[b] + added[b]:.1f}  "
                       f"{p0:.2f}{'' if mp.two_sided[b] else ' (no repeat)'} -> {p1:.2f}  "
                       f"{1 / math.sqrt(p0):.2f} -> {1 / math.sqrt(p1):.2f}")
    return out + [f"note: {n}" for n in plan.notes]


def check_output(path, force, flag="--out", suffix=".toml"):
    """Refuse an output path before any work: another ending than `suffix`, a directory, a missing
    or unwritable parent, an existing file without --force."""
    if not path.lower().endswith(suffix):
        raise AnalysisError(f"{flag} {path}: the file must end in {suffix}")
    if os.path.isdir(path):
        raise AnalysisError(f"{flag} {path} is a directory")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise AnalysisError(f"{flag} {path}: its directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise AnalysisError(f"{flag} {path}: its directory {parent} is not writable")
    if os.path.lexists(path) and not force:
        raise AnalysisError(f"{flag} {path} exists (use --force to replace it)")


def write_text_atomic(path, text):
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise AnalysisError(f"--out {path}: cannot write it ({exc.strerror})") from None


def plan_figure(path, store: Store, plan: Plan):
    """Left: the planning model's relative error of D per target bin, now (open) and expected after
    the extension (filled), per mu; right: starts per stratum now and the new ones, against phi'."""
    from .figures import _save, plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11.0, 4.2))
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(plan.per_mu), 1)))
    for c, mp in zip(colors, plan.per_mu):
        t = mp.target
        before = np.sqrt(2 * mp.states[t]) / mp.n_runs[t]
        after = np.sqrt(2 * mp.states[t]) / (mp.n_runs[t] + plan.added_runs(mp)[t])
        ax.semilogy(mp.centers[t], before, "o", mfc="none", color=c, ms=5)
        ax.semilogy(mp.centers[t], after, "o", color=c, ms=4, label=rf"$\mu$ = {mp.mu:g}")
        one_sided = t & ~mp.two_sided
        if one_sided.any():
            ax.semilogy(mp.centers[one_sided], np.sqrt(2 * mp.states[one_sided]) / mp.n_runs[one_sided], "x",
                        color=c, ms=7)
        if np.isfinite(mp.phi_peak):
            ax.axvline(mp.phi_peak, color=c, lw=0.7, ls=":")
    ax.set_xlabel(r"$\phi$ (bin centre)")
    ax.set_ylabel(r"relative error of $\hat D$ $\approx 1/\sqrt{\mathrm{pairs}}$")
    ax.set_title(f"target bins ({plan.target}): open = now, filled = after;\nx = no repeat yet "
                 "(only a lower limit); dotted = max of S", fontsize=9)
    ax.legend(fontsize=8)
    lat = store.lattice
    d = store.design
    centre = np.interp(0.5 * (d.s_lo + d.s_hi), lat.height_sum, lat.phi)
    w = 0.8 * np.min(np.abs(np.diff(centre))) if len(centre) > 1 else 0.01
    bx.bar(centre, d.n_starts, width=w, color="0.75", label="starts now")
    bx.bar(centre, plan.allocation, width=w, bottom=d.n_starts, color="C3", label=f"new ({int(plan.allocation.sum()):,}"
           + (")" if plan.only_mu is None else f", at mu = {', '.join(f'{m:g}' for m in plan.only_mu)} only)"))
    bx.set_xlabel(r"$\phi'$ of the stratum (lattice)")
    bx.set_ylabel("starts per stratum")
    bx.set_title(f"objective (sum of squared relative errors) {plan.objective_before:.3g} -> "
                 f"{plan.objective_after:.3g}", fontsize=9)
    bx.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)
