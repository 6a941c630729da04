"""Static admissibility of a pack of rigid frictional disks under gravity, as sparse linear programmes.

A pack is *statically admissible* at friction mu if contact forces exist that balance the weight of
every disk (force and torque) with F_n >= 0 and |F_t| <= mu F_n at every contact.  Contacts are the
disk pairs whose centres are at most 1 + ``tol`` apart (periodic in x) and the disks within ``tol``
of the floor.  Conventions as in statics.py and the DEM: the normal n of a contact points from j
(or the floor, n = (0, 1)) to i, the tangent is t = (-n_y, n_x), the force on i is N n + T t (on j
minus it), and its torque is -T/2 on both disks.

Unknowns x = (N_1..N_C, T_1..T_C); equality rows 3i, 3i+1, 3i+2 are the x-force, y-force and torque
balance of disk i: A x = b with b = (0, 1, 0) per disk (the contacts carry the weight, m g = 1).
Everything is assembled with vectorised COO arrays and solved with scipy's HiGHS in the friction-
cone form (cone_matrix: no inequality rows).  Speed is measured in docs/benchmarks.md: deciding
infeasibility of a nearly admissible pack is the slow case.

    net = contact_network(positions, width)
    lp = admissible(net, mu=2.0)                 # feasibility, with the forces
    margin = normal_margin(net, mu=2.0)          # the largest s with every N_c >= s
    mu_min = least_friction(net)                 # the least mu that makes the pack admissible
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from rvlp_hpc.errors import UserError

CONTACT_TOL = 1e-6       # D: a gap up to this counts as a contact (grown disks touch to round-off)
MU_CEILING = 1e3         # mu_min above this is reported as inf (the pack needs tension somewhere)


@dataclass(frozen=True)
class ContactNetwork:
    """Contacts of a pack; ``j = -1`` is the floor.  normal (C, 2) from j to i; gap = distance - 1
    (negative: overlap)."""

    n: int
    width: float
    positions: np.ndarray
    i: np.ndarray
    j: np.ndarray
    normal: np.ndarray
    gap: np.ndarray

    def __len__(self) -> int:
        return int(self.i.shape[0])

    @property
    def tangent(self) -> np.ndarray:
        return np.column_stack([-self.normal[:, 1], self.normal[:, 0]])


def contact_network(positions, width: float, tol: float = CONTACT_TOL) -> ContactNetwork:
    """Disk-disk contacts (centre distance <= 1 + tol, minimum image in x) and floor contacts
    (y <= 1/2 + tol), sorted by (i, j)."""
    from scipy.spatial import cKDTree

    p = np.array(positions, float)
    p[:, 0] %= width
    p[p[:, 0] >= width, 0] = 0.0
    ly = float(p[:, 1].max()) + 4.0          # periodic in y too, but far beyond any contact
    tree = cKDTree(np.column_stack([p[:, 0], p[:, 1] + 1.0]), boxsize=[width, ly + 1.0])
    pairs = tree.query_pairs(1.0 + tol, output_type="ndarray")
    if pairs.size:
        lo_, hi_ = pairs.min(axis=1), pairs.max(axis=1)
        order = np.lexsort((lo_, hi_))
        i, j = hi_[order], lo_[order]         # i > j: the later disk is i (it rests on j)
    else:
        i = j = np.zeros(0, np.int64)
    d = p[i] - p[j]
    d[:, 0] -= width * np.round(d[:, 0] / width)
    r = np.hypot(d[:, 0], d[:, 1])
    fl = np.flatnonzero(p[:, 1] <= 0.5 + tol)
    return ContactNetwork(
        n=len(p), width=float(width), positions=p,
        i=np.concatenate([i, fl]).astype(np.int64), j=np.concatenate([j, np.full(fl.size, -1)]).astype(np.int64),
        normal=np.vstack([d / r[:, None], np.tile([0.0, 1.0], (fl.size, 1))]),
        gap=np.concatenate([r - 1.0, p[fl, 1] - 0.5]))


ROW_TOL = 1e-9     # D: horizontal contacts and disks of one row (the growth's rows are exact to ~1e-15)


def without_closed_rows(net: ContactNetwork) -> ContactNetwork:
    """``net`` without the horizontal contacts of closed rows: a row of disks at one height whose
    horizontal contacts form a ring around the periodic box (a cycle; e.g. the floor row of an
    integer width, which the growth completes).  The ring's overlaps sum to zero in a box of fixed
    width, so elastic disks whose contacts all stay closed (the compatible forces of the preloaded
    start, preload.compatible_forces) carry no force on it, while rigid disks can: a floor disk
    loaded off-centre by one disk above is balanced by the rigid programme through ring forces the
    preloaded start cannot have (measured: the 10^4-disk pack whose relaxation collapsed from
    exactly such a disk; docs/growth.md).  Dropping them is conservative (the DEM could load the
    ring by opening one of its contacts); the programmes that prune and certify packs for the
    DEM use this network."""
    from scipy.sparse.csgraph import connected_components

    flat = np.flatnonzero((net.j >= 0) & (np.abs(net.normal[:, 1]) <= ROW_TOL))
    if flat.size == 0:
        return net
    graph = sp.csr_matrix((np.ones(flat.size), (net.i[flat], net.j[flat])), shape=(net.n, net.n))
    _, label = connected_components(graph, directed=False)
    edges = np.bincount(label[net.i[flat]], minlength=label.max() + 1)
    nodes = np.bincount(label[np.unique(np.concatenate([net.i[flat], net.j[flat]]))], minlength=label.max() + 1)
    ring = edges[label[net.i[flat]]] >= nodes[label[net.i[flat]]]     # a row with a cycle: it wraps the box
    if not ring.any():
        return net
    keep = np.ones(len(net), bool)
    keep[flat[ring]] = False
    return dataclasses.replace(net, **{k: getattr(net, k)[keep] for k in ("i", "j", "normal", "gap")})


def equilibrium_matrix(net: ContactNetwork):
    """(A, b): A (3n x 2C) maps (N, T) to the net contact force and torque of every disk; A x = b
    is the balance with the weight, b = (0, 1, 0) per disk."""
    c = len(net)
    k = np.arange(c)
    nx, ny = net.normal[:, 0], net.normal[:, 1]
    tx, ty = -ny, nx
    rows, cols, vals = [], [], []

    def put(disk, sign, mask):
        d, kk = disk[mask], k[mask]
        s = sign
        rows.extend([3 * d, 3 * d, 3 * d + 1, 3 * d + 1, 3 * d + 2])
        cols.extend([kk, c + kk, kk, c + kk, c + kk])
        vals.extend([s * nx[mask], s * tx[mask], s * ny[mask], s * ty[mask], np.full(kk.size, -0.5)])

    everything = np.ones(c, bool)
    put(net.i, 1.0, everything)
    put(net.j, -1.0, net.j >= 0)
    a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(3 * net.n, 2 * c))
    b = np.zeros(3 * net.n)
    b[1::3] = 1.0
    return a, b


def cone_matrix(net: ContactNetwork, mu: float):
    """Columns of the two edges of every friction cone, n + mu t and n - mu t: a contact force is
    a (n + mu t) + b (n - mu t) with a, b >= 0, i.e. N = a + b, T = mu (a - b), which is exactly
    N >= 0, |T| <= mu N in 2D.  The admissibility problem is then G g = b, g >= 0 (no inequality
    rows), which HiGHS solves much faster than the (N, T) form with 2C Coulomb rows."""
    a, b = equilibrium_matrix(net)
    c = len(net)
    an, at = a[:, :c], a[:, c:]
    return sp.hstack([an + mu * at, an - mu * at]).tocsr(), b


def _forces(g, c, mu):
    return g[:c] + g[c:], mu * (g[:c] - g[c:])


@dataclass(frozen=True)
class Admissibility:
    mu: float
    feasible: bool
    fn: np.ndarray            # (C,) normal forces (mg) of the solution found
    ft: np.ndarray            # (C,) tangential forces along t
    residual: float           # least total |unbalanced force| (mg, L1 over disks) if infeasible, else 0
    unbalanced: np.ndarray    # ids of the disks that need a residual (empty if feasible)
    message: str = ""


SOLVERS = ("clarabel", "highs")


def _default_solver() -> str:
    """Clarabel when installed (the optional extra `rvlp-hpc[lp]`: the design card's packages stay
    the core dependencies), else scipy's HiGHS (exact agreement tested; ~10x slower at 10^4 disks)."""
    try:
        import clarabel  # noqa: F401
    except ImportError:
        return "highs"
    return "clarabel"


