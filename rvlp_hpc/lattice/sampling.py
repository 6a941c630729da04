"""Exact uniform sampling by unranking: a bijection between [0, total) and stable configurations.

The order is the depth-first order of the transfer graph: rows from the floor up, and within one
row the allowed row patterns in a fixed order (number of disks, then mask) in the frame of the
canonical (rotation-reduced) boundary state. Unranking walks down, subtracting the subtree counts of
the patterns it skips; ranking adds them up. Restricted to one height sum S, the subtree counts
are the coefficients of the subtree histograms instead (stratified sampling).
"""
from __future__ import annotations

import numpy as np

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice.counting import _transfer
from rvlp_hpc.lattice.model import LatticeModel, rotate, rows_to_sites, sites_to_rows

# Starts held in memory at once (`lattice sample`, a campaign's design): measured at N = 20,
# 10^6 starts take 180 s and 2.1 GB resident (and 360 MB on disk); more are refused up front.
MAX_STARTS = 1_000_000


class Sampler:
    """Exact ranking and unranking of the stable configurations of `model`."""

    def __init__(self, model: LatticeModel, engine: str = "auto"):
        self.model = model
        self._tr = _transfer(model, engine)
        self.total = int(self._tr.total(self._tr.empty, model.n, 0))
        poly = self._tr.poly(self._tr.empty, model.n, 0)
        self._hist = {s: int(c) for s, c in enumerate(poly) if c}
        # Compiled tables with exact two-limb counts: unranking in Numba (else Python ints).
        tables = getattr(self._tr, "sampling_tables", None)
        self._tables = tables() if tables else None
        self._maxrows = model.floor_rows + model.n * model.resolution + 1

    @property
    def compiled(self) -> bool:
        """True if (un)ranking runs in compiled code (counts below 2^124)."""
        return self._tables is not None

    def unrank_many(self, ranks, height_sum=None) -> np.ndarray:
        """(m, n, 2) sites of many ranks at once (in one S if `height_sum` is given)."""
        pop = self.total if height_sum is None else self.count_height_sum(height_sum)
        if isinstance(ranks, np.ndarray) and ranks.dtype.kind in "iu" and self._tables is not None:
            ranks = ranks.astype(np.int64).reshape(-1)
            bad = (ranks < 0) | (ranks >= pop)
            if bad.any():
                raise UserError(f"lattice: rank {int(ranks[bad][0])} outside [0, {pop})")
            limbs = np.stack([ranks & (2**62 - 1), ranks >> 62], axis=1)
        else:
            ranks = [int(r) for r in ranks]
            for r in ranks:
                if not 0 <= r < pop:
                    raise UserError(f"lattice: rank {r} outside [0, {pop})")
            limbs = np.array([(r & (2**62 - 1), r >> 62) for r in ranks],
                             dtype=np.int64).reshape(-1, 2)
        if self._tables is None:
            if height_sum is None:
                return np.stack([self._walk(r, None) for r in ranks]) if ranks else \
                    np.zeros((0, self.model.n, 2), np.int64)
            return np.stack([self._walk(r, int(height_sum)) for r in ranks]) if ranks else \
                np.zeros((0, self.model.n, 2), np.int64)
        from rvlp_hpc.lattice.kernels import unrank_many
        out = np.zeros((len(ranks), self.model.n, 2), dtype=np.int64)
        tgt = np.full(len(ranks), -1 if height_sum is None else int(height_sum), dtype=np.int64)
        err = unrank_many(limbs, tgt, self.model.n, self.model.columns,
                          self._maxrows, *self._tables, out)
        if err:  # pragma: no cover - the counts guarantee a path
            raise AssertionError(f"compiled unrank failed at rank {int(ranks[err - 1])}")
        return out

    # -- whole population ------------------------------------------------------------------------
    def count_height_sum(self, height_sum: int) -> int:
        """Ω_L(S)."""
        return self._hist.get(int(height_sum), 0)

    def unrank(self, rank: int) -> np.ndarray:
        rank = int(rank)
        if not 0 <= rank < self.total:
            raise UserError(f"lattice: rank {rank} outside [0, {self.total})")
        if self._tables is not None:
            return self.unrank_many([rank])[0]
        return self._walk(rank, None)

    def unrank_in_height_sum(self, height_sum: int, rank: int) -> np.ndarray:
        """The configuration of rank `rank` among those with Σ j = height_sum."""
        rank, height_sum = int(rank), int(height_sum)
        pop = self.count_height_sum(height_sum)
        if not 0 <= rank < pop:
            raise UserError(f"lattice: rank {rank} outside [0, {pop}) for height sum {height_sum}")
        if self._tables is not None:
            return self.unrank_many([rank], height_sum)[0]
        return self._walk(rank, height_sum)

    def _walk(self, rank: int, target):
        tr, m = self._tr, self.model
        w = m.columns
        state, r, jc, t, rows = tr.empty, m.n, 0, 0, []
        e = target
        while r > 0:
            jn = min(jc + 1, m.floor_rows)
            for p, child, dt, d in tr.children(state, r, jc):
                if e is None:
                    c = tr.total(child, r - d, jn)
                else:
                    c = tr.coefficient(child, r - d, jn, e - (r - d))
                if rank < c:
                    break
                rank -= c
            else:  # pragma: no cover - the counts guarantee a child is found
                raise AssertionError("unrank fell off the transfer graph")
            rows.append(rotate(p, -t, w))
            if e is not None:
                e -= r - d
            state, r, jc, t = child, r - d, jn, (t + dt) % w
        return rows_to_sites(rows)

    def rank(self, sites) -> int:
        """Inverse of :meth:`unrank`; UserError if `sites` is not a stable configuration."""
        return self._rank(sites, False)

    def rank_in_height_sum(self, sites) -> int:
        """Inverse of :meth:`unrank_in_height_sum` (its S is that of `sites`)."""
        return self._rank(sites, True)

    def _rank(self, sites, within_s: bool) -> int:
        tr, m = self._tr, self.model
        w = m.columns
        s = np.asarray(sites, dtype=np.int64)
        if s.ndim != 2 or s.shape != (m.n, 2):
            raise UserError(f"lattice: a configuration must have shape ({m.n}, 2), got {s.shape}")
        if (s[:, 0] < 0).any() or (s[:, 0] >= w).any() or (s[:, 1] < 0).any():
            raise UserError("lattice: a site lies outside the lattice")
        if len({(int(a), int(b)) for a, b in s}) != m.n:
            raise UserError("lattice: two disks on the same site")
        rows = sites_to_rows(s, m)
        if self._tables is not None:
            from rvlp_hpc.lattice.kernels import rank_one
            arr = np.array(rows, dtype=np.int64)
            lo, hi = rank_one(arr, len(arr), within_s, m.n, w, *self._tables)
            if hi < 0:
                raise UserError("lattice: the configuration is not stable")
            return int(hi) * 2**62 + int(lo)
        e = int(s[:, 1].sum()) if within_s else None
        state, r, jc, t, rank = tr.empty, m.n, 0, 0, 0
        for row in rows:
            jn = min(jc + 1, m.floor_rows)
            want = rotate(row, t, w)
            for p, child, dt, d in tr.children(state, r, jc):
                if p == want:
                    break
                rank += tr.total(child, r - d, jn) if e is None else \
                    tr.coefficient(child, r - d, jn, e - (r - d))
            else:
                raise UserError("lattice: the configuration is not stable")
            if e is not None:
                e -= r - d
            state, r, jc, t = child, r - d, jn, (t + dt) % w
        return rank


