"""Synthetic campaign stores in the exact layout of docs/store-format.md (tests and benchmarks).

A synthetic campaign has a KNOWN answer: a "lattice" population of T configurations, each mapped
(many-to-one) to one of D distinct minima ("classes"); every class has a volume fraction phi_f and
a packing of N disks. Starts are drawn as a campaign draws them (stratified by height sum, without
replacement); the stored minimum of a start is its class's packing with every disk displaced by less
than 0.45 delta, so that minima of the same class are within delta of each other and the
deduplication must group them. Classes are built from independent ballistic-deposition packings
(looser than DEM minima, but non-overlapping): distinct classes are never within delta.

The stored phi of a minimum is its class's phi_f (assigned, not computed from the positions).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

UNITS = "length D (disk diameter), mass m (disk mass), g = 1, time tau = sqrt(D/g), force mg"


def ballistic_packings(n: int, n_disks: int = 20, width: float = 4.0, rng=None) -> np.ndarray:
    """(n, n_disks, 2) non-overlapping packings: disks dropped at uniform x stick where they land."""
    rng = np.random.default_rng(rng)
    x = rng.uniform(0.0, width, (n, n_disks))
    y = np.zeros((n, n_disks))
    for k in range(n_disks):
        yk = np.full(n, 0.5)
        if k:
            dx = x[:, :k] - x[:, k:k + 1]
            dx -= width * np.round(dx / width)
            land = np.where(np.abs(dx) < 1.0, y[:, :k] + np.sqrt(np.clip(1.0 - dx * dx, 0.0, None)), 0.0)
            yk = np.maximum(yk, land.max(axis=1))
        y[:, k] = yk
    return np.stack([x, y], axis=-1)


def jitter(positions, radius, width=4.0, rng=None):
    """Displace every disk by a uniform random vector of norm < radius (x re-wrapped)."""
    rng = np.random.default_rng(rng)
    p = np.array(positions, dtype=float, copy=True)
    r = radius * np.sqrt(rng.uniform(0, 1, p.shape[:-1]))
    t = rng.uniform(0, 2 * np.pi, p.shape[:-1])
    p[..., 0] = np.mod(p[..., 0] + r * np.cos(t), width)
    p[..., 1] += r * np.sin(t)
    return p


def phi_of_height_sum(s, n=20, resolution=5, width=4):
    """phi' of a lattice configuration with height sum S (architecture.md: h = 2<y>, y = 0.5 + j/K)."""
    h = 2.0 * (0.5 + np.asarray(s, float) / (resolution * n))
    return n * np.pi / 4.0 / (width * h)


@dataclass
class Population:
    """A synthetic many-to-one map from lattice configurations to minima."""
    height_sum: np.ndarray     # (T,) S of each configuration, sorted
    cls: np.ndarray            # (T,) class (minimum) of each configuration
    class_phi: np.ndarray      # (D,) phi_f of each class
    class_pos: np.ndarray      # (D, N, 2) packing of each class
    n: int = 20
    width: float = 4.0
    resolution: int = 5

    @property
    def n_classes(self):
        return len(self.class_phi)

    def true_counts(self, edges):
        """Number of distinct minima with phi_f in each bin [edges[k], edges[k+1])."""
        return np.histogram(self.class_phi, bins=edges)[0]


def make_population(counts_by_s: dict, class_sizes=(1, 2), size_probs=None, rng=None,
                    phi_mean=0.77, phi_sd=0.03, n=20, width=4.0, resolution=5, window=1):
    """Population with Omega_L(S) = counts_by_s[S]; consecutive (S-sorted, locally shuffled)
    configurations are grouped into classes of sizes drawn from `class_sizes` (a class may
    span neighbouring S values and therefore strata). phi_f of a class ~ N(phi_mean + slope, sd)
    where the slope makes looser starts end looser (as sedimentation does)."""
    rng = np.random.default_rng(rng)
    svals = np.array(sorted(counts_by_s), dtype=np.int64)
    hs = np.repeat(svals, [int(counts_by_s[s]) for s in svals])
    t = len(hs)
    # local shuffle: sort by S + uniform noise of `window` so classes mix neighbouring S
    hs = hs[np.argsort(hs + rng.uniform(0, window, t), kind="stable")]
    sizes = []
    tot = 0
    probs = None if size_probs is None else np.asarray(size_probs, float) / np.sum(size_probs)
    while tot < t:
        c = int(rng.choice(class_sizes, p=probs))
        c = min(c, t - tot)
        sizes.append(c)
        tot += c
    sizes = np.array(sizes)
    d = len(sizes)
    cls = np.repeat(np.arange(d), sizes)
    mean_s = np.bincount(cls, weights=hs) / sizes
    phil = phi_of_height_sum(mean_s, n, resolution, width)
    z = (phil - phil.mean()) / (phil.std() + 1e-12)
    class_phi = np.clip(phi_mean + 0.5 * phi_sd * z + phi_sd * rng.standard_normal(d), 0.6, 0.9)
    class_pos = ballistic_packings(d, n, width, rng)
    # each configuration is a row; reorder so rows are sorted by S (ties: class order)
    order = np.argsort(hs, kind="stable")
    return Population(hs[order], cls[order], class_phi, class_pos, n, width, resolution)


