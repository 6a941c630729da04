"""The basin size c(m) of a minimum m by a constrained random walk over lattice configurations and
a nested-ball ratio product (the discrete form of Xu, Frenkel & Liu's restraint integration).

Set-up. S is the set of stable lattice configurations, B ⊂ S the basin of m (configurations whose
sedimentation ends in m), x0 ∈ B a reference start, d(x) the transport distance of x to x0
(`transport_distance`: the cheapest assignment of disks, cost |Δi| (periodic) + |Δj| in lattice
sites, so one unit move changes d by at most one). B_r = {x ∈ B: d(x) ≤ r}, B_0 = {x0}.

The walk. One step moves one disk (`Moves`: to any site where it could rest, or by a local
offset), the proposal symmetric; the move is accepted iff the new configuration is in S (exact: it has a lattice rank), within the current ball,
and sediments into m (the `inside` oracle, cached by rank). So the walk samples its ball uniformly — within the part connected to x0 by such moves.

The ladder. Top down: walk in B_∞ = B, choose r₁ so that about `target` of the samples have d ≤ r₁
(from the first `pilot` of the samples), estimate p = |B_r₁|/|B| from the others, then walk in
B_r₁, and so on until r = 0. c = Π 1/p_l. The error: `replicas` independent ladders (their
membership cache shared, so repeats cost walk steps, few new sedimentations); σ(ln ĉ) is their
spread / √replicas (batch means within one ladder underestimate it: measured, the walk's
correlation times are long at acceptances of a few per cent).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import t as student_t

from rvlp_hpc.errors import UserError


@dataclass(frozen=True)
class WalkParams:
    moves: str = "mixed"    # single-disk move set (`Moves`): "mixed", "relocate" (anywhere it can rest), "local"
    reach: int = 1          # "local" moves (Δi, Δj) with max(|Δi|, |Δj|) <= reach, lattice sites
    steps: int = 2000       # walk steps per level after the burn-in
    burn_in: int = 200      # steps per level discarded (each level starts in its ball's samples)
    replicas: int = 4       # independent ladders (sharing the membership cache); their spread is the error
    enumerate_up_to: int = 0   # > 0: first flood-fill the basin's component (exact) if that takes at most
                               # this many membership tests; the walk only for larger basins
    pilot: float = 0.25     # fraction of a level's steps that choose the next radius
    target: float = 0.25    # the next ball holds about this fraction of the level's samples
    batches: int = 20       # batch means for the variance of a level's fraction
    max_levels: int = 100   # a ladder that has not reached r = 0 by then is reported unconverged

    def __post_init__(self):
        if self.moves not in Moves.KINDS:
            raise UserError(f"basins: moves must be one of {', '.join(Moves.KINDS)}, got {self.moves!r}")
        for name, lo in (("reach", 1), ("steps", 20), ("burn_in", 0), ("replicas", 1), ("batches", 2),
                         ("max_levels", 1), ("enumerate_up_to", 0)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise UserError(f"basins: {name} must be an integer >= {lo}, got {v!r}")
        for name in ("pilot", "target"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not 0.0 < v < 1.0:
                raise UserError(f"basins: {name} must be a fraction in (0, 1), got {v!r}")
        if self.steps * (1.0 - self.pilot) < 2 * self.batches:
            raise UserError(f"basins: steps = {self.steps} leave fewer than 2 samples per batch "
                            f"after the pilot ({self.pilot}) for {self.batches} batches")


def move_offsets(reach: int) -> np.ndarray:
    """(M, 2) offsets (Δi, Δj) of the local moves, max norm <= reach; symmetric (M = −M)."""
    r = range(-reach, reach + 1)
    return np.array([(di, dj) for dj in r for di in r if (di, dj) != (0, 0)], dtype=np.int64)


def moved(sites: np.ndarray, disk: int, offset, columns: int):
    """`sites` with one disk displaced (i periodic), sorted by (j, i); None below the floor."""
    return relocated(sites, disk, (sites[disk, 0] + offset[0], sites[disk, 1] + offset[1]), columns)


def relocated(sites: np.ndarray, disk: int, site, columns: int):
    """`sites` with one disk put on `site` (i periodic), sorted by (j, i); None below the floor."""
    if site[1] < 0:
        return None
    out = sites.copy()
    out[disk, 0] = site[0] % columns
    out[disk, 1] = site[1]
    return out[np.lexsort((out[:, 0], out[:, 1]))]


class Moves:
    """The single-disk move set of the walk; every kernel is symmetric (q(x→y) = q(y→x)).

    "local": a disk moves by an offset of `move_offsets(reach)`.
    "mixed" (default): local or relocate with probability 1/2 each (small balls reject most
    relocations; the local moves keep the walk moving there).
    "relocate": a disk goes to a site drawn uniformly from C(others) = the floor rows ∪ every site
    one support offset above another disk. C depends only on the other disks, which the reverse
    move sees unchanged, hence symmetric; and C holds every site where the disk can be stable
    (on the floor, or resting on at least one other disk), so it contains every local move that
    keeps the configuration in S: the largest single-disk move set."""

    KINDS = ("mixed", "relocate", "local")

    def __init__(self, model, kind: str = "mixed", reach: int = 1):
        if kind not in self.KINDS:
            raise UserError(f"basins: moves must be one of {', '.join(self.KINDS)}, got {kind!r}")
        self.kind, self.columns = kind, model.columns
        self.offsets = move_offsets(reach)
        shell = {(-dx, -dy) for dx, dy in model.left_offsets + model.right_offsets}
        self.shell = np.array(sorted(shell), dtype=np.int64)            # site above a support
        self.floor = np.array([(i, j) for j in range(model.floor_rows) for i in range(model.columns)],
                              dtype=np.int64)

    def candidates(self, others: np.ndarray) -> np.ndarray:
        """C(others): (M, 2) distinct sites, sorted."""
        up = (others[:, None, :] + self.shell[None, :, :]).reshape(-1, 2)
        up[:, 0] %= self.columns
        allc = np.concatenate([self.floor, up])
        code = np.unique(allc[:, 1] * self.columns + allc[:, 0])
        return np.column_stack([code % self.columns, code // self.columns])

    def propose(self, x: np.ndarray, rng):
        disk = int(rng.integers(len(x)))
        if self.kind == "local" or (self.kind == "mixed" and rng.random() < 0.5):
            return moved(x, disk, self.offsets[rng.integers(len(self.offsets))], self.columns)
        c = self.candidates(np.delete(x, disk, axis=0))
        return relocated(x, disk, c[rng.integers(len(c))], self.columns)

    def targets(self, x: np.ndarray, disk: int) -> np.ndarray:
        """(M, 2) every site the move set can send `disk` of `x` to (may repeat; j >= 0)."""
        out = []
        if self.kind != "relocate":
            loc = x[disk] + self.offsets
            loc[:, 0] %= self.columns
            out.append(loc[loc[:, 1] >= 0])
        if self.kind != "local":
            out.append(self.candidates(np.delete(x, disk, axis=0)))
        return np.concatenate(out)

    def neighbours(self, x: np.ndarray):
        """Every configuration one move away (not checked for stability; may repeat)."""
        for disk in range(len(x)):
            for site in self.targets(x, disk):
                yield relocated(x, disk, site, self.columns)


def transport_distance(a: np.ndarray, b: np.ndarray, columns: int) -> int:
    """min over assignments of Σ |Δi|_periodic + |Δj| (lattice sites) between two configurations."""
    di = np.abs(a[:, None, 0] - b[None, :, 0]) % columns
    cost = np.minimum(di, columns - di) + np.abs(a[:, None, 1] - b[None, :, 1])
    r, c = linear_sum_assignment(cost)
    return int(cost[r, c].sum())


class LookupBasin:
    """Membership from known labels (a census): `labels[rank]` == `target`. Counts its calls."""

    def __init__(self, labels, target: int):
        self.labels, self.target = np.asarray(labels), int(target)
        self.sedimentations = 0

    def __call__(self, rank: int, sites) -> bool:
        self.sedimentations += 1
        return bool(self.labels[rank] == self.target)


class DemBasin:
    """Membership by sedimentation: the start settles to a minimum within `delta` (periodic
    Hausdorff) of `reference`. Counts sedimentations and their CPU time."""

    def __init__(self, lattice, contact, params, reference, delta: float = 0.2):
        self.lattice, self.contact, self.params = lattice, contact, params
        self.reference = np.asarray(reference, float)
        self.delta = float(delta)
        self.sedimentations = 0
        self.cpu = 0.0

    @classmethod
    def from_start(cls, lattice, contact, params, sites, delta: float = 0.2):
        """The basin of the minimum that `sites` sediments into (UserError if it does not settle)."""
        from rvlp_hpc.dem.sediment import settle
        res = settle(lattice.positions(sites), contact, width=float(lattice.width), params=params)
        if res.status != "settled":
            raise UserError(f"basins: the reference start does not settle ({res.status})")
        return cls(lattice, contact, params, res.positions, delta)

    def __call__(self, rank: int, sites) -> bool:
        from rvlp_hpc.basins.census import same_minimum
        from rvlp_hpc.dem.sediment import settle
        t0 = time.process_time()
        res = settle(self.lattice.positions(sites), self.contact, width=float(self.lattice.width),
                     params=self.params)
        self.cpu += time.process_time() - t0
        self.sedimentations += 1
        return res.status == "settled" and same_minimum(res.positions, self.reference,
                                                        float(self.lattice.width), self.delta)


@dataclass(frozen=True)
class Level:
    radius: float           # the ball walked in (inf: the whole basin)
    inner: int              # the next ball's radius
    fraction: float         # p̂ = |B_inner| / |B_radius|
    fraction_err: float
    acceptance: float       # accepted moves / steps
    max_distance: int       # largest d visited


class _LogInterval:
    """The 95 % interval of an estimate of ln c from independent replicas (nan without an estimate)."""

    @property
    def quantile95(self) -> float:
        """Two-sided 95 % quantile: Student t with replicas − 1 degrees of freedom (normal for one)."""
        k = len(self.replica_log_sizes)
        return 1.96 if k < 2 else float(student_t.ppf(0.975, k - 1))

    @property
    def interval(self) -> tuple[float, float]:
        if getattr(self, "reason", ""):
            return (math.nan, math.nan)
        q = self.quantile95
        return (math.exp(self.log_size - q * self.log_size_err),
                math.exp(self.log_size + q * self.log_size_err))


@dataclass(frozen=True)
class BasinEstimate(_LogInterval):
    size: float             # ĉ = exp(mean of the replicas' ln ĉ)
    log_size: float
    log_size_err: float     # σ of ln ĉ: replica spread / √replicas (batch means if one replica)
    levels: tuple = field(default=())   # the levels of the first replica
    replica_log_sizes: tuple = field(default=())
    converged: bool = True  # False: max_levels reached before r = 0 (size is then a lower value)
    enumerated: bool = False    # True: the component was flood-filled (exact, error 0)
    evaluations: int = 0    # oracle calls (distinct configurations tested = sedimentations)
    steps: int = 0
    cpu: float = 0.0        # CPU s of the walk, oracle included


class _Chain:
    """The walk's state: rank and distance caches, and the membership cache."""

    def __init__(self, sampler, inside, x0):
        self.sampler, self.inside = sampler, inside
        self.columns = sampler.model.columns
        self.x0 = np.asarray(x0, np.int64)
        self._rank, self._dist, self._in = {}, {}, {}
        self.evaluations = 0

    def rank(self, sites):
        key = sites.tobytes()
        r = self._rank.get(key, -2)
        if r == -2:
            try:
                r = self.sampler.rank(sites)
            except UserError:      # overlapping or not stable: outside S
                r = None
            self._rank[key] = r
        return r

    def distance(self, rank, sites) -> int:
        d = self._dist.get(rank)
        if d is None:
            d = self._dist[rank] = transport_distance(sites, self.x0, self.columns)
        return d

    def member(self, rank, sites) -> bool:
        v = self._in.get(rank)
        if v is None:
            v = self._in[rank] = bool(self.inside(rank, sites))
            self.evaluations += 1
        return v

    def walk(self, x, radius, n_steps, moves, rng):
        """n_steps Metropolis steps (uniform target) from x in B_radius: (distances, states, accepted)."""
        rx = self.rank(x)
        dx = self.distance(rx, x)
        dist = np.empty(n_steps, np.int64)
        states = [None] * n_steps
        accepted = 0
        for t in range(n_steps):
            y = moves.propose(x, rng)
            if y is not None:
                ry = self.rank(y)
                if ry is not None:
                    dy = self.distance(ry, y)
                    if dy <= radius and self.member(ry, y):
                        x, dx = y, dy
                        accepted += 1
            dist[t], states[t] = dx, x
        return dist, states, accepted


    def walk_soft(self, x, radius, n_steps, moves, lam, rng):
        """Metropolis on S ∩ B_radius with weight 1 in the basin, exp(−lam) outside: the walk can
        cross from one piece of the basin to another. Returns (in-basin indicator per step, x)."""
        rx = self.rank(x)
        mx = self.member(rx, x)
        out = np.empty(n_steps, bool)
        leave = math.exp(-lam)
        for t in range(n_steps):
            y = moves.propose(x, rng)
            if y is not None:
                ry = self.rank(y)
                if ry is not None and self.distance(ry, y) <= radius:
                    my = self.member(ry, y)
                    if my or not mx or rng.random() < leave:
                        x, mx = y, my
            out[t] = mx
        return out, x