DEFAULT_SOLVER = _default_solver()
_VERBOSE = False
RESIDUAL_TOL = 1e-6      # mg: a least total residual below this counts as balanced (interior-point accuracy)
LOCATE_REL = 1e-3        # a disk needs part of a residual if its slack exceeds this fraction of the largest


def unbalanced_disks(slack: np.ndarray) -> np.ndarray:
    """Mask of the disks that need a residual force, from the slack per disk of a least-residual
    programme: above RESIDUAL_TOL *and* above LOCATE_REL of the largest slack.  The relative bound
    is needed because the interior point leaves tails of ~1e-6 mg on every disk of a large programme
    (measured on a 3000-disk pack: 35.2 mg on 17 disks, as HiGHS' vertex has it, plus 4.6e-3 mg over
    the 2944 others); with the absolute bound alone every disk was "unbalanced", the pruning's one
    cluster was the whole pack and each round removed its top disk (docs/growth.md, sixth pass).
    If the slack is spread thinner than RESIDUAL_TOL everywhere, those carrying at least half the
    largest."""
    slack = np.asarray(slack, float)
    if slack.size == 0:
        return np.zeros(0, bool)
    top = float(slack.max())
    bad = slack > max(RESIDUAL_TOL, LOCATE_REL * top)
    return bad if bad.any() else slack >= 0.5 * top