def uniform_int(rng: np.random.Generator, bound: int) -> int:
    """Exactly uniform integer in [0, bound) for any Python int bound (rejection on 62-bit limbs)."""
    bound = int(bound)
    if bound <= 0:
        raise ValueError("empty range")
    if bound <= 2**62:
        return int(rng.integers(0, bound))
    nbits = bound.bit_length()
    limbs = -(-nbits // 62)
    while True:
        v = 0
        for _ in range(limbs):
            v = (v << 62) | int(rng.integers(0, 2**62))
        v >>= limbs * 62 - nbits
        if v < bound:
            return v


def distinct_uniform_ints(rng: np.random.Generator, bound: int, count: int) -> list[int]:
    """`count` distinct integers drawn uniformly without replacement from [0, bound), sorted."""
    bound, count = int(bound), int(count)
    if count > bound:
        raise UserError(f"lattice: cannot draw {count} distinct configurations from a population "
                        f"of {bound}")
    if bound < 2**31 and 4 * count >= bound:   # dense: a partial shuffle
        return sorted(int(x) for x in rng.choice(bound, size=count, replace=False))
    chosen: set[int] = set()
    while len(chosen) < count:
        chosen.add(uniform_int(rng, bound))
    return sorted(chosen)


# -- the campaigns' stratified design (rvlp_hpc.campaign draws through these) ----------------------
STARTS_STREAM = 1      # spawn_key[0] of the strata's random streams


def make_strata(height_sum, counts, n_strata: int):
    """Equal-width bins of S over [S_min, S_max]; empty bins are dropped.

    Returns a list of (s_lo, s_hi, population) with exact integer populations.
    """
    hs = [int(s) for s in height_sum]
    lo, hi = min(hs), max(hs)
    span = hi - lo + 1
    k = min(n_strata, span)
    bounds = [lo + (span * i) // k for i in range(k + 1)]
    strata = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        pop = sum(int(c) for s, c in zip(hs, counts) if a <= s < b)
        if pop > 0:
            strata.append((a, b - 1, pop))
    return strata


def stratum_draws(seed: int, stratum: int, population: int, n_draws: int) -> list[int]:
    """n_draws distinct indices in [0, population), uniform without replacement, prefix-stable:
    the first m draws are the same for every n_draws >= m, and each stratum has its own stream
    SeedSequence(seed, spawn_key=(STARTS_STREAM, stratum)), so the draws depend on no rank count."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(STARTS_STREAM, stratum))))
    if n_draws > population:
        raise ValueError("more draws than the population")
    seen, out = set(), []
    while len(out) < n_draws:
        r = uniform_int(rng, population)
        if r not in seen:
            seen.add(r)
            out.append(r)
    return out


def start_order(*allocations: list[int]) -> list[tuple[int, int]]:
    """(draw, stratum) of start ids 0, 1, ...

    `allocations` are the cumulative starts per stratum after each session of a campaign (one list:
    a campaign never extended). Ids are layer-major: first every draw of the first allocation, then
    the draws each later one adds; within a layer draw-major (draw j of every stratum that has it,
    then draw j + 1, ...). So an extension -- another layer, of any shape -- only appends ids, and
    for equal allocations a larger one is also a valid last layer (its new draws follow the old)."""
    out, prev = [], None
    for alloc in allocations:
        alloc = [int(n) for n in alloc]
        prev = [0] * len(alloc) if prev is None else prev
        if len(alloc) != len(prev) or any(a < p for a, p in zip(alloc, prev)):
            raise ValueError(f"allocations must have one entry per stratum and never decrease: {prev} -> {alloc}")
        out += [(j, k) for j in range(min(prev, default=0), max(alloc, default=0))
                for k in range(len(alloc)) if prev[k] <= j < alloc[k]]
        prev = alloc
    return out


def sample_starts(model: LatticeModel, count: int, seed: int, phi_min=None, phi_max=None,
                  engine: str = "auto"):
    """Uniform sample without replacement of `count` stable configurations, optionally restricted
    to a φ window [phi_min, phi_max]. Returns (sampler, sites list, global ranks, design dict)."""
    if not isinstance(count, (int, np.integer)) or count <= 0:
        raise UserError(f"lattice: --count must be a positive integer, got {count!r}")
    if count > MAX_STARTS:
        raise UserError(f"lattice: --count {count:,} exceeds the maximum {MAX_STARTS:,} starts "
                        f"(10^6 take ~3 min and 2 GB at N = 20)")
    sampler = Sampler(model, engine)
    hs = sorted(sampler._hist)
    lo = -np.inf if phi_min is None else float(phi_min)
    hi = np.inf if phi_max is None else float(phi_max)
    if lo > hi:
        raise UserError(f"lattice: empty phi window [{phi_min}, {phi_max}] (phi-min > phi-max)")
    window = [s for s in hs if lo <= model.phi(s) <= hi]
    if not window:
        raise UserError(f"lattice: no stable configuration has phi in [{phi_min}, {phi_max}] "
                        f"(the model spans phi {model.phi(hs[-1]):.4f} … {model.phi(hs[0]):.4f})")
    pops = [sampler.count_height_sum(s) for s in window]
    population = sum(pops)
    if count > population:
        raise UserError(f"lattice: --count {count} exceeds the {population} stable configurations "
                        f"in the phi window")
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed))))
    picks = distinct_uniform_ints(rng, population, count)
    # window rank -> (S, rank within S): configurations of the window ordered by S, then rank in S
    by_s: dict[int, list[int]] = {}
    cum = np.cumsum(np.array(pops, dtype=object))
    k = 0
    base = 0
    for p in picks:
        while p >= cum[k]:
            base = int(cum[k])
            k += 1
        by_s.setdefault(window[k], []).append(p - base)
    sites_list, ranks = [], []
    for hs, rs in by_s.items():
        for sites in sampler.unrank_many(rs, hs):
            sites_list.append(sites)
            ranks.append(sampler.rank(sites))
    design = {"seed": int(seed), "s_lo": [window[0]], "s_hi": [window[-1]],
              "n_starts": [count], "population": [population]}
    return sampler, sites_list, ranks, design
