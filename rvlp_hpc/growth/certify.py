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

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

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


def _linprog(cost, a_ub, b_ub, a_eq, b_eq, bounds):
    from scipy.optimize import linprog
    return linprog(cost, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")


def admissible(net: ContactNetwork, mu: float, *, residual: bool = True) -> Admissibility:
    """Whether forces with N_c >= 0, |T_c| <= mu N_c balance every disk.  If not and ``residual``,
    the least L1 residual force (slack on every balance row) and the disks that need it.
    Of the admissible forces it returns those of least total normal force (no self-stress loops)."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    res = _linprog(np.ones(2 * c), None, None, g, b, (0, None))
    if res.status == 0:
        fn, ft = _forces(res.x, c, mu)
        return Admissibility(mu, True, fn, ft, 0.0, np.zeros(0, np.int64))
    nan = np.full(c, np.nan)
    if not residual:
        return Admissibility(mu, False, nan, nan, math.nan, np.zeros(0, np.int64), res.message)
    m = 3 * net.n
    g2 = sp.hstack([g, sp.eye(m), -sp.eye(m)]).tocsr()
    r = _linprog(np.concatenate([np.full(2 * c, 1e-7), np.ones(2 * m)]), None, None, g2, b, (0, None))
    slack = (r.x[2 * c:2 * c + m] + r.x[2 * c + m:]).reshape(net.n, 3)
    bad = np.flatnonzero(slack.sum(axis=1) > 1e-7)
    fn, ft = _forces(r.x[:2 * c], c, mu)
    total = float(slack.sum())
    return Admissibility(mu, bool(total < 1e-9), fn, ft, total, bad, res.message)


def normal_margin(net: ContactNetwork, mu: float):
    """The issue's margin: the largest s such that admissible forces at mu have every N_c >= s
    (max-min normal force, mg).  Returns (s, N, T); s = NaN if not admissible at mu."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    # g = (a, b): N_c = a_c + b_c >= s  ->  -a_c - b_c + s <= 0
    k = np.arange(c)
    ub = sp.csr_matrix((np.concatenate([-np.ones(2 * c), np.ones(c)]),
                        (np.concatenate([k, k, k]), np.concatenate([k, c + k, np.full(c, 2 * c)]))),
                       shape=(c, 2 * c + 1))
    cost = np.zeros(2 * c + 1)
    cost[-1] = -1.0
    bounds = np.column_stack([np.zeros(2 * c + 1), np.full(2 * c + 1, np.inf)])
    bounds[-1, 1] = 1e6
    res = _linprog(cost, ub, np.zeros(c), sp.hstack([g, sp.csr_matrix((g.shape[0], 1))]).tocsr(), b, bounds)
    if res.status != 0:
        nan = np.full(c, np.nan)
        return math.nan, nan, nan
    fn, ft = _forces(res.x[:2 * c], c, mu)
    return float(res.x[-1]), fn, ft


def is_admissible(net: ContactNetwork, mu: float) -> bool:
    """Feasibility only: HiGHS on G g = b, g >= 0; when it cannot decide (status 4 on nearly
    feasible packs) the residual programme does."""
    c = len(net)
    g, b = cone_matrix(net, mu)
    res = _linprog(np.ones(2 * c), None, None, g, b, (0, None))
    if res.status in (0, 2):
        return res.status == 0
    return admissible(net, mu).feasible


def least_friction(net: ContactNetwork, *, rel_tol: float = 1e-2, mu_hi: float = MU_CEILING,
                   mu_hint: float | None = None) -> float:
    """The least mu at which the pack is admissible, by bisection on feasibility (geometric in mu
    above 1e-3, to ``rel_tol``); inf if it is not admissible even at ``mu_hi`` (some disk needs
    tension), 0 if it is frictionless-admissible.  ``mu_hint``: a mu known to be feasible
    (narrows the bracket)."""
    hi = mu_hi if mu_hint is None else mu_hint
    if not is_admissible(net, hi):
        if hi >= mu_hi or not is_admissible(net, mu_hi):
            return math.inf
        lo, hi = hi, mu_hi
    else:
        if is_admissible(net, 0.0):
            return 0.0
        lo = 1e-3
        if is_admissible(net, lo):
            return lo
    while hi / lo > 1 + rel_tol:
        mid = math.sqrt(lo * hi)
        if is_admissible(net, mid):
            hi = mid
        else:
            lo = mid
    return hi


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

    @property
    def stays_put(self) -> bool:
        return (self.dem_status == "settled" and abs(self.delta_phi) <= STAY_PUT_DPHI
                and self.mean_displacement <= STAY_PUT_DISP)

    @property
    def certified(self) -> bool:
        return self.admissible and self.stays_put


def certify_statics(positions, width: float, mu: float, *, with_margins: bool = True):
    """Admissibility at mu (with the residual if not), the normal margin, mu_min.
    Returns (Certificate, ContactNetwork, normal forces of the least-load admissible solution)."""
    import time

    t0 = time.perf_counter()
    net = contact_network(positions, width)
    adm = admissible(net, mu)
    nm = normal_margin(net, mu)[0] if (with_margins and adm.feasible) else math.nan
    mu_min = least_friction(net, mu_hint=mu if adm.feasible else None) if adm.feasible else \
        least_friction(net)
    return Certificate(mu=float(mu), n=net.n, contacts=len(net), admissible=adm.feasible,
                       residual=adm.residual, unbalanced=tuple(int(k) for k in adm.unbalanced),
                       normal_margin=nm, mu_min=mu_min,
                       lp_time=time.perf_counter() - t0), net, adm.fn