@dataclass(frozen=True)
class LPResult:
    status: str              # "optimal"; "almost" (clarabel: met only its reduced tolerances, ~1e-5);
                             # "infeasible"; "unbounded"; "undecided" (stopped short without a point)
    x: np.ndarray | None
    message: str = ""


def _solve_highs(cost, a_eq, b_eq, a_ub, b_ub, lower, upper):
    from scipy.optimize import linprog

    n = a_eq.shape[1]
    bounds = np.column_stack([np.zeros(n) if lower is None else lower,
                              np.full(n, np.inf) if upper is None else upper])
    res = linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    status = {0: "optimal", 2: "infeasible", 3: "unbounded"}.get(res.status, "undecided")
    return LPResult(status, res.x if res.status == 0 else None, res.message)


def _bound_rows(n, bound, sign):
    """Rows sign * x_k <= sign * bound_k for the finite entries of ``bound``."""
    k = np.flatnonzero(np.isfinite(bound))
    return sp.csr_matrix((np.full(k.size, sign), (np.arange(k.size), k)), shape=(k.size, n)), sign * bound[k]


# Clarabel's static regularisation of the KKT factorisation: its default first, then 10x more when it
# stops with InsufficientProgress (seen on the compatible-force programme of a 10^4-disk pack grown at
# mu_g 0.5: default fails after 59 s, 1e-7 solves it, residual 9e-5 mg; docs/growth.md, seventh pass)
CLARABEL_REGULARIZATION = (1e-8, 1e-7)


def _solve_clarabel(cost, a_eq, b_eq, a_ub, b_ub, lower, upper, tie_break):
    """Clarabel's interior-point method with a sparse LDL^T factorisation of the KKT system: the
    balance rows couple only touching disks, so the factor stays sparse (docs/benchmarks.md).
    Rows: a_eq x = b_eq (zero cone), then a_ub x <= b_ub, -x <= -lower and x <= upper (non-negative
    cone)."""
    try:
        import clarabel
    except ImportError:
        raise UserError("the clarabel LP solver is not installed (pip install 'rvlp-hpc[lp]'); "
                        "or use the highs solver") from None

    n = a_eq.shape[1]
    blocks, rhs = [sp.csr_matrix(a_eq)], [np.asarray(b_eq, float)]
    if a_ub is not None:
        blocks.append(sp.csr_matrix(a_ub))
        rhs.append(np.asarray(b_ub, float))
    for bound, sign in ((np.zeros(n) if lower is None else np.asarray(lower, float), -1.0),
                        (np.full(n, np.inf) if upper is None else np.asarray(upper, float), 1.0)):
        rows, r = _bound_rows(n, bound, sign)
        blocks.append(rows)
        rhs.append(r)
    a = sp.vstack(blocks).tocsc()
    m_eq = a_eq.shape[0]
    cones = [clarabel.ZeroConeT(m_eq), clarabel.NonnegativeConeT(a.shape[0] - m_eq)]
    p = sp.csc_matrix((n, n)) if tie_break is None else sp.diags(np.asarray(tie_break, float)).tocsc()
    for regularization in CLARABEL_REGULARIZATION:
        settings = clarabel.DefaultSettings()
        settings.verbose = bool(_VERBOSE)
        settings.static_regularization_constant = regularization
        sol = clarabel.DefaultSolver(p, np.asarray(cost, float), a,
                                     np.concatenate(rhs), cones, settings).solve()
        name = str(sol.status).split(".")[-1]
        if name != "InsufficientProgress":
            break
    if name in ("Solved", "AlmostSolved"):   # clip the interior point's ~1e-10 excursions past the bounds
        x = np.clip(np.array(sol.x), np.zeros(n) if lower is None else lower, None if upper is None else upper)
        return LPResult("optimal" if name == "Solved" else "almost", x, name)
    if name == "PrimalInfeasible":
        return LPResult("infeasible", None, name)
    if name == "DualInfeasible":
        return LPResult("unbounded", None, name)
    return LPResult("undecided", None, name)


