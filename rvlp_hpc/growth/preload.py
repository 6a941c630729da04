"""Start a DEM relaxation from a given static force network instead of unloaded springs.

Given contact forces (N_c, T_c) that balance every disk (an admissible solution of certify.py), the
disks are displaced so that every normal overlap is N_c / k_n (a least-norm linear solve: with fewer
contacts than 2 N translational degrees of freedom any set of overlaps is compatible) and every
tangential spring is stretched to T_c / k_t.  The DEM then starts in equilibrium (up to the
linearisation, O(overlap^2)), as a pack that was built under its own weight would be, instead of
switching gravity on for the whole pack at once.
"""
from __future__ import annotations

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
    k = np.arange(c)
    rows = np.concatenate([k, k, k[disk], k[disk]])
    cols = np.concatenate([2 * net.i, 2 * net.i + 1, 2 * net.j[disk], 2 * net.j[disk] + 1])
    vals = np.concatenate([-d[:, 0], -d[:, 1], d[disk, 0], d[disk, 1]])
    return d, overlap, sp.csr_matrix((vals, (rows, cols)), shape=(c, 2 * n))


def _least_norm(b, rhs):
    c = b.shape[0]
    try:        # least-norm du = B^T (B B^T + eps)^-1 rhs; eps: floor rows of a crystal close a loop
        return b.T @ splu((b @ b.T).tocsc() + sp.identity(c, format="csc") * 1e-9).solve(rhs)
    except RuntimeError:        # singular: least squares instead
        return lsqr(b, rhs, atol=1e-14, btol=1e-14, iter_lim=20 * b.shape[1])[0]


def preloaded_start(net, fn, ft, kn: float, kt: float, newton: int = 4):
    """Returns (positions, springs, overlap mismatch in D) for ``rvlp_hpc.dem.settle``.

    ``net`` a certify.ContactNetwork of the undeformed pack; fn, ft its contact forces (mg).  The
    displacement is found by Newton steps on the exact overlaps (the first, linear step leaves
    errors of order (tangential shift)^2 ~ 1e-6 D, i.e. ~ 1 mg at kn = 2e5)."""
    c, n = len(net), net.n
    fn = np.nan_to_num(np.maximum(np.asarray(fn, float), 0.0))
    ft = np.nan_to_num(np.asarray(ft, float))
    target = fn / kn
    pos = net.positions.copy()
    for _ in range(max(1, newton)):
        normal, overlap, b = _normal_rows(net, pos)
        pos = pos + _least_norm(b, target - overlap).reshape(n, 2)
    normal, overlap, _ = _normal_rows(net, pos)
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
    k = np.arange(c)
    disk = net.j >= 0
    rows = np.concatenate([k, k, k[disk], k[disk]])
    cols = np.concatenate([2 * net.i, 2 * net.i + 1, 2 * net.j[disk], 2 * net.j[disk] + 1])
    vals = np.concatenate([-net.normal[:, 0], -net.normal[:, 1], net.normal[disk, 0], net.normal[disk, 1]])
    bmat = sp.csr_matrix((vals, (rows, cols)), shape=(c, 2 * n))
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
        nv = a_eq.shape[1]
        a_eq = sp.hstack([a_eq, sp.csr_matrix((a_eq.shape[0], c))]).tocsr()
        cost = np.concatenate([cost, np.full(c, -1.0)])
        bounds = np.vstack([bounds, np.column_stack([np.zeros(c), np.full(c, interior)])])
        sel = sp.hstack([sp.csr_matrix((c, 2 * n)), -eye_c, sp.csr_matrix((c, c + 2 * m)), eye_c])
        sel2 = sp.hstack([sp.csr_matrix((c, 2 * n + c)), -eye_c, sp.csr_matrix((c, 2 * m)), eye_c])
        a_ub = sp.vstack([sel, sel2]).tocsr()
        b_ub = np.zeros(2 * c)
        assert a_ub.shape[1] == nv + c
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