def stratified_sample(pop: Population, strata, n_per_stratum, rng=None):
    """Draw starts without replacement within strata [(s_lo, s_hi), ...]. Returns (rows, stratum)."""
    rng = np.random.default_rng(rng)
    rows, st = [], []
    for k, ((lo, hi), m) in enumerate(zip(strata, n_per_stratum)):
        members = np.nonzero((pop.height_sum >= lo) & (pop.height_sum <= hi))[0]
        pick = np.sort(rng.choice(members, size=int(m), replace=False))
        rows.append(pick)
        st.append(np.full(len(pick), k))
    return np.concatenate(rows), np.concatenate(st)


def write_store(path, *, lattice_counts: dict, strata, n_starts, population, start_rows, start_stratum,
                start_pos, results: dict, n=20, width=4.0, resolution=5, complete=True,
                campaign_id="synthetic", job_toml="# synthetic store\n", tau=0.7, floor_rows=2):
    """Write a store in format version 1.

    results: {mu: dict(start_id, status, phi, positions[, angles, ...])}; `planned` may be given
    in the dict (default: the number of starts)."""
    import h5py
    svals = np.array(sorted(lattice_counts), dtype=np.int64)
    cnt = [int(lattice_counts[s]) for s in svals]
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    str_dt = h5py.string_dtype()
    with h5py.File(path, "w") as f:
        f.attrs["format"] = "rvlp-store"
        f.attrs["format_version"] = 1
        f.attrs["units"] = UNITS
        f.attrs["software_version"] = "synthetic"
        f.attrs["git_revision"] = "synthetic"
        f.attrs["job_toml"] = job_toml
        f.attrs["campaign_id"] = campaign_id
        f.attrs["complete"] = bool(complete)
        g = f.create_group("lattice")
        for k, v in dict(n=n, resolution=resolution, tau=tau, width=int(width),
                         floor_rows=floor_rows).items():
            g.attrs[k] = v
        g.attrs["total"] = str(sum(cnt))
        g["height_sum"] = svals
        g["phi"] = phi_of_height_sum(svals, n, resolution, width)
        g["count"] = np.array(cnt, dtype=np.float64)
        g.create_dataset("count_exact", data=[str(c) for c in cnt], dtype=str_dt)
        g = f.create_group("design")
        g.attrs["kind"] = "stratified-height-sum"
        g.attrs["seed"] = 1
        g.attrs["replacement"] = False
        k = len(strata)
        pop = [sum(lattice_counts[s] for s in svals if lo <= s <= hi) for lo, hi in strata]
        g["stratum"] = np.arange(k, dtype=np.int64)
        g["s_lo"] = np.array([lo for lo, _ in strata], dtype=np.int64)
        g["s_hi"] = np.array([hi for _, hi in strata], dtype=np.int64)
        g["n_starts"] = np.asarray(n_starts, dtype=np.int64)
        g["population"] = np.array(pop, dtype=np.float64)
        g.create_dataset("population_exact", data=[str(int(p)) for p in pop], dtype=str_dt)
        g = f.create_group("starts")
        s = len(start_rows)
        hs = population.height_sum[start_rows] if population is not None else np.asarray(start_rows)
        g["start_id"] = np.arange(s, dtype=np.int64)
        g["stratum"] = np.asarray(start_stratum, dtype=np.int64)
        g.create_dataset("lattice_rank", data=[str(int(r)) for r in start_rows], dtype=str_dt)
        g["height_sum"] = np.asarray(hs, dtype=np.int64)
        g["phi_lattice"] = phi_of_height_sum(hs, n, resolution, width)
        g["positions"] = np.asarray(start_pos, dtype=np.float64)
        g = f.create_group("dem")
        for key, v in dict(kn=2e5, kt_over_kn=2 / 7, gamma_n=50.0, gamma_t=0.0, law="hooke",
                           dt=1e-4, width=float(width), moment_of_inertia=0.125).items():
            g.attrs[key] = v
        g = f.create_group("results")
        for mu, r in results.items():
            rg = g.create_group("mu_" + repr(float(mu)))
            rg.attrs["mu"] = float(mu)
            rg.attrs["planned"] = int(r.get("planned", s))
            sid = np.asarray(r["start_id"], dtype=np.int64)
            m = len(sid)
            rg["start_id"] = sid
            rg["status"] = np.asarray(r["status"], dtype=np.int8)
            rg["status"].attrs["status_names"] = "0 settled, 1 step_limit, 2 unstable"
            rg["phi"] = np.asarray(r["phi"], dtype=np.float64)
            rg["phi_lattice"] = phi_of_height_sum(np.asarray(hs)[sid], n, resolution, width) if m else np.zeros(0)
            rg["positions"] = np.asarray(r["positions"], dtype=np.float64).reshape(m, n, 2)
            rg["angles"] = np.zeros((m, n))
            for key in ("steps",):
                rg[key] = np.full(m, 1000, dtype=np.int64)
            for key in ("sim_time", "wall_time", "mu_min", "coordination", "max_force_residual",
                        "sliding_fraction"):
                rg[key] = np.asarray(r.get(key, np.zeros(m)), dtype=np.float64)
    return path