def solve_lp(cost, a_eq, b_eq, *, a_ub=None, b_ub=None, lower=None, upper=None, tie_break=None,
             solver: str = DEFAULT_SOLVER) -> LPResult:
    """min cost x  subject to  a_eq x = b_eq, a_ub x <= b_ub, lower <= x <= upper (None: 0 and no
    upper bound; entries may be -inf / inf).  ``solver``: "clarabel" (interior point, the default:
    fast on large packs) or "highs" (scipy's HiGHS, the reference it is validated against in
    tests/growth).  ``tie_break`` (clarabel only): weights w of a tiny quadratic term sum w x^2 / 2
    that makes free variables without cost unique (an interior point stalls on such directions;
    the simplex picks a vertex and needs none)."""
    if solver == "clarabel":
        return _solve_clarabel(cost, a_eq, b_eq, a_ub, b_ub, lower, upper, tie_break)
    if solver == "highs":
        return _solve_highs(cost, a_eq, b_eq, a_ub, b_ub, lower, upper)
    raise ValueError(f"unknown LP solver {solver!r}; one of {SOLVERS}")


def admissible(net: ContactNetwork, mu: float, *, residual: bool = True,
               solver: str = DEFAULT_SOLVER) -> Admissibility:
    """Whether forces with N_c >= 0, |T_c| <= mu N_c balance every disk.  If not and ``residual``,
    the least L1 residual force (slack on every balance row) and the disks that need it.
    Of the admissible forces it returns those of least total normal force (no self-stress loops)."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    res = solve_lp(np.ones(2 * c), g, b, solver=solver)
    if res.status == "optimal":
        fn, ft = _forces(res.x, c, mu)
        return Admissibility(mu, True, fn, ft, 0.0, np.zeros(0, np.int64))
    nan = np.full(c, np.nan)
    if not residual and res.status == "infeasible":
        return Admissibility(mu, False, nan, nan, math.nan, np.zeros(0, np.int64), res.message)
    fn, ft, slack = _residual_programme(net, mu, g, b, solver)
    total = float(slack.sum())
    # the L1 optimum need not be unique: an interior-point solution spreads the slack over the
    # disks that can share it, a simplex vertex puts it on as few as possible; both are "disks that
    # need it" (the total is unique)
    bad = np.flatnonzero(unbalanced_disks(slack))
    ok = total <= RESIDUAL_TOL
    return Admissibility(mu, ok, fn, ft, 0.0 if ok else total, np.zeros(0, np.int64) if ok else bad,
                         res.message)


def least_residual(g, b, solver: str = DEFAULT_SOLVER, force_cost: float = 1e-7):
    """The least L1 slack on the balance rows g x = b (always feasible), with a force cost of
    ``force_cost`` per mg (small: slack is never traded for force).  ``g`` has 3 rows per disk.
    Returns (cone coordinates x, slack per disk)."""
    nv, m = g.shape[1], g.shape[0]
    g2 = sp.hstack([g, sp.identity(m), -sp.identity(m)]).tocsr()
    r = solve_lp(np.concatenate([np.full(nv, force_cost), np.ones(2 * m)]), g2, b, solver=solver)
    if r.status not in ("optimal", "almost"):      # pragma: no cover - a feasible, bounded programme
        raise RuntimeError(f"residual programme failed ({solver}: {r.message})")
    return r.x[:nv], (r.x[nv:nv + m] + r.x[nv + m:]).reshape(m // 3, 3).sum(axis=1)


def _residual_programme(net, mu, g, b, solver):
    """least_residual of the whole pack: (fn, ft, slack per disk)."""
    x, slack = least_residual(g, b, solver)
    fn, ft = _forces(x, len(net), mu)
    return fn, ft, slack


def normal_margin(net: ContactNetwork, mu: float, *, solver: str = DEFAULT_SOLVER):
    """The issue's margin: the largest s such that admissible forces at mu have every N_c >= s
    (max-min normal force, mg; inf if a self-stress makes it unbounded).  Returns (s, N, T);
    s = NaN if not admissible at mu.  This programme is degenerate (many contacts share the least
    force): the interior point often meets only its reduced tolerances, ~1e-4 relative in s
    (tested against the simplex)."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    s, x = max_min_normal(g, b, solver)
    if x is None:
        nan = np.full(c, np.nan)
        return s, nan, nan
    fn, ft = _forces(x, c, mu)
    return s, fn, ft