def _fraction(ind: np.ndarray, batches: int) -> tuple[float, float]:
    """Mean of a correlated 0/1 series and its standard error (batch means, >= binomial)."""
    p = float(ind.mean())
    means = np.array([b.mean() for b in np.array_split(ind.astype(float), batches)])
    var = max(float(np.var(means, ddof=1)) / batches, p * (1.0 - p) / len(ind))
    return p, math.sqrt(var)


def _inner_radius(d: np.ndarray, target: float) -> int:
    """Largest r < max(d) with fraction(d <= r) <= target (0 if even d = 0 is more frequent)."""
    dmax = int(d.max())
    cdf = np.cumsum(np.bincount(d, minlength=dmax + 1))[:dmax] / len(d)
    ok = np.nonzero(cdf <= target)[0]
    return int(ok[-1]) if len(ok) else 0


def estimate_basin(x0, sampler, inside, params: WalkParams = WalkParams(), rng=None) -> BasinEstimate:
    """ĉ of the basin of start `x0` ((n, 2) sites, in S and in the basin) with its error.

    `sampler`: a `rvlp_hpc.lattice.Sampler` of the model (its exact rank is the membership test of
    S). `inside(rank, sites) -> bool`: does this start sediment into the minimum (`DemBasin`,
    `LookupBasin`); called at most once per configuration (the replicas share the cache)."""
    if rng is None:
        rng = np.random.default_rng(0)
    t0 = time.process_time()
    x0 = np.asarray(x0, np.int64)
    x0 = x0[np.lexsort((x0[:, 0], x0[:, 1]))]
    chain = _Chain(sampler, inside, x0)
    if chain.rank(x0) is None:
        raise UserError("basins: the reference start is not a stable lattice configuration")
    moves = Moves(sampler.model, params.moves, params.reach)
    if params.enumerate_up_to > 0:
        size = _flood(chain, x0, moves, params.enumerate_up_to)
        if size is not None:
            return BasinEstimate(size=float(size), log_size=math.log(size), log_size_err=0.0,
                                 enumerated=True, evaluations=chain.evaluations,
                                 cpu=time.process_time() - t0)
    runs = [_ladder(chain, x0, moves, params, r) for r in rng.spawn(params.replicas)]
    logs = np.array([r[0] for r in runs])
    if len(runs) > 1:
        err = float(logs.std(ddof=1) / math.sqrt(len(runs)))
    else:
        err = math.sqrt(runs[0][1])
    return BasinEstimate(size=math.exp(logs.mean()), log_size=float(logs.mean()), log_size_err=err,
                         levels=tuple(runs[0][2]), replica_log_sizes=tuple(float(v) for v in logs),
                         converged=all(r[3] for r in runs), evaluations=chain.evaluations,
                         steps=sum(r[4] for r in runs), cpu=time.process_time() - t0)