def synthetic_campaign(path, *, counts_by_s=None, strata=None, n_per_stratum=None, mus=(0.5,),
                       class_sizes=(1, 2), size_probs=None, unsettled=0.0, keep_fraction=1.0,
                       complete=True, seed=0, jitter_radius=0.09, phi_mean=None, window=1):
    """Write a whole synthetic campaign store; return (path, {mu: Population}, rows, strata).

    For each mu an independent population map (phi_mean shifted with mu, as friction loosens
    packs). `unsettled` is the fraction of runs marked step_limit/unstable (at random);
    `keep_fraction` < 1 stores only that fraction of the runs (a partial campaign)."""
    rng = np.random.default_rng(seed)
    if counts_by_s is None:
        # S = sum of rows j; S in [260, 340] puts phi' in [0.50, 0.59] (lattice states are loose)
        svals = np.arange(260, 341, 4)
        counts_by_s = {int(s): int(round(400 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 5 for s in svals}
    svals = sorted(counts_by_s)
    if strata is None:
        strata = [(svals[i], svals[min(i + 2, len(svals) - 1)]) for i in range(0, len(svals), 3)]
    if n_per_stratum is None:
        n_per_stratum = [max(2, int(0.3 * sum(counts_by_s[s] for s in svals if lo <= s <= hi)))
                         for lo, hi in strata]
    pops = {}
    first = None
    results = {}
    for t, mu in enumerate(mus):
        pm = (0.80 - 0.03 * np.log10(1 + 10 * mu)) if phi_mean is None else phi_mean
        pop = make_population(counts_by_s, class_sizes, size_probs, rng, phi_mean=pm, window=window)
        pops[mu] = pop
        if first is None:
            first = pop
            rows, st = stratified_sample(pop, strata, n_per_stratum, rng)
            start_pos = np.zeros((len(rows), pop.n, 2))
            start_pos[..., 0] = rng.uniform(0, pop.width, start_pos.shape[:2])
            start_pos[..., 1] = 0.5 + rng.uniform(0, 6, start_pos.shape[:2])
        # the same lattice configurations (rows, by S) are the starts for every mu: the
        # populations share height_sum (same counts_by_s), so row r is the same configuration
        c = pop.cls[rows]
        pos = jitter(pop.class_pos[c], jitter_radius, pop.width, rng)
        status = np.zeros(len(rows), dtype=np.int8)
        bad = rng.uniform(size=len(rows)) < unsettled
        status[bad] = rng.choice([1, 2], size=int(bad.sum()))
        phi = pop.class_phi[c].copy()
        phi[status == 2] = np.nan
        sid = np.arange(len(rows))
        keep = rng.uniform(size=len(rows)) < keep_fraction
        perm = rng.permutation(int(keep.sum()))          # rows in no particular order
        results[mu] = dict(start_id=sid[keep][perm], status=status[keep][perm], phi=phi[keep][perm],
                           positions=pos[keep][perm], planned=len(rows),
                           coordination=np.full(int(keep.sum()), 3.0))
    write_store(path, lattice_counts=counts_by_s, strata=strata, n_starts=n_per_stratum,
                population=first, start_rows=rows, start_stratum=st, start_pos=start_pos,
                results=results, complete=complete)
    return path, pops, rows, strata


def transition_store(path, *, populations, runs, mu=1.0, job_toml="# synthetic store\n", seed=0,
                     jitter_radius=0.09, n=20, width=4.0, mus=None):
    """A store whose transitions are given run by run (the planner's tests); `mus`: the same runs
    stored for each of these mu (default: mu alone).

    Stratum k holds `populations[k]` configurations (all at height sum 260 + 4k) and one start per
    entry of `runs[k]`, a list of (phi, state): the settled run ends in minimum `state` (any
    hashable; runs of one state are jittered copies of one packing, so the deduplication joins
    them) with volume fraction phi; phi None marks an unsettled run (status step_limit)."""
    rng = np.random.default_rng(seed)
    labels = sorted({s for rk in runs for phi, s in rk if phi is not None}, key=repr)
    packing = dict(zip(labels, ballistic_packings(len(labels), n, width, rng)))
    heights = [260 + 4 * k for k in range(len(runs))]
    rows, strata, status, phi, pos = [], [], [], [], []
    for k, rk in enumerate(runs):
        for p, s in rk:
            rows.append(heights[k])
            strata.append(k)
            status.append(0 if p is not None else 1)
            phi.append(np.nan if p is None else float(p))
            pos.append(jitter(packing[s], jitter_radius, width, rng) if p is not None else np.zeros((n, 2)))
    m = len(rows)
    start_pos = np.zeros((m, n, 2))
    start_pos[..., 0] = rng.uniform(0, width, (m, n))
    start_pos[..., 1] = 0.5 + rng.uniform(0, 6, (m, n))
    perm = rng.permutation(m)                      # rows in no particular order
    results = {x: dict(start_id=np.arange(m)[perm], status=np.asarray(status)[perm],
                       phi=np.asarray(phi)[perm], positions=np.asarray(pos)[perm], planned=m)
               for x in (mus or (mu,))}
    return write_store(path, lattice_counts=dict(zip(heights, (int(p) for p in populations))),
                       strata=[(h, h) for h in heights], n_starts=[len(rk) for rk in runs], population=None,
                       start_rows=rows, start_stratum=strata, start_pos=start_pos, results=results,
                       n=n, width=width, job_toml=job_toml)


def omega_runs(s_of_phi, edges, *, basin=4, n_strata=8, starts_per_stratum=None, fraction=0.25,
               extra_phi=(), extra_basin=None, seed=0):
    """Runs per stratum (for `transition_store`) from a population with a KNOWN Omega(phi).

    Bin b holds round(exp(S(centre_b))) states (S = `s_of_phi`, so S = 0 is one state per bin),
    each at a uniform phi inside its bin, plus one state at every phi of `extra_phi` (isolated
    loose minima, `extra_basin` configurations each, default `basin`). Every state has `basin`
    lattice configurations, each in a random stratum (strata
    of unequal size: weights 1 ... n_strata), so basins straddle strata and the equal-basin ansatz
    holds exactly. Every stratum gets the same number of starts (the campaign's equal allocation;
    default `fraction` of the mean stratum), capped by its size, drawn without replacement.
    Returns (populations, runs, true states per bin)."""
    rng = np.random.default_rng(seed)
    edges = np.asarray(edges, float)
    centers = 0.5 * (edges[1:] + edges[:-1])
    with np.errstate(over="ignore"):
        per_bin = np.round(np.exp(np.asarray(s_of_phi(centers), float))).astype(np.int64)
    phis = [rng.uniform(edges[b], edges[b + 1], n) for b, n in enumerate(per_bin)]
    phis = np.concatenate(phis + [np.asarray(extra_phi, float)])
    n_states = len(phis)
    weights = np.arange(1, n_strata + 1, dtype=float)
    sizes = np.full(n_states, basin)
    sizes[n_states - len(extra_phi):] = basin if extra_basin is None else extra_basin
    config_state = np.repeat(np.arange(n_states), sizes)
    config_stratum = rng.choice(n_strata, size=len(config_state), p=weights / weights.sum())
    populations = np.bincount(config_stratum, minlength=n_strata)
    m = int(round(fraction * populations.mean())) if starts_per_stratum is None else int(starts_per_stratum)
    runs = []
    for k in range(n_strata):
        members = np.flatnonzero(config_stratum == k)
        pick = rng.choice(members, size=min(m, len(members)), replace=False)
        runs.append([(float(phis[config_state[i]]), int(config_state[i])) for i in pick])
    truth = np.histogram(phis, bins=edges)[0]
    return populations, runs, truth