def max_min_normal(g, b, solver: str = DEFAULT_SOLVER):
    """The largest s with g x = b, x >= 0 and every contact's N = a + b >= s (g: the cone columns
    (a_1..a_C, b_1..b_C)).  Returns (s, x): (inf, None) if unbounded, (NaN, None) if infeasible."""
    c = g.shape[1] // 2
    res = solve_lp(np.concatenate([np.zeros(2 * c), [-1.0]]), sp.hstack([g, sp.csr_matrix((g.shape[0], 1))]).tocsr(),
                   b, a_ub=_normal_floor_rows(c, sp.csr_matrix(np.ones((c, 1)))), b_ub=np.zeros(c), solver=solver)
    if res.status == "unbounded":
        return math.inf, None
    if res.status not in ("optimal", "almost"):
        return math.nan, None
    return float(res.x[-1]), res.x[:2 * c]


def _normal_floor_rows(c, extra=None):
    """Rows -(a_k + b_k) [+ extra_k] of the conditions N_k >= floor, for the cone coordinates
    (a_1..a_C, b_1..b_C) [and extra columns]."""
    eye = sp.identity(c, format="csr")
    return sp.hstack([-eye, -eye] + ([] if extra is None else [extra])).tocsr()


def mobilised_friction(fn, ft) -> float:
    """The largest |T|/N of a solution over the contacts carrying more than 1e-7 mg (the others,
    at most mu * 1e-7 mg off their cone at that ratio, are ignored)."""
    loaded = fn > 1e-7
    return float(np.max(np.abs(ft[loaded]) / fn[loaded])) if loaded.any() else 0.0


