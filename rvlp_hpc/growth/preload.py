"""Start a DEM relaxation from a given static force network instead of unloaded springs.

Given contact forces (N_c, T_c) that balance every disk (an admissible solution of certify.py), the
disks are displaced so that every normal overlap is N_c / k_n (a least-norm linear solve: with fewer
contacts than 2 N translational degrees of freedom any set of overlaps is compatible) and every
tangential spring is stretched to T_c / k_t.  The DEM then starts in equilibrium (up to the
linearisation, O(overlap^2)), as a pack that was built under its own weight would be, instead of
switching gravity on for the whole pack at once.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import lsqr, splu


def _normal_rows(net, pos):
    """Unit normals (j to i) at ``pos`` and the matrix B: overlap increments = B du."""
    c, n = len(net), net.n
    disk = net.j >= 0
    d = np.tile([0.0, 1.0], (c, 1))
    dd = pos[net.i[disk]] - pos[net.j[disk]]
    dd[:, 0] -= net.width * np.round(dd[:, 0] / net.width)
    r = np.hypot(dd[:, 0], dd[:, 1])
    d[disk] = dd / r[:, None]
    overlap = np.empty(c)
    overlap[disk] = 1.0 - r
    overlap[~disk] = 0.5 - pos[net.i[~disk], 1]
    return d, overlap, _rows(net.i, net.j, d, n)


def _least_norm(b, rhs, eps=1e-9):
    c = b.shape[0]
    try:        # least-norm du = B^T (B B^T + eps)^-1 rhs; eps: floor rows of a crystal close a loop
        return b.T @ splu((b @ b.T).tocsc() + sp.identity(c, format="csc") * eps).solve(rhs)
    except RuntimeError:        # singular: least squares instead
        return lsqr(b, rhs, atol=1e-14, btol=1e-14, iter_lim=20 * b.shape[1])[0]


def preloaded_start(net, fn, ft, kn: float, kt: float, newton: int = 4, u=None):
    """Returns (positions, springs, overlap mismatch in D) for ``rvlp_hpc.dem.settle``.

    ``net`` a certify.ContactNetwork of the undeformed pack; fn, ft its contact forces (mg).  The
    displacement is found by Newton steps on the exact overlaps (the first, linear step leaves
    errors of order (tangential shift)^2 ~ 1e-6 D, i.e. ~ 1 mg at kn = 2e5).

    ``u`` (2N, in D): the displacements that produced fn (compatible_forces' own); the Newton steps
    then start from them and are damped (DAMPED_EPS), so they only correct the nonlinear and
    round-off mismatch.  Without it the displacements are solved again from fn by least norm, which
    in a nearly crystalline pack amplifies the programme's round-off along near-singular modes of B:
    measured on a 10^4-disk pack at p_bridge 0.15, 0.69 D displacements and a 0.44 D overlap where
    the programme's own u moves no disk more than 0.018 D (docs/growth.md, eighth pass)."""
    from rvlp_hpc.growth.certify import CONTACT_TOL, contact_network

    c, n = len(net), net.n
    fn = np.nan_to_num(np.maximum(np.asarray(fn, float), 0.0))
    ft = np.nan_to_num(np.asarray(ft, float))
    # pairs within NEAR_GAP that do not touch: the displacement (the pack's elastic sag, up to 8e-3 D
    # at 10^4 disks) must not close them, or the DEM starts with forces no network balances (measured:
    # 14 such pairs at ~460 mg).  Those it would close are held at zero overlap, round after round.
    near = contact_network(net.positions, net.width, tol=NEAR_GAP)
    near = dataclasses.replace(near, **{k: getattr(near, k)[near.gap > CONTACT_TOL] for k in ("i", "j", "normal", "gap")})
    held = np.zeros(len(near), bool)
    start = net.positions if u is None else net.positions + np.asarray(u, float).reshape(n, 2)
    eps = 1e-9 if u is None else DAMPED_EPS
    pos = _displace(net, near, held, fn, kn, newton, start, eps)
    # the forces balance the undeformed pack; at the displaced one the normals have turned by up to
    # ~1e-3 rad, i.e. ~0.1 mg on the 100 mg contacts at the bottom of a 10^4-disk pack (measured:
    # mean net force 0.16 mg at the first DEM step): correct them by the least-norm change that
    # balances the deformed pack, then displace again for the corrected overlaps
    fn, ft = _rebalance(net, pos, fn, ft)
    pos = _displace(net, near, held, fn, kn, newton, start, eps)
    for _ in range(NEAR_ROUNDS):
        closing = _normal_rows(near, pos)[1] > 1e-9
        if not np.any(closing & ~held):
            break
        held |= closing
        pos = _displace(net, near, held, fn, kn, newton, start, eps)
    normal, overlap, _ = _normal_rows(net, pos)
    target = fn / kn
    resid = float(np.max(np.abs(overlap - target))) if c else 0.0
    # tangential springs: DEM pairs are (min, max) = (j, i) here; its elongation h = T t_c / kt
    t = np.column_stack([-normal[:, 1], normal[:, 0]])
    disk = net.j >= 0
    pi, pj = net.j[disk], net.i[disk]
    order = np.argsort(pi * n + pj)
    h = (ft[disk, None] * t[disk] / kt)[order]
    floor_h = np.zeros(n)
    floor_h[net.i[~disk]] = ft[~disk] / kt
    return pos, (pi[order], pj[order], h[:, 0].copy(), h[:, 1].copy(), floor_h), resid


NEAR_GAP = 0.02      # D: non-touching pairs this close are kept from closing by the preloaded start
NEAR_ROUNDS = 5
# (D^2) regularisation of the Newton corrections from a given u: they are ~1e-4 D, and a mode of B
# with a singular value below ~1e-2 is damped instead of being amplified (measured on the pack of
# the docstring: mismatch 1.4e-6 D after 8 steps, corrections <= 0.001 D, for eps 1e-6 ... 1e-3)
DAMPED_EPS = 1e-4


def _overlap_matrix(net, rows=None):
    """B (len x 2N): the first-order change of the overlaps of ``net``'s pairs (those where ``rows``)
    under disk displacements; the normal points from j (floor: (0, 1)) to i."""
    sel = np.ones(len(net), bool) if rows is None else np.asarray(rows, bool)
    return _rows(net.i[sel], net.j[sel], net.normal[sel], net.n)


def _rows(i, j, d, n):
    """Overlap increments = B du for pairs (i, j; j = -1 the floor) of unit normals d (j to i)."""
    k = np.arange(i.size)
    disk = j >= 0
    r = np.concatenate([k, k, k[disk], k[disk]])
    cols = np.concatenate([2 * i, 2 * i + 1, 2 * j[disk], 2 * j[disk] + 1])
    vals = np.concatenate([-d[:, 0], -d[:, 1], d[disk, 0], d[disk, 1]])
    return sp.csr_matrix((vals, (r, cols)), shape=(i.size, 2 * n))


def _displace(net, near, held, fn, kn, newton, start, eps):
    """Positions where every contact's overlap is fn / kn and the ``held`` near pairs touch, by
    ``newton`` (regularised: ``eps``) least-norm steps from ``start``."""
    both = dataclasses.replace(net, **{k: np.concatenate([getattr(net, k), getattr(near, k)[held]])
                                       for k in ("i", "j", "normal", "gap")})
    target = np.concatenate([fn / kn, np.zeros(int(held.sum()))])
    pos = np.array(start, float)
    for _ in range(max(1, newton)):
        _, overlap, b = _normal_rows(both, pos)
        pos = pos + _least_norm(b, target - overlap, eps).reshape(net.n, 2)
    return pos


def _rebalance(net, pos, fn, ft):
    """(fn, ft) plus the least-norm change that balances every disk with the normals at ``pos``
    (normal forces kept >= 0)."""
    from rvlp_hpc.growth.certify import equilibrium_matrix
    normal = _normal_rows(net, pos)[0]
    a, b = equilibrium_matrix(dataclasses.replace(net, positions=pos, normal=normal))
    x = np.concatenate([fn, ft])
    dx = lsqr(a, b - a @ x, atol=1e-12, btol=1e-12, iter_lim=20 * a.shape[1])[0]
    c = len(net)
    return np.maximum(fn + dx[:c], 0.0), ft + dx[c:]


def compatible_forces(net, mu: float, kn: float, interior: float = 0.0, *, solver: str = "clarabel"):
    """Admissible forces whose normal overlaps are compatible with disk displacements, by one LP:
    variables u' = kn u (2N, free), cone coordinates a, b >= 0 (N = a + b, T = mu (a - b)), and a
    slack on every balance row (cost 1; the disks that cannot be balanced, e.g. at the open top);
    N_c = kn overlap_c(u) exactly.  ``interior`` > 0: also maximise sum_c s_c with
    0 <= s_c <= interior, a_c >= s_c, b_c >= s_c (every contact as far inside its friction cone as
    it can be, up to ``interior`` mg; the plain LP answer is a vertex, with contacts at N = 0 or
    at the Coulomb cap; an interior-point solution is not).  Returns (fn, ft, u, residual per disk)."""
    from rvlp_hpc.growth.certify import cone_matrix, solve_lp

    c, n = len(net), net.n
    g, bvec = cone_matrix(net, mu)
    bmat = _overlap_matrix(net)
    m = 3 * n
    eye_c = sp.identity(c, format="csr")
    top = sp.hstack([sp.csr_matrix((m, 2 * n)), g, sp.identity(m), -sp.identity(m)])
    compat = sp.hstack([-bmat, eye_c, eye_c, sp.csr_matrix((c, 2 * m))])
    a_eq = sp.vstack([top, compat]).tocsr()
    b_eq = np.concatenate([bvec, -kn * net.gap])
    cost = np.concatenate([np.zeros(2 * n), np.full(2 * c, 1e-3), np.full(2 * m, 1e3)])
    lo = np.concatenate([np.full(2 * n, -np.inf), np.zeros(2 * c + 2 * m)])
    bounds = np.column_stack([lo, np.full(lo.size, np.inf)])
    a_ub = b_ub = None
    if interior > 0:
        a_eq = sp.hstack([a_eq, sp.csr_matrix((a_eq.shape[0], c))]).tocsr()
        cost = np.concatenate([cost, np.full(c, -1.0)])
        bounds = np.vstack([bounds, np.column_stack([np.zeros(c), np.full(c, interior)])])
        sel = sp.hstack([sp.csr_matrix((c, 2 * n)), -eye_c, sp.csr_matrix((c, c + 2 * m)), eye_c])
        sel2 = sp.hstack([sp.csr_matrix((c, 2 * n + c)), -eye_c, sp.csr_matrix((c, 2 * m)), eye_c])
        a_ub = sp.vstack([sel, sel2]).tocsr()
        b_ub = np.zeros(2 * c)
    # u' is free and only its image B u' is constrained (a loose pack has fewer contacts than 2N
    # translations): the tie-break picks the least-norm u' for the interior point
    tie = np.concatenate([np.full(2 * n, 1e-6), np.zeros(a_eq.shape[1] - 2 * n)])
    res = solve_lp(cost, a_eq, b_eq, a_ub=a_ub, b_ub=b_ub, lower=bounds[:, 0], upper=bounds[:, 1],
                   tie_break=tie, solver=solver)
    if res.status not in ("optimal", "almost"):    # "almost": fine here, preloaded_start matches fn exactly
        raise RuntimeError(f"compatible force LP failed: {res.message}")
    x = res.x
    u = x[:2 * n] / kn
    a_, b_ = x[2 * n:2 * n + c], x[2 * n + c:2 * n + 2 * c]
    slack = (x[2 * n + 2 * c:2 * n + 2 * c + m] + x[2 * n + 2 * c + m:2 * n + 2 * c + 2 * m]).reshape(n, 3).sum(axis=1)
    return a_ + b_, mu * (a_ - b_), u, slack