def _flood(chain, x0, moves, budget):
    """|component of x0| by breadth-first search over the moves, or None beyond `budget` tests."""
    seen = {chain.rank(x0)}
    queue = [x0]
    while queue:
        x = queue.pop()
        for y in moves.neighbours(x):
            r = chain.rank(y)
            if r is None or r in seen:
                continue
            if chain.evaluations >= budget and r not in chain._in:
                return None
            if chain.member(r, y):
                seen.add(r)
                queue.append(y)
    return len(seen)


def _ladder(chain, x0, moves, params, rng, top=math.inf):
    """One top-down ladder from the ball of radius `top`: (ln ĉ, its batch-means variance, levels,
    converged, steps)."""
    n_pilot = int(params.steps * params.pilot)
    radius, x, log_c, var, levels, steps = top, x0, 0.0, 0.0, [], 0
    for _ in range(params.max_levels):
        dist, states, acc = chain.walk(x, radius, params.burn_in + params.steps, moves, rng)
        steps += len(dist)
        dist, states = dist[params.burn_in:], states[params.burn_in:]
        if dist.max() == 0:          # the walk cannot leave x0: this ball is {x0}
            levels.append(Level(radius, 0, 1.0, 0.0, acc / len(dist), 0))
            return log_c, var, levels, True, steps
        pilot, rest, rest_states = dist[:n_pilot], dist[n_pilot:], states[n_pilot:]
        inner = _inner_radius(pilot, params.target) if pilot.max() > 0 else _inner_radius(dist, params.target)
        if not np.any(rest <= inner):   # the pilot was not representative: use every sample
            inner = max(_inner_radius(dist, params.target), int(dist.min()))
            rest, rest_states = dist, states
        p, p_err = _fraction(rest <= inner, params.batches)
        levels.append(Level(radius, inner, p, p_err, acc / len(dist), int(dist.max())))
        log_c -= math.log(p)
        var += (p_err / p) ** 2
        # the next level starts from the last sample inside the next ball (a draw from it)
        x = next(s for s, d in zip(reversed(rest_states), rest[::-1]) if d <= inner)
        radius = inner
        if inner == 0:
            return log_c, var, levels, True, steps
    return log_c, var, levels, False, steps