def _feasible(net: ContactNetwork, mu: float, solver: str):
    """(admissible at mu?, the least friction its solution uses, or mu).  When the solver cannot
    decide (simplex status 4, interior point 'almost' on nearly feasible packs), the residual
    programme does."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    res = solve_lp(np.ones(2 * c), g, b, solver=solver)
    if res.status == "optimal":
        return True, min(mu, mobilised_friction(*_forces(res.x, c, mu)))
    if res.status == "infeasible":
        return False, mu
    return bool(_residual_programme(net, mu, g, b, solver)[2].sum() <= RESIDUAL_TOL), mu


def is_admissible(net: ContactNetwork, mu: float, *, solver: str = DEFAULT_SOLVER) -> bool:
    """Feasibility only (the residual programme where the solver cannot decide)."""
    return _feasible(net, mu, solver)[0]


def least_friction(net: ContactNetwork, *, rel_tol: float = 1e-2, mu_hi: float = MU_CEILING,
                   mu_hint: float | None = None, solver: str = DEFAULT_SOLVER, feasible=None,
                   hint_used: float | None = None) -> float:
    """The least mu at which the pack is admissible, by bisection on feasibility (geometric in mu
    above 1e-3, to ``rel_tol``); inf if it is not admissible even at ``mu_hi`` (some disk needs
    tension), 0 if it is frictionless-admissible.  ``mu_hint``: a mu known to be feasible
    (narrows the bracket).  A feasible solution at mu whose largest |T|/N is below mu lowers the
    upper end of the bracket to that ratio (it is an admissible solution there too).
    ``feasible``: mu -> (admissible?, least friction its solution uses); default the whole-pack
    programme (slabs.py passes its slab-by-slab decision).  ``hint_used``: the friction a solution
    at ``mu_hint`` uses, when the caller has solved it already (saves that programme)."""
    if feasible is None:
        def feasible(m):
            return _feasible(net, m, solver)
    hi = mu_hi if mu_hint is None else mu_hint
    ok, used = feasible(hi) if hint_used is None else (True, min(hi, hint_used))
    if not ok:
        if hi >= mu_hi:
            return math.inf
        ok, used = feasible(mu_hi)
        if not ok:
            return math.inf
        lo, hi = hi, used
    else:
        hi = max(used, 1e-3)
        if feasible(0.0)[0]:
            return 0.0
        lo = 1e-3
        if feasible(lo)[0]:
            return lo
        # halve down from the friction the solution uses: mu_min is usually within a factor 2 of it,
        # so a bracket of ratio 2 costs ~2 programmes where [1e-3, hi] costs ~4 more bisections
        while hi / 2 > lo:
            ok, used = feasible(hi / 2)
            if not ok:
                lo = hi / 2
                break
            hi = max(min(hi / 2, used), lo)
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        ok, used = feasible(mid)
        if ok:
            hi = min(mid, used) if used > lo else mid
        else:
            lo = mid
    return hi


def cluster_culprits(ci, cj, bad):
    """The disks to remove for the unbalanced disks ``bad`` (mask over disks) of a contact list
    (ci, cj; cj = -1 floor): the unbalanced disks form clusters of touching disks, and of each
    cluster and the disks touching it the latest (the largest id) goes."""
    from scipy.sparse.csgraph import connected_components

    n = bad.size
    link = (cj >= 0) & bad[ci] & bad[np.maximum(cj, 0)]
    graph = sp.csr_matrix((np.ones(int(link.sum())), (ci[link], cj[link])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    latest = np.full(label.max() + 1, -1)
    np.maximum.at(latest, label[bad], np.flatnonzero(bad))
    for a, b in ((ci, cj), (cj, ci)):     # ... or the latest disk touching the cluster
        m = (a >= 0) & (b >= 0) & bad[np.maximum(a, 0)]
        np.maximum.at(latest, label[a[m]], b[m])
    return np.unique(latest[latest >= 0])


def prune_to_admissible(positions, width: float, mu: float, *, partner=None, max_rounds: int = 1000,
                        solver: str = DEFAULT_SOLVER, plan=None):
    """Remove disks that cannot be balanced at mu until the rest is statically admissible.

    Each round solves the admissibility programme of the disks kept so far.  The disks that need a
    residual force form clusters of touching disks; of each cluster and the disks touching it the
    latest (the largest id: the growth places disks on earlier ones, so the latest move is the one
    that overloaded the others; e.g. a disk whose push leaves its supports unbalanced) is removed
    with its ``partner`` (the other disk of a bridge: partner[k] = -1 for none).  One disk per
    cluster, because the least residual need not be unique and an interior-point solution spreads
    it over every disk that could carry it.  ``plan``: a slabs.SlabPlan prunes slab by slab from the
    top instead (slabs.slab_pass with ``partner``: the same choice of disks, made in the slab where
    the residual appears, and only the slabs whose forces the removal touched are solved again; the
    pack it leaves is admissible, the assembled forces being an admissible network).  Returns (keep
    mask, rounds: programmes that removed disks)."""
    p = np.asarray(positions, float)
    if plan is not None:
        from rvlp_hpc.growth.slabs import slab_pass
        res = slab_pass(without_closed_rows(contact_network(p, width)), mu, plan, partner=partner, solver=solver)
        return ~res.removed, res.prune_rounds
    keep = np.ones(len(p), bool)
    for rounds in range(max_rounds):
        idx = np.flatnonzero(keep)
        net = without_closed_rows(contact_network(p[idx], width))
        g, b = cone_matrix(net, mu)
        slack = _residual_programme(net, mu, g, b, solver)[2]     # one programme decides and locates
        if slack.sum() <= RESIDUAL_TOL:
            return keep, rounds
        if slack.max() <= RESIDUAL_TOL and is_admissible(net, mu, solver=solver):
            return keep, rounds     # a residual spread thin (interior point): the feasibility programme decided
        bad = unbalanced_disks(slack)
        drop = idx[cluster_culprits(net.i, net.j, bad)]
        keep[drop] = False
        if partner is not None:
            mate = np.asarray(partner)[drop]
            keep[mate[mate >= 0]] = False
    raise RuntimeError(f"no admissible subset at mu = {mu:g} after {max_rounds} rounds")


# --- the certificate of a pack: statics + the DEM verdict ------------------------------------------
STAY_PUT_DPHI = 0.005        # |delta phi| in the band
STAY_PUT_DISP = 0.02         # D, mean displacement


@dataclass(frozen=True)
class Certificate:
    """What ``rvlp grow --certify`` reports (docs/growth.md, "The certificate")."""

    mu: float
    n: int
    contacts: int
    admissible: bool               # static admissibility at mu (every disk, force and torque)
    residual: float                # least total unbalanced force (mg) if not admissible, else 0
    unbalanced: tuple              # ids of the disks that need it
    normal_margin: float           # max-min normal force (mg) at mu; NaN if not admissible
    mu_min: float                  # least mu for admissibility (inf: needs tension)
    lp_time: float                 # s, all programmes
    dem_status: str = "not run"
    delta_phi: float = math.nan
    mean_displacement: float = math.nan
    dem_mu_min: float = math.nan   # max |F_t|/F_n of the relaxed pack
    method: str = "whole pack"     # or "slabs of H D + B D buffer" (margin a lower bound, residual an upper one)
    exact: bool = True             # the admissibility verdict is the whole pack's (slabs: feasible, or
                                   # infeasible in a window from the top; else the decomposition's)

    @property
    def stays_put(self) -> bool:
        return (self.dem_status == "settled" and abs(self.delta_phi) <= STAY_PUT_DPHI
                and self.mean_displacement <= STAY_PUT_DISP)

    @property
    def certified(self) -> bool:
        return self.admissible and self.stays_put


WHOLE_PACK_MAX = 5000       # disks: larger packs are certified slab by slab by default (slabs.py)


def certify_statics(positions, width: float, mu: float, *, with_margins: bool = True,
                    solver: str = DEFAULT_SOLVER, plan="auto"):
    """Admissibility at mu (with the residual if not), the normal margin, mu_min.
    ``plan``: "auto" (the whole-pack programmes up to WHOLE_PACK_MAX disks, else slabs.SlabPlan.auto),
    None (whole pack) or a slabs.SlabPlan (top-down slabs: a feasible answer is exact, the margin a
    lower bound and the residual an upper bound; slabs.py).
    Returns (Certificate, ContactNetwork, normal forces of the least-load admissible solution)."""
    import time

    from rvlp_hpc.growth import slabs

    t0 = time.perf_counter()
    net = without_closed_rows(contact_network(positions, width))
    if isinstance(plan, str) and plan == "auto":
        plan = slabs.SlabPlan.auto(width) if net.n > WHOLE_PACK_MAX else None
    if plan is None:
        adm = admissible(net, mu, solver=solver)
        feasible, residual, unbalanced, fn = adm.feasible, adm.residual, adm.unbalanced, adm.fn
        nm = normal_margin(net, mu, solver=solver)[0] if (with_margins and feasible) else math.nan
        mu_min = least_friction(net, mu_hint=mu if feasible else None, solver=solver,
                                hint_used=mobilised_friction(adm.fn, adm.ft) if feasible else None)
        method, exact = "whole pack", True
    else:
        sp_ = slabs.slab_pass(net, mu, plan, solver=solver)
        feasible, fn, exact = sp_.feasible, sp_.fn, sp_.exact
        residual = 0.0 if feasible else sp_.residual
        unbalanced = np.zeros(0, np.int64) if feasible else np.flatnonzero(unbalanced_disks(sp_.slack))
        nm = (slabs.slab_pass(net, mu, plan, objective="margin", residual=False, solver=solver).margin
              if (with_margins and feasible) else math.nan)
        mu_min = least_friction(net, mu_hint=mu if feasible else None, solver=solver,
                                feasible=slabs.slab_feasible(net, plan, solver),
                                hint_used=sp_.used if feasible else None)
        method = f"slabs of {plan.height:.3g} D + {plan.buffer:.3g} D buffer"
    return Certificate(mu=float(mu), n=net.n, contacts=len(net), admissible=feasible,
                       residual=residual, unbalanced=tuple(int(k) for k in unbalanced),
                       normal_margin=nm, mu_min=mu_min,
                       lp_time=time.perf_counter() - t0, method=method, exact=exact), net, fn
