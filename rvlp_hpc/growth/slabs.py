"""Static admissibility of a tall pack slab by slab from the top (issue 14: the 10^5-disk certificate).

A disk's weight is carried down through its contacts.  Cut the pack into horizontal slabs and solve
them from the top: once admissible forces are fixed for every disk above a slab, the contacts that
reach into the slab from above act on its disks as known loads, and the slab's programme (the
balances of its disks, the disks under it acting as fixed supports) is exact *given those loads*.
The forces of all slabs together balance every disk with N >= 0, |T| <= mu N, so a feasible answer
is an admissible force network of the whole pack (checked: the assembled forces are put back into
the whole pack's equilibrium matrix, ``SlabPass.imbalance``).  The decomposition is sufficient, not
necessary: another choice of forces above could make feasible a slab that this choice leaves
infeasible.  Two things keep that rare: each slab is solved together with a ``buffer`` (the disks
down to ``buffer`` D below it), so the forces it passes down are ones those disks can carry, and only
the contacts of the slab's own disks are fixed; and the top slab, which has no loads and is where
grown packs fail, is decided exactly.  Agreement with the whole-pack programme (same verdict, mu_min
within the bisection tolerance) is tested in tests/growth/test_slabs.py and measured at 10^4 disks
(docs/benchmarks.md).

What the slab answers mean for an inadmissible pack: the residual is the sum of the slabs' least
residuals given the loads (>= the whole pack's least residual), and the margin of an admissible pack
is the least of the slabs' max-min normal forces (<= the whole pack's margin): bounds, not optima.

Cost: one programme of ~``SLAB_DISKS`` disks (+ buffer) per slab, linear in N, where the whole
programme's sparse LDL^T factorisation grows like N^1.7 (docs/benchmarks.md).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth.certify import (DEFAULT_SOLVER, RESIDUAL_TOL, _forces, cone_matrix, least_residual,
                                     _normal_floor_rows, max_min_normal, mobilised_friction, solve_lp,
                                     unbalanced_disks)

SLAB_DISKS = 2500          # disks per slab of the automatic plan (a programme of ~2 s CPU)
PRUNE_SLAB_DISKS = 1000    # ... of the pruning in grow(): an infeasible window is solved again per removal,
                           # so smaller windows (programme cost ~ disks^1.7); the local windows (12 D)
                           # make up for the thinner buffer
RESIDUAL_FORCE_COST = 1e-5  # per mg in a slab's residual programme: its forces are passed down, so the least
                            # loaded of the least-residual ones (1e-3 traded slack for force, 1e-7 left them arbitrary)
DISKS_PER_AREA = 0.95      # a loose pack (phi ~ 0.75) has ~0.95 disks per D^2
MIN_SLAB_HEIGHT = 10.0     # D: a thinner slab fixes forces that the slabs below cannot carry -- at 1-4 D the
                           # pruning removed 740-760 of 800 disks of whole-admissible packs (docs/growth.md,
                           # ninth pass); 10 D is the height the 10^4-disk packs were pruned with, removing none
log = logging.getLogger("rvlp_hpc.growth.slabs")   # pruning progress (one line per removal, INFO)


@dataclass(frozen=True)
class SlabPlan:
    """height: D per slab; buffer: D below the slab solved with it (its forces are not kept);
    merge: how many slabs above an infeasible one may be solved again with it."""

    height: float
    buffer: float
    merge: int = 3
    local: tuple = (12.0,)     # pruning: radii (D) of the neighbourhoods above the unbalanced disks of an
                               # infeasible slab freed instead of merging whole slabs (slab_pass); () = merge

    def __post_init__(self):
        if isinstance(self.merge, bool) or not isinstance(self.merge, int) or self.merge < 0:
            raise UserError(f"slab merge must be an integer >= 0, got {self.merge!r}")
        radii = tuple(self.local) if isinstance(self.local, (tuple, list)) else None
        if radii is None or not all(isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r)
                                    and r > 0 for r in radii):
            raise UserError(f"slab local radii must be finite numbers > 0 D, got {self.local!r}")
        object.__setattr__(self, "local", tuple(float(r) for r in radii))
        for name, low in (("height", 0.5), ("buffer", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < low:
                raise UserError(f"slab {name} must be a finite number >= {low:g} D, got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def auto(cls, width: float, disks: int = SLAB_DISKS) -> "SlabPlan":
        """Slabs of about ``disks`` disks but at least MIN_SLAB_HEIGHT D tall, with a buffer of half
        a slab."""
        h = max(MIN_SLAB_HEIGHT, disks / (DISKS_PER_AREA * float(width)))
        return cls(height=h, buffer=max(2.0, h / 2))


@dataclass(frozen=True)
class SlabPass:
    feasible: bool
    fn: np.ndarray          # (C,) assembled normal forces
    ft: np.ndarray          # (C,) tangential forces
    slack: np.ndarray       # (n,) residual force each disk needs (0 where balanced)
    margin: float           # objective "margin": the least slab max-min normal force; else NaN
    slabs: int              # windows solved (merges included; fewer if it stopped at an infeasible one)
    imbalance: float        # largest |force or torque imbalance| of a balanced disk, whole matrix
    exact: bool = True      # the verdict is the whole pack's (feasible, or infeasible from the top)
    removed: np.ndarray | None = None   # pruning (``partner`` given): the disks removed
    prune_rounds: int = 0   # windows that removed disks
    merges: int = 0         # windows solved merged with slabs above (of ``slabs``)
    local_windows: int = 0  # pruning: windows solved with the disks above near the unbalanced ones freed
    local_rounds: int = 0   # pruning: infeasible slabs that a local window balanced (kept, no merge)

    @property
    def residual(self) -> float:
        return float(self.slack.sum())

    @property
    def used(self) -> float:
        return mobilised_friction(self.fn, self.ft)


def _incidence(net):
    """(n x C) CSR: disk -> the contacts it takes part in."""
    c = len(net)
    k = np.arange(c)
    disk = net.j >= 0
    rows = np.concatenate([net.i, net.j[disk]])
    cols = np.concatenate([k, k[disk]])
    return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(net.n, c))


def slab_pass(net, mu: float, plan: SlabPlan, *, objective: str = "load", residual: bool = True,
              partner=None, solver: str = DEFAULT_SOLVER) -> SlabPass:
    """Solve the slabs from the top at friction mu.  objective "load": least total normal force per
    slab; "margin": a lower bound of the max-min normal force (``SlabPass.margin``; _solve_window).
    A slab found infeasible with the loads from above is merged with the slab above (whose forces are
    solved again) up to ``plan.merge`` times; an infeasible window that reaches the top of the pack
    is a proof that the whole pack is not admissible (``SlabPass.exact``).  ``residual``: an
    infeasible window gets its least-residual forces and the pass goes on (the disks that need them,
    like certify.admissible); else the pass stops there.

    ``partner`` (array: the other disk of a bridge, -1 for none): prune instead.  In an infeasible
    window the disks certify.cluster_culprits picks are removed with their partners, and the sweep
    resumes at the highest slab whose fixed forces touched a removed disk (only that region is solved
    again), until every window is feasible: ``SlabPass.removed`` is then the pruning, and the kept
    disks' assembled forces are admissible.  With ``plan.local`` a slab infeasible on its own is
    first solved with only the disks above within ``radius`` D of its unbalanced disks freed (their
    own loads from further up fixed), for each radius in turn; if that window is feasible its forces
    are kept (the freed disks stay balanced) and no whole slab is merged (a few hundred disks freed
    instead of up to three slabs).  Only if none is feasible are the slabs above merged as without
    ``plan.local``, and the culprits are named by the window that is still infeasible: a local
    window misses loads that reach the slab from further off, and the disks it would have removed
    start a cascade (measured, docs/growth.md, ninth pass).  Every window ends feasible, so the kept
    pack is admissible either way."""
    from rvlp_hpc.growth.certify import cluster_culprits

    if objective not in ("load", "margin"):
        raise ValueError(f"objective must be 'load' or 'margin', got {objective!r}")
    n, c = net.n, len(net)
    y = net.positions[:, 1]
    top = float(y.max()) if n else 0.0
    slab = np.floor((top - y) / plan.height).astype(np.int64)
    jj = np.maximum(net.j, 0)
    # a contact belongs to the upper slab of its two disks: that slab's window fixes its force
    owner = np.where(net.j >= 0, np.minimum(slab[net.i], slab[jj]), slab[net.i])
    g, b = cone_matrix(net, mu)
    inc = _incidence(net)
    x = np.zeros(2 * c)
    slack = np.zeros(n)
    alive, calive = np.ones(n, bool), np.ones(c, bool)
    ok, proven, margin, solved, rounds = True, False, math.inf if objective == "margin" else math.nan, 0, 0
    merges = local_windows = local_rounds = 0
    cpu0 = time.process_time()
    last = int(slab.max()) if n else -1
    k = 0
    while k <= last:
        k0 = k
        while True:
            xw, sw, feasible, s_k, var, wd = _solve_slabs(g, b, inc, slab, y, top, plan, k0, k, x,
                                                          objective, margin, solver, alive, calive, net)
            solved += 1
            merges += k0 < k
            if feasible or k0 == 0 or k - k0 >= plan.merge:
                break
            if partner is not None and plan.local and k0 == k:
                # pruning: free only the disks above near the unbalanced ones first (a small programme)
                ws = _unbalanced(n, wd, sw, tails=True)
                for radius in plan.local:
                    near = _near_above(net, slab, alive, k, ws, radius)
                    xw, sw, feasible, s_k, var, wd = _solve_slabs(g, b, inc, slab, y, top, plan, k0, k, x,
                                                                  objective, margin, solver, alive, calive,
                                                                  net, near)
                    solved += 1
                    local_windows += 1
                    if feasible:
                        break
                if feasible:
                    local_rounds += 1
                    break
                # ... and only then whole slabs above (the merged window solved next replaces this one): a local window can miss loads that come from
                # further off, and removing a disk the merged window balances starts a cascade
                # (measured: 777 disks pruned from a W = 316.5 pack with one unbalanced disk; docs/growth.md)
            k0 -= 1
        if not feasible and partner is not None:
            drop = cluster_culprits(net.i[calive], net.j[calive], _unbalanced(n, wd, sw))
            mate = np.asarray(partner)[drop]
            drop = np.concatenate([drop, mate[mate >= 0]])
            alive[drop] = False
            gone = np.unique(inc[drop].indices)
            gone = gone[calive[gone]]
            calive[gone] = False
            x[gone], x[c + gone] = 0.0, 0.0
            rounds += 1
            how = "a merged" if k0 < k else "its own"
            log.info("slab %d: %d disks removed (y %.1f-%.1f D) after %s window of %d disks; %d removed in all, "
                     "%.0f s CPU", k, drop.size, y[drop].min(), y[drop].max(), how, wd.size, int((~alive).sum()),
                     time.process_time() - cpu0)
            k = int(min(k0, owner[gone].min())) if gone.size else k0   # re-solve what leaned on them
            continue
        if objective == "margin" and feasible:
            margin = min(margin, s_k)
        if not feasible:
            ok, proven = False, proven or k0 == 0    # a window from the top: no loads, exact
            if not residual:
                break
        nv = var.size      # keep the forces of the contacts of the window's own slabs
        keep = owner[var] <= k
        x[var[keep]], x[c + var[keep]] = xw[:nv][keep], xw[nv:][keep]
        mine = slab[wd] <= k     # the window's slabs (and the disks above a local window freed)
        slack[wd[mine]] = sw[mine]
        k += 1
    fn, ft = _forces(x, c, mu)
    bal = np.repeat((slack <= RESIDUAL_TOL) & alive, 3)
    r = g @ x - b
    imbalance = float(np.max(np.abs(r[bal]))) if ok and bal.any() else math.nan
    return SlabPass(ok, fn, ft, slack, margin if ok else math.nan, solved, imbalance, ok or proven,
                    ~alive, rounds, merges, local_windows, local_rounds)


def _unbalanced(n, wd, sw, *, tails=False):
    """Mask over the n disks: the window's disks that need a residual force (certify.unbalanced_disks
    of the window's slack: the culprits are chosen among these).  ``tails``: every disk with a
    slack above RESIDUAL_TOL, the interior point's tails included -- the disks near which a local
    window frees the disks above (freeing only near the disks that carry the bulk of the residual
    left windows infeasible that the wider choice solves: the 600-disk test pack, test_slabs)."""
    bad = np.zeros(n, bool)
    if tails and (sw > RESIDUAL_TOL).any():
        bad[wd[sw > RESIDUAL_TOL]] = True
    else:
        bad[wd[unbalanced_disks(sw)]] = True
    return bad


def _near_above(net, slab, alive, k, bad, radius):
    """The live disks of the slabs above k within ``radius`` D (centres, periodic in x) of a disk of
    ``bad`` (mask)."""
    p = net.positions
    cand = np.flatnonzero(alive & (slab < k) & (p[:, 1] <= p[bad, 1].max() + radius))
    if cand.size == 0:
        return cand
    dx = np.abs(p[cand, None, 0] - p[None, bad, 0])
    dx = np.minimum(dx, net.width - dx)
    d2 = dx * dx + (p[cand, None, 1] - p[None, bad, 1]) ** 2
    return cand[(d2 <= radius * radius).any(axis=1)]


def _solve_slabs(g, b, inc, slab, y, top, plan, k0, k, x, objective, floor, solver, alive, calive, net,
                 freed=None):
    """The window of slabs k0..k and the buffer below them (disks still ``alive``), with the forces
    of the contacts of the disks above k0 as loads.  ``freed``: disks above k0 solved with the window
    (their balances kept, their contacts free unless they touch a disk above that is not freed).
    Returns (cone coordinates, slack, feasible, margin, var contacts, window disks)."""
    c = calive.size
    lo = top - (k + 1) * plan.height
    inwin = (((slab >= k0) & (slab <= k)) | ((slab > k) & (y >= lo - plan.buffer))) & alive
    fixed = alive & (slab < k0)          # disks whose contact forces are fixed: their balances hold
    if freed is not None:
        inwin[freed], fixed[freed] = True, False
    wd = np.flatnonzero(inwin)
    if wd.size == 0:
        return np.zeros(0), np.zeros(0), True, math.inf, np.zeros(0, np.int64), wd
    touch = np.unique(inc[wd].indices)
    touch = touch[calive[touch]]
    cj = net.j[touch]
    above = fixed[net.i[touch]] | ((cj >= 0) & fixed[np.maximum(cj, 0)])
    var, load = touch[~above], touch[above]
    rows = (3 * wd[:, None] + np.arange(3)).ravel()
    gr = g[rows]
    gw = gr[:, np.concatenate([var, c + var])]
    lc = np.concatenate([load, c + load])
    bw = b[rows] - gr[:, lc] @ x[lc]
    xw, sw, feasible, s_k = _solve_window(gw, bw, objective, floor, solver)
    return xw, sw, feasible, s_k, var, wd


def _solve_window(gw, bw, objective, floor, solver):
    """(cone coordinates, slack per disk, feasible?, margin) of one slab with its loads.

    "margin": the least-load forces with every N >= ``floor`` (the least margin of the slabs above);
    if there are none, the slab's own max-min normal force s becomes the floor and the least-load
    forces with N >= s are taken.  The floor holds on the buffer's contacts too, so the forces passed
    down are ones the disks below can carry with that margin (passing the max-min forces down fails:
    a near self-stress makes them large).  Only the least floor matters for the pack's bound, so one
    programme per slab is the usual cost."""
    zero = np.zeros(gw.shape[0] // 3)
    if objective == "margin":
        if math.isfinite(floor):
            x = _least_load(gw, bw, floor, solver)
            if x is not None:
                return x, zero, True, floor
        s, xm = max_min_normal(gw, bw, solver)
        if math.isfinite(s):
            x = _least_load(gw, bw, s * (1 - 1e-6), solver)
            return (xm if x is None else x), zero, True, s
        if s == math.inf:        # a self-stress with every N > 0: this slab does not limit the floor
            x = _least_load(gw, bw, floor if math.isfinite(floor) else 0.0, solver)
            if x is not None:
                return x, zero, True, floor
    else:
        x = _least_load(gw, bw, 0.0, solver)
        if x is not None:
            return x, zero, True, math.nan
    # the residual forces are passed down: with the least load among the least-residual ones
    xr, sw = least_residual(gw, bw, solver, force_cost=RESIDUAL_FORCE_COST)
    # balanced iff every disk is, to the solver's accuracy: a window of ~3000 disks whose least-load
    # programme stopped short ("almost") leaves a residual spread thin over many disks (measured:
    # 8.8e-5 mg in total, no disk above 1e-6 mg, on a 10^4-disk pack admissible at 5 and at 10).
    # That accuracy is relative to the loads the window carries (window_tolerance)
    if sw.max(initial=0.0) <= window_tolerance(bw):
        return xr, np.zeros_like(sw), True, math.nan
    return xr, sw, False, math.nan


def window_tolerance(bw) -> float:
    """Largest slack per disk that counts as balanced in a window with right-hand side ``bw`` (its
    disks' weights less the loads from above): RESIDUAL_TOL per mg of the largest load.  An interior
    point meets its tolerances relative to the programme's magnitudes, and 300 D under the top of a
    10^5-disk pack the loads are ~300 mg: there the least residual of windows that balance left
    2.4e-5 mg on 4 disks (6e-6 mg each, 2e-8 of the load), while a real imbalance 111 D under the top
    of the same pack at mu 1 needs 0.026 mg (docs/growth.md, tenth pass)."""
    return RESIDUAL_TOL * max(1.0, float(np.abs(np.asarray(bw, float)).max(initial=0.0)))


def _least_load(gw, bw, floor, solver):
    """Least total normal force with every N >= floor (cone coordinates), None if the programme is
    not solved exactly ('almost' and 'undecided' go to the residual programme)."""
    nv = gw.shape[1] // 2
    a_ub, b_ub = (_normal_floor_rows(nv), np.full(nv, -floor)) if floor > 0 else (None, None)
    res = solve_lp(np.ones(2 * nv), gw, bw, a_ub=a_ub, b_ub=b_ub, solver=solver)
    return res.x if res.status == "optimal" else None


def slab_feasible(net, plan: SlabPlan, solver: str = DEFAULT_SOLVER):
    """mu -> (admissible slab by slab?, the friction its solution uses): for least_friction."""
    def feasible(mu):
        p = slab_pass(net, mu, plan, residual=False, solver=solver)
        return p.feasible, (min(mu, p.used) if p.feasible else mu)
    return feasible