@dataclass(frozen=True)
class SoftEstimate(_LogInterval):
    """c = |basin ∩ B_R(x0)| from a walk that may leave the basin (weight exp(−λ) outside)."""
    size: float
    log_size: float
    log_size_err: float
    radius: int
    log_ball: float           # ln |S ∩ B_R| (DEM-free ladder) and its σ
    log_ball_err: float
    fraction: float           # time in the basin at the final λ
    lam: float
    replica_log_sizes: tuple = ()
    evaluations: int = 0
    steps: int = 0
    cpu: float = 0.0
    reason: str = ""          # why there is no estimate (size nan): a replica never left or never returned


def _soft_ratio(p: float, lam: float) -> float:
    """b/s from the time p spent in the basin: Z(λ) = b + e^{−λ}(s − b), p = b/Z(λ)."""
    e = math.exp(-lam)
    return p * e / (1.0 - p + p * e)


def estimate_basin_soft(x0, sampler, inside, radius: int, params: WalkParams = WalkParams(), rng=None,
                        tunings: int = 3) -> SoftEstimate:
    """|basin ∩ B_radius(x0)| without needing the basin to be connected under the moves.

    s = |S ∩ B_R| comes from the nested-ball ladder with every configuration accepted (no
    sedimentation). A walk on S ∩ B_R with weight e^{−λ} outside the basin spends the fraction
    p = b/(b + e^{−λ}(s − b)) of its time in it, so b = s · p e^{−λ}/(1 − p + p e^{−λ}) exactly; λ
    is tuned (`tunings` pilot walks) to p ≈ 1/2, where the estimate is most precise, and the
    `replicas` production walks give the error. Mixing between the basin's pieces needs s/b modest:
    the ball must hold the basin but not much more."""
    if rng is None:
        rng = np.random.default_rng(0)
    t0 = time.process_time()
    x0 = np.asarray(x0, np.int64)
    x0 = x0[np.lexsort((x0[:, 0], x0[:, 1]))]
    moves = Moves(sampler.model, params.moves, params.reach)
    free = _Chain(sampler, lambda r, s: True, x0)
    if free.rank(x0) is None:
        raise UserError("basins: the reference start is not a stable lattice configuration")
    streams = rng.spawn(2 * params.replicas + tunings)
    ladders = [_ladder(free, x0, moves, params, r, top=radius) for r in streams[:params.replicas]]
    ball = [b[0] for b in ladders]
    log_s = float(np.mean(ball))
    log_s_err = float(np.std(ball, ddof=1) / math.sqrt(len(ball))) if len(ball) > 1 else 0.0
    chain = _Chain(sampler, inside, x0)
    chain._rank, chain._dist = free._rank, free._dist         # share the S-membership caches
    n = params.burn_in + params.steps
    lam, x, steps = log_s, x0, sum(b[4] for b in ladders)
    for r in streams[params.replicas:params.replicas + tunings]:
        ind, x = chain.walk_soft(x, radius, n, moves, lam, r)
        steps += n
        p = min(max(float(ind[params.burn_in:].mean()), 0.5 / params.steps), 1 - 0.5 / params.steps)
        lam = -math.log(max(_soft_ratio(p, lam), math.exp(-log_s)))   # e^{−λ} = b̂/ŝ: p ≈ 1/2 next
    logs, ps = [], []
    for r in streams[params.replicas + tunings:]:
        ind, x = chain.walk_soft(x, radius, n, moves, lam, r)
        steps += n
        p = float(ind[params.burn_in:].mean())
        ps.append(p)
        logs.append(log_s + math.log(_soft_ratio(p, lam)) if p > 0 else -math.inf)
    if min(ps) == 0.0 or max(ps) == 1.0:   # p = 0: lost outside the basin; p = 1: never left it
        why = ("a production walk never returned to the basin (p = 0)" if min(ps) == 0.0 else
               "a production walk never left the basin (p = 1)")
        return SoftEstimate(size=math.nan, log_size=math.nan, log_size_err=math.nan, radius=int(radius),
                            log_ball=log_s, log_ball_err=log_s_err, fraction=float(np.mean(ps)), lam=lam,
                            replica_log_sizes=tuple(logs), evaluations=chain.evaluations, steps=steps,
                            cpu=time.process_time() - t0, reason=why)
    logs = np.array(logs)
    err = float(np.std(logs, ddof=1) / math.sqrt(len(logs))) if len(logs) > 1 else 0.0
    err = math.hypot(err, log_s_err)
    return SoftEstimate(size=math.exp(logs.mean()), log_size=float(logs.mean()), log_size_err=err,
                        radius=int(radius), log_ball=log_s, log_ball_err=log_s_err, fraction=float(np.mean(ps)),
                        lam=lam, replica_log_sizes=tuple(float(v) for v in logs),
                        evaluations=chain.evaluations, steps=steps, cpu=time.process_time() - t0)
